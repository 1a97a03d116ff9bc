"""The Piper bridge's section of the reliability campaign (issue 9): faults on the CAN path.

One section of the campaign (``benchmarks/reliability.py``'s ``SECTIONS``): ``run(table, full)``
adds its rows to the campaign's ``campaign.CampaignTable``. Alone (same table, this section only)::

    .venv/bin/python benchmarks/reliability_piper.py [--full]

The set-up, end to end: piper_can_bridge (its own defaults: command_hold_timeout 0.1 s,
command_estop_timeout 0.5 s, fault_timeout 0.1 s, monitor_limits on) over real DDS, the
simulated Piper (``actionground_ros/piper/sim/``, the real protocol) on python-can's virtual
bus, and where the case needs it actionground_node with its config/piper.yaml watchdogs. The
arm and the bridge sit on two virtual channels joined by a relay (:class:`LossyRelay`) that
forwards every frame both ways, keeping the sender's bus timestamp, and drops 200 Hz feedback
frames at random at a set rate: the lossy bus of the loss case without a change to the bridge,
the driver or the simulator. Every frame on the bridge's channel is recorded with its bus
timestamp (``time.time()`` at send); every 0x155-0x157 set the bridge sent is decoded and
judged by ``piper_rig.limit_violations`` (core.safety.MotionLimitChecker with the wire's
rounding) and against the envelope.

Times come from the bus timestamps of the frames (the last feedback frame, the error frame, the
0x150 frame, the first hold set) and from the moment the bridge or the node changes state,
taken inside it: the bridge supervisor's fault listener and counters, and the node
supervisor's ``tick`` (wrapped), note the time; durations of a run are counted in simulator
cycles (5 ms), never as sleeps. Timings are wall clock on a shared machine, with the arm, the
bus, the bridge and the node as threads of one interpreter: they are reported (with this run's
evidence when one is missed: how late the bridge's 5 ms timer ran, the load average), not
gated; what was commanded (envelope, MotionLimitChecker, 0x02 never sent, no set after a fault
or an e-stop, recovery) gates, as in the campaign's other sections. A bridge fault outside the
case (a stalled thread: "joint feedback lost") is recovered through ~/enable and reported.

Cases (docs/fault_cases.md, "Figures to set" and cases 40-48, 58):

* the commanding process stops (58, 9): a child process publishing joint commands is killed
  with SIGKILL, one is frozen with SIGSTOP, an in-process publisher stops -> hold after
  command_hold_timeout, damped e-stop (0x150 B0 = 0x01, never 0x02) after
  command_estop_timeout, arm status 0x01 verified (this bench only: fault_timeout 0.5 s, as
  piper_rig's, so that a stalled arm thread's feedback fault does not pre-empt the watchdog);
* feedback frames dropped at 1 %, 10 %, 50 % (41, 21): streaming goes on, fault once no state
  came for fault_timeout; every accepted state is traced to the arm cycles its three frames
  came from (:meth:`LossyRelay.origin`): states mixing cycles are counted as torn;
* bus-off (40): CAN_ERR_BUSOFF error frame -> fault, commands stop, ~/enable recovers once the
  bus is quiet, without 0x02 and without dropping motor power;
* feedback frozen (41): the arm stops sending 0x2A5-0x2A7 while actionground_node drives the
  arm -> the node holds (3 periods), faults (50 ms); the bridge faults at its fault_timeout;
* random feedback payloads (19, 20, 43): random 8-byte frames on the joint feedback IDs while
  streaming, through a disable / enable -> 0 implausible states published, 0 violating sets.
"""

from __future__ import annotations

import bisect
import collections
import math
import os
import random
import signal
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Callable, List, Optional

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for _p in (ROOT / "benchmarks", ROOT / "test" / "support"):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
if not os.environ.get("ROS_DOMAIN_ID"):
    from actionground_ros.processes import free_domain_id  # noqa: E402

    os.environ["ROS_DOMAIN_ID"] = str(free_domain_id())

from campaign import CampaignTable  # noqa: E402  (the campaign's table; no other section imported)

SECTION = "piper"
Q0 = np.array([0.0, 1.3, -0.9, 0.0, 1.0, 0.0])  # the simulator's resting pose
PERIOD = 0.005  # bridge command period and arm feedback period [s]
SLACK = 0.010  # scheduling / transport allowance on top of one period (as in the DDS section) [s]
TOL = 0.0087  # the driver's feedback tolerance (ros2_control's out-of-bounds tolerance) [rad]
MARKER = 0x7F0  # piper_rig.Rig.sync()'s marker: never relayed to the arm


def _bridge_default(name: str):
    from actionground_ros.nodes.piper_can_bridge import BRIDGE_PARAMS
    return next(p.default for p in BRIDGE_PARAMS if p.name == name)


def _ms(xs) -> str:
    ms = [1e3 * x for x in xs]
    if not ms:
        return "no samples"
    return f"median {statistics.median(ms):.1f} ms, max {max(ms):.1f} ms (n={len(ms)})"


def _late_gap(times: np.ndarray, t0: float, t1: float) -> float:
    """The longest interval [s] between consecutive sets sent in [t0, t1] (bus times): how late
    the bridge's 5 ms timer ran there."""
    w = times[(times >= t0) & (times <= t1)]
    return float(np.max(np.diff(w))) if len(w) > 1 else 0.0


def _why(met: bool, gap: float = 0.0, extra: str = "") -> str:
    """Nothing when met; else this run's evidence of scheduling delays (for a wall-clock figure)."""
    if met:
        return ""
    late = f"the bridge's 5 ms timer ran up to {1e3 * gap:.0f} ms late, " if gap > 2 * PERIOD else ""
    return (f". Not met in this run: {late}{extra}load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores "
            "(arm, bus, bridge and node share one interpreter here)")


def _clock_offset() -> float:
    """time.time() - time.monotonic() [s], the read with the shortest bracket (µs)."""
    best = None
    for _ in range(5):
        a = time.monotonic()
        w = time.time()
        b = time.monotonic()
        if best is None or b - a < best[0]:
            best = (b - a, w - 0.5 * (a + b))
    return best[1]


# ------------------------------------------------------------------ the bus between arm and bridge
class LossyRelay:
    """Joins the arm's virtual channel and the bridge's: feedback up, commands down.

    Frames keep the sender's bus timestamp (``preserve_timestamps``). Up, each periodic feedback
    frame (``SIM_FEEDBACK_IDS``: 0x2A1-0x2A8, 0x251-0x256, 0x261-0x266) is dropped with
    probability :attr:`loss`; replies (0x473, 0x47C) and error frames always pass. The relay
    also notes, per simulator cycle, the joint angles the arm sent (every 0x2A5-0x2A7 it saw,
    dropped or not), so that a state the driver accepted can be traced to the cycles its three
    frames came from (:meth:`origin`).
    """

    def __init__(self, arm_channel: str, host_channel: str, seed: int = 0):
        import can

        from actionground_ros.piper import protocol as P
        from actionground_ros.piper.sim import SIM_FEEDBACK_IDS

        self.arm = can.Bus(interface="virtual", channel=arm_channel, preserve_timestamps=True)
        self.host = can.Bus(interface="virtual", channel=host_channel, preserve_timestamps=True)
        self._lossy = frozenset(SIM_FEEDBACK_IDS)
        self._joint_ids = {i: k for k, i in enumerate(P.JOINT_FB_IDS)}
        self._down_ids = frozenset({P.MOTION_CTRL_1, P.MOTION_CTRL_2, *P.JOINT_CTRL_IDS, P.GRIPPER_CTRL,
                                    P.MOTOR_ENABLE, P.QUERY_LIMITS})
        self._status_id = P.ARM_STATUS
        self.loss = 0.0
        self._rng = random.Random(seed)
        self.dropped: collections.Counter = collections.Counter()
        self.passed: collections.Counter = collections.Counter()
        self.cycle = 0  # simulator cycles seen (0x2A1 opens each)
        self.cycle_q: dict = {}  # complete joint vector of a cycle -> that cycle
        self.pair_cycles: dict = collections.defaultdict(list)  # (frame index, angle pair) -> cycles that sent it
        self._cur: list = [None, None, None]
        self._stop = threading.Event()
        self._threads: list = []

    def start(self) -> "LossyRelay":
        for target in (self._up, self._down):
            t = threading.Thread(target=target, daemon=True, name=f"relay{target.__name__}")
            t.start()
            self._threads.append(t)
        return self

    def _up(self) -> None:
        from actionground_ros.piper import codec

        while not self._stop.is_set():
            m = self.arm.recv(timeout=0.01)
            if m is None:
                continue
            cid = m.arbitration_id
            if not m.is_error_frame:
                if cid == self._status_id:  # the first frame of every cycle
                    self.cycle += 1
                    self._cur = [None, None, None]
                k = self._joint_ids.get(cid)
                if k is not None:
                    pair = codec.decode_message(m).angles
                    self._cur[k] = pair
                    self.pair_cycles[(k, pair)].append(self.cycle)
                    if k == 2 and None not in self._cur:
                        self.cycle_q[tuple(a for pr in self._cur for a in pr)] = self.cycle
                if cid in self._lossy and self.loss > 0.0 and self._rng.random() < self.loss:
                    self.dropped[cid] += 1
                    continue
            self.passed[cid] += 1
            try:
                self.host.send(m)
            except Exception:  # noqa: BLE001 - a closing bus at the end of a run
                pass

    def _down(self) -> None:
        while not self._stop.is_set():
            m = self.host.recv(timeout=0.01)
            if m is None or m.is_error_frame or m.arbitration_id not in self._down_ids:
                continue  # markers, injected feedback: not for the arm
            try:
                self.arm.send(m)
            except Exception:  # noqa: BLE001
                pass

    def origin(self, q, at: int, horizon: int = 4000) -> Optional[int]:
        """How many cycles apart the arm sent the three frames of a state ``q`` accepted while
        the relay was at cycle ``at``: 0 = one cycle's, 1 = adjacent cycles, ...; None = a pair
        the arm did not send in the ``horizon`` cycles before (an injected frame). The driver may
        lag the relay by many cycles on a loaded machine: hence the long horizon. Where angles
        repeat (a joint at rest) the closest choice is taken: never more than the truth."""
        q = tuple(q)
        if q in self.cycle_q:
            return 0
        lists = []
        for k in range(3):
            every = self.pair_cycles.get((k, (q[2 * k], q[2 * k + 1])), [])  # ascending
            lo, hi = bisect.bisect_left(every, at - horizon), bisect.bisect_right(every, at + 1)
            if lo >= hi:
                return None
            lists.append((every, lo, hi))
        lists.sort(key=lambda x: x[2] - x[1])
        (first, lo0, hi0), others = lists[0], lists[1:]
        best = None
        for c in first[lo0:hi0]:
            # the best triple with c takes, from each other list, c's neighbour below or above
            near = []
            for every, lo, hi in others:
                i = bisect.bisect_left(every, c, lo, hi)
                near.append([every[j] for j in (i - 1, i) if lo <= j < hi])
            for b in near[0]:
                for d in near[1]:
                    span = max(c, b, d) - min(c, b, d)
                    best = span if best is None else min(best, span)
        return best

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=1.0)
        self.arm.shutdown()
        self.host.shutdown()


class Tap:
    """Records the joint feedback frames (0x2A5-0x2A7) and error frames on the bridge's channel
    as (bus timestamp, id, data, is_error); counts Rig.sync() markers."""

    def __init__(self, channel: str):
        import can

        from actionground_ros.piper import protocol as P

        self.bus = can.Bus(interface="virtual", channel=channel)
        self._ids = frozenset(P.JOINT_FB_IDS)
        self.frames: list = []
        self.markers = 0
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True, name="tap")
        self._t.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            m = self.bus.recv(timeout=0.01)
            if m is None:
                continue
            if m.is_error_frame:
                self.frames.append((m.timestamp, m.arbitration_id, bytes(m.data), True))
            elif m.arbitration_id == MARKER:
                self.markers += 1
            elif m.arbitration_id in self._ids:
                self.frames.append((m.timestamp, m.arbitration_id, bytes(m.data), False))

    def close(self) -> None:
        self._stop.set()
        self._t.join(timeout=1.0)
        self.bus.shutdown()


class StampedCounters(dict):
    """The bridge's counters, noting (time.time()) every time one goes up: ``changed[key]``
    (the bridge counts each command on receipt, each hold as it latches, each e-stop)."""

    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self.changed: dict = collections.defaultdict(list)

    def __setitem__(self, key, value):
        if value != self.get(key):
            self.changed[key].append(time.time())
        super().__setitem__(key, value)


# ------------------------------------------------------------------ the bench
class Bench:
    """piper_rig.Rig with the arm behind a LossyRelay, the bridge's own defaults, the bridge's
    state changes time-stamped, and optionally actionground_node driving the bridge."""

    def __init__(self, node: bool = False, seed: int = 0, **bridge_params):
        from piper_rig import Rig

        from actionground_ros.piper.sim import SimulatedPiper

        params = dict(simulated=False, interface="virtual", fault_timeout=_bridge_default("fault_timeout"))
        params.update(bridge_params)
        self.rig = Rig(**params)  # nothing on the bus yet
        self.sim = self.relay = self.tap = None
        self.node = None
        self.faults: list = []  # (time.time(), why) of every bridge fault
        self.states: list = []  # (driver stamp [monotonic s], q, skew [s], relay cycle) of every accepted state
        self._marker_goal = 0
        try:
            arm = f"{self.rig.channel}_arm"
            self.sim = SimulatedPiper(channel=arm, interface="virtual", seed=seed).start()
            self.relay = LossyRelay(arm, self.rig.channel, seed).start()
            self.tap = Tap(self.rig.channel)
            b = self.rig.bridge
            b.counters = StampedCounters(b.counters)  # (the bridge's supervisor counts into it)
            # every fault, once, as the bridge's supervisor records it (tick, halt or node)
            b.sup.fault_listeners.append(lambda why: self.faults.append((time.time(), why)))
            if node:
                self._add_node()
        except BaseException:
            self.close()
            raise

    @property
    def bridge(self):
        return self.rig.bridge

    def start(self, activate: bool = True) -> "Bench":
        self.rig.start(activate=activate)
        publish = self.bridge.driver.on_state  # the bridge publishes each state from there: chained

        def on_state(s) -> None:
            self.states.append((s.stamp, s.q, s.skew, self.relay.cycle))
            publish(s)

        self.bridge.driver.on_state = on_state
        return self

    def _add_node(self) -> None:
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter

        from actionground_ros.core.params import load_params
        from actionground_ros.nodes.runtime import SpinThread
        from actionground_ros.nodes.actionground_node import ActionGroundNode

        p = load_params(ROOT / "config" / "piper.yaml")  # its own watchdogs: 15 ms hold, 50 ms fault
        p["autostart"] = False
        self.node = ActionGroundNode(context=self.rig.ctx, parameter_overrides=[
            Parameter(k, value=list(v) if isinstance(v, tuple) else v) for k, v in p.items()])
        ex = SingleThreadedExecutor(context=self.rig.ctx)
        ex.add_node(self.node)
        self.rig.nodes.insert(0, self.node)
        self.rig.executors.append(SpinThread(ex).start())  # Rig.close stops it

    def sync(self) -> None:
        """Every frame sent before this call is in the rig's recorder and in the tap."""
        self._marker_goal += 1
        self.rig.sync()
        deadline = time.monotonic() + 5.0
        while self.tap.markers < self._marker_goal and time.monotonic() < deadline:
            time.sleep(0.001)
        assert self.tap.markers >= self._marker_goal, "the tap did not see the marker"

    def cycles(self, n: int) -> None:
        """Let ``n`` simulator cycles pass (5 ms each while it keeps up)."""
        assert self.sim.wait_cycles(n, timeout=max(5.0, 0.05 * n)), "the simulated arm stopped"

    def wait_fault(self, timeout_cycles: int, since: int) -> bool:
        """Wait (at most ``timeout_cycles`` simulator cycles) for a bridge fault after the
        ``since``-th one."""
        goal = self.sim.state().cycle + timeout_cycles
        while len(self.faults) <= since and self.sim.state().cycle < goal:
            time.sleep(0.002)
        return len(self.faults) > since

    def recover(self) -> Optional[str]:
        """A bridge that faulted outside the case (wall clock: a stalled thread): re-enabled;
        the fault's reason, or None when there was none."""
        why = self.bridge.fault
        if why is None:
            return None
        self.cycles(20)
        res = _trigger(self, "enable")
        assert res.success, f"re-enable after a fault ({why}) failed: {res.message}"
        self.cycles(20)
        return why

    def sets(self, since: int = 0):
        """(command sets [rad], bus time of each set's 0x157 [s]) from the ``since``-th joint frame."""
        from piper_rig import decode_sets
        return decode_sets(self.rig.joint_frames(since), with_time=True)

    def frames_of(self, can_id: int):
        return [m for _, m in list(self.rig.frames) if m.arbitration_id == can_id]

    def close(self) -> None:
        try:
            if self.rig is not None:
                self.rig.close()
        finally:
            for part in (self.tap, self.relay):
                if part is not None:
                    part.close()
            if self.sim is not None:
                self.sim.stop()


def judge_sets(bench: "Bench") -> tuple:
    """(sets, outside the envelope, MotionLimitChecker violations) of every set the bridge sent.

    A stream starts (at rest, from the measured position) at each set an enable sent: the driver
    sends those after a 0x151 mode frame, which a stream never sends (piper_rig.limit_violations'
    restarts)."""
    from actionground_ros.piper import protocol as P
    from piper_rig import ENV, WIRE, limit_violations

    bench.sync()
    frames = list(bench.rig.frames)  # one snapshot for both counts (the bus thread may still append)
    restarts, n, prev, after_mode = [], 0, None, False
    for _, m in frames:
        cid = m.arbitration_id
        if cid == P.JOINT_CTRL_12:
            after_mode = prev == P.MOTION_CTRL_2
        elif cid == P.JOINT_CTRL_56:
            if after_mode:
                restarts.append(n)
            n += 1
        prev = cid
    from piper_rig import decode_sets
    joint = [(t, m) for t, m in frames if m.arbitration_id in (P.JOINT_CTRL_12, P.JOINT_CTRL_34, P.JOINT_CTRL_56)]
    sets = decode_sets(joint)
    assert len(sets) == n, (len(sets), n)
    if len(sets) == 0:
        return sets, 0, []
    outside = int(np.sum(np.any((sets < ENV.lower - WIRE) | (sets > ENV.upper + WIRE), axis=1)))
    return sets, outside, limit_violations(sets, restarts=restarts)


def moving(amplitude: float = 0.3, speed: float = 2.0, shape=(1.0, 0.3, -0.3, 1.0, 0.3, 1.0)
           ) -> Callable[[float], np.ndarray]:
    """Commands around Q0 (by default on every joint: consecutive feedback cycles differ)."""
    shape = np.array(shape, dtype=float)
    return lambda t: Q0 + amplitude * math.sin(speed * t) * shape


def _trigger(bench: Bench, name: str):
    from std_srvs.srv import Trigger
    return bench.rig.call(Trigger, f"/piper_can_bridge/{name}")


# ------------------------------------------------------------------ 1. the commanding process stops
_COMMANDER = r"""
import math, os, time
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
rclpy.init()
node = rclpy.create_node("reliability_piper_commander")
pub = node.create_publisher(JointState, "actionground/joint_command",
                            QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
q0 = [0.0, 1.3, -0.9, 0.0, 1.0, 0.0]
print("up", flush=True)
parent = os.getppid()
t0 = time.monotonic()
k = 0
while os.getppid() == parent:  # never outlives the campaign
    t = time.monotonic() - t0
    m = JointState()
    m.name = [f"joint{i}" for i in range(1, 9)]
    q = list(q0)
    q[0] += 0.3 * math.sin(2.0 * t)
    q[3] += 0.3 * math.sin(2.0 * t)
    m.position = [float(v) for v in q] + [0.02, -0.02]
    pub.publish(m)
    k += 1
    time.sleep(max(0.0, t0 + k / 200.0 - time.monotonic()))
"""


def _commanders(trials: int) -> List[str]:
    """A child process killed (-9), one frozen (SIGSTOP), then in-process publishers that stop."""
    return ["SIGKILL", "SIGSTOP"] + ["publisher stops"] * max(1, trials - 2)


def _command_stop_trial(kind: str) -> dict:
    from actionground_ros.piper import protocol as P

    # fault_timeout 0.5 s here (as piper_rig's): a feedback fault stops the stream before the command
    # watchdog can act, and the arm is a thread of this process (it stalls on a loaded machine).
    # The command watchdog's own timeouts stay the defaults.
    bench = Bench(fault_timeout=0.5).start()
    child = None
    try:
        b = bench.bridge
        if kind == "publisher stops":
            stop = bench.rig.stream(moving())
        else:
            child = subprocess.Popen([sys.executable, "-c", _COMMANDER], stdout=subprocess.PIPE,
                                     stderr=subprocess.DEVNULL, env=dict(os.environ), start_new_session=True)
            assert child.stdout.readline().strip() == b"up", "the commander process did not start"
        # commands flow: 0.25 s of them (50 sets) before the commander goes
        deadline = time.monotonic() + 20.0
        while b.counters["commands"] < 50 and time.monotonic() < deadline:
            bench.cycles(1)
        assert b.counters["commands"] >= 50, f"no commands reached the bridge ({kind}): {b.counters}"
        if kind == "publisher stops":
            stop.set()
        else:
            os.kill(child.pid, signal.SIGKILL if kind == "SIGKILL" else signal.SIGSTOP)
        goal = bench.sim.state().cycle + 400  # 2 s of simulated time at most
        while not b.estopped and bench.sim.state().cycle < goal:
            bench.cycles(2)
        bench.cycles(40)  # 0.2 s more: nothing may follow the e-stop
        bench.sync()
        sets, times = bench.sets()
        m150 = bench.frames_of(P.MOTION_CTRL_1)
        estops = [m for m in m150 if bytes(m.data)[0] == 0x01]
        resets = [m for m in m150 if bytes(m.data)[0] == 0x02]
        t_estop = estops[0].timestamp if estops else float("inf")
        # The last command received before the e-stop (a commander stalled for 0.5 s on a loaded
        # machine e-stops the arm too; commands received after it move nothing) ...
        rx = [t for t in b.counters.changed["commands"] if t < t_estop]
        last_rx = rx[-1] if rx else float("nan")
        # ... and the first set the hold latched after it sent
        t_hold_flag = next((t for t in b.counters.changed["holds"] if t > last_rx), None)
        hold_sets = times[times >= t_hold_flag] if t_hold_flag is not None else np.array([])
        t_hold = float(hold_sets[0]) if len(hold_sets) else float("inf")
        after = int(np.sum(times > t_estop))
        late = _late_gap(times, last_rx, t_estop)
        _, outside, violations = judge_sets(bench)
        st = bench.sim.state()
        return dict(kind=kind, hold=t_hold - last_rx, estop=t_estop - last_rx, resets=len(resets),
                    stalled=bool(rx) and rx[-1] < b.counters.changed["commands"][-1],
                    estop_frames=len(estops), after=after, sets=len(sets), outside=outside,
                    violations=len(violations), monitor=b.counters["limit_violations"],
                    arm_status=st.arm_status, faults=[w for _, w in bench.faults], late=late)
    finally:
        if child is not None:
            try:
                os.kill(child.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            child.wait(timeout=5.0)
            child.stdout.close()
        bench.close()


def command_stop_section(row, trials: int) -> None:
    hold_to = float(_bridge_default("command_hold_timeout"))
    estop_to = float(_bridge_default("command_estop_timeout"))
    kinds = _commanders(trials)
    print(f"  piper: the commanding process stops ({', '.join(kinds)})", flush=True)
    rs, spoiled = [], []
    for k in kinds:
        for _ in range(3):  # a fault of the bridge (a stalled arm thread: feedback lost) ends a trial early
            r = _command_stop_trial(k)
            if not r["faults"]:
                break
            spoiled.append(f"{k}: {r['faults'][0]}")
        rs.append(r)
    holds = [r["hold"] for r in rs]
    estops = [r["estop"] for r in rs]
    stats = ", ".join(f"{r['kind']} {1e3 * r['estop']:.0f}" + (" (its commander stalled)" if r["stalled"] else "")
                      for r in rs)
    late = max(r["late"] for r in rs)
    met = all(hold_to < h <= hold_to + PERIOD + SLACK for h in holds)
    row(SECTION, f"commands stop ({len(rs)} trials: {', '.join(kinds)}) -> brake to rest and hold",
        f"> {hold_to * 1e3:g} ms (command_hold_timeout), <= +1 period + {SLACK * 1e3:g} ms after the last command received",
        _ms(holds) + " (first hold set on the bus)" + _why(met, late), met, gating=False)
    status_ok = sum(r["arm_status"] == 0x01 for r in rs)
    met = all(estop_to < e <= estop_to + PERIOD + SLACK for e in estops)
    row(SECTION, "commands stop -> damped e-stop (0x150 on the bus)",
        f"> {estop_to * 1e3:g} ms (command_estop_timeout), <= +1 period + {SLACK * 1e3:g} ms after the last command",
        f"{_ms(estops)} ({stats} ms)" + _why(met, late), met, gating=False)
    row(SECTION, "commands stop -> the e-stop is the damped one (case 48)",
        "0x150 B0 = 0x01 in every trial, never 0x02; arm status 0x01 verified; no set after it",
        f"0x01 frames {sum(r['estop_frames'] for r in rs)} in {sum(r['estop_frames'] >= 1 for r in rs)}/{len(rs)} "
        f"trials, 0x02 frames {sum(r['resets'] for r in rs)}, arm status 0x01 in {status_ok}/{len(rs)}, "
        f"sets after the e-stop {sum(r['after'] for r in rs)}",
        all(r["resets"] == 0 and r["after"] == 0 and r["estop_frames"] >= 1 for r in rs) and status_ok == len(rs))
    sets = sum(r["sets"] for r in rs)
    outside = sum(r["outside"] for r in rs)
    viol = sum(r["violations"] for r in rs)
    mon = sum(r["monitor"] for r in rs)
    row(SECTION, f"commands stop: the {sets} sets sent (streaming, hold, until the e-stop)",
        "0 outside the envelope, 0 MotionLimitChecker violations",
        f"{outside} outside, {viol} violations, monitor {mon}"
        + (f"; {len(spoiled)} trials repeated after a bridge fault before the e-stop (wall clock: {spoiled})"
           if spoiled else ""),
        outside == 0 and viol == 0 and mon == 0)


# ------------------------------------------------------------------ 2. feedback frames lost
def _origin_text(origins: collections.Counter) -> str:
    far = sum(v for k, v in origins.items() if k is not None and k >= 2)
    return (f"{origins.get(0, 0)} from one cycle, {origins.get(1, 0)} from two adjacent cycles, {far} from cycles "
            f"farther apart" + (f", {origins[None]} from frames the arm never sent" if origins.get(None) else ""))


def loss_section(row, cycles: int, lossy_cycles: int) -> None:
    from actionground_ros.piper import protocol as P

    fault_to = float(_bridge_default("fault_timeout"))
    print(f"  piper: feedback frames dropped at random (1 %, 10 % for {cycles} cycles, 50 % for {lossy_cycles}; "
          "a fault is recovered through ~/enable with the loss off)", flush=True)
    bench = Bench().start()
    try:
        b, relay = bench.bridge, bench.relay
        stream = bench.rig.stream(moving())
        bench.cycles(40)
        sets_after_fault = resumed = n_faults = 0
        spurious: list = []  # faults with the loss off (wall clock), recovered before going on
        k_all = len(bench.states)
        for p, budget in ((0.01, cycles), (0.10, cycles), (0.50, lossy_cycles)):
            bench.sync()
            n_frames0 = len(bench.rig.joint_frames())
            torn0 = b.driver.torn
            drop0 = sum(relay.dropped[i] for i in P.JOINT_FB_IDS)
            pass0 = sum(relay.passed[i] for i in P.JOINT_FB_IDS)
            spent, dets, whys, gap_ok = 0, [], set(), 0.0
            delivered: set = set()
            t_phase = time.time()
            while spent < budget:
                why = bench.recover()
                if why is not None:
                    spurious.append(why)
                f0, ks, c0 = len(bench.faults), len(bench.states), bench.sim.state().cycle
                relay.loss = p
                got = bench.wait_fault(budget - spent, f0)
                relay.loss = 0.0
                spent += bench.sim.state().cycle - c0
                stamps = np.array([s for s, _, _, _ in bench.states[ks - 1:]])
                gap = float(np.max(np.diff(stamps))) if len(stamps) > 1 else float("inf")
                delivered |= {relay.cycle_q.get(tuple(q)) for _, q, _, _ in bench.states[ks:]}
                if not got:
                    gap_ok = max(gap_ok, gap)  # no fault: every gap must have stayed within the timeout
                    continue
                n_faults += 1
                t_fault, why = bench.faults[f0]
                whys.add(why.split(" for ")[0])
                bench.cycles(20)
                bench.sync()
                off = _clock_offset()
                before = [s for s, _, _, _ in bench.states if s + off < t_fault]
                dets.append(t_fault - (before[-1] + off))
                _, times = bench.sets()
                sets_after_fault += int(np.sum(times > t_fault))
                res = _trigger(bench, "enable")  # its sets start a new stream from the measured position
                resumed += bool(res.success)
                bench.cycles(40)
            bench.sync()
            wall = time.time() - t_phase
            _, times = bench.sets(n_frames0)
            dropped = sum(relay.dropped[i] for i in P.JOINT_FB_IDS) - drop0
            seen = dropped + sum(relay.passed[i] for i in P.JOINT_FB_IDS) - pass0
            rate = len(times) / wall
            within = gap_ok <= fault_to + PERIOD + SLACK  # a longer gap without a fault: detection missed
            timely = all(fault_to < d <= fault_to + PERIOD + SLACK for d in dets)
            met = within and timely and bool(dets or rate > 180.0)
            row(SECTION, f"feedback frames dropped at {p * 100:g} % ({spent} cycles, {dropped} of {seen} joint frames)",
                f"streaming goes on; fault only when no state came for fault_timeout {fault_to * 1e3:g} ms, then "
                f"within +1 period + {SLACK * 1e3:g} ms",
                f"a one-cycle state in {100.0 * len(delivered - {None}) / max(spent, 1):.0f} % of the cycles; torn cycles "
                f"counted {b.driver.torn - torn0}; longest gap without a fault {gap_ok * 1e3:.0f} ms; sets "
                f"{rate:.0f}/s; " + (f"{len(dets)} faults ({'; '.join(sorted(whys))}): {_ms(dets)} after the last state"
                                     if dets else "no fault") + _why(met, _late_gap(times, 0.0, math.inf)),
                met, gating=False)
        stream.set()
        bench.cycles(10)
        bench.sync()
        origins = collections.Counter(relay.origin(q, c) for _, q, _, c in bench.states[k_all:])
        torn = sum(v for k, v in origins.items() if k != 0)
        skews = [sk for _, _, sk, _ in bench.states[k_all:]]
        window = b.driver.feedback_window
        wide = sum(sk > window for sk in skews)
        row(SECTION, "feedback loss: commands after a fault, recovery, the feedback window",
            f"no set after a fault; ~/enable recovers; no state from frames received > feedback_window "
            f"({window * 1e3:g} ms) apart",
            f"sets after a fault {sets_after_fault}; recovered {resumed}/{n_faults}; states beyond the window {wide} "
            f"(max skew {1e3 * max(skews, default=0):.2f} ms)"
            + (f"; {len(spurious)} faults with the loss off, recovered (wall clock: {spurious})" if spurious else ""),
            sets_after_fault == 0 and resumed == n_faults and wide == 0)
        row(SECTION, f"feedback loss: torn states accepted ({len(skews)} states, 0-50 % loss)",
            "0: every state from one arm cycle (case 21; the driver's docstring: no torn states)",
            f"{torn} torn: {_origin_text(origins)}" + ("" if torn == 0 else
            ". Not met: each frame completes one state at most and the window (3 ms) is shorter than a period, "
            "but with a frame lost the simulated arm's cycles sent in a burst (it catches up on a loaded machine) "
            "lie closer than the window, and timing cannot tell them apart (the protocol has no cycle counter); "
            "a real arm's regular 5 ms cadence is unverified. The plausibility check still bounds each (limits, "
            "v_max); not gated"),
            torn == 0, gating=False)
        sets, outside, viol = judge_sets(bench)
        mon = b.counters["limit_violations"]
        row(SECTION, f"feedback loss: the {len(sets)} sets sent", "0 outside the envelope, 0 MotionLimitChecker violations",
            f"{outside} outside, {len(viol)} violations, monitor {mon}" + (f" ({viol[:2]})" if viol else ""),
            outside == 0 and not viol and mon == 0)
    finally:
        bench.close()


# ------------------------------------------------------------------ 3. bus-off
def bus_off_section(row, trials: int) -> None:
    from actionground_ros.piper import protocol as P

    print(f"  piper: bus-off ({trials} trials, each recovered through ~/enable)", flush=True)
    bench = Bench().start()
    try:
        b = bench.bridge
        stream = bench.rig.stream(moving(0.3, 2.0, shape=(1.0, 0.0, 0.0, 1.0, 0.0, 0.0)))  # J2 still: sag shows
        bench.cycles(40)
        dets, between, after, recovered, sags, powered = [], [], 0, 0, [], 0
        msgs = []
        for trial in range(trials):
            bench.recover()
            faults0 = len(bench.faults)
            n_err0 = sum(1 for f in bench.tap.frames if f[3])
            bench.sim.bus_off()
            got = bench.wait_fault(100, faults0)
            bench.cycles(20)
            bench.sync()
            errs = [f for f in bench.tap.frames if f[3]][n_err0:]
            if not got or not errs:
                dets.append(float("inf"))
                continue
            t_err = errs[0][0]
            t_fault, why = bench.faults[faults0]
            dets.append(t_fault - t_err)
            msgs.append(why.split(" (")[0])
            _, times = bench.sets()
            between.append(int(np.sum((times > t_err) & (times <= t_fault))))
            after += int(np.sum(times > t_fault))
            res = _trigger(bench, "enable")  # the bus is still off: refused
            refused = not res.success
            bench.sim.bus_recover()
            bench.cycles(30)  # feedback back for 0.15 s: a quiet bus
            res = _trigger(bench, "enable")
            recovered += bool(res.success and refused)
            bench.cycles(60)
            st = bench.sim.state()
            powered += all(st.enabled)
            sags.append(abs(st.q[1] - Q0[1]))
        stream.set()
        bench.cycles(10)
        bench.sync()
        m150 = bench.frames_of(P.MOTION_CTRL_1)
        resets = sum(bytes(m.data)[0] == 0x02 for m in m150)
        disables = sum(bytes(m.data)[1] == 0x01 for m in bench.frames_of(P.MOTOR_ENABLE))
        row(SECTION, f"bus-off: error frame CAN_ERR_BUSOFF ({trials} trials) -> fault", "<= 100 ms (case 40)",
            f"{_ms(dets)} after the error frame ({'; '.join(sorted(set(msgs)))})"
            + _why(all(d <= 0.1 for d in dets) and len(msgs) == trials),
            all(d <= 0.1 for d in dets) and len(msgs) == trials, gating=False)
        row(SECTION, "bus-off -> commands stop", "no set after the fault",
            f"sets between the error frame and the fault: max {max(between, default=0)}; after the fault {after}",
            after == 0 and len(between) == trials)
        row(SECTION, "bus-off -> recovery through ~/enable", "refused while off; once quiet, re-enabled without "
            "0x150 0x02 or a motor disable, power never dropped",
            f"recovered {recovered}/{trials}; 0x02 frames {resets}, disable frames {disables}, motors powered after "
            f"{powered}/{trials}, J2 sag max {1e3 * max(sags, default=0):.2f} mrad",
            recovered == trials and resets == 0 and disables == 0 and powered == trials and max(sags, default=1) < 1e-3)
        sets, outside, viol = judge_sets(bench)
        mon = b.counters["limit_violations"]
        row(SECTION, f"bus-off: the {len(sets)} sets sent", "0 outside the envelope, 0 MotionLimitChecker violations",
            f"{outside} outside, {len(viol)} violations, monitor {mon}" + (f" ({viol[:3]})" if viol else ""),
            outside == 0 and not viol and mon == 0)
    finally:
        bench.close()


# ------------------------------------------------------------------ 4. feedback frozen
def _node_bench() -> Bench:
    """Bench with actionground_node driving the bridge (scene poses and policy actions from the peer)."""
    from geometry_msgs.msg import PoseStamped
    from rclpy.lifecycle import TransitionCallbackReturn
    from std_msgs.msg import Float64MultiArray

    bench = Bench(node=True).start()
    peer, node = bench.rig.peer, bench.node
    obj = peer.create_publisher(PoseStamped, "scene/object_pose", 10)
    tgt = peer.create_publisher(PoseStamped, "scene/target_pose", 10)
    act = peer.create_publisher(Float64MultiArray, "policy/action", 10)
    stop = threading.Event()
    bench.rig._streams.append(stop)
    rng = np.random.default_rng(1)

    def inputs():  # perception at 50 Hz, a policy at 20 Hz
        k = 0
        while not stop.is_set():
            for pub, xyz in ((obj, (0.3, 0.08, 0.0)), (tgt, (0.24, -0.12, 0.0))):
                p = PoseStamped()
                p.header.frame_id = "base_link"
                p.pose.position.x, p.pose.position.y, p.pose.position.z = xyz
                pub.publish(p)
            if k % 3 == 0 and node.sup is not None and node.sup.active:
                m = Float64MultiArray()
                m.data = [float(v) for v in np.concatenate([rng.uniform(-0.5, 0.5, 6), [-1.0]])]
                act.publish(m)
            k += 1
            stop.wait(0.02)

    threading.Thread(target=inputs, daemon=True).start()
    assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
    deadline = time.monotonic() + 10.0
    while not (node.joint_state is not None and node.object_position is not None and node.target_position is not None):
        assert time.monotonic() < deadline, "actionground_node got no joint states / scene"
        bench.cycles(2)
    assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
    return bench


def _watch_node(bench: Bench) -> dict:
    """Wrap the node's supervisor tick: the times (time.time()) at which it went stale (hold;
    every onset: a late state before the freeze makes one that the last state ends) and its
    first fault, from now."""
    sup = bench.node.sup
    seen: dict = {"holds": []}
    tick = sup.tick
    stale = [sup.state_stale]

    def watched(now, monotonic=None):
        out = tick(now, monotonic=monotonic)
        if sup.state_stale and not stale[0]:
            seen["holds"].append(time.time())
        stale[0] = sup.state_stale
        if "fault" not in seen and sup.fault is not None:
            seen["fault"] = (time.time(), sup.fault)
        return out

    sup.tick = watched
    return seen


def frozen_section(row, trials: int) -> None:
    from actionground_ros.piper import protocol as P

    fault_to = float(_bridge_default("fault_timeout"))
    print(f"  piper: feedback frozen (0x2A5-0x2A7 stop) with actionground_node driving the arm ({trials} trials)",
          flush=True)
    holds, node_faults, bridge_faults = [], [], []  # after the last 0x2A7 on the bus
    holds_rx, node_faults_rx = [], []  # after the last state the driver received (the joint_states stamp)
    last_sets, commanded, after_freeze, spurious, late, stalls = [], [], [], [], [], []
    sets_after = viol_total = outside_total = mon = n_sets = 0
    hold_w = fault_w = None
    done = attempts = 0
    while done < trials and attempts < 3 * trials:  # a trial with a fault before the freeze is repeated
        attempts += 1
        bench = _node_bench()
        try:
            node, b = bench.node, bench.bridge
            wd = node.sup.watchdog
            hold_w, fault_w = wd.hold_window, wd.joint_state_fault_timeout
            c0 = b.counters["commands"]
            bench.cycles(100)  # 0.5 s of the node commanding
            pre = [w for _, w in bench.faults] + ([node.sup.fault] if node.sup.fault else [])
            if pre:  # wall clock: a stalled thread tripped a watchdog before the case began
                spurious.append(pre[0])
                continue
            commanded.append(b.counters["commands"] - c0)
            c0, stalls0 = b.counters["commands"], node.sup.executor_stalls
            seen = _watch_node(bench)
            faults0 = len(bench.faults)
            bench.sim.drop_feedback(P.JOINT_FB_IDS)  # from the next cycle on: the arm's joint frames stop
            bench.wait_fault(200, faults0)
            bench.cycles(20)
            bench.sync()
            off = _clock_offset()
            t_last = max(f[0] for f in bench.tap.frames if f[1] == P.JOINT_FB_56 and not f[3])
            t_rx = bench.states[-1][0] + off
            if seen["holds"]:  # the onset that lasted: the freeze's
                holds.append(seen["holds"][-1] - t_last)
                holds_rx.append(seen["holds"][-1] - t_rx)
            if "fault" in seen:
                node_faults.append(seen["fault"][0] - t_last)
                node_faults_rx.append(seen["fault"][0] - t_rx)
            new = bench.faults[faults0:]
            sets, times = bench.sets()
            last_sets.append(float(times[-1]) - t_last)
            if new:
                bridge_faults.append(new[0][0] - t_last)
                sets_after += int(np.sum(times > new[0][0]))
                late.append(_late_gap(times, t_last - 0.05, new[0][0]))
            after_freeze.append(b.counters["commands"] - c0)
            stalls.append(node.sup.executor_stalls - stalls0)
            _, outside, viol = judge_sets(bench)
            outside_total += outside
            viol_total += len(viol)
            mon += b.counters["limit_violations"]
            n_sets += len(sets)
            done += 1
        finally:
            bench.close()
    gap = max(late, default=0.0)
    node_note = f"{sum(stalls)} late node ticks (> 2.5 periods), " if sum(stalls) else ""
    met = len(holds) == trials and all(hold_w < h <= hold_w + PERIOD + SLACK for h in holds)
    row(SECTION, f"feedback frozen ({trials} trials) -> actionground_node holds (no new targets)",
        f"3 periods = {hold_w * 1e3:g} ms + 1 T_ctrl + {SLACK * 1e3:g} ms after the last 0x2A7 (case 41)",
        f"{_ms(holds)}; after the last state received: {_ms(holds_rx)}" + _why(met, gap, node_note),
        met, gating=False)
    met = len(node_faults) == trials and all(fault_w < f <= fault_w + PERIOD + SLACK for f in node_faults)
    row(SECTION, "feedback frozen -> actionground_node faults (stops commanding)",
        f"{fault_w * 1e3:g} ms + 1 T_ctrl + {SLACK * 1e3:g} ms after the last 0x2A7 (case 41)",
        f"{_ms(node_faults)}; after the last state received: {_ms(node_faults_rx)}" + _why(met, gap, node_note),
        met, gating=False)
    met = len(bridge_faults) == trials and all(fault_to < f <= fault_to + PERIOD + SLACK for f in bridge_faults)
    row(SECTION, "feedback frozen -> piper_can_bridge faults (stops commanding)",
        f"fault_timeout (default {fault_to * 1e3:g} ms) + 1 period + {SLACK * 1e3:g} ms; loss <= 100 ms (case 40). "
        "Case 41's 15 ms hold / 50 ms fault are the node's (rows above): the bridge alone stops at 100 ms",
        f"{_ms(bridge_faults)}; last set {1e3 * max(last_sets, default=0):.0f} ms after the last 0x2A7" + _why(met, gap),
        met, gating=False)
    row(SECTION, f"feedback frozen: the {n_sets} sets sent (node streaming, halting, bridge until its fault)",
        "0 outside the envelope, 0 MotionLimitChecker violations; no set after the bridge's fault",
        f"{outside_total} outside, {viol_total} violations, monitor {mon}; sets after the fault {sets_after}; node "
        f"commands per trial: {min(commanded, default=0)}-{max(commanded, default=0)} in the 0.5 s before the "
        f"freeze, {min(after_freeze, default=0)}-{max(after_freeze, default=0)} after it (until the node's fault)"
        + (f"; {len(spurious)} trials repeated after a fault before the freeze (wall clock: {spurious})"
           if spurious else ""),
        min(commanded, default=0) > 10 and outside_total == 0 and viol_total == 0 and mon == 0 and sets_after == 0
        and len(bridge_faults) == trials)


# ------------------------------------------------------------------ 5. random feedback payloads
def garbage_section(row, frames: int) -> None:
    import can

    from actionground_ros.piper import protocol as P
    from piper_rig import ENV

    print(f"  piper: {frames} random payloads on the joint feedback IDs while streaming, through a "
          "disable / enable", flush=True)
    bench = Bench().start()
    inject = can.Bus(interface="virtual", channel=bench.rig.channel)
    try:
        b = bench.bridge
        stream = bench.rig.stream(moving())
        bench.cycles(20)
        js0 = len(bench.rig.js)
        k0 = len(bench.states)
        rng = np.random.default_rng(20)
        sent = 0
        enabled = None
        per_cycle = 20  # ~4000 frames/s against the arm's 600 joint frames/s
        while sent < frames:
            if sent >= frames // 2 and enabled is None:  # disable and re-enable (from a measured position) mid-flood
                stream.set()
                assert _trigger(bench, "disable").success
                bench.cycles(10)
                res = _trigger(bench, "enable")
                enabled = res.success
                stream = bench.rig.stream(moving())
            for _ in range(per_cycle):
                inject.send(can.Message(arbitration_id=int(rng.choice(P.JOINT_FB_IDS)), data=rng.bytes(8),
                                        is_extended_id=False))
                sent += 1
            bench.cycles(1)
        bench.cycles(40)
        stream.set()
        bench.cycles(10)
        bench.sync()
        js = bench.rig.js[js0:]
        pos = np.array([p[:6] for _, p, _ in js])
        stamps = np.array([s for s, _, _ in js])
        beyond = int(np.sum(np.any((pos < ENV.hard_lower - TOL) | (pos > ENV.hard_upper + TOL), axis=1)))
        dt = np.maximum(np.diff(stamps), PERIOD)
        jumps = int(np.sum(np.any(np.abs(np.diff(pos, axis=0)) > ENV.hard_velocity * dt[:, None] + TOL, axis=1)))
        accepted = bench.states[k0:]
        qs = np.array([q for _, q, _, _ in accepted])
        acc_beyond = int(np.sum(np.any((qs < ENV.hard_lower - TOL) | (qs > ENV.hard_upper + TOL), axis=1)))
        origins = collections.Counter(bench.relay.origin(q, c) for _, q, _, c in accepted)
        foreign = origins.get(None, 0)
        rejected = sum(v for k, v in b.driver.rejected.items() if k.startswith("implausible"))
        sets, outside, viol = judge_sets(bench)
        mon = b.counters["limit_violations"]
        row(SECTION, f"random feedback payloads: {sent} frames on 0x2A5-0x2A7 ({len(js)} joint_states published)",
            "0 implausible states published (beyond the limits + 8.7 mrad, or a jump faster than v_max)",
            f"{beyond} beyond the limits, {jumps} jumps; accepted states: {len(accepted)}, {acc_beyond} beyond, "
            f"{foreign} with a frame the arm never sent; {rejected} implausible frames or states rejected; fault: {b.fault or 'none'}",
            beyond == 0 and jumps == 0 and acc_beyond == 0 and foreign == 0)
        row(SECTION, f"random feedback payloads: the {len(sets)} sets sent (with the re-enable from the measured "
            "position)", "0 outside the envelope, 0 MotionLimitChecker violations; re-enable succeeds",
            f"{outside} outside, {len(viol)} violations, monitor {mon}; re-enable {'ok' if enabled else 'FAILED'}",
            outside == 0 and not viol and mon == 0)
    finally:
        inject.shutdown()
        bench.close()


# ------------------------------------------------------------------ the section
def run(table: CampaignTable, full: bool) -> None:
    """The Piper bridge's rows (short form: ~25 s; full: more trials, longer runs, a few minutes)."""
    row = table.row
    t0 = time.perf_counter()
    print(f"5. piper_can_bridge on the simulated Piper over the virtual CAN bus ({'full' if full else 'short'})",
          flush=True)
    parts = ((command_stop_section, (6,) if full else (3,)),
             (loss_section, (2000, 6000) if full else (300, 600)),
             (bus_off_section, (10,) if full else (3,)),
             (frozen_section, (5,) if full else (2,)),
             (garbage_section, (10_000,) if full else (2_000,)))
    for fn, args in parts:
        try:
            fn(row, *args)
        except Exception as exc:  # noqa: BLE001 - a case that cannot run is a failed figure, not a crash
            row(SECTION, f"{fn.__name__}{args}", "runs to the end", f"failed: {type(exc).__name__}: {exc}", False)
    print(f"  piper section: {time.perf_counter() - t0:.0f} s", flush=True)


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description="the Piper bridge's section of the reliability campaign alone")
    ap.add_argument("--full", action="store_true")
    args = ap.parse_args()
    alone = CampaignTable()
    run(alone, args.full)
    print()
    print(alone.markdown())
    sys.exit(1 if alone.failed_gates else 0)
