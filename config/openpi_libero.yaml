# An openpi LIBERO server (pi0_libero, pi0_fast_libero, pi05_libero: openpi's
# examples/libero/main.py and src/openpi/policies/libero_policy.py) in front of
# actionground_node. These are policy_client's defaults, written out; give the file to both
# nodes (each reads its own section), after the robot's file:
#
#   ros2 run actionground_ros actionground_node --ros-args \
#       --params-file config/piper.yaml --params-file config/openpi_libero.yaml
#   ros2 run actionground_ros policy_client --ros-args \
#       --params-file config/openpi_libero.yaml -p server_uri:=ws://HOST:8000
#
# The server answers (10, 7): delta end effector in LIBERO's normalized units
# [dx, dy, dz, droll, dpitch, dyaw] and the gripper, -1 open .. +1 closed (robosuite's).
policy_client:
  ros__parameters:
    action_interface: ee_delta_normalized
    action_indices: ""               # all 7 (LiberoOutputs returns the first 7 of the model's 32)
    state_key: observation/state
    state_layout: eef_pos,eef_axis_angle,gripper_qpos   # 8 values
    image_key: observation/image
    wrist_image_key: observation/wrist_image
    image_layout: hwc
    prompt_key: prompt
    policy_period: 0.05              # LIBERO's 20 Hz
    replan_steps: 5                  # examples/libero: replan_steps 5 of a 10-step chunk
actionground_node:
  ros__parameters:
    action:
      interface: ee_delta_normalized
      policy_period: 0.05
      gripper_open: -1.0
      gripper_closed: 1.0
