"""A/B of ActionGroundCorrector.step: the core of a git revision (A) against this tree's (B).

Not a test: a benchmark for a change meant to make the step faster. Both cores are imported
into one process (A's ``actionground_ros/core`` is extracted with ``git show`` into a
temporary package), and every step of bench_core's workload runs on A and then on B, so
that machine load from other processes hits both alike (on a shared machine absolute
timings drift by 2x within a minute; the ratio of the same run does not). Prints per robot
and mode the p50 of each and the median, min and max over the repeats of p50(B) / p50(A).

    python benchmarks/bench_ab.py REV [--steps N] [--repeats R] [--robots piper,panda] [--modes ...]

Whether B's results equal A's is test/core/test_corrector_corpus.py's question, not this one's.
"""

from __future__ import annotations

import argparse
import gc
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from bench_core import _workload  # noqa: E402

import actionground_ros.core as core_b  # noqa: E402


def _import_core(rev: str, where: str):
    """The core package of git revision ``rev``, as the top-level package ``agref_core``
    (its imports are relative, so it imports as it is)."""
    files = subprocess.check_output(["git", "-C", ROOT, "ls-tree", "-r", "--name-only", rev,
                                     "actionground_ros/core"], text=True).split()
    if not files:
        raise SystemExit(f"{rev}: no actionground_ros/core")
    for f in files:
        out = os.path.join(where, "agref_core", os.path.relpath(f, "actionground_ros/core"))
        os.makedirs(os.path.dirname(out), exist_ok=True)
        with open(out, "wb") as fh:
            fh.write(subprocess.check_output(["git", "-C", ROOT, "show", f"{rev}:{f}"]))
    sys.path.insert(0, where)
    import agref_core
    return agref_core


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("rev", help="git revision of A (e.g. main, HEAD~1)")
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--robots", default="piper,panda")
    ap.add_argument("--modes", default=",".join(core_b.MODES))
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        core_a = _import_core(args.rev, tmp)
        perf = time.perf_counter
        print(f"A = {args.rev}, B = this tree; {args.repeats} x {args.steps} steps, interleaved step by step")
        for name in args.robots.split(","):
            robot_a, robot_b = core_a.RobotModel.builtin(name), core_b.RobotModel.builtin(name)
            acts, scenes = _workload(robot_b, args.steps)
            scenes_a = [core_a.SceneState(q=s.q, qd=s.qd, effort=s.effort, object_position=s.object_position,
                                          target_position=s.target_position, table_height=s.table_height,
                                          time=s.time) for s in scenes]
            for mode in args.modes.split(","):
                ca = core_a.ActionGroundCorrector(robot_a, core_a.CorrectorConfig(mode=mode))
                cb = core_b.ActionGroundCorrector(robot_b, core_b.CorrectorConfig(mode=mode))
                p50_a, p50_b = [], []
                gc.disable()
                try:
                    for _ in range(args.repeats):
                        ta, tb = [], []
                        for i in range(args.steps):
                            t0 = perf()
                            ca.step(acts[i], scenes_a[i])
                            t1 = perf()
                            cb.step(acts[i], scenes[i])
                            t2 = perf()
                            ta.append(t1 - t0)
                            tb.append(t2 - t1)
                        p50_a.append(float(np.median(ta)) * 1e6)
                        p50_b.append(float(np.median(tb)) * 1e6)
                finally:
                    gc.enable()
                r = np.array(p50_b) / np.array(p50_a)
                print(f"  {name:<6}{mode:<24}A p50 {np.median(p50_a):7.2f} us   B p50 {np.median(p50_b):7.2f} us   "
                      f"B/A {np.median(r):.3f} (min {r.min():.3f}, max {r.max():.3f})", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
