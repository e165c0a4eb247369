"""Shared test configuration and fixtures.

``dgem test`` runs the suite on one pytest-xdist worker per core, a whole
module to a worker.  Two things keep the cores busy:

* the kernels are compiled (or loaded from numba's cache) once, in the
  controlling process before the workers start, so that the workers load
  them instead of compiling them side by side (about a core-minute and a
  half each on a cold cache);
* the quick campaign's module (tests/test_compare.py), the longest chain,
  goes first, so that the other worker fills the second core with every
  other module while it runs.
"""
from __future__ import annotations

import time

import pytest

#: modules that go first, longest first
FIRST = ("test_compare.py",)


def pytest_sessionstart(session):
    config = session.config
    if hasattr(config, "workerinput") or config.option.collectonly or not getattr(config.option, "numprocesses", 0):
        return  # an xdist worker (the controller has compiled the kernels), nothing runs, or one process
    from comparisons.executor import warm_up

    t0 = time.perf_counter()
    warm_up()
    session.config._dgem_warm_up_s = time.perf_counter() - t0


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    seconds = getattr(config, "_dgem_warm_up_s", None)
    if seconds is not None:  # not in the slowest-ten list, which times tests only
        terminalreporter.write_line(f"kernels ready before the tests (compiled, or loaded from numba's cache) in "
                                    f"{seconds:.0f} s, not counted in the time above")


def pytest_collection_modifyitems(session, config, items):
    rank = {name: i for i, name in enumerate(FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(FIRST)))  # stable: the rest keep their order


@pytest.fixture
def tiny_specs():
    """Twelve short campaign runs (Model A, strain 4): DGEM and LAMMPS at two
    packings and three rates, for the tests of the executor and the report."""
    from comparisons.campaign import RunSpec
    from harness.registry import BACKENDS

    return [RunSpec("paper-A", p, r, BACKENDS[b], 4.0)
            for p in (0.4, 0.55) for r in (5.0, 10.0, 20.0) for b in ("dgem", "lammps")]
