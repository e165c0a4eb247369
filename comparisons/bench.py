"""``make bench``: run time against error for every method (work-precision).

Methods: DGEM at several tolerances, native Verlet, LAMMPS and LIGGGHTS,
each over a dt sweep from well below the paper's 1e-5 s until the method
fails (the sweep doubles dt, beyond the stability estimate too, and stops at
the first failed or non-finite point).  Problems:

(a) ``two_disc``: head-on collision, RMS error of restitution and contact
    time against the analytic values (phase-averaged, ``two_body``).
(b) ``short_horizon``: a paper shear cell over a horizon shorter than the
    flow's divergence time: the largest disc displacement error at the
    horizon, in smallest diameters, against a converged reference run of the
    same contact law at ``dt / REF_DIVISOR`` (native Verlet: it holds the
    engines' bits with the engines' laws).  The divergence time is measured
    as the time for a 1e-9 d perturbation of one disc to grow to 1e-3 d.

Every point records the wall time per simulated second of the method's own
stepping loop (native: the compiled loop; engines: their "Loop time"), all
measured serially in one process so that ratios are side by side.  Two-disc
runs sample every step, so their times are dominated by per-step overhead
(native: one compiled call per step; engines: output every step): only the
shear-cell costs compare the methods' arithmetic.  The
summary gives, for each target error, the cheapest configuration of each
method and its cost relative to LAMMPS.

(c) ``throughput``: particle-steps per second of every method on Model B,
    and of the native methods and LAMMPS on cells of 1e3, 1e4 and 1e5 discs
    (Model B scaled at the same packing), plotted as cost per particle-step
    against size.

Output: ``bench/results/{two_disc,short_horizon,summary,throughput}.csv``,
``divergence.json``, log-log plots of error against wall time per simulated
second, and ``throughput.png``.
"""
from __future__ import annotations

import json
import math
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from dgem import config

#: (label, method, tolerance) of the methods compared
METHODS = (("dgem-1e-4", "dgem", 1e-4), ("dgem-1e-6", "dgem", 1e-6), ("dgem-1e-8", "dgem", 1e-8),
           ("verlet", "verlet", None), ("lammps", "lammps", None), ("liggghts", "liggghts", None))
#: the contact law each method uses (engines: their own; native: the paper's)
LAW = {"dgem": "kishino", "verlet": "kishino", "lammps": "lammps", "liggghts": "liggghts"}
TARGETS = (1e-2, 1e-3)
REF_DIVISOR = 16
DIVERGENCE_EPS = 1e-9  # initial perturbation, in smallest diameters
DIVERGENCE_AT = 1e-3  # ... grown to this


@dataclass(frozen=True)
class Plan:
    """What one bench profile runs."""

    dts: tuple[float, ...]  # two-disc dt sweep start (doubled until failure, at most len(dts) points)
    phases: int
    cell: tuple[str, float, float]  # (model, packing, rate) of the short-horizon cell
    horizon: float  # s
    cell_dts: tuple[float, ...]
    methods: tuple[tuple[str, str, float | None], ...] = METHODS
    max_dt_factor: float = 8.0  # stop the sweep beyond this many stability estimates
    sizes: tuple[int, ...] = (1000, 10000, 100000)  # interior discs of the scaled cells
    particle_steps: float = 2e7  # work per throughput point (steps = this / N, at least 50)


PLANS = {
    "full": Plan(dts=tuple(2.5e-7 * 2**k for k in range(9)), phases=12, cell=("paper-A", 0.55, 10.0),
                 horizon=5e-3, cell_dts=tuple(1.25e-6 * 2**k for k in range(7))),
    "quick": Plan(dts=(2e-6, 4e-6, 8e-6), phases=2, cell=("paper-A", 0.55, 10.0), horizon=1e-3,
                  cell_dts=(5e-6, 1e-5), methods=(METHODS[1], METHODS[3], METHODS[4]), sizes=(1000,),
                  particle_steps=2e5),
}


def _available(method: str) -> bool:
    if method in ("lammps", "liggghts"):
        from baselines.engine import available

        return available(method)
    return True


def two_disc(plan: Plan, work: Path) -> pd.DataFrame:
    from dgem.builders import two_discs
    from dgem.stability import dt_limit

    from .two_body import phase_errors

    rows = []
    for label, method, tol in plan.methods:
        if not _available(method):
            continue
        limit = dt_limit(two_discs(0.006, 0.006, 1.0, 0.0), method)
        for dt in plan.dts:
            try:
                r = phase_errors(method, dt, work, law=LAW[method], phases=plan.phases, tol=tol,
                                 allow_unstable_dt=True)
                ok = math.isfinite(r["e_restitution"]) and math.isfinite(r["e_contact_time"])
            except Exception as e:  # the method failed at this dt: end of its sweep
                r, ok = {"e_restitution": math.nan, "e_contact_time": math.nan, "wall_per_sim_s": math.nan,
                         "failure": f"{type(e).__name__}: {str(e)[:120]}"}, False
            rows.append({"problem": "two_disc", "method": label, "dt": dt, "dt_over_limit": dt / limit,
                         "ok": ok, **r})
            if not ok or dt > plan.max_dt_factor * limit:
                break
    return pd.DataFrame(rows)


def _cell_scene(plan: Plan, law: str):
    from dgem.builders import paper_cell

    model, packing, rate = plan.cell
    sc = paper_cell(model, packing, rate, strain=1.0, seed=2, law=law)
    return sc.replace(run={"strain": 0.0, "duration": plan.horizon, "sample_strain": 0.0,
                           "sample_interval": plan.horizon}, observables=("stress", "kinetic"))


def _final(sc, method, dt, tol, folder: Path, allow=True):
    """Final positions (x, y) of a run and its wall time per simulated second."""
    if method in ("lammps", "liggghts"):
        from baselines.engine import run as run_engine

        res = run_engine(sc, method, folder, dt=dt, allow_unstable_dt=allow, force=True)
    else:
        from dgem.run import run

        res = run(sc, method, folder, dt=dt, tol=tol, progress=False, allow_unstable_dt=allow, force=True)
    f = pd.read_csv(folder / "final_state.csv")
    return f.x.to_numpy(), f.y.to_numpy(), float(res.meta["wall_s"]) / (float(res.meta["steps"]) * dt)


def _disp_error(sc, x, y, xr, yr) -> float:
    L = sc.domain.length
    dx = (x - xr + L / 2) % L - L / 2 if L > 0 else x - xr
    return float(np.max(np.hypot(dx, y - yr)) / min(sc.particles.d))


def divergence_time(plan: Plan, work: Path) -> dict:
    """Time for a DIVERGENCE_EPS perturbation of one disc to grow to DIVERGENCE_AT
    (Verlet at dt/REF_DIVISOR, the paper's law), sampled every 1/20 horizon."""
    from dgem.scene import Particles

    base = _cell_scene(plan, "kishino")
    span = 20 * plan.horizon
    sc = base.replace(run={"duration": span, "sample_interval": span / 200, "sample_strain": 0.0},
                      observables=("stress", "trajectory"))
    p = sc.particles.arrays()
    k = int(np.flatnonzero(p["wall"] == 0)[0])
    p["x"][k] += DIVERGENCE_EPS * min(sc.particles.d)
    pert = sc.replace(particles=Particles.from_arrays(**p))
    dt = config.DT / REF_DIVISOR
    from dgem.run import run

    run(sc, "verlet", work / "div-a", dt=dt, progress=False, force=True)
    run(pert, "verlet", work / "div-b", dt=dt, progress=False, force=True)
    a, b = np.load(work / "div-a" / "trajectory.npz"), np.load(work / "div-b" / "trajectory.npz")
    L = sc.domain.length
    dx = (a["x"] - b["x"] + L / 2) % L - L / 2
    e = np.max(np.hypot(dx, a["y"] - b["y"]), axis=1) / min(sc.particles.d)
    hit = np.flatnonzero(e >= DIVERGENCE_AT)
    t = float(a["t"][hit[0]]) if hit.size else math.inf
    growth = np.flatnonzero((e > 10 * DIVERGENCE_EPS) & (e < DIVERGENCE_AT))
    lam = float(np.polyfit(a["t"][growth], np.log(e[growth]), 1)[0]) if growth.size > 3 else math.nan
    return {"divergence_time_s": t, "lyapunov_rate_per_s": lam, "horizon_s": plan.horizon,
            "perturbation": DIVERGENCE_EPS, "threshold": DIVERGENCE_AT}


def short_horizon(plan: Plan, work: Path) -> pd.DataFrame:
    from dgem.stability import dt_limit

    rows, refs = [], {}
    for label, method, tol in plan.methods:
        if not _available(method):
            continue
        law = LAW[method]
        sc = _cell_scene(plan, law)
        if law not in refs:
            refs[law] = _final(sc, "verlet", min(plan.cell_dts) / REF_DIVISOR, None, work / f"ref-{law}")[:2]
        xr, yr = refs[law]
        limit = dt_limit(sc, method)
        dt = plan.cell_dts[0]
        for dt in plan.cell_dts:
            try:
                x, y, wps = _final(sc, method, dt, tol, work / f"{label}-{dt:.6g}")
                err = _disp_error(sc, x, y, xr, yr)
                ok = math.isfinite(err)
                fail = ""
            except Exception as e:
                err, wps, ok, fail = math.nan, math.nan, False, f"{type(e).__name__}: {str(e)[:120]}"
            rows.append({"problem": "short_horizon", "method": label, "dt": dt, "dt_over_limit": dt / limit,
                         "error": err, "wall_per_sim_s": wps, "ok": ok, "failure": fail, "law": law})
            if not ok or dt > plan.max_dt_factor * limit:
                break
    return pd.DataFrame(rows)


def throughput(plan: Plan, work: Path) -> pd.DataFrame:
    """Particle-steps per second: every method on paper-B (packing 0.6,
    10/s), native methods and LAMMPS on scaled cells of ``plan.sizes``
    interior discs, each over the same particle-step budget at the paper's
    dt, serially.  Engines run their production deck (in-engine reductions
    every step included)."""
    from dgem.builders import paper_cell, scaled_cell

    cells = [("paper-B", paper_cell("paper-B", 0.6, 10.0, strain=1.0, seed=1), plan.methods)]
    big = tuple(m for m in plan.methods if m[1] in ("dgem", "verlet", "lammps"))
    cells += [(f"scaled {n}", scaled_cell(n, 0.6, 10.0, strain=1.0, seed=1), big) for n in plan.sizes]
    rows = []
    for name, sc, methods in cells:
        n = sc.particles.n
        steps = max(50, int(plan.particle_steps / n))
        sc = sc.replace(run={"strain": 0.0, "duration": steps * config.DT, "sample_strain": 0.0,
                             "sample_interval": steps * config.DT}, observables=("stress",))
        for label, method, tol in methods:
            if not _available(method):
                continue
            folder = work / f"tp-{name.replace(' ', '')}-{label}"
            if method in ("lammps", "liggghts"):
                from baselines.engine import run as run_engine

                res = run_engine(sc, method, folder, force=True)
            else:
                from dgem.run import run

                res = run(sc, method, folder, tol=tol, progress=False, force=True)
            wall = float(res.meta["wall_s"])
            evals = float(res.series["iterations_mean"].mean())
            rows.append({"cell": name, "particles": n, "method": label, "steps": int(res.meta["steps"]),
                         "wall_s": wall, "particle_steps_per_s": n * res.meta["steps"] / wall,
                         "ns_per_particle_step": 1e9 * wall / (n * res.meta["steps"]), "evals_per_step": evals})
            shutil.rmtree(folder, ignore_errors=True)
    return pd.DataFrame(rows)


def _plot_throughput(df: pd.DataFrame, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.5))
    for m, g in df.groupby("method"):
        g = g.sort_values("particles")
        ax.loglog(g.particles, g.ns_per_particle_step, "o-", label=m)
    ax.set_xlabel("discs")
    ax.set_ylabel("wall time per particle-step (ns)")
    ax.set_title("Cost per particle-step against system size (one core)", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def cheapest(df: pd.DataFrame, error: str, targets=TARGETS, reference: str = "lammps") -> pd.DataFrame:
    """For each target error and method: the cheapest point at or below the
    target, and its cost relative to the reference method's cheapest."""
    rows = []
    for target in targets:
        best = {}
        for m, g in df[df.ok].groupby("method"):
            good = g[g[error] <= target]
            if len(good):
                r = good.loc[good.wall_per_sim_s.idxmin()]
                best[m] = (float(r["dt"]), float(r[error]), float(r["wall_per_sim_s"]))
        ref = best.get(reference)
        for m in sorted(set(df.method)):
            if m in best:
                dt, e, w = best[m]
                rows.append({"problem": df.problem.iloc[0], "quantity": error, "target": target, "method": m,
                             "dt": dt, "error": e, "wall_per_sim_s": w,
                             "cost_vs_" + reference: (w / ref[2]) if ref else math.nan})
            else:
                rows.append({"problem": df.problem.iloc[0], "quantity": error, "target": target, "method": m,
                             "dt": math.nan, "error": math.nan, "wall_per_sim_s": math.nan,
                             "cost_vs_" + reference: math.nan, "note": "target not reached in the sweep"})
    return pd.DataFrame(rows)


def _plot(df: pd.DataFrame, error: str, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.5))
    for m, g in df[df.ok].groupby("method"):
        g = g.sort_values("wall_per_sim_s")
        ax.loglog(g.wall_per_sim_s, g[error], "o-", ms=4, label=m)
        for r in g.itertuples():
            ax.annotate(f"{r.dt:.2g}", (r.wall_per_sim_s, getattr(r, error)), fontsize=5, alpha=0.6)
    ax.set_xlabel("wall time per simulated second (s/s)")
    ax.set_ylabel(error.replace("_", " "))
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_bench(out: str | Path = "bench/results", profile: str = "full") -> Path:
    """Run the work-precision benchmark; write CSVs, plots and the summary."""
    from dgem.io import atomic_write_json, atomic_write_text

    if profile not in PLANS:
        raise ValueError(f"profile = {profile!r}: unknown bench profile (allowed: {', '.join(PLANS)})")
    plan = PLANS[profile]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="dgem-bench-"))
    try:
        td = two_disc(plan, work)
        sh = short_horizon(plan, work)
        div = divergence_time(plan, work)
        tp = throughput(plan, work)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    summary = pd.concat([cheapest(td, "e_restitution"), cheapest(td, "e_contact_time"), cheapest(sh, "error")])
    _plot_throughput(tp, out / "throughput.png")
    for name, df in (("two_disc", td), ("short_horizon", sh), ("summary", summary), ("throughput", tp)):
        atomic_write_text(out / f"{name}.csv", df.to_csv(index=False, float_format="%.6g"))
    atomic_write_json(out / "divergence.json", div)
    _plot(td, "e_restitution", out / "two_disc_restitution.png", "Two-disc head-on: restitution error")
    _plot(td, "e_contact_time", out / "two_disc_contact_time.png", "Two-disc head-on: contact-time error")
    _plot(sh, "error", out / "short_horizon.png",
          f"{plan.cell[0]} packing {plan.cell[1]}, {plan.cell[2]:g}/s: displacement error at t = "
          f"{plan.horizon:g} s (divergence time {div['divergence_time_s']:.3g} s)")
    return out
