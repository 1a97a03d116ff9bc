"""The learned stand-in: a behaviour-cloning MLP trained on the scripted expert (NOT a VLA).

A small state-based policy cloned from the scripted expert's demonstrations in our scene
(``python -m actionground_ros.sim.learned_train``: states and actions from the fast harness,
seeds disjoint from the evaluation's). Unlike the expert it has no plan and no stage: it maps
what it observes to an action, so it errs the way a learned policy errs (off the demonstrated
states its actions drift, at a stage switch it blends), which is the case the execution layer
must handle. Two variants per robot:

=================  ==========================================================
``learned``        single step: one action per policy step.
``learned_chunk``  chunked (ACT-style): one inference gives ``H`` = 16 steps,
                   ``execute`` = 8 of them run open loop, then it infers again
                   (over ROS every :data:`REPLAN_EVERY` = 6: the margin for the
                   chunk's delivery latency).
=================  ==========================================================

Observation (its features, :func:`features`): the object and the plate relative to the TCP
[m], and its own gripper history (the last gripper command and the steps since it changed,
what a real policy reads from its proprioception) and the TCP's height, so it can tell "at the cube, closing" from
"at the cube, about to close". Output: dx, dy, dz and g in policy units (rotation 0, as the
expert's); the gripper snapped to -1 / +1.

Inference is plain numpy (:class:`MLP`), so the node needs no ML framework at run time. The
weights are ``sim/weights/<robot>_<variant>.npz`` with the command and seed that made them
(:func:`load`; ``meta``). Injected failures (``noise`` and the error models of
:class:`~actionground_ros.sim.policies.FailureModes`) are added to its output in XY exactly as
to the expert's, from the same seeded streams, so modes compare on identical errors.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from .policies import FailureModes, ScriptedExpert

#: The learned stand-in's variants (the ``policy`` option of the harness, the node, the demo).
VARIANTS = ("learned", "learned_chunk")
#: Every stand-in the harness, the node and the demo can run.
POLICIES = ("expert", *VARIANTS)

#: Folder of the committed weights.
WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"

#: Gripper history feature: steps since the gripper command changed, saturating here (the
#: expert waits CLOSE_STEPS = 8 while the fingers close or open).
GRIP_STEPS_CAP = 12

#: Replanning cadence of the chunked stand-in over ROS (``stand_in_policy``'s ``replan_every``): a
#: new chunk every this many policy steps, fewer than the 8 its chunk is trained to run open loop.
#: Over DDS a chunk never lands at its observation's instant (actionground_node ticks on that
#: /clock before any chunk computed at it arrives), so the steps due until it lands come from the
#: previous chunk: every 8, its steps 8 and 9, the clone's least reliable (over DDS its step 8
#: differs from the next chunk's step 0 by 0.39 action units on average, as much as a step,
#: and on the gripper in 13 % of seams). Lockstep harness, Piper, baseline, 10 episodes: every 8
#: succeeds 10, 10, 8, 5, 7 of 10 at latency 0, 0.03, 0.055, 0.07, 0.09 s; every 6, 10 of 10 at
#: each (docs/simulation.md, the learned stand-in, has the DDS figures).
REPLAN_EVERY = 6

#: Feature count of :func:`features`.
N_FEATURES = 9
#: Outputs per step: dx, dy, dz, g.
N_OUT = 4


def weights_path(robot: str, variant: str) -> Path:
    if variant not in VARIANTS:
        raise ValueError(f"learned policy variant {variant!r}: choose from {list(VARIANTS)}")
    return WEIGHTS_DIR / f"{robot}_{variant}.npz"


def features(tcp, object_position, target_position, gripper: float, grip_steps: int) -> np.ndarray:
    """The policy's input (N_FEATURES,): object - TCP (3), plate - TCP (3), the TCP's height in
    the base frame [m] (with the object in hand the grasp point is no longer seen: the height
    says how far it has been lifted), the last gripper command (-1 open / +1 closed) and the
    steps since it changed / GRIP_STEPS_CAP (<= 1)."""
    tcp = np.asarray(tcp, dtype=float)
    x = np.empty(N_FEATURES)
    x[0:3] = np.asarray(object_position, dtype=float) - tcp
    x[3:6] = np.asarray(target_position, dtype=float) - tcp
    x[6] = tcp[2]
    x[7] = gripper
    x[8] = min(grip_steps, GRIP_STEPS_CAP) / GRIP_STEPS_CAP
    return x


class MLP:
    """A ReLU multilayer perceptron with standardised input and output, numpy only.

    ``y = (W_L relu(... relu(W_1 ((x - x_mean) / x_std) + b_1) ...) + b_L) * y_std + y_mean``

    Args:
        weights: Layer matrices, ``weights[i]`` of shape (fan_in, fan_out).
        biases: Layer biases, ``biases[i]`` of shape (fan_out,).
        x_mean, x_std, y_mean, y_std: The standardisation of input and output.
    """

    def __init__(self, weights: Sequence[np.ndarray], biases: Sequence[np.ndarray], x_mean, x_std, y_mean, y_std):
        self.weights = [np.asarray(w, dtype=np.float64) for w in weights]
        self.biases = [np.asarray(b, dtype=np.float64) for b in biases]
        self.x_mean, self.x_std = np.asarray(x_mean, dtype=np.float64), np.asarray(x_std, dtype=np.float64)
        self.y_mean, self.y_std = np.asarray(y_mean, dtype=np.float64), np.asarray(y_std, dtype=np.float64)
        if len(self.weights) != len(self.biases) or not self.weights:
            raise ValueError("MLP: one bias per weight matrix, at least one layer")
        n = self.x_mean.shape[0]
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            if w.ndim != 2 or w.shape[0] != n or b.shape != (w.shape[1],):
                raise ValueError(f"MLP: layer {i} has shape {w.shape} / {b.shape} after a layer of {n}")
            n = w.shape[1]
        if self.x_std.shape != self.x_mean.shape or self.y_mean.shape != (n,) or self.y_std.shape != (n,):
            raise ValueError("MLP: standardisation shapes do not match the layers")
        arrays = [*self.weights, *self.biases, self.x_mean, self.x_std, self.y_mean, self.y_std]
        if not all(np.all(np.isfinite(a)) for a in arrays) or np.any(self.x_std <= 0) or np.any(self.y_std <= 0):
            raise ValueError("MLP: non-finite weights or a non-positive standard deviation")

    @property
    def n_in(self) -> int:
        return self.x_mean.shape[0]

    @property
    def n_out(self) -> int:
        return self.y_mean.shape[0]

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Forward pass of one input (n_in,) or a batch (B, n_in)."""
        h = (np.asarray(x, dtype=np.float64) - self.x_mean) / self.x_std
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            h = h @ w + b
            if i < last:
                h = np.maximum(h, 0.0)
        return h * self.y_std + self.y_mean

    def arrays(self) -> dict:
        """The arrays :meth:`from_arrays` reads (an ``.npz``'s content)."""
        out = {"x_mean": self.x_mean, "x_std": self.x_std, "y_mean": self.y_mean, "y_std": self.y_std}
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            out[f"W{i}"], out[f"b{i}"] = w, b
        return out

    @classmethod
    def from_arrays(cls, a) -> "MLP":
        n = sum(1 for k in a.keys() if k.startswith("W"))
        return cls([a[f"W{i}"] for i in range(n)], [a[f"b{i}"] for i in range(n)],
                   a["x_mean"], a["x_std"], a["y_mean"], a["y_std"])


def load(robot: str, variant: str, path: Optional[str | Path] = None) -> tuple[MLP, dict]:
    """The committed network of ``robot`` / ``variant`` (or the one at ``path``) and its
    metadata (``meta``: command, seed, horizon, execute, position_scale, data, results)."""
    p = Path(path) if path else weights_path(robot, variant)
    if not p.is_file():
        raise ValueError(f"learned policy {robot}/{variant}: no weights at {p}; train them with "
                         f"python -m actionground_ros.sim.learned_train --robot {robot} --variant {variant}")
    with np.load(p, allow_pickle=False) as a:  # weights are data, never code
        net = MLP.from_arrays(a)
        meta = json.loads(str(a["meta"]))
    if meta.get("robot") != robot or meta.get("variant") != variant:
        raise ValueError(f"{p}: trained for {meta.get('robot')}/{meta.get('variant')}, not {robot}/{variant}")
    if net.n_in != N_FEATURES or net.n_out != N_OUT * int(meta["horizon"]):
        raise ValueError(f"{p}: a network of {net.n_in} -> {net.n_out}, expected {N_FEATURES} -> "
                         f"{N_OUT} x horizon {meta['horizon']}")
    return net, meta


def learned_policy(robot: str, variant: str = "learned", position_scale: float = 0.05,
                   failures: FailureModes = FailureModes(), seed: int = 0,
                   path: Optional[str | Path] = None) -> "LearnedPolicy":
    """The learned stand-in of ``variant``: a :class:`LearnedChunkPolicy` for "learned_chunk",
    else a :class:`LearnedPolicy` (arguments as :class:`LearnedPolicy`'s)."""
    cls = LearnedChunkPolicy if variant == "learned_chunk" else LearnedPolicy
    return cls(robot, variant, position_scale, failures, seed, path)


class LearnedPolicy:
    """The learned stand-in behind the stand-in policy interface (``reset``, ``act``, ``done``,
    ``label``), single step or chunked (see the module docstring; :func:`learned_policy` makes
    the right class of a variant).

    ``act`` returns one action per policy step (the chunked variant: the due step of its current
    chunk, inferring again every ``execute`` steps); :class:`LearnedChunkPolicy` adds the chunk
    interface.

    Args:
        robot: "piper" or "panda".
        variant: "learned" or "learned_chunk".
        position_scale: Metres per action unit the caller's corrector uses; must be the trained one.
        failures: Injected failures, added to the output in XY (the expert's streams).
        seed: Seed of the failures' streams.
        path: Weights file (default: the committed one).
    """

    def __init__(self, robot: str, variant: str = "learned", position_scale: float = 0.05,
                 failures: FailureModes = FailureModes(), seed: int = 0, path: Optional[str | Path] = None):
        self.net, self.meta = load(robot, variant, path)
        trained = float(self.meta["position_scale"])
        if not np.isclose(position_scale, trained):
            raise ValueError(f"learned policy {robot}/{variant}: trained at position_scale {trained} m/unit, "
                             f"the corrector uses {position_scale}")
        self.robot, self.variant, self.failures = robot, variant, failures
        self.horizon = int(self.meta["horizon"])
        self.execute = int(self.meta["execute"])
        # The error streams are the expert's own (ScriptedExpert), so that step t carries the same
        # noise and error-model draws as the expert's step t: paired by seed across policies too.
        self._errors_of = ScriptedExpert(position_scale, failures, seed=seed)
        self.scale = float(position_scale)
        self.reset(seed)

    @property
    def label(self) -> str:
        f = self.failures.label
        return self.variant if f == "expert" else f"{self.variant}+{f}"

    @property
    def done(self) -> bool:
        """A learned policy has no notion of being done: the episode ends by the scene's verdict."""
        return False

    def reset(self, seed: Optional[int] = None) -> None:
        if seed is not None:
            self.seed = int(seed)
        self._errors_of.reset(self.seed)
        self.gripper, self.grip_steps = -1.0, GRIP_STEPS_CAP  # open, for long: the start of an episode
        self._chunk: Optional[np.ndarray] = None
        self._k = 0  # steps of the current chunk emitted
        self._states: Optional[list] = None  # act_chunk: the policy's state before each step of its chunk
        self.t = 0
        self.last_errors: dict = {}

    def observe(self, tcp, object_position, target_position) -> np.ndarray:
        return features(tcp, object_position, target_position, self.gripper, self.grip_steps)

    def infer(self, tcp, object_position, target_position) -> np.ndarray:
        """The network's chunk (horizon, 7) for the observation, before failures (rotation 0,
        position clipped to [-1, 1], gripper snapped to -1 / +1)."""
        y = self.net(self.observe(tcp, object_position, target_position)).reshape(self.horizon, N_OUT)
        a = np.zeros((self.horizon, 7))
        a[:, :3] = np.clip(y[:, :3], -1.0, 1.0)
        a[:, 6] = np.where(y[:, 3] >= 0.0, 1.0, -1.0)
        return a

    def _emit(self, a: np.ndarray) -> np.ndarray:
        """One step of the plan as executed: the failures added (the expert's streams, step t),
        the gripper history advanced."""
        a = a.copy()
        ex = self._errors_of
        errors = {"noise": self.failures.noise * ex.rng.standard_normal(2)} if self.failures.noise else {}
        # mode_switch's detour is perpendicular to the way ahead: here the policy's own heading,
        # as the expert's distance to its waypoint (its action is gain x that way).
        errors.update(ex._errors(self.scale * a[:3] / ex.gain))
        ex.t += 1
        for e in errors.values():
            a[:2] += e
        np.clip(a[:3], -1.0, 1.0, out=a[:3])
        self.last_errors = errors
        if a[6] != self.gripper:
            self.gripper, self.grip_steps = float(a[6]), 0
        self.grip_steps += 1
        self.t += 1
        return a

    def act(self, tcp, object_position, target_position) -> np.ndarray:
        """One policy step (7,) in policy units."""
        if self._chunk is None or self._k >= min(self.execute, self.horizon):
            self._chunk, self._k = self.infer(tcp, object_position, target_position), 0
        a = self._emit(self._chunk[self._k])
        self._k += 1
        return a



class LearnedChunkPolicy(LearnedPolicy):
    """The chunked variant (``learned_chunk``): :class:`LearnedPolicy` with the chunk interface
    (``act_chunk``, ``chunk``). Only this one has it: the lockstep harness runs a policy with
    ``act_chunk`` as a chunk policy, the single-step clone through ``act``."""

    def act_chunk(self, tcp, object_position, target_position, steps_since: int) -> np.ndarray:
        """A new chunk (horizon, 7), failures included (the lockstep harness's chunk policy
        interface). ``steps_since``: policy steps since the previous chunk's observation; that
        many of its steps have come due, and the policy's clock, gripper history and error
        streams continue from there (the rest, replaced, happened only on paper). Step i of a
        chunk carries the error draws of its time, so the executed steps are those :meth:`act`
        would have emitted."""
        if self._states is not None:
            self._restore(self._states[min(max(int(steps_since), 0), len(self._states) - 1)])
        plan = self.infer(tcp, object_position, target_position)
        states = [self._snapshot()]
        rows = []
        for row in plan:
            rows.append(self._emit(row))
            states.append(self._snapshot())
        self._states = states
        self._chunk, self._k = plan, self.horizon
        return np.stack(rows)

    def chunk(self, tcp, object_position, target_position, every: Optional[int] = None) -> np.ndarray:
        """:meth:`act_chunk` every ``every`` steps (default ``execute``: the next chunk replaces
        all but the first ``every`` steps of this one; the stand-in node's schedule is its
        ``replan_every``, :data:`REPLAN_EVERY`)."""
        return self.act_chunk(tcp, object_position, target_position, self.execute if every is None else every)

    def _snapshot(self) -> tuple:
        return copy.deepcopy(self._errors_of), self.gripper, self.grip_steps, self.t

    def _restore(self, state: tuple) -> None:
        errors, self.gripper, self.grip_steps, self.t = state
        self._errors_of = copy.deepcopy(errors)
