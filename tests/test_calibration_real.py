"""`twin calibrate --mode real` end to end against the controller emulator on loopback: the routine
runs through the HRSS driver and the emulator's camera stream and finds the emulator's own camera
pose (which the twin is not told); nothing moves without confirmation.

The emulator has no option yet to glue the board on its gripper, so these tests add the board body
to the emulator's SimWorld while it is built, exactly as the twin rig does.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from calibration.board import BoardSpec
from calibration.calib_file import load_calibration
from calibration.pose_plan import nominal_board_mount
from calibration.sim_rig import add_board_body
from calibration.transforms import pose_error
from twin.config import DEFAULT_CELL_FILE, load_cell_config
from twin.kinematics import Kinematics
from twin.real import hrss_protocol as hp
from twin.real.emulator import Emulator, EmulatorSettings

MOTION_NAMES = {c.name for c in hp.MOTION_COMMANDS}


@pytest.fixture
def fast_cell(tmp_path):
    """The shipped cell with the speed cap lifted, so the emulated arm moves at full speed."""
    path = tmp_path / "cell.toml"
    path.write_text(DEFAULT_CELL_FILE.read_text().replace("max_override_pct = 20", "max_override_pct = 100"))
    return path


@pytest.fixture
def emulator(fast_cell, tmp_path, monkeypatch):
    import twin.sim.world as world_module

    board = BoardSpec()

    class WorldWithBoard(world_module.SimWorld):
        def __init__(self, config, seed=0, extra_spec=None) -> None:
            super().__init__(
                config, seed, extra_spec=lambda spec: add_board_body(spec, board, nominal_board_mount(board))
            )

    monkeypatch.setattr(world_module, "SimWorld", WorldWithBoard)
    settings = EmulatorSettings(
        ports=(0, 0, 0), camera_port=0, scenario="random-1", seed=3, log_path=tmp_path / "emulator.jsonl"
    )
    emu = Emulator(load_cell_config(fast_cell), settings).start()
    monkeypatch.undo()
    yield emu
    emu.stop()


def _calibrate(emu, fast_cell, *extra: str) -> subprocess.CompletedProcess:
    command = [
        sys.executable,
        "-m",
        "twin.cli",
        "calibrate",
        "--mode",
        "real",
        "--robot",
        "127.0.0.1",
        "--robot-ports",
        ",".join(str(p) for p in emu.ports),
        "--camera",
        f"emulator:{emu.camera_port}",
        "--cell",
        str(fast_cell),
        "--max-speed",
        "100",
        *extra,
    ]
    return subprocess.run(command, capture_output=True, text=True, timeout=240, stdin=subprocess.DEVNULL)


def test_the_routine_finds_the_emulators_camera_through_the_real_driver(
    emulator, fast_cell, tmp_path
) -> None:
    out = tmp_path / "calibration.json"
    result = _calibrate(emulator, fast_cell, "--poses", "8", "--yes", "--json", "--out", str(out))
    assert result.returncode == 0, result.stderr[-2000:]
    figures = json.loads(result.stdout.strip().splitlines()[-1])
    assert figures["accepted"] and figures["views"] >= 7
    calibration = load_calibration(out)
    truth = emulator.cell.world.camera_pose
    assert pose_error(load_cell_config().camera.pose, truth)[0] > 3.0  # the config is off ...
    mm, deg = pose_error(calibration.camera_pose, truth)
    assert mm < 1.0 and deg < 0.1  # ... the calibration is not
    kinematics = Kinematics()
    motions = [r for r in emulator.log_records() if r["name"] in MOTION_NAMES]
    assert len(motions) > 10
    for record in motions:  # every command that reached the controller was within the joint limits
        joints = np.radians(record["args"]["joints_deg"])
        assert np.all(joints >= kinematics.lower - 1e-6) and np.all(joints <= kinematics.upper + 1e-6)


def test_nothing_moves_without_confirmation(emulator, fast_cell) -> None:
    result = _calibrate(emulator, fast_cell, "--poses", "10")
    assert result.returncode == 2, result.stderr
    assert emulator.controller.servo is False  # asked before the servo went on
    assert result.stderr.strip().splitlines()[-1] == (
        "twin calibrate: error: refusing to move without confirmation: run interactively or pass --yes"
    ), result.stderr
    assert not [r for r in emulator.log_records() if r["name"] in MOTION_NAMES]
