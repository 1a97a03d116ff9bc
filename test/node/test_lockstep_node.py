"""actionground_node over DDS and the lockstep harness command the same joints from the same inputs.

A lockstep episode (the Piper in MuJoCo, the chunked scripted expert with per-chunk offsets, 16-step
chunks replanned every 8 with a jittered inference latency, crossfade seams) records what its
ExecutionSupervisor took and gave, call by call (sim.lockstep.Trace). The same inputs are then
published to actionground_node on simulated time, in the same order and at the same clock
readings: /clock for each tick, joint_states and the scene poses stamped as recorded, the chunks
as stamped JointTrajectory messages. Each input is awaited before the next is sent, so the
node's control loop takes them in the recorded order (the transport's timing plays no part).

The node's commands (actionground/joint_command, by their stamps) must equal the harness's:
the same supervisor behind message conversion. Measured: 361 commands, max |node - harness|
0 rad (bit for bit). The tolerance (1e-9 rad) leaves room for the conversion's round-off only:
stamps and time_from_start go through integer nanoseconds (a time may differ by ~1e-14 s);
positions, velocities and efforts are float64 both ways. The node with another chunk_seam than
the harness (replace for crossfade) differs by 0.074 rad on these inputs.
"""

import time

import numpy as np
import pytest

pytest.importorskip("mujoco")

from builtin_interfaces.msg import Time  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from rclpy.lifecycle import TransitionCallbackReturn  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from actionground_ros.core.params import build_from_params, load_params  # noqa: E402
from actionground_ros.paths import config_path  # noqa: E402
from actionground_ros.sim.harness import EpisodeSpec, Harness as SimHarness  # noqa: E402
from actionground_ros.sim.lockstep import ChunkSchedule, Trace  # noqa: E402
from actionground_ros.sim.policies import FailureModes  # noqa: E402
from msg_adapters import stamp_to_sec  # noqa: E402
from node_harness import Harness  # noqa: E402

#: Node parameters both sides run with (over config/piper.yaml).
NODE = {"mode": "actionground_adaptive", "chunk_seam": "crossfade", "chunk_seam_steps": 3}


def ros_time(t: float) -> Time:
    ns = int(round(t * 1e9))
    return Time(sec=ns // 10**9, nanosec=ns % 10**9)


def wait(predicate, what: str, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.0002)


def record_episode(steps: int) -> tuple[Trace, object]:
    robot, base, rest = build_from_params(load_params(config_path("piper.yaml")))
    sim = SimHarness(robot, base, node_params={**rest, **NODE})
    trace = Trace()
    spec = EpisodeSpec(NODE["mode"], 2, 4, FailureModes(noise=0.1, chunk_offset=0.15), steps,
                       ChunkSchedule(horizon=16, replan_every=8, latency=0.12, jitter=0.04))
    sim.run(spec, trace=trace)
    return trace, robot


def test_the_node_over_dds_commands_what_the_lockstep_harness_does():
    trace, robot = record_episode(steps=36)
    n = robot.n_arm
    names = list(robot.arm_joint_names) + list(robot.gripper_joint_names)
    kinds = [k for k, _, _ in trace.events]
    assert kinds.count("actions") >= 4 and kinds[:3] == ["joint_state", "scene", "activate"]

    h = Harness(config="piper.yaml", lenient=False, overrides={"use_sim_time": True, **NODE})
    try:
        node, peer = h.node, h.peer
        pub_clock = peer.create_publisher(Clock, "/clock", 10)
        t_first = trace.events[0][1]
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        wait(lambda: pub_clock.get_subscription_count() > 0 and h.pub_js.get_subscription_count() > 0
             and h.pub_obj.get_subscription_count() > 0 and h.pub_tgt.get_subscription_count() > 0
             and h.pub_act_stamped.get_subscription_count() > 0, "DDS discovery")
        pub_clock.publish(Clock(clock=ros_time(t_first)))
        wait(lambda: abs(node.now() - t_first) < 1e-9, "the node's clock")
        sup = node.sup
        for kind, now, payload in trace.events:
            # Every input is received at the clock reading the harness gave it (a tick moves it).
            assert kind == "tick" or abs(node.now() - now) < 1e-9, (kind, now, node.now())
            if kind == "joint_state":
                m = JointState()
                m.header.stamp = ros_time(payload.stamp)
                m.name = names
                m.position, m.velocity, m.effort = (list(map(float, v)) for v in
                                                    (payload.position, payload.velocity, payload.effort))
                h.pub_js.publish(m)
                stamp = stamp_to_sec(m.header.stamp)
                wait(lambda: sup.js is not None and sup.js[0].stamp == stamp, "joint_states taken")
            elif kind == "scene":
                obj, tgt, stamp = payload
                for pub, xyz in ((h.pub_obj, obj), (h.pub_tgt, tgt)):
                    p = PoseStamped()
                    p.header.frame_id = "base_link"
                    p.header.stamp = ros_time(stamp)
                    p.pose.position.x, p.pose.position.y, p.pose.position.z = map(float, xyz)
                    pub.publish(p)
                s = stamp_to_sec(ros_time(stamp))
                # White-box waits (the poses carry no counter): the stamps the supervisor keeps.
                wait(lambda: sup._object_time == s and sup._target_time == s, "scene poses taken")
            elif kind == "actions":
                actions, offsets, stamp = payload
                before = sup.counters.received
                h.act_stamped(actions, offsets=list(offsets), stamp=ros_time(stamp))
                wait(lambda: sup.counters.received == before + len(actions), "chunk taken")
            elif kind == "activate":
                assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
                wait(lambda: len(h.command_stamps) == 1, "the first command")
            elif kind == "tick":
                count = len(h.command_stamps)
                pub_clock.publish(Clock(clock=ros_time(now)))
                if payload is None:
                    wait(lambda: sup._last_tick is not None and abs(sup._last_tick - now) < 1e-9, "a tick")
                else:
                    wait(lambda: len(h.command_stamps) == count + 1, f"the command of the tick at {now}")
        commands, stamps = h.stamped_commands()
        c = sup.counters
        assert c.balanced() and c.skipped_late > 0 and c.superseded > 0, c.as_dict()  # late, overlapping
    finally:
        h.close()

    expected = trace.commands()
    assert len(commands) == len(expected) > 300
    np.testing.assert_allclose(stamps, [t for t, _ in expected], rtol=0, atol=1e-9)
    node_arm = np.array([q[:n] for q in commands])
    harness_arm = np.array([q for _, q in expected])
    diff = np.abs(node_arm - harness_arm).max()
    assert diff <= 1e-9, diff
    moved = np.abs(harness_arm - harness_arm[0]).max()
    assert moved > 0.05  # the arm did move: the comparison is of a motion, not of a hold
