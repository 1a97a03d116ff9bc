"""scripts/demo --policy ws://HOST:PORT: the sim-in-the-loop demo against a policy server
(test/support/policy_server.py, openpi's protocol, a scripted policy): bridge with cameras,
actionground_node and policy_client as separate processes over DDS, one short episode."""

import json

import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("websockets")

from actionground_ros import sim_demo  # noqa: E402
from policy_server import PolicyServer, ScriptedPolicy  # noqa: E402
from test_sim_e2e import lenient_config  # noqa: E402
from actionground_ros.sim.cameras import offscreen_gl_error  # noqa: E402

if offscreen_gl_error():  # scripts/env.sh installs Mesa's EGL where apt can be used
    pytest.skip(f"no offscreen rendering: {offscreen_gl_error()}", allow_module_level=True)

GOAL = np.array([0.25, 0.06, 0.12])  # [m] 6 cm below and 6 cm beside the Piper's start TCP


def test_demo_runs_an_episode_against_a_policy_server_with_images(tmp_path, capsys):
    server = PolicyServer(ScriptedPolicy(goal=GOAL, horizon=10), metadata={"policy": "scripted", "horizon": 10})
    out = tmp_path / "run"
    try:
        code = sim_demo.main(["--policy", server.uri, "--prompt", "reach the goal", "--modes", "baseline",
                              "--episodes", "1", "--layouts", "0", "--max-steps", "40", "--out", str(out),
                              "--config", lenient_config(tmp_path)])
    finally:
        server.stop()
    text = capsys.readouterr().out
    assert code == 0, text
    assert f"policy server {server.uri} through policy_client" in text
    # what the policy saw: the bridge's two cameras, the end-effector state, the prompt
    assert len(server.observations) >= 5, text
    first, last = server.observations[0], server.observations[-1]
    for key in ("observation/image", "observation/wrist_image"):
        assert first[key].shape == (224, 224, 3) and first[key].dtype == np.uint8
        assert first[key].std() > 10  # a rendered scene, not a blank frame
    assert np.any(first["observation/wrist_image"] != last["observation/wrist_image"])  # the view moved
    assert first["prompt"] == "reach the goal" and first["observation/state"].shape == (8,)
    # its chunks drove the arm through actionground_node: the end effector went toward the goal
    d0 = np.linalg.norm(first["observation/state"][:3] - GOAL)
    d1 = np.linalg.norm(last["observation/state"][:3] - GOAL)
    assert d1 < 0.5 * d0, (d0, d1)
    ep = json.loads((out / "summary.json").read_text())["episodes"][0]
    assert ep["steps"] >= 20 and ep["metrics"]["end"] == "max_steps", ep["metrics"]
    from actionground_ros.sim.recording import read_bag

    bag = read_bag(out / "bags" / "baseline_T0_seed0")
    assert len(bag["policy/action_stamped"]) >= 3
    assert len(bag["camera/front/image_raw"]) >= 10 and len(bag["camera/wrist/camera_info"]) >= 10
    img = bag["camera/front/image_raw"][0][1]
    assert (img.encoding, img.width, img.height) == ("rgb8", 224, 224)


def test_a_server_that_stalls_mid_episode_leaves_the_arm_halted_smoothly(tmp_path, capsys):
    """After two answers the server hangs: policy_client times out and publishes nothing
    more, actionground_node halts on its action timeout and holds; the bridge's limit monitor
    sees no violation and the commands end at rest."""
    from actionground_ros.sim.recording import read_bag

    policy = ScriptedPolicy(goal=GOAL, horizon=10)
    server = PolicyServer(lambda obs: (server.stall.set() if server.answers >= 2 else None) or policy(obs))
    out = tmp_path / "run"
    try:
        code = sim_demo.main(["--policy", server.uri, "--modes", "baseline", "--episodes", "1", "--layouts", "0",
                              "--max-steps", "20", "--out", str(out), "--config", lenient_config(tmp_path)])
    finally:
        answered, asked = server.answers, len(server.observations)
        server.stop()  # (releases the stalled handlers)
    text = capsys.readouterr().out
    assert code == 0, text
    assert answered == 2 and asked >= 3, (answered, asked)  # the third and later never came back
    client_log = (out / "logs" / "policy_client.log").read_text()
    assert "stalled" in client_log, client_log
    node_log = (out / "logs" / "actionground_node.log").read_text()
    assert "-> action_timeout" in node_log, node_log
    bag = read_bag(out / "bags" / "baseline_T0_seed0")
    cmds = bag["actionground/joint_command"]
    q = np.array([list(m.position[:6]) for _, m in cmds])
    t = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for _, m in cmds])
    assert len(q) > 100
    moved = np.abs(q - q[0]).max()
    assert moved > 0.01, moved  # the answered chunks moved the arm
    # the bridge's limit monitor (velocity over each stamp gap, a stream restarting away from the
    # arm) faults the simulated arm, loudly, on any violation: there was none
    assert "violates the limits" not in (out / "logs" / "mujoco_bridge.log").read_text()
    assert np.abs(q[-20:] - q[-1]).max() < 1e-9  # held at the end
