"""Fuzzing the Piper CAN codec (issue 9): any frame, any flags, any encoder argument.

Decoding: random arbitration IDs (every Piper feedback and command ID, their neighbours, any
11-bit ID, extended and negative IDs, IDs that are not integers), data of any length, any DLC
field, the error / RTR / FD / extended flags, as ``decode_frame`` arguments and as real
``can.Message`` objects. The oracle is the order of checks :func:`decode_frame` and
:func:`decode_message` document; a frame that decodes had clean flags, a standard decodable ID
and exactly 8 data bytes, and gives finite SI values that re-encode to the same bytes.

Encoding: every field through its encoder and back (``decode(encode(x))``) within half its
resolution for values that fit; values that do not fit raise ``CodecError('range')`` and are
never wrapped, and never come back with the other sign (fault cases 51 and 52 of
``docs/fault_cases.md``); the three clamped command fields (gripper stroke and
effort, speed percent) clamp as ``codec.py`` documents, negative to 0 (no ``abs()``). Every
encoder, given arguments of any type (huge ints, Fractions, NaN, numpy arrays, strings, None),
returns well-formed frames or raises ``CodecError``, nothing else.

Budget: see ``fuzzing.py`` (``AG_FUZZ_EXAMPLES`` for a long run). Regression corpus: the
``@example`` entries (each one an input that once failed).
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import numbers
import struct
import sys
from decimal import Decimal
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import event, example, given, strategies as st

from actionground_ros.piper import codec as C
from actionground_ros.piper import protocol as P
from actionground_ros.piper.codec import CodecError, Frame, decode_frame, decode_message
from fuzzing import fuzz, weighted

can = pytest.importorskip("can")

INT8, INT16, INT32 = (P.INT8_MIN, P.INT8_MAX), (P.INT16_MIN, P.INT16_MAX), (P.INT32_MIN, P.INT32_MAX)
UINT16 = (0, P.UINT16_MAX)

#: What each decodable ID decodes to.
DECODED_TYPE = {
    P.ARM_STATUS: C.ArmStatus, P.GRIPPER_FB: C.GripperFeedback, P.LIMITS_ANGLE_SPEED_FB: C.AngleSpeedLimitFeedback,
    P.LIMITS_ACC_FB: C.AccLimitFeedback, P.MOTION_CTRL_1: C.MotionCtrl1, P.MOTION_CTRL_2: C.MotionCtrl2,
    P.GRIPPER_CTRL: C.GripperCommand, P.MOTOR_ENABLE: C.MotorEnable, P.QUERY_LIMITS: C.QueryLimits,
    **{i: C.JointFeedback for i in P.JOINT_FB_IDS}, **{i: C.JointCommand for i in P.JOINT_CTRL_IDS},
    **{i: C.EndPoseFeedback for i in P.END_POSE_FB_IDS}, **{i: C.HighSpeedFeedback for i in P.HIGH_SPEED_FB},
    **{i: C.LowSpeedFeedback for i in P.LOW_SPEED_FB},
}
#: Protocol IDs the codec does not decode, and the neighbours of the ranges it does.
UNDECODED = [P.CARTESIAN_CTRL_1, P.CARTESIAN_CTRL_2, P.CARTESIAN_CTRL_3, P.MOVE_C_INDEX, *P.MIT_CTRL,
             P.MASTER_SLAVE_CONFIG, P.SET_ANGLE_SPEED_LIMIT, P.JOINT_CONFIG, P.COLLISION_LEVEL_CONFIG,
             P.SET_INSTRUCTION_RESPONSE, P.END_VEL_ACC_FB, P.COLLISION_LEVEL_FB, P.FIRMWARE_VERSION,
             0x250, 0x257, 0x260, 0x267, 0x2A0, 0x2A9, 0x14F, 0x000]
#: Reserved (unused) data bytes per ID: decoding ignores them, re-encoding writes zeros.
RESERVED = {P.GRIPPER_FB: [7], P.LIMITS_ANGLE_SPEED_FB: [7], P.LIMITS_ACC_FB: [3, 4, 5, 6, 7],
            P.MOTION_CTRL_1: [4, 5, 6, 7], P.MOTION_CTRL_2: [6, 7], P.MOTOR_ENABLE: list(range(2, 8)),
            P.QUERY_LIMITS: list(range(2, 8))}

# ------------------------------------------------------------------ strategies
decodable_ids = st.sampled_from(sorted(C.DECODABLE_IDS))
can_ids = weighted((12, decodable_ids), (2, st.sampled_from(UNDECODED)), (2, st.integers(0, P.MAX_STANDARD_ID)),
                   (1, st.integers(P.MAX_STANDARD_ID + 1, (1 << 29) - 1)),
                   (1, st.sampled_from([P.MAX_STANDARD_ID, P.MAX_STANDARD_ID + 1, (1 << 29) - 1, 1 << 29, 1 << 32,
                                        -1, -P.ARM_STATUS])),
                   (1, st.integers(-(1 << 31), -1)))
#: Payload bytes biased to the edges of the signed/unsigned fields (0x00, 0x7F, 0x80, 0xFF).
edge_bytes = st.lists(st.sampled_from([0x00, 0x01, 0x7F, 0x80, 0xFE, 0xFF]), min_size=8, max_size=8).map(bytes)
payloads8 = st.one_of(st.binary(min_size=8, max_size=8), edge_bytes)
payloads = weighted((6, payloads8), (2, st.binary(max_size=16)), (1, st.binary(min_size=9, max_size=64)))
NASTY_FLOATS = [math.nan, math.inf, -math.inf, sys.float_info.max, -sys.float_info.max, 5e-324, -5e-324, -0.0]
any_float = st.one_of(st.floats(), st.sampled_from(NASTY_FLOATS))
huge_ints = st.one_of(st.integers(1 << 63, 1 << 1100), st.integers(-(1 << 1100), -(1 << 63)))
#: Values of any type an encoder could be handed by mistake.
anything = st.one_of(
    any_float, st.floats(-10, 10), st.integers(), huge_ints, st.booleans(), st.none(), st.text(max_size=4),
    st.binary(max_size=8), st.just(Fraction(1, 3)), st.just(Fraction(10 ** 400)), st.just(Decimal("0.1")),
    st.just(1 + 2j), st.just(object()), st.just(np.float32(0.5)), st.just(np.int64(3)), st.just(np.float64(math.nan)),
    st.just(np.array(2)), st.just(np.array([1.0, 2.0])), st.just(np.zeros((2, 3))),
    st.lists(st.floats(-1, 1), min_size=3, max_size=3), st.lists(st.floats(-1, 1), min_size=6, max_size=6),
    st.sampled_from(list(P.GripperCode) + list(P.CtrlMode) + list(P.MoveMode)))


#: Frame flags: none most of the time (so that the deeper checks get reached), else any set.
flag_sets = weighted((3, st.just(frozenset())), (2, st.sets(st.sampled_from(["extended", "remote", "error", "fd"]),
                                                          min_size=1).map(frozenset)))


def reason_of(fn, *args, **kwargs):
    """(result, None) or (None, reason); any exception but CodecError fails the test."""
    try:
        out = fn(*args, **kwargs)
    except CodecError as exc:
        assert exc.reason in C.CODEC_ERROR_REASONS, exc.reason
        assert str(exc)
        event(f"{getattr(fn, '__name__', fn)}: {exc.reason}")
        return None, exc.reason
    event(f"{getattr(fn, '__name__', fn)}: ok")
    return out, None


# ------------------------------------------------------------------ decoding
def expected_decode_reason(can_id, data, remote=False, error=False, extended=False, fd=False, dlc=None):
    """The first check that fails, in the documented order (None: the frame decodes)."""
    if error:
        return "error_frame"
    if remote:
        return "remote_frame"
    if fd:
        return "fd_frame"
    if not isinstance(can_id, int):
        return "type"
    if extended or not 0 <= can_id <= P.MAX_STANDARD_ID:
        return "extended_id"
    if can_id not in C.DECODABLE_IDS:
        return "unknown_id"
    if data is None or (dlc is not None and dlc != len(data)) or len(data) != 8:
        return "dlc"
    return None


def canonical(can_id: int, data: bytes) -> bytes:
    out = bytearray(data)
    for i in RESERVED.get(can_id, ()):
        out[i] = 0
    return bytes(out)


def reencode(d) -> Frame | None:
    """The frame our encoders make of a decoded value (None: no encoder makes this frame)."""
    if isinstance(d, (C.JointFeedback, C.JointCommand)):
        q = [0.0] * 6
        q[2 * d.index], q[2 * d.index + 1] = d.angles
        enc = C.encode_joint_feedback if isinstance(d, C.JointFeedback) else C.encode_joint_command
        return enc(q)[d.index]
    if isinstance(d, C.EndPoseFeedback):
        v = [0.0] * 6
        v[2 * d.index], v[2 * d.index + 1] = d.values
        return C.encode_end_pose_feedback(v[:3], v[3:])[d.index]
    if isinstance(d, C.ArmStatus):
        return C.encode_arm_status(d.ctrl_mode, d.arm_status, d.mode_feed, d.teach_status, d.motion_status,
                                   d.trajectory_index, d.err_code)
    if isinstance(d, C.GripperFeedback):
        return C.encode_gripper_feedback(d.stroke, d.effort, d.status_bits)
    if isinstance(d, C.HighSpeedFeedback):
        return C.encode_high_speed(d.motor, d.speed, d.current, d.position)
    if isinstance(d, C.LowSpeedFeedback):
        return C.encode_low_speed(d.motor, d.voltage, d.driver_temp, d.motor_temp, d.status_bits, d.bus_current)
    if isinstance(d, C.AngleSpeedLimitFeedback):
        return C.encode_angle_speed_limit_feedback(d.motor, d.max_angle, d.min_angle, d.max_speed)
    if isinstance(d, C.AccLimitFeedback):
        return C.encode_acc_limit_feedback(d.motor, d.max_acc)
    if isinstance(d, C.GripperCommand):
        return C.encode_gripper(d.stroke, d.effort, d.code, d.set_zero)
    if isinstance(d, C.MotionCtrl2):
        return C.encode_motion_ctrl_2(d.ctrl_mode, d.move_mode, d.speed_percent, d.mit_mode, d.installation,
                                      d.residence_time)
    if isinstance(d, C.MotorEnable):
        return C.encode_motor_enable(d.enable, d.motor) if d.flag in (1, 2) else None
    if isinstance(d, C.QueryLimits):
        return C.encode_query_limits(d.motor, d.content)
    if isinstance(d, C.MotionCtrl1):
        stops = {(1, 0, 0, 0): C.encode_emergency_stop, (2, 0, 0, 0): C.encode_resume}
        f = stops.get((d.emergency_stop, d.track_ctrl, d.drag_teach_ctrl, d.trajectory_index))
        return f() if f else None
    raise AssertionError(f"no re-encoder for {type(d).__name__}")


#: Decoded types whose every field is unrestricted: re-encoding must always succeed.
ALWAYS_REENCODABLE = (C.JointFeedback, C.JointCommand, C.EndPoseFeedback, C.ArmStatus, C.GripperFeedback,
                      C.HighSpeedFeedback, C.LowSpeedFeedback)


def check_decoded(can_id: int, data: bytes, d) -> None:
    """A decoded frame is of the ID's type, finite, in range, and re-encodes to its bytes."""
    assert type(d) is DECODED_TYPE[can_id], (hex(can_id), d)
    for f in dataclasses.fields(d):
        v = getattr(d, f.name)
        for x in (v if isinstance(v, tuple) else (v,)):
            assert isinstance(x, (int, float)), (f.name, x)
            if isinstance(x, float):
                assert math.isfinite(x), (f.name, x)
    if hasattr(d, "index"):
        ids = {C.JointFeedback: P.JOINT_FB_IDS, C.JointCommand: P.JOINT_CTRL_IDS,
               C.EndPoseFeedback: P.END_POSE_FB_IDS}[type(d)]
        assert ids[d.index] == can_id
    if isinstance(d, (C.HighSpeedFeedback, C.LowSpeedFeedback)):
        assert 1 <= d.motor <= 6 and (P.HIGH_SPEED_FB if isinstance(d, C.HighSpeedFeedback)
                                      else P.LOW_SPEED_FB)[d.motor - 1] == can_id
    if isinstance(d, C.ArmStatus):
        assert set(d.angle_limit_joints) <= set(range(1, 7)) and set(d.comm_error_joints) <= set(range(1, 7))
    try:
        again = reencode(d)
    except CodecError as exc:
        assert not isinstance(d, ALWAYS_REENCODABLE), (d, exc)
        assert exc.reason == "range"  # a code the encoder does not send (e.g. motor 9)
        return
    if again is None:
        return
    if isinstance(d, C.GripperCommand):
        stroke, effort = struct.unpack(">iH", data[:6])
        if not (0 <= stroke <= 70_000 and effort <= 5000 and data[7] in (0, 0xAE)):
            return  # outside what the command encoder sends (it clamps): not re-encodable to the same bytes
    if isinstance(d, C.MotionCtrl2) and data[2] > 100:
        return  # speed percent > 100: the encoder clamps
    assert again == Frame(can_id, canonical(can_id, data)), (again, data.hex())


@fuzz(1500)
@given(can_id=can_ids, data=payloads, flags=flag_sets)
@example(can_id=P.JOINT_FB_12, data=bytes(4), flags=frozenset())  # the SDK reads J2 = 0
@example(can_id=P.ARM_STATUS, data=b"", flags=frozenset())
@example(can_id=P.GRIPPER_FB, data=b"\x7f\xff\xff\xff\x80\x00\x40\x99", flags=frozenset())
@example(can_id=P.JOINT_FB_12, data=bytes(8), flags=frozenset({"remote"}))
def test_decode_frame(can_id, data, flags):
    remote, error, extended = ("remote" in flags), ("error" in flags), ("extended" in flags)
    d, reason = reason_of(decode_frame, can_id, data, is_remote=remote, is_error=error, is_extended=extended)
    assert reason == expected_decode_reason(can_id, data, remote, error, extended), (reason, hex(can_id), data)
    if reason is None:
        check_decoded(can_id, data, d)


@fuzz(1500)
@given(can_id=decodable_ids, data=payloads8)
@example(can_id=P.GRIPPER_FB, data=bytes([0x7F, 0xFF, 0xFF, 0xFF, 0x7F, 0xFF, 0xFF, 0]))
@example(can_id=P.LIMITS_ANGLE_SPEED_FB, data=bytes([1, 0x80, 0, 0x7F, 0xFF, 0xFF, 0xFF, 0]))
@example(can_id=P.LOW_SPEED_FB_6, data=bytes([0xFF, 0xFF, 0x80, 0x00, 0x80, 0xFF, 0xFF, 0xFF]))
def test_every_payload_decodes_to_plausible_values(can_id, data):
    d, reason = reason_of(decode_frame, can_id, data)
    assert reason is None
    check_decoded(can_id, data, d)


def build_message(can_id, data, dlc, extended, remote, error, fd):
    return can.Message(arbitration_id=can_id, data=data, dlc=dlc, is_extended_id=extended, is_remote_frame=remote,
                       is_error_frame=error, is_fd=fd)


@fuzz(1500)
@given(can_id=weighted((6, can_ids), (1, st.sampled_from([None, 677.0, "0x2A5", b"\x02"]))),
       data=payloads, dlc=st.one_of(st.none(), st.none(), st.integers(0, 15), st.sampled_from([8, 64, -1])),
       flags=flag_sets)
# Found by this test: an arbitration_id that is not an integer escaped as TypeError (the range
# check) or ValueError (formatting the message of an error frame with {:X}).
@example(can_id=None, data=bytes(8), dlc=8, flags=frozenset())
@example(can_id=677.0, data=bytes(8), dlc=8, flags=frozenset({"error"}))
@example(can_id="0x2A5", data=bytes(8), dlc=8, flags=frozenset({"remote"}))
@example(can_id=P.JOINT_FB_12, data=bytes(4), dlc=8, flags=frozenset())
@example(can_id=P.JOINT_FB_12, data=bytes(8), dlc=8, flags=frozenset({"fd"}))
def test_decode_message(can_id, data, dlc, flags):
    extended, remote, error, fd = ("extended" in flags), ("remote" in flags), ("error" in flags), ("fd" in flags)
    msg = build_message(can_id, data, dlc, extended, remote, error, fd)
    d, reason = reason_of(decode_message, msg)
    want = expected_decode_reason(can_id, bytes(msg.data), remote, error, extended, fd, msg.dlc)
    assert reason == want, (reason, want, msg)
    if reason is None:
        assert msg.dlc == len(msg.data) == 8 and not (msg.is_error_frame or msg.is_remote_frame or msg.is_fd)
        check_decoded(can_id, bytes(msg.data), d)


@fuzz(500)
@given(can_id=st.one_of(can_ids, st.sampled_from([None, 1.5, "x"])), data=st.one_of(payloads, anything),
       remote=st.integers(0, 5).map(lambda k: k == 0), error=st.integers(0, 5).map(lambda k: k == 0))
# Found by this test: an integer as data decoded as zeros (bytes(8) is eight zero bytes), the
# one thing a short or missing payload must never do.
@example(can_id=P.JOINT_FB_12, data=8, remote=False, error=False)
@example(can_id=P.JOINT_FB_12, data=np.int64(8), remote=False, error=False)
@example(can_id=P.ARM_STATUS, data=True, remote=False, error=False)  # bytes(True) is one zero byte
@example(can_id=P.JOINT_FB_12, data=np.float64(1.0), remote=False, error=False)  # 8 IEEE bytes, not a payload
# Found by this test: a non-integer ID of an error or RTR frame escaped as ValueError/TypeError.
@example(can_id="x", data=b"", remote=False, error=True)
@example(can_id=None, data=b"", remote=True, error=False)
@example(can_id=1.5, data=bytes(8), remote=True, error=False)
def test_decode_frame_any_arguments(can_id, data, remote, error):
    d, reason = reason_of(decode_frame, can_id, data, is_remote=remote, is_error=error)
    if isinstance(data, (numbers.Number, np.ndarray)) and np.ndim(data) == 0:
        assert reason is not None  # a number is not a payload (bytes(8) would be 8 zeros)
    if reason is None:
        assert len(bytes(data)) == 8
        check_decoded(can_id, bytes(data), d)


@fuzz(300)
@given(can_id=weighted((3, can_ids), (1, anything)), data=weighted((3, payloads), (1, anything)))
@example(can_id=P.JOINT_FB_12, data=8)  # Found by this test: sent as eight zero bytes.
@example(can_id="x", data=bytes(8))  # Found by this test: TypeError.
@example(can_id=3, data=np.float64(math.nan))  # Found by this test: sent the float's 8 bytes.
def test_to_message(can_id, data):
    msg, reason = reason_of(C.to_message, Frame(can_id, data))
    if isinstance(data, (numbers.Number, np.ndarray)) and np.ndim(data) == 0:
        assert reason is not None  # a number is not a payload (bytes(8) would be 8 zeros)
    if reason is None:
        assert isinstance(msg, can.Message) and not msg.is_extended_id and msg.dlc == len(msg.data) == 8
        assert msg.arbitration_id == can_id and bytes(msg.data) == bytes(data)


# ------------------------------------------------------------------ encoding: scaled fields
def _joint(encoder, k):
    def enc(x):
        q = [0.0] * 6
        q[k] = x
        return encoder(q)[k // 2]
    return enc, lambda d: d.angles[k % 2]


def _pose(k):
    def enc(x):
        v = [0.0] * 6
        v[k] = x
        return C.encode_end_pose_feedback(v[:3], v[3:])[k // 2]
    return enc, lambda d: d.values[k % 2]


DEG10 = P.ANGLE_LIMIT_UNIT_DEG * math.pi / 180.0
#: field: (x -> frame, decoded -> value, unit, (lo, hi) of the wire integer). Raise outside.
SCALED = {
    **{f"joint_command[{k}]": (*_joint(C.encode_joint_command, k), P.RAD_PER_MDEG, INT32) for k in range(6)},
    **{f"joint_feedback[{k}]": (*_joint(C.encode_joint_feedback, k), P.RAD_PER_MDEG, INT32) for k in range(6)},
    **{f"end_pose[{k}]": (*_pose(k), P.EE_POSITION_UNIT_M if k < 3 else P.RAD_PER_MDEG, INT32) for k in range(6)},
    "gripper_feedback.stroke": (lambda x: C.encode_gripper_feedback(x, 0.0, 0), lambda d: d.stroke, 1e-6, INT32),
    "gripper_feedback.effort": (lambda x: C.encode_gripper_feedback(0.0, x, 0), lambda d: d.effort, 1e-3, INT16),
    "high_speed.speed": (lambda x: C.encode_high_speed(2, x, 0.0, 0), lambda d: d.speed, 1e-3, INT16),
    "high_speed.current": (lambda x: C.encode_high_speed(5, 0.0, x, 0), lambda d: d.current, 1e-3, INT16),
    "high_speed.position": (lambda x: C.encode_high_speed(6, 0.0, 0.0, x), lambda d: d.position, 1.0, INT32),
    "low_speed.voltage": (lambda x: C.encode_low_speed(1, x, 0, 0, 0, 0.0), lambda d: d.voltage, 0.1, UINT16),
    "low_speed.driver_temp": (lambda x: C.encode_low_speed(3, 0.0, x, 0, 0, 0.0), lambda d: d.driver_temp, 1.0,
                              INT16),
    "low_speed.motor_temp": (lambda x: C.encode_low_speed(4, 0.0, 0, x, 0, 0.0), lambda d: d.motor_temp, 1.0, INT8),
    "low_speed.bus_current": (lambda x: C.encode_low_speed(6, 0.0, 0, 0, 0, x), lambda d: d.bus_current, 1e-3,
                              UINT16),
    "angle_limit.max_angle": (lambda x: C.encode_angle_speed_limit_feedback(1, x, 0.0, 0.0), lambda d: d.max_angle,
                              DEG10, INT16),
    "angle_limit.min_angle": (lambda x: C.encode_angle_speed_limit_feedback(6, 0.0, x, 0.0), lambda d: d.min_angle,
                              DEG10, INT16),
    "angle_limit.max_speed": (lambda x: C.encode_angle_speed_limit_feedback(3, 0.0, 0.0, x), lambda d: d.max_speed,
                              1e-3, UINT16),
    "acc_limit.max_acc": (lambda x: C.encode_acc_limit_feedback(2, x), lambda d: d.max_acc, 0.01, UINT16),
}
#: field: (x -> frame, decoded -> value, unit, (lo, hi) [SI]). Clamped to [lo, hi], as documented.
CLAMPED = {
    "gripper.stroke": (lambda x: C.encode_gripper(x), lambda d: d.stroke, 1e-6, (0.0, P.GRIPPER_STROKE_MAX_M)),
    "gripper.effort": (lambda x: C.encode_gripper(0.01, x), lambda d: d.effort, 1e-3, (0.0, P.GRIPPER_EFFORT_MAX_NM)),
    "motion_ctrl_2.speed_percent": (lambda x: C.encode_motion_ctrl_2(speed_percent=x), lambda d: d.speed_percent,
                                    1.0, (0.0, float(P.SPEED_PERCENT_MAX))),
}


@st.composite
def field_values(draw, table):
    """(field, x): x in and around the field's range, at its edges, anything finite or not."""
    name = draw(st.sampled_from(sorted(table)))
    _, _, unit, (lo, hi) = table[name]
    edges = [(b + d) * unit for b in (lo, hi) for d in (-1.0, -0.5000001, -0.5, -0.4999999, 0.0, 0.4999999, 0.5,
                                                        0.5000001, 1.0)] if table is SCALED else [
        lo, hi, lo - unit, hi + unit, lo - 0.49 * unit, hi + 0.49 * unit, -0.01, -hi]
    span = max(abs(lo), abs(hi)) * (unit if table is SCALED else 1.0)
    x = draw(st.one_of(st.floats(-1.5 * span, 1.5 * span), st.floats(-3 * unit, 3 * unit), st.sampled_from(edges),
                       any_float, st.floats(-10, 10), st.integers(-10 ** 12, 10 ** 12), huge_ints,
                       st.just(Fraction(10 ** 400)), st.just(-Fraction(10 ** 400, 3))))
    return name, x


def as_float(x) -> float:
    try:
        return float(x)
    except OverflowError:  # an int or Fraction beyond the doubles
        return math.inf if x > 0 else -math.inf


@fuzz(2000)
@given(field_values(SCALED))
# Found by this test: a Python int or Fraction too large for a float escaped as OverflowError.
@example(("joint_command[0]", 10 ** 400))
@example(("high_speed.position", -(10 ** 400)))
@example(("end_pose[4]", Fraction(10 ** 400)))
# The sign survives at the edges of every width (fault case 51: no wrap, no flip).
@example(("low_speed.motor_temp", 127.49))
@example(("low_speed.motor_temp", -128.5000001))
@example(("gripper_feedback.effort", 32.7675))
@example(("joint_command[5]", (P.INT32_MIN - 0.5) * P.RAD_PER_MDEG))
def test_scaled_field_round_trip_or_range_error(case):
    name, x = case
    enc, read, unit, (lo, hi) = SCALED[name]
    frame, reason = reason_of(enc, x)
    xf = as_float(x)
    y = xf / unit if math.isfinite(xf) else xf
    tol = 1e-6 + 1e-12 * abs(y) if math.isfinite(y) else 0.0
    if reason is not None:
        if isinstance(x, float) and not math.isfinite(x):
            assert reason == "non_finite"
        else:
            assert reason == "range", reason
            assert not (lo - 0.5 + tol < y < hi + 0.5 - tol), (name, x)  # a value that fits is never refused
        return
    assert math.isfinite(y) and lo - 0.5 - tol <= y <= hi + 0.5 + tol, (name, x)
    v = read(decode_frame(*frame))
    assert abs(v - xf) <= unit * (0.5 + 1e-6) + 4 * math.ulp(xf), (name, x, v)  # half the resolution
    assert v == 0 or (v > 0) == (xf > 0), (name, x, v)  # never the other sign


@fuzz(600)
@given(field_values(CLAMPED))
@example(("gripper.stroke", -0.01))  # no abs(): a negative stroke closes, to 0
@example(("gripper.stroke", 10 ** 400))
@example(("motion_ctrl_2.speed_percent", 100.5))
def test_clamped_field(case):
    name, x = case
    enc, read, unit, (lo, hi) = CLAMPED[name]
    frame, reason = reason_of(enc, x)
    xf = as_float(x)
    if reason is not None:
        if isinstance(x, float) and not math.isfinite(x):
            assert reason == "non_finite"
        else:  # only what no float can hold is refused rather than clamped
            assert reason == "range" and not math.isfinite(xf), (name, x)
        return
    v = read(decode_frame(*frame))
    c = min(max(xf, lo), hi)
    assert abs(v - c) <= unit * (0.5 + 1e-6) + 4 * math.ulp(c), (name, x, v)
    if xf <= lo:
        assert v == lo, (name, x, v)  # never abs(), never wrapped


@fuzz(500)
@given(q=st.lists(weighted((12, st.floats(-4, 4)), (1, any_float), (1, st.floats(-1e5, 1e5)), (1, st.integers(-5, 5))),
                  min_size=6, max_size=6),
       which=st.sampled_from([C.encode_joint_command, C.encode_joint_feedback]))
def test_joint_triplet_all_or_nothing(q, which):
    frames, reason = reason_of(which, q)
    if reason is not None:
        assert any(not math.isfinite(v) or abs(v) * P.MDEG_PER_RAD >= P.INT32_MAX - 0.5 for v in q)
        return
    assert len(frames) == 3 and all(isinstance(f, Frame) and len(f.data) == 8 for f in frames)
    back = [a for f in frames for a in decode_frame(*f).angles]
    assert np.max(np.abs(np.subtract(back, q))) <= 0.5 * P.RAD_PER_MDEG * (1 + 1e-9)
    assert all(b == 0 or (b > 0) == (v > 0) for b, v in zip(back, q))


# ------------------------------------------------------------------ encoding: codes
CODE_FIELDS = {  # encoder(value) -> frame, decoded -> value, allowed values
    "arm_status.ctrl_mode": (lambda v: C.encode_arm_status(ctrl_mode=v), lambda d: d.ctrl_mode, range(256)),
    "arm_status.err_code": (lambda v: C.encode_arm_status(err_code=v), lambda d: d.err_code, range(1 << 16)),
    "gripper.code": (lambda v: C.encode_gripper(0.01, 1.0, v), lambda d: d.code, set(P.GripperCode)),
    "motion_ctrl_2.ctrl_mode": (lambda v: C.encode_motion_ctrl_2(ctrl_mode=v), lambda d: d.ctrl_mode,
                                P.CTRL_MODES_COMMANDABLE),
    "motion_ctrl_2.move_mode": (lambda v: C.encode_motion_ctrl_2(move_mode=v), lambda d: d.move_mode, set(P.MoveMode)),
    "motion_ctrl_2.mit_mode": (lambda v: C.encode_motion_ctrl_2(mit_mode=v), lambda d: d.mit_mode, set(P.MitMode)),
    "motion_ctrl_2.residence_time": (lambda v: C.encode_motion_ctrl_2(residence_time=v), lambda d: d.residence_time,
                                     range(256)),
    "motor_enable.motor": (lambda v: C.encode_motor_enable(True, v), lambda d: d.motor, P.MOTOR_NUMBERS),
    "query_limits.motor": (lambda v: C.encode_query_limits(v), lambda d: d.motor, range(1, 7)),
    "gripper_feedback.status_bits": (lambda v: C.encode_gripper_feedback(0.0, 0.0, v), lambda d: d.status_bits,
                                     range(256)),
    "high_speed.motor": (lambda v: C.encode_high_speed(v, 0.0, 0.0, 0), lambda d: d.motor, range(1, 7)),
}


@fuzz(800)
@given(name=st.sampled_from(sorted(CODE_FIELDS)), data=st.data())
def test_code_fields_exact_or_range_error(name, data):
    enc, read, allowed = CODE_FIELDS[name]
    v = data.draw(st.one_of(st.sampled_from(sorted(allowed)[:300]), st.integers(-2, 300),
                            st.integers(-(1 << 17), 1 << 17), huge_ints, st.sampled_from([0xAD, 0xFF, 1 << 16])))
    frame, reason = reason_of(enc, v)
    assert (reason is None) == (v in allowed), (name, v, reason)
    if reason is None:
        assert read(decode_frame(*frame)) == v
    else:
        assert reason == "range"


# ------------------------------------------------------------------ encoding: any argument
#: A valid call of every encoder; the fuzzer replaces some arguments by anything.
GOOD_ARGS = {
    C.encode_joint_command: ([0.1] * 6,), C.encode_joint_feedback: ([0.1] * 6,),
    C.encode_gripper: (0.02, 1.0, P.GripperCode.ENABLE, False),
    C.encode_motion_ctrl_2: (P.CtrlMode.CAN, P.MoveMode.MOVE_J, 50, P.MitMode.POSITION_VELOCITY,
                             P.Installation.INVALID, 0),
    C.encode_emergency_stop: (), C.encode_resume: (), C.encode_motor_enable: (True, 7),
    C.encode_query_limits: (1, P.QueryContent.MAX_ACC),
    C.encode_end_pose_feedback: ([0.1, 0.2, 0.3], [0.1, 0.2, 0.3]), C.encode_arm_status: (1, 0, 1, 0, 0, 0, 0),
    C.encode_gripper_feedback: (0.02, 1.0, 0x40), C.encode_high_speed: (1, 1.0, 0.5, 1000),
    C.encode_low_speed: (1, 24.0, 30, 30, 0x40, 0.5), C.encode_angle_speed_limit_feedback: (1, 2.0, -2.0, 3.0),
    C.encode_acc_limit_feedback: (1, 5.0), C.rad_to_mdeg: (0.5,),
}


def test_every_encoder_is_fuzzed():
    encoders = {getattr(C, n) for n in C.__all__ if n.startswith("encode_")}
    assert encoders <= set(GOOD_ARGS)
    for fn, args in GOOD_ARGS.items():
        assert len(args) == len(inspect.signature(fn).parameters) - (fn is C.rad_to_mdeg)
        fn(*args)


def frames_of(out):
    return list(out) if isinstance(out, tuple) and not isinstance(out, Frame) else [out]


@st.composite
def encoder_calls(draw):
    fn = draw(st.sampled_from(sorted(GOOD_ARGS, key=lambda f: f.__name__)))
    args = list(GOOD_ARGS[fn])
    for i in range(len(args)):
        if draw(st.integers(0, 2)) == 0 or len(args) == 1:
            if isinstance(args[i], list) and draw(st.booleans()):
                args[i] = list(args[i])  # one bad element in a good sequence
                args[i][draw(st.integers(0, len(args[i]) - 1))] = draw(anything)
            else:
                args[i] = draw(anything)
    return fn, args


@fuzz(1500)
@given(encoder_calls())
# Found by this test: OverflowError for an int or a Fraction beyond the doubles.
@example((C.encode_gripper, [0.02, 10 ** 400, P.GripperCode.ENABLE, False]))
@example((C.encode_high_speed, [1, 1.0, Fraction(10 ** 400), 0]))
@example((C.encode_motion_ctrl_2, [1, 1, -(10 ** 400), 0, 0, 0]))
@example((C.rad_to_mdeg, [10 ** 400]))
# Found by this test: ValueError (the truth value of an array) for a numpy array as a flag.
@example((C.encode_gripper, [0.02, 1.0, 1, np.array([1.0, 2.0])]))
@example((C.encode_motor_enable, [np.zeros((2, 3)), 7]))
# Found by this test: TypeError for a position or angle triple that is not a sequence.
@example((C.encode_end_pose_feedback, [None, [0.0, 0.0, 0.0]]))
@example((C.encode_end_pose_feedback, [[0.0, 0.0, 0.0], 1.5]))
def test_any_encoder_argument_gives_frames_or_codec_error(call):
    fn, args = call
    out, reason = reason_of(fn, *args)
    if reason is not None:
        return
    if fn is C.rad_to_mdeg:
        assert isinstance(out, int) and P.INT32_MIN <= out <= P.INT32_MAX
        return
    for f in frames_of(out):
        assert isinstance(f, Frame) and isinstance(f.arbitration_id, int) and type(f.data) is bytes
        assert 0 <= f.arbitration_id <= P.MAX_STANDARD_ID and len(f.data) == 8
        check_decoded(f.arbitration_id, f.data, decode_frame(*f))


def test_the_oracles_can_fail():
    """The oracles are not vacuous, and the tables cover the codec."""
    assert set(DECODED_TYPE) == C.DECODABLE_IDS and not set(UNDECODED) & C.DECODABLE_IDS
    assert expected_decode_reason(P.JOINT_FB_12, bytes(7)) == "dlc"
    assert expected_decode_reason(P.JOINT_FB_12, bytes(8), dlc=7) == "dlc"
    assert expected_decode_reason(0x800, bytes(8)) == "extended_id"
    with pytest.raises(AssertionError):  # a wrong value would be caught
        check_decoded(P.JOINT_FB_12, bytes(8), C.JointFeedback(0, (0.0, 1e-3)))
    with pytest.raises(AssertionError):  # and a non-finite one
        check_decoded(P.GRIPPER_FB, bytes(8), C.GripperFeedback(math.nan, 0.0, 0, False))
