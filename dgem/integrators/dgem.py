"""Dynamic Granular Element Method step (paper section 2.2, eqs. 26-38), in 2D.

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
from .status import OK, OVERFLOW


@njit(cache=True)
def _init(st: State, nb: Pairs, wk: Work, law, prm, dt, L, skin, sums):
    """Build the pair list, evaluate the initial forces (no history update)
    and set the initial accelerations ``A0 = M^-1 F``.  Returns a status."""
    npairs = _rebuild(st, nb, L, skin)
    if npairs > nb.i.shape[0]:
        return OVERFLOW
    _state_forces(st, nb, wk, law, prm, dt, False, sums)
    for q in range(st.x.shape[0]):
        if st.kind[q] == 0:
            st.ax[q] = st.fx[q] / st.m[q]
            st.ay[q] = st.fy[q] / st.m[q]
            st.aw[q] = st.tq[q] / st.inertia[q]
        else:
            st.ax[q] = 0.0
            st.ay[q] = 0.0
            st.aw[q] = 0.0
    return OK


@njit(cache=True)
def _begin(st: State, nb: Pairs, wk: Work, dt, L, skin, step):
    """Start of a step to ``step`` (shared by both DGEM solvers): rebuild the
    pair list when the predicted end positions leave the skin, store the
    start state ``X0, V0, A0`` in ``wk`` and the predictor ``dX = V0 dt + A0
    dt^2 / 2`` (rows: their prescribed increment).  False on list overflow."""
    n = st.x.shape[0]
    t1 = step * dt
    # rebuild when the predicted end positions leave the skin
    lim = 0.25 * skin * skin
    need = False
    for q in range(n):
        if st.kind[q] == 0:
            px = st.x[q] + st.vx[q] * dt + 0.5 * st.ax[q] * dt * dt
            py = st.y[q] + st.vy[q] * dt + 0.5 * st.ay[q] * dt * dt
        else:
            px = st.xw0[q] + st.vwall[q] * t1 - st.img[q] * L
            py = st.y[q]
        ddx = px - nb.xref[q]
        ddy = py - nb.yref[q]
        if ddx * ddx + ddy * ddy > lim:
            need = True
            break
    if need:
        if _rebuild(st, nb, L, skin) > nb.i.shape[0]:
            return False
    # step start (after any wrap) and predictor
    for q in range(n):
        wk.x0[q] = st.x[q]
        wk.y0[q] = st.y[q]
        wk.vx0[q] = st.vx[q]
        wk.vy0[q] = st.vy[q]
        wk.w0[q] = st.w[q]
        wk.ax0[q] = st.ax[q]
        wk.ay0[q] = st.ay[q]
        wk.aw0[q] = st.aw[q]
        if st.kind[q] == 0:
            wk.dx[q] = st.vx[q] * dt + 0.5 * st.ax[q] * dt * dt
            wk.dy[q] = st.vy[q] * dt + 0.5 * st.ay[q] * dt * dt
            wk.dth[q] = st.w[q] * dt + 0.5 * st.aw[q] * dt * dt
        else:
            wk.dx[q] = (st.xw0[q] + st.vwall[q] * t1 - st.img[q] * L) - st.x[q]
            wk.dy[q] = 0.0
            wk.dth[q] = 0.0
            wk.bx[q] = st.vwall[q]
            wk.by[q] = 0.0
            wk.bw[q] = 0.0
    return True


@njit(cache=True)
def _step(st: State, nb: Pairs, wk: Work, law, prm, dt, L, skin, step, tol, max_iter, sums):
    """Advance from step-1 to ``step``.

    Returns (status, force evaluations, converged, final residual ratio
    ``max |F| / max scale``)."""
    n = st.x.shape[0]
    if not _begin(st, nb, wk, dt, L, skin, step):
        return OVERFLOW, 0, False, 0.0
    c_v = 3.0 / dt
    c_a = 6.0 / (dt * dt)
    c_a0 = 6.0 / dt
    h = dt * dt / 6.0
    npairs = nb.n[0]
    it = 0
    converged = False
    ratio = 0.0
    while True:
        it += 1
        for q in range(n):
            st.x[q] = wk.x0[q] + wk.dx[q]
            st.y[q] = wk.y0[q] + wk.dy[q]
            if st.kind[q] == 0:
                st.vx[q] = c_v * wk.dx[q] - 2.0 * wk.vx0[q] - 0.5 * dt * wk.ax0[q]
                st.vy[q] = c_v * wk.dy[q] - 2.0 * wk.vy0[q] - 0.5 * dt * wk.ay0[q]
                st.w[q] = c_v * wk.dth[q] - 2.0 * wk.w0[q] - 0.5 * dt * wk.aw0[q]
                st.ax[q] = c_a * wk.dx[q] - c_a0 * wk.vx0[q] - 2.0 * wk.ax0[q]
                st.ay[q] = c_a * wk.dy[q] - c_a0 * wk.vy0[q] - 2.0 * wk.ay0[q]
                st.aw[q] = c_a * wk.dth[q] - c_a0 * wk.w0[q] - 2.0 * wk.aw0[q]
                wk.bx[q] = wk.dx[q] / dt
                wk.by[q] = wk.dy[q] / dt
                wk.bw[q] = wk.dth[q] / dt
        _trial_forces(st, nb, wk, law, prm, dt, False, 0.0, sums)
        rmax = 0.0
        smax = 0.0
        kmax = 0.0
        for q in range(n):
            if st.kind[q] != 0:
                continue
            m = st.m[q]
            rx = st.fx[q] - m * st.ax[q]
            ry = st.fy[q] - m * st.ay[q]
            rt = (st.tq[q] - st.inertia[q] * st.aw[q]) / st.r[q]  # force units (eq. 2)
            rmax = max(rmax, abs(rx), abs(ry), abs(rt))
            smax = max(smax, wk.fscale[q])
            # size of the terms eq. 31 cancels: the residual's round-off level
            ki = m * (c_a * max(abs(wk.dx[q]), abs(wk.dy[q])) + c_a0 * max(abs(wk.vx0[q]), abs(wk.vy0[q]))
                      + 2.0 * max(abs(wk.ax0[q]), abs(wk.ay0[q])))
            kr = st.inertia[q] / st.r[q] * (c_a * abs(wk.dth[q]) + c_a0 * abs(wk.w0[q]) + 2.0 * abs(wk.aw0[q]))
            kmax = max(kmax, ki, kr)
        ratio = rmax / smax if smax > 0.0 else 0.0
        if rmax <= tol * smax + DGEM_ROUNDOFF * kmax:
            converged = True
            break
        if it >= max_iter:
            break
        for q in range(n):
            if st.kind[q] == 0:
                wk.dx[q] += h * (st.fx[q] - st.m[q] * st.ax[q]) / st.m[q]
                wk.dy[q] += h * (st.fy[q] - st.m[q] * st.ay[q]) / st.m[q]
                wk.dth[q] += h * (st.tq[q] - st.inertia[q] * st.aw[q]) / st.inertia[q]
    for k in range(npairs):
        nb.hist[k, 0] = wk.hist[k, 0]
        nb.hist[k, 1] = wk.hist[k, 1]
        nb.touch[k] = wk.touch[k]
    return OK, it, converged, ratio
