"""Stand-in frozen policies: seeded, reproducible, and each failure mode does what it says.

The world here is a perfect point tracker (the TCP moves by exactly the commanded
delta), so every property is about the policy alone.
"""

import numpy as np
import pytest

from actionground_ros.sim.policies import STAGES, FailureModes, ReplayPolicy, ScriptedExpert

SCALE = 0.05
OBJ = np.array([0.30, 0.08, 0.0175])
TGT = np.array([0.24, -0.12, 0.005])
START = np.array([0.25, 0.0, 0.25])


def rollout(expert, steps=300, tcp=START, obj=OBJ, tgt=TGT):
    """Run the expert on a perfect tracker; the object follows the TCP once closed on it."""
    tcp, obj = tcp.copy(), obj.copy()
    rows = []
    for _ in range(steps):
        stage = expert.stage  # the stage the action is computed for
        a = expert.act(tcp, obj, tgt)
        rows.append((tcp.copy(), a.copy(), stage))
        tcp = tcp + SCALE * a[:3]
        if expert.done:
            break
    return rows


def test_clean_expert_completes_pick_and_place_with_open_close_open_gripper():
    e = ScriptedExpert(SCALE)
    rows = rollout(e)
    stages = [s for _, _, s in rows]
    assert e.done and e.stage == len(STAGES) - 1 and e.stage_name == "retreat"
    assert stages == sorted(stages)  # the plan only moves forward
    g = np.array([a[6] for _, a, _ in rows])
    changes = np.flatnonzero(np.diff(g))
    assert g[0] == -1.0 and len(changes) == 2 and g[changes[0] + 1] == 1.0 and g[-1] == -1.0
    close_tcp = rows[changes[0] + 1][0]
    assert np.linalg.norm(close_tcp - OBJ) < 0.011  # closes at the grasp point
    release_tcp = rows[changes[1] + 1][0]
    assert np.linalg.norm(release_tcp[:2] - TGT[:2]) < 0.011
    capped = rollout(ScriptedExpert(SCALE, max_action=0.5))
    assert np.abs(np.array([a[:6] for _, a, _ in capped])).max() == pytest.approx(0.5)  # the speed cap holds


def test_same_seed_same_actions_other_seed_other_noise():
    a1 = [a for _, a, _ in rollout(ScriptedExpert(SCALE, FailureModes(noise=0.2), seed=3), 40)]
    a2 = [a for _, a, _ in rollout(ScriptedExpert(SCALE, FailureModes(noise=0.2), seed=3), 40)]
    a3 = [a for _, a, _ in rollout(ScriptedExpert(SCALE, FailureModes(noise=0.2), seed=4), 40)]
    assert np.array_equal(np.array(a1), np.array(a2))
    assert not np.allclose(np.array(a1), np.array(a3))
    e = ScriptedExpert(SCALE, FailureModes(noise=0.2), seed=3)
    first = [a for _, a, _ in rollout(e, 40)]
    e.reset(3)  # reset re-seeds: the episode repeats
    assert np.array_equal(np.array(first), np.array([a for _, a, _ in rollout(e, 40)]))


def test_noisy_actions_stay_in_policy_units():
    rows = rollout(ScriptedExpert(SCALE, FailureModes(noise=0.4), seed=1, max_action=0.5), 200)
    a = np.array([a for _, a, _ in rows])
    assert np.abs(a[:, :3]).max() <= 1.0 and np.abs(a[:, :3]).max() > 0.9  # clipped, and noise reaches it


def test_noise_is_gaussian_xy_only_with_the_requested_sigma():
    # a slow expert (|a| <= 0.2) so that the final clip to [-1, 1] almost never cuts the noise
    e = ScriptedExpert(SCALE, FailureModes(noise=0.3), seed=0, max_action=0.2)
    clean = ScriptedExpert(SCALE, max_action=0.2)
    d = np.array([e.act(START, OBJ, TGT) - clean.act(START, OBJ, TGT) for _ in range(4000)])
    assert np.std(d[:, 0]) == pytest.approx(0.3, rel=0.08) and np.std(d[:, 1]) == pytest.approx(0.3, rel=0.08)
    assert np.all(d[:, 2:] == 0.0)


def test_placement_bias_moves_the_release_point():
    rows = rollout(ScriptedExpert(SCALE, FailureModes(placement_bias=(0.03, -0.02))))
    g = np.array([a[6] for _, a, _ in rows])
    release = rows[np.flatnonzero(np.diff(g))[1] + 1][0]
    assert release[:2] == pytest.approx(TGT[:2] + (0.03, -0.02), abs=0.011)


def test_grasp_drift_closes_beside_the_object():
    rows = rollout(ScriptedExpert(SCALE, FailureModes(grasp_drift=(0.002, 0.0))))
    g = np.array([a[6] for _, a, _ in rows])
    close = rows[np.flatnonzero(np.diff(g))[0] + 1][0]
    lift = next(tcp for tcp, _, s in rows if s == 3)
    assert 0.004 < close[0] - OBJ[0] < lift[0] - OBJ[0]  # slid off in +x while descending, more while closing
    assert lift[0] - OBJ[0] > 0.01
    assert abs(close[1] - OBJ[1]) < 0.011


def test_premature_close_closes_above_the_object():
    rows = rollout(ScriptedExpert(SCALE, FailureModes(premature_close=0.04)))
    g = np.array([a[6] for _, a, _ in rows])
    close = rows[np.flatnonzero(np.diff(g))[0] + 1][0]
    assert close[2] - OBJ[2] == pytest.approx(0.04, abs=0.011)


def test_overshoot_descends_at_full_speed_onto_the_plate():
    rows = rollout(ScriptedExpert(SCALE, FailureModes(overshoot=True)))
    lowering = [a for _, a, s in rows if s == 5]
    assert lowering and all(a[2] == -1.0 for a in lowering)
    clean = [a for _, a, s in rollout(ScriptedExpert(SCALE)) if s == 5]
    assert clean[-1][2] > -0.5  # the clean expert slows down near the plate


@pytest.mark.parametrize("spec, expected", [
    ("none", FailureModes()),
    ("noise=0.2", FailureModes(noise=0.2)),
    ("noise=0.1,placement_bias=0.03:0,overshoot", FailureModes(noise=0.1, placement_bias=(0.03, 0.0), overshoot=True)),
    ("grasp_drift=0.002:-0.001,premature_close=0.03", FailureModes(grasp_drift=(0.002, -0.001), premature_close=0.03)),
])
def test_failure_mode_specs_parse(spec, expected):
    assert FailureModes.parse(spec) == expected
    assert FailureModes.parse(expected.spec) == expected  # spec is parse's inverse (what the demo passes on)


@pytest.mark.parametrize("spec, words", [
    ("nois=0.2", ["nois", "unknown"]),
    ("noise=2", ["noise=2.0", "[0, 1]"]),
    ("placement_bias=0.5:0", ["placement_bias", "0.2"]),
    ("noise=abc", ["noise=abc", "noise=<number>"]),
    ("overshoot=maybe", ["overshoot=maybe", "true/false"]),
    ("grasp_drift=0.1:0:3", ["grasp_drift", "X:Y"]),
])
def test_bad_failure_specs_are_refused_with_the_field(spec, words):
    with pytest.raises(ValueError) as e:
        FailureModes.parse(spec)
    assert all(w in str(e.value) for w in words)


def test_labels_name_the_failure_modes():
    assert FailureModes().label == "expert"
    assert FailureModes(noise=0.2, overshoot=True).label == "noise0.2+overshoot"


def test_replay_plays_then_holds_still_with_the_last_gripper(tmp_path):
    actions = np.array([[0.1, 0, 0, 0, 0, 0, -1], [0, 0.2, 0, 0, 0, 0, 1.0]])
    for path in (tmp_path / "a.npy", tmp_path / "a.csv"):
        np.save(path, actions) if path.suffix == ".npy" else np.savetxt(path, actions, delimiter=",")
        p = ReplayPolicy.load(path)
        out = np.array([p.act() for _ in range(4)])
        assert np.allclose(out[:2], actions)
        assert np.all(out[2:, :6] == 0.0) and np.all(out[2:, 6] == 1.0) and p.done
        p.reset()
        assert np.allclose(p.act(), actions[0])


def test_replay_load_names_a_truncated_or_corrupt_file(tmp_path):
    # Found by an adversarial campaign: a truncated .npy raised EOFError out of stand_in_policy's
    # ~/reset (it catches ValueError and OSError) and stopped its executor.
    for name, data in (("empty.npy", b""), ("junk.npy", b"\x93NUMPY garbage"), ("bad.csv", b"1,2,x\n")):
        path = tmp_path / name
        path.write_bytes(data)
        with pytest.raises(ValueError) as e:
            ReplayPolicy.load(path)
        assert name in str(e.value) and "(K, 7)" in str(e.value), str(e.value)


@pytest.mark.parametrize("bad, words", [
    (np.zeros((3, 6)), ["(K, 7)", "(3, 6)"]),
    (np.array([[0, 0, np.nan, 0, 0, 0, 0]]), ["non-finite", "step 0", "component 2"]),
])
def test_replay_refuses_bad_streams(bad, words):
    with pytest.raises(ValueError) as e:
        ReplayPolicy(bad)
    assert all(w in str(e.value) for w in words)
