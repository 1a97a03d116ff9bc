"""actionground_ros.sim.report: summary statistics, table, PNG plots, JSON, on synthetic
episode logs with known numbers."""

import json
import math
import statistics
import struct
import subprocess
import sys

import numpy as np
import pytest

from actionground_ros.sim.episode import EpisodeLog
from actionground_ros.sim.report import (PHASE_NAMES, PLOTS, format_table, jerk_series, mean_ci95,
                                         summarize, t_quantile_975, write_plots, write_summary_json)

DT = 0.05  # policy period [s]
R, OMEGA, VZ = 0.1, 2.0, 0.02  # helix radius [m], angular rate [rad/s], climb [m/s]


def helix_log(mode="actionground_el", steps=60, success=True, metrics=None, overhead=None,
              residual="finite", seed=0) -> EpisodeLog:
    """A helix TCP path x = R cos(w t), y = R sin(w t), z = 0.1 + vz t; phases 0..3 in
    equal blocks; raw goals offset in +y, refined goals in -y."""
    t = np.arange(steps) * DT
    tcp = np.stack([R * np.cos(OMEGA * t), R * np.sin(OMEGA * t), 0.1 + VZ * t], axis=1)
    raw = np.zeros((steps, 7))
    raw[:, 0] = 0.01
    ref = raw * 0.9
    phase = np.minimum(np.arange(steps) * 4 // max(steps, 1), 3).astype(int)
    if residual == "finite":
        res = 1.0 + 0.1 * np.sin(t)
    elif residual == "nan":
        res = np.full(steps, np.nan)
    else:  # partly computed
        res = np.where(np.arange(steps) % 2 == 0, 2.0, np.nan)
    obj = np.tile([0.3, 0.0, 0.02], (steps, 1))
    obj[steps // 2:] = tcp[steps // 2:] - [0, 0, 0.05]
    return EpisodeLog(
        robot="piper", mode=mode, layout=0, seed=seed, policy="expert", policy_period=DT,
        t=t, raw_action=raw, refined_action=ref, tcp=tcp,
        tcp_raw_goal=tcp + [0.0, 0.01, 0.0], tcp_refined_goal=tcp - [0.0, 0.01, 0.0],
        phase=phase, residual_norm=res,
        overhead_us=np.full(steps, 10.0) if overhead is None else np.asarray(overhead, dtype=float),
        object_position=obj, target_position=np.array([0.0, 0.3, 0.0]), success=success,
        steps=steps, completed_step=steps - 5 if success else None,
        metrics=dict(metrics or {"success": float(success), "stability": 0.9, "precision": 0.8,
                                 "efficiency": 0.7}))


# --------------------------------------------------------------------- statistics

T975_DF3 = 3.182446305284263  # Student t, 97.5 % quantile, 3 degrees of freedom (t tables)


def test_t_quantile_matches_tables_and_normal_limit():
    assert t_quantile_975(3) == pytest.approx(T975_DF3, abs=1e-6)
    assert t_quantile_975(1) == pytest.approx(12.706205, abs=1e-6)
    assert t_quantile_975(10) == pytest.approx(2.228139, abs=1e-6)
    assert t_quantile_975(30) == pytest.approx(2.042272, abs=1e-6)
    assert t_quantile_975(40) == pytest.approx(2.021075, abs=1e-5)   # expansion branch
    assert t_quantile_975(120) == pytest.approx(1.979930, abs=1e-5)
    assert t_quantile_975(10 ** 6) == pytest.approx(1.959964, abs=1e-5)
    assert math.isnan(t_quantile_975(0))
    # decreasing in df
    q = [t_quantile_975(d) for d in range(1, 80)]
    assert all(a > b for a, b in zip(q, q[1:]))


def test_mean_ci95_edge_cases():
    assert mean_ci95([]) [2] == 0 and math.isnan(mean_ci95([])[0])
    m, h, n = mean_ci95([0.4])
    assert (m, n) == (0.4, 1) and math.isnan(h)
    m, h, n = mean_ci95([1.0, float("nan"), 0.0])  # NaN dropped
    assert (m, n) == (0.5, 2)
    assert h == pytest.approx(12.706205 * statistics.stdev([1.0, 0.0]) / math.sqrt(2), rel=1e-6)
    m, h, n = mean_ci95([0.7, 0.7, 0.7])
    assert (m, n) == (pytest.approx(0.7), 3) and h == pytest.approx(0.0, abs=1e-12)


def _batch():
    """4 baseline episodes (successes 1, 0, 1, 1) interleaved with 2 actionground_el ones;
    baseline overheads 1..100 us spread over the 4 episodes."""
    oh = np.arange(1.0, 101.0).reshape(4, 25)
    succ = [1, 0, 1, 1]
    stab = [0.5, 0.6, 0.7, 0.8]
    logs = []
    for i in range(4):
        logs.append(helix_log("baseline", steps=25, success=bool(succ[i]), overhead=oh[i], residual="nan",
                              metrics={"success": succ[i], "stability": stab[i], "precision": 0.5,
                                       "efficiency": 0.25 * i}, seed=i))
        if i in (0, 2):
            logs.append(helix_log("actionground_el", steps=25, success=True, overhead=np.full(25, 30.0),
                                  metrics={"success": True, "stability": 0.95, "precision": 0.9,
                                           "efficiency": 0.8}, seed=i))
    return logs


def test_summarize_known_numbers():
    rows = summarize(_batch())
    assert [r["mode"] for r in rows] == ["baseline", "actionground_el"]  # first appearance
    b, el = rows
    assert b["n"] == 4 and el["n"] == 2
    # success [1, 0, 1, 1]: mean 0.75, s = 0.5, CI = t(0.975, 3) * s / sqrt(4)
    s = statistics.stdev([1, 0, 1, 1])
    assert s == pytest.approx(0.5)
    assert b["success_mean"] == pytest.approx(0.75)
    assert b["success_ci95"] == pytest.approx(T975_DF3 * s / 2.0, rel=1e-6)
    assert b["success_n"] == 4
    assert b["stability_mean"] == pytest.approx(0.65)
    assert b["stability_ci95"] == pytest.approx(T975_DF3 * statistics.stdev([0.5, 0.6, 0.7, 0.8]) / 2.0,
                                                rel=1e-6)
    assert b["precision_mean"] == pytest.approx(0.5) and b["precision_ci95"] == pytest.approx(0.0)
    assert b["efficiency_mean"] == pytest.approx(0.375)
    # overhead over all 100 baseline steps (1..100 us), linear interpolation
    assert b["overhead_steps"] == 100
    assert b["overhead_p50_us"] == pytest.approx(50.5)
    assert b["overhead_p99_us"] == pytest.approx(99.01)
    # identical episodes: zero-width interval
    assert el["success_mean"] == 1.0 and el["success_ci95"] == 0.0
    assert el["overhead_p50_us"] == el["overhead_p99_us"] == 30.0
    assert b["robots"] == ["piper"]


def test_summarize_missing_metric_and_single_episode():
    log = helix_log("temporal", metrics={"stability": 0.5}, success=True, overhead=[np.nan] * 60)
    (row,) = summarize([log])
    assert row["success_mean"] == 1.0 and math.isnan(row["success_ci95"])  # falls back to log.success
    assert row["precision_n"] == 0 and math.isnan(row["precision_mean"])
    assert math.isnan(row["overhead_p50_us"]) and row["overhead_steps"] == 0
    table = format_table([row])
    assert "n/a" in table and "temporal" in table
    assert summarize([]) == []


def test_format_table_one_row_per_mode_with_values():
    rows = summarize(_batch())
    table = format_table(rows)
    lines = table.splitlines()
    assert len(lines) == 2 + len(rows)
    header = lines[0]
    for col in ("mode", "n", "success", "stability", "precision", "efficiency", "overhead p50/p99 [us]"):
        assert col in header
    base = next(line for line in lines if line.startswith("baseline"))
    cells = [c.strip() for c in base.split("|")]
    ci = T975_DF3 * 0.5 / 2
    assert cells[1] == "4"
    assert cells[2] == f"0.75 ±{ci:.2f}"
    assert cells[3].startswith("0.65 ±")
    assert cells[6] == "50.5/99.0"
    el = next(line for line in lines if line.startswith("actionground_el"))
    assert "1.00 ±0.00" in el and "30.0/30.0" in el
    # fixed width: every line as long as the header
    assert len({len(line) for line in lines}) == 1


# --------------------------------------------------------------------- jerk


def test_jerk_of_a_helix_is_the_discrete_constant():
    log = helix_log(steps=40)
    j, cum = jerk_series(log.tcp, DT)
    # third difference of R e^{i w k dt}: |(e^{i w dt} - 1)^3| R / dt^3; z is linear (no jerk)
    expected = R * (2 * math.sin(OMEGA * DT / 2)) ** 3 / DT ** 3
    assert j.shape == (37,)
    np.testing.assert_allclose(j, expected, rtol=1e-6)
    assert expected == pytest.approx(R * OMEGA ** 3, rel=2e-3)  # the continuous value R w^3 (1 - (w dt)^2 / 8)
    np.testing.assert_allclose(cum, expected * DT * np.arange(1, 38), rtol=1e-6)
    assert jerk_series(log.tcp[:3], DT)[0].size == 0


def test_jerk_agrees_with_core_metrics():
    pytest.importorskip("pinocchio")  # actionground_ros.core imports it
    from actionground_ros.core.metrics import cumulative_jerk

    log = helix_log(steps=50)
    _, cum = jerk_series(log.tcp, DT)
    assert cum[-1] == pytest.approx(cumulative_jerk(log.tcp, DT), rel=1e-12)


def test_phase_names_match_core():
    pytest.importorskip("pinocchio")
    from actionground_ros.core import Phase

    assert PHASE_NAMES == {int(p): p.name.lower() for p in Phase}


# --------------------------------------------------------------------- plots

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _png_size(path):
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC, f"{path.name} is not a PNG"
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24]), len(data)


def test_write_plots_produces_valid_pngs(tmp_path):
    logs = [helix_log("baseline", residual="nan"), helix_log("temporal", residual="nan"),
            helix_log("actionground", residual="partial"), helix_log("actionground_el"),
            helix_log("baseline", seed=5)]
    paths = write_plots(logs, tmp_path / "plots", dpi=60)
    assert [p.name for p in paths] == list(PLOTS.values())
    for p in paths:
        (w, h), nbytes = _png_size(p)
        assert w > 300 and h > 200
        assert nbytes > 8000, f"{p.name} suspiciously small ({nbytes} B)"
    # one trajectory row per mode (4 modes): taller than a single-mode figure
    single = write_plots([helix_log("baseline")], tmp_path / "single", dpi=60)
    assert _png_size(paths[0])[0][1] > 3 * _png_size(single[0])[0][1]


def test_write_plots_degenerate_episodes_do_not_crash(tmp_path):
    one = helix_log("baseline", steps=1, residual="nan")
    nan_only = helix_log("actionground_el", steps=3, residual="nan")
    empty = EpisodeLog(robot="piper", mode="temporal", layout=0, seed=0, policy="expert", policy_period=DT)
    paths = write_plots([one, nan_only, empty], tmp_path, dpi=40)
    assert len(paths) == 4
    for p in paths:
        _png_size(p)
    assert write_plots([], tmp_path / "none") == []
    # the table and JSON cope with them too
    rows = summarize([one, nan_only, empty])
    assert len(format_table(rows).splitlines()) == 5
    write_summary_json(rows, [one, nan_only, empty], tmp_path / "s.json")


# --------------------------------------------------------------------- JSON


def _strict(name):
    raise ValueError(f"non-standard JSON constant {name}")


def test_write_summary_json(tmp_path):
    logs = _batch() + [helix_log("temporal", steps=1, residual="nan", metrics={"success": 0})]
    rows = summarize(logs)
    path = write_summary_json(rows, logs, tmp_path / "out" / "summary.json")
    doc = json.loads(path.read_text(), parse_constant=_strict)
    assert [r["mode"] for r in doc["summary"]] == ["baseline", "actionground_el", "temporal"]
    assert doc["summary"][0]["success_mean"] == pytest.approx(0.75)
    assert doc["summary"][0]["success_ci95"] == pytest.approx(T975_DF3 * 0.25, rel=1e-6)
    assert doc["summary"][2]["success_ci95"] is None          # NaN -> null
    assert len(doc["episodes"]) == len(logs)
    ep = doc["episodes"][0]
    assert ep["mode"] == "baseline" and ep["label"] == logs[0].label
    assert ep["residual_norm_max"] is None                     # NaN-only residual
    el = next(e for e in doc["episodes"] if e["mode"] == "actionground_el")
    assert el["residual_norm_max"] == pytest.approx(float(np.max(logs[1].residual_norm)))
    assert el["cumulative_jerk"] > 0


def test_import_is_cheap():
    code = ("import sys, actionground_ros.sim.report, actionground_ros.sim.recording; "
            "bad = [m for m in ('matplotlib', 'rosbags', 'rclpy', 'mujoco', 'pinocchio', 'mcap') "
            "if m in sys.modules]; print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
