"""`colcon build`, then `ros2 run actionground_ros actionground_node` as ROS 2 does it, without a ROS install.

The package is built with colcon into a temporary install (isolated layout), the
executable is found through the ament index exactly as ``ros2 run`` finds it
(``get_package_prefix`` over ``AMENT_PREFIX_PATH``, then ``<prefix>/lib/<package>``)
and started as a subprocess on the installed params file, with the *installed*
package first on PYTHONPATH. This test process plays robot, scene and policy over
DDS (loopback only, a ROS domain of its own: conftest.py; the child inherits it).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

# rclpy's message import pulls lark, which imports the deprecated sre_parse (not ours).
pytestmark = pytest.mark.filterwarnings("ignore:module 'sre_:DeprecationWarning")

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("colcon_core")
pytest.importorskip("colcon_ros")
from ament_index_python.packages import get_package_prefix, get_package_share_directory  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
PKG = "actionground_ros"
EXE = "actionground_node"

JOINTS = [f"joint{i}" for i in range(1, 9)]
Q = [0.0, 1.3, -0.9, 0.0, 1.0, 0.0, 0.02, -0.02]
ACTION = [0.2, 0.5, -0.3, 0.0, 0.0, 0.0, -1.0]
BAD_PARAMS = ("mode", "action_timeout", "blend.cap", "phase.grasp_radius", "joint_state_priod")
# What rclpy's MultiThreadedExecutor may print on Ctrl-C (tasks of its worker threads that ran
# into the shut-down context); reproduced with a bare rclpy node, not the package's doing.
RCLPY_SHUTDOWN_NOISE = "The following exception was never retrieved:"


# ---------------------------------------------------------------------------- build + ament lookup
@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """colcon build once per module; the executable and share folder found as `ros2 run` does."""
    ws = tmp_path_factory.mktemp("colcon_ws")
    cmd = [sys.executable, "-m", "colcon", "--log-base", str(ws / "log"), "build",
           "--paths", str(ROOT),  # this colcon has no --packages-select: point it at the one package
           "--build-base", str(ws / "build"), "--install-base", str(ws / "install"),
           "--event-handlers", "console_direct-"]
    before = {d: (ROOT / d).exists() for d in ("build", "install", "log")}
    t0 = time.monotonic()
    out = subprocess.run(cmd, cwd=ws, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, f"colcon build failed:\n{out.stdout}\n{out.stderr}"
    assert f"Finished <<< {PKG}" in out.stdout, out.stdout
    build_s = time.monotonic() - t0
    assert {d: (ROOT / d).exists() for d in before} == before, "colcon wrote into the repository"

    install = ws / "install"
    # Isolated layout (colcon's default): one prefix per package; --merge-install would be install/ itself.
    candidates = [install / PKG, install]
    markers = [c / "share" / "ament_index" / "resource_index" / "packages" / PKG for c in candidates]
    assert any(m.is_file() for m in markers), f"no ament index marker under {install}"

    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("AMENT_PREFIX_PATH", os.pathsep.join(str(c) for c in candidates if c.is_dir()))
        prefix = Path(get_package_prefix(PKG))
        share = Path(get_package_share_directory(PKG))
    assert prefix.is_relative_to(install), prefix
    exe = prefix / "lib" / PKG / EXE  # ros2run: os.path.join(get_package_prefix(pkg), 'lib', pkg)
    assert exe.is_file() and os.access(exe, os.X_OK), exe
    site = prefix / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}" / "site-packages"
    assert (site / PKG / "nodes" / "actionground_node.py").is_file()

    env = dict(os.environ)  # ROS_DOMAIN_ID and ROS_AUTOMATIC_DISCOVERY_RANGE from conftest.py
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST" and env.get("ROS_DOMAIN_ID")
    env["AMENT_PREFIX_PATH"] = os.pathsep.join([str(prefix)] + [p for p in env.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p])
    env["PYTHONPATH"] = os.pathsep.join([str(site)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    env["PYTHONUNBUFFERED"] = "1"
    env["ROS_LOG_DIR"] = str(ws / "ros_log")
    env["RCUTILS_COLORIZED_OUTPUT"] = "0"
    return dict(prefix=prefix, share=share, exe=exe, site=site, env=env, build_s=build_s, ws=ws)


def test_colcon_installs_where_ros2_run_and_get_package_share_directory_look(installed):
    share = installed["share"]
    for name in ("piper.yaml", "panda.yaml", "broken_example.yaml"):
        assert (share / "config" / name).is_file(), name
    assert (share / "package.xml").is_file()
    for launch in sorted((ROOT / "launch").glob("*.py")):
        assert (share / "launch" / launch.name).is_file(), launch.name
    assert (installed["prefix"] / "lib" / PKG / "core_demo").is_file()
    # The child imports the installed copy, not the repository (editable install) one.
    out = subprocess.run([sys.executable, "-c", "import actionground_ros, msg_adapters; "
                          "print(actionground_ros.__file__); print(msg_adapters.__file__)"],
                         env=installed["env"], cwd=installed["ws"], capture_output=True, text=True, timeout=60,
                         check=True)
    for line in out.stdout.split():
        assert Path(line).is_relative_to(installed["site"]), line


# ---------------------------------------------------------------------------- the robot/scene/policy side
class Peer:
    """A node in this process, in a context of its own (no signal handlers: pytest keeps Ctrl-C)."""

    def __init__(self, name: str):
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(name, context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)

    def _spin(self):
        try:
            self.executor.spin()
        except Exception:  # shutdown while spinning
            pass

    def start(self):
        self._thread.start()

    def close(self):
        self.executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)
        self._thread.join(timeout=2.0)


class Robot(Peer):
    """Plays the Piper driver (joint_states_single at 200 Hz) and the scene; records the node's outputs."""

    def __init__(self):
        super().__init__("ag_test_robot")
        from geometry_msgs.msg import PoseStamped
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        n = self.node
        self.pub_js = n.create_publisher(JointState, "joint_states_single", 10)
        self.pub_obj = n.create_publisher(PoseStamped, "scene/object_pose", 10)
        self.pub_tgt = n.create_publisher(PoseStamped, "scene/target_pose", 10)
        self.pub_action = n.create_publisher(Float64MultiArray, "policy/action", 10)
        self.commands, self.refined = [], []
        self._lock = threading.Lock()
        n.create_subscription(JointState, "actionground/joint_command", self._on_command, 100)
        n.create_subscription(Float64MultiArray, "actionground/refined_action", self._on_refined, 100)
        self.publishing = threading.Event()
        self.acting = threading.Event()
        n.create_timer(0.005, self._tick_state)
        n.create_timer(0.05, self._tick_policy)
        self._JointState, self._PoseStamped, self._Array = JointState, PoseStamped, Float64MultiArray

    def _on_command(self, msg):
        with self._lock:
            self.commands.append((list(msg.name), list(msg.position)))

    def _on_refined(self, msg):
        with self._lock:
            self.refined.append(list(msg.data))

    def _pose(self, xyz, stamp):
        p = self._PoseStamped()
        p.header.stamp, p.header.frame_id = stamp, "base_link"
        p.pose.position.x, p.pose.position.y, p.pose.position.z = xyz
        p.pose.orientation.w = 1.0
        return p

    def _tick_state(self):
        if not self.publishing.is_set():
            return
        stamp = self.node.get_clock().now().to_msg()
        js = self._JointState()
        js.header.stamp = stamp
        js.name, js.position = JOINTS, Q
        js.velocity, js.effort = [0.0] * len(JOINTS), [0.0] * len(JOINTS)
        self.pub_js.publish(js)

    def _tick_policy(self):
        if not self.publishing.is_set():
            return
        stamp = self.node.get_clock().now().to_msg()
        self.pub_obj.publish(self._pose((0.30, 0.05, 0.0), stamp))
        self.pub_tgt.publish(self._pose((0.25, -0.15, 0.0), stamp))
        if self.acting.is_set():
            self.pub_action.publish(self._Array(data=ACTION))

    def snapshot(self):
        with self._lock:
            return list(self.commands), list(self.refined)


def wait_for(pred, timeout: float, step: float = 0.02) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(step)
    return bool(pred())


class NodeProcess:
    """`ros2 run actionground_ros actionground_node --ros-args --params-file <file>`, output to files."""

    def __init__(self, installed, params_file: Path, tag: str, extra=()):
        self.out_path = installed["ws"] / f"{tag}.stdout"
        self.err_path = installed["ws"] / f"{tag}.stderr"
        self._out, self._err = open(self.out_path, "w"), open(self.err_path, "w")
        self.proc = subprocess.Popen([str(installed["exe"]), "--ros-args", "--params-file", str(params_file), *extra],
                                     env=installed["env"], stdout=self._out, stderr=self._err,
                                     stdin=subprocess.DEVNULL, cwd=installed["ws"])

    def output(self) -> str:
        return self.out_path.read_text() + self.err_path.read_text()

    def interrupt(self, timeout: float = 5.0):
        """SIGINT (Ctrl-C); returns (return code, seconds to exit)."""
        t0 = time.monotonic()
        self.proc.send_signal(signal.SIGINT)
        try:
            rc = self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            rc = None
        return rc, time.monotonic() - t0

    def unexpected_stderr(self) -> list[str]:
        """stderr lines that are neither ROS log lines nor rclpy's known shutdown notices."""
        return [ln for ln in self.err_path.read_text().splitlines()
                if ln.strip() and not ln.startswith(("[INFO]", "[WARN]", "[ERROR]", "[DEBUG]", "  - "))
                and not ln.startswith(RCLPY_SHUTDOWN_NOISE)]

    def kill(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=5)
        self._out.close()
        self._err.close()


@pytest.fixture
def robot():
    r = Robot()
    r.start()
    yield r
    r.close()


def test_ros2_run_streams_from_the_measured_position_refines_actions_and_stops_on_sigint(installed, robot):
    params = installed["share"] / "config" / "piper.yaml"
    # The installed config, with the joint-state watchdogs relaxed: this test's fake robot is a
    # Python thread of the test process, which a loaded CI machine can stall past the Piper's
    # 50 ms fault timeout (the watchdogs themselves are tested in test_node.py).
    lenient = ["-p", "joint_state_hold_periods:=20", "-p", "joint_state_fault_timeout:=1.0", "-p", "action_timeout:=1.0"]
    node = NodeProcess(installed, params, "piper", lenient)
    try:
        # Configured: its publishers exist and match ours (then the first command cannot be missed).
        sub_cmd = [s for s in robot.node.subscriptions if s.topic_name.endswith("actionground/joint_command")][0]
        assert wait_for(lambda: sub_cmd.get_publisher_count() > 0 or node.proc.poll() is not None, 30), \
            f"never configured:\n{node.output()}"
        assert node.proc.poll() is None, f"exited early ({node.proc.returncode}):\n{node.output()}"
        robot.publishing.set()
        assert wait_for(lambda: len(robot.snapshot()[0]) >= 20, 10), f"no joint commands:\n{node.output()}"
        commands, _ = robot.snapshot()
        names, first = commands[0]
        assert names[:6] == JOINTS[:6]
        assert len(first) >= 6
        for j in range(6):
            assert abs(first[j] - Q[j]) <= 1e-6, (j, first, Q)
        # Holding without actions: still the measured position.
        for _, pos in commands[:20]:
            assert max(abs(pos[j] - Q[j]) for j in range(6)) <= 1e-6

        robot.acting.set()
        assert wait_for(lambda: len(robot.snapshot()[1]) >= 3, 10), f"no refined action:\n{node.output()}"
        robot.acting.clear()
        _, refined = robot.snapshot()
        for a in refined:
            assert len(a) == 7 and all(x == x and abs(x) < 10 for x in a), a
        # The capped blend keeps the policy's action dominant (95 %).
        assert refined[0][0] > 0.1 and refined[0][1] > 0.25, refined[0]
        n_before = len(robot.snapshot()[0])
        assert wait_for(lambda: len(robot.snapshot()[0]) > n_before + 10, 5)
        assert "configured: robot piper" in node.output() and "active: streaming" in node.output()

        rc, dt = node.interrupt(timeout=5.0)
        err = node.err_path.read_text()
        assert rc is not None, f"still running 5 s after SIGINT:\n{node.output()}"
        assert rc == 0, f"exit code {rc} after SIGINT (0 is a clean rclpy shutdown):\n{err}"
        assert "Traceback" not in err, err
        assert node.unexpected_stderr() == [], err
        assert "FAULT" not in node.output(), node.output()
        assert dt < 5.0
    finally:
        node.kill()


def test_broken_params_file_is_refused_naming_every_problem_and_never_activates(installed, robot):
    params = installed["share"] / "config" / "broken_example.yaml"
    assert params.is_file()
    node = NodeProcess(installed, params, "broken")
    try:
        robot.publishing.set()  # joint states are there: only the configuration keeps it from activating
        assert wait_for(lambda: "configuration refused" in node.output() or node.proc.poll() is not None, 30), \
            f"no configuration error logged:\n{node.output()}"
        time.sleep(0.3)
        text = node.output()
        block = text.split("configuration refused", 1)[1] if "configuration refused" in text else text
        issue_lines = [ln.strip() for ln in block.splitlines() if ln.strip().startswith("- ")]
        for name in BAD_PARAMS:
            assert any(ln.startswith(f"- {name} =") for ln in issue_lines), f"{name} not named:\n{text}"
        # Autostart would have tried to activate after 1 s: give it 2.5 s.
        time.sleep(2.5)
        assert node.proc.poll() is None, f"the node should stay up (unconfigured), exited:\n{text}"
        commands, refined = robot.snapshot()
        assert commands == [] and refined == []
        assert robot.node.count_publishers("actionground/joint_command") == 0
        assert "active: streaming" not in node.output()
        rc, _ = node.interrupt(timeout=5.0)
        assert rc == 0, f"exit code {rc}:\n{node.err_path.read_text()}"
        assert "Traceback" not in node.err_path.read_text()
        assert node.unexpected_stderr() == [], node.err_path.read_text()
    finally:
        node.kill()


def test_ros2_run_mujoco_bridge_and_stand_in_policy(installed):
    """The sim executables as `ros2 run actionground_ros <exe>` starts them: the bridge
    publishes /clock and joint_states, the policy answers its services, policy_client connects
    to a policy server (test/support/policy_server.py); all stop on SIGINT."""
    pytest.importorskip("mujoco")
    pytest.importorskip("websockets")
    from policy_server import PolicyServer, ScriptedPolicy
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rosgraph_msgs.msg import Clock
    from std_srvs.srv import Trigger

    from actionground_ros.processes import NodeProcess as Launched

    lib = installed["prefix"] / "lib" / PKG
    procs = []
    server = PolicyServer(ScriptedPolicy())
    ctx = Context()
    rclpy.init(context=ctx)
    peer = rclpy.create_node("ros2_run_sim_peer", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(peer)
    try:
        for exe, args in (("mujoco_bridge", []), ("stand_in_policy", ["-p", "use_sim_time:=true"]),
                          ("policy_client", ["-p", f"server_uri:={server.uri}", "-p", "use_sim_time:=true"])):
            path = lib / exe
            assert path.is_file() and os.access(path, os.X_OK), path
            procs.append(Launched(exe, [str(path), "--ros-args", *args], installed["ws"], env=installed["env"]))
        clocks = []
        peer.create_subscription(Clock, "/clock", clocks.append, 10)
        cli = peer.create_client(Trigger, "stand_in_policy/start")
        deadline = time.monotonic() + 30
        stand_in = procs[1]
        # (the banner is logged just after the services are made: wait for it too, not only
        # for the service to be discovered)
        while ((len(clocks) < 20 or not cli.service_is_ready() or server.connections < 1
                or "STAND-IN policy (not a VLA)" not in stand_in.log_path.read_text())
               and time.monotonic() < deadline):
            executor.spin_once(timeout_sec=0.05)
        logs = {p.name: p.log_path.read_text() for p in procs}
        assert len(clocks) >= 20, logs
        assert cli.service_is_ready(), logs
        assert "STAND-IN policy (not a VLA)" in logs["stand_in_policy"]
        assert server.connections >= 1, logs["policy_client"]
    finally:
        for p in procs:  # the package's launcher: Ctrl-C to all, then each waited for (killed after 10 s)
            p.interrupt()
        codes = {p.name: p.wait(10.0) for p in procs}
        executor.shutdown()
        peer.destroy_node()
        rclpy.shutdown(context=ctx)
        server.stop()
    assert codes == {"mujoco_bridge": 0, "stand_in_policy": 0, "policy_client": 0}, (codes, {
        exe: (installed["ws"] / f"{exe}.log").read_text()[-2000:] for exe in codes})
