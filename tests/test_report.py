"""comparisons.report: verdicts that follow the numbers, a report written
again only when its inputs change, what it says of an adaptive campaign, and
bad profile and backend names refused."""
from __future__ import annotations

import subprocess
import sys

import pandas as pd
import pytest

from comparisons.conclusions import AGREEMENT
from comparisons.executor import execute
from comparisons.figures import FIGURES
from comparisons.report import CompareError, analyse, specs_for, write_report
from dgem.runfolder import RunFolder
from harness.registry import BACKENDS


def _differs(evidence: str, quantity: str) -> bool:
    """The agreement verdict's evidence resolves a difference in ``quantity``."""
    return any(f" {quantity}: " in part and "difference from dgem" in part and "(not reproduced)" in part
               for part in evidence.split("; "))


def test_verdicts_follow_the_numbers(tmp_path, tiny_specs):
    """Change the numbers and the verdicts follow: LAMMPS's stresses tripled in
    its run folders turn its Bagnold coefficient a from 'no difference from
    DGEM resolved' into a resolved difference, and the verdict into 'not
    reproduced'.  (One seed at strain 4 compares 12 quantities at 95%: a
    difference in tau_R / tau may be resolved by chance before the change,
    so the test follows a, the quantity the tripled stress moves.)"""
    outcomes = execute(tiny_specs, tmp_path / "cache", workers=2, progress=False)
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


def test_a_report_is_written_again_only_when_its_inputs_or_files_change(tmp_path, monkeypatch, tiny_specs):
    """write_report skips the analysis and figures when report.json says the
    folder holds the report of the same inputs with every file intact:
    the same runs, cached or computed; it writes again after a file of the
    report or of a run changed, for another profile rule, and after an
    interrupted write (no report.json)."""
    import comparisons.report as report

    specs = tiny_specs[:2]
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
    with pytest.raises(CompareError, match=r"^backends = 'pfc3d': unknown backend \(allowed: dgem, verlet,"):
        specs_for("quick", BACKENDS, ["dgem", "pfc3d"])
    # the command line names the flag typed
    p = subprocess.run([sys.executable, "-m", "harness", "compare", "--backends", "dgem,pfc3d"], capture_output=True,
                       text=True)
    assert p.returncode == 2 and p.stderr.startswith("error: --backends = 'pfc3d': unknown backend (allowed: ")
    assert len(p.stderr.splitlines()) == 1
    p = subprocess.run([sys.executable, "-m", "harness", "compare", "--profile", "huge"], capture_output=True,
                       text=True)
    assert p.returncode == 2 and "unknown profile" in p.stderr and "Traceback" not in p.stderr


def test_a_level_above_the_estimate_is_fitted_only_where_every_seed_ran_it_stable(tmp_path):
    """The answer ladder's levels above a stability estimate (A 0.55, strain
    1, Verlet and LAMMPS at 4 dt0, three seeds): judged run by run from
    the run folders by trials.judge; all stable, the level is fitted.  One
    seed's folder with its kinetic energy raised past the energy put in
    makes that level unstable, with the seed and the reason: it leaves the
    fit (the other backend's level stays), and neither it nor a failed run
    above an estimate is listed as missing."""
    import dataclasses

    from comparisons.campaign import PROFILES
    from comparisons.executor import Outcome
    from comparisons.report import _above_text, above_estimate

    profile = dataclasses.replace(PROFILES["quick"], strain={"paper-A": 1.0}, points=(),
                                  answer_points=(("paper-A", 0.55, 10.0),))
    specs = profile.answer_specs(BACKENDS, ("verlet", "lammps"), replicas=3)
    outcomes = execute(specs, tmp_path / "cache", workers=2, progress=False)
    assert all(o.ok for o in outcomes)
    above = above_estimate(outcomes)
    assert set(above.backend) == {"verlet", "lammps", "reference-lammps"} and (above.level == 4.0).all()
    assert (above.seeds == 3).all() and above.fitted.all() and above.estimate.between(3.0, 4.0).all()
    an = analyse(outcomes, BACKENDS)
    assert "4" in an.answer.set_index("method").loc["verlet"].levels.iloc[0].split()
    hot = next(o for o in outcomes if o.spec.backend.name == "verlet" and o.spec.allow_unstable_dt and o.spec.seed == 2)
    folder = RunFolder(hot.path)
    series = folder.series()
    series["ke_trans"] = 1e6 * (series.ke_trans + 1.0)
    folder.write_series(series)
    above = above_estimate(outcomes).set_index("backend")
    assert not above.loc["verlet"].fitted and above.loc["verlet"].stable == 2
    assert above.loc["verlet"].reason == "seed 2: kinetic energy grew beyond the energy put in"
    assert above.loc["lammps"].fitted and "2 of 3 such levels are fitted" in _above_text(above.reset_index())
    an = analyse(outcomes, BACKENDS)
    levels = an.answer.set_index("method").levels
    assert levels.loc["verlet"].iloc[0] == "0.5 1 2 3" and levels.loc["lammps"].iloc[0] == "1 2 3 4"
    assert len(an.runs[an.runs.backend == "verlet"]) == 15  # runs.csv keeps every run
    failed = [Outcome(o.spec, o.key, o.path, "failed", "unstable: overlap 0.9 r at step 12\nmore")
              if o is hot else o for o in outcomes]
    assert above_estimate(failed).set_index("backend").loc["verlet"].reason == \
        "seed 2: unstable: overlap 0.9 r at step 12"
    rep = tmp_path / "reports"
    write_report(failed, rep, profile="quick", elapsed_s=1.0, registry=BACKENDS)
    assert pd.read_csv(rep / "missing.csv").empty and len(pd.read_csv(rep / "above_estimate.csv")) == 3
