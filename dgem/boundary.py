"""Boundary conditions: x-periodicity and the prescribed motion of the rows.

The rows are the discs with ``kind = -1`` (lower, at ``y = -h/2``) and ``+1``
(upper, at ``y = +h/2``).  They move at constant ``vx = kind * gammadot h / 2``
and are never integrated: their position is set from the elapsed time, as
LAMMPS ``fix move linear`` does (``x = x0 + v t``, no accumulated drift).
"""
from __future__ import annotations

from numba import njit

from .state import State


@njit(cache=True, _nrt=False)
def _wrap(state: State, L: float) -> None:
    """Wrap x into [0, L), counting each disc's whole periods in ``img``."""
    if L <= 0.0:
        return
    for i in range(state.x.shape[0]):
        while state.x[i] >= L:
            state.x[i] -= L
            state.img[i] += 1
        while state.x[i] < 0.0:
            state.x[i] += L
            state.img[i] -= 1


@njit(cache=True, _nrt=False)
def _move_rows(state: State, t: float, L: float) -> None:
    """Place every boundary disc at its prescribed position at time ``t`` (s)."""
    for i in range(state.x.shape[0]):
        if state.kind[i] != 0:
            state.x[i] = state.xw0[i] + state.vwall[i] * t - state.img[i] * L
