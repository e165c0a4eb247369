"""Campaigns: the paper's Table 1 grids, per profile and backend.

A campaign is a list of :class:`RunSpec` (model, packing, shear rate,
backend, run length, seed).  Each spec builds its scene deterministically, and
its cache key is the run key of ``dgem.run`` (scene, solver, dt, every solver
parameter, code version), so a rerun finds what was computed before.
Backends are :class:`baselines.backend.Backend` descriptors; profiles name
them, and :meth:`Profile.specs` looks the names up in the registry it is
given (``harness.registry.BACKENDS`` from the command line).

Profiles:

``quick`` (the default, what CI runs, a few minutes on 2 cores): Model A at
    packings 0.4, 0.55, 0.7 and the paper's rates 1, 5, 10/s, plus 40 and
    100/s at 0.55 (beyond the paper's Model A grid, to compare the Bagnold
    limit with Model B's); Model B at 0.4 and 0.55 and 5, 10/s, plus 20, 40,
    70, 100/s at 0.55; the Fig. 5 case (0.5, 10/s) for both models.  Strain 10
    for Model A, 20 for Model B (its wide gap needs a strain of about 20 to
    leave the start-up transient).  Backends: DGEM, native Verlet (both with the
    paper's law), LAMMPS, LIGGGHTS, and native Verlet with the lammps law (so
    that law and integrator differences can be told apart).
``full`` (``make compare PROFILE=full``): the whole of Table 1, Model A
    9 packings x (0.1, 0.5, 1, 5, 10)/s and Model B 9 packings x
    (1..10, 13..40 step 3, 50..100 step 10)/s, plus Model A at 40 and 100/s,
    strain 40, and native Verlet with each engine's law as extra backends.
    Hours on 2 cores; use ``--scheduler`` to spread it over a Dask cluster.
``answer`` (``make compare PROFILE=answer``): the full profile's answer
    table without the rest of Table 1 (the same runs, so the same numbers),
    and without dgem-hht (no target of the answer names it).
``fixed-time`` (``make compare PROFILE=fixed-time``): the paper does not say
    how long it ran; if it ran the same time at every rate, faster runs
    reached more strain.  Model B at 0.4 and 0.55 over 2-100/s, 2 s of
    simulated time at every rate (strain 4 to 200), analysed with every
    point counted, to see whether that protocol alone produces a limit.

The answer table (every profile but fixed-time): at each answer point, every
backend runs its *answer ladder*, dt0 x ``config.ANSWER_LEVELS`` (the levels
above its stability estimate on the cell with the estimate waived, fitted
only where every seed ran them stable), and per contact law its native Verlet also
runs dt0 x ``config.ANSWER_FINE``; the same seeds (1..answer replicas) at
every level.  ``comparisons.limit.answer_table`` fits every backend of one
law jointly, their dt -> 0 limit shared, and reads each one's error at dt0
off the fit.  The level-1 runs of the first seeds are the campaign's own.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from baselines.backend import Backend, tagged
from dgem import config
from dgem.builders import paper_cell
from dgem.registry import Registry
from dgem.scene import Material, Scene

#: observables every campaign run records; frames every TRAJECTORY_EVERY
#: samples feed the packing profile and the clustering indicator
OBSERVABLES = ("stress", "reynolds", "kinetic", "coordination", "trajectory")
TRAJECTORY_EVERY = config.TRAJECTORY_EVERY
PAPER_PACKINGS = tuple(np.round(np.arange(0.30, 0.7001, 0.05), 2).tolist())
PAPER_RATES = {
    "paper-A": (0.1, 0.5, 1.0, 5.0, 10.0),
    "paper-B": tuple(float(r) for r in [*range(1, 11), *range(13, 41, 3), *range(50, 101, 10)]),
}
FIG5 = (0.5, 10.0)  # the case of the paper's Fig. 5
#: where the answer table measures each backend's error at the paper's dt
ANSWER_POINTS = (("paper-A", 0.4, 10.0), ("paper-A", 0.55, 10.0), ("paper-A", 0.7, 10.0),
                 ("paper-B", 0.4, 10.0), ("paper-B", 0.55, 10.0))
#: the native integrator that anchors each contact law's answer ladder at the fine level
REFERENCE_INTEGRATOR = "verlet"


@dataclass(frozen=True)
class RunSpec:
    """One campaign run.  ``friction_deg`` overrides the material (used to
    show that verdicts follow the numbers); None keeps the paper's."""

    model: str
    packing: float
    rate: float
    backend: Backend
    strain: float
    seed: int = config.DEFAULT_SEED
    dt: float = config.DT
    friction_deg: float | None = None
    role: str = "campaign"  # or "answer": a run of the answer ladder
    #: adaptive length (``run.until_ci``; 0: the whole strain): ``strain`` is then a cap
    until_ci: float = 0.0
    #: run although dt is above the backend's stability estimate (the answer
    #: ladder's levels above it, which the report judges run by run)
    allow_unstable_dt: bool = False

    def scene(self) -> Scene:
        mat = None if self.friction_deg is None else dataclasses.replace(Material(), friction_deg=self.friction_deg)
        scene = paper_cell(self.model, self.packing, self.rate, strain=self.strain, seed=self.seed,
                        law=self.backend.contact_law, dt=self.dt, material=mat)
        return scene.replace(observables=OBSERVABLES, run={"trajectory_every": TRAJECTORY_EVERY,
                                                        "until_ci": self.until_ci})

    def key(self, scene: Scene | None = None) -> str:
        return self.backend.key(scene or self.scene(), allow_unstable_dt=self.allow_unstable_dt)

    def label(self) -> str:
        dt = "" if self.dt == config.DT else f" dt={self.dt:g}"
        return f"{self.model} packing={self.packing:g} rate={self.rate:g} {self.backend.name}{dt} seed={self.seed}"

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Profile:
    name: str
    strain: dict  # model -> run length as shear strain
    points: tuple[tuple[str, float, float], ...]  # (model, packing, rate)
    tag: str  # the registry's backends with this tag run in the profile
    description: str = ""
    replicas: int = 1  # independent seeds per point (1..replicas)
    #: points where each backend's error at the paper's dt is measured (the answer table)
    answer_points: tuple[tuple[str, float, float], ...] = ()
    #: seeds of the answer ladder (1..answer_replicas; None: the profile's replicas)
    answer_replicas: int | None = None
    #: the answer ladder's own seeds where its spread and targets call for them: keyed by
    #: (model, packing, law) for the backends of one contact law (the unit of the joint fit,
    #: whose seeds must be the same for all its backends), or by (model, packing) for the
    #: whole cell; the more specific key wins
    answer_replicas_at: dict = field(default_factory=dict)
    #: the answer ladder's levels (multiples of the paper's dt) and fine level
    answer_levels: tuple[float, ...] = config.ANSWER_LEVELS
    answer_fine: float = config.ANSWER_FINE
    #: the native integrator that anchors each law's ladder at the fine level
    reference_integrator: str = REFERENCE_INTEGRATOR
    #: fixed-time variant: model -> simulated time (s) at every rate, so that
    #: the strain grows with the rate; None runs every rate to ``strain``
    duration: dict | None = None
    #: points whose steady window drifts are left out of fits and verdicts
    #: (analysis.stationarity); off only to analyse as the paper might have
    require_stationary: bool = True
    extra: dict = field(default_factory=dict)

    def run_strain(self, model: str, rate: float) -> float:
        """The run length (shear strain) of a point of this profile."""
        return self.strain[model] if self.duration is None else float(self.duration[model]) * rate

    def backends(self, registry: Registry) -> tuple[str, ...]:
        """The profile's backends: the registry's with its tag."""
        return tuple(tagged(registry, self.tag))

    def specs(self, registry: Registry, backends: tuple[str, ...] | None = None, *, replicas: int | None = None,
              until_ci: float = 0.0, **overrides) -> list[RunSpec]:
        """Every (point, backend, seed) run; backends: the names given, else
        the registry's backends tagged with the profile's tag; seeds
        1..replicas (default: the profile's); ``until_ci`` > 0: the native
        backends' runs stop once tau's steady mean reaches that relative CI,
        the profile's strain being their cap (an engine runs it whole)."""
        chosen = [registry[b] for b in (self.backends(registry) if backends is None else backends)]
        reps = self.replicas if replicas is None else replicas
        if isinstance(reps, bool) or not isinstance(reps, int) or reps < 1:
            raise ValueError(f"replicas = {reps!r}: must be an integer >= 1")
        if isinstance(until_ci, bool) or not isinstance(until_ci, (int, float)) or not 0.0 <= until_ci < 1.0:
            raise ValueError(f"until_ci = {until_ci!r}: must be in [0, 1) (0: every run its whole strain)")
        return [RunSpec(m, p, r, b, self.run_strain(m, r), seed=seed, until_ci=float(until_ci) if b.native else 0.0,
                        **overrides)
                for (m, p, r) in self.points for b in chosen for seed in range(1, reps + 1)]

    def reference_backend(self, law: str) -> Backend:
        """The native Verlet of contact law ``law``, where no chosen backend is it."""
        return Backend(f"reference-{law}", self.reference_integrator, law,
                       label=f"reference ({self.reference_integrator}, {law} law)", color="k", marker="x")

    def answer_specs(self, registry: Registry, backends: tuple[str, ...] | None = None, *,
                     replicas: int | None = None) -> list[RunSpec]:
        """The answer ladder: at every answer point, every chosen backend at
        dt0 x each answer level, and per contact law its native Verlet (the
        chosen backend that is one, else :meth:`reference_backend`) also at
        the fine level; seeds 1..``replicas`` (default: the profile's answer
        replicas, or the cell's or the cell and law's own in
        ``answer_replicas_at``) at every level: the backends of one law
        share their seeds, as their joint fit needs.  The level-1 runs of seeds the campaign has
        are its own runs (the same run keys).  A level above the backend's
        stability estimate on the cell (dashpots included, from the first
        seed's scene) runs with the estimate waived: the estimate is a
        linear bound, conservative where collisions last a few steps, and a
        level where the bias is large is what the fit needs most.  The report
        fits such a level only where every seed's run of it is stable by the
        stability criterion (``report.above_estimate``)."""
        chosen = [registry[b] for b in (self.backends(registry) if backends is None else backends)]
        reps = replicas if replicas is not None else (self.answer_replicas or self.replicas)
        if isinstance(reps, bool) or not isinstance(reps, int) or not 3 <= reps <= 100_000:
            raise ValueError(f"answer_replicas = {reps!r}: must be an integer in [3, 100000] (the joint fit's CIs "
                             "need at least 3 seeds)")
        out = []
        for (m, p, r) in self.answer_points:
            cell_reps = reps if replicas is not None else self.answer_replicas_at.get((m, p), reps)
            strain = self.run_strain(m, r)
            ladder = list(chosen)
            anchors = {}
            for law in dict.fromkeys(b.contact_law for b in chosen):
                anchor = next((b for b in chosen if b.solver == self.reference_integrator and b.contact_law == law
                               and not b.params), None)
                if anchor is None:
                    anchor = self.reference_backend(law)
                    ladder.append(anchor)
                anchors[anchor.name] = anchor
            scene = RunSpec(m, p, r, chosen[0], strain).scene()
            for b in ladder:
                limit = b.dt_limit(b.with_law(scene))
                levels = [self.answer_fine, *self.answer_levels] if b.name in anchors else list(self.answer_levels)
                seeds = cell_reps if replicas is not None else self.answer_replicas_at.get((m, p, b.contact_law),
                                                                                          cell_reps)
                out += [RunSpec(m, p, r, b, strain, seed=seed, dt=config.DT * k, role="answer",
                                allow_unstable_dt=config.DT * k > limit)
                        for k in levels for seed in range(1, seeds + 1)]
        return out


def _unique(points):
    seen, out = set(), []
    for pt in points:
        k = (pt[0], round(pt[1], 6), round(pt[2], 6))
        if k not in seen:
            seen.add(k)
            out.append((pt[0], float(pt[1]), float(pt[2])))
    return tuple(out)


QUICK = Profile(
    name="quick", strain={"paper-A": 10.0, "paper-B": 20.0},
    points=_unique([
        *[("paper-A", p, r) for p in (0.4, 0.55, 0.7) for r in (1.0, 5.0, 10.0)],
        ("paper-A", 0.55, 40.0), ("paper-A", 0.55, 100.0),
        *[("paper-B", p, r) for p in (0.4, 0.55) for r in (5.0, 10.0)],
        *[("paper-B", 0.55, r) for r in (20.0, 40.0, 70.0, 100.0)],
        ("paper-A", *FIG5), ("paper-B", *FIG5),
    ]),
    tag="quick",
    replicas=4,
    # the answer at Model A (strain 10); Model B's cells are the full and answer profiles'
    answer_points=ANSWER_POINTS[:3],
    answer_replicas=24,
    description="representative subset of Table 1, strain 10 (Model A) and 20 (Model B), 4 seeds per point, "
                "and the answer ladder at Model A 0.4, 0.55, 0.7 with 24 seeds")

FULL = Profile(
    name="full", strain={"paper-A": 40.0, "paper-B": 40.0},
    points=_unique([
        *[("paper-A", p, r) for p in PAPER_PACKINGS for r in PAPER_RATES["paper-A"]],
        *[("paper-A", p, r) for p in PAPER_PACKINGS for r in (40.0, 100.0)],
        *[("paper-B", p, r) for p in PAPER_PACKINGS for r in PAPER_RATES["paper-B"]],
    ]),
    tag="full",
    replicas=4,
    answer_points=ANSWER_POINTS,
    answer_replicas=16,
    # seeds per cell and law sized from the per-seed spread at strain 40 (2026-12-24: 16 seeds, 56 at A 0.4, 48 at
    # A 0.55) for each law's targets, the CI shrinking as 1/sqrt(seeds): the kishino law (Verlet, DGEM) +-1% at
    # A 0.4 and A 0.55, +-2% elsewhere (A 0.7 needs 48 for DGEM and about 74 for Verlet fitted to 3 dt0); the
    # engines' laws +-2% at A 0.4 and A 0.55, +-4% elsewhere; 16 where unnamed
    answer_replicas_at={("paper-A", 0.4): 32, ("paper-A", 0.4, "kishino"): 56,
                        ("paper-A", 0.55): 32, ("paper-A", 0.55, "kishino"): 48,
                        ("paper-A", 0.7): 12, ("paper-A", 0.7, "kishino"): 64,
                        ("paper-B", 0.4, "kishino"): 24, ("paper-B", 0.4, "liggghts"): 12,
                        ("paper-B", 0.55, "lammps"): 12, ("paper-B", 0.55, "liggghts"): 12},
    description="the whole of Table 1, strain 40, 4 seeds per point, and the answer ladder at its five cells "
                "with 12 to 64 seeds per cell and contact law (56 for Verlet and DGEM at A 0.4, 48 at A 0.55, 64 "
                "at A 0.7; many hours on 2 cores: a Dask cluster)")

FIXED_TIME = Profile(
    name="fixed-time", strain={},
    points=tuple(("paper-B", p, r) for p in (0.4, 0.55) for r in (2.0, 5.0, 10.0, 20.0, 40.0, 70.0, 100.0)),
    tag="quick",
    replicas=4,
    duration={"paper-B": 2.0},
    require_stationary=False,
    description="Model B at packings 0.4 and 0.55, 2-100/s, the same simulated time (2 s, strain 20 at 10/s) at "
                "every rate: does a fixed time span produce the paper's limit shear rate?  Every point counts, "
                "stationary or not; about 15 minutes on 2 cores")

ANSWER = dataclasses.replace(
    FULL, name="answer", points=ANSWER_POINTS, tag="answer",
    description="the full profile's answer table alone: its five answer cells (strain 40) and their answer "
                "ladders (12 to 64 seeds per cell and contact law), with the backends of its targets (the full "
                "profile's but dgem-hht), without the rest of Table 1")

PROFILES = {p.name: p for p in (QUICK, FULL, FIXED_TIME, ANSWER)}


def campaign_id(specs: list[RunSpec]) -> str:
    h = hashlib.sha256(json.dumps([s.as_dict() for s in specs], sort_keys=True).encode())
    return h.hexdigest()[:12]
