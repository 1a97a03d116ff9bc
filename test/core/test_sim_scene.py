"""Tests for the MuJoCo pick-and-place scene (actionground_ros.sim.scene).

ROS-free. Each test asserts behaviour that could fail: physics health under random
commands, Pinocchio/MuJoCo agreement of M(q) and G(q), servo tracking, a grasp that
holds and a miss that does not, determinism, elevated supports, config validation.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from actionground_ros.core import DynamicsOracle, RobotModel, SceneState  # noqa: E402
from actionground_ros.core.ik import solve_ik  # noqa: E402
from actionground_ros.sim.scene import (DOWN_ROTATION, GRASP_OFFSET, LAYOUTS, EpisodeStatus,  # noqa: E402
                                        Layout, PickPlaceSim, SimConfig, get_layout)

ROBOTS = ("piper", "panda")


@pytest.fixture(scope="module")
def robots() -> dict:
    return {name: RobotModel.builtin(name) for name in ROBOTS}


@pytest.fixture(scope="module")
def sims(robots) -> dict:
    return {name: PickPlaceSim(robots[name]) for name in ROBOTS}


# ----------------------------------------------------------------------------- helpers
class Driver:
    """Joint-space motion from the package IK (gripper pointing down), at the robot rate."""

    def __init__(self, sim: PickPlaceSim):
        self.sim = sim
        self.robot = sim.robot
        self.oracle = DynamicsOracle(sim.robot)
        env = sim.robot.envelope()
        self.bounds = (env.lower, env.upper)
        self.rot = DOWN_ROTATION[sim.robot.name]
        self.period = 1.0 / sim.robot.control_rate_hz
        self.q_cmd = sim.q

    def ik(self, p: np.ndarray) -> np.ndarray:
        qf = self.robot.neutral_q()
        qf[self.robot.arm_q_index] = self.q_cmd
        q = solve_ik(self.oracle, qf, np.asarray(p, float), self.rot, iterations=300, bounds=self.bounds)
        reached = self.oracle.fk(q).translation
        assert np.linalg.norm(reached - p) < 1e-3, f"IK did not reach {p}: {reached}"
        return q[self.robot.arm_q_index]

    def move(self, p, duration: float, gripper=None, settle: float = 0.2) -> None:
        q_goal = self.ik(np.asarray(p, float))
        q_start = self.q_cmd.copy()
        n = max(1, round(duration / self.period))
        for k in range(1, n + 1):
            s = k / n
            s = s * s * (3.0 - 2.0 * s)  # smoothstep
            self.sim.set_joint_command(q_start + s * (q_goal - q_start), gripper)
            self.sim.step(self.period)
        self.q_cmd = q_goal
        self.hold(settle, gripper)

    def hold(self, duration: float, gripper=None) -> None:
        self.sim.set_joint_command(self.q_cmd, gripper)
        self.sim.step(duration)


def grasp_point(sim: PickPlaceSim) -> np.ndarray:
    return sim.object_pose()[0] + (0.0, 0.0, GRASP_OFFSET[sim.robot.name])


# ----------------------------------------------------------------------------- 1. health
@pytest.mark.parametrize("name", ROBOTS)
def test_every_layout_steps_under_random_commands(sims, name):
    sim = sims[name]
    env = sim.robot.envelope()
    closed, opened = sim.robot.gripper_range
    assert len(LAYOUTS[name]) == 10
    assert any(l.object_z > 0 for l in LAYOUTS[name]) and any(l.target_z > 0 for l in LAYOUTS[name])
    rng = np.random.default_rng(42)
    for index in range(10):
        sim.reset(layout=index, seed=index)
        assert sim.time == 0.0 and sim.warnings == 0
        q_cmd = sim.q
        vstep = env.velocity * 0.005
        # A random target inside the envelope every 50 ms; the command moves toward it
        # at the envelope's velocity limit, updated every 5 ms.
        for _ in range(20):
            q_goal = rng.uniform(env.lower, env.upper)
            g = float(rng.uniform(closed, opened))
            for _ in range(10):
                q_cmd = q_cmd + np.clip(q_goal - q_cmd, -vstep, vstep)
                sim.set_joint_command(q_cmd, g)
                sim.step(0.005)
        assert sim.time == pytest.approx(1.0, abs=1e-9)
        assert sim.warnings == 0, f"{name} layout {index}: MuJoCo warnings"
        for arr in (*sim.joint_state(), *sim.object_pose(), sim.tcp_position()):
            assert np.all(np.isfinite(arr))
        assert np.all(np.abs(sim.qd) < 4.0 * env.velocity), f"{name} layout {index}: runaway velocity {sim.qd}"
        # (no tracking assertion here: random commands drive the arm into the table)
        assert np.all(sim.q >= env.lower - 0.1) and np.all(sim.q <= env.upper + 0.1)


def test_layouts_reachable_with_gripper_down(sims):
    """Grasp, lift (+0.12 m) and place poses of every layout, at the jitter corners."""
    for name in ROBOTS:
        sim = sims[name]
        drv = Driver(sim)
        j = sim.config.layout_jitter
        for lay in LAYOUTS[name]:
            for sx, sy in ((-1, -1), (1, 1), (-1, 1), (1, -1)):
                d = np.array([sx * j, sy * j])
                obj = np.r_[np.asarray(lay.object_xy) + d, lay.object_z + 0.5 * sim.config.object_size]
                tgt = np.r_[np.asarray(lay.target_xy) - d, lay.target_z + 0.01 + 0.5 * sim.config.object_size]
                for p in (obj, obj + (0, 0, 0.12), tgt, tgt + (0, 0, 0.12)):
                    drv.q_cmd = sim.start_q
                    drv.ik(p + (0, 0, GRASP_OFFSET[name]))
            dist = np.hypot(*(np.asarray(lay.object_xy) - lay.target_xy))
            assert dist >= 0.15, f"{name} {lay.name}: object too close to the plate"


# ----------------------------------------------------------------------------- 2. M, G
@pytest.mark.parametrize("armature", ["default", "none", "robosuite"])
@pytest.mark.parametrize("name", ROBOTS)
def test_pinocchio_and_mujoco_agree_on_mass_matrix_and_gravity(sims, name, armature):
    """The scene's plant is the corrector's model, armature (reflected rotor inertia) included."""
    sim = sims[name] if armature == "default" else PickPlaceSim(RobotModel.builtin(name, armature=armature))
    robot = sim.robot
    assert robot.armature_source == ("menagerie" if armature == "default" else armature)
    oracle = DynamicsOracle(robot)
    m = sim.model
    d = mujoco.MjData(m)
    # Map MuJoCo dofs by joint name onto Pinocchio's v indices.
    names = robot.joint_names
    mj_dof = np.array([m.jnt_dofadr[m.joint(j).id] for j in names])
    mj_qpos = np.array([m.jnt_qposadr[m.joint(j).id] for j in names])
    pin_v = np.array([robot.model.idx_vs[robot.model.getJointId(j)] for j in names])
    pin_q = np.array([robot.model.idx_qs[robot.model.getJointId(j)] for j in names])
    lo, hi = robot.model.lowerPositionLimit, robot.model.upperPositionLimit
    rng = np.random.default_rng(3)
    M_full = np.zeros((m.nv, m.nv))
    worst_m = worst_g = 0.0
    for _ in range(10):
        qf = rng.uniform(lo, hi)
        d.qpos[:] = m.qpos0
        d.qpos[mj_qpos] = qf[pin_q]
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, M_full)
        M_mj = M_full[np.ix_(mj_dof, mj_dof)]
        G_mj = d.qfrc_bias[mj_dof]
        M_pin = oracle.mass_matrix(qf)
        M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T  # crba fills the upper triangle
        M_pin = M_pin[np.ix_(pin_v, pin_v)]
        G_pin = oracle.gravity(qf)[pin_v]
        worst_m = max(worst_m, np.abs(M_mj - M_pin).max() / np.abs(M_pin).max())
        worst_g = max(worst_g, np.abs(G_mj - G_pin).max() / max(np.abs(G_pin).max(), 1e-9))
    print(f"{name}: max rel |dM| {worst_m:.2e}, max rel |dG| {worst_g:.2e}")
    assert worst_m < 1e-8 and worst_g < 1e-8
    # The plant's armature is the robot model's, joint by joint (0 on the cube's free joint) ...
    arm_mj = np.zeros(m.nv)
    arm_mj[mj_dof] = robot.model.armature[pin_v]
    np.testing.assert_array_equal(m.dof_armature, arm_mj)
    assert (robot.model.armature.max() > 0.0) == (armature != "none")
    # ... and the pitfalls that would break the agreement are off in the scene.
    assert np.all(m.body_gravcomp == 0.0)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert m.body(robot.ee_frame).id > 0  # kept as a body (fuse = 0)


# ----------------------------------------------------------------------------- 3. tracking
@pytest.mark.parametrize("name,actuator", [("piper", "position"), ("piper", "torque"), ("panda", "position")])
def test_step_target_tracking(robots, name, actuator):
    sim = PickPlaceSim(robots[name], SimConfig(actuator=actuator))
    sim.reset(0, 0)
    q0 = sim.q
    step = 0.1 if name == "piper" else 0.02  # Panda: 0.02 rad keeps kp e within the 87/12 N m limits
    q_goal = q0 + step * np.where(np.arange(sim.robot.n_arm) % 2 == 0, 1.0, -1.0)
    sim.set_joint_command(q_goal)
    overshoot = np.zeros(sim.robot.n_arm)
    direction = np.sign(q_goal - q0)
    for _ in range(500):  # 1 s
        sim.step(0.002)
        overshoot = np.maximum(overshoot, (sim.q - q_goal) * direction)
    err = np.abs(sim.q - q_goal)
    print(f"{name}/{actuator}: steady-state error {err.max():.2e} rad, overshoot {overshoot.max() / step:.1%}")
    assert err.max() < 2e-3
    assert overshoot.max() < 0.1 * step  # < 10 % overshoot
    assert sim.warnings == 0
    # The effort carries the gravity torque the servo holds (G(q) + damping, at rest).
    oracle = DynamicsOracle(sim.robot)
    qf = sim.robot.neutral_q()
    qf[sim.robot.layout_q_index] = sim.joint_state()[0]
    assert np.allclose(sim.effort, oracle.gravity(qf)[sim.robot.arm_q_index], atol=0.05)


def test_plain_servo_has_gravity_error(robots):
    """Without the feed-forward the servo sags by G / kp (the feed-forward matters)."""
    sim = PickPlaceSim(robots["piper"], SimConfig(gravity_feedforward=False))
    sim.reset(0, 0)
    sim.set_joint_command(sim.start_q)
    sim.step(1.0)
    err = np.abs(sim.q - sim.start_q).max()
    assert err > 2e-3


# ----------------------------------------------------------------------------- 4. grasp
@pytest.mark.parametrize("name", ROBOTS)
def test_grasp_lift_place_succeeds(sims, name):
    sim = sims[name]
    sim.reset(layout=0, seed=1)
    closed, opened = sim.robot.gripper_range
    drv = Driver(sim)
    g = grasp_point(sim)
    drv.move(g + (0, 0, 0.10), 1.0, opened)
    drv.move(g, 0.8, opened)
    drv.hold(0.6, closed)
    st = sim.status()
    assert not st.released
    drv.move(g + (0, 0, 0.10), 0.8, closed)
    st = sim.status()
    lifted = sim.object_pose()[0][2] - sim.object_rest_height
    print(f"{name}: lifted {lifted:.3f} m, finger {sim.gripper_position:.4f} m")
    assert st.grasped, st
    assert lifted > 0.08
    assert not st.success and not st.object_on_target
    top, _ = sim.target_pose()
    place = top + (0, 0, 0.5 * sim.config.object_size + GRASP_OFFSET[name])
    drv.move(place + (0, 0, 0.10), 1.2, closed)
    assert sim.status().grasped
    drv.move(place + (0, 0, 0.003), 0.8, closed)
    drv.hold(0.5, opened)
    drv.move(place + (0, 0, 0.10), 0.6, opened, settle=0.5)
    st = sim.status()
    print(f"{name}: {st}")
    assert st.released and st.object_on_target and st.success, st
    assert st.placement_error < 0.02
    assert not st.grasped and not st.object_dropped
    assert sim.warnings == 0


def test_closing_beside_the_cube_does_not_grasp(sims):
    sim = sims["piper"]
    sim.reset(layout=0, seed=1)
    closed, opened = sim.robot.gripper_range
    drv = Driver(sim)
    start = sim.object_pose()[0]
    miss = grasp_point(sim) + (0.05, 0.0, 0.0)  # 5 cm beside the cube
    drv.move(miss + (0, 0, 0.10), 1.0, opened)
    drv.move(miss, 0.8, opened)
    drv.hold(0.6, closed)
    drv.move(miss + (0, 0, 0.10), 0.8, closed)
    st = sim.status()
    assert not st.grasped and st.released
    assert abs(sim.object_pose()[0][2] - sim.object_rest_height) < 0.003
    assert np.linalg.norm(sim.object_pose()[0][:2] - start[:2]) < 0.01
    assert sim.gripper_position < closed + 0.003  # the fingers closed on nothing


# ----------------------------------------------------------------------------- 5. determinism
def _rollout(sim: PickPlaceSim, layout: int, seed: int) -> np.ndarray:
    sim.reset(layout=layout, seed=seed)
    rng = np.random.default_rng(5)
    out = []
    q = sim.q
    for _ in range(40):
        q = q + rng.uniform(-0.02, 0.02, sim.robot.n_arm)
        sim.set_joint_command(q, float(rng.uniform(*sorted(sim.robot.gripper_range))))
        sim.step(0.01)
        out.append(np.concatenate([*sim.joint_state(), *sim.object_pose()]))
    return np.array(out)


def test_determinism_and_seed_jitter(sims):
    sim = sims["piper"]
    a = _rollout(sim, 3, 11)
    b = _rollout(sim, 3, 11)
    assert np.array_equal(a, b)  # bit-identical
    sim.reset(3, 11)
    p11, t11 = sim.object_pose()[0], sim.target_pose()[0]
    sim.reset(3, 12)
    p12, t12 = sim.object_pose()[0], sim.target_pose()[0]
    assert np.linalg.norm(p11[:2] - p12[:2]) > 1e-4 and np.linalg.norm(t11[:2] - t12[:2]) > 1e-4
    lay = get_layout("piper", 3)
    j = sim.config.layout_jitter
    assert np.all(np.abs(p12[:2] - lay.object_xy) <= j + 1e-12)
    assert np.all(np.abs(t12[:2] - lay.target_xy) <= j + 1e-12)
    # A fresh sim gives the same episode as a reused one.
    c = _rollout(PickPlaceSim(sim.robot), 3, 11)
    assert np.array_equal(a, c)


# ----------------------------------------------------------------------------- 6. elevated
@pytest.mark.parametrize("name", ROBOTS)
def test_elevated_object_and_target(sims, name):
    sim = sims[name]
    size = sim.config.object_size
    elevated = [i for i, l in enumerate(LAYOUTS[name]) if l.object_z > 0]
    raised = [i for i, l in enumerate(LAYOUTS[name]) if l.target_z > 0]
    assert elevated and raised
    for i in elevated:
        sim.reset(layout=i, seed=2)
        assert sim.object_rest_height > size / 2 + 0.01
        sim.set_joint_command(sim.start_q)
        sim.step(0.5)
        p, quat = sim.object_pose()
        assert abs(p[2] - sim.object_rest_height) < 2e-3, f"{name} layout {i}: cube fell ({p})"
        assert abs(quat[0]) > 0.999
        st = sim.status()
        assert not st.object_dropped and not st.grasped
        assert sim.warnings == 0
    for i in raised:
        sim.reset(layout=i, seed=2)
        top, _ = sim.target_pose()
        assert top[2] == pytest.approx(LAYOUTS[name][i].target_z + 0.01)


# ----------------------------------------------------------------------------- API
def test_scene_state_and_joint_state(sims):
    sim = sims["piper"]
    sim.reset(0, 0)
    s = sim.scene_state()
    assert isinstance(s, SceneState)
    assert s.q.shape == (8,) and s.qd.shape == (8,) and s.effort.shape == (8,)  # arm + fingers, as joint_states
    assert np.allclose(s.object_position, sim.object_pose()[0])
    assert s.object_position[2] == pytest.approx(sim.object_rest_height)  # cube centre
    assert np.allclose(s.target_position, sim.target_pose()[0])
    assert s.table_height == 0.0 and s.time == 0.0
    q, qd, eff = sim.joint_state()
    assert len(sim.joint_names) == q.size == qd.size == eff.size == 8
    assert q[6] == pytest.approx(sim.robot.gripper_range[1]) and q[7] == pytest.approx(-q[6])
    # The TCP is the Pinocchio EE frame.
    oracle = DynamicsOracle(sim.robot)
    qf = sim.robot.neutral_q()
    qf[sim.robot.layout_q_index] = q
    assert np.allclose(sim.tcp_position(), oracle.fk(qf).translation, atol=1e-9)
    assert isinstance(sim.status(), EpisodeStatus)


def test_command_validation(sims):
    sim = sims["piper"]
    with pytest.raises(ValueError, match="shape"):
        sim.set_joint_command(np.zeros(5))
    with pytest.raises(ValueError, match="finite"):
        sim.set_joint_command(np.full(6, np.nan))
    with pytest.raises(ValueError, match="gripper"):
        sim.set_joint_command(sim.start_q, gripper=0.2)
    with pytest.raises(ValueError, match=r"0\.\.9"):
        get_layout("piper", 10)
    with pytest.raises(ValueError, match="robot"):
        get_layout("ur5", 0)
    assert isinstance(get_layout("panda", 9), Layout)


# ----------------------------------------------------------------------------- 7. config
@pytest.mark.parametrize("field,value", [
    ("physics_dt", 0.0), ("physics_dt", float("nan")), ("actuator", "velocity"), ("kp", (1.0, -2.0)),
    ("kv", "fast"), ("layout_jitter", 0.5), ("object_size", 0.08), ("object_size", 0.001),
    ("object_mass", -1.0), ("plate_radius", 0.0), ("gripper_speed", 0.0), ("friction", float("inf")),
])
def test_simconfig_validation_names_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        SimConfig(**{field: value})


def test_gain_length_checked(robots):
    with pytest.raises(ValueError, match="kp"):
        PickPlaceSim(robots["piper"], SimConfig(kp=(1.0,) * 7))


def test_speed(sims):
    """5 s of sim at 500 Hz, position actuators: report the real-time factor."""
    sim = sims["piper"]
    sim.reset(0, 0)
    sim.set_joint_command(sim.start_q, sim.robot.gripper_range[0])
    t0 = time.perf_counter()
    sim.step(5.0)
    wall = time.perf_counter() - t0
    print(f"piper: {2500 / wall:.0f} physics steps/s, real-time factor {5.0 / wall:.0f}")
    assert 5.0 / wall > 5.0  # generous: shared 2-core CI
