"""The stand-in policies' actions in every action space a real policy speaks (issue 18).

The scripted expert (and a replayed stream) plans in the default dialect, ``ee_delta_normalized``:
``[dx, dy, dz, droll, dpitch, dyaw, g]`` in policy units. :class:`ActionConverter` writes that
action, at the measured state it was planned from, as an exact conversion into each
``action.interface`` (:mod:`actionground_ros.core.interfaces` reads them back):

==================== ========================================================================
``ee_delta_normalized`` the action itself
``ee_delta``         ``[dx, dy, dz] * position_scale`` [m], ``[drx, dry, drz] * rotation_scale``
                     [rad] (rotation vector, base axes)
``ee_absolute``      the goal pose in the base frame: TCP position + the position delta, rotation
                     ``exp3(drot) @ R_tcp`` written in ``rotation_format`` (rotvec, rpy, or
                     quaternion ``[x, y, z, w]`` with ``w >= 0``)
``joint_absolute``   the IK of that goal as the corrector's execution computes it for the
                     normalized action: the speed clamp (``execution.max_linear_speed`` /
                     ``max_angular_speed`` times the policy period, direction kept), then one
                     damped least-squares step (``execution.ik_damping``) from the measured q
``joint_velocity``   ``(joint_absolute's target - q) / policy_period`` [rad/s]
==================== ========================================================================

each followed by the gripper value unchanged. So a corrector in mode ``baseline`` reading the
converted action executes the same joint target as from the normalized one (``joint_absolute``:
exactly the same, since baseline passes a joint policy's target through; the rest within
rounding). Not mirrored for the joint interfaces: the workspace guard and the continuity guard
(they change the normalized action's target only at the workspace's edge or near a singularity,
where a joint policy's target is the corrector's to clamp), and ``execution.ik_iterations > 1``.

Failure injection (``FailureModes``: noise, biases, drift) acts in the expert's normalized space,
before this conversion: ``noise=0.2`` is 0.2 policy units of XY noise in every interface.

ROS-free (numpy, Pinocchio); the stand-in node and the fast harness both use it.
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np
import pinocchio as pin

from ..core.dynamics import DynamicsOracle
from ..core.ik import dls_step
from ..core.interfaces import action_names, action_size
from ..core.config import ACTION_INTERFACES, ROTATION_FORMATS, CorrectorConfig, ExecutionConfig

_EXECUTION = ExecutionConfig()


def format_rotation(rot: np.ndarray, rotation_format: str) -> np.ndarray:
    """The rotation matrix ``rot`` (3, 3) as ``rotation_format`` values: rotvec (3), rpy (3,
    roll-pitch-yaw, fixed axes x-y-z) or quaternion [x, y, z, w] (4, ``w >= 0``)."""
    if rotation_format == "rotvec":
        return np.asarray(pin.log3(rot), dtype=float)
    if rotation_format == "rpy":
        return np.asarray(pin.rpy.matrixToRpy(rot), dtype=float)
    if rotation_format == "quaternion":
        q = pin.Quaternion(np.asarray(rot, dtype=float))
        q.normalize()
        xyzw = np.array([q.x, q.y, q.z, q.w])
        return -xyzw if xyzw[3] < 0 else xyzw
    raise ValueError(f"rotation_format {rotation_format!r} unknown; choose from {list(ROTATION_FORMATS)}")


class ActionConverter:
    """Writes a normalized delta action (policy units) in one action interface.

    Args:
        robot: The :class:`~actionground_ros.core.RobotModel` (the corrector's).
        interface: The target ``action.interface``.
        rotation_format: ``action.rotation_format`` (``ee_absolute``).
        position_scale, rotation_scale: ``action.position_scale`` [m/unit] / ``rotation_scale``
            [rad/unit].
        policy_period: ``action.policy_period`` [s] (``joint_velocity``).
        ik_damping: ``execution.ik_damping`` (joint interfaces).
        max_linear_speed, max_angular_speed: ``execution.max_linear_speed`` [m/s] /
            ``max_angular_speed`` [rad/s] (joint interfaces: the corrector's speed clamp).

    Raises:
        ValueError: an unknown interface or rotation format.
    """

    def __init__(self, robot, interface: str = "ee_delta_normalized", rotation_format: str = "rotvec",
                 position_scale: float = 0.05, rotation_scale: float = 0.5, policy_period: float = 0.05,
                 ik_damping: float = _EXECUTION.ik_damping, max_linear_speed: float = _EXECUTION.max_linear_speed,
                 max_angular_speed: float = _EXECUTION.max_angular_speed):
        if interface not in ACTION_INTERFACES:
            raise ValueError(f"action interface {interface!r} unknown; choose from {list(ACTION_INTERFACES)}")
        if rotation_format not in ROTATION_FORMATS:
            raise ValueError(f"rotation_format {rotation_format!r} unknown; choose from {list(ROTATION_FORMATS)}")
        self.robot = robot
        self.interface = interface
        self.rotation_format = rotation_format
        self.size = action_size(interface, rotation_format, robot.n_arm)
        self.names = action_names(interface, rotation_format, robot.arm_joint_names)
        self._scale = np.array([position_scale] * 3 + [rotation_scale] * 3, dtype=float)
        self._dt = float(policy_period)
        self._damping = float(ik_damping)
        self._max_lin = float(max_linear_speed) * self._dt
        self._max_ang = float(max_angular_speed) * self._dt
        self.oracle = DynamicsOracle(robot)
        self._q_full = robot.neutral_q()

    @classmethod
    def from_config(cls, robot, config: CorrectorConfig) -> "ActionConverter":
        """The converter into ``config.action.interface`` with the corrector's own scales,
        policy period, IK damping and speed limits."""
        act, ex = config.action, config.execution
        return cls(robot, act.interface, act.rotation_format, act.position_scale, act.rotation_scale,
                   act.policy_period, ex.ik_damping, ex.max_linear_speed, ex.max_angular_speed)

    @property
    def identity(self) -> bool:
        """The interface is the expert's own (``ee_delta_normalized``): nothing to convert."""
        return self.interface == "ee_delta_normalized"

    def convert(self, action, q_arm, q_gripper: Optional[np.ndarray] = None) -> np.ndarray:
        """The normalized action ``action`` (7,) planned at the measured arm joints ``q_arm``
        (n_arm,) [rad] (gripper joints ``q_gripper`` optional: they do not move the end
        effector), written in the interface: shape (:attr:`size`,)."""
        a = np.asarray(action, dtype=float)
        if a.shape != (7,):
            raise ValueError(f"ActionConverter.convert: a normalized action has 7 values, got shape {a.shape}")
        if self.identity:
            return a.copy()
        out = np.empty(self.size)
        out[-1] = a[6]
        if self.interface == "ee_delta":
            out[:6] = a[:6] * self._scale
            return out
        q = self._q_full
        q[self.robot.arm_q_index] = q_arm
        if q_gripper is not None and len(q_gripper) == self.robot.gripper_q_index.size > 0:
            q[self.robot.gripper_q_index] = q_gripper
        p, rot, jac_full = self.oracle.kinematics(q)
        dx = a[:6] * self._scale
        if self.interface == "ee_absolute":
            out[:3] = p + dx[:3]
            out[3:-1] = format_rotation(pin.exp3(dx[3:]) @ rot, self.rotation_format)
            return out
        # Joint interfaces: the corrector's execution of the normalized action, its speed clamp
        # then one DLS step from the measured q (the same arithmetic, so baseline's target agrees).
        x0, x1, x2, x3, x4, x5 = dx.tolist()
        lin = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
        ang = math.sqrt(x3 * x3 + x4 * x4 + x5 * x5)
        if lin > self._max_lin:
            dx[:3] *= self._max_lin / lin
        if ang > self._max_ang:
            dx[3:] *= self._max_ang / ang
        q_arm = np.asarray(q_arm, dtype=float)
        # (C order, as the corrector's copy: a column-gathered Jacobian is F-ordered, and BLAS then
        # rounds differently)
        jac = np.ascontiguousarray(jac_full[:, self.robot.arm_q_index])
        q_target = q_arm + dls_step(jac, dx, self._damping)
        out[:-1] = q_target if self.interface == "joint_absolute" else (q_target - q_arm) / self._dt
        return out


__all__ = ["ActionConverter", "format_rotation"]
