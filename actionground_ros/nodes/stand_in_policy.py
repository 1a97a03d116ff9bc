"""stand_in_policy: a STAND-IN for a frozen VLA policy (it is not one).

It publishes what a VLA wrapper publishes - by default a 7-D delta end-effector
action (``std_msgs/Float64MultiArray``) at the policy rate - from a scripted
expert with the paper's injectable failure modes, from the learned stand-in
(``policy:=learned``: a behaviour-cloning MLP trained on that expert, numpy inference,
:mod:`actionground_ros.sim.learned`), or replays a recorded action stream.
``policy:=learned_chunk`` is its chunked variant: every ``replan_every`` (6) policy periods it
publishes a chunk of H (16) actions as a ``trajectory_msgs/JointTrajectory`` on
``action_stamped_topic``, stamped with the time of the joint state it acted on, which
actionground_node places on its chunk timeline (the newer chunk takes over the older
one's remaining steps). Observations: ``joint_states`` (the TCP by forward kinematics of the
same robot description) and the object/target poses. State callbacks store;
a timer at the policy period (sim time under ``use_sim_time``) acts; both run
on the node's single-threaded executor.

``action_interface`` (and ``rotation_format``) say which action space it speaks, as
the corrector's ``action.interface``: the expert plans in policy units and its action
is converted exactly at the measured joint state it was planned from
(:class:`~actionground_ros.sim.interface_out.ActionConverter`: metres and radians, the
goal pose, the joint target of one DLS step, or the joint velocity reaching it in one
policy period), published as ``action_size`` values. Injected failures (noise, biases)
act in the expert's policy units, before the conversion.

Services: ``~/reset`` (new episode: re-seeded from ``seed``, the plan
restarts, publishing stops until ``~/start``), ``~/start``, ``~/stop``.
``~/status`` (diagnostic_msgs/DiagnosticStatus) says the plan stage, steps,
whether the plan is done and the action interface, once per action.

    ros2 run actionground_ros stand_in_policy --ros-args -p failures:="noise=0.2" -p seed:=3
    ros2 run actionground_ros stand_in_policy --ros-args -p action_interface:=joint_absolute
    ros2 run actionground_ros stand_in_policy --ros-args -p policy:=learned_chunk
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from actionground_ros.core import ConfigIssue, DynamicsOracle, ExecutionConfig, RobotModel
from actionground_ros.core.config import ACTION_INTERFACES, ROTATION_FORMATS
from actionground_ros.robot_defaults import BUILTIN_ROBOTS, robot_defaults
from actionground_ros.sim.interface_out import ActionConverter
from actionground_ros.sim.learned import POLICIES, REPLAN_EVERY, learned_policy
from actionground_ros.sim.policies import GRASP_OFFSET, FailureModes, ReplayPolicy, ScriptedExpert
from msg_adapters import (AdapterError, action_trajectory, array_from_action, diagnostic_status, joint_state_sample,
                          point_from_pose, time_from_sec)

from actionground_ros.sim.episode import CLOSE_STEPS, MAX_ACTION

from .parameters import NodeParam, declare_params
from .runtime import run

POLICY_PARAMS = (
    NodeParam("robot", "piper", "built-in robot: piper or panda (for the TCP by forward kinematics)", read_only=True,
              choices=BUILTIN_ROBOTS),
    NodeParam("failures", "none", 'injected failure modes and error models, e.g. "noise=0.2", "placement_bias=0.03:0,overshoot" or "drift=0.9:0.2,chunk_offset=0.1,mode_switch=0.2" (docs/simulation.md; applies at ~/reset)'),
    NodeParam("seed", 0, "seed of the next ~/reset (noise and error models)", "", 0, 2 ** 31 - 1),
    NodeParam("policy", "expert", "the stand-in: expert (the scripted expert), learned (the behaviour-cloning MLP trained on it, one action per step) or learned_chunk (its chunked variant: H-step chunks on action_stamped_topic every replan_every steps; action_interface ee_delta_normalized) (applies at ~/reset)", choices=POLICIES),
    NodeParam("replan_every", REPLAN_EVERY, "policy learned_chunk: a new chunk every this many policy periods (the lockstep schedule's k; its chunk is trained to run 8 open loop: fewer leave the chunk's delivery latency a margin, see sim/learned.py REPLAN_EVERY)", "", 1, 16),
    NodeParam("replay_file", "", "play this recorded action stream (.npy or .csv, K x 7, policy units; converted to action_interface as the expert's) instead of the expert", read_only=True),
    NodeParam("action_interface", "ee_delta_normalized", "the action space published (the corrector's action.interface): " + ", ".join(ACTION_INTERFACES) + "; the expert's normalized action converted exactly at the measured joint state, failures injected before (applies at ~/reset)", choices=ACTION_INTERFACES),
    NodeParam("rotation_format", "rotvec", "action_interface ee_absolute: the rotation's layout, " + ", ".join(ROTATION_FORMATS) + " ([x, y, z, w]) (the corrector's action.rotation_format; applies at ~/reset)", choices=ROTATION_FORMATS),
    NodeParam("policy_period", 0.05, "time between actions (the corrector's action.policy_period; joint_velocity's dt)", "s", 0.01, 1.0, read_only=True),
    NodeParam("position_scale", 0.05, "metres per action unit (the corrector's action.position_scale)", "m", 1e-4, 1.0, read_only=True),
    NodeParam("rotation_scale", 0.5, "radians per action unit of the rotation (the corrector's action.rotation_scale)", "rad", 1e-6, math.pi, read_only=True),
    NodeParam("ik_damping", ExecutionConfig().ik_damping, "joint interfaces: damping of the DLS step to the joint target (the corrector's execution.ik_damping)", "m", 1e-6, 1.0, read_only=True),
    NodeParam("close_steps", CLOSE_STEPS, "steps the expert waits while the gripper closes or opens (applies at ~/reset)", "", 0, 100),
    NodeParam("place_height", 0.0225, "TCP height above the plate top + grasp offset when releasing: half the cube + 5 mm (applies at ~/reset)", "m", 0.0, 0.2),
    NodeParam("max_action", MAX_ACTION, "the expert's speed cap per component before noise (applies at ~/reset)", "", 0.01, 1.0),
    NodeParam("grasp_height", float("nan"), "TCP height above the object position at the grasp (NaN: the robot's, Piper -0.005, Panda 0.01)", "m", read_only=True),
    NodeParam("autostart", False, "publish from startup (otherwise from ~/start)", read_only=True),
    NodeParam("action_topic", "policy/action", "action out: std_msgs/Float64MultiArray (the interface's size: 7, 8 for an ee_absolute quaternion, arm joints + 1 for the joint interfaces)", read_only=True),
    NodeParam("action_stamped_topic", "policy/action_stamped", "policy learned_chunk: action chunks out, trajectory_msgs/JointTrajectory stamped with the joint state's time", read_only=True),
    NodeParam("joint_states_topic", "", "joint_states in (empty: the robot's, joint_states_single for the Piper)", read_only=True),
    NodeParam("object_pose_topic", "scene/object_pose", "object pose in", read_only=True),
    NodeParam("target_pose_topic", "scene/target_pose", "plate pose in", read_only=True),
    NodeParam("base_frame", "", "frame_id the poses must carry (empty: the robot's base)", read_only=True),
)


_CHOICES = {p.name: p.choices for p in POLICY_PARAMS if p.choices}


def _check_params(p: dict) -> list:
    """The failure-mode text, checked with the declaration's problems."""
    try:
        FailureModes.parse(p["failures"])
    except ValueError as exc:
        return [ConfigIssue("failures", p["failures"], str(exc))]
    reason = _chunk_interface(p["policy"], p["action_interface"])
    return [ConfigIssue("policy", p["policy"], reason)] if reason else []


def _chunk_interface(policy: str, interface: str) -> Optional[str]:
    """Why ``policy`` cannot speak ``interface`` (None: it can). A chunk's later steps would be
    converted at a joint state nobody has measured yet: the chunked stand-in speaks policy units."""
    if policy == "learned_chunk" and interface != "ee_delta_normalized":
        return (f"policy learned_chunk publishes chunks in ee_delta_normalized, not {interface}: "
                "use policy learned for another action_interface")
    return None


def _refusal(name: str, value) -> Optional[str]:
    """Why a live change of parameter ``name`` to ``value`` is refused (None: accepted)."""
    if name == "failures":
        try:
            FailureModes.parse(value)
        except ValueError as exc:
            return f"failures: {exc}"
    if name in _CHOICES and value not in _CHOICES[name]:
        return f"{name}={value!r}: choose one of {', '.join(_CHOICES[name])}"
    return None


def _chunk_refusal(p: dict, name: str, value) -> Optional[str]:
    """A live change that would pair learned_chunk with another interface at the next reset."""
    if name in ("policy", "action_interface"):
        q = {**p, name: value}
        return _chunk_interface(q["policy"], q["action_interface"])
    return None


class StandInPolicy(Node):
    """Scripted expert or replay behind ROS topics (see the module docstring)."""

    def __init__(self, node_name: str = "stand_in_policy", **kwargs):
        super().__init__(node_name, **kwargs)
        self.p = declare_params(self, POLICY_PARAMS, _check_params)
        defaults = robot_defaults(self.p["robot"])
        self.robot = RobotModel.builtin(self.p["robot"])
        self.oracle = DynamicsOracle(self.robot)
        self.base_frame = self.p["base_frame"] or defaults.base_frame
        self.policy = self._make_policy(self.p["failures"])
        self.converter = self._make_converter()
        self._q_full = self.robot.neutral_q()
        self._q: Optional[np.ndarray] = None
        self._q_stamp = 0.0
        self._object: Optional[np.ndarray] = None
        self._target: Optional[np.ndarray] = None
        self.running = bool(self.p["autostart"])
        self.steps = 0
        self._since_chunk: Optional[int] = None  # learned_chunk: policy periods since its last chunk
        self.rejected: dict[str, int] = {}

        self.pub_action = self.create_publisher(Float64MultiArray, self.p["action_topic"],
                                                QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        self.pub_chunk = self.create_publisher(JointTrajectory, self.p["action_stamped_topic"],
                                               QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        self.pub_status = self.create_publisher(DiagnosticStatus, "~/status", 10)
        self.create_subscription(JointState, self.p["joint_states_topic"] or defaults.joint_states_topic,
                                 self._on_joint_state, qos_profile_sensor_data)
        self.create_subscription(PoseStamped, self.p["object_pose_topic"], self._on_object, 10)
        self.create_subscription(PoseStamped, self.p["target_pose_topic"], self._on_target, 10)
        for name, cb in (("reset", self._srv_reset), ("start", self._srv_start), ("stop", self._srv_stop)):
            self.create_service(Trigger, f"~/{name}", cb)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.create_timer(float(self.p["policy_period"]), self._on_tick)
        self.get_logger().info(f"STAND-IN policy (not a VLA): {self.policy.label}, "
                               f"{1 / self.p['policy_period']:.0f} Hz on {self.pub_action.topic_name} "
                               f"({self._interface_label()})")

    def _make_converter(self) -> ActionConverter:
        """The policy's action (policy units) in ``action_interface`` (sim/interface_out.py)."""
        p = self.p
        ex = ExecutionConfig()
        return ActionConverter(self.robot, p["action_interface"], p["rotation_format"], float(p["position_scale"]),
                               float(p["rotation_scale"]), float(p["policy_period"]), float(p["ik_damping"]),
                               ex.max_linear_speed, ex.max_angular_speed)

    def _interface_label(self) -> str:
        c = self.converter
        fmt = f", {c.rotation_format}" if c.interface == "ee_absolute" else ""
        return f"{c.interface}{fmt}: {c.size} values"

    def _make_policy(self, failures: str):
        if self.p["replay_file"]:
            return ReplayPolicy.load(self.p["replay_file"])
        if self.p["policy"] != "expert":
            return learned_policy(self.p["robot"], self.p["policy"], float(self.p["position_scale"]),
                                 FailureModes.parse(failures), seed=int(self.p["seed"]))
        grasp = float(self.p["grasp_height"])
        if not np.isfinite(grasp):
            grasp = GRASP_OFFSET[self.p["robot"]]
        return ScriptedExpert(float(self.p["position_scale"]), FailureModes.parse(failures), seed=int(self.p["seed"]),
                              close_steps=int(self.p["close_steps"]), place_height=float(self.p["place_height"]),
                              grasp_offset=(0.0, 0.0, grasp), max_action=float(self.p["max_action"]))

    # ------------------------------------------------------------------ inputs (store only)
    def _reject(self, reason: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1
        self.get_logger().warn(f"observation rejected ({reason}); acting on the last good one",
                               throttle_duration_sec=1.0)

    def _on_joint_state(self, msg: JointState) -> None:
        try:
            s = joint_state_sample(msg, self.robot.arm_joint_names)
        except AdapterError as exc:
            self._reject(exc.reason)
            return
        self._q, self._q_stamp = s.position, s.stamp

    def _on_object(self, msg: PoseStamped) -> None:
        try:
            self._object = point_from_pose(msg, self.base_frame)[1]
        except AdapterError as exc:
            self._reject(exc.reason)

    def _on_target(self, msg: PoseStamped) -> None:
        try:
            self._target = point_from_pose(msg, self.base_frame)[1]
        except AdapterError as exc:
            self._reject(exc.reason)

    def _on_set_parameters(self, params) -> SetParametersResult:
        for p in params:
            reason = _refusal(p.name, p.value) or _chunk_refusal(self.p, p.name, p.value)
            if reason is not None:
                return SetParametersResult(successful=False, reason=reason)
        for p in params:
            if p.name in self.p:
                self.p[p.name] = p.value
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ acting
    def _on_tick(self) -> None:
        if not self.running:
            return
        q = self._q
        if q is None or self._object is None or self._target is None:
            return  # no observation yet: a policy without an observation says nothing
        self._q_full[self.robot.arm_q_index] = q
        tcp = self.oracle.fk(self._q_full).translation
        if getattr(self.policy, "variant", "") == "learned_chunk":
            self._chunk_tick(tcp)
        else:
            a = self.policy.act(tcp, self._object, self._target)  # policy units (failures injected here)
            if not self.converter.identity:
                a = self.converter.convert(a, q)  # at the joint state it was planned from
            self.pub_action.publish(array_from_action(a, self.converter.size))
        self.steps += 1
        stage = getattr(self.policy, "stage_name", None) or getattr(self.policy, "variant", "replay")
        self.pub_status.publish(diagnostic_status("stand_in_policy", self.robot.name, "ok", self.policy.label,
                                                  {"step": self.steps, "stage": stage, "done": self.policy.done,
                                                   "interface": self.converter.interface,
                                                   **{f"rejected.{k}": v for k, v in self.rejected.items()}}))

    def _chunk_tick(self, tcp: np.ndarray) -> None:
        """learned_chunk: a new chunk every ``replan_every`` ticks, dated at the joint state it
        saw (stamp zero would mean "due from receipt"; a joint state always has a stamp here).
        The chunk lands after its observation's instant (actionground_node has ticked on that
        /clock already), so the previous chunk's steps run until then: replanning before its
        8 trained steps are used up keeps them from its less reliable rest (REPLAN_EVERY)."""
        pol = self.policy
        since = self._since_chunk
        if since is not None and since + 1 < int(self.p["replan_every"]):
            self._since_chunk = since + 1
            return
        chunk = pol.act_chunk(tcp, self._object, self._target, 0 if since is None else since + 1)
        self._since_chunk = 0
        stamp = self._q_stamp if self._q_stamp > 0.0 else self.get_clock().now().nanoseconds * 1e-9
        self.pub_chunk.publish(action_trajectory(chunk, float(self.p["policy_period"]), self.base_frame,
                                                 time_from_sec(stamp)))

    def _srv_reset(self, request, response):
        self.running = False
        try:
            self.policy = self._make_policy(self.p["failures"])
            self.converter = self._make_converter()
        except (ValueError, OSError) as exc:
            response.success, response.message = False, str(exc)
            return response
        self.policy.reset(int(self.p["seed"]))
        self.steps = 0
        self._since_chunk = None
        response.success, response.message = True, (f"{self.policy.label}, seed {self.p['seed']}, "
                                                     f"{self._interface_label()}: call ~/start")
        return response

    def _srv_start(self, request, response):
        self.running = True
        response.success, response.message = True, "publishing actions"
        return response

    def _srv_stop(self, request, response):
        self.running = False
        response.success, response.message = True, "stopped"
        return response


def main(args=None) -> None:
    run(StandInPolicy, args=args)


if __name__ == "__main__":
    main()
