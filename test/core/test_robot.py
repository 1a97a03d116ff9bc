"""Tests for actionground_ros.core.robot (RobotModel): building from URDF paths
and text, a user's own vendor URDF, error messages, and the joint layout."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")

from actionground_ros.core.descriptions import panda as panda_desc  # noqa: E402
from actionground_ros.core.descriptions import piper as piper_desc  # noqa: E402
from actionground_ros.core.dynamics import DynamicsOracle  # noqa: E402
from actionground_ros.core.errors import RobotModelError  # noqa: E402
from actionground_ros.core.robot import BUILTIN_ROBOTS, RobotModel  # noqa: E402

_ROBOTS = Path(
    os.environ.get("ACTIONGROUND_REFERENCE_ROBOTS", Path(__file__).resolve().parents[3] / "shared" / "robots")
)
AGX_GRIPPER = _ROBOTS / "piper" / "agx_arm_urdf" / "derived_piper_with_gripper.urdf"
AGX_ARM = tuple(f"joint{i}" for i in range(1, 7))
AGX_FINGERS = ("gripper_joint1", "gripper_joint2")


@pytest.fixture(scope="module")
def piper() -> RobotModel:
    return RobotModel.piper()


@pytest.fixture(scope="module")
def panda() -> RobotModel:
    return RobotModel.panda()


def _random_q(robot: RobotModel, n: int, seed: int) -> np.ndarray:
    m = robot.model
    return np.random.default_rng(seed).uniform(m.lowerPositionLimit, m.upperPositionLimit, size=(n, m.nq))


def _same_dynamics(a: RobotModel, b: RobotModel, seed: int = 3) -> None:
    oa, ob = DynamicsOracle(a), DynamicsOracle(b)
    for q in _random_q(a, 10, seed):
        np.testing.assert_allclose(oa.mass_matrix(q), ob.mass_matrix(q), rtol=0, atol=1e-12)
        np.testing.assert_allclose(oa.gravity(q), ob.gravity(q), rtol=0, atol=1e-12)
        np.testing.assert_allclose(oa.fk(q).homogeneous, ob.fk(q).homogeneous, rtol=0, atol=1e-12)


# ----------------------------------------------------------------------------- builders
@pytest.mark.parametrize("as_path", [False, True], ids=["str_path", "Path"])
def test_from_urdf_path(panda, as_path):
    path = panda_desc.panda_urdf_path()
    r = RobotModel.from_urdf(path if as_path else str(path), ee_frame=panda_desc.EE_FRAME,
                             arm_joints=panda_desc.JOINT_NAMES_ARM, gripper_joints=panda_desc.JOINT_NAMES_GRIPPER,
                             armature=panda.armature)  # a URDF has none: the built-in's, as a mapping
    assert r.joint_names == panda.joint_names
    assert r.ee_frame == "panda_hand_tcp"
    assert r.name == r.model.name == "panda"  # default name: the URDF robot name
    _same_dynamics(r, panda)


def test_from_urdf_text(piper):
    text = piper_desc.piper_urdf()
    r = RobotModel.from_urdf("\n  " + text, ee_frame="tcp", gripper_joints=("joint7", "joint8"), name="mine",
                             armature=piper.armature)
    assert r.name == "mine"
    # arm_joints default: every movable joint that is not a gripper joint.
    assert r.arm_joint_names == piper_desc.JOINT_NAMES_ARM
    assert r.joint_names == piper.joint_names
    _same_dynamics(r, piper)


def test_arm_joints_are_put_in_model_order(piper):
    r = RobotModel(piper_desc.piper_urdf(), ee_frame="tcp", arm_joints=tuple(reversed(piper_desc.JOINT_NAMES_ARM)),
                   gripper_joints=piper_desc.JOINT_NAMES_GRIPPER)
    assert r.arm_joint_names == piper_desc.JOINT_NAMES_ARM
    np.testing.assert_array_equal(r.arm_q_index, piper.arm_q_index)


def test_caller_choice_of_leading_finger_is_kept():
    r = RobotModel(piper_desc.piper_urdf(), ee_frame="tcp", arm_joints=piper_desc.JOINT_NAMES_ARM,
                   gripper_joints=("joint8", "joint7"))
    assert r.gripper_joint_names == ("joint8", "joint7")
    _check_layout_by_name(r)
    np.testing.assert_array_equal(r.gripper_signs, [1.0, -1.0])
    assert r.gripper_range == (0.0, -0.035)  # joint8 opens towards -0.035


def test_builtin_by_name(piper):
    assert BUILTIN_ROBOTS == ("piper", "panda")
    assert RobotModel.builtin("piper").joint_names == piper.joint_names
    assert RobotModel.builtin("panda").name == "panda"


@pytest.mark.skipif(not AGX_GRIPPER.is_file(), reason=f"vendor URDF {AGX_GRIPPER} not present")
def test_vendor_urdf_loads_and_matches_builtin_piper(piper):
    r = RobotModel.from_urdf(AGX_GRIPPER, ee_frame="gripper_base", arm_joints=AGX_ARM, gripper_joints=AGX_FINGERS)
    assert r.name == "piper_with_gripper"
    assert r.arm_joint_names == AGX_ARM
    assert r.gripper_joint_names == AGX_FINGERS
    assert r.joint_names == AGX_ARM + AGX_FINGERS
    assert r.ee_frame == "gripper_base" and r.model.frames[r.ee_frame_id].name == "gripper_base"
    _check_layout_by_name(r)
    np.testing.assert_array_equal(r.gripper_signs, [1.0, -1.0])
    assert r.gripper_range == (0.0, 0.05)  # the vendor file allows 0.05 m per finger
    # Same kinematics as our built-in description (dh_is_offset=1 = agx numbers).
    ours, theirs = DynamicsOracle(piper), DynamicsOracle(r)
    worst_p, worst_r = 0.0, 0.0
    for q_ours in _random_q(piper, 100, 5):
        q = np.zeros(r.model.nq)
        q[r.arm_q_index] = q_ours[piper.arm_q_index]
        a, b = ours.fk(q_ours, "link6"), theirs.fk(q, "link6")
        worst_p = max(worst_p, float(np.abs(a.translation - b.translation).max()))
        worst_r = max(worst_r, float(np.abs(a.rotation - b.rotation).max()))
        # The chosen ee frame is fixed to link6 with identity pose.
        np.testing.assert_allclose(theirs.fk(q).homogeneous, b.homogeneous, atol=1e-12)
    assert worst_p < 1e-6, worst_p
    assert worst_r < 1e-6, worst_r
    # Gravity depends only on masses and COMs, which our table copies from agx.
    for q_ours in _random_q(piper, 10, 6):
        q = np.zeros(r.model.nq)
        q[r.layout_q_index] = q_ours[piper.layout_q_index]
        np.testing.assert_allclose(theirs.gravity(q)[r.arm_q_index], ours.gravity(q_ours)[piper.arm_q_index],
                                   rtol=0, atol=1e-9)


# ----------------------------------------------------------------------------- errors
def _raises(match_all, fn, *args, **kwargs):
    with pytest.raises(RobotModelError) as info:
        fn(*args, **kwargs)
    msg = str(info.value)
    for s in match_all:
        assert s in msg, (s, msg)
    return msg


def test_unknown_ee_frame():
    _raises(["no_such_frame", "ee_frame"], RobotModel, piper_desc.piper_urdf(), ee_frame="no_such_frame",
            gripper_joints=piper_desc.JOINT_NAMES_GRIPPER)


def test_unknown_arm_joint():
    _raises(["joint9", "arm_joints"], RobotModel, piper_desc.piper_urdf(), ee_frame="tcp",
            arm_joints=("joint1", "joint9"), gripper_joints=piper_desc.JOINT_NAMES_GRIPPER)


def test_unknown_gripper_joint():
    _raises(["finger_x", "gripper_joints"], RobotModel, piper_desc.piper_urdf(), ee_frame="tcp",
            gripper_joints=("finger_x",))


def test_joint_both_arm_and_gripper():
    msg = _raises(["joint7", "both"], RobotModel, piper_desc.piper_urdf(), ee_frame="tcp",
                  arm_joints=piper_desc.JOINT_NAMES_ARM + ("joint7",), gripper_joints=piper_desc.JOINT_NAMES_GRIPPER)
    assert "joint8" not in msg


def test_no_arm_joint():
    _raises(["arm"], RobotModel, piper_desc.piper_urdf(), ee_frame="tcp", arm_joints=(),
            gripper_joints=piper_desc.JOINT_NAMES_GRIPPER)


@pytest.mark.parametrize("text", [
    '<robot name="x"><link name="a"></robot>',   # malformed XML
    '<robot name="x"></robot>',                 # no links
    "<not_a_urdf/>",                            # no robot element
])
def test_unparsable_urdf_text(text):
    _raises(["URDF"], RobotModel.from_urdf, text, ee_frame="a")


def test_missing_file_path(tmp_path):
    missing = tmp_path / "nowhere" / "robot.urdf"
    _raises([str(missing)], RobotModel.from_urdf, missing, ee_frame="tcp")
    _raises(["does_not_exist.urdf"], RobotModel.from_urdf, "does_not_exist.urdf", ee_frame="tcp")


# Regression (found by these tests): a text longer than NAME_MAX that does not
# start with '<' (unparsable text, or a URDF with a UTF-8 BOM) made Path.is_file()
# raise OSError 'File name too long' instead of RobotModelError.
def test_long_unparsable_text_raises_robot_model_error():
    _raises(["URDF"], RobotModel.from_urdf, "robot_description: " + "x" * 300, ee_frame="tcp")


def test_urdf_text_with_byte_order_mark():
    # A URDF saved by an editor that writes a UTF-8 BOM is the same robot: it loads, and its
    # kinematics are those of the text without the BOM (it used to accept raising as a pass).
    text = piper_desc.piper_urdf()
    r = RobotModel.from_urdf("\ufeff" + text, ee_frame="tcp", gripper_joints=piper_desc.JOINT_NAMES_GRIPPER)
    plain = RobotModel.from_urdf(text, ee_frame="tcp", gripper_joints=piper_desc.JOINT_NAMES_GRIPPER)
    assert r.arm_joint_names == piper_desc.JOINT_NAMES_ARM
    q = plain.neutral_q()
    np.testing.assert_allclose(DynamicsOracle(r).fk(q).translation, DynamicsOracle(plain).fk(q).translation)


def test_unknown_builtin_name():
    _raises(["'ur5'", "'piper'", "'panda'"], RobotModel.builtin, "ur5")


def test_multi_coordinate_joint_is_rejected():
    text = piper_desc.piper_urdf().replace('<joint name="joint6" type="revolute">',
                                           '<joint name="joint6" type="continuous">')
    assert 'type="continuous"' in text
    _raises(["joint6", "nq=2"], RobotModel, text, ee_frame="tcp", gripper_joints=piper_desc.JOINT_NAMES_GRIPPER)


# ----------------------------------------------------------------------------- layout
def _check_layout_by_name(r: RobotModel) -> None:
    m = r.model
    by_name = {m.names[i]: m.idx_qs[i] for i in range(1, m.njoints)}
    assert r.joint_names == r.arm_joint_names + r.gripper_joint_names
    assert list(r.arm_q_index) == [by_name[j] for j in r.arm_joint_names]
    assert list(r.gripper_q_index) == [by_name[j] for j in r.gripper_joint_names]
    assert list(r.layout_q_index) == [by_name[j] for j in r.joint_names]
    assert r.n_arm == len(r.arm_joint_names)


@pytest.mark.parametrize("name, arm, fingers, signs, grange, rate", [
    ("piper", piper_desc.JOINT_NAMES_ARM, ("joint7", "joint8"), (1.0, -1.0), (0.0, 0.035), 200.0),
    ("panda", tuple(f"panda_joint{i}" for i in range(1, 8)), ("panda_finger_joint1", "panda_finger_joint2"),
     (1.0, 1.0), (0.0, 0.04), 1000.0),
])
def test_builtin_layout(name, arm, fingers, signs, grange, rate):
    r = RobotModel.builtin(name)
    assert r.name == name
    assert r.arm_joint_names == arm
    assert r.gripper_joint_names == fingers
    assert r.joint_names == arm + fingers
    assert r.model.nq == r.model.nv == len(arm) + len(fingers)
    _check_layout_by_name(r)
    np.testing.assert_array_equal(r.gripper_signs, signs)
    assert r.gripper_range == pytest.approx(grange, abs=1e-15)
    assert r.control_rate_hz == rate
    ee = piper_desc.EE_FRAME if name == "piper" else panda_desc.EE_FRAME
    assert r.ee_frame == ee and r.model.frames[r.ee_frame_id].name == ee


def test_gripper_opening_to_q_mirrors_fingers(piper, panda):
    for r, w in ((piper, 0.02), (panda, 0.03)):
        q = r.neutral_q()
        arm_before = q[r.arm_q_index].copy()
        r.gripper_opening_to_q(w, q)
        np.testing.assert_array_equal(q[r.gripper_q_index], r.gripper_signs * w)
        np.testing.assert_array_equal(q[r.arm_q_index], arm_before)
        lo, hi = r.model.lowerPositionLimit, r.model.upperPositionLimit
        assert np.all(q >= lo) and np.all(q <= hi)  # a valid opening stays in the finger ranges


def test_neutral_q_is_range_midpoint(piper, panda):
    for r in (piper, panda):
        q = r.neutral_q()
        m = r.model
        assert q.shape == (m.nq,)
        np.testing.assert_allclose(q, 0.5 * (m.lowerPositionLimit + m.upperPositionLimit))
        assert np.all(q > m.lowerPositionLimit) and np.all(q < m.upperPositionLimit)


def test_urdf_limit_source_reads_the_model(piper):
    src = piper.urdf_limit_source()
    assert set(src.position) == set(src.velocity) == set(piper.arm_joint_names)
    for j in piper.arm_joint_names:
        lo, hi, vel, _ = piper_desc.LIMITS[j]
        assert src.position[j] == (lo, hi)
        assert src.velocity[j] == vel
    assert [s.name for s in piper.limit_sources][0] == src.name
    assert len(piper.limit_sources) == 3  # URDF, our table, firmware


# ----------------------------------------------------------------------------- armature
@pytest.mark.parametrize("name", ["piper", "panda"])
def test_armature_sources(name):
    """Every named source lands in model.armature per joint, from its documented origin."""
    desc = piper_desc if name == "piper" else panda_desc
    none = RobotModel.builtin(name, armature="none")
    men = RobotModel.builtin(name)  # the default
    rs = RobotModel.builtin(name, armature="robosuite")
    assert men.armature_source == "menagerie" and none.armature_source == "none" and rs.armature_source == "robosuite"
    assert np.all(none.model.armature == 0.0)
    for j in men.joint_names:
        v = men.model.idx_vs[men.model.getJointId(j)]
        assert men.model.armature[v] == desc.ARMATURE_MENAGERIE[j] == men.armature[j]
        assert rs.model.armature[v] == (5.0 / (men.arm_joint_names.index(j) + 1) if j in men.arm_joint_names
                                        else 0.0)
    # The Menagerie values as stored in ../shared/robots (default classes piper / panda).
    assert set(desc.ARMATURE_MENAGERIE.values()) == {0.005 if name == "piper" else 0.1}
    # A URDF has none.
    urdf = piper_desc.piper_urdf() if name == "piper" else panda_desc.panda_urdf()
    r = RobotModel.from_urdf(urdf, ee_frame=desc.EE_FRAME, gripper_joints=desc.JOINT_NAMES_GRIPPER)
    assert r.armature_source == "urdf" and np.all(r.model.armature == 0.0)


@pytest.mark.parametrize("name", ["piper", "panda"])
def test_mass_matrix_with_armature_is_without_plus_diag(name):
    """Pinocchio (pin.__version__ in the venv) adds model.armature to crba's diagonal, to rnea
    (armature * qdd) and to the kinetic energy; M(q) without it is the URDF's."""
    none = RobotModel.builtin(name, armature="none")
    o0 = DynamicsOracle(none)
    for source in ("menagerie", "robosuite"):
        r = RobotModel.builtin(name, armature=source)
        o = DynamicsOracle(r)
        arm = np.array(r.model.armature)
        assert arm.max() > 0.0
        rng = np.random.default_rng(4)
        for q in _random_q(r, 5, 9):
            v, a = rng.uniform(-1, 1, (2, r.model.nv))
            np.testing.assert_allclose(o.mass_matrix(q), o0.mass_matrix(q) + np.diag(arm), rtol=0, atol=1e-12)
            np.testing.assert_allclose(o.inverse_dynamics(q, v, a), o0.inverse_dynamics(q, v, a) + arm * a,
                                       rtol=0, atol=1e-10)
            assert o.kinetic_energy(q, v) == pytest.approx(o0.kinetic_energy(q, v) + 0.5 * v @ (arm * v), rel=1e-12)
            np.testing.assert_allclose(o.gravity(q), o0.gravity(q), rtol=0, atol=1e-12)


def test_armature_mapping_and_errors(piper):
    r = RobotModel.from_urdf(piper_desc.piper_urdf(), ee_frame="tcp", gripper_joints=("joint7", "joint8"),
                             armature={"joint1": 0.3})
    assert r.armature_source == "custom" and r.armature["joint1"] == 0.3 and r.armature["joint2"] == 0.0
    r.set_armature("robosuite")
    assert r.armature_source == "robosuite" and r.model.armature[0] == 5.0
    _raises(["'menagerie'", "built-in"], RobotModel.from_urdf, piper_desc.piper_urdf(), ee_frame="tcp",
            armature="menagerie")
    _raises(["'lots'", "none", "robosuite"], RobotModel.piper, armature="lots")
    _raises(["nope"], RobotModel.piper, armature={"nope": 1.0})
    _raises(["joint2", ">= 0"], RobotModel.piper, armature={"joint2": -1.0})
    _raises(["joint2", ">= 0"], RobotModel.piper, armature={"joint2": float("nan")})
