"""The chunk timeline: policy steps placed at their times, merged at seams, taken when due.

A policy message of H steps (a chunk) is placed on one timeline [s, the supervisor's clock]:
step i is due at the chunk's stamp (the time of the observation it was computed from; an
unstamped chunk: its arrival) plus its offset ``time_from_start``. Three rules make a late,
overlapping stream of chunks one forward-moving sequence of steps:

1. **Latency skip.** A chunk that arrives late (inference took time) starts at the step due
   now: the steps before it are past (``skipped``). A stamped chunk also never re-runs a slot
   already served: a step within half a policy period of the last one executed, or before it,
   is skipped too (the timeline only moves forward).
2. **Seam.** A newer chunk takes over the older one's steps from its own first remaining step
   on (half a period of tolerance: a step of each at about the same time is the same slot).
   The older steps due before that are kept; the overlapping ones are ``superseded``, replaced
   by the newer step at their time or blended with it per :class:`SeamRule`. ``carry``
   measures the chunks' disagreement where it shows, at the seam (the older chunk's step
   there against the newer one's: a per-chunk offset that second differences miss), and
   carries the difference in: the newer chunk's steps start where the older one would have
   gone on and reach it along a smooth, displacement-free blend whose length follows the
   disagreement (:func:`carry_weights`).
3. **Due.** At a time ``now`` the last step whose time has come is the one to execute; the
   due ones before it (this process was late: a stall) are skipped, not caught up.

No ROS, no robot: times, actions and counts. :class:`~actionground_ros.core.ExecutionSupervisor`
owns one timeline (it counts what the timeline reports and refines the due step); the
evaluation's lockstep harness runs the same supervisor, so both execute chunks by these rules.
"""

from __future__ import annotations

import collections
import math
from typing import Callable, Iterator, NamedTuple, Optional, Sequence

import numpy as np

#: Values of ``chunk_seam``: how a newer chunk takes over the overlapping steps of the older one.
CHUNK_SEAMS = ("replace", "ensemble", "crossfade", "carry")

#: Action components ``carry`` carries: every one but the gripper, the last of every interface's
#: action (a delta pose's six, an absolute pose's with its quaternion's four, a joint policy's
#: joints: the Panda's seventh was left out when this was the first six); the gripper's is a
#: decision (open / close), not an error to fade: it is the newer chunk's at once, as ``replace``.
CARRY_AXES = slice(0, -1)

#: Two step times this close [s] are the same instant (the timeline's float round-off).
TIME_EPS = 1e-9


class ChunkStep(NamedTuple):
    """One policy step on the timeline.

    Attributes:
        time: When the step is due [s] (its chunk's stamp plus its offset).
        action: The raw action to refine then, shape (7,), policy units (a blend of several
            chunks' predictions of this step at an ``ensemble`` or ``crossfade`` seam).
        weight: ``ensemble``: the sum of the weights of the predictions averaged into
            ``action`` [-] (1 otherwise).
        count: Predictions of this step merged into ``action`` (ACT's k; 1: one chunk's).
    """

    time: float
    action: np.ndarray
    weight: float = 1.0
    count: int = 1


class SeamRule(NamedTuple):
    """How a newer chunk takes over the overlapping steps of an older one.

    Attributes:
        kind: ``replace`` (the newer step alone), ``ensemble`` (ACT's temporal ensembling:
            the k-th prediction of a step weighs exp(-ensemble_decay k)), ``crossfade`` or
            ``carry`` (:func:`carry_weights`).
        steps: ``crossfade``: the first this many overlapping steps fade linearly from the
            older chunk to the newer one.
        ensemble_decay: ``ensemble``: ACT's m [-] (0: plain mean).
        carry_curvature: ``carry``: the largest second difference [action units / step^2]
            the carried correction may add to the steps (it sets the blend's length).
        carry_steps: ``carry``: the longest blend [policy steps].
    """

    kind: str = "replace"
    steps: int = 3
    ensemble_decay: float = 0.01
    carry_curvature: float = 0.02
    carry_steps: int = 16


class Merge(NamedTuple):
    """What placing one chunk did.

    Attributes:
        skipped: Steps of the new chunk whose time had passed (or whose slot was served).
        superseded: Steps of the older chunk the new one took over (replaced or blended).
        carried: ``carry``: steps of the new chunk a seam correction was added to (0: none,
            no overlap or no disagreement).
        disagreement: The largest disagreement |new - old| [action units] of the arm components
            at the seam's first step (0: no overlap).
    """

    skipped: int
    superseded: int
    carried: int = 0
    disagreement: float = 0.0


class Due(NamedTuple):
    """What :meth:`ChunkTimeline.pop_due` took off the timeline.

    Attributes:
        step: The step to execute now, or None (nothing due).
        skipped: Due steps before it that were passed over (a late caller).
    """

    step: Optional[ChunkStep]
    skipped: int


_NOTHING_DUE = Due(None, 0)


def step_times(offsets: Sequence[float], now: float, stamp: Optional[float] = None) -> np.ndarray:
    """Where a chunk's steps go on the timeline [s], shape (H,): ``stamp + offsets`` (the
    observation's time; ROS's meaning of ``time_from_start``), or ``now + offsets`` for an
    unstamped chunk (it starts when it arrives)."""
    return (now if stamp is None else float(stamp)) + np.asarray(offsets, dtype=float)


class ChunkTimeline:
    """The queue of policy steps not yet due, and the time of the last one executed.

    Not thread-safe (the supervisor's caller serialises). Counts are returned, not kept: the
    owner books them (:class:`~actionground_ros.core.supervisor.ActionCounters`).

    Attributes:
        step_time: Timeline time [s] of the last step taken for execution (None: none yet
            since the last :meth:`forget`).
        taken: Receive time [s] of the last chunk placed (None: none).
        start: Time [s] the last chunk placed took the timeline over from (its first step
            not skipped; None: none, or all its steps were skipped).
    """

    def __init__(self, align: Optional[Callable[[np.ndarray, np.ndarray], np.ndarray]] = None):
        #: ``align(action, reference)``: ``action`` written in the form nearest ``reference``
        #: (:meth:`~actionground_ros.core.interfaces.ActionReader.align`: a rotation's turns and
        #: sign), applied to a newer chunk's steps before they meet the older ones at a seam; None:
        #: the actions are plain numbers (the delta interfaces, joint targets).
        self.align = align
        self._steps: collections.deque[ChunkStep] = collections.deque()
        self.step_time: Optional[float] = None
        self.taken: Optional[float] = None
        self.start: Optional[float] = None

    def __len__(self) -> int:
        return len(self._steps)

    def __bool__(self) -> bool:
        return bool(self._steps)

    def __iter__(self) -> Iterator[ChunkStep]:
        return iter(self._steps)

    def __getitem__(self, i: int) -> ChunkStep:
        return self._steps[i]

    @property
    def next_time(self) -> Optional[float]:
        """When the next queued step is due [s] (None: nothing queued)."""
        return self._steps[0].time if self._steps else None

    def merge(self, times: Sequence[float], actions: np.ndarray, now: float, policy_period: float,
              seam: SeamRule = SeamRule(), stamped: bool = True) -> Merge:
        """Place a chunk: its late steps skipped, what is left of the older chunk replaced from
        the new one's first remaining step on (blended per ``seam``), the older steps due before
        that kept.

        Args:
            times: Step times [s], shape (H,), increasing (:func:`step_times`).
            actions: Raw actions, shape (H, 7), policy units.
            now: The time it is placed at [s].
            policy_period: Policy period [s]; two steps within half of it share a slot.
            seam: How the overlap with the older chunk is taken over.
            stamped: The chunk carries its observation's stamp: a step at (or before) one
                already executed is skipped (an unstamped chunk starts now, whatever ran).
        Returns:
            The counts (:class:`Merge`).
        """
        times = [float(t) for t in times]
        self.taken = now
        half = 0.5 * policy_period
        start = 0
        # The step due now is the last one whose time has come; the ones before it are past.
        while start + 1 < len(times) and times[start + 1] <= now + TIME_EPS:
            start += 1
        if stamped and self.step_time is not None:
            # A step at (or before) one already executed: that slot was served; executing it
            # now would run the timeline backwards.
            while start < len(times) and times[start] <= self.step_time + half:
                start += 1
        new = list(zip(times[start:], actions[start:]))
        previous_start = self.start
        self.start = new[0][0] if new else None
        if not new:
            return Merge(start, 0)
        take_over = new[0][0] - half
        kept = [e for e in self._steps if e.time < take_over]  # due before the newer chunk starts
        rest = [e for e in self._steps if e.time >= take_over]
        entries, i, first_old = [], 0, None
        # (replace blends nothing: the newer chunk's steps are taken as they are)
        align, previous = (self.align if seam.kind != "replace" else None), None
        for j, (t, a) in enumerate(new):
            while i < len(rest) and rest[i].time < t - half:
                i += 1
            old = rest[i] if i < len(rest) and abs(rest[i].time - t) <= half else None
            a = np.asarray(a, dtype=float)
            if align is not None:
                # Each step in the form of the older chunk's step it meets (past the overlap,
                # of its own chunk's step before it: the chunk stays continuous), so that a
                # blend, and carry's disagreement, are of the values, not of their forms.
                reference = old.action if old is not None else previous
                if reference is not None:
                    a = align(a, reference)
                previous = a
            if j == 0:
                first_old, first_new = old, a
            entries.append(_take_over(old, t, a, j, seam))
        carried, disagreement = 0, 0.0
        if first_old is not None:
            c = first_old.action[CARRY_AXES] - first_new[CARRY_AXES]  # old - new: the jump
            disagreement = float(np.max(np.abs(c)))
            if seam.kind == "carry" and disagreement > 0.0:
                # Done by the chunk's last step and by the next seam (as far as the last one
                # came: replanning is periodic), so the whole correction runs.
                longest = min(seam.carry_steps, len(entries))
                if previous_start is not None:
                    longest = min(longest, max(1, int(round((self.start - previous_start) / policy_period))))
                w = carry_weights(disagreement, seam.carry_curvature, longest)
                for j, wj in enumerate(w):
                    a = entries[j].action.copy()
                    a[CARRY_AXES] += wj * c
                    entries[j] = entries[j]._replace(action=a)
                carried = len(w)
        self._steps = collections.deque(kept + entries)
        return Merge(start, len(rest), carried, disagreement)

    def pop_due(self, now: float) -> Due:
        """Take the step due at ``now`` off the timeline (and the due ones before it, skipped);
        :attr:`step_time` moves to it."""
        steps, skipped = self._steps, 0
        while steps and steps[0].time <= now + TIME_EPS:
            entry = steps.popleft()
            if steps and steps[0].time <= now + TIME_EPS:
                skipped += 1
                continue
            self.step_time = entry.time
            return Due(entry, skipped)
        return Due(None, skipped) if skipped else _NOTHING_DUE

    def clear(self) -> int:
        """Drop every queued step; how many there were."""
        n = len(self._steps)
        self._steps.clear()
        return n

    def shift(self, delta: float) -> None:
        """The clock stepped by ``delta`` [s]: the queued steps move with it (they were placed on
        the old clock)."""
        self._steps = collections.deque(e._replace(time=e.time + delta) for e in self._steps)


#: The shortest ``carry`` blend [steps]: with fewer no blend starts on the older chunk's step and
#: slope, ends on the newer one's and adds no displacement (a shorter overlap is replaced).
CARRY_MIN_STEPS = 3


def carry_weights(disagreement: float, curvature: float, max_steps: int) -> np.ndarray:
    """The share of the seam's correction (the older chunk's step minus the newer one's, at the
    seam) that ``carry`` adds to each of the newer chunk's first L steps, shape (L,); empty when
    ``max_steps`` < :data:`CARRY_MIN_STEPS`.

    ``w_j = phi(x_j) - k psi(x_j)``, ``x_j = j / L``, with ``phi(x) = (1 - x)^2 (1 + 2 x - 15 x^2)``
    and ``psi(x) = x^2 (1 - x)^2``, k such that ``sum w = 0``. Delta actions are velocities: a jump
    in them is an acceleration step at the tool point. The blend starts on the older chunk's step
    with its slope (w_0 = 1, phi'(0) = psi(0) = psi'(0) = 0: no jump, no corner at the seam), ends
    on the newer chunk's with its slope (phi and psi vanish at 1 with their slopes), and adds no
    net displacement: the arm is where the newer chunk puts it when the blend ends. The seam
    disagreement of a closed-loop policy is mostly its feedback (the newer chunk, from a newer
    observation, catches up what the older one's open-loop plan missed); a blend that only faded
    the older chunk out (a raised cosine) dropped part of that catch-up at every seam, a steady
    loss of loop gain: on the Piper, clean, H = 16 replanned every 8 at 300 ms, 1 of 10 episodes
    succeeded against replace's 10 (the hand crept, its actions a fraction of replace's). This
    blend overshoots instead (below the newer chunk's steps after about a third of it) and pays
    the displacement back; it still loses success on that stand-in (3 of 10 there; measured in
    docs/simulation.md, "Seams"): it is not the default.

    The jerk the blend adds is about the second difference of ``w |c|``, ``36 |c| / L^2`` at the
    seam (phi''(0) = -36); so the length follows the disagreement: the shortest L within
    ``curvature``, ``L = ceil(sqrt(36 |c| / curvature))``, at most ``max_steps`` (a larger
    disagreement then takes the longest blend), at least :data:`CARRY_MIN_STEPS`.

    Args:
        disagreement: |c| [action units], the largest component (> 0).
        curvature: The second difference the blend may add [action units / step^2] (> 0).
        max_steps: The longest blend [steps].
    """
    if max_steps < CARRY_MIN_STEPS:
        return np.zeros(0)
    n = math.ceil(math.sqrt(36.0 * disagreement / curvature))
    n = max(CARRY_MIN_STEPS, min(int(max_steps), n))
    x = np.arange(n) / n
    phi = (1.0 - x) ** 2 * (1.0 + 2.0 * x - 15.0 * x ** 2)
    psi = x ** 2 * (1.0 - x) ** 2
    return phi - (phi.sum() / psi.sum()) * psi


def _take_over(old: Optional[ChunkStep], t: float, a: np.ndarray, j: int, seam: SeamRule) -> ChunkStep:
    """The newer chunk's ``j``-th remaining step at ``t`` over the older chunk's step there
    (``old``, None: no overlap)."""
    if old is not None and seam.kind == "ensemble":
        # ACT temporal ensembling: the k-th prediction of this step weighs exp(-m k).
        w = math.exp(-seam.ensemble_decay * old.count)
        return ChunkStep(t, (old.weight * old.action + w * a) / (old.weight + w), old.weight + w, old.count + 1)
    if old is not None and seam.kind == "crossfade" and j < seam.steps:
        alpha = (j + 1) / (seam.steps + 1)
        return ChunkStep(t, (1.0 - alpha) * old.action + alpha * a)
    return ChunkStep(t, a)
