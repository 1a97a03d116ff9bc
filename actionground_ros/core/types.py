"""Plain data types at the core's boundary (no ROS messages inside).

Conventions: positions in metres, angles in radians, joint efforts in N m,
time in seconds; every vector is a float64 numpy array; positions and
orientations are in the robot base frame.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np


class Phase(enum.IntEnum):
    """Manipulation phase of the Branch A finite-state machine."""

    APPROACH = 0
    GRASP = 1
    TRANSPORT = 2
    PLACE = 3


class StepStatus(enum.IntEnum):
    """Outcome of one policy step. Non-OK statuses come with a safe fallback."""

    OK = 0
    #: The action had a non-finite or absurd component; nothing derived from it is used.
    REJECTED_ACTION = 1
    #: The joint state had a non-finite or implausible value; the arm holds its last target.
    REJECTED_STATE = 2
    #: The scene (object, target, table) had a non-finite or implausible value; the arm holds.
    REJECTED_SCENE = 3
    #: The IK asked a joint to move more than ``execution.max_joint_step`` even with the
    #: Cartesian step scaled down to ``execution.min_step_fraction``: hold.
    HOLD_JOINT_JUMP = 4


STATUS_MESSAGES = {
    StepStatus.OK: "ok",
    StepStatus.REJECTED_ACTION: "action rejected (non-finite or beyond action.max_abs_action); holding",
    StepStatus.REJECTED_STATE: "joint state rejected (non-finite or implausible); holding the last target",
    StepStatus.REJECTED_SCENE: "scene rejected (non-finite or implausible object/target/table); holding the last target",
    StepStatus.HOLD_JOINT_JUMP: ("IK step exceeds execution.max_joint_step even scaled down to execution.min_step_fraction "
                                 "(singularity or branch change); holding"),
}


class Change(enum.IntFlag):
    """What the corrector changed in a step, and why (a bit mask).

    Kept as plain ints on the hot path; decode with ``Change(mask)`` or
    :func:`describe_changes`. Three kinds of bit:

    * changes of the action (:data:`ACTION_CHANGES`): set only when that stage moved the
      refined action by more than :data:`CHANGE_EPSILON` (compared before and after it; for
      Branch A's corrections and the inertia blend, what of them reached the refined action
      through the weights and the cap). So a refined action equal to the raw one carries none.
    * changes of the execution (SPEED_CLAMPED, JOINT_STEP_SCALED, POSITION_LIMIT): the joint
      target, which the refined action does not show.
    * conditions (VELOCITY_ESTIMATED, NO_EFFORT, NO_SCENE, GATED_OFF) and a refused correction
      (GRIPPER_OVERRIDE: the raw gripper passed against a veto): what the step saw or decided,
      whether or not the action changed.
    """

    NONE = 0
    GRIPPER_VETO = 1 << 0  #: approach: premature-grasp veto on g (reached the refined g)
    GRASP_GUIDANCE = 1 << 1  #: grasp: position pulled toward the grasp waypoint p*
    LIFT_BIAS = 1 << 2  #: transport: +dz lift bias
    TRANSPORT_EMA = 1 << 3  #: transport: EMA on position (not on a transport segment's first step)
    PLACE_DECEL = 1 << 4  #: place: deceleration ramp scaled the position
    INERTIA_BLEND = 1 << 5  #: Branch B weights blended a_A with a_raw, and the blend moved the action
    GATED_OFF = 1 << 6  #: gated variant: residual below eps, Branch B skipped
    GRIPPER_OVERRIDE = 1 << 7  #: |g_raw| above threshold: the raw gripper passed against a veto
    TEMPORAL_EMA = 1 << 8  #: temporal mode EMA on position (not on its first step)
    POSITION_LIMIT = 1 << 9  #: joint target clamped into the position envelope
    NO_EFFORT = 1 << 10  #: no measured effort: EL residual not computed
    VELOCITY_ESTIMATED = 1 << 11  #: joint velocity was not given; estimated by finite difference
    SPEED_CLAMPED = 1 << 12  #: the executed end-effector step was scaled to the speed limits
    JOINT_STEP_SCALED = 1 << 13  #: the executed end-effector step was scaled down to fit execution.max_joint_step
    NO_SCENE = 1 << 14  #: no (fresh) object/target position: Branch A and phase detection skipped
    GOAL_SMOOTHED = 1 << 15  #: noise-adaptive goal smoothing changed the position part (actionground_adaptive)
    PLACE_GUIDANCE = 1 << 16  #: object held near the target: horizontal action pulled toward the place point (actionground_adaptive)
    WORKSPACE_CLAMPED = 1 << 17  #: the step's end-effector goal was clamped into the workspace box / above the table plane


#: The bits that say a stage changed the refined action (see :class:`Change`).
ACTION_CHANGES = (Change.GRIPPER_VETO | Change.GRASP_GUIDANCE | Change.LIFT_BIAS | Change.TRANSPORT_EMA
                  | Change.PLACE_DECEL | Change.INERTIA_BLEND | Change.TEMPORAL_EMA | Change.GOAL_SMOOTHED
                  | Change.PLACE_GUIDANCE)

#: A stage's action-change bit is set only when it moved the action by more than this
#: [policy units] (rounding of a stage that changed nothing stays far below it).
CHANGE_EPSILON = 1e-12


def format_value(v: object) -> str:
    """How a value is written into a text key/value record (the live debug topic's
    ``DiagnosticStatus`` values and the recorded bags' alike): floats and arrays to 6
    significant digits, arrays as ``[a, b, ...]``, anything else ``str``."""
    if isinstance(v, float):
        return f"{v:.6g}" if math.isfinite(v) else str(v)
    if isinstance(v, np.ndarray):
        return "[" + ", ".join(f"{x:.6g}" for x in v.tolist()) + "]"
    return str(v)


def describe_changes(mask: int) -> list[str]:
    """Names of the set bits of a :class:`Change` mask, in bit order."""
    return [c.name.lower() for c in Change if c and (mask & c)]


@dataclass(frozen=True)
class JointStateSample:
    """A joint state mapped by name to a robot's layout (``msg_adapters.joint_state_sample``
    builds it from a ``sensor_msgs/JointState``; the supervisor takes it).

    Attributes:
        stamp: Header stamp [s] (0: the driver does not stamp).
        position: Values for the required then the optional joints found [rad or m], shape
            (n,): the arm joints in model order, then the gripper joints when all were present.
        velocity: Same layout [rad/s or m/s], or None when the message has no velocities.
        effort: Same layout [N m or N], or None when the message has no efforts.
        has_optional: Whether every optional (gripper) joint was present.
    """

    stamp: float
    position: np.ndarray
    velocity: Optional[np.ndarray]
    effort: Optional[np.ndarray]
    has_optional: bool


@dataclass(slots=True)
class SceneState:
    """Everything the corrector reads at one policy step.

    Attributes:
        q: Joint positions [rad or m], shape (n,). In model order
            (``RobotModel.joint_names``: arm joints then gripper joints, the
            gripper ones optional) unless ``joint_names`` is given.
        qd: Joint velocities [rad/s], same layout as ``q``, or None (then
            estimated from the previous step and flagged).
        effort: Measured joint efforts [N m], same layout, or None (then the
            Euler-Lagrange residual is not computed and flagged).
        object_position: Object ("bowl") position [m], shape (3,), base frame; None: no
            object perception (Branch A is skipped, flagged ``no_scene``).
        target_position: Placement target ("plate") position [m], shape (3,); None as above.
        table_height: Table top height [m] in the base frame.
        time: Time stamp of the state [s] (any monotonic clock).
        joint_names: Names of the entries of q/qd/effort, mapped by name to
            the model (unknown names ignored, missing arm joints an error).
    """

    q: np.ndarray
    object_position: Optional[np.ndarray]
    target_position: Optional[np.ndarray]
    table_height: float = 0.0
    qd: Optional[np.ndarray] = None
    effort: Optional[np.ndarray] = None
    time: float = 0.0
    joint_names: Optional[Sequence[str]] = None


@dataclass(slots=True)
class Diagnostics:
    """Per-step diagnostics ("what changed and why").

    Attributes:
        phase: Branch A phase detected from the scene.
        changes: :class:`Change` bit mask.
        raw_action: Policy action as received, shape (7,).
        branch_a: Branch A proposal a_A, shape (7,) (equals raw outside the
            actionground modes).
        physics_action: a_phys, shape (7,).
        weights: Branch B weights w, shape (7,), or None outside actionground_el.
        residual: Euler-Lagrange residual r_EL [N m], shape (n_arm,), or None.
        residual_norm: ||r_EL|| [N m], or None.
        work_energy_residual: first-order work-energy residual of the raw
            action's step, ``dq^T r_EL`` [J], or None.
        d_object_xy: Horizontal end-effector-to-object distance [m].
        d_target_xy: Horizontal end-effector-to-target distance [m].
        ee_position: End-effector position [m], shape (3,).
        compute_time_us: Wall time of the step [us].
    """

    phase: Phase
    changes: int
    raw_action: np.ndarray
    branch_a: np.ndarray
    physics_action: np.ndarray
    weights: Optional[np.ndarray]
    residual: Optional[np.ndarray]
    residual_norm: Optional[float]
    work_energy_residual: Optional[float]
    d_object_xy: float
    d_target_xy: float
    ee_position: np.ndarray
    compute_time_us: float = 0.0

    def explain(self) -> list[str]:
        """Human-readable list of what changed."""
        return describe_changes(self.changes)


@dataclass(slots=True)
class StepResult:
    """Result of one policy step.

    Attributes:
        action: Refined action, shape (7,), same units and layout as the input.
            On a rejected action: zero motion and the last accepted gripper.
        joint_target: Arm joint position target [rad], shape (n_arm,), inside
            the position envelope; the measured (or last) position on hold.
            None only when no valid joint state was ever seen.
        gripper_target: Gripper finger position target [m] (first gripper
            joint), mapped from the refined g; None for a robot without gripper.
        status: :class:`StepStatus`.
        diagnostics: :class:`Diagnostics` (None when the step was rejected
            before any computation).
    """

    action: np.ndarray
    joint_target: Optional[np.ndarray]
    gripper_target: Optional[float]
    status: StepStatus
    diagnostics: Optional[Diagnostics]

    @property
    def ok(self) -> bool:
        return self.status == StepStatus.OK

    @property
    def message(self) -> str:
        return STATUS_MESSAGES[self.status]
