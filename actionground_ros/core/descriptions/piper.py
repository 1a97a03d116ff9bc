"""Built-in AgileX Piper robot description (6-DoF arm + 2-finger gripper).

The URDF is generated at run time from the parameter tables below; no mesh or
vendor file is needed. Only ``numpy`` and the standard library are imported.

Credits:
    Numbers from AgileX Robotics, ``agx_arm_urdf`` (commit 1ee5659, piper +
    gripper xacro), ``Piper_ros_moveit`` (branch ros-humble-moveit, commit
    819a27f) and ``piper_sdk`` 0.6.2 (``piper_fk.py``, ``piper_param_manager.py``
    and the CAN interface docstrings), all MIT licensed. Joint ranges were also
    compared against the MuJoCo Menagerie ``agilex_piper`` model (MIT).

What was taken from AgileX (facts, copied as numbers):
    * Joint origins (xyz [m], rpy [rad]) and axes: ``agx_arm_urdf`` for
      ``dh_is_offset=1`` (current firmware), ``Piper_ros_moveit`` humble for
      ``dh_is_offset=0``. These reproduce ``piper_sdk``'s
      ``C_PiperForwardKinematics(dh_is_offset=...)`` flange position to about
      0.1 mm. The two conventions differ only in the zero offsets of joint2
      and joint3 (2 deg each) plus rounding, so the link frames -- and hence
      the masses, COMs and geometry expressed in them -- are the same.
    * Link masses [kg] and centres of mass [m]: ``agx_arm_urdf`` + gripper
      xacro (the newest AgileX numbers, 4.66 kg in total), used for both
      conventions. ``base_link`` also keeps its agx inertia tensor (it is
      plausible, and it never enters the fixed-base dynamics).
    * Joint limits: the intersection of all sources, see ``LIMITS``, except
      two third-party typos (``TYPOS``); the vendor's own tables are
      ``SDK_JOINT_LIMITS`` and ``FIRMWARE_JOINT_LIMITS_DEG``.

What was chosen by us:
    * Inertia tensors of the moving links. The agx tensors are not credible
      (radius of gyration 0.24 m for link2, 0.17 m for link3, 0.47 m for the
      7 g flange; several become indefinite when reinterpreted about the link
      origin). Each moving link instead gets the inertia, about its own
      centroid, of a uniform solid primitive (box or cylinder) with the link's
      approximate real dimensions and the agx mass; that tensor is applied at
      the agx COM, with its principal axes along the link-frame axes. Solid
      primitives are positive definite and satisfy the triangle inequality
      strictly. The choice affects only the inertia matrix M(q) and the
      Coriolis/centrifugal terms C(q, v); the gravity torque G(q) depends on
      masses and COMs only and is therefore identical to ``agx_arm_urdf``.
      Treat the tensors as plausible placeholders until identified on the
      robot.
    * The primitive shapes themselves (``<visual>`` and ``<collision>`` use
      the same primitive that defines the inertia): a mesh-free description
      that Pinocchio and MuJoCo (``MjModel.from_xml_string``) both load.
      The primitives are approximate envelopes, not CAD.
    * The tool centre point ``tcp`` (see ``TCP_OFFSET``).
    * Joint names ``joint7``/``joint8`` and links ``link7``/``link8`` for
      the fingers (Piper_ros_moveit names; agx calls them
      ``gripper_joint1``/``gripper_joint2`` and ``gripper_link1``/``gripper_link2``).

Frames:
    ``base_link`` is the root (no world link). ``link6`` is the flange
    (``FLANGE_FRAME``), ``gripper_base`` is fixed to it with identity pose,
    ``tcp`` (``EE_FRAME``) is a fixed, massless frame.

Gripper:
    ``joint8`` mirrors ``joint7`` on the real gripper (``joint8 = -joint7``).
    By default no ``<mimic>`` tag is written, so Pinocchio sees 8 independent
    coordinates (nq = nv = 8); pass ``mimic_gripper=True`` to add it.
"""

from __future__ import annotations

import math
from types import MappingProxyType
from typing import Mapping, NamedTuple

import numpy as np

__all__ = [
    "JOINT_NAMES_ARM",
    "JOINT_NAMES_GRIPPER",
    "BASE_FRAME",
    "FLANGE_FRAME",
    "EE_FRAME",
    "TCP_OFFSET",
    "LIMITS",
    "SDK_JOINT_LIMITS",
    "FIRMWARE_JOINT_LIMITS_DEG",
    "FIRMWARE_MAX_JOINT_SPEED",
    "FIRMWARE_MAX_JOINT_ACC",
    "TYPOS",
    "ARMATURE_MENAGERIE",
    "LINKS",
    "JOINT_ORIGINS",
    "DH_IS_OFFSET_VALUES",
    "Primitive",
    "LinkParams",
    "link_inertia",
    "piper_urdf",
]

JOINT_NAMES_ARM: tuple[str, ...] = ("joint1", "joint2", "joint3", "joint4", "joint5", "joint6")
"""Arm joint names, base to flange."""

JOINT_NAMES_GRIPPER: tuple[str, ...] = ("joint7", "joint8")
"""Finger joint names. joint7 opens along -y of link6, joint8 = -joint7 opens along +y."""

BASE_FRAME: str = "base_link"
FLANGE_FRAME: str = "link6"
EE_FRAME: str = "tcp"

DH_IS_OFFSET_VALUES: tuple[int, ...] = (0, 1)
"""Valid values of ``dh_is_offset`` (as in ``piper_sdk``)."""

TCP_OFFSET: tuple[float, float, float] = (0.0, 0.0, 0.1358)
"""Position [m] of ``tcp`` in ``link6`` (orientation = link6's).

It is the midpoint between the fingertips: both AgileX gripper descriptions
(agx_arm_urdf and Piper_ros_moveit) place both finger joint frames at
z = 0.1358 m on the link6 z axis (the approach axis), and the finger bodies
extend from there back toward the flange (finger COMs 49 mm behind it;
the Menagerie finger collision boxes span 0..60 mm behind it), so this point
is the fingertip end of the gripper. Because the fingers move symmetrically
along +-y of link6, the midpoint of the two finger frames stays at this
point for any opening. Without the gripper ``tcp`` coincides with ``link6``.
The centre of the distal finger pads would be about 15 mm closer to the
flange (z ~ 0.121 m) if a grasp centre is preferred.
"""

_SDK_MAX_JOINT_SPEED = 3.0  # [rad/s] piper_sdk / CAN 0x474: 0..3000 x 0.001 rad/s

LIMITS: Mapping[str, tuple[float, float, float, float]] = MappingProxyType(
    {
        # name: (lower, upper, velocity, effort)
        # units: revolute [rad], [rad/s], [N m]; prismatic [m], [m/s], [N].
        # Sources: SDK = piper_sdk 0.6.2 piper_param_manager soft limits (same as
        # piper_can_protocol.md a.2); AGX = agx_arm_urdf; MOVEIT = Piper_ros_moveit
        # humble URDF; MENAGERIE = mujoco_menagerie agilex_piper/piper.xml.
        # Velocity 3.0 rad/s = SDK max joint speed (all URDF values are >= 3 or 0).
        # Effort 100 N m = AGX = MOVEIT (Menagerie forcerange +-100).
        #
        # +-2.6179: SDK (AGX 2.6179938, MENAGERIE and Piper_ros noetic 2.618).
        # MOVEIT's upper 2.168 is a typo of 2.618 and not taken (see TYPOS).
        "joint1": (-2.6179, 2.6179, _SDK_MAX_JOINT_SPEED, 100.0),
        # [0, 3.14]: SDK, MOVEIT, MENAGERIE (AGX 3.1415926).
        "joint2": (0.0, 3.14, _SDK_MAX_JOINT_SPEED, 100.0),
        # lower -2.967: SDK, MOVEIT (AGX -2.9670597). MENAGERIE's -2.697 is a
        # typo of -2.967 and not taken (see TYPOS). upper 0: all.
        "joint3": (-2.967, 0.0, _SDK_MAX_JOINT_SPEED, 100.0),
        # +-1.745: SDK, MOVEIT (AGX 1.7453292, MENAGERIE 1.832).
        "joint4": (-1.745, 1.745, _SDK_MAX_JOINT_SPEED, 100.0),
        # +-1.22: SDK, MOVEIT, MENAGERIE (AGX 1.2217304).
        "joint5": (-1.22, 1.22, _SDK_MAX_JOINT_SPEED, 100.0),
        # +-2.09439: SDK (MOVEIT 2.0944, AGX 2.0943951, MENAGERIE 3.14).
        "joint6": (-2.09439, 2.09439, _SDK_MAX_JOINT_SPEED, 100.0),
        # Fingers, each [0, 0.035] m: SDK gripper_range [0, 0.07] m total / 2,
        # MOVEIT and MENAGERIE [0, 0.035] (AGX [0, 0.05]).
        # Velocity 1.0 m/s: MOVEIT (AGX 3.0). Effort 10 N: AGX = MOVEIT
        # (Menagerie finger forcerange +-10).
        "joint7": (0.0, 0.035, 1.0, 10.0),
        "joint8": (-0.035, 0.0, 1.0, 10.0),
    }
)
"""Per-joint limits ``name -> (lower, upper, velocity, effort)``; the
intersection of all sources except the values in :data:`TYPOS` (see the
comments in the source). This is what our URDF writes."""

SDK_JOINT_LIMITS: Mapping[str, tuple[float, float]] = MappingProxyType({
    "joint1": (-2.6179, 2.6179),
    "joint2": (0.0, 3.14),
    "joint3": (-2.967, 0.0),
    "joint4": (-1.745, 1.745),
    "joint5": (-1.22, 1.22),
    "joint6": (-2.09439, 2.09439),
})
"""The vendor's joint table [rad]: piper_sdk 0.6.2 ``piper_param_manager.py``
(``C_PiperParamManager`` joint_limit), repeated in the ``JointCtrl`` docstring
and in ``ArmMsgMotorAngleLimitMaxSpdSet`` (0x474). The SDK's CHANGELOG says
these were "slightly reduced" from the degree table so that a conversion of
radians to degrees cannot exceed the arm's limit."""

FIRMWARE_JOINT_LIMITS_DEG: Mapping[str, tuple[float, float]] = MappingProxyType({
    "joint1": (-150.0, 150.0),
    "joint2": (0.0, 180.0),
    "joint3": (-170.0, 0.0),
    "joint4": (-100.0, 100.0),
    "joint5": (-70.0, 70.0),
    "joint6": (-120.0, 120.0),
})
"""The firmware's own joint table [deg]: the "limit(angle)" column next to
:data:`SDK_JOINT_LIMITS` in piper_sdk 0.6.2 (``piper_param_manager.py``,
``JointCtrl`` docstring, ``ArmMsgMotorAngleLimitMaxSpdSet`` 0x474, whose unit
is 0.1 deg). What a Piper with factory settings is taken to report in 0x473
(the simulator does; a real arm's answer is read at configure)."""

FIRMWARE_MAX_JOINT_SPEED = 3.0
"""[rad/s] 0x474 max joint speed range 0..3000 x 0.001 rad/s (docstring table [0, 3.0])."""
FIRMWARE_MAX_JOINT_ACC = 5.0
"""[rad/s^2] 0x475 max joint acceleration range 0..500 x 0.01 rad/s^2."""

TYPOS: Mapping[tuple[str, str, str], str] = MappingProxyType({
    ("Piper_ros_moveit humble URDF", "joint1", "upper"):
        "2.168 rad (124.2 deg) is a typo of 2.618 (150 deg): the same file's lower is -2.618, "
        "Piper_ros noetic says 2.618, agx_arm_urdf 2.6179938, the SDK table 2.6179 = +-150 deg, "
        "the 0x474 docstring +-150.0 deg; every other vendor limit is a round degree value",
    ("MuJoCo Menagerie agilex_piper", "joint3", "lower"):
        "-2.697 rad (-154.5 deg) is a typo of -2.967 (-170 deg): the SDK table says -2.967 = "
        "-170 deg, the 0x474 docstring -170 deg, agx_arm_urdf -2.9670597 and both Piper_ros "
        "URDFs -2.967; Menagerie is derived from the vendor description, not a vendor source",
})
"""Third-party values our table does not take, ``(source, joint, end) -> why``:
decided against the vendor's documentation (piper_sdk tables and docstrings,
AgileX's URDFs). Both are digit transpositions off a round degree value."""

ARMATURE_MENAGERIE: Mapping[str, float] = MappingProxyType(
    {name: 0.005 for name in JOINT_NAMES_ARM + JOINT_NAMES_GRIPPER}
)
"""Reflected rotor inertia (MuJoCo ``armature``) per joint [kg m^2] (arm
joints) or [kg] (the prismatic fingers), added to the diagonal of M(q).

Source: MuJoCo Menagerie ``agilex_piper/piper.xml`` (cd165455), default class
``piper``: ``<joint frictionloss="0.3" armature="0.005"/>``, inherited by the
finger class. AgileX publishes no rotor inertia or gear ratio (not in
``agx_arm_urdf``, ``Piper_ros_moveit`` or ``piper_sdk`` 0.6.2), so there is
no vendor value; Menagerie's is a modelling choice of its authors, not a
measurement (an older Menagerie version, 0bee963, had 0.1). Replace it by an
identified value once the arm is identified. Used by ``RobotModel.piper(armature="menagerie")``
(the default) and, through it, by the MuJoCo scene.
"""


class Primitive(NamedTuple):
    """A solid primitive in a link frame.

    Attributes:
        kind: ``"box"`` or ``"cylinder"``.
        size: box full edge lengths (x, y, z) [m]; cylinder (radius, length) [m].
        axis: cylinder axis, one of ``"x"``, ``"y"``, ``"z"`` (ignored for boxes).
        center: primitive centre in the link frame [m].
    """

    kind: str
    size: tuple[float, ...]
    axis: str
    center: tuple[float, float, float]


class LinkParams(NamedTuple):
    """Inertial and geometric parameters of one link (link frame).

    Attributes:
        mass: mass [kg] (agx_arm_urdf).
        com: centre of mass [m] (agx_arm_urdf).
        primitive: geometry used for visual, collision and (except for the
            base) the inertia tensor.
        inertia: explicit inertia about the COM ``(ixx, ixy, ixz, iyy, iyz, izz)``
            [kg m^2], or ``None`` to derive it from ``primitive``.
    """

    mass: float
    com: tuple[float, float, float]
    primitive: Primitive
    inertia: tuple[float, float, float, float, float, float] | None = None


# Masses and COMs: agx_arm_urdf @1ee5659 (piper_description.urdf + gripper xacro).
# Primitive dimensions: ours (approximate envelopes of the real links).
LINKS: Mapping[str, LinkParams] = MappingProxyType(
    {
        "base_link": LinkParams(
            1.02,
            (-0.00473641164191482, 2.56829134630247e-05, 0.041451518036016),
            Primitive("cylinder", (0.05, 0.075), "z", (0.0, 0.0, 0.0375)),
            # agx tensor kept (radius of gyration 0.053 m, plausible).
            (0.00267433, -0.00000073, -0.00017389, 0.00282612, 0.0000004, 0.00089624),
        ),
        # Shoulder housing around the joint2 motor (joint2 axis = link1 y).
        "link1": LinkParams(
            0.71,
            (0.00032, -0.00041, -0.00348),
            Primitive("cylinder", (0.045, 0.09), "y", (0.0, 0.0, 0.0)),
        ),
        # Upper arm, joint2 -> joint3 along +x (0.28503 m); starts clear of the
        # shoulder housing.
        "link2": LinkParams(
            1.16,
            (0.21852, -0.00861, 0.00126),
            Primitive("box", (0.285, 0.05, 0.06), "x", (0.1725, 0.0, 0.0)),
        ),
        # Forearm, joint3 -> wrist centre along -y (0.25075 m); stops short of
        # the wrist so it cannot touch link5.
        "link3": LinkParams(
            0.5,
            (-0.01999, -0.14808, -0.00053),
            Primitive("cylinder", (0.03, 0.20), "y", (-0.011, -0.11, 0.0)),
        ),
        # Wrist housing around the joint5 motor (joint5 axis = link4 y).
        "link4": LinkParams(
            0.38,
            (0.00013, -0.00076, -0.00394),
            Primitive("cylinder", (0.032, 0.07), "y", (0.0, 0.0, 0.0)),
        ),
        # Wrist, wrist centre -> flange along -y (0.091 m), joint6 motor.
        "link5": LinkParams(
            0.383,
            (0.00018, -0.06104, -0.00227),
            Primitive("cylinder", (0.03, 0.05), "y", (0.0, -0.06, 0.0)),
        ),
        # Flange disc.
        "link6": LinkParams(
            0.007,
            (-0.00003, 0.00006, -0.002),
            Primitive("cylinder", (0.03, 0.006), "z", (0.0, 0.0, -0.003)),
        ),
        # Gripper housing on the flange (fingers travel along y).
        "gripper_base": LinkParams(
            0.45,
            (-0.000183807162235591, 8.05033155577911e-05, 0.0321436689908876),
            Primitive("box", (0.05, 0.11, 0.07), "x", (0.0, 0.0, 0.035)),
        ),
        # Fingers (finger frame at the fingertip; finger extends along -y,
        # opening direction +z; inner face 1 mm off the centre plane).
        "link7": LinkParams(
            0.025,
            (0.00065123185041968, -0.0491929869131989, 0.00972258769184025),
            Primitive("box", (0.02, 0.06, 0.012), "x", (0.0, -0.03, 0.007)),
        ),
        "link8": LinkParams(
            0.025,
            (0.00065123185041968, -0.0491929869131989, 0.00972258769184025),
            Primitive("box", (0.02, 0.06, 0.012), "x", (0.0, -0.03, 0.007)),
        ),
    }
)
"""Link parameters ``name -> LinkParams``."""


class _Joint(NamedTuple):
    name: str
    kind: str
    parent: str
    child: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    axis: tuple[float, float, float]


def _arm_and_gripper(
    o: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]],
) -> tuple[_Joint, ...]:
    z = (0.0, 0.0, 1.0)
    return (
        _Joint("joint1", "revolute", "base_link", "link1", *o["joint1"], z),
        _Joint("joint2", "revolute", "link1", "link2", *o["joint2"], z),
        _Joint("joint3", "revolute", "link2", "link3", *o["joint3"], z),
        _Joint("joint4", "revolute", "link3", "link4", *o["joint4"], z),
        _Joint("joint5", "revolute", "link4", "link5", *o["joint5"], z),
        _Joint("joint6", "revolute", "link5", "link6", *o["joint6"], z),
        _Joint("gripper_base_joint", "fixed", "link6", "gripper_base", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), z),
        _Joint("joint7", "prismatic", "gripper_base", "link7", *o["joint7"], z),
        _Joint("joint8", "prismatic", "gripper_base", "link8", *o["joint8"], (0.0, 0.0, -1.0)),
    )


JOINT_ORIGINS: Mapping[int, Mapping[str, tuple[tuple[float, float, float], tuple[float, float, float]]]]
JOINT_ORIGINS = MappingProxyType(
    {
        # dh_is_offset = 1: agilexrobotics/agx_arm_urdf @1ee5659 (piper + gripper xacro).
        1: MappingProxyType(
            {
                "joint1": ((0.0, 0.0, 0.123), (0.0, 0.0, 0.0)),
                "joint2": ((0.0, 0.0, 0.0), (1.5707963, -0.1357866, -3.1415926)),
                "joint3": ((0.28503, 0.0, 0.0), (0.0, 0.0, -1.7938494)),
                "joint4": ((-0.02198, -0.25075, 0.0), (1.5707963, 0.0, 0.0)),
                "joint5": ((0.0, 0.0, 0.0), (-1.5707963, 0.0, 0.0)),
                "joint6": ((8.8259e-05, -0.091, 0.0), (1.5707963, 0.0, 0.0)),
                "joint7": ((0.0, 0.0, 0.1358), (1.5707963, 0.0, 0.0)),
                "joint8": ((0.0, 0.0, 0.1358), (1.5707963, 0.0, -3.1415926)),
            }
        ),
        # dh_is_offset = 0: agilexrobotics/Piper_ros_moveit ros-humble-moveit @819a27f.
        0: MappingProxyType(
            {
                "joint1": ((0.0, 0.0, 0.123), (0.0, 0.0, 0.0)),
                "joint2": ((0.0, 0.0, 0.0), (1.5708, -0.10095, -3.1416)),
                "joint3": ((0.28503, 0.0, 0.0), (0.0, 0.0, -1.759)),
                "joint4": ((-0.021984, -0.25075, 0.0), (1.5708, 0.0, 0.0)),
                "joint5": ((0.0, 0.0, 0.0), (-1.5708, 0.0, 0.0)),
                "joint6": ((8.8259e-05, -0.091, 0.0), (1.5708, 0.0, 0.0)),
                "joint7": ((0.0, 0.0, 0.1358), (1.5708, 0.0, 0.0)),
                "joint8": ((0.0, 0.0, 0.1358), (1.5708, 0.0, -3.1416)),
            }
        ),
    }
)
"""Joint origins ``dh_is_offset -> joint -> (xyz [m], rpy [rad])`` (all axes +z
except joint8, -z)."""

_AXIS_INDEX = {"x": 0, "y": 1, "z": 2}


def link_inertia(name: str) -> np.ndarray:
    """Return the 3x3 inertia tensor [kg m^2] of a link about its COM (link axes).

    Args:
        name: link name, a key of ``LINKS``.

    Returns:
        The symmetric tensor used in the generated URDF.

    Raises:
        KeyError: if ``name`` is not a link of the description.
    """
    p = LINKS[name]
    if p.inertia is not None:
        ixx, ixy, ixz, iyy, iyz, izz = p.inertia
        return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    m = p.mass
    g = p.primitive
    if g.kind == "box":
        a, b, c = g.size
        diag = m / 12.0 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])
    elif g.kind == "cylinder":
        r, h = g.size
        diag = np.full(3, m * (3.0 * r * r + h * h) / 12.0)
        diag[_AXIS_INDEX[g.axis]] = 0.5 * m * r * r
    else:  # pragma: no cover - table is static
        raise ValueError(f"unknown primitive kind {g.kind!r}")
    return np.diag(diag)


def _f(x: float) -> str:
    """Shortest exact decimal representation of a float."""
    x = float(x)
    return "0" if x == 0.0 else repr(x)


def _v(values: tuple[float, ...] | np.ndarray) -> str:
    return " ".join(_f(x) for x in values)


_CYL_RPY = {"x": (0.0, math.pi / 2.0, 0.0), "y": (math.pi / 2.0, 0.0, 0.0), "z": (0.0, 0.0, 0.0)}
_MATERIAL = {
    "base_link": "piper_grey",
    "link1": "piper_white",
    "link2": "piper_grey",
    "link3": "piper_white",
    "link4": "piper_grey",
    "link5": "piper_white",
    "link6": "piper_grey",
    "gripper_base": "piper_dark",
    "link7": "piper_dark",
    "link8": "piper_dark",
}


def _geometry_xml(p: Primitive) -> tuple[str, str]:
    """Return (origin element, geometry element) for a primitive."""
    if p.kind == "box":
        rpy = (0.0, 0.0, 0.0)
        geom = f'<box size="{_v(p.size)}"/>'
    else:
        rpy = _CYL_RPY[p.axis]
        geom = f'<cylinder radius="{_f(p.size[0])}" length="{_f(p.size[1])}"/>'
    return f'<origin xyz="{_v(p.center)}" rpy="{_v(rpy)}"/>', geom


def _link_xml(name: str) -> str:
    p = LINKS[name]
    inertia = link_inertia(name)
    origin, geom = _geometry_xml(p.primitive)
    return (
        f'  <link name="{name}">\n'
        "    <inertial>\n"
        f'      <origin xyz="{_v(p.com)}" rpy="0 0 0"/>\n'
        f'      <mass value="{_f(p.mass)}"/>\n'
        f'      <inertia ixx="{_f(inertia[0, 0])}" ixy="{_f(inertia[0, 1])}" ixz="{_f(inertia[0, 2])}"'
        f' iyy="{_f(inertia[1, 1])}" iyz="{_f(inertia[1, 2])}" izz="{_f(inertia[2, 2])}"/>\n'
        "    </inertial>\n"
        "    <visual>\n"
        f"      {origin}\n"
        f"      <geometry>{geom}</geometry>\n"
        f'      <material name="{_MATERIAL[name]}"/>\n'
        "    </visual>\n"
        "    <collision>\n"
        f"      {origin}\n"
        f"      <geometry>{geom}</geometry>\n"
        "    </collision>\n"
        "  </link>\n"
    )


def _joint_xml(j: _Joint, mimic: bool) -> str:
    lines = [
        f'  <joint name="{j.name}" type="{j.kind}">',
        f'    <parent link="{j.parent}"/>',
        f'    <child link="{j.child}"/>',
        f'    <origin xyz="{_v(j.xyz)}" rpy="{_v(j.rpy)}"/>',
    ]
    if j.kind != "fixed":
        lower, upper, velocity, effort = LIMITS[j.name]
        lines.append(f'    <axis xyz="{_v(j.axis)}"/>')
        lines.append(
            f'    <limit lower="{_f(lower)}" upper="{_f(upper)}" effort="{_f(effort)}" velocity="{_f(velocity)}"/>'
        )
        if mimic and j.name == "joint8":
            lines.append('    <mimic joint="joint7" multiplier="-1" offset="0"/>')
    lines.append("  </joint>\n")
    return "\n".join(lines)


def piper_urdf(dh_is_offset: int = 1, with_gripper: bool = True, mimic_gripper: bool = False) -> str:
    """Generate the Piper URDF (primitive geometry, no meshes).

    Args:
        dh_is_offset: joint zero convention, as ``piper_sdk``'s
            ``C_PiperForwardKinematics(dh_is_offset=...)``: ``1`` (default,
            current firmware: j2/j3 zero offset by 2 deg; agx_arm_urdf
            kinematics) or ``0`` (older firmware; Piper_ros_moveit humble
            kinematics).
        with_gripper: include ``gripper_base`` and the finger joints
            ``joint7``/``joint8`` (nq = 8); otherwise arm only (nq = 6) and
            ``tcp`` coincides with ``link6``.
        mimic_gripper: add ``<mimic joint="joint7" multiplier="-1"/>`` to
            ``joint8`` (Pinocchio then needs ``mimic=True`` to honour it;
            MuJoCo turns it into an equality constraint). Default off: 8
            independent coordinates.

    Returns:
        The URDF document as a string. Root link ``base_link``.

    Raises:
        ValueError: if ``dh_is_offset`` is not 0 or 1.
    """
    if isinstance(dh_is_offset, bool) or not isinstance(dh_is_offset, (int, np.integer)) or (
        int(dh_is_offset) not in DH_IS_OFFSET_VALUES
    ):
        raise ValueError(f"dh_is_offset must be one of {DH_IS_OFFSET_VALUES} (0 or 1), got {dh_is_offset!r}")
    origins = dict(JOINT_ORIGINS[int(dh_is_offset)])
    joints = _arm_and_gripper(origins)
    if not with_gripper:
        joints = joints[:6]
    links = ["base_link"] + [j.child for j in joints]

    parts = [
        '<?xml version="1.0" encoding="utf-8"?>\n',
        "<!-- Generated by actionground_ros.core.descriptions.piper "
        f"(dh_is_offset={int(dh_is_offset)}, with_gripper={bool(with_gripper)}). "
        "Kinematics, masses and COMs: AgileX Robotics, agx_arm_urdf / Piper_ros_moveit / "
        "piper_sdk (MIT). Inertias of moving links, geometry and tcp: ours. -->\n",
        '<robot name="piper">\n',
        '  <material name="piper_grey"><color rgba="0.55 0.55 0.57 1"/></material>\n',
        '  <material name="piper_white"><color rgba="0.92 0.92 0.92 1"/></material>\n',
        '  <material name="piper_dark"><color rgba="0.15 0.15 0.16 1"/></material>\n',
    ]
    parts += [_link_xml(name) for name in links]
    parts += [_joint_xml(j, mimic_gripper) for j in joints]
    tcp_parent = "gripper_base" if with_gripper else "link6"
    tcp_xyz = TCP_OFFSET if with_gripper else (0.0, 0.0, 0.0)
    parts.append(f'  <link name="{EE_FRAME}"/>\n')
    parts.append(
        _joint_xml(_Joint("tcp_joint", "fixed", tcp_parent, EE_FRAME, tcp_xyz, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0)), False)
    )
    parts.append("</robot>\n")
    return "".join(parts)
