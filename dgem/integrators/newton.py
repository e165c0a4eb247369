"""The DGEM step solved by Newton-Krylov (docs/dgem-step.md, the Newton solver).

The discrete equations are the paper's (eqs. 26-37): the same predictor,
the same contact law with the springs advanced by the step's increment and
the dashpots on the end velocity, the same residual; only the way the
increment is found differs from eq. 38.  The scheme is the Newmark family
with HHT-alpha weighting: with the step's increment ``dX``,

    A = (dX - dt V0) / (beta dt^2) - (1 / (2 beta) - 1) A0
    V = V0 + dt ((1 - gamma) A0 + gamma A)
    R = (1 + alpha) F(X0 + dX, V) - alpha F0 - M A = 0

(``beta = 1/6, gamma = 1/2, alpha = 0``: the paper's linear-acceleration
step, eqs. 30-31 and 36; ``beta = 1/4``: average acceleration; HHT:
``beta = (1 - alpha)^2 / 4, gamma = 1/2 - alpha``, ``alpha`` in [-1/3, 0]).

Each Newton iteration linearises every touching contact (contact._tangent:
normal spring and dashpot, stick spring and dashpot or the sliding contact's
Coulomb slope, and the rotation of the normal), and solves

    (M / (beta dt^2) + (1 + alpha) K) d = R

for the correction ``d`` by GMRES, right-preconditioned with the inverse of
each disc's 3x3 diagonal block, to a relative residual ``eta``, halves a
correction that raised the residual's norm without changing any contact's
open/closed status (at most NEWTON_BACKTRACKS times), and shifts
the translational correction uniformly so that it balances the summed
residual exactly (momentum is then conserved to round-off, as by the
fixed point).  Unknowns are ``(x, y, r theta)`` per disc, so every residual
row is a force (N).

Contact status: a pair whose touching status changes back within the step
(closed, open, closed again, or the reverse) has no consistent status
there: the linear dashpot's force jumps at first touch, and the step's
equation may then have no root.  It is frozen open for the rest of the step
(it starts to act at the next step) and counted; like any contact that
opens, it loses its tangential history (except under the stale-history
law) and its spring energy is booked as released.  A pair whose status
changed once between iterates and that the next correction would change
back is frozen at once (a heuristic: the linearised step predicts the status
going back).  Statuses are compared between iterates, from the predictor's
evaluation on.

Stopping: each disc's largest residual component within ``tol`` times that
disc's load (its sum of contact force magnitudes plus its inertial force
``M A``), plus a round-off floor (the inertial terms that the acceleration's
formula cancels, which grow as 1/dt, and the contact stiffness times the
positions' spacing); or, with ``global_test``,
the fixed-point solver's global test.  A step that reaches ``max_iter`` force
evaluations is committed and counted as unconverged.
"""
from __future__ import annotations

import math

from numba import njit, prange

from ..config import BUILD_CHUNKS, DGEM_ROUNDOFF, NEWTON_BACKTRACKS
from ..forces import _trial_forces
from ..state import Pairs, State, StepParams, Work, chunk_count, rank_of, ranks
from .picard import _begin
from .status import NO_SOLVER_ARRAYS, OK, OVERFLOW


@njit(cache=True, _nrt=False)
def _response(tan, c, ux, uy, ai, aj):
    """Change of contact ``c``'s force on disc i for a relative translation
    (ux, uy) (m) of i against j and arc increments ai, aj (m) of both discs:
    returns (dfx, dfy, dti, dtj) N, the force on i (j gets -dfx, -dfy) and
    the changes of both torques divided by the radius (``tan`` (C,)
    records of state.TANGENT)."""
    row = tan[c]
    nx = row.nx
    ny = row.ny
    tx = -ny
    ty = nx
    un = nx * ux + ny * uy
    ut = tx * ux + ty * uy
    s = ut - (row.si * ai + row.sj * aj)
    dfn = -row.knn * un
    dft = -row.ktt * s - row.ktn * un
    an = dfn - row.ftd * ut  # the tangential force turns with n
    at = dft + row.fnd * ut  # ... and so does the normal force
    return (nx * an + tx * at, ny * an + ty * at, -row.ti * dft + row.li * un,
            -row.tj * dft + row.lj * un)


@njit(cache=True, _nrt=False)
def _disc_stiffness(state: State, pairs: Pairs, work: Work):
    """``work.kdisc`` = each disc's summed contact stiffness ``knn + ktt + |ktn|``
    (N/m) of the last evaluation."""
    for q in range(state.x.shape[0]):
        work.kdisc[q] = 0.0
    chunks = work.chunks
    for part in range(chunk_count(state.x.shape[0])):  # the rows in the pairs' order (forces._pair_forces)
        for c in range(chunks.first[part], chunks.first[part] + chunks.rows[part]):
            k = work.tk[c]
            row = work.tan[c]
            kc = row.knn + row.ktt + abs(row.ktn)
            work.kdisc[pairs.i[k]] += kc
            work.kdisc[pairs.j[k]] += kc


@njit(cache=True, _nrt=False)
def _mass_term(state: State, work: Work, ca):
    """``work.mdiag`` = the step matrix's mass term ``diag(m, m, I / r^2) ca``
    (N/m) over the 3N unknowns, 1 for the rows; ``ca = 1 / (beta dt^2)``."""
    for q in range(state.x.shape[0]):
        if state.kind[q] == 0:
            mt = state.m[q] * ca
            work.mdiag[3 * q] = mt
            work.mdiag[3 * q + 1] = mt
            work.mdiag[3 * q + 2] = state.inertia[q] / (state.r[q] * state.r[q]) * ca
        else:
            work.mdiag[3 * q] = 1.0
            work.mdiag[3 * q + 1] = 1.0
            work.mdiag[3 * q + 2] = 1.0


@njit(cache=True, _nrt=False, inline="always")
def _row_product(state: State, pairs: Pairs, tan, tk, kscale, v, c):
    """Linearisation row ``c`` (of Work.tan, Work.tk)'s part of :func:`_matvec`:
    its discs i and j, whether each is free (a boundary disc's rows are the
    identity), and ``kscale`` times the change of the force on i (x, y; N)
    and of both torques over the radius (N) for the unknowns ``v``."""
    k = tk[c]
    i = pairs.i[k]
    j = pairs.j[k]
    fi = state.kind[i] == 0
    fj = state.kind[j] == 0
    ux = 0.0
    uy = 0.0
    ai = 0.0
    aj = 0.0
    if fi:
        ux += v[3 * i]
        uy += v[3 * i + 1]
        ai = v[3 * i + 2]
    if fj:
        ux -= v[3 * j]
        uy -= v[3 * j + 1]
        aj = v[3 * j + 2]
    gx, gy, gi, gj = _response(tan, c, ux, uy, ai, aj)
    return i, j, fi, fj, kscale * gx, kscale * gy, kscale * gi, kscale * gj


@njit(cache=True, _nrt=False)
def _matvec(state: State, pairs: Pairs, work: Work, kscale, v, out):
    """``out = (work.mdiag + kscale K) v`` over the 3N unknowns (x, y, r theta
    per disc; rows: identity), K the contact stiffness of the last
    evaluation's linearisation (N/m).

    Each disc's entries take the mass term, then its rows' products in the
    rows' order (the pairs' order).  On several threads, in a cell of
    several chunks (:func:`_matvec_chunks`), in that same order: the same
    bits on any thread count."""
    chunks = work.chunks
    nchunk = chunk_count(state.x.shape[0])
    if nchunk > 1 and chunks.threads[0] > 1:
        _matvec_chunks(state, pairs, chunks, work.tan, work.tk, work.mdiag, kscale, v, out)
        return
    md = work.mdiag
    for a in range(v.shape[0]):
        out[a] = md[a] * v[a]
    for part in range(nchunk):
        for c in range(chunks.first[part], chunks.first[part] + chunks.rows[part]):
            i, j, fi, fj, gx, gy, gi, gj = _row_product(state, pairs, work.tan, work.tk, kscale, v, c)
            if fi:
                out[3 * i] -= gx
                out[3 * i + 1] -= gy
                out[3 * i + 2] -= gi
            if fj:
                out[3 * j] += gx
                out[3 * j + 1] += gy
                out[3 * j + 2] -= gj


@njit(cache=True, _nrt=False)
def _matvec_part(state: State, pairs: Pairs, chunks, tan, tk, mdiag, kscale, v, out, part, own):
    """Chunk ``part``'s share of :func:`_matvec_chunks`.  ``own`` False: the
    mass term of its own discs (ranks bounds[part]..bounds[part+1]-1), and
    its rows' products on later chunks' discs written to the spill list from
    entry first[part] on (chunks.spill columns 0-2, chunks.to), their count
    to chunks.spilled[part]; ``own`` True: its rows' products on its own
    discs, added in the rows' order.  (The smaller rank of a row's pair is
    always the chunk's own: at most one spill per row.)  Work's fields come
    loose: a parallel loop takes no struct that holds another."""
    own0 = chunks.bounds[part]
    own1 = chunks.bounds[part + 1]
    rank = ranks(state, pairs)
    first = chunks.first[part]
    if not own:
        if pairs.ordered[0] != 0:  # rank = slot: the own discs' entries in one run
            for a in range(3 * own0, 3 * own1):
                out[a] = mdiag[a] * v[a]
        else:
            for t in range(own0, own1):
                q = pairs.slot[t]
                out[3 * q] = mdiag[3 * q] * v[3 * q]
                out[3 * q + 1] = mdiag[3 * q + 1] * v[3 * q + 1]
                out[3 * q + 2] = mdiag[3 * q + 2] * v[3 * q + 2]
    spill = chunks.spill
    spill_to = chunks.to
    m = first
    for c in range(first, first + chunks.rows[part]):
        k = tk[c]
        mine_i = rank_of(rank, pairs.i[k]) < own1
        mine_j = rank_of(rank, pairs.j[k]) < own1
        if not own and mine_i and mine_j:
            continue
        i, j, fi, fj, gx, gy, gi, gj = _row_product(state, pairs, tan, tk, kscale, v, c)
        if fi and mine_i == own:
            if own:
                out[3 * i] -= gx
                out[3 * i + 1] -= gy
                out[3 * i + 2] -= gi
            else:
                spill_to[m] = i
                spill[m, 0] = -gx
                spill[m, 1] = -gy
                spill[m, 2] = -gi
                m += 1
        if fj and mine_j == own:
            if own:
                out[3 * j] += gx
                out[3 * j + 1] += gy
                out[3 * j + 2] -= gj
            else:
                spill_to[m] = j
                spill[m, 0] = gx
                spill[m, 1] = gy
                spill[m, 2] = -gj
                m += 1
    return m - first


@njit(cache=True, parallel=True)
def _matvec_chunks(state: State, pairs: Pairs, chunks, tan, tk, mdiag, kscale, v, out):
    """:func:`_matvec` over threads, in three passes that keep its order of
    sums: each chunk's mass terms and products on later chunks' discs
    (spilled; few: the pairs across a chunk's edge), then the spilled ones
    added in chunk order, then each chunk's products on its own discs.  A
    disc of chunk c thus takes its mass term, the rows of earlier chunks
    and then those of its own, each in the rows' order, as in one loop."""
    spilled = chunks.spilled  # read out of its struct first (as forces._pair_chunks)
    nchunk = chunk_count(state.x.shape[0])
    for part in prange(nchunk):
        spilled[part] = _matvec_part(state, pairs, chunks, tan, tk, mdiag, kscale, v, out, part, False)
    for part in range(nchunk):
        for m in range(chunks.first[part], chunks.first[part] + spilled[part]):
            q = chunks.to[m]
            out[3 * q] += chunks.spill[m, 0]
            out[3 * q + 1] += chunks.spill[m, 1]
            out[3 * q + 2] += chunks.spill[m, 2]
    for part in prange(nchunk):
        _matvec_part(state, pairs, chunks, tan, tk, mdiag, kscale, v, out, part, True)


@njit(cache=True, _nrt=False)
def _block_jacobi(state: State, pairs: Pairs, work: Work, kscale):
    """``work.pinv[q]`` = the inverse of disc q's 3x3 diagonal block of the
    step matrix ``work.mdiag + kscale K`` (row-major; rows: identity)."""
    n = state.x.shape[0]
    blk = work.pinv
    for q in range(n):
        for e in range(9):
            blk[q, e] = 0.0
        blk[q, 0] = work.mdiag[3 * q]
        blk[q, 4] = work.mdiag[3 * q + 1]
        blk[q, 8] = work.mdiag[3 * q + 2]
    tan = work.tan
    chunks = work.chunks
    for part in range(chunk_count(n)):  # the rows in the pairs' order
        for c in range(chunks.first[part], chunks.first[part] + chunks.rows[part]):
            k = work.tk[c]
            row = tan[c]
            nx = row.nx
            ny = row.ny
            tx = -ny
            ty = nx
            knn = row.knn
            ktt = row.ktt
            ktn = row.ktn
            ftd = row.ftd
            # the translational block, the same for both discs (docs/dgem-step.md):
            # knn n n' + ftd n t' + (ktt - fnd) t t' + ktn t n'
            kg = ktt - row.fnd
            bxx = kscale * (knn * nx * nx + ftd * nx * tx + kg * tx * tx + ktn * tx * nx)
            bxy = kscale * (knn * nx * ny + ftd * nx * ty + kg * tx * ty + ktn * tx * ny)
            byx = kscale * (knn * ny * nx + ftd * ny * tx + kg * ty * tx + ktn * ty * nx)
            byy = kscale * (knn * ny * ny + ftd * ny * ty + kg * ty * ty + ktn * ty * ny)
            for side in range(2):
                q = pairs.i[k] if side == 0 else pairs.j[k]
                if state.kind[q] != 0:
                    continue
                sgn = 1.0 if side == 0 else -1.0  # the arc couples with the opposite sign on j
                sa = row.si if side == 0 else row.sj
                ta = row.ti if side == 0 else row.tj
                la = row.li if side == 0 else row.lj
                blk[q, 0] += bxx
                blk[q, 1] += bxy
                blk[q, 3] += byx
                blk[q, 4] += byy
                blk[q, 2] -= sgn * kscale * ktt * sa * tx
                blk[q, 5] -= sgn * kscale * ktt * sa * ty
                blk[q, 6] -= sgn * kscale * (ta * ktt * tx + (ta * ktn + la) * nx)
                blk[q, 7] -= sgn * kscale * (ta * ktt * ty + (ta * ktn + la) * ny)
                blk[q, 8] += kscale * ta * ktt * sa
    for q in range(n):
        a = blk[q, 0]
        b = blk[q, 1]
        c3 = blk[q, 2]
        d = blk[q, 3]
        e = blk[q, 4]
        f = blk[q, 5]
        g = blk[q, 6]
        h = blk[q, 7]
        z = blk[q, 8]
        co0 = e * z - f * h
        co1 = f * g - d * z
        co2 = d * h - e * g
        det = a * co0 + b * co1 + c3 * co2
        if det == 0.0 or not math.isfinite(det):
            # cannot happen with a positive mass term; the diagonal then
            blk[q, 0] = 1.0 / a
            blk[q, 4] = 1.0 / e
            blk[q, 8] = 1.0 / z
            blk[q, 1] = blk[q, 2] = blk[q, 3] = blk[q, 5] = blk[q, 6] = blk[q, 7] = 0.0
            continue
        s = 1.0 / det
        blk[q, 0] = co0 * s
        blk[q, 1] = (c3 * h - b * z) * s
        blk[q, 2] = (b * f - c3 * e) * s
        blk[q, 3] = co1 * s
        blk[q, 4] = (a * z - c3 * g) * s
        blk[q, 5] = (c3 * d - a * f) * s
        blk[q, 6] = co2 * s
        blk[q, 7] = (b * g - a * h) * s
        blk[q, 8] = (a * e - b * d) * s


@njit(cache=True, _nrt=False, inline="always")
def _precondition_range(pinv, v, out, q0, q1):
    for q in range(q0, q1):
        a = v[3 * q]
        b = v[3 * q + 1]
        c = v[3 * q + 2]
        out[3 * q] = pinv[q, 0] * a + pinv[q, 1] * b + pinv[q, 2] * c
        out[3 * q + 1] = pinv[q, 3] * a + pinv[q, 4] * b + pinv[q, 5] * c
        out[3 * q + 2] = pinv[q, 6] * a + pinv[q, 7] * b + pinv[q, 8] * c


@njit(cache=True, parallel=True)
def _precondition_threads(pinv, v, out):
    n = pinv.shape[0]
    nchunk = chunk_count(n)
    for c in prange(nchunk):
        _precondition_range(pinv, v, out, c * n // nchunk, (c + 1) * n // nchunk)


@njit(cache=True, _nrt=False, inline="always")
def _precondition(pinv, v, out, threads):
    """``out = P^-1 v`` with the block-Jacobi inverse ``pinv`` (N, 9), each
    disc's block alone (over threads when ``threads``: the same bits)."""
    if threads:
        _precondition_threads(pinv, v, out)
    else:
        _precondition_range(pinv, v, out, 0, pinv.shape[0])


@njit(cache=True, _nrt=False, inline="always")
def _dot_lanes(u, v):
    """``u . v`` with entry p added to partial sum p % 4, the last
    (length mod 4) entries to the first (four independent chains)."""
    n = u.shape[0]
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    s3 = 0.0
    a = 0
    while a + 4 <= n:
        s0 += u[a] * v[a]
        s1 += u[a + 1] * v[a + 1]
        s2 += u[a + 2] * v[a + 2]
        s3 += u[a + 3] * v[a + 3]
        a += 4
    while a < n:
        s0 += u[a] * v[a]
        a += 1
    return (s0 + s1) + (s2 + s3)


@njit(cache=True, _nrt=False)
def _dot_range(u, v, slot, ordered, t0, t1):
    """``u . v`` over the entries of the discs of ranks t0..t1-1 (3 each, of
    two vectors of the 3N unknowns), summed in the order of ranks: entry p
    of that range (the disc of rank t0 + p // 3, component p % 3) goes to
    partial sum p % 4, the last (3 (t1 - t0)) mod 4 entries to the first.
    ``slot`` (N,) the slot of each rank (Pairs.slot); ``ordered``: every
    slot holds its rank, and the entries are read in place.  A fixed order,
    so the same bits on any machine and in any slots."""
    if ordered:
        # a view from 0: the loop from a start known only at run time ran at half the speed
        return _dot_lanes(u[3 * t0:3 * t1], v[3 * t0:3 * t1])
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    s3 = 0.0
    count = 3 * (t1 - t0)
    n4 = count - count % 4
    p = 0
    for t in range(t0, t1):
        b = 3 * slot[t]
        for c in range(3):
            e = u[b + c] * v[b + c]
            lane = p & 3 if p < n4 else 0
            if lane == 0:
                s0 += e
            elif lane == 1:
                s1 += e
            elif lane == 2:
                s2 += e
            else:
                s3 += e
            p += 1
    return (s0 + s1) + (s2 + s3)


@njit(cache=True, parallel=True)
def _dot_chunks(u, v, slot, ordered, parts):
    """``parts[c]`` = :func:`_dot_range` over chunk c's ranks (c n // K to
    (c + 1) n // K, as the pair loop's chunks), the chunks over threads."""
    n = slot.shape[0]
    nchunk = chunk_count(n)
    for c in prange(nchunk):
        parts[c] = _dot_range(u, v, slot, ordered, c * n // nchunk, (c + 1) * n // nchunk)


@njit(cache=True, _nrt=False)
def _dot(u, v, slot, ordered, chunks):
    """``u . v`` of two vectors of the 3N unknowns in the order of ranks
    (:func:`_dot_range`): over all N discs in a cell of one chunk; above
    one, each chunk's sum (into ``chunks.dots``; over threads when
    ``chunks.threads`` says so), then their sum in chunk order.  The same
    bits on any thread count."""
    n = slot.shape[0]
    nchunk = chunk_count(n)
    if nchunk == 1:
        return _dot_range(u, v, slot, ordered, 0, n)
    parts = chunks.dots
    if chunks.threads[0] > 1:
        _dot_chunks(u, v, slot, ordered, parts)
    else:
        for c in range(nchunk):
            parts[c] = _dot_range(u, v, slot, ordered, c * n // nchunk, (c + 1) * n // nchunk)
    total = 0.0
    for c in range(nchunk):
        total += parts[c]
    return total


@njit(cache=True, _nrt=False)
def _norm(v, slot, ordered, chunks):
    """The 2-norm of ``v`` (arguments of :func:`_dot`)."""
    return math.sqrt(_dot(v, v, slot, ordered, chunks))


# GMRES's vector updates, elementwise: over threads (``threads``) in a cell
# of several chunks on several threads, the same bits as in one loop (no
# entry depends on another); in one loop otherwise (a parallel loop's start
# costs more than a paper cell's whole update)

@njit(cache=True, parallel=True)
def _sub_scaled_threads(y, h, x):
    for a in prange(y.shape[0]):
        y[a] -= h * x[a]


@njit(cache=True, _nrt=False, inline="always")
def _sub_scaled(y, h, x, threads):
    """``y -= h x``."""
    if threads:
        _sub_scaled_threads(y, h, x)
        return
    for a in range(y.shape[0]):
        y[a] -= h * x[a]


@njit(cache=True, parallel=True)
def _divide_threads(y, x, d):
    for a in prange(y.shape[0]):
        y[a] = x[a] / d


@njit(cache=True, _nrt=False, inline="always")
def _divide(y, x, d, threads):
    """``y = x / d`` (y may be x)."""
    if threads:
        _divide_threads(y, x, d)
        return
    for a in range(y.shape[0]):
        y[a] = x[a] / d


@njit(cache=True, _nrt=False, inline="always")
def _combine_range(y, basis, coef, used, a0, a1):
    for a in range(a0, a1):
        y[a] = 0.0
    for q in range(used):  # row by row: the basis is read in its memory order
        w = coef[q, 2]
        for a in range(a0, a1):
            y[a] += basis[q, a] * w


@njit(cache=True, parallel=True)
def _combine_threads(y, basis, coef, used):
    n = y.shape[0]
    parts = BUILD_CHUNKS  # any split: each entry alone
    for c in prange(parts):
        _combine_range(y, basis, coef, used, c * n // parts, (c + 1) * n // parts)


@njit(cache=True, _nrt=False, inline="always")
def _combine(y, basis, coef, used, threads):
    """``y = sum_q basis[q] coef[q, 2]`` over q < used, each entry summed in q order."""
    if threads:
        _combine_threads(y, basis, coef, used)
    else:
        _combine_range(y, basis, coef, used, 0, y.shape[0])


@njit(cache=True, parallel=True)
def _add_threads(y, x):
    for a in prange(y.shape[0]):
        y[a] += x[a]


@njit(cache=True, _nrt=False, inline="always")
def _add(y, x, threads):
    """``y += x``."""
    if threads:
        _add_threads(y, x)
        return
    for a in range(y.shape[0]):
        y[a] += x[a]


@njit(cache=True, parallel=True)
def _subtract_from_threads(y, x):
    for a in prange(y.shape[0]):
        y[a] = x[a] - y[a]


@njit(cache=True, _nrt=False, inline="always")
def _subtract_from(y, x, threads):
    """``y = x - y``."""
    if threads:
        _subtract_from_threads(y, x)
        return
    for a in range(y.shape[0]):
        y[a] = x[a] - y[a]


@njit(cache=True, _nrt=False)
def _gmres(state: State, pairs: Pairs, work: Work, kscale, eta, max_matvec):
    """Solve ``S work.sol = work.res`` (S as in :func:`_matvec`, ``work.mdiag``
    set) from zero by restarted GMRES(m), m = the basis size of ``work``,
    right-preconditioned by block Jacobi (``work.pinv``), until the residual's
    2-norm is ``eta`` times the right-hand side's, or ``max_matvec``
    products.  Returns the products done."""
    n3 = work.res.shape[0]
    m = work.hess.shape[1]
    V = work.basis
    H = work.hess
    rot = work.rot
    b = work.res
    x = work.sol
    r = work.tmp
    z = work.tmp2
    for a in range(n3):
        x[a] = 0.0
        r[a] = b[a]
    slot = pairs.slot
    ordered = pairs.ordered[0] != 0
    chunks = work.chunks
    threads = chunk_count(state.x.shape[0]) > 1 and chunks.threads[0] > 1
    bnorm = _norm(b, slot, ordered, chunks)
    if bnorm == 0.0:
        return 0
    target = eta * bnorm
    beta = bnorm
    mv = 0
    while True:
        _divide(V[0], r, beta, threads)
        for q in range(m + 1):
            rot[q, 2] = 0.0
        rot[0, 2] = beta
        used = 0
        done = False
        for k in range(m):
            _precondition(work.pinv, V[k], z, threads)
            _matvec(state, pairs, work, kscale, z, V[k + 1])
            mv += 1
            for q in range(k + 1):  # modified Gram-Schmidt
                h = _dot(V[q], V[k + 1], slot, ordered, chunks)
                H[q, k] = h
                _sub_scaled(V[k + 1], h, V[q], threads)
            hn = _norm(V[k + 1], slot, ordered, chunks)
            H[k + 1, k] = hn
            if hn > 0.0:
                _divide(V[k + 1], V[k + 1], hn, threads)
            for q in range(k):  # earlier rotations on the new column
                t = rot[q, 0] * H[q, k] + rot[q, 1] * H[q + 1, k]
                H[q + 1, k] = -rot[q, 1] * H[q, k] + rot[q, 0] * H[q + 1, k]
                H[q, k] = t
            den = math.sqrt(H[k, k] * H[k, k] + hn * hn)
            cs = H[k, k] / den
            sn = hn / den
            rot[k, 0] = cs
            rot[k, 1] = sn
            H[k, k] = den
            H[k + 1, k] = 0.0
            rot[k + 1, 2] = -sn * rot[k, 2]
            rot[k, 2] = cs * rot[k, 2]
            used = k + 1
            if abs(rot[k + 1, 2]) <= target or mv >= max_matvec or hn == 0.0:
                done = True
                break
        for q in range(used - 1, -1, -1):  # back substitution, y over rot[:, 2]
            total = rot[q, 2]
            for p in range(q + 1, used):
                total -= H[q, p] * rot[p, 2]
            rot[q, 2] = total / H[q, q]
        _combine(r, V, rot, used, threads)
        _precondition(work.pinv, r, z, threads)
        _add(x, z, threads)
        if done:
            return mv
        _matvec(state, pairs, work, kscale, x, r)  # restart from the true residual
        mv += 1
        _subtract_from(r, b, threads)
        beta = _norm(r, slot, ordered, chunks)
        if beta <= target or mv >= max_matvec:
            return mv


@njit(cache=True, _nrt=False)
def _freeze_rootless(state: State, pairs: Pairs, work: Work, npairs):
    """Freeze open every pair whose status changed once within the step and
    that the correction ``work.sol`` would change back (touching now and
    apart after it, or the reverse): with the contact closed the step's
    equations open it and with it open they close it, so the step has no
    root there (the dashpot's jump at first touch).  Catching it here saves
    the evaluation that would show the status going back.  Returns whether
    any was frozen."""
    any_new = False
    for k in range(npairs):
        if work.flips[k] != 1 or work.mask[k] != 0:
            continue
        i = pairs.i[k]
        j = pairs.j[k]
        xi = state.x[i]
        yi = state.y[i]
        xj = state.x[j] + pairs.off[k]
        yj = state.y[j]
        if state.kind[i] == 0:
            xi += work.sol[3 * i]
            yi += work.sol[3 * i + 1]
        if state.kind[j] == 0:
            xj += work.sol[3 * j]
            yj += work.sol[3 * j + 1]
        rs = state.r[i] + state.r[j]
        touches_after = (xi - xj) * (xi - xj) + (yi - yj) * (yi - yj) < rs * rs
        if touches_after != (work.touch[k] != 0):
            work.mask[k] = 1
            any_new = True
    return any_new


@njit(cache=True, _nrt=False)
def _status_changed(work: Work, npairs):
    """Whether any pair's touching status at the last evaluation differs
    from its status at the last accepted iterate (``work.prev``)."""
    for k in range(npairs):
        if (1 if work.touch[k] != 0 else 0) != work.prev[k]:
            return True
    return False


@njit(cache=True, _nrt=False)
def _balance_momentum(state: State, pairs: Pairs, work: Work, ca):
    """Shift the interior's translational correction uniformly so that its
    mass-weighted sum is exactly ``sum R / ca``.  Without a contact to a
    boundary row the contact forces cancel in pairs (the step matrix's
    translational columns of K sum to zero), so the corrected increment
    leaves no momentum residual at all (the fixed point's property, ``dX +=
    dt^2/6 M^-1 R``), whatever the linear solve left.  With one, K's sum
    is not zero and the shift would undo part of the Newton correction (the
    mean mode would converge as the fixed point does), so nothing is done.
    ``ca = 1 / (beta dt^2)``."""
    chunks = work.chunks
    for part in range(chunk_count(state.x.shape[0])):
        for c in range(chunks.first[part], chunks.first[part] + chunks.rows[part]):
            k = work.tk[c]
            if state.kind[pairs.i[k]] != 0 or state.kind[pairs.j[k]] != 0:
                return
    mass = 0.0
    ex = 0.0
    ey = 0.0
    for t in range(state.x.shape[0]):
        q = pairs.slot[t]  # in the order of ranks
        if state.kind[q] == 0:
            m = state.m[q]
            mass += m
            ex += work.res[3 * q] - ca * m * work.sol[3 * q]
            ey += work.res[3 * q + 1] - ca * m * work.sol[3 * q + 1]
    if mass == 0.0:
        return
    cx = ex / (ca * mass)
    cy = ey / (ca * mass)
    for q in range(state.x.shape[0]):
        if state.kind[q] == 0:
            work.sol[3 * q] += cx
            work.sol[3 * q + 1] += cy


# The per-disc passes of a Newton iteration (trial state, residual,
# increment): over threads in a cell of several chunks on several threads,
# each chunk's discs apart; the same bits as one loop (no disc depends on
# another, and the residual's maxima and its every-disc test do not depend
# on the order).  A parallel loop cannot take Work (it holds Chunks), and
# its stores through a struct's field are lost (numba 0.68: ``state.x[q] =``
# in a parallel loop's body, inlined code included, does not reach the
# caller's array), so these take the arrays they write as tuples, named
# where they are unpacked.  Their callers compile without reference
# counting (``_nrt=False``, scratch in Chunks): with it, a call into a
# parallel loop kept the tuples' reference counts on the one-chunk path too,
# and a paper cell's Newton step took 1.7x as long.

@njit(cache=True, inline="always")
def _start_arrays(work: Work):
    """The step's start and increment arrays, in :func:`_trial_range`'s order."""
    return (work.x0, work.y0, work.vx0, work.vy0, work.w0, work.ax0, work.ay0, work.aw0, work.dx, work.dy,
            work.dth, work.bx, work.by, work.bw)


@njit(cache=True, inline="always")
def _threaded(state: State, work: Work) -> bool:
    """Do the per-disc passes run over threads (several chunks and threads)?"""
    return chunk_count(state.x.shape[0]) > 1 and work.chunks.threads[0] > 1


@njit(cache=True, inline="always")
def _motion_arrays(state: State):
    """The discs' positions, velocities and accelerations, in :func:`_trial_range`'s order."""
    return (state.x, state.y, state.vx, state.vy, state.w, state.ax, state.ay, state.aw)


@njit(cache=True, _nrt=False, inline="always")
def _trial_range(kind, motion, start, dt, ca, cv0, ca0, gamma, q0, q1):
    x, y, vx, vy, w, ax, ay, aw = motion
    x0, y0, vx0, vy0, w0, ax0, ay0, aw0, dx, dy, dth, bx, by, bw = start
    for q in range(q0, q1):
        x[q] = x0[q] + dx[q]
        y[q] = y0[q] + dy[q]
        if kind[q] == 0:
            ax[q] = ca * dx[q] - cv0 * vx0[q] - ca0 * ax0[q]
            ay[q] = ca * dy[q] - cv0 * vy0[q] - ca0 * ay0[q]
            aw[q] = ca * dth[q] - cv0 * w0[q] - ca0 * aw0[q]
            vx[q] = vx0[q] + dt * ((1.0 - gamma) * ax0[q] + gamma * ax[q])
            vy[q] = vy0[q] + dt * ((1.0 - gamma) * ay0[q] + gamma * ay[q])
            w[q] = w0[q] + dt * ((1.0 - gamma) * aw0[q] + gamma * aw[q])
            bx[q] = dx[q] / dt
            by[q] = dy[q] / dt
            bw[q] = dth[q] / dt


@njit(cache=True, parallel=True)
def _trial_threads(kind, motion, start, dt, ca, cv0, ca0, gamma):
    n = kind.shape[0]
    nchunk = chunk_count(n)
    for c in prange(nchunk):
        _trial_range(kind, motion, start, dt, ca, cv0, ca0, gamma, c * n // nchunk, (c + 1) * n // nchunk)


@njit(cache=True, _nrt=False)
def _trial_state(state: State, work: Work, dt, ca, cv0, ca0, gamma):
    """The discs at the trial increment ``work.dx, dy, dth``: positions,
    the scheme's accelerations and velocities (eqs. 26-27, Newmark), and the
    increment velocities ``work.bx, by, bw`` the contact springs advance by."""
    if _threaded(state, work):
        _trial_threads(state.kind, _motion_arrays(state), _start_arrays(work), dt, ca, cv0, ca0, gamma)
    else:
        _trial_range(state.kind, _motion_arrays(state), _start_arrays(work), dt, ca, cv0, ca0, gamma, 0,
                     state.x.shape[0])


@njit(cache=True, _nrt=False, inline="always")
def _residual_range(state: State, start, loads, res, tol, alpha, ca, cv0, ca0, q0, q1):
    x0, y0, vx0, vy0, w0, ax0, ay0, aw0, dx, dy, dth, bx, by, bw = start
    f0x, f0y, f0t, fscale, kdisc = loads
    kscale = 1.0 + alpha
    rmax = 0.0
    smax = 0.0
    kmax = 0.0
    each = True
    for q in range(q0, q1):
        if state.kind[q] != 0:
            res[3 * q] = 0.0
            res[3 * q + 1] = 0.0
            res[3 * q + 2] = 0.0
            continue
        m = state.m[q]
        rq = state.r[q]
        rx = kscale * state.fx[q] - alpha * f0x[q] - m * state.ax[q]
        ry = kscale * state.fy[q] - alpha * f0y[q] - m * state.ay[q]
        rt = (kscale * state.tq[q] - alpha * f0t[q] - state.inertia[q] * state.aw[q]) / rq
        res[3 * q] = rx
        res[3 * q + 1] = ry
        res[3 * q + 2] = rt
        rq_max = max(abs(rx), abs(ry), abs(rt))
        ki = m * (ca * max(abs(dx[q]), abs(dy[q])) + cv0 * max(abs(vx0[q]), abs(vy0[q]))
                  + ca0 * max(abs(ax0[q]), abs(ay0[q])))
        kr = state.inertia[q] / rq * (ca * abs(dth[q]) + cv0 * abs(w0[q]) + ca0 * abs(aw0[q]))
        # the disc's load: its contact forces and its inertial force M A;
        # round-off: the terms eq. 31 cancels and the contact forces'
        # rounding with the positions (stiffness times the positions'
        # spacing).  The cancelled terms grow as 1/dt, so they set the
        # floor, never the tolerance: a tolerance on them accepts a
        # velocity error of about tol |V0| per step whatever dt, which a
        # collision of 1/dt steps adds up (docs/dgem-step.md)
        kq = max(ki, kr)
        aq = max(m * abs(state.ax[q]), m * abs(state.ay[q]), state.inertia[q] / rq * abs(state.aw[q]))
        if rq_max > (tol * (fscale[q] + aq)
                     + DGEM_ROUNDOFF * (kq + kdisc[q] * (abs(state.x[q]) + abs(state.y[q])))):
            each = False
        rmax = max(rmax, rq_max)
        smax = max(smax, fscale[q])
        kmax = max(kmax, kq)
    return each, rmax, smax, kmax


@njit(cache=True, parallel=True)
def _residual_threads(state: State, start, loads, res, tol, alpha, ca, cv0, ca0, parts):
    n = state.x.shape[0]
    nchunk = parts.shape[0]
    for c in prange(nchunk):
        each, rmax, smax, kmax = _residual_range(state, start, loads, res, tol, alpha, ca, cv0, ca0,
                                                 c * n // nchunk, (c + 1) * n // nchunk)
        parts[c, 0] = 1.0 if each else 0.0
        parts[c, 1] = rmax
        parts[c, 2] = smax
        parts[c, 3] = kmax


@njit(cache=True, _nrt=False)
def _residual(state: State, work: Work, tol, alpha, ca, cv0, ca0):
    """The residual of the trial point, ``work.res`` (N per row: x, y and
    torque / r), and the stopping tests.  Returns (every disc within its
    tolerance, largest residual, largest force scale, largest round-off
    scale)."""
    loads = (work.f0x, work.f0y, work.f0t, work.fscale, work.kdisc)
    n = state.x.shape[0]
    if not _threaded(state, work):
        return _residual_range(state, _start_arrays(work), loads, work.res, tol, alpha, ca, cv0, ca0, 0, n)
    parts = work.chunks.stops[:chunk_count(n)]
    _residual_threads(state, _start_arrays(work), loads, work.res, tol, alpha, ca, cv0, ca0, parts)
    each = True
    rmax = 0.0
    smax = 0.0
    kmax = 0.0
    for c in range(parts.shape[0]):
        each = each and parts[c, 0] != 0.0
        rmax = max(rmax, parts[c, 1])
        smax = max(smax, parts[c, 2])
        kmax = max(kmax, parts[c, 3])
    return each, rmax, smax, kmax


@njit(cache=True, _nrt=False, inline="always")
def _move_range(state: State, increment, sol, length, q0, q1):
    dx, dy, dth = increment
    for q in range(q0, q1):
        if state.kind[q] == 0:
            dx[q] += length * sol[3 * q]
            dy[q] += length * sol[3 * q + 1]
            dth[q] += length * sol[3 * q + 2] / state.r[q]


@njit(cache=True, parallel=True)
def _move_threads(state: State, increment, sol, length):
    n = state.x.shape[0]
    nchunk = chunk_count(n)
    for c in prange(nchunk):
        _move_range(state, increment, sol, length, c * n // nchunk, (c + 1) * n // nchunk)


@njit(cache=True, _nrt=False)
def _move_increment(state: State, work: Work, length):
    """``work.dx, dy, dth`` += ``length`` times the correction ``work.sol``
    (rows x, y, r theta): 1 applies a Newton correction, -1/2, -1/4, ...
    take back part of it (backtracking)."""
    increment = (work.dx, work.dy, work.dth)
    if _threaded(state, work):
        _move_threads(state, increment, work.sol, length)
    else:
        _move_range(state, increment, work.sol, length, 0, state.x.shape[0])


@njit(cache=True)
def _freeze_flipping(work: Work, npairs, it):
    """Count each pair's status changes within the step; a pair whose status
    goes back (a second change) is frozen open (``work.mask``).  Returns
    whether one was frozen now."""
    froze = False
    for k in range(npairs):
        t = 1 if work.touch[k] != 0 else 0
        if it > 1 and t != work.prev[k]:
            work.flips[k] += 1
            if work.flips[k] >= 2 and work.mask[k] == 0:
                work.mask[k] = 1
                froze = True
        work.prev[k] = t
    return froze


@njit(cache=True)
def _commit_history(pairs: Pairs, work: Work, npairs):
    """The converged point's contact history becomes the pairs'; returns the
    contacts frozen open in the step."""
    frozen = 0
    for k in range(npairs):
        pairs.hist[k, 0] = work.hist[k, 0]
        pairs.hist[k, 1] = work.hist[k, 1]
        pairs.touch[k] = work.touch[k]
        frozen += work.mask[k]
    return frozen


@njit(cache=True)
def _step(state: State, pairs: Pairs, work: Work, law, law_params, dt, L, skin, step, params: StepParams, sums):
    """Advance from step-1 to ``step`` with the scheme and settings of
    ``params`` (state.StepParams): the predictor, then Newton iterations of
    trial point, residual and stopping test, backtracking, frozen contacts
    and a GMRES correction, then the history committed.

    Returns (status, force evaluations, converged, final residual ratio
    ``max |R| / max scale``, matrix-vector products (each preconditioned, plus
    one unpreconditioned per GMRES restart), frozen contacts)."""
    tol, max_iter, beta, gamma, alpha, eta, max_matvec, global_test = params
    n = state.x.shape[0]
    if work.res.shape[0] != 3 * n or work.tan.shape[0] != pairs.i.shape[0] or work.hess.shape[1] == 0 \
            or work.x0.shape[0] != n or work.hist.shape[0] != pairs.i.shape[0]:
        return NO_SOLVER_ARRAYS, 0, False, 0.0, 0, 0  # numba checks no bounds: refuse, never write past
    if not _begin(state, pairs, work, dt, L, skin, step):
        return OVERFLOW, 0, False, 0.0, 0, 0
    npairs = pairs.n[0]
    for q in range(n):
        work.f0x[q] = state.fx[q]
        work.f0y[q] = state.fy[q]
        work.f0t[q] = state.tq[q]
    for k in range(npairs):
        work.mask[k] = 0
        work.flips[k] = 0
    ca = 1.0 / (beta * dt * dt)
    _mass_term(state, work, ca)
    cv0 = 1.0 / (beta * dt)
    ca0 = 0.5 / beta - 1.0
    cv = gamma / (beta * dt)
    kscale = 1.0 + alpha
    it = 0
    matvecs = 0
    masked = False
    converged = False
    ratio = 0.0
    rnorm_last = 0.0
    length = 1.0
    halvings = 0
    while True:
        it += 1
        _trial_state(state, work, dt, ca, cv0, ca0, gamma)
        _trial_forces(state, pairs, work, law, law_params, dt, masked, cv, sums)
        _disc_stiffness(state, pairs, work)
        each, rmax, smax, kmax = _residual(state, work, tol, alpha, ca, cv0, ca0)
        ratio = rmax / smax if smax > 0.0 else 0.0
        if global_test:
            each = rmax <= tol * smax + DGEM_ROUNDOFF * kmax
        if each:
            converged = True
            break
        if it >= max_iter:
            break
        # backtracking: a correction that raised the residual's norm without
        # opening or closing any contact is halved (at most NEWTON_BACKTRACKS
        # times) and the halved point evaluated; a status change raises it
        # legitimately (a new contact's force), and the status rules handle it
        rnorm = _norm(work.res, pairs.slot, pairs.ordered[0] != 0, work.chunks)
        if it > 1 and rnorm > rnorm_last and halvings < NEWTON_BACKTRACKS and \
                not _status_changed(work, npairs):
            length *= 0.5
            halvings += 1
            _move_increment(state, work, -length)
            continue
        rnorm_last = rnorm
        halvings = 0
        length = 1.0
        if _freeze_flipping(work, npairs, it):
            masked = True
            rnorm_last = math.inf  # the next point solves another system: no backtracking against it
        if it == 1:  # the preconditioner of the predictor's linearisation serves the whole step
            _block_jacobi(state, pairs, work, kscale)
        matvecs += _gmres(state, pairs, work, kscale, eta, max_matvec)
        _balance_momentum(state, pairs, work, ca)
        if _freeze_rootless(state, pairs, work, npairs):
            masked = True
            rnorm_last = math.inf
        _move_increment(state, work, 1.0)
    return OK, it, converged, ratio, matvecs, _commit_history(pairs, work, npairs)
