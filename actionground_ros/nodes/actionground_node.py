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

import collections
import threading
import time
import traceback
from typing import Optional

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rosgraph_msgs.msg import Clock as ClockMsg
from rclpy.clock import Clock, ClockType
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.signals import SignalHandlerGuardCondition
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory

from actionground_ros.core import (ActionGroundCorrector, ConfigError, ConfigIssue, JointCommandStreamer,
                                   RobotModelError, SceneState, StepStatus)
from actionground_ros.core.params import build_from_params
from msg_adapters import (AdapterError, action_chunk_from_array, action_chunk_from_trajectory, array_from_action,
                          debug_status, diagnostic_status, joint_command_array, joint_command_state,
                          joint_state_sample, point_from_pose)

from .parameters import NODE_PARAMS, declare_all
from .runtime import AutostartMixin, run

_RELIABLE = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=100)
_OUT = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=10)
_NODE_PARAM_NAMES = {p.name for p in NODE_PARAMS}
_DRAIN_MAX = _RELIABLE.depth  # messages taken per subscription per wake-up of the control loop

#: Node status codes with their messages (diagnostics level in brackets).
STATUS = {
    "ok": ("ok", "streaming joint commands"),
    "inactive": ("warn", "not active: no joint commands"),
    "waiting_for_action": ("ok", "active, holding: no action yet"),
    "action_timeout": ("warn", "no fresh action within action_timeout: halted, holding"),
    "joint_states_stale": ("warn", "joint_states older than joint_state_hold_periods: holding"),
    "hold": ("warn", "hold switch on: holding, actions rejected"),
    "shadow": ("warn", "shadow (dry-run): everything computed and published except joint commands"),
    "fault": ("error", "fault: no joint commands until ~/reset"),
}


class ActionCounters:
    """Every action received is executed, rejected (with a reason) or superseded.

    ``received == executed + superseded + sum(rejected) + pending + queued``
    where ``pending`` is an accepted target not yet streamed and ``queued`` are
    chunk steps not yet due.
    """

    def __init__(self):
        self.received = 0
        self.executed = 0
        self.superseded = 0
        self.rejected: collections.Counter[str] = collections.Counter()
        self.pending = 0
        self.queued = 0
        self.state_rejected: collections.Counter[str] = collections.Counter()
        self.action_timeouts = 0

    def balanced(self) -> bool:
        return self.received == (self.executed + self.superseded + sum(self.rejected.values())
                                 + self.pending + self.queued)

    def as_dict(self) -> dict[str, int]:
        out = {"actions_received": self.received, "actions_executed": self.executed,
               "actions_superseded": self.superseded, "actions_rejected": sum(self.rejected.values()),
               "actions_pending": self.pending + self.queued, "action_timeouts": self.action_timeouts}
        out.update({f"rejected.{k}": v for k, v in sorted(self.rejected.items())})
        out.update({f"joint_states_rejected.{k}": v for k, v in sorted(self.state_rejected.items())})
        return out


class ActionGroundNode(AutostartMixin, LifecycleNode):
    """Managed node wrapping :class:`~actionground_ros.core.ActionGroundCorrector`."""

    def __init__(self, node_name: str = "actionground_node", **kwargs):
        super().__init__(node_name, **kwargs)
        self._param_issues, self._corrector_param_names = declare_all(self)
        self._params = {p.name: self.get_parameter(p.name).value for p in NODE_PARAMS}
        self.counters = ActionCounters()
        self.executor_stalls = 0
        self.fatal: Optional[str] = None
        self._clock_taken = False
        self._lock = threading.RLock()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.pub_diag = None
        self.corrector: Optional[ActionGroundCorrector] = None
        self.streamer: Optional[JointCommandStreamer] = None
        self._active = False
        self._fault: Optional[str] = None
        self._reset_inputs()
        if self.get_parameter("autostart").value:
            self._start_autostart()

    # ------------------------------------------------------------------ helpers
    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _p(self, name: str):
        # Node parameters are read on every callback: from a cache that the
        # parameter callback keeps current (rclpy's get_parameter costs ~10 us).
        return self._params[name]

    def _reset_inputs(self) -> None:
        self._js = None  # (JointStateSample, receive time [s])
        self._prepared = None  # the self._js the corrector last prepared
        self._js_prev_q = None
        self._jump_streak = 0
        self._object = None
        self._target = None
        self._last_action_time: Optional[float] = None
        self._last_stamp: Optional[float] = None
        self._chunk: collections.deque = collections.deque()
        self._halted = True
        self._gripper_target: Optional[float] = None
        self._state_stale = False
        self._compute_us: collections.deque = collections.deque(maxlen=1000)
        self._last_phase = ""
        self._last_residual = float("nan")
        self._last_tick: Optional[float] = None
        self._stale_seen = (False, False)  # (hold, fault) condition on the previous tick
        self._action_late_seen = False

    # ------------------------------------------------------------------ lifecycle
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        params = {name: self.get_parameter(name).value
                  for name in _NODE_PARAM_NAMES | set(self._corrector_param_names)}
        self._params = {name: params[name] for name in _NODE_PARAM_NAMES}
        issues: list[ConfigIssue] = list(self._param_issues)
        robot = config = None
        core_params = {k: v for k, v in params.items() if k in self._corrector_param_names
                       or k in ("robot", "dh_is_offset", "robot_description", "ee_frame", "arm_joints",
                                "gripper_joints")}
        try:
            robot, config, _ = build_from_params(core_params)
        except ConfigError as exc:
            issues.extend(exc.issues)
        except RobotModelError as exc:
            issues.append(ConfigIssue("robot_description" if params["robot_description"] else "robot",
                                      params["robot_description"][:80] or params["robot"], str(exc)))
        if config is not None and params["action_timeout"] < config.action.policy_period:
            issues.append(ConfigIssue("action_timeout", params["action_timeout"],
                                      f"must be >= action.policy_period ({config.action.policy_period} s)"))
        if params["joint_state_fault_timeout"] <= params["joint_state_period"] * params["joint_state_hold_periods"]:
            issues.append(ConfigIssue("joint_state_fault_timeout", params["joint_state_fault_timeout"],
                                      "must exceed joint_state_period * joint_state_hold_periods (hold comes before fault)"))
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
        self.streamer = JointCommandStreamer(corrector.envelope, self.command_period)
        env = corrector.envelope
        margin = config.execution.position_margin
        self._hard_lo, self._hard_hi = env.lower - margin, env.upper + margin
        self._hard_v = env.velocity / config.execution.velocity_fraction
        self.command_names = list(robot.arm_joint_names) + list(robot.gripper_joint_names)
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
        self._control_subs = [
            (c.create_subscription(Float64MultiArray, topic(p["action_topic"]), self._on_action, _RELIABLE),
             self._on_action),
            (c.create_subscription(JointTrajectory, topic(p["action_stamped_topic"]), self._on_action_stamped,
                                   _RELIABLE), self._on_action_stamped),
            # Best effort matches both reliable and best-effort publishers.
            (c.create_subscription(JointState, topic(p["joint_states_topic"]), self._on_joint_state,
                                   qos_profile_sensor_data), self._on_joint_state),
            # A simulator publishes the scene at a fraction of the robot rate: each wake-up of
            # the executor for it would cost more than the pose itself (about 1 ms of Python).
            (c.create_subscription(PoseStamped, topic(p["object_pose_topic"]), self._on_object,
                                   qos_profile_sensor_data), self._on_object),
            (c.create_subscription(PoseStamped, topic(p["target_pose_topic"]), self._on_target,
                                   qos_profile_sensor_data), self._on_target),
        ]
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
        self.pub_debug = self.create_lifecycle_publisher(DiagnosticStatus, p["debug_topic"], _OUT)
        self.pub_diag = self.create_lifecycle_publisher(DiagnosticArray, "/diagnostics", _OUT)
        # Diagnostics in wall time: a timer on simulated time wakes the executor at every
        # /clock message (1 kHz from a simulator) to find it is not due yet.
        self._timers_own = [self.create_timer(self._p("diagnostics_period"), self._publish_diagnostics,
                                              clock=Clock(clock_type=ClockType.STEADY_TIME))]
        self._control_thread = threading.Thread(target=self._control_loop, name="control", daemon=True)
        self._control_thread.start()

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
        sigint = SignalHandlerGuardCondition(context=self.context)
        timer = self._control_timer
        subs = self._control_subs
        try:
            wait_set = _rclpy.WaitSet(len(subs), 2, 1, 0, 0, 0, self.context.handle)
            while not self._control_stop.is_set() and self.context.ok():
                wait_set.clear_entities()
                for sub, _ in subs:
                    wait_set.add_subscription(sub.handle)
                wait_set.add_timer(timer.handle)
                wait_set.add_guard_condition(self._control_wake.handle)
                wait_set.add_guard_condition(sigint.handle)
                wait_set.wait(int(0.1e9))
                if self._control_stop.is_set():
                    break
                ready = wait_set.get_ready_entities("subscription")
                # Inputs first, so that a tick due at the same wake-up uses them.
                for sub, callback in subs:
                    if sub.handle.pointer not in ready:
                        continue
                    # Drain what is queued (at most a queue's depth: a publisher faster than
                    # this loop must not starve the tick, which also runs the watchdogs).
                    for _ in range(_DRAIN_MAX):
                        if self._control_stop.is_set():
                            break
                        taken = sub.handle.take_message(sub.msg_type, sub.raw)
                        if taken is None:
                            break
                        callback(taken[0])
                if self._control_stop.is_set():
                    break
                if timer.handle.pointer in wait_set.get_ready_entities("timer") and timer.handle.is_timer_ready():
                    timer.handle.call_timer()
                    self._on_tick()
                self._prepare_state()
        except Exception as exc:
            # Stopping (cleanup, Ctrl-C): entities may go away under the last wake-up. Otherwise
            # a control loop that stops must not look alive: end the process with the reason.
            if self.context.ok() and not self._control_stop.is_set():
                self._die(f"{type(exc).__name__}: {exc}")
        finally:
            sigint.destroy()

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
        for name in ("pub_refined", "pub_command", "pub_command_array", "pub_debug", "pub_diag"):
            pub = getattr(self, name, None)
            if pub is not None:
                self.destroy_lifecycle_publisher(pub)
                setattr(self, name, None)
        self._services_own, self._timers_own = [], []

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        deadline = time.monotonic() + self._p("activation_timeout")
        # Start from a sample taken now, never from one before the arm was inactive, with the
        # staleness and stall detectors of the previous activation forgotten.
        with self._lock:
            self._js = None
            self._jump_streak = 0
            self._state_stale = False
            self._stale_seen = (False, False)
            self._last_tick = None
            self._action_late_seen = False
        # The control loop keeps taking joint states (and /clock in sim) meanwhile.
        while not self._fresh_state() and time.monotonic() < deadline:
            if not self.context.ok():
                return TransitionCallbackReturn.FAILURE  # shutting down
            time.sleep(0.002)
        if not self._fresh_state():
            self.get_logger().error(f"activate refused: no fresh joint_states on "
                                    f"{self._p('joint_states_topic')} within activation_timeout "
                                    f"{self._p('activation_timeout')} s (never assuming q = 0)")
            return TransitionCallbackReturn.FAILURE
        sample, _ = self._js
        skew = self._now() - sample.stamp
        if abs(skew) > self._p("clock_tolerance"):
            self.get_logger().error(f"activate refused: joint_states stamps are {skew:+.3f} s from this node's clock "
                                    "(use_sim_time mismatch? the simulator publishes /clock)")
            return TransitionCallbackReturn.FAILURE
        with self._lock:
            self.corrector.reset()
            self._fault = None
            q = sample.position[: self.robot.n_arm]
            first = self.streamer.reset(q)
            self._gripper_target = float(sample.position[self.robot.n_arm]) if sample.has_optional else None
            self._chunk.clear()
            self._halted = True
            self._last_action_time = None
            ret = super().on_activate(state)
            self._active = True
            self._publish_command(first)  # the first command is the measured position
        self.get_logger().info("active: streaming from the measured position")
        return ret

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        with self._lock:
            self._active = False
            self._drop_chunk()
            if self.streamer.started and self._fault is None:
                # Smooth halt, streamed to the end, then the publishers go quiet on a hold.
                self.streamer.halt()
                stop_by = time.monotonic() + 5.0
                while np.any(self.streamer.velocity != 0.0) and time.monotonic() < stop_by:
                    self._publish_command(self.streamer.step())
                    time.sleep(self.command_period)
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        # The loop is stopped before taking the lock: it may be waiting for it, and its
        # entities must not be destroyed under it.
        self._stop_control()
        with self._lock:
            self._destroy_entities()
            self.corrector = self.streamer = None
            self._reset_inputs()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = False
        self._stop_control()  # before the lock, as in on_cleanup
        with self._lock:
            self._destroy_entities()
        return TransitionCallbackReturn.SUCCESS

    # ------------------------------------------------------------------ parameters
    def _on_set_parameters(self, params) -> SetParametersResult:
        changes = {p.name: p.value for p in params if p.name in self._corrector_param_names}
        node_changes = {p.name: p.value for p in params if p.name in _NODE_PARAM_NAMES}
        if self.corrector is not None and changes:
            try:
                new = self.corrector.config.replace(**{k: tuple(v) if isinstance(v, list) else v
                                                       for k, v in changes.items()})
                if new.action.policy_period > self._p("action_timeout"):
                    return SetParametersResult(successful=False,
                                               reason="action.policy_period must be <= action_timeout")
            except ConfigError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            with self._lock:
                self.corrector.configure(new)
        with self._lock:
            # Read-only ones never get here (rclpy refuses them); ranges were checked by rclpy.
            # Cached first, under the lock: an action after the halt below already sees hold.
            self._params.update(node_changes)
            if node_changes.get("hold") and self.streamer is not None and self.streamer.started:
                self.streamer.halt()
                self._drop_chunk()
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ state in
    def _fresh_state(self) -> bool:
        if self._js is None:
            return False
        return self._now() - self._js[1] <= self._p("joint_state_period") * self._p("joint_state_hold_periods")

    def _on_joint_state(self, msg: JointState) -> None:
        with self._lock:  # against on_activate's reset, ~/reset and faults from the executor
            self._take_joint_state(msg)

    def _take_joint_state(self, msg: JointState) -> None:
        if self.corrector is None:
            return
        try:
            sample = joint_state_sample(msg, self.robot.arm_joint_names, self.robot.gripper_joint_names)
        except AdapterError as exc:
            self.counters.state_rejected[exc.reason] += 1
            return
        now = self._now()
        if self._clock_taken and sample.stamp > now:
            # Simulated time: when this loop catches up on a backlog it takes the newest /clock
            # (depth 1) before draining the joint states, so a sample can be stamped ahead of
            # the clock it is received on. It is at least as fresh as its stamp; capped at one
            # hold window so that a skewed publisher cannot hide a stall for long.
            now = min(sample.stamp, now + self._p("joint_state_period") * self._p("joint_state_hold_periods"))
        if self._js is not None and 0.0 < sample.stamp < self._js[0].stamp:
            # Older than what is already in use (queued before a simulator reset, or a
            # reordering transport): never let the state go back in time.
            self.counters.state_rejected["out_of_order"] += 1
            return
        q = sample.position[: self.robot.n_arm]
        # Jumps matter only while commanding; an inactive node takes the arm where it is
        # (moved by hand, or an episode reset of a simulator) and starts from there.
        if self._js is not None and self._active:
            dt = max(now - self._js[1], self._p("joint_state_period"))
            allowed = self._hard_v * dt + self._p("max_joint_jump")
            if np.any(np.abs(q - self._js[0].position[: self.robot.n_arm]) > allowed):
                self.counters.state_rejected["jump"] += 1
                self._jump_streak += 1
                if self._jump_streak >= 5:
                    self._set_fault("joint_states jump persistently (sensor fault?)")
                return
        self._jump_streak = 0
        over = np.maximum(self._hard_lo - q, q - self._hard_hi)
        if np.any(over > self._p("max_measured_overshoot")):
            j = self.robot.arm_joint_names[int(np.argmax(over))]
            self.counters.state_rejected["beyond_limits"] += 1
            self._js = (sample, now)
            self._set_fault(f"measured {j} beyond its limit by {float(over.max()):.4f} rad")
            return
        self._js = (sample, now)

    def _prepare_state(self) -> None:
        """The part of the next refinement that depends on the state alone (kinematics, M(q),
        weights), done ahead for the newest joint state so that a policy action waits only for
        its own part. Once per wake-up of the control loop, after its tick: not per sample of
        a backlog, and never before a command that is due."""
        js = self._js
        if js is None or js is self._prepared or not self._active:
            return
        self._prepared = js
        with self._lock:
            self.corrector.prepare(js[0].position)

    def _on_object(self, msg: PoseStamped) -> None:
        self._object = self._pose(msg, "object")

    def _on_target(self, msg: PoseStamped) -> None:
        self._target = self._pose(msg, "target")

    def _pose(self, msg: PoseStamped, what: str):
        try:
            return point_from_pose(msg, self._p("base_frame"))[1]
        except AdapterError as exc:
            self.counters.state_rejected[f"{what}_{exc.reason}"] += 1
            return getattr(self, f"_{what}")

    def _set_fault(self, why: str) -> None:
        if self._fault is None:
            self.get_logger().error(f"FAULT: {why}; joint commands stopped until ~/reset")
        self._fault = why
        self._drop_chunk()

    # ------------------------------------------------------------------ actions in
    def _on_action(self, msg: Float64MultiArray) -> None:
        now = self._now()
        try:
            actions = action_chunk_from_array(msg)
        except AdapterError as exc:
            self.counters.received += 1
            self.counters.rejected[exc.reason] += 1
            return
        if len(actions) == 1:
            self._start_chunk(actions, (now,), now)
            return
        period = self.corrector.config.action.policy_period if self.corrector else 0.05
        self._start_chunk(actions, now + period * np.arange(len(actions)), now)

    def _on_action_stamped(self, msg: JointTrajectory) -> None:
        now = self._now()
        try:
            stamp, frame, actions, offsets = action_chunk_from_trajectory(msg)
        except AdapterError as exc:
            self.counters.received += max(1, len(msg.points))
            self.counters.rejected[exc.reason] += max(1, len(msg.points))
            return
        n = len(actions)
        reason = None
        if frame not in ("", self._p("base_frame")):
            reason = "wrong_frame"
        elif self._last_stamp is not None and stamp == self._last_stamp:
            reason = "duplicate"
        elif self._last_stamp is not None and stamp < self._last_stamp:
            reason = "out_of_order"
        elif stamp - now > self._p("max_future_stamp"):
            reason = "future_stamp"
        elif now - stamp > self._p("action_timeout"):
            reason = "stale"
        if reason is not None:
            self.counters.received += n
            self.counters.rejected[reason] += n
            return
        self._last_stamp = stamp
        # Step k is due at its offset after the first, counted from arrival.
        self._start_chunk(actions, now + (offsets - offsets[0]), now)

    def _start_chunk(self, actions: np.ndarray, due: np.ndarray, now: float) -> None:
        with self._lock:
            self.counters.received += len(actions)
            self._drop_chunk()  # a newer action supersedes what is left of the last chunk
            if len(actions) == 1 and due[0] <= now + 1e-9:
                self._refine(actions[0], now)  # a single action due now: no queue (the usual case)
                return
            self._chunk.extend(zip(due.tolist(), actions))
            self.counters.queued = len(self._chunk)
            self._run_due(now)

    def _drop_chunk(self) -> None:
        if self._chunk:
            self.counters.superseded += len(self._chunk)
            self._chunk.clear()
            self.counters.queued = 0

    def _run_due(self, now: float) -> None:
        while self._chunk and self._chunk[0][0] <= now + 1e-9:
            _, action = self._chunk.popleft()
            self.counters.queued = len(self._chunk)
            self._refine(action, now)

    def _reject(self, reason: str) -> None:
        self.counters.rejected[reason] += 1

    def _refine(self, a_raw: np.ndarray, now: float) -> None:
        """One policy step: refine, publish the refined action at once, retarget."""
        if self.corrector is None or not self._active:
            return self._reject("inactive")
        if self._fault is not None:
            return self._reject("fault")
        if self._p("hold"):
            return self._reject("hold")
        # The control tick's watchdog judges staleness (two consecutive stale ticks); a
        # single late joint_states sample seen from this thread is not a stale state.
        if self._js is None or self._state_stale:
            return self._reject("stale_joint_states")
        if self._object is None or self._target is None:
            return self._reject("no_scene")
        sample, _ = self._js
        n = self.robot.n_arm
        # Finger positions (when present) feed the dynamics; velocity and effort
        # are used for the arm joints only.
        scene = SceneState(q=sample.position,
                           qd=None if sample.velocity is None else sample.velocity[:n],
                           effort=None if sample.effort is None else sample.effort[:n],
                           object_position=self._object, target_position=self._target,
                           table_height=self._p("table_height"), time=sample.stamp)
        result = self.corrector.step(a_raw, scene)
        if result.status != StepStatus.OK:
            self._reject(result.status.name.lower())
            self._publish_debug(result, a_raw)
            return
        self.pub_refined.publish(array_from_action(result.action))
        self.streamer.set_target(result.joint_target, self.corrector.config.action.policy_period)
        if result.gripper_target is not None:
            self._gripper_target = result.gripper_target
        if self.counters.pending:
            self.counters.superseded += 1  # the previous target never reached a control tick
        self.counters.pending = 1
        self._last_action_time = now
        self._halted = False
        d = result.diagnostics
        self._compute_us.append(d.compute_time_us)
        self._last_phase = d.phase.name.lower()
        self._last_residual = d.residual_norm if d.residual_norm is not None else float("nan")
        self._publish_debug(result, a_raw)

    def _publish_debug(self, result, a_raw: np.ndarray) -> None:
        # Formatting the record costs more than the refinement: only for a listener.
        if self.pub_debug.get_subscription_count() > 0:
            self.pub_debug.publish(debug_status(result, a_raw))

    # ------------------------------------------------------------------ streaming
    def _on_tick(self) -> None:
        with self._lock:
            if not self._active or self.streamer is None:
                return
            now = self._now()
            self._run_due(now)
            # After a stall of this process the due tick can run before every message that
            # queued meanwhile was taken (a drain is capped; a message may land after the
            # wait), so one tick alone cannot tell a lost input from a late self: an input
            # counts as stale when two consecutive ticks see it stale (detection one control
            # period later, no false alarm after a stall).
            if self._last_tick is not None and now - self._last_tick > 2.5 * self.command_period:
                self.executor_stalls += 1
            self._last_tick = now
            if self._js is not None:
                age = now - self._js[1]
                fault_now = age > self._p("joint_state_fault_timeout")
                stale_now = age > self._p("joint_state_period") * self._p("joint_state_hold_periods")
                if fault_now and self._stale_seen[1]:
                    self._set_fault(f"joint_states stale for {age:.3f} s (> joint_state_fault_timeout)")
                stale = stale_now and self._stale_seen[0]
                if stale and not self._state_stale:
                    self.streamer.halt()
                    self._drop_chunk()
                self._state_stale = stale
                self._stale_seen = (stale_now, fault_now)
            if self._fault is not None:
                return
            action_late = (not self._halted and self._last_action_time is not None and not self._chunk
                           and now - self._last_action_time > self._p("action_timeout"))
            if action_late and self._action_late_seen:
                self.streamer.halt()
                self._halted = True
                self.counters.action_timeouts += 1
            self._action_late_seen = action_late
            command = self.streamer.step()
            if self.counters.pending:
                self.counters.pending = 0
                self.counters.executed += 1
            if not self._p("shadow"):
                self._publish_command(command)

    def _publish_command(self, arm: np.ndarray) -> None:
        positions = list(arm.tolist())
        if self.robot.gripper_joint_names:
            g = self._gripper_target if self._gripper_target is not None else self.robot.gripper_range[1]
            positions += [float(s) * g for s in self.robot.gripper_signs]
        stamp = self.get_clock().now().to_msg()
        self.pub_command.publish(joint_command_state(self.command_names, positions, stamp))
        if self.pub_command_array.get_subscription_count() > 0:
            self.pub_command_array.publish(joint_command_array(positions))

    # ------------------------------------------------------------------ services
    def _srv_reset(self, request, response):
        with self._lock:
            if self.corrector is None:
                response.success, response.message = False, "not configured"
                return response
            self.corrector.reset()
            self._drop_chunk()
            self._fault = None
            self._last_stamp = None
            if self._active and self._fresh_state():
                self.streamer.reset(self._js[0].position[: self.robot.n_arm])
            self._halted = True
        response.success, response.message = True, "episode reset: filters cleared, holding the measured position"
        return response

    def _srv_shadow(self, request, response):
        self.set_parameters([rclpy.parameter.Parameter("shadow", value=bool(request.data))])
        response.success, response.message = True, f"shadow {'on' if request.data else 'off'}"
        return response

    def _srv_hold(self, request, response):
        self.set_parameters([rclpy.parameter.Parameter("hold", value=bool(request.data))])
        response.success, response.message = True, f"hold {'on' if request.data else 'off'}"
        return response

    # ------------------------------------------------------------------ diagnostics
    def status_code(self) -> str:
        if self._fault is not None:
            return "fault"
        if not self._active:
            return "inactive"
        if self._p("hold"):
            return "hold"
        if self._p("shadow"):
            return "shadow"
        if self._state_stale:
            return "joint_states_stale"
        if self._last_action_time is None:
            return "waiting_for_action"
        if self._halted:
            return "action_timeout"
        return "ok"

    def _publish_diagnostics(self) -> None:
        if self.pub_diag is None:
            return
        with self._lock:  # one consistent snapshot: the counters add up (the loop updates them)
            code = self.status_code()
            level, message = STATUS[code]
            if code == "fault":
                message = f"{message}: {self._fault}"
            values: dict[str, object] = {"status": code, "mode": self.corrector.config.mode,
                                         "phase": self._last_phase, "residual_norm": self._last_residual,
                                         "executor_stalls": self.executor_stalls, **self.counters.as_dict()}
            compute_us = list(self._compute_us)
        if compute_us:
            c = np.array(compute_us)
            values["compute_us_p50"], values["compute_us_p99"] = float(np.percentile(c, 50)), float(np.percentile(c, 99))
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
