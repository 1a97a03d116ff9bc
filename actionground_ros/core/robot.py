"""Robot model: a Pinocchio model plus the naming the corrector needs.

A :class:`RobotModel` knows the arm joints (the ones IK moves), the gripper
joints (fingers; the first is "the" gripper coordinate, the others mirror it),
the end-effector frame, and the limit sources its envelope intersects. Build
one from the built-in descriptions (:meth:`RobotModel.piper`,
:meth:`RobotModel.panda`, :meth:`RobotModel.builtin`) or from any URDF path or
string (:meth:`RobotModel.from_urdf`).

Armature (reflected rotor inertia, added to the diagonal of M(q) by Pinocchio's
``crba``/``rnea``/``aba`` and kinetic energy, as MuJoCo adds ``dof_armature``):
chosen per robot with ``armature=``, one of :data:`ARMATURE_SOURCES` or a
``{joint: value}`` mapping; see :func:`armature_values`. A URDF has none.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Optional, Sequence, Union

import numpy as np
import pinocchio as pin

from .errors import RobotModelError
from .limits import LimitEnvelope, LimitSource

BUILTIN_ROBOTS = ("piper", "panda")

#: Named armature sources (the config parameter ``dynamics.armature`` has the same choices).
ARMATURE_SOURCES = ("none", "menagerie", "robosuite")
#: What the built-in robots get by default (see docs/method.md).
DEFAULT_ARMATURE = "menagerie"


def robosuite_armature(arm_joint_names: Sequence[str]) -> dict[str, float]:
    """robosuite's default armature: 5.0 / (i + 1) kg m^2 on arm joint i (0-based).

    robosuite 1.4 ``models/robots/robot_model.py`` (``RobotModel.__init__``:
    ``set_joint_attribute(attrib="armature", values=[5.0 / (i + 1) for i in
    range(self.dof)], force=False)``) writes it on every arm joint whose XML is
    silent (its Panda ``robot.xml`` sets none), so LIBERO's Panda has 5.0, 2.5,
    1.67, 1.25, 1.0, 0.83, 0.71. Gripper joints are not among ``dof`` and keep
    their XML's (the Panda gripper's ``panda_gripper.xml`` sets none: 0).
    """
    return {j: 5.0 / (i + 1) for i, j in enumerate(arm_joint_names)}


def armature_values(source: Union[str, Mapping[str, float], None], arm_joint_names: Sequence[str],
                    joint_names: Sequence[str],
                    menagerie: Optional[Mapping[str, float]] = None) -> tuple[dict[str, float], str]:
    """Per-joint armature ``{joint: value}`` [kg m^2; kg for prismatic joints] and its source name.

    Args:
        source: ``"none"`` (0), ``"menagerie"`` (the robot's MuJoCo Menagerie
            values, ``menagerie``), ``"robosuite"`` (:func:`robosuite_armature`
            on the arm, 0 on the gripper), ``None`` (the URDF's: 0, source
            ``"urdf"``) or a ``{joint: value}`` mapping (e.g. read from a MuJoCo
            model's ``dof_armature``; joints not named get 0, source ``"custom"``).
        arm_joint_names: Arm joints, base to tip.
        joint_names: Every movable joint of the model.
        menagerie: The robot's Menagerie table (built-in robots).

    Raises:
        RobotModelError: an unknown source, "menagerie" for a robot without a
            Menagerie table, an unknown joint, or a negative / non-finite value.
    """
    zeros = {j: 0.0 for j in joint_names}
    if source is None:
        return zeros, "urdf"
    if isinstance(source, str):
        if source == "none":
            return zeros, "none"
        if source == "robosuite":
            return {**zeros, **robosuite_armature(arm_joint_names)}, "robosuite"
        if source == "menagerie":
            if menagerie is None:
                raise RobotModelError("armature 'menagerie': this robot has no MuJoCo Menagerie values "
                                      "(built-in robots only); use 'none', 'robosuite' or a {joint: value} mapping")
            values, name = dict(menagerie), "menagerie"
        else:
            raise RobotModelError(f"armature {source!r}: choose one of {list(ARMATURE_SOURCES)} "
                                  "or pass a {joint: value} mapping")
    elif isinstance(source, Mapping):
        values, name = dict(source), "custom"
    else:
        raise RobotModelError(f"armature must be one of {list(ARMATURE_SOURCES)}, a {{joint: value}} mapping "
                              f"or None; got {type(source).__name__}")
    unknown = sorted(set(values) - set(joint_names))
    if unknown:
        raise RobotModelError(f"armature: joints {unknown} are not movable joints of the model {list(joint_names)}")
    out = dict(zeros)
    for j, v in values.items():
        try:
            f = float(v)
        except (TypeError, ValueError):
            f = float("nan")
        if not np.isfinite(f) or f < 0.0:
            raise RobotModelError(f"armature of {j!r} must be a finite number >= 0, got {v!r}")
        out[j] = f
    return out, name


def piper_vendor_limit_source(name: str = "vendor") -> LimitSource:
    """AgileX's own Piper limits as one source: the piper_sdk 0.6.2 joint table [rad]
    (``descriptions/piper.py`` ``SDK_JOINT_LIMITS``), the 0x474 max joint speed 3.0 rad/s and
    the 0x475 max joint acceleration 5.0 rad/s^2 (the interface docstrings' ranges)."""
    from .descriptions import piper as d

    return LimitSource(name, position=dict(d.SDK_JOINT_LIMITS),
                       velocity={j: d.FIRMWARE_MAX_JOINT_SPEED for j in d.JOINT_NAMES_ARM},
                       acceleration={j: d.FIRMWARE_MAX_JOINT_ACC for j in d.JOINT_NAMES_ARM})


class RobotModel:
    """A serial arm with an optional parallel gripper, backed by Pinocchio.

    Attributes:
        name: Short name ("piper", "panda" or the URDF's robot name).
        model: The Pinocchio model (all movable joints, one coordinate each).
        arm_joint_names: Joints moved by IK, in model order; n_arm of them.
        gripper_joint_names: Finger joints, in model order (may be empty).
        joint_names: arm + gripper names: the layout of an unnamed SceneState.q.
        ee_frame: Name of the end-effector (tool centre point) frame.
        ee_frame_id: Its Pinocchio frame index.
        arm_q_index: Model q indices of the arm joints, shape (n_arm,).
        gripper_q_index: Model q indices of the gripper joints.
        gripper_signs: +1/-1 per gripper joint: finger i = sign_i * finger 0.
        gripper_range: (closed, open) position of the first finger [m].
        control_rate_hz: Rate at which the robot takes joint commands [Hz].
        limit_sources: Sources the limit envelope intersects.
        armature: Reflected rotor inertia per movable joint ``{name: value}``
            [kg m^2; kg for prismatic joints], also in ``model.armature``.
        armature_source: Where it came from: "none", "menagerie",
            "robosuite", "urdf" (a URDF has none: 0) or "custom".
    """

    def __init__(
        self,
        urdf_xml: str,
        ee_frame: str,
        arm_joints: Optional[Sequence[str]] = None,
        gripper_joints: Sequence[str] = (),
        name: Optional[str] = None,
        extra_limit_sources: Sequence[LimitSource] = (),
        control_rate_hz: float = 200.0,
        gripper_closed: Optional[float] = None,
        armature: Union[str, Mapping[str, float], None] = None,
        menagerie_armature: Optional[Mapping[str, float]] = None,
    ):
        """Build from a URDF string.

        Args:
            urdf_xml: URDF document text.
            ee_frame: End-effector frame (a link or fixed-joint frame name).
            arm_joints: Joints IK moves; default: every movable joint not in
                ``gripper_joints``.
            gripper_joints: Finger joints (first one is the gripper coordinate).
            name: Short name; default the URDF robot name.
            extra_limit_sources: Vendor/firmware limit tables beyond the URDF.
            control_rate_hz: Joint command rate of the robot [Hz].
            gripper_closed: Finger-0 position meaning closed [m]; default the
                end of its range nearer zero.
            armature: Reflected rotor inertia, see :func:`armature_values`
                (default None: the URDF's, i.e. 0).
            menagerie_armature: The robot's MuJoCo Menagerie armature table
                (what ``armature="menagerie"`` means).

        Raises:
            RobotModelError: the URDF does not parse, a named joint or frame is
                missing, or a joint has more than one coordinate.
        """
        try:
            model = pin.buildModelFromXML(urdf_xml)
        except Exception as exc:  # Pinocchio raises plain ValueError/RuntimeError
            raise RobotModelError(f"cannot parse the URDF: {exc}") from exc
        self.model = model
        self.name = name or model.name
        movable = [model.names[i] for i in range(1, model.njoints)]
        for i in range(1, model.njoints):
            if model.joints[i].nq != 1 or model.joints[i].nv != 1:
                raise RobotModelError(
                    f"joint {model.names[i]!r} has nq={model.joints[i].nq}, nv={model.joints[i].nv}; "
                    "only revolute and prismatic joints are supported (make continuous joints revolute with limits)")
        gripper = tuple(gripper_joints)
        arm = tuple(arm_joints) if arm_joints is not None else tuple(j for j in movable if j not in gripper)
        for group, names in (("arm_joints", arm), ("gripper_joints", gripper)):
            missing = [j for j in names if j not in movable]
            if missing:
                raise RobotModelError(f"{group}: {missing} not in the URDF; movable joints are {movable}")
        if set(arm) & set(gripper):
            raise RobotModelError(f"joints {sorted(set(arm) & set(gripper))} are both arm and gripper joints")
        if not arm:
            raise RobotModelError("arm_joints: the robot has no arm joint")
        order = {j: k for k, j in enumerate(movable)}
        self.arm_joint_names = tuple(sorted(arm, key=order.__getitem__))
        self.gripper_joint_names = tuple(sorted(gripper, key=order.__getitem__)) if gripper else ()
        if self.gripper_joint_names and self.gripper_joint_names[0] != gripper[0]:
            # Keep the caller's choice of the leading finger.
            self.gripper_joint_names = gripper
        self.joint_names = self.arm_joint_names + self.gripper_joint_names
        if not isinstance(ee_frame, str) or not model.existFrame(ee_frame):
            frames = [f.name for f in model.frames]
            raise RobotModelError(f"ee_frame {ee_frame!r} not in the URDF; frames are {frames}")
        self.ee_frame = ee_frame
        self.ee_frame_id = model.getFrameId(ee_frame)
        qidx = {model.names[i]: model.idx_qs[i] for i in range(1, model.njoints)}
        self.arm_q_index = np.array([qidx[j] for j in self.arm_joint_names], dtype=np.intp)
        self.gripper_q_index = np.array([qidx[j] for j in self.gripper_joint_names], dtype=np.intp)
        self.layout_q_index = np.concatenate([self.arm_q_index, self.gripper_q_index])
        self.n_arm = len(self.arm_joint_names)
        self.control_rate_hz = float(control_rate_hz)
        self._extra_sources = tuple(extra_limit_sources)
        if self.gripper_joint_names:
            lo = model.lowerPositionLimit[self.gripper_q_index]
            hi = model.upperPositionLimit[self.gripper_q_index]
            # The open end of a finger is the end of its range farther from zero.
            open_ends = np.where(np.abs(hi) >= np.abs(lo), hi, lo)
            self.gripper_signs = np.sign(open_ends) * np.sign(open_ends[0])
            f0_open = float(open_ends[0])
            f0_closed = float(gripper_closed) if gripper_closed is not None else float(lo[0] if f0_open == hi[0] else hi[0])
            self.gripper_range = (f0_closed, f0_open)
        else:
            self.gripper_signs = np.zeros(0)
            self.gripper_range = None
        self._menagerie_armature = dict(menagerie_armature) if menagerie_armature is not None else None
        self.set_armature(armature)

    def set_armature(self, armature: Union[str, Mapping[str, float], None]) -> None:
        """Set the armature (see :func:`armature_values`) in ``model.armature``.

        Data created before keeps working: Pinocchio reads ``model.armature``
        in every ``crba``/``rnea``/``aba`` call. A MuJoCo scene compiled
        before does not follow: build it after this.
        """
        movable = [self.model.names[i] for i in range(1, self.model.njoints)]
        values, source = armature_values(armature, self.arm_joint_names, movable, self._menagerie_armature)
        for j, v in values.items():
            self.model.armature[self.model.idx_vs[self.model.getJointId(j)]] = v
        self.armature = values
        self.armature_source = source

    # ------------------------------------------------------------------ builders
    @classmethod
    def from_urdf(cls, urdf: str | Path, ee_frame: str, **kwargs) -> "RobotModel":
        """Build from a URDF file path or a URDF string (``robot_description``).

        Args:
            urdf: Path to a ``.urdf`` file, or the URDF text itself.
            ee_frame: End-effector frame name.
            **kwargs: As :class:`RobotModel`.
        """
        text = str(urdf).lstrip("\ufeff")
        # Text if it looks like XML or has more than one line; else a path.
        if not (text.lstrip().startswith("<") or "\n" in text or "<robot" in text):
            path = Path(text)
            try:
                found = path.is_file()
            except OSError:  # e.g. a name too long to be a path
                found = False
            if not found:
                raise RobotModelError(f"URDF file {text[:200]!r} does not exist "
                                      "(pass a path or the URDF text)")
            text = path.read_text().lstrip("\ufeff")
        return cls(text, ee_frame=ee_frame, **kwargs)

    @classmethod
    def piper(cls, dh_is_offset: int = 1,
              armature: Union[str, Mapping[str, float], None] = DEFAULT_ARMATURE) -> "RobotModel":
        """The Agilex Piper from our own parameter table (see descriptions/piper.py).

        Args:
            dh_is_offset: Joint-zero convention of the firmware, as piper_sdk's
                ``dh_is_offset``: 1 (current firmware, default) or 0.
            armature: :data:`ARMATURE_SOURCES` or a mapping (see
                :func:`armature_values`); default Menagerie's
                (``descriptions/piper.py`` ``ARMATURE_MENAGERIE``).
        """
        from .descriptions import piper as d

        firmware = LimitSource(
            "Piper firmware (0x474 max speed 3.0 rad/s, 0x475 max acceleration 5.0 rad/s^2)",
            velocity={j: 3.0 for j in d.JOINT_NAMES_ARM},
            acceleration={j: 5.0 for j in d.JOINT_NAMES_ARM},
        )
        table = LimitSource(
            "actionground Piper table (descriptions/piper.py LIMITS)",
            position={j: (v[0], v[1]) for j, v in d.LIMITS.items()},
            velocity={j: v[2] for j, v in d.LIMITS.items()},
        )
        return cls(d.piper_urdf(dh_is_offset=dh_is_offset), ee_frame=d.EE_FRAME,
                   arm_joints=d.JOINT_NAMES_ARM, gripper_joints=d.JOINT_NAMES_GRIPPER,
                   name="piper", extra_limit_sources=(table, firmware), control_rate_hz=200.0,
                   armature=armature, menagerie_armature=d.ARMATURE_MENAGERIE)

    @classmethod
    def panda(cls, armature: Union[str, Mapping[str, float], None] = DEFAULT_ARMATURE) -> "RobotModel":
        """The Franka Panda from example-robot-data, with Franka's FCI limits.

        Args:
            armature: :data:`ARMATURE_SOURCES` or a mapping (see
                :func:`armature_values`); default Menagerie's
                (``descriptions/panda.py`` ``ARMATURE_MENAGERIE``).
        """
        from .descriptions import panda as d

        fci = LimitSource(
            "Franka FCI limits (docs 'Limits for Panda')",
            position={j: (v[0], v[1]) for j, v in d.FCI_LIMITS.items()},
            velocity={j: v[2] for j, v in d.FCI_LIMITS.items()},
            acceleration={j: v[3] for j, v in d.FCI_LIMITS.items()},
            jerk={j: v[4] for j, v in d.FCI_LIMITS.items()},
        )
        return cls(d.panda_urdf(), ee_frame=d.EE_FRAME, arm_joints=d.JOINT_NAMES_ARM,
                   gripper_joints=d.JOINT_NAMES_GRIPPER, name="panda",
                   extra_limit_sources=(fci,), control_rate_hz=d.CONTROL_RATE_HZ,
                   armature=armature, menagerie_armature=d.ARMATURE_MENAGERIE)

    @classmethod
    def builtin(cls, name: str, **kwargs) -> "RobotModel":
        """A built-in robot by name: one of :data:`BUILTIN_ROBOTS`."""
        if name == "piper":
            return cls.piper(**kwargs)
        if name == "panda":
            return cls.panda(**kwargs)
        raise RobotModelError(f"robot {name!r} is not built in; choose one of {list(BUILTIN_ROBOTS)} "
                              "or give a URDF (robot_description)")

    # ------------------------------------------------------------------ limits
    def urdf_limit_source(self) -> LimitSource:
        """The URDF's own limits as a source (zero velocities are kept: the
        envelope ignores them with a note)."""
        m = self.model
        pos, vel = {}, {}
        for j in self.arm_joint_names:
            k = m.idx_qs[m.getJointId(j)]
            pos[j] = (float(m.lowerPositionLimit[k]), float(m.upperPositionLimit[k]))
            vel[j] = float(m.velocityLimit[m.idx_vs[m.getJointId(j)]])
        return LimitSource(f"URDF of {self.name}", position=pos, velocity=vel)

    @property
    def limit_sources(self) -> tuple[LimitSource, ...]:
        return (self.urdf_limit_source(),) + self._extra_sources

    def envelope(self, position_margin: float = 0.05, velocity_fraction: float = 0.9,
                 acceleration_fraction: float = 0.9, jerk_fraction: float = 0.9,
                 default_acceleration: Optional[float] = None) -> LimitEnvelope:
        """The arm's limit envelope (see :class:`LimitEnvelope.intersect`)."""
        return LimitEnvelope.intersect(
            self.arm_joint_names, self.limit_sources, position_margin=position_margin,
            velocity_fraction=velocity_fraction, acceleration_fraction=acceleration_fraction,
            jerk_fraction=jerk_fraction, default_acceleration=default_acceleration)

    # ------------------------------------------------------------------ layout
    @property
    def reach(self) -> float:
        """An upper bound [m] on the end effector's distance from the base frame's origin: the
        lengths of the chain from the root to ``ee_frame`` summed (each joint's placement and
        the frame's own), whatever the configuration."""
        m = self.model
        frame = m.frames[self.ee_frame_id]
        total = float(np.linalg.norm(frame.placement.translation))
        j = frame.parentJoint
        while j > 0:
            total += float(np.linalg.norm(m.jointPlacements[j].translation))
            j = m.parents[j]
        return total

    def neutral_q(self) -> np.ndarray:
        """A full model configuration inside the limits (range midpoints) [rad]."""
        m = self.model
        return 0.5 * (m.lowerPositionLimit + m.upperPositionLimit)

    def gripper_opening_to_q(self, finger0: float, q_full: np.ndarray) -> None:
        """Write finger positions mirroring finger 0 into a full model q (in place)."""
        if self.gripper_q_index.size:
            q_full[self.gripper_q_index] = self.gripper_signs * finger0

    def gripper_stroke(self, finger0: float) -> float:
        """The gripper's opening as a stroke [m]: how far its fingers moved from closed, summed
        (piper_ros's ``gripper`` joint: 0 closed .. 0.07 open on the Piper, two fingers of
        0 .. 0.035 each; the Panda's Franka Hand width, 0 .. 0.08)."""
        if self.gripper_range is None:
            raise RobotModelError(f"{self.name} has no gripper: no stroke")
        closed, _ = self.gripper_range
        return float(len(self.gripper_signs) * abs(float(finger0) - closed))

    def finger_from_stroke(self, stroke: float) -> float:
        """Finger 0's position [m] for a stroke [m] (the inverse of :meth:`gripper_stroke`)."""
        if self.gripper_range is None:
            raise RobotModelError(f"{self.name} has no gripper: no stroke")
        closed, opened = self.gripper_range
        return float(closed + np.sign(opened - closed) * float(stroke) / len(self.gripper_signs))
