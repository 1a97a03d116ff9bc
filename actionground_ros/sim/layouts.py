"""The pick-and-place scene's tables: the ten layouts per robot, the default servo gains and the
start pose. No MuJoCo: the layouts are usable wherever a layout index is (the nodes, the tests).

Default gains (:data:`DEFAULT_GAINS`): ``kp_j = Mmax_j wn^2``,
``kv_j = 2 Mmax_j wn`` with ``wn = 2 pi 5 Hz`` (31.4 rad/s) and ``Mmax_j`` the
largest diagonal entry ``M_jj(q)`` over 2000 random configurations inside the
robot's envelope (rounded). That is critical damping (time constant
1/wn = 32 ms) at the heaviest configuration and overdamped elsewhere (time
constant up to ~2/wn = 64 ms), so there is no overshoot from the servo; the
largest ``sqrt(kp / M_jj,min) dt`` is 0.6 (Piper joint1), inside the explicit
stability bound of ``kp``. Fingers: ``kp = 1000 N/m``, ``kv`` critical for the
finger mass; the finger *target* is slew-limited to
``SimConfig.gripper_speed`` so the fingers close like a real gripper rather
than slamming shut, and closing saturates at the URDF finger effort (Piper
10 N, Panda 100 N per finger).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# ---------------------------------------------------------------------------
# Layouts


@dataclass(frozen=True)
class Layout:
    """One task layout (object and plate placement), base frame.

    Attributes:
        name: "T0" .. "T9".
        object_xy: Object (cube centre) xy [m].
        target_xy: Plate centre xy [m].
        object_z: Height of the object's support (a stand) above the table [m];
            > 0 = elevated start.
        target_z: Height of the plate's stand [m]; > 0 = elevated target.
        description: What the layout is, in LIBERO-Spatial terms.
    """

    name: str
    object_xy: tuple[float, float]
    target_xy: tuple[float, float]
    object_z: float = 0.0
    target_z: float = 0.0
    description: str = ""


#: Ten layouts per robot, in the spirit of LIBERO-Spatial T0-T9 (the object at
#: different places relative to the plate; T3/T5/T9 start elevated, T4/T9 have
#: an elevated plate). Every grasp, lift (+0.12 m) and place pose is reachable
#: with the gripper pointing down (checked by IK in the tests), for any
#: +-``layout_jitter`` <= 0.02 m. Object-to-plate-centre distances are >= 0.15 m.
LAYOUTS: dict[str, tuple[Layout, ...]] = {
    "piper": (
        Layout("T0", (0.30, 0.08), (0.24, -0.12), description="object between base and plate-left (demo layout)"),
        Layout("T1", (0.26, 0.16), (0.30, -0.06), description="object far left of the plate"),
        Layout("T2", (0.34, 0.00), (0.22, -0.14), description="object at the table centre"),
        Layout("T3", (0.28, 0.12), (0.28, -0.10), object_z=0.04, description="object on a 4 cm box"),
        Layout("T4", (0.32, 0.06), (0.25, -0.13), target_z=0.05, description="plate on a 5 cm stand"),
        Layout("T5", (0.22, 0.12), (0.32, -0.08), object_z=0.03, description="object on a 3 cm box, near the base"),
        Layout("T6", (0.36, 0.10), (0.22, -0.10), description="object far out, plate near"),
        Layout("T7", (0.24, -0.14), (0.30, 0.10), description="mirrored: object right, plate left"),
        Layout("T8", (0.30, -0.04), (0.26, 0.14), description="object next to the plate, right side"),
        Layout("T9", (0.27, 0.13), (0.30, -0.09), object_z=0.03, target_z=0.06,
               description="object on a 3 cm box, plate on a 6 cm stand"),
    ),
    "panda": (
        Layout("T0", (0.50, 0.10), (0.42, -0.15), description="object between base and plate-left (demo layout)"),
        Layout("T1", (0.45, 0.22), (0.52, -0.08), description="object far left of the plate"),
        Layout("T2", (0.58, 0.00), (0.40, -0.18), description="object at the table centre"),
        Layout("T3", (0.48, 0.16), (0.48, -0.12), object_z=0.05, description="object on a 5 cm box"),
        Layout("T4", (0.55, 0.08), (0.42, -0.16), target_z=0.06, description="plate on a 6 cm stand"),
        Layout("T5", (0.38, 0.16), (0.55, -0.10), object_z=0.04, description="object on a 4 cm box, near the base"),
        Layout("T6", (0.62, 0.12), (0.40, -0.12), description="object far out, plate near"),
        Layout("T7", (0.42, -0.18), (0.52, 0.12), description="mirrored: object right, plate left"),
        Layout("T8", (0.50, -0.05), (0.46, 0.17), description="object next to the plate, right side"),
        Layout("T9", (0.46, 0.16), (0.52, -0.12), object_z=0.04, target_z=0.07,
               description="object on a 4 cm box, plate on a 7 cm stand"),
    ),
}


def get_layout(robot_name: str, index: int) -> Layout:
    """The layout ``index`` (0-9) of robot ``robot_name``.

    Raises:
        ValueError: unknown robot or index out of range (the message names the
            valid ones).
    """
    if robot_name not in LAYOUTS:
        raise ValueError(f"no layouts for robot {robot_name!r}; robots with layouts: {sorted(LAYOUTS)}")
    layouts = LAYOUTS[robot_name]
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not 0 <= int(index) < len(layouts):
        raise ValueError(f"layout index {index!r} out of range for {robot_name!r}: "
                         f"valid 0..{len(layouts) - 1} ({', '.join(l.name for l in layouts)})")
    return layouts[int(index)]


# ---------------------------------------------------------------------------
# Per-robot defaults

#: Default gains per robot: arm kp [N m/rad], arm kv [N m s/rad], finger kp
#: [N/m], finger kv [N s/m]. Arm: kp = Mmax wn^2, kv = 2 Mmax wn, wn = 2 pi 5 Hz,
#: Mmax_j = max over 2000 random q in the envelope of M_jj(q) (see the module
#: docstring). Piper Mmax = [0.621, 0.625, 0.148, 0.00942, 0.0107, 0.00059];
#: Panda Mmax = [3.69, 3.69, 1.50, 1.04, 0.0589, 0.0554, 0.0067].
#: These are the gains of the armature-free arm; a robot model with armature a_j
#: gets kp_j + a_j wn^2 and kv_j + 2 a_j wn (the same rule on Mmax_j + a_j, since
#: armature adds a constant to M_jj), fingers kv = sqrt(kv^2 + 4 kp a).
DEFAULT_GAINS: dict[str, dict[str, tuple[float, ...]]] = {
    "piper": dict(kp=(612.0, 616.0, 146.0, 9.3, 10.6, 0.58),
                  kv=(39.0, 39.2, 9.3, 0.59, 0.67, 0.037),
                  finger_kp=(1000.0,), finger_kv=(10.0,)),
    "panda": dict(kp=(3640.0, 3640.0, 1480.0, 1026.0, 58.1, 54.6, 6.6),
                  kv=(232.0, 232.0, 94.2, 65.3, 3.70, 3.48, 0.42),
                  finger_kp=(1000.0,), finger_kv=(7.7,)),
}

_WN = 2.0 * math.pi * 5.0  # [rad/s] the servo bandwidth of DEFAULT_GAINS

#: Start TCP position [m] (gripper pointing down) per robot; the start pose is
#: the IK solution from :data:`_IK_SEED`.
START_TCP: dict[str, tuple[float, float, float]] = {
    "piper": (0.26, 0.0, 0.18),
    "panda": (0.45, 0.0, 0.25),
}

def _rot_y(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


#: "Gripper pointing down" EE rotation (base frame) per robot; the fingers close
#: along base y in both. Panda: the demo's diag(1, -1, -1) (tool z straight
#: down). Piper: tool z down but tilted 30 deg about the finger axis (base y),
#: the fingertips outward (+x): ``Ry(-30 deg) diag(-1, 1, -1)``. The Piper's
#: wrist (joint5 within +-1.17 rad in the envelope) cannot hold a vertical tool
#: above a TCP height of about 0.08 m, so a vertical tool could not lift 0.1 m;
#: with the 30 deg tilt every layout pose up to 0.2 m is reachable (the demo's
#: q0 [0, 1.3, -0.9, 0, 1.0, 0] is the same family, tilted 15 deg). Tilting
#: about the closing axis keeps the finger pads parallel to the cube faces.
DOWN_ROTATION: dict[str, np.ndarray] = {
    "piper": _rot_y(math.radians(-30.0)) @ np.diag([-1.0, 1.0, -1.0]),
    "panda": np.diag([1.0, -1.0, -1.0]),
}


_IK_SEED: dict[str, tuple[float, ...]] = {
    "piper": (0.0, 1.3, -0.9, 0.0, 1.0, 0.0),          # demo.LAYOUTS["piper"]["q0"]
    "panda": (0.0, 0.0, 0.0, -1.5708, 0.0, 1.5708, 0.7854),
}
