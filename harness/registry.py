"""The backend registry: every backend the harness compares, listed once.

A backend is a solver (native integrator or engine), the contact law its
scenes are built with, the solver's parameters, how reports draw and name
it, and the tags of the campaign profiles and bench / stress plans it takes
part in (:class:`baselines.backend.Backend`).  Campaigns, the bench, the
stress test and figures receive this registry from the command line (or a
test) and look backends up by name or tag; no other module lists them.

Adding a backend: one line here.  Adding a solver behind it: a native
integrator (``dgem/integrators``) or an engine (``baselines/engine.py``);
see docs/architecture.md.

Tags: ``quick`` / ``full`` (campaign profiles of ``make compare``),
``bench`` / ``bench-quick`` (work-precision sweeps), ``scaled`` (throughput
on the 1e3-1e5 disc cells of the full bench), ``stress`` / ``stress-quick``.
"""
from __future__ import annotations

from baselines.backend import Backend
from dgem.registry import Registry

CAMPAIGNS = ("quick", "full", "answer")
STRESS = ("stress", "stress-quick")

BACKENDS = Registry("backend", [
    # the method this harness is about: every other backend is compared with it.  The
    # paper's discrete equations (eqs. 26-37), solved by Newton-Krylov
    Backend("dgem", "dgem", "kishino", label="DGEM", color="C0", marker="o", reference=True,
            tags=(*CAMPAIGNS, *STRESS, "bench", "bench-quick", "scaled")),
    # explicit DEM with the paper's law, then the engines with their own laws
    Backend("verlet", "verlet", "kishino", label="native DEM (Verlet)", color="C1", marker="s",
            tags=(*CAMPAIGNS, "bench", "bench-quick", "scaled", *STRESS)),
    Backend("lammps", "lammps", label="LAMMPS", color="C2", marker="^",
            tags=(*CAMPAIGNS, "bench", "bench-quick", "scaled", "stress")),
    Backend("liggghts", "liggghts", label="LIGGGHTS", color="C3", marker="v",
            tags=(*CAMPAIGNS, "bench", "scaled", "stress")),
    # native Verlet with each engine's law: tells the law from the integrator
    Backend("verlet-lammps", "verlet", "lammps", label="native DEM, lammps law", color="C4", marker="D",
            tags=CAMPAIGNS),
    Backend("verlet-liggghts", "verlet", "liggghts", label="native DEM, liggghts law", color="C5", marker="P",
            tags=("full", "answer")),
    # the same equations by the paper's own fixed-point iteration (eq. 38)
    Backend("dgem-picard", "dgem-picard", "kishino", label="DGEM, eq. 38 fixed point", color="C9", marker="x",
            tags=(*STRESS, "bench", "bench-quick", "scaled")),
    # beyond the paper: average acceleration (Newmark beta = 1/4), the same Newton solver
    Backend("dgem-hht", "dgem-hht", "kishino", label="DGEM, beta 1/4", color="C6", marker="*",
            tags=(*STRESS, "bench", "bench-quick", "scaled", "full")),
    # DGEM at looser tolerances (work-precision in the bench)
    Backend("dgem-1e-4", "dgem", "kishino", params=(("tol", 1e-4),), label="DGEM, tol 1e-4", color="C7",
            marker="o", tags=("bench", "scaled")),
    Backend("dgem-1e-6", "dgem", "kishino", params=(("tol", 1e-6),), label="DGEM, tol 1e-6", color="C8",
            marker="o", tags=("bench", "bench-quick", "scaled")),
    Backend("dgem-1e-8", "dgem", "kishino", params=(("tol", 1e-8),), label="DGEM, tol 1e-8", color="navy",
            marker="o", tags=("bench",)),
    Backend("dgem-picard-1e-4", "dgem-picard", "kishino", params=(("tol", 1e-4),), label="DGEM fixed point, tol 1e-4",
            color="gray", marker="+", tags=("bench", "scaled")),
])
