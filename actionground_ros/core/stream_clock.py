"""The command stream's clock: the time between control ticks told from a step of the clock,
the grid of command stamps, and the robot's time (the simulator's, with simulated time).

A tick's ``now`` can be late (this process stalled: the robot's driver held the last command),
or ``now`` itself can step (NTP/PTP, a ``/clock`` jump) while the process ticks on: a monotonic
clock of the process (or, with simulated time, the joint states' stamps) tells the two apart
(:meth:`StreamClock.elapsed`). Commands are stamped on a grid of control periods from the
stream's start (:attr:`StreamClock.grid_t`); a late tick advances the stream by the periods that
passed on it (:meth:`StreamClock.grid_steps`).
"""

from __future__ import annotations

import math
from typing import Optional

from .watchdog import WatchdogConfig


class StreamClock:
    """The stream's time, one robot's.

    Args:
        period: Control period [s].
        watchdog: The figures (``max_command_gap``; the owner replaces it on a live change).
    """

    def __init__(self, period: float, watchdog: WatchdogConfig):
        self.period = period
        self.watchdog = watchdog
        #: Simulated time (joint states taken with ``clock_follows_stamps``): their stamps are
        #: the robot's clock, /clock its copy.
        self.sim = False
        # The stream's grid: the last command is the position for anchor + m periods [s] (kept
        # as an anchor and a count: adding the period to seconds since the epoch, resolved to
        # 0.24 us, would drift by a rounding per command).
        self._anchor: Optional[float] = None
        self._m = 0
        self.restart()

    def restart(self) -> None:
        """Forget the last tick (at activation: the first tick's elapsed time is 0)."""
        self.last_tick: Optional[float] = None
        self._last_monotonic: Optional[float] = None
        # With simulated time, the newest accepted joint-state stamp at the last tick, which
        # tells a /clock step from sim time that really passed (see elapsed).
        self._robot_stamp: Optional[float] = None
        self.offset = 0.0  # this clock minus the simulator's while /clock is stepped [s]

    def elapsed(self, now: float, monotonic: Optional[float],
                stamp: Optional[float]) -> tuple[float, Optional[float]]:
        """Time [s] since the last tick on the stream's timeline: ``now``'s, unless ``now``
        stepped (forward by more than ``max_command_gap``, or backward) while ``monotonic``
        says this process ticked on as usual: then the robot's time, and every time the
        supervisor keeps on ``now``'s clock moves with the step (the owner moves them; counted
        in ``clock_steps``).

        The robot's time is the monotonic clock's, except with simulated time (joint states
        taken with ``clock_follows_stamps``): there the simulator is the robot and its clock
        runs at its own pace (slower than real time on a loaded machine, then in a burst when
        it catches up), so the monotonic clock measures neither. The joint states' stamps do:
        sim time that jumped with them passed for the robot (the simulator held the last
        command through it: a stall, or lateness to catch up), and a step of ``/clock`` that
        they do not follow is the clock's alone, of the size by which it left them.

        Args:
            stamp: The newest accepted joint state's stamp [s] (None: none).

        Returns:
            (the time elapsed [s], the clock's step [s] to move the times kept by, or None).
        """
        gap = 0.0 if self.last_tick is None else now - self.last_tick
        mono = (None if monotonic is None or self._last_monotonic is None
                else float(monotonic) - self._last_monotonic)
        robot_then = self._robot_stamp
        robot_now = stamp if self.sim and stamp is not None and stamp > 0.0 else None
        self.last_tick = now
        self._last_monotonic = None if monotonic is None else float(monotonic)
        self._robot_stamp = robot_now
        limit = self.watchdog.max_command_gap
        if mono is None or not (gap > limit or gap < 0.0):
            return max(gap, 0.0), None
        ticked_on = 0.0 <= mono <= limit
        if robot_then is None or robot_now is None:
            if not ticked_on:
                return max(gap, 0.0), None  # this process stalled
            return mono, gap - mono
        robot = robot_now - robot_then
        if not (ticked_on or robot > 0.0 or gap < 0.0):
            return max(gap, 0.0), None  # this process stalled, and no news of the simulator's time
        if abs(gap - robot) <= limit:
            return max(gap, 0.0), None  # the simulator's clock went with it: time passed
        if self.offset != 0.0 and abs(now - robot_now) <= limit:
            # Back on the simulator's clock (a glitch undone): the step is undone exactly, and
            # the stream advances by the time that passed on it (a sample rejected after the
            # glitch may leave the newest stamp a period old).
            delta = -self.offset
        elif robot > 0.0:
            delta = gap - robot
        elif gap > 0.0:
            # No news of the simulator's time (its joint states stopped, or were rejected): the
            # monotonic time, as without one (never a step that makes an old sample look fresh).
            delta = gap - mono
        else:
            # Back, with no news (the samples after a step back are stamped ahead of the clock,
            # rejected): no time passed that the simulator showed. The monotonic time would run
            # ahead of a simulator slower than real time, and the stream's stamps with it (the
            # next command, once the step is undone, stamped before this one).
            delta = gap
        self.offset += delta
        if abs(now - robot_now) <= limit:
            self.offset = 0.0  # on the simulator's clock (again)
        return max(gap - delta, 0.0), delta

    def robot_time(self, t: float) -> float:
        """A time [s] of this node's clock on the robot's: the stamp of a command. They are one
        clock but while ``/clock`` is stepped away from the simulator's (see :meth:`elapsed`):
        a command is the position for a time of the simulator's, which it is stamped with."""
        return t - self.offset

    @property
    def grid_t(self) -> Optional[float]:
        """The stamp of the last command [s] (None before a stream)."""
        return None if self._anchor is None else self._anchor + self._m * self.period

    @grid_t.setter
    def grid_t(self, t: Optional[float]) -> None:
        self._anchor, self._m = t, 0

    def grid_steps(self, now: float) -> int:
        """Control periods the stream advances at this tick: to the grid point nearest ``now``
        (0 when the last command already is for it), at most the periods of ``max_command_gap``
        (a longer gap was a stall: re-seated). ``grid_t`` moves to that point."""
        dt = self.period
        if self.grid_t is None:
            self.grid_t = now - dt
        lag = now - self.grid_t
        if lag < -dt:
            # The clock went back with no monotonic clock to tell: go on from here, one period on.
            self.grid_t, lag = now - dt, dt
        cap = int(math.ceil(self.watchdog.max_command_gap / dt)) + 1
        steps = min(max(int(math.floor(lag / dt + 0.5)), 0), cap)
        if steps == cap:
            self.grid_t = now
        else:
            self._m += steps
        return steps
