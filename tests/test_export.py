"""`twin export RUN_DIR --format parquet --out DIR`: a short training run becomes LeRobot's layout,
every row reads back with pyarrow alone and matches transitions.jsonl and the stored heightmaps; bad
input is one line and leaves nothing behind."""

from __future__ import annotations

import json
import os

import cv2
import numpy as np
import pyarrow.parquet as pq
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from twin.cli import main  # noqa: E402

STEPS = 4  # random-1, seed 1: two episodes (each ends with a grasp)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    from twin.learning.config import LearningConfig
    from twin.learning.simenv import SimTrainingEnv
    from twin.learning.trainer import Trainer, TrainSettings

    run_dir = tmp_path_factory.mktemp("export") / "run"
    settings = TrainSettings(scenario="random-1", steps=STEPS, seed=1, camera_noise=False, curve_every=10**6)
    # 4 rotations, not 16: a quarter of the network's work; the export does not care
    trainer = Trainer.new(run_dir, lambda s: SimTrainingEnv(s.cell, s.seed, s.camera_noise), settings,
                          LearningConfig(num_rotations=4))
    trainer.run(progress=False)
    return run_dir


def test_every_row_reads_back_with_pyarrow_and_matches_the_run(run_dir, tmp_path):
    out = tmp_path / "dataset"
    assert main(["export", str(run_dir), "--format", "parquet", "--out", str(out)]) == 0
    info = json.loads((out / "meta" / "info.json").read_text())
    logged = [json.loads(line) for line in (run_dir / "transitions.jsonl").read_text().splitlines()]
    episodes = [json.loads(line) for line in (out / "meta" / "episodes.jsonl").read_text().splitlines()]
    assert info["total_frames"] == STEPS == sum(e["length"] for e in episodes)
    assert info["total_episodes"] == len(episodes) == len({row["episode"] for row in logged}) == 2
    rows = []
    for episode in episodes:
        path = out / info["data_path"].format(episode_chunk=0, episode_index=episode["episode_index"])
        table = pq.read_table(path)
        assert table.column_names == list(info["features"]) and table.num_rows == episode["length"]
        rows += table.to_pylist()
    for row, log in zip(rows, logged, strict=True):
        assert row["index"] == row["run.step"] == log["step"] and row["episode_index"] == log["episode"]
        primitive = ("push", "grasp").index(log["kind"])
        assert row["action"] == [primitive, log["rotation"], log["row"], log["col"]]
        assert row["next.reward"] == log["reward"] and row["next.success"] == log["success"]
        assert row["next.done"] == log["done"] and row["next.done_reason"] == log["done_reason"]
        assert row["q_value"] == pytest.approx(log["q"]) and row["explored"] == log["explored"]
        assert row["action.position"] == pytest.approx(log["position"], abs=1e-5)
        with np.load(run_dir / "observations" / f"{row['observation.heightmap_id']:07d}.npz") as stored:
            png = np.frombuffer(row[info_key(info, "image")]["bytes"], np.uint8)
            color = cv2.imdecode(png, cv2.IMREAD_COLOR)
            assert np.array_equal(color[..., ::-1], stored["color"])
            assert np.array_equal(np.array(row["observation.depth_heightmap"], np.float32), stored["depth"])
    # within an episode a frame's scene is the one the previous action led to
    for before, after in zip(rows, rows[1:], strict=False):
        if before["episode_index"] == after["episode_index"]:
            assert after["observation.heightmap_id"] == before["next.observation.heightmap_id"]
    assert not list(tmp_path.glob(".dataset*"))


def info_key(info: dict, dtype: str) -> str:
    return next(name for name, feature in info["features"].items() if feature["dtype"] == dtype)


def test_bad_input_is_one_line_and_leaves_nothing(run_dir, tmp_path, capsys):
    out = tmp_path / "dataset"
    assert main(["export", str(tmp_path), "--out", str(out)]) == 2
    assert "not a training run folder (no transitions.jsonl)" in capsys.readouterr().err
    out.mkdir()
    assert main(["export", str(run_dir), "--out", str(out)]) == 2
    assert f"--out {out} already exists" in capsys.readouterr().err
    out.rmdir()
    broken = tmp_path / "broken"
    broken.mkdir()
    for name in ("transitions.jsonl", "checkpoint.pt", "run.json"):
        (broken / name).write_bytes((run_dir / name).read_bytes())
    (broken / "observations").mkdir()  # all heightmaps but the first are gone: it fails mid-export
    first = "0000000.npz"
    (broken / "observations" / first).write_bytes((run_dir / "observations" / first).read_bytes())
    assert main(["export", str(broken), "--out", str(out)]) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "observations: observation 1 unreadable" in error
    assert sorted(p.name for p in tmp_path.iterdir()) == ["broken"]


def test_an_older_log_without_ids_exports_with_the_same_columns(run_dir, tmp_path):
    """A log from before the rows named their observations, with fewer columns and no run.json (an
    early real run's): the ids come from the checkpoint, the missing columns are null."""
    real = tmp_path / "real"
    real.mkdir()
    (real / "checkpoint.pt").write_bytes((run_dir / "checkpoint.pt").read_bytes())
    (real / "observations").mkdir()
    for stored in (run_dir / "observations").iterdir():
        (real / "observations" / stored.name).write_bytes(stored.read_bytes())
    keep = ("step", "episode", "kind", "row", "col", "rotation", "reward", "success", "refused", "reason",
            "loss")
    logged = [json.loads(line) for line in (run_dir / "transitions.jsonl").read_text().splitlines()]
    real_rows = [{k: row[k] for k in keep} for row in logged]
    (real / "transitions.jsonl").write_text("".join(json.dumps(row) + "\n" for row in real_rows))
    out = tmp_path / "dataset"
    assert main(["export", str(real), "--out", str(out)]) == 0
    info = json.loads((out / "meta" / "info.json").read_text())
    paths = sorted(out.glob("data/chunk-000/*.parquet"))
    rows = [row for path in paths for row in pq.read_table(path).to_pylist()]
    assert list(rows[0]) == list(info["features"]) and len(rows) == STEPS
    assert all(r["q_value"] is None and r["action.position"] is None for r in rows)
    assert [r["next.done"] for r in rows] == [log["done"] for log in logged]  # each episode's last action
