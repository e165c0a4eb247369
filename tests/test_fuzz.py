"""Property-based tests: random small scenes through both native methods.

Each example is a scene from ``tests/fuzz_scenes.py`` (2-60 discs, sizes up
to 1:7, free or periodic, random velocities and spins, any law, a material
anywhere in the allowed ranges, dt at 5-100% of the stability estimate),
200 steps.  Whatever the draw, a run either completes or stops with the
clean RunFailed of an instability guard, and a completed run satisfies:

* every physical column finite;
* momentum conserved (no rows, so no external force): Verlet to 1e-13 of
  sum m|v| (pair forces are applied equal and opposite, only round-off
  remains; measured at most 7e-16), DGEM to 1e-9 (its iteration residual
  at tol 1e-8; measured at most 1.5e-11);
* the energy ledger within half the initial energy, where the dashpots are
  well inside their explicit stability (c dt / m_eff < 1, half the limit).
  The ledger is not exact at finite dt: at contact onset the spring's
  energy error is of order (w dt)^2 and the linear dashpot's jump of order
  c dt / m of the event's energy, summed over every event; 1120 probe runs
  reached 26% of the initial energy near the (then undamped) stability
  limit.  A missing or wrongly signed term is of the order of the energy
  dissipated, which this bound catches in the damped scenes that dominate
  the draw.  This test found the stability estimate ignoring damping (seed
  115356 with the lammps law: c dt / m_eff of about 3 accepted, the
  ledger's dashpot dissipation 7 times the initial energy, no guard
  fired); the estimate now includes the dashpots.

``make test`` runs FUZZ_EXAMPLES examples per method with a fixed
derandomised draw; ``make fuzz`` (``dgem fuzz``) runs 10^4 with fresh ones.
"""
from __future__ import annotations

import math
import os
import tempfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dgem import run
from dgem.integrators import INTEGRATORS
from dgem.scene import particle_params

from .fuzz_scenes import damping_number, random_scene

FUZZ_EXAMPLES = int(os.environ.get("DGEM_FUZZ_EXAMPLES", "300"))
FRESH = os.environ.get("DGEM_FUZZ_FRESH") == "1"
MOMENTUM_TOL = {"verlet": 1e-13, "dgem-picard": 1e-9}
LEDGER_TOL = 0.5
PHYSICAL = ["t", "ke_trans", "ke_rot", "work", "elastic", "diss_viscous", "diss_friction", "energy_residual",
            "momentum_x", "momentum_y", "overlap_max"]


@pytest.mark.parametrize("method", ["verlet", "dgem-picard"])
@settings(max_examples=FUZZ_EXAMPLES, deadline=None, derandomize=not FRESH, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1))
def test_random_scenes_never_break_the_invariants(method, seed):
    scene = random_scene(seed, INTEGRATORS[method])
    with tempfile.TemporaryDirectory() as out:
        try:
            res = run.run(scene, method, out, progress=False)
        except run.RunFailed as e:
            assert str(e).startswith("run unstable at step") and "\n" not in str(e)
            return
    s = res.series
    assert np.isfinite(s[PHYSICAL].to_numpy(float)).all(), f"seed {seed}: non-finite output"
    pp, p = particle_params(scene), scene.particles.arrays()
    p0 = np.array([np.sum(pp["m"] * p["vx"]), np.sum(pp["m"] * p["vy"])])
    scale = float(np.sum(pp["m"] * np.hypot(p["vx"], p["vy"]))) or 1.0
    dp = math.hypot(s.momentum_x.iloc[-1] - p0[0], s.momentum_y.iloc[-1] - p0[1]) / scale
    assert dp <= MOMENTUM_TOL[method], f"seed {seed}: momentum changed by {dp:.2e} of sum m|v|"
    e0 = float(0.5 * np.sum(pp["m"] * (p["vx"] ** 2 + p["vy"] ** 2)) + 0.5 * np.sum(pp["inertia"] * p["omega"] ** 2))
    if damping_number(scene) < 1.0:
        assert abs(s.energy_residual.iloc[-1]) <= LEDGER_TOL * e0, f"seed {seed}: ledger off by more than {LEDGER_TOL} E0"
