"""RealSense playback: a recording made by librealsense itself (a software device) plays back as a Camera
with metres, factory intrinsics and timestamps; a missing camera or file is a one-line error."""

import time

import numpy as np
import pytest

rs = pytest.importorskip("pyrealsense2")

from twin.real.realsense import CameraUnavailableError, RealSenseCamera, RecordingCamera  # noqa: E402

WIDTH, HEIGHT = 64, 48


def _record(path, frames: int) -> None:
    """Record `frames` depth+colour frames of a software D4xx: depth i-th frame = 400 + i mm,
    colour = a horizontal ramp plus i."""
    device = rs.software_device()
    sensor = device.add_sensor("Stereo Module")
    intrinsics = rs.intrinsics()
    intrinsics.width, intrinsics.height = WIDTH, HEIGHT
    intrinsics.fx, intrinsics.fy, intrinsics.ppx, intrinsics.ppy = 61.5, 61.7, 31.5, 23.5
    intrinsics.model, intrinsics.coeffs = rs.distortion.none, [0.0] * 5
    profiles = []
    for uid, (stream, fmt, bpp) in enumerate([(rs.stream.depth, rs.format.z16, 2),
                                              (rs.stream.color, rs.format.rgb8, 3)]):
        video = rs.video_stream()
        video.type, video.index, video.uid = stream, 0, uid
        video.width, video.height, video.fps, video.bpp, video.fmt = WIDTH, HEIGHT, 30, bpp, fmt
        video.intrinsics = intrinsics
        profiles.append(sensor.add_video_stream(video))
    identity = rs.extrinsics()
    identity.rotation, identity.translation = [1, 0, 0, 0, 1, 0, 0, 0, 1], [0, 0, 0]
    profiles[0].register_extrinsics_to(profiles[1], identity)
    sensor.add_read_only_option(rs.option.depth_units, 0.001)
    recorder = rs.recorder(str(path), device)
    sensor.open(profiles)
    sensor.start(rs.frame_queue(10))
    ramp = np.tile(np.arange(WIDTH, dtype=np.uint8)[None, :, None], (HEIGHT, 1, 3))
    for i in range(frames):
        for profile, pixels, bpp in [(profiles[0], np.full((HEIGHT, WIDTH), 400 + i, np.uint16), 2),
                                     (profiles[1], ramp + i, 3)]:
            frame = rs.software_video_frame()
            frame.pixels, frame.bpp, frame.stride = pixels, bpp, WIDTH * bpp
            frame.timestamp, frame.frame_number = 1000.0 + 33.0 * i, i
            frame.domain = rs.timestamp_domain.hardware_clock
            frame.profile = profile.as_video_stream_profile()
            sensor.on_video_frame(frame)
        time.sleep(0.02)
    sensor.stop()
    sensor.close()
    del recorder


def test_a_recording_plays_back_in_metres_with_its_intrinsics(tmp_path):
    path = tmp_path / "table.db3"
    _record(path, frames=4)
    camera = RecordingCamera(path, repeat=False)
    try:
        assert camera.depth_scale == pytest.approx(0.001)
        assert (camera.intrinsics.fx, camera.intrinsics.cy) == pytest.approx((61.5, 23.5))
        first, second = camera.read(), camera.read()
    finally:
        camera.close()
    assert first.depth.dtype == np.float32 and first.depth.shape == (HEIGHT, WIDTH)
    assert np.median(first.depth[first.depth > 0]) == pytest.approx(0.400, abs=1e-6)
    assert np.median(second.depth[second.depth > 0]) == pytest.approx(0.401, abs=1e-6)
    assert first.rgb.shape == (HEIGHT, WIDTH, 3) and first.rgb[10, 20, 0] == 20
    assert second.timestamp - first.timestamp == pytest.approx(0.033, abs=1e-6)


def _depths(camera, reads: int) -> list[float]:
    try:
        return [round(float(np.median(camera.read().depth)), 6) for _ in range(reads)]
    finally:
        camera.close()


def test_every_frame_plays_back_once_in_order_and_a_repeated_recording_starts_over(tmp_path):
    path = tmp_path / "table.db3"
    _record(path, frames=6)
    assert _depths(RecordingCamera(path, repeat=True), 14) == [0.400 + 0.001 * (i % 6) for i in range(14)]


def test_a_recording_without_repeat_ends_with_a_clear_error(tmp_path):
    path = tmp_path / "table.db3"
    _record(path, frames=3)
    with pytest.raises(CameraUnavailableError, match="has no more frames"):
        _depths(RecordingCamera(path, repeat=False), 4)


def test_a_missing_recording_is_a_clear_error(tmp_path):
    with pytest.raises(CameraUnavailableError, match="does not exist"):
        RecordingCamera(tmp_path / "none.bag")


def test_no_connected_camera_is_a_clear_error():
    if len(rs.context().query_devices()) > 0:
        pytest.skip("a RealSense is connected to this machine")
    with pytest.raises(CameraUnavailableError, match="no RealSense camera connected"):
        RealSenseCamera()
