"""BridgeSupervisor: the Piper bridge's command, hold, e-stop and fault logic, without ROS.

``piper_can_bridge`` keeps the services, the threads, the driver calls and the publishing;
everything it decides lives here, driven with an injected time ``now`` [s] (the node passes
``time.monotonic()``; tests step a clock of their own), in the shape of
:class:`actionground_ros.core.supervisor.ExecutionSupervisor` under ``actionground_node``.

Inputs: joint commands with their receive time (:meth:`take_command`); per tick the driver's
health (:meth:`tick`); the requests (:meth:`estop`,
:meth:`disable`, :meth:`begin_enable` / :meth:`enabled`, :meth:`resume`, :meth:`set_fault`)
and the lifecycle (:attr:`active`). Output per tick (:class:`BridgeTick`): the command set to
send (one limited step of the stream, checked by the limit monitor), the gripper target, whether
to send a damped e-stop now, a fault that arose in this tick, and the status.

The watchdog (the Piper has no host-loss protection): a command older than
``command_hold_timeout`` -> the stream brakes from where the last command left it to rest inside
the envelope (:meth:`JointCommandStreamer.halt`, once per stale spell) and holds there; older
than ``command_estop_timeout`` -> damped e-stop, once (latched until :meth:`resume`). The hold
never latches the measured position: mid-motion the arm lags its command, and a target at the
measured position reversed it by up to that lag; a second sender on the feedback IDs would be
latched with it (issue 20, item 3). Driver health not None -> fault: nothing more is
commanded until :meth:`enabled`. The stream itself (:class:`JointCommandStreamer`, inside the
envelope, rate limited) and the limit monitor (:class:`MotionLimitChecker`) are the
supervisor's: every set the bridge sends is one :meth:`tick` or :meth:`halt_step`.

Why nothing is commanded is a :class:`BridgeStatus` with a (diagnostics level, message) in
:data:`STATUS`; a fault carries its reason (:attr:`fault`).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from actionground_ros.core.safety import MotionLimitChecker
from actionground_ros.core.streaming import JointCommandStreamer

#: The way out of an e-stop, said wherever one refuses something.
RESUME_HINT = "call ~/resume (0x150 0x02 drops arm power: support the arm first)"


class BridgeStatus(str, enum.Enum):
    """What the bridge does now (the value is the code shown in /diagnostics)."""

    INACTIVE = "inactive"
    WAITING_FOR_COMMAND = "waiting_for_command"
    OK = "ok"
    HOLDING = "holding"
    ESTOP = "estop"
    FAULT = "fault"
    DISABLED = "disabled"
    ENABLING = "enabling"
    RESUMED = "resumed"


#: Status codes with their (diagnostics level, message). FAULT's message is the fault's reason.
STATUS = {
    BridgeStatus.INACTIVE: ("warn", "inactive"),
    BridgeStatus.WAITING_FOR_COMMAND: ("ok", "streaming: holding the enable target, no joint command yet"),
    BridgeStatus.OK: ("ok", "streaming"),
    BridgeStatus.HOLDING: ("ok", "streaming: no joint command within command_hold_timeout, braked to rest and "
                                 "holding there"),
    BridgeStatus.ESTOP: ("error", f"e-stop: {RESUME_HINT}, then ~/enable"),
    BridgeStatus.FAULT: ("error", "fault: commanding stopped, call ~/enable after fixing it"),
    BridgeStatus.DISABLED: ("warn", "disabled on request: motors off, ~/enable to resume"),
    BridgeStatus.ENABLING: ("warn", "re-enabling: nothing streamed until the motors report enabled"),
    BridgeStatus.RESUMED: ("warn", "e-stop cleared by ~/resume: motors off"),
}

#: The statuses in which nothing is commanded until an enable (:meth:`BridgeSupervisor.enabled`).
STOPPED = (BridgeStatus.FAULT, BridgeStatus.DISABLED, BridgeStatus.ENABLING, BridgeStatus.RESUMED)

#: The bridge's counters (``counters[...]``), all from zero at construction.
COUNTERS = ("commands", "rejected", "sent_sets", "tx_failures", "holds", "estops", "limit_violations",
            "unpublished_states")


@dataclass(frozen=True)
class BridgeConfig:
    """The watchdog's figures (the bridge parameters of the same names) [s]."""

    command_hold_timeout: float = 0.1
    command_estop_timeout: float = 0.5

    def issue(self) -> Optional[str]:
        """Why these figures cannot run (the hold comes before the e-stop), or None."""
        if not self.command_estop_timeout > self.command_hold_timeout:
            return (f"command_estop_timeout = {self.command_estop_timeout} s must be longer than "
                    f"command_hold_timeout = {self.command_hold_timeout} s (the hold comes before the e-stop): "
                    "raise command_estop_timeout")
        return None


@dataclass
class BridgeTick:
    """What one tick produced.

    Attributes:
        command: The arm joint set to send now [rad], shape (6,) (already checked by the limit
            monitor), or None: send nothing.
        gripper: Gripper stroke target [m] to send with it, or None (none commanded).
        estop: Send a damped e-stop (0x150 0x01) now (the watchdog's; once).
        fault: A fault that arose in this tick (its reason), or None.
        status: The status after the tick.
        age: The age of the last command [s] (None: none since the enable).
    """

    command: Optional[np.ndarray] = None
    gripper: Optional[float] = None
    estop: bool = False
    fault: Optional[str] = None
    status: BridgeStatus = BridgeStatus.INACTIVE
    age: Optional[float] = None


class BridgeSupervisor:
    """The Piper bridge's decisions: commands, hold, e-stop, faults; no ROS, no bus, no clock."""

    def __init__(self, config: BridgeConfig = BridgeConfig()):
        self.config = config
        #: Counter name -> count (COUNTERS). The node may replace the mapping (a dict-like
        #: that records each change): the supervisor only reads and assigns its items.
        self.counters = dict.fromkeys(COUNTERS, 0)
        self.active = False  #: the lifecycle is active (set by the node)
        #: Called with the reason of each new fault, once, as it is recorded (the node logs it;
        #: the reliability campaign notes its time): whoever raised it (tick, halt step, node).
        self.fault_listeners: list = []
        self.streamer: Optional[JointCommandStreamer] = None
        self.monitor: Optional[MotionLimitChecker] = None
        self.reset()

    def reset(self) -> None:
        """Forget everything but the counters and the lifecycle (a new configure, a new driver)."""
        self.streamer = self.monitor = None
        self.estopped = False  #: an e-stop this bridge decided or was asked for stands (until resume)
        self._stopped: Optional[BridgeStatus] = None  # one of STOPPED, or None
        self._fault: Optional[str] = None
        self._command = None  # (arm q, gripper stroke, receive time)
        self._fresh_since_hold = False  # a command came since the last brake (a new stale spell brakes)
        self._moving = BridgeStatus.WAITING_FOR_COMMAND  # what the last commanding tick did

    def end_stream(self) -> None:
        """No stream any more (cleanup): no commands, the last one dropped (a fault stays)."""
        self.active = False
        self.streamer = self.monitor = None
        self._command = None

    # ------------------------------------------------------------------ state
    @property
    def fault(self) -> Optional[str]:
        """The reason of the fault that stopped commanding, or None (no fault)."""
        return self._fault if self._stopped is BridgeStatus.FAULT else None

    @property
    def stopped(self) -> Optional[BridgeStatus]:
        """Why nothing is commanded until an enable (one of STOPPED), or None."""
        return self._stopped

    @property
    def commanding(self) -> bool:
        """The stream's commands reach the arm: active, a stream, no fault or stop, no e-stop."""
        return self.active and self._stopped is None and not self.estopped and self.streamer is not None

    def status(self) -> BridgeStatus:
        if self._stopped is BridgeStatus.FAULT:
            return BridgeStatus.FAULT
        if self.estopped:
            return BridgeStatus.ESTOP
        if self._stopped is not None:
            return self._stopped
        if not self.active or self.streamer is None:
            return BridgeStatus.INACTIVE
        return self._moving

    def status_level_message(self) -> tuple:
        """(diagnostics level, message) of the status now (a fault: its reason)."""
        code = self.status()
        level, message = STATUS[code]
        return level, (self._fault if code is BridgeStatus.FAULT else message)

    def stop_message(self) -> Optional[str]:
        """Why commanding stopped until an enable (a fault's reason, else the stop's message),
        or None."""
        if self._stopped is None:
            return None
        return self._fault if self._stopped is BridgeStatus.FAULT else STATUS[self._stopped][1]

    # ------------------------------------------------------------------ inputs
    def take_command(self, q: Sequence[float], gripper: Optional[float], now: float) -> None:
        """A joint command (arm q [rad], gripper stroke [m] or None) received at ``now``."""
        self.counters["commands"] += 1
        self._fresh_since_hold = True
        self._command = (np.array(q, dtype=float).reshape(6), gripper, float(now))

    def count_rejected(self) -> None:
        self.counters["rejected"] += 1

    def set_fault(self, why: str) -> bool:
        """Stop commanding for ``why`` (until an enable). False when that fault already stands."""
        if self._stopped is BridgeStatus.FAULT and self._fault == why:
            return False
        self._stopped, self._fault = BridgeStatus.FAULT, why
        for listener in self.fault_listeners:
            listener(why)
        return True

    def estop(self) -> None:
        """An e-stop was sent (asked for, or the watchdog's): latched until :meth:`resume`."""
        self.estopped = True
        self.counters["estops"] += 1

    def disable(self) -> None:
        """The motors were switched off on request."""
        self._stopped, self._fault = BridgeStatus.DISABLED, None

    def resume(self) -> None:
        """The e-stop was cleared (0x150 0x02): the motors are off until an enable."""
        self.estopped = False
        self._stopped, self._fault = BridgeStatus.RESUMED, None

    def begin_enable(self) -> None:
        """A re-enable is under way: stop streaming first (a fault or stop that stands stays)."""
        if self._stopped is None:
            self._stopped, self._fault = BridgeStatus.ENABLING, None

    def can_continue(self, all_enabled: bool) -> Optional[np.ndarray]:
        """The last command, if an enable may go on with the same stream from it (motors powered,
        nothing stopped, at rest on it: a clean deactivate), else None (start from measured)."""
        s = self.streamer
        if s is None or self._stopped is not None or self.estopped or not all_enabled or np.any(s.velocity):
            return None
        return s.command.copy()

    def start_stream(self, envelope, period: float, target: Sequence[float], measured: Sequence[float],
                     monitor: bool = True) -> np.ndarray:
        """A new stream (and limit monitor) from rest at ``target`` (where the enable left the
        arm); its first command."""
        streamer = JointCommandStreamer(envelope, period)
        first = streamer.reset(np.asarray(target, dtype=float))
        self.monitor = None
        if monitor:
            self.monitor = MotionLimitChecker(envelope, period)
            self.monitor.check(first, measured=np.array(measured, dtype=float))
        self.streamer = streamer
        return first

    def enabled(self, first: np.ndarray) -> None:
        """The motors report enabled and the stream stands at ``first``: commanding goes on,
        holding ``first`` (clipped into the envelope) until a command comes (older commands are
        dropped)."""
        if self.streamer is not None:
            self.streamer.set_target(np.asarray(first, dtype=float), 0.0)
        self._fresh_since_hold = False
        self._command = None
        self._stopped, self._fault = None, None
        self._moving = BridgeStatus.WAITING_FOR_COMMAND

    # ------------------------------------------------------------------ cycle
    def tick(self, now: float, health: Optional[str]) -> BridgeTick:
        """One command cycle at ``now``: ``health`` is the driver's verdict (None: the arm can be
        commanded). The measured state is not an input: nothing is commanded from it (a hold
        brakes the last command; an enable starts from the target it was given)."""
        if not self.commanding:
            return BridgeTick(status=self.status())
        if health is not None:
            self.set_fault(health)
            return BridgeTick(fault=health, status=self.status())
        command = self._command
        age = now - command[2] if command is not None else None
        if age is not None and age > self.config.command_estop_timeout:
            self.estop()  # damped descent; never the 0x02 reset
            return BridgeTick(estop=True, status=self.status(), age=age)
        grip = None
        if age is None:
            pass  # none since the enable: waiting, the stream stands at the enable target
        elif age > self.config.command_hold_timeout:
            # Commands went stale: brake the last command to rest (inside the envelope, within the
            # acceleration limit, no reversal), once per stale spell, and hold there.
            if self._fresh_since_hold:
                self.streamer.halt()
                self._fresh_since_hold = False
                self.counters["holds"] += 1
            self._moving = BridgeStatus.HOLDING
        else:
            self.streamer.set_target(command[0], 0.0)
            grip = command[1]
            self._moving = BridgeStatus.OK
        q, why = self._checked(self.streamer.step())
        if why is not None:
            return BridgeTick(fault=why, status=self.status(), age=age)
        return BridgeTick(command=q, gripper=grip, status=self.status(), age=age)

    def halt_step(self, health: Optional[str]) -> BridgeTick:
        """One step of a halt requested on the streamer (deactivate, shutdown), checked like a
        tick's; a fault when ``health`` is not None or the monitor objects."""
        if self._stopped is not None or self.estopped or self.streamer is None:
            return BridgeTick(status=self.status())
        if health is not None:
            self.set_fault(health)
            return BridgeTick(fault=health, status=self.status())
        q, why = self._checked(self.streamer.step())
        return BridgeTick(command=q, fault=why, status=self.status())

    def at_rest(self) -> bool:
        """The stream's last command is at rest (or there is no stream)."""
        return self.streamer is None or not np.any(self.streamer.velocity)

    def sent(self, ok: bool) -> None:
        """A command set went out (``ok``) or failed to transmit."""
        self.counters["sent_sets" if ok else "tx_failures"] += 1

    def _checked(self, q: np.ndarray):
        """(q, None) when the monitor passes q, else (None, why) with the fault set."""
        if self.monitor is not None:
            why = self.monitor.check(q)
            if why is not None:
                self.counters["limit_violations"] += 1
                why = f"limit monitor: {why}"
                self.set_fault(why)
                return None, why
        return q, None
