"""The stand-in policy on LIBERO-Spatial (NOT a VLA): our scene's scripted expert on the bowl.

:class:`LiberoExpert` is :class:`~actionground_ros.sim.policies.ScriptedExpert` itself (same plan,
same gains, the same :class:`~actionground_ros.sim.policies.FailureModes` injected the same
way) reading the privileged poses LIBERO's simulator knows: the bowl ``akita_black_bowl_1`` and
the plate ``plate_1``, in the robot base frame. Two things are LIBERO's own:

* the grasp point is on the bowl's rim, :data:`RIM_RADIUS` from its centre on the side (+y or
  -y: the fingers close along world y) farther from the neighbouring objects, and
  :data:`RIM_HEIGHT` above its body origin, so ``grasp_offset`` = (0, +-RIM_RADIUS, RIM_HEIGHT);
  the same offset puts the bowl's centre over the plate's at the release;
* the tool orientation is held where the episode started (gripper down, fingers along y): the
  OSC_POSE controller takes rotation deltas too, and the scripted expert emits none, so a
  proportional rotation command toward the start orientation is added (never noised: the
  failure modes act on the position and the gripper, as in our scene).

Actions: 7-D OSC_POSE deltas in policy units (0.05 m and 0.5 rad per unit, LIBERO's), gripper
-1 open / +1 closed.
"""

from __future__ import annotations

from typing import Optional

import numpy as np
import pinocchio as pin

from ..sim.policies import FailureModes, ScriptedExpert

#: Horizontal distance of the rim grasp point from the bowl's centre [m].
RIM_RADIUS = 0.047
#: Height of the rim grasp point above the bowl's body origin (near its bottom) [m].
RIM_HEIGHT = 0.028
#: Steps the expert waits while the gripper closes or opens: robosuite's Panda gripper
#: integrates its command at 0.01 per physics step (0.25 per control step), -1 to +1 in 8.
CLOSE_STEPS = 10
#: TCP height above the rim grasp height over the plate at the release [m] (the bowl's bottom
#: then hangs ~1 cm above its resting height on the plate).
PLACE_HEIGHT = 0.01
#: Largest |dx|, |dy|, |dz| the expert commands [policy units] (2.5 cm per step, 0.5 m/s).
MAX_ACTION = 0.5
#: Fraction of the orientation error commanded per step.
ROTATION_GAIN = 0.5
#: Highest lift waypoint [m] in the base frame: the Panda, tool down, reaches about 0.33 m
#: above its base 0.7 m out (where task 9's bowl sits on the cabinet, 0.21 m up).
MAX_LIFT_Z = 0.30


def lift_height(grasp_z: float) -> float:
    """Lift above the grasp point [m]: the expert's 10 cm, less where that is out of reach
    (not below 4 cm)."""
    return float(np.clip(MAX_LIFT_Z - grasp_z, 0.04, 0.10))


#: The gripper around a rim grasp point g, as boxes relative to g [m] (x, y, z lower and upper
#: corners; fingers close along y): the open fingers (8 cm apart, from 2 cm below g) and the
#: hand above them (22 cm along y).
_GRIPPER_BOXES = np.array([[[-0.012, -0.045, -0.02], [0.012, 0.045, 0.045]],
                           [[-0.035, -0.11, 0.045], [0.035, 0.11, 0.16]]])


#: Clearance [m] beyond which both sides count as free: then the side farther from the
#: nearest neighbouring object's centre is taken.
ENOUGH_CLEARANCE = 0.01


def clearance(point: np.ndarray, obstacles: np.ndarray) -> float:
    """Smallest distance [m] between the gripper at a grasp point (``_GRIPPER_BOXES``) and any
    obstacle box ((n, 2, 3) lower/upper corners, world-aligned); 0 where they overlap. Boxes
    whose top is below the fingertips (what the bowl stands on) do not count: the gripper
    comes down from above and stops there."""
    obstacles = np.asarray(obstacles, dtype=float).reshape(-1, 2, 3)
    obstacles = obstacles[obstacles[:, 1, 2] > point[2] + _GRIPPER_BOXES[0, 0, 2]]
    if len(obstacles) == 0:
        return float("inf")
    lo, hi = obstacles[:, 0], obstacles[:, 1]
    best = float("inf")
    for box in _GRIPPER_BOXES:
        g_lo, g_hi = point + box[0], point + box[1]
        gap = np.maximum(0.0, np.maximum(lo - g_hi, g_lo - hi))
        best = min(best, float(np.sqrt((gap * gap).sum(axis=1)).min()))
    return best


def rim_side(bowl: np.ndarray, obstacles: np.ndarray, neighbours: Optional[np.ndarray] = None) -> float:
    """+1 or -1: the side (along y) of the bowl for the rim grasp.

    The side whose gripper has more :func:`clearance` to the obstacle boxes (see
    ``LiberoScene.obstacle_boxes``), counted up to :data:`ENOUGH_CLEARANCE`; between sides with
    as much room, the one whose rim point is farther (xy) from the nearest neighbour centre
    (``neighbours`` (k, 3), e.g. the other objects' positions); ties: +1.
    """
    bowl = np.asarray(bowl, dtype=float)
    nb = np.zeros((0, 3)) if neighbours is None else np.asarray(neighbours, dtype=float).reshape(-1, 3)
    best, side = None, 1.0
    for s in (1.0, -1.0):
        point = bowl + (0.0, s * RIM_RADIUS, RIM_HEIGHT)
        room = min(clearance(point, obstacles), ENOUGH_CLEARANCE)
        far = float(np.hypot(*(nb[:, :2] - point[:2]).T).min()) if len(nb) else float("inf")
        key = (round(room, 6), far)
        if best is None or key > best:
            best, side = key, s
    return side


class LiberoExpert:
    """Stand-in frozen policy (NOT a VLA) for LIBERO-Spatial: the scripted expert on the bowl rim.

    Args:
        failures: Injected failure modes (as in our scene).
        seed: Seed of the noise.
        side: Rim side, +1 or -1 along y (see :func:`rim_side`).
        position_scale: Metres per policy unit (the corrector's ``action.position_scale``).
        rotation_scale: Radians per policy unit of the rotation components.
        max_action: Largest position command [policy units] before noise.
        lift: Lift above the grasp point [m] (:func:`lift_height`).
    """

    def __init__(self, failures: FailureModes = FailureModes(), seed: int = 0, side: float = 1.0,
                 position_scale: float = 0.05, rotation_scale: float = 0.5, max_action: float = MAX_ACTION,
                 lift: float = 0.10):
        if side not in (1.0, -1.0):
            raise ValueError(f"side={side!r}: must be +1 or -1 (the rim side along y)")
        self.side = float(side)
        self.grasp_offset = np.array([0.0, self.side * RIM_RADIUS, RIM_HEIGHT])
        self.expert = ScriptedExpert(position_scale, failures, seed=seed, grasp_offset=self.grasp_offset,
                                     close_steps=CLOSE_STEPS, place_height=PLACE_HEIGHT, max_action=max_action,
                                     lift_height=lift)
        self.rotation_scale = float(rotation_scale)
        self._rotation_goal: Optional[np.ndarray] = None

    @property
    def label(self) -> str:
        return self.expert.label

    @property
    def done(self) -> bool:
        return self.expert.done

    @property
    def stage_name(self) -> str:
        return self.expert.stage_name

    def reset(self, seed: Optional[int] = None) -> None:
        self.expert.reset(seed)
        self._rotation_goal = None

    def act(self, tcp: np.ndarray, object_position: np.ndarray, target_position: np.ndarray,
            rotation: Optional[np.ndarray] = None) -> np.ndarray:
        """One policy step.

        Args:
            tcp: Grip-site position [m] (3,), base frame.
            object_position: Bowl body origin [m] (3,), base frame.
            target_position: Where the bowl's origin rests on the plate [m] (3,), base frame.
            rotation: Grip-site rotation (3, 3) (base = world orientation); the first one of an
                episode is the orientation held. None: no rotation command.
        Returns:
            Action (7,) in policy units.
        """
        a = self.expert.act(tcp, object_position, target_position)
        if rotation is not None:
            r = np.asarray(rotation, dtype=float)
            if self._rotation_goal is None:
                self._rotation_goal = r.copy()
            # OSC_POSE applies a world-frame rotation vector on the left: R_goal R^T.
            err = pin.log3(self._rotation_goal @ r.T)
            a[3:6] = np.clip(ROTATION_GAIN * err / self.rotation_scale, -1.0, 1.0)
        return a
