"""Observables (DESIGN.md section 2): per-step accumulation, per-sample values.

Every step adds to an accumulator ``acc`` (indices ``A_*``) over the current
sample interval; :func:`finish_sample` turns it into the sample's averages.
The energy ledger ``led`` (indices ``L_*``) is cumulative from t = 0.

Sample quantities (all means over the sample's steps unless noted):

* ``tau`` (eq. 48) ``= h / (2V) (sum_upper F1 - sum_lower F1)`` with F1 the x
  force exerted by the row discs on interior discs; ``sigma_yy`` likewise
  ``= h / (2V) (sum_lower F2 - sum_upper F2)`` (compression positive); N/m.
* ``tau_R`` (eq. 49) ``= -(1/V) sum m (v1 - gammadot y) v2`` and
  ``tau_R_total`` (eq. 51) ``= -(1/V) sum m v1 v2``; N/m.
* ``ke_density_trans``, ``ke_density_rot`` (eq. 40): ``(1/2V) sum m v^2`` and
  ``(1/2V) sum I w^2``; J/m^2.
* ``coordination``: touching contacts per interior disc, counting a
  disc-disc contact for both discs and a disc-row contact for the disc.
* ``ke_trans``, ``ke_rot`` (J): kinetic energy of the interior at the end.
* Ledger, cumulative (J): ``work`` W of the rows (trapezoid rule on the row
  power each step), ``elastic`` U of the touching contacts (end value),
  ``diss_viscous`` D_v (trapezoid rule on the dashpot power), ``diss_friction``
  D_f (slip increments), ``energy_residual = W - dK - dU - D_v - D_f``.
* DGEM: ``iterations_mean/max`` force evaluations per step, ``unconverged``
  steps that reached max_iter, ``residual_max`` the largest final residual
  ratio ``max |F| / max scale`` of the interval (eq. 36).
* ``impulse_x/y`` (N s): impulse of the rows on the interior (trapezoid rule,
  the integrators' own quadrature); ``momentum_x/y``: interior momentum.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .forces import S_DF, S_FXL, S_FXU, S_FYL, S_FYU, S_NC, S_NCI, S_OVL, S_PB, S_PV, S_U
from .state import State

# accumulator over one sample interval
A_N = 0  # steps
A_FXU, A_FXL, A_FYU, A_FYL = 1, 2, 3, 4
A_RS = 5  # sum m (v1 - gammadot y) v2
A_RST = 6  # sum m v1 v2
A_KT, A_KR = 7, 8  # kinetic energies (J)
A_NC = 9  # touching contacts
A_NCI = 10  # interior-interior contacts
A_IT = 11  # force evaluations
A_ITMAX = 12
A_UNCONV = 13  # unconverged DGEM steps
A_OVL = 14  # max overlap / smaller radius
A_RES = 15  # largest final DGEM residual ratio
N_ACC = 16

# cumulative ledger
L_W, L_DV, L_DF, L_JX, L_JY = 0, 1, 2, 3, 4
L_PB, L_PV, L_FBX, L_FBY = 5, 6, 7, 8  # last evaluation's row power, dashpot power, row force
L_K0, L_U0 = 9, 10  # initial kinetic and elastic energy
L_TOUCHED = 11  # 1 once any contact was made (two-disc stop rule)
L_K, L_U = 12, 13  # kinetic and elastic energy after the last step
N_LED = 14


@njit(cache=True)
def _kinetic(st: State):
    """Translational and rotational kinetic energy of the interior (J)."""
    kt = 0.0
    kr = 0.0
    for q in range(st.x.shape[0]):
        if st.kind[q] == 0:
            kt += 0.5 * st.m[q] * (st.vx[q] * st.vx[q] + st.vy[q] * st.vy[q])
            kr += 0.5 * st.inertia[q] * st.w[q] * st.w[q]
    return kt, kr


@njit(cache=True)
def _ledger_start(st: State, sums, led):
    """Initialise the ledger from the set-up force evaluation."""
    for s in range(led.shape[0]):
        led[s] = 0.0
    kt, kr = _kinetic(st)
    led[L_K0] = kt + kr
    led[L_U0] = sums[S_U]
    led[L_K] = kt + kr
    led[L_U] = sums[S_U]
    led[L_PB] = sums[S_PB]
    led[L_PV] = sums[S_PV]
    led[L_FBX] = sums[S_FXU] + sums[S_FXL]
    led[L_FBY] = sums[S_FYU] + sums[S_FYL]


@njit(cache=True)
def _accumulate(st: State, sums, dt, rate, reynolds, its, converged, ratio, acc, led):
    """Add one committed step to the sample accumulator and the ledger."""
    fbx = sums[S_FXU] + sums[S_FXL]
    fby = sums[S_FYU] + sums[S_FYL]
    half = 0.5 * dt
    led[L_W] += half * (led[L_PB] + sums[S_PB])
    led[L_DV] += half * (led[L_PV] + sums[S_PV])
    led[L_DF] += sums[S_DF]
    led[L_JX] += half * (led[L_FBX] + fbx)
    led[L_JY] += half * (led[L_FBY] + fby)
    led[L_PB] = sums[S_PB]
    led[L_PV] = sums[S_PV]
    led[L_FBX] = fbx
    led[L_FBY] = fby
    if sums[S_NC] > 0:
        led[L_TOUCHED] = 1.0
    acc[A_N] += 1.0
    acc[A_FXU] += sums[S_FXU]
    acc[A_FXL] += sums[S_FXL]
    acc[A_FYU] += sums[S_FYU]
    acc[A_FYL] += sums[S_FYL]
    acc[A_NC] += sums[S_NC]
    acc[A_NCI] += sums[S_NCI]
    acc[A_OVL] = max(acc[A_OVL], sums[S_OVL])
    acc[A_IT] += its
    acc[A_ITMAX] = max(acc[A_ITMAX], its)
    if not converged:
        acc[A_UNCONV] += 1.0
    acc[A_RES] = max(acc[A_RES], ratio)
    if reynolds:
        rs = 0.0
        rst = 0.0
        for q in range(st.x.shape[0]):
            if st.kind[q] == 0:
                mv2 = st.m[q] * st.vy[q]
                rs += (st.vx[q] - rate * st.y[q]) * mv2
                rst += st.vx[q] * mv2
        acc[A_RS] += rs
        acc[A_RST] += rst
    kt, kr = _kinetic(st)
    acc[A_KT] += kt
    acc[A_KR] += kr
    led[L_K] = kt + kr
    led[L_U] = sums[S_U]


SERIES_COLUMNS = (
    "t", "step", "strain", "tau", "sigma_yy", "tau_R", "tau_R_total",
    "ke_trans", "ke_rot", "ke_density_trans", "ke_density_rot", "coordination",
    "work", "elastic", "diss_viscous", "diss_friction", "energy_residual",
    "impulse_x", "impulse_y", "momentum_x", "momentum_y",
    "overlap_max", "iterations_mean", "iterations_max", "unconverged", "residual_max",
)


def finish_sample(acc: np.ndarray, led: np.ndarray, st: State, *, step: int, dt: float, rate: float,
                  height: float, area: float, n_interior: int, reynolds: bool) -> dict[str, float]:
    """One row of ``series.csv`` from a finished sample interval.

    ``area`` is V (m^2), ``height`` h (m).  Stresses are N/m (2D).
    """
    nsteps = max(acc[A_N], 1.0)
    inner = st.kind == 0
    kt = float(0.5 * np.sum(st.m[inner] * (st.vx[inner] ** 2 + st.vy[inner] ** 2)))
    kr = float(0.5 * np.sum(st.inertia[inner] * st.w[inner] ** 2))
    t = step * dt
    c = height / (2.0 * area)
    elastic = float(led[L_U])
    residual = float(led[L_W] - (kt + kr - led[L_K0]) - (elastic - led[L_U0]) - led[L_DV] - led[L_DF])
    nan = math.nan
    return {
        "t": t,
        "step": step,
        "strain": rate * t,
        "tau": c * (acc[A_FXU] - acc[A_FXL]) / nsteps,
        "sigma_yy": c * (acc[A_FYL] - acc[A_FYU]) / nsteps,
        "tau_R": -acc[A_RS] / (area * nsteps) if reynolds else nan,
        "tau_R_total": -acc[A_RST] / (area * nsteps) if reynolds else nan,
        "ke_trans": kt,
        "ke_rot": kr,
        "ke_density_trans": acc[A_KT] / (area * nsteps),
        "ke_density_rot": acc[A_KR] / (area * nsteps),
        "coordination": (2.0 * acc[A_NCI] + (acc[A_NC] - acc[A_NCI])) / (n_interior * nsteps),
        "work": float(led[L_W]),
        "elastic": elastic,
        "diss_viscous": float(led[L_DV]),
        "diss_friction": float(led[L_DF]),
        "energy_residual": residual,
        "impulse_x": float(led[L_JX]),
        "impulse_y": float(led[L_JY]),
        "momentum_x": float(np.sum(st.m[inner] * st.vx[inner])),
        "momentum_y": float(np.sum(st.m[inner] * st.vy[inner])),
        "overlap_max": float(acc[A_OVL]),
        "iterations_mean": acc[A_IT] / nsteps,
        "iterations_max": acc[A_ITMAX],
        "unconverged": acc[A_UNCONV],
        "residual_max": acc[A_RES],
    }
