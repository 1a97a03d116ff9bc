"""The noise-adaptive goal smoother (core.smoothing) and the actionground_adaptive mode."""

import numpy as np
import pytest

from actionground_ros.core import ActionGroundCorrector, CorrectorConfig, RobotModel, SceneState
from actionground_ros.core.smoothing import AdaptiveGoalSmoother
from actionground_ros.core.types import Change, Phase


def closed_loop(smoother, sigma, steps=400, seed=0, gain=0.6, goal=(0.3, -0.2, 0.1)):
    """A point 'arm' that executes every delta action exactly, driven by a P-controller policy
    with white XY noise; returns the executed positions (action units)."""
    rng = np.random.default_rng(seed)
    p = np.zeros(3)
    out = []
    for _ in range(steps):
        a = np.zeros(7)
        a[:3] = gain * (np.asarray(goal) - p)
        a[:2] += sigma * rng.standard_normal(2)
        if smoother is not None:
            a = smoother.filter(a, p)
        p = p + a[:3]
        out.append(p.copy())
    return np.asarray(out)


def jerk(p):
    return float(np.linalg.norm(np.diff(p, n=3, axis=0), axis=1).mean())


def test_clean_actions_pass_unchanged():
    s = AdaptiveGoalSmoother()
    p = np.zeros(3)
    for k in range(50):
        a = np.array([0.1 * np.sin(0.1 * k), 0.05, -0.02, 0.1, 0.2, 0.3, 1.0])
        out = s.filter(a, p)
        # A smooth intent has tiny second differences: gain ~1, the action passes.
        np.testing.assert_allclose(out, a, atol=2e-3)
        p = p + out[:3]


def test_rotation_and_gripper_are_untouched():
    s = AdaptiveGoalSmoother()
    rng = np.random.default_rng(1)
    for _ in range(30):
        a = rng.uniform(-1, 1, 7)
        out = s.filter(a, np.zeros(3))
        assert out[3:].tolist() == a[3:].tolist()


# The local-level filter holds a stationary goal tighter than the default trend filter, whose
# slope estimate wanders a little (the price of not lagging a moving goal, test below).
@pytest.mark.parametrize("sigma", [0.2, 0.4])
@pytest.mark.parametrize("slope_noise, hold", [(0.0, 0.5), (0.0002, 0.65)])
def test_noise_jerk_falls_and_goal_is_still_reached(sigma, slope_noise, hold):
    raw = closed_loop(None, sigma)
    smooth = closed_loop(AdaptiveGoalSmoother(slope_noise=slope_noise), sigma)
    clean = closed_loop(None, 0.0)
    # Noise-driven jerk at least 5x smaller than unfiltered.
    assert jerk(smooth) < 0.2 * jerk(raw)
    # The stationary goal is held more precisely, not less (closed loop, no overshoot bias).
    err_raw = np.linalg.norm(raw[200:, :2] - clean[-1, :2], axis=1).mean()
    err_smooth = np.linalg.norm(smooth[200:, :2] - clean[-1, :2], axis=1).mean()
    assert err_smooth < hold * err_raw


def test_noise_estimate_follows_the_noise():
    for sigma in (0.1, 0.4):
        s = AdaptiveGoalSmoother(window=200)
        closed_loop(s, sigma, steps=300, seed=3)
        # XY: the estimated sigma within 25 % of the injected one; Z has none.
        est = np.sqrt(s.noise_variance())
        assert est[:2] == pytest.approx([sigma, sigma], rel=0.25)
        assert est[2] < 0.02


def test_reset_forgets_the_episode():
    s = AdaptiveGoalSmoother()
    closed_loop(s, 0.4, steps=50)
    s.reset()
    a = np.array([0.5, -0.5, 0.2, 0, 0, 0, -1.0])
    assert s.filter(a, np.ones(3)).tolist() == a.tolist()  # first step after reset: passthrough


@pytest.mark.parametrize("bad", [dict(process_noise=0.0), dict(window=3), dict(stages=3), dict(min_noise=-1.0)])
def test_bad_parameters_are_named(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        AdaptiveGoalSmoother(**bad)


def test_config_rejects_bad_smoothing_parameter_by_name():
    from actionground_ros.core.errors import ConfigError
    with pytest.raises(ConfigError, match="smoothing.process_noise"):
        CorrectorConfig.from_dict({"smoothing.process_noise": -1.0})


def _scene(robot, q, t):
    return SceneState(q=q, qd=np.zeros(robot.n_arm), effort=None, object_position=[0.3, 0.1, 0.02],
                      target_position=[0.25, -0.1, 0.0], table_height=0.0, time=t)


def test_adaptive_mode_smooths_and_reports_it():
    robot = RobotModel.piper()
    q = np.zeros(robot.n_arm)
    rng = np.random.default_rng(0)
    c_ad = ActionGroundCorrector(robot, CorrectorConfig(mode="actionground_adaptive"))
    c_el = ActionGroundCorrector(robot, CorrectorConfig(mode="actionground_el"))
    c_ad.reset(), c_el.reset()
    out_ad, out_el = [], []
    for k in range(100):
        a = np.zeros(7)
        a[:2] = 0.4 * rng.standard_normal(2)
        r_ad, r_el = c_ad.step(a, _scene(robot, q, 0.05 * k)), c_el.step(a, _scene(robot, q, 0.05 * k))
        assert np.all(np.isfinite(r_ad.action))
        assert r_ad.diagnostics.raw_action.tolist() == a.tolist()  # diagnostics keep the policy's action
        if k > 5:
            assert Change.GOAL_SMOOTHED & r_ad.diagnostics.changes
            out_ad.append(r_ad.action[:2]), out_el.append(r_el.action[:2])
    # Same state every step (q fixed): pure white noise around a stay. What reaches the jerk (the
    # action's second difference) is cut to under a fifth; the slope estimate's slow wander stays.
    rough = lambda x: float(np.abs(np.diff(np.asarray(x), n=2, axis=0)).mean())  # noqa: E731
    assert rough(out_ad) < 0.2 * rough(out_el)


def test_smoothing_switch_works_with_any_mode_and_is_off_by_default():
    # The flag says the smoother changed the action (issue 20, item 5), so it takes noisy
    # actions to see it: the first steps after a reset pass unchanged and unflagged.
    robot = RobotModel.piper()
    q = np.zeros(robot.n_arm)
    rng = np.random.default_rng(2)
    actions = [np.r_[0.3 + 0.3 * rng.standard_normal(2), 0.1, 0, 0, 0, -1.0] for _ in range(20)]
    for mode in ("baseline", "temporal", "actionground"):
        for enabled in (False, True):
            c = ActionGroundCorrector(robot, CorrectorConfig(mode=mode).replace(**{"smoothing.enabled": enabled}))
            c.reset()
            flags = [bool(Change.GOAL_SMOOTHED & c.step(a, _scene(robot, q, 0.05 * k)).diagnostics.changes)
                     for k, a in enumerate(actions)]
            assert not flags[0]  # the first step passes
            assert any(flags) == enabled, (mode, enabled)


# ------------------------------------------------------------------ place guidance, in the scene
def _run(mode, failures, layout=0, seed=0):
    from actionground_ros.core.params import build_from_params, load_params
    from actionground_ros.paths import config_path
    from actionground_ros.sim.harness import EpisodeSpec, Harness
    from actionground_ros.sim.policies import FailureModes

    robot, base, _ = build_from_params(load_params(config_path("piper.yaml")))
    return Harness(robot, base).run(EpisodeSpec(mode, layout, seed, FailureModes.parse(failures), 300))


def test_adaptive_mode_corrects_a_placement_bias():
    bias = "placement_bias=0.065:0,coarse_place=0.08"
    base = _run("baseline", bias)
    ad = _run("actionground_adaptive", bias)
    assert not base.success and base.metrics["placement_error"] > 0.06
    assert ad.success and ad.metrics["placement_error"] < 0.5 * base.metrics["placement_error"]


def test_clean_expert_unchanged_in_outcome_by_the_adaptive_mode():
    base = _run("baseline", "none", layout=3)
    ad = _run("actionground_adaptive", "none", layout=3)
    assert base.success and ad.success
    assert abs(ad.metrics["placement_error"] - base.metrics["placement_error"]) < 0.01
    assert abs(ad.steps - base.steps) <= 0.2 * base.steps


def test_coarse_place_only_relaxes_the_stages_at_the_plate():
    from actionground_ros.sim.policies import FailureModes, ScriptedExpert

    target, obj = np.array([0.3, -0.1, 0.0]), np.array([0.3, 0.1, 0.02])
    for coarse, advances in ((0.0, False), (0.05, True)):
        e = ScriptedExpert(0.05, FailureModes(coarse_place=coarse))
        e.stage = 5  # lowering onto the plate; its waypoint is target + place_height
        tcp = target + np.array([0.03, 0.0, e.place_height])  # 3 cm beside, at the right height
        e.act(tcp, obj, target)
        assert (e.stage == 6) == advances
        e2 = ScriptedExpert(0.05, FailureModes(coarse_place=coarse))
        e2.stage = 0  # above the object: always the strict 1 cm
        e2.act(obj + np.array([0.03, 0.0, e2.approach_height]), obj, target)
        assert e2.stage == 0


def velocity_loop(smoother, sigma, steps=200, seed=0, speed=0.5, tracking=0.7):
    """A policy that commands a steady velocity (``speed`` units per step along x, as a VLA
    trained on teleoperation does) to an executor that follows only ``tracking`` of each
    step (LIBERO's OSC does not reach a step's goal within the step); returns the commands."""
    rng = np.random.default_rng(seed)
    p = np.zeros(3)
    out = []
    for _ in range(steps):
        a = np.zeros(7)
        a[0] = speed
        a[:2] += sigma * rng.standard_normal(2)
        c = smoother.filter(a, p) if smoother is not None else a
        p = p + tracking * c[:3]
        out.append(c[:3].copy())
    return np.asarray(out)


def test_a_steadily_moving_goal_is_not_slowed_down():
    # The defect the slope state fixes: a local-level filter (slope_noise 0) lags a moving goal,
    # the command g_hat - p shrinks, the arm slows and the goal with it (closed loop).
    level = velocity_loop(AdaptiveGoalSmoother(process_noise=0.01, slope_noise=0.0), 0.4)[50:]
    trend = velocity_loop(AdaptiveGoalSmoother(), 0.4)[50:]
    raw = velocity_loop(None, 0.4)[50:]
    assert level[:, 0].mean() < 0.3 * 0.5
    assert trend[:, 0].mean() > 0.8 * 0.5
    # ... and the noise across the motion (y) is still cut to less than a fifth.
    assert trend[:, 1].std() < 0.2 * raw[:, 1].std()
    # The slope shrunk by its significance keeps the speed where the goal moves (w ~ 1).
    shrunk = velocity_loop(AdaptiveGoalSmoother(slope_significance=9.0), 0.4)[50:]
    assert shrunk[:, 0].mean() > 0.8 * 0.5 and shrunk[:, 1].std() < 0.2 * raw[:, 1].std()


@pytest.mark.parametrize("sigma", [0.2, 0.4])
@pytest.mark.parametrize("seed", [0, 1])
def test_a_stationary_goal_is_held_as_by_the_local_level_filter(sigma, seed):
    # With smoothing.slope_significance (issues 18, 19) the velocity state does not cost
    # smoothing where the goal stays put: its slope is shrunk by its significance, so the trend
    # filter's jerk on a stationary goal is within 1.25 of the local-level filter's; off (the
    # default) it is 3-4.3x (the wandering slope estimate).
    shrunk = jerk(closed_loop(AdaptiveGoalSmoother(slope_significance=9.0), sigma, seed=seed))
    trend = jerk(closed_loop(AdaptiveGoalSmoother(), sigma, seed=seed))
    level = jerk(closed_loop(AdaptiveGoalSmoother(slope_noise=0.0), sigma, seed=seed))
    assert shrunk < 1.25 * level < trend


def test_clean_steady_velocity_passes_unchanged():
    out = velocity_loop(AdaptiveGoalSmoother(), 0.0, steps=60)
    np.testing.assert_allclose(out[:, 0], 0.5, atol=1e-9)


def test_zero_slope_noise_is_the_local_level_filter_bit_for_bit():
    """slope_noise 0 reproduces a plain two-stage local-level Kalman filter written out here."""
    rng = np.random.default_rng(3)
    s = AdaptiveGoalSmoother(process_noise=0.01, slope_noise=0.0)
    x = y = None
    p_var = np.zeros(3)
    pos = np.zeros(3)
    for k in range(120):
        a = np.r_[0.3 * rng.standard_normal(3), np.zeros(4)]
        out = s.filter(a, pos)
        goal = pos + a[:3]
        if x is None:
            x, y = goal.copy(), goal.copy()
            expected = a[:3]
        else:
            r = s.noise_variance()
            p = p_var + 0.01
            k_gain = p / (p + r)
            p_var = (1.0 - k_gain) * p
            x = x + k_gain * (goal - x)
            y = y + k_gain * (x - y)
            expected = np.clip(y - pos, -max(1.0, np.max(np.abs(a[:3]))), max(1.0, np.max(np.abs(a[:3]))))
        np.testing.assert_array_equal(out[:3], expected)
        pos = pos + 0.5 * out[:3]


def test_bad_slope_noise_is_named():
    with pytest.raises(ValueError, match="slope_noise"):
        AdaptiveGoalSmoother(slope_noise=-1e-3)
    from actionground_ros.core.config import ConfigError
    with pytest.raises(ConfigError, match="smoothing.slope_noise"):
        CorrectorConfig.from_dict({"smoothing.slope_noise": float("nan")})


# ------------------------------------------------------------------ place guidance needs a held object
def _piper_params():
    from actionground_ros.core.params import build_from_params, load_params
    from actionground_ros.paths import config_path

    robot, base, _ = build_from_params(load_params(config_path("piper.yaml")))
    return robot, base


def _place_setup(lift_reference):
    """The adaptive corrector (piper.yaml) with the end effector 3 cm beside the target."""
    robot, base = _piper_params()
    c = ActionGroundCorrector(robot, base.replace(mode="actionground_adaptive",
                                                  **{"phase.lift_reference": lift_reference}))
    c.reset()
    q = np.zeros(robot.n_arm)
    q[1], q[2] = 0.8, -0.8
    p_eef = c.oracle.kinematics(np.r_[q, np.zeros(robot.model.nq - robot.n_arm)])[0]
    target = np.array([p_eef[0] + 0.03, p_eef[1], 0.0])
    offset = np.asarray(base.correction.grasp_waypoint_offset)
    return c, q, p_eef, target, offset


def _place_step(c, q, obj, target, g, k):
    a = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, g])
    return c.step(a, SceneState(q=q, qd=np.zeros(len(q)), effort=np.zeros(len(q)), object_position=obj,
                                target_position=target, table_height=0.0, time=0.05 * k))


@pytest.mark.parametrize("lift_reference", ["grasp", "table"])
def test_place_guidance_leaves_an_object_that_is_not_held_alone(lift_reference):
    """Issue 20, item 4: the hand after a release (gripper open), the object resting 3 cm from the
    target: phase place, but nothing is held, so nothing is guided. The old code pulled the
    stopped policy's action 0.16 units sideways and flagged place_guidance every step."""
    c, q, p_eef, target, _ = _place_setup(lift_reference)
    resting = target + np.array([0.0, 0.03, 0.0175])
    for k in range(5):
        res = _place_step(c, q, resting, target, -1.0, k)  # gripper open
        d = res.diagnostics
        assert d.phase == Phase.PLACE
        assert not d.changes & Change.PLACE_GUIDANCE
        np.testing.assert_array_equal(res.action[:2], [0.0, 0.0])
    # Commanded closed, but the object is not in the hand (closed on nothing beside it): not held.
    c.reset()
    for k in range(5):
        res = _place_step(c, q, resting, target, 1.0, k)
        assert not res.diagnostics.changes & Change.PLACE_GUIDANCE
        np.testing.assert_array_equal(res.action[:2], [0.0, 0.0])


def test_place_guidance_acts_while_the_object_is_held():
    # lift_reference 'table': commanded closed with the object at the hand.
    c, q, p_eef, target, offset = _place_setup("table")
    in_hand = p_eef - offset
    for k in range(3):
        res = _place_step(c, q, in_hand, target, 1.0, k)
        assert res.diagnostics.phase == Phase.PLACE
        assert res.diagnostics.changes & Change.PLACE_GUIDANCE
        assert res.action[0] > 0.1  # pulled toward the target (+x), at most place_guidance_step
    # lift_reference 'grasp': the detector's hold, closed on the object and lifted 2 cm.
    c, q, p_eef, target, offset = _place_setup("grasp")
    in_hand = p_eef - offset
    res = _place_step(c, q, in_hand - [0.0, 0.0, 0.02], target, 1.0, 0)  # closing on it, resting
    assert not res.diagnostics.changes & Change.PLACE_GUIDANCE
    res = _place_step(c, q, in_hand, target, 1.0, 1)  # lifted with the hand
    assert c.detector.carrying and res.diagnostics.phase == Phase.PLACE
    assert res.diagnostics.changes & Change.PLACE_GUIDANCE and res.action[0] > 0.1
    res = _place_step(c, q, in_hand, target, -1.0, 2)  # released: the command opens
    res = _place_step(c, q, in_hand, target, -1.0, 3)
    assert not c.detector.carrying and not res.diagnostics.changes & Change.PLACE_GUIDANCE


# ------------------------------------------------------------------ clean piecewise actions (issue 20, item 6)
_TASKS = [((0.3, 0.1, 0.0175), (0.25, -0.15, 0.0)), ((0.2, -0.1, 0.0175), (0.35, 0.12, 0.0)),
          ((0.4, 0.0, 0.0175), (0.2, 0.2, 0.0)), ((0.25, 0.2, 0.0175), (0.3, -0.2, 0.0))]


def scripted_loop(smoother, noise=0.0, steps=180, seed=0, track=1.0, gain=0.6):
    """The scene's stand-in policy (ScriptedExpert: a P-controller through 8 waypoints per
    pick-and-place, steps capped at 1 unit) doing pick-and-places back to back, on a point
    'arm' that executes ``track`` of every step; the smoother is not reset between them.
    Returns (raw position actions, filtered ones, positions [action units])."""
    from actionground_ros.sim.policies import FailureModes, ScriptedExpert

    scale = 0.05
    e = ScriptedExpert(scale, FailureModes(noise=noise), seed=seed, gain=gain)
    tcp = np.array([0.2, 0.0, 0.25])
    task = 0
    obj, tgt = (np.array(v) for v in _TASKS[0])
    raw, out, pos = [], [], []
    for _ in range(steps):
        if e.done and raw and np.abs(raw[-1]).max() < 1e-3:
            task += 1
            obj, tgt = (np.array(v) for v in _TASKS[task % len(_TASKS)])
            e.reset()
        a = e.act(tcp, obj, tgt)
        f = smoother.filter(a, tcp / scale) if smoother is not None else a
        raw.append(a[:3].copy()), out.append(f[:3].copy())
        tcp = tcp + track * scale * f[:3]
        if 2 <= e.stage <= 6:  # closed on the object until the release
            obj = tcp.copy()
        pos.append(tcp / scale)
    return np.asarray(raw), np.asarray(out), np.asarray(pos)


def waypoint_loop(smoother, steps=180, track=1.0, gain=0.4):
    """A P-controller ``a = clip(gain (w - p), -1, 1)`` toward 4 successive waypoints: a
    saturated constant, then geometrically decaying steps, then a jump to the next."""
    p = np.zeros(3)
    raw, out = [], []
    for w in ((1.0, 0.5, 0.2), (-0.5, 1.0, 0.0), (0.5, -0.5, 0.5), (0.0, 0.0, 0.0)):
        for _ in range(steps // 4):
            a = np.zeros(7)
            a[:3] = np.clip(gain * (np.asarray(w) - p), -1.0, 1.0)
            f = smoother.filter(a, p)
            raw.append(a[:3].copy()), out.append(f[:3].copy())
            p = p + track * f[:3]
    return np.asarray(raw), np.asarray(out)


def constant_loop(smoother, steps=120):
    """Constant steps that jump to another constant every 13 steps."""
    levels = [(0.1, 0.0, -0.2), (-0.3, 0.2, 0.0), (0.5, 0.5, 0.5), (0.0, -0.4, 0.1)]
    p = np.zeros(3)
    raw, out = [], []
    for k in range(steps):
        a = np.r_[levels[(k // 13) % 4], 0.0, 0.0, 0.0, 1.0]
        f = smoother.filter(a, p)
        raw.append(a[:3].copy()), out.append(f[:3].copy())
        p = p + f[:3]
    return np.asarray(raw), np.asarray(out)


@pytest.mark.parametrize("case", ["constant", "waypoints", "waypoints_gain0.6", "waypoints_track0.7",
                                  "scripted", "scripted_track0.7", "scripted_track0.5", "scripted_gain0.3"])
def test_clean_piecewise_actions_pass_unchanged(case):
    """Issue 20, item 6: a P-controller's steps (saturated, then decaying geometrically, then a
    jump to the next waypoint) are structure, not noise. The old noise estimate (the median of
    |second differences|, about a third of a decaying step) smoothed them: up to 0.85 units on
    the scripted expert, which in closed loop made its next steps irregular too."""
    s = AdaptiveGoalSmoother()
    kind, _, opt = case.partition("_")
    kw = {"track": float(opt[5:])} if opt.startswith("track") else {"gain": float(opt[4:])} if opt else {}
    if kind == "constant":
        raw, out = constant_loop(s)
    elif kind == "waypoints":
        raw, out = waypoint_loop(s, **kw)
    else:
        raw, out, _ = scripted_loop(s, **kw)
    assert np.abs(out - raw).max() <= 1e-9


@pytest.mark.parametrize("sigma", [0.2, 0.4])
def test_noise_on_a_scripted_trajectory_is_still_smoothed(sigma):
    # The same trajectories with white XY noise: the jerk of the executed path is cut as before
    # the structure bound (measured, 8 seeds: sigma 0.2 0.169 -> 0.171 of unfiltered, 0.4 0.093 -> 0.103).
    ratios = [jerk(scripted_loop(AdaptiveGoalSmoother(), sigma, seed=k)[2]) / jerk(scripted_loop(None, sigma, seed=k)[2])
              for k in range(4)]
    assert np.mean(ratios) < 0.2


def test_white_noise_keeps_the_median_estimate():
    """The structure bound sits ~3x above the white-noise sigma: on white noise the estimate is
    the median one (recomputed here) nearly every step."""
    s = AdaptiveGoalSmoother()
    rng = np.random.default_rng(5)
    acts, same = [], []
    p = np.zeros(3)
    for k in range(400):
        a = np.r_[0.3 * rng.standard_normal(3), 0.0, 0.0, 0.0, 1.0]
        out = s.filter(a, p)
        p = p + 0.7 * out[:3]
        acts.append(a[:3])
        if k >= 20:
            d2 = np.abs(np.diff(np.asarray(acts[-20:]), n=2, axis=0))
            median = (np.median(d2, axis=0) / 0.6744897501960817) ** 2 / 6.0
            same.append(np.allclose(s.noise_variance(), median, rtol=1e-12, atol=0.0))
    assert np.mean(same) > 0.95
