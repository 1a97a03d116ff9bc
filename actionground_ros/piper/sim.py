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

Firmware model (after ``shared/reference/piper_can_protocol.md``; simplified):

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
:meth:`~SimulatedPiper.bus_recover`, :meth:`~SimulatedPiper.set_arm_status`,
:meth:`~SimulatedPiper.slow_enable`. Injected frames are queued and sent at the start of the
next cycle's feedback.
"""

from __future__ import annotations

import collections
import math
import threading
import time
import types
from dataclasses import dataclass
from typing import Any, Deque, Dict, Iterable, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from ..core.descriptions.piper import FIRMWARE_JOINT_LIMITS_DEG, JOINT_NAMES_ARM, JOINT_ORIGINS, LIMITS, LINKS
from . import protocol as P
from .codec import (
    CodecError, Frame, GripperCommand, JointCommand, MotionCtrl1, MotionCtrl2, MotorEnable,
    QueryLimits, decode_message, encode_acc_limit_feedback, encode_angle_speed_limit_feedback,
    encode_arm_status, encode_end_pose_feedback, encode_gripper_feedback, encode_high_speed,
    encode_joint_feedback, encode_low_speed, to_message,
)

__all__ = ["CAN_ERR_BUSOFF", "CAN_ERR_CRTL", "SIM_FEEDBACK_IDS", "SimState", "SimulatedPiper"]

#: Error-class bits (linux/can/error.h) used as the arbitration_id of injected error frames.
CAN_ERR_CRTL = 0x004
CAN_ERR_BUSOFF = 0x040

#: Every ID the simulator sends as periodic feedback.
SIM_FEEDBACK_IDS = frozenset(P.FEEDBACK_200HZ_IDS) | frozenset(P.LOW_SPEED_FB)
_COMMAND_IDS = frozenset({P.MOTION_CTRL_1, P.MOTION_CTRL_2, *P.JOINT_CTRL_IDS, P.GRIPPER_CTRL,
                          P.MOTOR_ENABLE, P.QUERY_LIMITS})
#: 0x4AF B0 of the SDK's ``SearchPiperFirmwareVersion`` query ([0x01, 0, ..., 0]).
_FIRMWARE_QUERY = 0x01
#: Statuses in which the arm takes targets and moves under power: 0x04 "target exceeds limit"
#: is modelled as a report about the last target (clamped), not a stop (see the module docstring).
_MOVING_STATUSES = frozenset({P.ArmStatusCode.NORMAL, P.ArmStatusCode.TARGET_EXCEEDS_LIMIT})
_ANGLE_LIMIT_MASK = sum(1 << b for b in P.ERR_ANGLE_LIMIT_BITS)
_HISTORY = 64  # cycles of sent feedback kept for delay_frame()
_LOW_SPEED_HZ = P.LOW_SPEED_FEEDBACK_RATE_HZ
_EPS_T = 1e-9


# ---------------------------------------------------------------------------------------------
# Snapshot
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SimState:
    """A consistent snapshot of the simulator (taken under its lock).

    Attributes:
        t: simulated time [s] (= cycle x dt).
        cycle: number of completed cycles.
        q, qd, q_target: joint angles [rad], speeds [rad/s], targets [rad] (6 each).
        enabled: per-joint driver enabled flags. enable_pending: an enable is under way.
        ctrl_mode, move_mode, speed_percent: last accepted 0x151 values.
        arm_status, err_code: as sent in 0x2A1.
        motion_reached: 0x2A1 B4 == REACHED.
        gripper, gripper_target: stroke [m]; gripper_enabled; gripper_effort: commanded [N m].
        bus_off: the simulated bus is silent. dropped_ids: IDs currently not sent (empty = none).
        received: command frames decoded per ID. ignored: decoded frames not executed per ID.
        rejected: frames that failed decoding per arbitration_id. ignore_reasons /
        reject_reasons: counts per reason ('not_enabled', 'ctrl_mode', 'move_mode',
        'arm_status', 'bus_off', 'bad_code', 'not_a_command' / CodecError reasons).
        clamped: joint/gripper target values clamped to the limits. sent: frames sent per ID.
        tx_errors: frames that could not be sent (a receiver queue full, ENOBUFS); dropped.
        overruns: schedule resets of the thread (it fell > 10 periods behind).
    """

    t: float
    cycle: int
    q: Tuple[float, ...]
    qd: Tuple[float, ...]
    q_target: Tuple[float, ...]
    enabled: Tuple[bool, ...]
    enable_pending: Tuple[bool, ...]
    ctrl_mode: int
    move_mode: int
    speed_percent: int
    arm_status: int
    err_code: int
    motion_reached: bool
    gripper: float
    gripper_target: float
    gripper_enabled: bool
    gripper_effort: float
    bus_off: bool
    dropped_ids: frozenset
    received: Mapping[int, int]
    ignored: Mapping[int, int]
    rejected: Mapping[int, int]
    ignore_reasons: Mapping[str, int]
    reject_reasons: Mapping[str, int]
    clamped: int
    sent: Mapping[int, int]
    tx_errors: int
    overruns: int

    @property
    def all_enabled(self) -> bool:
        """All six joint drivers enabled."""
        return all(self.enabled)


def _frozen(counter: Mapping) -> Mapping:
    return types.MappingProxyType(dict(counter))


# ---------------------------------------------------------------------------------------------
# Kinematics / gravity of the built-in description (numpy only)
# ---------------------------------------------------------------------------------------------


def _rpy(r: float, p: float, y: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def _rz(q: float) -> np.ndarray:
    c, s = math.cos(q), math.sin(q)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class _PiperModel:
    """Flange pose and gravity torque of the built-in Piper description (dh_is_offset = 1)."""

    GRAVITY = np.array([0.0, 0.0, -9.81])

    def __init__(self) -> None:
        origins = JOINT_ORIGINS[1]
        self._xyz = [np.array(origins[n][0]) for n in JOINT_NAMES_ARM]
        self._rot = [_rpy(*origins[n][1]) for n in JOINT_NAMES_ARM]
        self._mass: List[float] = []
        self._com: List[np.ndarray] = []
        for i in range(6):
            link = LINKS[f"link{i + 1}"]
            m, c = link.mass, np.array(link.com)
            if i == 5:  # gripper housing + fingers rigidly on the flange (fingers at their frame)
                extra = [(LINKS["gripper_base"].mass, np.array(LINKS["gripper_base"].com))]
                for f in ("link7", "link8"):
                    extra.append((LINKS[f].mass, np.array([0.0, 0.0, 0.1358])))
                mt = m + sum(e[0] for e in extra)
                c = (m * c + sum(e[0] * e[1] for e in extra)) / mt
                m = mt
            self._mass.append(m)
            self._com.append(c)

    def forward(self, q: Sequence[float]):
        """-> (joint axes, joint origins, link COMs, flange rotation, flange position)."""
        R, p = np.eye(3), np.zeros(3)
        axes, orig, coms = [], [], []
        for i in range(6):
            p = p + R @ self._xyz[i]
            R = R @ self._rot[i]
            axes.append(R[:, 2])
            orig.append(p)
            R = R @ _rz(q[i])
            coms.append(p + R @ self._com[i])
        return axes, orig, coms, R, p

    def gravity_torque(self, q: Sequence[float], fk=None) -> np.ndarray:
        """Torque gravity applies to each joint [N m] (the motors must supply the negative).

        tau_i = z_i . sum_{k >= i} (c_k - o_i) x (m_k g) = z_i . (M_i - o_i x F_i) with the
        suffix sums M_i = sum c_k x F_k, F_i = sum F_k (pure-float cross products: fast)."""
        axes, orig, coms, _, _ = self.forward(q) if fk is None else fk
        tau = np.zeros(6)
        mx = my = mz = fz = 0.0
        g = self.GRAVITY[2]
        for i in range(5, -1, -1):
            c, f = coms[i], self._mass[i] * g  # force (0, 0, f)
            mx += c[1] * f
            my -= c[0] * f
            fz += f
            o, z = orig[i], axes[i]
            # M - o x (0, 0, fz) = (mx - o_y fz, my + o_x fz, mz)
            tau[i] = z[0] * (mx - o[1] * fz) + z[1] * (my + o[0] * fz) + z[2] * mz
        return tau

    def flange_pose(self, q: Sequence[float], fk=None
                    ) -> Tuple[Tuple[float, float, float], Tuple[float, float, float]]:
        """Flange position [m] and roll/pitch/yaw (R = Rz Ry Rx) [rad]."""
        _, _, _, R, p = self.forward(q) if fk is None else fk
        pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
        roll = math.atan2(R[2, 1], R[2, 2])
        yaw = math.atan2(R[1, 0], R[0, 0])
        return (float(p[0]), float(p[1]), float(p[2])), (roll, pitch, yaw)


def _limits_rad(joint_limits_deg: Mapping[str, Tuple[float, float]]) -> Tuple[np.ndarray, np.ndarray]:
    """(lower, upper) [rad] of a ``{joint: (lower, upper)}`` [deg] table, checked."""
    missing = [n for n in JOINT_NAMES_ARM if n not in joint_limits_deg]
    if missing:
        raise ValueError(f"joint_limits_deg lacks {missing}: give (lower, upper) [deg] for every arm joint")
    lim = np.array([[float(v) for v in joint_limits_deg[n]] for n in JOINT_NAMES_ARM])
    if not (np.all(np.isfinite(lim)) and np.all(lim[:, 0] < lim[:, 1])
            and np.all(np.abs(lim) * 10.0 <= P.INT16_MAX)):
        raise ValueError(f"joint_limits_deg must be finite lower < upper pairs within +-3276.7 deg "
                         f"(0x473 int16 0.1 deg), got {dict(joint_limits_deg)!r}")
    return np.radians(lim[:, 0]), np.radians(lim[:, 1])


# ---------------------------------------------------------------------------------------------
# The simulator
# ---------------------------------------------------------------------------------------------


class SimulatedPiper:
    """A simulated Agilex Piper arm on a python-can bus (see the module docstring).

    Args:
        channel: python-can channel (for ``virtual``: any name shared with the host's Bus).
        interface: python-can interface name.
        q0: initial joint angles [rad]; must lie within the joint limits.
        gripper0: initial gripper stroke [m], in [0, 0.07].
        rate_hz: feedback / simulation rate [Hz] (200 like the arm).
        max_speed: joint speed at 100 % [rad/s] (0x474 max 3.0).
        max_acc: joint acceleration limit [rad/s^2] (0x475 max 5.0).
        enable_delay: time from an enable command to the drivers reporting enabled [s].
        seed: seed of the (small) current and voltage noise; same seed + same command
            sequence per cycle -> identical frames.
        sag_speed: J2/J3 fall speed with the motors disabled [rad/s].
        estop_sag_speed: J2/J3 damped sag speed after an e-stop [rad/s].
        gripper_speed: gripper stroke speed [m/s].
        joint_limits_deg: the firmware's joint limits ``{joint: (lower, upper)}`` [deg], every
            arm joint (default the vendor table ``FIRMWARE_JOINT_LIMITS_DEG``); reported in
            0x473 (0.1 deg) and enforced.
        firmware_version: the software version answered to 0x4AF (ASCII, starting with
            ``"S-V"``, as the SDK searches for; at most 64 characters).
        bus_kwargs: extra keyword arguments for ``can.Bus``.

    Use as a context manager (``with SimulatedPiper(...) as sim:``) or call :meth:`start` /
    :meth:`stop`. All public methods are thread-safe.
    """

    def __init__(self, channel: str = "actionground_piper_sim", interface: str = "virtual",
                 q0: Sequence[float] = (0.0, 1.3, -0.9, 0.0, 1.0, 0.0), gripper0: float = 0.035,
                 rate_hz: float = 200.0, max_speed: float = 3.0, max_acc: float = 5.0,
                 enable_delay: float = 0.05, seed: int = 0, *, sag_speed: float = 0.5,
                 estop_sag_speed: float = 0.05, gripper_speed: float = 0.1,
                 joint_limits_deg: Mapping[str, Tuple[float, float]] = FIRMWARE_JOINT_LIMITS_DEG,
                 firmware_version: str = "S-V1.6-3",
                 bus_kwargs: Optional[Mapping[str, Any]] = None) -> None:
        self._lower, self._upper = _limits_rad(joint_limits_deg)
        if (not isinstance(firmware_version, str) or not firmware_version.startswith("S-V")
                or not firmware_version.isascii() or len(firmware_version) > 64):
            raise ValueError(f"firmware_version must be ASCII starting with 'S-V' (what the SDK "
                             f"searches for), at most 64 characters; got {firmware_version!r}")
        raw = firmware_version.encode("ascii")
        raw += bytes(-len(raw) % P.DLC)
        self._firmware_frames = tuple(Frame(P.FIRMWARE_VERSION, raw[k:k + P.DLC])
                                      for k in range(0, len(raw), P.DLC))
        self.firmware_version = firmware_version
        self._gripper_max = min(P.GRIPPER_STROKE_MAX_M, 2.0 * LIMITS["joint7"][1])
        q = np.array([float(v) for v in q0], dtype=float)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise ValueError(f"q0 must be 6 finite angles, got {q0!r}")
        if np.any(q < self._lower) or np.any(q > self._upper):
            raise ValueError(f"q0 {tuple(q)} is outside the Piper joint limits "
                             f"{[(round(math.degrees(a), 1), round(math.degrees(b), 1)) for a, b in zip(self._lower, self._upper)]} deg")
        if not 0.0 <= float(gripper0) <= self._gripper_max:
            raise ValueError(f"gripper0 {gripper0!r} is outside [0, {self._gripper_max}] m")
        for name, v in (("rate_hz", rate_hz), ("max_speed", max_speed), ("max_acc", max_acc)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive finite number, got {v!r}")
        if not enable_delay >= 0:
            raise ValueError(f"enable_delay must be >= 0, got {enable_delay!r}")

        self.channel = channel
        self.interface = interface
        self.rate_hz = float(rate_hz)
        self.dt = 1.0 / self.rate_hz
        self.max_speed = float(max_speed)
        self.max_acc = float(max_acc)
        self.sag_speed = float(sag_speed)
        self.estop_sag_speed = float(estop_sag_speed)
        self.gripper_speed = float(gripper_speed)
        self._low_speed_every = max(1, int(round(self.rate_hz / _LOW_SPEED_HZ)))
        self._bus_kwargs = dict(bus_kwargs or {})
        self._model = _PiperModel()
        self._rng = np.random.default_rng(seed)

        self._lock = threading.RLock()
        self._cycle_cv = threading.Condition(self._lock)
        self._bus = None
        self._thread: Optional[threading.Thread] = None
        self._stop_evt = threading.Event()
        self._error: Optional[BaseException] = None

        # firmware state
        self._cycle = 0
        self._q = q
        self._qd = np.zeros(6)
        self._target = q.copy()
        self._enabled = [False] * 6
        self._enable_at: List[Optional[float]] = [None] * 6
        self._enable_delay = float(enable_delay)
        self._ctrl_mode = int(P.CtrlMode.STANDBY)
        self._move_mode = int(P.MoveMode.MOVE_P)
        self._speed = 0
        self._arm_status = int(P.ArmStatusCode.NORMAL)
        self._err_code = 0
        self._beyond = [False] * 6  # the joint's last target was beyond its limit (0x04 model)
        self._gripper = float(gripper0)
        self._gripper_target = float(gripper0)
        self._gripper_enabled = False
        self._gripper_effort = 0.0
        self._gripper_moving = False
        self._estop_settled = False
        self._resting = True  # q0 is a resting pose until the first enable completes
        self._tau_g = self._model.gravity_torque(q)

        # faults
        self._drop_ids: frozenset = frozenset()
        self._drop_until = math.inf
        self._delays: Dict[int, List[Optional[int]]] = {}  # id -> [cycles, remaining or None]
        self._inject: List[Any] = []  # can.Message objects to send next cycle
        self._bus_off = False
        self._bus_off_pending: Optional[float] = None  # duration (inf = until recover)
        self._bus_off_until = math.inf
        self._history: Deque[Dict[int, Frame]] = collections.deque(maxlen=_HISTORY)
        self._replies: List[Frame] = []

        # counters
        self._received: collections.Counter = collections.Counter()
        self._ignored: collections.Counter = collections.Counter()
        self._rejected: collections.Counter = collections.Counter()
        self._ignore_reasons: collections.Counter = collections.Counter()
        self._reject_reasons: collections.Counter = collections.Counter()
        self._sent: collections.Counter = collections.Counter()
        self._clamped = 0
        self._overruns = 0
        self._tx_errors = 0
        self._send_timeout = 0.0 if interface == "virtual" else 0.002

    # -----------------------------------------------------------------------------------------
    # Lifecycle
    # -----------------------------------------------------------------------------------------

    def start(self, thread: bool = True) -> "SimulatedPiper":
        """Open the bus and (``thread=True``) start the ``rate_hz`` loop thread.

        With ``thread=False`` nothing runs by itself: advance with :meth:`step`.
        """
        import can

        with self._lock:
            if self._bus is not None:
                raise RuntimeError("SimulatedPiper already started")
            self._bus = can.Bus(interface=self.interface, channel=self.channel,
                                receive_own_messages=False, **self._bus_kwargs)
            self._stop_evt.clear()
            self._error = None
            if thread:
                self._thread = threading.Thread(target=self._run, name=f"SimulatedPiper[{self.channel}]",
                                                daemon=True)
                self._thread.start()
        return self

    def stop(self, timeout: float = 2.0) -> None:
        """Stop the thread (if any) and shut the bus down. Idempotent."""
        self._stop_evt.set()
        t = self._thread
        if t is not None and t is not threading.current_thread():
            t.join(timeout)
        with self._lock:
            self._thread = None
            if self._bus is not None:
                try:
                    self._bus.shutdown()
                finally:
                    self._bus = None
            self._cycle_cv.notify_all()

    def __enter__(self) -> "SimulatedPiper":
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        """The loop thread is alive."""
        t = self._thread
        return t is not None and t.is_alive()

    @property
    def error(self) -> Optional[BaseException]:
        """The exception that ended the loop thread, if any."""
        return self._error

    @property
    def enable_delay(self) -> float:
        """Current enable delay [s] (see :meth:`slow_enable`)."""
        with self._lock:
            return self._enable_delay

    @property
    def joint_limits(self) -> Tuple[np.ndarray, np.ndarray]:
        """The firmware's joint limits (lower, upper) [rad], shape (6,) each (copies)."""
        return self._lower.copy(), self._upper.copy()

    def step(self, n: int = 1) -> None:
        """Run ``n`` cycles now, on the calling thread (only when started with ``thread=False``)."""
        if self.running:
            raise RuntimeError("step() is for thread=False; the loop thread is running")
        with self._lock:
            if self._bus is None:
                raise RuntimeError("call start(thread=False) before step()")
            for _ in range(int(n)):
                self._one_cycle()

    def wait_cycles(self, n: int, timeout: float = 5.0) -> bool:
        """Block until ``n`` more cycles have completed (threaded mode); False on timeout."""
        deadline = time.monotonic() + timeout
        with self._cycle_cv:
            goal = self._cycle + int(n)
            while self._cycle < goal:
                left = deadline - time.monotonic()
                if left <= 0 or self._bus is None:
                    return self._cycle >= goal
                self._cycle_cv.wait(left)
            return True

    def _run(self) -> None:
        period = self.dt
        next_t = time.perf_counter()
        while not self._stop_evt.is_set():
            delay = next_t - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
                if self._stop_evt.is_set():
                    break
            try:
                with self._lock:
                    if self._bus is None:
                        break
                    self._one_cycle()
            except BaseException as e:  # noqa: BLE001 - recorded for the owner, thread ends
                self._error = e
                break
            next_t += period
            if time.perf_counter() - next_t > 10 * period:
                next_t = time.perf_counter()
                with self._lock:
                    self._overruns += 1

    # -----------------------------------------------------------------------------------------
    # Public state and fault injection
    # -----------------------------------------------------------------------------------------

    def state(self) -> SimState:
        """A frozen, consistent snapshot of the simulator."""
        with self._lock:
            return SimState(
                t=self._cycle * self.dt, cycle=self._cycle,
                q=tuple(float(v) for v in self._q), qd=tuple(float(v) for v in self._qd),
                q_target=tuple(float(v) for v in self._target),
                enabled=tuple(self._enabled),
                enable_pending=tuple(a is not None for a in self._enable_at),
                ctrl_mode=self._ctrl_mode, move_mode=self._move_mode, speed_percent=self._speed,
                arm_status=self._arm_status, err_code=self._err_code,
                motion_reached=self._reached(),
                gripper=self._gripper, gripper_target=self._gripper_target,
                gripper_enabled=self._gripper_enabled, gripper_effort=self._gripper_effort,
                bus_off=self._bus_off, dropped_ids=self._drop_ids,
                received=_frozen(self._received), ignored=_frozen(self._ignored),
                rejected=_frozen(self._rejected), ignore_reasons=_frozen(self._ignore_reasons),
                reject_reasons=_frozen(self._reject_reasons), clamped=self._clamped,
                sent=_frozen(self._sent), tx_errors=self._tx_errors, overruns=self._overruns)

    def drop_feedback(self, ids: Optional[Iterable[int]] = None, duration: Optional[float] = None) -> None:
        """Stop sending the feedback IDs ``ids`` (all feedback when None).

        Lasts ``duration`` seconds of simulated time, or until :meth:`restore_feedback` when
        None. A new call replaces the previous drop. Injected frames are still sent.
        """
        drop = SIM_FEEDBACK_IDS if ids is None else frozenset(int(i) for i in ids)
        with self._lock:
            self._drop_ids = frozenset(drop)
            self._drop_until = math.inf if duration is None else self._now() + float(duration)

    def restore_feedback(self) -> None:
        """End every :meth:`drop_feedback` and :meth:`delay_frame` fault."""
        with self._lock:
            self._drop_ids = frozenset()
            self._drop_until = math.inf
            self._delays.clear()

    def delay_frame(self, can_id: int, cycles: int = 1, count: Optional[int] = None) -> None:
        """Torn feedback: send ``can_id`` with the data it had ``cycles`` cycles ago.

        Lasts ``count`` cycles (None = until :meth:`restore_feedback`). E.g. delaying 0x2A6 makes
        J3/J4 of a cycle older than J1/J2 and J5/J6. ``cycles`` in 1..63 (before enough history
        exists the oldest available data is sent).
        """
        if can_id not in SIM_FEEDBACK_IDS:
            raise ValueError(f"0x{can_id:X} is not a simulated feedback ID")
        if not 1 <= int(cycles) < _HISTORY:
            raise ValueError(f"cycles must be in 1..{_HISTORY - 1}")
        with self._lock:
            self._delays[int(can_id)] = [int(cycles), None if count is None else int(count)]

    def inject_truncated(self, can_id: int, dlc: int = 4) -> None:
        """Send one frame ``can_id`` with only its first ``dlc`` (0..7) data bytes (of the latest
        data of that ID, zeros if it has none), in addition to the normal feedback."""
        if not 0 <= int(dlc) < P.DLC:
            raise ValueError("dlc must be in 0..7 for a truncated frame")
        with self._lock:
            self._inject.append(("truncated", int(can_id), int(dlc)))

    def inject_remote(self, can_id: int) -> None:
        """Send one remote (RTR) frame with ID ``can_id`` (DLC 8, no data)."""
        import can

        msg = can.Message(arbitration_id=int(can_id), is_remote_frame=True, dlc=P.DLC,
                          is_extended_id=False)
        with self._lock:
            self._inject.append(msg)

    def inject_error_frame(self, error_class: int = CAN_ERR_CRTL, data: bytes = bytes(8)) -> None:
        """Send one python-can error frame (``is_error_frame=True``); its arbitration_id is the
        error-class bits, as python-can's socketcan reports them (default CAN_ERR_CRTL; a class
        combination can equal a Piper ID, e.g. 0x2A5)."""
        import can

        msg = can.Message(arbitration_id=int(error_class), is_error_frame=True, data=bytes(data),
                          dlc=len(data), is_extended_id=False)
        with self._lock:
            self._inject.append(msg)

    def bus_off(self, duration: Optional[float] = None) -> None:
        """Simulate bus-off: at the next cycle send one error frame (CAN_ERR_BUSOFF), then go
        silent in both directions: no feedback, received commands discarded (counted as ignored,
        reason 'bus_off'). The arm model keeps running (it finishes its last target). Lasts
        ``duration`` seconds of simulated time or until :meth:`bus_recover`."""
        with self._lock:
            self._bus_off_pending = math.inf if duration is None else float(duration)

    def bus_recover(self) -> None:
        """End a :meth:`bus_off`: feedback and command reception resume next cycle."""
        with self._lock:
            self._bus_off = False
            self._bus_off_pending = None
            self._bus_off_until = math.inf

    def set_arm_status(self, code: int, err_code: int = 0) -> None:
        """Force 0x2A1 arm_status / err_code (e.g. 0x07 collision, 0x05 with comm-error bits).

        Any code but NORMAL and 0x04 makes the arm ignore targets; 0x01 behaves like an e-stop.
        Returning to NORMAL re-seeds the targets at the measured angles (no jump). Clears the
        modelled 0x04 state (the next target beyond a limit sets it again)."""
        code, err_code = int(code), int(err_code)
        if not 0 <= code <= P.UINT8_MAX or not 0 <= err_code <= P.UINT16_MAX:
            raise ValueError("code must be 0..255 and err_code 0..65535")
        with self._lock:
            self._set_status(code)
            self._err_code = err_code
            self._beyond = [False] * 6

    def set_joint_limits(self, joint_limits_deg: Mapping[str, Tuple[float, float]]) -> None:
        """Change the firmware's joint limits [deg] (as the vendor's tool would with 0x474, which
        the simulator does not take over CAN): reported in 0x473 from now on, enforced on the next
        targets (a joint already beyond a new limit is set onto it at the next step, a jump: change
        them with the arm inside the new limits)."""
        lower, upper = _limits_rad(joint_limits_deg)
        with self._lock:
            self._lower, self._upper = lower, upper

    def slow_enable(self, delay_s: float) -> None:
        """Set the enable delay [s] for subsequent enable commands (``math.inf``: never)."""
        if not delay_s >= 0:
            raise ValueError("delay_s must be >= 0")
        with self._lock:
            self._enable_delay = float(delay_s)

    # -----------------------------------------------------------------------------------------
    # One cycle
    # -----------------------------------------------------------------------------------------

    def _now(self) -> float:
        return self._cycle * self.dt

    def _one_cycle(self) -> None:
        t = self._now()
        # timed faults
        if self._drop_ids and t >= self._drop_until - _EPS_T:
            self._drop_ids, self._drop_until = frozenset(), math.inf
        if self._bus_off and t >= self._bus_off_until - _EPS_T:
            self._bus_off, self._bus_off_until = False, math.inf
        out_first: List[Any] = []
        if self._bus_off_pending is not None:
            import can

            out_first.append(can.Message(arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True,
                                         data=bytes(8), dlc=8, is_extended_id=False))
            self._bus_off, self._bus_off_until = True, t + self._bus_off_pending
            self._bus_off_pending = None
        # pending enables
        for i, at in enumerate(self._enable_at):
            if at is not None and t >= at - _EPS_T:
                self._enable_at[i] = None
                self._enabled[i] = True
                self._resting = False
                self._target[i] = self._q[i]
                self._qd[i] = 0.0
        # commands
        for _ in range(10_000):
            msg = self._bus.recv(0.0)
            if msg is None:
                break
            self._handle(msg)
        # model
        self._integrate()
        self._cycle += 1
        # feedback
        frames = self._feedback_frames()
        self._history.append(frames)
        for m in out_first:
            self._send(m)
        if not self._bus_off:
            injected, self._inject = self._inject, []
            for item in injected:
                if isinstance(item, tuple):
                    _, can_id, dlc = item
                    self._send(self._truncated(can_id, dlc))
                else:
                    self._send(item)
            for f in self._replies:
                self._send(to_message(f))
            for can_id, f in frames.items():
                if can_id in self._drop_ids:
                    continue
                delay = self._delays.get(can_id)
                if delay is not None:
                    f = self._delayed(can_id, delay[0])
                    if delay[1] is not None:
                        delay[1] -= 1
                        if delay[1] <= 0:
                            del self._delays[can_id]
                self._send(to_message(f))
        self._replies = []
        self._cycle_cv.notify_all()

    def _send(self, msg: Any) -> None:
        import can

        try:
            # Never block the cycle: a full receiver queue (virtual rx_queue_size, a full
            # socketcan tx buffer) drops the frame, as a saturated bus would.
            self._bus.send(msg, timeout=self._send_timeout)
        except can.CanError:
            self._tx_errors += 1
            return
        self._sent[msg.arbitration_id] += 1

    def _delayed(self, can_id: int, cycles: int) -> Frame:
        # history[-1] is this cycle; walk back to the newest cycle >= `cycles` ago that has it.
        hist = list(self._history)
        for k in range(len(hist) - 1 - cycles, -1, -1):
            if can_id in hist[k]:
                return hist[k][can_id]
        for frames in hist:  # not enough history yet: the oldest available
            if can_id in frames:
                return frames[can_id]
        return hist[-1][can_id]

    def _truncated(self, can_id: int, dlc: int) -> Any:
        import can

        data = bytes(8)
        for frames in reversed(self._history):
            if can_id in frames:
                data = frames[can_id].data
                break
        return can.Message(arbitration_id=can_id, data=data[:dlc], dlc=dlc, is_extended_id=False)

    # -----------------------------------------------------------------------------------------
    # Commands
    # -----------------------------------------------------------------------------------------

    def _ignore(self, can_id: int, reason: str) -> None:
        self._ignored[can_id] += 1
        self._ignore_reasons[reason] += 1

    def _handle(self, msg: Any) -> None:
        can_id = msg.arbitration_id
        if self._bus_off:
            self._ignore(can_id, "bus_off")
            return
        if can_id == P.FIRMWARE_VERSION and not msg.is_error_frame:
            return self._on_firmware_query(msg)
        try:
            m = decode_message(msg)
        except CodecError as e:
            self._rejected[can_id] += 1
            self._reject_reasons[e.reason] += 1
            return
        if can_id not in _COMMAND_IDS:
            self._ignore(can_id, "not_a_command")
            return
        self._received[can_id] += 1
        if isinstance(m, JointCommand):
            self._on_joint(can_id, m)
        elif isinstance(m, MotionCtrl2):
            self._on_mode(can_id, m)
        elif isinstance(m, MotorEnable):
            self._on_enable(can_id, m)
        elif isinstance(m, MotionCtrl1):
            self._on_motion_1(can_id, m)
        elif isinstance(m, GripperCommand):
            self._on_gripper(can_id, m)
        elif isinstance(m, QueryLimits):
            self._on_query(can_id, m)
        else:  # pragma: no cover - every command ID is handled above
            self._ignore(can_id, "not_a_command")

    def _on_firmware_query(self, msg: Any) -> None:
        # The codec has no 0x4AF (the ID carries a query one way and text the other): checked
        # here as strictly, a malformed query is rejected with the codec's reasons.
        reason = ("remote_frame" if msg.is_remote_frame else "extended_id" if msg.is_extended_id
                  else "dlc" if len(msg.data) != P.DLC else None)
        if reason is not None:
            self._rejected[P.FIRMWARE_VERSION] += 1
            self._reject_reasons[reason] += 1
            return
        self._received[P.FIRMWARE_VERSION] += 1
        if msg.data[0] != _FIRMWARE_QUERY:
            return self._ignore(P.FIRMWARE_VERSION, "bad_code")
        self._replies.extend(self._firmware_frames)

    def _on_joint(self, can_id: int, m: JointCommand) -> None:
        if self._arm_status not in _MOVING_STATUSES:
            return self._ignore(can_id, "arm_status")
        if not all(self._enabled):
            return self._ignore(can_id, "not_enabled")
        if self._ctrl_mode != P.CtrlMode.CAN:
            return self._ignore(can_id, "ctrl_mode")
        if self._move_mode != P.MoveMode.MOVE_J:
            return self._ignore(can_id, "move_mode")
        for k, angle in enumerate(m.angles):
            j = 2 * m.index + k
            clamped = min(max(angle, self._lower[j]), self._upper[j])
            self._beyond[j] = clamped != angle
            if clamped != angle:
                self._clamped += 1
            self._target[j] = clamped
        self._update_limit_status()

    def _update_limit_status(self) -> None:
        """err_code bits 8-13 and arm_status 0x04 from the joints whose last target was beyond
        the limits (the model of the module docstring; other statuses take precedence)."""
        bits = sum(1 << P.ERR_ANGLE_LIMIT_BITS[j] for j in range(6) if self._beyond[j])
        self._err_code = (self._err_code & ~_ANGLE_LIMIT_MASK) | bits
        if bits and self._arm_status == P.ArmStatusCode.NORMAL:
            self._arm_status = int(P.ArmStatusCode.TARGET_EXCEEDS_LIMIT)
        elif not bits and self._arm_status == P.ArmStatusCode.TARGET_EXCEEDS_LIMIT:
            self._arm_status = int(P.ArmStatusCode.NORMAL)  # no re-seed: the targets stand

    def _on_mode(self, can_id: int, m: MotionCtrl2) -> None:
        if (m.ctrl_mode not in P.CTRL_MODES_COMMANDABLE or m.move_mode not in set(P.MoveMode)
                or m.speed_percent > P.SPEED_PERCENT_MAX):
            return self._ignore(can_id, "bad_code")
        self._ctrl_mode, self._move_mode, self._speed = m.ctrl_mode, m.move_mode, m.speed_percent

    def _on_enable(self, can_id: int, m: MotorEnable) -> None:
        if m.motor in range(1, 7):
            joints = [m.motor - 1]
        elif m.motor in (P.ALL_MOTORS, P.ALL_MOTORS_ALT):
            joints = list(range(6))
        else:
            return self._ignore(can_id, "bad_code")
        if m.flag in (P.MotorEnableFlag.ENABLE, P.MotorEnableFlag.DISABLE):
            # Set-instruction response: B0 = low byte of the instruction's ID, B1 = 0x00 (no
            # zero point set), as ArmMsgFeedbackRespSetInstruction documents for 0x471.
            self._replies.append(Frame(P.SET_INSTRUCTION_RESPONSE, bytes([can_id & 0xFF]) + bytes(P.DLC - 1)))
        if m.flag == P.MotorEnableFlag.ENABLE:
            at = self._now() + self._enable_delay
            for j in joints:
                if not self._enabled[j] and self._enable_at[j] is None:
                    self._enable_at[j] = at
            if m.motor == P.ALL_MOTORS_ALT:
                self._gripper_enabled = True
        elif m.flag == P.MotorEnableFlag.DISABLE:
            for j in joints:
                self._enabled[j] = False
                self._enable_at[j] = None
            if m.motor == P.ALL_MOTORS_ALT:
                self._gripper_enabled = False
        else:
            self._ignore(can_id, "bad_code")

    def _on_motion_1(self, can_id: int, m: MotionCtrl1) -> None:
        if m.emergency_stop == P.EmergencyStop.QUICK_STOP:
            self._set_status(int(P.ArmStatusCode.EMERGENCY_STOP))
        elif m.emergency_stop == P.EmergencyStop.RESUME:
            # Reset: clears errors, but the arm loses power and falls.
            self._set_status(int(P.ArmStatusCode.NORMAL))
            self._err_code = 0
            self._beyond = [False] * 6
            self._enabled = [False] * 6
            self._enable_at = [None] * 6
            self._gripper_enabled = False
            self._ctrl_mode = int(P.CtrlMode.STANDBY)
        elif m.emergency_stop != P.EmergencyStop.NONE:
            self._ignore(can_id, "bad_code")

    def _on_gripper(self, can_id: int, m: GripperCommand) -> None:
        if m.code not in set(P.GripperCode):
            return self._ignore(can_id, "bad_code")
        if self._arm_status not in _MOVING_STATUSES:
            return self._ignore(can_id, "arm_status")
        target = min(max(m.stroke, 0.0), self._gripper_max)
        if target != m.stroke:
            self._clamped += 1
        self._gripper_target = target
        self._gripper_effort = min(max(m.effort, 0.0), P.GRIPPER_EFFORT_MAX_NM)
        self._gripper_enabled = m.code in (P.GripperCode.ENABLE, P.GripperCode.ENABLE_CLEAR_ERROR)

    def _on_query(self, can_id: int, m: QueryLimits) -> None:
        if m.motor not in range(1, 7):
            return self._ignore(can_id, "bad_code")
        j = m.motor - 1
        if m.content == P.QueryContent.ANGLE_AND_MAX_SPEED:
            self._replies.append(encode_angle_speed_limit_feedback(
                m.motor, float(self._upper[j]), float(self._lower[j]), self.max_speed))
        elif m.content == P.QueryContent.MAX_ACC:
            self._replies.append(encode_acc_limit_feedback(m.motor, self.max_acc))
        else:
            self._ignore(can_id, "bad_code")

    def _set_status(self, code: int) -> None:
        if code == P.ArmStatusCode.NORMAL and self._arm_status not in _MOVING_STATUSES:
            self._target = self._q.copy()
        if code != self._arm_status:
            self._estop_settled = False
        self._arm_status = code

    # -----------------------------------------------------------------------------------------
    # Model
    # -----------------------------------------------------------------------------------------

    def _integrate(self) -> None:
        dt, amax = self.dt, self.max_acc
        dv = amax * dt
        vmax = self.max_speed * self._speed / 100.0
        q, qd = self._q, self._qd
        tau_g = self._model.gravity_torque(q)
        self._tau_g = tau_g
        normal = self._arm_status in _MOVING_STATUSES
        estop = self._arm_status == P.ArmStatusCode.EMERGENCY_STOP
        for i in range(6):
            v = qd[i]
            if self._enabled[i] and normal:
                e = self._target[i] - q[i]
                if abs(e) < 1e-9 and abs(v) <= dv:
                    q[i], qd[i] = self._target[i], 0.0
                    continue
                # Largest speed from which a per-step decel of `dv` stops within |e|.
                v_stop = amax * (-0.5 * dt + math.sqrt(0.25 * dt * dt + 2.0 * abs(e) / amax))
                v_des = math.copysign(min(vmax, v_stop, abs(e) / dt), e)
                v = v + min(max(v_des - v, -dv), dv)
            elif self._enabled[i]:
                # e-stop / fault: powered deceleration to rest; after an e-stop, a damped sag.
                if estop and self._estop_settled:
                    v = self._sag(self.estop_sag_speed, i, tau_g[i])
                else:
                    v = v - math.copysign(min(abs(v), dv), v)
            elif self._resting:
                v = 0.0
            else:
                # Power cut: J2/J3 fall with gravity (speed ~ torque, saturating at sag_speed).
                v = self._sag(self.sag_speed, i, tau_g[i])
            qn = q[i] + v * dt
            if qn <= self._lower[i] or qn >= self._upper[i]:
                qn = min(max(qn, self._lower[i]), self._upper[i])
                v = 0.0
            q[i], qd[i] = qn, v
        if estop and not self._estop_settled:
            self._estop_settled = all(qd[i] == 0.0 for i in range(6) if self._enabled[i])
        # gripper
        if self._gripper_enabled:
            e = self._gripper_target - self._gripper
            step = self.gripper_speed * dt
            self._gripper_moving = abs(e) > 1e-9
            self._gripper += e if abs(e) <= step else math.copysign(step, e)
        else:
            self._gripper_moving = False

    @staticmethod
    def _sag(speed: float, joint: int, tau: float) -> float:
        """Unpowered (or damped) J2/J3 motion: speed ~ gravity torque, saturating at ``speed``
        above 0.25 N m, zero below 0.01 N m (settles at a hanging equilibrium or a limit)."""
        if joint not in (1, 2) or abs(tau) < 0.01:
            return 0.0
        return speed * max(-1.0, min(1.0, tau / 0.25))

    def _reached(self) -> bool:
        return bool(np.all(np.abs(self._target - self._q) < 1e-4) and np.all(np.abs(self._qd) < 1e-3))

    def _current(self, i: int) -> float:
        if not self._enabled[i]:
            return 0.0
        tau = -self._tau_g[i] + 0.8 * self._qd[i]
        amps = tau / P.CURRENT_TO_EFFORT[i] + self._rng.normal(0.0, 0.002)
        return float(min(max(amps, -30.0), 30.0))

    def _feedback_frames(self) -> Dict[int, Frame]:
        q = [float(v) for v in self._q]
        frames: Dict[int, Frame] = {}
        motion = P.MotionStatus.REACHED if self._reached() else P.MotionStatus.NOT_REACHED
        frames[P.ARM_STATUS] = encode_arm_status(
            self._ctrl_mode, self._arm_status, self._move_mode, 0, motion, 0, self._err_code)
        xyz, rpy = self._model.flange_pose(q, self._model.forward(q))
        for f in encode_end_pose_feedback(xyz, rpy):
            frames[f.arbitration_id] = f
        for f in encode_joint_feedback(q):
            frames[f.arbitration_id] = f
        gbits = int(P.GripperStatus.HOMED) | (int(P.GripperStatus.DRIVER_ENABLED) if self._gripper_enabled else 0)
        geffort = 0.2 * self._gripper_effort if (self._gripper_enabled and self._gripper_moving) else 0.0
        frames[P.GRIPPER_FB] = encode_gripper_feedback(self._gripper, geffort, gbits)
        currents = [self._current(i) for i in range(6)]
        for i in range(6):
            frames[P.HIGH_SPEED_FB[i]] = encode_high_speed(
                i + 1, float(self._qd[i]), currents[i], round(q[i] * 1000.0))
        if (self._cycle - 1) % self._low_speed_every == 0:
            volts = 24.0 + float(self._rng.normal(0.0, 0.03))
            for i in range(6):
                amps = abs(currents[i])
                bits = int(P.DriverStatus.ENABLED) if self._enabled[i] else 0
                frames[P.LOW_SPEED_FB[i]] = encode_low_speed(
                    i + 1, round(volts, 1), round(32.0 + 0.5 * amps), round(30.0 + amps), bits,
                    (0.15 + 0.05 * amps) if self._enabled[i] else 0.02)
        return frames
