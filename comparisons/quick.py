"""Interim ``make compare``: one paper-A shear case with every backend.

Until the campaign pipeline lands (issue 4) this runs the paper's Model A at
packing 0.5 and gammadot = 10/s (the case of the paper's Fig. 5) with DGEM
and native Verlet (the paper's contact law), native Verlet with each engine's
law, and LAMMPS and LIGGGHTS where installed, and tabulates the steady
stresses with 95% confidence intervals, each run's energy-ledger residual
(native only: the engines report no dissipation) and its cost.
"""
from __future__ import annotations

import math
from pathlib import Path

from baselines import engine
from dgem.builders import paper_cell
from dgem.run import run

from .stats import block_mean, steady

CASE = {"model": "paper-A", "packing": 0.5, "rate": 10.0, "strain": 20.0, "seed": 1}
#: (label, method, law)
RUNS = (("dgem", "dgem", "kishino"), ("verlet", "verlet", "kishino"),
        ("verlet", "verlet", "lammps"), ("lammps", "lammps", "lammps"),
        ("verlet", "verlet", "liggghts"), ("liggghts", "liggghts", "liggghts"))


def run_quick(out: Path) -> str:
    base = paper_cell(CASE["model"], CASE["packing"], CASE["rate"], strain=CASE["strain"], seed=CASE["seed"])
    lines = [f"{base.name}, strain {CASE['strain']:g}, seed {CASE['seed']}; steady window = second half, "
             "95% CI from 10 block means",
             f"{'method':9} {'law':9} {'tau (N/m)':>20} {'sigma_yy (N/m)':>20} {'tau_R (N/m)':>20} {'tau_R/tau':>9} "
             f"{'|resid|/W':>9} {'wall s':>7} {'evals/step':>10}"]
    for label, method, law in RUNS:
        sc = base.replace(law=law)
        folder = Path(out) / f"{method}-{law}"
        if method in engine.ENGINES:
            if not engine.available(method):
                lines.append(f"{label:9} {law:9} not installed on this machine")
                continue
            r = engine.run(sc, method, folder)
        else:
            r = run(sc, method, folder, progress=True)
        s = r.series
        tau, sig, tr = (block_mean(steady(s[c])) for c in ("tau", "sigma_yy", "tau_R"))
        resid = abs(s["energy_residual"].iloc[-1]) / max(s["work"].iloc[-1], 1e-300)
        rtxt = "n/a" if math.isnan(resid) else f"{resid:.2e}"
        lines.append(f"{label:9} {law:9} {str(tau):>20} {str(sig):>20} {str(tr):>20} {tr.mean / tau.mean:>9.3f} "
                     f"{rtxt:>9} {r.meta['wall_s']:>7.2f} {s['iterations_mean'].mean():>10.2f}")
    return "\n".join(lines)
