"""piper_can_bridge: the Agilex Piper over CAN as a managed ROS 2 node.

configure opens the bus and checks it; activate enables the motors (targets =
measured first, all six drivers confirmed); deactivate holds; cleanup closes.
Joint commands (``sensor_msgs/JointState`` from actionground_node) are
streamed at 200 Hz as complete 0x155-0x157 + 0x159 sets, through the limit
envelope and a per-cycle rate limiter of the bridge's own, so nothing the
bridge emits is outside the limits whatever it receives. Its own watchdog
(the Piper has no host-loss protection): commands older than
``command_hold_timeout`` -> hold the measured position; older than
``command_estop_timeout`` -> damped e-stop (0x150 B0 = 0x01, never the reset
0x02). Bus-off, lost feedback, failing transmission or an arm status other
than normal -> stop commanding, fault, re-enable required.

    ros2 run actionground_ros piper_can_bridge --ros-args -p channel:=can0
    ros2 run actionground_ros piper_can_bridge --ros-args -p simulated:=true   # no arm needed
"""

from __future__ import annotations

import threading
import time
from typing import Optional

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from actionground_ros.core import JointCommandStreamer, RobotModel
from actionground_ros.core.descriptions.piper import JOINT_NAMES_ARM as ARM, JOINT_NAMES_GRIPPER as GRIPPER
from actionground_ros.piper.codec import CodecError
from actionground_ros.piper.driver import PiperConnectionError, PiperDriver, PiperFault
from msg_adapters import AdapterError, diagnostic_status, joint_state_sample

from .runtime import AutostartMixin, run

PARAMS = (
    ("interface", "socketcan", "python-can interface (socketcan on a robot; virtual for the simulated arm)"),
    ("channel", "can0", "CAN channel"),
    ("bitrate", 1_000_000, "CAN bitrate [bit/s] (the Piper needs 1000000)"),
    ("simulated", False, "host a simulated Piper on python-can's virtual bus in this process (no arm needed)"),
    ("dh_is_offset", 1, "joint-zero convention of the firmware (piper_sdk dh_is_offset)"),
    ("command_topic", "actionground/joint_command", "joint commands in: sensor_msgs/JointState (joint1..6, joint7)"),
    ("joint_states_topic", "joint_states_single", "feedback out: sensor_msgs/JointState (what config/piper.yaml reads)"),
    ("rate", 200.0, "command and feedback publication rate [Hz]"),
    ("speed_percent", 100, "firmware speed percent (0x151)"),
    ("gripper_effort", 1.0, "gripper effort [N m] (0..5)"),
    ("command_hold_timeout", 0.1, "joint commands older than this: hold the measured position [s]"),
    ("command_estop_timeout", 0.5, "joint commands older than this: damped e-stop [s]"),
    ("fault_timeout", 0.1, "no consistent feedback / failing transmission for this long: fault [s]"),
    ("enable_timeout", 5.0, "all six drivers must report enabled within this [s]"),
    ("autostart", True, "configure and activate at startup"),
)


class PiperCanBridge(AutostartMixin, LifecycleNode):
    """Lifecycle node between joint commands and the Piper's CAN bus."""

    def __init__(self, node_name: str = "piper_can_bridge", **kwargs):
        super().__init__(node_name, **kwargs)
        for name, default, desc in PARAMS:
            self.declare_parameter(name, default, ParameterDescriptor(description=desc, read_only=name != "speed_percent"))
        self.p = {name: self.get_parameter(name).value for name, _, _ in PARAMS}
        self.driver: Optional[PiperDriver] = None
        self.sim = None
        self.fault: Optional[str] = None
        self.estopped = False
        self._lock = threading.RLock()
        self._command = None  # (arm q, gripper stroke, receive time)
        self._hold_q = None
        self._fresh_since_hold = False
        self._active = False
        self.counters = {"commands": 0, "rejected": 0, "sent_sets": 0, "tx_failures": 0, "holds": 0, "estops": 0}
        self._pub_js = self._pub_diag = None
        if self.p["autostart"]:
            self._start_autostart()

    # ------------------------------------------------------------------ lifecycle
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        p = self.p
        robot = RobotModel.piper(dh_is_offset=int(p["dh_is_offset"]))
        self.envelope = robot.envelope()
        self.period = 1.0 / float(p["rate"])
        try:
            if p["simulated"]:
                from actionground_ros.piper.sim import SimulatedPiper
                self.sim = SimulatedPiper(channel=p["channel"], interface="virtual").start()
                interface = "virtual"
            else:
                interface = p["interface"]
            self.driver = PiperDriver(interface=interface, channel=p["channel"], bitrate=int(p["bitrate"]),
                                      fault_timeout=float(p["fault_timeout"])).connect()
        except PiperConnectionError as exc:
            self.get_logger().error(f"configure refused: {exc}")
            self._close()
            return TransitionCallbackReturn.FAILURE
        deadline = time.monotonic() + 1.0
        while self.driver.latest() is None and time.monotonic() < deadline:
            time.sleep(0.005)
        if self.driver.latest() is None:
            self.get_logger().error(f"configure refused: no feedback from the arm on {interface}:{p['channel']} "
                                    "(powered? slave mode? feedback IDs moved by a master/slave setting?)")
            self._close()
            return TransitionCallbackReturn.FAILURE
        # Reliable: reaches both reliable and best-effort subscribers.
        self._pub_js = self.create_lifecycle_publisher(JointState, p["joint_states_topic"],
                                                       QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        self._pub_diag = self.create_lifecycle_publisher(DiagnosticArray, "/diagnostics", 10)
        self._sub = self.create_subscription(JointState, p["command_topic"], self._on_command,
                                             QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        self._services = [self.create_service(Trigger, f"~/{name}", cb) for name, cb in (
            ("enable", self._srv_enable), ("disable", self._srv_disable),
            ("emergency_stop", self._srv_estop), ("resume", self._srv_resume))]
        self._timer = self.create_timer(self.period, self._on_tick)
        self._diag_timer = self.create_timer(1.0, self._publish_diagnostics)
        self.get_logger().info(f"configured: {'simulated Piper' if p['simulated'] else 'Piper'} on "
                               f"{interface}:{p['channel']}, feedback on {p['joint_states_topic']}")
        return TransitionCallbackReturn.SUCCESS

    def _enable(self) -> Optional[str]:
        try:
            state = self.driver.enable(timeout=float(self.p["enable_timeout"]), speed_percent=int(self.p["speed_percent"]))
        except PiperFault as exc:
            return str(exc)
        with self._lock:
            self.streamer = JointCommandStreamer(self.envelope, self.period)
            self.streamer.reset(np.array(state.q))
            self._hold_q = np.array(state.q)
            self._fresh_since_hold = False
            self._command = None
            self.fault = None
            self.estopped = False
        return None

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self.driver.check_firmware_limits()
        except PiperFault as exc:
            self.get_logger().error(f"activate refused: {exc}")
            return TransitionCallbackReturn.FAILURE
        why = self._enable()
        if why is not None:
            self.get_logger().error(f"activate refused: {why}")
            return TransitionCallbackReturn.FAILURE
        ret = super().on_activate(state)
        self._active = True
        self.get_logger().info("active: motors enabled, holding the measured position")
        return ret

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        with self._lock:
            self._active = False
            latest = self.driver.latest()
            if latest is not None and self.fault is None:
                self.driver.send_command(latest.q)  # hold where the arm is; motors stay enabled
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._close()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = False
        self._close()
        return TransitionCallbackReturn.SUCCESS

    def _close(self) -> None:
        if self.driver is not None:
            self.driver.close()
            self.driver = None
        if self.sim is not None:
            self.sim.stop()
            self.sim = None

    # ------------------------------------------------------------------ commands in
    def _on_command(self, msg: JointState) -> None:
        try:
            sample = joint_state_sample(msg, ARM, GRIPPER[:1])
        except AdapterError:
            self.counters["rejected"] += 1
            return
        self.counters["commands"] += 1
        self._fresh_since_hold = True
        grip = 2.0 * float(sample.position[6]) if sample.has_optional else None  # finger -> stroke
        self._command = (sample.position[:6].copy(), grip, time.monotonic())

    # ------------------------------------------------------------------ cycle
    def _on_tick(self) -> None:
        with self._lock:
            drv = self.driver
            if drv is None:
                return
            latest = drv.latest()
            self._publish_state(latest)
            if not self._active or self.fault is not None or self.estopped:
                return
            why = drv.health()
            if why is not None:
                self.fault = why
                self.get_logger().error(f"FAULT: {why}; commanding stopped, call ~/enable after fixing it")
                return
            now = time.monotonic()
            age = now - self._command[2] if self._command is not None else None
            if age is not None and age > float(self.p["command_estop_timeout"]):
                drv.emergency_stop()  # damped descent; never the 0x02 reset
                self.estopped = True
                self.counters["estops"] += 1
                self.get_logger().error(f"no joint command for {age:.2f} s: damped e-stop (0x150 0x01)")
                return
            if age is None or age > float(self.p["command_hold_timeout"]):
                # Commands went stale: hold where the arm is now (latched once per stale
                # spell; re-reading the measured position every cycle would let it sag).
                if (self._hold_q is None or self._fresh_since_hold) and latest is not None:
                    self._hold_q = np.array(latest.q)
                    self._fresh_since_hold = False
                    self.counters["holds"] += 1
                target, grip = self._hold_q, None
            else:
                target, grip = self._command[0], self._command[1]
            if target is None:
                return
            self.streamer.set_target(target, 0.0)
            q = self.streamer.step()  # inside the envelope, velocity/acceleration limited
            try:
                ok = drv.send_command(q, gripper=grip, gripper_effort=float(self.p["gripper_effort"]))
            except CodecError as exc:  # cannot happen for envelope values; never a partial set
                self.fault = f"encoding failed: {exc}"
                return
            self.counters["sent_sets" if ok else "tx_failures"] += 1

    def _publish_state(self, s) -> None:
        if s is None or self._pub_js is None:
            return
        msg = JointState()
        msg.header.stamp = self.get_clock().now().to_msg()
        finger = (s.gripper or 0.0) / 2.0
        msg.name = list(ARM) + list(GRIPPER)
        msg.position = list(s.q) + [finger, -finger]
        if s.qd is not None:
            msg.velocity = list(s.qd) + [0.0, 0.0]
        if s.effort is not None:
            msg.effort = list(s.effort) + [0.0, 0.0]
        self._pub_js.publish(msg)

    def _publish_diagnostics(self) -> None:
        if self._pub_diag is None or self.driver is None:
            return
        level = "error" if (self.fault or self.estopped) else ("ok" if self._active else "warn")
        message = self.fault or ("e-stop: call ~/resume (the arm drops power: support it) then ~/enable"
                                 if self.estopped else ("streaming" if self._active else "inactive"))
        values = dict(self.counters, torn_feedback=self.driver.torn, tx_failures_total=self.driver.tx_failures,
                      **{f"rejected_frames.{k}": v for k, v in self.driver.rejected.items()})
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [diagnostic_status(f"{self.get_name()}: piper", self.p["channel"], level, message, values)]
        self._pub_diag.publish(arr)

    # ------------------------------------------------------------------ services
    def _srv_enable(self, req, res):
        why = self._enable()
        res.success, res.message = why is None, why or "enabled, holding the measured position"
        return res

    def _srv_disable(self, req, res):
        with self._lock:
            self._active_before = self._active
            res.success = bool(self.driver and self.driver.disable())
            self.fault = "disabled on request"
        res.message = "motors disabled (the arm falls if unsupported); ~/enable to resume"
        return res

    def _srv_estop(self, req, res):
        with self._lock:
            res.success = bool(self.driver and self.driver.emergency_stop())
            self.estopped = True
            self.counters["estops"] += 1
        res.message = "damped e-stop sent (0x150 0x01)"
        return res

    def _srv_resume(self, req, res):
        with self._lock:
            if self.driver is None:
                res.success, res.message = False, "not configured"
                return res
            self.driver.resume()
            self.driver.clear_bus_off()
        why = self._enable()
        res.success, res.message = why is None, why or "e-stop cleared and re-enabled at the measured position"
        return res


def main(args=None) -> None:
    run(PiperCanBridge, args, on_exit=lambda n: n._close())


if __name__ == "__main__":
    main()
