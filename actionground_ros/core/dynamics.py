"""Dynamics oracle: M(q), C(q, qd), G(q), FK, Jacobian, Lambda(q), residuals.

Thin, allocation-light wrappers over Pinocchio on a :class:`RobotModel`. All
``q``/``qd`` arguments are *full* model vectors, shape (nq,) (arm and
gripper joints); see :meth:`RobotModel.joint_names`. Jacobians are in
``LOCAL_WORLD_ALIGNED``: rows are (linear velocity of the frame origin,
angular velocity), both in base-frame axes.
"""

from __future__ import annotations

from typing import Optional

import numpy as np
import pinocchio as pin

from .errors import RobotModelError
from .robot import RobotModel

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class DynamicsOracle:
    """The rigid-body quantities of the Euler-Lagrange equations of the arm.

    ``M(q) qdd + C(q, qd) qd + G(q) = tau`` (joint space, [N m] or [N]).
    One oracle owns one ``pinocchio.Data``: not thread-safe, cheap to create.
    """

    def __init__(self, robot: RobotModel):
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        self._fid = robot.ee_frame_id

    # -- dynamics ----------------------------------------------------------
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Joint-space inertia M(q) [kg m^2], shape (nv, nv), symmetric (copy)."""
        return pin.crba(self.model, self.data, q).copy()

    def coriolis_matrix(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Coriolis/centrifugal matrix C(q, qd), shape (nv, nv), such that
        dM/dt - 2C is skew-symmetric (Pinocchio's Christoffel form)."""
        return pin.computeCoriolisMatrix(self.model, self.data, q, qd).copy()

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """Generalised gravity G(q) = dV/dq [N m], shape (nv,)."""
        return pin.computeGeneralizedGravity(self.model, self.data, q).copy()

    def nonlinear_effects(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """C(q, qd) qd + G(q) [N m], shape (nv,)."""
        return pin.nonLinearEffects(self.model, self.data, q, qd).copy()

    def inverse_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """M qdd + C qd + G [N m], shape (nv,) (recursive Newton-Euler)."""
        return pin.rnea(self.model, self.data, q, qd, qdd).copy()

    def potential_energy(self, q: np.ndarray) -> float:
        """Gravitational potential energy V(q) [J]."""
        return float(pin.computePotentialEnergy(self.model, self.data, q))

    def kinetic_energy(self, q: np.ndarray, qd: np.ndarray) -> float:
        """Kinetic energy 0.5 qd^T M(q) qd [J]."""
        return float(pin.computeKineticEnergy(self.model, self.data, q, qd))

    # -- kinematics ----------------------------------------------------------
    def _frame_id(self, frame: Optional[str]) -> int:
        if frame is None:
            return self._fid
        # Pinocchio returns nframes for an unknown name and then reads out of bounds.
        if not self.model.existFrame(frame):
            raise RobotModelError(f"frame {frame!r} not in the model; frames are "
                                  f"{[f.name for f in self.model.frames]}")
        return self.model.getFrameId(frame)

    def fk(self, q: np.ndarray, frame: Optional[str] = None) -> pin.SE3:
        """Pose of a frame (default the end effector) in the base frame (copy)."""
        fid = self._frame_id(frame)
        pin.forwardKinematics(self.model, self.data, q)
        return pin.updateFramePlacement(self.model, self.data, fid).copy()

    def ee_pose(self, q_arm: np.ndarray, finger0: Optional[float] = None) -> tuple[np.ndarray, np.ndarray]:
        """End-effector pose of the arm at ``q_arm`` [rad] (n_arm,): (position [m] (3,),
        unit quaternion (w, x, y, z)) in the base frame. ``finger0``: gripper coordinate [m]
        (only a frame on a finger depends on it)."""
        q = self.robot.neutral_q()
        q[self.robot.arm_q_index] = q_arm
        if finger0 is not None:
            self.robot.gripper_opening_to_q(finger0, q)
        placement = self.fk(q)
        quat = pin.Quaternion(placement.rotation)
        return np.array(placement.translation), np.array([quat.w, quat.x, quat.y, quat.z])

    def jacobian(self, q: np.ndarray, frame: Optional[str] = None) -> np.ndarray:
        """Frame Jacobian, shape (6, nv), LOCAL_WORLD_ALIGNED (copy)."""
        fid = self._frame_id(frame)
        return pin.computeFrameJacobian(self.model, self.data, q, fid, _LWA).copy()

    def kinematics(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """End-effector position [m] (3,), rotation (3, 3) and Jacobian (6, nv)
        in one pass (the per-step hot path). Arrays are views into Data:
        valid until the next call."""
        pin.computeJointJacobians(self.model, self.data, q)
        placement = pin.updateFramePlacement(self.model, self.data, self._fid)
        jac = pin.getFrameJacobian(self.model, self.data, self._fid, _LWA)
        return placement.translation, placement.rotation, jac

    def operational_space_inertia(self, q: np.ndarray, jac: Optional[np.ndarray] = None,
                                  mass: Optional[np.ndarray] = None) -> np.ndarray:
        """Lambda(q) = (J M^-1 J^T)^-1 over the arm joints, shape (6, 6).

        Args:
            q: Full configuration.
            jac: Arm Jacobian (6, n_arm) if already computed.
            mass: Arm mass matrix (n_arm, n_arm) if already computed.

        Near a kinematic singularity J M^-1 J^T loses rank; the inverse is
        taken with a pseudo-inverse there so the result stays finite.
        """
        idx = self.robot.arm_q_index
        if jac is None:
            jac = self.jacobian(q)[:, idx]
        if mass is None:
            mass = self.mass_matrix(q)[np.ix_(idx, idx)]
        inv_lambda = jac @ np.linalg.solve(mass, jac.T)
        return np.linalg.pinv(inv_lambda, rcond=1e-10, hermitian=True)

    # -- residuals -----------------------------------------------------------
    def energy_residual(self, q: np.ndarray, qd: np.ndarray, dq: np.ndarray, dt: float,
                        tau: np.ndarray) -> float:
        """Work-energy residual of a step from the energies themselves [J].

        The arm moves by ``dq`` over ``dt`` at constant acceleration (end
        velocity ``2 dq / dt - qd``; gripper joints at rest): ``E(end) - E(start)
        - tau^T dq`` with ``E = T + V`` from Pinocchio's kinetic and potential energy. Exact for
        that motion (tau held constant); :func:`work_energy_residual` is its
        first-order form used every step.

        Args:
            q: Full start configuration (nq,).
            qd: Full start velocity (nv,).
            dq: Arm displacement [rad] (n_arm,).
            dt: Step length [s].
            tau: Measured arm effort [N m] (n_arm,).
        """
        idx = self.robot.arm_q_index
        q1, qd1 = q.copy(), qd.copy()
        q1[idx] += dq
        qd1[idx] = 2.0 * dq / dt - qd[idx]
        e0 = self.kinetic_energy(q, qd) + self.potential_energy(q)
        e1 = self.kinetic_energy(q1, qd1) + self.potential_energy(q1)
        return float(e1 - e0 - tau @ dq)

    def el_residual(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
                    tau: np.ndarray) -> np.ndarray:
        """Euler-Lagrange residual r_EL = M qdd + C qd + G - tau over the arm
        joints [N m], shape (n_arm,). ``tau`` is the measured arm effort (n_arm,)."""
        return pin.rnea(self.model, self.data, q, qd, qdd)[self.robot.arm_q_index] - tau


def work_energy_residual(dq: np.ndarray, el_residual: np.ndarray) -> float:
    """First-order work-energy residual of a proposed step [J]: ``dq^T r_EL``.

    Along a step ``dq`` the mechanical energy changes by
    ``dE = integral qd^T (M qdd + C qd + G) dt`` (using ``qd^T (dM/dt - 2C) qd = 0``)
    and the measured effort does work ``tau^T dq``; their difference is the
    work of the Euler-Lagrange residual, ``dq^T r_EL`` to first order in dt. It
    condenses the residual into one number with a physical meaning (energy the
    proposed motion would need that the effort does not supply), independent
    of how r_EL is spread over the joints.
    :meth:`DynamicsOracle.energy_residual` computes the same quantity exactly
    from kinetic and potential energies (a test checks they agree to O(dt)).

    Args:
        dq: Proposed joint displacement over the step [rad], shape (n,).
        el_residual: r_EL at the start of the step [N m], shape (n,).
    """
    return float(dq @ el_residual)
