"""A small framing for RGB-D frames on a TCP stream (the emulator's camera, on loopback).

The client sends the 4 bytes `RGBD`; the server answers with one frame:
  header  <8s I I d f f f f I I  = magic b"TWRGBD01", width, height, timestamp (s, float64),
                                   fx, fy, cx, cy (float32), rgb byte count, depth byte count
  rgb     height * width * 3 uint8, row-major RGB
  depth   height * width uint16 little-endian, millimetres along the optical axis, 0 = no data
          (the D415's z16 format with its 0.001 m depth scale)
Either side closes the connection on anything it cannot parse.
"""

from __future__ import annotations

import socket
import struct
import time

import numpy as np

from twin.types import CameraIntrinsics, RGBDFrame

REQUEST = b"RGBD"
MAGIC = b"TWRGBD01"
HEADER = struct.Struct("<8sIIdffffII")
DEPTH_SCALE = 0.001  # metres per depth unit


def encode_frame(frame: RGBDFrame) -> bytes:
    rgb = np.ascontiguousarray(frame.rgb, dtype=np.uint8)
    height, width = frame.depth.shape
    if rgb.shape != (height, width, 3):
        raise ValueError(f"rgb shape {rgb.shape} does not match depth shape {frame.depth.shape}")
    depth = np.clip(np.round(np.nan_to_num(frame.depth, nan=0.0) / DEPTH_SCALE), 0, 65535).astype("<u2")
    k = frame.intrinsics
    header = HEADER.pack(
        MAGIC, width, height, frame.timestamp, k.fx, k.fy, k.cx, k.cy, rgb.nbytes, depth.nbytes
    )
    return header + rgb.tobytes() + depth.tobytes()


def recv_exact(sock: socket.socket, size: int, deadline: float | None) -> bytes:
    """Exactly `size` bytes before the monotonic deadline (None: wait as long as it takes);
    TimeoutError or ConnectionError otherwise."""
    data = bytearray()
    while len(data) < size:
        if deadline is None:
            sock.settimeout(None)
        else:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError(f"{len(data)} of {size} bytes arrived in time")
            sock.settimeout(remaining)
        chunk = sock.recv(min(size - len(data), 1 << 20))
        if not chunk:
            raise ConnectionError(f"stream closed after {len(data)} of {size} bytes")
        data.extend(chunk)
    return bytes(data)


def read_frame(sock: socket.socket, deadline: float) -> RGBDFrame:
    """One frame from the stream (after a REQUEST was sent); ValueError on a malformed header."""
    magic, width, height, stamp, fx, fy, cx, cy, rgb_len, depth_len = HEADER.unpack(
        recv_exact(sock, HEADER.size, deadline)
    )
    if magic != MAGIC:
        raise ValueError(f"bad frame magic {magic!r}")
    if rgb_len != width * height * 3 or depth_len != width * height * 2:
        raise ValueError(f"frame sizes {rgb_len}/{depth_len} do not match {width}x{height}")
    rgb = np.frombuffer(recv_exact(sock, rgb_len, deadline), dtype=np.uint8).reshape(height, width, 3)
    raw_depth = np.frombuffer(recv_exact(sock, depth_len, deadline), dtype="<u2").reshape(height, width)
    depth = raw_depth.astype(np.float32) * np.float32(DEPTH_SCALE)
    return RGBDFrame(
        rgb=rgb.copy(),
        depth=depth,
        intrinsics=CameraIntrinsics(width, height, fx, fy, cx, cy),
        timestamp=stamp,
    )
