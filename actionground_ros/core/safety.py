"""Motion-safety invariant of a joint command stream, checked from the outside.

One checker for every stream the system emits (the node's joint commands, the
Piper bridge's CAN frames, the MuJoCo bridge's actuator targets), used by the
tests on every stream they record and by the bridges as an optional runtime
monitor. It sees only the commands (and, for a first command, the measured
position), as a robot's own controller would, and judges them by backward
differences at the control period ``dt``, exactly as the limits are defined
(``reference/robot_limits.md``; libfranka and ros2_control measure the same way):

* every entry finite, the right size;
* position inside the envelope; a stream that starts in the margin zone between
  the envelope and the hard limits (measured there) may only move back inside:
  no joint ever farther outside than on the previous command, never past a
  hard limit;
* ``|dq| <= v_max dt``, ``|d2q| <= a_max dt^2`` (and ``|d3q| <= j_max dt^3``
  where the envelope limits jerk), the command before the first one taken as
  the first at rest (a stream starts from rest);
* first command of a stream = measured position (within ``first_tolerance``,
  after clamping the measured position into the hard limits: fault case 19).

A stream starts at construction and after :meth:`restart`. When commands carry
stamps, the derivatives are judged at the stamps: divided differences over the
actual intervals (``v = dq / h``, ``a = 2 q[t0, t1, t2]``, ``j = 6 q[t0, .., t3]``),
which for a stream on a uniform grid are the backward differences above, and which
hold exactly for any samples of a trajectory inside the limits (a late command that
carries the position for its own stamp passes; one that repeats the last grid step
does not). A gap longer than ``hold_gap`` seconds means the robot's driver held the
last command meanwhile and the arm came to rest there: the next command is judged
from that rest (a stream that resumes at its old speed is a step in acceleration);
with ``gap_periods``, a gap longer than that many periods instead starts a new
stream, whose first command must be the measured position (a receiver that cannot
tell a restart from a stall).
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from .limits import LimitEnvelope

#: Relative headroom on every derivative bound: the streamer shrinks its own
#: limits by 1e-8, so anything beyond this is a real violation, not round-off.
_REL_TOL = 1e-6


class MotionLimitChecker:
    """Checks a joint command stream against an envelope, one command at a time.

    Args:
        envelope: The limits every command must satisfy (margins applied).
        period: Control period ``dt`` [s] the commands are emitted at.
        hard_lower: Hard position limits [rad], shape (n,); default
            ``envelope.hard_lower`` when known, else the envelope itself.
        hard_upper: As ``hard_lower``, upper bound.
        first_tolerance: Allowed distance of a first command from the (clamped)
            measured position [rad] (fault case 32: 1e-6).
        hold_gap: With stamps, a gap longer than this [s] is a hold: the arm at rest at the
            last command (default: 1.5 periods).
        gap_periods: With stamps, a gap longer than this many periods starts a new stream
            instead (default: off).
        quantum: Resolution the commands are observed at [rad] (e.g. the Piper's wire unit,
            0.001 deg): each position may be off by half of it, so the difference budgets
            grow by 1, 2 and 4 quanta and positions by half of one.
    """

    def __init__(self, envelope: LimitEnvelope, period: float, hard_lower=None, hard_upper=None,
                 first_tolerance: float = 1e-6, hold_gap: Optional[float] = None,
                 gap_periods: Optional[float] = None, quantum: float = 0.0):
        if not (np.isfinite(period) and period > 0.0):
            raise ValueError(f"period must be a finite number > 0 s, got {period}")
        self.envelope = envelope
        self.period = float(period)
        self.names = tuple(envelope.joint_names)
        self._lo = np.asarray(envelope.lower, dtype=float)
        self._hi = np.asarray(envelope.upper, dtype=float)
        hl = hard_lower if hard_lower is not None else getattr(envelope, "hard_lower", None)
        hu = hard_upper if hard_upper is not None else getattr(envelope, "hard_upper", None)
        self._hard_lo = self._lo.copy() if hl is None else np.asarray(hl, dtype=float)
        self._hard_hi = self._hi.copy() if hu is None else np.asarray(hu, dtype=float)
        dt = self.period
        qu = float(quantum)
        self._pos_tol = 1e-12 + 0.5 * qu
        self._dq = np.asarray(envelope.velocity, dtype=float) * dt * (1 + _REL_TOL) + 1e-12 + qu
        self._d2q = np.asarray(envelope.acceleration, dtype=float) * dt * dt * (1 + _REL_TOL) + 1e-12 + 2 * qu
        self._d3q = (None if envelope.jerk is None
                     else np.asarray(envelope.jerk, dtype=float) * dt ** 3 * (1 + _REL_TOL) + 1e-12 + 4 * qu)
        self.first_tolerance = max(float(first_tolerance), 0.5 * qu)
        self.gap = 1.5 * dt if hold_gap is None else float(hold_gap)
        self.restart_gap = None if gap_periods is None else float(gap_periods) * dt
        self.violations: list[str] = []
        #: Largest |dq| / (v_max dt) and |d2q| / (a_max dt^2) seen: how close the stream came.
        self.peak_velocity = 0.0
        self.peak_acceleration = 0.0
        self.checked = 0
        self.streams = 0
        self.restart()

    def restart(self) -> None:
        """The next command starts a new stream (from rest, at the measured position)."""
        self._hist: list[np.ndarray] = []  # last commands, newest last (at most 3)
        self._times: list[Optional[float]] = []  # their stamps
        self._out = None  # per-joint distance outside the envelope of the last command
        self._last_stamp: Optional[float] = None
        self._alternatives: list = []  # other readings of the stream that keep the invariant

    def check(self, q, measured=None, stamp: Optional[float] = None) -> Optional[str]:
        """Check the next command ``q`` [rad], shape (n,).

        Args:
            q: The command.
            measured: The measured position when this command was emitted; used
                (and required to be close) only for the first command of a stream.
            stamp: Emission time [s]; with stamps, a gap starts a new stream.

        Returns:
            None when the command keeps the invariant, else a description of the
            first violation found (also appended to :attr:`violations`). The
            command becomes the stream's newest either way.
        """
        self.checked += 1
        # Each hypothesis is a reading of the stream so far (see below) that kept the invariant;
        # one that a later command breaks is dropped, a violation is what every one breaks.
        hypotheses = [self._state()] + self._alternatives
        passed, first_why, first_state = [], None, None
        for h in hypotheses:
            for reading in self._readings(h, stamp):
                self._set_state(h)
                n = len(self.violations)
                why = self._check(q, measured, stamp, reading)
                del self.violations[n:]
                st = self._state()
                if why is None:
                    if not any(self._same(st, o) for o in passed):
                        passed.append(st)
                elif first_why is None:
                    first_why, first_state = why, st
        if passed:
            self._set_state(passed[0])
            self._alternatives = passed[1:4]
            return None
        self._set_state(first_state)
        self._alternatives = []
        return self._fail(first_why)

    def _readings(self, state, stamp: Optional[float]) -> list:
        """The readings of the gap before a command stamped ``stamp`` after ``state``: by the
        gaps (None), or two where the sender may have taken it either way."""
        hist, last = state[0], state[3]
        if stamp is None or last is None or not hist:
            return [None]
        gap = stamp - last
        if self.restart_gap is not None and gap > self.restart_gap:
            # A gap longer than the receiver's own: the stream may go on from its last command
            # (the driver held it) or start anew (from the measured position, where nothing
            # before it is known), and which one shows only in the commands after it.
            return ["held", "restart"]
        if abs(gap - self.gap) <= 1e-6:
            # A gap of hold_gap itself (to stamp round-off): the sender may have taken it either
            # way (a stall it re-seated from, or lateness it caught up).
            return ["caught_up", "held"]
        return [None]

    def _state(self) -> tuple:
        return (list(self._hist), list(self._times), self._out, self._last_stamp, self.peak_velocity,
                self.peak_acceleration, self.streams)

    def _set_state(self, state: tuple) -> None:
        (hist, times, self._out, self._last_stamp, self.peak_velocity, self.peak_acceleration,
         self.streams) = state
        self._hist, self._times = list(hist), list(times)

    @staticmethod
    def _same(a: tuple, b: tuple) -> bool:
        """Two readings that agree on what comes next (the same last commands at the same times)."""
        return (a[1] == b[1] and a[3] == b[3] and len(a[0]) == len(b[0])
                and all(np.array_equal(x, y) for x, y in zip(a[0], b[0])))

    def _check(self, q, measured, stamp: Optional[float], reading: Optional[str]) -> Optional[str]:
        """:meth:`check` of one reading of a gap before ``q``: "caught_up", "held" or "restart"
        (None: by ``hold_gap`` and ``gap_periods``)."""
        if stamp is not None and self._last_stamp is not None:
            gap = stamp - self._last_stamp
            if reading is None:
                reading = ("restart" if self.restart_gap is not None and gap > self.restart_gap
                           else "held" if gap > self.gap else "caught_up")
            if reading == "restart":
                self.restart()
            elif reading == "held" and self._hist:
                # Held: at rest at the last command, up to a period before this one.
                self._hist = [self._hist[-1]] * 3
                self._times = [stamp - 3 * self.period, stamp - 2 * self.period, stamp - self.period]
        self._last_stamp = stamp
        try:
            q = np.asarray(q, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            return self._fail(f"command is not numeric: {q!r}")
        if q.shape != self._lo.shape:
            return self._fail(f"command has {q.size} entries, expected {self._lo.size} ({self.names})")
        if not np.all(np.isfinite(q)):
            return self._fail(f"non-finite command {q.tolist()}")
        first = not self._hist
        if first:
            self.streams += 1
        why = None
        tol = self._pos_tol
        out = np.maximum(np.maximum(self._lo - tol - q, q - self._hi - tol), 0.0)
        if np.any(q < self._hard_lo - tol) or np.any(q > self._hard_hi + tol):
            why = self._joint_text("beyond its hard limit", np.maximum(self._hard_lo - q, q - self._hard_hi))
        elif np.any(out > 0.0) and (self._out is None or np.any(out > self._out + 1e-12)):
            # Outside the envelope is allowed only as the start of a stream in the margin
            # zone, each command no farther out than the one before.
            if not (first and measured is not None):
                ref = self._out if self._out is not None else np.zeros_like(out)
                why = self._joint_text("outside the envelope and moving outward", out - ref)
        if why is None and first and measured is not None:
            m = np.asarray(measured, dtype=float).reshape(-1)
            if m.shape == q.shape and np.all(np.isfinite(m)):
                m = np.minimum(np.maximum(m, self._hard_lo), self._hard_hi)
                err = np.abs(q - m)
                if np.any(err > self.first_tolerance):
                    why = self._joint_text(f"first command not the measured position (> {self.first_tolerance:g} rad)", err)
        if why is None:
            h, ts = self._hist, self._times
            dt = self.period
            # The stream starts from rest: the commands before the first one equal it, a period apart.
            t0 = stamp if stamp is not None else 0.0
            pts = list(zip(ts, h))[-3:] if stamp is not None else [(None, x) for x in h[-3:]]
            while len(pts) < 3:
                first_t = pts[0][0] if pts else t0
                pts.insert(0, (None if first_t is None else first_t - dt, pts[0][1] if pts else q))
            pts.append((stamp, q))
            if stamp is None or any(t is None for t, _ in pts):
                hs = [dt, dt, dt]
            else:
                hs = [self._interval(pts[i + 1][0] - pts[i][0]) for i in range(3)]
            (_, p3), (_, p2), (_, p1) = pts[0], pts[1], pts[2]
            if min(hs) <= 0.0:
                why = f"stamp not after the previous command's ({min(hs):.6g} s between; command {self.checked})"
            else:
                h3, h2, h1 = hs  # the oldest interval first
                # Budgets are per control period; over an interval h the same limit allows h / dt times
                # the velocity budget, and the divided differences scale back to one period.
                d1 = (q - p1) * (dt / h1)
                v2 = (p1 - p2) * (dt / h2)
                v3 = (p2 - p3) * (dt / h3)
                d2 = (d1 - v2) * (2.0 * dt / (h1 + h2))
                d2_prev = (v2 - v3) * (2.0 * dt / (h2 + h3))
                d3 = (d2 - d2_prev) * (3.0 * dt / (h1 + h2 + h3))
                self.peak_velocity = max(self.peak_velocity, float(np.max(np.abs(d1) / self._dq)))
                self.peak_acceleration = max(self.peak_acceleration, float(np.max(np.abs(d2) / self._d2q)))
                if np.any(np.abs(d1) > self._dq):
                    why = self._joint_text("velocity over its limit [rad/s]", np.abs(d1) / dt,
                                           np.abs(d1) > self._dq)
                elif np.any(np.abs(d2) > self._d2q):
                    why = self._joint_text("acceleration over its limit [rad/s^2]", np.abs(d2) / dt ** 2,
                                           np.abs(d2) > self._d2q)
                elif self._d3q is not None and np.any(np.abs(d3) > self._d3q):
                    why = self._joint_text("jerk over its limit [rad/s^3]", np.abs(d3) / dt ** 3,
                                           np.abs(d3) > self._d3q)
        self._hist = (self._hist + [q.copy()])[-3:]
        self._times = (self._times + [stamp])[-3:]
        self._out = out
        return None if why is None else self._fail(why)

    def _interval(self, h: float) -> float:
        """A stamp interval [s]; within 1 us of a whole number of periods it is that number:
        stamps in seconds since the epoch resolve 0.24 us, and ROS stamps 1 ns, which over a
        1 ms period would read as an acceleration (a receiver judges a grid stream)."""
        k = round(h / self.period)
        return k * self.period if k >= 1 and abs(h - k * self.period) <= 1e-6 else h

    def check_stream(self, commands, measured=None, stamps=None) -> list[str]:
        """Check a whole recorded stream (rows of commands); returns the violations found in it."""
        before = len(self.violations)
        for k, q in enumerate(commands):
            self.check(q, measured if k == 0 else None, None if stamps is None else stamps[k])
        return self.violations[before:]

    @property
    def ok(self) -> bool:
        return not self.violations

    def _joint_text(self, what: str, values: np.ndarray, mask=None) -> str:
        values = np.asarray(values, dtype=float)
        idx = int(np.argmax(values if mask is None else np.where(mask, values, -np.inf)))
        return f"{self.names[idx]}: {what}: {float(values[idx]):.6g} (command {self.checked})"

    def _fail(self, why: str) -> str:
        self.violations.append(why)
        return why


class CommandMonitor:
    """Runtime monitor of the commands a robot driver receives (the bridges' ``monitor_limits``).

    A receiver cannot judge acceleration reliably (a lost or late message doubles one
    step), so it checks what a single command can break, against the robot's own limits
    (no margins): finite, inside the hard position limits, the step from the previous
    command within ``v_max`` times the stamp difference (plus ``tolerance``), and a command
    after a gap of more than ``gap`` seconds no farther than ``start_tolerance`` from the
    measured position or from the last command (which the driver held meanwhile): a
    restarted stream starts where the arm is or where it was being held, never elsewhere.

    Args:
        lower, upper: Hard position limits [rad], shape (n,).
        velocity: Velocity limits [rad/s], shape (n,).
        gap: A stamp gap longer than this starts a new stream [s].
        tolerance: Slack over the velocity budget [rad] (stamp jitter of the sender), per joint
            and in total, not per command: a step beyond ``v_max`` times its stamp gap spends
            it, budget a later step leaves unused refills it. So over any stretch of a stream
            a joint moves at most ``v_max`` times the stamp time passed plus ``tolerance``
            (per command, a burst of commands with one stamp could walk the arm anywhere).
        start_tolerance: Allowed distance of a stream's first command from the measured position [rad].
    """

    def __init__(self, lower, upper, velocity, gap: float, tolerance: float = 1e-3, start_tolerance: float = 0.05):
        self.lower = np.asarray(lower, dtype=float)
        self.upper = np.asarray(upper, dtype=float)
        self.velocity = np.asarray(velocity, dtype=float)
        self.gap = float(gap)
        self.tolerance = float(tolerance)
        self.start_tolerance = float(start_tolerance)
        self.violations = 0
        self._last: Optional[tuple[float, np.ndarray]] = None
        self._slack = np.full(self.lower.shape, self.tolerance)

    def check(self, q, stamp: float, measured=None) -> Optional[str]:
        """None if ``q`` [rad] stamped ``stamp`` [s] is acceptable, else why not (counted).
        A rejected command does not become the reference."""
        q = np.asarray(q, dtype=float).reshape(-1)
        why = None
        if q.shape != self.lower.shape or not np.all(np.isfinite(q)):
            why = "non-finite or wrong-size command"
        elif np.any(q < self.lower - 1e-9) or np.any(q > self.upper + 1e-9):
            i = int(np.argmax(np.maximum(self.lower - q, q - self.upper)))
            why = f"joint {i + 1} command {q[i]:.4f} rad outside its hard limits [{self.lower[i]:.4f}, {self.upper[i]:.4f}]"
        elif self._last is None or stamp - self._last[0] > self.gap or stamp < self._last[0]:
            slack = np.full(self.lower.shape, self.tolerance)  # a new stream
            if measured is not None:
                err = np.abs(q - np.asarray(measured, dtype=float).reshape(-1))
                held = np.abs(q - self._last[1]) if self._last is not None else err
                if np.any(err > self.start_tolerance) and np.any(held > self.start_tolerance):
                    i = int(np.argmax(np.minimum(err, held)))
                    why = (f"joint {i + 1}: a stream starts {err[i]:.4f} rad from the measured position and "
                           f"{held[i]:.4f} rad from the held command (> {self.start_tolerance})")
        else:
            budget = self.velocity * max(stamp - self._last[0], 0.0) + self._slack
            step = np.abs(q - self._last[1])
            slack = np.minimum(budget - step, self.tolerance)
            if np.any(step > budget):
                i = int(np.argmax(step - budget))
                why = (f"joint {i + 1} moves {step[i]:.4f} rad in {stamp - self._last[0]:.4f} s (velocity limit "
                       f"{self.velocity[i]:.3f} rad/s, slack {self._slack[i]:.4f} rad left)")
        if why is not None:
            self.violations += 1
            return why
        self._last = (float(stamp), q.copy())
        self._slack = slack
        return None

    def restart(self) -> None:
        self._last = None
