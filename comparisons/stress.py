"""``make stress``: where each method breaks.

**Stability criterion.** A run at time step dt is *stable* when it covers
``HORIZON_STEPS`` steps of the paper's dt (5 ms) without tripping the run
guards (non-finite state, an overlap above half a radius, kinetic + elastic
+ dissipated energy above twice the energy put in; an engine's own error, such as discs
lost through a wall, counts the same; kinetic energy above twice the initial
energy plus the work put in is checked from every backend's samples)
and, for DGEM, with at most 1% of its steps unconverged (its fixed-point
iteration diverging is its instability).  The largest stable dt is found by
bisection in ``w dt`` (w = ``stability.omega_max``, the stiffest single
contact) between 0.25 and 8 (32 in the full profile), and set against the theory of docs/physics.md
(stability): ``w dt < 2`` for Verlet (and the engines), about ``sqrt(6)`` for
the eq. 38 iteration, ``2 sqrt(3)`` for the linear acceleration method itself
(DGEM by Newton), none for beta = 1/4 (a run stable at the bracket's top is
reported as stable up to it).
Beside it, the packing's own highest mode ``w_max`` (``dgem.stiffness``:
the contact network of the final state of the stable run at w dt = 0.25,
rotations included) and the limit in units of ``1 / w_max``, the frequency
that actually bounds it.

**Scenes**: two discs head-on (1:1 and 1:5 sizes); paper cells at packing
0.70 and 0.75 (Model A) and 0.70 (Model B); Model A at 100/s and 200/s; a
cell of discs of sizes 1:5.  **Grazing impacts with friction** (85 and 89
degrees, with spin): the kinetic energy (translation and rotation) must
never exceed its value before contact.  **Long run**: Model A for strain
100 at the paper's dt: the energy-ledger residual per unit work must not
grow secularly (end value at most ``DRIFT_MAX`` times the half-run value).

Output: ``bench/stress/{stability,grazing,drift,table}.csv`` and
``table.md`` (the pass/fail table with its numbers).
"""
from __future__ import annotations

import math
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from baselines.backend import Backend, tagged
from dgem import config
from dgem.builders import paper_cell, two_discs
from dgem.io import atomic_write_text
from dgem.runfolder import RunFolder
from dgem.stability import omega_max
from dgem.stiffness import network_omega_max

from .results import PROVENANCE, write_provenance
from .trials import judge, run_method, workspace

HORIZON_STEPS = 500
#: long run: the residual per unit work at the end may exceed its half-run
#: value by at most this factor (a per-collision bias keeps it constant; a
#: secular drift makes it grow)
DRIFT_MAX = 1.5


@dataclass(frozen=True)
class StressPlan:
    scenes: tuple[str, ...]
    methods: str  # the registry's backends with this tag are tested
    bisections: int
    grazing: tuple[tuple[float, float], ...]  # (angle deg, spin rad/s)
    drift_strain: float
    #: w dt bisection bracket (single-contact units)
    bracket: tuple[float, float] = (0.25, 8.0)


PLANS = {
    "full": StressPlan(scenes=("two-disc 1:1", "two-disc 1:5", "A 0.70", "A 0.75", "B 0.70", "A 100/s", "A 200/s",
                               "A sizes 1:5"),
                       methods="stress", bisections=7,
                       grazing=((85.0, 0.0), (89.0, 0.0), (85.0, 300.0)), drift_strain=100.0,
                       # to 32, so that beta = 1/4 (no linear limit) shows how far past Verlet it gets
                       bracket=(0.25, 32.0)),
    "quick": StressPlan(scenes=("two-disc 1:1", "A 0.70"), methods="stress-quick", bisections=4,
                        grazing=((85.0, 0.0),), drift_strain=5.0),
}


def scene(name: str):
    if name == "two-disc 1:1":
        return two_discs(0.006, 0.006, 1.0, 0.0)
    if name == "two-disc 1:5":
        return two_discs(0.0028, 0.014, 1.0, 0.0)
    table = {"A 0.70": ("paper-A", 0.70, 10.0, None), "A 0.75": ("paper-A", 0.75, 10.0, None),
             "B 0.70": ("paper-B", 0.70, 10.0, None), "A 100/s": ("paper-A", 0.55, 100.0, None),
             "A 200/s": ("paper-A", 0.55, 200.0, None),
             "A sizes 1:5": ("paper-A", 0.60, 10.0, ((20, 0.003), (8, 0.015)))}
    model, packing, rate, interior = table[name]
    scene = paper_cell(model, packing, rate, strain=1.0, seed=3, interior=interior)
    return scene


def _with_horizon(scene):
    h = HORIZON_STEPS * config.DT
    if scene.run.stop_at_separation:
        return scene
    return scene.replace(run={"strain": 0.0, "duration": h, "sample_strain": 0.0, "sample_interval": h / 10},
                      observables=("stress", "kinetic"))


def is_stable(scene, backend: Backend, dt: float, work: Path, network: dict | None = None) -> tuple[bool, str]:
    """Apply the stability criterion (``trials.judge``) to one run.  With
    ``network`` (a dict), a stable run's final state also gives the contact
    network's highest mode: ``network["omega"]`` (rad/s, NaN without contacts)."""
    folder = work / f"{backend.name}-{dt:.6g}"
    try:
        res, fail = run_method(scene, backend, folder, dt=dt)
        ok, why = (False, fail) if res is None else judge(res, scene)
        if ok and network is not None:
            final = RunFolder(folder).state("final")
            # NaN when no contact is left (a two-disc run ends apart)
            network["omega"] = network_omega_max(scene, final.x.to_numpy(), final.y.to_numpy()) or math.nan
        return ok, why
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def largest_stable(name: str, backend: Backend, bisections: int, work: Path,
                   bracket: tuple[float, float] = (0.25, 8.0)) -> dict:
    cell = backend.with_law(_with_horizon(scene(name)))
    w = omega_max(cell)
    lo, hi = bracket
    network = {"omega": math.nan}
    ok_lo, why_lo = is_stable(cell, backend, lo / w, work, network)
    ok_hi, why_hi = is_stable(cell, backend, hi / w, work)
    row = {"scene": name, "method": backend.name, "omega_max": w, "theory_w_dt": backend.stability_factor,
           # the estimate with the dashpots (the limiting mode's bound), in units of 1 / omega_max
           "theory_w_dt_damped": backend.dt_limit(cell) * w, "paper_dt_w_dt": config.DT * w,
           # the packing's own highest mode after the horizon at the smallest dt (dgem.stiffness)
           "omega_network": network["omega"]}
    if not ok_lo:
        row.update(w_dt_crit=math.nan, note=f"unstable already at w dt = {lo}: {why_lo}")
    elif ok_hi:
        row.update(w_dt_crit=math.inf, note=f"stable up to w dt = {hi}")
    else:
        why = why_hi
        for _ in range(bisections):
            mid = math.sqrt(lo * hi)
            ok, reason = is_stable(cell, backend, mid / w, work)
            if ok:
                lo = mid
            else:
                hi, why = mid, reason
        row.update(w_dt_crit=lo, w_dt_first_unstable=hi, note=f"fails by: {why}")
    row["dt_crit_s"] = row["w_dt_crit"] / w if math.isfinite(row["w_dt_crit"]) else row["w_dt_crit"]
    row["stable_at_paper_dt"] = bool(row["w_dt_crit"] >= config.DT * w) if math.isfinite(row["w_dt_crit"]) \
        else bool(row["w_dt_crit"] == math.inf)
    # (no ratio for a scheme the linear theory calls unconditionally stable)
    row["ratio_to_theory"] = row["w_dt_crit"] / backend.stability_factor if math.isfinite(backend.stability_factor) \
        else math.nan
    # the same limit against the frequency that bounds it in the packing
    row["w_net_dt_crit"] = row["dt_crit_s"] * network["omega"]
    return row


def grazing(angle: float, spin: float, backend: Backend, dt: float, work: Path) -> dict:
    """Kinetic energy (translation + rotation) of a frictional grazing impact
    must never exceed its value before contact."""
    scene = two_discs(0.006, 0.010, 1.0, angle, spin1=spin, law=backend.contact_law, dt=dt)
    if not backend.native:
        # engines run their whole duration (no stop at separation): keep it to a contact and a half
        scene = scene.replace(run={"duration": scene.duration / 10.0})
    folder = work / f"graze-{backend.name}-{angle}-{spin}-{dt:.3g}"
    backend.run(scene, folder, force=True)
    run = RunFolder(folder)
    z = run.trajectory()
    ini = run.state("initial")
    m, r = ini.m.to_numpy(), 0.5 * ini.d.to_numpy()
    ke = 0.5 * (m * (z.vx ** 2 + z.vy ** 2)).sum(1) + 0.5 * (0.4 * m * r * r * z.omega ** 2).sum(1)
    rise = float((ke.max() - ke[0]) / ke[0])
    shutil.rmtree(folder, ignore_errors=True)
    return {"angle": angle, "spin": spin, "method": backend.name, "dt": dt, "ke_max_rise": rise,
            "ke_final_over_initial": float(ke[-1] / ke[0]), "pass": bool(rise <= 1e-12)}


def drift(backend: Backend, strain: float, work: Path) -> dict:
    """Energy-ledger drift over a long run (native backends: they keep the ledger)."""
    scene = paper_cell("paper-A", 0.55, 10.0, strain=strain, seed=4, sample_strain=min(0.05, strain / 20))
    s = backend.run(scene, work / f"drift-{backend.name}", force=True).series
    rel = (s.energy_residual.abs() / s.work.where(s.work > 0)).to_numpy()
    half = float(rel[len(rel) // 2 - 1])
    end = float(rel[-1])
    return {"method": backend.name, "strain": strain, "residual_over_work_at_half": half, "residual_over_work_at_end": end,
            "pass": bool(end <= DRIFT_MAX * half + 1e-12)}


def run_stress(out: str | Path, profile: str, registry) -> Path:
    """Run the stress test; write the tables.  ``registry``: the backends
    (``harness.registry.BACKENDS``)."""
    start = time.perf_counter()
    with workspace(out, profile, PLANS, "stress") as (plan, out, work):
        (out / PROVENANCE).unlink(missing_ok=True)  # the folder's tables are incomplete until it is rewritten
        methods = [b for b in (registry[n] for n in tagged(registry, plan.methods)) if b.available()]
        stab = pd.DataFrame([largest_stable(s, m, plan.bisections, work, plan.bracket)
                             for s in plan.scenes for m in methods])
        graze = pd.DataFrame([grazing(a, w, m, dt, work) for a, w in plan.grazing for m in methods
                              for dt in (config.DT, 4 * config.DT)])
        dr = pd.DataFrame([drift(m, plan.drift_strain, work) for m in methods if m.native])
    rows = [{"test": f"stability: {r.scene}", "method": r.method,
             "numbers": f"w dt crit {r.w_dt_crit:.3g} (theory {r.theory_w_dt:.3g}, paper dt at {r.paper_dt_w_dt:.3g}); "
                        f"packing's w_max {r.omega_network / r.omega_max:.3g} x w, w_max dt crit {r.w_net_dt_crit:.3g}; "
                        f"{r.note}", "pass": r.stable_at_paper_dt} for r in stab.itertuples()]
    rows += [{"test": f"grazing {r.angle:g} deg, spin {r.spin:g}, dt {r.dt:.2g}", "method": r.method,
              "numbers": f"max KE rise {r.ke_max_rise:.2e}, KE after/before {r.ke_final_over_initial:.4f}",
              "pass": r.pass_} for r in graze.rename(columns={"pass": "pass_"}).itertuples()]
    rows += [{"test": f"long run, strain {r.strain:g}", "method": r.method,
              "numbers": f"|residual|/W {r.residual_over_work_at_half:.2e} at half the run, "
                         f"{r.residual_over_work_at_end:.2e} at the end", "pass": r.pass_}
             for r in dr.rename(columns={"pass": "pass_"}).itertuples()]
    table = pd.DataFrame(rows)
    for name, df in (("stability", stab), ("grazing", graze), ("drift", dr), ("table", table)):
        atomic_write_text(out / f"{name}.csv", df.to_csv(index=False, float_format="%.6g"))
    md = ["| test | method | pass | numbers |", "|---|---|---|---|"]
    md += [f"| {r.test} | {r.method} | {'pass' if r._4 else 'FAIL'} | {r.numbers} |"
           for r in table.itertuples()]
    atomic_write_text(out / "table.md", "\n".join(md) + "\n")
    write_provenance(out, "stress", profile, time.perf_counter() - start)
    return out
