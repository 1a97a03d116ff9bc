"""A piper_can_bridge with its simulated Piper, a peer node and a frame recorder (shared by the
bridge tests).

The bridge and the peer spin on executors of their own over real DDS (loopback); a recorder Bus
on the same python-can virtual channel sees every command frame the bridge emits, with the time
the virtual bus stamped on it at send.
"""

from __future__ import annotations

import dataclasses
import itertools
import threading
import time
from typing import Callable, List

import can
import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from actionground_ros.core import RobotModel
from actionground_ros.core.params import load_params
from actionground_ros.core.safety import MotionLimitChecker
from actionground_ros.nodes.actionground_node import ActionGroundNode
from actionground_ros.nodes.piper_can_bridge import PiperCanBridge
from actionground_ros.nodes.runtime import SpinThread
from actionground_ros.piper import codec
from actionground_ros.piper import protocol as P
from node_harness import ROOT
from waiting import wait_until

_channels = itertools.count()
ENV = RobotModel.piper().envelope()
#: The limits the arm itself has: the envelope without its margin and fractions.
HARD = RobotModel.piper().envelope(position_margin=0.0, velocity_fraction=1.0, acceleration_fraction=1.0)
JOINT_IDS = (P.JOINT_CTRL_12, P.JOINT_CTRL_34, P.JOINT_CTRL_56)
PERIOD = 1.0 / 200.0
WIRE = 1e-5  # 0.001 deg rounding on the wire [rad] (8.7e-6)
MARKER = 0x7F0  # a frame no Piper node sends: Rig.sync()'s marker


def wait(pred, timeout=3.0):
    return wait_until(pred, timeout)


class Rig:
    def __init__(self, with_node: bool = False, **bridge_params):
        self.channel = f"bridge_test_{next(_channels)}"
        self.ctx = Context()
        rclpy.init(context=self.ctx)
        # A lenient feedback fault timeout: the simulated arm is a thread of this test process,
        # which can stall: 0.1 s on a loaded CI machine, and 0.56 s late in a whole suite on a
        # quiet one (the process then holds the suite's heap; a fresh-clone check's 3.12 run
        # failed test_a_lost_gripper_feedback... on "joint feedback lost for 0.561 s"). The 0.1 s
        # bound itself is checked with a manual clock in test_piper_driver.py and
        # test_piper_supervisor.py; the loss tests here wait long enough for 2 s.
        params = dict(simulated=True, channel=self.channel, autostart=False, fault_timeout=2.0)
        params.update(bridge_params)
        self.bridge = PiperCanBridge(context=self.ctx,
                                     parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
        self.nodes = [self.bridge]
        self.node = None
        if with_node:
            p = load_params(ROOT / "config" / "piper.yaml")
            p.update(autostart=False, action_timeout=2.0, joint_state_fault_timeout=2.0,
                     joint_state_hold_periods=40)
            self.node = ActionGroundNode(context=self.ctx, parameter_overrides=[
                Parameter(k, value=list(v) if isinstance(v, tuple) else v) for k, v in p.items()])
            self.nodes.append(self.node)
        self.peer = rclpy.create_node("bridge_test_peer", context=self.ctx)
        self._clients = {}  # (service type, name) -> the peer's client (call)
        self.nodes.append(self.peer)
        self.states = []  # positions of every joint_states message
        self.js = []  # (header stamp [s], positions, wall receive time [s])
        self.peer.create_subscription(JointState, "joint_states_single", self._on_js, 50)
        self.pub_cmd = self.peer.create_publisher(JointState, "actionground/joint_command", 10)
        self.executors = []
        for n in self.nodes:
            ex = SingleThreadedExecutor(context=self.ctx)
            ex.add_node(n)
            self.executors.append(SpinThread(ex).start())
        self.recorder = None
        self.frames: List = []
        self._streams: List[threading.Event] = []

    def _on_js(self, m: JointState) -> None:
        self.states.append(list(m.position))
        self.js.append((m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec, list(m.position), time.time()))

    def record(self) -> "Rig":
        """Start recording the command frames on the channel (before configure, to see all)."""
        self.recorder = can.Bus(interface="virtual", channel=self.channel)
        self._marker_bus = can.Bus(interface="virtual", channel=self.channel)
        self._markers = 0
        self._rec_stop = threading.Event()

        def record():
            while not self._rec_stop.is_set():
                m = self.recorder.recv(timeout=0.01)
                if m is None:
                    continue
                if m.arbitration_id == MARKER:
                    self._markers += 1
                elif m.arbitration_id < 0x200 or m.arbitration_id == P.MOTOR_ENABLE:
                    self.frames.append((time.monotonic(), m))

        self._rec = threading.Thread(target=record, daemon=True)
        self._rec.start()
        return self

    def sync(self) -> None:
        """Wait until the recorder has taken every frame sent before this call: the virtual
        bus delivers in order, so a marker sent now arrives after all of them."""
        goal = self._markers + 1
        self._marker_bus.send(can.Message(arbitration_id=MARKER, data=bytes(8), is_extended_id=False))
        assert wait(lambda: self._markers >= goal, 5.0), "the recorder did not see its marker"

    def start(self, activate: bool = True) -> "Rig":
        assert self.bridge.trigger_configure() == TransitionCallbackReturn.SUCCESS
        if self.recorder is None:
            self.record()
        if activate:
            assert self.bridge.trigger_activate() == TransitionCallbackReturn.SUCCESS
        # DDS discovery: commands published before the match would be lost.
        assert wait(lambda: self.pub_cmd.get_subscription_count() > 0, 5.0)
        return self

    def command(self, q, finger=0.02):
        m = JointState()
        m.name = [f"joint{i}" for i in range(1, 9)]
        m.position = [float(v) for v in q] + [finger, -finger]
        self.pub_cmd.publish(m)

    def stream(self, q_of_t: Callable[[float], np.ndarray], rate: float = 200.0) -> threading.Event:
        """Publish ``q_of_t(t)`` (t [s] since the call) at ``rate`` from a thread until the
        returned event is set (or the rig closes)."""
        stop = threading.Event()
        t0 = time.monotonic()

        def run():
            next_t = t0
            while not stop.is_set():
                self.command(q_of_t(time.monotonic() - t0))
                next_t += 1.0 / rate
                stop.wait(max(0.0, next_t - time.monotonic()))

        threading.Thread(target=run, daemon=True).start()
        self._streams.append(stop)
        return stop

    def call(self, srv_type, name: str, request=None, timeout: float = 10.0):
        """Call a service of the bridge from the peer node over DDS; the response (or fail)."""
        # One client per service, kept (matched once). The "not available" of whole-file runs
        # (1 in 7) was not the client: the closed rigs' bridges stayed on the graph with their
        # lifecycle servers until collected, and rmw_fastrtps calls a service available only
        # while the request readers and reply writers it has discovered under the name are as
        # many (AutostartMixin.destroy_node now takes them down).
        key = (srv_type, name)
        client = self._clients.get(key)
        if client is None:
            client = self._clients[key] = self.peer.create_client(srv_type, name)
        assert client.wait_for_service(timeout_sec=10.0), f"service {name} not available"
        fut = client.call_async(request if request is not None else srv_type.Request())
        done = threading.Event()
        fut.add_done_callback(lambda _: done.set())
        assert done.wait(timeout), f"no answer from {name} within {timeout} s"
        return fut.result()

    def joint_frames(self, since: int = 0, sync: bool = False):
        """The recorded 0x155-0x157 frames, from the ``since``-th on (all sent so far: ``sync``)."""
        if sync:
            self.sync()
        return [(t, m) for t, m in list(self.frames) if m.arbitration_id in JOINT_IDS][since:]

    def mark(self) -> int:
        """Where to start checking a stream about to be started: the first frame of the last
        command set sent so far. That set was encoded before the stream began (a set is encoded
        whole), so the check sees at least one set from before it. A plain frame count is not
        enough: it can fall inside a set (the recorder takes a set's three frames one by one),
        decode_sets drops that partial set, and a command that reaches the bridge within one
        tick then makes the first decoded set a moving one, which the checker (a stream starts
        at rest) reads as twice the acceleration."""
        frames = self.joint_frames(sync=True)
        for k in range(len(frames) - 1, -1, -1):
            if frames[k][1].arbitration_id == JOINT_IDS[0]:
                return k
        return 0

    def close(self):
        """Stop everything; every step is tried even when one fails (a bridge left running
        would go on publishing on this domain into whatever runs next), then the first
        error is raised."""
        for s in self._streams:
            s.set()
        steps = []
        if self.recorder is not None:
            steps += [self._rec_stop.set, self._rec.join, self.recorder.shutdown, self._marker_bus.shutdown]
        steps += [spin.stop for spin in self.executors]
        steps.append(self.bridge._close)
        steps += [n.destroy_node for n in self.nodes]
        steps.append(lambda: rclpy.shutdown(context=self.ctx))
        errors = []
        for step in steps:
            try:
                step()
            except Exception as exc:  # noqa: BLE001 - the rest must still run; raised below
                errors.append(exc)
        if errors:
            raise errors[0]


def tap_states(bridge, sink: Callable) -> None:
    """Call ``sink`` with every state the bridge's driver accepts, before the bridge publishes
    it (the bridge publishes each state from the driver's ``on_state``: chained, not replaced)."""
    publish = bridge.driver.on_state

    def on_state(s) -> None:
        sink(s)
        publish(s)

    bridge.driver.on_state = on_state


def decode_sets(frames, with_time: bool = False):
    """Joint command sets [rad] from recorded 0x155-0x157 frames, in order (with the bus
    timestamp of each set's last frame when ``with_time``)."""
    q, out, times = [None] * 6, [], []
    for _, m in frames:
        cmd = codec.decode_message(m)
        q[2 * cmd.index: 2 * cmd.index + 2] = cmd.angles
        if cmd.index == 2 and None not in q:
            out.append(list(q))
            times.append(m.timestamp)
    return (np.array(out), np.array(times)) if with_time else np.array(out)


def wire_envelope(envelope=ENV, period: float = PERIOD):
    """The envelope widened by the wire's 0.001 deg rounding (position by one rounding, the
    backward differences by two and four), for checking commands decoded from CAN frames."""
    return dataclasses.replace(
        envelope, lower=envelope.lower - WIRE, upper=envelope.upper + WIRE,
        velocity=envelope.velocity + 2 * WIRE / period, acceleration=envelope.acceleration + 4 * WIRE / period ** 2)


def limit_violations(sets: np.ndarray, restarts=(), measured=None, envelope=ENV, period: float = PERIOD) -> List[str]:
    """Every way the command sets leave the envelope or the per-cycle limiter's bounds, judged
    by core.safety.MotionLimitChecker (backward differences at ``period``, a stream starting
    at rest) with the wire's rounding as the tolerance. ``restarts``: indices of sets that
    legitimately start a new stream (the first command after the motors were enabled);
    ``measured``: per restart, the measured position it must start from (or None)."""
    checker = MotionLimitChecker(wire_envelope(envelope, period), period,
                                 hard_lower=envelope.hard_lower - WIRE, hard_upper=envelope.hard_upper + WIRE,
                                 first_tolerance=2 * WIRE)
    starts = sorted({0, *restarts})
    at = dict(zip(sorted(restarts), measured)) if measured is not None else {}
    out: List[str] = []
    for a, b in zip(starts, starts[1:] + [len(sets)]):
        checker.restart()
        out += [f"(stream from set {a}) {v}" for v in checker.check_stream(sets[a:b], measured=at.get(a))]
    return out


def rate_of(times: np.ndarray) -> float:
    """Mean rate [Hz] of events at ``times`` [s]."""
    return (len(times) - 1) / float(times[-1] - times[0])


def now_offset() -> float:
    """ROS system time minus the monotonic clock [s] (to compare stamps with driver stamps)."""
    return time.time() - time.monotonic()

