"""JointCommandStreamer: every emitted command inside the limit envelope.

Limits are checked as the robot measures them: backward differences of
consecutive commands at the control period, starting from rest at the reset
position (the commands before the first one are taken equal to it). Only float
round-off is tolerated (``RTOL`` relative to each limit).
"""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from actionground_ros.core import JointCommandStreamer, RobotModel

RTOL = 1e-9
PERIOD = {"piper": 0.005, "panda": 0.001}


@pytest.fixture(scope="module")
def envelopes():
    return {"piper": RobotModel.piper().envelope(), "panda": RobotModel.panda().envelope()}


def measure(commands, dt):
    """Velocity, acceleration, jerk of a command sequence whose first entry is
    the reset position, at rest before it."""
    c = np.asarray(commands, dtype=float)
    seq = np.vstack([c[:1]] * 3 + [c])
    v = np.diff(seq, axis=0) / dt
    a = np.diff(v, axis=0) / dt
    j = np.diff(a, axis=0) / dt
    return v, a, j


def utilisation(commands, env, dt):
    """Max |v|/vmax, |a|/amax, |j|/jmax (jerk 0 when the envelope has none)."""
    v, a, j = measure(commands, dt)
    uv = float(np.max(np.abs(v) / env.velocity))
    ua = float(np.max(np.abs(a) / env.acceleration))
    uj = float(np.max(np.abs(j) / env.jerk)) if env.jerk is not None else 0.0
    return uv, ua, uj


def assert_within_limits(commands, env, dt, q0=None):
    """Every command inside the envelope (or, from a start in the margin zone,
    never farther out than the previous command) and within v/a/j limits."""
    c = np.asarray(commands, dtype=float)
    assert np.all(np.isfinite(c))
    lo, hi = env.lower, env.upper
    if q0 is None:
        assert np.all(c >= lo - 1e-12), f"below lower by {np.max(lo - c)}"
        assert np.all(c <= hi + 1e-12), f"above upper by {np.max(c - hi)}"
    else:
        out = np.maximum(lo - c, 0.0) + np.maximum(c - hi, 0.0)
        assert np.all(np.diff(out, axis=0) <= 1e-12), "moved farther out of the envelope"
        assert np.all(out <= out[0] + 1e-12)
    uv, ua, uj = utilisation(c, env, dt)
    assert uv <= 1 + RTOL, f"velocity utilisation {uv}"
    assert ua <= 1 + RTOL, f"acceleration utilisation {ua}"
    assert uj <= 1 + RTOL, f"jerk utilisation {uj}"
    return uv, ua, uj


def random_q(rng, env, p_limit=0.3):
    """Uniform inside the envelope, with some joints at (or beyond) a limit."""
    q = rng.uniform(env.lower, env.upper)
    at = rng.random(q.shape) < p_limit
    q[at] = np.where(rng.random(int(at.sum())) < 0.5, env.lower[at], env.upper[at])
    beyond = rng.random(q.shape) < 0.1
    q[beyond] += np.where(q[beyond] > 0, 1.0, -1.0) * rng.uniform(0, 1.0, int(beyond.sum()))
    return q


def campaign(env, dt, seed, n_steps):
    """Random targets (incl. at/beyond the limits and small nudges giving
    reversals), random horizons 0..0.2 s, retargeting every 1..60 cycles, halts."""
    rng = np.random.default_rng(seed)
    s = JointCommandStreamer(env, dt)
    q0 = rng.uniform(env.lower, env.upper)
    if seed % 3 == 0:  # start at a limit
        q0 = np.where(rng.random(q0.shape) < 0.5, env.lower, env.upper)
    cmds = [s.reset(q0)]
    k = 0
    while k < n_steps:
        r = rng.random()
        if r < 0.08:
            s.halt()
        elif r < 0.3 and s.started:
            # reversal: a target behind the current motion
            s.set_target(s.command - np.sign(s.velocity) * rng.uniform(0.0, 0.5, q0.shape),
                         rng.uniform(0.0, 0.2))
        elif r < 0.45:
            s.set_target(s.command + rng.normal(0, 0.02, q0.shape), 0.05)
        else:
            s.set_target(random_q(rng, env), rng.uniform(0.0, 0.2) if rng.random() < 0.8 else 0.0)
        for _ in range(int(rng.integers(1, 61))):
            cmds.append(s.step())
            k += 1
    return np.asarray(cmds)


@pytest.mark.parametrize("robot", ["piper", "panda"])
def test_random_campaign_limits(envelopes, robot, capsys):
    env, dt = envelopes[robot], PERIOD[robot]
    total, worst = 0, np.zeros(3)
    for seed in range(12):
        cmds = campaign(env, dt, seed, 2500)
        total += len(cmds)
        worst = np.maximum(worst, assert_within_limits(cmds, env, dt))
    assert total >= 10_000
    with capsys.disabled():
        print(f"\n{robot}: {total} commands, worst utilisation v={worst[0]:.12f} "
              f"a={worst[1]:.12f} j={worst[2]:.12f}")
    # the streamer uses its limits, it does not creep
    assert worst[0] > 0.9 and worst[1] > 0.9
    if env.jerk is not None:
        assert worst[2] > 0.5


_events = st.lists(
    st.tuples(st.sampled_from(["target", "halt", "reverse", "edge"]),
              st.floats(0.0, 1.0), st.floats(0.0, 0.2), st.integers(1, 60)),
    min_size=1, max_size=25)


@pytest.mark.parametrize("robot", ["piper", "panda"])
@settings(max_examples=40, deadline=None, database=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(events=_events, start=st.floats(0.0, 1.0))
def test_property_limits(envelopes, robot, events, start):
    env, dt = envelopes[robot], PERIOD[robot]
    span = env.upper - env.lower
    s = JointCommandStreamer(env, dt)
    cmds = [s.reset(env.lower + start * span)]
    for kind, x, horizon, cycles in events:
        if kind == "target":
            s.set_target(env.lower + x * span, horizon)
        elif kind == "edge":  # at or beyond a limit
            s.set_target(np.where(x < 0.5, env.lower - x, env.upper + x), horizon)
        elif kind == "reverse":
            s.set_target(s.command - np.sign(s.velocity) * x, horizon)
        else:
            s.halt()
        cmds.extend(s.step() for _ in range(cycles))
    assert_within_limits(cmds, env, dt)


@pytest.mark.parametrize("robot", ["piper", "panda"])
def test_first_command_is_measured_position(envelopes, robot):
    env, dt = envelopes[robot], PERIOD[robot]
    s = JointCommandStreamer(env, dt)
    assert not s.started
    q = 0.5 * (env.lower + env.upper) + 0.1234567
    first = s.reset(q)
    assert s.started
    assert np.array_equal(first, q)
    assert np.array_equal(s.command, q)
    assert np.all(s.velocity == 0) and np.all(s.acceleration == 0)
    first[:] = 0.0  # a copy
    assert np.array_equal(s.command, q)
    # without a target it holds still
    assert all(np.array_equal(s.step(), q) for _ in range(20))


@pytest.mark.parametrize("robot", ["piper", "panda"])
def test_step_before_reset_raises(envelopes, robot):
    s = JointCommandStreamer(envelopes[robot], PERIOD[robot])
    with pytest.raises(RuntimeError):
        s.step()


@pytest.mark.parametrize("period", [0.0, -0.001, float("nan")])
def test_bad_period(envelopes, period):
    with pytest.raises(ValueError):
        JointCommandStreamer(envelopes["piper"], period)


@pytest.mark.parametrize("robot", ["piper", "panda"])
@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_target_raises(envelopes, robot, bad):
    env, dt = envelopes[robot], PERIOD[robot]
    s = JointCommandStreamer(env, dt)
    q = 0.5 * (env.lower + env.upper)
    s.reset(q)
    s.set_target(q + 0.1, 0.05)
    for _ in range(5):
        s.step()
    t = q.copy()
    t[2] = bad
    with pytest.raises(ValueError, match="q_target"):
        s.set_target(t, 0.05)
    with pytest.raises(ValueError, match="horizon"):
        s.set_target(q, bad)
    with pytest.raises(ValueError, match="q_target"):
        s.set_target(q[:-1], 0.05)
    with pytest.raises(ValueError, match="q_measured"):
        JointCommandStreamer(env, dt).reset(t)
    # the previous target is kept; nothing non-finite reaches a command
    cmds = [s.step() for _ in range(2000)]
    assert np.all(np.isfinite(cmds))
    assert np.allclose(cmds[-1], q + 0.1, atol=1e-6)


@pytest.mark.parametrize("robot", ["piper", "panda"])
def test_converges_without_overshoot(envelopes, robot):
    env, dt = envelopes[robot], PERIOD[robot]
    rng = np.random.default_rng(7)
    for _ in range(10):
        q0 = rng.uniform(env.lower, env.upper)
        target = rng.uniform(env.lower, env.upper)
        s = JointCommandStreamer(env, dt)
        cmds = [s.reset(q0)]
        s.set_target(target, float(rng.uniform(0, 0.2)))
        cmds += [s.step() for _ in range(int(4.0 / dt))]
        cmds = np.asarray(cmds)
        assert_within_limits(cmds, env, dt)
        assert np.max(np.abs(cmds[-1] - target)) < 1e-6
        # monotone approach, no overshoot beyond float noise
        direction = np.sign(target - q0)
        assert np.all(np.diff(cmds, axis=0) * direction >= -1e-12)
        assert np.all((cmds - target) * direction <= 1e-12)
        # and it then holds still
        assert np.array_equal(s.step(), s.step())


@pytest.mark.parametrize("robot", ["piper", "panda"])
def test_streamed_policy_targets_converge(envelopes, robot):
    """Targets every 50 ms with horizon 50 ms along a path; ends on the last one."""
    env, dt = envelopes[robot], PERIOD[robot]
    s = JointCommandStreamer(env, dt)
    q0 = 0.5 * (env.lower + env.upper)
    cmds = [s.reset(q0)]
    per = round(0.05 / dt)
    for k in range(40):
        s.set_target(q0 + 0.3 * math.sin(k / 10.0), 0.05)
        cmds += [s.step() for _ in range(per)]
    last = q0 + 0.3 * math.sin(39 / 10.0)
    cmds += [s.step() for _ in range(int(2.0 / dt))]
    assert_within_limits(cmds, env, dt)
    assert np.max(np.abs(cmds[-1] - last)) < 1e-6


@pytest.mark.parametrize("robot", ["piper", "panda"])
def test_interpolation_spreads_small_move_over_horizon(envelopes, robot):
    env, dt = envelopes[robot], PERIOD[robot]
    horizon = 0.05
    s = JointCommandStreamer(env, dt)
    q0 = 0.5 * (env.lower + env.upper)
    s.reset(q0)
    # small enough to be feasible in half the horizon (bang-bang at a_max)
    delta = float(np.min(env.acceleration)) * horizon ** 2 / 16
    s.set_target(q0 + delta, horizon)
    n = round(horizon / dt)
    prog = np.array([(s.step() - q0) / delta for _ in range(3 * n)])
    for j in range(prog.shape[1]):
        check_spread(prog[:, j], n)


def check_spread(prog, n):
    # not rushed: after a fifth of the horizon well under half-way ...
    assert prog[n // 5 - 1] < 0.3
    # ... roughly half-way at half the horizon ...
    assert 0.2 < prog[n // 2 - 1] < 0.8
    # ... and arriving around the end of the horizon
    arrive = int(np.argmax(prog > 1 - 1e-3)) + 1
    assert 0.8 * n <= arrive <= 1.5 * n + 4, arrive
    assert np.all(prog <= 1 + 1e-12)


@pytest.mark.parametrize("robot", ["piper", "panda"])
def test_halt_stops_within_limits_and_holds(envelopes, robot):
    env, dt = envelopes[robot], PERIOD[robot]
    s = JointCommandStreamer(env, dt)
    q0 = 0.5 * (env.lower + env.upper)
    cmds = [s.reset(q0)]
    s.set_target(np.where(env.upper - q0 > q0 - env.lower, env.upper, env.lower), 0.0)
    cmds += [s.step() for _ in range(int(0.4 / dt))]
    assert np.all(np.abs(s.velocity) > 0.5 * env.velocity)  # moving fast
    s.halt()
    # fastest stop: v/amax plus a few cycles of jerk ramp
    t_stop = float(np.max(np.abs(s.velocity) / env.acceleration))
    n_stop = int(math.ceil(t_stop / dt)) + 10
    cmds += [s.step() for _ in range(n_stop)]
    assert np.all(s.velocity == 0.0)
    held = s.command.copy()
    cmds += [s.step() for _ in range(200)]
    assert np.all(np.asarray(cmds[-200:]) == held)
    assert_within_limits(cmds, env, dt)
    # a new target after the halt moves again
    s.set_target(q0, 0.05)
    more = [s.step() for _ in range(int(3.0 / dt))]
    assert np.max(np.abs(more[-1] - q0)) < 1e-6
    assert_within_limits(cmds + more, env, dt)


@pytest.mark.parametrize("robot", ["piper", "panda"])
def test_halt_at_rest_and_before_reset(envelopes, robot):
    env, dt = envelopes[robot], PERIOD[robot]
    s = JointCommandStreamer(env, dt)
    s.halt()  # no-op before reset
    q0 = 0.5 * (env.lower + env.upper)
    s.reset(q0)
    s.halt()
    assert all(np.array_equal(s.step(), q0) for _ in range(10))


@pytest.mark.parametrize("robot", ["piper", "panda"])
def test_reversal_mid_motion(envelopes, robot):
    env, dt = envelopes[robot], PERIOD[robot]
    s = JointCommandStreamer(env, dt)
    q0 = 0.5 * (env.lower + env.upper)
    cmds = [s.reset(q0)]
    s.set_target(env.upper, 0.05)
    cmds += [s.step() for _ in range(int(0.3 / dt))]
    s.set_target(env.lower, 0.05)  # full reversal at speed
    cmds += [s.step() for _ in range(int(0.3 / dt))]
    s.set_target(env.upper, 0.0)
    cmds += [s.step() for _ in range(int(3.0 / dt))]
    assert_within_limits(cmds, env, dt)
    assert np.max(np.abs(cmds[-1] - env.upper)) < 1e-6


@pytest.mark.parametrize("robot", ["piper", "panda"])
def test_fast_approach_to_limit_stops_inside(envelopes, robot):
    """Full speed into a position limit with horizon 0: brakes in time."""
    env, dt = envelopes[robot], PERIOD[robot]
    s = JointCommandStreamer(env, dt)
    cmds = [s.reset(env.lower.copy())]
    s.set_target(env.upper + 5.0, 0.0)
    cmds += [s.step() for _ in range(int(4.0 / dt))]
    assert_within_limits(cmds, env, dt)
    assert np.max(np.abs(cmds[-1] - env.upper)) < 1e-6


@pytest.mark.parametrize("robot", ["piper", "panda"])
def test_targets_clipped_into_envelope(envelopes, robot):
    env, dt = envelopes[robot], PERIOD[robot]
    s = JointCommandStreamer(env, dt)
    first = s.reset(0.5 * (env.lower + env.upper))
    t = np.where(np.arange(len(env.lower)) % 2 == 0, env.upper + 1.0, env.lower - 1.0)
    s.set_target(t, 0.05)
    assert np.array_equal(s.target, np.clip(t, env.lower, env.upper))
    cmds = [first] + [s.step() for _ in range(int(4.0 / dt))]
    assert np.max(np.abs(cmds[-1] - np.clip(t, env.lower, env.upper))) < 1e-6
    assert_within_limits(cmds, env, dt)


@pytest.mark.parametrize("robot", ["piper", "panda"])
@pytest.mark.parametrize("side", ["lower", "upper"])
def test_reset_in_margin_zone(envelopes, robot, side):
    """Measured inside the margin (outside the envelope): first command is the
    measured position; then back inside at limited rate, never farther out."""
    env, dt = envelopes[robot], PERIOD[robot]
    s = JointCommandStreamer(env, dt)
    q0 = 0.5 * (env.lower + env.upper)
    if side == "lower":
        q0[0] = env.lower[0] - 0.04
        q0[2] = env.lower[2] - 0.01
    else:
        q0[0] = env.upper[0] + 0.04
        q0[2] = env.upper[2] + 0.01
    first = s.reset(q0)
    assert np.array_equal(first, q0)
    cmds = [first] + [s.step() for _ in range(int(1.0 / dt))]
    assert_within_limits(cmds, env, dt, q0=q0)
    assert env.contains(cmds[-1], tol=1e-12)  # back inside without a target
    # a target beyond the same side is clipped to the bound
    s.set_target(q0, 0.05)
    cmds += [s.step() for _ in range(int(1.0 / dt))]
    assert_within_limits(cmds, env, dt, q0=q0)
    assert np.max(np.abs(cmds[-1] - np.clip(q0, env.lower, env.upper))) < 1e-6
    # halt while moving back inside: stops, not farther out
    s2 = JointCommandStreamer(env, dt)
    c2 = [s2.reset(q0)] + [s2.step() for _ in range(5)]
    s2.halt()
    c2 += [s2.step() for _ in range(int(0.5 / dt))]
    assert np.all(s2.velocity == 0.0)
    assert_within_limits(c2, env, dt, q0=q0)




# Found by an adversarial campaign on the core: an envelope with a zero, negative or NaN limit,
# or a subnormal period (finite and > 0), made the planner emit NaN commands.
@pytest.mark.parametrize("field, value", [("acceleration", 0.0), ("acceleration", -1.0),
                                          ("acceleration", np.nan), ("velocity", np.nan), ("velocity", 0.0)])
def test_the_streamer_refuses_an_envelope_it_cannot_plan_with(field, value):
    import dataclasses

    from actionground_ros.core import JointCommandStreamer, RobotModel

    env = RobotModel.piper().envelope()
    with pytest.raises(ValueError, match="envelope"):
        JointCommandStreamer(dataclasses.replace(env, **{field: np.full(6, value)}), 0.005)


@pytest.mark.parametrize("period", [1e-170, 0.0, -0.005, float("inf"), 100.0])
def test_the_streamer_refuses_a_period_outside_1us_to_10s(period):
    from actionground_ros.core import JointCommandStreamer, RobotModel

    with pytest.raises(ValueError, match="period"):
        JointCommandStreamer(RobotModel.piper().envelope(), period)


def test_the_streamers_errors_are_the_cores_typed_errors():
    # Issue 22, item 8: configuration -> ConfigError naming the parameter; a bad per-step input ->
    # InputError naming its field (both still ValueErrors for callers that catch those).
    from actionground_ros.core import ConfigError, InputError

    env = RobotModel.piper().envelope()
    with pytest.raises(ConfigError) as err:
        JointCommandStreamer(env, 0.0)
    assert [i.parameter for i in err.value.issues] == ["period"]
    s = JointCommandStreamer(env, 0.005)
    with pytest.raises(InputError) as bad:
        s.reset(np.full(5, 0.1))
    assert bad.value.field == "q_measured"
    s.reset(np.zeros(6))
    for target, horizon, field in ((np.full(6, np.nan), 0.05, "q_target"), (np.zeros(6), "soon", "horizon")):
        with pytest.raises(InputError) as bad:
            s.set_target(target, horizon)
        assert bad.value.field == field
