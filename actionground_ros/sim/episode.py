"""One episode: its log, the rule that ends and judges it, and the constants every runner shares.

The fast harness, the ROS runner, the bridge (its verdict) and the stand-in policy node all
take them from here; nodes import this module, never a runner.

The log's arrays are sampled once per policy step k = 0..K-1 (the policy rate, 20 Hz by
default), in the robot base frame, SI units.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np


@dataclass
class EpisodeLog:
    """One episode.

    Attributes:
        robot: Robot name ("piper", "panda").
        mode: Corrector mode, one of ``core.config.MODES`` (what each runs: ``MODE_FEATURES``).
        layout: Layout index (0-9).
        seed: Episode seed (layout jitter and policy noise).
        policy: Stand-in policy / failure-mode label (e.g. "expert", "noise0.2").
        policy_period: Time between policy steps [s].
        t: Time of each policy step [s] (sim time), shape (K,).
        raw_action: Policy actions as emitted, shape (K, 7).
        refined_action: Refined actions (what was executed), shape (K, 7).
        tcp: Measured tool-centre-point position at each step [m], shape (K, 3).
        tcp_raw_goal: ``tcp + position_scale * raw_action[:3]``: where the raw action
            asked the TCP to go [m], shape (K, 3).
        tcp_refined_goal: The same for the refined action [m], shape (K, 3).
        phase: Branch A phase per step (``core.Phase`` values), shape (K,), int.
        true_phase: The sim's true phase per step (``EpisodeStatus.phase``, the same
            instant as ``phase``), shape (K,), int; -1 where unknown.
        residual_norm: ``||r_EL||`` per step [N m], NaN where not computed, shape (K,).
        changes: The corrector's ``core.Change`` mask per step (what it did to the action), shape
            (K,), int; 0 where not recorded.
        idle: 1 where no policy step was due in that slot (a lockstep episode waiting for its
            next chunk: nothing refined), shape (K,), int; 0 where not recorded.
        overhead_us: Corrector compute time per step [us], shape (K,).
        object_position: Object position per step [m], shape (K, 3).
        target_position: Target (plate top) position [m], shape (3,).
        success: Whether the episode succeeded (the sim's verdict).
        steps: Policy steps run (K).
        completed_step: Step at which the task completed, or None.
        metrics: Success / stability / precision / efficiency and anything else, by name.
    """

    robot: str
    mode: str
    layout: int
    seed: int
    policy: str
    policy_period: float
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    raw_action: np.ndarray = field(default_factory=lambda: np.zeros((0, 7)))
    refined_action: np.ndarray = field(default_factory=lambda: np.zeros((0, 7)))
    tcp: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    tcp_raw_goal: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    tcp_refined_goal: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    phase: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    true_phase: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    residual_norm: np.ndarray = field(default_factory=lambda: np.zeros(0))
    changes: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    idle: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    overhead_us: np.ndarray = field(default_factory=lambda: np.zeros(0))
    object_position: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    target_position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    success: bool = False
    steps: int = 0
    completed_step: Optional[int] = None
    metrics: dict = field(default_factory=dict)

    @property
    def label(self) -> str:
        return f"{self.robot}/{self.mode}/T{self.layout}/seed{self.seed}/{self.policy}"


class EpisodeRecorder:
    """Appends one row per policy step and freezes into an :class:`EpisodeLog`."""

    _FIELDS = ("t", "raw_action", "refined_action", "tcp", "tcp_raw_goal", "tcp_refined_goal", "phase",
               "residual_norm", "overhead_us", "object_position")
    #: Optional per-step fields and their value when a row leaves them out.
    _OPTIONAL = {"true_phase": -1, "changes": 0, "idle": 0}

    def __init__(self, **header):
        self.header = header
        self.rows: dict[str, list] = {k: [] for k in (*self._FIELDS, *self._OPTIONAL)}

    def add(self, **row) -> None:
        missing = set(self._FIELDS) - set(row)
        if missing:
            raise ValueError(f"EpisodeRecorder.add: missing {sorted(missing)}")
        for k in self._FIELDS:
            self.rows[k].append(row[k])
        for k, default in self._OPTIONAL.items():
            self.rows[k].append(row.get(k, default))

    def finish(self, **result) -> EpisodeLog:
        arrays = {}
        for k, v in self.rows.items():
            dtype = int if k in ("phase", "true_phase", "changes", "idle") else float
            arrays[k] = np.asarray(v, dtype=dtype) if v else getattr(EpisodeLog, "__dataclass_fields__")[k].default_factory()
        return EpisodeLog(**self.header, **arrays, steps=len(self.rows["t"]), **result)


#: The expert's speed cap [action units]: 0.5 m/s at 0.05 m/unit and 20 Hz. Faster
#: Cartesian steps with a fixed tool orientation ask the Piper's wrist for more than
#: execution.max_joint_step (0.5 rad) per step near the inner workspace; the continuity
#: guard then executes them scaled down to fit (it used to hold, and the expert asked
#: again: a livelock in layouts 0, 6 and 7 at 1.0; all ten layouts now succeed at 1.0).
MAX_ACTION = 0.5

#: Steps the expert waits while the gripper closes or opens (the sim's fingers slew at 0.1 m/s).
CLOSE_STEPS = 8


#: Physics step [s] of the harness and the bridge: 1 ms (1 kHz), a whole number of steps
#: per command period of both robots (Piper 5 ms, Panda 1 ms), so that sim time (and every
#: joint_states stamp) advances by exactly one command period per cycle.
PHYSICS_DT = 0.001


#: Success must hold this long (object resting on the plate, released) to count [s].
SUCCESS_HOLD_TIME = 0.3
#: Policy steps the policy may report "done" without a success before the episode ends.
SETTLE_STEPS = 20


class EpisodeJudge:
    """When an episode ends and how it is judged: the one rule of the harness, the bridge
    (``mujoco_bridge`` publishes its verdict) and the ROS runner.

    An episode ends with success once the scene's success condition has held for
    ``hold_time``; with failure when the object drops off the table, when the policy has
    reported done for ``settle_steps`` steps without success, or after ``max_steps``.

    Attributes:
        over: The episode has ended.
        success: It ended with success.
        success_since: Time the final success began [s] (its onset), else None.
        reason: "success", "object_dropped", "policy_done", "max_steps" or "" while running.
    """

    def __init__(self, max_steps: Optional[int] = None, hold_time: float = SUCCESS_HOLD_TIME,
                 settle_steps: int = SETTLE_STEPS):
        self.max_steps, self.hold_time, self.settle_steps = max_steps, hold_time, settle_steps
        self.over = self.success = False
        self.success_since: Optional[float] = None
        self.reason = ""
        self._done_steps = 0

    def scene(self, t: float, success_now: bool, dropped: bool) -> bool:
        """Feed the scene's state at time t [s] (any rate); True once the episode is over."""
        if self.over:
            return True
        if success_now:
            if self.success_since is None:
                self.success_since = t
            if t - self.success_since >= self.hold_time - 1e-9:
                self.over, self.success, self.reason = True, True, "success"
        else:
            self.success_since = None
            if dropped:
                self.over, self.reason = True, "object_dropped"
        return self.over

    def end(self, success: bool, reason: str, success_since: Optional[float] = None) -> None:
        """End by a verdict reached elsewhere (the bridge judges the scene for the ROS runner)
        or by a limit of the runner's own (a wall-clock timeout)."""
        if not self.over:
            self.over, self.success, self.reason = True, bool(success), reason
            self.success_since = success_since if success else None

    def policy_step(self, steps_done: int, policy_done: bool) -> bool:
        """Feed the policy's progress after ``steps_done`` steps; True once the episode is over."""
        if self.over:
            return True
        self._done_steps = self._done_steps + 1 if policy_done else 0
        if self._done_steps > self.settle_steps:
            self.over, self.reason = True, "policy_done"
        elif self.max_steps is not None and steps_done >= self.max_steps:
            self.over, self.reason = True, "max_steps"
        return self.over
