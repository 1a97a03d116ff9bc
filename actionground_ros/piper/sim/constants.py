"""CAN IDs and numbers the simulated Piper's firmware, faults and plant share."""

from __future__ import annotations

from .. import protocol as P

#: Error-class bits (linux/can/error.h) used as the arbitration_id of injected error frames.
CAN_ERR_CRTL, CAN_ERR_BUSOFF = P.CAN_ERR_CRTL, P.CAN_ERR_BUSOFF

#: Every ID the simulator sends as periodic feedback.
SIM_FEEDBACK_IDS = frozenset(P.FEEDBACK_200HZ_IDS) | frozenset(P.LOW_SPEED_FB)
_COMMAND_IDS = frozenset({P.MOTION_CTRL_1, P.MOTION_CTRL_2, *P.JOINT_CTRL_IDS, P.GRIPPER_CTRL,
                          P.MOTOR_ENABLE, P.QUERY_LIMITS})
#: 0x4AF B0 of the SDK's ``SearchPiperFirmwareVersion`` query ([0x01, 0, ..., 0]).
_FIRMWARE_QUERY = 0x01
#: Statuses in which the arm takes targets and moves under power: 0x04 "target exceeds limit"
#: is modelled as a report about the last target (clamped), not a stop (see the package docstring).
_MOVING_STATUSES = frozenset({P.ArmStatusCode.NORMAL, P.ArmStatusCode.TARGET_EXCEEDS_LIMIT})
_ANGLE_LIMIT_MASK = sum(1 << b for b in P.ERR_ANGLE_LIMIT_BITS)
_HISTORY = 64  # cycles of sent feedback kept for delay_frame()
_LOW_SPEED_HZ = P.LOW_SPEED_FEEDBACK_RATE_HZ
_EPS_T = 1e-9
