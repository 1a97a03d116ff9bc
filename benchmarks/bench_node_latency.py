"""Added latency of actionground_node, from an action's arrival to its refined action's publication.

Not a test: a benchmark. The driver (this process) measures the round trip
``policy/action -> actionground_node -> actionground/refined_action`` and, in
the same run at the same rate, alternating with it in blocks (``--blocks``) so
that drifting machine load hits both alike, the round trip through a trivial
relay process (subscribes ``std_msgs/Float64MultiArray``, republishes it, same
QoS as the node). The transport, serialisation and driver overhead are in both,
so ``node p50 - relay p50`` is the latency the node adds and
``node p50 / relay p50`` its ratio to the floor. Bar: ratio <= 1.2 and no
dropped message at 1 kHz.

Setup: the driver publishes Piper joint states (``joint_states_single``,
200 Hz) and object / target poses so that the node (its own process, with
``config/piper.yaml``) autostarts and activates; it waits for
``actionground/joint_command``, then sends N actions at each rate on
``policy/action`` (reliable, depth 100, as the node subscribes) and receives
the refined actions. Each action carries a sequence number in droll
(``id * 1e-6``, a tiny rotation): ``baseline`` passes the action through
unchanged, so the echo is matched exactly; in other modes a refined action
whose droll no longer decodes is matched by order of arrival (the node
publishes in order). Dropped = sent - matched; the node's own counters
(``/diagnostics``) split the drops into not-received, rejected (with reason)
and lost on the way back.

Every process runs with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a
``ROS_DOMAIN_ID`` of its own (one no other process here uses), passed to the child processes.

    python benchmarks/bench_node_latency.py [--rates 200,1000] [--count 4000,5000] [--blocks 20]
                                            [--modes baseline,actionground_el] [--json FILE]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
SEQ_SCALE = 1e-6  # droll = id * SEQ_SCALE
RELAY_IN, RELAY_OUT = "bench_relay/in", "bench_relay/out"
JOINT_NAMES = [f"joint{i}" for i in range(1, 9)]
JOINT_POS = [0.0, 1.3, -0.9, 0.0, 1.0, 0.0, 0.02, -0.02]
OBJECT_XYZ = (0.30, 0.00, 0.00)
TARGET_XYZ = (0.30, 0.20, 0.00)


def _force_local_env(domain_id: int | None = None) -> dict:
    """os.environ with loopback-only discovery and this run's domain (set here too)."""
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.pop("ROS_STATIC_PEERS", None)
    if domain_id is not None:
        os.environ["ROS_DOMAIN_ID"] = str(domain_id)
    env = dict(os.environ)
    env["PYTHONPATH"] = ROOT + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _qos():
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    # As the node: policy/action in and refined_action out, both reliable, depth 100.
    qin = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=100)
    qout = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=100)
    return qin, qout


# ---------------------------------------------------------------------- relay process
def relay_main() -> None:
    """The trivial relay: bench_relay/in -> bench_relay/out, same QoS as the node."""
    _force_local_env()
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.node import Node
    from std_msgs.msg import Float64MultiArray

    rclpy.init()
    node = Node("bench_relay")
    qin, qout = _qos()
    pub = node.create_publisher(Float64MultiArray, RELAY_OUT, qout)
    node.create_subscription(Float64MultiArray, RELAY_IN, pub.publish, qin)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()


# ---------------------------------------------------------------------- children
def child(name: str, argv: list[str], env: dict):
    """A child process with its log in a temp file (the package's launcher); stopped with
    SIGINT, then killed."""
    from actionground_ros.processes import NodeProcess

    log = tempfile.NamedTemporaryFile(prefix=f"bench_{name}_", suffix=".log", delete=False)
    log.close()
    return NodeProcess(name, argv, Path(log.name), env=env, cwd=ROOT)


# ---------------------------------------------------------------------- machine load
_TICK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def _cpu_sample(pids: list[int]) -> tuple[float, float, float]:
    """(wall [s], machine busy CPU [s], CPU of pids [s]) from /proc (Linux; zeros elsewhere)."""
    busy = own = 0.0
    try:
        with open("/proc/stat") as f:
            v = [int(x) for x in f.readline().split()[1:]]
        busy = (sum(v[:8]) - v[3] - v[4]) / _TICK  # all but idle and iowait
        for pid in pids:
            try:
                with open(f"/proc/{pid}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
                own += (int(fields[11]) + int(fields[12])) / _TICK  # utime + stime
            except OSError:
                pass
    except OSError:
        pass
    return time.perf_counter(), busy, own


def _foreign_load(a, b) -> float:
    """CPUs used by other processes between two samples (machine busy - this benchmark's)."""
    dt = b[0] - a[0]
    return max(0.0, ((b[1] - a[1]) - (b[2] - a[2])) / dt) if dt > 0 else float("nan")


# ---------------------------------------------------------------------- driver
class Phase:
    """One measured stream: N actions to one target at one rate."""

    def __init__(self, target: str, first_id: int, n: int):
        import numpy as np
        self.target, self.first_id, self.n = target, first_id, n
        self.send_t = np.full(n, np.nan)
        self.recv_t = np.full(n, np.nan)
        self.sent = [None] * n  # the vectors sent (to count refined != raw)
        self.changed = 0
        self.by_order = 0
        self.duplicates = 0
        self.strays = 0
        self.next_order = 0  # order-of-arrival fallback: the next index not yet matched
        self.received = 0
        self.last_recv = 0.0
        self.js_gap = 0.0   # longest gap between the driver's joint_states during the stream [s]
        self.cmd_gap = 0.0  # longest gap between the node's joint commands during the stream [s]


class Driver:
    def __init__(self, args):
        import rclpy
        from geometry_msgs.msg import PoseStamped
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray
        from diagnostic_msgs.msg import DiagnosticArray
        from std_srvs.srv import Trigger

        self.args = args
        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = Node("bench_node_latency_driver", context=self.context)
        qin, qout = _qos()
        sensor = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=10)
        n = self.node
        self.Float64MultiArray, self.JointState, self.PoseStamped = Float64MultiArray, JointState, PoseStamped
        self.pub_js = n.create_publisher(JointState, "joint_states_single", sensor)
        self.pub_obj = n.create_publisher(PoseStamped, "scene/object_pose", sensor)
        self.pub_tgt = n.create_publisher(PoseStamped, "scene/target_pose", sensor)
        self.pub_action = {"node": n.create_publisher(Float64MultiArray, "policy/action", qin),
                           "relay": n.create_publisher(Float64MultiArray, RELAY_IN, qin)}
        # The echoes are taken by a thread of their own that waits on just these two
        # subscriptions and stamps each message as it is taken: through the executor (which
        # rebuilds its wait set of every entity per wake-up) the driver's own overhead and
        # its jitter would sit in both round trips, raising and blurring the floor.
        self.echo_node = Node("bench_node_latency_echo", context=self.context, start_parameter_services=False,
                              enable_rosout=False)
        self.sub_out = {"node": self.echo_node.create_subscription(Float64MultiArray, "actionground/refined_action",
                                                                   lambda m: None, qin),
                        "relay": self.echo_node.create_subscription(Float64MultiArray, RELAY_OUT,
                                                                    lambda m: None, qin)}
        self._echo_stop = threading.Event()
        self._echo_wake = self.echo_node.create_guard_condition(lambda: None)
        self.echo_thread = threading.Thread(target=self._take_echoes, daemon=True)
        self.echo_thread.start()
        self.command_seen = threading.Event()
        self.sub_cmd = n.create_subscription(JointState, "actionground/joint_command", self._on_command, 10)
        self.diag = None  # (receive time, {key: value}) of the node's latest /diagnostics
        n.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)
        self.Trigger = Trigger
        self.reset_client = n.create_client(Trigger, "/actionground_node/reset")
        self.lock = threading.Lock()
        self.phase: Phase | None = None
        self._last_js = self._last_cmd = None
        n.create_timer(1.0 / 200.0, self._publish_joint_state)
        n.create_timer(0.1, self._publish_poses)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(n)
        self.spin_thread = threading.Thread(target=self._spin, daemon=True)
        self.spin_thread.start()

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except Exception:  # shutdown
            pass

    def _take_echoes(self) -> None:
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        subs = [(sub, target) for target, sub in self.sub_out.items()]
        try:
            while not self._echo_stop.is_set() and self.context.ok():
                wait_set = _rclpy.WaitSet(len(subs), 1, 0, 0, 0, 0, self.context.handle)
                wait_set.clear_entities()
                for sub, _ in subs:
                    wait_set.add_subscription(sub.handle)
                wait_set.add_guard_condition(self._echo_wake.handle)
                wait_set.wait(int(0.1e9))
                ready = wait_set.get_ready_entities("subscription")
                for sub, target in subs:
                    if sub.handle.pointer not in ready:
                        continue
                    while True:
                        taken = sub.handle.take_message(sub.msg_type, sub.raw)
                        if taken is None:
                            break
                        self._on_echo(taken[0], target, time.perf_counter())
        except Exception:  # shutdown
            if self.context.ok() and not self._echo_stop.is_set():
                raise

    # --- inputs for the node
    def _publish_joint_state(self) -> None:
        msg = self.JointState()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.name = JOINT_NAMES
        msg.position = JOINT_POS
        msg.velocity = [0.0] * len(JOINT_NAMES)
        msg.effort = [0.0] * len(JOINT_NAMES)
        self.pub_js.publish(msg)
        t, ph = time.perf_counter(), self.phase
        if ph is not None and self._last_js is not None:
            ph.js_gap = max(ph.js_gap, t - self._last_js)
        self._last_js = t

    def _publish_poses(self) -> None:
        stamp = self.node.get_clock().now().to_msg()
        for pub, xyz in ((self.pub_obj, OBJECT_XYZ), (self.pub_tgt, TARGET_XYZ)):
            msg = self.PoseStamped()
            msg.header.stamp = stamp
            msg.header.frame_id = "base_link"
            msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = xyz
            msg.pose.orientation.w = 1.0
            pub.publish(msg)

    def _on_command(self, msg) -> None:
        self.command_seen.set()
        t, ph = time.perf_counter(), self.phase
        if ph is not None and self._last_cmd is not None:
            ph.cmd_gap = max(ph.cmd_gap, t - self._last_cmd)
        self._last_cmd = t

    def _on_diag(self, msg) -> None:
        for st in msg.status:
            if st.name.endswith(": actionground"):
                self.diag = (time.perf_counter(), {kv.key: kv.value for kv in st.values})

    # --- echoes
    def _on_echo(self, msg, target: str, t: float) -> None:
        ph = self.phase
        if ph is None or ph.target != target:
            return
        data = msg.data
        idx = -1
        if len(data) == 7:
            x = data[3] / SEQ_SCALE
            k = round(x)
            if abs(x - k) < 1e-3:
                if not 0 <= k - ph.first_id < ph.n:
                    ph.strays += 1  # a late echo of an earlier stream (warm-up)
                    return
                idx = k - ph.first_id
        with self.lock:
            if idx < 0 or not (ph.send_t[idx] == ph.send_t[idx]):  # undecodable (or never sent): by order
                idx = ph.next_order
                if idx >= ph.n:
                    ph.strays += 1
                    return
                ph.by_order += 1
            if ph.recv_t[idx] == ph.recv_t[idx]:
                ph.duplicates += 1
                return
            ph.recv_t[idx] = t
            ph.next_order = max(ph.next_order, idx + 1)
            ph.received += 1
            ph.last_recv = t
            if list(data) != ph.sent[idx]:
                ph.changed += 1

    # --- a stream
    def run_phase(self, target: str, rate: float, n: int, first_id: int, record: bool = True) -> Phase:
        ph = Phase(target, first_id, n)
        self.phase = ph
        pub = self.pub_action[target]
        period = 1.0 / rate
        msg_cls = self.Float64MultiArray
        t0 = time.perf_counter() + 0.01
        for i in range(n):
            due = t0 + i * period
            while True:
                dt = due - time.perf_counter()
                if dt <= 0:
                    break
                time.sleep(dt if dt < 0.002 else dt - 0.0005)
            j = first_id + i
            data = [0.05 + 0.005 * math.sin(0.01 * j), 0.02 + 0.005 * math.cos(0.013 * j), -0.01,
                    j * SEQ_SCALE, 0.0, 0.0, -1.0]
            msg = msg_cls()
            msg.data = data
            ph.sent[i] = data
            ph.send_t[i] = time.perf_counter()
            pub.publish(msg)
        # drain: all back, or no new echo for 1 s (at most 10 s)
        t_end = time.perf_counter()
        while ph.received < n:
            now = time.perf_counter()
            if now - max(t_end, ph.last_recv) > 1.0 or now - t_end > 10.0:
                break
            time.sleep(0.01)
        self.phase = None
        return ph

    def fresh_diag(self, after: float, timeout: float = 3.0):
        deadline = time.perf_counter() + timeout
        while time.perf_counter() < deadline:
            d = self.diag
            if d is not None and d[0] > after:
                return d[1]
            time.sleep(0.01)
        return None

    def reset_node(self, timeout: float = 5.0) -> bool:
        """~/reset: clears a fault left by an earlier stream, so each stream starts clean."""
        if not self.reset_client.wait_for_service(timeout_sec=timeout):
            return False
        done = threading.Event()
        future = self.reset_client.call_async(self.Trigger.Request())
        future.add_done_callback(lambda _: done.set())
        return done.wait(timeout) and future.result() is not None and future.result().success

    def wait_matched(self, target: str, timeout: float = 10.0) -> bool:
        deadline = time.perf_counter() + timeout
        while time.perf_counter() < deadline:
            if (self.pub_action[target].get_subscription_count() > 0
                    and self.sub_out[target].get_publisher_count() > 0):
                return True
            time.sleep(0.02)
        return False

    def close(self) -> None:
        self._echo_stop.set()
        self._echo_wake.trigger()
        self.echo_thread.join(timeout=1.0)
        try:
            self.executor.shutdown(timeout_sec=1.0)
        except Exception:
            pass
        self.echo_node.destroy_node()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


# ---------------------------------------------------------------------- stats
def _stats(phases) -> dict:
    """Statistics of one target's streams (one Phase, or the interleaved blocks of a run)."""
    import numpy as np
    phases = phases if isinstance(phases, list) else [phases]
    n = sum(ph.n for ph in phases)
    rts, spans, received = [], [], 0
    for ph in phases:
        ok = ~np.isnan(ph.recv_t)
        received += int(ok.sum())
        rts.append((ph.recv_t[ok] - ph.send_t[ok]) * 1e6)
        if ph.n > 1:
            spans.append(((ph.n - 1), ph.send_t[-1] - ph.send_t[0]))
    rt = np.concatenate(rts) if rts else np.zeros(0)
    rate = sum(k for k, _ in spans) / sum(t for _, t in spans) if spans and sum(t for _, t in spans) > 0 else float("nan")
    out = {"sent": n, "received": received, "dropped": n - received, "blocks": len(phases),
           "achieved_rate_hz": rate,
           "matched_by_order": sum(ph.by_order for ph in phases), "changed_by_node": sum(ph.changed for ph in phases),
           "duplicates": sum(ph.duplicates for ph in phases), "strays": sum(ph.strays for ph in phases),
           "driver_joint_states_max_gap_ms": max(ph.js_gap for ph in phases) * 1e3,
           "node_joint_command_max_gap_ms": max(ph.cmd_gap for ph in phases) * 1e3}
    if rt.size:
        out.update(p50_us=float(np.percentile(rt, 50)), p90_us=float(np.percentile(rt, 90)),
                   p99_us=float(np.percentile(rt, 99)), max_us=float(rt.max()), mean_us=float(rt.mean()))
    else:
        out.update(p50_us=float("nan"), p90_us=float("nan"), p99_us=float("nan"), max_us=float("nan"),
                   mean_us=float("nan"))
    return out


def _counter_delta(before: dict | None, after: dict | None) -> dict | None:
    if before is None or after is None:
        return None
    out = {}
    for k in sorted(set(before) | set(after)):
        if k.startswith(("actions_", "rejected.")) or k == "action_timeouts":
            try:
                d = int(after.get(k, 0)) - int(before.get(k, 0))
            except ValueError:
                continue
            if d or k in ("actions_received", "actions_rejected"):
                out[k] = d
    return out


# ---------------------------------------------------------------------- main
def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--relay", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--rates", default="200,1000", help="input rates [Hz], comma-separated (default 200,1000)")
    ap.add_argument("--count", default="4000,5000",
                    help="actions per stream, one per rate or one for all (default 4000,5000)")
    ap.add_argument("--modes", default="baseline,actionground_el", help="node modes (default baseline,actionground_el)")
    ap.add_argument("--warmup", type=float, default=0.3, help="warm-up stream before each measurement [s]")
    ap.add_argument("--blocks", type=int, default=20,
                    help="relay and node streams alternate in this many blocks per rate, so that both are "
                         "measured under the same machine conditions and over many phases of the action "
                         "stream against the node's 200 Hz joint-state/command cycle, which moves one block's "
                         "p50 by up to ~150 us (default 20)")
    ap.add_argument("--params-file", default="config/piper.yaml")
    ap.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (default: one no other process here uses)")
    ap.add_argument("--json", metavar="FILE", help="save the results as JSON")
    args = ap.parse_args()
    if args.relay:
        relay_main()
        return 0

    rates = [float(r) for r in args.rates.split(",") if r.strip()]
    counts = [int(c) for c in args.count.split(",") if c.strip()]
    if len(counts) == 1:
        counts = counts * len(rates)
    if len(counts) != len(rates):
        ap.error("--count needs one value, or one per rate")
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    if args.domain_id is not None:
        domain = args.domain_id
    else:
        from actionground_ros.processes import free_domain_id

        domain = free_domain_id()
    env = _force_local_env(domain)
    params_file = os.path.join(ROOT, args.params_file) if not os.path.isabs(args.params_file) else args.params_file
    t_start = time.perf_counter()
    load_start = os.getloadavg()
    try:
        with open(os.path.join(ROOT, "actionground_ros", "nodes", "actionground_node.py"), "rb") as f:
            node_sha = hashlib.sha256(f.read()).hexdigest()[:12]
    except OSError:
        node_sha = "?"
    print(f"bench_node_latency: ROS_DOMAIN_ID={domain}, discovery LOCALHOST, {os.cpu_count()} CPUs, "
          f"modes {','.join(modes)}, rates {','.join(f'{r:g}' for r in rates)} Hz, counts {','.join(map(str, counts))}, "
          f"load average {load_start[0]:.2f}, actionground_node.py sha256 {node_sha}", flush=True)
    if load_start[0] > 0.5 * (os.cpu_count() or 1):
        print("warning: the machine is already busy; latencies and drops reflect that load too", flush=True)

    children: list = []
    driver = None
    results = []
    next_id = 1
    interrupted = False
    try:
        relay = child("relay", [sys.executable, os.path.abspath(__file__), "--relay"], env)
        children.append(relay)
        driver = Driver(args)
        for mode in modes:
            node = child(f"node_{mode}", [sys.executable, "-m", "actionground_ros.nodes.actionground_node",
                                          "--ros-args", "--params-file", params_file,
                                          # Watchdogs relaxed: this measures latency, and a stall of this
                                          # (Python) driver's 200 Hz joint states must not turn into holds
                                          # that count as drops (they are tested in test_node.py).
                                          "-p", "action_timeout:=1.0", "-p", "joint_state_fault_timeout:=1.0",
                                          "-p", "joint_state_hold_periods:=20",
                                          "-p", f"mode:={mode}"], env)
            children.append(node)
            driver.command_seen.clear()
            if not driver.command_seen.wait(30.0) or not node.alive():
                print(f"[{mode}] actionground_node did not start commanding within 30 s; log "
                      f"{node.log_path}:\n{node.tail()}", flush=True)
                node.stop()
                continue
            for target in ("relay", "node"):
                if not driver.wait_matched(target):
                    raise RuntimeError(f"{target}: topics never matched (discovery)")
            for rate, n in zip(rates, counts):
                row = {"mode": mode, "rate_hz": rate}
                if not driver.reset_node():
                    print(f"  [{mode}] ~/reset did not answer", flush=True)
                # Relay and node alternate in blocks (relay, node, relay, node, ...), each after
                # a short warm-up, so that drifting machine load hits both alike.
                blocks = max(1, args.blocks)
                sizes = [n // blocks + (1 if b < n % blocks else 0) for b in range(blocks)]
                phases = {"relay": [], "node": []}
                cpu = {"relay": [], "node": []}
                before = driver.fresh_diag(time.perf_counter())
                for size in sizes:
                    for target in ("relay", "node"):
                        nw = max(1, int(args.warmup * rate / blocks))
                        driver.run_phase(target, rate, nw, next_id)
                        next_id += nw
                        pids = [os.getpid(), relay.pid, node.pid]
                        c0 = _cpu_sample(pids)
                        phases[target].append(driver.run_phase(target, rate, size, next_id))
                        cpu[target].append(_foreign_load(c0, _cpu_sample(pids)))
                        next_id += size
                after = driver.fresh_diag(time.perf_counter())
                for target in ("relay", "node"):
                    row[target] = _stats(phases[target])
                    row[target]["other_processes_cpus"] = max(cpu[target])
                # The node's counters also count its warm-up actions: compare the measured ones.
                warm = sum(max(1, int(args.warmup * rate / blocks)) for _ in sizes)
                row["node_counters"] = _counter_delta(before, after)
                if after is not None:
                    row["node_compute_us_p50"] = float(after.get("compute_us_p50", "nan") or "nan")
                    row["node_status"] = after.get("status")
                c = row["node_counters"]
                if c is not None:
                    rx, rej = c.get("actions_received", 0) - warm, c.get("actions_rejected", 0)
                    row["drops_split"] = {"not_received_by_node": n - rx, "rejected_by_node": rej,
                                          "lost_on_return": (rx - rej) - row["node"]["received"]}
                r, m = row["relay"], row["node"]
                row["added_p50_us"] = m["p50_us"] - r["p50_us"]
                row["added_p99_us"] = m["p99_us"] - r["p99_us"]
                row["ratio_p50"] = m["p50_us"] / r["p50_us"] if r["p50_us"] > 0 else float("nan")
                results.append(row)
                print(f"  [{mode} @ {rate:g} Hz] relay p50 {r['p50_us']:.0f} us, node p50 {m['p50_us']:.0f} us, "
                      f"dropped {m['dropped']}/{m['sent']} ({time.perf_counter() - t_start:.0f} s)", flush=True)
            if not node.alive():
                print(f"[{mode}] actionground_node exited; log {node.log_path}:\n{node.tail()}", flush=True)
            node.stop()
    except KeyboardInterrupt:
        interrupted = True
        print("interrupted", flush=True)
    finally:
        if driver is not None:
            driver.close()
        for c in reversed(children):
            c.stop()
    elapsed = time.perf_counter() - t_start
    load_end = os.getloadavg()

    # ------------------------------------------------------------------ table
    print()
    print("Round trip driver -> process -> driver [us] (relay: trivial republisher, same QoS, same run).")
    print("added = node p50 - relay p50; ratio = node p50 / relay p50; bar: ratio <= 1.2 and 0 dropped at 1 kHz.")
    hdr = (f"{'mode':<16}{'rate':>6} {'sent/s':>7} | {'relay p50':>9} {'p99':>7} {'drop':>5} | "
           f"{'node p50':>9} {'p99':>7} {'drop':>5} | {'added':>7} {'ratio':>6}  bar")
    print(hdr)
    print("-" * len(hdr))
    for row in results:
        r, m = row["relay"], row["node"]
        bar = "ok" if row["ratio_p50"] <= 1.2 else "FAIL"
        if row["rate_hz"] >= 1000:
            bar = "ok" if (row["ratio_p50"] <= 1.2 and m["dropped"] == 0) else "FAIL"
        row["bar"] = bar
        print(f"{row['mode']:<16}{row['rate_hz']:>6g} {m['achieved_rate_hz']:>7.0f} | {r['p50_us']:>9.0f} "
              f"{r['p99_us']:>7.0f} {r['dropped']:>5d} | {m['p50_us']:>9.0f} {m['p99_us']:>7.0f} {m['dropped']:>5d} | "
              f"{row['added_p50_us']:>7.0f} {row['ratio_p50']:>6.2f}  {bar}")
    print()
    for row in results:
        m = row["node"]
        c = row.get("node_counters")
        extra = (f", matched by order {m['matched_by_order']}, refined != raw {m['changed_by_node']}"
                 f", node compute p50 {row.get('node_compute_us_p50', float('nan')):.0f} us"
                 f"; longest gap: driver joint_states {m['driver_joint_states_max_gap_ms']:.0f} ms, "
                 f"node joint_command {m['node_joint_command_max_gap_ms']:.0f} ms; other processes' load "
                 f"{row['relay']['other_processes_cpus']:.2f} / {m['other_processes_cpus']:.2f} CPUs (relay / node stream)")
        print(f"{row['mode']} @ {row['rate_hz']:g} Hz node counters: {c if c is not None else 'n/a (no /diagnostics)'}"
              f"{extra}")
        if row.get("drops_split") and m["dropped"]:
            d = row["drops_split"]
            print(f"    node drops {m['dropped']}: {d['not_received_by_node']} never reached the node's callback "
                  f"(input queue), {d['rejected_by_node']} rejected by the node, {d['lost_on_return']} lost on the way back")
    busy = [row[t]["other_processes_cpus"] for row in results for t in ("relay", "node")]
    if busy and max(busy) > 0.2:
        print(f"warning: other processes used up to {max(busy):.2f} of {os.cpu_count()} CPUs during a stream: "
              "rerun on a quiet machine for clean numbers")
    print(f"total {elapsed:.0f} s, load average {load_start[0]:.2f} at start, {load_end[0]:.2f} at end")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"node_sha256_12": node_sha, "domain_id": domain, "cpus": os.cpu_count(), "loadavg_start": load_start, "loadavg_end": load_end, "modes": modes, "rates_hz": rates,
                       "counts": counts, "elapsed_s": elapsed, "results": results}, f, indent=2)
        print(f"saved {args.json}")
    return 130 if interrupted else 0


if __name__ == "__main__":
    sys.exit(main())
