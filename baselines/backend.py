"""Every solver behind one call, and the backend descriptor.

A *solver* is a native integrator (``dgem.integrators.INTEGRATORS``) or an
engine (:data:`baselines.engine.ENGINES`); :func:`run` runs a scene with
either into a run folder, with the scene's own contact law (native) or the
engine's.  A *backend* (:class:`Backend`) is what campaigns, figures, the
bench and the stress test compare: a solver, the contact law its scenes are
built with, the solver's parameters, and how it is drawn and named.  The
list of backends, the registry, belongs to the top layer
(``harness.registry``); this module only defines what an entry is.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dgem import config, source_hash
from dgem.integrators import INTEGRATORS
from dgem.run import RunError, RunResult, resolve, run_key
from dgem.run import run as run_native
from dgem.scene import Scene
from dgem.stability import dt_limit

from . import engine as _engine
from .engine import ENGINES


def solver(name: str):
    """The descriptor of a native integrator or an engine (RunError-style
    one-line error for an unknown name)."""
    if name in INTEGRATORS:
        return INTEGRATORS[name]
    if name in ENGINES:
        return ENGINES[name]
    raise RunError(INTEGRATORS.unknown(name, allowed=[*INTEGRATORS, *ENGINES]))


def run(scene: Scene, method: str, out: str | Path, *, dt: float | None = None, allow_unstable_dt: bool = False,
        force: bool = False, progress: bool = False, resume: bool = True, **params) -> RunResult:
    """Run ``scene`` with any solver (``method``: an integrator or an engine)
    into the run folder ``out``.  ``params``: the solver's own parameters."""
    solver(method)  # one-line error for an unknown name
    if method in ENGINES:
        return _engine.run(scene, method, out, dt=dt, allow_unstable_dt=allow_unstable_dt, force=force, **params)
    return run_native(scene, method, out, dt=dt, allow_unstable_dt=allow_unstable_dt, force=force,
                      progress=progress, resume=resume, **params)


def tagged(registry, tag: str) -> list[str]:
    """Names of the registry's backends that carry ``tag``, in registry order."""
    names = [name for name, b in registry.items() if tag in b.tags]
    if not names:
        raise ValueError(f"tag = {tag!r}: no backend of the registry carries it")
    return names


@dataclass(frozen=True)
class Backend:
    """One backend of the comparison.

    Parameters
    ----------
    name : registry name (also the column and file name in reports).
    solver : a native integrator or an engine name (:func:`solver`).
    law : the contact law its scenes are built with; for an engine, leave
        it None (the engine's own law is used).
    params : the solver's parameters as (name, value) pairs (part of the run key).
    label, color, marker : how figures name and draw it.
    reference : the backend the others are compared against (one per registry).
    tags : the campaign profiles, bench and stress plans it takes part in
        (each profile or plan names a tag; :func:`tagged` finds its backends).
    """

    name: str
    solver: str
    law: str | None = None
    params: tuple[tuple[str, Any], ...] = ()
    label: str = ""
    color: str = "k"
    marker: str = "o"
    reference: bool = False
    tags: tuple[str, ...] = ()

    def __post_init__(self):
        desc = solver(self.solver)
        if self.solver in ENGINES and self.law not in (None, desc.law):
            raise ValueError(f"backend {self.name}: law = {self.law!r}, but {self.solver} runs {desc.law!r}")
        desc.resolve_params(dict(self.params))  # refuse unknown or out-of-range parameters now

    @property
    def descriptor(self):
        return solver(self.solver)

    @property
    def native(self) -> bool:
        """Runs a native integrator (has the energy ledger and the run guards)."""
        return self.solver in INTEGRATORS

    @property
    def contact_law(self) -> str:
        """The law of the scenes this backend runs."""
        if self.solver in ENGINES:
            return ENGINES[self.solver].law
        return self.law or config.DEFAULT_LAW

    @property
    def stability_factor(self) -> float:
        return self.descriptor.stability_factor

    def available(self) -> bool:
        return self.descriptor.available() if self.solver in ENGINES else True

    def dt_limit(self, scene: Scene) -> float:
        """The stability estimate of this backend's solver on ``scene`` (dashpots included)."""
        return dt_limit(scene, self.stability_factor, self.descriptor.damped_limit)

    def with_law(self, scene: Scene) -> Scene:
        """``scene`` with this backend's contact law."""
        return scene if scene.law == self.contact_law else scene.replace(law=self.contact_law)

    @property
    def code(self) -> str:
        """Hash of its solver's sources (part of every run key it makes)."""
        return source_hash(tuple(self.descriptor.sources))

    def key(self, scene: Scene, *, dt: float | None = None, allow_unstable_dt: bool = False) -> str:
        """The run key of ``scene`` under this backend (every parameter in it);
        ``allow_unstable_dt``: a dt above the stability estimate has one too."""
        return run_key(self.with_law(scene), resolve(scene, self.descriptor, dt=dt, params=dict(self.params),
                                                     allow_unstable_dt=allow_unstable_dt))

    def run(self, scene: Scene, out: str | Path, *, dt: float | None = None, allow_unstable_dt: bool = False,
            force: bool = False, progress: bool = False) -> RunResult:
        """Run ``scene`` (with this backend's law) into ``out``."""
        return run(self.with_law(scene), self.solver, out, dt=dt, allow_unstable_dt=allow_unstable_dt, force=force,
                   progress=progress, **dict(self.params))
