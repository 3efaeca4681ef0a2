"""The Intel RealSense D415 as a `Camera`: live through pyrealsense2, or played back from a recording.

Depth is aligned to colour (the heightmap pairs each colour pixel with its depth), converted to metres
with the device's own depth scale, and the intrinsics are the device's factory values of the colour
stream. Live cameras use the D415's High Accuracy preset and Intel's recommended post-processing
(spatial then temporal filtering in disparity space) before alignment.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from twin.errors import TwinError
from twin.types import CameraIntrinsics, RGBDFrame


class CameraUnavailableError(TwinError):
    """The camera is not connected, stopped sending frames, or a recording cannot be read."""


def _rs():
    """pyrealsense2, an extra (only the real cell's camera needs it)."""
    try:
        import pyrealsense2 as rs
    except ImportError:
        raise CameraUnavailableError("the RealSense camera needs pyrealsense2, which is not installed; "
                                     "install the extra: pip install '.[realsense]'") from None
    return rs


def intrinsics_from_profile(profile) -> CameraIntrinsics:
    """The factory intrinsics of a pyrealsense2 video stream profile."""
    raw = profile.as_video_stream_profile().get_intrinsics()
    return CameraIntrinsics(raw.width, raw.height, raw.fx, raw.fy, raw.ppx, raw.ppy)


class _PipelineCamera:
    """What a live camera and a playback share: a started pipeline, alignment and frame conversion."""

    def __init__(self, pipeline, profile, timeout_s: float, depth_filters: list) -> None:
        rs = _rs()
        self._pipeline = pipeline
        self._align = rs.align(rs.stream.color)
        self._timeout_ms = int(timeout_s * 1000)
        self._depth_filters = depth_filters
        depth_sensor = profile.get_device().first_depth_sensor()
        self.depth_scale = float(depth_sensor.get_depth_scale())
        self.intrinsics = intrinsics_from_profile(profile.get_stream(rs.stream.color))
        device = profile.get_device()
        self.serial = (
            device.get_info(rs.camera_info.serial_number)
            if device.supports(rs.camera_info.serial_number)
            else "unknown"
        )

    def read(self) -> RGBDFrame:
        try:
            frames = self._pipeline.wait_for_frames(self._timeout_ms)
        except RuntimeError as error:
            raise CameraUnavailableError(f"no camera frame within {self._timeout_ms} ms ({error})") from None
        for depth_filter in self._depth_filters:
            frames = depth_filter.process(frames).as_frameset()
        frames = self._align.process(frames)
        depth_frame, color_frame = frames.get_depth_frame(), frames.get_color_frame()
        if not depth_frame or not color_frame:
            raise CameraUnavailableError("camera frame set lacks depth or colour")
        depth = np.asanyarray(depth_frame.get_data()).astype(np.float32) * self.depth_scale
        rgb = np.array(color_frame.get_data(), dtype=np.uint8, copy=True)
        return RGBDFrame(rgb=rgb, depth=depth, intrinsics=self.intrinsics,
                         timestamp=color_frame.get_timestamp() / 1000.0)

    def close(self) -> None:
        self._pipeline.stop()


class RealSenseCamera(_PipelineCamera):
    """A connected D415 (the first one, or the one with `serial`)."""

    def __init__(self, serial: str | None = None, width: int = 640, height: int = 480, fps: int = 30,
                 high_accuracy: bool = True, filters: bool = True, timeout_s: float = 1.0) -> None:
        rs = _rs()
        connected = [d.get_info(rs.camera_info.serial_number) for d in rs.context().query_devices()]
        wanted = f"RealSense {serial}" if serial else "RealSense camera"
        if not connected or (serial and serial not in connected):
            # pipeline.start() would wait 15 s before saying the same
            raise CameraUnavailableError(f"no {wanted} connected (found: {connected or 'none'})")
        pipeline, config = rs.pipeline(), rs.config()
        if serial:
            config.enable_device(serial)
        config.enable_stream(rs.stream.depth, width, height, rs.format.z16, fps)
        config.enable_stream(rs.stream.color, width, height, rs.format.rgb8, fps)
        try:
            profile = pipeline.start(config)
        except RuntimeError as error:
            raise CameraUnavailableError(f"cannot start {wanted}: {error}") from None
        if high_accuracy:
            depth_sensor = profile.get_device().first_depth_sensor()
            if depth_sensor.supports(rs.option.visual_preset):
                depth_sensor.set_option(rs.option.visual_preset, int(rs.rs400_visual_preset.high_accuracy))
        depth_filters = []
        if filters:
            depth_filters = [rs.disparity_transform(True), rs.spatial_filter(), rs.temporal_filter(),
                             rs.disparity_transform(False)]
        super().__init__(pipeline, profile, timeout_s, depth_filters)
        for _ in range(15):  # let auto-exposure and the temporal filter settle
            self.read()


class RecordingCamera(_PipelineCamera):
    """Frames played back from a RealSense recording (.bag, or .db3 as librealsense >= 2.56 writes)."""

    def __init__(self, path: str | Path, timeout_s: float = 1.0, repeat: bool = True) -> None:
        rs = _rs()
        path = Path(path)
        if not path.is_file():
            raise CameraUnavailableError(f"recording {path} does not exist")
        pipeline, config = rs.pipeline(), rs.config()
        config.enable_device_from_file(str(path), repeat_playback=repeat)
        try:
            profile = pipeline.start(config)
        except RuntimeError as error:
            raise CameraUnavailableError(f"cannot play recording {path}: {error}") from None
        profile.get_device().as_playback().set_real_time(False)
        super().__init__(pipeline, profile, timeout_s, depth_filters=[])
