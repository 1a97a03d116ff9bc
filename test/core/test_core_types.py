"""The core's own vocabulary: which mode runs what (MODE_FEATURES), read by the corrector and
the supervisor alike, and the docs that describe it (issue 22, items 3 and 4)."""

from pathlib import Path

import numpy as np
import pytest

from actionground_ros.core import (MODE_FEATURES, MODES, ActionGroundCorrector, Change, CorrectorConfig,
                                   RobotModel, SceneState)
from actionground_ros.core.config import modes_with
from supervisor_world import OBJECT, TARGET, World

ROOT = Path(__file__).resolve().parents[2]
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


# ---------------------------------------------------------------------- status and reasons
import ast  # noqa: E402
import collections  # noqa: E402

from actionground_ros.core import STATUS_MESSAGES, StepStatus, SupervisorStatus  # noqa: E402
from actionground_ros.core import types as core_types  # noqa: E402
from actionground_ros.core.supervisor import STATUS  # noqa: E402


def test_every_supervisor_status_has_a_level_and_a_message_and_a_docs_row():
    assert set(STATUS) == set(SupervisorStatus)
    assert {s.level for s in SupervisorStatus} == {"ok", "warn", "error"}
    assert SupervisorStatus.FAULT.level == "error" and SupervisorStatus("no_scene") is SupervisorStatus.NO_SCENE
    text = (ROOT / "docs" / "nodes.md").read_text()
    table = text.split("Status codes in `/diagnostics`:")[1].split("\n\n")[1]
    rows = [line.split("|")[1:3] for line in table.splitlines()[2:]]
    documented = {code.strip(" `"): level.strip().lower() for codes, level in rows for code in codes.split("/")}
    assert documented == {s.value: s.level for s in SupervisorStatus}


def _counted(path) -> dict:
    """The reasons a file counts, by counter, from its source: ``rejected`` (actions: a
    ``.rejected[...]`` key, ``reject_input(...)`` / ``_drop_chunk(...)``), ``state``
    (``.state_rejected[...]``) and ``pose`` (``.state_rejected[f"{what}_..."]``, and what
    ``_implausible_pose`` returns). A key that is a variable counts every string the function
    assigns to ``reason`` / ``why``."""
    found = {"rejected": set(), "state": set(), "pose": set()}
    for fn in (n for n in ast.walk(ast.parse(path.read_text())) if isinstance(n, ast.FunctionDef)):
        assigned = set()
        for n in ast.walk(fn):
            if isinstance(n, ast.Assign) and any(isinstance(t, ast.Name) and t.id in ("reason", "why") for t in n.targets):
                assigned |= {c.value for c in ast.walk(n.value) if isinstance(c, ast.Constant) and isinstance(c.value, str)}

        def keys(node):
            if isinstance(node, ast.Constant):
                return {node.value}
            return assigned if isinstance(node, ast.Name) and node.id in ("reason", "why") else set()

        for n in ast.walk(fn):
            if isinstance(n, ast.Subscript) and isinstance(n.value, ast.Attribute):
                if n.value.attr == "rejected":
                    found["rejected"] |= keys(n.slice)
                elif n.value.attr == "state_rejected" and isinstance(n.slice, ast.JoinedStr):
                    parts = n.slice.values
                    if isinstance(parts[-1], ast.Constant):
                        found["pose"].add(parts[-1].value.lstrip("_"))
                    elif isinstance(parts[-1], ast.FormattedValue):
                        found["pose"] |= keys(parts[-1].value)
                elif n.value.attr == "state_rejected":
                    found["state"] |= keys(n.slice)
            elif (isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute)
                  and n.func.attr in ("reject_input", "_drop_chunk") and n.args):
                found["rejected"] |= keys(n.args[0])
            elif fn.name == "_implausible_pose" and isinstance(n, ast.Return) and isinstance(n.value, ast.Constant):
                found["pose"].add(n.value.value)
    for k in found:
        found[k].discard(None)
    return found


def test_every_counted_reason_is_in_its_closed_list_and_every_listed_one_is_counted():
    counted = collections.defaultdict(set)
    # The supervisor and the gates it takes its inputs through (the parts count into its counters).
    core = ROOT / "actionground_ros" / "core"
    for path in (*(core / f"{m}.py" for m in ("supervisor", "action_gate", "joint_gate", "scene_gate")),
                 ROOT / "actionground_ros" / "nodes" / "actionground_node.py"):
        for k, v in _counted(path).items():
            counted[k] |= v
    holds = {s.name.lower() for s in StepStatus if s != StepStatus.OK}  # counted as result.status.name.lower()
    lists = {"rejected": core_types.REJECTION_REASONS, "state": core_types.JOINT_STATE_REJECTION_REASONS,
             "pose": core_types.POSE_REJECTION_REASONS}
    for counter, reasons in lists.items():
        assert len(reasons) == len(set(reasons)), counter
        assert counted[counter] - set(reasons) == set(), f"{counter}: add to core.types"
        assert set(reasons) - set(core_types.INPUT_REASONS) - holds - counted[counter] == set(), \
            f"{counter}: listed, never counted"
    assert len(counted["rejected"]) >= 15 and len(counted["state"]) >= 8 and len(counted["pose"]) >= 6
    assert set(STATUS_MESSAGES) == set(StepStatus) and holds <= set(core_types.REJECTION_REASONS)


def test_every_adapter_error_reason_is_an_input_reason():
    tree = ast.parse((ROOT / "msg_adapters" / "convert.py").read_text())
    reasons = set()
    for n in ast.walk(tree):
        if isinstance(n, ast.Call) and getattr(n.func, "id", None) == "AdapterError" and len(n.args) >= 2:
            assert isinstance(n.args[1], ast.Constant) or getattr(n.args[1], "id", "") == "reason"
            if isinstance(n.args[1], ast.Constant):
                reasons.add(n.args[1].value)
        elif isinstance(n, ast.keyword) and n.arg == "reason" and isinstance(n.value, ast.Constant):
            reasons.add(n.value.value)
        elif isinstance(n, ast.arg) and n.arg == "reason":
            pass
    assert len(reasons) >= 8
    assert reasons - set(core_types.INPUT_REASONS) == set(), "add to core.types.INPUT_REASONS"


def test_the_reason_lists_in_the_docs_are_generated_from_the_code():
    text = (ROOT / "docs" / "nodes.md").read_text()
    block = text.split("<!-- rejection-reasons:start -->\n")[1].split("\n<!-- rejection-reasons:end -->")[0]
    assert block == core_types.reason_markdown(), "regenerate docs/nodes.md's table from core.types.reason_markdown()"


def test_the_reason_check_can_fail(tmp_path):
    f = tmp_path / "s.py"
    f.write_text("def take(self):\n    reason = 'made_up'\n    self.reject_input(reason)\n"
                 "def _implausible_pose(self):\n    return 'floating'\n"
                 "def g(self, what):\n    self.counters.state_rejected[f'{what}_glitch'] += 1\n"
                 "    self.counters.state_rejected['odd'] += 1\n")
    assert _counted(f) == {"rejected": {"made_up"}, "state": {"odd"}, "pose": {"floating", "glitch"}}


def test_the_supervisor_keeps_its_joint_state_as_a_named_tuple():
    w = World("piper")
    w.activate()
    js = w.sup.js
    assert isinstance(js, core_types.ReceivedJointState) and js.received == w.t and js.sample is js[0]
    w.sup._shift_clock(0.5, w.t + 0.5)  # a clock step keeps the type (and moves the receive time)
    assert isinstance(w.sup.js, core_types.ReceivedJointState) and w.sup.js.received == js.received + 0.5


def test_ticks_and_status_return_named_tuples():
    w = World("piper")
    w.activate()
    out = w.sup.take_actions(np.atleast_2d(ACTION), w.t)
    (step,) = out.steps
    assert isinstance(step, core_types.RefinedStep) and step.result.ok
    np.testing.assert_array_equal(step.raw_action, ACTION)
    report = w.sup.status()
    assert isinstance(report, core_types.StatusReport)
    assert report.code == SupervisorStatus.OK and report.level == "ok" and report.message == SupervisorStatus.OK.message
    w.sup.set_fault("test")
    assert w.sup.status().message.endswith(": test") and w.sup.status().level == "error"


def test_watchdog_figures_are_checked_against_their_declared_bounds():
    """A library caller's figures are judged by the bounds the node declares (one declaration):
    every problem at once, a cross-check not repeated for a figure already out of range."""
    from actionground_ros.core import WatchdogConfig
    from actionground_ros.nodes.parameters import NODE_PARAMS

    assert WatchdogConfig().issues(0.05) == []
    declared = {p.name: p for p in NODE_PARAMS}
    assert (declared["action_timeout"].low, declared["action_timeout"].high) == (0.001, 10.0)
    bad = WatchdogConfig(action_timeout=20.0, joint_state_hold_periods=0, static_scene=1,
                         joint_state_fault_timeout=0.0).issues(0.05)
    assert [i.parameter for i in bad] == ["action_timeout", "joint_state_hold_periods",
                                          "joint_state_fault_timeout", "static_scene"], bad
    assert "must be <= 10.0 s" in str(bad[0]) and "true or false" in bad[3].rule
