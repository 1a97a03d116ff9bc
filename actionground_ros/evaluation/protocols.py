"""Evaluation protocols: a YAML file of named variants and protocols, expanded into episodes.

A file (``config/evaluation.yaml`` is the default, ``config/evaluation_smoke.yaml`` the CI
smoke) has three parts::

    defaults:                 # any protocol key, used where a protocol does not set it
      sims: [scene]           # scene: our MuJoCo pick-and-place; libero: LIBERO-Spatial (Panda)
      robots: [piper, panda]
      layouts: "0-9"          # scene layouts, or LIBERO task indices
      seeds: "0-4"            # layout jitter + policy noise seed (LIBERO: init-state index)
      max_steps: 300
    variants:                 # name -> corrector parameters over config/<robot>.yaml
      baseline: {mode: baseline}
      el_gated: {mode: actionground_el, blend.gated: true,
                 per_robot: {piper: {blend.residual_eps: 0.6}}}
    protocols:                # name -> what to run and how the report reads it
      noise_sweep:
        kind: noise_sweep     # modes | noise_sweep | placement_bias | variants | chunks | error_models
                              # (chunks: seam strategies x schedules; error_models: growth over 'none')
        title: ...
        variants: [baseline, actionground_adaptive]
        noise: [0, 0.1, 0.4]  # noise_sweep: one failures cell per level
        failures: [none]      # other kinds: the failure specs (sim.policies.FailureModes.parse)
        schedules: ["H=16,k=8,latency=0.3"]  # optional: run through the node's execution path
                              # (sim.lockstep.ChunkSchedule.parse; a cell per schedule); a variant
                              # may then set the node's chunk_seam (any WatchdogConfig field)
        baselines:            # noise_sweep: a variant's own reference where it is not `baseline`
          adaptive_joint: baseline_joint   # (e.g. the same action interface in baseline mode)
        policy: expert        # the stand-in: expert, learned or learned_chunk (sim.learned)

An :class:`Episode` is one run; its :attr:`Episode.key` names it uniquely, so protocols
that need the same episode share it (run once) and an interrupted evaluation resumes by
skipping keys already in the results. :attr:`Episode.cell` is the pairing key: the same
sim, robot, layout, seed and failure draw across variants.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping, Optional

import yaml

from ..sim.harness import parse_range
from ..sim.lockstep import ChunkSchedule
from ..sim.learned import POLICIES
from ..sim.policies import FailureModes

KINDS = ("modes", "noise_sweep", "placement_bias", "variants", "chunks", "error_models")
SIMS = ("scene", "libero")
ROBOTS = ("piper", "panda")
_PROTOCOL_KEYS = {"kind", "title", "description", "variants", "noise", "failures", "sims", "robots",
                  "layouts", "seeds", "max_steps", "baseline", "baselines", "schedules", "policy"}


class ProtocolError(ValueError):
    """A protocol file that cannot be run; the message names the key and the fix."""


@dataclass(frozen=True)
class Episode:
    """One episode of the evaluation.

    Attributes:
        sim: "scene" or "libero".
        robot: "piper" or "panda" (LIBERO: panda).
        variant: Variant name (a key of the file's ``variants``).
        overrides: The variant's corrector parameters for this robot, sorted (key, value) pairs.
        layout: Scene layout or LIBERO task index.
        seed: Seed (scene: jitter and noise; LIBERO: init-state index and noise).
        failures: FailureModes spec ("none", "noise=0.2", ...).
        max_steps: Policy steps before the episode is cut.
        schedule: ``ChunkSchedule.spec`` of a lockstep episode (the node's execution path), or
            "" (the direct path; keys and rows of such episodes carry no schedule).
        policy: The stand-in (``sim.learned.POLICIES``): "expert", "learned", "learned_chunk".
    """

    sim: str
    robot: str
    variant: str
    overrides: tuple
    layout: int
    seed: int
    failures: str
    max_steps: int
    schedule: str = ""
    policy: str = "expert"

    @property
    def key(self) -> str:
        """Unique name of the run (what resume matches on; the expert's keys are those of the
        results from before the learned stand-in, which stay valid)."""
        over = ",".join(f"{k}={v}" for k, v in self.overrides)
        key = f"{self.sim}/{self.robot}/{self.variant}[{over}]/L{self.layout}/s{self.seed}/{self.failures}/{self.max_steps}"
        key = f"{key}/{self.schedule}" if self.schedule else key
        return key if self.policy == "expert" else f"{key}/{self.policy}"

    @property
    def cell(self) -> tuple:
        """Pairing key: what two variants share when compared on the same draw."""
        return (self.sim, self.robot, self.layout, self.seed, self.failures, self.schedule, self.policy)

    def as_dict(self) -> dict:
        d = {"sim": self.sim, "robot": self.robot, "variant": self.variant,
             "overrides": [list(p) for p in self.overrides], "layout": self.layout, "seed": self.seed,
             "failures": self.failures, "max_steps": self.max_steps, "key": self.key}
        if self.schedule:
            d["schedule"] = self.schedule
        if self.policy != "expert":
            d["policy"] = self.policy
        return d

    @classmethod
    def from_dict(cls, d: Mapping) -> "Episode":
        return cls(d["sim"], d["robot"], d["variant"], tuple(tuple(p) for p in d["overrides"]), int(d["layout"]),
                   int(d["seed"]), d["failures"], int(d["max_steps"]), str(d.get("schedule", "")),
                   d.get("policy", "expert"))


@dataclass
class Protocol:
    """One protocol of the file, expanded."""

    name: str
    kind: str
    title: str
    description: str
    variants: list
    failures: list
    noise: list
    sims: list
    robots: list
    layouts: list
    seeds: list
    max_steps: int
    baseline: str
    policy: str = "expert"
    episodes: list = field(default_factory=list)
    #: variant -> the variant its growth and success are compared with, where not ``baseline``
    baselines: dict = field(default_factory=dict)
    #: ``ChunkSchedule.spec`` per cell ("": the direct path)
    schedules: list = field(default_factory=lambda: [""])

    def baseline_of(self, variant: str) -> str:
        """The variant ``variant`` is compared with (itself for a reference)."""
        return self.baselines.get(variant, self.baseline)

    def is_reference(self, variant: str) -> bool:
        """A variant others are compared with (``baseline`` or a value of ``baselines``)."""
        return variant == self.baseline or variant in self.baselines.values()


@dataclass
class Plan:
    """A loaded file: its protocols and the union of their episodes (deduplicated, in order)."""

    path: Optional[Path]
    variants: dict
    protocols: list
    episodes: list

    def protocol(self, name: str) -> Protocol:
        for p in self.protocols:
            if p.name == name:
                return p
        raise KeyError(name)


def load(path: str | Path, only: Optional[list] = None, sims: Optional[list] = None,
         robots: Optional[list] = None) -> Plan:
    """Read and expand a protocol file. ``only`` keeps the named protocols; ``sims`` and
    ``robots`` restrict every protocol. Every problem is reported at once (ProtocolError)."""
    p = Path(path)
    try:
        doc = yaml.safe_load(p.read_text())
    except (OSError, yaml.YAMLError) as e:
        raise ProtocolError(f"{p}: cannot read the protocol file ({e})") from None
    return expand(doc, only=only, sims=sims, robots=robots, path=p)


def expand(doc: Any, only: Optional[list] = None, sims: Optional[list] = None, robots: Optional[list] = None,
           path: Optional[Path] = None) -> Plan:
    """Expand a parsed protocol document (see the module docstring)."""
    where = str(path) if path else "protocol file"
    problems: list[str] = []
    if not isinstance(doc, Mapping):
        raise ProtocolError(f"{where}: must be a mapping with 'defaults', 'variants' and 'protocols'")
    unknown_top = sorted(set(doc) - {"defaults", "variants", "protocols", "output"})
    if unknown_top:
        problems.append(f"unknown top-level keys {unknown_top}; valid: defaults, variants, protocols, output")
    defaults = doc.get("defaults") or {}
    variants = doc.get("variants") or {}
    protos = doc.get("protocols") or {}
    if not isinstance(variants, Mapping) or not variants:
        problems.append("'variants' must map names to corrector parameters, e.g. baseline: {mode: baseline}")
        variants = {}
    if not isinstance(protos, Mapping) or not protos:
        problems.append("'protocols' must map names to protocols")
        protos = {}
    for name, v in variants.items():
        if not isinstance(v, Mapping) or "mode" not in v:
            problems.append(f"variants.{name}: needs at least 'mode', e.g. {{mode: baseline}}")
    if only:
        missing = sorted(set(only) - set(protos))
        if missing:
            problems.append(f"--only {missing}: no such protocol; choose from {sorted(protos)}")
    protocols: list[Protocol] = []
    for name, spec in protos.items():
        if only and name not in only:
            continue
        if not isinstance(spec, Mapping):
            problems.append(f"protocols.{name}: must be a mapping")
            continue
        merged = {**defaults, **spec}
        bad = sorted(set(merged) - _PROTOCOL_KEYS)
        if bad:
            problems.append(f"protocols.{name}: unknown keys {bad}; valid: {sorted(_PROTOCOL_KEYS)}")
        kind = merged.get("kind", "variants")
        if kind not in KINDS:
            problems.append(f"protocols.{name}.kind={kind!r}: choose from {list(KINDS)}")
        names = list(merged.get("variants") or [])
        for v in names:
            if v not in variants:
                problems.append(f"protocols.{name}.variants: {v!r} is not defined under 'variants'")
        base = merged.get("baseline", "baseline")
        baselines = merged.get("baselines") or {}
        if not isinstance(baselines, Mapping):
            problems.append(f"protocols.{name}.baselines: must map a variant to its reference variant")
            baselines = {}
        elif baselines and kind != "noise_sweep":
            problems.append(f"protocols.{name}.baselines: only a noise_sweep reads it (kind is {kind!r})")
        for v, ref in baselines.items():
            for which, x in (("variant", v), ("reference", ref)):
                if x not in names:
                    problems.append(f"protocols.{name}.baselines: {which} {x!r} is not one of the protocol's variants")
        try:
            failures = [FailureModes.parse(str(f)).spec for f in (merged.get("failures") or ["none"])]
            noise = [float(x) for x in (merged.get("noise") or [])]
            if kind == "noise_sweep":
                if not noise:
                    problems.append(f"protocols.{name}: a noise_sweep needs 'noise: [levels]'")
                # every other option of the spec kept (coarse_place, the error models, ...)
                failures = [replace(FailureModes.parse(f), noise=s).spec for f in failures for s in noise]
            proto_sims = [s for s in merged.get("sims", ["scene"]) if not sims or s in sims]
            proto_robots = [r for r in merged.get("robots", list(ROBOTS)) if not robots or r in robots]
            layouts = parse_range(str(merged.get("layouts", "0-9")))
            seeds = parse_range(str(merged.get("seeds", "0")))
            max_steps = int(merged.get("max_steps", 300))
            schedules = [ChunkSchedule.parse(str(s)).spec for s in (merged.get("schedules") or [])] or [""]
        except (ValueError, TypeError) as e:
            problems.append(f"protocols.{name}: {e}")
            continue
        policy = str(merged.get("policy", "expert"))
        if policy not in POLICIES:
            problems.append(f"protocols.{name}.policy={policy!r}: choose from {list(POLICIES)}")
        elif policy != "expert" and "libero" in proto_sims:
            problems.append(f"protocols.{name}.policy={policy!r}: the learned stand-in is trained in the scene "
                            "only; set sims: [scene]")
        for s in proto_sims:
            if s not in SIMS:
                problems.append(f"protocols.{name}.sims: {s!r}; choose from {list(SIMS)}")
        for r in proto_robots:
            if r not in ROBOTS:
                problems.append(f"protocols.{name}.robots: {r!r}; choose from {list(ROBOTS)}")
        if schedules != [""] and "libero" in proto_sims:
            problems.append(f"protocols.{name}: schedules run in the scene harness only; set sims: [scene]")
        protocols.append(Protocol(name, kind, str(merged.get("title", name)), str(merged.get("description", "")),
                                  names, failures, noise, proto_sims, proto_robots, layouts, seeds, max_steps, base,
                                  baselines={str(k): str(v) for k, v in baselines.items()}, schedules=schedules,
                                  policy=policy))
    if problems:
        raise ProtocolError(f"{where}:\n  - " + "\n  - ".join(problems))
    seen: dict[str, Episode] = {}
    for proto in protocols:
        for sim in proto.sims:
            # LIBERO-Spatial has the Panda only.
            robots_here = [r for r in proto.robots if r == "panda"] if sim == "libero" else proto.robots
            for robot in robots_here:
                for v in proto.variants:
                    over = variant_overrides(variants[v], robot)
                    for f in proto.failures:
                        for sched in proto.schedules:
                            for lay in proto.layouts:
                                for seed in proto.seeds:
                                    ep = Episode(sim, robot, v, over, lay, seed, f, proto.max_steps, sched, proto.policy)
                                    proto.episodes.append(ep)
                                    seen.setdefault(ep.key, ep)
    return Plan(path, dict(variants), protocols, list(seen.values()))


def variant_overrides(spec: Mapping, robot: str) -> tuple:
    """A variant's flat corrector parameters for ``robot`` (``per_robot`` merged), sorted pairs."""
    flat = {k: v for k, v in spec.items() if k != "per_robot"}
    flat.update((spec.get("per_robot") or {}).get(robot, {}) or {})
    return tuple(sorted((str(k), _hashable(v)) for k, v in flat.items()))


def _hashable(v: Any) -> Any:
    return tuple(v) if isinstance(v, list) else v
