# An openpi ALOHA-style server (pi0_aloha / pi05_aloha layout: openpi's examples/aloha_real
# and src/openpi/policies/aloha_policy.py) with a checkpoint fine-tuned on Piper data, the
# Piper as ALOHA's left arm, driving one Piper. Give the file to both nodes (each reads its
# own section), after the robot's file:
#
#   ros2 run actionground_ros actionground_node --ros-args \
#       --params-file config/piper.yaml --params-file config/openpi_aloha_piper.yaml
#   ros2 run actionground_ros policy_client --ros-args \
#       --params-file config/openpi_aloha_piper.yaml -p server_uri:=ws://HOST:8000
#
# The server answers (H, 14) absolute joint positions, bimanual:
#   [left 6 joints [rad], left gripper, right 6 joints, right gripper]
# each gripper normalized 0 closed .. 1 open (aloha_real/real_env.py). The observation is
# {"state": (14,) in the same layout, "images": {"cam_high", "cam_low", "cam_left_wrist",
# "cam_right_wrist"}: uint8 (3, 224, 224) each, any subset with cam_high, "prompt"}.
policy_client:
  ros__parameters:
    robot: piper
    action_interface: joint_absolute # the node's action.interface: joint1..joint6, gripper
    action_indices: "0-6"            # the left arm's 6 joints and gripper of the 14
    gripper_scale: -2.0              # 0 closed .. 1 open -> -1 open .. +1 closed: 1 - 2 g
    gripper_offset: 1.0
    state_key: state
    state_layout: joint_pos,gripper_opening
    state_indices: "0-6"             # our arm as the left one
    state_size: 14                   # the right arm's 7 values are 0
    image_key: images.cam_high       # a '.' nests: observation["images"]["cam_high"]
    wrist_image_key: images.cam_left_wrist
    image_layout: chw                # AlohaInputs reads [channel, height, width]
    prompt_key: prompt
    policy_period: 0.02              # ALOHA's 50 Hz
    replan_steps: 25                 # examples/aloha_real: action_horizon 25 of pi0's 50
actionground_node:
  ros__parameters:
    action:
      interface: joint_absolute
      policy_period: 0.02
      gripper_open: -1.0
      gripper_closed: 1.0
