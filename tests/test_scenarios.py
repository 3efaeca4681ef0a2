"""The scenario registry, `twin scenarios`, and that a scenario + seed fixes the scene."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from twin.cli import main
from twin.config import load_cell_config
from twin.errors import ConfigError
from twin.scenarios import SCENARIOS, get_scenario
from twin.sim.arrangements import list_arrangements
from twin.sim.world import SimWorld


def test_registry_holds_the_papers_six_the_packed_and_the_training_scenes():
    for level, count in (("easy", 4), ("medium", 6), ("hard", 10)):
        static, dynamic = SCENARIOS[f"static-{level}"], SCENARIOS[f"dynamic-{level}"]
        assert static.num_objects == dynamic.num_objects == count
        assert not static.dynamic and static.perturb_probability == 0.0
        assert dynamic.dynamic and dynamic.perturb_probability > 0.0 and dynamic.perturb_speed[0] > 0.0
    assert {f"packed-{n}" for n in list_arrangements()} <= set(SCENARIOS)
    assert all(SCENARIOS[f"random-{n}"].num_objects == n for n in range(1, 17))
    assert "random-0" not in SCENARIOS and "random-17" not in SCENARIOS


def test_unknown_scenario_lists_the_valid_names():
    with pytest.raises(ConfigError) as error:
        get_scenario("static-impossible")
    message = str(error.value)
    assert "'static-impossible'" in message and "static-easy" in message and "random-16" in message
    assert "\n" not in message


def test_twin_scenarios_lists_them(capsys):
    assert main(["scenarios"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == len(SCENARIOS)
    assert lines[0].split()[0] == "static-easy"
    assert main(["scenarios", "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert [s["name"] for s in listed] == list(SCENARIOS)
    assert listed[0]["num_objects"] == 4 and listed[1]["dynamic"] is True


def test_dynamic_scenes_have_rolling_shapes():
    rng = np.random.default_rng(0)
    dynamic, static = SCENARIOS["dynamic-hard"], SCENARIOS["static-hard"]
    lying = [sum(o.lying for o in dynamic.draw_objects(rng)) for _ in range(300)]
    lying_static = [sum(o.lying for o in static.draw_objects(rng)) for _ in range(300)]
    assert np.mean(lying) > 2 * np.mean(lying_static) > 0


@pytest.mark.parametrize("name", ["static-medium", "dynamic-easy", "packed-cubes-3x3", "random-12"])
def test_same_scenario_and_seed_give_the_same_scene(name):
    config = load_cell_config()
    a, b = SimWorld(config), SimWorld(config)
    a.reset(name, seed=21)
    b.reset(get_scenario(name), seed=21)
    assert a.objects == b.objects
    assert np.array_equal(a.data.qpos, b.data.qpos) and a.time == b.time
    if not get_scenario(name).arrangement:
        b.reset(name, seed=22)
        assert a.objects != b.objects


def test_same_scene_in_separate_processes():
    # Nothing may depend on the interpreter (hash seeds, import order): two fresh processes agree.
    script = (
        "import hashlib, numpy as np\n"
        "from twin.config import load_cell_config\n"
        "from twin.sim.world import SimWorld\n"
        "w = SimWorld(load_cell_config()); w.reset('dynamic-medium', seed=5)\n"
        "w.perturb(np.random.default_rng(2))\n"
        "print(hashlib.sha256(w.data.qpos.tobytes()).hexdigest())\n"
    )
    digests = {
        subprocess.run([sys.executable, "-c", script], env={**os.environ, "PYTHONHASHSEED": hash_seed},
                       capture_output=True, text=True, timeout=120, check=True).stdout.strip()
        for hash_seed in ("1", "2")
    }
    assert len(digests) == 1
