"""The execution supervisor's parts on their own (core/joint_gate, scene_gate, action_gate,
stream_clock): each judges its input by the figures it is given and counts into the counters it
is given; and the supervisor hands a live change of either to every part."""

import dataclasses
import math

import numpy as np
import pytest

from actionground_ros.core import ActionCounters, JointStateSample, WatchdogConfig
from actionground_ros.core.action_gate import ActionGate
from actionground_ros.core.joint_gate import JointStateGate
from actionground_ros.core.scene_gate import SceneGate
from actionground_ros.core.stream_clock import StreamClock
from supervisor_world import OBJECT, START_Q, TARGET, World

WD = WatchdogConfig()
Q = START_Q["piper"]


def _sample(stamp: float, q=Q) -> JointStateSample:
    q = np.asarray(q, dtype=float)
    return JointStateSample(stamp, q, np.zeros(q.size), np.zeros(q.size), False)


def _joint_gate():
    w = World("piper")
    return JointStateGate(w.robot_model, WD, ActionCounters()), w.corrector.envelope


def test_joint_gate_rejects_a_repeated_stamp_and_rebases_on_three_that_agree():
    gate, env = _joint_gate()
    assert gate.take(_sample(10.0), 10.0, env, active=True) is None
    gate.take(_sample(10.0), 10.005, env, active=True)  # a frozen driver re-publishing: no news
    assert gate.counters.state_rejected["repeated_stamp"] == 1 and gate.js.received == 10.0
    # The driver's clock went back 5 s: out of order against the reference, until three samples
    # agree with each other and with the time that passed (the reference was the bad one).
    for k in range(3):
        gate.take(_sample(5.0 + 0.005 * k), 10.01 + 0.005 * k, env, active=True)
    assert gate.counters.state_rejected["out_of_order"] == 2
    assert gate.counters.state_rejected["accepted_after_stamp_rebase"] == 1
    assert gate.js.sample.stamp == pytest.approx(5.01) and gate.fresh(10.02) and not gate.fresh(10.1)


@pytest.mark.parametrize("active", [True, False])
def test_joint_gate_reports_a_fault_on_the_fifth_jump_in_a_row_only_while_active(active):
    gate, env = _joint_gate()
    gate.take(_sample(10.0), 10.0, env, active)
    faults = [gate.take(_sample(10.0 + 0.005 * k, Q + 1.0), 10.0 + 0.005 * k, env, active) for k in range(1, 6)]
    if active:
        assert faults[:4] == [None] * 4 and "jump persistently" in faults[4]
        assert gate.counters.state_rejected["jump"] == 5 and np.allclose(gate.js.sample.position, Q)
    else:  # an inactive node takes the arm where it is (moved by hand)
        assert faults == [None] * 5 and gate.counters.state_rejected["jump"] == 0
        assert np.allclose(gate.js.sample.position, Q + 1.0)


def test_scene_gate_rejects_implausible_poses_takes_a_move_seen_three_times_and_ages_by_stamp():
    counters = ActionCounters()
    gate = SceneGate(reach=0.7, watchdog=WD, counters=counters)
    gate.take(OBJECT, TARGET, stamp=10.0, now=10.0, policy_period=0.01)
    assert gate.scene(10.1)[2] == "live"
    gate.take(OBJECT - [0.0, 0.0, 0.1], None, stamp=10.1, now=10.1, policy_period=0.01)
    assert counters.state_rejected["object_below_table"] == 1
    moved = OBJECT + [0.3, 0.0, 0.0]  # 0.3 m in ~0.1 s: faster than scene_max_speed (2 m/s)
    for t in (10.11, 10.12, 10.13):
        gate.take(moved, None, stamp=t, now=t, policy_period=0.01)
    assert counters.state_rejected["object_jump"] == 2 and counters.state_rejected["object_accepted_after_jump"] == 1
    assert np.allclose(gate.object_position, moved)
    # The target's pose (stamped 10.0) is older than scene_timeout: no scene (Branch A needs both).
    obj, tgt, source = gate.scene(10.0 + WD.scene_timeout + 0.01)
    assert source == "none" and tgt is None and np.allclose(obj, moved)


def test_action_gate_takes_a_message_whole_or_rejects_it_whole_counted():
    counters = ActionCounters()
    gate = ActionGate(WD, counters)
    chunk = np.zeros((4, 7))
    taken = gate.take(chunk, 10.0, None, 9.99, True, size=7, policy_period=0.1, accepting=True)
    assert taken.stamped and np.allclose(taken.times, 9.99 + 0.1 * np.arange(4)) and counters.received == 4
    assert gate.take(chunk, 10.01, None, 9.98, True, size=7, policy_period=0.1, accepting=True) is None
    assert gate.take(chunk[:, :6], 10.02, None, None, True, size=7, policy_period=0.1, accepting=True) is None
    assert gate.take(chunk, 10.03, None, None, True, size=7, policy_period=0.1, accepting=False) is None
    assert counters.rejected == {"out_of_order": 4, "wrong_size": 4, "inactive": 4} and counters.received == 16


def test_stream_clock_tells_a_step_of_the_clock_from_a_stall():
    clock = StreamClock(0.005, WD)  # max_command_gap 0.05 s
    assert clock.elapsed(100.0, 1.0, None) == (0.0, None)
    gap, step = clock.elapsed(100.505, 1.005, None)  # the clock stepped 0.5 s, the process ticked on
    assert gap == pytest.approx(0.005) and step == pytest.approx(0.5)
    gap, step = clock.elapsed(101.005, 1.505, None)  # both moved 0.5 s: this process stalled
    assert gap == pytest.approx(0.5) and step is None
    clock.grid_t = 200.0
    assert clock.grid_steps(200.015) == 3 and clock.grid_t == pytest.approx(200.015)  # a late tick caught up
    assert clock.grid_steps(201.0) > 3 and clock.grid_t == 201.0  # a stall: capped, re-anchored at now


def test_stream_clock_on_simulated_time_follows_the_simulator_through_a_clock_glitch():
    clock = StreamClock(0.005, WD)
    clock.sim = True
    clock.elapsed(100.0, 1.0, 100.0)
    # /clock jumps 0.5 s ahead; the simulator's stamps advance 5 ms: a step of the clock alone.
    gap, step = clock.elapsed(100.505, 1.005, 100.005)
    assert gap == pytest.approx(0.005) and step == pytest.approx(0.5)
    assert clock.robot_time(100.505) == pytest.approx(100.005)  # commands stamped on the simulator's time
    # /clock back on the simulator's: the step undone exactly.
    gap, step = clock.elapsed(100.01, 1.01, 100.01)
    assert gap == pytest.approx(0.005) and step == pytest.approx(-0.5) and clock.robot_time(100.01) == 100.01


def test_a_live_change_of_the_figures_and_the_counters_reaches_every_part():
    w = World("piper")
    sup = w.sup
    sup.take_scene(OBJECT, TARGET, stamp=w.t, now=w.t)
    later = w.t + sup.watchdog.scene_timeout + 0.1
    assert sup.scene(later)[2] == "none"
    sup.watchdog = dataclasses.replace(sup.watchdog, scene_timeout=sup.watchdog.scene_timeout + 1.0)
    assert sup.scene(later)[2] == "live"
    fresh = ActionCounters()
    sup.counters = fresh
    sup.take_joint_state(_sample(math.nan), w.t)
    sup.take_actions(np.zeros((1, 6)), w.t)
    assert fresh.state_rejected["bad_timing"] == 1 and fresh.rejected["wrong_size"] == 1 and fresh.received == 1
