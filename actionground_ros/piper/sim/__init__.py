"""A simulated Agilex Piper on python-can (no ROS): for tests and for users without an arm.

:class:`SimulatedPiper` owns one python-can ``Bus`` (default ``interface='virtual'``) and, once
started, runs one thread at ``rate_hz`` (200 Hz) that, each cycle:

1. completes pending motor enables and expires timed faults,
2. drains and executes the received command frames (0x150, 0x151, 0x155-0x157, 0x159, 0x471,
   0x472, 0x4AF; decoded with :func:`~actionground_ros.piper.codec.decode_message`, so
   malformed frames are rejected and counted, never read as zeros),
3. advances a simple joint model by one fixed step ``dt = 1 / rate_hz``,
4. sends the feedback the real arm sends: 0x2A1, 0x2A2-0x2A4, 0x2A5-0x2A7, 0x2A8 and
   0x251-0x256 every cycle, 0x261-0x266 every 5th cycle (40 Hz).

Any other ``Bus`` on the same virtual channel (in the same process) is the "host" side::

    with SimulatedPiper(channel="piper") as sim:
        host = can.Bus(interface="virtual", channel="piper")
        host.send(to_message(encode_motor_enable(True)))

Firmware model (after the protocol in :mod:`actionground_ros.piper.protocol`; simplified):

* Motors start **disabled**, ctrl_mode STANDBY (0x00), move_mode MOVE P (0x00), speed 0 %;
  ``q0`` is taken as a supported resting pose: nothing moves until the first enable completes.
  0x471 {m, 0x02} enables motor m (1..6; 7 = all six joints; 0xFF = all six + gripper) after
  ``enable_delay`` (the low-speed B5 bit 6 then reads 1); on enable the joint target is set to
  the measured angle (no jump). 0x471 {m, 0x01} disables at once: the arm falls (J2/J3 move in
  the direction of the gravity torque at up to ``sag_speed``, 0.5 rad/s, until a joint limit
  or the hanging equilibrium; from the default q0 the arm falls forward, J2 to 3.14 rad, and
  the forearm ends hanging, J3 ~ -1.57 rad).
* 0x151 sets ctrl_mode / move_mode / speed % (unknown codes are ignored and counted).
* Joint limits are the **firmware's own table**, ``joint_limits_deg`` (default
  :data:`~actionground_ros.core.descriptions.piper.FIRMWARE_JOINT_LIMITS_DEG`: J1 +-150 deg,
  J2 [0, 180], J3 [-170, 0], J4 +-100, J5 +-70, J6 +-120, the "limit(angle)" column of
  piper_sdk's tables), not ActionGround's envelope: the simulator reports them in 0x473 and
  the joints never leave them.
* Joint targets 0x155-0x157 are accepted only if all six motors are enabled, ctrl_mode == CAN,
  move_mode == MOVE J and arm_status is NORMAL (or 0x04, below); otherwise they are ignored and
  counted (see :attr:`SimState.ignore_reasons`). Each accepted frame updates its two joints'
  targets (as the firmware does), clamped to the joint limits. Joints
  track the target with speed <= ``max_speed * speed% / 100`` and acceleration <= ``max_acc``
  (a per-cycle rate limiter with a stopping-distance bound: no overshoot). The arm keeps moving
  to its last accepted target if the mode is changed afterwards.
* 0x159 sets the gripper stroke target (clamped to [0, 0.07] m, tracked at 0.1 m/s while the
  gripper is enabled) and the gripper enable state (codes 0x01/0x03 enable, 0x00/0x02 disable).
  B7 = 0xAE (set zero) is accepted but has no effect.
* 0x150 B0 = 0x01 (e-stop): arm_status = 0x01; powered joints decelerate to zero speed at
  ``max_acc``, then J2/J3 sag slowly (damped, ``estop_sag_speed``); joint and gripper targets are
  ignored until 0x150 B0 = 0x02. B0 = 0x02 (resume/reset): errors cleared, arm_status NORMAL,
  ctrl_mode back to STANDBY, and **all motors disabled** (the real arm drops: modelled as a
  disable).
* Any other non-NORMAL arm_status (see :meth:`SimulatedPiper.set_arm_status`): targets ignored,
  powered joints decelerate and hold.
* 0x472 is answered with 0x473 (the joint limits in 0.1 deg, ``max_speed``) or 0x47C
  (``max_acc``).
* 0x471 (a valid motor and flag) is answered with the set-instruction response 0x476
  {B0 = 0x71 (the low byte of the instruction's ID), B1 = 0x00 (no zero point set)}, as the
  SDK's ``ArmMsgFeedbackRespSetInstruction`` docstring describes and its
  ``piper_read_resp_instruction.py`` demo waits for.
* 0x4AF {0x01, 0, ...} (the SDK's ``SearchPiperFirmwareVersion``, sent by ``ConnectPort``) is
  answered in the next cycle by 0x4AF frames carrying ``firmware_version`` as ASCII, zero
  padded to whole frames (default ``"S-V1.6-3"``). The SDK concatenates the data of every 0x4AF
  frame after its query and reads the 8 bytes from ``"S-V"`` (``GetPiperFirmwareVersion``); the
  real arm's frame count and any text around the version are not documented [unverified].
* **Targets beyond the joint limits** [documented: the code and the bit exist; the firmware's
  reaction is unverified]: the reference lists arm_status 0x04 "target exceeds limit" (0x2A1
  B1) and err_code bits 8-13 "J1-J6 angle limit exceeded". Modelled as: the joint's target is
  clamped to the limit (the arm goes there, never beyond), its err_code bit is set and
  arm_status reads 0x04 while that joint's last target was beyond its limit; a target within
  the limits clears its bit, and arm_status returns to NORMAL when no bit is left. Targets are
  taken and the arm moves under 0x04 (whether the real firmware rejects the frame instead,
  latches the status, or sets the bit for the measured angle rather than the target is not
  documented). ActionGround's bridge never sends such a target and treats any status other
  than NORMAL as a fault.
Feedback values: joint angles from the model; 0x2A2-0x2A4 the flange (link6) pose from the
built-in Piper description (``dh_is_offset = 1``); 0x251-0x256 speed, a current that holds the
arm against a gravity torque computed from the description's masses and COMs plus a viscous
term (0 A when the motor is disabled), position in 0.001 rad (INTERFACE_V2.MD reading);
0x261-0x266 ~24 V, plausible temperatures, status bit 6 = enabled.

Time: all durations (``enable_delay``, fault durations) are **simulated time** = cycles x dt;
it tracks wall time while the thread keeps up (late cycles are run back to back; after more
than 10 missed periods the schedule is reset and :attr:`SimState.overruns` counts it). For fully
deterministic tests call :meth:`SimulatedPiper.start` with ``thread=False`` and advance with
:meth:`SimulatedPiper.step` (virtual-bus delivery is synchronous, so a frame sent before
``step()`` is processed in that step).

Out of scope (not modelled; a frame with one of these IDs is counted in
:attr:`SimState.rejected` or :attr:`SimState.ignored`, never executed): MOVE P / Cartesian
targets (``EndPoseCtrl``, 0x152-0x154), MOVE L / MOVE C (0x158), MIT mode (0x15A-0x15F; 0x151
MOVE M is taken as a mode, nothing follows it), 0x474 angle/speed limit setting, 0x475 joint
config (zero point, acceleration, clear error), 0x477 parameter query/setting, master/slave
0x470, collision levels 0x47A, teach and offline trajectories (0x150 B1-B5). A move_mode other
than MOVE J is stored and reported but joint targets are then ignored ('move_mode').

Fault injection (each method is documented): :meth:`~SimulatedPiper.drop_feedback`,
:meth:`~SimulatedPiper.restore_feedback`, :meth:`~SimulatedPiper.delay_frame`,
:meth:`~SimulatedPiper.inject_truncated`, :meth:`~SimulatedPiper.inject_remote`,
:meth:`~SimulatedPiper.inject_error_frame`, :meth:`~SimulatedPiper.bus_off`,
:meth:`~SimulatedPiper.bus_recover`, :meth:`~SimulatedPiper.inject_second_sender` (another arm
or tool sending 0x2A5-0x2A7, drifting from an offset), :meth:`~SimulatedPiper.stop_second_sender`,
:meth:`~SimulatedPiper.set_arm_status`,
:meth:`~SimulatedPiper.slow_enable`. Injected frames are queued and sent at the start of the
next cycle's feedback.

Layout: :mod:`.firmware` (:class:`SimulatedPiper`: the bus, the cycle, the commands and the
feedback), :mod:`.plant` (the joint model, kinematics and gravity of the built-in
description), :mod:`.faults` (fault injection), :mod:`.state` (:class:`SimState`),
:mod:`.constants`.
"""

from .constants import CAN_ERR_BUSOFF, CAN_ERR_CRTL, SIM_FEEDBACK_IDS
from .firmware import SimulatedPiper
from .state import SimState

__all__ = ["CAN_ERR_BUSOFF", "CAN_ERR_CRTL", "SIM_FEEDBACK_IDS", "SimState", "SimulatedPiper"]
