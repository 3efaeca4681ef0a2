"""Screenshots of both viewers for the README, taken in headless Chromium.

    MUJOCO_GL=egl PYTHONPATH=tests .venv/bin/python -m tools.screenshots [docs/images]

The Viser picture shows a SimWorld scene with the synthetic event stream (tests/tools/synthetic.py: real
camera, heightmaps and masks, made-up dense Q-maps, the arm caught mid-motion with its commanded
ghost); the Rerun picture is `twin view` serving a recording of the same stream.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")


from tools.synthetic import SyntheticRun, synthetic_decision  # noqa: E402
from twin.config import load_cell_config  # noqa: E402
from twin.events import EventBus, JointStateEvent  # noqa: E402
from twin.sim.world import SimWorld  # noqa: E402
from viewer.rerun_recorder import RerunSink  # noqa: E402
from viewer.rerun_server import RerunWebServer  # noqa: E402
from viewer.sink import free_port  # noqa: E402
from viewer.viser_viewer import ViserSink  # noqa: E402

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--no-first-run"]
VIEWPORT = {"width": 1280, "height": 760}
RERUN_LOAD_WAIT_S = 30.0  # the wasm viewer needs a real wait in software rendering


def _stream(world: SimWorld, bus: EventBus) -> None:
    run = SyntheticRun(world, bus, seed=4, motion_time=0.4)
    run.run(2)
    observation = run.observe()
    bus.publish(observation)
    decision = synthetic_decision(run.step, 0, observation.heightmaps, run.rng)
    bus.publish(decision)
    reach = run._target_joints(decision.primitive)
    q = run.park + 0.7 * (reach - run.park)
    bus.publish(JointStateEvent(time=run.sim_time + 0.1, measured=q, commanded=q + 0.15 * (reach - run.park),
                                gripper_width=0.033, object_poses=world.object_poses()))


def take(folder: Path) -> list[Path]:
    from playwright.sync_api import sync_playwright

    folder.mkdir(parents=True, exist_ok=True)
    config = load_cell_config()
    world = SimWorld(config, seed=4)
    world.reset("static-medium", seed=4)
    bus = EventBus()
    viser_sink = ViserSink(bus, None, world, config, port=free_port(), announce=False)
    recording = Path(tempfile.mkdtemp()) / "screenshots.rrd"
    rerun_sink = RerunSink(bus, config, world, path=recording, announce=False)
    for sink in (viser_sink, rerun_sink):
        sink.start()
    _stream(world, bus)
    viser_sink.wait_idle()
    viser_sink.viewer._show_masks.value = True
    rerun_sink.close()
    written = []
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        page = browser.new_page(viewport=VIEWPORT)
        page.goto(viser_sink.url)
        page.wait_for_selector("canvas", timeout=60_000)
        time.sleep(12)
        notice = page.locator("button.mantine-Notification-closeButton")
        if notice.count():
            notice.first.click()
        time.sleep(3)
        written.append(folder / "viser_viewer.png")
        page.screenshot(path=str(written[-1]))
        page.close()
        server = RerunWebServer("127.0.0.1", free_port(), recordings=[recording])
        try:
            page = browser.new_page(viewport=VIEWPORT)
            page.goto(server.url)
            time.sleep(RERUN_LOAD_WAIT_S)
            written.append(folder / "rerun_viewer.png")
            page.screenshot(path=str(written[-1]))
        finally:
            server.close()
        browser.close()
    viser_sink.close()
    return written


def main() -> int:
    folder = Path(sys.argv[1]) if len(sys.argv) > 1 else Path("docs/images")
    for path in take(folder):
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
