"""Fuzzing msg_adapters (issue 9): real ROS messages from hypothesis strategies.

Every property builds the messages a subscription can deliver (``std_msgs/Float64MultiArray``
with arbitrary and lying layouts, ``trajectory_msgs/JointTrajectory``, ``sensor_msgs/JointState``,
``geometry_msgs/PoseStamped``), half of them passed through rclpy's CDR serialization first, so
the adapter sees exactly what comes off the wire. Values include NaN, +-inf, the largest
doubles, empty arrays, every uint32/int32 edge of the wire types, duplicated, unknown and
near-miss joint names. The oracle is an independent reading of the documented rules:

* the only exception that escapes is :class:`AdapterError`, with a documented ``reason`` that
  really applies to the input;
* anything accepted is what the documentation promises and nothing a consumer must not use:
  finite numbers, the documented shapes, the values of the message (by joint name);
* the output builders refuse to build what a consumer would have to reject (non-finite
  values, a name/position length mismatch, duplicate names, a stamp that does not fit
  ``builtin_interfaces/Time``), and what they build survives serialization unchanged and is
  accepted back by the input adapters.

Budget: see ``fuzzing.py`` (``AG_FUZZ_EXAMPLES`` for a long run). Regression corpus: the
``@example`` entries (each one an input that once failed).
"""

from __future__ import annotations

import math
import sys
from fractions import Fraction
from types import SimpleNamespace

import numpy as np
import pytest
from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from hypothesis import event, example, given, strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from fuzzing import fuzz, weighted
from msg_adapters import (ACTION_NAMES, AdapterError, action_chunk_from_array, action_chunk_from_trajectory,
                          array_from_action, diagnostic_status, joint_command_array, joint_command_state,
                          joint_state_sample, measured_joint_state, point_from_pose, pose_stamped, stamp_to_sec,
                          status_values, time_from_sec)

ARM = tuple(f"joint{i}" for i in range(1, 7))
GRIP = ("joint7", "joint8")
BASE = "base_link"
#: Required / optional joint sets the nodes use (actionground_node, mujoco_bridge and
#: piper_can_bridge, stand_in_policy).
JOINT_SETS = [(ARM, GRIP), (ARM, GRIP[:1]), (ARM, ())]
REASONS = {"wrong_size", "bad_layout", "non_finite", "length_mismatch", "missing_joint", "duplicate_names",
           "wrong_frame", "bad_names", "bad_timing", "wrong_type"}
INT32_MIN, INT32_MAX, UINT32_MAX = -(1 << 31), (1 << 31) - 1, (1 << 32) - 1

# ------------------------------------------------------------------ strategies
NASTY = [math.nan, math.inf, -math.inf, sys.float_info.max, -sys.float_info.max, 5e-324, -0.0, 1e300, -1e300]
any_float = st.one_of(st.floats(-10, 10), st.floats(), st.sampled_from(NASTY))
#: Mostly-finite values: a message that is otherwise well formed reaches the deep checks.
mostly_finite = weighted((3, st.floats(-10, 10)), (1, any_float))
# ceil(2**32 / 7): H * 7 no longer fits uint32 (a wrapping multiplication would give 3).
UINT32_EDGES = [0, 1, 7, 14, 2 ** 31 - 1, 2 ** 31, UINT32_MAX, 613_566_757, 613_566_757 * 7 - 2 ** 32]
uint32 = st.one_of(st.integers(0, 30), st.sampled_from(UINT32_EDGES), st.integers(0, UINT32_MAX))
int32 = st.one_of(st.integers(-3, 30), st.sampled_from([INT32_MIN, INT32_MAX, -1, 0]),
                  st.integers(INT32_MIN, INT32_MAX))
nanosec = st.one_of(st.integers(0, 999_999_999), st.sampled_from([999_999_999, 1_000_000_000, UINT32_MAX]),
                    st.integers(0, UINT32_MAX))
# Wire strings: no NUL (CDR strings end at one), no lone surrogates (not encodable).
text = st.text(st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"), max_size=8)
joint_universe = ARM + GRIP + ("camera_tilt", "", "joint1 ", "Joint1", "joint10")
# Whether the message goes through serialize/deserialize (what a subscription delivers) first.
wire = st.booleans()


def mostly(draw) -> bool:
    """True 7 times in 10: most messages are well formed in this respect, so that the checks
    behind it are reached too (the statistics: ``--hypothesis-show-statistics``)."""
    return draw(st.integers(0, 9)) < 7


def delivered(msg, over_the_wire: bool):
    """The message as a subscription would deliver it (CDR round trip), or as built."""
    return deserialize_message(serialize_message(msg), type(msg)) if over_the_wire else msg


def reason_of(fn, *args):
    """(result, None) or (None, reason); any exception but AdapterError fails the test."""
    try:
        out = fn(*args)
    except AdapterError as exc:
        assert exc.reason in REASONS, exc.reason
        assert str(exc)  # a message for the log
        event(f"{fn.__name__}: {exc.reason}")  # --hypothesis-show-statistics: what was reached
        return None, exc.reason
    event(f"{fn.__name__}: accepted")
    return out, None


# ------------------------------------------------------------------ Float64MultiArray actions
@st.composite
def action_arrays(draw):
    """(data, [(size, stride)], data_offset): a valid layout with at most one lie, or anything."""
    if draw(st.booleans()):
        h = draw(st.integers(1, 6))
        off = draw(st.sampled_from([0, 0, 0, 1, 3]))
        data = draw(st.lists(st.floats(-10, 10), min_size=off + 7 * h, max_size=off + 7 * h))
        dims = [[h, 7 * h], [7, 7]]
        lie = draw(st.sampled_from([None, None, None, "non_finite", "h", "cols", "stride0", "stride1", "offset",
                                    "trailing", "short", "dim3", "dim1", "no_dims", "h0"]))
        if lie == "non_finite":
            data[draw(st.integers(0, len(data) - 1))] = draw(st.sampled_from([math.nan, math.inf, -math.inf]))
        elif lie == "h":
            dims[0][0] = draw(uint32)
        elif lie == "cols":
            dims[1][0] = draw(uint32)
        elif lie == "stride0":
            dims[0][1] = draw(uint32)
        elif lie == "stride1":
            dims[1][1] = draw(uint32)
        elif lie == "offset":
            off = draw(uint32)
        elif lie == "trailing":
            data += draw(st.lists(st.floats(-10, 10), min_size=1, max_size=8))
        elif lie == "short":
            data = data[:draw(st.integers(0, len(data) - 1))]
        elif lie == "dim3":
            dims.append([draw(uint32), draw(uint32)])
        elif lie == "dim1":
            dims = dims[:1]
        elif lie == "no_dims":
            dims = []
        elif lie == "h0":
            dims[0] = [0, 0]
        return data, [tuple(d) for d in dims], off
    data = draw(st.lists(any_float, max_size=60))
    dims = draw(st.lists(st.tuples(uint32, uint32), max_size=4))
    return data, dims, draw(uint32)


def float64_multiarray(data, dims, off, labels=None):
    m = Float64MultiArray()
    m.data = data
    m.layout.dim = [MultiArrayDimension(label=(labels or {}).get(i, ""), size=s, stride=t)
                    for i, (s, t) in enumerate(dims)]
    m.layout.data_offset = off
    return m


def expected_chunk(data, dims, off):
    """The documented reading of a Float64MultiArray action: (H, 7) array or the reason."""
    data = np.array(data, dtype=np.float64)
    if not dims:
        if data.size != 7 or off != 0:
            return "wrong_size"
        block = data.reshape(1, 7)
    else:
        if len(dims) != 2 or dims[1][0] != 7 or dims[0][0] < 1:
            return "bad_layout"
        h = dims[0][0]
        if dims[0][1] != 7 * h or dims[1][1] != 7:
            return "bad_layout"
        # A layout describes all of the data (data_offset + dim[0].stride values): a chunk with
        # values left over lies about H (or carries junk) and is not guessed at.
        if data.size != off + 7 * h:
            return "wrong_size"
        block = data[off:off + 7 * h].reshape(h, 7)
    if not np.all(np.isfinite(block)):
        return "non_finite"
    return block


@fuzz(600)
@given(action_arrays(), wire, st.dictionaries(st.integers(0, 3), text, max_size=2))
# Found by this test: a [2, 7] chunk with trailing values was accepted (H lied about).
@example(([0.0] * 21, [(2, 14), (7, 7)], 0), False, {})
@example(([0.5] * 15, [(2, 14), (7, 7)], 1), True, {})  # exactly offset + H * 7 values: fine
# H * 7 does not fit uint32: a wrapping product would be 3 and match a stride of 3.
@example(([0.0] * 21, [(613_566_757, 3), (7, 7)], 0), False, {})
@example(([math.nan] + [0.0] * 14, [(2, 14), (7, 7)], 1), True, {})  # NaN in the padding: not used
def test_action_array(case, over_the_wire, labels):
    data, dims, off = case
    msg = delivered(float64_multiarray(data, dims, off, labels), over_the_wire)
    out, reason = reason_of(action_chunk_from_array, msg)
    want = expected_chunk(data, dims, off)
    if isinstance(want, str):
        assert reason == want, (reason, want)
        return
    assert reason is None, reason
    assert isinstance(out, np.ndarray) and out.dtype == np.float64 and out.shape == want.shape
    assert out.ndim == 2 and out.shape[0] >= 1 and out.shape[1] == 7 and np.all(np.isfinite(out))
    np.testing.assert_array_equal(out, want)
    msg.data[off] = 123.0  # the result is a copy, not a view of the message buffer
    assert out[0, 0] != 123.0 or want[0, 0] == 123.0


# ------------------------------------------------------------------ JointTrajectory actions
@st.composite
def durations(draw, ns: int | None):
    if ns is None or draw(st.integers(0, 19)) == 0:  # anything the wire type holds
        return Duration(sec=draw(int32), nanosec=draw(nanosec))
    return Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


@st.composite
def trajectories(draw):
    m = JointTrajectory()
    m.header.stamp = Time(sec=draw(int32), nanosec=draw(nanosec))
    m.header.frame_id = draw(st.one_of(st.sampled_from(["", BASE, "world"]), text))
    if mostly(draw):
        m.joint_names = draw(st.sampled_from([list(ACTION_NAMES), []]))
    else:
        m.joint_names = draw(st.one_of(
            st.permutations(ACTION_NAMES).map(list), st.lists(st.sampled_from(ACTION_NAMES + ("x", "")), max_size=8),
            st.lists(text, max_size=8)))
    ns = draw(st.integers(0, 3_000_000_000)) if mostly(draw) else None
    sizes = st.just(7) if mostly(draw) else st.sampled_from([7, 7, 0, 6, 8, 14])
    element = st.floats(-10, 10) if mostly(draw) else mostly_finite
    for _ in range(draw(st.integers(0, 6))):
        p = JointTrajectoryPoint()
        n = draw(sizes)
        p.positions = draw(st.lists(element, min_size=n, max_size=n))
        p.velocities = draw(st.lists(any_float, max_size=8))  # not an action component: ignored
        p.time_from_start = draw(durations(ns))
        if ns is not None:
            ns += draw(st.sampled_from([1, 50_000_000, 100_000_000, 1_000_000_000, 50_000_000, 0]))
        m.points.append(p)
    return m


def offset_of(d: Duration) -> float:
    return float(d.sec) + 1e-9 * float(d.nanosec)


def stamp_violations(stamp) -> set:
    """A negative header stamp (the type allows sec < 0) is no ROS time, and one that rounds to
    2^31 s cannot be written back: bad_timing."""
    t = float(stamp.sec) + 1e-9 * float(stamp.nanosec)
    return {"bad_timing"} if t < 0 or t >= 2.0 ** 31 else set()


def trajectory_violations(m: JointTrajectory) -> set:
    out = _trajectory_violations(m)
    return out | stamp_violations(m.header.stamp)


def _trajectory_violations(m: JointTrajectory) -> set:
    names = tuple(m.joint_names)
    # Mapped by name: every action name once, in any order (or none at all).
    if names and (sorted(names) != sorted(ACTION_NAMES) or len(set(names)) != len(names)):
        return {"bad_names"}
    if not m.points:
        return {"wrong_size"}
    if any(len(p.positions) != 7 for p in m.points):
        return {"wrong_size"}
    offsets = [offset_of(p.time_from_start) for p in m.points]
    if offsets[0] < 0 or any(b <= a for a, b in zip(offsets, offsets[1:])):
        return {"bad_timing"}
    if not all(math.isfinite(v) for p in m.points for v in p.positions):
        return {"non_finite"}
    return set()


@fuzz(500)
@given(trajectories(), wire)
@example(JointTrajectory(joint_names=list(ACTION_NAMES), points=[
    JointTrajectoryPoint(positions=[0.0] * 7, time_from_start=Duration(sec=INT32_MAX, nanosec=0)),
    JointTrajectoryPoint(positions=[0.0] * 7, time_from_start=Duration(sec=INT32_MAX, nanosec=1))]), True)
def test_action_trajectory(msg, over_the_wire):
    built = msg
    msg = delivered(msg, over_the_wire)
    out, reason = reason_of(action_chunk_from_trajectory, msg)
    violations = trajectory_violations(built)
    if violations:
        assert reason in violations, (reason, violations)
        return
    assert reason is None, reason
    stamp, frame, actions, offsets = out
    assert stamp == float(built.header.stamp.sec) + 1e-9 * float(built.header.stamp.nanosec)
    assert math.isfinite(stamp) and frame == built.header.frame_id
    h = len(built.points)
    assert actions.shape == (h, 7) and actions.dtype == np.float64 and np.all(np.isfinite(actions))
    assert offsets.shape == (h,) and np.all(np.isfinite(offsets)) and offsets[0] >= 0
    assert np.all(np.diff(offsets) > 0)
    given = list(built.joint_names) or list(ACTION_NAMES)
    for k, p in enumerate(built.points):
        by_name = dict(zip(given, p.positions))
        np.testing.assert_array_equal(actions[k], [by_name[n] for n in ACTION_NAMES])
        assert offsets[k] == offset_of(p.time_from_start)


# ------------------------------------------------------------------ JointState
@st.composite
def joint_states(draw):
    m = JointState()
    m.header.stamp = Time(sec=draw(int32), nanosec=draw(nanosec))
    if mostly(draw):  # every arm joint, any order, some extras: reaches the value checks
        names = draw(st.permutations(joint_universe))[:draw(st.integers(6, len(joint_universe)))]
        names = draw(st.permutations(names + [j for j in ARM if j not in names]))
        if draw(st.integers(0, 9)) == 0:
            names = names + [draw(st.sampled_from(names))]  # one duplicate
        if draw(st.integers(0, 9)) == 0:
            names.remove(draw(st.sampled_from(ARM)))  # one arm joint missing
    else:
        names = draw(st.lists(st.one_of(st.sampled_from(joint_universe), text), max_size=12))
    n = len(names)
    m.name = names
    good = mostly(draw)
    element = st.floats(-10, 10) if mostly(draw) else mostly_finite
    for field, sizes in (("position", [n, 0, max(n - 1, 0), n + 1]), ("velocity", [n, 0, 0, n + 1]),
                         ("effort", [n, 0, 0, max(n - 1, 0)])):
        k = n if field == "position" and good else draw(st.sampled_from(sizes))
        setattr(m, field, draw(st.lists(element, min_size=k, max_size=k)))
    return m


def joint_state_violations(m: JointState, required, optional) -> set:
    return _joint_state_violations(m, required, optional) | stamp_violations(m.header.stamp)


def _joint_state_violations(m: JointState, required, optional) -> set:
    names = list(m.name)
    n = len(names)
    out = set()
    if len(set(names)) != n:
        out.add("duplicate_names")
    if len(m.position) != n or len(m.velocity) not in (0, n) or len(m.effort) not in (0, n):
        out.add("length_mismatch")
    if any(j not in names for j in required):
        out.add("missing_joint")
    if out:
        return out
    used = list(required) + (list(optional) if optional and all(j in names for j in optional) else [])
    for field in ("position", "velocity", "effort"):
        values = list(getattr(m, field))
        if values and not all(math.isfinite(values[names.index(j)]) for j in used):
            out.add("non_finite")
    return out


@fuzz(600)
@given(joint_states(), st.sampled_from(JOINT_SETS), wire)
@example(JointState(name=list(ARM) + ["joint1"], position=[0.0] * 7), JOINT_SETS[0], False)
@example(JointState(name=list(ARM), position=[0.0] * 6, velocity=[0.0] * 5), JOINT_SETS[0], True)
@example(JointState(name=list(ARM) + ["camera_tilt"], position=[0.0] * 6 + [math.nan]), JOINT_SETS[2], True)
def test_joint_state(msg, joint_set, over_the_wire):
    required, optional = joint_set
    built = msg
    msg = delivered(msg, over_the_wire)
    out, reason = reason_of(joint_state_sample, msg, required, optional)
    violations = joint_state_violations(built, required, optional)
    if violations:
        assert reason in violations, (reason, violations)
        return
    assert reason is None, reason
    names = list(built.name)
    has_optional = bool(optional) and all(j in names for j in optional)
    used = list(required) + (list(optional) if has_optional else [])
    assert out.has_optional == has_optional
    assert out.stamp == stamp_to_sec(built.header.stamp) and math.isfinite(out.stamp)
    for field in ("position", "velocity", "effort"):
        got, values = getattr(out, field), list(getattr(built, field))
        if not values and field != "position":
            assert got is None
            continue
        assert got.shape == (len(used),) and got.dtype == np.float64 and np.all(np.isfinite(got))
        np.testing.assert_array_equal(got, [values[names.index(j)] for j in used])  # by name


# ------------------------------------------------------------------ PoseStamped
@fuzz(300)
@given(frame=weighted((3, st.just(BASE)), (1, st.sampled_from(["", "world", BASE + " ", "BASE_LINK"])), (1, text)),
       xyz=st.lists(mostly_finite, min_size=3, max_size=3), quat=st.lists(any_float, min_size=4, max_size=4),
       sec=int32, ns=nanosec, over_the_wire=wire)
def test_pose(frame, xyz, quat, sec, ns, over_the_wire):
    m = PoseStamped()
    m.header.frame_id, m.header.stamp = frame, Time(sec=sec, nanosec=ns)
    m.pose.position.x, m.pose.position.y, m.pose.position.z = xyz
    m.pose.orientation.w, m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z = quat
    out, reason = reason_of(point_from_pose, delivered(m, over_the_wire), BASE)
    violations = ({"wrong_frame"} if frame != BASE else set()) | (
        set() if all(map(math.isfinite, xyz)) else {"non_finite"}) | stamp_violations(m.header.stamp)
    if violations:
        assert reason in violations, (reason, violations)
        return
    stamp, p = out
    assert stamp == sec + 1e-9 * ns and p.shape == (3,) and np.all(np.isfinite(p))
    np.testing.assert_array_equal(p, xyz)


# ------------------------------------------------------------------ duck-typed messages
#: Leaf values of any type (a message built in-process with ROS_PYTHON_CHECK_FIELDS unset
#: is not type checked).
anything = st.one_of(any_float, st.integers(), st.integers(2 ** 64, 2 ** 1100), st.none(), st.booleans(), text,
                     st.binary(max_size=4), st.just(object()), st.just([1.0]), st.just(np.array([1.0, 2.0])),
                     st.just(1 + 2j), st.just(Fraction(10 ** 400)))
not_a_sequence = st.one_of(any_float, st.integers(), st.none(), st.just(object()), st.just(1 + 2j))
seq = st.one_of(st.lists(anything, max_size=8), st.lists(st.floats(-1, 1), min_size=7, max_size=7), not_a_sequence)


def stamp_like():
    return st.builds(SimpleNamespace, sec=st.one_of(int32, anything), nanosec=st.one_of(nanosec, anything))


@fuzz(300)
@given(data=seq, sizes=st.lists(st.tuples(st.one_of(uint32, anything), st.one_of(uint32, anything)), max_size=3),
       off=st.one_of(uint32, anything), names=st.one_of(st.just(list(ACTION_NAMES)), st.lists(anything, max_size=8)),
       js_names=st.one_of(st.just(list(ARM)), st.lists(st.one_of(st.sampled_from(ARM), anything), max_size=8)),
       positions=seq, stamp=stamp_like(), frame=st.one_of(st.just(BASE), anything))
# Found by this test: an unhashable joint name (a list) escaped as TypeError from set().
@example(data=[0.0] * 7, sizes=[], off=0, names=[], js_names=[[1]], positions=[0.0] * 6,
         stamp=SimpleNamespace(sec=0, nanosec=0), frame=BASE)
# Found by this test: a stamp that is not a number escaped as TypeError/ValueError.
@example(data=[0.0] * 7, sizes=[], off=0, names=[], js_names=list(ARM), positions=[0.0] * 6,
         stamp=SimpleNamespace(sec="x", nanosec=0), frame=BASE)
def test_duck_typed_messages_give_adapter_error_only(data, sizes, off, names, js_names, positions, stamp, frame):
    header = SimpleNamespace(stamp=stamp, frame_id=frame)
    arr = SimpleNamespace(data=data, layout=SimpleNamespace(
        dim=[SimpleNamespace(label="", size=s, stride=t) for s, t in sizes], data_offset=off))
    out, _ = reason_of(action_chunk_from_array, arr)
    if out is not None:
        assert out.ndim == 2 and out.shape[1] == 7 and np.all(np.isfinite(out))
    points = [SimpleNamespace(positions=positions if k == 0 else data,
                              time_from_start=SimpleNamespace(sec=k, nanosec=0)) for k in range(2)]
    out, _ = reason_of(action_chunk_from_trajectory, SimpleNamespace(header=header, joint_names=names, points=points))
    if out is not None:
        assert math.isfinite(out[0]) and out[2].shape == (2, 7) and np.all(np.isfinite(out[2]))
    js = SimpleNamespace(header=header, name=js_names, position=positions, velocity=data, effort=[])
    out, _ = reason_of(joint_state_sample, js, ARM)
    if out is not None:
        assert math.isfinite(out.stamp) and out.position.shape == (6,) and np.all(np.isfinite(out.position))
    pose = SimpleNamespace(header=header, pose=SimpleNamespace(position=SimpleNamespace(
        x=positions if not isinstance(positions, list) else 0.0, y=off, z=0.0)))
    out, _ = reason_of(point_from_pose, pose, BASE)
    if out is not None:
        assert math.isfinite(out[0]) and out[1].shape == (3,) and np.all(np.isfinite(out[1]))


# ------------------------------------------------------------------ output builders
def same_after_wire(msg):
    back = deserialize_message(serialize_message(msg), type(msg))
    assert back == msg, (back, msg)  # nothing was wrapped or truncated by the C conversion


TIME_EDGES = [0.0, 5e-324, 0.49e-9, 0.5e-9, 0.9999999995, 1.0, 2.0 ** 31 - 1, 2.0 ** 31 - 1e-6, 2.0 ** 31 - 1e-9,
              2.0 ** 31, 3e9, 2.0 ** 32 + 5, 1e300, sys.float_info.max, -0.0, -1e-12]


@fuzz(400)
@given(st.one_of(st.floats(), st.floats(0, 2.0 ** 33), st.sampled_from(TIME_EDGES), st.integers(0, 2 ** 40)))
# Found by this test: 1e300 s raised OverflowError (round(inf)); 3e9 s and 2**32 + 5 s gave a
# Time whose sec does not fit int32 and wrapped on the wire (to -1294967296 s and 5 s).
@example(1e300)
@example(3e9)
@example(2.0 ** 32 + 5)
@example(2.0 ** 31 - 1e-10)  # rounds up to 2**31 s
def test_time_from_sec(t):
    out, reason = reason_of(time_from_sec, t)
    if reason is not None:
        assert reason == "bad_timing"
        assert not (math.isfinite(t) and 0.0 <= t < 2.0 ** 31 - 1e-9), t
        return
    assert math.isfinite(t) and t >= 0.0
    assert 0 <= out.sec <= INT32_MAX and 0 <= out.nanosec < 1_000_000_000
    assert abs(stamp_to_sec(out) - t) <= 0.5e-9 + 4 * math.ulp(t)
    same_after_wire(out)


def values(n: int | None = None):
    """Lists or numpy arrays (float64, float32) of n values (mostly) or of any length."""
    size = {"max_size": 10} if n is None else {"min_size": n, "max_size": n}
    return st.one_of(st.lists(mostly_finite, **size), st.lists(st.floats(-3, 3), **size).map(np.array),
                     st.lists(st.floats(-3, 3, width=32), **size).map(lambda v: np.array(v, dtype=np.float32)))


def sized_like(names):
    """A value list for these names: one per name (mostly), or any length."""
    return weighted((3, values(len(names))), (1, values()))


builder_names = st.one_of(st.lists(st.sampled_from(joint_universe), max_size=10, unique=True).map(tuple),
                          st.lists(st.sampled_from(joint_universe), max_size=10, unique=True),
                          st.lists(st.sampled_from(joint_universe), max_size=10))


@st.composite
def named_values(draw, k: int):
    """(names, k value lists sized like the names mostly); the 2nd and 3rd may also be empty."""
    names = draw(builder_names)
    return (names, *[draw(sized_like(names) if i == 0 else st.one_of(st.just([]), sized_like(names)))
                     for i in range(k)])
STAMP = Time(sec=12, nanosec=345)


def finite_floats(vs) -> bool:
    return all(math.isfinite(float(v)) for v in vs)


@fuzz(300)
@given(named_values(1))
@example((("a", "b"), [1.0]))  # Found by this test: a 2-name, 1-position command was built.
@example((("a",), [math.nan]))  # Found by this test: a NaN command was built.
@example((("a", "a"), [1.0, 2.0]))  # Found by this test: duplicate names were built.
def test_joint_command_state(case):
    names, positions = case
    out, reason = reason_of(joint_command_state, names, positions, STAMP)
    ok = len(names) == len(positions) and len(set(names)) == len(names) and finite_floats(positions)
    assert (reason is None) == ok, reason
    if not ok:
        return
    assert list(out.name) == list(names) and list(out.position) == [float(v) for v in positions]
    assert len(out.velocity) == 0 and len(out.effort) == 0 and out.header.stamp == STAMP
    same_after_wire(out)
    back = joint_state_sample(out, names)  # what we publish, we would accept
    np.testing.assert_array_equal(back.position, [float(v) for v in positions])


@fuzz(300)
@given(named_values(3))
@example((ARM, [0.0] * 6, [0.0] * 5, [0.0] * 6))  # Found by this test: 5 velocities for 6 names were built.
@example((ARM, [0.0] * 6, [math.inf] * 6, []))  # Found by this test: an infinite velocity was built.
@example((ARM, [0.0] * 6, [], []))  # nothing measured but positions: fine
def test_measured_joint_state(case):
    names, position, velocity, effort = case
    out, reason = reason_of(measured_joint_state, names, position, velocity, effort, STAMP)
    n = len(names)
    ok = (len(position) == n and len(velocity) in (0, n) and len(effort) in (0, n) and len(set(names)) == n
          and all(finite_floats(v) for v in (position, velocity, effort)))
    assert (reason is None) == ok, reason
    if ok:
        same_after_wire(out)
        back = joint_state_sample(out, names)
        np.testing.assert_array_equal(back.position, [float(v) for v in position])


@fuzz(300)
@given(values())
@example([math.nan])  # Found by this test: a NaN forward-controller command was built.
def test_joint_command_array(positions):
    out, reason = reason_of(joint_command_array, positions)
    assert (reason is None) == finite_floats(positions), reason
    if reason is None:
        assert list(out.data) == [float(v) for v in positions]
        assert out.layout.dim[0].size == out.layout.dim[0].stride == len(positions) and out.layout.data_offset == 0
        same_after_wire(out)


@fuzz(300)
@given(st.one_of(st.lists(mostly_finite, min_size=7, max_size=7), st.lists(mostly_finite, max_size=9),
                 st.lists(st.floats(-1, 1), min_size=14, max_size=14).map(lambda v: np.array(v).reshape(2, 7))))
@example([0.0] * 6)  # Found by this test: a 6-value "action" was built.
@example(np.zeros((2, 7)))  # Found by this test: a chunk escaped as TypeError.
@example([math.inf] + [0.0] * 6)  # Found by this test: a non-finite action was built.
def test_array_from_action(action):
    out, reason = reason_of(array_from_action, action)
    ok = np.ndim(action) == 1 and len(action) == 7 and finite_floats(action)
    assert (reason is None) == ok, reason
    if ok:
        same_after_wire(out)
        np.testing.assert_array_equal(action_chunk_from_array(out), [list(action)])  # round trip


@fuzz(300)
@given(frame=st.sampled_from([BASE, "world"]),
       position=st.one_of(st.lists(mostly_finite, min_size=3, max_size=3), st.lists(mostly_finite, max_size=4)),
       quat=st.one_of(st.lists(mostly_finite, min_size=4, max_size=4), st.lists(mostly_finite, max_size=5)))
@example(frame=BASE, position=[0.0, 0.0], quat=[1.0, 0.0, 0.0, 0.0])  # Found by this test: ValueError (unpacking).
@example(frame=BASE, position=[math.nan, 0.0, 0.0], quat=[1.0, 0.0, 0.0, 0.0])  # Found by this test.
def test_pose_stamped(frame, position, quat):
    out, reason = reason_of(pose_stamped, frame, position, quat, STAMP)
    ok = len(position) == 3 and len(quat) == 4 and finite_floats(position) and finite_floats(quat)
    assert (reason is None) == ok, reason
    if ok:
        same_after_wire(out)
        stamp, xyz = point_from_pose(out, frame)
        np.testing.assert_array_equal(xyz, position)
        assert [out.pose.orientation.w, out.pose.orientation.x, out.pose.orientation.y,
                out.pose.orientation.z] == quat


# ------------------------------------------------------------------ diagnostics
@fuzz(200)
@given(st.lists(st.tuples(text, st.one_of(text, st.sampled_from(["[", "[]", "[1,", "[nan, inf]", "[1,,2]", "1_0",
                                                                  "[a]", "--1", "1e999"]))), max_size=6))
def test_status_values_never_raises(pairs):
    st_msg = DiagnosticStatus(values=[KeyValue(key=k, value=v) for k, v in pairs])
    out = status_values(st_msg)
    assert set(out) == {k for k, _ in pairs}
    for v in out.values():
        assert v is None or isinstance(v, (float, str, np.ndarray))


@fuzz(200)
@given(st.dictionaries(st.text(max_size=4), st.one_of(st.floats(allow_nan=False), st.integers(-10 ** 6, 10 ** 6),
                                                     st.lists(st.floats(-1e6, 1e6), min_size=1, max_size=4)
                                                     .map(np.array)), max_size=5))
def test_diagnostic_values_round_trip(values):
    back = status_values(diagnostic_status("n", "hw", "ok", "m", values))
    for k, v in values.items():
        np.testing.assert_allclose(back[k], v, rtol=5e-6, atol=0)  # 6 significant digits


def test_the_oracles_can_fail():
    """The oracles are not vacuous: each one flags a known-bad reading."""
    assert expected_chunk([0.0] * 21, [(2, 14), (7, 7)], 0) == "wrong_size"
    assert expected_chunk([0.0] * 14, [(2, 14), (7, 7)], 0).shape == (2, 7)
    m = JointState(name=list(ARM), position=[0.0] * 5 + [math.nan])
    assert joint_state_violations(m, ARM, ()) == {"non_finite"}
    bad = JointTrajectory(points=[JointTrajectoryPoint(positions=[0.0] * 7)] * 2)
    assert trajectory_violations(bad) == {"bad_timing"}
    with pytest.raises(AssertionError):
        same_after_wire(Time(sec=3_000_000_000, nanosec=0))
