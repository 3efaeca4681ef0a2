"""`twin calibrate --mode real` end to end against the controller emulator on loopback: the routine
runs through the HRSS driver and the emulator's camera stream and finds the emulator's own camera
pose (which the twin is not told); nothing moves without confirmation. The board is the emulator's
own option (`twin emulate --board`, EmulatorSettings.board); the last test drives both sides
through the command line, as a technician rehearsing calibration would.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import numpy as np
import pytest

from calibration.calib_file import load_calibration
from calibration.transforms import pose_error
from twin.config import DEFAULT_CELL_FILE, load_cell_config
from twin.kinematics import Kinematics
from twin.real import hrss_protocol as hp
from twin.real.emulator import CellDifferences, Emulator, EmulatorSettings
from twin.real.emulator.cell import EmulatedCell

MOTION_NAMES = {c.name for c in hp.MOTION_COMMANDS}


@pytest.fixture
def fast_cell(tmp_path):
    """The shipped cell with the speed cap lifted, so the emulated arm moves at full speed."""
    path = tmp_path / "cell.toml"
    path.write_text(DEFAULT_CELL_FILE.read_text().replace("max_override_pct = 20", "max_override_pct = 100"))
    return path


@pytest.fixture
def emulator(fast_cell, tmp_path):
    settings = EmulatorSettings(
        ports=(0, 0, 0), camera_port=0, scenario="random-1", seed=3, log_path=tmp_path / "emulator.jsonl",
        board=True,
    )
    emu = Emulator(load_cell_config(fast_cell), settings).start()
    yield emu
    emu.stop()


def _calibrate(emu, fast_cell, *extra: str) -> subprocess.CompletedProcess:
    return _calibrate_at(emu.ports, emu.camera_port, fast_cell, *extra)


def _calibrate_at(ports, camera_port: int, fast_cell, *extra: str) -> subprocess.CompletedProcess:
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
        ",".join(str(p) for p in ports),
        "--camera",
        f"emulator:{camera_port}",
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


def test_twin_emulate_board_lets_twin_calibrate_find_the_emulators_camera(fast_cell, tmp_path) -> None:
    """Both sides from the command line: `twin emulate --board` with its camera well off the
    configured pose, `twin calibrate --mode real` against it; the calibration finds the emulator's
    camera within 1 mm and 0.1 degree, and `twin run --mode real --calibration` with it clears a
    scene on that cell."""
    shift, tilt = (0.010, -0.008, 0.006), (1.0, -0.8, 0.6)  # metres, degrees: off the config
    emulate = [sys.executable, "-m", "twin.cli", "emulate", "--board", "--json", "--cell", str(fast_cell),
               "--port", "0", "--event-port", "0", "--file-port", "0", "--camera-port", "0",
               "--scenario", "random-1", "--seed", "3", "--log", str(tmp_path / "emulator.jsonl"),
               "--camera-shift", *map(str, shift), "--camera-tilt", *map(str, tilt)]
    # its stderr goes to a file: a pipe nobody reads fills up and blocks the emulator's next warning
    errors = tmp_path / "emulator.err"
    with open(errors, "w") as error_file:
        server = subprocess.Popen(emulate, stdout=subprocess.PIPE, stderr=error_file, text=True,
                                  env=dict(os.environ, MUJOCO_GL="egl"))
    try:
        info = json.loads(server.stdout.readline() or "{}")
        assert info.get("board") is True, errors.read_text()[-2000:] if server.poll() is not None else info
        out = tmp_path / "calibration.json"
        result = _calibrate_at(info["ports"], info["camera_port"], fast_cell, "--poses", "8", "--yes",
                               "--json", "--out", str(out))
    finally:
        server.send_signal(signal.SIGINT)
        server.wait(timeout=30)
    assert result.returncode == 0, result.stderr[-2000:]
    assert json.loads(result.stdout.strip().splitlines()[-1])["accepted"]
    differences = CellDifferences(camera_shift_m=shift, camera_tilt_deg=tilt)
    twin_of_the_emulator = EmulatedCell(load_cell_config(fast_cell), "random-1", 3, differences, camera=False)
    truth = twin_of_the_emulator.world.camera_pose
    assert pose_error(load_cell_config().camera.pose, truth)[0] > 10.0  # the config is well off ...
    mm, deg = pose_error(load_calibration(out).camera_pose, truth)
    assert mm < 1.0 and deg < 0.1, f"calibration off the emulator's camera by {mm:.3f} mm, {deg:.4f} deg"

    # ... and with that file the policy clears a scene on the same cell (the board taken off)
    settings = EmulatorSettings(ports=(0, 0, 0), camera_port=0, scenario="static-easy", seed=1,
                                log_path=tmp_path / "run-emulator.jsonl", differences=differences)
    cell = Emulator(load_cell_config(fast_cell), settings).start()
    try:
        run = subprocess.run(
            [sys.executable, "-m", "twin.cli", "run", "--mode", "real", "--robot", "127.0.0.1",
             "--robot-ports", ",".join(map(str, cell.ports)), "--camera", f"emulator:{cell.camera_port}",
             "--calibration",
             str(out), "--cell", str(fast_cell), "--max-speed", "100", "--yes", "--json", "--episodes", "1"],
            capture_output=True, text=True, timeout=240)
        remaining = cell.cell.world.objects_in_workspace()
    finally:
        cell.stop()
    assert run.returncode == 0, run.stderr[-2000:]
    assert remaining == [] and json.loads(run.stdout.strip().splitlines()[-1])["completion"] == 1.0
