"""Tests for the built-in AgileX Piper description (actionground_ros.core.descriptions.piper).

Cross-checks against piper_sdk's forward kinematics, the vendor URDFs kept in
``../shared/robots/piper`` (skipped when absent), MuJoCo and physical plausibility.
"""

from __future__ import annotations

import ast
import math
import os
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")
mujoco = pytest.importorskip("mujoco")

from actionground_ros.core.descriptions import piper  # noqa: E402
from actionground_ros.core.descriptions.piper import (  # noqa: E402
    EE_FRAME,
    FLANGE_FRAME,
    JOINT_NAMES_ARM,
    JOINT_NAMES_GRIPPER,
    LIMITS,
    TCP_OFFSET,
    piper_urdf,
)

DH_VALUES = (0, 1)
ALL_JOINTS = JOINT_NAMES_ARM + JOINT_NAMES_GRIPPER

_ROBOTS = Path(
    os.environ.get("ACTIONGROUND_REFERENCE_ROBOTS", Path(__file__).resolve().parents[3] / "shared" / "robots")
)
AGX_GRIPPER = _ROBOTS / "piper" / "agx_arm_urdf" / "derived_piper_with_gripper.urdf"
AGX_ARM = _ROBOTS / "piper" / "agx_arm_urdf" / "piper_description.urdf"
MOVEIT = _ROBOTS / "piper" / "Piper_ros_moveit_humble" / "piper_description.urdf"
MENAGERIE = _ROBOTS / "menagerie" / "agilex_piper" / "piper.xml"

# Our joint/link name -> agx_arm_urdf name (agx names the gripper differently).
AGX_NAMES = {"joint7": "gripper_joint1", "joint8": "gripper_joint2", "link7": "gripper_link1",
             "link8": "gripper_link2", "gripper_base_joint": "gripper_base_joint"}
# agx joint name -> Piper_ros_moveit joint name.
AGX_TO_MOVEIT = {"gripper_joint1": "joint7", "gripper_joint2": "joint8", "gripper_base_joint": "joint6_to_gripper_base"}

# piper_sdk 0.6.2 piper_param/piper_param_manager.py soft limits [rad], gripper_range [m] (total
# opening).
SDK_JOINT_LIMITS = {
    "joint1": (-2.6179, 2.6179),
    "joint2": (0.0, 3.14),
    "joint3": (-2.967, 0.0),
    "joint4": (-1.745, 1.745),
    "joint5": (-1.22, 1.22),
    "joint6": (-2.09439, 2.09439),
}
SDK_GRIPPER_RANGE = (0.0, 0.07)
SDK_MAX_JOINT_SPEED = 3.0  # [rad/s], CAN 0x474

FK_POS_TOL_MM = 0.2  # flange position vs piper_sdk DH [mm]
FK_ROT_TOL_RAD = 1e-4  # flange orientation vs piper_sdk DH [rad] (measured 2e-5 / 1e-7)
DYN_TOL = 1e-9


# ----------------------------------------------------------------------------- helpers


def _need(path: Path) -> Path:
    if not path.is_file():
        pytest.skip(f"reference file not present: {path}")
    return path


def _model(dh: int = 1, with_gripper: bool = True, **kw):
    mimic = bool(kw.get("mimic_gripper", False))
    return pin.buildModelFromXML(piper_urdf(dh, with_gripper, **kw), mimic=mimic)


def _random_q(rng: np.random.Generator, names=ALL_JOINTS) -> dict[str, float]:
    return {n: rng.uniform(LIMITS[n][0], LIMITS[n][1]) for n in names}


def _pin_q(model, qd: dict[str, float]) -> np.ndarray:
    q = pin.neutral(model)
    for name, value in qd.items():
        jid = model.getJointId(name)
        if jid < model.njoints:
            q[model.joints[jid].idx_q] = value
    return q


def _frame(model, data, name: str):
    return data.oMf[model.getFrameId(name)]


def _gravity_by_name(model, qd: dict[str, float], names) -> np.ndarray:
    data = model.createData()
    g = pin.computeGeneralizedGravity(model, data, _pin_q(model, qd))
    return np.array([g[model.joints[model.getJointId(n)].idx_v] for n in names])


def _sdk_rot(rpy_deg) -> np.ndarray:
    r, p, y = np.deg2rad(rpy_deg)
    return pin.rpy.rpyToMatrix(r, p, y)  # R = Rz(y) Ry(p) Rx(r), as piper_fk.__MatrixToeula


def _inertials(urdf: str) -> dict[str, tuple[float, np.ndarray, np.ndarray]]:
    """link -> (mass, com xyz, 3x3 inertia) from a URDF string (rpy of inertial origin must be 0)."""
    out = {}
    for link in ET.fromstring(urdf).findall("link"):
        inertial = link.find("inertial")
        if inertial is None:
            continue
        origin = inertial.find("origin")
        assert np.allclose([float(v) for v in origin.get("rpy", "0 0 0").split()], 0.0)
        a = {k: float(v) for k, v in inertial.find("inertia").attrib.items()}
        inertia = np.array(
            [[a["ixx"], a["ixy"], a["ixz"]], [a["ixy"], a["iyy"], a["iyz"]], [a["ixz"], a["iyz"], a["izz"]]]
        )
        out[link.get("name")] = (float(inertial.find("mass").get("value")),
                                 np.array([float(v) for v in origin.get("xyz").split()]), inertia)
    return out


def _hybrid_agx_masses_moveit_kinematics() -> str:
    """agx_arm_urdf + gripper with its joint origins replaced by the Piper_ros_moveit ones."""
    agx = ET.parse(_need(AGX_GRIPPER)).getroot()
    moveit = {j.get("name"): j for j in ET.parse(_need(MOVEIT)).getroot().findall("joint")}
    replaced = 0
    for joint in agx.findall("joint"):
        src = moveit.get(AGX_TO_MOVEIT.get(joint.get("name"), joint.get("name")))
        if src is None:
            continue
        joint.find("origin").attrib.update(src.find("origin").attrib)
        replaced += 1
    assert replaced == 9
    return ET.tostring(agx, encoding="unicode")


# ----------------------------------------------------------------------------- API / structure


def test_public_constants():
    assert JOINT_NAMES_ARM == ("joint1", "joint2", "joint3", "joint4", "joint5", "joint6")
    assert JOINT_NAMES_GRIPPER == ("joint7", "joint8")
    assert FLANGE_FRAME == "link6" and EE_FRAME == "tcp"
    assert set(LIMITS) == set(ALL_JOINTS)


def test_module_imports_only_numpy_and_stdlib():
    tree = ast.parse(Path(piper.__file__).read_text())
    roots = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            roots |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            roots.add(node.module.split(".")[0])
    assert roots - set(sys.stdlib_module_names) <= {"numpy"}, roots


@pytest.mark.parametrize("bad", [2, -1, 0x10, 1.5, "1", None, True])
def test_bad_dh_is_offset_raises(bad):
    with pytest.raises(ValueError, match="dh_is_offset"):
        piper_urdf(bad)


@pytest.mark.parametrize("dh", DH_VALUES)
@pytest.mark.parametrize("with_gripper", [True, False])
def test_structure(dh, with_gripper):
    urdf = piper_urdf(dh, with_gripper)
    assert "<mesh" not in urdf and "<mimic" not in urdf
    model = pin.buildModelFromXML(urdf)
    names = list(model.names)[1:]
    assert names == list(JOINT_NAMES_ARM + (JOINT_NAMES_GRIPPER if with_gripper else ()))
    assert model.nq == model.nv == len(names)
    for frame in ("base_link", FLANGE_FRAME, EE_FRAME):
        assert model.existFrame(frame)
    root = ET.fromstring(urdf)
    children = {j.find("child").get("link") for j in root.findall("joint")}
    roots = [lk.get("name") for lk in root.findall("link") if lk.get("name") not in children]
    assert roots == ["base_link"]
    for link in root.findall("link"):
        if link.find("inertial") is not None:  # every massive link has primitive visual + collision
            for tag in ("visual", "collision"):
                geom = link.find(f"{tag}/geometry")
                assert geom is not None and geom[0].tag in {"box", "cylinder", "sphere"}


def test_mimic_flag():
    urdf = piper_urdf(1, True, mimic_gripper=True)
    mimic = ET.fromstring(urdf).find("joint[@name='joint8']/mimic")
    assert mimic is not None and mimic.get("joint") == "joint7" and float(mimic.get("multiplier")) == -1.0
    assert pin.buildModelFromXML(urdf, mimic=True).nv == 7
    assert mujoco.MjModel.from_xml_string(urdf).neq == 1
    assert mujoco.MjModel.from_xml_string(piper_urdf()).neq == 0


# ----------------------------------------------------------------------------- kinematics


@pytest.mark.parametrize("dh", DH_VALUES)
def test_flange_fk_matches_piper_sdk(dh):
    from piper_sdk.kinematics.piper_fk import C_PiperForwardKinematics

    sdk = C_PiperForwardKinematics(dh_is_offset=dh)
    model = _model(dh)
    data = model.createData()
    rng = np.random.default_rng(1234 + dh)
    pos_err, rot_err = [], []
    for _ in range(250):
        qd = _random_q(rng, JOINT_NAMES_ARM)
        pin.framesForwardKinematics(model, data, _pin_q(model, qd))
        flange = _frame(model, data, FLANGE_FRAME)
        # CalFK(q [rad]) -> 6 x [x, y, z (mm), roll, pitch, yaw (deg)]; element 5 is link6 (flange).
        x = sdk.CalFK([qd[n] for n in JOINT_NAMES_ARM])[5]
        pos_err.append(np.linalg.norm(flange.translation * 1e3 - np.asarray(x[:3])))
        R_sdk = _sdk_rot(x[3:])
        if abs(R_sdk[2, 0]) < 1 - 1e-3:  # skip near the SDK's Euler singularity (it snaps pitch to +-90 deg)
            rot_err.append(np.linalg.norm(pin.log3(R_sdk.T @ flange.rotation)))
    assert max(pos_err) < FK_POS_TOL_MM, max(pos_err)
    assert len(rot_err) > 200 and max(rot_err) < FK_ROT_TOL_RAD, max(rot_err)


@pytest.mark.parametrize("dh", DH_VALUES)
def test_tcp_between_fingertips(dh):
    model = _model(dh)
    data = model.createData()
    rng = np.random.default_rng(7)
    for _ in range(20):
        qd = _random_q(rng, JOINT_NAMES_ARM)
        qd["joint7"] = rng.uniform(*LIMITS["joint7"][:2])
        qd["joint8"] = -qd["joint7"]
        pin.framesForwardKinematics(model, data, _pin_q(model, qd))
        flange, tcp = _frame(model, data, FLANGE_FRAME), _frame(model, data, EE_FRAME)
        np.testing.assert_allclose(tcp.rotation, flange.rotation, atol=1e-12)
        np.testing.assert_allclose(tcp.translation, flange.act(np.array(TCP_OFFSET)), atol=1e-12)
        tips = [_frame(model, data, n).translation for n in ("link7", "link8")]
        np.testing.assert_allclose(0.5 * (tips[0] + tips[1]), tcp.translation, atol=1e-6)
        # fingers open symmetrically: tip separation = 2 * joint7 along link6 y
        sep = flange.rotation.T @ (tips[1] - tips[0])
        np.testing.assert_allclose(sep, [0.0, 2 * qd["joint7"], 0.0], atol=1e-6)
    arm = pin.buildModelFromXML(piper_urdf(dh, with_gripper=False))
    arm_data = arm.createData()
    pin.framesForwardKinematics(arm, arm_data, pin.neutral(arm))
    assert _frame(arm, arm_data, EE_FRAME).isApprox(_frame(arm, arm_data, FLANGE_FRAME))


# ----------------------------------------------------------------------------- vendor URDFs


def test_agx_fk_masses_coms_gravity():
    ref_urdf = _need(AGX_GRIPPER).read_text()
    ours_urdf = piper_urdf(1)
    ours, ref = pin.buildModelFromXML(ours_urdf), pin.buildModelFromXML(ref_urdf)
    od, rd = ours.createData(), ref.createData()

    # Masses and COMs per link (we claim agx for all links; base_link also keeps its tensor).
    oi, ri = _inertials(ours_urdf), _inertials(ref_urdf)
    assert set(oi) == {"base_link", "link1", "link2", "link3", "link4", "link5", "link6",
                       "gripper_base", "link7", "link8"}
    for link, (mass, com, _) in oi.items():
        rmass, rcom, _ = ri[AGX_NAMES.get(link, link)]
        assert mass == pytest.approx(rmass, abs=1e-12), link
        np.testing.assert_allclose(com, rcom, atol=1e-12, err_msg=link)
    np.testing.assert_allclose(oi["base_link"][2], ri["base_link"][2], atol=1e-12)
    # Same per-joint body mass and lever after Pinocchio merges fixed links.
    for name in ALL_JOINTS:
        a, b = ours.inertias[ours.getJointId(name)], ref.inertias[ref.getJointId(AGX_NAMES.get(name, name))]
        assert a.mass == pytest.approx(b.mass, abs=1e-12)
        np.testing.assert_allclose(a.lever, b.lever, atol=1e-12)

    rng = np.random.default_rng(11)
    frames = [("link6", "link6"), ("link7", "gripper_link1"), ("link8", "gripper_link2")]
    max_fk = max_g = 0.0
    for _ in range(100):
        qd = _random_q(rng)
        pin.framesForwardKinematics(ours, od, _pin_q(ours, qd))
        pin.framesForwardKinematics(ref, rd, _pin_q(ref, {AGX_NAMES.get(k, k): v for k, v in qd.items()}))
        for a, b in frames:
            fa, fb = _frame(ours, od, a), _frame(ref, rd, b)
            max_fk = max(max_fk, np.linalg.norm(fa.translation - fb.translation))
            np.testing.assert_allclose(fa.rotation, fb.rotation, atol=1e-9)
        g_ours = _gravity_by_name(ours, qd, ALL_JOINTS)
        g_ref = _gravity_by_name(ref, {AGX_NAMES.get(k, k): v for k, v in qd.items()},
                                 [AGX_NAMES.get(n, n) for n in ALL_JOINTS])
        max_g = max(max_g, np.abs(g_ours - g_ref).max())
    assert max_fk < 1e-6 and max_g < DYN_TOL, (max_fk, max_g)


def test_agx_arm_only_gravity():
    ref = pin.buildModelFromXML(_need(AGX_ARM).read_text())
    ours = pin.buildModelFromXML(piper_urdf(1, with_gripper=False))
    rng = np.random.default_rng(12)
    for _ in range(50):
        qd = _random_q(rng, JOINT_NAMES_ARM)
        np.testing.assert_allclose(_gravity_by_name(ours, qd, JOINT_NAMES_ARM),
                                   _gravity_by_name(ref, qd, JOINT_NAMES_ARM), atol=DYN_TOL)


def test_moveit_fk_and_gravity():
    moveit = pin.buildModelFromXML(_need(MOVEIT).read_text())
    hybrid = pin.buildModelFromXML(_hybrid_agx_masses_moveit_kinematics())
    ours = _model(0)
    od, md = ours.createData(), moveit.createData()
    rng = np.random.default_rng(13)
    for _ in range(100):
        qd = _random_q(rng)
        pin.framesForwardKinematics(ours, od, _pin_q(ours, qd))
        pin.framesForwardKinematics(moveit, md, _pin_q(moveit, qd))
        for frame in ("link6", "link7", "link8"):
            fa, fb = _frame(ours, od, frame), _frame(moveit, md, frame)
            assert np.linalg.norm(fa.translation - fb.translation) < 1e-6
            np.testing.assert_allclose(fa.rotation, fb.rotation, atol=1e-9)
        # dh_is_offset=0 uses the agx masses/COMs on the moveit kinematics.
        g_ref = _gravity_by_name(hybrid, {AGX_NAMES.get(k, k): v for k, v in qd.items()},
                                 [AGX_NAMES.get(n, n) for n in ALL_JOINTS])
        np.testing.assert_allclose(_gravity_by_name(ours, qd, ALL_JOINTS), g_ref, atol=DYN_TOL)


# ----------------------------------------------------------------------------- inertia plausibility


def _bounding_radius(link: ET.Element, com: np.ndarray) -> float:
    """Max distance from the COM to the corners of the bounding boxes of the link's collision primitives."""
    radius = 0.0
    for col in link.findall("collision"):
        origin = col.find("origin")
        xyz = np.array([float(v) for v in origin.get("xyz").split()])
        R = pin.rpy.rpyToMatrix(*[float(v) for v in origin.get("rpy").split()])
        g = col.find("geometry")[0]
        if g.tag == "box":
            half = 0.5 * np.array([float(v) for v in g.get("size").split()])
        elif g.tag == "cylinder":
            r, h = float(g.get("radius")), float(g.get("length"))
            half = np.array([r, r, 0.5 * h])
        else:
            half = np.full(3, float(g.get("radius")))
        for sign in np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T:
            radius = max(radius, np.linalg.norm(xyz + R @ (sign * half) - com))
    return radius


def _check_tensor(mass: float, inertia: np.ndarray) -> float:
    """Assert physical validity; return the radius of gyration sqrt(lambda_max / m) [m]."""
    assert mass > 0
    np.testing.assert_allclose(inertia, inertia.T, atol=0)
    lam = np.linalg.eigvalsh(inertia)
    assert lam.min() > 0, lam
    assert lam[0] + lam[1] >= lam[2] * (1 + 1e-12), lam  # triangle inequality on principal moments
    return math.sqrt(lam.max() / mass)


@pytest.mark.parametrize("dh", DH_VALUES)
def test_inertias_physical(dh):
    urdf = piper_urdf(dh)
    links = {lk.get("name"): lk for lk in ET.fromstring(urdf).findall("link")}
    for name, (mass, com, inertia) in _inertials(urdf).items():
        rg = _check_tensor(mass, inertia)
        # Any mass distribution inside a ball of radius R about its COM has rg <= R;
        # our primitives (which contain the COM) give strictly less.
        bound = _bounding_radius(links[name], com)
        assert rg < bound, (name, rg, bound)
        assert rg < 0.15, (name, rg)  # the longest link (upper arm) is 0.285 m: a rod of 0.3 m has rg 0.087 m
    for inertia in _model(dh).inertias[1:]:  # bodies after Pinocchio merges fixed links
        _check_tensor(inertia.mass, inertia.inertia)


def test_agx_tensors_fail_the_plausibility_bound():
    """The same bound rejects the agx tensors we replaced (the check can fail)."""
    ref = _inertials(_need(AGX_GRIPPER).read_text())
    links = {lk.get("name"): lk for lk in ET.fromstring(piper_urdf()).findall("link")}
    for ours, theirs in (("link2", "link2"), ("link6", "link6"), ("link3", "link3")):
        mass, com, inertia = ref[theirs]
        rg = math.sqrt(np.linalg.eigvalsh(inertia).max() / mass)
        assert rg > _bounding_radius(links[ours], com) or rg > 0.15, (ours, rg)


# ----------------------------------------------------------------------------- MuJoCo


@pytest.mark.parametrize("dh", DH_VALUES)
def test_mujoco_matches_pinocchio(dh):
    urdf = piper_urdf(dh)
    mm = mujoco.MjModel.from_xml_string(urdf)
    md = mujoco.MjData(mm)
    assert mujoco.MjSpec.from_string(urdf).compile().nv == 8
    model = pin.buildModelFromXML(urdf)
    data = model.createData()
    assert mm.nv == model.nv == 8 and mm.neq == 0
    np.testing.assert_allclose(mm.opt.gravity, model.gravity.linear)
    mj_dof = np.array([mm.jnt_dofadr[mm.joint(n).id] for n in ALL_JOINTS])
    mj_qpos = np.array([mm.jnt_qposadr[mm.joint(n).id] for n in ALL_JOINTS])
    pin_v = np.array([model.joints[model.getJointId(n)].idx_v for n in ALL_JOINTS])
    for n in ALL_JOINTS:  # limits reach MuJoCo unchanged
        np.testing.assert_allclose(mm.jnt_range[mm.joint(n).id], LIMITS[n][:2])
    rng = np.random.default_rng(21 + dh)
    max_dm = max_dg = max_dc = 0.0
    M_mj = np.zeros((mm.nv, mm.nv))
    for _ in range(50):
        qd = _random_q(rng)
        v = rng.uniform(-1.0, 1.0, len(ALL_JOINTS))
        q = _pin_q(model, qd)
        md.qpos[mj_qpos] = [qd[n] for n in ALL_JOINTS]
        md.qvel[:] = 0.0
        mujoco.mj_forward(mm, md)
        mujoco.mj_fullM(mm, md, M_mj)
        g_mj = md.qfrc_bias[mj_dof].copy()
        md.qvel[mj_dof] = v
        mujoco.mj_forward(mm, md)
        cg_mj = md.qfrc_bias[mj_dof].copy()

        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        vp = np.zeros(model.nv)
        vp[pin_v] = v
        max_dm = max(max_dm, np.abs(M[np.ix_(pin_v, pin_v)] - M_mj[np.ix_(mj_dof, mj_dof)]).max())
        max_dg = max(max_dg, np.abs(pin.computeGeneralizedGravity(model, data, q)[pin_v] - g_mj).max())
        max_dc = max(max_dc, np.abs(pin.nonLinearEffects(model, data, q, vp)[pin_v] - cg_mj).max())
    assert max(max_dm, max_dg, max_dc) < DYN_TOL, (max_dm, max_dg, max_dc)


@pytest.mark.parametrize("dh", DH_VALUES)
def test_mujoco_no_self_contact_at_rest_and_home(dh):
    mm = mujoco.MjModel.from_xml_string(piper_urdf(dh))
    md = mujoco.MjData(mm)
    home = np.array([0.0, 1.57, -1.3485, 0.0, 0.0, 0.0, 0.0, 0.0])  # Menagerie keyframe "home"
    for q in (np.zeros(8), home, np.r_[np.zeros(6), 0.035, -0.035]):
        md.qpos[:] = q
        mujoco.mj_forward(mm, md)
        assert md.ncon == 0, [(mm.body(mm.geom_bodyid[c.geom1]).name, mm.body(mm.geom_bodyid[c.geom2]).name)
                              for c in md.contact[: md.ncon]]


# ----------------------------------------------------------------------------- limits


def _urdf_limits(text: str, rename=None) -> dict[str, tuple[float, float, float, float]]:
    out = {}
    for joint in ET.fromstring(text).findall("joint"):
        lim = joint.find("limit")
        if lim is not None:
            name = (rename or {}).get(joint.get("name"), joint.get("name"))
            out[name] = tuple(float(lim.get(k)) for k in ("lower", "upper", "velocity", "effort"))
    return out


def test_limits_sane_and_written():
    for name in ALL_JOINTS:
        lower, upper, velocity, effort = LIMITS[name]
        assert lower < upper and velocity > 0 and effort > 0, name
    for name in JOINT_NAMES_ARM:
        assert LIMITS[name][2] == SDK_MAX_JOINT_SPEED
    assert LIMITS["joint8"][:2] == (-LIMITS["joint7"][1], -LIMITS["joint7"][0])
    for dh in DH_VALUES:
        urdf = piper_urdf(dh)
        assert _urdf_limits(urdf) == dict(LIMITS)
        model = pin.buildModelFromXML(urdf)
        for name in ALL_JOINTS:
            j = model.joints[model.getJointId(name)]
            lo, hi, vel, eff = LIMITS[name]
            assert (model.lowerPositionLimit[j.idx_q], model.upperPositionLimit[j.idx_q]) == (lo, hi)
            assert model.velocityLimit[j.idx_v] == vel and model.effortLimit[j.idx_v] == eff


def test_limits_inside_sdk():
    from piper_sdk.piper_param.piper_param_manager import C_PiperParamManager

    installed = C_PiperParamManager().GetPiperParamOrigin()
    for i, name in enumerate(JOINT_NAMES_ARM, start=1):
        assert tuple(installed["joint_limit"][f"j{i}"]) == SDK_JOINT_LIMITS[name]  # the numbers we cite
        assert tuple(piper.SDK_JOINT_LIMITS[name]) == SDK_JOINT_LIMITS[name]  # ... and the description's
        lo, hi = SDK_JOINT_LIMITS[name]
        assert lo <= LIMITS[name][0] < LIMITS[name][1] <= hi, name
    assert tuple(installed["gripper_range"]) == SDK_GRIPPER_RANGE
    opening = (LIMITS["joint7"][1] - LIMITS["joint7"][0]) + (LIMITS["joint8"][1] - LIMITS["joint8"][0])
    assert opening <= SDK_GRIPPER_RANGE[1] - SDK_GRIPPER_RANGE[0] + 1e-12


@pytest.mark.parametrize("source", ["agx", "moveit"])
def test_limits_inside_vendor_urdfs(source):
    path = AGX_GRIPPER if source == "agx" else MOVEIT
    rename = {v: k for k, v in AGX_NAMES.items()} if source == "agx" else None
    ref = _urdf_limits(_need(path).read_text(), rename)
    typos = {(j, end) for (src, j, end) in piper.TYPOS if src.startswith("Piper_ros_moveit")} if source == "moveit" else set()
    for name in ALL_JOINTS:
        lo, hi, vel, eff = ref[name]
        assert (name, "lower") in typos or lo <= LIMITS[name][0], (source, name)
        assert (name, "upper") in typos or LIMITS[name][1] <= hi, (source, name)
        assert LIMITS[name][2] <= vel and LIMITS[name][3] <= eff, (source, name)
    if source == "moveit":  # the typo is still in the file, and our value is the vendor's
        assert ref["joint1"][1] == 2.168 and LIMITS["joint1"][1] == SDK_JOINT_LIMITS["joint1"][1]


def test_limits_inside_menagerie():
    root = ET.parse(_need(MENAGERIE)).getroot()
    for joint in root.iter("joint"):
        name = joint.get("name")
        if name in LIMITS:
            lo, hi = (float(v) for v in joint.get("range").split())
            if ("MuJoCo Menagerie agilex_piper", name, "lower") in piper.TYPOS:
                assert lo == -2.697 and LIMITS[name][0] == SDK_JOINT_LIMITS[name][0], name  # the decided typo
            else:
                assert lo <= LIMITS[name][0], name
            assert LIMITS[name][1] <= hi, name
