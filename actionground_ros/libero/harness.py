"""LIBERO-Spatial in-process harness: LIBERO's simulator, the stand-in policy and the corrector in lockstep.

It fills the same :class:`~actionground_ros.sim.episode.EpisodeLog` as the harness of our own
scene (``sim.harness.Harness.run``), so the evaluation treats both sims alike::

    every policy period (20 Hz; LIBERO's control_timestep 0.05 s):
        state  = scene.joint_state(), bowl, plate  (robot base frame)
        a_raw  = policy.act(tcp, bowl, target)     # LiberoExpert: ScriptedExpert on the bowl rim
        result = corrector.step(a_raw, state)      # ActionGroundCorrector, Panda, env's armature
        a_exec = result.action                     # no execution clamp fired: the refined action
               | action_of_target(q, result.joint_target)  # a clamp fired: the joint target's motion
        env.step(a_exec)                           # OSC_POSE executes the delta action

LIBERO's OSC_POSE controller executes delta end-effector actions itself, not joint targets, so the
execution layer's clamps (the speed clamp, the workspace guard, the continuity guard's scaling, the
position clamp: :data:`EXECUTION_CLAMPS`), which shape the corrector's joint target, reach the
simulator only through the action: on a step where one of them fired, the OSC executes the motion of
the corrector's end-effector frame that the joint step from the measured q to the joint target
makes, to first order, in the action's units (:class:`ActionOfTarget`); on every other step it
executes the refined action itself, bit for bit, so a run in which no clamp fires executes what it
did before the clamps were in the loop. A hold status sends zero motion with the last gripper
command. The log's ``refined_action`` is what the
OSC executed; the corrector's own refined actions are :attr:`LiberoHarness.corrector_actions`, and
the metrics count per episode the steps each clamp fired on (``exec_<clamp>_steps``,
``exec_clamped_steps``), those whose executed action carried it (``exec_clamp_carried_steps``),
those whose executed motion is still beyond the speed limit by more than 1 % (``exec_over_speed_steps``:
the position clamp cut a joint of the step, and the others' motion it cancelled remains) and the measured joints'
largest excursion outside the corrector's position envelope (``q_outside_envelope`` [rad]).

Episode spec: ``layout`` = task index 0-9, ``seed`` = index of the benchmark's official init
state (also the seed of the fixture placement and of the policy noise). Success: LIBERO's goal
``(On akita_black_bowl_1 plate_1)`` with the bowl released, held for
``sim.episode.SUCCESS_HOLD_TIME`` (LIBERO's own check also fires while the bowl is still in
the hand; it is kept as the metric ``libero_success``).

    python -m actionground_ros.libero --tasks 0-9 --seeds 0-2 --modes baseline,actionground_el --failures noise=0.2
"""

from __future__ import annotations

import argparse
import functools
import operator
import sys
import time
from typing import Iterable, Optional, Sequence

import numpy as np
import pinocchio as pin

from ..core import MODES, ActionGroundCorrector, Change, CorrectorConfig, RobotModel, SceneState, StepStatus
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
#: The execution layer's clamps, by metric name: the corrector's joint target moves less than, or
#: elsewhere than, the refined action asks (``core.execution``'s ``ExecutionLayer.execute``).
#: LIBERO's OSC executes an action, not the joint target, so a step with one of these executes the
#: target's motion.
EXECUTION_CLAMPS = (("speed_clamped", Change.SPEED_CLAMPED), ("workspace_clamped", Change.WORKSPACE_CLAMPED),
                    ("joint_step_scaled", Change.JOINT_STEP_SCALED), ("position_limit", Change.POSITION_LIMIT))
_CLAMPED = int(functools.reduce(operator.or_, (bit for _, bit in EXECUTION_CLAMPS)))
#: An executed step counts as beyond the speed limit above this multiple of it (the Jacobian map of
#: a clamped step can shift up to ~0.1 % between translation and rotation: :class:`ActionOfTarget`).
OVER_SPEED = 1.01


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


class ActionOfTarget:
    """The delta action (policy units) that LIBERO's OSC_POSE controller executes for a joint step:
    the end-effector motion the step makes to first order, ``J(q) (target - q)``.

    robosuite's OSC_POSE (``controllers/osc.py``) clips each component of an action to +-1, scales it
    by ``output_max`` (LIBERO: 0.05 m, 0.5 rad) and sets its goal to the end effector's position
    plus the translation, and to ``exp(rotation vector) @`` its rotation, in the world frame; the
    robot's base is not rotated, so that is the corrector's base-frame delta pose (``core.corrector``:
    goal rotation ``exp3(dx[3:]) @ R``). The corrector turns the clamped delta pose ``dx`` into its
    joint step by damped least squares on the Jacobian at the measured q (the continuity guard
    scales that step, the position clamp cuts joints of it); the Jacobian (world-aligned, as the
    corrector's) maps the step back: ``J J^T (J J^T + lambda^2 I)^-1 dx``, which is ``dx`` up to the
    damping and no longer (in the 6-D norm; the damping can move a fraction of a percent between
    translation and rotation), so a speed-clamped step executes the speed limit, a scaled one its
    fraction, and a cut joint the motion the remaining joints make. Forward kinematics of the target
    instead (where the joint target puts the end effector) adds the one-step IK's second-order error
    to the executed motion: measured at noise 0.4 on tasks 0, 1, 9 (``docs/simulation.md``), up to
    23 % beyond the speed limit on 2-27 steps per episode that no position clamp touched, where this
    map's largest was 0.1 %. The result is clipped to +-1 as the controller would.

    Args:
        robot: The corrector's robot model.
        position_scale, rotation_scale: The action's scales [m/unit], [rad/unit].
    """

    def __init__(self, robot: RobotModel, position_scale: float, rotation_scale: float):
        self.robot = robot
        self._data = robot.model.createData()
        self._q = robot.neutral_q()  # the fingers do not move the end-effector frame
        self._inv = np.array([1.0 / position_scale] * 3 + [1.0 / rotation_scale] * 3)

    def jacobian(self, q_arm: np.ndarray) -> np.ndarray:
        """Arm Jacobian (6, n_arm) of the end-effector frame at arm joints ``q_arm``, base frame."""
        robot = self.robot
        self._q[robot.arm_q_index] = q_arm
        jac = pin.computeFrameJacobian(robot.model, self._data, self._q, robot.ee_frame_id,
                                       pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        return jac[:, robot.arm_q_index]

    def __call__(self, q_arm: np.ndarray, target: np.ndarray, gripper: float) -> np.ndarray:
        """The 7-D action of the joint step from ``q_arm`` to ``target``, with the gripper
        command ``gripper``."""
        a = np.empty(7)
        a[:6] = self.jacobian(q_arm) @ (np.asarray(target, dtype=float) - q_arm)
        a[:6] *= self._inv
        np.clip(a[:6], -1.0, 1.0, out=a[:6])
        a[6] = gripper
        return a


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
        #: Last episode's refined actions as the corrector returned them (K, 7), before the execution
        #: layer's clamps were carried into them (the log's ``refined_action`` is what the OSC executed).
        self.corrector_actions: Optional[np.ndarray] = None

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
        action_of_target = ActionOfTarget(robot, scale, config.action.rotation_scale)
        lower, upper = corrector.envelope.lower, corrector.envelope.upper
        clamp_steps = dict.fromkeys((name for name, _ in EXECUTION_CLAMPS), 0)
        clamped_steps = carried_steps = over_speed_steps = 0
        ex = config.execution
        max_lin = ex.max_linear_speed * config.action.policy_period / scale  # [units]
        max_ang = ex.max_angular_speed * config.action.policy_period / config.action.rotation_scale
        outside = 0.0  # largest excursion of a measured arm joint outside the position envelope [rad]
        corrector_actions = []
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
            d = res.diagnostics
            corrector_actions.append(res.action)
            outside = max(outside, float(np.max(np.maximum(lower - q, q - upper))))
            if res.status == StepStatus.OK:
                gripper = float(res.action[6])
                clamps = int(d.changes) & _CLAMPED
                if clamps:
                    # The OSC executes actions: the execution layer's clamps reach it as the motion
                    # of the joint target they shaped.
                    a_exec = action_of_target(q, res.joint_target, gripper)
                    clamped_steps += 1
                    carried_steps += not np.array_equal(a_exec, res.action)
                    # A joint step the position clamp cut can move the end effector farther than
                    # the speed clamp let the step ask for (the cut joint no longer cancels the
                    # others' motion): counted, not hidden.
                    over_speed_steps += bool(np.linalg.norm(a_exec[:3]) > max_lin * OVER_SPEED
                                             or np.linalg.norm(a_exec[3:6]) > max_ang * OVER_SPEED)
                    for name, bit in EXECUTION_CLAMPS:
                        clamp_steps[name] += bool(clamps & bit)
                else:
                    a_exec = res.action
            else:  # as actionground_node: a hold keeps the arm where it is and the gripper as it was
                a_exec = np.zeros(7)
                a_exec[6] = gripper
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
        # The execution layer in the loop: steps each clamp fired on, steps any did, steps whose
        # executed action differs from the corrector's refined action because of one.
        for name, n in clamp_steps.items():
            log.metrics[f"exec_{name}_steps"] = float(n)
        log.metrics["exec_clamped_steps"] = float(clamped_steps)
        log.metrics["exec_clamp_carried_steps"] = float(carried_steps)
        log.metrics["exec_over_speed_steps"] = float(over_speed_steps)
        log.metrics["q_outside_envelope"] = max(0.0, outside)
        self.corrector_actions = np.array(corrector_actions).reshape(-1, 7)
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
    for mode in dict.fromkeys(g.mode for g in logs):
        mine = [g for g in logs if g.mode == mode]
        n = {k: int(sum(g.metrics[f"exec_{k}_steps"] for g in mine)) for k, _ in EXECUTION_CLAMPS}
        total = int(sum(g.metrics["exec_clamped_steps"] for g in mine))
        carried = int(sum(g.metrics["exec_clamp_carried_steps"] for g in mine))
        over = int(sum(g.metrics["exec_over_speed_steps"] for g in mine))
        out = max(g.metrics["q_outside_envelope"] for g in mine)
        print(f"  {mode:<22} execution clamps on {total} of {sum(g.steps for g in mine)} steps ("
              + ", ".join(f"{k} {v}" for k, v in n.items()) + f"), executed by the OSC on {carried}; "
              f"beyond the speed limit still {over}; joints outside the envelope by up to {out:.4f} rad")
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
