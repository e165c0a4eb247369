"""``make bench``: run time against error for every method (work-precision).

Methods: DGEM at several tolerances, native Verlet, LAMMPS and LIGGGHTS,
each over a dt sweep from well below the paper's 1e-5 s until the method
fails (the sweep doubles dt, beyond the stability estimate too, and stops at
the first failed or non-finite point).  Problems:

(a) ``two_disc``: head-on collision, RMS error of restitution and contact
    time against the analytic values (phase-averaged, ``two_body``).
(b) ``short_horizon``: the paper's shear cells (Model A and B) over a
    horizon shorter than the flow's divergence time: the largest and the
    median disc displacement error at the horizon, in smallest diameters
    (the largest is set by the few discs whose contacts open or close at a
    different step; the median shows the bulk's convergence), against a
    converged reference run of the same contact law at ``dt / REF_DIVISOR``
    (native Verlet: it holds the engines' bits with the engines' laws).  The
    divergence time is measured per cell as the time for a 1e-9 d
    perturbation of one disc to grow to 1e-3 d.
(c) ``long_run``: the same cells over long runs (strain ~100, several
    seeds): the bias of the steady mean tau against a small-dt reference of
    the same law and seeds (native Verlet at ``min(dt) / LONG_REF_DIVISOR``),
    with its confidence interval (block means per run, combined in
    quadrature over seeds and reference), and the energy-ledger residual per
    unit boundary work at the end of the run.  The error used for the
    work-precision summary is the bound ``|bias| + CI`` (relative to the
    reference tau), so that a bias the statistics cannot resolve is never
    reported as zero.  A point fails by the stability criterion of
    ``stress.judge`` (for DGEM: more than 1% of steps unconverged).  The
    engines report no dissipation, so they have no ledger residual.  Long
    runs are kept in ``OUT/runs`` and reused by a rerun (an interrupted
    ``make bench`` resumes; delete the folder to re-time them).

Every point records the wall time per simulated second of the method's own
stepping loop (native: the compiled loop; engines: their "Loop time"), all
measured serially in one process so that ratios are side by side.  Two-disc
runs sample every step, so their times are dominated by per-step overhead
(native: one compiled call per step; engines: output every step): only the
shear-cell costs compare the methods' arithmetic.  The
summary gives, for each target error, the cheapest configuration of each
method and its cost relative to LAMMPS.

(d) ``throughput``: particle-steps per second of every method on Model B,
    and of the native methods and the engines on cells of 1e3, 1e4 and 1e5
    discs (Model B scaled at the same packing), plotted as cost per
    particle-step against size; each engine also with its bare deck (no
    per-step reductions).
(e) ``specialised``: each specialised force kernel (contact.SPECIALISATIONS)
    against the general kernel of the same law on the bench's shear cells
    given the specialisation's material, with every native integrator: the
    compiled loop's time, interleaved repeats, the median and best of each
    and their ratios.
(f) ``threads``: native Verlet's compiled loop on each scaled cell on one
    thread and on every core, interleaved repeats, their medians, bests
    and ratios: the thread scaling to quote, since (d) times each point
    once.

Output: ``bench/results/{two_disc,short_horizon,long_run,long_reference,
summary,throughput,specialised,threads}.csv``, ``divergence.json``, log-log plots of error
against wall time per simulated second, and ``throughput.png``.
"""
from __future__ import annotations

import math
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from baselines import engine
from baselines.backend import Backend, tagged
from dgem import config
from dgem.builders import paper_cell, scaled_cell, two_discs
from dgem.io import atomic_write_json, atomic_write_text
from dgem.contact import SPECIALISATIONS
from dgem.run import kernel_threads, loop_seconds, max_threads, run, set_threads
from dgem.runfolder import RunFolder
from dgem.scene import Particles
from dgem.stats import block_mean, steady

from .results import PROVENANCE, write_provenance
from .trials import judge, run_method, workspace
from .two_body import phase_errors

TARGETS = (1e-2, 1e-3)
REF_DIVISOR = 16
LONG_REF_DIVISOR = 2
BARE = "bare deck"  # suffix of an engine's throughput row without the harness's reductions
DIVERGENCE_EPS = 1e-9  # initial perturbation, in smallest diameters
DIVERGENCE_AT = 1e-3  # ... grown to this


@dataclass(frozen=True)
class Cell:
    """A paper shear cell of the benchmark: (model, packing, rate 1/s); for
    long runs also the strain and the number of seeds (packings 1..seeds)."""

    model: str
    packing: float
    rate: float
    strain: float = 0.0
    seeds: int = 1

    @property
    def name(self) -> str:
        return f"{self.model} {self.packing:g} {self.rate:g}/s"

    @property
    def slug(self) -> str:
        return f"{self.model}-{self.packing:g}-{self.rate:g}"


@dataclass(frozen=True)
class Plan:
    """What one bench profile runs."""

    dts: tuple[float, ...]  # two-disc dt sweep start (doubled until failure, at most len(dts) points)
    phases: int
    cells: tuple[Cell, ...]  # short-horizon cells
    horizon: float  # s
    cell_dts: tuple[float, ...]
    long_cells: tuple[Cell, ...]
    long_dts: tuple[float, ...]
    long_sample_strain: float = 0.1
    methods: str = "bench"  # the registry's backends with this tag are compared
    max_dt_factor: float = 8.0  # stop the sweep beyond this many stability estimates
    sizes: tuple[int, ...] = (1000, 10000, 100000)  # interior discs of the scaled cells
    #: tag of the backends timed on the scaled cells too
    scaled_methods: str = "scaled"
    particle_steps: float = 2e7  # work per throughput point (steps = this / N, at least 50)
    special_repeats: int = 9  # section (e): interleaved repeats of each kernel
    special_seconds: float = 0.5  # ... each about this long
    thread_repeats: int = 6  # section (f): interleaved repeats on one thread and on every core
    #: the native integrator of the converged references (it holds the engines' bits with their laws)
    reference: str = "verlet"
    #: costs are given relative to this backend's cheapest point
    cost_reference: str = "lammps"

    def reference_for(self, law: str) -> Backend:
        """The reference backend for scenes of contact law ``law``."""
        return Backend(f"{self.reference}-{law}", self.reference, law)


PLANS = {
    "full": Plan(dts=tuple(2.5e-7 * 2**k for k in range(9)), phases=12,
                 cells=(Cell("paper-A", 0.55, 10.0), Cell("paper-B", 0.6, 10.0)),
                 horizon=5.12e-3, cell_dts=tuple(1.25e-6 * 2**k for k in range(7)),  # horizon: 64 x 8e-5 s
                 long_cells=(Cell("paper-A", 0.55, 10.0, strain=100.0, seeds=3),
                             Cell("paper-B", 0.6, 10.0, strain=40.0, seeds=2)),
                 long_dts=tuple(2.5e-6 * 2**k for k in range(6))),
    "quick": Plan(dts=(2e-6, 4e-6, 8e-6), phases=2, cells=(Cell("paper-A", 0.55, 10.0),), horizon=1e-3,
                  cell_dts=(5e-6, 1e-5), long_cells=(Cell("paper-A", 0.55, 10.0, strain=4.0, seeds=2),),
                  long_dts=(5e-6, 1e-5), long_sample_strain=0.05,
                  methods="bench-quick", scaled_methods="bench-quick", sizes=(1000,), particle_steps=2e5,
                  special_repeats=2, special_seconds=0.05, thread_repeats=2),
}


def _chosen(tag: str, registry) -> list[Backend]:
    """The registry's backends with ``tag`` that this machine can run."""
    return [b for b in (registry[n] for n in tagged(registry, tag)) if b.available()]


def two_disc(plan: Plan, work: Path, registry) -> pd.DataFrame:
    rows = []
    for backend in _chosen(plan.methods, registry):
        label = backend.name
        limit = backend.dt_limit(two_discs(0.006, 0.006, 1.0, 0.0))
        for dt in plan.dts:
            try:
                r = phase_errors(backend, dt, work, phases=plan.phases, allow_unstable_dt=True)
                ok = math.isfinite(r["e_restitution"]) and math.isfinite(r["e_contact_time"])
            except Exception as e:  # the method failed at this dt: end of its sweep
                r, ok = {"e_restitution": math.nan, "e_contact_time": math.nan, "wall_per_sim_s": math.nan,
                         "failure": f"{type(e).__name__}: {str(e)[:120]}"}, False
            rows.append({"problem": "two_disc", "method": label, "dt": dt, "dt_over_limit": dt / limit,
                         "ok": ok, **r})
            if not ok or dt > plan.max_dt_factor * limit:
                break
    return pd.DataFrame(rows)


def _cell_scene(cell: Cell, horizon: float, law: str):
    scene = paper_cell(cell.model, cell.packing, cell.rate, strain=1.0, seed=2, law=law)
    return scene.replace(run={"strain": 0.0, "duration": horizon, "sample_strain": 0.0,
                           "sample_interval": horizon}, observables=("stress", "kinetic"))


def _final(scene, backend: Backend, dt, folder: Path):
    """Final positions (x, y) of a run and its wall time per simulated second."""
    res, fail = run_method(scene, backend, folder, dt=dt)
    if res is None:
        raise RuntimeError(fail)
    f = RunFolder(folder).state("final")
    return f.x.to_numpy(), f.y.to_numpy(), _wall_per_sim_s(res, dt)


def _wall_per_sim_s(res, dt: float) -> float:
    return float(res.meta["wall_s"]) / (float(res.meta["steps"]) * dt)


def _disp_error(scene, x, y, xr, yr) -> tuple[float, float]:
    """Largest and median disc displacement error, in smallest diameters."""
    L = scene.domain.length
    dx = (x - xr + L / 2) % L - L / 2 if L > 0 else x - xr
    e = np.hypot(dx, y - yr) / min(scene.particles.d)
    return float(np.max(e)), float(np.median(e))


def divergence_time(cell: Cell, horizon: float, work: Path, reference: str) -> dict:
    """Time for a DIVERGENCE_EPS perturbation of one disc to grow to DIVERGENCE_AT
    (the reference integrator at dt/REF_DIVISOR, the paper's law), sampled every 1/16 horizon."""
    base = _cell_scene(cell, horizon, config.DEFAULT_LAW)
    span = 20 * horizon
    scene = base.replace(run={"duration": span, "sample_interval": horizon / 16, "sample_strain": 0.0},
                      observables=("stress", "trajectory"))
    p = scene.particles.arrays()
    k = int(np.flatnonzero(p["wall"] == 0)[0])
    p["x"][k] += DIVERGENCE_EPS * min(scene.particles.d)
    pert = scene.replace(particles=Particles.from_arrays(**p))
    dt = config.DT / REF_DIVISOR
    run(scene, reference, work / "div-a", dt=dt, progress=False, force=True)
    run(pert, reference, work / "div-b", dt=dt, progress=False, force=True)
    a, b = RunFolder(work / "div-a").trajectory(), RunFolder(work / "div-b").trajectory()
    L = scene.domain.length
    dx = (a.x - b.x + L / 2) % L - L / 2
    e = np.max(np.hypot(dx, a.y - b.y), axis=1) / min(scene.particles.d)
    hit = np.flatnonzero(e >= DIVERGENCE_AT)
    t = float(a.t[hit[0]]) if hit.size else math.inf
    growth = np.flatnonzero((e > 10 * DIVERGENCE_EPS) & (e < DIVERGENCE_AT))
    lam = float(np.polyfit(a.t[growth], np.log(e[growth]), 1)[0]) if growth.size > 3 else math.nan
    return {"cell": cell.name, "divergence_time_s": t, "lyapunov_rate_per_s": lam, "horizon_s": horizon,
            "perturbation": DIVERGENCE_EPS, "threshold": DIVERGENCE_AT}


def _whole_steps(span: float, dts, what: str) -> None:
    """Refuse a span that is not a whole number of every dt: the runs would
    end at different times and the error would measure the misalignment."""
    for dt in dts:
        n = span / dt
        if abs(n - round(n)) > 1e-6 * n:
            raise ValueError(f"{what} = {span:g} s is not a whole number of steps of dt = {dt:g} s")


def short_horizon(plan: Plan, work: Path, registry) -> pd.DataFrame:
    _whole_steps(plan.horizon, [*plan.cell_dts, min(plan.cell_dts) / REF_DIVISOR], "horizon")
    _whole_steps(plan.horizon / 16, [config.DT / REF_DIVISOR], "divergence sample interval (horizon / 16)")
    rows = []
    for cell in plan.cells:
        refs = {}
        for backend in _chosen(plan.methods, registry):
            label, law = backend.name, backend.contact_law
            scene = _cell_scene(cell, plan.horizon, law)
            if law not in refs:
                refs[law] = _final(scene, plan.reference_for(law), min(plan.cell_dts) / REF_DIVISOR,
                                   work / f"ref-{cell.slug}-{law}")[:2]
            xr, yr = refs[law]
            limit = backend.dt_limit(scene)
            for dt in plan.cell_dts:
                try:
                    x, y, wps = _final(scene, backend, dt, work / f"{cell.slug}-{label}-{dt:.6g}")
                    err, med = _disp_error(scene, x, y, xr, yr)
                    ok = math.isfinite(err)
                    fail = ""
                except Exception as e:
                    err = med = wps = math.nan
                    ok, fail = False, f"{type(e).__name__}: {str(e)[:120]}"
                rows.append({"problem": "short_horizon", "cell": cell.name, "method": label, "dt": dt,
                             "dt_over_limit": dt / limit, "error": err, "error_median": med, "wall_per_sim_s": wps,
                             "ok": ok, "failure": fail, "law": law})
                if not ok or dt > plan.max_dt_factor * limit:
                    break
    return pd.DataFrame(rows)


def _long_scene(cell: Cell, seed: int, law: str, sample_strain: float):
    scene = paper_cell(cell.model, cell.packing, cell.rate, strain=cell.strain, seed=seed, law=law,
                    sample_strain=sample_strain)
    return scene.replace(observables=("stress", "kinetic"))


def _long_point(scene, backend: Backend, dt: float, folder: Path) -> tuple[dict | None, str]:
    """Steady mean tau (block CI), ledger residual per unit work and cost of
    one long run (kept in ``folder``, reused when finished with the same key)."""
    res, fail = run_method(scene, backend, folder, dt=dt, force=False)
    if res is None:
        return None, fail
    ok, why = judge(res, scene)
    if not ok:
        return None, why
    s = res.series
    tau = block_mean(steady(s.tau))
    w, r = float(s.work.iloc[-1]), float(s.energy_residual.iloc[-1])
    return {"tau": tau.mean, "tau_ci": tau.ci, "ledger": abs(r) / w if w > 0 and math.isfinite(r) else math.nan,
            "wall_per_sim_s": _wall_per_sim_s(res, dt),
            "evals_per_step": float(s.iterations_mean.mean())}, ""


def long_run(plan: Plan, runs: Path, registry) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Part (c): steady-mean tau bias against the small-dt reference, with its
    CI, and the ledger residual per unit work, per method, dt and cell.

    Bias per seed ``b_s = tau_s - tau_ref,s`` (same packing, same law); the
    point's bias is their mean, its CI half-width
    ``sqrt(sum_s ci_s^2 + ci_ref,s^2) / S`` (independent block CIs).  Relative
    values are divided by the mean reference tau."""
    rows, refs_rows = [], []
    ref_dt = min(plan.long_dts) / LONG_REF_DIVISOR
    for cell in plan.long_cells:
        _whole_steps(cell.strain / cell.rate, [*plan.long_dts, ref_dt], f"{cell.name} run length")
        _whole_steps(plan.long_sample_strain / cell.rate, [*plan.long_dts, ref_dt], f"{cell.name} sample interval")
        refs: dict[str, list[dict]] = {}
        for backend in _chosen(plan.methods, registry):
            label, law = backend.name, backend.contact_law
            scenes = [_long_scene(cell, seed, law, plan.long_sample_strain) for seed in range(1, cell.seeds + 1)]
            if law not in refs:
                refs[law] = []
                for seed, scene in enumerate(scenes, 1):
                    p, fail = _long_point(scene, plan.reference_for(law), ref_dt,
                                          runs / f"{cell.slug}-s{seed}-ref-{law}")
                    if p is None:
                        raise RuntimeError(f"long-run reference {cell.name} seed {seed} ({law}) failed: {fail}")
                    refs[law].append(p)
                    refs_rows.append({"cell": cell.name, "law": law, "seed": seed, "dt": ref_dt, **p})
            ref = refs[law]
            ref_tau = float(np.mean([p["tau"] for p in ref]))
            limit = backend.dt_limit(scenes[0])
            for dt in plan.long_dts:
                pts, fail = [], ""
                for seed, scene in enumerate(scenes, 1):
                    p, fail = _long_point(scene, backend, dt, runs / f"{cell.slug}-s{seed}-{label}-{dt:.6g}")
                    if p is None:
                        break
                    pts.append(p)
                row = {"problem": "long_run", "cell": cell.name, "strain": cell.strain, "seeds": cell.seeds,
                       "method": label, "law": law, "dt": dt, "dt_over_limit": dt / limit, "ok": not fail,
                       "failure": fail, "tau_ref": ref_tau}
                if not fail:
                    bias = float(np.mean([p["tau"] - q["tau"] for p, q in zip(pts, ref)]))
                    ci = math.sqrt(sum(p["tau_ci"] ** 2 + q["tau_ci"] ** 2 for p, q in zip(pts, ref))) / len(pts)
                    row.update({"tau": float(np.mean([p["tau"] for p in pts])),
                                "tau_bias_rel": bias / ref_tau, "tau_bias_rel_ci": ci / abs(ref_tau),
                                "bias_resolved": abs(bias) > ci,
                                "tau_bias_bound": (abs(bias) + ci) / abs(ref_tau),
                                "ledger_residual_per_work": max(p["ledger"] for p in pts),
                                "wall_per_sim_s": float(np.mean([p["wall_per_sim_s"] for p in pts])),
                                "evals_per_step": float(np.mean([p["evals_per_step"] for p in pts]))})
                rows.append(row)
                if fail or dt > plan.max_dt_factor * limit:
                    break
    return pd.DataFrame(rows), pd.DataFrame(refs_rows)


def throughput(plan: Plan, work: Path, registry) -> pd.DataFrame:
    """Particle-steps per second: every method on paper-B (packing 0.6,
    10/s), native methods and the engines on scaled cells of ``plan.sizes``
    interior discs, each over the same particle-step budget at the paper's
    dt, serially, on one core (one kernel thread; native Verlet on the
    scaled cells also on every core).  Engines run their production deck (in-engine reductions
    every step included) and then their bare deck (none: method
    "NAME bare deck"), so that both the reductions' cost and the engine's
    own speed show; ``speedup_vs_lammps_bare_deck`` is each method's speed
    over the bare LAMMPS deck's on the same cell."""
    cells = [("paper-B", paper_cell("paper-B", 0.6, 10.0, strain=1.0, seed=1), plan.methods)]
    cells += [(f"scaled {n}", scaled_cell(n, 0.6, 10.0, strain=1.0, seed=1), plan.scaled_methods)
              for n in plan.sizes]
    rows = []
    cores = max_threads()
    before = kernel_threads()
    for name, scene, methods in cells:
        n = scene.particles.n
        steps = max(50, int(plan.particle_steps / n))
        scene = scene.replace(run={"strain": 0.0, "duration": steps * config.DT, "sample_strain": 0.0,
                             "sample_interval": steps * config.DT}, observables=("stress",))
        timed = [(b, 1) for b in _chosen(methods, registry)]
        if name.startswith("scaled") and cores > 1:
            # the reference again on every core (the same bits, docs/architecture.md "Threads")
            timed.append((registry[plan.reference], cores))
        for backend, threads in timed:
            label = backend.name if threads == 1 else f"{backend.name} {threads} threads"
            folder = work / f"tp-{name.replace(' ', '')}-{label.replace(' ', '')}"
            set_threads(threads)
            try:
                res = backend.run(scene, folder, force=True)
            finally:
                set_threads(before)
            wall = float(res.meta["wall_s"])
            s = res.series
            rows.append({"cell": name, "particles": n, "method": label, "steps": int(res.meta["steps"]),
                         "wall_s": wall, "particle_steps_per_s": n * res.meta["steps"] / wall,
                         "ns_per_particle_step": 1e9 * wall / (n * res.meta["steps"]),
                         "evals_per_step": float(s["iterations_mean"].mean()),
                         "matvecs_per_step": float(s["matvecs_mean"].mean()),
                         "unconverged_steps": int(s["unconverged"].sum()),
                         "frozen_contacts": int(s["frozen_contacts"].sum())})
            shutil.rmtree(folder, ignore_errors=True)
            if not backend.native:
                # the same engine without the harness's per-step reductions: its own speed
                bare = engine.loop_time(scene, backend.solver, folder)
                rows.append({"cell": name, "particles": n, "method": f"{label} {BARE}", "steps": bare["steps"],
                             "wall_s": bare["wall_s"], "particle_steps_per_s": n * bare["steps"] / bare["wall_s"],
                             "ns_per_particle_step": 1e9 * bare["wall_s"] / (n * bare["steps"])})
                shutil.rmtree(folder, ignore_errors=True)
    df = pd.DataFrame(rows)
    # each method's cost per step against native Verlet's on the same cell, same process
    verlet = df[df.method == plan.reference].set_index("cell").ns_per_particle_step
    df["cost_vs_" + plan.reference] = df.ns_per_particle_step / df.cell.map(verlet)
    # and how many times faster than the bare reference engine (issue 13's ratio)
    bare_ref = df[df.method == f"{plan.cost_reference} {BARE}"].set_index("cell").ns_per_particle_step
    df[f"speedup_vs_{plan.cost_reference}_{BARE.replace(' ', '_')}"] = df.cell.map(bare_ref) / df.ns_per_particle_step
    return df


def specialised(plan: Plan, registry) -> pd.DataFrame:
    """Section (e): every specialisation on every short-horizon cell with
    the specialisation's material (``Specialisation.example``), for each
    native integrator the bench compares, on one kernel thread: the loop
    time of ``plan.special_repeats`` interleaved repeats of the general and
    the specialised kernel, each repeat about ``plan.special_seconds`` long:
    the median and the best of each, and their ratios ``speedup_median``
    and ``speedup_best`` (> 1: the specialisation is faster); the two
    differ by what this machine's noise does to a ratio.  The two runs hold
    the same bits (tests/test_run.py), so only their speed is compared."""
    methods = list(dict.fromkeys(b.solver for b in _chosen(plan.methods, registry) if b.native))
    rows = []
    before = kernel_threads()
    set_threads(1)
    try:
        for spec in SPECIALISATIONS.values():
            for cell in plan.cells:
                scene = paper_cell(cell.model, cell.packing, cell.rate, strain=1.0, seed=1)
                scene = scene.replace(material=spec.example(scene.material))
                for method in methods:
                    probe, _ = loop_seconds(scene, method, 50)
                    steps = max(50, int(50 * plan.special_seconds / max(probe, 1e-9)))
                    us = {False: [], True: []}
                    kernels = {}
                    for _ in range(plan.special_repeats):
                        for special in us:
                            wall, kernels[special] = loop_seconds(scene, method, steps, specialise=special)
                            us[special].append(1e6 * wall / steps)
                    rows.append({"specialisation": spec.name, "cell": cell.name, "law": scene.law, "method": method,
                                 "particles": scene.particles.n, "steps": steps, "repeats": plan.special_repeats,
                                 "kernel": kernels[True],
                                 **_medians_and_bests("general", us[False], "specialised", us[True], "us")})
    finally:
        set_threads(before)
    return pd.DataFrame(rows)


def _medians_and_bests(slow: str, slow_times, fast: str, fast_times, unit: str) -> dict:
    """The columns sections (e) and (f) report for two timings' repeats
    (``unit`` per step): ``<slow>_median_<unit>``, ``<slow>_best_<unit>``,
    the same for ``fast``, and the ratios of slow to fast, of the medians
    (``speedup_median``) and of the bests (``speedup_best``)."""
    a, b = np.asarray(slow_times), np.asarray(fast_times)
    return {f"{slow}_median_{unit}": float(np.median(a)), f"{slow}_best_{unit}": float(a.min()),
            f"{fast}_median_{unit}": float(np.median(b)), f"{fast}_best_{unit}": float(b.min()),
            "speedup_median": float(np.median(a) / np.median(b)), "speedup_best": float(a.min() / b.min())}


def thread_scaling(plan: Plan) -> pd.DataFrame:
    """Section (f): native Verlet (``plan.reference``) on each scaled cell of
    ``plan.sizes``, its compiled loop over the throughput budget's steps
    (run.loop_seconds: a fresh runner from the same built state each time)
    on one thread and on every core, alternately, ``plan.thread_repeats``
    times each.  Per cell: the median and the best ms per step of each
    thread count, and their ratios ``speedup_median`` and ``speedup_best``
    (> 1: the cores are faster).  Empty on a machine of one core.  The two
    thread counts hold the same bits (docs/architecture.md "Threads"), so
    only their speed is compared; the repeats show how much one run of
    section (d) may be off on a noisy machine."""
    cores = max_threads()
    rows = []
    before = kernel_threads()
    try:
        for n in plan.sizes if cores > 1 else ():
            scene = scaled_cell(n, 0.6, 10.0, strain=1.0, seed=1).replace(observables=("stress",))
            steps = max(50, int(plan.particle_steps / scene.particles.n))
            ms = {1: [], cores: []}
            for _ in range(plan.thread_repeats):
                for threads in ms:
                    set_threads(threads)
                    ms[threads].append(1e3 * loop_seconds(scene, plan.reference, steps)[0] / steps)
            rows.append({"cell": f"scaled {n}", "particles": scene.particles.n, "method": plan.reference,
                         "threads": cores, "steps": steps, "repeats": plan.thread_repeats,
                         **_medians_and_bests("one_thread", ms[1], "threads", ms[cores], "ms")})
    finally:
        set_threads(before)
    return pd.DataFrame(rows, columns=["cell", "particles", "method", "threads", "steps", "repeats",
                                       "one_thread_median_ms", "one_thread_best_ms", "threads_median_ms",
                                       "threads_best_ms", "speedup_median", "speedup_best"])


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
    ax.set_title("Cost per particle-step against system size (one thread unless named)", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def cheapest(df: pd.DataFrame, error: str, reference: str, targets=TARGETS,
             resolution: str | None = None) -> pd.DataFrame:
    """For each target error and method: the cheapest point at or below the
    target, and its cost relative to the reference method's cheapest.
    ``resolution``: a column giving the point's statistical resolution (a
    target below every point's resolution is said to be unresolvable)."""
    rows = []
    head = {"problem": df.problem.iloc[0], "cell": df["cell"].iloc[0] if "cell" in df else "", "quantity": error}
    for target in targets:
        best = {}
        for m, g in df[df.ok].groupby("method"):
            good = g[g[error] <= target]
            if len(good):
                r = good.loc[good.wall_per_sim_s.idxmin()]
                best[m] = (float(r["dt"]), float(r[error]), float(r["wall_per_sim_s"]))
        ref = best.get(reference)
        for m in sorted(set(df.method)):
            row = {**head, "target": target, "method": m}
            if m in best:
                dt, e, w = best[m]
                rows.append({**row, "dt": dt, "error": e, "wall_per_sim_s": w,
                             "cost_vs_" + reference: (w / ref[2]) if ref else math.nan, "note": ""})
                continue
            g = df[df.ok & (df.method == m)]
            if not len(g) or g[error].isna().all():
                note = "not measured for this method"
            elif resolution and (g[resolution] > target).all():
                note = f"below the statistical resolution (best {g[resolution].min():.2g})"
            else:
                note = "target not reached in the sweep"
            rows.append({**row, "dt": math.nan, "error": math.nan, "wall_per_sim_s": math.nan,
                         "cost_vs_" + reference: math.nan, "note": note})
    return pd.DataFrame(rows)


def _plot(df: pd.DataFrame, error: str, path: Path, title: str, ylabel: str | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.5))
    for m, g in df[df.ok & df[error].notna()].groupby("method"):
        g = g.sort_values("wall_per_sim_s")
        ax.loglog(g.wall_per_sim_s, g[error], "o-", ms=4, label=m)
        for r in g.itertuples():
            ax.annotate(f"{r.dt:.2g}", (r.wall_per_sim_s, getattr(r, error)), fontsize=5, alpha=0.6)
    ax.set_xlabel("wall time per simulated second (s/s)")
    ax.set_ylabel(ylabel or error.replace("_", " "))
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_bench(out: str | Path, profile: str, registry) -> Path:
    """Run the work-precision benchmark; write CSVs, plots and the summary.
    ``registry``: the backends (``harness.registry.BACKENDS``)."""
    start = time.perf_counter()
    with workspace(out, profile, PLANS, "bench") as (plan, out, work):
        (out / PROVENANCE).unlink(missing_ok=True)  # the folder's tables are incomplete until it is rewritten
        tagged(registry, plan.methods), tagged(registry, plan.scaled_methods), registry[plan.cost_reference]
        td = two_disc(plan, work, registry)
        sh = short_horizon(plan, work, registry)
        div = [divergence_time(c, plan.horizon, work / c.slug, plan.reference) for c in plan.cells]
        lr, lref = long_run(plan, out / "runs", registry)
        tp = throughput(plan, work, registry)
        sp = specialised(plan, registry)
        th = thread_scaling(plan)
    ref = plan.cost_reference
    parts = [cheapest(td, "e_restitution", ref), cheapest(td, "e_contact_time", ref)]
    for _, g in sh.groupby("cell", sort=False):
        parts += [cheapest(g, "error", ref), cheapest(g, "error_median", ref)]
    for _, g in lr.groupby("cell", sort=False):
        parts += [cheapest(g, "tau_bias_bound", ref, resolution="tau_bias_rel_ci"),
                  cheapest(g, "ledger_residual_per_work", ref)]
    summary = pd.concat(parts, ignore_index=True)
    _plot_throughput(tp, out / "throughput.png")
    for name, df in (("two_disc", td), ("short_horizon", sh), ("long_run", lr), ("long_reference", lref),
                     ("summary", summary), ("throughput", tp), ("specialised", sp), ("threads", th)):
        atomic_write_text(out / f"{name}.csv", df.to_csv(index=False, float_format="%.6g"))
    atomic_write_json(out / "divergence.json", div)
    _plot(td, "e_restitution", out / "two_disc_restitution.png", "Two-disc head-on: restitution error")
    _plot(td, "e_contact_time", out / "two_disc_contact_time.png", "Two-disc head-on: contact-time error")
    for cell, d in zip(plan.cells, div):
        _plot(sh[sh.cell == cell.name], "error", out / f"short_horizon_{cell.slug}.png",
              f"{cell.name}: displacement error at t = {plan.horizon:g} s "
              f"(divergence time {d['divergence_time_s']:.3g} s)", "largest displacement error (smallest d)")
        _plot(sh[sh.cell == cell.name], "error_median", out / f"short_horizon_median_{cell.slug}.png",
              f"{cell.name}: median disc displacement error at t = {plan.horizon:g} s",
              "median displacement error (smallest d)")
    for cell in plan.long_cells:
        g = lr[lr.cell == cell.name]
        _plot(g, "tau_bias_bound", out / f"long_tau_bias_{cell.slug}.png",
              f"{cell.name}, strain {cell.strain:g}, {cell.seeds} seeds: steady mean tau against dt/"
              f"{LONG_REF_DIVISOR} reference", "|bias| + 95% CI of steady mean tau (relative)")
        _plot(g, "ledger_residual_per_work", out / f"long_ledger_{cell.slug}.png",
              f"{cell.name}, strain {cell.strain:g}: energy-ledger residual (native methods)",
              "|W - dK - dU - D_v - D_f| / W at the end")
    write_provenance(out, "bench", profile, time.perf_counter() - start)
    return out
