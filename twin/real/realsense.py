"""The Intel RealSense D415 as a `Camera`: live through pyrealsense2, or played back from a recording.

Depth is aligned to colour (the heightmap pairs each colour pixel with its depth), converted to metres
with the device's own depth scale, and the intrinsics are the device's factory values of the colour
stream. Live cameras use the D415's High Accuracy preset and Intel's recommended post-processing
(spatial then temporal filtering in disparity space) before alignment.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from pathlib import Path

import numpy as np

from twin.errors import RuntimeFault
from twin.types import CameraIntrinsics, RGBDFrame

_QUEUED_FRAMES = 4  # a played-back recording's frames read ahead of the reader (depth and colour)
_CLOSE_TIMEOUT_S = 30.0  # a closed recording reads on, dropping frames, to its end: a long one takes time


class CameraUnavailableError(RuntimeFault):
    """The camera is not connected or stopped sending frames (a fault at run time: exit 1)."""


class CameraSourceError(CameraUnavailableError):
    """The camera asked for cannot be used as given: a recording that does not exist, cannot be
    played or lacks a stream, or pyrealsense2 not installed (bad input: exit 2)."""

    exit_code = 2


def _rs():
    """pyrealsense2, an extra (only the real cell's camera needs it)."""
    try:
        import pyrealsense2 as rs
    except ImportError:
        raise CameraSourceError("the RealSense camera needs pyrealsense2, which is not installed; "
                                "install the extra: pip install '.[realsense]'") from None
    return rs


def intrinsics_from_profile(profile) -> CameraIntrinsics:
    """The factory intrinsics of a pyrealsense2 video stream profile."""
    raw = profile.as_video_stream_profile().get_intrinsics()
    return CameraIntrinsics(raw.width, raw.height, raw.fx, raw.fy, raw.ppx, raw.ppy)


class _AlignedCamera:
    """What a live camera and a playback share: depth aligned to colour, in metres, with the device's
    depth scale and the colour stream's factory intrinsics."""

    def _describe(self, device, colour_profile, depth_filters: list) -> None:
        rs = _rs()
        self._align = rs.align(rs.stream.color)
        self._depth_filters = depth_filters
        self.depth_scale = float(device.first_depth_sensor().get_depth_scale())
        self.intrinsics = intrinsics_from_profile(colour_profile)
        self.serial = (device.get_info(rs.camera_info.serial_number)
                       if device.supports(rs.camera_info.serial_number) else "unknown")

    def _to_rgbd(self, frames) -> RGBDFrame:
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


class RealSenseCamera(_AlignedCamera):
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
        self._pipeline = pipeline
        self._timeout_ms = int(timeout_s * 1000)
        self._describe(profile.get_device(), profile.get_stream(rs.stream.color), depth_filters)
        for _ in range(15):  # let auto-exposure and the temporal filter settle
            self.read()

    def read(self) -> RGBDFrame:
        try:
            frames = self._pipeline.wait_for_frames(self._timeout_ms)
        except RuntimeError as error:
            raise CameraUnavailableError(f"no camera frame within {self._timeout_ms} ms ({error})") from None
        return self._to_rgbd(frames)

    def close(self) -> None:
        self._pipeline.stop()


class RecordingCamera(_AlignedCamera):
    """Frames played back from a RealSense recording (.bag, or .db3 as librealsense >= 2.56 writes):
    each read is the recording's next depth and colour pair, none skipped; with `repeat`, the
    recording starts over at its end.

    The playback device is driven here, not through `rs.pipeline`: a pipeline starts playing in real
    time, and drops the frames a slow reader has not taken, before real time can be switched off;
    and its stop() tears the device down while the playback's reader thread may still be reading,
    which aborts the process ("pure virtual method called", 3 closes in 145 in a loop, librealsense
    2.59). Here real time is off before the first frame is read, and the device is only let go once
    its reader thread has stopped on its own, at the end of the recording. Frames reach Python on
    that thread, so nothing here waits for it while holding the GIL (playback.pause() would).
    """

    def __init__(self, path: str | Path, timeout_s: float = 1.0, repeat: bool = True) -> None:
        rs = _rs()
        self._path, self._timeout_s, self._repeat = Path(path), timeout_s, repeat
        if not self._path.is_file():
            raise CameraSourceError(f"recording {self._path} does not exist")
        self._context = rs.context()
        try:
            device = self._context.load_device(str(self._path))
        except RuntimeError as error:
            raise CameraSourceError(f"cannot play recording {self._path}: {error}") from None
        self._device, self._playback = device, device.as_playback()
        self._playback.set_real_time(False)  # before any sensor starts: every frame waits for its reader
        self._sensors = device.query_sensors()
        streams = {p.stream_type(): p for s in self._sensors for p in s.get_stream_profiles()}
        if rs.stream.depth not in streams or rs.stream.color not in streams:
            raise CameraSourceError(f"recording {self._path} lacks a depth or a colour stream "
                                    f"(has: {sorted(str(t) for t in streams)})")
        self._describe(device, streams[rs.stream.color], depth_filters=[])
        self._queued: deque = deque()
        self._ready = threading.Condition()  # guards _queued, _ended, _closing
        self._ended = self._closing = False
        self._playback.set_status_changed_callback(self._on_status)
        self._pair: dict = {}
        self._joiner = rs.processing_block(self._join)
        self._joined = rs.frame_queue(1, keep_frames=True)
        self._joiner.start(self._joined)
        self._start_streams()

    def read(self) -> RGBDFrame:
        rs = _rs()
        pair: dict = {}
        deadline = time.monotonic() + self._timeout_s
        while rs.stream.depth not in pair or rs.stream.color not in pair:
            frame = self._next_frame(deadline)
            pair[frame.profile.stream_type()] = frame
        self._pair = pair
        self._joiner.invoke(pair[rs.stream.depth])
        return self._to_rgbd(self._joined.wait_for_frame(int(self._timeout_s * 1000)).as_frameset())

    def close(self) -> None:
        """Let the reader thread run to the end of the recording, dropping frames, and stop there.
        Never raises (callers close the arm after the camera): a reader still going after
        `_CLOSE_TIMEOUT_S` keeps the device, which this object holds on to."""
        with self._ready:
            self._closing = True
            self._queued.clear()
            self._ready.notify_all()
            self._ready.wait_for(lambda: self._ended, timeout=_CLOSE_TIMEOUT_S)
            self._pair = {}

    def _start_streams(self) -> None:
        for sensor in self._sensors:
            sensor.open(sensor.get_stream_profiles())
        for sensor in self._sensors:
            sensor.start(self._on_frame)

    def _next_frame(self, deadline: float):
        """The recording's next frame; at its end, the first again (with `repeat`) or an error."""
        while True:
            with self._ready:
                while not self._queued and not self._ended:
                    if not self._ready.wait(timeout=max(0.0, deadline - time.monotonic())):
                        raise CameraUnavailableError(f"no frame from recording {self._path} "
                                                     f"within {self._timeout_s} s")
                if self._queued:
                    self._ready.notify_all()
                    return self._queued.popleft()
                if not self._repeat:
                    raise CameraUnavailableError(f"recording {self._path} has no more frames")
                self._ended = False
            for sensor in self._sensors:
                sensor.close()  # the end of the recording stopped the streams; open them anew
            self._start_streams()

    def _on_frame(self, frame) -> None:
        """On the reader thread: queue the frame, waiting while the queue is full (not real time)."""
        with self._ready:
            self._ready.wait_for(lambda: len(self._queued) < _QUEUED_FRAMES or self._closing)
            if not self._closing:
                self._queued.append(frame)
                self._ready.notify_all()

    def _on_status(self, status) -> None:
        """On the reader thread: the end of the recording stopped the playback (and its streams)."""
        if status == _rs().playback_status.stopped:
            with self._ready:
                self._ended = True
                self._ready.notify_all()

    def _join(self, frame, source) -> None:
        """Processing-block callback: the held depth and colour frames as one frame set, for align."""
        rs = _rs()
        source.frame_ready(source.allocate_composite_frame([self._pair[rs.stream.depth],
                                                            self._pair[rs.stream.color]]))
