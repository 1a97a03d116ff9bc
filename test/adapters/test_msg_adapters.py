"""msg_adapters: round trips, and any malformed message gives AdapterError (never another exception)."""

import math

import numpy as np
import pytest
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import PoseStamped
from hypothesis import given, settings
from hypothesis import strategies as st
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from msg_adapters import (ACTION_NAMES, AdapterError, action_chunk_from_array, action_chunk_from_trajectory,
                          array_from_action, joint_command_array, joint_command_state, joint_state_sample,
                          point_from_pose, stamp_to_sec)

ARM = tuple(f"joint{i}" for i in range(1, 7))
GRIP = ("joint7", "joint8")
floats = st.floats(allow_nan=False, allow_infinity=False, width=64, min_value=-1e6, max_value=1e6)
any_float = st.floats(allow_nan=True, allow_infinity=True)


def chunk_msg(actions: np.ndarray) -> Float64MultiArray:
    m = Float64MultiArray()
    h = actions.shape[0]
    m.layout.dim = [MultiArrayDimension(label="step", size=h, stride=h * 7),
                    MultiArrayDimension(label="action", size=7, stride=7)]
    m.data = actions.ravel().tolist()
    return m


@settings(max_examples=200, deadline=None)
@given(st.lists(floats, min_size=7, max_size=7))
def test_single_action_round_trip(values):
    out = action_chunk_from_array(array_from_action(np.array(values)))
    assert out.shape == (1, 7)
    np.testing.assert_array_equal(out[0], values)


def test_an_action_of_another_interface_s_size_round_trips_and_the_size_is_checked():
    a = np.arange(8.0) / 10.0  # ee_absolute with a quaternion, or a 7-joint arm + gripper
    np.testing.assert_array_equal(action_chunk_from_array(array_from_action(a, 8), 8)[0], a)
    with pytest.raises(AdapterError) as err:
        array_from_action(a)  # 7 by default
    assert err.value.reason == "wrong_size"


@settings(max_examples=100, deadline=None)
@given(st.integers(1, 20).flatmap(lambda h: st.lists(floats, min_size=7 * h, max_size=7 * h)))
def test_chunk_round_trip(values):
    actions = np.array(values).reshape(-1, 7)
    np.testing.assert_array_equal(action_chunk_from_array(chunk_msg(actions)), actions)


def test_chunk_with_data_offset():
    actions = np.arange(14.0).reshape(2, 7)
    m = chunk_msg(actions)
    m.layout.data_offset = 3
    m.data = [9.0, 9.0, 9.0] + actions.ravel().tolist()
    np.testing.assert_array_equal(action_chunk_from_array(m), actions)


@pytest.mark.parametrize("size", [0, 6, 8, 14, 100])
def test_wrong_length_without_layout(size):
    m = Float64MultiArray()
    m.data = [0.1] * size
    with pytest.raises(AdapterError) as err:
        action_chunk_from_array(m)
    assert err.value.reason == "wrong_size"


@pytest.mark.parametrize("index", range(7))
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_at_every_index(index, bad):
    values = [0.1] * 7
    values[index] = bad
    m = Float64MultiArray()
    m.data = values
    with pytest.raises(AdapterError) as err:
        action_chunk_from_array(m)
    assert err.value.reason == "non_finite" and str(index) in str(err.value)


@settings(max_examples=300, deadline=None)
@given(data=st.lists(any_float, max_size=40), sizes=st.lists(st.integers(0, 50), max_size=3),
       strides=st.lists(st.integers(0, 400), max_size=3), offset=st.integers(0, 10))
def test_any_malformed_array_gives_adapter_error_only(data, sizes, strides, offset):
    m = Float64MultiArray()
    m.data = data
    m.layout.dim = [MultiArrayDimension(size=s, stride=strides[i] if i < len(strides) else 0)
                    for i, s in enumerate(sizes)]
    m.layout.data_offset = offset
    try:
        out = action_chunk_from_array(m)
    except AdapterError as exc:
        assert exc.reason in {"wrong_size", "bad_layout", "non_finite"}
        return
    assert out.ndim == 2 and out.shape[1] == 7 and np.all(np.isfinite(out))


def trajectory(actions, offsets, names=ACTION_NAMES, stamp=(5, 0), frame="base_link"):
    m = JointTrajectory()
    m.header.stamp = Time(sec=stamp[0], nanosec=stamp[1])
    m.header.frame_id = frame
    m.joint_names = list(names)
    for a, t in zip(actions, offsets):
        p = JointTrajectoryPoint()
        p.positions = list(a)
        p.time_from_start = Duration(sec=int(t), nanosec=int(round((t - int(t)) * 1e9)))
        m.points.append(p)
    return m


def test_stamped_chunk_round_trip():
    actions = np.arange(21.0).reshape(3, 7) / 10
    stamp, frame, out, offsets = action_chunk_from_trajectory(trajectory(actions, [0.0, 0.05, 0.1], stamp=(5, 250_000_000)))
    assert stamp == 5.25 and frame == "base_link"
    np.testing.assert_array_equal(out, actions)
    np.testing.assert_allclose(offsets, [0.0, 0.05, 0.1])


@pytest.mark.parametrize("mutate, reason", [
    (lambda m: setattr(m, "joint_names", ["x"] * 7), "bad_names"),
    (lambda m: setattr(m, "points", []), "wrong_size"),
    (lambda m: setattr(m.points[0], "positions", [0.0] * 6), "wrong_size"),
    (lambda m: setattr(m.points[1], "time_from_start", Duration(sec=0, nanosec=0)), "bad_timing"),
    (lambda m: setattr(m.points[1], "positions", [0.0] * 6 + [math.nan]), "non_finite"),
    (lambda m: setattr(m.header, "stamp", Time(sec=-1, nanosec=0)), "bad_timing"),
])
def test_malformed_trajectories(mutate, reason):
    m = trajectory(np.zeros((2, 7)), [0.0, 0.05])
    mutate(m)
    with pytest.raises(AdapterError) as err:
        action_chunk_from_trajectory(m)
    assert err.value.reason == reason


def joint_state(names, pos, vel=None, eff=None, stamp=(1, 500_000_000)):
    m = JointState()
    m.header.stamp = Time(sec=stamp[0], nanosec=stamp[1])
    m.name = list(names)
    m.position = list(pos)
    m.velocity = list(vel or [])
    m.effort = list(eff or [])
    return m


@settings(max_examples=150, deadline=None)
@given(st.permutations(ARM + GRIP + ("camera_tilt",)), st.lists(floats, min_size=9, max_size=9))
def test_joint_state_maps_by_name_whatever_the_order(order, values):
    truth = dict(zip(ARM + GRIP + ("camera_tilt",), values))
    m = joint_state(order, [truth[n] for n in order], [2 * truth[n] for n in order])
    s = joint_state_sample(m, ARM, GRIP)
    np.testing.assert_array_equal(s.position, [truth[n] for n in ARM + GRIP])
    np.testing.assert_array_equal(s.velocity, [2 * truth[n] for n in ARM + GRIP])
    assert s.effort is None and s.has_optional and s.stamp == 1.5


def test_joint_state_without_gripper_and_errors():
    s = joint_state_sample(joint_state(ARM, range(6)), ARM, GRIP)
    assert not s.has_optional and s.position.shape == (6,)
    cases = [
        (joint_state(ARM[:5], range(5)), "missing_joint"),
        (joint_state(ARM, range(5)), "length_mismatch"),
        (joint_state(ARM, range(6), vel=[0.0] * 3), "length_mismatch"),
        (joint_state(ARM + ("joint1",), range(7)), "duplicate_names"),
        (joint_state(ARM, [0, 0, math.nan, 0, 0, 0]), "non_finite"),
        (joint_state(ARM, range(6), eff=[0, 0, 0, 0, 0, math.inf]), "non_finite"),
    ]
    for msg, reason in cases:
        with pytest.raises(AdapterError) as err:
            joint_state_sample(msg, ARM, GRIP)
        assert err.value.reason == reason, reason
    # A NaN on a joint we do not use is not our business.
    ok = joint_state_sample(joint_state(ARM + ("camera_tilt",), list(range(6)) + [math.nan]), ARM)
    assert np.all(np.isfinite(ok.position))


@settings(max_examples=200, deadline=None)
@given(names=st.lists(st.sampled_from(ARM + GRIP + ("x",)), max_size=10),
       pos=st.lists(any_float, max_size=10), vel=st.lists(any_float, max_size=10))
def test_any_malformed_joint_state_gives_adapter_error_only(names, pos, vel):
    try:
        s = joint_state_sample(joint_state(names, pos, vel), ARM, GRIP)
    except AdapterError:
        return
    assert np.all(np.isfinite(s.position))


def test_pose_frame_checked():
    p = PoseStamped()
    p.header.frame_id = "base_link"
    p.header.stamp = Time(sec=2, nanosec=0)
    p.pose.position.x, p.pose.position.y, p.pose.position.z = 0.3, -0.1, 0.02
    stamp, xyz = point_from_pose(p, "base_link")
    assert stamp == 2.0
    np.testing.assert_array_equal(xyz, [0.3, -0.1, 0.02])
    for frame in ("", "world", "camera"):
        p.header.frame_id = frame
        with pytest.raises(AdapterError) as err:
            point_from_pose(p, "base_link")
        assert err.value.reason == "wrong_frame"
    p.header.frame_id = "base_link"
    p.pose.position.y = math.nan
    with pytest.raises(AdapterError, match="non-finite"):
        point_from_pose(p, "base_link")


def test_command_messages():
    js = joint_command_state(ARM, np.arange(6) * 0.1, Time(sec=3, nanosec=0))
    assert list(js.name) == list(ARM) and js.position[5] == pytest.approx(0.5) and stamp_to_sec(js.header.stamp) == 3
    arr = joint_command_array(np.arange(8) * 0.1)
    assert arr.layout.dim[0].size == 8 and len(arr.data) == 8


def test_case_4_wrong_types_give_a_clear_error():
    from types import SimpleNamespace
    fake = SimpleNamespace(data=["a"] * 7, layout=SimpleNamespace(dim=[], data_offset=0))
    with pytest.raises(AdapterError) as err:
        action_chunk_from_array(fake)
    assert err.value.reason == "wrong_type"
    fake = SimpleNamespace(data=[None] * 7, layout=SimpleNamespace(dim=[], data_offset=0))
    with pytest.raises(AdapterError):
        action_chunk_from_array(fake)
    with pytest.raises(TypeError):  # the typed ROS message itself refuses strings
        Float64MultiArray().data = ["a"]


def test_every_input_stamp_before_zero_is_bad_timing():
    # The message types allow sec < 0; no ROS time is negative. Found by the adversarial
    # campaign: a joint state stamped -1 s was accepted, and republishing its stamp on
    # actionground/ee_pose then raised inside the control loop and stopped the node.
    js = JointState(name=list(ARM + GRIP), position=[0.0] * 8)
    js.header.stamp = Time(sec=-1, nanosec=500_000_000)
    pose = PoseStamped()
    pose.header.frame_id = "base_link"
    pose.header.stamp = Time(sec=-3, nanosec=0)
    for call in (lambda: joint_state_sample(js, ARM, GRIP), lambda: point_from_pose(pose, "base_link")):
        with pytest.raises(AdapterError) as err:
            call()
        assert err.value.reason == "bad_timing" and "negative" in str(err.value)
    js.header.stamp = Time(sec=2**31 - 1, nanosec=999_999_999)  # rounds to 2^31 s as a float
    with pytest.raises(AdapterError) as err:
        joint_state_sample(js, ARM, GRIP)
    assert err.value.reason == "bad_timing"
    js.header.stamp = Time(sec=0, nanosec=0)  # zero stays "unstamped"
    assert joint_state_sample(js, ARM, GRIP).stamp == 0.0


@settings(max_examples=200, deadline=None)
@given(frame=st.text(max_size=20), names=st.lists(st.text(max_size=12), max_size=9),
       widths=st.lists(st.integers(0, 9), max_size=40), sec=st.integers(0, 2 ** 31 - 1))
def test_the_point_count_is_read_from_the_serialized_trajectory(frame, names, widths, sec):
    """trajectory_point_count reads the CDR prefix (header, joint_names, the points' count) of
    what rclpy serializes, whatever the strings' lengths (their padding), unicode included."""
    from rclpy.serialization import serialize_message

    from msg_adapters import trajectory_point_count
    m = JointTrajectory()
    m.header.frame_id, m.header.stamp.sec, m.joint_names = frame, sec, names
    m.points = [JointTrajectoryPoint(positions=[1.0] * w, velocities=[0.5] * (w % 3)) for w in widths]
    assert trajectory_point_count(serialize_message(m)) == len(widths)


@pytest.mark.parametrize("raw", [b"", b"\x00\x01\x00\x00", b"\x00\x01\x00\x00" + b"\xff" * 40, b"\x01" * 64, "text", None])
def test_what_is_not_a_serialized_trajectory_has_no_point_count(raw):
    from msg_adapters import trajectory_point_count
    assert trajectory_point_count(raw) is None


def test_a_joint_state_of_a_million_names_is_refused_before_any_per_name_work():
    """10^6 names cost 0.6 s in joint_state_sample on dcf8770 (in the node's control thread)."""
    import time

    from msg_adapters.convert import MAX_JOINT_STATE_NAMES
    m = JointState()
    m.name = [f"joint{i}" for i in range(1_000_000)]
    m.position = [0.0] * len(m.name)
    t0 = time.perf_counter()
    with pytest.raises(AdapterError) as exc:
        joint_state_sample(m, ["joint1", "joint2"])
    assert exc.value.reason == "wrong_size"
    assert time.perf_counter() - t0 < 0.05
    m.name, m.position = m.name[:MAX_JOINT_STATE_NAMES], m.position[:MAX_JOINT_STATE_NAMES]
    assert joint_state_sample(m, ["joint1", "joint2"]).position.tolist() == [0.0, 0.0]
