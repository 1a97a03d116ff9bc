"""ExecutionSupervisor: from policy actions to a limit-safe joint command stream, without ROS.

Everything between the policy and the robot that is not message conversion:
chunk scheduling, stamp and state checks, the watchdogs, the counters and the
status, and the single path every joint command takes. The node
(``actionground_node``) converts messages, owns the clock and the threads, and
publishes what this returns; tests and the property run drive it directly with
an injected time ``now`` [s].

Every command comes from one :class:`~actionground_ros.core.JointCommandStreamer`
step or reset, on every path (activation, resume after a fault, reset, shadow
off, deactivation, hold): nothing else produces a command. A stream starts at
the measured position (clamped into the hard limits; a joint farther outside
than ``max_measured_overshoot`` refuses the start), moves inside the limits,
and stops either by braking to rest (deactivate, shadow on, hold, reset,
timeouts) or, on a fault, by going quiet (the robot's driver holds on its own
watchdog). Whatever is quiet restarts from the measured position, never from an
old command.

Chunks live on a timeline (:mod:`~actionground_ros.core.chunks`): a stamped chunk's
steps are placed at its observation stamp plus their offsets (an unstamped one at
its arrival), so a chunk that arrives late (inference latency) starts at the step
that is due now; the steps whose time has passed are skipped (``skipped_late``). A
newer chunk replaces what is left of the older one from its own first step on,
optionally blended at the seam (``chunk_seam``: ACT's temporal ensembling over the
overlapping steps, a cross-fade over ``chunk_seam_steps``, or ``carry``: the seam's
disagreement carried in and blended out without net displacement).

Scene poses (object, target) age by their stamps: older than ``scene_timeout``
they count as absent, and the corrector runs without Branch A (flagged
``no_scene``; status ``no_scene`` in the modes that have a Branch A), unless a
fixed setup gives static positions.

Counters: every action received is executed, rejected (with a reason),
superseded, skipped late, pending (targeted, not yet streamed) or queued (a
chunk step not yet due): :meth:`ActionCounters.balanced`.
"""

from __future__ import annotations

import collections
import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Mapping, Optional, Sequence

import numpy as np
import pinocchio as pin

from .chunks import CHUNK_SEAMS, ChunkTimeline, SeamRule, step_times
from .config import MODE_FEATURES, _Validated, param
from .corrector import ActionGroundCorrector
from .errors import ConfigIssue
from .streaming import JointCommandStreamer
from .types import (SUPERVISOR_STATUS_MESSAGES, Change, ReceivedJointState, RefinedStep, SceneState, StatusReport,
                    StepResult, StepStatus, SupervisorStatus)

#: Status codes with their (diagnostics level, message).
STATUS = SUPERVISOR_STATUS_MESSAGES


@dataclass(frozen=True)
class WatchdogConfig(_Validated):
    """The supervisor's figures, each declared once here with its unit and bounds
    (:func:`~actionground_ros.core.config.param`): the node declares its parameters of the
    same names from these fields (``nodes.parameters.watchdog_params``), and docs/parameters.md
    is generated from them. Ranges are enforced where the node declares them; :meth:`issues`
    checks the figures against each other. ``live=False``: not changed while active.
    """

    action_timeout: float = param(0.1, "no new action for this long: smooth halt, then hold", "s", ge=0.001, le=10.0, live=False)
    max_future_stamp: float = param(0.05, "stamped actions dated further ahead than this are rejected (clock skew)", "s", ge=0.0, le=10.0, live=False)
    joint_state_period: float = param(0.005, "expected joint_states period", "s", ge=0.0001, le=1.0, live=False)
    joint_state_hold_periods: int = param(3, "joint_states older than this many periods: hold (no new targets)", "", ge=1, le=1000, live=False)
    joint_state_fault_timeout: float = param(0.05, "joint_states older than this: fault (stop commanding until reset)", "s", ge=0.001, le=10.0, live=False)
    # (and a joint_states sample stamped further ahead than this, at any time, is rejected)
    clock_tolerance: float = param(1.0, "at activation, joint_states stamps this far from the node clock mean a use_sim_time mismatch", "s", ge=0.001, le=1e6, live=False)
    max_joint_jump: float = param(0.2, "a joint_states sample moving a joint more than this beyond what its velocity limit allows is rejected", "rad", ge=0.001, le=10.0, live=False)
    max_measured_overshoot: float = param(0.0087, "measured joints beyond the hard limits by more than this: fault (ros2_control's tolerance)", "rad", ge=0.0, le=1.0, live=False)
    max_chunk_horizon: float = param(2.0, "a chunk whose steps span longer than this is rejected whole (reason chunk_too_long): one message never commits the arm to more", "s", ge=0.001, le=60.0, live=False)
    policy_timeout: float = param(1.0, "no message from the policy for this long while a chunk runs: the rest of the chunk is dropped (rejected.policy_timeout), smooth halt, hold", "s", ge=0.001, le=60.0, live=False)
    max_command_gap: float = param(0.05, "a control tick this much later than the one before (this process stalled, the robot's driver held the last command) restarts the stream from rest at the last command instead of resuming at the old speed; a shorter lateness is caught up (the stream advances by the periods that passed); a clock step while the process ticks on (monotonic clock) is neither", "s", ge=0.005, le=10.0, live=False)
    table_height: float = param(0.0, "table top height in the base frame", "m", ge=-5.0, le=5.0)
    scene_timeout: float = param(0.2, "object/target poses older than this (by their stamps) count as absent: the corrector runs without Branch A (status no_scene in the modes with Branch A)", "s", ge=0.001, le=3600.0, live=False)
    scene_table_tolerance: float = param(0.02, "object/target poses lower than this below the table plane (table_height) are rejected and counted (<what>_below_table): guidance toward one would drive the tool point into the table", "m", ge=0.0, le=1.0, live=False)
    scene_reach_margin: float = param(0.1, "object/target poses farther from the base than the robot's reach plus this are rejected and counted (<what>_out_of_reach)", "m", ge=0.0, le=10.0, live=False)
    scene_max_speed: float = param(2.0, "object/target poses moving faster than this from the last one taken are rejected and counted (<what>_jump); three such in a row that agree with each other are taken (the object was moved)", "m/s", ge=0.01, le=100.0, live=False)
    static_scene: bool = param(False, "a fixed setup: use static_object_position / static_target_position whenever no fresh pose is there")
    static_object_position: tuple = param((0.0, 0.0, 0.0), "object position for static_scene, base_frame", "m")
    static_target_position: tuple = param((0.0, 0.0, 0.0), "placement target position for static_scene, base_frame", "m")
    chunk_seam: str = param("replace", "how a newer chunk takes over the older one's overlapping steps: replace, ensemble (ACT temporal ensembling), crossfade (over chunk_seam_steps) or carry (the newer chunk starts on the older one's step and slope and blends into its own without net displacement, over a length that follows their disagreement at the seam: chunk_carry_curvature, chunk_carry_steps)", live=False)
    chunk_seam_steps: int = param(3, "crossfade: the first this many overlapping steps fade from the older chunk to the newer", "", ge=1, le=100, live=False)
    # (0: plain mean, the oldest dominating as it grows)
    chunk_ensemble_decay: float = param(0.01, "ensemble: the k-th prediction of a step weighs exp(-decay k) (ACT's m)", "", ge=0.0, le=10.0, live=False)
    chunk_carry_curvature: float = param(0.02, "carry: about the largest second difference the seam blend adds to the actions (the commanded jerk it may add): a larger disagreement is blended over more steps", "action units/step^2", ge=1e-5, le=1.0, live=False)
    chunk_carry_steps: int = param(16, "carry: the longest blend (never beyond the newer chunk's last step nor the next seam, as far as the last one came; below 3 steps: replace)", "", ge=1, le=1000, live=False)

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> "WatchdogConfig":
        """Take the fields from a parameter mapping (extra keys ignored; the optional ones
        keep their defaults when absent)."""
        values = {f.name: params[f.name] for f in dataclasses.fields(cls) if f.name in params}
        for name in ("static_object_position", "static_target_position"):
            if name in values:
                values[name] = tuple(float(v) for v in values[name])
        return cls(**values)

    @property
    def seam(self) -> SeamRule:
        """The chunk seam rule of ``chunk_seam``, ``chunk_seam_steps``, ``chunk_ensemble_decay``,
        ``chunk_carry_curvature``, ``chunk_carry_steps``."""
        return SeamRule(self.chunk_seam, self.chunk_seam_steps, self.chunk_ensemble_decay,
                        self.chunk_carry_curvature, self.chunk_carry_steps)

    @property
    def hold_window(self) -> float:
        """joint_states older than this [s]: hold."""
        return self.joint_state_period * self.joint_state_hold_periods

    def issues(self, policy_period: Optional[float] = None) -> list[ConfigIssue]:
        """Every field against its declared bounds (a library caller's values; the node's come
        range-checked from ROS), then the cross-checks between the figures that passed: the
        same at configure and for a live change."""
        fields = self._issues("")
        bad = {i.parameter for i in fields}
        out = []
        if policy_period is not None and self.action_timeout < policy_period:
            out.append(ConfigIssue("action_timeout", self.action_timeout,
                                   f"must be >= action.policy_period ({policy_period} s)"))
        if self.joint_state_fault_timeout <= self.hold_window:
            out.append(ConfigIssue("joint_state_fault_timeout", self.joint_state_fault_timeout,
                                   f"must exceed joint_state_period * joint_state_hold_periods "
                                   f"(= {self.hold_window:g} s; hold comes before fault)"))
        if policy_period is not None and self.policy_timeout < policy_period:
            out.append(ConfigIssue("policy_timeout", self.policy_timeout,
                                   f"must be >= action.policy_period ({policy_period} s)"))
        if policy_period is not None and self.max_chunk_horizon < policy_period:
            out.append(ConfigIssue("max_chunk_horizon", self.max_chunk_horizon,
                                   f"must be >= action.policy_period ({policy_period} s)"))
        if self.chunk_seam not in CHUNK_SEAMS:
            out.append(ConfigIssue("chunk_seam", self.chunk_seam, f"must be one of {', '.join(CHUNK_SEAMS)}"))
        for name in ("static_object_position", "static_target_position"):
            value = getattr(self, name)
            if name in bad:
                continue
            if len(value) != 3 or not all(math.isfinite(v) and abs(v) <= 100.0 for v in value):
                out.append(ConfigIssue(name, list(value), "must be 3 finite numbers [m] (x, y, z in base_frame)"))
            elif self.static_scene and value[2] < self.table_height - self.scene_table_tolerance:
                # Guidance toward it would drive the tool point into the table.
                out.append(ConfigIssue(name, list(value), f"is below the table plane (table_height {self.table_height:g} m "
                                                          f"- scene_table_tolerance {self.scene_table_tolerance:g} m)"))
        return fields + [i for i in out if i.parameter not in bad]


class ActionCounters:
    """Every action received is executed, rejected (with a reason), superseded or skipped late.

    Reasons: ``rejected`` is keyed by :data:`~actionground_ros.core.types.REJECTION_REASONS`,
    ``state_rejected`` by :func:`~actionground_ros.core.types.state_rejection_keys`.

    ``received == executed + superseded + skipped_late + sum(rejected) + pending + queued``
    where ``pending`` is an accepted target not yet streamed, ``queued`` are chunk steps
    not yet due and ``skipped_late`` chunk steps whose time had passed (the next was due).
    """

    def __init__(self):
        self.received = 0
        self.executed = 0
        self.superseded = 0
        self.skipped_late = 0
        self.rejected: collections.Counter[str] = collections.Counter()
        self.pending = 0
        self.queued = 0
        self.state_rejected: collections.Counter[str] = collections.Counter()
        self.action_timeouts = 0

    def balanced(self) -> bool:
        return self.received == (self.executed + self.superseded + self.skipped_late
                                 + sum(self.rejected.values()) + self.pending + self.queued)

    def as_dict(self) -> dict[str, int]:
        out = {"actions_received": self.received, "actions_executed": self.executed,
               "actions_superseded": self.superseded, "actions_skipped_late": self.skipped_late,
               "actions_rejected": sum(self.rejected.values()),
               "actions_pending": self.pending + self.queued, "action_timeouts": self.action_timeouts}
        out.update({f"rejected.{k}": v for k, v in sorted(self.rejected.items())})
        out.update({f"joint_states_rejected.{k}": v for k, v in sorted(self.state_rejected.items())})
        return out


@dataclass
class TickOutput:
    """What one control tick or input produced.

    Attributes:
        command: Arm joint command [rad], shape (n_arm,), to publish now; None: publish nothing.
        gripper: Gripper coordinate target [m] to publish with it, or None (the robot's default).
        steps: A :class:`~actionground_ros.core.types.RefinedStep` (result, raw action) per
            refinement run (publish refined/debug).
        first: ``command`` starts a new stream (at the measured position, from rest).
        stamp: The time [s, the supervisor's clock] ``command`` is the position for: a point of
            the stream's own grid (multiples of the control period from the stream's start, re-
            anchored at a clock step), within half a period of the tick's ``now``. Receivers judge
            the stream at these stamps (:class:`MotionLimitChecker`); None with no command.
    """

    command: Optional[np.ndarray] = None
    gripper: Optional[float] = None
    first: bool = False
    stamp: Optional[float] = None
    steps: list = dataclasses.field(default_factory=list)


def _valid_offsets(offsets, n: int) -> bool:
    """A caller's step times [s]: n finite numbers, >= 0, strictly increasing."""
    try:
        o = np.asarray(offsets, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        return False
    return len(o) == n and bool(np.all(np.isfinite(o))) and o[0] >= 0.0 and bool(np.all(np.diff(o) > 0.0))

class ExecutionSupervisor:
    """The execution path of one robot: actions and states in, commands out.

    Not thread-safe: the caller serialises calls (the node holds one lock).

    Args:
        corrector: The configured corrector (its robot and envelope are used).
        period: Control period [s] (1 / command rate).
        watchdog: The figures.
    """

    def __init__(self, corrector: ActionGroundCorrector, period: float, watchdog: WatchdogConfig):
        self.corrector = corrector
        self.robot = corrector.robot
        self.period = float(period)
        self.watchdog = watchdog
        self.counters = ActionCounters()
        self.executor_stalls = 0
        self.stall_restarts = 0
        #: Ticks whose clock moved by more than a stall (or backward) while the monotonic clock
        #: said this process kept ticking: a clock step (NTP/PTP, a /clock jump), not a stall.
        self.clock_steps = 0
        #: Control periods the stream advanced beyond one per tick (late ticks caught up).
        self.catch_up_steps = 0
        #: Refined steps whose end-effector goal the workspace guard clamped.
        self.workspace_clamped = 0
        #: Refined steps whose joint target was clamped into the position envelope: a goal beyond
        #: what the arm reaches inside its limits (an absolute pose out of reach, a joint target
        #: past a limit), executed as far as the envelope allows.
        self.position_limited = 0
        #: ``chunk_seam: carry``: seams whose disagreement was carried in (and faded out), and the
        #: chunk steps a correction was added to.
        self.seams_carried = 0
        self.carried_steps = 0
        self.active = False
        self.fault: Optional[str] = None
        self.hold = False
        self.shadow = False
        self.streamer = JointCommandStreamer(corrector.envelope, self.period)
        self._reach = corrector.robot.reach  # [m] an upper bound, for scene plausibility
        self._reset_inputs()

    # ------------------------------------------------------------------ state
    def _reset_inputs(self) -> None:
        self.js: Optional[ReceivedJointState] = None  # the newest accepted joint state
        self._js_prev = None  # the one accepted before it (a stream starts only where two agree)
        self._order_ref = None  # (stamp, receive time) stamps are ordered against; None: no reference
        self._stamp_run: list = []  # consecutive samples rejected for their stamps: (stamp, receive time)
        self._jump_streak = 0
        self.object_position: Optional[np.ndarray] = None  # the newest received, fresh or not
        self.target_position: Optional[np.ndarray] = None
        self._object_time: Optional[float] = None  # its stamp (receive time when unstamped) [s]
        self._target_time: Optional[float] = None
        self._pose_jumps: dict = {"object": [], "target": []}  # poses rejected for a jump in a row
        self.scene_source = "none"  # of the last refinement (see scene())
        self.timeline = ChunkTimeline()  # the chunk steps not yet due, and the last one's time
        self.last_action_time: Optional[float] = None
        self._last_policy_msg: Optional[float] = None
        self._last_stamp: Optional[float] = None
        self.halted = True
        self.gripper_target: Optional[float] = None
        self.state_stale = False
        self.compute_us: collections.deque = collections.deque(maxlen=1000)
        self.last_phase = ""
        self.last_residual = float("nan")
        self._last_tick: Optional[float] = None
        self._last_monotonic: Optional[float] = None
        # Simulated time (the joint states' stamps are the robot's clock, /clock its copy): the
        # newest accepted joint-state stamp at the last tick, which tells a /clock step from sim
        # time that really passed (see _elapsed).
        self._sim_clock = False
        self._robot_stamp: Optional[float] = None
        self._clock_offset = 0.0  # this clock minus the simulator's while /clock is stepped [s]
        # The stream's grid: the last command is the position for anchor + m periods [s] (kept
        # as an anchor and a count: adding the period to seconds since the epoch, resolved to
        # 0.24 us, would drift by a rounding per command).
        self._grid_anchor: Optional[float] = None
        self._grid_m = 0
        self._skipped_judgement = False
        self._action_late = False
        self._policy_silent = False
        self.publishing = False  # the last command went out: the stream to the robot is live
        self._restart_pending = False
        self.deactivating = False
        #: Faults that came while moving (each braked to rest rather than stopped at speed).
        self.fault_brakes = 0

    @property
    def chunk(self) -> ChunkTimeline:
        """The chunk timeline (empty: no chunk step queued)."""
        return self.timeline

    @property
    def step_time(self) -> Optional[float]:
        """Timeline time [s] of the last policy step refined (None: none since a reset)."""
        return self.timeline.step_time

    @step_time.setter
    def step_time(self, t: Optional[float]) -> None:
        self.timeline.step_time = t

    @property
    def hard_lower(self) -> np.ndarray:
        return self.corrector.envelope.hard_lower

    @property
    def hard_upper(self) -> np.ndarray:
        return self.corrector.envelope.hard_upper

    def state_age(self, now: float) -> float:
        """Age [s] of the newest accepted joint state (inf when none)."""
        return math.inf if self.js is None else now - self.js.received

    def fresh_state(self, now: float) -> bool:
        return self.state_age(now) <= self.watchdog.hold_window

    def at_rest(self) -> bool:
        return bool(np.all(self.streamer.velocity == 0.0))

    # ------------------------------------------------------------------ inputs
    def take_joint_state(self, sample, now: float, clock_follows_stamps: bool = False) -> None:
        """One joint state sample (:class:`~actionground_ros.core.types.JointStateSample`),
        received at ``now`` [s].

        Args:
            clock_follows_stamps: Simulated time taken by the same loop as the samples: a
                sample may be stamped ahead of the clock it is received on (the loop takes
                the newest /clock before a backlog); it counts as received at its stamp, at
                most one hold window ahead.
        """
        wd = self.watchdog
        self._sim_clock = bool(clock_follows_stamps)
        stamp = float(sample.stamp)
        if not (math.isfinite(stamp) and stamp >= 0.0):
            # No time at all (msg_adapters refuses these; a caller of the library may not):
            # every ordering and staleness check below assumes a stamp >= 0.
            self.counters.state_rejected["bad_timing"] += 1
            return
        n_arm = self.corrector.robot.n_arm
        try:
            position = np.asarray(sample.position, dtype=float)
        except (TypeError, ValueError):
            position = np.empty(0)
        if position.ndim != 1 or position.size < n_arm:  # the arm joints, then the fingers if any
            self.counters.state_rejected["wrong_size"] += 1
            return
        if not np.all(np.isfinite(position[:n_arm])):
            # A NaN joint passes every comparison below (NaN > x is false) and would reach the
            # streamer's reset: never take one.
            self.counters.state_rejected["non_finite"] += 1
            return
        if clock_follows_stamps and 0.0 < stamp - now <= wd.clock_tolerance:
            # Simulated time: the loop's /clock (best effort, depth 1) can lag the samples on a
            # loaded machine. A sample is at least as fresh as its stamp; credited at most one
            # hold window ahead, so a skewed publisher cannot hide a stall for long.
            now = min(stamp, now + wd.hold_window)
        elif stamp - now > wd.clock_tolerance:
            # A sample from the future would become the reference every later (correct) one
            # is ordered against: never let it.
            self.counters.state_rejected["future_stamp"] += 1
            return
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
                    return
                # The third sample in a row rejected against the reference but consistent with
                # the two before it and with the time that passed: the reference was the bad one
                # (a sample taken late after a freeze, a glitch it kept): taken, and counted.
                self.counters.state_rejected["accepted_after_stamp_rebase"] += 1
        self._stamp_run.clear()
        q = sample.position[: self.robot.n_arm]
        # Jumps matter only while commanding; an inactive node takes the arm where it is
        # (moved by hand, or an episode reset of a simulator) and starts from there, from two
        # samples that agree (see _start_from_measured).
        if self.js is not None and self.active:
            dt = max(now - self.js.received, wd.joint_state_period)
            allowed = self.corrector.envelope.hard_velocity * dt + wd.max_joint_jump
            if np.any(np.abs(q - self.js.sample.position[: self.robot.n_arm]) > allowed):
                self.counters.state_rejected["jump"] += 1
                self._jump_streak += 1
                if self._jump_streak >= 5:
                    self.set_fault("joint_states jump persistently (sensor fault?)")
                return
        self._jump_streak = 0
        self._js_prev, self.js = self.js, ReceivedJointState(sample, now)
        self._order_ref = (stamp, now)
        over = self._overshoot(q)
        if over is not None and self.active:
            self.counters.state_rejected["beyond_limits"] += 1
            self.set_fault(over)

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

    def _consistent(self) -> Optional[str]:
        """None when the newest joint state agrees with the one before it (a stream starts only
        from a position two samples agree on: one outlier is never the first command)."""
        if self.js is None or self._js_prev is None:
            return None
        (s1, t1), (s0, t0) = self.js, self._js_prev
        n = self.robot.n_arm
        dt = max(t1 - t0, self.watchdog.joint_state_period)
        allowed = self.corrector.envelope.hard_velocity * dt + self.watchdog.max_joint_jump
        d = np.abs(s1.position[:n] - s0.position[:n])
        if np.any(d > allowed):
            i = int(np.argmax(d - allowed))
            return (f"the newest joint_states disagree: {self.robot.arm_joint_names[i]} moved {float(d[i]):.3f} rad "
                    f"between two samples {dt * 1e3:.1f} ms apart (sensor glitch?); waiting for consistent samples")
        return None

    def _overshoot(self, q: np.ndarray) -> Optional[str]:
        """Why ``q`` is too far beyond the hard limits to command from, or None."""
        over = np.maximum(self.hard_lower - q, q - self.hard_upper)
        if np.any(over > self.watchdog.max_measured_overshoot):
            i = int(np.argmax(over))
            return (f"measured {self.robot.arm_joint_names[i]} = {float(q[i]):.4f} rad is beyond its hard limit "
                    f"[{float(self.hard_lower[i]):.4f}, {float(self.hard_upper[i]):.4f}] by {float(over[i]):.4f} rad "
                    f"(> max_measured_overshoot {self.watchdog.max_measured_overshoot}): move it back inside "
                    "(teach mode / by hand) before commanding")
        return None

    def take_scene(self, object_position=None, target_position=None, stamp: float = 0.0,
                   now: Optional[float] = None) -> None:
        """Object / placement target positions [m], shape (3,), base frame.

        Args:
            stamp: The pose's stamp [s]; it ages from there (0: unstamped, from ``now``).
                Negative, or more than ``clock_tolerance`` ahead of ``now``: rejected,
                counted ``state_rejected[<object|target>_bad_timing|_future_stamp]``.
            now: Receive time [s]; None: never ages (tests, a fixed setup fed once).
        """
        stamp = float(stamp)
        why = None
        poses = [np.asarray(x, dtype=float) for x in (object_position, target_position) if x is not None]
        if any(x.shape != (3,) for x in poses):
            why = "wrong_size"  # a (2,) pose would make every later refinement raise
        elif any(not np.all(np.isfinite(x)) for x in poses):
            why = "non_finite"
        elif not (math.isfinite(stamp) and stamp >= 0.0):
            why = "bad_timing"
        elif stamp and now is not None and stamp - float(now) > self.watchdog.clock_tolerance:
            # A pose from the future would stay "fresh" until the clock reaches its stamp
            # (scene_timeout would never notice perception stopping): never take one.
            why = "future_stamp"
        t = stamp if stamp else (math.inf if now is None else float(now))
        for what, xyz in (("object", object_position), ("target", target_position)):
            if xyz is None:
                continue
            reason = why or self._implausible_pose(what, np.asarray(xyz, dtype=float), t)
            if reason is not None:
                self.counters.state_rejected[f"{what}_{reason}"] += 1
            elif what == "object":
                self.object_position = np.asarray(xyz, dtype=float)
                self._object_time = t
            else:
                self.target_position = np.asarray(xyz, dtype=float)
                self._target_time = t

    def _implausible_pose(self, what: str, p: np.ndarray, t: float) -> Optional[str]:
        """Why a finite pose cannot be where an object is (None: plausible): below the table
        plane (guidance toward it would drive the tool point into the table), beyond the
        robot's reach, or jumping faster than ``scene_max_speed`` from the last one taken.
        Poses rejected for a jump that agree with each other three times in a row were a real
        move (a person placed the object elsewhere): the third is taken."""
        wd = self.watchdog
        if p[2] < wd.table_height - wd.scene_table_tolerance:
            return "below_table"
        if float(np.linalg.norm(p)) > self._reach + wd.scene_reach_margin:
            return "out_of_reach"
        last, last_t = ((self.object_position, self._object_time) if what == "object"
                        else (self.target_position, self._target_time))
        if last is None:
            return None
        run = self._pose_jumps[what]
        if not self._moves_plausibly(last, last_t, p, t):
            if run and self._moves_plausibly(run[-1][0], run[-1][1], p, t):
                run.append((p, t))
            else:
                run[:] = [(p, t)]
            if len(run) < 3:
                return "jump"
            self.counters.state_rejected[f"{what}_accepted_after_jump"] += 1
        run.clear()
        return None

    def _moves_plausibly(self, p0: np.ndarray, t0: Optional[float], p1: np.ndarray, t1: float) -> bool:
        """From p0 at t0 to p1 at t1 no faster than ``scene_max_speed`` (unknown times: one
        policy period; a jump within 1 mm is measurement noise)."""
        dt = t1 - t0 if (t0 is not None and math.isfinite(t0) and math.isfinite(t1)) else 0.0
        dt = max(dt, self.corrector.config.action.policy_period)
        return float(np.linalg.norm(p1 - p0)) <= self.watchdog.scene_max_speed * dt + 1e-3

    def scene(self, now: float) -> tuple[Optional[np.ndarray], Optional[np.ndarray], str]:
        """(object position, target position, source) to refine with at ``now`` [s]: the live
        pose if fresh (``scene_timeout`` by its stamp), else the static one if configured,
        else None; source is ``live``, ``static``, ``live+static`` or ``none`` (either absent:
        Branch A needs both)."""
        wd = self.watchdog
        out, sources = [], set()
        for live, t, static in ((self.object_position, self._object_time, wd.static_object_position),
                                (self.target_position, self._target_time, wd.static_target_position)):
            # (a stamp ahead of the clock, after a simulated clock went back: not fresh)
            if live is not None and (t == math.inf or -wd.clock_tolerance <= now - t <= wd.scene_timeout):
                out.append(live)
                sources.add("live")
            elif wd.static_scene:
                out.append(np.array(static, dtype=float))
                sources.add("static")
            else:
                out.append(None)
                sources.add("none")
        source = "none" if "none" in sources else "+".join(sorted(sources))
        return out[0], out[1], source

    def reject_input(self, reason: str, n: int = 1) -> None:
        """``n`` actions that could not be read (a malformed message)."""
        self.counters.received += n
        self.counters.rejected[reason] += n

    def take_actions(self, actions: np.ndarray, now: float, offsets: Optional[np.ndarray] = None,
                     stamp: Optional[float] = None, frame_ok: bool = True) -> TickOutput:
        """A policy message: one action or a chunk, shape (H, 7).

        A chunk's steps are placed on the timeline at its stamp (the observation's time; an
        unstamped chunk at ``now``) plus their offsets. Steps whose time has passed (the next
        one is due already, or a step of an older chunk at that time was executed) are
        skipped, counted ``skipped_late``; the step due now runs at once, the rest at their
        times. Rejected whole (``stale``) only when even its last step is more than
        ``action_timeout`` old.

        Args:
            actions: The actions (already checked finite and shaped by msg_adapters).
            now: Receive time [s].
            offsets: Step times [s] after ``stamp`` (a stamped chunk's ``time_from_start``,
                >= 0, increasing; ROS's meaning: step i is due at stamp + offsets[i]); None:
                one step per ``action.policy_period``.
            stamp: The message's stamp [s] (stamped chunks), checked for order and age.
            frame_ok: The message's frame is the base frame (stamped chunks).
        """
        out = TickOutput()
        wd = self.watchdog
        period = self.corrector.config.action.policy_period
        # What msg_adapters guarantees for the nodes, checked again for a library caller: a
        # malformed call is a counted rejection, never an exception half-way (after counting)
        # nor steps with NaN times that are never due and leave the counters unbalanced.
        try:
            actions = np.asarray(actions, dtype=float)
        except (TypeError, ValueError):
            self.reject_input("wrong_type")
            return out
        n = len(actions) if actions.ndim == 2 else 1
        if actions.ndim != 2 or n < 1 or actions.shape[1] != self.corrector.reader.size:
            self.reject_input("wrong_size", max(n, 1))
            return out
        if not np.all(np.isfinite(actions)):
            self.reject_input("non_finite", n)
            return out
        if offsets is None:
            offsets = period * np.arange(n)  # valid by construction (the usual, unstamped path)
        elif not _valid_offsets(offsets, n):
            self.reject_input("bad_timing", n)
            return out
        else:
            offsets = np.asarray(offsets, dtype=float).reshape(-1)
        if stamp is not None:
            try:
                stamp = float(stamp)
            except (TypeError, ValueError):
                stamp = math.nan
            if not (math.isfinite(stamp) and stamp >= 0.0):
                self.reject_input("bad_timing", n)
                return out
        times = step_times(offsets, now, stamp)
        reason = None
        if stamp is not None:
            if not frame_ok:
                reason = "wrong_frame"
            elif self._last_stamp is not None and stamp == self._last_stamp:
                reason = "duplicate"
            elif self._last_stamp is not None and stamp < self._last_stamp:
                reason = "out_of_order"
            elif stamp - now > wd.max_future_stamp:
                reason = "future_stamp"
            elif now - float(times[-1]) > wd.action_timeout:
                # Even its last step is past: nothing of it is still worth executing.
                reason = "stale"
        if reason is None and (not self.active or self.deactivating):
            reason = "inactive"  # the whole message: no step of it may wait for a later activation
        if reason is None and offsets[-1] > wd.max_chunk_horizon + 1e-9:
            # One message must not commit the arm to minutes of motion nobody watches.
            reason = "chunk_too_long"
        if reason is not None:
            self.reject_input(reason, n)
            return out
        if stamp is not None:
            self._last_stamp = stamp
        self._last_policy_msg = now
        self.counters.received += n
        if n == 1 and times[0] <= now + 1e-9:
            self._drop_chunk()  # a newer action supersedes what is left of the last chunk
            self.step_time = float(times[0])
            self._refine(actions[0], now, out)  # a single action: due now, no queue (the usual case)
            return out
        self._merge_chunk(times, actions, now, stamped=stamp is not None)
        self._run_due(now, out)
        return out

    def _merge_chunk(self, times: np.ndarray, actions: np.ndarray, now: float, stamped: bool) -> None:
        """Place a chunk on the timeline (:meth:`ChunkTimeline.merge`) and count what it did."""
        c = self.counters
        merge = self.timeline.merge(times, actions, now, self.corrector.config.action.policy_period,
                                    self.watchdog.seam, stamped=stamped)
        c.skipped_late += merge.skipped
        c.superseded += merge.superseded  # replaced, or merged into the newer step at their time
        if merge.carried:
            self.seams_carried += 1
            self.carried_steps += merge.carried
        c.queued = len(self.timeline)

    def _drop_chunk(self, reason: Optional[str] = None) -> None:
        dropped = self.timeline.clear()
        if dropped:
            if reason is None:
                self.counters.superseded += dropped
            else:
                self.counters.rejected[reason] += dropped
            self.counters.queued = 0

    def _run_due(self, now: float, out: TickOutput) -> None:
        """The chunk step due now, if any; the due ones before it (this process was late:
        a stall) are past, skipped rather than caught up."""
        if not self.timeline:
            return  # (every tick: nothing queued is the usual case)
        due = self.timeline.pop_due(now)
        c = self.counters
        c.skipped_late += due.skipped
        c.queued = len(self.timeline)
        if due.step is not None:
            self._refine(due.step.action, now, out)

    def _refine(self, a_raw: np.ndarray, now: float, out: TickOutput) -> None:
        """One policy step: refine; retarget the stream."""
        c = self.counters
        if not self.active or self.deactivating:
            c.rejected["inactive"] += 1
            return
        if self.fault is not None:
            c.rejected["fault"] += 1
            return
        if self.hold:
            c.rejected["hold"] += 1
            return
        # Judged here too, not only by the tick: no target from a state older than the hold window.
        if self.js is None or self.state_stale or not self.fresh_state(now):
            c.rejected["stale_joint_states"] += 1
            return
        # Without (fresh) scene poses the corrector runs without Branch A (flagged no_scene).
        obj, tgt, self.scene_source = self.scene(now)
        sample, _ = self.js
        n = self.robot.n_arm
        # Finger positions (when present) feed the dynamics; velocity and effort are used
        # for the arm joints only.
        scene = SceneState(q=sample.position,
                           qd=None if sample.velocity is None else sample.velocity[:n],
                           effort=None if sample.effort is None else sample.effort[:n],
                           object_position=obj, target_position=tgt, table_height=self.watchdog.table_height, time=sample.stamp)
        result: StepResult = self.corrector.step(a_raw, scene)
        out.steps.append(RefinedStep(result, a_raw))
        if result.status != StepStatus.OK:
            c.rejected[result.status.name.lower()] += 1
            return
        d = result.diagnostics
        if d.changes & Change.WORKSPACE_CLAMPED:
            self.workspace_clamped += 1
        if d.changes & Change.POSITION_LIMIT:
            self.position_limited += 1
        self.compute_us.append(d.compute_time_us)
        self.last_phase = d.phase.name.lower()
        self.last_residual = d.residual_norm if d.residual_norm is not None else float("nan")
        self.last_action_time = now
        if self.shadow:
            # Refined and published, deliberately not executed (dry run).
            c.rejected["shadow"] += 1
            return
        self.streamer.set_target(result.joint_target, self.corrector.config.action.policy_period)
        if result.gripper_target is not None:
            self.gripper_target = result.gripper_target
        if c.pending:
            c.superseded += 1  # the previous target never reached a control tick
        c.pending = 1
        self.halted = False

    def prepare(self) -> None:
        """Compute ahead the state-only part of the next refinement (see
        :meth:`ActionGroundCorrector.prepare`) for the newest joint state."""
        if self.js is not None and self.active:
            self.corrector.prepare(self.js.sample.position)

    # ------------------------------------------------------------------ the stream
    def _start_from_measured(self, now: float) -> tuple[Optional[np.ndarray], Optional[str]]:
        """A new stream at the measured position, at rest: (first command, None) or (None, why not)."""
        wd = self.watchdog
        if not self.fresh_state(now):
            return None, (f"no fresh joint_states (newest {self.state_age(now):.3f} s old, hold window "
                          f"{wd.hold_window:g} s): never starting from an assumed position")
        sample, _ = self.js
        q = sample.position[: self.robot.n_arm]
        why = self._overshoot(q) or self._consistent()
        if why is not None:
            return None, why
        self._drop_chunk()
        self._discard_pending()
        first = self.streamer.reset(q)  # clamped into the hard limits (within the overshoot)
        self._grid_t = now
        self.gripper_target = None
        if sample.has_optional and self.robot.gripper_joint_names:
            # Measured fingers can read a hair beyond their range (a simulator's contact, an
            # encoder): the command stays inside it.
            lo, hi = sorted(self.robot.gripper_range)
            self.gripper_target = min(max(float(sample.position[self.robot.n_arm]), lo), hi)
        self.halted = True
        self.last_action_time = None
        self._action_late = self._policy_silent = False
        self.publishing = True
        return first, None

    def _discard_pending(self) -> None:
        """A target that never reached a control tick (the stream halted or restarted first)."""
        if self.counters.pending:
            self.counters.pending = 0
            self.counters.superseded += 1

    def start_ready(self, now: float) -> Optional[str]:
        """None when a stream could start now (fresh, consistent, inside the limits), else why not."""
        if self.js is None or not self.fresh_state(now):
            return "no fresh joint_states (never assuming a position)"
        return self._overshoot(self.js.sample.position[: self.robot.n_arm]) or self._consistent()

    def activate(self, now: float) -> tuple[Optional[TickOutput], Optional[str]]:
        """Start commanding: (output with the first command, None) or (None, why not).

        The streamer is rebuilt from the corrector's envelope, so limits changed while
        inactive apply from here."""
        if self.js is None or not self.fresh_state(now):
            return None, "no fresh joint_states (never assuming a position)"
        skew = now - float(self.js.sample.stamp)
        # An unstamped driver (stamp 0) is judged by receive times alone.
        if float(self.js.sample.stamp) != 0.0 and abs(skew) > self.watchdog.clock_tolerance:
            return None, (f"joint_states stamps are {skew:+.3f} s from this node's clock "
                          "(use_sim_time mismatch? the simulator publishes /clock)")
        self.streamer = JointCommandStreamer(self.corrector.envelope, self.period)
        self.corrector.reset()
        self.fault = None
        self._jump_streak = 0
        self.state_stale = False
        self._last_tick = None
        self._last_monotonic = None
        self._robot_stamp = None
        self._clock_offset = 0.0
        self._last_stamp = None
        self.step_time = None
        self.deactivating = False
        self._restart_pending = False
        if self.shadow:
            # Dry run from the start: the streamer starts (for the dry run) but nothing goes out
            # until shadow is switched off, which starts from the measured position then.
            first, why = self._start_from_measured(now)
            if why is not None:
                return None, why
            self.publishing = False
            self.active = True
            return TickOutput(), None
        first, why = self._start_from_measured(now)
        if why is not None:
            return None, why
        self.active = True
        return TickOutput(first, self.gripper_target, first=True, stamp=now), None

    def begin_deactivate(self) -> None:
        """Stop taking actions; brake to rest (streamed by the ticks), then :attr:`active` goes False."""
        self._drop_chunk()
        self.deactivating = True
        if self.publishing:  # (a faulted stream publishes only while its brake goes on to rest)
            self.streamer.halt()
        else:
            self.stop()  # nothing goes out: inactive at once

    def stop(self) -> None:
        """Inactive now (after :meth:`begin_deactivate`, or when braking timed out)."""
        self._drop_chunk()
        self.active = False
        self.deactivating = False
        self.publishing = False
        self._discard_pending()

    def set_fault(self, why: str) -> None:
        """Stop commanding until :meth:`reset`: a moving stream first brakes to rest through the
        limiter (the ticks stream the halt), a stream at rest goes quiet at once.

        Stopping at speed would leave a position-controlled arm its last command as a step
        target: the drive's own controller stops it as hard as it can. The halt needs no
        measurement (it is the command stream's own trajectory, inside the envelope), so it is
        safe for every fault, a stale or implausible joint state included."""
        braking = self.fault_braking  # (a second fault during a fault's brake is not another brake)
        self.fault = why
        self._drop_chunk()
        self._discard_pending()
        self._restart_pending = False
        if self.publishing and self.streamer.started and not self.at_rest():
            if not braking:
                self.fault_brakes += 1
            self.streamer.halt()
        else:
            self.publishing = False

    @property
    def fault_braking(self) -> bool:
        """A fault came while the stream moved and it still brakes to rest through the limiter
        (a faulted stream publishes only while it brakes; at rest it goes quiet)."""
        return self.fault is not None and self.publishing

    def set_hold(self, on: bool) -> None:
        self.hold = bool(on)
        if self.hold and self.streamer.started:
            self.streamer.halt()
            self._drop_chunk()
            self._discard_pending()

    def set_shadow(self, on: bool) -> None:
        """Shadow on: brake to rest, then stop publishing (dry run). Off: a quiet stream
        restarts from the measured position at the next tick."""
        on = bool(on)
        if on and not self.shadow and self.streamer.started:
            self.streamer.halt()
            self._drop_chunk()
            self._discard_pending()
        self.shadow = on

    def reset(self, now: float) -> tuple[bool, str]:
        """Episode reset: filters, chunk and stamp memory cleared; a moving arm brakes to
        rest and holds; a faulted one restarts from the measured position at the next tick."""
        self.corrector.reset()
        self._drop_chunk()
        self._discard_pending()
        self._last_stamp = None
        self.step_time = None
        self.halted = True
        self.last_action_time = None
        self._action_late = self._policy_silent = False
        # The stamp reference goes (a sample from a clock that jumped is taken again); the
        # position reference stays, so the jump check still guards the next sample.
        self._order_ref = None
        self._stamp_run.clear()
        self._jump_streak = 0
        if not self.active:
            self.fault = None
            return True, "episode reset (inactive: nothing commanded)"
        if self.fault is not None or not self.publishing:
            if self.js is not None:
                why = self._overshoot(self.js.sample.position[: self.robot.n_arm])
                if why is not None:
                    self.fault = why  # (a fault's brake, if any, goes on)
                    return False, f"reset refused: {why}"
        if self.fault_braking:
            # Braking after a fault: the brake goes on to rest, then the stream holds there (as
            # a reset of a moving arm); restarting from the measured position mid-brake would
            # step back by the tracking lag.
            self.fault = None
            return True, "fault cleared: halting smoothly, then holding"
        if self.fault is not None or not self.publishing:
            if not self.fresh_state(now):
                return False, (f"reset refused: no fresh joint_states (newest {self.state_age(now):.3f} s old): "
                               "commanding cannot restart from a measured position")
            had_fault, self.fault = self.fault is not None, None
            if self.shadow:
                return True, "episode reset (shadow: commanding restarts at shadow off)"
            self._restart_pending = True
            return True, ("fault cleared: " if had_fault else "episode reset: ") + \
                "commanding restarts from the measured position"
        self.streamer.halt()
        return True, "episode reset: filters cleared, halting smoothly, then holding"

    def tick(self, now: float, monotonic: Optional[float] = None) -> TickOutput:
        """One control period: due chunk steps, the watchdogs, and the next command.

        Args:
            now: The clock every stamp is judged by [s] (the node's: sim time with use_sim_time).
            monotonic: A monotonic clock of this process [s] (``time.monotonic()``), when the
                caller has one: it tells a step of ``now`` (NTP/PTP, a /clock jump) from a stall
                of this process. Without it a forward step longer than ``max_command_gap`` is
                taken for a stall (the stream restarts from rest, within the limits).
        """
        out = TickOutput()
        if not self.active:
            return out
        wd = self.watchdog
        gap = self._elapsed(now, monotonic)
        if not self.deactivating:
            self._run_due(now, out)
        # A tick much later than its period means this process stalled: the inputs that
        # queued meanwhile may not all be taken yet, so staleness is judged from the next one
        # (single-tick detection otherwise: hold <= hold window + 1 period).
        late = gap > 2.5 * self.period
        if late:
            self.executor_stalls += 1
        reseat = False
        if gap > wd.max_command_gap and self._grid_t is not None:
            # A stall: the stream goes on from its last command, one period on (a stream at rest
            # simply goes on; a moving one is re-seated below), never caught up over the stall.
            self._grid_t = now - self.period
        if gap > wd.max_command_gap and self.publishing and not self.at_rest():
            # The robot's driver has been holding the last command for a while and the arm settled
            # there: resuming at the old speed would be a step in acceleration from its rest.
            # Start again from rest at that command, toward the same target (a stream already at
            # rest simply goes on). Not from the measured position: a lagging arm still moving
            # toward the command when the stall ended would be reversed.
            reseat = True
        # At most one tick in a row goes unjudged: a loop that is always late still detects.
        skip = late and not self._skipped_judgement
        self._skipped_judgement = skip
        if self.js is not None and not skip:
            age = now - self.js.received
            if age > wd.joint_state_fault_timeout and self.fault is None:
                self.set_fault(f"joint_states stale for {age:.3f} s (> joint_state_fault_timeout)")
            stale = age > wd.hold_window
            if stale and not self.state_stale:
                self.streamer.halt()
                self._drop_chunk()
                self._discard_pending()
            self.state_stale = stale
        if self.fault is not None:
            if self.fault_braking and reseat:
                # The brake itself stalled: the driver held the last command and the arm settled
                # there, so resuming the brake at its old speed would be a step. The stream ends
                # there, at rest (its last command once more), and goes quiet.
                out.command, out.gripper, out.stamp = self._reseat(now), self.gripper_target, self._robot_time(now)
                self.publishing = False
                if self.deactivating:
                    self.stop()
                return out
            if self.fault_braking:
                return self._brake_after_fault(now, out)
            if self.deactivating:
                self.stop()
            return out
        if not self.shadow and not self.publishing and not self.deactivating:
            self._restart_pending = True  # shadow went off after a quiet spell
        if reseat and not self._restart_pending:
            out.command, out.gripper, out.stamp = self._reseat(now), self.gripper_target, self._robot_time(now)
            return out
        if self._restart_pending:
            first, why = self._start_from_measured(now)
            if why is not None:
                if (self._consistent() is not None and self.fresh_state(now)) or skip:
                    # An outlier is the newest sample, or this tick comes right after a stall (its
                    # inputs maybe not all taken): wait for the next one (the watchdogs run).
                    return out
                self.set_fault(f"restart refused: {why}")
                return out
            self._restart_pending = False
            out.command, out.gripper, out.first, out.stamp = first, self.gripper_target, True, self._robot_time(now)
            return out
        self._watch_policy(now)
        command = self._advance(now)
        if command is None:
            return out
        c = self.counters
        if c.pending:
            c.pending = 0
            c.executed += 1
        if self.publishing:
            out.command, out.gripper, out.stamp = command, self.gripper_target, self._robot_time(self._grid_t)
            if (self.shadow or self.deactivating) and self.at_rest():
                self.publishing = False  # at rest: the last command of this stream
                if self.deactivating:
                    self.stop()
        return out

    def _advance(self, now: float) -> Optional[np.ndarray]:
        """The stream's command for ``now``: stepped by the control periods that passed on its
        grid; None when none did (a tick that came early after a late one, on the timer's
        schedule: the last command already is the position for this time)."""
        steps = self._grid_steps(now)
        if steps == 0:
            return None
        for _ in range(steps):
            # A late tick costs a sample, never a limit: the stream advances by the periods that
            # passed, so its commands stay samples of one trajectory inside the envelope at the
            # times they are stamped with (one step per late tick would be a velocity dip and an
            # acceleration spike at the receiver).
            command = self.streamer.step()
        self.catch_up_steps += steps - 1
        return command

    def _brake_after_fault(self, now: float, out: TickOutput) -> TickOutput:
        """A faulted stream's halt, streamed on its grid to rest; then it goes quiet."""
        command = self._advance(now)
        if command is None:
            return out
        out.command, out.gripper, out.stamp = command, self.gripper_target, self._robot_time(self._grid_t)
        if self.at_rest():
            self.publishing = False  # at rest: the last command of this stream
            if self.deactivating:
                self.stop()
        return out

    def _elapsed(self, now: float, monotonic: Optional[float]) -> float:
        """Time [s] since the last tick on the stream's timeline: ``now``'s, unless ``now``
        stepped (forward by more than ``max_command_gap``, or backward) while ``monotonic``
        says this process ticked on as usual: then the robot's time, and every time the
        supervisor keeps on ``now``'s clock moves with the step (counted in ``clock_steps``).

        The robot's time is the monotonic clock's, except with simulated time (joint states
        taken with ``clock_follows_stamps``): there the simulator is the robot and its clock
        runs at its own pace (slower than real time on a loaded machine, then in a burst when
        it catches up), so the monotonic clock measures neither. The joint states' stamps do:
        sim time that jumped with them passed for the robot (the simulator held the last
        command through it: a stall, or lateness to catch up), and a step of ``/clock`` that
        they do not follow is the clock's alone, of the size by which it left them."""
        gap = 0.0 if self._last_tick is None else now - self._last_tick
        mono = (None if monotonic is None or self._last_monotonic is None
                else float(monotonic) - self._last_monotonic)
        robot_then = self._robot_stamp
        robot_now = (float(self.js.sample.stamp) if self._sim_clock and self.js is not None
                     and float(self.js.sample.stamp) > 0.0 else None)
        self._last_tick = now
        self._last_monotonic = None if monotonic is None else float(monotonic)
        self._robot_stamp = robot_now
        limit = self.watchdog.max_command_gap
        if mono is None or not (gap > limit or gap < 0.0):
            return max(gap, 0.0)
        ticked_on = 0.0 <= mono <= limit
        if robot_then is None or robot_now is None:
            if not ticked_on:
                return max(gap, 0.0)  # this process stalled
            self.clock_steps += 1
            self._shift_clock(gap - mono, now)
            return mono
        robot = robot_now - robot_then
        if not (ticked_on or robot > 0.0 or gap < 0.0):
            return max(gap, 0.0)  # this process stalled, and no news of the simulator's time
        if abs(gap - robot) <= limit:
            return max(gap, 0.0)  # the simulator's clock went with it: time passed
        if self._clock_offset != 0.0 and abs(now - robot_now) <= limit:
            # Back on the simulator's clock (a glitch undone): the step is undone exactly, and
            # the stream advances by the time that passed on it (a sample rejected after the
            # glitch may leave the newest stamp a period old).
            delta = -self._clock_offset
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
        self._clock_offset += delta
        if abs(now - robot_now) <= limit:
            self._clock_offset = 0.0  # on the simulator's clock (again)
        self.clock_steps += 1
        self._shift_clock(delta, now)
        return max(gap - delta, 0.0)

    def _robot_time(self, t: float) -> float:
        """A time [s] of this node's clock on the robot's: the stamp of a command. They are one
        clock but while ``/clock`` is stepped away from the simulator's (see :meth:`_elapsed`):
        a command is the position for a time of the simulator's, which it is stamped with."""
        return t - self._clock_offset

    def _shift_clock(self, delta: float, now: float) -> None:
        """The clock stepped by ``delta`` [s] before ``now``: the receive times and the timeline
        kept on the old clock move with it, so that the step is not read as stale inputs, a
        silent policy or late chunk steps. A time taken since the step (an input that came
        between the step and this tick) is on the new clock already: a time is taken for the
        old clock's when it lies nearer the old clock's now than the new one's (the step is
        longer than ``max_command_gap``; the times kept are recent). Joint-state stamps are the
        driver's, judged as they come."""
        before = now - delta

        def moved(t: Optional[float]) -> Optional[float]:
            return t if t is None or abs(t - before) >= abs(t - now) else t + delta

        if self.js is not None:
            self.js = self.js._replace(received=moved(self.js.received))
        if self._js_prev is not None:
            self._js_prev = self._js_prev._replace(received=moved(self._js_prev.received))
        if self._order_ref is not None:
            self._order_ref = (self._order_ref[0], moved(self._order_ref[1]))
        for name in ("last_action_time", "_last_policy_msg", "_last_stamp", "step_time", "_grid_t"):
            setattr(self, name, moved(getattr(self, name)))
        if self.timeline and moved(self.timeline.taken) != self.timeline.taken:
            self.timeline.shift(delta)  # the queue as it was placed on the old clock

    @property
    def _grid_t(self) -> Optional[float]:
        """The stamp of the last command [s] (None before a stream)."""
        return None if self._grid_anchor is None else self._grid_anchor + self._grid_m * self.period

    @_grid_t.setter
    def _grid_t(self, t: Optional[float]) -> None:
        self._grid_anchor, self._grid_m = t, 0

    def _grid_steps(self, now: float) -> int:
        """Control periods the stream advances at this tick: to the grid point nearest ``now``
        (0 when the last command already is for it), at most the periods of ``max_command_gap``
        (a longer gap was a stall: re-seated). ``_grid_t`` moves to that point."""
        dt = self.period
        if self._grid_t is None:
            self._grid_t = now - dt
        lag = now - self._grid_t
        if lag < -dt:
            # The clock went back with no monotonic clock to tell: go on from here, one period on.
            self._grid_t, lag = now - dt, dt
        cap = int(math.ceil(self.watchdog.max_command_gap / dt)) + 1
        steps = min(max(int(math.floor(lag / dt + 0.5)), 0), cap)
        if steps == cap:
            self._grid_t = now
        else:
            self._grid_m += steps
        return steps

    def _reseat(self, now: float) -> np.ndarray:
        """After a stall: the motion starts again from rest at the last command (where the
        driver held the arm), toward the target it had (nothing dropped)."""
        target, halting = self.streamer.target, self.streamer.halting
        first = self.streamer.reset(self.streamer.command)
        if target is not None and not halting:
            self.streamer.set_target(target, self.corrector.config.action.policy_period)
        self.stall_restarts += 1
        self._grid_t = now
        return first

    def _watch_policy(self, now: float) -> None:
        wd = self.watchdog
        if (self.timeline and self._last_policy_msg is not None
                and now - self._last_policy_msg > wd.policy_timeout):
            # A long chunk keeps the arm moving with no policy watching: stop it.
            if self._policy_silent:
                self._drop_chunk("policy_timeout")
                self._discard_pending()
                self.streamer.halt()
                self.halted = True
                self.counters.action_timeouts += 1
            self._policy_silent = True
        else:
            self._policy_silent = False
        late = (not self.halted and self.last_action_time is not None and not self.timeline
                and now - self.last_action_time > wd.action_timeout)
        if late and self._action_late:
            self.streamer.halt()
            self.halted = True
            self.counters.action_timeouts += 1
        self._action_late = late

    # ------------------------------------------------------------------ status
    def status_code(self) -> SupervisorStatus:
        if self.fault is not None:
            return SupervisorStatus.FAULT
        if not self.active:
            return SupervisorStatus.INACTIVE
        if self.hold:
            return SupervisorStatus.HOLD
        if self.shadow:
            return SupervisorStatus.SHADOW
        if self.state_stale:
            return SupervisorStatus.JOINT_STATES_STALE
        if self.last_action_time is None:
            return SupervisorStatus.WAITING_FOR_ACTION
        if self.halted:
            return SupervisorStatus.ACTION_TIMEOUT
        if self.scene_source == "none" and MODE_FEATURES[self.corrector.config.mode].branch_a:
            return SupervisorStatus.NO_SCENE
        return SupervisorStatus.OK

    def status(self) -> StatusReport:
        """(code, diagnostics level, message)."""
        code = self.status_code()
        level, message = STATUS[code]
        if code == SupervisorStatus.FAULT:
            message = f"{message}: {self.fault}"
        return StatusReport(code, level, message)

    def ee_pose(self, q_arm: np.ndarray, finger0: Optional[float] = None) -> tuple[np.ndarray, np.ndarray]:
        """End-effector pose of the arm at ``q_arm`` [rad] (n_arm,): (position [m] (3,),
        unit quaternion (w, x, y, z)) in the base frame. ``finger0``: gripper coordinate [m]
        (only a frame on a finger depends on it)."""
        q = self.robot.neutral_q()
        q[self.robot.arm_q_index] = q_arm
        if finger0 is not None:
            self.robot.gripper_opening_to_q(finger0, q)
        placement = self.corrector.oracle.fk(q)
        quat = pin.Quaternion(placement.rotation)
        return np.array(placement.translation), np.array([quat.w, quat.x, quat.y, quat.z])

    def values(self) -> dict[str, object]:
        """Counters and figures for diagnostics (a consistent snapshot under the caller's lock)."""
        values: dict[str, object] = {"status": self.status_code(), "mode": self.corrector.config.mode,
                                     "phase": self.last_phase, "scene": self.scene_source,
                                     "residual_norm": self.last_residual,
                                     "executor_stalls": self.executor_stalls, "stall_restarts": self.stall_restarts,
                                     "clock_steps": self.clock_steps, "catch_up_steps": self.catch_up_steps,
                                     "workspace_clamped": self.workspace_clamped,
                                     "position_limited": self.position_limited,
                                     "fault_brakes": self.fault_brakes,
                                     "seams_carried": self.seams_carried, "carried_steps": self.carried_steps,
                                     **self.counters.as_dict()}
        if self.compute_us:
            c = np.array(self.compute_us)
            values["compute_us_p50"], values["compute_us_p99"] = float(np.percentile(c, 50)), float(np.percentile(c, 99))
        return values
