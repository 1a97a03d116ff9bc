"""actionground_node over real DDS, issue 11: running without object perception (item 1), a
late stamped chunk on its observation's timeline (item 2), and the outputs peers' drivers take
(item 6): arm-only and gripper commands, a JointTrajectory for joint_trajectory_controller, the
measured and commanded end-effector pose, and the piper_ros pairing (a `gripper` joint in
metres of stroke, config/piper_ros.yaml)."""

import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from actionground_ros.core import Change, MotionLimitChecker
from actionground_ros.core.params import load_params
from msg_adapters import status_values, time_from_sec
from node_harness import PIPER_Q, ROOT, Harness
from test_node import SimClock, arrived, instrument, outputs_matched

ACTION = [0.2, 0.4, -0.3, 0.0, 0.0, 0.0, -1.0]
CLOSE = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
REL = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


def record(h: Harness, msg_type, topic: str) -> list:
    out = []
    h.peer.create_subscription(msg_type, topic, out.append, REL)
    return out


def matched(h: Harness, *pubs) -> None:
    assert h.wait_for(lambda: all(p.get_subscription_count() > 0 for p in pubs)), "no DDS match"


@pytest.fixture
def h(request):
    harness = instrument(Harness(overrides=getattr(request, "param", None)))
    yield harness
    harness.close()


# ------------------------------------------------------------------ item 1
@pytest.mark.parametrize("h", [{"action_timeout": 10.0}], indirect=True)
def test_without_scene_poses_every_mode_moves_the_arm(h):
    h.scene = False
    h.configure_and_activate()
    outputs_matched(h)
    node = h.node
    assert node.object_position is None
    assert h.wait_for(lambda: len(h.commands) > 5)
    for mode in ("baseline", "temporal", "actionground", "actionground_el"):
        assert node.set_parameters([Parameter("mode", value=mode)])[0].successful
        n_before, executed = len(h.debug), node.counters.executed
        before = np.array(h.snapshot(h.commands)[-1][1][:6])
        h.act(ACTION)
        assert h.wait_for(lambda: len(h.debug) > n_before and node.counters.executed > executed), mode
        values = status_values(h.debug[-1])
        assert values["status"] == "ok" and "no_scene" in str(values["changes"]), (mode, values)
        assert h.wait_for(lambda: np.max(np.abs(np.array(h.commands[-1][1][:6]) - before)) > 1e-3, 3.0), mode
        code, level, message = node.sup.status()
        if mode in ("actionground", "actionground_el"):
            assert (code, level) == ("no_scene", "warn") and "Branch A off" in message
        else:
            assert code == "ok"
    c = node.counters
    assert "no_scene" not in c.rejected and c.executed == c.received == 4, c.as_dict()
    assert c.balanced()
    # /diagnostics carries it (WARN, with the code), from the node's own timer.
    assert h.wait_for(lambda: any(s.values and any(kv.key == "status" and kv.value == "no_scene" for kv in s.values)
                                  for d in list(h.diagnostics) for s in d.status), 4.0)


# ------------------------------------------------------------------ item 2
@pytest.mark.parametrize("h", [{"use_sim_time": True, "action_timeout": 0.1}], indirect=True)
def test_a_chunk_150_ms_late_executes_its_remaining_steps_in_order(h):
    clk = SimClock(h).activate()
    clk.step(2)
    node = h.node
    period = node.corrector.config.action.policy_period
    per_step = clk.ticks_per(period)
    steps = np.tile(ACTION, (8, 1))
    steps[:, 3] = 1e-3 * np.arange(8)  # each step identifiable in the debug record
    stamp = clk.t - 0.15  # the observation 150 ms ago: inference latency
    n_debug = len(h.debug)
    h.act_stamped(steps, offsets=[period * k for k in range(8)], stamp=time_from_sec(stamp))
    c = node.counters
    assert h.wait_for(lambda: c.received == 8)
    assert c.skipped_late == 3 and "stale" not in c.rejected, c.as_dict()
    clk.step(6 * per_step)
    assert c.executed == 5 and c.queued == 0 and c.balanced(), c.as_dict()
    assert h.wait_for(lambda: len(h.debug) >= n_debug + 5)
    raws = [status_values(d)["raw_action"] for d in list(h.debug)[n_debug:]]
    np.testing.assert_allclose([r[3] for r in raws], 1e-3 * np.arange(3, 8), atol=1e-9)  # once each, in order
    # Judged at the commands' stamps: a late tick of a loaded machine is a missed sample there.
    checker = MotionLimitChecker(node.corrector.envelope, node.command_period,
                                 hold_gap=node._p("max_command_gap"))
    cmds, stamps = h.stamped_commands()
    checker.check_stream([np.array(q[:6]) for q in cmds], measured=np.array(cmds[0][:6]), stamps=stamps)
    assert checker.violations == [], checker.violations[:3]


# ------------------------------------------------------------------ item 6
@pytest.mark.parametrize("h", [{"action_timeout": 10.0}], indirect=True)
def test_arm_gripper_trajectory_and_end_effector_outputs(h):
    node = h.node
    arm_cmds = record(h, Float64MultiArray, "actionground/arm_position_command")
    grip_cmds = record(h, Float64MultiArray, "actionground/gripper_command")
    trajs = record(h, JointTrajectory, "actionground/joint_trajectory")
    ee = record(h, PoseStamped, "actionground/ee_pose")
    ee_cmd = record(h, PoseStamped, "actionground/ee_pose_command")
    h.configure_and_activate()
    outputs_matched(h)
    matched(h, node.pub_arm_command, node.pub_gripper_command, node.pub_trajectory, node.pub_ee_pose,
            node.pub_ee_pose_command)
    assert h.wait_for(lambda: len(arm_cmds) > 2)
    start = len(arm_cmds) - 1
    h.act(ACTION)
    assert h.wait_for(lambda: np.max(np.abs(np.array(arm_cmds[-1].data) - arm_cmds[start].data)) > 5e-3, 5.0)
    h.act(CLOSE)  # zero motion from the measured position (the harness arm stays): back there
    closed = node.robot.gripper_range[0]
    assert h.wait_for(lambda: len(grip_cmds) > 0 and abs(grip_cmds[-1].data[0] - closed) < 1e-9, 5.0)
    # Back at rest where the zero-motion action put the target (the measured position), every form
    # carries the same, limited command.
    assert h.wait_for(lambda: len(arm_cmds) > start + 20 and np.allclose(arm_cmds[-1].data, PIPER_Q, atol=1e-6)
                      and arm_cmds[-1].data == arm_cmds[-2].data == arm_cmds[-3].data
                      and len(trajs) > 2 and trajs[-1].points[0].positions == trajs[-2].points[0].positions, 8.0)
    arm = np.array(arm_cmds[-1].data)
    assert arm.shape == (6,)  # the Piper's arm joints only: a 6-joint forward_position_controller takes it
    assert h.wait_for(lambda: np.allclose(np.array(h.commands[-1][1][:6]), arm, atol=0.0)
                      and np.allclose(np.array(h.command_arrays[-1][:6]), arm, atol=0.0))
    assert len(grip_cmds[-1].data) == 1
    t = trajs[-1]
    assert list(t.joint_names) == list(node.robot.arm_joint_names) and len(t.points) == 1
    assert np.allclose(t.points[0].positions, arm, atol=0.0) and np.allclose(t.points[0].velocities, 0.0)
    assert t.points[0].time_from_start.nanosec == 10_000_000 and t.header.stamp.sec == 0
    # The arm-only stream itself moves within the limits (the one streamer made every message).
    # It is the JointState stream's arm part, message for message, so judged at those stamps (a
    # late tick of a loaded machine is a missed sample there; the array form has no stamp).
    seq = [np.array(m.data) for m in arm_cmds[start:]]
    cmds, stamps = h.stamped_commands()
    full = [np.array(q[:6]) for q in cmds]
    at = next((o for o in range(len(full) - len(seq) + 1)
               if all(np.array_equal(full[o + i], q) for i, q in enumerate(seq))), None)
    assert at is not None, "the arm-only stream is not the JointState stream's arm part"
    checker = MotionLimitChecker(node.corrector.envelope, node.command_period,
                                 hold_gap=node._p("max_command_gap"))
    checker.check_stream(full, measured=full[0], stamps=stamps)
    assert checker.violations == [] and max(np.max(np.abs(q - seq[0])) for q in seq) > 1e-3  # it moved
    # End-effector poses against the core's forward kinematics, measured and commanded.
    sup = node.sup
    fingers = h.q[6]
    p_meas, quat_meas = sup.ee_pose(h.q[:6], fingers)
    assert h.wait_for(lambda: len(ee) > 0 and len(ee_cmd) > 0)
    m = ee[-1]
    assert m.header.frame_id == "base_link"
    np.testing.assert_allclose([m.pose.position.x, m.pose.position.y, m.pose.position.z], p_meas, atol=1e-9)
    np.testing.assert_allclose(np.abs(np.dot([m.pose.orientation.w, m.pose.orientation.x, m.pose.orientation.y,
                                              m.pose.orientation.z], quat_meas)), 1.0, atol=1e-9)
    p_cmd, _ = sup.ee_pose(arm, closed)
    assert h.wait_for(lambda: np.allclose([ee_cmd[-1].pose.position.x, ee_cmd[-1].pose.position.y,
                                           ee_cmd[-1].pose.position.z], p_cmd, atol=1e-9))
    # While the command moved, so did its end-effector pose.
    assert max(np.linalg.norm(np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z]) - p_meas)
               for m in list(ee_cmd)) > 1e-4


def test_piper_ros_pairing_speaks_its_gripper_stroke_and_joint_layout():
    pairing = load_params(ROOT / "config" / "piper_ros.yaml")
    h = instrument(Harness(overrides=dict(pairing, action_timeout=10.0)))
    try:
        node = h.node
        # piper_ros's joint_states_single: joint1..6 and `gripper` (stroke [m]), 6 velocities, 7 efforts.
        stroke = 0.04
        h.names = [f"joint{i}" for i in range(1, 7)] + ["gripper"]
        h.q = np.concatenate([PIPER_Q, [stroke]])
        h.velocity = [0.0] * 6
        h.effort = [0.0] * 7
        cmds = record(h, JointState, "/joint_states")
        h.configure_and_activate()
        assert h.wait_for(lambda: node.pub_command.get_subscription_count() > 0)
        sample = node.sup.js[0]
        np.testing.assert_allclose(sample.position[6:], [stroke / 2, -stroke / 2], atol=1e-12)  # the model's fingers
        assert node.counters.state_rejected.get("length_mismatch", 0) == 0
        assert h.wait_for(lambda: len(cmds) > 3)
        first = cmds[-1]
        assert list(first.name) == [f"joint{i}" for i in range(1, 7)] + ["gripper"]  # the 7th is the gripper
        assert len(first.velocity) == 0  # no velocities: piper_ros runs at its full speed setting
        assert first.position[6] == pytest.approx(stroke, abs=1e-12)  # holds the measured opening
        h.act(CLOSE)
        assert h.wait_for(lambda: abs(cmds[-1].position[6] - 0.0) < 1e-12, 5.0)
        h.act([0, 0, 0, 0, 0, 0, -1.0])  # open: the full stroke, 2 x 0.035 m
        assert h.wait_for(lambda: abs(cmds[-1].position[6] - 0.07) < 1e-9, 5.0)
        assert node.robot.gripper_stroke(node.robot.finger_from_stroke(0.05)) == pytest.approx(0.05)
    finally:
        h.close()


def test_panda_arm_only_command_has_seven_values_and_the_gripper_its_own():
    h = instrument(Harness(config="panda.yaml", overrides={"action_timeout": 10.0}))
    try:
        node = h.node
        h.names = [f"panda_joint{i}" for i in range(1, 8)] + ["panda_finger_joint1", "panda_finger_joint2"]
        h.q = np.array([0.0, -0.4, 0.0, -2.2, 0.0, 1.9, 0.785, 0.03, 0.03])
        h.velocity = [0.0] * 9
        h.effort = [0.0] * 9
        h.scene = False  # (the harness's poses are in the Piper's base_link)
        arm_cmds = record(h, Float64MultiArray, "actionground/arm_position_command")
        grip_cmds = record(h, Float64MultiArray, "actionground/gripper_command")
        trajs = record(h, JointTrajectory, "actionground/joint_trajectory")
        h.configure_and_activate()
        matched(h, node.pub_arm_command, node.pub_gripper_command, node.pub_trajectory)
        h.act(ACTION)
        assert h.wait_for(lambda: len(arm_cmds) > 5 and len(grip_cmds) > 0 and len(trajs) > 0)
        assert len(arm_cmds[-1].data) == 7 and len(grip_cmds[-1].data) == 1
        assert list(trajs[-1].joint_names) == [f"panda_joint{i}" for i in range(1, 8)]
        assert 0.0 <= grip_cmds[-1].data[0] <= 0.04
    finally:
        h.close()


# ------------------------------------------------------------------ action interfaces (issue 18)
def _moved(h, start: int, tol: float = 5e-3) -> bool:
    cmds = h.snapshot(h.commands)
    return len(cmds) > start and np.max(np.abs(np.array(cmds[-1][1][:6]) - np.array(cmds[start][1][:6]))) > tol


@pytest.mark.parametrize("h", [{"action.interface": "joint_absolute", "action_timeout": 10.0, "mode": "baseline"}],
                         indirect=True)
def test_a_joint_policy_s_targets_and_named_chunks_drive_the_arm(h):
    """joint_absolute over DDS: a single target as a 7-value array, then a stamped chunk whose
    joint_names are in another order (mapped by name), and one with an unknown name (rejected,
    counted bad_names)."""
    from builtin_interfaces.msg import Duration
    from trajectory_msgs.msg import JointTrajectoryPoint
    node = h.node
    h.configure_and_activate()
    assert h.wait_for(lambda: len(h.commands) > 2)
    start = len(h.commands) - 1
    target = PIPER_Q + np.array([0.1, -0.05, 0.05, 0.1, 0.0, 0.0])
    h.act(list(target) + [1.0])
    assert h.wait_for(lambda: _moved(h, start), 5.0)
    assert h.wait_for(lambda: np.allclose(h.snapshot(h.commands)[-1][1][:6], target, atol=1e-6), 5.0)
    c = node.sup.counters
    names = list(node.sup.corrector.reader.names)
    order = [6, 0, 5, 1, 4, 2, 3]
    second = PIPER_Q + np.array([-0.05, 0.0, 0.02, 0.0, 0.05, 0.1])
    values = list(second) + [1.0]
    m = JointTrajectory()
    m.joint_names = [names[i] for i in order]
    m.points = [JointTrajectoryPoint(positions=[values[i] for i in order], time_from_start=Duration(sec=0))]
    h.pub_act_stamped.publish(m)
    assert h.wait_for(lambda: np.allclose(h.snapshot(h.commands)[-1][1][:6], second, atol=1e-6), 5.0)
    bad = JointTrajectory()
    bad.joint_names = names[:6] + ["elbow"]
    bad.points = [JointTrajectoryPoint(positions=values, time_from_start=Duration(sec=0))]
    h.pub_act_stamped.publish(bad)
    assert h.wait_for(lambda: c.rejected["bad_names"] == 1)
    h.act(list(target))  # 6 values: the gripper is missing
    assert h.wait_for(lambda: c.rejected["wrong_size"] == 1)
    assert c.balanced(), c.as_dict()


@pytest.mark.parametrize("h", [{"action.interface": "ee_absolute", "action_timeout": 10.0}], indirect=True)
def test_an_absolute_pose_target_as_a_pose_stamped_moves_the_tool_there(h):
    node = h.node
    h.configure_and_activate()
    assert h.wait_for(lambda: len(h.commands) > 2)
    p0, quat = node.sup.ee_pose(PIPER_Q)
    pub = h.peer.create_publisher(PoseStamped, "policy/pose_target", QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    assert h.wait_for(lambda: pub.get_subscription_count() > 0)
    goal = np.array(p0) + np.array([0.03, -0.02, 0.02])
    m = PoseStamped()
    m.header.frame_id = "base_link"
    m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in goal)
    (m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w) = (float(v) for v in quat)
    c = node.sup.counters
    for _ in range(10):  # the policy repeats its target at its rate
        pub.publish(m)
        assert h.wait_for(lambda: len(h.commands) > 0)
        time.sleep(0.05)
    assert h.wait_for(lambda: c.executed >= 5, 5.0), c.as_dict()
    # The arm of the harness stays where it is (it does not follow): the commanded tool point moves
    # toward the goal, a step at most max_linear_speed * policy_period at a time.
    cmd = np.array(h.snapshot(h.commands)[-1][1][:6])
    p_cmd, _ = node.sup.ee_pose(cmd)
    assert np.linalg.norm(np.array(p_cmd) - goal) < np.linalg.norm(np.array(p0) - goal) - 5e-3
    m.header.frame_id = "world"
    pub.publish(m)
    assert h.wait_for(lambda: c.rejected["wrong_frame"] == 1)
    assert c.balanced(), c.as_dict()


@pytest.mark.parametrize("h", [{"action.interface": "ee_absolute", "action_timeout": 10.0}], indirect=True)
def test_a_pose_target_after_a_reset_keeps_the_gripper_closed(h):
    """docs: a pose target's gripper is at its last command. ~/reset starts a new episode of the
    corrector (no last step): on dcf8770 the next PoseStamped target then commanded the gripper
    open (gripper_open), dropping what it held. Now it keeps the command the robot last got."""
    import pinocchio as pin
    from std_srvs.srv import Trigger
    node = h.node
    h.configure_and_activate()
    assert h.wait_for(lambda: len(h.commands) > 2)
    p0, quat = node.sup.ee_pose(PIPER_Q)  # (w, x, y, z)
    rot = pin.log3(pin.Quaternion(quat[0], quat[1], quat[2], quat[3]).toRotationMatrix())
    closed = node.corrector.config.action.gripper_closed
    h.act(list(p0) + list(rot) + [closed])  # the policy closes the gripper (an object held)
    r = node.robot
    closed_finger = r.gripper_range[0] if closed > node.corrector.config.action.gripper_open else r.gripper_range[1]
    assert h.wait_for(lambda: node.sup.gripper_target is not None
                      and abs(node.sup.gripper_target - closed_finger) < 1e-9), node.sup.gripper_target
    assert node._srv_reset(Trigger.Request(), Trigger.Response()).success  # as ~/reset does
    assert node.corrector.last_gripper_command is None
    pub = h.peer.create_publisher(PoseStamped, "policy/pose_target", QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    assert h.wait_for(lambda: pub.get_subscription_count() > 0)
    m = PoseStamped()
    m.header.frame_id = "base_link"
    m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in p0)
    (m.pose.orientation.w, m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z) = (float(v) for v in quat)
    executed = node.sup.counters.executed
    pub.publish(m)
    assert h.wait_for(lambda: node.sup.counters.executed > executed), node.sup.counters.as_dict()
    assert abs(node.sup.gripper_target - closed_finger) < 1e-9, node.sup.gripper_target
    assert node.sup.counters.balanced()
