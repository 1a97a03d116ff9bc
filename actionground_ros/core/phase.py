"""Branch A: the phase finite-state machine and its four phase corrections.

Paper Eq. (phase-detect), with ``d_obj`` / ``d_tgt`` the horizontal distances
from the end effector to the object and the target and ``z_lift`` the lift
threshold::

    approach   d_obj >= R_grasp
    grasp      d_obj <  R_grasp  and  object z <  z_lift
    transport  object z >= z_lift and d_tgt >= R_place
    place      object z >= z_lift and d_tgt <  R_place

checked in that order (the cases overlap; the paper lists them this way).
The faithful detector is memoryless; phase memory and hysteresis are
variants (:class:`~actionground_ros.core.config.PhaseConfig`).

``z_lift`` (``phase.lift_reference``): ``table`` is the paper's literal rule
(table top + ``lift_height``); it reads a resting object whose reported point
is more than ``lift_height`` above the table (a cube's centre, anything on a
box) as lifted. ``object_rest`` takes the object's height at reset instead;
an object released on a raised plate then still reads as lifted, one that
started on a box and is lowered reads as grasp. ``grasp`` decides "lifted"
from what a live robot measures: the gripper holds the object (commanded
closed and the measured finger opening stopped short of closed and of open;
with no measured opening, commanded closed) and the object has risen
``lift_height`` above its height when the gripper was commanded closed; near
the target it stays lifted below that height until the hold ends (lowered onto
a lower target), elsewhere it falls back to grasp once back within half of
``lift_height`` (held on its support).
Not held, an object within ``place_radius`` of the target, or the end
effector within it after it carried the object there, is ``place`` (release
and retreat), otherwise the paper's approach / grasp by ``d_obj``::

    transport  lifted and d_tgt >= R_place
    place      lifted and d_tgt <  R_place, or not lifted and (object-to-target < R_place
               or d_tgt < R_place after a place)
    approach   d_obj >= R_grasp
    grasp      d_obj <  R_grasp

Corrections act on the policy action in policy units; metric quantities
(waypoint errors, the lift bias) are converted with ``action.position_scale``.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from .config import ActionConfig, CorrectionConfig, PhaseConfig
from .types import CHANGE_EPSILON, Change, Phase

_APPROACH, _GRASP, _TRANSPORT, _PLACE = Phase.APPROACH, Phase.GRASP, Phase.TRANSPORT, Phase.PLACE
_LIFTED = (_TRANSPORT, _PLACE)
# Plain ints on the hot path (enum.IntFlag arithmetic costs microseconds).
_VETO = int(Change.GRIPPER_VETO)
_GUIDANCE = int(Change.GRASP_GUIDANCE)
_LIFT = int(Change.LIFT_BIAS)
_EMA = int(Change.TRANSPORT_EMA)
_DECEL = int(Change.PLACE_DECEL)
_EPS = CHANGE_EPSILON


def _moved(a: np.ndarray, b: np.ndarray) -> bool:
    """Some position component of ``a`` differs from ``b``'s by more than ``_EPS``."""
    x0, x1, x2 = a[:3].tolist()
    y0, y1, y2 = b[:3].tolist()
    return max(abs(x0 - y0), abs(x1 - y1), abs(x2 - y2)) > _EPS


class PhaseDetector:
    """Branch A phase detector with optional memory / hysteresis.

    Args:
        cfg: The phase parameters.
        gripper_range: (closed, open) position [m] of the measured finger
            (``RobotModel.gripper_range``); with ``lift_reference`` 'grasp' and no
            range, the measured opening is ignored (the command alone decides).
    """

    def __init__(self, cfg: PhaseConfig, gripper_range: Optional[tuple[float, float]] = None):
        self.cfg = cfg
        self.grasp_mode = cfg.lift_reference == "grasp"
        self._grip = None
        if gripper_range is not None:
            lo, hi = sorted(float(v) for v in gripper_range)
            self._grip = (lo + cfg.grip_margin, hi - cfg.grip_margin)
        self.reset()

    def reset(self) -> None:
        """Forget the previous phase, the object's resting height and the hold."""
        self.phase: Optional[Phase] = None
        self.object_rest_z: Optional[float] = None
        #: Object height [m] when the gripper was commanded closed (lift_reference 'grasp'),
        #: None while it is commanded open.
        self.grasp_z: Optional[float] = None
        #: The held object has been lifted during the current hold.
        self.carrying = False
        self._prev_opening: Optional[float] = None
        self._held = False
        #: The object was carried into the place radius and not picked up again since.
        self.delivered = False

    def holding(self, gripper_closing: Optional[bool], gripper_opening: Optional[float]) -> bool:
        """Whether the gripper holds an object. Call once per step.

        A hold begins when the gripper is commanded closed and, if the opening is
        measured, the fingers have stopped (moved less than ``grip_stall`` since the
        last call) at least ``grip_margin`` from fully closed and from fully open; it
        lasts while the command stays closed and the fingers have not closed to within
        ``grip_margin`` of fully closed (then they have lost the object; an object
        turning in the fingers changes the opening, and can even pry them open)."""
        prev, self._prev_opening = self._prev_opening, gripper_opening
        if not gripper_closing:
            self._held = False
        elif gripper_opening is None or self._grip is None:
            self._held = True
        else:
            lo, hi = self._grip
            if gripper_opening < lo:
                self._held = False
            elif not self._held:
                self._held = (gripper_opening <= hi and prev is not None
                              and abs(gripper_opening - prev) < self.cfg.grip_stall)
        return self._held

    def z_lift(self, object_z: float, table_height: float) -> float:
        """Lift threshold [m]: table top (or the object's resting height,
        recorded at the first step after reset) plus ``lift_height``."""
        if self.cfg.lift_reference == "object_rest":
            if self.object_rest_z is None:
                self.object_rest_z = object_z
            return self.object_rest_z + self.cfg.lift_height
        return table_height + self.cfg.lift_height

    def detect(self, d_obj: float, d_tgt: float, object_z: float, table_height: float,
               gripper_closing: Optional[bool] = None, gripper_opening: Optional[float] = None,
               d_object_target: Optional[float] = None) -> Phase:
        """Phase of this step.

        Args:
            d_obj: Horizontal end-effector-to-object distance [m].
            d_tgt: Horizontal end-effector-to-target distance [m].
            object_z: Object height [m] (base frame).
            table_height: Table top height [m] (base frame).
            gripper_closing: lift_reference 'grasp': the gripper is commanded closed
                (the command it is executing).
            gripper_opening: lift_reference 'grasp': measured position [m] of the
                finger ``gripper_range`` describes, or None when not measured.
            d_object_target: lift_reference 'grasp': horizontal object-to-target
                distance [m] (a released object this near the target is place).
        """
        if self.grasp_mode:
            return self._detect_grasp(d_obj, d_tgt, object_z, gripper_closing, gripper_opening, d_object_target)
        cfg = self.cfg
        z_lift = self.z_lift(object_z, table_height)
        prev = self.phase
        h = cfg.hysteresis
        if h > 0.0 and prev is not None:
            # Leaving a phase takes the threshold plus h; entering it, minus h.
            r_grasp = cfg.grasp_radius + (h if prev != _APPROACH else -h)
            z_lift = z_lift + (-h if prev in _LIFTED else h)
            r_place = cfg.place_radius + (h if prev == _PLACE else -h)
        else:
            r_grasp, r_place = cfg.grasp_radius, cfg.place_radius
        if d_obj >= r_grasp:
            phase = _APPROACH
        elif object_z < z_lift:
            phase = _GRASP
        elif d_tgt >= r_place:
            phase = _TRANSPORT
        else:
            phase = _PLACE
        if cfg.phase_memory and prev is not None and phase < prev:
            dropped = prev in _LIFTED and object_z < z_lift
            if not dropped:
                phase = prev
        self.phase = phase
        return phase

    def _detect_grasp(self, d_obj: float, d_tgt: float, object_z: float, closing: Optional[bool],
                      opening: Optional[float], d_object_target: Optional[float]) -> Phase:
        """lift_reference 'grasp' (see the module docstring)."""
        cfg = self.cfg
        prev = self.phase
        h = cfg.hysteresis if prev is not None else 0.0
        if not closing:
            self.grasp_z = None
        elif self.grasp_z is None:
            # The reference: the object's height when the gripper was told to close
            # (still resting there; a hold regained in the air does not move it).
            self.grasp_z = object_z
        r_grasp = cfg.grasp_radius + ((h if prev != _APPROACH else -h) if h else 0.0)
        r_place = cfg.place_radius + ((h if prev == _PLACE else -h) if h else 0.0)
        if self.holding(closing, opening):
            # Lifted: lift_height (plus h) above where the gripper closed; once lifted it
            # falls back to grasp only back within half of it (held on its support), and
            # never near the target (lowered onto a lower plate) until released.
            above = object_z >= self.grasp_z + (0.5 * cfg.lift_height - h if self.carrying else cfg.lift_height + h)
            self.carrying = above or (self.carrying and d_tgt < r_place)
        else:
            self.carrying = False
        if self.carrying:
            phase = _PLACE if d_tgt < r_place else _TRANSPORT
            self.delivered = phase == _PLACE
        elif (d_object_target is not None and d_object_target < r_place) or (self.delivered and d_tgt < r_place):
            phase = _PLACE  # released at the target: release and retreat
        elif d_obj >= r_grasp:
            phase = _APPROACH
        else:
            phase = _GRASP
        if cfg.phase_memory and prev is not None and phase < prev:
            if not (prev in _LIFTED and not self.carrying and phase != _PLACE):
                phase = prev
        self.phase = phase
        return phase


class PhaseCorrection:
    """The four Branch A corrections; holds the transport EMA state."""

    def __init__(self, cfg: CorrectionConfig, action: ActionConfig):
        self.cfg = cfg
        self._inv_scale = 1.0 / action.position_scale
        self._veto = action.gripper_open if cfg.approach_veto == "open" else 0.0
        self._open_is_low = action.gripper_open < action.gripper_closed
        self._literal_zero = cfg.approach_veto == "zero"
        self._offset = np.asarray(cfg.grasp_waypoint_offset, dtype=float)
        self._lift = np.array([0.0, 0.0, cfg.lift_bias * self._inv_scale])
        self._ema: Optional[np.ndarray] = None

    def reset(self) -> None:
        """Clear the transport EMA."""
        self._ema = None

    def apply(self, phase: Phase, a_raw: np.ndarray, ee_position: np.ndarray,
              object_position: np.ndarray, d_obj: float, d_tgt: float) -> tuple[np.ndarray, int]:
        """Branch A proposal a_A for this phase and the :class:`Change` bits.

        Args:
            phase: Detected phase.
            a_raw: Policy action (7,), policy units.
            ee_position: End-effector position [m] (3,).
            object_position: Object position [m], 3 numbers.
            d_obj: Horizontal end-effector-to-object distance [m].
            d_tgt: Horizontal end-effector-to-target distance [m].

        Returns:
            (a_A (7,), change mask). A bit is set only when its correction changed a_A (by more
            than :data:`~actionground_ros.core.types.CHANGE_EPSILON`): no guidance on the
            waypoint, no EMA bit on a transport segment's first step (the EMA starts there), no
            lift bit with ``lift_bias`` 0, no deceleration of a zero step.
        """
        cfg = self.cfg
        a = a_raw.copy()
        changes = 0
        if phase != _TRANSPORT:
            # The EMA is transport-only: it restarts from the raw action on
            # every new transport segment instead of carrying stale motion.
            self._ema = None
        if phase == _APPROACH:
            # Premature-grasp veto: while the end effector is not over the
            # object the gripper may not close (paper: g <- 0; see approach_veto).
            g = a[6]
            if self._literal_zero:
                vetoed = g != 0.0
            else:
                vetoed = g > self._veto if self._open_is_low else g < self._veto
            if vetoed:
                a[6] = self._veto
                changes = _VETO
        elif phase == _GRASP:
            beta = cfg.grasp_beta
            waypoint_error = (np.asarray(object_position) + self._offset - ee_position) * self._inv_scale
            a[:3] = beta * waypoint_error + (1.0 - beta) * a_raw[:3]
            if _moved(a, a_raw):
                changes = _GUIDANCE
        elif phase == _TRANSPORT:
            target = a_raw[:3] + self._lift
            if self._ema is None:
                self._ema = target
            else:
                alpha = cfg.transport_alpha
                self._ema = alpha * self._ema + (1.0 - alpha) * target
                if _moved(self._ema, target):
                    changes = _EMA
            a[:3] = self._ema
            if self._lift[2] > _EPS:
                changes |= _LIFT
        else:  # PLACE
            ramp = d_tgt / cfg.place_d_thresh
            if ramp < 1.0:
                a[:3] = ramp * a_raw[:3]
                if _moved(a, a_raw):
                    changes = _DECEL
        return a, changes
