"""Statistics of sampled series: steady window and block-averaged means.

Sheared granular trajectories are chaotic, so long-run comparisons between
methods are statistical: a steady mean with a confidence interval from block
averaging (contiguous blocks long enough to be nearly independent).  The
stop rule of an adaptive run (``run.until_ci``, :func:`precise_enough`) is
the same block mean, so a run stops on the statistic the analysis reports.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

from dgem.config import BLOCKS, CONFIDENCE, STEADY_FROM  # noqa: F401  (the start-up transient is dropped)


@dataclass(frozen=True)
class Mean:
    """Block mean with its half-width ``ci`` at ``CONFIDENCE`` (Student t)."""

    mean: float
    ci: float
    blocks: int

    def __str__(self) -> str:
        return f"{self.mean:.5g} ± {self.ci:.2g}"


def steady(values: np.ndarray, start: float = STEADY_FROM) -> np.ndarray:
    """The samples after the fraction ``start`` of the series (the steady window)."""
    v = np.asarray(values, dtype=float)
    return v[window_row(start, len(v)):]


def window_row(fraction: float, samples: int) -> int:
    """The first row at or after ``fraction`` of a run of ``samples`` samples
    (floor; a fraction stored as row / samples gives back its row)."""
    return int(math.floor(fraction * samples + 1e-9))


def precise_enough(values: np.ndarray, start: int, target: float,
                   confidence: float = CONFIDENCE) -> tuple[bool, float]:
    """The stop rule of an adaptive run: has the steady mean of the series
    reached the relative CI ``target``?

    Parameters
    ----------
    values : shape (n,), the samples so far (tau, N/m).
    start : first row of the steady window (the capped run's, which keeps
        the transient it drops whatever the run's final length).
    target : relative 95% half-width asked for (``run.until_ci``).

    Returns ``(stop, relative half-width)``: stop when the block CI of
    ``values[start:]`` (:func:`block_mean`) is at most ``target`` of its mean
    and the two halves of the window show no resolved drift (their
    difference inside its CI, the analysis's stationarity test), so that a
    run still leaving its transient does not stop on it.
    """
    window = np.asarray(values, dtype=float)[start:]
    m = block_mean(window, confidence=confidence)
    rel = abs(m.ci / m.mean) if m.mean != 0 and math.isfinite(m.ci) else math.inf
    if not rel <= target:
        return False, rel
    half = len(window) // 2
    q1 = block_mean(window[:half], BLOCKS // 2, confidence)
    q2 = block_mean(window[half:], BLOCKS // 2, confidence)
    return bool(abs(q2.mean - q1.mean) <= math.hypot(q1.ci, q2.ci)), rel


def block_mean(values: np.ndarray, blocks: int = BLOCKS, confidence: float = CONFIDENCE) -> Mean:
    """Mean of ``values`` with a CI from ``blocks`` contiguous block means."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    nblocks = min(blocks, len(v))
    if nblocks < 2:
        return Mean(float(v.mean()) if len(v) else float("nan"), float("nan"), nblocks)
    sizes = np.full(nblocks, len(v) // nblocks)
    sizes[:len(v) % nblocks] += 1  # the blocks of np.array_split: the first ones one longer
    means = np.add.reduceat(v, np.r_[0, np.cumsum(sizes)[:-1]]) / sizes
    sem = means.std(ddof=1) / np.sqrt(nblocks)
    half = float(t_quantile(0.5 + confidence / 2, nblocks - 1) * sem)
    return Mean(float(v.mean()), half, nblocks)


@functools.lru_cache(maxsize=64)
def t_quantile(p: float, dof: int) -> float:
    """Student t quantile (cached: the stop rule asks for the same few at every
    sample, and the answer's fits for the same few tens of thousands of times)."""
    return float(stats.t.ppf(p, dof))
