"""The stepping loop: one compiled call advances an integrator over many steps,
accumulating observables every step and guarding against instability.

No Python runs per step; the driver (``run.py``) calls :func:`_advance` once
per sample interval (or less often) and handles output between calls.
"""
from __future__ import annotations

import math

from numba import njit

from .integrators import _step
from .integrators.status import NO_SOLVER_ARRAYS, OK, OVERFLOW
from .observables import _accumulate
from .state import Pairs, State, StepParams, Work

# loop status codes (integrator codes pass through)
SEPARATED = 1  # two-body run: every contact made has opened again
GROW = 2  # the pair list is nearly full: grow it and call again
NONFINITE = 11
OVERLAP = 12
ENERGY = 13
ESCAPED = 15

STATUS_TEXT = {
    OVERFLOW: "neighbour list overflow (pair count jumped past the capacity between rebuilds)",
    NONFINITE: "non-finite position, velocity or energy",
    OVERLAP: "contact overlap above the allowed fraction of a radius",
    ENERGY: "kinetic + elastic + dissipated energy grew beyond the energy put in",
    ESCAPED: "a disc left the cell (an interior disc beyond the rows, or a disc moving more than half the "
             "period in one step)",
    NO_SOLVER_ARRAYS: "internal: the implicit solver's scratch arrays were not allocated (make_work implicit, krylov)",
}


@njit(cache=True, _nrt=False)
def _escaped(state: State, dt, L) -> bool:
    """True when a disc has left the cell: an interior disc whose centre
    lies below the lower row's lowest disc or above the upper row's highest
    (a band only where both rows are: an impact on one row disc has none), or any disc whose speed carries it more than half the
    period ``L`` (m; 0, none) in one step ``dt`` (s), where the minimum
    image no longer finds its contacts.  Non-finite values are left to the
    NONFINITE guard."""
    n = state.x.shape[0]
    lo = math.inf
    hi = -math.inf
    for i in range(n):
        if state.kind[i] < 0:
            lo = min(lo, state.y[i])
        elif state.kind[i] > 0:
            hi = max(hi, state.y[i])
    reach = (0.5 * L / dt) ** 2 if L > 0.0 else math.inf
    for i in range(n):
        if state.kind[i] == 0 and (state.y[i] < lo or state.y[i] > hi) and lo <= hi:
            return True
        if state.vx[i] * state.vx[i] + state.vy[i] * state.vy[i] > reach:
            return True
    return False


@njit(cache=True)
def _advance(kernel, state: State, pairs: Pairs, work: Work, law, law_params, dt, L, skin, params: StepParams,
             step0, nsteps, rate, reynolds, stop_at_separation, max_overlap, growth, fill,
             sums, accumulator, ledger):
    """Advance ``nsteps`` steps from step ``step0`` with integrator ``kernel``.

    ``law``, ``law_params``: the contact law's code and parameters; ``params``:
    the integrator's (integrators.Integrator.step_params); dt (s);
    L period (m, 0 free); skin (m); rate shear rate (1/s); ``reynolds``:
    accumulate the Reynolds pass; the guards: ``max_overlap`` (fraction of a
    radius), ``growth`` (energy factor), ``fill`` (pair-list fill that asks
    for growth).  ``sums``, ``accumulator``, ``ledger``: records of
    state.SUMS, observables.ACCUMULATOR and observables.LEDGER (the
    reductions, the sample's accumulator and the ledger), updated in place.

    Returns ``(status, steps_done)``: status 0 when all steps were done,
    ``GROW`` / ``SEPARATED`` after a complete step, or an error code, in which
    case the state is that of the failing step (not usable).

    :func:`_escaped` is checked at the start and after every step that
    rebuilt the pair list: a disc cannot move more than skin / 2 without a
    rebuild, so one that leaves the cell is caught within skin / 2 of its
    border, at O(N) per rebuild, not per step.
    """
    cap = pairs.i.shape[0]
    if step0 == 0 and _escaped(state, dt, L):
        return ESCAPED, 0
    built = pairs.nbuild[0]
    for s in range(nsteps):
        step = step0 + s + 1
        code, its, conv, ratio, matvecs, frozen = _step(kernel, state, pairs, work, law, law_params, dt, L, skin, step,
                                                        params, sums)
        if code != OK:
            return code, s
        if pairs.nbuild[0] != built:
            built = pairs.nbuild[0]
            if _escaped(state, dt, L):
                return ESCAPED, s
        _accumulate(state, pairs.slot, sums, dt, rate, reynolds, its, conv, ratio, matvecs, frozen, accumulator,
                    ledger, work.chunks.discs)
        energy = ledger.ke + ledger.elastic
        if not math.isfinite(energy):
            return NONFINITE, s
        if sums.overlap_max > max_overlap:
            return OVERLAP, s
        # the energy now plus what the ledger says went out: more than growth
        # times what came in means the integrator made energy (docs/physics.md)
        if energy + ledger.diss_viscous + ledger.diss_friction > growth * (ledger.ke0 + ledger.elastic0
                                                                           + max(ledger.work, 0.0)) + 1e-300:
            return ENERGY, s
        if stop_at_separation and ledger.touched > 0 and sums.contacts == 0:
            return SEPARATED, s + 1
        if pairs.n[0] > fill * cap:
            return GROW, s + 1
    return OK, nsteps
