"""Tests for actionground_ros.core.limits (LimitSource, LimitEnvelope) and the
built-in robots' envelopes, whose expected values are computed here from the
tables and the URDF text, independently of the module."""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from actionground_ros.core.descriptions import panda as panda_desc
from actionground_ros.core.descriptions import piper as piper_desc
from actionground_ros.core.errors import RobotModelError
from actionground_ros.core.limits import LimitEnvelope, LimitSource

_ROBOTS = Path(
    os.environ.get("ACTIONGROUND_REFERENCE_ROBOTS", Path(__file__).resolve().parents[3] / "shared" / "robots")
)
NOETIC = _ROBOTS / "piper" / "Piper_ros_noetic" / "piper_description.urdf"

J2 = ("a", "b")
BASE = LimitSource("base", position={"a": (-1.0, 1.0), "b": (0.0, 2.0)}, velocity={"a": 2.0, "b": 3.0},
                   acceleration={"a": 10.0, "b": 20.0})


# ----------------------------------------------------------------------------- intersect
def test_tightest_value_per_joint_over_sources():
    s1 = LimitSource("s1", position={"a": (-1.0, 0.8), "b": (0.1, 2.0)}, velocity={"a": 2.0, "b": 1.5},
                     acceleration={"a": 9.0}, jerk={"a": 100.0, "b": 50.0})
    s2 = LimitSource("s2", position={"a": (-0.7, 1.0)}, velocity={"a": 2.5, "b": 1.0},
                     acceleration={"a": 10.0, "b": 4.0}, jerk={"a": 80.0})
    env = LimitEnvelope.intersect(J2, [s1, s2])
    assert env.joint_names == J2
    np.testing.assert_array_equal(env.lower, [-0.7, 0.1])
    np.testing.assert_array_equal(env.upper, [0.8, 2.0])
    np.testing.assert_array_equal(env.velocity, [2.0, 1.0])
    np.testing.assert_array_equal(env.acceleration, [9.0, 4.0])
    np.testing.assert_array_equal(env.jerk, [80.0, 50.0])
    assert env.notes == ()
    # Order of the sources does not matter.
    env_rev = LimitEnvelope.intersect(J2, [s2, s1])
    for f in ("lower", "upper", "velocity", "acceleration", "jerk"):
        np.testing.assert_array_equal(getattr(env_rev, f), getattr(env, f))


def test_joint_order_follows_joint_names():
    env = LimitEnvelope.intersect(("b", "a"), [BASE])
    assert env.joint_names == ("b", "a")
    np.testing.assert_array_equal(env.lower, [0.0, -1.0])
    np.testing.assert_array_equal(env.velocity, [3.0, 2.0])


def test_margins_and_fractions_applied_exactly():
    pm, vf, af, jf = 0.05, 0.9, 0.8, 0.7
    src = LimitSource("s", position={"a": (-1.0, 1.0), "b": (0.0, 2.0)}, velocity={"a": 2.0, "b": 3.0},
                      acceleration={"a": 10.0, "b": 20.0}, jerk={"a": 100.0, "b": 200.0})
    env = LimitEnvelope.intersect(J2, [src], position_margin=pm, velocity_fraction=vf,
                                  acceleration_fraction=af, jerk_fraction=jf)
    np.testing.assert_array_equal(env.lower, [-1.0 + pm, 0.0 + pm])
    np.testing.assert_array_equal(env.upper, [1.0 - pm, 2.0 - pm])
    np.testing.assert_array_equal(env.velocity, [2.0 * vf, 3.0 * vf])
    np.testing.assert_array_equal(env.acceleration, [10.0 * af, 20.0 * af])
    np.testing.assert_array_equal(env.jerk, [100.0 * jf, 200.0 * jf])


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf"), None])
def test_invalid_velocity_is_ignored_with_a_note(bad):
    # Like the Piper noetic URDF's velocity="0" on joint1.
    urdf_like = LimitSource("noetic URDF", position={"joint1": (-2.6, 2.6)}, velocity={"joint1": bad},
                            acceleration={"joint1": 5.0})
    firmware = LimitSource("firmware", velocity={"joint1": 3.0})
    env = LimitEnvelope.intersect(("joint1",), [urdf_like, firmware])
    assert env.velocity[0] == 3.0
    assert np.all(env.velocity > 0)
    assert len(env.notes) == 1
    note = env.notes[0]
    assert "noetic URDF" in note and "joint1" in note and "velocity" in note


@pytest.mark.parametrize("bad", [0.0, -2.0, float("nan"), float("-inf")])
def test_invalid_acceleration_and_jerk_are_ignored_with_a_note(bad):
    s = LimitSource("vendor", acceleration={"a": bad, "b": 7.0}, jerk={"a": bad, "b": 9.0})
    env = LimitEnvelope.intersect(J2, [BASE, s])
    np.testing.assert_array_equal(env.acceleration, [10.0, 7.0])
    assert env.jerk is None  # joint a has no valid jerk limit
    assert any("vendor" in n and "acceleration" in n and " a " in n for n in env.notes), env.notes
    assert any("vendor" in n and "jerk" in n and " a " in n for n in env.notes), env.notes


@pytest.mark.parametrize("bad", [(1.0, -1.0), (0.5, 0.5), (float("nan"), 1.0), (-1.0, float("inf"))])
def test_invalid_position_range_is_ignored_with_a_note(bad):
    s = LimitSource("broken", position={"a": bad})
    env = LimitEnvelope.intersect(J2, [BASE, s])
    np.testing.assert_array_equal(env.lower, [-1.0, 0.0])
    np.testing.assert_array_equal(env.upper, [1.0, 2.0])
    assert len(env.notes) == 1 and "broken" in env.notes[0] and "position" in env.notes[0]


def test_only_invalid_velocity_raises_naming_the_joint():
    s = LimitSource("urdf", position={"a": (-1.0, 1.0), "b": (-1.0, 1.0)}, velocity={"a": 0.0, "b": 1.0},
                    acceleration={"a": 1.0, "b": 1.0})
    with pytest.raises(RobotModelError) as info:
        LimitEnvelope.intersect(J2, [s])
    msg = str(info.value)
    assert "a: no source gives a valid velocity limit" in msg
    assert "b:" not in msg


def test_missing_position_raises_naming_the_joint():
    s = LimitSource("s", position={"a": (-1.0, 1.0)}, velocity={"a": 1.0, "b": 1.0},
                    acceleration={"a": 1.0, "b": 1.0})
    with pytest.raises(RobotModelError) as info:
        LimitEnvelope.intersect(J2, [s])
    msg = str(info.value)
    assert "b: no source gives a position limit" in msg
    assert "a:" not in msg


def test_missing_acceleration_raises_unless_default_given():
    s = LimitSource("s", position={"a": (-1.0, 1.0), "b": (0.0, 2.0)}, velocity={"a": 1.0, "b": 1.0},
                    acceleration={"a": 8.0})
    with pytest.raises(RobotModelError, match="b: no source gives an acceleration limit"):
        LimitEnvelope.intersect(J2, [s])
    env = LimitEnvelope.intersect(J2, [s], default_acceleration=4.0)
    np.testing.assert_array_equal(env.acceleration, [8.0, 4.0])
    assert len(env.notes) == 1 and "b" in env.notes[0] and "default 4.0" in env.notes[0]
    # The default stands in for a source value: the fraction scales it as well.
    env = LimitEnvelope.intersect(J2, [s], default_acceleration=4.0, acceleration_fraction=0.5)
    np.testing.assert_array_equal(env.acceleration, [4.0, 2.0])


def test_all_problems_reported_at_once():
    with pytest.raises(RobotModelError) as info:
        LimitEnvelope.intersect(("x", "y"), [LimitSource("empty")])
    msg = str(info.value)
    for j in ("x", "y"):
        assert f"{j}: no source gives a position limit" in msg
        assert f"{j}: no source gives a valid velocity limit" in msg
        assert f"{j}: no source gives an acceleration limit" in msg


@pytest.mark.parametrize("margin, ok", [(0.049, True), (0.05, False), (0.2, False)])
def test_margin_that_empties_the_range_raises(margin, ok):
    s = LimitSource("s", position={"a": (-1.0, 1.0), "b": (0.0, 0.1)}, velocity={"a": 1.0, "b": 1.0},
                    acceleration={"a": 1.0, "b": 1.0})
    if ok:
        env = LimitEnvelope.intersect(J2, [s], position_margin=margin)
        assert env.lower[1] == pytest.approx(margin) and env.upper[1] == pytest.approx(0.1 - margin)
        assert np.all(env.lower < env.upper)
    else:
        with pytest.raises(RobotModelError) as info:
            LimitEnvelope.intersect(J2, [s], position_margin=margin)
        msg = str(info.value)
        assert "b: range" in msg and "position_margin" in msg and "a:" not in msg


def test_disjoint_sources_raise():
    s1 = LimitSource("s1", position={"a": (0.0, 1.0)}, velocity={"a": 1.0}, acceleration={"a": 1.0})
    s2 = LimitSource("s2", position={"a": (2.0, 3.0)})
    with pytest.raises(RobotModelError, match="a: range"):
        LimitEnvelope.intersect(("a",), [s1, s2])


def test_jerk_none_when_no_source_limits_it():
    env = LimitEnvelope.intersect(J2, [BASE])
    assert env.jerk is None


# ----------------------------------------------------------------------------- contains
def test_contains():
    env = LimitEnvelope.intersect(J2, [BASE], position_margin=0.1)
    assert env.contains(np.array([0.0, 1.0]))
    assert env.contains(np.array([env.lower[0], env.upper[1]]))  # bounds are inclusive
    assert not env.contains(np.array([-0.95, 1.0]))  # inside the source range, outside the margin
    assert not env.contains(np.array([0.0, 1.95]))
    assert env.contains(np.array([-0.95, 1.0]), tol=0.06)
    assert not env.contains(np.array([-0.95, 1.0]), tol=0.04)
    assert env.contains(np.array([0.0, 1.95]), tol=0.06)  # tol widens the upper bound too
    assert not env.contains(np.array([0.0, 1.95]), tol=0.04)
    assert not env.contains(np.array([0.0, np.nan]))
    assert isinstance(env.contains(np.array([0.0, 1.0])), bool)


# ----------------------------------------------------------------------------- built-in envelopes
def _urdf_limits(text: str, joints) -> dict[str, tuple[float, float, float]]:
    root = ET.fromstring(text)
    out = {}
    for j in root.iter("joint"):
        if j.get("name") in joints:
            lim = j.find("limit")
            out[j.get("name")] = (float(lim.get("lower")), float(lim.get("upper")), float(lim.get("velocity")))
    assert set(out) == set(joints)
    return out


def test_piper_envelope_from_tables():
    from actionground_ros.core.robot import RobotModel

    robot = RobotModel.piper()
    joints = piper_desc.JOINT_NAMES_ARM
    urdf = _urdf_limits(piper_desc.piper_urdf(), joints)
    fw_vel, fw_acc = 3.0, 5.0
    lower = [max(piper_desc.LIMITS[j][0], urdf[j][0]) + 0.05 for j in joints]
    upper = [min(piper_desc.LIMITS[j][1], urdf[j][1]) - 0.05 for j in joints]
    vel = [min(piper_desc.LIMITS[j][2], urdf[j][2], fw_vel) * 0.9 for j in joints]
    # The firmware source itself carries the CAN 0x474/0x475 numbers.
    firmware = [s for s in robot.limit_sources if s.acceleration]
    assert len(firmware) == 1 and "firmware" in firmware[0].name.lower()
    assert dict(firmware[0].velocity) == {j: fw_vel for j in joints}
    assert dict(firmware[0].acceleration) == {j: fw_acc for j in joints}
    assert not any(s.jerk for s in robot.limit_sources)
    env = robot.envelope()
    assert env.joint_names == joints
    np.testing.assert_allclose(env.lower, lower, rtol=0, atol=1e-12)
    np.testing.assert_allclose(env.upper, upper, rtol=0, atol=1e-12)
    np.testing.assert_allclose(env.velocity, vel, rtol=0, atol=1e-12)
    np.testing.assert_allclose(env.acceleration, [fw_acc * 0.9] * 6, rtol=0, atol=1e-12)
    assert env.jerk is None
    assert np.all(env.velocity > 0) and np.all(env.acceleration > 0)
    assert np.all(env.lower < env.upper)
    # Spot values: joint1 upper 2.6179 and joint3 lower -2.967 (the vendor's table; the
    # third-party typos 2.168 / -2.697 are not taken, descriptions/piper.py TYPOS).
    assert env.upper[0] == pytest.approx(2.6179 - 0.05) and env.lower[2] == pytest.approx(-2.967 + 0.05)
    # Non-default margins pass through.
    env2 = robot.envelope(position_margin=0.1, velocity_fraction=0.5, acceleration_fraction=0.25)
    np.testing.assert_allclose(env2.lower, np.array(lower) - 0.05 + 0.1, atol=1e-12)
    np.testing.assert_allclose(env2.velocity, np.array(vel) / 0.9 * 0.5, atol=1e-12)
    np.testing.assert_allclose(env2.acceleration, [fw_acc * 0.25] * 6, atol=1e-12)


def test_panda_envelope_from_tables():
    from actionground_ros.core.robot import RobotModel

    robot = RobotModel.panda()
    joints = panda_desc.JOINT_NAMES_ARM
    urdf = _urdf_limits(panda_desc.panda_urdf(), joints)
    fci = panda_desc.FCI_LIMITS
    lower = [max(fci[j][0], urdf[j][0]) + 0.05 for j in joints]
    upper = [min(fci[j][1], urdf[j][1]) - 0.05 for j in joints]
    vel = [min(fci[j][2], urdf[j][2]) * 0.9 for j in joints]
    acc = [fci[j][3] * 0.9 for j in joints]
    jerk = [fci[j][4] * 0.9 for j in joints]
    env = robot.envelope()
    assert env.joint_names == joints
    np.testing.assert_allclose(env.lower, lower, rtol=0, atol=1e-12)
    np.testing.assert_allclose(env.upper, upper, rtol=0, atol=1e-12)
    np.testing.assert_allclose(env.velocity, vel, rtol=0, atol=1e-12)
    np.testing.assert_allclose(env.acceleration, acc, rtol=0, atol=1e-12)
    assert env.jerk is not None
    np.testing.assert_allclose(env.jerk, jerk, rtol=0, atol=1e-9)
    env_j = robot.envelope(jerk_fraction=0.5)
    np.testing.assert_allclose(env_j.jerk, np.array(jerk) / 0.9 * 0.5, rtol=1e-12)
    assert np.all(env.velocity > 0) and np.all(env.lower < env.upper)
    # panda_joint4 never reaches 0 and panda_joint6 never goes far below 0.
    assert env.upper[3] == pytest.approx(-0.0698 - 0.05) and env.lower[5] == pytest.approx(-0.0175 + 0.05)


@pytest.mark.skipif(not NOETIC.is_file(), reason=f"{NOETIC} not present")
def test_noetic_urdf_zero_velocity_never_becomes_a_limit():
    from actionground_ros.core.robot import RobotModel

    arm = piper_desc.JOINT_NAMES_ARM
    robot = RobotModel.from_urdf(NOETIC, ee_frame="link6", arm_joints=arm, gripper_joints=("joint7", "joint8"))
    assert robot.urdf_limit_source().velocity["joint1"] == 0.0  # kept in the source, as documented
    # URDF alone: joint1 has no usable velocity limit.
    with pytest.raises(RobotModelError) as info:
        robot.envelope(default_acceleration=5.0)
    assert "joint1: no source gives a valid velocity limit" in str(info.value)
    assert "joint2: no source gives a valid velocity" not in str(info.value)
    firmware = LimitSource("firmware", velocity={j: 3.0 for j in arm}, acceleration={j: 5.0 for j in arm})
    env = LimitEnvelope.intersect(arm, robot.limit_sources + (firmware,))
    assert np.all(env.velocity > 0)
    assert env.velocity[0] == 3.0 and np.all(env.velocity[1:] == 1.0)  # noetic URDF: 1 rad/s elsewhere
    assert any("joint1" in n and robot.urdf_limit_source().name in n for n in env.notes), env.notes
    assert not math.isnan(env.velocity.sum())


def test_exclusions_are_parsed_strictly_and_leave_out_only_what_they_name():
    from actionground_ros.core.limits import LimitExclusion, exclude, limit_provenance, parse_exclusions

    joints = ("j1", "j2")
    with pytest.raises(ValueError) as e:
        parse_exclusions("a; b.j3: why; c: why; a.j1:", ("a", "b"), joints)
    msg = str(e.value)  # every problem at once, each naming the fix
    assert msg.startswith("limit_exclusions: ") and msg.count("give a reason") == 2
    assert "unknown joint 'j3'" in msg and "unknown source 'c'" in msg
    ex = parse_exclusions(" b.j1 : a typo ; ", ("a", "b"), joints)
    assert ex == (LimitExclusion("b", "j1", "a typo"),)
    a = LimitSource("a", position={"j1": (-1.0, 1.0), "j2": (-1.0, 1.0)}, velocity={"j1": 2.0, "j2": 2.0},
                    acceleration={"j1": 5.0, "j2": 5.0})
    b = LimitSource("b", position={"j1": (-0.5, 0.5), "j2": (-0.5, 0.5)}, velocity={"j1": 1.0, "j2": 0.0})
    kept = exclude((a, b), ex)
    assert kept[0] == a and dict(kept[1].position) == {"j2": (-0.5, 0.5)} and dict(kept[1].velocity) == {"j2": 0.0}
    env = LimitEnvelope.intersect(joints, kept, position_margin=0.1)
    assert list(env.upper) == pytest.approx([0.9, 0.4])
    prov = {(p.joint, p.quantity): p for p in limit_provenance(env, (a, b), ex)}
    assert prov["j1", "upper"].excluded == {"b": "a typo"} and prov["j1", "upper"].winners == ("a",)
    assert prov["j2", "upper"].winners == ("b",) and prov["j2", "upper"].envelope == pytest.approx(0.4)
    assert prov["j2", "velocity"].values == {"a": 2.0, "b": None}  # 0 cannot be a limit: not a winner
    assert exclude((a, b), parse_exclusions("b: not a source here", ("a", "b"), joints)) == (a,)
