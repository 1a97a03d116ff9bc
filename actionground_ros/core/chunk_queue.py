"""The chunk queue of the execution supervisor: its :class:`~actionground_ros.core.chunks.ChunkTimeline`,
with every step booked in the action counters.

The timeline places, merges and hands out the steps (latency skip, seam, due step); the queue
counts what it reports: steps skipped late, superseded at a seam or by a newer action, dropped
for a reason (rejected), and the steps still queued, so that every action received stays
accounted for (:meth:`~actionground_ros.core.supervisor_types.ActionCounters.balanced`).
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from .chunks import ChunkTimeline, SeamRule
from .supervisor_types import ActionCounters


class ChunkQueue:
    """The chunk steps of one robot's policy not yet due.

    Args:
        counters: Where the steps are booked (the owner's).
        align: ``ChunkTimeline``'s: rewrites a newer step in the form nearest the older one's before
            a seam blends them (the action interface's ``ActionReader.align``).
    """

    def __init__(self, counters: ActionCounters, align=None):
        self.counters = counters
        self.timeline = ChunkTimeline(align=align)  # the chunk steps not yet due, and the last one's time
        #: ``chunk_seam: carry``: seams whose disagreement was carried in (and faded out), and the
        #: chunk steps a correction was added to.
        self.seams_carried = 0
        self.carried_steps = 0

    def merge(self, times: np.ndarray, actions: np.ndarray, now: float, policy_period: float, seam: SeamRule,
              stamped: bool) -> None:
        """Place a chunk on the timeline (:meth:`ChunkTimeline.merge`) and count what it did."""
        c = self.counters
        merge = self.timeline.merge(times, actions, now, policy_period, seam, stamped=stamped)
        c.skipped_late += merge.skipped
        c.superseded += merge.superseded  # replaced, or merged into the newer step at their time
        if merge.carried:
            self.seams_carried += 1
            self.carried_steps += merge.carried
        c.queued = len(self.timeline)

    def drop(self, reason: Optional[str] = None) -> None:
        """What is left, dropped: counted superseded (None: a newer action, a restart), or
        rejected for ``reason``."""
        dropped = self.timeline.clear()
        if dropped:
            if reason is None:
                self.counters.superseded += dropped
            else:
                self.counters.rejected[reason] += dropped
            self.counters.queued = 0

    def pop_due(self, now: float) -> Optional[np.ndarray]:
        """The action of the chunk step due now, if any; the due ones before it (this process was
        late: a stall) are past, skipped rather than caught up."""
        if not self.timeline:
            return None  # (every tick: nothing queued is the usual case)
        due = self.timeline.pop_due(now)
        c = self.counters
        c.skipped_late += due.skipped
        c.queued = len(self.timeline)
        return None if due.step is None else due.step.action
