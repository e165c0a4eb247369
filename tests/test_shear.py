"""Invariants of the sheared cell: momentum balance and the energy ledger.

* Momentum: internal contact forces cancel in pairs, so the change of the
  interior momentum equals the impulse of the rows.  Velocity Verlet's kicks
  are exactly the trapezoid rule on the forces, so the balance holds to
  round-off; DGEM's holds up to the impulse of its iteration residual
  (below tol of the largest contact load per disc and step).
* Energy: ``W - dK - dU - D_v - D_f`` is the integrator's own error (nothing
  in the ledger is computed from the integrator's update); it must be small
  and shrink with dt, for every contact law.
* Power: the rows' work is ``V gammadot integral(tau dt)`` (eqs. 45, 48), a
  consistency check between the ledger and the stress columns.
"""
from __future__ import annotations

import numpy as np
import pytest

from dgem import builders, config, run
from dgem.runfolder import RunFolder


@pytest.fixture(scope="module")
def cell():
    return builders.paper_cell("paper-A", 0.6, 10.0, strain=1.0, seed=3)


@pytest.mark.parametrize("method", ["verlet", "dgem-picard"])
def test_momentum_balance(tmp_path, cell, method):
    res = run.run(cell, method, tmp_path, progress=False)
    s = res.series
    ini = RunFolder(tmp_path).state("initial")
    inner = ini["boundary"] == 0
    p0 = np.array([(ini["m"] * ini["vx"])[inner].sum(), (ini["m"] * ini["vy"])[inner].sum()])
    dp = s[["momentum_x", "momentum_y"]].to_numpy() - p0
    j = s[["impulse_x", "impulse_y"]].to_numpy()
    jscale = np.abs(j).max()
    assert jscale > 1e-4  # the rows did push
    if method == "verlet":
        np.testing.assert_allclose(dp, j, rtol=0, atol=1e-10 * jscale)
    else:
        # residual impulse bound: steps * dt * interior discs * tol * load
        bound = res.meta["steps"] * res.meta["dt"] * cell.n_interior * config.DGEM_TOL * 10.0
        np.testing.assert_allclose(dp, j, rtol=0, atol=max(bound, 1e-10 * jscale))


@pytest.mark.parametrize("law", ["kishino", "lammps", "liggghts"])
@pytest.mark.parametrize("method", ["verlet", "dgem-picard"])
def test_energy_ledger_closes_and_converges(tmp_path, cell, method, law):
    scene = cell.replace(law=law)
    rel = {}
    for dt in (1e-5, 2.5e-6):
        s = run.run(scene, method, tmp_path / f"{dt:g}", dt=dt, progress=False).series
        w = s["work"].iloc[-1]
        assert w > 0
        assert (s["diss_viscous"].diff().dropna() >= -1e-15 * w).all()
        rel[dt] = abs(s["energy_residual"]).max() / w
    # bounds from the measured ledgers (README / issue note): Verlet ~1e-2,
    # DGEM ~1e-4 relative at the paper's dt, both at least first order
    assert rel[1e-5] < (0.03 if method == "verlet" else 5e-3), rel
    assert rel[2.5e-6] < 0.5 * rel[1e-5], rel


@pytest.mark.parametrize("method", ["verlet", "dgem-picard"])
def test_work_is_power_of_tau(tmp_path, cell, method):
    s = run.run(cell, method, tmp_path, progress=False).series
    dt_s = np.diff(np.concatenate([[0.0], s["t"].to_numpy()]))
    integral = np.sum(s["tau"].to_numpy() * dt_s) * cell.region_area * cell.boundary.rate
    # per-step means vs the ledger's trapezoid: they differ by the end terms only
    assert integral == pytest.approx(s["work"].iloc[-1], rel=2e-3)
