"""Fault injection for the emulator: what can go wrong on a real link, on demand.

A `Fault` has a kind and a trigger. Triggers: after the emulator has received `after_commands`
commands, or once a motion has been executing for `in_motion_s` seconds (a fault "mid-motion").
Kinds:
  drop           close every client connection once (the controller vanished mid-motion)
  delay          delay every reply by `value` seconds from then on
  stop           stop replying (requests are still read and logged)
  garbage        replace every reply by 500 bytes of noise with a wrong cmd_id
  short          send only the first `value` bytes (default 200) of every reply
  alarm          raise controller alarm `value` (an int (A<<16)|(B<<8)|C; default 0x100001)
  freeze-camera  the camera stream keeps serving its last frame with its old timestamp
On the command line: KIND[=VALUE][@N | @motion+S], e.g. `delay=2@motion+0.2`, `garbage@40`.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

from twin.errors import TwinError

FAULT_KINDS = ("drop", "delay", "stop", "garbage", "short", "alarm", "freeze-camera")
DEFAULT_ALARM = 0x100001
DEFAULT_SHORT_BYTES = 200


@dataclass(frozen=True)
class Fault:
    kind: str
    after_commands: int = 0
    in_motion_s: float | None = None
    value: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise TwinError(f"unknown fault kind {self.kind!r}; expected one of {', '.join(FAULT_KINDS)}")

    @classmethod
    def parse(cls, text: str) -> Fault:
        """KIND[=VALUE][@N | @motion+S]; a one-line TwinError names what is wrong."""
        head, _, trigger = text.partition("@")
        kind, _, value_text = head.partition("=")
        try:
            value = float(int(value_text, 0)) if kind == "alarm" and value_text else None
            if value is None and value_text:
                value = float(value_text)
            if not trigger:
                return cls(kind, value=value)
            if trigger.startswith("motion+"):
                return cls(kind, in_motion_s=float(trigger[len("motion+") :]), value=value)
            return cls(kind, after_commands=int(trigger), value=value)
        except ValueError:
            raise TwinError(f"fault {text!r}: expected KIND[=VALUE][@N | @motion+SECONDS]") from None


class FaultState:
    """Which faults have fired; the server and camera ask it before each reply or frame."""

    def __init__(self, faults: list[Fault] | None = None) -> None:
        self._lock = threading.Lock()
        self._armed: list[Fault] = list(faults or [])
        self._active: dict[str, Fault] = {}
        self.fired_at: dict[str, float] = {}  # kind -> time.monotonic() it last fired

    def inject(self, fault: Fault) -> None:
        with self._lock:
            self._armed.append(fault)

    def clear(self) -> None:
        with self._lock:
            self._armed.clear()
            self._active.clear()
            self.fired_at.clear()

    def update(self, commands_received: int, motion_elapsed_s: float | None) -> list[Fault]:
        """Fire every armed fault whose trigger has come; returns the ones that just fired."""
        fired = []
        with self._lock:
            for fault in list(self._armed):
                if fault.in_motion_s is not None:
                    due = motion_elapsed_s is not None and motion_elapsed_s >= fault.in_motion_s
                else:
                    due = commands_received >= fault.after_commands
                if due:
                    self._armed.remove(fault)
                    fired.append(fault)
                    self.fired_at[fault.kind] = time.monotonic()
                    if fault.kind not in ("drop", "alarm"):  # one-shot faults are not kept active
                        self._active[fault.kind] = fault
        return fired

    def active(self, kind: str) -> Fault | None:
        with self._lock:
            return self._active.get(kind)
