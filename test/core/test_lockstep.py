"""The lockstep harness (sim.lockstep): the node's execution path in the fast harness.

* with one step per observation and no latency it is the direct path, bit for bit (so the
  evaluation's single-step figures stand);
* a late chunk starts at the step due when it arrives (the steps that passed are skipped by the
  observation stamp), replanning is asynchronous (no idle time while the latency is below what
  remains of the chunk), replanning by steps remaining, idle time when the latency is longer;
* the chunked expert is the expert at H = 1 and carries one offset per chunk;
* the chunk metrics (seam jerk, idle time) on known inputs.

The node over DDS against this harness: test_lockstep_node.
"""

import numpy as np
import pytest

pytest.importorskip("mujoco")

from actionground_ros.core import metrics as M  # noqa: E402
from actionground_ros.core.params import build_from_params, load_params  # noqa: E402
from actionground_ros.paths import config_path  # noqa: E402
from actionground_ros.sim.harness import EpisodeSpec, Harness, make_policy  # noqa: E402
from actionground_ros.sim.lockstep import ChunkSchedule, Trace  # noqa: E402
from actionground_ros.sim.policies import ChunkedExpert, FailureModes, ScriptedExpert  # noqa: E402

P = 0.05  # policy period [s]


def harness(robot: str) -> Harness:
    r, base, rest = build_from_params(load_params(config_path(f"{robot}.yaml")))
    return Harness(r, base, node_params=rest)


@pytest.fixture(scope="module")
def piper():
    return harness("piper")


@pytest.mark.parametrize("robot,mode", [("piper", "actionground_el"), ("piper", "actionground_adaptive"),
                                        ("panda", "baseline")])
def test_single_steps_in_lockstep_are_the_direct_path_bit_for_bit(robot, mode):
    h = harness(robot)
    failures = FailureModes(noise=0.2, drift_rho=0.9, drift_sigma=0.1)
    direct = h.run(EpisodeSpec(mode, 3, 5, failures, 60))
    lock = h.run(EpisodeSpec(mode, 3, 5, failures, 60, ChunkSchedule()))
    assert lock.steps == direct.steps
    for name in ("raw_action", "refined_action", "tcp", "object_position", "phase", "changes"):
        assert np.array_equal(getattr(lock, name), getattr(direct, name)), name
    assert lock.metrics["stability"] == direct.metrics["stability"]
    assert lock.metrics["idle_time"] == 0.0 and lock.metrics["startup_time"] == 0.0 and not lock.idle.any()


def test_a_late_chunk_starts_at_the_step_due_and_replanning_leaves_no_idle_time(piper):
    trace = Trace()
    sched = ChunkSchedule(horizon=16, replan_every=8, latency=0.15)  # 3 policy steps of inference
    log = piper.run(EpisodeSpec("baseline", 0, 0, FailureModes(), 60, sched), trace=trace)
    m = log.metrics
    chunks = [p for kind, _, p in trace.events if kind == "actions"]
    assert len(chunks) >= 6
    # Each chunk stamped with its observation's time, taken 3 steps later: its first 3 steps
    # passed (their slots served by the older chunk), so 3 skipped per chunk and the arm never
    # waited but at the start. The first one arrives with nothing queued, while the clock still
    # reads one control period before its arrival (simulated time): its step 2 is due then and
    # runs for that period (2 skipped; step 3 from the tick at its time on), as the node on /clock
    # does.
    assert m["skipped_late"] == 3 * len(chunks) - 1
    assert m["startup_time"] == pytest.approx(0.15) and m["idle_time"] == 0.0
    assert m["seams"] == len(chunks) - 1 and m["action_timeouts"] == 0
    # The stamps are the observations' times, every 8 policy steps.
    np.testing.assert_allclose(np.diff([stamp for _, _, stamp in chunks]), 8 * P, atol=1e-9)
    # What ran in slot j is the newest arrived chunk's own step for that time: chunk c (observed
    # at slot 8c, arrived at 8c + 3) runs its steps 3 .. 10 in slots 8c + 3 .. 8c + 10.
    for j in range(3, 40):
        c = (j - 3) // 8
        np.testing.assert_array_equal(log.raw_action[j], chunks[c][0][j - 8 * c])


def test_replanning_by_steps_remaining(piper):
    policy = ChunkedExpert(make_policy(piper.robot, piper.config, FailureModes(), 0), 16)
    sched = ChunkSchedule(horizon=16, replan_every=0, replan_left=4, latency=0.1)
    trace = Trace()
    log = piper.run(EpisodeSpec("baseline", 0, 0, FailureModes(), 60, sched), policy=policy, trace=trace)
    stamps = [p[2] for kind, _, p in trace.events if kind == "actions"]
    # Observed when 4 steps remain queued (12 steps after the one before), the next chunk 2 steps
    # later, with 2 steps still to run: the arm never waits.
    np.testing.assert_allclose(np.diff(stamps), 12 * P, atol=1e-9)
    assert log.metrics["idle_time"] == 0.0 and policy.chunks >= len(stamps) >= 4


def test_a_latency_longer_than_what_remains_leaves_the_arm_idle(piper):
    sched = ChunkSchedule(horizon=4, replan_every=4, latency=0.15)
    log = piper.run(EpisodeSpec("baseline", 0, 0, FailureModes(), 40, sched))
    # Each chunk of 4 arrives 3 steps late: it runs its last step, then 3 slots with nothing due.
    chunks = 40 // 4
    assert log.metrics["idle_time"] == pytest.approx(3 * P * (chunks - 1), abs=1e-9)
    assert log.idle.sum() == 3 * chunks  # the start's wait included
    assert log.metrics["action_timeouts"] > 0  # nothing due for longer than action_timeout: halted


def test_jittered_latency_is_paired_by_seed_across_modes(piper):
    sched = ChunkSchedule(horizon=16, replan_every=8, latency=0.1, jitter=0.04)
    times = {}
    for mode in ("baseline", "temporal"):
        trace = Trace()
        piper.run(EpisodeSpec(mode, 2, 7, FailureModes(noise=0.2), 40, sched), trace=trace)
        times[mode] = [(t, p[2]) for kind, t, p in trace.events if kind == "actions"]
    assert times["baseline"] == times["temporal"]
    delays = [t - stamp for t, stamp in times["baseline"]]
    assert len(set(np.round(delays, 6))) > 1 and all(0.06 - 0.005 <= d <= 0.14 + 0.005 for d in delays)


def test_the_chunked_expert_at_h1_is_the_expert():
    f = FailureModes(noise=0.2, drift_rho=0.8, drift_sigma=0.2)
    a = ScriptedExpert(0.05, f, seed=3)
    b = ChunkedExpert(ScriptedExpert(0.05, f, seed=3), 1)
    rng = np.random.default_rng(0)
    obj, tgt = np.array([0.3, 0.1, 0.02]), np.array([0.3, -0.1, 0.0])
    for k in range(40):
        tcp = np.array([0.3, 0.0, 0.15]) + 0.02 * rng.standard_normal(3)
        np.testing.assert_array_equal(b.act_chunk(tcp, obj, tgt, 0 if k == 0 else 1)[0], a.act(tcp, obj, tgt))


def test_each_chunk_is_planned_with_its_own_offset():
    obj, tgt, tcp = np.array([0.3, 0.1, 0.02]), np.array([0.3, -0.1, 0.0]), np.array([0.3, 0.0, 0.3])
    sigma, seed = 0.2, 1
    off = ChunkedExpert(ScriptedExpert(0.05, FailureModes(chunk_offset=sigma), seed=seed), 8)
    z = np.random.default_rng([seed, 2])  # the chunk stream: four draws per chunk
    o = [sigma * z.standard_normal(4)[:2] for _ in range(2)]
    # The chunk is the clean expert's plan from where this chunk believes the hand is: its path
    # offset by position_scale * o (a consistent path; the next chunk's offset is another).
    seen = tcp.copy()
    seen[:2] += 0.05 * o[0]
    clean = ChunkedExpert(ScriptedExpert(0.05, FailureModes(), seed=seed), 8)
    first = off.act_chunk(tcp, obj, tgt, 0)
    np.testing.assert_allclose(first, clean.act_chunk(seen, obj, tgt, 0), atol=1e-12)
    assert not np.allclose(first, ChunkedExpert(ScriptedExpert(0.05, FailureModes(), seed=seed), 8)
                           .act_chunk(tcp, obj, tgt, 0))
    assert not np.allclose(o[0], o[1])
    seen2 = tcp.copy()
    seen2[:2] += 0.05 * o[1]
    np.testing.assert_allclose(off.act_chunk(tcp, obj, tgt, 4), clean.act_chunk(seen2, obj, tgt, 4), atol=1e-12)


def test_schedule_spec_and_bad_values():
    s = ChunkSchedule.parse("H=16,k=8,m=2,latency=0.3,jitter=0.05")
    assert s == ChunkSchedule(16, 8, 2, 0.3, 0.05) and s.label == "H16k8m2L0.3j0.05"
    assert ChunkSchedule.parse("single") == ChunkSchedule() and ChunkSchedule().label == "H1"
    with pytest.raises(ValueError, match="horizon=0.*latency=-1"):
        ChunkSchedule(horizon=0, latency=-1.0)
    with pytest.raises(ValueError, match="never replan"):
        ChunkSchedule(replan_every=0)
    with pytest.raises(ValueError, match="unknown"):
        ChunkSchedule.parse("H=4,q=1")


def test_seam_jerk_counts_the_samples_near_seams():
    t = np.arange(40)
    p = np.zeros((40, 3))
    p[:, 0] = 0.01 * t
    p[20:, 0] += 0.005  # a step at the seam between steps 19 and 20
    at, between = M.seam_jerk(p, P, [20])
    assert between == pytest.approx(0.0, abs=1e-6)
    # Third differences J, -2J, J centred on steps 18-20, none at 21, 22: the five near step 20.
    assert at == pytest.approx((0.005 + 0.01 + 0.005) / 5 / P ** 3, rel=1e-9)
    # The same step far from every named seam counts as between.
    at2, between2 = M.seam_jerk(p, P, [5])
    assert at2 == pytest.approx(0.0, abs=1e-6) and between2 > 0.0
    assert np.isnan(M.seam_jerk(p, P, [])[0])


def test_idle_time_splits_the_start_from_the_rest():
    idle = [1, 1, 0, 0, 1, 0, 1, 1]
    assert M.idle_time(idle, P) == pytest.approx((2 * P, 3 * P))
    assert M.idle_time([1, 1], P) == pytest.approx((2 * P, 0.0))
