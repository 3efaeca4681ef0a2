"""`twin fk` / `twin ik` as people and scripts use them: JSON out, negative numbers, clear errors."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from twin.cli import main


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_fk_home_prints_hiwins_value(capsys):
    code, out, _ = run(capsys, "fk", "--deg", "0", "0", "0", "0", "-90", "0", "--json")
    assert code == 0
    result = json.loads(out)
    np.testing.assert_allclose(result["xyz_mm"], [0, 368, 293.5], atol=1e-3)
    np.testing.assert_allclose(result["abc_deg"], [180, 0, 90], atol=1e-3)


def test_fk_frames_differ_along_the_approach(capsys):
    _, tool0, _ = run(capsys, "fk", "--deg", "0", "0", "0", "0", "-90", "0", "--json", "--frame", "tool0")
    _, tcp, _ = run(
        capsys,
        "fk",
        "--deg",
        "0",
        "0",
        "0",
        "0",
        "-90",
        "0",
        "--json",
        "--frame",
        "tcp",
        "--tcp-offset",
        "0.08",
    )
    _, longer, _ = run(
        capsys,
        "fk",
        "--deg",
        "0",
        "0",
        "0",
        "0",
        "-90",
        "0",
        "--json",
        "--frame",
        "tcp",
        "--tcp-offset",
        "0.1",
    )
    z = [json.loads(text)["xyz_mm"][2] for text in (tool0, tcp, longer)]
    np.testing.assert_allclose(z, [293.5, 213.5, 193.5], atol=1e-3)


def test_ik_inverts_fk_through_the_command_line(capsys):
    joints = ["12.5", "-20", "35", "-40", "-60", "75"]
    _, out, _ = run(capsys, "fk", "--deg", *joints, "--json")
    pose = json.loads(out)
    xyzabc = [f"{v:.6f}" for v in pose["xyz_mm"] + pose["abc_deg"]]
    code, out, _ = run(
        capsys, "ik", "--xyzabc", *xyzabc, "--seed-deg", "10", "-15", "30", "-35", "-55", "70", "--json"
    )
    assert code == 0
    np.testing.assert_allclose(json.loads(out)["joints_deg"], [float(j) for j in joints], atol=1e-3)


def test_ik_unreachable_is_one_line_and_nonzero(capsys):
    code, out, err = run(capsys, "ik", "--xyzabc", "0", "900", "293.5", "180", "0", "90", "--json")
    assert code == 2 and out == ""
    assert err.count("\n") == 1
    assert err.startswith("twin ik: error: tool0 at [0.0, 900.0, 293.5] mm: the wrist centre would be")


def test_fk_refuses_joints_beyond_the_limits(capsys):
    code, _, err = run(capsys, "fk", "--deg", "0", "0", "0", "0", "-120", "0")
    assert code == 2
    assert "joint_5 = -120 deg is outside its limits -115..115 deg" in err


def test_bad_tcp_offset_is_a_clear_error(capsys):
    code, _, err = run(capsys, "fk", "--deg", "0", "0", "0", "0", "-90", "0", "--tcp-offset", "2")
    assert code == 2 and "argument --tcp-offset: expected a finite number in 0..0.5, got '2'" in err


def test_console_script_takes_negative_numbers_as_typed():
    result = subprocess.run(
        [sys.executable, "-m", "twin.cli", "fk", "--deg", "0", "0", "0", "0", "-90", "0", "--json"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["xyz_mm"] == pytest.approx([0, 368, 293.5], abs=1e-3)
