"""What the viewer and recorder cost the loop's step time, measured step by step: two identical
simulated cells in one `twin run` process take the same primitive in turn, one cell feeding the
sinks and one silent, in an order drawn anew for every primitive.

Not a test. This machine's speed drifts by more than the 5 % target (issue 5) over seconds: whole
runs compared, or whole episodes paired (seconds apart: one pair's ratio ranged -30 .. +40 %, an A/A
check of 24 pairs read +6.9 %), said little. Here a pair is two
`CellEnv.step` calls of the same primitive (the motion and the observation after it, ~0.4 s each)
back to back. Both cells are built alike (twin.sim.cell_env, same seed) and stay identical, since
an episode is a pure function of scenario, seed and primitives: a pair whose outcomes differ is
reported and ends the episode. The policy decides once per pair, on the fed cell's observation.
What the run publishes between steps (the outcome, the observation, the next decision) goes out
just before the fed cell's step, so that the forwarder and the sinks handle it during that step, as
in a run (at fb256ec and 392b062 it went out between the pairs, and the forwarder's sending fell in
whichever cell stepped first: those runs undercount). Each episode's two resets are timed the same
way. Silent: the bus drops every event, the silent cell's arm builds no joint states, and the sinks'
child process is stopped (SIGSTOP), so its work on the fed steps' events waits for the next fed
step, as in a run it overlaps the next action. Watched: a stand-in browser (its own process, kept to
the last CPU) reads everything the page would. `--aa`: both cells silent, what the bench itself
reads as overhead.

What it leaves out: the two cells share one heap, so what the fed cell's retained events do to
where the silent cell's arrays land is in both arms; the decisions (taken once per pair); and the
sinks' start. Figures: the median of the pairs' ratios with a bootstrap 90 % interval, the
ratio of the arms' totals, and the same for the loop thread's CPU time, for steps and for resets.
Results in bench/results/viewer_steps.json: every run's figures (not its samples).

    MUJOCO_GL=egl .venv/bin/python bench/bench_viewer_steps.py --sinks recorded|on|watched \\
        [--pairs 200] [--policy heuristic|learned] [--seed N] [--aa]
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import json
import os
import random
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from benchlib import (  # noqa: E402
    RESULTS_DIR,
    bootstrap_median_interval,
    file_lock,
    provenance,
    source_commit,
    stat_cpu_s,
)
from tqdm import tqdm  # noqa: E402

from twin.atomic import write_json_atomic  # noqa: E402
from twin.config import load_cell_config  # noqa: E402
from twin.events import Event, EventBus, OutcomeEvent  # noqa: E402
from twin.metrics import action_limit  # noqa: E402
from twin.runtime import RunControl, RunSettings, build_sim_run  # noqa: E402
from twin.sim.cell_env import sim_cell_env  # noqa: E402
from viewer.sink import SinkRequest, free_port  # noqa: E402
from viewer.sinks import SinkLauncher  # noqa: E402

RESULTS = RESULTS_DIR / "viewer_steps.json"
ARMS = ("fed", "silent")
CHILD_GONE = "the sinks' process ended during the run: its figures would be wrong"
# sinks setting -> (Viser viewer, stand-in browser on the page); every setting records
SINKS = {"recorded": (False, False), "on": (True, False), "watched": (True, True)}
SIDE_THREADS = ("viewer-forwarder", "viewer-listener")  # the run's own threads that work for the sinks
STAND_IN_BROWSER = Path(__file__).resolve().parents[1] / "tests" / "tools" / "stand_in_browser.py"


def sink_launcher(viewer: bool, record_dir: Path) -> SinkLauncher:
    """The recorder (into `record_dir`), with the Viser viewer on a free port or without."""
    return SinkLauncher(SinkRequest(viewer="viser" if viewer else "none", port=free_port(),
                                    record=str(record_dir / f"run_{time.monotonic_ns()}.rrd")))


class GatedBus(EventBus):
    """An EventBus that publishes only while `open`."""

    def __init__(self) -> None:
        super().__init__()
        self.open = True

    def publish(self, event: Event) -> None:
        if self.open:
            super().publish(event)


def side_threads_cpu_s() -> float:
    """CPU time so far of this process's SIDE_THREADS (each thread's own CPU clock)."""
    total = 0.0
    for thread in threading.enumerate():
        if thread.name in SIDE_THREADS and thread.ident is not None:
            with contextlib.suppress(OSError):  # a thread that just ended
                total += time.clock_gettime(time.pthread_getcpuclockid(thread.ident))
    return total


@contextlib.contextmanager
def stopped(pid: int):
    """The process `pid` stopped (SIGSTOP) while the block runs."""
    os.kill(pid, signal.SIGSTOP)
    try:
        yield
    finally:
        os.kill(pid, signal.SIGCONT)


def watch(port: int, clients: list, timeout: float = 120.0) -> None:
    """A stand-in browser process on the viewer at `port` (appended to `clients`) once it listens,
    kept to the last CPU, off the loop's where there are two: a real browser runs on the user's
    machine (or on cores of its own), and its work is not the viewer's."""
    deadline = time.monotonic() + timeout
    while not clients and time.monotonic() < deadline:
        # an HTTP request, as a browser's first: a bare TCP probe makes the server log a traceback
        with contextlib.suppress(OSError), urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=0.5):
            clients.append(subprocess.Popen([sys.executable, str(STAND_IN_BROWSER), str(port)]))
        time.sleep(0.1)
    if not clients:
        raise SystemExit(f"the viewer on port {port} did not answer: no stand-in browser")
    cpus = os.sched_getaffinity(0)
    if len(cpus) >= 2:
        os.sched_setaffinity(clients[0].pid, {max(cpus)})


class Arms:
    """Runs a call in an arm: fed (the bus open, the child running) or silent (the bus closed, the
    child stopped; with `aa`, fed is run that way too), timing it on the loop thread."""

    def __init__(self, run, bus: GatedBus, pid: int, aa: bool) -> None:
        self._run, self._bus, self._pid, self._aa = run, bus, pid, aa
        self._child_stat = f"/proc/{pid}/stat"

    def timed(self, arm: str, call) -> tuple[dict, object]:
        """`call()` in `arm`: its wall and CPU seconds, the child's CPU seconds meanwhile, its result."""
        fed = arm == "fed"
        self._bus.open = fed
        try:
            with contextlib.nullcontext() if fed and not self._aa else stopped(self._pid):
                child, side = stat_cpu_s(self._child_stat), side_threads_cpu_s()
                wall, cpu = time.perf_counter(), time.thread_time()
                result = call()
                figures = {"wall_s": time.perf_counter() - wall, "cpu_s": time.thread_time() - cpu,
                           "child_cpu_s": stat_cpu_s(self._child_stat) - child,
                           "side_cpu_s": side_threads_cpu_s() - side}
        except ProcessLookupError:
            raise SystemExit(CHILD_GONE) from None
        finally:
            self._bus.open = True
        if not self._run.sinks[0].alive:
            raise SystemExit(CHILD_GONE)
        return figures, result


def same_scene(a, b) -> bool:
    """The two cells' observations are the same (the cells are still identical)."""
    return a.heightmaps.depth.tobytes() == b.heightmaps.depth.tobytes()


def same_outcome(a, b) -> bool:
    """The two cells' steps ended alike."""
    return (a.outcome.success == b.outcome.success and a.outcome.reward == b.outcome.reward
            and a.done == b.done and same_scene(a.observation, b.observation))


def run_pairs(run, silent_env, arms: Arms, pairs: int, seed: int) -> tuple[list[dict], list[dict], int]:
    """Episodes (seed, seed + 1, ...) on both cells until `pairs` primitives were stepped in both;
    returns the step pairs, the reset pairs (each episode's scene built in both cells) and how many
    episodes ended on cells that differed. What the runner publishes between steps (the outcome,
    the observation, the next decision) goes out just before the fed cell's next step or reset, so
    that the forwarder and the sinks work on it during that call, as they do in a run."""
    runner, rng = run.runner, random.Random(seed)
    envs = {"fed": runner.env, "silent": silent_env}
    steps, resets, diverged, episode = [], [], 0, 0
    unpublished: list = []  # the runner's publish calls since the fed cell's last step

    def in_turn(calls: dict) -> tuple[dict, dict]:
        """Each arm's call, in a random order; the unpublished events go out before the fed one."""
        figures, results = {}, {}
        for arm in rng.sample(ARMS, 2):
            if arm == "fed":
                for publish in unpublished:
                    publish()
                unpublished.clear()
            figures[arm], results[arm] = arms.timed(arm, calls[arm])
        return figures, results

    progress = tqdm(total=pairs, desc="pairs")
    while len(steps) < pairs:
        reset, observations = in_turn({arm: functools.partial(envs[arm].reset, run.scenario, seed + episode)
                                       for arm in ARMS})
        if not same_scene(observations["fed"], observations["silent"]):
            raise SystemExit(f"episode {seed + episode}: the two cells' scenes differ at reset")
        resets.append(reset)
        observation = observations["fed"]
        unpublished.append(functools.partial(runner._publish_observation, observation, episode))
        for _ in range(action_limit(runner.env.n_objects)):
            decision = runner.policy.decide(observation.heightmaps)
            unpublished.append(functools.partial(runner._publish_decision, decision, episode))

            pair, results = in_turn({arm: functools.partial(envs[arm].step, decision.primitive)
                                     for arm in ARMS})
            fed_result = results["fed"]
            runner.control.record_action()
            unpublished += [
                functools.partial(runner.bus.publish, OutcomeEvent(runner.control.step_count, episode,
                                                                   fed_result.outcome, None)),
                functools.partial(runner._publish_observation, fed_result.observation, episode)]
            if not same_outcome(fed_result, results["silent"]):
                diverged += 1
                break
            steps.append(pair)
            progress.update(1)
            observation = fed_result.observation
            if fed_result.done or len(steps) >= pairs:
                break
        episode += 1
    progress.close()
    return steps, resets, diverged


def figures_of(pairs: list[dict], rng: random.Random) -> dict:
    """fed against silent over `pairs`: wall and loop CPU, median ratio (with interval) and totals."""
    out = {}
    for clock in ("wall_s", "cpu_s"):
        ratios = sorted(p["fed"][clock] / p["silent"][clock] - 1.0 for p in pairs)
        low, high = bootstrap_median_interval(ratios, rng)
        total = sum(p["fed"][clock] for p in pairs) / sum(p["silent"][clock] for p in pairs) - 1.0
        out[clock.removesuffix("_s")] = {"median_overhead": statistics.median(ratios),
                                          "interval_90": [low, high], "total_overhead": total}
    out["silent_wall_s"] = statistics.median(p["silent"]["wall_s"] for p in pairs)
    out["child_cpu_per_fed_s"] = statistics.median(p["fed"]["child_cpu_s"] for p in pairs)
    out["side_threads_cpu_per_fed_s"] = statistics.median(p["fed"]["side_cpu_s"] for p in pairs)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sinks", choices=list(SINKS), default="on")
    parser.add_argument("--pairs", type=int, default=200, help="primitives stepped in both cells")
    parser.add_argument("--scenario", default="static-medium")
    parser.add_argument("--seed", type=int, default=0, help="the first episode's seed; also the order's")
    parser.add_argument("--policy", choices=["heuristic", "learned"], default="heuristic")
    parser.add_argument("--aa", action="store_true",
                        help="an A/A check: both cells silent (what the bench itself reads as overhead)")
    args = parser.parse_args()
    if args.pairs < 10:
        parser.error(f"--pairs {args.pairs}: expected at least 10")
    commit = source_commit()
    viewer, browser = SINKS[args.sinks]
    with tempfile.TemporaryDirectory() as folder:
        settings = RunSettings(policy=args.policy, scenario=args.scenario, seed=args.seed)
        sinks = sink_launcher(viewer, Path(folder))
        bus = GatedBus()
        run = build_sim_run(settings, bus, RunControl(), sinks)
        silent_env = sim_cell_env(load_cell_config(settings.cell), args.seed)
        clients: list = []
        try:
            if browser:
                watch(sinks.request.port, clients)
            if args.aa:  # the "fed" cell silent too: no states, nothing published, the child stopped
                run.runner.env.robot.on_state = None
                bus.publish = lambda event: None
            arms = Arms(run, bus, run.sinks[0].pid, args.aa)
            with open(os.devnull, "w") as devnull, contextlib.redirect_stdout(devnull):
                pairs, resets, diverged = run_pairs(run, silent_env, arms, args.pairs, args.seed)
        finally:
            run.close()
            for client in clients:
                client.wait(timeout=30)
    figures_rng = random.Random(args.seed)
    figures, reset_figures = figures_of(pairs, figures_rng), figures_of(resets, figures_rng)
    wall, cpu = figures["wall"], figures["cpu"]
    entry = {"sinks": args.sinks, "policy": args.policy, "scenario": args.scenario, "seed": args.seed,
             "pairs": len(pairs), "diverged_episodes": diverged, "aa": args.aa, "figures": figures,
             "reset_figures": reset_figures,
             "meets_target": max(wall["median_overhead"], wall["total_overhead"]) < 0.05,
             "commit": commit, **provenance(),
             "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    with file_lock(RESULTS):
        results = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
        results.setdefault(f"{args.sinks}/{args.policy}", []).append(entry)
        write_json_atomic(RESULTS, results)
    label = "A/A (both silent)" if args.aa else "fed vs silent"
    print(f"{args.sinks} ({args.policy}), {label} over {len(pairs)} steps ({diverged} episodes diverged): "
          f"step wall {100 * wall['median_overhead']:+.1f} % (90 % interval "
          f"{100 * wall['interval_90'][0]:+.1f} .. {100 * wall['interval_90'][1]:+.1f}), "
          f"totals {100 * wall['total_overhead']:+.1f} %; loop CPU {100 * cpu['median_overhead']:+.1f} % "
          f"({100 * cpu['interval_90'][0]:+.1f} .. {100 * cpu['interval_90'][1]:+.1f}); "
          f"silent step {1000 * figures['silent_wall_s']:.0f} ms, "
          f"child {1000 * figures['child_cpu_per_fed_s']:.0f} ms CPU per fed step; "
          f"resets ({len(resets)}): {100 * reset_figures['wall']['median_overhead']:+.1f} % "
          f"({100 * reset_figures['wall']['interval_90'][0]:+.1f} .. "
          f"{100 * reset_figures['wall']['interval_90'][1]:+.1f}), silent "
          f"{1000 * reset_figures['silent_wall_s']:.0f} ms; wrote {RESULTS}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
