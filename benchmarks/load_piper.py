"""The simulated Piper path under load (issue 20, "the product under load"), the README's way.

Starts, as a user would (each a process of its own, ``python -m`` as ``ros2 run`` does)::

    piper_can_bridge --ros-args -p simulated:=true [extra bridge args]
    actionground_node --ros-args --params-file config/piper.yaml

with ``--hogs`` CPU-bound processes (``python -c 'while True: pass'``) beside them, then sends
actions as README.md does (``std_msgs/Float64MultiArray`` on ``policy/action``, here a stream at
the policy rate: x moving back and forth, 0.1 units peak, gripper open) for ``--duration``
seconds, and reports:

* faults: every status other than ok the bridge (``/diagnostics`` "<node>: piper") and the node
  ("<node>: actionground") published, with its message, and when (s after the start);
* tracking: the node's joint commands (``actionground/joint_command``) against the arm's
  measured joints (``joint_states_single``): commanded and measured joint path length over the
  run, their ratio, and the largest |command - measured| [rad];
* CPU: each node process's CPU over the run [% of one core], and the load average.

Exit status 0 when neither node faulted (the bridge never fault/estop, the node never fault),
the arm moved (measured path at least half the commanded one) and both processes lived.

    PYTHONPATH=$PWD .venv/bin/python benchmarks/load_piper.py [--hogs 2] [--duration 60] [--json out.json]
        [--bridge-arg -p --bridge-arg sim_process:=true]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from actionground_ros.processes import NodeProcesses, free_domain_id  # noqa: E402

HOG = "while True: pass"


def cpu_seconds(pid: int) -> float:
    """utime + stime of ``pid`` and its threads [s] (/proc)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def renice(pid: int, nice: int) -> None:
    """Every thread of ``pid`` to niceness ``nice`` (Linux: a per-thread attribute; threads made
    later inherit their creator's)."""
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            os.setpriority(os.PRIO_PROCESS, int(tid), nice)
        except ProcessLookupError:
            pass


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--hogs", type=int, default=2, help="CPU-bound processes beside the nodes (default 2)")
    ap.add_argument("--duration", type=float, default=60.0, help="seconds of actions (default 60)")
    ap.add_argument("--bridge-arg", action="append", default=[], help="extra --ros-args for the bridge")
    ap.add_argument("--nice", type=int, default=None,
                    help="renice both node processes (every thread) to this from outside, as `renice` would")
    ap.add_argument("--json", help="write the results here")
    args = ap.parse_args(argv)

    os.environ["ROS_DOMAIN_ID"] = str(free_domain_id())
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ["PYTHONPATH"] = os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    import numpy as np
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    log = Path(tempfile.mkdtemp(prefix="load_piper_"))
    hogs = [subprocess.Popen([sys.executable, "-c", HOG]) for _ in range(args.hogs)]
    procs = NodeProcesses(log)
    rclpy.init()
    node = rclpy.create_node("load_piper")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    lock = threading.Lock()
    statuses = {"bridge": [], "node": []}  # (t, code, message) on each change
    last_values = {}  # who -> the last /diagnostics values
    commands, measured = [], []  # (t, q[6])
    t0 = time.monotonic()

    def on_diag(msg):
        for st in msg.status:
            who = "bridge" if st.name.endswith(": piper") else "node" if st.name.endswith(": actionground") else None
            if who is None:
                continue
            values = {kv.key: kv.value for kv in st.values}
            code = values.get("status", "?")
            with lock:
                last_values[who] = values
                seen = statuses[who]
                if not seen or seen[-1][1] != code:
                    seen.append((round(time.monotonic() - t0, 2), code, st.message))

    def on_cmd(msg):
        commands.append((time.monotonic(), list(msg.position[:6])))

    def on_js(msg):
        measured.append((time.monotonic(), list(msg.position[:6])))

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)
    node.create_subscription(JointState, "actionground/joint_command", on_cmd, 100)
    node.create_subscription(JointState, "joint_states_single", on_js, 100)
    pub = node.create_publisher(Float64MultiArray, "policy/action", 10)
    stop = threading.Event()
    spin = threading.Thread(target=lambda: [ex.spin_once(timeout_sec=0.05) for _ in iter(stop.is_set, True)],
                            daemon=True)
    spin.start()
    result = {}
    try:
        bridge = procs.start("piper_can_bridge", "actionground_ros.nodes.piper_can_bridge",
                             ["-p", "simulated:=true", *args.bridge_arg])
        ag = procs.start("actionground_node", "actionground_ros.nodes.actionground_node",
                         ["--params-file", str(ROOT / "config" / "piper.yaml")])
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and pub.get_subscription_count() == 0:
            procs.check()
            if args.nice is not None:
                for p in procs.procs:
                    renice(p.pid, args.nice)
            time.sleep(0.1)
        # until the node streams (it activates once joint states come)
        while time.monotonic() < deadline and len(commands) < 10:
            procs.check()
            if args.nice is not None:
                for p in procs.procs:
                    renice(p.pid, args.nice)
            time.sleep(0.1)
        assert commands, f"the node sent no joint command within 60 s\n{ag.tail()}\n{bridge.tail()}"
        c0 = {p.name: cpu_seconds(p.pid) for p in procs.procs}
        n_cmd0, n_js0 = len(commands), len(measured)
        start, period = time.monotonic(), 0.05
        k = 0
        while time.monotonic() - start < args.duration:
            t = k * period
            dx = 0.1 * math.sin(2.0 * math.pi * t / 4.0)  # 5 mm per action at most: back and forth over 4 s
            pub.publish(Float64MultiArray(data=[dx, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0]))
            k += 1
            time.sleep(max(0.0, start + k * period - time.monotonic()))
            if k % 20 == 0:
                procs.check()
        elapsed = time.monotonic() - start
        niceness = {p.name: sorted({os.getpriority(os.PRIO_PROCESS, int(t)) for t in os.listdir(f"/proc/{p.pid}/task")})
                    for p in procs.procs}
        cpu = {name: 100.0 * (cpu_seconds(p.pid) - c0[name]) / elapsed for name, p in
               ((p.name, p) for p in procs.procs)}
        time.sleep(1.5)  # the last diagnostics (1 Hz)
        with lock:
            cmd = np.array([q for _, q in commands[n_cmd0:]])
            js = [(t, q) for t, q in measured[n_js0:]]
            st = {k: list(v) for k, v in statuses.items()}
        ts = np.array([t for t, _ in js])
        mq = np.array([q for _, q in js])
        ct = np.array([t for t, _ in commands[n_cmd0:]])
        # |command - measured| at each measured state, against the last command sent before it
        idx = np.searchsorted(ct, ts) - 1
        ok = idx >= 0
        err = np.abs(cmd[idx[ok]] - mq[ok]).max() if ok.any() else float("nan")
        path_cmd = float(np.abs(np.diff(cmd, axis=0)).sum()) if len(cmd) > 1 else 0.0
        path_js = float(np.abs(np.diff(mq, axis=0)).sum()) if len(mq) > 1 else 0.0
        bad_bridge = [s for s in st["bridge"] if s[1] in ("fault", "estop")]
        bad_node = [s for s in st["node"] if s[1] == "fault"]
        result = dict(hogs=args.hogs, duration=round(elapsed, 1), bridge_args=args.bridge_arg, nice=args.nice,
                      actions=k, commands=len(cmd), joint_states=len(mq),
                      command_rate_hz=round(len(cmd) / elapsed, 1), joint_state_rate_hz=round(len(mq) / elapsed, 1),
                      path_commanded_rad=round(path_cmd, 3), path_measured_rad=round(path_js, 3),
                      path_ratio=round(path_js / path_cmd, 3) if path_cmd else None,
                      max_tracking_error_rad=round(float(err), 4),
                      cpu_percent={k: round(v, 1) for k, v in cpu.items()}, thread_niceness=niceness,
                      loadavg=os.getloadavg(), bridge_statuses=st["bridge"], node_statuses=st["node"],
                      bridge_faults=bad_bridge, node_faults=bad_node,
                      node_counters={k: v for k, v in last_values.get("node", {}).items()
                                     if any(w in k for w in ("stall", "catch", "late", "stale", "rejected"))},
                      logs=str(log))
        result["ok"] = (not bad_bridge and not bad_node and path_cmd > 0 and path_js >= 0.5 * path_cmd)
    finally:
        stop.set()
        spin.join(2.0)
        procs.stop()
        for h in hogs:
            h.kill()
        for h in hogs:
            h.wait()
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    for k, v in result.items():
        print(f"{k}: {v}")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1))
    return 0 if result.get("ok") else 1


if __name__ == "__main__":
    sys.exit(main())
