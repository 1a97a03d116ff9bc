# Agilex Piper: parameters of actionground_node (ROS 2 params file; also read
# without ROS by the core demo and tests). Every corrector parameter with its
# unit and bounds: README "Parameters".
actionground_node:
  ros__parameters:
    robot: piper
    dh_is_offset: 1            # piper_sdk joint-zero convention of the firmware (1: current)
    mode: actionground_el
    action:
      position_scale: 0.05     # [m/unit]  LIBERO / OpenVLA convention
      rotation_scale: 0.5      # [rad/unit]
      gripper_open: -1.0
      gripper_closed: 1.0
      policy_period: 0.05      # [s] 20 Hz policy
    correction:
      grasp_waypoint_offset: [0.0, 0.0, 0.02]   # [m] grasp point above the object's base
    execution:
      ik_damping: 0.02
      max_joint_step: 0.5      # [rad] continuity guard per policy step
      position_margin: 0.05    # [rad]
