"""Agilex Piper CAN protocol: frame IDs, enums, bit tables and units (no ROS, stdlib only).

Facts are read from piper_sdk 0.6.2 (``piper_msgs/msg_v2/can_id.py``,
``protocol/protocol_v2/piper_protocol_v2.py`` and the message docstrings). The bus is CAN 2.0
with standard 11-bit IDs, DLC 8, 1 Mbit/s; every multi-byte field is **big-endian**.

Safety notes that every user of this module must know:

* **Emergency stop is 0x150 B0 = 0x01** (:attr:`EmergencyStop.QUICK_STOP`): the arm descends
  slowly with damping and then refuses motion.
* **0x150 B0 = 0x02** (:attr:`EmergencyStop.RESUME`, the SDK's ``ResetPiper``) makes the arm
  *immediately lose power and fall*, clearing all errors. It is **never** a stop. Use it only
  with the arm supported, as a deliberate recovery step.
* Motor disable (0x471 {7, 0x01}) also cuts power at once: the arm falls.
"""

from __future__ import annotations

import enum
import math

# ---------------------------------------------------------------------------------------------
# Bus
# ---------------------------------------------------------------------------------------------

#: Bit rate the SDK insists on (``C_STD_CAN(..., expected_bitrate=1000000)``) [bit/s].
BITRATE = 1_000_000
#: Every Piper frame carries exactly 8 data bytes.
DLC = 8
#: Highest standard (11-bit) identifier.
MAX_STANDARD_ID = 0x7FF
#: Feedback rate of the 200 Hz group (0x2A1-0x2A8, 0x251-0x256) [Hz] (user logs; inferred).
FEEDBACK_RATE_HZ = 200.0
#: Rate of the low-speed driver group 0x261-0x266 [Hz] (inferred from 3040 frames/s).
LOW_SPEED_FEEDBACK_RATE_HZ = 40.0
#: Command rate of the vendor demos (``time.sleep(0.005)``); do not go much above [Hz].
COMMAND_RATE_HZ = 200.0
#: python-can error-frame class bits (linux/can/error.h), the arbitration_id of an error frame:
#: bus-off, and controller problems (error passive / warning levels in data[1]).
CAN_ERR_BUSOFF = 0x00000040
CAN_ERR_CRTL = 0x00000004

# ---------------------------------------------------------------------------------------------
# Frame IDs: commands (host -> arm)
# ---------------------------------------------------------------------------------------------

MOTION_CTRL_1 = 0x150  #: B0 emergency stop / resume, B1 track ctrl, B2 drag-teach ctrl
MOTION_CTRL_2 = 0x151  #: B0 ctrl_mode, B1 move_mode, B2 speed %, B3 mit_mode, B4 residence, B5 installation
CARTESIAN_CTRL_1 = 0x152  #: X, Y int32 (0.001 mm)
CARTESIAN_CTRL_2 = 0x153  #: Z, RX int32 (0.001 mm, 0.001 deg)
CARTESIAN_CTRL_3 = 0x154  #: RY, RZ int32 (0.001 deg)
JOINT_CTRL_12 = 0x155  #: J1, J2 int32 0.001 deg
JOINT_CTRL_34 = 0x156  #: J3, J4 int32 0.001 deg
JOINT_CTRL_56 = 0x157  #: J5, J6 int32 0.001 deg
MOVE_C_INDEX = 0x158  #: B0 MOVE C point index 0..3
GRIPPER_CTRL = 0x159  #: stroke int32 0.001 mm, effort uint16 0.001 N m, code, set-zero
MIT_CTRL = tuple(range(0x15A, 0x160))  #: per-joint MIT control J1..J6 (not encoded here)
MASTER_SLAVE_CONFIG = 0x470  #: moves feedback/command IDs (see the protocol doc)
MOTOR_ENABLE = 0x471  #: B0 motor, B1 0x01 disable / 0x02 enable
QUERY_LIMITS = 0x472  #: B0 motor, B1 0x01 angle/max speed (-> 0x473), 0x02 max acc (-> 0x47C)
SET_ANGLE_SPEED_LIMIT = 0x474  #: B0 motor, max/min angle int16 0.1 deg, max speed uint16 0.001 rad/s
JOINT_CONFIG = 0x475  #: B0 motor, B1 0xAE set zero, B2 0xAE acc valid, B3-4 max acc, B5 0xAE clear error
COLLISION_LEVEL_CONFIG = 0x47A  #: collision protection level per joint 0..8

JOINT_CTRL_IDS = (JOINT_CTRL_12, JOINT_CTRL_34, JOINT_CTRL_56)

# ---------------------------------------------------------------------------------------------
# Frame IDs: feedback (arm -> host)
# ---------------------------------------------------------------------------------------------

ARM_STATUS = 0x2A1  #: ctrl_mode, arm_status, mode_feed, teach, motion, trajectory index, err_code
END_POSE_FB_1 = 0x2A2  #: X, Y int32 0.001 mm
END_POSE_FB_2 = 0x2A3  #: Z int32 0.001 mm, RX int32 0.001 deg
END_POSE_FB_3 = 0x2A4  #: RY, RZ int32 0.001 deg
JOINT_FB_12 = 0x2A5  #: J1, J2 int32 0.001 deg
JOINT_FB_34 = 0x2A6  #: J3, J4
JOINT_FB_56 = 0x2A7  #: J5, J6
GRIPPER_FB = 0x2A8  #: stroke int32 0.001 mm, effort int16 0.001 N m, status bits
HIGH_SPEED_FB = tuple(range(0x251, 0x257))  #: J1..J6: speed, current, position
LOW_SPEED_FB = tuple(range(0x261, 0x267))  #: J1..J6: voltage, temperatures, status, bus current
LIMITS_ANGLE_SPEED_FB = 0x473  #: reply to 0x472 content 0x01
SET_INSTRUCTION_RESPONSE = 0x476  #: B0 low byte of the answered set instruction's ID (0x71 for 0x471), B1 zero point set 0x01/0x00
END_VEL_ACC_FB = 0x478
COLLISION_LEVEL_FB = 0x47B
LIMITS_ACC_FB = 0x47C  #: reply to 0x472 content 0x02
FIRMWARE_VERSION = 0x4AF  #: query {0x01, 0, ...}; answered on the same ID with ASCII text containing "S-V..." (8 bytes read)

JOINT_FB_IDS = (JOINT_FB_12, JOINT_FB_34, JOINT_FB_56)
END_POSE_FB_IDS = (END_POSE_FB_1, END_POSE_FB_2, END_POSE_FB_3)
HIGH_SPEED_FB_1, HIGH_SPEED_FB_2, HIGH_SPEED_FB_3, HIGH_SPEED_FB_4, HIGH_SPEED_FB_5, HIGH_SPEED_FB_6 = \
    HIGH_SPEED_FB
LOW_SPEED_FB_1, LOW_SPEED_FB_2, LOW_SPEED_FB_3, LOW_SPEED_FB_4, LOW_SPEED_FB_5, LOW_SPEED_FB_6 = \
    LOW_SPEED_FB

#: The frames the 200 Hz feedback group sends every cycle (status, pose, joints, gripper, drivers).
FEEDBACK_200HZ_IDS = (ARM_STATUS, *END_POSE_FB_IDS, *JOINT_FB_IDS, GRIPPER_FB, *HIGH_SPEED_FB)

# ---------------------------------------------------------------------------------------------
# Enums
# ---------------------------------------------------------------------------------------------


class CtrlMode(enum.IntEnum):
    """Control mode: 0x151 B0 (command: STANDBY, CAN, ETHERNET, WIFI, OFFLINE) and 0x2A1 B0."""

    STANDBY = 0x00
    CAN = 0x01
    TEACH = 0x02  # feedback only
    ETHERNET = 0x03
    WIFI = 0x04
    REMOTE = 0x05  # feedback only
    LINKAGE_TEACH = 0x06  # feedback only
    OFFLINE = 0x07


#: ctrl_mode values 0x151 accepts (the others only appear in 0x2A1 feedback).
CTRL_MODES_COMMANDABLE = frozenset(
    {CtrlMode.STANDBY, CtrlMode.CAN, CtrlMode.ETHERNET, CtrlMode.WIFI, CtrlMode.OFFLINE})


class MoveMode(enum.IntEnum):
    """Move mode: 0x151 B1 and 0x2A1 B2 (mode feedback)."""

    MOVE_P = 0x00
    MOVE_J = 0x01
    MOVE_L = 0x02
    MOVE_C = 0x03
    MOVE_M = 0x04  # MIT, firmware >= V1.5-2
    MOVE_CPV = 0x05  # firmware >= V1.8-1


class MitMode(enum.IntEnum):
    """0x151 B3."""

    POSITION_VELOCITY = 0x00
    MIT = 0xAD
    INVALID = 0xFF


class Installation(enum.IntEnum):
    """0x151 B5 installation position (firmware >= V1.5-2)."""

    INVALID = 0x00  # "no change"
    HORIZONTAL = 0x01
    SIDE_LEFT = 0x02
    SIDE_RIGHT = 0x03


#: 0x151 B4: 255 terminates an offline trajectory; 0..254 s residence time.
RESIDENCE_TIME_END = 255


class ArmStatusCode(enum.IntEnum):
    """0x2A1 B1 arm status. Anything but NORMAL means: stop commanding."""

    NORMAL = 0x00
    EMERGENCY_STOP = 0x01
    NO_SOLUTION = 0x02
    SINGULARITY = 0x03
    TARGET_EXCEEDS_LIMIT = 0x04
    JOINT_COMM_ERROR = 0x05
    BRAKE_NOT_RELEASED = 0x06
    COLLISION = 0x07
    DRAG_TEACH_OVERSPEED = 0x08
    JOINT_STATUS_ERROR = 0x09
    OTHER_ERROR = 0x0A
    TEACH_RECORD = 0x0B
    TEACH_EXECUTE = 0x0C
    TEACH_PAUSE = 0x0D
    MAIN_CONTROLLER_NTC_OVER_TEMP = 0x0E
    RELEASE_RESISTOR_NTC_OVER_TEMP = 0x0F


class TeachStatus(enum.IntEnum):
    """0x2A1 B3 teach status."""

    OFF = 0x00
    START_RECORD = 0x01
    STOP_RECORD = 0x02
    EXECUTE = 0x03
    PAUSE = 0x04
    CONTINUE = 0x05
    TERMINATE = 0x06
    MOVE_TO_START = 0x07


class MotionStatus(enum.IntEnum):
    """0x2A1 B4."""

    REACHED = 0x00
    NOT_REACHED = 0x01


class EmergencyStop(enum.IntEnum):
    """0x150 B0.

    * ``QUICK_STOP`` (0x01) is the emergency stop: the arm descends slowly with damping
      (maintainer, piper_sdk #66) and then accepts no motion.
    * ``RESUME`` (0x02), the SDK's ``ResetPiper()``: **the arm immediately loses power and
      falls down**, clearing all errors. **Never use it as a stop.** Only as a deliberate
      recovery step with the arm supported.
    """

    NONE = 0x00
    QUICK_STOP = 0x01
    RESUME = 0x02  # DANGER: drops the arm (reset). Not a stop.


class TrackCtrl(enum.IntEnum):
    """0x150 B1 (trajectory control; ActionGround sends NONE)."""

    NONE = 0x00
    PAUSE = 0x01
    CONTINUE = 0x02
    CLEAR_CURRENT = 0x03
    CLEAR_ALL = 0x04
    GET_CURRENT = 0x05
    TERMINATE = 0x06
    TRANSFER = 0x07
    TRANSFER_END = 0x08


class GripperCode(enum.IntEnum):
    """0x159 B6."""

    DISABLE = 0x00
    ENABLE = 0x01
    DISABLE_CLEAR_ERROR = 0x02
    ENABLE_CLEAR_ERROR = 0x03


#: 0x159 B7 value: set the current gripper position as zero (0x00 = no action).
GRIPPER_SET_ZERO = 0xAE
#: 0x475 B1/B2/B5 "valid" marker.
JOINT_CONFIG_FLAG = 0xAE


class MotorEnableFlag(enum.IntEnum):
    """0x471 B1."""

    DISABLE = 0x01  # cuts motor power immediately: the arm falls
    ENABLE = 0x02


#: 0x471 B0 motor number used by the vendor to enable/disable the whole arm. Documented
#: inconsistently ("7 = all motors" vs "7 = gripper motor, 0xFF = all joints incl. gripper");
#: vendor code uses 7. Confirm with the low-speed enabled bits.
ALL_MOTORS = 7
ALL_MOTORS_ALT = 0xFF
#: Valid 0x471 B0 values.
MOTOR_NUMBERS = frozenset({1, 2, 3, 4, 5, 6, ALL_MOTORS, ALL_MOTORS_ALT})


class QueryContent(enum.IntEnum):
    """0x472 B1."""

    ANGLE_AND_MAX_SPEED = 0x01  # reply 0x473
    MAX_ACC = 0x02  # reply 0x47C


#: 0x474 max speed / 0x475 max acc "leave unchanged".
LIMIT_UNCHANGED = 0x7FFF

# ---------------------------------------------------------------------------------------------
# Bit tables
# ---------------------------------------------------------------------------------------------


class ErrCode(enum.IntFlag):
    """0x2A1 B6-B7 err_code (uint16, B6 = high byte)."""

    J1_COMM_ERROR = 1 << 0
    J2_COMM_ERROR = 1 << 1
    J3_COMM_ERROR = 1 << 2
    J4_COMM_ERROR = 1 << 3
    J5_COMM_ERROR = 1 << 4
    J6_COMM_ERROR = 1 << 5
    J1_ANGLE_LIMIT = 1 << 8
    J2_ANGLE_LIMIT = 1 << 9
    J3_ANGLE_LIMIT = 1 << 10
    J4_ANGLE_LIMIT = 1 << 11
    J5_ANGLE_LIMIT = 1 << 12
    J6_ANGLE_LIMIT = 1 << 13


#: err_code bit of joint J(i+1) "angle limit exceeded" (bits 8-13, i.e. B6 bits 0-5).
ERR_ANGLE_LIMIT_BITS = (8, 9, 10, 11, 12, 13)
#: err_code bit of joint J(i+1) "communication error" (bits 0-5, i.e. B7 bits 0-5).
ERR_COMM_ERROR_BITS = (0, 1, 2, 3, 4, 5)


class GripperStatus(enum.IntFlag):
    """0x2A8 B6 gripper driver status bits."""

    LOW_VOLTAGE = 1 << 0
    MOTOR_OVER_TEMP = 1 << 1
    DRIVER_OVER_CURRENT = 1 << 2
    DRIVER_OVER_TEMP = 1 << 3
    SENSOR_ERROR = 1 << 4
    DRIVER_ERROR = 1 << 5
    DRIVER_ENABLED = 1 << 6
    HOMED = 1 << 7


GRIPPER_ENABLED_BIT = 6


class DriverStatus(enum.IntFlag):
    """0x261-0x266 B5 joint driver status bits."""

    LOW_VOLTAGE = 1 << 0
    MOTOR_OVER_TEMP = 1 << 1
    OVER_CURRENT = 1 << 2
    DRIVER_OVER_TEMP = 1 << 3
    COLLISION = 1 << 4
    DRIVER_ERROR = 1 << 5
    ENABLED = 1 << 6
    STALL = 1 << 7


DRIVER_COLLISION_BIT = 4
DRIVER_ENABLED_BIT = 6
DRIVER_STALL_BIT = 7
#: Driver status bits that are faults (everything but ENABLED).
DRIVER_FAULT_MASK = (DriverStatus.LOW_VOLTAGE | DriverStatus.MOTOR_OVER_TEMP | DriverStatus.OVER_CURRENT
                     | DriverStatus.DRIVER_OVER_TEMP | DriverStatus.COLLISION | DriverStatus.DRIVER_ERROR
                     | DriverStatus.STALL)

# ---------------------------------------------------------------------------------------------
# Units
# ---------------------------------------------------------------------------------------------

#: Millidegrees per radian, exactly 1000 * 180 / pi (piper_ros uses 3.14: 0.05 % error).
MDEG_PER_RAD = 1000.0 * 180.0 / math.pi
RAD_PER_MDEG = math.pi / (1000.0 * 180.0)
#: Joint angle unit (0x155-0x157, 0x2A5-0x2A7) [deg]; EE angles use it too.
JOINT_ANGLE_UNIT_DEG = 0.001
#: Gripper stroke unit (0x159, 0x2A8): 0.001 mm [m]. (One English SDK docstring says 0.001 deg;
#: the Chinese text, the feedback docs and piper_ros agree on 0.001 mm.)
GRIPPER_STROKE_UNIT_M = 1e-6
#: EE position unit (0x152-0x154, 0x2A2-0x2A4): 0.001 mm [m].
EE_POSITION_UNIT_M = 1e-6
#: Effort unit (gripper 0x159/0x2A8, SDK motor effort) [N m].
EFFORT_UNIT_NM = 0.001
#: Motor speed unit (0x251-0x256, 0x474 max speed) [rad/s].
SPEED_UNIT_RAD_S = 0.001
#: Current unit (0x251-0x256 current, 0x261-0x266 bus current) [A].
CURRENT_UNIT_A = 0.001
#: Driver voltage unit (0x261-0x266) [V].
VOLTAGE_UNIT_V = 0.1
#: Angle-limit unit (0x473/0x474): 0.1 deg -- NOT the 0.001 deg of joint commands.
ANGLE_LIMIT_UNIT_DEG = 0.1
#: Max acceleration unit (0x475/0x47C) [rad/s^2].
ACC_UNIT_RAD_S2 = 0.01

#: SDK current-to-effort factors (``ArmMsgFeedbackHighSpd.cal_effort``): effort = current * k,
#: both in 0.001 units, so also N m per A. J1-J3 and J4-J6.
EFFORT_PER_AMP_J123 = 1.18125
EFFORT_PER_AMP_J456 = 0.95844
CURRENT_TO_EFFORT = (EFFORT_PER_AMP_J123,) * 3 + (EFFORT_PER_AMP_J456,) * 3

# ---------------------------------------------------------------------------------------------
# Ranges
# ---------------------------------------------------------------------------------------------

#: Gripper stroke range of the SDK (``gripper_range``) [m]; the codec clamps commands to it.
GRIPPER_STROKE_MAX_M = 0.07
#: Gripper effort range (SDK raises outside 0..5000 x 0.001 N m) [N m].
GRIPPER_EFFORT_MAX_NM = 5.0
#: 0x151 B2 speed percent range.
SPEED_PERCENT_MAX = 100
#: SDK "abnormal data" filter threshold for joint feedback (300 deg) [0.001 deg].
SDK_ABNORMAL_JOINT_MDEG = 300_000

INT8_MIN, INT8_MAX = -(1 << 7), (1 << 7) - 1
INT16_MIN, INT16_MAX = -(1 << 15), (1 << 15) - 1
INT32_MIN, INT32_MAX = -(1 << 31), (1 << 31) - 1
UINT8_MAX, UINT16_MAX = (1 << 8) - 1, (1 << 16) - 1
