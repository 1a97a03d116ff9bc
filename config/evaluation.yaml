# The default evaluation (issue 10): scripts/evaluate [this file] writes docs/results/.
# Variants are corrector parameters over config/<robot>.yaml; protocols say what runs.
# Episodes shared by protocols (same key) run once. docs/evaluation.md.
output: docs/results
defaults:
  sims: [scene]
  robots: [piper, panda]
  layouts: "0-9"
  seeds: "0-4"
  max_steps: 300
  baseline: baseline
variants:
  baseline: {mode: baseline}
  temporal: {mode: temporal}
  actionground: {mode: actionground}
  actionground_el: {mode: actionground_el}
  actionground_adaptive: {mode: actionground_adaptive}
  # Ablation of the new mode: the smoothing alone, no Branch A/B.
  smoothing_only: {mode: baseline, smoothing.enabled: true}
  # The paper's future work (its section V)
  el_constant: {mode: actionground_el, blend.weighting: constant}
  el_lambda: {mode: actionground_el, blend.weighting: lambda}
  # Gate at the measured clean mean residual (Piper ~5.7 N m, Panda ~34.6 N m; the paper's
  # 0.05 N m is below every step's residual here, so its gate always fires).
  el_gated:
    mode: actionground_el
    blend.gated: true
    per_robot: {piper: {blend.residual_eps: 5.7}, panda: {blend.residual_eps: 34.6}}
  el_phase_memory: {mode: actionground_el, phase.phase_memory: true}
  # Armature (reflected rotor inertia on diag M; the scene's plant takes the same): Menagerie is the
  # configs' default; none and robosuite's 5.0/(i+1) (the paper's simulator) for item 3.
  el_armature_none: {mode: actionground_el, dynamics.armature: none}
  el_armature_robosuite: {mode: actionground_el, dynamics.armature: robosuite}
  baseline_armature_robosuite: {mode: baseline, dynamics.armature: robosuite}
  # Sensitivity of actionground_adaptive to its own parameters (defaults: q 0.002, q_u 0.0002, 2 stages,
  # guidance 0.8). adaptive_level is the local-level filter (no slope state) with q 0.01, the default
  # before the slope state: it smooths a stationary goal more but slows a policy whose goal moves steadily.
  adaptive_level: {mode: actionground_adaptive, smoothing.slope_noise: 0.0, smoothing.process_noise: 0.01}
  adaptive_q_0.0005: {mode: actionground_adaptive, smoothing.process_noise: 0.0005}
  adaptive_q_0.01: {mode: actionground_adaptive, smoothing.process_noise: 0.01}
  adaptive_slope_0.00005: {mode: actionground_adaptive, smoothing.slope_noise: 0.00005}
  adaptive_slope_0.001: {mode: actionground_adaptive, smoothing.slope_noise: 0.001}
  adaptive_1_stage: {mode: actionground_adaptive, smoothing.stages: 1}
  adaptive_no_guidance: {mode: actionground_adaptive, correction.place_guidance: 0.0}
  el_cap_0.1: {mode: actionground_el, blend.cap: 0.1}
  el_cap_0.2: {mode: actionground_el, blend.cap: 0.2}
  el_cap_0.5: {mode: actionground_el, blend.cap: 0.5}
  el_cap_1.0: {mode: actionground_el, blend.cap: 1.0}
  # The same modes on every action interface the node reads (issue 18): the stand-in's action is
  # written in the interface at the measured state (sim/interface_out.py), as a policy of that space would.
  baseline_ee_delta: {mode: baseline, action.interface: ee_delta}
  el_ee_delta: {mode: actionground_el, action.interface: ee_delta}
  adaptive_ee_delta: {mode: actionground_adaptive, action.interface: ee_delta}
  baseline_ee_absolute: {mode: baseline, action.interface: ee_absolute}
  el_ee_absolute: {mode: actionground_el, action.interface: ee_absolute}
  adaptive_ee_absolute: {mode: actionground_adaptive, action.interface: ee_absolute}
  baseline_joint_absolute: {mode: baseline, action.interface: joint_absolute}
  el_joint_absolute: {mode: actionground_el, action.interface: joint_absolute}
  adaptive_joint_absolute: {mode: actionground_adaptive, action.interface: joint_absolute}
  baseline_joint_velocity: {mode: baseline, action.interface: joint_velocity}
  el_joint_velocity: {mode: actionground_el, action.interface: joint_velocity}
  adaptive_joint_velocity: {mode: actionground_adaptive, action.interface: joint_velocity}
  # Seam strategies of the node's execution path (issue 19; WatchdogConfig.chunk_seam), for the
  # chunks protocol: a new strategy is one line here and its name in chunks.variants.
  seam_replace: {mode: baseline, chunk_seam: replace}
  seam_ensemble: {mode: baseline, chunk_seam: ensemble}
  seam_crossfade: {mode: baseline, chunk_seam: crossfade}
  seam_carry: {mode: baseline, chunk_seam: carry}
  adaptive_replace: {mode: actionground_adaptive, chunk_seam: replace}
  # The orientation a delta policy's rotation is relative to (execution.orientation_reference):
  # the held goal instead of the measured orientation, alone and with the smoother's slope shrinking.
  baseline_goal: {mode: baseline, execution.orientation_reference: goal}
  el_goal: {mode: actionground_el, execution.orientation_reference: goal}
  adaptive_goal: {mode: actionground_adaptive, execution.orientation_reference: goal}
  adaptive_c9: {mode: actionground_adaptive, smoothing.slope_significance: 9.0}
  adaptive_c9_goal: {mode: actionground_adaptive, smoothing.slope_significance: 9.0, execution.orientation_reference: goal}
protocols:
  modes:
    kind: modes
    title: "1. Modes per layout and aggregate (clean expert and XY noise 0.2)"
    description: >
      The paper's per-task and gain tables: every mode on the 10 layouts x 5 seeds of each robot,
      paired by layout, seed and noise draw.
    variants: [baseline, temporal, actionground, actionground_el, actionground_adaptive, smoothing_only]
    failures: [none, noise=0.2]
  noise_sweep:
    kind: noise_sweep
    title: "2. Gaussian XY action-noise sweep (paper: baseline jerk +175 %, ActionGround +17 % from 0 to 0.4)"
    variants: [baseline, temporal, actionground, actionground_el, actionground_adaptive]
    noise: [0, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4]
    seeds: "0"
  placement_bias:
    kind: placement_bias
    title: "3. Injected placement-phase bias (paper: 35 % -> 95 %)"
    description: >
      The policy aims 6.5 cm beside the plate centre (plate radius 6 cm): 10 layouts x 2 seeds. With
      coarse_place 0.08 the stand-in judges its arrival above the plate to 8 cm horizontally (as a VLA
      does from images) and releases where the hand is; the strict stand-in (second cell) waits for its
      own biased point within 1 cm, so any correction that moves the hand there stalls it.
    variants: [baseline, temporal, actionground, actionground_el, actionground_adaptive]
    failures: ["placement_bias=0.065:0,coarse_place=0.08", "placement_bias=0.065:0"]
    seeds: "0-1"
  future_work:
    kind: variants
    title: "4. The paper's future work: weights, gate, phase memory (XY noise 0.2)"
    variants: [actionground_el, el_constant, el_lambda, el_gated, el_phase_memory]
    baseline: actionground_el
    failures: [noise=0.2]
    seeds: "0-1"
  armature:
    kind: variants
    title: "5a. Branch B as a function of armature (XY noise 0.2)"
    description: >
      What Branch B's weights do depends on the armature on diag M (benchmarks/branch_b_weights.py prints
      the weights): none, Menagerie (the configs' default) and robosuite's. The plant of the scene takes the
      same armature, so each armature has its own baseline.
    variants: [baseline, el_armature_none, actionground_el, baseline_armature_robosuite, el_armature_robosuite]
    failures: [noise=0.2]
    seeds: "0-1"
  adaptive_sensitivity:
    kind: noise_sweep
    title: "5b. actionground_adaptive: sensitivity to its process noises q and q_u, its stages, its place guidance"
    variants: [baseline, actionground_adaptive, adaptive_level, adaptive_q_0.0005, adaptive_q_0.01, adaptive_slope_0.00005, adaptive_slope_0.001, adaptive_1_stage, adaptive_no_guidance]
    noise: [0, 0.05, 0.2, 0.4]
    seeds: "0"
  cap:
    kind: variants
    title: "5. Sensitivity to the blend cap c (XY noise 0.2)"
    variants: [baseline, actionground_el, el_cap_0.1, el_cap_0.2, el_cap_0.5, el_cap_1.0]
    failures: [noise=0.2]
    seeds: "0-1"
  interfaces:
    kind: noise_sweep
    title: "10. Every action interface: jerk growth and success from XY noise 0 to 0.2, per interface"
    description: >
      The modes on each action space the node reads (action.interface): the expert's action written in
      that space at the measured joint state, the noise added before (in policy units, as on the default
      interface). Each mode is compared with baseline on the same interface (its reference column).
    variants: [baseline, actionground_el, actionground_adaptive, baseline_ee_delta, el_ee_delta, adaptive_ee_delta, baseline_ee_absolute, el_ee_absolute, adaptive_ee_absolute, baseline_joint_absolute, el_joint_absolute, adaptive_joint_absolute, baseline_joint_velocity, el_joint_velocity, adaptive_joint_velocity]
    baselines: {el_ee_delta: baseline_ee_delta, adaptive_ee_delta: baseline_ee_delta, el_ee_absolute: baseline_ee_absolute, adaptive_ee_absolute: baseline_ee_absolute, el_joint_absolute: baseline_joint_absolute, adaptive_joint_absolute: baseline_joint_absolute, el_joint_velocity: baseline_joint_velocity, adaptive_joint_velocity: baseline_joint_velocity}
    noise: [0, 0.2]
    seeds: "0-1"
  # LIBERO-Spatial (Panda, its 10 tasks; seeds are official init-state indices), the paper's own
  # benchmark: the same protocols, run in .venv-libero (scripts/install_libero) by the same code.
  libero_noise_endpoints:
    kind: noise_sweep
    title: "6. LIBERO-Spatial: jerk growth from sigma 0 to 0.4"
    description: >
      adaptive_level is actionground_adaptive without the goal's velocity state (its default before):
      behind OSC, which follows only part of each step, it lags the steadily moving goal and slows the arm.
    sims: [libero]
    robots: [panda]
    variants: [baseline, temporal, actionground, actionground_el, actionground_adaptive, adaptive_level]
    noise: [0, 0.4]
    seeds: "0"
  libero_placement_bias:
    kind: placement_bias
    title: "7. LIBERO-Spatial: injected placement bias"
    description: >
      The policy aims 8 cm beside the plate (LIBERO's plate is larger than our scene's); coarse_place 0.12.
    sims: [libero]
    robots: [panda]
    variants: [baseline, temporal, actionground, actionground_el, actionground_adaptive]
    failures: ["placement_bias=0.08:0,coarse_place=0.12"]
    seeds: "0-1"
  libero_noise_sweep:
    kind: noise_sweep
    title: "8. LIBERO-Spatial: the full XY action-noise sweep"
    sims: [libero]
    robots: [panda]
    variants: [baseline, temporal, actionground, actionground_el, actionground_adaptive]
    noise: [0, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4]
    seeds: "0"
  libero_modes:
    kind: modes
    title: "9. LIBERO-Spatial: modes per task and aggregate"
    sims: [libero]
    robots: [panda]
    variants: [baseline, temporal, actionground, actionground_el, actionground_adaptive]
    failures: [none, noise=0.2]
  chunks:
    kind: chunks
    title: "11. Chunked, late policy: seam strategy x inference latency x error model (node's execution path)"
    description: >
      The chunked scripted expert (16-step chunks, a new observation every 8 steps) run through the
      node's ExecutionSupervisor and streamer in lockstep (sim.lockstep), each chunk stamped with its
      observation's time so the steps that elapsed during inference are skipped, at latency 0, 100 and
      300 ms, clean and with per-chunk offsets of sigma 0.2 (each chunk's plan offset on its own: the
      chunks disagree at the seams). Seam jerk is the end-effector jerk within +-2 policy steps of a
      seam, between-seam jerk the rest; idle time is the time the arm had no due step.
    variants: [seam_replace, seam_ensemble, seam_crossfade, seam_carry, adaptive_replace]
    baseline: seam_replace
    failures: [none, chunk_offset=0.2]
    schedules: ["H=16,k=8,latency=0", "H=16,k=8,latency=0.1", "H=16,k=8,latency=0.3"]
    seeds: "0-1"
  structured_noise:
    kind: error_models
    title: "12. Structured action errors: AR(1) drift, per-chunk offsets, mode switches x mode"
    description: >
      The single-step scripted expert with the error models of sim.policies.FailureModes, each from its
      own random stream of the episode seed (paired across modes): AR(1) drift (rho 0.9, sigma 0.4),
      per-chunk offsets (sigma 0.2, a new offset every 8 steps), mode switches (a lateral detour of 0.2
      action units whose side alternates every 8 steps), i.i.d. XY noise 0.2, and clean. Jerk growth is
      from clean to each error model, per mode, and its ratio to baseline's growth.
    variants: [baseline, smoothing_only, actionground_el, actionground_adaptive]
    failures: [none, "drift=0.9:0.4", chunk_offset=0.2, mode_switch=0.2, noise=0.2]
    seeds: "0-1"
  learned:
    kind: modes
    title: "13. Learned stand-in (behaviour clone of the expert, single step) x mode"
    description: >
      The behaviour-cloning MLP of sim.learned (trained by python -m actionground_ros.sim.learned_train on
      demonstration seeds 1000+, disjoint from these; a memoryless clone: it never reopens a gripper it
      closed on nothing), clean and with i.i.d. XY noise 0.2, paired by layout, seed and noise draw.
    policy: learned
    variants: [baseline, smoothing_only, actionground_el, actionground_adaptive]
    failures: [none, noise=0.2]
    seeds: "0-1"
  learned_chunk:
    kind: modes
    title: "14. Learned stand-in, chunked (H = 16, 8 executed open loop per inference) x mode"
    description: >
      The same clone with a 16-step chunk head, 8 steps executed per inference (ACT's way), through the
      corrector one step at a time, clean and with i.i.d. XY noise 0.2.
    policy: learned_chunk
    variants: [baseline, smoothing_only, actionground_el, actionground_adaptive]
    failures: [none, noise=0.2]
    seeds: "0-1"
  orientation:
    kind: noise_sweep
    title: "15. The orientation reference of delta actions (execution.orientation_reference) and the smoother's slope shrinking: jerk growth and success from XY noise 0 to 0.2"
    description: >
      The scripted expert commands no rotation. With the measured orientation as each step's reference
      (the default, LIBERO's rule) the arm's tracking errors add up in the tool's orientation; with the held
      goal (re-anchored beyond 0.2 rad) they do not. adaptive_c9 is actionground_adaptive with
      smoothing.slope_significance 9. Each goal variant is compared with baseline_goal.
    variants: [baseline, actionground_el, actionground_adaptive, adaptive_c9, baseline_goal, el_goal, adaptive_goal, adaptive_c9_goal]
    baselines: {el_goal: baseline_goal, adaptive_goal: baseline_goal, adaptive_c9_goal: baseline_goal}
    noise: [0, 0.2]
    seeds: "0-4"
  learned_orientation:
    kind: modes
    title: "16. Learned stand-in (single step): the orientation reference and the slope shrinking x mode"
    description: >
      Section 13's clone, clean and with i.i.d. XY noise 0.2: actionground_adaptive with the smoother's
      slope shrinking (adaptive_c9: smoothing.slope_significance 9) and every mode with
      execution.orientation_reference goal; paired by layout, seed and noise draw.
    policy: learned
    variants: [baseline, actionground_el, actionground_adaptive, adaptive_c9, baseline_goal, el_goal, adaptive_goal, adaptive_c9_goal]
    failures: [none, noise=0.2]
    seeds: "0-1"
  learned_chunk_orientation:
    kind: modes
    title: "17. Learned stand-in, chunked (H = 16, 8 executed per inference): the orientation reference and the slope shrinking x mode"
    description: >
      Section 14's chunk clone, clean and with i.i.d. XY noise 0.2: adaptive_c9 (slope shrinking) and every
      mode with execution.orientation_reference goal.
    policy: learned_chunk
    variants: [baseline, actionground_el, actionground_adaptive, adaptive_c9, baseline_goal, el_goal, adaptive_goal, adaptive_c9_goal]
    failures: [none, noise=0.2]
    seeds: "0-1"
