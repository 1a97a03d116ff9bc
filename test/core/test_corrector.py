"""The corrector against the spec: modes, blend, weights, residual, IK, bad input."""

import math

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from actionground_ros.core import (ActionGroundCorrector, Change, ConfigError, CorrectorConfig,
                                   DynamicsOracle, InputError, Phase, RobotModel, SceneState,
                                   StepStatus, softmax)
from actionground_ros.core.descriptions.piper import piper_urdf
from actionground_ros.core.phase import PhaseCorrection

ROBOTS = {}


def robot(name):
    if name not in ROBOTS:
        ROBOTS[name] = RobotModel.builtin(name)
    return ROBOTS[name]


def corrector(name="piper", **cfg):
    return ActionGroundCorrector(robot(name), CorrectorConfig.from_dict(cfg))


def random_scene(r, rng, effort=True, near=None, env=None):
    """A valid scene: q inside the envelope, object and target near the arm."""
    env = env or r.envelope()
    q = rng.uniform(env.lower, env.upper)
    obj = rng.uniform([0.15, -0.25, 0.0], [0.45, 0.25, 0.08])
    if near is not None:
        obj = near + rng.uniform(-0.04, 0.04, 3) * (1, 1, 0)
    return SceneState(q=q, qd=rng.uniform(-0.5, 0.5, r.n_arm),
                      effort=rng.uniform(-3, 3, r.n_arm) if effort else None,
                      object_position=obj, target_position=rng.uniform([0.15, -0.25, 0.0], [0.45, 0.25, 0.0]),
                      table_height=0.0, time=0.0)


def random_action(rng, g=None):
    a = np.concatenate([rng.uniform(-1, 1, 6), [rng.choice([-1.0, 1.0]) if g is None else g]])
    return a


def dls_target(c, scene, a, clamp=True, guard=None):
    """Independent recomputation of the IK target of a refined action: with the execution's
    speed clamp (``clamp``) and continuity guard (``guard``, default as ``clamp``); without
    both, the raw action's implied motion."""
    r = c.robot
    q = r.neutral_q()
    q[r.arm_q_index] = scene.q
    jac = DynamicsOracle(r).jacobian(q)[:, r.arm_q_index]
    act = c.config.action
    dx = a[:6] * np.array([act.position_scale] * 3 + [act.rotation_scale] * 3)
    ex = c.config.execution
    if clamp:  # the execution speed clamp, direction kept
        for part, vmax in ((slice(0, 3), ex.max_linear_speed), (slice(3, 6), ex.max_angular_speed)):
            n = np.linalg.norm(dx[part])
            if n > vmax * act.policy_period:
                dx[part] *= vmax * act.policy_period / n
    ws = c.config.workspace
    if clamp and ws.enabled:  # the workspace guard: the goal inside the box, above the table plane
        p = np.array(DynamicsOracle(r).fk(q).translation)
        hang = 0.0
        g_closed = (a[6] - act.gripper_open) / (act.gripper_closed - act.gripper_open) > 0.5
        if scene.object_position is not None and scene.target_position is not None and g_closed:
            o = np.asarray(scene.object_position, dtype=float)
            if np.linalg.norm(o - p) <= ws.held_radius:
                hang = max(0.0, p[2] - o[2])
        lo = np.array(ws.box_min, dtype=float)
        hi = np.array(ws.box_max, dtype=float)
        lo[2] = max(lo[2], scene.table_height + ws.table_margin + hang)
        hi[2] = max(hi[2], lo[2])
        clipped = np.clip(p + dx[:3], lo, hi) - p
        if np.any(clipped != dx[:3]):
            n = np.linalg.norm(clipped)
            dx[:3] = clipped * min(1.0, ex.max_linear_speed * act.policy_period / n) if n > 0 else clipped
    lam = c.config.execution.ik_damping
    dq = jac.T @ np.linalg.solve(jac @ jac.T + lam ** 2 * np.eye(6), dx)
    peak = np.abs(dq).max()
    if (clamp if guard is None else guard) and peak > ex.max_joint_step:  # the continuity guard: the whole step scaled to fit, 1 % margin
        dq *= 0.99 * ex.max_joint_step / peak
    target = np.clip(scene.q + dq, c.envelope.lower, c.envelope.upper)
    if clamp and np.any(target != scene.q + dq):  # the speed clamp again after the position clamp
        v = jac @ (target - scene.q)
        s = min(1.0, ex.max_linear_speed * act.policy_period / max(np.linalg.norm(v[:3]), 1e-300),
                ex.max_angular_speed * act.policy_period / max(np.linalg.norm(v[3:]), 1e-300))
        if s < 1.0:
            target = np.clip(scene.q + s * (target - scene.q), c.envelope.lower, c.envelope.upper)
    return target, dq


@pytest.mark.parametrize("name", ["piper", "panda"])
def test_modes_differ_only_where_the_spec_says(name):
    rng = np.random.default_rng(1)
    for _ in range(40):
        scene = random_scene(robot(name), rng)
        a_raw = random_action(rng)
        results = {}
        for mode in ("baseline", "temporal", "actionground", "actionground_el"):
            c = corrector(name, mode=mode)
            results[mode] = (c, c.step(a_raw, scene))
        c, base = results["baseline"]
        np.testing.assert_array_equal(base.action, a_raw)
        assert base.diagnostics.weights is None and base.diagnostics.residual is None

        _, temp = results["temporal"]  # first step after reset: EMA starts at the input
        np.testing.assert_array_equal(temp.action, a_raw)

        c_ag, ag = results["actionground"]
        d = ag.diagnostics
        ref_a, _ = PhaseCorrection(c_ag.config.correction, c_ag.config.action).apply(
            d.phase, a_raw, d.ee_position, np.asarray(scene.object_position), d.d_object_xy, d.d_target_xy)
        np.testing.assert_allclose(d.branch_a, ref_a, atol=1e-15)
        np.testing.assert_allclose(ag.action, 0.95 * a_raw + 0.05 * ref_a, atol=1e-12)

        c_el, el = results["actionground_el"]
        q = robot(name).neutral_q()
        q[robot(name).arm_q_index] = scene.q
        w = softmax(1.0 / np.diag(DynamicsOracle(robot(name)).mass_matrix(q))[:7])
        np.testing.assert_allclose(el.diagnostics.weights, w, atol=1e-12)
        a_phys = w * ref_a + (1 - w) * a_raw
        np.testing.assert_allclose(el.diagnostics.physics_action, a_phys, atol=1e-12)
        np.testing.assert_allclose(el.action, 0.95 * a_raw + 0.05 * a_phys, atol=1e-12)
        assert el.diagnostics.phase == ag.diagnostics.phase == base.diagnostics.phase

        # Every mode executes its own refined action through the same IK.
        for mode, (cm, res) in results.items():
            if res.status == StepStatus.OK:
                target, _ = dls_target(cm, scene, res.action)
                np.testing.assert_allclose(res.joint_target, target, atol=1e-9, err_msg=mode)


def test_temporal_ema_on_position_only_and_reset():
    c = corrector(mode="temporal")
    rng = np.random.default_rng(2)
    scene = random_scene(c.robot, rng)
    a1, a2 = random_action(rng), random_action(rng)
    c.step(a1, scene)
    out = c.step(a2, scene).action
    np.testing.assert_allclose(out[:3], 0.85 * a1[:3] + 0.15 * a2[:3])
    np.testing.assert_array_equal(out[3:], a2[3:])
    c.reset()
    np.testing.assert_array_equal(c.step(a2, scene).action, a2)


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), mode=st.sampled_from(["actionground", "actionground_el"]),
       cap=st.floats(0.0, 1.0), g=st.floats(-3.0, 3.0), weighting=st.sampled_from(["inertia", "lambda", "constant"]))
def test_blend_cap_invariant(seed, mode, cap, g, weighting):
    rng = np.random.default_rng(seed)
    c = corrector("piper", mode=mode, **{"blend.cap": cap, "blend.weighting": weighting})
    scene = random_scene(c.robot, rng, near=np.array([0.3, 0.0, 0.0]) if seed % 2 else None)
    a_raw = random_action(rng, g=g)
    res = c.step(a_raw, scene)
    d = res.diagnostics
    delta = np.abs(res.action - a_raw)
    bound = cap * np.abs(d.physics_action - a_raw) + 1e-12
    if abs(g) > 1.5:
        assert res.action[6] == g  # gripper override
        delta[6] = 0.0
    assert np.all(delta <= bound)
    assert np.all(np.isfinite(res.action)) and np.all(np.isfinite(res.joint_target))


@pytest.mark.parametrize("weighting", ["inertia", "lambda", "constant"])
@pytest.mark.parametrize("name", ["piper", "panda"])
def test_weights_on_the_simplex(name, weighting):
    rng = np.random.default_rng(3)
    c = corrector(name, **{"blend.weighting": weighting})
    for _ in range(50):
        w = c.step(random_action(rng), random_scene(c.robot, rng)).diagnostics.weights
        assert w.shape == (7,) and np.all(w >= 0) and math.isclose(w.sum(), 1.0, rel_tol=1e-12)
        if weighting == "constant":
            np.testing.assert_allclose(w, 1 / 7)
        if weighting == "lambda":
            assert w[6] == pytest.approx(1 / 7)


def test_lambda_weights_use_the_operational_space_inertia():
    c = corrector("panda", **{"blend.weighting": "lambda"})
    rng = np.random.default_rng(4)
    scene = random_scene(c.robot, rng)
    w = c.step(random_action(rng), scene).diagnostics.weights
    q = c.robot.neutral_q()
    q[c.robot.arm_q_index] = scene.q
    lam = DynamicsOracle(c.robot).operational_space_inertia(q)
    np.testing.assert_allclose(w[:6], (6 / 7) * softmax(1.0 / np.diag(lam)), rtol=1e-9, atol=1e-15)


def test_gripper_override_passes_a_deliberate_raw_gripper():
    # Branch A alone: on the Piper the inertia weights put ~0 on the gripper channel.
    c = corrector(mode="actionground")
    rng = np.random.default_rng(5)
    far = random_scene(c.robot, rng)
    far.object_position = np.array([-0.4, 0.4, 0.0])  # approach: the veto acts on g
    res = c.step(random_action(rng, g=2.0), far)
    assert res.diagnostics.phase == Phase.APPROACH
    assert res.action[6] == 2.0 and res.diagnostics.changes & Change.GRIPPER_OVERRIDE
    res = c.step(random_action(rng, g=1.0), far)  # within the override threshold: capped veto
    assert res.action[6] == pytest.approx(0.95 * 1.0 + 0.05 * -1.0)
    assert not res.diagnostics.changes & Change.GRIPPER_OVERRIDE


def test_residual_is_the_euler_lagrange_residual_of_the_implied_acceleration():
    c = corrector("panda")
    rng = np.random.default_rng(6)
    scene = random_scene(c.robot, rng)
    a_raw = random_action(rng)
    d = c.step(a_raw, scene).diagnostics
    r = c.robot
    q = r.neutral_q()
    q[r.arm_q_index] = scene.q
    v = np.zeros(r.model.nv)
    v[r.arm_q_index] = scene.qd
    _, dq_vla = dls_target(c, scene, a_raw, clamp=False)  # Branch B reads the raw action
    dt = c.config.action.policy_period
    qdd = np.zeros(r.model.nv)
    qdd[r.arm_q_index] = 2 * (dq_vla - scene.qd * dt) / dt ** 2
    oracle = DynamicsOracle(r)
    m = oracle.mass_matrix(q)
    expected = (m @ qdd + oracle.nonlinear_effects(q, v))[r.arm_q_index] - scene.effort
    np.testing.assert_allclose(d.residual, expected, rtol=1e-9, atol=1e-9)
    assert d.residual_norm == pytest.approx(np.linalg.norm(expected))
    assert d.work_energy_residual == pytest.approx(dq_vla @ expected, rel=1e-9)


def test_no_effort_no_residual_and_flagged():
    c = corrector()
    rng = np.random.default_rng(7)
    d = c.step(random_action(rng), random_scene(c.robot, rng, effort=False)).diagnostics
    assert d.residual is None and d.residual_norm is None and d.changes & Change.NO_EFFORT
    assert d.weights is not None  # the blend itself does not need the effort


def test_gated_variant():
    rng = np.random.default_rng(8)
    scene = random_scene(robot("piper"), rng, near=np.array([0.3, 0.0, 0.0]))
    a_raw = random_action(rng)
    ag = corrector(mode="actionground").step(a_raw, scene)
    off = corrector(**{"blend.gated": True, "blend.residual_eps": 1e9}).step(a_raw, scene)
    assert off.diagnostics.changes & Change.GATED_OFF
    np.testing.assert_allclose(off.action, ag.action, atol=1e-15)
    on = corrector(**{"blend.gated": True, "blend.residual_eps": 1e-9}).step(a_raw, scene)
    always = corrector().step(a_raw, scene)
    np.testing.assert_array_equal(on.action, always.action)


def test_joint_names_are_mapped_by_name():
    c = corrector()
    r = c.robot
    rng = np.random.default_rng(9)
    scene = random_scene(r, rng)
    a = random_action(rng)
    ref = corrector().step(a, scene)
    names = list(reversed(r.arm_joint_names)) + ["camera_pan"]
    perm = [r.arm_joint_names.index(n) for n in names[:-1]]
    named = SceneState(q=np.append(scene.q[perm], 9.0), qd=np.append(scene.qd[perm], 9.0),
                       effort=np.append(scene.effort[perm], 9.0), object_position=scene.object_position,
                       target_position=scene.target_position, joint_names=names)
    res = c.step(a, named)
    np.testing.assert_array_equal(res.joint_target, ref.joint_target)
    np.testing.assert_array_equal(res.action, ref.action)
    with pytest.raises(InputError) as err:
        corrector().step(a, SceneState(q=np.zeros(5), object_position=scene.object_position,
                                       target_position=scene.target_position, joint_names=names[:5]))
    assert err.value.field == "scene.joint_names" and "joint6" in str(err.value) or "joint1" in str(err.value)
    with pytest.raises(InputError) as err:
        corrector().step(a, SceneState(q=np.zeros(6), object_position=scene.object_position,
                                       target_position=scene.target_position, joint_names=names))
    assert err.value.field == "scene.q"


def test_gripper_joints_from_the_state_reach_the_dynamics():
    c = corrector()
    rng = np.random.default_rng(10)
    scene = random_scene(c.robot, rng)
    a = random_action(rng)
    closed = c.step(a, scene).diagnostics.residual
    wide = SceneState(q=np.append(scene.q, [0.035, -0.035]), qd=scene.qd, effort=scene.effort,
                      object_position=scene.object_position, target_position=scene.target_position)
    opened = corrector().step(a, wide).diagnostics.residual
    assert not np.allclose(closed, opened)  # finger positions change G(q) through the hand


@pytest.mark.parametrize("field, value", [
    ("action", [0.1] * 6), ("scene.q", np.zeros((2, 6))), ("scene.object_position", [0.1, 0.2]),
    ("scene.target_position", "abc"), ("scene.qd", np.zeros(4)), ("scene.effort", np.zeros(9)),
])
def test_wrong_shape_raises_a_typed_error_naming_the_field(field, value):
    c = corrector()
    rng = np.random.default_rng(11)
    scene = random_scene(c.robot, rng)
    a = random_action(rng)
    if field == "action":
        a = value
    else:
        setattr(scene, field.split(".")[1], value)
    with pytest.raises(InputError) as err:
        c.step(a, scene)
    assert err.value.field == field


def test_non_finite_inputs_hold_and_never_emit_nan():
    c = corrector()
    rng = np.random.default_rng(12)
    scene = random_scene(c.robot, rng)
    good = c.step(np.array([0.1, 0, 0, 0, 0, 0, 1.0]), scene)
    assert good.ok
    cases = []
    a = random_action(rng)
    a[2] = np.nan
    cases.append((a, scene, StepStatus.REJECTED_ACTION))
    a = random_action(rng)
    a[0] = 1e6  # absurd: beyond action.max_abs_action
    cases.append((a, scene, StepStatus.REJECTED_ACTION))
    for field in ("q", "qd", "effort"):
        s = random_scene(c.robot, rng)
        getattr(s, field)[3] = np.inf if field == "effort" else np.nan
        cases.append((random_action(rng), s, StepStatus.REJECTED_STATE))
    s = random_scene(c.robot, rng)
    s.object_position = np.array([0.3, np.nan, 0.0])
    cases.append((random_action(rng), s, StepStatus.REJECTED_SCENE))
    s = random_scene(c.robot, rng)
    s.table_height = np.nan
    cases.append((random_action(rng), s, StepStatus.REJECTED_SCENE))
    for a, s, status in cases:
        res = c.step(a, s)
        assert res.status == status, res.message
        assert np.all(np.isfinite(res.action)) and np.all(res.action[:6] == 0.0)
        assert res.action[6] == good.action[6]  # keep the last accepted gripper command
        np.testing.assert_array_equal(res.joint_target, good.joint_target)  # hold the last target
        assert res.message and res.diagnostics is None


def test_hold_before_any_valid_target():
    c = corrector()
    rng = np.random.default_rng(13)
    s = random_scene(c.robot, rng)
    a = random_action(rng)
    a[0] = np.nan
    res = c.step(a, s)
    np.testing.assert_array_equal(res.joint_target, s.q)  # the measured position (inside the envelope)
    s.q[0] = np.nan
    assert c.step(random_action(rng), s).joint_target is None  # nothing valid to hold


@pytest.mark.parametrize("name", ["piper", "panda"])
def test_ik_target_never_leaves_the_envelope(name):
    """Property over 10^4 random states and actions, including absurd ones."""
    c = corrector(name)
    env = c.envelope
    rng = np.random.default_rng(14)
    hard_lo = env.lower - c.config.execution.position_margin
    hard_hi = env.upper + c.config.execution.position_margin
    statuses = set()
    for i in range(10_000):
        scene = random_scene(c.robot, rng)
        if i % 3 == 0:  # measured anywhere within the hard limits, including the margin
            scene.q = rng.uniform(hard_lo, hard_hi)
        a = random_action(rng) * rng.choice([1.0, 5.0, 10.0])
        res = c.step(a, scene)
        statuses.add(res.status)
        t = res.joint_target
        assert t is not None and np.all(np.isfinite(t))
        assert np.all(t >= env.lower) and np.all(t <= env.upper), (i, t)
        if res.status == StepStatus.OK:  # the continuity guard: no joint moves more than max_joint_step
            start = np.clip(scene.q, env.lower, env.upper)
            assert np.abs(t - start).max() <= c.config.execution.max_joint_step + 1e-12
    assert StepStatus.OK in statuses


def test_continuity_guard_scales_an_oversized_step():
    """A step asking a joint for more than max_joint_step is executed scaled down to fit
    (translation and rotation together: the single DLS step is linear in dx, so the joint
    step keeps its direction); min_step_fraction 1 is the guard that only held."""
    cfg = {"mode": "baseline", "execution.max_joint_step": 0.05}
    c = corrector("piper", **cfg)
    rng = np.random.default_rng(15)
    scene = random_scene(c.robot, rng)
    first = c.step(np.zeros(7), scene)
    assert first.ok
    a = np.array([0.2, 0, 0, 0.0, 0.0, 2.0, 1.0])  # 1 cm and (speed clamp) 0.125 rad of yaw: > 0.05 rad on a joint
    _, dq_asked = dls_target(c, scene, a, guard=False)
    peak = np.abs(dq_asked).max()
    assert peak > 0.05
    res = c.step(a, scene)
    assert res.ok and res.diagnostics.changes & Change.JOINT_STEP_SCALED
    assert "joint_step_scaled" in res.diagnostics.explain()
    np.testing.assert_allclose(res.joint_target - scene.q, 0.99 * 0.05 / peak * dq_asked, atol=1e-12)
    np.testing.assert_array_equal(res.action, a)  # the refined action itself is not rewritten
    holding = corrector("piper", **cfg, **{"execution.min_step_fraction": 1.0})
    first = holding.step(np.zeros(7), scene)
    res = holding.step(a, scene)
    assert res.status == StepStatus.HOLD_JOINT_JUMP
    np.testing.assert_array_equal(res.joint_target, first.joint_target)


#: Livelocks of a guard that only held (it held, the policy asked again, the arm had not
#: moved, forever): a start q [rad] and the waypoint [m] a fast expert heads for. Piper:
#: the sim's layout 0 with the scripted expert at max_action 1.0, the cube grasped, the
#: first step toward the pre-place waypoint (its wrist would turn > 0.5 rad); Panda: found
#: by a search over random states and goals.
LIVELOCKS = {
    "piper": ([0.0469, 1.0687, -0.5462, 0.0195, 0.5798, 0.0346], [0.2308, -0.1297, 0.105]),
    "panda": ([2.593, -0.083, -1.364, -2.786, -1.648, 0.755, -1.948], [0.25, 0.257, 0.305]),
}


def chase(c, q, goal, steps=50):
    """Run a fast expert (0.6 of the remaining distance per step, capped at 1 unit = 5 cm)
    toward ``goal``, feeding each joint target back as the measured q (perfect tracking).

    Returns (statuses, scaled flags, largest joint move per step [rad], TCP-goal distance
    after each step [m])."""
    r = c.robot
    oracle = DynamicsOracle(r)
    q, goal = np.array(q, dtype=float), np.asarray(goal, dtype=float)

    def tcp(q_arm):
        q_full = r.neutral_q()
        q_full[r.arm_q_index] = q_arm
        return oracle.fk(q_full).translation

    statuses, scaled, moves, dist = [], [], [], []
    for _ in range(steps):
        p = tcp(q)
        a = np.zeros(7)
        a[:3] = np.clip(0.6 * (goal - p) / c.config.action.position_scale, -1.0, 1.0)
        a[6] = 1.0  # the cube stays grasped
        res = c.step(a, SceneState(q=q, qd=np.zeros(r.n_arm), object_position=p, target_position=goal))
        statuses.append(res.status)
        scaled.append(res.diagnostics is not None and bool(res.diagnostics.changes & Change.JOINT_STEP_SCALED))
        moves.append(np.abs(res.joint_target - q).max())
        q = res.joint_target
        dist.append(np.linalg.norm(tcp(q) - goal))
    return statuses, scaled, moves, dist


@pytest.mark.parametrize("name", ["piper", "panda"])
@pytest.mark.parametrize("iterations", [1, 5])
def test_a_fast_policy_makes_progress_under_the_continuity_guard(name, iterations):
    """Issue 9 item 14: a policy that keeps asking for more than max_joint_step per step
    reaches its goal at steps scaled to fit, where a guard that only held never moved."""
    q0, goal = LIVELOCKS[name]
    cfg = {"mode": "baseline", "execution.ik_iterations": iterations}
    statuses, _, moves, dist = chase(corrector(name, **cfg, **{"execution.min_step_fraction": 1.0}), q0, goal)
    assert set(statuses) == {StepStatus.HOLD_JOINT_JUMP} and max(moves) == 0.0  # the livelock
    assert min(dist) > 0.1
    c = corrector(name, **cfg)
    statuses, scaled, moves, dist = chase(c, q0, goal)
    assert set(statuses) == {StepStatus.OK}
    assert scaled[0]  # the step the guard used to hold
    assert max(moves) <= c.config.execution.max_joint_step + 1e-12
    assert all(later <= earlier + 1e-12 for earlier, later in zip(dist, dist[1:]))  # every step closer
    assert dist[7] < 1e-3  # within 1 mm after 8 steps (0.4 s)


#: Near-singular configurations [rad]: the Piper's wrist with joint 5 at 0 (joints 4 and 6
#: aligned); the Panda 1 mrad from q2 = 0, q3 = -pi/2, q5 = pi/2.
SINGULAR = {
    "piper": [0.0, 1.0, -0.8, 0.0, 0.0, 0.0],
    "panda": [0.0, 0.001, -math.pi / 2, -1.0, math.pi / 2, 1.4, 0.8],
}


@pytest.mark.parametrize("name", ["piper", "panda"])
@pytest.mark.parametrize("iterations", [1, 20])
def test_continuity_guard_holds_where_even_a_small_step_does_not_fit(name, iterations):
    """Near a singularity with little damping, 4 cm along the direction the arm has (nearly)
    lost needs more than max_joint_step even at 1 % of it: the guard holds. The default
    damping bounds the DLS gain, and the same step is executed within max_joint_step."""
    r = robot(name)
    q = np.array(SINGULAR[name])
    q_full = r.neutral_q()
    q_full[r.arm_q_index] = q
    u, sigma, _ = np.linalg.svd(DynamicsOracle(r).jacobian(q_full)[:, r.arm_q_index])
    assert sigma[-1] < 2e-4
    dx = 0.04 * u[:, -1] / np.linalg.norm(u[:3, -1])  # 4 cm, with the rotation that direction has
    a = np.concatenate([dx[:3] / 0.05, dx[3:] / 0.5, [1.0]])
    scene = SceneState(q=q, qd=np.zeros(r.n_arm), object_position=np.array([0.3, 0.0, 0.0]),
                       target_position=np.array([0.3, 0.1, 0.0]))
    c = corrector(name, mode="baseline", **{"execution.ik_damping": 1e-4, "execution.ik_iterations": iterations})
    first = c.step(np.zeros(7), scene)
    assert first.ok
    _, dq = dls_target(c, scene, a, guard=False)
    assert 0.01 * np.abs(dq).max() > c.config.execution.max_joint_step  # even 1 % of the single step
    res = c.step(a, scene)
    assert res.status == StepStatus.HOLD_JOINT_JUMP
    np.testing.assert_array_equal(res.joint_target, first.joint_target)
    damped = corrector(name, mode="baseline", **{"execution.ik_iterations": iterations})
    res = damped.step(a, scene)
    assert res.ok and np.abs(res.joint_target - q).max() <= damped.config.execution.max_joint_step + 1e-12


def test_more_ik_iterations_reach_the_commanded_pose_better():
    rng = np.random.default_rng(16)
    r = robot("panda")
    oracle = DynamicsOracle(r)
    errs = {1: [], 5: []}
    for _ in range(20):
        scene = random_scene(r, rng)
        a = np.array([0.6, -0.4, 0.4, 0.3, -0.2, 0.4, -1.0])  # inside the execution speed clamp
        for it in errs:
            c = corrector("panda", mode="baseline", **{"execution.ik_iterations": it,
                                                       "execution.max_joint_step": 3.0})
            res = c.step(a, scene)
            q0, q1 = r.neutral_q(), r.neutral_q()
            q0[r.arm_q_index], q1[r.arm_q_index] = scene.q, res.joint_target
            goal = oracle.fk(q0).translation + a[:3] * 0.05
            errs[it].append(np.linalg.norm(oracle.fk(q1).translation - goal))
    assert np.median(errs[5]) < 0.2 * np.median(errs[1])


def test_reset_clears_episode_state():
    c = corrector(**{"phase.phase_memory": True})
    rng = np.random.default_rng(17)
    scene = random_scene(c.robot, rng)
    assert c.step(np.zeros(7), scene).ok
    assert c.detector.phase is not None and c._last_target is not None
    c.reset()
    assert c.detector.phase is None and c._last_target is None and c.correction._ema is None


def test_velocity_is_estimated_when_missing():
    c = corrector()
    rng = np.random.default_rng(18)
    s = random_scene(c.robot, rng)
    s.qd, s.time = None, 1.0
    d1 = c.step(random_action(rng), s).diagnostics
    assert d1.changes & Change.VELOCITY_ESTIMATED
    s2 = SceneState(q=s.q + 0.01, object_position=s.object_position, target_position=s.target_position,
                    effort=s.effort, time=1.1)
    assert c.step(random_action(rng), s2).diagnostics.changes & Change.VELOCITY_ESTIMATED


def test_gripper_target_maps_the_convention_to_finger_position():
    c = corrector(mode="baseline")
    rng = np.random.default_rng(19)
    s = random_scene(c.robot, rng)
    assert c.step(random_action(rng, g=-1.0), s).gripper_target == pytest.approx(0.035)  # open
    assert c.step(random_action(rng, g=1.0), s).gripper_target == pytest.approx(0.0)  # closed
    assert c.step(random_action(rng, g=0.0), s).gripper_target == pytest.approx(0.0175)
    assert c.step(random_action(rng, g=3.0), s).gripper_target == pytest.approx(0.0)  # clipped


def test_inertia_weights_need_seven_coordinates():
    arm_only = RobotModel(piper_urdf(with_gripper=False), ee_frame="tcp", name="piper_arm")
    with pytest.raises(ConfigError, match="blend.weighting"):
        ActionGroundCorrector(arm_only, CorrectorConfig())
    # A user URDF has no acceleration limits: the envelope refuses it until one is given.
    with pytest.raises(Exception, match="execution.default_acceleration"):
        ActionGroundCorrector(arm_only, CorrectorConfig.from_dict({"blend.weighting": "constant"}))
    c = ActionGroundCorrector(arm_only, CorrectorConfig.from_dict(
        {"blend.weighting": "constant", "execution.default_acceleration": 2.0}))
    assert np.all(c.envelope.acceleration == 2.0 * 0.9)
    rng = np.random.default_rng(20)
    assert c.step(np.zeros(7), random_scene(arm_only, rng, env=c.envelope)).ok


def test_live_reconfigure_switches_mode():
    c = corrector(mode="baseline")
    rng = np.random.default_rng(21)
    s = random_scene(c.robot, rng)
    a = random_action(rng)
    assert c.step(a, s).diagnostics.weights is None
    c.configure(c.config.replace(mode="actionground_el"))
    assert c.step(a, s).diagnostics.weights is not None


def test_rotation_is_a_base_frame_rotation_vector():
    c = corrector("panda", mode="baseline", **{"execution.ik_iterations": 20})
    rng = np.random.default_rng(22)
    s = random_scene(c.robot, rng)
    a = np.array([0, 0, 0, 0.0, 0.0, 0.2, -1.0])  # 0.1 rad about base z
    res = c.step(a, s)
    r = c.robot
    oracle = DynamicsOracle(r)
    q0, q1 = r.neutral_q(), r.neutral_q()
    q0[r.arm_q_index], q1[r.arm_q_index] = s.q, res.joint_target
    rel = oracle.fk(q1).rotation @ oracle.fk(q0).rotation.T
    np.testing.assert_allclose(pin.log3(rel), [0, 0, 0.1], atol=2e-3)


_any_float = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-2.0, 2.0))


@settings(max_examples=400, deadline=None)
@given(action=st.lists(_any_float, min_size=7, max_size=7), q=st.lists(_any_float, min_size=6, max_size=6),
       obj=st.lists(_any_float, min_size=3, max_size=3), tau=st.lists(_any_float, min_size=6, max_size=6),
       mode=st.sampled_from(["baseline", "temporal", "actionground", "actionground_el"]))
def test_arbitrary_values_never_give_nan_or_an_untyped_exception(action, q, obj, tau, mode):
    c = corrector(mode=mode)
    res = c.step(np.array(action), SceneState(q=np.array(q), qd=np.zeros(6), effort=np.array(tau),
                                              object_position=np.array(obj),
                                              target_position=np.array([0.3, 0.0, 0.0])))
    assert np.all(np.isfinite(res.action))
    if res.joint_target is not None:
        assert np.all(np.isfinite(res.joint_target)) and c.envelope.contains(res.joint_target)
    if res.diagnostics is not None:
        for name in ("branch_a", "physics_action", "ee_position"):
            assert np.all(np.isfinite(getattr(res.diagnostics, name)))


def test_over_large_steps_are_scaled_with_direction_kept():
    """Fault case 5: a 0.5 m / 5 rad step is executed as at most v_max * dt, same direction."""
    rng = np.random.default_rng(23)
    c = corrector("panda", mode="baseline", **{"execution.ik_iterations": 10, "execution.max_joint_step": 3.0})
    r = c.robot
    oracle = DynamicsOracle(r)
    s = random_scene(r, rng)
    s.q = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 1.9, 0.8])  # well-conditioned
    a = np.array([8.0, -6.0, 0.0, 0.0, 0.0, 0.0, -1.0])  # 0.5 m
    res = c.step(a, s)
    assert res.diagnostics.changes & Change.SPEED_CLAMPED
    q0, q1 = r.neutral_q(), r.neutral_q()
    q0[r.arm_q_index], q1[r.arm_q_index] = s.q, res.joint_target
    moved = oracle.fk(q1).translation - oracle.fk(q0).translation
    limit = c.config.execution.max_linear_speed * c.config.action.policy_period
    assert np.linalg.norm(moved) <= limit * 1.01
    assert moved @ a[:3] / (np.linalg.norm(moved) * np.linalg.norm(a[:3])) > 0.99
    np.testing.assert_array_equal(res.action, a)  # the refined action itself is not rewritten


def test_a_callers_envelope_survives_reconfiguration():
    r = robot("piper")
    env = r.envelope(position_margin=0.3)
    c = ActionGroundCorrector(r, CorrectorConfig(), envelope=env)
    c.configure(c.config.replace(mode="baseline"))
    assert c.envelope is env
    rng = np.random.default_rng(24)
    res = c.step(random_action(rng) * 10, random_scene(r, rng, env=env))
    assert env.contains(res.joint_target)


def _same_result(r1, r2):
    assert r1.status == r2.status
    assert r1.action.tolist() == r2.action.tolist()
    assert r1.joint_target.tolist() == r2.joint_target.tolist()
    d1, d2 = r1.diagnostics, r2.diagnostics
    assert d1.phase == d2.phase and d1.changes == d2.changes
    assert (d1.weights is None) == (d2.weights is None)
    if d1.weights is not None:
        assert d1.weights.tolist() == d2.weights.tolist()
    assert d1.residual_norm == d2.residual_norm


@pytest.mark.parametrize("name", ["piper", "panda"])
@pytest.mark.parametrize("weighting", ["inertia", "lambda"])
def test_prepare_gives_exactly_the_step_without_it(name, weighting):
    """prepare() only moves work earlier: same results, bit for bit, whether the prepared
    configuration is the step's (used) or another one (recomputed)."""
    rng = np.random.default_rng(7)
    r = robot(name)
    plain = corrector(name, mode="actionground_el", **{"blend.weighting": weighting})
    ahead = corrector(name, mode="actionground_el", **{"blend.weighting": weighting})
    for k in range(20):
        scene = random_scene(r, rng)
        a = random_action(rng)
        if k % 3 == 2:  # prepared for a configuration the step does not get
            ahead.prepare(scene.q + 0.01)
        else:
            ahead.prepare(scene.q)
        _same_result(plain.step(a, scene), ahead.step(a, scene))


def test_prepared_terms_follow_a_live_reconfiguration():
    rng = np.random.default_rng(3)
    r = robot("piper")
    scene, a = random_scene(r, rng), random_action(rng)
    c = corrector("piper", mode="actionground_el", **{"blend.weighting": "inertia"})
    c.prepare(scene.q)
    c.configure(c.config.replace(**{"blend.weighting": "constant", "execution.ik_damping": 0.2}))
    fresh = corrector("piper", mode="actionground_el", **{"blend.weighting": "constant", "execution.ik_damping": 0.2})
    _same_result(fresh.step(a, scene), c.step(a, scene))
    assert c.step(a, scene).diagnostics.weights.tolist() == [1.0 / 7] * 7


def test_prepare_maps_joint_names_and_leaves_bad_states_to_step():
    rng = np.random.default_rng(5)
    r = robot("piper")
    scene, a = random_scene(r, rng), random_action(rng)
    names = list(r.arm_joint_names)[::-1]
    c = corrector("piper", mode="actionground_el")
    c.prepare(scene.q[::-1], joint_names=names)
    _same_result(corrector("piper", mode="actionground_el").step(a, scene), c.step(a, scene))
    c.prepare(np.full(r.n_arm, np.nan))  # no exception, nothing cached from it
    assert c.step(a, SceneState(q=np.full(r.n_arm, np.nan), object_position=scene.object_position,
                                target_position=scene.target_position)).status == StepStatus.REJECTED_STATE
    with pytest.raises(InputError, match="scene.q"):
        c.prepare(np.zeros(3))


@pytest.mark.parametrize("weighting", ["inertia", "lambda"])
def test_prepare_of_another_gripper_state_leaves_an_arm_only_step_unchanged(weighting):
    """prepare() must not write into the step's configuration: an arm-only scene.q keeps the
    gripper coordinates of the last step, whatever was prepared in between."""
    rng = np.random.default_rng(11)
    r = robot("piper")
    plain = corrector("piper", mode="actionground_el", **{"blend.weighting": weighting})
    ahead = corrector("piper", mode="actionground_el", **{"blend.weighting": weighting})
    for k in range(6):
        scene, a = random_scene(r, rng), random_action(rng)
        closed = np.concatenate([scene.q + 0.02, [0.0, 0.0]])  # arm + both fingers closed
        ahead.prepare(closed)
        _same_result(plain.step(a, scene), ahead.step(a, scene))


# ----------------------------------------------------------------------------- armature (issue 10, item 3)
@pytest.mark.parametrize("armature", ["none", "menagerie", "robosuite"])
def test_inertia_weights_follow_the_armature(armature):
    """Branch B's weights come from M with the robot's armature: one-hot on joint7 without it,
    spread with robosuite's 5.0/(i+1) (the paper's simulator), as benchmarks/branch_b_weights.py."""
    r = RobotModel.panda(armature=armature)
    c = ActionGroundCorrector(r, CorrectorConfig.from_dict({"dynamics.armature": armature}))
    rng = np.random.default_rng(11)
    scene = random_scene(r, rng)
    w = c.step(random_action(rng), scene).diagnostics.weights
    q = r.neutral_q()
    q[r.arm_q_index] = scene.q
    m = DynamicsOracle(RobotModel.panda(armature="none")).mass_matrix(q).diagonal() + r.model.armature
    np.testing.assert_allclose(w, softmax(1.0 / m[:7]), atol=1e-12)
    if armature == "none":
        assert w[6] > 0.99
    elif armature == "robosuite":
        assert w.max() < 0.35 and w.min() > 0.05


def test_armature_config_must_match_the_robot_model():
    with pytest.raises(ConfigError, match="dynamics.armature"):
        ActionGroundCorrector(RobotModel.piper(), CorrectorConfig.from_dict({"dynamics.armature": "robosuite"}))
    with pytest.raises(ConfigError, match="dynamics.armature"):
        CorrectorConfig.from_dict({"dynamics.armature": "lots"})
    # A URDF robot (no armature of its own) takes any config.
    r = RobotModel.from_urdf(piper_urdf(), ee_frame="tcp", gripper_joints=("joint7", "joint8"))
    ActionGroundCorrector(r, CorrectorConfig.from_dict({"execution.default_acceleration": 5.0}))


def test_build_from_params_applies_the_armature(tmp_path):
    from actionground_ros.core.params import build_from_params
    for name in ("piper", "panda"):
        for a in ("none", "menagerie", "robosuite"):
            r, cfg, _ = build_from_params({"robot": name, "dynamics.armature": a})
            assert r.armature_source == cfg.dynamics.armature == a
            ActionGroundCorrector(r, cfg)
    r, cfg, _ = build_from_params({"robot_description": piper_urdf(), "ee_frame": "tcp"})
    assert cfg.dynamics.armature == "menagerie" and r.armature_source == "urdf"
    r, _, _ = build_from_params({"robot_description": piper_urdf(), "ee_frame": "tcp", "dynamics.armature": "robosuite"})
    assert r.armature_source == "robosuite" and r.model.armature[0] == 5.0


# Found by an adversarial campaign on the core: the docstring promises InputError naming the
# field for a wrong type; these raised numpy's ValueError or a TypeError instead.
@pytest.mark.parametrize("action, scene_kw, field", [
    (["a"] * 7, {}, "action"),
    ([0.1] * 6 + [1.0], {"q": ["a"] * 6}, "scene.q"),
    ([0.1] * 6 + [1.0], {"table_height": None}, "scene.table_height"),
    ([0.1] * 6 + [1.0], {"table_height": "x"}, "scene.table_height"),
    ([0.1] * 6 + [1.0], {"qd": None, "time": None}, "scene.time"),
])
def test_a_wrong_type_is_an_input_error_naming_the_field(action, scene_kw, field):
    from actionground_ros.core import ActionGroundCorrector, CorrectorConfig, RobotModel, SceneState
    from actionground_ros.core.errors import InputError

    corr = ActionGroundCorrector(RobotModel.piper(), CorrectorConfig())
    base = dict(q=np.array([0.0, 1.3, -0.9, 0.0, 1.0, 0.0]), qd=np.zeros(6), effort=np.zeros(6),
                object_position=np.array([0.3, 0.08, 0.0175]), target_position=np.array([0.24, -0.12, 0.0]))
    with pytest.raises(InputError) as exc:
        corr.step(action, SceneState(**{**base, **scene_kw}))
    assert exc.value.field == field, exc.value


# ------------------------------------------------------------------ change flags (issue 20, item 5)
# The bits that say a stage changed the refined action (types.ACTION_CHANGES; spelled out so
# that these tests run, and fail, on the code before it).
_ACTION_BITS = (Change.GRIPPER_VETO | Change.GRASP_GUIDANCE | Change.LIFT_BIAS | Change.TRANSPORT_EMA
                | Change.PLACE_DECEL | Change.INERTIA_BLEND | Change.TEMPORAL_EMA | Change.GOAL_SMOOTHED
                | Change.PLACE_GUIDANCE)


def _action_flags(mask):
    return Change(int(mask) & int(_ACTION_BITS))


def test_action_changes_are_the_bits_that_change_the_action():
    from actionground_ros.core.types import ACTION_CHANGES, CHANGE_EPSILON

    assert ACTION_CHANGES == _ACTION_BITS and 0.0 < CHANGE_EPSILON <= 1e-12


@pytest.mark.parametrize("name", ["piper", "panda"])
@pytest.mark.parametrize("mode", ["baseline", "temporal", "actionground", "actionground_el", "actionground_adaptive"])
def test_a_change_flag_means_the_action_changed(name, mode):
    """An action-change flag is set only when its stage moved the refined action: a refined
    action equal to the raw one carries none. The old code flagged inertia_blend on every
    actionground_el step and the phase corrections whenever they were proposed, though on these
    robots the inertia weights let (almost) nothing of them through."""
    c = corrector(name, mode=mode)
    rng = np.random.default_rng(11)
    env = c.envelope
    unchanged = changed = 0
    for k in range(120):
        # Near the object half of the time, so every phase (and its correction) comes up.
        scene = random_scene(c.robot, rng, env=env)
        if k % 2:
            p = c.oracle.kinematics(np.r_[scene.q, np.zeros(c.robot.model.nq - c.robot.n_arm)])[0]
            scene.object_position = p + rng.uniform(-0.03, 0.03, 3) * (1, 1, 0) - (0, 0, 0.01 * (k % 4))
        scene.time = 0.05 * k
        res = c.step(random_action(rng) * rng.choice([0.0, 0.3, 1.0]), scene)
        d = res.diagnostics
        moved = float(np.abs(res.action - d.raw_action).max())
        flags = _action_flags(d.changes)
        if moved <= 1e-12:
            unchanged += 1
            assert not flags, (k, d.phase, flags)
        elif flags:
            changed += 1
    assert unchanged > 0
    if mode in ("temporal", "actionground", "actionground_adaptive") or (mode, name) == ("actionground_el", "panda"):
        assert changed > 0  # the flags still say what did change (the Piper's el weights pass ~nothing)


def test_phase_corrections_are_flagged_only_with_what_reached_the_action():
    # actionground (no Branch B): the capped grasp guidance reaches the action and is flagged.
    rng = np.random.default_rng(12)
    c = corrector("piper", mode="actionground")
    scene = random_scene(c.robot, rng)
    p = c.oracle.kinematics(np.r_[scene.q, np.zeros(c.robot.model.nq - c.robot.n_arm)])[0]
    scene.object_position = p + np.array([0.02, 0.0, -0.05])
    a = np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0])
    d = c.step(a, scene).diagnostics
    assert d.phase == Phase.GRASP and _action_flags(d.changes) == Change.GRASP_GUIDANCE
    # actionground_el on the Piper: the inertia weights sit on joint6's channel (dyaw), which no
    # correction touches: nothing reaches the action and nothing is flagged.
    c = corrector("piper", mode="actionground_el")
    res = c.step(a, scene)
    assert res.diagnostics.phase == Phase.GRASP and res.diagnostics.weights[:3].max() < 1e-12
    np.testing.assert_allclose(res.action, a, rtol=0, atol=1e-12)
    assert not _action_flags(res.diagnostics.changes)
    # Transport: the lift bias on the first step, the EMA from the second (it starts at the first input).
    c = corrector("piper", mode="actionground")
    scene.object_position = p + np.array([0.0, 0.0, 0.2])  # lifted (table + 1 cm), target far
    scene.target_position = p + np.array([0.3, 0.3, -0.3])
    flags = [_action_flags(c.step(a * (1 + k), scene).diagnostics.changes) for k in range(2)]
    assert flags == [Change.LIFT_BIAS, Change.LIFT_BIAS | Change.TRANSPORT_EMA]


def test_temporal_ema_is_not_flagged_on_its_first_step():
    c = corrector("piper", mode="temporal")
    rng = np.random.default_rng(13)
    scene = random_scene(c.robot, rng)
    first = c.step(np.array([0.2, 0.1, 0.0, 0.0, 0.0, 0.0, 1.0]), scene)
    assert not _action_flags(first.diagnostics.changes)
    second = c.step(np.array([-0.2, 0.1, 0.0, 0.0, 0.0, 0.0, 1.0]), scene)
    assert _action_flags(second.diagnostics.changes) == Change.TEMPORAL_EMA


def test_actionground_el_flags_in_a_scene_episode():
    """The issue's measurement: in a clean actionground_el episode of the scene every step whose
    refined action equals the raw one carries no action-change flag."""
    from actionground_ros.core.params import build_from_params, load_params
    from actionground_ros.paths import config_path
    from actionground_ros.sim.harness import EpisodeSpec, Harness
    from actionground_ros.sim.policies import FailureModes

    r, base, _ = build_from_params(load_params(config_path("piper.yaml")))
    log = Harness(r, base).run(EpisodeSpec("actionground_el", 0, 0, FailureModes(), 300))
    same = np.abs(log.refined_action - log.raw_action).max(axis=1) <= 1e-12
    assert same.mean() > 0.9  # the weights pass (almost) nothing on this robot
    flags = np.array([int(_action_flags(m)) for m in log.changes])
    assert not flags[same].any()


@pytest.mark.parametrize("name", ["piper", "panda"])
def test_the_position_clamp_does_not_release_a_faster_end_effector_step(name):
    """Found in LIBERO (the OSC executing the clamped target): cutting one joint at its limit
    released the motion the other joints were cancelling, and the tool point moved up to 1.56x
    (there) and 5-6x (random steps near a limit, by forward kinematics) faster than the speed
    clamp. The clamped step's end-effector motion, by the step's Jacobian, keeps the limit."""
    r = robot(name)
    c = corrector(name, mode="baseline", **{"workspace.enabled": False})
    oracle = DynamicsOracle(r)
    env = c.envelope
    ex, act = c.config.execution, c.config.action
    rng = np.random.default_rng(0)
    clamped = 0
    for _ in range(600):
        q = rng.uniform(env.lower, env.upper)
        j = rng.integers(r.n_arm)
        q[j] = env.upper[j] - rng.uniform(0, 0.02) if rng.random() < 0.5 else env.lower[j] + rng.uniform(0, 0.02)
        res = c.step(np.concatenate([rng.uniform(-1, 1, 6), [-1.0]]),
                     SceneState(q=q, qd=np.zeros(r.n_arm), object_position=None, target_position=None,
                                table_height=-10.0, time=0.0))
        if res.status != StepStatus.OK or not res.diagnostics.changes & Change.POSITION_LIMIT:
            continue
        clamped += 1
        qf = r.neutral_q()
        qf[r.arm_q_index] = q
        v = oracle.jacobian(qf)[:, r.arm_q_index] @ (res.joint_target - q)
        assert np.linalg.norm(v[:3]) <= ex.max_linear_speed * act.policy_period * (1 + 1e-9)
        assert np.linalg.norm(v[3:]) <= ex.max_angular_speed * act.policy_period * (1 + 1e-9)
    assert clamped > 100


def test_gripper_command_of_inverts_the_gripper_mapping():
    """corrector.gripper_command_of(opening) is the policy value whose gripper target is that
    opening (clamped into the range): what actionground_node keeps a pose target's gripper at
    after a reset."""
    from actionground_ros.core import ActionGroundCorrector, CorrectorConfig, RobotModel
    r = RobotModel.builtin("piper")
    c = ActionGroundCorrector(r, CorrectorConfig.from_dict({"action.gripper_open": 1.0, "action.gripper_closed": 0.0}))
    lo, hi = sorted(r.gripper_range)
    for opening in np.linspace(lo, hi, 7):
        g = c.gripper_command_of(opening)
        assert c._gripper_target(g) == pytest.approx(opening, abs=1e-12)
    assert c.gripper_command_of(hi + 1.0) == c.gripper_command_of(hi)
    assert c.gripper_command_of(lo - 1.0) == c.gripper_command_of(lo)


# --- execution.orientation_reference -------------------------------------------------------
#: The MuJoCo scene's start poses (gripper pointing down), away from limits and singularities.
START_Q = {"piper": [0.0, 1.0586, -0.8377, 0.0, 0.9136, 0.0],
           "panda": [0.0, -0.1848, 0.0, -2.4967, 0.0, 2.3119, 0.7854]}


def _tool_rotation(name, q):
    r = robot(name)
    q_full = r.neutral_q()
    q_full[r.arm_q_index] = q
    return DynamicsOracle(r).kinematics(q_full)[1].copy()


def _unsynchronised_loop(c, name, steps, rot_z=0.0, q=None):
    """A zero-rotation (or constant yaw-rate) policy circling in XY on an arm whose joints each
    cover their own share of every step (0.3 .. 0.8: a streamer's per-joint profiles, lag),
    so the measured pose between steps is off the commanded path."""
    r = robot(name)
    q = np.array(START_Q[name] if q is None else q, dtype=float)
    track = np.linspace(0.3, 0.8, r.n_arm)
    for k in range(steps):
        th = 2 * np.pi * k / 40
        a = np.array([0.3 * np.cos(th), 0.3 * np.sin(th), 0.0, 0.0, 0.0, rot_z, -1.0])
        res = c.step(a, SceneState(q=q.copy(), object_position=None, target_position=None))
        assert res.status == StepStatus.OK
        q = q + track * (res.joint_target - q)
    return q


@pytest.mark.parametrize("name,drift_floor", [("piper", 0.1), ("panda", 0.03)])
def test_goal_orientation_reference_keeps_the_orientation_a_policy_does_not_change(name, drift_floor):
    drift = {}
    for ref in ("measured", "goal"):
        c = corrector(name, mode="baseline", execution={"orientation_reference": ref})
        q = _unsynchronised_loop(c, name, 120)
        r0, r1 = _tool_rotation(name, START_Q[name]), _tool_rotation(name, q)
        drift[ref] = float(np.linalg.norm(pin.log3(r0.T @ r1)))
        assert c._execution.reanchored == 0
    # Relative to the measured orientation every step's tracking error is accepted as the new
    # orientation and they add up; relative to the held goal only the last step's is left.
    assert drift["measured"] > drift_floor
    assert drift["goal"] < 0.025 and drift["goal"] < 0.35 * drift["measured"], drift


def test_goal_orientation_reference_composes_the_policys_rotation_on_the_goal():
    name = "piper"
    c = corrector(name, mode="baseline", execution={"orientation_reference": "goal"})
    rot_z, steps = 0.05, 30  # 0.025 rad of yaw per step (rotation_scale 0.5)
    q = _unsynchronised_loop(c, name, steps, rot_z=rot_z)
    expected = pin.exp3(np.array([0.0, 0.0, rot_z * 0.5 * steps])) @ _tool_rotation(name, START_Q[name])
    # The goal after the last step is the start turned by every commanded rotation, exactly
    # (the clamps did not act); the arm, whose slowest joint covers 0.3 of a step, lags it by
    # about (1 / 0.3 - 1) steps' rotation, and no more.
    assert np.allclose(c._execution.rotation_goal, expected, atol=1e-9)
    assert np.linalg.norm(pin.log3(expected.T @ _tool_rotation(name, q))) < 3 * rot_z * 0.5


def test_goal_orientation_reference_reanchors_where_the_wrist_is_held_off_its_goal():
    name = "piper"
    r = robot(name)
    c = corrector(name, mode="baseline", execution={"orientation_reference": "goal", "orientation_reanchor": 0.2})
    q0 = np.array(START_Q[name])
    still = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0])
    c.step(still, SceneState(q=q0.copy(), object_position=None, target_position=None))
    goal = c._execution.rotation_goal.copy()
    wrist = r.n_arm - 1  # the last joint rolls the tool about its axis
    for offset, corrected in ((0.1, True), (0.3, False)):
        q = q0.copy()
        q[wrist] += offset  # pushed off its goal (contact), within and beyond orientation_reanchor
        c._execution.rotation_goal = goal.copy()
        before = c._execution.reanchored
        res = c.step(still, SceneState(q=q, object_position=None, target_position=None))
        turned = np.linalg.norm(pin.log3(_tool_rotation(name, res.joint_target).T @ _tool_rotation(name, q)))
        if corrected:  # back toward the goal
            assert np.linalg.norm(pin.log3(goal.T @ _tool_rotation(name, res.joint_target))) < 0.02
            assert c._execution.reanchored == before
        else:  # a wrist held 0.3 rad off is not fought: the goal is where it is now
            assert turned < 1e-3
            assert c._execution.reanchored == before + 1
            assert np.allclose(c._execution.rotation_goal, _tool_rotation(name, q), atol=1e-3)


def test_goal_orientation_reference_leaves_absolute_interfaces_alone():
    """An absolute pose names its orientation: the option changes nothing (bit for bit)."""
    name = "piper"
    out = {}
    for ref in ("measured", "goal"):
        rng = np.random.default_rng(3)
        c = corrector(name, mode="baseline", action={"interface": "ee_absolute"},
                      execution={"orientation_reference": ref})
        q = np.array(START_Q[name])
        p0 = DynamicsOracle(robot(name)).kinematics(np.concatenate([q, np.zeros(2)]))[0].copy()
        targets = []
        for k in range(20):
            a = np.concatenate([p0 + rng.uniform(-0.03, 0.03, 3), rng.uniform(-0.2, 0.2, 3) + [np.pi, 0, 0], [-1.0]])
            res = c.step(a, SceneState(q=q.copy(), object_position=None, target_position=None))
            targets.append(res.joint_target)
            q = q + 0.5 * (res.joint_target - q)
        out[ref] = np.array(targets)
        assert c._execution.rotation_goal is None
    assert np.array_equal(out["measured"], out["goal"])
