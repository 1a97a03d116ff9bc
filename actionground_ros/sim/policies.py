"""Stand-in frozen policies. These are NOT VLAs.

They emit what a VLA wrapper publishes - a 7-D action ``[dx, dy, dz, droll,
dpitch, dyaw, g]`` in policy units (LIBERO convention: position deltas divided
by ``position_scale`` and clipped to [-1, 1], gripper -1 open / +1 closed) at
the policy rate - so that the corrector can be exercised and evaluated without
a GPU. Each failure mode reproduces one the paper attributes to frozen VLAs:

=================  ==========================================================
``noise``          Gaussian XY noise on every step, sigma in action units
                   (a fraction of the action scale; the paper sweeps 0-0.4).
``placement_bias`` a constant XY offset [m] of the placement point: the policy
                   puts the object beside the plate.
``grasp_drift``    lateral drift [m per step] while descending to and closing
                   on the object (the hand slides off the grasp point).
``premature_close`` closes the gripper this far [m] above the grasp point.
``overshoot``      descends onto the plate at full speed (action -1 in z)
                   instead of slowing down: overshoot and a hard landing.
``coarse_place``   not a failure but a trait: above and at the plate the policy
                   judges arrival coarsely (horizontal tolerance in m, height
                   still 1 cm), as a VLA does from images. A correction that
                   pulls the hand toward the true plate then leads to a release
                   there; the default strict expert (0) would wait forever for
                   its own, biased point. Used with ``placement_bias``.
=================  ==========================================================

Error models, the action errors of a chunked, late policy (issue 19), added to
the XY action components like ``noise`` (action units, before the final clip):

=================  ==========================================================
``drift``          AR(1) drift ``drift=rho:sigma``: x_t = rho x_{t-1} +
                   sigma sqrt(1 - rho^2) e_t, started stationary, so its std is
                   sigma and its lag-1 autocorrelation rho at every step.
``chunk_offset``   per-chunk offsets ``chunk_offset=sigma[:slope_sigma]``: each
                   chunk of ``chunk_size`` consecutive steps (default 8) carries
                   its own random offset o + s j (j = 0 .. H-1 within the
                   chunk; o ~ N(0, sigma^2), s ~ N(0, slope_sigma^2) per axis),
                   so the actions jump at the chunk seams.
``mode_switch``    consecutive chunks alternate between two plausible paths: a
                   lateral detour of +/- amplitude (action units, perpendicular
                   to the horizontal way to the waypoint, tapering to zero
                   within ``MODE_SWITCH_TAPER`` of it, so both paths still reach
                   the goal); the first chunk's side is drawn from the seed.
=================  ==========================================================

Pairing: every error model draws from its own random stream seeded from the
episode seed (``noise`` keeps the expert's ``rng``), one fixed number of draws
per step (drift) or per chunk (offsets), whatever the observations, the
other failure modes or the corrector mode. Step t of an episode therefore
carries the same error in every mode, and modes compare on identical errors.
(The detour of ``mode_switch`` points along the observed way to the waypoint by
design; its sides are paired.) :attr:`ScriptedExpert.last_errors` holds the
terms of the last step.

Observations are plain arrays in the robot base frame (metres): the TCP
position, the object position and the placement target position, the same
quantities the corrector's :class:`~actionground_ros.core.SceneState` carries.
Every policy is seeded and reproducible: the same seed and observations give
the same actions.
"""

from __future__ import annotations

import dataclasses
import numbers
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

#: TCP height above the object centre for a grasp [m], per built-in robot: the Piper
#: TCP is the fingertip end (fingers 60 mm long behind it; -5 mm keeps the tilted
#: fingertip corner 7.5 mm above the table for the 3.5 cm cube), the Panda's
#: ``panda_hand_tcp`` is 15 mm above its fingertips. config/<robot>.yaml's
#: ``correction.grasp_waypoint_offset`` says the same to the corrector.
GRASP_OFFSET: dict[str, float] = {"piper": -0.005, "panda": 0.01}

#: Expert plan stages (index into the waypoint list of :meth:`ScriptedExpert.act`).
STAGES = ("above_object", "descend", "close", "lift", "above_target", "lower", "release", "retreat")

#: Default chunk length H of ``chunk_offset`` and ``mode_switch`` [policy steps].
CHUNK_SIZE = 8

#: Horizontal distance to the waypoint [m] within which the ``mode_switch`` detour fades
#: out (quadratically), so that either path ends at the waypoint.
MODE_SWITCH_TAPER = 0.05

#: Random stream of each error model (the second word of its seed, after the episode seed).
_STREAMS = {"drift": 1, "chunk": 2, "mode_switch": 3}


@dataclass(frozen=True)
class FailureModes:
    """Injected failure modes of the scripted expert (all off by default).

    Attributes:
        noise: Gaussian XY action noise, standard deviation in action units [-] (0-0.4).
        placement_bias: XY offset of the placement point [m], e.g. (0.03, 0.0).
        grasp_drift: Lateral drift during descend/close [m per policy step] (x, y).
        premature_close: Close the gripper this far above the grasp point [m] (0 = off).
        overshoot: Full-speed descent onto the target (no slow-down near the plate).
        coarse_place: Horizontal arrival tolerance [m] of the stages above and at the plate
            (0 = the expert's reach_tolerance in 3-D).
        drift_rho: AR(1) drift lag-1 autocorrelation [-] in [0, 1] (spec ``drift=rho:sigma``).
        drift_sigma: AR(1) drift stationary standard deviation in action units [-] (0-1; 0 = off).
        chunk_offset: Per-chunk XY offset standard deviation in action units [-] (0-1; 0 = off).
        chunk_slope: Per-chunk XY slope standard deviation [action units per step] (0-0.25;
            spec ``chunk_offset=sigma:slope``).
        chunk_size: Chunk length H [policy steps] of ``chunk_offset`` and ``mode_switch`` (1-1000).
        mode_switch: Lateral detour amplitude in action units [-] (0-1; 0 = off), its side
            alternating from chunk to chunk.
    """

    noise: float = 0.0
    placement_bias: tuple[float, float] = (0.0, 0.0)
    grasp_drift: tuple[float, float] = (0.0, 0.0)
    premature_close: float = 0.0
    overshoot: bool = False
    coarse_place: float = 0.0
    drift_rho: float = 0.0
    drift_sigma: float = 0.0
    chunk_offset: float = 0.0
    chunk_slope: float = 0.0
    chunk_size: int = CHUNK_SIZE
    mode_switch: float = 0.0

    def __post_init__(self):
        errors = []
        if not (np.isfinite(self.noise) and 0.0 <= self.noise <= 1.0):
            errors.append(f"noise={self.noise}: must be in [0, 1] (action units; the paper sweeps 0-0.4)")
        for name in ("placement_bias", "grasp_drift"):
            v = getattr(self, name)
            if len(v) != 2 or not np.all(np.isfinite(v)) or np.abs(v).max() > 0.2:
                errors.append(f"{name}={v}: must be two finite values in [-0.2, 0.2] m")
        if not (np.isfinite(self.premature_close) and 0.0 <= self.premature_close <= 0.2):
            errors.append(f"premature_close={self.premature_close}: must be in [0, 0.2] m")
        if not (np.isfinite(self.coarse_place) and 0.0 <= self.coarse_place <= 0.3):
            errors.append(f"coarse_place={self.coarse_place}: must be in [0, 0.3] m")
        for name, hi, unit in (("drift_rho", 1.0, "(lag-1 autocorrelation)"), ("drift_sigma", 1.0, "action units"),
                               ("chunk_offset", 1.0, "action units"), ("chunk_slope", 0.25, "action units per step"),
                               ("mode_switch", 1.0, "action units")):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, numbers.Real) or not (np.isfinite(v) and 0.0 <= v <= hi):
                errors.append(f"{name}={v}: must be in [0, {hi:g}] {unit}")
        if (isinstance(self.chunk_size, bool) or not isinstance(self.chunk_size, numbers.Integral)
                or not 1 <= self.chunk_size <= 1000):
            errors.append(f"chunk_size={self.chunk_size}: must be an integer in [1, 1000] policy steps")
        if errors:
            raise ValueError("FailureModes: " + "; ".join(errors))

    @classmethod
    def parse(cls, spec: str) -> "FailureModes":
        """From a command-line spec: ``"none"``, ``"noise=0.2"``,
        ``"noise=0.1,placement_bias=0.03:0,overshoot"``, ``"drift=0.9:0.4"`` (rho:sigma),
        ``"chunk_offset=0.2"`` or ``"chunk_offset=0.2:0.02"`` (offset:slope),
        ``"chunk_size=16"``, ``"mode_switch=0.2"``."""
        kw: dict = {}
        names = {f.name for f in fields(cls)} | {"drift"}
        forms = {"overshoot": "overshoot or overshoot=true/false",
                 "placement_bias": "placement_bias=X:Y (metres)",
                 "grasp_drift": "grasp_drift=X:Y (metres per step)",
                 "drift": "drift=RHO:SIGMA (lag-1 autocorrelation : action units)",
                 "chunk_offset": "chunk_offset=SIGMA or chunk_offset=SIGMA:SLOPE (action units : per step)",
                 "chunk_size": "chunk_size=<integer> (policy steps)"}
        for item in filter(None, (s.strip() for s in spec.split(","))):
            if item in ("none", "expert", "clean"):
                continue
            key, _, value = item.partition("=")
            key = key.strip()
            if key not in names:
                raise ValueError(f"failure mode {key!r} unknown; choose from {sorted(names)}")
            try:
                if key == "overshoot":
                    flag = value.strip().lower() if value else "true"
                    if flag not in ("1", "true", "yes", "0", "false", "no"):
                        raise ValueError(flag)
                    kw[key] = flag in ("1", "true", "yes")
                elif key in ("placement_bias", "grasp_drift"):
                    parts = [float(p) for p in value.split(":")]
                    if len(parts) > 2:
                        raise ValueError(value)
                    kw[key] = (parts[0], parts[1] if len(parts) > 1 else 0.0)
                elif key == "drift":
                    parts = [float(p) for p in value.split(":")]
                    if len(parts) != 2:
                        raise ValueError(value)
                    kw["drift_rho"], kw["drift_sigma"] = parts
                elif key == "chunk_offset":
                    parts = [float(p) for p in value.split(":")]
                    if len(parts) > 2:
                        raise ValueError(value)
                    kw["chunk_offset"] = parts[0]
                    if len(parts) > 1:
                        kw["chunk_slope"] = parts[1]
                elif key == "chunk_size":
                    kw[key] = int(value.strip())
                else:
                    kw[key] = float(value)
            except ValueError:
                raise ValueError(f"failure mode {item!r}: write {forms.get(key, f'{key}=<number>')}") from None
        return cls(**kw)

    def _parts(self, names: dict) -> list[str]:
        parts = []
        if self.noise:
            parts.append(f"{names['noise']}{self.noise!r}")
        for field in ("placement_bias", "grasp_drift"):
            if any(getattr(self, field)):
                parts.append("{}{!r}:{!r}".format(names[field], *getattr(self, field)))
        if self.premature_close:
            parts.append(f"{names['premature_close']}{self.premature_close!r}")
        if self.overshoot:
            parts.append("overshoot")
        if self.coarse_place:
            parts.append(f"{names['coarse_place']}{self.coarse_place!r}")
        if self.drift_rho or self.drift_sigma:
            parts.append(f"{names['drift']}{self.drift_rho!r}:{self.drift_sigma!r}")
        if self.chunk_offset or self.chunk_slope:
            slope = f":{self.chunk_slope!r}" if self.chunk_slope else ""
            parts.append(f"{names['chunk_offset']}{self.chunk_offset!r}{slope}")
        if self.mode_switch:
            parts.append(f"{names['mode_switch']}{self.mode_switch!r}")
        if self.chunk_size != CHUNK_SIZE:
            parts.append(f"{names['chunk_size']}{self.chunk_size!r}")
        return parts

    @property
    def spec(self) -> str:
        """The command-line form that :meth:`parse` reads back (``parse(f.spec) == f``)."""
        return ",".join(self._parts({k: f"{k}=" for k in ("noise", "placement_bias", "grasp_drift",
                                                            "premature_close", "coarse_place", "drift",
                                                            "chunk_offset", "mode_switch", "chunk_size")})) or "none"

    @property
    def label(self) -> str:
        """Short name for tables: ``expert``, ``noise0.2``, ``bias0.03:0+overshoot``, ``ar0.9:0.4``,
        ``chunk0.2:0.02+H16``, ``switch0.2``, ..."""
        return "+".join(self._parts({"noise": "noise", "placement_bias": "bias", "grasp_drift": "drift",
                                     "premature_close": "early_close", "coarse_place": "coarse", "drift": "ar",
                                     "chunk_offset": "chunk", "mode_switch": "switch",
                                     "chunk_size": "H"})) or "expert"


class ScriptedExpert:
    """Stand-in frozen policy (NOT a VLA): a waypoint-following pick-and-place expert.

    Args:
        position_scale: Metres per action unit of dx, dy, dz (the corrector's
            ``action.position_scale``).
        failures: Injected failure modes (default: none).
        seed: Seed of the noise generator and of the error models' streams.
        gain: Fraction of the remaining distance commanded per step (P gain per step).
        grasp_offset: TCP position relative to ``object_position`` at the grasp [m]
            (0 when the object position is its centre, as in the MuJoCo scene; the
            core demo's point object uses its base, 0.02 m below the grasp).
        close_steps: Steps to wait with the gripper closing before lifting (and
            opening before retreating): a real gripper needs ~0.3-0.5 s.
        reach_tolerance: Distance to a waypoint counting as reached [m].
        approach_height: Height of the pre-grasp and pre-place waypoints [m].
        place_height: TCP height above ``target_position + grasp_offset`` at the
            release [m] (about half the object height plus a few mm when the object
            position is its centre).
        max_action: Largest |dx|, |dy|, |dz| the expert commands [action units]
            before noise (0.5 = 2.5 cm per step = 0.5 m/s at 20 Hz and 0.05 m/unit).
        lift_height: Height of the lift waypoint above the grasp point [m] (LIBERO's bowl on
            the cabinet top cannot be lifted the default 10 cm: out of the Panda's reach).
    """

    def __init__(self, position_scale: float, failures: FailureModes = FailureModes(), seed: int = 0,
                 gain: float = 0.6, grasp_offset: Sequence[float] = (0.0, 0.0, 0.0), close_steps: int = 3,
                 reach_tolerance: float = 0.01, approach_height: float = 0.08, place_height: float = 0.015,
                 max_action: float = 1.0, lift_height: float = 0.10):
        if not (np.isfinite(position_scale) and position_scale > 0):
            raise ValueError(f"position_scale={position_scale}: must be > 0 m per action unit")
        self.scale = float(position_scale)
        self.failures = failures
        self.seed = seed
        self.gain = gain
        self.grasp_offset = np.asarray(grasp_offset, dtype=float)
        self.close_steps = int(close_steps)
        self.reach_tolerance = reach_tolerance
        self.approach_height = approach_height
        self.place_height = place_height
        self.max_action = float(max_action)
        self.lift_height = float(lift_height)
        self.reset(seed)

    @property
    def label(self) -> str:
        return self.failures.label

    def reset(self, seed: Optional[int] = None) -> None:
        """Start a new episode (re-seeds the noise and the error models when a seed is given)."""
        if seed is not None:
            self.seed = seed
        self.rng = np.random.default_rng(self.seed)  # the noise's (unchanged: old episodes repeat)
        self._streams = {k: np.random.default_rng([self.seed, i]) for k, i in _STREAMS.items()}
        self.t = 0  # policy steps since the reset: the error models' clock
        self._ar: Optional[np.ndarray] = None
        self._chunk = (np.zeros(2), np.zeros(2))
        self._side = 1.0 if self._streams["mode_switch"].random() < 0.5 else -1.0
        #: The XY error terms [action units] of the last :meth:`act` (before the final clip).
        self.last_errors: dict[str, np.ndarray] = {}
        self.stage = 0
        self.wait = 0
        self._grasp_point: Optional[np.ndarray] = None
        self._drift = np.zeros(2)
        #: The way from the TCP to the current waypoint [m] (3,) at the last :meth:`act`.
        self.last_waypoint_error = np.zeros(3)

    @property
    def done(self) -> bool:
        """The plan has reached its last stage (released and retreating)."""
        return self.stage >= len(STAGES) - 1

    @property
    def stage_name(self) -> str:
        return STAGES[min(self.stage, len(STAGES) - 1)]

    def act(self, tcp: np.ndarray, object_position: np.ndarray, target_position: np.ndarray) -> np.ndarray:
        """One policy step: the 7-D action for the current observation.

        Args:
            tcp: TCP position [m] (3,).
            object_position: Object position [m] (3,).
            target_position: Placement target (plate top) position [m] (3,).
        Returns:
            Action (7,) in policy units.
        """
        f = self.failures
        tcp = np.asarray(tcp, dtype=float)
        # Once closing, the plan is anchored where the object was grasped (the
        # object then moves with the hand).
        if self._grasp_point is None or self.stage < 2:
            self._grasp_point = np.asarray(object_position, dtype=float) + self.grasp_offset
        grasp = self._grasp_point.copy()
        if self.stage in (1, 2):  # the lateral drift failure: the hand slides while descending / closing
            self._drift += f.grasp_drift
            grasp[:2] += self._drift
        place = np.asarray(target_position, dtype=float) + self.grasp_offset
        place[:2] += f.placement_bias
        up = np.array([0.0, 0.0, 1.0])
        plan = [  # (waypoint, gripper, wait steps once reached)
            (grasp + self.approach_height * up, -1.0, 0),
            (grasp + f.premature_close * up, -1.0, 0),
            (grasp + f.premature_close * up, 1.0, self.close_steps),
            (grasp + self.lift_height * up, 1.0, 0),
            (place + (self.approach_height + 0.02) * up, 1.0, 0),
            (place + self.place_height * up, 1.0, 0),
            (place + self.place_height * up, -1.0, self.close_steps),
            (place + 0.12 * up, -1.0, 0),
        ]
        stage = min(self.stage, len(plan) - 1)
        waypoint, g, hold = plan[stage]
        err = waypoint - tcp
        self.last_waypoint_error = err
        if f.coarse_place and stage in (4, 5, 6):  # above the plate, lowering, releasing
            reached = abs(err[2]) < self.reach_tolerance and np.hypot(err[0], err[1]) < f.coarse_place
        else:
            reached = np.linalg.norm(err) < self.reach_tolerance
        if reached and stage < len(plan) - 1:
            if self.wait >= hold:
                self.stage, self.wait = self.stage + 1, 0
            else:
                self.wait += 1
        a = np.zeros(7)
        a[:3] = np.clip(self.gain * err / self.scale, -self.max_action, self.max_action)
        if f.overshoot and stage == 5:
            a[2] = -1.0  # full speed down onto the plate, never slowing
            if tcp[2] < waypoint[2] + 0.005:
                self.stage, self.wait = 6, 0  # it only stops once it has hit/passed the placement height
        errors = {"noise": f.noise * self.rng.standard_normal(2)} if f.noise else {}
        errors.update(self._errors(err))
        for e in errors.values():
            a[:2] += e
        self.last_errors = errors
        self.t += 1
        np.clip(a[:3], -1.0, 1.0, out=a[:3])  # policy units stay in [-1, 1], noise included
        a[6] = g
        return a

    def _errors(self, err: np.ndarray) -> dict[str, np.ndarray]:
        """The error models' XY terms [action units] at step ``self.t``; ``err`` is the way to the
        waypoint [m] (only the detour of ``mode_switch`` looks at it)."""
        f, t, out = self.failures, self.t, {}
        h = int(f.chunk_size)
        if f.drift_sigma:
            z = self._streams["drift"].standard_normal(2)  # two draws per step, whatever else happens
            if self._ar is None:
                self._ar = f.drift_sigma * z  # stationary from the first step
            else:
                self._ar = f.drift_rho * self._ar + f.drift_sigma * np.sqrt(1.0 - f.drift_rho ** 2) * z
            out["drift"] = self._ar.copy()
        if f.chunk_offset or f.chunk_slope:
            if t % h == 0:  # a new chunk: four draws (offset, slope), whatever sigma and slope are
                z = self._streams["chunk"].standard_normal(4)
                self._chunk = (f.chunk_offset * z[:2], f.chunk_slope * z[2:])
            offset, slope = self._chunk
            out["chunk_offset"] = offset + slope * (t % h)
        if f.mode_switch:
            side = self._side * (1.0 if (t // h) % 2 == 0 else -1.0)
            out["mode_switch"] = mode_switch_detour(err, side, f.mode_switch)
        return out

    @property
    def chunk_side(self) -> float:
        """The side (+1 / -1) of the ``mode_switch`` detour at the next step."""
        return self._side * (1.0 if (self.t // int(self.failures.chunk_size)) % 2 == 0 else -1.0)


class ChunkedExpert:
    """The scripted expert as a chunk policy (NOT a VLA): at each observation, its plan over the
    next H steps.

    The plan is the expert rolled forward from the observation, each step assuming the hand moved
    by ``tracking`` times the step before (``tcp += tracking * position_scale * a[:3]``), the
    object and target as observed; its stages advance in the plan as the expert expects them to.
    At the next observation the expert is its plan's after the policy steps that passed (stage,
    waits, draws), acting on what it now observes. So its per-step draws (noise, AR(1) drift) are
    one step's worth per policy step, paired by seed with the single-step expert (at H = 1 it is
    that expert, bit for bit), and a chunk executed as planned is the expert's own trajectory.

    ``tracking``: a delta action is a motion from where the hand is when the step runs, and the
    arm covers only part of it in one policy step (the execution layer's limits: on the Piper about
    0.2-0.3 action units of the expert's 0.5 at full speed). A plan that assumed the whole delta
    would see its waypoints reached early and move on (descend before it is above the cube).
    Measured on the Piper, clean, layouts 0-9, H = 16 replanned every 8, successes out of 10 at
    latency 0 / 100 / 300 ms: tracking 1.0: 0 / - / 0; 0.6: 8 / - / -; 0.5: 10 / 9 / 0;
    0.4: 10 / - / 4; 0.3 (the default): 10 / 10 / 5. A plan slower than the arm moves on late,
    which a later observation absorbs; one faster moves on early, which none does. The Panda is
    served less well (layouts 0-4, out of 5: tracking 0.3: 3 / 5 / 1; 0.5: 5 / 3 / 0): the stand-in
    is an open-loop plan of a closed-loop expert. A learned chunk policy has the arm's response
    from its demonstrations.

    The chunk-level error models act per chunk instead of per block of the expert's clock:
    ``chunk_offset`` / ``chunk_slope``: each chunk's plan is made with its own error o + s j
    (j = 0 .. H-1; four draws per chunk from the ``chunk`` stream, action units) on where the
    hand is, ``position_scale * (o + s j)`` [m] in XY: the plan's path is offset by it, so the
    overlapping steps of consecutive chunks disagree (seam inconsistency) while each chunk is a
    consistent path. (Added to the delta actions instead, as the single-step expert's error is,
    an offset is a velocity bias a chunk integrates open loop: 0.2 of 0.5 per step over 8 steps
    put the hand 8 cm off, and no Piper episode of layouts 0-4 succeeded.) ``mode_switch``:
    consecutive chunks take the detour on alternating sides (the first side from the
    ``mode_switch`` stream), added to the XY actions, then clipped to [-1, 1] again.

    Args:
        expert: The scripted expert (its failures give the error models).
        horizon: Chunk length H [policy steps] (1: the single-step expert, one step per
            observation).
        tracking: Fraction of a delta action the plan expects the hand to cover per step, (0, 1].
    """

    def __init__(self, expert: "ScriptedExpert", horizon: int, tracking: float = 0.3):
        if not (np.isfinite(tracking) and 0.0 < tracking <= 1.0):
            raise ValueError(f"ChunkedExpert: tracking={tracking}: must be in (0, 1]")
        self.tracking = float(tracking)
        if isinstance(horizon, bool) or not isinstance(horizon, numbers.Integral) or not 1 <= horizon <= 1000:
            raise ValueError(f"ChunkedExpert: horizon={horizon}: must be an integer in [1, 1000] policy steps")
        f = expert.failures
        self.failures = f
        self.horizon = int(horizon)
        # The inner expert makes the per-step errors; the per-chunk ones are drawn here.
        self.expert = expert
        expert.failures = dataclasses.replace(f, chunk_offset=0.0, chunk_slope=0.0, mode_switch=0.0)
        self.reset(expert.seed)

    @property
    def label(self) -> str:
        return self.failures.label

    def reset(self, seed: Optional[int] = None) -> None:
        self.expert.reset(seed)
        self._chunk_rng = np.random.default_rng([self.expert.seed, _STREAMS["chunk"]])
        side_rng = np.random.default_rng([self.expert.seed, _STREAMS["mode_switch"]])
        self._side = 1.0 if side_rng.random() < 0.5 else -1.0
        self.chunks = 0  # chunks emitted since the reset
        self._plan: list = []  # the rollout after j steps of the last chunk (index j = 1 .. H)
        self._last_tcp = np.zeros(3)

    @property
    def done(self) -> bool:
        return self.expert.done

    def act_chunk(self, tcp: np.ndarray, object_position: np.ndarray, target_position: np.ndarray,
                  steps_since: int = 0) -> np.ndarray:
        """The chunk for the observation now.

        Args:
            tcp, object_position, target_position: The observation [m] (3,), base frame.
            steps_since: Policy steps since the previous observation (0 at the first).
        Returns:
            Actions (H, 7), policy units; step j is meant for the observation's time + j policy
            periods.
        """
        import copy

        expert, s = self.expert, int(steps_since)
        if self._plan and s > 0:
            # The expert as its plan had it after the s steps that passed (run on if it ran out).
            src = self._plan[min(s, len(self._plan) - 1)]
            if s > len(self._plan) - 1:
                src = copy.deepcopy(src)
                for _ in range(s - (len(self._plan) - 1)):
                    src.act(self._last_tcp, object_position, target_position)
            expert = self.expert = copy.deepcopy(src)
        f, h = self.failures, self.horizon
        z = self._chunk_rng.standard_normal(4) if (f.chunk_offset or f.chunk_slope) else np.zeros(4)
        offset, slope = f.chunk_offset * z[:2], f.chunk_slope * z[2:]
        side = self._side * (1.0 if self.chunks % 2 == 0 else -1.0)
        self.chunks += 1
        out = np.zeros((h, 7))
        plan: list = [None]
        p = np.asarray(tcp, dtype=float).copy()
        rollout = expert
        for j in range(h):
            seen = p.copy()
            seen[:2] += rollout.scale * (offset + slope * j)  # where this chunk believes the hand is
            a = rollout.act(seen, object_position, target_position)
            p = p + self.tracking * rollout.scale * a[:3]
            if f.mode_switch:
                a[:2] += mode_switch_detour(rollout.last_waypoint_error, side, f.mode_switch)
                np.clip(a[:3], -1.0, 1.0, out=a[:3])
            out[j] = a
            if j == 0:
                rollout = copy.deepcopy(expert)  # the rest is imagined: the expert stays at step 0
            plan.append(rollout if j == h - 1 else copy.deepcopy(rollout))
        self._plan, self._last_tcp = plan, p
        return out


def mode_switch_detour(err: np.ndarray, side: float, amplitude: float) -> np.ndarray:
    """The ``mode_switch`` detour [action units] (2,): ``amplitude`` on ``side`` (+1 / -1) of the
    horizontal way ``err`` [m] to the waypoint, fading out quadratically within
    :data:`MODE_SWITCH_TAPER` of it."""
    d = np.asarray(err[:2], dtype=float)
    n = float(np.hypot(d[0], d[1]))
    w = min(1.0, n / MODE_SWITCH_TAPER) ** 2
    lateral = np.array([-d[1], d[0]]) / n if n > 0 else np.zeros(2)
    return side * amplitude * w * lateral


class ReplayPolicy:
    """Stand-in frozen policy (NOT a VLA): plays a recorded action stream.

    After the stream ends it emits zero motion with the last gripper command
    (a frozen policy that has nothing more to say holds still).

    Args:
        actions: Recorded actions, shape (K, 7), policy units.
        label: Name for tables and logs.
    """

    def __init__(self, actions: np.ndarray, label: str = "replay"):
        a = np.asarray(actions, dtype=float)
        if a.ndim != 2 or a.shape[1] != 7 or a.shape[0] == 0:
            raise ValueError(f"ReplayPolicy: actions must have shape (K, 7) with K >= 1, got {a.shape}")
        if not np.all(np.isfinite(a)):
            bad = np.argwhere(~np.isfinite(a))[0]
            raise ValueError(f"ReplayPolicy: non-finite action at step {bad[0]}, component {bad[1]}")
        self.actions = a
        self.label = label
        self.k = 0

    @classmethod
    def load(cls, path: str | Path) -> "ReplayPolicy":
        """From a ``.npy`` (K, 7) array or a ``.csv`` with 7 columns (``#`` comments allowed)."""
        p = Path(path)
        if p.suffix not in (".npy", ".csv", ".txt"):
            raise ValueError(f"ReplayPolicy.load: {p}: use a .npy or .csv file of shape (K, 7)")
        try:
            # allow_pickle off: a replay file is data, never code
            a = np.load(p, allow_pickle=False) if p.suffix == ".npy" else np.loadtxt(p, delimiter=",", ndmin=2)
        except OSError:
            raise
        except Exception as exc:  # a truncated or corrupt file (EOFError, ValueError, ...): say which
            raise ValueError(f"ReplayPolicy.load: {p} cannot be read ({type(exc).__name__}: {exc}); "
                             "give a .npy or .csv file of shape (K, 7)") from exc
        return cls(a, label=f"replay:{p.name}")

    def reset(self, seed: Optional[int] = None) -> None:
        self.k = 0

    @property
    def done(self) -> bool:
        return self.k >= len(self.actions)

    def act(self, tcp=None, object_position=None, target_position=None) -> np.ndarray:
        if self.k < len(self.actions):
            a = self.actions[self.k].copy()
        else:
            a = np.zeros(7)
            a[6] = self.actions[-1, 6]
        self.k += 1
        return a
