"""actionground_node: the ActionGround corrector as a managed ROS 2 node.

Thin by design: parameters, message conversion (``msg_adapters``), callbacks
that store the latest state, one refinement per policy action (an event: the
refined action is published from the action callback), and a timer that
streams limit-safe joint commands at the robot rate.

Lifecycle: ``configure`` builds and validates the robot and every parameter
(all problems reported at once); ``activate`` waits for fresh joint states and
starts commanding from the measured position; ``deactivate`` halts smoothly
and holds; ``cleanup`` releases everything. With ``autostart`` (default) the
node configures and activates itself, so ``ros2 run`` alone is enough.

    ros2 run actionground_ros actionground_node --ros-args --params-file config/piper.yaml
"""

from __future__ import annotations

import dataclasses
import threading
import time
import traceback
from typing import Optional

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from builtin_interfaces.msg import Time
from rcl_interfaces.msg import SetParametersResult
from rosgraph_msgs.msg import Clock as ClockMsg
from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data, qos_policy_name_from_kind
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory

from actionground_ros.core import (ActionCounters, ActionGroundCorrector, ConfigError, ConfigIssue,
                                   ExecutionSupervisor, RobotModelError, StepStatus, TickOutput, WatchdogConfig)
from actionground_ros.core.supervisor import STATUS  # noqa: F401  (re-exported: the status table)
from actionground_ros.core.params import ROBOT_KEYS, build_from_params
from msg_adapters import (AdapterError, action_chunk_from_array, action_chunk_from_trajectory, array_from_action,
                          debug_status, diagnostic_status, joint_command_array, joint_command_state,
                          joint_state_sample, joint_trajectory_command, point_from_pose, pose_from_pose_stamped,
                          pose_stamped, time_from_sec, trajectory_point_count)
from rclpy.serialization import deserialize_message
from actionground_ros.core.interfaces import pose_action

from . import control_loop
from .parameters import ENVELOPE_PARAMS, NODE_PARAMS, declare_all
from .runtime import AutostartMixin, run

_RELIABLE = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=100)
_OUT = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=10)
_NODE_PARAM_NAMES = {p.name for p in NODE_PARAMS}
_NOT_LIVE = {p.name for p in NODE_PARAMS if not p.live}

class ActionGroundNode(AutostartMixin, LifecycleNode):
    """Managed node over :class:`~actionground_ros.core.ExecutionSupervisor`.

    The supervisor (ROS-free) decides everything between actions and commands; this node
    converts messages (``msg_adapters``), keeps the clock and the control-loop thread, and
    publishes what the supervisor returns.
    """

    def __init__(self, node_name: str = "actionground_node", **kwargs):
        super().__init__(node_name, **kwargs)
        self._param_issues, self._corrector_param_names = declare_all(self)
        self._params = {p.name: self.get_parameter(p.name).value for p in NODE_PARAMS}
        self.fatal: Optional[str] = None
        self._clock_taken = False
        self._lock = threading.RLock()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.pub_diag = None
        self.corrector: Optional[ActionGroundCorrector] = None
        self.sup: Optional[ExecutionSupervisor] = None
        self._counters_idle = ActionCounters()
        self.qos_incompatible: dict[str, int] = {}
        self._logged_status = "inactive"
        self._prepared = None
        if self.get_parameter("autostart").value:
            self._start_autostart()

    # ------------------------------------------------------------------ views on the supervisor
    @property
    def counters(self) -> ActionCounters:
        return self.sup.counters if self.sup is not None else self._counters_idle

    @property
    def streamer(self):
        return self.sup.streamer if self.sup is not None else None

    @property
    def executor_stalls(self) -> int:
        return self.sup.executor_stalls if self.sup is not None else 0

    @property
    def joint_state(self):
        """The newest accepted joint state (``ReceivedJointState``: sample, receive time [s]), or None."""
        return self.sup.js if self.sup is not None else None

    @property
    def object_position(self):
        """The object's position [m] (3,) in the base frame that the node holds, or None."""
        return self.sup.object_position if self.sup is not None else None

    @property
    def target_position(self):
        """The placement target's position [m] (3,) that the node holds, or None."""
        return self.sup.target_position if self.sup is not None else None

    # ------------------------------------------------------------------ helpers
    def now(self) -> float:
        """The node's clock [s] (sim time with use_sim_time): what every stamp is judged by."""
        return self.get_clock().now().nanoseconds * 1e-9

    def _p(self, name: str):
        # Node parameters are read on every callback: from a cache that the
        # parameter callback keeps current (rclpy's get_parameter costs ~10 us).
        return self._params[name]

    # ------------------------------------------------------------------ lifecycle
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        params = {name: self.get_parameter(name).value
                  for name in _NODE_PARAM_NAMES | set(self._corrector_param_names)}
        self._params = {name: params[name] for name in _NODE_PARAM_NAMES}
        issues: list[ConfigIssue] = list(self._param_issues)
        robot = config = None
        core_params = {k: v for k, v in params.items() if k in self._corrector_param_names or k in ROBOT_KEYS}
        try:
            robot, config, _ = build_from_params(core_params)
        except ConfigError as exc:
            issues.extend(exc.issues)
        except RobotModelError as exc:
            issues.append(ConfigIssue("robot_description" if params["robot_description"] else "robot",
                                      params["robot_description"][:80] or params["robot"], str(exc)))
        watchdog = WatchdogConfig.from_params(self._params)
        issues.extend(watchdog.issues(config.action.policy_period if config is not None else None))
        if params["gripper_interface"] not in ("fingers", "stroke"):
            issues.append(ConfigIssue("gripper_interface", params["gripper_interface"], "must be fingers or stroke"))
        elif params["gripper_interface"] == "stroke" and robot is not None and not robot.gripper_joint_names:
            issues.append(ConfigIssue("gripper_interface", "stroke",
                                      f"robot {robot.name} has no gripper joints: use fingers"))
        corrector = None
        if robot is not None and config is not None and not issues:
            try:
                corrector = ActionGroundCorrector(robot, config)
            except (ConfigError, RobotModelError) as exc:
                issues.extend(getattr(exc, "issues", [ConfigIssue("robot", params["robot"], str(exc))]))
        if issues:
            text = "\n".join(f"  - {i}" for i in issues)
            self.get_logger().error(f"configuration refused ({len(issues)} problem(s)); fix the params file:\n{text}")
            self.config_issues = issues
            return TransitionCallbackReturn.FAILURE
        self.config_issues = []
        self.robot = robot
        self.corrector = corrector
        rate = params["command_rate"] or robot.control_rate_hz
        self.command_period = 1.0 / rate
        with self._lock:
            self.sup = ExecutionSupervisor(corrector, self.command_period, watchdog)
            self.sup.hold, self.sup.shadow = bool(self._p("hold")), bool(self._p("shadow"))
        # The gripper as the robot's driver takes it: its finger joints, or one stroke joint
        # (piper_ros: 'gripper' in metres of stroke, half of it on each Piper finger).
        self._stroke = params["gripper_interface"] == "stroke"
        self._gripper_in = ((params["gripper_stroke_joint"],) if self._stroke else tuple(robot.gripper_joint_names))
        self.command_names = list(robot.arm_joint_names) + list(self._gripper_in)
        self._ee_js = None  # the joint state whose end-effector pose was published last
        self._make_entities(params)
        self.get_logger().info(f"configured: robot {robot.name}, mode {config.mode}, commands at {rate:g} Hz "
                               f"on {params['joint_command_topic']}, feedback from {params['joint_states_topic']}")
        return TransitionCallbackReturn.SUCCESS

    def _make_entities(self, p: dict) -> None:
        # The control loop (every topic in: policy actions, joint_states, scene poses, /clock
        # in sim; and the command timer) runs in a thread of its own that waits on just those
        # entities and drains every queued message per wake-up, as ros2_control and MoveIt
        # Servo keep their loop off the executor. rclpy's executors rebuild, in Python, a wait
        # set of every entity (lifecycle, parameter and our services) on each wake-up to
        # dispatch one callback (about 1 ms of CPU here): at the robot rate that work, and the
        # GIL it holds while an action waits, was most of the latency this node added
        # (measured: benchmarks/bench_node_latency.py). The executor keeps the slow side:
        # services, parameters, lifecycle transitions, diagnostics. Shared state is guarded by
        # self._lock.
        self._control = rclpy.create_node(f"{self.get_name()}_control", namespace=self.get_namespace(),
                                          context=self.context, start_parameter_services=False,
                                          enable_rosout=False, use_global_arguments=False)
        # Names resolved by this node, so its remaps (global and node-specific) apply.
        topic = self.resolve_topic_name
        c = self._control
        # States before actions: an action taken in the same wake-up as newer joint states is
        # refined from the newest one (after a late wake-up the older state would be stale).
        def sub(msg_type, name, callback, qos, raw=False):
            return (c.create_subscription(msg_type, name, callback, qos, raw=raw,
                                          event_callbacks=self._qos_events(name)), callback)

        self._control_subs = [
            # Best effort matches both reliable and best-effort publishers.
            sub(JointState, topic(p["joint_states_topic"]), self._on_joint_state, qos_profile_sensor_data),
            # A simulator publishes the scene at a fraction of the robot rate: each wake-up of
            # the executor for it would cost more than the pose itself (about 1 ms of Python).
            sub(PoseStamped, topic(p["object_pose_topic"]), self._on_object, qos_profile_sensor_data),
            sub(PoseStamped, topic(p["target_pose_topic"]), self._on_target, qos_profile_sensor_data),
            sub(Float64MultiArray, topic(p["action_topic"]), self._on_action, _RELIABLE),
            # Serialized: its size is judged before rclpy builds a Python object per point
            # (_on_action_stamped).
            sub(JointTrajectory, topic(p["action_stamped_topic"]), self._on_action_stamped, _RELIABLE, raw=True),
            sub(PoseStamped, topic(p["pose_target_topic"]), self._on_pose_target, _RELIABLE),
        ]
        # The control node is not spun: its subscriptions' QoS events (a publisher with an
        # incompatible QoS, fault case 60) are waited on by the control loop itself. (Handing
        # them to this node's executor made it spin: another node's callback group.)
        self._control_events = [handler for s, _ in self._control_subs for handler in s.event_handlers]
        self._take_clock_topic(c)
        # On this node's clock: simulated time (use_sim_time) paces the commands too.
        self._control_timer = c.create_timer(self.command_period, self._on_tick, clock=self.get_clock())
        self._control_stop = threading.Event()
        self._control_wake = c.create_guard_condition(lambda: None)
        self._services_own = [
            self.create_service(Trigger, "~/reset", self._srv_reset),
            self.create_service(SetBool, "~/set_shadow", self._srv_shadow),
            self.create_service(SetBool, "~/set_hold", self._srv_hold),
        ]
        self.pub_refined = self.create_lifecycle_publisher(Float64MultiArray, p["refined_action_topic"], _RELIABLE)
        self.pub_command = self.create_lifecycle_publisher(JointState, p["joint_command_topic"], _OUT)
        self.pub_command_array = self.create_lifecycle_publisher(Float64MultiArray, p["joint_command_array_topic"], _OUT)
        # Outputs for the peers' controllers; each is built only while someone listens.
        self.pub_arm_command = self.create_lifecycle_publisher(Float64MultiArray, p["arm_command_topic"], _OUT)
        self.pub_gripper_command = self.create_lifecycle_publisher(Float64MultiArray, p["gripper_command_topic"], _OUT)
        self.pub_trajectory = self.create_lifecycle_publisher(JointTrajectory, p["joint_trajectory_topic"], _OUT)
        self.pub_ee_pose = self.create_lifecycle_publisher(PoseStamped, p["ee_pose_topic"], _OUT)
        self.pub_ee_pose_command = self.create_lifecycle_publisher(PoseStamped, p["ee_pose_command_topic"], _OUT)
        self.pub_debug = self.create_lifecycle_publisher(DiagnosticStatus, p["debug_topic"], _OUT)
        self.pub_diag = self.create_lifecycle_publisher(DiagnosticArray, "/diagnostics", _OUT)
        # Diagnostics in wall time: a timer on simulated time wakes the executor at every
        # /clock message (1 kHz from a simulator) to find it is not due yet.
        self._timers_own = [self.create_timer(self._p("diagnostics_period"), self._publish_diagnostics,
                                              clock=Clock(clock_type=ClockType.STEADY_TIME))]
        self._control_thread = threading.Thread(target=self._control_loop, name="control", daemon=True)
        self._control_thread.start()

    def _qos_events(self, topic: str) -> SubscriptionEventCallbacks:
        def incompatible(event) -> None:
            self.qos_incompatible[topic] = self.qos_incompatible.get(topic, 0) + 1
            self.get_logger().error(
                f"a publisher on {topic} offers a QoS incompatible with this subscription (policy "
                f"{qos_policy_name_from_kind(event.last_policy_kind)}): none of its messages arrive; "
                "publish actions reliable, joint states reliable or best effort (fault case 60)")
        return SubscriptionEventCallbacks(incompatible_qos=incompatible)

    def _take_clock_topic(self, control) -> None:
        """With use_sim_time, /clock (published at the robot rate by a simulator) is taken by
        the control loop rather than the executor: the clock its timer runs on then advances
        without a hop through the executor, whose Python dispatch at 1 kHz fought this thread
        for the GIL (measured: Panda in sim, late ticks and stale-state holds). rclpy's
        TimeSource keeps owning the clock; only its subscription moves (restored on cleanup)."""
        ts = self._time_source
        if not (ts.ros_time_is_active and getattr(ts, "_clock_sub", None) is not None):
            return
        self.destroy_subscription(ts._clock_sub)
        ts._clock_sub = None
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
        # First in the list: the inputs taken after it are received on the new time (a tick
        # it makes due runs at the next wake-up, at once: rcl judged readiness in the wait).
        # Resolved by this node: a remapped /clock (several simulators on one domain) still applies.
        topic = self.resolve_topic_name("/clock")
        self._control_subs.insert(0, (control.create_subscription(ClockMsg, topic, ts.clock_callback, qos),
                                      ts.clock_callback))
        self._clock_taken = True

    def _control_loop(self) -> None:
        # The loop on rclpy's wait set (private API: see control_loop's docstring).
        control_loop.run(self, drain=_RELIABLE.depth)  # at most a queue's depth per input per wake-up

    def _die(self, why: str) -> None:
        self.fatal = why
        self.get_logger().fatal(f"control loop stopped ({why}\n{traceback.format_exc()}); "
                                "shutting down: the robot's driver holds when the commands stop")
        rclpy.try_shutdown(context=self.context)

    def _stop_control(self) -> None:
        if getattr(self, "_control", None) is not None:
            self._control_stop.set()
            self._control_wake.trigger()
            self._control_thread.join(timeout=2.0)
            if self._control_thread.is_alive():
                # Stuck in a callback: leave its entities to the process exit rather than
                # destroying them under it.
                self.get_logger().error("control loop did not stop within 2 s; its entities are left in place")
            else:
                self._control.destroy_node()
            self._control = None
            if self._clock_taken:
                self._clock_taken = False
                if self.context.ok() and self._time_source.ros_time_is_active:
                    self._time_source._subscribe_to_clock_topic()  # /clock back to the executor

    def destroy_node(self) -> None:
        self._stop_control()
        super().destroy_node()

    def _destroy_entities(self) -> None:
        self._stop_control()
        for srv in getattr(self, "_services_own", []):
            self.destroy_service(srv)
        for timer in getattr(self, "_timers_own", []):
            self.destroy_timer(timer)
        for name in ("pub_refined", "pub_command", "pub_command_array", "pub_arm_command", "pub_gripper_command",
                     "pub_trajectory", "pub_ee_pose", "pub_ee_pose_command", "pub_debug", "pub_diag"):
            pub = getattr(self, name, None)
            if pub is not None:
                self.destroy_lifecycle_publisher(pub)
                setattr(self, name, None)
        self._services_own, self._timers_own = [], []

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        deadline = time.monotonic() + self._p("activation_timeout")
        # The control loop keeps taking joint states (and /clock in sim) meanwhile: wait for a
        # fresh state that the one before it agrees with.
        while self._start_blocked() and time.monotonic() < deadline:
            if not self.context.ok():
                return TransitionCallbackReturn.FAILURE  # shutting down
            time.sleep(0.002)
        with self._lock:
            out, why = self.sup.activate(self.now())
            if why is not None:
                self.get_logger().error(f"activate refused: {why} (joint_states on {self._p('joint_states_topic')}, "
                                        f"activation_timeout {self._p('activation_timeout')} s)")
                return TransitionCallbackReturn.FAILURE
            self._prepared = None
            ret = super().on_activate(state)
            self._emit(out)  # the first command is the measured position
        self.get_logger().info("active: streaming from the measured position"
                               + (" (shadow: nothing published until shadow is off)" if self.sup.shadow else ""))
        return ret

    def _start_blocked(self) -> Optional[str]:
        with self._lock:
            return "not configured" if self.sup is None else self.sup.start_ready(self.now())

    def _brake_to_rest(self, why: str) -> None:
        """Smooth halt, streamed to the end by the control loop's ticks (the one path every
        command takes); then nothing more goes out."""
        with self._lock:
            self.sup.begin_deactivate()
        stop_by = time.monotonic() + 5.0
        while self.sup.active and time.monotonic() < stop_by and self.context.ok():
            time.sleep(self.command_period / 2)
        with self._lock:
            if self.sup.active:
                self.get_logger().error(f"{why}: the arm did not come to rest within 5 s; commands stop now")
            self.sup.stop()

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._brake_to_rest("deactivate")
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        # The loop is stopped before taking the lock: it may be waiting for it, and its
        # entities must not be destroyed under it.
        self._stop_control()
        with self._lock:
            self._destroy_entities()
            self.corrector = None
            self.sup = None
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self.sup is not None and self.sup.active and getattr(self, "_control", None) is not None:
            self._brake_to_rest("shutdown")  # from active: as deactivate, then quiet
        elif self.sup is not None:
            with self._lock:
                self.sup.stop()
        self._stop_control()  # before the lock, as in on_cleanup
        with self._lock:
            self._destroy_entities()
        return TransitionCallbackReturn.SUCCESS

    # ------------------------------------------------------------------ parameters
    def _on_set_parameters(self, params) -> SetParametersResult:
        changes = {p.name: p.value for p in params if p.name in self._corrector_param_names}
        node_changes = {p.name: p.value for p in params if p.name in _NODE_PARAM_NAMES}
        active = self.sup is not None and self.sup.active
        if active and any(p.name == "use_sim_time" and p.value != self._time_source.ros_time_is_active
                          for p in params):
            # The command timer runs on this node's clock: switching it mid-motion would stop the
            # commands dead, with no tick left to run a watchdog.
            return SetParametersResult(successful=False, reason=(
                "use_sim_time cannot change while active: deactivate, set, activate"))
        frozen = sorted(n for n in node_changes if n in _NOT_LIVE) + sorted(n for n in changes if n in ENVELOPE_PARAMS)
        frozen = [n for n in frozen if (node_changes.get(n, changes.get(n)) != self._current(n))]
        if active and frozen:
            # A streamer mid-motion cannot take new limits or watchdogs without a jump or a gap in
            # its guarantees: they apply at the next activation.
            return SetParametersResult(successful=False, reason=(
                f"{', '.join(frozen)}: safety limits and watchdogs cannot change while active; "
                "deactivate, set, activate (they apply from the measured position)"))
        new = None
        if self.corrector is not None and changes:
            try:
                new = self.corrector.config.replace(**{k: tuple(v) if isinstance(v, list) else v
                                                       for k, v in changes.items()})
            except ConfigError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        if self.sup is not None:
            merged = dict(self._params, **node_changes)
            watchdog = WatchdogConfig.from_params(merged)
            period = (new or self.corrector.config).action.policy_period
            problems = watchdog.issues(period)
            if problems:
                return SetParametersResult(successful=False, reason="; ".join(str(i) for i in problems))
        with self._lock:
            if new is not None:
                self.corrector.configure(new)
            # Read-only ones never get here (rclpy refuses them); ranges were checked by rclpy.
            self._params.update(node_changes)
            if self.sup is not None:
                self.sup.watchdog = WatchdogConfig.from_params(self._params)
                if "hold" in node_changes:
                    self.sup.set_hold(node_changes["hold"])
                if "shadow" in node_changes:
                    self.sup.set_shadow(node_changes["shadow"])
        return SetParametersResult(successful=True)

    def _current(self, name: str):
        if name in self._params:
            return self._params[name]
        try:
            return self.get_parameter(name).value
        except Exception:  # not declared yet
            return None

    # ------------------------------------------------------------------ state in
    def _fresh_state(self) -> bool:
        with self._lock:
            return self.sup is not None and self.sup.fresh_state(self.now())

    def _on_joint_state(self, msg: JointState) -> None:
        with self._lock:  # against activation, ~/reset and parameter changes from the executor
            if self.sup is None:
                return
            try:
                sample = joint_state_sample(msg, self.robot.arm_joint_names, self._gripper_in,
                                            partial_fields=self._p("joint_states_partial_fields"))
            except AdapterError as exc:
                self.sup.counters.state_rejected[exc.reason] += 1
                return
            if self._stroke and sample.has_optional:
                sample = self._fingers_from_stroke(sample)
            self.sup.take_joint_state(sample, self.now(), clock_follows_stamps=self._clock_taken)

    def _fingers_from_stroke(self, sample):
        """A sample with one stroke joint [m] as the robot's finger joints (the model's layout)."""
        r, n = self.robot, self.robot.n_arm
        signs = r.gripper_signs
        finger0 = r.finger_from_stroke(float(sample.position[n]))
        position = np.concatenate([sample.position[:n], signs * finger0])
        velocity, effort = sample.velocity, sample.effort
        if velocity is not None and len(velocity) > n:
            velocity = np.concatenate([velocity[:n], signs * (float(velocity[n]) / len(signs))])
        if effort is not None and len(effort) > n:
            effort = np.concatenate([effort[:n], np.full(len(signs), float(effort[n]))])
        return dataclasses.replace(sample, position=position, velocity=velocity, effort=effort)

    def _prepare_state(self) -> None:
        """The part of the next refinement that depends on the state alone (kinematics, M(q),
        weights), done ahead for the newest joint state so that a policy action waits only for
        its own part. Once per wake-up of the control loop, after its tick: not per sample of
        a backlog, and never before a command that is due."""
        sup = self.sup
        if sup is None:
            return
        js = sup.js
        if js is None or js is self._prepared or not sup.active:
            return
        self._prepared = js
        with self._lock:
            sup.prepare()

    def _on_object(self, msg: PoseStamped) -> None:
        self._pose(msg, "object")

    def _on_target(self, msg: PoseStamped) -> None:
        self._pose(msg, "target")

    def _pose(self, msg: PoseStamped, what: str) -> None:
        with self._lock:
            if self.sup is None:
                return
            try:
                stamp, xyz = point_from_pose(msg, self._p("base_frame"))
            except AdapterError as exc:
                self.sup.counters.state_rejected[f"{what}_{exc.reason}"] += 1
                return
            # Aged by its stamp (scene_timeout): a perception that stops is noticed.
            self.sup.take_scene(**{f"{what}_position": xyz}, stamp=stamp, now=self.now())

    # ------------------------------------------------------------------ actions in
    def _on_action(self, msg: Float64MultiArray) -> None:
        with self._lock:
            if self.sup is None:
                return
            now = self.now()
            try:
                actions = action_chunk_from_array(msg, self.sup.corrector.reader.size)
            except AdapterError as exc:
                self.sup.reject_input(exc.reason)
                return
            self._emit(self.sup.take_actions(actions, now))

    def _on_action_stamped(self, raw) -> None:
        # One step per control period over max_chunk_horizon at most (steps closer than that are
        # never all executed): a longer message is refused before it is deserialized, which
        # costs ~10 us per point in this thread (a trajectory of 10^5 points stopped the
        # commands for 1.4 s; the Piper bridge e-stops after 0.5 s without one).
        n = trajectory_point_count(raw)
        with self._lock:
            if self.sup is None:
                return
            most = int(self.sup.watchdog.max_chunk_horizon / self.command_period + 1e-9) + 1
            if n is not None and n > most:
                self.sup.reject_input("chunk_too_long", n)
                return
        if isinstance(raw, JointTrajectory):
            msg = raw  # (a caller in-process)
        else:
            try:
                msg = deserialize_message(raw, JointTrajectory)
            except Exception:  # noqa: BLE001 - whatever rclpy raises on bytes it cannot read
                with self._lock:
                    if self.sup is not None:
                        self.sup.reject_input("wrong_type")
                return
        with self._lock:
            if self.sup is None:
                return
            now = self.now()
            try:
                stamp, frame, actions, offsets = action_chunk_from_trajectory(msg, self.sup.corrector.reader.names)
            except AdapterError as exc:
                self.sup.reject_input(exc.reason, max(1, len(msg.points)))
                return
            # Stamp zero is "unstamped" (as a JointTrajectory to ros2_control: start on receipt):
            # its steps are due from now on, not from time 0 (which would make them all stale).
            self._emit(self.sup.take_actions(actions, now, offsets=offsets, stamp=stamp if stamp > 0.0 else None,
                                             frame_ok=frame in ("", self._p("base_frame"))))

    def _on_pose_target(self, msg: PoseStamped) -> None:
        """An absolute end-effector target (``action.interface`` ee_absolute): one action, the
        gripper at its last command (the policy's open value before any)."""
        with self._lock:
            if self.sup is None:
                return
            now = self.now()
            act = self.sup.corrector.config.action
            if act.interface != "ee_absolute":
                self.sup.reject_input("wrong_interface")  # a pose means nothing to another interface
                return
            try:
                stamp, xyz, quat = pose_from_pose_stamped(msg, self._p("base_frame"))
            except AdapterError as exc:
                self.sup.reject_input(exc.reason)
                return
            action = pose_action(xyz, quat, act.rotation_format, self._gripper_kept())
            if action is None:
                self.sup.reject_input("not_a_rotation")
                return
            self._emit(self.sup.take_actions(action[None, :], now, stamp=stamp if stamp > 0.0 else None))

    def _gripper_kept(self) -> float:
        """The gripper value [policy units] of a pose target: the last refined step's; after a
        ~/reset (the corrector's episode is new) the gripper command the robot last got, else
        the measured opening; the policy's open value only with none of these. (Open was taken
        after every reset: a held object was dropped by the next pose target.)"""
        c, sup = self.sup.corrector, self.sup
        g = c.last_gripper_command
        if g is not None:
            return g
        opening = sup.gripper_target
        if opening is None and sup.js is not None and sup.js.sample.has_optional:
            opening = float(sup.js.sample.position[self.robot.n_arm])
        g = c.gripper_command_of(opening) if opening is not None else None
        return c.config.action.gripper_open if g is None else g

    # ------------------------------------------------------------------ out
    def _on_tick(self) -> None:
        with self._lock:
            if self.sup is None or not self.sup.active:
                return
            # The monotonic clock tells a step of the node's clock (NTP, a /clock jump) from a
            # stall of this process (ExecutionSupervisor.tick).
            self._emit(self.sup.tick(self.now(), monotonic=time.monotonic()))
            self._publish_ee_pose()
            code = self.sup.status_code()
            if code != self._logged_status:
                self._log_status(code)

    def _log_status(self, code: str) -> None:
        """A change of status is logged once (the status itself is on /diagnostics): an operator
        reading the log sees a fault, a stale state or a timeout when it happens."""
        previous, self._logged_status = self._logged_status, code
        _, level, message = self.sup.status()
        text = f"status {previous} -> {code}: {message}"
        if level == "error":
            braking = "braking to rest through the limiter, then " if self.sup.fault_braking else ""
            self.get_logger().error(f"FAULT: {self.sup.fault}; {braking}no joint commands until ~/reset")
        elif level == "warn" and code not in ("hold", "shadow"):  # the switches log their own call
            self.get_logger().warning(text)
        elif previous in ("fault", "joint_states_stale", "action_timeout"):
            self.get_logger().info(text)

    def _emit(self, out: Optional[TickOutput]) -> None:
        """Publish what the supervisor produced (under the lock)."""
        if out is None:
            return
        for result, a_raw in out.steps:
            if result.status == StepStatus.OK:
                self.pub_refined.publish(array_from_action(result.action))
            # Formatting the record costs more than the refinement: only for a listener.
            if self.pub_debug.get_subscription_count() > 0:
                self.pub_debug.publish(debug_status(result, a_raw))
        if out.command is not None:
            self._publish_command(out.command, out.gripper, out.stamp)

    def _publish_command(self, arm: np.ndarray, gripper: Optional[float], at: Optional[float] = None) -> None:
        """One limited command (the streamer's), in every form the peers' drivers take, stamped
        with the time it is the position for (``at`` [s], the stream's grid; now when None)."""
        positions = list(arm.tolist())
        n = self.robot.n_arm
        g = None
        if self.robot.gripper_joint_names:
            g = gripper if gripper is not None else self.robot.gripper_range[1]
            if self._stroke:
                positions.append(self.robot.gripper_stroke(g))
            else:
                positions += [float(s) * g for s in self.robot.gripper_signs]
        stamp = self.get_clock().now().to_msg() if at is None else time_from_sec(at)
        # Gripper neither measured nor commanded yet: left out of the JointState (drivers map by
        # name) rather than commanded open, which could drop what it holds. The array form has
        # a fixed size (a forward controller): it carries the default opening.
        names = self.command_names if gripper is not None else self.command_names[:n]
        self.pub_command.publish(joint_command_state(names, positions[: len(names)], stamp))
        if self.pub_command_array.get_subscription_count() > 0:
            self.pub_command_array.publish(joint_command_array(positions))
        if self.pub_arm_command.get_subscription_count() > 0:
            self.pub_arm_command.publish(joint_command_array(positions[:n]))
        if gripper is not None and self.pub_gripper_command.get_subscription_count() > 0:
            self.pub_gripper_command.publish(joint_command_array(positions[n:n + 1]))
        if self.pub_trajectory.get_subscription_count() > 0:
            # Stamp zero: "start on receipt" (a stamp of this clock could be in the controller's
            # past on another machine, and a trajectory entirely in the past is dropped).
            self.pub_trajectory.publish(joint_trajectory_command(
                self.robot.arm_joint_names, positions[:n], self.sup.streamer.velocity.tolist(),
                self._p("trajectory_time_from_start"), Time()))
        if self.pub_ee_pose_command.get_subscription_count() > 0:
            p, quat = self.sup.ee_pose(arm, gripper)
            self.pub_ee_pose_command.publish(pose_stamped(self._p("base_frame"), p, quat, stamp))

    def _publish_ee_pose(self) -> None:
        """The measured end-effector pose, once per new joint state, stamped as it (under the lock)."""
        js = self.sup.js
        if js is None or js is self._ee_js or self.pub_ee_pose.get_subscription_count() == 0:
            return
        self._ee_js = js
        sample = js.sample
        n = self.robot.n_arm
        finger0 = float(sample.position[n]) if sample.has_optional and self.robot.gripper_joint_names else None
        p, quat = self.sup.ee_pose(sample.position[:n], finger0)
        self.pub_ee_pose.publish(pose_stamped(self._p("base_frame"), p, quat, time_from_sec(sample.stamp)))

    # ------------------------------------------------------------------ services
    def _srv_reset(self, request, response):
        with self._lock:
            if self.sup is None:
                response.success, response.message = False, "not configured"
                return response
            response.success, response.message = self.sup.reset(self.now())
        if not response.success:
            self.get_logger().error(response.message)
        return response

    def _srv_shadow(self, request, response):
        result = self.set_parameters([rclpy.parameter.Parameter("shadow", value=bool(request.data))])[0]
        response.success = result.successful
        response.message = f"shadow {'on' if request.data else 'off'}" if result.successful else result.reason
        return response

    def _srv_hold(self, request, response):
        result = self.set_parameters([rclpy.parameter.Parameter("hold", value=bool(request.data))])[0]
        response.success = result.successful
        response.message = f"hold {'on' if request.data else 'off'}" if result.successful else result.reason
        return response

    # ------------------------------------------------------------------ diagnostics
    def status_code(self) -> str:
        if self.sup is None:
            return "inactive"
        return self.sup.status_code()

    def _publish_diagnostics(self) -> None:
        if self.pub_diag is None or self.sup is None:
            return
        with self._lock:  # one consistent snapshot: the counters add up (the loop updates them)
            _, level, message = self.sup.status()
            values = self.sup.values()
            values.update({f"qos_incompatible.{t}": n for t, n in self.qos_incompatible.items()})
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [diagnostic_status(f"{self.get_name()}: actionground", self.robot.name, level, message, values)]
        self.pub_diag.publish(msg)


def main(args=None) -> None:
    nodes = []
    run(ActionGroundNode, args, on_exit=nodes.append)
    if nodes and nodes[0].fatal:
        raise SystemExit(f"actionground_node: control loop stopped: {nodes[0].fatal}")


if __name__ == "__main__":
    main()
