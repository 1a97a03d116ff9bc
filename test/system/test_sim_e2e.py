"""Sim-in-the-loop: the fast harness and the ROS path (three node processes over DDS).

* the clean scripted expert succeeds on every layout of both robots (harness);
* the harness is deterministic by seed;
* one short episode through the README's main command (bridge, actionground_node and
  policy as separate processes) completes, is judged a success by the bridge, writes
  the plots, summary and an MCAP bag standard readers open, and matches the harness
  on the same seed within the stated tolerance;
* the stand-in speaks every other action interface over DDS (issue 18): each succeeds on the
  Piper in actionground_el (joint_absolute in baseline too) and joint_absolute on the Panda,
  every action of the interface's size accepted by the node, as the harness does.
"""

import json
import re

import numpy as np
import pytest

pytest.importorskip("mujoco")

from actionground_ros import sim_demo  # noqa: E402
from actionground_ros.core.params import build_from_params, load_params  # noqa: E402
from actionground_ros.paths import config_path  # noqa: E402
from actionground_ros.sim.harness import EpisodeSpec, Harness  # noqa: E402
from actionground_ros.sim.policies import FailureModes  # noqa: E402

#: ROS path vs harness on the same episode. The loop is closed over DDS with real-time
#: physics, so the policy sees each observation a few milliseconds later than in lockstep and
#: the trajectories are not bit-identical; the outcome and the metrics agree within these
#: bounds. Measured: quiet machine steps +-5 %, stability +-0.05; with two CPU hogs beside the
#: four processes on two cores up to +27 % steps and -0.18 stability (delay in the closed loop
#: makes the expert's P control overshoot its 1 cm reach tolerance more often). Stability is
#: printed, not bounded (see the test).
TOLERANCE = {"steps_rel": 0.4, "precision": 0.3}


def harness(robot_name):
    robot, base, _ = build_from_params(load_params(config_path(f"{robot_name}.yaml")))
    return Harness(robot, base)


@pytest.fixture(scope="module")
def piper():
    return harness("piper")


@pytest.mark.parametrize("robot_name", ["piper", "panda"])
def test_clean_expert_succeeds_on_every_layout(robot_name):
    h = harness(robot_name)
    for layout in range(10):
        log = h.run(EpisodeSpec("baseline", layout, seed=layout, max_steps=250))
        assert log.success, (robot_name, layout, log.metrics)
        assert log.metrics["placement_error"] < 0.02 and log.metrics["sim_warnings"] == 0


def test_injected_failures_make_episodes_fail(piper):
    far = piper.run(EpisodeSpec("baseline", 0, 0, FailureModes(placement_bias=(0.1, 0.0)), max_steps=200))
    assert not far.success and far.metrics["placement_error"] > 0.06
    early = piper.run(EpisodeSpec("baseline", 0, 0, FailureModes(premature_close=0.05), max_steps=200))
    assert not early.success


def test_harness_is_deterministic_by_seed(piper):
    spec = EpisodeSpec("actionground_el", 3, seed=5, failures=FailureModes(noise=0.2), max_steps=120)
    a, b = piper.run(spec), piper.run(spec)
    for name in ("raw_action", "refined_action", "tcp", "object_position", "residual_norm"):
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
    c = piper.run(EpisodeSpec("actionground_el", 3, seed=6, failures=FailureModes(noise=0.2), max_steps=120))
    assert not np.array_equal(a.raw_action[:20], c.raw_action[:20])


def lenient_config(tmp_path, robot_name: str = "piper") -> str:
    """config/<robot>.yaml with the joint-state watchdogs relaxed: they are tested in test_node.py;
    here a stall of a loaded CI machine must not turn the episode into a (correct) fault."""
    from actionground_ros.sim_demo.runner import lenient_params_file

    return lenient_params_file(tmp_path, robot_name)


def test_main_command_over_dds_matches_the_harness(tmp_path, capsys, piper):
    out = tmp_path / "run"
    assert sim_demo.main(["--modes", "actionground_el", "--episodes", "1", "--failures", "none",
                          "--layouts", "2", "--max-steps", "200", "--out", str(out),
                          "--config", lenient_config(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert re.search(r"\[ 1/1\] actionground_el\s+T2 seed 0\s+success", text), text
    assert re.search(r"^actionground_el\s+\|\s+1\s+\|\s+1\.00", text, re.M), text
    for png in ("trajectories.png", "jerk.png", "phases.png", "residual.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = json.loads((out / "summary.json").read_text())
    ros = summary["episodes"][0]
    assert ros["success"] is True and ros["metrics"]["end"] == "success"
    assert ros["metrics"]["unmatched_actions"] == 0 and ros["metrics"]["unmatched_debug"] == 0
    assert ros["residual_norm_max"] is not None  # the EL residual was computed from the bridge's effort

    # the recording opens with rosbags and holds the episode's topics
    from actionground_ros.sim.recording import read_bag

    bag = read_bag(out / "bags" / "actionground_el_T2_seed0")
    # (recorded by other subscriptions than the log's: one message may straddle the bag's closing)
    assert abs(len(bag["policy/action"]) - ros["steps"]) <= 1
    assert abs(len(bag["actionground/refined_action"]) - ros["steps"]) <= 1
    # The node streams 10 commands per policy step; the recorder, a Python subscriber in this
    # process, keeps up on a quiet machine (> 5 per step) but took 3 per step with the machine
    # loaded eight-fold (438 for 147 steps): the recording holds the stream, not every sample.
    assert len(bag["actionground/joint_command"]) >= ros["steps"]

    # every action the node received was executed, rejected with a reason or superseded
    m = re.search(r"actionground_node counters: received (\d+), executed (\d+), superseded (\d+), "
                  r"rejected (\d+), pending (\d+)", text)
    assert m, text
    received, executed, superseded, rejected, pending = map(int, m.groups())
    assert received == executed + superseded + rejected + pending
    # Two actions delivered within one control tick (DDS bunching on a loaded machine) supersede
    # one another legitimately: nearly all, not all, reach a tick.
    assert executed >= 0.9 * ros["steps"] and executed + superseded >= ros["steps"] - 1, m.groups()

    fast = piper.run(EpisodeSpec("actionground_el", 2, 0, FailureModes(), max_steps=200))
    print(f"harness vs ROS: steps {fast.steps} / {ros['steps']}, stability {fast.metrics['stability']:.3f} / "
          f"{ros['metrics']['stability']:.3f}, precision {fast.metrics['precision']:.3f} / {ros['metrics']['precision']:.3f}")
    assert fast.success == ros["success"]
    assert abs(fast.steps - ros["steps"]) <= TOLERANCE["steps_rel"] * fast.steps, (fast.steps, ros["steps"])
    assert abs(fast.metrics["precision"] - ros["metrics"]["precision"]) <= TOLERANCE["precision"], \
        (fast.metrics["precision"], ros["metrics"]["precision"])
    # Stability (a closed-loop jerk metric) is printed, not bounded: over DDS on a loaded machine it
    # moved by more than 0.25 both ways (0.88 against 0.60 in lockstep in one CI run, below the
    # bound in another), the loop's timing, not the path. That the node computes what the harness
    # computes is checked exactly in test_lockstep_node (same recorded inputs: the same commands,
    # bit for bit).


#: Over DDS, one episode each: (robot, action.interface, rotation_format, mode). A covering set:
#: every interface (and ee_absolute's three rotation layouts) and every mode at least once on a
#: non-default interface, both robots; the default interface is the test above's.
#: benchmarks/dds_interfaces.py runs the whole matrix (every interface x every mode x both robots).
DDS_INTERFACES = [
    ("piper", "ee_delta", "rotvec", "temporal"),
    ("piper", "ee_absolute", "quaternion", "actionground_adaptive"),  # 8 values
    ("piper", "ee_absolute", "rpy", "actionground"),
    ("piper", "joint_absolute", "rotvec", "actionground_el"),
    ("piper", "joint_absolute", "rotvec", "baseline"),  # the policy's own targets to the limiter
    ("piper", "joint_velocity", "rotvec", "actionground_adaptive"),
    ("panda", "joint_absolute", "rotvec", "actionground_adaptive"),  # 7 joints + gripper
    ("panda", "ee_absolute", "rotvec", "actionground_el"),
]


@pytest.fixture(scope="module")
def ros_runners(tmp_path_factory):
    """One set of the three node processes per robot (one alive at a time: the cases are in
    robot order), the interface switched between episodes (RosRunner.set_action_interface)."""
    from actionground_ros.sim_demo import RosRunner

    live: dict = {}

    def get(robot_name: str) -> "RosRunner":
        if robot_name not in live:
            for other in list(live):
                live.pop(other).close()
            tmp = tmp_path_factory.mktemp(f"interfaces_{robot_name}")
            # The Panda's bridge and node run at 1 kHz: at a quarter of real time a loaded machine keeps up
            # (the runner's wall-clock budget scales with it). The Piper's at half: at full speed with two
            # CPU hogs beside the suite the bridge ran at 0.81 of real time and the node's and policy's
            # wall-clock delays, on sim time, stretched one episode past its 300 steps (joint_absolute,
            # actionground_el, layout 2).
            runner = RosRunner(robot_name, lenient_config(tmp, robot_name), tmp / "run", FailureModes(), record=False,
                               real_time_factor=0.25 if robot_name == "panda" else 0.5)
            live[robot_name] = runner
            runner.start()
        return live[robot_name]

    yield get
    for runner in live.values():
        runner.close()


@pytest.mark.parametrize("robot_name, interface, fmt, mode", DDS_INTERFACES)
def test_every_action_interface_succeeds_over_dds(ros_runners, robot_name, interface, fmt, mode):
    runner = ros_runners(robot_name)
    runner.set_action_interface(interface, fmt)
    # 300 steps (the evaluation's): in lockstep the episode takes 87, over DDS on a loaded machine
    # 90-160 (the expert's P control behind the loop's delay), and 200 cut a few of them short
    # (benchmarks/dds_interfaces.py beside five other jobs: 5 of 21 time-outs at 200).
    spec = EpisodeSpec(mode, 2, 0, FailureModes(), max_steps=300)
    log = runner.run(spec, record=False)
    m = log.metrics
    assert log.success and m["end"] == "success", (interface, fmt, mode, m["end"], m.get("real_time_factor"), log.steps, m)
    assert m["sim_warnings"] == 0 and m["placement_error"] < 0.02, m
    # Every action the stand-in published had the interface's size and was refined by the node
    # (matched to its debug record), logged in policy units.
    assert m["unmatched_actions"] <= 1 and m["unmatched_debug"] == 0, m
    assert log.raw_action.shape == (log.steps, 7) and np.all(np.abs(log.raw_action[:, :6]) <= 1.0 + 1e-6)
    counters = runner.node_counters()
    assert counters.get("rejected.wrong_size", 0.0) == 0.0 and counters.get("rejected.rejected_action", 0.0) == 0.0, counters
    # As the harness on the same episode (how closely the ROS path follows it: the test above).
    robot, base, _ = build_from_params(load_params(runner.params_file))
    fast = Harness(robot, base).run(spec, config=base.replace(
        **{"action.interface": interface, "action.rotation_format": fmt, "mode": mode}))
    print(f"{robot_name} {interface} ({fmt}) {mode}: ROS steps {log.steps} (real-time factor "
          f"{m.get('real_time_factor', float('nan')):.2f}), harness steps {fast.steps}")
    assert fast.success
