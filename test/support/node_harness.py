"""In-process harness for actionground_node over real DDS (Fast DDS on loopback).

The node under test and a peer node (publishing joint states, scene poses and
actions, recording every output with its arrival time) spin in a
multi-threaded executor on a context of their own.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Callable, Optional

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rclpy._rclpy_pybind11 import RCLError
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from actionground_ros.core.params import load_params
from actionground_ros.nodes.actionground_node import ActionGroundNode
from actionground_ros.nodes.runtime import SpinThread
from waiting import wait_until

ROOT = Path(__file__).resolve().parents[2]
PIPER_Q = np.array([0.0, 1.3, -0.9, 0.0, 1.0, 0.0])
NAMES = [f"joint{i}" for i in range(1, 9)]
OBJECT = (0.30, 0.08, 0.0)
TARGET = (0.24, -0.12, 0.0)
# Lenient watchdogs for tests that are not about them: a Python publisher thread
# sharing the GIL with the node must not trip a 50 ms fault by accident.
LENIENT = {"joint_state_period": 0.05, "joint_state_hold_periods": 10, "joint_state_fault_timeout": 2.0,
           "action_timeout": 1.0, "scene_timeout": 1000.0}


class Harness:
    def __init__(self, overrides: Optional[dict] = None, config: str = "piper.yaml", lenient: bool = True,
                 cli_args: Optional[list] = None):
        self.ctx = Context()
        rclpy.init(context=self.ctx)
        params = load_params(ROOT / "config" / config)
        if lenient:
            params.update(LENIENT)
        params.update(overrides or {})
        params.setdefault("autostart", False)
        plist = [Parameter(k, value=list(v) if isinstance(v, tuple) else v) for k, v in params.items()]
        self.node = ActionGroundNode(context=self.ctx, parameter_overrides=plist, cli_args=cli_args)
        self.peer = rclpy.create_node("test_peer", context=self.ctx)
        self.js_topic = params.get("joint_states_topic", "joint_states")
        self.pub_js = self.peer.create_publisher(JointState, self.js_topic, 10)
        self.pub_obj = self.peer.create_publisher(PoseStamped, "scene/object_pose", 10)
        self.pub_tgt = self.peer.create_publisher(PoseStamped, "scene/target_pose", 10)
        rel = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.pub_act = self.peer.create_publisher(Float64MultiArray, "policy/action", rel)
        self.pub_act_stamped = self.peer.create_publisher(JointTrajectory, "policy/action_stamped", rel)
        self.refined: list[tuple[float, list]] = []
        self.commands: list[tuple[float, list]] = []
        self.command_stamps: list[float] = []  # header stamps of self.commands [s], in step
        self.command_arrays: list[list] = []
        self.debug: list[DiagnosticStatus] = []
        self.diagnostics: list[DiagnosticArray] = []
        self._lock = threading.Lock()
        sub = self.peer.create_subscription
        sub(Float64MultiArray, "actionground/refined_action", lambda m: self._rec(self.refined, list(m.data)), rel)
        sub(JointState, "actionground/joint_command", self._rec_command, rel)
        sub(Float64MultiArray, "actionground/joint_position_command", lambda m: self.command_arrays.append(list(m.data)), rel)
        sub(DiagnosticStatus, "actionground/debug", lambda m: self.debug.append(m), rel)
        sub(DiagnosticArray, "/diagnostics", lambda m: self.diagnostics.append(m), rel)
        # One single-threaded executor per node (as in production: the node runs in a
        # process of its own with a SingleThreadedExecutor), each in its own thread.
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.peer_executor = SingleThreadedExecutor(context=self.ctx)
        self.peer_executor.add_node(self.peer)
        self._spin = SpinThread(self.executor).start()
        self._spin_peer = SpinThread(self.peer_executor).start()
        self.q = np.concatenate([PIPER_Q, [0.02, -0.02]])
        self.names = list(NAMES)
        self.velocity: Optional[list] = [0.0] * 8
        self.effort: Optional[list] = [0.0] * 8
        self.stamp_offset = 0.0
        self.scene = True  # the feeder publishes scene poses (False: no object perception)
        self._feeding = False
        self._feeder: Optional[threading.Thread] = None

    def _rec(self, store, data):
        with self._lock:
            store.append((time.monotonic(), data))

    def _rec_command(self, m: JointState) -> None:
        with self._lock:
            self.commands.append((time.monotonic(), list(m.position)))
            self.command_stamps.append(m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec)

    def stamped_commands(self):
        """(commands, header stamps) recorded so far, consistent with each other."""
        with self._lock:
            return [q for _, q in self.commands], list(self.command_stamps)

    # -- inputs ---------------------------------------------------------------
    def stamp(self, offset: float = 0.0) -> Time:
        ns = self.node.get_clock().now().nanoseconds + int((offset + self.stamp_offset) * 1e9)
        return Time(sec=ns // 10**9, nanosec=ns % 10**9)

    def publish_state(self, q=None, names=None) -> None:
        m = JointState()
        m.header.stamp = self.stamp()
        m.name = list(names if names is not None else self.names)
        m.position = [float(v) for v in (q if q is not None else self.q)]
        if self.velocity is not None:
            m.velocity = list(self.velocity)
        if self.effort is not None:
            m.effort = list(self.effort)
        self.pub_js.publish(m)

    def publish_scene(self, obj=OBJECT, tgt=TARGET, frame="base_link") -> None:
        for pub, xyz in ((self.pub_obj, obj), (self.pub_tgt, tgt)):
            p = PoseStamped()
            p.header.frame_id = frame
            p.header.stamp = self.stamp()
            p.pose.position.x, p.pose.position.y, p.pose.position.z = xyz
            pub.publish(p)

    def start_feeding(self, period: float = 0.005) -> None:
        self._feeding = True

        def run():
            k = 0
            while self._feeding:
                if not self.ctx.ok():
                    return  # the node under test shut the context down (a test of that)
                try:
                    self.publish_state()
                    if k % 10 == 0 and self.scene:
                        self.publish_scene()
                except RCLError:
                    if self.ctx.ok():
                        raise
                    return
                k += 1
                time.sleep(period)

        self._feeder = threading.Thread(target=run, daemon=True)
        self._feeder.start()

    def stop_feeding(self) -> None:
        self._feeding = False
        if self._feeder is not None:
            self._feeder.join()

    def act(self, values) -> None:
        m = Float64MultiArray()
        m.data = [float(v) for v in values]
        self.pub_act.publish(m)

    def act_chunk(self, actions: np.ndarray) -> None:
        from std_msgs.msg import MultiArrayDimension
        m = Float64MultiArray()
        h = actions.shape[0]
        m.layout.dim = [MultiArrayDimension(label="step", size=h, stride=7 * h),
                        MultiArrayDimension(label="action", size=7, stride=7)]
        m.data = actions.ravel().tolist()
        self.pub_act.publish(m)

    def act_stamped(self, actions, offsets=None, stamp_offset: float = 0.0, frame="base_link", stamp=None) -> None:
        m = JointTrajectory()
        m.header.stamp = stamp if stamp is not None else self.stamp(stamp_offset)
        m.header.frame_id = frame
        m.joint_names = ["dx", "dy", "dz", "droll", "dpitch", "dyaw", "gripper"]
        actions = np.atleast_2d(actions)
        offsets = offsets if offsets is not None else [0.05 * k for k in range(len(actions))]
        for a, t in zip(actions, offsets):
            p = JointTrajectoryPoint()
            p.positions = [float(v) for v in a]
            p.time_from_start.sec = int(t)
            p.time_from_start.nanosec = int(round((t - int(t)) * 1e9))
            m.points.append(p)
        self.pub_act_stamped.publish(m)

    # -- control ----------------------------------------------------------------
    def wait_for(self, predicate: Callable[[], bool], timeout: float = 5.0) -> bool:
        return wait_until(predicate, timeout)

    def wait_matched(self, timeout: float = 5.0) -> None:
        """Wait until DDS discovery connected the peer's publishers to the node."""
        assert self.wait_for(lambda: self.pub_js.get_subscription_count() > 0
                             and self.pub_act.get_subscription_count() > 0, timeout), "no DDS match"

    def configure_and_activate(self) -> None:
        from rclpy.lifecycle import TransitionCallbackReturn
        assert self.node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        self.wait_matched()
        self.start_feeding()
        assert self.wait_for(lambda: (self.node.object_position is not None or not self.scene) and self.node.joint_state is not None)
        assert self.node.trigger_activate() == TransitionCallbackReturn.SUCCESS

    def snapshot(self, store):
        with self._lock:
            return list(store)

    def close(self) -> None:
        self.stop_feeding()
        self._spin.stop()
        self._spin_peer.stop()
        self.node.destroy_node()
        self.peer.destroy_node()
        rclpy.try_shutdown(context=self.ctx)
