"""The HIWIN XEG-32 electric gripper, driven through the arm controller.

The open HRSS protocol has no gripper commands (hrss-protocol.md 3). HRSDK drives the XEG-32 with
eg_* calls and digital outputs whose command ids are not public, so the project assumes two
extension commands on the command port, with ids from `ProtocolAssumptions.gripper_command_id` /
`gripper_state_id` (the emulator implements them; on a real controller map them to what drives the
gripper there, e.g. a small HRSS program watching digital outputs, and report the jaw gap back):
  command: p0 action (0 open, 1 close), p1 force percent, p2 speed mm/s (per jaw, 1..80)
  state:   d1-d2 int32 jaw gap in micrometres, d3 motion (0 stopped, 1 moving)
The XEG-32's force levels are L/M/H = 40/70/100 %; a requested force fraction picks the lowest
level at or above it. The jaw gap once the jaws stop is the grasp sensor (1 mm = closed on nothing).

Jaws closed on an object stop against it while the gripper's own setpoint may still travel, and a
controller may keep reporting "moving" then (a position ramp that has not reached "closed"). So a
motion also ends when the jaw gap, having moved, holds within `still_mm` for `still_s`: at the
slowest speed the XEG-32 takes (1 mm/s per jaw) the gap changes 0.6 mm in 0.3 s, so jaws still
moving are never taken for jaws holding something. A gap that never changed within `timeout_s` is
"did not move". Jaws pressed against an object move far slower than commanded: on the emulated cell
(static-medium, seed 5) jaw tips squeezing an object's sloped upper faces, pressing it into the
table, narrowed the gap at 6-10 mm/s against the 80 mm/s commanded: one such close settled after
2.45 s, another was still at 12.8 mm after 3 s and closing, which stopped the run. So jaws still
moving are waited for up to `max_motion_s`, the full stroke at the XEG-32's slowest speed; only a
gap that keeps changing past that is "still moving" (no stroke at any speed takes that long).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from twin.errors import RuntimeFault, TwinError
from twin.real import hrss_protocol as hp
from twin.real.hrss_client import HRSSClient


class GripperError(RuntimeFault):
    """The gripper did not do what it was told in time."""


@dataclass(frozen=True)
class GripperSettings:
    force_levels_pct: tuple[int, ...] = (40, 70, 100)  # XEG-32 L / M / H
    speed_mm_s: int = 40  # the XEG-32 moves at 1..80 mm/s
    timeout_s: float = 3.0  # jaws not moved by then "did not move" (a free 32 mm stroke at 40 mm/s: 0.8 s)
    max_motion_s: float = 16.0  # jaws still moving then are "still moving": 32 mm at 1 mm/s a jaw
    poll_s: float = 0.02
    still_mm: float = 0.2  # a gap that changes less than this ...
    still_s: float = 0.3  # ... for this long, after it moved, has stopped (on an object, say)


def force_level_pct(force: float, levels: tuple[int, ...]) -> int:
    """The lowest force level (percent) at or above `force` in (0, 1]."""
    if not 0.0 < force <= 1.0:
        raise TwinError(f"gripper force {force!r}: expected a fraction in (0, 1]")
    return min((level for level in levels if level >= force * 100 - 1e-9), default=max(levels))


class XEG32Gripper:
    """open / close(force) / width on the controller link; each motion waits until the jaws stop."""

    def __init__(self, client: HRSSClient, settings: GripperSettings | None = None) -> None:
        self.client = client
        self.settings = settings or GripperSettings()

    def open(self) -> None:
        self._move(hp.GripperAction.OPEN, 100)

    def close(self, force: float = 1.0) -> float:
        """Close with the force level for `force`; the jaw gap (m) once they stop."""
        self._move(hp.GripperAction.CLOSE, force_level_pct(force, self.settings.force_levels_pct))
        return self.width()

    def width(self) -> float:
        width, _ = self.client.gripper_state()
        return width

    def _move(self, action: hp.GripperAction, force_pct: int) -> None:
        settings = self.settings
        start_width, _ = self.client.gripper_state()
        self.client.gripper_command(action, force_pct, settings.speed_mm_s)
        started = time.monotonic()
        moved = False
        held_width, held_since = start_width, time.monotonic()
        while True:
            time.sleep(settings.poll_s)
            width, motion = self.client.gripper_state()
            if motion == hp.GripperMotion.STOPPED:
                return
            now = time.monotonic()
            moved = moved or abs(width - start_width) * 1000 > settings.still_mm
            if abs(width - held_width) * 1000 > settings.still_mm:
                held_width, held_since = width, now
            elif moved and now - held_since >= settings.still_s:
                return  # the jaws moved, then stopped: on an object, though the controller says moving
            # jaws that moved and still move are slowed (by an object, say), not faulty, until no
            # stroke at any speed could take this long
            limit = settings.max_motion_s if moved else settings.timeout_s
            if now - started > limit:
                verb = "still moving" if moved else "did not move"
                raise GripperError(f"gripper {verb} {limit} s after {action.name.lower()} "
                                   f"(jaw gap {width * 1000:.1f} mm)")
