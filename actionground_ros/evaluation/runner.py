"""Running an evaluation plan: local process pool or a Ray cluster, resumable, with progress.

Each finished episode is appended as one JSON line to ``<out>/episodes-<sim>.jsonl`` the
moment it returns, so an interrupted evaluation loses only the episodes in flight; a rerun
skips every key already there (``--fresh`` starts over). The same function
(:func:`run_episode`) runs in a local worker process and in a Ray task.

Each run of :func:`run` appends its own speed record to ``<out>/runs.jsonl``: episodes,
wall time, the workers' summed episode time (CPU-bound, one core each), so the report can
state episodes per second per core and the speed-up the workers gave.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Callable, Iterable, Optional

import numpy as np

from .protocols import Episode, Plan

#: Per-process cache of built harnesses: building the MuJoCo scene and Pinocchio model costs
#: ~0.1-1 s, an episode ~0.5-2 s.
_HARNESSES: dict = {}


def _harness(sim: str, robot: str, robot_overrides: tuple):
    key = (sim, robot, robot_overrides)
    if key not in _HARNESSES:
        from ..core.params import build_from_params, load_params
        from ..paths import config_path

        params = {**load_params(config_path(f"{robot}.yaml")), **dict(robot_overrides)}
        robot_model, base, _ = build_from_params(params)
        if sim == "scene":
            from ..sim.harness import Harness
            _HARNESSES[key] = (Harness(robot_model, base), base, params)
        elif sim == "libero":
            try:
                from ..libero import LiberoHarness
            except ImportError as e:
                raise RuntimeError("sim 'libero' needs the LIBERO extra: run scripts/install_libero and "
                                   f"evaluate with .venv-libero ({e})") from None
            _HARNESSES[key] = (LiberoHarness(base), base, params)
        else:
            raise ValueError(f"sim {sim!r}: choose 'scene' or 'libero'")
    return _HARNESSES[key]


#: Parameters that change the robot model (its M(q)); a variant that sets them gets its own
#: harness (the scene's plant then uses the same armature, as it must).
_ROBOT_KEYS = ("dynamics.armature",)


def code_version() -> str:
    """Fingerprint of the code an episode's result depends on: every source file of the
    core, the sims and the LIBERO adapter (a fixed set, so it does not depend on what a
    process happened to import first; an edit there that changes nothing still counts,
    which errs on the safe side), and the learned stand-in's weights. Rows of different
    versions are flagged by the report."""
    import hashlib

    pkg = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for sub in ("core", "sim", "libero"):
        for f in sorted((pkg / sub).rglob("*.py")):
            h.update(f.relative_to(pkg).as_posix().encode())
            h.update(f.read_bytes())
    for f in sorted((pkg / "sim" / "weights").glob("*.npz")):
        h.update(f.relative_to(pkg).as_posix().encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:12]


_CODE_VERSION: Optional[str] = None


def run_episode(episode: dict) -> dict:
    """Run one episode (an :meth:`Episode.as_dict`) and return its result row (JSON-safe).

    A variant's parameters that are the supervisor's (``chunk_seam``, any :class:`WatchdogConfig`
    field) go to the node's execution path of a scheduled episode; the rest are the corrector's.
    """
    import dataclasses

    from ..core import WatchdogConfig
    from ..sim.harness import EpisodeSpec
    from ..sim.lockstep import ChunkSchedule
    from ..sim.policies import FailureModes

    ep = Episode.from_dict(episode)
    robot_over = tuple(p for p in ep.overrides if p[0] in _ROBOT_KEYS)
    harness, base, params = _harness(ep.sim, ep.robot, robot_over)
    node_keys = {f.name for f in dataclasses.fields(WatchdogConfig)}
    node_over = {k: v for k, v in ep.overrides if k in node_keys}
    if node_over and not ep.schedule:
        raise ValueError(f"{ep.key}: {sorted(node_over)} are parameters of the node's execution path: the "
                         "protocol needs 'schedules' for them to act")
    config = base.replace(**{k: (list(v) if isinstance(v, tuple) else v) for k, v in ep.overrides
                             if k not in node_keys})
    spec = EpisodeSpec(config.mode, ep.layout, ep.seed, FailureModes.parse(ep.failures), ep.max_steps,
                       ChunkSchedule.parse(ep.schedule) if ep.schedule else None, ep.policy)
    t0, c0 = time.perf_counter(), time.process_time()
    log = harness.run(spec, config=config, node_params=node_over)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return episode_row(ep, log, wall, cpu)


def episode_row(ep: Episode, log, wall_s: float, cpu_s: float) -> dict:
    """The result row of one episode: its identity, the paper's metrics and ours."""
    m = log.metrics or {}
    steps = int(log.steps)
    duration = steps * float(log.policy_period)
    cj = float(m.get("cumulative_jerk", math.nan))
    true_phase = np.asarray(log.true_phase, dtype=int)
    residual = np.asarray(log.residual_norm, dtype=float)
    residual = residual[np.isfinite(residual)]
    overhead = np.asarray(log.overhead_us, dtype=float)
    overhead = overhead[np.isfinite(overhead)]  # (a lockstep log's idle slots refined nothing: NaN)
    changes = np.asarray(getattr(log, "changes", ()), dtype=np.int64)
    raw = np.asarray(log.raw_action, dtype=float)
    refined = np.asarray(log.refined_action, dtype=float)
    row = ep.as_dict()
    row.update(
        success=float(log.success),
        stability=_f(m.get("stability")),
        precision=_f(m.get("precision")),
        efficiency=_f(m.get("efficiency")),
        cumulative_jerk=cj,
        # Cumulative jerk grows with episode length; its time average does not, so modes that
        # finish at different times compare on it (the report's jerk).
        mean_jerk=cj / duration if duration > 0 else math.nan,
        phase_accuracy=_f(m.get("phase_accuracy")),
        phase_confusion=m.get("phase_confusion"),
        placement_error=_f(m.get("placement_error")),
        end=str(m.get("end", "")),
        steps=steps,
        # The object was lifted and carried at some point (true phase transport): grasp success,
        # the first half of the task.
        grasped=float(bool(true_phase.size and np.any(true_phase == 2))),
        residual_mean=float(residual.mean()) if residual.size else math.nan,
        residual_p95=float(np.percentile(residual, 95)) if residual.size else math.nan,
        overhead_p50_us=float(np.median(overhead)) if overhead.size else math.nan,
        # What the refinement did: the fraction of steps each Change bit was set (bits never set
        # left out), and how far it moved the position action (mean |refined - raw|, units).
        change_rates=_change_rates(changes),
        action_change=float(np.linalg.norm(refined[:, :3] - raw[:, :3], axis=1).mean()) if len(raw) else math.nan,
        wall_s=float(wall_s),
        cpu_s=float(cpu_s),
        code=_code_version(),
        host=os.uname().nodename,
        pid=os.getpid(),
    )
    # Through the node's execution path (sim.lockstep): the chunk figures.
    for k in ("startup_time", "idle_time", "seams", "seam_jerk", "between_seam_jerk", "skipped_late",
              "superseded", "action_timeouts"):
        if k in m:
            row[k] = _f(m[k])
    return row


def _change_rates(changes: np.ndarray) -> dict:
    from ..core.types import Change

    if not changes.size:
        return {}
    rates = {}
    for c in Change:
        if c:
            n = int(np.count_nonzero(changes & int(c)))
            if n:
                rates[c.name.lower()] = n / changes.size
    return rates


def _code_version() -> str:
    global _CODE_VERSION
    if _CODE_VERSION is None:
        _CODE_VERSION = code_version()
    return _CODE_VERSION


def _f(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def results_path(out: Path, sim: str) -> Path:
    return Path(out) / f"episodes-{sim}.jsonl"


def _jsonl(path: Path) -> list[tuple[str, dict]]:
    """(line, record) of each whole line of a JSON-lines file; a torn line (an interrupted
    write) is skipped."""
    out = []
    for line in Path(path).read_text().splitlines():
        try:
            out.append((line, json.loads(line)))
        except json.JSONDecodeError:
            continue
    return out


def load_rows(out: Path) -> list[dict]:
    """Every result row in ``out`` (all sims); a torn last line (an interrupted write) is skipped."""
    return [row for p in sorted(Path(out).glob("episodes-*.jsonl")) for _, row in _jsonl(p)]


class Progress:
    """Episodes done, rate and time left, on stderr (one line, rewritten on a terminal;
    every 10 % otherwise)."""

    def __init__(self, total: int, label: str = "evaluate", stream=None, clock: Callable[[], float] = time.monotonic):
        self.total, self.label, self.stream, self.clock = total, label, stream or sys.stderr, clock
        self.done = 0
        self.t0 = clock()
        self._tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self._last_decile = -1

    def update(self, n: int = 1) -> str:
        self.done += n
        elapsed = self.clock() - self.t0
        rate = self.done / elapsed if elapsed > 0 else 0.0
        left = (self.total - self.done) / rate if rate > 0 else math.inf
        eta = "?" if not math.isfinite(left) else f"{int(left // 60)}m{int(left % 60):02d}s"
        line = (f"[{self.label}] {self.done}/{self.total} episodes  {rate:.2f} ep/s  "
                f"elapsed {int(elapsed // 60)}m{int(elapsed % 60):02d}s  left {eta}")
        decile = int(10 * self.done / max(1, self.total))
        if self._tty:
            self.stream.write("\r" + line + ("\n" if self.done >= self.total else ""))
            self.stream.flush()
        elif decile != self._last_decile or self.done >= self.total:
            self._last_decile = decile
            self.stream.write(line + "\n")
            self.stream.flush()
        return line


def pending(plan: Plan, out: Path, sims: Optional[Iterable[str]] = None) -> list[Episode]:
    """Episodes of the plan not yet in the results (resume), optionally of some sims only."""
    done = {r.get("key") for r in load_rows(out)}
    keep = set(sims) if sims else None
    return [e for e in plan.episodes if e.key not in done and (keep is None or e.sim in keep)]


def run(episodes: list[Episode], out: Path, workers: int = 1, ray_address: Optional[str] = None,
        progress: bool = True) -> dict:
    """Run ``episodes`` and append their rows to the results in ``out``.

    Args:
        episodes: What to run (typically :func:`pending`).
        out: Results folder (created).
        workers: Local worker processes (1 = in this process, no pool).
        ray_address: Run on Ray instead: an address for ``ray.init(address=...)``, or "local"
            to start a local Ray instance.
        progress: Show the progress line.

    Returns:
        The speed record appended to ``runs.jsonl``.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = {}
    bar = Progress(len(episodes)) if progress and episodes else None
    worker_time = 0.0
    t0 = time.perf_counter()

    def write(row: dict) -> None:
        nonlocal worker_time
        f = files.get(row["sim"])
        if f is None:
            path = results_path(out, row["sim"])
            torn = path.exists() and path.stat().st_size > 0 and not path.read_bytes().endswith(b"\n")
            f = files[row["sim"]] = open(path, "a")
            if torn:  # an interrupted write left half a line: end it, so this row stays whole
                f.write("\n")
        f.write(json.dumps(row) + "\n")
        f.flush()
        worker_time += row["wall_s"]
        if bar:
            bar.update()

    tasks = [e.as_dict() for e in episodes]
    # An episode that raises is reported and left out of the results (a rerun retries it).
    errors: list[tuple[str, str]] = []
    try:
        backend = _execute(tasks, workers, ray_address, write, errors)
    finally:
        for f in files.values():
            f.close()
    wall = time.perf_counter() - t0
    record = {"time": time.time(), "backend": backend, "workers": workers if not ray_address else None,
              "episodes": len(tasks), "wall_s": wall, "worker_s": worker_time,
              "episodes_per_worker_s": len(tasks) / worker_time if worker_time > 0 else math.nan,
              "speedup": worker_time / wall if wall > 0 and tasks else math.nan,
              "cpus": os.cpu_count(), "errors": len(errors)}
    for key, err in errors[:5]:
        print(f"[evaluate] episode {key} raised {err}; not recorded (rerun to retry)", file=sys.stderr)
    if tasks:
        with open(out / "runs.jsonl", "a") as f:
            f.write(json.dumps(record) + "\n")
    return record


def _execute(tasks: list[dict], workers: int, ray_address: Optional[str], on_row: Callable[[dict], None],
             errors: list) -> str:
    """Run ``tasks`` (episode dicts) serially, on a local spawn pool or on Ray; ``on_row`` gets each
    result row as it arrives, ``errors`` each (key, error) of an episode that raised. Returns the backend."""
    if not tasks:
        return "serial"
    if ray_address:
        _run_ray(tasks, ray_address, on_row, errors)
        return f"ray:{ray_address}"
    if workers > 1:
        import multiprocessing as mp
        # spawn: a clean interpreter per worker (MuJoCo and Pinocchio state never forked).
        with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
            futures = {pool.submit(run_episode, t): t for t in tasks}
            for fut in as_completed(futures):
                try:
                    on_row(fut.result())
                except Exception as e:  # noqa: BLE001 - one bad episode must not end the sweep
                    errors.append((futures[fut]["key"], repr(e)))
        return f"processes:{workers}"
    for t in tasks:
        try:
            on_row(run_episode(t))
        except Exception as e:  # noqa: BLE001
            errors.append((t["key"], repr(e)))
    return "serial"


def drop_variants(out: Path, patterns: Iterable[str], sims: Optional[Iterable[str]] = None) -> int:
    """Delete the rows of every variant matching one of ``patterns`` (fnmatch, e.g.
    ``actionground_adaptive,adaptive_*``) from the results in ``out``, so the next run redoes
    them (after a change that alters what those variants do); ``sims`` limits it to those sims'
    results. Returns the rows dropped."""
    import fnmatch

    pats = [p for p in patterns if p]
    dropped = 0
    wanted = set(sims) if sims else None
    for path in sorted(Path(out).glob("episodes-*.jsonl")):
        if wanted is not None and path.stem[len("episodes-"):] not in wanted:
            continue
        keep = []
        for line, row in _jsonl(path):  # a torn line is dropped: it is redone anyway
            if any(fnmatch.fnmatchcase(str(row.get("variant")), p) for p in pats):
                dropped += 1
            else:
                keep.append(line)
        tmp = path.with_suffix(".tmp")
        tmp.write_text("".join(k + "\n" for k in keep))
        tmp.replace(path)
    return dropped


#: Row fields that say how an episode ran, not what it gave (never compared by :func:`verify`).
_RUN_FIELDS = frozenset({"wall_s", "cpu_s", "overhead_p50_us", "code", "host", "pid"})


def same_result(a: dict, b: dict) -> list[str]:
    """The result fields of the stored row ``a`` in which the rerun row ``b`` differs (NaN
    equals NaN); [] if none. Fields only ``b`` has (a metric added since ``a`` was written)
    are new information, not a different result, and are not compared."""
    diff = []
    for k in sorted(set(a) - _RUN_FIELDS):
        if json.dumps(a.get(k), sort_keys=True) != json.dumps(b.get(k), sort_keys=True):
            diff.append(k)
    return diff


def verify(out: Path, sims: Iterable[str], per_variant: int, workers: int = 1,
           ray_address: Optional[str] = None) -> list[dict]:
    """Re-run a sample of the rows an older code version wrote and compare them with the rows.

    For each (sim, robot, old version, variant), up to ``per_variant`` rows (evenly spread over
    its sorted keys) run again under the current code. One record per (sim, robot, old version)
    goes to ``<out>/verified.jsonl``: how many were checked, how many reproduced every result
    field exactly, the keys (and fields) that did not. The report treats a version whose every
    check reproduced as the current one (an edit that changes nothing need not redo a sweep),
    and keeps warning about any other. Returns the records.
    """
    from collections import defaultdict

    current = _code_version()
    keep = set(sims)
    groups: dict = defaultdict(list)
    for r in load_rows(out):
        if r["sim"] in keep and r.get("code") != current:
            groups[(r["sim"], r["robot"], r.get("code", "?"), r["variant"])].append(r)
    old_rows: dict = {}
    for rows in groups.values():
        rows.sort(key=lambda r: r["key"])
        n = min(per_variant, len(rows))
        for i in range(n):
            r = rows[(i * len(rows)) // n]
            old_rows[r["key"]] = r
    # schedule, policy: a lockstep or learned stand-in row reruns as itself (rows without them: direct, expert)
    fields = ("sim", "robot", "variant", "overrides", "layout", "seed", "failures", "max_steps", "schedule", "policy")
    episodes = {key: Episode.from_dict({k: r[k] for k in fields if k in r}) for key, r in old_rows.items()}
    tasks = [e.as_dict() for e in episodes.values()]
    new_rows: dict = {}
    errors: list = []
    bar = Progress(len(tasks), label="verify") if tasks else None

    def got(row: dict) -> None:
        new_rows[row["key"]] = row
        if bar:
            bar.update()

    _execute(tasks, workers, ray_address, got, errors)
    records: dict = {}
    for key, old in old_rows.items():
        g = (old["sim"], old["robot"], old.get("code", "?"))
        rec = records.setdefault(g, {"time": time.time(), "sim": g[0], "robot": g[1], "old": g[2], "new": current,
                                     "checked": 0, "identical": 0, "mismatched": []})
        rec["checked"] += 1
        new = new_rows.get(episodes[key].key)
        diff = ["(raised)"] if new is None else same_result(old, new)
        if diff:
            rec["mismatched"].append({"key": key, "fields": diff})
        else:
            rec["identical"] += 1
    if records:
        with open(Path(out) / "verified.jsonl", "a") as f:
            for rec in records.values():
                f.write(json.dumps(rec) + "\n")
    return list(records.values())


def load_verified(out: Path) -> list[dict]:
    """The records :func:`verify` wrote (oldest first)."""
    path = Path(out) / "verified.jsonl"
    return [rec for _, rec in _jsonl(path)] if path.exists() else []


def _run_ray(tasks: list[dict], address: str, write: Callable[[dict], None], errors: list) -> None:
    """The same episodes as Ray tasks (one CPU each); rows are written as they arrive."""
    try:
        import ray
    except ImportError:
        raise RuntimeError("--ray needs Ray: pip install 'actionground_ros[ray]' (or ray[default])") from None
    started_here = not ray.is_initialized()
    if started_here:
        ray.init(address=None if address == "local" else address, include_dashboard=False,
                 log_to_driver=False, ignore_reinit_error=True)
    try:
        remote = ray.remote(num_cpus=1)(run_episode)
        refs = {remote.remote(t): t for t in tasks}
        waiting = list(refs)
        while waiting:
            done, waiting = ray.wait(waiting, num_returns=1)
            try:
                write(ray.get(done[0]))
            except Exception as e:  # noqa: BLE001 - as in the local pool
                errors.append((refs[done[0]]["key"], repr(e)))
    finally:
        if started_here:
            ray.shutdown()
