# Issue 18/19 (the goal smoother's residual): the interfaces protocol on held-out seeds 5-6,
# baseline and actionground_adaptive only (the reference pairs of docs/results' section 10).
#   scripts/evaluate config/eval_smoother.yaml --out /tmp/eval_smoother --only interfaces_heldout   (or interfaces_tuning: seeds 0-1)
output: /tmp/eval_smoother
defaults:
  sims: [scene]
  robots: [piper, panda]
  layouts: "0-9"
  seeds: "5-6"
  max_steps: 300
  baseline: baseline
variants:
  baseline: {mode: baseline}
  actionground_adaptive: {mode: actionground_adaptive, smoothing.slope_significance: 9.0}
  baseline_ee_delta: {mode: baseline, action.interface: ee_delta}
  adaptive_ee_delta: {mode: actionground_adaptive, action.interface: ee_delta, smoothing.slope_significance: 9.0}
  baseline_ee_absolute: {mode: baseline, action.interface: ee_absolute}
  adaptive_ee_absolute: {mode: actionground_adaptive, action.interface: ee_absolute, smoothing.slope_significance: 9.0}
  baseline_joint_absolute: {mode: baseline, action.interface: joint_absolute}
  adaptive_joint_absolute: {mode: actionground_adaptive, action.interface: joint_absolute, smoothing.slope_significance: 9.0}
  baseline_joint_velocity: {mode: baseline, action.interface: joint_velocity}
  adaptive_joint_velocity: {mode: actionground_adaptive, action.interface: joint_velocity, smoothing.slope_significance: 9.0}
protocols:
  interfaces_heldout:
    kind: noise_sweep
    title: "Every action interface on held-out seeds 5-6: jerk growth and success from XY noise 0 to 0.2"
    variants: [baseline, actionground_adaptive, baseline_ee_delta, adaptive_ee_delta, baseline_ee_absolute, adaptive_ee_absolute, baseline_joint_absolute, adaptive_joint_absolute, baseline_joint_velocity, adaptive_joint_velocity]
    baselines: {adaptive_ee_delta: baseline_ee_delta, adaptive_ee_absolute: baseline_ee_absolute, adaptive_joint_absolute: baseline_joint_absolute, adaptive_joint_velocity: baseline_joint_velocity}
    noise: [0, 0.2]
  # The seeds the cause was found on (0-1, docs/results' section 10): the same cells.
  interfaces_tuning:
    kind: noise_sweep
    title: "Every action interface on seeds 0-1 (where the cause was found): jerk growth and success from XY noise 0 to 0.2"
    variants: [baseline, actionground_adaptive, baseline_ee_delta, adaptive_ee_delta, baseline_ee_absolute, adaptive_ee_absolute, baseline_joint_absolute, adaptive_joint_absolute, baseline_joint_velocity, adaptive_joint_velocity]
    baselines: {adaptive_ee_delta: baseline_ee_delta, adaptive_ee_absolute: baseline_ee_absolute, adaptive_joint_absolute: baseline_joint_absolute, adaptive_joint_velocity: baseline_joint_velocity}
    noise: [0, 0.2]
    seeds: "0-1"
