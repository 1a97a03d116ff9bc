"""The scene gate of the execution supervisor: object and placement target poses, taken when
plausible and aged by their stamps.

A pose is rejected, counted ``state_rejected[<object|target>_<reason>]`` (reasons
:data:`~actionground_ros.core.types.POSE_REJECTION_REASONS`), when it is malformed or badly
timed, lies below the table plane (``scene_table_tolerance``: guidance toward it would drive the
tool point into the table), beyond the robot's reach (``scene_reach_margin``), or moves faster
than ``scene_max_speed`` from the last one taken (three such in a row that agree with each
other are taken: the object was moved). Older than ``scene_timeout`` by its stamp a pose counts
as absent: the corrector runs without Branch A (flagged ``no_scene``; status ``no_scene`` in the
modes that have a Branch A), unless a fixed setup gives static positions (``static_scene``).
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np

from .supervisor_types import ActionCounters, InputGate
from .watchdog import WatchdogConfig


class SceneGate(InputGate):
    """The scene poses of one robot's task, as the supervisor takes them.

    Args:
        reach: The robot's reach [m] (an upper bound, for plausibility).
        watchdog, counters: The supervisor's (:class:`InputGate`; rejections in ``state_rejected``).
    """

    def __init__(self, reach: float, watchdog: WatchdogConfig, counters: ActionCounters):
        super().__init__(watchdog, counters)
        self.reach = reach
        self.object_position: Optional[np.ndarray] = None  # the newest received, fresh or not
        self.target_position: Optional[np.ndarray] = None
        self._object_time: Optional[float] = None  # its stamp (receive time when unstamped) [s]
        self._target_time: Optional[float] = None
        self._pose_jumps: dict = {"object": [], "target": []}  # poses rejected for a jump in a row

    def take(self, object_position=None, target_position=None, stamp: float = 0.0,
             now: Optional[float] = None, policy_period: float = 0.0) -> None:
        """Object / placement target positions [m], shape (3,), base frame.

        Args:
            stamp: The pose's stamp [s]; it ages from there (0: unstamped, from ``now``).
                Negative, or more than ``clock_tolerance`` ahead of ``now``: rejected,
                counted ``state_rejected[<object|target>_bad_timing|_future_stamp]``.
            now: Receive time [s]; None: never ages (tests, a fixed setup fed once).
            policy_period: The policy's period [s]: the least time a jump is judged over.
        """
        stamp = float(stamp)
        why = None
        poses = [np.asarray(x, dtype=float) for x in (object_position, target_position) if x is not None]
        if any(x.shape != (3,) for x in poses):
            why = "wrong_size"  # a (2,) pose would make every later refinement raise
        elif any(not np.all(np.isfinite(x)) for x in poses):
            why = "non_finite"
        elif not (math.isfinite(stamp) and stamp >= 0.0):
            why = "bad_timing"
        elif stamp and now is not None and stamp - float(now) > self.watchdog.clock_tolerance:
            # A pose from the future would stay "fresh" until the clock reaches its stamp
            # (scene_timeout would never notice perception stopping): never take one.
            why = "future_stamp"
        t = stamp if stamp else (math.inf if now is None else float(now))
        for what, xyz in (("object", object_position), ("target", target_position)):
            if xyz is None:
                continue
            reason = why or self._implausible_pose(what, np.asarray(xyz, dtype=float), t, policy_period)
            if reason is not None:
                self.counters.state_rejected[f"{what}_{reason}"] += 1
            elif what == "object":
                self.object_position = np.asarray(xyz, dtype=float)
                self._object_time = t
            else:
                self.target_position = np.asarray(xyz, dtype=float)
                self._target_time = t

    def _implausible_pose(self, what: str, p: np.ndarray, t: float, policy_period: float) -> Optional[str]:
        """Why a finite pose cannot be where an object is (None: plausible): below the table
        plane (guidance toward it would drive the tool point into the table), beyond the
        robot's reach, or jumping faster than ``scene_max_speed`` from the last one taken.
        Poses rejected for a jump that agree with each other three times in a row were a real
        move (a person placed the object elsewhere): the third is taken."""
        wd = self.watchdog
        if p[2] < wd.table_height - wd.scene_table_tolerance:
            return "below_table"
        if float(np.linalg.norm(p)) > self.reach + wd.scene_reach_margin:
            return "out_of_reach"
        last, last_t = ((self.object_position, self._object_time) if what == "object"
                        else (self.target_position, self._target_time))
        if last is None:
            return None
        run = self._pose_jumps[what]
        if not self._moves_plausibly(last, last_t, p, t, policy_period):
            if run and self._moves_plausibly(run[-1][0], run[-1][1], p, t, policy_period):
                run.append((p, t))
            else:
                run[:] = [(p, t)]
            if len(run) < 3:
                return "jump"
            self.counters.state_rejected[f"{what}_accepted_after_jump"] += 1
        run.clear()
        return None

    def _moves_plausibly(self, p0: np.ndarray, t0: Optional[float], p1: np.ndarray, t1: float,
                         policy_period: float) -> bool:
        """From p0 at t0 to p1 at t1 no faster than ``scene_max_speed`` (unknown times: one
        policy period; a jump within 1 mm is measurement noise)."""
        dt = t1 - t0 if (t0 is not None and math.isfinite(t0) and math.isfinite(t1)) else 0.0
        dt = max(dt, policy_period)
        return float(np.linalg.norm(p1 - p0)) <= self.watchdog.scene_max_speed * dt + 1e-3

    def scene(self, now: float) -> tuple[Optional[np.ndarray], Optional[np.ndarray], str]:
        """(object position, target position, source) to refine with at ``now`` [s]: the live
        pose if fresh (``scene_timeout`` by its stamp), else the static one if configured,
        else None; source is ``live``, ``static``, ``live+static`` or ``none`` (either absent:
        Branch A needs both)."""
        wd = self.watchdog
        out, sources = [], set()
        for live, t, static in ((self.object_position, self._object_time, wd.static_object_position),
                                (self.target_position, self._target_time, wd.static_target_position)):
            # (a stamp ahead of the clock, after a simulated clock went back: not fresh)
            if live is not None and (t == math.inf or -wd.clock_tolerance <= now - t <= wd.scene_timeout):
                out.append(live)
                sources.add("live")
            elif wd.static_scene:
                out.append(np.array(static, dtype=float))
                sources.add("static")
            else:
                out.append(None)
                sources.add("none")
        source = "none" if "none" in sources else "+".join(sorted(sources))
        return out[0], out[1], source
