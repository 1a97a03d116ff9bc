"""Lockstep execution: the node's execution path in the fast harness, on one simulated timeline.

:class:`~actionground_ros.sim.harness.Harness` runs an episode through this module when its
spec carries a :class:`ChunkSchedule`. The same :class:`~actionground_ros.core.ExecutionSupervisor`
(and so the same chunk timeline, watchdogs and limit streamer) as ``actionground_node`` is driven
with an injected clock, as the node sees its inputs beside ``mujoco_bridge`` on simulated time
(``use_sim_time``: the node's clock reads the last ``/clock``, one control period behind the
inputs that the bridge publishes with the next one):

    activate at t_-1 (the arm at rest, one period before the first policy step)
    every control period k = 0, 1, ... (200 Hz Piper / 1 kHz Panda), t = t_k, clock reads t_k-1:
        supervisor.take_joint_state(sample(t), t_k-1, clock_follows_stamps=True)  # credited at t
        supervisor.take_scene(object, target, stamp=t, now=t_k-1)
        every policy period, when the schedule says so:
            observe (tcp, object, target at t), start an inference of latency L
        the chunk whose inference has ended by t (t_obs + L <= t):
            supervisor.take_actions(chunk, t_k-1, offsets=P * arange(H), stamp=t_obs)
        out = supervisor.tick(t)                        # /clock reaches t: due step, command
        sim.set_joint_command(out.command, out.gripper)
        sim.step(period)

A chunk that arrives while nothing is queued runs the step due at the clock's reading (the
period before the coming tick) for that one period, as the node on simulated time does.

With H = 1, k = 1 and no latency this is, call for call, the direct path of the harness (the
action of step j refined from the state at t_j and streamed from the tick at t_j): the same
commands (``test_lockstep`` checks it).

A chunk is stamped with its observation's time, so the supervisor skips the steps that passed
during inference exactly as the node does. Inference is asynchronous (as LeRobot's and openpi's
clients): the arm executes the older chunk while the next one is computed; one inference runs at
a time. Replanning is every ``replan_every`` policy steps, or as soon as at most ``replan_left``
steps remain queued.

What the node does and this does not: transport (DDS delivery order and delay) and the
monotonic clock (the simulated one never steps). ``test_lockstep_node`` feeds the node over DDS
the inputs an episode here recorded (:class:`Trace`) and compares the commands (bit for bit).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, NamedTuple, Optional

import numpy as np

from ..core import ActionGroundCorrector, ExecutionSupervisor, WatchdogConfig
from ..core.types import JointStateSample

#: The supervisor's clock at the episode start [s]: stamps 0 mean "unstamped" to the node.
CLOCK_START = 100.0


@dataclass(frozen=True)
class ChunkSchedule:
    """How a chunk policy is run: chunk length, replanning and inference latency.

    Attributes:
        horizon: Chunk length H [policy steps].
        replan_every: A new observation every this many policy steps (k; 0: only by
            ``replan_left``).
        replan_left: Also a new observation as soon as at most this many steps remain queued
            (m; -1: off).
        latency: Inference latency [s] from observation to chunk delivery.
        jitter: Half-width of a uniform jitter on the latency [s] (drawn per inference from the
            episode seed's own stream: paired across modes); the latency never goes below 0.
    """

    horizon: int = 1
    replan_every: int = 1
    replan_left: int = -1
    latency: float = 0.0
    jitter: float = 0.0

    def __post_init__(self):
        errors = []
        for name, lo, hi in (("horizon", 1, 1000), ("replan_every", 0, 1000), ("replan_left", -1, 1000)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not lo <= v <= hi:
                errors.append(f"{name}={v}: must be an integer in [{lo}, {hi}]")
        for name in ("latency", "jitter"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0.0 <= v <= 10.0):
                errors.append(f"{name}={v}: must be in [0, 10] s")
        if not errors and self.replan_every == 0 and self.replan_left < 0:
            errors.append("replan_every=0 and replan_left=-1: the policy would never replan")
        if errors:
            raise ValueError("ChunkSchedule: " + "; ".join(errors))

    @classmethod
    def parse(cls, spec: str) -> "ChunkSchedule":
        """From ``"H=16,k=8,m=2,latency=0.3,jitter=0.05"`` (any subset; ``single``: the defaults)."""
        names = {"H": "horizon", "k": "replan_every", "m": "replan_left", "latency": "latency", "jitter": "jitter"}
        kw: dict = {}
        for item in filter(None, (s.strip() for s in spec.split(","))):
            if item == "single":
                continue
            key, _, value = item.partition("=")
            if key.strip() not in names:
                raise ValueError(f"chunk schedule {key!r} unknown; choose from {sorted(names)}")
            name = names[key.strip()]
            try:
                kw[name] = float(value) if name in ("latency", "jitter") else int(value)
            except ValueError:
                raise ValueError(f"chunk schedule {item!r}: write {key}=<number>") from None
        return cls(**kw)

    @property
    def spec(self) -> str:
        """The canonical form :meth:`parse` reads back (``parse(s.spec) == s``): every field."""
        return (f"H={self.horizon},k={self.replan_every},m={self.replan_left},"
                f"latency={self.latency:g},jitter={self.jitter:g}")

    @property
    def label(self) -> str:
        """``H16k8m2L0.3j0.05`` (only what differs from the defaults, ``H1`` for them)."""
        out = f"H{self.horizon}"
        if self.replan_every != 1:
            out += f"k{self.replan_every}"
        if self.replan_left >= 0:
            out += f"m{self.replan_left}"
        if self.latency:
            out += f"L{self.latency:g}"
        if self.jitter:
            out += f"j{self.jitter:g}"
        return out


def node_watchdog(node_params: Optional[Mapping] = None) -> WatchdogConfig:
    """The supervisor's figures as ``actionground_node`` has them: :class:`WatchdogConfig`'s
    declared defaults (the node's parameters are generated from them), then ``node_params`` (a
    params file's node-only values, e.g. the third of ``build_from_params``; other keys ignored)."""
    return WatchdogConfig.from_params(dict(node_params or {}))


class Trace:
    """The inputs and outputs of a lockstep episode, in call order, for a replay elsewhere
    (``test_lockstep_node`` feeds them to the node over DDS).

    Attributes:
        events: ``(kind, now, payload)`` with kind ``activate`` (payload None), ``tick``
            (payload: the command [rad] (n_arm,) it produced, or None), ``joint_state``
            (:class:`~actionground_ros.core.types.JointStateSample`), ``scene`` ((object (3,), target (3,), stamp)) or
            ``actions`` ((actions (H, 7), offsets (H,), stamp)); ``now`` is the supervisor's
            clock [s].
    """

    def __init__(self):
        self.events: list[tuple[str, float, object]] = []

    def add(self, kind: str, now: float, payload=None) -> None:
        self.events.append((kind, now, payload))

    def commands(self) -> list[tuple[float, np.ndarray]]:
        """(time [s], command) of every command out (activation and ticks)."""
        return [(t, p) for kind, t, p in self.events if kind in ("tick", "activate") and p is not None]


class Inference(NamedTuple):
    """A chunk being computed: from the observation at ``stamp`` [s], delivered at ``ready`` [s]."""

    stamp: float
    ready: float
    actions: np.ndarray


class LockstepRun:
    """One episode's execution state: the supervisor, the schedule, the inference in flight.

    Args:
        corrector: The episode's corrector.
        period: Control period [s].
        watchdog: The supervisor's figures (:func:`node_watchdog`).
        schedule: The chunk schedule.
        seed: Episode seed (the latency jitter's stream).
        trace: Record the inputs and outputs here, or None.
    """

    def __init__(self, corrector: ActionGroundCorrector, period: float, watchdog: WatchdogConfig,
                 schedule: ChunkSchedule, seed: int, trace: Optional[Trace] = None):
        self.sup = ExecutionSupervisor(corrector, period, watchdog)
        self.period = period
        self.schedule = schedule
        self.policy_period = corrector.config.action.policy_period
        self._rng = np.random.default_rng([seed, 4])  # the latency jitter (after the error models' 1-3)
        self.trace = trace
        self.inflight: Optional[Inference] = None
        self.last_obs_step: Optional[int] = None
        #: Times [s] a newer chunk took over the timeline from (its first step that ran or will).
        self.seams: list[float] = []

    def figures(self, log) -> dict:
        """The chunk execution's figures of a finished episode: ``startup_time`` / ``idle_time``
        [s] (policy slots with no due step before / after the first executed one), ``seams``,
        ``seam_jerk`` / ``between_seam_jerk`` [m/s^3] (end-effector jerk within +-2 policy steps
        of a seam / elsewhere, NaN without), and the supervisor's ``skipped_late``,
        ``superseded``, ``action_timeouts``, ``seams_carried`` (``chunk_seam: carry``)."""
        from ..core import metrics as M

        dt = self.policy_period
        startup, idle = M.idle_time(log.idle, dt)
        seams = [int(round((s - CLOCK_START) / dt)) for s in self.seams]
        at, between = M.seam_jerk(log.tcp, dt, [s for s in seams if s < log.steps])
        c = self.sup.counters
        return {"startup_time": startup, "idle_time": idle, "seams": float(len(seams)), "seam_jerk": at,
                "between_seam_jerk": between, "skipped_late": float(c.skipped_late),
                "superseded": float(c.superseded), "action_timeouts": float(c.action_timeouts),
                "seams_carried": float(self.sup.seams_carried)}

    def clock(self, k: int) -> float:
        """The time of control tick ``k`` [s] (a product, not a sum: no drift over an episode)."""
        return CLOCK_START + k * self.period

    def activate(self, now: float, sample: JointStateSample, obj, tgt) -> np.ndarray:
        """Start commanding at ``now`` from ``sample`` (stamped ``now``): the first command."""
        self.take_inputs(now, sample, obj, tgt)
        out, why = self.sup.activate(now)
        if why is not None:
            raise RuntimeError(f"lockstep: the supervisor refused to activate: {why}")
        if self.trace is not None:
            self.trace.add("activate", now, np.array(out.command))
        return out.command

    def tick(self, now: float):
        """The control tick at ``now`` (the node's timer when ``/clock`` reaches it)."""
        out = self.sup.tick(now)
        if self.trace is not None:
            self.trace.add("tick", now, None if out.command is None else np.array(out.command))
        return out

    def take_inputs(self, now: float, sample: JointStateSample, obj, tgt) -> None:
        """joint_states and the poses of time ``sample.stamp``, received while the clock reads
        ``now`` (the sample is credited at its stamp, as the node does on simulated time)."""
        self.sup.take_joint_state(sample, now, clock_follows_stamps=True)
        self.sup.take_scene(obj, tgt, stamp=sample.stamp, now=now)
        if self.trace is not None:
            self.trace.add("joint_state", now, sample)
            self.trace.add("scene", now, (np.asarray(obj, float), np.asarray(tgt, float), sample.stamp))

    def wants_observation(self, step: int) -> bool:
        """At policy step ``step``: does the schedule start an inference now?"""
        if self.inflight is not None:
            return False  # one inference at a time
        if self.last_obs_step is None:
            return True
        s = self.schedule
        if s.replan_every and step - self.last_obs_step >= s.replan_every:
            return True
        return s.replan_left >= 0 and len(self.sup.timeline) <= s.replan_left

    def start_inference(self, step: int, now: float, actions: np.ndarray) -> None:
        s = self.schedule
        latency = s.latency + (s.jitter * self._rng.uniform(-1.0, 1.0) if s.jitter else 0.0)
        self.inflight = Inference(now, now + max(0.0, latency), np.asarray(actions, dtype=float))
        self.last_obs_step = step

    def deliver(self, t: float, now: float):
        """The chunk in flight, if its inference has ended by ``t`` (the coming tick): taken by the
        supervisor while its clock reads ``now``."""
        inf = self.inflight
        if inf is None or inf.ready > t + 1e-9:
            return None
        self.inflight = None
        offsets = self.policy_period * np.arange(len(inf.actions))
        before = self.sup.step_time
        out = self.sup.take_actions(inf.actions, now, offsets=offsets, stamp=inf.stamp)
        if self.trace is not None:
            self.trace.add("actions", now, (inf.actions, offsets, inf.stamp))
        start = self.sup.timeline.start
        if len(inf.actions) > 1 and before is not None and start is not None and start > before:
            self.seams.append(start)  # (the first chunk of the episode follows none: no seam)
        return out


__all__ = ["CLOCK_START", "ChunkSchedule", "Inference", "LockstepRun", "Trace", "node_watchdog"]
