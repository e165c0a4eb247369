"""Observables (docs/physics.md): per-step accumulation, per-sample values.

Every step adds to an accumulator ``accumulator`` (a record of ACCUMULATOR) over the current
sample interval; :func:`native_raw` reads it out as the per-sample raw
quantities that every backend provides, and :func:`series_row` turns those
into the sample's row (the one place where the stresses are evaluated).
The energy ledger ``ledger`` (a record of LEDGER) is cumulative from t = 0.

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
  ratio ``max |F| / max scale`` of the interval (eq. 36); the Newton
  solver's ``matvecs_mean`` preconditioned products per step and
  ``frozen_contacts`` (contacts frozen open within a step, summed).
* ``stale_resumes``: contacts that started from a stale shear history (the
  ``liggghts`` law keeps it after opening until the next neighbour rebuild).
* ``impulse_x/y`` (N s): impulse of the rows on the interior (trapezoid rule,
  the integrators' own quadrature); ``momentum_x/y``: interior momentum.
* ``tau_contact`` ``= -(1/V) sum_contacts (y_i - y_j) f_x`` (f the force on
  i; N/m): the contact part of the volume-averaged shear stress, whose
  kinetic part is ``tau_R_total``; ``moment_xy`` ``G = sum m y v1`` (kg
  m^2/s, end value) over the interior.  By the virial theorem (d/dt of G),
  ``tau = tau_R_total + tau_contact + (1/V) dG/dt`` at every instant, so
  over a window of length T eq. 48's mean exceeds the volume average's by
  ``(G_end - G_start) / (V T)``: zero only in a steady state
  (docs/physics.md, "Eq. 48 and the volume average").
"""
from __future__ import annotations


import numpy as np
from numba import njit, prange

from .state import State, chunk_count, float_fields

#: the accumulator over one sample interval, one record (state.record):
#: sums over the sample's steps of what RAW_FIELDS names alike: ``steps``;
#: the rows' forces on the interior ``fxu, fxl, fyu, fyl`` (N); the
#: Reynolds sums ``rs, rst``; the kinetic energies ``kt_sum, kr_sum`` (J);
#: the touching ``contacts`` and ``interior_contacts`` (interior-interior);
#: ``its`` force evaluations; ``unconv`` unconverged DGEM steps; ``stale``
#: contacts resumed from a stale history; ``matvecs`` the Newton solver's
#: preconditioned matrix-vector products and ``frozen`` its contacts frozen
#: open within a step; ``virial_xy`` sum over contacts of (y_i - y_j) f_x on
#: i (N m); and maxima over them: ``itmax`` evaluations in a step,
#: ``overlap_max`` over the smaller radius, ``resmax`` the largest final DGEM
#: residual ratio
ACCUMULATOR = float_fields("steps", "fxu", "fxl", "fyu", "fyl", "rs", "rst", "kt_sum", "kr_sum", "contacts",
                      "interior_contacts", "its", "itmax", "unconv", "overlap_max", "resmax", "stale", "matvecs",
                      "frozen", "virial_xy")

#: the cumulative ledger, one record: ``work`` of the rows, ``diss_viscous``
#: and ``diss_friction`` (J), the rows' impulse ``impulse_x, impulse_y`` (N
#: s); the last evaluation's ``row_power``, dashpot ``viscous_power`` (W) and
#: row force ``row_fx, row_fy`` (N), for the trapezoid rule; the initial
#: kinetic and elastic energies ``ke0, elastic0``; ``touched`` 1 once any
#: contact was made (the two-disc stop rule); the kinetic and elastic
#: energies after the last step ``ke, elastic`` (J)
LEDGER = float_fields("work", "diss_viscous", "diss_friction", "impulse_x", "impulse_y", "row_power", "viscous_power",
                 "row_fx", "row_fy", "ke0", "elastic0", "touched", "ke", "elastic")


@njit(cache=True, _nrt=False)
def _disc_range(m, inertia, vx, vy, w, y, kind, slot, rate, reynolds, t0, t1, out, c):
    """Sums over the interior discs of ranks t0..t1-1, in rank order, into
    ``out[c]`` (a record of state.DISC_SUMS): translational and rotational
    kinetic energy ``kt, kr`` (J) and, when ``reynolds``, ``rs`` = sum m (v1 -
    rate y) v2 and ``rst`` = sum m v1 v2 (kg m^2/s^2).  Arrays (N,) of State; ``slot`` (N,) the slot of each rank
    (Pairs.slot); rate (1/s)."""
    kt = 0.0
    kr = 0.0
    rs = 0.0
    rst = 0.0
    for t in range(t0, t1):
        q = slot[t]
        if kind[q] == 0:
            kt += 0.5 * m[q] * (vx[q] * vx[q] + vy[q] * vy[q])
            kr += 0.5 * inertia[q] * w[q] * w[q]
            if reynolds:
                mv2 = m[q] * vy[q]
                rs += (vx[q] - rate * y[q]) * mv2
                rst += vx[q] * mv2
    part = out[c]
    part.kt = kt
    part.kr = kr
    part.rs = rs
    part.rst = rst


@njit(cache=True, parallel=True)
def _disc_parts(m, inertia, vx, vy, w, y, kind, slot, rate, reynolds, parts, out):
    """:func:`_disc_range` of ``parts`` equal ranges of ranks, over threads (prange)."""
    n = m.shape[0]
    for c in prange(parts):
        _disc_range(m, inertia, vx, vy, w, y, kind, slot, rate, reynolds, c * n // parts, (c + 1) * n // parts,
                    out, c)


@njit(cache=True, _nrt=False)
def _disc_sums(state: State, slot, rate, reynolds, out):
    """The sums of :func:`_disc_range` over every interior disc, returned as
    ``(kt, kr, rs, rst)``; ``out`` (K,) records of state.DISC_SUMS, scratch (Chunks.discs).

    A cell of one chunk sums in rank order.  A cell of several chunks
    (state.chunk_count) sums each chunk's ranks on its own thread and adds
    the chunks' sums in chunk order: the same bits on any thread count and
    in any slots (docs/architecture.md, "Threads")."""
    n = state.x.shape[0]
    parts = chunk_count(n)
    if parts == 1:
        _disc_range(state.m, state.inertia, state.vx, state.vy, state.w, state.y, state.kind, slot, rate, reynolds, 0,
                    n, out, 0)
    else:
        _disc_parts(state.m, state.inertia, state.vx, state.vy, state.w, state.y, state.kind, slot, rate, reynolds,
                    parts, out)
    kt = out[0].kt
    kr = out[0].kr
    rs = out[0].rs
    rst = out[0].rst
    for c in range(1, parts):
        kt += out[c].kt
        kr += out[c].kr
        rs += out[c].rs
        rst += out[c].rst
    return kt, kr, rs, rst


@njit(cache=True, _nrt=False)
def _ledger_start(state: State, slot, sums, ledger, discs):
    """Initialise the ledger from the set-up force evaluation (``slot``,
    ``discs`` as in :func:`_disc_sums`)."""
    ledger.work = 0.0
    ledger.diss_viscous = 0.0
    ledger.diss_friction = 0.0
    ledger.impulse_x = 0.0
    ledger.impulse_y = 0.0
    ledger.touched = 0.0
    kt, kr, _, _ = _disc_sums(state, slot, 0.0, False, discs)
    ledger.ke0 = kt + kr
    ledger.elastic0 = sums.elastic
    ledger.ke = kt + kr
    ledger.elastic = sums.elastic
    ledger.row_power = sums.row_power
    ledger.viscous_power = sums.viscous_power
    ledger.row_fx = sums.fxu + sums.fxl
    ledger.row_fy = sums.fyu + sums.fyl


@njit(cache=True, _nrt=False)
def _accumulate(state: State, slot, sums, dt, rate, reynolds, its, converged, ratio, matvecs, frozen, accumulator,
                ledger, discs):
    """Add one committed step to the sample accumulator and the ledger
    (the sums over discs by :func:`_disc_sums`, ``slot`` and ``discs`` as there)."""
    fbx = sums.fxu + sums.fxl
    fby = sums.fyu + sums.fyl
    half = 0.5 * dt
    ledger.work += half * (ledger.row_power + sums.row_power)
    ledger.diss_viscous += half * (ledger.viscous_power + sums.viscous_power)
    ledger.diss_friction += sums.friction
    ledger.impulse_x += half * (ledger.row_fx + fbx)
    ledger.impulse_y += half * (ledger.row_fy + fby)
    ledger.row_power = sums.row_power
    ledger.viscous_power = sums.viscous_power
    ledger.row_fx = fbx
    ledger.row_fy = fby
    if sums.contacts > 0:
        ledger.touched = 1.0
    accumulator.steps += 1.0
    accumulator.fxu += sums.fxu
    accumulator.fxl += sums.fxl
    accumulator.fyu += sums.fyu
    accumulator.fyl += sums.fyl
    accumulator.contacts += sums.contacts
    accumulator.interior_contacts += sums.interior_contacts
    accumulator.overlap_max = max(accumulator.overlap_max, sums.overlap_max)
    accumulator.its += its
    accumulator.itmax = max(accumulator.itmax, its)
    if not converged:
        accumulator.unconv += 1.0
    accumulator.resmax = max(accumulator.resmax, ratio)
    accumulator.matvecs += matvecs
    accumulator.frozen += frozen
    accumulator.stale += sums.stale
    accumulator.virial_xy += sums.virial_xy
    kt, kr, rs, rst = _disc_sums(state, slot, rate, reynolds, discs)
    if reynolds:
        accumulator.rs += rs
        accumulator.rst += rst
    accumulator.kt_sum += kt
    accumulator.kr_sum += kr
    ledger.ke = kt + kr
    ledger.elastic = sums.elastic


SERIES_COLUMNS = (
    "t", "step", "strain", "tau", "sigma_yy", "tau_R", "tau_R_total",
    "ke_trans", "ke_rot", "ke_density_trans", "ke_density_rot", "coordination",
    "work", "elastic", "diss_viscous", "diss_friction", "energy_residual",
    "impulse_x", "impulse_y", "momentum_x", "momentum_y",
    "overlap_max", "iterations_mean", "iterations_max", "unconverged", "residual_max", "stale_resumes",
    "matvecs_mean", "frozen_contacts", "tau_contact", "moment_xy",
)


#: Per-sample raw quantities every backend provides (native from its
#: accumulators, engines from their in-engine reductions); sums are over the
#: sample's steps, "end" values at its last step, ledger values cumulative.
#: A backend that cannot provide one gives NaN.
RAW_FIELDS = (
    "steps",  # steps in the sample
    "fxu", "fxl", "fyu", "fyl",  # sums of the force exerted by each row on interior discs (N)
    "rs", "rst",  # sums of sum m (v1 - gammadot y) v2 and sum m v1 v2 (kg m^2/s^2)
    "kt_sum", "kr_sum",  # sums of the interior's kinetic energies (J)
    "contact_ends",  # sum over steps of the interior discs' contact counts
    "ke_trans", "ke_rot", "px", "py",  # end values (J, kg m/s)
    "work", "elastic", "diss_viscous", "diss_friction", "ke0", "elastic0",  # ledger (J)
    "impulse_x", "impulse_y",  # cumulative impulse of the rows (N s)
    "overlap_max", "its", "itmax", "unconv", "resmax",
    "stale",  # contacts that resumed a stale shear history (liggghts law)
    "matvecs", "frozen",  # the Newton solver's linear-solver products and frozen contacts (sums)
    "virial_xy",  # sum over steps of sum over contacts of (y_i - y_j) f_x on i (N m; NaN where not reduced)
    "moment_xy",  # end value of sum m y vx over the interior (kg m^2/s)
)


def native_raw(accumulator: np.void, ledger: np.void, state: State) -> dict[str, float]:
    """Raw sample quantities of a native run from its accumulator and ledger
    (records of ACCUMULATOR and LEDGER) and state, its discs in the order
    of their ranks (the end values are sums over them: _Runner.ranked_state)."""
    inner = state.kind == 0
    return {
        **{f: accumulator[f] for f in ("steps", "fxu", "fxl", "fyu", "fyl", "rs", "rst", "kt_sum", "kr_sum")},
        "contact_ends": accumulator["contacts"] + accumulator["interior_contacts"],  # 2 per disc-disc contact, 1 per disc-row contact
        "ke_trans": float(0.5 * np.sum(state.m[inner] * (state.vx[inner] ** 2 + state.vy[inner] ** 2))),
        "ke_rot": float(0.5 * np.sum(state.inertia[inner] * state.w[inner] ** 2)),
        "px": float(np.sum(state.m[inner] * state.vx[inner])), "py": float(np.sum(state.m[inner] * state.vy[inner])),
        **{f: ledger[f] for f in ("work", "elastic", "diss_viscous", "diss_friction", "ke0", "elastic0", "impulse_x",
                                  "impulse_y")},
        **{f: accumulator[f] for f in ("overlap_max", "its", "itmax", "unconv", "resmax", "stale", "matvecs", "frozen",
                                       "virial_xy")},
        "moment_xy": float(np.sum(state.m[inner] * state.y[inner] * state.vx[inner])),
    }


def series_row(raw: dict[str, float], *, step: int, dt: float, rate: float, height: float, area: float,
               n_interior: int) -> dict[str, float]:
    """One row of ``series.csv`` from a sample's raw quantities (any backend).

    ``area`` is V (m^2), ``height`` h (m).  Stresses are N/m (2D).  The one
    place where eqs. 40, 48, 49 and 51 are evaluated.
    """
    n = max(float(raw["steps"]), 1.0)
    t = step * dt
    c = height / (2.0 * area)
    kt, kr = float(raw["ke_trans"]), float(raw["ke_rot"])
    residual = float(raw["work"] - (kt + kr - raw["ke0"]) - (raw["elastic"] - raw["elastic0"])
                     - raw["diss_viscous"] - raw["diss_friction"])
    return {
        "t": t,
        "step": step,
        "strain": rate * t,
        "tau": c * (raw["fxu"] - raw["fxl"]) / n,
        "sigma_yy": c * (raw["fyl"] - raw["fyu"]) / n,
        "tau_R": -raw["rs"] / (area * n),
        "tau_R_total": -raw["rst"] / (area * n),
        "ke_trans": kt,
        "ke_rot": kr,
        "ke_density_trans": raw["kt_sum"] / (area * n),
        "ke_density_rot": raw["kr_sum"] / (area * n),
        "coordination": raw["contact_ends"] / (n_interior * n),
        "work": float(raw["work"]),
        "elastic": float(raw["elastic"]),
        "diss_viscous": float(raw["diss_viscous"]),
        "diss_friction": float(raw["diss_friction"]),
        "energy_residual": residual,
        "impulse_x": float(raw["impulse_x"]),
        "impulse_y": float(raw["impulse_y"]),
        "momentum_x": float(raw["px"]),
        "momentum_y": float(raw["py"]),
        "overlap_max": float(raw["overlap_max"]),
        "iterations_mean": raw["its"] / n,
        "iterations_max": float(raw["itmax"]),
        "unconverged": float(raw["unconv"]),
        "residual_max": float(raw["resmax"]),
        "stale_resumes": float(raw["stale"]),
        "matvecs_mean": raw["matvecs"] / n,
        "frozen_contacts": float(raw["frozen"]),
        "tau_contact": -raw["virial_xy"] / (area * n),
        "moment_xy": float(raw["moment_xy"]),
    }
