# A minute-long evaluation for CI and a first look: scripts/evaluate config/evaluation_smoke.yaml
output: /tmp/actionground_eval_smoke
defaults:
  sims: [scene]
  robots: [piper]
  layouts: "0"
  seeds: "0-1"
  max_steps: 60
variants:
  baseline: {mode: baseline}
  actionground_el: {mode: actionground_el}
  actionground_adaptive: {mode: actionground_adaptive}
protocols:
  modes:
    kind: modes
    title: "Modes (smoke)"
    variants: [baseline, actionground_el, actionground_adaptive]
    failures: [none, noise=0.2]
  noise_sweep:
    kind: noise_sweep
    title: "Noise sweep (smoke)"
    variants: [baseline, actionground_adaptive]
    noise: [0, 0.4]
