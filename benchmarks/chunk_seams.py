"""Chunked, late policies through the node's execution path: seam strategy x latency x error model.

Not a test: a measurement (issue 19, items 4-5). Every episode runs in the lockstep harness
(``sim.lockstep``: ExecutionSupervisor, its chunk timeline and streamer, as actionground_node)
with the chunked scripted expert: 16-step chunks replanned every 8 policy steps, the chunk
stamped with its observation's time, delivered after the latency. Per cell, over layouts x
seeds: success, seam jerk and between-seam jerk (end-effector, within +-2 policy steps of a
seam / elsewhere, mean [m/s^3]), idle time (policy slots with no due step after the first one,
mean [s]), steps skipped late and superseded.

    python benchmarks/chunk_seams.py [--robot piper] [--layouts 0-4] [--seeds 0]
        [--seams replace,ensemble,crossfade] [--latencies 0,0.1,0.3]
        [--failures "none;chunk_offset=0.2"] [--mode baseline] [--schedule H=16,k=8]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from actionground_ros.core.params import build_from_params, load_params  # noqa: E402
from actionground_ros.paths import config_path  # noqa: E402
from actionground_ros.sim.harness import EpisodeSpec, Harness, parse_range  # noqa: E402
from actionground_ros.sim.lockstep import ChunkSchedule  # noqa: E402
from actionground_ros.sim.policies import FailureModes  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robot", default="piper", choices=("piper", "panda"))
    ap.add_argument("--layouts", default="0-4")
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--seams", default="replace,ensemble,crossfade")
    ap.add_argument("--latencies", default="0,0.1,0.3", help="inference latencies [s]")
    ap.add_argument("--jitter", type=float, default=0.0, help="latency jitter half-width [s]")
    ap.add_argument("--failures", default="none;chunk_offset=0.2", help="';'-separated FailureModes specs")
    ap.add_argument("--mode", default="baseline")
    ap.add_argument("--schedule", default="H=16,k=8", help="chunk schedule without the latency")
    ap.add_argument("--max-steps", type=int, default=300)
    a = ap.parse_args(argv)
    robot, base, rest = build_from_params(load_params(config_path(f"{a.robot}.yaml")))
    h = Harness(robot, base, node_params=rest)
    cells = [(seam, float(lat), f) for f in a.failures.split(";") for lat in a.latencies.split(",")
             for seam in a.seams.split(",")]
    print(f"{a.robot}, mode {a.mode}, {a.schedule}, layouts {a.layouts}, seeds {a.seeds}")
    print(f"{'failures':<22} {'latency':>7} {'seam':<9} {'success':>7} {'seam jerk':>9} {'between':>8} "
          f"{'idle [s]':>8} {'skipped':>7} {'superseded':>10}")
    t0 = time.perf_counter()
    for seam, lat, f in cells:
        sched = ChunkSchedule.parse(f"{a.schedule},latency={lat},jitter={a.jitter}")
        rows = [h.run(EpisodeSpec(a.mode, lay, s, FailureModes.parse(f), a.max_steps, sched),
                      node_params={"chunk_seam": seam}).metrics
                for lay in parse_range(a.layouts) for s in parse_range(a.seeds)]
        mean = lambda k: float(np.nanmean([r[k] for r in rows]))  # noqa: E731
        print(f"{f:<22} {lat:>7g} {seam:<9} {mean('success'):>7.2f} {mean('seam_jerk'):>9.1f} "
              f"{mean('between_seam_jerk'):>8.1f} {mean('idle_time'):>8.3f} {mean('skipped_late'):>7.1f} "
              f"{mean('superseded'):>10.1f}")
    print(f"{len(cells)} cells in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
