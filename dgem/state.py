"""Simulation state as structs of arrays (NamedTuples of NumPy arrays).

Numba kernels take these tuples directly; their arrays are mutated in place,
the tuples themselves never change.  Shapes: ``N`` discs, ``C`` pair capacity.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from . import config


class State(NamedTuple):
    """Per-disc state, shape (N,) each (SI units).

    ``x, y`` positions (m; x wrapped into [0, L) at each neighbour rebuild);
    ``vx, vy`` m/s; ``w`` spin rad/s; ``ax, ay, aw`` accelerations (m/s^2,
    rad/s^2; DGEM's A of eqs. 26-31); ``fx, fy, tq`` contact force (N) and
    torque (N m) of the last force evaluation; ``r, m, inertia`` radius,
    sphere mass (eq. 24) and inertia (eq. 25); ``kind`` -1/0/+1 lower row,
    interior, upper row; boundary discs move as ``x = xw0 + vwall t - img L``
    with ``img`` the number of periods wrapped so far.
    """

    x: np.ndarray
    y: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    w: np.ndarray
    ax: np.ndarray
    ay: np.ndarray
    aw: np.ndarray
    fx: np.ndarray
    fy: np.ndarray
    tq: np.ndarray
    r: np.ndarray
    m: np.ndarray
    inertia: np.ndarray
    kind: np.ndarray
    xw0: np.ndarray
    vwall: np.ndarray
    img: np.ndarray


#: ``Pairs.touch`` of a pair that touched at the last force evaluation but is
#: apart at the positions a rebuild was made at: it loses its history if it
#: is still apart at the next force evaluation (the engines' rule, docs/engines.md)
TOUCH_OPEN_AT_BUILD = 2


class Pairs(NamedTuple):
    """Verlet pair list with per-pair contact history, sorted by (i, j), i < j.

    ``i, j`` (C,) int64; ``off`` (C,) x-shift of j's periodic image (m), the
    pair vector being ``(x_i - x_j - off, y_i - y_j)``; ``hist`` (C, 2) the
    contact law's history (tangential spring); ``touch`` (C,) non-zero where
    the pair touched at the last committed force evaluation (1, or
    TOUCH_OPEN_AT_BUILD after a rebuild that found it apart); ``n`` (1,) pairs in
    use; ``xref, yref`` (N,) positions at the last build; ``nbuild`` (1,)
    rebuild count.  The ``*_old`` arrays are the previous list, kept for the
    history transfer of the next rebuild.
    """

    i: np.ndarray
    j: np.ndarray
    off: np.ndarray
    hist: np.ndarray
    touch: np.ndarray
    n: np.ndarray
    xref: np.ndarray
    yref: np.ndarray
    nbuild: np.ndarray
    i_old: np.ndarray
    j_old: np.ndarray
    hist_old: np.ndarray
    touch_old: np.ndarray


class Work(NamedTuple):
    """Scratch for the DGEM iteration: start-of-step X0, V0, A0 (N,), the
    increment dX (N,) per component, mean velocities dX/dt (N,), trial
    history (C, 2) / touch (C,), and each disc's force scale (N,)."""

    x0: np.ndarray
    y0: np.ndarray
    vx0: np.ndarray
    vy0: np.ndarray
    w0: np.ndarray
    ax0: np.ndarray
    ay0: np.ndarray
    aw0: np.ndarray
    dx: np.ndarray
    dy: np.ndarray
    dth: np.ndarray
    bx: np.ndarray
    by: np.ndarray
    bw: np.ndarray
    hist: np.ndarray
    touch: np.ndarray
    fscale: np.ndarray


def make_pairs(n: int, capacity: int | None = None) -> Pairs:
    cap = int(capacity or max(16, config.NEIGHBOUR_CAPACITY_PER_PARTICLE * n))
    return Pairs(
        i=np.zeros(cap, np.int64), j=np.zeros(cap, np.int64), off=np.zeros(cap),
        hist=np.zeros((cap, 2)), touch=np.zeros(cap, np.uint8), n=np.zeros(1, np.int64),
        xref=np.zeros(n), yref=np.zeros(n), nbuild=np.zeros(1, np.int64),
        i_old=np.zeros(cap, np.int64), j_old=np.zeros(cap, np.int64),
        hist_old=np.zeros((cap, 2)), touch_old=np.zeros(cap, np.uint8),
    )


def make_work(n: int, capacity: int) -> Work:
    z = lambda: np.zeros(n)  # noqa: E731
    return Work(x0=z(), y0=z(), vx0=z(), vy0=z(), w0=z(), ax0=z(), ay0=z(), aw0=z(),
                dx=z(), dy=z(), dth=z(), bx=z(), by=z(), bw=z(),
                hist=np.zeros((capacity, 2)), touch=np.zeros(capacity, np.uint8), fscale=z())


def grow_pairs(nb: Pairs, capacity: int) -> Pairs:
    """A larger pair list holding the same pairs and history."""
    new = make_pairs(len(nb.xref), capacity)
    k = int(nb.n[0])
    for a, b in ((nb.i, new.i), (nb.j, new.j), (nb.off, new.off), (nb.hist, new.hist), (nb.touch, new.touch)):
        b[:k] = a[:k]
    new.n[0] = k
    new.xref[:] = nb.xref
    new.yref[:] = nb.yref
    new.nbuild[0] = nb.nbuild[0]
    return new
