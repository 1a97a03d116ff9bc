"""Tests for the ROS-free Agilex Piper CAN codec (actionground_ros.piper).

Wire encodings as piper_sdk 0.6.2 writes and reads them (actionground_ros/piper/protocol.py records
them), fault cases 43, 48, 51-52 of docs/fault_cases.md (malformed frames, e-stop frame, no wrapping,
exact 180/pi), and a cross-check against the vendor's own parser/encoder (piper_sdk
``C_PiperParserV2.EncodeMessage`` / ``DecodeMessage``; test dependency only).
"""

from __future__ import annotations

import math
import struct
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from actionground_ros.piper import codec as C
from actionground_ros.piper import protocol as P
from actionground_ros.piper import (
    CodecError, Frame, GripperCode, decode_frame, decode_message, encode_arm_status,
    encode_emergency_stop, encode_gripper, encode_gripper_feedback, encode_high_speed,
    encode_joint_command, encode_joint_feedback, encode_low_speed, encode_motion_ctrl_2,
    encode_motor_enable, encode_resume, to_message,
)

can = pytest.importorskip("can")

HALF_MDEG_RAD = 0.5 * math.pi / 180_000.0
# SDK soft limits [rad] (piper_param_manager.py), widened by 0.2 rad: the codec must be exact
# everywhere a joint can physically be, not just inside the soft limits.
JOINT_RANGES = [(-2.8179, 2.8179), (-0.2, 3.34), (-3.167, 0.2), (-1.945, 1.945),
                (-1.42, 1.42), (-2.29439, 2.29439)]
# The IDs the arm sends at 200 Hz / 40 Hz that the bridge consumes.
PIPER_FEEDBACK_IDS = [P.ARM_STATUS, *P.JOINT_FB_IDS, P.GRIPPER_FB, *P.HIGH_SPEED_FB,
                      *P.LOW_SPEED_FB, *P.END_POSE_FB_IDS, P.LIMITS_ANGLE_SPEED_FB, P.LIMITS_ACC_FB]

joint_vectors = st.tuples(*[st.floats(lo, hi, allow_nan=False) for lo, hi in JOINT_RANGES])
int32s = st.integers(P.INT32_MIN, P.INT32_MAX)
payloads = st.binary(min_size=8, max_size=8)


def hexf(frame: Frame) -> str:
    return f"{frame.arbitration_id:03x} {frame.data.hex()}"


def reason_of(fn, *args, **kwargs) -> str:
    with pytest.raises(CodecError) as exc:
        fn(*args, **kwargs)
    return exc.value.reason


# ---------------------------------------------------------------------------------------------
# Exact wire encodings (protocol doc, produced by the installed SDK's encoder)
# ---------------------------------------------------------------------------------------------


def test_joint_command_wire_encoding_from_the_doc():
    # 0.5 rad = 28.648 deg -> 28648 = 0x6fe8; -1 deg -> -1000 = 0xfffffc18.
    f12, f34, f56 = encode_joint_command([0.5, math.radians(-1.0), 0, 0, 0, 0])
    assert hexf(f12) == "155 00006fe8fffffc18"
    assert hexf(f34) == "156 0000000000000000"
    assert hexf(f56) == "157 0000000000000000"


@pytest.mark.parametrize("frame, expected", [
    (lambda: encode_gripper(0.05, 1.0, GripperCode.ENABLE), "159 0000c35003e80100"),
    (lambda: encode_motion_ctrl_2(P.CtrlMode.CAN, P.MoveMode.MOVE_J, 30), "151 01011e0000000000"),
    (lambda: encode_emergency_stop(), "150 0100000000000000"),
    (lambda: encode_motor_enable(True), "471 0702000000000000"),
    (lambda: encode_motor_enable(False), "471 0701000000000000"),
], ids=["gripper", "motion_ctrl_2", "estop", "enable", "disable"])
def test_wire_encodings_from_the_doc(frame, expected):
    f = frame()
    assert hexf(f) == expected
    assert isinstance(f.data, bytes) and len(f.data) == 8


def test_gripper_defaults_are_one_newton_metre_and_enable():
    assert encode_gripper(0.05) == encode_gripper(0.05, 1.0, GripperCode.ENABLE, False)


def test_resume_is_not_the_stop():
    # 0x02 drops the arm (reset); the stop must be 0x01 (fault case 48).
    assert hexf(encode_resume()) == "150 0200000000000000"
    assert encode_emergency_stop().data[0] == P.EmergencyStop.QUICK_STOP == 0x01
    assert encode_emergency_stop() != encode_resume()
    assert "fall" in C.encode_resume.__doc__ and "fall" in P.EmergencyStop.__doc__
    assert "never" in C.encode_resume.__doc__.lower()


def test_constants():
    assert P.BITRATE == 1_000_000 and P.DLC == 8 and P.FEEDBACK_RATE_HZ == 200.0
    assert P.CURRENT_TO_EFFORT == (1.18125,) * 3 + (0.95844,) * 3
    assert (P.JOINT_CTRL_12, P.JOINT_CTRL_34, P.JOINT_CTRL_56) == (0x155, 0x156, 0x157)
    assert P.HIGH_SPEED_FB == tuple(range(0x251, 0x257))
    assert P.LOW_SPEED_FB == tuple(range(0x261, 0x267))
    assert (P.QUERY_LIMITS, P.SET_ANGLE_SPEED_LIMIT, P.JOINT_CONFIG) == (0x472, 0x474, 0x475)
    assert (P.LIMITS_ANGLE_SPEED_FB, P.LIMITS_ACC_FB) == (0x473, 0x47C)
    assert [int(P.ErrCode[f"J{j}_ANGLE_LIMIT"]) for j in range(1, 7)] == [1 << b for b in range(8, 14)]
    assert [int(P.ErrCode[f"J{j}_COMM_ERROR"]) for j in range(1, 7)] == [1 << b for b in range(6)]
    assert P.DriverStatus.ENABLED == 1 << 6 and P.DriverStatus.COLLISION == 1 << 4
    assert P.DriverStatus.STALL == 1 << 7 and P.GripperStatus.DRIVER_ENABLED == 1 << 6


# ---------------------------------------------------------------------------------------------
# Units: exact 180/pi (fault case 52)
# ---------------------------------------------------------------------------------------------


def test_mdeg_per_rad_is_exactly_180_over_pi():
    assert P.MDEG_PER_RAD == 1000.0 * 180.0 / math.pi
    assert P.RAD_PER_MDEG * P.MDEG_PER_RAD == pytest.approx(1.0, abs=1e-15)


def test_conversion_would_fail_with_the_3_14_factor():
    # piper_ros uses 1000*180/3.14: at 2.6 rad that is 149045 instead of 148969 (76 mdeg off).
    f12, _, _ = encode_joint_command([2.6, math.pi / 2, 0, 0, 0, 0])
    j1, j2 = struct.unpack(">ii", f12.data)
    assert j1 == round(2.6 * 180_000 / math.pi) == 148969
    assert j1 != round(2.6 * 180_000 / 3.14)
    assert j2 == 90000
    f12, _, _ = encode_joint_command([-math.pi, math.pi, 0, 0, 0, 0])
    assert struct.unpack(">ii", f12.data) == (-180000, 180000)


@given(joint_vectors)
def test_round_trip_within_half_a_millidegree(q):
    frames = encode_joint_command(q)
    back = [a for f in frames for a in decode_frame(*f).angles]
    assert np.max(np.abs(np.subtract(back, q))) <= HALF_MDEG_RAD * (1 + 1e-9)
    fb = [a for f in encode_joint_feedback(q) for a in decode_frame(*f).angles]
    assert fb == back


@given(st.lists(int32s, min_size=6, max_size=6))
def test_every_int32_survives_decode_then_encode(mdeg):
    frames = [Frame(i, struct.pack(">ii", mdeg[2 * k], mdeg[2 * k + 1]))
              for k, i in enumerate(P.JOINT_FB_IDS)]
    q = [a for f in frames for a in decode_frame(*f).angles]
    assert encode_joint_feedback(q) == tuple(frames)


def test_decoders_return_expected_types_and_indices():
    for k, f in enumerate(encode_joint_feedback([0.1, 0.2, 0.3, 0.4, 0.5, 0.6])):
        d = decode_frame(*f)
        assert isinstance(d, C.JointFeedback) and d.index == k
        assert d.angles == pytest.approx((0.1 + 0.2 * k, 0.2 + 0.2 * k), abs=HALF_MDEG_RAD)
    for k, f in enumerate(encode_joint_command([0.1, 0.2, 0.3, 0.4, 0.5, 0.6])):
        d = decode_frame(*f)
        assert isinstance(d, C.JointCommand) and d.index == k


# ---------------------------------------------------------------------------------------------
# Encoder input validation: no NaN, no wrapping, all-or-nothing (fault cases 42, 51)
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("pos", range(6))
def test_non_finite_joint_rejected(bad, pos):
    q = [0.1] * 6
    q[pos] = bad
    assert reason_of(encode_joint_command, q) == "non_finite"
    assert reason_of(encode_joint_feedback, np.array(q)) == "non_finite"


@pytest.mark.parametrize("pos", range(6))
def test_out_of_int32_rejected_never_wrapped(pos):
    limit = P.INT32_MAX * P.RAD_PER_MDEG
    q = [0.0] * 6
    q[pos] = limit * 1.001
    assert reason_of(encode_joint_command, q) == "range"
    q[pos] = -limit * 1.001
    assert reason_of(encode_joint_command, q) == "range"
    q[pos] = 1e300
    assert reason_of(encode_joint_command, q) == "range"
    q[pos] = -1.7976931348623157e308  # overflows to -inf once scaled: still 'range'
    assert reason_of(encode_joint_command, q) == "range"
    # The largest representable values go through with their sign intact.
    q[pos] = (P.INT32_MAX - 1) * P.RAD_PER_MDEG
    frames = encode_joint_command(q)
    raw = [v for f in frames for v in struct.unpack(">ii", f.data)]
    assert raw[pos] == P.INT32_MAX - 1


@given(st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), min_size=6, max_size=6))
def test_joint_encoder_is_all_or_nothing_and_never_wraps(q):
    try:
        frames = encode_joint_command(q)
    except CodecError as e:
        assert e.reason in ("non_finite", "range")
        assert any(not math.isfinite(v) or not math.isfinite(v * P.MDEG_PER_RAD)
                   or abs(round(v * P.MDEG_PER_RAD)) > P.INT32_MAX - 1 for v in q)
        return
    assert len(frames) == 3 and [f.arbitration_id for f in frames] == list(P.JOINT_CTRL_IDS)
    raw = [v for f in frames for v in struct.unpack(">ii", f.data)]
    assert raw == [round(v * P.MDEG_PER_RAD) for v in q]  # includes the sign: no wrap


@pytest.mark.parametrize("q, reason", [
    ([0.0] * 5, "shape"), ([0.0] * 7, "shape"), (np.zeros((1, 6)), "shape"),
    (["0.1"] + [0.0] * 5, "type"), ([True] + [0.0] * 5, "type"), ([None] * 6, "type"), (3.0, "type"),
])
def test_joint_encoder_rejects_bad_shapes_and_types(q, reason):
    assert reason_of(encode_joint_command, q) == reason


def test_joint_encoder_accepts_numpy():
    q = np.array([0.5, -0.1, -0.2, 0.3, 0.4, -0.5], dtype=np.float32)
    assert encode_joint_command(q) == encode_joint_command([float(v) for v in q])


def test_gripper_clamps_without_abs():
    def stroke(frame):
        return struct.unpack(">i", frame.data[:4])[0]

    assert stroke(encode_gripper(-0.01)) == 0  # not 10000 (piper_ros sends abs())
    assert stroke(encode_gripper(0.08)) == 70000  # vendor demo sends 0.08 > SDK's 0.07
    assert stroke(encode_gripper(0.07)) == 70000
    assert stroke(encode_gripper(0.0123456)) == 12346
    effort = lambda f: struct.unpack(">H", f.data[4:6])[0]  # noqa: E731
    assert effort(encode_gripper(0.02, -1.0)) == 0
    assert effort(encode_gripper(0.02, 10.0)) == 5000
    assert effort(encode_gripper(0.02, 2.5)) == 2500


def test_gripper_rejects_nan_and_bad_codes():
    assert reason_of(encode_gripper, math.nan) == "non_finite"
    assert reason_of(encode_gripper, 0.02, math.inf) == "non_finite"
    assert reason_of(encode_gripper, 0.02, 1.0, 4) == "range"
    assert reason_of(encode_gripper, 0.02, 1.0, 1.0) == "type"
    assert reason_of(encode_gripper, "0.02") == "type"
    f = encode_gripper(0.0, 1.0, GripperCode.ENABLE_CLEAR_ERROR, set_zero=True)
    assert f.data[6:] == bytes([0x03, 0xAE])


def test_motion_ctrl_2_clamps_speed_and_checks_codes():
    assert encode_motion_ctrl_2(speed_percent=150).data[2] == 100
    assert encode_motion_ctrl_2(speed_percent=-5).data[2] == 0
    assert encode_motion_ctrl_2(speed_percent=29.6).data[2] == 30
    assert reason_of(encode_motion_ctrl_2, speed_percent=math.nan) == "non_finite"
    assert reason_of(encode_motion_ctrl_2, P.CtrlMode.TEACH) == "range"  # feedback-only mode
    assert reason_of(encode_motion_ctrl_2, move_mode=6) == "range"
    assert reason_of(encode_motion_ctrl_2, mit_mode=0x01) == "range"
    assert reason_of(encode_motion_ctrl_2, installation=4) == "range"
    assert encode_motion_ctrl_2(mit_mode=P.MitMode.MIT, installation=P.Installation.SIDE_LEFT,
                                residence_time=255).data.hex() == "010164adff020000"


def test_motor_enable_checks_arguments():
    assert encode_motor_enable(True, 3).data[:2] == bytes([3, 2])
    assert encode_motor_enable(False, 0xFF).data[:2] == bytes([0xFF, 1])
    assert reason_of(encode_motor_enable, True, 0) == "range"
    assert reason_of(encode_motor_enable, True, 8) == "range"
    assert reason_of(encode_motor_enable, "no") == "type"


def test_feedback_encoders_raise_instead_of_wrapping():
    assert reason_of(encode_high_speed, 1, 40.0, 0.0, 0) == "range"  # > 32.767 rad/s
    assert reason_of(encode_high_speed, 1, 0.0, -40.0, 0) == "range"
    assert reason_of(encode_high_speed, 7, 0.0, 0.0, 0) == "range"
    assert reason_of(encode_high_speed, 1, math.nan, 0.0, 0) == "non_finite"
    assert reason_of(encode_low_speed, 1, -1.0, 30, 30, 0, 0) == "range"
    assert reason_of(encode_low_speed, 1, 24.0, 30, 200, 0, 0) == "range"  # int8 motor temp
    assert reason_of(encode_gripper_feedback, 0.02, 40.0, 0) == "range"  # int16 effort
    assert reason_of(encode_arm_status, err_code=1 << 16) == "range"
    assert reason_of(encode_arm_status, arm_status=256) == "range"
    assert reason_of(encode_gripper_feedback, 1e308, 0.0, 0) == "range"
    assert reason_of(encode_high_speed, 1, 0.0, 0.0, 1e308) == "range"


# ---------------------------------------------------------------------------------------------
# Decoder strictness (fault case 43): no short, RTR, error, extended or unknown frames
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("can_id", PIPER_FEEDBACK_IDS + [P.MOTION_CTRL_2, P.JOINT_CTRL_12])
def test_wrong_dlc_rejected(can_id):
    for n in range(8):
        assert reason_of(decode_frame, can_id, bytes([0xAF] * n)) == "dlc"
    assert reason_of(decode_frame, can_id, bytes(9)) == "dlc"
    assert reason_of(decode_frame, can_id, None) == "dlc"


def test_the_sdk_would_decode_a_short_frame_as_zeros_but_we_refuse(sdk):
    rx = can.Message(arbitration_id=0x2A5, data=bytes([0x00, 0x00, 0xAF, 0xC8]), is_extended_id=False)
    msg = sdk.PiperMessage()
    assert sdk.parser.DecodeMessage(rx, msg) is True
    assert (msg.arm_joint_feedback.joint_1, msg.arm_joint_feedback.joint_2) == (45000, 0)
    with pytest.raises(CodecError) as exc:
        decode_message(rx)
    assert exc.value.reason == "dlc"


@pytest.mark.parametrize("can_id", PIPER_FEEDBACK_IDS)
def test_rtr_error_and_extended_frames_rejected(can_id):
    data = bytes(8)
    assert reason_of(decode_frame, can_id, data, is_remote=True) == "remote_frame"
    assert reason_of(decode_frame, can_id, data, is_error=True) == "error_frame"
    assert reason_of(decode_frame, can_id, data, is_extended=True) == "extended_id"
    assert reason_of(decode_frame, can_id, b"", is_remote=True) == "remote_frame"
    # The same through python-can messages.
    msgs = {
        "remote_frame": can.Message(arbitration_id=can_id, is_remote_frame=True, dlc=8,
                                    is_extended_id=False),
        "error_frame": can.Message(arbitration_id=can_id, is_error_frame=True, data=data,
                                   is_extended_id=False),
        "extended_id": can.Message(arbitration_id=can_id, data=data, is_extended_id=True),
        "fd_frame": can.Message(arbitration_id=can_id, data=data, is_extended_id=False, is_fd=True),
        "dlc": can.Message(arbitration_id=can_id, data=data[:4], is_extended_id=False),
    }
    for reason, msg in msgs.items():
        assert reason_of(decode_message, msg) == reason, reason
    assert decode_message(can.Message(arbitration_id=can_id, data=data, is_extended_id=False)) \
        == decode_frame(can_id, data)


def test_dlc_field_disagreeing_with_data_rejected():
    msg = can.Message(arbitration_id=0x2A5, data=bytes(8), is_extended_id=False)
    msg.dlc = 4
    assert reason_of(decode_message, msg) == "dlc"


@pytest.mark.parametrize("can_id", [0x000, 0x123, 0x2A9, 0x250, 0x257, 0x260, 0x267, 0x476, 0x4AF])
def test_unknown_ids_rejected(can_id):
    assert reason_of(decode_frame, can_id, bytes(8)) == "unknown_id"


def test_ids_beyond_11_bits_rejected():
    assert reason_of(decode_frame, 0x800, bytes(8)) == "extended_id"
    assert reason_of(decode_frame, -1, bytes(8)) == "extended_id"
    assert reason_of(decode_frame, 0x2A5 | 0x1000, bytes(8), is_extended=True) == "extended_id"


def test_error_reasons_are_listed():
    assert issubclass(CodecError, ValueError)
    for r in ("dlc", "remote_frame", "error_frame", "unknown_id", "range", "non_finite"):
        assert r in C.CODEC_ERROR_REASONS
    e = CodecError("range")
    assert e.reason == "range" and str(e) == "range"


def test_to_message_and_back():
    for f in (*encode_joint_command([0.5, -0.1, 0, 0, 0, 0.2]), encode_gripper(0.03)):
        m = to_message(f)
        assert isinstance(m, can.Message)
        assert m.is_extended_id is False and m.dlc == 8 and bytes(m.data) == f.data
        assert m.arbitration_id == f.arbitration_id
        assert decode_message(m) == decode_frame(*f)
    assert reason_of(to_message, Frame(0x155, bytes(4))) == "dlc"


def test_codec_imports_neither_ros_nor_python_can():
    code = ("import sys, actionground_ros.piper\n"
            "print(','.join(sorted(m for m in sys.modules "
            "if m.split('.')[0] in ('rclpy', 'can', 'mujoco', 'pinocchio'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


# ---------------------------------------------------------------------------------------------
# Feedback round trips through our own encoders
# ---------------------------------------------------------------------------------------------


def test_arm_status_err_code_bits():
    err = int(P.ErrCode.J1_ANGLE_LIMIT | P.ErrCode.J6_ANGLE_LIMIT | P.ErrCode.J3_COMM_ERROR)
    f = encode_arm_status(P.CtrlMode.CAN, P.ArmStatusCode.COLLISION, P.MoveMode.MOVE_J,
                          0, 1, 5, err_code=err)
    assert f.data.hex() == "0107010001052104"  # B6 = high byte (angle limits), B7 = comm errors
    s = decode_frame(*f)
    assert isinstance(s, C.ArmStatus)
    assert (s.ctrl_mode, s.arm_status, s.mode_feed, s.motion_status, s.trajectory_index) == (1, 7, 1, 1, 5)
    assert s.angle_limit_joints == (1, 6) and s.comm_error_joints == (3,)
    assert s.err_code == err and not s.ok
    assert decode_frame(*encode_arm_status()).ok
    with pytest.raises(Exception):
        s.arm_status = 0  # frozen


def test_gripper_feedback_round_trip():
    g = decode_frame(*encode_gripper_feedback(0.0321, -0.5, int(P.GripperStatus.DRIVER_ENABLED)))
    assert g.stroke == pytest.approx(0.0321, abs=1e-9) and g.effort == pytest.approx(-0.5)
    assert g.enabled and g.status_bits == 0x40
    assert not decode_frame(*encode_gripper_feedback(0.01, 0.0, 0xBF)).enabled


def test_high_speed_effort_uses_the_sdk_factors():
    for motor in range(1, 7):
        h = decode_frame(*encode_high_speed(motor, -1.5, -2.0, 123456))
        assert isinstance(h, C.HighSpeedFeedback) and h.motor == motor
        assert h.speed == pytest.approx(-1.5) and h.current == pytest.approx(-2.0)
        k = 1.18125 if motor <= 3 else 0.95844
        assert h.effort == pytest.approx(-2.0 * k, rel=1e-12)
        assert h.position == 123456.0  # raw, unscaled (unit ambiguous in the vendor docs)


def test_low_speed_status_bits():
    bits = int(P.DriverStatus.ENABLED | P.DriverStatus.STALL)
    d = decode_frame(*encode_low_speed(4, 24.6, 35, -5, bits, 1.25))
    assert isinstance(d, C.LowSpeedFeedback) and d.motor == 4
    assert d.voltage == pytest.approx(24.6) and d.driver_temp == 35 and d.motor_temp == -5
    assert d.enabled and d.stall and not d.collision and d.bus_current == pytest.approx(1.25)
    assert d.faults == int(P.DriverStatus.STALL)
    c = decode_frame(*encode_low_speed(1, 24.0, 30, 30, int(P.DriverStatus.COLLISION), 0))
    assert c.collision and not c.enabled and not c.stall


def test_limit_replies_round_trip():
    a = decode_frame(*C.encode_angle_speed_limit_feedback(2, math.radians(180), math.radians(-10), 3.0))
    assert a.motor == 2 and a.max_angle == pytest.approx(math.pi) and a.max_speed == pytest.approx(3.0)
    assert a.min_angle == pytest.approx(math.radians(-10))
    b = decode_frame(*C.encode_acc_limit_feedback(5, 5.0))
    assert b.motor == 5 and b.max_acc == pytest.approx(5.0)
    assert hexf(C.encode_query_limits(3, P.QueryContent.MAX_ACC)) == "472 0302000000000000"


# ---------------------------------------------------------------------------------------------
# Cross-check with the vendor's code: piper_sdk C_PiperParserV2 (EncodeMessage/DecodeMessage)
# ---------------------------------------------------------------------------------------------


class _Sdk:
    def __init__(self):
        from piper_sdk.piper_msgs import msg_v2
        from piper_sdk.protocol.protocol_v2.piper_protocol_v2 import C_PiperParserV2

        self.m = msg_v2
        self.PiperMessage = msg_v2.PiperMessage
        self.T = msg_v2.ArmMsgType
        self.parser = C_PiperParserV2()

    def encode(self, type_, **fields) -> Frame:
        """The SDK's encoder: a PiperMessage of ``type_`` -> (id, bytes)."""
        msg = self.PiperMessage(type_=type_, **fields)
        tx = can.Message()
        assert self.parser.EncodeMessage(msg, tx) is True
        return Frame(tx.arbitration_id, bytes(tx.data))

    def decode(self, frame: Frame):
        """The SDK's parser: a frame -> PiperMessage (asserts the ID is known to it)."""
        msg = self.PiperMessage()
        rx = can.Message(arbitration_id=frame.arbitration_id, data=frame.data, is_extended_id=False)
        assert self.parser.DecodeMessage(rx, msg) is True
        return msg

    def pack(self, *fields) -> bytes:
        """Build a payload with the SDK's own packers: ('i32'|'i16'|'u16'|'i8'|'u8', value)."""
        conv = {"i32": lambda v: self.parser.ConvertToList_32bit(v),
                "i16": lambda v: self.parser.ConvertToList_16bit(v),
                "u16": lambda v: self.parser.ConvertToList_16bit(v, False),
                "i8": lambda v: self.parser.ConvertToList_8bit(v),
                "u8": lambda v: self.parser.ConvertToList_8bit(v, False)}
        out = []
        for kind, value in fields:
            out += conv[kind](value)
        return bytes(out + [0] * (8 - len(out)))


@pytest.fixture(scope="module")
def sdk():
    pytest.importorskip("piper_sdk")
    return _Sdk()


def test_ids_and_enums_match_the_sdk(sdk):
    ids = sdk.m.CanIDPiper
    assert P.MOTION_CTRL_1 == ids.ARM_MOTION_CTRL_1.value and P.MOTION_CTRL_2 == ids.ARM_MOTION_CTRL_2.value
    assert P.JOINT_CTRL_IDS == (ids.ARM_JOINT_CTRL_12.value, ids.ARM_JOINT_CTRL_34.value,
                                ids.ARM_JOINT_CTRL_56.value)
    assert P.GRIPPER_CTRL == ids.ARM_GRIPPER_CTRL.value
    assert P.MOTOR_ENABLE == ids.ARM_MOTOR_ENABLE_DISABLE_CONFIG.value
    assert P.QUERY_LIMITS == ids.ARM_SEARCH_MOTOR_MAX_SPD_ACC_LIMIT.value
    assert P.SET_ANGLE_SPEED_LIMIT == ids.ARM_MOTOR_ANGLE_LIMIT_MAX_SPD_SET.value
    assert P.JOINT_CONFIG == ids.ARM_JOINT_CONFIG.value
    assert P.ARM_STATUS == ids.ARM_STATUS_FEEDBACK.value and P.GRIPPER_FB == ids.ARM_GRIPPER_FEEDBACK.value
    assert P.JOINT_FB_IDS == (ids.ARM_JOINT_FEEDBACK_12.value, ids.ARM_JOINT_FEEDBACK_34.value,
                              ids.ARM_JOINT_FEEDBACK_56.value)
    assert P.HIGH_SPEED_FB == tuple(getattr(ids, f"ARM_INFO_HIGH_SPD_FEEDBACK_{i}").value for i in range(1, 7))
    assert P.LOW_SPEED_FB == tuple(getattr(ids, f"ARM_INFO_LOW_SPD_FEEDBACK_{i}").value for i in range(1, 7))
    assert P.LIMITS_ANGLE_SPEED_FB == ids.ARM_FEEDBACK_CURRENT_MOTOR_ANGLE_LIMIT_MAX_SPD.value
    assert P.LIMITS_ACC_FB == ids.ARM_FEEDBACK_CURRENT_MOTOR_MAX_ACC_LIMIT.value
    E = sdk.m.ArmMsgFeedbackStatusEnum
    for ours, theirs in [(P.CtrlMode, E.CtrlMode), (P.ArmStatusCode, E.ArmStatus),
                         (P.MoveMode, E.ModeFeed), (P.TeachStatus, E.TeachingState),
                         (P.MotionStatus, E.MotionStatus)]:
        assert sorted(int(v) for v in ours) == sorted(int(v) for v in theirs if v.name != "UNKNOWN")


# --- our command encoders == the SDK's encoder, byte for byte; the SDK parses them back ---


@given(st.lists(int32s, min_size=6, max_size=6))
def test_joint_command_matches_sdk_encoder(sdk, mdeg):
    ours = encode_joint_command([v * P.RAD_PER_MDEG for v in mdeg])
    ctrl = sdk.m.ArmMsgJointCtrl(*mdeg)
    theirs = tuple(sdk.encode(t, arm_joint_ctrl=ctrl) for t in
                   (sdk.T.PiperMsgJointCtrl_12, sdk.T.PiperMsgJointCtrl_34, sdk.T.PiperMsgJointCtrl_56))
    assert ours == theirs
    j = [getattr(sdk.decode(f).arm_joint_ctrl, f"joint_{2 * k + 1 + i}")
         for k, f in enumerate(ours) for i in range(2)]
    assert j == mdeg
    # ... and our decoder reads the SDK's frames (the simulated arm receives them).
    assert [a for f in theirs for a in decode_frame(*f).angles] == pytest.approx(
        [v * P.RAD_PER_MDEG for v in mdeg], rel=1e-15, abs=0)


@given(stroke=st.integers(0, 70000), effort=st.integers(0, 5000), code=st.sampled_from(list(GripperCode)),
       zero=st.booleans())
def test_gripper_matches_sdk_encoder(sdk, stroke, effort, code, zero):
    ours = encode_gripper(stroke * 1e-6, effort * 1e-3, code, zero)
    theirs = sdk.encode(sdk.T.PiperMsgGripperCtrl, arm_gripper_ctrl=sdk.m.ArmMsgGripperCtrl(
        stroke, effort, int(code), 0xAE if zero else 0x00))
    assert ours == theirs
    g = sdk.decode(ours).arm_gripper_ctrl
    assert (g.grippers_angle, g.grippers_effort, g.status_code, g.set_zero) == \
        (stroke, effort, code, 0xAE if zero else 0)
    d = decode_frame(*theirs)
    assert isinstance(d, C.GripperCommand) and d.code == code and d.set_zero is zero
    assert d.stroke == pytest.approx(stroke * 1e-6) and d.effort == pytest.approx(effort * 1e-3)


@given(ctrl=st.sampled_from(sorted(P.CTRL_MODES_COMMANDABLE)), move=st.sampled_from(list(P.MoveMode)),
       speed=st.integers(0, 100), mit=st.sampled_from(list(P.MitMode)),
       inst=st.sampled_from(list(P.Installation)), res=st.integers(0, 255))
def test_motion_ctrl_2_matches_sdk_encoder(sdk, ctrl, move, speed, mit, inst, res):
    ours = encode_motion_ctrl_2(ctrl, move, speed, mit, inst, res)
    theirs = sdk.encode(sdk.T.PiperMsgMotionCtrl_2, arm_motion_ctrl_2=sdk.m.ArmMsgMotionCtrl_2(
        int(ctrl), int(move), speed, int(mit), res, int(inst)))
    assert ours == theirs
    m = sdk.decode(ours).arm_motion_ctrl_2
    assert (m.ctrl_mode, m.move_mode, m.move_spd_rate_ctrl, m.mit_mode, m.residence_time) == \
        (ctrl, move, speed, mit, res)
    d = decode_frame(*theirs)
    assert (d.ctrl_mode, d.move_mode, d.speed_percent, d.mit_mode, d.residence_time,
            d.installation) == (ctrl, move, speed, mit, res, inst)


def test_estop_resume_enable_match_sdk_encoder(sdk):
    mc1 = lambda stop: sdk.encode(  # noqa: E731
        sdk.T.PiperMsgMotionCtrl_1, arm_motion_ctrl_1=sdk.m.ArmMsgMotionCtrl_1(stop, 0, 0))
    assert encode_emergency_stop() == mc1(0x01)  # SDK EmergencyStop(0x01)
    assert encode_resume() == mc1(0x02)  # SDK ResetPiper()
    for motor in (1, 2, 3, 4, 5, 6, 7, 0xFF):
        for enable, flag in ((True, 0x02), (False, 0x01)):
            theirs = sdk.encode(sdk.T.PiperMsgMotorEnableDisableConfig,
                                arm_motor_enable=sdk.m.ArmMsgMotorEnableDisableConfig(motor, flag))
            assert encode_motor_enable(enable, motor) == theirs
            d = decode_frame(*theirs)
            assert (d.motor, d.flag, d.enable) == (motor, flag, enable)
    for motor in range(1, 7):
        for content in (1, 2):
            theirs = sdk.encode(sdk.T.PiperMsgSearchMotorMaxAngleSpdAccLimit,
                                arm_search_motor_max_angle_spd_acc_limit=
                                sdk.m.ArmMsgSearchMotorMaxAngleSpdAccLimit(motor, content))
            assert C.encode_query_limits(motor, content) == theirs
    d = decode_frame(*mc1(0x01))
    assert isinstance(d, C.MotionCtrl1) and d.emergency_stop == P.EmergencyStop.QUICK_STOP


# --- feedback: our encoders -> the SDK's parser; the SDK's packers and arbitrary payloads -> ours ---


@given(joint_vectors)
def test_joint_feedback_decoded_by_sdk(sdk, q):
    frames = encode_joint_feedback(q)
    sdk_mdeg = [getattr(sdk.decode(f).arm_joint_feedback, f"joint_{2 * k + 1 + i}")
                for k, f in enumerate(frames) for i in range(2)]
    assert sdk_mdeg == [round(v * 180_000 / math.pi) for v in q]


def _sdk_status_value(v, enum):
    return v if v in {int(e) for e in enum} else 255  # the SDK maps unknown codes to UNKNOWN


def _check_against_sdk(sdk, frame: Frame):
    """Our decode of ``frame`` equals the SDK's parse of the same bytes (in SI units)."""
    ours = decode_frame(*frame)
    msg = sdk.decode(frame)
    cid = frame.arbitration_id
    E = sdk.m.ArmMsgFeedbackStatusEnum
    if cid == P.ARM_STATUS:
        s = msg.arm_status_msgs
        assert int(s.ctrl_mode) == _sdk_status_value(ours.ctrl_mode, E.CtrlMode)
        assert int(s.arm_status) == _sdk_status_value(ours.arm_status, E.ArmStatus)
        assert int(s.mode_feed) == _sdk_status_value(ours.mode_feed, E.ModeFeed)
        assert int(s.teach_status) == _sdk_status_value(ours.teach_status, E.TeachingState)
        assert int(s.motion_status) == _sdk_status_value(ours.motion_status, E.MotionStatus)
        assert s.trajectory_num == ours.trajectory_index and s.err_code == ours.err_code
        es = s.err_status
        assert tuple(j for j in range(1, 7) if getattr(es, f"joint_{j}_angle_limit")) == ours.angle_limit_joints
        assert tuple(j for j in range(1, 7) if getattr(es, f"communication_status_joint_{j}")) \
            == ours.comm_error_joints
    elif cid in P.JOINT_FB_IDS:
        k = P.JOINT_FB_IDS.index(cid)
        j = msg.arm_joint_feedback
        raw = (getattr(j, f"joint_{2 * k + 1}"), getattr(j, f"joint_{2 * k + 2}"))
        assert ours.index == k
        assert ours.angles == pytest.approx(tuple(math.radians(v / 1000) for v in raw), rel=1e-14, abs=0)
    elif cid in P.END_POSE_FB_IDS:
        e = msg.arm_end_pose
        k = P.END_POSE_FB_IDS.index(cid)
        names = [("X_axis", "Y_axis"), ("Z_axis", "RX_axis"), ("RY_axis", "RZ_axis")][k]
        scale = [(1e-6, 1e-6), (1e-6, math.pi / 180_000), (math.pi / 180_000,) * 2][k]
        assert ours.values == pytest.approx(tuple(getattr(e, n) * s for n, s in zip(names, scale)),
                                            rel=1e-14, abs=0)
    elif cid == P.GRIPPER_FB:
        g = msg.gripper_feedback
        assert ours.stroke == pytest.approx(g.grippers_angle * 1e-6, rel=1e-14, abs=0)
        assert ours.effort == pytest.approx(g.grippers_effort * 1e-3, rel=1e-14, abs=0)
        assert ours.status_bits == g.status_code and ours.enabled == g.foc_status.driver_enable_status
    elif cid in P.HIGH_SPEED_FB:
        h = getattr(msg, f"arm_high_spd_feedback_{cid - 0x250}")
        assert ours.motor == cid - 0x250
        assert ours.speed == pytest.approx(h.motor_speed * 1e-3, rel=1e-14, abs=0)
        assert ours.current == pytest.approx(h.current * 1e-3, rel=1e-14, abs=0)
        assert ours.position == h.pos
        assert ours.effort == pytest.approx(h.cal_effort() * 1e-3, rel=1e-12, abs=0)
    elif cid in P.LOW_SPEED_FB:
        lo = getattr(msg, f"arm_low_spd_feedback_{cid - 0x260}")
        fs = lo.foc_status
        assert ours.motor == cid - 0x260
        assert ours.voltage == pytest.approx(lo.vol * 0.1, rel=1e-14, abs=0)
        assert (ours.driver_temp, ours.motor_temp, ours.status_bits) == (lo.foc_temp, lo.motor_temp,
                                                                        lo.foc_status_code)
        assert (ours.enabled, ours.collision, ours.stall) == (fs.driver_enable_status, fs.collision_status,
                                                            fs.stall_status)
        assert ours.bus_current == pytest.approx(lo.bus_current * 1e-3, rel=1e-14, abs=0)
    elif cid == P.LIMITS_ANGLE_SPEED_FB:
        a = msg.arm_feedback_current_motor_angle_limit_max_spd
        assert ours.motor == a.motor_num
        assert ours.max_angle == pytest.approx(math.radians(a.max_angle_limit * 0.1), rel=1e-14, abs=0)
        assert ours.min_angle == pytest.approx(math.radians(a.min_angle_limit * 0.1), rel=1e-14, abs=0)
        assert ours.max_speed == pytest.approx(a.max_joint_spd * 1e-3, rel=1e-14, abs=0)
    elif cid == P.LIMITS_ACC_FB:
        a = msg.arm_feedback_current_motor_max_acc_limit
        assert (ours.motor, ours.max_acc) == (a.joint_motor_num, pytest.approx(a.max_joint_acc * 0.01))
    else:  # pragma: no cover
        raise AssertionError(hex(cid))


@pytest.mark.parametrize("can_id", PIPER_FEEDBACK_IDS)
@settings(max_examples=60)
@given(data=payloads)
def test_any_feedback_payload_decodes_like_the_sdk(sdk, can_id, data):
    _check_against_sdk(sdk, Frame(can_id, data))


@given(st.integers(0, 0x0F), st.integers(0, 7), st.integers(0, 5), st.integers(0, (1 << 16) - 1) | st.just(0x3F3F))
def test_our_arm_status_frames_parse_in_the_sdk(sdk, status, ctrl, mode, err):
    f = encode_arm_status(ctrl, status, mode, 0, 0, 0, err_code=err)
    _check_against_sdk(sdk, f)
    s = sdk.decode(f).arm_status_msgs
    assert (s.arm_status, s.ctrl_mode, s.mode_feed, s.err_code) == (status, ctrl, mode, err)


@given(stroke=st.integers(-100000, 150000), effort=st.integers(-32768, 32767), bits=st.integers(0, 255))
def test_gripper_feedback_vs_sdk(sdk, stroke, effort, bits):
    ours = encode_gripper_feedback(stroke * 1e-6, effort * 1e-3, bits)
    g = sdk.decode(ours).gripper_feedback
    assert (g.grippers_angle, g.grippers_effort, g.status_code) == (stroke, effort, bits)
    packed = Frame(P.GRIPPER_FB, sdk.pack(("i32", stroke), ("i16", effort), ("u8", bits)))
    assert packed == ours
    _check_against_sdk(sdk, packed)


@given(motor=st.integers(1, 6), speed=st.integers(-32768, 32767), current=st.integers(-32768, 32767),
       pos=int32s)
def test_high_speed_vs_sdk(sdk, motor, speed, current, pos):
    ours = encode_high_speed(motor, speed * 1e-3, current * 1e-3, pos)
    h = getattr(sdk.decode(ours), f"arm_high_spd_feedback_{motor}")
    assert (h.motor_speed, h.current, h.pos) == (speed, current, pos)
    packed = Frame(0x250 + motor, sdk.pack(("i16", speed), ("i16", current), ("i32", pos)))
    assert packed == ours
    _check_against_sdk(sdk, packed)


@given(motor=st.integers(1, 6), vol=st.integers(0, 65535), dtemp=st.integers(-32768, 32767),
       mtemp=st.integers(-128, 127), bits=st.integers(0, 255), bus=st.integers(0, 65535))
def test_low_speed_vs_sdk(sdk, motor, vol, dtemp, mtemp, bits, bus):
    ours = encode_low_speed(motor, vol * 0.1, dtemp, mtemp, bits, bus * 1e-3)
    lo = getattr(sdk.decode(ours), f"arm_low_spd_feedback_{motor}")
    assert (lo.vol, lo.foc_temp, lo.motor_temp, lo.foc_status_code, lo.bus_current) == \
        (vol, dtemp, mtemp, bits, bus)
    packed = Frame(0x260 + motor, sdk.pack(("u16", vol), ("i16", dtemp), ("i8", mtemp), ("u8", bits),
                                           ("u16", bus)))
    assert packed == ours
    _check_against_sdk(sdk, packed)


@given(motor=st.integers(1, 6), amax=st.integers(-32768, 32767), amin=st.integers(-32768, 32767),
       vmax=st.integers(0, 65535), acc=st.integers(0, 65535))
def test_limit_replies_vs_sdk(sdk, motor, amax, amin, vmax, acc):
    per = math.pi / 1800
    ours = C.encode_angle_speed_limit_feedback(motor, amax * per, amin * per, vmax * 1e-3)
    a = sdk.decode(ours).arm_feedback_current_motor_angle_limit_max_spd
    assert (a.motor_num, a.max_angle_limit, a.min_angle_limit, a.max_joint_spd) == (motor, amax, amin, vmax)
    _check_against_sdk(sdk, ours)
    ours = C.encode_acc_limit_feedback(motor, acc * 0.01)
    b = sdk.decode(ours).arm_feedback_current_motor_max_acc_limit
    assert (b.joint_motor_num, b.max_joint_acc) == (motor, acc)
    _check_against_sdk(sdk, ours)


@given(xyz=st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3),
       rpy=st.lists(st.floats(-math.pi, math.pi), min_size=3, max_size=3))
def test_end_pose_vs_sdk(sdk, xyz, rpy):
    for f in C.encode_end_pose_feedback(xyz, rpy):
        _check_against_sdk(sdk, f)
    back = [v for f in C.encode_end_pose_feedback(xyz, rpy) for v in decode_frame(*f).values]
    assert back[0:2] + [back[2]] == pytest.approx(xyz, abs=0.6e-6)
    assert [back[3]] + back[4:] == pytest.approx(rpy, abs=HALF_MDEG_RAD * 1.01)
