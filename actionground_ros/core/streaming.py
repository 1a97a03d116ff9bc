"""Joint command streaming at the robot rate, inside the limit envelope.

A policy gives a joint target every policy period (e.g. 50 ms); the robot
takes a command every control period (5 ms on the Piper, 1 ms on the Panda).
:class:`JointCommandStreamer` moves the command toward the latest target,
spreading the motion over the remaining policy period (interpolation) and
never exceeding the envelope's position, velocity and acceleration limits
(and jerk where the envelope has one), all measured as the robot measures
them: backward differences of consecutive commands at the control period.

Per joint and cycle, with ``e`` the remaining distance:

* desired speed ``min(|e| / T_remaining, v_max, sqrt(2 a_brake |e|))`` toward
  the target; ``a_brake = a_max / 2`` leaves headroom so braking is always
  feasible;
* the acceleration that reaches it, clipped to ``a_max``; with a jerk limit
  the acceleration follows the demand with time constant ``a_max / j_max``
  and its change is clipped to ``j_max dt``;
* the position is finally clipped into the envelope (a guard that the braking
  rule keeps from engaging); a command never moves farther outside the
  envelope than the measured start, when the arm starts inside the margin.

The first command after :meth:`reset` is the measured position.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from .limits import LimitEnvelope


class JointCommandStreamer:
    """Rate-limited interpolation toward the latest joint target.

    Args:
        envelope: Limits every command satisfies.
        period: Control period [s] (1 / robot rate).
    """

    def __init__(self, envelope: LimitEnvelope, period: float):
        if not period > 0.0:
            raise ValueError(f"period must be > 0 s, got {period}")
        self.envelope = envelope
        self.period = float(period)
        self._lo, self._hi = envelope.lower, envelope.upper
        self._vmax = envelope.velocity
        self._amax = envelope.acceleration
        self._abrake = 0.5 * envelope.acceleration
        self._jmax = envelope.jerk
        self._tau = (np.maximum(envelope.acceleration / envelope.jerk, period)
                     if envelope.jerk is not None else None)
        self.command: Optional[np.ndarray] = None
        self.velocity = np.zeros(len(envelope.joint_names))
        self.acceleration = np.zeros(len(envelope.joint_names))
        self.target: Optional[np.ndarray] = None
        self._remaining = 0.0

    @property
    def started(self) -> bool:
        return self.command is not None

    def reset(self, q_measured: np.ndarray) -> np.ndarray:
        """Start from the measured position at rest; returns it as the first
        command. A measured position inside the margin of the envelope is
        kept as the first command; the following ones move back inside at
        limited rate and never farther out."""
        q = np.minimum(np.maximum(np.asarray(q_measured, dtype=float), self._lo), self._hi)
        self.command = np.asarray(q_measured, dtype=float).copy()
        self.velocity = np.zeros_like(q)
        self.acceleration = np.zeros_like(q)
        self.target = q
        self._remaining = 0.0
        return self.command.copy()

    def set_target(self, q_target: np.ndarray, horizon: float) -> None:
        """New joint target [rad], to be reached over ``horizon`` [s] (the
        policy period) if the limits allow. Clipped into the envelope."""
        self.target = np.minimum(np.maximum(np.asarray(q_target, dtype=float), self._lo), self._hi)
        self._remaining = max(0.0, float(horizon))

    def halt(self) -> None:
        """Decelerate to rest as fast as the limits allow, then hold there."""
        if self.command is None:
            return
        stop = self.command + self.velocity * np.abs(self.velocity) / (2.0 * self._abrake)
        self.target = np.minimum(np.maximum(stop, self._lo), self._hi)
        self._remaining = 0.0

    def step(self) -> np.ndarray:
        """Advance one control period; returns the next command [rad] (copy)."""
        if self.command is None:
            raise RuntimeError("JointCommandStreamer.step() before reset(q_measured)")
        dt = self.period
        cmd, vel, acc = self.command, self.velocity, self.acceleration
        err = self.target - cmd
        dist = np.abs(err)
        horizon = max(self._remaining, dt)
        self._remaining = max(0.0, self._remaining - dt)
        speed = np.minimum(np.minimum(dist / horizon, self._vmax), np.sqrt(2.0 * self._abrake * dist))
        v_des = np.copysign(speed, err)
        if self._jmax is None:
            a = (v_des - vel) / dt
            a = np.minimum(np.maximum(a, -self._amax), self._amax)
        else:
            a = (v_des - vel) / self._tau
            a = np.minimum(np.maximum(a, -self._amax), self._amax)
            step = self._jmax * dt
            a = np.minimum(np.maximum(a, acc - step), acc + step)
        v = np.minimum(np.maximum(vel + a * dt, -self._vmax), self._vmax)
        # Never farther out than now: inside the envelope, or moving back into it
        # when the arm was measured in the margin at reset.
        new = np.minimum(np.maximum(cmd + v * dt, np.minimum(self._lo, cmd)), np.maximum(self._hi, cmd))
        v_new = (new - cmd) / dt
        self.acceleration = (v_new - vel) / dt
        self.velocity = v_new
        self.command = new
        return new.copy()
