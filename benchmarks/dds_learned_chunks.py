"""The chunked learned stand-in over DDS, recorded chunk by chunk (issue 19's diagnosis).

    PYTHONPATH=$PWD python benchmarks/dds_learned_chunks.py --robot piper --episodes 10 --every 6,8 \
        [--real-time-factor 0.25] [--out /tmp/dds_chunks]

The demo's three nodes (sim_demo.runner.RosRunner, the lenient watchdogs of the DDS tests), the
stand-in ``policy:=learned_chunk`` at each ``replan_every`` in ``--every`` (set live, episode by
episode: both cadences under the same load), baseline, clean, layouts 0/4/9. Per episode it records
every chunk published (stamp, actions) and the node's per-step record (``actionground/debug``: the
raw action it refined), and prints success, which step of each chunk the node ran first (0: the
chunk landed before the node's tick of its instant; 1, 2: that many steps of the previous chunk ran
instead: the delivery latency in policy steps) and how much the previous chunk's steps that ran
differ from the newer chunk's steps of the same times. The in-process counterpart is the lockstep
harness at a latency (``python -m actionground_ros.sim.harness --policy learned_chunk --schedule
H=16,k=6,latency=0.07``).
"""

from __future__ import annotations

import argparse
import collections
import sys
import tempfile
from pathlib import Path

import numpy as np


def first_steps(chunks: list, debug: list) -> collections.Counter:
    """Which step of each chunk (stamp, actions) the node executed first (debug: raw actions in order)."""
    first: dict = {}
    for raw in debug:
        for k in range(len(chunks) - 1, -1, -1):
            hit = np.where(np.all(np.isclose(chunks[k][1], raw, rtol=1e-5, atol=1e-6), axis=1))[0]
            if hit.size:
                first.setdefault(k, int(hit[0]))
                break
    return collections.Counter(first.values())


def seam_disagreement(chunks: list, period: float, rows: int = 2) -> np.ndarray:
    """|dxyz| between a chunk's step s+j and the next chunk's step j (the same time, s the stamps'
    distance in steps), j < rows: what runs when the newer chunk lands j+1 steps late."""
    out = []
    for (s0, a0), (s1, a1) in zip(chunks, chunks[1:]):
        shift = int(round((s1 - s0) / period))
        out += [np.linalg.norm(a0[shift + j, :3] - a1[j, :3]) for j in range(rows) if shift + j < len(a0)]
    return np.array(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robot", default="piper", choices=("piper", "panda"))
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--every", default="6,8", help="replan_every values, each run on every episode")
    ap.add_argument("--real-time-factor", type=float, default=1.0)
    ap.add_argument("--out", default="")
    args = ap.parse_args(argv)
    from actionground_ros.sim.harness import EpisodeSpec
    from actionground_ros.sim.policies import FailureModes
    from actionground_ros.sim_demo.runner import RosRunner, lenient_params_file
    from diagnostic_msgs.msg import DiagnosticStatus
    from msg_adapters import action_chunk_from_trajectory, status_values
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from trajectory_msgs.msg import JointTrajectory

    out = Path(args.out or tempfile.mkdtemp(prefix="dds_chunks_"))
    out.mkdir(parents=True, exist_ok=True)
    everies = [int(x) for x in args.every.split(",")]
    runner = RosRunner(args.robot, lenient_params_file(out, args.robot), out, FailureModes(), record=False,
                       real_time_factor=args.real_time_factor, stand_in="learned_chunk")
    rec: dict = {"chunks": [], "debug": []}

    def on_chunk(msg) -> None:
        stamp, _, actions, _ = action_chunk_from_trajectory(msg)
        rec["chunks"].append((stamp, actions.copy()))

    def on_debug(msg) -> None:
        raw = status_values(msg).get("raw_action")
        if isinstance(raw, np.ndarray):
            rec["debug"].append(raw)

    reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    runner.node.create_subscription(JointTrajectory, "policy/action_stamped", on_chunk, reliable)
    runner.node.create_subscription(DiagnosticStatus, "actionground/debug", on_debug, reliable)
    runner.start()
    period = runner.policy_period
    results = {k: [] for k in everies}
    firsts = {k: collections.Counter() for k in everies}
    seams = {k: [] for k in everies}
    try:
        for i in range(args.episodes):
            for k in everies:
                spec = EpisodeSpec("baseline", (0, 4, 9)[i % 3], i, FailureModes(), 300, policy="learned_chunk")
                runner._set_params("stand_in_policy", replan_every=k)
                rec["chunks"], rec["debug"] = [], []
                log = runner.run(spec, record=False)
                chunks, debug = list(rec["chunks"]), list(rec["debug"])
                f = first_steps(chunks, debug)
                firsts[k].update(f)
                seams[k].extend(seam_disagreement(chunks, period))
                results[k].append(bool(log.success))
                print(f"replan_every {k}  T{spec.layout} seed {spec.seed}: {'success' if log.success else log.metrics['end']}"
                      f"  first step run per chunk {dict(sorted(f.items()))}", flush=True)
    finally:
        runner.close()
    for k in everies:
        n = sum(firsts[k].values()) or 1
        share = {s: round(c / n, 2) for s, c in sorted(firsts[k].items())}
        d = np.array(seams[k])
        print(f"replan_every {k}: success {sum(results[k])} of {len(results[k])}; first step run per chunk {share}; "
              f"previous chunk vs newer at the same time |dxyz| {d.mean() if d.size else float('nan'):.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
