"""actionground_node over real DDS: behaviour, fault cases 1-23, 32, 57 of
docs/fault_cases.md, and values against the core called directly.

No assertion depends on how long a sleep took. Durations the node judges (chunk steps,
action timeout, stale joint states) are checked on a clock the test owns (:class:`SimClock`);
"nothing more happened" is checked after a positive event that proves the node went on
(N more control periods, or a marker action's debug record), with the node's own count of
the commands it published.
"""

import math
import time

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from rclpy.lifecycle import TransitionCallbackReturn
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger

from actionground_ros.core import ActionGroundCorrector, SceneState
from actionground_ros.core.params import build_from_params, load_params
from msg_adapters import status_values
from node_harness import OBJECT, PIPER_Q, ROOT, TARGET, Harness

ACTION = [0.2, 0.4, -0.3, 0.0, 0.0, 0.0, -1.0]
#: A valid action no test sends otherwise: its debug record marks "every step before it was seen".
MARKER = [0.05, -0.05, 0.02, 0.0, 0.0, 0.0, 0.5]


def count_calls(obj, name: str) -> list:
    """Wrap ``obj.<name>`` (as an instance attribute) to count its completed calls: [count]."""
    calls = [0]
    original = getattr(obj, name)

    def counted(*args, **kwargs):
        try:
            return original(*args, **kwargs)
        finally:
            calls[0] += 1

    setattr(obj, name, counted)
    return calls


def instrument(h: Harness) -> Harness:
    """``h.sent``: joint commands the node published; ``h.ticks``: control periods its loop ran
    (the loop calls ``node._on_tick`` by name, and every command goes through _publish_command)."""
    # White-box: no public interface counts the commands sent or the ticks run (an idle or
    # faulted tick publishes nothing); "nothing more happened" is proved against these counts.
    h.sent = count_calls(h.node, "_publish_command")
    h.ticks = count_calls(h.node, "_on_tick")
    return h


def call(h: Harness, srv_type, name: str, request):
    """A real service call to the node from the peer, over DDS: its response."""
    client = h.peer.create_client(srv_type, name)
    try:
        assert client.wait_for_service(timeout_sec=5.0), f"{name} not available"
        future = client.call_async(request)
        assert h.wait_for(future.done), f"{name} did not answer"
        return future.result()
    finally:
        h.peer.destroy_client(client)


def subscriber_nodes(h: Harness, topic: str) -> set:
    """The nodes subscribed to ``topic``, from the ROS graph."""
    return {i.node_name for i in h.peer.get_subscriptions_info_by_topic(topic)}


CONTROL_NODE = "actionground_node_control"  # the control loop's helper node (it owns its inputs)


def outputs_matched(h: Harness) -> None:
    """DDS discovery joined the node's outputs to the recorder (nothing published is lost)."""
    node = h.node
    assert h.wait_for(lambda: all(p.get_subscription_count() > 0
                                  for p in (node.pub_refined, node.pub_command, node.pub_debug))), "no DDS match"


def wait_ticks(h: Harness, n: int) -> None:
    """A bounded observation: the control loop ran ``n`` more periods."""
    goal = h.ticks[0] + n
    assert h.wait_for(lambda: h.ticks[0] >= goal), f"the control loop did not run {n} more periods"


def arrived(h: Harness) -> int:
    """Wait until every command the node has published so far was recorded; their number."""
    n = h.sent[0]
    assert h.wait_for(lambda: len(h.commands) >= n), (len(h.commands), n)
    return n


def raw_steps(h: Harness) -> list:
    return [np.atleast_1d(np.asarray(status_values(d)["raw_action"], dtype=float)) for d in list(h.debug)]


def steps_through_marker(h: Harness) -> list:
    """Send MARKER and wait for its debug record. The node publishes one record per refinement
    step, in order, from one writer: every step it ran before the marker has been recorded by
    then. The raw actions of all steps so far (the marker's last)."""
    h.act(MARKER)

    def is_marker(raw):
        return raw.shape == (7,) and np.allclose(raw, MARKER, atol=1e-6)

    assert h.wait_for(lambda: any(is_marker(r) for r in raw_steps(h))), "the marker action was not refined"
    raws = raw_steps(h)
    assert is_marker(raws[-1]), raws
    return raws


class SimClock:
    """use_sim_time with /clock owned by the test: the control loop ticks once per command
    period the test advances, and only then, so every duration the node judges is exact.

    :meth:`step` publishes the next time, waits for the tick it makes due and for every
    command published so far to be recorded, then (``feed``) publishes a joint state stamped
    at that time and waits until the node took it (received at that time, not the next).
    """

    def __init__(self, h: Harness, t0: float = 100.0):
        self.h, self.node = h, h.node
        self.pub = h.peer.create_publisher(Clock, "/clock", 10)
        self.ns = int(round(t0 * 1e9))
        self.period_ns = 0

    @property
    def t(self) -> float:
        return self.ns * 1e-9

    @property
    def period(self) -> float:
        return self.period_ns * 1e-9

    def _publish(self) -> None:
        self.pub.publish(Clock(clock=Time(sec=self.ns // 10**9, nanosec=self.ns % 10**9)))

    def activate(self) -> "SimClock":
        h, node = self.h, self.node
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        self.period_ns = int(round(node.command_period * 1e9))
        assert self.ns % self.period_ns == 0  # on the timer's grid (it started at time 0)
        assert h.wait_for(lambda: self.pub.get_subscription_count() > 0 and h.pub_js.get_subscription_count() > 0
                          and h.pub_act.get_subscription_count() > 0), "no DDS match"
        ticks = h.ticks[0]
        self._publish()
        # The jump from 0 to t0 makes one (idle) tick due: it runs before the activation.
        assert h.wait_for(lambda: abs(node.now() - self.t) < 1e-9 and h.ticks[0] > ticks)
        h.publish_state()
        h.publish_scene()
        assert h.wait_for(lambda: node.joint_state is not None and node.object_position is not None and node.target_position is not None)
        outputs_matched(h)
        assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
        return self

    def step(self, n: int = 1, feed: bool = True) -> None:
        h, node = self.h, self.node
        for _ in range(n):
            self.ns += self.period_ns
            ticks = h.ticks[0]
            self._publish()
            assert h.wait_for(lambda: h.ticks[0] > ticks), f"no tick at t = {self.t:.3f}"
            arrived(h)
            if feed:
                h.publish_state()  # stamped with the node's clock: now self.t
                assert h.wait_for(lambda: node.joint_state is not None and abs(node.joint_state[0].stamp - self.t) < 1e-9), self.t

    def ticks_per(self, duration: float) -> int:
        return int(round(duration / self.period))


@pytest.fixture
def h(request):
    harness = instrument(Harness(overrides=getattr(request, "param", None)))
    yield harness
    harness.close()


@pytest.fixture
def active(h):
    h.configure_and_activate()
    outputs_matched(h)
    assert h.wait_for(lambda: len(h.commands) > 5)
    return h


def derivatives(commands, dt):
    q = np.array(commands)[:, :6]
    v = np.diff(q, axis=0) / dt
    a = np.diff(v, axis=0) / dt
    return q, v, a


def assert_within_envelope(h, commands):
    """``commands``: the first len(commands) recorded (h.commands' order, their header stamps
    in h.command_stamps). Judged at their stamps (MotionLimitChecker): a late tick of the node
    advances its stream by the periods that passed in one command, so a per-command step
    against one period's velocity budget (the old check here) misreads a loaded machine."""
    from actionground_ros.core import MotionLimitChecker

    env = h.node.corrector.envelope
    q = np.array(commands)[:, :6]
    assert np.all(q >= env.lower - 1e-9) and np.all(q <= env.upper + 1e-9)
    stamps = h.snapshot(h.command_stamps)[: len(commands)]
    assert len(stamps) == len(commands)
    c = MotionLimitChecker(env, h.node.command_period, hold_gap=h.node._p("max_command_gap"))
    assert c.check_stream(q, stamps=stamps) == [], c.violations[:3]


# ------------------------------------------------------------------ basics
@pytest.mark.parametrize("h", [{"action_timeout": 10.0}], indirect=True)
def test_first_command_is_the_measured_position_and_refined_matches_the_core(active):
    h = active
    first = np.array(h.snapshot(h.commands)[0][1])
    np.testing.assert_allclose(first[:6], PIPER_Q, atol=1e-6)  # case 32
    # No action yet: the arm holds exactly (dq = 0).
    cmds = [c for _, c in h.snapshot(h.commands)[:5]]
    assert np.allclose(np.diff(np.array(cmds)[:, :6], axis=0), 0.0, atol=1e-12)
    h.act(ACTION)
    assert h.wait_for(lambda: len(h.refined) == 1)
    # The same inputs through the core directly.
    robot, config, _ = build_from_params(load_params(ROOT / "config" / "piper.yaml"))
    core = ActionGroundCorrector(robot, config)
    ref = core.step(np.array(ACTION), SceneState(q=h.q, qd=np.zeros(6), effort=np.zeros(6),
                                                 object_position=np.array(OBJECT), target_position=np.array(TARGET)))
    np.testing.assert_allclose(h.refined[0][1], ref.action, atol=1e-12)
    assert h.wait_for(lambda: len(h.debug) == 1)  # its own topic: may come after the refined action
    debug = h.debug[-1]
    values = {kv.key: kv.value for kv in debug.values}
    assert values["phase"] == ref.diagnostics.phase.name.lower()
    assert float(values["residual_norm"]) == pytest.approx(ref.diagnostics.residual_norm, rel=1e-5)
    # The arm moves toward the IK target of that action, within the envelope.
    target = ref.joint_target
    assert h.wait_for(lambda: np.allclose(h.commands[-1][1][:6], target, atol=1e-4), 3.0)
    assert_within_envelope(h, [c for _, c in h.snapshot(h.commands)])
    c = h.node.counters
    assert c.received == 1 and c.executed == 1 and c.balanced()


@pytest.mark.parametrize("h", [{"use_sim_time": True}], indirect=True)
def test_refined_action_is_published_on_arrival_not_on_a_tick(h):
    # On a clock the test owns and holds still, no tick can run: the refined action (and its
    # debug record) can only come from the action callback.
    clk = SimClock(h).activate()
    clk.step(2)
    ticks = h.ticks[0]
    h.act(ACTION)
    assert h.wait_for(lambda: len(h.refined) == 1)
    assert h.wait_for(lambda: len(h.debug) == 1)
    assert h.ticks[0] == ticks and h.node.counters.pending == 1  # not streamed yet: no tick since
    clk.step()
    assert h.node.counters.executed == 1


@pytest.mark.parametrize("h", [{"use_sim_time": True}], indirect=True)
def test_chunk_is_executed_step_by_step_at_the_policy_period(h):
    """On a clock the test owns: the first step is refined on arrival (the clock stands still),
    each next one at the tick where its policy period is up and not before (all steps at once,
    or one per tick, would fail here)."""
    clk = SimClock(h).activate()
    clk.step(2)
    per_step = clk.ticks_per(h.node.corrector.config.action.policy_period)  # 10 ticks of 5 ms
    chunk = np.array([ACTION, [0.1, 0.1, 0.0, 0, 0, 0, -1.0], [0.0, 0.2, 0.1, 0, 0, 0, -1.0]])
    h.act_chunk(chunk)
    assert h.wait_for(lambda: len(h.refined) == 1)  # published after the chunk was taken
    c = h.node.counters
    assert c.received == 3 and c.queued == 2, c.as_dict()
    for k in range(1, 2 * per_step + 1):
        clk.step()
        due = min(k // per_step, 2)  # steps due at t0 + 0.05 and t0 + 0.10
        assert c.queued == 2 - due, (k, c.as_dict())
        assert h.wait_for(lambda: len(h.refined) >= 1 + due)
        assert len(h.refined) == 1 + due, k
    assert c.received == 3 and c.queued == 0 and c.balanced(), c.as_dict()


@pytest.mark.parametrize("h", [{"use_sim_time": True}], indirect=True)
def test_a_new_action_supersedes_the_rest_of_a_chunk(h):
    clk = SimClock(h).activate()
    clk.step(2)
    per_step = clk.ticks_per(h.node.corrector.config.action.policy_period)
    h.act_chunk(np.array([ACTION] * 5))
    assert h.wait_for(lambda: len(h.refined) == 1)
    clk.step()  # the first step reaches a tick
    c = h.node.counters
    assert c.received == 5 and c.executed == 1 and c.queued == 4, c.as_dict()
    h.act(ACTION)  # before the second step is due: the clock stands still
    assert h.wait_for(lambda: len(h.refined) == 2)
    assert c.received == 6 and c.superseded == 4 and c.queued == 0, c.as_dict()
    clk.step(5 * per_step)  # past the whole chunk's horizon: none of its steps comes back
    assert c.executed == 2 and c.superseded == 4 and c.queued == 0 and c.balanced(), c.as_dict()
    assert len(h.refined) == 2


# ------------------------------------------------------------------ action faults (1-13)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_cases_1_2_non_finite_actions_rejected_at_every_index(active, bad):
    h = active
    for i in range(7):
        a = list(ACTION)
        a[i] = bad
        h.act(a)
    assert h.wait_for(lambda: h.node.counters.received == 7)
    assert len(steps_through_marker(h)) == 1  # no refinement step before the marker's
    assert h.wait_for(lambda: len(h.refined) == 1)  # the marker's: nothing derived from them
    assert h.node.counters.rejected["non_finite"] == 7 and h.node.counters.balanced()


def test_case_3_wrong_length_rejected(active):
    h = active
    for n in (0, 6, 8, 100):
        h.act([0.1] * n)
    assert h.wait_for(lambda: h.node.counters.received == 4)
    assert len(steps_through_marker(h)) == 1  # no refinement step before the marker's
    assert h.wait_for(lambda: len(h.refined) == 1)
    assert h.node.counters.rejected["wrong_size"] == 4


def test_case_5_7_over_large_translation_and_rotation_are_clamped(active):
    h = active
    h.act([10.0, 0.0, 0.0, 10.0, -10.0, 10.0, -1.0])  # 0.5 m and 5 rad per unit scale
    assert h.wait_for(lambda: len(h.refined) == 1)
    assert h.wait_for(lambda: h.node.counters.executed == 1)
    wait_ticks(h, 100)  # 0.5 s of streaming toward the clamped target
    n = arrived(h)
    assert_within_envelope(h, [c for _, c in h.snapshot(h.commands)[:n]])
    assert h.wait_for(lambda: len(h.debug) == 1)  # its own topic: may come after the refined action
    values = {kv.key: kv.value for kv in h.debug[-1].values}
    assert "speed_clamped" in values["changes"]


def test_case_6_gripper_out_of_range_clamped_never_sign_flipped(active):
    h = active
    for g, expected in ((-0.5, 0.035 * 0.75), (1.5, 0.0), (-3.0, 0.035)):
        h.act([0, 0, 0, 0, 0, 0, g])
        assert h.wait_for(lambda: np.isclose(h.commands[-1][1][6], expected, atol=1e-6), 2.0), (g, h.commands[-1][1])
        assert h.commands[-1][1][7] == pytest.approx(-h.commands[-1][1][6])
        fingers = np.array([c[6] for _, c in h.snapshot(h.commands)])
        assert np.all(fingers >= 0.0) and np.all(fingers <= 0.035)
    h.act([0, 0, 0, 0, 0, 0, math.nan])
    assert h.wait_for(lambda: h.node.counters.rejected["non_finite"] == 1)


def test_case_8_stale_stamped_action_rejected(active):
    h = active
    h.act_stamped(ACTION, stamp_offset=-1.0)
    assert h.wait_for(lambda: h.node.counters.rejected["stale"] == 1)
    assert h.refined == []


def test_a_trajectory_stamped_zero_is_unstamped_and_starts_on_receipt(active):
    # Review finding: stamp zero was taken as the time 0 s and the chunk rejected stale; zero
    # means "unstamped" (as for ros2_control's trajectory controller).
    from builtin_interfaces.msg import Time

    h = active
    h.act_stamped(np.tile(ACTION, (3, 1)), stamp=Time(sec=0, nanosec=0))
    c = h.node.counters
    assert h.wait_for(lambda: c.executed == 3, 5.0), c.as_dict()
    assert not c.rejected and c.balanced(), c.as_dict()


@pytest.mark.parametrize("h", [{"use_sim_time": True, "action_timeout": 0.1}], indirect=True)
def test_case_9_stream_stops_smooth_halt_then_hold(h):
    """Actions at the policy period, then none: on a clock the test owns, streaming goes on up
    to action_timeout, the halt starts within two periods after it (the timeout is confirmed
    on a second tick), the arm brakes to rest and then holds exactly, a command every period."""
    clk = SimClock(h).activate()
    clk.step(2)
    per_step = clk.ticks_per(h.node.corrector.config.action.policy_period)
    timeout = h.node.sup.watchdog.action_timeout
    for i in range(6):
        h.act([1.0, 1.0, 0.0, 0, 0, 0, -1.0])
        assert h.wait_for(lambda: len(h.refined) == i + 1)  # taken at clk.t
        t_last = clk.t
        if i < 5:
            clk.step(per_step)
            assert h.node.status_code() == "ok"
    halt_at = None
    for _ in range(3 * clk.ticks_per(timeout)):
        clk.step()
        if h.node.status_code() == "action_timeout":
            halt_at = clk.t - t_last
            break
        assert h.node.status_code() == "ok", clk.t - t_last
    assert halt_at is not None and timeout < halt_at <= timeout + 2 * clk.period + 1e-9, halt_at
    assert h.node.counters.action_timeouts == 1
    for _ in range(400):  # braking to rest
        if np.all(h.node.streamer.velocity == 0.0):
            break
        clk.step()
    assert np.all(h.node.streamer.velocity == 0.0)
    n1 = h.sent[0]
    clk.step(20)
    assert h.sent[0] == n1 + 20  # still commanding, a command every period
    cmds = [c for _, c in h.snapshot(h.commands)]
    assert len(cmds) == h.sent[0]
    held = np.array(cmds[n1 - 1:])[:, :6]
    assert np.allclose(held, held[0], atol=1e-12)  # holding the rest position, no drift
    assert_within_envelope(h, cmds)


def test_case_10_future_stamp_rejected(active):
    h = active
    h.act_stamped(ACTION, stamp_offset=+0.5)
    assert h.wait_for(lambda: h.node.counters.rejected["future_stamp"] == 1)
    assert h.refined == []


def test_case_11_out_of_order_and_duplicate_ignored(active):
    h = active
    stamp = h.stamp()
    older = h.stamp(-0.02)
    h.act_stamped(ACTION, stamp=stamp)
    assert h.wait_for(lambda: len(h.refined) == 1)
    h.act_stamped(ACTION, stamp=stamp)
    h.act_stamped(ACTION, stamp=older)
    assert h.wait_for(lambda: h.node.counters.received == 3)
    raws = steps_through_marker(h)
    assert len(raws) == 2 and np.allclose(raws[0], ACTION, atol=1e-6)  # the first and the marker only
    r = h.node.counters.rejected
    assert r["duplicate"] == 1 and r["out_of_order"] == 1
    assert h.wait_for(lambda: len(h.refined) == 2)


@pytest.mark.parametrize("h", [{"action_timeout": 10.0}], indirect=True)  # the motion is not cut short
def test_case_12_burst_uses_the_newest_without_catch_up(active):
    h = active
    # Only the newest counts: the arm goes where the last action sends it.
    robot, config, _ = build_from_params(load_params(ROOT / "config" / "piper.yaml"))
    core = ActionGroundCorrector(robot, config)
    last = core.step(np.array([0.0, -0.3, 0.0, 0, 0, 0, -1.0]), SceneState(
        q=h.q, qd=np.zeros(6), effort=np.zeros(6), object_position=np.array(OBJECT),
        target_position=np.array(TARGET)))
    # 80 in a burst: within the depth-100 reliable queues, so DDS drops none.
    for k in range(79):
        h.act([0.01 * (k % 10), 0.3, 0.0, 0, 0, 0, -1.0])
    h.act([0.0, -0.3, 0.0, 0, 0, 0, -1.0])  # the newest
    assert h.wait_for(lambda: h.node.counters.received == 80, 10.0), h.node.counters.as_dict()
    assert h.wait_for(lambda: h.node.counters.pending == 0 and np.all(h.node.streamer.velocity == 0.0), 5.0)
    assert h.wait_for(lambda: np.allclose(h.commands[-1][1][:6], last.joint_target, atol=1e-6)), (
        h.commands[-1][1][:6], last.joint_target)
    c = h.node.counters
    assert c.executed + c.superseded == 80 and c.superseded >= 1 and c.balanced(), c.as_dict()
    assert_within_envelope(h, [x for _, x in h.snapshot(h.commands)])


def test_case_13_wrong_frame_rejected(active):
    h = active
    h.act_stamped(ACTION, frame="camera_link")
    assert h.wait_for(lambda: h.node.counters.rejected["wrong_frame"] == 1)
    h.publish_scene(frame="camera_link")
    assert h.wait_for(lambda: h.node.counters.state_rejected["object_wrong_frame"] >= 1)


# ------------------------------------------------------------------ state faults (14-23)
def test_case_14_no_joint_states_refuses_activation(h):
    h.node.set_parameters([__import__("rclpy").parameter.Parameter("activation_timeout", value=0.3)])
    assert h.node.trigger_configure() == TransitionCallbackReturn.SUCCESS
    assert h.node.trigger_activate() == TransitionCallbackReturn.FAILURE
    assert h.node.lifecycle_state() == "inactive"
    wait_ticks(h, 20)  # the control loop runs on: it publishes nothing
    assert h.sent[0] == 0 and h.commands == []


def test_case_15_stale_joint_states_hold_then_fault():
    """joint_states stop: on a clock the test owns, the node holds at the first tick past the
    hold window (and refuses a new target then), faults at the first tick past
    joint_state_fault_timeout, publishes nothing while faulted, and ~/reset restarts it."""
    h = instrument(Harness(lenient=False, overrides={
        "joint_state_period": 0.02, "joint_state_hold_periods": 5, "joint_state_fault_timeout": 0.4,
        "action_timeout": 0.5, "use_sim_time": True}))
    try:
        clk = SimClock(h).activate()
        clk.step(2)
        h.act(ACTION)
        assert h.wait_for(lambda: len(h.refined) == 1)
        clk.step()  # the last joint state: taken at clk.t
        t_last = h.node.joint_state[1]
        assert t_last == pytest.approx(clk.t, abs=1e-9)
        wd = h.node.sup.watchdog
        hold_at = fault_at = None
        for _ in range(2 * clk.ticks_per(wd.joint_state_fault_timeout)):
            clk.step(feed=False)
            code = h.node.status_code()
            if hold_at is None and code in ("joint_states_stale", "fault"):
                hold_at = clk.t - t_last
                h.act(ACTION)  # no new targets from a stale state (the clock stands still)
                assert h.wait_for(lambda: sum(h.node.counters.rejected.values()) == 1)
                assert h.node.counters.rejected["stale_joint_states"] == 1, h.node.counters.as_dict()
            if code == "fault":
                fault_at = clk.t - t_last
                break
        eps = 1e-9
        assert hold_at is not None and wd.hold_window - eps < hold_at <= wd.hold_window + clk.period + eps, hold_at
        assert fault_at is not None and (wd.joint_state_fault_timeout - eps < fault_at
                                         <= wd.joint_state_fault_timeout + clk.period + eps), fault_at
        assert hold_at < fault_at
        n = h.sent[0]
        clk.step(20, feed=False)
        assert h.sent[0] == n and len(h.commands) == n  # a fault emits no commands
        h.publish_state()  # joint states back
        assert h.wait_for(lambda: abs(h.node.joint_state[0].stamp - clk.t) < 1e-9)
        assert h.node.sup.fresh_state(h.node.now())
        resp = call(h, Trigger, "actionground_node/reset", Trigger.Request())
        assert resp.success and h.node.status_code() != "fault", resp.message
        clk.step()
        assert h.sent[0] == n + 1  # commanding restarted (from the measured position)
    finally:
        h.close()


def test_case_16_17_18_joint_state_mapping_and_bad_samples(active):
    h = active
    perm = [5, 2, 7, 0, 1, 4, 3, 6]
    names = [h.names[i] for i in perm] + ["camera_pan"]
    q = np.append(h.q[perm], 0.5)
    h.stop_feeding()
    h.velocity = h.effort = None  # positions only in these samples
    h.publish_state(q=q + np.append(np.zeros(8), 0.0), names=names)  # reordered plus an unknown joint: fine
    rejected = h.node.counters.state_rejected
    shifted = h.q.copy()
    shifted[0] += 0.01
    h.publish_state(q=np.append(shifted[perm], 0.5), names=names)
    assert h.wait_for(lambda: np.allclose(h.node.joint_state[0].position, shifted, atol=1e-12)), rejected
    h.publish_state(q=h.q[:5], names=h.names[:5])  # missing joints
    h.publish_state(q=h.q[:7], names=h.names)  # length mismatch
    bad = h.q.copy()
    bad[2] = math.nan
    h.publish_state(q=bad)
    assert h.wait_for(lambda: rejected["missing_joint"] == 1 and rejected["length_mismatch"] == 1
                      and rejected["non_finite"] == 1), rejected
    np.testing.assert_allclose(h.node.joint_state[0].position, shifted)  # none of them was stored
    h.velocity, h.effort = [0.0] * 8, [0.0] * 8
    h.start_feeding()


def test_case_19_measured_beyond_limits_faults(h):
    robot, config, _ = build_from_params(load_params(ROOT / "config" / "piper.yaml"))
    hard_hi = robot.envelope().upper[0] + config.execution.position_margin
    h.q[0] = hard_hi + 0.001  # within ros2_control's 0.0087 rad tolerance: accepted
    h.configure_and_activate()
    wait_ticks(h, 40)  # streaming from the clamped position, at the limit: no fault
    assert h.node.status_code() != "fault"
    assert h.wait_for(lambda: len(h.commands) > 0)
    first = np.array(h.commands[0][1])
    # First command = measured clamped onto the hard limit (fault case 19): never outside it.
    assert first[0] == pytest.approx(hard_hi, abs=1e-12)
    for k in range(1, 6):  # drifts further out, slowly (no jump)
        h.q[0] = hard_hi + 0.001 + 0.01 * k
        time.sleep(0.05)  # paces the feeder's samples; nothing depends on its length
    assert h.wait_for(lambda: h.node.status_code() == "fault", 2.0)
    assert "beyond its hard limit" in h.node.sup.fault
    cmds = np.array([c for _, c in h.snapshot(h.commands)])
    assert np.all(cmds[:, 0] <= hard_hi + 1e-12)  # commands never followed it out


def test_case_20_sensor_jump_rejected_then_persistent_fault(active):
    h = active
    h.stop_feeding()
    spike = h.q.copy()
    spike[1] += 1.0
    h.publish_state(q=spike)
    assert h.wait_for(lambda: h.node.counters.state_rejected["jump"] == 1)
    np.testing.assert_allclose(h.node.joint_state[0].position[:6], PIPER_Q)  # the spike was not stored
    for _ in range(5):
        h.publish_state(q=spike)
        time.sleep(0.01)  # paces the samples (distinct stamps); nothing depends on its length
    assert h.wait_for(lambda: h.node.status_code() == "fault", 2.0)
    assert "jump" in h.node.sup.fault  # the sensor fault, not the stale-state timeout
    h.start_feeding()


def test_case_22_missing_velocity_is_estimated(active):
    h = active
    h.velocity = None
    assert h.wait_for(lambda: h.node.joint_state[0].velocity is None)  # a sample without velocities is in use
    h.act(ACTION)
    assert h.wait_for(lambda: len(h.refined) == 1)
    assert h.wait_for(lambda: len(h.debug) == 1)  # its own topic: may come after the refined action
    values = {kv.key: kv.value for kv in h.debug[-1].values}
    assert "velocity_estimated" in values["changes"]


def test_case_23_clock_mismatch_refuses_activation(h):
    h.stamp_offset = -100.0  # stamps from another clock (use_sim_time mismatch)
    assert h.node.trigger_configure() == TransitionCallbackReturn.SUCCESS
    h.wait_matched()
    h.start_feeding()
    assert h.node.trigger_activate() == TransitionCallbackReturn.FAILURE
    assert h.node.lifecycle_state() == "inactive"


# ------------------------------------------------------------------ lifecycle, services, params
def test_case_57_deactivate_mid_motion_halts_smoothly_then_publishers_stop(active):
    h = active
    for _ in range(4):
        h.act([1.0, 1.0, -0.5, 0, 0, 0, -1.0])
        time.sleep(0.05)  # paces the actions (action_timeout is 1 s); nothing depends on its length
    assert h.node.trigger_deactivate() == TransitionCallbackReturn.SUCCESS
    n = arrived(h)  # the last published commands
    cmds = [c for _, c in h.snapshot(h.commands)]
    assert len(cmds) == n
    # Came to rest: the last command is the stream's position at rest. (Not "the last two
    # commands are equal": under load a late tick advances the stream by the periods that
    # passed in one command, so the last one may take the final braking steps together; the
    # envelope is judged at the commands' stamps below.)
    sup = h.node.sup
    assert sup.at_rest() and not sup.active, (sup.streamer.velocity, sup.active)
    np.testing.assert_allclose(cmds[-1][:6], sup.streamer.command[:6], rtol=0, atol=1e-12)
    assert_within_envelope(h, cmds)
    wait_ticks(h, 40)
    assert h.sent[0] == n and len(h.commands) == n  # lifecycle publishers inactive
    h.act(ACTION)
    assert h.wait_for(lambda: h.node.counters.rejected["inactive"] == 1)


def test_shadow_computes_everything_but_commands(active):
    h = active
    resp = call(h, SetBool, "actionground_node/set_shadow", SetBool.Request(data=True))
    assert resp.success, resp.message
    assert h.wait_for(lambda: not h.node.sup.publishing)  # braked to rest: the stream's last command went out
    n = arrived(h)
    h.act(ACTION)
    assert h.wait_for(lambda: len(h.refined) == 1)
    wait_ticks(h, 40)
    assert h.sent[0] == n and len(h.commands) == n and h.node.status_code() == "shadow"


def test_hold_switch_rejects_actions_and_holds(active):
    h = active
    resp = call(h, SetBool, "actionground_node/set_hold", SetBool.Request(data=True))
    assert resp.success, resp.message
    h.act(ACTION)
    assert h.wait_for(lambda: h.node.counters.rejected["hold"] == 1)
    assert h.refined == []


def test_live_mode_switch_validated_by_parameter_callback(active):
    h = active
    from rclpy.parameter import Parameter
    ok = h.node.set_parameters([Parameter("mode", value="baseline")])[0]
    assert ok.successful and h.node.corrector.config.mode == "baseline"
    bad = h.node.set_parameters([Parameter("mode", value="turbo")])[0]
    assert not bad.successful and "mode" in bad.reason
    bad = h.node.set_parameters([Parameter("blend.cap", value=2.0)])[0]
    assert not bad.successful
    ro = h.node.set_parameters([Parameter("robot", value="panda")])[0]
    assert not ro.successful  # read-only: needs a reconfigure
    assert h.node.corrector.config.mode == "baseline"


def test_broken_params_file_is_reported_at_configure():
    h = Harness(config="broken_example.yaml", lenient=False)
    try:
        assert h.node.trigger_configure() == TransitionCallbackReturn.FAILURE
        params = {i.parameter for i in h.node.config_issues}
        assert {"mode", "action_timeout", "blend.cap", "phase.grasp_radius", "joint_state_priod"} <= params, params
    finally:
        h.close()


def test_diagnostics_report_status_and_counters(active):
    h = active
    h.act(ACTION)
    h.act([math.nan] * 7)
    assert h.wait_for(lambda: h.node.counters.received == 2)

    def reports():  # the values of each /diagnostics message, as the node's timer published them
        return [{kv.key: kv.value for kv in m.status[0].values} for m in list(h.diagnostics)]

    # The first report after both actions were counted (diagnostics_period: 1 s).
    assert h.wait_for(lambda: any(v["actions_received"] == "2" for v in reports())), reports()
    values = next(v for v in reports() if v["actions_received"] == "2")
    assert values["actions_received"] == "2" and values["rejected.non_finite"] == "1"
    assert values["mode"] == "actionground_el"


def test_best_effort_joint_state_publishers_reach_the_node(h):
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import JointState
    h.pub_js = h.peer.create_publisher(JointState, h.js_topic, qos_profile_sensor_data)
    h.configure_and_activate()  # activation needs the (best-effort) joint states
    assert h.node.lifecycle_state() == "active"


def test_node_specific_remaps_reach_the_control_loop_subscriptions():
    """Actions and joint_states are taken by the control loop's own helper node; their
    names are resolved by actionground_node, so its remaps (here node-specific) apply."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    h = Harness(cli_args=["--ros-args", "-r", "actionground_node:policy/action:=vla/action",
                          "-r", "actionground_node:joint_states_single:=arm/joint_states"])
    try:
        unmapped = h.pub_act
        h.pub_js = h.peer.create_publisher(JointState, "arm/joint_states", 10)
        h.pub_act = h.peer.create_publisher(Float64MultiArray, "vla/action",
                                            QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        h.configure_and_activate()  # activation needs joint states: they came on the remapped name
        assert h.wait_for(lambda: len(h.commands) > 5)
        h.act(ACTION)
        assert h.wait_for(lambda: len(h.refined) == 1)
        assert unmapped.get_subscription_count() == 0  # nobody listens on the default name
        assert h.node.counters.received == 1
    finally:
        h.close()


def test_sim_time_clock_moves_to_the_control_loop_and_back_on_cleanup():
    """With use_sim_time the control loop takes /clock (its timer runs on that clock); a joint
    state stamped ahead of a lagging /clock counts as received at its stamp, up to one hold
    window ahead (further: rejected); cleanup gives /clock back to rclpy's TimeSource."""
    from builtin_interfaces.msg import Time
    from rosgraph_msgs.msg import Clock

    h = Harness(overrides={"use_sim_time": True})
    try:
        pub_clock = h.peer.create_publisher(Clock, "/clock", 10)

        def set_clock(t):
            pub_clock.publish(Clock(clock=Time(sec=int(t), nanosec=int(round((t % 1.0) * 1e9)))))

        assert h.wait_for(lambda: subscriber_nodes(h, "/clock") == {"actionground_node"})  # rclpy's TimeSource
        assert h.node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        # /clock moved: the control loop's helper node is its only subscriber.
        assert h.wait_for(lambda: subscriber_nodes(h, "/clock") == {CONTROL_NODE}), subscriber_nodes(h, "/clock")
        assert h.wait_for(lambda: pub_clock.get_subscription_count() > 0 and h.pub_js.get_subscription_count() > 0)
        set_clock(5.0)
        assert h.wait_for(lambda: abs(h.node.now() - 5.0) < 1e-9)
        h.stamp_offset = 0.004  # stamped 4 ms ahead of the node's clock
        h.publish_state()
        assert h.wait_for(lambda: h.node.joint_state is not None and abs(h.node.joint_state[0].stamp - 5.004) < 1e-9)
        assert abs(h.node.joint_state[1] - 5.004) < 1e-9
        h.stamp_offset = 0.5  # ahead of a lagging /clock: taken, credited one hold window only
        h.publish_state()
        param = lambda name: h.node.get_parameter(name).value  # noqa: E731
        window = param("joint_state_period") * param("joint_state_hold_periods")
        assert h.wait_for(lambda: abs(h.node.joint_state[0].stamp - 5.5) < 1e-9)
        assert abs(h.node.joint_state[1] - (5.0 + window)) < 1e-9
        h.stamp_offset = 2.0  # further ahead than clock_tolerance: a broken stamp, rejected
        h.publish_state()
        assert h.wait_for(lambda: h.node.counters.state_rejected["future_stamp"] == 1)
        assert abs(h.node.joint_state[0].stamp - 5.5) < 1e-9
        assert h.node.trigger_cleanup() == TransitionCallbackReturn.SUCCESS
        # /clock given back: rclpy's TimeSource (the node's executor) is its only subscriber again.
        assert h.wait_for(lambda: subscriber_nodes(h, "/clock") == {"actionground_node"}), subscriber_nodes(h, "/clock")
        assert h.wait_for(lambda: pub_clock.get_subscription_count() > 0)
        set_clock(6.0)
        assert h.wait_for(lambda: abs(h.node.now() - 6.0) < 1e-9)
    finally:
        h.close()


def test_an_exception_in_the_control_loop_ends_the_node_loudly(h):
    """A control loop that dies must not leave a node that looks alive: the reason is kept
    (main() exits with it) and the context is shut down."""
    h.configure_and_activate()
    assert h.wait_for(lambda: len(h.commands) > 5)

    def boom():
        raise RuntimeError("boom")

    # White-box: a failure inside the control loop's tick can only be injected (no input makes one).
    h.node._on_tick = boom
    assert h.wait_for(lambda: h.node.fatal is not None)
    assert "RuntimeError: boom" in h.node.fatal
    assert h.wait_for(lambda: not h.ctx.ok())


def test_lifecycle_cycles_while_streaming_leave_the_node_alive(h):
    """cleanup / configure / activate again and again under a 200 Hz joint-state stream: the
    control loop is stopped before its entities go (it must never see them destroyed and take
    that for a crash), and each activation streams again from the measured position."""
    h.configure_and_activate()
    n0 = 0
    for _ in range(4):
        assert h.wait_for(lambda: len(h.commands) > n0 + 3)
        assert h.wait_for(lambda: CONTROL_NODE in h.peer.get_node_names())  # its control loop runs
        assert h.node.trigger_deactivate() == TransitionCallbackReturn.SUCCESS
        assert h.node.trigger_cleanup() == TransitionCallbackReturn.SUCCESS
        # The control loop's helper node was destroyed (the node does so only once its loop ended).
        assert h.wait_for(lambda: CONTROL_NODE not in h.peer.get_node_names()), h.peer.get_node_names()
        assert h.node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert h.wait_for(lambda: h.node.joint_state is not None)
        n0 = len(h.snapshot(h.commands))  # the commands of this activation come after these
        assert h.node.trigger_activate() == TransitionCallbackReturn.SUCCESS
    assert h.wait_for(lambda: len(h.commands) > n0 + 3)
    np.testing.assert_allclose(h.snapshot(h.commands)[n0][1][:6], PIPER_Q, atol=1e-6)
    assert h.node.fatal is None and h.ctx.ok()


def test_cleanup_while_the_control_loop_is_inside_a_callback(h):
    """The loop is stopped (joined) before cleanup takes the lock and destroys its entities:
    a callback in progress finishes, and the loop never touches a destroyed subscription."""
    import threading

    h.configure_and_activate()
    assert h.wait_for(lambda: len(h.commands) > 3)
    # White-box: a callback caught mid-way when cleanup starts can only be staged inside the
    # control loop (its callback list, stop event, lock and thread); no interface shows it.
    node, entered = h.node, threading.Event()
    original = node._on_joint_state

    def slow(msg):  # in the loop's thread: a callback still running when cleanup starts
        entered.set()
        node._control_stop.wait(2.0)  # cleanup has begun (it stops the loop first)
        with node._lock:
            original(msg)

    assert node.trigger_deactivate() == TransitionCallbackReturn.SUCCESS  # joint states keep coming
    # The loop reads its (subscription, callback) list in place: patch the joint-state entry.
    for i, (sub, cb) in enumerate(node._control_subs):
        if cb == original:
            node._control_subs[i] = (sub, slow)
    assert entered.wait(2.0)
    assert node.trigger_cleanup() == TransitionCallbackReturn.SUCCESS
    assert not node._control_thread.is_alive()  # the loop has ended: nothing more can happen in it
    assert node.fatal is None and h.ctx.ok()


def test_a_remapped_clock_topic_still_paces_the_node():
    """Several simulators on one domain: /clock remapped for this node reaches its control loop."""
    from builtin_interfaces.msg import Time
    from rosgraph_msgs.msg import Clock

    h = Harness(overrides={"use_sim_time": True}, cli_args=["--ros-args", "-r", "/clock:=/sim1/clock"])
    try:
        pub_clock = h.peer.create_publisher(Clock, "/sim1/clock", 10)
        assert h.node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert h.wait_for(lambda: pub_clock.get_subscription_count() > 0)
        pub_clock.publish(Clock(clock=Time(sec=42, nanosec=500_000_000)))
        assert h.wait_for(lambda: abs(h.node.now() - 42.5) < 1e-9)
    finally:
        h.close()
