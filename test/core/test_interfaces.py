"""Every action space a real policy speaks (issue 18): the interfaces read into the one
canonical goal, a joint policy's own targets kept, bad inputs refused or clamped."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from actionground_ros.core import (ActionGroundCorrector, Change, CorrectorConfig, InputError, JointCommandStreamer,
                                   RobotModel, SceneState, StepStatus)
from actionground_ros.core.config import MODES
from actionground_ros.core.dynamics import DynamicsOracle
from actionground_ros.core.interfaces import action_names, action_size
from supervisor_world import OBJECT, START_Q, TARGET, World

ROBOTS: dict = {}


def robot(name: str) -> RobotModel:
    if name not in ROBOTS:
        ROBOTS[name] = RobotModel.builtin(name)
    return ROBOTS[name]


def corrector(name: str, mode: str, interface: str, **cfg) -> ActionGroundCorrector:
    return ActionGroundCorrector(robot(name), CorrectorConfig.from_dict(
        {"mode": mode, "action.interface": interface, **cfg}))


def scene(name: str, q=None) -> SceneState:
    return SceneState(q=START_Q[name] if q is None else q, qd=np.zeros(robot(name).n_arm),
                      object_position=OBJECT, target_position=TARGET, table_height=0.0, time=0.0)


def pose(name: str, q_arm) -> pin.SE3:
    r = robot(name)
    q = r.neutral_q()
    q[r.arm_q_index] = q_arm
    return DynamicsOracle(r).fk(q)


NORMALIZED = np.array([0.3, -0.2, 0.25, 0.1, -0.05, 0.08, -1.0])


def test_sizes_and_names():
    assert action_size("ee_delta_normalized", "rotvec", 6) == 7
    assert action_size("ee_absolute", "quaternion", 6) == 8
    assert action_size("joint_absolute", "rotvec", 7) == 8
    r = robot("panda")
    assert action_names("joint_absolute", "rotvec", r.arm_joint_names) == tuple(r.arm_joint_names) + ("gripper",)
    assert corrector("panda", "baseline", "joint_velocity").reader.size == 8


@pytest.mark.parametrize("name", ["piper", "panda"])
@pytest.mark.parametrize("mode", MODES)
def test_ee_delta_is_the_normalized_action_in_metres_and_radians(name, mode):
    ref = corrector(name, mode, "ee_delta_normalized").step(NORMALIZED, scene(name))
    metric = NORMALIZED.copy()
    metric[:3] *= 0.05
    metric[3:6] *= 0.5
    out = corrector(name, mode, "ee_delta").step(metric, scene(name))
    np.testing.assert_allclose(out.action, ref.action, atol=1e-12)
    np.testing.assert_allclose(out.joint_target, ref.joint_target, atol=1e-12)


@pytest.mark.parametrize("name", ["piper", "panda"])
@pytest.mark.parametrize("rotation_format", ["rotvec", "rpy", "quaternion"])
def test_ee_absolute_names_the_same_goal_as_the_delta(name, rotation_format):
    """The target pose (measured pose moved by the delta, the rotation in each layout) is the
    same goal as the delta action."""
    here = pose(name, START_Q[name])
    d = NORMALIZED[:6] * np.array([0.05] * 3 + [0.5] * 3)
    p_goal = here.translation + d[:3]
    r_goal = pin.exp3(d[3:]) @ here.rotation
    if rotation_format == "rotvec":
        rot = pin.log3(r_goal)
    elif rotation_format == "rpy":
        rot = pin.rpy.matrixToRpy(r_goal)
    else:
        qt = pin.Quaternion(r_goal)
        rot = np.array([qt.x, qt.y, qt.z, qt.w])
    a = np.concatenate([p_goal, rot, [NORMALIZED[6]]])
    ref = corrector(name, "actionground_el", "ee_delta_normalized").step(NORMALIZED, scene(name))
    out = corrector(name, "actionground_el", "ee_absolute", **{"action.rotation_format": rotation_format}).step(
        a, scene(name))
    np.testing.assert_allclose(out.diagnostics.raw_action if hasattr(out.diagnostics, "raw_action")
                               else out.diagnostics.branch_a, ref.diagnostics.branch_a, atol=1e-9)
    np.testing.assert_allclose(out.joint_target, ref.joint_target, atol=1e-9)


@pytest.mark.parametrize("name", ["piper", "panda"])
def test_a_joint_policy_s_target_goes_to_the_limiter_unchanged_in_baseline(name):
    r = robot(name)
    c = corrector(name, "baseline", "joint_absolute")
    q_t = START_Q[name] + 0.05
    out = c.step(np.concatenate([q_t, [-1.0]]), scene(name))
    assert out.status == StepStatus.OK
    np.testing.assert_array_equal(out.joint_target, np.clip(q_t, c.envelope.lower, c.envelope.upper))
    assert not out.diagnostics.changes & Change.SPEED_CLAMPED
    # A target beyond the limits is clamped into the envelope and flagged; being farther than
    # execution.max_joint_step, it is approached by a step of that size (the continuity guard).
    far = START_Q[name].copy()
    far[0] = 10.0
    out = c.step(np.concatenate([far, [-1.0]]), scene(name))
    step = c.config.execution.max_joint_step
    assert out.diagnostics.changes & Change.POSITION_LIMIT and out.diagnostics.changes & Change.JOINT_STEP_SCALED
    np.testing.assert_allclose(out.joint_target - START_Q[name], np.eye(r.n_arm)[0] * step, atol=1e-12)
    assert r.n_arm == len(out.joint_target)


def test_joint_velocity_is_a_joint_target_one_policy_period_on():
    qd = np.array([0.2, -0.1, 0.3, 0.0, 0.1, -0.2, 0.05])
    a = corrector("panda", "baseline", "joint_velocity").step(np.concatenate([qd, [1.0]]), scene("panda"))
    b = corrector("panda", "baseline", "joint_absolute").step(np.concatenate([START_Q["panda"] + 0.05 * qd, [1.0]]),
                                                            scene("panda"))
    np.testing.assert_allclose(a.joint_target, b.joint_target, atol=1e-15)


def test_a_refined_joint_goal_keeps_the_policy_s_elbow_on_the_panda():
    """A mode that changes the goal (temporal's EMA, second step): the IK is seeded at the
    policy's own target, so the Panda's redundancy is the policy's: a self-motion of 0.3 rad
    (the hand still, the elbow swung) stays with the policy, where a DLS step from the measured
    q has no reason to swing the elbow and stays near the measured configuration."""
    q0 = START_Q["panda"]
    r = robot("panda")
    jac = DynamicsOracle(r).jacobian(_full("panda", q0))[:, r.arm_q_index]
    null = np.linalg.svd(jac)[2][-1]  # the Panda's one self-motion direction here: the hand stays
    q_t = q0 + 0.3 * null / np.linalg.norm(null)
    c = corrector("panda", "temporal", "joint_absolute")
    c.step(np.concatenate([q0, [-1.0]]), scene("panda"))
    out = c.step(np.concatenate([q_t, [-1.0]]), scene("panda"))
    canonical = c.reader.canonical(np.concatenate([q_t, [-1.0]]), pose("panda", q0).translation,
                                   pose("panda", q0).rotation, _full("panda", q0), q_t)
    assert out.status == StepStatus.OK and out.action[:6].tolist() != canonical[:6].tolist()  # the goal changed
    assert np.max(np.abs(out.joint_target - q_t)) < 0.05, out.joint_target - q_t
    dls = corrector("panda", "temporal", "ee_delta_normalized")
    dls.step(np.zeros(7) - np.array([0, 0, 0, 0, 0, 0, 1.0]), scene("panda"))
    ref = dls.step(out.action, scene("panda"))  # the same refined goal from the measured q
    assert np.linalg.norm(ref.joint_target - q0) < np.linalg.norm(ref.joint_target - q_t)


def _full(name, q_arm):
    r = robot(name)
    q = r.neutral_q()
    q[r.arm_q_index] = q_arm
    return q


@pytest.mark.parametrize("interface, a", [
    ("ee_absolute", [0.3, 0.0, 0.2, np.nan, 0.0, 0.0, 1.0]),
    ("joint_absolute", [0.0, 1.0, -1.0, 0.0, 50.0, 0.0, 1.0]),  # 50 rad is not a joint target
    ("joint_velocity", [0.0, 0.0, 1e3, 0.0, 0.0, 0.0, 1.0]),
    ("ee_delta", [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 50.0]),  # a gripper value beyond max_abs_action
])
def test_implausible_actions_of_every_interface_are_rejected(interface, a):
    out = corrector("piper", "actionground_el", interface).step(np.array(a, dtype=float), scene("piper"))
    assert out.status == StepStatus.REJECTED_ACTION


def test_a_quaternion_that_is_not_one_is_rejected():
    c = corrector("piper", "baseline", "ee_absolute", **{"action.rotation_format": "quaternion"})
    out = c.step(np.array([0.3, 0.0, 0.2, 0.0, 0.0, 0.0, 0.0, 1.0]), scene("piper"))
    assert out.status == StepStatus.REJECTED_ACTION


def test_the_wrong_size_is_an_input_error_naming_the_interface():
    with pytest.raises(InputError, match="joint_absolute"):
        corrector("panda", "baseline", "joint_absolute").step(np.zeros(7), scene("panda"))


# ------------------------------------------------------------------ through the execution path
@pytest.mark.parametrize("name", ["piper", "panda"])
def test_baseline_joint_absolute_stream_is_the_limiter_s_output_of_the_raw_targets_bit_for_bit(name):
    """Issue 18's rule: a joint policy's own targets go to the limiter unchanged (no IK round
    trip): the command stream equals a JointCommandStreamer fed the raw targets."""
    w = World(name, params={"mode": "baseline", "action.interface": "joint_absolute"})
    w.activate()
    ref = JointCommandStreamer(w.corrector.envelope, w.period)
    ref_cmds = [ref.reset(w.measured)]
    rng = np.random.default_rng(3)
    every = int(round(0.05 / w.period))
    targets = START_Q[name] + np.cumsum(rng.normal(0.0, 0.03, (30, w.n)), axis=0)
    for i in range(30 * every):
        w.k += 1
        w.feed()
        if i % every == 0:
            q_t = targets[i // every]
            w.act(np.concatenate([q_t, [-1.0]]))
            ref.set_target(np.clip(q_t, w.corrector.envelope.lower, w.corrector.envelope.upper), 0.05)
        w.tick()
        ref_cmds.append(ref.step())
    cmds = [q for _, q in w.commands]
    assert len(cmds) == len(ref_cmds)
    for k, (a, b) in enumerate(zip(cmds, ref_cmds)):
        assert a.tolist() == b.tolist(), k
    assert w.checker.violations == []


@pytest.mark.parametrize("interface", ["joint_absolute", "ee_absolute"])
@pytest.mark.parametrize("mode", MODES)
def test_a_first_absolute_target_far_away_is_approached_inside_the_envelope(interface, mode):
    w = World("piper", params={"mode": mode, "action.interface": interface})
    w.activate()
    q_far = START_Q["piper"] + np.array([0.8, -0.4, 0.3, 0.5, -0.3, 0.6])
    if interface == "joint_absolute":
        a = np.concatenate([q_far, [-1.0]])
    else:
        p = pose("piper", q_far)
        a = np.concatenate([p.translation, pin.log3(p.rotation), [-1.0]])
    for i in range(1000):
        w.k += 1
        w.feed()
        if i % 10 == 0:
            w.act(a)
        w.tick()
    assert w.checker.violations == [], w.checker.violations[:3]
    err = pose("piper", w.q[: w.n]).translation - pose("piper", q_far).translation
    assert np.linalg.norm(err) < 0.02, err  # and it got there


def test_the_supervisor_counts_a_chunk_of_the_wrong_width():
    w = World("panda", params={"action.interface": "joint_absolute"})
    w.activate()
    w.act(np.zeros((2, 7)))
    assert w.sup.counters.rejected["wrong_size"] == 2


def test_the_joint_params_file_layers_over_the_piper_s():
    """config/piper_joint.yaml, given after config/piper.yaml (README), makes a joint policy's
    node: the interface and LeRobot's gripper convention."""
    from pathlib import Path

    from actionground_ros.core.params import build_from_params, load_params
    root = Path(__file__).resolve().parents[2] / "config"
    params = load_params(root / "piper.yaml")
    params.update(load_params(root / "piper_joint.yaml"))
    r, cfg, _ = build_from_params(params)
    assert r.name == "piper" and cfg.action.interface == "joint_absolute"
    assert (cfg.action.gripper_open, cfg.action.gripper_closed) == (1.0, 0.0)
    assert cfg.workspace.enabled and cfg.workspace.box_max == (0.65, 0.65, 0.75)


@pytest.mark.parametrize("interface", ["ee_absolute", "joint_absolute"])
def test_a_goal_out_of_reach_is_executed_to_the_envelope_and_counted(interface):
    # Inside the workspace box but beyond the arm (ee_absolute), or past a joint limit
    # (joint_absolute): the stream stops at the envelope, never beyond, and the diagnostics
    # count the clamped steps so an operator sees the policy asks for the impossible.
    w = World("piper", params={"mode": "actionground_el", "action.interface": interface})
    w.activate()
    env = w.corrector.envelope
    if interface == "ee_absolute":
        p0 = pose("piper", START_Q["piper"])
        a = np.concatenate([[0.6, 0.55, 0.7], pin.log3(p0.rotation), [-1.0]])  # |p| 1.09 m
    else:
        a = np.concatenate([START_Q["piper"] + np.array([0.0, 0.0, 0.0, 3.0, 0.0, 0.0]), [-1.0]])  # joint4 past its limit
    for i in range(1500):
        w.k += 1
        w.feed()
        if i % 10 == 0:
            w.act(a)
        w.tick()
    assert w.checker.violations == [], w.checker.violations[:3]
    q = np.array([c for _, c in w.commands])
    assert np.all(q >= env.lower - 1e-12) and np.all(q <= env.upper + 1e-12)
    values = w.sup.values()
    assert values["position_limited"] > 50, values
    assert w.sup.counters.executed == 150 and not w.sup.counters.rejected


# ------------------------------------------------------------------ rotations at a chunk seam
def _other_form(fmt: str, rot: np.ndarray) -> np.ndarray:
    """The same rotation in its other form: roll a turn over (rpy), the angle the other way
    round (rotvec), the negated quaternion."""
    if fmt == "rpy":
        return rot - np.array([2.0 * np.pi * np.sign(rot[0]), 0.0, 0.0])
    if fmt == "rotvec":
        angle = np.linalg.norm(rot)
        return rot * (1.0 - 2.0 * np.pi / angle)
    return -rot


def _rotation(fmt: str, rot: np.ndarray) -> np.ndarray:
    from actionground_ros.core.interfaces import rotation_of
    return rotation_of(rot, fmt)


@pytest.mark.parametrize("fmt", ["rpy", "rotvec", "quaternion"])
def test_align_writes_a_rotation_in_the_form_nearest_the_reference(fmt):
    """ActionReader.align: the same rotation (and position, gripper), its numbers nearest the
    reference's; the two forms of the Panda's tool pointing down (roll +-pi, angle pi either
    way) meet."""
    c = corrector("panda", "baseline", "ee_absolute", **{"action.rotation_format": fmt})
    home = pose("panda", START_Q["panda"])
    tilted = home.rotation @ pin.exp3(np.array([0.02, -0.01, 0.0]))
    from actionground_ros.core.interfaces import pose_action
    quat = pin.Quaternion(tilted)
    a = pose_action(home.translation, [quat.x, quat.y, quat.z, quat.w], fmt, 1.0)
    quat0 = pin.Quaternion(home.rotation)
    ref = pose_action(home.translation, [quat0.x, quat0.y, quat0.z, quat0.w], fmt, -1.0)
    flipped = a.copy()  # of the two forms of a's rotation, the one far from ref's numbers
    flipped[3:-1] = max((a[3:-1], _other_form(fmt, a[3:-1])), key=lambda r: np.max(np.abs(r - ref[3:-1])))
    np.testing.assert_allclose(_rotation(fmt, flipped[3:-1]), _rotation(fmt, a[3:-1]), atol=1e-12)
    assert np.max(np.abs(flipped[3:-1] - ref[3:-1])) > 1.0  # the attack: the same rotation, far in numbers
    out = c.reader.align(flipped, ref)
    np.testing.assert_allclose(_rotation(fmt, out[3:-1]), _rotation(fmt, a[3:-1]), atol=1e-12)
    assert np.max(np.abs(out[3:-1] - ref[3:-1])) < 0.05
    assert out[:3].tolist() == flipped[:3].tolist() and out[-1] == flipped[-1]
    # Every other interface's actions are plain numbers: as they are.
    other = corrector("panda", "baseline", "joint_absolute").reader
    x = np.arange(8.0)
    assert other.align(x, -x) is x


def _still_pose_with_flipping_forms(name: str, fmt: str, seam: str) -> float:
    """A policy that holds the tool still at its home pose, its chunks (8 steps every 4 policy
    periods: they overlap) written alternately in the two forms of that orientation, under
    ``chunk_seam``; the largest orientation error of any command [rad]."""
    w = World(name, overrides={"chunk_seam": seam},
              params={"action.interface": "ee_absolute", "action.rotation_format": fmt, "mode": "baseline"})
    w.activate()
    home = pose(name, w.q[: w.n])
    from actionground_ros.core.interfaces import pose_action
    quat = pin.Quaternion(home.rotation)
    a = pose_action(home.translation, [quat.x, quat.y, quat.z, quat.w], fmt, -1.0)
    b = a.copy()
    b[3:-1] = _other_form(fmt, a[3:-1])
    every = int(round(0.05 / w.period))
    for k in range(int(3.0 / w.period)):
        w.k += 1
        w.feed()
        if k % (4 * every) == 0:
            w.act(np.tile(a if (k // (4 * every)) % 2 == 0 else b, (8, 1)))
        w.tick()
    assert w.checker.violations == [] and w.sup.counters.balanced()
    return max(float(np.linalg.norm(pin.log3(pose(name, q).rotation @ home.rotation.T))) for _, q in w.commands)


@pytest.mark.parametrize("name", ["piper", "panda"])
@pytest.mark.parametrize("fmt", ["rpy", "rotvec"])
def test_with_replace_a_still_pose_in_flipping_forms_stays_still(name, fmt):
    """The control: the default seam takes the newer chunk as it is; each form is the pose."""
    assert _still_pose_with_flipping_forms(name, fmt, "replace") < 1e-6


@pytest.mark.parametrize("name", ["piper", "panda"])
@pytest.mark.parametrize("fmt", ["rpy", "rotvec"])
@pytest.mark.parametrize("seam", ["ensemble", "crossfade", "carry"])
def test_a_still_pose_in_flipping_forms_stays_still_at_every_seam(name, fmt, seam):
    """On dcf8770 the blended seams averaged the numbers of the two forms: a rotation half a turn
    from both (Panda: the commanded tool turned 3.14 rad under ensemble and crossfade; Piper
    2.06 rad ensemble, 0.77 carry). Aligned at the seam (ActionReader.align), the pose stays."""
    assert _still_pose_with_flipping_forms(name, fmt, seam) < 1e-6
