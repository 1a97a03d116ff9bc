# Deliberately broken: actionground_node must refuse to configure and name every
# problem (a test loads it). Do not use.
actionground_node:
  ros__parameters:
    robot: piper
    mode: actionground_turbo           # not a mode
    action_timeout: -1.0               # out of range
    blend:
      cap: 1                           # integer where a double is expected
      weighting: inertia
    phase:
      grasp_radius: 0.0                # must be > 0
    execution:
      ik_damping: 0.02
    joint_state_priod: 0.005           # typo: unknown parameter
