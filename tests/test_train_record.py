"""`twin train --record` writes a Rerun recording of the training steps: what the policy saw, its
Q-maps and masks, and each outcome, on the `step` timeline, one entry per training step, and what
run it was."""

import json
import os
import subprocess
import sys

from rerun.chunk import RrdReader

STEPS = 3


def test_training_steps_are_recorded(tmp_path):
    recording, run_dir = tmp_path / "train.rrd", tmp_path / "run"
    command = [sys.executable, "-m", "twin.cli", "train", "--objects", "2", "--steps", str(STEPS),
               "--seed", "1", "--out", str(run_dir), "--record", str(recording), "--quiet"]
    result = subprocess.run(command, capture_output=True, text=True, timeout=300,
                            env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")})
    assert result.returncode == 0, result.stderr[-2000:]
    assert json.loads(result.stdout.strip().splitlines()[-1])["steps"] == STEPS
    steps: dict[str, set] = {}
    info = ""
    for chunk in RrdReader(recording).stream():
        batch = chunk.to_record_batch()
        if "step" in batch.column_names:
            steps.setdefault(chunk.entity_path, set()).update(batch.column("step").to_pylist())
        if chunk.entity_path == "/run/info":
            info += str(batch.to_pydict())
    assert "twin train" in info and str(run_dir) in info  # the run's description, from the sinks' process
    for entity in ("/qmaps/grasp/rotations", "/qmaps/push/max", "/heightmaps/masks", "/metrics/reward"):
        assert steps.get(entity) == set(range(STEPS)), (entity, steps.get(entity))
    assert set(range(STEPS)) <= steps["/heightmaps/depth"]  # and the observation after the last step
