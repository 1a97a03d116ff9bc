"""actionground_node over real DDS, attacked as issue 9 did: every joint command the node
hands its publisher is recorded in-process (none lost to transport) and checked by the
one MotionLimitChecker. Items 1, 4, 5, 8, 9, 10, 11, 12."""

import threading
import time

import numpy as np
import pytest
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter
from rcl_interfaces.srv import SetParameters
from std_srvs.srv import SetBool, Trigger

from actionground_ros.core import MotionLimitChecker
from node_harness import PIPER_Q, Harness

pytestmark = pytest.mark.slow  # among the longest DDS tests (-m "not slow" skips it)

ACTION = [0.4, 0.6, -0.4, 0.0, 0.0, 0.0, -1.0]


def start(h: Harness, q0=None):
    """Configure, record every command handed to the publisher, activate."""
    if q0 is not None:
        h.q[:6] = q0
    assert h.node.trigger_configure() == TransitionCallbackReturn.SUCCESS
    rec: list = []
    stamps = STAMPS.setdefault(id(rec), {})
    publish = h.node._publish_command

    def recording(arm, gripper=None, at=None):
        rec.append((time.monotonic(), np.array(arm, dtype=float)[:6].copy()))
        # The command's own stamp (the stream's grid, on the node's clock): a stall's gap is
        # judged as a hold, a late tick as a missed sample.
        stamps[id(rec[-1])] = h.node.now() if at is None else at
        return publish(arm, gripper, at)

    h.node._publish_command = recording
    h.wait_matched()
    h.start_feeding()
    assert h.wait_for(lambda: h.node.object_position is not None and h.node.joint_state is not None)
    assert h.node.trigger_activate() == TransitionCallbackReturn.SUCCESS
    assert h.wait_for(lambda: len(rec) > 3)
    return rec


STAMPS: dict = {}  # id(rec) -> {id(entry): node time of the publish}


def checker(h: Harness) -> MotionLimitChecker:
    # A gap longer than max_command_gap (this process stalled on a loaded machine) is the robot's
    # driver holding the last command: the node re-seats from rest there, judged as such.
    return MotionLimitChecker(h.node.corrector.envelope, h.node.command_period,
                              hold_gap=h.node._p("max_command_gap"))


def node_stamps(rec, entries):
    table = STAMPS[id(rec)]
    return [table[id(e)] for e in entries]


def call(h: Harness, srv_type, name: str, request, timeout: float = 3.0):
    client = h.peer.create_client(srv_type, name)
    try:
        assert client.wait_for_service(timeout_sec=timeout), f"{name} not available"
        future = client.call_async(request)
        assert h.wait_for(future.done, timeout), f"{name} did not answer"
        return future.result()
    finally:
        h.peer.destroy_client(client)


def drive(h: Harness, seconds: float, rec=None) -> None:
    """The policy at 20 Hz for ``seconds`` (inputs paced; nothing asserted on timing)."""
    for _ in range(int(seconds / 0.05)):
        h.act(ACTION)
        time.sleep(0.05)


def commands_between(rec, t0, t1=float("inf")):
    return [q for t, q in rec if t0 <= t < t1]


@pytest.fixture
def h():
    harness = Harness()
    yield harness
    harness.close()


def test_item1_shadow_off_mid_motion_starts_from_the_measured_position(h):
    rec = start(h)
    drive(h, 0.4)
    r = call(h, SetBool, "/actionground_node/set_shadow", SetBool.Request(data=True))
    assert r.success
    drive(h, 0.4)  # dry run: refined, not executed
    t_off = time.monotonic()
    assert call(h, SetBool, "/actionground_node/set_shadow", SetBool.Request(data=False)).success
    drive(h, 0.3)
    before = [e for e in rec if e[0] < t_off]
    after = [e for e in rec if e[0] >= t_off]
    assert after, "commands resume after shadow off"
    c = checker(h)
    assert c.check_stream([q for _, q in before], measured=PIPER_Q, stamps=node_stamps(rec, before)) == []
    c.restart()  # the stream went quiet: the next command starts a new one, at the measured position
    assert c.check_stream([q for _, q in after], measured=h.q[:6], stamps=node_stamps(rec, after)) == [], \
        c.violations[:3]


def test_item4_reset_mid_motion_halts_smoothly(h):
    rec = start(h)
    drive(h, 0.3)
    assert call(h, Trigger, "/actionground_node/reset", Trigger.Request()).success
    t_reset = time.monotonic()
    assert h.wait_for(lambda: len(commands_between(rec, t_reset)) > 100)
    c = checker(h)
    entries = list(rec)
    assert c.check_stream([q for _, q in entries], measured=PIPER_Q, stamps=node_stamps(rec, entries)) == [], \
        c.violations[:3]
    tail = commands_between(rec, t_reset)
    assert np.allclose(tail[-1], tail[-2], atol=0.0)  # at rest, holding


def test_item5_reset_refused_while_beyond_the_hard_limit(h):
    hard = None
    q0 = PIPER_Q.copy()
    rec = None
    # Start 1 cm inside J1's hard limit, then the arm is pushed 5 cm past it.
    h.node.trigger_configure()
    hard = h.node.corrector.envelope.upper[0] + h.node.corrector.config.execution.position_margin
    h.node.trigger_cleanup()
    q0[0] = hard - 0.01
    rec = start(h, q0)
    h.q[0] = hard + 0.05
    assert h.wait_for(lambda: h.node.status_code() == "fault")
    n = len(rec)
    r = call(h, Trigger, "/actionground_node/reset", Trigger.Request())
    assert not r.success and "beyond" in r.message
    # A fault while the stream moved brakes it to rest inside the envelope (then quiet); no
    # command restarts at the measured position beyond the limit.
    assert h.wait_for(lambda: not h.node.sup.fault_braking, 2.0)
    n = len(rec)
    assert not h.wait_for(lambda: len(rec) > n, 0.3), "commands after the brake, while beyond the hard limit"
    assert max(q[0] for _, q in list(rec)) <= hard + 1e-9
    assert h.node.status_code() == "fault"


def test_item8_an_invalid_transition_is_refused_and_the_node_lives(h):
    start(h)
    req = ChangeState.Request(transition=Transition(id=Transition.TRANSITION_CONFIGURE))  # not from active
    assert call(h, ChangeState, "/actionground_node/change_state", req).success is False
    req = ChangeState.Request(transition=Transition(id=99))
    assert call(h, ChangeState, "/actionground_node/change_state", req).success is False
    state = call(h, GetState, "/actionground_node/get_state", GetState.Request())
    assert state.current_state.label == "active"


def set_remote(h: Harness, **values):
    req = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()])
    return call(h, SetParameters, "/actionground_node/set_parameters", req).results


def test_item9_limits_cannot_change_while_active_and_apply_at_activation(h):
    rec = start(h)
    (r,) = set_remote(h, **{"execution.velocity_fraction": 0.1})
    assert not r.successful and "while active" in r.reason
    (r,) = set_remote(h, **{"execution.acceleration_fraction": 0.1})
    assert not r.successful
    assert h.node.trigger_deactivate() == TransitionCallbackReturn.SUCCESS
    (r,) = set_remote(h, **{"execution.velocity_fraction": 0.1})
    assert r.successful, r.reason
    assert h.node.trigger_activate() == TransitionCallbackReturn.SUCCESS
    t_act = time.monotonic()
    drive(h, 0.5)
    env = h.node.corrector.envelope
    entries = [e for e in rec if e[0] >= t_act]
    after = [q for _, q in entries]
    # At the commands' stamps (a late tick of a loaded machine advances the stream by the periods
    # that passed), within the stamps' 0.24 us resolution in seconds since the epoch.
    dt_stamps = np.diff(node_stamps(rec, entries))[:, None]
    v = np.abs(np.diff(np.array(after), axis=0)) / dt_stamps
    assert np.all(v <= env.velocity * (1 + 1e-4)), float(np.max(v / env.velocity))
    assert h.node.streamer.envelope is env


def test_item10_watchdogs_cannot_be_relaxed_while_active_and_are_cross_checked(h):
    start(h)
    for name, value in (("joint_state_hold_periods", 1000), ("joint_state_fault_timeout", 10.0),
                        ("max_joint_jump", 10.0), ("action_timeout", 5.0)):
        (r,) = set_remote(h, **{name: value})
        assert not r.successful and "while active" in r.reason, name
    assert h.node.trigger_deactivate() == TransitionCallbackReturn.SUCCESS
    period = h.node._p("joint_state_period") * h.node._p("joint_state_hold_periods")
    (r,) = set_remote(h, joint_state_fault_timeout=period - 0.001)
    assert not r.successful and "hold comes before fault" in r.reason


def test_the_table_plane_cannot_move_while_active(h):
    """table_height is the workspace guard's floor (as workspace.table_margin, which cannot change
    while active) and the scene check's: on dcf8770 it could. Raised to 0.4 m under an idle
    policy, the Piper's tool point rose 32 cm on its own at up to 0.36 m/s (ROS-free, through
    ExecutionSupervisor); set to -5 m the floor was gone mid-motion."""
    start(h)
    for value in (0.4, -5.0):
        (r,) = set_remote(h, table_height=value)
        assert not r.successful and "while active" in r.reason, value
    assert h.node.trigger_deactivate() == TransitionCallbackReturn.SUCCESS
    (r,) = set_remote(h, table_height=0.01)
    assert r.successful, r.reason


def test_item11_frozen_stamps_go_stale(h):
    h.node.set_parameters([Parameter("joint_state_fault_timeout", value=0.6)])
    start(h)
    h.stop_feeding()
    frozen = h.stamp()
    stop = threading.Event()

    def replay():  # a driver re-publishing its last sample
        from sensor_msgs.msg import JointState
        while not stop.is_set():
            m = JointState()
            m.header.stamp = frozen
            m.name, m.position = list(h.names), [float(v) for v in h.q]
            h.pub_js.publish(m)
            time.sleep(0.005)

    t = threading.Thread(target=replay, daemon=True)
    t.start()
    try:
        assert h.wait_for(lambda: h.node.status_code() == "fault", 3.0), h.node.counters.as_dict()
        assert h.node.counters.state_rejected["repeated_stamp"] > 10
    finally:
        stop.set()
        t.join()


def test_item11_one_sample_from_the_future_does_not_fault_the_node(h):
    start(h)
    h.stop_feeding()
    h.stamp_offset = 1e6
    h.publish_state()
    h.stamp_offset = 0.0
    h.start_feeding()
    assert h.wait_for(lambda: h.node.counters.state_rejected["future_stamp"] == 1)
    n = h.node.joint_state[0].stamp
    assert h.wait_for(lambda: h.node.joint_state[0].stamp > n + 0.2), "later samples are taken"
    assert h.node.status_code() != "fault" and h.node.counters.state_rejected["out_of_order"] == 0


def test_item12_an_unbounded_chunk_is_rejected(h):
    start(h)
    h.act_chunk(np.tile(ACTION, (10000, 1)))
    assert h.wait_for(lambda: h.node.counters.rejected["chunk_too_long"] == 10000), h.node.counters.as_dict()
    assert h.node.counters.balanced()


_HUGE_TRAJECTORY = """
import sys, time
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
rclpy.init()
node = rclpy.create_node("careless_policy")
pub = node.create_publisher(JointTrajectory, "policy/action_stamped",
                            QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
m = JointTrajectory()
m.joint_names = ["dx", "dy", "dz", "droll", "dpitch", "dyaw", "gripper"]
h = int(sys.argv[1])
for k in range(h):  # a whole episode's actions, 19 us apart (within max_chunk_horizon)
    p = JointTrajectoryPoint(positions=[0.0] * 6 + [-1.0])
    p.time_from_start.nanosec = 19000 * k
    m.points.append(p)
deadline = time.monotonic() + 10.0
while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
    time.sleep(0.01)
print("built", flush=True)
pub.publish(m)
time.sleep(5.0)
"""


def test_a_huge_trajectory_is_refused_unread_and_the_commands_go_on(h):
    """A policy (in another process) sends a whole episode, 10^5 points (9.6 MB), as one
    JointTrajectory. On dcf8770 the node's control thread deserialized it (rclpy: 1.0 s, the
    adapter 0.37 s more) and sent no command meanwhile: the Piper bridge holds after 0.1 s
    without one and e-stops after 0.5 s. Now its point count is read from the serialized
    message and it is refused (chunk_too_long, every point counted); the stream goes on."""
    import subprocess
    import sys
    rec = start(h)
    h_points = 100_000
    proc = subprocess.Popen([sys.executable, "-c", _HUGE_TRAJECTORY, str(h_points)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "built"
        t_sent = time.monotonic()
        assert h.wait_for(lambda: h.node.counters.rejected["chunk_too_long"] == h_points, 20.0), \
            h.node.counters.as_dict()
        time.sleep(0.3)
        t = np.array([e[0] for e in list(rec) if e[0] >= t_sent - 0.1])
        assert t.size > 50
        gap = float(np.max(np.diff(t)))
        assert gap < 0.25, f"no command for {gap:.3f} s"
        assert h.node.counters.balanced(), h.node.counters.as_dict()
        # A chunk within the bound is taken as before.
        h.act_stamped(np.tile(ACTION, (3, 1)), frame="base_link")
        assert h.wait_for(lambda: h.node.counters.executed > 0)
    finally:
        proc.kill()
        proc.wait()


def test_item13_stale_state_detected_within_one_period_of_the_figures_on_sim_time():
    """use_sim_time: the test owns the clock, so the detection times are exact (no sleeps):
    joint_states stop at t0; the node holds at the first tick more than the hold window later
    and faults at the first tick more than joint_state_fault_timeout later."""
    from builtin_interfaces.msg import Time
    from rosgraph_msgs.msg import Clock

    h = Harness(overrides={"use_sim_time": True}, lenient=False)
    try:
        pub_clock = h.peer.create_publisher(Clock, "/clock", 10)
        node = h.node
        period = 0.005
        t = 100.0

        def tick_at(t_new):
            pub_clock.publish(Clock(clock=Time(sec=int(t_new), nanosec=int(round((t_new % 1.0) * 1e9)))))
            sup = getattr(node, "sup", node)
            assert h.wait_for(lambda: getattr(getattr(node, "sup", node), "_last_tick", None) is not None
                              and abs(getattr(node, "sup", node)._last_tick - t_new) < 1e-9, 2.0), t_new
            del sup

        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert h.wait_for(lambda: pub_clock.get_subscription_count() > 0 and h.pub_js.get_subscription_count() > 0)
        pub_clock.publish(Clock(clock=Time(sec=int(t))))
        assert h.wait_for(lambda: abs(node.now() - t) < 1e-9)
        h.publish_state()
        h.publish_scene()
        assert h.wait_for(lambda: node.joint_state is not None and node.object_position is not None and node.target_position is not None)
        h.start_feeding(period=0.002)  # during activation (the clock stands still meanwhile)
        assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
        h.stop_feeding()
        for k in range(1, 5):  # streaming with fresh states
            t = 100.0 + k * period
            pub_clock.publish(Clock(clock=Time(sec=int(t), nanosec=int(round((t % 1.0) * 1e9)))))
            assert h.wait_for(lambda: abs(node.now() - t) < 1e-9)
            h.publish_state()
            assert h.wait_for(lambda: abs(node.joint_state[0].stamp - t) < 1e-9)
        t_last = t
        hold_at = fault_at = None
        for k in range(1, 20):
            t = t_last + k * period
            tick_at(t)
            code = node.status_code()
            if hold_at is None and code in ("joint_states_stale", "fault"):
                hold_at = t - t_last
            if code == "fault":
                fault_at = t - t_last
                break
        hold_window, fault_timeout = 0.015, 0.05
        assert hold_at is not None and hold_window < hold_at <= hold_window + period + 1e-9, hold_at
        assert fault_at is not None and fault_timeout < fault_at <= fault_timeout + period + 1e-9, fault_at
    finally:
        h.close()


def test_case_60_an_incompatible_action_publisher_is_reported(h):
    """A best-effort publisher on the reliable action topic reaches nothing: the node says so
    (log and /diagnostics) instead of waiting silently (found by the process fault injection)."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray

    start(h)
    best_effort = h.peer.create_publisher(Float64MultiArray, "policy/action",
                                          QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
    try:
        topic = h.node.resolve_topic_name("policy/action")
        assert h.wait_for(lambda: h.node.qos_incompatible.get(topic, 0) >= 1, 5.0), h.node.qos_incompatible
        h.node._publish_diagnostics()
        assert h.wait_for(lambda: any(kv.key == f"qos_incompatible.{topic}"
                                      for d in h.snapshot(h.diagnostics) for s in d.status for kv in s.values))
    finally:
        h.peer.destroy_publisher(best_effort)


def test_a_fault_is_logged_when_it_happens(h):
    """The status lives on /diagnostics; a fault must also reach the log at once (the node logged
    nothing when it faulted, found by the process fault injection)."""
    messages = []
    start(h)
    log = h.node.get_logger()
    original = log.error
    log.error = lambda text, *a, **k: (messages.append(text), original(text, *a, **k))[1]
    try:
        h.stop_feeding()  # joint states stop: hold, then fault
        assert h.wait_for(lambda: h.node.status_code() == "fault", 5.0)
        assert h.wait_for(lambda: any(m.startswith("FAULT") and "stale" in m for m in messages), 2.0), messages
    finally:
        log.error = original
