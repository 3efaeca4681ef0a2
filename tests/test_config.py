"""The cell config: defaults load, and every kind of bad file names what is wrong."""

import numpy as np
import pytest

from twin.config import load_cell_config, rotation_from_rpy
from twin.errors import ConfigError


def test_defaults_load_and_camera_looks_down_at_the_workspace():
    config = load_cell_config()
    pose = config.camera.pose
    optical_axis = pose[:3, 2]
    np.testing.assert_allclose(optical_axis, [0, 0, -1], atol=1e-12)
    ws = config.workspace
    centre = np.array([(ws.x_min + ws.x_max) / 2, (ws.y_min + ws.y_max) / 2, ws.table_z])
    to_centre = centre - pose[:3, 3]
    assert np.dot(to_centre / np.linalg.norm(to_centre), optical_axis) > 0.99
    assert config.camera.intrinsics.matrix[0, 0] == config.camera.fx


def test_rpy_is_z_y_x():
    rotation = rotation_from_rpy(np.radians([0.0, 0.0, 90.0]))
    np.testing.assert_allclose(rotation @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    rotation = rotation_from_rpy(np.radians([90.0, 0.0, 90.0]))
    np.testing.assert_allclose(rotation @ [0, 1, 0], [0, 0, 1], atol=1e-12)  # Rx first, then Rz


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda t: t.replace("fx = 617.0", "fx = \"wide\""), "camera.fx = 'wide': expected a number"),
        (lambda t: t.replace("tcp_offset = 0.105", "tcp_offst = 0.105"), "unknown key 'tcp_offst'"),
        (lambda t: t.replace("position = [0.0, 0.42, 0.225]", "position = [0.0, 0.42]"), "expected 3"),
        (lambda t: t.replace("heightmap_size = 224", ""), "missing key 'heightmap_size'"),
        (lambda t: t + "\n[[broken", "not valid TOML"),
    ],
)
def test_bad_files_name_the_problem(tmp_path, edit, message):
    from twin.config import DEFAULT_CELL_FILE

    path = tmp_path / "cell.toml"
    path.write_text(edit(DEFAULT_CELL_FILE.read_text()))
    with pytest.raises(ConfigError) as error:
        load_cell_config(path)
    assert message in str(error.value)
    assert str(path) in str(error.value)
    assert "\n" not in str(error.value)


def test_missing_file_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_cell_config(tmp_path / "nope.toml")
