"""The calibration file: round trip, atomic write, and one-line errors for corrupt or mismatched files."""

from __future__ import annotations

import json

import numpy as np
import pytest

from calibration.board import BoardSpec
from calibration.calib_file import Calibration, load_calibration, save_calibration
from twin.cli import main
from twin.errors import ConfigError
from twin.types import CameraIntrinsics

INTRINSICS = CameraIntrinsics(640, 480, 617.0, 617.0, 320.0, 240.0)


def _calibration() -> Calibration:
    pose = np.eye(4)
    pose[:3, :3] = np.diag([1.0, -1.0, -1.0])
    pose[:3, 3] = [0.001, 0.42, 0.225]
    return Calibration(
        camera_pose=pose,
        intrinsics=INTRINSICS,
        depth_scale=1.002,
        method="park+reprojection",
        residuals={
            "median_mm": 0.4,
            "max_mm": 1.1,
            "median_deg": 0.05,
            "max_deg": 0.12,
            "heldout_median_mm": 0.5,
            "heldout_median_deg": 0.06,
        "heldout_px": 0.2,
            "reprojection_px": 0.2,
            "depth_median_mm": 0.9,
        },
        board=BoardSpec(),
        camera_serial="sim",
        date="2026-12-13T06:00:00+00:00",
    )


def test_round_trip_keeps_every_field(tmp_path) -> None:
    path = save_calibration(_calibration(), tmp_path / "cal.json")
    loaded = load_calibration(path)
    assert np.allclose(loaded.camera_pose, _calibration().camera_pose)
    assert loaded.intrinsics == INTRINSICS and loaded.board == BoardSpec()
    assert loaded.residuals["heldout_median_mm"] == 0.5 and loaded.method == "park+reprojection"
    assert loaded.source == str(path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cal.json"]  # no temp file left behind


def _write(tmp_path, mutate) -> str:
    data = _calibration().to_dict()
    mutate(data)
    path = tmp_path / "cal.json"
    path.write_text(json.dumps(data))
    return str(path)


@pytest.mark.parametrize(
    ("mutate", "field"),
    [
        (lambda d: d.update(version=7), "version"),
        (lambda d: d.pop("camera_pose"), "camera_pose"),
        (lambda d: d.update(camera_pose=[[1, 0, 0], [0, 1, 0]]), "camera_pose"),
        (lambda d: d["camera_pose"][0].__setitem__(0, 2.0), "camera_pose"),
        (lambda d: d["intrinsics"].__setitem__("fx", "wide"), "intrinsics.fx"),
        (lambda d: d.update(depth_scale=7.0), "depth_scale"),
        (lambda d: d["residuals"].pop("median_mm"), "median_mm"),
        (lambda d: d["board"].__setitem__("dictionary", "DICT_NOPE"), "DICT_NOPE"),
    ],
)
def test_corrupt_fields_are_named_with_the_file(tmp_path, mutate, field: str) -> None:
    path = _write(tmp_path, mutate)
    with pytest.raises(ConfigError) as error:
        load_calibration(path)
    message = str(error.value)
    assert path in message and field in message and "\n" not in message


def test_not_json_and_missing_file(tmp_path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text("{ not json")
    with pytest.raises(ConfigError, match="bad.json is not valid JSON"):
        load_calibration(bad)
    with pytest.raises(ConfigError, match="does not exist"):
        load_calibration(tmp_path / "none.json")


def test_a_calibration_of_another_camera_is_refused(tmp_path) -> None:
    loaded = load_calibration(save_calibration(_calibration(), tmp_path / "cal.json"))
    with pytest.raises(ConfigError, match="camera_serial 'sim' does not match"):
        loaded.check_matches(serial="821312060044")
    with pytest.raises(ConfigError, match="1280x720"):
        loaded.check_matches(intrinsics=CameraIntrinsics(1280, 720, 900.0, 900.0, 640.0, 360.0))
    loaded.check_matches(intrinsics=INTRINSICS, serial="sim")


def test_verify_command_reports_a_corrupt_file_in_one_line(tmp_path, capsys) -> None:
    path = _write(tmp_path, lambda d: d.update(depth_scale="x"))
    assert main(["calibrate", "verify", "--calibration", path]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("twin calibrate: error: calibration file") and "depth_scale" in err
    assert len(err.splitlines()) == 1
