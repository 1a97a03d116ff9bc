"""Fault injection into the simulated Piper (each method documented)."""

from __future__ import annotations

import math
from typing import Iterable, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from .. import protocol as P
from .constants import CAN_ERR_CRTL, SIM_FEEDBACK_IDS, _HISTORY
from .plant import _limits_rad


class _FaultInjection:
    """Fault injection of :class:`~actionground_ros.piper.sim.SimulatedPiper`: lost, torn,
    truncated, remote and error frames, bus-off, a second sender on the feedback IDs, forced
    arm statuses, narrowed limits, slow enables. Each takes effect at the next cycle; durations
    are simulated time."""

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

    def inject_second_sender(self, offset: Union[float, Sequence[float]] = 0.0,
                             rate: Union[float, Sequence[float]] = 1.0, duration: Optional[float] = None,
                             ids: Iterable[int] = P.JOINT_FB_IDS) -> None:
        """A second node sending joint feedback on the arm's IDs: a misconfigured second arm or
        tool on the bus (0x2A5-0x2A7 by default, or any of them in ``ids``).

        Every cycle, right after the arm's own feedback, it sends the frames ``ids`` carrying
        the position the arm measured at this call plus ``offset`` [rad] plus ``rate`` [rad/s]
        times the (simulated) time since: by default a second arm that starts where this one is
        and drifts away at 1 rad/s on every joint. Scalars apply to all six joints; positions are
        clamped into the firmware's joint limits (where that joint then rests, as an arm on its
        stop). The arm itself is not affected: it neither sees nor answers these frames. Lasts
        ``duration`` seconds of simulated time, or until :meth:`stop_second_sender`; a new call
        replaces the previous sender. Sent while the bus is up (not during :meth:`bus_off`),
        whatever :meth:`drop_feedback` drops.
        """
        off = np.broadcast_to(np.asarray(offset, dtype=float), (6,)).copy()
        vel = np.broadcast_to(np.asarray(rate, dtype=float), (6,)).copy()
        if not (np.all(np.isfinite(off)) and np.all(np.isfinite(vel))):
            raise ValueError(f"offset and rate must be finite (a number or six), got {offset!r}, {rate!r}")
        chosen = tuple(int(i) for i in ids)
        if not chosen or not set(chosen) <= set(P.JOINT_FB_IDS):
            raise ValueError(f"ids must be some of 0x2A5-0x2A7, got {[hex(i) for i in chosen]}")
        if duration is not None and not duration > 0:
            raise ValueError(f"duration must be > 0 s or None, got {duration!r}")
        with self._lock:
            t0 = self._now()
            self._second_sender = (self._q + off, vel, t0, math.inf if duration is None else t0 + float(duration),
                                   chosen)

    def stop_second_sender(self) -> None:
        """End an :meth:`inject_second_sender` fault: from the next cycle only the arm sends."""
        with self._lock:
            self._second_sender = None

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
