"""Simulation state as structs of arrays (NamedTuples of NumPy arrays).

Numba kernels take these tuples directly; their arrays are mutated in place,
the tuples themselves never change.  Shapes: ``N`` discs, ``C`` pair capacity.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from . import config


class State(NamedTuple):
    """Per-disc state, shape (N,) each (SI units).

    ``x, y`` positions (m; x wrapped into [0, L) at each neighbour rebuild);
    ``vx, vy`` m/s; ``w`` spin rad/s; ``ax, ay, aw`` accelerations (m/s^2,
    rad/s^2; DGEM's A of eqs. 26-31); ``fx, fy, tq`` contact force (N) and
    torque (N m) of the last force evaluation; ``r, m, inertia`` radius,
    sphere mass (eq. 24) and inertia (eq. 25); ``kind`` -1/0/+1 lower row,
    interior, upper row; boundary discs move as ``x = xw0 + vwall t - img L``
    with ``img`` the number of periods wrapped so far; ``sid`` the disc's
    index in the scene (int64: the arrays may hold the discs in another
    order, run.py's memory order; pairs are oriented by it); ``rank`` the
    disc's place in the run's canonical order (int64), which every sum
    whose result depends on its order follows, so that no result depends
    on which slot holds which disc (docs/architecture.md, "Memory order").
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
    sid: np.ndarray
    rank: np.ndarray


#: ``Pairs.touch`` of a pair that touched at the last force evaluation but is
#: apart at the positions a rebuild was made at: it loses its history if it
#: is still apart at the next force evaluation (the engines' rule, docs/engines.md)
TOUCH_OPEN_AT_BUILD = 2

def float_fields(*names: str) -> np.dtype:
    """A record dtype of float64 fields, in the order named."""
    return np.dtype([(name, np.float64) for name in names])


#: a contact's linearisation, one record of ``Work.tan`` per touching contact
#: (written by forces._pair_forces from contact._tangent): the normal nx,
#: ny, the stiffnesses knn, ktt, ktn (N/m), the arc factors si, sj of the
#: tangential increment, the torque levers over the radius ti, tj, fn / d
#: fnd and ft / d ftd (N/m), and the levers' change with the overlap li, lj (N/m)
TANGENT = float_fields("nx", "ny", "knn", "ktt", "ktn", "si", "sj", "ti", "tj", "fnd", "ftd", "li", "lj")


#: the pair loop's reductions over one force evaluation (forces._pair_forces),
#: one record (a field per sum, all float64, in this order):
#: ``elastic`` energy of the touching contacts (J); ``viscous_power`` of the
#: applied damping (W); ``friction``: the frictional dissipation of this
#: step's slip (J); ``contacts`` touching; ``overlap_max``: the largest
#: overlap over the smaller radius; ``fxu, fyu``: the force on the
#: interior discs by the upper row (N), ``fxl, fyl`` by the lower
#: one; ``row_power``: the power the rows put in, sum F(row -> interior) .
#: v_row (W); ``interior_contacts``: touching contacts between two interior
#: discs; ``stale``: contacts that started from a stale history (the
#: ``liggghts`` law); ``virial_xy``: the sum over touching contacts of
#: (y_i - y_j) times the x force on i (N m), -V times the contact stress
SUMS = float_fields("elastic", "viscous_power", "friction", "contacts", "overlap_max", "fxu", "fyu", "fxl", "fyl",
                    "row_power", "interior_contacts", "stale", "virial_xy")

#: each chunk's sums over its discs (observables._disc_sums), one record:
#: the translational and rotational kinetic energies (J) and the Reynolds
#: sums rs = sum m (v1 - rate y) v2 and rst = sum m v1 v2 (kg m^2/s^2)
DISC_SUMS = float_fields("kt", "kr", "rs", "rst")


def record(dtype: np.dtype) -> np.void:
    """A zeroed record of ``dtype`` (float64 fields): a view of a
    one-element array, which a kernel takes by reference (numba's Record)
    and updates in place, field by field."""
    return np.zeros(1, dtype)[0]


def record_floats(rec: np.void) -> np.ndarray:
    """The fields of a :func:`record`, in their order, as one float64 array:
    a view, so that writes go through (what a checkpoint stores)."""
    return rec.base.view(np.float64)


class Pairs(NamedTuple):
    """Verlet pair list with per-pair contact history.

    Sorted by the canonical ranks of its two discs (State.rank: the smaller,
    then the larger), whichever slots hold them; each pair oriented by
    scene index, ``sid[i] < sid[j]`` (as the engines orient theirs by
    atom id, so that the pair vector rounds as theirs does).
    ``i, j`` (C,) int64; ``off`` (C,) x-shift of j's periodic image (m), the
    pair vector being ``(x_i - x_j - off, y_i - y_j)``; ``hist`` (C, 2) the
    contact law's history (tangential spring); ``touch`` (C,) non-zero where
    the pair touched at the last committed force evaluation (1, or
    TOUCH_OPEN_AT_BUILD after a rebuild that found it apart); ``n`` (1,) pairs in
    use; ``xref, yref`` (N,) positions at the last build; ``nbuild`` (1,)
    rebuild count; ``slot`` (N,) the slot of each rank (the inverse of
    State.rank, set at each build), ``ordered`` (1,) 1 when every slot
    holds its rank (``slot[t] == t``: the sums then take their direct
    path).  The ``*_old`` arrays are the previous list, kept for the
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
    slot: np.ndarray
    ordered: np.ndarray
    i_old: np.ndarray
    j_old: np.ndarray
    hist_old: np.ndarray
    touch_old: np.ndarray


class Chunks(NamedTuple):
    """Scratch of the pair loop's chunks (forces._pair_forces), allocated
    once with the pair list so that a force evaluation allocates nothing.

    ``bounds`` (K+1,) first disc rank of each of the K = config.BUILD_CHUNKS
    chunks; ``first`` (K+1,) each chunk's first pair; ``sums`` (K,) records of
    SUMS, each chunk's reductions; ``spill`` (C, 4) forces on discs of later
    chunks, ``to`` (C,) their discs, ``spilled`` (K,) entries per chunk
    (C = 0 for a cell of one chunk, which never spills); ``discs`` (K,)
    records of DISC_SUMS, each chunk's sums over its discs (observables._disc_sums);
    ``rows`` (K,) each chunk's linearisation rows of the last evaluation
    that wrote them, which start at its first pair's index (tangent_rows);
    ``dots`` (K,) each chunk's part of a dot product (the Newton solver's);
    ``stops`` (K, 4) each chunk's part of the Newton stopping test (every
    disc within its tolerance as 1 or 0, the largest residual, force scale
    and round-off scale); ``threads`` (1,) the threads the Newton solver's chunked passes may run
    on (run._Runner sets it before each advance: numba's count cannot be
    read in a cached kernel; no bit depends on it).
    """

    bounds: np.ndarray
    first: np.ndarray
    sums: np.ndarray
    spill: np.ndarray
    to: np.ndarray
    spilled: np.ndarray
    discs: np.ndarray
    rows: np.ndarray
    dots: np.ndarray
    stops: np.ndarray
    threads: np.ndarray


class StepParams(NamedTuple):
    """An integrator's numerical parameters, typed (integrators.Integrator.
    step_params builds it from the descriptor's values; each integrator reads
    its own fields and ignores the rest): Newmark ``beta``, ``gamma`` and the
    HHT weight ``alpha`` of the scheme; ``tol`` (relative residual) and
    ``max_iter`` (force evaluations per step) of the implicit solvers; the
    Newton solver's ``eta`` (linear residual), ``max_matvec`` (products per
    linear solve) and ``global_test`` (stop on the fixed point's global test,
    docs/dgem-step.md)."""

    tol: float
    max_iter: int
    beta: float
    gamma: float
    alpha: float
    eta: float
    max_matvec: int
    global_test: bool


class Motion(NamedTuple):
    """Per-disc velocities, (N,) each: ``vx, vy`` (m/s), ``w`` (rad/s).  The
    pair loop takes two: the dashpot velocities and the increment velocities
    (contact.py); Verlet passes the same one twice."""

    vx: np.ndarray
    vy: np.ndarray
    w: np.ndarray


class History(NamedTuple):
    """Contact history of a pair list: ``hist`` (C, 2) the law's tangential
    spring, ``touch`` (C,) as Pairs.touch.  The pair loop reads one and writes
    another (which may hold the same arrays)."""

    hist: np.ndarray
    touch: np.ndarray


class Forces(NamedTuple):
    """What one pass of the pair loop writes: ``fx, fy`` (N,) force (N),
    ``tq`` (N,) torque (N m), ``fscale`` (N,) the sum of contact force
    magnitudes per disc (N, filled when PairOptions.need_scale), ``sums``
    a record of SUMS, the reductions (read and written by field name)."""

    fx: np.ndarray
    fy: np.ndarray
    tq: np.ndarray
    fscale: np.ndarray
    sums: np.void


class PairOptions(NamedTuple):
    """How the pair loop evaluates: ``dt`` the step (s); ``update`` advance
    the contact history (False at set-up); ``need_scale`` fill
    Forces.fscale; ``masked`` count the pairs Linearisation.mask marks as
    apart (the Newton solver's frozen contacts).

    Passed as a struct, not as loose flags, also because numba compiles a
    callee anew for every combination of literal constants a caller passes."""

    dt: float
    update: bool
    need_scale: bool
    masked: bool


class Linearisation(NamedTuple):
    """The Newton solver's view of the contacts (forces._pair_forces):
    ``mask`` (C,) frozen contacts; when ``tan`` ((C,) records of TANGENT) is
    not empty, each touching contact's linearisation goes to a record of it,
    its pair to ``tk`` (C,) and their count to ``ntan`` (1,), each chunk's
    from its first pair's index on (Chunks.rows, tangent_rows); ``cv`` (1/s)
    the end velocity's derivative by the increment."""

    mask: np.ndarray
    tan: np.ndarray
    tk: np.ndarray
    ntan: np.ndarray
    cv: float


class Span(NamedTuple):
    """One chunk's part of a pass of the pair loop (forces._pair_range): the
    pairs ``k0..k1-1``; the discs of ranks ``own0..own1-1``, whose forces it
    adds at once (any other disc's go to the spill list from entry
    ``spill0`` on); its linearisations from row ``row0`` of
    Linearisation.tan on."""

    k0: int
    k1: int
    own0: int
    own1: int
    spill0: int
    row0: int


@njit(cache=True, inline="always")
def chunk_count(n: int) -> int:
    """Chunks of the neighbour build and pair loop for ``n`` discs
    (docs/architecture.md, "Threads"); above one, the upkeep around them
    runs over threads too.  Compiled, so that the kernels and Python share
    this one rule."""
    return min(config.BUILD_CHUNKS, max(1, n // config.BUILD_CHUNK_DISCS))


@njit(cache=True, inline="always")
def rank_of(rank, q):
    """The rank of slot ``q``: ``rank[q]`` (State.rank), or ``q`` itself when
    ``rank`` is empty, as the kernels are given it when every slot holds its
    own rank (Pairs.ordered): memory order then reads no rank at all.  The
    same rule maps a rank to its slot (Pairs.slot)."""
    return q if rank.shape[0] == 0 else rank[q]


@njit(cache=True, inline="always")
def ranks(state, pairs):
    """``state.rank``, or an empty view of it when every slot holds its own rank
    (``pairs.ordered``): what the kernels that order by rank take (:func:`rank_of`)."""
    return state.rank[:0] if pairs.ordered[0] != 0 else state.rank


def make_chunks(n: int, capacity: int) -> Chunks:
    """:class:`Chunks` for ``n`` discs and ``capacity`` pairs."""
    k = config.BUILD_CHUNKS
    c = capacity if chunk_count(n) > 1 else 0
    return Chunks(bounds=np.zeros(k + 1, np.int64), first=np.zeros(k + 1, np.int64), sums=np.zeros(k, SUMS),
                  spill=np.zeros((c, 4)), to=np.zeros(c, np.int64), spilled=np.zeros(k, np.int64),
                  discs=np.zeros(k, DISC_SUMS), rows=np.zeros(k, np.int64),
                  dots=np.zeros(k), stops=np.zeros((k, 4)), threads=np.ones(1, np.int64))


def tangent_rows(n: int, chunks: Chunks) -> np.ndarray:
    """Indices of the linearisation rows (Work.tan, Work.tk) the last
    evaluation of a cell of ``n`` discs wrote, in the pairs' order: chunk
    c's ``rows[c]`` rows from its first pair's index ``first[c]`` on."""
    return np.concatenate([np.arange(chunks.first[c], chunks.first[c] + chunks.rows[c])
                           for c in range(chunk_count(n))]).astype(np.int64)


class Work(NamedTuple):
    """Scratch of a step (make_work; what an integrator does not use has
    length 0: Verlet keeps only ``fscale`` and ``chunks``).  The implicit
    step's: start-of-step X0, V0, A0 (N,), the increment dX (N,) per
    component, mean velocities dX/dt (N,), trial history (C, 2) / touch
    (C,); every integrator's: each disc's force scale ``fscale`` (N,).

    The Newton solver's own (empty for the other integrators): ``f0x, f0y,
    f0t`` (N,) the step-start force and torque (HHT); ``kdisc`` (N,) each
    disc's summed contact stiffness (N/m, its residual's round-off); ``mask`` (C,) frozen
    contacts, ``flips`` (C,) status changes within the step, ``prev`` (C,)
    status at the last evaluation; the contact linearisations ``tan`` (C,)
    records of TANGENT, ``tk`` (C,) their pairs, ``ntan`` (1,); vectors of the
    3N unknowns ``(x, y, r theta)`` per disc: the mass term ``mdiag`` (N/m;
    rows 1), residual ``res``, correction
    ``sol``, scratch ``tmp``, ``tmp2``; ``pinv`` (N, 9) the inverse 3x3
    diagonal blocks; GMRES's ``basis`` (m + 1, 3N), ``hess`` (m + 1, m) and
    ``rot`` (m + 1, 3) (Givens cosines, sines, rotated right-hand side).
    ``chunks``: the pair loop's :class:`Chunks`.
    """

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
    f0x: np.ndarray
    f0y: np.ndarray
    f0t: np.ndarray
    kdisc: np.ndarray
    mask: np.ndarray
    flips: np.ndarray
    prev: np.ndarray
    tan: np.ndarray
    tk: np.ndarray
    ntan: np.ndarray
    mdiag: np.ndarray
    res: np.ndarray
    sol: np.ndarray
    tmp: np.ndarray
    tmp2: np.ndarray
    pinv: np.ndarray
    basis: np.ndarray
    hess: np.ndarray
    rot: np.ndarray
    chunks: Chunks


def make_pairs(n: int, capacity: int | None = None) -> Pairs:
    cap = int(capacity or max(16, config.NEIGHBOUR_CAPACITY_PER_PARTICLE * n))
    return Pairs(
        i=np.zeros(cap, np.int64), j=np.zeros(cap, np.int64), off=np.zeros(cap),
        hist=np.zeros((cap, 2)), touch=np.zeros(cap, np.uint8), n=np.zeros(1, np.int64),
        xref=np.zeros(n), yref=np.zeros(n), nbuild=np.zeros(1, np.int64),
        slot=np.arange(n, dtype=np.int64), ordered=np.ones(1, np.int64),
        i_old=np.zeros(cap, np.int64), j_old=np.zeros(cap, np.int64),
        hist_old=np.zeros((cap, 2)), touch_old=np.zeros(cap, np.uint8),
    )


def make_work(n: int, capacity: int, implicit: bool = True, krylov: int = 0) -> Work:
    """Scratch for ``n`` discs and ``capacity`` pairs: ``implicit`` allocates
    the implicit step's (start-of-step state, increment, trial history),
    ``krylov`` > 0 (the Newton solver's Krylov dimension) the Newton solver's.
    What an integrator does not use has length 0 (one Work type for every
    integrator: the compiled dispatch takes one), and an implicit kernel
    handed too short a scratch returns NO_SOLVER_ARRAYS instead of writing
    past it."""

    z = lambda: np.zeros(n)  # noqa: E731
    ni = n if implicit else 0
    ci = capacity if implicit else 0
    zi = lambda: np.zeros(ni)  # noqa: E731
    nk = n if krylov > 0 else 0
    ck = capacity if krylov > 0 else 0
    v = lambda: np.zeros(3 * nk)  # noqa: E731
    return Work(x0=zi(), y0=zi(), vx0=zi(), vy0=zi(), w0=zi(), ax0=zi(), ay0=zi(), aw0=zi(),
                dx=zi(), dy=zi(), dth=zi(), bx=zi(), by=zi(), bw=zi(),
                hist=np.zeros((ci, 2)), touch=np.zeros(ci, np.uint8), fscale=z(),
                f0x=np.zeros(nk), f0y=np.zeros(nk), f0t=np.zeros(nk), kdisc=np.zeros(nk), mask=np.zeros(ck, np.uint8),
                flips=np.zeros(ck, np.uint8),
                prev=np.zeros(ck, np.uint8), tan=np.zeros(ck, TANGENT), tk=np.zeros(ck, np.int64),
                ntan=np.zeros(1, np.int64), mdiag=v(), res=v(), sol=v(), tmp=v(), tmp2=v(), pinv=np.zeros((nk, 9)),
                basis=np.zeros((krylov + 1 if krylov else 0, 3 * nk)),
                hess=np.zeros((krylov + 1 if krylov else 0, krylov)), rot=np.zeros((krylov + 1 if krylov else 0, 3)),
                chunks=make_chunks(n, capacity))


def grow_pairs(pairs: Pairs, capacity: int) -> Pairs:
    """A larger pair list holding the same pairs and history."""
    new = make_pairs(len(pairs.xref), capacity)
    k = int(pairs.n[0])
    for a, b in ((pairs.i, new.i), (pairs.j, new.j), (pairs.off, new.off), (pairs.hist, new.hist), (pairs.touch,
                                                                                                    new.touch)):
        b[:k] = a[:k]
    new.n[0] = k
    new.xref[:] = pairs.xref
    new.yref[:] = pairs.yref
    new.nbuild[0] = pairs.nbuild[0]
    new.slot[:] = pairs.slot
    new.ordered[0] = pairs.ordered[0]
    return new
