"""The DGEM step by the paper's fixed point (``dgem-picard``; section 2.2, eqs. 26-38), in 2D.

Per disc the generalised displacement is ``X = (x, y, r theta)`` with mass
matrix ``diag(m, m, 2/5 m)``; equivalently the rotational row is written
here with the torque and the inertia ``I = 2/5 m r^2`` (the factors of r cancel
in eq. 38).  One step of size dt:

1. guess ``dX = V0 dt + A0 dt^2 / 2`` (linear-acceleration predictor);
2. end velocity ``V = 3 dX/dt - 2 V0 - dt/2 A0`` (eq. 30) and acceleration
   ``A = 6 dX/dt^2 - 6 V0/dt - 2 A0`` (eq. 31);
3. contact forces at ``X0 + dX``: springs from the step-start history plus
   the increments of ``dX`` (eqs. 10-12, 22), dashpots from ``V`` (eq. 18);
   the rows are prescribed, not iterated;
4. residual ``F = -M A + F_C + F_K`` (eq. 36); stop when
   ``max |F| <= tol * max_i(sum_c |f_c|) + DGEM_ROUNDOFF * max_i(inertial terms)``:
   tolerance relative to the largest per-disc contact load, plus a floor at
   the round-off of eq. 31 (``6 dX/dt^2 - 6 V0/dt - 2 A0`` cancels large
   terms; a free disc's residual is that noise and nothing else);
5. otherwise ``dX += dt^2 / 6 M^-1 F`` (eq. 38, the mass-only update) and
   repeat from 2, at most ``max_iter`` force evaluations;
6. commit ``X, V, A`` and the contact history of the last evaluation.

A step that reaches ``max_iter`` is committed as it stands and reported as
unconverged (it is counted, never hidden).
"""
from __future__ import annotations


from numba import njit

from ..forces import _state_forces, _trial_forces
from ..neighbours import _rebuild
from ..state import Pairs, State, Work
from ..config import DGEM_ROUNDOFF
from .status import NO_SOLVER_ARRAYS, OK, OVERFLOW


@njit(cache=True)
def _init(state: State, pairs: Pairs, work: Work, law, law_params, dt, L, skin, sums):
    """Build the pair list, evaluate the initial forces (no history update)
    and set the initial accelerations ``A0 = M^-1 F``.  Returns a status."""
    npairs = _rebuild(state, pairs, L, skin)
    if npairs > pairs.i.shape[0]:
        return OVERFLOW
    _state_forces(state, pairs, work, law, law_params, dt, False, sums)
    for q in range(state.x.shape[0]):
        if state.kind[q] == 0:
            state.ax[q] = state.fx[q] / state.m[q]
            state.ay[q] = state.fy[q] / state.m[q]
            state.aw[q] = state.tq[q] / state.inertia[q]
        else:
            state.ax[q] = 0.0
            state.ay[q] = 0.0
            state.aw[q] = 0.0
    return OK


@njit(cache=True)
def _begin(state: State, pairs: Pairs, work: Work, dt, L, skin, step):
    """Start of a step to ``step`` (shared by both DGEM solvers): rebuild the
    pair list when the predicted end positions leave the skin, store the
    start state ``X0, V0, A0`` in ``work`` and the predictor ``dX = V0 dt + A0
    dt^2 / 2`` (rows: their prescribed increment).  False on list overflow."""
    n = state.x.shape[0]
    t1 = step * dt
    # rebuild when the predicted end positions leave the skin
    lim = 0.25 * skin * skin
    need = False
    for q in range(n):
        if state.kind[q] == 0:
            px = state.x[q] + state.vx[q] * dt + 0.5 * state.ax[q] * dt * dt
            py = state.y[q] + state.vy[q] * dt + 0.5 * state.ay[q] * dt * dt
        else:
            px = state.xw0[q] + state.vwall[q] * t1 - state.img[q] * L
            py = state.y[q]
        ddx = px - pairs.xref[q]
        ddy = py - pairs.yref[q]
        if ddx * ddx + ddy * ddy > lim:
            need = True
            break
    if need:
        if _rebuild(state, pairs, L, skin) > pairs.i.shape[0]:
            return False
    # step start (after any wrap) and predictor
    for q in range(n):
        work.x0[q] = state.x[q]
        work.y0[q] = state.y[q]
        work.vx0[q] = state.vx[q]
        work.vy0[q] = state.vy[q]
        work.w0[q] = state.w[q]
        work.ax0[q] = state.ax[q]
        work.ay0[q] = state.ay[q]
        work.aw0[q] = state.aw[q]
        if state.kind[q] == 0:
            work.dx[q] = state.vx[q] * dt + 0.5 * state.ax[q] * dt * dt
            work.dy[q] = state.vy[q] * dt + 0.5 * state.ay[q] * dt * dt
            work.dth[q] = state.w[q] * dt + 0.5 * state.aw[q] * dt * dt
        else:
            work.dx[q] = (state.xw0[q] + state.vwall[q] * t1 - state.img[q] * L) - state.x[q]
            work.dy[q] = 0.0
            work.dth[q] = 0.0
            work.bx[q] = state.vwall[q]
            work.by[q] = 0.0
            work.bw[q] = 0.0
    return True


@njit(cache=True)
def _step(state: State, pairs: Pairs, work: Work, law, law_params, dt, L, skin, step, tol, max_iter, sums):
    """Advance from step-1 to ``step``.

    Returns (status, force evaluations, converged, final residual ratio
    ``max |F| / max scale``)."""
    n = state.x.shape[0]
    if work.x0.shape[0] != n or work.hist.shape[0] != pairs.i.shape[0]:
        return NO_SOLVER_ARRAYS, 0, False, 0.0  # numba checks no bounds: refuse, never write past
    if not _begin(state, pairs, work, dt, L, skin, step):
        return OVERFLOW, 0, False, 0.0
    c_v = 3.0 / dt
    c_a = 6.0 / (dt * dt)
    c_a0 = 6.0 / dt
    h = dt * dt / 6.0
    npairs = pairs.n[0]
    it = 0
    converged = False
    ratio = 0.0
    while True:
        it += 1
        for q in range(n):
            state.x[q] = work.x0[q] + work.dx[q]
            state.y[q] = work.y0[q] + work.dy[q]
            if state.kind[q] == 0:
                state.vx[q] = c_v * work.dx[q] - 2.0 * work.vx0[q] - 0.5 * dt * work.ax0[q]
                state.vy[q] = c_v * work.dy[q] - 2.0 * work.vy0[q] - 0.5 * dt * work.ay0[q]
                state.w[q] = c_v * work.dth[q] - 2.0 * work.w0[q] - 0.5 * dt * work.aw0[q]
                state.ax[q] = c_a * work.dx[q] - c_a0 * work.vx0[q] - 2.0 * work.ax0[q]
                state.ay[q] = c_a * work.dy[q] - c_a0 * work.vy0[q] - 2.0 * work.ay0[q]
                state.aw[q] = c_a * work.dth[q] - c_a0 * work.w0[q] - 2.0 * work.aw0[q]
                work.bx[q] = work.dx[q] / dt
                work.by[q] = work.dy[q] / dt
                work.bw[q] = work.dth[q] / dt
        _trial_forces(state, pairs, work, law, law_params, dt, False, 0.0, sums)
        rmax = 0.0
        smax = 0.0
        kmax = 0.0
        for q in range(n):
            if state.kind[q] != 0:
                continue
            m = state.m[q]
            rx = state.fx[q] - m * state.ax[q]
            ry = state.fy[q] - m * state.ay[q]
            rt = (state.tq[q] - state.inertia[q] * state.aw[q]) / state.r[q]  # force units (eq. 2)
            rmax = max(rmax, abs(rx), abs(ry), abs(rt))
            smax = max(smax, work.fscale[q])
            # size of the terms eq. 31 cancels: the residual's round-off level
            ki = m * (c_a * max(abs(work.dx[q]), abs(work.dy[q])) + c_a0 * max(abs(work.vx0[q]), abs(work.vy0[q]))
                      + 2.0 * max(abs(work.ax0[q]), abs(work.ay0[q])))
            kr = state.inertia[q] / state.r[q] * (c_a * abs(work.dth[q]) + c_a0 * abs(work.w0[q])
                                                  + 2.0 * abs(work.aw0[q]))
            kmax = max(kmax, ki, kr)
        ratio = rmax / smax if smax > 0.0 else 0.0
        if rmax <= tol * smax + DGEM_ROUNDOFF * kmax:
            converged = True
            break
        if it >= max_iter:
            break
        for q in range(n):
            if state.kind[q] == 0:
                work.dx[q] += h * (state.fx[q] - state.m[q] * state.ax[q]) / state.m[q]
                work.dy[q] += h * (state.fy[q] - state.m[q] * state.ay[q]) / state.m[q]
                work.dth[q] += h * (state.tq[q] - state.inertia[q] * state.aw[q]) / state.inertia[q]
    for k in range(npairs):
        pairs.hist[k, 0] = work.hist[k, 0]
        pairs.hist[k, 1] = work.hist[k, 1]
        pairs.touch[k] = work.touch[k]
    return OK, it, converged, ratio
