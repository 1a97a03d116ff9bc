"""The learned stand-in (sim/learned.py, sim/learned_train.py): numpy inference, training, the
committed weights, and that the clone really does the task in the harness."""

import json
import math
import shlex

import numpy as np
import pytest

from actionground_ros.sim import learned_train as T
from actionground_ros.sim.learned import (MLP, N_FEATURES, N_OUT, POLICIES, VARIANTS, LearnedPolicy, features,
                                          learned_policy, load, weights_path)
from actionground_ros.sim.policies import FailureModes, ScriptedExpert

ROBOTS = ("piper", "panda")


def _reference_forward(net: MLP, x: np.ndarray) -> np.ndarray:
    """The network written out neuron by neuron, in Python floats: what MLP.__call__ must equal."""
    h = [(float(v) - float(m)) / float(s) for v, m, s in zip(x, net.x_mean, net.x_std)]
    for i, (w, b) in enumerate(zip(net.weights, net.biases)):
        out = [math.fsum([h[r] * float(w[r, c]) for r in range(w.shape[0])]) + float(b[c]) for c in range(w.shape[1])]
        h = [max(v, 0.0) for v in out] if i < len(net.weights) - 1 else out
    return np.array([v * float(s) + float(m) for v, s, m in zip(h, net.y_std, net.y_mean)])


@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("variant", VARIANTS)
def test_committed_weights_load_small_with_their_command(robot, variant):
    path = weights_path(robot, variant)
    assert path.is_file() and path.stat().st_size < 3e6  # a few MB at most
    net, meta = load(robot, variant)
    assert net.n_in == N_FEATURES and net.n_out == N_OUT * meta["horizon"]
    assert (meta["horizon"], meta["execute"]) == ((16, 8) if variant == "learned_chunk" else (1, 1))
    # The command that made them, runnable as written: the CLI parses it, seed and all.
    words = shlex.split(meta["command"])
    assert words[:3] == ["python", "-m", "actionground_ros.sim.learned_train"]
    args = dict(w.lstrip("-").split("=") for w in words[3:])
    assert args["robot"] == robot and args["variant"] == variant and int(args["seed"]) == meta["seed"]
    assert meta["demo_seeds"][0] >= 100  # disjoint from the evaluation's seeds (0-99)


@pytest.mark.parametrize("variant", VARIANTS)
def test_inference_equals_the_reference_forward_pass(variant):
    net, _ = load("piper", variant)
    rng = np.random.default_rng(0)
    xs = net.x_mean + net.x_std * rng.standard_normal((4, net.n_in))
    batch = net(xs)
    for x, row in zip(xs, batch):
        ref = _reference_forward(net, x)
        assert np.allclose(net(x), ref, rtol=1e-12, atol=1e-12)
        assert np.allclose(row, ref, rtol=1e-12, atol=1e-12)  # batched as one by one


def test_mlp_refuses_inconsistent_or_non_finite_weights():
    rng = np.random.default_rng(1)
    ws, bs = T.init_mlp([3, 5, 2], rng)
    args = (np.zeros(3), np.ones(3), np.zeros(2), np.ones(2))
    MLP(ws, bs, *args)
    with pytest.raises(ValueError, match="layer 1"):
        MLP([ws[0], ws[1].T], bs, *args)
    bad = [w.copy() for w in ws]
    bad[0][0, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        MLP(bad, bs, *args)
    with pytest.raises(ValueError, match="standard deviation"):
        MLP(ws, bs, np.zeros(3), np.zeros(3), np.zeros(2), np.ones(2))


def test_backpropagation_equals_finite_differences():
    rng = np.random.default_rng(2)
    ws, bs = T.init_mlp([4, 7, 6, 3], rng)
    for b in bs:
        b += 0.1 * rng.standard_normal(b.shape)  # off zero: every bias gradient is exercised
    x, y = rng.standard_normal((9, 4)), rng.standard_normal((9, 3))
    sw = rng.uniform(0.5, 3.0, 9)
    _, gws, gbs = T.loss_and_grads(ws, bs, x, y, sw)
    eps = 1e-6
    for params, grads in ((ws, gws), (bs, gbs)):
        for p, g in zip(params, grads):
            num = np.zeros_like(p)
            for idx in np.ndindex(p.shape):
                keep = p[idx]
                p[idx] = keep + eps
                up = T.loss_and_grads(ws, bs, x, y, sw)[0]
                p[idx] = keep - eps
                down = T.loss_and_grads(ws, bs, x, y, sw)[0]
                p[idx] = keep
                num[idx] = (up - down) / (2 * eps)
            assert np.allclose(g, num, rtol=1e-5, atol=1e-8)


def test_adam_minimises_a_quadratic_and_training_fits_a_function():
    target = np.array([3.0, -2.0, 0.5])
    p = np.zeros(3)
    opt = T.Adam([p], lr=0.05)
    for _ in range(2000):
        opt.step([2.0 * (p - target)])
    assert np.allclose(p, target, atol=1e-3)
    # A smooth map the network can represent: the fit must beat predicting the mean by far.
    rng = np.random.default_rng(3)
    x = rng.uniform(-1, 1, (2000, 2))
    y = np.c_[np.sin(2 * x[:, 0]) * x[:, 1], np.abs(x[:, 0])]
    net, loss = T.train(x, y, hidden=(32, 32), epochs=40, batch=64, lr=3e-3, seed=0)
    xt = rng.uniform(-1, 1, (500, 2))
    yt = np.c_[np.sin(2 * xt[:, 0]) * xt[:, 1], np.abs(xt[:, 0])]
    assert np.mean((net(xt) - yt) ** 2) < 0.05 * np.mean((yt - yt.mean(axis=0)) ** 2)


def test_training_command_is_deterministic(tmp_path):
    """The same command twice (short: 2 demonstrations, 2 epochs) writes the same weights: what
    makes the committed ones reproducible from their recorded command and seed."""
    outs = []
    for k in range(2):
        out = tmp_path / f"w{k}.npz"
        assert T.main(["--robot", "piper", "--variant", "learned_chunk", "--episodes", "2", "--epochs", "2",
                       "--seed", "7", "--out", str(out), "--demos", str(tmp_path / f"d{k}.npz")]) == 0
        outs.append(out)
    with np.load(outs[0]) as a, np.load(outs[1]) as b:
        assert sorted(a.keys()) == sorted(b.keys())
        for k in a.keys():
            assert np.array_equal(a[k], b[k]), k
        meta = json.loads(str(a["meta"]))
    assert "--seed=7" in meta["command"] and meta["horizon"] == 16
    # And another seed gives other weights (the seed is what is recorded, and it matters).
    T.main(["--robot", "piper", "--variant", "learned_chunk", "--episodes", "2", "--epochs", "2", "--seed", "8",
            "--out", str(tmp_path / "w8.npz"), "--demos", str(tmp_path / "d0.npz")])
    with np.load(outs[0]) as a, np.load(tmp_path / "w8.npz") as c:
        assert not np.array_equal(a["W0"], c["W0"])


def test_chunk_labels_are_the_next_steps_with_the_gripper_decision_labelled():
    x = np.zeros((5, N_FEATURES))
    x[:, 7] = [-1, -1, -1, 1, 1]  # the gripper history: closed from step 3
    y = np.zeros((5, N_OUT))
    y[:, 0] = np.arange(5)
    y[:, 3] = [-1, -1, 1, 1, 1]  # the expert commands the close at step 2 (decided at step 1)
    xs, ys, sw = T.dataset(T.Demos([x], [y], [True]), horizon=3)
    ys = ys.reshape(5, 3, N_OUT)
    assert np.array_equal(ys[:, :, 0], [[0, 1, 2], [1, 2, 3], [2, 3, 4], [3, 4, 4], [4, 4, 4]])
    assert np.array_equal(ys[:, 0, 3], [-1, 1, 1, 1, 1])  # one step ahead
    assert np.array_equal(sw, [1, T.GRIPPER_WEIGHT, T.GRIPPER_WEIGHT, 1, 1])  # label unlike the last command


def test_failures_are_the_experts_draws_and_chunk_executes_as_act():
    """Paired by seed with the expert: step t of the learned stand-in carries the expert's noise
    and error-model draws of step t; and chunk()'s executed prefix is what act() emits."""
    f = FailureModes(noise=0.2, chunk_offset=0.1)
    expert = ScriptedExpert(0.05, f, seed=4)
    a = learned_policy("piper", "learned_chunk", 0.05, f, seed=4)
    b = learned_policy("piper", "learned_chunk", 0.05, f, seed=4)
    rng = np.random.default_rng(0)
    acted, chunked = [], []
    for k in range(24):
        obs = (np.array([0.26, 0.0, 0.18]) + 0.01 * rng.standard_normal(3), np.array([0.30, 0.07, 0.018]),
               np.array([0.23, -0.13, 0.01]))
        expert.act(*obs)
        acted.append(a.act(*obs))
        assert set(a.last_errors) == set(expert.last_errors)
        for name in expert.last_errors:
            assert np.array_equal(a.last_errors[name], expert.last_errors[name])
        if k % b.execute == 0:
            chunk = b.chunk(*obs)
            assert chunk.shape == (16, 7)
            chunked.extend(chunk[:b.execute])
    assert np.array_equal(np.array(acted), np.array(chunked))
    assert np.all(np.abs(np.array(acted)[:, :3]) <= 1.0)


def test_learned_policy_refuses_another_action_scale_and_unknown_variants():
    with pytest.raises(ValueError, match="position_scale"):
        LearnedPolicy("piper", "learned", position_scale=0.02)
    with pytest.raises(ValueError, match="variant"):
        LearnedPolicy("piper", "lerned")
    assert POLICIES == ("expert", "learned", "learned_chunk")


def test_features_read_relative_positions_and_gripper_history():
    x = features([0.3, 0.0, 0.2], [0.35, 0.1, 0.02], [0.2, -0.1, 0.01], 1.0, 30)
    assert np.allclose(x, [0.05, 0.1, -0.18, -0.1, -0.1, -0.19, 0.2, 1.0, 1.0])


@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("variant", VARIANTS)
def test_learned_stand_in_does_the_task_in_the_harness(robot, variant):
    """The clone picks and places on held-out episodes (evaluation seeds, not demonstration
    ones), clean, mode baseline: at least 3 of 4 (it fails some; a broken clone fails all)."""
    pytest.importorskip("mujoco")
    from actionground_ros.core.params import build_from_params, load_params
    from actionground_ros.paths import config_path
    from actionground_ros.sim.harness import EpisodeSpec, Harness

    r, base, _ = build_from_params(load_params(config_path(f"{robot}.yaml")))
    h = Harness(r, base)
    logs = [h.run(EpisodeSpec("baseline", layout, 0, policy=variant)) for layout in (0, 2, 4, 8)]
    assert all(g.policy == variant for g in logs)
    assert sum(g.success for g in logs) >= 3, [(g.layout, g.metrics["end"]) for g in logs]


def test_demo_runs_the_learned_stand_in(tmp_path, capsys):
    """scripts/demo --policy learned (here --fast: the harness; over DDS the stand-in node runs
    it, test_learned_node): the episodes run with the clone and say so."""
    pytest.importorskip("mujoco")
    from actionground_ros.sim_demo.cli import main

    assert main(["--fast", "--policy", "learned", "--episodes", "1", "--modes", "baseline", "--layouts", "0",
                 "--failures", "none", "--no-record", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "learned (behaviour clone of the expert)" in out and "success" in out
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert "learned" in json.dumps(summary)
    with pytest.raises(SystemExit):
        main(["--fast", "--policy", "lerned", "--out", str(tmp_path)])


def test_a_protocol_runs_the_learned_stand_in_on_keys_of_its_own():
    from actionground_ros.evaluation import protocols as P

    doc = {"variants": {"baseline": {"mode": "baseline"}},
           "protocols": {"expert": {"variants": ["baseline"], "robots": ["piper"], "layouts": "0", "seeds": "0"},
                         "learned": {"variants": ["baseline"], "robots": ["piper"], "layouts": "0", "seeds": "0",
                                     "policy": "learned_chunk"}}}
    plan = P.expand(doc)
    expert, learned = plan.protocol("expert").episodes[0], plan.protocol("learned").episodes[0]
    assert expert.policy == "expert" and not expert.key.endswith("expert")  # old results keep their keys
    assert learned.policy == "learned_chunk" and learned.key.endswith("/learned_chunk")
    assert expert.cell != learned.cell and len(plan.episodes) == 2  # never paired with the expert's
    assert P.Episode.from_dict(learned.as_dict()) == learned
    doc["protocols"]["learned"]["policy"] = "lerned"
    with pytest.raises(P.ProtocolError, match="policy"):
        P.expand(doc)
    doc["protocols"]["learned"].update(policy="learned", sims=["libero"])
    with pytest.raises(P.ProtocolError, match="scene only"):
        P.expand(doc)


def test_learned_stand_in_runs_through_the_lockstep_harness():
    """With a chunk schedule the clone runs through the node's execution path (sim.lockstep):
    learned_chunk by its chunks (act_chunk), learned by single steps; a schedule whose H is not
    the clone's is refused."""
    pytest.importorskip("mujoco")
    from actionground_ros.core.params import build_from_params, load_params
    from actionground_ros.paths import config_path
    from actionground_ros.sim.harness import EpisodeSpec, Harness
    from actionground_ros.sim.lockstep import ChunkSchedule

    r, base, rest = build_from_params(load_params(config_path("piper.yaml")))
    h = Harness(r, base, node_params=rest)
    chunked = [h.run(EpisodeSpec("baseline", lay, 0, schedule=ChunkSchedule.parse("H=16,k=8,latency=0.1"),
                                 policy="learned_chunk")) for lay in (0, 4)]
    single = h.run(EpisodeSpec("baseline", 0, 0, schedule=ChunkSchedule.parse("single"), policy="learned"))
    assert sum(g.success for g in chunked) >= 1 and single.success, [g.metrics["end"] for g in chunked]
    assert all("learned_chunk" in g.policy for g in chunked)
    with pytest.raises(ValueError, match="H=8"):
        h.run(EpisodeSpec("baseline", 0, 0, schedule=ChunkSchedule.parse("H=8,k=4"), policy="learned_chunk"))


def test_chunked_stand_in_over_ros_survives_the_delivery_latency():
    """Over DDS a chunk lands after its observation's instant (the node ticks on that /clock
    first), so the previous chunk's steps run meanwhile: stand_in_policy's cadence (replan_every,
    REPLAN_EVERY) must keep them within the 8 steps the clone's chunk is trained to run. Through
    the lockstep harness at the schedule the node runs and a latency the DDS run showed (0.07 s:
    its chunks landed 0.04-0.05 s late, p90 0.08), on episodes where replanning every 8 drops
    the cube (the DDS failure: 5 of 10; lockstep every 8 at 0.07 s: 5 of 10)."""
    pytest.importorskip("mujoco")
    from actionground_ros.core.params import build_from_params, load_params
    from actionground_ros.nodes.stand_in_policy import POLICY_PARAMS
    from actionground_ros.paths import config_path
    from actionground_ros.sim.harness import EpisodeSpec, Harness
    from actionground_ros.sim.lockstep import ChunkSchedule

    k = next(p.default for p in POLICY_PARAMS if p.name == "replan_every")
    r, base, rest = build_from_params(load_params(config_path("piper.yaml")))
    h = Harness(r, base, node_params=rest)
    logs = [h.run(EpisodeSpec("baseline", layout, seed, schedule=ChunkSchedule(16, k, -1, 0.07), policy="learned_chunk"))
            for layout, seed in ((0, 0), (9, 2), (4, 4))]
    assert all(g.success for g in logs), [(g.layout, g.seed, g.metrics["end"]) for g in logs]
