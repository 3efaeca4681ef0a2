"""The XEG-32 driver tells jaws holding an object from jaws still moving, even against a controller
that keeps reporting "moving" while its setpoint ramps on (twin.real.gripper): a gap that moved and
then holds still is a stop; a gap that keeps changing, however slowly, is motion until the timeout;
a gap that never changed is a gripper that did not move."""

from __future__ import annotations

import time

import pytest

from twin.real import hrss_protocol as hp
from twin.real.gripper import GripperError, GripperSettings, XEG32Gripper


class ScriptedGripper:
    """A controller link whose jaw gap follows `gap(t)` (mm, t seconds after the command) and whose
    motion flag says "moving" until `stops_at` (None: forever)."""

    def __init__(self, gap, stops_at: float | None = None) -> None:
        self._gap, self._stops_at = gap, stops_at
        self._commanded: float | None = None

    def gripper_command(self, action, force_pct, speed_mm_s) -> None:
        self._commanded = time.monotonic()

    def gripper_state(self) -> tuple[float, hp.GripperMotion]:
        t = 0.0 if self._commanded is None else time.monotonic() - self._commanded
        moving = self._stops_at is None or t < self._stops_at
        return self._gap(t) / 1000.0, hp.GripperMotion.MOVING if moving else hp.GripperMotion.STOPPED


SETTINGS = GripperSettings(timeout_s=1.5, max_motion_s=2.5, poll_s=0.01)


def test_jaws_that_stop_on_an_object_are_holding_though_the_controller_says_moving():
    link = ScriptedGripper(lambda t: max(33.0 - 80.0 * t, 12.8))  # 40 mm/s a jaw, blocked at 12.8 mm
    started = time.monotonic()
    gap = XEG32Gripper(link, SETTINGS).close(1.0)
    assert gap == pytest.approx(0.0128)
    assert time.monotonic() - started < 0.25 + SETTINGS.still_s + 0.2  # soon after the jaws stopped


@pytest.mark.parametrize("mm_per_s", [2.0, 80.0])  # the XEG-32's slowest and fastest, both jaws
def test_jaws_still_moving_are_never_taken_for_holding(mm_per_s):
    link = ScriptedGripper(lambda t: 33.0 - mm_per_s * t)
    with pytest.raises(GripperError, match=r"gripper still moving 2.5 s after close \(jaw gap"):
        XEG32Gripper(link, SETTINGS).close(1.0)


def test_jaws_slowed_by_an_object_are_waited_for_past_the_free_stroke_timeout():
    """The emulated cell's case (static-medium, seed 5, 13th grasp): tips pressing a lying object into
    the table narrowed the gap at ~7 mm/s, 33 -> 12.8 mm in 3 s; the run used to stop there with
    "gripper still moving 3.0 s after close". They settle later, and that is a grasp, not a fault."""
    link = ScriptedGripper(lambda t: max(33.0 - 7.0 * t, 2.0))  # settles at 2 mm after 4.4 s
    started = time.monotonic()
    gap = XEG32Gripper(link, GripperSettings(timeout_s=3.0, poll_s=0.01)).close(1.0)
    assert gap == pytest.approx(0.002)
    assert 4.4 < time.monotonic() - started < 4.4 + 0.3 + 0.3


def test_jaws_that_never_move_are_reported_as_such():
    link = ScriptedGripper(lambda t: 33.0)
    with pytest.raises(GripperError, match=r"gripper did not move 1.5 s after open \(jaw gap 33.0 mm\)"):
        XEG32Gripper(link, SETTINGS).open()


def test_the_controllers_stopped_flag_still_ends_a_motion_at_once():
    link = ScriptedGripper(lambda t: max(33.0 - 80.0 * t, 1.0), stops_at=0.45)
    started = time.monotonic()
    assert XEG32Gripper(link, SETTINGS).close(0.4) == pytest.approx(0.001)
    assert time.monotonic() - started < 0.45 + 0.15
