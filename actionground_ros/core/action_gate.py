"""The action gate of the execution supervisor: which policy messages are taken.

A message (one action or a chunk) is taken whole or rejected whole, counted ``rejected`` by
reason (:data:`~actionground_ros.core.types.REJECTION_REASONS`): malformed (type, size, not
finite, bad step times), a stamped one out of order or repeated, from the future
(``max_future_stamp``), in another frame, or stale (even its last step more than
``action_timeout`` old); any while the supervisor is not accepting (inactive, deactivating), or
spanning more than ``max_chunk_horizon``. A message taken is counted ``received``; where its
steps go is the supervisor's (the chunk timeline).
"""

from __future__ import annotations

import math
from typing import NamedTuple, Optional

import numpy as np

from .chunks import step_times
from .supervisor_types import ActionCounters, InputGate
from .watchdog import WatchdogConfig


class TakenActions(NamedTuple):
    """A policy message taken: its actions (H, size), the times [s] its steps are due (H,)
    (stamp, or receive time, plus their offsets) and whether it was stamped."""

    actions: np.ndarray
    times: np.ndarray
    stamped: bool


def _valid_offsets(offsets, n: int) -> bool:
    """A caller's step times [s]: n finite numbers, >= 0, strictly increasing."""
    try:
        o = np.asarray(offsets, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        return False
    return len(o) == n and bool(np.all(np.isfinite(o))) and o[0] >= 0.0 and bool(np.all(np.diff(o) > 0.0))


class ActionGate(InputGate):
    """The policy messages of one robot, as the supervisor takes them (:class:`InputGate`:
    counted in ``received`` and ``rejected``)."""

    def __init__(self, watchdog: WatchdogConfig, counters: ActionCounters):
        super().__init__(watchdog, counters)
        self.last_stamp: Optional[float] = None  # of the last stamped message taken [s]

    def reject_input(self, reason: str, n: int = 1) -> None:
        """``n`` actions that could not be read (a malformed message)."""
        self.counters.received += n
        self.counters.rejected[reason] += n

    def take(self, actions: np.ndarray, now: float, offsets: Optional[np.ndarray], stamp: Optional[float],
             frame_ok: bool, *, size: int, policy_period: float, accepting: bool) -> Optional[TakenActions]:
        """A policy message, received at ``now`` [s]: taken (counted ``received``), or None
        (rejected, counted). ``size``: the action's; ``policy_period`` [s]: an unstamped
        chunk's step; ``accepting``: the supervisor takes actions now (active, not
        deactivating). The rest as :meth:`ExecutionSupervisor.take_actions`."""
        wd = self.watchdog
        # What msg_adapters guarantees for the nodes, checked again for a library caller: a
        # malformed call is a counted rejection, never an exception half-way (after counting)
        # nor steps with NaN times that are never due and leave the counters unbalanced.
        try:
            actions = np.asarray(actions, dtype=float)
        except (TypeError, ValueError):
            self.reject_input("wrong_type")
            return None
        n = len(actions) if actions.ndim == 2 else 1
        if actions.ndim != 2 or n < 1 or actions.shape[1] != size:
            self.reject_input("wrong_size", max(n, 1))
            return None
        if not np.all(np.isfinite(actions)):
            self.reject_input("non_finite", n)
            return None
        if offsets is None:
            offsets = policy_period * np.arange(n)  # valid by construction (the usual, unstamped path)
        elif not _valid_offsets(offsets, n):
            self.reject_input("bad_timing", n)
            return None
        else:
            offsets = np.asarray(offsets, dtype=float).reshape(-1)
        if stamp is not None:
            try:
                stamp = float(stamp)
            except (TypeError, ValueError):
                stamp = math.nan
            if not (math.isfinite(stamp) and stamp >= 0.0):
                self.reject_input("bad_timing", n)
                return None
        times = step_times(offsets, now, stamp)
        reason = None
        if stamp is not None:
            if not frame_ok:
                reason = "wrong_frame"
            elif self.last_stamp is not None and stamp == self.last_stamp:
                reason = "duplicate"
            elif self.last_stamp is not None and stamp < self.last_stamp:
                reason = "out_of_order"
            elif stamp - now > wd.max_future_stamp:
                reason = "future_stamp"
            elif now - float(times[-1]) > wd.action_timeout:
                # Even its last step is past: nothing of it is still worth executing.
                reason = "stale"
        if reason is None and not accepting:
            reason = "inactive"  # the whole message: no step of it may wait for a later activation
        if reason is None and offsets[-1] > wd.max_chunk_horizon + 1e-9:
            # One message must not commit the arm to minutes of motion nobody watches.
            reason = "chunk_too_long"
        if reason is not None:
            self.reject_input(reason, n)
            return None
        if stamp is not None:
            self.last_stamp = stamp
        self.counters.received += n
        return TakenActions(actions, times, stamp is not None)
