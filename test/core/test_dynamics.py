"""Tests for actionground_ros.core.dynamics (DynamicsOracle, work_energy_residual).

Math is checked against independent math: Pinocchio's M, C v + G and G against
MuJoCo on the same description, structural identities of the Euler-Lagrange
equations, and kinematics against finite differences of the forward kinematics.
Both built-in robots, 100 seeded random configurations within the joint limits.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")
mujoco = pytest.importorskip("mujoco")

from actionground_ros.core.descriptions import panda as panda_desc  # noqa: E402
from actionground_ros.core.descriptions import piper as piper_desc  # noqa: E402
from actionground_ros.core.dynamics import DynamicsOracle, work_energy_residual  # noqa: E402
from actionground_ros.core.robot import RobotModel  # noqa: E402

N_CONFIGS = 100
ROBOTS = ("piper", "panda")


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module", params=ROBOTS)
def robot(request) -> RobotModel:
    return RobotModel.builtin(request.param)


@pytest.fixture(scope="module")
def oracle(robot) -> DynamicsOracle:
    return DynamicsOracle(robot)


@pytest.fixture(scope="module")
def samples(robot):
    """(q, v) pairs: q uniform within the model's joint limits, v uniform in [-1, 1]."""
    rng = np.random.default_rng(20240611 + ROBOTS.index(robot.name))
    m = robot.model
    lo, hi = m.lowerPositionLimit, m.upperPositionLimit
    assert np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(hi > lo)
    qs = rng.uniform(lo, hi, size=(N_CONFIGS, m.nq))
    vs = rng.uniform(-1.0, 1.0, size=(N_CONFIGS, m.nv))
    return list(zip(qs, vs))


@pytest.fixture(scope="module")
def mj(robot):
    """MuJoCo model of the same description, with the pin <-> MuJoCo index maps."""
    xml = piper_desc.piper_urdf() if robot.name == "piper" else panda_desc.panda_urdf(collision=True)
    mm = mujoco.MjModel.from_xml_string(xml)
    # Pinocchio's rnea/crba know none of these; qfrc_bias does not contain
    # damping, but zero everything that could differ anyway. Armature both know:
    # MuJoCo gets the robot model's (built-in default: Menagerie's), so M covers it.
    mm.dof_damping[:] = 0.0
    for name, value in robot.armature.items():
        mm.dof_armature[mm.jnt_dofadr[mm.joint(name).id]] = value
    assert robot.model.armature.max() > 0.0
    mm.dof_frictionloss[:] = 0.0
    mm.jnt_stiffness[:] = 0.0
    mm.body_gravcomp[:] = 0.0
    md = mujoco.MjData(mm)
    m = robot.model
    assert mm.njnt == len(robot.joint_names) == m.nq == m.nv
    qadr = np.empty(m.nq, dtype=int)  # MuJoCo qpos address of each pin q index
    vadr = np.empty(m.nv, dtype=int)  # MuJoCo dof address of each pin v index
    for j in range(mm.njnt):
        name = mm.joint(j).name
        assert name in robot.joint_names, name
        jid = m.getJointId(name)
        qadr[m.idx_qs[jid]] = mm.jnt_qposadr[j]
        vadr[m.idx_vs[jid]] = mm.jnt_dofadr[j]
    assert sorted(qadr) == list(range(m.nq)) and sorted(vadr) == list(range(m.nv))
    np.testing.assert_allclose(mm.opt.gravity, [0.0, 0.0, -9.81])
    np.testing.assert_allclose(m.gravity.linear, [0.0, 0.0, -9.81])
    return mm, md, qadr, vadr


def _mj_eval(mj, q, v):
    """MuJoCo M(q), bias(q, v) in Pinocchio's index order."""
    mm, md, qadr, vadr = mj
    md.qpos[qadr] = q
    md.qvel[vadr] = v
    mujoco.mj_forward(mm, md)
    full = np.zeros((mm.nv, mm.nv))
    mujoco.mj_fullM(mm, md, full)
    return full[np.ix_(vadr, vadr)], md.qfrc_bias[vadr].copy()


# ----------------------------------------------------------------------------- vs MuJoCo
def test_mass_and_bias_match_mujoco(oracle, samples, mj):
    worst = dict(M=0.0, G=0.0, CvG=0.0)
    scale = dict(M=0.0, G=0.0, CvG=0.0)
    for q, v in samples:
        M_mj, G_mj = _mj_eval(mj, q, np.zeros_like(v))
        _, CvG_mj = _mj_eval(mj, q, v)
        M = oracle.mass_matrix(q)
        G = oracle.gravity(q)
        CvG = oracle.nonlinear_effects(q, v)
        for key, a, b in (("M", M, M_mj), ("G", G, G_mj), ("CvG", CvG, CvG_mj)):
            worst[key] = max(worst[key], float(np.abs(a - b).max()))
            scale[key] = max(scale[key], float(np.abs(b).max()))
    assert worst["M"] < 1e-9 and worst["G"] < 1e-9 and worst["CvG"] < 1e-9, worst
    # The comparison is not vacuous: gravity and inertia are of physical size.
    assert scale["M"] > 1e-2 and scale["G"] > 1.0 and scale["CvG"] > 1.0, scale


# ----------------------------------------------------------------------------- structure of M, C, G
def test_mass_matrix_symmetric_positive_definite(oracle, samples):
    for q, _ in samples:
        M = oracle.mass_matrix(q)
        assert M.shape == (oracle.model.nv, oracle.model.nv)
        np.testing.assert_array_equal(M, M.T)
        assert np.linalg.eigvalsh(M).min() > 0.0
        np.linalg.cholesky(M)  # raises if not positive definite


def test_mass_matrix_is_a_copy(oracle, samples):
    q0, q1 = samples[0][0], samples[1][0]
    M0 = oracle.mass_matrix(q0)
    M0_kept = M0.copy()
    oracle.mass_matrix(q1)
    np.testing.assert_array_equal(M0, M0_kept)


def test_mdot_minus_2c_skew_symmetric(oracle, samples):
    h = 1e-6
    worst, biggest = 0.0, 0.0
    for q, v in samples:
        Mdot = (oracle.mass_matrix(q + h * v) - oracle.mass_matrix(q - h * v)) / (2 * h)
        C = oracle.coriolis_matrix(q, v)
        S = Mdot - 2.0 * C
        worst = max(worst, float(np.abs(S + S.T).max()))
        # Equivalent statement: dM/dt = C + C^T.
        np.testing.assert_allclose(Mdot, C + C.T, rtol=0, atol=1e-7)
        biggest = max(biggest, float(np.abs(Mdot).max()))
    assert worst < 1e-7, worst
    assert biggest > 1e-2, biggest  # dM/dt is not trivially zero


def test_coriolis_times_v_plus_gravity_is_nonlinear_effects(oracle, samples):
    for q, v in samples:
        C = oracle.coriolis_matrix(q, v)
        G = oracle.gravity(q)
        np.testing.assert_allclose(C @ v + G, oracle.nonlinear_effects(q, v), rtol=0, atol=1e-10)
        # C v is the velocity-quadratic part: nle(q, 0) = G, nle(q, 2v) - G = 4 C v.
        np.testing.assert_allclose(oracle.nonlinear_effects(q, np.zeros_like(v)), G, rtol=0, atol=1e-12)
        np.testing.assert_allclose(oracle.nonlinear_effects(q, 2 * v) - G, 4 * (C @ v), rtol=0, atol=1e-10)


def test_gravity_is_gradient_of_potential_energy(oracle, samples):
    h = 1e-6
    nv = oracle.model.nv
    for q, _ in samples:
        grad = np.empty(nv)
        for i in range(nv):
            e = np.zeros(nv)
            e[i] = h
            grad[i] = (oracle.potential_energy(q + e) - oracle.potential_energy(q - e)) / (2 * h)
        np.testing.assert_allclose(oracle.gravity(q), grad, rtol=0, atol=1e-6)


def test_kinetic_energy_and_inverse_dynamics(oracle, samples):
    rng = np.random.default_rng(7)
    for q, v in samples[:20]:
        M = oracle.mass_matrix(q)
        assert oracle.kinetic_energy(q, v) == pytest.approx(0.5 * v @ M @ v, rel=1e-12)
        a = rng.uniform(-1, 1, v.shape)
        np.testing.assert_allclose(oracle.inverse_dynamics(q, v, a), M @ a + oracle.nonlinear_effects(q, v),
                                   rtol=0, atol=1e-10)


# ----------------------------------------------------------------------------- kinematics
def _frames(robot):
    flange = piper_desc.FLANGE_FRAME if robot.name == "piper" else panda_desc.FLANGE_FRAME
    return (None, flange)


def test_jacobian_matches_finite_differences_of_fk(robot, oracle, samples):
    h = 1e-6
    nv = oracle.model.nv
    for frame in _frames(robot):
        for q, _ in samples:
            J = oracle.jacobian(q, frame)
            assert J.shape == (6, nv)
            J_fd = np.empty((6, nv))
            for i in range(nv):
                e = np.zeros(nv)
                e[i] = h
                plus, minus = oracle.fk(q + e, frame), oracle.fk(q - e, frame)
                J_fd[:3, i] = (plus.translation - minus.translation) / (2 * h)
                J_fd[3:, i] = pin.log3(plus.rotation @ minus.rotation.T) / (2 * h)
            np.testing.assert_allclose(J, J_fd, rtol=0, atol=1e-7, err_msg=f"frame {frame}")
        assert np.abs(J[:, robot.arm_q_index]).max() > 0.1


def test_jacobian_gripper_columns_do_not_move_the_tcp(robot, oracle, samples):
    # The TCP is fixed to the hand; the fingers move only themselves.
    for q, _ in samples[:10]:
        np.testing.assert_allclose(oracle.jacobian(q)[:, robot.gripper_q_index], 0.0, atol=1e-14)


def test_fk_default_frame_is_ee(robot, oracle, samples):
    q = samples[0][0]
    a, b = oracle.fk(q), oracle.fk(q, robot.ee_frame)
    np.testing.assert_array_equal(a.homogeneous, b.homogeneous)
    np.testing.assert_array_equal(oracle.jacobian(q), oracle.jacobian(q, robot.ee_frame))


def test_kinematics_agrees_with_fk_and_jacobian(oracle, samples):
    for q, _ in samples:
        p, R, J = (np.array(x) for x in oracle.kinematics(q))
        pose = oracle.fk(q)
        np.testing.assert_allclose(p, pose.translation, rtol=0, atol=1e-14)
        np.testing.assert_allclose(R, pose.rotation, rtol=0, atol=1e-14)
        np.testing.assert_allclose(J, oracle.jacobian(q), rtol=0, atol=1e-14)


# ----------------------------------------------------------------------------- operational space
def _arm_blocks(robot, oracle, q):
    idx = robot.arm_q_index
    return oracle.jacobian(q)[:, idx], oracle.mass_matrix(q)[np.ix_(idx, idx)]


def test_operational_space_inertia(robot, oracle, samples):
    used = 0
    for q, v in samples:
        J, M = _arm_blocks(robot, oracle, q)
        if np.linalg.svd(J, compute_uv=False).min() < 0.05:
            continue  # near a singularity
        used += 1
        expected = np.linalg.inv(J @ np.linalg.inv(M) @ J.T)
        L = oracle.operational_space_inertia(q)
        assert L.shape == (6, 6)
        err = np.abs(L - expected).max() / np.abs(expected).max()
        assert err < 1e-8, err
        np.testing.assert_allclose(L, L.T, rtol=0, atol=1e-9 * np.abs(L).max())
        assert np.linalg.eigvalsh(0.5 * (L + L.T)).min() > 0.0
        # Same result from precomputed blocks.
        np.testing.assert_allclose(oracle.operational_space_inertia(q, jac=J, mass=M), L, rtol=1e-12, atol=0)
        # Physical meaning: the dynamically consistent joint velocity that
        # realises a task twist x has kinetic energy 0.5 x^T Lambda x.
        x = v[:6]
        qd = np.linalg.solve(M, J.T @ (L @ x))
        np.testing.assert_allclose(J @ qd, x, rtol=0, atol=1e-8)
        assert 0.5 * qd @ M @ qd == pytest.approx(0.5 * x @ L @ x, rel=1e-8)
    # Guards against the singularity filter skipping nearly everything: the Piper has 42 of 100
    # away from singularities since its J3 range is the vendor's full [-170, 0] deg (issue 13).
    assert used >= 40, used


def test_operational_space_inertia_finite_at_rank_loss(robot, oracle, samples):
    q = samples[0][0]
    J, M = _arm_blocks(robot, oracle, q)
    J = J.copy()
    J[5] = J[4]  # two identical task rows: J M^-1 J^T is singular
    L = oracle.operational_space_inertia(q, jac=J)
    assert np.all(np.isfinite(L))
    np.testing.assert_allclose(L, np.linalg.pinv(J @ np.linalg.solve(M, J.T)), rtol=1e-6,
                               atol=1e-9 * np.abs(L).max())


# ----------------------------------------------------------------------------- residuals
def test_el_residual(robot, oracle, samples):
    rng = np.random.default_rng(11)
    idx = robot.arm_q_index
    for q, v in samples:
        qdd = np.zeros(oracle.model.nv)
        qdd[idx] = rng.uniform(-2.0, 2.0, idx.size)
        tau = rng.uniform(-10.0, 10.0, idx.size)
        r = oracle.el_residual(q, v, qdd, tau)
        assert r.shape == (robot.n_arm,)
        M, C, G = oracle.mass_matrix(q), oracle.coriolis_matrix(q, v), oracle.gravity(q)
        np.testing.assert_allclose(r, (M @ qdd + C @ v + G)[idx] - tau, rtol=0, atol=1e-10)
        # Exactly consistent effort gives a zero residual.
        np.testing.assert_allclose(oracle.el_residual(q, v, qdd, (M @ qdd + C @ v + G)[idx]), 0.0, atol=1e-10)


def _random_spd(rng, n):
    A = rng.normal(size=(n, n))
    return A @ A.T + n * np.eye(n)




def test_work_energy_residual_is_first_order_exact_energy_balance(robot, oracle, samples):
    """dq^T r_EL agrees with E(end) - E(start) - tau^T dq from Pinocchio's energies
    to first order: the relative gap shrinks ~10x when dt shrinks 10x."""
    rng = np.random.default_rng(13)
    idx = robot.arm_q_index
    for q, v_all in samples[:10]:
        v = np.zeros_like(v_all)
        v[idx] = v_all[idx]  # the step moves the arm only; the fingers are at rest
        qdd = np.zeros(oracle.model.nv)
        qdd[idx] = rng.uniform(-2.0, 2.0, idx.size)
        tau = rng.uniform(-10.0, 10.0, idx.size)
        r_el = oracle.el_residual(q, v, qdd, tau)
        gaps = []
        for dt in (1e-2, 1e-3):
            dq = v[idx] * dt + 0.5 * qdd[idx] * dt * dt
            exact = oracle.energy_residual(q, v, dq, dt, tau)
            approx = work_energy_residual(dq, r_el)
            gaps.append(abs(exact - approx) / abs(exact))
        assert gaps[1] < 0.2 * gaps[0] + 1e-9, gaps
        assert gaps[1] < 0.02, gaps


def test_energy_residual_vanishes_for_no_motion_and_is_linear_in_tau(robot, oracle, samples):
    q, v = samples[0]
    v = np.zeros_like(v)
    n = robot.arm_q_index.size
    assert oracle.energy_residual(q, v, np.zeros(n), 0.05, np.ones(n)) == pytest.approx(0.0, abs=1e-12)
    dq = np.full(n, 1e-3)
    tau = np.linspace(-1, 1, n)
    e0 = oracle.energy_residual(q, v, dq, 0.05, tau)
    e1 = oracle.energy_residual(q, v, dq, 0.05, tau + 1.0)
    assert e0 - e1 == pytest.approx(dq.sum(), rel=1e-9)


# ----------------------------------------------------------------------------- unknown frame
# Regression (found by these tests): for an unknown name Pinocchio's getFrameId
# returns model.nframes; fk()/jacobian() then read out of bounds, returned an
# identity pose / zero Jacobian and the process aborted (SIGABRT).
@pytest.mark.parametrize("method", ["fk", "jacobian"])
def test_unknown_frame_raises_instead_of_corrupting_memory(method):
    # In a child process: a regression would kill the interpreter.
    script = textwrap.dedent(f"""
        from actionground_ros.core.robot import RobotModel
        from actionground_ros.core.dynamics import DynamicsOracle
        r = RobotModel.piper()
        o = DynamicsOracle(r)
        try:
            o.{method}(r.neutral_q(), "no_such_frame")
        except Exception as exc:
            print("RAISED", type(exc).__name__, exc)
        else:
            print("RETURNED")
    """)
    repo = Path(__file__).resolve().parents[2]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(repo), os.environ.get("PYTHONPATH")])))
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60,
                         cwd=repo, env=env)
    assert out.returncode == 0, (out.returncode, out.stderr[-300:])
    assert "RAISED" in out.stdout and "no_such_frame" in out.stdout, out.stdout
