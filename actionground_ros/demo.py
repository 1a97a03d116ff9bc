"""Core demo: one scripted pick-and-place episode per mode, no ROS, no MuJoCo.

It exercises the whole core loop the nodes will run: a stand-in policy (a
scripted expert with optional Gaussian XY noise, clearly *not* a VLA) emits
7-D delta end-effector actions at the policy rate; the corrector refines each
one; the joint command streamer turns the joint targets into limit-safe
commands at the robot rate; a kinematic toy world tracks the commands
exactly, reports the joint effort a perfectly tracking arm would need
(inverse dynamics of the commanded motion), and moves the object with the
gripper once grasped. It prints per-step diagnostics and, per mode, the four
metrics and the per-step overhead.

This is a stand-in for the sim-in-the-loop demo (MuJoCo bridge, separate ROS
nodes over DDS), which replaces it as the main job.

    python -m actionground_ros.demo [--robot piper|panda] [--noise 0.2] [--every 5]
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from typing import Optional

import numpy as np

from .core import (MODES, ActionGroundCorrector, CorrectorConfig, DynamicsOracle, EpisodeMetrics,
                   JointCommandStreamer, RobotModel, SceneState, describe_changes)
from .core.ik import solve_ik
from .core.params import build_from_params, load_params
from .paths import config_path
from .sim.policies import FailureModes, ScriptedExpert

#: Object centre height above its support [m] (a 35 mm cube, as in the MuJoCo scene).
OBJECT_HALF_HEIGHT = 0.0175
#: Start pose, object (centre) and target (top surface) in the base frame, table top at z = 0.
LAYOUTS = {
    "piper": dict(q0=[0.0, 1.3, -0.9, 0.0, 1.0, 0.0], obj=(0.30, 0.08, OBJECT_HALF_HEIGHT), tgt=(0.24, -0.12, 0.0)),
    "panda": dict(q0=None, obj=(0.50, 0.10, OBJECT_HALF_HEIGHT), tgt=(0.42, -0.15, 0.0)),
}
GRASP_TOLERANCE = 0.025  # [m] TCP-to-grasp-point distance within which closing grasps


class KinematicWorld:
    """Toy world: perfect joint tracking, a point object carried when grasped."""

    def __init__(self, robot: RobotModel, q0: np.ndarray, obj, tgt, grasp_offset=(0.0, 0.0, 0.0)):
        self.robot = robot
        self.oracle = DynamicsOracle(robot)
        self.q = np.array(q0, dtype=float)
        self.qd = np.zeros(robot.n_arm)
        self.effort = np.zeros(robot.n_arm)
        self.obj = np.array(obj, dtype=float)
        self.tgt = np.array(tgt, dtype=float)
        self.grasp_offset = np.array(grasp_offset, dtype=float)  # TCP relative to the object centre when held
        self.finger = robot.gripper_range[1] if robot.gripper_range else 0.0
        self.grasped = False
        self.time = 0.0
        self._q_full = robot.neutral_q()

    def tcp(self) -> np.ndarray:
        self._q_full[self.robot.arm_q_index] = self.q
        return self.oracle.fk(self._q_full).translation.copy()

    def scene(self) -> SceneState:
        return SceneState(q=self.q.copy(), qd=self.qd.copy(), effort=self.effort.copy(),
                          object_position=self.obj.copy(), target_position=self.tgt.copy(),
                          table_height=0.0, time=self.time)

    def apply(self, q_cmd: np.ndarray, dt: float, finger: Optional[float]) -> None:
        qd = (q_cmd - self.q) / dt
        qdd = (qd - self.qd) / dt
        q_full = self._q_full
        q_full[self.robot.arm_q_index] = q_cmd
        v = np.zeros(self.robot.model.nv)
        a = np.zeros(self.robot.model.nv)
        v[self.robot.arm_q_index], a[self.robot.arm_q_index] = qd, qdd
        self.effort = self.oracle.inverse_dynamics(q_full, v, a)[self.robot.arm_q_index]
        self.q, self.qd = q_cmd, qd
        self.time += dt
        if finger is not None:
            self.finger = finger
        tcp = self.tcp()
        closed = self.robot.gripper_range is None or abs(self.finger - self.robot.gripper_range[0]) < 0.4 * abs(
            self.robot.gripper_range[1] - self.robot.gripper_range[0])
        if self.grasped and not closed:
            self.grasped = False
            on_target = np.hypot(*(self.obj[:2] - self.tgt[:2])) < 0.06
            self.obj[2] = (self.tgt[2] if on_target else 0.0) + OBJECT_HALF_HEIGHT
        elif not self.grasped and closed:
            if np.linalg.norm(tcp - (self.obj + self.grasp_offset)) < GRASP_TOLERANCE:
                self.grasped = True
        if self.grasped:
            self.obj = tcp - self.grasp_offset


@dataclass
class EpisodeResult:
    mode: str
    metrics: EpisodeMetrics
    steps: int
    overhead_us: np.ndarray
    final_distance: float


def start_pose(robot: RobotModel, layout: dict) -> np.ndarray:
    """Arm start configuration [rad]: the layout's, or a gripper-down pose by IK."""
    if layout["q0"] is not None:
        return np.array(layout["q0"], dtype=float)
    env = robot.envelope()
    oracle = DynamicsOracle(robot)
    goal = np.array(layout["obj"]) + (0.0, 0.0, 0.15)
    q = solve_ik(oracle, robot.neutral_q(), goal, np.diag([1.0, -1.0, -1.0]), iterations=500,
                 bounds=(env.lower, env.upper))
    return q[robot.arm_q_index]


def run_episode(robot: RobotModel, base: CorrectorConfig, mode: str, noise: float, seed: int,
                max_steps: int, every: int, out=None) -> EpisodeResult:
    out = out or sys.stdout
    layout = LAYOUTS[robot.name]
    config = base.replace(mode=mode)
    corrector = ActionGroundCorrector(robot, config)
    period = 1.0 / robot.control_rate_hz
    policy_dt = config.action.policy_period
    ticks = max(1, round(policy_dt / period))
    streamer = JointCommandStreamer(corrector.envelope, period)
    # The grasp point is the one the corrector's grasp guidance uses (one convention for both).
    grasp = np.array(config.correction.grasp_waypoint_offset)
    world = KinematicWorld(robot, start_pose(robot, layout), layout["obj"], layout["tgt"], grasp)
    expert = ScriptedExpert(config.action.position_scale, FailureModes(noise=noise), seed=seed,
                            grasp_offset=grasp, place_height=OBJECT_HALF_HEIGHT + 0.005)
    corrector.reset()
    world.apply(streamer.reset(world.q), period, None)  # first command = measured position
    ee_track, overhead = [], []
    steps = max_steps
    for k in range(max_steps):
        scene = world.scene()
        a_raw = expert.act(world.tcp(), world.obj, world.tgt)
        t0 = time.perf_counter()
        res = corrector.step(a_raw, scene)
        overhead.append((time.perf_counter() - t0) * 1e6)
        if res.joint_target is not None:
            streamer.set_target(res.joint_target, policy_dt)
        for _ in range(ticks):
            world.apply(streamer.step(), period, res.gripper_target)
        ee_track.append(world.tcp())  # sampled at the policy rate, as the paper's 20 Hz loop
        d = res.diagnostics
        if every and k % every == 0 and d is not None:
            r = f"{d.residual_norm:8.2f}" if d.residual_norm is not None else "       -"
            w = f"{int(np.argmax(d.weights))}:{d.weights.max():.2f}" if d.weights is not None else "   -  "
            print(f"  {mode:<16} step {k:3d}  {d.phase.name.lower():<9}  |r_EL| {r} N m  w_max {w}  "
                  f"a-a_raw {np.abs(res.action - a_raw).max():.4f}  {overhead[-1]:6.1f} us  "
                  f"{','.join(describe_changes(d.changes)) or '-'}", file=out)
        if expert.stage >= 7 and not world.grasped:
            steps = k + 1
            break
    metrics = EpisodeMetrics.from_episode(np.array(ee_track), policy_dt, world.obj, world.tgt, steps, max_steps)
    return EpisodeResult(mode, metrics, steps, np.array(overhead), float(np.hypot(*(world.obj[:2] - world.tgt[:2]))))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robot", default="piper", choices=sorted(LAYOUTS))
    ap.add_argument("--config", help="params file (default: config/<robot>.yaml of this package)")
    ap.add_argument("--modes", default=",".join(MODES), help="comma-separated subset of " + ",".join(MODES))
    ap.add_argument("--noise", type=float, default=0.2, help="Gaussian XY action noise, fraction of the action scale")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--max-steps", type=int, default=150)
    ap.add_argument("--every", type=int, default=10, help="print diagnostics every N policy steps (0: none)")
    args = ap.parse_args(argv)
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    bad = [m for m in modes if m not in MODES]
    if bad:
        ap.error(f"--modes: unknown {bad}; choose from {list(MODES)}")
    path = args.config or config_path(f"{args.robot}.yaml")
    robot, base, _ = build_from_params(load_params(path))
    if robot.name not in LAYOUTS:
        ap.error(f"the demo has layouts for {sorted(LAYOUTS)}, not {robot.name!r}")
    print(f"ActionGround core demo: {robot.name} ({path}), {len(modes)} mode(s), stand-in scripted "
          f"expert (not a VLA) with XY noise {args.noise}, seed {args.seed}")
    results = [run_episode(robot, base, m, args.noise, args.seed, args.max_steps, args.every) for m in modes]
    print(f"\n{'mode':<16}{'success':>8}{'stability':>10}{'precision':>10}{'efficiency':>11}"
          f"{'steps':>6}{'d_xy [mm]':>10}{'p50 [us]':>10}{'p99 [us]':>10}")
    for r in results:
        m = r.metrics
        print(f"{r.mode:<16}{str(m.success):>8}{m.stability:>10.3f}{m.precision:>10.3f}{m.efficiency:>11.3f}"
              f"{r.steps:>6}{1e3 * r.final_distance:>10.1f}{np.percentile(r.overhead_us, 50):>10.1f}"
              f"{np.percentile(r.overhead_us, 99):>10.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
