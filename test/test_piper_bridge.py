"""piper_can_bridge over real DDS and python-can's virtual bus with the simulated Piper.

End to end: actionground_node -> piper_can_bridge -> simulated Piper -> joint_states back.
A recorder Bus on the same virtual channel sees every frame the bridge emits.
"""

import itertools
import threading
import time

import can
import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from actionground_ros.core import RobotModel
from actionground_ros.core.params import load_params
from actionground_ros.nodes.actionground_node import ActionGroundNode
from actionground_ros.nodes.piper_can_bridge import PiperCanBridge
from actionground_ros.piper import codec
from actionground_ros.piper import protocol as P
from node_harness import ROOT
from waiting import wait_until

_channels = itertools.count()
ENV = RobotModel.piper().envelope()
JOINT_IDS = (P.JOINT_CTRL_12, P.JOINT_CTRL_34, P.JOINT_CTRL_56)


class Rig:
    def __init__(self, with_node: bool = False, **bridge_params):
        self.channel = f"bridge_test_{next(_channels)}"
        self.ctx = Context()
        rclpy.init(context=self.ctx)
        # A lenient feedback fault timeout: the simulated arm is a thread of this test process
        # and can stall for 0.1 s on a loaded CI machine. The 0.1 s bound itself is checked with
        # a manual clock in test_piper_driver.py; the loss tests here wait long enough for 0.5 s.
        params = dict(simulated=True, channel=self.channel, autostart=False, fault_timeout=0.5)
        params.update(bridge_params)
        self.bridge = PiperCanBridge(context=self.ctx,
                                     parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
        self.nodes = [self.bridge]
        self.node = None
        if with_node:
            p = load_params(ROOT / "config" / "piper.yaml")
            p.update(autostart=False, action_timeout=2.0, joint_state_fault_timeout=2.0,
                     joint_state_hold_periods=40)
            self.node = ActionGroundNode(context=self.ctx, parameter_overrides=[
                Parameter(k, value=list(v) if isinstance(v, tuple) else v) for k, v in p.items()])
            self.nodes.append(self.node)
        self.peer = rclpy.create_node("bridge_test_peer", context=self.ctx)
        self.nodes.append(self.peer)
        self.states = []
        self.peer.create_subscription(JointState, "joint_states_single", lambda m: self.states.append(list(m.position)), 10)
        self.pub_cmd = self.peer.create_publisher(JointState, "actionground/joint_command", 10)
        self.executors = []
        for n in self.nodes:
            ex = SingleThreadedExecutor(context=self.ctx)
            ex.add_node(n)
            threading.Thread(target=ex.spin, daemon=True).start()
            self.executors.append(ex)
        self.recorder = None

    def start(self):
        assert self.bridge.trigger_configure() == TransitionCallbackReturn.SUCCESS
        self.recorder = can.Bus(interface="virtual", channel=self.channel)
        self.frames = []
        self._rec_stop = threading.Event()

        def record():
            while not self._rec_stop.is_set():
                m = self.recorder.recv(timeout=0.01)
                if m is not None and m.arbitration_id < 0x200 or (m is not None and m.arbitration_id == P.MOTOR_ENABLE):
                    self.frames.append((time.monotonic(), m))

        self._rec = threading.Thread(target=record, daemon=True)
        self._rec.start()
        assert self.bridge.trigger_activate() == TransitionCallbackReturn.SUCCESS
        # DDS discovery: commands published before the match would be lost.
        assert wait(lambda: self.pub_cmd.get_subscription_count() > 0, 5.0)
        return self

    def command(self, q, finger=0.02):
        m = JointState()
        m.name = [f"joint{i}" for i in range(1, 9)]
        m.position = [float(v) for v in q] + [finger, -finger]
        self.pub_cmd.publish(m)

    def joint_frames(self):
        return [(t, m) for t, m in list(self.frames) if m.arbitration_id in JOINT_IDS]

    def close(self):
        if self.recorder is not None:
            self._rec_stop.set()
            self._rec.join()
            self.recorder.shutdown()
        for ex in self.executors:
            ex.shutdown(timeout_sec=2.0)
        self.bridge._close()
        for n in self.nodes:
            n.destroy_node()
        rclpy.shutdown(context=self.ctx)


def wait(pred, timeout=3.0):
    return wait_until(pred, timeout)


@pytest.fixture
def rig():
    r = Rig().start()
    yield r
    r.close()


def decode_sets(frames):
    """Joint command sets [rad] from recorded 0x155-0x157 frames, in order."""
    q, out = [None] * 6, []
    for _, m in frames:
        cmd = codec.decode_message(m)
        q[2 * cmd.index: 2 * cmd.index + 2] = cmd.angles
        if cmd.index == 2 and None not in q:
            out.append(list(q))
    return np.array(out)


def test_case_47_activate_enables_at_the_measured_position(rig):
    st = rig.bridge.sim.state()
    assert all(st.enabled)
    first = decode_sets(rig.joint_frames()[:3])[0]
    np.testing.assert_allclose(first, (0.0, 1.3, -0.9, 0.0, 1.0, 0.0), atol=1e-5)
    assert wait(lambda: len(rig.states) > 5)


def test_end_to_end_the_arm_follows_actionground_node():
    r = Rig(with_node=True).start()
    stop = threading.Event()
    try:
        obj = r.peer.create_publisher(PoseStamped, "scene/object_pose", 10)
        tgt = r.peer.create_publisher(PoseStamped, "scene/target_pose", 10)
        act = r.peer.create_publisher(Float64MultiArray, "policy/action", 10)
        def scene():  # perception stand-in: object and target poses at 50 Hz
            while not stop.is_set():
                for pub, xyz in ((obj, (0.3, 0.08, 0.0)), (tgt, (0.24, -0.12, 0.0))):
                    p = PoseStamped()
                    p.header.frame_id = "base_link"
                    p.pose.position.x, p.pose.position.y, p.pose.position.z = xyz
                    pub.publish(p)
                time.sleep(0.02)

        threading.Thread(target=scene, daemon=True).start()
        assert r.node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert wait(lambda: r.node._object is not None and r.node._target is not None)
        assert r.node.trigger_activate() == TransitionCallbackReturn.SUCCESS
        assert wait(lambda: act.get_subscription_count() > 0, 5.0)
        for _ in range(10):
            m = Float64MultiArray()
            m.data = [0.3, 0.3, -0.2, 0.0, 0.0, 0.0, -1.0]
            act.publish(m)
            time.sleep(0.05)
        target = lambda: r.node.streamer.target  # noqa: E731
        assert wait(lambda: np.abs(np.array(r.bridge.sim.state().q) - target()).max() < 2e-3, 10.0), (
            f"sim q {r.bridge.sim.state().q}, node target {target()}, node {r.node.status_code()} "
            f"{r.node.counters.as_dict()}, bridge fault {r.bridge.fault} estop {r.bridge.estopped} {r.bridge.counters}")
        assert np.abs(np.array(r.states[-1][:6]) - target()).max() < 5e-3  # joint_states back
        assert r.node.counters.executed >= 9 and r.bridge.fault is None
    finally:
        stop.set()
        time.sleep(0.05)
        r.close()


def test_never_emits_a_frame_outside_the_envelope_under_random_commands(rig):
    rng = np.random.default_rng(0)
    t_end = time.monotonic() + 1.5
    while time.monotonic() < t_end:
        rig.command(rng.uniform(-4.0, 4.0, 6))  # far outside the limits, jumping every cycle
        time.sleep(0.005)
    sets = decode_sets(rig.joint_frames())
    assert len(sets) > 100
    tol = 1e-5  # 0.001 deg rounding on the wire
    assert np.all(sets >= ENV.lower - tol) and np.all(sets <= ENV.upper + tol)
    step = np.abs(np.diff(sets, axis=0))
    assert np.all(step <= ENV.velocity * (1.0 / 200.0) + tol)  # the bridge's own rate limit


def test_command_watchdog_holds_then_damped_estop():
    r = Rig(command_hold_timeout=0.1, command_estop_timeout=0.4).start()
    try:
        for _ in range(20):
            r.command((0.05, 1.3, -0.9, 0.0, 1.0, 0.0))
            time.sleep(0.005)
        assert wait(lambda: r.bridge.counters["commands"] > 0)
        assert wait(lambda: r.bridge.counters["holds"] >= 1, 1.0)
        assert wait(lambda: r.bridge.estopped, 1.0)
        estops = lambda: [m for _, m in list(r.frames) if m.arbitration_id == P.MOTION_CTRL_1]  # noqa: E731
        assert wait(lambda: len(estops()) > 0)
        assert all(bytes(m.data)[0] == 0x01 for m in estops())  # never 0x02
        assert wait(lambda: r.bridge.sim.state().arm_status == P.ArmStatusCode.EMERGENCY_STOP
                    if hasattr(P.ArmStatusCode, "EMERGENCY_STOP") else r.bridge.sim.state().arm_status == 0x01)
        n = len(r.joint_frames())
        time.sleep(0.1)
        assert len(r.joint_frames()) == n  # no commands after the e-stop
    finally:
        r.close()


def test_case_41_feedback_loss_stops_commanding(rig):
    rig.bridge.sim.drop_feedback()
    assert wait(lambda: rig.bridge.fault is not None, 1.0)
    assert "feedback" in rig.bridge.fault
    n = len(rig.joint_frames())
    time.sleep(0.1)
    assert len(rig.joint_frames()) == n


def test_case_45_arm_status_error_stops_commanding(rig):
    rig.bridge.sim.set_arm_status(0x07)  # collision
    assert wait(lambda: rig.bridge.fault is not None, 1.0)
    assert "arm status" in rig.bridge.fault


def test_case_40_bus_off_is_a_fault(rig):
    rig.bridge.sim.bus_off()
    assert wait(lambda: rig.bridge.fault is not None, 1.0)


def test_estop_and_resume_services(rig):
    res = rig.bridge._srv_estop(Trigger.Request(), Trigger.Response())
    assert res.success and rig.bridge.estopped
    assert wait(lambda: any(m.arbitration_id == P.MOTION_CTRL_1 and bytes(m.data)[0] == 0x01 for _, m in rig.frames))
    res = rig.bridge._srv_resume(Trigger.Request(), Trigger.Response())
    assert res.success, res.message
    assert not rig.bridge.estopped
    assert wait(lambda: all(rig.bridge.sim.state().enabled))
    resets = [m for _, m in list(rig.frames) if m.arbitration_id == P.MOTION_CTRL_1 and bytes(m.data)[0] == 0x02]
    assert len(resets) == 1  # the reset is only ever sent by an explicit resume


def test_case_38_configure_fails_without_the_interface():
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        b = PiperCanBridge(context=ctx, parameter_overrides=[Parameter("autostart", value=False),
                                                             Parameter("channel", value="ag_no_such_can7")])
        assert b.trigger_configure() == TransitionCallbackReturn.FAILURE
        b.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


def test_case_49_corrupt_firmware_limits_refuse_activation():
    r = Rig()
    try:
        assert r.bridge.trigger_configure() == TransitionCallbackReturn.SUCCESS
        r.bridge.sim.max_acc = 50.0  # 0x47C now reports 50 rad/s^2 (> the 5 rad/s^2 firmware maximum)
        assert r.bridge.trigger_activate() == TransitionCallbackReturn.FAILURE
        assert r.bridge.lifecycle_state() == "inactive"
        assert not any(r.bridge.sim.state().enabled)  # never enabled
    finally:
        r.close()
