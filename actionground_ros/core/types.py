"""Plain data types at the core's boundary (no ROS messages inside).

Conventions: positions in metres, angles in radians, joint efforts in N m,
time in seconds; every vector is a float64 numpy array; positions and
orientations are in the robot base frame.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import NamedTuple, Optional, Sequence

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


class SupervisorStatus(enum.StrEnum):
    """Status of the execution supervisor (``ExecutionSupervisor.status_code``, ``status`` in
    /diagnostics; a str, so ``== "ok"`` holds), listed in the order it is decided: the first
    that applies. Level and message: :data:`SUPERVISOR_STATUS_MESSAGES`, or ``.level`` /
    ``.message``."""

    FAULT = "fault"
    INACTIVE = "inactive"
    HOLD = "hold"
    SHADOW = "shadow"
    JOINT_STATES_STALE = "joint_states_stale"
    WAITING_FOR_ACTION = "waiting_for_action"
    ACTION_TIMEOUT = "action_timeout"
    #: Streaming in a mode with Branch A (``MODE_FEATURES``) without a fresh scene: Branch A off.
    NO_SCENE = "no_scene"
    OK = "ok"

    @property
    def level(self) -> str:
        """Diagnostics level: ``ok``, ``warn`` or ``error``."""
        return SUPERVISOR_STATUS_MESSAGES[self][0]

    @property
    def message(self) -> str:
        return SUPERVISOR_STATUS_MESSAGES[self][1]


#: (diagnostics level, message) of every :class:`SupervisorStatus`.
SUPERVISOR_STATUS_MESSAGES = {
    SupervisorStatus.OK: ("ok", "streaming joint commands"),
    SupervisorStatus.INACTIVE: ("warn", "not active: no joint commands"),
    SupervisorStatus.WAITING_FOR_ACTION: ("ok", "active, holding: no action yet"),
    SupervisorStatus.NO_SCENE: ("warn", "no_scene: Branch A off (no object/target pose within scene_timeout): "
                                        "streaming refined actions without the phase corrections"),
    SupervisorStatus.ACTION_TIMEOUT: ("warn", "no fresh action within action_timeout: halted, holding"),
    SupervisorStatus.JOINT_STATES_STALE: ("warn", "joint_states older than joint_state_hold_periods: holding"),
    SupervisorStatus.HOLD: ("warn", "hold switch on: holding, actions rejected"),
    SupervisorStatus.SHADOW: ("warn", "shadow (dry-run): everything computed and published except joint commands"),
    SupervisorStatus.FAULT: ("error", "fault: no joint commands until ~/reset"),
}


# Closed lists of reasons, each a counter key (as ``CODEC_ERROR_REASONS``): what /diagnostics
# can carry, docs/nodes.md lists (generated, reason_markdown), and a test finds every literal
# the supervisor and the node count in them.

#: Why a message could not be read: every ``msg_adapters.AdapterError.reason`` (a core check of
#: a library caller's input uses the same words).
INPUT_REASONS = (
    "wrong_type",        # not numbers / not the message type expected
    "wrong_size",        # wrong number of values (an action is 7, or the interface's size)
    "bad_layout",        # a Float64MultiArray chunk whose layout is not [H, 7]
    "non_finite",        # NaN or +-inf where a value is used
    "bad_timing",        # a stamp or time_from_start that is negative, not increasing or not a time
    "bad_names",         # a stamped action whose joint_names are not the action's names
    "duplicate_names",   # a name twice in joint_names / name
    "length_mismatch",   # joint_states position/velocity/effort not as long as name
    "missing_joint",     # joint_states without one of the arm joints
    "wrong_frame",       # a pose not in base_frame
    "bad_encoding",      # an image not in rgb8
)

#: Why an action was not executed: the keys of ``ActionCounters.rejected`` (``rejected.<reason>``).
REJECTION_REASONS = INPUT_REASONS + (
    "wrong_interface",     # a pose target while action.interface is not ee_absolute
    "not_a_rotation",      # a pose target whose quaternion is no rotation
    "duplicate",           # a stamped message with the stamp of the one before
    "out_of_order",        # a stamped message older than the one before
    "future_stamp",        # stamped further ahead than max_future_stamp
    "stale",               # even the last step of the message is older than action_timeout
    "chunk_too_long",      # a chunk spanning more than max_chunk_horizon
    "inactive",            # not active (or deactivating)
    "fault",               # faulted: no commands until ~/reset
    "hold",                # the hold switch is on
    "shadow",              # refined and published, deliberately not executed (dry run)
    "stale_joint_states",  # no joint state within the hold window to refine from
    "policy_timeout",      # the rest of a chunk, dropped: no policy message for policy_timeout
) + tuple(s.name.lower() for s in StepStatus if s != StepStatus.OK)  # the corrector's holds

#: Why a joint_states sample was not taken (``ActionCounters.state_rejected``,
#: ``joint_states_rejected.<reason>``), the scene poses' as ``object_<r>`` / ``target_<r>``.
JOINT_STATE_REJECTION_REASONS = INPUT_REASONS + (
    "future_stamp",                 # stamped more than clock_tolerance ahead of the clock
    "repeated_stamp",               # the stamp of the sample in use (a frozen driver)
    "out_of_order",                 # older than the sample in use
    "stamp_jump",                   # stamps advancing faster than time passes
    "accepted_after_stamp_rebase",  # taken: the third in a row consistent with each other
    "jump",                         # a joint moved more than its velocity limit allows (active)
    "beyond_limits",                # a joint beyond its hard limit by max_measured_overshoot: fault
)

#: Why a scene pose was not taken (counted as ``object_<reason>`` / ``target_<reason>`` in
#: ``ActionCounters.state_rejected``).
POSE_REJECTION_REASONS = INPUT_REASONS + (
    "future_stamp",          # stamped more than clock_tolerance ahead of the clock
    "below_table",           # lower than scene_table_tolerance below the table plane
    "out_of_reach",          # farther than the robot's reach plus scene_reach_margin
    "jump",                  # faster than scene_max_speed from the last pose taken
    "accepted_after_jump",   # taken: the third jump in a row agreeing with each other (moved)
)


def state_rejection_keys() -> tuple[str, ...]:
    """Every key of ``ActionCounters.state_rejected``: the joint states' reasons, then each
    scene pose's."""
    return JOINT_STATE_REJECTION_REASONS + tuple(
        f"{what}_{r}" for what in ("object", "target") for r in POSE_REJECTION_REASONS)


def reason_markdown() -> str:
    """The counters' reasons as Markdown (docs/nodes.md is this text; a test keeps it so)."""
    def names(reasons):
        return ", ".join(f"`{r}`" for r in reasons if r not in INPUT_REASONS)

    return "\n".join([
        "| counter | reasons |", "|---|---|",
        "| every counter below: the message could not be read | " + ", ".join(f"`{r}`" for r in INPUT_REASONS) + " |",
        f"| `rejected.<reason>` (actions) | {names(REJECTION_REASONS)} |",
        f"| `joint_states_rejected.<reason>` | {names(JOINT_STATE_REJECTION_REASONS)} |",
        "| `joint_states_rejected.object_<reason>`, `joint_states_rejected.target_<reason>` (scene poses) "
        f"| {names(POSE_REJECTION_REASONS)} |",
    ])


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
    JOINT_STEP_SCALED = 1 << 13  #: the executed step (end-effector, or a joint policy's toward its target) was scaled down to fit execution.max_joint_step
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


class ReceivedJointState(NamedTuple):
    """A joint state the supervisor took, with when it arrived (``ExecutionSupervisor.js``)."""

    sample: JointStateSample
    #: Receive time [s] on the supervisor's clock (the node's; sim time with use_sim_time).
    received: float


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


class RefinedStep(NamedTuple):
    """One refinement the supervisor ran (``TickOutput.steps``): publish it as the refined
    action and the debug record."""

    result: StepResult
    #: The policy's action as received [policy units], shape (interface size,).
    raw_action: np.ndarray


class StatusReport(NamedTuple):
    """``ExecutionSupervisor.status()``: what /diagnostics says."""

    code: SupervisorStatus
    #: ``ok``, ``warn`` or ``error``.
    level: str
    #: The status message, with the fault's reason on a fault.
    message: str
