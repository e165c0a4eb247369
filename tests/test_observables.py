"""Observables (dgem/observables.py): the per-step accumulation against NumPy,
and the volume-averaged shear stress against eq. 48, through the virial theorem.

For the interior, d/dt sum m y v1 = sum m v1 v2 + sum y F1 exactly, so at
every instant eq. 48's tau equals the volume average (kinetic part
``tau_R_total``, contact part ``tau_contact``) plus (1/V) dG/dt, G = sum m y
v1 (``moment_xy``).  A native run accumulates the contact virial in its pair
loop and G at each sample's end independently, so the identity checks both,
and the sign and the lever arm of every contact term.  Tolerances: the
integrators satisfy it to their quadrature error, measured (paper-A 0.55,
strain 2, dt0/4) at 1.5e-4 to 3.7e-4 of the largest |tau| per sample and
1e-7 to 3e-7 of tau over the run; at dt0 1.1e-3 to 1.6e-3 and 1e-4.  A wrong
sign or lever arm is an error of order 1, and over this start-up the moment
term itself is more than 5% of tau (asserted), so the check cannot pass by
that term being small.
"""
from __future__ import annotations

import numpy as np
import pytest

from comparisons.analysis import volume_stress
from dgem import builders, config, observables, run
from dgem.runfolder import RunFolder
from dgem.state import DISC_SUMS, SUMS, record, record_floats

from .cells import overlapping_cell


@pytest.mark.parametrize("method", ["verlet", "dgem"])
def test_eq48_is_the_volume_average_plus_the_growth_of_the_moment(tmp_path, method):
    scene = builders.paper_cell("paper-A", 0.55, 10.0, strain=2.0, seed=1, dt=2.5e-6).replace(
        observables=("stress", "reynolds"))
    result = run.run(scene, method, tmp_path, progress=False)
    s = result.series
    folder = RunFolder(tmp_path)
    by_moment = volume_stress(s, folder.state("initial"), scene.region_area)
    direct = (s["tau_R_total"] + s["tau_contact"]).to_numpy()
    tau = s["tau"].to_numpy()
    assert np.all(np.isfinite(by_moment)) and np.all(np.isfinite(direct))
    assert np.abs(by_moment - direct).max() <= 2e-3 * np.abs(tau).max()
    assert abs(by_moment.mean() - direct.mean()) <= 1e-5 * tau.mean()
    # not vacuous: the moment's growth is a sizeable part of tau here
    assert (tau.mean() - direct.mean()) >= 0.05 * tau.mean()


def test_a_scene_without_the_stress_observable_has_no_volume_average(tmp_path):
    scene = builders.paper_cell("paper-A", 0.55, 10.0, strain=0.2, seed=1).replace(observables=("kinetic",))
    s = run.run(scene, "verlet", tmp_path, progress=False).series
    assert s["tau_contact"].isna().all() and s["moment_xy"].isna().all()


def test_accumulate_matches_numpy():
    scene, state = overlapping_cell()
    sums = record(SUMS)
    record_floats(sums)[:] = np.arange(len(SUMS.names)) + 1.0
    accumulator = record(observables.ACCUMULATOR)
    ledger = record(observables.LEDGER)
    rate, dt = 10.0, 1e-5
    observables._accumulate(state, np.arange(len(state.x)), sums, dt, rate, True, 3, False, 0.25, 7, 1, accumulator,
                            ledger, np.zeros(config.BUILD_CHUNKS, DISC_SUMS))
    inner = state.kind == 0
    m = state.m[inner]
    np.testing.assert_allclose(accumulator["rs"],
                               np.sum(m * (state.vx[inner] - rate * state.y[inner]) * state.vy[inner]))
    np.testing.assert_allclose(accumulator["rst"], np.sum(m * state.vx[inner] * state.vy[inner]))
    np.testing.assert_allclose(accumulator["kt_sum"],
                               0.5 * np.sum(m * (state.vx[inner] ** 2 + state.vy[inner] ** 2)))
    np.testing.assert_allclose(accumulator["kr_sum"], 0.5 * np.sum(state.inertia[inner] * state.w[inner] ** 2))
    assert accumulator["unconv"] == 1 and accumulator["its"] == 3 and accumulator["resmax"] == 0.25
    np.testing.assert_allclose(ledger["work"], 0.5 * dt * sums["row_power"])
    np.testing.assert_allclose(ledger["diss_friction"], sums["friction"])
