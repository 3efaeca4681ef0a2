"""The HRSS command-port wire format: 500-byte little-endian frames of uint16 words.

Facts come from HIWIN's open client library (github HIWINCorporation/hiwin_robot_client_library)
and HIWIN's HRSDK manual; nothing here was verified on a controller. Every parameter the spec marks
unclear is a field of `ProtocolAssumptions`, so a user with a real controller corrects one place.

Request frame: word 0 = cmd_id, words 1..249 = param[0..248].
Reply frame:   word 0 = cmd_id (echo), word 1 = result, words 2..249 = data[0..247]; data[0] is a
length word, payload from data[1].
int32 values take two words, low word first (so 4 plain little-endian bytes); angles are
millidegrees; times are milliseconds; strings are one ASCII character per word.

This module is pure (bytes in, values out): the client and the emulator both use it, so they can
never disagree on a layout except where a test pins it to a hand-written frame.
"""

from __future__ import annotations

import dataclasses
import enum
import struct
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twin.errors import ConfigError, RuntimeFault, read_text_input

FRAME_SIZE = 500
REQUEST_PARAM_WORDS = 249
REPLY_DATA_WORDS = 248
DEFAULT_PORTS = (1503, 1504, 1505)  # command, event, file
MIN_REPLY_SIZE = 6 + 4 * 6  # cmd_id, result, data[0] and six int32 values


class CommandId(enum.IntEnum):
    """Command ids from HIWIN's open client library (`CommandId` enum, commander.cpp)."""

    GET_PERMISSIONS = 0x000A
    SET_PTP_SPEED = 0x0096
    GET_PTP_SPEED = 0x0098
    SET_OVERRIDE_RATIO = 0x012C
    GET_OVERRIDE_RATIO = 0x012D
    SET_SERVO_AMP = 0x0578
    GET_SERVO_AMP = 0x0579
    GET_ROBOT_VERSION = 0x057A
    SET_ROBOT_MODE = 0x058C
    GET_ROBOT_MODE = 0x058D
    CONTROLLER_RESET = 0x05AA
    PTP_JOINT = 0x07D2
    PTP_JOINT_WITH_VELOCITY = 0x07D6
    LINEAR_SPLINE_POINT = 0x07E8
    CUBIC_SPLINE_POINT = 0x07E9
    QUINTIC_SPLINE_POINT = 0x07EA
    EXT_PTP_JOINT = 0x07EF
    MOTION_ABORT = 0x07FA
    GET_EXT_ACTUAL_RPM = 0x0863
    GET_EXT_ACTUAL_POSITION = 0x0864
    GET_ACTUAL_POSITION = 0x0866
    GET_ACTUAL_RPM = 0x0867
    GET_ERROR_CODE = 0x086C
    GET_MOTION_STATE = 0x086D
    SET_LOG_LEVEL = 0x1003
    GET_ACTUAL_CURRENT = 0x100A
    GET_HRSS_VERSION = 0x100B
    GET_HRSS_MODE = 0x1036


MOTION_COMMANDS = frozenset(
    {
        CommandId.PTP_JOINT,
        CommandId.PTP_JOINT_WITH_VELOCITY,
        CommandId.LINEAR_SPLINE_POINT,
        CommandId.CUBIC_SPLINE_POINT,
        CommandId.QUINTIC_SPLINE_POINT,
        CommandId.EXT_PTP_JOINT,
    }
)


# Commands an observer connection may not send (HRSDK: observers get a subset of commands). Abort
# and every read are allowed to anyone.
OPERATOR_COMMANDS = MOTION_COMMANDS | {
    CommandId.SET_PTP_SPEED,
    CommandId.SET_OVERRIDE_RATIO,
    CommandId.SET_SERVO_AMP,
    CommandId.SET_ROBOT_MODE,
    CommandId.CONTROLLER_RESET,
    CommandId.SET_LOG_LEVEL,
}


class HrssMode(enum.IntEnum):
    """GetHrssMode d1 [M 4.8.1]. Only EXT lets a PC move the arm; the operator sets it on the pendant."""

    T1 = 0
    AUT = 1
    T2 = 2
    EXT = 3


class OperationMode(enum.IntEnum):
    """SetRobotMode / GetRobotMode: HRSDK's operation mode."""

    MANUAL = 0
    AUTO = 1


class MotionState(enum.IntEnum):
    """GetMotionState d1, named by HRSDK's meaning (the open library's names disagree, see spec 3)."""

    SERVER_OFF = 0
    IDLE = 1
    RUNNING = 2
    HOLD = 3
    DELAY = 4
    QUEUED = 5


RESULT_MEANINGS: dict[int, str] = {
    0: "OK",
    100: "not licensed",
    200: "file error",
    201: "file error",
    2000: "cannot execute",
    2004: "bad parameter",
    2005: "execution fault",
    2006: "not accepted in the current state",
    2007: "string too long",
    4000: "not allowed in the current mode",
    4001: "servo is off",
    4003: "motion register full",
    4010: "task error",
    4011: "task error",
    4012: "task error",
    4013: "task error",
    9999: "function fault",
}


class Result(enum.IntEnum):
    """The `result` codes the emulator and the client name in code (HRSDK error table, spec 3)."""

    OK = 0
    CANNOT_EXECUTE = 2000
    BAD_PARAMETER = 2004
    EXECUTION_FAULT = 2005
    NOT_ACCEPTED_IN_STATE = 2006
    STRING_TOO_LONG = 2007
    NOT_ALLOWED_IN_MODE = 4000
    SERVO_OFF = 4001
    MOTION_REGISTER_FULL = 4003
    FUNCTION_FAULT = 9999


def describe_result(code: int) -> str:
    """'2004 (bad parameter)': the code with its meaning from HRSDK's table."""
    return f"{code} ({RESULT_MEANINGS.get(code, 'unknown result code')})"


@dataclass(frozen=True)
class ProtocolAssumptions:
    """Every part of the wire format that the spec marks unclear (hrss-protocol.md 7), in one place.

    Defaults follow HIWIN's open client library v0.0.3 where it is explicit, and HRSDK's manual
    where the library is silent. The emulator implements the same assumptions, so a wrong guess
    shows up only against a real controller: change it here.
    """

    # 7.1: GetPermissions p0. The library sends 0; HIWIN's sample connects with 1. When a command
    # that needs operator rights is refused with 4000/2006, the driver asks once more with the
    # fallback level (None: never).
    permissions_level: int = 0
    permissions_fallback_level: int | None = 1
    # 7.2: which GetMotionState values mean "the arm is done" (HRSDK: 1 idle). The library's
    # isInMotion() is true only for 5; HRSDK's 2 (running) and 5 (queued) are both "not done".
    idle_states: tuple[int, ...] = (MotionState.IDLE,)
    # 7.3: PtpJointWithVelocity. Wire acc_time = seconds * this (C0 hard-coded 250000 for 250 ms);
    # ratio = percent * ptp_ratio_scale; v0.0.3 puts a smoothing word at p4 and the joints at p5..16,
    # the earliest copy had no smoothing word (joints at p4..15).
    acc_time_wire_per_s: float = 1_000_000.0
    ptp_ratio_scale: int = 1000
    ptp_velocity_has_smoothing_word: bool = True
    # 7.5: data[0]'s unit; the library only uses it for alarms as "count = data[0] / 4".
    alarm_length_per_record: int = 4
    # 7.6: spline time: True = each point's duration since the previous point; False = time from
    # the first point of the stream.
    spline_time_is_segment: bool = True
    # 7.7: GetActualPosition in Cartesian space (p0 = 0): X Y Z A B C as int32, assumed mm x 1000
    # and deg x 1000 by analogy with the joint encoding (HRSDK's +-2147418.112 range fits).
    pose_wire_per_mm: float = 1000.0
    pose_wire_per_deg: float = 1000.0
    # 7.8: how many bytes a reply has. Assumed: whole 500-byte frames; anything shorter within the
    # reply timeout is an error. A controller found to send shorter replies is read with a smaller
    # value (never below MIN_REPLY_SIZE, which holds the six int32 joints); the unsent tail of the
    # frame is then treated as zeros by the decoder.
    reply_size: int = FRAME_SIZE
    # HRSDK: wait about 100 ms after servo on before sending motion [M 4.8.2].
    servo_on_settle_s: float = 0.1
    # The open protocol has no gripper commands (spec 3, "Not in the open library"). The project
    # assumes two extension ids that the emulator implements; on a real controller they must be
    # mapped to whatever drives the XEG-32 there (digital outputs or HRSDK's eg_* calls).
    gripper_command_id: int = 0x7E01
    gripper_state_id: int = 0x7E02

    def __post_init__(self) -> None:
        if not MIN_REPLY_SIZE <= self.reply_size <= FRAME_SIZE or self.reply_size % 2:
            raise ValueError(
                f"reply_size {self.reply_size}: expected an even byte count in {MIN_REPLY_SIZE}..{FRAME_SIZE}"
            )


# --- words and frames --------------------------------------------------------------------------


def int32_words(value: int) -> tuple[int, int]:
    """A signed int32 as (low word, high word): the library's param[k]=low, param[k+1]=high."""
    if not -(2**31) <= value < 2**31:
        raise ValueError(f"int32 value {value} out of range")
    unsigned = value & 0xFFFFFFFF
    return unsigned & 0xFFFF, unsigned >> 16


def words_int32(words: Sequence[int], index: int) -> int:
    """The signed int32 stored at words[index] (low) and words[index + 1] (high)."""
    unsigned = (words[index] & 0xFFFF) | ((words[index + 1] & 0xFFFF) << 16)
    return unsigned - (1 << 32) if unsigned >= 1 << 31 else unsigned


def int32_list_words(values: Sequence[int]) -> list[int]:
    words: list[int] = []
    for value in values:
        words.extend(int32_words(int(value)))
    return words


def words_int32_list(words: Sequence[int], start: int, count: int) -> list[int]:
    return [words_int32(words, start + 2 * i) for i in range(count)]


def ascii_words(text: str) -> list[int]:
    """One ASCII character per word, character in the low byte (strings are not packed)."""
    try:
        encoded = text.encode("ascii")
    except UnicodeEncodeError:
        raise ValueError(f"{text!r} is not ASCII") from None
    return list(encoded)


def words_ascii(words: Sequence[int]) -> str:
    return "".join(chr(word & 0xFF) for word in words)


def deg_to_mdeg(degrees: float) -> int:
    return int(round(degrees * 1000.0))


def mdeg_to_deg(mdeg: int) -> float:
    return mdeg / 1000.0


def _pack_words(words: Sequence[int], total: int) -> bytes:
    if len(words) > total:
        raise ValueError(f"{len(words)} words do not fit a frame of {total}")
    padded = [int(w) & 0xFFFF for w in words] + [0] * (total - len(words))
    return struct.pack(f"<{total}H", *padded)


def encode_request(cmd_id: int, params: Sequence[int] = ()) -> bytes:
    """A 500-byte request: cmd_id then 249 parameter words (unused ones 0)."""
    for word in params:
        if not 0 <= int(word) <= 0xFFFF:
            raise ValueError(f"parameter word {word} is not a uint16")
    return _pack_words([cmd_id, *params], FRAME_SIZE // 2)


def decode_request(frame: bytes) -> tuple[int, tuple[int, ...]]:
    """(cmd_id, 249 parameter words) of a request frame."""
    if len(frame) != FRAME_SIZE:
        raise ValueError(f"request frame is {len(frame)} bytes, expected {FRAME_SIZE}")
    words = struct.unpack(f"<{FRAME_SIZE // 2}H", frame)
    return words[0], words[1:]


class MalformedReply(RuntimeFault, ValueError):
    """A reply from the controller that does not decode (wrong size, a length past the frame): a
    fault of the link or the controller, one line at the command line (a ValueError for callers
    that catch those)."""


@dataclass(frozen=True)
class Reply:
    cmd_id: int
    result: int
    data: tuple[int, ...]  # data[0] (length word) .. data[247]

    def int32(self, index: int) -> int:
        """The i-th int32 of the payload (starts at data[1 + 2i], byte 6 + 4i)."""
        return words_int32(self.data, 1 + 2 * index)

    def int32s(self, count: int) -> list[int]:
        return [self.int32(i) for i in range(count)]


def encode_reply(cmd_id: int, result: int, payload: Sequence[int] = (), length: int | None = None) -> bytes:
    """A 500-byte reply; data[0] is the payload length in words unless `length` says otherwise."""
    data0 = len(payload) if length is None else length
    return _pack_words([cmd_id, result, data0, *payload], FRAME_SIZE // 2)


def decode_reply(frame: bytes, size: int = FRAME_SIZE) -> Reply:
    """Decode a reply of `size` bytes (ProtocolAssumptions.reply_size); a shorter assumed size
    leaves the rest of the 500-byte frame at zero."""
    if len(frame) != size:
        raise MalformedReply(f"controller reply is {len(frame)} bytes, expected {size}")
    frame = frame + bytes(FRAME_SIZE - size)
    words = struct.unpack(f"<{FRAME_SIZE // 2}H", frame)
    return Reply(words[0], words[1], tuple(words[2:]))


# --- request parameters for the commands the driver sends ---------------------------------------


def joints_deg_text(joints_deg: Sequence[float]) -> str:
    """The ASCII PtpJoint text: degrees, fixed 7 decimals, comma-separated, no spaces."""
    return ",".join(f"{value:.7f}" for value in joints_deg)


def ptp_joint_params(joints_deg: Sequence[float], smoothing: bool = True) -> list[int]:
    """PtpJoint (0x07D2): p0 smoothing, p1 character count, p2.. the text."""
    chars = ascii_words(joints_deg_text(joints_deg))
    if len(chars) > REQUEST_PARAM_WORDS - 2:
        raise ValueError("joint text does not fit one frame")
    return [1 if smoothing else 0, len(chars), *chars]


def ptp_joint_with_velocity_params(
    joints_deg: Sequence[float],
    ratio_pct: float,
    acc_time_s: float,
    assumptions: ProtocolAssumptions,
    smoothing: bool = True,
) -> list[int]:
    """PtpJointWithVelocity (0x07D6): acc_time, ratio, [smoothing], six joints in mdeg."""
    if len(joints_deg) != 6:
        raise ValueError(f"expected 6 joint values, got {len(joints_deg)}")
    words = int32_list_words(
        [round(acc_time_s * assumptions.acc_time_wire_per_s), round(ratio_pct * assumptions.ptp_ratio_scale)]
    )
    if assumptions.ptp_velocity_has_smoothing_word:
        words.append(1 if smoothing else 0)
    return words + int32_list_words([deg_to_mdeg(v) for v in joints_deg])


def spline_point_params(joints_deg: Sequence[float], time_s: float) -> list[int]:
    """LinearSplinePoint (0x07E8): 9 positions in mdeg (6 arm + 3 external, unused 0), time in ms."""
    if len(joints_deg) != 6:
        raise ValueError(f"expected 6 joint values, got {len(joints_deg)}")
    positions = [deg_to_mdeg(v) for v in joints_deg] + [0, 0, 0]
    return int32_list_words([*positions, round(time_s * 1000.0)])


# --- decoding parameters on the controller side (used by the emulator) -------------------------


# Where each spline command keeps its int32 time (after 9 positions, 9 velocities, 9 accelerations).
SPLINE_TIME_WORD = {
    CommandId.LINEAR_SPLINE_POINT: 18,
    CommandId.CUBIC_SPLINE_POINT: 36,
    CommandId.QUINTIC_SPLINE_POINT: 54,
}


@dataclass(frozen=True)
class MotionRequest:
    """A decoded motion command: target joints (deg) and what timing it asked for."""

    kind: str  # "ptp" or "spline"
    joints_deg: tuple[float, ...]
    ratio_pct: float | None = None  # ptp with velocity
    acc_time_s: float | None = None
    time_s: float | None = None  # spline point time
    smoothing: bool = False


def parse_motion_request(
    cmd_id: int, params: Sequence[int], assumptions: ProtocolAssumptions
) -> MotionRequest:
    """Decode a motion command's parameters; ValueError names what is malformed."""
    if cmd_id in (CommandId.PTP_JOINT, CommandId.EXT_PTP_JOINT):
        count = params[1]
        if count > REQUEST_PARAM_WORDS - 2:
            raise ValueError(f"text length {count} exceeds the frame")
        text = words_ascii(params[2 : 2 + count])
        try:
            values = [float(part) for part in text.split(",")]
        except ValueError:
            raise ValueError(f"joint text {text!r} is not comma-separated numbers") from None
        expected = 6 if cmd_id == CommandId.PTP_JOINT else 9
        if len(values) != expected:
            raise ValueError(f"joint text has {len(values)} values, expected {expected}")
        return MotionRequest("ptp", tuple(values[:6]), smoothing=bool(params[0]))
    if cmd_id == CommandId.PTP_JOINT_WITH_VELOCITY:
        acc_wire, ratio_wire = words_int32_list(params, 0, 2)
        start = 5 if assumptions.ptp_velocity_has_smoothing_word else 4
        smoothing = bool(params[4]) if assumptions.ptp_velocity_has_smoothing_word else False
        joints = words_int32_list(params, start, 6)
        return MotionRequest(
            "ptp",
            tuple(mdeg_to_deg(v) for v in joints),
            ratio_pct=ratio_wire / assumptions.ptp_ratio_scale,
            acc_time_s=acc_wire / assumptions.acc_time_wire_per_s,
            smoothing=smoothing,
        )
    if cmd_id in (
        CommandId.LINEAR_SPLINE_POINT,
        CommandId.CUBIC_SPLINE_POINT,
        CommandId.QUINTIC_SPLINE_POINT,
    ):
        positions = words_int32_list(params, 0, 9)
        time_index = {
            CommandId.LINEAR_SPLINE_POINT: 18,
            CommandId.CUBIC_SPLINE_POINT: 36,
            CommandId.QUINTIC_SPLINE_POINT: 54,
        }[CommandId(cmd_id)]
        time_ms = words_int32(params, time_index)
        return MotionRequest("spline", tuple(mdeg_to_deg(v) for v in positions[:6]), time_s=time_ms / 1000.0)
    raise ValueError(f"command 0x{cmd_id:04X} is not a motion command")


# --- decoding replies ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Alarm:
    """One controller alarm, printed the way HIWIN's driver prints it: Err%02x-%02x-%02x."""

    a: int
    b: int
    c: int

    @property
    def code(self) -> int:
        return (self.a << 16) | (self.b << 8) | self.c

    @property
    def text(self) -> str:
        return f"Err{self.a:02x}-{self.b:02x}-{self.c:02x}"


def alarm_record_words(alarm: Alarm) -> list[int]:
    """The 4-word record of one alarm: d(4i+1), d(4i+2) unused low words; C | B<<8; A."""
    return [0, 0, (alarm.b << 8) | alarm.c, alarm.a]


def parse_alarms(reply: Reply, assumptions: ProtocolAssumptions) -> list[Alarm]:
    """GetErrorCode: count = data[0] / 4, record i at d(4i+1)..d(4i+4); empty means no error."""
    count = reply.data[0] // assumptions.alarm_length_per_record
    if count * 4 > REPLY_DATA_WORDS - 1:
        raise MalformedReply(f"controller reply: alarm count {count} does not fit a reply frame")
    alarms = []
    for i in range(count):
        word3 = reply.data[4 * i + 3]
        word4 = reply.data[4 * i + 4]
        alarms.append(Alarm(word4 & 0xFF, word3 >> 8, word3 & 0xFF))
    return alarms


def parse_string(reply: Reply) -> str:
    """A response string: data[1] = length, characters from data[2]."""
    length = reply.data[1]
    if length > REPLY_DATA_WORDS - 2:
        raise MalformedReply(f"controller reply to {_command_name(reply.cmd_id)}: string length {length} "
                             f"exceeds the frame ({REPLY_DATA_WORDS - 2} characters at most)")
    try:
        return words_ascii(reply.data[2 : 2 + length])
    except ValueError as error:
        raise MalformedReply(f"controller reply to {_command_name(reply.cmd_id)}: {error}") from None


def _command_name(cmd_id: int) -> str:
    try:
        return CommandId(cmd_id).name
    except ValueError:
        return f"command 0x{cmd_id:04X}"


def string_payload(text: str) -> list[int]:
    """Payload words of a response string (the emulator's side of parse_string)."""
    chars = ascii_words(text)
    return [len(chars), *chars]


def pose_payload(
    xyz_mm: Sequence[float], abc_deg: Sequence[float], assumptions: ProtocolAssumptions
) -> list[int]:
    """GetActualPosition (Cartesian) payload: 6 int32 from data[1] (the emulator's side)."""
    values = [round(v * assumptions.pose_wire_per_mm) for v in xyz_mm]
    values += [round(v * assumptions.pose_wire_per_deg) for v in abc_deg]
    return int32_list_words(values)


def parse_pose(reply: Reply, assumptions: ProtocolAssumptions) -> tuple[np.ndarray, np.ndarray]:
    """(X Y Z mm, A B C deg) of the tool frame in the Base frame from a Cartesian position reply."""
    values = np.array(reply.int32s(6), dtype=float)
    return values[:3] / assumptions.pose_wire_per_mm, values[3:] / assumptions.pose_wire_per_deg


def parse_joints_deg(reply: Reply) -> np.ndarray:
    """GetActualPosition (joint space): 6 int32 millidegrees from data[1]."""
    return np.array(reply.int32s(6), dtype=float) / 1000.0


# --- the gripper extension (a project assumption, see ProtocolAssumptions.gripper_*) ------------


class GripperAction(enum.IntEnum):
    OPEN = 0
    CLOSE = 1


class GripperMotion(enum.IntEnum):
    STOPPED = 0
    MOVING = 1


def gripper_command_params(action: GripperAction, force_pct: int, speed_mm_s: int) -> list[int]:
    """Gripper command: p0 action (0 open, 1 close), p1 force percent, p2 speed in mm/s."""
    return [int(action), int(force_pct), int(speed_mm_s)]


def gripper_state_payload(width_m: float, motion: GripperMotion) -> list[int]:
    """Gripper state reply payload: int32 jaw gap in micrometres at d1-d2, motion at d3."""
    return [*int32_words(int(round(width_m * 1e6))), int(motion)]


def parse_gripper_state(reply: Reply) -> tuple[float, GripperMotion]:
    """(jaw gap in metres, motion) from a gripper state reply."""
    return reply.int32(0) / 1e6, GripperMotion(reply.data[3])


# --- assumptions from a file ----------------------------------------------------------------------


def load_assumptions(path: str | Path) -> ProtocolAssumptions:
    """ProtocolAssumptions from a TOML file of `key = value` lines (any subset of the fields), so a
    user with a real controller corrects a guess without editing code. ConfigError on a bad file."""
    path = Path(path)
    try:
        table = tomllib.loads(read_text_input(path, "protocol assumptions file"))
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"{path} is not valid TOML: {error}") from None
    fields = {f.name: f for f in dataclasses.fields(ProtocolAssumptions)}
    values: dict[str, object] = {}
    for key, value in table.items():
        if key not in fields:
            raise ConfigError(f"{path}: unknown key {key!r}; expected one of {sorted(fields)}")
        default = getattr(ProtocolAssumptions(), key)
        if isinstance(default, tuple):
            if not isinstance(value, list) or not all(isinstance(v, int) for v in value):
                raise ConfigError(f"{path}: {key} = {value!r}: expected a list of integers")
            value = tuple(value)
        elif isinstance(default, bool):
            if not isinstance(value, bool):
                raise ConfigError(f"{path}: {key} = {value!r}: expected true or false")
        elif isinstance(default, int):
            if not isinstance(value, int) or isinstance(value, bool):
                raise ConfigError(f"{path}: {key} = {value!r}: expected an integer")
        elif isinstance(default, float):
            if not isinstance(value, int | float) or isinstance(value, bool):
                raise ConfigError(f"{path}: {key} = {value!r}: expected a number")
            value = float(value)
        values[key] = value
    try:
        return ProtocolAssumptions(**values)
    except ValueError as error:
        raise ConfigError(f"{path}: {error}") from None
