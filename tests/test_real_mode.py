"""`twin run --mode real` end to end against the controller emulator on loopback: the shipped policy
clears a small scene in the emulator's own world, every command the emulator received was within the
limits, and guards (dry run, refusals, faults) behave."""

import json
import subprocess
import sys
import time
from datetime import date

import numpy as np
import pytest

from calibration.board import BoardSpec
from calibration.calib_file import SUMMARY_KEYS, Calibration, save_calibration
from twin.config import DEFAULT_CELL_FILE, load_cell_config
from twin.real import hrss_protocol as hp
from twin.real.emulator import Emulator, EmulatorSettings, Fault

MOTION_NAMES = {c.name for c in hp.MOTION_COMMANDS}


@pytest.fixture(scope="module")
def fast_cell(tmp_path_factory):
    """The shipped cell with the speed cap lifted, so the emulated arm moves at full speed."""
    path = tmp_path_factory.mktemp("cell") / "cell.toml"
    path.write_text(DEFAULT_CELL_FILE.read_text().replace("max_override_pct = 20", "max_override_pct = 100"))
    return path


def _start(fast_cell, tmp_path, scenario="static-easy", seed=1, faults=()):
    settings = EmulatorSettings(ports=(0, 0, 0), camera_port=0, scenario=scenario, seed=seed,
                                log_path=tmp_path / "emulator.jsonl", faults=tuple(faults))
    return Emulator(load_cell_config(fast_cell), settings).start()


def _calibration_from_truth(emu, tmp_path):
    """A calibration file holding the emulator's true camera pose (the routine itself is tested in
    the calibration tests; here it only has to be right)."""
    config = load_cell_config()
    residuals = dict.fromkeys(SUMMARY_KEYS, 0.1)
    calibration = Calibration(camera_pose=emu.cell.world.camera_pose, intrinsics=config.camera.intrinsics,
                              depth_scale=1.0, method="truth", residuals=residuals, board=BoardSpec(),
                              camera_serial="emulator", date=str(date.today()))
    return save_calibration(calibration, tmp_path / "calibration.json")


def _run(emu, fast_cell, calibration, *extra, timeout=240):
    ports = ",".join(str(p) for p in emu.ports)
    command = [sys.executable, "-m", "twin.cli", "run", "--mode", "real", "--robot", "127.0.0.1",
               "--robot-ports", ports, "--camera", f"emulator:{emu.camera_port}", "--calibration",
               str(calibration), "--cell", str(fast_cell), "--max-speed", "100", "--yes", *extra]
    return subprocess.run(command, capture_output=True, text=True, timeout=timeout)


def _motion_joints(emu) -> np.ndarray:
    records = [r for r in emu.log_records() if r["name"] in MOTION_NAMES]
    return np.array([r["args"]["joints_deg"] for r in records]).reshape(-1, 6)


def test_the_policy_clears_a_scene_on_the_emulated_cell(fast_cell, tmp_path):
    emu = _start(fast_cell, tmp_path)
    try:
        calibration = _calibration_from_truth(emu, tmp_path)
        result = _run(emu, fast_cell, calibration, "--json", "--episodes", "1")
        remaining = emu.cell.world.objects_in_workspace()
        joints = _motion_joints(emu)
    finally:
        emu.stop()
    assert result.returncode == 0, result.stderr[-2000:]
    summary = json.loads(result.stdout.strip().splitlines()[-1])
    assert summary["mode"] == "real"
    assert remaining == [], f"objects left on the emulator's table: {remaining}\n{result.stdout[-3000:]}"
    assert summary["completion"] == 1.0
    assert summary["mirror_rate_hz"] >= 100
    # every motion the emulator received was inside the joint limits
    lower, upper = np.degrees(load_kinematic_limits())
    assert len(joints) > 0
    assert np.all(joints >= lower - 1e-6) and np.all(joints <= upper + 1e-6)


def load_kinematic_limits():
    from twin.kinematics import Kinematics

    kinematics = Kinematics(load_cell_config().robot.tcp_offset)
    return np.asarray(kinematics.lower), np.asarray(kinematics.upper)


def test_a_dry_run_sends_no_motion(fast_cell, tmp_path):
    emu = _start(fast_cell, tmp_path)
    try:
        calibration = _calibration_from_truth(emu, tmp_path)
        result = _run(emu, fast_cell, calibration, "--dry-run", "--episodes", "1", timeout=120)
        sent = _motion_joints(emu)
    finally:
        emu.stop()
    assert result.returncode == 0, result.stderr[-2000:]
    assert "dry run: would send" in result.stdout
    assert len(sent) == 0


def test_a_dropped_link_mid_motion_stops_the_run_with_a_reason(fast_cell, tmp_path):
    emu = _start(fast_cell, tmp_path, faults=[Fault("drop", in_motion_s=0.3)])
    try:
        calibration = _calibration_from_truth(emu, tmp_path)
        result = _run(emu, fast_cell, calibration, "--episodes", "1", timeout=120)
        ended = time.monotonic()
        fired = emu.faults.fired_at.get("drop")
    finally:
        emu.stop()
    assert result.returncode != 0
    assert fired is not None, f"the fault never fired, the run ended first: {result.stderr[-1500:]}"
    assert ended - fired < 1.5, f"the run took {ended - fired:.2f} s to end after the link dropped"
    last = result.stderr.strip().splitlines()[-1]
    assert last.startswith("twin run: error:") and ("link" in last or "connection" in last), last


def test_missing_calibration_is_a_one_line_error(tmp_path):
    command = [sys.executable, "-m", "twin.cli", "run", "--mode", "real", "--robot", "127.0.0.1",
               "--calibration", str(tmp_path / "none.json")]
    result = subprocess.run(command, capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    missing = tmp_path / "none.json"
    assert result.stderr.strip() == f"twin run: error: calibration file {missing} does not exist"


def test_online_training_on_the_emulated_cell_checkpoints_every_action(fast_cell, tmp_path):
    import torch

    from twin.learning.checkpoint import load_checkpoint, save_checkpoint
    from twin.learning.config import LearningConfig
    from twin.learning.network import PushGraspNet

    torch.manual_seed(0)
    config = LearningConfig()
    net = PushGraspNet(config.backbone, config.num_rotations)
    start = tmp_path / "sim.pt"
    save_checkpoint(start, {"model": net.state_dict(), "config": config.to_dict()})
    emu = _start(fast_cell, tmp_path, seed=1)
    try:
        calibration = _calibration_from_truth(emu, tmp_path)
        run_dir = tmp_path / "real-run"
        result = _run(emu, fast_cell, calibration, "--policy", "learned", "--checkpoint", str(start),
                      "--train", "--out", str(run_dir), "--episodes", "1", "--json", timeout=400)
    finally:
        emu.stop()
    assert result.returncode == 0, result.stderr[-2000:]
    summary = json.loads(result.stdout.strip().splitlines()[-1])
    rows = [json.loads(line) for line in (run_dir / "transitions.jsonl").read_text().splitlines()]
    assert len(rows) == summary["actions"] > 0
    assert {"row", "col", "q", "explored", "state_id", "next_id"} <= set(rows[0])  # twin train's schema
    assert all((run_dir / "observations" / f"{row['next_id']:07d}.npz").is_file() for row in rows)
    trained = load_checkpoint(run_dir / "checkpoint.pt")
    assert trained["state"]["step"] == len(rows)
    changed = [name for name, value in trained["model"].items()
               if value.dtype.is_floating_point and not torch.equal(value, net.state_dict()[name])]
    assert changed, "no weight changed: nothing was learned on the cell"
