# Franka Panda: parameters of actionground_node (ROS 2 params file; also read
# without ROS by the core demo and tests).
actionground_node:
  ros__parameters:
    robot: panda
    mode: actionground_el
    action:
      position_scale: 0.05     # [m/unit]
      rotation_scale: 0.5      # [rad/unit]
      gripper_open: -1.0
      gripper_closed: 1.0
      policy_period: 0.05      # [s]
    correction:
      grasp_waypoint_offset: [0.0, 0.0, 0.02]   # [m]
    execution:
      ik_damping: 0.02
      max_joint_step: 0.5      # [rad]
      position_margin: 0.05    # [rad]
