"""What the execution supervisor counts (:class:`ActionCounters`), what one of its ticks or
inputs returns (:class:`TickOutput`), and what its input gates share (:class:`InputGate`)."""

from __future__ import annotations

import collections
import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING, Optional

import numpy as np

if TYPE_CHECKING:
    from .watchdog import WatchdogConfig


class ActionCounters:
    """Every action received is executed, rejected (with a reason), superseded or skipped late.

    Reasons: ``rejected`` is keyed by :data:`~actionground_ros.core.types.REJECTION_REASONS`,
    ``state_rejected`` by :func:`~actionground_ros.core.types.state_rejection_keys`.

    ``received == executed + superseded + skipped_late + sum(rejected) + pending + queued``
    where ``pending`` is an accepted target not yet streamed, ``queued`` are chunk steps
    not yet due and ``skipped_late`` chunk steps whose time had passed (the next was due).
    """

    def __init__(self):
        self.received = 0
        self.executed = 0
        self.superseded = 0
        self.skipped_late = 0
        self.rejected: collections.Counter[str] = collections.Counter()
        self.pending = 0
        self.queued = 0
        self.state_rejected: collections.Counter[str] = collections.Counter()
        self.action_timeouts = 0

    def balanced(self) -> bool:
        return self.received == (self.executed + self.superseded + self.skipped_late
                                 + sum(self.rejected.values()) + self.pending + self.queued)

    def as_dict(self) -> dict[str, int]:
        out = {"actions_received": self.received, "actions_executed": self.executed,
               "actions_superseded": self.superseded, "actions_skipped_late": self.skipped_late,
               "actions_rejected": sum(self.rejected.values()),
               "actions_pending": self.pending + self.queued, "action_timeouts": self.action_timeouts}
        out.update({f"rejected.{k}": v for k, v in sorted(self.rejected.items())})
        out.update({f"joint_states_rejected.{k}": v for k, v in sorted(self.state_rejected.items())})
        return out


@dataclass
class TickOutput:
    """What one control tick or input produced.

    Attributes:
        command: Arm joint command [rad], shape (n_arm,), to publish now; None: publish nothing.
        gripper: Gripper coordinate target [m] to publish with it, or None (the robot's default).
        steps: A :class:`~actionground_ros.core.types.RefinedStep` (result, raw action) per
            refinement run (publish refined/debug).
        first: ``command`` starts a new stream (at the measured position, from rest).
        stamp: The time [s, the supervisor's clock] ``command`` is the position for: a point of
            the stream's own grid (multiples of the control period from the stream's start, re-
            anchored at a clock step), within half a period of the tick's ``now``. Receivers judge
            the stream at these stamps (:class:`MotionLimitChecker`); None with no command.
    """

    command: Optional[np.ndarray] = None
    gripper: Optional[float] = None
    first: bool = False
    stamp: Optional[float] = None
    steps: list = dataclasses.field(default_factory=list)


class InputGate:
    """A gate the supervisor takes one kind of input through: it judges by the supervisor's
    figures and counts into its counters (the supervisor sets both anew on a change: see
    ``ExecutionSupervisor.watchdog`` and ``.counters``).

    Args:
        watchdog: The figures.
        counters: Where inputs are counted (taken, rejected by reason).
    """

    def __init__(self, watchdog: WatchdogConfig, counters: ActionCounters):
        self.watchdog = watchdog
        self.counters = counters
