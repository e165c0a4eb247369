"""The comparison pipeline: the quick campaign and its report, regression of its
headline numbers, verdicts that follow the numbers, cache and faults.

The quick campaign (about 4 minutes on 2 cores) runs once per test session.
Regression tolerance: a headline number may move by up to three times the
combined 95% CI of the stored and the new value.  Unchanged code reproduces
the stored numbers exactly (every run is deterministic); a change that only
reorders floating-point sums sends the chaotic trajectories elsewhere, and
then the new numbers are independent draws, which this tolerance admits
(about 4 standard deviations for ~55 numbers: a false alarm well under 1%).
"""
from __future__ import annotations

import errno
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from comparisons.campaign import PROFILES, RunSpec
from comparisons.conclusions import AGREEMENT, CONCLUSIONS, INVARIANCE
from comparisons.executor import entry_ok, execute, run_one
from comparisons.figures import FIGURES
from comparisons.report import CompareError, analyse, compare, specs_for, write_report
from dgem.runfolder import RunFolder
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
    bad = [(o.spec.label(), o.reason) for o in outcomes if not (o.ok or o.status == "unavailable")]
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
    assert set(ans.quantity) == {"tau", "tau_volume", "ratio"}  # steady tau by both estimators, and tau_R / tau
    assert ran <= set(ans.method) and len(ans) == 3 * len(points) * len(set(ans.method))
    # eq. 48 against the volume average at each answer point, every backend of the ladder
    volume = pd.read_csv(rep / "volume.csv")
    assert len(volume) == len(points) * len(set(ans.method)) and (volume.seeds == TEST_ANSWER_REPLICAS).all()
    assert np.isfinite(volume[["tau", "tau_volume", "moment_share", "variance_ratio"]].to_numpy()).all()
    assert "Eq. 48 and the volume average" in html
    assert (ans.status == "fitted").all() and (ans.seeds == TEST_ANSWER_REPLICAS).all()
    assert np.isfinite(ans[["bias_rel", "bias_ci", "limit"]].to_numpy()).all() and (ans.bias_ci > 0).all()
    # each law's ladder: native Verlet anchors it at dt0/2; nothing above a backend's stability estimate
    tau = ans[ans.quantity == "tau"].set_index(["model", "packing", "method"])
    for (model, packing, method), r in tau.iterrows():
        levels = [float(k) for k in r.levels.split()]
        assert (levels[0] == 0.5) == (BACKENDS[method].solver == "verlet" if method in BACKENDS else True)
        assert max(levels) == (4.0 if method == "dgem" else 3.0), (method, levels)
    assert "The answer: each backend's error at the paper's dt" in html
    first = html[:html.index("<h2>Uncertainty")]
    assert all(f"<b>{b}</b>: tau at the paper's dt" in first for b in ran)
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


def _tiny():
    return [RunSpec("paper-A", p, r, BACKENDS[b], 4.0)
            for p in (0.4, 0.55) for r in (5.0, 10.0, 20.0) for b in ("dgem", "lammps")]


def _differs(evidence: str, quantity: str) -> bool:
    """The agreement verdict's evidence resolves a difference in ``quantity``."""
    return any(f" {quantity}: " in part and "difference from dgem" in part and "(not reproduced)" in part
               for part in evidence.split("; "))


def test_verdicts_follow_the_numbers(tmp_path):
    """Change the numbers and the verdicts follow: LAMMPS's stresses tripled in
    its run folders turn its Bagnold coefficient a from 'no difference from
    DGEM resolved' into a resolved difference, and the verdict into 'not
    reproduced'.  (One seed at strain 4 compares 12 quantities at 95%: a
    difference in tau_R / tau may be resolved by chance before the change,
    so the test follows a, the quantity the tripled stress moves.)"""
    outcomes = execute(_tiny(), tmp_path / "cache", workers=2, progress=False)
    an = analyse(outcomes, BACKENDS)
    before = an.verdicts.set_index("conclusion")
    assert not _differs(before.loc[AGREEMENT, "lammps_evidence"], "a")
    # the reference DGEM (Newton) caps no step, and the report says so
    dgem_runs = an.runs[an.runs.backend == "dgem"]
    assert len(dgem_runs) == 6 and dgem_runs.unconverged.sum() == 0
    from comparisons.report import _solver_health
    health = _solver_health(an.runs)
    assert "dgem: 0 unconverged steps" in health and "lammps" not in health
    for o in outcomes:
        if o.spec.backend.name == "lammps":
            run = RunFolder(o.path)
            series = run.series()
            series["tau"] *= 3.0
            run.write_series(series)
    after = analyse(outcomes, BACKENDS).verdicts.set_index("conclusion")
    assert after.loc[AGREEMENT, "lammps"] == "not reproduced"
    assert _differs(after.loc[AGREEMENT, "lammps_evidence"], "a")
    assert after.loc[AGREEMENT, "dgem"] == "reference"


def test_corrupt_entries_are_redone_and_campaigns_resume(tmp_path):
    specs = _tiny()[:2]
    first = execute(specs, tmp_path, workers=1, progress=False)
    assert [o.status for o in first] == ["completed", "completed"]
    # a verified entry is accepted from its fingerprint, without reading its files again ...
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(RunFolder, "check", lambda self, key: pytest.fail("read in full"))
        assert entry_ok(first[0].path, first[0].key, first[0].spec.backend.code)
    # ... and checked in full again after any write (one byte flipped in place, same size)
    state = first[0].path / "final_state.csv"
    data = bytearray(state.read_bytes())
    for expect in (False, True):  # flipped: refused; flipped back, the manifest's bytes: verified in full
        data[len(data) // 2] ^= 1
        time.sleep(0.01)  # past the file system clock's tick
        with open(state, "r+b") as fh:
            fh.write(data)
        assert entry_ok(first[0].path, first[0].key, first[0].spec.backend.code) is expect
    # simulate a crash in the middle of writing one entry
    bad = first[0].path / "series.csv"
    bad.write_text(bad.read_text()[:200])
    assert not entry_ok(first[0].path, first[0].key, first[0].spec.backend.code)
    again = execute(specs, tmp_path, workers=1, progress=False)
    assert [o.status for o in again] == ["completed", "cached"]
    assert entry_ok(again[0].path, again[0].key, again[0].spec.backend.code)
    assert again[0].reason.startswith("redone: series.csv is 200 bytes") and not again[1].reason


def test_a_report_is_written_again_only_when_its_inputs_or_files_change(tmp_path, monkeypatch):
    """write_report skips the analysis and figures when report.json says the
    folder holds the report of the same inputs with every file intact:
    the same runs, cached or computed; it writes again after a file of the
    report or of a run changed, for another profile rule, and after an
    interrupted write (no report.json)."""
    import comparisons.report as report

    specs = _tiny()[:2]
    outcomes = execute(specs, tmp_path / "cache", workers=0, progress=False)
    rep = tmp_path / "reports"
    kw = {"profile": "quick", "elapsed_s": 1.0, "registry": BACKENDS}
    index = write_report(outcomes, rep, **kw)
    page = index.read_bytes()
    calls = []
    real = report.analyse
    monkeypatch.setattr(report, "analyse", lambda *a, **k: calls.append(1) or real(*a, **k))
    cached = execute(specs, tmp_path / "cache", workers=0, progress=False)
    assert {o.status for o in cached} == {"cached"}
    for again in (outcomes, cached):
        assert write_report(again, rep, **kw) == index and index.read_bytes() == page and not calls
    (rep / "summary.csv").write_text("damaged\n")
    write_report(cached, rep, **kw)
    assert len(calls) == 1 and (rep / "summary.csv").read_text() != "damaged\n"
    run = RunFolder(outcomes[0].path)
    run.write_series(run.series())  # the same numbers, but a file written since the report
    write_report(cached, rep, **kw)
    assert len(calls) == 2
    write_report(cached, rep, **kw, require_stationary=False)
    assert len(calls) == 3
    (rep / report.REPORT_STAMP).unlink()
    write_report(cached, rep, **kw, require_stationary=False)
    assert len(calls) == 4 and (rep / report.REPORT_STAMP).exists()
    # a figure that fails leaves no older drawing of its name behind
    name = next(n for n in FIGURES if (rep / f"{n}.png").exists())

    def broken(*args):
        raise RuntimeError("no data")

    monkeypatch.setitem(report.FIGURES, name, broken)
    write_report(cached, rep, **kw)
    assert not (rep / f"{name}.png").exists() and not (rep / f"{name}.csv").exists()
    assert "figure not drawn: RuntimeError: no data" in (rep / f"{name}.txt").read_text()


def test_faults_are_reported_and_the_rest_goes_on(tmp_path, monkeypatch):
    spec = _tiny()[0]

    def full_disk(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(RunFolder, "write_series", full_disk)
    o = run_one(spec, str(tmp_path / "cache"))
    assert o.status == "failed" and o.reason.startswith("disk full")
    monkeypatch.undo()
    ok = run_one(_tiny()[2], str(tmp_path / "cache"))
    assert ok.status == "completed"
    index = write_report([o, ok], tmp_path / "reports", profile="test", elapsed_s=1.0, registry=BACKENDS)
    missing = pd.read_csv(tmp_path / "reports" / "missing.csv")
    assert list(missing.run) == [spec.label()] and missing.reason[0].startswith("disk full")
    assert "disk full" in index.read_text()


def test_unstable_run_is_a_failure_not_a_crash(tmp_path):
    spec = RunSpec("paper-A", 0.55, 10.0, BACKENDS["verlet"], 1.0, dt=2e-4)  # above the stability estimate
    o = run_one(spec, str(tmp_path))
    assert o.status == "failed" and "stability estimate" in o.reason
    # inside a campaign it is listed and the other runs go on
    outs = execute([spec, _tiny()[1]], tmp_path, workers=1, progress=False)
    assert [o.status for o in outs] == ["failed", "completed"]


def test_backends_with_one_run_key_run_once(tmp_path):
    """dgem-1e-8 is dgem (1e-8 is the default tolerance): one cache entry, run once."""
    specs = [RunSpec("paper-A", 0.5, 10.0, BACKENDS[b], 0.5) for b in ("dgem", "dgem-1e-8")]
    assert specs[0].key() == specs[1].key()
    outs = execute(specs, tmp_path, workers=0, progress=False)
    assert [o.status for o in outs] == ["completed", "completed"] and outs[0].path == outs[1].path
    assert [o.spec.backend.name for o in outs] == ["dgem", "dgem-1e-8"]
    with pytest.raises(CompareError, match="backends: dgem named more than once"):
        specs_for("quick", BACKENDS, ["dgem", "dgem"])
    with pytest.raises(ValueError, match=r"workers = -1: must be an integer in \[0, 1024\]"):
        execute(specs, tmp_path, workers=-1)


def test_existing_scheduler(tmp_path):
    from dask.distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        outs = execute(_tiny()[:1], tmp_path, scheduler=cluster.scheduler_address, progress=False)
    assert outs[0].status == "completed"


def _defines(spec: RunSpec) -> tuple:
    """What makes a spec's run: its run key is a function of these alone."""
    return (spec.model, spec.packing, spec.rate, spec.backend, spec.strain, spec.seed, spec.dt, spec.friction_deg,
            spec.until_ci)


def test_full_profile_is_the_paper_grid():
    """The full profile covers Table 1 and every one of its cells builds."""
    specs = specs_for("full", BACKENDS)
    a = {(s.packing, s.rate) for s in specs if s.model == "paper-A"}
    b = {(s.packing, s.rate) for s in specs if s.model == "paper-B"}
    assert len({p for p, _ in a}) == 9 and {0.1, 0.5, 1.0, 5.0, 10.0} <= {r for _, r in a}
    assert len({p for p, _ in b}) == 9 and len({r for _, r in b}) == 26
    cells = {(s.model, s.packing) for s in specs}
    for model, packing in sorted(cells):
        RunSpec(model, packing, 10.0, BACKENDS["dgem"], 1.0).scene()
    # the answer profile is the full profile's answer table: the same runs, hence the same numbers
    # (compared by what defines a run, of which the run key is a function: keying ~2000 specs builds every scene)
    full = {_defines(s) for s in specs if s.role == "answer" or (s.model, s.packing, s.rate) in
            PROFILES["full"].answer_points}
    answer = specs_for("answer", BACKENDS)
    assert answer and {_defines(s) for s in answer} == full


def test_fixed_time_profile_runs_the_same_time_at_every_rate():
    """The fixed-time variant: strain = rate x 2 s, no reference ladder, every
    point counted (analysed as the paper might have)."""
    profile = PROFILES["fixed-time"]
    specs = specs_for("fixed-time", BACKENDS, ["dgem"], replicas=1)
    assert specs and all(s.strain == pytest.approx(2.0 * s.rate) for s in specs)
    assert {s.role for s in specs} == {"campaign"} and not profile.require_stationary
    assert {s.model for s in specs} == {"paper-B"} and {s.packing for s in specs} == {0.4, 0.55}
    assert PROFILES["quick"].require_stationary


def test_an_adaptive_campaign_stops_only_native_runs():
    """--until-ci: the native backends' campaign runs carry the target (their
    scene's run.until_ci, so their keys differ from the whole runs'); the
    engines' runs and the reference ladder run their whole strain, with the
    keys of a campaign without it (their cached runs are reused)."""
    plain = specs_for("quick", BACKENDS, replicas=1)
    adaptive = specs_for("quick", BACKENDS, replicas=1, until_ci=0.05)
    assert len(plain) == len(adaptive)
    stops = [b.backend.native and b.role == "campaign" for b in adaptive]
    assert [b.until_ci for b in adaptive] == [0.05 if x else 0.0 for x in stops] and 0 < sum(stops) < len(stops)
    keyed = set()
    for a, b, x in zip(plain, adaptive, stops):
        if (b.backend.name, b.role) in keyed:
            continue  # one spec per backend and role: building every scene twice would take minutes
        keyed.add((b.backend.name, b.role))
        assert b.scene().run.until_ci == b.until_ci and (a.key() != b.key()) == x
    assert len(keyed) > 2


def test_the_report_states_the_strain_an_adaptive_campaign_saved():
    from comparisons.report import run_length

    runs = pd.DataFrame({"until_ci": [0.05, 0.05, 0.05, 0.0], "role": ["campaign"] * 3 + ["campaign"],
                         "strain": [10.0, 10.0, 20.0, 10.0], "steps": [70, 100, 150, 100],
                         "steps_cap": [100, 100, 200, 100]})
    assert run_length(runs) == ("Adaptive length: until-ci 0.05: 2 of 3 native runs stopped early; they simulated "
                                "a strain of 32 of 40 (20.0% saved).")
    assert run_length(runs.assign(until_ci=0.0)) == ""


def test_bad_profile_and_backend():
    with pytest.raises(CompareError, match=r"profile = 'huge': unknown profile \(allowed: quick, full, fixed-time, answer\)"):
        specs_for("huge", BACKENDS)
    with pytest.raises(CompareError, match=r"backend = 'pfc3d': unknown"):
        specs_for("quick", BACKENDS, ["dgem", "pfc3d"])
    p = subprocess.run([sys.executable, "-m", "harness", "compare", "--profile", "huge"], capture_output=True,
                       text=True)
    assert p.returncode == 2 and "unknown profile" in p.stderr and "Traceback" not in p.stderr
