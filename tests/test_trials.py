"""comparisons.trials: the stability criterion the bench and the stress test
apply to a trial run, the trial run itself, and their workspace.

The criterion is tested on synthetic samples where it must come out
negative (each of its three clauses alone) and positive; the trial run on
a two-disc impact, stable at the paper's dt and failing far past it."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from baselines.common import EngineError
from baselines.engine import kinetic0
from comparisons.trials import UNCONVERGED_MAX, judge, run_method, workspace
from dgem import config
from dgem.builders import two_discs
from dgem.run import RunResult
from harness.registry import BACKENDS


def _samples(n=50, ke=1.0, work=0.0, unconverged=0, tau=1.0):
    series = pd.DataFrame({"tau": np.full(n, tau), "ke_trans": np.full(n, ke), "ke_rot": np.zeros(n),
                           "work": np.full(n, work), "unconverged": np.zeros(n, int)})
    series.loc[n - 1, "unconverged"] = unconverged
    return RunResult(out=None, status="completed", series=series, meta={"ke0": 1.0, "steps": 1000})


def test_judge_passes_a_run_that_stays_within_its_energy():
    growth = config.ENERGY_GROWTH_FACTOR
    assert judge(_samples(ke=growth * 1.0 * 0.999), scene=None) == (True, "")
    # work put in raises the bound: kinetic energy of it is no instability
    assert judge(_samples(ke=growth * 3.0 * 0.999, work=2.0), scene=None) == (True, "")
    assert judge(_samples(unconverged=int(UNCONVERGED_MAX * 1000)), scene=None) == (True, "")


@pytest.mark.parametrize("samples, reason", [
    (dict(tau=math.nan), "non-finite samples"),
    (dict(ke=math.inf), "non-finite samples"),
    (dict(ke=config.ENERGY_GROWTH_FACTOR * 1.001), "kinetic energy grew beyond the energy put in"),
    # negative work (energy taken out) does not lower the bound below the start
    (dict(ke=config.ENERGY_GROWTH_FACTOR * 1.001, work=-5.0), "kinetic energy grew beyond the energy put in"),
    (dict(unconverged=int(UNCONVERGED_MAX * 1000) + 1), "1.1% of steps unconverged"),
])
def test_judge_fails_each_clause_alone(samples, reason):
    assert judge(_samples(**samples), scene=None) == (False, reason)


def test_kinetic0_is_the_discs_translation_and_spin():
    scene = two_discs(0.006, 0.01, 1.0, 30.0, spin1=5.0, spin2=-2.0)
    p = scene.particles.arrays()
    r, rho = p["d"] / 2, scene.material.density
    m = 4.0 / 3.0 * math.pi * rho * r**3  # spheres' masses in the 2D cell (eq. 24)
    inertia = 2.0 / 5.0 * m * r**2  # and a sphere's rotary inertia (eq. 25)
    expected = np.sum(0.5 * m * (p["vx"] ** 2 + p["vy"] ** 2) + 0.5 * inertia * p["omega"] ** 2)
    assert kinetic0(scene) == pytest.approx(expected, rel=1e-12)


def test_run_method_gives_the_result_or_why_it_failed(tmp_path):
    scene = two_discs(0.01, 0.01, 1.0, 0.0)
    res, why = run_method(scene, BACKENDS["verlet"], tmp_path / "ok")
    assert why == "" and res.status == "separated" and judge(res, scene) == (True, "")
    # far past the stability estimate: the run guards stop it, and the reason comes back
    res, why = run_method(scene, BACKENDS["verlet"], tmp_path / "bad", dt=30 * BACKENDS["verlet"].dt_limit(scene))
    assert res is None and why == "kinetic + elastic + dissipated energy grew beyond the energy put in"


def test_run_method_keeps_an_engine_s_reason_and_drops_its_folder():
    class Failing:
        def run(self, *args, **kwargs):
            raise EngineError("lammps stopped: Lost atoms (log kept in /tmp/dgem-x/run/engine/log.lammps)")

    assert run_method(None, Failing(), None) == (None, "lammps stopped: Lost atoms")


def test_workspace_refuses_an_unknown_profile_and_removes_its_scratch(tmp_path):
    plans = {"quick": ["a plan"]}
    with pytest.raises(ValueError, match=r"^profile = 'huge': unknown stress profile \(allowed: quick\)$"):
        with workspace(tmp_path / "out", "huge", plans, "stress"):
            pass
    assert not (tmp_path / "out").exists()
    with pytest.raises(RuntimeError):
        with workspace(tmp_path / "out", "quick", plans, "stress") as (plan, out, work):
            assert plan == ["a plan"] and out.is_dir() and work.is_dir()
            raise RuntimeError("a trial failed")
    assert not work.exists() and out.is_dir()
