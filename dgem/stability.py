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

Dashpots lower both limits: a mode of damping ratio ``z`` is stable under
velocity Verlet (the dashpot seeing the half-step velocity) only for
``w dt < 2 (sqrt(1 + z^2) - z)``, and the eq. 38 iteration contracts only
for ``(w dt)^2 / 6 + z w dt < 1``; the guard takes the most limiting mode.
"""
from __future__ import annotations

import math

import numpy as np

from .scene import Scene, particle_params


def modes(scene: Scene) -> list[tuple[float, float]]:
    """(w rad/s, damping ratio z) of the stiffest single-contact modes: the
    smallest interior disc against a row disc and against the next smallest
    disc, normal and tangential.  For stiffness k, dashpot c and inverse
    effective mass mu (1/m_eff; 1/m + r^2/I per disc tangentially),
    ``w = sqrt(k mu)`` and ``z = c mu / (2 w)``."""
    pp = particle_params(scene)
    wall = np.array(scene.particles.wall)
    inner = np.flatnonzero(wall == 0)
    m, r, inertia = pp["m"][inner], pp["r"][inner], pp["inertia"][inner]
    order = np.argsort(m)
    mat = scene.material
    comp_t = lambda q: 1.0 / m[q] + r[q] ** 2 / inertia[q]  # noqa: E731
    a = order[0]
    mu = []
    if (wall != 0).any():
        mu += [(mat.kn, mat.cn, 1.0 / m[a]), (mat.kt, mat.ct, comp_t(a))]
    if len(order) > 1:
        b = order[1]
        mu += [(mat.kn, mat.cn, 1.0 / m[a] + 1.0 / m[b]), (mat.kt, mat.ct, comp_t(a) + comp_t(b))]
    out = []
    for k, c, inv in mu:
        w = math.sqrt(k * inv)
        out.append((w, c * inv / (2.0 * w) if w > 0 else 0.0))
    return out


def omega_max(scene: Scene) -> float:
    """Largest single-contact angular frequency w (rad/s) the scene can form."""
    return max((w for w, _ in modes(scene)), default=0.0)


def explicit_limit(z: float) -> float:
    """Largest stable w dt of velocity Verlet (LAMMPS order: the dashpot sees the
    half-step velocity) for one spring-dashpot mode of damping ratio z:
    ``2 (sqrt(1 + z^2) - z)``, 2 undamped (docs/physics.md, stability);
    evaluated as ``2 / (hypot(1, z) + z)``, which neither overflows nor
    cancels for a heavily damped mode (kn = 5e-324 warned of an overflow)."""
    return 2.0 / (math.hypot(1.0, z) + z)


def fixed_point_limit(z: float) -> float:
    """Largest w dt at which the eq. 38 fixed point still contracts for one mode
    of damping ratio z, from ``(w dt)^2 / 6 + z w dt < 1``: ``sqrt(9 z^2 + 6) -
    3 z``, sqrt(6) undamped; evaluated as ``6 / (hypot(3 z, sqrt 6) + 3 z)``
    (no overflow, no cancellation)."""
    return 6.0 / (math.hypot(3.0 * z, math.sqrt(6.0)) + 3.0 * z)


def newmark_limit(beta: float, gamma: float = 0.5) -> float:
    """Largest stable w dt of the Newmark scheme (beta, gamma), gamma >= 1/2,
    for one spring mode: ``1 / sqrt(gamma / 2 - beta)``, infinite for
    ``beta >= gamma / 2``; with gamma = 1/2 the dashpot does not lower it
    (docs/physics.md, stability).  Linear acceleration (1/6): sqrt(12)."""
    room = 0.5 * gamma - beta
    return math.inf if room <= 0.0 else 1.0 / math.sqrt(room)


def stiffest(scene: Scene, damped) -> tuple[float, float, float]:
    """(dt limit s, w, z) of the mode that limits dt most under the bound ``damped(z)`` on w dt."""
    best = (math.inf, 0.0, 0.0)
    for w, z in modes(scene):
        if w > 0 and damped(z) / w < best[0]:
            best = (damped(z) / w, w, z)
    return best


def dt_limit(scene: Scene, factor: float, damped=None) -> float:
    """Stability estimate of the largest dt (s).

    ``factor``: the solver's undamped limit on ``omega_max dt`` (its
    descriptor's ``stability_factor``); ``damped``: its limit as a function of
    the damping ratio (``damped_limit``), which makes the estimate the
    smallest ``damped(z) / w`` over the stiffest modes.  Without ``damped``
    the dashpots are ignored (the undamped ``factor / omega_max``)."""
    if damped is not None:
        return stiffest(scene, damped)[0]
    w = omega_max(scene)
    return math.inf if w == 0 else factor / w
