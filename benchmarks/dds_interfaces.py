"""Issue 18: every action interface in every mode over DDS, on both robots.

The three sim-in-the-loop nodes (mujoco_bridge, actionground_node, stand_in_policy) run as
processes, as ``scripts/demo`` starts them (``sim_demo.RosRunner``); between episodes the
stand-in and the node are switched to the next interface (``RosRunner.set_action_interface``)
and the node to the next mode. Each (robot, interface, mode) runs the same episodes
(``--layouts`` x ``--seeds``, clean expert); a row reports success k/n, the mean steps to the
end, and the node's counters of rejected actions (wrong size, rejected) summed over them.

    PYTHONPATH=. ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST python benchmarks/dds_interfaces.py \\
        [--robots piper,panda] [--layouts 2] [--seeds 0] [--panda-rtf 0.25]

The test suite runs a part of this matrix (test_sim_e2e.DDS_INTERFACES); this is the whole.
Exit status 1 when an episode fails or an action was rejected. The joint watchdogs are relaxed
as in the tests (a stall of a loaded machine is a correct fault, not the interface's).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

from actionground_ros.core.config import MODES  # noqa: E402
from actionground_ros.sim.harness import EpisodeSpec, parse_range  # noqa: E402
from actionground_ros.sim.policies import FailureModes  # noqa: E402

#: (interface, rotation_format): each layout the node reads (ee_absolute in each rotation layout).
INTERFACES = [("ee_delta_normalized", "rotvec"), ("ee_delta", "rotvec"), ("ee_absolute", "rotvec"),
              ("ee_absolute", "rpy"), ("ee_absolute", "quaternion"), ("joint_absolute", "rotvec"),
              ("joint_velocity", "rotvec")]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", default="piper,panda")
    ap.add_argument("--layouts", default="2")
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--max-steps", type=int, default=300)
    ap.add_argument("--panda-rtf", type=float, default=0.25,
                    help="the Panda's real-time factor (its bridge and node stream at 1 kHz)")
    args = ap.parse_args(argv)
    if not os.environ.get("ROS_DOMAIN_ID"):
        from actionground_ros.processes import free_domain_id
        os.environ["ROS_DOMAIN_ID"] = str(free_domain_id())
    from actionground_ros.sim_demo import RosRunner
    from actionground_ros.sim_demo.runner import lenient_params_file

    layouts, seeds = parse_range(args.layouts), parse_range(args.seeds)
    rows, bad = [], 0
    with tempfile.TemporaryDirectory() as tmp:
        for robot_name in args.robots.split(","):
            folder = Path(tmp) / robot_name
            folder.mkdir()
            runner = RosRunner(robot_name, lenient_params_file(folder, robot_name), folder / "run", FailureModes(),
                               record=False, real_time_factor=args.panda_rtf if robot_name == "panda" else 1.0)
            runner.start()
            try:
                for interface, fmt in INTERFACES:
                    runner.set_action_interface(interface, fmt)
                    for mode in MODES:
                        ok, steps, rtf, t0 = 0, [], [], time.monotonic()
                        before = runner.node_counters()
                        for layout in layouts:
                            for seed in seeds:
                                log = runner.run(EpisodeSpec(mode, layout, seed, FailureModes(),
                                                             max_steps=args.max_steps), record=False)
                                ok += bool(log.success)
                                steps.append(log.steps)
                                rtf.append(log.metrics.get("real_time_factor", float("nan")))
                        after = runner.node_counters()
                        rejected = sum(after.get(k, 0.0) - before.get(k, 0.0)
                                       for k in ("rejected.wrong_size", "rejected.rejected_action"))
                        n = len(layouts) * len(seeds)
                        bad += (ok < n) + (rejected > 0)
                        rows.append((robot_name, interface, fmt, mode, f"{ok}/{n}", sum(steps) / n, int(rejected),
                                     min(rtf), time.monotonic() - t0))
                        print(f"{robot_name:6s} {interface:20s} {fmt:10s} {mode:22s} success {ok}/{n}  "
                              f"steps {sum(steps) / n:6.1f}  rejected {int(rejected)}  real-time factor >= {min(rtf):.2f}  "
                              f"({rows[-1][-1]:.0f} s)",
                              flush=True)
            finally:
                runner.close()
    print("\n| robot | interface | rotation | mode | success | steps | rejected | real-time factor (min) |\n"
          "|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2] if r[1] == 'ee_absolute' else '-'} | {r[3]} | {r[4]} | {r[5]:.0f} | {r[6]} "
              f"| {r[7]:.2f} |")
    print(f"\n{len(rows)} cells, {bad} with a failure or a rejection")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
