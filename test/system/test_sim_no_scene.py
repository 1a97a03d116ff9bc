"""Issue 11, item 1 on the simulated Piper: with no object perception (the node's pose topics
lead nowhere: a VLA user's setup) every mode still moves the arm over DDS, every action is
executed (none rejected: before, all were `rejected.no_scene` and the joints stood still)."""

import json
import re

import pytest

pytest.importorskip("mujoco")

from actionground_ros import sim_demo  # noqa: E402
from actionground_ros.paths import config_path  # noqa: E402


def test_every_mode_moves_the_simulated_piper_without_scene_poses(tmp_path, capsys):
    import yaml

    cfg = yaml.safe_load(config_path("piper.yaml").read_text())
    # Watchdogs relaxed as in test_sim_e2e (tested in test_node); the poses go unread.
    cfg["actionground_node"]["ros__parameters"].update(
        joint_state_hold_periods=20, joint_state_fault_timeout=1.0, action_timeout=0.5,
        object_pose_topic="scene/no_object_perception", target_pose_topic="scene/no_target_perception")
    path = tmp_path / "piper_no_scene.yaml"
    path.write_text(yaml.safe_dump(cfg))
    out = tmp_path / "run"
    assert sim_demo.main(["--modes", "baseline,temporal,actionground,actionground_el", "--episodes", "1",
                          "--failures", "none", "--layouts", "2", "--max-steps", "60", "--out", str(out),
                          "--config", str(path), "--no-record"]) == 0
    text = capsys.readouterr().out
    m = re.search(r"actionground_node counters: received (\d+), executed (\d+), superseded (\d+), "
                  r"rejected (\d+), pending (\d+)", text)
    assert m, text
    received, executed, superseded, rejected, pending = map(int, m.groups())
    assert rejected == 0 and executed >= 0.9 * received and received >= 4 * 50, m.groups()
    episodes = json.loads((out / "summary.json").read_text())["episodes"]
    assert len(episodes) == 4
    for e in episodes:
        # The arm moved (a standing arm has no jerk) and no simulator warning was raised.
        assert e["metrics"]["cumulative_jerk"] > 1.0 and e["metrics"]["sim_warnings"] == 0, e["metrics"]
