"""`twin scenarios`: list the named scenes that `twin run --scenario` accepts."""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("scenarios", help="list the simulated scenarios")
    parser.add_argument("--json", action="store_true", help="print one JSON list of scenario objects")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from twin.scenarios import SCENARIOS

    if args.json:
        print(json.dumps([asdict(s) for s in SCENARIOS.values()]))
        return 0
    width = max(len(name) for name in SCENARIOS)
    for scenario in SCENARIOS.values():
        kind = "dynamic" if scenario.dynamic else "static"
        count = f"{scenario.num_objects:>2} objects"
        print(f"{scenario.name:<{width}}  {count}  {kind:<7}  {scenario.description}")
    return 0
