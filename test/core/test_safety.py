"""MotionLimitChecker and CommandMonitor catch what they exist for (a checker that cannot fail
would make every stream test that uses it worthless)."""

import math

import numpy as np
import pytest

from actionground_ros.core import CommandMonitor, JointCommandStreamer, MotionLimitChecker, RobotModel


@pytest.fixture(scope="module", params=["piper", "panda"])
def setup(request):
    robot = RobotModel.builtin(request.param)
    env = robot.envelope()
    return robot, env, 1.0 / robot.control_rate_hz


def streamed(env, dt, q0, target, n=300):
    s = JointCommandStreamer(env, dt)
    out = [s.reset(q0)]
    s.set_target(target, 0.05)
    out += [s.step() for _ in range(n)]
    return out


def mid(env):
    return 0.5 * (env.lower + env.upper)


def test_a_streamer_stream_passes_and_comes_close_to_the_limits(setup):
    robot, env, dt = setup
    q0 = mid(env)
    c = MotionLimitChecker(env, dt)
    assert c.check_stream(streamed(env, dt, q0, env.upper - 1e-3), measured=q0) == []
    assert c.peak_acceleration > 0.9 and c.peak_velocity > 0.9


@pytest.mark.parametrize("defect", ["velocity", "acceleration", "position", "first", "non_finite", "size"])
def test_each_kind_of_violation_is_caught(setup, defect):
    robot, env, dt = setup
    q0 = mid(env)
    cmds = [np.array(q) for q in streamed(env, dt, q0, env.upper - 1e-3)]
    k = 100
    if defect == "velocity":
        cmds[k] = cmds[k] + 2.0 * env.velocity * dt
    elif defect == "acceleration":
        # Same velocity budget, but reversing in one step.
        cmds = [q0 + env.velocity * dt * 0.5 * i * (1 if i < 5 else -1) for i in range(10)]
    elif defect == "position":
        cmds[k] = cmds[k].copy()
        cmds[k][0] = env.hard_upper[0] + 0.01
    elif defect == "first":
        cmds[0] = cmds[0] + 1e-3
    elif defect == "non_finite":
        cmds[k] = cmds[k].copy()
        cmds[k][1] = math.nan
    else:
        cmds[k] = cmds[k][:-1]
    c = MotionLimitChecker(env, dt)
    found = c.check_stream(cmds, measured=q0)
    assert found, defect
    words = {"velocity": "velocity", "acceleration": "acceleration", "position": "hard limit",
             "first": "first command", "non_finite": "non-finite", "size": "entries"}
    assert words[defect] in found[0], found


def test_jerk_is_checked_where_the_envelope_limits_it():
    robot = RobotModel.builtin("panda")
    env = robot.envelope()
    assert env.jerk is not None
    dt = 1.0 / robot.control_rate_hz
    q0 = mid(env)
    # Acceleration within its limit, switched on in one step: a jerk of 0.9 a_max / dt.
    a = 0.9 * env.acceleration
    v = [a * dt * k for k in range(1, 8)]
    cmds = [q0, q0, q0] + [q0 + dt * sum(v[: k + 1]) for k in range(7)]
    found = MotionLimitChecker(env, dt).check_stream(cmds, measured=q0)
    assert found and "jerk" in found[0]


def test_margin_zone_start_may_only_move_back_inside(setup):
    robot, env, dt = setup
    q0 = env.upper.copy()
    q0[0] = env.upper[0] + 0.02  # in the margin (hard limit is 0.05 further)
    good = streamed(env, dt, q0, mid(env), 50)
    assert MotionLimitChecker(env, dt).check_stream(good, measured=q0) == []
    bad = [q0.copy() for _ in range(3)]
    bad[2][0] += 1e-4  # one step further out
    found = MotionLimitChecker(env, dt).check_stream(bad, measured=q0)
    assert found and "outward" in found[0]


def test_quantum_allows_wire_rounding_only(setup):
    robot, env, dt = setup
    q0 = mid(env)
    quantum = math.radians(0.001)
    cmds = [np.round(np.array(q) / quantum) * quantum for q in streamed(env, dt, q0, env.upper - 1e-3)]
    assert MotionLimitChecker(env, dt, quantum=quantum).check_stream(cmds, measured=q0) == []
    cmds[100] = cmds[100] + 2.0 * env.velocity * dt
    assert MotionLimitChecker(env, dt, quantum=quantum).check_stream(cmds, measured=q0)


def test_command_monitor_judges_velocity_over_the_stamp_gap_and_restarts():
    robot = RobotModel.builtin("piper")
    hard = robot.envelope(position_margin=0.0, velocity_fraction=1.0, acceleration_fraction=1.0)
    m = CommandMonitor(hard.lower, hard.upper, hard.velocity, gap=0.1)
    q = mid(hard)
    assert m.check(q, 0.0, measured=q) is None
    step = hard.velocity * 0.005
    assert m.check(q + 0.9 * step, 0.005) is None
    assert m.check(q + 0.9 * step + 2.5 * step, 0.010) is not None  # 2.5x the velocity limit
    assert m.check(q + 0.9 * step + 1.8 * step, 0.015) is None  # two periods since the last good one
    far = q + 0.2
    assert m.check(far, 1.0, measured=q) is not None  # after a gap: must start at the arm
    assert m.check(q + 0.01, 2.0, measured=q) is None
    bad = q.copy()
    bad[0] = hard.upper[0] + 0.01
    assert "hard limits" in m.check(bad, 2.005)
    assert m.violations == 3


def test_command_monitor_slack_is_spent_not_granted_per_command():
    # Found by an adversarial campaign on mujoco_bridge: the jitter tolerance was granted
    # afresh to every command, so 300 commands with one stamp, each 0.9 mrad further, walked
    # the arm 0.27 rad in no time without a fault.
    robot = RobotModel.builtin("piper")
    hard = robot.envelope(position_margin=0.0, velocity_fraction=1.0, acceleration_fraction=1.0)
    m = CommandMonitor(hard.lower, hard.upper, hard.velocity, gap=0.1, tolerance=1e-3)
    q = mid(hard)
    assert m.check(q, 10.0, measured=q) is None
    e = np.zeros_like(q)
    e[0] = 0.9e-3
    assert m.check(q + e, 10.0) is None  # within the slack once
    assert m.check(q + 2 * e, 10.0) is not None  # the slack is spent: no second step in no time
    # Jittered stamps at the velocity limit pass: a late stamp spends the slack, the next refills it.
    m = CommandMonitor(hard.lower, hard.upper, hard.velocity, gap=0.1, tolerance=1e-3)
    v = hard.velocity[0]
    x, t = q.copy(), 0.0
    assert m.check(x, t, measured=x) is None
    for k in range(100):  # 1.5 rad of J1 from mid-range: inside its limits
        x = x.copy()
        x[0] += v * 0.005
        t += 0.005 + (1e-4 if k % 2 else -1e-4)  # +-0.1 ms of stamp jitter around 5 ms
        assert m.check(x, t) is None, k
    assert m.violations == 0


def test_command_monitor_accepts_a_restart_at_the_held_command_of_a_lagging_arm():
    robot = RobotModel.builtin("piper")
    hard = robot.envelope(position_margin=0.0, velocity_fraction=1.0, acceleration_fraction=1.0)
    m = CommandMonitor(hard.lower, hard.upper, hard.velocity, gap=0.1)
    q = mid(hard)
    assert m.check(q, 0.0, measured=q) is None
    lagging = q - 0.15  # the arm still 0.15 rad behind the command its driver held
    assert m.check(q, 0.5, measured=lagging) is None  # restarts where it was being held
    assert m.check(q + 0.2, 1.0, measured=lagging) is not None  # neither where held nor where it is


@pytest.mark.parametrize("gap_periods", [None, 20.0])
def test_a_gap_of_hold_gap_itself_may_be_read_either_way(setup, gap_periods):
    """Found by the reliability campaign (property run, Piper seed 0): a tick exactly
    max_command_gap late, which the supervisor caught up (its gap a hair below, by the stamps'
    float round-off) while the checker read a hold (a hair above). At the boundary (within 1 us)
    either reading that keeps the invariant passes; a command neither reading allows still fails.
    Also with a restart gap beyond it (the process campaign's checker: 'joint6 velocity 7.77' at
    a 50 ms stamp gap the node caught up, under load)."""
    robot, env, dt = setup
    q0 = mid(env)
    s = JointCommandStreamer(env, dt)
    cmds, stamps = [s.reset(q0)], [0.0]
    s.set_target(env.upper - 1e-3, 10.0)
    for k in range(1, 60):
        cmds.append(s.step())
        stamps.append(k * dt)
    for _ in range(9):  # 10 periods later: caught up, stamped 10 periods on (+ round-off)
        q = s.step()
    cmds.append(s.step())
    stamps.append(stamps[-1] + 10 * dt + 1e-13)
    hold = MotionLimitChecker(env, dt, hold_gap=10 * dt, gap_periods=gap_periods)
    assert hold.check_stream(cmds, measured=q0, stamps=stamps) == []
    cmds[-1] = cmds[-2] + 10 * dt * np.asarray(env.velocity) * 1.5  # too fast for any reading
    assert MotionLimitChecker(env, dt, hold_gap=10 * dt, gap_periods=gap_periods).check_stream(
        cmds, measured=q0, stamps=stamps)


def test_a_gap_beyond_the_restart_gap_may_be_a_hold_or_a_new_stream(setup):
    """Found by the process campaign under load (/clock glitches: 'joint3 acceleration 9' at the
    second command after a 150 ms stamp gap): the node, late by more than the bridge's 0.1 s,
    went on from rest at its last command (the driver held it) with one step, then two; read as
    a new stream, its first command was taken for rest and the second for two steps from it.
    Beyond the restart gap either reading that keeps the invariant passes: the stream going on
    from rest where it was held, or a new one (from the measured position); a jump at speed
    after the gap still fails."""
    robot, env, dt = setup
    q0 = mid(env)

    def from_rest(q, n):
        s = JointCommandStreamer(env, dt)
        out = [s.reset(q)]
        s.set_target(q + 0.3, 10.0)
        return out + [s.step() for _ in range(n)]

    stamps = [0.0, dt, dt + 0.15] + [dt + 0.15 + k * dt for k in range(1, 6)]
    on = [q0] + from_rest(q0, 6)  # held at q0 through the gap, then on from rest there
    assert MotionLimitChecker(env, dt, gap_periods=0.1 / dt).check_stream(on, measured=q0, stamps=stamps) == []
    elsewhere = [q0, q0] + from_rest(q0 + 0.2, 5)  # a new stream, from rest at q0 + 0.2
    assert MotionLimitChecker(env, dt, gap_periods=0.1 / dt).check_stream(elsewhere, measured=q0, stamps=stamps) == []
    v = np.asarray(env.velocity) * dt * 0.8
    at_speed = [q0, q0] + [q0 + 0.2 + k * v for k in range(6)]  # at speed right after the gap
    assert MotionLimitChecker(env, dt, gap_periods=0.1 / dt).check_stream(at_speed, measured=q0, stamps=stamps)


def test_which_reading_of_a_long_gap_holds_shows_only_in_the_commands_after_it(setup):
    """Found by the process campaign under load (services mid-motion, set_shadow off: 'joint3
    acceleration 4.59' over a limit of 4.5): after the shadow spell the node restarts from the
    measured position, a few micro-radians from the command the driver held, and its next tick
    comes 3 periods late (caught up: 3 steps from rest). The first command passes as a hold and
    as a new stream alike; the hold reading then puts the micro-radians into the next step's
    acceleration, the new stream's does not. Both readings are kept until the commands tell."""
    robot, env, dt = setup
    q0 = mid(env)
    m = q0 - 2e-5  # the measured position: the arm settled a little short of the held command
    s = JointCommandStreamer(env, dt)
    restart = [s.reset(m)]
    s.set_target(m + 0.3, 0.3)  # at the acceleration limit from rest
    steps = [s.step() for _ in range(8)]
    cmds = [q0, q0] + restart + [steps[2]] + steps[3:]
    stamps = [0.0, dt, dt + 0.3, dt + 0.3 + 3 * dt] + [dt + 0.3 + k * dt for k in range(4, 9)]
    c = MotionLimitChecker(env, dt, hold_gap=10 * dt, gap_periods=0.1 / dt)  # as the process campaign's
    assert c.check_stream(cmds, measured=q0, stamps=stamps) == []
    cmds[3] = cmds[3] + 3 * np.asarray(env.acceleration) * dt * dt  # breaks both readings
    assert MotionLimitChecker(env, dt, hold_gap=10 * dt, gap_periods=0.1 / dt).check_stream(
        cmds, measured=q0, stamps=stamps)
