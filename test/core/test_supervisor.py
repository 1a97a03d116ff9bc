"""ExecutionSupervisor on an injected clock: every path that emits a command keeps the
motion-safety invariant (issue 9, items 1, 4, 5, 9-13), checked by MotionLimitChecker on
every command of every test."""

import dataclasses
import math

import numpy as np
import pytest

from actionground_ros.core import Change, WatchdogConfig
from actionground_ros.core.supervisor import STATUS
from actionground_ros.nodes.parameters import NODE_PARAMS
from actionground_ros.core import MotionLimitChecker
from supervisor_world import OBJECT, START_Q, TARGET, World

ACTION = [0.4, 0.6, -0.4, 0.0, 0.0, 0.0, -1.0]


@pytest.fixture(params=["piper", "panda"])
def world(request):
    w = World(request.param)
    w.activate()
    yield w
    assert w.checker.violations == [], w.checker.violations[:5]
    assert w.sup.counters.balanced(), w.sup.counters.as_dict()


def moving(w: World, ticks: int = 60) -> float:
    w.run(ticks, action=ACTION, every=int(round(0.05 / w.period)))
    assert w.speed() > 0.05, "the arm should be moving for this test"
    return w.speed()


def test_first_command_is_the_measured_position(world):
    t, first = world.commands[0]
    np.testing.assert_allclose(first, world.q[: world.n], atol=1e-12)


def test_item1_shadow_on_brakes_then_quiet_off_restarts_from_measured(world):
    w = world
    moving(w)
    w.sup.set_shadow(True)
    n_before = len(w.commands)
    w.run(400, action=ACTION, every=10)  # the policy keeps acting: refined, not executed
    braking = w.commands[n_before:]
    assert braking, "shadow on mid-motion must brake through the streamer, not stop dead"
    assert np.allclose(braking[-1][1], braking[-2][1], atol=0.0), "came to rest before going quiet"
    quiet_from = braking[-1][0]
    assert w.commands[-1][0] == quiet_from, "nothing published while shadow is on and at rest"
    assert w.sup.counters.rejected["shadow"] > 0 and w.sup.status_code() == "shadow"
    # Someone moved the arm while it was not commanded: shadow off starts where it is now.
    w.q[0] += 0.01
    w.sup.set_shadow(False)
    w.run(1)
    t, first = w.commands[-1]
    assert t > quiet_from
    np.testing.assert_allclose(first, w.q[: w.n], atol=1e-12)
    moving(w)  # and the stream goes on within the limits (checked by the fixture)


def test_item4_reset_mid_motion_halts_smoothly_and_keeps_the_last_command(world):
    w = world
    v = moving(w)
    ok, msg = w.sup.reset(w.t)
    assert ok and "halting" in msg
    w.run(400)
    # Braked at the acceleration limit, from v to rest: at least v / a_max of motion.
    a = float(np.min(w.corrector.envelope.acceleration))
    cmds = np.array([c for _, c in w.commands])
    assert np.allclose(cmds[-1], cmds[-2], atol=0.0)
    assert w.sup.status_code() == "waiting_for_action"
    assert v / a > w.period  # a stop in one tick would have been a violation (checker)


@pytest.mark.parametrize("robot", ["piper", "panda"])
def test_item5_reset_refused_while_a_joint_is_beyond_its_hard_limit(robot):
    w = World(robot)
    w.q[0] = w.corrector.envelope.hard_upper[0] - 0.01
    w.activate()
    w.q[0] = w.sup.hard_upper[0] + 0.05  # pushed out (within the jump tolerance)
    w.run(3)
    assert w.sup.status_code() == "fault" and "beyond its hard limit" in w.sup.fault
    n = len(w.commands)
    ok, msg = w.sup.reset(w.t)
    assert not ok and "refused" in msg and "joint1" in msg
    w.run(50)
    assert len(w.commands) == n, "no command while the arm is beyond its limit"
    # Moved back inside by hand: reset restarts from the measured position.
    w.q[0] = w.sup.hard_upper[0] - 0.01
    w.run(2)
    ok, msg = w.sup.reset(w.t)
    assert ok, msg
    q_then = w.q[: w.n].copy()
    w.run(5)
    np.testing.assert_allclose(w.commands[n][1], q_then, atol=1e-6)
    assert w.checker.violations == []


@pytest.mark.parametrize("robot", ["piper", "panda"])
def test_item5_activation_in_the_overshoot_tolerance_clamps_onto_the_hard_limit(robot):
    w = World(robot)
    hard = w.corrector.envelope.hard_upper[0]
    w.q[0] = hard + 0.005  # within max_measured_overshoot 0.0087
    w.activate()
    first = w.commands[0][1]
    assert first[0] == pytest.approx(hard, abs=1e-12)
    w.run(200)
    cmds = np.array([c for _, c in w.commands])
    assert np.all(cmds[:, 0] <= hard + 1e-12)
    assert np.all(np.diff(cmds[:, 0]) <= 1e-12), "motion back inside only"
    assert cmds[-1, 0] <= w.corrector.envelope.upper[0] + 1e-9
    assert w.checker.violations == []


@pytest.mark.parametrize("robot", ["piper", "panda"])
def test_item5_activation_refused_beyond_the_tolerance(robot):
    w = World(robot)
    w.q[0] = w.corrector.envelope.hard_lower[0] - 0.02
    w.feed()
    out, why = w.sup.activate(w.t)
    assert out is None and "beyond its hard limit" in why and "max_measured_overshoot" in why


def test_deactivate_brakes_through_the_streamer(world):
    w = world
    moving(w)
    ticks = w.deactivate()
    assert ticks > 1 and not w.sup.active
    n = len(w.commands)
    w.act(ACTION)
    w.run(20)
    assert len(w.commands) == n and w.sup.counters.rejected["inactive"] == 1


def test_hold_brakes_and_holds(world):
    w = world
    moving(w)
    w.sup.set_hold(True)
    w.run(400, action=ACTION, every=10)
    assert np.allclose(w.commands[-1][1], w.commands[-2][1], atol=0.0)
    assert w.sup.counters.rejected["hold"] > 0


def test_item11_frozen_stamps_go_stale(world):
    w = world
    frozen = w.t
    for _ in range(40):
        w.k += 1
        w.feed(stamp=frozen)
        w.tick()
    assert w.sup.counters.state_rejected["repeated_stamp"] >= 39
    assert w.sup.status_code() == "fault" and "stale" in w.sup.fault


def test_item11_a_sample_from_the_future_does_not_poison_later_ones(world):
    w = world
    w.k += 1
    w.feed(stamp=w.t + 1e6)
    w.tick()
    w.k += 1
    w.feed(stamp=w.t + 0.5)  # within clock_tolerance but ahead of the time that passed
    w.tick()
    w.run(100)
    c = w.sup.counters.state_rejected
    assert c["future_stamp"] == 1 and c["stamp_jump"] == 1 and c["out_of_order"] == 0
    assert w.sup.status_code() != "fault"


def test_item11_a_publisher_clock_that_steps_is_taken_again_after_three_samples(world):
    w = world
    w.stamp_offset = 0.5  # the publisher's clock stepped forward (NTP) and stays there
    w.run(30)
    c = w.sup.counters.state_rejected
    assert c["stamp_jump"] == 2 and c["accepted_after_stamp_rebase"] == 1, dict(c)
    assert w.sup.status_code() != "fault", w.sup.fault
    assert w.sup.js[0].stamp == pytest.approx(w.t + 0.5)
    ok, msg = w.sup.reset(w.t)  # and ~/reset takes whatever clock the stream has now
    assert ok, msg
    w.run(30)
    assert w.sup.status_code() != "fault", w.sup.fault


def test_item11_reset_recovers_a_fault_from_a_clock_that_jumped_backwards(world):
    w = world
    w.stamp_offset = -0.5  # a publisher clock stepped back: every sample "out of order"...
    w.run(2)
    w.run(30)  # ...until three agree with each other: taken again, no fault
    assert w.sup.status_code() != "fault", w.sup.fault
    assert w.sup.counters.state_rejected["out_of_order"] == 2


def test_item12_a_chunk_beyond_the_horizon_is_rejected_whole(world):
    w = world
    w.act(np.tile(ACTION, (10000, 1)))
    assert w.sup.counters.rejected["chunk_too_long"] == 10000 and not w.sup.chunk


def test_item12_policy_silence_mid_chunk_halts(world):
    w = World(world.robot_model.name, overrides={"policy_timeout": 0.3, "max_chunk_horizon": 2.0})
    w.activate()
    h = 40  # 2 s at 20 Hz
    w.act(np.tile(ACTION, (h, 1)))
    w.run(int(round(1.0 / w.period)))
    c = w.sup.counters
    assert c.rejected["policy_timeout"] > 0 and not w.sup.chunk
    assert c.executed < h and c.balanced()
    assert np.allclose(w.commands[-1][1], w.commands[-2][1], atol=0.0)  # halted
    assert w.checker.violations == []


@pytest.mark.parametrize("robot", ["piper", "panda"])
def test_item13_stale_state_holds_and_faults_within_one_period_of_the_figures(robot):
    w = World(robot)
    w.activate()
    w.run(20, action=ACTION, every=10)
    wd = w.sup.watchdog
    t_last = w.t
    hold_at = fault_at = None
    refused_at = None
    for _ in range(int(0.2 / w.period)):
        w.k += 1
        before = w.sup.counters.rejected["stale_joint_states"]
        w.act(ACTION)
        if refused_at is None and w.sup.counters.rejected["stale_joint_states"] > before:
            refused_at = w.t - t_last
        w.tick()
        if hold_at is None and w.sup.state_stale:
            hold_at = w.t - t_last
        if fault_at is None and w.sup.fault is not None:
            fault_at = w.t - t_last
    eps = 1e-9
    assert wd.hold_window < hold_at <= wd.hold_window + w.period + eps, hold_at
    assert refused_at <= wd.hold_window + w.period + eps, refused_at
    assert wd.joint_state_fault_timeout < fault_at <= wd.joint_state_fault_timeout + w.period + eps, fault_at
    assert w.checker.violations == []


def test_item13_a_stall_of_this_process_is_not_a_stale_state(world):
    w = world
    w.run(10)
    # 100 ms without a tick, the inputs of that time queued and taken just before it.
    for _ in range(int(0.1 / w.period)):
        w.k += 1
    w.feed()
    w.tick()
    assert w.sup.fault is None and w.sup.executor_stalls == 1


@pytest.mark.parametrize("robot", ["piper", "panda"])
def test_item9_limits_changed_while_inactive_apply_at_activation(robot):
    w = World(robot, params={"execution.velocity_fraction": 0.1})
    w.activate()
    w.run(400, action=ACTION, every=int(round(0.05 / w.period)))
    v = np.abs(np.diff(np.array([c for _, c in w.commands]), axis=0)) / w.period
    assert np.all(v <= w.corrector.envelope.velocity * (1 + 1e-6))
    assert np.max(v) > 0.5 * np.min(w.corrector.envelope.velocity)  # it did move
    assert w.checker.violations == []


def test_item10_watchdog_cross_checks():
    base = {p.name: p.default for p in NODE_PARAMS}
    ok = WatchdogConfig.from_params(base)
    assert ok.issues(0.05) == []
    bad = WatchdogConfig.from_params(dict(base, joint_state_fault_timeout=0.001))
    assert [i.parameter for i in bad.issues(0.05)] == ["joint_state_fault_timeout"]
    bad = WatchdogConfig.from_params(dict(base, action_timeout=0.01, max_chunk_horizon=0.01, policy_timeout=0.01))
    assert {i.parameter for i in bad.issues(0.05)} == {"action_timeout", "max_chunk_horizon", "policy_timeout"}


def test_counters_balance_through_every_path(world):
    w = world
    moving(w)
    w.act(np.tile(ACTION, (8, 1)))
    w.run(30)
    w.sup.set_shadow(True)
    w.run(50, action=ACTION, every=5)
    w.sup.set_shadow(False)
    w.sup.set_hold(True)
    w.run(20, action=ACTION, every=5)
    w.sup.set_hold(False)
    w.act(np.tile(ACTION, (8, 1)))
    w.sup.reset(w.t)
    w.run(20)
    w.deactivate()
    c = w.sup.counters
    assert c.balanced() and c.pending == 0 and c.queued == 0, c.as_dict()
    assert math.isclose(c.received, c.executed + c.superseded + c.skipped_late + sum(c.rejected.values()))


@pytest.mark.parametrize("robot", ["piper", "panda"])
@pytest.mark.parametrize("seed", [1, 2])
def test_property_run_short_form(robot, seed):
    """The system-level property run (scripts/reliability runs 10^5 steps per robot)."""
    from supervisor_world import property_run
    r = property_run(robot, 2000, seed)
    assert r["violations"] == 0, r["first_violations"]
    assert r["unbalanced"] == 0
    assert r["executed"] > 200 and r["streams"] >= 2, r  # it did move, and restarted
    assert r["peak_acceleration"] > 0.5, r  # near the limits, not idling


@pytest.mark.parametrize("robot", ["piper", "panda"])
def test_a_stall_longer_than_max_command_gap_restarts_the_motion_from_rest(robot):
    """Found by the process fault injection: after a 0.3 s SIGSTOP of the node the stream resumed
    at its old speed against an arm its driver had held at the last command (189 rad/s^2)."""
    w = World(robot)
    w.activate()
    moving(w)
    last = w.commands[-1][1]
    w.k += int(round(0.3 / w.period))  # stalled: the driver held the last command, the arm is there
    w.feed()
    w.act(ACTION)
    w.tick()
    np.testing.assert_array_equal(w.commands[-1][1], last)  # from rest at the held command
    w.run(40, action=ACTION, every=10)
    assert w.sup.stall_restarts == 1 and w.speed() > 0.05  # and on toward the target
    # The checker judges the stream after the gap from rest at the last command (the hold).
    assert w.checker.violations == []


def test_the_checker_catches_a_stream_resuming_at_speed_after_a_hold(world):
    """The negative control of the test above: without the re-seat the checker fails."""
    w = world
    moving(w)
    w.sup.watchdog = type(w.sup.watchdog)(**dict(vars(w.sup.watchdog), max_command_gap=10.0))
    w.k += int(round(0.3 / w.period))
    w.feed()
    w.tick()
    # (the supervisor now catches up the gap it does not take for a stall: a jump after the hold)
    assert w.checker.violations and "over its limit" in w.checker.violations[0]
    w.checker.violations.clear()  # (the fixture asserts none are left)


def test_a_short_stall_continues_the_stream(world):
    w = world
    moving(w)
    w.k += 3  # 3 periods late (Python jitter at 1 kHz): the downstream still interpolates
    w.feed()
    w.tick()
    assert w.sup.stall_restarts == 0 and w.sup.executor_stalls == 1


def test_a_measured_gripper_beyond_its_range_is_commanded_inside_it():
    w = World("piper")
    lo, hi = sorted(w.robot_model.gripper_range)
    w.q[w.n] = hi + 2e-6  # a simulator's open finger reads a hair beyond
    w.activate()
    out_gripper = w.sup.gripper_target
    assert lo <= out_gripper <= hi


# ------------------------------------------------------------------ issue 11: no scene, latency-aware chunks
MODES = ("baseline", "temporal", "actionground", "actionground_el")


@pytest.mark.parametrize("mode", MODES)
def test_without_scene_poses_every_mode_refines_and_moves(mode):
    """No object perception: every mode executes; Branch A is off (flagged no_scene, status
    no_scene in the modes that have one), never rejected.no_scene."""
    w = World("piper", params={"mode": mode})
    w.sup.object_position = w.sup.target_position = None  # World feeds a scene: take it away
    w.activate()
    steps = []
    record = w.record

    def keep_steps(out):
        if out is not None:
            steps.extend(out.steps)
        record(out)

    w.record = keep_steps
    start = w.q[: w.n].copy()
    moving(w)
    c = w.sup.counters
    assert c.executed > 0 and "no_scene" not in c.rejected, c.as_dict()
    assert np.max(np.abs(w.q[: w.n] - start)) > 0.01
    assert all(r.ok and r.diagnostics.changes & Change.NO_SCENE for r, _ in steps)
    expected = "no_scene" if mode in ("actionground", "actionground_el") else "ok"
    assert w.sup.status_code() == expected and STATUS[expected][0] == ("warn" if expected == "no_scene" else "ok")
    assert w.sup.values()["scene"] == "none"
    if mode in ("actionground", "actionground_el"):
        # Branch A off: no phase correction moved the action (only the execution layers act).
        assert all(np.array_equal(r.diagnostics.branch_a, a) for r, a in steps)
    assert w.checker.violations == [] and c.balanced()


def test_scene_poses_age_by_their_stamps_and_static_positions_stand_in():
    w = World("piper", params={"mode": "actionground"}, overrides={"scene_timeout": 0.2})
    w.activate()
    w.sup.take_scene(OBJECT, TARGET, stamp=w.t - 0.15, now=w.t)  # arrives 150 ms old
    w.run(1, action=ACTION)
    assert w.sup.scene_source == "live"
    w.run(int(round(0.1 / w.period)), action=ACTION, every=10)  # now 250 ms old
    assert w.sup.scene_source == "none" and w.sup.status_code() == "no_scene"
    # A fixed setup: the static positions stand in for the missing pose.
    w.sup.watchdog = dataclasses.replace(w.sup.watchdog, static_scene=True,
                                         static_object_position=tuple(OBJECT), static_target_position=tuple(TARGET))
    w.run(10, action=ACTION, every=10)
    assert w.sup.scene_source == "static" and w.sup.status_code() == "ok"
    assert w.checker.violations == [] and w.sup.counters.balanced()


def test_watchdog_rejects_an_unknown_seam_and_a_malformed_static_position():
    base = {p.name: p.default for p in NODE_PARAMS}
    bad = WatchdogConfig.from_params(dict(base, chunk_seam="average", static_target_position=[0.1, 0.2]))
    assert {i.parameter for i in bad.issues(0.05)} == {"chunk_seam", "static_target_position"}


def step_log(w: World) -> list:
    """Every refinement as (refine time, timeline time of the step, raw action as a tuple)."""
    log = []
    record = w.record

    def keep(out):
        if out is not None:
            for _, a_raw in out.steps:
                log.append((w.t, w.sup.step_time, tuple(np.asarray(a_raw).tolist())))
        record(out)

    w.record = keep
    return log


def chunk(t_obs: float, h: int, tag: int, amplitude: float = 0.4) -> np.ndarray:
    """A policy's chunk for the observation at ``t_obs``: a slow oscillation (each step the
    action for its own time), tagged in the rotation so every step is identifiable."""
    t = t_obs + 0.05 * np.arange(h)
    a = np.zeros((h, 7))
    a[:, 0] = amplitude * np.sin(2 * np.pi * t / 2.0)
    a[:, 1] = amplitude * np.cos(2 * np.pi * t / 2.0)
    a[:, 3] = 1e-4 * tag
    a[:, 4] = 1e-5 * np.arange(h)
    a[:, 6] = -1.0
    return a


def run_policy(w: World, latency: float, seam_steps_apart: int = 4, h: int = 16, seconds: float = 3.0,
               jitter: float = 0.0, seed: int = 0):
    """A policy server: an observation every ``seam_steps_apart`` policy periods, its
    ``h``-step chunk delivered ``latency`` later, stamped with the observation's time."""
    rng = np.random.default_rng(seed)
    period = w.corrector.config.action.policy_period
    every = int(round(seam_steps_apart * period / w.period))
    lag = int(round(latency / w.period))
    pending = {}  # tick of delivery -> (stamp, actions, tag)
    ids = {}
    unbalanced = 0
    for i in range(int(round(seconds / w.period))):
        w.k += 1
        w.feed()
        if i % every == 0:
            tag = len(ids) + 1
            a = chunk(w.t, h, tag, 0.4 * (1.0 + jitter * rng.uniform(-1, 1)))
            pending[w.k + lag] = (w.t, a, tag)
            ids.update({tuple(row.tolist()): (tag, j, w.t + period * j) for j, row in enumerate(a)})
        if w.k in pending:
            stamp, a, _ = pending.pop(w.k)
            w.act(a, offsets=period * np.arange(len(a)), stamp=stamp)
        w.tick()
        unbalanced += not w.sup.counters.balanced()
    return ids, unbalanced


@pytest.mark.parametrize("robot", ["piper", "panda"])
@pytest.mark.parametrize("latency", [0.0, 0.05, 0.15, 0.3])
@pytest.mark.parametrize("seam", ["replace", "ensemble", "crossfade", "carry"])
def test_latency_aware_chunks_overlapping_on_the_observation_timeline(robot, latency, seam):
    w = World(robot, overrides={"chunk_seam": seam})
    w.activate()
    log = step_log(w)
    ids, unbalanced = run_policy(w, latency, jitter=0.3)
    c = w.sup.counters
    period = w.corrector.config.action.policy_period
    assert unbalanced == 0, c.as_dict()
    assert w.checker.violations == [], w.checker.violations[:3]  # continuous across every seam
    assert "stale" not in c.rejected and c.action_timeouts == 0, c.as_dict()  # never halted between chunks
    times = [s for _, s, _ in log]
    # None executed twice, none out of order: the timeline only moves forward.
    assert all(b > a + 0.5 * period for a, b in zip(times, times[1:])), times[:20]
    # Each step runs in its own slot, the one that contains the time it is refined at.
    assert all(-1e-9 <= now - s < period + 1e-9 for now, s, _ in log)
    # One step per policy period from the first chunk on (nothing missing but the skipped ones).
    assert len(log) >= int((3.0 - latency) / period) - 2, len(log)
    # The first chunk (no older one): its steps whose time had passed were skipped.
    skipped_first = int(round(latency / period))
    if seam == "replace":
        executed = [ids[raw] for _, _, raw in log]
        assert len(set(executed)) == len(executed)
        assert executed[0][:2] == (1, skipped_first), executed[:3]
        assert all(abs(t_step - s) < 1e-9 for (_, _, t_step), (_, s, _) in zip(executed, log))
        assert c.skipped_late >= skipped_first
    assert c.skipped_late + c.superseded > 0 or latency == 0.0


@pytest.mark.parametrize("latency", [0.15, 0.3])
def test_a_single_late_chunk_executes_its_remaining_steps(latency):
    w = World("piper", overrides={"action_timeout": 0.1})
    w.activate()
    log = step_log(w)
    a = chunk(w.t, 8, 1)
    stamp = w.t
    w.run(int(round(latency / w.period)))
    w.act(a, offsets=0.05 * np.arange(8), stamp=stamp)
    w.run(int(round(0.6 / w.period)))
    c = w.sup.counters
    late = int(round(latency / 0.05))
    assert c.skipped_late == late and c.executed == 8 - late, c.as_dict()
    assert [raw for _, _, raw in log] == [tuple(r.tolist()) for r in a[late:]]
    assert w.checker.violations == [] and c.balanced()


def test_a_chunk_whose_last_step_is_past_is_rejected_stale():
    w = World("piper", overrides={"action_timeout": 0.1})
    w.activate()
    stamp = w.t
    w.run(int(round((0.35 + 0.15) / w.period)))  # last step at +0.35 s, now +0.5 s
    w.act(chunk(stamp, 8, 1), offsets=0.05 * np.arange(8), stamp=stamp)
    c = w.sup.counters
    assert c.rejected["stale"] == 8 and c.executed == 0 and c.balanced()


def two_chunks(overrides: dict, dx: tuple, h: int, seam: float, then: float) -> tuple:
    """Two stamped chunks of ``h`` steps (0.05 s apart), each a constant dx (``dx[0]``, then
    ``dx[1]``), the second observed ``seam`` s after the first and run for ``then`` s: (World,
    the dx of every step refined, in order)."""
    w = World("piper", overrides=overrides)
    w.activate()
    log = step_log(w)
    t0 = w.t
    w.act(np.tile([dx[0], 0, 0, 0, 0, 0, -1.0], (h, 1)), offsets=0.05 * np.arange(h), stamp=t0)
    w.run(int(round(seam / w.period)) - 1)
    w.act(np.tile([dx[1], 0, 0, 0, 0, 0, -1.0], (h, 1)), offsets=0.05 * np.arange(h), stamp=t0 + seam)
    w.run(int(round(then / w.period)))
    return w, np.array([raw[0] for _, _, raw in log])


def test_ensemble_averages_the_overlapping_predictions_act_style():
    # the second chunk overlaps steps 2..7 of the first
    w, dx = two_chunks({"chunk_seam": "ensemble", "chunk_ensemble_decay": 0.0}, (0.2, 0.4), 8, 0.1, 0.6)
    # Steps 0, 1 of the first; six steps the mean of both; the second's last two alone.
    np.testing.assert_allclose(dx, [0.2, 0.2] + [0.3] * 6 + [0.4, 0.4], atol=1e-12)
    c = w.sup.counters
    assert c.superseded == 6 and c.executed == 10 and c.balanced(), c.as_dict()
    assert w.checker.violations == []


def test_crossfade_fades_from_the_older_chunk_over_k_steps():
    w, dx = two_chunks({"chunk_seam": "crossfade", "chunk_seam_steps": 3}, (0.2, 0.6), 8, 0.1, 0.6)
    np.testing.assert_allclose(dx, [0.2, 0.2, 0.3, 0.4, 0.5] + [0.6] * 5, atol=1e-12)
    assert w.checker.violations == [] and w.sup.counters.balanced()


def test_carry_starts_the_newer_chunk_on_the_older_ones_step_and_counts_it():
    w, dx = two_chunks({"chunk_seam": "carry"}, (0.2, 0.6), 16, 0.4, 1.0)
    assert len(dx) == 24
    # The seam's step is the older chunk's; the offset of 0.4 is spread over the 8 steps up to
    # where the next seam would be, with no net displacement; then the newer chunk alone.
    np.testing.assert_allclose(dx[:9], 0.2, atol=1e-12)
    assert np.abs(np.diff(dx)).max() < 0.25 and dx[8:16].sum() == pytest.approx(0.6 * 8, abs=1e-9)
    np.testing.assert_array_equal(dx[16:], 0.6)
    assert (w.sup.seams_carried, w.sup.carried_steps) == (1, 8)
    v = w.sup.values()
    assert (v["seams_carried"], v["carried_steps"]) == (1, 8)
    # The same limiter as every command: the stream stays within the envelope.
    assert w.checker.violations == [] and w.sup.counters.balanced(), w.sup.counters.as_dict()


def test_carry_leaves_single_step_actions_as_replace_does():
    commands = {}
    for seam in ("replace", "carry"):
        w = World("piper", overrides={"chunk_seam": seam})
        w.activate()
        for k in range(40):
            w.act(np.array([0.3 * math.sin(0.4 * k), 0.2 * math.cos(0.3 * k), 0.0, 0, 0, 0, -1.0]))
            w.run(10)
        assert w.sup.seams_carried == 0
        commands[seam] = np.array([c for _, c in w.commands])
    assert len(commands["carry"]) > 300
    assert commands["carry"].tobytes() == commands["replace"].tobytes()


def test_a_stall_skips_the_chunk_steps_it_missed_instead_of_catching_up():
    w = World("piper")
    w.activate()
    log = step_log(w)
    w.act(chunk(w.t, 8, 1), offsets=0.05 * np.arange(8), stamp=w.t)
    w.run(2)
    w.k += int(round(0.12 / w.period))  # this process stalled 120 ms: steps 1 and 2 passed
    w.feed()
    w.tick()
    w.run(int(round(0.4 / w.period)))
    c = w.sup.counters
    assert c.skipped_late == 1 and c.executed == 7, c.as_dict()
    assert [s for _, s, _ in log] == sorted(set(s for _, s, _ in log))
    assert c.balanced()


# ------------------------------------------------------------------ stamps from a hostile publisher
@pytest.mark.parametrize("first", [0.5, 1.5])
def test_a_stamped_chunk_is_due_at_stamp_plus_time_from_start_not_from_its_first_point(first):
    # ROS's meaning of time_from_start (docs/nodes.md): step i is due at stamp + t_i. Found by
    # the adversarial campaign: the offsets were taken relative to the first point, so a chunk
    # with t_0 = 0.5 s ran 0.5 s early, and one whose observation was 1.5 s old but whose steps
    # are due from now on (t_0 = 1.5 s, action_timeout 1 s) was rejected stale.
    w = World("piper", overrides={"action_timeout": 1.0})
    w.activate()
    log = step_log(w)
    stamp = w.t - (1.5 if first == 1.5 else 0.0)
    offsets = first + 0.05 * np.arange(3)
    w.act(chunk(stamp, 3, 1), offsets=offsets, stamp=stamp)
    w.run(int(round(0.8 / w.period)))
    c = w.sup.counters
    assert c.rejected["stale"] == 0 and c.executed == 3 and c.skipped_late == 0, c.as_dict()
    due = stamp + offsets
    for (t_refined, t_step, _), t_due in zip(log, due):
        assert t_step == pytest.approx(t_due) and t_refined >= t_due - 1e-9, (t_refined, t_step, t_due)
    assert w.checker.violations == [] and c.balanced()


def test_a_single_stamped_action_due_later_waits_for_its_time():
    w = World("piper")
    w.activate()
    log = step_log(w)
    stamp = w.t
    w.act(np.array([ACTION]), offsets=np.array([0.2]), stamp=stamp)
    assert log == [] and w.sup.counters.queued == 1  # not yet
    w.run(int(round(0.3 / w.period)))
    assert len(log) == 1 and log[0][0] >= stamp + 0.2 - 1e-9 and w.sup.counters.executed == 1
    assert w.checker.violations == [] and w.sup.counters.balanced()


@pytest.mark.parametrize("stamp", [-1.0, -5.0, float("nan")])
def test_a_joint_state_with_no_valid_time_is_rejected_and_a_frozen_one_goes_stale(stamp):
    # A negative stamp used to skip the order and repeat checks (they ran for stamps > 0 only):
    # a frozen driver re-publishing one sample stamped -5 s looked fresh forever.
    w = World("piper")
    w.activate()
    for _ in range(int(round(1.0 / w.period))):
        w.k += 1
        w.feed(stamp=stamp)
        w.tick()
    assert w.sup.counters.state_rejected["bad_timing"] == int(round(1.0 / w.period))
    assert w.sup.status_code() != "ok" and not w.sup.fresh_state(w.t)
    assert w.checker.violations == []


def test_scene_poses_stamped_ahead_of_the_clock_are_rejected_and_counted():
    w = World("piper", params={"mode": "actionground"}, overrides={"scene_timeout": 0.2})
    w.activate()
    w.sup.take_scene(OBJECT, TARGET, stamp=w.t, now=w.t)
    w.sup.take_scene(OBJECT + 0.05, TARGET + 0.05, stamp=w.t + 60.0, now=w.t)  # a perception host 60 s ahead
    w.sup.take_scene(OBJECT + 0.05, None, stamp=-1.0, now=w.t)
    rej = w.sup.counters.state_rejected
    assert rej["object_future_stamp"] == 1 and rej["target_future_stamp"] == 1 and rej["object_bad_timing"] == 1
    np.testing.assert_allclose(w.sup.object_position, OBJECT)  # the fresh pose stays in use ...
    w.run(int(round(0.3 / w.period)), action=ACTION, every=10)
    assert w.sup.scene_source == "none"  # ... and ages out when perception stops
    # a stored stamp ahead of the clock (a simulated clock that went back) is not fresh either
    w.sup.take_scene(OBJECT, TARGET, stamp=w.t, now=w.t)
    assert w.sup.scene(w.t - 5.0)[2] == "none" and w.sup.scene(w.t)[2] == "live"


# ------------------------------------------------------------------ malformed library calls
# Found by an adversarial campaign on the core: msg_adapters guards the nodes, but a library
# caller could unbalance the counters (NaN chunk times, offsets of the wrong length, a (3, 6)
# array counted then raised on), lose a queued chunk, or make tick()/activate() raise (a NaN
# joint state, a (2,) scene pose poisoning every later refinement).
def _moving():
    w = World("piper")
    w.activate()
    w.run(20, action=ACTION, every=10)
    return w


@pytest.mark.parametrize("actions, kw, reason", [
    (np.zeros((0, 7)), {}, "wrong_size"),
    (np.array(ACTION), {}, "wrong_size"),
    (np.zeros((3, 6)), {}, "wrong_size"),
    (np.full((2, 7), np.nan), {}, "non_finite"),
    (np.tile(ACTION, (3, 1)), {"stamp": float("nan"), "offsets": [0.0, 0.05, 0.1]}, "bad_timing"),
    (np.tile(ACTION, (3, 1)), {"stamp": "now", "offsets": [0.0, float("nan"), 0.1]}, "bad_timing"),
    (np.tile(ACTION, (3, 1)), {"stamp": "now", "offsets": [0.0, 0.05]}, "bad_timing"),
])
def test_a_malformed_take_actions_is_a_counted_rejection_and_keeps_the_queued_chunk(actions, kw, reason):
    w = _moving()
    w.sup.take_actions(np.tile(ACTION, (10, 1)), w.t, stamp=w.t)  # a chunk queued
    w.k += 1
    w.tick()
    queued = w.sup.counters.queued
    assert queued > 0
    if kw.get("stamp") == "now":
        kw = dict(kw, stamp=w.t)
    out = w.sup.take_actions(actions, w.t, **kw)
    assert out.command is None
    c = w.sup.counters
    assert c.rejected[reason] >= 1 and c.queued == queued and c.balanced(), c.as_dict()
    w.run(60)
    assert w.checker.violations == [] and w.sup.counters.balanced()


def test_a_nan_or_short_joint_state_is_rejected_and_activation_and_shadow_off_do_not_raise():
    w = World("piper")
    for _ in range(3):
        w.k += 1
        w.sup.take_joint_state(w.sample(q=np.full(8, np.nan)), w.t)
        w.sup.take_joint_state(w.sample(q=np.zeros(3)), w.t)
    assert w.sup.counters.state_rejected["non_finite"] == 3 and w.sup.counters.state_rejected["wrong_size"] == 3
    out, why = w.sup.activate(w.t)  # no valid state: refused with a reason, not an exception
    assert out is None and why
    w = _moving()
    w.sup.set_shadow(True)
    w.run(200)
    for _ in range(3):
        w.k += 1
        w.sup.take_joint_state(w.sample(q=np.full(8, np.nan)), w.t)
    w.sup.set_shadow(False)
    w.k += 1
    w.record(w.sup.tick(w.t))  # restarts from the last valid state
    assert w.checker.violations == []


def test_a_wrong_shape_scene_pose_is_rejected_not_kept():
    w = World("piper", params={"mode": "actionground"}, overrides={"scene_timeout": 0.2})
    w.activate()
    w.sup.take_scene([0.3, 0.1], [0.2, -0.1, 0.0], stamp=w.t, now=w.t)
    w.sup.take_scene([0.3, np.nan, 0.0], None, stamp=w.t, now=w.t)
    rej = w.sup.counters.state_rejected
    assert rej["object_wrong_size"] == 1 and rej["target_wrong_size"] == 1 and rej["object_non_finite"] == 1
    w.run(30, action=ACTION, every=10)  # refinements go on (with the poses the world set)
    assert w.checker.violations == [] and w.sup.counters.balanced()


# ------------------------------------------------------------------ the stream true to the clock
# Issue 20, item 1 and "a stream true to the clock": a late tick costs a sample, never a limit;
# a step of the node's clock (NTP/PTP, a /clock jump) while this process ticks on is not a stall.

def _received_at_dt(w: World, commands) -> MotionLimitChecker:
    """The stream as a driver that takes one command per period sees it (no stamps)."""
    c = MotionLimitChecker(w.corrector.envelope, w.period)
    c.check(commands[0], measured=commands[0])
    for q in commands[1:]:
        c.check(q)
    return c


@pytest.mark.parametrize("robot", ["piper", "panda"])
@pytest.mark.parametrize("step", [0.2, 5.0, -0.5, -600.0])
def test_a_clock_step_while_moving_is_not_a_stall(robot, step):
    """Found by an attack campaign: the node's clock stepping forward by more than
    max_command_gap while the arm moved at 1 rad/s was taken for a stall, and the next command
    stood still (~206 rad/s^2, 46x the limit, at the driver). With the monotonic clock the
    supervisor sees the process ticked on: the stream goes on, the inputs' receive times move
    with the clock, nothing goes stale."""
    w = World(robot)
    mono = [50.0]

    def tick():
        mono[0] += w.period
        out = w.sup.tick(w.t, monotonic=mono[0])
        w.record(out)
        return out

    w.activate()
    for i in range(60):
        w.k += 1
        w.feed()
        if i % int(round(0.05 / w.period)) == 0:
            w.act(ACTION)
        tick()
    speed = w.speed()
    assert speed > 0.05
    n0 = len(w.commands)
    w.t0 += step  # the clock steps; the process, the driver and the arm go on as before
    for i in range(40):
        w.k += 1
        w.feed()
        if i % int(round(0.05 / w.period)) == 0:
            w.act(ACTION)
        out = tick()
        assert out.command is not None, f"tick {i} after the step sent nothing"
    cmds = [q for _, q in w.commands]
    assert w.sup.clock_steps == 1 and w.sup.stall_restarts == 0 and w.sup.fault is None
    assert not w.sup.state_stale and not w.sup.halted
    # The driver's view (one command per period, no stamps): inside the limits across the step,
    # and the motion did not stop dead at it.
    c = _received_at_dt(w, cmds)
    assert c.violations == [], c.violations[:3]
    v_after = np.max(np.abs(cmds[n0] - cmds[n0 - 1])) / w.period
    assert v_after > 0.5 * speed, (v_after, speed)
    w.checker.violations.clear()  # (the stamped checker sees the clock's own jump as a hold)


def _simulated(w: World) -> None:
    """The world on simulated time: joint states taken as the node takes them with
    use_sim_time (their stamps are the simulator's clock, /clock its copy)."""
    take = w.sup.take_joint_state
    w.sup.take_joint_state = lambda sample, now, clock_follows_stamps=False: take(sample, now, True)


@pytest.mark.parametrize("robot", ["piper", "panda"])
def test_sim_time_that_bursts_ahead_of_the_monotonic_clock_passed_for_the_robot(robot):
    """Found by the process campaign under load (services mid-motion: 'joint2 acceleration 5.24'
    at a stamp 48.3 ms after the last, off the 5 ms grid): a simulator that fell behind catches
    up, and its clock advances 65 ms while this process ticked once (5 ms monotonic). It was
    taken for a step of /clock: the stream went on at speed from its last command, which the
    simulator had held through those 65 ms of its time (at the stamps: from rest to full speed
    in one command). The joint states' stamps went with the clock: time passed for the robot,
    the driver held the last command, and the stream goes on from rest there."""
    w = World(robot)
    _simulated(w)
    mono = [50.0]

    def tick():
        mono[0] += w.period
        w.record(w.sup.tick(w.t, monotonic=mono[0]))

    w.activate()
    every = int(round(0.05 / w.period))
    for i in range(60):
        w.k += 1
        w.feed()
        if i % every == 0:
            w.act(ACTION)
        tick()
    assert w.speed() > 0.05
    for _ in range(int(round(0.065 / w.period))):  # 65 ms of sim time, its joint states (the arm
        w.k += 1                                      # held at the last command)
        w.feed()
    tick()
    for i in range(40):
        w.k += 1
        w.feed()
        if i % every == 0:
            w.act(ACTION)
        tick()
    # judged at the stamps (the simulator's clock): the 65 ms gap is the hold it was
    assert w.checker.violations == [], w.checker.violations[:3]
    assert w.sup.clock_steps == 0 and w.sup.stall_restarts == 1 and w.sup.fault is None
    assert w.speed() > 0.05  # and the motion went on


@pytest.mark.parametrize("robot", ["piper", "panda"])
@pytest.mark.parametrize("glitch, slow", [(1.0, 2), (-0.5, 2), (-0.5, 4)])
def test_a_clock_glitch_in_sim_time_advances_the_stream_by_the_simulators_time(robot, glitch, slow):
    """Found by the process campaign under load (/clock glitches +1 s, -0.5 s): a /clock sample
    1 s ahead, undone by the simulator's next, while the simulator runs at half real time (a
    loaded machine). Both jumps were steps (the monotonic clock ticked on), and across each the
    stream advanced by the monotonic time (10 ms, 2 periods) where 5 ms of the simulator's time
    passed: twice the speed for two commands, judged at the simulator's clock (~100 rad/s^2).
    The joint states' stamps are the robot's clock: the stream advances by their time, and
    each command is stamped with the simulator's time it is the position for (not 1 s ahead)."""
    w = World(robot)
    _simulated(w)
    mono = [50.0]
    n = w.n
    sim_stream = []  # (simulator time of the tick, command)
    checker = MotionLimitChecker(w.corrector.envelope, w.period, hold_gap=w.params["max_command_gap"])

    def tick(now):
        mono[0] += slow * w.period  # the simulator at 1/slow of real time
        out = w.sup.tick(now, monotonic=mono[0])
        if out.command is not None:
            if out.first:
                checker.restart()
            assert out.stamp == pytest.approx(w.t, abs=1e-9), (out.stamp, w.t)  # the simulator's time
            checker.check(np.array(out.command), measured=w.q[:n], stamp=out.stamp)
            sim_stream.append((w.t, np.array(out.command)))
            w.q[:n] = out.command
        return out

    w.activate()
    sim_stream.append((w.t, np.array(w.commands[-1][1])))
    checker.check(sim_stream[-1][1], measured=w.q[:n], stamp=w.t)
    every = int(round(0.05 / w.period))
    for i in range(100):
        w.k += 1
        off = glitch if i == 60 else 0.0  # the node's clock reads off by the glitch for this tick
        w.sup.take_joint_state(w.sample(), w.t + off)  # (stamped ahead of a clock behind: rejected)
        if i % every == 0:
            w.sup.take_actions(np.atleast_2d(ACTION), w.t + off)
        out = tick(w.t + off)
        assert out.command is not None or (glitch < 0 and i == 60), f"tick {i} sent nothing"
    assert checker.violations == [], checker.violations[:3]
    assert w.sup.clock_steps == 2 and w.sup.stall_restarts == 0 and w.sup.fault is None
    assert not w.sup.state_stale and not w.sup.halted
    v = [np.max(np.abs(b[1] - a[1])) / w.period for a, b in zip(sim_stream, sim_stream[1:])]
    assert v[-1] > 0.05 and min(v[58:64]) > 0.5 * v[57], v[55:66]  # the motion went on through it


def test_without_a_monotonic_clock_a_forward_step_is_a_stall_within_the_limits(world):
    """A library caller that gives no monotonic clock: a forward step longer than
    max_command_gap cannot be told from a stall; the stream restarts from rest, inside the
    limits as judged at the stamps."""
    w = world
    moving(w)
    w.t0 += 0.5
    w.run(20, action=ACTION, every=10)
    assert w.sup.stall_restarts == 1 and w.sup.clock_steps == 0


@pytest.mark.parametrize("robot", ["piper", "panda"])
def test_late_ticks_cost_a_sample_never_a_limit(robot):
    """Under load the command timer fires late (up to a few periods, on its schedule after).
    Each command is the position for its stamp (the grid point nearest the tick), so judged at
    the stamps the stream keeps every limit, and at a late tick it advanced by the periods that
    passed. On the old streamer (one period per tick) the same ticks at their times break the
    acceleration limit (the failure of test_node_outputs under two CPU hogs)."""
    rng = np.random.default_rng(7)
    w = World(robot)
    w.activate()
    moving(w, 80)
    cmds = []
    k_float = float(w.k)
    every = int(round(0.05 / w.period))
    t_last = -math.inf
    for i in range(400):
        late = rng.choice([0.0, 0.0, 0.0, 0.3, 0.7, 1.4, 2.6])
        k_float += 1.0
        w.k = int(k_float)
        t = w.t + late * w.period  # fired late; the next one comes on the timer's schedule
        if t <= t_last:
            continue  # a timer skips what a late tick already covered
        t_last = t
        w.feed()
        if i % every == 0:
            w.record(w.sup.take_actions(np.atleast_2d(ACTION), t))
        out = w.sup.tick(t)
        if out.command is not None:
            assert abs(out.stamp - t) <= 0.5 * w.period + 1e-9  # the grid point nearest the tick
            cmds.append(np.array(out.command))
        w.record(out)  # judged at its stamp by the world's checker, as all along the stream
    assert w.sup.catch_up_steps > 20 and w.sup.stall_restarts == 0
    assert max(np.max(np.abs(b - a)) for a, b in zip(cmds, cmds[1:])) / w.period > 0.05  # it moves
    assert w.checker.violations == [], w.checker.violations[:3]


def test_the_stamped_checker_catches_one_period_per_late_tick():
    """The negative control: the old streamer's stream (one period per tick) judged at the
    times the ticks really came breaks the acceleration limit."""
    from actionground_ros.core import JointCommandStreamer
    w = World("piper")
    s = JointCommandStreamer(w.corrector.envelope, w.period)
    q0 = START_Q["piper"]
    t, stamps, cmds = 0.0, [0.0], [s.reset(q0)]
    s.set_target(q0 + 0.5, 1.0)
    for k in range(200):
        t += w.period * (3.0 if k == 100 else 1.0)  # one tick two periods late
        cmds.append(s.step())
        stamps.append(t)
    c = MotionLimitChecker(w.corrector.envelope, w.period)
    c.check_stream(cmds, measured=q0, stamps=stamps)
    assert c.violations and "acceleration" in c.violations[0] and "command 102" in c.violations[0], c.violations


# ------------------------------------------------------------------ a fault while moving
def _moving_then_stale(robot):
    """A stream at speed whose joint states then stop: the hold window halts it, the fault
    timeout faults it while it still brakes (Piper: 15 ms, 50 ms; the brake takes ~0.2 s)."""
    w = World(robot)
    w.activate()
    every = int(round(0.05 / w.period))
    for i in range(int(0.6 / w.period)):
        w.run(1, action=ACTION if i % every == 0 else None)
    assert w.speed() > 0.3, w.speed()  # moving
    for _ in range(int(0.2 / w.period)):  # joint states stop; ticks go on
        w.run(1, feed=False)
        if w.sup.fault is not None:
            break
    assert w.sup.fault is not None and "stale" in w.sup.fault
    return w


@pytest.mark.parametrize("robot", ["piper", "panda"])
def test_a_fault_while_moving_brakes_to_rest_through_the_limiter(robot):
    # Before: the fault stopped the stream at speed (the driver held a target ahead of the arm:
    # its own controller stopped it as hard as it could). Now the halt streams on to rest.
    w = _moving_then_stale(robot)
    assert w.speed() > 0.05 and w.sup.fault_braking, w.speed()  # faulted mid-brake
    n = len(w.commands)
    w.run(int(1.0 / w.period), feed=False)
    assert len(w.commands) > n + 5  # the brake went on after the fault
    last = np.array([q for _, q in w.commands[-2:]])
    np.testing.assert_array_equal(last[0], last[1])  # ... to rest
    assert not w.sup.fault_braking and not w.sup.publishing
    m = len(w.commands)
    w.run(50, feed=False)
    assert len(w.commands) == m  # then quiet
    assert w.checker.violations == [], w.checker.violations[:3]
    assert w.sup.values()["fault_brakes"] == 1 and w.sup.status_code() == "fault"


def test_a_reset_during_a_fault_brake_lets_the_brake_end_and_holds():
    w = _moving_then_stale("piper")
    assert w.sup.fault_braking
    w.feed()  # the states are back
    ok, why = w.sup.reset(w.t)
    assert ok and "halting" in why and w.sup.fault is None, why
    started = w.streams_started
    w.run(int(0.5 / w.period))
    last = np.array([q for _, q in w.commands[-2:]])
    np.testing.assert_array_equal(last[0], last[1])  # braked to rest and held there
    assert w.streams_started == started  # not restarted from the measured position mid-brake
    assert w.sup.publishing and w.checker.violations == []


def test_a_stall_during_a_fault_brake_ends_it_quietly():
    w = _moving_then_stale("piper")
    assert w.sup.fault_braking
    n = len(w.commands)
    w.k += int(0.1 / w.period)  # this process stalled for 100 ms: the driver held the last command
    w.run(20, feed=False)
    # the last command once more (the stream ends at rest where the arm settled), then quiet
    assert len(w.commands) == n + 1 and not w.sup.publishing and not w.sup.fault_braking
    np.testing.assert_array_equal(w.commands[-1][1], w.commands[-2][1])
    assert w.checker.violations == []


def test_a_deactivation_during_a_fault_brake_waits_for_rest():
    w = _moving_then_stale("piper")
    ticks = w.deactivate()
    assert ticks > 5 and not w.sup.active
    last = np.array([q for _, q in w.commands[-2:]])
    np.testing.assert_array_equal(last[0], last[1])
    assert w.checker.violations == []


@pytest.mark.parametrize("switch, reason", [("hold", "hold"), ("fault", "fault"), ("deactivate", "inactive")])
def test_a_chunk_dropped_by_a_switch_is_counted_with_its_reason_not_as_superseded(switch, reason):
    """ActionCounters: superseded means replaced by a newer policy action. On dcf8770 the steps
    of a queued chunk that the hold switch, a fault or a deactivate dropped were counted
    superseded (the operator's /diagnostics then says the policy replaced them)."""
    from supervisor_world import World
    w = World("piper")
    w.activate()
    w.act(np.tile([0.2, 0.0, 0.1, 0.0, 0.0, 0.0, -1.0], (16, 1)))
    w.run(1)
    c = w.sup.counters
    queued, superseded = c.queued, c.superseded
    assert queued > 10
    {"hold": lambda: w.sup.set_hold(True), "fault": lambda: w.sup.set_fault("attack"),
     "deactivate": w.sup.begin_deactivate}[switch]()
    assert c.balanced(), c.as_dict()
    assert c.rejected[reason] >= queued and c.superseded - superseded <= 1, c.as_dict()  # (1: the pending target)


def test_a_stream_restarting_from_measured_drops_the_held_orientation_goal():
    """execution.orientation_reference goal: after shadow (or a fault) the arm may have been
    moved; the goal restarts at the measured orientation, not at the one before the pause."""
    w = World("piper", params={"execution": {"orientation_reference": "goal"}})
    w.activate()
    moving(w)
    execution = w.corrector._execution
    assert execution.rotation_goal is not None
    w.sup.set_shadow(True)
    w.run(400, action=ACTION, every=10)
    w.sup.set_shadow(False)
    w.run(1)
    assert execution.rotation_goal is None  # dropped by the restart, before any new step
    moving(w)
    assert execution.rotation_goal is not None
    assert w.checker.violations == [] and w.sup.counters.balanced()
