# The learned stand-in (issue 19, item 3): the behaviour-cloning MLP of the scripted expert
# (sim/learned.py; trained by python -m actionground_ros.sim.learned_train on demonstration
# seeds 1000+, disjoint from these), single step and chunked (16 inferred, 8 executed), clean
# and with i.i.d. XY noise 0.2, under baseline: how well the clone itself does the task.
#   scripts/evaluate config/evaluation_learned.yaml
output: docs/results/learned
defaults:
  sims: [scene]
  robots: [piper, panda]
  layouts: "0-9"
  seeds: "0-4"
  max_steps: 300
  baseline: baseline
variants:
  baseline: {mode: baseline}
protocols:
  learned:
    kind: modes
    title: "Learned stand-in, single step (behaviour clone of the expert), baseline"
    policy: learned
    variants: [baseline]
    failures: [none, noise=0.2]
  learned_chunk:
    kind: modes
    title: "Learned stand-in, chunked (H = 16, 8 executed per inference), baseline"
    policy: learned_chunk
    variants: [baseline]
    failures: [none, noise=0.2]
