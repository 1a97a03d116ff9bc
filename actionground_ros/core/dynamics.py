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
    def el_residual(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
                    tau: np.ndarray) -> np.ndarray:
        """Euler-Lagrange residual r_EL = M qdd + C qd + G - tau over the arm
        joints [N m], shape (n_arm,). ``tau`` is the measured arm effort (n_arm,)."""
        return pin.rnea(self.model, self.data, q, qd, qdd)[self.robot.arm_q_index] - tau


def work_energy_residual(mass: np.ndarray, qdd: np.ndarray, gravity: np.ndarray,
                         dq: np.ndarray, tau: np.ndarray) -> float:
    """First-order work-energy residual of a proposed step [J].

    Over one step of length dt that moves the joints by dq with the implied
    constant acceleration qdd (so the end velocity is ``qd1 = qd + qdd dt``
    and ``dq = (qd + qd1) dt / 2``), the change of mechanical energy predicted
    with M and G frozen at the current q,

        dT + dV = 0.5 qd1^T M qd1 - 0.5 qd^T M qd + G^T dq = dq^T M qdd + G^T dq,

    is compared with the work of the measured effort, ``tau^T dq``:

        e_WE = dq^T (M qdd + G - tau).

    It is the work of the Euler-Lagrange residual along the step, less the
    Coriolis work that a frozen M cannot see, so it is a scalar cross-check of
    r_EL insensitive to how the residual is spread over the joints.

    Args:
        mass: M(q) over the arm joints [kg m^2], shape (n, n).
        qdd: Implied joint acceleration [rad/s^2], shape (n,).
        gravity: G(q) over the arm joints [N m], shape (n,).
        dq: Proposed joint displacement over the step [rad], shape (n,).
        tau: Measured joint effort [N m], shape (n,).
    """
    return float(dq @ (mass @ qdd + gravity - tau))
