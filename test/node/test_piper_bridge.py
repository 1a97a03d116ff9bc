"""piper_can_bridge over real DDS and python-can's virtual bus with the simulated Piper.

End to end: actionground_node -> piper_can_bridge -> simulated Piper -> joint_states back.
A recorder Bus on the same virtual channel sees every frame the bridge emits. "Nothing more was
sent" is judged after the recorder synced (Rig.sync) and the bridge ran N more command cycles
(counted), not after a sleep.
"""

import re
import threading
import time

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.context import Context
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from actionground_ros.nodes.piper_can_bridge import PiperCanBridge
from actionground_ros.piper import protocol as P
from piper_rig import ENV, Rig, decode_sets, wait

pytestmark = pytest.mark.slow  # among the longest DDS tests (-m "not slow" skips it)


def counted(r: Rig) -> Rig:
    """``r.ticks``: command cycles the bridge ran (its timer is made at configure: wrap before)."""
    ticks = [0]
    tick = r.bridge._on_tick

    def on_tick():
        try:
            tick()
        finally:
            ticks[0] += 1

    r.bridge._on_tick = on_tick
    r.ticks = ticks
    return r


def wait_cycles(r: Rig, n: int) -> None:
    """A bounded observation: the bridge ran ``n`` more command cycles."""
    goal = r.ticks[0] + n
    assert wait(lambda: r.ticks[0] >= goal, 5.0), f"the bridge did not run {n} more cycles"


@pytest.fixture
def rig():
    r = counted(Rig()).start()
    yield r
    r.close()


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

        scene_thread = threading.Thread(target=scene, daemon=True)
        scene_thread.start()
        assert r.node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert wait(lambda: r.node.object_position is not None and r.node.target_position is not None)
        assert r.node.trigger_activate() == TransitionCallbackReturn.SUCCESS
        assert wait(lambda: act.get_subscription_count() > 0, 5.0)
        c = r.node.counters
        for i in range(10):  # each action once the last one reached a control tick (none superseded)
            m = Float64MultiArray()
            m.data = [0.3, 0.3, -0.2, 0.0, 0.0, 0.0, -1.0]
            act.publish(m)
            # balanced() first: the node counts an action received before it refines it (ms),
            # and read in that window pending was still 0: the next action went out before a
            # tick took this one, and under load it was superseded (2-3 of 10, two CPU hogs).
            assert wait(lambda: c.received == i + 1 and c.balanced() and c.pending == 0, 5.0), c.as_dict()
        target = lambda: r.node.streamer.target  # noqa: E731
        assert wait(lambda: np.abs(np.array(r.bridge.sim.state().q) - target()).max() < 2e-3, 10.0), (
            f"sim q {r.bridge.sim.state().q}, node target {target()}, node {r.node.status_code()} "
            f"{r.node.counters.as_dict()}, bridge fault {r.bridge.fault} estop {r.bridge.estopped} {r.bridge.counters}")
        # joint_states back: the published feedback follows the arm (waited for: on a loaded
        # machine the last recorded message can trail the arm's state by a few periods)
        assert wait(lambda: np.abs(np.array(r.states[-1][:6]) - target()).max() < 5e-3, 5.0), r.states[-1]
        assert r.node.counters.executed >= 9 and r.bridge.fault is None, (r.node.counters.as_dict(), r.bridge.fault)
    finally:
        stop.set()
        scene_thread.join(2.0)
        r.close()


def test_never_emits_a_frame_outside_the_envelope_under_random_commands():
    # Watchdogs out of the way (not under test here): a stalled publisher must not turn the
    # random stream into a hold or an e-stop, nor a stalled simulated arm (a thread of this
    # process: at load 13 its feedback paused past 0.5 s) into a feedback-loss fault.
    rig = Rig(command_hold_timeout=5.0, command_estop_timeout=10.0, fault_timeout=5.0).start()
    try:
        rng = np.random.default_rng(0)
        c = rig.bridge.counters
        for _ in range(300):  # far outside the limits, a new one for every command cycle
            n_cmd, n_sets = c["commands"], c["sent_sets"]
            rig.command(rng.uniform(-4.0, 4.0, 6))
            assert wait(lambda: c["commands"] > n_cmd and c["sent_sets"] > n_sets, 5.0), c
        sets = decode_sets(rig.joint_frames(sync=True))
    finally:
        rig.close()
    assert len(sets) >= 300
    tol = 1e-5  # 0.001 deg rounding on the wire
    assert np.all(sets >= ENV.lower - tol) and np.all(sets <= ENV.upper + tol)
    step = np.abs(np.diff(sets, axis=0))
    assert np.all(step <= ENV.velocity * (1.0 / 200.0) + tol)  # the bridge's own rate limit


def test_command_watchdog_holds_then_damped_estop():
    # The wiring: the supervisor's hold and e-stop reach the bus as sets and one damped 0x150
    # 0x01 (never 0x02), then nothing. When they come (exactly at command_hold_timeout /
    # command_estop_timeout) is BridgeSupervisor's, on an injected clock (test_piper_supervisor).
    r = counted(Rig(command_hold_timeout=0.1, command_estop_timeout=0.4)).start()
    try:
        for _ in range(20):
            r.command((0.05, 1.3, -0.9, 0.0, 1.0, 0.0))
            time.sleep(0.005)  # paces the stream; nothing depends on its length
        assert wait(lambda: r.bridge.counters["commands"] > 0)
        assert wait(lambda: r.bridge.counters["holds"] >= 1, 5.0)
        assert wait(lambda: r.bridge.estopped, 5.0)
        estops = lambda: [m for _, m in list(r.frames) if m.arbitration_id == P.MOTION_CTRL_1]  # noqa: E731
        assert wait(lambda: len(estops()) > 0)
        assert all(bytes(m.data)[0] == 0x01 for m in estops())  # never 0x02
        assert wait(lambda: r.bridge.sim.state().arm_status == P.ArmStatusCode.EMERGENCY_STOP
                    if hasattr(P.ArmStatusCode, "EMERGENCY_STOP") else r.bridge.sim.state().arm_status == 0x01)
        n = len(r.joint_frames(sync=True))
        wait_cycles(r, 20)
        assert len(r.joint_frames(sync=True)) == n  # no commands after the e-stop
    finally:
        r.close()


def test_case_41_feedback_loss_stops_commanding(rig):
    rig.bridge.sim.drop_feedback()
    assert wait(lambda: rig.bridge.fault is not None, 4.0)  # the rig's fault_timeout is 2 s
    assert "feedback" in rig.bridge.fault
    n = len(rig.joint_frames(sync=True))
    wait_cycles(rig, 20)
    assert len(rig.joint_frames(sync=True)) == n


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
    rig.sync()  # the recorder took every frame sent so far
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


def test_docs_parameter_table_is_generated_from_the_declarations():
    from actionground_ros.nodes.parameters import node_parameter_markdown
    from actionground_ros.nodes.piper_can_bridge import BRIDGE_PARAMS
    from node_harness import ROOT

    text = (ROOT / "docs" / "piper_hardware.md").read_text()
    block = text.split("<!-- piper-bridge-parameters:start -->\n")[1].split("\n<!-- piper-bridge-parameters:end -->")[0]
    assert block == node_parameter_markdown(BRIDGE_PARAMS), "regenerate docs/piper_hardware.md's table from node_parameter_markdown(BRIDGE_PARAMS)"


# ---------------------------------------------------------------------------------------------
# Limit sources (issue 13): vendor table, URDF and what the arm reports, intersected on purpose
# ---------------------------------------------------------------------------------------------

def _own_arm(**bridge_params):
    """A bridge on the virtual bus (not simulated in-process) and a SimulatedPiper of the test's
    own on its channel, so the arm's limits can differ from the vendor table."""
    from actionground_ros.core.descriptions.piper import FIRMWARE_JOINT_LIMITS_DEG
    from actionground_ros.piper.sim import SimulatedPiper

    r = Rig(simulated=False, interface="virtual", **bridge_params)
    narrowed = dict(FIRMWARE_JOINT_LIMITS_DEG, joint1=(-150.0, 100.0))  # J1 upper 100 deg: the arm's own setting
    sim = SimulatedPiper(channel=r.channel, joint_limits_deg=narrowed).start()
    return r, sim


def _diagnostic_values(r: Rig) -> dict:
    from diagnostic_msgs.msg import DiagnosticArray

    got = []
    sub = r.peer.create_subscription(DiagnosticArray, "/diagnostics", got.append, 10)
    try:
        assert wait(lambda: any(s.name.endswith(": piper") for m in got for s in m.status), 5.0)
    finally:
        r.peer.destroy_subscription(sub)
    (st,) = [s for m in got[-1:] for s in m.status if s.name.endswith(": piper")]
    return {kv.key: kv.value for kv in st.values}


def _published_status(r: Rig):
    """(level byte, message, values) of the bridge's /diagnostics status, published now (the
    diagnostics callback run once, out of its 1 s timer) and received over DDS."""
    from diagnostic_msgs.msg import DiagnosticArray

    got = []
    sub = r.peer.create_subscription(DiagnosticArray, "/diagnostics", got.append, 10)
    try:
        assert wait(lambda: sub.get_publisher_count() > 0, 5.0)
        for _ in range(50):  # (a publish before the match is lost: again until one arrives)
            r.bridge._publish_diagnostics()
            if wait(lambda: any(s.name.endswith(": piper") for m in got for s in m.status), 0.1):
                break
        (st,) = [s for m in got[-1:] for s in m.status if s.name.endswith(": piper")]
    finally:
        r.peer.destroy_subscription(sub)
    return st.level, st.message, {kv.key: kv.value for kv in st.values}


def test_diagnostics_carry_the_supervisors_status_value_and_message():
    # The wiring only: which status when, and its timing, are BridgeSupervisor's (test_piper_supervisor).
    from diagnostic_msgs.msg import DiagnosticStatus

    from actionground_ros.piper.supervisor import STATUS, BridgeStatus

    r = Rig(command_hold_timeout=5.0, command_estop_timeout=10.0).start()
    try:
        level, message, values = _published_status(r)
        assert r.bridge.status() is BridgeStatus.WAITING_FOR_COMMAND
        assert values["status"] == "waiting_for_command" and message == STATUS[BridgeStatus.WAITING_FOR_COMMAND][1]
        assert level == DiagnosticStatus.OK
        stop = r.stream(lambda t: np.array([0.0, 1.3, -0.9, 0.0, 1.0, 0.0]))
        assert wait(lambda: r.bridge.status() is BridgeStatus.OK, 5.0), r.bridge.status()
        level, message, values = _published_status(r)
        assert values["status"] == "ok" and message == STATUS[BridgeStatus.OK][1] and level == DiagnosticStatus.OK
        stop.set()
        assert r.call(Trigger, "piper_can_bridge/emergency_stop").success
        level, message, values = _published_status(r)
        assert r.bridge.status() is BridgeStatus.ESTOP and r.bridge.fault is None
        assert values["status"] == "estop" and message == STATUS[BridgeStatus.ESTOP][1]
        assert level == DiagnosticStatus.ERROR and values["estops"] == "1"
    finally:
        r.close()


def test_a_fault_is_published_with_its_reason(rig):
    from diagnostic_msgs.msg import DiagnosticStatus

    rig.bridge.sim.set_arm_status(0x07)  # collision
    assert wait(lambda: rig.bridge.fault is not None, 2.0)
    level, message, values = _published_status(rig)
    assert values["status"] == "fault" and message == rig.bridge.fault and "arm status" in message
    assert level == DiagnosticStatus.ERROR


def test_a_rejected_command_and_rejected_feedback_are_logged_with_their_reason_and_counted(rig, capfd):
    # Found by an adversarial campaign: a NaN command was counted and nothing said why.
    import can
    from sensor_msgs.msg import JointState

    m = JointState()
    m.name = [f"joint{i}" for i in range(1, 8)]
    m.position = [float("nan")] + [0.0] * 6
    for _ in range(3):
        rig.pub_cmd.publish(m)
    assert wait(lambda: rig.bridge.rejected_commands["non_finite"] == 3, 3.0), rig.bridge.rejected_commands
    other = can.Bus(interface="virtual", channel=rig.channel)
    try:  # a joint feedback frame of the wrong length
        other.send(can.Message(arbitration_id=P.JOINT_FB_IDS[0], data=bytes(5), is_extended_id=False))
    finally:
        other.shutdown()
    assert wait(lambda: sum(rig.bridge.driver.rejected.values()) > 0, 3.0)
    values = {}
    assert wait(lambda: values.update(_diagnostic_values(rig)) or (
        values.get("rejected_commands.non_finite") == "3" and any(k.startswith("rejected_frames.") for k in values)), 5.0), values
    err = capfd.readouterr().err
    assert "joint command rejected (non_finite)" in err, err[-2000:]
    assert "CAN feedback rejected in the last period" in err, err[-2000:]


def test_the_arm_limits_reach_the_envelope_and_diagnostics_name_the_winner(capfd):
    import math

    r, sim = _own_arm()
    try:
        assert r.bridge.trigger_configure() == TransitionCallbackReturn.SUCCESS
        env = r.bridge.envelope
        assert env.upper[0] == pytest.approx(math.radians(100.0) - 0.05)  # the arm won
        assert env.lower[2] == pytest.approx(-2.967 + 0.05)  # vendor = urdf (arm -170 deg = -2.96706)
        prov = {(p.joint, p.quantity): p for p in r.bridge.limit_provenance}
        assert prov["joint1", "upper"].winners == ("arm",)
        assert prov["joint1", "upper"].values == {"vendor": 2.6179, "urdf": 2.6179, "arm": pytest.approx(math.radians(100.0))}
        assert prov["joint3", "lower"].winners == ("vendor", "urdf")
        assert prov["joint1", "velocity"].winners == ("vendor", "urdf", "arm")  # 3.0 rad/s each
        assert prov["joint1", "acceleration"].winners == ("vendor", "arm")  # the URDF has none
        # the driver judges feedback by the same limits
        np.testing.assert_allclose(r.bridge.driver.hard_upper, env.hard_upper)
        assert "joint1 upper: vendor 2.6179, urdf 2.6179, arm 1.74533 -> 1.74533 (arm)" in capfd.readouterr().err
        assert r.bridge.trigger_activate() == TransitionCallbackReturn.SUCCESS
        values = _diagnostic_values(r)
        assert values["limits.joint1.upper"].startswith("vendor 2.6179, urdf 2.6179, arm 1.74533 -> 1.74533 (arm)")
        assert values["limits.excluded"] == "none"
        assert {f"limits.joint{i}.{q}" for i in range(1, 7) for q in ("lower", "upper", "velocity", "acceleration")} \
            <= set(values)
    finally:
        r.close()
        sim.stop()


def test_a_source_excluded_with_a_reason_does_not_narrow_the_envelope():
    r, sim = _own_arm(limit_exclusions="arm.joint1: set narrower for a test, not the arm's range")
    try:
        assert r.bridge.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert r.bridge.envelope.upper[0] == pytest.approx(2.6179 - 0.05)
        p = next(p for p in r.bridge.limit_provenance if (p.joint, p.quantity) == ("joint1", "upper"))
        assert p.excluded == {"arm": "set narrower for a test, not the arm's range"} and p.winners == ("vendor", "urdf")
        assert "arm excluded (set narrower" in p.text()
    finally:
        r.close()
        sim.stop()


@pytest.mark.parametrize("bad", ["arm", "bogus: a reason", "urdf.joint9: a reason", "vendor; urdf; arm: all"])
def test_a_bad_limit_exclusion_refuses_configure(bad):
    r = Rig(limit_exclusions=bad)
    try:
        assert r.bridge.trigger_configure() == TransitionCallbackReturn.FAILURE
        assert r.bridge.driver is None and r.bridge.sim is None  # nothing left open
    finally:
        r.close()


def test_activate_refuses_when_the_arm_limits_narrowed_since_configure():
    from actionground_ros.core.descriptions.piper import FIRMWARE_JOINT_LIMITS_DEG

    r = Rig()
    try:
        assert r.bridge.trigger_configure() == TransitionCallbackReturn.SUCCESS
        r.bridge.sim.set_joint_limits(dict(FIRMWARE_JOINT_LIMITS_DEG, joint4=(-100.0, 50.0)))  # the vendor tool
        assert r.bridge.trigger_activate() == TransitionCallbackReturn.FAILURE
        assert not any(r.bridge.sim.state().enabled)  # never enabled
    finally:
        r.close()


def test_gripper_finger_in_stroke_to_the_arm_fingers_back(rig):
    # One conversion (RobotModel): finger joint7 [m] in -> stroke = 2 x finger on 0x159 ->
    # joint_states back with joint7 = +finger, joint8 = -finger. A finger beyond closed
    # commands closed (stroke 0), never a mirrored opening.
    q = (0.0, 1.3, -0.9, 0.0, 1.0, 0.0)
    finger = [0.03]
    stop = threading.Event()

    def run():  # the commands at 200 Hz, the finger as set now
        while not stop.is_set():
            rig.command(q, finger=finger[0])
            stop.wait(0.005)

    threading.Thread(target=run, daemon=True).start()
    try:
        for finger[0], stroke in ((0.03, 0.06), (-0.01, 0.0), (0.015, 0.03)):
            assert wait(lambda: abs(rig.bridge.sim.state().gripper_target - stroke) < 1e-6, 5.0), (
                finger, rig.bridge.sim.state().gripper_target)
            assert wait(lambda: abs(rig.states[-1][6] - stroke / 2) < 1e-4, 5.0), rig.states[-1][6:]
            assert rig.states[-1][7] == pytest.approx(-rig.states[-1][6])
    finally:
        stop.set()


def test_a_lost_gripper_feedback_leaves_the_fingers_out_of_joint_states(rig):
    # A stale 0x2A8 is unknown, not the last opening on a fresh stamp (nor "closed").
    assert wait(lambda: len(rig.js) > 5 and len(rig.js[-1][1]) == 8, 3.0)
    rig.bridge.sim.drop_feedback(ids=[P.GRIPPER_FB])
    n = len(rig.js)
    assert wait(lambda: len(rig.js) > n + 60 and len(rig.js[-1][1]) == 6, 3.0), rig.js[-1]
    assert rig.bridge.fault is None  # the arm is still commanded: the gripper is not a joint we hold
    rig.bridge.sim.restore_feedback()
    assert wait(lambda: len(rig.js[-1][1]) == 8, 3.0)


def test_envelope_margin_and_fractions_are_parameters():
    # The bridge's own envelope can match actionground_node's execution.* (defaults: the same 0.05 / 0.9).
    r = Rig(position_margin=0.1, velocity_fraction=0.5, acceleration_fraction=0.5).start()
    try:
        env = r.bridge.envelope
        np.testing.assert_allclose(env.lower, env.hard_lower + 0.1)
        np.testing.assert_allclose(env.upper, env.hard_upper - 0.1)
        np.testing.assert_allclose(env.velocity, 0.5 * env.hard_velocity)
    finally:
        r.close()


def test_an_estop_timeout_not_longer_than_the_hold_refuses_the_node_with_every_problem():
    # Declared with check= like the other nodes: the cross-check is reported with the rest, at once.
    from actionground_ros.core import ConfigError

    ctx = Context()
    rclpy.init(context=ctx)
    try:
        with pytest.raises(ConfigError) as err:
            PiperCanBridge(context=ctx, parameter_overrides=[
                Parameter("autostart", value=False), Parameter("command_hold_timeout", value=0.5),
                Parameter("command_estop_timeout", value=0.5), Parameter("rate", value=1000.0)])
    finally:
        rclpy.shutdown(context=ctx)
    assert [i.parameter for i in err.value.issues] == ["rate", "command_estop_timeout"]
    assert "must be longer than command_hold_timeout" in str(err.value)


@pytest.mark.parametrize("stop", ["SIGINT", "SIGTERM"])
def test_a_signal_while_the_arm_moves_brakes_it_to_rest_before_the_process_exits(stop):
    # Ctrl-C (or ros2 launch's SIGTERM) used to end the bridge where it was: the stream stopped
    # at speed, and the firmware, left with a target on a moving path, stopped the arm as hard
    # as its drives could. The process now takes the lifecycle shutdown first, which brakes the
    # last command to rest through the limiter (nodes/runtime.run, AutostartMixin.shutdown_on_exit).
    import os
    import signal
    import subprocess
    import sys
    from pathlib import Path

    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState

    root = Path(__file__).resolve().parents[2]
    proc = subprocess.Popen([sys.executable, "-m", "actionground_ros.nodes.piper_can_bridge", "--ros-args",
                             "-p", "simulated:=true", "-p", "command_hold_timeout:=2.0", "-p", "command_estop_timeout:=3.0"],
                            cwd=root, env=dict(os.environ, PYTHONPATH=str(root)),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("signal_check", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    states = []
    node.create_subscription(JointState, "joint_states_single", states.append, 50)
    pub = node.create_publisher(JointState, "actionground/joint_command", 10)
    try:
        deadline = time.monotonic() + 30.0
        while not states and time.monotonic() < deadline and proc.poll() is None:
            executor.spin_once(timeout_sec=0.1)
        assert states, f"no joint_states_single from the bridge (exit {proc.poll()})"
        q0 = np.array(states[-1].position[:6])
        # J1 away at 1 rad/s (the bridge's stream limits it), until it is seen moving
        t0, moving = time.monotonic(), False
        while time.monotonic() - t0 < 10.0 and not moving:
            msg = JointState(name=[f"joint{i}" for i in range(1, 7)],
                             position=list(q0 + [min(1.0, 1.0 * (time.monotonic() - t0)), 0, 0, 0, 0, 0]))
            pub.publish(msg)
            executor.spin_once(timeout_sec=0.005)
            moving = bool(states[-1].velocity) and abs(states[-1].velocity[0]) > 0.3
        proc.send_signal(getattr(signal, stop))
        out = proc.communicate(timeout=20)[0]
        assert moving, f"the arm did not move: {states[-1].velocity}\n{out[-3000:]}"
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, out[-3000:]
    braked = re.search(r"shutdown: braked to rest through the limiter \((\d+) command sets", out)
    assert braked and int(braked.group(1)) >= 2, out[-3000:]
    assert "Traceback" not in out and "FAULT" not in out, out[-3000:]
