"""Overhead of watching a run: `twin run` step time with the Viser viewer and the Rerun recorder on,
against the same run with neither. Target (issue 5): under 5 % of step time.

Not a test. Runs the heuristic policy (or, with --policy learned, the main job's shipped model; results
then in viewer_overhead_learned.json) on the simulated cell (`twin.runtime.run_command`, exactly
what `twin run` does) for --repeats interleaved rounds (off; on with nobody watching; watched: on
with a stand-in browser connected to the Viser viewer) of --episodes episodes with the same seed,
and compares the median wall time per action between each run's first and last action (so the
viewer's start-up, ~3 s once per run for its process, is left out). CPU time per action is
reported for the loop's own thread, for the whole run process (the loop plus the forwarder thread
that ships events to the sinks' process), for the forwarder alone, and for the sinks' child
process (viewer.process_host), read from /proc at each action. The stand-in browser
(viewer.stand_in_browser, its own process) receives everything a page would but draws nothing: a
real browser runs on the user's machine, and a headless one here would compete for the same cores.
A fourth mode, burn, separates two causes: the viewer off, and beside the run a process that only
burns, in pure Python, the share of a CPU the sinks' process used in that round's "on" run. If the
two CPUs of this virtual machine competed (shared caches, sibling hardware threads on the host), the
loop would slow down for that alone; what "on" costs beyond "burn" comes from how the run talks to
the sinks.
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
from benchlib import source_commit  # noqa: E402
from tqdm import tqdm  # noqa: E402

from twin.atomic import write_json_atomic  # noqa: E402
from twin.runtime import run_command  # noqa: E402
from viewer.sinks import free_port  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "viewer_overhead.json"


CLOCK_TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")


def _stat_cpu_s(stat_path: str) -> float:
    """utime + stime of a process or thread from its /proc stat file."""
    with open(stat_path) as stat:
        fields = stat.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) * CLOCK_TICK_S


def _viewer_child_stat() -> str | None:
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                cmdline = (entry / "cmdline").read_bytes()
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
            if ppid == os.getpid() and b"viewer.sink_child" in cmdline:
                return str(entry / "stat")
    return None


def _forwarder_stat() -> str | None:
    thread = next((t for t in threading.enumerate() if t.name == "viewer-forwarder"), None)
    return None if thread is None else f"/proc/self/task/{thread.native_id}/stat"


class ActionClock(io.StringIO):
    """Captures `twin run`'s output and notes the clocks whenever an action's progress line is
    written (on the loop's thread), so start-up and shut-down stay out of the per-action figures."""

    def __init__(self, watch: bool, browsers: list[subprocess.Popen]) -> None:
        super().__init__()
        self._watch = watch
        self._browsers = browsers  # filled by _connect_stand_in_browser once the viewer listens
        self._child: str | None = None
        self._forwarder: str | None = None
        self._browser: str | None = None
        self.marks: list[tuple[float, ...]] = []  # (wall, loop CPU, process CPU, forwarder, child, browser)

    def write(self, text: str) -> int:
        if text.startswith("episode ") and " action " in text:
            wall, loop, process = time.perf_counter(), time.thread_time(), time.process_time()
            if self._watch and not self.marks:  # found once, at the first action
                self._child, self._forwarder = _viewer_child_stat(), _forwarder_stat()
                self._browser = f"/proc/{self._browsers[0].pid}/stat" if self._browsers else None
            stats = (self._forwarder, self._child, self._browser)
            self.marks.append((wall, loop, process, *(_stat_cpu_s(stat) if stat else 0.0 for stat in stats)))
        return super().write(text)


def _connect_stand_in_browser(port: int, started: list, timeout: float = 120.0) -> None:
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


def run_once(scenario: str, seed: int, watch: bool, record_dir: Path, episodes: int,
             browser: bool = False, policy: str = "heuristic") -> dict:
    """One `twin run`; returns wall and CPU seconds per action between the first and last action."""
    port = free_port()
    args = argparse.Namespace(
        mode="sim", cell=None, policy=policy, checkpoint=None, scenario=scenario, episodes=episodes,
        seed=seed, json=True, viewer="viser" if watch else "none", viewer_host="127.0.0.1",
        viewer_port=port, viewer_optional=False,
        record=str(record_dir / f"run_{time.monotonic_ns()}.rrd") if watch else None,
    )
    clients: list[subprocess.Popen] = []
    output = ActionClock(watch, clients)
    connector = threading.Thread(target=_connect_stand_in_browser, args=(port, clients), daemon=True)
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


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--scenario", default="static-medium")
    parser.add_argument("--episodes", type=int, default=3, help="episodes per run")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--policy", choices=["heuristic", "learned"], default="heuristic",
                        help="learned: the main job's default (the shipped model; ~0.1 s more per action)")
    args = parser.parse_args()
    results_path = RESULTS.with_name("viewer_overhead_learned.json") if args.policy == "learned" else RESULTS
    runs: dict[str, list[dict]] = {"off": [], "on": [], "watched": [], "burn": []}
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as folder, tqdm(total=len(runs) * args.repeats, desc="runs") as bar:
        # warm caches (GL, meshes, imports)
        run_once(args.scenario, args.seed, True, Path(folder), 1, policy=args.policy)
        for _ in range(args.repeats):
            for mode in runs:
                duty = None
                if mode == "burn":  # the share of a CPU the sinks' process used in this round's on run
                    duty = runs["on"][-1]["child_cpu_per_action_s"] / runs["on"][-1]["wall_per_action_s"]
                with burning(duty) if duty is not None else contextlib.nullcontext():
                    result = run_once(args.scenario, args.seed, mode in ("on", "watched"), Path(folder),
                                      args.episodes, browser=mode == "watched", policy=args.policy)
                if duty is not None:
                    result["burn_duty"] = duty
                runs[mode].append(result)
                bar.update()
    medians = {mode: {key: statistics.median(r[key] for r in results)
                      for key in ("wall_per_action_s", "cpu_per_action_s", "loop_cpu_per_action_s",
                                  "forwarder_cpu_per_action_s", "child_cpu_per_action_s",
                                  "browser_cpu_per_action_s")}
               for mode, results in runs.items()}
    wall_overhead = medians["on"]["wall_per_action_s"] / medians["off"]["wall_per_action_s"] - 1.0
    cpu_overhead = medians["on"]["cpu_per_action_s"] / medians["off"]["cpu_per_action_s"] - 1.0
    loop_overhead = medians["on"]["loop_cpu_per_action_s"] / medians["off"]["loop_cpu_per_action_s"] - 1.0
    watched_overhead = medians["watched"]["wall_per_action_s"] / medians["off"]["wall_per_action_s"] - 1.0
    burn_overhead = medians["burn"]["wall_per_action_s"] / medians["off"]["wall_per_action_s"] - 1.0
    paired = {mode: sorted(r["wall_per_action_s"] / o["wall_per_action_s"] - 1.0
                           for r, o in zip(runs[mode], runs["off"], strict=True))
              for mode in ("on", "watched", "burn")}  # each run against the off run of its own round
    result = {
        "benchmark": "viewer_overhead",
        "target": "viewer + recorder overhead < 5 % of step time (wall per action)",
        "scenario": args.scenario, "seed": args.seed, "episodes_per_run": args.episodes,
        "repeats": args.repeats, "policy": args.policy,
        "measured": "from the first to the last action of each run (start-up and shut-down excluded)",
        "medians": medians, "wall_overhead": wall_overhead, "loop_thread_cpu_overhead": loop_overhead,
        "process_cpu_overhead": cpu_overhead, "watched_wall_overhead": watched_overhead,
        "burn_wall_overhead": burn_overhead,
        "paired_wall_overhead": {mode: {"median": statistics.median(values), "min": values[0],
                                        "max": values[-1]} for mode, values in paired.items()},
        "meets_target": wall_overhead < 0.05 and watched_overhead < 0.05, "runs": runs,
        "commit": source_commit(),
        "machine": {"platform": platform.platform(), "processor": platform.processor(),
                    "cpus": os.cpu_count(), "load_average_before": load_before,
                    "load_average": os.getloadavg()},
        "versions": {"python": sys.version.split()[0], "mujoco": mujoco.__version__,
                     "viser": viser.__version__, "rerun": rerun.__version__},
        "notes": "on: no browser connected (the Viser viewer then draws nothing; the recorder records"
                 " everything); watched: a stand-in browser (viewer.stand_in_browser) connected. The"
                 " sinks run in a child process (viewer.process_host); the"
                 " run's process keeps the loop and a forwarder thread. The machine is shared (see"
                 " load_average_before / load_average): wall time per action varies by +-20 % between"
                 " identical runs, so loop_thread_cpu_overhead (work added to the loop's own thread) is"
                 " the steadier figure; process_cpu_overhead is the run's process (loop + forwarder);"
                 " child_cpu_per_action_s is the sinks' process, which competes for the other core;"
                 " browser_cpu_per_action_s the stand-in browser's (a real one would be on the user's"
                 " machine, but this one competes for the same cores)."
                 " burn: the viewer off, and a pure-Python process burning the sinks' process's share"
                 " of a CPU (from the same round's on run) beside it: what the sinks' CPU use alone"
                 " would cost the loop if the two CPUs competed; on minus burn is the cost of talking"
                 " to the sinks.",
    }
    write_json_atomic(results_path, result)
    off, on = medians["off"]["wall_per_action_s"], medians["on"]["wall_per_action_s"]
    verdict, watched_verdict = ("met" if overhead < 0.05 else "NOT met"
                                for overhead in (wall_overhead, watched_overhead))
    child = medians["on"]["child_cpu_per_action_s"]
    watched_child = medians["watched"]["child_cpu_per_action_s"]
    browser = medians["watched"]["browser_cpu_per_action_s"]
    forwarder = medians["on"]["forwarder_cpu_per_action_s"]
    print(f"wall per action: off {off * 1000:.0f} ms, on {on * 1000:.0f} ms -> overhead "
          f"{100 * wall_overhead:+.1f} %; loop-thread CPU {100 * loop_overhead:+.1f} %, "
          f"process CPU {100 * cpu_overhead:+.1f} % (forwarder {forwarder * 1000:.1f} ms/action); "
          f"sinks' process {child * 1000:.0f} ms CPU/action; target < 5 %: {verdict}")
    print(f"on against the off run of the same round: median {100 * statistics.median(paired['on']):+.1f} % "
          f"({100 * paired['on'][0]:+.1f} .. {100 * paired['on'][-1]:+.1f} %)")
    print(f"watched by a (stand-in) browser: wall overhead {100 * watched_overhead:+.1f} %, sinks' process "
          f"{watched_child * 1000:.0f} ms CPU/action, stand-in browser {browser * 1000:.0f} ms CPU/action; "
          f"target < 5 %: {watched_verdict}")
    print(f"a pure-Python process burning the sinks' share of a CPU beside the run (viewer off): "
          f"wall overhead {100 * burn_overhead:+.1f} %")
    print(f"wrote {results_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
