"""Statistics of sampled series: steady window and block-averaged means.

Sheared granular trajectories are chaotic, so long-run comparisons between
methods are statistical: a steady mean with a confidence interval from block
averaging (contiguous blocks long enough to be nearly independent).
"""
from __future__ import annotations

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
    v = np.asarray(values, dtype=float)
    return v[int(np.floor(start * len(v))):]


def block_mean(values: np.ndarray, blocks: int = BLOCKS, confidence: float = CONFIDENCE) -> Mean:
    """Mean of ``values`` with a CI from ``blocks`` contiguous block means."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    nb = min(blocks, len(v))
    if nb < 2:
        return Mean(float(v.mean()) if len(v) else float("nan"), float("nan"), nb)
    parts = np.array_split(v, nb)
    means = np.array([p.mean() for p in parts])
    sem = means.std(ddof=1) / np.sqrt(nb)
    half = float(stats.t.ppf(0.5 + confidence / 2, nb - 1) * sem)
    return Mean(float(v.mean()), half, nb)
