"""WatchdogConfig: the execution supervisor's figures (timeouts, stamp and state checks, scene
plausibility, the chunk seam), each declared once with its unit and bounds."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Mapping, Optional

from .chunks import CHUNK_SEAMS, SeamRule
from .config import _Validated, param
from .errors import ConfigIssue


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
    table_height: float = param(0.0, "table top height in the base frame (not while active: moved mid-motion, the workspace floor would lift or drop the arm)", "m", ge=-5.0, le=5.0, live=False)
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
