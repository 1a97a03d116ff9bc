"""Conversions between ROS 2 messages and ActionGround core types.

The only code that knows both ROS messages (``std_msgs``, ``sensor_msgs``,
``geometry_msgs``, ``trajectory_msgs``, ``diagnostic_msgs``) and
:mod:`actionground_ros.core`. Pure functions: no node, no clock, no I/O.
Joints are mapped by *name*. Every malformed message gives an
:class:`AdapterError` with a short ``reason`` (used as a counter key) and a
message; no other exception escapes.
"""

from .convert import (ACTION_NAMES, AdapterError, JointStateSample, action_chunk_from_array,
                      action_chunk_from_trajectory, array_from_action, diagnostic_status,
                      joint_command_array, joint_command_state, joint_state_sample,
                      measured_joint_state, point_from_pose, pose_from_pose_stamped, pose_stamped, stamp_to_sec, status_values,
                      time_from_sec, debug_status)
from .convert import action_trajectory, camera_info, image_rgb8, rgb_from_image
from .convert import joint_trajectory_command, trajectory_point_count

__all__ = [
    "ACTION_NAMES", "AdapterError", "JointStateSample", "action_chunk_from_array",
    "action_chunk_from_trajectory", "array_from_action", "debug_status", "diagnostic_status",
    "joint_command_array", "joint_command_state", "joint_state_sample", "measured_joint_state",
    "point_from_pose", "pose_from_pose_stamped", "pose_stamped", "stamp_to_sec", "status_values", "time_from_sec",
    "action_trajectory", "camera_info", "image_rgb8", "rgb_from_image",
    "joint_trajectory_command", "trajectory_point_count",
]
