"""twin.distributed: Ray is an optional extra (asking for it without it is one line naming the
extra); sweeps give the same figures serially and as Ray tasks on one shared local Ray."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from twin.distributed import RAY_EXTRA, RaySettings, import_ray, parallel_workers, workers_that_fit
from twin.errors import ConfigError

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))


def test_without_ray_the_default_is_serial_and_asking_for_ray_is_one_line_naming_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import now raises ImportError
    assert parallel_workers(RaySettings(), jobs=4) == 1
    assert parallel_workers(RaySettings(workers=1, address="10.0.0.1:6379"), jobs=4) == 1
    for asked in (RaySettings(workers=2), RaySettings(address="10.0.0.1:6379")):
        with pytest.raises(ConfigError) as error:
            parallel_workers(asked, jobs=4)
        assert "\n" not in str(error.value) and RAY_EXTRA in str(error.value)
    with pytest.raises(ConfigError, match="twin\\[ray\\]"):
        import_ray()


def test_workers_fit_the_cores_counting_each_runs_threads():
    assert workers_that_fit(1, cpus=16) == 16
    assert workers_that_fit(4, cpus=16) == 4
    assert workers_that_fit(4, cpus=2) == 1
    with pytest.raises(ConfigError, match="--workers 0"):
        RaySettings(workers=0)


def _figures(results: Path) -> tuple[str, str]:
    """The sweep's entries and curves as JSON text (NaN compares equal as text), minus what
    describes the process rather than the runs (the machine's load, the commit)."""
    entries = json.loads((results / "learning_speed.json").read_text())
    for entry in entries:
        entry.pop("machine")
        entry.pop("commits")
    entries.sort(key=lambda e: e["mask"])
    for entry in entries:  # Ray records the seeds as their runs finish
        order = sorted(range(len(entry["seeds"])), key=entry["seeds"].__getitem__)
        for name, values in entry.items():
            if isinstance(values, list) and len(values) == len(order) and name != "config":
                entry[name] = [values[i] for i in order]
    curves = json.loads((results / "learning_speed_curves.json").read_text())
    return json.dumps(entries, sort_keys=True), json.dumps(curves, sort_keys=True)


@pytest.mark.slow
def test_a_tiny_learning_speed_sweep_gives_the_same_figures_serially_and_on_ray(tmp_path, local_ray):
    import bench_learning_speed as bench

    def sweep(name: str, ray: RaySettings) -> tuple[str, str]:
        settings = bench.SweepSettings(masks=("centre",), objects=(3,), seeds=(0,), max_steps=2,
                                       min_steps=2, untrained_grasps=1, work=tmp_path / name / "work",
                                       results=tmp_path / name / "results", progress=False)
        bench.sweep(settings, ray)
        return _figures(settings.results)

    serial = sweep("serial", RaySettings(workers=1))
    on_ray = sweep("ray", RaySettings(workers=2))
    assert serial == on_ray
    assert '"seeds": [0]' in serial[0] and '"steps_run": [2]' in serial[0]
    for name in ("serial", "ray"):  # every run (trained, learning off) kept its own resumable folder
        assert len(list((tmp_path / name / "work").glob("*/checkpoint.pt"))) == 2


def _eval_json(argv: list[str], capsys) -> dict:
    from twin.cli import main

    assert main(["eval", "--scenario", "static-easy,dynamic-easy", "--trials", "1", "--max-actions", "2",
                 "--json", *argv]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for row in result["results"]:
        row.pop("wall_s")
    return result


@pytest.mark.slow
def test_twin_eval_over_scenarios_gives_the_same_figures_serially_and_on_ray(capsys, local_ray):
    serial = _eval_json(["--workers", "1"], capsys)
    assert _eval_json(["--workers", "2"], capsys) == serial
    assert [row["scenario"] for row in serial["results"]] == ["static-easy", "dynamic-easy"]
    assert all(row["actions"] == 2 for row in serial["results"])


def test_twin_eval_asking_for_ray_without_it_is_one_line_and_exit_2(monkeypatch, capsys):
    from twin.cli import main

    monkeypatch.setitem(sys.modules, "ray", None)
    assert main(["eval", "--scenario", "static-easy,static-hard", "--workers", "2"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install 'twin[ray]'" in err


def test_twin_train_with_actors_without_ray_is_one_line_and_makes_no_run(monkeypatch, capsys, tmp_path):
    from twin.cli import main

    monkeypatch.setitem(sys.modules, "ray", None)
    assert main(["train", "--actors", "2", "--steps", "3", "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install 'twin[ray]'" in err
    assert not (tmp_path / "run").exists()


def test_a_bad_input_in_a_ray_task_is_the_same_one_line_error_after_the_others(local_ray):
    from twin.distributed import run_all

    done = []
    with pytest.raises(ConfigError, match="^--workers 0: expected at least 1$"):
        run_all(RaySettings, [1, 0, 2], RaySettings(workers=2), lambda job, result: done.append(job))
    assert sorted(done) == [1, 2]  # the other runs' results were still handed over
