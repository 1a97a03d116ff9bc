"""policy_client: a policy server (openpi's websocket protocol) in front of actionground_node.

It is the policy process of the loop: it builds an observation from the robot's
``joint_states`` (end-effector pose by forward kinematics of the robot description) and
camera images, sends it to a policy server - a real VLA such as openpi's pi0 / pi0-FAST /
pi0.5 checkpoints served by ``scripts/serve_policy.py``, or anything speaking the same
protocol (:mod:`actionground_ros.remote_policy`) - and publishes the action chunk it answers
on ``policy/action_stamped`` (``trajectory_msgs/JointTrajectory``: one action per point,
``time_from_start = k * policy_period``) stamped with the observation's time, so
actionground_node places the chunk on the timeline of what the policy saw.

Actions (``action_interface``, the node's ``action.interface``): each step of the answer's
(H, D) ``actions`` is read into our action of that interface's size N and published with its
names (``core.interfaces.action_names``: ``dx .. gripper``; ``x, y, z``, the rotation,
``gripper``; the arm joints then ``gripper``), which the node maps by name. ``action_indices``
picks the answer's columns that are our action, in order (openpi's ALOHA servers answer 14
bimanual values: ``0-6`` is the left arm's 6 joints and gripper, a Piper's 7); without it the
answer must have exactly N. An answer of another width is refused, never padded or truncated
(``bad_response.actions_size``). ``motion_scale`` and ``gripper_scale`` / ``gripper_offset``
convert the server's units and gripper convention into the node's (DROID's normalized joint
velocities: 3.0 rad/s per unit; its gripper 0 open .. 1 closed: 2 g - 1).

Observation (defaults = openpi's LIBERO example, every key and source a parameter; a ``.`` in a
key nests a map, ``images.cam_high`` for ALOHA): ``observation/image`` (front camera) and
``observation/wrist_image`` (wrist camera), uint8 (H, W, 3) (or (3, H, W): ``image_layout``
chw) resized with padding to 224 x 224; ``observation/state`` float32 = end-effector position
[m], axis-angle [rad], finger joint positions [m] (LIBERO's 8-D state; other components,
placed into a longer vector by ``state_indices`` / ``state_size``, and a second state vector
``extra_state_key``, for ALOHA's and DROID's layouts); ``prompt``. The observation's stamp is its
oldest input's. Parameter files for openpi's LIBERO, ALOHA and DROID servers:
``config/openpi_*.yaml`` (docs/policy.md, "Which layout is my server?").

When: an inference once ``replan_steps`` steps of the current chunk have come due
(openpi's LIBERO ``replan_steps``: 5 of a 10-step chunk) or when at most
``min_remaining_steps`` are left, never two at a time; steps come due on the chunk's
timeline (stamp + k * policy_period, node clock: sim time under ``use_sim_time``), which is
where actionground_node executes them.

Failures: the connection is made on a thread of its own and retried with exponential
backoff (``reconnect_backoff_min`` .. ``max``); an inference unanswered after
``inference_timeout`` closes the connection (a late answer would be taken for the next
one's) and counts as a timeout; a server error (its traceback as a text frame) or a
malformed answer is counted and logged, the answer's fault under ``bad_response.<detail>``
(actions that are not real numbers - bool, complex, object, strings - are refused, never
cast: ``actions_not_real``; the wrong number of values per step: ``actions_size``). In each
case no new chunk is published, and actionground_node halts the arm smoothly on its own action
timeout. A message that arrives with no observation outstanding is no answer (the protocol
pairs answers by order only): it is discarded before the next observation is sent and counted
as ``unsolicited`` (``wrong_request_id``: an answer echoing another request number, with
``request_id_key``). ``/diagnostics`` says which (ERROR while there is no working server), with
the counters.

Services: ``~/start``, ``~/stop`` (no inference, no chunk), ``~/reset`` (stop and forget the
current chunk: a new episode).

    ros2 run actionground_ros policy_client --ros-args -p server_uri:=ws://gpu-box:8000 \\
        -p prompt:="put the red cube on the plate" -p use_sim_time:=true
"""

from __future__ import annotations

import math
import threading
import time
from typing import Optional

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import Image, JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from actionground_ros.core import ConfigIssue, DynamicsOracle, RobotModel
from actionground_ros.core.config import ACTION_INTERFACES, ROTATION_FORMATS
from actionground_ros.core.interfaces import action_names, action_size
from actionground_ros.robot_defaults import BUILTIN_ROBOTS, robot_defaults
from actionground_ros.remote_policy import (GRIPPER_COMPONENTS, LIBERO_KEYS, PolicyServerClient, PolicyServerError,
                                            action_chunk, key_problems, parse_indices, parse_state_layout, placed,
                                            protocol_available, put, resize_with_pad, state_length, state_vector)
from msg_adapters import (AdapterError, action_trajectory, diagnostic_status, joint_state_sample, rgb_from_image,
                          stamp_to_sec, time_from_sec)

from .parameters import NodeParam, declare_params
from .runtime import run

CLIENT_PARAMS = (
    NodeParam("robot", "piper", "built-in robot: piper or panda (end-effector pose by forward kinematics)", read_only=True,
              choices=BUILTIN_ROBOTS),
    NodeParam("server_uri", "ws://127.0.0.1:8000", "policy server (openpi websocket protocol): ws://host:port", read_only=True),
    NodeParam("api_key", "", "sent as 'Authorization: Api-Key <key>' when set", read_only=True),
    NodeParam("prompt", "put the red cube on the plate", "language instruction sent with every observation"),
    NodeParam("prompt_key", LIBERO_KEYS["prompt"], "observation key of the prompt (empty: not sent)", read_only=True),
    NodeParam("state_key", LIBERO_KEYS["state"], "observation key of the state vector", read_only=True),
    NodeParam("state_layout", "eef_pos,eef_axis_angle,gripper_qpos", "state vector components in order: eef_pos, eef_axis_angle, eef_quat (xyzw), gripper_qpos (finger joints), gripper (finger 0), gripper_opening (0 closed .. 1 open: ALOHA), gripper_closure (0 open .. 1 closed: DROID), joint_pos", read_only=True),
    NodeParam("state_indices", "", "where the state values go in the vector sent: comma-separated positions and ranges a-b (empty: 0, 1, ...); the rest of it is 0 (ALOHA's 14: 0-6, our arm as its left)", read_only=True),
    NodeParam("state_size", 0, "length of the state vector sent (0: the last state index + 1)", "", 0, 1024, read_only=True),
    NodeParam("extra_state_key", "", "observation key of a second state vector (empty: none; DROID's observation/gripper_position)", read_only=True),
    NodeParam("extra_state_layout", "gripper_closure", "its components, as state_layout", read_only=True),
    NodeParam("image_key", LIBERO_KEYS["image"], "observation key of the front image (empty: no front image)", read_only=True),
    NodeParam("image_topic", "camera/front/image_raw", "front image in: sensor_msgs/Image (rgb8, bgr8, rgba8, bgra8, mono8)", read_only=True),
    NodeParam("wrist_image_key", LIBERO_KEYS["wrist_image"], "observation key of the wrist image (empty: no wrist image)", read_only=True),
    NodeParam("wrist_image_topic", "camera/wrist/image_raw", "wrist image in: sensor_msgs/Image", read_only=True),
    NodeParam("image_width", 224, "images are resized with padding to this width (openpi's resize_with_pad)", "px", 8, 2048, read_only=True),
    NodeParam("image_height", 224, "images are resized with padding to this height", "px", 8, 2048, read_only=True),
    NodeParam("flip_images", False, "turn images by 180 deg (openpi's LIBERO example does so for robosuite's upside-down renders)", read_only=True),
    NodeParam("image_layout", "hwc", "images sent as (height, width, 3) 'hwc' (LIBERO, DROID) or (3, height, width) 'chw' (ALOHA)", read_only=True, choices=("hwc", "chw")),
    NodeParam("max_observation_age", 0.5, "images further than this from the joint state are not sent (the inference waits)", "s", 0.001, 10.0),
    NodeParam("actions_key", "actions", "result key of the (H, D) action chunk", read_only=True),
    NodeParam("action_interface", "ee_delta_normalized", "the server's action space, actionground_node's action.interface (must be the same): each published step has its size and names (ee_delta_normalized, ee_delta, ee_absolute: 7, quaternion 8; joint_absolute, joint_velocity: the arm joints + gripper)", read_only=True, choices=ACTION_INTERFACES),
    NodeParam("rotation_format", "rotvec", "action_interface ee_absolute: the rotation's layout (actionground_node's action.rotation_format)", read_only=True, choices=ROTATION_FORMATS),
    NodeParam("action_indices", "", "columns of the server's action vector that are our action, in its order: comma-separated, ranges a-b, from 0 (ALOHA's 14 bimanual values: 0-6, its left arm); empty: all of them, and then an answer must have exactly the action's size", read_only=True),
    NodeParam("motion_scale", 1.0, "multiplies the motion values (all but the gripper; not with ee_absolute): DROID's normalized joint velocities are 0.2 rad per 1/15 s step, 3.0 rad/s", "", 1e-6, 1000.0, read_only=True),
    NodeParam("gripper_scale", 1.0, "the gripper value published is g * gripper_scale + gripper_offset (another convention into actionground_node's action.gripper_open / gripper_closed; ALOHA's 0 closed .. 1 open into -1 open .. +1 closed: -2 and 1)", "", -1000.0, 1000.0, read_only=True),
    NodeParam("gripper_offset", 0.0, "see gripper_scale (DROID's 0 open .. 1 closed: scale 2, offset -1)", "", -1000.0, 1000.0, read_only=True),
    NodeParam("policy_period", 0.05, "time between the chunk's steps (the corrector's action.policy_period)", "s", 0.01, 1.0, read_only=True),
    NodeParam("replan_steps", 5, "infer again once this many steps of the current chunk have come due", "", 1, 1000),
    NodeParam("min_remaining_steps", 2, "or once at most this many of its steps are left", "", 0, 1000),
    NodeParam("max_chunk_steps", 0, "publish at most this many steps of each answer (0: all)", "", 0, 1000),
    NodeParam("request_id_key", "", "observation key of a request number, for a server that echoes it: an answer with another number is discarded (empty: not sent; openpi's server does not echo it)", read_only=True),
    NodeParam("inference_timeout", 2.0, "an inference unanswered this long: timeout, reconnect (wall time)", "s", 0.01, 60.0, read_only=True),
    NodeParam("connect_timeout", 5.0, "connecting and the server's metadata may take this long (wall time)", "s", 0.1, 60.0, read_only=True),
    NodeParam("reconnect_backoff_min", 0.5, "first wait before connecting again (doubles per failure)", "s", 0.01, 60.0, read_only=True),
    NodeParam("reconnect_backoff_max", 5.0, "longest wait before connecting again", "s", 0.01, 600.0, read_only=True),
    NodeParam("autostart", True, "infer from startup (otherwise from ~/start)", read_only=True),
    NodeParam("joint_states_topic", "", "joint_states in (empty: the robot's, joint_states_single for the Piper)", read_only=True),
    NodeParam("action_stamped_topic", "policy/action_stamped", "action chunks out: trajectory_msgs/JointTrajectory", read_only=True),
    NodeParam("base_frame", "", "frame_id of the chunks (empty: the robot's base)", read_only=True),
    NodeParam("diagnostics_period", 1.0, "period of /diagnostics", "s", 0.05, 60.0, read_only=True),
)


class _Link(threading.Thread):
    """The websocket connection's own thread: connects (with backoff), runs one inference at
    a time, hands each result to ``on_result`` (called on this thread)."""

    def __init__(self, node: "PolicyClient"):
        super().__init__(name="policy_server_link", daemon=True)
        p = node.p
        self.node = node
        self.client = PolicyServerClient(p["server_uri"], p["api_key"], float(p["connect_timeout"]),
                                         request_id_key=p["request_id_key"], on_discard=self._on_discard)
        self.timeout = float(p["inference_timeout"])
        self.backoff_min, self.backoff_max = float(p["reconnect_backoff_min"]), float(p["reconnect_backoff_max"])
        self.state = "connecting"  # connected, unreachable, stalled, server_error, disconnected
        self.last_error = ""
        self.latency_ms = float("nan")
        self._cv = threading.Condition()
        self._job = None  # (generation, stamp, observation)
        self.busy = False
        self._stop_event = threading.Event()

    def submit(self, generation: int, stamp: float, observation: dict) -> bool:
        """Queue one inference; False when one is already queued or running, or not connected."""
        with self._cv:
            if self.busy or not self.client.connected:
                return False
            self._job, self.busy = (generation, stamp, observation), True
            self._cv.notify()
            return True

    def run(self) -> None:
        backoff = self.backoff_min
        c = self.node.counters
        while not self._stop_event.is_set():
            if not self.client.connected:
                try:
                    meta = self.client.connect()
                except Exception as exc:  # refused, unreachable, silent, not the protocol
                    c["connect_failures"] += 1
                    self._fail("unreachable", f"{type(exc).__name__}: {exc}")
                    self._stop_event.wait(backoff)
                    backoff = min(2.0 * backoff, self.backoff_max)
                    continue
                c["connects"] += 1
                self.state, self.last_error = "connected", ""
                self.node.on_connected(meta)
            with self._cv:
                while self._job is None and not self._stop_event.is_set():
                    self._cv.wait(timeout=0.2)
                job, self._job = self._job, None
            if job is None:
                continue
            generation, stamp, obs = job
            t0 = time.monotonic()
            try:
                result = self.client.infer(obs, self.timeout)
            except TimeoutError:
                c["timeouts"] += 1
                self._fail("stalled", f"no answer within inference_timeout={self.timeout} s")
            except PolicyServerError as exc:
                self.node.count_error(exc)
                self._fail(exc.reason, str(exc).splitlines()[-1] if str(exc) else exc.reason)
            except Exception as exc:  # the connection broke (closed, reset)
                c["disconnects"] += 1
                self._fail("disconnected", f"{type(exc).__name__}: {exc}")
            else:
                backoff = self.backoff_min
                self.latency_ms = (time.monotonic() - t0) * 1e3
                c["inferences"] += 1
                try:
                    self.node.on_result(generation, stamp, result)
                except Exception as exc:  # this thread must outlive one bad answer
                    c["bad_response"] += 1
                    self.node.get_logger().error(f"policy server answer not published: {type(exc).__name__}: {exc}",
                                                 throttle_duration_sec=1.0)
            finally:
                with self._cv:
                    self.busy = False
            if not self.client.connected and not self._stop_event.is_set():
                self._stop_event.wait(backoff)  # a stalled or failing server is not hammered
                backoff = min(2.0 * backoff, self.backoff_max)

    def _on_discard(self, reason: str, why: str) -> None:
        """A server message thrown away unread (``unsolicited``, ``wrong_request_id``): counted,
        logged; the inference goes on (the connection is not at fault for one stray message)."""
        c = self.node.counters
        c[reason] = c.get(reason, 0) + 1
        self.node.get_logger().warn(f"policy server message discarded ({reason}): {why}", throttle_duration_sec=1.0)

    def _fail(self, state: str, why: str) -> None:
        first = self.state != state
        self.state, self.last_error = state, why
        if first:
            self.node.get_logger().error(f"policy server {self.client.uri}: {state}: {why}; no new chunks "
                                         f"(actionground_node halts on its action timeout); retrying")

    def stop(self) -> None:
        self._stop_event.set()
        with self._cv:
            self._cv.notify()
        self.join(timeout=self.timeout + 2.0)
        self.client.close()


def _parsed(issues: list, name: str, value, parse):
    try:
        return parse(value)
    except ValueError as exc:
        issues.append(ConfigIssue(name, value, str(exc)))
        return None


def _check_params(p: dict) -> list:
    """The client's cross-checks, all reported with the declaration's problems."""
    issues = []
    layout = _parsed(issues, "state_layout", p["state_layout"], parse_state_layout)
    _parsed(issues, "extra_state_layout", p["extra_state_layout"], parse_state_layout)
    state_idx = _parsed(issues, "state_indices", p["state_indices"], parse_indices)
    action_idx = _parsed(issues, "action_indices", p["action_indices"], parse_indices)
    if p["robot"] in BUILTIN_ROBOTS and p["action_interface"] in ACTION_INTERFACES \
            and p["rotation_format"] in ROTATION_FORMATS:
        robot = RobotModel.builtin(p["robot"])
        n = action_size(p["action_interface"], p["rotation_format"], robot.n_arm)
        if action_idx and len(action_idx) != n:
            names = action_names(p["action_interface"], p["rotation_format"], robot.arm_joint_names)
            issues.append(ConfigIssue("action_indices", p["action_indices"],
                                      f"names {len(action_idx)} columns; an action of action_interface "
                                      f"{p['action_interface']} on the {robot.name} has {n} ({', '.join(names)})"))
        if layout is not None and state_idx is not None:
            m = state_length(layout, robot.n_arm, len(robot.gripper_joint_names))
            size = int(p["state_size"]) or (max(state_idx) + 1 if state_idx else m)
            if state_idx and len(state_idx) != m:
                issues.append(ConfigIssue("state_indices", p["state_indices"], f"names {len(state_idx)} positions; "
                                          f"state_layout gives {m} values on the {robot.name}"))
            elif size < m or (state_idx and max(state_idx) >= size):
                issues.append(ConfigIssue("state_size", p["state_size"],
                                          f"too short for the {m} state values at {list(state_idx) or 'the start'}"))
    if p["action_interface"] == "ee_absolute" and p["motion_scale"] != 1.0:
        issues.append(ConfigIssue("motion_scale", p["motion_scale"], "must be 1 with action_interface ee_absolute "
                                                                      "(a pose is not scaled)"))
    if p["gripper_scale"] == 0.0:
        issues.append(ConfigIssue("gripper_scale", 0.0, "must not be 0 (every gripper command would be gripper_offset)"))
    keys = {k: p[k] for k in ("state_key", "extra_state_key", "image_key", "wrist_image_key", "prompt_key",
                              "request_id_key")}
    for name, problem in key_problems(keys):
        issues.append(ConfigIssue(name, p[name], problem))
    if not p["state_key"]:
        issues.append(ConfigIssue("state_key", "", "must be set (the observation's state vector)"))
    if not str(p["server_uri"]).startswith(("ws://", "wss://")):
        issues.append(ConfigIssue("server_uri", p["server_uri"], "must be ws://host:port or wss://host:port"))
    if p["reconnect_backoff_max"] < p["reconnect_backoff_min"]:
        issues.append(ConfigIssue("reconnect_backoff_max", p["reconnect_backoff_max"],
                                  f"must be >= reconnect_backoff_min = {p['reconnect_backoff_min']}"))
    return issues


class PolicyClient(Node):
    """Observations in, a policy server's chunks out (see the module docstring)."""

    def __init__(self, node_name: str = "policy_client", **kwargs):
        super().__init__(node_name, **kwargs)
        missing = protocol_available()
        if missing:
            raise RuntimeError(f"policy_client needs websockets, msgpack and pillow: {missing}")
        self.p = declare_params(self, CLIENT_PARAMS, _check_params)
        self.layout = parse_state_layout(self.p["state_layout"])
        self.state_indices = parse_indices(self.p["state_indices"])
        self.extra_layout = parse_state_layout(self.p["extra_state_layout"]) if self.p["extra_state_key"] else ()
        defaults = robot_defaults(self.p["robot"])
        self.robot = RobotModel.builtin(self.p["robot"])
        # The action: its size and names are actionground_node's for the same interface.
        self.interface, self.rotation_format = self.p["action_interface"], self.p["rotation_format"]
        self.action_size = action_size(self.interface, self.rotation_format, self.robot.n_arm)
        self.action_names = action_names(self.interface, self.rotation_format, self.robot.arm_joint_names)
        self.action_indices = parse_indices(self.p["action_indices"])
        self.oracle = DynamicsOracle(self.robot)
        self._q_full = self.robot.neutral_q()
        self.base_frame = self.p["base_frame"] or defaults.base_frame
        self.period = float(self.p["policy_period"])
        self.counters = {"connects": 0, "connect_failures": 0, "inferences": 0, "chunks_published": 0,
                         "timeouts": 0, "disconnects": 0, "server_error": 0, "bad_response": 0,
                         "unsolicited": 0, "wrong_request_id": 0}
        self.bad_responses: dict[str, int] = {}  # bad_response by PolicyServerError.detail
        self.waiting: dict[str, int] = {}  # inference due but an input missing or stale: by input
        self.rejected: dict[str, int] = {}  # inputs that could not be read: by reason
        self.metadata: Optional[dict] = None
        self.running = bool(self.p["autostart"])
        self._lock = threading.Lock()
        self._generation = 0  # ~/reset and ~/stop: results of earlier requests are dropped
        self._state = None  # JointStateSample
        self._images: dict[str, Optional[Image]] = {}
        self._chunk_stamp: Optional[float] = None
        self._chunk_steps = 0

        self.pub_chunk = self.create_publisher(JointTrajectory, self.p["action_stamped_topic"],
                                               QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(JointState, self.p["joint_states_topic"] or defaults.joint_states_topic,
                                 self._on_joint_state, qos_profile_sensor_data)
        self.image_sources = {}  # observation key -> topic
        for key_param, topic_param in (("image_key", "image_topic"), ("wrist_image_key", "wrist_image_topic")):
            key, topic = self.p[key_param], self.p[topic_param]
            if key and topic:
                self.image_sources[key] = topic
                self._images[key] = None
                self.create_subscription(Image, topic, lambda m, k=key: self._on_image(k, m), qos_profile_sensor_data)
        for name, cb in (("start", self._srv_start), ("stop", self._srv_stop), ("reset", self._srv_reset)):
            self.create_service(Trigger, f"~/{name}", cb)
        self.create_timer(self.period, self._on_tick)
        self.create_timer(float(self.p["diagnostics_period"]), self._publish_diagnostics)
        self.link = _Link(self)
        self.link.start()
        images = ", ".join(f"{k} <- {t}" for k, t in self.image_sources.items()) or "none"
        taken = f"columns {self.p['action_indices']} of" if self.action_indices else "all of"
        self.get_logger().info(f"policy server {self.p['server_uri']}: state {','.join(self.layout)}, images {images}; "
                               f"actions {self.interface} ({taken} each step: {', '.join(self.action_names)}); "
                               f"chunks on {self.pub_chunk.topic_name} every {self.p['replan_steps']} steps")

    # ------------------------------------------------------------------ inputs (store only)
    def _reject(self, reason: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1
        self.get_logger().warn(f"input rejected ({reason})", throttle_duration_sec=1.0)

    def _on_joint_state(self, msg: JointState) -> None:
        try:
            s = joint_state_sample(msg, self.robot.arm_joint_names, self.robot.gripper_joint_names)
        except AdapterError as exc:
            self._reject(f"joint_states_{exc.reason}")
            return
        self._state = s

    def _on_image(self, key: str, msg: Image) -> None:
        self._images[key] = msg  # converted when an observation is built

    # ------------------------------------------------------------------ inference
    def _wait(self, what: str) -> None:
        self.waiting[what] = self.waiting.get(what, 0) + 1

    def _due(self, now: float) -> bool:
        if self._chunk_stamp is None:
            return True
        due = math.floor((now - self._chunk_stamp) / self.period + 1e-6) + 1  # steps whose time has come
        return due >= int(self.p["replan_steps"]) or self._chunk_steps - due <= int(self.p["min_remaining_steps"])

    def _on_tick(self) -> None:
        if not self.running or self.link.busy or not self.link.client.connected:
            return
        now = self.get_clock().now().nanoseconds * 1e-9
        if not self._due(now):
            return
        built = self._observation()
        if built is None:
            return
        stamp, obs = built
        self.link.submit(self._generation, stamp, obs)

    def _observation(self) -> Optional[tuple[float, dict]]:
        s = self._state
        if s is None:
            self._wait("joint_states")
            return None
        if not s.has_optional and GRIPPER_COMPONENTS.intersection(self.layout + self.extra_layout):
            self._wait("gripper_joints")
            return None
        n = self.robot.n_arm
        q = s.position[:n]
        fingers = s.position[n:]
        self._q_full[self.robot.arm_q_index] = q
        pose = self.oracle.fk(self._q_full)
        gripper = fingers[0] if fingers.size else 0.0
        opening = float("nan")
        if fingers.size and self.robot.gripper_range is not None:
            closed, open_ = self.robot.gripper_range
            opening = (float(gripper) - closed) / (open_ - closed)
        state = state_vector(self.layout, pose.translation, pose.rotation, fingers, gripper, q, opening)
        obs: dict = {}
        put(obs, self.p["state_key"], placed(state, self.state_indices, int(self.p["state_size"])))
        if self.extra_layout:
            put(obs, self.p["extra_state_key"],
                state_vector(self.extra_layout, pose.translation, pose.rotation, fingers, gripper, q, opening))
        stamp = s.stamp
        h, w = int(self.p["image_height"]), int(self.p["image_width"])
        for key, msg in self._images.items():
            if msg is None:
                self._wait(key)
                return None
            try:
                t_img, px = rgb_from_image(msg)
            except AdapterError as exc:
                self._reject(f"image_{exc.reason}")
                return None
            if abs(t_img - s.stamp) > float(self.p["max_observation_age"]):
                self._wait(f"{key}_stale")
                return None
            if self.p["flip_images"]:
                px = np.ascontiguousarray(px[::-1, ::-1])
            px = resize_with_pad(px, h, w)
            if self.p["image_layout"] == "chw":
                px = np.ascontiguousarray(px.transpose(2, 0, 1))
            put(obs, key, px)
            stamp = min(stamp, t_img)
        if self.p["prompt_key"]:
            put(obs, self.p["prompt_key"], str(self.p["prompt"]))
        return stamp, obs

    # ------------------------------------------------------------------ results (link thread)
    def on_connected(self, metadata: dict) -> None:
        self.metadata = metadata
        self.get_logger().info(f"connected to {self.link.client.uri}; server metadata: "
                               f"{ {str(k): v for k, v in metadata.items()} if isinstance(metadata, dict) else metadata}")

    def count_error(self, exc: PolicyServerError) -> None:
        """One more ``exc.reason`` (and ``bad_response.<detail>``) on /diagnostics."""
        self.counters[exc.reason] = self.counters.get(exc.reason, 0) + 1
        if exc.detail:
            self.bad_responses[exc.detail] = self.bad_responses.get(exc.detail, 0) + 1

    def on_result(self, generation: int, stamp: float, result: dict) -> None:
        p = self.p
        try:
            chunk = action_chunk(result, p["actions_key"], self.action_size, self.action_indices,
                                 p["motion_scale"], p["gripper_scale"], p["gripper_offset"])
        except PolicyServerError as exc:  # the connection stays: the next answer may be fine
            self.count_error(exc)
            self.get_logger().error(f"policy server answer refused ({exc.detail}; action_interface {self.interface}: "
                                    f"{self.action_size} values): {exc}", throttle_duration_sec=1.0)
            return
        limit = int(self.p["max_chunk_steps"])
        if limit:
            chunk = chunk[:limit]
        with self._lock:
            if generation != self._generation or not self.running:
                return  # asked before ~/stop or ~/reset: not this episode's
            msg = action_trajectory(chunk, self.period, self.base_frame, time_from_sec(stamp), self.action_names)
            self.pub_chunk.publish(msg)
            self._chunk_stamp, self._chunk_steps = stamp, len(chunk)
            self.counters["chunks_published"] += 1

    # ------------------------------------------------------------------ services, diagnostics
    def _srv_start(self, request, response):
        self.running = True
        response.success, response.message = True, "inferring"
        return response

    def _srv_stop(self, request, response):
        with self._lock:
            self.running = False
            self._generation += 1
        response.success, response.message = True, "stopped"
        return response

    def _srv_reset(self, request, response):
        with self._lock:
            self.running = False
            self._generation += 1
            self._chunk_stamp, self._chunk_steps = None, 0
        response.success, response.message = True, "reset: call ~/start"
        return response

    def status(self) -> tuple[str, str]:
        """(level, message) of /diagnostics."""
        link = self.link
        if link.state != "connected" or not link.client.connected:
            return "error", (f"policy server {link.client.uri} {link.state}: {link.last_error} "
                             f"(no new chunks: the robot halts; retrying)")
        if not self.running:
            return "ok", "connected, stopped (~/start)"
        if self.counters["chunks_published"] == 0:
            return "warn", "connected, waiting for observations" if self.waiting else "connected"
        return "ok", f"connected, last inference {link.latency_ms:.0f} ms"

    def _publish_diagnostics(self) -> None:
        level, text = self.status()
        meta = self.metadata if isinstance(self.metadata, dict) else {}
        values = {**self.counters, "state": self.link.state, "server_uri": self.link.client.uri,
                  "last_inference_ms": self.link.latency_ms, "running": self.running,
                  **{f"waiting.{k}": v for k, v in self.waiting.items()},
                  **{f"rejected.{k}": v for k, v in self.rejected.items()},
                  # a copy first (one C call under the GIL): the link thread adds keys meanwhile
                  **{f"bad_response.{k}": v for k, v in dict(self.bad_responses).items()},
                  **{f"metadata.{k}": v for k, v in meta.items() if isinstance(v, (str, int, float, bool))}}
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [diagnostic_status("policy_client", self.robot.name, level, text, values)]
        self.pub_diag.publish(msg)

    def shutdown(self) -> None:
        self.link.stop()


def main(args=None) -> None:
    run(PolicyClient, args=args, on_exit=lambda node: node.shutdown())


if __name__ == "__main__":
    main()
