"""The scene of a step read into the robot's model order, its shapes and joint names checked.

A :class:`~actionground_ros.core.types.SceneState` carries q, qd and effort either arm-only in
model order (the fast path: no copy) or with ``joint_names`` in any order, a gripper joint
optional; object and target positions, or neither (no perception: Branch A is skipped). Structural
errors (a wrong shape, a missing arm joint, a non-number) raise
:class:`~actionground_ros.core.errors.InputError` naming the field; values are not judged here:
the corrector holds on an implausible one (:func:`plausible` against the ``MAX_*`` bounds).
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np

from .errors import InputError
from .robot import RobotModel
from .types import SceneState

_F64 = np.dtype(np.float64)

#: Beyond these magnitudes a reading is corrupt, not a state: |q| 4 pi [rad], |qd| 100 [rad/s],
#: |effort| 1e4 [N m], scene coordinates 100 m (the step holds on them).
MAX_Q, MAX_QD, MAX_EFFORT, MAX_SCENE = 4.0 * math.pi, 100.0, 1e4, 100.0


def plausible(v: np.ndarray, bound: float) -> bool:
    """Every entry finite and within +-bound (NaN and inf fail)."""
    values = v.tolist()
    return math.isfinite(sum(values)) and max(values) <= bound and min(values) >= -bound


def _point(field: str, value) -> list:
    """A 3-D point [m] as three Python floats, or InputError naming the field."""
    if type(value) is np.ndarray and value.shape == (3,) and value.dtype == np.float64:
        return value.tolist()  # fast path
    try:
        xyz = [float(v) for v in value]
    except (TypeError, ValueError):
        xyz = None
    if xyz is None or len(xyz) != 3:
        raise InputError(field, f"must be 3 numbers [m], got {value!r}")
    return xyz


class SceneReader:
    """Reads scenes for one robot (:class:`RobotModel`), caching each joint-name order's index."""

    def __init__(self, robot: RobotModel):
        self.robot = robot
        self._arm_shape = (robot.n_arm,)
        self._name_cache: dict[tuple, np.ndarray] = {}

    def layout_index(self, names) -> np.ndarray:
        """Model-order index (n_joints,) into a vector in the order of ``names`` (cached per
        name tuple); -1 for a gripper joint ``names`` lacks. InputError if an arm joint is missing."""
        key = tuple(names)
        idx = self._name_cache.get(key)
        if idx is None:
            pos = {n: i for i, n in enumerate(key)}
            missing = [j for j in self.robot.arm_joint_names if j not in pos]
            if missing:
                raise InputError("scene.joint_names", f"missing arm joint(s) {missing}; got {list(key)}")
            # -1 marks an optional gripper joint the message does not carry.
            idx = np.array([pos.get(j, -1) for j in self.robot.joint_names], dtype=np.intp)
            self._name_cache[key] = idx
        return idx

    def read_vector(self, field: str, values, layout: Optional[np.ndarray], n_names: int):
        """Map a q/qd/effort vector to (arm (n_arm,), gripper (k,) or None)."""
        n = self.robot.n_arm
        if layout is None and type(values) is np.ndarray and values.shape == (n,) and values.dtype == np.float64:
            return values, None  # fast path: arm-only vector in model order
        try:
            v = np.asarray(values, dtype=float)
        except (TypeError, ValueError):
            raise InputError(field, f"must be numbers, got {values!r}") from None
        if v.ndim != 1:
            raise InputError(field, f"must be a 1-D array, got shape {v.shape}")
        if layout is not None:
            if v.shape[0] != n_names:
                raise InputError(field, f"has {v.shape[0]} entries but scene.joint_names has {n_names}")
            g_idx = layout[n:]
            grip = v[g_idx] if g_idx.size and (g_idx >= 0).all() else None
            return v[layout[:n]], grip
        n_all = len(self.robot.joint_names)
        if v.shape[0] == n:
            return v, None
        if v.shape[0] == n_all:
            return v[:n], v[n:]
        raise InputError(field, f"must have {n} (arm) or {n_all} (arm + gripper) entries "
                                f"in the order {list(self.robot.joint_names)}, got {v.shape[0]}; "
                                "or pass scene.joint_names")

    def read(self, scene: SceneState) -> tuple:
        """The scene read into model order, shapes and names checked, values not (the caller
        holds on implausible ones): a plain tuple (q_arm (n_arm,) [rad], q_grip (k,) [m] or None,
        qd_arm [rad/s] or None, qd_grip or None, tau (n_arm,) [N m] or None, scene_known,
        object x, y, z [m], target x, y [m], table height [m])."""
        names = scene.joint_names
        q, qd, effort = scene.q, scene.qd, scene.effort
        shape = self._arm_shape
        if (names is None and type(q) is np.ndarray and q.shape == shape and q.dtype == _F64
                and type(qd) is np.ndarray and qd.shape == shape and qd.dtype == _F64
                and type(effort) is np.ndarray and effort.shape == shape and effort.dtype == _F64):
            # The common case, arm-only vectors in model order (read_vector's fast path, inline).
            q_arm, q_grip, qd_arm, qd_grip, tau = q, None, qd, None, effort
        else:
            layout, n_names = None, 0
            if names is not None:
                layout, n_names = self.layout_index(names), len(names)
            q_arm, q_grip = self.read_vector("scene.q", q, layout, n_names)
            qd_arm = qd_grip = tau = None
            if qd is not None:
                qd_arm, qd_grip = self.read_vector("scene.qd", qd, layout, n_names)
            if effort is not None:
                tau, _ = self.read_vector("scene.effort", effort, layout, n_names)
        # No object perception (a VLA alone): Branch A, which reads the scene, is skipped and
        # flagged; everything else (Branch B, the blend, the execution layers) runs.
        scene_known = scene.object_position is not None and scene.target_position is not None
        if scene_known:
            ox, oy, oz = _point("scene.object_position", scene.object_position)
            tx, ty, _ = _point("scene.target_position", scene.target_position)
        else:
            ox = oy = oz = tx = ty = 0.0  # not read below (Branch A off)
        try:
            table = float(scene.table_height)
        except (TypeError, ValueError):
            raise InputError("scene.table_height", f"must be a number [m], got {scene.table_height!r}") from None
        return (q_arm, q_grip, qd_arm, qd_grip, tau, scene_known, ox, oy, oz, tx, ty, table)
