"""DGEM vs explicit DEM reference harness, bottom layer: native solvers.

Scenes and builders, neighbour lists, contact laws (``contact.LAWS``),
integrators (``integrators.INTEGRATORS``), observables, the compiled
stepping loop, the run driver and the run folder (``runfolder``).

May import: dgem.  (Layer rule and registries: docs/architecture.md.)
"""
from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path

__version__ = "0.1.0"


@functools.lru_cache(maxsize=None)
def source_hash(packages: tuple[str, ...] = ("dgem",)) -> str:
    """Hash of every .py file of the named top-level packages (folders beside
    this one).  A solver's descriptor names the packages its results depend
    on (``sources``); run keys include their hash, so a change of solver, law
    or deck writer never reuses a cached run."""
    h = hashlib.sha256()
    top = Path(__file__).resolve().parents[1]
    for pkg in packages:
        root = top / pkg
        for p in sorted(root.rglob("*.py")) if root.is_dir() else ():
            h.update(p.relative_to(top).as_posix().encode())
            h.update(p.read_bytes())
    return h.hexdigest()[:16]


def _numba_cache_dir() -> str:
    """A numba cache folder keyed by a hash of this package's sources.

    numba's on-disk cache only checks the timestamp of the file that defines a
    kernel, not of the kernels it calls from other files, so an edited
    integrator could run inside a stale compiled loop.  Keying the folder on
    every source file makes any change start a fresh cache.
    """
    h = hashlib.sha256()
    root = Path(__file__).parent
    for p in sorted(root.rglob("*.py")):
        h.update(p.relative_to(root).as_posix().encode())
        h.update(p.read_bytes())
    base = os.environ.get("DGEM_NUMBA_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "dgem-numba")
    return os.path.join(base, h.hexdigest()[:16])


def _configure_numba() -> None:
    import numba

    if not os.environ.get("NUMBA_CACHE_DIR"):
        numba.config.CACHE_DIR = _numba_cache_dir()
    if not (os.environ.get("NUMBA_THREADING_LAYER") or os.environ.get("NUMBA_THREADING_LAYER_PRIORITY")):
        # (docs/architecture.md, "Threads") GNU OpenMP where it exists, else
        # numba's own pool; not TBB, picked first where a system TBB exists
        # (LIGGGHTS' package brings one): it hung in a parallel region of the
        # test suite
        # (the variable too: numba rereads its configuration when the environment changes)
        os.environ["NUMBA_THREADING_LAYER_PRIORITY"] = "omp workqueue tbb"
        numba.config.THREADING_LAYER_PRIORITY = ["omp", "workqueue", "tbb"]
    # Start the thread pool now (docs/architecture.md, "Threads"): a cached
    # kernel compiled where the parallel kernels it calls came from the
    # cache does not start it when it is loaded, and its first parallel
    # region then crashes (numba 0.68, seen with builders._relax)
    numba.get_num_threads()

_configure_numba()
