"""Episode metrics of the paper: Success, Stability, Precision, Efficiency.

All four lie in [0, 1], higher is better. The paper names them without
formulas; the formulas here are ours and are stated on each function.
For chunked execution: :func:`seam_jerk` (jerk near chunk seams and between them) and
:func:`idle_time` (policy steps with nothing due).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Default jerk normalisation [m/s^2] of :func:`stability`: the cumulative
#: jerk at which stability reaches 0, for end-effector positions sampled at
#: the policy rate (20 Hz). Chosen so the bundled scripted expert spans the
#: range (about 30 m/s^2 clean, 100-400 m/s^2 with XY noise 0.2). Compare modes
#: only with the same value and sample rate.
JERK_REFERENCE = 500.0


def success(object_position: np.ndarray, target_position: np.ndarray,
            radius: float = 0.05, max_height: float = 0.05) -> bool:
    """Placement success.

    ``success = d_xy(object, target) < radius  and  0 <= z_obj - z_tgt <= max_height``:
    the object rests on (not above or beside) the target.

    Args:
        object_position: Final object position [m] (3,).
        target_position: Target position [m] (3,) (its top surface height).
        radius: Horizontal tolerance [m].
        max_height: Largest height of the object above the target [m].
    """
    o = np.asarray(object_position, dtype=float)
    t = np.asarray(target_position, dtype=float)
    d_xy = float(np.hypot(o[0] - t[0], o[1] - t[1]))
    dz = float(o[2] - t[2])
    return bool(d_xy < radius and -0.01 <= dz <= max_height)


def cumulative_jerk(positions: np.ndarray, dt: float) -> float:
    """Cumulative end-effector jerk ``J = sum_t ||dddp_t|| dt`` [m/s^2], with
    dddp the third backward difference of the positions divided by dt^3.

    Args:
        positions: End-effector positions [m], shape (T, 3), sampled every dt.
        dt: Sample period [s].
    """
    p = np.asarray(positions, dtype=float)
    if p.ndim != 2 or p.shape[0] < 4:
        return 0.0
    jerk = np.diff(p, n=3, axis=0) / dt ** 3
    return float(np.linalg.norm(jerk, axis=1).sum() * dt)


def stability(positions: np.ndarray, dt: float, jerk_reference: float = JERK_REFERENCE) -> float:
    """Stability = ``1 - min(1, J / J_ref)`` with J the :func:`cumulative_jerk`.

    Args:
        positions: End-effector positions [m], shape (T, 3).
        dt: Sample period [s].
        jerk_reference: J_ref [m/s^2], the normalisation.
    """
    return float(1.0 - min(1.0, cumulative_jerk(positions, dt) / jerk_reference))


def precision(object_position: np.ndarray, target_position: np.ndarray, scale: float = 0.05) -> float:
    """Precision = ``1 - min(1, d_xy / scale)``: closeness of the placed object
    to the placement target (1 = centred).

    Args:
        object_position: Final object position [m].
        target_position: Target position [m].
        scale: Distance at which precision reaches 0 [m].
    """
    o = np.asarray(object_position, dtype=float)
    t = np.asarray(target_position, dtype=float)
    return float(1.0 - min(1.0, np.hypot(o[0] - t[0], o[1] - t[1]) / scale))


def efficiency(steps: int, max_steps: int, succeeded: bool) -> float:
    """Efficiency = ``1 - steps / max_steps`` on success, 0 on failure."""
    if not succeeded or max_steps <= 0:
        return 0.0
    return float(max(0.0, 1.0 - steps / max_steps))


def jerk_norms(positions: np.ndarray, dt: float) -> np.ndarray:
    """End-effector jerk norms [m/s^3], shape (T-3,): ``||p[i+3] - 3 p[i+2] + 3 p[i+1] - p[i]|| / dt^3``,
    the i-th centred on step i+1 (it is the change of acceleration around the motion of step i+1:
    a step that moves differently shows in the jerk samples i+1-2 .. i+1).

    Args:
        positions: End-effector positions [m], shape (T, 3), sampled every dt (one per policy step).
        dt: Sample period [s].
    """
    p = np.asarray(positions, dtype=float)
    if p.ndim != 2 or p.shape[0] < 4:
        return np.zeros(0)
    return np.linalg.norm(np.diff(p, n=3, axis=0), axis=1) / dt ** 3


def seam_jerk(positions: np.ndarray, dt: float, seams, window: int = 2) -> tuple[float, float]:
    """Mean end-effector jerk [m/s^3] near chunk seams and between them.

    A jerk sample (:func:`jerk_norms`, centred on step i+1) is near a seam when its step lies
    within ``window`` policy steps of a seam step (the first step a newer chunk executed).

    Args:
        positions: End-effector positions [m], shape (T, 3), one per policy step.
        dt: Policy period [s].
        seams: Seam steps (indices into ``positions``).
        window: Half-width [policy steps] (the issue's +-2).
    Returns:
        (mean jerk near seams, mean jerk elsewhere); NaN where there is no sample.
    """
    j = jerk_norms(positions, dt)
    centre = np.arange(j.size) + 1
    near = np.zeros(j.size, dtype=bool)
    for s in np.asarray(list(seams), dtype=int).reshape(-1):
        near |= np.abs(centre - s) <= window
    mean = lambda x: float(x.mean()) if x.size else float("nan")  # noqa: E731
    return mean(j[near]), mean(j[~near])


def idle_time(idle, dt: float) -> tuple[float, float]:
    """Time the arm had no due policy step [s]: (startup, idle) with startup the idle steps before
    the first executed one (the first inference) and idle those after it.

    Args:
        idle: Per policy step, True where no step was due (shape (T,)).
        dt: Policy period [s].
    """
    idle = np.asarray(idle, dtype=bool).reshape(-1)
    busy = np.flatnonzero(~idle)
    if busy.size == 0:
        return float(idle.size * dt), 0.0
    first = int(busy[0])
    return float(first * dt), float(idle[first:].sum() * dt)


@dataclass(frozen=True)
class EpisodeMetrics:
    """The four metrics of one episode."""

    success: bool
    stability: float
    precision: float
    efficiency: float

    @classmethod
    def from_episode(cls, ee_positions: np.ndarray, dt: float, object_position: np.ndarray,
                     target_position: np.ndarray, steps: int, max_steps: int,
                     jerk_reference: float = JERK_REFERENCE) -> "EpisodeMetrics":
        """Compute all four from an episode's record (see each function)."""
        ok = success(object_position, target_position)
        return cls(ok, stability(ee_positions, dt, jerk_reference),
                   precision(object_position, target_position), efficiency(steps, max_steps, ok))
