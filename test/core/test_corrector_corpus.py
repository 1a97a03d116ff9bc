"""The corrector's results on a recorded corpus: what a change meant to be only faster must
leave unchanged (issue 21).

The corpus is the stage-split check's (commits 0110c14, 8760322), kept: both robots, every
mode and variant (gated, lambda and constant weights, iterated IK, smoothing on another mode,
lift_reference grasp, a local-level one-stage smoother, a tight workspace, the ee_delta and
joint_absolute interfaces), a stream of inputs with NaN actions, missing effort, missing qd
(estimated from scene.time), missing scene, prepare() for the step's own and for another
configuration, and a reconfiguration mid-stream. The inputs are generated here from fixed
seeds (open loop: a random walk of q, so a changed result cannot change the inputs); the
outputs of every step (refined action, joint and gripper target, status, phase, change bits,
the action as read, a_A, a_phys, weights, residual and its norms, distances, end-effector position) were recorded
from the code before the optimisation of issue 21 into ``test/support/data/corrector_corpus.npz``.

The check: every value equal within 1e-12 (relative to its magnitude, at least 1e-12
absolute), the discrete ones (status, phase, change bits, which values are None) exactly;
with ``AG_CORPUS_EXACT=1`` every value bit for bit.
Re-record only for a change that is meant to change results, and say so in the commit:

    PYTHONPATH=$PWD .venv/bin/python test/core/test_corrector_corpus.py --record
"""

from __future__ import annotations

import math
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))

from actionground_ros.core import (ActionGroundCorrector, CorrectorConfig, DynamicsOracle,  # noqa: E402
                                   RobotModel, SceneState)

CORPUS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "support", "data", "corrector_corpus.npz")
STEPS = 90
#: AG_CORPUS_EXACT=1: bit for bit (what a change that keeps every operation must give).
TOL = 0.0 if os.environ.get("AG_CORPUS_EXACT") == "1" else 1e-12

#: (label, config, reconfiguration at step STEPS // 2 or None). Every mode, then the variants.
CASES = [
    ("baseline", {"mode": "baseline"}, None),
    ("temporal", {"mode": "temporal"}, None),
    ("actionground", {"mode": "actionground"}, None),
    ("actionground_el", {"mode": "actionground_el"}, None),
    ("actionground_adaptive", {"mode": "actionground_adaptive"}, None),
    ("el_gated", {"mode": "actionground_el", "blend.gated": True}, None),
    ("el_lambda", {"mode": "actionground_el", "blend.weighting": "lambda"}, None),
    ("el_constant", {"mode": "actionground_el", "blend.weighting": "constant"}, None),
    ("el_iterated", {"mode": "actionground_el", "execution.ik_iterations": 3}, None),
    ("ag_smoothing_iterated", {"mode": "actionground", "smoothing.enabled": True,
                               "execution.ik_iterations": 3}, None),
    ("adaptive_grasp", {"mode": "actionground_adaptive", "phase.lift_reference": "grasp"}, None),
    ("adaptive_local_level", {"mode": "actionground_adaptive", "smoothing.slope_noise": 0.0,
                              "smoothing.stages": 1, "smoothing.window": 8}, None),
    ("el_tight_workspace", {"mode": "actionground_el", "workspace.box_max": (0.3, 0.3, 0.25),
                            "workspace.box_min": (-0.3, -0.3, 0.05)}, None),
    ("el_ee_delta", {"mode": "actionground_el", "action.interface": "ee_delta"}, None),
    ("adaptive_joint_absolute", {"mode": "actionground_adaptive", "action.interface": "joint_absolute"}, None),
    ("baseline_joint_absolute", {"mode": "baseline", "action.interface": "joint_absolute"}, None),
    ("reconfigure", {"mode": "actionground_el"},
     {"mode": "actionground_adaptive", "execution.ik_damping": 0.05, "blend.weighting": "lambda"}),
    ("reconfigure_smoother", {"mode": "actionground_adaptive"},
     {"mode": "actionground_adaptive", "smoothing.process_noise": 0.01, "execution.max_joint_step": 0.05}),
]
ROBOT_NAMES = ("piper", "panda")

_ROBOTS: dict = {}


def _robot(name: str) -> RobotModel:
    if name not in _ROBOTS:
        _ROBOTS[name] = RobotModel.builtin(name)
    return _ROBOTS[name]


def _events(robot: RobotModel, cfg: dict, seed: int):
    """The case's input stream: ("step", action, scene, prepare) tuples, prepare None, the
    step's q, or another q."""
    rng = np.random.default_rng(seed)
    env = robot.envelope()
    n = robot.n_arm
    oracle = DynamicsOracle(robot)
    q = 0.5 * (env.lower + env.upper) + rng.uniform(-0.2, 0.2, n) * (env.upper - env.lower)
    interface = cfg.get("action.interface", "ee_delta_normalized")
    intent = rng.uniform(-0.6, 0.6, 6)
    out = []
    for k in range(STEPS):
        q = np.clip(q + rng.normal(0.0, 0.03, n), env.lower, env.upper)
        q_full = robot.neutral_q()
        q_full[robot.arm_q_index] = q
        p = np.array(oracle.fk(q_full).translation)
        # The scene's phases in turn: object far (approach), at the hand (grasp), at the hand and
        # lifted (transport), lifted with the target below the hand (place).
        seg = (k // 12) % 4
        obj = p + np.array([0.15, -0.1, 0.0]) if seg == 0 else p + rng.uniform(-0.02, 0.02, 3)
        obj[2] = 0.0 if seg < 2 else 0.05
        tgt = p + rng.uniform(-0.03, 0.03, 3) if seg == 3 else np.array([0.3, 0.2, 0.0])
        tgt[2] = 0.0
        if k % 15 == 0:
            intent = rng.uniform(-0.6, 0.6, 6)
        if k % 30 < 10:  # clean P-controller-like steps (structure for the smoother)
            noise = 0.0
            a6 = intent * 0.6 ** (k % 10)
        else:
            noise = 0.25
            a6 = intent
        g = 1.0 if seg in (1, 2) else -1.0
        a = np.concatenate([a6 + rng.normal(0.0, noise, 6), [g]])
        if interface == "joint_absolute":
            a = np.concatenate([q + 0.1 * a6[:1].repeat(n) + rng.normal(0.0, 0.05 * (noise > 0), n), [g]])
        elif interface == "ee_delta":
            a[:3] *= 0.05
            a[3:6] *= 0.5
        if k % 23 == 7:
            a[k % 6] = math.nan
        scene = SceneState(q=q.copy(), qd=rng.uniform(-0.5, 0.5, n), effort=rng.uniform(-3, 3, n),
                           object_position=obj, target_position=tgt, table_height=0.0, time=0.05 * k)
        if k % 11 == 3:
            scene.effort = None
        if k % 13 == 5:
            scene.qd = None
        if k % 17 == 9:
            scene.object_position = scene.target_position = None
        if k % 19 == 4:
            scene.q = np.full(n, math.nan)
        if k % 5 == 1:
            prep = q.copy()
        elif k % 7 == 2:
            prep = q + 0.01
        else:
            prep = None
        out.append((a, scene, prep))
    return out


def _flat(result, n_arm: int) -> np.ndarray:
    """One step's result as a fixed-width row (NaN for None)."""
    def vec(v, size):
        return np.full(size, math.nan) if v is None else np.asarray(v, dtype=float).reshape(size)

    def num(v):
        return math.nan if v is None else float(v)

    row = [vec(result.action, 7), vec(result.joint_target, n_arm), [num(result.gripper_target)],
           [float(int(result.status))]]
    d = result.diagnostics
    width = 3 + 7 + 7 + 7 + 7 + n_arm + 4 + 3
    if d is None:
        row.append(np.full(width, math.nan))
    else:
        row.append([float(int(d.phase)), float(int(d.changes)), 0.0])
        row += [vec(d.raw_action, 7), vec(d.branch_a, 7), vec(d.physics_action, 7), vec(d.weights, 7),
                vec(d.residual, n_arm), [num(d.residual_norm), num(d.work_energy_residual), num(d.d_object_xy),
                                         num(d.d_target_xy)], vec(d.ee_position, 3)]
    return np.concatenate([np.asarray(r, dtype=float) for r in row])


def run_case(robot_name: str, label: str, cfg: dict, reconf) -> np.ndarray:
    """The rows of one case (STEPS, width)."""
    robot = _robot(robot_name)
    c = ActionGroundCorrector(robot, CorrectorConfig.from_dict(cfg))
    seed = (ROBOT_NAMES.index(robot_name) * 1000 + [k for k, _, _ in CASES].index(label))
    rows = []
    for k, (a, scene, prep) in enumerate(_events(robot, cfg, seed)):
        if reconf is not None and k == STEPS // 2:
            c.configure(CorrectorConfig.from_dict({**cfg, **reconf}))
        if prep is not None:
            c.prepare(prep)
        rows.append(_flat(c.step(a, scene), robot.n_arm))
    return np.array(rows)


def _key(robot_name: str, label: str) -> str:
    return f"{robot_name}/{label}"


def record(path: str = CORPUS) -> None:
    os.makedirs(os.path.dirname(path), exist_ok=True)
    data = {_key(r, label): run_case(r, label, cfg, reconf) for r in ROBOT_NAMES for label, cfg, reconf in CASES}
    np.savez_compressed(path, **data)
    print(f"recorded {sum(v.shape[0] for v in data.values())} steps in {len(data)} cases to {path}")


# Discrete columns (status, phase, changes) are compared exactly through the same tolerance:
# they are small integers, so any difference exceeds it.
def _differences(got: np.ndarray, want: np.ndarray) -> np.ndarray:
    both_nan = np.isnan(got) & np.isnan(want)
    diff = np.abs(got - want)
    bad = ~both_nan & ~(diff <= TOL * np.maximum(1.0, np.abs(want)))
    return np.argwhere(bad)


@pytest.fixture(scope="module")
def corpus():
    with np.load(CORPUS) as f:
        return {k: f[k] for k in f.files}


@pytest.mark.parametrize("robot_name", ROBOT_NAMES)
@pytest.mark.parametrize("label,cfg,reconf", CASES, ids=[c[0] for c in CASES])
def test_results_equal_the_recorded_corpus(corpus, robot_name, label, cfg, reconf):
    want = corpus[_key(robot_name, label)]
    got = run_case(robot_name, label, cfg, reconf)
    assert got.shape == want.shape
    bad = _differences(got, want)
    assert bad.size == 0, (f"{len(bad)} values differ; first at step {bad[0][0]}, column {bad[0][1]}: "
                           f"{got[tuple(bad[0])]!r} vs recorded {want[tuple(bad[0])]!r}")


def test_the_corpus_covers_every_mode_holds_and_changes(corpus):
    """The corpus exercises what it claims: every status, phase and many change bits occur."""
    seen_status, seen_phase, changes = set(), set(), 0
    for key, v in corpus.items():
        n_arm = _robot(key.split("/")[0]).n_arm
        seen_status |= set(v[:, 7 + n_arm + 1].astype(int).tolist())
        ph = v[:, 7 + n_arm + 2]
        seen_phase |= set(ph[~np.isnan(ph)].astype(int).tolist())
        ch = v[:, 7 + n_arm + 3]
        for c in ch[~np.isnan(ch)].astype(int).tolist():
            changes |= c
    assert {0, 1, 2} <= seen_status
    assert seen_phase == {0, 1, 2, 3}
    assert bin(changes).count("1") >= 12
    assert len(corpus) == len(CASES) * len(ROBOT_NAMES)


if __name__ == "__main__":
    if "--record" in sys.argv:
        record()
    else:
        print(__doc__)
