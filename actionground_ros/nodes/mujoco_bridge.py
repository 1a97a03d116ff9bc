"""mujoco_bridge: the MuJoCo pick-and-place scene as a ROS 2 robot.

It stands where a robot driver stands: it takes joint position commands
(``sensor_msgs/JointState`` by joint name, what actionground_node streams)
and publishes ``joint_states`` with the actuator effort, the object and
target poses (``geometry_msgs/PoseStamped`` in the robot base frame) and
``/clock``, so the other nodes run with ``use_sim_time:=true``. Physics runs
on its own thread in real time (``real_time_factor``), stepping
``robot period`` per cycle; commands are stored by their callback and read
by the physics thread.

Episodes: set ``layout`` and ``seed`` (parameters), call ``~/reset``
(std_srvs/Trigger): the arm, object and plate are placed, velocities zero,
the held command = the start position. The verdict follows
:class:`~actionground_ros.sim.episode.EpisodeJudge` (the fast harness's rule):
success once the object has rested on the plate, released, for
``success_hold_time``; failure when it drops off the table. It is published
once per episode on ``~/episode_result`` (diagnostic_msgs/DiagnosticStatus,
latched); ``~/status`` (Trigger) answers the current state as JSON at any time.

Cameras (off by default: ``camera_rate:=0``): with ``camera_rate`` > 0 the scene's
``front`` (agentview-like) and ``wrist`` cameras are rendered offscreen on the CPU
(:mod:`actionground_ros.sim.cameras`: ``MUJOCO_GL=egl`` with Mesa) every
``1 / camera_rate`` simulated seconds and published as ``sensor_msgs/Image`` (rgb8) on
``camera/<name>/image_raw`` with ``sensor_msgs/CameraInfo`` on ``camera/<name>/camera_info``,
stamped with the sim time of the state they show (frame ``<name>_camera_optical_frame``).
A render thread draws from a snapshot of the joint positions, so physics never waits for
the GL; a frame whose turn comes while the last one is still drawn is skipped (counted).
Sim time (``/clock`` and every stamp) keeps running across resets, so stamps
never go back.

    ros2 run actionground_ros mujoco_bridge --ros-args -p robot:=piper -p layout:=3
"""

from __future__ import annotations

import json
import os
import threading
import time
from typing import Optional

import numpy as np
import rclpy
from rclpy._rclpy_pybind11 import RCLError
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from actionground_ros.core import CommandMonitor, ConfigError, ConfigIssue, RobotModel
from actionground_ros.core.params import build_from_params, load_params
from actionground_ros.paths import config_path
from actionground_ros.robot_defaults import BUILTIN_ROBOTS, robot_defaults
from msg_adapters import (AdapterError, camera_info, diagnostic_status, image_rgb8, joint_state_sample,
                          measured_joint_state, pose_stamped, stamp_to_sec, time_from_sec)

from .parameters import NodeParam, declare_params
from .runtime import run

BRIDGE_PARAMS = (
    NodeParam("robot", "piper", "built-in robot: piper or panda (the corrector's own description)", read_only=True,
              choices=BUILTIN_ROBOTS),
    NodeParam("layout", 0, "layout of the next ~/reset (LIBERO-Spatial-like T0..T9)", "", 0, 9),
    NodeParam("seed", 0, "seed of the next ~/reset (object and plate jitter)", "", 0, 2 ** 31 - 1),
    NodeParam("physics_dt", 0.0, "physics time step; must divide the robot period (0: 0.001)", "s", 0.0, 0.002, read_only=True),
    NodeParam("actuator", "position", "position (position actuators) or torque (joint impedance law in the sim)", read_only=True,
              choices=("position", "torque")),
    NodeParam("real_time_factor", 1.0, "simulated seconds per wall second (DDS and the nodes must keep up)", "", 0.05, 10.0, read_only=True),
    NodeParam("joint_command_topic", "actionground/joint_command", "joint position commands in: sensor_msgs/JointState by name", read_only=True),
    NodeParam("joint_states_topic", "", "joint_states out (empty: the robot config's, joint_states_single for the Piper)", read_only=True),
    NodeParam("object_pose_topic", "scene/object_pose", "object pose out: geometry_msgs/PoseStamped, base frame", read_only=True),
    NodeParam("target_pose_topic", "scene/target_pose", "plate (placement target) pose out: geometry_msgs/PoseStamped", read_only=True),
    NodeParam("base_frame", "", "frame_id of the poses (empty: base_link for the Piper, panda_link0 for the Panda)", read_only=True),
    NodeParam("pose_decimation", 4, "publish the poses every N robot periods", "", 1, 1000, read_only=True),
    NodeParam("success_hold_time", 0.3, "success must hold this long before it is published", "s", 0.0, 10.0),
    NodeParam("viewer", False, "open the MuJoCo viewer (needs a display)", read_only=True),
    NodeParam("camera_rate", 0.0, "camera images per simulated second (0: no cameras); each frame costs ~5-10 ms of CPU per camera at 224 px", "Hz", 0.0, 60.0, read_only=True),
    NodeParam("cameras", "front,wrist", "comma-separated scene cameras to publish (front: agentview-like, wrist: on the hand)", read_only=True),
    NodeParam("camera_width", 224, "camera image width", "px", 16, 1280, read_only=True),
    NodeParam("camera_height", 224, "camera image height", "px", 16, 1024, read_only=True),
    NodeParam("node_params_file", "", "actionground_node's params file: the plant's joint armature is its dynamics.armature, the node's dynamics model (one source for both; empty: the installed config/<robot>.yaml)", read_only=True),
    NodeParam("monitor_limits", True, "runtime monitor: a joint command outside the robot's hard limits, faster than its velocity limit, or starting a stream away from the measured position faults the simulated arm (it holds; ~/reset clears)", read_only=True),
)


def node_armature(path: str, robot_name: str) -> str:
    """``dynamics.armature`` of actionground_node's params file ``path`` (validated as the node
    validates it); ConfigError when the file is for another robot or cannot be read."""
    try:
        params = load_params(path)
    except (OSError, ValueError) as exc:
        raise ConfigError([ConfigIssue("node_params_file", path, f"must be actionground_node's params file: {exc}")],
                          "mujoco_bridge parameters") from None
    if str(params.get("robot", robot_name)) != robot_name:
        raise ConfigError([ConfigIssue("node_params_file", path, f"is for robot {params.get('robot')!r}, "
                                                                 f"not {robot_name!r}: give the {robot_name}'s")],
                          "mujoco_bridge parameters")
    return build_from_params(params)[1].dynamics.armature


class MujocoBridge(Node):
    """The scene behind ROS topics (see the module docstring)."""

    def __init__(self, node_name: str = "mujoco_bridge", **kwargs):
        super().__init__(node_name, **kwargs)
        from actionground_ros.sim.episode import PHYSICS_DT

        def check(p: dict) -> list:
            # The robot period is known only with a valid robot; every other problem is
            # reported with this one (declare_params raises once, listing all).
            if p["robot"] not in BUILTIN_ROBOTS:
                return []
            period = 1.0 / RobotModel.builtin(p["robot"]).control_rate_hz
            dt = float(p["physics_dt"]) or PHYSICS_DT
            ratio = period / dt
            if abs(ratio - round(ratio)) > 1e-6:
                return [ConfigIssue("physics_dt", dt, f"must divide the robot period {period} s (e.g. 0.001), "
                                                      "or sim time would stall on some command periods")]
            return []

        self.p = declare_params(self, BRIDGE_PARAMS, check)
        robot_name = self.p["robot"]
        defaults = robot_defaults(robot_name)
        if self.p["camera_rate"] > 0:
            from actionground_ros.sim.cameras import ensure_gl_backend

            ensure_gl_backend()  # before mujoco is imported: it reads MUJOCO_GL then
        from actionground_ros.sim.scene import PickPlaceSim, SimConfig  # mujoco only here

        # The plant's armature is the one actionground_node models (its dynamics.armature, from
        # the same params file): a plant with another armature is a model error the node never
        # sees (Branch B's weights and the residual follow diag M).
        self.armature = node_armature(self.p["node_params_file"] or str(config_path(f"{robot_name}.yaml")), robot_name)
        self.robot = RobotModel.builtin(robot_name, armature=self.armature)
        self.period = 1.0 / self.robot.control_rate_hz
        physics_dt = float(self.p["physics_dt"]) or PHYSICS_DT
        self.sim = PickPlaceSim(self.robot, SimConfig(physics_dt=physics_dt, actuator=self.p["actuator"]))
        self.base_frame = self.p["base_frame"] or defaults.base_frame
        self.names = list(self.sim.joint_names)
        self._lock = threading.Lock()
        self._command: Optional[np.ndarray] = None
        self._gripper: Optional[float] = None
        self._episode = 0
        self._episode_layout = self._episode_seed = 0
        self._clock_offset = 0.0  # sim time of earlier episodes: stamps keep increasing across resets
        self._judge = None
        self._result_sent = False
        self.fatal: Optional[str] = None
        self.counters = {"commands": 0, "rejected": 0, "cycles": 0, "overruns": 0, "resets": 0}
        self.monitor_fault: Optional[str] = None
        self._monitor = None
        if self.p["monitor_limits"]:
            hard = self.robot.envelope(position_margin=0.0, velocity_fraction=1.0, acceleration_fraction=1.0)
            # A gap shorter than a driver's hold timeout (0.1 s: the Piper bridge's, Servo's) is a
            # late or lost message of the same stream, judged by the velocity over the gap; after a
            # longer one the arm has been holding, so the next command must start where it is.
            self._monitor = CommandMonitor(hard.lower, hard.upper, hard.velocity, gap=0.1)
        self.rejected: dict[str, int] = {}

        sensor_reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.pub_js = self.create_publisher(JointState, self.p["joint_states_topic"] or defaults.joint_states_topic,
                                            sensor_reliable)
        self.pub_object = self.create_publisher(PoseStamped, self.p["object_pose_topic"], 10)
        self.pub_target = self.create_publisher(PoseStamped, self.p["target_pose_topic"], 10)
        self.pub_clock = self.create_publisher(Clock, "/clock", 10)
        # Latched: a runner that subscribes late still gets the last episode's result.
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.pub_result = self.create_publisher(DiagnosticStatus, "~/episode_result", latched)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(JointState, self.p["joint_command_topic"], self._on_command, sensor_reliable)
        self.create_service(Trigger, "~/reset", self._srv_reset)
        self.create_service(Trigger, "~/status", self._srv_status)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.create_timer(1.0, self._publish_diagnostics)
        self._reset(int(self.p["layout"]), int(self.p["seed"]))
        self._viewer = self._open_viewer() if self.p["viewer"] else None
        self._stop = threading.Event()
        self._cameras = self._start_cameras() if self.p["camera_rate"] > 0 else None
        self._thread = threading.Thread(target=self._physics_loop, name="mujoco_physics", daemon=True)
        self._thread.start()
        self.get_logger().info(f"{robot_name} scene, layout T{self.p['layout']} seed {self.p['seed']}, physics "
                               f"{1 / physics_dt:.0f} Hz, joint_states at {self.robot.control_rate_hz:.0f} Hz "
                               f"on {self.pub_js.topic_name}, x{self.p['real_time_factor']} real time")

    # ------------------------------------------------------------------ inputs (store only)
    def _on_command(self, msg: JointState) -> None:
        try:
            s = joint_state_sample(msg, self.robot.arm_joint_names, self.robot.gripper_joint_names[:1])
        except AdapterError as exc:
            self._count_rejection(exc.reason)
            return
        q = s.position[: self.robot.n_arm]
        env = self.sim_envelope
        if np.any(q < env[0]) or np.any(q > env[1]):
            self._count_rejection("beyond_limits")  # the sim stands in for a robot: it refuses, it does not clamp
            return
        stamp = stamp_to_sec(msg.header.stamp)
        if 0.0 < stamp < self._clock_offset - 1e-9:
            # Sent before the last ~/reset (still queued when the scene was reset): a command for
            # the previous episode's arm, not this one's.
            self._count_rejection("before_reset")
            return
        if self._monitor is not None:
            if self.monitor_fault is not None:
                self._count_rejection("monitor_fault")
                return
            with self._lock:
                measured = self.sim.q.copy()
            why = self._monitor.check(q, stamp, measured)
            if why is not None:
                # A robot's own controller would fault on such a command: so does the sim, loudly,
                # so a test or a sim-in-the-loop run cannot miss a violation of the node.
                self.monitor_fault = why
                self.get_logger().error(f"joint command violates the limits ({why}): holding until ~/reset")
                self._count_rejection("limit_violation")
                return
        gripper = float(s.position[self.robot.n_arm]) if s.has_optional else None
        if gripper is not None:
            lo, hi = sorted(self.robot.gripper_range)
            if not lo - 1e-9 <= gripper <= hi + 1e-9:
                self._count_rejection("gripper_beyond_range")
                return
        with self._lock:
            self._command = q.copy()
            if gripper is not None:
                self._gripper = gripper
            self.counters["commands"] += 1

    def _count_rejection(self, reason: str) -> None:
        self.counters["rejected"] += 1
        self.rejected[reason] = self.rejected.get(reason, 0) + 1
        self.get_logger().warn(f"joint command rejected ({reason}); holding the last one",
                               throttle_duration_sec=1.0)

    def _on_set_parameters(self, params) -> SetParametersResult:
        for p in params:
            if p.name in self.p:
                self.p[p.name] = p.value
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ episodes
    def _reset(self, layout: int, seed: int) -> None:
        from actionground_ros.sim.episode import EpisodeJudge

        with self._lock:
            if self._episode:
                self._clock_offset += self.sim.time + self.period
            self.sim.reset(layout=layout, seed=seed)
            lo, hi = self.robot.model.lowerPositionLimit, self.robot.model.upperPositionLimit
            idx = self.robot.arm_q_index
            self.sim_envelope = (lo[idx] - 1e-9, hi[idx] + 1e-9)
            self._command = self.sim.q.copy()
            self._gripper = None
            self.monitor_fault = None
            if self._monitor is not None:
                self._monitor.restart()
            self._episode += 1
            self._episode_layout, self._episode_seed = layout, seed
            self._judge = EpisodeJudge(hold_time=float(self.p["success_hold_time"]))
            self._result_sent = False
            self.counters["resets"] += 1
            self._publish_state()

    def _srv_reset(self, request, response):
        layout, seed = int(self.p["layout"]), int(self.p["seed"])
        try:
            self._reset(layout, seed)
        except ValueError as exc:
            response.success, response.message = False, str(exc)
            return response
        response.success = True
        response.message = json.dumps({"episode": self._episode, "layout": layout, "seed": seed})
        return response

    def status_dict(self) -> dict:
        with self._lock:
            st = self.sim.status()
            obj, _ = self.sim.object_pose()
            tgt, _ = self.sim.target_pose()
            return {"episode": self._episode, "layout": self._episode_layout, "seed": self._episode_seed,
                    "time": self._clock_offset + self.sim.time, "episode_time": self.sim.time,
                    "verdict": self._judge.reason, "success_since": self._since(),
                    "success": bool(st.success), "grasped": bool(st.grasped),
                    "object_on_target": bool(st.object_on_target), "released": bool(st.released),
                    "object_dropped": bool(st.object_dropped), "placement_error": float(st.placement_error),
                    "object_position": [float(v) for v in obj], "target_position": [float(v) for v in tgt],
                    "warnings": int(self.sim.warnings), "monitor_fault": self.monitor_fault}

    def _since(self) -> Optional[float]:
        j = self._judge
        return None if j is None or j.success_since is None else self._clock_offset + j.success_since

    def _srv_status(self, request, response):
        response.success, response.message = True, json.dumps(self.status_dict())
        return response

    # ------------------------------------------------------------------ physics thread
    def _physics_loop(self) -> None:
        wall_period = self.period / float(self.p["real_time_factor"])
        next_t = time.perf_counter()
        k = 0
        while not self._stop.is_set() and self.context.ok():
            delay = next_t - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            try:
                with self._lock:
                    self.sim.set_joint_command(self._command, self._gripper)
                    self.sim.step(self.period)
                    self.counters["cycles"] += 1
                    self._publish_state(poses=k % int(self.p["pose_decimation"]) == 0)
                    if self._cameras is not None:
                        self._cameras.sim_step(self._clock_offset + self.sim.time)
                    self._judge_episode()
                    if self._viewer is not None and self._viewer.is_running():
                        self._viewer.sync()
            except RCLError:
                if not self.context.ok():
                    return  # Ctrl-C shut the context down under this thread: stop quietly
                self._die("publishing failed")
                return
            except Exception as exc:  # a simulator that stops must not look alive: end the process
                self._die(f"{type(exc).__name__}: {exc}")
                return
            k += 1
            next_t += wall_period
            if time.perf_counter() - next_t > 10 * wall_period:  # fell behind (loaded machine): sim time slows
                next_t = time.perf_counter()
                self.counters["overruns"] += 1

    def _die(self, why: str) -> None:
        self.fatal = why
        self.get_logger().fatal(f"physics stopped ({why}); shutting down so that nothing waits on a dead simulator")
        rclpy.try_shutdown(context=self.context)

    def _publish_state(self, poses: bool = True) -> None:
        stamp = time_from_sec(self._clock_offset + self.sim.time)
        q, qd, effort = self.sim.joint_state()
        self.pub_js.publish(measured_joint_state(self.names, q, qd, effort, stamp))
        if poses:
            self.pub_object.publish(pose_stamped(self.base_frame, *self.sim.object_pose(), stamp))
            self.pub_target.publish(pose_stamped(self.base_frame, *self.sim.target_pose(), stamp))
        # The clock last: a subscriber's sim time reaches this stamp only after the state of the
        # same instant was sent, so its joint-state watchdog does not see the state as late by the
        # order of two publishes.
        self.pub_clock.publish(Clock(clock=stamp))

    def _judge_episode(self) -> None:
        if self._result_sent:
            return
        st = self.sim.status()
        if not self._judge.scene(self.sim.time, st.success, st.object_dropped):
            return
        self._result_sent = True
        ok = self._judge.success
        self.pub_result.publish(diagnostic_status(
            "mujoco_bridge/episode", self.robot.name, "ok" if ok else "warn",
            "success: object on the plate, released" if ok else f"failure: {self._judge.reason}",
            {"episode": self._episode, "success": ok, "reason": self._judge.reason,
             "time": self._clock_offset + self.sim.time, "success_since": self._since() if ok else "",
             "placement_error": float(st.placement_error)}))

    # ------------------------------------------------------------------ diagnostics, viewer
    def _publish_diagnostics(self) -> None:
        with self._lock:
            c = dict(self.counters)
            warnings = int(self.sim.warnings)
        level = "ok" if warnings == 0 else "warn"
        text = "running" if level == "ok" else "MuJoCo warnings (see sim.warnings)"
        if self.monitor_fault is not None:
            level, text = "error", f"limit monitor fault: {self.monitor_fault} (~/reset clears)"
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        if self._cameras is not None:
            c.update(self._cameras.counters())
        msg.status = [diagnostic_status("mujoco_bridge", self.robot.name, level, text,
                                        {**c, "mujoco_warnings": warnings,
                                         **{f"rejected.{k}": v for k, v in self.rejected.items()}})]
        self.pub_diag.publish(msg)

    def _open_viewer(self):
        if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
            self.get_logger().warn("viewer:=true but no display (DISPLAY unset): running headless")
            return None
        import mujoco.viewer

        return mujoco.viewer.launch_passive(self.sim.model, self.sim.data)

    def _start_cameras(self) -> "_CameraPublisher":
        names = [c.strip() for c in str(self.p["cameras"]).split(",") if c.strip()]
        if not names:
            raise ValueError("parameter cameras is empty: name at least one scene camera (front, wrist), "
                             "or set camera_rate:=0")
        return _CameraPublisher(self, names, int(self.p["camera_width"]), int(self.p["camera_height"]),
                                1.0 / float(self.p["camera_rate"]))

    def shutdown(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        if self._cameras is not None:
            self._cameras.stop()
        if self._viewer is not None:
            self._viewer.close()


class _CameraPublisher:
    """The bridge's render thread: the physics loop hands it a joint-position snapshot when a
    frame is due (:meth:`sim_step`); it draws and publishes. The GL context lives on this thread."""

    def __init__(self, bridge: MujocoBridge, names: list, width: int, height: int, period: float):
        from sensor_msgs.msg import CameraInfo, Image

        self.bridge, self.names, self.period = bridge, names, period
        self.size = (width, height)
        self._next = None  # sim time of the next frame [s]
        self._job = None  # (sim time, qpos) waiting for the render thread
        self._cv = threading.Condition()
        self._stopping = False
        self.frames = self.skipped = self.render_us_total = 0
        self.error: Optional[str] = None
        self.pub_image = {c: bridge.create_publisher(Image, f"camera/{c}/image_raw", 2) for c in names}
        self.pub_info = {c: bridge.create_publisher(CameraInfo, f"camera/{c}/camera_info", 2) for c in names}
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mujoco_cameras", daemon=True)
        self._thread.start()
        self._ready.wait(timeout=30.0)  # the GL context is made (or failed) before physics starts
        if self.error is not None:
            raise RuntimeError(f"cameras: {self.error}")

    def sim_step(self, t: float) -> None:
        """Called by the physics loop (under the bridge lock) after each step at sim time ``t``."""
        if self._next is None or t + 1e-9 >= self._next:
            self._next = t + self.period if self._next is None or t - self._next > self.period else self._next + self.period
            from actionground_ros.sim.cameras import CameraRig

            with self._cv:
                if self._job is not None:
                    self.skipped += 1  # the last frame is still waiting: the newer state wins
                self._job = (t, CameraRig.snapshot(self.bridge.sim))
                self._cv.notify()

    def _run(self) -> None:
        from actionground_ros.sim.cameras import CameraRig, ensure_gl_backend

        try:
            rig = CameraRig(self.bridge.sim, self.names, *self.size)
            self.info = {c: rig.intrinsics(c) for c in self.names}
        except Exception as exc:  # no GL: say which backend and what to install
            self.error = (f"{type(exc).__name__}: {exc} (MUJOCO_GL={ensure_gl_backend()}; headless rendering needs "
                          f"Mesa's EGL: apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri, or libosmesa6 "
                          f"with MUJOCO_GL=osmesa)")
            self._ready.set()
            return
        self._ready.set()
        try:
            while True:
                with self._cv:
                    while self._job is None and not self._stopping:
                        self._cv.wait(timeout=0.5)
                    if self._stopping:
                        return
                    (t, qpos), self._job = self._job, None
                t0 = time.perf_counter()
                images = rig.render(qpos, lock=self.bridge._lock)
                self.render_us_total += int((time.perf_counter() - t0) * 1e6)
                stamp = time_from_sec(t)
                for c, px in images.items():
                    frame = f"{c}_camera_optical_frame"
                    k = self.info[c]
                    self.pub_info[c].publish(camera_info(k.width, k.height, k.k, k.p, frame, stamp))
                    self.pub_image[c].publish(image_rgb8(px, frame, stamp))
                self.frames += 1
        except RCLError:
            return  # shutting down
        except Exception as exc:
            self.error = f"{type(exc).__name__}: {exc}"
            self.bridge.get_logger().error(f"camera rendering stopped: {self.error}")
        finally:
            rig.close()

    def counters(self) -> dict:
        n = max(self.frames, 1)
        return {"camera_frames": self.frames, "camera_frames_skipped": self.skipped,
                "camera_render_ms_mean": self.render_us_total / n / 1e3,
                "camera_error": self.error or ""}

    def stop(self) -> None:
        with self._cv:
            self._stopping = True
            self._cv.notify()
        self._thread.join(timeout=5.0)


def main(args=None) -> None:
    nodes = []

    def on_exit(node):
        nodes.append(node)
        node.shutdown()

    run(MujocoBridge, args=args, on_exit=on_exit)
    if nodes and nodes[0].fatal:
        raise SystemExit(f"mujoco_bridge: physics stopped: {nodes[0].fatal}")


if __name__ == "__main__":
    main()
