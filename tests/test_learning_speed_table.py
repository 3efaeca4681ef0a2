"""The learning-speed table names each configuration by what it changes from its preset, including
settings added after the run (a run made before `keep_in` existed ran without it)."""

import sys
from pathlib import Path

from twin.learning.config import PRESETS

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))


def test_a_configuration_is_named_by_its_changes_and_its_seeds_are_in_order():
    import bench_learning_speed as bench

    twin = PRESETS["twin"].to_dict()
    older = {k: v for k, v in twin.items() if k not in ("keep_in", "bound_target")}
    entry = {"preset": "twin", "mask": "centre", "objects": 10, "max_steps": 1000,
             "config": {**older, "augment": False}, "seeds": [2, 0], "steps_to_80": [None, 640],
             "median_steps_to_80": None, "success_0_500": [0.4, 0.5], "success_500_1000": [0.7, 0.9],
             "median_untrained_grasp_success": 0.2, "prior": False}
    assert bench.configuration_name(entry) == "twin + augment=False"
    row = bench.markdown_table([entry]).splitlines()[-1]
    assert row.startswith("| twin + augment=False, centre, 10 | 0, 2 | 640 / - (1000) | not reached | ")
    current = {**twin, "keep_in": not twin["keep_in"]}
    assert bench.configuration_name({**entry, "config": current}) == f"twin + keep_in={not twin['keep_in']}"
