"""The small interfaces the core works through: a robot, an RGB-D camera, and the sinks it is handed.

The MuJoCo arm and the HRSS driver (and the emulator's arm across the wire) implement `Robot`; the
simulated renderer, the RealSense, a .bag playback and the emulator stream implement `Camera`.
Everything above them (perception, policy, motion planning, the runtime loop) is shared. The
viewers and recorders are a `SinkStarter` the commands layer builds and hands to the run
(viewer.sinks.SinkLauncher is one), so the core never imports the viewer.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

from twin.events import EventBus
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


class Sink(Protocol):
    """A viewer or recorder fed from the run's EventBus; the run closes it when it ends."""

    def close(self) -> None:
        """Stop after the events already published are handled; release servers and files."""
        ...


class SinkStarter(Protocol):
    """The viewers and recorders a run asked for, started once its world exists."""

    @property
    def live(self) -> bool:
        """Someone may watch live: the arm's joint states go at the page's redraw rate."""
        ...

    @property
    def recording(self) -> bool:
        """A recording is made: the arm's joint states go by simulated time."""
        ...

    def start(self, bus: EventBus, control: Any, world: Any) -> list[Sink]:
        """Start the sinks on `bus`; `control` is the run's RunControl (the page's buttons) or None,
        `world` the SimWorld they draw (or None: the robot alone). Raises a one-line TwinError
        when one cannot start."""
        ...
