"""The Rerun layout a recording opens with: the 3D twin on the left; what the camera saw, the
heightmaps, masks and Q-maps in a grid on the right; the run's scalar series along the bottom.

Entity paths are defined here once and used by the recorder, so layout and logging cannot drift.
"""

from __future__ import annotations

import rerun.blueprint as rrb

from viewer.eye import EYE_POSITION, EYE_TARGET

WORLD = "world"
CAMERA = "world/camera"
CAMERA_RGB = "world/camera/rgb"
CAMERA_DEPTH = "world/camera/depth"
TWIN = "world/twin"
WORKSPACE = "world/workspace"
PRIMITIVE = "world/primitive"
HEIGHTMAP_COLOR = "heightmaps/color"
HEIGHTMAP_DEPTH = "heightmaps/depth"
MASKS = "heightmaps/masks"
QMAPS = "qmaps"
METRICS = "metrics"
JOINTS = "joints/measured_deg"
OUTCOMES = "log/outcomes"
CHOSEN = "chosen"  # child of each 2D map: the chosen pixel and rotation drawn on it


def qmap_max_path(kind: str) -> str:
    return f"{QMAPS}/{kind}/max"


def qmap_tensor_path(kind: str) -> str:
    return f"{QMAPS}/{kind}/rotations"


def metric_path(name: str) -> str:
    return f"{METRICS}/{name}"


def make_blueprint(kinds: tuple[str, ...] = ("grasp", "push")) -> rrb.Blueprint:
    """The default layout (the recording opens readable without dragging panels)."""
    maps = [
        rrb.Spatial2DView(origin=CAMERA_RGB, name="camera RGB"),
        rrb.Spatial2DView(origin=CAMERA_DEPTH, name="camera depth"),
        rrb.Spatial2DView(origin=HEIGHTMAP_COLOR, name="colour heightmap + chosen"),
        rrb.Spatial2DView(origin=HEIGHTMAP_DEPTH, name="depth heightmap"),
        rrb.Spatial2DView(origin=MASKS, name="masks"),
    ]
    maps += [rrb.Spatial2DView(origin=qmap_max_path(kind), name=f"{kind} Q (max)") for kind in kinds]
    tensors = [rrb.TensorView(origin=qmap_tensor_path(kind), name=f"{kind} Q per rotation") for kind in kinds]
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                rrb.Spatial3DView(origin=WORLD, name="twin", eye_controls=rrb.EyeControls3D(
                    position=EYE_POSITION, look_target=EYE_TARGET, eye_up=(0.0, 0.0, 1.0))),
                rrb.Tabs(rrb.Grid(*maps, grid_columns=3, name="images"), *tensors),
                column_shares=[1.0, 1.3],
            ),
            rrb.Horizontal(
                rrb.Tabs(rrb.TimeSeriesView(origin=METRICS, name="metrics"),
                         rrb.TimeSeriesView(origin=JOINTS, name="joints (deg)")),
                rrb.TextLogView(origin=OUTCOMES, name="outcomes"),
                column_shares=[2.0, 1.0],
            ),
            row_shares=[3.0, 1.0],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="expanded"),
    )
