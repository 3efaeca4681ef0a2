"""What feeding the viewer's sinks adds to the loop's own work, counted in machine instructions
(Valgrind's callgrind) instead of timed.

Not a test. bench_viewer_interleaved times the same episode with the sinks fed and silent, and on
this 2-CPU virtual machine its figure moves by several % between runs of the same code. An
instruction count does not move with the machine's speed, its neighbours or the host: the same
binary, inputs and seeds give the same count. So this answers one question exactly: how much more
does the loop's thread *execute* when it feeds the sinks (publishing events, building joint
states)? Whatever the timed bench finds beyond that is the same instructions running slower while
the sinks work beside them (caches, memory, the host), not the loop doing more.

One `twin run` (recording only: its joint states are kept by simulated time, so their number is
the same under Valgrind's ~50x slowdown; a live viewer's are limited by wall-clock rate, and would
not be) runs under callgrind with a thread per profile. After a warm-up episode (fed), each arm
runs the same episodes (seeds --seed ..): fed, then silent (the bus drops every event, the sim arm
builds no joint states, as in bench_viewer_interleaved). The counters are zeroed before an arm and
dumped after it (callgrind_control). Reported per action: the loop thread's instructions in each
arm and their ratio. The run's other threads (the forwarder and listener that ship events to the
sinks' process) are left out: their counts are mostly timed waits (a look at the paused flag every
0.1 s), which grow with wall time, ~50x under Valgrind. The sinks' own process is not traced (it
runs natively beside). Two runs of the same code and seed differ by ~0.1-0.2 % of the count
(which events the forwarder finds queued together depends on timing). With --cache-sim, callgrind
also simulates the loop thread's L1 and last-level caches (this machine's last level, from sysfs;
the run's forwarder shares them, the sinks' process, not traced, does not): whether feeding makes
the loop's own work miss its caches more. ~12 min (heuristic; learned ~50, cache simulation ~2x)
on this machine.
Writes bench/results/loop_instructions.json (one entry per policy).

    MUJOCO_GL=egl .venv/bin/python bench/bench_loop_instructions.py [--policy heuristic|learned] [--cache-sim]
        [--keep DIR]

--keep leaves callgrind's profiles in DIR, for `callgrind_annotate --show=DLmw FILE` (which functions
miss): the loop thread's files end in -01, and each arm's says which it is on its "desc: Trigger" line.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from bench_viewer_interleaved import GatedBus, feed  # noqa: E402
from bench_viewer_overhead import run_args  # noqa: E402
from benchlib import RESULTS_DIR, file_lock, provenance, source_commit  # noqa: E402

from twin.atomic import write_json_atomic  # noqa: E402
from twin.runtime import RunControl, build_sim_run  # noqa: E402

RESULTS = RESULTS_DIR / "loop_instructions.json"
ARMS = ("fed", "silent")
SETTLE_S = 1.0  # after an arm, for the forwarder and the sinks to finish its events before the next
DUMP = re.compile(r"^desc: Trigger: dump (?P<arm>\w+)-(?P<actions>\d+)$", re.MULTILINE)
THREAD = re.compile(r"^thread: (\d+)$", re.MULTILINE)
EVENTS = re.compile(r"^events: (.+)$", re.MULTILINE)
SUMMARY = re.compile(r"^summary: ([\d ]+)$", re.MULTILINE)
EVENT_NAMES = {"Ir": "instructions", "Dr": "data_reads", "Dw": "data_writes",
               "I1mr": "l1_instruction_misses", "D1mr": "l1_data_read_misses", "D1mw": "l1_data_write_misses",
               "ILmr": "last_level_instruction_misses", "DLmr": "last_level_data_read_misses",
               "DLmw": "last_level_data_write_misses"}


def last_level_cache() -> str | None:
    """Valgrind's --LL setting (size,ways,line) for this machine's last-level cache, from sysfs;
    Valgrind's own guess here was a 256 MB direct-mapped one. None where sysfs does not say."""
    index = Path("/sys/devices/system/cpu/cpu0/cache/index3")
    try:
        size, ways, line = (index.joinpath(name).read_text().strip()
                            for name in ("size", "ways_of_associativity", "coherency_line_size"))
    except OSError:
        return None
    kilobytes = size.removesuffix("K")
    return f"{int(kilobytes) * 1024},{ways},{line}" if kilobytes.isdigit() else None


def callgrind_control(*command: str) -> None:
    """Ask the Valgrind this process runs under to zero (-z) or dump (-d LABEL) its counters."""
    subprocess.run(["callgrind_control", *command, str(os.getpid())], check=True, capture_output=True)


def run_arms(policy: str, seed: int, episodes: int) -> None:
    """Under callgrind: a warm-up episode, then each arm's episodes between a zero and a dump
    labelled ARM-ACTIONS."""
    with tempfile.TemporaryDirectory() as folder:
        run = build_sim_run(run_args("static-medium", seed, False, True, Path(folder), 1, policy),
                            GatedBus(), RunControl())
        try:
            with open(os.devnull, "w") as devnull, contextlib.redirect_stdout(devnull):  # progress lines
                run.runner.run_episode(run.scenario, seed + 1000, 0)  # warm-up: GL, meshes, the child
                time.sleep(SETTLE_S)
                for arm in ARMS:
                    feed(run, arm == "fed")
                    callgrind_control("-z")
                    actions = sum(run.runner.run_episode(run.scenario, seed + index, index + 1).actions
                                  for index in range(episodes))
                    callgrind_control("-d", f"{arm}-{actions}")
                    feed(run, True)
                    print(f"{arm}: {actions} actions", file=sys.stderr, flush=True)
                    time.sleep(SETTLE_S)
        finally:
            run.close()


def read_dumps(folder: Path) -> dict[str, dict]:
    """Per arm: its actions and the loop thread's counts by callgrind event (thread 1: the loop runs
    on the main thread), from the dump files callgrind wrote in `folder`."""
    arms: dict[str, dict] = {}
    for path in sorted(folder.glob("callgrind.*")):
        text = path.read_text(errors="replace")
        label, thread = DUMP.search(text), THREAD.search(text)
        events, summary = EVENTS.search(text), SUMMARY.search(text)
        if not (label and thread and events and summary) or thread.group(1) != "1":
            continue  # the dump at exit, or another thread's profile
        counts = dict(zip(events.group(1).split(), map(int, summary.group(1).split()), strict=True))
        arms[label["arm"]] = {"actions": int(label["actions"]), "counts": counts}
    return arms


def figures(arms: dict[str, dict]) -> dict:
    """The loop thread's counts per action in each arm (instructions; with the cache simulation
    also L1 and last-level misses), and fed against silent for each."""
    per_action = {}
    for name, arm in arms.items():
        actions = max(1, arm["actions"])
        per_action[name] = {"actions": arm["actions"],
                            "loop_counts_per_action": {EVENT_NAMES.get(event, event): count / actions
                                                       for event, count in arm["counts"].items()}}
    fed, silent = (per_action[arm]["loop_counts_per_action"] for arm in ARMS)
    overheads = {event: fed[event] / silent[event] - 1.0 for event in fed if silent.get(event)}
    return {"arms": per_action, "loop_instruction_overhead": overheads["instructions"],
            "loop_count_overheads": overheads}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", choices=["heuristic", "learned"], default="heuristic")
    parser.add_argument("--seed", type=int, default=6, help="the arms' first episode seed")
    parser.add_argument("--episodes", type=int, default=1, help="episodes per arm")
    parser.add_argument("--cache-sim", action="store_true",
                        help="also simulate the caches (L1 and last level, this machine's sizes): ~2x slower")
    parser.add_argument("--keep", type=Path, metavar="DIR",
                        help="also keep callgrind's profiles there (for callgrind_annotate: which functions)")
    parser.add_argument("--under-callgrind", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error(f"--episodes {args.episodes}: expected at least 1")
    if args.under_callgrind:
        run_arms(args.policy, args.seed, args.episodes)
        return 0
    valgrind = shutil.which("valgrind")
    if valgrind is None or shutil.which("callgrind_control") is None:
        print("bench_loop_instructions: valgrind and callgrind_control not found; expected Debian's "
              "valgrind package", file=sys.stderr)
        return 2
    commit = source_commit()
    started = time.monotonic()
    caches = []
    if args.cache_sim:
        caches = ["--cache-sim=yes", *([f"--LL={ll}"] if (ll := last_level_cache()) else [])]
    with tempfile.TemporaryDirectory() as folder:
        subprocess.run([valgrind, "-q", "--tool=callgrind", "--separate-threads=yes",
                        *caches,
                        f"--callgrind-out-file={folder}/callgrind.%p", sys.executable, __file__,
                        "--under-callgrind", "--policy", args.policy, "--seed", str(args.seed),
                        "--episodes", str(args.episodes)],
                       check=True, stdout=subprocess.DEVNULL)
        arms = read_dumps(Path(folder))
        if args.keep is not None:
            shutil.copytree(folder, args.keep, dirs_exist_ok=True)
    if set(arms) != set(ARMS) or arms["fed"]["actions"] != arms["silent"]["actions"]:
        print(f"bench_loop_instructions: arms {arms}: expected fed and silent with the same actions",
              file=sys.stderr)
        return 1
    version = subprocess.run([valgrind, "--version"], capture_output=True, text=True).stdout.strip()
    entry = {"policy": args.policy, "scenario": "static-medium", "sinks": "recorded", "seed": args.seed,
             "episodes_per_arm": args.episodes, "callgrind_cache_options": caches, **figures(arms),
             "commit": commit, "valgrind": version,
             "minutes": (time.monotonic() - started) / 60, **provenance(),
             "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    with file_lock(RESULTS):
        results = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
        results[args.policy] = entry
        write_json_atomic(RESULTS, results)
    fed, silent = entry["arms"]["fed"], entry["arms"]["silent"]
    print(f"recording, {args.policy} policy, {fed['actions']} actions an arm: the loop thread executes "
          f"{fed['loop_counts_per_action']['instructions'] / 1e6:.1f} M instructions per action fed, "
          f"{silent['loop_counts_per_action']['instructions'] / 1e6:.1f} M silent "
          f"({100 * entry['loop_instruction_overhead']:+.2f} %); wrote {RESULTS}")
    if args.cache_sim:
        print("  fed vs silent, simulated cache misses per action: " + ", ".join(
            f"{event} {silent['loop_counts_per_action'][event] / 1e3:.0f} k -> "
            f"{fed['loop_counts_per_action'][event] / 1e3:.0f} k ({100 * overhead:+.1f} %)"
            for event, overhead in entry["loop_count_overheads"].items() if event.endswith("misses")))
    return 0


if __name__ == "__main__":
    sys.exit(main())
