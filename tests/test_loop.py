"""dgem/loop.py: the run guards of the compiled loop, each triggered by the
state it names, and the escape test against its definition."""
from __future__ import annotations

import numpy as np
import pytest

from dgem import builders, loop, run
from dgem.integrators import INTEGRATORS


@pytest.fixture(scope="module")
def cell():
    return builders.paper_cell("paper-A", 0.5, 10.0, strain=0.5, seed=2)


@pytest.mark.parametrize("perturb,code", [("nan", "NONFINITE"), ("overlap", "OVERLAP"), ("energy", "ENERGY"),
                                          ("beyond", "ESCAPED"), ("fast", "ESCAPED")])
def test_each_instability_guard(cell, perturb, code):
    rc = run.resolve(cell, INTEGRATORS["verlet"])
    R = run._Runner(cell, rc)
    R.init()
    inner = np.flatnonzero(R.state.kind == 0)
    if perturb == "nan":
        R.state.vx[inner[0]] = np.nan
    elif perturb == "overlap":
        a, b = inner[0], inner[1]
        R.state.x[a] = R.state.x[b] + 0.2 * R.state.r[b]
        R.state.y[a] = R.state.y[b]
    elif perturb == "beyond":  # an interior disc above the upper row
        R.state.y[inner[0]] = R.state.y[R.state.kind == 1].max() + R.state.r[inner[0]]
    elif perturb == "fast":  # a whole period in one step
        R.state.vx[inner[0]] = R.L / rc.dt
    else:
        R.state.vx[inner] *= 10.0
        R.state.vy[inner] += 0.5
    status, done = R.advance(10)
    assert status == getattr(loop, code) and done == 0


def test_the_escape_guard_against_numpy():
    """loop._escaped against its definition, on states with discs moved at random."""
    scene = builders.paper_cell("paper-A", 0.5, 10.0, strain=0.2, seed=3)
    R = run._Runner(scene, rc := run.resolve(scene, INTEGRATORS["verlet"]))
    R.init()
    state, L, dt = R.state, R.L, rc.dt
    rng = np.random.default_rng(5)
    y0, vx0 = state.y.copy(), state.vx.copy()
    outcomes = set()
    for _ in range(200):
        state.y[:], state.vx[:] = y0, vx0
        i = rng.integers(len(state.y))
        state.y[i] += rng.normal(0.0, 0.05)
        state.vx[i] = rng.normal(0.0, 0.6) * L / dt
        lo, hi = state.y[state.kind < 0].min(), state.y[state.kind > 0].max()
        want = bool(np.any((state.kind == 0) & ((state.y < lo) | (state.y > hi)))
                    or np.any(np.hypot(state.vx, state.vy) > 0.5 * L / dt))
        assert loop._escaped(state, dt, L) == want
        outcomes.add(want)
    assert outcomes == {True, False}
