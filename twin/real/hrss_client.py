"""A TCP client for the HRSS controller that fails loudly instead of reading zeros.

Unlike HIWIN's open client it: connects with timeouts, reads exact 500-byte replies with a deadline,
checks each reply's cmd_id and result code, serialises requests with a lock, drains the event port
in a thread (logging raw bytes so it can never fill), and treats a dead, silent or garbled link as
fatal: it sends a best-effort MotionAbort, closes every socket (an abnormal disconnect stops motion on
the controller) and every later call raises `LinkError`. It never returns joints it did not read.
"""

from __future__ import annotations

import contextlib
import json
import logging
import socket
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from twin.errors import RuntimeFault
from twin.real import hrss_protocol as hp
from twin.real.hrss_protocol import CommandId, ProtocolAssumptions, Reply

log = logging.getLogger(__name__)


class HRSSError(RuntimeFault):
    """Anything that went wrong talking to the controller."""


class LinkError(HRSSError):
    """The link is dead, silent or garbled; the client has closed it and refuses further requests."""


class ControllerError(HRSSError):
    """The controller answered a request with a non-zero result code."""

    def __init__(self, message: str, result: int) -> None:
        super().__init__(message)
        self.result = result


class AlarmError(HRSSError):
    """The controller reports alarms; motion is stopped until they are cleared."""

    def __init__(self, message: str, alarms: Sequence[hp.Alarm]) -> None:
        super().__init__(message)
        self.alarms = list(alarms)


class NotReadyError(HRSSError):
    """The controller is not in a state that allows motion (not EXT, servo off, ...)."""


class StaleStateError(HRSSError):
    """No joint measurement fresh enough exists."""


@dataclass(frozen=True)
class ClientSettings:
    connect_timeout_s: float = 2.0
    connect_attempts: int = 1  # HIWIN's client tries 3 times, 5 s apart
    connect_retry_s: float = 5.0
    reply_timeout_s: float = 0.4  # a reply later than this means the link is dead
    abort_timeout_s: float = 0.3  # how long a last-gasp MotionAbort may take on a failing link
    event_log: Path | None = None  # JSONL of raw event-port bytes (hex), for diagnosis
    assumptions: ProtocolAssumptions = field(default_factory=ProtocolAssumptions)


def _recv_exact(sock: socket.socket, size: int, deadline: float) -> bytes:
    """Exactly `size` bytes before `deadline` (monotonic), or LinkError saying how many came."""
    chunks = bytearray()
    while len(chunks) < size:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise LinkError(f"reply timed out: {len(chunks)} of {size} bytes arrived")
        sock.settimeout(remaining)
        try:
            chunk = sock.recv(size - len(chunks))
        except TimeoutError:
            raise LinkError(f"reply timed out: {len(chunks)} of {size} bytes arrived") from None
        except OSError as error:
            raise LinkError(f"command port failed: {error}") from None
        if not chunk:
            raise LinkError(f"controller closed the connection ({len(chunks)} of {size} bytes arrived)")
        chunks.extend(chunk)
    return bytes(chunks)


class FairLock:
    """A FIFO lock: threads get the command port in the order they asked for it, so the joint
    poller keeps its rate while another thread sends a burst of requests (threading.Lock lets a
    releasing thread take it straight back)."""

    def __init__(self) -> None:
        self._condition = threading.Condition(threading.Lock())
        self._waiting: deque[object] = deque()
        self._held = False

    def __enter__(self) -> None:
        ticket = object()
        with self._condition:
            self._waiting.append(ticket)
            while self._held or self._waiting[0] is not ticket:
                self._condition.wait()
            self._waiting.popleft()
            self._held = True

    def __exit__(self, *exc: object) -> None:
        with self._condition:
            self._held = False
            self._condition.notify_all()


class HRSSClient:
    """Request/reply on the command port; typed helpers for each command the project uses."""

    def __init__(
        self,
        host: str,
        ports: Sequence[int] = hp.DEFAULT_PORTS,
        settings: ClientSettings | None = None,
    ) -> None:
        if len(ports) != 3:
            raise ValueError(f"ports must be (command, event, file), got {ports}")
        self.host = host
        self.ports = tuple(int(p) for p in ports)
        self.settings = settings or ClientSettings()
        self.assumptions = self.settings.assumptions
        self._lock = FairLock()
        self._sockets: list[socket.socket] = []
        self._command: socket.socket | None = None
        self._dead: str | None = "not connected"
        self._closing = threading.Event()
        self._event_thread: threading.Thread | None = None
        self._failure_callbacks: list[Callable[[str], None]] = []
        self._poller: threading.Thread | None = None
        self._latest: tuple[np.ndarray, float] | None = None
        self._new_reading = threading.Condition()  # the poller notifies each reading, and its end
        self._poll_error: str | None = None
        self.event_bytes = 0

    # --- connection ----------------------------------------------------------------------------

    def connect(self) -> None:
        """Open 1503, 1504, 1505 in that order (each with a timeout) and start draining events."""
        opened = []
        try:
            for port in self.ports:
                opened.append(self._open(port))
        except LinkError:
            for sock in opened:
                sock.close()
            raise
        self._sockets = opened
        self._command = opened[0]
        self._dead = None
        self._closing.clear()
        self._event_thread = threading.Thread(target=self._drain_events, name="hrss-events", daemon=True)
        self._event_thread.start()

    def _open(self, port: int) -> socket.socket:
        """One port, with HIWIN's retry pattern (a pause before each retry), each try bounded."""
        attempts = self.settings.connect_attempts
        for attempt in range(1, attempts + 1):
            try:
                sock = socket.create_connection((self.host, port), timeout=self.settings.connect_timeout_s)
                break
            except OSError as error:
                if attempt == attempts:
                    tries = f" after {attempts} tries" if attempts > 1 else ""
                    where = f"{self.host}:{port}{tries}"
                    raise LinkError(f"cannot connect to the controller at {where}: {error}") from None
                time.sleep(self.settings.connect_retry_s)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return sock

    def close(self) -> None:
        """Close every socket (idempotent). The controller treats it as a disconnect."""
        self._closing.set()
        if self._dead is None:
            self._dead = "closed"
        for sock in self._sockets:
            with contextlib.suppress(OSError):
                sock.close()
        for thread in (self._event_thread, self._poller):
            if thread is not None and thread is not threading.current_thread():
                thread.join(timeout=1.0)

    @property
    def alive(self) -> bool:
        return self._dead is None

    def on_failure(self, callback: Callable[[str], None]) -> None:
        """Call `callback(reason)` once, from whichever thread found the link dead."""
        self._failure_callbacks.append(callback)

    def _fail(self, reason: str) -> None:
        """Mark the link dead: last-gasp MotionAbort, then close every socket."""
        if self._dead is not None:
            return
        self._dead = reason
        log.error("HRSS link failed: %s", reason)
        if self._command is not None:
            try:
                self._command.settimeout(self.settings.abort_timeout_s)
                self._command.sendall(hp.encode_request(CommandId.MOTION_ABORT))
            except OSError:
                pass
        self._closing.set()
        for sock in self._sockets:
            with contextlib.suppress(OSError):
                sock.close()

    def _notify_failure(self, reason: str) -> None:
        for callback in self._failure_callbacks:
            try:
                callback(reason)
            except Exception:  # a callback's bug must not hide the link failure
                log.exception("failure callback raised")

    def _drain_events(self) -> None:
        """Read the event port forever, logging raw bytes; its framing is undocumented (spec 4)."""
        sock = self._sockets[1]
        out = None
        if self.settings.event_log is not None:
            out = open(self.settings.event_log, "a", encoding="utf-8")  # noqa: SIM115 - lives with the thread
        try:
            sock.settimeout(0.2)
            while not self._closing.is_set():
                try:
                    chunk = sock.recv(65536)
                except TimeoutError:
                    continue
                except OSError:
                    break
                if not chunk:
                    if not self._closing.is_set():
                        log.warning("controller closed the event port")
                    break
                self.event_bytes += len(chunk)
                log.debug("event port: %d bytes %s", len(chunk), chunk[:64].hex())
                if out is not None:
                    out.write(json.dumps({"t": time.time(), "hex": chunk.hex()}) + "\n")
                    out.flush()
        finally:
            if out is not None:
                out.close()

    # --- requests ------------------------------------------------------------------------------

    def request(self, cmd_id: int, params: Sequence[int] = ()) -> Reply:
        """Send one frame and read its reply; any link fault is fatal (LinkError)."""
        frame = hp.encode_request(cmd_id, params)
        with self._lock:
            if self._dead is not None:
                raise LinkError(f"controller link is down: {self._dead}")
            assert self._command is not None
            try:
                self._command.settimeout(self.settings.reply_timeout_s)
                self._command.sendall(frame)
                deadline = time.monotonic() + self.settings.reply_timeout_s
                size = self.assumptions.reply_size
                reply = hp.decode_reply(_recv_exact(self._command, size, deadline), size)
                if reply.cmd_id == cmd_id:
                    return reply
                reason = f"reply carries cmd_id 0x{reply.cmd_id:04X} (garbled or stray frame)"
            except LinkError as error:
                reason = str(error)
            except OSError as error:
                reason = f"send failed: {error}"
            reason = f"{_name(cmd_id)}: {reason}"
            self._fail(reason)
        self._notify_failure(reason)  # outside the lock: callbacks may call the client (and get LinkError)
        raise LinkError(reason)

    def command(self, cmd_id: int, params: Sequence[int] = ()) -> Reply:
        """request() plus a result check: a non-zero result raises ControllerError with its meaning."""
        reply = self.request(cmd_id, params)
        if reply.result != hp.Result.OK:
            raise ControllerError(
                f"controller refused {_name(cmd_id)}: result {hp.describe_result(reply.result)}", reply.result
            )
        return reply

    # --- typed commands ------------------------------------------------------------------------

    def robot_version(self) -> str:
        return hp.parse_string(self.command(CommandId.GET_ROBOT_VERSION))

    def get_permissions(self, level: int | None = None) -> None:
        """Ask for operator rights with `level` (default: the assumed permissions_level)."""
        chosen = self.assumptions.permissions_level if level is None else level
        self.command(CommandId.GET_PERMISSIONS, [chosen])

    def hrss_mode(self) -> int:
        return self.command(CommandId.GET_HRSS_MODE).data[1]

    def set_operation_mode(self, mode: hp.OperationMode) -> None:
        self.command(CommandId.SET_ROBOT_MODE, [int(mode)])

    def operation_mode(self) -> int:
        return self.command(CommandId.GET_ROBOT_MODE).data[1]

    def set_servo(self, on: bool) -> None:
        self.command(CommandId.SET_SERVO_AMP, [1 if on else 0])

    def servo_on(self) -> bool:
        return self.command(CommandId.GET_SERVO_AMP).data[1] > 0

    def set_override(self, percent: int) -> None:
        _check_percent("override ratio", percent)
        self.command(CommandId.SET_OVERRIDE_RATIO, [int(percent)])

    def override(self) -> int:
        return self.command(CommandId.GET_OVERRIDE_RATIO).data[1]

    def set_ptp_speed(self, percent: int) -> None:
        _check_percent("PTP speed", percent)
        self.command(CommandId.SET_PTP_SPEED, [int(percent)])

    def ptp_speed(self) -> int:
        return self.command(CommandId.GET_PTP_SPEED).data[1]

    def alarms(self) -> list[hp.Alarm]:
        return hp.parse_alarms(self.command(CommandId.GET_ERROR_CODE), self.assumptions)

    def clear_alarms(self) -> None:
        self.command(CommandId.CONTROLLER_RESET)

    def joints_deg(self) -> np.ndarray:
        """Joint positions read now (degrees); raises rather than return anything unread."""
        return hp.parse_joints_deg(self.command(CommandId.GET_ACTUAL_POSITION, [1]))

    def tool_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The controller's own tool pose: (X Y Z mm, A B C deg) in the Base frame."""
        return hp.parse_pose(self.command(CommandId.GET_ACTUAL_POSITION, [0]), self.assumptions)

    def motion_state(self) -> int:
        return self.command(CommandId.GET_MOTION_STATE).data[1]

    def ptp_joint(self, joints_deg: Sequence[float], smoothing: bool = True) -> None:
        self.command(CommandId.PTP_JOINT, hp.ptp_joint_params(joints_deg, smoothing))

    def ptp_joint_with_velocity(
        self, joints_deg: Sequence[float], ratio_pct: float, acc_time_s: float, smoothing: bool = True
    ) -> None:
        params = hp.ptp_joint_with_velocity_params(
            joints_deg, ratio_pct, acc_time_s, self.assumptions, smoothing
        )
        self.command(CommandId.PTP_JOINT_WITH_VELOCITY, params)

    def spline_point(self, joints_deg: Sequence[float], time_s: float) -> None:
        self.command(CommandId.LINEAR_SPLINE_POINT, hp.spline_point_params(joints_deg, time_s))

    def abort(self) -> None:
        self.command(CommandId.MOTION_ABORT)

    def gripper_command(self, action: hp.GripperAction, force_pct: int, speed_mm_s: int) -> None:
        params = hp.gripper_command_params(action, force_pct, speed_mm_s)
        self.command(self.assumptions.gripper_command_id, params)

    def gripper_state(self) -> tuple[float, hp.GripperMotion]:
        return hp.parse_gripper_state(self.command(self.assumptions.gripper_state_id))

    # --- steady joint reading ------------------------------------------------------------------

    def start_joint_polling(
        self, rate_hz: float = 100.0, on_joints: Callable[[np.ndarray, float], None] | None = None
    ) -> None:
        """Read joints at `rate_hz` in a thread; `latest_joints()` returns the newest reading."""
        if self._poller is not None and self._poller.is_alive():
            return
        period = 1.0 / rate_hz

        def poll() -> None:
            next_time = time.monotonic()
            while not self._closing.is_set():
                try:
                    q = self.joints_deg()
                except HRSSError as error:
                    with self._new_reading:
                        self._poll_error = str(error)
                        self._new_reading.notify_all()
                    return
                stamp = time.monotonic()
                with self._new_reading:
                    self._latest = (q, stamp)
                    self._new_reading.notify_all()
                if on_joints is not None:
                    try:
                        on_joints(q, stamp)
                    except Exception:  # a consumer's bug must not stop the joint stream
                        log.exception("joint callback raised")
                next_time += period
                if next_time < time.monotonic() - period:  # far behind: skip ticks, do not burst
                    next_time = time.monotonic()
                self._closing.wait(max(0.0, next_time - time.monotonic()))

        self._poller = threading.Thread(target=poll, name="hrss-joints", daemon=True)
        self._poller.start()

    def latest_joints(self, max_age_s: float, wait_s: float = 0.0) -> np.ndarray:
        """The newest polled joints (degrees) if younger than max_age_s, else StaleStateError. When
        the newest is older, waits up to `wait_s` for the poller's next reading: a request still
        within the reply timeout is a slow link, not a dead one (on a loaded machine a poll
        cycle took 0.33 s, over the 0.25 s age limit but under the 0.4 s reply timeout)."""
        deadline = time.monotonic() + wait_s
        with self._new_reading:
            while True:
                if self._dead is not None:
                    raise LinkError(f"controller link is down: {self._dead}")
                latest = self._latest
                age = None if latest is None else time.monotonic() - latest[1]
                if age is not None and age <= max_age_s:
                    return latest[0].copy()
                remaining = deadline - time.monotonic()
                if remaining <= 0 or self._poll_error is not None:
                    break
                self._new_reading.wait(remaining)
        detail = f" (poller stopped: {self._poll_error})" if self._poll_error else ""
        if age is None:
            raise StaleStateError(f"no joint measurement has arrived yet{detail}")
        raise StaleStateError(f"newest joint measurement is {age:.3f} s old, limit {max_age_s} s{detail}")


def _name(cmd_id: int) -> str:
    try:
        return CommandId(cmd_id).name
    except ValueError:
        return f"command 0x{cmd_id:04X}"


def _check_percent(what: str, percent: float) -> None:
    if not 1 <= percent <= 100 or int(percent) != percent:
        raise ValueError(f"{what} {percent!r}: expected an integer percent in 1..100")
