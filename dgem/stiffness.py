"""The contact network's stiffness and its highest mode (docs/physics.md,
stability; issue 12).

The single-contact estimate of :mod:`dgem.stability` bounds dt by the
stiffest contact a disc can form alone.  In a packing, discs share contacts
and rotations couple them, so the highest mode of the network, ``w_max =
sqrt(lambda_max(M^-1 K))``, is what bounds every fixed-step method.  Here
``K`` is the stiffness of the contact network linearised at a
configuration, with the rows held fixed, in the coordinates ``(x, y,
theta)`` of each interior disc (mass matrix ``diag(m, m, I)``): for each
touching pair a normal spring ``kn`` along the normal ``n`` with the
geometric term ``-f_n / d (1 - n n^T)`` of a compressed contact, and a
tangential stick spring ``kt`` on the contact points' relative tangential
displacement ``t . (u_i - u_j) - (r_i theta_i + r_j theta_j)`` (``t = z x n``,
levers ``r``: the laws' lever ``r - delta/2`` differs by delta / 2r).  This
is also the stiffness part of the Jacobian of DGEM's step equations
(``6/dt^2 M + 3/dt C + K``) for frictionless or sticking contacts.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import config
from .neighbours import pairs_within
from .scene import Scene, particle_params



@njit(cache=True)
def _stiffness_matvec(x, y, r, kind, pi, pj, poff, kn, kt, ux, uy, uth, ox, oy, oth):
    """``o = K u`` for the network linearised at (x, y).

    x, y, r (N,) positions and radii (m); kind (N,) 0 interior, else a
    row (its displacement is taken as zero); pi, pj, poff (C,) the touching
    pairs and the x-shift of j's periodic image (m); kn, kt (N/m); u
    (ux, uy in m, uth in rad) and o (N, N, N m) are (N,) arrays, o
    overwritten.  Rows' entries of o are left zero.
    """
    n = x.shape[0]
    for q in range(n):
        ox[q] = 0.0
        oy[q] = 0.0
        oth[q] = 0.0
    for k in range(pi.shape[0]):
        i = pi[k]
        j = pj[k]
        dx = x[i] - (x[j] + poff[k])
        dy = y[i] - y[j]
        dist = math.sqrt(dx * dx + dy * dy)
        delta = r[i] + r[j] - dist
        if delta <= 0.0:
            continue
        nx = dx / dist
        ny = dy / dist
        tx = -ny
        ty = nx
        ai = 1.0 if kind[i] == 0 else 0.0
        aj = 1.0 if kind[j] == 0 else 0.0
        dux = ai * ux[i] - aj * ux[j]
        duy = ai * uy[i] - aj * uy[j]
        un = nx * dux + ny * duy
        geo = kn * delta / dist  # compressed contact: softens the transverse direction
        fx = kn * un * nx - geo * (dux - un * nx)
        fy = kn * un * ny - geo * (duy - un * ny)
        s = tx * dux + ty * duy - (r[i] * ai * uth[i] + r[j] * aj * uth[j])
        fx += kt * s * tx
        fy += kt * s * ty
        if ai != 0.0:
            ox[i] += fx
            oy[i] += fy
            oth[i] -= kt * s * r[i]
        if aj != 0.0:
            ox[j] -= fx
            oy[j] -= fy
            oth[j] -= kt * s * r[j]


def network_omega_max(scene: Scene, x=None, y=None, tol: float = config.NETWORK_MODE_TOL) -> float:
    """The network's highest angular frequency w_max (rad/s) at the scene's
    positions, or at ``x``, ``y`` (N,) m: the square root of the largest
    eigenvalue of ``M^-1 K`` over the interior discs' (x, y, theta), by
    Lanczos iteration on ``M^-1/2 K M^-1/2`` (matrix-free, one pass over
    the pairs per product; ``tol`` its relative tolerance).  0 without
    contacts."""
    from scipy.sparse.linalg import LinearOperator, eigsh

    p = scene.particles.arrays()
    pp = particle_params(scene)
    x = np.ascontiguousarray(p["x"] if x is None else x, dtype=np.float64)
    y = np.ascontiguousarray(p["y"] if y is None else y, dtype=np.float64)
    r = np.ascontiguousarray(pp["r"], dtype=np.float64)
    kind = np.ascontiguousarray(p["wall"], dtype=np.int64)
    L = scene.domain.length
    pi, pj, poff = pairs_within(x, y, r, kind, L, 0.0)
    if L > 0:  # the pairs' image offsets refer to wrapped positions
        x = np.mod(x, L)
        x[x >= L] -= L
    inner = np.flatnonzero(kind == 0)
    if len(pi) == 0 or len(inner) == 0:
        return 0.0
    n = len(x)
    scale = np.concatenate([1.0 / np.sqrt(pp["m"][inner])] * 2 + [1.0 / np.sqrt(pp["inertia"][inner])])
    mat = scene.material
    u = [np.zeros(n) for _ in range(3)]
    o = [np.zeros(n) for _ in range(3)]
    m = len(inner)

    def product(v):
        w = scale * np.ravel(v)
        for c in range(3):
            u[c][inner] = w[c * m:(c + 1) * m]
        _stiffness_matvec(x, y, r, kind, pi, pj, poff, float(mat.kn), float(mat.kt), u[0], u[1], u[2],
                          o[0], o[1], o[2])
        return scale * np.concatenate([o[c][inner] for c in range(3)])

    if 3 * m <= config.NETWORK_MODE_DENSE_BELOW:  # small: the dense matrix, column by column
        dense = np.column_stack([product(e) for e in np.eye(3 * m)])
        lam = float(np.linalg.eigvalsh(0.5 * (dense + dense.T)).max())
    else:
        op = LinearOperator((3 * m, 3 * m), matvec=product, dtype=np.float64)
        lam = float(eigsh(op, k=1, which="LA", tol=tol, return_eigenvectors=False, v0=np.ones(3 * m))[0])
    return math.sqrt(max(lam, 0.0))
