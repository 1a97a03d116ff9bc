"""Results of a batch of episodes: summary table, PNG plots, JSON (no ROS, no MuJoCo).

* :func:`summarize`          per-mode mean and 95 % confidence interval of the four metrics,
                             per-step overhead p50 / p99;
* :func:`format_table`       the summary as a fixed-width text table;
* :func:`write_plots`        trajectories, jerk, phase timeline, residual norm (PNG);
* :func:`write_summary_json` machine-readable results.

Confidence intervals use Student's t over episodes: ``mean +- t_{0.975, n-1} s / sqrt(n)``
with ``s`` the sample standard deviation (ddof = 1). The t quantile comes from scipy when it
is installed; otherwise from the table below (6 decimals, for n - 1 <= 30) and, for
larger degrees of freedom, from the Cornish-Fisher expansion of t in terms of the normal
quantile (error < 1e-5 there). With one episode the interval is undefined (NaN).

matplotlib (Agg, through :class:`matplotlib.figure.Figure`, no pyplot and no global backend
change) is imported inside :func:`write_plots` only, so importing this module is cheap.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .episode import EpisodeLog

#: Metrics summarized per mode, read from ``EpisodeLog.metrics`` (all in [0, 1]).
METRICS = ("success", "stability", "precision", "efficiency")

#: ``core.Phase`` names by value (kept here so this module does not import the core,
#: which pulls in Pinocchio).
PHASE_NAMES = {0: "approach", 1: "grasp", 2: "transport", 3: "place"}

# Two-sided 95 % Student t quantiles t_{0.975, df}, df = 1..30.
_T975 = (12.706205, 4.302653, 3.182446, 2.776445, 2.570582, 2.446912, 2.364624, 2.306004,
         2.262157, 2.228139, 2.200985, 2.178813, 2.160369, 2.144787, 2.131450, 2.119905,
         2.109816, 2.100922, 2.093024, 2.085963, 2.079614, 2.073873, 2.068658, 2.063899,
         2.059539, 2.055529, 2.051831, 2.048407, 2.045230, 2.042272)
_Z975 = 1.959963984540054


def t_quantile_975(df: int) -> float:
    """Student t quantile t_{0.975, df} (the 95 % two-sided critical value); NaN for df < 1."""
    if df < 1:
        return float("nan")
    try:
        from scipy.stats import t as _t  # optional, used when already installed
        return float(_t.ppf(0.975, df))
    except ImportError:
        pass
    if df <= len(_T975):
        return _T975[df - 1]
    z, n = _Z975, float(df)
    return (z + (z ** 3 + z) / (4 * n) + (5 * z ** 5 + 16 * z ** 3 + 3 * z) / (96 * n ** 2)
            + (3 * z ** 7 + 19 * z ** 5 + 17 * z ** 3 - 15 * z) / (384 * n ** 3)
            + (79 * z ** 9 + 776 * z ** 7 + 1482 * z ** 5 - 1920 * z ** 3 - 945 * z) / (92160 * n ** 4))


def mean_ci95(values: Sequence[float]) -> tuple[float, float, int]:
    """Mean, 95 % CI half-width (t-distribution) and count of the finite values.

    NaN mean with no finite value; NaN half-width with fewer than two.
    """
    v = np.asarray([float(x) for x in values], dtype=float)
    v = v[np.isfinite(v)]
    n = int(v.size)
    if n == 0:
        return float("nan"), float("nan"), 0
    mean = float(v.mean())
    if n < 2:
        return mean, float("nan"), n
    half = t_quantile_975(n - 1) * float(v.std(ddof=1)) / math.sqrt(n)
    return mean, half, n


def _metric(log: EpisodeLog, name: str) -> float:
    value = log.metrics.get(name) if log.metrics else None
    if value is None and name == "success":
        value = log.success  # the sim's own verdict when the metrics dict lacks it
    if value is None:
        return float("nan")
    try:
        return float(value)
    except (TypeError, ValueError):
        return float("nan")


def _finite(a) -> np.ndarray:
    a = np.asarray(a, dtype=float).ravel()
    return a[np.isfinite(a)]


def summarize(logs: Sequence[EpisodeLog]) -> list[dict]:
    """One row per mode, in the order modes first appear in ``logs``.

    Each row: ``mode``, ``n`` (episodes), ``robots`` (names seen), for each of
    :data:`METRICS` ``<m>_mean``, ``<m>_ci95`` (half-width) and ``<m>_n`` (episodes with a
    finite value), and ``overhead_p50_us`` / ``overhead_p99_us`` / ``overhead_steps`` over
    the finite per-step overheads of all the mode's episodes (NaN when there are none).
    """
    by_mode: dict[str, list[EpisodeLog]] = {}
    for log in logs:
        by_mode.setdefault(log.mode, []).append(log)
    rows = []
    for mode, group in by_mode.items():
        row: dict[str, Any] = {"mode": mode, "n": len(group),
                               "robots": sorted({g.robot for g in group})}
        for m in METRICS:
            mean, half, n = mean_ci95([_metric(g, m) for g in group])
            row[f"{m}_mean"], row[f"{m}_ci95"], row[f"{m}_n"] = mean, half, n
        oh = np.concatenate([_finite(g.overhead_us) for g in group]) if group else np.zeros(0)
        if oh.size:
            p50, p99 = np.percentile(oh, [50.0, 99.0])
            row["overhead_p50_us"], row["overhead_p99_us"] = float(p50), float(p99)
        else:
            row["overhead_p50_us"] = row["overhead_p99_us"] = float("nan")
        row["overhead_steps"] = int(oh.size)
        rows.append(row)
    return rows


def _cell(mean: float, half: float) -> str:
    if not math.isfinite(mean):
        return "n/a"
    if not math.isfinite(half):
        return f"{mean:.2f}"
    return f"{mean:.2f} ±{half:.2f}"


def _us(v: float) -> str:
    return f"{v:.1f}" if math.isfinite(v) else "n/a"


def format_table(rows: Sequence[dict]) -> str:
    """Fixed-width table, one line per mode: ``mean ±CI95`` cells, overhead p50/p99 [us]."""
    header = ["mode", "n", *METRICS, "overhead p50/p99 [us]"]
    body = []
    for r in rows:
        body.append([str(r["mode"]), str(r["n"]),
                     *(_cell(r[f"{m}_mean"], r[f"{m}_ci95"]) for m in METRICS),
                     f"{_us(r['overhead_p50_us'])}/{_us(r['overhead_p99_us'])}"])
    widths = [max(len(h), *(len(b[i]) for b in body)) if body else len(h) for i, h in enumerate(header)]

    def line(cells):
        return " | ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(cells, widths)))

    out = [line(header), "-+-".join("-" * w for w in widths)]
    out += [line(b) for b in body]
    return "\n".join(out)


# ----------------------------------------------------------------------------- plots


def _first_per_mode(logs: Sequence[EpisodeLog]) -> list[EpisodeLog]:
    seen: dict[str, EpisodeLog] = {}
    for log in logs:
        seen.setdefault(log.mode, log)
    return list(seen.values())


def _times(log: EpisodeLog, k: int) -> np.ndarray:
    t = np.asarray(log.t, dtype=float).ravel()
    if t.size == k:
        return t
    return np.arange(k) * float(log.policy_period)


def _rows3(a, k: int | None = None) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.ndim != 2 or a.shape[1] < 3:
        return np.zeros((0, 3))
    return a[:, :3] if k is None else a[:k, :3]


def jerk_series(positions: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """End-effector jerk magnitude ``||diff^3 p|| / dt^3`` [m/s^3] at steps 3..K-1 and
    its running integral ``sum ||jerk|| dt`` [m/s^2] (the cumulative jerk of
    ``core.metrics.cumulative_jerk``). Empty for fewer than 4 samples."""
    p = _rows3(positions)
    if p.shape[0] < 4 or not dt > 0:
        return np.zeros(0), np.zeros(0)
    j = np.linalg.norm(np.diff(p, n=3, axis=0), axis=1) / dt ** 3
    return j, np.cumsum(j) * dt


def _no_data(ax, text: str = "no data") -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, color="0.4")


def _plot_trajectories(logs: list[EpisodeLog], path: Path, dpi: int) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 3.6 * len(logs)), layout="constrained")
    axes = fig.subplots(len(logs), 2, squeeze=False)
    views = (("top view (XY)", 0, 1, "x [m]", "y [m]"), ("side view (XZ)", 0, 2, "x [m]", "z [m]"))
    for row, log in zip(axes, logs):
        tcp = _rows3(log.tcp)
        raw, ref = _rows3(log.tcp_raw_goal), _rows3(log.tcp_refined_goal)
        obj = _rows3(log.object_position)
        tgt = np.asarray(log.target_position, dtype=float).ravel()
        for ax, (name, i, j, xl, yl) in zip(row, views):
            ax.set_title(f"{log.mode}: {name}\n{log.label}", fontsize=9)
            ax.set_xlabel(xl)
            ax.set_ylabel(yl)
            drawn = False
            if raw.size:
                ax.scatter(raw[:, i], raw[:, j], s=10, marker="x", color="tab:red", alpha=0.6,
                           label="raw-action TCP goal")
                drawn = True
            if ref.size:
                ax.scatter(ref[:, i], ref[:, j], s=10, marker="o", facecolors="none",
                           edgecolors="tab:blue", alpha=0.7, label="refined-action TCP goal")
                drawn = True
            if tcp.size:
                ax.plot(tcp[:, i], tcp[:, j], "-", color="k", lw=1.4, marker="." if len(tcp) < 3 else None,
                        label="measured TCP")
                drawn = True
            if obj.size:
                ax.plot(obj[:, i], obj[:, j], ":", color="tab:green", lw=1.0, label="object path")
                ax.scatter([obj[0, i]], [obj[0, j]], s=70, marker="s", color="tab:green",
                           edgecolors="k", zorder=5, label="object start")
                drawn = True
            if tgt.size >= 3 and np.all(np.isfinite(tgt[:3])):
                ax.scatter([tgt[i]], [tgt[j]], s=140, marker="*", color="gold", edgecolors="k",
                           zorder=6, label="target")
                drawn = True
            if not drawn:
                _no_data(ax)
            else:
                ax.set_aspect("equal", adjustable="datalim")
                ax.grid(True, alpha=0.3)
                ax.legend(fontsize=7, loc="best")
    fig.suptitle("End-effector trajectories: raw vs refined action goals (first episode per mode)")
    fig.savefig(path, dpi=dpi)


def _plot_jerk(logs: list[EpisodeLog], path: Path, dpi: int) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 6.5), layout="constrained")
    ax_j, ax_c = fig.subplots(2, 1, sharex=True)
    any_line = False
    for log in logs:
        tcp = _rows3(log.tcp)
        j, cum = jerk_series(tcp, float(log.policy_period))
        if j.size == 0:
            ax_j.plot([], [], label=f"{log.mode} (< 4 steps, no jerk)")
            continue
        t = _times(log, tcp.shape[0])[3:]
        ax_j.plot(t, j, lw=1.0, label=log.mode)
        ax_c.plot(t, cum, lw=1.4, label=f"{log.mode}: J = {cum[-1]:.1f} m/s²")
        any_line = True
    ax_j.set_title("End-effector jerk magnitude (third difference of the TCP / dt³, dt = policy period)")
    ax_j.set_ylabel("jerk [m/s³]")
    ax_j.ticklabel_format(axis="y", useOffset=False)
    ax_c.set_title("Cumulative jerk  J = Σ ||jerk|| dt")
    ax_c.set_ylabel("cumulative jerk [m/s²]")
    ax_c.set_xlabel("time [s]")
    for ax in (ax_j, ax_c):
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8, loc="best")
    if not any_line:
        _no_data(ax_c, "no episode with 4 or more steps")
    fig.savefig(path, dpi=dpi)


def _plot_phases(logs: list[EpisodeLog], path: Path, dpi: int) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 1.7 * len(logs) + 1.0), layout="constrained")
    axes = fig.subplots(len(logs), 1, sharex=True, squeeze=False)[:, 0]
    for ax, log in zip(axes, logs):
        ph = np.asarray(log.phase).ravel()
        ax.set_yticks(list(PHASE_NAMES), [PHASE_NAMES[k] for k in PHASE_NAMES])
        ax.set_ylim(-0.5, max(PHASE_NAMES) + 0.5)
        ax.set_ylabel("phase")
        ax.set_title(f"{log.mode}  [{log.label}]", fontsize=9)
        ax.grid(True, axis="x", alpha=0.3)
        if ph.size == 0:
            _no_data(ax)
            continue
        t = _times(log, ph.size)
        ax.step(t, ph.astype(float), where="post", lw=1.6, label="Branch A phase")
        if log.completed_step is not None and 0 <= log.completed_step < ph.size:
            ax.axvline(t[log.completed_step], color="tab:green", ls="--", lw=1.0, label="task completed")
        ax.legend(fontsize=7, loc="lower right")
    axes[-1].set_xlabel("time [s]")
    fig.suptitle("Phase timeline (first episode per mode)")
    fig.savefig(path, dpi=dpi)


def _plot_residual(logs: list[EpisodeLog], path: Path, dpi: int) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 4.2), layout="constrained")
    ax = fig.subplots()
    drawn = False
    for log in logs:
        r = np.asarray(log.residual_norm, dtype=float).ravel()
        if not np.any(np.isfinite(r)):
            continue
        t = _times(log, r.size)
        # NaN steps stay gaps; markers show isolated finite values too
        ax.plot(t, r, lw=1.2, marker=".", markersize=3, label=log.mode)
        drawn = True
    ax.set_title("Euler-Lagrange dynamics residual ||r_EL|| (modes where it is computed)")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("||r_EL|| [N m]")
    ax.grid(True, alpha=0.3)
    if drawn:
        ax.legend(fontsize=8, loc="best")
    else:
        _no_data(ax, "no finite residual in any mode")
    fig.savefig(path, dpi=dpi)


#: Plot kinds written by :func:`write_plots`, in order, with their file names.
PLOTS = {"trajectories": "trajectories.png", "jerk": "jerk.png", "phases": "phases.png",
         "residual": "residual.png"}


def write_plots(logs: Sequence[EpisodeLog], out_dir: Path, dpi: int = 110) -> list[Path]:
    """Write one PNG per plot kind (:data:`PLOTS`) covering all modes, using the first
    episode of each mode; returns the paths written (none without logs).

    * ``trajectories.png``  per mode, XY and XZ views: measured TCP path, raw- vs
      refined-action TCP goals, object path and start, target;
    * ``jerk.png``          jerk magnitude [m/s^3] and cumulative jerk [m/s^2] over time;
    * ``phases.png``        Branch A phase per step;
    * ``residual.png``      ||r_EL|| [N m] of every mode where it is finite somewhere.
    """
    chosen = _first_per_mode(logs)
    if not chosen:
        return []
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for kind, fn in (("trajectories", _plot_trajectories), ("jerk", _plot_jerk),
                     ("phases", _plot_phases), ("residual", _plot_residual)):
        p = out_dir / PLOTS[kind]
        fn(chosen, p, dpi)
        paths.append(p)
    return paths


# ----------------------------------------------------------------------------- JSON


def _jsonable(v: Any) -> Any:
    """NaN / inf -> None, numpy -> Python, recursively (strict JSON)."""
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return _jsonable(v.tolist())
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        f = float(v)
        return f if math.isfinite(f) else None
    if v is None or isinstance(v, str):
        return v
    return str(v)


def episode_record(log: EpisodeLog) -> dict:
    """Per-episode summary (header, verdict, metrics, overhead and residual statistics)."""
    oh, res = _finite(log.overhead_us), _finite(log.residual_norm)
    j, cum = jerk_series(log.tcp, float(log.policy_period))
    return {
        "label": log.label, "robot": log.robot, "mode": log.mode, "layout": log.layout,
        "seed": log.seed, "policy": log.policy, "policy_period": log.policy_period,
        "steps": log.steps, "success": bool(log.success), "completed_step": log.completed_step,
        "metrics": dict(log.metrics),
        "overhead_p50_us": float(np.percentile(oh, 50)) if oh.size else None,
        "overhead_p99_us": float(np.percentile(oh, 99)) if oh.size else None,
        "residual_norm_max": float(res.max()) if res.size else None,
        "residual_norm_mean": float(res.mean()) if res.size else None,
        "cumulative_jerk": float(cum[-1]) if cum.size else None,
    }


def write_summary_json(rows: Sequence[dict], logs: Sequence[EpisodeLog], path: Path) -> Path:
    """Write ``{"format", "ci", "summary": rows, "episodes": [...]}`` as strict JSON
    (NaN written as null)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = {
        "format": "actionground_ros.sim.report/1",
        "ci": "95% two-sided, Student t over episodes; *_ci95 is the half-width",
        "metrics": list(METRICS),
        "summary": list(rows),
        "episodes": [episode_record(log) for log in logs],
    }
    path.write_text(json.dumps(_jsonable(doc), indent=2, allow_nan=False) + "\n")
    return path
