"""dgem.stats: the block mean and its CI against a NumPy transcription, the
steady window's first row, and the stop rule of an adaptive run
(run.until_ci): it stops only on a narrow CI without drift, and a run it
stops keeps most of its nominal coverage."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats as scipy_stats

from dgem import config
from dgem.config import BLOCKS, CONFIDENCE
from dgem.stats import block_mean, precise_enough, steady, t_quantile, window_row


def _block_mean_ref(values, blocks, confidence):
    """NumPy transcription: the finite samples in ``blocks`` contiguous
    blocks (np.array_split's), their means' standard error, Student t."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    means = np.array([b.mean() for b in np.array_split(v, min(blocks, len(v)))])
    k = len(means)
    return v.mean(), scipy_stats.t.ppf(0.5 + confidence / 2, k - 1) * means.std(ddof=1) / math.sqrt(k)


@pytest.mark.parametrize("n", [2, 7, 10, 11, 199, 1000])
def test_block_mean_matches_numpy(n):
    rng = np.random.default_rng(n)
    x = 1.0 + rng.standard_normal(n)
    if n > 10:
        x[3] = np.nan  # a sample lost to a failed reduction is left out, not averaged
    got = block_mean(x)
    mean, ci = _block_mean_ref(x, BLOCKS, CONFIDENCE)
    assert got.blocks == min(BLOCKS, np.isfinite(x).sum())
    assert got.mean == pytest.approx(mean, rel=1e-13) and got.ci == pytest.approx(ci, rel=1e-12)
    assert t_quantile(0.975, 9) == scipy_stats.t.ppf(0.975, 9)


def test_block_mean_of_one_sample_has_no_ci():
    one = block_mean(np.array([2.5, np.nan]))
    assert one.mean == 2.5 and math.isnan(one.ci) and one.blocks == 1
    assert math.isnan(block_mean(np.array([])).mean)


def test_the_steady_window_starts_at_its_row():
    """A fraction stored as row / samples gives back its row (floor), and
    steady() keeps the samples from there on."""
    for samples in (1, 7, 10, 99, 1000, 12345):
        for row in range(0, samples + 1, max(1, samples // 13)):
            assert window_row(row / samples, samples) == row
    x = np.arange(10.0)
    assert list(steady(x, 0.5)) == [5.0, 6.0, 7.0, 8.0, 9.0] and len(steady(x, 0.0)) == 10
    assert window_row(0.55, 10) == 5  # floor: 5.5 -> 5


def test_the_stop_rule_stops_only_on_a_narrow_ci_without_drift():
    """dgem.stats.precise_enough (run.until_ci): white noise of relative sd
    0.2 over 200 samples has a block CI of about 3%: it stops at a 5% target,
    not at 1%; a step of 2% between the window's halves with noise 1e-4 has a
    CI under the target (the spread of the block means is the step) and
    must not stop, as a series of mean zero must not."""
    rng = np.random.default_rng(7)
    noise = 1.0 + 0.2 * rng.standard_normal(400)
    stop, rel = precise_enough(noise, 200, 0.05)
    assert stop and rel == pytest.approx(block_mean(noise[200:]).ci / block_mean(noise[200:]).mean)
    assert 0.01 < rel < 0.05 and not precise_enough(noise, 200, 0.01)[0]
    step = np.r_[np.ones(300), np.full(100, 1.02)] + 1e-4 * rng.standard_normal(400)
    stop, rel = precise_enough(step, 200, 0.02)
    assert rel < 0.02 and not stop
    centred = noise - noise[200:].mean()
    assert not precise_enough(centred, 200, 0.5)[0]


@pytest.mark.parametrize("phi, target, coverage", [(0.0, 0.05, 0.85), (0.8, 0.08, 0.75)])
def test_a_run_stopped_by_the_rule_keeps_most_of_its_coverage(phi, target, coverage):
    """Stopping at the first sample whose CI meets the target picks windows
    whose spread happens to look small, so the stopped run's own block CI
    covers the true mean less often than its nominal 95%: measured on 200
    series (AR(1), lag-one correlation phi, relative sd 0.2, the capped run
    400 samples) it was 0.89 (white noise, 5% target) and 0.79 (phi 0.8, 8%)
    and must stay above ``coverage``: lower, the rule would be misleading.  (That is why the campaign's published CIs come
    from the replicas, not from a run's blocks; the bound is the rule's
    honest cost, documented in docs/architecture.md.)"""
    rng = np.random.default_rng(11)
    covered = stopped = 0
    for _ in range(200):
        e = rng.standard_normal(400) * 0.2 * math.sqrt(1 - phi ** 2)
        x = np.empty(400)
        x[0] = 0.2 * rng.standard_normal()
        for i in range(1, 400):
            x[i] = phi * x[i - 1] + e[i]
        x += 1.0
        k = next((k for k in range(200 + config.UNTIL_CI_MIN_SAMPLES, 400) if precise_enough(x[:k], 200, target)[0]),
                 400)
        stopped += k < 400
        m = block_mean(x[200:k])
        covered += abs(m.mean - 1.0) <= m.ci
    assert stopped >= 100  # the rule does stop most runs here
    assert covered / 200 >= coverage
