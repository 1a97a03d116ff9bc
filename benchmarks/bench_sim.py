"""Real-time factor of the sim-in-the-loop paths. Not a test: a benchmark.

* Fast harness (no DDS): simulated seconds per CPU second of this single-threaded
  process (= per core), over modes x layouts with the stand-in expert, and the
  share of it spent in the corrector.
* ROS path (mujoco_bridge, actionground_node, stand_in_policy as processes over DDS):
  the bridge paces physics at ``real_time_factor`` x wall time; for each requested
  factor this runs one episode per mode and reports the achieved factor (simulated
  seconds per wall second while the policy ran) and whether the episodes still
  succeeded, i.e. how far the nodes keep up on this machine.
* Cameras: CPU time of one rendered frame per camera (front, wrist) and image size,
  offscreen (``MUJOCO_GL=egl``, Mesa llvmpipe), against one robot period of physics;
  what ``mujoco_bridge camera_rate:=R`` costs: R x frames x that per simulated second.

Every process runs with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a
``ROS_DOMAIN_ID`` no other process here uses, unless one is set.

    python benchmarks/bench_sim.py [--robot piper] [--layouts 0-9] [--factors 1,2,4] [--skip-ros]
"""

from __future__ import annotations

import argparse
import io
import os
import sys
import tempfile
import time
from contextlib import redirect_stdout
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
if not os.environ.get("ROS_DOMAIN_ID"):
    from actionground_ros.processes import free_domain_id  # noqa: E402

    os.environ["ROS_DOMAIN_ID"] = str(free_domain_id())

from actionground_ros.sim.cameras import ensure_gl_backend  # noqa: E402

ensure_gl_backend()  # before mujoco is imported (the harness imports it)

from actionground_ros.core import MODES  # noqa: E402
from actionground_ros.core.params import build_from_params, load_params  # noqa: E402
from actionground_ros.paths import config_path  # noqa: E402
from actionground_ros.sim.harness import EpisodeSpec, Harness, parse_range  # noqa: E402
from actionground_ros.sim.policies import FailureModes  # noqa: E402


def bench_harness(robot_name: str, layouts: list[int], failures: FailureModes) -> dict:
    robot, base, _ = build_from_params(load_params(config_path(f"{robot_name}.yaml")))
    h = Harness(robot, base)
    h.run(EpisodeSpec("baseline", 0, 0, failures, 40))  # warm-up
    out = {}
    for mode in MODES:
        cpu0, wall0 = time.process_time(), time.perf_counter()
        logs = [h.run(EpisodeSpec(mode, lay, lay, failures, 300)) for lay in layouts]
        cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
        sim = sum(g.steps for g in logs) * h.policy_period
        corrector = sum(float(np.sum(g.overhead_us)) for g in logs) * 1e-6
        out[mode] = dict(episodes=len(logs), sim_s=sim, cpu_s=cpu, rtf_per_core=sim / cpu, rtf_wall=sim / wall,
                         corrector_share=corrector / wall, success=float(np.mean([g.success for g in logs])))
    return out


def bench_ros(robot_name: str, factor: float, failures: str) -> dict:
    from actionground_ros import sim_demo

    with tempfile.TemporaryDirectory() as tmp, redirect_stdout(io.StringIO()):
        code = sim_demo.main(["--robot", robot_name, "--episodes", "1", "--layouts", "2", "--failures", failures,
                              "--no-record", "--real-time-factor", str(factor), "--out", tmp])
        import json

        summary = json.loads((Path(tmp) / "summary.json").read_text()) if code == 0 else {"episodes": []}
    eps = summary["episodes"]
    return dict(requested=factor, episodes=len(eps),
                achieved=[round(e["metrics"].get("real_time_factor", float("nan")), 3) for e in eps],
                success=[e["success"] for e in eps])


def bench_cameras(robot_name: str, sizes=((128, 96), (224, 224), (640, 480)), frames: int = 30) -> list[dict]:
    """Mean wall and CPU time [ms] of one frame per camera and size (the arm moving between
    frames, so nothing is cached), and of one robot period of physics for comparison."""
    from actionground_ros.core import RobotModel
    from actionground_ros.sim.cameras import CameraRig
    from actionground_ros.sim.scene import PickPlaceSim

    sim = PickPlaceSim(RobotModel.builtin(robot_name))
    sim.reset(2, 0)
    period = 1.0 / sim.robot.control_rate_hz
    t0 = time.process_time()
    for _ in range(200):
        sim.step(period)
    physics_ms = (time.process_time() - t0) / 200 * 1e3
    rows = []
    for w, h in sizes:
        rig = CameraRig(sim, ("front", "wrist"), w, h)
        q = rig.snapshot(sim)
        for cam in ("front", "wrist"):
            rig.render(q, [cam])  # warm-up (context, textures)
            wall0, cpu0 = time.perf_counter(), time.process_time()
            for k in range(frames):
                q[0] = 0.3 * np.sin(0.2 * k)
                rig.render(q, [cam])
            rows.append(dict(camera=cam, size=f"{w}x{h}", wall_ms=(time.perf_counter() - wall0) / frames * 1e3,
                             cpu_ms=(time.process_time() - cpu0) / frames * 1e3, physics_period_ms=physics_ms))
        rig.close()
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robot", default="piper", choices=("piper", "panda"))
    ap.add_argument("--layouts", default="0-9")
    ap.add_argument("--failures", default="noise=0.2")
    ap.add_argument("--factors", default="1,2,4", help="real-time factors to try on the ROS path")
    ap.add_argument("--skip-ros", action="store_true")
    ap.add_argument("--skip-cameras", action="store_true")
    args = ap.parse_args(argv)
    failures = FailureModes.parse(args.failures)
    print(f"fast harness, {args.robot}, layouts {args.layouts}, policy [{failures.label}] (one process, one core):")
    print(f"  {'mode':<16}{'episodes':>9}{'sim [s]':>9}{'cpu [s]':>9}{'RTF/core':>10}{'corrector':>11}{'success':>9}")
    for mode, r in bench_harness(args.robot, parse_range(args.layouts), failures).items():
        print(f"  {mode:<16}{r['episodes']:>9}{r['sim_s']:>9.1f}{r['cpu_s']:>9.2f}{r['rtf_per_core']:>10.1f}"
              f"{100 * r['corrector_share']:>10.0f}%{r['success']:>9.2f}")
    if not args.skip_cameras:
        rows = bench_cameras(args.robot)
        print(f"camera rendering, {args.robot}, MUJOCO_GL={os.environ['MUJOCO_GL']} (CPU); one robot period of physics "
              f"{rows[0]['physics_period_ms']:.2f} ms CPU:")
        print(f"  {'camera':<8}{'size':>10}{'wall [ms]':>11}{'cpu [ms]':>10}")
        for r in rows:
            print(f"  {r['camera']:<8}{r['size']:>10}{r['wall_ms']:>11.2f}{r['cpu_ms']:>10.2f}")
    if not args.skip_ros:
        print(f"ROS path (3 node processes over DDS + this runner, {os.cpu_count()} cores), one episode per mode:")
        for f in (float(x) for x in args.factors.split(",")):
            r = bench_ros(args.robot, f, args.failures)
            print(f"  requested x{f:<5g} achieved {r['achieved']}  success {r['success']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
