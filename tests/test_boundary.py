"""dgem/boundary.py: the boundary kernels against NumPy.
"""
from __future__ import annotations

import numpy as np

from .cells import overlapping_cell


def test_boundary_kernels_match_numpy():
    from dgem.boundary import _move_rows, _wrap

    scene, state = overlapping_cell()
    L = scene.domain.length
    state.x[:] = np.linspace(-1.5 * L, 2.5 * L, len(state.x))
    want = np.mod(state.x, L)
    img = np.floor(state.x / L).astype(np.int64)
    _wrap(state, L)
    np.testing.assert_allclose(state.x, want, atol=1e-15)
    np.testing.assert_array_equal(state.img, img)
    t = 0.37
    _move_rows(state, t, L)
    rows = state.kind != 0
    np.testing.assert_allclose(state.x[rows], state.xw0[rows] + state.vwall[rows] * t - img[rows] * L, atol=1e-15)
    np.testing.assert_allclose(state.x[~rows], want[~rows], atol=1e-15)
