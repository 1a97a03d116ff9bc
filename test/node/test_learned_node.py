"""stand_in_policy with policy:=learned / learned_chunk over real DDS (in-process, own context),
on a /clock the test owns: the node publishes what the learned stand-in computes for the same
observations, single actions or stamped chunks that the node's chunk adapter accepts."""

import threading

import numpy as np
import pytest
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

pytest.importorskip("mujoco")

from test_sim_nodes import PolicyClock, Rig, _observe, wait  # noqa: E402

from actionground_ros.core import DynamicsOracle, RobotModel  # noqa: E402
from actionground_ros.core.interfaces import action_names  # noqa: E402
from actionground_ros.nodes.stand_in_policy import StandInPolicy  # noqa: E402
from actionground_ros.sim.learned import REPLAN_EVERY, learned_policy  # noqa: E402
from actionground_ros.sim.policies import FailureModes  # noqa: E402
from msg_adapters import action_chunk_from_trajectory  # noqa: E402

#: What _observe publishes (test_sim_nodes): the arm's joints, the cube and the plate.
Q = [0.0, 1.3, -0.9, 0.0, 1.0, 0.0]
OBJ, TGT = np.array([0.30, 0.08, 0.0175]), np.array([0.24, -0.12, 0.005])


def _rig(policy: str):
    return Rig(lambda ctx: StandInPolicy(context=ctx, parameter_overrides=[
        Parameter("policy", value=policy), Parameter("failures", value="noise=0.2"), Parameter("seed", value=5),
        Parameter("use_sim_time", value=True)]))


def _tcp() -> np.ndarray:
    robot = RobotModel.builtin("piper")
    q = robot.neutral_q()
    q[robot.arm_q_index] = Q
    return DynamicsOracle(robot).fk(q).translation


def _expected(variant: str, steps: int) -> np.ndarray:
    """The learned stand-in run directly on the observations the node gets."""
    pol = learned_policy("piper", variant, 0.05, FailureModes(noise=0.2), seed=5)
    tcp = _tcp()
    return np.array([pol.act(tcp, OBJ, TGT) for _ in range(steps)])


@pytest.fixture
def observed():
    rigs = []

    def start(policy):
        rig = _rig(policy)
        stop = threading.Event()
        th = threading.Thread(target=_observe, args=(rig, stop), daemon=True)
        th.start()
        rigs.append((rig, stop, th))
        node = rig.node
        assert wait(lambda: node._q is not None and node._object is not None and node._target is not None)
        return rig

    yield start
    for rig, stop, th in rigs:
        stop.set()
        th.join(2.0)
        rig.close()


def test_learned_publishes_the_learned_actions(observed):
    rig = observed("learned")
    actions = rig.record(Float64MultiArray, "policy/action")
    clock = PolicyClock(rig)
    assert rig.call("stand_in_policy/start").success
    clock.advance(6)
    assert wait(lambda: len(actions) == 6)
    got = np.array([list(m.data) for _, m in actions])
    assert np.allclose(got, _expected("learned", 6), atol=1e-9)


def test_learned_chunk_publishes_stamped_chunks_the_node_accepts(observed):
    """A chunk every replan_every (REPLAN_EVERY) policy periods, each the clone's act_chunk of the
    steps since the last (what the lockstep harness runs at the schedule k = replan_every)."""
    rig = observed("learned_chunk")
    k = REPLAN_EVERY
    assert rig.node.p["replan_every"] == k < 8  # fewer than its 8 trained steps: the latency's margin
    chunks = rig.record(JointTrajectory, "policy/action_stamped")
    singles = rig.record(Float64MultiArray, "policy/action")
    clock = PolicyClock(rig)
    assert rig.call("stand_in_policy/start").success
    t_first = clock.ns * 1e-9 + 0.05  # the first tick after start
    clock.advance(2 * k + 1)
    assert wait(lambda: len(chunks) == 3)  # ticks 0, k, 2k
    assert not singles  # the chunked stand-in speaks chunks only
    names = action_names("ee_delta_normalized", "rotvec", RobotModel.builtin("piper").arm_joint_names)
    parsed = [action_chunk_from_trajectory(m, names) for _, m in chunks]  # the node's adapter
    for (stamp, frame, actions, offsets), i in zip(parsed, range(3)):
        assert actions.shape == (16, 7) and frame == "base_link"
        assert stamp == pytest.approx(t_first + i * k * 0.05, abs=1e-6)  # dated at the observation it acted on
        assert np.allclose(offsets, 0.05 * np.arange(16))
    pol = learned_policy("piper", "learned_chunk", 0.05, FailureModes(noise=0.2), seed=5)
    expected = [pol.act_chunk(_tcp(), OBJ, TGT, since) for since in (0, k, k)]
    assert np.allclose(np.array([p[2] for p in parsed]), np.array(expected), atol=1e-9)


def test_learned_chunk_every_8_executes_what_act_emits(observed):
    """replan_every 8 (its trained schedule): the executed prefixes are the single-step act()'s."""
    rig = observed("learned_chunk")
    assert rig.node.set_parameters([Parameter("replan_every", value=8)])[0].successful
    chunks = rig.record(JointTrajectory, "policy/action_stamped")
    clock = PolicyClock(rig)
    assert rig.call("stand_in_policy/start").success
    clock.advance(16)
    assert wait(lambda: len(chunks) == 2)
    executed = np.concatenate([action_chunk_from_trajectory(m)[2][:8] for _, m in chunks])
    assert np.allclose(executed, _expected("learned_chunk", 16), atol=1e-9)


def test_learned_chunk_refuses_an_interface_it_cannot_convert(observed):
    rig = observed("learned_chunk")
    res = rig.node.set_parameters([Parameter("action_interface", value="joint_absolute")])
    assert not res[0].successful and "learned_chunk" in res[0].reason
    assert rig.node.p["action_interface"] == "ee_delta_normalized"
