"""piper_can_bridge: the Agilex Piper over CAN as a managed ROS 2 node.

configure opens the bus and checks it; activate enables the motors (targets =
measured first, all six drivers confirmed); deactivate brakes to rest through
the limiter, then holds; cleanup closes and destroys what configure made.
Joint commands (``sensor_msgs/JointState`` from actionground_node) are
streamed at 200 Hz as complete 0x155-0x157 + 0x159 sets, through the limit
envelope and a per-cycle rate limiter of the bridge's own, on every path
(commands, hold, deactivate, re-enable), so nothing the bridge emits is
outside the limits whatever it receives; with ``monitor_limits`` an
independent checker (core.safety.MotionLimitChecker) judges every set before
it is sent. Its own watchdog (the Piper has no host-loss protection):
commands older than ``command_hold_timeout`` -> brake the last command to rest
inside the envelope and hold there (never the measured position: mid-motion that
reverses the arm by its tracking lag); older than ``command_estop_timeout`` ->
damped e-stop (0x150 B0 = 0x01, never the reset 0x02). Bus-off, lost or implausible feedback, a second sender on
the feedback IDs, failing transmission or an arm status other than normal ->
stop commanding, fault; ``~/enable`` recovers (a bus-off once the bus works
again, without dropping power; a second sender once it is gone).

The decisions (command watchdog, hold latch, e-stop, enable and fault state, the stream, the
limit monitor, the status and the counters) are :class:`~actionground_ros.piper.supervisor.BridgeSupervisor`'s,
ROS-free and driven with the times this node passes it (``time.monotonic()``); the node keeps
the driver calls, the threads (the watch), the services and the publishing.

The limit envelope is the intersection of three sources, minus the margin:
``vendor`` (piper_sdk's joint table, 0x474/0x475 speed and acceleration
ranges), ``urdf`` (the built-in description) and ``arm`` (what the arm
reports to the 0x472 query at configure, 0x473/0x47C); ``limit_exclusions``
leaves a source (or one joint of it) out, with a reason. The configure log
and /diagnostics (``limits.<joint>.<lower|upper|velocity|acceleration>``)
show each joint's limit per source and which one won. Activation re-reads
the arm's limits and refuses if they narrowed since configure.

    ros2 run actionground_ros piper_can_bridge --ros-args -p channel:=can0
    ros2 run actionground_ros piper_can_bridge --ros-args -p simulated:=true   # no arm needed
"""

from __future__ import annotations

import collections
import dataclasses
import threading
import time
import traceback
from typing import Optional

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
import rclpy
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from actionground_ros.core import ConfigIssue, RobotModel, RobotModelError
from actionground_ros.core.descriptions.piper import FIRMWARE_MAX_JOINT_ACC, JOINT_NAMES_ARM as ARM, JOINT_NAMES_GRIPPER as GRIPPER
from actionground_ros.core.limits import LimitEnvelope, exclude, limit_provenance, parse_exclusions
from actionground_ros.core.robot import piper_vendor_limit_source
from actionground_ros.piper.codec import CodecError
from actionground_ros.piper.driver import (POSITION_TOLERANCE, PiperConnectionError, PiperDriver, PiperFault,
                                           arm_limit_source)
from actionground_ros.piper.supervisor import RESUME_HINT, BridgeConfig, BridgeSupervisor
from msg_adapters import AdapterError, diagnostic_status, joint_state_sample, measured_joint_state

from .parameters import NodeParam, declare_params
from . import control_loop
from .runtime import AutostartMixin, SpinThread, run

BRIDGE_PARAMS = (
    NodeParam("interface", "socketcan", "python-can interface (socketcan on a robot; virtual for the simulated arm)", read_only=True),
    NodeParam("channel", "can0", "CAN channel", read_only=True),
    NodeParam("bitrate", 1_000_000, "CAN bitrate (the Piper needs 1000000)", "bit/s", 10_000, 1_000_000, read_only=True),
    NodeParam("simulated", False, "host a simulated Piper on python-can's virtual bus in this process (no arm needed)", read_only=True),
    NodeParam("dh_is_offset", 1, "joint-zero convention of the firmware (piper_sdk dh_is_offset)", "", 0, 1, read_only=True),
    NodeParam("command_topic", "actionground/joint_command", "joint commands in: sensor_msgs/JointState (joint1..6, joint7)", read_only=True),
    NodeParam("joint_states_topic", "joint_states_single", "feedback out: sensor_msgs/JointState, stamped with the feedback's receive time (what config/piper.yaml reads)", read_only=True),
    NodeParam("rate", 200.0, "command rate (joint_states go out as each feedback state arrives, not at this rate)", "Hz", 1.0, 500.0, read_only=True),
    NodeParam("speed_percent", 100, "firmware speed percent (0x151), applied at the next enable", "%", 0, 100),
    NodeParam("gripper_effort", 1.0, "gripper effort", "N m", 0.0, 5.0, read_only=True),
    NodeParam("command_hold_timeout", 0.1, "joint commands older than this: brake the last command to rest (within the acceleration limit, inside the envelope) and hold there", "s", 0.001, 10.0, read_only=True),
    NodeParam("command_estop_timeout", 0.5, "joint commands older than this: damped e-stop (longer than command_hold_timeout)", "s", 0.002, 60.0, read_only=True),
    NodeParam("fault_timeout", 0.1, "no plausible feedback / failing transmission for this long: fault", "s", 0.001, 10.0, read_only=True),
    NodeParam("feedback_tolerance", POSITION_TOLERANCE, "a measured joint beyond the hard limits, or moved farther than its velocity limit allows, by more than this is rejected (ros2_control's 0.0087)", "rad", 0.0, 1.0, read_only=True),
    NodeParam("enable_timeout", 5.0, "all six drivers must report enabled within this", "s", 0.01, 60.0, read_only=True),
    NodeParam("monitor_limits", True, "check every command set against the envelope and the per-cycle limits (core.safety.MotionLimitChecker) before sending it; a violation is a fault (nothing more is sent)", read_only=True),
    NodeParam("limit_exclusions", "", "limit sources left out of the envelope on purpose, 'source[.joint]: reason; ...' (a reason is required); sources: vendor (piper_sdk joint table, 0x474/0x475 ranges), urdf (the built-in description), arm (what the arm reports in 0x473/0x47C at configure)", read_only=True),
    NodeParam("position_margin", 0.05, "envelope: margin inside the intersected position limits (actionground_node's execution.position_margin; set the same)", "rad", 0.0, 0.5, read_only=True),
    NodeParam("velocity_fraction", 0.9, "envelope: fraction of the intersected velocity limit used (the node's execution.velocity_fraction)", "", 0.01, 1.0, read_only=True),
    NodeParam("acceleration_fraction", 0.9, "envelope: fraction of the intersected acceleration limit used (the node's execution.acceleration_fraction)", "", 0.01, 1.0, read_only=True),
    NodeParam("autostart", True, "configure and activate at startup", read_only=True),
)

#: The arm counts as at rest below this joint speed [rad/s]: re-enabling powered motors from
#: the measured position while the arm still coasts to its last target would reverse it.
REST_SPEED = 0.05
#: After an enable, the arm status must be normal (CAN control, MOVE J) within this [s].
HEALTHY_AFTER_ENABLE = 0.2
#: The envelope's limit sources (``limit_exclusions`` names them): intersected, minus the margin.
LIMIT_SOURCES = ("vendor", "urdf", "arm")
#: The parameters that shape the envelope (defaults: RobotModel.envelope's, config/piper.yaml's).
ENVELOPE_KEYS = ("position_margin", "velocity_fraction", "acceleration_fraction")


class PiperCanBridge(AutostartMixin, LifecycleNode):
    """Lifecycle node between joint commands and the Piper's CAN bus.

    A thin adapter over :class:`~actionground_ros.piper.supervisor.BridgeSupervisor` (``sup``):
    the supervisor decides (commands, hold, e-stop, faults, status, counters, the stream and the
    limit monitor) on the times this node passes it; the node owns the driver, the threads,
    the services and what is published."""

    def __init__(self, node_name: str = "piper_can_bridge", **kwargs):
        super().__init__(node_name, **kwargs)
        def check(p: dict) -> list:
            # The cross-check of the watchdog's two figures (the hold comes before the e-stop),
            # reported with every other parameter problem at once (declare_params raises).
            why = BridgeConfig(float(p["command_hold_timeout"]), float(p["command_estop_timeout"])).issue()
            return [] if why is None else [ConfigIssue("command_estop_timeout", p["command_estop_timeout"], why)]

        self.p = declare_params(self, BRIDGE_PARAMS, check, where="docs/piper_hardware.md")
        self.driver: Optional[PiperDriver] = None
        self.robot: Optional[RobotModel] = None  # the gripper's finger <-> stroke conversion (configure)
        self.sim = None
        self.sup = BridgeSupervisor(BridgeConfig(command_hold_timeout=float(self.p["command_hold_timeout"]),
                                                 command_estop_timeout=float(self.p["command_estop_timeout"])))
        self.sup.fault_listeners.append(self._log_fault)  # every fault, whoever raised it, logged once
        # The supervisor is the bridge's state; the node takes its lock around every call (the
        # tick and the commands run on the command thread, the e-stop on the watch's, the
        # other services on the node's executor).
        self._lock = threading.RLock()
        self._js_lock = threading.Lock()  # joint_states publishing (the driver's receive thread) vs teardown
        self._published_stamp: Optional[float] = None
        # What configure creates and cleanup destroys. Own names: Node keeps its entities in
        # _services, _timers, ... (overwriting one hides rclpy's lifecycle and parameter services).
        self._bridge_services: list = []
        self._pub_js = self._pub_diag = None
        self.limit_exclusions: tuple = ()
        self.limit_provenance: tuple = ()  # per joint and quantity: each source's limit, the winner
        self._limit_values: dict = {}
        self._arm_source = None  # what the arm reported at configure
        # The watch: ~/emergency_stop and /diagnostics on a helper node spun on a thread of its
        # own (made at configure); the command tick is on the command loop's (below). An
        # enable, a resume or a deactivation's halt blocks this node's executor for up to
        # seconds; an e-stop must not wait behind them, nor the joint_states and the watchdogs
        # (the tick commands nothing meanwhile: not streaming). A helper node with a single-threaded executor rather than a callback
        # group on a MultiThreadedExecutor: rclpy's (7.1) busy-loops on a timer whose group is
        # busy, which starved the command stream here.
        self.watch = None  # the helper node (rclpy Node), while configured
        self._watch_spin: Optional[SpinThread] = None
        # The command loop (configure): a helper node with the command subscription and the
        # tick, not spun but served by a thread of its own.
        self._command_node = None
        self._command_thread: Optional[threading.Thread] = None
        self.rejected_commands: collections.Counter = collections.Counter()  # by reason
        self._logged_frames: dict = {}  # the driver's rejection counts at the last log line
        if self.p["autostart"]:
            self._start_autostart()

    @property
    def fault(self) -> Optional[str]:
        """The reason of the fault that stopped commanding (until an enable), or None. A disable,
        a re-enable under way or a resume is no fault: :meth:`status` says those."""
        return self.sup.fault

    def status(self):
        """What the bridge does now (:class:`~actionground_ros.piper.supervisor.BridgeStatus`,
        the supervisor's; its value is /diagnostics' ``status``)."""
        with self._lock:
            return self.sup.status()

    @property
    def counters(self) -> dict:
        """The supervisor's counters (assignable: a recording mapping in the campaign)."""
        return self.sup.counters

    @counters.setter
    def counters(self, value) -> None:
        self.sup.counters = value

    @property
    def streamer(self):
        """The command stream (the supervisor's), None until an enable."""
        return self.sup.streamer

    @property
    def monitor(self):
        """The limit monitor (the supervisor's), None without ``monitor_limits``."""
        return self.sup.monitor

    @property
    def estopped(self) -> bool:
        """An e-stop this bridge sent stands (until ~/resume): the driver's latch, the one
        record of it (a new driver, at configure, starts without one)."""
        drv = self.driver
        return drv is not None and drv.estop_requested

    def _margins(self) -> dict:
        return {k: float(self.p[k]) for k in ENVELOPE_KEYS}

    # ------------------------------------------------------------------ lifecycle
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        p = self.p
        robot = self.robot = RobotModel.piper(dh_is_offset=int(p["dh_is_offset"]))
        # Until the arm has answered its limit query, the envelope of the other sources judges
        # the feedback; configure then intersects the arm's own limits too (_limits_from_arm).
        known = (piper_vendor_limit_source("vendor"), dataclasses.replace(robot.urdf_limit_source(), name="urdf"))
        try:
            self.limit_exclusions = parse_exclusions(p["limit_exclusions"], LIMIT_SOURCES, ARM)
            # (the acceleration default only stands in for the arm's: the driver judges no acceleration)
            self.envelope = LimitEnvelope.intersect(ARM, exclude(known, self.limit_exclusions), **self._margins(),
                                                    default_acceleration=FIRMWARE_MAX_JOINT_ACC)
        except (ValueError, RobotModelError) as exc:
            self.get_logger().error(f"configure refused: {exc} (parameter limit_exclusions)")
            return TransitionCallbackReturn.FAILURE
        self.period = 1.0 / float(p["rate"])
        try:
            if p["simulated"]:
                from actionground_ros.piper.sim import SimulatedPiper
                self.sim = SimulatedPiper(channel=p["channel"], interface="virtual").start()
                interface = "virtual"
            else:
                interface = p["interface"]
            # The driver judges feedback by the arm's own limits: the envelope without its margin.
            self.driver = PiperDriver(interface=interface, channel=p["channel"], bitrate=int(p["bitrate"]),
                                      fault_timeout=float(p["fault_timeout"]),
                                      hard_lower=self.envelope.hard_lower, hard_upper=self.envelope.hard_upper,
                                      velocity_limit=self.envelope.hard_velocity,
                                      position_tolerance=float(p["feedback_tolerance"]),
                                      on_state=self._on_feedback).connect()
        except PiperConnectionError as exc:
            self.get_logger().error(f"configure refused: {exc}")
            self._close()
            return TransitionCallbackReturn.FAILURE
        deadline = time.monotonic() + 1.0
        while self.driver.latest() is None and time.monotonic() < deadline:
            time.sleep(0.005)
        if self.driver.latest() is None:
            self.get_logger().error(f"configure refused: no plausible feedback from the arm on {interface}:{p['channel']} "
                                    f"(powered? slave mode? feedback IDs moved by a master/slave setting? "
                                    f"rejected: {dict(self.driver.rejected)}; {self.driver.health()})")
            self._close()
            return TransitionCallbackReturn.FAILURE
        why = self._limits_from_arm(known)
        if why is not None:
            self.get_logger().error(f"configure refused: {why}")
            self._close()
            return TransitionCallbackReturn.FAILURE
        with self._lock:
            self.sup.reset()  # a new driver: no fault, no stream, no command, no e-stop latch
            self._logged_frames = {}  # the new driver counts from zero
            self._published_stamp = None
            # Reliable: reaches both reliable and best-effort subscribers.
            self._pub_js = self.create_lifecycle_publisher(JointState, p["joint_states_topic"],
                                                           QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
            self._pub_diag = self.create_lifecycle_publisher(DiagnosticArray, "/diagnostics", 10)
            self._bridge_services = [self.create_service(Trigger, f"~/{name}", cb) for name, cb in (
                ("enable", self._srv_enable), ("disable", self._srv_disable), ("resume", self._srv_resume))]
            helper = dict(namespace=self.get_namespace(), context=self.context, start_parameter_services=False,
                          enable_rosout=False, use_global_arguments=False)
            w = self.watch = rclpy.create_node(f"{self.get_name()}_watch", **helper)
            # The service under this node's name (its remaps applied), the timer on its clock;
            # both go with the helper node at cleanup.
            w.create_service(Trigger, self.resolve_service_name("~/emergency_stop"), self._srv_estop)
            w.create_timer(1.0, self._publish_diagnostics, clock=self.get_clock())
            executor = SingleThreadedExecutor(context=self.context)
            executor.add_node(w)
            self._watch_spin = SpinThread(executor, on_error=self._on_watch_error).start()
            # The command loop: the joint commands in and the 200 Hz tick, on a wait set of
            # their own in a thread of their own (nodes/control_loop.serve), as
            # actionground_node's control loop. rclpy's executor rebuilds a wait set of every
            # entity in Python at each wake-up (about 1 ms of CPU here): at 200 commands and
            # 200 ticks a second that was most of this process's CPU, and under load the
            # feedback, published from the tick, went out late (issue 20: the node faulted
            # on joint_states stale for 0.050 s).
            c = self._command_node = rclpy.create_node(f"{self.get_name()}_command", **helper)
            sub = c.create_subscription(JointState, self.resolve_topic_name(p["command_topic"]), self._on_command,
                                        QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
            timer = c.create_timer(self.period, self._on_tick, clock=self.get_clock())
            self._command_stop = threading.Event()
            self._command_wake = c.create_guard_condition(lambda: None)
            self._command_thread = threading.Thread(
                target=control_loop.serve, name="command", daemon=True,
                args=(self.context, [(sub, self._on_command)], [(timer, self._on_tick)], self._command_stop,
                      self._command_wake, 10, self._on_watch_error))
            self._command_thread.start()
        self.get_logger().info(f"configured: {'simulated Piper' if p['simulated'] else 'Piper'} on "
                               f"{interface}:{p['channel']}, feedback on {p['joint_states_topic']}")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self.estopped or (self.driver is not None and self.driver.arm_estopped()):
            self.get_logger().error(f"activate refused: e-stopped; {RESUME_HINT}")
            return TransitionCallbackReturn.FAILURE
        try:
            why = self._arm_limits_narrowed(self.driver.check_firmware_limits())
        except PiperFault as exc:
            why = str(exc)
        if why is not None:
            self.get_logger().error(f"activate refused: {why}")
            return TransitionCallbackReturn.FAILURE
        why = self._enable()
        if why is not None:
            self.get_logger().error(f"activate refused: {why}")
            return TransitionCallbackReturn.FAILURE
        ret = super().on_activate(state)
        with self._lock:
            self.sup.active = True
        self.get_logger().info("active: motors enabled, holding the measured position")
        return ret

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        with self._lock:
            streaming = self._streaming()
            self.sup.active = False  # the tick stops commanding; the halt below is the last motion
            if streaming:
                self.streamer.halt()
        if streaming:
            self._stream_to_rest()  # then the arm holds the last command; motors stay enabled
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        with self._lock:
            streaming = self._streaming()
            self.sup.active = False
            if streaming:
                self.streamer.halt()
        if streaming:
            t0 = time.monotonic()
            sent = self._stream_to_rest()
            self.get_logger().info(f"shutdown: braked to rest through the limiter ({sent} command sets, "
                                   f"{time.monotonic() - t0:.2f} s); the motors hold it")
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def _on_watch_error(self, exc: BaseException) -> None:
        # A tick (or the e-stop service) that raised is a defect: as when the one executor ran
        # them, the process ends (the arm holds the firmware's last target) rather than live
        # on without its tick, its watchdogs and its e-stop service.
        why = f"the command tick stopped: {type(exc).__name__}: {exc}"
        self.sup.set_fault(why)
        self.get_logger().fatal(f"FAULT: {why}; shutting down\n"
                                + "".join(traceback.format_exception(exc)))
        rclpy.try_shutdown(context=self.context)

    def _stop_watch(self) -> None:
        """Stop the helper nodes' threads and destroy them (outside the lock: their callbacks
        take it)."""
        if self._command_thread is not None:
            self._command_stop.set()
            self._command_wake.trigger()
            self._command_thread.join(5.0)
            self._command_thread = None
        if self._command_node is not None:
            self._command_node.destroy_node()
            self._command_node = None
        if self._watch_spin is not None:
            self._watch_spin.stop()
            self._watch_spin = None
        if self.watch is not None:
            self.watch.destroy_node()
            self.watch = None

    def destroy_node(self) -> None:
        self._stop_watch()
        super().destroy_node()

    def _teardown(self) -> None:
        """Destroy what configure created and close the bus: a new configure starts afresh
        (one command timer, one subscription)."""
        self._stop_watch()
        with self._lock:
            self.sup.active = False
            for srv in self._bridge_services:
                self.destroy_service(srv)
            with self._js_lock:  # no state is being published from the receive thread now
                pub_js, self._pub_js = self._pub_js, None
            for pub in (pub_js, self._pub_diag):
                if pub is not None:
                    self.destroy_lifecycle_publisher(pub)
            self._bridge_services = []
            self._pub_js = self._pub_diag = None
            self.sup.end_stream()
            self._close()

    # ------------------------------------------------------------------ limits
    def _limits_from_arm(self, known) -> Optional[str]:
        """Ask the arm for its limits (0x472 -> 0x473/0x47C) and make the envelope the
        intersection of every source; log each joint's limit per source and the winner.
        None, or why configure cannot go on."""
        try:
            reported = self.driver.check_firmware_limits()
        except PiperFault as exc:
            return str(exc)
        self._arm_source = arm_limit_source(reported, "arm", ARM)
        sources = (*known, self._arm_source)
        try:
            env = LimitEnvelope.intersect(ARM, exclude(sources, self.limit_exclusions), **self._margins())
        except RobotModelError as exc:
            return f"{exc} (parameter limit_exclusions)"
        self.envelope = env
        self.driver.set_limits(env.hard_lower, env.hard_upper, env.hard_velocity)
        self.limit_provenance = limit_provenance(env, sources, self.limit_exclusions)
        self._limit_values = {f"limits.{r.joint}.{r.quantity}": r.text() for r in self.limit_provenance}
        self._limit_values["limits.excluded"] = "; ".join(map(str, self.limit_exclusions)) or "none"
        lines = [f"  {r.joint} {r.quantity}: {r.text()}" for r in self.limit_provenance]
        self.get_logger().info("limit envelope = intersection of vendor, urdf and arm minus the margin "
                               f"({self._margins()}); excluded: {self._limit_values['limits.excluded']}\n"
                               + "\n".join(lines))
        return None

    def _arm_limits_narrowed(self, reported) -> Optional[str]:
        """Why the arm's limits are now tighter than at configure (changed meanwhile, e.g. with
        the vendor tool: the envelope may lie outside them), or None. What limit_exclusions
        leaves out of the arm source does not count."""
        then = exclude((self._arm_source,), self.limit_exclusions) if self._arm_source is not None else ()
        if not then:
            return None
        now, then, problems = arm_limit_source(reported, "arm", ARM), then[0], []
        for j in ARM:
            if j in then.position:
                (lo0, hi0), (lo, hi) = then.position[j], now.position[j]
                if lo > lo0 + 1e-9 or hi < hi0 - 1e-9:
                    problems.append(f"{j} [{lo:.4f}, {hi:.4f}] rad, was [{lo0:.4f}, {hi0:.4f}]")
            for what, a, b in (("max speed", then.velocity, now.velocity), ("max acceleration", then.acceleration,
                                                                            now.acceleration)):
                if j in a and b[j] < a[j] - 1e-9:
                    problems.append(f"{j} {what} {b[j]:.3f}, was {a[j]:.3f}")
        if problems:
            return ("the arm's limits narrowed since configure: " + "; ".join(problems)
                    + " (cleanup and configure again to take them)")
        return None

    def _close(self) -> None:
        # The watch first: a tick in flight must not meet a closed bus. (A no-op from
        # _teardown, which stopped it before taking the lock: stopping it under the lock
        # would wait for a tick that waits for the lock.)
        self._stop_watch()
        if self.driver is not None:
            self.driver.close()
            self.driver = None
        if self.sim is not None:
            self.sim.stop()
            self.sim = None

    # ------------------------------------------------------------------ enabling
    def _streaming(self) -> bool:
        """The streamer's commands reach the arm (under the lock)."""
        return self.sup.commanding and not self.estopped and self.driver is not None

    def _enable(self) -> Optional[str]:
        """Enable the motors and start a stream (the caller has made sure nothing streams).

        Motors powered and at rest on our last command (a clean deactivate): the stream goes
        on from that command, the firmware's target. Otherwise it starts from the measured
        position at rest: with the motors off the arm is not moving under command, and the
        firmware needs its target = measured before they are enabled (fault case 47); powered
        motors after a fault are first waited for to stop. None on success, else why not.
        """
        drv = self.driver
        with self._lock:
            last = self.sup.can_continue(all(drv.enabled()) and not self.estopped)
        if last is None:
            why = self._wait_for_rest(min(float(self.p["enable_timeout"]), 2.0))
            if why is not None:
                return why
        try:
            # speed_percent may have been set since configure (the one live parameter)
            state = drv.enable(timeout=float(self.p["enable_timeout"]),
                               speed_percent=int(self.get_parameter("speed_percent").value), target=last)
        except PiperFault as exc:
            return str(exc)
        deadline = time.monotonic() + HEALTHY_AFTER_ENABLE
        why = drv.health()
        while why is not None and time.monotonic() < deadline:  # the status frames after the mode frame
            time.sleep(0.005)
            why = drv.health()
        if why is not None:
            return f"enabled, but the arm is not ready: {why}"
        with self._lock:
            if last is not None:  # the same stream (and monitor) goes on, from rest
                first = last
            else:  # from the target the enable left the arm at
                first = self.sup.start_stream(self.envelope, self.period, drv.enable_target(state.q), state.q,
                                              monitor=bool(self.p["monitor_limits"]))
            if self.estopped:  # ~/emergency_stop came during the enable (its own thread): it stands
                return f"e-stopped during the enable: {RESUME_HINT}"
            self.sup.enabled(first)  # holding first until a command comes
        return None

    def _wait_for_rest(self, timeout: float) -> Optional[str]:
        """Wait until no powered joint moves faster than REST_SPEED; None, or why not."""
        deadline = time.monotonic() + timeout
        while True:
            if self.estopped:  # ~/emergency_stop meanwhile (its own thread)
                return f"e-stopped: {RESUME_HINT}"
            state = self.driver.latest()
            if state is None or not any(state.enabled) or state.qd is None:
                return None  # motors off (not moving under command), or nothing to judge by
            speed = max(abs(v) for v, on in zip(state.qd, state.enabled) if on)
            if speed <= REST_SPEED:
                return None
            if time.monotonic() >= deadline:
                return (f"the arm is still moving ({speed:.3f} rad/s on a powered joint after {timeout:.1f} s): "
                        "a target = measured now would reverse it; call ~/enable again once it has stopped")
            time.sleep(0.005)

    def _stream_to_rest(self, timeout: float = 5.0) -> int:
        """Stream a halt (already requested on the streamer) until it is at rest, paced at the
        command period. The tick does not command meanwhile (``sup.active`` is false); the lock
        is taken per step. Returns the command sets sent."""
        next_t = time.monotonic()
        deadline = next_t + timeout
        sent = 0
        while time.monotonic() < deadline:
            with self._lock:
                drv = self.driver
                if drv is None or self.sup.stopped is not None or self.estopped or self.streamer is None:
                    return sent
                out = self.sup.halt_step(drv.health())
                if out.fault is not None:  # recorded (and logged) by the supervisor
                    return sent
                if out.command is None or not self._send(out.command, None):
                    return sent
                sent += 1
                if self.sup.at_rest():
                    return sent  # the last set sent is the rest position
            next_t += self.period
            time.sleep(max(0.0, next_t - time.monotonic()))
        self.get_logger().error(f"halt: the arm did not reach rest within {timeout} s")
        return sent

    def _log_fault(self, why: str) -> None:
        """The supervisor's fault listener: each fault once, as it is recorded."""
        self.get_logger().error(f"FAULT: {why}; commanding stopped, call ~/enable after fixing it")

    # ------------------------------------------------------------------ commands in
    def _on_command(self, msg: JointState) -> None:
        try:
            sample = joint_state_sample(msg, ARM, GRIPPER[:1])
        except AdapterError as exc:
            with self._lock:
                self.sup.count_rejected()
            self.rejected_commands[exc.reason] += 1
            self.get_logger().warning(f"joint command rejected ({exc.reason}): {exc}; the arm goes on with the "
                                      f"last good command, then holds ({sum(self.rejected_commands.values())} "
                                      "rejected so far, /diagnostics rejected_commands.*)", throttle_duration_sec=1.0)
            return
        grip = None
        if sample.has_optional:  # finger -> stroke; beyond the fingers' range is closed or open, never mirrored
            closed, opened = self.robot.gripper_range
            grip = self.robot.gripper_stroke(float(np.clip(sample.position[6], min(closed, opened), max(closed, opened))))
        # Under the lock: the tick (the watch thread) reads the command and the hold latch
        # together; a command landing between its two reads would leave a stale hold latched.
        with self._lock:
            self.sup.take_command(sample.position[:6], grip, time.monotonic())

    # ------------------------------------------------------------------ cycle
    def _on_tick(self) -> None:
        with self._lock:
            drv = self.driver
            if drv is None:
                return
            if not self._streaming():
                return
            health = drv.health()
            out = self.sup.tick(time.monotonic(), health)
            if out.fault is not None:  # the driver's health, or the limit monitor (recorded, logged)
                return
            if out.estop:
                drv.emergency_stop()  # damped descent; never the 0x02 reset (latched: estopped)
                self.get_logger().error(f"no joint command for {out.age:.2f} s: damped e-stop (0x150 0x01)")
                return
            if out.command is not None:  # inside the envelope, velocity/acceleration limited, monitored
                self._send(out.command, out.gripper)

    def _send(self, q: np.ndarray, grip: Optional[float]) -> bool:
        """One command set (the supervisor's, monitored) to the arm (under the lock)."""
        try:
            ok = self.driver.send_command(q, gripper=grip, gripper_effort=float(self.p["gripper_effort"]))
        except CodecError as exc:  # cannot happen for envelope values; never a partial set
            self.sup.set_fault(f"encoding failed: {exc}")
            return False
        self.sup.sent(ok)
        return True

    def _on_feedback(self, s) -> None:
        """The driver's ``on_state``: each accepted state, published as it arrives (on the
        driver's receive thread). Published from the 200 Hz tick instead, a state went out only
        when a tick came after it: the two 5 ms cycles beat, and under load 121 of 200 states a
        second went out, 20-30 ms apart (the node holds after 15 ms and faults after 50 ms:
        issue 20, "joint_states stale for 0.050 s"). Not under the bridge's lock (a tick or a
        service holding it must not delay the feedback); ``_js_lock`` keeps teardown from
        destroying the publisher under it."""
        with self._js_lock:
            drv = self.driver
            if drv is not None:
                self._publish_state(s, drv.now())

    def _publish_state(self, s, now: float) -> None:
        # Each state once, stamped when its feedback was received (the driver's monotonic
        # stamp moved onto the ROS clock): a consumer judges staleness from the stamp, and a
        # re-stamped old state would look fresh.
        if s is None or self._pub_js is None or s.stamp == self._published_stamp:
            return
        self._published_stamp = s.stamp
        age = max(0.0, now - s.stamp)
        stamp = (self.get_clock().now() - Duration(nanoseconds=int(age * 1e9))).to_msg()
        # No fresh gripper feedback (lost, or never heard): the fingers are left out, not
        # published as closed or at their last value on a fresh stamp.
        fingers = ([] if s.gripper is None
                   else list(self.robot.gripper_signs * self.robot.finger_from_stroke(s.gripper)))
        still = [0.0] * len(fingers)
        try:
            msg = measured_joint_state(list(ARM) + list(GRIPPER[:len(fingers)]), [*s.q, *fingers],
                                       [*s.qd, *still] if s.qd is not None else [],
                                       [*s.effort, *still] if s.effort is not None else [], stamp)
        except AdapterError:  # the driver passes only plausible states: not expected, but never published
            self.counters["unpublished_states"] += 1
            return
        self._pub_js.publish(msg)

    def _publish_diagnostics(self) -> None:
        if self._pub_diag is None or self.driver is None:
            return
        with self._lock:
            code = self.sup.status()
            level, message = self.sup.status_level_message()
        rejected = dict(self.driver.rejected)
        new = {k: v - self._logged_frames.get(k, 0) for k, v in rejected.items() if v > self._logged_frames.get(k, 0)}
        if new:  # once a second at most: what the bus brought that could not be used, by reason
            self._logged_frames = rejected
            self.get_logger().warning("CAN feedback rejected in the last period: "
                                      + ", ".join(f"{k} +{v}" for k, v in sorted(new.items()))
                                      + " (/diagnostics rejected_frames.* / rejected_states.*)")
        # (copies first: the main thread and the driver's receive thread add reasons meanwhile)
        commands = dict(self.rejected_commands)
        values = dict(self.counters, status=code.value, **{f"rejected_commands.{k}": v for k, v in commands.items()},
                      **self._limit_values, torn_feedback=self.driver.torn, tx_failures_total=self.driver.tx_failures,
                      **{f"rejected_states.{k}": v for k, v in rejected.items() if k.startswith("implausible")},
                      **{f"rejected_frames.{k}": v for k, v in rejected.items() if not k.startswith("implausible")})
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [diagnostic_status(f"{self.get_name()}: piper", self.p["channel"], level, message, values)]
        self._pub_diag.publish(arr)

    # ------------------------------------------------------------------ services
    def _refuse_unconfigured(self, res, name: str):
        res.success = False
        res.message = (f"not configured: ~/{name} needs the bus; configure the node first "
                       f"(ros2 lifecycle set {self.get_fully_qualified_name()} configure)")
        return res

    def _srv_enable(self, req, res):
        with self._lock:
            drv = self.driver
            if drv is None:
                return self._refuse_unconfigured(res, "enable")
            if not self.sup.active:
                res.success = False
                res.message = (f"inactive: ~/enable only re-enables an active bridge; activate it "
                               f"(ros2 lifecycle set {self.get_fully_qualified_name()} activate)")
                return res
            if self.estopped or drv.arm_estopped():
                res.success = False
                res.message = ("e-stopped" + ("" if self.estopped else " (the arm reports an e-stop it took from "
                                              "elsewhere)") + f": {RESUME_HINT}")
                return res
            if self._streaming() and all(drv.enabled()):
                # A reset to the measured position now would jump back by the tracking lag.
                res.success, res.message = True, "already enabled and streaming: nothing sent"
                return res
            self.sup.begin_enable()  # (a driver may report disabled): stop streaming first
            bus_off = drv.bus_off
            why = drv.recover()  # a latched bus-off / implausibility, if its cause is gone
        if why is not None:
            res.success, res.message = False, f"not recovered: {why}"
            return res
        why = self._enable()
        res.success = why is None
        if why is not None:
            res.message = why
        elif bus_off:
            res.message = ("bus-off cleared (feedback back, no error frames since); re-enabled holding the "
                           "measured position, power never dropped")
        else:
            res.message = "enabled, holding the measured position"
        return res

    def _srv_disable(self, req, res):
        with self._lock:
            if self.driver is None:
                return self._refuse_unconfigured(res, "disable")
            self.sup.disable()
            res.success = bool(self.driver.disable())
        res.message = ("motors disabled (the arm falls if unsupported); ~/enable to resume" if res.success
                       else "the disable frame could not be sent (bus fault?)")
        return res

    def _srv_estop(self, req, res):
        with self._lock:
            if self.driver is None:
                return self._refuse_unconfigured(res, "emergency_stop")
            res.success = bool(self.driver.emergency_stop())  # latched in the driver: estopped
            self.sup.estop()  # and in the supervisor (counted)
        res.message = ("damped e-stop sent (0x150 0x01)" if res.success
                       else "the e-stop frame could not be sent (bus fault?): use the arm's e-stop button")
        return res

    def _srv_resume(self, req, res):
        with self._lock:
            if self.driver is None:
                return self._refuse_unconfigured(res, "resume")
            # Ours, or one the arm reports (sent by another node on the bus, or latched before
            # a cleanup and configure: the arm outlives the bridge's flag).
            if not (self.estopped or self.driver.arm_estopped()):
                res.success = False
                res.message = ("not e-stopped: nothing to resume. ~/resume sends 0x150 0x02, which drops arm "
                               "power (the arm falls); it only clears an e-stop. After other faults use ~/enable")
                return res
            self.driver.resume()  # the firmware drops power: the motors are off from here (latch cleared)
            self.sup.resume()
            active = self.sup.active
        if not active:
            res.success, res.message = True, "e-stop cleared (0x150 0x02: motors off); activate to enable"
            return res
        why = self._enable()
        res.success, res.message = why is None, why or "e-stop cleared and re-enabled at the measured position"
        return res


def main(args=None) -> None:
    run(PiperCanBridge, args, on_exit=lambda n: n._close())


if __name__ == "__main__":
    main()
