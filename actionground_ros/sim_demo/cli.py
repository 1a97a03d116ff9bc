"""The demo's command line: episodes through the ROS runner (or the in-process harness), then the report."""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Optional, Sequence

from ..core import MODES
from ..core.params import build_from_params, load_params
from ..paths import config_path
from ..sim.episode import EpisodeLog
from ..sim.harness import EpisodeSpec, Harness, parse_range
from ..sim.learned import VARIANTS
from ..sim.policies import FailureModes
from .runner import RosRunner


def _progress(log: EpisodeLog, i: int, n: int, wall: float) -> None:
    m = log.metrics
    print(f"  [{i:2d}/{n}] {log.mode:<16} T{log.layout} seed {log.seed}  "
          f"{'success' if log.success else 'FAIL   '}  steps {log.steps:3d}  "
          f"stability {m['stability']:.3f}  precision {m['precision']:.3f}  ({wall:.1f} s)", flush=True)


def main(argv: Optional[Sequence[str]] = None) -> int:
    prog = "python -m actionground_ros.sim_demo" if sys.argv[0].endswith("__main__.py") else None
    ap = argparse.ArgumentParser(prog=prog, description=sys.modules[__package__].__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robot", default="piper", choices=("piper", "panda"))
    ap.add_argument("--config", help="params file of actionground_node (default: config/<robot>.yaml)")
    ap.add_argument("--modes", default=",".join(MODES), help="comma-separated subset of " + ",".join(MODES))
    ap.add_argument("--episodes", type=int, default=3, help="episodes per mode (layout and seed vary)")
    ap.add_argument("--layouts", default="0,4,9", help='layouts cycled through, e.g. "0-9"')
    ap.add_argument("--failures", default="noise=0.2",
                    help='stand-in policy failure modes: "none", "noise=0.3", "placement_bias=0.03:0", '
                         '"grasp_drift=0.002:0", "premature_close=0.03", "overshoot", comma-separated')
    ap.add_argument("--seed", type=int, default=0, help="first seed (episode i uses seed + i)")
    ap.add_argument("--max-steps", type=int, default=300, help="policy steps per episode at most")
    ap.add_argument("--out", default="sim_demo_results", help="output folder (plots, bags, summary.json, logs)")
    ap.add_argument("--fast", action="store_true", help="run the in-process harness (no DDS) instead")
    ap.add_argument("--no-record", action="store_true", help="do not write the MCAP recordings")
    ap.add_argument("--real-time-factor", type=float, default=1.0,
                    help="simulated seconds per wall second of the bridge (the nodes must keep up)")
    ap.add_argument("--domain-id", type=int, help="ROS_DOMAIN_ID (default: the environment's, else one no other process here uses)")
    ap.add_argument("--policy", metavar="learned|learned_chunk|ws://HOST:PORT",
                    help="learned / learned_chunk: the learned stand-in (a behaviour-cloning MLP trained on the "
                         "scripted expert, single step or 16-step chunks, NOT a VLA) instead of the expert; "
                         "ws://HOST:PORT: a policy server (openpi's websocket protocol) instead of the stand-in: "
                         "policy_client sends it the bridge's camera images and the end-effector state")
    ap.add_argument("--prompt", default=None, help="with --policy: the language instruction (default: policy_client's)")
    ap.add_argument("--camera-rate", type=float, default=20.0,
                    help="with --policy: camera images per simulated second (default 20 = the policy rate)")
    ap.add_argument("--network", action="store_true",
                    help="keep the environment's ROS_AUTOMATIC_DISCOVERY_RANGE (default: LOCALHOST, nothing leaves the machine)")
    args = ap.parse_args(argv)
    if not args.network:
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    if args.domain_id is not None:
        os.environ["ROS_DOMAIN_ID"] = str(args.domain_id)
    elif not os.environ.get("ROS_DOMAIN_ID"):
        from actionground_ros.processes import free_domain_id

        # A domain of its own, so the demo never talks to a robot on the default domain 0
        # nor to another run on this machine.
        os.environ["ROS_DOMAIN_ID"] = str(free_domain_id())
    if not 0 < args.real_time_factor <= 10:
        ap.error("--real-time-factor must be in (0, 10]")
    stand_in = args.policy if args.policy in VARIANTS else "expert"
    if stand_in != "expert":
        args.policy = None  # the stand-in node, running the learned policy
    if args.policy and not args.policy.startswith(("ws://", "wss://")):
        ap.error(f"--policy {args.policy!r}: give learned, learned_chunk or a server as ws://HOST:PORT")
    if stand_in == "learned_chunk" and not args.fast and args.config is not None:
        # The node would refuse it at start-up (its chunk's later steps cannot be converted now).
        if load_params(args.config).get("action.interface", "ee_delta_normalized") != "ee_delta_normalized":
            ap.error("--policy learned_chunk publishes ee_delta_normalized chunks: use a config with that "
                     "action.interface (or --policy learned)")
    if args.policy and args.fast:
        ap.error("--policy runs over DDS (policy_client); it cannot be combined with --fast")
    if not 0 < args.camera_rate <= 60:
        ap.error("--camera-rate must be in (0, 60]")
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    bad = [m for m in modes if m not in MODES]
    if bad:
        ap.error(f"--modes: unknown {bad}; choose from {list(MODES)}")
    try:
        failures = FailureModes.parse(args.failures)
    except ValueError as exc:
        ap.error(f"--failures: {exc}")
    layouts = parse_range(args.layouts)
    params_file = args.config or str(config_path(f"{args.robot}.yaml"))
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    specs = [EpisodeSpec(mode, layouts[i % len(layouts)], args.seed + i, failures, args.max_steps,
                         policy=stand_in)
             for mode in modes for i in range(args.episodes)]
    path = ("in-process harness (no DDS)" if args.fast else
            f"3 ROS 2 nodes over DDS (bridge, actionground_node, policy; domain {os.environ['ROS_DOMAIN_ID']}, "
            f"discovery {os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE', 'SUBNET')})")
    who = (f"policy server {args.policy} through policy_client (camera images at {args.camera_rate:g} Hz)"
           if args.policy else f"stand-in policy (NOT a VLA): "
           + (f"scripted expert [{failures.label}]" if stand_in == "expert" else
              f"{stand_in} (behaviour clone of the expert) [failures {failures.spec}]"))
    print(f"ActionGround sim-in-the-loop: {args.robot}, {path}; {who}; {len(modes)} mode(s) x {args.episodes} "
          f"episode(s); output {out}", flush=True)
    logs: list[EpisodeLog] = []
    t0 = time.perf_counter()
    runner = None
    try:
        if args.fast:
            robot, base, _ = build_from_params(load_params(params_file))
            h = Harness(robot, base)
            for i, spec in enumerate(specs, 1):
                t = time.perf_counter()
                logs.append(h.run(spec))
                _progress(logs[-1], i, len(specs), time.perf_counter() - t)
        else:
            runner = RosRunner(args.robot, params_file, out, failures, record=not args.no_record,
                               real_time_factor=args.real_time_factor, policy_uri=args.policy,
                               prompt=args.prompt, camera_rate=args.camera_rate, stand_in=stand_in)
            print(f"  starting mujoco_bridge, actionground_node, {runner.policy_node} ...", flush=True)
            runner.start()
            recorded: set[str] = set()
            for i, spec in enumerate(specs, 1):
                t = time.perf_counter()
                logs.append(runner.run(spec, record=not args.no_record and spec.mode not in recorded))
                recorded.add(spec.mode)
                _progress(logs[-1], i, len(specs), time.perf_counter() - t)
    except KeyboardInterrupt:
        print("interrupted: reporting the episodes run so far", file=sys.stderr)
    finally:
        counters = runner.node_counters() if runner is not None else {}
        if runner is not None:
            runner.close()
    if not logs:
        print("no episode completed", file=sys.stderr)
        return 1
    from ..sim import report

    rows = report.summarize(logs)
    print()
    print(report.format_table(rows))
    wall = time.perf_counter() - t0
    sim_time = sum(g.steps for g in logs) * logs[0].policy_period
    print(f"\n{len(logs)} episodes, {sim_time:.1f} s simulated in {wall:.1f} s wall")
    if counters:
        keys = ("actions_received", "actions_executed", "actions_superseded", "actions_rejected", "actions_pending")
        print("actionground_node counters: " + ", ".join(f"{k.replace('actions_', '')} {int(counters[k])}"
                                                        for k in keys if isinstance(counters.get(k), float)))
        reasons = {k: int(v) for k, v in counters.items() if k.startswith("rejected.") and isinstance(v, float) and v}
        if reasons:
            print("  rejected by reason: " + ", ".join(f"{k[9:]} {v}" for k, v in sorted(reasons.items())))
    plots = report.write_plots(logs, out)
    report.write_summary_json(rows, logs, out / "summary.json")
    bags = sorted({g.metrics["bag"] for g in logs if "bag" in g.metrics})
    print(f"plots: {', '.join(str(p.relative_to(out)) for p in plots)}  (in {out})")
    if bags:
        print(f"recordings (rosbag2, MCAP): {', '.join(str(Path(b).relative_to(out)) for b in bags)}")
    print(f"summary: {out / 'summary.json'}")
    return 0
