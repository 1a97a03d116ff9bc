"""scripts/evaluate: run the evaluation protocols and write the report.

    python -m actionground_ros.evaluation [CONFIG] [--out DIR] [--workers N] [--ray ADDRESS]
                                          [--only P1,P2] [--robots piper] [--sims scene] [--fresh]
                                          [--redo VARIANTS] [--verify N]

CONFIG defaults to config/evaluation.yaml of this package; results go to the file's
``output`` (default docs/results). An interrupted run resumes: rerun the same command.
Episodes on LIBERO-Spatial run in the .venv-libero interpreter (scripts/install_libero)
when this one lacks LIBERO; without either they are skipped with a note.
"""

from __future__ import annotations

import argparse
import os
import shlex
import subprocess
import sys
from pathlib import Path
from typing import Optional, Sequence

from ..paths import config_path
from . import protocols, report, runner

ROOT = Path(__file__).resolve().parents[2]


def _libero_here() -> bool:
    try:
        import libero  # noqa: F401
        return True
    except ImportError:
        return False


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("config", nargs="?", help="protocol file (default: config/evaluation.yaml)")
    ap.add_argument("--out", help="results folder (default: the file's 'output', else docs/results)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="local worker processes (default: all cores)")
    ap.add_argument("--ray", metavar="ADDRESS", help="run on a Ray cluster (ray.init(address=...)); 'local' starts one here")
    ap.add_argument("--only", help="comma-separated protocol names")
    ap.add_argument("--robots", help="comma-separated robots (piper, panda)")
    ap.add_argument("--sims", help="comma-separated sims (scene, libero)")
    ap.add_argument("--fresh", action="store_true", help="delete the folder's results first (no resume)")
    ap.add_argument("--no-report", action="store_true", help="run only (used for the LIBERO interpreter)")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--report-only", action="store_true", help="write the report from the results there, run nothing")
    ap.add_argument("--redo", metavar="VARIANTS",
                    help="comma-separated variant names or patterns (adaptive_*) whose rows are deleted and rerun")
    ap.add_argument("--verify", type=int, default=0, metavar="N",
                    help="rerun N rows per variant written by an older code version and record whether they "
                         "reproduce (docs/evaluation.md); the report then counts a reproduced version as this one")
    ap.add_argument("--provenance", default="", help="text printed beside a mixed-code-version warning (what is known)")
    args = ap.parse_args(argv)
    if args.workers < 1:
        ap.error("--workers must be >= 1")
    if args.verify < 0:
        ap.error("--verify must be >= 0")
    path = Path(args.config) if args.config else Path(config_path("evaluation.yaml"))
    split = lambda s: [x.strip() for x in s.split(",") if x.strip()] if s else None  # noqa: E731
    try:
        plan = protocols.load(path, only=split(args.only), sims=split(args.sims), robots=split(args.robots))
    except protocols.ProtocolError as e:
        print(f"evaluate: {e}", file=sys.stderr)
        return 2
    import yaml
    out = Path(args.out or (yaml.safe_load(path.read_text()) or {}).get("output") or "docs/results")
    if args.fresh and out.exists():
        for p in list(out.glob("episodes-*.jsonl")) + [out / "runs.jsonl"]:
            if p.exists():
                p.unlink()
    libero_sims = {e.sim for e in plan.episodes} & {"libero"}
    local_sims = ["scene"] + (["libero"] if libero_sims and _libero_here() else [])
    if args.redo and not args.report_only:
        n = runner.drop_variants(out, split(args.redo), sims=split(args.sims))
        print(f"[evaluate] --redo: dropped {n} rows of {args.redo}", file=sys.stderr)
    if args.verify and not args.report_only:
        # Only the sims of this plan that run in this interpreter (the LIBERO one gets --sims libero).
        planned = {e.sim for e in plan.episodes}
        for rec in runner.verify(out, [s for s in local_sims if s in planned], args.verify, workers=args.workers,
                                 ray_address=args.ray):
            print(f"[evaluate] verify {rec['sim']}/{rec['robot']} rows of code {rec['old']}: {rec['identical']} of "
                  f"{rec['checked']} reproduced exactly under {rec['new']}"
                  + (f"; differ: {rec['mismatched'][:3]}" if rec["mismatched"] else ""), file=sys.stderr)
    todo = [] if args.report_only else runner.pending(plan, out, sims=local_sims)
    print(f"[evaluate] {len(plan.episodes)} episodes in {len(plan.protocols)} protocols; "
          f"{len(plan.episodes) - len(runner.pending(plan, out))} already done; running {len(todo)} here "
          f"({'ray ' + args.ray if args.ray else str(args.workers) + ' workers'})", file=sys.stderr)
    runner.run(todo, out, workers=args.workers, ray_address=args.ray, progress=not args.no_progress)
    note = ""
    if libero_sims and not _libero_here() and not args.report_only:
        note = _run_libero_elsewhere(path, out, args)
    if args.no_report:
        return 0
    default = Path(config_path("evaluation.yaml")).resolve()
    named = args.config and Path(args.config).resolve() != default
    command = "scripts/evaluate" + (f" {shlex.quote(str(args.config))}" if named else "") + \
        "".join(f" --{k} {shlex.quote(str(v))}" for k, v in (("only", args.only), ("robots", args.robots),
                                                              ("sims", args.sims)) if v)
    rep = report.write(plan, runner.load_rows(out), out, command=command, note=note, provenance=args.provenance,
                       verified=runner.load_verified(out), current=runner.code_version())
    print(f"[evaluate] report: {rep}", file=sys.stderr)
    return 0


def _run_libero_elsewhere(path: Path, out: Path, args) -> str:
    """LIBERO needs MuJoCo 3.3.7 (its own venv): run those episodes there, same code, same folder."""
    py = ROOT / ".venv-libero" / "bin" / "python"
    if not py.exists():
        msg = "LIBERO-Spatial episodes skipped: run scripts/install_libero first"
        print(f"[evaluate] {msg}", file=sys.stderr)
        return msg
    cmd = [str(py), "-m", "actionground_ros.evaluation", str(path), "--out", str(out), "--sims", "libero",
           "--workers", str(args.workers), "--no-report"]
    for k in ("only", "robots"):
        if getattr(args, k):
            cmd += [f"--{k}", getattr(args, k)]
    if args.verify:  # --redo has already dropped the rows of every sim here
        cmd += ["--verify", str(args.verify)]
    if args.ray:
        cmd += ["--ray", args.ray]
    if args.no_progress:
        cmd.append("--no-progress")
    print(f"[evaluate] LIBERO-Spatial episodes in {py}", file=sys.stderr)
    rc = subprocess.call(cmd, cwd=str(ROOT))
    return "" if rc == 0 else f"the LIBERO-Spatial run exited with {rc}; its episodes may be incomplete"


if __name__ == "__main__":
    raise SystemExit(main())
