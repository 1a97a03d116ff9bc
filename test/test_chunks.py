"""The chunk timeline on its own (core.chunks): latency skip, seams, due steps, clock shift.

The same rules run inside ExecutionSupervisor (test_supervisor's chunk tests drive them through
it); here each rule is checked on plain times and actions.
"""

import numpy as np
import pytest

from actionground_ros.core.chunks import CHUNK_SEAMS, ChunkStep, ChunkTimeline, SeamRule, step_times

P = 0.05  # policy period [s]


def actions(h: int, value: float) -> np.ndarray:
    a = np.zeros((h, 7))
    a[:, 0] = value
    a[:, 1] = np.arange(h)  # which step of its chunk
    return a


def test_a_late_chunk_starts_at_the_step_due_now():
    tl = ChunkTimeline()
    times = step_times(P * np.arange(8), now=10.13, stamp=10.0)  # 130 ms of inference
    m = tl.merge(times, actions(8, 1.0), now=10.13, policy_period=P)
    assert m.skipped == 2 and m.superseded == 0 and len(tl) == 6
    due = tl.pop_due(10.13)
    assert due.skipped == 0 and due.step.time == pytest.approx(10.10) and due.step.action[1] == 2
    assert tl.step_time == due.step.time and tl.taken == 10.13
    assert tl.pop_due(10.13).step is None  # the next one is not due yet


def test_an_unstamped_chunk_starts_when_it_arrives():
    tl = ChunkTimeline()
    times = step_times(P * np.arange(4), now=3.0)
    np.testing.assert_allclose(times, 3.0 + P * np.arange(4))
    assert tl.merge(times, actions(4, 1.0), now=3.0, policy_period=P, stamped=False).skipped == 0


def test_a_stamped_chunk_never_reruns_a_served_slot():
    tl = ChunkTimeline()
    tl.merge(step_times(P * np.arange(4), 0.0, 0.0), actions(4, 1.0), 0.0, P)
    assert tl.pop_due(0.0).step.time == 0.0
    assert tl.pop_due(0.05).step.time == pytest.approx(0.05)
    # A chunk from an older observation (stamp 0.02) whose first two steps fall in served slots.
    m = tl.merge(step_times(P * np.arange(4), 0.05, 0.02), actions(4, 2.0), 0.05, P)
    assert m.skipped == 2 and tl.next_time == pytest.approx(0.12)
    # Unstamped, the same chunk starts at its first step (nothing to compare with).
    tl2 = ChunkTimeline()
    tl2.step_time = 0.05
    assert tl2.merge([0.05, 0.10], actions(2, 2.0), 0.05, P, stamped=False).skipped == 0


@pytest.mark.parametrize("seam", CHUNK_SEAMS)
def test_a_newer_chunk_takes_over_from_its_first_remaining_step(seam):
    tl = ChunkTimeline()
    tl.merge(step_times(P * np.arange(8), 0.0, 0.0), actions(8, 0.2), 0.0, P)
    tl.pop_due(0.0)
    tl.pop_due(0.05)
    m = tl.merge(step_times(P * np.arange(8), 0.1, 0.1), actions(8, 0.6), 0.1, P, SeamRule(seam, 3, 0.0))
    assert m.superseded == 6 and m.skipped == 0 and len(tl) == 8
    x = [s.action[0] for s in tl]
    expected = {"replace": [0.6] * 8,
                "ensemble": [0.4] * 6 + [0.6] * 2,  # the mean of both where they overlap
                "crossfade": [0.3, 0.4, 0.5] + [0.6] * 5}[seam]
    np.testing.assert_allclose(x, expected, atol=1e-12)
    counts = [s.count for s in tl]
    assert counts == ([2] * 6 + [1] * 2 if seam == "ensemble" else [1] * 8)


def test_ensemble_weights_the_kth_prediction_exp_minus_m_k():
    tl = ChunkTimeline()
    rule = SeamRule("ensemble", ensemble_decay=0.5)
    for k, v in enumerate((1.0, 2.0, 3.0)):
        tl.merge([1.0], np.array([[v] + [0.0] * 6]), 0.0, P, rule)
    w = np.exp(-0.5 * np.arange(3))
    step = tl[0]
    assert step.count == 3 and step.weight == pytest.approx(w.sum())
    assert step.action[0] == pytest.approx(float(np.dot(w, [1.0, 2.0, 3.0]) / w.sum()))


def test_older_steps_due_before_the_newer_chunk_are_kept():
    tl = ChunkTimeline()
    tl.merge([1.0, 1.05, 1.10, 1.15], actions(4, 0.2), 0.9, P)
    m = tl.merge([1.10, 1.15, 1.20], actions(3, 0.6), 0.95, P)
    assert m.superseded == 2 and [round(s.time, 3) for s in tl] == [1.0, 1.05, 1.10, 1.15, 1.20]
    assert [s.action[0] for s in tl] == [0.2, 0.2, 0.6, 0.6, 0.6]


def test_a_late_caller_skips_the_due_steps_but_the_newest():
    tl = ChunkTimeline()
    tl.merge(step_times(P * np.arange(8), 0.0, 0.0), actions(8, 1.0), 0.0, P)
    tl.pop_due(0.0)
    due = tl.pop_due(0.16)  # a stall: steps at 0.05 and 0.10 passed, 0.15 is due
    assert due.skipped == 2 and due.step.time == pytest.approx(0.15) and len(tl) == 4


def test_clear_and_shift():
    tl = ChunkTimeline()
    tl.merge([1.0, 1.05], actions(2, 1.0), 0.5, P)
    tl.shift(2.0)
    assert [s.time for s in tl] == [3.0, 3.05] and isinstance(tl[0], ChunkStep)
    assert tl.clear() == 2 and not tl and tl.next_time is None and tl.clear() == 0
