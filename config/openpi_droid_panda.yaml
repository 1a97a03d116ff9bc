# An openpi DROID server (pi0_droid, pi0_fast_droid, pi05_droid: openpi's examples/droid/main.py
# and src/openpi/policies/droid_policy.py) driving the Franka Panda. Give the file to both
# nodes (each reads its own section), after the robot's file:
#
#   ros2 run actionground_ros actionground_node --ros-args \
#       --params-file config/panda.yaml --params-file config/openpi_droid_panda.yaml
#   ros2 run actionground_ros policy_client --ros-args \
#       --params-file config/openpi_droid_panda.yaml -p server_uri:=ws://HOST:8000
#
# The server answers (10, 8) (pi05_droid: (15, 8)): 7 joint velocities, normalized as DROID's
# RobotEnv(action_space="joint_velocity") takes them (droid/robot_ik/robot_ik_solver.py: a
# joint moves 0.2 rad per unit in one 1/15 s control step: 3 rad/s per unit), then the gripper
# position, 0 open .. 1 closed (droid/franka/robot.py: width = max_width * (1 - command)).
# The observation: observation/exterior_image_1_left and observation/wrist_image_left (uint8
# (224, 224, 3)), observation/joint_position (7), observation/gripper_position (1: 0 open ..
# 1 closed), prompt. (openpi's DROID finetunes with DroidActionSpace.JOINT_POSITION answer
# absolute joint positions instead: action_interface joint_absolute, motion_scale 1.)
policy_client:
  ros__parameters:
    robot: panda
    action_interface: joint_velocity # the node's action.interface: panda_joint1..7, gripper
    action_indices: ""               # all 8
    motion_scale: 3.0                # 0.2 rad per unit per step at 15 Hz: 0.2 / policy_period rad/s
    gripper_scale: 2.0               # 0 open .. 1 closed -> -1 open .. +1 closed: 2 g - 1
    gripper_offset: -1.0
    state_key: observation/joint_position
    state_layout: joint_pos
    extra_state_key: observation/gripper_position
    extra_state_layout: gripper_closure
    image_key: observation/exterior_image_1_left
    wrist_image_key: observation/wrist_image_left
    image_layout: hwc
    prompt_key: prompt
    policy_period: 0.0666666667      # DROID's 15 Hz
    replan_steps: 8                  # examples/droid: open_loop_horizon 8
actionground_node:
  ros__parameters:
    action:
      interface: joint_velocity
      policy_period: 0.0666666667
      gripper_open: -1.0
      gripper_closed: 1.0
