"""The stand-ins speak every action interface (issue 18, item 5), ROS-free.

The scripted expert plans in policy units; :class:`ActionConverter` writes its action at the
measured state in each interface. Read back by a corrector in mode ``baseline`` with that
``action.interface``, it gives the joint target of the normalized action: ``joint_absolute``
exactly (baseline passes a joint policy's target through, and the converter computes it as the
corrector's execution does), the rest within rounding. In the fast harness (MuJoCo, in-process)
every interface succeeds on both robots, and in baseline the episodes are the normalized one's.
"""

import numpy as np
import pinocchio as pin
import pytest

from actionground_ros.core import ActionGroundCorrector, Change, DynamicsOracle, RobotModel, SceneState, StepStatus
from actionground_ros.core.params import build_from_params, load_params
from actionground_ros.paths import config_path
from actionground_ros.sim.episode import CLOSE_STEPS, MAX_ACTION
from actionground_ros.core.interfaces import rotation_of
from actionground_ros.sim.interface_out import ActionConverter, format_rotation
from actionground_ros.sim.layouts import LAYOUTS
from actionground_ros.sim.policies import GRASP_OFFSET, STAGES, FailureModes, ScriptedExpert
from supervisor_world import START_Q

#: (action.interface, rotation_format): every layout a policy can speak.
VARIANTS = [("ee_delta_normalized", "rotvec"), ("ee_delta", "rotvec"), ("ee_absolute", "rotvec"),
            ("ee_absolute", "rpy"), ("ee_absolute", "quaternion"), ("joint_absolute", "rotvec"),
            ("joint_velocity", "rotvec")]
_CACHE: dict = {}
#: Object (cube centre) and plate positions [m] of each robot's layout T0.
WORLD = {name: (np.array([*LAYOUTS[name][0].object_xy, 0.0175]), np.array([*LAYOUTS[name][0].target_xy, 0.0]))
         for name in ("piper", "panda")}


def shipped(name):
    """(robot, baseline config) of config/<name>.yaml."""
    if name not in _CACHE:
        robot, config, _ = build_from_params(load_params(config_path(f"{name}.yaml")))
        _CACHE[name] = robot, config.replace(mode="baseline")
    return _CACHE[name]


def configured(config, interface, rotation_format, **more):
    return config.replace(**{"action.interface": interface, "action.rotation_format": rotation_format, **more})


def scene(robot: RobotModel, q) -> SceneState:
    obj, target = WORLD[robot.name]
    return SceneState(q=q, qd=np.zeros(robot.n_arm), object_position=obj, target_position=target,
                      table_height=0.0, time=0.0)


def check_same_target(robot, config, q, a, variants=VARIANTS):
    """The normalized action ``a`` at ``q`` and its conversion into each variant give the same
    baseline joint target; returns the normalized step's result."""
    ref = ActionGroundCorrector(robot, config).step(a, scene(robot, q))
    assert ref.status == StepStatus.OK
    # The guards the converter does not mirror did not act (see sim/interface_out.py).
    assert not ref.diagnostics.changes & (Change.WORKSPACE_CLAMPED | Change.JOINT_STEP_SCALED), \
        ref.diagnostics.explain()
    for interface, fmt in variants:
        cfg = configured(config, interface, fmt)
        conv = ActionConverter.from_config(robot, cfg)
        out = ActionGroundCorrector(robot, cfg).step(conv.convert(a, q), scene(robot, q))
        assert out.status == StepStatus.OK and out.gripper_target == ref.gripper_target, (interface, fmt)
        if interface in ("ee_delta_normalized", "joint_absolute"):
            assert out.joint_target.tolist() == ref.joint_target.tolist(), (interface, out.joint_target - ref.joint_target)
        else:
            np.testing.assert_allclose(out.joint_target, ref.joint_target, rtol=0, atol=1e-9, err_msg=f"{interface} {fmt}")
        if interface.startswith("ee_"):  # the same canonical goal, refined the same
            np.testing.assert_allclose(out.action, ref.action, rtol=0, atol=1e-9, err_msg=f"{interface} {fmt}")
    return ref


@pytest.mark.parametrize("name", ["piper", "panda"])
def test_every_conversion_of_the_expert_s_actions_gives_the_normalized_joint_target(name):
    """Along the expert's whole plan (the arm tracking baseline's targets exactly; the object
    stays where it is, the plan goes on all the same)."""
    robot, config = shipped(name)
    expert = ScriptedExpert(config.action.position_scale, seed=0, close_steps=CLOSE_STEPS, max_action=MAX_ACTION,
                            grasp_offset=(0.0, 0.0, GRASP_OFFSET[name]))
    fk = DynamicsOracle(robot)
    q = START_Q[name].copy()
    stages = set()
    for _ in range(200):
        q_full = robot.neutral_q()
        q_full[robot.arm_q_index] = q
        a = expert.act(fk.fk(q_full).translation, *WORLD[name])
        stages.add(expert.stage_name)
        q = check_same_target(robot, config, q, a).joint_target
        if expert.done:
            break
    assert stages == set(STAGES), stages


@pytest.mark.parametrize("name", ["piper", "panda"])
@pytest.mark.parametrize("a, clamped", [
    ([0.3, -0.2, 0.25, 0.1, -0.05, 0.08, -1.0], False),  # a rotation (a replayed stream has them)
    ([1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0], True),  # 8.7 cm: beyond max_linear_speed * policy_period
    ([0.0, 0.0, 0.1, 0.4, -0.3, 0.3, 1.0], True),  # 0.29 rad: beyond max_angular_speed * policy_period
])
def test_rotations_and_the_speed_clamp_convert_exactly(name, a, clamped):
    robot, config = shipped(name)
    ref = check_same_target(robot, config, START_Q[name], np.array(a))
    assert bool(ref.diagnostics.changes & Change.SPEED_CLAMPED) == clamped


@pytest.mark.parametrize("fmt", ["rotvec", "rpy", "quaternion"])
def test_rotation_formats_round_trip_and_the_quaternion_is_x_y_z_w(fmt):
    rng = np.random.default_rng(1)
    for _ in range(20):
        rot = pin.exp3(rng.uniform(-2.0, 2.0, 3))
        v = format_rotation(rot, fmt)
        assert v.shape == ((4,) if fmt == "quaternion" else (3,))
        np.testing.assert_allclose(rotation_of(v, fmt), rot, atol=1e-12)
    q = format_rotation(pin.exp3(np.array([0.0, 0.0, 0.5])), "quaternion")  # 0.5 rad about z
    np.testing.assert_allclose(q, [0.0, 0.0, np.sin(0.25), np.cos(0.25)], atol=1e-15)
    assert format_rotation(pin.exp3(np.array([3.0, 0.0, 0.0])), "quaternion")[3] >= 0.0


def test_sizes_values_and_bad_arguments():
    robot, config = shipped("panda")
    q = START_Q["panda"]
    a = np.array([0.2, 0.0, -0.4, 0.0, 0.0, 0.0, 1.0])
    conv = {v: ActionConverter.from_config(robot, configured(config, *v)) for v in VARIANTS}
    assert [conv[v].size for v in VARIANTS] == [7, 7, 7, 7, 8, 8, 8]
    np.testing.assert_array_equal(conv["ee_delta_normalized", "rotvec"].convert(a, q), a)
    np.testing.assert_allclose(conv["ee_delta", "rotvec"].convert(a, q), [0.01, 0.0, -0.02, 0, 0, 0, 1.0])
    # joint_velocity reaches joint_absolute's target in one policy period
    target = conv["joint_absolute", "rotvec"].convert(a, q)
    qd = conv["joint_velocity", "rotvec"].convert(a, q)
    np.testing.assert_allclose(q + qd[:-1] * config.action.policy_period, target[:-1], atol=1e-15)
    assert target[-1] == qd[-1] == 1.0
    with pytest.raises(ValueError, match="joint_abs"):
        ActionConverter(robot, "joint_abs")
    with pytest.raises(ValueError, match="7 values"):
        conv["ee_delta", "rotvec"].convert(np.zeros(8), q)


# ------------------------------------------------------------------ the fast harness (MuJoCo)
@pytest.fixture(scope="module")
def harnesses():
    pytest.importorskip("mujoco")
    from actionground_ros.sim.harness import Harness

    return {name: Harness(*shipped(name)) for name in ("piper", "panda")}


@pytest.mark.parametrize("name, modes", [("piper", ("baseline", "actionground_el")), ("panda", ("actionground_el",))])
def test_every_interface_succeeds_in_the_harness(harnesses, name, modes):
    from actionground_ros.sim.harness import EpisodeSpec

    h = harnesses[name]
    _, config = shipped(name)
    for mode in modes:
        ref = h.run(EpisodeSpec(mode, 2, 0, max_steps=200), config=config)
        assert ref.success
        for interface, fmt in VARIANTS[1:]:
            log = h.run(EpisodeSpec(mode, 2, 0, max_steps=200), config=configured(config, interface, fmt))
            assert log.success, (name, mode, interface, fmt, log.metrics["end"])
            assert log.metrics["placement_error"] < 0.02 and log.metrics["sim_warnings"] == 0
            if mode == "baseline":
                # The same joint targets: the normalized episode's (joint_absolute bit for bit).
                assert log.steps == ref.steps
                if interface == "joint_absolute":
                    assert np.array_equal(log.tcp, ref.tcp)
                else:
                    np.testing.assert_allclose(log.tcp, ref.tcp, rtol=0, atol=1e-9)
            # The log's raw action is the expert's plan in policy units.
            assert log.raw_action.shape[1] == 7


def test_noise_is_injected_in_policy_units_before_the_conversion(harnesses):
    """A noisy expert still succeeds speaking joint targets; the logged plan keeps the noise in
    policy units (the same seeded plan as the normalized episode's in its first step)."""
    from actionground_ros.sim.harness import EpisodeSpec

    h = harnesses["piper"]
    _, config = shipped("piper")
    spec = EpisodeSpec("actionground_el", 2, 3, FailureModes(noise=0.2), max_steps=250)
    ref = h.run(spec, config=config)
    log = h.run(spec, config=configured(config, "joint_absolute", "rotvec"))
    assert log.success and ref.success
    np.testing.assert_array_equal(log.raw_action[0], ref.raw_action[0])
    assert np.all(np.abs(log.raw_action[:, :6]) <= 1.0)
