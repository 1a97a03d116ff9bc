"""The joint-state gate of the execution supervisor: which samples are taken, and how fresh
the newest one is.

A sample is taken when its stamp and position are plausible: finite, the arm's size, not from
the future (``clock_tolerance``), newer than the one before (a repeated stamp is no news), and,
while commanding, not moving a joint faster than its velocity limit allows (``max_joint_jump``).
Stamps are ordered against the last sample taken; three samples in a row rejected for their
stamps that form a stream of their own re-base the reference (it was the bad one). Every
rejection is counted (``state_rejected``, keyed by
:data:`~actionground_ros.core.types.JOINT_STATE_REJECTION_REASONS`). Staleness is judged by
receive times: older than the hold window (``joint_state_period * joint_state_hold_periods``)
the state is not fresh.
"""

from __future__ import annotations

import math
from typing import Callable, Optional

import numpy as np

from .limits import LimitEnvelope
from .robot import RobotModel
from .supervisor_types import ActionCounters, InputGate
from .types import ReceivedJointState, SceneState
from .watchdog import WatchdogConfig


class JointStateGate(InputGate):
    """The joint states of one robot, as the supervisor takes them.

    Args:
        robot: The robot (its arm joints are checked; fingers, if any, follow them).
        watchdog, counters: The supervisor's (:class:`InputGate`; rejections in ``state_rejected``).
    """

    def __init__(self, robot: RobotModel, watchdog: WatchdogConfig, counters: ActionCounters):
        super().__init__(watchdog, counters)
        self.robot = robot
        self.js: Optional[ReceivedJointState] = None  # the newest accepted joint state
        self._js_prev: Optional[ReceivedJointState] = None  # the one before it (a stream starts only where two agree)
        self._order_ref: Optional[tuple[float, float]] = None  # (stamp, receive time) stamps are ordered against
        self._stamp_run: list = []  # consecutive samples rejected for their stamps: (stamp, receive time)
        self.jump_streak = 0  # consecutive samples rejected for a jump (5: a fault)

    def age(self, now: float) -> float:
        """Age [s] of the newest accepted joint state (inf when none)."""
        return math.inf if self.js is None else now - self.js.received

    def fresh(self, now: float) -> bool:
        """The newest accepted joint state is within the hold window at ``now``."""
        return self.age(now) <= self.watchdog.hold_window

    def forget_order(self) -> None:
        """The stamp reference goes (a sample from a clock that jumped is taken again); the
        position reference stays, so the jump check still guards the next sample."""
        self._order_ref = None
        self._stamp_run.clear()
        self.jump_streak = 0

    def shift(self, moved: Callable[[Optional[float]], Optional[float]]) -> None:
        """The receive times kept, moved by a clock step (``moved`` maps an old time to the new
        clock); stamps are the driver's, judged as they come."""
        if self.js is not None:
            self.js = self.js._replace(received=moved(self.js.received))
        if self._js_prev is not None:
            self._js_prev = self._js_prev._replace(received=moved(self._js_prev.received))
        if self._order_ref is not None:
            self._order_ref = (self._order_ref[0], moved(self._order_ref[1]))

    def take(self, sample, now: float, envelope: LimitEnvelope, active: bool,
             clock_follows_stamps: bool = False) -> Optional[str]:
        """One joint state sample (:class:`~actionground_ros.core.types.JointStateSample`),
        received at ``now`` [s]: taken as :attr:`js`, or counted in ``state_rejected``.

        Args:
            clock_follows_stamps: Simulated time taken by the same loop as the samples: a
                sample may be stamped ahead of the clock it is received on (the loop takes
                the newest /clock before a backlog); it counts as received at its stamp, at
                most one hold window ahead.

        Returns:
            Why commanding must stop (a joint beyond its hard limits by more than
            ``max_measured_overshoot``, or jumping persistently) while ``active``, else None.
        """
        wd = self.watchdog
        stamp = float(sample.stamp)
        if not (math.isfinite(stamp) and stamp >= 0.0):
            # No time at all (msg_adapters refuses these; a caller of the library may not):
            # every ordering and staleness check below assumes a stamp >= 0.
            self.counters.state_rejected["bad_timing"] += 1
            return None
        n_arm = self.robot.n_arm
        try:
            position = np.asarray(sample.position, dtype=float)
        except (TypeError, ValueError):
            position = np.empty(0)
        if position.ndim != 1 or position.size < n_arm:  # the arm joints, then the fingers if any
            self.counters.state_rejected["wrong_size"] += 1
            return None
        if not np.all(np.isfinite(position[:n_arm])):
            # A NaN joint passes every comparison below (NaN > x is false) and would reach the
            # streamer's reset: never take one.
            self.counters.state_rejected["non_finite"] += 1
            return None
        if clock_follows_stamps and 0.0 < stamp - now <= wd.clock_tolerance:
            # Simulated time: the loop's /clock (best effort, depth 1) can lag the samples on a
            # loaded machine. A sample is at least as fresh as its stamp; credited at most one
            # hold window ahead, so a skewed publisher cannot hide a stall for long.
            now = min(stamp, now + wd.hold_window)
        elif stamp - now > wd.clock_tolerance:
            # A sample from the future would become the reference every later (correct) one
            # is ordered against: never let it.
            self.counters.state_rejected["future_stamp"] += 1
            return None
        ref = self._order_ref
        if ref is not None and stamp > 0.0 and ref[0] > 0.0:
            reason = None
            if stamp == ref[0]:
                # A repeated stamp is no news: a driver re-publishing a frozen sample must go
                # stale, not look fresh because it keeps arriving.
                reason = "repeated_stamp"
            elif stamp < ref[0]:
                # Older than what is in use (queued before a simulator reset, a reordering
                # transport): the state never goes back in time.
                reason = "out_of_order"
            elif stamp - ref[0] > (now - ref[1]) + wd.joint_state_fault_timeout:
                # Stamps that advance faster than time passes (a glitch of +0.5 s) would make
                # every later sample look out of order.
                reason = "stamp_jump"
            if reason is not None:
                if reason == "repeated_stamp" or not self._stamps_agree(stamp, now):
                    self.counters.state_rejected[reason] += 1
                    return None
                # The third sample in a row rejected against the reference but consistent with
                # the two before it and with the time that passed: the reference was the bad one
                # (a sample taken late after a freeze, a glitch it kept): taken, and counted.
                self.counters.state_rejected["accepted_after_stamp_rebase"] += 1
        self._stamp_run.clear()
        q = sample.position[: self.robot.n_arm]
        # Jumps matter only while commanding; an inactive node takes the arm where it is
        # (moved by hand, or an episode reset of a simulator) and starts from there, from two
        # samples that agree (see ExecutionSupervisor._start_from_measured).
        if self.js is not None and active:
            dt = max(now - self.js.received, wd.joint_state_period)
            allowed = envelope.hard_velocity * dt + wd.max_joint_jump
            if np.any(np.abs(q - self.js.sample.position[: self.robot.n_arm]) > allowed):
                self.counters.state_rejected["jump"] += 1
                self.jump_streak += 1
                return "joint_states jump persistently (sensor fault?)" if self.jump_streak >= 5 else None
        self.jump_streak = 0
        self._js_prev, self.js = self.js, ReceivedJointState(sample, now)
        self._order_ref = (stamp, now)
        over = self.overshoot(q, envelope)
        if over is not None and active:
            self.counters.state_rejected["beyond_limits"] += 1
            return over
        return None

    def activation_check(self, now: float) -> Optional[str]:
        """Why commanding cannot start on the joint states at ``now`` (none fresh, or stamped off
        this clock by more than ``clock_tolerance``), or None."""
        if self.js is None or not self.fresh(now):
            return "no fresh joint_states (never assuming a position)"
        skew = now - float(self.js.sample.stamp)
        # An unstamped driver (stamp 0) is judged by receive times alone.
        if float(self.js.sample.stamp) != 0.0 and abs(skew) > self.watchdog.clock_tolerance:
            return (f"joint_states stamps are {skew:+.3f} s from this node's clock "
                    "(use_sim_time mismatch? the simulator publishes /clock)")
        return None

    def start_check(self, envelope: LimitEnvelope) -> Optional[str]:
        """Why a stream cannot start at the newest joint state (there is one): too far beyond the
        hard limits, or disagreeing with the one before it; None: it can."""
        return self.overshoot(self.js.sample.position[: self.robot.n_arm], envelope) or self.consistent(envelope)

    def gripper(self) -> Optional[float]:
        """The newest measured gripper coordinate [m] (there is a joint state), inside its range;
        None: no fingers measured."""
        sample = self.js.sample
        if not (sample.has_optional and self.robot.gripper_joint_names):
            return None
        # Measured fingers can read a hair beyond their range (a simulator's contact, an
        # encoder): the command stays inside it.
        lo, hi = sorted(self.robot.gripper_range)
        return min(max(float(sample.position[self.robot.n_arm]), lo), hi)

    def scene_state(self, object_position: Optional[np.ndarray], target_position: Optional[np.ndarray],
                    table_height: float) -> SceneState:
        """The newest joint state (there is one) as the corrector's input, with the scene given."""
        sample = self.js.sample
        n = self.robot.n_arm
        # Finger positions (when present) feed the dynamics; velocity and effort are used
        # for the arm joints only.
        return SceneState(q=sample.position,
                          qd=None if sample.velocity is None else sample.velocity[:n],
                          effort=None if sample.effort is None else sample.effort[:n],
                          object_position=object_position, target_position=target_position,
                          table_height=table_height, time=sample.stamp)

    def _stamps_agree(self, stamp: float, now: float) -> bool:
        """Record a sample rejected for its stamp; True when the last three such samples form a
        stream of their own (increasing stamps advancing with the receive time)."""
        run = self._stamp_run
        run.append((stamp, now))
        del run[:-3]
        if len(run) < 3:
            return False
        tol = self.watchdog.joint_state_fault_timeout
        for (s0, r0), (s1, r1) in zip(run, run[1:]):
            if not (s1 > s0 and abs((s1 - s0) - (r1 - r0)) <= tol):
                return False
        return True

    def consistent(self, envelope: LimitEnvelope) -> Optional[str]:
        """None when the newest joint state agrees with the one before it (a stream starts only
        from a position two samples agree on: one outlier is never the first command)."""
        if self.js is None or self._js_prev is None:
            return None
        (s1, t1), (s0, t0) = self.js, self._js_prev
        n = self.robot.n_arm
        dt = max(t1 - t0, self.watchdog.joint_state_period)
        allowed = envelope.hard_velocity * dt + self.watchdog.max_joint_jump
        d = np.abs(s1.position[:n] - s0.position[:n])
        if np.any(d > allowed):
            i = int(np.argmax(d - allowed))
            return (f"the newest joint_states disagree: {self.robot.arm_joint_names[i]} moved {float(d[i]):.3f} rad "
                    f"between two samples {dt * 1e3:.1f} ms apart (sensor glitch?); waiting for consistent samples")
        return None

    def overshoot(self, q: np.ndarray, envelope: LimitEnvelope) -> Optional[str]:
        """Why ``q`` is too far beyond the hard limits to command from, or None."""
        over = np.maximum(envelope.hard_lower - q, q - envelope.hard_upper)
        if np.any(over > self.watchdog.max_measured_overshoot):
            i = int(np.argmax(over))
            return (f"measured {self.robot.arm_joint_names[i]} = {float(q[i]):.4f} rad is beyond its hard limit "
                    f"[{float(envelope.hard_lower[i]):.4f}, {float(envelope.hard_upper[i]):.4f}] by {float(over[i]):.4f} rad "
                    f"(> max_measured_overshoot {self.watchdog.max_measured_overshoot}): move it back inside "
                    "(teach mode / by hand) before commanding")
        return None
