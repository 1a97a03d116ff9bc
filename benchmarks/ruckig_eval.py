"""Issue 20: ruckig (PyPI ``ruckig``) evaluated as the joint command streamer.

A :class:`RuckigStreamer` with :class:`JointCommandStreamer`'s interface (``reset(q)``,
``set_target(q, horizon)``, ``halt()``, ``step()``; ``command``, ``velocity``, ``target``,
``started``, ``halting``) is built on ``ruckig.Ruckig`` (one per joint, or one for all joints
time-synchronised) and run, in the same process and on the same inputs as today's streamer,
on both robots:

* **cost**: time of each control tick (the tick's ``set_target`` / ``halt`` / ``reset`` and
  its ``step()`` calls), the minimum over ``--repeats`` interleaved repeats of the same tick,
  median and p99, and the ratio to today's streamer;
* **invariants**: every command judged by ``core.safety.MotionLimitChecker`` (position,
  ``|dq| <= v dt``, ``|d2q| <= a dt^2``, ``|d3q| <= j dt^3``; first command = measured; a
  start in the margin zone only moving back in) over a random scenario: streams started at
  random positions, a third of them in the margin zone on some joints (half of those with no
  target for a period: the way back in alone); a target every policy period (50 ms: 10 grid
  steps on the Piper, 50 on the Panda), a quarter of them far (uniform over the envelope
  widened by 10 % of its range on each side, so some outside it), the rest a policy's small
  step (N(0, 0.02 rad) per joint); halts mid-period (10 % of the periods), held until at rest
  and 1 to 3 periods more; late ticks (20 %) of 2 or 3 periods caught up by as many
  ``step()`` calls, of which only the last is sent (that stream judged at its stamps,
  ``hold_gap`` = the node's ``max_command_gap``, 0.05 s); a halt must reach rest
  (``velocity == 0.0`` exactly, what ``ExecutionSupervisor.at_rest`` asks) and hold there;
* **the envelope without position limits** (ruckig's are a Pro feature): a bound attack,
  joint 1 running to a bound and retargeted at or just short of it while the others go far;
* **determinism**: the scenario twice on fresh instances, and once more on a reused
  instance after ``reset``: commands equal bit for bit;
* **tracking**: a policy's random walk (distance to the target one policy period after it
  came), a 0.5 Hz sine tracked through policy-period targets (RMS error, best-fit lag), a
  0.2 rad step's settling time, and a halt's time to rest from full speed.

The Piper's envelope has no jerk limit. ruckig needs one: ``a_max / (2 dt)`` (the Panda's
ratio: FCI's jerk is 500 a_max at dt = 1 ms, full acceleration in 2 periods; 450 rad/s^3 on
the Piper) and ``a_max / (4 dt)`` (225 rad/s^3) are evaluated, and today's streamer is also
run with the same jerk added to the Piper's envelope (its moving average, ``N`` = 4 or 8),
the other way for the Piper to gain a jerk limit.

Needs ruckig (not a dependency of the package)::

    pip install --target /tmp/ruckig_pkg ruckig==0.19.4
    PYTHONPATH=/tmp/ruckig_pkg python benchmarks/ruckig_eval.py [--ticks N] [--repeats R] [--json FILE]
    PYTHONPATH=/tmp/ruckig_pkg python benchmarks/ruckig_eval.py --tests   # streamer + supervisor tests on it

About 25 s for both robots on a 2-core machine (``--robots piper`` for one). Timings on a
shared machine are noisy: read the ratios, measured in the same run.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import json
import math
import os
import sys
import time
from typing import Optional

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from actionground_ros.core import JointCommandStreamer, MotionLimitChecker, RobotModel  # noqa: E402
from actionground_ros.core.limits import LimitEnvelope  # noqa: E402

try:
    import ruckig
except ImportError:  # pragma: no cover - the evaluation needs it
    sys.exit("ruckig is not installed: pip install --target /tmp/ruckig_pkg ruckig==0.19.4, "
             "then PYTHONPATH=/tmp/ruckig_pkg python benchmarks/ruckig_eval.py")

_SHRINK = 1.0 - 1e-8  # as core.streaming: headroom for round-off in measured derivatives
POLICY_PERIOD = 0.05  # s, CorrectorConfig().action.policy_period
MAX_COMMAND_GAP = 0.05  # s, the node's max_command_gap (the stamped checker's hold_gap)


class RuckigStreamer:
    """JointCommandStreamer's interface on ruckig's online trajectory generator.

    Args:
        envelope: Limits (position, velocity, acceleration; jerk from ``jerk`` or the envelope).
        period: Control period [s].
        jerk: Jerk limit [rad/s^3], shape (n,); default ``envelope.jerk`` (required when None).
        interpolate: ``minimum_duration = horizon`` (the target reached at the end of the
            policy period, like today's streamer's interpolation) instead of time-optimal.
        per_joint: One ``Ruckig(1, dt)`` per joint, each with its own minimum duration (every
            joint reaches its target at the end of the horizon or as fast as its limits allow:
            today's streamer's semantics). Else one ``Ruckig(n, dt)``, whose time
            synchronisation holds every joint to the slowest one (``Synchronization.No`` or
            ``TimeIfNecessary`` would not, but they ignore ``minimum_duration``).
        clip: Clip each command into the envelope (never farther out than the one before, as
            the margin start allows): ruckig's own position limits are a Pro feature (the
            community version ignores ``max_position`` / ``min_position``).
        feedforward: Reach each target in motion, at the velocity of the last two targets
            (capped so that braking from the target stops inside the envelope), unless the
            planned path then leaves the envelope (ruckig's position extrema; ``guard``), and
            brake to rest at the end when no next target came. Else every target is reached at
            rest.
        guard: Check every plan's position extrema against the envelope (ruckig's own position
            limits being ignored): a feed-forward plan that leaves it is planned at rest instead,
            a plan at rest that leaves it (never seen) becomes a brake, whose excursion (the
            shortest stop) is within the one of the plan before, which was checked. Off, the
            envelope rests on the targets being inside and reached at rest; with feed-forward
            the path may then leave it, which the clip turns into a jump of acceleration and jerk.
    """

    def __init__(self, envelope: LimitEnvelope, period: float, jerk=None, interpolate: bool = True,
                 per_joint: bool = True, clip: bool = True, feedforward: bool = False, guard: bool = True):
        self.envelope = envelope
        self.period = dt = float(period)
        n = self._n = len(envelope.joint_names)
        self._lo = np.asarray(envelope.lower, dtype=float)
        self._hi = np.asarray(envelope.upper, dtype=float)
        self._hard_lo = None if envelope.hard_lower is None else np.asarray(envelope.hard_lower, float)
        self._hard_hi = None if envelope.hard_upper is None else np.asarray(envelope.hard_upper, float)
        j = envelope.jerk if jerk is None else jerk
        if j is None:
            raise ValueError("ruckig needs a jerk limit: the envelope has none, pass jerk=")
        self.jerk = np.asarray(j, dtype=float) * np.ones(n)
        self._vmax = np.asarray(envelope.velocity, float) * _SHRINK
        self._amax = np.asarray(envelope.acceleration, float) * _SHRINK
        groups = [[i] for i in range(n)] if per_joint else [list(range(n))]
        self._units = []  # (dof indices, Ruckig, InputParameter, OutputParameter)
        for idx in groups:
            m = len(idx)
            inp = ruckig.InputParameter(m)
            inp.max_velocity = self._vmax[idx].tolist()
            inp.max_acceleration = self._amax[idx].tolist()
            inp.max_jerk = (self.jerk[idx] * _SHRINK).tolist()
            inp.max_position = self._hi[idx].tolist()  # ignored by the community version (Pro only)
            inp.min_position = self._lo[idx].tolist()
            self._units.append((idx, ruckig.Ruckig(m, dt), inp, ruckig.OutputParameter(m)))
        self._resting = [False] * len(self._units)  # a unit's ruckig Finished: its joints held
        self.interpolate = interpolate
        self.clip = clip
        self.feedforward = feedforward
        self.guard = guard
        self.command: Optional[np.ndarray] = None
        self.velocity = np.zeros(n)
        self.acceleration = np.zeros(n)
        self.target: Optional[np.ndarray] = None
        self._prev_target: Optional[np.ndarray] = None  # the last target (None: from rest)
        self._halting = False
        self.errors = 0  # ruckig results < 0
        self.clipped = 0  # commands the clip changed
        self.clip_max = 0.0  # by at most this [rad]
        self.ff_dropped = 0  # feed-forward targets planned at rest instead (their path left the envelope)
        self.guard_brakes = 0  # targets refused (a brake instead): even the plan at rest left the envelope

    @property
    def started(self) -> bool:
        return self.command is not None

    @property
    def halting(self) -> bool:
        return self._halting

    def reset(self, q_measured) -> np.ndarray:
        q = np.array(q_measured, dtype=float).reshape(-1)
        if self._hard_lo is not None:
            q = np.minimum(np.maximum(q, self._hard_lo), self._hard_hi)
        self.command = q.copy()
        self.velocity = np.zeros(self._n)
        self.acceleration = np.zeros(self._n)
        self.target = np.minimum(np.maximum(q, self._lo), self._hi)
        self._halting = False
        self._prev_target = None
        for u, (idx, otg, inp, _) in enumerate(self._units):
            zero = [0.0] * len(idx)
            inp.control_interface = ruckig.ControlInterface.Position
            inp.current_position = q[idx].tolist()
            inp.current_velocity = zero
            inp.current_acceleration = zero
            inp.target_position = self.target[idx].tolist()
            inp.target_velocity = zero
            inp.target_acceleration = zero
            inp.minimum_duration = None
            otg.reset()  # else an input equal to the cached one would resume the old trajectory
            self._resting[u] = False
        return self.command.copy()

    def _wake(self, u: int) -> None:
        """Leave a unit's hold: its ruckig starts again from the held command at rest."""
        if self._resting[u]:
            self._resting[u] = False
            idx, _, inp, _ = self._units[u]
            inp.current_position = self.command[idx].tolist()
            inp.current_velocity = [0.0] * len(idx)
            inp.current_acceleration = [0.0] * len(idx)

    def set_target(self, q_target, horizon: float) -> None:
        q = np.array(q_target, dtype=float).reshape(-1)
        self.target = np.minimum(np.maximum(q, self._lo), self._hi)
        self._halting = False
        h = max(float(horizon), self.period)
        vf = self._feedforward(h) if self.feedforward else None
        for u, (idx, otg, inp, _) in enumerate(self._units):
            self._wake(u)
            inp.control_interface = ruckig.ControlInterface.Position  # after a halt or a brake
            inp.target_position = self.target[idx].tolist()
            inp.target_velocity = [0.0] * len(idx)
            inp.minimum_duration = h if self.interpolate else None
            if vf is not None and np.any(vf[idx] != 0.0):
                inp.target_velocity = vf[idx].tolist()
                if self.guard and not self._inside(u):
                    inp.target_velocity = [0.0] * len(idx)  # the path to the moving target leaves the envelope
                    self.ff_dropped += 1
                else:
                    continue
            if self.guard and not self._inside(u):
                self._brake(u)  # never seen: the plan at rest leaves the envelope; stop instead
                self.guard_brakes += 1
        self._prev_target = self.target.copy()

    def _feedforward(self, horizon: float) -> np.ndarray:
        """Target velocity: the policy's (last two targets over the horizon), capped so that
        braking from the target at that speed (jerk-limited, from zero acceleration) stops
        inside the envelope; 0 for the first target after a start or a halt."""
        if self._prev_target is None:
            return np.zeros(self._n)
        v = np.clip((self.target - self._prev_target) / horizon, -self._vmax, self._vmax)
        room = np.where(v > 0, self._hi - self.target, self.target - self._lo)
        a, j = self._amax, self.jerk * _SHRINK
        v1 = np.cbrt(room * room * j)  # braking distance v sqrt(v / j) while v <= a^2 / j
        v2 = -a * a / (2 * j) + np.sqrt(a ** 4 / (4 * j * j) + 2 * a * room)  # v^2/2a + v a/2j
        cap = 0.9 * np.where(v1 <= a * a / j, v1, v2)
        return np.clip(v, -cap, cap)

    def _inside(self, u: int) -> bool:
        """The trajectory a unit planned from its input stays inside the envelope (or, on a
        joint outside it, no farther out than the command): ruckig's position extrema."""
        idx, otg, inp, _ = self._units[u]
        traj = ruckig.Trajectory(len(idx))
        if otg.calculate(inp, traj) < 0:
            return False
        lo = np.minimum(self._lo, self.command) - 1e-12  # round-off, as MotionLimitChecker allows
        hi = np.maximum(self._hi, self.command) + 1e-12
        return all(lo[i] <= b.min and b.max <= hi[i] for i, b in zip(idx, traj.position_extrema))

    def halt(self) -> None:
        if self.command is None:
            return
        self._halting = True
        self._prev_target = None
        rest = self.command.copy()
        for u in range(len(self._units)):
            self._wake(u)
            rest[self._units[u][0]] = self._brake(u)
        self.target = rest

    def _brake(self, u: int) -> np.ndarray:
        """A unit decelerates to rest as fast as its limits allow; returns where it stops."""
        idx, otg, inp, _ = self._units[u]
        inp.control_interface = ruckig.ControlInterface.Velocity
        inp.target_velocity = [0.0] * len(idx)
        inp.target_acceleration = [0.0] * len(idx)
        inp.minimum_duration = None
        traj = ruckig.Trajectory(len(idx))
        if otg.calculate(inp, traj) >= 0:
            return np.array(traj.at_time(traj.duration)[0])
        return self.command[idx]

    def step(self) -> np.ndarray:
        if self.command is None:
            raise RuntimeError("RuckigStreamer.step() before reset(q_measured)")
        new = self.command.copy()
        for u, (idx, otg, inp, out) in enumerate(self._units):
            if self._resting[u]:
                # Finished: hold. ruckig itself would go on integrating its final state, whose
                # velocity after a Velocity-interface stop is ~1e-16, not 0: the command drifts
                # by an ulp now and then and `velocity == 0.0` (at_rest) flickers.
                continue
            res = otg.update(inp, out)
            if res < 0:  # no output written: these joints repeat their command (counted)
                self.errors += 1
                continue
            out.pass_to_input(inp)
            new[idx] = out.new_position
            if res == ruckig.Result.Finished:
                if inp.control_interface == ruckig.ControlInterface.Position and any(inp.target_velocity):
                    self._brake(u)  # at the target in motion and no next target: come to rest
                else:
                    self._resting[u] = True
        if self.clip:
            c = self.command
            g = np.minimum(np.maximum(new, np.minimum(self._lo, c)), np.maximum(self._hi, c))
            if not np.array_equal(g, new):
                self.clipped += 1
                self.clip_max = max(self.clip_max, float(np.max(np.abs(g - new))))
                new = g
        v = (new - self.command) / self.period
        self.acceleration = (v - self.velocity) / self.period
        self.velocity = v
        self.command = new
        return new.copy()


class ValidatedRuckigStreamer(RuckigStreamer):
    """The per-joint RuckigStreamer behind JointCommandStreamer's own argument and input checks
    (as an adoption would have it), with a_max / (2 dt) where the envelope has no jerk: what
    ``--tests`` runs today's streamer tests on."""

    def __init__(self, envelope: LimitEnvelope, period: float):
        self._checks = JointCommandStreamer(envelope, period)  # raises as today's streamer does
        jerk = None if envelope.jerk is not None else np.asarray(envelope.acceleration, float) / (2.0 * period)
        super().__init__(envelope, period, jerk)

    def reset(self, q_measured) -> np.ndarray:
        return super().reset(self._checks._vector(q_measured, "q_measured"))

    def set_target(self, q_target, horizon: float) -> None:
        q = self._checks._vector(q_target, "q_target")
        try:
            h = float(horizon)
        except (TypeError, ValueError):
            raise ValueError(f"horizon must be a finite number [s], got {horizon!r}") from None
        if not math.isfinite(h):
            raise ValueError(f"horizon must be a finite number [s], got {horizon!r}")
        super().set_target(q, h)


# ---------------------------------------------------------------------- scenario
def scenario(env: LimitEnvelope, dt: float, ticks: int, seed: int) -> list[tuple[list, int]]:
    """Per tick: (operations before its steps, number of steps). Operations: ("reset", q),
    ("target", q, horizon), ("halt",)."""
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(env.lower, float), np.asarray(env.upper, float)
    hlo, hhi = np.asarray(env.hard_lower, float), np.asarray(env.hard_upper, float)
    span = hi - lo
    every = int(round(POLICY_PERIOD / dt))
    to_rest = float(np.max(np.asarray(env.velocity) / np.asarray(env.acceleration)))  # from full speed [s]
    rest_periods = int(math.ceil(to_rest / POLICY_PERIOD))
    out: list[tuple[list, int]] = []

    def period(ops: list, halt_at: Optional[int] = None) -> None:
        """One policy period of grid steps, in ticks of 1 step or, late, 2 or 3 (caught up)."""
        done = 0
        while done < every:
            k = min(int(rng.choice([1] * 8 + [2, 3])), every - done)
            if halt_at is not None and done <= halt_at < done + k:
                ops.append(("halt",))
            out.append((ops, k))
            ops = []
            done += k

    while len(out) < ticks:
        # a stream: start, then policy periods
        q0 = rng.uniform(lo, hi)
        if rng.random() < 1 / 3:  # start in the margin zone on some joints
            m = rng.random(q0.size) < 0.5
            side = rng.random(q0.size) < 0.5
            u = rng.uniform(0.05, 0.95, q0.size)
            q0 = np.where(m & side, lo - u * (lo - hlo), np.where(m, hi + u * (hhi - hi), q0))
        if rng.random() < 0.5:
            period([("reset", q0)])  # no target yet: back into the envelope (margin start)
            ops: list = []
        else:
            ops = [("reset", q0)]
        target = np.minimum(np.maximum(q0, lo), hi)
        for _ in range(int(rng.integers(4, 16))):
            if rng.random() < 0.25:  # a far jump
                target = rng.uniform(lo - 0.1 * span, hi + 0.1 * span)
            else:  # a policy's small step
                target = target + rng.normal(0.0, 0.02, target.size)
            ops.append(("target", target.copy(), POLICY_PERIOD))
            halt_at = int(rng.integers(1, every)) if rng.random() < 0.1 else None
            period(ops, halt_at)
            ops = []
            if halt_at is not None:  # held until at rest (v_max / a_max), then 1 to 3 periods more
                for _ in range(rest_periods + int(rng.integers(1, 4))):
                    period([])
    return out[:ticks]


def run(streamer, sc, timed: bool = False):
    """Runs the scenario; returns (commands of every step, per tick: (tick time [s], index of
    its last command), stream starts as (command index, measured), targets as (command
    index, target), halts as command index)."""
    cmds, ticks, starts, targets, halts = [], [], [], [], []
    clock = time.perf_counter
    for ops, k in sc:
        t0 = clock()
        for op in ops:
            if op[0] == "reset":
                first = streamer.reset(op[1])
            elif op[0] == "target":
                streamer.set_target(op[1], op[2])
            else:
                streamer.halt()
        for _ in range(k):
            c = streamer.step()
            if not timed:
                cmds.append(c)
        dt = clock() - t0
        if timed:
            ticks.append(dt)
            continue
        for op in ops:
            if op[0] == "reset":
                starts.append((len(cmds) - k - 1, op[1], first))
            elif op[0] == "target":
                targets.append((len(cmds) - k, np.asarray(streamer.target).copy()))
            else:
                halts.append(len(cmds) - k)
        ticks.append((0.0, len(cmds) - 1))
    return cmds, ticks, starts, targets, halts


def judge(env: LimitEnvelope, dt: float, sc, cmds, ticks, starts, targets, halts) -> dict:
    """Every command through MotionLimitChecker (grid stream), the sent commands (the last of
    each tick) at their stamps, halts reaching rest and holding there."""
    grid = MotionLimitChecker(env, dt)
    stamped = MotionLimitChecker(env, dt, hold_gap=MAX_COMMAND_GAP)
    start_at = {i + 1: (m, f) for i, m, f in starts}  # first step command index -> measured
    # The stream: reset's command, then the steps. Insert the first commands.
    stream: list[tuple[np.ndarray, Optional[np.ndarray], bool]] = []
    first_ok = True
    for i, c in enumerate(cmds):
        if i in start_at:
            m, f = start_at[i]
            stream.append((f, m, True))
            first_ok &= bool(np.array_equal(f, np.minimum(np.maximum(m, env.hard_lower), env.hard_upper)))
        stream.append((c, None, False))
    first_violation = None
    for c, m, new in stream:
        if new:
            grid.restart()
        why = grid.check(c, measured=m)
        if why and first_violation is None:
            first_violation = why
    # Stamped: a tick sends the last of its k commands, stamped at the grid time.
    t, last_sent = 0.0, None
    idx = 0
    sent_first_violation = None
    tick_ends = [e for _, e in ticks]
    step_of_tick = [k for _, k in sc]
    s_iter = iter(sorted(start_at))
    next_start = next(s_iter, None)
    for end, k in zip(tick_ends, step_of_tick):
        t += k * dt
        while next_start is not None and next_start <= end:
            m, f = start_at[next_start]
            stamped.restart()
            stamped.check(f, measured=m, stamp=t - k * dt)
            next_start = next(s_iter, None)
        why = stamped.check(cmds[end], stamp=t)
        if why and sent_first_violation is None:
            sent_first_violation = why
    # Halts: rest (velocity exactly 0) reached before the next operation and held.
    cm = np.asarray(cmds)
    ops_at = sorted({i for i, _ in targets} | {i + 1 for i, _, _ in starts})
    halt_ticks, halt_ok = [], True
    for h in halts:
        nxt = next((i for i in ops_at if i > h), len(cm))
        seg = cm[h:nxt]
        d = np.any(np.diff(cm[h - 1:nxt], axis=0) != 0.0, axis=1)
        moving = np.flatnonzero(d)
        rest = 0 if moving.size == 0 else int(moving[-1]) + 1
        if rest >= len(seg):
            halt_ok = False
        halt_ticks.append(rest)
    return {"checked": grid.checked, "violations": len(grid.violations), "first_violation": first_violation,
            "sent_checked": stamped.checked, "sent_violations": len(stamped.violations),
            "sent_first_violation": sent_first_violation, "first_is_measured": first_ok,
            "halts": len(halts), "halts_at_rest": halt_ok,
            "halt_ticks_max": max(halt_ticks) if halt_ticks else 0,
            "peak_velocity": grid.peak_velocity, "peak_acceleration": grid.peak_acceleration}


def peak_jerk(cmds, starts, dt: float, jerk) -> float:
    """Largest |d3q| / (j dt^3) over every stream (each from rest at its first command)."""
    c = np.asarray(cmds)
    st = sorted((i + 1, f) for i, _, f in starts)
    peak = 0.0
    for (b0, f), (b1, _) in zip(st, st[1:] + [(len(c), None)]):
        seg = np.concatenate([np.tile(f, (3, 1)), c[b0:b1]])
        peak = max(peak, float(np.max(np.abs(np.diff(seg, n=3, axis=0)) / (np.asarray(jerk) * dt ** 3))))
    return peak


# ---------------------------------------------------------------------- tracking probes
def sine(make, env, dt: float, seconds: float = 4.0) -> dict:
    """Targets every policy period on q(t) = c + A sin(2 pi f t) (A = 0.3 rad, f = 0.5 Hz),
    each the position one period ahead (reached over the horizon): RMS error of the commands
    against q(t) and the lag [ms] minimising it."""
    lo, hi = np.asarray(env.lower, float), np.asarray(env.upper, float)
    c0 = 0.5 * (lo + hi)
    A, f = np.minimum(0.3, 0.4 * (hi - lo)), 0.5
    ref = lambda t: c0 + A * np.sin(2 * math.pi * f * t)  # noqa: E731
    s = make()
    s.reset(ref(0.0))
    every = int(round(POLICY_PERIOD / dt))
    n = int(seconds / dt)
    cmds = np.empty((n, c0.size))
    for k in range(n):
        if k % every == 0:
            s.set_target(ref((k + every) * dt), POLICY_PERIOD)
        cmds[k] = s.step()
    t = (np.arange(n) + 1) * dt
    sl = slice(int(0.5 / dt), n)  # after the start
    rms = float(np.sqrt(np.mean((cmds[sl] - ref(t[sl][:, None])) ** 2)))
    shifts = np.arange(-int(0.05 / dt), int(0.15 / dt))
    errs = [np.mean((cmds[sl] - ref(t[sl][:, None] - d * dt)) ** 2) for d in shifts]
    return {"sine_rms_mrad": 1e3 * rms, "sine_lag_ms": 1e3 * float(shifts[int(np.argmin(errs))] * dt)}


def walk(make, env, dt: float, seconds: float = 4.0, seed: int = 3) -> dict:
    """A policy's random walk: from the envelope's middle, each target the last one plus
    N(0, 0.02 rad) per joint, every policy period. Max-joint distance to the target one
    policy period after it came (median, p95), after the first 0.5 s."""
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(env.lower, float), np.asarray(env.upper, float)
    q = 0.5 * (lo + hi)
    s = make()
    s.reset(q)
    every = int(round(POLICY_PERIOD / dt))
    errs = []
    tgt = q.copy()
    for k in range(int(seconds / dt)):
        if k % every == 0:
            if k * dt >= 0.5:
                errs.append(float(np.max(np.abs(s.command - tgt))))
            tgt = np.clip(tgt + rng.normal(0.0, 0.02, q.size), lo, hi)
            s.set_target(tgt, POLICY_PERIOD)
        s.step()
    e = np.asarray(errs)
    return {"walk_end_median_rad": float(np.median(e)), "walk_end_p95_rad": float(np.percentile(e, 95))}


def step_and_halt(make, env, dt: float) -> dict:
    """A 0.2 rad step of joint 1 from rest: time to within 1e-4 rad; then from cruise at
    full speed (a far target, 0.4 s in), halt: time to rest [ms]."""
    lo, hi = np.asarray(env.lower, float), np.asarray(env.upper, float)
    q0 = 0.5 * (lo + hi)
    s = make()
    s.reset(q0)
    tgt = q0.copy()
    tgt[0] += 0.2
    s.set_target(tgt, POLICY_PERIOD)
    k = 0
    while np.max(np.abs(s.step() - tgt)) > 1e-4 and k < 10000:
        k += 1
    settle = (k + 1) * dt
    s = make()
    s.reset(q0)
    tgt = q0.copy()
    tgt[0] = hi[0]
    s.set_target(tgt, POLICY_PERIOD)
    for _ in range(int(0.4 / dt)):
        s.step()
    s.halt()
    k = 0
    while np.any(s.velocity != 0.0) or k == 0:
        s.step()
        k += 1
        if k > 10000:
            break
    return {"step_settle_ms": 1e3 * settle, "halt_to_rest_ms": 1e3 * (k - 1) * dt}


def deterministic(make, sc) -> bool:
    a = np.asarray(run(make(), sc)[0])
    b = np.asarray(run(make(), sc)[0])
    s = make()
    run(s, sc[: len(sc) // 3])
    c = np.asarray(run(s, sc)[0])  # reused instance (its scenario starts with a reset)
    return a.tobytes() == b.tobytes() == c.tobytes()


# ---------------------------------------------------------------------- main
def variants(name: str, env: LimitEnvelope, dt: float):
    """(label, factory, envelope its stream is judged against). ruckig: "per joint" is one
    Ruckig(1, dt) per joint, "synced" one Ruckig(n, dt) (time synchronisation); "interp" is
    minimum_duration = horizon, "optimal" without; "+ff" reaches targets in motion."""
    a = np.asarray(env.acceleration, float)
    R = RuckigStreamer
    out = [("ours", lambda: JointCommandStreamer(env, dt), env)]
    if env.jerk is None:  # the Piper: a jerk limit of our choosing, a / (2 dt) or a / (4 dt)
        e2, e4 = (dataclasses.replace(env, jerk=a / (d * dt)) for d in (2, 4))
        j2, j4 = e2.jerk, e4.jerk
        out += [("ours + jerk a/(2dt)", lambda: JointCommandStreamer(e2, dt), e2),
                ("ours + jerk a/(4dt)", lambda: JointCommandStreamer(e4, dt), e4),
                ("ruckig per joint interp, a/(2dt)", lambda: R(env, dt, j2), e2),
                ("ruckig per joint interp, a/(4dt)", lambda: R(env, dt, j4), e4),
                ("ruckig synced interp, a/(2dt)", lambda: R(env, dt, j2, per_joint=False), e2),
                ("ruckig synced optimal, a/(2dt)", lambda: R(env, dt, j2, False, per_joint=False), e2),
                ("ruckig synced interp+ff, a/(2dt)", lambda: R(env, dt, j2, per_joint=False, feedforward=True), e2),
                ("ruckig synced interp+ff, no guard", lambda: R(env, dt, j2, per_joint=False, feedforward=True,
                                                               guard=False), e2),
                ("ruckig per joint, bare (no guard/clip)", lambda: R(env, dt, j2, clip=False, guard=False), e2)]
    else:
        out += [("ruckig per joint interp", lambda: R(env, dt), env),
                ("ruckig synced interp", lambda: R(env, dt, per_joint=False), env),
                ("ruckig synced optimal", lambda: R(env, dt, None, False, per_joint=False), env),
                ("ruckig synced interp+ff", lambda: R(env, dt, per_joint=False, feedforward=True), env),
                ("ruckig per joint, bare (no guard/clip)", lambda: R(env, dt, clip=False, guard=False), env)]
    return out


def evaluate(name: str, ticks: int, repeats: int, seed: int) -> dict:
    robot = RobotModel.builtin(name)
    env = robot.envelope()
    dt = 1.0 / robot.control_rate_hz
    sc = scenario(env, dt, ticks, seed)
    vs = variants(name, env, dt)
    # cost: interleaved repeats, per tick the minimum over repeats
    times = {label: [] for label, _, _ in vs}
    gc.disable()
    try:
        for _ in range(repeats):
            for label, make, _ in vs:
                times[label].append(run(make(), sc, timed=True)[1])
    finally:
        gc.enable()
    res: dict = {"robot": name, "dt": dt, "ticks": len(sc), "steps": int(sum(k for _, k in sc)),
                 "late_ticks": int(sum(k > 1 for _, k in sc)), "ruckig": ruckig.__version__, "variants": {}}
    ref_p50 = ref_p99 = None
    for label, make, judge_env in vs:
        t = np.min(np.asarray(times[label]), axis=0) * 1e6
        with_target = np.asarray([any(op[0] == "target" for op in ops) for ops, _ in sc])
        p50, p99 = float(np.median(t)), float(np.percentile(t, 99))
        if ref_p50 is None:
            ref_p50, ref_p99 = p50, p99
        s = make()
        cmds, tk, starts, targets, halts = run(s, sc)
        r = {"tick_p50_us": p50, "tick_p99_us": p99, "ratio_p50": p50 / ref_p50, "ratio_p99": p99 / ref_p99,
             "target_tick_p50_us": float(np.median(t[with_target]))}
        r.update(judge(judge_env, dt, sc, cmds, tk, starts, targets, halts))
        if judge_env.jerk is not None:
            r["peak_jerk"] = peak_jerk(cmds, starts, dt, judge_env.jerk)
        elif env.jerk is None:
            r["peak_jerk_vs_a/(2dt)"] = peak_jerk(cmds, starts, dt, np.asarray(env.acceleration) / (2 * dt))
        r["errors"] = getattr(s, "errors", 0)
        r["clipped"] = getattr(s, "clipped", 0)
        r["clip_max"] = getattr(s, "clip_max", 0.0)
        r["ff_dropped"] = getattr(s, "ff_dropped", 0)
        r["guard_brakes"] = getattr(s, "guard_brakes", 0)
        r["deterministic"] = deterministic(make, sc[: min(len(sc), 3000)])
        r.update(sine(make, env, dt))
        r.update(walk(make, env, dt))
        r.update(step_and_halt(make, env, dt))
        res["variants"][label] = r
    return res


def raw_halt_residual(name: str) -> dict:
    """Why RuckigStreamer holds its command once ruckig reports Finished: bare ruckig, one
    joint at full speed braked by the Velocity interface to 0, then 2 s more of update():
    its final velocity and the commands that still moved after Finished."""
    robot = RobotModel.builtin(name)
    env = robot.envelope()
    dt = 1.0 / robot.control_rate_hz
    a = float(env.acceleration[0])
    otg, inp, out = ruckig.Ruckig(1, dt), ruckig.InputParameter(1), ruckig.OutputParameter(1)
    inp.current_position, inp.current_velocity = [0.0], [float(env.velocity[0])]
    inp.max_velocity, inp.max_acceleration = [float(env.velocity[0])], [a]
    inp.max_jerk = [float(env.jerk[0]) if env.jerk is not None else a / (2 * dt)]
    inp.control_interface = ruckig.ControlInterface.Velocity
    inp.target_velocity = [0.0]
    finished, last, moved = False, None, 0
    for _ in range(int(2.0 / dt) + 400):
        res = otg.update(inp, out)
        out.pass_to_input(inp)
        p = out.new_position[0]
        if finished and p != last:
            moved += 1
        finished = finished or res == ruckig.Result.Finished
        last = p
    return {"final_velocity": out.new_velocity[0], "moved_after_finished": moved, "of": int(2.0 / dt) + 400}


def bound_attack(name: str, tries: int = 200, seed: int = 1) -> dict:
    """ruckig's position limits are not enforced (community version), so the envelope rests on
    its targets being inside and reached at rest. The attack on that: joint 1 running toward a
    bound, then a new target at the bound or just short of it while the other joints get far
    targets (time synchronisation stretches joint 1's profile) and a horizon of 0, 50 or 500 ms;
    2 s of commands each, clip off; per joint or synced, interpolating or time-optimal; half at
    rest without the guard (bare ruckig), half with feed-forward and the guard (after two
    targets in a row toward the bound). Returns the farthest any
    command went outside the envelope [rad], ruckig errors, and the try and step of the worst."""
    robot = RobotModel.builtin(name)
    env = robot.envelope()
    dt = 1.0 / robot.control_rate_hz
    a = np.asarray(env.acceleration, float)
    j = env.jerk if env.jerk is not None else a / (2 * dt)
    lo, hi = np.asarray(env.lower, float), np.asarray(env.upper, float)
    rng = np.random.default_rng(seed)
    worst, where, errors = 0.0, None, 0
    for trial in range(tries):
        s = RuckigStreamer(env, dt, j, interpolate=trial % 3 != 2, per_joint=trial % 3 == 0, clip=False,
                           feedforward=trial % 4 >= 2, guard=trial % 4 >= 2)  # at rest: bare ruckig
        q0 = rng.uniform(lo, hi)
        s.reset(q0)
        t = q0.copy()
        t[0] = hi[0] if rng.random() < 0.5 else lo[0]
        s.set_target(t, POLICY_PERIOD)
        for _ in range(int(rng.integers(5, int(0.6 / dt)))):
            s.step()
        t2 = rng.uniform(lo, hi)
        t2[0] = t[0] - np.sign(t[0] - s.command[0]) * rng.uniform(0.0, 0.05) * (rng.random() < 0.5)
        s.set_target(t2, float(rng.choice([0.0, POLICY_PERIOD, 0.5])))
        for k in range(int(2.0 / dt)):
            if k == int(0.05 / dt) and trial % 4 >= 2:  # a third target, on toward the bound
                t3 = t2.copy()
                t3[0] = t[0]
                s.set_target(t3, POLICY_PERIOD)
            c = s.step()
            out = float(np.max(np.maximum(lo - c, c - hi)))
            if out > worst:
                worst, where = out, (trial, k + 1)
        errors += s.errors
    return {"tries": tries, "worst_outside_rad": worst, "at": where, "errors": errors}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--ticks", type=int, default=0,
                   help="ticks per robot (default: 4000, 20 s, on the Piper; 5000, about 6.5 s, on the Panda)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--seed", type=int, default=20)
    p.add_argument("--robots", default="piper,panda")
    p.add_argument("--json", help="write the results here")
    p.add_argument("--tests", action="store_true",
                   help="instead: run test/core/test_streaming.py and test/core/test_supervisor.py on "
                        "ValidatedRuckigStreamer (per joint) in place of today's streamer")
    a = p.parse_args(argv)
    if a.tests:
        import pytest

        import actionground_ros.core as core
        import actionground_ros.core.supervisor as supervisor
        core.JointCommandStreamer = ValidatedRuckigStreamer  # before pytest imports the test modules
        supervisor.JointCommandStreamer = ValidatedRuckigStreamer
        root = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
        tests = [os.path.join(root, "test", "core", f) for f in ("test_streaming.py", "test_supervisor.py")]
        return int(pytest.main(["-q", "-p", "no:cacheprovider", *tests]))
    results = []
    print(f"ruckig {ruckig.__version__}; per tick: min over {a.repeats} interleaved repeats")
    for name in a.robots.split(","):
        rate = RobotModel.builtin(name).control_rate_hz
        r = evaluate(name, a.ticks or int(20 * rate / (1 if rate <= 200 else 4)), a.repeats, a.seed)
        r["bound_attack"] = bound_attack(name, tries=100 if rate > 200 else 200)
        r["raw_halt"] = raw_halt_residual(name)
        results.append(r)
        print(f"\n== {name}: dt {r['dt'] * 1e3:g} ms, {r['ticks']} ticks ({r['late_ticks']} late), "
              f"{r['steps']} steps")
        hdr = (f"{'variant':36s} {'p50us':>6s} {'p99us':>6s} {'x50':>5s} {'x99':>5s} {'tgt50':>6s} {'viol':>5s} "
               f"{'sent':>4s} {'halt':>4s} {'det':>3s} {'c+e':>5s} {'jerk':>6s} {'end50':>7s} {'end95':>7s} "
               f"{'sine':>6s} {'lag':>5s} {'settle':>6s} {'stop':>5s}")
        print(hdr)
        for label, v in r["variants"].items():
            jk = v.get("peak_jerk", v.get("peak_jerk_vs_a/(2dt)", float("nan")))
            print(f"{label:36s} {v['tick_p50_us']:6.1f} {v['tick_p99_us']:6.1f} {v['ratio_p50']:5.2f} "
                  f"{v['ratio_p99']:5.2f} {v['target_tick_p50_us']:6.1f} {v['violations']:5d} "
                  f"{v['sent_violations']:4d} {'ok' if v['halts_at_rest'] else 'NO':>4s} "
                  f"{'ok' if v['deterministic'] else 'NO':>3s} {v['clipped'] + v['errors']:5d} {jk:6.2f} "
                  f"{v['walk_end_median_rad']:7.4f} {v['walk_end_p95_rad']:7.4f} {v['sine_rms_mrad']:6.2f} "
                  f"{v['sine_lag_ms']:5.0f} {v['step_settle_ms']:6.0f} {v['halt_to_rest_ms']:5.0f}")
        for label, v in r["variants"].items():
            if v["clipped"] or v["errors"]:
                print(f"  {label}: the envelope clip changed {v['clipped']} commands, by at most "
                      f"{v['clip_max']:.3g} rad; ruckig errors {v['errors']}")
            if v["guard_brakes"]:
                print(f"  {label}: {v['guard_brakes']} targets refused by the guard (a brake instead)")
            if v["ff_dropped"]:
                print(f"  {label}: {v['ff_dropped']} targets planned at rest instead of in motion "
                      "(the path left the envelope)")
            if v["first_violation"] or v["sent_first_violation"]:
                print(f"  {label}: first violation: {v['first_violation']}; sent: {v['sent_first_violation']}")
        b = r["bound_attack"]
        print(f"  bound attack (ruckig, clip off, {b['tries']} tries of 2 s): farthest outside the envelope "
              f"{b['worst_outside_rad']:.3g} rad (try, step {b['at']}), ruckig errors {b['errors']}")
        h = r["raw_halt"]
        print(f"  bare ruckig after a Velocity-interface stop: final velocity {h['final_velocity']:.3g} rad/s, "
              f"{h['moved_after_finished']} of {h['of']} later commands still moved (RuckigStreamer holds instead)")
    print("\ncolumns:\n" + "\n".join("  " + c for c in (
        "p50us/p99us: cost of a tick [us]; x50/x99: ratio to 'ours'; tgt50: median cost of a tick with a new target",
        "viol: MotionLimitChecker violations over every command; sent: over the sent commands at their stamps",
        "halt: every halt at rest (velocity == 0.0) and held; det: bit for bit on fresh and reused instances",
        "c+e: commands the envelope clip changed + ruckig errors; jerk: peak |d3q| / (j dt^3) (on the Piper,",
        "  'ours' against a/(2dt))",
        "end50/end95: a policy's random walk (0.02 rad steps): max-joint distance to the target a policy period",
        "  after it came [rad], median / p95",
        "sine: RMS error [mrad] on a 0.5 Hz sine of 0.3 rad; lag: the shift minimising it [ms]",
        "settle: a 0.2 rad step to within 1e-4 rad [ms]; stop: halt from full speed to rest [ms]")))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(results, f, indent=1, default=float)
    return 0


if __name__ == "__main__":
    sys.exit(main())
