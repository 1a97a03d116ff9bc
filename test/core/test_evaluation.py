"""The evaluation (actionground_ros.evaluation): statistics, protocol files, the runner
(process pool, resume, Ray) and the report, on real episodes of the MuJoCo scene."""

import io
import json
import math
from pathlib import Path

import numpy as np
import pytest

from actionground_ros.evaluation import protocols, report, runner, stats
from actionground_ros.evaluation.__main__ import main as evaluate_main

ROOT = Path(__file__).resolve().parents[2]
SMOKE = ROOT / "config" / "evaluation_smoke.yaml"


# ------------------------------------------------------------------ statistics
def test_wilson_matches_the_closed_form():
    iv = stats.wilson([1] * 8 + [0] * 2)
    z = 1.959963984540054
    n, p = 10, 0.8
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    assert iv.value == 0.8 and iv.n == 10
    assert iv.low == pytest.approx(centre - half, abs=1e-9) and iv.high == pytest.approx(centre + half, abs=1e-9)
    # 3 of 3 is not certainty: the interval reaches well below 1.
    assert stats.wilson([1, 1, 1]).low < 0.45


def test_t_interval_and_empty_inputs():
    iv = stats.mean_t([1.0, 2.0, 3.0, float("nan")])
    assert iv.n == 3 and iv.value == 2.0
    assert iv.high - iv.value == pytest.approx(4.302653 * 1.0 / math.sqrt(3), rel=1e-5)
    assert math.isnan(stats.mean_t([]).value) and stats.mean_t([]).n == 0
    assert math.isnan(stats.mean_t([5.0]).low)
    assert stats.wilson([]).n == 0


def test_paired_difference_uses_only_shared_cells():
    a = {("c", 1): 1.0, ("c", 2): 1.0, ("c", 3): 0.0, ("c", 9): 5.0}
    b = {("c", 1): 0.0, ("c", 2): 1.0, ("c", 3): 0.0}
    d = stats.paired_difference(a, b)
    assert d.n == 3 and d.value == pytest.approx(1.0 / 3.0)


def test_growth_ratio_recovers_a_known_ratio():
    rng = np.random.default_rng(0)
    cells = range(40)
    b0 = {c: 10.0 + rng.normal(0, 0.5) for c in cells}
    b1 = {c: 30.0 + rng.normal(0, 0.5) for c in cells}   # +200 %
    m0 = {c: 10.0 + rng.normal(0, 0.5) for c in cells}
    m1 = {c: 12.0 + rng.normal(0, 0.5) for c in cells}   # +20 %
    g = stats.growth(b0, b1)
    r = stats.growth_ratio(m0, m1, b0, b1)
    assert g.value == pytest.approx(2.0, abs=0.1) and g.low < g.value < g.high
    assert r.value == pytest.approx(0.1, abs=0.03) and r.low < 0.1 < r.high


def test_point_biserial_sign():
    x = np.r_[np.ones(20), np.zeros(20)] + np.random.default_rng(1).normal(0, 0.3, 40)
    y = np.r_[np.ones(20), np.zeros(20)]
    c = stats.point_biserial(x, y)
    assert c.value > 0.7 and c.low > 0.4


# ------------------------------------------------------------------ protocol files
def test_smoke_file_expands_and_shares_episodes():
    plan = protocols.load(SMOKE)
    keys = [e.key for e in plan.episodes]
    assert len(keys) == len(set(keys))
    noise = plan.protocol("noise_sweep")
    modes = plan.protocol("modes")
    assert noise.failures == ["none", "noise=0.4"]
    # The sweep's clean baseline cells are the modes protocol's: run once.
    shared = {e.key for e in noise.episodes} & {e.key for e in modes.episodes}
    assert shared and len(plan.episodes) == len({e.key for e in noise.episodes} | {e.key for e in modes.episodes})



def test_noise_sweep_keeps_every_other_option_of_its_failure_specs():
    doc = {"variants": {"a": {"mode": "baseline"}},
           "protocols": {"q": {"kind": "noise_sweep", "variants": ["a"], "noise": [0, 0.2], "layouts": "0",
                               "failures": ["placement_bias=0.065:0,coarse_place=0.08",
                                            "drift=0.9:0.2,chunk_offset=0.1:0.01,chunk_size=16,mode_switch=0.2"]}}}
    assert protocols.expand(doc).protocol("q").failures == [
        "placement_bias=0.065:0.0,coarse_place=0.08", "noise=0.2,placement_bias=0.065:0.0,coarse_place=0.08",
        "drift=0.9:0.2,chunk_offset=0.1:0.01,mode_switch=0.2,chunk_size=16",
        "noise=0.2,drift=0.9:0.2,chunk_offset=0.1:0.01,mode_switch=0.2,chunk_size=16"]

def test_protocol_errors_are_all_reported_and_named():
    doc = {"variants": {"a": {"mode": "baseline"}, "b": {}},
           "protocols": {"p": {"kind": "bogus", "variants": ["a", "zzz"], "colour": 1},
                         "q": {"kind": "noise_sweep", "variants": ["a"]}}}
    with pytest.raises(protocols.ProtocolError) as e:
        protocols.expand(doc)
    msg = str(e.value)
    for part in ("variants.b", "kind='bogus'", "'zzz'", "colour", "noise_sweep needs"):
        assert part in msg


def test_per_robot_overrides():
    doc = {"variants": {"g": {"mode": "actionground_el", "blend.gated": True,
                              "per_robot": {"piper": {"blend.residual_eps": 5.7}}}},
           "protocols": {"p": {"variants": ["g"], "robots": ["piper", "panda"], "layouts": "0", "seeds": "0"}}}
    plan = protocols.expand(doc)
    over = {e.robot: dict(e.overrides) for e in plan.episodes}
    assert over["piper"]["blend.residual_eps"] == 5.7 and "blend.residual_eps" not in over["panda"]


# ------------------------------------------------------------------ runner and report
def test_run_episode_row_is_complete_and_json_safe():
    ep = protocols.Episode("scene", "piper", "adaptive", (("mode", "actionground_adaptive"),), 0, 0, "noise=0.2", 40)
    row = runner.run_episode(ep.as_dict())
    json.dumps(row)
    assert row["key"] == ep.key and row["steps"] == 40
    for k in ("success", "precision", "mean_jerk", "cumulative_jerk", "phase_accuracy", "grasped", "wall_s"):
        assert k in row and isinstance(row[k], float)
    assert row["mean_jerk"] == pytest.approx(row["cumulative_jerk"] / (40 * 0.05))
    assert np.isfinite(row["residual_mean"])  # Branch B ran


def test_schedules_expand_into_lockstep_cells_and_leave_direct_keys_alone():
    doc = {"variants": {"baseline": {"mode": "baseline"},
                        "crossfade": {"mode": "baseline", "chunk_seam": "crossfade"}},
           "protocols": {"chunks": {"variants": ["baseline", "crossfade"], "robots": ["piper"], "layouts": "0",
                                    "seeds": "0", "schedules": ["H=16,k=8,latency=0.3", "H=16,k=8"]},
                         "plain": {"variants": ["baseline"], "robots": ["piper"], "layouts": "0", "seeds": "0"}}}
    plan = protocols.expand(doc)
    chunks, plain = plan.protocol("chunks"), plan.protocol("plain")
    assert {e.schedule for e in chunks.episodes} == {"H=16,k=8,m=-1,latency=0.3,jitter=0", "H=16,k=8,m=-1,latency=0,jitter=0"}
    assert len(chunks.episodes) == 4 and len({e.cell for e in chunks.episodes}) == 2  # paired across variants
    (direct,) = plain.episodes
    assert direct.schedule == "" and direct.key == "scene/piper/baseline[mode=baseline]/L0/s0/none/300"
    assert "schedule" not in direct.as_dict()
    ep = chunks.episodes[0]
    assert protocols.Episode.from_dict(ep.as_dict()) == ep and ep.key.endswith("/" + ep.schedule)
    bad = {**doc, "protocols": {"x": {"variants": ["baseline"], "sims": ["libero"], "schedules": ["H=0"]}}}
    with pytest.raises(protocols.ProtocolError, match="horizon=0"):
        protocols.expand(bad)


def test_a_scheduled_episode_runs_the_node_execution_path():
    over = (("chunk_seam", "crossfade"), ("mode", "baseline"))
    ep = protocols.Episode("scene", "piper", "crossfade", over, 0, 0, "chunk_offset=0.2", 40, "H=16,k=8,latency=0.1")
    row = runner.run_episode(ep.as_dict())
    json.dumps(row)
    assert row["schedule"] == ep.schedule and row["steps"] == 40
    assert row["skipped_late"] > 0 and row["seams"] >= 3 and row["idle_time"] == 0.0
    assert np.isfinite(row["seam_jerk"]) and np.isfinite(row["overhead_p50_us"])
    with pytest.raises(ValueError, match="schedules"):
        runner.run_episode(protocols.Episode("scene", "piper", "crossfade", over, 0, 0, "none", 10).as_dict())


def test_evaluate_pool_resume_and_report(tmp_path):
    out = tmp_path / "res"
    assert evaluate_main([str(SMOKE), "--out", str(out), "--workers", "2", "--no-progress"]) == 0
    rows = runner.load_rows(out)
    plan = protocols.load(SMOKE)
    assert sorted(r["key"] for r in rows) == sorted(e.key for e in plan.episodes)
    assert len({r["pid"] for r in rows}) == 2  # both workers ran episodes
    text = (out / "report.md").read_text()
    for part in ("Modes (smoke)", "Noise sweep (smoke)", "Jerk growth", "Speed of the evaluation", "processes:2"):
        assert part in text
    assert (out / "noise_noise_sweep_scene_piper.png").stat().st_size > 10_000
    csv_lines = (out / "episodes.csv").read_text().splitlines()
    assert len(csv_lines) == 1 + len(plan.episodes)
    summary = json.loads((out / "summary.json").read_text())
    assert "modes" in summary["protocols"]
    # Resume: an interrupted run (one row lost, a torn line) redoes only what is missing.
    path = runner.results_path(out, "scene")
    lines = path.read_text().splitlines()
    path.write_text("\n".join(lines[:-1]) + "\n" + lines[-1][: len(lines[-1]) // 2])
    assert len(runner.pending(plan, out)) == 1
    assert evaluate_main([str(SMOKE), "--out", str(out), "--workers", "1", "--no-progress"]) == 0
    assert len(runner.pending(plan, out)) == 0
    runs = [json.loads(x) for x in (out / "runs.jsonl").read_text().splitlines()]
    assert [r["episodes"] for r in runs] == [len(plan.episodes), 1]
    # Same episode, same result: the rerun of the lost one reproduces it.
    redone = [r for r in runner.load_rows(out) if r["key"] == json.loads(lines[-1])["key"]]
    assert redone[-1]["success"] == json.loads(lines[-1])["success"]
    assert redone[-1]["mean_jerk"] == pytest.approx(json.loads(lines[-1])["mean_jerk"], rel=1e-9)


def test_bad_protocol_file_exits_with_the_problem(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("variants: {a: {mode: baseline}}\nprotocols: {p: {variants: [nope]}}\n")
    assert evaluate_main([str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "'nope' is not defined" in capsys.readouterr().err


def test_progress_reports_rate_and_time_left():
    t = [0.0]
    buf = io.StringIO()
    p = runner.Progress(4, stream=buf, clock=lambda: t[0])
    t[0] = 2.0
    line = p.update()
    assert "1/4 episodes" in line and "0.50 ep/s" in line and "left 0m06s" in line


def test_ray_backend_runs_the_same_episodes(tmp_path):
    pytest.importorskip("ray")
    plan = protocols.load(SMOKE, only=["modes"])
    eps = plan.episodes[:2]
    rec = runner.run(eps, tmp_path, ray_address="local", progress=False)
    rows = runner.load_rows(tmp_path)
    assert rec["backend"] == "ray:local" and sorted(r["key"] for r in rows) == sorted(e.key for e in eps)
    local = runner.run_episode(eps[0].as_dict())
    ray_row = next(r for r in rows if r["key"] == eps[0].key)
    assert ray_row["success"] == local["success"] and ray_row["mean_jerk"] == pytest.approx(local["mean_jerk"], rel=1e-9)


def test_an_episode_that_raises_is_reported_not_recorded(tmp_path, capsys):
    good = protocols.Episode("scene", "piper", "b", (("mode", "baseline"),), 0, 0, "none", 20)
    bad = protocols.Episode("scene", "piper", "x", (("mode", "baseline"), ("blend.cap", 7.0)), 0, 0, "none", 20)
    rec = runner.run([bad, good], tmp_path, workers=1, progress=False)
    assert rec["errors"] == 1
    assert [r["key"] for r in runner.load_rows(tmp_path)] == [good.key]
    assert "blend.cap" in capsys.readouterr().err  # the config error names the parameter


def test_intervals_are_clipped_to_the_metric_range():
    iv = stats.mean_t([1.0, 1.0, 0.0, 1.0], bounds=(0.0, 1.0))
    assert 0.0 <= iv.low and iv.high == 1.0
    d = stats.paired_difference({1: 1.0, 2: 1.0, 3: 0.0}, {1: 0.0, 2: 0.0, 3: 0.0}, bounds=(-1.0, 1.0))
    assert d.high <= 1.0 and d.low >= -1.0


def _rewrite(out, change):
    path = runner.results_path(out, "scene")
    rows = [json.loads(x) for x in path.read_text().splitlines()]
    for r in rows:
        change(r)
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))


def test_verify_keeps_reproduced_rows_and_flags_changed_ones(tmp_path):
    out = tmp_path / "res"
    assert evaluate_main([str(SMOKE), "--out", str(out), "--workers", "1", "--no-progress", "--only", "modes"]) == 0
    plan = protocols.load(SMOKE, only=["modes"])
    n = len(plan.episodes)
    # As if an older code wrote them: half the rows faithfully, one with a result that differs.
    _rewrite(out, lambda r: r.update(code="0ld0ld0ld0ld") if r["seed"] == 0 else None)
    text = report.write(plan, runner.load_rows(out), out).read_text()
    assert "more than one code version" in text
    recs = runner.verify(out, ["scene"], per_variant=1)
    assert len(recs) == 1 and recs[0]["old"] == "0ld0ld0ld0ld"
    assert recs[0]["checked"] == 3 and recs[0]["identical"] == 3  # one per variant, all reproduced
    text = report.write(plan, runner.load_rows(out), out, verified=runner.load_verified(out)).read_text()
    assert "more than one code version" not in text
    assert "reproduced exactly" in text and "0ld0ld0ld0ld" in text
    # Every row old but verified under this run's code: the report names this run's code.
    _rewrite(out, lambda r: r.update(code="0ld0ld0ld0ld"))
    runner.verify(out, ["scene"], per_variant=1)
    text = report.write(plan, runner.load_rows(out), out, verified=runner.load_verified(out),
                        current=runner.code_version()).read_text()
    assert f"scene/piper `{runner.code_version()}`" in text and "more than one code version" not in text
    # A row whose stored result is not what the code gives: the check says which field, the warning stays.
    _rewrite(out, lambda r: r.update(code="0ther0ther00", steps=r["steps"] + 1) if r["seed"] == 1 and
             r["variant"] == "baseline" else None)
    recs = runner.verify(out, ["scene"], per_variant=1)
    bad = [r for r in recs if r["old"] == "0ther0ther00"][0]
    assert bad["identical"] == 0 and bad["mismatched"][0]["fields"] == ["steps"]
    text = report.write(plan, runner.load_rows(out), out, verified=runner.load_verified(out)).read_text()
    assert "more than one code version" in text
    assert len(runner.pending(plan, out)) == 0 and len(runner.load_rows(out)) == n
    # A metric added since a row was written is not a difference: rows without it still verify.
    _rewrite(out, lambda r: (r.pop("action_change"), r.update(code="0ld1ld1ld1ld")) if r["seed"] == 0 else None)
    rec = [r for r in runner.verify(out, ["scene"], per_variant=1) if r["old"] == "0ld1ld1ld1ld"][0]
    assert rec["identical"] == rec["checked"] == 3


def test_redo_drops_the_named_variants_and_reruns_them(tmp_path, capsys):
    out = tmp_path / "res"
    assert evaluate_main([str(SMOKE), "--out", str(out), "--workers", "1", "--no-progress", "--only", "modes"]) == 0
    before = {r["key"]: r for r in runner.load_rows(out)}
    assert runner.drop_variants(out, ["actionground_*"]) == 2 * 4  # two variants x 2 seeds x 2 failures
    assert {r["variant"] for r in runner.load_rows(out)} == {"baseline"}
    assert evaluate_main([str(SMOKE), "--out", str(out), "--workers", "1", "--no-progress", "--only", "modes",
                          "--redo", "actionground_el"]) == 0
    assert "dropped 0 rows" in capsys.readouterr().err
    after = {r["key"]: r for r in runner.load_rows(out)}
    assert sorted(after) == sorted(before)
    assert all(runner.same_result(before[k], after[k]) == [] for k in before)


def test_rows_say_what_each_mode_changed_and_the_report_tables_it(tmp_path):
    eps = [protocols.Episode("scene", "piper", v, (("mode", v),), 0, 0, "noise=0.2", 60)
           for v in ("baseline", "actionground_adaptive")]
    runner.run(eps, tmp_path, workers=1, progress=False)
    rows = {r["variant"]: r for r in runner.load_rows(tmp_path)}
    # baseline changes nothing the method does; the adaptive mode smooths every step from the 5th
    # (the first 4 pass unchanged while the noise estimate gathers 3 residuals, and a flag says a
    # stage changed the action: 56 of these 60 steps).
    assert not set(rows["baseline"]["change_rates"]) & {"goal_smoothed", "inertia_blend", "grasp_guidance"}
    assert rows["baseline"]["action_change"] < rows["actionground_adaptive"]["action_change"]
    assert rows["actionground_adaptive"]["change_rates"]["goal_smoothed"] > 0.9
    table = report.changes_table(list(rows.values()), ["baseline", "actionground_adaptive"])
    assert "goal_smoothed" in table and "`actionground_adaptive`" in table
    assert report.changes_table([{k: v for k, v in r.items() if k != "change_rates"} for r in rows.values()],
                                ["baseline"]) == ""


def test_a_noise_sweep_compares_each_variant_with_its_own_reference(tmp_path):
    # The interfaces protocol: adaptive on joint targets is judged against baseline on joint
    # targets, not against baseline on end-effector deltas. Rows built so that each variant's
    # jerk grows by a known factor: adaptive_joint's growth is 0.25 of baseline_joint's and 0.5
    # of baseline's; the report must print the former.
    doc = {"variants": {v: {"mode": "baseline"} for v in ("baseline", "baseline_joint", "adaptive_joint")},
           "protocols": {"q": {"kind": "noise_sweep", "variants": ["baseline", "baseline_joint", "adaptive_joint"],
                               "noise": [0, 0.2], "layouts": "0-5", "seeds": "0", "robots": ["piper"],
                               "baselines": {"adaptive_joint": "baseline_joint"}}}}
    plan = protocols.expand(doc)
    proto = plan.protocol("q")
    assert proto.baseline_of("adaptive_joint") == "baseline_joint" and proto.baseline_of("baseline_joint") == "baseline"
    growth = {"baseline": 2.0, "baseline_joint": 4.0, "adaptive_joint": 1.0}  # jerk x (1 + growth)
    rows = []
    for e in plan.episodes:
        sigma = 0.2 if "noise=0.2" in e.failures else 0.0
        jerk = (10.0 + e.layout) * (1.0 + growth[e.variant] * (sigma > 0))
        rows.append(dict(e.as_dict(), success=True, mean_jerk=jerk, precision=1.0, phase_accuracy=1.0))
    lines = "\n".join(report.noise_section(proto, rows, tmp_path, []))
    line = next(x for x in lines.splitlines() if x.startswith("| `adaptive_joint`") and "%" in x)
    cells = [c.strip() for c in line.strip("|").split("|")]
    assert cells[2].startswith("0.25") and cells[4] == "`baseline_joint`", cells
    assert (tmp_path / "noise_q_scene_piper.png").is_file()
    with pytest.raises(protocols.ProtocolError, match="baselines: reference 'nope'"):
        protocols.expand({**doc, "protocols": {"q": {**doc["protocols"]["q"], "baselines": {"adaptive_joint": "nope"}}}})


def test_ratio_of_means_is_paired_and_recovers_a_known_ratio():
    rng = np.random.default_rng(1)
    b = {c: 20.0 + 5.0 * c + rng.normal(0, 0.5) for c in range(30)}
    a = {c: 0.2 * v for c, v in b.items()}
    a["only_a"] = 1e6   # a cell the other lacks is not compared
    r = stats.ratio_of_means(a, b)
    assert r.n == 30 and r.value == pytest.approx(0.2) and r.low <= 0.2 <= r.high
    assert math.isnan(stats.ratio_of_means({}, b).value)


def _section(text: str, title: str) -> str:
    start = text.index(title)
    end = text.find("\n## ", start + 1)
    return text[start:end if end > 0 else None]


def _row(section: str, *starts: str) -> list[str]:
    line = next(x for x in section.splitlines() if all(s in x for s in starts))
    return [c.strip() for c in line.strip("|").split("|")]


def test_report_renders_the_chunks_and_structured_noise_sections(tmp_path):
    # Synthetic rows with known answers: ensemble's seam jerk is 0.2 of replace's in every cell
    # at 300 ms, crossfade fails one layout replace succeeds on; under the error model the
    # adaptive mode's jerk grows by 0.3 where baseline's grows by 1.5 (ratio 0.2), and it
    # succeeds on 2 of 6 layouts more than baseline.
    doc = {"variants": {"seam_replace": {"mode": "baseline", "chunk_seam": "replace"},
                        "seam_ensemble": {"mode": "baseline", "chunk_seam": "ensemble"},
                        "seam_crossfade": {"mode": "baseline", "chunk_seam": "crossfade"},
                        "baseline": {"mode": "baseline"},
                        "actionground_adaptive": {"mode": "actionground_adaptive"}},
           "protocols": {
               "chunks": {"kind": "chunks", "title": "11. chunks", "layouts": "0-5", "robots": ["piper"],
                          "variants": ["seam_replace", "seam_ensemble", "seam_crossfade"], "baseline": "seam_replace",
                          "failures": ["none", "chunk_offset=0.2"],
                          "schedules": ["H=16,k=8,latency=0", "H=16,k=8,latency=0.3"]},
               "structured_noise": {"kind": "error_models", "title": "12. structured", "layouts": "0-5",
                                    "robots": ["piper"], "variants": ["baseline", "actionground_adaptive"],
                                    "failures": ["none", "drift=0.9:0.4"]}}}
    plan = protocols.expand(doc)
    seam_factor = {"seam_replace": 1.0, "seam_ensemble": 0.2, "seam_crossfade": 0.5}
    growth = {"baseline": 1.5, "actionground_adaptive": 0.3}
    rows = []
    for e in plan.episodes:
        row = dict(e.as_dict(), precision=1.0, phase_accuracy=1.0, grasped=1.0)
        if e.schedule:
            row.update(success=float(not (e.variant == "seam_crossfade" and e.layout == 0)),
                       seam_jerk=(30.0 + e.layout) * seam_factor[e.variant], between_seam_jerk=10.0 + e.layout,
                       idle_time=0.0, mean_jerk=12.0)
        else:
            noisy = e.failures != "none"
            row.update(success=float(not noisy or e.layout < 2 + 2 * (e.variant == "actionground_adaptive")),
                       mean_jerk=(10.0 + e.layout) * (1.0 + growth[e.variant] * noisy))
        rows.append(row)
    text = report.write(plan, rows, tmp_path).read_text()
    chunks = _section(text, "## 11. chunks")
    for failures in ("none", "chunk_offset=0.2"):
        assert f"#### scene / piper / failures `{failures}`" in chunks
    ens = _row(chunks, "| 300 |", "`seam_ensemble`")
    # latency, strategy, success, Δ success, seam jerk, ratio, between-seam jerk, idle, episodes
    assert ens[2].startswith("1.00") and ens[4].startswith(f"{0.2 * 32.5:.1f}"), ens
    assert ens[5].startswith("0.20 ["), ens
    assert ens[6].startswith("12.5") and ens[7].startswith("0.000") and ens[8] == "6", ens
    cross = _row(chunks, "| 0 |", "`seam_crossfade`")
    assert cross[2].startswith("0.83") and cross[3].startswith("-0.17") and cross[5].startswith("0.50"), cross
    assert _row(chunks, "| 300 |", "`seam_replace`")[5] == "-"
    structured = _section(text, "## 12. structured")
    adaptive = _row(structured, "| `drift=0.9:0.4` |", "`actionground_adaptive`")
    # error model, variant, jerk growth, its ratio to baseline's, Δ success
    assert adaptive[2].startswith("30.00") and adaptive[3].startswith("0.20") and adaptive[4].startswith("0.33"), adaptive
    assert _row(structured, "| `drift=0.9:0.4` |", "`baseline`")[3] == "-"
    assert _row(structured, "| `actionground_adaptive` |", "0.67")  # success under drift: 4 of 6
    summary = json.loads((tmp_path / "summary.json").read_text())["protocols"]
    assert summary["chunks"]["scene/piper/chunk_offset=0.2/seam_ensemble/latency=0.3"]["seam_jerk_ratio"]["value"] == \
        pytest.approx(0.2)
    assert summary["structured_noise"]["scene/piper/drift=0.9:0.4/actionground_adaptive/growth"]["growth_ratio"][
        "value"] == pytest.approx(0.2)


def test_the_default_file_has_the_chunks_and_structured_noise_protocols():
    plan = protocols.load(ROOT / "config" / "evaluation.yaml", only=["chunks", "structured_noise", "modes"])
    chunks, structured = plan.protocol("chunks"), plan.protocol("structured_noise")
    # a seam strategy is a variant that sets the node's chunk_seam: one line in the file
    assert all(dict(e.overrides).get("chunk_seam") for e in chunks.episodes)
    assert {dict(e.overrides)["chunk_seam"] for e in chunks.episodes} >= {"replace", "ensemble", "crossfade", "carry"}
    assert sorted({e.schedule for e in chunks.episodes}) == [f"H=16,k=8,m=-1,latency={x},jitter=0" for x in (0, 0.1, 0.3)]
    # 5 variants x 3 latencies x 2 error models x 2 robots x 10 layouts x 2 seeds; paired cells of 20 episodes
    assert len(chunks.episodes) == 1200
    assert {e.failures for e in structured.episodes} == {"none", "drift=0.9:0.4", "chunk_offset=0.2",
                                                        "mode_switch=0.2", "noise=0.2"}
    assert not any(e.schedule for e in structured.episodes)
    # the clean and noise 0.2 cells are the modes protocol's episodes (run once)
    modes = {e.key for e in plan.protocol("modes").episodes}
    shared = [e for e in structured.episodes if e.key in modes]
    per_model = len(structured.variants) * len(structured.robots) * len(structured.layouts) * len(structured.seeds)
    assert {e.failures for e in shared} == {"none", "noise=0.2"} and len(shared) == 2 * per_model
    assert len(structured.episodes) == 5 * per_model and len(structured.layouts) == 10


def test_a_report_under_newer_code_says_its_rows_are_older_and_what_a_check_found(tmp_path):
    """Rows of one older code, one of them not what the current code gives: the report says the
    current code is newer, how many re-run rows reproduced under it and which differ; without a
    check it says so too. Once every check reproduces, the rows count as the current code's."""
    out = tmp_path / "res"
    assert evaluate_main([str(SMOKE), "--out", str(out), "--workers", "1", "--no-progress", "--only", "modes"]) == 0
    plan = protocols.load(SMOKE, only=["modes"])
    current = runner.code_version()
    _rewrite(out, lambda r: r.update(code="0ld0ld0ld0ld"))
    text = report.write(plan, runner.load_rows(out), out, current=current).read_text()
    assert f"The current code (`{current}`) is newer than these rows" in text and "not checked" in text
    _rewrite(out, lambda r: r.update(steps=r["steps"] + 1) if r["seed"] == 0 and r["variant"] == "baseline" else None)
    recs = runner.verify(out, ["scene"], per_variant=1)
    assert recs[0]["identical"] < recs[0]["checked"]
    text = report.write(plan, runner.load_rows(out), out, verified=runner.load_verified(out), current=current).read_text()
    assert f"The current code (`{current}`) is newer than these rows" in text
    assert f"{recs[0]['identical']} of {recs[0]['checked']} re-run rows reproduced; differ: `" in text
    _rewrite(out, lambda r: r.update(steps=r["steps"] - 1) if r["seed"] == 0 and r["variant"] == "baseline" else None)
    runner.verify(out, ["scene"], per_variant=1)
    text = report.write(plan, runner.load_rows(out), out, verified=runner.load_verified(out), current=current).read_text()
    assert "is newer than these rows" not in text
