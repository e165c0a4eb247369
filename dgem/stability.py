"""Time-step stability estimates (docs/physics.md, stability).

For a linear spring of angular frequency w the explicit central difference
(velocity Verlet) is stable for ``w dt < 2``; the DGEM fixed-point iteration
of eq. 38 (mass-only update) converges only while roughly ``w dt < sqrt(6)``.
``w`` is taken from the stiffest single contact the scene can form: the
smallest interior disc against a row disc (which does not move) or against
another smallest disc, in the normal (``kn / m_eff``) and the tangential
direction (``kt / m_t``, where the tangential compliance at the contact point
is ``1/m + r^2/I`` per disc, 3.5/m for spheres).  Several contacts on one
disc can raise the true limit frequency, so the stress test (``make stress``)
measures the real limit; this estimate is the guard in front of a run.
"""
from __future__ import annotations

import math

import numpy as np

from .scene import Scene, particle_params


def omega_max(scene: Scene) -> float:
    """Largest single-contact angular frequency w (rad/s) the scene can form."""
    pp = particle_params(scene)
    wall = np.array(scene.particles.wall)
    inner = np.flatnonzero(wall == 0)
    m, r, inertia = pp["m"][inner], pp["r"][inner], pp["inertia"][inner]
    order = np.argsort(m)
    kn, kt = scene.material.kn, scene.material.kt
    w2 = []
    a = order[0]
    comp_t = lambda q: 1.0 / m[q] + r[q] ** 2 / inertia[q]  # noqa: E731
    if (wall != 0).any():
        w2 += [kn / m[a], kt * comp_t(a)]
    if len(order) > 1:
        b = order[1]
        w2 += [kn * (1.0 / m[a] + 1.0 / m[b]), kt * (comp_t(a) + comp_t(b))]
    return math.sqrt(max(w2)) if w2 else 0.0


def dt_limit(scene: Scene, factor: float) -> float:
    """Stability estimate of the largest dt (s) for a solver whose linear
    stability limit is ``omega_max dt < factor`` (its descriptor's
    ``stability_factor``)."""
    w = omega_max(scene)
    return math.inf if w == 0 else factor / w
