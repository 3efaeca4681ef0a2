"""Kill -9 in the middle of a training run, resume it, and get exactly what an uninterrupted run
with the same seed gives: the same transitions and the same weights. Real simulated cell."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from twin.errors import ConfigError
from twin.learning.checkpoint import load_checkpoint, save_checkpoint

STEPS = 30
KILL_AFTER = 15
TRAIN = [sys.executable, "-m", "twin.cli", "train", "--objects", "3", "--seed", "7", "--quiet",
         "--optimiser", "adam", "--lr", "1e-3"]
ENV = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}


def _rows(run_dir: Path) -> list[dict]:
    rows = [json.loads(line) for line in (run_dir / "transitions.jsonl").read_text().splitlines()]
    for row in rows:
        row.pop("wall_s")  # timing is the only field allowed to differ
    return rows


def _rows_written(run_dir: Path) -> int:
    path = run_dir / "transitions.jsonl"
    return path.read_text().count("\n") if path.exists() else 0


@pytest.mark.slow
def test_killed_run_resumes_to_the_same_transitions_and_weights(tmp_path):
    whole, killed = tmp_path / "whole", tmp_path / "killed"
    reference = subprocess.Popen([*TRAIN, "--steps", str(STEPS), "--out", str(whole)], env=ENV,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    victim = subprocess.Popen([*TRAIN, "--steps", str(STEPS), "--out", str(killed)], env=ENV,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 240
    while _rows_written(killed) < KILL_AFTER:
        assert victim.poll() is None, "the run ended before it could be killed"
        assert time.monotonic() < deadline
        time.sleep(0.05)
    victim.send_signal(signal.SIGKILL)  # mid-step 16: the step in flight is lost
    victim.wait()
    assert _rows_written(killed) < STEPS
    resumed = subprocess.run([*TRAIN[:4], "--resume", str(killed), "--quiet"], env=ENV,
                             capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert reference.wait(timeout=300) == 0, reference.stderr.read()[-2000:]

    assert len(_rows(whole)) == STEPS
    assert _rows(killed) == _rows(whole)
    kinds = {row["kind"] for row in _rows(whole)}
    assert kinds == {"push", "grasp"}  # the run exercised both networks
    final_whole = load_checkpoint(whole / "checkpoint.pt")
    final_killed = load_checkpoint(killed / "checkpoint.pt")
    assert final_killed["state"]["step"] == STEPS
    for name, tensor in final_whole["model"].items():
        assert torch.equal(tensor, final_killed["model"][name]), name
    assert final_whole["learner"]["replay"] == final_killed["learner"]["replay"]


def test_torn_or_foreign_checkpoint_is_a_one_line_error(tmp_path):
    path = tmp_path / "checkpoint.pt"
    save_checkpoint(path, {"model": {"w": torch.ones(3)}})
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(ConfigError, match="cannot be read"):
        load_checkpoint(path)
    torch.save({"weights": 1}, path)
    with pytest.raises(ConfigError, match="not a twin checkpoint"):
        load_checkpoint(path)
    with pytest.raises(ConfigError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.pt")


def test_checkpoint_write_is_atomic_and_leaves_no_temp_files(tmp_path):
    path = tmp_path / "checkpoint.pt"
    for step in range(3):
        save_checkpoint(path, {"step": step})
    assert load_checkpoint(path)["step"] == 2
    assert [p.name for p in tmp_path.iterdir()] == ["checkpoint.pt"]
