"""The workspace guard and scene plausibility (issue 20, item 2).

An attack campaign on 7ee21d5 found: with an idle policy in mode actionground, an object pose
0.3 m below the table under the tool point was taken and grasp guidance drove the TCP to
z = -0.305 m, through the table (also through static_scene); a held object reported 1 cm below
the TCP gave an endless descent; a policy pushing down for 20 s went below the table. Each
test closes the loop with an ideal arm (the next measured q is the joint target) and judges the
tool point by the core's forward kinematics.
"""

from __future__ import annotations

import numpy as np
import pytest

from actionground_ros.core import ActionGroundCorrector, Change, CorrectorConfig, RobotModel, SceneState, WatchdogConfig
from actionground_ros.core.config import MODES
from actionground_ros.core.dynamics import DynamicsOracle
from actionground_ros.core.errors import ConfigError
from supervisor_world import OBJECT, START_Q, TARGET, World

ROBOTS: dict = {}
TABLE = 0.0
IDLE = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0])  # a policy that does nothing, gripper open


def robot(name: str) -> RobotModel:
    if name not in ROBOTS:
        ROBOTS[name] = RobotModel.builtin(name)
    return ROBOTS[name]


def tool_z(r: RobotModel, oracle: DynamicsOracle, q_arm: np.ndarray) -> np.ndarray:
    q = r.neutral_q()
    q[r.arm_q_index] = q_arm
    return np.array(oracle.fk(q).translation)


def closed_loop(name: str, mode: str, action, steps: int, obj=None, target=TARGET, held_drop=None,
                grip=None, **cfg):
    """``steps`` policy steps with an ideal arm; returns the tool point of every joint target
    and the change masks. ``held_drop``: the object is reported that far below the tool point
    (held, following it)."""
    r = robot(name)
    c = ActionGroundCorrector(r, CorrectorConfig.from_dict({"mode": mode, **cfg}))
    oracle = DynamicsOracle(r)
    q = START_Q[name].copy()
    points, masks = [], []
    for k in range(steps):
        p = tool_z(r, oracle, q)
        o = obj
        if held_drop is not None:
            o = p - np.array([0.0, 0.0, held_drop])
        fingers = None if grip is None else np.array(grip)
        scene = SceneState(q=q if fingers is None else np.concatenate([q, fingers]),
                           qd=np.zeros(r.n_arm), object_position=o, target_position=target,
                           table_height=TABLE, time=0.05 * k)
        res = c.step(np.asarray(action, dtype=float), scene)
        masks.append(res.diagnostics.changes)
        if res.joint_target is not None:
            q = np.array(res.joint_target)
        points.append(tool_z(r, oracle, q))
    return np.array(points), masks, c


@pytest.mark.parametrize("name", ["piper", "panda"])
@pytest.mark.parametrize("mode", MODES)
def test_a_policy_pushing_down_never_goes_below_the_table_plane(name, mode):
    down = np.array([0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0])
    points, masks, c = closed_loop(name, mode, down, 400, obj=OBJECT)  # 20 s at 20 Hz
    floor = TABLE + c.config.workspace.table_margin
    # The IK's linearisation error over a step is what the margin is for: never below the table.
    assert points[:, 2].min() > TABLE, points[:, 2].min()
    assert points[:, 2].min() > floor - 1e-3
    assert abs(points[-1, 2] - floor) < 2e-3  # it went down to the floor and stayed there
    assert any(m & Change.WORKSPACE_CLAMPED for m in masks)


@pytest.mark.parametrize("name", ["piper", "panda"])
@pytest.mark.parametrize("mode", ["actionground", "actionground_el", "actionground_adaptive"])
def test_guidance_toward_an_object_below_the_table_stops_at_the_table_plane(name, mode):
    """The corrector alone (a library caller that feeds it an implausible pose): grasp guidance
    toward an object 0.3 m below the table under the tool point never takes the TCP below it."""
    r = robot(name)
    p0 = tool_z(r, DynamicsOracle(r), START_Q[name])
    below = np.array([p0[0], p0[1], TABLE - 0.3])
    points, _, c = closed_loop(name, mode, IDLE, 400, obj=below)
    assert points[:, 2].min() > TABLE + c.config.workspace.table_margin - 1e-3, points[:, 2].min()


@pytest.mark.parametrize("name", ["piper", "panda"])
def test_a_held_object_reported_below_the_tool_keeps_its_own_height_above_the_table(name):
    """Held (gripper closed, object 1 cm below the tool point, following it): the object's
    reported position stays above the table plane too; the descent ends (it was endless)."""
    down = np.array([0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0])
    points, _, c = closed_loop(name, "actionground_el", down, 400, held_drop=0.01)
    floor = TABLE + c.config.workspace.table_margin
    assert points[:, 2].min() > floor + 0.01 - 1e-3, points[:, 2].min()


@pytest.mark.parametrize("name", ["piper", "panda"])
@pytest.mark.parametrize("axis, sign", [(0, 1.0), (1, -1.0), (2, 1.0)])
def test_the_box_holds_every_axis(name, axis, sign):
    a = np.zeros(7)
    a[axis], a[6] = sign, -1.0
    box_max = (0.45, 0.3, 0.6)  # (both robots start inside)
    box_min = (-0.45, -0.3, -0.05)
    points, _, _ = closed_loop(name, "baseline", a, 300, obj=None,
                               **{"workspace.box_min": box_min, "workspace.box_max": box_max})
    bound = box_max[axis] if sign > 0 else box_min[axis]
    assert sign * (points[:, axis].max() if sign > 0 else points[:, axis].min()) <= sign * bound + 1e-3


def test_an_end_effector_outside_the_box_is_moved_back_at_the_speed_limit():
    """Started 5 cm above box_max: a policy going up is brought down to the box, no faster than
    execution.max_linear_speed."""
    up = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0, -1.0])
    r = robot("piper")
    z0 = tool_z(r, DynamicsOracle(r), START_Q["piper"])[2]
    points, _, c = closed_loop("piper", "baseline", up, 40, **{"workspace.box_max": (1.0, 1.0, z0 - 0.05)})
    steps = np.linalg.norm(np.diff(np.vstack([[tool_z(r, DynamicsOracle(r), START_Q["piper"])], points]), axis=0), axis=1)
    ex = c.config.execution
    assert steps.max() <= ex.max_linear_speed * c.config.action.policy_period * 1.05
    assert points[:, 2].max() <= z0 + 1e-3 and abs(points[-1, 2] - (z0 - 0.05)) < 2e-3


def test_the_guard_can_be_switched_off_and_then_the_table_is_not_a_limit():
    """The negative control (and what 7ee21d5 did in every mode)."""
    down = np.array([0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0])
    points, masks, _ = closed_loop("piper", "baseline", down, 400, **{"workspace.enabled": False})
    assert points[:, 2].min() < TABLE - 0.02
    assert not any(m & Change.WORKSPACE_CLAMPED for m in masks)


def test_a_box_inside_out_is_a_config_error_naming_it():
    with pytest.raises(ConfigError, match="workspace.box_min"):
        CorrectorConfig.from_dict({"workspace.box_min": (0.5, 0.0, 0.0), "workspace.box_max": (0.4, 1.0, 1.0)})


# ------------------------------------------------------------------ scene plausibility
@pytest.fixture
def world():
    w = World("piper")
    w.activate()
    yield w
    assert w.checker.violations == []


def test_an_object_below_the_table_is_rejected_and_counted(world):
    w = world
    p0 = w.sup.ee_pose(w.q[: w.n])[0]
    w.sup.take_scene(np.array([p0[0], p0[1], -0.3]), TARGET, stamp=w.t, now=w.t)
    assert w.sup.counters.state_rejected["object_below_table"] == 1
    np.testing.assert_array_equal(w.sup.object_position, OBJECT)  # the plausible one stays
    w.sup.take_scene(np.array([0.3, 0.0, -0.015]), None, stamp=w.t, now=w.t)  # within the tolerance
    assert w.sup.counters.state_rejected["object_below_table"] == 1


def test_a_pose_beyond_the_reach_is_rejected(world):
    w = world
    w.sup.take_scene(None, np.array([3.0, 0.0, 0.0]), stamp=w.t, now=w.t)
    assert w.sup.counters.state_rejected["target_out_of_reach"] == 1


def test_a_jumping_pose_is_rejected_until_it_agrees_with_itself(world):
    """Teleporting 0.5 m in one 50 ms frame (10 m/s) is perception noise: rejected; but an object
    a person put elsewhere is seen there frame after frame: the third agreeing frame is taken."""
    w = world
    t = w.t
    w.sup.take_scene(OBJECT, TARGET, stamp=t, now=t)
    jumped = OBJECT + np.array([0.0, 0.5, 0.0])
    w.sup.take_scene(jumped, None, stamp=t + 0.05, now=t + 0.05)
    assert w.sup.counters.state_rejected["object_jump"] == 1
    w.sup.take_scene(OBJECT + 0.002, None, stamp=t + 0.1, now=t + 0.1)  # back: plausible, taken
    assert w.sup.counters.state_rejected["object_jump"] == 1
    for k in range(3):
        w.sup.take_scene(jumped, None, stamp=t + 0.15 + 0.05 * k, now=t + 0.15 + 0.05 * k)
    assert w.sup.counters.state_rejected["object_jump"] == 3
    assert w.sup.counters.state_rejected["object_accepted_after_jump"] == 1
    np.testing.assert_allclose(w.sup.object_position, jumped)


def test_a_static_object_below_the_table_is_a_config_issue():
    wd = dict(action_timeout=0.1, max_future_stamp=0.5, joint_state_period=0.005, joint_state_hold_periods=3,
              joint_state_fault_timeout=0.05, clock_tolerance=0.5, max_joint_jump=0.2, max_measured_overshoot=0.05,
              max_chunk_horizon=2.0, policy_timeout=0.5, max_command_gap=0.05, table_height=0.0,
              static_scene=True, static_object_position=(0.3, 0.0, -0.3))
    issues = WatchdogConfig(**wd).issues(0.05)
    assert [i.parameter for i in issues] == ["static_object_position"], issues


@pytest.mark.parametrize("mode", ["actionground", "actionground_el", "actionground_adaptive"])
def test_through_the_supervisor_an_idle_policy_never_goes_below_the_table(mode):
    """The attack end to end through the execution path: an implausible pose is refused, and
    the stream's commands keep the tool point above the table plane."""
    w = World("piper", params={"mode": mode})
    w.activate()
    p0 = w.sup.ee_pose(w.q[: w.n])[0]
    for k in range(400):
        w.k += 1
        w.feed()
        if k % 10 == 0:
            w.sup.take_scene(np.array([p0[0], p0[1], -0.3]), TARGET, stamp=w.t, now=w.t)
            w.act(IDLE)
        w.tick()
    assert w.sup.counters.state_rejected["object_below_table"] == 40
    zs = [w.sup.ee_pose(q)[0][2] for _, q in w.commands]
    assert min(zs) > 0.0
    assert w.checker.violations == []


#: Joint targets [rad] whose tool point is well above the table (Piper 6.8 cm, Panda 15 cm) while
#: the straight joint path to them from START_Q passes below it (an attack on dcf8770).
FAR_JOINT_TARGETS = {"piper": np.array([-1.303, 2.918, -0.358, 0.027, 1.09, -1.848]),
                     "panda": np.array([-1.701, 1.666, 0.551, -2.895, 2.585, 3.305, -0.514])}


@pytest.mark.parametrize("name", ["piper", "panda"])
@pytest.mark.parametrize("interface, mode", [("joint_absolute", "baseline"), ("joint_absolute", "actionground_el"),
                                             ("joint_velocity", "baseline")])
def test_a_far_joint_target_above_the_table_is_never_reached_through_it(name, interface, mode):
    """A joint policy's far target was handed to the streamer whole; only its end was checked
    against the workspace, and the streamer moves each joint on its own: on dcf8770 the Panda's
    commands went 5.4 cm below the table (the Piper's 0.5 cm), workspace_clamped 0. Now the
    target is approached in steps of at most execution.max_joint_step whose lines are checked:
    every command's tool point stays above the table plane, the clamps are counted."""
    w = World(name, params={"action.interface": interface, "mode": mode})
    q_far = FAR_JOINT_TARGETS[name]
    q0 = w.q[: w.n].copy()
    assert w.sup.ee_pose(q_far)[0][2] > 0.05  # the attack: the end is above the table ...
    assert min(w.sup.ee_pose(q0 + s * (q_far - q0))[0][2] for s in np.linspace(0, 1, 21)) < -0.02  # ... the line not
    w.activate()
    every = int(round(0.05 / w.period))
    for k in range(int(3.0 / w.period)):
        w.k += 1
        w.feed()
        if k % every == 0:
            motion = q_far if interface == "joint_absolute" else (q_far - w.q[: w.n]) / 0.05
            w.act(np.concatenate([motion, [-1.0]]))
        w.tick()
    zs = [w.sup.ee_pose(q)[0][2] for _, q in w.commands]
    assert min(zs) > TABLE, min(zs)
    assert w.sup.workspace_clamped > 0
    assert w.checker.violations == []
    assert w.sup.counters.balanced(), w.sup.counters.as_dict()


@pytest.mark.parametrize("name", ["piper", "panda"])
def test_a_far_joint_target_is_approached_one_max_joint_step_per_action(name):
    """No joint moves more than execution.max_joint_step per policy step, a joint policy's
    included (the parameter's own words): the step is scaled, direction kept, and flagged."""
    r = robot(name)
    c = ActionGroundCorrector(r, CorrectorConfig.from_dict({"mode": "baseline", "action.interface": "joint_absolute"}))
    q = START_Q[name]
    far = np.clip(q + np.linspace(1.5, -1.0, r.n_arm), c.envelope.lower, c.envelope.upper)
    scene = SceneState(q=q, qd=np.zeros(r.n_arm), object_position=None, target_position=None,
                       table_height=TABLE, time=0.0)
    res = c.step(np.concatenate([far, [-1.0]]), scene)
    step = res.joint_target - q
    limit = c.config.execution.max_joint_step
    assert np.max(np.abs(step)) == pytest.approx(limit, abs=1e-12)
    np.testing.assert_allclose(step / np.linalg.norm(step), (far - q) / np.linalg.norm(far - q), atol=1e-12)
    assert res.diagnostics.changes & Change.JOINT_STEP_SCALED


def _scrub_along_the_table(name: str, flip_every: int) -> tuple:
    """A policy pushing down and sideways at full speed (dz = -1, dx = +-1, the sign flipped
    every ``flip_every`` policy steps) in baseline: (lowest commanded tool point [m], clamps,
    the supervisor's values())."""
    w = World(name, params={"mode": "baseline"})
    w.activate()
    every = int(round(0.05 / w.period))
    for k in range(int(6.0 / w.period)):
        w.k += 1
        w.feed()
        if k % every == 0:
            a = np.array([1.0 if (k // every // flip_every) % 2 == 0 else -1.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0])
            w.act(a)
        w.tick()
    assert w.checker.violations == [] and w.sup.counters.balanced()
    return min(w.sup.ee_pose(q)[0][2] for _, q in w.commands), w.sup.workspace_clamped, w.sup.values()


@pytest.mark.parametrize("name, flip_every", [("piper", 4), ("panda", 8), ("piper", 1000), ("panda", 1000)])
def test_a_policy_scrubbing_along_the_table_never_commands_the_tool_below_it(name, flip_every):
    """Every target is clamped above the floor (counted), yet on dcf8770 the commands between
    them went below the table: Piper -2.85 cm, Panda -4.31 cm with dx flipping, Piper -4.41 cm
    sliding one way (1000: no flip). The stream checks its own commands (core.workspace): the
    tool point stays above table + table_margin / 2, and the braking it took is counted."""
    lowest, clamped, values = _scrub_along_the_table(name, flip_every)
    assert clamped > 0
    assert lowest > TABLE, lowest
    assert lowest > TABLE + 0.5 * 0.005 - 1e-4, lowest  # the stream's floor (default table_margin)
    assert values["workspace_brakes"] > 0


# ---------------------------------------------------------------------------------------------
# The stream between targets (core.workspace.WorkspaceBounds in the JointCommandStreamer)

def _bounded_streamer(name: str, slack: float = 0.0025, table: float = TABLE):
    from actionground_ros.core import JointCommandStreamer
    from actionground_ros.core.workspace import WorkspaceBounds
    r = robot(name)
    bounds = WorkspaceBounds(r, (-1.0, -1.0, -1.0), (1.0, 1.0, 1.5), slack)
    bounds.set_floor(table)
    period = 0.005 if name == "piper" else 0.001
    return r, bounds, JointCommandStreamer(r.envelope(), period, bounds), period


def _near_table_targets(r: RobotModel, oracle: DynamicsOracle, rng, count: int, floor: float) -> list:
    """Joint configurations whose tool point is 0..3 cm above ``floor`` (rejection sampled
    around START_Q, so they are in reach of each other)."""
    name = "piper" if r.n_arm == 6 else "panda"
    found = []
    env = r.envelope()
    while len(found) < count:
        q = np.clip(START_Q[name] + rng.normal(0.0, 0.6, r.n_arm), env.lower, env.upper)
        z = tool_z(r, oracle, q)[2]
        if floor < z < floor + 0.03:
            found.append(q)
    return found


def _stream_lowest(streamer, r, oracle, targets, ticks, period) -> float:
    """Lowest tool point [m] of the commands streamed toward ``targets`` in turn (``ticks``
    control periods each), every command checked against the joint limits."""
    from actionground_ros.core import MotionLimitChecker
    checker = MotionLimitChecker(r.envelope(), period)
    q = streamer.reset(targets[0])
    assert checker.check(q) is None
    zs = []
    for target, n in zip(targets[1:], ticks):
        streamer.set_target(target, 0.05)
        for _ in range(n):
            q = streamer.step()
            assert checker.check(q) is None, checker.check(q)
            zs.append(tool_z(r, oracle, q)[2])
    return min(zs)


@pytest.mark.parametrize("name", ["piper", "panda"])
def test_the_stream_between_targets_above_the_table_never_takes_the_tool_below_it(name):
    """Targets whose tool point is 0..3 cm above the floor, switched every 10-60 ms (reversals
    at full speed): without bounds the commands between them went up to 5.9 cm below the floor;
    with them never (to 0.1 mm: the braking path is sampled, the Panda's jerk filter averages),
    every command inside the joint limits (the braking is the streamer's own)."""
    from actionground_ros.core import JointCommandStreamer
    below = 0
    for seed in range(5):
        r, bounds, s, period = _bounded_streamer(name)
        oracle = DynamicsOracle(r)
        rng = np.random.default_rng(seed)
        targets = _near_table_targets(r, oracle, rng, 40, bounds.floor)
        ticks = [max(1, int(rng.integers(10, 60) * 0.001 / period)) for _ in targets[1:]]
        free = _stream_lowest(JointCommandStreamer(r.envelope(), period), r, oracle, targets, ticks, period)
        bounded = _stream_lowest(s, r, oracle, targets, ticks, period)
        below += free < bounds.floor - 1e-3
        assert bounded >= bounds.floor - 1e-4, (seed, bounded, free)
        assert bounded > TABLE
    assert below >= 3  # the attack is real


@pytest.mark.parametrize("name", ["piper", "panda"])
def test_far_from_the_table_the_bounded_stream_is_the_free_stream(name):
    """The check changes nothing where it cannot matter (bit for bit), and mostly skips the
    forward kinematics there (the lever-arm bound)."""
    from actionground_ros.core import JointCommandStreamer
    r, bounds, s, period = _bounded_streamer(name, table=-0.5)
    free = JointCommandStreamer(r.envelope(), period)
    rng = np.random.default_rng(5)
    q0 = START_Q[name]
    a, b = s.reset(q0), free.reset(q0)
    ticks = 0
    for _ in range(30):
        target = q0 + rng.normal(0.0, 0.2, r.n_arm)
        s.set_target(target, 0.05)
        free.set_target(target, 0.05)
        for _ in range(int(0.05 / period)):
            a, b = s.step(), free.step()
            ticks += 1
            assert a.tolist() == b.tolist()
    assert s.bounds_brakes == 0
    assert bounds.evaluations < 0.2 * ticks, (bounds.evaluations, ticks)


@pytest.mark.parametrize("name", ["piper", "panda"])
def test_a_stream_that_starts_below_the_floor_moves_up_but_never_deeper(name):
    """A start inside the margin (the arm resting low, an object picked up raising the floor):
    the stream may move, never farther below than it started."""
    r, bounds, s, period = _bounded_streamer(name)
    oracle = DynamicsOracle(r)
    rng = np.random.default_rng(3)
    low = _near_table_targets(r, oracle, rng, 1, bounds.floor)[0]
    z0 = tool_z(r, oracle, low)[2]
    bounds.set_floor(TABLE, hang=z0 - bounds.floor + 0.01 - TABLE)  # now 1 cm below its floor
    assert bounds.floor == pytest.approx(z0 + 0.01)
    s.reset(low)
    zs = []
    for target in _near_table_targets(r, oracle, rng, 20, TABLE):
        s.set_target(target, 0.05)
        for _ in range(int(0.05 / period)):
            zs.append(tool_z(r, oracle, s.step())[2])
    assert min(zs) >= z0 - 1e-9
    assert max(zs) > z0 + 1e-3  # it did move (up), it is not frozen


@pytest.mark.parametrize("name", ["piper", "panda"])
def test_the_lever_arms_bound_the_tool_points_motion(name):
    """sum_j lever_j |dq_j| >= |dp| for any two configurations (what the check's skip rests on)."""
    from actionground_ros.core.workspace import lever_arms
    r = robot(name)
    oracle = DynamicsOracle(r)
    lever = lever_arms(r)
    env = r.envelope()
    rng = np.random.default_rng(0)
    ratios = []
    for _ in range(300):
        q1 = rng.uniform(env.lower, env.upper)
        q2 = q1 + rng.normal(0.0, 0.1, r.n_arm)
        moved = np.linalg.norm(tool_z(r, oracle, q2) - tool_z(r, oracle, q1))
        bound = float(lever @ np.abs(q2 - q1))
        assert moved <= bound + 1e-12
        ratios.append(moved / bound)
    assert max(ratios) > 0.3  # and not uselessly loose
