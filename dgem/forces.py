"""Pair loop: contact forces on every disc from the pair list and a contact law.

Shared by both integrators; the law arrives as its compiled code
(contact.Law.code) and the callers pass it through without reading it.  Also reduces, in the same pass, what the
observables and the energy ledger need, into ``sums`` (a record of state.SUMS).
"""
from __future__ import annotations

import math

from numba import njit, prange

from .contact import Overlap, Relative, Spring, _contact, _released_energy, _tangent
from .state import (TOUCH_OPEN_AT_BUILD, Forces, History, Linearisation, Motion, PairOptions, Span, chunk_count,
                    rank_of, ranks)


# The two calls of the pair loop that the integrators make.  They build the
# loop's structs in functions compiled without reference counting
# (_nrt=False, docs/architecture.md): built in a counted function, a tuple
# of arrays costs a count up and down per array on every force evaluation.


@njit(cache=True, _nrt=False)
def _state_forces(state, pairs, work, law, law_params, dt, update, sums):
    """:func:`_pair_forces` at the state's own velocities (as dashpot and
    increment velocities), the history updated in place when ``update``, no
    force scale, no linearisation: Verlet's force evaluation and every
    integrator's set-up one.  ``work`` the integrator's state.Work, ``sums``
    a record of state.SUMS, the reductions."""
    motion = Motion(state.vx, state.vy, state.w)
    history = History(pairs.hist, pairs.touch)
    _pair_forces(law, law_params, state, pairs, motion, motion, history, history,
                 Forces(state.fx, state.fy, state.tq, work.fscale, sums), PairOptions(dt, update, False, False),
                 Linearisation(work.mask, work.tan, work.tk, work.ntan, 0.0), work.chunks)


@njit(cache=True, _nrt=False)
def _trial_forces(state, pairs, work, law, law_params, dt, masked, cv, sums):
    """:func:`_pair_forces` of an implicit step's trial: the dashpots at the
    state's velocities, the springs advanced by the increment velocities
    ``work.bx, by, bw`` from the committed history ``pairs.hist, touch`` into
    ``work.hist, touch``, with the force scale, and the linearisation when
    ``work.tan`` has rows (``masked``, ``cv`` as PairOptions.masked and
    Linearisation.cv)."""
    _pair_forces(law, law_params, state, pairs, Motion(state.vx, state.vy, state.w),
                 Motion(work.bx, work.by, work.bw), History(pairs.hist, pairs.touch), History(work.hist, work.touch),
                 Forces(state.fx, state.fy, state.tq, work.fscale, sums), PairOptions(dt, True, True, masked),
                 Linearisation(work.mask, work.tan, work.tk, work.ntan, cv), work.chunks)


@njit(cache=True, _nrt=False)
def _pair_forces(law, law_params, state, pairs, motion, increment, start, end, out, options, linear, chunks):
    """Contact forces and torques of all pairs.

    Parameters
    ----------
    law : (kernel, stale_history) of a contact.Law (its ``code``); law_params : (5,)
        law parameters (contact.law_params).
    state : State; reads its positions and radii (m), ``kind`` and ``rank``.
    pairs : Pairs; its first ``n[0]`` pairs, in their order (sorted by the
        smaller rank: the chunks below rely on it).
    motion, increment : Motion, the dashpot and the increment velocities
        (contact.py).
    start, end : History at the start of the step and where the new one goes
        (may hold the same arrays).
    out : Forces, overwritten (``fscale`` only when ``options.need_scale``).
    options : PairOptions.
    linear : Linearisation; when ``linear.tan`` has rows each touching
        contact's linearisation (contact._tangent, plus fn / d and ft / d for
        the rotation of n, ft ld / r for the levers) goes to a row of it.
    chunks : the chunks' scratch (state.Chunks, state.make_chunks for N
        discs and the list's capacity).

    Order of the sums (docs/architecture.md, "Threads"): the discs fall into
    the neighbour build's fixed chunks of ranks (config.BUILD_CHUNKS);
    chunk c takes the pairs whose smaller rank is in it, in list order, and
    adds their forces to its own discs at once; a force on a disc of a later
    chunk waits in a spill list, added after every chunk is done, in chunk
    order, and each chunk's reductions are added in chunk order.  So the
    result depends neither on how many threads run the chunks (in parallel)
    nor on which slots hold the discs: every sum runs in an order of ranks.
    Chunk c's linearisation rows are ``linear.tan[first[c]:first[c] +
    rows[c]]`` (chunks.first, chunks.rows; :func:`dgem.state.tangent_rows`),
    read chunk after chunk: the pairs' order.
    """
    n = state.x.shape[0]
    npairs = pairs.n[0]
    fx, fy, tq, fscale, sums = out
    for q in range(n):
        fx[q] = 0.0
        fy[q] = 0.0
        tq[q] = 0.0
    if options.need_scale:
        for q in range(n):
            fscale[q] = 0.0
    _clear_sums(sums)
    need_tangent = linear.tan.shape[0] > 0
    nchunk = chunk_count(n)
    if nchunk == 1:
        nt, _ = _pair_range(law, law_params, state, pairs, motion, increment, start, end, out, options, linear,
                            Span(0, npairs, 0, n, 0, 0), chunks)  # one chunk: no spill
        if need_tangent:
            linear.ntan[0] = nt
            chunks.first[0] = 0
            chunks.first[1] = npairs
            chunks.bounds[0] = 0
            chunks.bounds[1] = n
            chunks.rows[0] = nt
        return
    rank = ranks(state, pairs)
    bounds = chunks.bounds
    for c in range(nchunk + 1):
        bounds[c] = c * n // nchunk
    # each chunk's pairs: the list ascends in its smaller rank
    first = chunks.first
    for c in range(nchunk + 1):
        lo = 0
        hi = npairs
        while lo < hi:
            mid = (lo + hi) // 2
            if min(rank_of(rank, pairs.i[mid]), rank_of(rank, pairs.j[mid])) < bounds[c]:
                lo = mid + 1
            else:
                hi = mid
        first[c] = lo
    chunk_sums = chunks.sums
    for c in range(nchunk):
        _clear_sums(chunk_sums[c])
    spilled = chunks.spilled
    if need_tangent and chunks.threads[0] <= 1:
        # the Newton solver on one thread: the chunks in one loop (the same bits, no parallel loop's start)
        for c in range(nchunk):
            got = _pair_range(law, law_params, state, pairs, motion, increment, start, end,
                              Forces(fx, fy, tq, fscale, chunk_sums[c]), options, linear,
                              Span(first[c], first[c + 1], bounds[c], bounds[c + 1], first[c], first[c]), chunks)
            chunks.rows[c] = got[0] - first[c]
            spilled[c] = got[1]
    else:
        _pair_chunks(law, law_params, state, pairs, motion, increment, start, end, out, options, linear, chunks)
    if need_tangent:
        nt = 0
        for c in range(nchunk):
            nt += chunks.rows[c]
        linear.ntan[0] = nt
    spill = chunks.spill  # a chunk's entries from its first pair's index on
    spill_to = chunks.to
    for c in range(nchunk):
        for m in range(first[c], first[c] + spilled[c]):
            q = spill_to[m]
            fx[q] += spill[m, 0]
            fy[q] += spill[m, 1]
            tq[q] += spill[m, 2]
            if options.need_scale:
                fscale[q] += spill[m, 3]
        _add_sums(sums, chunk_sums[c])


@njit(cache=True, parallel=True)
def _pair_chunks(law, law_params, state, pairs, motion, increment, start, end, out, options, linear, chunks):
    """:func:`_pair_range` of each chunk c (pairs chunks.first[c]..first[c+1]-1,
    discs of ranks chunks.bounds[c]..bounds[c+1]-1), its reductions into
    chunks.sums[c], its spill count into chunks.spilled[c] and, when
    linearisations are written, its rows into ``linear.tan`` from row
    chunks.first[c] on (a chunk has at most one row per pair) and their count
    into chunks.rows[c]; the chunks over threads (prange); the arguments as
    :func:`_pair_forces`'s."""
    # The arrays the loop writes are read out of their structs first: with
    # ``chunks.spilled[c] = ...`` inside the prange (numba 0.68) the run's bits
    # changed from step 2 on, and with the process's environment.
    first = chunks.first
    bounds = chunks.bounds
    chunk_sums = chunks.sums
    spilled = chunks.spilled
    rows = chunks.rows
    fx, fy, tq, fscale = out.fx, out.fy, out.tq, out.fscale
    for c in prange(chunk_count(state.x.shape[0])):
        got = _pair_range(law, law_params, state, pairs, motion, increment, start, end,
                          Forces(fx, fy, tq, fscale, chunk_sums[c]), options, linear,
                          Span(first[c], first[c + 1], bounds[c], bounds[c + 1], first[c], first[c]), chunks)
        rows[c] = got[0] - first[c]
        spilled[c] = got[1]


@njit(cache=True, _nrt=False)
def _pair_range(law, law_params, state, pairs, motion, increment, start, end, out, options, linear, span, chunks):
    """The pairs of ``span`` (state.Span) of :func:`_pair_forces` (the other
    arguments as there): forces on the discs of ranks span.own0..own1-1
    added at once, on any other disc written to ``chunks.spill[m] = (fx, fy,
    tq, |f|)``, ``chunks.to[m]`` = the disc, from m = span.spill0 on;
    reductions added to ``out.sums``; linearisations from row span.row0 on.
    Returns (rows of ``linear.tan`` now used, entries spilled)."""
    kernel = law[0]
    stale = law[1] != 0
    # loose names for the arrays of the hot loop (the structs' fields, unchanged)
    x, y, r, kind = state.x, state.y, state.r, state.kind
    rank = ranks(state, pairs)
    pi, pj, poff = pairs.i, pairs.j, pairs.off
    vx, vy, w = motion
    bx, by, bw = increment
    hist_in, touch_in = start
    hist_out, touch_out = end
    fx, fy, tq, fscale, sums = out
    dt, update, need_scale, masked = options
    mask, tan, tk = linear.mask, linear.tan, linear.tk
    cv = linear.cv
    need_tangent = tan.shape[0] > 0
    spill, spill_to = chunks.spill, chunks.to
    own0, own1 = span.own0, span.own1
    nt = span.row0
    m = span.spill0
    vxy = 0.0  # the contact virial, in a register: added to sums.virial_xy once, after the loop
    for k in range(span.k0, span.k1):
        i = pi[k]
        j = pj[k]
        dx = x[i] - (x[j] + poff[k])
        dy = y[i] - y[j]
        rsq = dx * dx + dy * dy
        radsum = r[i] + r[j]
        if rsq >= radsum * radsum or (masked and mask[k] != 0):
            touched = touch_in[k]  # read before touch_out, which may be the same array
            if touched != 0 and update:
                # a contact that just opened
                sums.friction += _released_energy(kernel, law_params, hist_in[k, 0], hist_in[k, 1])
            touch_out[k] = 0
            if stale and touched != TOUCH_OPEN_AT_BUILD:
                hist_out[k, 0] = hist_in[k, 0]
                hist_out[k, 1] = hist_in[k, 1]
            else:
                hist_out[k, 0] = 0.0
                hist_out[k, 1] = 0.0
            continue
        dist = math.sqrt(rsq)
        rinv = 1.0 / dist
        nx = dx * rinv
        ny = dy * rinv
        delta = radsum - dist
        h0 = hist_in[k, 0]
        h1 = hist_in[k, 1]
        if touch_in[k] == 0:
            if not stale:
                # a new contact starts from zero history
                h0 = 0.0
                h1 = 0.0
            elif h0 != 0.0 or h1 != 0.0:
                sums.stale += 1.0
        pair = Overlap(nx, ny, dx, dy, rinv, delta, r[i], r[j])
        force = _contact(kernel, law_params, pair, Relative(vx[i] - vx[j], vy[i] - vy[j], w[i], w[j]),
                         Relative(bx[i] - bx[j], by[i] - by[j], bw[i], bw[j]), Spring(h0, h1), dt, update)
        fn = force.fn
        ti = force.ti
        tj = force.tj
        hist_out[k, 0] = force.spring.h0
        hist_out[k, 1] = force.spring.h1
        touch_out[k] = 1
        if need_tangent:
            ft = nx * force.fty - ny * force.ftx  # along t = (-n_y, n_x)
            stiff = _tangent(kernel, law_params, pair, force, ft, cv)
            tk[nt] = k
            row = tan[nt]
            row.nx = nx
            row.ny = ny
            row.knn = stiff.knn
            row.ktt = stiff.ktt
            row.ktn = stiff.ktn
            row.si = stiff.si
            row.sj = stiff.sj
            row.ti = stiff.ti
            row.tj = stiff.tj
            row.fnd = fn * rinv
            row.ftd = ft * rinv
            row.li = ft * stiff.ld / r[i]  # the levers' change with the overlap
            row.lj = ft * stiff.ld / r[j]
            nt += 1
        fxk = fn * nx + force.ftx
        fyk = fn * ny + force.fty
        fm = math.sqrt(fxk * fxk + fyk * fyk) if need_scale else 0.0
        if own0 <= rank_of(rank, i) < own1:
            fx[i] += fxk
            fy[i] += fyk
            tq[i] += ti
            if need_scale:
                fscale[i] += fm
        else:
            spill_to[m] = i
            spill[m, 0] = fxk
            spill[m, 1] = fyk
            spill[m, 2] = ti
            spill[m, 3] = fm
            m += 1
        if own0 <= rank_of(rank, j) < own1:
            fx[j] -= fxk
            fy[j] -= fyk
            tq[j] += tj
            if need_scale:
                fscale[j] += fm
        else:
            spill_to[m] = j
            spill[m, 0] = -fxk
            spill[m, 1] = -fyk
            spill[m, 2] = tj
            spill[m, 3] = fm
            m += 1
        sums.elastic += force.u
        sums.viscous_power += force.pv
        sums.friction += force.ddf
        sums.contacts += 1.0
        vxy += dy * fxk  # the contact part of the volume-averaged stress (observables.py)
        ovl = delta / min(r[i], r[j])
        if ovl > sums.overlap_max:
            sums.overlap_max = ovl
        ki = kind[i]
        kj = kind[j]
        if ki == 0 and kj == 0:
            sums.interior_contacts += 1.0
        elif kj != 0:
            # j is a boundary disc, i interior: force on i by the row
            _row_force(sums, kj, fxk, fyk, vx[j], vy[j])
        else:
            _row_force(sums, ki, -fxk, -fyk, vx[i], vy[i])
    sums.virial_xy += vxy
    return nt, m - span.spill0


@njit(cache=True, _nrt=False)
def _row_force(sums, row, fxi, fyi, vxb, vyb):
    if row > 0:
        sums.fxu += fxi
        sums.fyu += fyi
    else:
        sums.fxl += fxi
        sums.fyl += fyi
    sums.row_power += fxi * vxb + fyi * vyb


@njit(cache=True, _nrt=False)
def _clear_sums(sums):
    """Zero a record of state.SUMS."""
    sums.elastic = 0.0
    sums.viscous_power = 0.0
    sums.friction = 0.0
    sums.contacts = 0.0
    sums.overlap_max = 0.0
    sums.fxu = 0.0
    sums.fyu = 0.0
    sums.fxl = 0.0
    sums.fyl = 0.0
    sums.row_power = 0.0
    sums.interior_contacts = 0.0
    sums.stale = 0.0
    sums.virial_xy = 0.0


@njit(cache=True, _nrt=False)
def _add_sums(sums, part):
    """Add a chunk's record of state.SUMS into ``sums`` (the largest
    overlap is a maximum)."""
    sums.elastic += part.elastic
    sums.viscous_power += part.viscous_power
    sums.friction += part.friction
    sums.contacts += part.contacts
    sums.overlap_max = max(sums.overlap_max, part.overlap_max)
    sums.fxu += part.fxu
    sums.fyu += part.fyu
    sums.fxl += part.fxl
    sums.fyl += part.fyl
    sums.row_power += part.row_power
    sums.interior_contacts += part.interior_contacts
    sums.stale += part.stale
    sums.virial_xy += part.virial_xy
