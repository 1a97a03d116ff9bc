"""The chunk timeline on its own (core.chunks): latency skip, seams, due steps, clock shift.

The same rules run inside ExecutionSupervisor (test_supervisor's chunk tests drive them through
it); here each rule is checked on plain times and actions.
"""

import numpy as np
import pytest

from actionground_ros.core.chunks import (CARRY_MIN_STEPS, CHUNK_SEAMS, ChunkStep, ChunkTimeline, SeamRule,
                                          carry_weights, step_times)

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
                "crossfade": [0.3, 0.4, 0.5] + [0.6] * 5,
                # the chunks came 2 steps apart: too short for a blend before the next seam
                "carry": [0.6] * 8}[seam]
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


def flat(h: int, value: float) -> np.ndarray:
    a = np.zeros((h, 7))
    a[:, 0] = value
    return a


def seam_at_step_8(second: np.ndarray, rule: SeamRule = SeamRule("carry")):
    """A 16-step chunk of 0.2 at t = 0, 8 of its steps executed, then ``second`` (16 steps) from
    the observation at step 8: (the timeline, the merge, the actions executed in order)."""
    tl = ChunkTimeline()
    first = flat(16, 0.2)
    first[:, 6] = -1.0
    tl.merge(step_times(P * np.arange(16), 0.0, 0.0), first, 0.0, P, rule)
    done = [tl.pop_due(P * k).step.action for k in range(8)]
    m = tl.merge(step_times(P * np.arange(16), 0.4, 0.4), second, 0.4, P, rule)
    done += [tl.pop_due(P * k).step.action for k in range(8, 24)]
    return tl, m, np.array(done)


def test_carry_spreads_the_seam_offset_instead_of_jumping():
    second = flat(16, 0.6)
    second[:, 6] = 1.0  # the newer chunk closes the gripper
    _, m, done = seam_at_step_8(second)
    x = done[:, 0]
    assert m.disagreement == pytest.approx(0.4) and m.superseded == 8
    # The blend may not outlast the next seam (the chunks come 8 steps apart).
    assert m.carried == 8
    # The first step after the seam is the older chunk's: no jump; the offset is spread.
    assert x[8] == pytest.approx(0.2)
    # (a blend that pays the displacement back rises faster than a linear fade: about half the
    # offset per step at most, over 8 steps)
    assert np.abs(np.diff(x)).max() < 0.4 * 0.6, np.round(x, 3)
    assert np.abs(np.diff(x, 2)).max() < 0.4 / 3, np.round(x, 3)  # a jump's second difference: 0.4
    # ... with no net displacement: the arm ends where the newer chunk puts it.
    assert x[8:16].sum() == pytest.approx(0.6 * 8, abs=1e-12)
    np.testing.assert_array_equal(x[16:], 0.6)  # then the newer chunk alone
    # The gripper is a decision, not an error to blend: the newer chunk's at once.
    np.testing.assert_array_equal(done[8:, 6], 1.0)
    # Replaced, the same seam jumps by the whole offset.
    _, m2, jumped = seam_at_step_8(second, SeamRule("replace"))
    assert m2.carried == 0 and m2.disagreement == pytest.approx(0.4)
    assert jumped[8, 0] - jumped[7, 0] == pytest.approx(0.4)


def test_carry_with_no_disagreement_is_replace_bit_for_bit():
    # The newer chunk agrees with the older one over the overlap (arbitrary values beyond).
    rng = np.random.default_rng(3)
    first = rng.uniform(-1, 1, (16, 7))
    second = rng.uniform(-1, 1, (16, 7))
    second[:8, :6] = first[8:, :6]  # same arm steps at the same times; the gripper may differ
    runs = {}
    for kind in ("replace", "carry"):
        tl = ChunkTimeline()
        tl.merge(step_times(P * np.arange(16), 0.0, 0.0), first, 0.0, P, SeamRule(kind))
        out = [tl.pop_due(P * k).step.action for k in range(8)]
        m = tl.merge(step_times(P * np.arange(16), 0.4, 0.4), second, 0.4, P, SeamRule(kind))
        out += [tl.pop_due(P * k).step.action for k in range(8, 24)]
        runs[kind] = (m, np.array(out))
    assert runs["carry"][0] == runs["replace"][0] and runs["carry"][0].carried == 0
    assert runs["carry"][0].disagreement == 0.0
    assert runs["carry"][1].tobytes() == runs["replace"][1].tobytes()


def test_the_carry_length_follows_the_disagreement_within_its_bounds():
    lengths = [len(carry_weights(c, 0.02, 100)) for c in (1e-4, 0.01, 0.05, 0.2, 0.9)]
    assert lengths == sorted(lengths) and lengths[0] == CARRY_MIN_STEPS and lengths[-1] > 2 * lengths[1], lengths
    for c in (0.01, 0.05, 0.2, 0.9):
        w = carry_weights(c, 0.02, 100)
        assert w[0] == 1.0 and abs(w.sum()) < 1e-12  # no jump at the seam, no net displacement
        # The second difference it adds (from the older chunk's constant step into the newer
        # one's) is about the curvature bound, well below the jump's c.
        d2 = np.abs(np.diff(np.r_[1.0, 1.0, w, 0.0, 0.0], 2)).max() * c
        assert d2 <= 0.02 * 1.2 and (c < 0.2 or d2 < c / 5), (c, d2)
    assert len(carry_weights(0.9, 0.02, 6)) == 6  # the longest blend, whatever the disagreement
    assert carry_weights(0.9, 0.02, CARRY_MIN_STEPS - 1).size == 0  # too short: replaced


def test_a_newer_chunk_is_aligned_to_the_older_one_before_a_blend():
    """``ChunkTimeline(align=...)``: each step of the newer chunk is written as ``align`` makes
    it against the older chunk's step it meets (past the overlap, against its own chunk's step
    before it) before the seam blends them, and only then (replace takes it as it is). Here
    ``align`` shifts column 3 by whole turns, as a roll angle's."""
    def turns(a, ref):
        out = a.copy()
        out[3] += 2 * np.pi * np.round((ref[3] - a[3]) / (2 * np.pi))
        return out

    for kind in ("ensemble", "crossfade", "carry", "replace"):
        tl = ChunkTimeline(align=turns)
        first = flat(16, 0.0)
        first[:, 3] = np.pi - 0.01
        tl.merge(step_times(P * np.arange(16), 0.0, 0.0), first, 0.0, P, SeamRule(kind))
        done = [tl.pop_due(P * k).step.action for k in range(8)]
        second = flat(16, 0.0)
        second[:, 3] = -np.pi + 0.01  # the same roll, a turn over
        tl.merge(step_times(P * np.arange(16), 0.4, 0.4), second, 0.4, P, SeamRule(kind))
        done += [tl.pop_due(P * k).step.action for k in range(8, 24)]
        roll = np.array(done)[:, 3]
        if kind == "replace":
            np.testing.assert_array_equal(roll[8:], -np.pi + 0.01)
        else:  # a blend of pi - 0.01 and pi + 0.01 (carry's overshoot included), never near 0
            assert np.all(np.abs(roll - np.pi) <= 0.05), (kind, roll)


def test_carry_carries_every_value_but_the_gripper():
    """A joint policy of the Panda has 7 joints then the gripper: carry blends all 7 (the first
    six only, before: joint 7 jumped at the seam)."""
    tl = ChunkTimeline()
    first = np.zeros((16, 8))
    tl.merge(step_times(P * np.arange(16), 0.0, 0.0), first, 0.0, P, SeamRule("carry"))
    [tl.pop_due(P * k) for k in range(8)]
    second = np.full((16, 8), 0.1)
    m = tl.merge(step_times(P * np.arange(16), 0.4, 0.4), second, 0.4, P, SeamRule("carry"))
    step = tl.pop_due(P * 8).step.action
    assert m.carried > 0
    np.testing.assert_allclose(step[:7], 0.0, atol=1e-12)  # the older chunk's step: no jump on any joint
    assert step[7] == 0.1  # the gripper: the newer chunk's at once
