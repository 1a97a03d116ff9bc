"""Train the learned stand-in (:mod:`actionground_ros.sim.learned`) by behaviour cloning, numpy only.

    python -m actionground_ros.sim.learned_train --robot piper --variant learned
    python -m actionground_ros.sim.learned_train --robot panda --variant learned_chunk

Demonstrations: the scripted expert in the fast harness (mode baseline, all ten layouts), on
seeds from ``DEMO_SEED0`` on, disjoint from the evaluation's (0-99). Half of them run with
XY noise on the executed action (DART): the label is always the clean expert's action at the
state reached (a shadow expert on the same observations: its stages advance on observations
only, so it is at the same stage), so the policy also sees states off the expert's path and
how the expert comes back from them. States: :func:`~actionground_ros.sim.learned.features`;
the chunked variant's label at step t is the clean actions of steps t .. t+H-1 of the same
episode (the last one repeated past the end, as ACT pads).

Training: a ReLU MLP (two hidden layers), mean squared error on standardised outputs, Adam,
mini-batches, a fixed seed: the same command on the same machine writes the same weights
(the test repeats a short training bit for bit). Writes ``sim/weights/<robot>_<variant>.npz``
with ``meta`` (JSON: the command, seed, data, final loss). Minutes on one core: ~100 s of
demonstrations and ~300 s of training for the single-step variant (measured on a shared core;
the chunked one's wider output layer trains longer).
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from .learned import GRIP_STEPS_CAP, MLP, N_OUT, VARIANTS, features, weights_path

#: First demonstration seed: the evaluation uses seeds below 100.
DEMO_SEED0 = 1000
#: Executed-action XY noise of the demonstrations, cycled over episodes (DART).
DEMO_NOISE = (0.0, 0.2, 0.0, 0.35)
#: Chunk of the chunked variant: H steps inferred, ``execute`` run open loop.
CHUNK_HORIZON, CHUNK_EXECUTE = 16, 8
#: Weight of the steps where the expert decides to close or open (:func:`dataset`).
GRIPPER_WEIGHT = 10.0


# ---------------------------------------------------------------------------- demonstrations
class _DemoRecorder:
    """A policy for ``Harness.run``: executes ``noisy`` (the expert with DART noise) and records
    the features and the clean shadow expert's action at every step."""

    def __init__(self, noisy, clean):
        self.noisy, self.clean = noisy, clean
        self.label = "demo"
        self.x: list = []
        self.y: list = []

    @property
    def done(self) -> bool:
        return self.noisy.done

    def reset(self, seed=None) -> None:
        self.noisy.reset(seed)
        self.clean.reset(seed)
        self.gripper, self.grip_steps = -1.0, GRIP_STEPS_CAP
        self.x, self.y = [], []

    def act(self, tcp, object_position, target_position):
        x = features(tcp, object_position, target_position, self.gripper, self.grip_steps)
        label = self.clean.act(tcp, object_position, target_position)
        a = self.noisy.act(tcp, object_position, target_position)
        if self.noisy.stage != self.clean.stage:  # cannot happen: stages advance on observations only
            raise RuntimeError("demonstration: the shadow expert's stage diverged")
        self.x.append(x)
        self.y.append(np.r_[label[:3], label[6]])
        if a[6] != self.gripper:
            self.gripper, self.grip_steps = float(a[6]), 0
        self.grip_steps += 1
        return a


@dataclass
class Demos:
    """Per-episode feature and label sequences."""

    x: list  # (T_i, N_FEATURES) each
    y: list  # (T_i, N_OUT) each
    success: list


def collect(robot_name: str, episodes: int, seed0: int = DEMO_SEED0, noise: Sequence[float] = DEMO_NOISE,
            progress: bool = False) -> Demos:
    """Run ``episodes`` demonstrations (layout i % 10, seed seed0 + i, executed noise
    noise[i % len(noise)]) in the fast harness and record them. Only successful ones are kept
    (a demonstration that failed shows nothing worth cloning)."""
    from ..core.params import build_from_params, load_params
    from ..paths import config_path
    from .harness import EpisodeSpec, Harness, make_policy
    from .policies import FailureModes

    robot, base, _ = build_from_params(load_params(config_path(f"{robot_name}.yaml")))
    h = Harness(robot, base)
    config = base.replace(mode="baseline")
    out = Demos([], [], [])
    for i in range(episodes):
        seed, sigma = seed0 + i, float(noise[i % len(noise)])
        rec = _DemoRecorder(make_policy(robot, config, FailureModes(noise=sigma), seed, h.sim.config.object_size),
                            make_policy(robot, config, FailureModes(), seed, h.sim.config.object_size))
        log = h.run(EpisodeSpec("baseline", i % 10, seed), policy=rec)
        out.success.append(bool(log.success))
        if log.success:
            out.x.append(np.asarray(rec.x))
            out.y.append(np.asarray(rec.y))
        if progress:
            print(f"  demo {i + 1}/{episodes}: layout {i % 10} seed {seed} noise {sigma}: "
                  f"{'success' if log.success else 'FAIL (dropped)'}, {log.steps} steps", file=sys.stderr)
    return out


def dataset(demos: Demos, horizon: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inputs (N, F), labels (N, horizon * N_OUT) and sample weights (N,).

    Step t's label is steps t .. t+H-1 of its episode (the last step repeated past the end),
    the gripper of each one step ahead: the expert decides to close (open) at the step it
    reaches the grasp (release) point and commands it at the next, so the state that
    decides is labelled with the decision (without the shift the single state per episode
    where the expert switches says "keep closed", and the clone hovers at the plate holding
    the cube). Those deciding steps (gripper label unlike the last command) weigh
    ``GRIPPER_WEIGHT``: one per demonstration and switch, among ~130.
    """
    xs, ys, ws = [], [], []
    for x, y in zip(demos.x, demos.y):
        t = len(y)
        y = y.copy()
        y[:, 3] = y[np.minimum(np.arange(t) + 1, t - 1), 3]
        idx = np.minimum(np.arange(t)[:, None] + np.arange(horizon)[None, :], t - 1)
        xs.append(x)
        ys.append(y[idx].reshape(t, horizon * N_OUT))
        ws.append(np.where(y[:, 3] != x[:, 7], GRIPPER_WEIGHT, 1.0))
    return np.concatenate(xs), np.concatenate(ys), np.concatenate(ws)


# ---------------------------------------------------------------------------- training
def init_mlp(sizes: Sequence[int], rng: np.random.Generator) -> tuple[list, list]:
    """He-initialised weights (ReLU) and zero biases for layer sizes [n_in, h1, ..., n_out]."""
    ws = [rng.standard_normal((a, b)) * np.sqrt(2.0 / a) for a, b in zip(sizes[:-1], sizes[1:])]
    return ws, [np.zeros(b) for b in sizes[1:]]


def loss_and_grads(ws: list, bs: list, x: np.ndarray, y: np.ndarray, sw: Optional[np.ndarray] = None
                   ) -> tuple[float, list, list]:
    """Weighted mean squared error 0.5 sum_i w_i sum_out (f(x_i) - y_i)^2 / sum_i w_i of the
    standardised network (inputs and labels already standardised; sw = 1 by default) and its
    gradients by backpropagation."""
    acts = [x]
    h = x
    last = len(ws) - 1
    for i, (w, b) in enumerate(zip(ws, bs)):
        h = h @ w + b
        if i < last:
            h = np.maximum(h, 0.0)
        acts.append(h)
    sw = np.ones(x.shape[0]) if sw is None else np.asarray(sw, dtype=float)
    total = float(sw.sum())
    diff = acts[-1] - y
    loss = 0.5 * float(np.sum(sw[:, None] * diff * diff)) / total
    g = diff * (sw[:, None] / total)
    gws, gbs = [None] * len(ws), [None] * len(ws)
    for i in range(last, -1, -1):
        gws[i] = acts[i].T @ g
        gbs[i] = g.sum(axis=0)
        if i > 0:
            g = (g @ ws[i].T) * (acts[i] > 0.0)
    return loss, gws, gbs


class Adam:
    """Adam (Kingma & Ba) over a list of arrays, updated in place."""

    def __init__(self, params: list, lr: float = 1e-3, beta1: float = 0.9, beta2: float = 0.999, eps: float = 1e-8):
        self.params, self.lr, self.b1, self.b2, self.eps = params, lr, beta1, beta2, eps
        self.m = [np.zeros_like(p) for p in params]
        self.v = [np.zeros_like(p) for p in params]
        self.t = 0

    def step(self, grads: list, lr: Optional[float] = None) -> None:
        self.t += 1
        lr = self.lr if lr is None else lr
        c1, c2 = 1.0 - self.b1 ** self.t, 1.0 - self.b2 ** self.t
        for p, g, m, v in zip(self.params, grads, self.m, self.v):
            m *= self.b1
            m += (1.0 - self.b1) * g
            v *= self.b2
            v += (1.0 - self.b2) * g * g
            p -= lr * (m / c1) / (np.sqrt(v / c2) + self.eps)


def train(x: np.ndarray, y: np.ndarray, w: Optional[np.ndarray] = None, hidden: Sequence[int] = (256, 256), epochs: int = 60, batch: int = 256,
          lr: float = 1e-3, seed: int = 0, progress: bool = False) -> tuple[MLP, float]:
    """Fit an MLP to (x, y); returns it and the final epoch's mean training loss (standardised).
    The learning rate decays by cosine to lr / 20 over the epochs."""
    rng = np.random.default_rng(seed)
    x_mean, x_std = x.mean(axis=0), x.std(axis=0) + 1e-6
    y_mean, y_std = y.mean(axis=0), y.std(axis=0) + 1e-3
    xs, ys = (x - x_mean) / x_std, (y - y_mean) / y_std
    ws, bs = init_mlp([x.shape[1], *hidden, y.shape[1]], rng)
    opt = Adam([*ws, *bs], lr)
    n = x.shape[0]
    w = np.ones(n) if w is None else np.asarray(w, dtype=float)
    loss = float("nan")
    for epoch in range(epochs):
        rate = lr * (0.05 + 0.95 * 0.5 * (1.0 + np.cos(np.pi * epoch / max(1, epochs))))
        order = rng.permutation(n)
        total = 0.0
        for start in range(0, n, batch):
            i = order[start:start + batch]
            l, gws, gbs = loss_and_grads(ws, bs, xs[i], ys[i], w[i])
            opt.step([*gws, *gbs], rate)
            total += l * float(w[i].sum())
        loss = total / float(w.sum())
        if progress and (epoch % 10 == 0 or epoch == epochs - 1):
            print(f"  epoch {epoch + 1}/{epochs}: loss {loss:.5f}", file=sys.stderr)
    return MLP(ws, bs, x_mean, x_std, y_mean, y_std), loss


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m actionground_ros.sim.learned_train", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robot", default="piper", choices=("piper", "panda"))
    ap.add_argument("--variant", default="learned", choices=VARIANTS)
    ap.add_argument("--episodes", type=int, default=120, help="demonstrations (layout i %% 10, seed 1000 + i)")
    ap.add_argument("--epochs", type=int, default=60)
    ap.add_argument("--seed", type=int, default=0, help="seed of the initialisation and the mini-batches")
    ap.add_argument("--demos", help="cache of the demonstrations (.npz): read if it exists (made by the same "
                                    "--robot and --episodes), else written (both variants train on the same)")
    ap.add_argument("--out", help="weights file (default: the committed sim/weights/<robot>_<variant>.npz)")
    args = ap.parse_args(argv)
    horizon, execute = (CHUNK_HORIZON, CHUNK_EXECUTE) if args.variant == "learned_chunk" else (1, 1)
    t0 = time.perf_counter()
    demos = load_demos(args.demos, args.robot, args.episodes) if args.demos and Path(args.demos).is_file() else None
    if demos is None:
        demos = collect(args.robot, args.episodes, progress=True)
        if args.demos:
            save_demos(demos, args.demos, args.robot, args.episodes)
    x, y, w = dataset(demos, horizon)
    t1 = time.perf_counter()
    print(f"{len(demos.x)}/{args.episodes} demonstrations kept, {len(x)} steps, in {t1 - t0:.0f} s", file=sys.stderr)
    net, loss = train(x, y, w, epochs=args.epochs, seed=args.seed, progress=True)
    from ..core.params import load_params
    from ..paths import config_path

    scale = float(load_params(config_path(f"{args.robot}.yaml"))["action.position_scale"])
    meta = {"robot": args.robot, "variant": args.variant, "horizon": horizon, "execute": execute,
            "position_scale": scale,
            "command": "python -m actionground_ros.sim.learned_train " + shlex.join(
                [f"--robot={args.robot}", f"--variant={args.variant}", f"--episodes={args.episodes}",
                 f"--epochs={args.epochs}", f"--seed={args.seed}"]),
            "seed": args.seed, "demo_seeds": [DEMO_SEED0, DEMO_SEED0 + args.episodes - 1],
            "demo_noise": list(DEMO_NOISE), "demos_kept": len(demos.x), "steps": int(len(x)),
            "final_loss": loss}
    out = Path(args.out) if args.out else weights_path(args.robot, args.variant)
    out.parent.mkdir(parents=True, exist_ok=True)
    save(net, meta, out)
    print(f"wrote {out} ({out.stat().st_size / 1e3:.0f} kB): loss {loss:.5f}, {time.perf_counter() - t1:.0f} s "
          "training", file=sys.stderr)
    return 0


def save_demos(demos: Demos, path, robot: str, episodes: int) -> None:
    arrays = {f"x{i}": x for i, x in enumerate(demos.x)} | {f"y{i}": y for i, y in enumerate(demos.y)}
    np.savez_compressed(path, robot=np.array(robot), episodes=np.array(episodes),
                        success=np.array(demos.success), **arrays)


def load_demos(path, robot: str, episodes: int) -> Optional[Demos]:
    """The cached demonstrations, or None when they were made for another robot or count."""
    with np.load(path, allow_pickle=False) as a:
        if str(a["robot"]) != robot or int(a["episodes"]) != episodes:
            return None
        n = sum(1 for k in a.keys() if k.startswith("x"))
        return Demos([a[f"x{i}"] for i in range(n)], [a[f"y{i}"] for i in range(n)], list(a["success"]))


def save(net: MLP, meta: dict, path: Path) -> None:
    """Weights in float32 would halve the file; float64 keeps inference equal to training's."""
    with open(path, "wb") as f:
        np.savez_compressed(f, meta=np.array(json.dumps(meta, sort_keys=True)), **net.arrays())


if __name__ == "__main__":
    raise SystemExit(main())
