"""LIBERO-Spatial in-process harness: LIBERO's simulator, the stand-in policy and the corrector in lockstep.

It fills the same :class:`~actionground_ros.sim.episode.EpisodeLog` as the harness of our own
scene (``sim.harness.Harness.run``), so the evaluation treats both sims alike::

    every policy period (20 Hz; LIBERO's control_timestep 0.05 s):
        state  = scene.joint_state(), bowl, plate  (robot base frame)
        a_raw  = policy.act(tcp, bowl, target)     # LiberoExpert: ScriptedExpert on the bowl rim
        result = corrector.step(a_raw, state)      # ActionGroundCorrector, Panda, env's armature
        env.step(result.action)                    # OSC_POSE executes the refined delta action

LIBERO's OSC_POSE controller executes delta actions itself, so the corrector's joint target (and
the joint command streamer of our scene) is not used; a hold status sends zero motion with the
last gripper command.

Episode spec: ``layout`` = task index 0-9, ``seed`` = index of the benchmark's official init
state (also the seed of the fixture placement and of the policy noise). Success: LIBERO's goal
``(On akita_black_bowl_1 plate_1)`` with the bowl released, held for
``sim.episode.SUCCESS_HOLD_TIME`` (LIBERO's own check also fires while the bowl is still in
the hand; it is kept as the metric ``libero_success``).

    python -m actionground_ros.libero --tasks 0-9 --seeds 0-2 --modes baseline,actionground_el --failures noise=0.2
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Iterable, Optional, Sequence

import numpy as np
import pinocchio as pin

from ..core import MODES, ActionGroundCorrector, CorrectorConfig, RobotModel, SceneState, StepStatus
from ..sim.episode import EpisodeLog, EpisodeRecorder
from ..sim.episode import EpisodeJudge
from ..sim.harness import EpisodeSpec, finish_log, parse_range, sweep
from ..sim.policies import FailureModes
from .env import BASE_POSITION, BOWL, TABLE_TOP_Z, LiberoScene
from .policy import RIM_HEIGHT, LiberoExpert, lift_height, rim_side

#: Height of the bowl's body origin above the plate's when it rests on the plate [m]
#: (measured: the origin is near the bowl's bottom, the plate's near its base).
PLATE_REST_DZ = 0.008
#: The robot name episode logs carry (our scene's Panda logs "panda").
ROBOT_NAME = "libero_panda"
#: Largest distance [m] between the env's grip site and the corrector's end-effector frame
#: accepted at the start of an episode; more means the joint mapping or the model is wrong.
MAX_TCP_OFFSET = 0.02


def libero_panda(armature: dict[str, float]) -> RobotModel:
    """The corrector's Panda with the armature of LIBERO's own MuJoCo model.

    Args:
        armature: ``{robot0_joint<i>: dof_armature}`` as :meth:`LiberoScene.arm_armature`
            gives (robosuite names; mapped to ``panda_joint<i>``).
    """
    mapping = {}
    for name, value in armature.items():
        if not name.startswith("robot0_joint"):
            raise ValueError(f"armature: {name!r} is not a LIBERO arm joint (robot0_joint1..7)")
        mapping["panda_joint" + name[len("robot0_joint"):]] = value
    return RobotModel.panda(armature=mapping)


class LiberoHarness:
    """Runs LIBERO-Spatial episodes in-process.

    Args:
        config: Corrector configuration (its ``mode`` is overridden per episode, and
            ``correction.grasp_waypoint_offset`` by the rim grasp point of the episode).
            ``action.position_scale`` / ``rotation_scale`` / ``policy_period`` must be LIBERO's
            (0.05 m, 0.5 rad, 0.05 s): the controller executes the actions at that scale.
        robot: The corrector's robot model; default the Panda with the environment's own
            armature (:func:`libero_panda`), built with the first scene.
        cameras: Render the two cameras (slow); default off.
    """

    def __init__(self, config: CorrectorConfig, robot: Optional[RobotModel] = None, cameras: bool = False):
        self.config = config
        self.robot = robot
        self.cameras = cameras
        self.policy_period = config.action.policy_period
        self._scene: Optional[LiberoScene] = None
        #: The first observation of the last episode (LIBERO's obs dict, copied): pairing checks.
        self.first_observation: Optional[dict] = None
        #: Last episode's grip-site offset from the corrector's end-effector frame [m] (3,), base frame.
        self.tcp_offset: Optional[np.ndarray] = None

    def scene(self, task: int) -> LiberoScene:
        """The scene of ``task`` (one is kept; building one takes ~0.5-1 s)."""
        if self._scene is None or self._scene.task != task:
            if self._scene is not None:
                self._scene.close()
            self._scene = LiberoScene(task, cameras=self.cameras)
            if self.robot is None:
                self.robot = libero_panda(self._scene.arm_armature())
        return self._scene

    @staticmethod
    def _check_config(scene: LiberoScene, config: CorrectorConfig) -> None:
        act = config.action
        ctrl = scene.robot.controller
        want = {"action.position_scale": float(ctrl.output_max[0]), "action.rotation_scale": float(ctrl.output_max[3]),
                "action.policy_period": scene.control_period}
        have = {"action.position_scale": act.position_scale, "action.rotation_scale": act.rotation_scale,
                "action.policy_period": act.policy_period}
        bad = [f"{k}={have[k]} (LIBERO's controller uses {v})" for k, v in want.items() if abs(have[k] - v) > 1e-9]
        if bad:
            raise ValueError("LiberoHarness: " + "; ".join(bad) + ": set them in the params file")

    def make_policy(self, spec: EpisodeSpec, scene: LiberoScene,
                    config: Optional[CorrectorConfig] = None) -> LiberoExpert:
        """The stand-in expert of an episode: its rim side from the settled scene."""
        objects = scene.object_positions_world()
        bowl = objects.pop(BOWL)
        act = (config or self.config).action
        side = rim_side(bowl, scene.obstacle_boxes(), np.array(list(objects.values())))
        return LiberoExpert(spec.failures, seed=spec.seed, side=side,
                            position_scale=act.position_scale, rotation_scale=act.rotation_scale,
                            lift=lift_height(bowl[2] - BASE_POSITION[2] + RIM_HEIGHT))

    def run(self, spec: EpisodeSpec, policy=None, config: Optional[CorrectorConfig] = None) -> EpisodeLog:
        """Run one episode and return its log (metrics included).

        Args:
            spec: ``layout`` = task 0-9, ``seed`` = init state index (and noise seed).
            policy: A policy with ``reset(seed)``, ``act(tcp, object, target)`` and ``done``
                (default :class:`LiberoExpert`).
            config: Replaces the harness's corrector configuration for this episode (as
                ``sim.harness.Harness.run``); its mode is then ``spec.mode``. The robot model
                (its armature) stays the harness's.
        """
        if spec.mode not in MODES:
            raise ValueError(f"mode {spec.mode!r} unknown; choose from {list(MODES)}")
        scene = self.scene(spec.layout)
        base_config = config or self.config
        self._check_config(scene, base_config)
        obs = scene.reset(spec.seed)
        self.first_observation = obs
        policy = policy or self.make_policy(spec, scene, base_config)
        policy.reset(spec.seed)
        robot = self.robot
        q, qd, tau, g, gv = scene.joint_state()
        p_env, r_env = scene.eef_world()
        tcp = p_env - BASE_POSITION
        # The env's end effector (robosuite's grip site: flange 0.1065 m + 0.097 m) and ours
        # (panda_hand_tcp: 0.107 m + 0.1034 m) differ along the tool axis by ~6.9 mm (up, the tool
        # pointing down): measured here in the base frame, constant while the expert holds the
        # orientation (tcp_fk_error says how constant); the corrector's grasp waypoint is the
        # grip site's minus it.
        data = robot.model.createData()
        q_full = robot.neutral_q()
        q_full[robot.arm_q_index] = q
        robot.gripper_opening_to_q(float(g[0]), q_full)
        pin.framesForwardKinematics(robot.model, data, q_full)
        frame = data.oMf[robot.ee_frame_id]
        offset = tcp - frame.translation
        if not np.linalg.norm(offset) < MAX_TCP_OFFSET:
            raise RuntimeError(f"LiberoHarness: the env's end effector is {np.linalg.norm(offset):.3f} m from the "
                               f"corrector's {robot.ee_frame} at the same joint positions (more than "
                               f"{MAX_TCP_OFFSET} m): the robot model or the joint mapping does not match LIBERO's Panda")
        self.tcp_offset = offset
        grasp_offset = getattr(policy, "grasp_offset", np.zeros(3))
        config = base_config.replace(mode=spec.mode,
                                     **{"correction.grasp_waypoint_offset": tuple(float(v) for v in grasp_offset - offset)})
        corrector = ActionGroundCorrector(robot, config)
        corrector.reset()
        scale = config.action.position_scale
        table = TABLE_TOP_Z - BASE_POSITION[2]
        rec = EpisodeRecorder(robot=ROBOT_NAME, mode=spec.mode, layout=spec.layout, seed=spec.seed,
                              policy=getattr(policy, "label", "policy"), policy_period=self.policy_period)
        judge = EpisodeJudge(spec.max_steps)
        gripper = -1.0
        step_times: list[float] = []
        libero_step = None
        fk_error = 0.0
        st = scene.status()
        expert = isinstance(policy, LiberoExpert)
        for k in range(spec.max_steps):
            if k:
                q, qd, tau, g, gv = scene.joint_state()
                p_env, r_env = scene.eef_world()
                tcp = p_env - BASE_POSITION
            bowl = scene.bowl_position_world() - BASE_POSITION
            target = scene.plate_position_world() - BASE_POSITION
            target[2] += PLATE_REST_DZ
            t = scene.time
            a_raw = policy.act(tcp, bowl, target, rotation=r_env) if expert else policy.act(tcp, bowl, target)
            state = SceneState(q=np.concatenate([q, g]), qd=np.concatenate([qd, gv]),
                               effort=np.concatenate([tau, np.zeros(2)]), object_position=bowl,
                               target_position=target, table_height=table, time=t)
            t0 = time.perf_counter()
            res = corrector.step(a_raw, state)
            overhead = (time.perf_counter() - t0) * 1e6
            if res.status == StepStatus.OK:
                a_exec = res.action
                gripper = float(res.action[6])
            else:  # as actionground_node: a hold keeps the arm where it is and the gripper as it was
                a_exec = np.zeros(7)
                a_exec[6] = gripper
            d = res.diagnostics
            if d is not None:
                fk_error = max(fk_error, float(np.linalg.norm(tcp - d.ee_position - offset)))
            rec.add(t=t, raw_action=a_raw, refined_action=a_exec, tcp=tcp,
                    tcp_raw_goal=tcp + scale * np.asarray(a_raw[:3]),
                    tcp_refined_goal=tcp + scale * np.asarray(a_exec[:3]),
                    phase=int(d.phase) if d is not None else -1,
                    residual_norm=d.residual_norm if d is not None and d.residual_norm is not None else np.nan,
                    changes=int(d.changes) if d is not None else 0,
                    overhead_us=overhead, object_position=bowl, true_phase=int(st.phase))
            step_times.append(t)
            scene.step(a_exec)
            st = scene.status()
            if st.libero_success and libero_step is None:
                libero_step = k
            over = judge.scene(scene.time, st.success, st.dropped)
            if over or judge.policy_step(k + 1, policy.done):
                break
        target = scene.plate_position_world() - BASE_POSITION
        target[2] += PLATE_REST_DZ
        log = finish_log(rec, judge, step_times, spec, target, st.placement_error,
                         scene.warnings - scene.warnings_at_reset)
        # LIBERO's own rule (an evaluator stops at the first step its goal check fires, held or not).
        log.metrics["libero_success"] = float(libero_step is not None)
        log.metrics["libero_success_step"] = float(libero_step) if libero_step is not None else float("nan")
        log.metrics["tcp_offset"] = float(np.linalg.norm(offset))
        log.metrics["tcp_fk_error"] = fk_error
        return log

    def sweep(self, specs: Iterable[EpisodeSpec], progress=None) -> list[EpisodeLog]:
        return sweep(self.run, specs, progress)

    def close(self) -> None:
        if self._scene is not None:
            self._scene.close()
            self._scene = None


def per_task_table(logs: Sequence[EpisodeLog], metric: str = "success") -> str:
    """Per task (rows) and mode (columns): the mean of ``metric`` and the episode count."""
    modes = list(dict.fromkeys(g.mode for g in logs))
    tasks = sorted({g.layout for g in logs})
    cells = {}
    for g in logs:
        cells.setdefault((g.layout, g.mode), []).append(float(g.metrics.get(metric, np.nan)))
    width = max(12, *(len(m) for m in modes)) if modes else 12
    out = ["task | " + " | ".join(m.rjust(width) for m in modes)]
    for t in tasks:
        row = []
        for m in modes:
            v = cells.get((t, m), [])
            row.append((f"{np.nanmean(v):.2f} ({len(v)})" if v else "-").rjust(width))
        out.append(f"T{t:<3} | " + " | ".join(row))
    return "\n".join(out)


def main(argv: Optional[Sequence[str]] = None) -> int:
    from ..core.params import build_from_params, load_params
    from ..paths import config_path
    from ..sim import report

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", help="params file (default: config/panda.yaml of this package)")
    ap.add_argument("--modes", default="baseline,actionground_el")
    ap.add_argument("--tasks", default="0-9", help="LIBERO-Spatial task indices, e.g. 0-9 or 0,3,5")
    ap.add_argument("--seeds", default="0-2", help="official init state indices (0-49), e.g. 0-2")
    ap.add_argument("--failures", default="none", help='e.g. "none", "noise=0.2", "placement_bias=0.03:0"')
    ap.add_argument("--max-steps", type=int, default=300, help="policy steps per episode (LIBERO evaluators use 220)")
    args = ap.parse_args(argv)
    _, base, _ = build_from_params(load_params(args.config or config_path("panda.yaml")))
    failures = FailureModes.parse(args.failures)
    h = LiberoHarness(base)
    # Task-major: one scene is kept, so a task's episodes of every mode run on it in a row.
    specs = [EpisodeSpec(m, t, s, failures, args.max_steps) for t in parse_range(args.tasks)
             for s in parse_range(args.seeds) for m in args.modes.split(",")]
    t0 = time.perf_counter()
    logs = h.sweep(specs, progress=lambda g: print(
        f"  {g.label:<52} success {g.success!s:<5} libero {bool(g.metrics['libero_success'])!s:<5} "
        f"steps {g.steps:<4} end {g.metrics['end']}", file=sys.stderr))
    wall = time.perf_counter() - t0
    steps = sum(g.steps for g in logs)
    print(report.format_table(report.summarize(logs)))
    for mode in dict.fromkeys(g.mode for g in logs):
        mean, half, n = report.mean_ci95([g.metrics["cumulative_jerk"] for g in logs if g.mode == mode])
        print(f"  {mode:<22} cumulative end-effector jerk {mean:.4g} ±{half:.2g} (n={n})")
    print()
    print("success per task (episodes):")
    print(per_task_table(logs))
    print()
    print("LIBERO's own success (goal check at any step, held or not):")
    print(per_task_table(logs, "libero_success"))
    print(f"\n{len(logs)} episodes, {steps} policy steps in {wall:.1f} s wall on one core: "
          f"{len(logs) / wall:.3f} episodes/s, {steps / wall:.1f} steps/s "
          f"(real-time factor {steps * h.policy_period / wall:.1f})")
    h.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
