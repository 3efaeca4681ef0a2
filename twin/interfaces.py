"""The two small interfaces behind which sim and real differ: a robot and an RGB-D camera.

The MuJoCo arm, the HRSS driver, the HRSDK backend (and the emulator's arm across the wire) implement
`Robot`; the simulated renderer, the RealSense, a .bag playback and the emulator stream implement
`Camera`. Everything above them (perception, policy, motion planning, the runtime loop) is shared.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from twin.types import RGBDFrame


@runtime_checkable
class Robot(Protocol):
    """A 6-axis arm with a parallel gripper. Joint vectors are radians, J1..J6."""

    def joint_positions(self) -> np.ndarray:
        """Measured joints now. Raises if no fresh measurement exists (never returns zeros)."""
        ...

    def follow_trajectory(self, times: np.ndarray, positions: np.ndarray) -> None:
        """Move through positions (K, 6) at times (K,) seconds from now; returns when done."""
        ...

    def stop(self) -> None:
        """Abort any motion now. Safe to call at any time, from any thread."""
        ...

    def gripper_open(self) -> None:
        """Open the jaws fully and wait until they stop."""
        ...

    def gripper_close(self, force: float = 1.0) -> float:
        """Close the jaws with a force level in (0, 1]; return the jaw gap (metres) once they stop."""
        ...

    def gripper_width(self) -> float:
        """The measured jaw gap in metres (1 mm closed .. 33 mm open on the XEG-32)."""
        ...


@runtime_checkable
class Camera(Protocol):
    """A fixed RGB-D camera: depth aligned to colour, metres, with intrinsics and a timestamp."""

    def read(self) -> RGBDFrame:
        """The newest frame. Raises if the camera is gone or its frames stopped coming."""
        ...
