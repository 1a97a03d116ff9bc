"""Branch A's phase detector on real episodes, against the sim's true phase.

The clean stand-in expert on every layout of both robots, in ``actionground`` (Branch A
acts on what it detects), with the shipped config/<robot>.yaml: per-step agreement of the
detected phase with ``EpisodeStatus.phase`` at least 0.95, and the detected phases run
approach, grasp, transport, place, each once. With XY action noise 0.2 at least 0.90, and
in every successful episode the phases are first entered in that order.
"""

import itertools

import numpy as np
import pytest

pytest.importorskip("mujoco")

from actionground_ros.core import Phase  # noqa: E402
from actionground_ros.core.params import build_from_params, load_params  # noqa: E402
from actionground_ros.paths import config_path  # noqa: E402
from actionground_ros.sim.harness import EpisodeSpec, Harness, phase_metrics  # noqa: E402
from actionground_ros.sim.policies import FailureModes  # noqa: E402

ORDER = [Phase.APPROACH, Phase.GRASP, Phase.TRANSPORT, Phase.PLACE]
#: The clean expert finishes in <= 110 policy steps on every layout; noisy episodes get more.
MAX_STEPS = {"none": 160, "noise=0.2": 220}
MIN_ACCURACY = {"none": 0.95, "noise=0.2": 0.90}


@pytest.fixture(scope="module", params=["piper", "panda"])
def harness(request):
    robot, base, _ = build_from_params(load_params(config_path(f"{request.param}.yaml")))
    return Harness(robot, base)


def runs(phases) -> list[int]:
    return [int(k) for k, _ in itertools.groupby(np.asarray(phases))]


@pytest.mark.parametrize("failures", ["none", "noise=0.2"])
def test_detected_phase_matches_the_true_phase_on_every_layout(harness, failures):
    bad = []
    for layout in range(10):
        log = harness.run(EpisodeSpec("actionground", layout, 0, FailureModes.parse(failures), MAX_STEPS[failures]))
        acc = log.metrics["phase_accuracy"]
        order = runs(log.phase)
        first = sorted(set(order), key=order.index)
        if failures == "none":
            assert log.success, log.label
            assert runs(log.true_phase) == ORDER, (log.label, runs(log.true_phase))
            ok_order = order == ORDER
        else:  # a noisy episode that fails may never lift the cube
            ok_order = first == ORDER or not log.success
        if acc < MIN_ACCURACY[failures] or not ok_order:
            bad.append((log.label, round(acc, 3), order))
        assert len(log.true_phase) == len(log.phase) == log.steps
        assert np.sum(log.metrics["phase_confusion"]) == log.steps
    assert not bad, bad


def test_phase_metrics():
    m = phase_metrics(np.array([0, 1, 1, 2, 3, -1]), np.array([0, 1, 2, 2, 3, 3]))
    assert m["phase_accuracy"] == pytest.approx(4 / 5)
    conf = np.array(m["phase_confusion"])
    assert conf.sum() == 5 and conf[2, 1] == 1 and np.trace(conf) == 4
    assert np.isnan(phase_metrics(np.zeros(0), np.zeros(0))["phase_accuracy"])


def test_true_phase_of_a_resting_cube(harness):
    sim = harness.sim
    sim.reset(3, 0)  # the cube on a box, the TCP far from it
    st = sim.status()
    assert st.phase == Phase.APPROACH and not st.grasped
