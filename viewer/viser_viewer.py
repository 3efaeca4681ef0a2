"""The live Viser viewer: the twin in 3D with what the policy sees and decides, in a browser.

It draws the twin's own MuJoCo model (arm, gripper, table, bin, objects), the workspace outline,
the camera frustum and its coloured point cloud, a translucent ghost of the arm at the commanded
joints, the latest decision's Q-map as a heat map over the workspace (masks as an overlay), the
chosen primitive as a gripper ghost (with an arrow for pushes) and its outcome, and a panel with
the run's numbers and pause / resume / single-step buttons.

All drawing happens on the sink's thread from the event stream, and only while a browser is
connected: events only note what changed, and `tick` draws the latest of each (joint states at most
`JOINT_RATE_HZ` times a second; the point cloud, heat map and primitive once per observation or
decision). Viser keeps the scene on the server, so a browser that connects late gets the scene as
last drawn followed, within a tick, by whatever changed while nobody watched; several can watch at
once. With nobody watching the viewer costs almost nothing (bench/bench_viewer_steps.py, --sinks on).
"""

from __future__ import annotations

import contextlib
import io
import math
import time
from typing import Any

import mujoco
import numpy as np
import viser

from twin.config import CellConfig
from twin.errors import TwinError
from twin.events import (
    DecisionEvent,
    Event,
    EventBus,
    JointStateColumns,
    JointStateEvent,
    ObservationEvent,
    OutcomeEvent,
)
from viewer.eye import EYE_POSITION, EYE_TARGET
from viewer.model_scene import BodyNodes, ModelPose, drawable_model, pose_to_position_wxyz
from viewer.primitive_pose import PUSH_LENGTH, GripperPlacer, primitive_tcp_pose
from viewer.qmaps import QMapChoice, heat_rgba, masks_rgba, qmap_choices, select_scores, spread_sparse
from viewer.run_state import RunState
from viewer.sink import Sink, ensure_port_free
from viewer.viser_guard import ViewerGuard, control_granted, guarded_server

JOINT_RATE_HZ = 36.0  # scene updates per wall second from joint states: the 30, with a margin
# (a redraw of the moving arm costs the viewer's process ~3 ms of CPU, its sending thread's included)
GHOST_RATE_HZ = 10.0  # the commanded ghost is drawn less often
POINT_STRIDE = 3  # camera pixels per point-cloud point along each image axis (34 k points at 640x480)
GHOST_COLOR = (255, 150, 40)
PRIMITIVE_COLORS = {"pending": (70, 200, 255), "success": (60, 220, 90), "failure": (240, 70, 60)}
QMAP_LIFT = 0.004  # metres above the tallest thing in the heightmap
ROTATIONS = 16
STILL_TOLERANCE = 1e-5  # radians / metres: a joint state closer than this to the drawn one is not redrawn


def bodies_signature(model: mujoco.MjModel, bodies: set[int]) -> tuple:
    """What drawing these bodies depends on: their ids and names, and their visual geoms' shapes,
    sizes and colours. Equal signatures: their scene nodes can be kept for the new model."""
    bodies = sorted(bodies)
    geoms = np.flatnonzero(np.isin(model.geom_bodyid, bodies))
    names = tuple(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in bodies)
    shapes = np.concatenate([model.geom_type[geoms], model.geom_dataid[geoms], model.geom_group[geoms]])
    fields = ("geom_size", "geom_rgba", "geom_pos", "geom_quat")
    numbers = [shapes, *(getattr(model, field)[geoms] for field in fields)]
    return tuple(bodies), names, b"".join(array.tobytes() for array in numbers)


def joint_state_vector(event: JointStateEvent) -> np.ndarray:
    """What a joint state draws, as one vector: arm joints, jaw gap, object poses (by name)."""
    parts = [np.asarray(event.measured, dtype=float).ravel(),
             np.array([-1.0 if event.gripper_width is None else float(event.gripper_width)])]
    poses = sorted((event.object_poses or {}).items())
    parts += [np.asarray(pose, dtype=float)[:3].ravel() for _, pose in poses]
    return np.concatenate(parts)


def camera_points(
    rgb: np.ndarray, depth: np.ndarray, intrinsics: Any, camera_pose: np.ndarray, stride: int = POINT_STRIDE
) -> tuple[np.ndarray, np.ndarray]:
    """Back-project every `stride`-th valid depth pixel into the Base frame: (N, 3) points, (N, 3)
    uint8 colours."""
    depth = np.asarray(depth, dtype=np.float32)[::stride, ::stride]
    colors = np.asarray(rgb)[::stride, ::stride]
    rows, cols = np.nonzero(np.isfinite(depth) & (depth > 0))
    z = depth[rows, cols]
    x = (cols * stride - intrinsics.cx) / intrinsics.fx * z
    y = (rows * stride - intrinsics.cy) / intrinsics.fy * z
    in_camera = np.stack([x, y, z], axis=1)
    points = in_camera @ camera_pose[:3, :3].T + camera_pose[:3, 3]
    return points.astype(np.float32), colors[rows, cols].astype(np.uint8)


class ViserViewer:
    """The scene and panel of the live viewer on a running `viser.ViserServer`."""

    def __init__(self, server: viser.ViserServer, config: CellConfig, control: Any = None,
                 ghost: bool = True, guard: ViewerGuard | None = None) -> None:
        """`ghost`: whether the commanded pose's ghost starts shown (real mode: where the controller
        was told to go beside where the arm is; in the simulation it only shows the servo lag, and
        drawing it 10 times a second costs ~18 % of the redraws' CPU, so it starts hidden there).
        `control`: the run's controls, or None for a page without buttons; `guard`: the server's
        checks, whose token a connection must have shown for the buttons to act (None: any may)."""
        self.server = server
        self.config = config
        self.control = control
        self.guard = guard
        self.refused_clicks = 0  # button clicks from connections without the token
        self.state = RunState()
        self.model: mujoco.MjModel | None = None
        self._last_joint_state: JointStateEvent | None = None
        self._joint_dirty = False
        self._drawn_state: np.ndarray | None = None  # joint_state_vector of the arm as last drawn
        self._decision: DecisionEvent | None = None
        self._observation: ObservationEvent | None = None
        self._outcome: OutcomeEvent | None = None
        self._signatures: dict[str, tuple] = {}  # bodies_signature of the drawn robot and fixed cell
        self._built_model: mujoco.MjModel | None = None  # the model the scene nodes were built from
        self._model_qpos: np.ndarray | None = None
        self._robot_nodes: list[BodyNodes] = []  # the arm, its commanded ghost, the primitive's gripper
        self.fixed_nodes: BodyNodes | None = None  # the cell's parts welded to the world: table, bin
        self.object_nodes: BodyNodes | None = None  # the rest (objects): drawn anew for every scene
        self._pending: set[str] = set()  # what changed since it was last drawn: see PENDING_ORDER
        self._table_top = config.workspace.table_z
        self._has_points = False
        self._ghost_drawn = -math.inf
        self.scene_updates = 0  # body poses re-sent
        self.joint_updates = 0  # joint states drawn
        self._choices: list[QMapChoice] = qmap_choices(["grasp", "push"], ROTATIONS)
        self._setup_static_scene()
        self._setup_panel(ghost)

    # ---- static parts -------------------------------------------------------------------------
    def _setup_static_scene(self) -> None:
        scene = self.server.scene
        scene.set_up_direction("+z")
        ws = self.config.workspace
        z = ws.table_z + 0.0015
        corners = np.array([[ws.x_min, ws.y_min, z], [ws.x_max, ws.y_min, z],
                            [ws.x_max, ws.y_max, z], [ws.x_min, ws.y_max, z]])
        segments = np.stack([corners, np.roll(corners, -1, axis=0)], axis=1)
        scene.add_line_segments("/cell/workspace", segments, (250, 220, 40), thickness=0.003)
        self._grid = scene.add_grid(  # stands in for the table when the model has none (real mode)
            "/cell/grid", width=1.2, height=1.2, cell_size=0.1, position=(0.0, 0.3, ws.table_z - 0.001),
            plane="xy", visible=False,
        )
        camera = self.config.camera
        position, wxyz = pose_to_position_wxyz(camera.pose)
        self._frustum = scene.add_camera_frustum(
            "/cell/camera", fov=2 * math.atan(camera.height / 2 / camera.fy),
            aspect=camera.width / camera.height, scale=0.06, thickness=0.002, color=(40, 40, 40),
            position=position, wxyz=wxyz,
        )
        self._points = scene.add_point_cloud(
            "/cell/point_cloud", np.zeros((1, 3), np.float32), np.zeros((1, 3), np.uint8),
            point_size=0.002, precision="float16", visible=False,  # 0.5 mm steps: half the bytes
        )
        center = ((ws.x_min + ws.x_max) / 2, (ws.y_min + ws.y_max) / 2, ws.table_z + 0.002)
        size = ws.heightmap_size
        empty = np.zeros((size, size, 4), dtype=np.uint8)
        self._qmap = scene.add_image(
            "/policy/qmap", empty, render_width=ws.x_max - ws.x_min, render_height=ws.y_max - ws.y_min,
            format="png", position=center, visible=False, cast_shadow=False, receive_shadow=False,
        )
        self._masks = scene.add_image(
            "/policy/masks", empty, render_width=ws.x_max - ws.x_min, render_height=ws.y_max - ws.y_min,
            format="png", position=center, visible=False, cast_shadow=False, receive_shadow=False,
        )
        self._push_arrow = scene.add_arrows(
            "/policy/push_arrow", np.zeros((1, 2, 3)), PRIMITIVE_COLORS["pending"], shaft_radius=0.004,
            head_radius=0.009, head_length=0.015, visible=False,
        )
        self._outcome_label = scene.add_label("/policy/outcome", "", visible=False)
        self.server.initial_camera.position = EYE_POSITION
        self.server.initial_camera.look_at = EYE_TARGET

    def _setup_panel(self, ghost: bool) -> None:
        gui = self.server.gui
        self._fields: dict[str, viser.GuiTextHandle] = {}
        with gui.add_folder("Run"):
            self._run_state = gui.add_text("state", "running", disabled=True)
            for label, text in self.state.panel_lines().items():
                self._fields[label] = gui.add_text(label, text, disabled=True)
            if self.control is not None:  # a page without --viewer-control only watches
                self.pause_button = gui.add_button("Pause", color="orange")
                self.resume_button = gui.add_button("Resume", color="green")
                self.step_button = gui.add_button("Single step")
                self.stop_button = gui.add_button("Stop", color="red")
                for button, action in ((self.pause_button, "pause"), (self.stop_button, "request_stop"),
                                       (self.resume_button, "resume"), (self.step_button, "single_step")):
                    button.on_click(self._control_callback(action))
        with gui.add_folder("Policy"):
            self._qmap_dropdown = gui.add_dropdown(
                "Q-map", [c.label for c in self._choices], initial_value=self._choices[0].label
            )
            self._show_qmap = gui.add_checkbox("heat map", True)
            self._show_masks = gui.add_checkbox("masks", False)
        with gui.add_folder("Scene"):
            self._show_points = gui.add_checkbox("point cloud", True)
            self._show_ghost = gui.add_checkbox("commanded ghost", ghost)
            self._show_primitive = gui.add_checkbox("chosen primitive", True)
        for handle in (self._qmap_dropdown, self._show_qmap, self._show_masks):
            handle.on_update(lambda _: self._mark_qmap_dirty())
        for handle in (self._show_points, self._show_ghost, self._show_primitive):
            handle.on_update(lambda _: self._apply_visibility())

    def _control_callback(self, action: str) -> Any:
        """A click handler for `action`. Async, so that it runs in the clicking connection's own
        context on Viser's event loop, where `control_granted` tells whether it showed the token."""

        async def clicked(_: Any) -> None:
            if self.guard is not None and not control_granted():
                self.refused_clicks += 1
                return
            getattr(self.control, action)()

        return clicked

    def _mark_qmap_dirty(self) -> None:
        self._pending.add("qmap")

    @property
    def watched(self) -> bool:
        """Whether a browser is connected (nothing is drawn for nobody)."""
        return bool(self.server.get_clients())

    # ---- the model ----------------------------------------------------------------------------
    def set_model(self, model: mujoco.MjModel, qpos: np.ndarray | None = None) -> None:
        """The model to draw: at start and whenever the SimWorld recompiled its scene (a reset: new
        objects). Built at once the first time or while a browser watches; otherwise when one
        connects (a new scene costs ~20 ms of CPU, once per episode)."""
        self.model, self._model_qpos = model, qpos
        if self._built_model is None or self.watched:
            self._build_model()

    def _build_model(self) -> None:
        """(Re)build the scene nodes of self.model. The arm's nodes and its ghosts, and the cell's
        fixed parts, are kept when they look the same in the new model; only the objects are drawn
        anew: ~20 ms of CPU for a new static-medium scene, ~32 ms with the fixed parts redrawn too,
        ~75 ms for everything."""
        model, qpos = self.model, self._model_qpos
        pose = ModelPose(model, qpos)
        fixed = {int(body) for body in np.flatnonzero(model.body_weldid == 0)} - pose.robot_bodies
        objects = set(range(model.nbody)) - pose.robot_bodies - fixed
        signatures = {"robot": bodies_signature(model, pose.robot_bodies),
                      "fixed": bodies_signature(model, fixed)}
        first = self._built_model is None
        keep_robot = not first and signatures["robot"] == self._signatures["robot"]
        keep_fixed = not first and signatures["fixed"] == self._signatures["fixed"]
        stale = [self.object_nodes, None if keep_fixed else self.fixed_nodes,
                 *([] if keep_robot else self._robot_nodes)]
        for nodes in filter(None, stale):
            nodes.remove()
        self._built_model, self._signatures = model, signatures
        self.pose = pose
        self.commanded_pose = ModelPose(model, qpos)
        self.tool_pose = ModelPose(model, qpos)
        self.placer = GripperPlacer(self.tool_pose)
        scene = self.server.scene
        with self.server.atomic():
            if not keep_robot:
                self.robot_nodes = BodyNodes(scene, "/twin/model/robot", model, pose.robot_bodies)
                self.ghost_nodes = BodyNodes(
                    scene, "/twin/commanded", model, pose.robot_bodies, color=GHOST_COLOR, opacity=0.3
                )
                self.ghost_nodes.visible = False
                self.tool_nodes = BodyNodes(
                    scene, "/policy/gripper", model, set(self.placer.bodies),
                    color=PRIMITIVE_COLORS["pending"], opacity=0.45,
                )
                self.tool_nodes.visible = False
                self._robot_nodes = [self.robot_nodes, self.ghost_nodes, self.tool_nodes]
            if not keep_fixed:  # posed once: welded to the world, they never move
                self.fixed_nodes = BodyNodes(scene, "/twin/model/cell", model, fixed)
                self.fixed_nodes.update(pose.data.xpos, pose.data.xquat)
            self.object_nodes = BodyNodes(scene, "/twin/model/objects", model, objects)
            self._grid.visible = not ((fixed | objects) - {0})
            self._draw_bodies()
        self._drawn_state = None
        if self._decision is not None:
            self._pending.update(("decision", "outcome") if self._outcome is not None else ("decision",))

    # ---- events -------------------------------------------------------------------------------
    def handle(self, event: Event) -> None:
        """Note what the event changes; `tick` draws it."""
        self.state.update(event)
        if isinstance(event, JointStateEvent | JointStateColumns):  # a run of them: only the last is drawn
            self._last_joint_state = event if isinstance(event, JointStateEvent) else event.state(-1)
            self._joint_dirty = True
            return
        if isinstance(event, ObservationEvent):
            self._observation = event
            heights = event.heightmaps.depth
            self._table_top = event.heightmaps.workspace.table_z + float(np.max(heights, initial=0.0))
            self._pending.update(("observation", "qmap_height"))  # the heat map floats over the new heights
        elif isinstance(event, DecisionEvent):
            self._decision, self._outcome = event, None
            self._pending.update(("decision", "qmap"))
            self._pending.discard("outcome")
        elif isinstance(event, OutcomeEvent):
            self._outcome = event
            self._pending.add("outcome")
        self._pending.add("panel")

    def tick(self) -> None:
        """Draw, while a browser watches, what changed since the last tick: the latest joint state,
        observation, decision, outcome, Q-map and panel, and the paused flag."""
        if not self.watched:
            return
        with self.server.atomic():
            if self._built_model is not self.model:  # a new scene came while nobody watched
                self._build_model()
            if self._joint_dirty and self.model is not None:  # the Sink ticks at most JOINT_RATE_HZ
                self._joint_dirty = False
                self._apply_joint_state(self._last_joint_state)
            pending, self._pending = self._pending, set()
            if "observation" in pending and self._observation is not None:
                self._show_observation(self._observation)
            if "decision" in pending and self._decision is not None and self.model is not None:
                self._show_primitive_ghost(self._decision)
            if "outcome" in pending and self._outcome is not None and self.model is not None:
                self._show_outcome(self._outcome)
            if "qmap" in pending:
                self._draw_qmap()
            elif "qmap_height" in pending:
                self._lift_qmap()
            if "panel" in pending:
                self._refresh_panel()
            if self.control is not None:
                text = "paused" if getattr(self.control, "is_paused", False) else "running"
                if self._run_state.value != text:
                    self._run_state.value = text

    def _apply_joint_state(self, event: JointStateEvent) -> None:
        self.joint_updates += 1
        state = joint_state_vector(event)
        drawn = self._drawn_state
        if drawn is None or drawn.shape != state.shape or np.max(np.abs(drawn - state)) > STILL_TOLERANCE:
            self._drawn_state = state  # the arm, its jaws or an object moved since the last drawing
            self.pose.set_state(event.measured, event.gripper_width, event.object_poses)
            self.scene_updates += self._draw_bodies()
        show_ghost = event.commanded is not None and self._show_ghost.value
        now = time.monotonic()
        if show_ghost and now - self._ghost_drawn >= 1.0 / GHOST_RATE_HZ:
            self._ghost_drawn = now
            self.commanded_pose.set_state(event.commanded, event.gripper_width)
            self.ghost_nodes.update(self.commanded_pose.data.xpos, self.commanded_pose.data.xquat)
        if self.ghost_nodes.visible != show_ghost:
            self.ghost_nodes.visible = show_ghost

    def _draw_bodies(self) -> int:
        """Move the arm's and the objects' body nodes to self.pose; returns how many moved."""
        xpos, xquat = self.pose.data.xpos, self.pose.data.xquat
        return self.robot_nodes.update(xpos, xquat) + self.object_nodes.update(xpos, xquat)

    def _show_observation(self, event: ObservationEvent) -> None:
        frame = event.frame
        pose = np.asarray(event.camera_pose, dtype=float)
        points, colors = camera_points(frame.rgb, frame.depth, frame.intrinsics, pose)
        position, wxyz = pose_to_position_wxyz(pose)
        intr = frame.intrinsics
        with self.server.atomic():
            self._frustum.position, self._frustum.wxyz = position, wxyz
            self._frustum.fov = 2 * math.atan(intr.height / 2 / intr.fy)
            self._frustum.aspect = intr.width / intr.height
            if points.shape[0]:
                self._points.points, self._points.colors = points, colors
                self._has_points = True
            self._points.visible = self._has_points and self._show_points.value

    def _show_primitive_ghost(self, event: DecisionEvent) -> None:
        primitive = event.primitive
        xpos, xquat = self.placer.place(primitive)
        self.tool_nodes.update(xpos, xquat)
        self.tool_nodes.set_color(PRIMITIVE_COLORS["pending"])
        self.tool_nodes.visible = self._show_primitive.value
        start = np.asarray(primitive.position, dtype=float)
        if primitive.kind == "push":
            direction = np.array([math.cos(primitive.angle), math.sin(primitive.angle), 0.0])
            self._push_arrow.points = np.array([[start, start + PUSH_LENGTH * direction]])
            self._push_arrow.colors = np.array(PRIMITIVE_COLORS["pending"], dtype=np.uint8)
        self._push_arrow.visible = primitive.kind == "push" and self._show_primitive.value
        self._outcome_label.visible = False

    def _show_outcome(self, event: OutcomeEvent) -> None:
        outcome = event.outcome
        verdict = "success" if outcome.success else "failure"
        color = PRIMITIVE_COLORS[verdict]
        self.tool_nodes.set_color(color)
        self._push_arrow.colors = np.array(color, dtype=np.uint8)
        tcp = primitive_tcp_pose(outcome.primitive)
        if outcome.refused:
            verdict = "refused"
        self._outcome_label.text = f"{outcome.primitive.kind}: {verdict}, reward {outcome.reward:g}"
        self._outcome_label.position = tcp[:3, 3] + np.array([0.0, 0.0, 0.12])
        self._outcome_label.visible = True

    def _apply_visibility(self) -> None:
        self._points.visible = self._show_points.value and self._has_points
        decided = self._show_primitive.value and self._decision is not None
        if self.model is not None:
            self.tool_nodes.visible = decided
            if not self._show_ghost.value:
                self.ghost_nodes.visible = False
        self._push_arrow.visible = decided and self._decision.primitive.kind == "push"

    def current_choice(self) -> QMapChoice:
        label = self._qmap_dropdown.value
        return next((c for c in self._choices if c.label == label), self._choices[0])

    def _draw_qmap(self) -> None:
        decision = self._decision
        if decision is None:
            return
        scores = select_scores(decision.q_maps, self.current_choice(), decision.primitive.kind)
        with self.server.atomic():
            if scores is not None:
                self._qmap.image = heat_rgba(spread_sparse(scores), alpha=0.85, fade=0.8)
            self._qmap.visible = scores is not None and self._show_qmap.value
            overlay = masks_rgba(decision.masks) if self._show_masks.value else None  # encoded when shown
            if overlay is not None:
                self._masks.image = overlay
            self._masks.visible = overlay is not None
            self._lift_qmap()

    def _lift_qmap(self) -> None:
        """Float the heat map and masks just above the tallest thing on the table (no recolouring)."""
        ws = self.config.workspace
        lift = self._table_top + QMAP_LIFT
        self._qmap.position = ((ws.x_min + ws.x_max) / 2, (ws.y_min + ws.y_max) / 2, lift)
        self._masks.position = ((ws.x_min + ws.x_max) / 2, (ws.y_min + ws.y_max) / 2, lift + 0.001)

    def _refresh_panel(self) -> None:
        for label, text in self.state.panel_lines().items():
            field = self._fields[label]
            if field.value != text:
                field.value = text


class ViserSink(Sink):
    """Runs a ViserViewer on 127.0.0.1 (or the given host) fed from the event bus."""

    tick_interval = 1.0 / JOINT_RATE_HZ

    def __init__(
        self,
        bus: EventBus,
        control: Any,
        world: Any,
        config: CellConfig,
        host: str = "127.0.0.1",
        port: int = 8080,
        announce: bool = True,
        ghost: bool = True,
    ) -> None:
        """`control` None: a page that only watches; otherwise its buttons act for the page at
        `self.url`, which carries a random token made for this run (viewer.viser_guard)."""
        ensure_port_free(host, port, "viser viewer")
        self.guard = ViewerGuard.for_run(host, control=control is not None)
        server = None
        try:
            with guarded_server(self.guard), contextlib.redirect_stdout(io.StringIO()):  # viser prints a
                server = viser.ViserServer(host=host, port=port, label="twin", verbose=False)  # banner
        except BaseException:
            if server is not None:
                _stop_quietly(server)
            raise
        if server.get_port() != port:  # someone took the port between the probe and the bind
            _stop_quietly(server)
            raise TwinError(f"viser viewer cannot listen on {host}:{port} (port busy); choose another with "
                            f"--viewer-port")
        self.server = server
        shown = f"[{host}]" if ":" in host else host  # an IPv6 address in a URL takes brackets
        self.url = f"http://{shown}:{port}{self.guard.page_path()}"
        self._world = world
        try:
            self.viewer = ViserViewer(server, config, control, ghost=ghost, guard=self.guard)
            model, qpos = drawable_model(world, config)
            self.viewer.set_model(model, qpos)
        except BaseException:
            _stop_quietly(server)
            raise
        super().__init__(bus, name="viser-viewer")
        if announce:
            print(f"viewer: {self.url}", flush=True)

    def handle(self, event: Event) -> None:
        world = self._world
        if world is not None and world.model is not self.viewer.model:
            model, qpos = drawable_model(world, self.viewer.config)
            self.viewer.set_model(model, qpos)
        self.viewer.handle(event)

    def tick(self) -> None:
        self.viewer.tick()

    @property
    def watched(self) -> bool:
        return self.viewer.watched

    def shutdown(self) -> None:
        _stop_quietly(self.server)


def _stop_quietly(server: viser.ViserServer) -> None:
    """Stop the server without its "Server stopped" line (stop() joins the thread that prints it)."""
    with contextlib.redirect_stdout(io.StringIO()):
        server.stop()


def wait_for_clients(server: viser.ViserServer, count: int = 1, timeout: float = 20.0) -> bool:
    """True once `count` browsers are connected (tests and scripts)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if len(server.get_clients()) >= count:
            return True
        time.sleep(0.05)
    return False
