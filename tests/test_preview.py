"""The twin preview refuses a plan that would put the arm into the table or an observed object, and
passes a clean one."""

import numpy as np
import pytest

from twin.config import load_cell_config
from twin.errors import SafetyError
from twin.kinematics import Kinematics
from twin.motion import MotionPlan, MotionPlanner, MoveSegment
from twin.real.preview import TwinPreview
from twin.safety import SafetyLimits
from twin.types import Heightmaps


@pytest.fixture(scope="module")
def cell():
    config = load_cell_config()
    kinematics = Kinematics(config.robot.tcp_offset)
    planner = MotionPlanner(kinematics, SafetyLimits.from_config(config, kinematics), config)
    return config, kinematics, planner, TwinPreview(config)


def _heightmaps(config, boxes=()) -> Heightmaps:
    """A heightmap with axis-aligned boxes (x0, x1, y0, y1, height) in Base metres."""
    ws, n = config.workspace, config.workspace.heightmap_size
    depth = np.zeros((n, n), np.float32)
    xs = ws.x_min + (np.arange(n) + 0.5) * (ws.x_max - ws.x_min) / n
    ys = ws.y_min + (np.arange(n) + 0.5) * (ws.y_max - ws.y_min) / n
    for x0, x1, y0, y1, h in boxes:
        rows, cols = (ys >= y0) & (ys <= y1), (xs >= x0) & (xs <= x1)
        depth[np.ix_(rows, cols)] = h
    return Heightmaps(np.zeros((n, n, 3), np.uint8), depth, ws.bounds)


def test_a_grasp_on_a_small_block_previews_clean(cell):
    config, _, planner, preview = cell
    preview.update_scene(_heightmaps(config, [(-0.01, 0.01, 0.41, 0.43, 0.02)]))
    park = np.radians(config.robot.park_deg)
    plan = planner.plan_grasp(0.0, 0.42, config.workspace.table_z + 0.02, 0.0, park)
    preview.check(plan)


def test_a_grasp_into_a_tall_object_is_refused(cell):
    config, _, planner, preview = cell
    # a 12 cm tall box around the target: the fingertips fit, the gripper body does not
    preview.update_scene(_heightmaps(config, [(-0.05, 0.05, 0.37, 0.47, 0.12)]))
    park = np.radians(config.robot.park_deg)
    plan = planner.plan_grasp(0.0, 0.42, config.workspace.table_z + 0.02, 0.0, park)
    with pytest.raises(SafetyError, match="would touch an object"):
        preview.check(plan)


def test_a_trajectory_into_the_table_is_refused(cell):
    config, kinematics, _, preview = cell
    preview.update_scene(_heightmaps(config))
    from twin.poses import top_down_pose

    above = kinematics.ik(top_down_pose([0.0, 0.42, config.workspace.table_z + 0.05], 0.0), frame="tcp")
    into = kinematics.ik(top_down_pose([0.0, 0.42, config.workspace.table_z - 0.01], 0.0), frame="tcp",
                         q_current=above)
    descend = MoveSegment("descend", np.array([0.0, 1.0]), np.vstack([above, into]))
    plan = MotionPlan("test", segments=[descend])
    with pytest.raises(SafetyError, match="table"):
        preview.check(plan)


def test_the_height_field_stands_where_the_heightmap_says(cell):
    import mujoco

    config, _, _, preview = cell
    preview.update_scene(_heightmaps(config, [(0.08, 0.12, 0.29, 0.33, 0.04)]))  # off-centre in x and y
    model, data = preview._model, preview._data
    mujoco.mj_forward(model, data)
    geom_id = np.zeros(1, np.int32)

    def surface(x, y):
        start = np.array([x, y, config.workspace.table_z + 0.3])
        distance = mujoco.mj_ray(model, data, start, np.array([0.0, 0.0, -1.0]), None, 1, -1, geom_id)
        return start[2] - distance

    table = config.workspace.table_z
    assert surface(0.10, 0.31) == pytest.approx(table + 0.04, abs=2e-3)
    assert surface(-0.10, 0.31) == pytest.approx(table, abs=2e-3)  # mirrored in x: empty
    assert surface(0.10, 0.53) == pytest.approx(table, abs=2e-3)  # mirrored in y: empty
