"""The ActionGround corrector: one call per policy step.

    robot = RobotModel.piper()
    corrector = ActionGroundCorrector(robot, CorrectorConfig(mode="actionground_el"))
    corrector.reset()
    result = corrector.step(a_raw, SceneState(q=q, qd=qd, effort=tau,
                            object_position=p_obj, target_position=p_tgt,
                            table_height=0.0, time=t))
    result.action        # refined 7-D action (policy units)
    result.joint_target  # arm joint position target [rad], inside the envelope
    result.diagnostics   # phase, residual, weights, what changed and why

Per step (SPEC sections 3 and 4): the scene read into model order
(:mod:`.scene_reader`) and the action into the canonical goal (:mod:`.interfaces`);
forward kinematics and the end-effector Jacobian at the measured q; the optional
goal smoothing; Branch A phase and correction; in ``actionground_el`` the mass
matrix, the inertia weights, the implied acceleration of the raw action by damped
least squares and its Euler-Lagrange residual; the capped blend and the gripper
override; then the execution layer (:mod:`.execution`): the refined delta pose to
a joint target by damped least squares from the measured q (the same
factorisation serves both solves), the speed clamp, the workspace guard, the
continuity guard and the position envelope. This module holds the staged method;
the intake and the execution layer are bound here once, so the step calls them
as it calls its own stages.
"""

from __future__ import annotations

import math
import time
from typing import NamedTuple, Optional, Sequence

import eigenpy
import numpy as np
import pinocchio as pin

from .config import MODE_FEATURES, CorrectorConfig
from .dynamics import DynamicsOracle
from .errors import ConfigError, ConfigIssue, InputError
from .execution import ExecutionLayer
from .interfaces import ActionReader
from .limits import LimitEnvelope
from .phase import PhaseCorrection, PhaseDetector
from .robot import ARMATURE_SOURCES, RobotModel
from .scene_reader import MAX_EFFORT, MAX_Q, MAX_QD, MAX_SCENE, SceneReader, plausible
from .smoothing import AdaptiveGoalSmoother
from .types import CHANGE_EPSILON, Change, Diagnostics, Phase, SceneState, StepResult, StepStatus

_N_ACTION = 7


class StateTerms(NamedTuple):
    """What a step needs that depends on the configuration q only (computed by
    :meth:`ActionGroundCorrector.prepare` ahead of the action, or by the step)."""

    p_eef: tuple  #: end-effector position [m], 3 floats, base frame
    rot_ref: np.ndarray  #: end-effector rotation (3, 3)
    jac: np.ndarray  #: arm Jacobian (6, n_arm), base frame
    llt: object  #: eigenpy LLT of J J^T + lambda^2 I (the damped least-squares factor)
    weights: Optional[np.ndarray]  #: Branch B weights (7,), None without Branch B


_exp = math.exp
# Plain ints on the hot path (enum.IntFlag arithmetic costs microseconds).
_VELOCITY_ESTIMATED = int(Change.VELOCITY_ESTIMATED)
_NO_EFFORT = int(Change.NO_EFFORT)
_GATED_OFF = int(Change.GATED_OFF)
_INERTIA_BLEND = int(Change.INERTIA_BLEND)
_TEMPORAL_EMA = int(Change.TEMPORAL_EMA)
_GRIPPER_OVERRIDE = int(Change.GRIPPER_OVERRIDE)
_NO_SCENE = int(Change.NO_SCENE)
_GOAL_SMOOTHED = int(Change.GOAL_SMOOTHED)
_PLACE_GUIDANCE = int(Change.PLACE_GUIDANCE)
_VETO = int(Change.GRIPPER_VETO)
_GUIDANCE_DECEL = int(Change.GRASP_GUIDANCE | Change.PLACE_DECEL)
_LIFT = int(Change.LIFT_BIAS)
_EMA = int(Change.TRANSPORT_EMA)
#: A stage's flag is set only when it moved the refined action by more than this [policy units].
_EPS = CHANGE_EPSILON


def _uses_branch_b(config: CorrectorConfig) -> bool:
    """The mode runs Branch B (the Euler-Lagrange residual and the inertia blend)."""
    return MODE_FEATURES[config.mode].branch_b


def softmax(x) -> np.ndarray:
    """Numerically stable softmax of a short 1-D sequence (sums to 1, all >= 0).

    Pure Python on purpose: for 7 entries it is faster than numpy's reductions.
    """
    values = x.tolist() if type(x) is np.ndarray else list(x)
    top = max(values)
    e = [_exp(v - top) for v in values]
    inv = 1.0 / sum(e)
    return np.array([v * inv for v in e])


class ActionGroundCorrector:
    """Runtime refinement of a frozen policy's delta end-effector actions.

    Args:
        robot: The robot (:class:`RobotModel`).
        config: A validated :class:`CorrectorConfig` (default: faithful
            ``actionground_el``).
        envelope: Limit envelope; default ``robot.envelope(...)`` with the
            margins of ``config.execution``.

    Raises:
        ConfigError: the config cannot be used with this robot (e.g. inertia
            weights need at least 7 coordinates).
    """

    def __init__(self, robot: RobotModel, config: Optional[CorrectorConfig] = None,
                 envelope: Optional[LimitEnvelope] = None):
        self.robot = robot
        self.oracle = DynamicsOracle(robot)
        self.envelope = envelope
        # A caller's envelope is kept across configure(); otherwise it follows the config.
        self._own_envelope = envelope is None
        self._execution = execution = ExecutionLayer(robot, self.oracle)
        # The execution layer's entry points, bound once (no attribute chain per step).
        self._execute, self._execute_joint_target = execution.execute, execution.execute_joint_target
        self._hold_target = execution.hold_target
        # The scene's intake, likewise (prepare() reads q as the step does).
        scenes = SceneReader(robot)
        self._read_scene, self._layout_index, self._read_vector = scenes.read, scenes.layout_index, scenes.read_vector
        self.configure(config or CorrectorConfig())
        self.reset()

    # ------------------------------------------------------------------ setup
    def configure(self, config: CorrectorConfig) -> None:
        """Apply a new config (e.g. a live mode switch). Keeps episode state
        except the filters the new config owns; call :meth:`reset` for a new
        episode."""
        robot = self.robot
        issues = []
        if _uses_branch_b(config) and config.blend.weighting == "inertia" and robot.model.nv < _N_ACTION:
            issues.append(ConfigIssue("blend.weighting", "inertia",
                                      f"needs >= 7 generalised coordinates, {robot.name} has {robot.model.nv}; "
                                      "use 'lambda' or 'constant'"))
        source = getattr(robot, "armature_source", None)
        if source in ARMATURE_SOURCES and source != config.dynamics.armature:
            # The robot model owns M(q); a config that names another armature would be ignored silently.
            issues.append(ConfigIssue("dynamics.armature", config.dynamics.armature,
                                      f"the robot model was built with armature {source!r}; build it with "
                                      f"armature={config.dynamics.armature!r} "
                                      "(build_from_params does) or set dynamics.armature to " + repr(source)))
        if issues:
            raise ConfigError(issues, where="CorrectorConfig for robot " + robot.name)
        ex = config.execution
        if self._own_envelope:
            self.envelope = robot.envelope(ex.position_margin, ex.velocity_fraction,
                                           ex.acceleration_fraction, ex.jerk_fraction,
                                           ex.default_acceleration or None)
        self.config = config
        self.detector = PhaseDetector(config.phase, robot.gripper_range)
        self.correction = PhaseCorrection(config.correction, config.action)
        act = config.action
        self._scale = np.array([act.position_scale] * 3 + [act.rotation_scale] * 3)
        self.reader = ActionReader(act.interface, act.rotation_format, robot, act.position_scale,
                                   act.rotation_scale, act.policy_period)
        self._damping_eye = np.eye(6) * ex.ik_damping ** 2  # lambda^2 I, added in place (cheaper than a strided diagonal)
        # Scalars of the hot path, read once per configuration (the config is frozen).
        bl = config.blend
        self._max_abs_action, self._dt = act.max_abs_action, act.policy_period
        self._gated, self._residual_eps, self._cap = bl.gated, bl.residual_eps, bl.cap
        self._gripper_override = bl.gripper_override
        rng = robot.gripper_range
        self._grip = None if rng is None else (act.gripper_open, act.gripper_closed - act.gripper_open, rng[0], rng[1])
        self._scale_list = self._scale.tolist()
        n = robot.n_arm
        # When the arm joints are the leading model coordinates (both built-in
        # robots), slice instead of fancy-index on the hot path.
        self._arm_slice = slice(0, n) if np.array_equal(robot.arm_q_index, np.arange(n)) else robot.arm_q_index
        self._execution.configure(config, self.envelope, self._arm_slice)
        self._workspace = self._execution.workspace  # (the step reads held_radius for the hang)
        self._el = _uses_branch_b(config)
        features = MODE_FEATURES[config.mode]
        self._uses_branch_a = features.branch_a
        self._temporal = features.temporal_ema
        self._place_guidance = features.place_guidance and config.correction.place_guidance > 0.0
        self._place_offset = np.asarray(config.correction.grasp_waypoint_offset, dtype=float)
        # Place guidance acts only while the object is held (issue 20, item 4): with
        # lift_reference 'grasp' the phase detector's own hold (PhaseDetector.carrying), otherwise
        # the gripper commanded closed with the object at the hand (within phase.grasp_radius
        # of the end effector's grasp point, object + grasp_waypoint_offset, in 3-D).
        self._grasp_point_offset = tuple(float(v) for v in config.correction.grasp_waypoint_offset)
        self._held_radius = config.phase.grasp_radius
        self._grip_cmd = (act.gripper_open, act.gripper_closed - act.gripper_open)
        # The lift bias in policy units (what PhaseCorrection adds to dz in transport).
        self._lift_units = config.correction.lift_bias / act.position_scale
        sm = config.smoothing
        # A new smoother only when its parameters change: a live reconfiguration of
        # anything else keeps the episode's noise estimate.
        key = (sm.process_noise, sm.window, sm.stages, sm.min_noise, sm.slope_noise, sm.slope_significance)
        if sm.enabled or features.goal_smoothing:
            if getattr(self, "_smoother_key", None) != key:
                self._smoother = AdaptiveGoalSmoother(sm.process_noise, sm.window, sm.stages, sm.min_noise, sm.slope_noise,
                                                      sm.slope_significance)
                self._smoother_key = key
        else:
            self._smoother, self._smoother_key = None, None
        self._const_w = np.full(_N_ACTION, 1.0 / _N_ACTION)
        self._temporal_ema = None
        # Terms of the last configuration (see prepare); the config they used may have changed.
        self._state_key: Optional[list] = None
        self._state_terms: Optional[StateTerms] = None

    @property
    def _last_target(self) -> Optional[np.ndarray]:
        """The last executed joint target [rad] (the execution layer's hold), None after reset."""
        return self._execution.last_target

    @property
    def last_gripper_command(self) -> Optional[float]:
        """The gripper value [policy units] of the last refined step (None before one)."""
        return self._last_gripper

    def gripper_command_of(self, opening: float) -> Optional[float]:
        """The gripper value [policy units] whose gripper target is ``opening`` [m] (the
        inverse of the step's mapping, clamped into the gripper's range); None without a
        gripper. A caller that must keep the gripper where it is with no last command (after a
        reset) states it in the policy's units."""
        if self._grip is None:
            return None
        g_open, g_span, closed, opened = self._grip
        frac = (float(opening) - opened) / (closed - opened) if closed != opened else 0.0
        return g_open + min(1.0, max(0.0, frac)) * g_span

    def reset(self) -> None:
        """Start a new episode: clear filters, phase memory and the last target."""
        self.detector.reset()
        self.correction.reset()
        self._temporal_ema: Optional[list] = None
        if self._smoother is not None:
            self._smoother.reset()
        self._execution.reset()
        #: How far a held object hung below the end effector at the last step [m] (0: none held);
        #: the stream's workspace check raises its floor by it (core.workspace).
        self.hang = 0.0
        self._last_gripper: Optional[float] = None
        self._prev_q: Optional[np.ndarray] = None
        self._prev_t: Optional[float] = None
        self._q_full = self.robot.neutral_q()
        self._qd_full = np.zeros(self.robot.model.nv)
        self._qdd_full = np.zeros(self.robot.model.nv)

    def restart_from_measured(self) -> None:
        """The command stream restarts at the measured position (resume after a fault, shadow
        off, a stall): a held orientation goal (``execution.orientation_reference: goal``)
        restarts at the measured orientation too, never at one from before the pause."""
        self._execution.rotation_goal = None

    # ------------------------------------------------------------------ step

    def step(self, action, scene: SceneState) -> StepResult:
        """Refine one policy action.

        The paper's stages in order: read the scene (``_read_scene``:
        :meth:`.SceneReader.read`), the configuration's terms (:meth:`_compute_state_terms`,
        shared with :meth:`prepare`), the optional goal smoothing, Branch A
        (:meth:`_branch_a`), Branch B (:meth:`_branch_b`), the capped blend (:meth:`_blend`)
        and the execution layer (``_execute``: :meth:`.ExecutionLayer.execute`).

        Args:
            action: Raw policy action, shape (7,): [dx, dy, dz, droll, dpitch,
                dyaw] in policy units (``config.action`` gives the scales; the
                rotation is a base-frame rotation vector) and the gripper
                command g.
            scene: The state at this step.

        Returns:
            StepResult. Non-finite values give a hold result with a status
            (never a NaN out); structural errors raise.

        Raises:
            InputError: wrong shape, type or joint names (names the field).
        """
        t0 = time.perf_counter()
        try:
            a_raw = np.array(action, dtype=float)
        except (TypeError, ValueError):
            raise InputError("action", f"must be {_N_ACTION} numbers, got {action!r}") from None
        reader = self.reader
        if a_raw.shape != (reader.size,):
            raise InputError("action", f"must have shape ({reader.size},) for action.interface "
                                       f"{reader.interface!r} ({', '.join(reader.names)}), got {a_raw.shape}")
        (q_arm, q_grip, qd_arm, qd_grip, tau, scene_known, ox, oy, oz, tx, ty,
         table) = self._read_scene(scene)

        # -- non-finite values: hold, never propagate -------------------------
        # Beyond the MAX_* bounds (core.scene_reader) a reading is corrupt, not a state.
        # NaN and inf fail every test.
        if not plausible(q_arm, MAX_Q) or (q_grip is not None and not plausible(q_grip, MAX_Q)):
            return self._hold(StepStatus.REJECTED_STATE, None)
        if (qd_arm is not None and not plausible(qd_arm, MAX_QD)) or (tau is not None and not plausible(tau, MAX_EFFORT)):
            return self._hold(StepStatus.REJECTED_STATE, None)
        q_meas = q_arm.copy()
        a_list = a_raw.tolist()
        lim = self._max_abs_action
        # A NaN or inf makes the sum non-finite; max/min alone would skip a NaN.
        if reader.interface == "ee_delta_normalized":
            if not math.isfinite(sum(a_list)) or max(a_list) > lim or min(a_list) < -lim:
                return self._hold(StepStatus.REJECTED_ACTION, q_meas)
        elif not reader.plausible(a_raw) or abs(a_list[-1]) > lim:
            return self._hold(StepStatus.REJECTED_ACTION, q_meas)
        if not (math.isfinite(ox + oy + oz + tx + ty + table)
                and max(abs(ox), abs(oy), abs(oz), abs(tx), abs(ty), abs(table)) <= MAX_SCENE):
            return self._hold(StepStatus.REJECTED_SCENE, q_meas)

        changes = 0
        q_full = self._q_full
        q_full[self._arm_slice] = q_arm
        if q_grip is not None:
            q_full[self.robot.gripper_q_index] = q_grip
        if qd_arm is None:
            try:  # qd is estimated by differencing over scene.time
                time_ok = math.isfinite(float(scene.time))
            except (TypeError, ValueError):
                time_ok = False
            if not time_ok:
                raise InputError("scene.time", f"must be a finite time [s] when scene.qd is None, got {scene.time!r}")
            if self._prev_q is not None and scene.time > self._prev_t:
                qd_arm = (q_arm - self._prev_q) / (scene.time - self._prev_t)
            else:
                qd_arm = np.zeros(self.robot.n_arm)
            changes |= _VELOCITY_ESTIMATED
        self._prev_q, self._prev_t = q_meas, scene.time

        # -- kinematics (and the rest that depends on q only) -----------------------
        key = q_full.tolist()
        terms = self._state_terms if self._state_key == key else self._compute_state_terms(q_full, key)
        (ex, ey, ez), rot_ref, jac, llt, weights = terms
        p_eef = np.array((ex, ey, ez))  # the caller's own (Diagnostics keeps it)
        # -- the policy's action space, read into the canonical goal (core.interfaces) ------
        q_policy = None
        if reader.interface != "ee_delta_normalized":
            q_policy = reader.joint_target(a_raw, q_arm)
            a_raw = reader.canonical(a_raw, p_eef, rot_ref, q_full, q_policy)
            if a_raw is None:
                return self._hold(StepStatus.REJECTED_ACTION, q_meas)
            a_list = a_raw.tolist()
        a_canonical = a_raw
        d_obj = math.hypot(ox - ex, oy - ey) if scene_known else math.nan
        d_tgt = math.hypot(tx - ex, ty - ey) if scene_known else math.nan

        # -- noise-adaptive goal smoothing (actionground_adaptive, or smoothing.enabled) ----
        # Everything after it (Branch A, Branch B, the blend) refines the smoothed action;
        # the diagnostics keep the policy's own.
        a_policy = a_raw
        if self._smoother is not None:
            s0, s1, s2 = self._scale_list[:3]
            a_raw = self._smoother.filter(a_raw, (ex / s0, ey / s1, ez / s2))
            sx, sy, sz = a_raw[:3].tolist()  # (rotation and gripper pass the smoother as they are)
            if max(abs(sx - a_list[0]), abs(sy - a_list[1]), abs(sz - a_list[2])) > _EPS:
                changes |= _GOAL_SMOOTHED

        # The stages return their Change bits; plain tuples in and out (a step is ~30 us, and
        # building named records per step measurably added to it). Branch A's and B's bits are
        # proposals: the blend keeps those whose correction reached the refined action.
        if scene_known:
            phase, a_A, proposed = self._branch_a(a_raw, a_list, p_eef, q_grip, ox, oy, oz, tx, ty, table,
                                                  d_obj, d_tgt)
        else:
            # Phase-dependent: nothing to detect from. The last phase is reported, unchanged.
            phase = self.detector.phase if self.detector.phase is not None else Phase.APPROACH
            a_A, proposed = a_raw, 0
            changes |= _NO_SCENE
        w_z = 1.0  # the weight Branch A's dz reaches the blend with
        if self._el:
            a_phys, residual, residual_norm, we_residual, ch = self._branch_b(a_raw, a_A, jac, llt, weights, q_full,
                                                                              qd_arm, qd_grip, tau)
            if ch & _INERTIA_BLEND:
                w_z = float(weights[2])
                proposed |= _INERTIA_BLEND
            changes |= ch & ~_INERTIA_BLEND
        else:
            a_phys, residual, residual_norm, we_residual = a_A, None, None, None
        a, ch = self._blend(a_raw, a_phys, a_list, phase, scene_known, d_tgt, ex, ey, ez, tx, ty, ox, oy, oz,
                            proposed, w_z)
        changes |= ch
        hang = 0.0  # how far a held object hangs below the end effector [m]
        if scene_known and self._workspace is not None:
            act = self.config.action
            closed = (float(a[6]) - act.gripper_open) / (act.gripper_closed - act.gripper_open) > 0.5
            if closed and math.sqrt((ox - ex) ** 2 + (oy - ey) ** 2 + (oz - ez) ** 2) <= self._workspace[3]:
                hang = max(0.0, ez - oz)
        self.hang = hang
        if q_policy is not None and a[:6].tolist() == a_canonical[:6].tolist():
            # A joint policy's own target, no stage changed its goal: to the limiter as it is (no
            # IK round trip), clamped into the envelope, unless it leaves the workspace.
            target, status, ch = self._execute_joint_target(q_policy, q_full, q_meas, p_eef, table, hang)
        else:
            target, status, ch = self._execute(a, jac, llt, rot_ref, q_full, q_meas, p_eef, table, hang, q_policy)
        changes |= ch
        g = float(a[6])
        self._last_gripper = g
        diag = Diagnostics(phase, changes, a_policy, a_A, a_phys, weights, residual, residual_norm,
                           we_residual, d_obj, d_tgt, p_eef, (time.perf_counter() - t0) * 1e6)
        return StepResult(a, target, self._gripper_target(g), status, diag)

    # ------------------------------------------------------------------ the stages
    def _branch_a(self, a_raw: np.ndarray, a_list: list, p_eef: np.ndarray, q_grip: Optional[np.ndarray],
                  ox: float, oy: float, oz: float, tx: float, ty: float, table: float,
                  d_obj: float, d_tgt: float) -> tuple:
        """Branch A (scene known): the phase from the detector and the phase-corrected action
        a_A (7,); positions [m] in the base frame, d_obj / d_tgt the horizontal end-effector
        distances to object and target [m]. Returns (phase, a_A, changes)."""
        changes = 0
        if self.detector.grasp_mode:
            # What the gripper is executing (the last command sent; this step's raw one first).
            act = self.config.action
            g_cmd = self._last_gripper if self._last_gripper is not None else a_list[6]
            closing = (g_cmd - act.gripper_open) / (act.gripper_closed - act.gripper_open) > 0.5
            opening = float(q_grip[0]) if q_grip is not None and len(q_grip) else None
            phase = self.detector.detect(d_obj, d_tgt, oz, table, closing, opening, math.hypot(ox - tx, oy - ty))
        else:
            phase = self.detector.detect(d_obj, d_tgt, oz, table)
        if self._uses_branch_a:
            a_A, ch = self.correction.apply(phase, a_raw, p_eef, (ox, oy, oz), d_obj, d_tgt)
            changes |= ch
        else:
            a_A = a_raw
        return phase, a_A, changes

    def _branch_b(self, a_raw: np.ndarray, a_A: np.ndarray, jac: np.ndarray, llt, weights: np.ndarray,
                  q_full: np.ndarray, qd_arm: np.ndarray, qd_grip: Optional[np.ndarray],
                  tau: Optional[np.ndarray]) -> tuple:
        """Branch B (modes with it): the Euler-Lagrange residual of the raw action (with measured
        effort) and the inertia-weighted candidate a_phys (7,); jac, llt, weights from
        :class:`StateTerms`. Returns (a_phys, residual (n_arm,) [N m] or None, ||residual||,
        work-energy residual, changes); INERTIA_BLEND there says the weights were applied, the
        step keeps it only if the blended correction reached the refined action."""
        changes = 0
        residual = residual_norm = we_residual = None
        if tau is not None:
            arm = self._arm_slice
            model, data = self.oracle.model, self.oracle.data
            dt = self._dt
            dq_vla = jac.T.dot(llt.solve(a_raw[:6] * self._scale))
            # (numpy's elementwise arithmetic, in floats: fewer calls on (n_arm,) vectors)
            c = 2.0 / (dt * dt)
            qdd_full = self._qdd_full
            qdd_full[arm] = [(d - v * dt) * c for d, v in zip(dq_vla.tolist(), qd_arm.tolist())]
            qd_full = self._qd_full
            qd_full[arm] = qd_arm
            if qd_grip is not None:
                qd_full[self.robot.gripper_q_index] = qd_grip
            rnea = pin.rnea(model, data, q_full, qd_full, qdd_full)
            if type(arm) is slice:  # the leading coordinates: zip stops after the arm's
                residual = np.array([r - t for r, t in zip(rnea.tolist(), tau.tolist())])
            else:
                residual = rnea[arm] - tau
            residual_norm = math.sqrt(residual.dot(residual))
            we_residual = float(dq_vla.dot(residual))  # dynamics.work_energy_residual, inline
        else:
            changes |= _NO_EFFORT
        if self._gated and (residual_norm is None or residual_norm <= self._residual_eps):
            changes |= _GATED_OFF
            a_phys = a_A
        else:
            # a_phys = w a_A + (1 - w) a_raw, written as a_raw + w (a_A - a_raw).
            a_phys = a_raw + weights * (a_A - a_raw)
            changes |= _INERTIA_BLEND
        return a_phys, residual, residual_norm, we_residual, changes

    def _blend(self, a_raw: np.ndarray, a_phys: np.ndarray, a_list: list, phase: Phase, scene_known: bool,
               d_tgt: float, ex: float, ey: float, ez: float, tx: float, ty: float, ox: float, oy: float,
               oz: float, proposed: int, w_z: float) -> tuple:
        """The capped blend (or temporal's EMA, or baseline's pass-through), the adaptive
        mode's place guidance and the gripper override; (refined action (7,), changes).

        ``a_raw`` is this stage's input (the policy's action, goal-smoothed if on),
        ``proposed`` Branch A's and B's bits, ``w_z`` the weight Branch A's dz was blended with.
        A bit is set only when its stage moved the refined action by more than ``_EPS``
        (:data:`~actionground_ros.core.types.CHANGE_EPSILON`)."""
        cfg = self.config
        changes = 0
        if self._uses_branch_a:
            # a = (1 - c) a_raw + c a_phys: every component moves at most c of
            # the way from the raw action toward the physics candidate.
            a = a_raw + self._cap * (a_phys - a_raw)
            if proposed & ~_INERTIA_BLEND:  # (the weights alone, with no correction, change nothing)
                changes |= self._reached(proposed, (a - a_raw).tolist(), w_z)
        elif self._temporal:
            a = a_raw.copy()
            r0, r1, r2 = a_list_in = a_raw[:3].tolist()
            if self._temporal_ema is None:
                self._temporal_ema = a_list_in  # 3 floats (numpy's elementwise arithmetic, in floats)
            else:
                alpha = cfg.blend.temporal_alpha
                beta = 1.0 - alpha
                e0, e1, e2 = self._temporal_ema
                self._temporal_ema = [alpha * e0 + beta * r0, alpha * e1 + beta * r1, alpha * e2 + beta * r2]
            a[:3] = self._temporal_ema
            e0, e1, e2 = self._temporal_ema
            if max(abs(e0 - r0), abs(e1 - r1), abs(e2 - r2)) > _EPS:
                changes |= _TEMPORAL_EMA
        else:
            a = a_raw.copy()
        if (self._place_guidance and scene_known and (phase == Phase.TRANSPORT or phase == Phase.PLACE)
                and d_tgt < cfg.correction.place_guidance_radius and self._held(ex, ey, ez, ox, oy, oz, a_list[6])):
            cc = cfg.correction
            radius = cc.place_guidance_radius
            # What the phase says is wrong: the held object is near the target but the
            # policy aims beside it (a placement bias). Pull toward the true place point,
            # without a velocity jump: the pull fades in over the outer half of the radius
            # and never asks for a faster step than the policy's own (or, once the policy
            # has stopped, than place_guidance_step).
            beta = cc.place_guidance * min(1.0, 2.0 * (radius - d_tgt) / radius)
            inv = 1.0 / cfg.action.position_scale
            px = (tx + self._place_offset[0] - ex) * inv
            py = (ty + self._place_offset[1] - ey) * inv
            a0, a1 = float(a[0]), float(a[1])
            n, cap = math.hypot(px, py), max(math.hypot(a0, a1), cc.place_guidance_step)
            if n > cap:
                px, py = px * cap / n, py * cap / n
            g0 = (1.0 - beta) * a0 + beta * px
            g1 = (1.0 - beta) * a1 + beta * py
            a[0], a[1] = g0, g1
            if max(abs(g0 - a0), abs(g1 - a1)) > _EPS:
                changes |= _PLACE_GUIDANCE
        g_raw = a_list[6]
        if abs(g_raw) > self._gripper_override and a[6] != g_raw:
            # The raw gripper passes: the veto that moved it is refused (not in the action).
            if abs(float(a[6]) - g_raw) > _EPS:
                changes |= _GRIPPER_OVERRIDE
            changes &= ~_VETO
            a[6] = g_raw
        return a, changes

    def _reached(self, proposed: int, d: list, w_z: float) -> int:
        """The bits of ``proposed`` (Branch A's correction, Branch B's INERTIA_BLEND) whose
        correction reached the refined action: ``d`` = capped blend - its input, 7 floats.

        One phase correction acts per step, on the gripper (veto) or on the position: its bit is
        kept when that part of ``d`` exceeds ``_EPS``. In transport the lift bias (dz only,
        blended with cap * ``w_z``) and the EMA (the rest) are told apart. INERTIA_BLEND is kept
        with any of them (the weights let it through)."""
        eps = _EPS
        kept = 0
        if proposed & _VETO and abs(d[6]) > eps:
            kept = _VETO
        elif proposed & _GUIDANCE_DECEL:
            if max(abs(d[0]), abs(d[1]), abs(d[2])) > eps:
                kept = proposed & _GUIDANCE_DECEL
        elif proposed & (_LIFT | _EMA):
            lift = self._cap * w_z * self._lift_units if proposed & _LIFT else 0.0
            if abs(lift) > eps:
                kept = _LIFT
            if proposed & _EMA and max(abs(d[0]), abs(d[1]), abs(d[2] - lift)) > eps:
                kept |= _EMA
        if kept and proposed & _INERTIA_BLEND:
            kept |= _INERTIA_BLEND
        return kept

    def _held(self, ex: float, ey: float, ez: float, ox: float, oy: float, oz: float, g_raw: float) -> bool:
        """Whether the gripper holds the object (what place guidance needs): with
        lift_reference 'grasp' the phase detector's hold (commanded closed, fingers stopped on
        the object, the object lifted during this hold: :attr:`PhaseDetector.carrying`);
        otherwise the gripper commanded closed (the command it is executing: the last one sent,
        this step's raw ``g_raw`` first) and the object within ``phase.grasp_radius`` of the end
        effector's grasp point (3-D)."""
        if self.detector.grasp_mode:
            return self.detector.carrying
        g_open, g_span = self._grip_cmd
        g_cmd = self._last_gripper if self._last_gripper is not None else g_raw
        if not (g_cmd - g_open) / g_span > 0.5:
            return False
        dx, dy, dz = self._grasp_point_offset
        return math.dist((ex, ey, ez), (ox + dx, oy + dy, oz + dz)) < self._held_radius

    def prepare(self, q, joint_names: Optional[Sequence[str]] = None) -> None:
        """Compute ahead the part of the next :meth:`step` that depends on the
        configuration only: forward kinematics, the Jacobian and its damped
        factorisation, and in ``actionground_el`` M(q) and the Branch B weights.

        Optional: :meth:`step` computes these itself unless the last prepared
        configuration is exactly its ``scene.q``. A live node calls this when a
        joint state arrives, so that a policy action waits only for its own
        part (measured: about 60 % of a step). Implausible states are left to step.

        Args:
            q: Joint positions, as ``SceneState.q`` (model order unless
                ``joint_names`` is given).
            joint_names: As ``SceneState.joint_names``.

        Raises:
            InputError: as :meth:`step` for ``scene.q``.
        """
        names = joint_names
        layout, n_names = (None, 0) if names is None else (self._layout_index(names), len(names))
        q_arm, q_grip = self._read_vector("scene.q", q, layout, n_names)
        if not plausible(q_arm, MAX_Q) or (q_grip is not None and not plausible(q_grip, MAX_Q)):
            return
        # A copy: the step's own buffer keeps the gripper coordinates of the last step, which
        # an arm-only scene.q leaves as they are.
        q_full = self._q_full.copy()
        q_full[self._arm_slice] = q_arm
        if q_grip is not None:
            q_full[self.robot.gripper_q_index] = q_grip
        key = q_full.tolist()
        if self._state_key != key:
            self._compute_state_terms(q_full, key)

    # ------------------------------------------------------------------ helpers
    def _compute_state_terms(self, q_full: np.ndarray, key: list) -> "StateTerms":
        """The :class:`StateTerms` of configuration ``q_full``, kept under ``key``
        (``q_full.tolist()``)."""
        p_ref, rot_ref, jac_full = self.oracle.kinematics(q_full)
        xyz = tuple(p_ref.tolist())
        jac = jac_full[:, self._arm_slice]
        # One factorisation of J J^T + lambda^2 I serves the implied motion of
        # the raw action (Branch B) and the refined action's IK step.
        jjt = jac.dot(jac.T)  # (ndarray.dot: the same product as @, with less call overhead)
        jjt += self._damping_eye
        weights = None
        if self._el:
            weights = self._weights(pin.crba(self.oracle.model, self.oracle.data, q_full), jac, q_full)
        # Copies: the oracle's Data is overwritten by the next Pinocchio call; the Jacobian
        # contiguous (J^T v by ndarray.dot on it is J^T @ v, bit for bit, and cheaper).
        self._state_terms = StateTerms(xyz, rot_ref.copy(), np.array(jac), eigenpy.LLT(jjt), weights)
        self._state_key = key
        return self._state_terms

    def _weights(self, mass: np.ndarray, jac: np.ndarray, q_full: np.ndarray) -> np.ndarray:
        """Branch B weights w (7,) on the probability simplex."""
        blend = self.config.blend
        if blend.weighting == "constant":
            return self._const_w
        if blend.weighting == "inertia":
            # Paper Eq. inertia-weight: softmax over the first 7 generalised
            # coordinates, index-matched to the 7 action components (a heuristic).
            return softmax([1.0 / m for m in mass.diagonal()[:_N_ACTION].tolist()])
        arm = self._arm_slice
        m_arm = mass[arm, arm] if isinstance(arm, slice) else mass[np.ix_(arm, arm)]
        lam_diag = self.oracle.operational_space_inertia(q_full, jac, m_arm).diagonal()
        g_w = blend.lambda_gripper_weight
        w = np.empty(_N_ACTION)
        w[:6] = (1.0 - g_w) * softmax([1.0 / v for v in lam_diag.tolist()])
        w[6] = g_w
        return w

    def _gripper_target(self, g: float) -> Optional[float]:
        """Gripper coordinate [m] of command g, or None without a gripper."""
        if self._grip is None:
            return None
        g_open, g_span, closed, opened = self._grip
        frac = (g - g_open) / g_span
        frac = min(1.0, max(0.0, frac))
        return opened + frac * (closed - opened)

    def _hold(self, status: StepStatus, q_meas: Optional[np.ndarray]) -> StepResult:
        g = self._last_gripper if self._last_gripper is not None else self.config.action.gripper_open
        action = np.zeros(_N_ACTION)
        action[6] = g
        return StepResult(action=action, joint_target=self._hold_target(q_meas),
                          gripper_target=self._gripper_target(g), status=status, diagnostics=None)
