"""Neighbour search: cell lists with a skin (Verlet list), periodic in x, O(N).

The list holds every pair closer than ``r_i + r_j + skin`` (boundary-boundary
pairs excluded: the rows are prescribed and touch each other).  It is rebuilt
only when some disc has moved more than ``skin / 2`` since the last build, so
no contact can be missed in between.  At a rebuild positions are wrapped into
``[0, L)``, each pair records which periodic image of ``j`` it sees, and the
contact history is carried over as the engines carry it when they
reneighbour (:func:`_transfer`): a pair keeps it if it touches at the
positions the list is built at and touched at the last force evaluation
or, in the ``liggghts`` law, still holds a stale history.
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from .boundary import _wrap
from .config import BUILD_CHUNKS
from .state import TOUCH_OPEN_AT_BUILD, Pairs, State, chunk_count, rank_of, ranks


@njit(cache=True)
def _sort_segment(pi, pj, poff, rank, a, b):
    """Insertion sort of the pairs a..b-1 of one disc by their partner's
    rank, ``max(rank[pi], rank[pj])`` (the disc having the smaller rank of
    each; ``rank`` (N,) State.rank, or empty: state.rank_of), carrying the
    orientation and poff: lists per disc are short."""
    for k in range(a + 1, b):
        ii = pi[k]
        jj = pj[k]
        oo = poff[k]
        key = max(rank_of(rank, ii), rank_of(rank, jj))
        m = k - 1
        while m >= a and max(rank_of(rank, pi[m]), rank_of(rank, pj[m])) > key:
            pi[m + 1] = pi[m]
            pj[m + 1] = pj[m]
            poff[m + 1] = poff[m]
            m -= 1
        pi[m + 1] = ii
        pj[m + 1] = jj
        poff[m + 1] = oo


@njit(cache=True, inline="always")
def _try_pair(x, y, r, sid, i, j, off, skin, pi, pj, poff, npairs):
    """Append the pair of slots i, j (i of the smaller rank) at image shift
    ``off`` when closer than r_i + r_j + skin, oriented by scene index
    (swapped, with the shift negated, when sid[i] > sid[j]); returns the
    count (which keeps counting past the capacity)."""
    dx = x[i] - (x[j] + off)
    dy = y[i] - y[j]
    cut = r[i] + r[j] + skin
    if dx * dx + dy * dy < cut * cut:
        if npairs < pi.shape[0]:
            _store_pair(pi, pj, poff, npairs, i, j, off, sid[i] < sid[j])
        npairs += 1
    return npairs


@njit(cache=True, inline="always")
def _store_pair(pi, pj, poff, q, i, j, off, i_first):
    """Write the pair (i, j, off) to entry q, as (j, i, -off) unless ``i_first``."""
    if i_first:
        pi[q] = i
        pj[q] = j
        poff[q] = off
    else:
        pi[q] = j
        pj[q] = i
        poff[q] = -off


@njit(cache=True)
def _build(x, y, r, kind, sid, rank, L, skin, pi, pj, poff):
    """Fill (pi, pj, poff) with all pairs closer than r_i + r_j + skin, in
    the order of state.Pairs (by ranks, each oriented by scene index).

    Parameters: x, y, r, kind (N,); sid (N,) scene index of each slot;
    rank (N,) its canonical rank (State.rank, a permutation of 0..N-1: the
    list, its chunks and each cell's members follow it, so the list is the
    same, in rank terms, whichever slots hold the discs), or empty when
    every slot holds its own rank (state.rank_of); L period (m, 0 = free);
    skin (m); pi, pj, poff (C,) outputs.  Returns
    the number of pairs found; a value above C means the list did not fit
    (it is then unusable) and the caller must grow it: with several chunks
    (config.BUILD_CHUNKS) the value is a capacity at which every chunk's
    share fits too.
    """
    n = x.shape[0]
    cap = pi.shape[0]
    slot = np.empty(rank.shape[0], np.int64)  # the slot of each rank (empty: itself)
    for q in range(rank.shape[0]):
        slot[rank[q]] = q
    rmax = 0.0
    for i in range(n):
        rmax = max(rmax, r[i])
    cs = 2.0 * rmax + skin
    ymin = y[0]
    ymax = y[0]
    for i in range(n):
        ymin = min(ymin, y[i])
        ymax = max(ymax, y[i])
    periodic = L > 0.0
    if periodic:
        xmin = 0.0
        ncx = int(L / cs)
    else:
        xmin = x[0]
        xmax = x[0]
        for i in range(n):
            xmin = min(xmin, x[i])
            xmax = max(xmax, x[i])
        ncx = int((xmax - xmin) / cs) + 1
    ncy = int((ymax - ymin) / cs) + 1
    # a sparse cloud must not allocate a huge grid: coarsen instead
    while ncx * ncy > 4 * n + 64:
        ncx = max(1, ncx // 2)
        ncy = max(1, ncy // 2)
    npairs = 0
    if periodic and ncx < 3:
        # too few cells for a distinct 3-cell stencil: all pairs, minimum image
        for t in range(n):
            i = rank_of(slot, t)
            start = npairs
            for u in range(t + 1, n):
                j = rank_of(slot, u)
                if kind[i] != 0 and kind[j] != 0:
                    continue
                off = np.floor((x[i] - x[j]) / L + 0.5) * L
                npairs = _try_pair(x, y, r, sid, i, j, off, skin, pi, pj, poff, npairs)
            if npairs <= cap:
                _sort_segment(pi, pj, poff, rank, start, npairs)
        return npairs
    csx = (L / ncx) if periodic else cs
    csy = cs
    ncell = ncx * ncy
    # counting sort into cells: the members of cell c are
    # member[first[c]:first[c + 1]], contiguous and in increasing rank
    # (``mrank`` their ranks)
    first = np.zeros(ncell + 1, np.int64)
    cell = np.empty(n, np.int64)
    for i in range(n):
        a = min(max(int((x[i] - xmin) / csx), 0), ncx - 1)
        b = min(max(int((y[i] - ymin) / csy), 0), ncy - 1)
        cell[i] = b * ncx + a
        first[cell[i] + 1] += 1
    for c in range(ncell):
        first[c + 1] += first[c]
    fill = first[:-1].copy()
    member = np.empty(n, np.int64)
    mrank = np.empty(rank.shape[0], np.int64)  # empty: the members are their ranks
    for t in range(n):
        i = rank_of(slot, t)
        member[fill[cell[i]]] = i
        if mrank.shape[0] > 0:
            mrank[fill[cell[i]]] = t
        fill[cell[i]] += 1
    nchunk = chunk_count(n)
    if nchunk == 1:
        return _cell_walk(0, n, x, y, r, kind, sid, rank, slot, L, periodic, skin, ncx, ncy, cell, first, member,
                          mrank, pi, pj, poff, 0, cap)
    # fixed chunks of consecutive ranks, whatever the thread count: each
    # walks its discs into its own share of a scratch list, and the shares are
    # joined in order, so the list is the one-chunk list bit for bit
    bounds = np.empty(nchunk + 1, np.int64)
    for c in range(nchunk + 1):
        bounds[c] = c * n // nchunk
    per_disc = cap // n + 1
    base = np.zeros(nchunk + 1, np.int64)
    for c in range(nchunk):
        base[c + 1] = base[c] + per_disc * (bounds[c + 1] - bounds[c]) + 16
    si = np.empty(base[nchunk], np.int64)
    sj = np.empty(base[nchunk], np.int64)
    soff = np.empty(base[nchunk])
    found = np.zeros(nchunk, np.int64)
    _walk_chunks(bounds, base, found, x, y, r, kind, sid, rank, slot, L, periodic, skin, ncx, ncy, cell, first,
                 member, mrank, si, sj, soff)
    total = 0
    need = 0
    for c in range(nchunk):
        total += found[c]
        if found[c] > base[c + 1] - base[c]:
            # this chunk outgrew its share: ask for a capacity whose shares hold it
            need = max(need, (found[c] // (bounds[c + 1] - bounds[c]) + 1) * n)
    if total > cap:
        return max(total, need)
    if need > 0:
        # the list fits but a chunk outgrew its share: walk it in one piece
        # (the same list) rather than fail a run that has room
        return _cell_walk(0, n, x, y, r, kind, sid, rank, slot, L, periodic, skin, ncx, ncy, cell, first, member,
                          mrank, pi, pj, poff, 0, cap)
    at = np.zeros(nchunk + 1, np.int64)  # where each chunk's share goes in the list
    for c in range(nchunk):
        at[c + 1] = at[c] + found[c]
    _join_chunks(at, base, si, sj, soff, pi, pj, poff)
    return total


@njit(cache=True, parallel=True)
def _join_chunks(at, base, si, sj, soff, pi, pj, poff):
    """Copy chunk c's share (si, sj, soff from base[c]) to the list's slots
    at[c]..at[c+1]-1, the chunks over threads (a copy: the same list on
    any thread count)."""
    for c in prange(at.shape[0] - 1):
        k = base[c]
        for q in range(at[c], at[c + 1]):
            pi[q] = si[k]
            pj[q] = sj[k]
            poff[q] = soff[k]
            k += 1


@njit(cache=True, parallel=True)
def _walk_chunks(bounds, base, found, x, y, r, kind, sid, rank, slot, L, periodic, skin, ncx, ncy, cell, first,
                 member, mrank, si, sj, soff):
    """:func:`_cell_walk` of each chunk c (ranks bounds[c]..bounds[c+1]-1) into
    si, sj, soff from base[c] on, at most base[c+1] - base[c] pairs; found[c]
    the count, the chunks over threads (prange)."""
    for c in prange(found.shape[0]):
        found[c] = _cell_walk(bounds[c], bounds[c + 1], x, y, r, kind, sid, rank, slot, L, periodic, skin, ncx,
                              ncy, cell, first, member, mrank, si, sj, soff, base[c], base[c + 1] - base[c])


@njit(cache=True)
def _cell_walk(begin, end, x, y, r, kind, sid, rank, slot, L, periodic, skin, ncx, ncy, cell, first, member,
               mrank, pi, pj, poff, base, cap):
    """The pairs of the discs of ranks begin..end-1 with discs of later rank,
    from the cell list of :func:`_build` (``cell`` (N,) each slot's cell,
    ``member[first[c]:first[c + 1]]`` the members of cell c in ascending
    rank, ``mrank`` their ranks, ``ncx`` x ``ncy`` cells; ``slot`` (N,) the
    slot of each rank, ``rank`` the rank of each slot; ``mrank``, ``slot``
    and ``rank`` are empty when every slot holds its own rank), written to
    pi, pj, poff from ``base`` on, at most ``cap`` of them.  Returns how many
    it found (which keeps counting past ``cap``)."""
    npairs = 0
    for t in range(begin, end):
        i = rank_of(slot, t)
        start = npairs
        b0 = cell[i] // ncx
        a0 = cell[i] - b0 * ncx
        row_i = kind[i] != 0
        xi = x[i]
        yi = y[i]
        ri = r[i]
        sid_i = sid[i]
        last = -1  # the rank of the last partner found, and whether they ascend
        ascending = True
        for ddy in range(-1, 2):
            b = b0 + ddy
            if b < 0 or b >= ncy:
                continue
            for ddx in range(-1, 2):
                a = a0 + ddx
                off = 0.0
                if periodic:
                    if a < 0:
                        a += ncx
                        off = -L
                    elif a >= ncx:
                        a -= ncx
                        off = L
                elif a < 0 or a >= ncx:
                    continue
                c = b * ncx + a
                # _try_pair written out: with the disc's values held, 2.3x faster.
                # A cell's members ascend in rank: walk down from its last and
                # stop at the first rank <= t (the segment is sorted below)
                for m in range(first[c + 1] - 1, first[c] - 1, -1):
                    j = member[m]
                    partner = j if mrank.shape[0] == 0 else mrank[m]
                    if partner <= t:
                        break
                    if row_i and kind[j] != 0:
                        continue
                    dx = xi - (x[j] + off)
                    dy = yi - y[j]
                    cut = ri + r[j] + skin
                    if dx * dx + dy * dy < cut * cut:
                        if npairs < cap:
                            _store_pair(pi, pj, poff, base + npairs, i, j, off, sid_i < sid[j])
                        npairs += 1
                        ascending = ascending and partner > last
                        last = partner
        # a segment found in the order of its partners' ranks (most of
        # them: 0 or 1 pairs) is sorted already; the sort's call cost about
        # 15% of the walk at 1e5 discs
        if npairs <= cap and not ascending:
            _sort_segment(pi, pj, poff, rank, base + start, base + npairs)
    return npairs



@njit(cache=True)
def _transfer(pairs: Pairs, nold: int, nnew: int, x: np.ndarray, y: np.ndarray, r: np.ndarray,
              rank: np.ndarray) -> None:
    """Carry contact history from the old list to the new (both sorted), by
    the engines' rule (docs/engines.md).

    ``x``, ``y`` (N,) the positions (m) the list is built at, ``r`` (N,) radii
    (m), ``rank`` (N,) the ranks both lists are sorted by (or empty:
    state.rank_of).  A pair that touched at the last force evaluation keeps its
    history; if it is apart at these positions its touch flag becomes
    TOUCH_OPEN_AT_BUILD and it loses the history if it is still apart at the
    next force evaluation (the engines' builds drop it at once).  A pair
    that did not touch but still holds a history (the ``liggghts`` law keeps
    it after opening) keeps it only if it touches again at these positions.
    Every other pair starts from zero.
    """
    _transfer_arrays(pairs.i, pairs.j, pairs.off, pairs.hist, pairs.touch, pairs.i_old, pairs.j_old, pairs.hist_old,
                     pairs.touch_old, nold, nnew, x, y, r, rank)


@njit(cache=True)
def _transfer_arrays(pi, pj, poff, hist, touch, i_old, j_old, hist_old, touch_old, nold, nnew, x, y, r, rank):
    """:func:`_transfer` on the arrays of ``Pairs`` (new list: pi, pj, poff,
    hist and touch written; old list: the ``*_old`` arrays and ``nold``).
    The arrays are unpacked once here: 1.7x faster than through the tuple.
    A cell of several chunks (state.chunk_count) transfers ranges of the new
    list on every thread: each pair's history depends on that pair alone,
    so the result does not depend on the split."""
    parts = chunk_count(x.shape[0])
    if parts == 1:
        _transfer_range(pi, pj, poff, hist, touch, i_old, j_old, hist_old, touch_old, nold, 0, nnew, x, y, r, rank)
    else:
        _transfer_parts(pi, pj, poff, hist, touch, i_old, j_old, hist_old, touch_old, nold, nnew, x, y, r, rank,
                        parts)


@njit(cache=True, parallel=True)
def _transfer_parts(pi, pj, poff, hist, touch, i_old, j_old, hist_old, touch_old, nold, nnew, x, y, r, rank, parts):
    """:func:`_transfer_range` of ``parts`` equal ranges of the new list, over threads (prange)."""
    for c in prange(parts):
        _transfer_range(pi, pj, poff, hist, touch, i_old, j_old, hist_old, touch_old, nold,
                        c * nnew // parts, (c + 1) * nnew // parts, x, y, r, rank)


@njit(cache=True, _nrt=False)
def _transfer_range(pi, pj, poff, hist, touch, i_old, j_old, hist_old, touch_old, nold, q0, q1, x, y, r, rank):
    """The history of new pairs q0..q1-1 (arguments of :func:`_transfer_arrays`):
    both lists are sorted by (smaller rank, larger rank), so a merge from the
    first old pair not below new pair q0 (found by bisection) meets every
    old pair of these new ones."""
    if q0 >= q1:
        return
    lo0 = min(rank_of(rank, pi[q0]), rank_of(rank, pj[q0]))
    hi0 = max(rank_of(rank, pi[q0]), rank_of(rank, pj[q0]))
    a = 0
    b = nold
    while a < b:
        mid = (a + b) // 2
        mlo = min(rank_of(rank, i_old[mid]), rank_of(rank, j_old[mid]))
        if mlo < lo0 or (mlo == lo0 and max(rank_of(rank, i_old[mid]), rank_of(rank, j_old[mid])) < hi0):
            a = mid + 1
        else:
            b = mid
    k = a
    klo = min(rank_of(rank, i_old[k]), rank_of(rank, j_old[k])) if k < nold else 0
    khi = max(rank_of(rank, i_old[k]), rank_of(rank, j_old[k])) if k < nold else 0
    for q in range(q0, q1):
        iq = pi[q]
        jq = pj[q]
        lo = min(rank_of(rank, iq), rank_of(rank, jq))
        hi = max(rank_of(rank, iq), rank_of(rank, jq))
        # a pair of discs is always oriented alike in both lists
        while k < nold and (klo < lo or (klo == lo and khi < hi)):
            k += 1
            if k < nold:
                klo = min(rank_of(rank, i_old[k]), rank_of(rank, j_old[k]))
                khi = max(rank_of(rank, i_old[k]), rank_of(rank, j_old[k]))
        h0 = 0.0
        h1 = 0.0
        status = 0
        if k < nold and klo == lo and khi == hi:
            old0 = hist_old[k, 0]
            old1 = hist_old[k, 1]
            was = touch_old[k]
            if was != 0 or old0 != 0.0 or old1 != 0.0:
                dx = x[iq] - (x[jq] + poff[q])
                dy = y[iq] - y[jq]
                radsum = r[iq] + r[jq]
                touching = dx * dx + dy * dy < radsum * radsum
                if was != 0:
                    h0 = old0
                    h1 = old1
                    status = 1 if touching else TOUCH_OPEN_AT_BUILD
                elif touching:
                    # a stale history (liggghts law) resumes only if touching again
                    h0 = old0
                    h1 = old1
                    status = 1
        hist[q, 0] = h0
        hist[q, 1] = h1
        touch[q] = status


@njit(cache=True)
def _rebuild(state: State, pairs: Pairs, L: float, skin: float) -> int:
    """Wrap, rebuild the list at the current positions and transfer history.

    Returns the number of pairs; a value above the capacity means the list
    overflowed and is unusable.
    """
    nold = pairs.n[0]
    threaded = chunk_count(state.x.shape[0]) > 1
    if threaded:
        _keep_old_parallel(pairs.i, pairs.j, pairs.hist, pairs.touch, pairs.i_old, pairs.j_old, pairs.hist_old,
                           pairs.touch_old, nold)
    else:
        _keep_old(pairs.i, pairs.j, pairs.hist, pairs.touch, pairs.i_old, pairs.j_old, pairs.hist_old, pairs.touch_old,
                  nold)
    _wrap(state, L)
    _set_slots(state.rank, pairs.slot, pairs.ordered)
    keys = ranks(state, pairs)
    npairs = _build(state.x, state.y, state.r, state.kind, state.sid, keys, L, skin, pairs.i, pairs.j, pairs.off)
    if npairs > pairs.i.shape[0]:
        # overflow: the list is now unusable; the caller stops the run (a
        # jump past the capacity between two rebuilds only happens in a
        # blow-up, since lists are grown early at NEIGHBOUR_FILL)
        return npairs
    _transfer(pairs, nold, npairs, state.x, state.y, state.r, keys)
    pairs.n[0] = npairs
    if threaded:
        _mark_parallel(state.x, state.y, pairs.xref, pairs.yref)
    else:
        _mark(state.x, state.y, pairs.xref, pairs.yref)
    pairs.nbuild[0] += 1
    return npairs


@njit(cache=True, _nrt=False)
def _set_slots(rank, slot, ordered):
    """``slot`` (N,) = the slot of each rank (the inverse of ``rank`` (N,),
    State.rank), ``ordered[0]`` = 1 when every slot holds its own rank."""
    same = 1
    for q in range(rank.shape[0]):
        slot[rank[q]] = q
        if rank[q] != q:
            same = 0
    ordered[0] = same


@njit(cache=True, inline="always")
def _keep_one(i, j, hist, touch, i_old, j_old, hist_old, touch_old, k):
    i_old[k] = i[k]
    j_old[k] = j[k]
    hist_old[k, 0] = hist[k, 0]
    hist_old[k, 1] = hist[k, 1]
    touch_old[k] = touch[k]


@njit(cache=True, _nrt=False)
def _keep_old(i, j, hist, touch, i_old, j_old, hist_old, touch_old, nold):
    """Copy the first ``nold`` pairs of the list (slots, history, touch) to the old list."""
    for k in range(nold):
        _keep_one(i, j, hist, touch, i_old, j_old, hist_old, touch_old, k)


@njit(cache=True, parallel=True)
def _keep_old_parallel(i, j, hist, touch, i_old, j_old, hist_old, touch_old, nold):
    """:func:`_keep_old` over threads (a copy: the same on any thread count)."""
    for k in prange(nold):
        _keep_one(i, j, hist, touch, i_old, j_old, hist_old, touch_old, k)


@njit(cache=True, _nrt=False)
def _mark(x, y, xref, yref):
    """The positions of this build, from which the next check measures (m)."""
    for q in range(x.shape[0]):
        xref[q] = x[q]
        yref[q] = y[q]


@njit(cache=True, parallel=True)
def _mark_parallel(x, y, xref, yref):
    """:func:`_mark` over threads."""
    for q in prange(x.shape[0]):
        xref[q] = x[q]
        yref[q] = y[q]


@njit(cache=True)
def _needs_rebuild(x, y, xref, yref, skin: float) -> bool:
    """True when some disc moved more than skin/2 since the last build
    (x, y, xref, yref (N,) m; skin m); a cell of several chunks checks
    them on every thread (a yes or no: the same on any thread count)."""
    lim = 0.25 * skin * skin
    n = x.shape[0]
    if chunk_count(n) > 1:
        return _moved_parallel(x, y, xref, yref, lim) > 0
    return _moved(x, y, xref, yref, lim, 0, n)


@njit(cache=True, _nrt=False)
def _moved(x, y, xref, yref, lim, q0, q1) -> bool:
    """Some disc of q0..q1-1 moved by more than sqrt(lim) since the last build."""
    for q in range(q0, q1):
        dx = x[q] - xref[q]
        dy = y[q] - yref[q]
        if dx * dx + dy * dy > lim:
            return True
    return False


@njit(cache=True, parallel=True)
def _moved_parallel(x, y, xref, yref, lim) -> int:
    """How many of BUILD_CHUNKS equal ranges hold a disc that moved by more than sqrt(lim)."""
    n = x.shape[0]
    parts = BUILD_CHUNKS
    moved = np.zeros(parts, np.int64)
    for c in prange(parts):
        if _moved(x, y, xref, yref, lim, c * n // parts, (c + 1) * n // parts):
            moved[c] = 1
    return moved.sum()


def memory_order(x, y, r, L: float) -> np.ndarray:
    """The order the discs are stored in while a run steps (docs/architecture.md,
    "Memory order").

    Horizontal strips one largest diameter high, bottom to top; within a
    strip by x (wrapped into [0, L) when periodic), then by y.  Contact
    partners then lie within three strips of each other in memory, and shear
    keeps it so: it reorders discs along x, across strips only by diffusion.
    The order is a function of the positions alone.

    Parameters: x, y, r (N,) positions and radii (m); L period (m, 0 free).
    Returns ``order`` (N,) int64: memory slot q holds the scene's disc order[q].
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if len(x) == 0:
        return np.zeros(0, np.int64)
    xw = np.mod(x, L) if L > 0 else x
    strip = np.floor((y - y.min()) / (2.0 * float(np.max(r)))).astype(np.int64)
    return np.lexsort((y, xw, strip)).astype(np.int64)


def pairs_within(x, y, r, wall, L: float, skin: float = 0.0):
    """All pairs closer than r_i + r_j + skin (boundary-boundary excluded).

    A thin wrapper for set-up code and tests: wraps copies of the positions,
    returns (i, j, off) arrays sorted by (i, j).
    """
    x = np.array(x, dtype=np.float64)
    if L > 0:
        x = np.mod(x, L)
        x[x >= L] -= L
    y = np.ascontiguousarray(y, dtype=np.float64)
    r = np.ascontiguousarray(r, dtype=np.float64)
    kind = np.ascontiguousarray(wall, dtype=np.int64)
    cap = max(16, 8 * len(x))
    while True:
        pi = np.zeros(cap, np.int64)
        pj = np.zeros(cap, np.int64)
        off = np.zeros(cap)
        index = np.arange(len(x), dtype=np.int64)
        n = _build(x, y, r, kind, index, index[:0], float(L), float(skin), pi, pj, off)
        if n <= cap:
            return pi[:n], pj[:n], off[:n]
        cap = 2 * n


def max_overlap(x, y, r, wall, L: float):
    """Largest overlap r_i + r_j - |x_i - x_j| (m) over all pairs (boundary-boundary
    excluded) and the pair (i, j) that has it; (0.0, -1, -1) when none overlap."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    r = np.asarray(r, dtype=np.float64)
    pi, pj, off = pairs_within(x, y, r, wall, L, 0.0)
    if len(pi) == 0:
        return 0.0, -1, -1
    xw = np.mod(x, L) if L > 0 else x
    dist = np.hypot(xw[pi] - xw[pj] - off, y[pi] - y[pj])
    ovl = r[pi] + r[pj] - dist
    k = int(np.argmax(ovl))
    return float(ovl[k]), int(pi[k]), int(pj[k])
