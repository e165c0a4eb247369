"""Time integrators: one descriptor each, and the compiled dispatch.

An integrator is a module with two kernels over the state tuples,
``_init(st, nb, wk, law, prm, dt, L, skin, sums)`` (set-up force evaluation)
and ``_step(st, nb, wk, law, prm, dt, L, skin, step, iprm, sums)`` (one step
of size dt, returning ``(status, force evaluations, converged, residual
ratio)``), and a :class:`Integrator` descriptor in :data:`INTEGRATORS` that
names its kernel id, its stability factor and its own parameters.  Neither
kernel knows which contact law it calls: ``law`` and ``prm`` pass through to
``forces._pair_forces``.  ``iprm`` is the integrator's parameter vector, in
the order its descriptor declares them.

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
from ..stability import explicit_limit, fixed_point_limit
from ..state import Pairs, State, Work
from . import dgem as _dgem
from . import verlet as _verlet

VERLET, DGEM = 0, 1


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
        lo = ("(" if self.low_open else "[") + f"{self.low:g}"
        hi = ("inf" if math.isinf(self.high) else f"{self.high:g}") + (")" if self.high_open or math.isinf(self.high)
                                                                      else "]")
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

    def vector(self, values: Mapping[str, float | int]) -> np.ndarray:
        """The compiled step's ``iprm``: values in declared order (float64)."""
        return np.array([float(values[p.name]) for p in self.params], dtype=np.float64)


INTEGRATORS = Registry("method", [
    Integrator("verlet", VERLET, config.EXPLICIT_STABILITY, explicit_limit,
               summary="velocity Verlet in LAMMPS fix nve/sphere order (explicit DEM)"),
    Integrator("dgem", DGEM, config.DGEM_STABILITY, fixed_point_limit, params=(
        Param("tol", config.DGEM_TOL, 0.0, 1.0, option="--tol", help="relative residual tolerance"),
        Param("max_iter", config.DGEM_MAX_ITER, 1, math.inf, low_open=False, integer=True, option="--max-iter",
              help="force evaluations per step"),
    ), summary="the paper's implicit step, eqs. 26-38, fixed-point iteration of eq. 38"),
])


@njit(cache=True)
def _init(kernel, st: State, nb: Pairs, wk: Work, law, prm, dt, L, skin, sums):
    """Set-up force evaluation of integrator ``kernel``; returns a status."""
    if kernel == VERLET:
        return _verlet._init(st, nb, wk, law, prm, dt, L, skin, sums)
    return _dgem._init(st, nb, wk, law, prm, dt, L, skin, sums)


@njit(cache=True)
def _step(kernel, st: State, nb: Pairs, wk: Work, law, prm, dt, L, skin, step, iprm, sums):
    """One step of integrator ``kernel`` to ``step`` (time step*dt, s).

    Returns (status, force evaluations, converged, residual ratio)."""
    if kernel == VERLET:
        return _verlet._step(st, nb, wk, law, prm, dt, L, skin, step, sums), 1, True, 0.0
    return _dgem._step(st, nb, wk, law, prm, dt, L, skin, step, iprm[0], int(iprm[1]), sums)
