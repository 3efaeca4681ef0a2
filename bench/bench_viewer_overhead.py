"""Overhead of watching a run: `twin run` step time with the Viser viewer and the Rerun recorder on,
against the same run with neither. Target (issue 5): under 5 % of step time.

Not a test. Runs the heuristic policy (or, with --policy learned, the main job's shipped model; results
then in viewer_overhead_learned.json) on the simulated cell (`twin.runtime.run_command`, exactly
what `twin run` does) for --repeats rounds of --episodes episodes with the same seed, one run per
mode in each round, in an order shuffled anew each round (seeded by --seed, so drifts of the
machine's speed fall on every mode alike): off; recorded (`--record` only); on (the Viser viewer
and the recorder, nobody watching); watched (on, with a stand-in browser connected to the Viser
viewer). It compares the wall time per action between each run's first and last action (so the
viewer's start-up, ~3 s once per run for its process, is left out): the ratio of medians over the
rounds, and the median of each run's ratio to the off run of its own round (paired), with a
bootstrap 90 % interval. CPU time per action is
reported for the loop's own thread, for the whole run process (the loop plus the forwarder thread
that ships events to the sinks' process), for the forwarder alone, and for the sinks' child
process (viewer.process_host), read from /proc at each action. The stand-in browser
(viewer.stand_in_browser, its own process) receives everything a page would but draws nothing: a
real browser runs on the user's machine, and a headless one here would compete for the same cores.
A fifth mode, burn, separates two causes: the viewer off, and beside the run a process that only
burns, in pure Python, the share of a CPU the sinks' process used in the latest "on" run (or in the
warm-up run). If the two CPUs of this virtual machine competed (shared caches, sibling hardware
threads on the host), the loop would slow down for that alone; what "on" costs beyond "burn" comes
from how the run talks to the sinks.
Writes bench/results/viewer_overhead.json with machine, load, versions and seeds.

    MUJOCO_GL=egl .venv/bin/python bench/bench_viewer_overhead.py [--repeats 3] [--scenario static-easy] \
        [--policy learned]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import platform
import random
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import rerun  # noqa: E402
import viser  # noqa: E402
from benchlib import bootstrap_median_interval, source_commit, stat_cpu_s, viewer_child_stat  # noqa: E402
from tqdm import tqdm  # noqa: E402

from twin.atomic import write_json_atomic  # noqa: E402
from twin.runtime import run_command  # noqa: E402
from viewer.sink import free_port  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "viewer_overhead.json"


def _forwarder_stat() -> str | None:
    thread = next((t for t in threading.enumerate() if t.name == "viewer-forwarder"), None)
    return None if thread is None else f"/proc/self/task/{thread.native_id}/stat"


class ActionClock(io.StringIO):
    """Captures `twin run`'s output and notes the clocks whenever an action's progress line is
    written (on the loop's thread), so start-up and shut-down stay out of the per-action figures."""

    def __init__(self, sinks: bool, browsers: list[subprocess.Popen]) -> None:
        super().__init__()
        self._sinks = sinks
        self._browsers = browsers  # filled by connect_stand_in_browser once the viewer listens
        self._child: str | None = None
        self._forwarder: str | None = None
        self._browser: str | None = None
        self.marks: list[tuple[float, ...]] = []  # (wall, loop CPU, process CPU, forwarder, child, browser)

    def write(self, text: str) -> int:
        if text.startswith("episode ") and " action " in text:
            if self._sinks and not self.marks:  # found once, before the first action's clocks
                self._child, self._forwarder = viewer_child_stat(), _forwarder_stat()
                self._browser = f"/proc/{self._browsers[0].pid}/stat" if self._browsers else None
            wall, loop, process = time.perf_counter(), time.thread_time(), time.process_time()
            stats = (self._forwarder, self._child, self._browser)
            self.marks.append((wall, loop, process, *(stat_cpu_s(stat) if stat else 0.0 for stat in stats)))
        return super().write(text)


def connect_stand_in_browser(port: int, started: list, timeout: float = 120.0) -> None:
    """Once the viewer listens on `port`, start a stand-in browser process on it (into `started`)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        # an HTTP request, as a browser's first: a bare TCP probe makes the server log a traceback
        with contextlib.suppress(OSError), urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=0.5):
            started.append(subprocess.Popen([sys.executable, "-m", "viewer.stand_in_browser", str(port)]))
            return
        time.sleep(0.1)


BURNER = """
import sys, time
duty = float(sys.argv[1])
while True:
    start = time.perf_counter()
    while time.perf_counter() - start < 0.02 * duty:
        sum(range(500))
    time.sleep(0.02 * (1.0 - duty))
"""


@contextlib.contextmanager
def burning(duty: float):
    """A process that keeps `duty` of one CPU busy with pure-Python work while the block runs."""
    burner = subprocess.Popen([sys.executable, "-c", BURNER, f"{min(max(duty, 0.0), 1.0):.4f}"])
    try:
        yield
    finally:
        burner.kill()
        burner.wait()


def run_args(scenario: str, seed: int, viewer: bool, record: bool, record_dir: Path, episodes: int,
             policy: str) -> argparse.Namespace:
    """The arguments of `twin run --mode sim --json` with the Viser viewer (on a free port) and the
    recorder (into `record_dir`) on or off."""
    return argparse.Namespace(
        mode="sim", cell=None, policy=policy, checkpoint=None, scenario=scenario, episodes=episodes,
        seed=seed, json=True, viewer="viser" if viewer else "none", viewer_host="127.0.0.1",
        viewer_port=free_port(), viewer_optional=False,
        record=str(record_dir / f"run_{time.monotonic_ns()}.rrd") if record else None,
    )


def run_once(scenario: str, seed: int, viewer: bool, record: bool, record_dir: Path, episodes: int,
             browser: bool = False, policy: str = "heuristic") -> dict:
    """One `twin run`; returns wall and CPU seconds per action between the first and last action."""
    args = run_args(scenario, seed, viewer, record, record_dir, episodes, policy)
    port = args.viewer_port
    clients: list[subprocess.Popen] = []
    output = ActionClock(viewer or record, clients)
    connector = threading.Thread(target=connect_stand_in_browser, args=(port, clients), daemon=True)
    if browser:
        connector.start()
    with contextlib.redirect_stdout(output):
        run_command(args)  # the loop runs on this thread; the sinks in their own process
    if browser:
        connector.join()
        for client in clients:
            client.wait(timeout=30)  # it ends when the viewer's server stops
    summary = json.loads(output.getvalue().strip().splitlines()[-1])
    first, last = output.marks[0], output.marks[-1]
    intervals = max(1, len(output.marks) - 1)
    per_action = [(b - a) / intervals for a, b in zip(first, last, strict=True)]
    return {"wall_per_action_s": per_action[0], "loop_cpu_per_action_s": per_action[1],
            "cpu_per_action_s": per_action[2], "forwarder_cpu_per_action_s": per_action[3],
            "child_cpu_per_action_s": per_action[4], "browser_cpu_per_action_s": per_action[5],
            "actions": summary["actions"],
            "wall_s": summary["wall_s"]}


# mode -> (Viser viewer, Rerun recording, stand-in browser on the page, CPU burner beside the run)
MODES = {"off": (False, False, False, False), "recorded": (False, True, False, False),
         "on": (True, True, False, False), "watched": (True, True, True, False),
         "burn": (False, False, False, True)}
def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--scenario", default="static-medium")
    parser.add_argument("--episodes", type=int, default=3, help="episodes per run")
    parser.add_argument("--seed", type=int, default=0, help="the runs' scenario seed and the rounds' order")
    parser.add_argument("--policy", choices=["heuristic", "learned"], default="heuristic",
                        help="learned: the main job's default (the shipped model; ~0.1 s more per action)")
    args = parser.parse_args()
    results_path = RESULTS.with_name("viewer_overhead_learned.json") if args.policy == "learned" else RESULTS
    order_rng = random.Random(args.seed)
    runs: dict[str, list[dict]] = {mode: [] for mode in MODES}
    orders: list[list[str]] = []
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as folder, tqdm(total=len(runs) * args.repeats, desc="runs") as bar:
        # warm caches (GL, meshes, imports)
        warm_up = run_once(args.scenario, args.seed, True, True, Path(folder), 1, policy=args.policy)
        for _ in range(args.repeats):
            orders.append(order_rng.sample(list(MODES), len(MODES)))
            for mode in orders[-1]:
                viewer, record, browser, burn = MODES[mode]
                latest_on = runs["on"][-1] if runs["on"] else warm_up
                duty = latest_on["child_cpu_per_action_s"] / latest_on["wall_per_action_s"] if burn else None
                with burning(duty) if duty is not None else contextlib.nullcontext():
                    result = run_once(args.scenario, args.seed, viewer, record, Path(folder), args.episodes,
                                      browser=browser, policy=args.policy)
                if duty is not None:
                    result["burn_duty"] = duty
                runs[mode].append(result)
                bar.update()
    medians = {mode: {key: statistics.median(r[key] for r in results)
                      for key in ("wall_per_action_s", "cpu_per_action_s", "loop_cpu_per_action_s",
                                  "forwarder_cpu_per_action_s", "child_cpu_per_action_s",
                                  "browser_cpu_per_action_s")}
               for mode, results in runs.items()}
    off = medians["off"]
    overhead = {mode: medians[mode]["wall_per_action_s"] / off["wall_per_action_s"] - 1.0 for mode in MODES}
    cpu_overhead = medians["on"]["cpu_per_action_s"] / off["cpu_per_action_s"] - 1.0
    loop_overhead = medians["on"]["loop_cpu_per_action_s"] / off["loop_cpu_per_action_s"] - 1.0
    bootstrap_rng = random.Random(args.seed)
    paired = {}
    for mode in MODES:
        if mode == "off":
            continue
        values = sorted(r["wall_per_action_s"] / o["wall_per_action_s"] - 1.0
                        for r, o in zip(runs[mode], runs["off"], strict=True))  # against its round's off run
        low, high = bootstrap_median_interval(values, bootstrap_rng)
        paired[mode] = {"median": statistics.median(values), "interval_90": [low, high],
                        "min": values[0], "max": values[-1]}
    viewing_modes = ("recorded", "on", "watched")
    result = {
        "benchmark": "viewer_overhead",
        "target": "viewer + recorder overhead < 5 % of step time (wall per action)",
        "scenario": args.scenario, "seed": args.seed, "episodes_per_run": args.episodes,
        "repeats": args.repeats, "policy": args.policy, "round_orders": orders,
        "measured": "from the first to the last action of each run (start-up and shut-down excluded)",
        "medians": medians, "wall_overhead": overhead["on"], "loop_thread_cpu_overhead": loop_overhead,
        "process_cpu_overhead": cpu_overhead, "watched_wall_overhead": overhead["watched"],
        "recorded_wall_overhead": overhead["recorded"], "burn_wall_overhead": overhead["burn"],
        "paired_wall_overhead": paired,
        "meets_target": all(overhead[mode] < 0.05 and paired[mode]["median"] < 0.05
                            for mode in viewing_modes),
        "runs": runs,
        "commit": source_commit(),
        "machine": {"platform": platform.platform(), "processor": platform.processor(),
                    "cpus": os.cpu_count(), "load_average_before": load_before,
                    "load_average": os.getloadavg()},
        "versions": {"python": sys.version.split()[0], "mujoco": mujoco.__version__,
                     "viser": viser.__version__, "rerun": rerun.__version__},
        "notes": "recorded: `--record` only (the sinks' process runs the recorder alone); on: the Viser"
                 " viewer and the recorder, no browser connected (the viewer then draws nothing);"
                 " watched: a stand-in browser (viewer.stand_in_browser) connected. The"
                 " sinks run in a child process (viewer.process_host); the"
                 " run's process keeps the loop and a forwarder thread. The machine is shared (see"
                 " load_average_before / load_average): wall time per action varies by +-10 % between"
                 " identical runs, hence many rounds, a shuffled order and the paired ratios' bootstrap"
                 " interval; process_cpu_overhead is the run's process (loop + forwarder);"
                 " child_cpu_per_action_s is the sinks' process, which competes for the other core;"
                 " browser_cpu_per_action_s the stand-in browser's (a real one would be on the user's"
                 " machine, but this one competes for the same cores)."
                 " burn: the viewer off, and a pure-Python process burning the sinks' process's share"
                 " of a CPU (from the latest on run) beside it: what the sinks' CPU use alone"
                 " would cost the loop if the two CPUs competed.",
    }
    write_json_atomic(results_path, result)
    print(f"wall per action, median over {args.repeats} rounds: off {off['wall_per_action_s'] * 1000:.0f} ms")
    for mode in ("recorded", "on", "watched", "burn"):
        low, high = paired[mode]["interval_90"]
        verdict = "" if mode == "burn" else f"; target < 5 %: {'met' if overhead[mode] < 0.05 else 'NOT met'}"
        wall = medians[mode]["wall_per_action_s"]
        print(f"  {mode:8s} {wall * 1000:.0f} ms: {100 * overhead[mode]:+.1f} %, paired "
              f"{100 * paired[mode]['median']:+.1f} % (90 % interval {100 * low:+.1f} .. {100 * high:+.1f}); "
              f"sinks' process {medians[mode]['child_cpu_per_action_s'] * 1000:.0f} ms CPU/action, forwarder "
              f"{medians[mode]['forwarder_cpu_per_action_s'] * 1000:.1f} ms{verdict}")
    print(f"  loop-thread CPU (on) {100 * loop_overhead:+.1f} %, run's process CPU (on) "
          f"{100 * cpu_overhead:+.1f} %, stand-in browser "
          f"{medians['watched']['browser_cpu_per_action_s'] * 1000:.0f} ms CPU/action")
    print(f"wrote {results_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
