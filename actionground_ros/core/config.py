"""Configuration of the corrector: frozen dataclasses that validate themselves.

Every parameter is declared once, here, with its type, unit, bounds and a
description; the ROS node declares its parameters from the same metadata
(:func:`parameter_table`). Validation reports every violated rule at once
(:class:`~actionground_ros.core.errors.ConfigError`), naming the parameter, the
value and the rule.

Faithful defaults follow SPEC section 3 (the paper). Where the paper is
ambiguous the choice is documented on the field and is a parameter.
"""

from __future__ import annotations

import dataclasses
import math
import types
from dataclasses import dataclass, field
from typing import Any, Iterator, Mapping, get_type_hints

from .errors import ConfigError, ConfigIssue

@dataclass(frozen=True)
class ModeFeatures:
    """What a refinement mode runs (one row of :data:`MODE_FEATURES`).

    Attributes:
        branch_a: The phase corrections, from the object and target poses: without a fresh
            scene they are skipped (``Change.NO_SCENE``) and the supervisor reports status
            ``no_scene``.
        branch_b: The Euler-Lagrange residual and the inertia-weighted capped blend.
        temporal_ema: The uniform EMA on the position components (``blend.temporal_alpha``).
        goal_smoothing: The noise-adaptive goal smoothing, always (any other mode only with
            ``smoothing.enabled``).
        place_guidance: The pull toward the place point while the object is held
            (``correction.place_guidance``).
    """

    branch_a: bool = False
    branch_b: bool = False
    temporal_ema: bool = False
    goal_smoothing: bool = False
    place_guidance: bool = False


#: Refinement modes and what each runs: the one place a mode's features are decided (the
#: corrector, the supervisor's status and the docs read it). The first four are the paper's
#: (baseline, its uniform-smoothing control, Branch A, Branch A + B); ``actionground_adaptive``
#: is ours (issue 10 item 9): actionground_el on a noise-adaptive smoothing of the policy's goal
#: (core.smoothing, config group ``smoothing``), with place guidance.
MODE_FEATURES: Mapping[str, ModeFeatures] = types.MappingProxyType({
    "baseline": ModeFeatures(),
    "temporal": ModeFeatures(temporal_ema=True),
    "actionground": ModeFeatures(branch_a=True),
    "actionground_el": ModeFeatures(branch_a=True, branch_b=True),
    "actionground_adaptive": ModeFeatures(branch_a=True, branch_b=True, goal_smoothing=True, place_guidance=True),
})
MODES = tuple(MODE_FEATURES)


def modes_with(feature: str) -> tuple[str, ...]:
    """The modes that run ``feature`` (a :class:`ModeFeatures` field), in :data:`MODES` order."""
    return tuple(m for m, f in MODE_FEATURES.items() if getattr(f, feature))
WEIGHTINGS = ("inertia", "lambda", "constant")
LIFT_REFERENCES = ("table", "object_rest", "grasp")
VETO_GRIPPER = ("open", "zero")
ARMATURES = ("none", "menagerie", "robosuite")  # = robot.ARMATURE_SOURCES (robot.py imports no config)
ACTION_INTERFACES = ("ee_delta_normalized", "ee_delta", "ee_absolute", "joint_absolute", "joint_velocity")  # = interfaces.ACTION_INTERFACES
ROTATION_FORMATS = ("rotvec", "rpy", "quaternion")  # = interfaces.ROTATION_FORMATS
ORIENTATION_REFERENCES = ("measured", "goal")


def param(
    default: Any,
    description: str,
    unit: str = "",
    ge: float | None = None,
    le: float | None = None,
    gt: float | None = None,
    lt: float | None = None,
    choices: tuple | None = None,
    length: int | None = None,
    live: bool = True,
) -> Any:
    """Declare a config field with its documentation and bounds.

    ``live=False``: a safety figure a node does not change while it is active (it applies at
    the next activation)."""
    meta = dict(description=description, unit=unit, ge=ge, le=le, gt=gt, lt=lt,
                choices=choices, length=length, live=live)
    if isinstance(default, (list, tuple)):
        return field(default_factory=lambda d=tuple(default): d, metadata=meta)
    return field(default=default, metadata=meta)


class _Validated:
    """Mixin: field-level checks from metadata plus cross-field ``_rules``."""

    def _issues(self, prefix: str) -> list[ConfigIssue]:
        issues: list[ConfigIssue] = []
        hints = get_type_hints(type(self))
        for f in dataclasses.fields(self):
            name = f"{prefix}{f.name}"
            value = getattr(self, f.name)
            if isinstance(value, _Validated):
                issues.extend(value._issues(name + "."))
                continue
            issues.extend(_check_field(name, value, hints[f.name], f.metadata))
        issues.extend(self._rules(prefix))
        return issues

    def _rules(self, prefix: str) -> list[ConfigIssue]:
        return []

    def validate(self) -> None:
        """Raise :class:`ConfigError` listing every problem, or return None."""
        issues = self._issues("")
        if issues:
            raise ConfigError(issues, where=type(self).__name__)



def _finite(v) -> bool:
    """A finite number that is also a double: ``math.isfinite`` raises OverflowError on an int
    beyond the doubles (10**400 in a params file)."""
    try:
        return math.isfinite(v)
    except OverflowError:
        return False

def _check_field(name: str, value: Any, hint: Any, meta: Mapping) -> list[ConfigIssue]:
    hint_s = str(hint)
    out: list[ConfigIssue] = []
    if hint is bool or hint_s == "bool":
        if not isinstance(value, bool):
            out.append(ConfigIssue(name, value, "must be true or false"))
        return out
    if hint is str or hint_s == "str":
        if not isinstance(value, str):
            out.append(ConfigIssue(name, value, "must be a string"))
        elif meta.get("choices") and value not in meta["choices"]:
            out.append(ConfigIssue(name, value, f"must be one of {list(meta['choices'])}"))
        return out
    if "tuple" in hint_s:
        if not isinstance(value, (tuple, list)) or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value
        ):
            out.append(ConfigIssue(name, value, "must be a list of numbers"))
            return out
        if meta.get("length") is not None and len(value) != meta["length"]:
            out.append(ConfigIssue(name, value, f"must have exactly {meta['length']} numbers"))
        if not all(_finite(v) for v in value):
            out.append(ConfigIssue(name, value, "must be finite numbers"))
        return out
    # Scalars (float / int).
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        out.append(ConfigIssue(name, value, "must be a number"))
        return out
    if (hint is int or hint_s == "int") and not isinstance(value, int):
        out.append(ConfigIssue(name, value, "must be an integer"))
    if not _finite(value):
        out.append(ConfigIssue(name, value, "must be finite (and within the range of a double)"))
        return out
    unit = f" {meta['unit']}" if meta.get("unit") else ""
    for key, ok, word in (
        ("ge", lambda v, b: v >= b, ">="),
        ("gt", lambda v, b: v > b, ">"),
        ("le", lambda v, b: v <= b, "<="),
        ("lt", lambda v, b: v < b, "<"),
    ):
        bound = meta.get(key)
        if bound is not None and not ok(value, bound):
            out.append(ConfigIssue(name, value, f"must be {word} {bound}{unit}"))
    return out


@dataclass(frozen=True)
class ActionConfig(_Validated):
    """How the policy's 7-D action ``[dx, dy, dz, droll, dpitch, dyaw, g]`` is read.

    Defaults are the LIBERO / OpenVLA convention the paper used: position and
    rotation components in [-1, 1] scaled by the operational-space controller
    to 0.05 m and 0.5 rad per step, gripper -1 open / +1 closed.
    """

    # (lower bounds well above 0: a subnormal scale made 1/scale infinite in the phase guidance)
    position_scale: float = param(0.05, "metres of end-effector motion per policy unit of dx, dy, dz", "m/unit", ge=1e-6, le=1.0)
    rotation_scale: float = param(0.5, "radians of end-effector rotation per policy unit of droll, dpitch, dyaw", "rad/unit", ge=1e-6, le=math.pi)
    gripper_open: float = param(-1.0, "policy gripper value meaning fully open", "unit")
    gripper_closed: float = param(1.0, "policy gripper value meaning fully closed", "unit")
    policy_period: float = param(0.05, "time between policy actions (dt of the implied acceleration)", "s", gt=1e-4, le=2.0)
    max_abs_action: float = param(10.0, "actions with any component beyond this magnitude are rejected as corrupt (interface ee_delta_normalized; the gripper value of every interface)", "unit", gt=0.0)
    interface: str = param("ee_delta_normalized", "the policy's action space (docs/method.md, 'Action interfaces'): 'ee_delta_normalized' [dx, dy, dz, droll, dpitch, dyaw] in policy units scaled by position_scale / rotation_scale (LIBERO, OpenVLA); 'ee_delta' the same in m and rad (LeRobot's Piper delta schema); 'ee_absolute' the target pose in the base frame, [x, y, z] m then the rotation in rotation_format; 'joint_absolute' the arm joint targets [rad] in the model's joint order (ACT, pi0 ALOHA-style, LeRobot's Piper joint schema); 'joint_velocity' arm joint velocities [rad/s] (DROID); each followed by the gripper value (gripper_open / gripper_closed)", choices=ACTION_INTERFACES, live=False)
    rotation_format: str = param("rotvec", "interface ee_absolute: the rotation's layout, 'rotvec' (rotation vector [rad], 3 values), 'rpy' (roll, pitch, yaw [rad], fixed axes x-y-z, 3 values) or 'quaternion' ([x, y, z, w], 4 values)", choices=ROTATION_FORMATS, live=False)

    def _rules(self, prefix: str) -> list[ConfigIssue]:
        if self.gripper_open == self.gripper_closed:
            return [ConfigIssue(prefix + "gripper_closed", self.gripper_closed,
                                "must differ from gripper_open")]
        return []


@dataclass(frozen=True)
class PhaseConfig(_Validated):
    """Branch A phase detector (paper Eq. phase-detect)."""

    grasp_radius: float = param(0.06, "horizontal end-effector-to-object distance below which the phase is grasp (delta_grasp)", "m", gt=0.0, le=1.0)
    place_radius: float = param(0.06, "horizontal end-effector-to-target distance below which a lifted object is in the place phase", "m", gt=0.0, le=1.0)
    lift_height: float = param(0.01, "object height above the lift reference at which it counts as lifted (z_lift offset)", "m", gt=0.0, le=0.5)
    lift_reference: str = param("table", "'table': z_lift = table top + lift_height (paper, literal); 'object_rest': object's resting height at reset + lift_height (variant for elevated objects, paper T4/T9); 'grasp': from what the robot measures: lifted only while the gripper holds the object (commanded closed and its measured opening stopped short of closed, see grip_margin / grip_stall; without a measured opening: commanded closed) and the object has risen lift_height above its height when the gripper was commanded closed; near the target it stays lifted below that height until the hold ends; not held, an object within place_radius of the target, or the end effector within it after a place, is place (release and retreat)", choices=LIFT_REFERENCES)
    grip_margin: float = param(0.002, "with lift_reference 'grasp': the measured finger opening counts as stopped on an object when it is at least this far from both the fully closed and the fully open position", "m", gt=0.0, le=0.05)
    grip_stall: float = param(0.001, "with lift_reference 'grasp': a hold begins when the measured opening moved less than this since the previous policy step (the fingers stopped on the object); it then lasts while the command stays closed and the fingers have not closed to within grip_margin of fully closed", "m", gt=0.0, le=0.05)
    phase_memory: bool = param(False, "variant: phases only advance approach->grasp->transport->place; they go back only when the object drops below z_lift")
    hysteresis: float = param(0.0, "variant: distance margin a phase must be exceeded by before the detector leaves it (0 = paper, memoryless)", "m", ge=0.0, le=0.1)


@dataclass(frozen=True)
class CorrectionConfig(_Validated):
    """Branch A phase corrections (paper section III-B)."""

    approach_veto: str = param("open", "approach-phase premature-grasp veto: 'open' sets g to action.gripper_open (our reading of the paper's g <- 0, which is 'open' for a [0, 1] gripper), 'zero' sets g = 0 literally", choices=VETO_GRIPPER)
    grasp_beta: float = param(0.5, "grasp guidance bias beta toward the grasp waypoint p*", ge=0.0, le=1.0)
    grasp_waypoint_offset: tuple = param((0.0, 0.0, 0.0), "grasp waypoint p* relative to the object position, base frame", "m", length=3)
    lift_bias: float = param(0.02, "transport vertical lift bias dz+ (converted to policy units by action.position_scale)", "m", ge=0.0, le=0.2)
    transport_alpha: float = param(0.92, "transport-only EMA factor alpha on the position components", ge=0.0, lt=1.0)
    place_d_thresh: float = param(0.06, "place deceleration ramp distance d_thresh; the paper gives none, 6 cm matches the phase radius", "m", gt=0.0, le=1.0)
    place_guidance: float = param(0.8, "mode actionground_adaptive only: while the object is held (phase transport or place) within place_guidance_radius of the target, the horizontal action is pulled this far toward the place point (target + grasp_waypoint_offset; faded in over the outer half of the radius), after the capped blend (not capped: the bias it corrects is larger than 5 % of a step)", ge=0.0, le=1.0)
    place_guidance_step: float = param(0.2, "mode actionground_adaptive only: the largest horizontal step the place guidance asks for once the policy itself has stopped (else the policy's own step size)", "unit", gt=0.0, le=10.0)
    place_guidance_radius: float = param(0.10, "mode actionground_adaptive only: horizontal end-effector-to-target distance within which place_guidance acts (beyond phase.place_radius, so a policy aiming beside the plate is still seen)", "m", gt=0.0, le=1.0)


@dataclass(frozen=True)
class BlendConfig(_Validated):
    """Branch B and the capped blend (paper Eqs. el-residual to blend)."""

    cap: float = param(0.05, "capped-blend factor c in a = (1 - c) a_raw + c a_phys", ge=0.0, le=1.0)
    gripper_override: float = param(1.5, "if |g_raw| exceeds this (policy units) the raw gripper passes unchanged; never fires for a gripper in [-1, 1]", "unit", ge=0.0)
    weighting: str = param("inertia", "Branch B weights: 'inertia' softmax(1/diag M) over the first 7 coordinates (paper), 'lambda' softmax(1/diag Lambda) on the 6 Cartesian channels (variant), 'constant' w = 1/7 (control)", choices=WEIGHTINGS)
    lambda_gripper_weight: float = param(1.0 / 7.0, "with weighting 'lambda': the fixed weight of the gripper channel; the six Cartesian weights share 1 minus it", ge=0.0, le=1.0)
    gated: bool = param(False, "variant: apply Branch B only when ||r_EL|| > residual_eps (paper tested it, found no gain)")
    residual_eps: float = param(0.05, "reference residual scale eps for calling a step inconsistent", "N m", gt=0.0)
    temporal_alpha: float = param(0.85, "EMA factor of the 'temporal' baseline mode on position components", ge=0.0, lt=1.0)


@dataclass(frozen=True)
class ExecutionConfig(_Validated):
    """From refined action to a joint position target (SPEC section 4)."""

    ik_damping: float = param(0.02, "damping lambda of the damped least-squares IK, (J J^T + lambda^2 I)", "m", gt=0.0, le=1.0)
    ik_iterations: int = param(1, "DLS iterations from the measured q per policy step (1 = one Jacobian step)", ge=1, le=20)
    max_linear_speed: float = param(1.0, "execution clamp on the end-effector speed a step asks for (|dx| <= speed * policy_period, direction kept); Franka's Cartesian limit is 1.7", "m/s", gt=0.0, le=5.0)
    max_angular_speed: float = param(2.5, "execution clamp on the end-effector rotation speed a step asks for (direction kept)", "rad/s", gt=0.0, le=20.0)
    orientation_reference: str = param("measured", "what a delta policy's rotation is relative to: 'measured' (the paper's and LIBERO's rule: the measured end-effector orientation of the step) or 'goal' (the previous step's orientation goal, re-anchored at the measured one beyond orientation_reanchor: a policy that commands no rotation keeps its tool's orientation, the arm's tracking errors no longer add up in it); ee_absolute and the joint interfaces are absolute, always 'measured'", choices=ORIENTATION_REFERENCES)
    orientation_reanchor: float = param(0.2, "orientation_reference 'goal': a gap above this between the held goal and the measured orientation re-anchors the goal at the measured one (a blocked or pushed wrist never winds the goal up)", "rad", gt=0.0, le=math.pi)
    max_joint_step: float = param(0.5, "continuity guard: no joint moves more than this per policy step; a larger IK step is scaled down (the Cartesian step, direction kept) until it fits, a joint policy's step toward its target likewise (the joint step, direction kept)", "rad", gt=0.0, le=math.pi)
    min_step_fraction: float = param(0.01, "continuity guard: smallest fraction of the Cartesian step it scales down to; a step that fits only below it (or not at all: the iterated IK left the branch) is rejected and the arm holds; 1 = never scale, hold on any oversized step", gt=0.0, le=1.0)
    position_margin: float = param(0.05, "margin inside the intersected position limits", "rad", ge=0.0, le=0.5, live=False)
    velocity_fraction: float = param(0.9, "fraction of the intersected velocity limit used", gt=0.0, le=1.0, live=False)
    acceleration_fraction: float = param(0.9, "fraction of the intersected acceleration limit used", gt=0.0, le=1.0, live=False)
    jerk_fraction: float = param(0.9, "fraction of the intersected jerk limit used (robots with a jerk limit)", gt=0.0, le=1.0, live=False)
    default_acceleration: float = param(0.0, "acceleration limit for joints no limit source gives one for (a user URDF has none; scaled by acceleration_fraction like any source); 0 = none, such a robot is refused", "rad/s^2", ge=0.0, le=100.0, live=False)


@dataclass(frozen=True)
class WorkspaceConfig(_Validated):
    """The workspace guard of the execution layer (LeRobot's EEBoundsAndSafety, Franka's
    virtual walls): the end-effector goal of every step is kept inside a base-frame box and
    above the table plane, whatever the mode and whatever asked for the motion (the policy, a
    phase correction, guidance toward a reported pose)."""

    enabled: bool = param(True, "keep every step's end-effector goal inside box_min..box_max and at least table_margin above the table plane (scene.table_height, the node's table_height); a goal outside is clamped onto the boundary (Change.WORKSPACE_CLAMPED, counted workspace_clamped); an end effector already outside is only moved back toward inside", live=False)
    table_margin: float = param(0.005, "least height of the end effector (the tool point of the robot's ee_frame) and, while an object is held, of the object's reported position above the table plane", "m", ge=0.0, le=0.5, live=False)
    box_min: tuple = param((-1.0, -1.0, -1.0), "lower corner of the workspace box, base frame (x, y, z)", "m", length=3, live=False)
    box_max: tuple = param((1.0, 1.0, 1.5), "upper corner of the workspace box, base frame (x, y, z)", "m", length=3, live=False)
    held_radius: float = param(0.05, "an object reported within this distance of the end effector while the gripper is commanded closed counts as held: the end effector's floor rises by how far the object hangs below it", "m", gt=0.0, le=0.5, live=False)

    def _rules(self, prefix: str) -> list[ConfigIssue]:
        if all(a < b for a, b in zip(self.box_min, self.box_max)):
            return []
        return [ConfigIssue(f"{prefix}box_min", list(self.box_min),
                            f"must be below box_max {list(self.box_max)} on every axis")]


@dataclass(frozen=True)
class DynamicsConfig(_Validated):
    """The dynamics model M(q), C, G behind Branch B and the residual."""

    armature: str = param(
        "menagerie",
        "reflected rotor inertia per joint added to diag M(q) (Pinocchio model.armature; the MuJoCo scene's "
        "joint armature is the same; kg for prismatic fingers): 'menagerie' the robot's MuJoCo Menagerie values "
        "(Piper 0.005, Panda 0.1 on every joint; a robot_description URDF has none and keeps 0), 'robosuite' "
        "robosuite's default 5.0/(i+1) on arm joint i (0-based; the paper's simulator, LIBERO), 'none' 0. It "
        "alone decides how spread Branch B's weights are (docs/method.md)",
        "kg m^2", choices=ARMATURES)


@dataclass(frozen=True)
class SmoothingConfig(_Validated):
    """Noise-adaptive goal smoothing (``core.smoothing.AdaptiveGoalSmoother``): always on in mode
    ``actionground_adaptive``, optional in any other mode (``smoothing.enabled``)."""

    enabled: bool = param(False, "apply the noise-adaptive goal smoothing before the mode's refinement (mode actionground_adaptive always does)")
    process_noise: float = param(0.002, "q: variance of the policy's intended goal change per step beyond its steady motion; larger follows the policy more closely, smaller smooths more", "unit^2", gt=0.0, le=10.0)
    slope_noise: float = param(0.0002, "q_u: variance of the change of the goal's velocity per step; 0 = local-level filter, which lags (slows) a policy that commands a steady velocity", "unit^2/step^2", ge=0.0, le=10.0)
    slope_significance: float = param(0.0, "c^2: the trend's slope enters the prediction as far as it is significant, w = u^2 / (u^2 + c^2 P11), and the level gain blends the trend's and a local-level filter's by w (a goal that stays put is smoothed as by the local-level filter, one that moves keeps its speed); 0 = off, the slope always used (9: 3 sigma; measured in docs/method.md, not yet the default)", "", ge=0.0, le=100.0)
    window: int = param(20, "raw actions the online noise estimate looks back over", ge=4, le=1000)
    stages: int = param(2, "first-order Kalman stages in cascade (2 removes the high-frequency residue the jerk metric weighs)", ge=1, le=2)
    min_noise: float = param(0.0, "floor of the estimated action-noise variance (0: clean actions pass unchanged)", "unit^2", ge=0.0, le=10.0)


@dataclass(frozen=True)
class CorrectorConfig(_Validated):
    """Everything the corrector needs besides the robot.

    Build from a nested or dotted mapping with :meth:`from_dict`, e.g.
    ``{"mode": "actionground_el", "blend": {"cap": 0.05}}`` or
    ``{"mode": "actionground_el", "blend.cap": 0.05}``.
    """

    mode: str = param("actionground_el", "refinement mode", choices=MODES)
    action: ActionConfig = field(default_factory=ActionConfig)
    phase: PhaseConfig = field(default_factory=PhaseConfig)
    correction: CorrectionConfig = field(default_factory=CorrectionConfig)
    blend: BlendConfig = field(default_factory=BlendConfig)
    execution: ExecutionConfig = field(default_factory=ExecutionConfig)
    workspace: WorkspaceConfig = field(default_factory=WorkspaceConfig)
    dynamics: DynamicsConfig = field(default_factory=DynamicsConfig)
    smoothing: SmoothingConfig = field(default_factory=SmoothingConfig)

    def __post_init__(self) -> None:
        self.validate()

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> "CorrectorConfig":
        """Build and validate from a nested and/or dotted mapping.

        Unknown keys and wrong values are all reported in one ConfigError.
        """
        nested: dict[str, Any] = {}
        issues: list[ConfigIssue] = []
        for key, value in _flatten(values):
            head, _, tail = key.partition(".")
            nested.setdefault(head, {})
            if tail:
                if not isinstance(nested[head], dict):
                    issues.append(ConfigIssue(key, value, f"'{head}' is not a group"))
                    continue
                nested[head][tail] = value
            else:
                nested[head] = value
        kwargs: dict[str, Any] = {}
        groups = {f.name: f for f in dataclasses.fields(cls)}
        for head, value in nested.items():
            if head not in groups:
                issues.append(ConfigIssue(head, value, f"unknown parameter; valid: {sorted(groups)}"))
                continue
            sub_type = get_type_hints(cls)[head]
            if dataclasses.is_dataclass(sub_type):
                if not isinstance(value, dict):
                    issues.append(ConfigIssue(head, value, "must be a group of parameters"))
                    continue
                names = {f.name for f in dataclasses.fields(sub_type)}
                unknown = sorted(set(value) - names)
                for u in unknown:
                    issues.append(ConfigIssue(f"{head}.{u}", value[u], f"unknown parameter; valid: {sorted(names)}"))
                good = {k: (tuple(v) if isinstance(v, list) else v) for k, v in value.items() if k in names}
                kwargs[head] = sub_type(**good)
            else:
                kwargs[head] = value
        if issues:
            # Unknown keys are reported together with the value errors of the known ones.
            issues.extend(_unvalidated(cls, kwargs)._issues(""))
            raise ConfigError(issues, where="CorrectorConfig")
        return cls(**kwargs)

    def replace(self, **changes: Any) -> "CorrectorConfig":
        """Return a copy with dotted or top-level changes, validated."""
        return CorrectorConfig.from_dict({**self.to_dict(), **changes})

    def to_dict(self) -> dict[str, Any]:
        """Flat ``{"group.name": value}`` mapping of every parameter."""
        return {name: value for name, value, _ in iter_parameters(self)}


def _unvalidated(cls: type, kwargs: Mapping[str, Any]) -> Any:
    """An instance built without running ``__post_init__`` (to collect issues)."""
    obj = cls.__new__(cls)
    for f in dataclasses.fields(cls):
        if f.name in kwargs:
            value = kwargs[f.name]
        elif f.default is not dataclasses.MISSING:
            value = f.default
        else:
            value = f.default_factory()
        object.__setattr__(obj, f.name, value)
    return obj


def _flatten(values: Mapping[str, Any], prefix: str = "") -> Iterator[tuple[str, Any]]:
    for k, v in values.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            yield from _flatten(v, key + ".")
        else:
            yield key, v


def iter_parameters(cfg: Any, prefix: str = "") -> Iterator[tuple[str, Any, Mapping]]:
    """Yield ``(dotted_name, value, metadata)`` for every leaf parameter."""
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value):
            yield from iter_parameters(value, f"{prefix}{f.name}.")
        else:
            yield f"{prefix}{f.name}", value, f.metadata


def parameter_table(cfg: CorrectorConfig | None = None) -> list[dict[str, Any]]:
    """Every parameter with default, unit, bounds and description (for docs and ROS)."""
    cfg = cfg or CorrectorConfig()
    rows = []
    for name, value, meta in iter_parameters(cfg):
        rows.append(dict(name=name, default=value, **dict(meta)))
    return rows


def parameter_markdown(cfg: CorrectorConfig | None = None) -> str:
    """The parameter table as Markdown (docs/parameters.md is this text; a test keeps it so)."""

    def bounds(row: Mapping[str, Any]) -> str:
        parts = [f"{sym} {row[key]:g}" for key, sym in (("ge", ">="), ("gt", ">"), ("le", "<="), ("lt", "<"))
                 if row.get(key) is not None]
        if row.get("choices"):
            parts.append(" / ".join(row["choices"]))
        return ", ".join(parts)

    lines = ["| parameter | default | unit | bounds | description |", "|---|---|---|---|---|"]
    for row in parameter_table(cfg):
        default = list(row["default"]) if isinstance(row["default"], tuple) else row["default"]
        lines.append(f"| `{row['name']}` | `{default}` | {row['unit']} | {bounds(row)} | {row['description']} |")
    return "\n".join(lines)
