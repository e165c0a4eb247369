"""Time integrators: one descriptor each, and the compiled dispatch.

An integrator is a module with two kernels over the state tuples,
``_init(state, pairs, work, law, law_params, dt, L, skin, sums)`` (set-up force evaluation)
and ``_step(state, pairs, work, law, law_params, dt, L, skin, step, params, sums)`` (one step
of size dt; the dispatch :func:`_step` returns ``(status, force evaluations,
converged, residual ratio, linear-solver products, frozen contacts)`` for
every integrator), and a :class:`Integrator` descriptor in
:data:`INTEGRATORS` that names its kernel id, its stability factor and its
own parameters.  Neither
kernel knows which contact law it calls: ``law`` and ``law_params`` pass through to
``forces._pair_forces``.  ``params`` is a :class:`~dgem.state.StepParams`,
built by the descriptor (:meth:`Integrator.step_params`) from its checked
values: every integrator reads its fields by name.

Adding an integrator: its module, one descriptor below, and one branch in
:func:`_init` and :func:`_step` (numba dispatches on an integer, not on a
function object, so that the compiled loop stays cacheable).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np
from numba import njit

from .. import config
from ..registry import Registry
from ..stability import explicit_limit, fixed_point_limit, newmark_limit
from ..state import Pairs, State, StepParams, Work
from . import picard as _picard
from . import newton as _newton
from . import verlet as _verlet

VERLET, PICARD, NEWTON, HHT = 0, 1, 2, 3


class ParamError(ValueError):
    """An integrator parameter out of its range; raised before any work."""


@dataclass(frozen=True)
class Param:
    """One numerical parameter of an integrator.

    ``low`` / ``high`` bound the allowed values (``low_open`` / ``high_open``
    exclude the bound itself); ``integer`` values must be whole numbers;
    ``option`` is the CLI flag that sets it.
    """

    name: str
    default: float
    low: float
    high: float
    low_open: bool = True
    high_open: bool = True
    integer: bool = False
    option: str = ""
    help: str = ""

    def allowed(self) -> str:
        fmt = "d" if self.integer else "g"
        lo = ("(" if self.low_open else "[") + format(int(self.low) if self.integer else self.low, fmt)
        hi = ("inf" if math.isinf(self.high) else format(int(self.high) if self.integer else self.high, fmt)) \
            + (")" if self.high_open or math.isinf(self.high) else "]")
        return ("an integer in " if self.integer else "in ") + f"{lo}, {hi}"

    def check(self, value: Any) -> float | int:
        bad = isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating))
        if not bad and self.integer and not float(value).is_integer():
            bad = True
        if not bad:
            v = float(value)
            bad = not math.isfinite(v) or v < self.low or v > self.high or (self.low_open and v == self.low) \
                or (self.high_open and v == self.high)
        if bad:
            raise ParamError(f"{self.name} = {value!r}: must be {self.allowed()}")
        return int(value) if self.integer else float(value)


@dataclass(frozen=True)
class Integrator:
    """A native time integrator.

    ``kernel`` is its branch in :func:`_init` / :func:`_step`;
    ``stability_factor`` the largest stable ``omega_max dt`` of its linear
    theory, undamped, and ``damped_limit`` the same as a function of the
    damping ratio of the mode (docs/physics.md, section on stability);
    ``params`` its own numerical parameters (every one is part of the run key).
    """

    name: str
    kernel: int
    stability_factor: float
    damped_limit: Callable[[float], float]
    params: tuple[Param, ...] = ()
    summary: str = ""
    #: packages whose code determines this integrator's results (in the run key)
    sources: tuple[str, ...] = ("dgem",)
    #: Krylov basis size of its linear solver (0: it has none)
    krylov: int = 0
    #: an implicit step, which needs the start-of-step and trial scratch (state.make_work)
    implicit: bool = True

    def resolve_params(self, given: Mapping[str, Any] | None = None) -> dict[str, float | int]:
        """Every parameter, from ``given`` (None entries: the default),
        checked against its range; an unknown name is refused."""
        given = {k: v for k, v in (given or {}).items() if v is not None}
        names = {p.name for p in self.params}
        for k in given:
            if k not in names:
                raise ParamError(f"{k}: not a parameter of {self.name} "
                                 f"(its parameters: {', '.join(sorted(names)) or 'none'})")
        return {p.name: p.check(given.get(p.name, p.default)) for p in self.params}

    def step_params(self, values: Mapping[str, float | int]) -> StepParams:
        """The compiled step's parameters from :meth:`resolve_params`' values
        (a field this integrator does not declare is 0); the scheme's Newmark
        ``beta``, ``gamma`` from HHT's ``alpha`` where it has one, else the
        paper's linear acceleration (1/6, 1/2, eqs. 26-27)."""
        alpha = float(values.get("alpha", 0.0))
        if self.kernel == HHT:
            beta, gamma = 0.25 * ((1.0 - alpha) * (1.0 - alpha)), 0.5 - alpha
        else:
            beta, gamma = 1.0 / 6.0, 0.5
        return StepParams(float(values.get("tol", 0.0)), int(values.get("max_iter", 0)), beta, gamma, alpha,
                          float(values.get("eta", 0.0)), int(values.get("max_matvec", 0)),
                          bool(values.get("global_test", 0)))


#: the Newton-Krylov solver's parameters (docs/dgem-step.md), shared by its schemes
_NEWTON_PARAMS = (
    Param("tol", config.DGEM_TOL, 0.0, 1.0, option="--tol", help="relative residual tolerance"),
    Param("max_iter", config.NEWTON_MAX_ITER, 1, config.MAX_COUNT, low_open=False, high_open=False, integer=True, option="--max-iter",
          help="force evaluations per step"),
    Param("eta", config.NEWTON_ETA, config.NEWTON_ETA_MIN, 1.0, low_open=False, option="--eta",
          help="relative residual of each linear solve (inexact Newton)"),
    Param("max_matvec", config.NEWTON_MAX_MATVEC, 1, config.MAX_COUNT, low_open=False, high_open=False, integer=True,
          option="--max-matvec", help="matrix-vector products per linear solve"),
    Param("global_test", 0, 0, 1, low_open=False, high_open=False, integer=True, option="--global-test",
          help="1: stop on the fixed-point solver's global test instead of the per-disc one"),
)

INTEGRATORS = Registry("method", [
    Integrator("verlet", VERLET, config.EXPLICIT_STABILITY, explicit_limit, implicit=False,
               summary="velocity Verlet in LAMMPS fix nve/sphere order (explicit DEM)"),
    # the reference: the paper's equations solved to tolerance (a method is called what its backend is called)
    Integrator("dgem", NEWTON, newmark_limit(1.0 / 6.0, 0.5), lambda z: newmark_limit(1.0 / 6.0, 0.5),
               params=_NEWTON_PARAMS, krylov=config.NEWTON_KRYLOV,
               summary="the paper's implicit step, eqs. 26-37, solved by Newton-Krylov"),
    Integrator("dgem-picard", PICARD, config.DGEM_STABILITY, fixed_point_limit, params=(
        Param("tol", config.DGEM_TOL, 0.0, 1.0, option="--tol", help="relative residual tolerance"),
        Param("max_iter", config.DGEM_MAX_ITER, 1, config.MAX_COUNT, low_open=False, high_open=False, integer=True, option="--max-iter",
              help="force evaluations per step"),
    ), summary="the paper's implicit step, eqs. 26-38, fixed-point iteration of eq. 38"),
    Integrator("dgem-hht", HHT, math.inf, lambda z: math.inf, params=(
        *_NEWTON_PARAMS,
        Param("alpha", 0.0, -1.0 / 3.0, 0.0, low_open=False, high_open=False, option="--alpha",
              help="HHT weight (0: Newmark beta 1/4, average acceleration)"),
    ), krylov=config.NEWTON_KRYLOV,
       summary="DGEM's step with beta = (1 - alpha)^2 / 4, gamma = 1/2 - alpha (HHT-alpha; 0: average "
               "acceleration), by Newton-Krylov: unconditionally stable for linear contacts"),
], renamed={"dgem-newton": "dgem"})


@njit(cache=True)
def _init(kernel, state: State, pairs: Pairs, work: Work, law, law_params, dt, L, skin, sums):
    """Set-up force evaluation of integrator ``kernel``; returns a status."""
    if kernel == VERLET:
        return _verlet._init(state, pairs, work, law, law_params, dt, L, skin, sums)
    return _picard._init(state, pairs, work, law, law_params, dt, L, skin, sums)


@njit(cache=True, inline="always")
def _step(kernel, state: State, pairs: Pairs, work: Work, law, law_params, dt, L, skin, step, params: StepParams,
          sums):
    """One step of integrator ``kernel`` to ``step`` (time step*dt, s).

    Returns (status, force evaluations, converged, residual ratio, linear
    solver products, frozen contacts)."""
    if kernel == VERLET:
        return _verlet._step(state, pairs, work, law, law_params, dt, L, skin, step, sums), 1, True, 0.0, 0, 0
    if kernel == PICARD:
        code, its, conv, ratio = _picard._step(state, pairs, work, law, law_params, dt, L, skin, step, params.tol,
                                             params.max_iter, sums)
        return code, its, conv, ratio, 0, 0
    return _newton._step(state, pairs, work, law, law_params, dt, L, skin, step, params, sums)
