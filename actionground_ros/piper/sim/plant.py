"""The simulated Piper's plant: kinematics and gravity of the built-in description, the joint model."""

from __future__ import annotations

import math
from typing import Mapping, Sequence, Tuple

import numpy as np
import pinocchio as pin

from ...core.descriptions.piper import FLANGE_FRAME, JOINT_NAMES_ARM
from ...core.robot import RobotModel
from .. import protocol as P
from .constants import _MOVING_STATUSES

# ---------------------------------------------------------------------------------------------
# Kinematics / gravity of the built-in description: the corrector's Pinocchio model
# ---------------------------------------------------------------------------------------------


class _PiperModel:
    """Flange pose and gravity torque of the built-in Piper description (dh_is_offset = 1).

    One model in the package: the Pinocchio model of :meth:`RobotModel.piper` (the corrector's),
    its gripper joints locked closed (``pinocchio.buildReducedModel``: the six arm joints; the
    gripper housing and fingers become part of the flange body). The simulated firmware ignores
    the gripper opening in its gravity and lumps each finger's mass at its frame (its origin on
    the flange, the fingertip; 0.05 kg in all; their COMs are 4.9 cm nearer the flange: up to
    0.024 N m from G(q) of the full model): the flange body's inertia is set so.
    One ``pinocchio.Data``: not thread-safe (the firmware calls it under its lock).
    """

    GRAVITY = np.array([0.0, 0.0, -9.81])

    def __init__(self) -> None:
        robot = RobotModel.piper()  # dh_is_offset = 1
        full = robot.model
        locked = [full.getJointId(j) for j in robot.gripper_joint_names]
        q_ref = np.zeros(full.nq)
        q_ref[robot.gripper_q_index] = robot.gripper_range[0]  # closed
        model = pin.buildReducedModel(full, locked, q_ref)
        assert tuple(model.names[1:]) == tuple(JOINT_NAMES_ARM), list(model.names)
        flange_joint = model.frames[model.getFrameId(FLANGE_FRAME)].parentJoint
        inertia = full.inertias[full.getJointId(JOINT_NAMES_ARM[-1])]  # link6 + gripper_base
        for j in locked:  # each finger's mass at its frame (rotational inertia kept, unused)
            frame = model.frames[model.getFrameId(full.names[j])]  # the finger joint's, now fixed
            assert frame.parentJoint == flange_joint
            finger = full.inertias[j]
            R = frame.placement.rotation
            inertia = inertia + pin.Inertia(finger.mass, frame.placement.translation,
                                            R @ finger.inertia @ R.T)
        model.inertias[flange_joint] = inertia
        model.gravity = pin.Motion(np.concatenate([self.GRAVITY, np.zeros(3)]))
        self.model = model
        self.data = model.createData()
        self._flange = model.getFrameId(FLANGE_FRAME)

    def forward(self, q: Sequence[float]) -> Tuple[np.ndarray, np.ndarray]:
        """-> (flange rotation (3, 3), flange position (3,)) in the base frame (copies)."""
        pin.forwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        oMf = pin.updateFramePlacement(self.model, self.data, self._flange)
        return oMf.rotation.copy(), oMf.translation.copy()

    def gravity_torque(self, q: Sequence[float], fk=None) -> np.ndarray:
        """Torque gravity applies to each joint [N m] (the motors must supply the negative):
        ``-G(q)``, Pinocchio's generalised gravity. ``fk`` (a :meth:`forward` result) is accepted
        and unused: the gravity pass does its own kinematics."""
        return -pin.computeGeneralizedGravity(self.model, self.data, np.asarray(q, dtype=float))

    def flange_pose(self, q: Sequence[float], fk=None
                    ) -> Tuple[Tuple[float, float, float], Tuple[float, float, float]]:
        """Flange (``link6``) position [m] and roll/pitch/yaw (R = Rz Ry Rx) [rad]."""
        R, p = self.forward(q) if fk is None else fk
        pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
        roll = math.atan2(R[2, 1], R[2, 2])
        yaw = math.atan2(R[1, 0], R[0, 0])
        return (float(p[0]), float(p[1]), float(p[2])), (roll, pitch, yaw)


def _limits_rad(joint_limits_deg: Mapping[str, Tuple[float, float]]) -> Tuple[np.ndarray, np.ndarray]:
    """(lower, upper) [rad] of a ``{joint: (lower, upper)}`` [deg] table, checked."""
    missing = [n for n in JOINT_NAMES_ARM if n not in joint_limits_deg]
    if missing:
        raise ValueError(f"joint_limits_deg lacks {missing}: give (lower, upper) [deg] for every arm joint")
    lim = np.array([[float(v) for v in joint_limits_deg[n]] for n in JOINT_NAMES_ARM])
    if not (np.all(np.isfinite(lim)) and np.all(lim[:, 0] < lim[:, 1])
            and np.all(np.abs(lim) * 10.0 <= P.INT16_MAX)):
        raise ValueError(f"joint_limits_deg must be finite lower < upper pairs within +-3276.7 deg "
                         f"(0x473 int16 0.1 deg), got {dict(joint_limits_deg)!r}")
    return np.radians(lim[:, 0]), np.radians(lim[:, 1])


class _Plant:
    """The arm's joint model, one fixed step per cycle: targets tracked under speed and
    acceleration limits, powered deceleration on a fault or e-stop, J2/J3 sag with the power
    off (gravity from :class:`_PiperModel`); the currents the feedback reports. Mixed into
    :class:`~actionground_ros.piper.sim.SimulatedPiper`, whose state it advances (under its lock)."""

    def _integrate(self) -> None:
        dt, amax = self.dt, self.max_acc
        dv = amax * dt
        vmax = self.max_speed * self._speed / 100.0
        q, qd = self._q, self._qd
        tau_g = self._model.gravity_torque(q)
        self._tau_g = tau_g
        normal = self._arm_status in _MOVING_STATUSES
        estop = self._arm_status == P.ArmStatusCode.EMERGENCY_STOP
        for i in range(6):
            v = qd[i]
            if self._enabled[i] and normal:
                e = self._target[i] - q[i]
                if abs(e) < 1e-9 and abs(v) <= dv:
                    q[i], qd[i] = self._target[i], 0.0
                    continue
                # Largest speed from which a per-step decel of `dv` stops within |e|.
                v_stop = amax * (-0.5 * dt + math.sqrt(0.25 * dt * dt + 2.0 * abs(e) / amax))
                v_des = math.copysign(min(vmax, v_stop, abs(e) / dt), e)
                v = v + min(max(v_des - v, -dv), dv)
            elif self._enabled[i]:
                # e-stop / fault: powered deceleration to rest; after an e-stop, a damped sag.
                if estop and self._estop_settled:
                    v = self._sag(self.estop_sag_speed, i, tau_g[i])
                else:
                    v = v - math.copysign(min(abs(v), dv), v)
            elif self._resting:
                v = 0.0
            else:
                # Power cut: J2/J3 fall with gravity (speed ~ torque, saturating at sag_speed).
                v = self._sag(self.sag_speed, i, tau_g[i])
            qn = q[i] + v * dt
            if qn <= self._lower[i] or qn >= self._upper[i]:
                qn = min(max(qn, self._lower[i]), self._upper[i])
                v = 0.0
            q[i], qd[i] = qn, v
        if estop and not self._estop_settled:
            self._estop_settled = all(qd[i] == 0.0 for i in range(6) if self._enabled[i])
        # gripper
        if self._gripper_enabled:
            e = self._gripper_target - self._gripper
            step = self.gripper_speed * dt
            self._gripper_moving = abs(e) > 1e-9
            self._gripper += e if abs(e) <= step else math.copysign(step, e)
        else:
            self._gripper_moving = False

    @staticmethod
    def _sag(speed: float, joint: int, tau: float) -> float:
        """Unpowered (or damped) J2/J3 motion: speed ~ gravity torque, saturating at ``speed``
        above 0.25 N m, zero below 0.01 N m (settles at a hanging equilibrium or a limit)."""
        if joint not in (1, 2) or abs(tau) < 0.01:
            return 0.0
        return speed * max(-1.0, min(1.0, tau / 0.25))

    def _reached(self) -> bool:
        return bool(np.all(np.abs(self._target - self._q) < 1e-4) and np.all(np.abs(self._qd) < 1e-3))

    def _current(self, i: int) -> float:
        if not self._enabled[i]:
            return 0.0
        tau = -self._tau_g[i] + 0.8 * self._qd[i]
        amps = tau / P.CURRENT_TO_EFFORT[i] + self._rng.normal(0.0, 0.002)
        return float(min(max(amps, -30.0), 30.0))
