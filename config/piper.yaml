# Agilex Piper: parameters of actionground_node (ROS 2 params file; also read
# without ROS by the core demo and tests). Every corrector parameter with its
# unit and bounds: docs/parameters.md.
actionground_node:
  ros__parameters:
    robot: piper
    dh_is_offset: 1            # piper_sdk joint-zero convention of the firmware (1: current)
    base_frame: base_link
    # The official Piper driver publishes feedback on joint_states_single and takes
    # COMMANDS on /joint_states: never read /joint_states as feedback on a Piper.
    joint_states_topic: joint_states_single
    joint_state_period: 0.005          # [s] Piper feedback at 200 Hz
    joint_state_hold_periods: 3        # stale after 15 ms: hold
    joint_state_fault_timeout: 0.05    # [s] stale after 50 ms: fault
    action_timeout: 0.1                # [s] no action for 0.1 s: smooth halt, hold
    mode: actionground_el
    action:
      position_scale: 0.05     # [m/unit]  LIBERO / OpenVLA convention
      rotation_scale: 0.5      # [rad/unit]
      gripper_open: -1.0
      gripper_closed: 1.0
      policy_period: 0.05      # [s] 20 Hz policy
    phase:
      # 'grasp': "lifted" from what the robot measures (gripper commanded closed and its
      # measured opening stopped on the object, object risen 1 cm above where it was when
      # the gripper closed); a resting object never reads as lifted, on the table, a box or the plate.
      # 'table' is the paper's literal rule (z_lift = table top + 1 cm), which reads the
      # resting cube's centre (17.5 mm up) as lifted. docs/method.md.
      lift_reference: grasp
    correction:
      grasp_waypoint_offset: [0.0, 0.0, -0.005]   # [m] TCP at the grasp relative to the object position (the cube centre, as the MuJoCo scene publishes)
    dynamics:
      # Reflected rotor inertia on diag M(q) (corrector) and in the MuJoCo scene: Menagerie's 0.005
      # on every joint (AgileX publishes none). Branch B stays one-hot on joint6 with it; 'robosuite'
      # (the paper's simulator, 5.0/(i+1)) makes it one-hot on the gripper channel. docs/method.md,
      # "The method, and where we decided".
      armature: menagerie
    execution:
      ik_damping: 0.02
      max_joint_step: 0.5      # [rad] continuity guard per policy step
      position_margin: 0.05    # [rad]
    workspace:
      # The workspace guard (docs/method.md, "Workspace guard"): every step's end-effector goal
      # stays in this base-frame box and table_margin above the table plane (table_height).
      # The Piper reaches ~0.63 m from its base; measure your own cell and tighten the box.
      enabled: true
      table_margin: 0.005      # [m] tool point (and a held object's reported centre) above the table
      box_min: [-0.65, -0.65, -0.05]   # [m] x, y, z
      box_max: [0.65, 0.65, 0.75]      # [m]
