"""Per-step cost of the ActionGround core, against the Pinocchio floor.

For each robot (Piper, Panda) and mode, times ``ActionGroundCorrector.step``
over a scripted stream of states and actions, and, in the same run and on the
same configurations, the bare Pinocchio calls a step needs (mass matrix,
nonlinear effects, forward kinematics with the end-effector frame, frame
Jacobian). Prints p50 / p99 in microseconds and the ratio of each mode's p50
to the floor's p50. Timings on a shared machine are noisy: read the ratios,
which are measured in the same run.

Then, in a pass of its own (its timers cost about 0.1 us per stage, so it is not
the timed run above), each stage's share of a step per mode: the stages of
``ActionGroundCorrector.step`` (reading the scene, the configuration's terms:
kinematics, the damped factor and M(q) with the weights, the goal smoother,
Branch A, Branch B, the blend, the execution layer) and what is left (the step's
own input checks and bookkeeping), in percent of the summed step time over the
steps up to the 90th percentile (a load spike would otherwise decide the shares).

    python benchmarks/bench_core.py [--steps N] [--repeats R] [--json FILE]
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import sys
import time

import numpy as np
import pinocchio as pin

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from actionground_ros.core import (MODES, ActionGroundCorrector, CorrectorConfig,  # noqa: E402
                                   RobotModel, SceneState)


def _workload(robot: RobotModel, n: int, seed: int = 0):
    """n (action, scene) pairs: random in-envelope states, realistic actions."""
    rng = np.random.default_rng(seed)
    env = robot.envelope()
    qs = rng.uniform(env.lower, env.upper, size=(n, robot.n_arm))
    qds = rng.uniform(-0.5, 0.5, size=(n, robot.n_arm))
    taus = rng.uniform(-5, 5, size=(n, robot.n_arm))
    acts = np.concatenate([rng.uniform(-1, 1, size=(n, 6)), rng.choice([-1.0, 1.0], size=(n, 1))], axis=1)
    objs = rng.uniform([0.2, -0.2, 0.0], [0.5, 0.2, 0.05], size=(n, 3))
    tgts = rng.uniform([0.2, -0.2, 0.0], [0.5, 0.2, 0.02], size=(n, 3))
    scenes = [SceneState(q=qs[i], qd=qds[i], effort=taus[i], object_position=objs[i],
                         target_position=tgts[i], table_height=0.0, time=0.05 * i) for i in range(n)]
    return acts, scenes


def _percentiles(samples: list[float]) -> tuple[float, float]:
    a = np.asarray(samples) * 1e6
    return float(np.percentile(a, 50)), float(np.percentile(a, 99))


def bench_robot(robot: RobotModel, steps: int, repeats: int) -> dict:
    acts, scenes = _workload(robot, steps)
    model, data = robot.model, robot.model.createData()
    fid = robot.ee_frame_id
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    q_full = [np.concatenate([s.q, np.zeros(len(robot.gripper_q_index))]) for s in scenes]
    qd_full = [np.concatenate([s.qd, np.zeros(len(robot.gripper_q_index))]) for s in scenes]
    correctors = {m: ActionGroundCorrector(robot, CorrectorConfig(mode=m)) for m in MODES}
    times: dict[str, list[float]] = {k: [] for k in ("floor", "crba", "nle", "fk", "jacobian", *MODES)}
    perf = time.perf_counter
    gc.disable()
    try:
        for _ in range(repeats):
            # Interleave: every quantity sees the same machine noise.
            for i in range(steps):
                q, v = q_full[i], qd_full[i]
                t0 = perf()
                pin.crba(model, data, q)
                t1 = perf()
                pin.nonLinearEffects(model, data, q, v)
                t2 = perf()
                pin.forwardKinematics(model, data, q)
                pin.updateFramePlacement(model, data, fid)
                t3 = perf()
                pin.computeFrameJacobian(model, data, q, fid, lwa)
                t4 = perf()
                times["crba"].append(t1 - t0)
                times["nle"].append(t2 - t1)
                times["fk"].append(t3 - t2)
                times["jacobian"].append(t4 - t3)
                times["floor"].append(t4 - t0)
                for mode, corr in correctors.items():
                    t0 = perf()
                    corr.step(acts[i], scenes[i])
                    times[mode].append(perf() - t0)
    finally:
        gc.enable()
    floor_p50 = _percentiles(times["floor"])[0]
    out = {"robot": robot.name, "steps": steps * repeats}
    for k, v in times.items():
        p50, p99 = _percentiles(v)
        out[k] = {"p50_us": p50, "p99_us": p99, "ratio_to_floor": p50 / floor_p50}
    return out


#: (label, the corrector's attribute holding the stage, or the smoother's filter).
STAGES = (("read_scene", "_read_scene"), ("state_terms", "_compute_state_terms"), ("smoothing", None),
          ("branch_a", "_branch_a"), ("branch_b", "_branch_b"), ("blend", "_blend"), ("execute", "_execute"))


def stage_shares(robot: RobotModel, steps: int) -> dict:
    """Per mode, each stage's share of the step time [%] ("rest": the step's own work), over
    the steps up to the 90th percentile of the step time (a load spike on a shared machine
    would otherwise decide the shares), and the step's p50 with the timers on [us]."""
    acts, scenes = _workload(robot, steps, seed=1)
    perf = time.perf_counter
    labels = [label for label, _ in STAGES]
    out = {}
    for mode in MODES:
        corr = ActionGroundCorrector(robot, CorrectorConfig(mode=mode))
        spent = dict.fromkeys(labels, 0.0)

        def timed(label, fn):
            def wrapper(*args, **kwargs):
                t0 = perf()
                try:
                    return fn(*args, **kwargs)
                finally:
                    spent[label] += perf() - t0
            return wrapper

        for label, attr in STAGES:
            if attr is not None:
                setattr(corr, attr, timed(label, getattr(corr, attr)))  # the instance's shadows the method
            elif corr._smoother is not None:
                corr._smoother.filter = timed(label, corr._smoother.filter)
        rows = np.zeros((steps, len(labels) + 1))  # per step: each stage, then the whole step
        gc.disable()
        try:
            for i in range(steps):
                for label in labels:
                    spent[label] = 0.0
                t0 = perf()
                corr.step(acts[i], scenes[i])
                rows[i, -1] = perf() - t0
                rows[i, :-1] = [spent[label] for label in labels]
        finally:
            gc.enable()
        kept = rows[rows[:, -1] <= np.percentile(rows[:, -1], 90)]
        total = kept[:, -1].sum()
        shares = {label: 100.0 * kept[:, k].sum() / total for k, label in enumerate(labels)}
        shares["rest"] = 100.0 - sum(shares.values())
        shares["step_p50_us"] = 1e6 * float(np.median(rows[:, -1]))
        out[mode] = shares
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=2000, help="distinct states per repeat")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--robots", default="piper,panda")
    ap.add_argument("--json", help="also write the results to this file")
    args = ap.parse_args(argv)
    results = []
    for name in args.robots.split(","):
        robot = RobotModel.builtin(name)
        r = bench_robot(robot, args.steps, args.repeats)
        r["stage_share_percent"] = shares = stage_shares(robot, args.steps)
        results.append(r)
        print(f"\n{name}: {r['steps']} steps per quantity")
        print(f"  {'quantity':<22}{'p50 [us]':>10}{'p99 [us]':>10}{'p50 / floor':>13}")
        for k in ("crba", "nle", "fk", "jacobian", "floor", *MODES):
            row = r[k]
            print(f"  {k:<22}{row['p50_us']:>10.2f}{row['p99_us']:>10.2f}{row['ratio_to_floor']:>13.2f}")
        labels = [label for label, _ in STAGES] + ["rest"]
        print(f"\n  share of the step [%] ({args.steps} steps up to their p90, timers on)")
        print(f"  {'mode':<22}" + "".join(f"{label:>12}" for label in labels) + f"{'p50 [us]':>11}")
        for mode in MODES:
            row = shares[mode]
            print(f"  {mode:<22}" + "".join(f"{row[label]:>12.1f}" for label in labels)
                  + f"{row['step_p50_us']:>11.1f}")
    print("\nfloor = crba + nonLinearEffects + forwardKinematics/updateFramePlacement + computeFrameJacobian")
    print("bar (issue 21): every mode p50 <= 5 x floor; goal 3 x")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
