# actionground_node in front of AgileX's own ROS 2 driver (piper_ros, node
# piper_ctrl_single_node, `ros2 launch piper start_single_piper.launch.py`) instead of
# our piper_can_bridge. Overrides only: give it after the robot's file,
#
#   ros2 run actionground_ros actionground_node --ros-args \
#       --params-file config/piper.yaml --params-file config/piper_ros.yaml
#
# What piper_ros speaks (its piper_ctrl_single_node.py):
#   - feedback on joint_states_single: joint1..joint6 [rad] and `gripper`, the opening in
#     metres of stroke (0 closed .. 0.07 open: both fingers' travel, 0.035 each), stamped
#     with the SDK's receive time; 7 names but only 6 velocities (the arm's).
#   - commands on joint_ctrl_single, which its launch file remaps to /joint_states:
#     joint1..joint6 by name, and the gripper as position[6] in metres of stroke (by index:
#     the 7th entry must be the gripper). A message without velocities runs at speed 100 %;
#     one without a 7th entry closes the gripper (so the gripper is always in our command once
#     it is measured, which is from the first sample on).
#   - end_pose / end_pose_stamped: its own end-effector pose (ours: actionground/ee_pose).
actionground_node:
  ros__parameters:
    joint_states_topic: joint_states_single
    joint_command_topic: /joint_states
    # One `gripper` joint in metres of stroke, in and out (RobotModel.gripper_stroke /
    # finger_from_stroke: stroke = 2 * joint7 on the Piper).
    gripper_interface: stroke
    gripper_stroke_joint: gripper
    # piper_ros's joint_states_single has 7 names and 6 velocities: taken, arm velocities only.
    joint_states_partial_fields: true
    # piper_ros stamps feedback with the SDK's wall-clock receive time at 200 Hz, like our bridge.
    joint_state_period: 0.005
