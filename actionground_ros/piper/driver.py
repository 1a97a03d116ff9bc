"""Agilex Piper driver over python-can (no ROS).

What it adds to the vendor SDK (its gaps: fault cases 21 and 40-43 of ``docs/fault_cases.md``):
frames are decoded strictly (wrong DLC, RTR and error frames are counted, never read as zeros);
joint feedback is assembled per cycle, a state
is only published when the three joint frames lie within ``feedback_window``
of each other (no torn states) and when it is plausible: no joint beyond the
arm's hard limits by more than ``position_tolerance``, no joint moved farther
than its velocity limit allows since the last accepted state (rejections are
counted; a well-formed frame is not a true one, and the arm's target is set
from these states at enable); joint commands go out as a complete set
(0x151 mode, 0x155-0x157, 0x159) or not at all; bus-off (error frames),
lost feedback and transmit failures are detected within ``fault_timeout``
(100 ms by default; the SDK takes ~250 ms or never; lost feedback is silence the
receive thread heard, so that a stall of this process is not taken for the
arm's: :data:`LISTEN_CREDIT`); a second sender on the
feedback IDs (another arm or tool on the bus: frames of one ID faster than the
arm sends them, or alternating between two positions) is a fault and no state
is used while it stands; the e-stop is the damped 0x150 B0 = 0x01, never the
reset 0x02 that drops the arm.

    with PiperDriver(interface="socketcan", channel="can0") as arm:
        arm.enable()                     # targets = measured first, then enable, confirmed
        arm.send_command(q, gripper=0.03)
        state = arm.latest()             # PiperState or None
"""

from __future__ import annotations

import collections
import functools
import json
import os
import shutil
import subprocess
import threading
import time
from dataclasses import dataclass
from typing import Callable, Optional, Sequence, Tuple

import numpy as np

from . import codec
from . import protocol as P
from .codec import (AccLimitFeedback, AngleSpeedLimitFeedback, ArmStatus, CodecError, GripperFeedback,
                    HighSpeedFeedback, JointFeedback, LowSpeedFeedback)

CAN_ERR_BUSOFF, CAN_ERR_CRTL = P.CAN_ERR_BUSOFF, P.CAN_ERR_CRTL  # (protocol's; importable from here too)


#: ros2_control's out-of-bounds tolerance on a measured joint [rad] (OUT_OF_BOUNDS_EXCEPTION_TOLERANCE).
POSITION_TOLERANCE = 0.0087
#: How far a reported gripper stroke may lie outside [0, GRIPPER_STROKE_MAX_M] and still be
#: taken [m] (a sensor offset); farther out it is bus noise or another device: rejected.
GRIPPER_STROKE_TOLERANCE = 0.005
#: The fastest the gripper's stroke may change between two of its 0x2A8 frames [m/s], for the
#: second-sender check only: not documented for the Piper [inferred], so generous (the
#: simulator's fingers move at 0.1 m/s); a second gripper is told by alternating strokes.
GRIPPER_SPEED_LIMIT = 0.5

#: The second-sender check's span, in feedback periods (0.2 s at 200 Hz): the window of bus time
#: over which the frames of one ID are counted and within which back-and-forth returns count;
#: also how long a second timeline of values is remembered without a frame, and how long the
#: bus must be free of both before :meth:`PiperDriver.recover` clears the fault.
SECOND_SENDER_PERIODS = 40
#: One arm sends one frame of each feedback ID per period: more than this factor times the
#: window's periods, plus 2 (a frame at each edge), is a second sender. Frames bunched in bus
#: time conserve their count over any window that spans the gap before them, so bunching up to
#: the window alone cannot reach it (the simulator's late thread runs at most ~10 cycles back to
#: back: at most 41 + 12 = 53 of the 62 allowed); two senders at 200 Hz exceed it after ~0.16 s.
SECOND_SENDER_RATE_FACTOR = 1.5
#: Frames of one ID that go back to the other of two timelines this many times within the
#: window (A B A B ...) are a second sender. One glitch frame gives one return (A B A); one arm
#: gives none (each of its frames lies within its motion of the one before).
SECOND_SENDER_RETURNS = 3
#: A return counts only when the timeline gone back to had a frame at most this many periods
#: before: a second sender's timeline is alive, one of the arm's own from before a jump is not,
#: and the reach of an old timeline (its motion since) grows to cover almost anything (found
#: with bursts read at once: a lost frame at 2.9 rad/s, then a frame within 0.6 rad of one
#: 0.2 s old, counted as a return). A second sender at 1/4 of the arm's rate or more is seen.
SECOND_SENDER_RETURN_AGE = 4
#: The receive thread's poll timeout [s] (``bus.recv``): how often it wakes on a silent bus.
RECEIVE_POLL = 0.01
#: The most one pass of the receive loop counts as time spent listening [s]. Lost feedback is
#: silence heard by the receive thread, not the age of the newest state: when this process
#: stalls (the GIL held by a blocking DDS publish, the CPU taken by other work), the arm's frames
#: wait in the socket and the tick can run before the receiver has read them; the age alone
#: then said "feedback lost" for the host's stall (issue 20: "joint feedback lost for 0.333 s"
#: right after activation, the simulated arm's thread stalled with the rest of the process).
#: A pass longer than this was a stall of this process, and counts as this much.
LISTEN_CREDIT = 0.025
#: The receive thread has not come round for this long [s] (at least ``fault_timeout``): a
#: fault of its own (this process stalled, or the thread is stuck), not lost feedback.
RECEIVE_STALL_TIMEOUT = 0.5


@functools.lru_cache(maxsize=1)
def piper_hard_limits() -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The Piper's own joint limits: (lower [rad], upper [rad], velocity [rad/s]), shape (6,) each.

    The bridge's limit envelope without its margin and fractions: the intersection of every
    source (URDF, AgileX SDK, firmware 0x474 max speed 3 rad/s), from the same description
    (imported here, not at module load: the driver alone needs no Pinocchio).
    """
    from ..core import RobotModel

    env = RobotModel.piper().envelope()
    return env.hard_lower.copy(), env.hard_upper.copy(), env.hard_velocity.copy()


class _SenderWatch:
    """Whether the frames of each feedback ID can come from one arm (used under the driver's lock).

    Two tests, each on the frames' own times (bus timestamps where the bus gives them), never on
    when this process read them, so that a burst after a stall of the receive thread is judged
    as the arm sent it:

    * rate (only on bus timestamps: read times bunch after a stall): more frames of one ID in
      the window than one arm sends;
    * values: per ID two timelines, the current one and the one before; a frame within the
      current one's reach (``speed x max(dt, period) + tol`` since its last frame) continues it,
      one within the other's reach goes back to it (a return, counted when that one had a frame
      within :data:`SECOND_SENDER_RETURN_AGE` periods), else it opens a new one (a jump, or a
      second sender's first frame). Returns within the window are counted.

    Args:
        period: the arm's feedback period [s].
        periods: the window, in periods (:data:`SECOND_SENDER_PERIODS`).
    """

    def __init__(self, period: float, periods: int = SECOND_SENDER_PERIODS):
        self.period = float(period)
        self.window = periods * self.period
        self.max_frames = int(SECOND_SENDER_RATE_FACTOR * periods) + 2
        self.return_age = SECOND_SENDER_RETURN_AGE * self.period
        self._times: dict = {}  # can_id -> deque of bus times [s]
        self._lines: dict = {}  # can_id -> [current, other]: (value, t) or None
        self._returns: dict = {}  # can_id -> deque of the frame times of returns [s]

    def rate(self, can_id: int, t: float) -> Optional[str]:
        """Note a frame of ``can_id`` at bus time ``t`` [s]; why no single arm sends so many, or None."""
        times = self._times.setdefault(can_id, collections.deque())
        if times and t < times[-1] - self.period:
            times.clear()  # the bus clock stepped back (a wall clock set): count afresh
        times.append(t)
        while times[0] <= t - self.window:
            times.popleft()
        if len(times) > self.max_frames:
            return (f"0x{can_id:03X}: {len(times)} frames in {self.window:.2f} s of bus time, one arm sends "
                    f"{self.window / self.period:.0f}")
        return None

    def values(self, can_id: int, value: np.ndarray, t: float, speed: np.ndarray, tol: float,
               unit: str = "rad") -> Optional[str]:
        """Note a frame of ``can_id`` with ``value`` at frame time ``t`` [s]; ``speed`` the fastest
        each value can change [unit/s], ``tol`` the measurement tolerance [unit]. Why its frames
        cannot come from one sender, or None."""
        lines = self._lines.setdefault(can_id, [None, None])
        returns = self._returns.setdefault(can_id, collections.deque())
        current, other = lines
        if other is not None and t - other[1] > self.window:
            other = None  # a timeline quiet for the whole window: a glitch or a jump long past

        def within(line) -> bool:
            reach = speed * max(t - line[1], self.period) + tol
            return bool(np.all(np.abs(value - line[0]) <= reach))

        returned = False
        if current is None or within(current):
            lines[:] = [(value, t), other]
        else:
            returned = other is not None and within(other) and t - other[1] <= self.return_age
            if returned:
                returns.append(t)  # back to the timeline before, alive: back and forth
            lines[:] = [(value, t), current]
        while returns and returns[0] <= t - self.window:
            returns.popleft()
        # Evidence is this frame's return (the third in the window): once the other sender is
        # gone its returns are old news, and recover() waits from the last one.
        if returned and len(returns) >= SECOND_SENDER_RETURNS:
            gap = float(np.max(np.abs(lines[0][0] - lines[1][0])))
            return (f"0x{can_id:03X}: frames alternate between two positions {gap:.3g} {unit} apart, "
                    f"{len(returns)} times back and forth in {t - returns[0]:.3f} s")
        return None


class PiperConnectionError(RuntimeError):
    """The CAN interface cannot be used (missing, down, wrong bitrate); the message says the fix."""


class PiperFault(RuntimeError):
    """The arm or the bus is not in a state to be commanded (reason in the message)."""


@dataclass(frozen=True)
class PiperState:
    """One consistent feedback cycle.

    Attributes:
        stamp: monotonic time of the newest joint frame of the set [s].
        q: joint angles J1..J6 [rad].
        qd: joint speeds from the high-speed frames [rad/s] (None until all six seen).
        effort: joint efforts from motor current [N m] (None until all six seen).
        gripper: gripper stroke [m] (None until seen).
        skew: spread of the three joint frames' arrival times [s].
        arm_status: the last 0x2A1, or None.
        enabled: per joint, whether its driver reports enabled (0x261-0x266 bit 6).
    """

    stamp: float
    q: tuple
    qd: Optional[tuple]
    effort: Optional[tuple]
    gripper: Optional[float]
    skew: float
    arm_status: Optional[ArmStatus]
    enabled: tuple


def check_socketcan(channel: str, bitrate: int) -> None:
    """Check a SocketCAN interface exists, is up and runs at ``bitrate``.

    Raises:
        PiperConnectionError: naming the problem and the command that fixes it. A missing
            ``ip`` tool only skips the bitrate check (containers often lack it).
    """
    sys_path = f"/sys/class/net/{channel}"
    if not os.path.isdir(sys_path):
        raise PiperConnectionError(
            f"CAN interface {channel!r} does not exist: plug in the USB-CAN adapter, or set the "
            f"channel parameter (ls /sys/class/net)")
    try:
        with open(os.path.join(sys_path, "operstate")) as fh:
            state = fh.read().strip()
    except OSError:
        state = "unknown"
    if state not in ("up", "unknown"):
        raise PiperConnectionError(
            f"CAN interface {channel!r} is {state}: sudo ip link set {channel} up type can bitrate {bitrate}")
    ip = shutil.which("ip")
    if ip is None:
        return
    try:
        out = subprocess.run([ip, "-details", "-json", "link", "show", channel], capture_output=True,
                             text=True, timeout=2.0, check=True).stdout
        info = json.loads(out)[0]
        actual = info.get("linkinfo", {}).get("info_data", {}).get("bittiming", {}).get("bitrate")
    except (subprocess.SubprocessError, ValueError, IndexError, KeyError, OSError):
        return
    if actual is not None and int(actual) != bitrate:
        raise PiperConnectionError(
            f"CAN interface {channel!r} runs at {actual} bit/s, the Piper needs {bitrate}: "
            f"sudo ip link set {channel} down && sudo ip link set {channel} up type can bitrate {bitrate}")


def _limits_error(name: str, value, rule: str):
    """The driver's limits and timings are its configuration: a bad one is the core's
    ConfigError (imported here: the driver alone needs no Pinocchio, which the core package's
    import brings)."""
    from actionground_ros.core.errors import ConfigError, ConfigIssue

    return ConfigError([ConfigIssue(name, value, rule)], "PiperDriver limits")


def _joint_vector(x, name: str) -> np.ndarray:
    try:
        v = np.array(x, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise _limits_error(name, x, f"must be 6 finite numbers (J1..J6): {exc}") from None
    if v.shape != (6,) or not np.all(np.isfinite(v)):
        raise _limits_error(name, x, "must be 6 finite numbers (J1..J6)")
    return v


class PiperDriver:
    """The Piper on one CAN bus.

    Args:
        interface: python-can interface ("socketcan" on a robot, "virtual" in tests).
        channel: CAN channel ("can0").
        bitrate: bus bitrate [bit/s]; the Piper needs 1 000 000.
        feedback_window: the three joint frames of a state must arrive within this [s]; less
            than the 5 ms feedback period, so that after a lost frame the next cycle's frames
            cannot complete a state with this cycle's (each frame completes one state at most).
        fault_timeout: no complete feedback, or failing transmission, for this long is a fault [s].
        bus: an already open python-can bus (then interface/channel are not used).
        clock: monotonic time source [s] for feedback stamps and the fault checks; the
            default is ``time.monotonic``. Tests pass a manual clock so that the
            ``fault_timeout`` bound is checked exactly rather than through thread timing.
        stall_tolerant: judge lost feedback by the silence the receive thread heard (each pass
            of its loop counted at most :data:`LISTEN_CREDIT`), so that a stall of this process
            is not taken for the arm going silent; a receive thread that has not come round for
            :data:`RECEIVE_STALL_TIMEOUT` is a fault of its own. Default: with the default clock
            only (a manual clock's steps would read as stalls); False: the newest state's age.
        bus_timestamps: time the frames by their bus timestamps (``msg.timestamp``: the
            kernel's receive time on SocketCAN) where the bus gives them, else by ``clock`` when
            read. Default: with the default clock only (an injected clock is then the one time
            base); a test that sends frames stamped by hand passes True with a manual clock.
        hard_lower, hard_upper: the arm's joint limits [rad], shape (6,); a state with a joint
            beyond them by more than ``position_tolerance`` is rejected. Default: the Piper's
            (:func:`piper_hard_limits`, the bridge's envelope plus its margin).
        velocity_limit: the fastest each joint can move [rad/s], shape (6,); a state that moved
            a joint farther than ``velocity_limit * dt + position_tolerance`` since the last
            accepted one (dt the time between them, at least ``feedback_period``) is rejected.
            Default: the Piper's firmware maximum, 3 rad/s.
        position_tolerance: measurement tolerance of both checks [rad] (ros2_control's 0.0087).
        feedback_period: the arm's feedback period [s] (200 Hz); the least dt of the jump check,
            so that states taken in a burst after a stall of this process are not jumps.
        on_state: called with every accepted :class:`PiperState`, on the receive thread.

    Plausibility: rejections are counted in ``rejected["implausible_position"]`` (per joint
    frame: a frame beyond the bounds is dropped alone, before it can take its slot in a
    state) / ``rejected["implausible_jump"]`` (per state). The first state after connect has no previous one: only
    its bounds are checked. States rejected without one accepted for longer than
    ``fault_timeout`` are a fault (:meth:`health`), latched until :meth:`recover`; then the
    next state is judged on its bounds alone again, so that a wrong reference cannot reject
    the true position for ever.

    A second sender on the feedback IDs (another arm or a tool configured with the arm's IDs):
    frames of one joint feedback ID (0x2A5-0x2A7), the gripper's (0x2A8) or a high-speed one
    (0x251-0x256) arriving faster than one arm sends them (1.5 x its rate over 0.2 s of bus
    time, :data:`SECOND_SENDER_RATE_FACTOR`; only with bus timestamps), or joint / gripper
    frames of one ID going back and forth between two positions farther apart than the arm can
    move (:data:`SECOND_SENDER_RETURNS`), is a fault at once, latched until :meth:`recover`
    finds the bus free of it for 0.2 s. Its reference is dropped and no state is used meanwhile
    (:meth:`latest` is None, ``on_state`` is not called, :meth:`enable` refuses): any state
    could be the other sender's, or mix both. The frames are timed by their bus timestamps
    (the kernel's receive time on SocketCAN, the send time on the virtual bus), so a burst of
    frames after a stall of this process is judged as the arm sent it; without them (an
    injected clock, a bus that gives none) only the values are judged. Withheld states (and
    0x2A8 frames) are counted in ``rejected["implausible_second_sender"]``.
    """

    def __init__(self, interface: str = "socketcan", channel: str = "can0", bitrate: int = P.BITRATE,
                 feedback_window: float = 0.003, fault_timeout: float = 0.1, bus=None,
                 clock: Callable[[], float] = time.monotonic,
                 hard_lower: Optional[Sequence[float]] = None, hard_upper: Optional[Sequence[float]] = None,
                 velocity_limit: Optional[Sequence[float]] = None,
                 position_tolerance: float = POSITION_TOLERANCE, feedback_period: float = 0.005,
                 on_state: Optional[Callable[[PiperState], None]] = None,
                 bus_timestamps: Optional[bool] = None, stall_tolerant: Optional[bool] = None):
        if hard_lower is None or hard_upper is None or velocity_limit is None:
            lo, hi, vel = piper_hard_limits()
            hard_lower = lo if hard_lower is None else hard_lower
            hard_upper = hi if hard_upper is None else hard_upper
            velocity_limit = vel if velocity_limit is None else velocity_limit
        self.hard_lower = _joint_vector(hard_lower, "hard_lower")
        self.hard_upper = _joint_vector(hard_upper, "hard_upper")
        self.velocity_limit = _joint_vector(velocity_limit, "velocity_limit")
        if not np.all(self.hard_lower < self.hard_upper):
            raise _limits_error("hard_lower", self.hard_lower.tolist(),
                                f"must be below hard_upper {self.hard_upper.tolist()} for every joint")
        if not np.all(self.velocity_limit > 0):
            raise _limits_error("velocity_limit", self.velocity_limit.tolist(), "must be > 0 rad/s for every joint")
        for name, v in (("position_tolerance", position_tolerance), ("feedback_period", feedback_period),
                        ("fault_timeout", fault_timeout), ("feedback_window", feedback_window)):
            if not (np.isfinite(v) and v >= 0 and (v > 0 or name == "position_tolerance")):
                raise _limits_error(name, v, "must be a finite number > 0 (position_tolerance >= 0)")
        self.position_tolerance = float(position_tolerance)
        self.feedback_period = float(feedback_period)
        self.on_state = on_state
        self._clock = clock
        # Bus timestamps order a cycle's frames, and time them for the second-sender check, on
        # the real clock; an injected clock (tests) is the one time base then unless told.
        self._bus_times = (clock is time.monotonic) if bus_timestamps is None else bool(bus_timestamps)
        self._stall_tolerant = (clock is time.monotonic) if stall_tolerant is None else bool(stall_tolerant)
        # Listening accounting (the receive thread writes, health() reads; float stores are
        # atomic): silence heard since the newest state [s], and when the loop last came round.
        self._heard_silence = 0.0
        self._rx_mark = 0.0  # set by connect
        self.interface, self.channel, self.bitrate = interface, channel, int(bitrate)
        self.feedback_window = float(feedback_window)
        self.fault_timeout = float(fault_timeout)
        self._bus = bus
        self._own_bus = bus is None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._estop_requested = threading.Event()  # set by emergency_stop: an enable in progress gives up
        self._thread: Optional[threading.Thread] = None
        self._joint = [None, None, None]  # (angles, t) per 0x2A5/6/7
        self._speed = [None] * 6
        self._effort = [None] * 6
        self._enabled = [False] * 6
        self._driver_faults = [0] * 6  # per joint driver: its fault bits (0x261-0x266 B5)
        # Set by a successful enable, cleared by disable / resume: from then on a joint driver
        # that reports disabled is a fault (one dropping out alone lets its joint fall).
        self._expect_enabled = False
        # Set by resume until the arm reports the e-stop gone (0x2A1 no longer EMERGENCY_STOP):
        # the 0x261-0x266 frames until then may have left the arm before it took the resume
        # (still powered: "enabled"), and an enable that counted them would start streaming to
        # drivers that are about to report off (a fault at once). Frames after that status come
        # after the resume (one sender, in order on the bus), so from then on they count.
        self._resume_pending = False
        self._gripper: Optional[GripperFeedback] = None
        self._gripper_at: Optional[float] = None  # receive time of the last accepted 0x2A8
        self._status: Optional[ArmStatus] = None
        self._status_at: Optional[float] = None  # receive time of the last 0x2A1
        self._state: Optional[PiperState] = None
        self._bus_off_at: Optional[float] = None
        self._error_at: Optional[float] = None  # the newest error frame of any class
        self._tx_fail_since: Optional[float] = None
        # the last accepted q, and per joint the receive time of the frame it came from
        self._reference: Optional[Tuple[np.ndarray, np.ndarray]] = None
        self._implausible_since: Optional[float] = None  # first rejection since the last acceptance
        self._implausible_why = ""
        self._implausible_fault: Optional[str] = None
        self._implausible_at: Optional[float] = None
        self._senders = _SenderWatch(self.feedback_period)
        self._sender_fault: Optional[str] = None  # the first evidence of a second sender
        self._sender_ids: set = set()  # the feedback IDs a second sender was seen on
        self._sender_at: Optional[float] = None  # receive time of the newest evidence
        self._limits: dict = {}
        self.rejected: collections.Counter[str] = collections.Counter()
        self.torn = 0
        self.frames = 0
        self.tx_failures = 0

    # ------------------------------------------------------------------ connection
    def connect(self) -> "PiperDriver":
        """Open the bus (with a clear error when it cannot be used) and start receiving."""
        if self._bus is None:
            if self.interface == "socketcan":
                check_socketcan(self.channel, self.bitrate)
            import can
            try:
                kwargs = {"bitrate": self.bitrate} if self.interface != "socketcan" else {}
                self._bus = can.Bus(interface=self.interface, channel=self.channel, **kwargs)
            except can.CanInterfaceNotImplementedError as exc:
                raise PiperConnectionError(f"python-can interface {self.interface!r} is not available here: {exc}") from exc
            except (can.CanError, OSError) as exc:
                raise PiperConnectionError(f"cannot open CAN {self.interface}:{self.channel}: {exc}") from exc
        self._stop.clear()
        self._rx_mark, self._heard_silence = self._clock(), 0.0
        self._thread = threading.Thread(target=self._receive, name="piper-rx", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop receiving and close the bus (if this driver opened it). Sends nothing."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        if self._own_bus and self._bus is not None:
            self._bus.shutdown()
            self._bus = None

    def __enter__(self) -> "PiperDriver":
        return self.connect()

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ feedback
    def _receive(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self._bus.recv(timeout=RECEIVE_POLL)
            except Exception:  # a closed or broken bus: the health check reports the silence
                time.sleep(RECEIVE_POLL)
                msg = None
            now = self._clock()
            self._listened(now)
            if msg is not None:
                self._handle(msg, now)

    def _listened(self, now: float) -> None:
        """One pass of the receive loop ended at ``now``: the time since the last counts as
        heard silence (reset by each new state), at most :data:`LISTEN_CREDIT`."""
        self._heard_silence += min(max(0.0, now - self._rx_mark), LISTEN_CREDIT)
        self._rx_mark = now

    def _handle(self, msg, now: float) -> None:
        if msg.is_error_frame:
            self.rejected["error_frame"] += 1
            self._error_at = now
            if msg.arbitration_id & CAN_ERR_BUSOFF:
                self._bus_off_at = now
            return
        try:
            fb = codec.decode_message(msg)
        except CodecError as exc:
            self.rejected[exc.reason] += 1
            return
        self.frames += 1
        # The bus timestamp (kernel receive time on SocketCAN) orders a cycle's frames; a late
        # read of this thread would spread or bunch them. Read time where the bus gives none.
        stamped = bool(self._bus_times and getattr(msg, "timestamp", 0.0))
        bus_t = float(msg.timestamp) if stamped else now
        with self._lock:
            accepted = self._on_feedback(fb, now, bus_t, stamped)
        if accepted is not None and self.on_state is not None:
            self.on_state(accepted)  # outside the lock: the callback may read the driver

    def _beyond_bounds(self, first: int, angles: np.ndarray) -> Optional[Tuple[str, str]]:
        """(counter reason, description) when joints ``first``, ``first + 1``, ... at ``angles``
        [rad] lie beyond the hard limits by more than the tolerance, else None."""
        seg = slice(first, first + len(angles))
        lo, hi = self.hard_lower[seg], self.hard_upper[seg]
        over = np.maximum(lo - angles, angles - hi)
        if not np.any(over > self.position_tolerance):
            return None
        k = int(np.argmax(over))
        return "implausible_position", (f"J{first + k + 1} = {angles[k]:.4g} rad, beyond its limits "
                                        f"[{lo[k]:.4f}, {hi[k]:.4f}] by {over[k]:.4g} rad")

    def _implausible(self, q: np.ndarray, times: np.ndarray) -> Optional[Tuple[str, str]]:
        """(counter reason, description) when no arm could have moved to state ``q`` since the
        last accepted one, measured at ``times`` (per joint, the receive time of its frame).
        Bounds are checked per frame (:meth:`_beyond_bounds`, before a frame takes its slot), so
        a state made of accepted frames is within them."""
        tol = self.position_tolerance
        if self._reference is not None:
            ref_q, ref_t = self._reference
            # The time between the two measurements of each joint (its frames), at least one
            # feedback period: frames taken in a burst after this process stalled are stamped
            # nearly together but lie a whole cycle of motion apart.
            dt = np.maximum(times - ref_t, self.feedback_period)
            allowed = self.velocity_limit * dt + tol
            excess = np.abs(q - ref_q) - allowed
            if np.any(excess > 0.0):
                j = int(np.argmax(excess))
                return "implausible_jump", (f"J{j + 1} moved {abs(q[j] - ref_q[j]):.4g} rad in {dt[j]:.4f} s "
                                            f"(at most {allowed[j]:.4g} rad at {self.velocity_limit[j]:.3g} rad/s)")
        return None

    def _watch_senders(self, can_id: int, t: float, stamped: bool, now: float,
                       value: Optional[np.ndarray] = None, speed: Optional[np.ndarray] = None,
                       tol: float = 0.0, unit: str = "rad") -> None:
        """Judge one frame of ``can_id`` at frame time ``t`` (bus time when ``stamped``) against a
        second sender (under the lock): its rate, and with ``value`` (what it reports, changing
        at most ``speed`` [unit/s], within ``tol``) its values. Evidence latches the fault, and
        renews it while it lasts (``recover`` waits for the bus to be free of it)."""
        why = self._senders.rate(can_id, t) if stamped else None
        if value is not None:
            why = self._senders.values(can_id, value, t, speed, tol, unit) or why
        if why is None:
            return
        self._sender_at = now
        self._sender_ids.add(can_id)
        if self._sender_fault is None:
            self._sender_fault = why
            # The reference may be the other sender's: the next state after recover() is
            # judged on its bounds alone.
            self._reference = None
            self._implausible_since = None

    def _second_sender(self) -> Optional[str]:
        """The latched second-sender fault as :meth:`health` words it, or None (under the lock)."""
        if self._sender_fault is None:
            return None
        ids = ", ".join(f"0x{i:03X}" for i in sorted(self._sender_ids))
        return (f"a second sender on the feedback IDs {ids} ({self._sender_fault}): another arm or tool on "
                "this CAN bus sends the arm's feedback; no joint state is used while it does (find it: "
                "candump; unplug it or move its IDs), then re-enable")

    def _on_feedback(self, fb, now: float, bus_t: Optional[float] = None,
                     stamped: bool = False) -> Optional[PiperState]:
        """Take one decoded frame (under the lock); the state it completed, if accepted.

        ``bus_t`` is the frame's time [s] (its bus timestamp when ``stamped``, else ``now``)."""
        t = now if bus_t is None else bus_t
        if isinstance(fb, JointFeedback):
            # A frame's own bounds first: a frame no arm could send (bus noise, a stray node on
            # the ID) is rejected alone and never enters its slot, so it cannot spoil the valid
            # frame of the same ID in this cycle (a whole state lost per garbage frame faulted
            # the bridge on "lost feedback" under a flood on a loaded machine).
            bad = self._beyond_bounds(2 * fb.index, np.asarray(fb.angles, dtype=float))
            if bad is not None:
                self._reject(bad, now)
                return None
            seg = slice(2 * fb.index, 2 * fb.index + 2)
            self._watch_senders(P.JOINT_FB_IDS[fb.index], t, stamped, now, np.asarray(fb.angles, dtype=float),
                                self.velocity_limit[seg], self.position_tolerance)
            self._joint[fb.index] = (fb.angles, now, t, False)
            slots = self._joint
            # A state is the newest frame of each of the three IDs, none of them used by a state
            # before, all within feedback_window (shorter than a period): so after a lost frame
            # the next cycle's frames never complete a state with this cycle's ("torn").
            complete = all(slots) and not any(used for *_, used in slots)
            bus = [b for _, _, b, _ in slots] if complete else []
            skew = max(bus) - min(bus) if complete else float("inf")
            if not complete or skew > self.feedback_window:
                if fb.index == 2:
                    self.torn += 1  # this cycle gave no state (a frame lost, late or from elsewhere)
            else:
                self._joint = [(a, rt, b, True) for a, rt, b, _ in slots]
                if self._sender_fault is not None:
                    # Any state now may be the other sender's or mix both: none is used.
                    self.rejected["implausible_second_sender"] += 1
                    return None
                times = [rt for _, rt, _, _ in slots]
                q = tuple(a for angles, _, _, _ in slots for a in angles)
                stamp = max(times)
                qa = np.array(q)
                per_joint = np.repeat(np.array(times, dtype=float), 2)
                bad = self._implausible(qa, per_joint)
                if bad is not None:
                    self._reject(bad, now)
                    return None
                self._reference = (qa, per_joint)
                self._implausible_since = None
                self._heard_silence = 0.0
                self._state = PiperState(
                    stamp=stamp, q=q,
                    qd=tuple(self._speed) if all(v is not None for v in self._speed) else None,
                    effort=tuple(self._effort) if all(v is not None for v in self._effort) else None,
                    gripper=self._fresh_gripper(stamp), skew=skew,
                    arm_status=self._status, enabled=tuple(self._enabled))
                return self._state
        elif isinstance(fb, HighSpeedFeedback):
            # Rate only: the position field's unit is unverified (0.001 rad or rad) and speed and
            # current are noisy, so their values tell no second sender apart.
            self._watch_senders(P.HIGH_SPEED_FB[fb.motor - 1], t, stamped, now)
            self._speed[fb.motor - 1] = fb.speed
            self._effort[fb.motor - 1] = fb.effort
        elif isinstance(fb, LowSpeedFeedback):
            # (before the arm took a resume: its power is about to drop, whatever the frame says)
            self._enabled[fb.motor - 1] = fb.enabled and not self._resume_pending
            self._driver_faults[fb.motor - 1] = fb.faults
        elif isinstance(fb, GripperFeedback):
            lo, hi = -GRIPPER_STROKE_TOLERANCE, P.GRIPPER_STROKE_MAX_M + GRIPPER_STROKE_TOLERANCE
            if not (np.isfinite(fb.stroke) and lo <= fb.stroke <= hi):
                # Bus noise or another device on 0x2A8: a -500 m finger must not reach joint_states.
                self.rejected["implausible_gripper"] += 1
                return None
            self._watch_senders(P.GRIPPER_FB, t, stamped, now, np.array([fb.stroke]),
                                np.array([GRIPPER_SPEED_LIMIT]), GRIPPER_STROKE_TOLERANCE, "m")
            if self._sender_fault is not None:
                self.rejected["implausible_second_sender"] += 1
                return None
            self._gripper, self._gripper_at = fb, now
        elif isinstance(fb, ArmStatus):
            self._status, self._status_at = fb, now
            if self._resume_pending and fb.arm_status != P.ArmStatusCode.EMERGENCY_STOP:
                self._resume_pending = False  # the arm took the resume: later frames follow it
        elif isinstance(fb, (AngleSpeedLimitFeedback, AccLimitFeedback)):
            self._limits[(type(fb).__name__, fb.motor)] = fb
        return None

    def _reject(self, bad: Tuple[str, str], now: float) -> None:
        reason, why = bad
        self.rejected[reason] += 1
        self._implausible_why = why
        if self._implausible_since is None:
            self._implausible_since = now
        if self._implausible_fault is None and now - self._implausible_since > self.fault_timeout:
            self._implausible_fault = (f"joint feedback implausible for {now - self._implausible_since:.3f} s "
                                       f"(last: {why}): sensor or bus fault?")
            self._implausible_at = now
            # From here the next state is judged on its bounds alone: if the reference itself
            # was wrong, the true position is taken again (the fault stays until recover()).
            self._reference = None

    def latest(self) -> Optional[PiperState]:
        """The newest consistent state, or None if none is fresh (older than fault_timeout) or a
        second sender is on the feedback IDs (the last state may already be the other's)."""
        with self._lock:
            s = self._state
            if self._sender_fault is not None:
                return None
        if s is None or self._clock() - s.stamp > self.fault_timeout:
            return None
        return s

    def now(self) -> float:
        """The driver's clock [s]: the time base of :attr:`PiperState.stamp`."""
        return self._clock()

    def enabled(self) -> tuple:
        with self._lock:
            return tuple(self._enabled)

    def _fresh_gripper(self, t: float) -> Optional[float]:
        """The gripper stroke [m] to put in a state stamped ``t`` (under the lock): None when
        no plausible 0x2A8 came within ``fault_timeout`` of it (a lost gripper feedback is
        unknown, never the last value on a fresh stamp)."""
        if self._gripper is None or self._gripper_at is None or abs(t - self._gripper_at) > self.fault_timeout:
            return None
        return self._gripper.stroke

    def health(self) -> Optional[str]:
        """None when the arm can be commanded, else the reason (a fault)."""
        now = self._clock()
        if self._bus_off_at is not None:
            return "CAN bus-off (error frame): check wiring and power, then re-enable"
        with self._lock:
            s, status = self._state, self._status
            implausible = self._implausible_fault
            second = self._second_sender()
            faults, enabled, expect = list(self._driver_faults), list(self._enabled), self._expect_enabled
        if second is not None:
            return second
        if implausible is not None:
            return implausible
        if s is None:
            return "no joint feedback from the arm"
        if now - s.stamp > self.fault_timeout:
            why = self._silence_fault(now, now - s.stamp)
            if why is not None:
                return why
        if self._tx_fail_since is not None and now - self._tx_fail_since > self.fault_timeout:
            return f"commands fail to transmit for {now - self._tx_fail_since:.3f} s"
        if status is not None and status.ok and (status.ctrl_mode != P.CtrlMode.CAN
                                                 or status.mode_feed != P.MoveMode.MOVE_J):
            return (f"arm not in CAN control / MOVE J (ctrl_mode 0x{status.ctrl_mode:02x}, "
                    f"mode 0x{status.mode_feed:02x}: teach or standby?); re-enable to re-assert the mode")
        if status is not None and status.arm_status == P.ArmStatusCode.EMERGENCY_STOP:
            return ("arm e-stopped (0x2A1 EMERGENCY_STOP): only a resume clears it (0x150 0x02, the bridge's "
                    "~/resume; it drops arm power: support the arm first)")
        if status is not None and not status.ok:
            name = P.ArmStatusCode(status.arm_status).name if status.arm_status in P.ArmStatusCode._value2member_map_ else hex(status.arm_status)
            return (f"arm status {name}, err_code 0x{status.err_code:04x} "
                    f"(angle limit {list(status.angle_limit_joints)}, comm error {list(status.comm_error_joints)})")
        bad = [(j + 1, f) for j, f in enumerate(faults) if f]
        if bad:
            return ("joint driver fault: " + "; ".join(
                f"joint{j} {'|'.join(b.name for b in P.DriverStatus if b & f)}" for j, f in bad)
                + " (0x261-0x266): check the arm, then re-enable")
        if expect and not all(enabled):
            off = [j + 1 for j, e in enumerate(enabled) if not e]
            return (f"joint driver(s) {off} report disabled while the arm is commanded (the joint is not "
                    "held); re-enable")
        return None

    def _silence_fault(self, now: float, age: float) -> Optional[str]:
        """The newest state is ``age`` [s] old (beyond ``fault_timeout``): the fault, or None
        while the receive thread has not yet heard ``fault_timeout`` of silence (it was
        stalled with this process; the frames sent meanwhile are still to be read)."""
        # (connect sets the mark before it starts the thread)
        listening = self._stall_tolerant and self._thread is not None and self._thread.is_alive()
        behind = max(0.0, now - self._rx_mark) if listening else 0.0
        if not listening or self._heard_silence + min(behind, LISTEN_CREDIT) > self.fault_timeout:
            return f"joint feedback lost for {age:.3f} s"
        if behind > max(RECEIVE_STALL_TIMEOUT, self.fault_timeout):
            return (f"CAN receive thread stalled for {behind:.3f} s (newest state {age:.3f} s old): this "
                    "process did not run it (an overloaded host? see docs/piper_hardware.md, under load)")
        return None

    @property
    def estop_requested(self) -> bool:
        """:meth:`emergency_stop` was called and :meth:`resume` has not been since."""
        return self._estop_requested.is_set()

    def arm_estopped(self) -> bool:
        """The arm reports an e-stop (0x2A1 arm_status EMERGENCY_STOP), whoever sent it: this
        driver, another node on the bus, or one from before this driver connected; only a
        resume (0x150 0x02) clears it."""
        with self._lock:
            status, at = self._status, self._status_at
        # A status older than fault_timeout says nothing now (feedback lost): a resume on a
        # stale e-stop would drop arm power for nothing.
        return (status is not None and status.arm_status == P.ArmStatusCode.EMERGENCY_STOP
                and at is not None and self._clock() - at <= self.fault_timeout)

    @property
    def bus_off(self) -> bool:
        """A bus-off error frame came and :meth:`recover` has not cleared it yet."""
        return self._bus_off_at is not None

    def clear_bus_off(self) -> None:
        """Forget a bus-off after the operator fixed the cause (re-enable afterwards)."""
        self._bus_off_at = None

    def recover(self, quiet: Optional[float] = None) -> Optional[str]:
        """Clear the latched faults whose cause is gone; None when none is left, else why not.

        A bus-off is cleared once the bus works again: a state accepted after the last error
        frame and no error frame for ``quiet`` [s] (default: ten feedback periods). An
        implausibility fault is cleared once a plausible state has been accepted since. A
        second sender is cleared once none was seen for :data:`SECOND_SENDER_PERIODS` periods
        (0.2 s; its frames of one ID may come that far apart and still be counted); the
        feedback is then judged afresh (the first state on its bounds alone).
        Sends nothing (in particular never the 0x150 0x02 reset, which drops the arm).
        """
        quiet = 10.0 * self.feedback_period if quiet is None else float(quiet)
        now = self._clock()
        with self._lock:
            s = self._state
            if self._bus_off_at is not None:
                last_error = max(self._bus_off_at, self._error_at or self._bus_off_at)
                if s is None or s.stamp <= last_error:
                    return ("CAN bus-off: no joint feedback since the bus-off "
                            f"{now - self._bus_off_at:.3f} s ago (check wiring and power; is the bus up?)")
                if now - last_error < quiet:
                    return f"CAN bus-off: an error frame {now - last_error:.3f} s ago; the bus is not quiet yet"
                self._bus_off_at = None
            if self._sender_fault is not None:
                if now - self._sender_at < self._senders.window:
                    return f"{self._second_sender()}; seen {now - self._sender_at:.3f} s ago"
                self._sender_fault, self._sender_at = None, None
                self._sender_ids = set()
                self._senders = _SenderWatch(self.feedback_period)
                self._reference = None
            if self._implausible_fault is not None:
                if s is None or s.stamp <= self._implausible_at:
                    return f"{self._implausible_fault}; no plausible state since"
                self._implausible_fault = None
        return None

    # ------------------------------------------------------------------ commands
    def _send(self, frames) -> bool:
        import can
        try:
            for f in frames:
                self._bus.send(codec.to_message(f), timeout=0.005)
        except (can.CanError, OSError):
            self.tx_failures += 1
            if self._tx_fail_since is None:
                self._tx_fail_since = self._clock()
            return False
        self._tx_fail_since = None
        return True

    def set_mode(self, speed_percent: int = 100) -> bool:
        """CAN control, MOVE J, speed percent (0x151)."""
        return self._send([codec.encode_motion_ctrl_2(P.CtrlMode.CAN, P.MoveMode.MOVE_J, int(speed_percent))])

    def send_command(self, q: Sequence[float], gripper: Optional[float] = None,
                     gripper_effort: float = 1.0) -> bool:
        """One complete command cycle: 0x155-0x157 and (optionally) 0x159.

        All frames are encoded before any is sent (a bad value raises CodecError and sends
        nothing); a transmit failure returns False and the next cycle sends a fresh set. The
        mode (0x151) is set once by :meth:`set_mode` / :meth:`enable`, not re-asserted every
        cycle: if the arm leaves CAN / MOVE J (teach, standby), :meth:`health` reports it and
        the caller stops commanding.
        """
        frames = [*codec.encode_joint_command(q)]
        if gripper is not None:
            frames.append(codec.encode_gripper(gripper, gripper_effort))
        return self._send(frames)

    def enable(self, timeout: float = 5.0, speed_percent: int = 100,
               target: Optional[Sequence[float]] = None) -> PiperState:
        """Enable the six joint drivers, holding the measured position.

        The targets are set to the measured position first (so nothing moves on enable;
        clamped into the hard limits, :meth:`enable_target`),
        then 0x471 {7, enable} is repeated every 10 ms until all six drivers report enabled.
        Returns the state whose position was sent last: the arm's target from then on.

        Args:
            target: the position [rad] to send instead of the measured one, for motors that
                are already enabled and hold it (the last command a stream left them at):
                re-asserting it moves nothing, while the measured position of an arm still
                settling would move its target back by the tracking lag.

        Raises:
            PiperFault: no fresh feedback, or not all drivers enabled within ``timeout``.
        """
        deadline = time.monotonic() + timeout
        state = self.latest()
        while state is None and time.monotonic() < deadline:
            if self._estop_requested.is_set():
                raise PiperFault("enable refused: an emergency stop was requested (resume first)")
            self._refuse_on_second_sender("enable refused")
            time.sleep(0.005)
            state = self.latest()
        if state is None:
            raise PiperFault("enable refused: no joint feedback (is the arm powered and in slave mode?)")
        with self._lock:
            # Only drivers that report enabled after this request count (a reset or a
            # disable may have happened since the last low-speed frames).
            self._enabled = [False] * 6
            self._expect_enabled = False
        while time.monotonic() < deadline:
            if self._estop_requested.is_set():
                raise PiperFault("enable abandoned: an emergency stop was requested meanwhile")
            # (the target sent below is a measured position: it must be the arm's)
            self._refuse_on_second_sender("enable abandoned")
            state = self.latest() or state
            self.set_mode(speed_percent)
            self.send_command(self.enable_target(state.q if target is None else target))
            self._send([codec.encode_motor_enable(True)])
            time.sleep(0.01)
            if all(self.enabled()):
                with self._lock:
                    self._expect_enabled = True
                return state
        if self.resume_pending():
            raise PiperFault(f"enable failed: the arm still reports the e-stop {timeout} s after the resume "
                             "(0x2A1 EMERGENCY_STOP): call ~/resume again, or use the arm's own reset")
        raise PiperFault(f"enable failed: drivers enabled {list(self.enabled())} after {timeout} s")

    def _refuse_on_second_sender(self, what: str) -> None:
        with self._lock:
            why = self._second_sender()
        if why is not None:
            raise PiperFault(f"{what}: {why}")

    def enable_target(self, q: Sequence[float]) -> np.ndarray:
        """The position [rad] an enable sends for ``q``: clamped into the hard limits.

        A measured position may lie up to ``position_tolerance`` beyond them (an arm fallen
        onto its mechanical stop, a sensor offset) and still be accepted; sending it raw
        would command beyond the limits (the firmware answers TARGET_EXCEEDS_LIMIT) and the
        stream, which starts clamped (``JointCommandStreamer.reset``), would then step from
        it. The caller starts its stream from this same value."""
        with self._lock:
            lo, hi = self.hard_lower, self.hard_upper
        return np.minimum(np.maximum(np.asarray(q, dtype=float), lo), hi)

    def check_firmware_limits(self, timeout: float = 0.5, max_speed: float = 3.0, max_acc: float = 5.0) -> dict:
        """Query the firmware's joint limits (0x472 -> 0x473 / 0x47C) and refuse corrupt ones.

        Raises:
            PiperFault: a motor did not answer, or reports min >= max angle, a speed limit
                outside (0, max_speed] or an acceleration limit outside (0, max_acc].
        """
        with self._lock:
            self._limits = {}
        for motor in range(1, 7):
            self._send([codec.encode_query_limits(motor, P.QueryContent.ANGLE_AND_MAX_SPEED),
                        codec.encode_query_limits(motor, P.QueryContent.MAX_ACC)])
        deadline = time.monotonic() + timeout
        while len(self._limits) < 12 and time.monotonic() < deadline:
            time.sleep(0.005)
        with self._lock:
            limits = dict(self._limits)
        problems = []
        for motor in range(1, 7):
            ang = limits.get(("AngleSpeedLimitFeedback", motor))
            acc = limits.get(("AccLimitFeedback", motor))
            if ang is None or acc is None:
                problems.append(f"J{motor}: no answer to the limit query")
                continue
            if not ang.min_angle < ang.max_angle:
                problems.append(f"J{motor}: angle limits min {ang.min_angle:.3f} >= max {ang.max_angle:.3f} rad")
            if not 0.0 < ang.max_speed <= max_speed + 1e-9:
                problems.append(f"J{motor}: max speed {ang.max_speed:.3f} rad/s outside (0, {max_speed}]")
            if not 0.0 < acc.max_acc <= max_acc + 1e-9:
                problems.append(f"J{motor}: max acceleration {acc.max_acc:.3f} rad/s^2 outside (0, {max_acc}]")
        if problems:
            raise PiperFault("firmware limits look corrupt (reset them with the vendor tool): " + "; ".join(problems))
        return limits

    def set_limits(self, hard_lower: Sequence[float], hard_upper: Sequence[float],
                   velocity_limit: Sequence[float]) -> None:
        """Replace the limits feedback is judged by (as the constructor's arguments): the bridge
        sets its envelope's once the arm's own limits are known (0x473/0x47C at configure)."""
        lo, hi = _joint_vector(hard_lower, "hard_lower"), _joint_vector(hard_upper, "hard_upper")
        vel = _joint_vector(velocity_limit, "velocity_limit")
        if not np.all(lo < hi) or not np.all(vel > 0):
            raise _limits_error("limits", {"hard_lower": lo.tolist(), "hard_upper": hi.tolist(),
                                           "velocity_limit": vel.tolist()},
                                "must have hard_lower < hard_upper and velocity_limit > 0 for every joint")
        with self._lock:
            self.hard_lower, self.hard_upper, self.velocity_limit = lo, hi, vel

    def emergency_stop(self) -> bool:
        """Damped e-stop (0x150 B0 = 0x01): the arm descends slowly and takes no motion. An
        :meth:`enable` in progress on another thread stops sending and raises, and every
        enable raises until :meth:`resume` (the only thing that ends an e-stop)."""
        self._estop_requested.set()
        return self._send([codec.encode_emergency_stop()])

    def disable(self) -> bool:
        """Cut motor power (0x471 {7, disable}): the arm FALLS. Only on explicit request."""
        with self._lock:
            self._enabled = [False] * 6
            self._expect_enabled = False
        return self._send([codec.encode_motor_enable(False)])

    def resume(self) -> bool:
        """Clear an e-stop with 0x150 B0 = 0x02. The firmware then drops power (the arm
        falls): support the arm first, then :meth:`enable`."""
        with self._lock:
            self._enabled = [False] * 6
            self._expect_enabled = False
            self._resume_pending = True
        self._estop_requested.clear()
        return self._send([codec.encode_resume()])

    def resume_pending(self) -> bool:
        """A resume was sent and the arm has not reported the e-stop gone yet (its driver
        reports are not taken as enabled until it has)."""
        with self._lock:
            return self._resume_pending


def arm_limit_source(limits: dict, name: str = "arm", joint_names: Sequence[str] = (
        "joint1", "joint2", "joint3", "joint4", "joint5", "joint6")):
    """The limits the arm reported (:meth:`PiperDriver.check_firmware_limits`' result) as a
    :class:`~actionground_ros.core.limits.LimitSource`: per joint the 0x473 angle range [rad]
    and max speed [rad/s], the 0x47C max acceleration [rad/s^2] (joints without an answer are
    left out)."""
    from ..core.limits import LimitSource  # lazy: the driver alone needs no Pinocchio

    pos, vel, acc = {}, {}, {}
    for motor, j in enumerate(joint_names, start=1):
        ang = limits.get(("AngleSpeedLimitFeedback", motor))
        a = limits.get(("AccLimitFeedback", motor))
        if ang is not None:
            pos[j] = (float(ang.min_angle), float(ang.max_angle))
            vel[j] = float(ang.max_speed)
        if a is not None:
            acc[j] = float(a.max_acc)
    return LimitSource(name, position=pos, velocity=vel, acceleration=acc)
