"""Agilex Piper CAN protocol and codec (no ROS; stdlib only, python-can only for ``can.Message``).

:mod:`.protocol` holds the frame IDs, enums, bit tables and units; :mod:`.codec` converts SI
values to and from 8-byte frames, strictly: malformed frames (wrong DLC, RTR, error, extended
or unknown IDs) raise :class:`CodecError`, and values are never wrapped. Example::

    from actionground_ros.piper import (encode_motion_ctrl_2, encode_joint_command,
                                        encode_gripper, decode_message, to_message)

    frames = [encode_motion_ctrl_2(speed_percent=30), *encode_joint_command(q), encode_gripper(0.05)]
    for f in frames:
        bus.send(to_message(f))
    state = decode_message(bus.recv())      # JointFeedback, ArmStatus, ... or CodecError

Stopping: :func:`encode_emergency_stop` (0x150 B0 = 0x01, damped descent). Never use
:func:`encode_resume` (0x02, "reset") as a stop: the arm loses power and falls.
"""

from . import protocol
from .codec import (
    CODEC_ERROR_REASONS, DECODABLE_IDS, AccLimitFeedback, AngleSpeedLimitFeedback, ArmStatus,
    CodecError, EndPoseFeedback, Frame, GripperCommand, GripperFeedback, HighSpeedFeedback,
    JointCommand, JointFeedback, LowSpeedFeedback, MotionCtrl1, MotionCtrl2, MotorEnable,
    QueryLimits, decode_frame, decode_message, encode_acc_limit_feedback,
    encode_angle_speed_limit_feedback, encode_arm_status, encode_emergency_stop,
    encode_end_pose_feedback, encode_gripper, encode_gripper_feedback, encode_high_speed,
    encode_joint_command, encode_joint_feedback, encode_low_speed, encode_motion_ctrl_2,
    encode_motor_enable, encode_query_limits, encode_resume, mdeg_to_rad, rad_to_mdeg, to_message,
)
from .protocol import (
    ArmStatusCode, CtrlMode, DriverStatus, EmergencyStop, ErrCode, GripperCode, GripperStatus,
    Installation, MitMode, MotionStatus, MotorEnableFlag, MoveMode, QueryContent, TeachStatus,
)

__all__ = [
    "AccLimitFeedback", "AngleSpeedLimitFeedback", "ArmStatus", "ArmStatusCode",
    "CODEC_ERROR_REASONS", "CodecError", "CtrlMode", "DECODABLE_IDS", "DriverStatus",
    "EmergencyStop", "EndPoseFeedback", "ErrCode", "Frame", "GripperCode", "GripperCommand",
    "GripperFeedback", "GripperStatus", "HighSpeedFeedback", "Installation", "JointCommand",
    "JointFeedback", "LowSpeedFeedback", "MitMode", "MotionCtrl1", "MotionCtrl2", "MotionStatus",
    "MotorEnable", "MotorEnableFlag", "MoveMode", "QueryContent", "QueryLimits", "TeachStatus",
    "decode_frame", "decode_message", "encode_acc_limit_feedback",
    "encode_angle_speed_limit_feedback", "encode_arm_status", "encode_emergency_stop",
    "encode_end_pose_feedback", "encode_gripper", "encode_gripper_feedback", "encode_high_speed",
    "encode_joint_command", "encode_joint_feedback", "encode_low_speed", "encode_motion_ctrl_2",
    "encode_motor_enable", "encode_query_limits", "encode_resume", "mdeg_to_rad", "protocol",
    "rad_to_mdeg", "to_message",
]
