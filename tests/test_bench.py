"""The quick work-precision benchmark: its outputs' structure and physical
bounds (never its speed: timings are measured in `make bench`, not asserted)."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from comparisons.bench import PLANS, TARGETS, run_bench


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    run_bench(out, "quick")
    return out


def test_outputs(results):
    for name in ("two_disc.csv", "short_horizon.csv", "summary.csv", "divergence.json", "two_disc_restitution.png",
                 "two_disc_contact_time.png", "short_horizon.png", "throughput.csv", "throughput.png"):
        assert (results / name).exists(), name
    summary = pd.read_csv(results / "summary.csv")
    methods = {m for m, meth, _ in PLANS["quick"].methods}
    for (problem, q), g in summary.groupby(["problem", "quantity"]):
        assert set(g.target) == set(TARGETS) and set(g.method) <= methods
    assert "cost_vs_lammps" in summary.columns


def test_two_disc_errors_are_physical(results):
    td = pd.read_csv(results / "two_disc.csv")
    assert td.ok.all() and (td.wall_per_sim_s > 0).all()
    # first order in dt for restitution (the contact-end jump), bounded at these dt
    assert (td.e_restitution < 0.1).all()
    # DGEM's contact time is second order, Verlet's first: at equal dt DGEM is closer
    piv = td.pivot_table(index="dt", columns="method", values="e_contact_time")
    assert (piv["dgem-1e-6"] < piv["verlet"]).all()
    # LAMMPS and native Verlet hold the same bits on a head-on collision
    np.testing.assert_allclose(piv["lammps"], piv["verlet"], rtol=0)


def test_short_horizon_errors_grow_with_dt(results):
    sh = pd.read_csv(results / "short_horizon.csv")
    assert sh.ok.all()
    for m, g in sh.groupby("method"):
        e = g.sort_values("dt").error.to_numpy()
        assert np.all(e > 0) and np.all(np.diff(e) > 0), (m, e)
        assert e.max() < 1e-2  # a 1 ms horizon: far from divergence
    div = json.loads((results / "divergence.json").read_text())
    assert div["lyapunov_rate_per_s"] > 0 and div["divergence_time_s"] > div["horizon_s"]


def test_throughput_table(results):
    tp = pd.read_csv(results / "throughput.csv")
    assert set(tp.cell) == {"paper-B", "scaled 1000"}
    assert (tp.particle_steps_per_s > 0).all() and (tp.steps >= 50).all()
    # one force evaluation per step for the explicit methods, more for DGEM
    assert (tp[tp.method != "dgem-1e-6"].evals_per_step == 1).all()
    assert (tp[tp.method == "dgem-1e-6"].evals_per_step > 1).all()
    assert tp[tp.cell == "scaled 1000"].particles.iloc[0] > 1000
