"""dgem/integrators/verlet.py: one velocity-Verlet step against its NumPy
reference.

Tolerances: the kernels and references do the same arithmetic in a different
order (2D scalar forms vs 3D cross products), so they agree to a few ulp;
rtol 1e-12 on O(1) quantities leaves room for that and nothing else.
"""
from __future__ import annotations

import numpy as np
import pytest

from dgem import neighbours
from dgem.integrators import verlet

from . import reference as ref
from .cells import LAWS, PRM, one_step_setup


@pytest.mark.parametrize("law", LAWS)
def test_verlet_step_matches_reference(law):
    scene, state, pairs, work, sums, lid, L, skin = one_step_setup(law, "verlet")
    dt = 1e-5
    k = int(pairs.n[0])
    x, y, vx, vy, w = (a.copy() for a in (state.x, state.y, state.vx, state.vy, state.w))
    F0 = np.stack([state.fx, state.fy], 1).copy()
    T0 = state.tq.copy()
    hist0, touch0 = pairs.hist[:k].copy(), pairs.touch[:k].copy()
    reference_pairs = list(zip(pairs.i[:k], pairs.j[:k], pairs.off[:k]))
    inner = state.kind == 0
    m, inertia = state.m, state.inertia
    # reference: half kick, drift, rows moved, forces at half-step velocities, half kick
    v = np.stack([vx, vy], 1)
    v[inner] += 0.5 * dt * F0[inner] / m[inner, None]
    w = w.copy()
    w[inner] += 0.5 * dt * T0[inner] / inertia[inner]
    xx = x.copy()
    yy = y.copy()
    xx[inner] += dt * v[inner, 0]
    yy[inner] += dt * v[inner, 1]
    xx[~inner] = state.xw0[~inner] + state.vwall[~inner] * dt - state.img[~inner] * L
    F, T, newh, newt, tot = ref.pair_forces_ref(law, PRM, xx, yy, state.r, state.kind, v, w, v, w, dt, reference_pairs,
                                                hist0, touch0)
    v[inner] += 0.5 * dt * F[inner] / m[inner, None]
    w[inner] += 0.5 * dt * T[inner] / inertia[inner]
    assert not neighbours._needs_rebuild(xx, yy, pairs.xref, pairs.yref, skin)
    assert verlet._step(state, pairs, work, lid, PRM, dt, L, skin, 1, sums) == 0
    np.testing.assert_allclose(state.x, xx, rtol=0, atol=1e-15)
    np.testing.assert_allclose(state.y, yy, rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.stack([state.vx, state.vy], 1), v, rtol=0, atol=1e-12)
    np.testing.assert_allclose(state.w, w, rtol=0, atol=1e-9)
    np.testing.assert_allclose(pairs.hist[:k], np.array([newh[q] for q in range(k)]), atol=1e-16)
