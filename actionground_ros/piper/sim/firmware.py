"""The simulated Piper's firmware: the bus, the cycle, the commands it takes and the feedback it sends."""

from __future__ import annotations

import collections
import math
import threading
import time
from typing import Any, Deque, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from ...core.descriptions.piper import FIRMWARE_JOINT_LIMITS_DEG, LIMITS
from .. import protocol as P
from ..codec import (
    CodecError, Frame, GripperCommand, JointCommand, MotionCtrl1, MotionCtrl2, MotorEnable,
    QueryLimits, decode_message, encode_acc_limit_feedback, encode_angle_speed_limit_feedback,
    encode_arm_status, encode_end_pose_feedback, encode_gripper_feedback, encode_high_speed,
    encode_joint_feedback, encode_low_speed, to_message,
)
from .constants import (
    CAN_ERR_BUSOFF, _ANGLE_LIMIT_MASK, _COMMAND_IDS, _EPS_T, _FIRMWARE_QUERY, _HISTORY,
    _LOW_SPEED_HZ, _MOVING_STATUSES,
)
from .faults import _FaultInjection
from .plant import _limits_rad, _PiperModel, _Plant
from .state import SimState, _frozen

# ---------------------------------------------------------------------------------------------
# The simulator
# ---------------------------------------------------------------------------------------------


class SimulatedPiper(_FaultInjection, _Plant):
    """A simulated Agilex Piper arm on a python-can bus (see the package docstring, :mod:`actionground_ros.piper.sim`).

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
        # (start position [rad] (6,), drift [rad/s] (6,), start time, end time [s], IDs) or None
        self._second_sender: Optional[Tuple[np.ndarray, np.ndarray, float, float, Tuple[int, ...]]] = None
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
                second_sender=self._second_sender is not None,
                received=_frozen(self._received), ignored=_frozen(self._ignored),
                rejected=_frozen(self._rejected), ignore_reasons=_frozen(self._ignore_reasons),
                reject_reasons=_frozen(self._reject_reasons), clamped=self._clamped,
                sent=_frozen(self._sent), tx_errors=self._tx_errors, overruns=self._overruns)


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
        if self._second_sender is not None and t >= self._second_sender[3] - _EPS_T:
            self._second_sender = None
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
            for f in self._second_sender_frames():
                self._send(to_message(f))
        self._replies = []
        self._cycle_cv.notify_all()

    def _second_sender_frames(self) -> List[Frame]:
        """This cycle's frames of the injected second sender (:meth:`inject_second_sender`)."""
        if self._second_sender is None:
            return []
        start, rate, t0, _, ids = self._second_sender
        q = np.clip(start + rate * (self._now() - t0), self._lower, self._upper)
        return [f for f in encode_joint_feedback([float(v) for v in q]) if f.arbitration_id in ids]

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
