"""Velocity Verlet in the order of LAMMPS ``fix nve/sphere`` (docs/engines.md):

1. half kick ``v += dt/2 f/m``, drift ``x += dt v``, half spin kick
   ``w += dt/2 tq / (0.4 m r^2)`` (sphere inertia); rows placed at ``x0 + v t``;
2. neighbour check and rebuild;
3. forces from the full-step positions and the **half-step** velocities;
4. second half kick of ``v`` and ``w``.

The arithmetic follows LAMMPS' rounding order (``dtf / m``, then
``(dtf / 0.4) / (r r m)``) so that, with the ``lammps`` law, trajectories can
be compared with LAMMPS step by step.
"""
from __future__ import annotations

from typing import NamedTuple

from numba import njit, prange

from ..boundary import _move_rows
from ..forces import _state_forces
from ..neighbours import _needs_rebuild, _rebuild
from ..state import Pairs, State, Work, chunk_count
from .status import OK, OVERFLOW

#: sphere inertia factor I / (m r^2) (eq. 25), as fix nve/sphere's default
INERTIA_FACTOR = 0.4


@njit(cache=True)
def _init(state: State, pairs: Pairs, work: Work, law, law_params, dt, L, skin, sums):
    """Build the pair list and evaluate the set-up forces (full-step
    velocities, no history update, as LAMMPS' ``setup``).  Returns a status."""
    npairs = _rebuild(state, pairs, L, skin)
    if npairs > pairs.i.shape[0]:
        return OVERFLOW
    _state_forces(state, pairs, work, law, law_params, dt, False, sums)
    return OK


@njit(cache=True, inline="always")
def _step(state: State, pairs: Pairs, work: Work, law, law_params, dt, L, skin, step, sums):
    """Advance from step-1 to ``step`` (time step*dt).  Returns a status."""
    n = state.x.shape[0]
    dtf = 0.5 * dt
    dtfrot = dtf / INERTIA_FACTOR
    spin = law[2] != 0  # a kernel without torques leaves the spins as they are
    threaded = chunk_count(n) > 1  # several chunks: the kicks over threads
    first = Kick(dtf, dt, dtfrot, spin)  # the half kick and the drift
    if threaded:
        _kicks_parallel(state, first, True)
    else:
        _kicks(state, first, True)
    _move_rows(state, step * dt, L)
    if _needs_rebuild(state.x, state.y, pairs.xref, pairs.yref, skin):
        if _rebuild(state, pairs, L, skin) > pairs.i.shape[0]:
            return OVERFLOW
    _state_forces(state, pairs, work, law, law_params, dt, True, sums)
    if threaded:
        _kicks_parallel(state, first, False)
    else:
        _kicks(state, first, False)
    return OK


class Kick(NamedTuple):
    """A half kick: ``dtf`` = dt/2 (s), the drift's ``dt`` (s), ``dtfrot`` =
    dtf / INERTIA_FACTOR (s), ``spin``: the law makes torques."""

    dtf: float
    dt: float
    dtfrot: float
    spin: bool


@njit(cache=True, _nrt=False)
def _kick(state, i, kick, drift):
    """Disc i's half kick of v and w by ``kick.dtf`` and, when ``drift``, its
    drift x += dt v (``state`` a State); a row disc (kind != 0) is left to
    boundary.py."""
    # A call, not inlined: written straight into a parallel loop's body, these
    # writes through the State's fields changed the run's bits (numba 0.68).
    if state.kind[i] == 0:
        dtfm = kick.dtf / state.m[i]
        state.vx[i] += dtfm * state.fx[i]
        state.vy[i] += dtfm * state.fy[i]
        if drift:
            state.x[i] += kick.dt * state.vx[i]
            state.y[i] += kick.dt * state.vy[i]
        if kick.spin:
            state.w[i] += kick.dtfrot / (state.r[i] * state.r[i] * state.m[i]) * state.tq[i]


@njit(cache=True, _nrt=False)
def _kicks(state, kick, drift):
    """:func:`_kick` of every disc."""
    for i in range(state.x.shape[0]):
        _kick(state, i, kick, drift)


@njit(cache=True, parallel=True)
def _kicks_parallel(state, kick, drift):
    """:func:`_kicks` over threads (each disc on its own: the same bits on
    any thread count)."""
    for i in prange(state.x.shape[0]):
        _kick(state, i, kick, drift)
