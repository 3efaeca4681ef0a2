"""--scenario takes a twin-arrangement/1 file as well as a name: run, eval and train look it up with
twin.scenarios.get_scenario, which checks it against the format's JSON Schema; a bad file is one
line naming the file and the fault, exit 2, before anything is written."""

from __future__ import annotations

import json
import os

import jsonschema
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from twin.cli import main  # noqa: E402
from twin.scenarios import get_scenario  # noqa: E402
from twin.sim.arrangements import SCHEMA_PATH, list_arrangements, load_arrangement  # noqa: E402

CUBE = {"shape": "cube", "size": [0.025, 0.025, 0.025], "pose": [0.0, 0.42, 0.0]}


def _file(tmp_path, data: dict, name: str = "scene.json") -> str:
    path = tmp_path / name
    path.write_text(json.dumps(data))
    return str(path)


def test_the_schema_is_valid_and_every_shipped_arrangement_follows_it():
    schema = json.loads(SCHEMA_PATH.read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    for path in sorted((SCHEMA_PATH.parents[1] / "arrangements").glob("*.json")):
        jsonschema.validate(json.loads(path.read_text()), schema)
    assert [load_arrangement(name).name for name in list_arrangements()] == list_arrangements()


def test_a_path_is_a_static_scenario_that_its_name_finds_again(tmp_path):
    path = _file(tmp_path, {"format": "twin-arrangement/1", "description": "one cube", "objects": [CUBE]})
    scenario = get_scenario(path)
    assert (scenario.name, scenario.arrangement, scenario.num_objects) == (path, path, 1)
    assert not scenario.dynamic
    assert scenario.description == "one cube" and get_scenario(scenario.name) == scenario


@pytest.mark.parametrize("command", [
    ["run", "--mode", "sim", "--policy", "heuristic"],
    ["eval"],
    ["train", "--steps", "1"],
])
def test_a_bad_file_is_one_line_naming_it_and_the_fault(tmp_path, capsys, command):
    path = _file(tmp_path, {"objects": [{**CUBE, "size": [0.025, 0.025]}]}, "bad.json")
    out = tmp_path / "run"
    assert main([*command, "--scenario", path, *(["--out", str(out)] if "train" in command else [])]) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and f"error: {path}: objects[0].size = [0.025, 0.025]: expected" in error
    assert not out.exists()


def test_twin_run_places_a_file_and_refuses_one_that_leaves_the_workspace(tmp_path, capsys):
    outside = _file(tmp_path, {"objects": [{**CUBE, "pose": [0.145, 0.42, 0.0]}]}, "outside.json")
    assert main(["run", "--policy", "heuristic", "--scenario", outside]) == 2
    assert f"{outside}: objects[0].pose" in capsys.readouterr().err
    path = _file(tmp_path, {"objects": [CUBE]})
    assert main(["run", "--policy", "heuristic", "--scenario", path, "--seed", "3", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["scenario"] == path and summary["completion"] == 1.0
