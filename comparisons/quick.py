"""Interim ``make compare``: one paper-A shear case with both native methods.

Until the campaign pipeline lands (issue 4) this runs the paper's Model A at
packing 0.5 and gammadot = 10/s (the case of the paper's Fig. 5) with DGEM and
native Verlet, and tabulates the steady stresses with 95% confidence
intervals and each method's energy-ledger residual and cost.
"""
from __future__ import annotations

from pathlib import Path

from dgem.builders import paper_cell
from dgem.run import run

from .stats import block_mean, steady

CASE = {"model": "paper-A", "packing": 0.5, "rate": 10.0, "strain": 20.0, "seed": 1}
METHODS = ("dgem", "verlet")


def run_quick(out: Path) -> str:
    sc = paper_cell(CASE["model"], CASE["packing"], CASE["rate"], strain=CASE["strain"], seed=CASE["seed"])
    lines = [f"{sc.name}, strain {CASE['strain']:g}, seed {CASE['seed']}, law {sc.law}; steady window = "
             "second half, 95% CI from 10 block means",
             f"{'method':8} {'tau (N/m)':>20} {'sigma_yy (N/m)':>20} {'tau_R (N/m)':>20} {'tau_R/tau':>10} "
             f"{'|resid|/W':>10} {'wall s':>8} {'evals/step':>10}"]
    for m in METHODS:
        r = run(sc, m, Path(out) / m, progress=True)
        s = r.series
        tau = block_mean(steady(s["tau"]))
        sig = block_mean(steady(s["sigma_yy"]))
        tr = block_mean(steady(s["tau_R"]))
        resid = abs(s["energy_residual"].iloc[-1]) / max(s["work"].iloc[-1], 1e-300)
        lines.append(f"{m:8} {str(tau):>20} {str(sig):>20} {str(tr):>20} {tr.mean / tau.mean:>10.3f} "
                     f"{resid:>10.2e} {r.meta['wall_s']:>8.2f} {s['iterations_mean'].mean():>10.2f}")
    return "\n".join(lines)
