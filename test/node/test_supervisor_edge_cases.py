"""Findings of a review of the ExecutionSupervisor / actionground_node change: each test is a
minimal reproduction of one finding; all failed on the reviewed code (9999d83) and pass now
(where the fix chose other semantics than the finding suggested, the test says so).

Supervisor tests run on the injected clock of supervisor_world.World; node tests over real DDS
with node_harness.Harness (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST from conftest)."""

import threading
import time

import numpy as np
import pytest
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter

from supervisor_world import World

ACTION = [0.4, 0.6, -0.4, 0.0, 0.0, 0.0, -1.0]
ROBOTS = ["piper", "panda"]


def moving(w: World, ticks: int = 60) -> None:
    w.run(ticks, action=ACTION, every=int(round(0.05 / w.period)))
    assert w.speed() > 0.05


# ---------------------------------------------------------------- supervisor (injected clock)
@pytest.mark.parametrize("robot", ROBOTS)
def test_reset_after_a_fault_restarts_from_a_single_outlier_sample(robot):
    """reset() clears _order_ref, and the jump check in take_joint_state needs
    ``ref is not None``: the first sample after ~/reset is taken unchecked. After a fault the
    next tick restarts the stream from it: a 1 rad step command from where the arm really is
    (MotionLimitChecker is satisfied only because it is told the outlier is 'measured')."""
    w = World(robot)
    w.activate()
    moving(w)
    w.run(int(0.08 / w.period), feed=False)  # joint_states drop out: fault
    assert w.sup.fault is not None
    w.feed()
    ok, _ = w.sup.reset(w.t)
    assert ok
    true_q = w.q[: w.n].copy()
    w.k += 1
    outlier = w.q.copy()
    outlier[0] += 1.0  # one corrupted sample (before reset it would have been rejected: 'jump')
    w.feed(outlier)
    n = len(w.commands)
    w.tick()
    assert len(w.commands) == n + 1, "the restart command"
    first = w.commands[n][1]
    assert np.max(np.abs(first - true_q)) < 0.05, (
        f"restart command is {np.max(np.abs(first - true_q)):.3f} rad from the arm's real position")


@pytest.mark.parametrize("robot", ROBOTS)
def test_reset_mid_motion_one_outlier_then_healthy_samples_fault(robot):
    """Same hole without a fault: reset mid-motion, one outlier sample is accepted as the state
    (targets are refined from it), and the healthy samples after it are then rejected as
    'jump' until the streak faults the node (a moving arm goes quiet)."""
    w = World(robot)
    w.activate()
    moving(w)
    w.sup.reset(w.t)
    w.k += 1
    outlier = w.q.copy()
    outlier[0] += 1.0
    w.feed(outlier)
    w.tick()
    w.run(20, action=ACTION, every=int(round(0.05 / w.period)))
    assert w.sup.counters.state_rejected["jump"] <= 1, dict(w.sup.counters.state_rejected)
    assert w.sup.fault is None, w.sup.fault


@pytest.mark.parametrize("robot", ROBOTS)
def test_persistently_late_ticks_never_judge_stale_state(robot):
    """tick() skips the staleness judgement on every tick later than 2.5 periods after the
    previous one. A control loop that is persistently slower than that (Python at 1 kHz, an
    overloaded machine, sim faster than real time) never holds or faults, whatever the
    joint_states do: here they stop entirely and commands keep going out for 300 ticks."""
    w = World(robot)
    w.activate()
    moving(w, 40)
    wd = w.sup.watchdog
    for _ in range(300):
        w.k += 3  # every tick 3 periods after the last one; no joint_states at all
        w.tick()
    assert w.sup.state_age(w.t) > 10 * wd.joint_state_fault_timeout
    assert w.sup.fault is not None, (f"joint_states {w.sup.state_age(w.t):.2f} s old, status "
                                     f"{w.sup.status_code()}, {w.sup.executor_stalls} 'stalls'")


@pytest.mark.parametrize("robot", ROBOTS)
def test_one_sample_taken_late_after_a_freeze_locks_out_every_later_sample(robot):
    """A freeze of the whole machine (driver and node) for 100 ms: the driver publishes the
    sample it acquired just before, then fresh ones. The late one becomes _order_ref with a
    receive time 100 ms after its stamp; every later, healthy sample then 'advances faster than
    time passed' and is rejected as stamp_jump, forever (fault; only ~/reset recovers). README:
    'one bad stamp cannot poison the ones after it'."""
    w = World(robot)
    w.activate()
    moving(w, 40)
    w.k += 1
    acquired = w.t
    w.k += int(round(0.1 / w.period))
    w.feed(stamp=acquired)  # taken 100 ms after its stamp (a stall: the tick is late, not judged)
    w.tick()
    w.run(200)
    # Two samples rejected against the late reference, the third (consistent with them) rebases.
    assert w.sup.counters.state_rejected["stamp_jump"] <= 2, dict(w.sup.counters.state_rejected)
    assert w.sup.fault is None, w.sup.fault


@pytest.mark.parametrize("sim", [True, False])
def test_first_sample_after_reset_with_a_future_stamp_poisons_the_stream(sim):
    """reset() clears the stamp reference; the next sample is not checked against time passed.
    With clock_follows_stamps (sim, the node takes /clock) the future check is skipped
    altogether, so any stamp (+1e6 s) becomes the reference; on wall time, anything up to
    clock_tolerance (1 s). Every healthy sample after it is then out_of_order: fault."""
    w = World("piper")
    w.activate()
    w.run(10)
    w.sup.reset(w.t)  # e.g. the per-episode reset of a sim run
    w.k += 1
    w.sup.take_joint_state(w.sample(stamp=w.t + (1e6 if sim else 0.9)), w.t, clock_follows_stamps=sim)
    w.tick()
    for _ in range(100):
        w.k += 1
        w.sup.take_joint_state(w.sample(), w.t, clock_follows_stamps=sim)
        w.tick()
    assert w.sup.counters.state_rejected["out_of_order"] <= 2, dict(w.sup.counters.state_rejected)
    assert w.sup.fault is None, w.sup.fault


@pytest.mark.parametrize("what", ["hold", "shadow", "reset", "fault_then_reset"])
def test_a_target_discarded_before_any_tick_is_not_counted_executed(what):
    """An action's target is set (pending), then hold / shadow / reset halts the streamer (or a
    fault and reset restart it from the measured position) before any control tick streamed it.
    The arm never moves toward it, yet the next tick counts it executed (README: executed = its
    target reached a control tick). It was superseded."""
    w = World("piper")
    w.activate()
    w.run(5)
    w.k += 1
    w.feed()
    w.act(ACTION)
    c = w.sup.counters
    assert c.pending == 1
    if what == "hold":
        w.sup.set_hold(True)
    elif what == "shadow":
        w.sup.set_shadow(True)
    elif what == "reset":
        w.sup.reset(w.t)
    else:
        w.sup.set_fault("test")
        w.sup.reset(w.t)
    w.run(200)
    cmds = np.array([q for _, q in w.commands])
    assert np.max(np.abs(cmds - cmds[0])) == 0.0  # the arm never moved toward that target
    assert c.balanced()
    assert c.executed == 0 and c.superseded == 1, c.as_dict()


def test_stamp_zero_driver_activation_refusal_names_the_cause():
    """take_joint_state deliberately tolerates stamp 0 (ordering skipped), but activate() always
    refuses such a driver (skew = now - 0), with a message that blames use_sim_time. Either
    support it or say what is wrong (unstamped joint_states)."""
    w = World("piper")
    w.feed(stamp=0.0)
    out, why = w.sup.activate(w.t)
    assert out is not None or ("stamp" in why and ("0" in why.split("stamps")[0] or "unstamped" in why
                                                   or "not stamped" in why or "zero" in why)), why


# ---------------------------------------------------------------- node over DDS
@pytest.fixture
def h():
    from node_harness import Harness
    harness = Harness()
    yield harness
    harness.close()


# The node tests record the same way as test_node_safety (every command handed to the publisher).
from test_node_safety import drive as _drive, start as _start  # noqa: E402


def _speed(rec, period) -> float:
    qs = np.array([q for _, q in rec[-3:]])
    return float(np.max(np.abs(np.diff(qs, axis=0)))) / period


def test_node_use_sim_time_change_while_active_is_refused(h):
    """use_sim_time is accepted while active (not in NODE_PARAMS, so not frozen): the node's
    clock switches mid-motion, the command timer (on that clock) stops, the arm's commands stop
    dead at speed and the status stays 'ok' (no tick, no watchdog)."""
    rec = _start(h)
    _drive(h, 0.3)
    (r,) = h.node.set_parameters([Parameter("use_sim_time", value=True)])
    n, v = len(rec), _speed(rec, h.node.command_period)
    _drive(h, 0.3)
    assert not r.successful, (f"accepted while active: moving at {v:.2f} rad/s, then {len(rec) - n} commands, "
                              f"status {h.node.status_code()}")


def test_node_on_shutdown_changes_the_supervisor_without_the_lock(h):
    """on_shutdown calls self.sup.stop() before taking self._lock, racing the control loop's
    tick (chunk deque, pending/executed counters, publishing)."""
    _start(h)
    _drive(h, 0.2)
    h.node._lock.acquire()  # stands for the control loop inside a tick
    t = threading.Thread(target=h.node.on_shutdown, args=(None,), daemon=True)
    try:
        t.start()
        time.sleep(0.3)
        changed_under_lock = not h.node.sup.active
    finally:
        h.node._lock.release()
        t.join(10.0)
    assert not changed_under_lock, "supervisor stopped while another thread held the node's lock"


def test_node_shutdown_while_moving_brakes_first(h):
    """Lifecycle shutdown from active (ros2 lifecycle set ... shutdown) goes quiet at once, at
    speed: it does not take the deactivate path's smooth halt."""
    rec = _start(h)
    _drive(h, 0.3)
    assert _speed(rec, h.node.command_period) > 0.05, "moving"
    streamer = h.node.streamer
    h.node.trigger_shutdown()  # returns once the halt ended (or its 5 s bound)
    # The stream ends at rest: its last step is at most the one a stream reaching rest can end
    # on, a_max dt^2 (a stop at speed, 0.05 rad/s and more here, is 10x that and more). It used
    # to require a last step of exactly 0 (a repeated rest command), which a late tick under
    # load skips: the last step was 4.7e-5 rad with two CPU hogs.
    period = h.node.command_period
    amax = np.asarray(streamer.envelope.acceleration, dtype=float)[:6]
    last = np.array([q for _, q in rec[-2:]])
    step = np.abs(np.diff(last, axis=0))[0]
    assert np.all(step <= amax * period ** 2 + 1e-12) and not np.any(streamer.velocity), (
        f"last commands at {_speed(rec, period):.3f} rad/s (step {step}), then nothing")
    n = len(rec)
    assert not h.wait_for(lambda: len(rec) > n, 0.2), "a command after the shutdown"


def test_node_diagnostics_period_live_change_applies_or_is_refused(h):
    """diagnostics_period is declared live and accepted while active, but the timer keeps the
    period it was created with at configure."""
    _start(h)
    (r,) = h.node.set_parameters([Parameter("diagnostics_period", value=0.1)])
    if not r.successful:
        return
    n = len(h.snapshot(h.diagnostics))
    time.sleep(1.05)
    assert len(h.snapshot(h.diagnostics)) - n >= 5, "accepted, but /diagnostics still at the old period"
