"""Metric formulas on trajectories whose values are known in closed form."""

import numpy as np
import pytest

from actionground_ros.core import EpisodeMetrics, efficiency, precision, stability, success
from actionground_ros.core.metrics import cumulative_jerk

DT = 0.05


def test_constant_velocity_and_acceleration_have_zero_jerk():
    t = np.arange(0, 2, DT)[:, None]
    assert cumulative_jerk(t * [0.1, 0.0, 0.0], DT) == pytest.approx(0.0, abs=1e-9)
    assert cumulative_jerk(0.5 * t ** 2 * [0.0, 0.2, 0.0], DT) == pytest.approx(0.0, abs=1e-6)
    assert stability(t * [0.1, 0.0, 0.0], DT) == pytest.approx(1.0, abs=1e-9)


def test_cubic_has_the_known_jerk():
    # p(t) = k t^3 on one axis: jerk 6k everywhere, so J = 6k * (T - 3 dt) for T samples.
    k = 0.4
    t = np.arange(0, 2, DT)
    p = np.zeros((t.size, 3))
    p[:, 2] = k * t ** 3
    expected = 6 * k * (t.size - 3) * DT
    assert cumulative_jerk(p, DT) == pytest.approx(expected, rel=1e-9)
    assert stability(p, DT, jerk_reference=2 * expected) == pytest.approx(0.5)
    assert stability(p, DT, jerk_reference=expected / 2) == 0.0  # clipped at 0


def test_noise_lowers_stability():
    rng = np.random.default_rng(0)
    t = np.arange(0, 3, DT)[:, None]
    smooth = t * [0.05, 0.02, 0.0]
    noisy = smooth + rng.normal(0, 0.002, smooth.shape)
    assert stability(noisy, DT) < stability(smooth, DT)


def test_precision_success_efficiency():
    tgt = np.array([0.4, 0.1, 0.75])
    assert precision(tgt, tgt) == 1.0
    assert precision(tgt + (0.025, 0, 0), tgt) == pytest.approx(0.5)
    assert precision(tgt + (0.0, 0.2, 0), tgt) == 0.0
    assert success(tgt + (0.01, 0.01, 0.01), tgt)
    assert not success(tgt + (0.06, 0, 0), tgt)  # beside the target
    assert not success(tgt + (0, 0, 0.2), tgt)  # still above it (held)
    assert efficiency(25, 100, True) == 0.75
    assert efficiency(25, 100, False) == 0.0


def test_episode_metrics_bundle():
    t = np.arange(0, 1, DT)[:, None]
    m = EpisodeMetrics.from_episode(t * [0.1, 0, 0], DT, np.array([0.4, 0.1, 0.75]),
                                    np.array([0.4, 0.1, 0.75]), steps=20, max_steps=80)
    assert m.success and m.precision == 1.0 and m.efficiency == 0.75
    assert m.stability == pytest.approx(1.0, abs=1e-9)
