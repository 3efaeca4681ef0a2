"""The viewer's overhead over several runs of bench_viewer_interleaved.py at once: every valid pair
of the runs made since a given commit, pooled per sinks setting and policy, with the same figures
(median of the pairs' ratios, bootstrap 90 % interval, ratio of totals) as one run reports.

Not a test and measures nothing itself. One run's median moves by a few % between runs (hours,
seeds), so a single run says little against a 5 % target; pooling 60-90 pairs from runs at
different hours and seeds says more. A run counts if its commit descends from --since (git), so
pass the first commit whose viewer and loop code the runs share, and --skip the commits of code
tried in between and taken out again. Writes
bench/results/viewer_interleaved_pooled.json.

    .venv/bin/python bench/viewer_interleaved_pooled.py --since COMMIT [--skip COMMIT ...]
"""

from __future__ import annotations

import argparse
import json
import random
import subprocess
import sys
import time
from pathlib import Path

from bench_viewer_interleaved import RESULTS, paired_figures
from benchlib import RESULTS_DIR, source_commit

from twin.atomic import write_json_atomic

POOLED = RESULTS_DIR / "viewer_interleaved_pooled.json"


def descends_from(commit: str | None, ancestor: str) -> bool:
    """Whether `commit` is `ancestor` or comes after it (git merge-base --is-ancestor)."""
    if commit is None:
        return False
    check = subprocess.run(["git", "merge-base", "--is-ancestor", ancestor, commit],
                           cwd=Path(__file__).parent, capture_output=True)
    return check.returncode == 0


def full_commit(commit: str | None) -> str | None:
    """The full hash of `commit` (a short one, a branch), or None where git does not know it."""
    if commit is None:
        return None
    known = subprocess.run(["git", "rev-parse", "--verify", "--quiet", f"{commit}^{{commit}}"],
                           cwd=Path(__file__).parent, capture_output=True, text=True)
    return known.stdout.strip() if known.returncode == 0 else None


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--since", required=True, help="the oldest commit whose runs count")
    parser.add_argument("--skip", nargs="*", default=[], metavar="COMMIT",
                        help="runs at these commits do not count (code tried and taken out again)")
    parser.add_argument("--seed", type=int, default=0, help="seeds the bootstrap")
    args = parser.parse_args()
    for option, commit in [("--since", args.since)] + [("--skip", commit) for commit in args.skip]:
        if full_commit(commit) is None:
            parser.error(f"{option} {commit!r}: not a commit of this repository")
    skipped = {full_commit(commit) for commit in args.skip}
    results = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    pooled = {}
    for key, runs in sorted(results.items()):
        chosen = [run for run in runs if descends_from(run["commit"], args.since)
                  and full_commit(run["commit"]) not in skipped]
        if not chosen:
            continue
        pairs = [{arm: episode[arm] for arm in ("fed", "silent")}
                 for run in chosen for episode in run["episodes"]]
        figures = paired_figures(pairs, "fed", random.Random(args.seed))
        pooled[key] = {"runs": [{"commit": run["commit"], "seed": run["seed"], "time_utc": run["time_utc"],
                                 "median_wall_overhead": run["figures"]["fed"]["median_wall_overhead"]}
                                for run in chosen], "figures": figures}
        low, high = figures["interval_90"]
        print(f"{key}: {len(chosen)} runs, {figures['pairs']} pairs: wall per action "
              f"{100 * figures['median_wall_overhead']:+.1f} % (90 % interval {100 * low:+.1f} .. "
              f"{100 * high:+.1f}), totals {100 * figures['total_wall_overhead']:+.1f} %, child "
              f"{1000 * figures['child_cpu_per_action_s']:.0f} ms CPU/action")
    if not pooled:
        print(f"no runs since {args.since} in {RESULTS}", file=sys.stderr)
        return 1
    write_json_atomic(POOLED, {"since": args.since, "skipped": args.skip, "bootstrap_seed": args.seed,
                               "pooled": pooled,
                               "commit": source_commit(),
                               "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())})
    print(f"wrote {POOLED}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
