"""Verdict rules that can fail: negative controls on synthetic campaign tables.

Each table is what the analysis would produce for a flow that does *not*
behave as the paper says (Newtonian stress, a 1.5 power law, a flat
Bagnold coefficient, a Reynolds ratio that grows with the rate, models that
differ, a model without a Bagnold range); each verdict must then come out
"not reproduced".  Positive controls check that the same rules accept data
that do behave as claimed, and the Bagnold-limit test is run on pure
Bagnold data to measure its false-alarm rate against the stated one.
"""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from comparisons import conclusions as C
from comparisons.analysis import bagnold_range, bagnold_table
from dgem.config import LIMIT_ALPHA

A_RATES = (0.1, 0.5, 1.0, 5.0, 10.0)
B_RATES = tuple(float(r) for r in [*range(1, 11), *range(13, 41, 3), *range(50, 101, 10)])
T975_4 = 3.182446305284263  # Student t, 3 dof (4 replicas)


def _points(model, packing, rates, tau, ratio=0.1, rel_se=0.02, clustering=1.0, rng=None, sigma=None):
    """Ensemble rows as analysis.ensembles makes them: tau(rate) given, tau_R =
    ratio(rate) * tau, relative standard error rel_se (4 replicas)."""
    rows = []
    for r in rates:
        t = float(tau(r))
        q = float(ratio(r)) if callable(ratio) else ratio
        noise = 1.0 + (rng.normal(0.0, rel_se) if rng is not None else 0.0)
        row = {"model": model, "packing": packing, "rate": r, "backend": "x", "dt": 1e-5, "replicas": 4,
               "clustering": clustering, "dense_central": 1.0, "law": "kishino"}
        vals = {"tau": t * noise, "tau_R": q * t * noise, "tau_R_total": q * t * noise, "ratio": q,
                "ratio_total": q, "sigma_yy": (sigma or 2.0) * t}
        for k, v in vals.items():
            se = abs(v) * rel_se
            row |= {k: v, k + "_se": se, k + "_ci": T975_4 * se}
        rows.append(row)
    return rows


def _tables(rows):
    s = pd.DataFrame(rows)
    return s, bagnold_table(s)


def _bagnold_a(packings=(0.4, 0.55, 0.7), a=lambda p: 1e-3 * np.exp(8 * (p - 0.4) ** 2 / 0.09)):
    return [row for p in packings for row in _points("paper-A", p, A_RATES, lambda r, p=p: a(p) * r * r)]


# ------------------------------------------------------------ positive controls


def test_bagnold_data_reproduce_conclusions_1_to_4():
    rows = [row for p in (0.4, 0.55, 0.7) for row in
            _points("paper-A", p, A_RATES, lambda r, p=p: 1e-3 * np.exp(8 * (p - 0.4) ** 2 / 0.09) * r * r,
                    ratio=0.3 - p / 3)]
    s, b = _tables(rows)
    for judge in (C.c1, C.c2, C.c3, C.c4):
        v, ev = judge(s, b)
        assert v == C.REPRODUCED, (judge.__name__, ev)


# ------------------------------------------------------------ negative controls


@pytest.mark.parametrize("power", [1.0, 1.5])
def test_non_bagnold_stress_is_not_reproduced(power):
    s, b = _tables([row for p in (0.4, 0.55, 0.7) for row in _points("paper-A", p, A_RATES, lambda r: 0.01 * r ** power)])
    v, ev = C.c1(s, b)
    assert v == C.NOT, ev
    assert C.c3(s, b)[0] == C.NOT


def test_a_spurious_short_range_does_not_hide_a_wrong_exponent():
    """Newtonian data: the limit test may end the 'range' after two rates; the
    exponent is then taken over the three lowest rates and must fail."""
    s, b = _tables(_points("paper-A", 0.55, A_RATES, lambda r: 0.01 * r))
    assert C.c1(s, b)[0] == C.NOT


def test_flat_bagnold_coefficient_is_not_reproduced():
    s, b = _tables(_bagnold_a(a=lambda p: 2e-3))
    v, ev = C.c2(s, b)
    assert v == C.NOT and "does not change" in ev


def test_reynolds_ratio_growing_with_rate_is_not_reproduced():
    rows = [row for p in (0.4, 0.55, 0.7) for row in
            _points("paper-A", p, A_RATES, lambda r, p=p: 1e-3 * r * r, ratio=lambda r, p=p: (0.3 - p / 3) * (1 + r / 5))]
    s, b = _tables(rows)
    v, ev = C.c4(s, b)
    assert v == C.NOT, ev


def test_models_that_differ_are_not_equal():
    rows = _bagnold_a((0.55,)) + _points("paper-B", 0.55, B_RATES[:10], lambda r: 2 * 1e-3 * np.exp(8 * 0.0225 / 0.09) * r * r)
    s, b = _tables(rows)
    v, ev = C.c7(s, b)
    assert v == C.NOT, ev
    same = _bagnold_a((0.55,)) + _points("paper-B", 0.55, B_RATES[:10], lambda r: 1e-3 * np.exp(8 * 0.0225 / 0.09) * r * r)
    assert C.c7(*_tables(same))[0] == C.REPRODUCED


def test_fig5_claim_is_judged_and_can_fail():
    a = _points("paper-A", 0.5, (5.0, 10.0), lambda r: 1e-3 * r * r)
    b_equal = _points("paper-B", 0.5, (5.0, 10.0), lambda r: 1e-3 * r * r)
    b_off = _points("paper-B", 0.5, (5.0, 10.0), lambda r: 1.5e-3 * r * r)
    assert C.fig5(*_tables(a + b_equal))[0] == C.REPRODUCED
    assert C.fig5(*_tables(a + b_off))[0] == C.NOT


def test_a_model_without_a_bagnold_range_does_not_reproduce_conclusion_8():
    """Model B leaves gammadot^2 from its lowest rates on (a Newtonian-like tail
    after one point), Model A keeps Bagnold: no range in B is no evidence for 8."""
    rows = _bagnold_a((0.55,))
    rows += _points("paper-B", 0.55, B_RATES[:8], lambda r: 1e-3 * (r if r > 1 else 1.0) ** 0.5 * 20)
    s, b = _tables(rows)
    rb = b[b.model == "paper-B"].iloc[0]
    assert rb.range_n < 3 and pd.notna(rb.limit)
    assert C.c8(s, b)[0] == C.NOT


def test_no_departure_in_model_b_is_not_a_clustering_transition():
    rows = _points("paper-B", 0.55, B_RATES, lambda r: 1e-3 * r * r, clustering=3.0)
    assert C.c5(*_tables(rows))[0] == C.NOT  # clustered, but tau never leaves gammadot^2


def test_agreement_needs_equivalence_not_just_overlap():
    ref = _bagnold_a((0.55, 0.7))
    wide = [dict(r, backend="y") for r in _points("paper-A", 0.55, A_RATES, lambda r: 1.1e-3 * np.exp(8 * 0.0225 / 0.09) * r * r, rel_se=0.3)]
    for r in ref:
        r["backend"] = "ref"
    s = pd.DataFrame(ref + wide)
    b = bagnold_table(s)
    v, ev = C.agreement(s, b, "y", "ref")
    assert v == C.INCONCLUSIVE, ev  # the CIs overlap, but are too wide to call the two equal
    far = [dict(r, backend="z") for r in _points("paper-A", 0.55, A_RATES, lambda r: 2.0 * 1e-3 * np.exp(8 * 0.0225 / 0.09) * r * r)]
    s = pd.DataFrame(ref + far)
    assert C.agreement(s, bagnold_table(s), "z", "ref")[0] == C.NOT


def test_combined_verdicts_use_family_wise_intervals():
    """Twenty comparisons at 95% each would call one resolved by chance: the
    factor widens each CI to a family-wise 95% (Bonferroni)."""
    assert C.family(1) == pytest.approx(1.0)
    assert C.family(20) == pytest.approx(3.0233 / 1.95996, rel=1e-3)
    assert C.equivalence(0.5, 0.4, 0.0, 0.1) == C.NOT
    assert C.equivalence(0.5, 0.4 * C.family(20), 0.0, 0.1) == C.INCONCLUSIVE


# ------------------------------------------------------------ the limit test


def test_limit_is_found_where_bagnold_ends():
    tau = lambda r: 1e-3 * r * r if r <= 10 else 1e-3 * 100 * r / 10  # noqa: E731 (Bagnold, then linear)
    rows = _points("paper-B", 0.55, B_RATES, tau)
    rng, last, first = bagnold_range(pd.DataFrame(rows))
    assert last == 10.0 and first == 13.0


@pytest.mark.parametrize("rates", [A_RATES, B_RATES], ids=["model A grid", "model B grid"])
def test_limit_false_alarm_rate_on_pure_bagnold_data(rates):
    """With 4% noise per point (its CI stated), pure Bagnold data must show a
    limit in at most about LIMIT_ALPHA of the packings (binomial allowance)."""
    rng = np.random.default_rng(11)
    trials, alarms = 400, 0
    for _ in range(trials):
        rows = _points("paper-B", 0.55, rates, lambda r: 1e-3 * r * r, rel_se=0.04, rng=rng)
        alarms += bagnold_range(pd.DataFrame(rows))[2] is not None
    assert alarms / trials <= LIMIT_ALPHA + 3 * np.sqrt(LIMIT_ALPHA * (1 - LIMIT_ALPHA) / trials), alarms / trials


# ------------------------------------------------------------ eq. 47 and rate invariance


def _energy_points(share, ratio=0.3, rel_se=0.02):
    """Points whose dissipation over work is 1 + share * tau_R / tau."""
    rows = _points("paper-A", 0.4, A_RATES, lambda r: 1e-3 * r * r, ratio=ratio, rel_se=rel_se)
    for row in rows:
        dw = 1.0 + share * ratio
        row |= {"dissipation_over_work": dw, "dissipation_over_work_se": 0.02,
                "dissipation_over_work_ci": T975_4 * 0.02, "dissipation_source": "ledger"}
    return pd.DataFrame(rows)


def test_energy_balance_data_do_not_reproduce_eq_47():
    """Dissipation equal to the rows' work (the steady energy balance) is the
    negative control of eq. 47; dissipation of (tau + tau_R) gammadot V its
    positive control; too few resolved points are inconclusive."""
    v, ev = C.energy(_energy_points(0.0), None)
    assert v == C.NOT, ev
    assert C.energy(_energy_points(1.0), None)[0] == C.REPRODUCED
    weak = _energy_points(0.0, ratio=0.01)
    assert C.energy(weak, None)[0] == C.INCONCLUSIVE  # tau_R / tau too small to tell the two apart


def _window_points(a_of_rate, K=1.8, rel_se=0.03, rates=(5.0, 10.0, 20.0, 40.0)):
    rows = _points("paper-B", 0.55, rates, lambda r: 1e-3 * r * r)
    for row in rows:
        row |= {"strain": 20.0, "rate_x_tcontact": row["rate"] * 2.4e-4}
        for k in range(4):
            for q, v in (("a", a_of_rate(row["rate"], k)), ("K", K)):
                row |= {f"{q}_w{k}": v, f"{q}_w{k}_se": rel_se * v, f"{q}_w{k}_ci": T975_4 * rel_se * v}
    return pd.DataFrame(rows)


def test_rate_invariance_fails_where_the_curves_do_not_collapse():
    same = _window_points(lambda r, k: 1e-3)
    assert C.invariance(same, None)[0] == C.REPRODUCED
    v, ev = C.invariance(_window_points(lambda r, k: 1e-3 * (0.5 if r >= 40 else 1.0)), None)
    assert v == C.NOT and "40/s over 5/s" in ev, ev
    noisy = _window_points(lambda r, k: 1e-3, rel_se=0.3)
    assert C.invariance(noisy, None)[0] == C.INCONCLUSIVE
    one_rate = _window_points(lambda r, k: 1e-3, rates=(5.0,))
    assert C.invariance(one_rate, None)[0] == C.UNTESTED


def test_a_ratio_over_an_unresolved_denominator_is_not_called_different():
    """Linear error propagation fails when the denominator's CI reaches half of
    it (one replica far off): such a ratio is unresolved, never 'different'."""
    assert C._ratio_equivalence(1.0, 0.6, 0.1, 0.01, 0.25)[0] == C.INCONCLUSIVE
    assert C._ratio_equivalence(1.0, 0.1, 0.5, 0.01, 0.25)[0] == C.NOT
    assert C._ratio_equivalence(1.0, 0.01, 1.02, 0.01, 0.25)[0] == C.REPRODUCED
