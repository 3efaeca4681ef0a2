"""`twin calibrate` end to end: board output, the sim routine's JSON, refusal over the thresholds,
--force, and the touch test on the saved file."""

from __future__ import annotations

import json
import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from calibration.calib_file import load_calibration  # noqa: E402
from twin.cli import main  # noqa: E402


def _last_json(out: str) -> dict:
    return json.loads(out.strip().splitlines()[-1])


def test_board_command_writes_the_board_and_its_parameters(tmp_path, capsys) -> None:
    path = tmp_path / "board.png"
    assert main(["calibrate", "board", "--out", str(path), "--squares", "5x4", "--square-mm", "20",
                 "--marker-mm", "15", "--dpi", "200", "--json"]) == 0
    figures = _last_json(capsys.readouterr().out)
    assert path.exists() and figures["width_mm"] == pytest.approx(100.0) and figures["squares_y"] == 4


def test_bad_board_arguments_are_one_line_errors(tmp_path, capsys) -> None:
    assert main(["calibrate", "board", "--out", str(tmp_path / "b.png"), "--squares", "8by6"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "8by6" in err[0]
    assert main(["calibrate", "board", "--out", str(tmp_path / "b.png"), "--marker-mm", "30"]) == 2
    assert "marker_length" in capsys.readouterr().err


def test_a_calibration_over_the_threshold_is_refused_then_forced(tmp_path, capsys) -> None:
    out = tmp_path / "cal.json"
    strict = ["calibrate", "--mode", "sim", "--seed", "2", "--poses", "10", "--json", "--out", str(out),
              "--max-residual-mm", "0.001"]
    assert main(strict) == 1  # refused at run time: exit 1, bad input is 2
    captured = capsys.readouterr()
    figures = _last_json(captured.out)
    assert figures["accepted"] is False and figures["error_mm"] < 1.0  # good, but not good enough
    error = captured.err.strip().splitlines()[-1]
    assert error.startswith("twin calibrate: error: calibration refused: median per-pose residual")
    assert "0.001 mm" in error and not out.exists()

    assert main([*strict, "--force"]) == 0
    figures = _last_json(capsys.readouterr().out)
    assert figures["saved"] == str(out)
    saved = load_calibration(out)
    assert saved.forced and not saved.accepted and saved.camera_serial == "sim"

    assert main(["calibrate", "verify", "--calibration", str(out), "--seed", "2", "--json"]) == 0
    touch = _last_json(capsys.readouterr().out)
    assert touch["touch_views"] >= 4 and touch["touch_depth_median_mm"] < 1.0
    assert touch["touch_pnp_median_mm"] < 1.0 and touch["heightmap_shift_px"] < 1.0
    # The tool tip hovers over the table marker where the camera saw it, to within a millimetre
    # sideways; in height it is off by the 3 mm tool-offset error the twin gives the routine's
    # kinematics, which no camera calibration can (or should) absorb: the test makes it visible.
    assert touch["marker_xy_error_mm"] < 1.0 and touch["marker_located_error_mm"] < 1.5
    assert touch["marker_height_error_mm"] == pytest.approx(3.0, abs=1.0)
