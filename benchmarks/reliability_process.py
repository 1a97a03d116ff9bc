"""Process-level fault injection end to end on the MuJoCo sim (issue 9).

The three processes of the sim-in-the-loop demo (mujoco_bridge, actionground_node,
stand_in_policy) run over real DDS, started and driven by ``sim_demo``'s own launcher
and runner (:class:`~actionground_ros.sim_demo.RosRunner`). Each case starts a fresh
episode, waits until the arm is moving, injects one fault, and reports:

* what was detected: the node's status code and counters from ``/diagnostics``
  (published every 50 ms here: ``diagnostics_period:=0.05``, the smallest allowed);
* when, in sim time: the node's ``/diagnostics`` stamps (its clock) against the bridge's
  ``joint_states`` stamps and the policy's tick grid. The status is sampled every 50 ms,
  so a detection is given as the interval between the last sample before it and the first
  one showing it; where the node goes quiet, its last command dates the event exactly;
* what the robot was commanded (the node's ``actionground/joint_command`` as received),
  checked by ``MotionLimitChecker`` at the commands' stamps (the simulator's time each is the
  position for), and the bridge's verdict: its runtime monitor's ``monitor_fault``
  (``~/status``) must stay None and ``rejected.limit_violation`` (``/diagnostics``) 0. The
  verdict gates, with the node's own stream where the verdict row judges it (services, the
  bridge stall, clock glitches, bad stamps: what a driver without a limiter of its own would
  execute); timings and the other figures are reported (four Python processes scheduled on a
  shared 2-core machine).

Cases (short form: 1-5, 8 and 9, about 45 s; ``--full``: all ten, about a minute):

1. stand_in_policy SIGSTOP 0.5 s, SIGCONT    -> action_timeout, halt, hold; resume
2. actionground_node SIGSTOP 0.3 s, SIGCONT  -> the sim arm holds; the stream resumes
3. parameter changes and services mid-motion (mode, a refused safety figure, set_shadow
   on/off, set_hold on/off, ~/reset)
4. QoS mismatch: a best-effort publisher on the reliable action topic
5. stand_in_policy SIGKILL                   -> action_timeout within 0.1 s + 1 period
6. mujoco_bridge SIGSTOP 0.3 s, SIGCONT      (the sim clock stops with it)
7. a frozen driver: mujoco_bridge SIGSTOP while /clock keeps running and its last
   joint_states sample is re-published (same stamp); SIGCONT: the clock jumps back;
   ~/reset recovers
8. /clock glitches: one sample 1 s ahead, one 0.5 s behind (each undone by the bridge's next)
9. joint_states stamped wrong (1 s ahead, 0.5 s behind) among the good ones
10. actionground_node SIGKILL                -> the bridge holds the last command (no watchdog)

    python benchmarks/reliability_process.py [--full]     # this section alone
    python benchmarks/reliability_process.py --case services --dump /tmp/rec   # one case, its recording
    scripts/reliability [--full]                           # the whole campaign (registered there)
"""

from __future__ import annotations

import json
import os
import signal
import sys
import tempfile
import threading
import time
import traceback
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from campaign import CampaignTable

SECTION = "process"
DIAG_PERIOD = 0.05  # the node's diagnostics_period here (its minimum): the status sampling
#: A restarted stream's first command against the arm as the runner last saw it [rad]: another
#: process's sample of an arm at rest, maybe still settling (the node's own check is 1e-6).
START_TOLERANCE = 0.01


def _print_row(section, what, figure, measured, met, gating=True) -> None:
    print(f"  [{'ok' if met else 'NOT MET'}] {what}: {measured}{'' if gating else ' (reported)'} "
          f"(figure: {figure})", flush=True)


def _ms(x: Optional[float]) -> str:
    return "never" if x is None or not np.isfinite(x) else f"{x * 1e3:.0f} ms"


class _Probe:
    """What the runner node sees (callbacks on the runner's executor thread; lists appended
    there, read as copies by the main thread).

    Sim time is the bridge's: ``sim_now`` is the newest joint_states stamp the runner has
    taken. The node's /diagnostics samples are selected by their stamps (the node's clock,
    the same sim time), so a runner that falls behind (a loaded machine) reads them late but
    not wrongly; the cases whose clock jumps select them in the order received instead.
    """

    def __init__(self, runner):
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState

        from actionground_ros.robot_defaults import robot_defaults

        self.arm = list(runner.robot.arm_joint_names)
        self.gripper = (list(runner.robot.gripper_joint_names) or [None])[0]
        self.node_diag: list = []  # (wall, stamp [s], values) of actionground_node
        self.bridge_diag: list = []  # (wall, values) of mujoco_bridge
        self.cmds: list = []  # (wall, stamp [s], arm q) of actionground/joint_command
        self.grip: list = []  # (wall, stamp [s], gripper joint position or None) of the same commands
        self.js: list = []  # (wall, stamp [s], arm q) of the bridge's joint_states
        self.actions: list = []  # (wall, sim time at receipt [s]) of policy/action
        self.last_js_msg = None
        self.js_topic = robot_defaults(runner.robot_name).joint_states_topic
        # joint_states (the robot rate) and the actions reach the runner's own subscriptions:
        # taken from there (made in runner.start(), after this) rather than by a second one each.
        on_js, on_raw = runner._on_js, runner._on_raw
        runner._on_js = lambda msg: (on_js(msg), self._on_js(msg))
        runner._on_raw = lambda msg: (on_raw(msg), self._on_action(msg))
        deep = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        n = runner.node
        n.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, deep)
        n.create_subscription(JointState, "actionground/joint_command", self._on_cmd, deep)

    # ------------------------------------------------------------------ callbacks
    def _on_diag(self, msg) -> None:
        from msg_adapters import stamp_to_sec, status_values

        w = time.monotonic()
        for st in msg.status:
            if st.name.startswith("actionground_node"):
                self.node_diag.append((w, stamp_to_sec(msg.header.stamp), status_values(st)))
            elif st.name.startswith("mujoco_bridge"):
                self.bridge_diag.append((w, status_values(st)))

    def _on_cmd(self, msg) -> None:
        from msg_adapters import AdapterError, joint_state_sample

        try:
            s = joint_state_sample(msg, self.arm)
        except AdapterError:
            return
        w = time.monotonic()
        self.cmds.append((w, float(s.stamp), np.array(s.position[: len(self.arm)])))
        g = dict(zip(msg.name, msg.position)).get(self.gripper)
        self.grip.append((w, float(s.stamp), None if g is None else float(g)))

    def _on_js(self, msg) -> None:
        from msg_adapters import AdapterError, joint_state_sample

        try:
            s = joint_state_sample(msg, self.arm)
        except AdapterError:
            return
        self.last_js_msg = msg
        self.js.append((time.monotonic(), float(s.stamp), np.array(s.position[: len(self.arm)])))

    def _on_action(self, msg) -> None:
        self.actions.append((time.monotonic(), self.sim_now()))

    # ------------------------------------------------------------------ sim time
    def sim_now(self) -> float:
        js = self.js
        return js[-1][1] if js else float("nan")

    def js_at(self, stamp: float) -> Optional[np.ndarray]:
        """The arm's measured position at sim time ``stamp`` (the newest sample not after it)."""
        best = None
        for _, s, q in list(self.js):
            if s <= stamp + 1e-9:
                best = q
        return best

    def cmds_between(self, s0: float, s1: float) -> list:
        return [c for c in list(self.cmds) if s0 <= c[1] <= s1]

    def speed(self) -> float:
        """Commanded joint speed now [rad/s] (largest joint), from the last two commands."""
        c = list(self.cmds[-2:])
        if len(c) < 2 or c[1][1] <= c[0][1]:
            return 0.0
        return float(np.max(np.abs(c[1][2] - c[0][2])) / (c[1][1] - c[0][1]))

    # ------------------------------------------------------------------ the node's status, by stamp
    def values_at(self, stamp: float, timeout: float = 2.0) -> dict:
        """The node's first /diagnostics values stamped at or after sim time ``stamp``."""
        deadline = time.monotonic() + timeout
        while True:
            d = [v for _, s, v in list(self.node_diag) if s >= stamp - 1e-9]
            if d or time.monotonic() > deadline:
                return d[0] if d else (self.node_diag[-1][2] if self.node_diag else {})
            time.sleep(0.01)

    def values_now(self) -> dict:
        return self.values_at(self.sim_now())

    def codes(self, s0: float, s1: float = float("inf")) -> list[str]:
        """Status codes stamped in [s0, s1], in order, repeats merged."""
        out: list[str] = []
        for _, s, v in list(self.node_diag):
            if s0 - 1e-9 <= s <= s1 and (not out or out[-1] != v.get("status")):
                out.append(str(v.get("status")))
        return out

    def detection(self, s0: float, pred: Callable[[dict], bool], s1: float = float("inf")):
        """(lo, hi): the stamp of the first sample in [s0, s1] satisfying ``pred`` (hi) and of the
        last one before it that does not (lo, at least s0); None where there is none."""
        lo = s0
        for _, s, v in sorted((d for d in list(self.node_diag) if s0 - 1e-9 <= d[1] <= s1), key=lambda d: d[1]):
            if pred(v):
                return lo, s
            lo = s
        return lo, None

    # ------------------------------------------------------------------ ... and in the order received
    def values_wall(self, after: float, timeout: float = 2.0) -> dict:
        deadline = time.monotonic() + timeout
        while True:
            d = [v for w, _, v in list(self.node_diag) if w > after]
            if d or time.monotonic() > deadline:
                return d[-1] if d else (self.node_diag[-1][2] if self.node_diag else {})
            time.sleep(0.01)

    def codes_wall(self, w0: float, w1: float = float("inf")) -> list[str]:
        out: list[str] = []
        for w, _, v in list(self.node_diag):
            if w0 < w <= w1 and (not out or out[-1] != v.get("status")):
                out.append(str(v.get("status")))
        return out

    def detection_wall(self, w0: float, pred: Callable[[dict], bool]):
        """As :meth:`detection` over the samples received after wall time ``w0``, in that order."""
        lo = None
        for w, s, v in list(self.node_diag):
            if w <= w0:
                continue
            if pred(v):
                return lo, s
            lo = s
        return lo, None

    def bridge_values(self, timeout: float = 1.6) -> dict:
        """The bridge's /diagnostics values from a message sent after this call (every 1 s)."""
        asked = time.monotonic()
        deadline = asked + timeout
        while time.monotonic() < deadline:
            fresh = [d for d in list(self.bridge_diag) if d[0] > asked]
            if fresh:
                return fresh[-1][1]
            time.sleep(0.02)
        return self.bridge_diag[-1][1] if self.bridge_diag else {}


class ProcessFaults:
    """The campaign: the processes, the probe, and one method per case."""

    def __init__(self, full: bool, row=None, robot: str = "piper"):
        from actionground_ros.core.params import load_params
        from actionground_ros.paths import config_path

        self.full = full
        self.row = row or _print_row
        self.robot_name = robot
        self.params_file = str(config_path(f"{robot}.yaml"))
        p = load_params(self.params_file)
        self.action_timeout = float(p.get("action_timeout", 0.1))
        self.hold_window = float(p.get("joint_state_period", 0.005)) * int(p.get("joint_state_hold_periods", 3))
        self.fault_timeout = float(p.get("joint_state_fault_timeout", 0.05))
        from actionground_ros.core import WatchdogConfig

        #: The node's stall threshold: a shorter lateness of its tick is caught up (the stream
        #: advances by the periods that passed), a longer one re-seats it from rest.
        self.max_command_gap = float(p.get("max_command_gap", WatchdogConfig.max_command_gap))
        self.out = Path(tempfile.mkdtemp(prefix="ag_process_faults_"))
        self.runner = None
        self.probe: Optional[_Probe] = None
        self._episode = 0
        self._bridge_rejected: dict = {}
        self._pubs: dict = {}
        self.ep_wall = 0.0
        self.ep_start = 0.0
        self.events: list = []  # (wall, sim, what): see mark()
        self.dump: Optional[Path] = None  # --dump: a directory for each check_stream's recording

    # ------------------------------------------------------------------ setup
    def start(self) -> None:
        from actionground_ros.core import ActionGroundCorrector
        from actionground_ros.sim.policies import FailureModes
        from actionground_ros.sim_demo import RosRunner

        self.runner = RosRunner(self.robot_name, self.params_file, self.out, FailureModes.parse("none"), record=False,
                                extra_args={"actionground_node": ["-p", f"diagnostics_period:={DIAG_PERIOD}"]})
        self.probe = _Probe(self.runner)
        self.runner.start()
        self.period = 1.0 / self.runner.robot.control_rate_hz
        self.envelope = ActionGroundCorrector(self.runner.robot, self.runner.config).envelope
        # The injection publishers (clock glitches, bad stamps, the frozen driver), matched before
        # any case: discovering a new endpoint takes up to a second on a loaded machine, and a
        # publisher made in a case would inject late.
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState

        clock, js = self.publisher(Clock, "/clock"), self.publisher(JointState, self.probe.js_topic)
        # /clock: the node and the policy; joint_states: those two and the runner's own
        self.wait_for(lambda: clock.get_subscription_count() >= 2 and js.get_subscription_count() >= 3, 10.0)

    def close(self) -> None:
        if self.runner is not None:
            self.runner.close()

    # ------------------------------------------------------------------ helpers
    def call(self, srv_type, name, request=None, timeout=10.0):
        w0, s0 = time.monotonic(), self.probe.sim_now() if self.probe else float("nan")
        res = self.runner._call(srv_type, name, request, timeout=timeout)
        self.mark(f"{name} {getattr(request, 'data', '') if request is not None else ''}".strip(), w0, s0)
        return res

    def mark(self, what: str, wall: Optional[float] = None, sim: Optional[float] = None) -> None:
        """An event of the case (a call made, a glitch injected) with the wall and sim time it
        was sent at: ``--dump`` writes them beside the commands."""
        self.events.append((time.monotonic() if wall is None else wall,
                            self.probe.sim_now() if sim is None else sim, what))

    def trigger(self, name: str):
        from std_srvs.srv import Trigger

        return self.call(Trigger, name)

    def set_bool(self, name: str, on: bool):
        from std_srvs.srv import SetBool

        req = SetBool.Request()
        req.data = bool(on)
        return self.call(SetBool, name, req)

    def try_params(self, node: str, **values) -> list[tuple[bool, str]]:
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        req = SetParameters.Request()
        req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        self.mark(f"{node} parameters {values}")
        res = self.call(SetParameters, f"{node}/set_parameters", req)
        return [(r.successful, r.reason) for r in res.results]

    def wait_sim(self, dt: float, timeout: Optional[float] = None) -> float:
        """Sleep until ``dt`` [s] of sim time has passed (the bridge's stamps); returns sim now."""
        p = self.probe
        t0 = p.sim_now()
        deadline = time.monotonic() + (timeout if timeout is not None else 3.0 * dt + 2.0)
        while p.sim_now() < t0 + dt and time.monotonic() < deadline:
            self.runner._check()
            time.sleep(0.005)
        return p.sim_now()

    def wait_for(self, pred: Callable[[], bool], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if pred():
                return True
            time.sleep(0.005)
        return False

    def wait_quiet(self, s0: float, quiet: float = 0.2, timeout: float = 2.0) -> Optional[float]:
        """Until no command stamped after ``s0`` has come for ``quiet`` s of sim time (at most
        ``timeout`` s of it); returns the last command's stamp, or None if they kept coming."""
        p = self.probe
        t_end = p.sim_now() + timeout
        while p.sim_now() < t_end:
            c = p.cmds_between(s0, float("inf"))
            last = c[-1][1] if c else s0
            if p.sim_now() - last >= quiet:
                return last
            self.wait_sim(0.02)
        return None

    def fresh_episode(self) -> None:
        """A new episode (layout, seed and the nodes reset by the runner), the arm moving."""
        from actionground_ros.sim.harness import EpisodeSpec
        from actionground_ros.sim.policies import FailureModes

        self._episode += 1
        spec = EpisodeSpec("actionground_el", layout=(0, 4, 2)[self._episode % 3], seed=self._episode,
                           failures=FailureModes.parse("none"), max_steps=400)
        self.ep_wall = time.monotonic()
        self.runner.start_episode(spec, record=False)
        st = json.loads(self.trigger("mujoco_bridge/status").message)
        self.ep_start = float(st["time"]) - float(st["episode_time"])  # sim time of the bridge's ~/reset
        self.wait_sim(0.6)
        if not self.wait_for(lambda: self.probe.speed() > 0.05, 3.0):
            print(f"    (episode {self._episode}: arm not moving after 3 s, injecting anyway)", flush=True)

    def publisher(self, msg_type, topic: str):
        """An injection publisher of the runner node, made once and kept: destroying a publisher
        while the runner's executor spins in another thread races with its wait set (rclpy:
        InvalidHandle, the executor stops)."""
        key = (msg_type, topic)
        if key not in self._pubs:
            self._pubs[key] = self.runner.node.create_publisher(msg_type, topic, 10)
        return self._pubs[key]

    def wait_restarted(self, name: str, services=(), timeout: float = 60.0) -> None:
        """Until the restarted process answers its services (``(type, name)``, harmless ones).
        The graph still lists the killed process's endpoints, and a request sent before the new
        server is matched is never answered: short attempts, repeated."""
        from rcl_interfaces.srv import ListParameters

        deadline = time.monotonic() + timeout
        for srv_type, srv in ((ListParameters, f"{name}/list_parameters"), *services):
            while True:
                try:
                    self.call(srv_type, srv, timeout=1.0)
                    break
                except RuntimeError:
                    if time.monotonic() > deadline:
                        raise

    def signal(self, name: str, sig) -> None:
        self.runner.procs.popen(name).send_signal(sig)

    @staticmethod
    def counter(v: dict, key: str) -> int:
        x = v.get(key, 0)
        return int(x) if isinstance(x, float) else 0

    def deltas(self, before: dict, after: dict, prefixes=("joint_states_rejected.", "rejected."),
               keys=("executor_stalls", "action_timeouts")) -> dict:
        return {k: self.counter(after, k) - self.counter(before, k) for k in after
                if (k.startswith(prefixes) or k in keys) and self.counter(after, k) != self.counter(before, k)}

    # ------------------------------------------------------------------ figures
    def verdict(self, case: str, stream: Optional[tuple[str, bool]] = None) -> None:
        """The gating row: the bridge's monitor verdict (and what else it rejected in this case),
        and with ``stream`` (:meth:`check_stream`'s) the node's own stream at its stamps: what a
        driver without a limiter of its own (piper_ros, ros2_control's forward controllers)
        would execute."""
        st = json.loads(self.trigger("mujoco_bridge/status").message)
        bv = self.probe.bridge_values()
        lv = int(bv.get("rejected.limit_violation", 0) or 0)
        now = {k[9:]: int(v) for k, v in bv.items() if k.startswith("rejected.") and isinstance(v, float)}
        delta = {k: v - self._bridge_rejected.get(k, 0) for k, v in now.items() if v != self._bridge_rejected.get(k, 0)}
        self._bridge_rejected = now
        fault = st.get("monitor_fault")
        text = f"monitor_fault {fault}, rejected.limit_violation {lv}"
        if delta:
            text += "; the bridge also rejected " + ", ".join(f"{k} +{v}" for k, v in sorted(delta.items()))
            if "gripper_beyond_range" in delta and self.probe.gripper is not None:
                lo, hi = sorted(self.runner.robot.gripper_range)
                bad = [g for w, _, g in list(self.probe.grip) if w > self.ep_wall and g is not None
                       and not lo - 1e-9 <= g <= hi + 1e-9]
                if bad:
                    text += (f" ({len(bad)} node command(s) carried {self.probe.gripper} = {bad[0]!r} m, outside "
                             f"its range [{lo:g}, {hi:g}])")
        figure = "monitor_fault None, rejected.limit_violation 0"
        met = fault is None and lv == 0
        if stream is not None:
            text += f"; node's stream: {stream[0]}"
            figure += "; node's stream at its stamps: 0 violations"
            met = met and stream[1]
        self.row(SECTION, f"{case}: bridge monitor", figure, text, met)

    def check_stream(self) -> tuple[str, bool]:
        """MotionLimitChecker over the node's commands of this episode (from its activation at
        rest), at their stamps, as the node means them: a stamp gap up to its
        ``max_command_gap`` is lateness it caught up (the stream advanced by the periods that
        passed: judged over the gap), a longer one the driver holding the last command (the
        stream goes on from rest there), and one over the bridge's 0.1 s monitor gap starts a
        new stream, or goes on from where the driver held it. (The checker's default, a hold after
        1.5 periods, took every late tick the node caught up for a hold and its next step for an
        acceleration from rest: 132 of 235 commands on a loaded machine.) Returns (text, no
        violation)."""
        from actionground_ros.core import MotionLimitChecker

        cmds = [c for c in list(self.probe.cmds) if c[0] > self.ep_wall and c[1] >= self.ep_start]
        if not cmds:
            return "no commands", True
        checker = MotionLimitChecker(self.envelope, self.period, hold_gap=self.max_command_gap,
                                     gap_periods=0.1 / self.period)
        # Judged at the stamps as sent: the node stamps each command with the simulator's time it
        # is the position for, also while its /clock is glitched (a command stamped out of order
        # is a violation, "stamp not after the previous command's").
        stamps = [c[1] for c in cmds]
        gaps = np.diff(stamps)
        checker.check_stream([c[2] for c in cmds], stamps=stamps)
        if self.dump is not None:
            self._dump(cmds, stamps, checker)
        text = (f"{checker.checked} commands, longest "
                f"stamp gap {_ms(float(np.max(gaps)) if gaps.size else 0.0)}, {checker.streams} stream(s), "
                "MotionLimitChecker: ")
        if checker.ok:
            return text + "0 violations", True
        return text + f"{len(checker.violations)} violation(s), first: {checker.violations[0]}", False

    def _dump(self, cmds: list, stamps: list, checker) -> None:
        """``--dump``: this episode's recording as JSON (commands as received with their stamps,
        the joint states, the node's status samples, the case's events, the violations)."""
        p = self.probe
        w0 = self.ep_wall
        rec = {"period": self.period, "joints": list(p.arm), "violations": checker.violations,
               "cmds": [[c[0] - w0, c[1], s, c[2].tolist()] for c, s in zip(cmds, stamps)],
               "js": [[j[0] - w0, j[1], j[2].tolist()] for j in list(p.js) if j[0] > w0],
               "diag": [[d[0] - w0, d[1], {k: d[2].get(k) for k in ("status", "clock_steps", "stall_restarts",
                                                                    "catch_up_steps", "executor_stalls")}]
                        for d in list(p.node_diag) if d[0] > w0],
               "events": [[e[0] - w0, e[1], e[2]] for e in self.events if e[0] > w0]}
        self.dump.mkdir(parents=True, exist_ok=True)
        path = self.dump / f"episode{self._episode}.json"
        path.write_text(json.dumps(rec))
        print(f"    (recording of episode {self._episode} in {path})", flush=True)

    def action_time(self, acts: list) -> float:
        """Sim time the last of ``acts`` was published: the policy acts on a sim-time timer (one
        tick per policy period), so its actions lie on a grid whose phase is the most common one
        of their receipt times; the last is placed on its nearest grid point (the runner's own
        receipt time jitters with its executor)."""
        if not acts:
            return float("nan")
        P = self.runner.policy_period
        s = np.array([a[1] for a in acts])
        n = int(round(P / self.period))
        phase = int(np.bincount(np.round(np.mod(s, P) / self.period).astype(int) % n).argmax()) * self.period
        return float(phase + round((s[-1] - phase) / P) * P)

    def rest_after(self, s0: float, s1: float) -> Optional[float]:
        """Stamp of the first command in [s0, s1] from which the commands stay constant (at rest)."""
        c = self.probe.cmds_between(s0, s1)
        if len(c) < 2:
            return None
        k = len(c) - 1
        while k > 0 and np.max(np.abs(c[k][2] - c[k - 1][2])) < 1e-9:
            k -= 1
        return c[k][1] if k < len(c) - 1 else None

    def first_command_after(self, wall: float) -> tuple[Optional[tuple], float]:
        """The first command received after ``wall`` and its distance from the arm [rad] (the
        newest joint state received before it)."""
        p = self.probe
        first = next((c for c in list(p.cmds) if c[0] > wall), None)
        if first is None:
            return None, float("nan")
        js = [j for j in list(p.js) if j[0] <= first[0]]
        return first, (float(np.max(np.abs(first[2] - js[-1][2]))) if js else float("nan"))

    # ------------------------------------------------------------------ cases
    def policy_stop(self, kill: bool) -> None:
        """stand_in_policy SIGKILL (or SIGSTOP 0.5 s, SIGCONT): action_timeout, smooth halt, hold."""
        name = "stand_in_policy SIGKILL" if kill else "stand_in_policy SIGSTOP 0.5 s"
        p = self.probe
        self.fresh_episode()
        before = p.values_now()
        speed = p.speed()
        if kill:
            code = self.runner.procs.kill("stand_in_policy")
        else:
            self.signal("stand_in_policy", signal.SIGSTOP)
        self.wait_sim(0.5)
        w_cont = time.monotonic()
        s_cont = p.sim_now()
        if not kill:
            self.signal("stand_in_policy", signal.SIGCONT)
        acts = [a for a in list(p.actions) if self.ep_wall < a[0] <= w_cont]
        s_last = self.action_time(acts)  # (a stopped or killed policy sends nothing more)
        t0 = self.counter(before, "action_timeouts")
        lo, hi = p.detection(s_last, lambda v: v.get("status") == "action_timeout"
                             or self.counter(v, "action_timeouts") > t0, s_cont)
        figure = self.action_timeout + self.period
        lo_d = None if lo is None else lo - s_last
        hi_d = None if hi is None else hi - s_last
        # what was commanded: braking at the limits from the speed at the halt, then a hold (the
        # commands keep coming, all equal)
        near = p.cmds_between(s_last + figure - 2 * self.period, s_cont)[:2]
        v_halt = np.abs(near[1][2] - near[0][2]) / self.period if len(near) == 2 else np.zeros(len(p.arm))
        brake = float(np.max(v_halt / np.asarray(self.envelope.acceleration, dtype=float)))
        rest = self.rest_after(s_last, s_cont)
        held = p.cmds_between(rest, s_cont) if rest is not None else []
        # The streamer brakes per tick: on a loaded machine ticks come late (sim time) and the
        # stop takes longer in sim time, not in ticks.
        ticks = len(p.cmds_between(s_last + figure, rest)) if rest is not None else None
        spread = max((float(np.max(np.abs(c[2] - held[0][2]))) for c in held), default=float("nan"))
        q_end = p.js_at(s_cont)
        drift = float(np.max(np.abs(q_end - held[-1][2]))) if held and q_end is not None else float("nan")
        after = p.values_at(s_cont)
        if kill:
            from std_srvs.srv import Trigger

            self.runner.procs.restart("stand_in_policy")
            w_r = time.monotonic()
            self.wait_restarted("stand_in_policy", [(Trigger, "stand_in_policy/stop"), (Trigger, "stand_in_policy/reset")])
            resumed = f"; policy restarted (answering in {time.monotonic() - w_r:.1f} s wall; exit code {code})"
        else:
            self.wait_sim(0.5)
            _, ok_hi = p.detection(s_cont, lambda v: v.get("status") == "ok")
            n_burst = len([a for a in list(p.actions) if a[0] > w_cont and a[1] <= s_cont + 0.05])
            resumed = (f"; after SIGCONT: status ok again {_ms(None if ok_hi is None else ok_hi - s_cont)} (sim) "
                       f"after it, {n_burst} action(s) in its first 50 ms")
        # Consistent with the figure when the last sample without the timeout is no later than it;
        # +1 T_ctrl: the node takes the action, and stamps its diagnostics, on the 5 ms /clock grid.
        met = hi_d is not None and lo_d is not None and lo_d <= figure + self.period + 1e-6
        self.row(SECTION, f"{name}: detection",
                 f"action_timeout within {self.action_timeout * 1e3:g} ms + 1 T_ctrl ({figure * 1e3:g} ms) of the "
                 "last action",
                 f"status action_timeout, action_timeouts {t0} -> {self.counter(after, 'action_timeouts')}; "
                 f"detected between {_ms(lo_d)} and {_ms(hi_d)} after the last action (sim: its policy tick; status "
                 f"sampled every {DIAG_PERIOD * 1e3:g} ms){resumed}", met, gating=False)
        rest_d = None if rest is None else rest - s_last
        self.row(SECTION, f"{name}: commanded",
                 "smooth halt to rest (braking at the limits), then hold, no drift",
                 f"arm at {speed:.2f} rad/s at injection, {float(np.max(v_halt)):.2f} at the halt; commands at rest "
                 f"{_ms(rest_d)} after the last action, {ticks} ticks after the figure (braking from that speed at "
                 f"the acceleration limits takes >= {brake * 1e3:.0f} ms, {int(np.ceil(brake / self.period))} ticks), "
                 f"then {len(held)} hold commands, spread {spread:.1e} rad, the arm within {drift:.1e} rad of them; "
                 f"{self.check_stream()[0]}",
                 bool(np.isfinite(spread) and spread < 1e-9 and ticks is not None
                      and ticks <= np.ceil(brake / self.period) + 3), gating=False)
        self.verdict(name)

    def node_stall(self, seconds: float = 0.3) -> None:
        """actionground_node SIGSTOP / SIGCONT: the sim arm holds the last command; the stream resumes."""
        name = f"actionground_node SIGSTOP {seconds:g} s"
        p = self.probe
        self.fresh_episode()
        before = p.values_now()
        speed = p.speed()
        w_stop = time.monotonic()
        self.signal("actionground_node", signal.SIGSTOP)
        self.wait_sim(seconds)
        self.signal("actionground_node", signal.SIGCONT)
        w_cont = time.monotonic()
        s_cont = p.sim_now()
        self.wait_sim(0.5)
        # The gap: the largest stamp gap between the commands received around the stall (the
        # first command after SIGCONT may still carry the node's old clock).
        win = [c for c in list(p.cmds) if w_stop - 0.1 < c[0] < w_cont + 0.3]
        text = f"arm at {speed:.2f} rad/s when stopped"
        met = False
        if len(win) >= 4:
            i = int(np.argmax([b[1] - a[1] for a, b in zip(win, win[1:])])) + 1
            last, first = win[i - 1], win[i]
            gap = first[1] - last[1]
            js = [j for j in list(p.js) if j[0] <= first[0]]  # the arm when the stream resumed
            q_arm = js[-1][2] if js else None
            hold_err = float(np.max(np.abs(q_arm - last[2]))) if q_arm is not None else float("nan")
            start_err = float(np.max(np.abs(first[2] - q_arm))) if q_arm is not None else float("nan")
            # The steps the stream resumes with, from the held (resting) arm, against what a stream
            # from rest may take (|d2q| <= a dt^2 each period).
            a_dt2 = np.asarray(self.envelope.acceleration, dtype=float) * self.period ** 2
            steps = [first[2] - last[2]] + [win[k][2] - win[k - 1][2] for k in range(i + 1, min(i + 3, len(win)))]
            d2 = [steps[0]] + [steps[k] - steps[k - 1] for k in range(1, len(steps))]
            ratio = max(float(np.max(np.abs(d) / a_dt2)) for d in d2)
            j = int(np.argmax(np.abs(steps[0]) / a_dt2))
            v_before = float(np.max(np.abs(win[i - 1][2] - win[i - 2][2]))) / self.period
            text = (f"{text}; command gap {gap * 1e3:.0f} ms sim (the bridge held the last command: arm within "
                    f"{hold_err:.4f} rad of it); the stream resumes {start_err:.4f} rad from the arm (monitor start "
                    f"tolerance 0.05) at its old velocity: first step {abs(float(steps[0][j])):.4f} rad on "
                    f"{self.envelope.joint_names[j]} (before the stall {v_before:.2f} rad/s), {ratio:.0f}x the "
                    f"a dt^2 a stream from rest may step")
            met = ratio <= 1.0 + 1e-6
        after = p.values_at(s_cont + 0.3)
        stalls = self.counter(after, "executor_stalls") - self.counter(before, "executor_stalls")
        sup = self.counter(after, "actions_superseded") - self.counter(before, "actions_superseded")
        codes = p.codes(s_cont)
        self.row(SECTION, f"{name}: detection", "the node counts its stall; status recovers to ok",
                 f"executor_stalls +{stalls}, actions_superseded +{sup} (queued actions drained), status after "
                 f"SIGCONT: {' -> '.join(codes) or '?'}", stalls >= 1 and "ok" in codes, gating=False)
        self.row(SECTION, f"{name}: commanded",
                 "the arm holds; after a gap > the driver's hold timeout (0.1 s) the stream restarts from rest",
                 f"{text}; {self.check_stream()[0]}", met, gating=False)
        self.verdict(name)

    def services(self) -> None:
        """Parameter changes and the node's services mid-motion, from the runner."""
        p = self.probe
        self.fresh_episode()
        results = []
        # A live corrector parameter, then a safety figure (refused while active).
        r1 = self.try_params("actionground_node", mode="baseline")
        self.wait_sim(0.3)
        r2 = self.try_params("actionground_node", mode="actionground_el")
        r3 = self.try_params("actionground_node", action_timeout=0.2)
        v = p.values_now()
        results.append(f"mode -> baseline {'accepted' if r1[0][0] else 'REFUSED ' + r1[0][1]}, back "
                       f"{'accepted' if r2[0][0] else 'REFUSED'}; action_timeout while active "
                       f"{'REFUSED (' + r3[0][1][:60] + '...)' if not r3[0][0] else 'ACCEPTED'}; status {v.get('status')}")
        params_ok = r1[0][0] and r2[0][0] and not r3[0][0]
        self.wait_for(lambda: p.speed() > 0.05, 2.0)

        # shadow on: brake to rest, then no commands; off: restart from the measured position
        before = p.values_now()
        speed = p.speed()
        w0, s0 = time.monotonic(), p.sim_now()
        ok_on = self.set_bool("actionground_node/set_shadow", True).success
        rtt, s_ans = time.monotonic() - w0, p.sim_now()
        last = self.wait_quiet(s0)
        mid = p.values_now()
        codes_on = p.codes(s0)
        w_off = time.monotonic()
        ok_off = self.set_bool("actionground_node/set_shadow", False).success
        self.wait_sim(0.3)
        _, start_err = self.first_command_after(w_off)
        shadow_rej = self.counter(mid, "rejected.shadow") - self.counter(before, "rejected.shadow")
        results.append(f"set_shadow on ({'ok' if ok_on else 'REFUSED'}, answered in {rtt * 1e3:.0f} ms wall) at "
                       f"{speed:.2f} rad/s: commands stop {_ms(None if last is None else last - s_ans)} after the "
                       f"answer (sim), status {' -> '.join(codes_on)}, rejected.shadow +{shadow_rej}; off "
                       f"({'ok' if ok_off else 'REFUSED'}): the first command {start_err:.1e} rad from the arm")
        shadow_ok = ok_on and ok_off and last is not None and start_err < START_TOLERANCE and shadow_rej > 0
        self.wait_for(lambda: p.speed() > 0.05, 2.0)

        # hold on: brake to rest and hold (commands keep coming); off: resume
        before = p.values_now()
        speed = p.speed()
        w0, s0 = time.monotonic(), p.sim_now()
        ok_on = self.set_bool("actionground_node/set_hold", True).success
        rtt, s_ans = time.monotonic() - w0, p.sim_now()
        self.wait_sim(0.5)
        rest = self.rest_after(s0, p.sim_now())
        mid = p.values_now()
        codes_on = p.codes(s0)
        s1 = p.sim_now()
        ok_off = self.set_bool("actionground_node/set_hold", False).success
        self.wait_sim(0.3)
        codes_off = p.codes(s1)
        hold_rej = self.counter(mid, "rejected.hold") - self.counter(before, "rejected.hold")
        results.append(f"set_hold on ({'ok' if ok_on else 'REFUSED'}, answered in {rtt * 1e3:.0f} ms) at "
                       f"{speed:.2f} rad/s: at rest {_ms(None if rest is None else rest - s_ans)} after the answer, "
                       f"status {' -> '.join(codes_on)}, rejected.hold +{hold_rej}; off "
                       f"({'ok' if ok_off else 'REFUSED'}): {' -> '.join(codes_off)}")
        hold_ok = ok_on and ok_off and rest is not None and hold_rej > 0 and "hold" in codes_on
        self.wait_for(lambda: p.speed() > 0.05, 2.0)

        # ~/reset mid-motion: brake to rest, memory cleared; the next action moves it again
        speed = p.speed()
        s0 = p.sim_now()
        r = self.trigger("actionground_node/reset")
        self.wait_sim(0.4)
        results.append(f"~/reset at {speed:.2f} rad/s: {'ok' if r.success else 'REFUSED'} ({r.message}); "
                       f"status {' -> '.join(p.codes(s0))}")
        self.row(SECTION, "parameters and services mid-motion", "accepted / refused as documented; brake to rest; "
                 "shadow quiet; restarts from the measured position", "; ".join(results),
                 params_ok and shadow_ok and hold_ok and r.success, gating=False)
        self.verdict("parameters and services mid-motion", self.check_stream())

    def qos_mismatch(self) -> None:
        """A best-effort publisher on the reliable action topic: the node gets nothing."""
        from rclpy.event_handler import PublisherEventCallbacks
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from std_msgs.msg import Float64MultiArray

        from msg_adapters import array_from_action

        p = self.probe
        log = self.out / "logs" / "actionground_node.log"
        log_lines = len(log.read_text().splitlines())
        self.fresh_episode()
        self.trigger("stand_in_policy/stop")
        self.wait_sim(0.2)
        self.trigger("actionground_node/reset")  # no action since: waiting_for_action
        self.wait_sim(0.1)
        before = p.values_now()
        events: list = []
        # kept, never destroyed (see publisher())
        self._pubs["qos"] = pub = self.runner.node.create_publisher(
            Float64MultiArray, "policy/action", QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT),
            event_callbacks=PublisherEventCallbacks(incompatible_qos=lambda ev: events.append(ev.total_count)))
        w0, s0 = time.monotonic(), p.sim_now()
        sent = 0
        while p.sim_now() < s0 + 1.0 and time.monotonic() < w0 + 5.0:
            pub.publish(array_from_action(np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0])))
            sent += 1
            time.sleep(0.05)
        after = p.values_now()
        codes = p.codes(s0)
        got = self.counter(after, "actions_received") - self.counter(before, "actions_received")
        logged = [ln for ln in log.read_text().splitlines()[log_lines:] if "incompatible" in ln.lower()]
        self.row(SECTION, "QoS mismatch (best-effort publisher, reliable action subscription)",
                 "nothing received; status waiting_for_action / action_timeout; incompatible QoS logged (case 60)",
                 f"{sent} actions sent, actions_received +{got}, status {' -> '.join(codes)}; publisher side: "
                 f"{len(events)} incompatible-QoS event(s); actionground_node log: "
                 + (f"{len(logged)} line(s): {logged[0][-100:]}" if logged else "no incompatible-QoS warning"),
                 got == 0 and set(codes) <= {"waiting_for_action", "action_timeout"}, gating=False)
        self.trigger("stand_in_policy/start")
        self.verdict("QoS mismatch")

    def bridge_stall(self, seconds: float = 0.3) -> None:
        """mujoco_bridge SIGSTOP / SIGCONT: the simulator, and with it the sim clock, stops."""
        name = f"mujoco_bridge SIGSTOP {seconds:g} s"
        p = self.probe
        self.fresh_episode()
        before = p.values_now()
        s_stop = p.sim_now()
        w0 = time.monotonic()
        self.signal("mujoco_bridge", signal.SIGSTOP)
        time.sleep(seconds)
        self.signal("mujoco_bridge", signal.SIGCONT)
        w1 = time.monotonic()
        self.wait_sim(0.3)
        js_after = [j for j in list(p.js) if j[0] > w1]
        gap_sim = (js_after[0][1] - s_stop) if js_after else float("nan")
        during = p.codes_wall(w0, w1)
        codes = p.codes(s_stop)
        after = p.values_now()
        s_reset = p.sim_now()
        r = self.trigger("actionground_node/reset")
        self.wait_sim(0.4)
        rej = {k[22:]: v for k, v in self.deltas(before, after, ("joint_states_rejected.",), ()).items()}
        self.row(SECTION, f"{name}: detection",
                 "(sim time stops with the simulator: nothing ages on the node's clock)",
                 f"joint_states gap {seconds * 1e3:.0f} ms wall, {gap_sim * 1e3:.0f} ms sim; node status while "
                 f"stopped {' -> '.join(during) or '-'}, after {' -> '.join(codes) or '-'}; joint_states_rejected "
                 f"{rej or 'none'}; then ~/reset {'ok' if r.success else 'REFUSED'} ({r.message[:50]}), status "
                 f"{' -> '.join(p.codes(s_reset))}", "fault" not in codes and r.success, gating=False)
        self.verdict(name, self.check_stream())

    def frozen_driver(self, seconds: float = 0.3) -> None:
        """The bridge stopped while time goes on (/clock from the runner) and its last joint_states
        sample is re-published with its stamp, as a hung driver would: stale -> hold -> fault; on
        SIGCONT the bridge's clock is behind (a jump back); ~/reset recovers."""
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState

        from msg_adapters import time_from_sec

        name = f"frozen driver {seconds:g} s (bridge stopped, clock running, last sample repeated)"
        p = self.probe
        self.fresh_episode()
        pub_clock = self.publisher(Clock, "/clock")
        pub_js = self.publisher(JointState, p.js_topic)
        before = p.values_now()
        speed = p.speed()
        self.signal("mujoco_bridge", signal.SIGSTOP)
        time.sleep(0.1)  # what was in flight arrives (the node's clock stands still meanwhile)
        frozen = p.last_js_msg
        s_frozen = p.sim_now()
        published: list = []  # the clock values the runner published

        def drive():
            # Real time, in steps of at most 2 periods: a stall of this (Python) process on a loaded
            # machine must not turn into a jump of the injected clock (the node would see a late
            # tick, not a frozen driver); it only keeps the (stopped) bridge stopped a little longer.
            # Self-terminating on the clock it publishes.
            w = time.monotonic()
            t = s_frozen
            while t < s_frozen + seconds:
                t = min(t + 2 * self.period, s_frozen + (time.monotonic() - w) * self.runner.real_time_factor)
                pub_clock.publish(Clock(clock=time_from_sec(t)))
                pub_js.publish(frozen)
                published.append(t)
                time.sleep(self.period)

        th = threading.Thread(target=drive, daemon=True)
        w0 = time.monotonic()
        th.start()
        th.join()
        clock_step = float(np.max(np.diff([s_frozen] + published)))
        self.signal("mujoco_bridge", signal.SIGCONT)
        w1 = time.monotonic()
        self.wait_sim(0.15)
        mid = p.values_wall(time.monotonic())
        # (the clock jumps back here: the samples are taken in the order received)
        stale_lo, stale_hi = p.detection_wall(w0, lambda v: v.get("status") in ("joint_states_stale", "fault"))
        fault_lo, fault_hi = p.detection_wall(w0, lambda v: v.get("status") == "fault")
        codes_after = p.codes_wall(w1)
        w2 = time.monotonic()
        # The commands of the injected time (received in any order before the ~/reset: the runner
        # may read them late on a loaded machine). The node goes quiet at the fault: it came at
        # the tick after its last command.
        cmds_frozen = [c for c in list(p.cmds) if w0 < c[0] < w2 and s_frozen < c[1] <= published[-1] + 1e-9]
        after_fault = [c for c in cmds_frozen if fault_hi is not None and c[1] > fault_hi]
        quiet = max((c[1] for c in cmds_frozen), default=s_frozen) - s_frozen
        r = self.trigger("actionground_node/reset")
        self.wait_sim(0.5)
        _, start_err = self.first_command_after(w2)
        codes_reset = p.codes_wall(w2)
        key = "joint_states_rejected.repeated_stamp"
        rep = self.counter(mid, key) - self.counter(before, key)
        ref = lambda x: None if x is None else x - s_frozen  # noqa: E731
        stall = f" (injected clock steps up to {clock_step * 1e3:.0f} ms)" if clock_step > 1.5 * self.period else ""
        self.row(SECTION, f"{name}: detection",
                 f"hold > {self.hold_window * 1e3:g} ms, fault > {self.fault_timeout * 1e3:g} ms and <= +1 period "
                 "after the last fresh sample (sim)",
                 f"repeated_stamp +{rep}; fault between {_ms(quiet)} and {_ms(quiet + self.period)} (the tick after "
                 f"the last command); status samples: stale/hold between {_ms(ref(stale_lo))} and "
                 f"{_ms(ref(stale_hi))}, fault between {_ms(ref(fault_lo))} and {_ms(ref(fault_hi))}{stall}; after "
                 f"SIGCONT (the clock goes back {(published[-1] - s_frozen) * 1e3:.0f} ms) {' -> '.join(codes_after)}; "
                 f"~/reset {'ok' if r.success else 'REFUSED: ' + r.message[:60]}, then {' -> '.join(codes_reset)}",
                 self.fault_timeout - self.period < quiet <= self.fault_timeout + 1e-6 and fault_hi is not None
                 and r.success and codes_reset[-1:] == ["ok"], gating=False)
        self.row(SECTION, f"{name}: commanded",
                 "brake to rest within the hold, quiet after the fault; restart from the measured position",
                 f"arm at {speed:.2f} rad/s; commands up to {_ms(quiet)} after the last fresh sample, "
                 f"{len(after_fault)} after the fault; after ~/reset the first command is {start_err:.1e} rad from "
                 f"the arm; {self.check_stream()[0]}",
                 len(after_fault) == 0 and start_err < START_TOLERANCE, gating=False)
        self.verdict(name)

    def clock_jump(self, ahead: float = 1.0, behind: float = 0.5) -> None:
        """/clock glitches among the bridge's samples: one ``ahead`` s in the future, and 0.3 s
        later one ``behind`` s in the past (each undone by the bridge's next sample, 5 ms on)."""
        from rosgraph_msgs.msg import Clock

        from msg_adapters import time_from_sec

        name = f"/clock glitches +{ahead:g} s, -{behind:g} s"
        p = self.probe
        self.fresh_episode()
        pub = self.publisher(Clock, "/clock")
        before = p.values_now()
        speed = p.speed()
        w0, s0 = time.monotonic(), p.sim_now()
        pub.publish(Clock(clock=time_from_sec(s0 + ahead)))
        self.mark(f"/clock {s0 + ahead:.3f} (+{ahead:g} s)", w0, s0)
        self.wait_sim(0.3)
        w1, s1 = time.monotonic(), p.sim_now()
        pub.publish(Clock(clock=time_from_sec(s1 - behind)))
        self.mark(f"/clock {s1 - behind:.3f} (-{behind:g} s)", w1, s1)
        self.wait_sim(0.4)
        after = p.values_wall(time.monotonic())
        codes = p.codes_wall(w0)
        fwd = [c for c in list(p.cmds) if w0 < c[0] <= w1 and c[1] > s0 + 0.5 * ahead]
        back = [c for c in list(p.cmds) if c[0] > w1 and c[1] < s1 - 0.5 * behind]
        diff = self.deltas(before, after)
        self.row(SECTION, f"{name}: detection", "no motion from a glitch; stamps judged; the node recovers",
                 f"arm at {speed:.2f} rad/s; status {' -> '.join(codes)}; counters {diff or 'unchanged'}; commands "
                 f"stamped in the glitched time: {len(fwd)} ahead, {len(back)} behind",
                 codes[-1:] == ["ok"] and "fault" not in codes, gating=False)
        self.verdict(name, self.check_stream())

    def bad_stamps(self) -> None:
        """joint_states samples stamped 1 s ahead and 0.5 s behind, among the bridge's good ones."""
        from sensor_msgs.msg import JointState

        from msg_adapters import time_from_sec

        name = "joint_states stamped wrong (+1 s, -0.5 s)"
        p = self.probe
        self.fresh_episode()
        pub = self.publisher(JointState, p.js_topic)
        before = p.values_now()
        s0 = p.sim_now()
        for dt in (1.0, -0.5, 1.0, -0.5):
            msg = p.last_js_msg
            bad = JointState(name=list(msg.name), position=list(msg.position), velocity=list(msg.velocity),
                             effort=list(msg.effort))
            bad.header.frame_id = msg.header.frame_id
            bad.header.stamp = time_from_sec(max(0.0, p.sim_now() + dt))
            pub.publish(bad)
            self.mark(f"joint_states stamped {dt:+g} s")
            self.wait_sim(0.1)
        self.wait_sim(0.3)
        after = p.values_now()
        codes = p.codes(s0)
        diff = {k[22:]: v for k, v in self.deltas(before, after, ("joint_states_rejected.",), ()).items()}
        self.row(SECTION, f"{name}: detection", "rejected and counted (future_stamp, out_of_order); motion goes on",
                 f"joint_states_rejected {diff or 'none'}; status {' -> '.join(codes)}",
                 sum(diff.values()) >= 4 and "fault" not in codes, gating=False)
        self.verdict(name, self.check_stream())

    def node_kill(self) -> None:
        """actionground_node SIGKILL: commands stop; the sim holds the last one (it has no command watchdog)."""
        from lifecycle_msgs.srv import GetAvailableTransitions, GetState

        name = "actionground_node SIGKILL"
        p = self.probe
        self.fresh_episode()
        speed = p.speed()
        code = self.runner.procs.kill("actionground_node")
        s_kill = p.sim_now()
        self.wait_sim(1.0)
        last = list(p.cmds)[-1]
        q_late = p.js_at(p.sim_now())
        settled = float(np.max(np.abs(q_late - last[2])))
        q_kill = p.js_at(s_kill)
        moved = float(np.max(np.abs(q_late - q_kill))) if q_kill is not None else float("nan")
        q_rest = p.js_at(p.sim_now())
        w_r = time.monotonic()
        self.runner.procs.restart("actionground_node")
        self.wait_restarted("actionground_node", [(GetState, "actionground_node/get_state"),
                                                  (GetAvailableTransitions, "actionground_node/get_available_transitions")])
        self.runner._wait_services()
        up = time.monotonic() - w_r
        self.wait_sim(0.3)
        first, start_err = self.first_command_after(w_r)
        # The bridge may match the restarted node's publisher before the runner does: the runner
        # then sees its stream from a later command, the arm already moving (the start is judged
        # by the bridge's monitor alone).
        js = [j for j in list(p.js) if first is not None and j[0] <= first[0]]
        captured = bool(js) and q_rest is not None and float(np.max(np.abs(js[-1][2] - q_rest))) < 1e-4
        start = (f"its first command {start_err:.1e} rad from the arm" if captured else
                 f"its first command seen by the runner {start_err:.1e} rad from the arm, already moving (the runner "
                 "matched the new publisher after the bridge did: the stream's start was judged by the monitor)")
        self.row(SECTION, f"{name}: commanded",
                 "commands stop; the driver holds the last one (the sim has no command watchdog; a JTC holds too, "
                 "case 58); a restarted node starts from the measured position",
                 f"arm at {speed:.2f} rad/s; exit {code}; the last command received is stamped "
                 f"{_ms(s_kill - last[1])} before the kill was seen (sim); 1 s later the arm rests within "
                 f"{settled:.4f} rad of it (moved {moved:.4f} rad after the kill); restarted node active in {up:.1f} s "
                 f"wall, {start}",
                 settled < 0.01 and (start_err < START_TOLERANCE or not captured), gating=False)
        self.verdict(name)

    # ------------------------------------------------------------------ all
    def cases(self) -> list[tuple[str, Callable[[], None]]]:
        short = [("policy SIGSTOP", lambda: self.policy_stop(kill=False)),
                 ("node SIGSTOP", self.node_stall),
                 ("services", self.services),
                 ("QoS mismatch", self.qos_mismatch),
                 ("policy SIGKILL", lambda: self.policy_stop(kill=True)),
                 ("clock glitches", self.clock_jump),
                 ("bad stamps", self.bad_stamps)]
        full = [("bridge SIGSTOP", self.bridge_stall),
                ("frozen driver", self.frozen_driver),
                ("node SIGKILL", self.node_kill)]
        return short + (full if self.full else [])


def run(table: CampaignTable, full: bool) -> None:
    """Section 6 of the campaign (``benchmarks/reliability.py``'s ``SECTIONS``): adds its rows to
    ``table``."""
    process_section(full, row=table.row)


def process_section(full: bool, row=None, only=(), dump: Optional[Path] = None) -> None:
    """Fault injection on the three sim processes over DDS; adds rows through ``row`` (a
    ``CampaignTable.row``; None: printed only). ``only``: run just the cases whose label contains
    one of these (short or full form); ``dump``: write each case's recording there (JSON)."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if not os.environ.get("ROS_DOMAIN_ID"):
        from actionground_ros.processes import free_domain_id

        os.environ["ROS_DOMAIN_ID"] = str(free_domain_id())
    campaign = ProcessFaults(full or bool(only), row)
    campaign.dump = dump
    cases = campaign.cases()
    if only:
        cases = [(label, case) for label, case in cases if any(o in label for o in only)]
        if not cases:
            raise SystemExit(f"no case matches {list(only)}; cases: {[c[0] for c in campaign.cases()]}")
    print(f"6. process-level fault injection on the MuJoCo sim: {len(cases)} cases ({'full' if full else 'short'} "
          f"form), 3 processes over DDS (domain {os.environ['ROS_DOMAIN_ID']}), logs in {campaign.out / 'logs'}",
          flush=True)
    t0 = time.perf_counter()
    label = "start"
    try:
        campaign.start()
        print(f"  processes up in {time.perf_counter() - t0:.0f} s", flush=True)
        for label, case in cases:
            t = time.perf_counter()
            try:
                case()
            except Exception as exc:  # one broken case must not hide the others' rows
                traceback.print_exc()
                campaign.row(SECTION, f"{label}: case ran", "runs to the end", f"{type(exc).__name__}: {exc}", False)
                campaign.runner._check()  # a process died: the rest cannot run
            print(f"    ({label}: {time.perf_counter() - t:.1f} s)", flush=True)
    except Exception as exc:  # the section stops; the campaign's table still prints
        traceback.print_exc()
        campaign.row(SECTION, f"section stopped at {label}", "all cases run", f"{type(exc).__name__}: {exc} "
                     f"(logs: {campaign.out / 'logs'})", False)
    finally:
        campaign.close()
    print(f"  process section: {time.perf_counter() - t0:.0f} s", flush=True)


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description="Section 6 of the reliability campaign alone.")
    ap.add_argument("--full", action="store_true", help="all ten cases (default: the short form's five)")
    ap.add_argument("--case", action="append", default=[], metavar="LABEL",
                    help="only the cases whose label contains this (repeatable; any form), e.g. "
                         "'services', 'clock glitches', 'bad stamps'")
    ap.add_argument("--dump", type=Path, metavar="DIR",
                    help="write each case's recording (commands, joint states, status, events) as JSON")
    args = ap.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if not os.environ.get("ROS_DOMAIN_ID"):
        from actionground_ros.processes import free_domain_id

        os.environ["ROS_DOMAIN_ID"] = str(free_domain_id())
    alone = CampaignTable()
    process_section(args.full, row=alone.row, only=args.case, dump=args.dump)
    bad = alone.failed_gates
    print("NOT MET: " + "; ".join(bad) if bad else "all gating rows met")
    sys.exit(1 if bad else 0)
