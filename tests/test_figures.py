"""comparisons.figures on synthetic analysis tables: each figure's CSV holds
exactly the numbers it plots (the rows of its model, rate range and
backends, nothing invented, nothing dropped), its text quotes the analysis'
numbers, and the PNG is an image.  The figures drawn from run folders (5,
12, the profiles) are checked end to end in tests/test_compare.py."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from comparisons import figures
from harness.registry import BACKENDS

SHOWN = ("dgem", "verlet", "lammps")
RATES = (1.0, 5.0, 10.0, 40.0, 80.0)
A_OF = {"dgem": 3e-4, "verlet": 3.3e-4, "lammps": 2.7e-4}  # tau = a gammadot^2 exactly
WINDOWS = 4


def _summary() -> pd.DataFrame:
    rows = []
    for model in ("paper-A", "paper-B"):
        for packing in (0.4, 0.55):
            for b in SHOWN:
                for rate in RATES:
                    tau = A_OF[b] * packing * rate**2
                    row = {"model": model, "packing": packing, "rate": rate, "backend": b, "tau": tau,
                           "tau_ci": 0.1 * tau, "tau_se": 0.05 * tau, "ratio": 0.02 + rate / 1e3,
                           "ratio_ci": 0.004, "clustering": 1.0 + rate / 100, "strain": 20.0,
                           "rate_x_tcontact": rate * 1e-3}
                    for k in range(WINDOWS):
                        row |= {f"a_w{k}": tau / rate**2, f"a_w{k}_ci": 0.1 * tau / rate**2,
                                f"K_w{k}": 1.0 + k / 10, f"K_w{k}_ci": 0.05}
                    rows.append(row)
    return pd.DataFrame(rows)


def _bagnold() -> pd.DataFrame:
    return pd.DataFrame([{"model": model, "backend": b, "packing": packing, "a": A_OF[b] * packing,
                          "a_ci": 1e-5, "a_n": 3, "range_max": 10.0, "limit": 40.0, "n_tau": 2.0,
                          "n_tau_ci": 0.05, "ratio": 0.025, "ratio_ci": 0.003}
                         for model in ("paper-A", "paper-B") for packing in (0.4, 0.55) for b in SHOWN])


def _ran(*names):
    """Outcomes as the figures read them: which backends finished a run."""
    return [SimpleNamespace(ok=True, spec=SimpleNamespace(backend=BACKENDS[n])) for n in names]


def _is_image(path):
    with Image.open(path) as im:
        return im.format == "PNG" and min(im.size) > 100


def test_every_figure_has_its_caption():
    assert set(figures.CAPTIONS) == set(figures.FIGURES)


@pytest.mark.parametrize("name, model, rate_min", [("fig06", "paper-A", 0.0), ("fig11", "paper-B", 0.0),
                                                   ("fig13", "paper-B", 40.0)])
def test_tau_against_rate_plots_exactly_its_rows(tmp_path, name, model, rate_min):
    summary = _summary()
    text = figures.FIGURES[name](summary, _bagnold(), [], tmp_path, BACKENDS)
    table = pd.read_csv(tmp_path / f"{name}.csv")
    want = summary[(summary.model == model) & (summary.rate >= rate_min)]
    assert len(table) == len(want) and set(table.backend) == set(SHOWN) and set(table.model) == {model}
    merged = table.merge(want, on=["model", "packing", "rate", "backend"], suffixes=("", "_want"))
    assert len(merged) == len(want)
    np.testing.assert_allclose(merged.tau, merged.tau_want, rtol=1e-5)  # the CSV keeps 6 digits
    np.testing.assert_allclose(merged.tau_ci, merged.tau_ci_want, rtol=1e-5)
    assert _is_image(tmp_path / f"{name}.png")
    if name == "fig13":  # the exponent of tau = a gammadot^2 over the high rates, from the analysis' fit
        assert text.count("exponent 2.00") == len(SHOWN) * 2 and "over 2 rates" in text


@pytest.mark.parametrize("name, model", [("fig07", "paper-A"), ("fig09", "paper-B")])
def test_bagnold_coefficient_against_packing_plots_its_model(tmp_path, name, model):
    bagnold = _bagnold()
    text = figures.FIGURES[name](_summary(), bagnold, [], tmp_path, BACKENDS)
    table = pd.read_csv(tmp_path / f"{name}.csv")
    want = bagnold[bagnold.model == model]
    assert len(table) == len(want) and set(table.model) == {model}
    np.testing.assert_allclose(np.sort(table.a), np.sort(want.a), rtol=1e-5)
    assert f"dgem 0.55: a = {A_OF['dgem'] * 0.55:.3g}" in text
    assert _is_image(tmp_path / f"{name}.png")


@pytest.mark.parametrize("name, model", [("fig08", "paper-A"), ("fig10", "paper-B")])
def test_the_stress_ratio_plots_the_rates_up_to_ten(tmp_path, name, model):
    summary = _summary()
    figures.FIGURES[name](summary, _bagnold(), [], tmp_path, BACKENDS)
    table = pd.read_csv(tmp_path / f"{name}.csv")
    assert set(table.rate) == {1.0, 5.0, 10.0} and set(table.model) == {model}
    assert len(table) == len(summary[(summary.model == model) & (summary.rate <= 10.0)])


def test_a_backend_that_did_not_run_is_not_drawn(tmp_path):
    summary = _summary()
    summary = summary[summary.backend != "verlet"]
    figures.fig06(summary, _bagnold(), [], tmp_path, BACKENDS)
    assert "verlet" not in set(pd.read_csv(tmp_path / "fig06.csv").backend)
    assert figures._backends(summary, BACKENDS) == ["dgem", "lammps"]  # registry order


def test_the_profile_pair_is_the_reference_and_the_first_engine_that_ran():
    assert figures._profile_pair(_ran("verlet", "liggghts", "dgem", "lammps"), BACKENDS) == ("dgem", "lammps")
    assert figures._profile_pair(_ran("dgem", "liggghts"), BACKENDS) == ("dgem", "liggghts")
    assert figures._profile_pair(_ran("dgem", "verlet"), BACKENDS) == ("dgem", None)


def test_invariance_has_one_row_per_window_of_each_rate_of_the_pair(tmp_path):
    summary = _summary()
    figures.invariance(summary, _bagnold(), _ran("dgem", "lammps", "verlet"), tmp_path, BACKENDS)
    table = pd.read_csv(tmp_path / "invariance.csv")
    assert set(table.backend) == {"dgem", "lammps"}  # the pair only
    assert len(table) == 2 * 2 * len(RATES) * WINDOWS  # models x pair x rates x windows, packing 0.55
    # window centres across the run's strain
    assert sorted(set(table.strain)) == pytest.approx([(k + 0.5) / WINDOWS * 20.0 for k in range(WINDOWS)])
    assert _is_image(tmp_path / "invariance.png")


def test_answer_fit_draws_the_stated_estimator_and_the_ratio(tmp_path):
    """The answer figure plots every level of the stated tau estimator, of
    tau_R / tau and of the clustering index, for every cell, law and
    backend, and nothing else (the other estimator stays in the table); a backend outside the registry
    (a law's reference Verlet) is drawn from the style it ran with."""
    from comparisons.campaign import QUICK
    rows, fits = [], []
    for packing in (0.4, 0.55):
        for law, methods in (("kishino", ("dgem", "verlet")), ("liggghts", ("liggghts", "reference-liggghts"))):
            for q in ("tau", "tau_volume", "ratio", "clustering"):
                for m in methods:
                    for k in (0.5, 1.0, 2.0, 3.0):
                        rows.append({"model": "paper-A", "packing": packing, "rate": 10.0, "law": law,
                                     "quantity": q, "method": m, "level": k, "seeds": 24,
                                     "measured_rel": 0.01 * k, "measured_ci": 0.02, "fitted_rel": 0.01 * k,
                                     "fitted_ci": 0.01})
                    fits.append({"model": "paper-A", "packing": packing, "rate": 10.0, "law": law, "quantity": q,
                                 "method": m, "status": "fitted", "slope_rel": 0.01, "curvature_rel": 0.0})
    levels, answer = pd.DataFrame(rows), pd.DataFrame(fits)
    styles = {**{b: BACKENDS[b] for b in ("dgem", "verlet", "liggghts")},
              "reference-liggghts": QUICK.reference_backend("liggghts")}
    text = figures.answer_fit(levels, answer, "tau_volume", tmp_path, styles)
    plotted = pd.read_csv(tmp_path / "answer_fit.csv")
    assert set(plotted.quantity) == {"tau_volume", "ratio", "clustering"}
    assert len(plotted) == len(levels[levels.quantity != "tau"])
    assert set(plotted.method) == {"dgem", "verlet", "liggghts", "reference-liggghts"}
    assert _is_image(tmp_path / "answer_fit.png") and "dt / dt0 = 1" in text
    with pytest.raises(ValueError, match="no fitted answer ladder"):
        figures.answer_fit(levels[levels.quantity == "sigma_yy"], answer, "tau", tmp_path, styles)
