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
    if threaded:
        _kicks_parallel(state.x, state.y, state.vx, state.vy, state.w, state.fx, state.fy, state.tq, state.m, state.r,
                        state.kind, dtf, dt, dtfrot, spin, True)
    else:
        _kicks(state.x, state.y, state.vx, state.vy, state.w, state.fx, state.fy, state.tq, state.m, state.r,
               state.kind, dtf, dt, dtfrot, spin, True)
    _move_rows(state, step * dt, L)
    if _needs_rebuild(state.x, state.y, pairs.xref, pairs.yref, skin):
        if _rebuild(state, pairs, L, skin) > pairs.i.shape[0]:
            return OVERFLOW
    _state_forces(state, pairs, work, law, law_params, dt, True, sums)
    if threaded:
        _kicks_parallel(state.x, state.y, state.vx, state.vy, state.w, state.fx, state.fy, state.tq, state.m, state.r,
                        state.kind, dtf, 0.0, dtfrot, spin, False)
    else:
        _kicks(state.x, state.y, state.vx, state.vy, state.w, state.fx, state.fy, state.tq, state.m, state.r,
               state.kind, dtf, 0.0, dtfrot, spin, False)
    return OK


@njit(cache=True, inline="always")
def _kick(x, y, vx, vy, w, fx, fy, tq, m, r, kind, i, dtf, dt, dtfrot, spin, drift):
    """Disc i's half kick of v and w by dtf = dt/2 (s) and, when ``drift``,
    its drift x += dt v (arrays (N,) of State); a row disc (kind != 0) is
    left to boundary.py."""
    if kind[i] == 0:
        dtfm = dtf / m[i]
        vx[i] += dtfm * fx[i]
        vy[i] += dtfm * fy[i]
        if drift:
            x[i] += dt * vx[i]
            y[i] += dt * vy[i]
        if spin:
            w[i] += dtfrot / (r[i] * r[i] * m[i]) * tq[i]


@njit(cache=True, _nrt=False)
def _kicks(x, y, vx, vy, w, fx, fy, tq, m, r, kind, dtf, dt, dtfrot, spin, drift):
    """:func:`_kick` of every disc."""
    for i in range(x.shape[0]):
        _kick(x, y, vx, vy, w, fx, fy, tq, m, r, kind, i, dtf, dt, dtfrot, spin, drift)


@njit(cache=True, parallel=True)
def _kicks_parallel(x, y, vx, vy, w, fx, fy, tq, m, r, kind, dtf, dt, dtfrot, spin, drift):
    """:func:`_kicks` over threads (each disc on its own: the same bits on
    any thread count).  The arrays are passed one by one: a parallel loop
    over a State's fields wrote nothing back (numba 0.68)."""
    for i in prange(x.shape[0]):
        _kick(x, y, vx, vy, w, fx, fy, tq, m, r, kind, i, dtf, dt, dtfrot, spin, drift)
