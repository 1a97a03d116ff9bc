"""Joint command streaming at the robot rate, inside the limit envelope.

A policy gives a joint target every policy period (e.g. 50 ms); the robot
takes a command every control period ``dt`` (5 ms on the Piper, 1 ms on the
Panda). :class:`JointCommandStreamer` moves the command toward the latest
target, spreading the motion over the remaining policy period (interpolation)
and never exceeding the envelope's position, velocity and acceleration limits
(and jerk where the envelope has one), all measured as the robot measures
them: backward differences of consecutive commands at ``dt``, starting from
rest at the reset position.

Algorithm (per joint, vectorised over joints, O(1) per cycle):

1. **Acceleration-limited planner, exact in discrete time.** The planner's
   state is a position ``p`` and the velocity ``v`` of its last step. Its
   velocity can change by at most ``d = a_max dt`` per cycle. Braking at the
   full rate from ``v`` covers ``S(v) = dt * sum_{i>=1} max(v - i d, 0)``; the
   largest velocity that still stops within a distance ``x`` (this cycle's
   step included) is ``V(x)``, the inverse of ``v dt + S(v)``, in closed form
   (``n = ceil((sqrt(1 + 8x/(dt d)) - 1)/2)``, ``V = x/(n dt) + d (n-1)/2``).
   The next velocity is the desired one,
   ``sign(e) * min(|e| / T_remaining, V(|e|), v_max)`` toward the target
   (``e`` the remaining distance, ``T_remaining >= dt`` the rest of the
   horizon), clipped into ``[v - d, v + d]``, ``[-v_max, v_max]`` and
   ``[-V(p - lower), V(upper - p)]``. Invariant: the planner can always stop
   inside the position bounds (``v - d`` is always admissible), so the clip
   intervals never conflict and the position bound is never hit at speed.
   With a fixed target reached from a feasible state the approach is
   monotone and lands exactly (``V(x) = x/dt`` for the last step).
2. **Jerk: a moving average of the planner's last ``N`` positions** (only
   when the envelope has a jerk limit; ``N = 1`` otherwise). Backward
   differences commute with averaging, so the command's velocity and
   acceleration are averages of the planner's (inside the same bounds) and
   its jerk is ``(a_k - a_{k-N}) / (N dt)``, bounded by ``2 a / (N dt)``.
   ``N = ceil(2 a_max / (j_max dt))`` (4 on the Panda, 4 ms, i.e. ~1.5 ms of
   delay), and the planner's acceleration is capped at ``j_max N dt / 2``.
   Averages of positions inside the envelope stay inside it.
3. All limits used internally are shrunk by ``1e-8`` (relative) so that float
   round-off of the emitted positions cannot push a measured derivative past
   its limit.

**Start in the margin zone.** :meth:`reset` returns the measured position
unchanged even when it lies outside the envelope (inside the margin between
envelope and hard limits). The target becomes that position clipped into the
envelope, so the following commands move back inside at limited velocity,
acceleration and jerk; on such a joint the planner may not move outward
(its outward velocity bound is 0), so each command is no farther outside
than the previous one. Targets are always clipped into the envelope.

**The workspace between targets** (``bounds``, optional): each period's command is taken only if
braking to rest from it at the full rate keeps the tool point inside
:class:`~actionground_ros.core.workspace.WorkspaceBounds`; else the period moves along the
joint-space line toward the target if that passes, or brakes (the tail of the braking path
checked when the previous command was taken). Every limit above still holds: the velocity is
chosen in the same admissible interval.

:meth:`halt` brakes the planner at the full rate to rest (command at rest
``N - 1`` cycles later) and holds there until the next :meth:`set_target`.
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np

from .errors import ConfigError, ConfigIssue, InputError
from .limits import LimitEnvelope
from .workspace import WorkspaceBounds

_SHRINK = 1.0 - 1e-8  # headroom for float round-off in measured derivatives
#: The braking path from a command is checked at this many points besides the command itself
#: (the command is checked exactly; the samples decide only whether it could stop in time).
_BRAKE_SAMPLES = 8


class JointCommandStreamer:
    """Rate-limited interpolation toward the latest joint target.

    Args:
        envelope: Limits every command satisfies.
        period: Control period [s] (1 / robot rate).
        bounds: The workspace the commands' tool point stays in (:class:`WorkspaceBounds`),
            None for none: a period whose command could not brake to rest inside brakes
            instead (counted in :attr:`bounds_brakes`).
    """

    def __init__(self, envelope: LimitEnvelope, period: float, bounds: Optional[WorkspaceBounds] = None):
        # 1 us .. 10 s: a subnormal period underflows dt * dv to 0 and the planner divides by it
        where = "JointCommandStreamer"
        if not (math.isfinite(period) and 1e-6 <= period <= 10.0):
            raise ConfigError([ConfigIssue("period", period, "must be a finite number in [1e-6, 10] s")], where)
        for what in ("lower", "upper", "velocity", "acceleration"):
            v = np.asarray(getattr(envelope, what), dtype=float)
            if v.shape != (len(envelope.joint_names),) or not np.all(np.isfinite(v)):
                raise ConfigError([ConfigIssue(f"envelope.{what}", v.tolist(),
                                               f"must be {len(envelope.joint_names)} finite numbers")], where)
        if not (np.all(np.asarray(envelope.velocity) > 0) and np.all(np.asarray(envelope.acceleration) > 0)
                and np.all(np.asarray(envelope.lower) <= np.asarray(envelope.upper))):
            # (0 or negative limits made the planner emit NaN commands)
            raise ConfigError([ConfigIssue("envelope", {"velocity": np.asarray(envelope.velocity).tolist(),
                                                        "acceleration": np.asarray(envelope.acceleration).tolist()},
                                           "velocity and acceleration limits must be > 0 and lower <= upper")], where)
        self.envelope = envelope
        self.period = dt = float(period)
        self._n = len(envelope.joint_names)
        self._lo = np.asarray(envelope.lower, dtype=float)
        self._hi = np.asarray(envelope.upper, dtype=float)
        hard = (getattr(envelope, "hard_lower", None), getattr(envelope, "hard_upper", None))
        self._hard_lo, self._hard_hi = ((None, None) if hard[0] is None or hard[1] is None
                                        else (np.asarray(hard[0], dtype=float), np.asarray(hard[1], dtype=float)))
        self._vmax = np.asarray(envelope.velocity, dtype=float) * _SHRINK
        amax = np.asarray(envelope.acceleration, dtype=float)
        if envelope.jerk is None:
            self._window = 1
        else:
            jmax = np.asarray(envelope.jerk, dtype=float)
            # ceil with a tolerance so that an exact ratio (Panda: 4.0) is not rounded up
            self._window = max(1, int(math.ceil(float(np.max(2.0 * amax / (jmax * dt))) - 1e-9)))
            amax = np.minimum(amax, 0.5 * jmax * self._window * dt)
        self._dv = amax * _SHRINK * dt  # max velocity change per cycle
        self.command: Optional[np.ndarray] = None
        self.velocity = np.zeros(self._n)
        self.acceleration = np.zeros(self._n)
        self.target: Optional[np.ndarray] = None
        self._remaining = 0.0
        self._halting = False
        self._p = np.zeros(self._n)  # planner position
        self._v = np.zeros(self._n)  # planner velocity
        self._buf = np.zeros((self._window, self._n))  # planner positions, ring buffer
        self._slot = 0
        self.bounds = bounds
        #: Control periods that braked because going on could not have stopped inside ``bounds``.
        self.bounds_brakes = 0
        self._lever_for: Optional[WorkspaceBounds] = None
        self._restart_bounds()

    @property
    def started(self) -> bool:
        return self.command is not None

    @property
    def halting(self) -> bool:
        """A :meth:`halt` is in force (until the next :meth:`set_target`)."""
        return self._halting

    # ------------------------------------------------------------------ helpers
    def _vector(self, x, name: str) -> np.ndarray:
        try:
            q = np.array(x, dtype=float).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise InputError(name, f"must be {self._n} finite numbers [rad]: {exc}") from None
        if q.shape != (self._n,):
            raise InputError(name, f"must have {self._n} entries (joints {self.envelope.joint_names}), got {q.size}")
        if not np.all(np.isfinite(q)):
            bad = [self.envelope.joint_names[i] for i in np.flatnonzero(~np.isfinite(q))]
            raise InputError(name, f"is not finite for joint(s) {bad}: {q.tolist()}")
        return q

    def _clip(self, q: np.ndarray) -> np.ndarray:
        return np.minimum(np.maximum(q, self._lo), self._hi)

    def _stop_speed(self, x: np.ndarray) -> np.ndarray:
        """Largest speed from which braking at the full rate stops within
        distance ``x >= 0``, this cycle's step included: inverse of
        ``v dt + S(v)`` (see the module docstring)."""
        dt, dv = self.period, self._dv
        u = x / (dt * dv)
        n = np.maximum(np.ceil(0.5 * (np.sqrt(1.0 + 8.0 * u) - 1.0)), 1.0)
        return x / (n * dt) + 0.5 * dv * (n - 1.0)

    def _braking_distance(self, v: np.ndarray) -> np.ndarray:
        """Distance S(|v|) the planner covers while braking at the full rate
        from v (the current step excluded)."""
        s = np.abs(v)
        return self._braked(s, np.floor(s / self._dv))  # floor: further steps with positive speed

    def _braked(self, speed: np.ndarray, k: np.ndarray) -> np.ndarray:
        """Distance covered in the first ``k`` further steps of braking at the full rate from
        ``speed`` (``k`` at most the steps with positive speed; broadcasts)."""
        return self.period * (k * speed - self._dv * k * (k + 1.0) / 2.0)

    def _restart_bounds(self) -> None:
        self._bounds_version = -1  # what the stream may keep is read anew at the next check
        self._allowed = 0.0
        self._anchor: Optional[tuple] = None

    def _lever_brake(self, b: WorkspaceBounds) -> np.ndarray:
        """``lever / (2 a)`` per joint, for the braking reach bound (cached per bounds object)."""
        if self._lever_for is not b:
            self._lever_for, self._lever_over_2a = b, b.lever * self.period / (2.0 * self._dv)
        return self._lever_over_2a

    def _braking_clearance(self, p: np.ndarray, v: np.ndarray, allowed: Optional[float] = None) -> tuple[float, float]:
        """(clearance at ``p``, least clearance along the braking path from ``p`` at velocity
        ``v``) [m], the path sampled at up to ``_BRAKE_SAMPLES + 1`` points, ``p`` among them;
        with ``allowed``, the least is the lever arms' bound where that shows the path cannot
        go below ``allowed``."""
        b = self.bounds
        speed = np.abs(v)
        c_p = b.clearance(p)
        if allowed is not None:
            bound = c_p - float(b.lever @ self._braking_distance(v))
            if bound >= allowed:
                return c_p, bound  # the whole path is within reach of c_p (lever arms): no samples
        steps = np.floor(speed / self._dv)  # further periods with positive speed, per joint
        last = int(steps.max())
        least = c_p
        if last > 0:
            i = np.unique(np.round(np.linspace(0.0, last, min(last, _BRAKE_SAMPLES) + 1)))[1:, None]
            k = np.minimum(i, steps)
            least = min(least, b.clearance(p + np.copysign(self._braked(speed, k), v)))
        return c_p, least

    def _can_stop_inside(self, p: np.ndarray, v: np.ndarray) -> bool:
        """Could the planner at position ``p`` with velocity ``v`` brake to rest at the full rate
        with the tool point inside ``bounds`` (no deeper outside than the stream already was)?
        Every command taken is checked exactly, the braking path from it at samples; skipped
        where :attr:`WorkspaceBounds.lever` bounds the tool point's motion within the clearance
        last measured (the docstring of core.workspace)."""
        b = self.bounds
        if self._bounds_version != b.version:
            # New bounds (a held object's hang) or a new stream: what may be kept is what there
            # is now (from the stream's own state), no worse.
            self._bounds_version, self._anchor = b.version, None
            self._allowed = min(0.0, self._braking_clearance(self._p, self._v)[1])
        if self._anchor is not None:
            # Braking from v covers at most v^2 / (2 a) per joint: the tool point stays within
            # lever @ (|p - q_a| + v^2 / (2 a)) of where the anchor measured it (a few array ops).
            q_a, c_a = self._anchor
            if c_a - float(b.lever @ np.abs(p - q_a)) - float(self._lever_brake(b) @ (v * v)) >= self._allowed:
                return True
        c_p, least = self._braking_clearance(p, v, self._allowed)
        self._anchor = (p.copy(), c_p)
        if least < self._allowed and least < b.clearance(self._p):
            # (The second test: the braking path is sampled, so the stream may stand a little
            # below the bound; from there it may go on where it goes no deeper than it is, or it
            # would stand still for good.)
            return False
        self._allowed = min(0.0, max(self._allowed, least))
        return True

    # ------------------------------------------------------------------ API
    def reset(self, q_measured: np.ndarray) -> np.ndarray:
        """Start from the measured position at rest; returns it as the first
        command. A measured position outside the envelope (in its margin) is
        kept as the first command; the following ones move back inside at
        limited rate and never farther out. A measured position beyond the hard
        limits (``envelope.hard_lower/upper``, when known) is clamped onto them:
        no command is ever outside the hard limits (fault case 19; the caller
        refuses to start from a joint farther out than its tolerance)."""
        q = self._vector(q_measured, "q_measured")
        if self._hard_lo is not None:
            q = np.minimum(np.maximum(q, self._hard_lo), self._hard_hi)
        self.command = q.copy()
        self.velocity = np.zeros(self._n)
        self.acceleration = np.zeros(self._n)
        self.target = self._clip(q)
        self._remaining = 0.0
        self._halting = False
        self._p = q.copy()
        self._v = np.zeros(self._n)
        self._buf = np.tile(q, (self._window, 1))
        self._slot = 0
        self._restart_bounds()
        return self.command.copy()

    def set_target(self, q_target: np.ndarray, horizon: float) -> None:
        """New joint target [rad], to be reached over ``horizon`` [s] (the
        policy period) if the limits allow. Clipped into the envelope; ends a
        halt.

        Raises:
            InputError: ``q_target`` has the wrong size or a non-finite entry,
                or ``horizon`` is not finite (``field`` says which). The previous
                target is kept.
        """
        q = self._vector(q_target, "q_target")
        try:
            h = float(horizon)
        except (TypeError, ValueError):
            raise InputError("horizon", f"must be a finite number [s], got {horizon!r}") from None
        if not math.isfinite(h):
            raise InputError("horizon", f"must be a finite number [s], got {horizon!r}")
        self.target = self._clip(q)
        self._remaining = max(0.0, h)
        self._halting = False

    def halt(self) -> None:
        """Decelerate to rest as fast as the limits allow, then hold there
        (until the next :meth:`set_target`). ``target`` becomes the position
        at rest. No-op before :meth:`reset`."""
        if self.command is None:
            return
        self._halting = True
        self._remaining = 0.0
        self.target = self._p + np.sign(self._v) * self._braking_distance(self._v)

    def step(self) -> np.ndarray:
        """Advance one control period; returns the next command [rad] (copy)."""
        if self.command is None:
            raise RuntimeError("JointCommandStreamer.step() before reset(q_measured)")
        dt, p, v = self.period, self._p, self._v
        if self._halting:
            v_des = np.zeros(self._n)
        else:
            err = self.target - p
            dist = np.abs(err)
            horizon = max(self._remaining, dt)
            self._remaining = max(0.0, self._remaining - dt)
            speed = np.minimum(np.minimum(dist / horizon, self._stop_speed(dist)), self._vmax)
            v_des = np.copysign(speed, err)
        # admissible next velocities: rate, speed and stopping-inside-bounds limits;
        # outside the envelope (margin start) the outward bound is 0
        upper = np.minimum(np.minimum(v + self._dv, self._vmax),
                           self._stop_speed(np.maximum(self._hi - p, 0.0)))
        lower = np.maximum(np.maximum(v - self._dv, -self._vmax),
                           -self._stop_speed(np.maximum(p - self._lo, 0.0)))
        v_new = np.minimum(np.maximum(v_des, lower), upper)
        if self.bounds is not None and not self._halting and not self._can_stop_inside(p + v_new * dt, v_new):
            # Each joint on its own leaves the joint-space line toward the target; on the line
            # (every joint's speed the same fraction of its distance) the motion goes where the
            # target is (inside); else brake, the tail of a path checked when the last command
            # was taken.
            err = self.target - p
            dist = np.abs(err)
            moving = dist > 0.0
            v_line = np.zeros(self._n)
            if np.any(moving):
                rate = float(np.min(np.where(moving, speed / np.where(moving, dist, 1.0), np.inf)))
                v_line = np.minimum(np.maximum(err * rate, lower), upper)
            if np.any(v_line != 0.0) and self._can_stop_inside(p + v_line * dt, v_line):
                v_new = v_line
            else:
                v_new = np.minimum(np.maximum(0.0, lower), upper)
                self.bounds_brakes += 1
        p_new = p + v_new * dt
        # round-off guard only (the bounds above keep p_new inside)
        p_new = np.minimum(np.maximum(p_new, np.minimum(self._lo, p)), np.maximum(self._hi, p))
        self._p, self._v = p_new, v_new
        if self._window == 1:
            new = p_new.copy()
        else:
            self._buf[self._slot] = p_new
            self._slot = (self._slot + 1) % self._window
            new = self._buf.sum(axis=0) / self._window
        cmd_velocity = (new - self.command) / dt
        self.acceleration = (cmd_velocity - self.velocity) / dt
        self.velocity = cmd_velocity
        self.command = new
        return new.copy()
