"""The simulated Piper's plant: kinematics and gravity of the built-in description, the joint model."""

from __future__ import annotations

import math
from typing import List, Mapping, Sequence, Tuple

import numpy as np

from ...core.descriptions.piper import JOINT_NAMES_ARM, JOINT_ORIGINS, LINKS
from .. import protocol as P
from .constants import _MOVING_STATUSES

# ---------------------------------------------------------------------------------------------
# Kinematics / gravity of the built-in description (numpy only)
# ---------------------------------------------------------------------------------------------


def _rpy(r: float, p: float, y: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def _rz(q: float) -> np.ndarray:
    c, s = math.cos(q), math.sin(q)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class _PiperModel:
    """Flange pose and gravity torque of the built-in Piper description (dh_is_offset = 1)."""

    GRAVITY = np.array([0.0, 0.0, -9.81])

    def __init__(self) -> None:
        origins = JOINT_ORIGINS[1]
        self._xyz = [np.array(origins[n][0]) for n in JOINT_NAMES_ARM]
        self._rot = [_rpy(*origins[n][1]) for n in JOINT_NAMES_ARM]
        self._mass: List[float] = []
        self._com: List[np.ndarray] = []
        for i in range(6):
            link = LINKS[f"link{i + 1}"]
            m, c = link.mass, np.array(link.com)
            if i == 5:  # gripper housing + fingers rigidly on the flange (fingers at their frame)
                extra = [(LINKS["gripper_base"].mass, np.array(LINKS["gripper_base"].com))]
                for f in ("link7", "link8"):
                    extra.append((LINKS[f].mass, np.array([0.0, 0.0, 0.1358])))
                mt = m + sum(e[0] for e in extra)
                c = (m * c + sum(e[0] * e[1] for e in extra)) / mt
                m = mt
            self._mass.append(m)
            self._com.append(c)

    def forward(self, q: Sequence[float]):
        """-> (joint axes, joint origins, link COMs, flange rotation, flange position)."""
        R, p = np.eye(3), np.zeros(3)
        axes, orig, coms = [], [], []
        for i in range(6):
            p = p + R @ self._xyz[i]
            R = R @ self._rot[i]
            axes.append(R[:, 2])
            orig.append(p)
            R = R @ _rz(q[i])
            coms.append(p + R @ self._com[i])
        return axes, orig, coms, R, p

    def gravity_torque(self, q: Sequence[float], fk=None) -> np.ndarray:
        """Torque gravity applies to each joint [N m] (the motors must supply the negative).

        tau_i = z_i . sum_{k >= i} (c_k - o_i) x (m_k g) = z_i . (M_i - o_i x F_i) with the
        suffix sums M_i = sum c_k x F_k, F_i = sum F_k (pure-float cross products: fast)."""
        axes, orig, coms, _, _ = self.forward(q) if fk is None else fk
        tau = np.zeros(6)
        mx = my = mz = fz = 0.0
        g = self.GRAVITY[2]
        for i in range(5, -1, -1):
            c, f = coms[i], self._mass[i] * g  # force (0, 0, f)
            mx += c[1] * f
            my -= c[0] * f
            fz += f
            o, z = orig[i], axes[i]
            # M - o x (0, 0, fz) = (mx - o_y fz, my + o_x fz, mz)
            tau[i] = z[0] * (mx - o[1] * fz) + z[1] * (my + o[0] * fz) + z[2] * mz
        return tau

    def flange_pose(self, q: Sequence[float], fk=None
                    ) -> Tuple[Tuple[float, float, float], Tuple[float, float, float]]:
        """Flange position [m] and roll/pitch/yaw (R = Rz Ry Rx) [rad]."""
        _, _, _, R, p = self.forward(q) if fk is None else fk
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
