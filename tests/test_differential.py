"""Differential test: native Verlet against the real engines on generated
scenes (issue 14).  Scenes and the rule are in tests/differential.py: the
engine and native Verlet of the engine's law agree to round-off until a
disc has three contacts, and the difference grows no faster than
differential.GROWTH per step after that.

``make test`` runs DIFF_EXAMPLES scenes per engine with a fixed
derandomised draw; ``make fuzz`` (``dgem fuzz``) runs 1000 fresh ones per
engine.  A failing scene shrinks, and the minimal one is written to
DIFF_FAILURES/<engine>.toml for ``dgem run`` to reproduce.
"""
from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings

from baselines import engine
from dgem import config, run
from dgem import scene as scene_mod
from dgem.runfolder import RunFolder

from .differential import compare, scenes

DIFF_EXAMPLES = int(os.environ.get("DGEM_DIFF_EXAMPLES", "25"))
FRESH = os.environ.get("DGEM_FUZZ_FRESH") == "1"
DIFF_FAILURES = Path(os.environ.get("DGEM_DIFF_FAILURES", Path(tempfile.gettempdir()) / "dgem-differential"))


def _differential(name: str):
    law = engine.ENGINES[name].law

    @pytest.mark.skipif(not engine.available(name), reason=f"{name} is not installed on this machine")
    @settings(max_examples=DIFF_EXAMPLES, deadline=None, derandomize=not FRESH, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
    @given(scene=scenes(law))
    def test(scene):
        # the dynamics are compared, not the guards: the energy and overlap
        # guards measure different things in the two codes (docs/physics.md)
        # and are tested on their own (tests/test_engine.py)
        with tempfile.TemporaryDirectory() as out, pytest.MonkeyPatch.context() as mp:
            mp.setattr(config, "ENERGY_GROWTH_FACTOR", 1e100)  # finite: inf * 0 would warn
            mp.setattr(config, "MAX_OVERLAP_FRACTION", math.inf)
            out = Path(out)
            try:
                run.run(scene, "verlet", out / "native", progress=False)
            except run.RunFailed as native_failed:
                # only non-finite values are left to stop it: the engine must stop there too
                with pytest.raises(run.RunFailed) as got:
                    engine.run(scene, name, out / "engine")
                assert got.value.step == native_failed.step, _keep(scene, name, "failed at another step")
                return
            engine.run(scene, name, out / "engine")
            verdict = compare(scene, RunFolder(out / "native").trajectory(), RunFolder(out / "engine").trajectory())
        assert verdict.ok, _keep(scene, name, verdict.why)

    test.__name__ = f"test_native_verlet_matches_{name}_on_generated_scenes"
    test.__doc__ = f"Native Verlet of the {law} law against {name}, {DIFF_EXAMPLES} generated scenes."
    return test


def _keep(scene, name: str, why: str) -> str:
    """Write the scene (the last one written is hypothesis' shrunk example)."""
    DIFF_FAILURES.mkdir(parents=True, exist_ok=True)
    path = DIFF_FAILURES / f"{name}.toml"
    scene_mod.save(scene, path)
    return f"{name}: {why}; scene written to {path}"


test_native_verlet_matches_lammps_on_generated_scenes = _differential("lammps")
test_native_verlet_matches_liggghts_on_generated_scenes = _differential("liggghts")
