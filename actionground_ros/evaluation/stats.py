"""Interval estimates for the evaluation (scipy does the statistics).

* success rates: Wilson score 95 % interval (:func:`wilson`);
* continuous metrics: Student t interval of the mean (:func:`mean_t`) and the percentile
  bootstrap for statistics without a closed form (:func:`bootstrap`);
* paired comparisons: two modes run on the same (layout, seed, noise draw) cells, so the
  per-cell difference is what varies; :func:`paired_difference` gives its mean and a t
  interval (for success the difference of 0/1 outcomes: a paired-proportion interval);
* growth ratios (jerk growth from sigma 0 to 0.4, one mode's growth over baseline's):
  :func:`growth` and :func:`growth_ratio` bootstrap over cells, resampling whole cells so
  that the pairing across sigma levels and modes is kept; :func:`ratio_of_means` likewise
  for one variant's mean over another's (seam jerk against ``replace``).

Every function takes plain sequences, drops non-finite values where that is the only
sensible reading (stated per function) and returns NaN bounds when there are too few
values, never raises on an empty cell.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

import numpy as np

CONFIDENCE = 0.95


@dataclass(frozen=True)
class Interval:
    """An estimate with its two-sided interval and the count behind it."""

    value: float
    low: float
    high: float
    n: int

    def fmt(self, digits: int = 2, pct: bool = False) -> str:
        """``0.80 [0.66, 0.89] (n=50)``; ``pct`` shows percent."""
        if not math.isfinite(self.value):
            return "n/a"
        k = 100.0 if pct else 1.0
        unit = " %" if pct else ""
        if math.isfinite(self.low) and math.isfinite(self.high):
            return f"{k * self.value:.{digits}f} [{k * self.low:.{digits}f}, {k * self.high:.{digits}f}]{unit}"
        return f"{k * self.value:.{digits}f}{unit}"

    def as_dict(self) -> dict:
        return {"value": self.value, "low": self.low, "high": self.high, "n": self.n}


_NAN = float("nan")


def wilson(successes: Sequence[float], confidence: float = CONFIDENCE) -> Interval:
    """Success rate with the Wilson score interval (scipy ``binomtest(...).proportion_ci``).

    ``successes`` are 0/1 outcomes (non-finite ones dropped).
    """
    from scipy.stats import binomtest

    v = _finite(successes)
    n = int(v.size)
    if n == 0:
        return Interval(_NAN, _NAN, _NAN, 0)
    k = int(round(float(v.sum())))
    ci = binomtest(k, n).proportion_ci(confidence_level=confidence, method="wilson")
    return Interval(k / n, float(ci.low), float(ci.high), n)


def mean_t(values: Sequence[float], confidence: float = CONFIDENCE, bounds: tuple = (-math.inf, math.inf)) -> Interval:
    """Mean with the Student t interval over the finite values (NaN bounds below two).

    ``bounds`` clips the interval to the metric's range (e.g. (0, 1) for precision, (-1, 1)
    for a difference of 0/1 outcomes): the t interval itself does not know it."""
    from scipy.stats import t

    v = _finite(values)
    n = int(v.size)
    if n == 0:
        return Interval(_NAN, _NAN, _NAN, 0)
    m = float(v.mean())
    if n < 2:
        return Interval(m, _NAN, _NAN, n)
    half = float(t.ppf(0.5 + confidence / 2.0, n - 1)) * float(v.std(ddof=1)) / math.sqrt(n)
    lo, hi = bounds
    return Interval(m, max(lo, m - half), min(hi, m + half), n)


def paired_difference(a: Mapping, b: Mapping, confidence: float = CONFIDENCE,
                      bounds: tuple = (-math.inf, math.inf)) -> Interval:
    """Mean of ``a[cell] - b[cell]`` over the cells both have (finite values), t interval.

    ``a`` and ``b`` map a pairing key (e.g. (robot, layout, seed, failures)) to a value.
    For 0/1 success outcomes this is the paired difference of proportions.
    """
    keys = [k for k in a if k in b]
    d = np.asarray([float(a[k]) - float(b[k]) for k in keys], dtype=float)
    return mean_t(d, confidence, bounds)


def bootstrap(data: Sequence, statistic: Callable[[np.ndarray], float], confidence: float = CONFIDENCE,
              n_resamples: int = 2000, seed: int = 0) -> Interval:
    """Percentile bootstrap interval of ``statistic`` over the rows of ``data`` (scipy
    ``bootstrap``, resampling whole rows, so columns of one row stay paired). Rows with a
    non-finite value are dropped."""
    from scipy.stats import bootstrap as _bootstrap

    x = np.asarray(data, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    x = x[np.all(np.isfinite(x), axis=1)]
    n = int(x.shape[0])
    if n == 0:
        return Interval(_NAN, _NAN, _NAN, 0)
    value = float(statistic(x))
    if n < 3 or not math.isfinite(value):
        return Interval(value, _NAN, _NAN, n)
    res = _bootstrap((np.arange(n),), lambda idx: statistic(x[idx.astype(int)]), vectorized=False,
                     paired=False, confidence_level=confidence, n_resamples=n_resamples,
                     method="percentile", random_state=np.random.default_rng(seed))
    return Interval(value, float(res.confidence_interval.low), float(res.confidence_interval.high), n)


def growth(at_zero: Mapping, at_high: Mapping, **kw) -> Interval:
    """Relative growth ``mean(high) / mean(zero) - 1`` over the cells both have, bootstrap
    interval (cells resampled whole: the same layout and seed at both levels)."""
    keys = [k for k in at_zero if k in at_high]
    rows = [(float(at_zero[k]), float(at_high[k])) for k in keys]
    return bootstrap(rows, lambda x: float(x[:, 1].mean() / x[:, 0].mean() - 1.0), **kw)


def growth_ratio(mode_zero: Mapping, mode_high: Mapping, base_zero: Mapping, base_high: Mapping, **kw) -> Interval:
    """A mode's growth divided by baseline's growth, bootstrap over the cells all four have
    (paired across modes and levels). Below 1: the mode grows less than baseline."""
    keys = [k for k in mode_zero if k in mode_high and k in base_zero and k in base_high]
    rows = [(float(mode_zero[k]), float(mode_high[k]), float(base_zero[k]), float(base_high[k])) for k in keys]

    def ratio(x: np.ndarray) -> float:
        g_mode = x[:, 1].mean() / x[:, 0].mean() - 1.0
        g_base = x[:, 3].mean() / x[:, 2].mean() - 1.0
        return float(g_mode / g_base) if g_base != 0 else _NAN

    return bootstrap(rows, ratio, **kw)


def ratio_of_means(a: Mapping, b: Mapping, **kw) -> Interval:
    """``mean(a) / mean(b)`` over the cells both have (finite values), percentile bootstrap
    resampling whole cells (paired: e.g. one seam strategy's seam jerk over replace's on the
    same layout, seed, error draw and latency). Below 1: ``a`` is smaller."""
    keys = [k for k in a if k in b]
    rows = [(float(a[k]), float(b[k])) for k in keys]

    def ratio(x: np.ndarray) -> float:
        den = x[:, 1].mean()
        return float(x[:, 0].mean() / den) if den != 0 else _NAN

    return bootstrap(rows, ratio, **kw)


def point_biserial(values: Sequence[float], outcome: Sequence[float]) -> Interval:
    """Correlation of a continuous value with a 0/1 outcome (Pearson r, the point-biserial
    correlation), with its Fisher-z 95 % interval (scipy ``pearsonr(...).confidence_interval``)."""
    from scipy.stats import pearsonr

    x = np.asarray(values, dtype=float)
    y = np.asarray(outcome, dtype=float)
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    n = int(x.size)
    if n < 4 or np.ptp(y) == 0 or np.ptp(x) == 0:
        return Interval(_NAN, _NAN, _NAN, n)
    res = pearsonr(x, y)
    ci = res.confidence_interval(confidence_level=CONFIDENCE)
    return Interval(float(res.statistic), float(ci.low), float(ci.high), n)


def _finite(values: Sequence[float]) -> np.ndarray:
    v = np.asarray([float(x) for x in values], dtype=float)
    return v[np.isfinite(v)]
