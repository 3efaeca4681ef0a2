"""`twin train --actors 2`: two simulated cells as Ray actors feeding one learner. Killed with
SIGKILL mid-run and resumed, the run has every executed action exactly once: each cell's log rows
chain observation to observation with no gap or repeat, and the replay holds every transition once.
Uses the session's local Ray (the run joins it with --ray-address, as on a cluster)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from twin.learning.checkpoint import load_checkpoint

STEPS = 8
KILL_AFTER = 3
ENV = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}


def _rows(run_dir: Path) -> list[dict]:
    path = run_dir / "transitions.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []


@pytest.mark.slow
def test_killed_two_cell_run_resumes_with_no_action_lost_or_doubled(tmp_path, local_ray):
    address = local_ray.get_runtime_context().gcs_address
    run_dir = tmp_path / "run"
    train = [sys.executable, "-m", "twin.cli", "train", "--quiet", "--ray-address", address]
    victim = subprocess.Popen([*train, "--objects", "3", "--seed", "7", "--actors", "2", "--broadcast-every",
                               "2", "--steps", str(STEPS), "--out", str(run_dir)], env=ENV,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 180
    while len(_rows(run_dir)) < KILL_AFTER:
        assert victim.poll() is None, victim.stderr.read().decode()[-2000:]
        assert time.monotonic() < deadline
        time.sleep(0.05)
    victim.send_signal(signal.SIGKILL)  # both cells have a step in flight
    victim.wait()
    assert len(_rows(run_dir)) < STEPS
    resumed = subprocess.run([*train, "--resume", str(run_dir)], env=ENV, capture_output=True, text=True,
                             timeout=240)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert json.loads(resumed.stdout.strip().splitlines()[-1])["actors"] == 2

    rows = _rows(run_dir)
    assert [row["step"] for row in rows] == list(range(STEPS))
    assert {row["cell"] for row in rows} == {0, 1}
    for cell in (0, 1):  # each cell's actions follow one another: a lost step would break the chain
        mine = [row for row in rows if row["cell"] == cell]
        for before, after in zip(mine, mine[1:], strict=False):
            if not before["done"]:
                assert after["state_id"] == before["next_id"] and after["episode"] == before["episode"]
        assert len({row["state_id"] for row in mine}) == len(mine)  # nor any action twice
    final = load_checkpoint(run_dir / "checkpoint.pt")
    learner = final["learner"]
    assert learner["recorded"] == STEPS
    recorded = [row["step"] for row in learner["replay"]]
    recorded += [row["step"] for _, row, _ in learner["streams"] if row is not None]
    assert sorted(recorded) == list(range(STEPS))  # every transition in the replay (or waiting) once
    for snapshot in final["actors"]["cells"]:  # what a resume would replay is what the log says
        mine = [row for row in rows if row["cell"] == snapshot["index"]]
        if snapshot["in_episode"]:
            episode = [row for row in mine if row["episode"] == mine[-1]["episode"]]
            pixels = [[row["row"], row["col"]] for row in episode]
            assert [action["pixel"] for action in snapshot["episode_actions"]] == pixels
