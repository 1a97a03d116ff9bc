"""The demo's ROS client: a fourth node that drives the three node processes episode by episode.

Per episode it resets the scene (layout, seed), re-activates actionground_node in the
episode's mode, starts the policy and watches the topics until the bridge reports its
verdict, the policy gives up, or the step budget is spent (:class:`EpisodeJudge`'s rule).

The stand-in speaks the params file's ``action.interface`` (and ``rotation_format``): the
runner starts it with them, and :meth:`RosRunner.set_action_interface` switches both nodes
to another one between episodes. The log's ``raw_action`` is in policy units either way:
an action of another interface is read back into the corrector's canonical goal at the
joint state of its step.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from ..core import Phase
from ..core.interfaces import ActionReader
from ..core.params import build_from_params, load_params
from ..sim.episode import EpisodeJudge, EpisodeLog, EpisodeRecorder
from ..sim.harness import EpisodeSpec, completed_step, episode_metrics
from ..sim.policies import FailureModes
from ..processes import NodeProcesses
from .recorder import RECORDED, RECORDED_POLICY_SERVER, EpisodeBag


def lenient_params_file(folder: Path, robot_name: str = "piper") -> str:
    """config/<robot>.yaml with actionground_node's joint-state watchdogs relaxed (hold after 20
    periods, fault after 1 s, action_timeout 0.5 s), written into ``folder``; returns its path.
    For sim-in-the-loop runs that measure the path, not the watchdogs (those are tested on
    injected clocks): a stall of a loaded machine must not turn an episode into a correct fault."""
    import yaml

    from ..paths import config_path

    cfg = yaml.safe_load(config_path(f"{robot_name}.yaml").read_text())
    cfg["actionground_node"]["ros__parameters"].update(
        joint_state_hold_periods=20, joint_state_fault_timeout=1.0, action_timeout=0.5)
    path = Path(folder) / f"{robot_name}_lenient.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return str(path)


#: The nodes of ``launch/sim_in_the_loop.launch.py`` as the demo starts them without ``launch``:
#: executable -> (module ``ros2 run`` runs, on sim time). test_launch_files checks that the
#: launch file starts exactly these, with use_sim_time where this says so, and that setup.py's
#: console script of each is this module. ``--policy`` swaps the stand-in for policy_client.
SIM_IN_THE_LOOP = {
    "mujoco_bridge": ("actionground_ros.nodes.mujoco_bridge", False),  # the clock's source
    "actionground_node": ("actionground_ros.nodes.actionground_node", True),
    "stand_in_policy": ("actionground_ros.nodes.stand_in_policy", True),
}
POLICY_CLIENT = ("actionground_ros.nodes.policy_client", True)


@dataclass
class _Episode:
    """What the runner collects while one episode runs (callbacks append)."""

    raw: list = field(default_factory=list)  # (sim time, action, object position) per policy action
    debug: list = field(default_factory=list)  # the node's per-step records (raw, refined, status, phase, ...)
    done: list = field(default_factory=list)  # the policy's "done" flag per step
    joint_states: list = field(default_factory=list)  # (stamp [s], arm q) of every joint_states sample


class RosRunner:
    """Drives episodes over DDS (see :mod:`actionground_ros.sim_demo`)."""

    def __init__(self, robot_name: str, params_file: str, out: Path, failures: FailureModes,
                 record: bool = True, real_time_factor: float = 1.0, extra_args: Optional[dict] = None,
                 policy_uri: Optional[str] = None, prompt: Optional[str] = None, camera_rate: float = 20.0,
                 stand_in: str = "expert"):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        from ..core import DynamicsOracle

        self.robot_name = robot_name
        self.params_file = params_file
        self.out = out
        self.failures = failures
        self.record = record
        # A policy server (policy_client) instead of the stand-in: it sees camera images.
        self.policy_uri, self.prompt, self.camera_rate = policy_uri, prompt, float(camera_rate)
        self.policy_node = "policy_client" if policy_uri else "stand_in_policy"
        # The stand-in's policy (expert, learned, learned_chunk: its parameter ``policy``).
        self.stand_in = stand_in
        # Chunks on policy/action_stamped (a server's, or the chunked learned stand-in's): each
        # step's time is its chunk's stamp + offset, and the executed steps skip the replaced rest.
        self.chunked = bool(policy_uri) or stand_in == "learned_chunk"
        self.recorded = {**RECORDED, **(RECORDED_POLICY_SERVER if policy_uri else {})}
        self.real_time_factor = real_time_factor
        self.extra_args = dict(extra_args or {})  # process name -> more --ros-args (e.g. ["-p", "x:=1"])
        robot, config, _ = build_from_params(load_params(params_file))
        self.robot, self.config = robot, config
        self.oracle = DynamicsOracle(robot)
        self._q_full = robot.neutral_q()
        act = config.action
        self.reader = ActionReader(act.interface, act.rotation_format, robot, act.position_scale,
                                   act.rotation_scale, act.policy_period)
        self._pending_interface: Optional[tuple[str, str]] = None
        self.policy_period = config.action.policy_period
        (out / "logs").mkdir(parents=True, exist_ok=True)
        self.procs = NodeProcesses(out / "logs")
        self._rclpy = rclpy
        if not rclpy.ok():
            rclpy.init()
        self.node = rclpy.create_node("sim_demo_runner")
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        from ..nodes.runtime import SpinThread
        self._spin = SpinThread(self.executor, on_error=self._on_spin_error)
        self._clients: dict = {}
        # Written by the subscription callbacks (the executor thread), read by run() / _log()
        # on the main thread once an episode is over.
        self.ep = _Episode()
        self._time: Optional[float] = None  # stamp of the newest joint_states [s]
        self._object = None
        self.bag = EpisodeBag()
        self._spin_error: Optional[BaseException] = None
        self._episode_no = 0
        self._diag: dict = {}

    def _on_spin_error(self, exc: BaseException) -> None:
        self._spin_error = exc  # the main thread reports it

    # ------------------------------------------------------------------ setup
    def start(self) -> None:
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
        from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy, qos_profile_sensor_data
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray
        from geometry_msgs.msg import PoseStamped

        from ..robot_defaults import robot_defaults

        js_topic = robot_defaults(self.robot_name).joint_states_topic
        self.base_frame = robot_defaults(self.robot_name).base_frame
        more = self.extra_args

        def start(executable: str, args: list, spec=None) -> None:
            module, sim_time = spec or SIM_IN_THE_LOOP[executable]
            self.procs.start(executable, module, [*args, *(["-p", "use_sim_time:=true"] if sim_time else []),
                                                  *more.get(executable, ())])

        cameras = ["-p", f"camera_rate:={self.camera_rate}"] if self.policy_uri else []
        start("mujoco_bridge", ["-p", f"robot:={self.robot_name}", "-p", f"real_time_factor:={self.real_time_factor}",
                                "-p", f"node_params_file:={self.params_file}", *cameras])  # the node's armature
        start("actionground_node", ["--params-file", self.params_file])
        scale, period = self.config.action.position_scale, self.config.action.policy_period
        if self.policy_uri:
            prompt = ["-p", f"prompt:={self.prompt}"] if self.prompt else []
            start("policy_client", ["-p", f"robot:={self.robot_name}", "-p", f"server_uri:={self.policy_uri}",
                                    "-p", f"policy_period:={period}", "-p", "autostart:=false", *prompt],
                  POLICY_CLIENT)
        else:
            act, ex = self.config.action, self.config.execution
            start("stand_in_policy", ["-p", f"robot:={self.robot_name}", "-p", f"failures:={self.failures.spec}",
                                      "-p", f"position_scale:={scale}", "-p", f"policy_period:={period}",
                                      "-p", f"rotation_scale:={act.rotation_scale}", "-p", f"ik_damping:={ex.ik_damping}",
                                      "-p", f"action_interface:={act.interface}",
                                      "-p", f"rotation_format:={act.rotation_format}",
                                      "-p", f"policy:={self.stand_in}"])
        reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        n = self.node
        n.create_subscription(JointState, js_topic, self._on_js, qos_profile_sensor_data)
        n.create_subscription(PoseStamped, "scene/object_pose", self._on_object, 10)
        n.create_subscription(Float64MultiArray, "policy/action", self._on_raw, reliable)
        n.create_subscription(DiagnosticStatus, "actionground/debug", self._on_debug, reliable)
        n.create_subscription(DiagnosticStatus, "stand_in_policy/status", self._on_policy_status, reliable)
        from trajectory_msgs.msg import JointTrajectory

        n.create_subscription(JointTrajectory, "policy/action_stamped", self._on_chunk, reliable)
        n.create_subscription(DiagnosticStatus, "mujoco_bridge/episode_result", self._on_result,
                              QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                         durability=DurabilityPolicy.TRANSIENT_LOCAL))
        n.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 10)
        if self.record:
            from rosgraph_msgs.msg import Clock
            from sensor_msgs.msg import CameraInfo, Image

            classes = {c.__name__: c for c in (Float64MultiArray, JointState, DiagnosticStatus, PoseStamped, Clock,
                                               DiagnosticArray, JointTrajectory, Image, CameraInfo)}
            for topic, msgtype in self.recorded.items():
                cls = classes[msgtype.rsplit("/", 1)[1]]
                best_effort = topic.startswith(("scene", "camera"))
                n.create_subscription(cls, topic, lambda data, t=topic: self._on_raw_bytes(t, data),
                                      qos_profile_sensor_data if best_effort else reliable, raw=True)
        self._spin.start()
        self._wait_services()

    def _client(self, srv_type, name):
        key = (srv_type, name)
        if key not in self._clients:
            self._clients[key] = self.node.create_client(srv_type, name)
        return self._clients[key]

    def _wait_for_service(self, srv_type, name, deadline: float, timeout: float):
        cli = self._client(srv_type, name)
        while not cli.wait_for_service(timeout_sec=0.2):
            self.procs.check()
            if time.monotonic() > deadline:
                raise RuntimeError(f"service {name} not available after {timeout} s (see {self.out}/logs)")
        return cli

    def _check(self) -> None:
        self.procs.check()
        if self._spin_error is not None:
            raise RuntimeError(f"the runner's executor stopped: {self._spin_error!r}")

    def _call(self, srv_type, name, request=None, timeout=10.0):
        self._check()
        deadline = time.monotonic() + timeout
        cli = self._wait_for_service(srv_type, name, deadline, timeout)
        future = cli.call_async(request if request is not None else srv_type.Request())
        while not future.done():
            if time.monotonic() > deadline:
                raise RuntimeError(f"service {name} did not answer within {timeout} s")
            time.sleep(0.005)
        return future.result()

    def _wait_services(self) -> None:
        from lifecycle_msgs.srv import GetState
        from std_srvs.srv import Trigger

        deadline = time.monotonic() + 60.0
        for name in ("mujoco_bridge/reset", f"{self.policy_node}/reset"):
            self._wait_for_service(Trigger, name, deadline, 60.0)
        deadline = time.monotonic() + 60.0
        while True:  # actionground_node configures and activates itself once joint_states flow
            try:
                # Short attempts: a request sent as the server is discovered, before its reply
                # writer is matched, is never answered (rclpy), and get_state is harmless to repeat.
                state = self._call(GetState, "actionground_node/get_state", timeout=2.0).current_state.label
            except RuntimeError:
                if time.monotonic() > deadline:
                    raise
                self.procs.check()
                continue
            if state == "active":
                return
            if time.monotonic() > deadline:
                raise RuntimeError(f"actionground_node did not become active (state {state}); "
                                   f"see {self.out}/logs/actionground_node.log")
            time.sleep(0.2)

    def _set_params(self, node: str, **values) -> None:
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        req = SetParameters.Request()
        req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        res = self._call(SetParameters, f"{node}/set_parameters", req)
        bad = [r.reason for r in res.results if not r.successful]
        if bad:
            raise RuntimeError(f"{node}: setting {values} refused: {bad}")

    def _transition(self, transition_id: int) -> None:
        from lifecycle_msgs.srv import ChangeState

        req = ChangeState.Request()
        req.transition.id = transition_id
        if not self._call(ChangeState, "actionground_node/change_state", req, timeout=20.0).success:
            raise RuntimeError(f"actionground_node refused lifecycle transition {transition_id}; "
                               f"see {self.out}/logs/actionground_node.log")

    # ------------------------------------------------------------------ callbacks (store only)
    def _on_js(self, msg) -> None:
        from msg_adapters import AdapterError, joint_state_sample

        try:
            s = joint_state_sample(msg, self.robot.arm_joint_names)
        except AdapterError:
            return
        self._time = s.stamp
        self.ep.joint_states.append((s.stamp, s.position))

    def _on_object(self, msg) -> None:
        from msg_adapters import AdapterError, point_from_pose

        try:
            self._object = point_from_pose(msg, self.base_frame)[1]
        except AdapterError:
            pass

    def _on_raw(self, msg) -> None:
        """A policy step: the action, when it came (sim time) and where the object was."""
        from msg_adapters import AdapterError, action_chunk_from_array

        try:
            action = action_chunk_from_array(msg, self.reader.size)[0]
        except AdapterError:
            return  # the node rejects it too (counted there)
        if self.ep.joint_states and self._object is not None:  # the TCP is found from them in _log
            self.ep.raw.append((self._time, action, self._object.copy()))

    def _on_chunk(self, msg) -> None:
        """A policy server's chunk (policy_client): each step with the sim time it is due at."""
        from msg_adapters import AdapterError, action_chunk_from_trajectory

        try:
            stamp, _, actions, offsets = action_chunk_from_trajectory(msg)
        except AdapterError:
            return
        if self.ep.joint_states and self._object is not None:
            for action, dt in zip(actions, offsets):
                self.ep.raw.append((stamp + float(dt), action, self._object.copy()))

    def _on_debug(self, msg) -> None:
        from msg_adapters import status_values

        self.ep.debug.append(status_values(msg))

    def _on_policy_status(self, msg) -> None:
        from msg_adapters import status_values

        self.ep.done.append(status_values(msg).get("done") == "True")

    def _on_result(self, msg) -> None:
        from msg_adapters import status_values

        self._last_result = status_values(msg)

    def _result(self) -> Optional[dict]:
        """The bridge's verdict on the current episode, if it has given one."""
        r = getattr(self, "_last_result", None)
        if r is None or r.get("episode") != float(self._episode_no):
            return None  # none yet, or the latched one of an earlier episode
        return r

    def _on_diagnostics(self, msg) -> None:
        from msg_adapters import status_values

        for st in msg.status:
            self._diag[st.name] = (time.monotonic(), status_values(st))

    def _on_raw_bytes(self, topic: str, data: bytes) -> None:
        self.bag.write(topic, data)

    # ------------------------------------------------------------------ episodes
    def set_action_interface(self, interface: str, rotation_format: str = "rotvec") -> None:
        """Speak ``interface`` from the next episode on: :meth:`start_episode` sets it on
        actionground_node (``action.interface``, ``rotation_format``: while it is inactive, the
        only time it may change) and on the stand-in (applied at its ``~/reset``)."""
        from ..core.config import ACTION_INTERFACES, ROTATION_FORMATS

        if interface not in ACTION_INTERFACES or rotation_format not in ROTATION_FORMATS:
            raise ValueError(f"action interface {interface!r} / rotation_format {rotation_format!r}: choose from "
                             f"{list(ACTION_INTERFACES)} / {list(ROTATION_FORMATS)}")
        if self.policy_uri:
            raise ValueError("set_action_interface: the stand-in's; a policy server speaks its own")
        self._pending_interface = (interface, rotation_format)

    def start_episode(self, spec: EpisodeSpec, record: bool = False) -> Optional[Path]:
        """Reset the scene and the nodes for ``spec`` and start the policy (the first half of
        :meth:`run`; the fault-injection campaign drives the episode from here). Returns the
        bag being recorded, if any."""
        from lifecycle_msgs.msg import Transition
        from std_srvs.srv import Trigger

        self.procs.check()
        self._call(Trigger, f"{self.policy_node}/stop")
        self._transition(Transition.TRANSITION_DEACTIVATE)  # smooth halt, then nothing commands the arm
        self._set_params("mujoco_bridge", layout=spec.layout, seed=spec.seed)
        reset = self._call(Trigger, "mujoco_bridge/reset")
        if not reset.success:
            raise RuntimeError(f"mujoco_bridge refused the reset: {reset.message}")
        self._episode_no = int(json.loads(reset.message)["episode"])
        self._set_params("actionground_node", mode=spec.mode)
        if self._pending_interface is not None:
            interface, fmt = self._pending_interface
            self._set_params("actionground_node", **{"action.interface": interface, "action.rotation_format": fmt})
            self._set_params("stand_in_policy", action_interface=interface, rotation_format=fmt)
            self.config = self.config.replace(**{"action.interface": interface, "action.rotation_format": fmt})
            act = self.config.action
            self.reader = ActionReader(interface, fmt, self.robot, act.position_scale, act.rotation_scale,
                                           act.policy_period)
            self._pending_interface = None
        if not self.policy_uri:
            self._set_params("stand_in_policy", seed=spec.seed)
        self._call(Trigger, f"{self.policy_node}/reset")
        time.sleep(0.1)  # joint_states of the new start pose reach the node
        self._transition(Transition.TRANSITION_ACTIVATE)  # first command = the measured start pose
        self._call(Trigger, "actionground_node/reset")
        bag_path = None
        if record:
            bag_path = self.out / "bags" / f"{spec.mode}_T{spec.layout}_seed{spec.seed}"
            self.bag.open(bag_path, self.recorded)
        self.ep = _Episode()
        self._call(Trigger, f"{self.policy_node}/start")
        return bag_path

    def run(self, spec: EpisodeSpec, record: bool) -> EpisodeLog:
        from std_srvs.srv import Trigger

        bag_path = self.start_episode(spec, record)
        wall0 = time.monotonic()
        # The episode ends by EpisodeJudge's rule: the bridge judges the scene (held success,
        # object dropped) and publishes its verdict; policy progress and the step budget here.
        judge = EpisodeJudge(spec.max_steps)
        deadline = time.monotonic() + (spec.max_steps * self.policy_period / self.real_time_factor) * 3 + 10.0
        seen_done = 0
        while not judge.over:
            time.sleep(0.01)
            self._check()
            result = self._result()
            if result is not None:
                judge.end(result.get("success") == "True", str(result["reason"]), result.get("success_since"))
                break
            while seen_done < len(self.ep.done):
                seen_done += 1
                judge.policy_step(seen_done, self.ep.done[seen_done - 1])
            if self.policy_uri:  # a policy server says nothing of being done: steps the node executed
                judge.policy_step(len(self.ep.debug), False)
            if time.monotonic() > deadline:
                judge.end(False, "wall_clock_timeout")
        self._call(Trigger, f"{self.policy_node}/stop")
        wall = time.monotonic() - wall0
        time.sleep(0.1)  # the last debug messages arrive
        status = json.loads(self._call(Trigger, "mujoco_bridge/status").message)
        self.bag.close()
        log = self._log(spec, status, judge, bag_path)
        if log.steps > 1:  # simulated seconds per wall second while the policy ran
            log.metrics["real_time_factor"] = float((log.t[-1] - log.t[0]) / max(wall, 1e-9))
        return log

    def _label(self) -> str:
        """The stand-in's label as the harness's policies give it (``noise0.2``, ``learned+noise0.2``)."""
        f = self.failures.label
        return f if self.stand_in == "expert" else (self.stand_in if f == "expert" else f"{self.stand_in}+{f}")

    def _log(self, spec: EpisodeSpec, status: dict, judge: EpisodeJudge, bag_path: Optional[Path]) -> EpisodeLog:
        """The episode's log: one row per policy action the node refined.

        The node's debug record of each step carries the raw action it refined; it is matched
        to the runner's record of the same action (what the policy saw) in order, so an action
        the node rejected before refining it (inactive, stale state, ...) leaves no row and is
        counted in ``unmatched_actions`` instead of shifting every later row.
        """
        ep = self.ep
        scale = self.config.action.position_scale
        rec = EpisodeRecorder(robot=self.robot.name, mode=spec.mode, layout=spec.layout, seed=spec.seed,
                              policy=f"policy server {self.policy_uri}" if self.policy_uri else self._label(),
                              policy_period=self.policy_period)
        # The TCP of step k from the bridge's joint_states at sim time t0 + k * policy_period
        # (the policy acts on a sim-time timer, one action per period), not at the moment this
        # runner happened to receive the action: on a loaded machine that moment jitters, and
        # jitter sampled as motion reads as jerk.
        # (every raw record has a joint_states sample before it: see _on_raw)
        joint_states = list(ep.joint_states)  # the callbacks keep appending to ep's
        js_t = np.array([t for t, _ in joint_states])
        t0 = ep.raw[0][0] if ep.raw else 0.0

        def tcp_at(k: int) -> np.ndarray:
            # A server's chunk steps carry the sim time they are due at (their chunk's stamp +
            # offset); a chunk replaced part-way leaves steps never executed, so k is no count.
            t_k = ep.raw[k][0] if self.chunked else t0 + k * self.policy_period
            n = max(0, int(np.searchsorted(js_t, t_k + 1e-9, side="right")) - 1)
            self._q_full[self.robot.arm_q_index] = joint_states[n][1]
            return self.oracle.fk(self._q_full).translation.copy()

        reader = self.reader

        def in_policy_units(raw: np.ndarray) -> np.ndarray:
            """An action of another interface as the canonical goal (policy units) at the joint
            state tcp_at just read (the node's own reading used the state of its own step)."""
            if reader.interface == "ee_delta_normalized":
                return raw
            pose = self.oracle.fk(self._q_full)
            q_arm = self._q_full[self.robot.arm_q_index]
            out = reader.canonical(raw, pose.translation, pose.rotation, self._q_full.copy(),
                                   reader.joint_target(raw, q_arm))
            return np.zeros(7) if out is None else out

        i, unmatched_debug, step_times = 0, 0, []
        # A server's chunks overlap (the rest of each is replaced by the next): the executed step
        # may lie a chunk further on than the last one matched.
        window = 40 if self.chunked else 10
        for dbg in ep.debug:
            raw_seen = dbg.get("raw_action")
            if not isinstance(raw_seen, np.ndarray) or raw_seen.shape != (reader.size,):
                unmatched_debug += 1
                continue
            for j in range(i, min(i + window, len(ep.raw))):
                if np.allclose(ep.raw[j][1], raw_seen, rtol=1e-5, atol=1e-6):  # 6 digits in the record
                    break
            else:
                unmatched_debug += 1
                continue
            t, raw, obj = ep.raw[j]
            tcp = tcp_at(j)
            raw = in_policy_units(raw)
            i = j + 1
            refined = dbg.get("refined_action")
            refined = refined if isinstance(refined, np.ndarray) and refined.shape == (7,) else np.zeros(7)
            phase, residual = dbg.get("phase"), dbg.get("residual_norm")
            rec.add(t=t, raw_action=raw, refined_action=refined, tcp=tcp, tcp_raw_goal=tcp + scale * raw[:3],
                    tcp_refined_goal=tcp + scale * refined[:3],
                    phase=int(Phase[phase.upper()]) if isinstance(phase, str) and phase.upper() in Phase.__members__ else -1,
                    residual_norm=residual if isinstance(residual, float) else np.nan,
                    overhead_us=dbg.get("compute_time_us") if isinstance(dbg.get("compute_time_us"), float) else np.nan,
                    object_position=obj)
            step_times.append(t)
        success = judge.success
        log = rec.finish(target_position=np.array(status["target_position"]), success=success,
                         completed_step=completed_step(step_times, judge.success_since) if success else None)
        if log.steps:
            log.object_position[-1] = status["object_position"]
        log.metrics = episode_metrics(log, success, spec.max_steps)
        log.metrics["placement_error"] = status["placement_error"]
        log.metrics["sim_warnings"] = float(status["warnings"])
        log.metrics["unmatched_actions"] = float(len(ep.raw) - log.steps)
        log.metrics["unmatched_debug"] = float(unmatched_debug)
        log.metrics["end"] = judge.reason
        if bag_path is not None:
            log.metrics["bag"] = str(bag_path)
            log.metrics["bag_write_errors"] = float(self.bag.errors)
        return log

    def node_counters(self, timeout: float = 3.0) -> dict:
        """actionground_node's counters from a /diagnostics message published after this call
        (the node publishes every diagnostics_period, 1 s): the final count, not a stale one."""
        asked = time.monotonic()
        deadline = asked + timeout
        while time.monotonic() < deadline:
            for name, (t, values) in list(self._diag.items()):
                if name.startswith("actionground_node") and t > asked:
                    return values
            time.sleep(0.02)
        return {}

    def close(self) -> None:
        self.procs.stop()
        # Out of spin before the node and the context go: a spin thread still inside rcl when
        # the interpreter exits aborts the process ("terminate called without an active
        # exception", exit 134).
        self._spin.stop(timeout=5.0)
        self.node.destroy_node()
        self._rclpy.try_shutdown()
