"""The simulator's state as one consistent snapshot (:class:`SimState`)."""

from __future__ import annotations

import types
from dataclasses import dataclass
from typing import Mapping, Tuple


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
        second_sender: an injected second sender is sending joint feedback (inject_second_sender).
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
    second_sender: bool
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
