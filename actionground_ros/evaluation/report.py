"""The evaluation's report: ``report.md``, PNG plots, ``episodes.csv`` and ``summary.json``.

Every number comes from the result rows of this results folder (never from the paper).
Intervals are 95 %: Wilson for success rates, Student t for means and paired differences
(same sim, robot, layout, seed and failure draw across variants), percentile bootstrap
for growth ratios (``stats``).
"""

from __future__ import annotations

import csv
import json
import math
from collections import defaultdict
from pathlib import Path

from typing import Optional

import numpy as np

from . import stats
from .protocols import Episode, Plan, Protocol

_PHASES = ("approach", "grasp", "transport", "place")
#: Ranges the t intervals are clipped to: metrics in [0, 1], differences of 0/1 outcomes.
_UNIT, _PM1 = (0.0, 1.0), (-1.0, 1.0)


def _cell(row: dict) -> tuple:
    """The pairing key of a row (``Episode.cell``; rows of the direct path carry no schedule)."""
    return (row["sim"], row["robot"], row["layout"], row["seed"], row["failures"], row.get("schedule", ""),
            row.get("policy", "expert"))


class Results:
    """Rows indexed by episode key (the plan decides which rows a protocol reads)."""

    def __init__(self, rows: list[dict]):
        self.by_key = {r["key"]: r for r in rows}

    def rows(self, episodes: list[Episode]) -> list[dict]:
        return [self.by_key[e.key] for e in episodes if e.key in self.by_key]


def _group(rows: list[dict], *fields: str) -> dict:
    out: dict = defaultdict(list)
    for r in rows:
        out[tuple(r.get(f, "") if f == "schedule" else r[f] for f in fields)].append(r)
    return out


def _by_cell(rows: list[dict], metric: str) -> dict:
    return {_cell(r): r[metric] for r in rows}


def _table(header: list[str], lines: list[list[str]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(str(c) for c in line) + " |" for line in lines]
    return "\n".join(out)


def variant_table(rows: list[dict], variants: list[str], baseline: str) -> str:
    """Per variant: success, paired success difference to baseline, precision, mean jerk,
    its paired difference, grasp success, phase accuracy, episodes."""
    by_v = _group(rows, "variant")
    base = by_v.get((baseline,), [])
    lines = []
    for v in variants:
        g = by_v.get((v,), [])
        if not g:
            continue
        s = stats.wilson([r["success"] for r in g])
        d_s = stats.paired_difference(_by_cell(g, "success"), _by_cell(base, "success"), bounds=_PM1) if v != baseline else None
        prec = stats.mean_t([r["precision"] for r in g], bounds=_UNIT)
        jerk = stats.mean_t([r["mean_jerk"] for r in g])
        d_j = stats.paired_difference(_by_cell(g, "mean_jerk"), _by_cell(base, "mean_jerk")) if v != baseline else None
        grasp = stats.wilson([r["grasped"] for r in g])
        acc = stats.mean_t([r["phase_accuracy"] for r in g], bounds=_UNIT)
        lines.append([f"`{v}`", s.fmt(2), d_s.fmt(2) if d_s else "-", prec.fmt(2), jerk.fmt(1),
                      d_j.fmt(1) if d_j else "-", grasp.fmt(2), acc.fmt(2), str(len(g))])
    return _table(["variant", "success", "Δ success vs " + baseline + " (paired)", "precision",
                   "mean jerk [m/s³]", "Δ jerk (paired)", "grasp success", "phase accuracy", "episodes"], lines)


def layout_table(rows: list[dict], variants: list[str]) -> str:
    """Success per layout (task) and variant: k/n."""
    layouts = sorted({r["layout"] for r in rows})
    by = _group(rows, "variant", "layout")
    lines = []
    for v in variants:
        cells = []
        for lay in layouts:
            g = by.get((v, lay), [])
            cells.append(f"{int(sum(r['success'] for r in g))}/{len(g)}" if g else "-")
        if any(c != "-" for c in cells):
            lines.append([f"`{v}`"] + cells)
    return _table(["variant"] + [f"T{lay}" for lay in layouts], lines)


def _sigma(row: dict) -> float:
    from ..sim.policies import FailureModes
    return FailureModes.parse(row["failures"]).noise


def noise_section(proto: Protocol, rows: list[dict], out: Path, plots: list) -> list[str]:
    lines = []
    for (sim, robot), g in sorted(_group(rows, "sim", "robot").items()):
        levels = sorted({_sigma(r) for r in g})
        lo, hi = levels[0], levels[-1]
        lines.append(f"\n#### {sim} / {robot}\n")
        header = ["variant"] + [f"σ={s:g}" for s in levels]
        jt, st = [], []
        by = _group(g, "variant")
        for v in proto.variants:
            gv = by.get((v,), [])
            if not gv:
                continue
            per = {s: [r for r in gv if _sigma(r) == s] for s in levels}
            jt.append([f"`{v}`"] + [stats.mean_t([r["mean_jerk"] for r in per[s]]).fmt(1) for s in levels])
            st.append([f"`{v}`"] + [stats.wilson([r["success"] for r in per[s]]).fmt(2) for s in levels])
        lines += ["Mean end-effector jerk [m/s³], mean [95 % t interval]:\n", _table(header, jt),
                  "\nSuccess [Wilson 95 %]:\n", _table(header, st)]
        # Growth from the lowest to the highest level, per variant, and relative to its reference's
        # (the protocol's baseline, or the variant's own under ``baselines``).
        gl = []
        for v in proto.variants:
            gv = by.get((v,), [])
            if not gv:
                continue
            ref = proto.baseline_of(v)
            base = by.get((ref,), [])
            compared = not proto.is_reference(v) and bool(base)
            growth, ratio, s_hi = _growth(gv, base if compared else [], lambda r: _sigma(r) == lo,
                                          lambda r: _sigma(r) == hi)
            row = [f"`{v}`", growth.fmt(2, pct=True), ratio.fmt(2) if compared else "-",
                   s_hi.fmt(2) if compared else "-"]
            gl.append(row + ([f"`{ref}`" if compared else "-"] if proto.baselines else []))
        ref_name = "the reference" if proto.baselines else f"`{proto.baseline}`"
        header = ["variant", "jerk growth", f"growth / {'reference' if proto.baselines else proto.baseline}'s",
                  f"Δ success at σ={hi:g} (paired)"] + (["reference"] if proto.baselines else [])
        lines += [f"\nJerk growth from σ={lo:g} to σ={hi:g} (bootstrap 95 %, cells resampled whole) and its "
                  f"ratio to {ref_name}'s growth (< 0.2 is the issue's bar, 0.1 its goal):\n",
                  _table(header, gl)]
        plots.append(_plot_noise(proto, sim, robot, g, levels, out))
        lines.append(f"\n![{sim} {robot} noise sweep]({plots[-1].name})\n")
    return lines


def _growth(rows: list[dict], ref: list[dict], is_lo, is_hi) -> tuple:
    """A variant's jerk growth from its ``is_lo`` rows to its ``is_hi`` rows (bootstrap over the
    (layout, seed) cells both have), its ratio to the growth of ``ref`` (the reference variant's
    rows; NaN without them) and the paired success difference to ``ref`` at ``is_hi``. Shared by
    the noise sweeps (sigma 0 to the highest) and the error models (clean to each model)."""
    def cells(g, pick, metric):
        return {(r["layout"], r["seed"]): r[metric] for r in g if pick(r)}

    m0, m1 = cells(rows, is_lo, "mean_jerk"), cells(rows, is_hi, "mean_jerk")
    growth = stats.growth(m0, m1)
    if not ref:
        nan = stats.Interval(math.nan, math.nan, math.nan, 0)
        return growth, nan, nan
    ratio = stats.growth_ratio(m0, m1, cells(ref, is_lo, "mean_jerk"), cells(ref, is_hi, "mean_jerk"))
    s_hi = stats.paired_difference(cells(rows, is_hi, "success"), cells(ref, is_hi, "success"), bounds=_PM1)
    return growth, ratio, s_hi


def _latency(row: dict) -> float:
    """The inference latency [s] of a lockstep row's schedule (0 for the direct path)."""
    from ..sim.lockstep import ChunkSchedule
    sched = row.get("schedule", "")
    return ChunkSchedule.parse(sched).latency if sched else 0.0


def chunks_section(proto: Protocol, rows: list[dict]) -> tuple[list[str], dict]:
    """The ``chunks`` kind: per sim, robot and error model, each seam strategy (variant) at each
    latency: success, seam jerk and its ratio to the reference strategy's (``baseline``, e.g.
    replace; paired bootstrap over the same layout, seed, error draw and latency), between-seam
    jerk, idle time, the paired success difference. Returns the lines and the summary entries."""
    lines, summary = [], {}
    ref_name = proto.baseline
    order = {f: i for i, f in enumerate(proto.failures)}  # the protocol's order: clean first
    groups = _group(rows, "sim", "robot", "failures")
    for (sim, robot, failures) in sorted(groups, key=lambda k: (k[0], k[1], order.get(k[2], len(order)), k[2])):
        g = groups[(sim, robot, failures)]
        lines.append(f"\n#### {sim} / {robot} / failures `{failures}`\n")
        table = []
        by = _group(g, "variant", "schedule")
        scheds = sorted({r.get("schedule", "") for r in g}, key=lambda s: (_latency({"schedule": s}), s))
        for sched in scheds:
            base = by.get((ref_name, sched), [])
            for v in proto.variants:
                gv = by.get((v, sched), [])
                if not gv:
                    continue
                lat = _latency(gv[0])
                s = stats.wilson([r["success"] for r in gv])
                seam = stats.mean_t([r.get("seam_jerk", math.nan) for r in gv])
                between = stats.mean_t([r.get("between_seam_jerk", math.nan) for r in gv])
                idle = stats.mean_t([r.get("idle_time", math.nan) for r in gv], bounds=(0.0, math.inf))
                is_ref = v == ref_name or not base
                ratio = None if is_ref else stats.ratio_of_means(_by_cell(gv, "seam_jerk"), _by_cell(base, "seam_jerk"))
                d_s = None if is_ref else stats.paired_difference(_by_cell(gv, "success"), _by_cell(base, "success"),
                                                                  bounds=_PM1)
                table.append([f"{1000 * lat:g}", f"`{v}`", s.fmt(2), d_s.fmt(2) if d_s else "-", seam.fmt(1),
                              ratio.fmt(2) if ratio else "-", between.fmt(1), idle.fmt(3), str(len(gv))])
                summary[f"{sim}/{robot}/{failures}/{v}/latency={lat:g}"] = {
                    "success": s.as_dict(), "seam_jerk": seam.as_dict(), "between_seam_jerk": between.as_dict(),
                    "idle_time": idle.as_dict(),
                    "seam_jerk_ratio": ratio.as_dict() if ratio else None,
                    "success_difference": d_s.as_dict() if d_s else None}
        lines.append(_table(["latency [ms]", "seam strategy", "success", f"Δ success vs {ref_name} (paired)",
                             "seam jerk [m/s³]", f"seam jerk / {ref_name}'s (paired bootstrap)",
                             "between-seam jerk [m/s³]", "idle time [s]", "episodes"], table))
    return lines, summary


def _clean(failures: str) -> bool:
    from ..sim.policies import FailureModes
    return FailureModes.parse(failures) == FailureModes()


def error_models_section(proto: Protocol, rows: list[dict]) -> tuple[list[str], dict]:
    """The ``error_models`` kind: per sim and robot, success and mean jerk of each mode under each
    error model (the protocol's ``failures``), and per error model the jerk growth over the clean
    cell (``none``), its ratio to baseline's growth (bootstrap, cells resampled whole) and the
    paired success difference to baseline. Returns the lines and the summary entries."""
    lines, summary = [], {}
    models = list(proto.failures)
    for (sim, robot), g in sorted(_group(rows, "sim", "robot").items()):
        lines.append(f"\n#### {sim} / {robot}\n")
        by = _group(g, "variant", "failures")
        header = ["variant"] + [f"`{f}`" for f in models]
        st, jt = [], []
        for v in proto.variants:
            if not any(by.get((v, f)) for f in models):
                continue
            st.append([f"`{v}`"] + [stats.wilson([r["success"] for r in by.get((v, f), [])]).fmt(2) for f in models])
            jt.append([f"`{v}`"] + [stats.mean_t([r["mean_jerk"] for r in by.get((v, f), [])]).fmt(1) for f in models])
        lines += ["Success [Wilson 95 %]:\n", _table(header, st),
                  "\nMean end-effector jerk [m/s³], mean [95 % t interval]:\n", _table(header, jt)]
        clean = next((f for f in models if _clean(f)), None)
        if clean is None:
            continue
        gl = []
        for f in models:
            if f == clean:
                continue
            for v in proto.variants:
                gv = [r for r in g if r["variant"] == v and r["failures"] in (clean, f)]
                if not gv:
                    continue
                ref = [r for r in g if r["variant"] == proto.baseline and r["failures"] in (clean, f)]
                compared = v != proto.baseline and bool(ref)
                growth, ratio, d_s = _growth(gv, ref if compared else [], lambda r: r["failures"] == clean,
                                             lambda r, f=f: r["failures"] == f)
                gl.append([f"`{f}`", f"`{v}`", growth.fmt(2, pct=True), ratio.fmt(2) if compared else "-",
                           d_s.fmt(2) if compared else "-"])
                summary[f"{sim}/{robot}/{f}/{v}/growth"] = {
                    "jerk_growth": growth.as_dict(), "growth_ratio": ratio.as_dict() if compared else None,
                    "success_difference": d_s.as_dict() if compared else None}
        lines += [f"\nJerk growth from clean (`{clean}`) to each error model (bootstrap 95 %, cells resampled "
                  f"whole), its ratio to `{proto.baseline}`'s growth (<= 0.2 is the issue's bar) and the paired "
                  f"success difference to `{proto.baseline}` under that model:\n",
                  _table(["error model", "variant", "jerk growth", f"growth / {proto.baseline}'s",
                          f"Δ success vs {proto.baseline} (paired)"], gl)]
    return lines, summary


def _plot_noise(proto: Protocol, sim: str, robot: str, rows: list[dict], levels: list, out: Path) -> Path:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 4))
    ax_j, ax_s = fig.subplots(1, 2)
    by = _group(rows, "variant")
    for v in proto.variants:
        gv = by.get((v,), [])
        if not gv:
            continue
        js = [stats.mean_t([r["mean_jerk"] for r in gv if _sigma(r) == s]) for s in levels]
        ss = [stats.wilson([r["success"] for r in gv if _sigma(r) == s]) for s in levels]
        ax_j.errorbar(levels, [j.value for j in js], yerr=_yerr(js), label=v, capsize=3, marker="o", ms=3)
        ax_s.errorbar(levels, [s.value for s in ss], yerr=_yerr(ss), label=v, capsize=3, marker="o", ms=3)
    ax_j.set(xlabel="XY action noise σ [action units]", ylabel="mean EE jerk [m/s³]", title=f"{sim}/{robot}: jerk")
    ax_s.set(xlabel="XY action noise σ [action units]", ylabel="success", ylim=(-0.05, 1.05), title="success")
    ax_j.legend(fontsize=7)
    fig.tight_layout()
    # One file per protocol: two sweeps of the same sim and robot must not overwrite each other's.
    path = out / f"noise_{proto.name}_{sim}_{robot}.png"
    fig.savefig(path, dpi=110)
    return path


def _yerr(ivs: list) -> np.ndarray:
    lo = [max(0.0, i.value - i.low) if math.isfinite(i.low) else 0.0 for i in ivs]
    hi = [max(0.0, i.high - i.value) if math.isfinite(i.high) else 0.0 for i in ivs]
    return np.array([lo, hi])


def residual_rows(rows: list[dict]) -> str:
    """Per robot and variant with Branch B: mean ||r_EL||, and its point-biserial correlation
    with failure (per episode)."""
    lines = []
    for (sim, robot, v), g in sorted(_group(rows, "sim", "robot", "variant").items()):
        res = [r["residual_mean"] for r in g]
        if not np.any(np.isfinite(res)):
            continue
        corr = stats.point_biserial(res, [1.0 - r["success"] for r in g])
        lines.append([sim, robot, f"`{v}`", stats.mean_t(res).fmt(2), corr.fmt(2)])
    return _table(["sim", "robot", "variant", "mean ||r_EL|| per episode [N m]", "corr(residual, failure)"], lines)


#: Change bits shown in the "what each mode changes" table, in the method's order (the execution
#: layer's own bits, e.g. joint_step_scaled, are listed when they fire too).
_CHANGE_ORDER = ("goal_smoothed", "temporal_ema", "gripper_veto", "grasp_guidance", "lift_bias",
                 "transport_ema", "place_decel", "inertia_blend", "gated_off", "place_guidance",
                 "gripper_override", "no_scene")


def changes_table(rows: list[dict], variants: list[str]) -> str:
    """Per variant: the mean fraction of policy steps each Change bit was set, and the mean
    |refined - raw| of the position action; rows written before these were recorded are left out."""
    have = [r for r in rows if isinstance(r.get("change_rates"), dict)]
    if not have:
        return ""
    bits = sorted({b for r in have for b in r["change_rates"]},
                  key=lambda b: (_CHANGE_ORDER.index(b) if b in _CHANGE_ORDER else len(_CHANGE_ORDER), b))
    lines = []
    for v in variants:
        g = [r for r in have if r["variant"] == v]
        if not g:
            continue
        rates = [f"{np.mean([r['change_rates'].get(b, 0.0) for r in g]):.2f}" for b in bits]
        lines.append([f"`{v}`", stats.mean_t([r["action_change"] for r in g]).fmt(3), *rates, str(len(g))])
    return _table(["variant", "mean \\|a_refined - a_raw\\| (position, units)", *bits, "episodes"], lines)


def confusion_text(rows: list[dict]) -> str:
    """The summed phase confusion (rows true, columns detected) of ``rows``."""
    total = np.zeros((4, 4), dtype=int)
    for r in rows:
        c = r.get("phase_confusion")
        if c:
            total += np.asarray(c, dtype=int)
    lines = [[f"true {_PHASES[i]}"] + [str(int(x)) for x in total[i]] for i in range(4)]
    return _table(["steps"] + [f"detected {p}" for p in _PHASES], lines)


def speed_text(out: Path) -> str:
    p = Path(out) / "runs.jsonl"
    if not p.exists():
        return "No speed record (runs.jsonl missing)."
    runs = [json.loads(line) for line in p.read_text().splitlines() if line.strip()]
    lines = []
    for r in runs:
        lines.append([r["backend"], str(r["episodes"]), f"{r['wall_s']:.0f}", f"{r['worker_s']:.0f}",
                      f"{r['episodes_per_worker_s']:.3f}", f"{r['speedup']:.2f}", str(r.get("cpus"))])
    return _table(["backend", "episodes", "wall [s]", "summed episode time [s]", "episodes/s per core",
                   "speed-up over one core", "cpus"], lines)


def write(plan: Plan, rows: list[dict], out: Path, command: str = "", note: str = "", provenance: str = "",
          verified: Optional[list] = None, current: Optional[str] = None) -> Path:
    """Write report.md, plots, episodes.csv and summary.json into ``out``; returns report.md.

    ``provenance`` is printed beside a mixed-version warning (what is known about the versions);
    ``verified`` are :func:`runner.load_verified`'s records and ``current`` the code version of
    this run: a version whose re-run sample reproduced under it (or under a version present)
    counts as that one."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    verified = verified or []
    res = Results(rows)
    plots: list[Path] = []
    md = ["# ActionGround evaluation report", ""]
    if command:
        md += [f"Produced by `{command}`" + (f" ({note})" if note else "") + ".", ""]
    where = plan.path
    try:
        where = Path(plan.path).resolve().relative_to(Path(__file__).resolve().parents[2])
    except (TypeError, ValueError):
        pass
    md += [f"{len(res.by_key)} episodes in this folder; protocol file `{where}`. Intervals are 95 %: "
           "Wilson for success rates, Student t for means and for paired differences (same sim, robot, "
           "layout, seed and noise draw across variants), percentile bootstrap for growth ratios. "
           "Mean jerk is the cumulative end-effector jerk (third difference of the TCP at the policy "
           "rate) divided by the episode's duration.", ""]
    # One version per (sim, robot) is one code (rows written before the fingerprint became a
    # fixed file set hashed the modules a process had loaded, which differed per robot).
    by_group: dict = defaultdict(set)
    for r in res.by_key.values():
        by_group[(r["sim"], r["robot"])].add(r.get("code", "?"))
    # A version whose re-run sample (--verify) reproduced exactly under a version also present
    # counts as that one; the report says so. Any mismatch keeps the warning.
    verified_lines = []
    for (sim, rob), codes in sorted(by_group.items()):
        # The latest check of each (old, new) pair counts (the samples are deterministic, so a
        # rerun of --verify checks the same episodes again, e.g. after the comparison changed).
        latest: dict = {}
        for v in verified:
            if v.get("sim") == sim and v.get("robot") == rob:
                latest[(v.get("old"), v.get("new"))] = v
        recs = list(latest.values())
        # A check against the code of this run, or against a version the folder also holds.
        targets = set(codes) | ({current} if current else set())
        for old in sorted(codes):
            if old == current:
                continue
            mine = [v for v in recs if v.get("old") == old and v.get("new") in targets and v.get("new") != old]
            if mine and all(v["checked"] > 0 and v["identical"] == v["checked"] for v in mine):
                n_rows = sum(1 for r in res.by_key.values() if (r["sim"], r["robot"], r.get("code")) == (sim, rob, old))
                checked = sum(v["checked"] for v in mine)
                verified_lines.append(f"{sim}/{rob}: the {n_rows} rows of `{old}` reproduced exactly under "
                                      f"`{mine[-1]['new']}` ({checked} of {checked} re-run, `--verify`)")
                codes.discard(old)
                if not codes:  # every row verified under the current code
                    codes.add(mine[-1]["new"])
    mixed = {g: v for g, v in by_group.items() if len(v) > 1}
    versions = {f"{s}/{rb}": sorted(v) for (s, rb), v in sorted(by_group.items())}
    if mixed:
        md += ["**Warning: results of one sim and robot come from more than one code version "
               f"({'; '.join(f'{s}/{rb}: ' + ', '.join(sorted(v)) for (s, rb), v in sorted(mixed.items()))}): "
               "rerun with --fresh for one.**" + (f" {provenance}" if provenance else ""), ""]
    else:
        md += ["Code version per sim/robot (hash of the package modules an episode loaded): "
               + ", ".join(f"{k} `{v[0]}`" for k, v in versions.items()) + ".", ""]
    if verified_lines:
        md += ["Rows of older code versions kept after a re-run sample reproduced them bit for bit: "
               + "; ".join(verified_lines) + ".", ""]
    # The code this report was written under may be newer than every row: say so, and what a
    # re-run sample under it (--verify) found, so a figure is not read as the current code's.
    stale = []
    for (sim, rob), codes in sorted(by_group.items()):
        if current is None or current in codes:
            continue
        checks = [v for v in verified if (v.get("sim"), v.get("robot"), v.get("new")) == (sim, rob, current)]
        if not checks:
            stale.append(f"{sim}/{rob}: not checked (`--verify N`)")
            continue
        done, same = sum(v["checked"] for v in checks), sum(v["identical"] for v in checks)
        keys = [m["key"] for v in checks for m in v.get("mismatched", [])]
        stale.append(f"{sim}/{rob}: {same} of {done} re-run rows reproduced"
                     + (f"; differ: {', '.join(f'`{k}`' for k in keys[:3])}" + (f" and {len(keys) - 3} more" if len(keys) > 3 else "")
                        if keys else ""))
    if stale:
        md += [f"**The current code (`{current}`) is newer than these rows**: " + "; ".join(stale)
               + ". Figures are the rows' code's; rerun (`--redo`) for the current one's.", ""]
        summary_stale = stale
    else:
        summary_stale = []
    summary: dict = {"protocols": {}, "code_versions": versions, "verified": verified_lines, "stale": summary_stale}
    for proto in plan.protocols:
        prow = res.rows(proto.episodes)
        md += [f"## {proto.title}", ""]
        if proto.description:
            md += [proto.description.strip(), ""]
        missing = len(proto.episodes) - len(prow)
        if missing:
            md += [f"*{missing} of {len(proto.episodes)} episodes not run yet (resume with the same command).*", ""]
        if not prow:
            continue
        summary["protocols"][proto.name] = _summary(proto, prow)
        if proto.kind == "noise_sweep":
            md += noise_section(proto, prow, out, plots)
            continue
        if proto.kind in ("chunks", "error_models"):
            section, extra = (chunks_section if proto.kind == "chunks" else error_models_section)(proto, prow)
            md += section
            summary["protocols"][proto.name].update(extra)
            continue
        for (sim, robot, failures, sched), g in sorted(_group(prow, "sim", "robot", "failures", "schedule").items()):
            where = f" / schedule `{sched}`" if sched else ""
            md += [f"\n#### {sim} / {robot} / failures `{failures}`{where}\n",
                   variant_table(g, proto.variants, proto.baseline)]
            if proto.kind == "modes":
                md += ["\nSuccess per layout (k/n):\n", layout_table(g, proto.variants)]
                table = changes_table(g, proto.variants)
                if table:
                    md += ["\nWhat each mode changes: fraction of policy steps each change was made "
                           "(core.Change), and how far the position action moved:\n", table]
        if proto.kind == "variants":
            md += ["\nResidual and failure (per episode):\n", residual_rows(prow)]
        if proto.kind == "modes":
            for (sim, robot), g in sorted(_group(prow, "sim", "robot").items()):
                el = [r for r in g if r["variant"] == "actionground_el"]
                if el:
                    md += [f"\nPhase detector vs the sim's true phase, {sim}/{robot}, `actionground_el`, all "
                           f"failure cells (steps):\n", confusion_text(el)]
    md += ["", "## Speed of the evaluation", "", speed_text(out), ""]
    report = out / "report.md"
    report.write_text("\n".join(md) + "\n")
    _write_csv(rows, out / "episodes.csv")
    (out / "summary.json").write_text(json.dumps(summary, indent=1, default=_json_default))
    return report


def _summary(proto: Protocol, rows: list[dict]) -> dict:
    out = {}
    for (sim, robot, failures, sched, v), g in _group(rows, "sim", "robot", "failures", "schedule", "variant").items():
        out[f"{sim}/{robot}/{failures}/{v}" + (f"/{sched}" if sched else "")] = {
            "success": stats.wilson([r["success"] for r in g]).as_dict(),
            "precision": stats.mean_t([r["precision"] for r in g]).as_dict(),
            "mean_jerk": stats.mean_t([r["mean_jerk"] for r in g]).as_dict(),
            "phase_accuracy": stats.mean_t([r["phase_accuracy"] for r in g]).as_dict()}
    return out


def _json_default(o):
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return str(o)


_CSV_FIELDS = ("key", "sim", "robot", "variant", "layout", "seed", "failures", "max_steps", "success", "grasped",
               "stability", "precision", "efficiency", "cumulative_jerk", "mean_jerk", "phase_accuracy",
               "placement_error", "end", "steps", "residual_mean", "residual_p95", "overhead_p50_us", "wall_s",
               # the node's execution path (lockstep rows; empty on the direct path's)
               "schedule", "policy", "seam_jerk", "between_seam_jerk", "idle_time")


def _write_csv(rows: list[dict], path: Path) -> None:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=_CSV_FIELDS, extrasaction="ignore")
        w.writeheader()
        for r in sorted(rows, key=lambda r: r["key"]):
            w.writerow(r)
