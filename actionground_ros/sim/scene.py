"""MuJoCo pick-and-place scene built from the corrector's own robot description.

ROS-free: imports ``mujoco``, ``numpy`` and :mod:`actionground_ros.core` only.

Scene (all positions in the robot base frame, SI units)::

    z = 0          table top; the robot base (``base_link`` / ``panda_link0``)
                   is the world origin and sits on it
    table          static box below z = 0 (top at ``table_height = 0.0``,
                   the corrector's ``SceneState.table_height`` convention)
    object         free cube (edge ``SimConfig.object_size``), resting on the
                   table or on a static stand of height ``Layout.object_z``
    plate          static disc (radius ``SimConfig.plate_radius``, 10 mm thick)
                   on the table or on a static stand of height ``Layout.target_z``

Robot: the URDF the :class:`~actionground_ros.core.RobotModel` was built from
(``piper_urdf(dh_is_offset=1)`` for the Piper, example-robot-data's
``panda_collision.urdf`` for the Panda -- dynamically identical to the
``panda.urdf`` Pinocchio loads) is compiled by MuJoCo through
:class:`mujoco.MjSpec`, never a hand-written MJCF, so Pinocchio and MuJoCo see
the same masses, COMs, inertias and kinematics (M(q) and G(q) agree to
~1e-14; see ``test/core/test_sim_scene.py``). Pitfalls handled:

* ``body.fuse = 0`` on every body, so fixed-joint links (``gripper_base``,
  ``tcp``, ``panda_hand``, ``panda_hand_tcp``) stay bodies and the EE frame
  ``robot.ee_frame`` exists as a body (plus a site ``ee_site`` on it).
* Joint armature (reflected rotor inertia) = the robot model's own
  (``robot.armature``, the ``model.armature`` Pinocchio adds to M(q); chosen
  by ``RobotModel.piper/panda(armature=...)`` / ``dynamics.armature``, default
  Menagerie's), set on each MjSpec joint, so the plant's M(q) is the
  corrector's; ``body_gravcomp = 0``: gravcomp would make the arm float and
  double-count with the feed-forward below.
* Joint damping: the URDF's ``<dynamics damping>`` is kept (Panda 0.003 N m s
  on the arm, 0.3 N s/m on the fingers; Piper none), ``frictionloss = 0``.
  Both live in MuJoCo's ``qfrc_passive``, which Pinocchio's ``rnea`` does not
  model: the measured effort of a moving Panda joint therefore contains
  ``0.003 * qd`` that the corrector's Euler-Lagrange residual sees as a
  (negligible) model error.
* The Panda URDF's ``<mimic>`` (an equality constraint in MuJoCo) is removed;
  each finger has its own actuator driven to ``gripper_signs[i] * finger0``,
  so both descriptions have nv = n_arm + n_fingers independent dofs, as in
  Pinocchio.
* Self-collision is off (robot geoms ``contype=2, conaffinity=1``: they touch
  the scene, not each other); table contacts with the base and the first link
  are excluded.
* ``integrator = implicitfast``, ``timestep = SimConfig.physics_dt`` (2 ms),
  elliptic friction cone with ``impratio = 10`` (stiff, low-slip grasps).

Actuation (per arm and finger joint, actuator force limits = the URDF efforts
through ``jnt_actfrcrange``):

* ``actuator="position"``: MuJoCo position servos ``f = kp (u - q) - kv qd``
  (kv is integrated implicitly by ``implicitfast``). Each physics step is run
  as ``mj_step1`` / set controls / ``mj_step2``, and the control is
  ``u = q_cmd + b(q, qd) / kp`` where ``b = qfrc_bias = C(q, qd) qd + G(q)``
  is MuJoCo's own bias at the *current* state (from ``mj_step1``). The servo
  force is thus ``kp (q_cmd - q) - kv qd + b``: a PD plus exact gravity (and
  Coriolis) feed-forward, like the real arms' joint controllers, with zero
  steady-state gravity error (a plain position servo would settle at
  ``e = G / kp``). ``SimConfig.gravity_feedforward=False`` gives the plain
  servo.
* ``actuator="torque"``: the sim runs the joint impedance law
  ``tau = kp (q_cmd - q) - kv qd + b(q, qd)`` itself (same b). It is applied
  through actuators ``f = u - kv qd`` with ``u = kp (q_cmd - q) + b`` so that
  the damping term is still treated implicitly by the integrator (an explicit
  ``-kv qd`` is unstable at 500 Hz for joints whose inertia varies 100x, e.g.
  Piper joint1: 0.0066 .. 0.62 kg m^2). The result equals the position mode
  up to round-off; it exists so a harness can say "torque-controlled arm".

Velocity feed-forward (``SimConfig.velocity_feedforward``, default on): the
servo also gets ``kv * qd_cmd``, with ``qd_cmd`` the change of the command over
the sim time since the previous command, for that long after each command
(then zero, so a held command is a standing target). Without it a PD lags a
ramp by ``kv / kp * v`` (64 ms x v, ~0.17 rad at the Piper's 2.7 rad/s).

Contacts: fingers and cube use ``condim = 4`` (torsional friction),
``friction = SimConfig.friction`` (1.0) and ``solref = (2.5 physics_dt, 1)``
(stiffer than MuJoCo's default 0.02 s, so a 10-17 N grip penetrates < 0.5 mm
instead of ~4 mm). The finger target is slew-limited (``gripper_speed``).

In both modes ``effort`` is ``qfrc_actuator`` (the motor torque, including the
feed-forward and after the force limits): what a real ``joint_states.effort``
carries.

Layouts, default gains and start poses: :mod:`.layouts`.

Conventions shared with the corrector:

* ``object_position`` (in :meth:`PickPlaceSim.scene_state`) is the **cube's
  centre** [m] (as in the core demo's toy world and config/<robot>.yaml's
  ``correction.grasp_waypoint_offset``, which is :data:`GRASP_OFFSET`).
* ``target_position`` is the **plate's top centre** [m]; a placed cube's
  centre rests ``object_size / 2`` above it.
* :attr:`PickPlaceSim.object_rest_height` is the z of the cube's *centre*
  when resting on its support (``object_z + object_size / 2``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import mujoco
import numpy as np

from .policies import GRASP_OFFSET
from .layouts import (_IK_SEED, _WN, DEFAULT_GAINS, DOWN_ROTATION, LAYOUTS, START_TCP,  # noqa: F401
                      Layout, get_layout)
from ..core import DynamicsOracle, Phase, RobotModel, SceneState
from ..core.ik import solve_ik

__all__ = [
    "Layout", "LAYOUTS", "get_layout", "SimConfig", "EpisodeStatus", "PickPlaceSim",
    "DEFAULT_GAINS", "START_TCP", "DOWN_ROTATION", "GRASP_OFFSET", "TRUE_PHASE_RADIUS", "TRUE_LIFT_HEIGHT",
    "robot_urdf",
]

_ROOT_BODY = {"piper": "base_link", "panda": "panda_link0"}
_PLATE_THICKNESS = 0.01   # [m]
_STAND_HALF = 0.15        # [m] half-height of the stand boxes (their top is at object_z / target_z)
_TABLE_CENTER = (0.35, 0.0)   # [m] xy of the table centre
_TABLE_HALF = (0.7, 0.7, 0.025)   # [m] half sizes; top at z = 0
#: Cameras of the scene (for image-conditioned policies; rendering: :mod:`.cameras`). ``front``:
#: LIBERO's agentview-like view from in front of the robot and above the table, looking back at
#: the workspace: (position, look-at point) [m] in the base frame per robot, field of view [deg].
#: ``wrist``: on the EE frame, behind and beside the fingers, looking along the tool z axis
#: (the approach direction) at a point ahead of the fingertips: (position, look-at) in the EE
#: frame. MuJoCo cameras look along their -z axis with +y up (the ROS optical frame is this
#: frame turned 180 deg about x).
CAMERAS = {
    "front": dict(parent="world", fovy=45.0,
                  pose={"piper": ((0.9, 0.0, 0.5), (0.2, 0.0, 0.1)),
                        "panda": ((1.3, 0.0, 0.75), (0.4, 0.0, 0.15))}),
    "wrist": dict(parent="ee", fovy=75.0, pose={"*": ((0.06, 0.0, -0.06), (0.0, 0.0, 0.08))}),
}
#: Largest rendered image [px] (MuJoCo's offscreen buffer is allocated at this size).
MAX_CAMERA_SIZE = (1280, 1024)


def _camera_xyaxes(pos, target, up=(0.0, 0.0, 1.0)) -> list:
    """MuJoCo ``xyaxes`` of a camera at ``pos`` looking at ``target`` (its -z axis on the line
    of sight, x to the right, y up, as close to ``up`` as the line of sight allows)."""
    forward = np.asarray(target, float) - np.asarray(pos, float)
    forward /= np.linalg.norm(forward)
    up = np.asarray(up, float)
    if abs(float(forward @ up)) > 0.99:  # looking along `up`: any other reference will do
        up = np.array([1.0, 0.0, 0.0])
    x = np.cross(forward, up)
    x /= np.linalg.norm(x)
    y = np.cross(-forward, x)  # camera z = -forward, y = z cross x
    return [*x.tolist(), *y.tolist()]


#: Horizontal TCP-to-cube / TCP-to-plate distance [m] below which the true phase
#: (:attr:`EpisodeStatus.phase`) counts the hand as near the object / the target
#: (the corrector's default ``phase.grasp_radius`` / ``phase.place_radius``).
TRUE_PHASE_RADIUS = 0.06
#: Height [m] above its last resting height at which a cube in the hand counts as raised
#: in the true phase (the corrector's default ``phase.lift_height``).
TRUE_LIFT_HEIGHT = 0.01


def robot_urdf(robot: RobotModel) -> str:
    """The URDF text MuJoCo compiles for a built-in robot (mesh-free).

    Piper: ``piper_urdf(dh_is_offset=1)``; Panda: ``panda_urdf(collision=True)``.

    Raises:
        ValueError: the robot is not built in (pass ``urdf=`` to
            :class:`PickPlaceSim`).
    """
    if robot.name == "piper":
        from ..core.descriptions.piper import piper_urdf
        return piper_urdf(dh_is_offset=1)
    if robot.name == "panda":
        from ..core.descriptions.panda import panda_urdf
        return panda_urdf(collision=True)
    raise ValueError(f"robot {robot.name!r} is not built in; pass urdf=<its mesh-free URDF text>")


# ---------------------------------------------------------------------------
# Config and status


@dataclass(frozen=True)
class SimConfig:
    """Scene and actuation parameters.

    Attributes:
        physics_dt: Physics time step [s] (500 Hz default).
        actuator: "position" (servos + bias feed-forward) or "torque" (the sim
            runs ``tau = kp (q_cmd - q) - kv qd + b``); see the module docstring.
        kp: Arm stiffness per joint [N m/rad], or None = :data:`DEFAULT_GAINS`.
        kv: Arm damping per joint [N m s/rad], or None = defaults.
        gravity_feedforward: Add MuJoCo's bias ``C qd + G`` to the servo
            (False: plain PD, steady-state error ``G / kp``).
        velocity_feedforward: Servo on the command's velocity too:
            ``kv (qd_cmd - qd)`` with ``qd_cmd`` = (change of the command) /
            (sim time since the previous command), applied for that long after
            each command, then 0 (a held command is a standing target). Removes
            the ramp lag ``kv / kp * v`` (~0.1 rad at 2 rad/s) of a plain PD.
        layout_jitter: Uniform xy jitter [m] of object and plate, from the seed.
        object_size: Cube edge [m] (the Piper opens 0.07 m at most).
        object_mass: Cube mass [kg].
        plate_radius: Plate radius [m].
        friction: Sliding friction coefficient of fingers and cube.
        gripper_speed: Max speed of the finger target [m/s] (per finger).
    """

    physics_dt: float = 0.002
    actuator: str = "position"
    kp: Optional[tuple] = None
    kv: Optional[tuple] = None
    gravity_feedforward: bool = True
    velocity_feedforward: bool = True
    layout_jitter: float = 0.01
    object_size: float = 0.035
    object_mass: float = 0.05
    plate_radius: float = 0.06
    friction: float = 1.0
    gripper_speed: float = 0.1

    def __post_init__(self) -> None:
        def positive(name: str, value, hi: float = math.inf, fix: str = "") -> None:
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)) \
                    or not math.isfinite(value) or not 0.0 < value <= hi:
                raise ValueError(f"SimConfig.{name} must be a finite number in (0, {hi}], got {value!r}"
                                 + (f"; {fix}" if fix else ""))

        positive("physics_dt", self.physics_dt, 0.01, "use e.g. 0.002 (500 Hz); larger steps destabilise contacts")
        if self.actuator not in ("position", "torque"):
            raise ValueError(f"SimConfig.actuator must be 'position' or 'torque', got {self.actuator!r}")
        for name in ("kp", "kv"):
            v = getattr(self, name)
            if v is None:
                continue
            try:
                arr = np.asarray(v, dtype=float)
            except (TypeError, ValueError):
                arr = np.array([np.nan])
            if arr.ndim != 1 or arr.size == 0 or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
                raise ValueError(f"SimConfig.{name} must be a tuple of positive finite numbers, one per arm "
                                 f"joint, or None for the robot defaults; got {v!r}")
        for name in ("gravity_feedforward", "velocity_feedforward"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"SimConfig.{name} must be True or False, got {getattr(self, name)!r}")
        if isinstance(self.layout_jitter, bool) or not isinstance(self.layout_jitter, (int, float)) \
                or not math.isfinite(self.layout_jitter) or not 0.0 <= self.layout_jitter <= 0.02:
            raise ValueError(f"SimConfig.layout_jitter must be in [0, 0.02] m (layouts are checked reachable "
                             f"for that), got {self.layout_jitter!r}")
        positive("object_size", self.object_size, 0.06,
                 "the cube must fit the gripper: at most 0.06 m (Piper opens 0.07 m)")
        if self.object_size < 0.01:
            raise ValueError(f"SimConfig.object_size must be >= 0.01 m (fingers need a face to hold), "
                             f"got {self.object_size!r}")
        positive("object_mass", self.object_mass, 1.0, "use a light object, e.g. 0.05 kg")
        positive("plate_radius", self.plate_radius, 0.12, "use e.g. 0.06 m")
        if self.plate_radius < self.object_size:
            raise ValueError(f"SimConfig.plate_radius ({self.plate_radius}) must be >= object_size "
                             f"({self.object_size}) so the cube fits on the plate")
        positive("friction", self.friction, 5.0, "use e.g. 1.0")
        positive("gripper_speed", self.gripper_speed, 10.0, "use e.g. 0.1 m/s")


@dataclass(frozen=True)
class EpisodeStatus:
    """Task status read from the contacts and the object pose.

    Attributes:
        grasped: Both fingers touch the cube and it touches nothing static
            (table, stands, plate): held and off its support.
        object_on_target: Cube centre within ``plate_radius`` (xy) of the plate
            centre and resting on the plate (bottom within 1 cm of its top).
        released: No robot geom touches the cube.
        success: ``object_on_target and released`` and the cube nearly at rest
            (|v| < 0.05 m/s, |w| < 0.5 rad/s).
        placement_error: xy distance cube centre to plate centre [m].
        object_dropped: Cube centre below the table top or outside the table.
        phase: The true manipulation phase (:class:`~actionground_ros.core.Phase`) from
            the sim's own state, the reference the corrector's phase detector is
            judged against: ``transport`` / ``place`` while the cube is in the hand
            (``grasped``, and since then touched by the robot and by no support) and,
            during this hold, has been :data:`TRUE_LIFT_HEIGHT` above where it last
            rested, with the TCP horizontally farther / nearer than
            :data:`TRUE_PHASE_RADIUS` from the plate centre; ``place`` once it rests on
            the plate (``object_on_target``) or, after it has been carried, while the
            TCP is near the plate (release and retreat); otherwise ``grasp`` with the
            TCP horizontally within :data:`TRUE_PHASE_RADIUS` of the cube, else
            ``approach``.
    """

    grasped: bool
    object_on_target: bool
    released: bool
    success: bool
    placement_error: float
    object_dropped: bool
    phase: Phase = Phase.APPROACH


# ---------------------------------------------------------------------------
# The sim


class PickPlaceSim:
    """MuJoCo pick-and-place scene for one robot (see the module docstring).

    Args:
        robot: The corrector's robot model (Piper or Panda, or any robot with
            ``urdf``).
        config: Scene and actuation parameters.
        urdf: Mesh-free URDF text the robot was built from (default
            :func:`robot_urdf`). It is checked against ``robot`` at build time
            (joint names and EE position at two configurations).

    Attributes:
        robot, config: As given.
        model, data: The MuJoCo model and data (``model`` body positions of
            the plate and the stands change at :meth:`reset`).
        layout: The current :class:`Layout` (after :meth:`reset`).
        start_q: Default arm start pose [rad], gripper pointing down.
        kp, kv: Arm gains in use, shape (n_arm,).
    """

    table_height: float = 0.0

    def __init__(self, robot: RobotModel, config: SimConfig = SimConfig(), urdf: Optional[str] = None) -> None:
        self.robot = robot
        self.config = config
        n = robot.n_arm
        gains = DEFAULT_GAINS.get(robot.name)
        if (config.kp is None or config.kv is None) and gains is None:
            raise ValueError(f"robot {robot.name!r} has no default gains; set SimConfig.kp and SimConfig.kv")
        # The default gains follow the plant's rotor inertia: the same 5 Hz critical-damping rule on
        # Mmax_j + armature_j (armature adds a constant to M_jj), see DEFAULT_GAINS.
        a_arm = np.array([getattr(robot, "armature", {}).get(j, 0.0) for j in robot.arm_joint_names])
        kp = np.asarray(config.kp if config.kp is not None else np.asarray(gains["kp"]) + a_arm * _WN ** 2,
                        dtype=float)
        kv = np.asarray(config.kv if config.kv is not None else np.asarray(gains["kv"]) + 2.0 * a_arm * _WN,
                        dtype=float)
        for name, arr in (("kp", kp), ("kv", kv)):
            if arr.shape != (n,):
                raise ValueError(f"SimConfig.{name} has {arr.size} entries; {robot.name} has {n} arm joints "
                                 f"{robot.arm_joint_names}")
        self.kp, self.kv = kp, kv
        nf = len(robot.gripper_joint_names)
        fkp = gains["finger_kp"][0] if gains else 1000.0
        fkv = gains["finger_kv"][0] if gains else 10.0
        # Finger kv stays critical for finger mass + armature: kv0 = 2 sqrt(kp m) -> 2 sqrt(kp (m + a)).
        a_fing = np.array([getattr(robot, "armature", {}).get(j, 0.0) for j in robot.gripper_joint_names])
        self._kp_all = np.concatenate([kp, np.full(nf, fkp)])
        self._kv_all = np.concatenate([kv, np.sqrt(fkv ** 2 + 4.0 * fkp * a_fing)])
        self._inv_kp = 1.0 / self._kp_all

        self._urdf = urdf if urdf is not None else robot_urdf(robot)
        self.model = self._build()
        self.data = mujoco.MjData(self.model)
        self._index()
        self._check_description()
        self.start_q = self._start_pose()
        self.object_rest_height = 0.0
        self.layout: Optional[Layout] = None
        self._plate_top = np.zeros(3)
        self.reset(0, 0)

    # ------------------------------------------------------------------ build
    def _build(self) -> mujoco.MjModel:
        cfg, robot = self.config, self.robot
        spec = mujoco.MjSpec.from_string(self._urdf)
        spec.compiler.discardvisual = True
        spec.option.timestep = cfg.physics_dt
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
        spec.option.impratio = 10.0
        for b in spec.bodies:
            b.fuse = 0
            b.gravcomp = 0.0
        armature = getattr(robot, "armature", {})
        for j in spec.joints:
            j.armature = float(armature.get(j.name, 0.0))  # the Pinocchio model's (robot.armature)
            j.frictionloss = 0.0
        # The URDF mimic becomes an equality; the fingers get their own actuators instead.
        for eq in list(spec.equalities):
            spec.delete(eq)
        finger_bodies = set()
        for jn in robot.gripper_joint_names:
            finger_bodies.add(spec.joint(jn).parent.name)
        for g in spec.geoms:
            g.contype, g.conaffinity = 2, 1
            if g.parent.name in finger_bodies:
                g.condim = 4
                g.friction = [cfg.friction, 0.005, 0.0001]
                g.solref = [2.5 * cfg.physics_dt, 1.0]  # stiffer than the default 0.02 s: mm-level grip penetration
                g.name = f"finger_{g.parent.name}_{g.id}"
        ee = spec.body(robot.ee_frame)
        if ee is None:
            raise ValueError(f"EE frame {robot.ee_frame!r} is not a body of the URDF")
        ee.add_site(name="ee_site", size=[0.005, 0, 0], rgba=[1, 0, 0, 1])

        wb = spec.worldbody
        root = _ROOT_BODY.get(robot.name, spec.worldbody.first_body().name)
        table = wb.add_body(name="table", pos=[_TABLE_CENTER[0], _TABLE_CENTER[1], -_TABLE_HALF[2]])
        table.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(_TABLE_HALF),
                       rgba=[0.6, 0.45, 0.3, 1], contype=1, conaffinity=3, friction=[1.0, 0.005, 0.0001])
        stand = wb.add_body(name="object_stand", pos=[0, 0, -2 * _STAND_HALF])
        half = 0.5 * cfg.object_size + 0.015
        stand.add_geom(name="object_stand", type=mujoco.mjtGeom.mjGEOM_BOX, size=[half, half, _STAND_HALF],
                       rgba=[0.3, 0.3, 0.7, 1], contype=1, conaffinity=3)
        pstand = wb.add_body(name="plate_stand", pos=[0, 0, -2 * _STAND_HALF])
        pstand.add_geom(name="plate_stand", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                        size=[cfg.plate_radius, _STAND_HALF, 0], rgba=[0.3, 0.6, 0.3, 1], contype=1, conaffinity=3)
        plate = wb.add_body(name="plate", pos=[0, 0, 0])
        plate.add_geom(name="plate", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                       size=[cfg.plate_radius, 0.5 * _PLATE_THICKNESS, 0], pos=[0, 0, 0.5 * _PLATE_THICKNESS],
                       rgba=[0.9, 0.9, 0.95, 1], contype=1, conaffinity=3, friction=[1.0, 0.005, 0.0001])
        plate.add_site(name="plate_top", pos=[0, 0, _PLATE_THICKNESS], size=[0.005, 0, 0])
        obj = wb.add_body(name="object", pos=[0.3, 0, 0.5 * cfg.object_size])
        obj.add_freejoint(name="object_free")
        s = 0.5 * cfg.object_size
        obj.add_geom(name="object", type=mujoco.mjtGeom.mjGEOM_BOX, size=[s, s, s], mass=cfg.object_mass,
                     rgba=[0.8, 0.2, 0.2, 1], contype=1, conaffinity=3, condim=4,
                     solref=[2.5 * cfg.physics_dt, 1.0],
                     friction=[cfg.friction, 0.005, 0.0001])
        obj.add_site(name="object_centre", size=[0.003, 0, 0])
        for other in (root, _child_of(spec, root)):
            if other:
                spec.add_exclude(bodyname1="table", bodyname2=other)
        # Cameras and a light for them: no mass, no contact, no effect on the dynamics.
        wb.add_light(name="camera_light", pos=[0.4, 0.0, 1.5], dir=[0.0, 0.0, -1.0], castshadow=False)
        spec.visual.global_.offwidth, spec.visual.global_.offheight = MAX_CAMERA_SIZE
        for name, cam in CAMERAS.items():
            pos, target = cam["pose"].get(robot.name, cam["pose"].get("*", next(iter(cam["pose"].values()))))
            parent = wb if cam["parent"] == "world" else ee
            up = (0.0, 0.0, 1.0) if cam["parent"] == "world" else (-1.0, 0.0, 0.0)
            c = parent.add_camera(name=f"{name}_camera", pos=list(pos), fovy=cam["fovy"])
            c.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
            c.alt.xyaxes = _camera_xyaxes(pos, target, up)

        for k, jn in enumerate(robot.joint_names):
            act = spec.add_actuator(name=f"act_{jn}", target=jn, trntype=mujoco.mjtTrn.mjTRN_JOINT)
            kp, kv = self._kp_all[k], self._kv_all[k]
            act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
            act.biastype = mujoco.mjtBias.mjBIAS_AFFINE
            act.ctrllimited = 0
            if cfg.actuator == "position":
                act.gainprm[0] = kp
                act.biasprm[0:3] = [0.0, -kp, -kv]
            else:  # torque: f = u - kv qd (damping kept implicit), u computed in step()
                act.gainprm[0] = 1.0
                act.biasprm[0:3] = [0.0, 0.0, -kv]
        for b in spec.bodies:  # keep every body (static scene bodies are moved at reset)
            b.fuse = 0
        model = spec.compile()
        model.body_gravcomp[:] = 0.0
        for jn, value in armature.items():  # the compiled model keeps exactly the robot's armature
            model.dof_armature[model.jnt_dofadr[model.joint(jn).id]] = value
        # Joint limits as hard stops, like the firmware's: MuJoCo's default limit constraint
        # (time constant 20 ms) lets a joint pushed by a contact sink ~1 cm past its range,
        # which a driver rightly reports as a fault. 2 physics steps is the stiffest stable one.
        model.jnt_solref[model.jnt_limited.astype(bool)] = [2.0 * cfg.physics_dt, 1.0]
        return model

    def _index(self) -> None:
        m, robot = self.model, self.robot
        jids = [m.joint(j).id for j in robot.joint_names]
        self._qadr = np.array([m.jnt_qposadr[j] for j in jids], dtype=np.intp)
        self._dadr = np.array([m.jnt_dofadr[j] for j in jids], dtype=np.intp)
        n_all = len(jids)
        # Robot joints come first in the tree: use slices (views, no copies).
        if np.array_equal(self._qadr, np.arange(n_all)) and np.array_equal(self._dadr, np.arange(n_all)):
            self._qs = self._ds = slice(0, n_all)
        else:  # pragma: no cover - the scene adds its bodies after the robot
            raise RuntimeError("robot joints are not the first MuJoCo dofs")
        self._n_all = n_all
        self._na = robot.n_arm
        self._obj_body = m.body("object").id
        self._obj_qadr = m.jnt_qposadr[m.joint("object_free").id]
        self._obj_dadr = m.jnt_dofadr[m.joint("object_free").id]
        self._obj_geom = m.geom("object").id
        self._ee_site = m.site("ee_site").id
        self._plate_body = m.body("plate").id
        self._stand_body = m.body("object_stand").id
        self._pstand_body = m.body("plate_stand").id
        robot_bodies = set()
        root = m.body(_ROOT_BODY.get(robot.name, m.body(1).name)).id
        for b in range(m.nbody):
            bb = b
            while bb not in (0, root):
                bb = m.body_parentid[bb]
            if bb == root:
                robot_bodies.add(b)
        self._robot_geom = np.array([m.geom_bodyid[g] in robot_bodies for g in range(m.ngeom)])
        finger_bodies = [m.jnt_bodyid[m.joint(j).id] for j in robot.gripper_joint_names]
        self._finger_geoms = [np.flatnonzero(m.geom_bodyid == b) for b in finger_bodies]
        # finger index of each geom (-1: not a finger), so the contact check is one lookup
        self._finger_of_geom = np.full(m.ngeom, -1, dtype=np.intp)
        for i, fg in enumerate(self._finger_geoms):
            self._finger_of_geom[fg] = i
        self._static_geom = np.zeros(m.ngeom, dtype=bool)
        for name in ("table", "object_stand", "plate_stand", "plate"):
            self._static_geom[m.geom(name).id] = True
        self._u = np.zeros(n_all)
        self._ff = np.zeros(n_all)
        self._qd_ff = np.zeros(self._na)
        self._t_cmd = 0.0
        self._ff_until = -1.0
        self._target = np.zeros(n_all)
        self._signs = np.asarray(robot.gripper_signs, dtype=float)

    def _check_description(self) -> None:
        """The compiled MuJoCo robot must be the Pinocchio robot (FK at two q)."""
        oracle = DynamicsOracle(self.robot)
        m, d = self.model, mujoco.MjData(self.model)
        rng = np.random.default_rng(1)
        env = self.robot.envelope()
        for _ in range(2):
            qf = self.robot.neutral_q()
            qf[self.robot.arm_q_index] = rng.uniform(env.lower, env.upper)
            d.qpos[self._qs] = qf[self.robot.layout_q_index]
            mujoco.mj_kinematics(m, d)
            p_pin = oracle.fk(qf).translation
            p_mj = d.site_xpos[self._ee_site]
            if np.max(np.abs(p_pin - p_mj)) > 1e-6:
                raise ValueError(f"the MuJoCo scene's URDF does not match the robot model {self.robot.name!r}: "
                                 f"EE at {p_mj} vs Pinocchio {p_pin} (different description or dh_is_offset?)")

    def _start_pose(self) -> np.ndarray:
        robot = self.robot
        oracle = DynamicsOracle(robot)
        env = robot.envelope()
        qf = robot.neutral_q()
        seed = _IK_SEED.get(robot.name)
        if seed is not None:
            qf[robot.arm_q_index] = seed
        if robot.name not in START_TCP:
            return qf[robot.arm_q_index].copy()
        q = solve_ik(oracle, qf, np.array(START_TCP[robot.name]), DOWN_ROTATION[robot.name],
                     iterations=500, bounds=(env.lower, env.upper))
        return q[robot.arm_q_index].copy()

    # ------------------------------------------------------------------ episode
    def reset(self, layout: int = 0, seed: int = 0, q0: Optional[np.ndarray] = None) -> None:
        """Start an episode.

        Arm to ``q0`` (default :attr:`start_q`), gripper open, velocities zero,
        the cube resting on its support and the plate placed at the layout's
        positions plus a uniform xy jitter of +-``layout_jitter`` drawn from
        ``seed``; then ``mj_forward``, time 0. The same (layout, seed, q0)
        gives a bit-identical episode under the same commands.

        Raises:
            ValueError: bad layout index or q0.
        """
        cfg, m, d = self.config, self.model, self.data
        lay = get_layout(self.robot.name, layout) if self.robot.name in LAYOUTS else \
            Layout("T0", (0.3, 0.1), (0.3, -0.1))
        q0 = self.start_q if q0 is None else self._check_q(q0, "q0")
        rng = np.random.default_rng(seed)
        j = cfg.layout_jitter
        oxy = np.asarray(lay.object_xy) + rng.uniform(-j, j, 2)
        txy = np.asarray(lay.target_xy) + rng.uniform(-j, j, 2)
        mujoco.mj_resetData(m, d)
        # Static scene bodies: stands poke out of the table by object_z / target_z,
        # or hide inside it when 0.
        m.body_pos[self._stand_body] = (oxy[0], oxy[1], (lay.object_z if lay.object_z > 0 else -0.01) - _STAND_HALF)
        m.body_pos[self._pstand_body] = (txy[0], txy[1], (lay.target_z if lay.target_z > 0 else -0.01) - _STAND_HALF)
        m.body_pos[self._plate_body] = (txy[0], txy[1], lay.target_z)
        self.object_rest_height = lay.object_z + 0.5 * cfg.object_size
        d.qpos[self._obj_qadr:self._obj_qadr + 3] = (oxy[0], oxy[1], self.object_rest_height)
        d.qpos[self._obj_qadr + 3:self._obj_qadr + 7] = (1.0, 0.0, 0.0, 0.0)
        d.qpos[self._qs][:self._na] = q0
        finger0 = self.robot.gripper_range[1] if self.robot.gripper_range else 0.0
        self._finger_cmd = self._finger = float(finger0)
        self._target[:self._na] = q0
        self._target[self._na:] = self._signs * self._finger
        d.qpos[self._qs][self._na:] = self._target[self._na:]
        self._t_cmd, self._ff_until = 0.0, -1.0
        self._qd_ff[:] = 0.0
        self._fill_ctrl()
        mujoco.mj_forward(m, d)
        self.layout = lay
        self._plate_top = np.array([txy[0], txy[1], lay.target_z + _PLATE_THICKNESS])
        self._t_goal = 0.0
        self._carried = False  # the cube has been held off its support (true phase)
        self._in_hand = False  # held off its support and still touched by the robot only
        self._raised = False  # in the hand and lifted TRUE_LIFT_HEIGHT above its rest
        self._rest_z = self.object_rest_height  # cube centre z when it last rested on a support

    def _check_q(self, q: np.ndarray, what: str) -> np.ndarray:
        arr = np.asarray(q, dtype=float)
        if arr.shape != (self._na,):
            raise ValueError(f"{what} must have shape ({self._na},) (arm joints {self.robot.arm_joint_names}), "
                             f"got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{what} must be finite, got {arr}")
        return arr

    def set_joint_command(self, q_cmd: np.ndarray, gripper: Optional[float] = None) -> None:
        """Set the arm joint target [rad] (n_arm,) and optionally the finger-0
        target [m] (within ``robot.gripper_range``; None keeps the last).
        The command is held until the next call (zero-order hold).

        Raises:
            ValueError: wrong shape, non-finite values, gripper out of range.
        """
        q = self._check_q(q_cmd, "q_cmd")
        if gripper is not None:
            g = float(gripper)
            rng = self.robot.gripper_range
            if rng is None:
                raise ValueError(f"robot {self.robot.name!r} has no gripper; pass gripper=None")
            lo, hi = min(rng), max(rng)
            if not math.isfinite(g) or not lo - 1e-9 <= g <= hi + 1e-9:
                raise ValueError(f"gripper must be a finite finger-0 position in [{lo}, {hi}] m "
                                 f"(robot.gripper_range (closed, open) = {rng}), got {gripper!r}")
            self._finger_cmd = min(max(g, lo), hi)
        if self.config.velocity_feedforward:
            t = self.data.time
            dt = t - self._t_cmd
            if dt > 0.5 * self.config.physics_dt:
                np.subtract(q, self._target[:self._na], out=self._qd_ff)
                self._qd_ff /= dt
                self._t_cmd = t
                self._ff_until = t + dt - 1e-9
        self._target[:self._na] = q

    def _fill_ctrl(self) -> None:
        """Actuator controls from the targets and the current bias (after mj_step1)."""
        d = self.data
        u = self._u
        ff = self._ff
        if self.config.gravity_feedforward:
            ff[:] = d.qfrc_bias[self._ds]
        else:
            ff[:] = 0.0
        if d.time < self._ff_until:  # velocity feed-forward of the current command
            ff[:self._na] += self._kv_all[:self._na] * self._qd_ff
        if self.config.actuator == "position":
            np.multiply(ff, self._inv_kp, out=u)
            u += self._target
        else:
            np.subtract(self._target, d.qpos[self._qs], out=u)
            u *= self._kp_all
            u += ff
        d.ctrl[:self._n_all] = u

    def step(self, duration: float) -> None:
        """Advance the physics by ``duration`` [s] under the current command.

        Runs ``round(duration / physics_dt)`` steps when ``duration`` is a
        multiple of ``physics_dt``. Otherwise the requested times are
        accumulated, so the sim clock never drifts from the caller's (``time``
        stays within half a physics step of the sum of the durations since
        :meth:`reset`): at the Piper's 200 Hz (5 ms) and the default 2 ms
        physics, successive ``step(0.005)`` calls run 2, 3, 2, 3, ... steps;
        at the Panda's 1 kHz, ``step(0.001)`` runs 1, 0, 1, 0, ... steps (use
        ``SimConfig(physics_dt=0.001)`` for one physics step per command).

        Raises:
            ValueError: ``duration`` is not a positive finite number.
        """
        duration = float(duration)
        if not math.isfinite(duration) or duration <= 0.0:
            raise ValueError(f"step duration must be a positive finite number of seconds, got {duration!r}")
        self._t_goal += duration
        n = int(math.floor((self._t_goal - self.data.time) / self.config.physics_dt + 0.5 + 1e-9))
        m, d = self.model, self.data
        dmax = self.config.gripper_speed * self.config.physics_dt
        signs, na, target = self._signs, self._na, self._target
        step1, step2, fill = mujoco.mj_step1, mujoco.mj_step2, self._fill_ctrl
        for _ in range(n):
            if self._finger != self._finger_cmd:
                delta = self._finger_cmd - self._finger
                self._finger = self._finger_cmd if abs(delta) <= dmax else self._finger + math.copysign(dmax, delta)
                target[na:] = signs * self._finger
            step1(m, d)
            fill()
            step2(m, d)

    # ------------------------------------------------------------------ readouts
    @property
    def time(self) -> float:
        """Sim time [s]."""
        return float(self.data.time)

    @property
    def q(self) -> np.ndarray:
        """Arm joint positions [rad], (n_arm,) (copy)."""
        return self.data.qpos[self._qs][:self._na].copy()

    @property
    def qd(self) -> np.ndarray:
        """Arm joint velocities [rad/s], (n_arm,) (copy)."""
        return self.data.qvel[self._ds][:self._na].copy()

    @property
    def effort(self) -> np.ndarray:
        """Arm actuator torques ``qfrc_actuator`` [N m], (n_arm,) (copy)."""
        return self.data.qfrc_actuator[self._ds][:self._na].copy()

    @property
    def gripper_position(self) -> float:
        """Finger-0 position [m]."""
        return float(self.data.qpos[self._na]) if self._n_all > self._na else 0.0

    @property
    def gripper_command(self) -> float:
        """Commanded finger-0 position [m] (before the slew limit)."""
        return self._finger_cmd

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Arm then gripper joint names (``robot.joint_names``)."""
        return self.robot.joint_names

    def joint_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q [rad|m], qd, effort (``qfrc_actuator`` [N m|N]) of all joints in
        :attr:`joint_names` order (copies)."""
        d = self.data
        return d.qpos[self._qs].copy(), d.qvel[self._ds].copy(), d.qfrc_actuator[self._ds].copy()

    def tcp_position(self) -> np.ndarray:
        """Position [m] (3,) of the EE frame ``robot.ee_frame``."""
        return self.data.site_xpos[self._ee_site].copy()

    def tcp_rotation(self) -> np.ndarray:
        """Rotation (3, 3) of the EE frame."""
        return self.data.site_xmat[self._ee_site].reshape(3, 3).copy()

    def object_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Cube centre position [m] (3,) and orientation quaternion wxyz (4,)."""
        a = self._obj_qadr
        return self.data.qpos[a:a + 3].copy(), self.data.qpos[a + 3:a + 7].copy()

    def object_velocity(self) -> tuple[np.ndarray, np.ndarray]:
        """Cube linear velocity [m/s] (world) and angular velocity [rad/s] (body frame)."""
        a = self._obj_dadr
        return self.data.qvel[a:a + 3].copy(), self.data.qvel[a + 3:a + 6].copy()

    def target_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Plate top centre [m] (3,) and orientation wxyz (4,) (always level)."""
        return self._plate_top.copy(), np.array([1.0, 0.0, 0.0, 0.0])

    def scene_state(self) -> SceneState:
        """The corrector's input: q, qd, effort of every joint in :attr:`joint_names`
        order (arm then gripper, as ``joint_states`` carries them: the phase detector
        reads the measured finger opening); object (cube centre) and target (plate top
        centre) positions; table height; sim time."""
        q, qd, effort = self.joint_state()
        return SceneState(q=q, qd=qd, effort=effort, object_position=self.object_pose()[0],
                          target_position=self._plate_top.copy(), table_height=self.table_height, time=self.time)

    @property
    def warnings(self) -> int:
        """Total MuJoCo warnings since reset (sum of ``data.warning[i].number``)."""
        return int(sum(int(w.number) for w in self.data.warning))

    def _contacts(self) -> tuple[bool, bool, bool]:
        """(both fingers touch the cube, any robot geom touches it, a static geom touches it)."""
        d = self.data
        if d.ncon == 0:
            return False, False, False
        pairs = d.contact.geom[:d.ncon]
        og = self._obj_geom
        hit = (pairs[:, 0] == og) | (pairs[:, 1] == og)
        if not hit.any():
            return False, False, False
        other = np.where(pairs[hit, 0] == og, pairs[hit, 1], pairs[hit, 0])
        touching = self._finger_of_geom[other]
        fingers = bool(self._finger_geoms) and all((touching == i).any() for i in range(len(self._finger_geoms)))
        return fingers, bool(self._robot_geom[other].any()), bool(self._static_geom[other].any())

    def status(self) -> EpisodeStatus:
        """The task status now (see :class:`EpisodeStatus`)."""
        cfg = self.config
        pos, _ = self.object_pose()
        v, w = self.object_velocity()
        fingers, robot_touch, static_touch = self._contacts()
        err = float(np.hypot(pos[0] - self._plate_top[0], pos[1] - self._plate_top[1]))
        bottom = pos[2] - 0.5 * cfg.object_size
        on_target = err < cfg.plate_radius and abs(bottom - self._plate_top[2]) < 0.01
        released = not robot_touch
        at_rest = float(np.linalg.norm(v)) < 0.05 and float(np.linalg.norm(w)) < 0.5
        tx, ty = pos[0] - _TABLE_CENTER[0], pos[1] - _TABLE_CENTER[1]
        dropped = pos[2] < self.table_height or abs(tx) > _TABLE_HALF[0] or abs(ty) > _TABLE_HALF[1]
        held = bool(fingers and not static_touch)
        # In the hand: held, and since then off every support and touched by the robot (a
        # cube turning in the fingers loses one finger's contact for a moment).
        self._in_hand = held or (self._in_hand and robot_touch and not static_touch)
        if static_touch and not self._in_hand:
            self._rest_z = float(pos[2])  # resting (or pushed) on a support
        # Raised: in the hand and, during this hold, TRUE_LIFT_HEIGHT above where it rested.
        self._raised = self._in_hand and (self._raised or pos[2] >= self._rest_z + TRUE_LIFT_HEIGHT)
        return EpisodeStatus(grasped=held, object_on_target=bool(on_target),
                             released=bool(released), success=bool(on_target and released and at_rest),
                             placement_error=err, object_dropped=bool(dropped),
                             phase=self._true_phase(pos, self._raised, bool(on_target)))

    def _true_phase(self, pos: np.ndarray, raised: bool, on_target: bool) -> Phase:
        """The true phase (see :attr:`EpisodeStatus.phase`); remembers that the cube was carried."""
        tcp = self.data.site_xpos[self._ee_site]
        r = TRUE_PHASE_RADIUS
        near_target = math.hypot(tcp[0] - self._plate_top[0], tcp[1] - self._plate_top[1]) < r
        if raised:
            self._carried = True
            return Phase.PLACE if near_target else Phase.TRANSPORT
        if on_target or (self._carried and near_target):
            return Phase.PLACE
        return Phase.GRASP if math.hypot(tcp[0] - pos[0], tcp[1] - pos[1]) < r else Phase.APPROACH


def _child_of(spec: mujoco.MjSpec, body_name: str) -> Optional[str]:
    """Name of the first child body of ``body_name`` (the first moving link)."""
    b = spec.body(body_name)
    if b is None:
        return None
    c = b.first_body()
    return c.name if c is not None else None
