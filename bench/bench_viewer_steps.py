"""What the viewer and recorder cost the loop's step time, measured step by step: two identical
simulated cells in one `twin run` process take the same primitive in turn, one cell feeding the
sinks and one silent, in an order drawn anew for every primitive.

Not a test. bench_viewer_interleaved pairs whole episodes (~3 s apart), and this machine's speed
drifts by more than the 5 % target (issue 5) over seconds: one pair's ratio ranges -30 .. +40 %,
and an A/A check (two silent arms, 24 pairs, 2026-12-22) gave +6.9 %. Here a pair is two
`CellEnv.step` calls of the same primitive (motion and the observation after it, ~0.5 s each) back
to back. Both cells are built alike (twin.sim.cell_env, same seed) and stay identical, since every
episode is a pure function of scenario, seed and primitives: a pair whose outcomes differ is
reported and the episode ends. The policy decides once per pair, on the fed cell's observation;
what the run publishes around a step (the decision, outcome and observation events) goes out as
`twin run` sends it. Silent means: the bus drops every event, the silent cell's arm builds no joint
states, and the sinks' child process is stopped (SIGSTOP), so its work on the fed steps' events
waits for the next fed step, as in a run it overlaps the next action. Watched: a stand-in browser
on the sinks' CPU, as in bench_viewer_interleaved.

What it leaves out: the two cells share one heap, so what the fed cell's retained events do to
where the silent cell's arrays land (bench_viewer_interleaved keeps that in) is in both arms; and
the sinks' start and the episodes' resets. Figures: the median of the pairs' step-time ratios with
a bootstrap 90 % interval, the ratio of the arms' total step times, and the same for the loop
thread's CPU time. Results in bench/results/viewer_steps.json, every run kept.

    MUJOCO_GL=egl .venv/bin/python bench/bench_viewer_steps.py --sinks recorded|on|watched \\
        [--pairs 200] [--policy heuristic|learned] [--seed N] [--aa]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import random
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from bench_viewer_interleaved import SINKS, GatedBus, side_threads_cpu_s, stopped  # noqa: E402
from bench_viewer_overhead import connect_stand_in_browser, run_args  # noqa: E402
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
from twin.events import OutcomeEvent  # noqa: E402
from twin.metrics import action_limit  # noqa: E402
from twin.runtime import RunControl, build_sim_run  # noqa: E402
from twin.sim.cell_env import sim_cell_env  # noqa: E402
from viewer.placement import sinks_cpus  # noqa: E402

RESULTS = RESULTS_DIR / "viewer_steps.json"
ARMS = ("fed", "silent")


def timed_step(env, primitive, while_stepping, child_stat: str) -> tuple[dict, object]:
    """One env.step as the runner makes it (inside `while_stepping`): its wall and loop-thread CPU
    seconds, the child's CPU seconds meanwhile, and the step's result."""
    child, side = stat_cpu_s(child_stat), side_threads_cpu_s()
    wall, cpu = time.perf_counter(), time.thread_time()
    with while_stepping():
        result = env.step(primitive)
    figures = {"wall_s": time.perf_counter() - wall, "cpu_s": time.thread_time() - cpu,
               "child_cpu_s": stat_cpu_s(child_stat) - child, "side_cpu_s": side_threads_cpu_s() - side}
    return figures, result


def same_outcome(a, b) -> bool:
    """The two cells' steps ended alike (the cells are still identical)."""
    return (a.outcome.success == b.outcome.success and a.outcome.reward == b.outcome.reward
            and a.done == b.done
            and a.observation.heightmaps.depth.tobytes() == b.observation.heightmaps.depth.tobytes())


def run_pairs(run, silent_env, bus: GatedBus, pid: int, pairs: int, seed: int,
              aa: bool) -> tuple[list[dict], int]:
    """Episodes (seed, seed + 1, ...) on both cells until `pairs` primitives were stepped in both;
    returns the pairs and how many episodes ended on cells that differed. `aa`: the child stopped
    in both arms too."""
    runner, rng = run.runner, random.Random(seed)
    fed_env, child_stat = runner.env, f"/proc/{pid}/stat"
    measured, diverged, episode = [], 0, 0
    progress = tqdm(total=pairs, desc="pairs")
    while len(measured) < pairs:
        bus.open = True
        observation = fed_env.reset(run.scenario, seed + episode)
        bus.open = False
        silent_observation = silent_env.reset(run.scenario, seed + episode)
        bus.open = True
        if observation.heightmaps.depth.tobytes() != silent_observation.heightmaps.depth.tobytes():
            raise SystemExit(f"episode {seed + episode}: the two cells' scenes differ at reset")
        runner._publish_observation(observation, episode)
        for _ in range(action_limit(fed_env.n_objects)):
            decision = runner.policy.decide(observation.heightmaps)
            runner._publish_decision(decision, episode)
            pair, results = {}, {}
            for arm in rng.sample(ARMS, 2):
                fed = arm == "fed"
                bus.open = fed
                with contextlib.nullcontext() if fed and not aa else stopped(pid):
                    env = fed_env if fed else silent_env
                    pair[arm], results[arm] = timed_step(env, decision.primitive, runner.while_stepping,
                                                         child_stat)
            bus.open = True
            fed_result = results["fed"]
            runner.control.record_action()
            bus.publish(OutcomeEvent(runner.control.step_count, episode, fed_result.outcome, None))
            runner._publish_observation(fed_result.observation, episode)
            if not same_outcome(fed_result, results["silent"]):
                diverged += 1
                break
            measured.append(pair)
            progress.update(1)
            observation = fed_result.observation
            if fed_result.done or len(measured) >= pairs:
                break
        episode += 1
    progress.close()
    return measured, diverged


def figures_of(pairs: list[dict], rng: random.Random) -> dict:
    """fed against silent: step wall and loop CPU, median ratio (with interval) and totals."""
    out = {}
    for clock in ("wall_s", "cpu_s"):
        ratios = sorted(p["fed"][clock] / p["silent"][clock] - 1.0 for p in pairs)
        low, high = bootstrap_median_interval(ratios, rng)
        total = sum(p["fed"][clock] for p in pairs) / sum(p["silent"][clock] for p in pairs) - 1.0
        out[clock.removesuffix("_s")] = {"median_overhead": statistics.median(ratios),
                                          "interval_90": [low, high], "total_overhead": total}
    silent_wall = statistics.median(p["silent"]["wall_s"] for p in pairs)
    out["silent_step_wall_s"] = silent_wall
    out["child_cpu_per_fed_step_s"] = statistics.median(p["fed"]["child_cpu_s"] for p in pairs)
    out["side_threads_cpu_per_fed_step_s"] = statistics.median(p["fed"]["side_cpu_s"] for p in pairs)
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
    viewer, record, browser = SINKS[args.sinks]
    with tempfile.TemporaryDirectory() as folder:
        run_args_ = run_args(args.scenario, args.seed, viewer, record, Path(folder), 1, args.policy)
        bus = GatedBus()
        run = build_sim_run(run_args_, bus, RunControl())
        silent_env = sim_cell_env(load_cell_config(run_args_.cell), args.seed)
        clients: list = []
        try:
            if browser:
                connector = threading.Thread(target=connect_stand_in_browser,
                                             args=(run_args_.viewer_port, clients), daemon=True)
                connector.start()
                connector.join()
                os.sched_setaffinity(clients[0].pid, sinks_cpus())  # as in bench_viewer_interleaved
            if args.aa:  # the "fed" cell silent too: no states, nothing published, the child stopped
                run.runner.env.robot.on_state = None
                bus.publish = lambda event: None
            with open(os.devnull, "w") as devnull, contextlib.redirect_stdout(devnull):
                pairs, diverged = run_pairs(run, silent_env, bus, run.sinks[0].pid, args.pairs, args.seed,
                                            args.aa)
        finally:
            run.close()
            for client in clients:
                client.wait(timeout=30)
    figures = figures_of(pairs, random.Random(args.seed))
    wall, cpu = figures["wall"], figures["cpu"]
    entry = {"sinks": args.sinks, "policy": args.policy, "scenario": args.scenario, "seed": args.seed,
             "pairs": len(pairs), "diverged_episodes": diverged, "aa": args.aa, "figures": figures,
             "meets_target": max(wall["median_overhead"], wall["total_overhead"]) < 0.05,
             "steps": pairs, "commit": commit, **provenance(),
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
          f"silent step {1000 * figures['silent_step_wall_s']:.0f} ms, "
          f"child {1000 * figures['child_cpu_per_fed_step_s']:.0f} ms CPU per fed step; wrote {RESULTS}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
