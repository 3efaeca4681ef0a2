"""The Rerun recording of a run: per step, on a `step` timeline, everything the policy saw and did.

Logged per observation: the camera's RGB (JPEG) and depth (under its pinhole and pose, so the 3D
view back-projects the point cloud; those two are logged again only when they change), the colour
(JPEG) and depth heightmaps. Per decision: the masks, the
Q-maps (all rotations as a uint8 tensor of viewer.scores levels with q_min / q_max beside it,
the max as a colour-mapped image), the chosen pixel and
rotation drawn on the heightmap and Q-map, the primitive in 3D, Q and epsilon. Per outcome: the
reward, rolling grasp success, loss and a text line. Joint states move the twin's bodies (meshes
of the twin's own MuJoCo model) on the `step` and `sim_time` timelines, at most
`RECORDED_STATE_HZ` per simulated second; they and the plots' points are sent as columns every
MOTION_FLUSH_S. A blueprint (viewer/blueprint.py) lays it out.

`RerunRecorder` logs on the caller's thread (e.g. `twin train` can call `log(event)` itself);
`RerunSink` runs one on its own thread from the event bus.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path
from typing import Any

import cv2
import mujoco
import numpy as np
import pyarrow.compute  # noqa: F401  rerun imports it at the first tensor logged: ~0.2 s, here at start-up instead
import rerun as rr

from twin.config import CellConfig
from twin.description import JAW_CLOSED_GAP, JAW_TRAVEL
from twin.errors import TwinError
from twin.events import (
    RECORDED_STATE_HZ,
    DecisionEvent,
    EpisodeEvent,
    Event,
    EventBus,
    JointStateColumns,
    JointStateEvent,
    ObservationEvent,
    OutcomeEvent,
)
from viewer import blueprint as bp
from viewer.mjgeometry import merged_body_meshes
from viewer.model_scene import ModelPose, drawable_model
from viewer.primitive_pose import PUSH_LENGTH
from viewer.qmaps import (
    MASK_COLORS,
    OTHER_MASK_COLOR,
    heat_rgb,
    segmentation_of_masks,
    spread_sparse,
)
from viewer.rerun_server import RerunWebServer
from viewer.scores import QuantisedScores
from viewer.sink import Sink

MOTION_BUFFER = 256  # joint-state samples buffered before they are sent as columns ...
MOTION_FLUSH_S = 0.5  # ... or this many wall seconds after the last send (a live viewer lags by this)
MOVE_TOLERANCE = 1e-4  # metres / quaternion units: bodies that moved less are not re-logged
JPEG_QUALITY = 85  # camera image and colour heightmap
HEAT_JPEG_QUALITY = 95  # the Q-maps' colour-mapped maxima (sharp-edged discs: less loss)
DEPTH_UNITS_PER_METRE = 1000.0  # depth logged as uint16 millimetres
CAMERA_DEPTH_SPAN = (0.12, 0.03)  # metres before / beyond the table top that the depth colours span
HEIGHT_SHOWN = 0.08  # metres above the table: the colour scale of the depth heightmap
COLORS = {"pending": (70, 200, 255), "success": (60, 220, 90), "failure": (240, 70, 60)}


def _partial_path(path: Path) -> Path:
    return path.with_name(path.name + ".partial")


class RerunRecorder:
    """Logs twin events to a Rerun stream: a .rrd file (written atomically: the file appears
    complete at `close`), a live web viewer on loopback, or both."""

    def __init__(
        self,
        config: CellConfig,
        model: mujoco.MjModel | None = None,
        path: str | os.PathLike | None = None,
        live: tuple[str, int] | None = None,
        application_id: str = "twin",
        properties: dict[str, Any] | None = None,
    ) -> None:
        if path is None and live is None:
            raise TwinError("rerun recorder: nothing to do (give a .rrd path, a live viewer, or both)")
        self.config = config
        self.path = Path(path) if path is not None else None
        if self.path is not None:
            if self.path.suffix != ".rrd":
                raise TwinError(f"--record {self.path}: expected a file name ending in .rrd")
            if not self.path.parent.is_dir():
                raise TwinError(f"--record {self.path}: folder {self.path.parent} does not exist")
            if not os.access(self.path.parent, os.W_OK):
                raise TwinError(f"--record {self.path}: folder {self.path.parent} is not writable")
        self.server = RerunWebServer(*live) if live is not None else None
        self.stream = rr.RecordingStream(application_id)
        sinks: list[Any] = []
        if self.path is not None:
            sinks.append(rr.FileSink(str(_partial_path(self.path))))
        if self.server is not None:
            sinks.append(rr.GrpcSink(self.server.grpc_url))
        self.stream.set_sinks(*sinks, default_blueprint=bp.make_blueprint())
        self.stream.send_blueprint(bp.make_blueprint())
        self.model: mujoco.MjModel | None = None
        self._pose: ModelPose | None = None
        self._step = 0
        self._last_joint_time = -math.inf
        self._logged: dict[int, np.ndarray] = {}  # body -> last pose sent (xyz, wxyz)
        # runs of joint states not sent yet: (step, times, body poses, joints in degrees)
        self._motion: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = []
        self._motion_samples = 0
        self._metrics: dict[str, list[tuple[int, float]]] = {}  # plot -> (step, value) not sent yet
        self._motion_sent = time.monotonic()
        self._tracked = np.zeros(0, dtype=int)  # the bodies whose motion is recorded
        self._marked: set[str] = set()  # the maps' chosen-pixel entities that show a marker
        self._mask_classes: list | None = None  # the masks' annotation classes as last logged
        self._camera: tuple | None = None  # (pose bytes, intrinsics) as last logged
        self._log_static(properties or {})
        if model is not None:
            self.set_model(model)

    # ---- static data --------------------------------------------------------------------------
    def _log_static(self, properties: dict[str, Any]) -> None:
        ws = self.config.workspace
        z = ws.table_z + 0.001
        corners = [[ws.x_min, ws.y_min, z], [ws.x_max, ws.y_min, z], [ws.x_max, ws.y_max, z],
                   [ws.x_min, ws.y_max, z], [ws.x_min, ws.y_min, z]]
        self.stream.log(bp.WORKSPACE, rr.LineStrips3D([corners], colors=[(250, 220, 40)], radii=0.0015),
                        static=True)
        self.stream.log(bp.WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        if properties:
            text = "\n".join(f"- **{key}**: `{value}`" for key, value in sorted(properties.items()))
            self.stream.log("run/info", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)
        for name in ("reward", "grasp_success_rolling", "loss", "q_value", "epsilon"):
            self.stream.log(bp.metric_path(name), rr.SeriesLines(names=name), static=True)

    def set_model(self, model: mujoco.MjModel, qpos: np.ndarray | None = None) -> None:
        """Log the meshes of the twin's model: robot and fixed cell parts once, objects again for
        every new scene (a SimWorld recompiles on reset)."""
        first = self.model is None
        self.stream.set_time("step", sequence=self._step)  # this thread's clock (Rerun's is per thread)
        self._flush_motion()
        self.model = model
        self._pose = ModelPose(model, qpos)
        self._tracked = np.array(sorted(self._pose.robot_bodies | set(self._pose.free_bodies)), dtype=int)
        self._logged.clear()
        # the robot and the cell's fixed parts do not change between scenes: only the objects'
        # meshes are made again (making them all took a tenth of the recorder's time)
        meshes = merged_body_meshes(model, None if first else set(self._pose.free_bodies))
        moving = self._pose.robot_bodies | set(self._pose.free_bodies)
        if not first:
            self.stream.log(f"{bp.TWIN}/objects", rr.Clear(recursive=True))
        for body, mesh in meshes.items():
            entity = self._body_entity(body)
            is_static = first and body not in self._pose.free_bodies
            self.stream.log(
                f"{entity}/mesh",
                rr.Mesh3D(vertex_positions=mesh.vertices, triangle_indices=mesh.faces,
                          vertex_colors=mesh.vertex_colors),
                static=is_static,
            )
            if body not in moving:  # fixed parts of the cell: pose once
                self._log_body_pose(body, static=True)
        self._log_bodies(self._pose.robot_bodies | set(self._pose.free_bodies))

    def _body_entity(self, body: int) -> str:
        assert self.model is not None and self._pose is not None
        name = mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_BODY, body) or f"body_{body}"
        name = name.replace("/", "_")
        if body in self._pose.robot_bodies:
            return f"{bp.TWIN}/robot/{name}"
        if body in self._pose.free_bodies:
            return f"{bp.TWIN}/objects/{name}"
        return f"{bp.TWIN}/cell/{name}"

    def _log_body_pose(self, body: int, static: bool = False) -> None:
        data = self._pose.data
        self.stream.log(
            self._body_entity(body),
            rr.Transform3D(translation=data.xpos[body],
                           quaternion=rr.Quaternion(xyzw=np.roll(data.xquat[body], -1))),
            static=static,
        )

    def _log_bodies(self, bodies: set[int]) -> None:
        data = self._pose.data
        for body in sorted(bodies):
            pose = np.concatenate([data.xpos[body], data.xquat[body]])
            previous = self._logged.get(body)
            if previous is not None and np.max(np.abs(previous - pose)) < MOVE_TOLERANCE:
                continue
            self._logged[body] = pose
            self._log_body_pose(body)

    # ---- events -------------------------------------------------------------------------------
    def log(self, event: Event) -> None:
        """Record one event (on the caller's thread)."""
        step = getattr(event, "step", None)
        if step is not None and step != self._step:
            self._step = step
        self.stream.set_time("step", sequence=self._step)
        if isinstance(event, JointStateEvent):
            self._log_joint_states(JointStateColumns.pack([event]))
        elif isinstance(event, JointStateColumns):
            self._log_joint_states(event)
        elif isinstance(event, ObservationEvent):
            self._log_observation(event)
        elif isinstance(event, DecisionEvent):
            self._log_decision(event)
        elif isinstance(event, OutcomeEvent):
            self._log_outcome(event)
        elif isinstance(event, EpisodeEvent):
            self.stream.log(bp.OUTCOMES, rr.TextLog(
                f"episode {event.episode} ended after {event.actions} actions: {event.reason}"
                f" ({'completed' if event.completed else 'incomplete'})", level=rr.TextLogLevel.INFO))
        self.flush_motion_if_due()

    def flush_motion_if_due(self) -> None:
        """Send the buffered motion and plot points if MOTION_FLUSH_S have passed since the last
        send (so a live viewer sees the arm within that, while columns of several samples keep the
        cost down)."""
        if time.monotonic() - self._motion_sent >= MOTION_FLUSH_S:
            self._flush_motion()

    def _log_joint_states(self, states: JointStateColumns) -> None:
        """Buffer the moving bodies' poses through a run of joint states, at most RECORDED_STATE_HZ
        per simulated second; `_flush_motion` sends them as columns (one call per body instead of
        one per body per sample: ~20x less CPU). Each sample carries its own step and time, so
        sending them late changes nothing in the recording."""
        if self._pose is None:
            return
        kept = []
        for row, time_s in enumerate(states.times.tolist()):
            # (a state published exactly one period after the last is kept, whatever the rounding)
            if time_s - self._last_joint_time >= 1.0 / RECORDED_STATE_HZ - 1e-6:
                self._last_joint_time = time_s
                kept.append(row)
        if not kept:
            return
        states = states if len(kept) == len(states.times) else states.select(kept)
        self._motion.append((self._step, states.times, self._pose.poses_through(states, self._tracked),
                             np.degrees(states.measured)))
        self._motion_samples += len(kept)
        if self._motion_samples >= MOTION_BUFFER:
            self._flush_motion()

    def _log_metric(self, name: str, value: float) -> None:
        """Buffer a point of a plot; `_flush_motion` sends each plot's points as one column (each
        rr.log call costs this process ~0.5-1 ms, and an action has five points)."""
        self._metrics.setdefault(name, []).append((self._step, float(value)))

    def _flush_motion(self) -> None:
        self._motion_sent = time.monotonic()
        for name, points in self._metrics.items():
            steps, values = zip(*points, strict=True)
            self.stream.send_columns(bp.metric_path(name), indexes=[rr.TimeColumn("step", sequence=steps)],
                                     columns=rr.Scalars.columns(scalars=values))
        self._metrics.clear()
        if not self._motion:
            return
        steps = np.concatenate([np.full(len(run[1]), run[0], dtype=np.int64) for run in self._motion])
        times = np.concatenate([run[1] for run in self._motion]).astype(np.float64)
        poses = np.concatenate([run[2] for run in self._motion])  # (K, bodies, 7): xyz, wxyz
        joints = np.concatenate([run[3] for run in self._motion])
        self._motion.clear()
        self._motion_samples = 0
        for column, body in enumerate(self._tracked.tolist()):
            series = poses[:, column]
            previous = np.vstack([self._logged.get(body, np.full(7, np.inf)), series[:-1]])
            moved = np.max(np.abs(series - previous), axis=1) >= MOVE_TOLERANCE
            if not moved.any():
                continue
            self._logged[body] = series[moved][-1]
            self.stream.send_columns(
                self._body_entity(body),
                indexes=[rr.TimeColumn("step", sequence=steps[moved]),
                         rr.TimeColumn("sim_time", duration=times[moved])],
                columns=rr.Transform3D.columns(translation=series[moved, :3],
                                               quaternion=np.roll(series[moved, 3:], -1, axis=1)),
            )
        self.stream.send_columns(
            bp.JOINTS,
            indexes=[rr.TimeColumn("step", sequence=steps), rr.TimeColumn("sim_time", duration=times)],
            columns=rr.Scalars.columns(scalars=joints.ravel()).partition([joints.shape[1]] * joints.shape[0]),
        )

    def _log_observation(self, event: ObservationEvent) -> None:
        frame, intr = event.frame, event.frame.intrinsics
        pose = np.asarray(event.camera_pose, dtype=float)
        camera = (pose.tobytes(), intr)
        if camera != self._camera:  # a fixed camera: its pose and pinhole hold from the first step on
            self._camera = camera
            self.stream.log(bp.CAMERA, rr.Transform3D(translation=pose[:3, 3], mat3x3=pose[:3, :3]))
            self.stream.log(bp.CAMERA, rr.Pinhole(
                image_from_camera=intr.matrix, resolution=[intr.width, intr.height],
                camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=0.08))
        self.stream.log(bp.CAMERA_RGB, _jpeg_image(frame.rgb, JPEG_QUALITY))
        table = self.config.camera.position[2] - self.config.workspace.table_z  # the camera looks down
        shown = np.array([table - CAMERA_DEPTH_SPAN[0], table + CAMERA_DEPTH_SPAN[1]]) * DEPTH_UNITS_PER_METRE
        self.stream.log(bp.CAMERA_DEPTH, rr.DepthImage(
            _millimetres(frame.depth), meter=DEPTH_UNITS_PER_METRE, colormap="turbo", depth_range=shown))
        hm = event.heightmaps
        self.stream.log(bp.HEIGHTMAP_COLOR, _jpeg_image(hm.color, JPEG_QUALITY))
        self.stream.log(bp.HEIGHTMAP_DEPTH, rr.DepthImage(
            _millimetres(hm.depth), meter=DEPTH_UNITS_PER_METRE, colormap="turbo",
            depth_range=[0.0, HEIGHT_SHOWN * DEPTH_UNITS_PER_METRE]))

    def _log_decision(self, event: DecisionEvent) -> None:
        primitive = event.primitive
        self._log_metric("q_value", event.q_value)
        self._log_metric("epsilon", event.epsilon)
        classes = segmentation_of_masks(event.masks)
        if classes is not None:
            image, labels = classes
            classes_info = [(k, v, (*MASK_COLORS.get(v, OTHER_MASK_COLOR), 255)) for k, v in labels.items()]
            if classes_info != self._mask_classes:  # the classes hold until the kinds of mask change
                self._mask_classes = classes_info
                self.stream.log(bp.MASKS, rr.AnnotationContext([(0, "none", (0, 0, 0, 0)), *classes_info]))
            self.stream.log(bp.MASKS, rr.SegmentationImage(image))
        for kind, maps in event.q_maps.items():
            quantised = QuantisedScores.of(maps)
            tensor = rr.Tensor(quantised.levels, dim_names=["rotation", "row", "col"], value_range=[0, 255])
            self.stream.log(bp.qmap_tensor_path(kind), tensor,
                            rr.AnyValues(q_min=quantised.low, q_max=quantised.high))
            best = spread_sparse(quantised.scores())  # the max over rotations
            self.stream.log(bp.qmap_max_path(kind), _jpeg_image(heat_rgb(best), HEAT_JPEG_QUALITY))
            if kind == primitive.kind:
                self._log_chosen(f"{bp.qmap_max_path(kind)}/{bp.CHOSEN}", event)
            else:
                self._clear_chosen(f"{bp.qmap_max_path(kind)}/{bp.CHOSEN}")
        self._log_chosen(f"{bp.HEIGHTMAP_COLOR}/{bp.CHOSEN}", event)
        self._log_primitive(primitive, COLORS["pending"], label=f"{primitive.kind} Q={event.q_value:.3f}")

    def _log_chosen(self, entity: str, event: DecisionEvent) -> None:
        primitive = event.primitive
        if primitive.pixel is None:
            self._clear_chosen(entity)
            return
        self._marked.add(entity)
        row, col = primitive.pixel
        center = [col + 0.5, row + 0.5]
        rotation = "" if primitive.rotation is None else f" rot {primitive.rotation}"
        label = f"{primitive.kind}{rotation} ({math.degrees(primitive.angle):.0f}°)"
        direction = [math.cos(primitive.angle) * 14.0, math.sin(primitive.angle) * 14.0]
        white = [(255, 255, 255)]
        self.stream.log(entity, rr.Points2D([center], radii=3.0, colors=white, labels=[label]),
                        rr.Arrows2D(origins=[center], vectors=[direction], colors=white, radii=1.0))

    def _clear_chosen(self, entity: str) -> None:
        """Take the chosen-pixel marker off a map, if it has one (a clear holds until the next marker)."""
        if entity in self._marked:
            self._marked.discard(entity)
            self.stream.log(entity, rr.Clear(recursive=False))

    def _log_primitive(self, primitive: Any, color: tuple[int, int, int], label: str) -> None:
        """The primitive's point, its direction and, for a grasp, the open jaws: one entity, one call
        (each rr.log call costs this process ~0.3 ms)."""
        position = np.asarray(primitive.position, dtype=float)
        along = np.array([math.cos(primitive.angle), math.sin(primitive.angle), 0.0])
        point = rr.Points3D([position], radii=0.004, colors=[color], labels=[label])
        if primitive.kind == "push":  # the stroke of the closed gripper
            arrow = rr.Arrows3D(origins=[position], vectors=[PUSH_LENGTH * along], colors=[color],
                                radii=0.003)
            jaws = rr.LineStrips3D.cleared()
        else:  # the open jaws along the closing direction, and the approach from above
            half = (JAW_CLOSED_GAP / 2 + JAW_TRAVEL) * along
            jaws = rr.LineStrips3D([[position - half, position + half]], colors=[color], radii=0.003)
            arrow = rr.Arrows3D(origins=[position + [0, 0, 0.08]], vectors=[[0, 0, -0.075]], colors=[color],
                                radii=0.002)
        self.stream.log(bp.PRIMITIVE, point, arrow, jaws)

    def _log_outcome(self, event: OutcomeEvent) -> None:
        outcome = event.outcome
        verdict = "refused" if outcome.refused else ("success" if outcome.success else "failure")
        self._log_metric("reward", outcome.reward)
        if event.rolling_grasp_success is not None:
            self._log_metric("grasp_success_rolling", event.rolling_grasp_success)
        if event.loss is not None:
            self._log_metric("loss", event.loss)
        color = COLORS["success" if outcome.success else "failure"]
        self._log_primitive(outcome.primitive, color, label=f"{outcome.primitive.kind}: {verdict}, "
                                                            f"reward {outcome.reward:g}")
        reason = f" ({outcome.reason})" if outcome.reason else ""
        level = rr.TextLogLevel.INFO if outcome.success else rr.TextLogLevel.WARN
        text = f"step {event.step}: {outcome.primitive.kind} {verdict}, reward {outcome.reward:g}{reason}"
        self.stream.log(bp.OUTCOMES, rr.TextLog(text, level=level))

    def close(self) -> None:
        """Flush everything; the .rrd file appears (atomically) only now."""
        self._flush_motion()
        self.stream.flush()
        self.stream.disconnect()
        if self.path is not None:
            partial = _partial_path(self.path)
            if partial.exists():
                os.replace(partial, self.path)
        if self.server is not None:
            self.server.close()


def _jpeg_image(rgb: np.ndarray, quality: int) -> rr.EncodedImage:
    """RGB uint8 -> a JPEG EncodedImage by OpenCV: half the CPU of rr.Image(...).compress() (which
    converts the raw image to Arrow, then to PIL), and less than logging it raw (a tenth of the
    bytes to batch and write)."""
    ok, encoded = cv2.imencode(".jpg", cv2.cvtColor(np.asarray(rgb, dtype=np.uint8), cv2.COLOR_RGB2BGR),
                               [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise TwinError(f"rerun recorder: could not JPEG-encode a {np.shape(rgb)} colour image")
    return rr.EncodedImage(contents=encoded.tobytes(), media_type="image/jpeg")


def _millimetres(depth: np.ndarray) -> np.ndarray:
    """Depth in metres -> uint16 millimetres; missing (0, NaN, inf, negative) -> 0."""
    scaled = np.multiply(depth, np.float32(DEPTH_UNITS_PER_METRE), dtype=np.float32)
    np.nan_to_num(scaled, copy=False, nan=0.0, posinf=0.0, neginf=0.0)
    np.clip(scaled, 0.0, 65535.0, out=scaled)
    return np.rint(scaled, out=scaled).astype(np.uint16)


class RerunSink(Sink):
    """A RerunRecorder fed from the event bus on its own thread."""

    queue_size = 512
    tick_interval = 0.1

    def __init__(
        self,
        bus: EventBus,
        config: CellConfig,
        world: Any,
        path: str | os.PathLike | None = None,
        live: tuple[str, int] | None = None,
        properties: dict[str, Any] | None = None,
        announce: bool = True,
    ) -> None:
        self._world = world
        self._config = config
        self.recorder = RerunRecorder(config, None, path=path, live=live, properties=properties)
        try:
            model, qpos = drawable_model(world, config)
            self.recorder.set_model(model, qpos)
        except BaseException:
            self.recorder.close()
            raise
        super().__init__(bus, name="rerun-recorder")
        if announce:
            if self.recorder.server is not None:
                print(f"viewer: {self.recorder.server.url}", flush=True)
            if path is not None:
                print(f"recording: {path}", flush=True)

    def handle(self, event: Event) -> None:
        world = self._world
        if world is not None and world.model is not self.recorder.model:
            model, qpos = drawable_model(world, self._config)
            self.recorder.set_model(model, qpos)
        self.recorder.log(event)

    def tick(self) -> None:
        self.recorder.flush_motion_if_due()  # the end of a motion, when no more events come

    @property
    def watched(self) -> bool:
        return self.recorder.server is not None  # a live web viewer: we cannot tell whether anyone looks

    def shutdown(self) -> None:
        self.recorder.close()
