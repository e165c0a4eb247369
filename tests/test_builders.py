"""dgem/builders.py: the packing relaxation against its NumPy reference sweeps.

Tolerances: the kernels and references do the same arithmetic in a different
order (2D scalar forms vs 3D cross products), so they agree to a few ulp;
rtol 1e-12 on O(1) quantities leaves room for that and nothing else.
"""
from __future__ import annotations

import numpy as np

from dgem import config
from dgem.builders import _relax

from . import reference as ref


def test_relax_matches_reference_sweeps():
    """The packing relaxation's Jacobi sweep against a NumPy transcription."""
    rng = np.random.default_rng(2)
    n, L = 40, 0.1
    x = rng.uniform(0, L, n)
    y = rng.uniform(-0.02, 0.02, n)
    r = rng.uniform(0.004, 0.006, n)
    kind = np.zeros(n, np.int64)
    xr, yr = x.copy(), y.copy()
    for _ in range(3):
        dd = np.zeros((n, 2))
        cnt = np.zeros(n)
        for i, j, off in ref.pairs_bruteforce(xr, yr, r, kind, L, 0.0):
            d = np.array([xr[i] - xr[j] - off, yr[i] - yr[j]])
            dist = np.linalg.norm(d)
            o = r[i] + r[j] - dist
            dd[i] += 0.5 * o * d / dist
            dd[j] -= 0.5 * o * d / dist
            cnt[i] += 1
            cnt[j] += 1
        f = np.where(cnt > 1, config.PACK_OVER_RELAX / np.maximum(cnt, 1), 1.0)
        xr += f * dd[:, 0]
        yr += f * dd[:, 1]
    cap = 4096
    pi, pj, po = np.zeros(cap, np.int64), np.zeros(cap, np.int64), np.zeros(cap)
    xk, yk = x.copy(), y.copy()
    _relax(xk, yk, r, kind, L, 0.5 * r.min(), 3, 0.0, config.PACK_OVER_RELAX, pi, pj, po)
    np.testing.assert_allclose(yk, yr, atol=1e-15)
    np.testing.assert_allclose(np.mod(xk, L), np.mod(xr, L), atol=1e-15)
