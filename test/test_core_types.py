"""The core's own vocabulary: which mode runs what (MODE_FEATURES), read by the corrector and
the supervisor alike, and the docs that describe it (issue 22, items 3 and 4)."""

from pathlib import Path

import numpy as np
import pytest

from actionground_ros.core import (MODE_FEATURES, MODES, ActionGroundCorrector, Change, CorrectorConfig,
                                   RobotModel, SceneState)
from actionground_ros.core.config import modes_with
from supervisor_world import OBJECT, TARGET, World

ROOT = Path(__file__).resolve().parents[1]
ACTION = [0.4, 0.6, -0.4, 0.0, 0.0, 0.0, -1.0]


def test_every_mode_has_one_row():
    assert tuple(MODE_FEATURES) == MODES and len(MODES) == 5
    assert modes_with("branch_a") == ("actionground", "actionground_el", "actionground_adaptive")
    assert modes_with("branch_b") == ("actionground_el", "actionground_adaptive")


@pytest.mark.parametrize("mode", MODES)
def test_status_no_scene_exactly_in_the_modes_with_branch_a(mode):
    """Without scene poses a mode that runs Branch A reports no_scene, every other one ok
    (actionground_adaptive runs Branch A: it used to say ok)."""
    w = World("piper", params={"mode": mode})
    w.sup.object_position = w.sup.target_position = None
    w.activate()
    w.run(60, action=ACTION, every=10)
    assert w.sup.counters.executed > 0 and w.sup.scene_source == "none"
    assert w.sup.status_code() == ("no_scene" if MODE_FEATURES[mode].branch_a else "ok")
    assert w.checker.violations == [] and w.sup.counters.balanced()


@pytest.fixture(scope="module")
def piper():
    return RobotModel.piper()


@pytest.mark.parametrize("mode", MODES)
def test_the_corrector_runs_what_the_table_says(piper, mode):
    """Branch A: the approach veto opens a premature grasp in its proposal a_A (the object is
    far from the hand);
    Branch B: the inertia weights exist; temporal EMA and goal smoothing: their change bits."""
    features = MODE_FEATURES[mode]
    corrector = ActionGroundCorrector(piper, CorrectorConfig(mode=mode))
    q = np.concatenate([np.array([0.0, 1.3, -0.9, 0.0, 1.0, 0.0]), [0.02, -0.02]])
    scene = SceneState(q=q, qd=np.zeros(8), effort=np.zeros(8), object_position=OBJECT,
                       target_position=TARGET)
    changes, weights, vetoed = 0, [], []
    rng = np.random.default_rng(0)
    for k in range(12):
        grasp = [0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]  # closing the gripper far from the object
        noisy = np.array(grasp) + np.r_[0.05 * rng.standard_normal(6), 0.0]
        scene.time = 0.05 * k
        r = corrector.step(noisy, scene)
        assert r.ok, r.message
        changes |= r.diagnostics.changes
        weights.append(r.diagnostics.weights)
        vetoed.append(r.diagnostics.branch_a[6] == -1.0)  # Branch A's proposal: gripper open
    assert all(vetoed) == features.branch_a and any(vetoed) == features.branch_a
    assert all(w is not None for w in weights) == features.branch_b
    assert all(w is None for w in weights) == (not features.branch_b)
    assert bool(changes & Change.TEMPORAL_EMA) == features.temporal_ema
    assert bool(changes & Change.GOAL_SMOOTHED) == features.goal_smoothing


def test_the_status_table_in_the_docs_names_the_modes_with_branch_a():
    row = next(line for line in (ROOT / "docs" / "nodes.md").read_text().splitlines()
               if line.startswith("| `no_scene` |"))
    named = tuple(m for m in MODES if f"`{m}`" in row)
    assert named == modes_with("branch_a"), row
