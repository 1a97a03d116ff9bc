"""Every command on README.md runs: each is run here (short options where a full run takes
minutes) or named with the test that runs it. A command added to the README without a test fails
``test_every_readme_command_is_covered``."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
PY = sys.executable

# README command (its first words) -> the test that runs it, "file::function", the file under test/
# ("here": this file).
COVERED = {
    "scripts/demo": "here::test_scripts_demo_runs_episodes_and_writes_the_results",
    "scripts/test --under-load": "here::test_scripts_test_under_load_runs_two_cpu_bound_processes_meanwhile",
    "scripts/test": "here::test_scripts_test_selects_one_layer",
    "pip install pin example-robot-data mujoco": "here::test_the_pip_only_deps_are_the_package_requirements",
    "mkdir -p ~/ag_ws/src": "system/test_ros2_run.py::test_colcon_installs_where_ros2_run_and_get_package_share_directory_look",
    "cd ~/ag_ws && colcon build": "system/test_ros2_run.py::test_colcon_installs_where_ros2_run_and_get_package_share_directory_look",
    "ros2 run actionground_ros actionground_node": "system/test_ros2_run.py::test_ros2_run_streams_from_the_measured_position_refines_actions_and_stops_on_sigint",
    "ros2 launch actionground_ros actionground_piper.launch.py": "node/test_launch_files.py::test_launch_file_names_only_what_the_package_installs_and_declares",
    "ros2 launch actionground_ros sim_in_the_loop.launch.py": "node/test_launch_files.py::test_sim_launch_file_starts_the_three_sim_nodes_with_sim_time",
    ".venv/bin/python -m actionground_ros.nodes.actionground_node": "system/test_sim_e2e.py::test_main_command_over_dds_matches_the_harness",
    "ros2 run actionground_ros piper_can_bridge": "here::test_piper_can_bridge_simulated_publishes_joint_states",
    "scripts/bench": "here::test_scripts_bench_prints_the_cost_of_every_mode",
    "scripts/bench_node": "here::test_scripts_bench_node_measures_the_node_against_the_relay",
    "scripts/evaluate config/evaluation_smoke.yaml": "core/test_evaluation.py::test_evaluate_pool_resume_and_report",
    "python:send-action": "here::test_send_one_action_reaches_the_node",
    "python:api": "here::test_python_api_example_runs",
}


def readme_commands() -> list[str]:
    """Shell lines of the README's bash blocks and inline `scripts/...`, `ros2 ...`, `.venv/...` spans."""
    text = README.read_text()
    out = []
    for block in re.findall(r"```bash\n(.*?)```", text, re.S):
        for line in block.splitlines():
            line = line.split("  #")[0].strip()
            if line and not line.startswith("#"):
                out.append(line)
    # inline: `scripts/x ...`, `ros2 <verb> <what> ...`, `.venv/bin/python ...` (not a bare `ros2 run`)
    out += re.findall(r"`((?:scripts/\w|ros2 \w+ \w|\.venv/bin/python )[^`]*)`", text)
    if "<!-- send-action:start -->" in text:
        out.append("python:send-action")
    if "from actionground_ros.core import" in text:
        out.append("python:api")
    return out


def _covering(cmd: str) -> str | None:
    keys = sorted((k for k in COVERED if cmd.startswith(k)), key=len, reverse=True)
    return COVERED[keys[0]] if keys else None


def test_every_readme_command_is_covered():
    cmds = readme_commands()
    assert len(cmds) >= 10
    missing = [c for c in cmds if _covering(c) is None]
    assert not missing, f"README commands without a test (add one to COVERED): {missing}"
    for cmd in cmds:
        where, name = _covering(cmd).split("::")
        path = Path(__file__) if where == "here" else ROOT / "test" / where
        assert re.search(rf"^def {name}\(", path.read_text(), re.M), f"{cmd!r}: {where}::{name} does not exist"


def _block(marker: str) -> str:
    text = README.read_text()
    block = text.split(f"<!-- {marker}:start -->\n")[1].split(f"\n<!-- {marker}:end -->")[0]
    return block[len("```python\n"):-len("\n```")]


def _run(args, timeout=300, **kw):
    out = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=timeout, **kw)
    assert out.returncode == 0, f"{args} failed ({out.returncode}):\n{out.stdout[-3000:]}\n{out.stderr[-3000:]}"
    return out.stdout


def test_python_api_example_runs():
    text = README.read_text()
    code = text.split("## Python API")[1].split("```python\n")[1].split("\n```")[0]
    namespace: dict = {}
    exec(compile(code, "README.md:python-api", "exec"), namespace)
    r = namespace["result"]
    assert r.action.shape == (7,) and np.all(np.isfinite(r.action)) and r.joint_target.shape == (6,)


def test_the_pip_only_deps_are_the_package_requirements():
    # The README's pip line installs what rosdep may not provide: each is a requirement of setup.py.
    line = next(c for c in readme_commands() if c.startswith("pip install "))
    setup = (ROOT / "setup.py").read_text()
    for pkg in line.split()[2:]:
        assert re.search(rf'["\']{re.escape(pkg)}[<>=~!"\' ]', setup), f"{pkg} is not in setup.py"


def test_scripts_test_selects_one_layer():
    out = _run(["scripts/test", "-m", "core", "--collect-only", "-q"])
    files = {line.split("::")[0] for line in out.splitlines() if "::" in line}
    assert "test/core/test_corrector.py" in files and "test/node/test_node.py" not in files


def test_scripts_test_under_load_runs_two_cpu_bound_processes_meanwhile():
    out = subprocess.run(["scripts/test", "--under-load", "-m", "core", "--collect-only", "-q"], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "two CPU-bound processes running" in out.stderr
    files = {line.split("::")[0] for line in out.stdout.splitlines() if "::" in line}
    assert "test/core/test_corrector.py" in files and "test/node/test_node.py" not in files
    pids = [int(p) for p in out.stderr.split("(pids")[1].split(")")[0].split()]
    for pid in pids:  # ended and reaped with the run
        assert not Path(f"/proc/{pid}").exists(), Path(f"/proc/{pid}/status").read_text()[:200]


def test_scripts_demo_runs_episodes_and_writes_the_results(tmp_path):
    # --fast: the same episodes in-process (the DDS demo is test_sim_e2e's).
    out = _run(["scripts/demo", "--fast", "--modes", "baseline,actionground_el", "--episodes", "1",
                "--out", str(tmp_path)])
    assert "baseline" in out and "actionground_el" in out and (tmp_path / "summary.json").is_file()


def test_scripts_bench_prints_the_cost_of_every_mode():
    out = _run(["scripts/bench", "--steps", "30", "--repeats", "1", "--robots", "piper"])
    for mode in ("baseline", "actionground_el", "floor"):
        assert re.search(rf"^\s+{mode}\s+\d", out, re.M), out


@pytest.mark.slow
def test_scripts_bench_node_measures_the_node_against_the_relay():
    out = _run(["scripts/bench_node", "--rates", "200", "--count", "200", "--blocks", "2", "--modes", "baseline"],
               timeout=600)
    assert re.search(r"relay p50 \d+ us, node p50 \d+ us", out), out


@pytest.mark.parametrize("stop", [signal.SIGINT, signal.SIGTERM], ids=["sigint", "sigterm"])
def test_piper_can_bridge_simulated_publishes_joint_states(stop):
    # The README's command with -p simulated:=true (no arm): the bridge configures, activates
    # and publishes joint_states_single from the simulated Piper; Ctrl-C ends it cleanly, and so
    # does SIGTERM (ros2 launch's second signal; the process's own handler, not rclpy's).
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState

    proc = subprocess.Popen([PY, "-m", "actionground_ros.nodes.piper_can_bridge", "--ros-args", "-p", "simulated:=true"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("readme_check", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    got = []
    node.create_subscription(JointState, "joint_states_single", got.append, 10)
    try:
        deadline = time.monotonic() + 30.0
        while len(got) < 5 and time.monotonic() < deadline and proc.poll() is None:
            executor.spin_once(timeout_sec=0.1)
        assert len(got) >= 5, f"no joint_states_single from the bridge (exit {proc.poll()})"
        assert list(got[-1].name[:6]) == [f"joint{i}" for i in range(1, 7)]
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        proc.send_signal(stop)
        out = proc.communicate(timeout=20)[0]
    assert proc.returncode == 0, out[-2000:]
    assert "Traceback" not in out and "Fatal Python error" not in out, out[-2000:]


def test_send_one_action_reaches_the_node():
    # The README's snippet in a process of its own (it calls rclpy.init()), against the node.
    from node_harness import Harness

    code = _block("send-action")
    h = Harness()
    try:
        h.configure_and_activate()
        _run([PY, "-c", code], timeout=60, env=dict(os.environ))
        c = h.node.counters
        assert h.wait_for(lambda: c.received == 1 and c.pending == 0, 10.0), c.as_dict()
        assert c.executed == 1 and not c.rejected, c.as_dict()
    finally:
        h.close()
