"""The execution layer: a refined delta pose, or a joint policy's target, to an arm joint target.

The last of the corrector's stages (:class:`~actionground_ros.core.corrector.ActionGroundCorrector`
calls it once per step with the refined action and the configuration's terms). In order:

- with ``execution.orientation_reference: goal`` (delta interfaces), the step's rotation taken
  from the previous step's orientation goal instead of the measured orientation, so tracking
  errors do not add up in the tool's orientation (:meth:`ExecutionLayer._rotation_toward_goal`);
- the speed clamp: an over-large Cartesian step is scaled to ``execution.max_linear_speed`` /
  ``max_angular_speed`` times ``action.policy_period``, direction kept (translation and rotation
  apart);
- the workspace guard (``workspace.*``): the step's end-effector goal clamped into the box and
  above the table plane (plus a held object's hang), the clamped step within the speed limit;
- damped least squares from the measured q (the factorisation the step shares with Branch B),
  ``execution.ik_iterations`` of them;
- the continuity guard: a joint step over ``execution.max_joint_step`` is scaled down by scaling
  the Cartesian step (it holds only where even a small step does not fit);
- the position envelope, then the speed clamp again (cutting a joint at its limit releases the
  motion the others were cancelling), then the workspace check of the target by forward
  kinematics (the clamp moves the tool point too).

A joint policy (``joint_absolute`` / ``joint_velocity``) keeps its own target where no stage
changed its goal (:meth:`ExecutionLayer.execute_joint_target`, no IK round trip); a changed goal
is solved by IK seeded at that target (its redundancy and elbow choice kept). Either way the joint
step from the measured joints is at most ``max_joint_step`` and its line is checked against the
workspace (the streamer moves each joint on its own: a far target given whole was followed
through the table).

Every path ends in the envelope, or in a hold (:meth:`ExecutionLayer.hold_target`: the last
target, else the measured q clamped); the executed target is kept as the next hold.
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np
import pinocchio as pin

from .config import CorrectorConfig
from .dynamics import DynamicsOracle
from .ik import solve_ik
from .limits import LimitEnvelope
from .robot import RobotModel
from .types import Change, StepStatus

# Plain ints on the hot path (enum.IntFlag arithmetic costs microseconds).
_POSITION_LIMIT = int(Change.POSITION_LIMIT)
_SPEED_CLAMPED = int(Change.SPEED_CLAMPED)
_WORKSPACE_CLAMPED = int(Change.WORKSPACE_CLAMPED)
_JOINT_STEP_SCALED = int(Change.JOINT_STEP_SCALED)

#: The continuity guard scales a step to this fraction of the exact fit: rounding, and
#: the iterated IK's nonlinearity, then rarely push it back over max_joint_step.
_FIT_MARGIN = 0.99
#: Bisections after the iterated IK's scaled step still does not fit (bounds the cost
#: of a step: each one is another ik_iterations - 1 DLS steps).
_FIT_BISECTIONS = 4
#: A joint policy's step is checked against the workspace at points this far apart along its
#: line [rad] (the largest joint's motion between two).
_SEGMENT_SAMPLE = 0.1


def _peak(dq: np.ndarray) -> float:
    """Largest |dq_i| of a joint step [rad]."""
    values = dq.tolist()
    return max(max(values), -min(values))


class ExecutionLayer:
    """The corrector's execution layer for one robot; :meth:`configure` per config,
    :meth:`reset` per episode (it keeps the last executed target, the hold).

    Args:
        robot: The robot (:class:`RobotModel`).
        oracle: Its :class:`DynamicsOracle` (the iterated and the seeded IK run on it).
    """

    def __init__(self, robot: RobotModel, oracle: DynamicsOracle):
        self.robot = robot
        self.oracle = oracle
        # The guard's own check of a target by forward kinematics, on Data of its own (the
        # step's kinematics are views into the oracle's, cached for prepare()).
        self._ws_data = robot.model.createData()
        self.last_target: Optional[np.ndarray] = None
        #: ``execution.orientation_reference: goal``: the orientation goal [rotation matrix (3, 3),
        #: base frame] the last executed step commanded, None until a step has (or after a hold).
        self.rotation_goal: Optional[np.ndarray] = None
        #: Times the held orientation goal was re-anchored at the measured orientation.
        self.reanchored = 0

    def configure(self, config: CorrectorConfig, envelope: LimitEnvelope, arm_slice) -> None:
        """Read a validated config and the envelope the targets are clamped into; ``arm_slice``
        the arm's coordinates in q (a slice where they lead). Keeps the last target."""
        ex, act, ws = config.execution, config.action, config.workspace
        self._ex = ex
        self._scale_list = [float(act.position_scale)] * 3 + [float(act.rotation_scale)] * 3
        self._max_lin = ex.max_linear_speed * act.policy_period
        self._max_ang = ex.max_angular_speed * act.policy_period
        #: (box_min (3,), box_max (3,) [m], table_margin [m], held_radius [m]), None when off.
        self.workspace = (None if not ws.enabled else
                          (np.asarray(ws.box_min, dtype=float), np.asarray(ws.box_max, dtype=float),
                           ws.table_margin, ws.held_radius))
        self._ws_lo = None if not ws.enabled else tuple(float(v) for v in ws.box_min)
        self._ws_hi = None if not ws.enabled else tuple(float(v) for v in ws.box_max)
        # Scalars of the hot path, read once per configuration (the config is frozen).
        self._ik_iterations, self._max_joint_step = ex.ik_iterations, ex.max_joint_step
        self._lo = envelope.lower
        self._hi = envelope.upper
        self._arm_slice = arm_slice
        # The orientation goal is held for the delta interfaces only: an absolute pose or joint
        # target already names its orientation, relative to nothing that could drift.
        self._hold_rotation = (ex.orientation_reference == "goal"
                               and act.interface in ("ee_delta_normalized", "ee_delta"))
        self._reanchor = float(ex.orientation_reanchor)
        self.rotation_goal = None

    def reset(self) -> None:
        """A new episode: no last target (a hold is the measured q, clamped), no orientation goal."""
        self.last_target = None
        self.rotation_goal = None

    def execute(self, a: np.ndarray, jac: np.ndarray, llt, rot_ref: np.ndarray, q_full: np.ndarray,
                q_meas: np.ndarray, p_eef: np.ndarray, table: float = 0.0, hang: float = 0.0,
                q_policy: Optional[np.ndarray] = None) -> tuple:
        """Execution: the refined delta pose to a joint target inside the envelope (speed
        limits, the workspace guard, DLS IK, continuity guard, position clamp); (target
        (n_arm,) [rad] or None, status, changes). ``table`` is the table plane's height [m],
        ``hang`` how far a held object hangs below the end effector [m]."""
        changes = 0
        # Scalars up to the IK (numpy's calls on (3,) and (6,) arrays cost more than the
        # arithmetic; the operations are the same IEEE ones, so the values are numpy's).
        s0, s1, s2, s3, s4, s5 = self._scale_list
        a0, a1, a2, a3, a4, a5 = a.tolist()[:6]
        x0, x1, x2, x3, x4, x5 = a0 * s0, a1 * s1, a2 * s2, a3 * s3, a4 * s4, a5 * s5
        if self._hold_rotation:
            x3, x4, x5 = self._rotation_toward_goal(x3, x4, x5, rot_ref)
        # Over-large steps are scaled, direction kept (translation and rotation apart).
        lin = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
        ang = math.sqrt(x3 * x3 + x4 * x4 + x5 * x5)
        if lin > self._max_lin:
            c = self._max_lin / lin
            x0, x1, x2 = x0 * c, x1 * c, x2 * c
            changes |= _SPEED_CLAMPED
        if ang > self._max_ang:
            c = self._max_ang / ang
            x3, x4, x5 = x3 * c, x4 * c, x5 * c
            changes |= _SPEED_CLAMPED
        px, py, pz = p_eef.tolist()
        if self.workspace is not None:
            x0, x1, x2, ch = self._guard_workspace(x0, x1, x2, px, py, pz, table, hang)
            changes |= ch
        dx = np.array((x0, x1, x2, x3, x4, x5))
        if q_policy is not None and not changes & _SPEED_CLAMPED:
            return self._execute_seeded(q_policy, dx, rot_ref, q_full, q_meas, p_eef, table, hang, changes)
        if self._hold_rotation:
            # What this step commands is the next step's reference (the clamps included, so
            # the goal never runs ahead of a command); a hold below drops it.
            self.rotation_goal = pin.exp3(dx[3:]) @ rot_ref
        dq_lin = dq = jac.T.dot(llt.solve(dx))
        if self._ik_iterations > 1:
            dq = self._iterated_step(q_full, dq_lin, p_eef, rot_ref, dx)
        status = StepStatus.OK
        dq_list = dq.tolist()
        peak = max(max(dq_list), -min(dq_list))
        if not peak <= self._max_joint_step:  # (a NaN peak takes this branch too)
            # The continuity guard: a policy that keeps asking for more than the arm can
            # take in one step must still make progress (holding instead was a livelock:
            # the same state, the same action, the same hold), so the step is scaled.
            dq = self._fit_joint_step(dx, dq_lin, dq, peak, q_full, p_eef, rot_ref)
            if dq is not None:
                changes |= _JOINT_STEP_SCALED
                dq_list = dq.tolist()
        if dq is None:
            status = StepStatus.HOLD_JOINT_JUMP
            target = self.hold_target(q_meas)
            self.rotation_goal = None
        else:
            raw_target = q_meas + dq
            target = np.minimum(np.maximum(raw_target, self._lo), self._hi)
            if target.tolist() != raw_target.tolist():
                changes |= _POSITION_LIMIT
                target, ch = self._respeed(target, q_meas, jac)
                changes |= ch
            if self.workspace is not None:
                # (after the position clamp, which moves the tool point too)
                guarded = self._keep_in_workspace(target, q_meas, q_full, p_eef, dx, table, hang,
                                                  goal=(px + x0, py + x1, pz + x2, x0, x1, x2))
                if guarded is not target:
                    target, changes = guarded, changes | _WORKSPACE_CLAMPED
            self.last_target = target
        return target, status, changes

    def execute_joint_target(self, q_policy: np.ndarray, q_full: np.ndarray, q_meas: np.ndarray,
                             p_eef: np.ndarray, table: float, hang: float) -> tuple:
        """A joint policy's unchanged target: clamped into the envelope (counted
        POSITION_LIMIT), at most ``max_joint_step`` from the measured joints (a farther one is
        approached one such step per action, JOINT_STEP_SCALED), its line checked against the
        workspace (pulled back toward the measured position where its tool point leaves it).
        (target, status, changes)."""
        changes = 0
        target = np.minimum(np.maximum(q_policy, self._lo), self._hi)
        if target.tolist() != q_policy.tolist():
            changes |= _POSITION_LIMIT
        target, ch = self._joint_step_clamp(target, q_meas)
        changes |= ch
        if self.workspace is not None:
            dx = np.zeros(6)  # the goal is the target itself: always checked by forward kinematics
            guarded = self._keep_in_workspace(target, q_meas, q_full, p_eef, dx, table, hang, always=True)
            if guarded is not target:
                target, changes = guarded, changes | _WORKSPACE_CLAMPED
        self.last_target = target
        return target, StepStatus.OK, changes

    def _execute_seeded(self, q_policy: np.ndarray, dx: np.ndarray, rot_ref: np.ndarray, q_full: np.ndarray,
                        q_meas: np.ndarray, p_eef: np.ndarray, table: float, hang: float, changes: int) -> tuple:
        """A joint policy's refined goal (``p_eef + dx``, within a step's reach): IK seeded at the
        policy's own target, so its redundancy and elbow choice are kept. A solution farther than
        ``max_joint_step`` from that target on any joint left its IK branch: refused (hold), never
        executed. (target, status, changes)."""
        ex = self._ex
        arm = self._arm_slice
        q_start = q_full.copy()
        q_start[arm] = q_policy
        q_goal = solve_ik(self.oracle, q_start, p_eef + dx[:3], pin.exp3(dx[3:]) @ rot_ref,
                          ex.ik_damping, max(ex.ik_iterations, 10), bounds=(self._lo, self._hi))
        solved = q_goal[arm]
        if not np.all(np.isfinite(solved)) or float(np.max(np.abs(solved - q_policy))) > self._max_joint_step:
            return self.hold_target(q_meas), StepStatus.HOLD_JOINT_JUMP, changes
        target = np.minimum(np.maximum(solved, self._lo), self._hi)
        # (the policy's target, and so the seeded solution, may be far from the measured joints:
        # another elbow of the same tool point)
        target, ch = self._joint_step_clamp(target, q_meas)
        changes |= ch
        if self.workspace is not None:
            guarded = self._keep_in_workspace(target, q_meas, q_full, p_eef, dx, table, hang,
                                              always=bool(ch))
            if guarded is not target:
                target, changes = guarded, changes | _WORKSPACE_CLAMPED
        self.last_target = target
        return target, StepStatus.OK, changes

    def _joint_step_clamp(self, target: np.ndarray, q_meas: np.ndarray) -> tuple:
        """The continuity guard on a joint policy's target: the joint step ``target - q_meas``
        scaled (direction kept) so that no joint moves more than ``execution.max_joint_step``
        per policy step, as an end-effector step is. The workspace check judges a step's line
        (:meth:`_keep_in_workspace`); a far target was one step whose line was never looked at
        between its ends, and the streamer limits each joint on its own (the short moves
        first): an attack drove the Panda's tool point 5.4 cm below the table toward a target
        15 cm above it (the Piper's 0.5 cm). A far target is now approached one checked step per
        policy action, as a far ee_absolute target is. (target, changes)."""
        dq = target - q_meas
        peak = _peak(dq)
        if not peak > self._max_joint_step:  # (target and q_meas are finite: no NaN here)
            return target, 0
        return (np.minimum(np.maximum(q_meas + dq * (self._max_joint_step / peak), self._lo), self._hi),
                _JOINT_STEP_SCALED)


    def _rotation_toward_goal(self, x3: float, x4: float, x5: float, rot_ref: np.ndarray) -> tuple:
        """``orientation_reference: goal``: the step's rotation vector [rad] (base frame) from the
        measured orientation ``rot_ref`` to the policy's rotation ``(x3, x4, x5)`` applied to the
        held goal instead of to ``rot_ref``.

        Why: a delta action's rotation is relative to where the tool is, and the arm never ends a
        policy step exactly on its target (the streamer's per-joint profiles, contact, the
        clamps), so with the measured orientation as the reference each step's tracking error is
        accepted as the new orientation: a policy that commands no rotation saw its tool turn
        0.35 rad (median, clean, MuJoCo Piper scene) over an episode, and winding the Piper's
        joints 4 and 6 into their limits stalled episodes. The measured orientation is used
        (and the goal re-anchored at it) when there is no goal yet or the gap exceeds
        ``orientation_reanchor``: a wrist that is blocked or pushed is not fought without end.
        """
        goal = self.rotation_goal
        if goal is None:
            return x3, x4, x5
        gap = pin.log3(goal @ rot_ref.T)
        g0, g1, g2 = gap.tolist()
        if g0 * g0 + g1 * g1 + g2 * g2 > self._reanchor * self._reanchor:
            self.reanchored += 1
            return x3, x4, x5
        if x3 == 0.0 and x4 == 0.0 and x5 == 0.0:
            return g0, g1, g2
        w = pin.log3(pin.exp3(np.array((x3, x4, x5))) @ goal @ rot_ref.T)
        return tuple(w.tolist())

    def _respeed(self, target: np.ndarray, q_meas: np.ndarray, jac: np.ndarray) -> tuple:
        """The speed clamp again after the position clamp: cutting one joint at its limit
        releases the motion the other joints were cancelling, and the tool point then moves
        faster than the step was clamped to (found in LIBERO: 1.56x; random steps near a limit:
        up to 6x by forward kinematics). The clamped joint step is scaled toward ``q_meas``
        until its end-effector motion (by the step's Jacobian) is within the speed limits.
        (target, changes)."""
        dq = target - q_meas
        v = jac.dot(dq)
        v0, v1, v2, v3, v4, v5 = v.tolist()
        lin = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        ang = math.sqrt(v3 * v3 + v4 * v4 + v5 * v5)
        s = 1.0
        if lin > self._max_lin:
            s = self._max_lin / lin
        if ang > self._max_ang:
            s = min(s, self._max_ang / ang)
        if s >= 1.0:
            return target, 0
        return np.minimum(np.maximum(q_meas + s * dq, self._lo), self._hi), _SPEED_CLAMPED

    def _guard_workspace(self, x0: float, x1: float, x2: float, px: float, py: float, pz: float,
                         table: float, hang: float) -> tuple:
        """Keep the step's end-effector goal ``p_eef + dx[:3]`` inside the workspace box and
        ``table_margin`` above the table plane (plus ``hang`` while an object is held, so the
        object stays above it too). Whatever asked for the motion
        (the policy, a phase correction, guidance toward a reported pose), the goal is clamped
        here, after the speed clamp, and the clamped step keeps the speed limit. An end
        effector already outside is moved back inside at most at the speed limit. The continuity
        guard scales the step toward ``p_eef`` (inside when ``p_eef`` is), and the IK's
        linearisation error over one step (second order, sub-millimetre) is what the margin
        is for. ``x0, x1, x2`` is the step's translation [m], ``px, py, pz`` the end effector's
        position [m]. Returns the translation (3 floats) and the Change bits."""
        lo, hi, margin = self._ws_lo, self._ws_hi, self.workspace[2]
        floor = table + margin + hang
        changed = 0
        low, high = lo[0], hi[0]
        goal = px + x0
        if goal < low:
            x0, changed = low - px, _WORKSPACE_CLAMPED
        elif goal > high:
            x0, changed = high - px, _WORKSPACE_CLAMPED
        low, high = lo[1], hi[1]
        goal = py + x1
        if goal < low:
            x1, changed = low - py, _WORKSPACE_CLAMPED
        elif goal > high:
            x1, changed = high - py, _WORKSPACE_CLAMPED
        low, high = max(lo[2], floor), max(hi[2], floor)
        goal = pz + x2
        if goal < low:
            x2, changed = low - pz, _WORKSPACE_CLAMPED
        elif goal > high:
            x2, changed = high - pz, _WORKSPACE_CLAMPED
        if changed:
            # Outside already (the IK's error of the last step, a start outside): the way back in
            # keeps the speed limit.
            lin = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
            if lin > self._max_lin:
                c = self._max_lin / lin
                x0, x1, x2 = x0 * c, x1 * c, x2 * c
        return x0, x1, x2, changed

    def _keep_in_workspace(self, target: np.ndarray, q_meas: np.ndarray, q_full: np.ndarray, p_eef: np.ndarray,
                           dx: np.ndarray, table: float, hang: float, always: bool = False,
                           goal: Optional[tuple] = None) -> np.ndarray:
        """The joint target checked by forward kinematics where the step's goal comes near the
        workspace boundary: one linearised step of a few centimetres lands centimetres off near
        a singularity, and the position clamp moves the tool point too (the Piper stretched
        upward overshot box_max by 3.3 cm). A target whose tool point lands outside by more
        than 1 mm (and farther out than it is now) is moved halfway back to ``q_meas``, up to
        four times, then the measured position is the target. Far from the boundary, no cost.
        ``goal``: the step's goal and translation as floats (gx, gy, gz, dx, dy, dz) [m], if
        the caller has them."""
        lo, hi, margin = self._ws_lo, self._ws_hi, self.workspace[2]
        if not always:
            # Scalars: this runs on every step of every mode (numpy on (3,) cost ~10 us here).
            if goal is None:
                x0, x1, x2 = dx[:3].tolist()
                px, py, pz = p_eef.tolist()
                gx, gy, gz = px + x0, py + x1, pz + x2
            else:
                gx, gy, gz, x0, x1, x2 = goal
            lz = max(lo[2], table + margin + hang)
            reach = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2) + 0.01
            if min(gx - lo[0], gy - lo[1], gz - lz, max(hi[0], lo[0]) - gx, max(hi[1], lo[1]) - gy,
                   max(hi[2], lz) - gz) > reach:
                return target
        l0, l1, l2 = lo[0], lo[1], max(lo[2], table + margin + hang)
        h0, h1, h2 = max(hi[0], l0), max(hi[1], l1), max(hi[2], l2)
        px, py, pz = p_eef.tolist()
        # How far outside the box the target's tool point may land: 1 mm, or as far as the end
        # effector is now (the largest of the six distances, <= 0 inside).
        tolerated = max(1e-3, max(l0 - px, l1 - py, l2 - pz, px - h0, py - h1, pz - h2))
        model, data, fid = self.robot.model, self._ws_data, self.robot.ee_frame_id
        q = q_full.copy()
        arm = self._arm_slice
        for _ in range(5):
            # A joint policy's step may be up to max_joint_step: its line is checked at points
            # _SEGMENT_SAMPLE rad apart, not only at its end (a step from IK is short).
            dq = target - q_meas
            samples = max(1, math.ceil(_peak(dq) / _SEGMENT_SAMPLE)) if always else 1
            for k in range(1, samples + 1):
                q[arm] = target if k == samples else q_meas + (k / samples) * dq
                pin.forwardKinematics(model, data, q)
                px, py, pz = pin.updateFramePlacement(model, data, fid).translation.tolist()
                if max(l0 - px, l1 - py, l2 - pz, px - h0, py - h1, pz - h2) > tolerated:
                    break
            else:
                return target
            target = np.minimum(np.maximum(q_meas + 0.5 * (target - q_meas), self._lo), self._hi)
        return np.minimum(np.maximum(q_meas, self._lo), self._hi)

    def _iterated_step(self, q_full: np.ndarray, dq_lin: np.ndarray, p_eef: np.ndarray,
                       rot_ref: np.ndarray, dx: np.ndarray) -> np.ndarray:
        """Arm joint step (n_arm,) [rad] of ``ik_iterations`` DLS steps from the measured
        ``q_full`` toward the pose moved by ``dx`` (6,): the first is the linear step
        ``dq_lin`` (already solved with the step's factorisation), the rest :func:`solve_ik`."""
        ex = self._ex
        arm = self._arm_slice
        q_start = q_full.copy()
        q_start[arm] += dq_lin
        q_goal = solve_ik(self.oracle, q_start, p_eef + dx[:3], pin.exp3(dx[3:]) @ rot_ref,
                          ex.ik_damping, ex.ik_iterations - 1)
        return q_goal[arm] - q_full[arm]

    def _fit_joint_step(self, dx: np.ndarray, dq_lin: np.ndarray, dq: np.ndarray, peak: float,
                        q_full: np.ndarray, p_eef: np.ndarray, rot_ref: np.ndarray) -> Optional[np.ndarray]:
        """The continuity guard: the joint step of the Cartesian step ``s dx`` (translation
        and rotation together, direction kept) for the largest fraction s found with
        every |dq_i| <= ``execution.max_joint_step``, or None (hold).

        Args:
            dx: Cartesian step asked for (6,): position [m], rotation vector [rad].
            dq_lin: Its single DLS step (n_arm,) [rad] (linear in dx).
            dq: Its executed joint step (n_arm,) [rad] (``dq_lin`` or the iterated one).
            peak: max |dq_i| [rad], above max_joint_step.
            q_full, p_eef, rot_ref: The measured configuration and its end-effector pose.

        Returns:
            The scaled joint step (n_arm,) [rad]; None when it fits only below
            ``execution.min_step_fraction`` of dx (near a singularity even a small
            Cartesian step needs a large joint motion) or, iterated, not at any
            fraction tried (the iterated IK left the arm's branch).
        """
        ex = self._ex
        max_step, s_min = ex.max_joint_step, ex.min_step_fraction
        # The single DLS step is linear in dx, so this fraction fits (to the margin).
        s = _FIT_MARGIN * max_step / peak
        if not s >= s_min:  # (a NaN or infinite step fails too)
            return None
        if ex.ik_iterations == 1:
            return dq * s
        # Iterated, the step is nonlinear in dx: the linear estimate first; if that still
        # does not fit, bisect below it, keeping the largest fraction that fits.
        lo, hi, best = 0.0, s, None
        for attempt in range(1 + _FIT_BISECTIONS):
            trial = s if attempt == 0 else 0.5 * (lo + hi)
            if trial < s_min:
                break
            dq_trial = self._iterated_step(q_full, dq_lin * trial, p_eef, rot_ref, dx * trial)
            if _peak(dq_trial) <= max_step:
                if attempt == 0:
                    return dq_trial
                lo, best = trial, dq_trial
            else:
                hi = trial
        return best

    def hold_target(self, q_meas: Optional[np.ndarray]) -> Optional[np.ndarray]:
        """The target of a hold [rad] (n_arm,): the last executed one, else ``q_meas`` clamped into
        the envelope (None without either: a state was rejected before any step)."""
        if self.last_target is not None:
            return self.last_target
        if q_meas is None:
            return None
        return np.minimum(np.maximum(q_meas, self._lo), self._hi)
