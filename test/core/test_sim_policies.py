"""Stand-in frozen policies: seeded, reproducible, and each failure mode does what it says.

The world here is a perfect point tracker (the TCP moves by exactly the commanded
delta), so every property is about the policy alone.
"""

import numpy as np
import pytest

from actionground_ros.sim.policies import (CHUNK_SIZE, MODE_SWITCH_TAPER, STAGES, FailureModes, ReplayPolicy,
                                           ScriptedExpert)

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
    ("drift=0.9:0.4", FailureModes(drift_rho=0.9, drift_sigma=0.4)),
    ("drift_rho=0.5", FailureModes(drift_rho=0.5)),
    ("chunk_offset=0.2", FailureModes(chunk_offset=0.2)),
    ("chunk_offset=0.2:0.02", FailureModes(chunk_offset=0.2, chunk_slope=0.02)),
    ("chunk_offset=0:0.02", FailureModes(chunk_slope=0.02)),
    ("chunk_size=16", FailureModes(chunk_size=16)),
    ("mode_switch=0.2,chunk_size=4", FailureModes(mode_switch=0.2, chunk_size=4)),
    ("noise=0.1,drift=0.8:0.1,chunk_offset=0.1:0.01,chunk_size=12,mode_switch=0.3,coarse_place=0.08",
     FailureModes(noise=0.1, drift_rho=0.8, drift_sigma=0.1, chunk_offset=0.1, chunk_slope=0.01, chunk_size=12,
                  mode_switch=0.3, coarse_place=0.08)),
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
    ("drift=0.9", ["drift=0.9", "RHO:SIGMA"]),
    ("drift=0.9:0.1:2", ["drift=0.9:0.1:2", "RHO:SIGMA"]),
    ("drift=1.5:0.1", ["drift_rho=1.5", "[0, 1]"]),
    ("drift=0.9:-0.1", ["drift_sigma=-0.1", "[0, 1]"]),
    ("drift=nan:0.1", ["drift_rho=nan", "[0, 1]"]),
    ("chunk_offset=2", ["chunk_offset=2.0", "[0, 1]"]),
    ("chunk_offset=0.1:0.5", ["chunk_slope=0.5", "[0, 0.25]", "per step"]),
    ("chunk_offset=0.1:0.01:3", ["chunk_offset=0.1:0.01:3", "SIGMA:SLOPE"]),
    ("chunk_size=0", ["chunk_size=0", "[1, 1000]"]),
    ("chunk_size=2.5", ["chunk_size=2.5", "<integer>"]),
    ("mode_switch=-0.2", ["mode_switch=-0.2", "[0, 1]"]),
    ("mode_switch=x", ["mode_switch=x", "mode_switch=<number>"]),
])
def test_bad_failure_specs_are_refused_with_the_field(spec, words):
    with pytest.raises(ValueError) as e:
        FailureModes.parse(spec)
    assert all(w in str(e.value) for w in words)


def test_labels_name_the_failure_modes():
    assert FailureModes().label == "expert"
    assert FailureModes(noise=0.2, overshoot=True).label == "noise0.2+overshoot"
    assert FailureModes(drift_rho=0.9, drift_sigma=0.4).label == "ar0.9:0.4"
    assert FailureModes(chunk_offset=0.2, chunk_slope=0.02, chunk_size=16).label == "chunk0.2:0.02+H16"
    assert FailureModes(mode_switch=0.2).label == "switch0.2"
    assert FailureModes(chunk_size=CHUNK_SIZE).spec == "none"  # the default chunk length is not spelled out


# ------------------------------------------------------------------ error models (issue 19)
def errors(expert, steps, name, tcp=START):
    """The ``name`` term of the expert's XY errors over ``steps`` steps at a fixed observation."""
    out = []
    for _ in range(steps):
        expert.act(tcp, OBJ, TGT)
        out.append(expert.last_errors[name])
    return np.array(out)


def lag1(x):
    x = x - x.mean()
    return float(np.dot(x[1:], x[:-1]) / np.dot(x, x))


@pytest.mark.parametrize("rho, sigma", [(0.9, 0.4), (0.5, 0.1), (0.0, 0.2)])
def test_drift_is_ar1_with_the_requested_lag1_autocorrelation_and_stationary_std(rho, sigma):
    n = 20000
    x = errors(ScriptedExpert(SCALE, FailureModes(drift_rho=rho, drift_sigma=sigma), seed=2), n, "drift")
    # 4.5 standard errors of the estimators for an AR(1) of n samples: lag-1 autocorrelation
    # sqrt((1 - rho^2) / n), relative std sqrt((1 + rho^2) / (2 n (1 - rho^2)))
    tol_rho = 4.5 * np.sqrt((1 - rho ** 2) / n)
    tol_std = 4.5 * np.sqrt((1 + rho ** 2) / (2 * n * (1 - rho ** 2)))
    for axis in (0, 1):
        assert lag1(x[:, axis]) == pytest.approx(rho, abs=tol_rho)
        assert np.std(x[:, axis]) == pytest.approx(sigma, rel=tol_std)
    assert abs(np.corrcoef(x[:, 0], x[:, 1])[0, 1]) < 4.5 * np.sqrt((1 + rho ** 2) / (n * (1 - rho ** 2)))
    # stationary from the first step: the first values over many episodes have std sigma too
    e = ScriptedExpert(SCALE, FailureModes(drift_rho=rho, drift_sigma=sigma))
    first = []
    for seed in range(2000):
        e.reset(seed)
        first.append(errors(e, 1, "drift")[0])
    assert np.std(first) == pytest.approx(sigma, rel=4.5 / np.sqrt(2 * 4000))


def test_drift_acts_on_xy_only_and_adds_to_the_action():
    f = FailureModes(drift_rho=0.9, drift_sigma=0.2)
    e, clean = ScriptedExpert(SCALE, f, seed=1, max_action=0.2), ScriptedExpert(SCALE, max_action=0.2)
    for _ in range(200):
        d = e.act(START, OBJ, TGT) - clean.act(START, OBJ, TGT)
        assert np.allclose(d[:2], e.last_errors["drift"]) and np.all(d[2:] == 0.0)


@pytest.mark.parametrize("h", [CHUNK_SIZE, 16, 1])
def test_chunk_offsets_are_constant_within_a_chunk_and_change_at_the_seams(h):
    n_chunks = 1500
    x = errors(ScriptedExpert(SCALE, FailureModes(chunk_offset=0.2, chunk_size=h), seed=4), n_chunks * h,
               "chunk_offset").reshape(n_chunks, h, 2)
    assert np.all(x == x[:, :1])  # constant within each chunk
    assert np.all(x[1:, 0] != x[:-1, -1])  # a jump at every seam
    offsets = x[:, 0].ravel()
    assert np.std(offsets) == pytest.approx(0.2, rel=4.5 / np.sqrt(2 * offsets.size))
    assert abs(lag1(x[:, 0, 0])) < 4.5 / np.sqrt(n_chunks)  # independent from chunk to chunk


def test_chunk_slopes_are_linear_within_a_chunk_with_the_requested_sigma():
    h, n_chunks = 8, 1500
    f = FailureModes(chunk_offset=0.2, chunk_slope=0.02, chunk_size=h)
    x = errors(ScriptedExpert(SCALE, f, seed=5), n_chunks * h, "chunk_offset").reshape(n_chunks, h, 2)
    step = np.diff(x, axis=1)  # slope per step, constant within a chunk
    assert np.allclose(step, step[:, :1], atol=1e-12)
    slopes = step[:, 0].ravel()
    assert np.std(slopes) == pytest.approx(0.02, rel=4.5 / np.sqrt(2 * slopes.size))
    assert np.std(x[:, 0].ravel()) == pytest.approx(0.2, rel=4.5 / np.sqrt(2 * slopes.size))
    # the same draws with and without the slope: the offsets at each chunk start coincide
    flat = errors(ScriptedExpert(SCALE, FailureModes(chunk_offset=0.2, chunk_size=h), seed=5), n_chunks * h,
                  "chunk_offset").reshape(n_chunks, h, 2)
    assert np.array_equal(flat[:, 0], x[:, 0])


def test_mode_switch_alternates_the_detour_side_from_chunk_to_chunk():
    h = 4
    e = ScriptedExpert(SCALE, FailureModes(mode_switch=0.2, chunk_size=h), seed=0, max_action=0.5)
    way = e.act(START, OBJ, TGT) - ScriptedExpert(SCALE, max_action=0.5).act(START, OBJ, TGT)  # step 0's detour
    e.reset(0)
    d = errors(e, 10 * h, "mode_switch")  # far from the waypoint: the full amplitude
    first_wp = OBJ + np.array([0, 0, 0.08])
    to_wp = (first_wp - START)[:2] / np.linalg.norm((first_wp - START)[:2])
    assert np.allclose(np.linalg.norm(d, axis=1), 0.2) and np.allclose(d @ to_wp, 0.0, atol=1e-12)  # lateral
    side = np.sign(d @ np.array([-to_wp[1], to_wp[0]])).reshape(10, h)
    assert np.all(side == side[:, :1]) and np.all(side[1:, 0] == -side[:-1, 0])  # alternating per chunk
    assert np.allclose(way[:2], d[0]) and np.all(way[2:] == 0.0)
    sides = []
    for seed in range(12):  # the first chunk's side is drawn from the seed
        e.reset(seed)
        sides.append(e.chunk_side)
    assert set(sides) == {-1.0, 1.0}


def test_mode_switch_detour_fades_at_the_waypoint_and_both_paths_reach_the_goal():
    e = ScriptedExpert(SCALE, FailureModes(mode_switch=0.3))
    wp = OBJ + np.array([0, 0, 0.08])
    near = errors(e, 1, "mode_switch", tcp=wp + np.array([0.25 * MODE_SWITCH_TAPER, 0, 0]))[0]
    assert np.linalg.norm(near) == pytest.approx(0.3 * 0.25 ** 2)  # quadratic fade-out
    assert np.all(errors(e, 1, "mode_switch", tcp=wp)[0] == 0.0)
    for seed in range(4):
        for h in (4, 8, 16):
            e = ScriptedExpert(SCALE, FailureModes(mode_switch=0.3, chunk_size=h), seed=seed)
            rows = rollout(e, 400)
            assert e.done, (seed, h)
            g = np.array([a[6] for _, a, _ in rows])
            release = rows[np.flatnonzero(np.diff(g))[1] + 1][0]
            assert np.linalg.norm(release[:2] - TGT[:2]) < 0.011


ERROR_MODELS = FailureModes(noise=0.2, drift_rho=0.9, drift_sigma=0.3, chunk_offset=0.2, chunk_slope=0.02,
                            mode_switch=0.2)


def test_error_models_are_deterministic_by_seed():
    def run(seed):
        rows = rollout(ScriptedExpert(SCALE, ERROR_MODELS, seed=seed), 60)
        return np.array([a for _, a, _ in rows])
    assert np.array_equal(run(3), run(3)) and not np.allclose(run(3), run(4))
    e = ScriptedExpert(SCALE, ERROR_MODELS, seed=3)
    first = [a for _, a, _ in rollout(e, 60)]
    e.reset(3)  # reset re-seeds every stream
    assert np.array_equal(np.array(first), np.array([a for _, a, _ in rollout(e, 60)]))


def test_error_sequences_are_paired_across_trajectories_and_options():
    """Step t carries the same errors whatever the observations (another mode moves the arm
    elsewhere) and whatever the other failure options: modes compare on identical errors."""
    def terms(f, start, gain_world, steps=80, tgt=TGT):
        e = ScriptedExpert(SCALE, f, seed=7)
        tcp, out = start.copy(), []
        for _ in range(steps):
            a = e.act(tcp, OBJ, tgt)
            out.append({k: v.copy() for k, v in e.last_errors.items()} | {"side": e.chunk_side})
            tcp = tcp + gain_world * SCALE * a[:3]  # a "corrected" world tracks only part of the action
        return out
    a = terms(ERROR_MODELS, START, 1.0)
    b = terms(ERROR_MODELS, START + np.array([0.05, -0.04, 0.02]), 0.4, tgt=TGT + np.array([0.02, 0.03, 0]))
    for ta, tb in zip(a, b):
        for k in ("noise", "drift", "chunk_offset", "side"):
            assert np.array_equal(ta[k], tb[k])
    assert not all(np.allclose(ta["mode_switch"], tb["mode_switch"]) for ta, tb in zip(a, b))  # detour follows the way
    # each model's sequence is independent of the others being on (own stream per model)
    for name, alone in (("noise", FailureModes(noise=0.2)),
                        ("drift", FailureModes(drift_rho=0.9, drift_sigma=0.3)),
                        ("chunk_offset", FailureModes(chunk_offset=0.2, chunk_slope=0.02))):
        c = terms(alone, START, 1.0)
        assert all(np.array_equal(ta[name], tc[name]) for ta, tc in zip(a, c)), name
    # noise alone draws as it always did: one standard normal pair per step from default_rng(seed)
    z = np.random.default_rng(7).standard_normal((80, 2))
    assert np.array_equal(np.array([t["noise"] for t in a]), 0.2 * z)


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
