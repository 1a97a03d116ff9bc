# Agilex Piper with a joint-space policy (ACT, SmolVLA, pi0 ALOHA-style, LeRobot's Piper joint
# schema joint_1.pos .. joint_6.pos + gripper.pos): config/piper.yaml with the joint interface.
# Use both files, this one last:
#   ros2 run actionground_ros actionground_node --ros-args --params-file config/piper.yaml \
#       --params-file config/piper_joint.yaml
actionground_node:
  ros__parameters:
    action:
      interface: joint_absolute   # [joint1 .. joint6] rad in the model's order, then the gripper
      gripper_open: 1.0           # LeRobot: gripper.pos 1 open, 0 closed
      gripper_closed: 0.0
