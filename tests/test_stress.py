"""The quick stress test: structure and physical bounds of its tables."""
from __future__ import annotations

import math

import pandas as pd
import pytest

from comparisons.stress import run_stress
from harness.registry import BACKENDS


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    out = tmp_path_factory.mktemp("stress")
    run_stress(out, "quick", BACKENDS)
    return out


def test_tables_exist(results):
    for name in ("stability.csv", "grazing.csv", "drift.csv", "table.csv", "table.md"):
        assert (results / name).exists()
    table = pd.read_csv(results / "table.csv")
    assert {"test", "method", "numbers", "pass"} <= set(table.columns)
    assert "| test | method | pass | numbers |" in (results / "table.md").read_text()


def test_two_disc_limits_match_theory(results):
    """A single linear contact is the case the theory is exact for: the
    measured limit must bracket it within the bisection's resolution.  An
    unconditionally stable scheme (beta 1/4) has no such limit for the
    spring, but the contact itself lasts only pi / w: beyond about a step per
    contact no fixed step resolves it, and the energy guard ends the run."""
    stability = pd.read_csv(results / "stability.csv")
    two = stability[stability.scene == "two-disc 1:1"].set_index("method")
    for m in two.index:
        crit = two.loc[m, "w_dt_crit"]
        assert math.isfinite(crit)
        theory = BACKENDS[m].stability_factor
        if math.isinf(theory):
            assert 0.8 * math.pi <= crit <= 2.0 * math.pi, (m, crit)
        else:
            assert 0.8 * theory <= crit <= 1.4 * theory, (m, crit)
    assert stability.stable_at_paper_dt.all()


def test_grazing_impacts_never_gain_kinetic_energy(results):
    g = pd.read_csv(results / "grazing.csv")
    assert g["pass"].all() and (g.ke_final_over_initial < 1).all()


def test_results_page_section(results, tmp_path):
    """`dgem stress --page` writes its section of the results page from table.csv."""
    from comparisons.results import update_page

    page = update_page(tmp_path / "results.md", "stress", results).read_text()
    table = pd.read_csv(results / "table.csv")
    assert "Profile `quick`" in page and "## make bench\n\nNot run yet." in page
    for r in table.itertuples():
        assert f"| {r.test} | {r.method} | {'pass' if r._4 else 'FAIL'} |" in page
