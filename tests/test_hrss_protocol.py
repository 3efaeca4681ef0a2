"""Byte layouts of every HRSS command the driver sends, against frames written by hand from the spec.

The expected bytes are spelled out literally (not built with the module under test), so a wrong word
order, a packed string or a wrong scale fails here.
"""

import numpy as np
import pytest

from twin.errors import ConfigError
from twin.real import hrss_protocol as hp
from twin.real.hrss_protocol import CommandId, ProtocolAssumptions


def frame(*prefix: int) -> bytes:
    """A 500-byte frame whose first bytes are `prefix`, the rest zero."""
    return bytes(prefix) + bytes(500 - len(prefix))


def test_get_actual_position_request_is_cmd_then_space_type_joint():
    assert hp.encode_request(CommandId.GET_ACTUAL_POSITION, [1]) == frame(0x66, 0x08, 0x01, 0x00)


@pytest.mark.parametrize(
    "command, first_bytes",
    [
        (CommandId.MOTION_ABORT, (0xFA, 0x07)),
        (CommandId.GET_HRSS_MODE, (0x36, 0x10)),
        (CommandId.GET_ERROR_CODE, (0x6C, 0x08)),
        (CommandId.GET_MOTION_STATE, (0x6D, 0x08)),
        (CommandId.GET_ROBOT_VERSION, (0x7A, 0x05)),
        (CommandId.GET_ROBOT_MODE, (0x8D, 0x05)),
        (CommandId.GET_SERVO_AMP, (0x79, 0x05)),
        (CommandId.GET_OVERRIDE_RATIO, (0x2D, 0x01)),
        (CommandId.GET_PTP_SPEED, (0x98, 0x00)),
        (CommandId.CONTROLLER_RESET, (0xAA, 0x05)),
        (CommandId.GET_PERMISSIONS, (0x0A, 0x00)),  # p0 = 0, the library's level
    ],
    ids=lambda v: v.name if isinstance(v, CommandId) else "",
)
def test_parameterless_requests_are_just_the_id(command, first_bytes):
    assert hp.encode_request(command) == frame(*first_bytes)


def test_single_word_replies_carry_their_value_in_d1_at_byte_6():
    reply = hp.decode_reply(frame(0x36, 0x10, 0x00, 0x00, 0x01, 0x00, 0x03, 0x00))
    assert (reply.cmd_id, reply.result, reply.data[0], reply.data[1]) == (CommandId.GET_HRSS_MODE, 0, 1, 3)
    refused = hp.decode_reply(frame(0xD6, 0x07, 0xA1, 0x0F))  # 0x0FA1 = 4001
    assert refused.result == hp.Result.SERVO_OFF


def test_setters_put_their_value_in_p0():
    assert hp.encode_request(CommandId.SET_OVERRIDE_RATIO, [20]) == frame(0x2C, 0x01, 20, 0)
    assert hp.encode_request(CommandId.SET_PTP_SPEED, [100]) == frame(0x96, 0x00, 100, 0)
    assert hp.encode_request(CommandId.SET_SERVO_AMP, [1]) == frame(0x78, 0x05, 1, 0)
    assert hp.encode_request(CommandId.SET_ROBOT_MODE, [1]) == frame(0x8C, 0x05, 1, 0)


def test_ptp_joint_with_velocity_layout_int32_low_word_first_millidegrees():
    params = hp.ptp_joint_with_velocity_params(
        [10.5, -20.0, 0.0, 0.0, -90.0, 0.0], ratio_pct=50, acc_time_s=0.25, assumptions=ProtocolAssumptions()
    )
    expected = frame(
        0xD6, 0x07,
        0x90, 0xD0, 0x03, 0x00,  # acc_time 250 ms x 1000 = 250000 = 0x0003D090
        0x50, 0xC3, 0x00, 0x00,  # ratio 50 % x 1000 = 50000 = 0xC350
        0x01, 0x00,  # smoothing on
        0x04, 0x29, 0x00, 0x00,  # J1 10500 mdeg
        0xE0, 0xB1, 0xFF, 0xFF,  # J2 -20000 mdeg
        0, 0, 0, 0,
        0, 0, 0, 0,
        0x70, 0xA0, 0xFE, 0xFF,  # J5 -90000 mdeg
        0, 0, 0, 0,
    )  # fmt: skip
    assert hp.encode_request(CommandId.PTP_JOINT_WITH_VELOCITY, params) == expected


def test_ptp_joint_with_velocity_without_smoothing_word_moves_joints_to_p4():
    assumptions = ProtocolAssumptions(ptp_velocity_has_smoothing_word=False)
    params = hp.ptp_joint_with_velocity_params([1.0, 0, 0, 0, 0, 0], 100, 0.25, assumptions)
    assert params[4:6] == [1000, 0]
    assert len(params) == 4 + 12


def test_ptp_joint_ascii_is_one_character_per_word():
    joints = [0.0, -28.6478898, 0.0, 0.0, -90.0, 0.0]
    text = "0.0000000,-28.6478898,0.0000000,0.0000000,-90.0000000,0.0000000"
    encoded = hp.encode_request(CommandId.PTP_JOINT, hp.ptp_joint_params(joints))
    expected_chars = b"".join(bytes([c, 0]) for c in text.encode())
    assert encoded == frame(0xD2, 0x07, 0x01, 0x00, len(text), 0x00, *expected_chars)


def test_linear_spline_point_has_nine_positions_then_time_in_ms():
    params = hp.spline_point_params([1.0, -2.0, 0, 0, 0, 0], time_s=0.04)
    expected = frame(
        0xE8, 0x07,
        0xE8, 0x03, 0x00, 0x00,  # 1000 mdeg
        0x30, 0xF8, 0xFF, 0xFF,  # -2000 mdeg
        *([0] * 4 * 7),  # J3..J6 and three external axes
        40, 0, 0, 0,  # 40 ms
    )  # fmt: skip
    assert hp.encode_request(CommandId.LINEAR_SPLINE_POINT, params) == expected


def test_gripper_extension_uses_the_assumed_ids():
    assumptions = ProtocolAssumptions()
    params = hp.gripper_command_params(hp.GripperAction.CLOSE, 70, 40)
    assert hp.encode_request(assumptions.gripper_command_id, params) == frame(0x01, 0x7E, 1, 0, 70, 0, 40, 0)


def test_decode_joint_reply_from_hand_written_bytes():
    raw = frame(
        0x66, 0x08,  # cmd echo
        0x00, 0x00,  # result OK
        0x0C, 0x00,  # 12 payload words
        0x04, 0x29, 0x00, 0x00,  # 10.5 deg
        0xE0, 0xB1, 0xFF, 0xFF,  # -20 deg
        0x01, 0x00, 0x00, 0x00,  # 0.001 deg
        0xFF, 0xFF, 0xFF, 0xFF,  # -0.001 deg
        0x70, 0xA0, 0xFE, 0xFF,  # -90 deg
        0x40, 0x7E, 0x05, 0x00,  # 360 deg = 360000 = 0x57E40
    )  # fmt: skip
    reply = hp.decode_reply(raw)
    assert reply.cmd_id == CommandId.GET_ACTUAL_POSITION and reply.result == 0
    np.testing.assert_allclose(hp.parse_joints_deg(reply), [10.5, -20.0, 0.001, -0.001, -90.0, 360.0])


def test_decode_alarm_records_bytes_as_the_library_reads_them():
    raw = frame(
        0x6C, 0x08, 0x00, 0x00,
        0x08, 0x00,  # data[0] = 8 -> two records
        0xAA, 0xAA, 0xBB, 0xBB,  # d1, d2: ignored low words
        0x56, 0x34,  # d3: C = 0x56 (low), B = 0x34 (high)
        0x12, 0x00,  # d4: A = 0x12
        0, 0, 0, 0,
        0x03, 0x02,
        0x01, 0x00,
    )  # fmt: skip
    alarms = hp.parse_alarms(hp.decode_reply(raw), ProtocolAssumptions())
    assert [a.text for a in alarms] == ["Err12-34-56", "Err01-02-03"]
    assert alarms[0].code == 0x123456


def test_empty_alarm_list_means_no_error():
    assert hp.parse_alarms(hp.decode_reply(frame(0x6C, 0x08)), ProtocolAssumptions()) == []


def test_decode_version_string_one_char_per_word():
    text = b"HRSS 3.3.29"
    raw = frame(0x7A, 0x05, 0, 0, len(text) + 1, 0, len(text), 0, *b"".join(bytes([c, 0]) for c in text))
    assert hp.parse_string(hp.decode_reply(raw)) == "HRSS 3.3.29"


def test_alarm_record_words_round_trip_through_reply_frames():
    alarm = hp.Alarm(0x10, 0x02, 0x7F)
    reply = hp.decode_reply(hp.encode_reply(CommandId.GET_ERROR_CODE, 0, hp.alarm_record_words(alarm)))
    assert hp.parse_alarms(reply, ProtocolAssumptions()) == [alarm]


def test_motion_requests_decode_back_to_what_was_encoded():
    assumptions = ProtocolAssumptions()
    joints = [12.345, -45.0, 30.001, 0.0, -90.0, 179.999]
    ptp = hp.parse_motion_request(
        CommandId.PTP_JOINT_WITH_VELOCITY,
        hp.ptp_joint_with_velocity_params(joints, 35, 0.3, assumptions),
        assumptions,
    )
    assert ptp.ratio_pct == 35 and ptp.acc_time_s == pytest.approx(0.3)
    np.testing.assert_allclose(ptp.joints_deg, joints)
    spline = hp.parse_motion_request(
        CommandId.LINEAR_SPLINE_POINT, hp.spline_point_params(joints, 0.02), assumptions
    )
    assert spline.time_s == pytest.approx(0.02)
    ascii_ptp = hp.parse_motion_request(CommandId.PTP_JOINT, hp.ptp_joint_params(joints), assumptions)
    np.testing.assert_allclose(ascii_ptp.joints_deg, joints)


def test_a_shorter_assumed_reply_size_decodes_and_is_bounded():
    short = frame(0x66, 0x08, 0, 0, 0x0C, 0x00, 0x04, 0x29, 0, 0)[:64]
    reply = hp.decode_reply(short, size=64)
    assert reply.int32(0) == 10500 and len(reply.data) == hp.REPLY_DATA_WORDS
    with pytest.raises(ValueError, match="reply_size 20"):
        ProtocolAssumptions(reply_size=20)


def test_wrong_sizes_and_values_are_refused():
    with pytest.raises(ValueError, match="499 bytes"):
        hp.decode_reply(bytes(499))
    with pytest.raises(ValueError, match="out of range"):
        hp.int32_words(2**31)
    with pytest.raises(ValueError, match="expected 6"):
        hp.spline_point_params([0.0] * 5, 0.1)
    assert hp.describe_result(4001) == "4001 (servo is off)"


def test_decode_cartesian_pose_reply_mm_and_deg_times_1000():
    # HIWIN's home check value: X 0, Y 368, Z 293.5 mm, A 180, B 0, C 90 deg (cell-hardware.md).
    raw = frame(
        0x66, 0x08, 0x00, 0x00, 0x0C, 0x00,
        0, 0, 0, 0,
        0x80, 0x9D, 0x05, 0x00,  # 368000
        0x7C, 0x7A, 0x04, 0x00,  # 293500
        0x20, 0xBF, 0x02, 0x00,  # 180000
        0, 0, 0, 0,
        0x90, 0x5F, 0x01, 0x00,  # 90000
    )  # fmt: skip
    xyz, abc = hp.parse_pose(hp.decode_reply(raw), ProtocolAssumptions())
    np.testing.assert_allclose(xyz, [0.0, 368.0, 293.5])
    np.testing.assert_allclose(abc, [180.0, 0.0, 90.0])
    assert hp.encode_request(CommandId.GET_ACTUAL_POSITION, [0]) == frame(0x66, 0x08)


def test_assumptions_load_from_a_toml_file(tmp_path):
    path = tmp_path / "hrss.toml"
    path.write_text(
        "permissions_level = 1\nidle_states = [1, 5]\n"
        "acc_time_wire_per_s = 1000\nspline_time_is_segment = false\n"
    )
    loaded = hp.load_assumptions(path)
    assert loaded == ProtocolAssumptions(
        permissions_level=1, idle_states=(1, 5), acc_time_wire_per_s=1000.0, spline_time_is_segment=False
    )
    path.write_text("reply_sise = 400\n")
    with pytest.raises(ConfigError, match="unknown key 'reply_sise'"):
        hp.load_assumptions(path)
    path.write_text("spline_time_is_segment = 1\n")
    with pytest.raises(ConfigError, match="spline_time_is_segment = 1: expected true or false"):
        hp.load_assumptions(path)
    path.write_text("reply_size = 10\n")
    with pytest.raises(ConfigError, match="reply_size 10"):
        hp.load_assumptions(path)
