"""Chunked, late policies through the node's execution path: seam strategy x latency x error model x mode.

Not a test: a measurement (issue 19, items 4-5). Every episode runs in the lockstep harness
(``sim.lockstep``: ExecutionSupervisor, its chunk timeline and streamer, as actionground_node)
with the chunked scripted expert: 16-step chunks replanned every 8 policy steps, the chunk
stamped with its observation's time, delivered after the latency. Per cell, over layouts x
seeds: success with its Wilson 95 % interval, seam jerk (end-effector, within +-2 policy steps
of a seam, mean [m/s^3]) and its ratio to ``replace``'s on the same episodes (ratio of means,
paired percentile bootstrap 95 % over the episodes), between-seam jerk (elsewhere), idle time
(policy slots with no due step after the first one, mean [s]), seams carried (``carry``), steps
skipped late and superseded.

    python benchmarks/chunk_seams.py [--robot piper] [--layouts 0-4] [--seeds 0]
        [--seams replace,ensemble,crossfade,carry] [--latencies 0,0.1,0.3]
        [--failures "none;chunk_offset=0.2"] [--modes baseline] [--schedule H=16,k=8]
        [--json rows.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from actionground_ros.core.params import build_from_params, load_params  # noqa: E402
from actionground_ros.evaluation.stats import bootstrap, wilson  # noqa: E402
from actionground_ros.paths import config_path  # noqa: E402
from actionground_ros.sim.harness import EpisodeSpec, Harness, parse_range  # noqa: E402
from actionground_ros.sim.lockstep import ChunkSchedule  # noqa: E402
from actionground_ros.sim.policies import FailureModes  # noqa: E402

KEYS = ("success", "seam_jerk", "between_seam_jerk", "idle_time", "skipped_late", "superseded", "seams_carried")


def seam_ratio(rows: dict, ref: dict):
    """Seam jerk of ``rows`` over ``ref``'s (ratio of means over the episodes both have, paired
    bootstrap): {episode: metrics} each."""
    pairs = [(rows[e]["seam_jerk"], ref[e]["seam_jerk"]) for e in rows if e in ref]
    return bootstrap(pairs, lambda x: float(x[:, 0].mean() / x[:, 1].mean()))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robot", default="piper", choices=("piper", "panda"))
    ap.add_argument("--layouts", default="0-4")
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--seams", default="replace,ensemble,crossfade,carry", help="the first is the ratio's reference")
    ap.add_argument("--latencies", default="0,0.1,0.3", help="inference latencies [s]")
    ap.add_argument("--jitter", type=float, default=0.0, help="latency jitter half-width [s]")
    ap.add_argument("--failures", default="none;chunk_offset=0.2", help="';'-separated FailureModes specs")
    ap.add_argument("--modes", "--mode", default="baseline", help="comma-separated corrector modes")
    ap.add_argument("--schedule", default="H=16,k=8", help="chunk schedule without the latency")
    ap.add_argument("--node-params", default="", help="extra node parameters, k=v,k=v (e.g. chunk_carry_curvature=0.05)")
    ap.add_argument("--max-steps", type=int, default=300)
    ap.add_argument("--json", help="write every episode's figures here")
    a = ap.parse_args(argv)
    robot, base, rest = build_from_params(load_params(config_path(f"{a.robot}.yaml")))
    extra = {}
    for item in filter(None, a.node_params.split(",")):
        k, _, v = item.partition("=")
        extra[k] = float(v) if "." in v or "e" in v else int(v)
    h = Harness(robot, base, node_params={**rest, **extra})
    seams = a.seams.split(",")
    episodes = [(lay, s) for lay in parse_range(a.layouts) for s in parse_range(a.seeds)]
    print(f"{a.robot}, {a.schedule}, layouts {a.layouts}, seeds {a.seeds}, {extra or ''}")
    print(f"{'mode':<21} {'failures':<16} {'lat':>4} {'seam':<9} {'success [95 %]':<22} {'seam jerk':>9} "
          f"{'/ ' + seams[0] + ' [95 %]':<22} {'between':>7} {'idle':>5} {'carried':>7} {'skipped':>7} {'supers':>6}")
    t0, dump = time.perf_counter(), []
    for mode in a.modes.split(","):
        for f in a.failures.split(";"):
            for lat in (float(x) for x in a.latencies.split(",")):
                sched = ChunkSchedule.parse(f"{a.schedule},latency={lat},jitter={a.jitter}")
                cell = {}
                for seam in seams:
                    cell[seam] = {(lay, s): h.run(EpisodeSpec(mode, lay, s, FailureModes.parse(f), a.max_steps, sched),
                                                  node_params={"chunk_seam": seam}).metrics
                                  for lay, s in episodes}
                    rows = cell[seam]
                    dump += [{"robot": a.robot, "mode": mode, "failures": f, "latency": lat, "seam": seam,
                              "layout": e[0], "seed": e[1], **{k: float(r.get(k, np.nan)) for k in KEYS}}
                             for e, r in rows.items()]
                    mean = lambda k: float(np.nanmean([r.get(k, np.nan) for r in rows.values()]))  # noqa: E731
                    ok = wilson([r["success"] for r in rows.values()])
                    ratio = seam_ratio(rows, cell[seams[0]]).fmt() if seam != seams[0] else "1"
                    print(f"{mode:<21} {f:<16} {lat:>4g} {seam:<9} {ok.fmt():<22} {mean('seam_jerk'):>9.1f} "
                          f"{ratio:<22} {mean('between_seam_jerk'):>7.1f} {mean('idle_time'):>5.2f} "
                          f"{mean('seams_carried'):>7.1f} {mean('skipped_late'):>7.1f} {mean('superseded'):>6.1f}",
                          flush=True)
    print(f"{len(dump)} episodes in {time.perf_counter() - t0:.0f} s")
    if a.json:
        Path(a.json).write_text(json.dumps(dump))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
