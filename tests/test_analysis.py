"""Replica ensembles: CIs from independent seeds, and fits whose CIs carry
the correlation between the rates of one seed.

Synthetic run tables stand in for campaigns: the statistics are checked
against hand computations and, by simulation, for coverage (a 95% interval
must contain the true value about 95% of the time; the within-run block CI
and a fit to the means that ignores the seed correlation must be shown to
fail where they do).
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from comparisons import analysis
from comparisons.analysis import DRIFT_QUANTITIES, ENSEMBLE_MEANS, ENSEMBLE_QUANTITIES, ensembles, fit_a, over_replicas
from comparisons.limit import answer_table
from dgem.config import STATIONARITY_ALPHA

T975 = {2: stats.t.ppf(0.975, 1), 4: stats.t.ppf(0.975, 3), 6: stats.t.ppf(0.975, 5)}


def _runs(values_by_seed: dict[int, dict[float, float]], block_ci: float = 1e-3, packing: float = 0.5):
    """A run table: one row per (seed, rate) with tau = the value and every other
    quantity filled so that ensembles() can average it."""
    rows = []
    for seed, by_rate in values_by_seed.items():
        for rate, tau in by_rate.items():
            row = {"model": "paper-A", "packing": packing, "rate": rate, "backend": "x", "strain": 10.0,
                   "seed": seed, "dt": 1e-5, "law": "kishino", "unconverged": 0.0, "frozen_contacts": 0.0, "wall_s": 1.0, "steps": 100}
            rows.append(_fill(row, tau, block_ci))
    return pd.DataFrame(rows)


def _fill(row: dict, value: float, block_ci: float) -> dict:
    """Every per-run column ensembles() reads: each quantity = value, no drift."""
    for q in ENSEMBLE_QUANTITIES:
        row[q], row[q + "_ci"] = value, block_ci
    for q in ENSEMBLE_MEANS:
        row[q] = 1.0
    for q in DRIFT_QUANTITIES:
        row[q], row[q + "_drift"], row[q + "_drift_ci"] = value, 0.0, block_ci
    row["dissipation_source"] = "ledger"
    return row


def test_replica_ci_is_student_t_over_the_seeds():
    taus = [1.0, 1.4, 0.8, 1.2]
    ens = ensembles(_runs({s + 1: {10.0: t} for s, t in enumerate(taus)}, block_ci=0.01)).iloc[0]
    se = np.std(taus, ddof=1) / 2.0
    assert ens.replicas == 4 and ens.ci_source == "replicas" and ens.seeds == "1 2 3 4"
    assert ens.tau == pytest.approx(np.mean(taus))
    assert ens.tau_se == pytest.approx(se) and ens.tau_ci == pytest.approx(T975[4] * se)
    assert ens.tau_block_ci == pytest.approx(math.sqrt(4 * 0.01**2) / 4)
    assert ens.tau_ci_over_block == pytest.approx(T975[4] * se / 0.005)


def test_one_replica_falls_back_to_the_block_ci_and_says_so():
    ens = ensembles(_runs({1: {10.0: 2.0}}, block_ci=0.3)).iloc[0]
    assert ens.replicas == 1 and ens.ci_source == "blocks"
    assert ens.tau_ci == pytest.approx(0.3) and ens.tau_se == pytest.approx(0.3 / stats.t.ppf(0.975, 9))


def _campaign(rng, a_true, seeds, rates, seed_sd, noise_sd):
    """tau = a gammadot^2 (1 + seed effect shared by every rate + independent noise)."""
    out = {}
    for s in range(1, seeds + 1):
        shared = rng.normal(0.0, seed_sd)
        out[s] = {r: a_true * r * r * (1.0 + shared + rng.normal(0.0, noise_sd)) for r in rates}
    return out


def test_fit_ci_from_replicas_covers_the_true_value_where_the_naive_one_does_not():
    """A seed's packing is shared by its runs at every rate, so their errors are
    correlated.  The per-seed fit spread (over_replicas) must cover the true a
    at about the nominal rate; the fit to the ensemble means with independent
    errors must be shown to undercover on the same data (else the test could
    not tell the two apart)."""
    rng = np.random.default_rng(20261214)
    a_true, rates, trials = 3e-4, (1.0, 5.0, 10.0), 400
    hit_rep = hit_naive = 0
    for _ in range(trials):
        runs = _runs(_campaign(rng, a_true, 4, rates, seed_sd=0.3, noise_sd=0.05))
        ens = ensembles(runs)
        rep = over_replicas(fit_a, ens, runs, "rate", "tau")
        naive = fit_a(ens.rate, ens.tau, ens.tau_se)
        hit_rep += abs(rep.value - a_true) <= rep.ci
        hit_naive += abs(naive.value - a_true) <= naive.ci
    # binomial sd at p = 0.95 over 400 trials is 1.1%: 0.90-0.99 is > 4 sd wide
    assert 0.90 <= hit_rep / trials <= 0.99, hit_rep / trials
    assert hit_naive / trials < 0.90, hit_naive / trials
    assert rep.value == pytest.approx(naive.value)  # same weights: the mean of the fits is the fit of the means


def test_block_cis_of_correlated_runs_undercover():
    """The within-run block CI ignores the seed-to-seed spread: on data whose
    seeds differ by more than their blocks resolve it must undercover, while
    the replica CI keeps its nominal coverage."""
    rng = np.random.default_rng(7)
    truth, trials, hit_rep, hit_block = 1.0, 400, 0, 0
    for _ in range(trials):
        taus = truth * (1.0 + rng.normal(0.0, 0.3, size=6))
        ens = ensembles(_runs({s + 1: {10.0: t} for s, t in enumerate(taus)}, block_ci=0.1)).iloc[0]
        hit_rep += abs(ens.tau - truth) <= ens.tau_ci
        hit_block += abs(ens.tau - truth) <= ens.tau_block_ci
    assert 0.90 <= hit_rep / trials <= 0.99
    assert hit_block / trials < 0.6


def test_a_seed_missing_a_rate_is_left_out_of_the_spread():
    values = {1: {1.0: 1e-4, 10.0: 1e-2}, 2: {1.0: 2e-4, 10.0: 2e-2}, 3: {1.0: 3e-4}}
    runs = _runs(values)
    ens = ensembles(runs)
    rep = over_replicas(fit_a, ens, runs, "rate", "tau")
    per_seed = [fit_a(ens.rate, [values[s][1.0], values[s][10.0]], ens.tau_se).value for s in (1, 2)]
    assert rep.value == pytest.approx(np.mean(per_seed))
    assert rep.ci == pytest.approx(T975[2] * np.std(per_seed, ddof=1) / math.sqrt(2))


def _answer_runs(bias: float, spread: float, seeds: int = 24, lammps_limit: float = 1.3):
    """The answer ladder of one cell as run rows: verlet (0.5-3 dt0) and dgem
    (1-4 dt0) of the kishino law sharing the limit 1.0, verlet off it by
    ``bias`` per dt0; lammps and verlet-lammps of the lammps law sharing
    ``lammps_limit``, with no dt dependence.  Replica spread ``spread``."""
    rng = np.random.default_rng(3)
    rows = []
    ladders = (("verlet", "kishino", (0.5, 1, 2, 3), 1.0, bias), ("dgem", "kishino", (1, 2, 3, 4), 1.0, 0.0),
               ("verlet-lammps", "lammps", (0.5, 1, 2, 3), lammps_limit, 0.0),
               ("lammps", "lammps", (1, 2, 3), lammps_limit, 0.0))
    for backend, law, levels, limit, slope in ladders:
        for k in levels:
            for s in range(1, seeds + 1):
                row = {"model": "paper-A", "packing": 0.7, "rate": 10.0, "backend": backend, "strain": 10.0,
                       "seed": s, "dt": 1e-5 * k, "role": "answer", "law": law, "unconverged": 0.0,
                       "frozen_contacts": 0.0, "wall_s": 1.0 / k, "steps": 100}
                row = _fill(row, limit * (1.0 + slope * k) * (1.0 + spread * rng.normal()), 1e-3)
                rows.append({**row, "energy_residual_rel": 0.01 * k})
    return pd.DataFrame(rows)


@pytest.mark.parametrize("bias,spread,resolved", [(0.05, 0.02, True), (0.05, 0.30, False), (0.0, 0.02, False)])
def test_answer_resolves_a_bias_only_when_the_replicas_do(bias, spread, resolved):
    """Each law's backends are fitted together and apart from the other
    law's (whose limit is 30% higher); Verlet's bias at dt0 is resolved
    exactly when its replicas resolve it, the others' never (no dt
    dependence), and the energy residual at dt0 rides along."""
    ans = answer_table(_answer_runs(bias, spread))
    tau = ans[ans.quantity == "tau"].set_index("method")
    assert set(tau.index) == {"verlet", "dgem", "lammps", "verlet-lammps"} and (tau.status == "fitted").all()
    assert tau.loc["verlet", "levels"] == "0.5 1 2 3" and tau.loc["dgem", "levels"] == "1 2 3 4"
    for backend, limit in (("lammps", 1.3), ("dgem", 1.0)):  # each law its own limit
        assert abs(tau.loc[backend, "limit"] - limit) <= 2 * tau.loc[backend, "limit_ci"]
    assert bool(tau.loc["verlet", "resolved"]) is resolved
    assert abs(tau.loc["verlet", "bias_rel"] - bias) <= tau.loc["verlet", "bias_ci"]
    # the others have no dt dependence (whether one is flagged by chance is the negative control's
    # rate, tests/test_limit.py): each within 2 CI half-widths of 0, about 4 sigma
    null = tau.drop(index="verlet")
    assert (null.bias_rel.abs() <= 2 * null.bias_ci).all() and tau.shared.all()
    assert tau.loc["verlet", "energy_residual_rel"] == pytest.approx(0.01)
    assert pd.isna(tau.loc["lammps", "direct_rel"]) and math.isfinite(tau.loc["verlet", "direct_rel"])


def test_answer_says_when_a_law_has_too_few_seeds():
    runs = _answer_runs(0.05, 0.02, seeds=2)
    ans = answer_table(runs)
    assert (ans.status.str.startswith("not estimated")).all() and not ans.resolved.any()
    assert answer_table(runs[runs.role == "campaign"]).empty


def test_the_moment_share_is_resolved_only_where_the_volume_average_departs_from_eq48():
    """analysis.volume_table at dt0: a volume average that follows eq. 48 at
    half its scatter gives an unresolved share and a variance ratio of 4; one
    10% below eq. 48 (the moment still growing) gives the share 10%,
    resolved, in every (point, backend) pair."""
    runs = _answer_runs(0.0, 0.02)
    mean = runs.groupby(["backend", "dt"]).tau.transform("mean")
    steady = analysis.volume_table(runs.assign(tau_volume=mean + 0.5 * (runs.tau - mean)))
    growing = analysis.volume_table(runs.assign(tau_volume=0.9 * runs.tau))
    assert len(steady) == len(growing) == 4 and (steady.seeds == 24).all()  # the dt0 runs of each backend
    assert (steady.moment_share.abs() <= steady.moment_share_ci).all()
    assert np.allclose(steady.variance_ratio, 4.0)
    assert np.allclose(growing.moment_share, 0.1) and (growing.moment_share_ci < 0.01).all()
    assert analysis.volume_table(runs.drop(columns="tau_volume")).empty


@pytest.mark.parametrize("share,drift,steady", [(0.0, 0.0, True), (0.10, 0.0, False), (0.0, 0.08, False)])
def test_an_answer_cell_whose_window_still_evolves_says_so(share, drift, steady):
    """limit.window_steadiness over the cell's ensemble (every backend and
    level of a seed averaged, one seed one replica): a moment share or a
    drift of tau of 8-10% at 2% scatter per run is resolved and named in the
    cell's sentence; none, with the same scatter, is not."""
    from comparisons.report import _answer_text

    runs = _answer_runs(0.0, 0.02)
    rng = np.random.default_rng(11)
    runs = runs.assign(tau_volume=runs.tau * (1.0 - share - 0.02 * rng.normal(size=len(runs))),
                       tau_drift=runs.tau * (drift + 0.02 * rng.normal(size=len(runs))))
    ans = answer_table(runs)
    assert (ans.window_steady == steady).all() and ans.window_share.nunique() == 1
    assert abs(ans.window_share.iloc[0] - share) <= ans.window_share_ci.iloc[0]
    assert abs(ans.window_drift.iloc[0] - drift) <= ans.window_drift_ci.iloc[0]
    assert ("its window is not steady" in _answer_text(ans)) is not steady


def test_each_level_of_the_ladder_states_its_drift_and_only_a_real_one_is_resolved():
    """limit.level_drift: a drift of tau over the window of 10% at one level
    (verlet at dt0 x 2), at 2% scatter per run and 24 seeds, is resolved
    there and measured to within 1%; the 14 other levels, with the same
    scatter and no drift, resolve at the nominal 5%: over 20 draws (280
    levels, 14 expected) between 4 and 27 (binomial, both tails under
    0.1%)."""
    from comparisons.limit import level_drift
    from comparisons.report import _drift_text, _drift_view

    runs = _answer_runs(0.0, 0.02)
    hit = (runs.backend == "verlet") & np.isclose(runs.dt, 2e-5)
    chance = 0
    for seed in range(20):
        rng = np.random.default_rng(seed)
        drifting = runs.assign(tau_drift=runs.tau * (np.where(hit, 0.10, 0.0) + 0.02 * rng.normal(size=len(runs))))
        drift = level_drift(drifting)
        assert len(drift) == 15 and (drift.seeds == 24).all()
        real = (drift.backend == "verlet") & (drift.level == 2.0)
        assert drift[real].resolved.all() and abs(float(drift[real].drift.iloc[0]) - 0.10) < 0.01
        chance += int(drift[~real].resolved.sum())
    assert 4 <= chance <= 27, chance
    assert f"resolved at {int(drift.resolved.sum())} of 15" in _drift_text(drift)
    view = _drift_view(drift)
    assert len(view) == 4 and list(view.columns[-5:]) == [f"dt0 x {k:g}" for k in (0.5, 1, 2, 3, 4)]
    assert level_drift(drifting.drop(columns="tau_drift")).empty


def test_the_answer_states_the_estimator_with_the_narrower_errors():
    from comparisons.report import answer_estimator

    def ans(tau_ci, volume_ci):
        rows = [{"quantity": "tau", "status": "fitted", "bias_ci": tau_ci}]
        if volume_ci is not None:
            rows.append({"quantity": "tau_volume", "status": "fitted", "bias_ci": volume_ci})
        return pd.DataFrame(rows + [{"quantity": "ratio", "status": "fitted", "bias_ci": 1e-9}])

    assert answer_estimator(ans(0.02, 0.01))[0] == "tau_volume"
    chosen, why = answer_estimator(ans(0.01, 0.02))
    assert chosen == "tau" and "±1%" in why and "±2%" in why
    assert answer_estimator(ans(0.01, None)) == ("tau", "")


# ------------------------------------------------------------ stationarity


def _replicas(drift, spread, reps=4, rng=None):
    """Run rows of one point whose quantities drift by ``drift`` (relative) between
    the steady window's halves, with seed-to-seed scatter ``spread``."""
    rows = []
    for seed in range(1, reps + 1):
        row = {"seed": seed}
        for q in analysis.DRIFT_QUANTITIES:
            level = 2.0
            row[q] = level
            row[q + "_drift"] = level * (drift + spread * rng.normal())
            row[q + "_drift_ci"] = level * spread
        rows.append(row)
    return pd.DataFrame(rows)


def test_stationarity_flags_a_drift_and_keeps_its_false_alarm_rate():
    rng = np.random.default_rng(5)
    trials = 400
    alarms = sum(not analysis.stationarity(_replicas(0.0, 0.05, rng=rng))["stationary"] for _ in range(trials))
    bound = STATIONARITY_ALPHA + 3 * np.sqrt(STATIONARITY_ALPHA * (1 - STATIONARITY_ALPHA) / trials)
    assert alarms / trials <= bound, alarms / trials
    hits = sum(not analysis.stationarity(_replicas(0.3, 0.05, rng=rng))["stationary"] for _ in range(50))
    assert hits >= 48
    row = analysis.stationarity(_replicas(0.3, 0.01, rng=rng))
    assert "+30%" in row["drift_in"] and row["tau_drift_p"] < 1e-3


def test_each_level_states_its_energy_residual():
    """limit.level_drift carries the ledger's residual per level: the mean of
    the runs' energy_residual_rel over the seeds with its t CI (here 1% per
    dt0, exactly, so a zero-width CI), NaN where a backend keeps no ledger;
    the report's view shows the levels of the backends with one."""
    from comparisons.limit import level_drift
    from comparisons.report import _ledger_view

    runs = _answer_runs(0.0, 0.02).assign(tau_drift=0.0)
    runs.loc[runs.backend == "lammps", "energy_residual_rel"] = np.nan  # an engine: no ledger
    noisy = runs.backend == "dgem"
    runs.loc[noisy, "energy_residual_rel"] *= 1.0 + 0.1 * np.random.default_rng(5).normal(size=int(noisy.sum()))
    drift = level_drift(runs).set_index(["backend", "level"])
    assert drift.loc[("verlet", 2.0)].energy_residual == pytest.approx(0.02)
    assert drift.loc[("verlet", 2.0)].energy_residual_ci == pytest.approx(0.0, abs=1e-15)
    d = runs[noisy & np.isclose(runs.dt, 3e-5)].energy_residual_rel
    assert drift.loc[("dgem", 3.0)].energy_residual_ci == pytest.approx(
        stats.t.ppf(0.975, len(d) - 1) * d.std(ddof=1) / math.sqrt(len(d)))
    assert drift.loc[("lammps", 1.0)][["energy_residual", "energy_residual_ci"]].isna().all()
    view = _ledger_view(drift.reset_index())
    assert set(view.backend) == {"verlet", "dgem", "verlet-lammps"} and "2 ± 0%" in set(view["dt0 x 2"])
