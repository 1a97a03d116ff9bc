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

The supervisor is composed of parts, one concept each: the input gates
(:class:`~.joint_gate.JointStateGate`: joint-state intake, stamps, staleness;
:class:`~.scene_gate.SceneGate`: scene poses, their plausibility and age;
:class:`~.action_gate.ActionGate`: which policy messages are taken), the chunk queue
(:class:`~.chunk_queue.ChunkQueue` over :mod:`~actionground_ros.core.chunks`' timeline:
latency skip, seams, due steps) and the stream's clock (:class:`~.stream_clock.StreamClock`:
stalls told from clock steps, the grid of command stamps). It keeps the stream's lifecycle,
the refinement, the watchdogs and the status.

Counters: every action received is executed, rejected (with a reason),
superseded, skipped late, pending (targeted, not yet streamed) or queued (a
chunk step not yet due): :meth:`ActionCounters.balanced`.
"""

from __future__ import annotations

import collections
import operator
from typing import Optional

import numpy as np

from .action_gate import ActionGate
from .chunk_queue import ChunkQueue
from .chunks import ChunkTimeline
from .config import MODE_FEATURES
from .corrector import ActionGroundCorrector
from .joint_gate import JointStateGate
from .scene_gate import SceneGate
from .stream_clock import StreamClock
from .streaming import JointCommandStreamer
from .workspace import stream_bounds
from .supervisor_types import ActionCounters, TickOutput  # (re-exported: the supervisor's API)
from .types import (SUPERVISOR_STATUS_MESSAGES, Change, RefinedStep, StatusReport,
                    StepResult, StepStatus, SupervisorStatus)
from .watchdog import WatchdogConfig  # (re-exported: the supervisor's API)

#: Status codes with their (diagnostics level, message).
STATUS = SUPERVISOR_STATUS_MESSAGES


def _part(path: str, doc: str, settable: bool = False) -> property:
    """An attribute of the supervisor that is one of its part's (``path``: "part.attribute")."""
    part, name = path.rsplit(".", 1)
    owner = operator.attrgetter(part)

    def put(self, value) -> None:
        setattr(owner(self), name, value)

    return property(operator.attrgetter(path), put if settable else None, doc=doc)


def _shared(name: str, parts: tuple[str, ...], doc: str) -> property:
    """An attribute of the supervisor its ``parts`` hold too: set anew, on each of them."""
    own = "_" + name

    def put(self, value) -> None:
        setattr(self, own, value)
        for part in parts:
            setattr(getattr(self, part), name, value)

    return property(operator.attrgetter(own), put, doc=doc)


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
        self._watchdog = watchdog
        self._counters = ActionCounters()
        # The parts, one concept each: they judge by the same figures and count into the same
        # counters as the supervisor (both set anew through its properties).
        self._joints = JointStateGate(self.robot, watchdog, self._counters)
        self._scene = SceneGate(self.robot.reach, watchdog, self._counters)
        self._actions = ActionGate(watchdog, self._counters)
        self._clock = StreamClock(self.period, watchdog)
        # A seam blends two chunks' steps: each newer one first written in the form nearest the
        # older's (two spellings of one rotation averaged to half a turn); the reader is looked up
        # per call, a reconfiguration may replace it.
        self._chunks = ChunkQueue(self._counters, align=lambda a, ref: self.corrector.reader.align(a, ref))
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
        #: Faults that came while moving (each braked to rest rather than stopped at speed).
        self.fault_brakes = 0
        self.active = False
        self.fault: Optional[str] = None
        self.hold = False
        self.shadow = False
        self._brakes_before = 0  # workspace_brakes of the streams before this one
        self.streamer: Optional[JointCommandStreamer] = None
        self.streamer = self._new_streamer()
        self.scene_source = "none"  # of the last refinement (see scene())
        self.last_action_time: Optional[float] = None
        self._last_policy_msg: Optional[float] = None
        self.halted = True
        self.gripper_target: Optional[float] = None
        self.state_stale = False
        self.compute_us: collections.deque = collections.deque(maxlen=1000)
        self.last_phase = ""
        self.last_residual = float("nan")
        self._skipped_judgement = False
        self._action_late = False
        self._policy_silent = False
        self.publishing = False  # the last command went out: the stream to the robot is live
        self._restart_pending = False
        self.deactivating = False

    # ------------------------------------------------------------------ state
    watchdog = _shared("watchdog", ("_joints", "_scene", "_actions", "_clock"),
                       "The figures (set anew on a live change: the parts judge by the new ones from then on).")
    counters = _shared("counters", ("_joints", "_scene", "_actions", "_chunks"),
                       "Every action's fate, and the inputs rejected (the parts count into the same).")

    # What the parts keep, read (and a few set) as the supervisor's own.
    js = _part("_joints.js", "The newest accepted joint state (a ReceivedJointState; None before one).")
    object_position = _part("_scene.object_position", "The newest object position taken [m], fresh or not.", True)
    target_position = _part("_scene.target_position", "The newest target position taken [m], fresh or not.", True)
    _object_time = _part("_scene._object_time", "The object position's stamp (receive time when unstamped) [s].")
    _target_time = _part("_scene._target_time", "The target position's stamp (receive time when unstamped) [s].")
    _last_tick = _part("_clock.last_tick", "The clock's time [s] of the last tick (None before one since activation).")
    timeline = _part("_chunks.timeline", "The chunk steps not yet due, and the last one's time (a ChunkTimeline).")
    seams_carried = _part("_chunks.seams_carried", "``chunk_seam: carry``: seams whose disagreement was carried in.")
    carried_steps = _part("_chunks.carried_steps", "``chunk_seam: carry``: chunk steps a correction was added to.")
    step_time = _part("_chunks.timeline.step_time", "Timeline time [s] of the last policy step refined (None: none since a reset).",
                      True)

    @property
    def chunk(self) -> ChunkTimeline:
        """The chunk timeline (empty: no chunk step queued)."""
        return self.timeline

    @property
    def hard_lower(self) -> np.ndarray:
        return self.corrector.envelope.hard_lower

    @property
    def hard_upper(self) -> np.ndarray:
        return self.corrector.envelope.hard_upper

    def state_age(self, now: float) -> float:
        """Age [s] of the newest accepted joint state (inf when none)."""
        return self._joints.age(now)

    def fresh_state(self, now: float) -> bool:
        return self._joints.fresh(now)

    def at_rest(self) -> bool:
        return bool(np.all(self.streamer.velocity == 0.0))

    # ------------------------------------------------------------------ inputs
    def take_joint_state(self, sample, now: float, clock_follows_stamps: bool = False) -> None:
        """One joint state sample (:class:`~actionground_ros.core.types.JointStateSample`),
        received at ``now`` [s] (:meth:`JointStateGate.take`; ``clock_follows_stamps``: simulated
        time, the joint states' stamps are the robot's clock); a fault it reports stops commanding."""
        self._clock.sim = bool(clock_follows_stamps)
        why = self._joints.take(sample, now, self.corrector.envelope, self.active, clock_follows_stamps)
        if why is not None:
            self.set_fault(why)

    def take_scene(self, object_position=None, target_position=None, stamp: float = 0.0,
                   now: Optional[float] = None) -> None:
        """Object / placement target positions [m], shape (3,), base frame
        (:meth:`SceneGate.take`: aged by ``stamp``, or from ``now``; None: never ages)."""
        self._scene.take(object_position, target_position, stamp, now, self.corrector.config.action.policy_period)

    def scene(self, now: float) -> tuple[Optional[np.ndarray], Optional[np.ndarray], str]:
        """(object position, target position, source) to refine with at ``now`` [s]
        (:meth:`SceneGate.scene`)."""
        return self._scene.scene(now)

    def reject_input(self, reason: str, n: int = 1) -> None:
        """``n`` actions that could not be read (a malformed message)."""
        self._actions.reject_input(reason, n)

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
        taken = self._actions.take(actions, now, offsets, stamp, frame_ok, size=self.corrector.reader.size,
                                   policy_period=self.corrector.config.action.policy_period,
                                   accepting=self.active and not self.deactivating)
        if taken is None:
            return out
        self._last_policy_msg = now
        actions, times = taken.actions, taken.times
        if len(actions) == 1 and times[0] <= now + 1e-9:
            self._drop_chunk()  # a newer action supersedes what is left of the last chunk
            self.step_time = float(times[0])
            self._refine(actions[0], now, out)  # a single action: due now, no queue (the usual case)
            return out
        self._chunks.merge(times, actions, now, self.corrector.config.action.policy_period, self.watchdog.seam,
                           stamped=taken.stamped)
        self._run_due(now, out)
        return out

    def _drop_chunk(self, reason: Optional[str] = None) -> None:
        """What is left of the chunk, dropped (:meth:`ChunkQueue.drop`)."""
        self._chunks.drop(reason)

    def _run_due(self, now: float, out: TickOutput) -> None:
        """The chunk step due now, if any, refined (:meth:`ChunkQueue.pop_due`)."""
        action = self._chunks.pop_due(now)
        if action is not None:
            self._refine(action, now, out)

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
        result: StepResult = self.corrector.step(a_raw, self._joints.scene_state(obj, tgt, self.watchdog.table_height))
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
        bounds = self.streamer.bounds
        if bounds is not None:
            bounds.set_floor(self.watchdog.table_height, self.corrector.hang)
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
        q = self.js.sample.position[: self.robot.n_arm]
        why = self._joints.start_check(self.corrector.envelope)
        if why is not None:
            return None, why
        self._drop_chunk()
        self._discard_pending()
        self.corrector.restart_from_measured()
        first = self.streamer.reset(q)  # clamped into the hard limits (within the overshoot)
        self._clock.grid_t = now
        self.gripper_target = self._joints.gripper()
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

    def _new_streamer(self) -> JointCommandStreamer:
        """A streamer in the corrector's envelope and, with ``workspace.enabled``, its workspace:
        the commands between targets keep the tool point in the box and above the table
        (core.workspace; the targets alone were kept there, and a reversal near the table
        went below it between them)."""
        bounds = stream_bounds(self.robot, self.corrector.config.workspace, self.watchdog.table_height)
        if self.streamer is not None:
            self._brakes_before += self.streamer.bounds_brakes
        return JointCommandStreamer(self.corrector.envelope, self.period, bounds)

    @property
    def workspace_brakes(self) -> int:
        """Control periods the stream braked because going on could not have stopped with the
        tool point inside the workspace (the streamer's ``bounds_brakes``, every stream summed)."""
        return self._brakes_before + self.streamer.bounds_brakes

    def start_ready(self, now: float) -> Optional[str]:
        """None when a stream could start now (fresh, consistent, inside the limits), else why not."""
        if self.js is None or not self.fresh_state(now):
            return "no fresh joint_states (never assuming a position)"
        return self._joints.start_check(self.corrector.envelope)

    def activate(self, now: float) -> tuple[Optional[TickOutput], Optional[str]]:
        """Start commanding: (output with the first command, None) or (None, why not).

        The streamer is rebuilt from the corrector's envelope, so limits changed while
        inactive apply from here."""
        why = self._joints.activation_check(now)
        if why is not None:
            return None, why
        self.streamer = self._new_streamer()
        self.corrector.reset()
        self.fault = None
        self._joints.jump_streak = 0
        self.state_stale = False
        self._clock.restart()
        self._actions.last_stamp = None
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
        self._drop_chunk("inactive")  # (rejected for it: not superseded, no newer action replaced them)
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
        self._drop_chunk("fault")  # (rejected for it: not superseded, no newer action replaced them)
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
            self._drop_chunk("hold")  # (rejected for it: not superseded, no newer action replaced them)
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
        self._actions.last_stamp = None
        self.step_time = None
        self.halted = True
        self.last_action_time = None
        self._action_late = self._policy_silent = False
        self._joints.forget_order()
        if not self.active:
            self.fault = None
            return True, "episode reset (inactive: nothing commanded)"
        if self.fault is not None or not self.publishing:
            if self.js is not None:
                why = self._joints.overshoot(self.js.sample.position[: self.robot.n_arm], self.corrector.envelope)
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
        if gap > wd.max_command_gap and self._clock.grid_t is not None:
            # A stall: the stream goes on from its last command, one period on (a stream at rest
            # simply goes on; a moving one is re-seated below), never caught up over the stall.
            self._clock.grid_t = now - self.period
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
                out.command, out.gripper, out.stamp = self._reseat(now), self.gripper_target, self._clock.robot_time(now)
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
            out.command, out.gripper, out.stamp = self._reseat(now), self.gripper_target, self._clock.robot_time(now)
            return out
        if self._restart_pending:
            first, why = self._start_from_measured(now)
            if why is not None:
                if (self._joints.consistent(self.corrector.envelope) is not None and self.fresh_state(now)) or skip:
                    # An outlier is the newest sample, or this tick comes right after a stall (its
                    # inputs maybe not all taken): wait for the next one (the watchdogs run).
                    return out
                self.set_fault(f"restart refused: {why}")
                return out
            self._restart_pending = False
            out.command, out.gripper, out.first, out.stamp = first, self.gripper_target, True, self._clock.robot_time(now)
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
            out.command, out.gripper, out.stamp = command, self.gripper_target, self._clock.robot_time(self._clock.grid_t)
            if (self.shadow or self.deactivating) and self.at_rest():
                self.publishing = False  # at rest: the last command of this stream
                if self.deactivating:
                    self.stop()
        return out

    def _advance(self, now: float) -> Optional[np.ndarray]:
        """The stream's command for ``now``: stepped by the control periods that passed on its
        grid; None when none did (a tick that came early after a late one, on the timer's
        schedule: the last command already is the position for this time)."""
        steps = self._clock.grid_steps(now)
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
        out.command, out.gripper, out.stamp = command, self.gripper_target, self._clock.robot_time(self._clock.grid_t)
        if self.at_rest():
            self.publishing = False  # at rest: the last command of this stream
            if self.deactivating:
                self.stop()
        return out

    def _elapsed(self, now: float, monotonic: Optional[float]) -> float:
        """Time [s] since the last tick on the stream's timeline (:meth:`StreamClock.elapsed`):
        ``now``'s, unless ``now`` stepped while ``monotonic`` (or the simulator's stamps) says
        this process ticked on: then the robot's time, and every time kept on ``now``'s clock
        moves with the step (counted in ``clock_steps``)."""
        js = self.js
        gap, step = self._clock.elapsed(now, monotonic, None if js is None else float(js.sample.stamp))
        if step is not None:
            self.clock_steps += 1
            self._shift_clock(step, now)
        return gap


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

        self._joints.shift(moved)
        for name in ("last_action_time", "_last_policy_msg", "step_time"):
            setattr(self, name, moved(getattr(self, name)))
        self._actions.last_stamp = moved(self._actions.last_stamp)
        self._clock.grid_t = moved(self._clock.grid_t)
        if self.timeline and moved(self.timeline.taken) != self.timeline.taken:
            self.timeline.shift(delta)  # the queue as it was placed on the old clock

    def _reseat(self, now: float) -> np.ndarray:
        """After a stall: the motion starts again from rest at the last command (where the
        driver held the arm), toward the target it had (nothing dropped)."""
        target, halting = self.streamer.target, self.streamer.halting
        first = self.streamer.reset(self.streamer.command)
        if target is not None and not halting:
            self.streamer.set_target(target, self.corrector.config.action.policy_period)
        self.stall_restarts += 1
        self._clock.grid_t = now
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
        """End-effector pose of the arm at ``q_arm`` [rad]: (position [m] (3,), unit quaternion
        (w, x, y, z)) in the base frame (:meth:`DynamicsOracle.ee_pose`)."""
        return self.corrector.oracle.ee_pose(q_arm, finger0)

    def values(self) -> dict[str, object]:
        """Counters and figures for diagnostics (a consistent snapshot under the caller's lock)."""
        values: dict[str, object] = {"status": self.status_code(), "mode": self.corrector.config.mode,
                                     "phase": self.last_phase, "scene": self.scene_source,
                                     "residual_norm": self.last_residual,
                                     "executor_stalls": self.executor_stalls, "stall_restarts": self.stall_restarts,
                                     "clock_steps": self.clock_steps, "catch_up_steps": self.catch_up_steps,
                                     "workspace_clamped": self.workspace_clamped,
                                     "workspace_brakes": self.workspace_brakes,
                                     "position_limited": self.position_limited,
                                     "fault_brakes": self.fault_brakes,
                                     "seams_carried": self.seams_carried, "carried_steps": self.carried_steps,
                                     **self.counters.as_dict()}
        if self.compute_us:
            c = np.array(self.compute_us)
            values["compute_us_p50"], values["compute_us_p99"] = float(np.percentile(c, 50)), float(np.percentile(c, 99))
        return values
