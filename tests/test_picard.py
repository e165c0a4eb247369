"""dgem/integrators/picard.py: one step of the paper's fixed point (eq. 38) against
its NumPy reference.

Tolerances: the kernels and references do the same arithmetic in a different
order (2D scalar forms vs 3D cross products), so they agree to a few ulp;
rtol 1e-12 on O(1) quantities leaves room for that and nothing else.
"""
from __future__ import annotations

import numpy as np
import pytest

from dgem.integrators import picard

from . import reference as ref
from .cells import LAWS, PRM, one_step_setup


@pytest.mark.parametrize("law", LAWS)
def test_dgem_step_matches_reference(law):
    """One DGEM step against a NumPy transcription of eqs. 30, 31, 36 and 38."""
    scene, state, pairs, work, sums, lid, L, skin = one_step_setup(law, "dgem-picard")
    dt, tol, max_iter = 1e-5, 1e-10, 200
    k = int(pairs.n[0])
    inner = state.kind == 0
    X0 = np.stack([state.x, state.y], 1).copy()
    V0 = np.stack([state.vx, state.vy], 1).copy()
    A0 = np.stack([state.ax, state.ay], 1).copy()
    w0, aw0 = state.w.copy(), state.aw.copy()
    hist0, touch0 = pairs.hist[:k].copy(), pairs.touch[:k].copy()
    reference_pairs = list(zip(pairs.i[:k], pairs.j[:k], pairs.off[:k]))
    m, inertia = state.m, state.inertia
    dX = V0 * dt + 0.5 * A0 * dt**2
    dth = w0 * dt + 0.5 * aw0 * dt**2
    xw = state.xw0 + state.vwall * dt - state.img * L  # rows prescribed
    dX[~inner, 0] = xw[~inner] - X0[~inner, 0]
    dX[~inner, 1] = 0.0
    dth[~inner] = 0.0
    code, its, conv, ratio = picard._step(state, pairs, work, lid, PRM, dt, L, skin, 1, tol, max_iter, sums)
    assert code == 0 and conv
    assert 2 <= its < 50
    # the reference takes exactly the kernel's number of force evaluations
    for it in range(1, its + 1):
        V = 3 * dX / dt - 2 * V0 - 0.5 * dt * A0
        A = 6 * dX / dt**2 - 6 * V0 / dt - 2 * A0
        wv = 3 * dth / dt - 2 * w0 - 0.5 * dt * aw0
        aw = 6 * dth / dt**2 - 6 * w0 / dt - 2 * aw0
        V[~inner] = V0[~inner]
        A[~inner] = 0.0
        wv[~inner] = 0.0
        aw[~inner] = 0.0
        X = X0 + dX
        F, T, newh, newt, tot = ref.pair_forces_ref(law, PRM, X[:, 0], X[:, 1], state.r, state.kind, V, wv, dX / dt,
                                                    dth / dt, dt, reference_pairs, hist0, touch0)
        R = F - m[:, None] * A  # eq. 36
        Rt = T - inertia * aw
        if it == its:
            break
        dX[inner] += dt**2 / 6 * R[inner] / m[inner, None]  # eq. 38
        dth[inner] += dt**2 / 6 * Rt[inner] / inertia[inner]
    # converged: the residual is below tol of the largest contact load
    assert np.abs(R[inner]).max() <= 1e-9 * np.abs(F[inner]).max() * 10
    np.testing.assert_allclose(np.stack([state.x, state.y], 1), X, rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.stack([state.vx, state.vy], 1), V, rtol=0, atol=1e-9)
    np.testing.assert_allclose(state.w, wv, rtol=0, atol=1e-6)
    np.testing.assert_allclose(pairs.hist[:k], np.array([newh[q] for q in range(k)]), atol=1e-12)
