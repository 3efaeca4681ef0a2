"""What the viewer and recorder cost the loop, measured episode by episode inside one `twin run`:
the same episode (same seed, so the same scene, actions and outcomes) runs twice in a row, once with
its events going to the sinks and once with the sinks silent, in an order drawn anew for each pair.

Not a test. bench_viewer_overhead compares whole runs, ~20 s each, and this machine's speed drifts
by +-10-20 % between them (a pure-Python loop's rate moves ~10 % between 3-s windows with no steal
reported), which is more than the 5 % target (issue 5). Pairing two episodes that follow each
other (static-medium: ~6 actions, ~2 s each) cancels the slower part of that drift. Silent means
the run's EventBus drops every event at `publish` and the sim arm builds no joint states (the loop
does nothing for the sinks), and the sinks' child process is stopped (SIGSTOP) after it finished
the previous episode's work, so it uses no CPU at all. Optional arms: --idle keeps the child
running, nothing published (Viser's server ticks, nobody fed): what an idle viewer costs; --sent
publishes and forwards everything while the child is stopped (the run's process does all its
share, the child none of its work until the episode ends; an episode's events fit the channel's
ring): which side's work costs.

Watched: a stand-in browser (viewer.stand_in_browser, its own process) reads everything the page
would; it keeps to the sinks' CPU, off the loop's (a real browser runs on the user's machine, or on
cores of its own; left anywhere, it ran beside the loop too), and its CPU per action is reported.

What it leaves out, and bench_viewer_overhead keeps: the sinks' start (~3 s once per run), and
an idle forwarder thread (blocked on its queue) present in every arm. Each arm's episode is timed
from reset to its end (wall and the loop thread's CPU per action); a pair whose arms took
different actions (the simulation must be deterministic) is reported and left out. Also per
action: the loop thread's voluntary switches (nearly all waits for the GIL, which the run's other
threads hold) and the CPU of the run's forwarder and listener threads, the sinks' share in the run's
own process. Figures: the
median of the pairs' ratios with a bootstrap 90 % interval, and the ratio of the arms' total times.
Results in bench/results/viewer_interleaved.json: every run, listed by sinks setting and policy
(the figures move by a few % between runs, so quote several).

    MUJOCO_GL=egl .venv/bin/python bench/bench_viewer_interleaved.py --sinks recorded|on|watched \\
        [--pairs 40] [--policy heuristic|learned] [--idle] [--sent]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import random
import resource
import signal
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from bench_viewer_overhead import connect_stand_in_browser, run_args  # noqa: E402
from benchlib import (  # noqa: E402
    RESULTS_DIR,
    bootstrap_median_interval,
    file_lock,
    provenance,
    source_commit,
    stat_cpu_s,
    steal_s,
)
from tqdm import tqdm  # noqa: E402

from twin.atomic import write_json_atomic  # noqa: E402
from twin.events import Event, EventBus  # noqa: E402
from twin.runtime import RunControl, build_sim_run  # noqa: E402
from viewer.placement import sinks_cpus  # noqa: E402

RESULTS = RESULTS_DIR / "viewer_interleaved.json"
# After an episode with the sinks fed, time for the child to finish its work on the last events
# before the next episode starts (its lag is ~0.1 s): that work belongs to the fed episode.
DRAIN_S = 0.5
SENT_DRAIN_S = 2.0  # ... and after a sent episode, for the child to work through all of it
PHASES = ("decide", "step", "observe")  # the loop's calls timed (observe runs inside step too)
STEAL = "loop_cpus_steal_per_action_s"  # recorded since 2026-12-19; older runs lack it
# the loop thread's kernel CPU, page faults and involuntary context switches (recorded since 2026-12-19 late)
SYSTEM, FAULTS, SWITCHES = ("loop_system_cpu_per_action_s", "loop_minor_faults_per_action",
                            "loop_involuntary_switches_per_action")
# since 2026-12-20: the loop thread's voluntary switches (mostly waits for the GIL) and the CPU of the
# run's own threads that work for the sinks (viewer.process_host's forwarder and listener)
WAITS, SIDE = "loop_voluntary_switches_per_action", "side_threads_cpu_per_action_s"
SIDE_THREADS = ("viewer-forwarder", "viewer-listener")
PHASE_KEYS = [f"{phase}_{clock}_per_action_s" for phase in PHASES for clock in ("wall", "cpu")]
# sinks setting -> (Viser viewer, Rerun recording, stand-in browser on the page)
SINKS = {"recorded": (False, True, False), "on": (True, True, False), "watched": (True, True, True)}


class PhaseClocks:
    """The loop's wall and CPU time inside a few of its calls (decide, step, observe), by name: where
    a fed episode's extra time goes."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}

    def wrap(self, owner: object, method: str) -> None:
        """Time `owner.method` from now on (an instance attribute shadows the class's method)."""
        inner = getattr(owner, method)

        def timed(*args, **kwargs):
            wall, cpu = time.perf_counter(), time.thread_time()
            try:
                return inner(*args, **kwargs)
            finally:
                for clock, started in (("wall", wall), ("cpu", cpu)):
                    key = f"{method}_{clock}_s"
                    now = time.perf_counter() if clock == "wall" else time.thread_time()
                    self.seconds[key] = self.seconds.get(key, 0.0) + now - started

        setattr(owner, method, timed)

    def since(self, before: dict[str, float], actions: int) -> dict[str, float]:
        """Seconds per action in each call since the snapshot `before` (a copy of `seconds`)."""
        return {key.removesuffix("_s") + "_per_action_s": (value - before.get(key, 0.0)) / actions
                for key, value in self.seconds.items()}


class GatedBus(EventBus):
    """An EventBus that publishes only while `open`, and counts the loop's CPU time spent in
    `publish` (handing events to the forwarder, writing joint states into their ring)."""

    def __init__(self) -> None:
        super().__init__()
        self.open = True
        self.publish_cpu_s = 0.0

    def publish(self, event: Event) -> None:
        if self.open:
            started = time.thread_time()
            super().publish(event)
            self.publish_cpu_s += time.thread_time() - started


def side_threads_cpu_s() -> float:
    """CPU time so far of this process's SIDE_THREADS (each thread's own CPU clock)."""
    total = 0.0
    for thread in threading.enumerate():
        if thread.name in SIDE_THREADS and thread.ident is not None:
            with contextlib.suppress(OSError):  # a thread that just ended
                total += time.clock_gettime(time.pthread_getcpuclockid(thread.ident))
    return total


def watch_beside_the_sinks(port: int, clients: list) -> None:
    """A stand-in browser on the viewer at `port` (appended to `clients`), kept to the sinks' CPU,
    off the loop's: a real browser runs on the user's machine (or on cores of its own), and its
    work is not the viewer's."""
    connect_stand_in_browser(port, clients)
    if not clients:
        raise SystemExit(f"the viewer on port {port} did not answer: no stand-in browser")
    os.sched_setaffinity(clients[0].pid, sinks_cpus())


def timed_episode(run, bus: GatedBus, phases: PhaseClocks, seed: int, episode: int, child_stat: str,
                  browser_stat: str | None) -> dict:
    """Run one episode; its wall and loop-thread CPU per action (and of that, in publishing and in
    the loop's main calls), the hypervisor's steal on the CPUs the loop steps on, the child's CPU,
    its actions."""
    loop_cpus = os.sched_getaffinity(0) - sinks_cpus()
    wall, loop, publish = time.perf_counter(), time.thread_time(), bus.publish_cpu_s
    child, before, steal = stat_cpu_s(child_stat), dict(phases.seconds), steal_s(loop_cpus)
    browser = stat_cpu_s(browser_stat) if browser_stat else 0.0
    usage, side = resource.getrusage(resource.RUSAGE_THREAD), side_threads_cpu_s()
    trial = run.runner.run_episode(run.scenario, seed, episode)
    actions = max(1, trial.actions)
    used = resource.getrusage(resource.RUSAGE_THREAD)
    return {"seed": seed, "actions": trial.actions,
            "wall_per_action_s": (time.perf_counter() - wall) / actions,
            "loop_cpu_per_action_s": (time.thread_time() - loop) / actions,
            SYSTEM: (used.ru_stime - usage.ru_stime) / actions,
            FAULTS: (used.ru_minflt - usage.ru_minflt) / actions,
            SWITCHES: (used.ru_nivcsw - usage.ru_nivcsw) / actions,
            WAITS: (used.ru_nvcsw - usage.ru_nvcsw) / actions,
            SIDE: (side_threads_cpu_s() - side) / actions,
            "publish_cpu_per_action_s": (bus.publish_cpu_s - publish) / actions,
            "loop_cpus_steal_per_action_s": (steal_s(loop_cpus) - steal) / actions,
            **phases.since(before, actions),
            "child_cpu_s": stat_cpu_s(child_stat) - child,
            "browser_cpu_s": stat_cpu_s(browser_stat) - browser if browser_stat else 0.0}


def feed(run, fed: bool) -> None:
    """Feed the sinks from now on, or not: closed, the run's GatedBus drops every event at
    `publish` and the sim arm builds no joint states (the loop does nothing for the sinks)."""
    run.runner.bus.open = fed
    run.runner.env.robot.on_state = run.runner.bus.publish if fed else None


@contextlib.contextmanager
def stopped(pid: int):
    """The process `pid` stopped (SIGSTOP) while the block runs."""
    os.kill(pid, signal.SIGSTOP)
    try:
        yield
    finally:
        os.kill(pid, signal.SIGCONT)


def arm_episode(run, bus: GatedBus, phases: PhaseClocks, arm: str, seed: int, episode: int, pid: int,
                browser: int | None = None) -> dict:
    """One episode in `arm`: fed (events to the sinks), idle (nothing published: the bus closed and
    the sim arm builds no joint states), silent (idle, and the child stopped) or sent (fed, and the
    child stopped)."""
    feed(run, arm in ("fed", "sent"))
    with stopped(pid) if arm in ("silent", "sent") else contextlib.nullcontext():
        result = timed_episode(run, bus, phases, seed, episode, f"/proc/{pid}/stat",
                               f"/proc/{browser}/stat" if browser else None)
    feed(run, True)
    time.sleep(SENT_DRAIN_S if arm == "sent" else DRAIN_S)
    return result


def paired_figures(pairs: list[dict], arm: str, rng: random.Random) -> dict:
    """`arm` against silent over the pairs that took the same actions in every arm."""
    valid = [p for p in pairs if len({p[a]["actions"] for a in p}) == 1]
    ratios = sorted(p[arm]["wall_per_action_s"] / p["silent"]["wall_per_action_s"] - 1.0 for p in valid)
    loop = sorted(p[arm]["loop_cpu_per_action_s"] / p["silent"]["loop_cpu_per_action_s"] - 1.0
                  for p in valid)
    total = (sum(p[arm]["wall_per_action_s"] * p[arm]["actions"] for p in valid)
             / sum(p["silent"]["wall_per_action_s"] * p["silent"]["actions"] for p in valid) - 1.0)
    low, high = bootstrap_median_interval(ratios, rng)
    return {"pairs": len(valid), "diverged": len(pairs) - len(valid),
            "median_wall_overhead": statistics.median(ratios), "interval_90": [low, high],
            "total_wall_overhead": total, "median_loop_cpu_overhead": statistics.median(loop),
            "publish_cpu_share": statistics.median(p[arm]["publish_cpu_per_action_s"]
                                                   / p["silent"]["wall_per_action_s"] for p in valid),
            "child_cpu_per_action_s": statistics.median(p[arm]["child_cpu_s"] / max(1, p[arm]["actions"])
                                                        for p in valid),
            "browser_cpu_per_action_s": statistics.median(p[arm].get("browser_cpu_s", 0.0)
                                                          / max(1, p[arm]["actions"]) for p in valid),
            **({"steal_overhead": statistics.median(
                (p[arm][STEAL] - p["silent"][STEAL]) / p["silent"]["wall_per_action_s"] for p in valid)}
               if all(STEAL in p[a] for p in valid for a in (arm, "silent")) else {}),
            **({"system_cpu_overhead": statistics.median(
                (p[arm][SYSTEM] - p["silent"][SYSTEM]) / p["silent"]["wall_per_action_s"] for p in valid),
                "extra_minor_faults_per_action": statistics.median(p[arm][FAULTS] - p["silent"][FAULTS]
                                                                   for p in valid),
                "extra_involuntary_switches_per_action": statistics.median(
                    p[arm][SWITCHES] - p["silent"][SWITCHES] for p in valid)}
               if all(SYSTEM in p[a] for p in valid for a in (arm, "silent")) else {}),
            **({"extra_voluntary_switches_per_action": statistics.median(p[arm][WAITS] - p["silent"][WAITS]
                                                                         for p in valid),
                "side_threads_cpu_per_action_s": statistics.median(p[arm][SIDE] for p in valid)}
               if all(WAITS in p[a] for p in valid for a in (arm, "silent")) else {}),
            "phase_overhead": {key.removesuffix("_per_action_s"): statistics.median(
                (p[arm][key] - p["silent"][key]) / p["silent"]["wall_per_action_s"] for p in valid)
                for key in PHASE_KEYS}}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sinks", choices=list(SINKS), default="on")
    parser.add_argument("--pairs", type=int, default=40, help="episodes run in every arm")
    parser.add_argument("--scenario", default="static-medium")
    parser.add_argument("--seed", type=int, default=0,
                        help="pair i runs episode seed + i; also seeds the arms' order")
    parser.add_argument("--policy", choices=["heuristic", "learned"], default="heuristic")
    parser.add_argument("--idle", action="store_true", help="an arm: bus closed, the child running")
    parser.add_argument("--sent", action="store_true", help="an arm: all published, the child stopped")
    args = parser.parse_args()
    if args.pairs < 2:
        parser.error(f"--pairs {args.pairs}: expected at least 2")
    commit = source_commit()  # now: the tree may move on while the bench runs
    viewer, record, browser = SINKS[args.sinks]
    arms = ["fed", "silent", *(["idle"] if args.idle else []), *(["sent"] if args.sent else [])]
    order_rng = random.Random(args.seed)
    pairs: list[dict] = []
    with tempfile.TemporaryDirectory() as folder:
        run_args_ = run_args(args.scenario, args.seed, viewer, record, Path(folder), 1, args.policy)
        bus, phases = GatedBus(), PhaseClocks()
        run = build_sim_run(run_args_, bus, RunControl())
        phases.wrap(run.runner.policy, "decide")
        for method in PHASES[1:]:
            phases.wrap(run.runner.env, method)
        clients: list = []
        try:
            if browser:
                watch_beside_the_sinks(run_args_.viewer_port, clients)
            pid, browser_pid = run.sinks[0].pid, (clients[0].pid if clients else None)
            with open(os.devnull, "w") as devnull, contextlib.redirect_stdout(devnull):  # progress lines
                arm_episode(run, bus, phases, "fed", args.seed, 0, pid)  # warm caches (GL, meshes, the child)
                for index in tqdm(range(args.pairs), desc="pairs"):
                    order = order_rng.sample(arms, len(arms))
                    pair = {arm: arm_episode(run, bus, phases, arm, args.seed + index, index, pid,
                                             browser_pid) for arm in order}
                    pairs.append({**pair, "order": order})
        finally:
            run.close()
            for client in clients:
                client.wait(timeout=30)  # it ends when the viewer's server stops
    measured = [{arm: p[arm] for arm in arms} for p in pairs]
    figures_rng = random.Random(args.seed)
    figures = {arm: paired_figures(measured, arm, figures_rng) for arm in arms if arm != "silent"}
    entry = {
        "sinks": args.sinks, "policy": args.policy, "scenario": args.scenario, "seed": args.seed,
        "pairs": args.pairs, "drain_s": DRAIN_S, "figures": figures,
        "stand_in_browser_cpus": sorted(sinks_cpus()) if browser else None,
        "silent_wall_per_action_s": statistics.median(p["silent"]["wall_per_action_s"] for p in measured),
        "meets_target": max(figures["fed"]["median_wall_overhead"],
                            figures["fed"]["total_wall_overhead"]) < 0.05,
        "episodes": pairs, "commit": commit, **provenance(),
        "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    with file_lock(RESULTS):  # every run is kept: this machine's figures move between runs
        results = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
        runs = results.setdefault(f"{args.sinks}/{args.policy}", [])
        runs.append(entry)
        write_json_atomic(RESULTS, results)
    same_code = [run["figures"]["fed"]["median_wall_overhead"] for run in runs
                 if run["commit"] == entry["commit"]]
    for arm, figure in figures.items():
        low, high = figure["interval_90"]
        print(f"{args.sinks} ({args.policy}), {arm} vs silent over {figure['pairs']} pairs "
              f"({figure['diverged']} diverged): wall per action "
              f"{100 * figure['median_wall_overhead']:+.1f} %"
              f" (90 % interval {100 * low:+.1f} .. {100 * high:+.1f}), totals "
              f"{100 * figure['total_wall_overhead']:+.1f} %, loop CPU "
              f"{100 * figure['median_loop_cpu_overhead']:+.1f} % "
              f"({100 * figure['publish_cpu_share']:.1f} % of it publishing), child "
              f"{1000 * figure['child_cpu_per_action_s']:.0f} ms CPU/action (stand-in browser "
              f"{1000 * figure['browser_cpu_per_action_s']:.0f}), the loop's CPUs' steal "
              f"{100 * figure.get('steal_overhead', float('nan')):+.1f} %; its kernel CPU "
              f"{100 * figure.get('system_cpu_overhead', float('nan')):+.1f} %, "
              f"{figure.get('extra_minor_faults_per_action', float('nan')):+.0f} page faults and "
              f"{figure.get('extra_involuntary_switches_per_action', float('nan')):+.1f} involuntary and "
              f"{figure.get('extra_voluntary_switches_per_action', float('nan')):+.1f} voluntary switches "
              f"per action; the run's forwarder and listener threads "
              f"{1000 * figure.get('side_threads_cpu_per_action_s', float('nan')):.1f} ms CPU/action")
        print("  of silent's wall per action, in: " + ", ".join(
            f"{key} {100 * value:+.1f} %" for key, value in figure["phase_overhead"].items()))
    listed = ", ".join(f"{100 * value:+.1f} %" for value in same_code)
    print(f"silent: {1000 * entry['silent_wall_per_action_s']:.0f} ms per action; fed vs silent in the "
          f"{len(same_code)} runs at this commit: {listed} "
          f"(median {100 * statistics.median(same_code):+.1f} %); wrote {RESULTS}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
