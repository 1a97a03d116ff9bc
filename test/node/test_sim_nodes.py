"""mujoco_bridge and stand_in_policy as ROS 2 nodes over real DDS (in-process, own context).

No assertion depends on how long a sleep took: the policy runs on a /clock the test owns;
"the arm held" is judged over a number of joint states the bridge published, not a duration.
"""

import json
import threading
import time

import numpy as np
import pytest
import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

pytest.importorskip("mujoco")

from actionground_ros.nodes.mujoco_bridge import MujocoBridge  # noqa: E402
from actionground_ros.nodes.runtime import SpinThread  # noqa: E402
from actionground_ros.nodes.stand_in_policy import StandInPolicy  # noqa: E402
from actionground_ros.core import RobotModel  # noqa: E402
from node_harness import ROOT  # noqa: E402
from actionground_ros.sim.scene import get_layout  # noqa: E402
from msg_adapters import status_values  # noqa: E402
from waiting import wait_until  # noqa: E402

ARM = [f"joint{i}" for i in range(1, 7)]
REL = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


class Rig:
    """A node under test and a peer, each on its own executor thread, on a private context."""

    def __init__(self, make):
        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.node = make(self.ctx)
        self.peer = rclpy.create_node("test_peer", context=self.ctx)
        self.lock = threading.Lock()
        self.executors = []
        for n in (self.node, self.peer):
            ex = SingleThreadedExecutor(context=self.ctx)
            ex.add_node(n)
            self.executors.append(SpinThread(ex).start())

    def record(self, cls, topic, qos=REL):
        out = []
        self.peer.create_subscription(cls, topic, lambda m: out.append((time.monotonic(), m)), qos)
        return out

    def call(self, name, timeout=5.0):
        cli = self.peer.create_client(Trigger, name)
        assert cli.wait_for_service(timeout_sec=timeout), name
        fut = cli.call_async(Trigger.Request())
        deadline = time.monotonic() + timeout
        while not fut.done() and time.monotonic() < deadline:
            time.sleep(0.01)
        return fut.result()

    def close(self):
        if hasattr(self.node, "shutdown"):
            self.node.shutdown()
        for spin in self.executors:
            spin.stop()
        self.node.destroy_node()
        self.peer.destroy_node()
        rclpy.shutdown(context=self.ctx)


def wait(pred, timeout=5.0):
    return wait_until(pred, timeout, poll=0.01)


@pytest.fixture
def bridge(request):
    extra = getattr(request, "param", {})
    r = Rig(lambda ctx: MujocoBridge(context=ctx, parameter_overrides=[
        Parameter("layout", value=1), Parameter("seed", value=2)] + [Parameter(k, value=v) for k, v in extra.items()]))
    yield r
    r.close()


def test_bridge_publishes_joint_states_with_effort_poses_and_clock(bridge):
    js = bridge.record(JointState, "joint_states_single", QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT))
    clock = bridge.record(Clock, "/clock", 10)
    obj = bridge.record(PoseStamped, "scene/object_pose", 10)
    tgt = bridge.record(PoseStamped, "scene/target_pose", 10)
    assert wait(lambda: len(js) > 50 and len(obj) > 3 and len(tgt) > 3 and len(clock) > 50)
    m = js[-1][1]
    assert list(m.name[:6]) == ARM and len(m.name) == len(m.position) == len(m.velocity) == len(m.effort)
    assert np.all(np.isfinite(m.effort)) and np.abs(m.effort[:6]).max() > 0.1  # gravity is carried
    stamps = [x.header.stamp.sec + 1e-9 * x.header.stamp.nanosec for _, x in js]
    assert np.all(np.diff(stamps) > 0)  # sim time, 5 ms apart at 200 Hz
    assert np.median(np.diff(stamps)) == pytest.approx(0.005, abs=1e-9)
    ct = [c.clock.sec + 1e-9 * c.clock.nanosec for _, c in clock]
    assert np.all(np.diff(ct) >= 0)
    assert obj[-1][1].header.frame_id == "base_link"
    lay = get_layout("piper", 1)
    p = obj[-1][1].pose.position
    assert np.hypot(p.x - lay.object_xy[0], p.y - lay.object_xy[1]) < 0.03  # layout (with its jitter)


@pytest.mark.parametrize("bridge", [{"monitor_limits": False}], indirect=True)  # a 0.1 rad step on purpose
def test_bridge_follows_commands_by_name_and_rejects_bad_ones(bridge):
    js = bridge.record(JointState, "joint_states_single", QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT))
    pub = bridge.peer.create_publisher(JointState, "actionground/joint_command", REL)
    assert wait(lambda: len(js) > 5 and pub.get_subscription_count() > 0)
    q0 = np.array(js[-1][1].position[:6])
    goal = q0 + np.array([0.1, 0.0, 0.0, 0.0, 0.05, 0.0])
    cmd = JointState(name=list(reversed(ARM)), position=list(reversed(goal.tolist())))  # order by name
    for _ in range(40):
        pub.publish(cmd)
        time.sleep(0.02)  # paces the stream (the monitor is off: no gap check); nothing depends on its length
    assert wait(lambda: np.abs(np.array(js[-1][1].position[:6]) - goal).max() < 5e-3, 10.0)
    n_ok = bridge.node.counters["commands"]
    bad = JointState(name=ARM, position=[float("nan")] + goal.tolist()[1:])
    beyond = JointState(name=ARM, position=[10.0] + goal.tolist()[1:])
    short = JointState(name=ARM[:5], position=goal.tolist()[:5])
    wide_gripper = JointState(name=ARM + ["joint7"], position=goal.tolist() + [0.05])  # opening is 0..0.035 m
    for m in (bad, beyond, short, wide_gripper):
        pub.publish(m)
    assert wait(lambda: bridge.node.counters["rejected"] == 4)
    assert bridge.node.rejected == {"non_finite": 1, "beyond_limits": 1, "missing_joint": 1,
                                    "gripper_beyond_range": 1}
    assert bridge.node.counters["commands"] == n_ok
    n = len(js)
    assert wait(lambda: len(js) >= n + 40)  # 0.2 s of simulated motion after the rejections
    held = np.array([m.position[:6] for _, m in js[n:]])
    assert np.abs(held - goal).max() < 5e-3  # held the last good command
    assert bridge.node.fatal is None and bridge.node._thread.is_alive()  # and the physics runs on


def test_bridge_limit_monitor_faults_on_a_jump_and_reset_clears_it(bridge):
    js = bridge.record(JointState, "joint_states_single", QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT))
    pub = bridge.peer.create_publisher(JointState, "actionground/joint_command", REL)
    assert wait(lambda: len(js) > 5 and pub.get_subscription_count() > 0)
    q0 = np.array(js[-1][1].position[:6])

    def command(q, t):  # one at a time: the bridge's queue is 10 deep
        n = bridge.node.counters["commands"] + bridge.node.counters["rejected"]
        m = JointState(name=ARM, position=[float(v) for v in q])
        m.header.stamp.sec, m.header.stamp.nanosec = int(t), int(round((t - int(t)) * 1e9))
        pub.publish(m)
        assert wait(lambda: bridge.node.counters["commands"] + bridge.node.counters["rejected"] > n)

    t0 = 100.0
    for k in range(20):  # a stream from the measured position at 0.2 rad/s on joint 1: accepted
        command(q0 + np.array([0.001 * k, 0, 0, 0, 0, 0]), t0 + 0.005 * k)
    assert wait(lambda: bridge.node.counters["commands"] == 20), bridge.node.rejected
    command(q0 + np.array([0.3, 0, 0, 0, 0, 0]), t0 + 0.005 * 20)  # 0.28 rad in 5 ms: 56 rad/s
    assert wait(lambda: bridge.node.rejected.get("limit_violation") == 1), bridge.node.rejected
    assert "joint 1" in bridge.node.monitor_fault
    command(q0 + np.array([0.019, 0, 0, 0, 0, 0]), t0 + 0.005 * 21)  # even a good one now: the arm faulted
    assert wait(lambda: bridge.node.rejected.get("monitor_fault") == 1)
    assert bridge.call("mujoco_bridge/reset").success
    assert bridge.node.monitor_fault is None
    assert wait(lambda: len(js) > 30)
    command(np.array(js[-1][1].position[:6]) + 0.2, t0 + 1.0)  # a stream must start where the arm is
    assert wait(lambda: bridge.node.rejected.get("limit_violation") == 2), bridge.node.rejected


def test_bridge_reset_places_the_layout_and_status_reports_it(bridge):
    obj = bridge.record(PoseStamped, "scene/object_pose", 10)
    clock = bridge.record(Clock, "/clock", 10)
    assert wait(lambda: len(clock) > 20)
    bridge.node.set_parameters([Parameter("layout", value=4), Parameter("seed", value=0)])
    res = bridge.call("mujoco_bridge/reset")
    assert res.success and json.loads(res.message)["layout"] == 4
    n_clock = len(clock)
    lay = get_layout("piper", 4)
    bridge.node.set_parameters([Parameter("layout", value=7)])  # for the next reset, not this episode
    status = json.loads(bridge.call("mujoco_bridge/status").message)
    assert status["layout"] == 4 and status["success"] is False and status["warnings"] == 0
    assert np.hypot(*(np.array(status["object_position"][:2]) - lay.object_xy)) < 0.03
    assert np.hypot(*(np.array(status["target_position"][:2]) - lay.target_xy)) < 0.03
    n_obj = len(obj)
    assert wait(lambda: any(np.hypot(m.pose.position.x - lay.object_xy[0],
                                     m.pose.position.y - lay.object_xy[1]) < 0.03 for _, m in obj[n_obj:]))
    # sim time keeps running across the reset: stamps never go back
    assert wait(lambda: len(clock) > n_clock + 20)
    ct = [c.clock.sec + 1e-9 * c.clock.nanosec for _, c in clock]
    assert np.all(np.diff(ct) > 0) and status["episode_time"] < status["time"]


def test_bridge_refuses_a_physics_step_that_does_not_divide_the_period():
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        with pytest.raises(ValueError, match="physics_dt = 0.0015: must divide the robot period"):
            MujocoBridge(context=ctx, parameter_overrides=[Parameter("physics_dt", value=0.0015)])
    finally:
        rclpy.shutdown(context=ctx)


def test_bridge_reports_every_bad_parameter_at_once():
    # One ConfigError naming each parameter (a choice, a range, a type, a typo), not the first only.
    from actionground_ros.core import ConfigError

    ctx = Context()
    rclpy.init(context=ctx)
    try:
        with pytest.raises(ConfigError) as err:
            MujocoBridge(context=ctx, parameter_overrides=[
                Parameter("actuator", value="velocity"), Parameter("layout", value=12),
                Parameter("seed", value="one"), Parameter("pose_decimaton", value=2)])
    finally:
        rclpy.shutdown(context=ctx)
    assert [i.parameter for i in err.value.issues] == ["layout", "seed", "pose_decimaton", "actuator"]
    assert "choose one of position, torque" in str(err.value) and "unknown parameter" in str(err.value)


def test_bridge_builds_its_plant_with_the_armature_of_the_nodes_params_file(tmp_path):
    # Issue 22, item 7: the plant took the built-in default whatever dynamics.armature the node had.
    import yaml

    from actionground_ros.core.params import load_params

    params = load_params(ROOT / "config" / "piper.yaml")
    assert params["dynamics.armature"] == "menagerie"
    params["dynamics.armature"] = "robosuite"
    path = tmp_path / "piper_robosuite.yaml"
    path.write_text(yaml.safe_dump({"actionground_node": {"ros__parameters": params}}))
    want = RobotModel.piper(armature="robosuite").armature
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        for file, expected in ((str(path), want), ("", RobotModel.piper().armature)):
            node = MujocoBridge(context=ctx, parameter_overrides=[Parameter("node_params_file", value=file)])
            try:
                model = node.sim.model
                got = {j: float(model.dof_armature[model.jnt_dofadr[model.joint(j).id]]) for j in expected}
                assert got == pytest.approx(expected) and node.robot.armature == pytest.approx(expected)
            finally:
                node.shutdown()  # (its physics thread first: it must not outlive the node)
                node.destroy_node()
        assert want != RobotModel.piper().armature
        with pytest.raises(ValueError, match="is for robot 'panda'"):
            MujocoBridge(context=ctx, parameter_overrides=[Parameter("node_params_file", value=str(ROOT / "config" / "panda.yaml"))])
    finally:
        rclpy.shutdown(context=ctx)


@pytest.fixture
def policy():
    r = Rig(lambda ctx: StandInPolicy(context=ctx, parameter_overrides=[
        Parameter("failures", value="noise=0.2"), Parameter("seed", value=5), Parameter("use_sim_time", value=True)]))
    yield r
    r.close()


class PolicyClock:
    """/clock owned by the test (the policy runs with use_sim_time): its timer is due once per
    policy period the test advances, and only then. Each new time is published once the policy
    took the last one; running, the policy's step for it is waited for."""

    def __init__(self, rig: Rig, t0: float = 10.0):
        self.node = rig.node
        self.pub = rig.peer.create_publisher(Clock, "/clock", 10)
        self.period_ns = int(round(float(self.node.p["policy_period"]) * 1e9))
        self.ns = int(round(t0 * 1e9))
        assert self.ns % self.period_ns == 0  # on the timer's grid (it started at time 0)
        assert wait(lambda: self.pub.get_subscription_count() > 0)
        self._publish()

    def _publish(self) -> None:
        self.pub.publish(Clock(clock=Time(sec=self.ns // 10**9, nanosec=self.ns % 10**9)))
        # Taken: the tick it makes due is handled before any later service request (rclpy's
        # executor takes ready timers first), so ~/start cannot overtake it.
        assert wait(lambda: self.node.get_clock().now().nanoseconds == self.ns), "the policy did not take /clock"

    def advance(self, periods: int = 1) -> None:
        for _ in range(periods):
            steps = self.node.steps
            self.ns += self.period_ns
            self._publish()
            if self.node.running:
                assert wait(lambda: self.node.steps == steps + 1), (self.node.steps, steps)


def _steps(status) -> list:
    return [int(status_values(m)["step"]) for _, m in list(status)]


def _observe(rig, stop):
    js = rig.peer.create_publisher(JointState, "joint_states_single", 10)
    obj = rig.peer.create_publisher(PoseStamped, "scene/object_pose", 10)
    tgt = rig.peer.create_publisher(PoseStamped, "scene/target_pose", 10)

    def pose(x, y, z):
        m = PoseStamped()
        m.header.frame_id = "base_link"
        m.pose.position.x, m.pose.position.y, m.pose.position.z = x, y, z
        m.pose.orientation.w = 1.0
        return m

    while not stop.is_set():
        js.publish(JointState(name=ARM, position=[0.0, 1.3, -0.9, 0.0, 1.0, 0.0]))
        obj.publish(pose(0.30, 0.08, 0.0175))
        tgt.publish(pose(0.24, -0.12, 0.005))
        time.sleep(0.01)


def test_policy_publishes_seeded_actions_only_when_started(policy):
    actions = policy.record(Float64MultiArray, "policy/action")
    status = policy.record(DiagnosticStatus, "stand_in_policy/status")
    stop = threading.Event()
    observer = threading.Thread(target=_observe, args=(policy, stop), daemon=True)
    observer.start()
    node = policy.node
    try:
        clock = PolicyClock(policy)
        assert wait(lambda: node._q is not None and node._object is not None and node._target is not None)
        clock.advance(6)  # observations in hand, periods passing: not started
        assert node.steps == 0
        assert policy.call("stand_in_policy/start").success
        clock.advance(10)
        assert node.steps == 10  # one action per policy period (20 Hz) of the node's clock
        assert wait(lambda: len(actions) == 10 and len(status) == 10)
        # Numbered from 1: none before ~/start (a policy node never acts on its own by default).
        assert _steps(status) == list(range(1, 11))
        first = np.array([list(m.data) for _, m in actions[:5]])
        assert first.shape == (5, 7) and np.all(np.abs(first[:, :6]) <= 1.0)  # policy units, noise included
        assert status[-1][1].message == "noise0.2"
        # reset re-seeds: the same observations give the same actions again
        assert policy.call("stand_in_policy/reset").success
        clock.advance(6)  # reset stops publishing until ~/start
        assert policy.call("stand_in_policy/start").success
        clock.advance(5)
        assert node.steps == 5  # counted from the reset: nothing was published before this ~/start
        assert wait(lambda: len(actions) == 15 and len(status) == 15)
        assert _steps(status)[10:] == [1, 2, 3, 4, 5]
        again = np.array([list(m.data) for _, m in actions[10:15]])
        assert np.allclose(again, first)
    finally:
        stop.set()
        observer.join(2.0)


def test_policy_refuses_a_bad_failure_spec_with_the_reason(policy):
    res = policy.node.set_parameters([Parameter("failures", value="nois=0.2")])
    assert not res[0].successful and "nois" in res[0].reason
    assert policy.node.p["failures"] == "noise=0.2"


def test_policy_speaks_the_action_interface_it_is_given(policy):
    """``action_interface`` (applied at ~/reset): the same seeded plan, published as the exact
    conversion at the measured joint state, with the interface's size (sim/interface_out.py)."""
    from actionground_ros.sim.interface_out import ActionConverter

    actions = policy.record(Float64MultiArray, "policy/action")
    status = policy.record(DiagnosticStatus, "stand_in_policy/status")
    stop = threading.Event()
    observer = threading.Thread(target=_observe, args=(policy, stop), daemon=True)
    observer.start()
    node = policy.node
    q = np.array([0.0, 1.3, -0.9, 0.0, 1.0, 0.0])  # what _observe publishes
    try:
        clock = PolicyClock(policy)
        assert wait(lambda: node._q is not None and node._object is not None and node._target is not None)
        assert policy.call("stand_in_policy/start").success
        clock.advance(4)
        assert wait(lambda: len(actions) == 4)
        plan = np.array([list(m.data) for _, m in actions])  # ee_delta_normalized: the plan itself
        assert plan.shape == (4, 7) and status_values(status[-1][1])["interface"] == "ee_delta_normalized"
        for interface, fmt, size in (("joint_absolute", "rotvec", 7), ("ee_absolute", "quaternion", 8),
                                     ("joint_velocity", "rotvec", 7), ("ee_delta", "rotvec", 7)):
            res = node.set_parameters([Parameter("action_interface", value=interface),
                                       Parameter("rotation_format", value=fmt)])
            assert all(r.successful for r in res)
            reset = policy.call("stand_in_policy/reset")
            assert reset.success and f"{interface}" in reset.message and f"{size} values" in reset.message
            n0 = len(actions)
            assert policy.call("stand_in_policy/start").success
            clock.advance(4)
            assert wait(lambda: len(actions) == n0 + 4)
            got = np.array([list(m.data) for _, m in actions[n0:]])
            conv = ActionConverter(node.robot, interface, fmt)
            expected = np.array([conv.convert(a, q) for a in plan])
            assert got.shape == (4, size), (interface, got.shape)
            np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12, err_msg=interface)
            assert wait(lambda: status_values(status[-1][1])["interface"] == interface)
        res = node.set_parameters([Parameter("action_interface", value="joint_abs")])
        assert not res[0].successful and "choose one of" in res[0].reason and node.p["action_interface"] == "ee_delta"
    finally:
        stop.set()
        observer.join(2.0)
