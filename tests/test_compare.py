"""The comparison pipeline end to end: the quick campaign (the suite's
smaller one, TEST_REPLICAS seeds per point) and its report, a real
browser's first screen, regression of its headline numbers, and the cache
on a rerun.

The quick campaign (about 6 minutes on 2 cores) runs once per test session.
Regression tolerance: a headline number may move by up to three times the
combined 95% CI of the stored and the new value.  Unchanged code reproduces
the stored numbers exactly (every run is deterministic); a change that only
reorders floating-point sums sends the chaotic trajectories elsewhere, and
then the new numbers are independent draws, which this tolerance admits
(about 4 standard deviations for ~55 numbers: a false alarm well under 1%).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from comparisons.campaign import PROFILES
from comparisons.conclusions import AGREEMENT, CONCLUSIONS, INVARIANCE
from comparisons.executor import execute
from comparisons.figures import FIGURES
from comparisons.report import answer_estimator, compare, specs_for
from harness.registry import BACKENDS

STORED = Path(__file__).parent / "regression" / "quick_headline.json"
#: seeds per point in the suite's quick campaign (make compare runs the profile's 4;
#: two keep the suite within its time and still give replica CIs)
TEST_REPLICAS = 2
TEST_ANSWER_REPLICAS = 3  # the fewest the answer's joint fit takes
VERDICTS = {"reproduced", "not reproduced", "inconclusive", "not tested", "reference"}


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    root = tmp_path_factory.mktemp("quick")
    index, outcomes = compare("quick", registry=BACKENDS, replicas=TEST_REPLICAS, runs=root / "runs", reports=root / "reports", workers=2, progress=False,
                              answer_replicas=TEST_ANSWER_REPLICAS)
    return root, index, outcomes


def test_quick_report_is_complete(quick):
    root, index, outcomes = quick
    assert index == root / "reports" / "index.html" and index.exists()
    # everything runs, except an engine this machine lacks (reported as such)
    bad = [(o.spec.label(), o.reason) for o in outcomes  # above a stability estimate, a failure is a result
           if not (o.ok or o.status == "unavailable" or o.spec.allow_unstable_dt)]
    assert not bad, bad
    assert len(outcomes) == len(specs_for("quick", BACKENDS, replicas=TEST_REPLICAS,
                                          answer_replicas=TEST_ANSWER_REPLICAS))
    rep = root / "reports"
    for name in FIGURES:
        for ext in ("png", "csv", "txt"):
            assert (rep / f"{name}.{ext}").exists(), f"{name}.{ext}"
    # the reference DGEM (Newton) commits no unconverged step anywhere in the campaign
    runs = pd.read_csv(rep / "runs.csv")
    dgem = runs[runs.backend == "dgem"]
    assert len(dgem) > 40 and dgem.unconverged.sum() == 0
    v = pd.read_csv(rep / "verdicts.csv")
    assert list(v.conclusion) == [*CONCLUSIONS, AGREEMENT, INVARIANCE]
    # eq. 47 and the rate invariance are judged on the campaign's own numbers (not "not tested")
    for row in (CONCLUSIONS[-1], INVARIANCE):
        judged = v.set_index("conclusion").loc[row, ["dgem", "verlet"]]
        assert set(judged) <= {"reproduced", "not reproduced", "inconclusive"}, judged
    for b in PROFILES["quick"].backends(BACKENDS):
        assert set(v[b]) <= VERDICTS
        assert v[b + "_evidence"].notna().all()
    html = index.read_text()
    assert "The paper's conclusions" in html and all(f"{n}.png" in html for n in FIGURES)
    missing = pd.read_csv(rep / "missing.csv")
    assert list(missing.columns) == ["run", "status", "reason"]
    assert set(missing.status) <= {"unavailable"}
    # the answer table: every backend that ran, at every answer point, from the joint fit of its law's ladder
    ans = pd.read_csv(rep / "answer.csv")
    points = PROFILES["quick"].answer_points
    ran = {o.spec.backend.name for o in outcomes if o.ok and o.spec.role == "campaign"}
    # steady tau by both estimators, tau_R / tau and the clustering index
    assert set(ans.quantity) == {"tau", "tau_volume", "ratio", "clustering"}
    assert ran <= set(ans.method) and len(ans) == 4 * len(points) * len(set(ans.method))
    # eq. 48 against the volume average at each answer point, every backend of the ladder
    volume = pd.read_csv(rep / "volume.csv")
    assert len(volume) == len(points) * len(set(ans.method)) and (volume.seeds == TEST_ANSWER_REPLICAS).all()
    assert np.isfinite(volume[["tau", "tau_volume", "moment_share", "variance_ratio"]].to_numpy()).all()
    assert "Eq. 48 and the volume average" in html
    # tau's drift at every level of the answer ladder (cell, backend, level)
    drift = pd.read_csv(rep / "drift.csv")
    ladder = runs[runs.role == "answer"]
    above = pd.read_csv(rep / "above_estimate.csv")  # the levels above an estimate some seed did not run stable
    levels_fitted = len(ladder.groupby(["model", "packing", "rate", "backend", "dt"])) - int((~above.fitted).sum())
    assert len(drift) == levels_fitted
    assert (drift.seeds == TEST_ANSWER_REPLICAS).all() and "The answer ladder, level by level" in html
    assert (ans.status == "fitted").all() and (ans.seeds == TEST_ANSWER_REPLICAS).all()
    assert np.isfinite(ans[["bias_rel", "bias_ci", "limit"]].to_numpy()).all() and (ans.bias_ci > 0).all()
    # both estimators of tau fitted on each half of the window too: is each error a steady one?
    halves = ans[ans.quantity.isin(["tau", "tau_volume"])]
    assert np.isfinite(halves[["first_rel", "second_rel", "change_rel", "change_ci"]].to_numpy()).all()
    assert "error in each half of the window" in html
    # each law's ladder: native Verlet anchors it at dt0/2; 4 dt0 only where every seed ran it stable
    tau = ans[ans.quantity == "tau"].set_index(["model", "packing", "method"])
    for (model, packing, method), r in tau.iterrows():
        levels = [float(k) for k in r.levels.split()]
        assert (levels[0] == 0.5) == (BACKENDS[method].solver == "verlet" if method in BACKENDS else True)
        assert max(levels) in (3.0, 4.0) and (max(levels) == 4.0 or method != "dgem"), (method, levels)
    assert "The answer: each backend's error at the paper's dt" in html
    # the levels above a stability estimate, judged run by run; fitted only where every seed ran stable
    waived = [o for o in outcomes if o.spec.allow_unstable_dt and o.status != "unavailable"]
    assert above.seeds.sum() == len(waived) > 0 and (above.level > above.estimate).all()
    for r in above.itertuples():
        assert (str(f"{r.level:g}") in tau.loc[(r.model, r.packing, r.backend)].levels.split()) == r.fitted
    # the answer's figure: every level fitted, for the stated estimator, tau_R / tau and K
    plotted = pd.read_csv(rep / "answer_fit.csv")
    assert "answer_fit.png" in html and (rep / "answer_fit.png").stat().st_size > 10_000
    assert set(plotted.quantity) == {"ratio", "clustering", answer_estimator(ans)[0]}
    assert len(plotted) == 3 * levels_fitted
    first = html[:html.index("<h2>Uncertainty")]
    stated = "tau" if answer_estimator(ans)[0] == "tau" else "volume-averaged tau"  # the narrower estimator
    assert all(f"<b>{b}</b>: {stated} at the paper's dt" in first for b in ran), stated
    # stationarity: every point tested, the drifting ones listed and left out of the fits
    summary = pd.read_csv(rep / "summary.csv")
    assert summary.stationary.dtype == bool and "Stationarity" in html
    drifting = summary[~summary.stationary]
    assert (drifting.drift_in.str.len() > 0).all()
    # the ledger closes in steady state for the native backends: D / W = 1 - (dK + dU) / W, near 1
    native = summary[summary.backend.isin(["dgem", "verlet"])]
    assert ((native.dissipation_over_work - 1).abs() < 0.3).all(), native.dissipation_over_work.describe()


def test_the_answer_is_on_the_first_screen_of_a_real_browser(quick):
    """The quick report in headless Chromium at 1280x800: one answer
    sentence per backend, every one on the first screen, every figure
    loaded, and no horizontal scroll."""
    import shutil

    webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed (make setup installs it)")
    chromium, driver = shutil.which("chromium"), shutil.which("chromedriver")
    if not (chromium and driver):
        pytest.skip("chromium and chromium-driver are not installed (make setup installs them where apt-get works)")
    root, index, outcomes = quick
    options = webdriver.ChromeOptions()
    options.binary_location = chromium
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"):
        options.add_argument(arg)
    browser = webdriver.Chrome(service=webdriver.ChromeService(executable_path=driver), options=options)
    try:
        # the viewport itself, not the window around it
        browser.execute_cdp_cmd("Emulation.setDeviceMetricsOverride",
                                {"width": 1280, "height": 800, "deviceScaleFactor": 1, "mobile": False})
        browser.get(index.as_uri())
        width, height, scroll, client = browser.execute_script(
            "return [innerWidth, innerHeight, document.documentElement.scrollWidth, "
            "document.documentElement.clientWidth]")
        images = browser.execute_script(
            "return Array.from(document.images).map(i => [i.getAttribute('src'), i.complete && i.naturalWidth > 0])")
        answers = browser.execute_script(
            "return Array.from(document.querySelectorAll('ul.answer li')).map(li => "
            "[li.querySelector('b').textContent, li.getBoundingClientRect().bottom])")
    finally:
        browser.quit()
    assert (width, height) == (1280, 800)
    assert scroll <= client, f"horizontal scroll: the page is {scroll} px wide in {client}"
    assert len(images) >= len(FIGURES) and all(ok for _, ok in images), [src for src, ok in images if not ok]
    ran = {o.spec.backend.name for o in outcomes if o.ok and o.spec.role == "campaign"}
    assert ran <= {name for name, _ in answers}, answers
    below = [(name, bottom) for name, bottom in answers if bottom > height]
    assert not below, f"answer sentences below the first screen: {below}"


def test_quick_headline_numbers_do_not_regress(quick):
    root, _, _ = quick
    new = {(d["model"], d["backend"], d["packing"], d["quantity"]): d
           for d in json.loads((root / "reports" / "headline.json").read_text())["values"]}
    stored = json.loads(STORED.read_text())["values"]
    assert len(stored) > 40
    from baselines.engine import available

    stored = [d for d in stored if d["backend"] not in ("lammps", "liggghts") or available(d["backend"])]
    moved = []
    for d in stored:
        k = (d["model"], d["backend"], d["packing"], d["quantity"])
        assert k in new, f"headline number {k} is no longer produced"
        tol = 3.0 * math.hypot(d["ci"], new[k]["ci"])
        if abs(new[k]["value"] - d["value"]) > tol:
            moved.append((k, d["value"], new[k]["value"], tol))
    assert not moved, moved


def test_rerun_uses_the_cache(quick):
    root, _, _ = quick
    again = execute(specs_for("quick", BACKENDS, replicas=TEST_REPLICAS, answer_replicas=TEST_ANSWER_REPLICAS),
                    root / "runs" / "cache", workers=2, progress=False)
    assert {o.status for o in again} == {"cached"}
