"""Noise-adaptive goal smoothing: the filter behind the ``actionground_adaptive`` mode.

Why a new filter (issue 10, item 9): the paper's capped blend lets at least 1 - c = 95 %
of the raw action through, so it cannot remove much action noise; uniform EMA smoothing
of the action (``temporal``) removes more but integrates the policy's own stop commands
into momentum (the arm overshoots what a closed-loop policy asked for, and clean
precision drops). This filter is built around these observations:

* **Smooth the goal, not the step.** A delta action ``a`` from a closed-loop policy
  means "go to ``p_eef + s a``" (s = ``action.position_scale``). Filtering that goal
  point (``g = p_eef / s + a`` in action units) and commanding ``g_hat - p_eef / s``
  keeps a policy's "stay here" a stay: a stationary goal is approached without the
  overshoot an action-space filter adds in closed loop.
* **Adapt to the measured noise.** The white part of the action is estimated online from
  the second differences of the raw actions over a window (robust: median absolute
  value, ``Var(d2 n) = 6 sigma^2`` for white noise). The filter is a Kalman filter (below)
  with that measurement noise ``r`` and fixed process noises (how much the policy's intent
  may change per step): with r = 0 the gain is 1 and the action passes unchanged; the
  noisier the policy, the stronger the smoothing.
* **Clean piecewise steps are structure, not noise** (issue 20, item 6). A P-controller's
  steps decay geometrically toward each waypoint, and their second differences are a large
  fraction of the step itself (0.36 of it at gain 0.6): the median alone read them as noise
  and smoothed a clean scripted expert's steps by up to 0.85 units (177 of 180 steps on a
  point arm; 88 of 91 by up to 0.078 in the MuJoCo scene), and in closed loop a smoothed
  step made the policy's next steps irregular too. So ``r`` is also bounded by a structure
  test. Per step and axis its residual is the smaller of ``|d2|`` (zero on constant and on
  linearly changing steps) and ``|d1_k - beta dp_k|``, the step predicted as affine in the
  measured position ``p`` with the last step pair's slope ``beta = d1_{k-1} / dp_{k-1}``
  clipped to [-1, 0] (zero on a P-controller's steps ``a = g (w - p)``, 0 < g <= 1, whatever
  share of each step the arm executes; ``beta = 0`` where the arm did not move). Clean
  piecewise steps leave it zero (rounding) except on the 2 steps after each switch; white
  noise never near zero. The bound is ``(5 sigma_s)^2``, ``sigma_s`` the lower quartile of
  the window's residuals scaled to white noise (``_STRUCTURE_C``): with a quarter of the
  window on clean pieces it is 0 and the action passes (within rounding), while on white
  noise it lies far above the median estimate (cut on under 1 % of the steps). A policy's
  first steps are switches in quick succession (saturated, then decaying, then the next
  waypoint), which no window can tell from noise yet: ``r`` stays 0 until 3 residuals are
  in (the median alone: 2), and on an axis where one of the first ones was exact structure
  (below 0.1 % of its steps) until ``_MIN_EVIDENCE``; structure can thus delay smoothing,
  never prevent it. Not covered: a near-deadbeat P-controller (gain about 0.9 or more)
  makes every window mostly switches, and such steps can still be smoothed.
* **Let the goal move.** A goal that only jumps (a unity-gain position policy) fits a
  local-level model, but a policy that commands a steady velocity (a VLA trained on
  teleoperation, LIBERO's policies, any policy behind an executor that tracks only part
  of each step) moves its goal steadily, and a local-level filter lags it: the command
  ``g_hat - p_eef / s`` shrinks, the arm slows, the goal slows with it. In closed loop
  that cut a steady 0.5-unit command to 0.075 under noise 0.4 (synthetic, 70 % tracking)
  and timed LIBERO-Spatial episodes out. The filter therefore estimates the goal's
  velocity too (a local linear trend: level noise ``q``, slope noise ``q_u``), which
  tracks a steady motion without lag; ``q_u`` small keeps the slope slow, so a jump (a
  waypoint switch) overshoots little. ``q_u = 0`` is the local-level filter exactly.
* **Two stages.** The jerk metric is a third difference and weighs the highest
  frequencies; one first-order stage feeds ``K * noise`` straight through every step.
  A second stage on the first one's output, with the same gain and the first stage's
  slope as its prediction (so it adds no lag to a steady motion), removes most of that.

The filter acts on the three position components only (rotation and gripper pass
unchanged: rotating the goal of a rotation vector needs its own treatment and no
failure mode here perturbs it).
"""

from __future__ import annotations

from bisect import bisect_left, insort
from typing import Optional

import numpy as np

#: Normal-consistency factor of the median absolute value (sigma = median|x| / 0.6745).
_MAD_TO_SIGMA = 1.0 / 0.6744897501960817
#: The structure bound (module docstring): the quantile of the window's residuals it reads ...
_STRUCTURE_QUANTILE = 0.25
#: ... that quantile's value for unit white noise (Monte Carlo, 18-step windows, the arm at
#: rest or following the filtered steps: 0.33-0.35) ...
_STRUCTURE_C = 0.34
#: ... and how far above the white-noise sigma that quantile reads it lets the median go.
_STRUCTURE_MARGIN = 5.0
_STRUCTURE_SCALE = _STRUCTURE_MARGIN / _STRUCTURE_C
#: Residuals before the bound is trusted if the first ones held exact structure ...
_MIN_EVIDENCE = 8
#: ... and before it is trusted at all.
_EARLY_EVIDENCE = 3
#: A residual below this fraction of the steps it came from is exact structure (it can
#: only delay the start of smoothing, never prevent it).
_STRUCTURE_TOL = 1e-3


class AdaptiveGoalSmoother:
    """Two-stage, noise-adaptive Kalman smoothing of the position goal of delta actions.

    Args:
        process_noise: q, variance of the policy's intended goal change per step beyond its
            steady motion [action units^2] (> 0). Larger follows the policy more closely,
            smaller smooths more.
        window: Raw actions the noise estimate looks back over (>= 4).
        stages: 1 or 2 first-order stages (2 removes the high-frequency residue).
        min_noise: Floor of the estimated measurement variance r [action units^2] (>= 0);
            0 lets clean actions through exactly.
        slope_noise: q_u, variance of the change of the goal's velocity per step
            [action units^2 / step^2] (>= 0). 0: a local-level filter (no velocity state),
            which lags a steadily moving goal.

    Shapes and units: ``a`` is the (7,) action in policy units, ``p_eef_units`` the
    measured end-effector position divided by ``action.position_scale`` (3,).
    """

    def __init__(self, process_noise: float = 0.002, window: int = 20, stages: int = 2, min_noise: float = 0.0,
                 slope_noise: float = 0.0002):
        if not (np.isfinite(process_noise) and process_noise > 0.0):
            raise ValueError(f"process_noise={process_noise}: must be > 0 (action units^2)")
        if int(window) < 4:
            raise ValueError(f"window={window}: must be >= 4 steps")
        if stages not in (1, 2):
            raise ValueError(f"stages={stages}: must be 1 or 2")
        if not (np.isfinite(min_noise) and min_noise >= 0.0):
            raise ValueError(f"min_noise={min_noise}: must be >= 0")
        if not (np.isfinite(slope_noise) and slope_noise >= 0.0):
            raise ValueError(f"slope_noise={slope_noise}: must be >= 0 (action units^2 / step^2)")
        self.q = float(process_noise)
        self.window = int(window)
        self.stages = int(stages)
        self.min_noise = float(min_noise)
        self.q_u = float(slope_noise)
        self.reset()

    def reset(self) -> None:
        """Forget the episode (history, filter state)."""
        # Per step and axis: |second difference| of the raw actions and the structure residual,
        # each in a ring of the last ``window - 2`` steps and, per axis, in a sorted list of the
        # same values: the median and the quantile the estimate needs are then read by index
        # (the ring says which value leaves the window), where a partition of the window each
        # step cost ~15 us. The sorted list holds exactly the window's values, so the estimate
        # is the partition's, bit for bit.
        size = self.window - 2
        self._ring: list = [None] * size  # (d2 (3 floats), res (3 floats)) per step
        self._d2_sorted: list = [[], [], []]
        self._res_sorted: list = [[], [], []]
        self._n_d2 = 0
        self._prev: Optional[list] = None  # the last raw position action, 3 floats
        self._prev_d1: Optional[list] = None  # its first difference
        self._prev_p: Optional[list] = None  # the last measured position (action units)
        self._prev_dp: Optional[list] = None  # its first difference
        #: Per axis: one of the first _MIN_EVIDENCE residuals was exact structure.
        self._structure = [False, False, False]
        # Filter state per axis, plain floats (numpy's calls cost more than 3 axes of arithmetic;
        # the operations are the same IEEE ones, so the results are numpy's, bit for bit).
        self._x: Optional[list] = None  # stage 1 goal estimate (action units)
        self._y: Optional[list] = None  # stage 2 goal estimate
        self._u = [0.0, 0.0, 0.0]  # goal velocity estimate [action units / step], shared by both stages
        # Covariance of (level, slope) per axis: P00, P01, P11.
        self._p = [0.0, 0.0, 0.0]
        self._p01 = [0.0, 0.0, 0.0]
        self._p11 = [0.0, 0.0, 0.0]

    def _observe(self, a3: list, p3: list) -> None:
        """Record the raw position action ``a3`` and the measured position ``p3`` [action
        units], 3 floats each (plain floats: for 3 axes faster than numpy's calls)."""
        prev = self._prev
        if prev is not None:
            prev_p, prev_d1, prev_dp = self._prev_p, self._prev_d1, self._prev_dp
            d1 = [a3[0] - prev[0], a3[1] - prev[1], a3[2] - prev[2]]
            dp = [p3[0] - prev_p[0], p3[1] - prev_p[1], p3[2] - prev_p[2]]
            if prev_d1 is not None:
                ring = self._ring
                i = self._n_d2 % len(ring)
                old = ring[i]
                evidence = self._n_d2 < _MIN_EVIDENCE
                d2, res = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
                for axis in range(3):
                    d1k, d1p, dpp = d1[axis], prev_d1[axis], prev_dp[axis]
                    # (a_k - a_{k-1}) - (a_{k-1} - a_{k-2}): np.diff(n=2)'s own arithmetic
                    d2k = abs(d1k - d1p)
                    # The step predicted as affine in the measured position with the slope of the
                    # last step pair, clipped to [-1, 0] (none across a step the arm did not move).
                    # (conditional expressions: the builtins min/max cost ~0.1 us a call; the
                    # same choices, so the same values)
                    if dpp != 0.0:
                        beta = d1p / dpp
                        beta = -1.0 if -1.0 > beta else beta
                        beta = 0.0 if 0.0 < beta else beta
                    else:
                        beta = 0.0
                    e = abs(d1k - beta * dp[axis])
                    e = d2k if d2k < e else e
                    d2[axis], res[axis] = d2k, e
                    d2s, ress = self._d2_sorted[axis], self._res_sorted[axis]
                    if old is not None:  # the value leaving the window (any equal one is the same)
                        del d2s[bisect_left(d2s, old[0][axis])]
                        del ress[bisect_left(ress, old[1][axis])]
                    insort(d2s, d2k)
                    insort(ress, e)
                    if evidence and e <= _STRUCTURE_TOL * (abs(a3[axis]) + abs(prev[axis])):
                        self._structure[axis] = True
                ring[i] = (d2, res)
                self._n_d2 += 1
            self._prev_d1, self._prev_dp = d1, dp
        self._prev, self._prev_p = a3, p3

    def _noise3(self) -> list:
        """:meth:`noise_variance` as 3 floats."""
        floor = self.min_noise
        if self._n_d2 < _EARLY_EVIDENCE:
            return [floor, floor, floor]
        n = len(self._d2_sorted[0])  # min(n_d2, window - 2)
        h = n // 2
        j = int(_STRUCTURE_QUANTILE * n)
        early = self._n_d2 < _MIN_EVIDENCE
        out = [floor, floor, floor]
        odd = n % 2
        for axis in range(3):
            d2s = self._d2_sorted[axis]
            # np.median's own arithmetic (the mean of the two middle values).
            med = d2s[h] if odd else (d2s[h - 1] + d2s[h]) * 0.5
            sigma = med * _MAD_TO_SIGMA
            r = sigma * sigma / 6.0
            s = self._res_sorted[axis][j] * _STRUCTURE_SCALE
            bound = 0.0 if early and self._structure[axis] else s * s
            v = r if r < bound else bound
            if v > floor:
                out[axis] = v
        return out

    def noise_variance(self) -> np.ndarray:
        """Estimated white-noise variance r per position axis [action units^2], (3,): the
        median estimate, bounded by the structure test (module docstring)."""
        return np.array(self._noise3())

    def filter(self, a: np.ndarray, p_eef_units) -> np.ndarray:
        """The smoothed action for raw action ``a`` at the measured position ``p_eef_units``.

        Returns a new (7,) array; its position part stays within the policy's own range
        (|component| <= max(1, largest raw component)): a goal the arm lags behind (a held or
        scaled step) is caught up at the policy's speed, not faster. Non-finite inputs are
        the caller's to reject (the corrector does before this).
        """
        out = a.tolist() if type(a) is np.ndarray else [float(v) for v in a]
        p = p_eef_units.tolist() if type(p_eef_units) is np.ndarray else [float(v) for v in p_eef_units]
        a3 = out[:3]
        self._observe(a3, p)
        goal = [pk + ak for pk, ak in zip(p, a3)]
        if self._x is None:
            self._x, self._y = goal, list(goal)
            return np.array(out)
        r = self._noise3()
        # Local linear trend, F = [[1, 1], [0, 1]], Q = diag(q, q_u), H = [1, 0]. With q_u = 0 the
        # slope terms stay exactly 0 and this is the local-level filter, bit for bit.
        q, q_u, two = self.q, self.q_u, self.stages == 2
        x, y, u, P, P01, P11 = self._x, self._y, self._u, self._p, self._p01, self._p11
        bound = max(1.0, abs(a3[0]), abs(a3[1]), abs(a3[2]))
        low = -bound
        for i in range(3):
            p11 = P11[i]
            p00 = P[i] + 2.0 * P01[i] + p11 + q
            p01 = P01[i] + p11
            p11 = p11 + q_u
            s = p00 + r[i]
            k, k_u = p00 / s, p01 / s
            P[i] = (1.0 - k) * p00
            P01[i] = (1.0 - k) * p01
            # Round-off when r ~ 0 (gain ~ 1) could leave P11 slightly negative: keep it PSD.
            p11 = p11 - k_u * p01
            P11[i] = 0.0 if 0.0 > p11 else p11
            x_pred = x[i] + u[i]
            innovation = goal[i] - x_pred
            x[i] = x_pred + k * innovation
            u[i] = u[i] + k_u * innovation
            if two:
                y_pred = y[i] + u[i]
                y[i] = y_pred + k * (x[i] - y_pred)
                smoothed = y[i]
            else:
                smoothed = x[i]
            v = smoothed - p[i]
            v = low if low > v else v
            out[i] = bound if bound < v else v
        return np.array(out)
