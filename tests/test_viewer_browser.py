"""The Viser viewer in a real headless Chromium: the twin is drawn and moves with the joint state,
the Q-map appears after a decision (and its toggle works from the page), browsers that connect late
see the same scene, the page's Pause / Single step / Resume buttons gate `twin run`'s loop, and only
from the page with the run's token.

Screenshots are saved under test-artifacts/ (git-ignored)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2
from tools.synthetic import SyntheticRun, synthetic_decision

from twin.config import load_cell_config
from twin.events import EventBus, JointStateEvent
from twin.runtime import RunControl
from twin.sim.world import SimWorld
from viewer.process_host import CLOSE_TIMEOUT_S, DRAIN_TIMEOUT_S
from viewer.sink import free_port
from viewer.viser_viewer import ViserSink, wait_for_clients

pytestmark = pytest.mark.browser

ARTIFACTS = Path(__file__).resolve().parents[1] / "test-artifacts"
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--no-first-run"]
VIEWPORT = {"width": 800, "height": 500}
SCENE_COLUMNS = slice(0, 450)  # the 3D view left of the GUI panel


@pytest.fixture(scope="module")
def browser():
    playwright_api = pytest.importorskip("playwright.sync_api")
    if not Path(CHROMIUM).exists():
        pytest.skip("chromium is not installed (scripts/setup.sh installs it)")
    with playwright_api.sync_playwright() as playwright:
        instance = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield instance
        instance.close()


@pytest.fixture(scope="module")
def world():
    config = load_cell_config()
    world = SimWorld(config, seed=1)
    world.reset("static-easy", seed=1)
    return world


@pytest.fixture(scope="module")
def viewer(world):
    """One viewer for the module (a page's first render in software WebGL costs ~10 s)."""
    bus = EventBus()
    control = RunControl()
    sink = ViserSink(bus, control, world, world.config, port=free_port(), announce=False)
    sink.start()
    yield sink, bus, control
    sink.close()


@pytest.fixture(scope="module")
def page(browser, viewer):
    page = _open(browser, viewer[0].url, "first_load")
    yield page
    page.close()


def _scene_shot(page, name: str) -> np.ndarray:
    ARTIFACTS.mkdir(exist_ok=True)
    png = page.screenshot(path=str(ARTIFACTS / f"viser_{name}.png"))
    image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    return image[:, SCENE_COLUMNS].astype(np.int16)


def _filled_fraction(image: np.ndarray) -> float:
    """Share of pixels unlike the background (the most common colour)."""
    flat = image.reshape(-1, 3)
    colours, counts = np.unique(flat, axis=0, return_counts=True)
    background = colours[np.argmax(counts)]
    return float(np.mean(np.abs(flat - background).sum(axis=1) > 30))


def _changed(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs(a - b).sum(axis=2) > 40


def _open(browser, url: str, name: str):
    page = browser.new_page(viewport=VIEWPORT)
    page.goto(url)
    page.wait_for_selector("canvas", timeout=90_000)
    deadline = time.monotonic() + 40
    shot = _scene_shot(page, name)
    while _filled_fraction(shot) < 0.10 and time.monotonic() < deadline:
        time.sleep(0.5)
        shot = _scene_shot(page, name)
    notice = page.locator("button.mantine-Notification-closeButton")  # "software WebGL" notice
    if notice.count():
        notice.first.click()
    return page


def _settled_shot(page, name: str, timeout: float = 20.0) -> np.ndarray:
    """A screenshot once two in a row agree (the client has drawn everything it was sent)."""
    previous = _scene_shot(page, name)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        time.sleep(0.6)
        shot = _scene_shot(page, name)
        if _changed(previous, shot).mean() < 0.0005:
            return shot
        previous = shot
    return previous


def test_the_page_shows_the_twin_and_follows_the_arm(page, viewer, world):
    sink, bus, _ = viewer
    parked = _settled_shot(page, "robot_parked")
    assert _filled_fraction(parked) > 0.10, "the canvas looks blank"
    again = _settled_shot(page, "robot_parked_again")
    assert _changed(parked, again).mean() < 0.002  # nothing moved: the picture holds still

    park = np.radians(world.config.robot.park_deg)
    moved_q = park + np.radians([-90.0, 30.0, 20.0, 0.0, 0.0, 0.0])  # swing over the table
    bus.publish(JointStateEvent(time=1.0, measured=moved_q, commanded=moved_q, gripper_width=0.033,
                                object_poses=world.object_poses()))
    assert sink.wait_idle()
    moved = _settled_shot(page, "robot_moved")
    assert _changed(parked, moved).mean() > 0.02, "the drawn arm did not move"


def _look_down_on_the_workspace(sink) -> None:
    """Point every connected browser's camera down at the workspace (the heat map fills the view)."""
    for client in sink.server.get_clients().values():
        client.camera.position = (0.0, 0.30, 0.15)
        client.camera.look_at = (0.0, 0.42, -0.375)


def test_the_q_map_appears_after_a_decision_and_late_browsers_see_it(browser, page, viewer, world):
    sink, bus, _ = viewer
    _look_down_on_the_workspace(sink)
    run = SyntheticRun(world, bus)
    sink.viewer._show_primitive.value = False  # only the heat map should change the picture
    sink.viewer._show_qmap.value = True
    observation = run.observe()
    bus.publish(observation)
    no_maps = synthetic_decision(0, 0, observation.heightmaps, np.random.default_rng(0))
    no_maps.q_maps = {}
    bus.publish(no_maps)  # a decision without scores shows no heat map
    assert sink.wait_idle()
    before = _settled_shot(page, "qmap_before")

    bus.publish(synthetic_decision(1, 0, observation.heightmaps, np.random.default_rng(0)))
    assert sink.wait_idle()
    after = _settled_shot(page, "qmap_after")
    changed = _changed(before, after)
    saturated = cv2.cvtColor(after.astype(np.uint8), cv2.COLOR_BGR2HSV)[..., 1] > 90
    assert (changed & saturated).mean() > 0.01, "no colour-mapped Q appeared"

    late = _open(browser, sink.url, "qmap_late_client")  # a second browser, connecting now
    assert wait_for_clients(sink.server, 2)
    _look_down_on_the_workspace(sink)
    late_shot = _settled_shot(late, "qmap_late_client")
    late_heat = _changed(before, late_shot) & (
        cv2.cvtColor(late_shot.astype(np.uint8), cv2.COLOR_BGR2HSV)[..., 1] > 90)
    assert late_heat.mean() > 0.7 * (changed & saturated).mean(), "a late browser misses the heat map"
    late.close()

    page.get_by_text("heat map", exact=True).click()  # untick the overlay in the page
    hidden = _settled_shot(page, "qmap_hidden")
    assert _changed(before, hidden).mean() < 0.25 * changed.mean()
    assert sink.viewer._show_qmap.value is False


def test_a_page_opened_without_the_runs_token_cannot_drive_the_run(browser, viewer):
    """The same viewer opened at its bare address (no token): the buttons are there, a click does
    nothing; the page at the printed URL (with the token) pauses the run."""
    sink, _, control = viewer
    bare = sink.url.rsplit("/", 1)[0] + "/"
    assert bare != sink.url
    stranger = _open(browser, bare, "no_token")
    try:
        refused = sink.viewer.refused_clicks
        stranger.get_by_role("button", name="Pause").click()
        _wait(lambda: sink.viewer.refused_clicks > refused, 20, "the click never reached the viewer")
        assert not control.is_paused, "a page without the token paused the run"
    finally:
        stranger.close()
    operator = _open(browser, sink.url, "with_token")
    try:
        operator.get_by_role("button", name="Pause").click()
        _wait(lambda: control.is_paused, 20, "the page with the token could not pause the run")
        operator.get_by_role("button", name="Resume").click()
        _wait(lambda: not control.is_paused, 20, "the page with the token could not resume the run")
    finally:
        operator.close()


class ActionLines:
    """Counts the `episode N action K ...` progress lines a `twin run` subprocess prints."""

    def __init__(self, process: subprocess.Popen) -> None:
        self.count = 0
        self.url: str | None = None
        self._thread = threading.Thread(target=self._read, args=(process,), daemon=True)
        self._thread.start()

    def _read(self, process: subprocess.Popen) -> None:
        for line in process.stdout:
            if line.startswith("viewer: "):
                self.url = line.split()[1]
            elif " action " in line and line.startswith("episode "):
                self.count += 1


def test_pause_in_the_page_stops_twin_run_and_single_step_lets_one_action_through(browser):
    """The whole path: `twin run --viewer viser` in a subprocess, its buttons clicked in the page."""
    command = [sys.executable, "-m", "twin.cli", "run", "--scenario", "static-hard", "--episodes", "50",
               "--viewer", "viser", "--viewer-control", "--viewer-port", str(free_port())]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                               env=dict(os.environ, MUJOCO_GL="egl"))
    actions = ActionLines(process)
    try:
        _wait(lambda: actions.url is not None, 60, "twin run printed no viewer address")
        page = _open(browser, actions.url, "twin_run")
        _wait(lambda: actions.count >= 1, 60, "twin run did not act")
        page.get_by_role("button", name="Pause").click()
        shows_paused = "() => [...document.querySelectorAll('input')].some(i => i.value === 'paused')"
        page.wait_for_function(shows_paused, timeout=60_000)  # the loop's RunControl says paused
        time.sleep(2.0)  # the action under way finishes
        paused_at = actions.count
        time.sleep(2.0)
        assert actions.count == paused_at, "twin run kept acting while paused"
        _scene_shot(page, "twin_run_paused")

        page.get_by_role("button", name="Single step").click()
        _wait(lambda: actions.count == paused_at + 1, 30, "single step did not run one action")
        time.sleep(2.0)
        assert actions.count == paused_at + 1, "single step ran more than one action"

        page.get_by_role("button", name="Resume").click()
        _wait(lambda: actions.count >= paused_at + 2, 60, "resume did not restart the loop")
        page.close()
    finally:
        process.send_signal(signal.SIGINT)  # Ctrl-C: the run stops and closes its viewer
        process.wait(timeout=DRAIN_TIMEOUT_S + CLOSE_TIMEOUT_S + 15)  # what closing may take, and a margin
    assert process.returncode == 130


def _wait(condition, timeout: float, message: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, message
        time.sleep(0.05)
