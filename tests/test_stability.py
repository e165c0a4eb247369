"""dgem.stability: each scheme's bound on w dt for one spring-dashpot mode
against the spectral radius of the scheme's own amplification matrix, built
from its update rules (no formula shared with the module).

A scheme is stable for a mode while the eigenvalues of the map from one
step's (x, v, a) to the next stay inside the unit circle; the bound is
where the largest one crosses it, so just below the bound the radius is at
most 1 and just above it exceeds 1.  The paper's fixed point (dgem-picard)
is bounded instead by its iteration: one sweep must contract."""
from __future__ import annotations

import numpy as np
import pytest

from dgem.stability import explicit_limit, fixed_point_limit, newmark_limit

#: how far each side of the bound the radius is probed (relative)
SIDE = 1e-3


def _fixed_point_gain(z, h):
    """|d dX_new / d dX| of one sweep of the paper's fixed point (eq. 38)
    on a spring-dashpot mode, w = 1, m = 1: the residual of eq. 36 with the
    end velocity and acceleration of eqs. 30-31 and the dashpot on the end
    velocity, then the mass-only update dX += dt^2 / 6 M^-1 F.  The sweep is
    affine in dX, so two trial increments give its slope exactly."""
    x0, v0, a0 = 0.3, -0.7, 0.2  # any start: the slope does not depend on it

    def sweep(dx):
        v = 3.0 * dx / h - 2.0 * v0 - 0.5 * h * a0
        a = 6.0 * dx / h**2 - 6.0 * v0 / h - 2.0 * a0
        force = -a - (x0 + dx) - 2.0 * z * v
        return dx + h * h / 6.0 * force
    return abs(sweep(1.0) - sweep(0.0))


def _radius(step, h):
    """Spectral radius of the linear map ``step(h, x, v, a)`` on (x, v, a)."""
    columns = [step(h, *unit) for unit in np.eye(3)]
    return float(np.abs(np.linalg.eigvals(np.array(columns).T)).max())


def _verlet(z):
    """Velocity Verlet, w = 1, in LAMMPS' order: the dashpot sees the
    half-step velocity."""
    def step(h, x, v, a):
        half = v + 0.5 * h * a
        x1 = x + h * half
        a1 = -x1 - 2.0 * z * half
        return x1, half + 0.5 * h * a1, a1
    return step


def _newmark(beta, gamma):
    """Newmark (beta, gamma) on the undamped mode, w = 1, solved for the new
    acceleration a1 = -x1."""
    def step(h, x, v, a):
        x1 = (x + h * v + h * h * (0.5 - beta) * a) / (1.0 + beta * h * h)
        a1 = -x1
        return x1, v + h * ((1.0 - gamma) * a + gamma * a1), a1
    return step


@pytest.mark.parametrize("z", [0.0, 0.05, 0.3, 1.0, 3.0, 30.0])
def test_the_explicit_bound_is_where_velocity_verlet_turns_unstable(z):
    bound = explicit_limit(z)
    assert _radius(_verlet(z), bound * (1 - SIDE)) <= 1.0 + 1e-12
    assert _radius(_verlet(z), bound * (1 + SIDE)) > 1.0 + 1e-6


@pytest.mark.parametrize("beta", [0.0, 1 / 12, 1 / 6, 0.2])
def test_the_newmark_bound_is_where_newmark_turns_unstable(beta):
    bound = newmark_limit(beta)
    assert _radius(_newmark(beta, 0.5), bound * (1 - SIDE)) <= 1.0 + 1e-12
    assert _radius(_newmark(beta, 0.5), bound * (1 + SIDE)) > 1.0 + 1e-6


def test_average_acceleration_is_unconditionally_stable():
    assert newmark_limit(0.25) == np.inf
    assert all(_radius(_newmark(0.25, 0.5), h) <= 1.0 + 1e-12 for h in (0.1, 2.0, 10.0, 1e3))


@pytest.mark.parametrize("z", [0.0, 0.05, 0.3, 1.0, 3.0])
def test_the_fixed_point_bound_is_where_its_iteration_stops_contracting(z):
    """dgem-picard converges while one sweep contracts (gain below 1)."""
    bound = fixed_point_limit(z)
    assert _fixed_point_gain(z, bound * (1 - SIDE)) < 1.0
    assert _fixed_point_gain(z, bound * (1 + SIDE)) > 1.0 + 1e-6
