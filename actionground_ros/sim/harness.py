"""The fast in-process harness: sim, stand-in policy and core in lockstep, no DDS.

It runs exactly the loop the ROS nodes run, with function calls instead of
topics, so sweeps over modes x layouts x seeds take seconds:

    every policy period (20 Hz):
        scene  = sim.scene_state()                 # what joint_states + poses carry
        a_plan = policy.act(tcp, object, target)   # the stand-in policy node (policy units)
        a_raw  = convert(a_plan, q)                # ... in the config's action.interface
        result = corrector.step(a_raw, scene)      # actionground_node's action callback
        streamer.set_target(result.joint_target)
    every robot period (200 Hz Piper / 1 kHz Panda):
        sim.set_joint_command(streamer.step(), result.gripper_target)
        sim.step(robot period)                     # mujoco_bridge

The policy plans in the default dialect (``ee_delta_normalized``); with another
``action.interface`` in the config its action is written in that interface at the measured
state (:class:`~actionground_ros.sim.interface_out.ActionConverter`, as the stand-in node does)
and the corrector reads it back. The log's ``raw_action`` is the plan in policy units either way.

The ROS path differs only by transport (and its latency): its results on the
same seeds match this harness within the tolerance that ``test_sim_e2e``
states.

With a :class:`~actionground_ros.sim.lockstep.ChunkSchedule` in the spec the episode runs the
node's own execution path instead (``ExecutionSupervisor``: chunk timeline, watchdogs, the
streamer), in lockstep with the physics: chunk policies of H steps, an inference latency
(constant or jittered; the chunk stamped with its observation's time), asynchronous replanning
every k steps or when <= m remain (:mod:`~actionground_ros.sim.lockstep`). Its log has one row
per policy slot; ``idle`` marks the slots with no due step.

    python -m actionground_ros.sim.harness --modes baseline,actionground_el --layouts 0-9 --seeds 0-2
    python -m actionground_ros.sim.harness --schedule H=16,k=8,latency=0.3 --chunk-seam crossfade
    python -m actionground_ros.sim.harness --policy learned_chunk --modes baseline --failures none
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from typing import Iterable, Optional, Sequence

import numpy as np

from ..core import MODES, ActionGroundCorrector, CorrectorConfig, JointCommandStreamer, RobotModel, StepStatus
from ..core.workspace import stream_bounds
from ..core import metrics as M
from .episode import (CLOSE_STEPS, MAX_ACTION, PHYSICS_DT, SETTLE_STEPS, SUCCESS_HOLD_TIME,  # noqa: F401
                      EpisodeJudge, EpisodeLog, EpisodeRecorder)
from .interface_out import ActionConverter
from ..core.types import JointStateSample
from .lockstep import ChunkSchedule, LockstepRun, Trace, node_watchdog
from .policies import GRASP_OFFSET, ChunkedExpert, FailureModes, ScriptedExpert


@dataclass(frozen=True)
class EpisodeSpec:
    """One episode to run.

    Attributes:
        mode: Corrector mode.
        layout: Layout index of the robot's scene (0-9).
        seed: Seed of the layout jitter and the policy noise.
        failures: Injected policy failure modes.
        max_steps: Policy steps before the episode is cut (efficiency's denominator).
        schedule: Run through the node's execution path with this chunk schedule (lockstep);
            None: the corrector and streamer directly, one action per policy step.
        policy: The stand-in: "expert" (the scripted expert), "learned" or "learned_chunk"
            (the behaviour-cloning MLP of ``sim.learned``, single step or chunked); the
            failures are injected into its actions either way.
    """

    mode: str
    layout: int = 0
    seed: int = 0
    failures: FailureModes = FailureModes()
    max_steps: int = 300
    schedule: Optional[ChunkSchedule] = None
    policy: str = "expert"


def episode_metrics(log: EpisodeLog, success: bool, max_steps: int) -> dict:
    """The paper's four metrics of a finished log (formulas in ``core.metrics``), plus
    the phase detector's agreement with the sim's true phase (:func:`phase_metrics`).

    Success is the sim's verdict (object resting on the plate, released);
    precision is measured on the final object position even on failure.
    """
    final = log.object_position[-1] if log.steps else np.full(3, np.nan)
    steps = log.completed_step + 1 if log.completed_step is not None else log.steps
    return {
        "success": float(success),
        "stability": M.stability(log.tcp, log.policy_period),
        "precision": M.precision(final, log.target_position),
        "efficiency": M.efficiency(steps, max_steps, success),
        "cumulative_jerk": M.cumulative_jerk(log.tcp, log.policy_period),
        **phase_metrics(log.phase, log.true_phase),
    }


def phase_metrics(phase: np.ndarray, true_phase: np.ndarray) -> dict:
    """Per-step agreement of the detected phase with the true phase.

    Over the steps where both are known (>= 0): ``phase_accuracy`` (fraction of steps
    equal; NaN with none) and ``phase_confusion`` (4 x 4 nested list of step counts,
    row = true phase, column = detected, in ``core.Phase`` order).
    """
    p = np.asarray(phase, dtype=int)
    t = np.asarray(true_phase, dtype=int)
    n = min(p.size, t.size)
    p, t = p[:n], t[:n]
    known = (p >= 0) & (t >= 0) & (p < 4) & (t < 4)
    confusion = np.zeros((4, 4), dtype=int)
    np.add.at(confusion, (t[known], p[known]), 1)
    count = int(known.sum())
    return {"phase_accuracy": float(np.trace(confusion) / count) if count else float("nan"),
            "phase_confusion": confusion.tolist()}


def make_policy(robot: RobotModel, config: CorrectorConfig, failures: FailureModes, seed: int,
                object_size: float = 0.035, policy: str = "expert"):
    """The stand-in for the MuJoCo scene (object position = cube centre): the scripted expert
    (grasps at the robot's :data:`GRASP_OFFSET`, releases 5 mm above the plate) or, with
    ``policy`` "learned" / "learned_chunk", the behaviour-cloning MLP trained on it."""
    if policy != "expert":
        from .learned import POLICIES, learned_policy

        if policy not in POLICIES:
            raise ValueError(f"policy {policy!r} unknown; choose from {list(POLICIES)}")
        return learned_policy(robot.name, policy, config.action.position_scale, failures, seed)
    return ScriptedExpert(config.action.position_scale, failures, seed=seed, close_steps=CLOSE_STEPS,
                          grasp_offset=(0.0, 0.0, GRASP_OFFSET.get(robot.name, 0.0)),
                          place_height=0.5 * object_size + 0.005, max_action=MAX_ACTION)


class Harness:
    """Runs episodes of one robot in-process.

    Args:
        robot: The robot model (shared by the corrector and the scene).
        config: Corrector configuration (its ``mode`` is overridden per episode).
        sim_config: Scene configuration (``scene.SimConfig``), default if None.
    """

    def __init__(self, robot: RobotModel, config: CorrectorConfig, sim_config=None,
                 node_params: Optional[dict] = None):
        from .scene import PickPlaceSim, SimConfig  # mujoco is imported only here

        self.robot = robot
        self.config = config
        #: actionground_node's parameters over its defaults (watchdogs, ``chunk_seam``) for the
        #: lockstep episodes.
        self.node_params = dict(node_params or {})
        self.sim = PickPlaceSim(robot, sim_config or SimConfig(physics_dt=PHYSICS_DT))
        self.period = 1.0 / robot.control_rate_hz
        self.policy_period = config.action.policy_period
        self.ticks = max(1, round(self.policy_period / self.period))

    def run(self, spec: EpisodeSpec, policy=None, config: Optional[CorrectorConfig] = None,
            node_params: Optional[dict] = None, trace: Optional[Trace] = None) -> EpisodeLog:
        """Run one episode and return its log (metrics included).

        ``config`` replaces the harness's corrector configuration for this episode (the
        evaluation's variants); its mode is then ``spec.mode``. ``policy`` acts in policy units
        (``ee_delta_normalized``); its action is written in the config's ``action.interface``
        before the corrector reads it. With ``spec.schedule``: see :meth:`run_lockstep`
        (``node_params``, ``trace``).
        """
        if spec.mode not in MODES:
            raise ValueError(f"mode {spec.mode!r} unknown; choose from {list(MODES)}")
        config = (config or self.config).replace(mode=spec.mode)
        if spec.schedule is not None:
            return self.run_lockstep(spec, config, policy, node_params, trace)
        corrector = ActionGroundCorrector(self.robot, config)
        converter = ActionConverter.from_config(self.robot, config)
        n_arm = self.robot.n_arm
        # The node's stream: its commands kept inside the workspace between targets too.
        streamer = JointCommandStreamer(corrector.envelope, self.period,
                                        stream_bounds(self.robot, config.workspace, self.sim.table_height))
        policy = policy or make_policy(self.robot, config, spec.failures, spec.seed, self.sim.config.object_size,
                                       spec.policy)
        policy.reset(spec.seed)
        sim = self.sim
        sim.reset(layout=spec.layout, seed=spec.seed)
        corrector.reset()
        sim.set_joint_command(streamer.reset(sim.q))  # first command = measured position
        scale = config.action.position_scale
        rec = EpisodeRecorder(robot=self.robot.name, mode=spec.mode, layout=spec.layout, seed=spec.seed,
                              policy=getattr(policy, "label", "policy"), policy_period=self.policy_period)
        gripper = None
        judge = EpisodeJudge(spec.max_steps)
        step_times = []
        for k in range(spec.max_steps):
            scene = sim.scene_state()
            true_phase = int(sim.status().phase)
            tcp = sim.tcp_position()
            a_plan = policy.act(tcp, scene.object_position, scene.target_position)  # policy units
            a_raw = a_plan if converter.identity else converter.convert(a_plan, scene.q[:n_arm], scene.q[n_arm:])
            t0 = time.perf_counter()
            res = corrector.step(a_raw, scene)
            overhead = (time.perf_counter() - t0) * 1e6
            if res.status == StepStatus.OK:  # as actionground_node: a hold keeps the last target
                if streamer.bounds is not None:
                    streamer.bounds.set_floor(scene.table_height, corrector.hang)
                streamer.set_target(res.joint_target, self.policy_period)
                if res.gripper_target is not None:
                    gripper = res.gripper_target
            d = res.diagnostics
            rec.add(t=scene.time, raw_action=a_plan, refined_action=res.action, tcp=tcp,
                    tcp_raw_goal=tcp + scale * np.asarray(a_plan[:3]),
                    tcp_refined_goal=tcp + scale * np.asarray(res.action[:3]),
                    phase=int(d.phase) if d is not None else -1,
                    residual_norm=d.residual_norm if d is not None and d.residual_norm is not None else np.nan,
                    changes=int(d.changes) if d is not None else 0,
                    overhead_us=overhead, object_position=scene.object_position, true_phase=true_phase)
            step_times.append(scene.time)
            over = False
            for _ in range(self.ticks):
                sim.set_joint_command(streamer.step(), gripper)
                sim.step(self.period)
                st = sim.status()
                over = judge.scene(sim.time, st.success, st.object_dropped) or over
            if over or judge.policy_step(k + 1, policy.done):
                break
        return self._finish(rec, judge, step_times, spec)

    def run_lockstep(self, spec: EpisodeSpec, config: CorrectorConfig, policy=None,
                     node_params: Optional[dict] = None, trace: Optional[Trace] = None) -> EpisodeLog:
        """One episode through the node's execution path (see :mod:`~actionground_ros.sim.lockstep`).

        Args:
            spec: The episode; ``spec.schedule`` is the chunk schedule.
            config: Corrector configuration (mode set).
            policy: A chunk policy (``act_chunk(tcp, object, target, steps_since)`` -> (H, 7)),
                or a single-step one (``act``) for H = 1; default: the scripted expert, chunked
                (:class:`~actionground_ros.sim.policies.ChunkedExpert`).
            node_params: Node parameters over the harness's (``chunk_seam``, watchdogs).
            trace: Records the supervisor's inputs and outputs (a replay elsewhere).
        """
        schedule = spec.schedule
        robot, sim, n_arm = self.robot, self.sim, self.robot.n_arm
        corrector = ActionGroundCorrector(robot, config)
        converter = ActionConverter.from_config(robot, config)
        if not converter.identity and schedule.horizon > 1:
            raise ValueError(f"lockstep chunks: action.interface {config.action.interface!r} is not the policy's "
                             "ee_delta_normalized; a chunk's later steps cannot be converted at the state of "
                             "its observation (use horizon 1, or the default interface)")
        if policy is None and spec.policy != "expert":
            policy = make_policy(robot, config, spec.failures, spec.seed, sim.config.object_size, spec.policy)
            if getattr(policy, "horizon", 1) > 1 and policy.horizon != schedule.horizon:
                raise ValueError(f"lockstep: {spec.policy} infers chunks of {policy.horizon} steps, the schedule "
                                 f"says H={schedule.horizon}")
        if policy is None:
            policy = ChunkedExpert(make_policy(robot, config, spec.failures, spec.seed, sim.config.object_size),
                                   schedule.horizon)
        chunked = hasattr(policy, "act_chunk")
        if not chunked and schedule.horizon != 1:
            raise ValueError(f"lockstep: a single-step policy ({type(policy).__name__}) with horizon {schedule.horizon}: "
                             "give a chunk policy (act_chunk) or horizon 1")
        policy.reset(spec.seed)
        sim.reset(layout=spec.layout, seed=spec.seed)
        corrector.reset()
        # The scene's table is the node's table_height (the bridge and the node agree on it).
        params = {"table_height": sim.table_height, **self.node_params, **(node_params or {})}
        run = LockstepRun(corrector, self.period, node_watchdog(params), schedule, spec.seed, trace)
        scale = config.action.position_scale
        rec = EpisodeRecorder(robot=robot.name, mode=spec.mode, layout=spec.layout, seed=spec.seed,
                              policy=f"{getattr(policy, 'label', 'policy')}/{schedule.label}",
                              policy_period=self.policy_period)
        judge = EpisodeJudge(spec.max_steps)
        step_times: list[float] = []

        def measured(t: float) -> tuple:
            q, qd, effort = sim.joint_state()
            scene = sim.scene_state()
            return JointStateSample(t, q, qd, effort, q.size > n_arm), scene.object_position, scene.target_position

        # Activated one period before the first policy step (the arm at rest, as at t0), so that
        # step 0 streams from the tick at t0 as every later step from the tick at its time.
        k = 0
        t_prev = run.clock(-1)
        sample, obj, tgt = measured(t_prev)
        sim.set_joint_command(run.activate(t_prev, sample, obj, tgt), run.sup.gripper_target)
        for j in range(spec.max_steps):
            over = False
            for i in range(self.ticks):
                t = run.clock(k)
                run.take_inputs(t_prev, *measured(t))
                if i == 0:
                    scene = sim.scene_state()
                    tcp = sim.tcp_position()
                    slot = {"t": scene.time, "tcp": tcp, "object_position": scene.object_position,
                            "true_phase": int(sim.status().phase), "steps": []}
                    step_times.append(scene.time)
                    if run.wants_observation(j):
                        steps_since = 0 if run.last_obs_step is None else j - run.last_obs_step
                        if chunked:
                            chunk = policy.act_chunk(tcp, scene.object_position, scene.target_position, steps_since)
                        else:
                            a = policy.act(tcp, scene.object_position, scene.target_position)
                            chunk = (a if converter.identity else converter.convert(a, scene.q[:n_arm], scene.q[n_arm:]))[None]
                        run.start_inference(j, t, chunk)
                for out in (run.deliver(t, t_prev), run.tick(t)):
                    if out is not None:
                        if out.command is not None:
                            sim.set_joint_command(out.command, out.gripper)
                        slot["steps"] += out.steps
                sim.step(self.period)
                k += 1
                t_prev = t
                st = sim.status()
                over = judge.scene(sim.time, st.success, st.object_dropped) or over
            self._add_slot(rec, slot, scale)
            if over or judge.policy_step(j + 1, policy.done):
                break
        log = self._finish(rec, judge, step_times, spec)
        log.metrics.update(run.figures(log))
        return log

    @staticmethod
    def _add_slot(rec: EpisodeRecorder, slot: dict, scale: float) -> None:
        """One log row for a policy slot of a lockstep episode: its last refinement, or an idle row
        (no step was due: zero actions, goals at the TCP)."""
        tcp = slot["tcp"]
        if slot["steps"]:
            res, a_raw = slot["steps"][-1]
            d = res.diagnostics
            raw = np.asarray(a_raw, dtype=float)
            refined = np.asarray(res.action, dtype=float) if res.action is not None else raw
            row = dict(raw_action=raw, refined_action=refined, tcp_raw_goal=tcp + scale * raw[:3],
                       tcp_refined_goal=tcp + scale * refined[:3], phase=int(d.phase) if d is not None else -1,
                       residual_norm=d.residual_norm if d is not None and d.residual_norm is not None else np.nan,
                       changes=int(d.changes) if d is not None else 0,
                       overhead_us=d.compute_time_us if d is not None else 0.0, idle=0)
        else:
            row = dict(raw_action=np.zeros(7), refined_action=np.zeros(7), tcp_raw_goal=tcp, tcp_refined_goal=tcp,
                       phase=-1, residual_norm=np.nan, changes=0, overhead_us=np.nan, idle=1)
        rec.add(t=slot["t"], tcp=tcp, object_position=slot["object_position"], true_phase=slot["true_phase"], **row)

    def _finish(self, rec: EpisodeRecorder, judge: "EpisodeJudge", step_times: list, spec: EpisodeSpec) -> EpisodeLog:
        sim = self.sim
        return finish_log(rec, judge, step_times, spec, sim.target_pose()[0], sim.status().placement_error,
                          sim.warnings)

    def sweep(self, specs: Iterable[EpisodeSpec], progress=None) -> list[EpisodeLog]:
        return sweep(self.run, specs, progress)


def finish_log(rec: EpisodeRecorder, judge: EpisodeJudge, step_times: Sequence[float], spec: EpisodeSpec,
               target_position, placement_error: float, sim_warnings: float) -> EpisodeLog:
    """Freeze an episode's recording into its log with the metrics every sim reports (the
    paper's four, the phase agreement, placement_error [m], sim_warnings, end)."""
    completed = completed_step(step_times, judge.success_since) if judge.success else None
    log = rec.finish(target_position=target_position, success=judge.success, completed_step=completed)
    log.metrics = episode_metrics(log, judge.success, spec.max_steps)
    log.metrics["placement_error"] = float(placement_error)
    log.metrics["sim_warnings"] = float(sim_warnings)
    log.metrics["end"] = judge.reason or "max_steps"
    return log


def sweep(run, specs: Iterable[EpisodeSpec], progress=None) -> list[EpisodeLog]:
    """``run(spec)`` for each spec, calling ``progress(log)`` after each; the logs in order."""
    logs = []
    for spec in specs:
        log = run(spec)
        logs.append(log)
        if progress:
            progress(log)
    return logs


def completed_step(step_times: Sequence[float], success_since: Optional[float]) -> Optional[int]:
    """The last policy step before the success began: steps whose time is before the onset,
    minus one (the step whose motion completed the task)."""
    if success_since is None:
        return None
    return max(0, int(np.searchsorted(np.asarray(step_times), success_since, side="left")) - 1)


def parse_range(text: str) -> list[int]:
    """``"0-2,5"`` -> [0, 1, 2, 5]."""
    out: list[int] = []
    for part in filter(None, (p.strip() for p in text.split(","))):
        a, _, b = part.partition("-")
        out.extend(range(int(a), int(b) + 1) if b else [int(a)])
    return out


def main(argv: Optional[Sequence[str]] = None) -> int:
    from ..core.params import build_from_params, load_params
    from ..paths import config_path
    from . import report

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robot", default="piper", choices=("piper", "panda"))
    ap.add_argument("--config", help="params file (default: config/<robot>.yaml of this package)")
    ap.add_argument("--modes", default=",".join(MODES))
    ap.add_argument("--layouts", default="0-9")
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--failures", default="noise=0.2", help='e.g. "none", "noise=0.3,placement_bias=0.03:0"')
    ap.add_argument("--max-steps", type=int, default=300)
    ap.add_argument("--schedule", help='run through the node\'s execution path with this chunk schedule, e.g. '
                                       '"H=16,k=8,m=2,latency=0.3,jitter=0.05" ("single": one step per observation)')
    ap.add_argument("--chunk-seam", help="the node's chunk_seam for --schedule: replace, ensemble, crossfade or carry")
    from .learned import POLICIES

    ap.add_argument("--policy", default="expert", choices=POLICIES,
                    help="the stand-in: the scripted expert or the behaviour-cloning MLP (sim/learned.py)")
    args = ap.parse_args(argv)
    robot, base, rest = build_from_params(load_params(args.config or config_path(f"{args.robot}.yaml")))
    failures = FailureModes.parse(args.failures)
    schedule = ChunkSchedule.parse(args.schedule) if args.schedule else None
    h = Harness(robot, base, node_params={**rest, **({"chunk_seam": args.chunk_seam} if args.chunk_seam else {})})
    specs = [EpisodeSpec(m, lay, s, failures, args.max_steps, schedule, args.policy) for m in args.modes.split(",")
             for lay in parse_range(args.layouts) for s in parse_range(args.seeds)]
    t0 = time.perf_counter()
    logs = h.sweep(specs, progress=lambda g: print(f"  {g.label:<48} success {g.success!s:<5} steps {g.steps}",
                                                    file=sys.stderr))
    wall = time.perf_counter() - t0
    sim_time = sum(g.steps for g in logs) * h.policy_period
    print(report.format_table(report.summarize(logs)))
    print(f"{len(logs)} episodes, {sim_time:.1f} s simulated in {wall:.1f} s wall: real-time factor {sim_time / wall:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
