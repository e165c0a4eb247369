"""The quick work-precision benchmark: its outputs' structure and physical
bounds (never its speed: timings are measured in `make bench`, not asserted)."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from baselines.backend import tagged
from dgem.run import max_threads
from harness.registry import BACKENDS
from comparisons.bench import BARE, LONG_REF_DIVISOR, PLANS, TARGETS, _whole_steps, cheapest, run_bench


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    run_bench(out, "quick", BACKENDS)
    return out


def test_outputs(results):
    cell = PLANS["quick"].cells[0].slug
    for name in ("two_disc.csv", "short_horizon.csv", "long_run.csv", "long_reference.csv", "summary.csv",
                 "divergence.json", "two_disc_restitution.png", "two_disc_contact_time.png",
                 f"short_horizon_{cell}.png", f"short_horizon_median_{cell}.png", f"long_tau_bias_{cell}.png",
                 f"long_ledger_{cell}.png", "throughput.csv", "throughput.png", "specialised.csv", "threads.csv"):
        assert (results / name).exists(), name
    summary = pd.read_csv(results / "summary.csv")
    methods = set(tagged(BACKENDS, PLANS["quick"].methods))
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
        med = g.sort_values("dt").error_median.to_numpy()
        assert np.all(med > 0) and np.all(np.diff(med) > 0) and np.all(med <= e), (m, med)
    (div,) = json.loads((results / "divergence.json").read_text())
    assert div["cell"] == PLANS["quick"].cells[0].name
    assert div["lyapunov_rate_per_s"] > 0 and div["divergence_time_s"] > div["horizon_s"]


def test_long_run_statistics(results):
    lr = pd.read_csv(results / "long_run.csv")
    ref = pd.read_csv(results / "long_reference.csv")
    plan = PLANS["quick"]
    assert lr.ok.all() and set(lr.dt) == set(plan.long_dts)
    # one reference run per contact law and seed, at the smallest dt / LONG_REF_DIVISOR
    assert len(ref) == len(set(ref.law)) * plan.long_cells[0].seeds
    assert np.allclose(ref.dt, min(plan.long_dts) / LONG_REF_DIVISOR)
    assert (ref.tau > 0).all() and (ref.tau_ci > 0).all()
    assert (lr.tau > 0).all() and (lr.tau_bias_rel_ci > 0).all()
    # the bound is |bias| + CI, and "resolved" means |bias| > CI
    np.testing.assert_allclose(lr.tau_bias_bound, lr.tau_bias_rel.abs() + lr.tau_bias_rel_ci, rtol=1e-5)
    assert (lr.bias_resolved == (lr.tau_bias_rel.abs() > lr.tau_bias_rel_ci)).all()
    # the ledger: native methods only (the engines report no dissipation);
    # a residual below 10% of the work at these dt, and Verlet's first order
    # in dt (its energy error per collision is the restitution error, first
    # order: test_two_body) shows as growth with dt, above the reference's
    native = lr[lr.method.isin(["verlet", "dgem-1e-6"])]
    assert native.ledger_residual_per_work.between(0, 0.1).all()
    assert lr[lr.method == "lammps"].ledger_residual_per_work.isna().all()
    v = lr[lr.method == "verlet"].sort_values("dt").ledger_residual_per_work.to_numpy()
    assert v[1] > 1.3 * v[0] > ref[ref.law == "kishino"].ledger.max()
    summary = pd.read_csv(results / "summary.csv")
    ledger = summary[(summary.problem == "long_run") & (summary.quantity == "ledger_residual_per_work")]
    assert (ledger[ledger.method == "lammps"].note == "not measured for this method").all()


def test_cheapest_notes():
    df = pd.DataFrame({"problem": "p", "method": ["a", "a", "b", "c"], "dt": [1e-6, 2e-6, 1e-6, 1e-6],
                       "ok": True, "err": [5e-3, 2e-2, 0.5, np.nan], "res": [1e-3, 1e-3, 0.4, np.nan],
                       "wall_per_sim_s": [2.0, 1.0, 1.0, 1.0]})
    t = cheapest(df, "err", "a", targets=(1e-2,), resolution="res").set_index("method")
    assert t.loc["a", "dt"] == 1e-6 and t.loc["a", "cost_vs_a"] == 1.0
    assert t.loc["b", "note"].startswith("below the statistical resolution")
    assert t.loc["c", "note"] == "not measured for this method"


def test_thread_scaling_table(results):
    """Section (f): Verlet on one thread and on every core, interleaved
    repeats on each scaled cell; the ratios are those of the medians and
    of the bests (their values are the machine's, not asserted)."""
    th = pd.read_csv(results / "threads.csv")
    plan = PLANS["quick"]
    if max_threads() < 2:
        assert th.empty
        return
    assert list(th.cell) == [f"scaled {n}" for n in plan.sizes]
    assert (th.method == plan.reference).all() and (th.threads == max_threads()).all()
    assert (th.repeats == plan.thread_repeats).all() and (th.steps >= 50).all()
    for kind in ("median", "best"):
        assert (th[f"one_thread_{kind}_ms"] > 0).all() and (th[f"threads_{kind}_ms"] > 0).all()
        np.testing.assert_allclose(th[f"speedup_{kind}"], th[f"one_thread_{kind}_ms"] / th[f"threads_{kind}_ms"],
                                   rtol=1e-4)  # the CSV keeps 6 digits
    assert (th.one_thread_best_ms <= th.one_thread_median_ms).all()
    assert (th.threads_best_ms <= th.threads_median_ms).all()


def test_throughput_table(results):
    tp = pd.read_csv(results / "throughput.csv")
    assert set(tp.cell) == {"paper-B", "scaled 1000"}
    assert (tp.particle_steps_per_s > 0).all() and (tp.steps >= 50).all()
    # every engine also timed with its bare deck, same cell and steps; speeds quoted against bare LAMMPS's
    is_bare = tp.method.str.endswith(" " + BARE)
    bare, tp = tp[is_bare], tp[~is_bare]
    # native Verlet on every core too, on the scaled cells only
    threaded = tp.method.str.endswith(" threads")
    if max_threads() > 1:
        assert sorted(tp[threaded].cell) == ["scaled 1000"]
        assert list(tp[threaded].method) == [f"verlet {max_threads()} threads"]
    else:
        assert not threaded.any()
    tp = tp[~threaded]
    engines = tp[tp.method.map(lambda m: not BACKENDS[m].native)]
    assert len(engines) and sorted(bare.method) == sorted(m + " " + BARE for m in engines.method)
    pair = engines.merge(bare.assign(method=bare.method.str.removesuffix(" " + BARE)), on=["cell", "method"])
    assert len(pair) == len(engines) and (pair.steps_x == pair.steps_y).all()
    assert bare.evals_per_step.isna().all()
    ref = tp.columns[tp.columns.str.startswith("speedup_vs_lammps_bare")]
    assert list(ref) == ["speedup_vs_lammps_bare_deck"]
    lammps_bare = bare[bare.method == "lammps " + BARE]
    assert len(lammps_bare) == (2 if BACKENDS["lammps"].available() else 0)
    assert np.allclose(lammps_bare.speedup_vs_lammps_bare_deck, 1.0)
    # one force evaluation per step for the explicit methods, more for DGEM
    explicit = tp.method.map(lambda m: BACKENDS[m].solver == "verlet" or not BACKENDS[m].native)
    assert explicit.any() and (~explicit).any()
    assert (tp[explicit].evals_per_step == 1).all() and (tp[explicit].matvecs_per_step == 0).all()
    assert (tp[~explicit].evals_per_step > 1).all()
    # every Newton DGEM step converged (the fixed point's may not), and each
    # method's cost is quoted against Verlet's on the same cell
    newton = tp.method.map(lambda m: getattr(BACKENDS[m].descriptor, "krylov", 0) > 0)
    assert newton.any() and (tp[newton].unconverged_steps == 0).all()
    assert (tp[tp.method == "verlet"].cost_vs_verlet == 1).all()
    assert tp[tp.cell == "scaled 1000"].particles.iloc[0] > 1000


def test_specialised_kernels_table(results):
    """Section (e): every specialisation on every cell with every native
    integrator the plan compares, the specialised kernel actually run, and
    positive times (their ratio is measured, not asserted)."""
    from dgem.contact import SPECIALISATIONS

    sp = pd.read_csv(results / "specialised.csv")
    plan = PLANS["quick"]
    solvers = {BACKENDS[m].solver for m in tagged(BACKENDS, plan.methods) if BACKENDS[m].native}
    assert len(solvers) >= 2
    assert len(sp) == len(SPECIALISATIONS) * len(plan.cells) * len(solvers)
    assert set(sp.method) == solvers and set(sp.specialisation) == set(SPECIALISATIONS)
    assert (sp.kernel == sp.specialisation).all() and (sp.repeats == plan.special_repeats).all()
    times = sp[["general_median_us", "general_best_us", "specialised_median_us", "specialised_best_us"]]
    assert (times > 0).all().all() and (sp.steps >= 50).all()
    assert (sp.general_best_us <= sp.general_median_us).all()
    assert (sp.specialised_best_us <= sp.specialised_median_us).all()
    # csv: 6 significant digits, so a ratio of two rounded values to 1e-4
    assert np.allclose(sp.speedup_median, sp.general_median_us / sp.specialised_median_us, rtol=1e-4)
    assert np.allclose(sp.speedup_best, sp.general_best_us / sp.specialised_best_us, rtol=1e-4)


@pytest.mark.parametrize("profile", sorted(PLANS))
def test_plans_end_every_run_at_the_same_time(profile):
    """A horizon that is not a whole number of steps would end the runs at
    different times (5 ms at 8e-5 s did): every profile's spans divide."""
    plan = PLANS[profile]
    _whole_steps(plan.horizon, plan.cell_dts, "horizon")
    for c in plan.long_cells:
        _whole_steps(c.strain / c.rate, plan.long_dts, "run length")
    with pytest.raises(ValueError, match="not a whole number of steps of dt = 8e-05"):
        _whole_steps(5e-3, (1e-5, 8e-5), "horizon")


def test_results_page_section(results, tmp_path):
    """`dgem bench --page` writes the bench section of docs/results.md from
    the folder's own CSVs, with the provenance the bench wrote last."""
    from comparisons.results import PROVENANCE, update_page

    prov = json.loads((results / PROVENANCE).read_text())
    assert prov["command"] == "bench" and prov["profile"] == "quick" and prov["machine"]["cores"] >= 1
    page = update_page(tmp_path / "results.md", "bench", results).read_text()
    assert "Profile `quick`" in page and prov["date"] in page and prov["machine"]["cpu"] in page
    summary = pd.read_csv(results / "summary.csv")
    assert page.count("\n| ") >= len(summary) + 2
    for name in ("summary", "throughput", "specialised", "threads"):
        assert f"### {name}" in page
    assert "## make stress\n\nNot run yet." in page
