# Franka Panda: parameters of actionground_node (ROS 2 params file; also read
# without ROS by the core demo and tests).
actionground_node:
  ros__parameters:
    robot: panda
    base_frame: panda_link0
    joint_states_topic: joint_states
    joint_state_period: 0.001          # [s] franka_ros2 state at 1 kHz
    joint_state_hold_periods: 3
    joint_state_fault_timeout: 0.02    # [s] Franka's own limit is 20 lost packets
    action_timeout: 0.1
    mode: actionground_el
    action:
      position_scale: 0.05     # [m/unit]
      rotation_scale: 0.5      # [rad/unit]
      gripper_open: -1.0
      gripper_closed: 1.0
      policy_period: 0.05      # [s]
    phase:
      # 'grasp': "lifted" from what the robot measures (gripper commanded closed and its
      # measured opening stopped on the object, object risen 1 cm above where it was when
      # the gripper closed); a resting object never reads as lifted, on the table, a box or the plate.
      # 'table' is the paper's literal rule (z_lift = table top + 1 cm), which reads the
      # resting cube's centre (17.5 mm up) as lifted. docs/method.md.
      lift_reference: grasp
    correction:
      grasp_waypoint_offset: [0.0, 0.0, 0.01]   # [m] TCP at the grasp relative to the object position (its centre)
    dynamics:
      # Reflected rotor inertia on diag M(q) (corrector) and in the MuJoCo scene: Menagerie's 0.1 on
      # every joint (Franka publishes none). Branch B: 0.78 on joint7 (the gripper channel) at the start
      # pose; 'robosuite' (the paper's simulator and LIBERO, 5.0/(i+1)) spreads it to 0.08..0.26.
      # docs/method.md, "The method, and where we decided".
      armature: menagerie
    execution:
      ik_damping: 0.02
      max_joint_step: 0.5      # [rad]
      position_margin: 0.05    # [rad]
    workspace:
      # The workspace guard (docs/method.md, "Workspace guard"): every step's end-effector goal
      # stays in this base-frame box and table_margin above the table plane (table_height).
      # The Panda reaches ~0.855 m from its base; measure your own cell and tighten the box.
      enabled: true
      table_margin: 0.005      # [m] tool point (and a held object's reported centre) above the table
      box_min: [-0.9, -0.9, -0.05]   # [m] x, y, z
      box_max: [0.9, 0.9, 1.2]       # [m]
