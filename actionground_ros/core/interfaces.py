"""The action spaces policies speak, read into the corrector's one canonical goal.

Every stage of the method (the phase detector, Branch A, the goal smoothing, the place guidance,
Branch B, the capped blend) is defined on a delta end-effector action in policy units: the
LIBERO / OpenVLA dialect ``[dx, dy, dz, droll, dpitch, dyaw, g]`` scaled by
``action.position_scale`` / ``rotation_scale``, the rotation a base-frame rotation vector. Each
interface is read into that form relative to the measured end-effector pose, so the same stages
refine every interface (docs/method.md, "Action interfaces"):

================== ===================================================== ==========================
``action.interface`` the policy's action                                  canonical goal
================== ===================================================== ==========================
ee_delta_normalized [dx..dyaw] in policy units, g (today's; the default)  itself
ee_delta            [dx, dy, dz] m, [drx, dry, drz] rad (rotation vector)  divided by the scales
ee_absolute         target pose in the base frame: [x, y, z] m, rotation   target minus measured pose
                    (``action.rotation_format``: rotvec, rpy or quaternion
                    [x, y, z, w]), g
joint_absolute      arm joint targets [rad] (model order), g               FK(targets) minus measured
joint_velocity      arm joint velocities [rad/s] (DROID), g                as joint_absolute of
                                                                           q + qd * policy_period
================== ===================================================== ==========================

A joint policy keeps its own targets: where no stage changed the goal the joint target is the
policy's (clamped into the envelope), with no IK round trip; a changed goal is solved by IK
seeded at the policy's target, so its redundancy and elbow choice are kept.
"""

from __future__ import annotations

import math
from typing import Optional, Sequence

import numpy as np
import pinocchio as pin

from .config import ACTION_INTERFACES, ROTATION_FORMATS  # noqa: F401 (re-exported: the values)
#: The interfaces whose actions are joint-space.
JOINT_INTERFACES = ("joint_absolute", "joint_velocity")

#: Beyond these magnitudes a value is corrupt, not an action: positions 100 m, angles and joint
#: targets 4 pi rad, joint velocities 100 rad/s (as the scene reader's bounds, core.scene_reader).
_MAX_POSITION, _MAX_ANGLE, _MAX_JOINT_VELOCITY = 100.0, 4.0 * math.pi, 100.0


def action_size(interface: str, rotation_format: str, n_arm: int) -> int:
    """Values of one action of ``interface``: the motion part, then the gripper."""
    if interface in JOINT_INTERFACES:
        return n_arm + 1
    if interface == "ee_absolute" and rotation_format == "quaternion":
        return 8
    return 7


def action_names(interface: str, rotation_format: str, arm_joint_names: Sequence[str]) -> tuple[str, ...]:
    """Names of an action's values, in order (a stamped chunk's ``joint_names``)."""
    if interface in JOINT_INTERFACES:
        return tuple(arm_joint_names) + ("gripper",)
    if interface == "ee_absolute":
        rot = {"rotvec": ("rx", "ry", "rz"), "rpy": ("roll", "pitch", "yaw"),
               "quaternion": ("qx", "qy", "qz", "qw")}[rotation_format]
        return ("x", "y", "z") + rot + ("gripper",)
    return ("dx", "dy", "dz", "droll", "dpitch", "dyaw", "gripper")


def rotation_of(values: np.ndarray, rotation_format: str) -> Optional[np.ndarray]:
    """The (3, 3) rotation of ``values`` (3 or 4 numbers) in ``rotation_format``; None when
    it is not a rotation (a quaternion of norm far from 1)."""
    if rotation_format == "rotvec":
        return pin.exp3(np.asarray(values, dtype=float))
    if rotation_format == "rpy":
        r, p, y = (float(v) for v in values)
        return pin.rpy.rpyToMatrix(r, p, y)
    x, y, z, w = (float(v) for v in values)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not 0.9 <= n <= 1.1:  # a quaternion that far from unit is not one (zeros, garbage)
        return None
    return pin.Quaternion(w / n, x / n, y / n, z / n).toRotationMatrix()


def pose_action(position, quaternion_xyzw, rotation_format: str, gripper: float) -> Optional[np.ndarray]:
    """An ``ee_absolute`` action of a pose (position [m] (3,), unit quaternion [x, y, z, w]) in
    ``rotation_format``, then ``gripper``; None when the quaternion is not one."""
    r = rotation_of(quaternion_xyzw, "quaternion")
    if r is None:
        return None
    if rotation_format == "quaternion":
        q = np.asarray(quaternion_xyzw, dtype=float)
        rot = q / np.linalg.norm(q)
    elif rotation_format == "rpy":
        rot = pin.rpy.matrixToRpy(r)
    else:
        rot = pin.log3(r)
    return np.concatenate([np.asarray(position, dtype=float), rot, [float(gripper)]])


class ActionReader:
    """Reads one interface's actions into the canonical goal, for one robot.

    Args:
        interface: ``action.interface``.
        rotation_format: ``action.rotation_format``.
        robot: The :class:`~actionground_ros.core.robot.RobotModel`.
        position_scale, rotation_scale: ``action.position_scale`` / ``rotation_scale``.
        policy_period: ``action.policy_period`` [s] (``joint_velocity``).
    """

    def __init__(self, interface: str, rotation_format: str, robot, position_scale: float,
                 rotation_scale: float, policy_period: float):
        self.interface = interface
        self.rotation_format = rotation_format
        self.robot = robot
        self.size = action_size(interface, rotation_format, robot.n_arm)
        self.names = action_names(interface, rotation_format, robot.arm_joint_names)
        self.joint = interface in JOINT_INTERFACES
        self._ps, self._rs, self._dt = float(position_scale), float(rotation_scale), float(policy_period)
        # Forward kinematics of a joint policy's target, on Data of its own (the step's
        # kinematics are views into the oracle's Data, cached for prepare()).
        self._data = robot.model.createData()

    def plausible(self, a: np.ndarray) -> bool:
        """Finite and of a magnitude an action of this interface can have (the gripper value is
        judged by ``action.max_abs_action`` like every interface's)."""
        if not np.all(np.isfinite(a)):
            return False
        m = a[:-1]
        if self.interface == "joint_absolute":
            return bool(np.all(np.abs(m) <= _MAX_ANGLE))
        if self.interface == "joint_velocity":
            return bool(np.all(np.abs(m) <= _MAX_JOINT_VELOCITY))
        if self.interface == "ee_absolute":
            return bool(np.all(np.abs(m[:3]) <= _MAX_POSITION) and np.all(np.abs(m[3:]) <= _MAX_ANGLE))
        if self.interface == "ee_delta":
            return bool(np.all(np.abs(m[:3]) <= _MAX_POSITION) and np.all(np.abs(m[3:]) <= _MAX_ANGLE))
        return True

    def align(self, a: np.ndarray, ref: np.ndarray) -> np.ndarray:
        """``a`` with its rotation written as the representation of the same rotation nearest
        ``ref``'s (both actions of this interface): rpy angles and a rotation vector's angle
        shifted by whole turns (rpy also its second form, (r + pi, pi - p, y + pi)), a
        quaternion's sign flipped. Every other value, and every other interface, as it is.

        Blending two chunks' actions (``chunk_seam`` ensemble, crossfade, carry) averages their
        numbers: a tool pointing down is roll +pi or -pi, a rotation vector of angle ~pi either
        way round, and the mean of the two forms of one orientation is a rotation half a turn
        from it (an attack on dcf8770: the Panda's commanded tool turned 3.14 rad at a seam of
        two chunks asking for the same, still pose). Aligned first, the mean is the mean of the
        rotations."""
        if self.interface != "ee_absolute":
            return a
        out = np.array(a, dtype=float)
        r, r0 = out[3:-1], np.asarray(ref, dtype=float)[3:-1]
        two_pi = 2.0 * math.pi
        if self.rotation_format == "quaternion":
            if float(np.dot(r, r0)) < 0.0:
                out[3:-1] = -r
            return out
        if self.rotation_format == "rpy":
            best = None
            for cand in (r, np.array([r[0] + math.pi, math.pi - r[1], r[2] + math.pi])):
                cand = cand + two_pi * np.round((r0 - cand) / two_pi)
                err = float(np.max(np.abs(cand - r0)))
                if best is None or err < best[0]:
                    best = (err, cand)
            out[3:-1] = best[1]
            return out
        angle = float(np.linalg.norm(r))
        if angle < 1e-12:
            return out
        axis = r / angle
        # The same rotation is (angle + 2 pi k) about axis: the k nearest ref along the axis.
        k = round((float(np.dot(r0, axis)) - angle) / two_pi)
        out[3:-1] = (angle + two_pi * k) * axis
        return out

    def joint_target(self, a: np.ndarray, q_arm: np.ndarray) -> Optional[np.ndarray]:
        """A joint policy's own target [rad], (n_arm,) (None for the end-effector interfaces)."""
        if self.interface == "joint_absolute":
            return np.array(a[:-1], dtype=float)
        if self.interface == "joint_velocity":
            return q_arm + np.asarray(a[:-1], dtype=float) * self._dt
        return None

    def canonical(self, a: np.ndarray, p_eef: np.ndarray, rot: np.ndarray, q_full: np.ndarray,
                  q_target: Optional[np.ndarray]) -> Optional[np.ndarray]:
        """The canonical 7-D goal (policy units) of action ``a`` at the measured pose
        (``p_eef`` [m], ``rot`` (3, 3)) and configuration ``q_full``; ``q_target`` a joint
        policy's target. None: ``a`` names no pose (a quaternion that is not one)."""
        out = np.empty(7)
        out[6] = a[-1]
        if self.interface == "ee_delta_normalized":
            out[:6] = a[:6]
            return out
        if self.interface == "ee_delta":
            out[:3] = np.asarray(a[:3]) / self._ps
            out[3:6] = np.asarray(a[3:6]) / self._rs
            return out
        if self.joint:
            q = q_full.copy()
            q[self.robot.arm_q_index] = q_target
            pin.forwardKinematics(self.robot.model, self._data, q)
            pose = pin.updateFramePlacement(self.robot.model, self._data, self.robot.ee_frame_id)
            p_goal, r_goal = pose.translation, pose.rotation
        else:
            p_goal = np.asarray(a[:3], dtype=float)
            r_goal = rotation_of(a[3:-1], self.rotation_format)
            if r_goal is None:
                return None
        out[:3] = (p_goal - p_eef) / self._ps
        out[3:6] = pin.log3(r_goal @ rot.T) / self._rs
        return out
