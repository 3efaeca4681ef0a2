"""`Emulator`: the HRSS protocol server on 127.0.0.1 in front of the emulated controller and cell.

Ports: command (1503) with request/reply frames; event (1504) where it pushes status-change (4702)
and alarm (4030) notifications in an assumed framing (one 500-byte frame: cmd 0, rlt, length, one
ASCII char per word; the real framing is undocumented); file (1505), accepted and drained; camera
(1506 by default), RGB-D frames in the framing of camera_stream.py. Port 0 picks a free port.

Every command received is appended to a JSONL log (time, sequence, id, name, decoded arguments,
result, what was done with the reply) before it is answered, so tests can prove what was and was
not sent. A command connection that closes stops motion, as HRSDK documents for an abnormal
disconnect. Requests are handled the moment they are read; replies go out through a per-connection
sender, so a delayed reply never delays the effect of the next request (MotionAbort included).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import queue
import socket
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from twin.config import CellConfig
from twin.errors import TwinError
from twin.real import hrss_protocol as hp
from twin.real.emulator import camera_stream
from twin.real.emulator.cell import CellDifferences, EmulatedCell
from twin.real.emulator.controller import EmulatedController
from twin.real.emulator.faults import DEFAULT_ALARM, DEFAULT_SHORT_BYTES, Fault, FaultState
from twin.real.emulator.trajectory import ArmLimits
from twin.real.hrss_protocol import CommandId, MotionState

log = logging.getLogger(__name__)

EVENT_STATUS = 4702
EVENT_ALARM = 4030


@dataclass(frozen=True)
class EmulatorSettings:
    host: str = "127.0.0.1"
    ports: tuple[int, int, int] = hp.DEFAULT_PORTS
    camera_port: int = 1506
    scenario: str = "static-easy"
    seed: int = 0
    log_path: Path | None = None  # JSONL of every command received
    hrss_mode: int = hp.HrssMode.EXT
    operator_level: int | None = None  # GetPermissions level that grants operator rights (None: all)
    accel_time_s: float = 0.3  # time to reach top joint speed at 100 %
    event_period_s: float = 0.5
    camera: bool = True
    camera_noise: bool = True
    differences: CellDifferences = field(default_factory=CellDifferences)
    faults: tuple[Fault, ...] = ()
    assumptions: hp.ProtocolAssumptions = field(default_factory=hp.ProtocolAssumptions)
    board: bool = False  # the ChArUco board of `twin calibrate` (its defaults) on the gripper


def _listen(host: str, port: int) -> socket.socket:
    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        server.bind((host, port))
    except OSError as error:
        server.close()
        raise TwinError(f"emulator cannot listen on {host}:{port}: {error}") from None
    server.listen(8)
    server.settimeout(0.2)
    return server


def _describe_args(cmd_id: int, params: tuple[int, ...], assumptions: hp.ProtocolAssumptions) -> dict:
    """The arguments of a request in readable form, for the command log."""
    if cmd_id in hp.MOTION_COMMANDS:
        try:
            return dataclasses.asdict(hp.parse_motion_request(cmd_id, params, assumptions))
        except ValueError as error:
            return {"malformed": str(error)}
    used = len(params)
    while used and params[used - 1] == 0:
        used -= 1
    return {"p": list(params[: min(used, 16)])}


class Emulator:
    """Start with `start()` (or `with Emulator(...)`), stop with `stop()`."""

    def __init__(self, config: CellConfig, settings: EmulatorSettings | None = None) -> None:
        self.config = config
        self.settings = settings or EmulatorSettings()
        self.faults = FaultState(list(self.settings.faults))
        self.cell: EmulatedCell | None = None
        self.controller: EmulatedController | None = None
        self.ports: tuple[int, int, int] = self.settings.ports
        self.camera_port = self.settings.camera_port
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._servers: list[socket.socket] = []
        self._clients: list[socket.socket] = []
        self._clients_lock = threading.Lock()
        self._event_queues: list[queue.Queue[bytes]] = []
        self._log_lock = threading.Lock()
        self._log_file = None
        self._commands = 0
        self._count_lock = threading.Lock()
        self._motion_since: float | None = None
        self._camera_last: bytes | None = None

    # --- lifecycle ---------------------------------------------------------------------------------

    def start(self) -> Emulator:
        """Build the cell, listen on every port, start the threads; on failure nothing stays open."""
        try:
            return self._start()
        except BaseException:
            self.stop()
            raise

    def _start(self) -> Emulator:
        s = self.settings
        self.cell = EmulatedCell(self.config, s.scenario, s.seed, s.differences, s.camera, s.camera_noise,
                                 board=s.board)
        limits = ArmLimits.from_speeds_deg(self.config.safety.max_joint_speed_deg_s, s.accel_time_s)
        cell = self.cell
        self.controller = EmulatedController(
            cell,
            limits,
            cell.joint_lower,
            cell.joint_upper,
            s.assumptions,
            hp.HrssMode(s.hrss_mode),
            operator_level=s.operator_level,
        )
        self.controller.on_alarm = self._announce_alarm
        self.cell.start(self.controller)  # before any port opens: its GL set-up stalls every thread
        if s.log_path is not None:
            Path(s.log_path).parent.mkdir(parents=True, exist_ok=True)
            self._log_file = open(s.log_path, "a", encoding="utf-8")  # noqa: SIM115 - closed in stop()
        handlers = [self._serve_commands, self._serve_events, self._drain_files]
        ports = []
        for port, handler in zip(s.ports, handlers, strict=True):
            server = _listen(s.host, port)
            self._servers.append(server)
            ports.append(server.getsockname()[1])
            self._spawn(self._accept_loop, server, handler)
        self.ports = tuple(ports)
        if s.camera:
            server = _listen(s.host, s.camera_port)
            self._servers.append(server)
            self.camera_port = server.getsockname()[1]
            self._spawn(self._accept_loop, server, self._serve_camera)
        self._spawn(self._monitor)
        return self

    def stop(self) -> None:
        self._stop.set()
        self.drop_connections()
        for server in self._servers:
            server.close()
        for thread in self._threads:
            thread.join(timeout=2.0)
        if self.cell is not None:
            self.cell.stop()
        if self._log_file is not None:
            self._log_file.close()
            self._log_file = None

    @property
    def running(self) -> bool:
        """Whether any of this emulator's threads is still alive."""
        cell_running = self.cell is not None and self.cell.running
        return cell_running or any(t.is_alive() for t in self._threads)

    def __enter__(self) -> Emulator:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def inject(self, fault: Fault) -> None:
        self.faults.inject(fault)

    def drop_connections(self) -> None:
        """Close every client connection now (the 'drop' fault, and shutdown)."""
        with self._clients_lock:
            clients, self._clients = self._clients, []
        for client in clients:
            with contextlib.suppress(OSError):
                client.shutdown(socket.SHUT_RDWR)
            client.close()

    def status_line(self) -> str:
        """One line for a terminal: modes, servo, override, motion, alarms, joints, traffic."""
        c = self.controller
        q = np.degrees(self.cell.measured_joints())
        return (
            f"mode {hp.HrssMode(c.hrss_mode).name} servo {'on' if c.servo else 'off'} "
            f"override {c.queue.override_pct:.0f}% motion {MotionState(c.motion_state()).name} "
            f"alarms {len(c.alarms)} commands {self._commands} joints {np.round(q, 1).tolist()} "
            f"lag {self.cell.lag_s:.2f}s"
        )

    def log_records(self) -> list[dict]:
        """Every command logged so far (the JSONL file read back)."""
        if self.settings.log_path is None:
            raise RuntimeError("this emulator was started without a log path")
        with self._log_lock:
            if self._log_file is not None:
                self._log_file.flush()
        text = Path(self.settings.log_path).read_text(encoding="utf-8")
        return [json.loads(line) for line in text.splitlines() if line.strip()]

    # --- threads -----------------------------------------------------------------------------------

    def _spawn(self, target, *args) -> None:
        thread = threading.Thread(target=target, args=args, daemon=True, name=f"emulator-{target.__name__}")
        self._threads.append(thread)
        thread.start()

    def _accept_loop(self, server: socket.socket, handler) -> None:
        while not self._stop.is_set():
            try:
                client, _ = server.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            with self._clients_lock:
                self._clients.append(client)
            threading.Thread(target=handler, args=(client,), daemon=True, name="emulator-client").start()

    def _monitor(self) -> None:
        """Fires faults whose trigger is time in motion (no command needs to arrive)."""
        while not self._stop.wait(0.01):
            if self.cell.failure is not None:
                log.error("emulator: %s; closing every connection", self.cell.failure)
                self._stop.set()
                self.drop_connections()
                return
            self._fire(self.faults.update(self._commands, self._motion_elapsed()))

    def _motion_elapsed(self) -> float | None:
        state = self.controller.motion_state()
        if state in (MotionState.RUNNING, MotionState.QUEUED):
            if self._motion_since is None:
                self._motion_since = time.monotonic()
            return time.monotonic() - self._motion_since
        self._motion_since = None
        return None

    def _fire(self, fired: list[Fault]) -> None:
        for fault in fired:
            log.warning("emulator: injecting fault %s", fault)
            if fault.kind == "drop":
                self.drop_connections()
            elif fault.kind == "alarm":
                code = int(fault.value) if fault.value is not None else DEFAULT_ALARM
                self.controller.raise_alarm(hp.Alarm((code >> 16) & 0xFF, (code >> 8) & 0xFF, code & 0xFF))

    def _serve_commands(self, client: socket.socket) -> None:
        outbox: queue.Queue[tuple[float, bytes] | None] = queue.Queue()
        sender = threading.Thread(target=self._send_replies, args=(client, outbox), daemon=True)
        sender.start()
        try:
            while not self._stop.is_set():
                try:
                    frame = camera_stream.recv_exact(client, hp.FRAME_SIZE, None)
                except (OSError, ConnectionError):
                    break
                cmd_id, params = hp.decode_request(frame)
                with self._count_lock:
                    self._commands += 1
                    seq = self._commands
                self._fire(self.faults.update(seq, self._motion_elapsed()))
                result, reply = self.controller.handle(cmd_id, params)
                reply, fate, delay = self._apply_reply_faults(reply, cmd_id, seq)
                self._log(seq, cmd_id, params, result, fate)
                if reply is not None:
                    outbox.put((time.monotonic() + delay, reply))
        finally:
            outbox.put(None)
            self.controller.abort()  # a vanished client stops the arm
            client.close()

    def _apply_reply_faults(self, reply: bytes, cmd_id: int, seq: int) -> tuple[bytes | None, str, float]:
        if self.faults.active("stop"):
            return None, "withheld", 0.0
        fate, delay = "sent", 0.0
        if self.faults.active("garbage"):
            noise = bytearray(np.random.default_rng(seq).integers(0, 256, hp.FRAME_SIZE, np.uint8))
            noise[0:2] = ((cmd_id + 1 + seq) & 0xFFFF).to_bytes(2, "little")
            if int.from_bytes(noise[0:2], "little") == cmd_id:
                noise[0] ^= 0xFF
            reply, fate = bytes(noise), "garbage"
        short = self.faults.active("short")
        if short is not None:
            reply, fate = reply[: int(short.value or DEFAULT_SHORT_BYTES)], "short"
        delayed = self.faults.active("delay")
        if delayed is not None:
            delay = float(delayed.value or 1.0)
            fate = f"{fate}, delayed {delay:g} s"
        return reply, fate, delay

    def _send_replies(self, client: socket.socket, outbox: queue.Queue) -> None:
        while True:
            item = outbox.get()
            if item is None:
                return
            send_at, reply = item
            wait = send_at - time.monotonic()
            if wait > 0 and self._stop.wait(wait):
                return
            try:
                client.sendall(reply)
            except OSError:
                return

    def _log(self, seq: int, cmd_id: int, params: tuple[int, ...], result: int, fate: str) -> None:
        try:
            name = CommandId(cmd_id).name
        except ValueError:
            name = {
                self.settings.assumptions.gripper_command_id: "GRIPPER_COMMAND",
                self.settings.assumptions.gripper_state_id: "GRIPPER_STATE",
            }.get(cmd_id, "UNKNOWN")
        record = {
            "t": time.time(),
            "seq": seq,
            "cmd_id": cmd_id,
            "name": name,
            "args": _describe_args(cmd_id, params, self.settings.assumptions),
            "result": result,
            "reply": fate,
        }
        with self._log_lock:
            if self._log_file is not None:
                self._log_file.write(json.dumps(record) + "\n")
                self._log_file.flush()

    # --- event, file and camera ports --------------------------------------------------------------

    def _event_frame(self, rlt: int, text: str) -> bytes:
        chars = hp.ascii_words(text[: hp.FRAME_SIZE // 2 - 3])
        return hp.encode_reply(0, rlt, chars, length=len(chars))

    def _announce_alarm(self, alarm: hp.Alarm) -> None:
        for outbox in list(self._event_queues):
            outbox.put(self._event_frame(EVENT_ALARM, alarm.text))

    def _serve_events(self, client: socket.socket) -> None:
        outbox: queue.Queue[bytes] = queue.Queue()
        self._event_queues.append(outbox)
        try:
            next_status = time.monotonic()
            while not self._stop.is_set():
                if time.monotonic() >= next_status:
                    outbox.put(self._event_frame(EVENT_STATUS, self.controller.status_text()))
                    next_status += self.settings.event_period_s
                try:
                    frame = outbox.get(timeout=max(0.0, next_status - time.monotonic()))
                except queue.Empty:
                    continue
                client.sendall(frame)
        except OSError:
            pass
        finally:
            self._event_queues.remove(outbox)
            client.close()

    def _drain_files(self, client: socket.socket) -> None:
        with contextlib.suppress(OSError), client:
            client.settimeout(None)
            while not self._stop.is_set() and client.recv(65536):
                pass

    def _serve_camera(self, client: socket.socket) -> None:
        with contextlib.suppress(OSError, ConnectionError, TimeoutError), client:
            while not self._stop.is_set():
                request = camera_stream.recv_exact(client, len(camera_stream.REQUEST), None)
                if request != camera_stream.REQUEST:
                    return
                if self.faults.active("freeze-camera") and self._camera_last is not None:
                    client.sendall(self._camera_last)
                    continue
                self._camera_last = camera_stream.encode_frame(self.cell.render())
                client.sendall(self._camera_last)
