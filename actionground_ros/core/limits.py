"""Limit envelope: the intersection of every limit source, minus a margin.

Sources disagree (``reference/robot_limits.md``, ``piper_can_protocol.md``):
URDF, vendor SDK and firmware tables each give position, velocity,
acceleration and sometimes jerk limits. The envelope takes, per joint, the
tightest value any source gives, ignoring values that cannot be limits (zero,
negative or non-finite velocity, as in the Piper URDF's ``velocity="0"``), and
records what it ignored. A quantity no source gives is an error unless the
caller supplies a default.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping, Optional, Sequence

import numpy as np

from .errors import RobotModelError


@dataclass(frozen=True)
class LimitSource:
    """Per-joint limits from one source. Missing joints or None mean "not given".

    Attributes:
        name: Where the numbers come from (shown in notes and errors).
        position: joint -> (lower, upper) [rad or m].
        velocity: joint -> max |qd| [rad/s].
        acceleration: joint -> max |qdd| [rad/s^2].
        jerk: joint -> max |qddd| [rad/s^3].
    """

    name: str
    position: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    velocity: Mapping[str, float] = field(default_factory=dict)
    acceleration: Mapping[str, float] = field(default_factory=dict)
    jerk: Mapping[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class LimitEnvelope:
    """Joint limits every emitted command must satisfy (margins applied).

    Attributes:
        joint_names: Joints covered, in the corrector's arm order.
        lower: Lower position bound [rad], shape (n,).
        upper: Upper position bound [rad], shape (n,).
        velocity: Max |qd| [rad/s], shape (n,).
        acceleration: Max |qdd| [rad/s^2], shape (n,).
        jerk: Max |qddd| [rad/s^3], shape (n,), or None when no source limits jerk.
        notes: Values ignored while intersecting, and why.
        hard_lower: Lower position bound before the margin [rad], shape (n,) (the
            intersected sources' own limit; None when not built by :meth:`intersect`).
        hard_upper: As ``hard_lower``, upper bound.
        hard_velocity: Velocity limit before ``velocity_fraction`` [rad/s], shape (n,).
    """

    joint_names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: Optional[np.ndarray]
    notes: tuple[str, ...] = ()
    hard_lower: Optional[np.ndarray] = None
    hard_upper: Optional[np.ndarray] = None
    hard_velocity: Optional[np.ndarray] = None

    @classmethod
    def intersect(
        cls,
        joint_names: Sequence[str],
        sources: Sequence[LimitSource],
        position_margin: float = 0.0,
        velocity_fraction: float = 1.0,
        acceleration_fraction: float = 1.0,
        jerk_fraction: float = 1.0,
        default_acceleration: Optional[float] = None,
    ) -> "LimitEnvelope":
        """Intersect sources per joint and apply margins.

        Args:
            joint_names: Joints to cover.
            sources: Limit sources; every joint needs a position and a
                velocity limit from at least one of them.
            position_margin: Subtracted from both ends of the position range [rad].
            velocity_fraction: Scale of the intersected velocity limit.
            acceleration_fraction: Scale of the intersected acceleration limit.
            jerk_fraction: Scale of the intersected jerk limit.
            default_acceleration: Used where no source gives one [rad/s^2];
                if None, a missing acceleration limit is an error.

        Raises:
            RobotModelError: a joint lacks a limit, or the margin leaves an
                empty range.
        """
        n = len(joint_names)
        lower = np.full(n, -np.inf)
        upper = np.full(n, np.inf)
        vel = np.full(n, np.inf)
        acc = np.full(n, np.inf)
        jerk = np.full(n, np.inf)
        notes: list[str] = []
        for i, j in enumerate(joint_names):
            for src in sources:
                if j in src.position:
                    lo, hi = src.position[j]
                    if math.isfinite(lo) and math.isfinite(hi) and lo < hi:
                        lower[i] = max(lower[i], lo)
                        upper[i] = min(upper[i], hi)
                    else:
                        notes.append(f"{src.name}: ignored position limit {lo}..{hi} of {j}")
                for table, out, what in ((src.velocity, vel, "velocity"),
                                         (src.acceleration, acc, "acceleration"),
                                         (src.jerk, jerk, "jerk")):
                    if j in table:
                        v = table[j]
                        if v is not None and math.isfinite(v) and v > 0:
                            out[i] = min(out[i], v)
                        else:
                            notes.append(f"{src.name}: ignored {what} limit {v} of {j} (not a positive finite number)")
        problems = []
        for i, j in enumerate(joint_names):
            if not (math.isfinite(lower[i]) and math.isfinite(upper[i])):
                problems.append(f"{j}: no source gives a position limit")
            elif upper[i] - lower[i] <= 2 * position_margin:
                problems.append(f"{j}: range {lower[i]:.4f}..{upper[i]:.4f} is empty after "
                                f"execution.position_margin = {position_margin}")
            if not math.isfinite(vel[i]):
                problems.append(f"{j}: no source gives a valid velocity limit")
            if not math.isfinite(acc[i]):
                if default_acceleration is None:
                    problems.append(f"{j}: no source gives an acceleration limit "
                                    "(set execution.default_acceleration [rad/s^2])")
                else:
                    acc[i] = default_acceleration
                    notes.append(f"{j}: no acceleration limit in any source; using default {default_acceleration}")
        if problems:
            raise RobotModelError("limit envelope cannot be built:\n  - " + "\n  - ".join(problems))
        has_jerk = bool(np.all(np.isfinite(jerk)))
        if not has_jerk and np.any(np.isfinite(jerk)):
            partial = [j for j, v in zip(joint_names, jerk) if math.isfinite(v)]
            notes.append(f"jerk limits given only for {partial}: no jerk limit is enforced "
                         "(give one for every joint to enforce it)")
        return cls(
            joint_names=tuple(joint_names),
            lower=lower + position_margin,
            upper=upper - position_margin,
            velocity=vel * velocity_fraction,
            acceleration=acc * acceleration_fraction,
            jerk=jerk * jerk_fraction if has_jerk else None,
            notes=tuple(notes),
            hard_lower=lower.copy(),
            hard_upper=upper.copy(),
            hard_velocity=vel.copy(),
        )

    def contains(self, q: np.ndarray, tol: float = 0.0) -> bool:
        """True if every entry of q lies within the position bounds (+ tol)."""
        return bool(np.all(q >= self.lower - tol) and np.all(q <= self.upper + tol))


# ---------------------------------------------------------------------------------------------
# Where each limit comes from: exclusions with a reason, and per-source provenance
# ---------------------------------------------------------------------------------------------

#: The quantities :func:`limit_provenance` reports, in order.
PROVENANCE_QUANTITIES = ("lower", "upper", "velocity", "acceleration")


@dataclass(frozen=True)
class LimitExclusion:
    """One source (or one joint of it) left out of the intersection, and why.

    Attributes:
        source: The :attr:`LimitSource.name` left out.
        joint: The one joint left out, or None for every joint of the source.
        reason: Why (required: a source is left out on purpose, e.g. a known typo).
    """

    source: str
    joint: Optional[str]
    reason: str

    def __str__(self) -> str:
        return f"{self.source}{'.' + self.joint if self.joint else ''}: {self.reason}"


def parse_exclusions(text: str, source_names: Sequence[str], joint_names: Sequence[str],
                     parameter: str = "limit_exclusions") -> tuple[LimitExclusion, ...]:
    """Parse ``"source[.joint]: reason; ..."`` (empty: none).

    Args:
        text: The entries, separated by ``;``.
        source_names: The sources that can be left out.
        joint_names: The joints a ``source.joint`` entry may name.
        parameter: Named in the error (where to fix it).

    Raises:
        ValueError: listing every bad entry at once (unknown source or joint, missing reason).
    """
    out, problems = [], []
    for entry in (e.strip() for e in str(text).split(";")):
        if not entry:
            continue
        target, sep, reason = entry.partition(":")
        target, reason = target.strip(), reason.strip()
        source, _, joint = target.partition(".")
        if not sep or not reason:
            problems.append(f"{entry!r}: give a reason after ':' (e.g. 'urdf.joint1: typo of 2.618')")
            continue
        if source not in source_names:
            problems.append(f"{entry!r}: unknown source {source!r}; choose one of {list(source_names)}")
            continue
        if joint and joint not in joint_names:
            problems.append(f"{entry!r}: unknown joint {joint!r}; choose one of {list(joint_names)}")
            continue
        out.append(LimitExclusion(source, joint or None, reason))
    if problems:
        raise ValueError(f"{parameter}: " + "; ".join(problems))
    return tuple(out)


def exclude(sources: Sequence[LimitSource], exclusions: Sequence[LimitExclusion]) -> tuple[LimitSource, ...]:
    """The sources without what ``exclusions`` leave out (a whole source is dropped; a
    ``source.joint`` exclusion drops that joint's entries of the source)."""
    out = []
    for src in sources:
        mine = [e for e in exclusions if e.source == src.name]
        if any(e.joint is None for e in mine):
            continue
        joints = {e.joint for e in mine}
        if joints:
            src = LimitSource(src.name, *({j: v for j, v in table.items() if j not in joints}
                                          for table in (src.position, src.velocity, src.acceleration, src.jerk)))
        out.append(src)
    return tuple(out)


@dataclass(frozen=True)
class LimitProvenance:
    """One joint's limit of one quantity: each source's value and which one won.

    Attributes:
        joint: Joint name.
        quantity: One of :data:`PROVENANCE_QUANTITIES`.
        values: source name -> its value [rad, rad/s, rad/s^2]; None: the source does not give
            it, or gives a value that cannot be a limit (ignored, see the envelope's notes).
        excluded: source name -> the reason it was left out (for this joint).
        hard: The intersected value (before the margin / fraction).
        winners: The sources whose value is ``hard`` (ties: all of them).
        envelope: The value the envelope enforces (margin / fraction applied).
    """

    joint: str
    quantity: str
    values: Mapping[str, Optional[float]]
    excluded: Mapping[str, str]
    hard: float
    winners: tuple[str, ...]
    envelope: float

    def text(self) -> str:
        """E.g. ``"vendor 2.6179, urdf 2.6179, arm 2.618 -> 2.6179 (vendor, urdf); envelope 2.5679"``."""
        given = [f"{s} {v:.6g}" if v is not None else f"{s} -" for s, v in self.values.items()]
        given += [f"{s} excluded ({why})" for s, why in self.excluded.items()]
        return (f"{', '.join(given)} -> {self.hard:.6g} ({', '.join(self.winners)}); "
                f"envelope {self.envelope:.6g}")


def limit_provenance(envelope: LimitEnvelope, sources: Sequence[LimitSource],
                     exclusions: Sequence[LimitExclusion] = ()) -> tuple[LimitProvenance, ...]:
    """Per joint and quantity, every source's value and the winner(s) of ``envelope``.

    Args:
        envelope: Built by :meth:`LimitEnvelope.intersect` from ``exclude(sources, exclusions)``.
        sources: All sources, before the exclusions (so that left-out values are shown).
        exclusions: What was left out, and why.
    """
    out = []
    tables = {"velocity": "velocity", "acceleration": "acceleration"}
    for i, j in enumerate(envelope.joint_names):
        hard = {"lower": envelope.hard_lower[i], "upper": envelope.hard_upper[i],
                "velocity": envelope.hard_velocity[i] if envelope.hard_velocity is not None else envelope.velocity[i],
                "acceleration": None}
        enforced = {"lower": envelope.lower[i], "upper": envelope.upper[i], "velocity": envelope.velocity[i],
                    "acceleration": envelope.acceleration[i]}
        for q in PROVENANCE_QUANTITIES:
            values: dict[str, Optional[float]] = {}
            excluded: dict[str, str] = {}
            for src in sources:
                why = next((e.reason for e in exclusions if e.source == src.name and e.joint in (None, j)), None)
                if why is not None:
                    excluded[src.name] = why
                    continue
                if q in ("lower", "upper"):
                    pair = src.position.get(j)
                    ok = pair is not None and math.isfinite(pair[0]) and math.isfinite(pair[1]) and pair[0] < pair[1]
                    v = float(pair[0 if q == "lower" else 1]) if ok else None
                else:
                    raw = getattr(src, tables[q]).get(j)
                    v = float(raw) if raw is not None and math.isfinite(raw) and raw > 0 else None
                values[src.name] = v
            given = [v for v in values.values() if v is not None]
            h = hard[q]
            if h is None:  # acceleration: the tightest given (the envelope may have used a default)
                h = min(given) if given else math.nan
            winners = tuple(s for s, v in values.items() if v is not None and abs(v - h) <= 1e-12)
            out.append(LimitProvenance(j, q, values, excluded, float(h), winners or ("default",),
                                       float(enforced[q])))
    return tuple(out)
