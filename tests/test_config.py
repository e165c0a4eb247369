"""dgem.config: every default is one the code that reads it accepts, and the
facts its comments state about the paper's cells hold.

A default outside its own validator's range would only surface when a user
runs without the flag; a level list past Verlet's stability estimate would
make ``dgem limit`` refuse its own defaults."""
from __future__ import annotations

import math

import pytest

from dgem import config, contact
from dgem.builders import paper_cell
from dgem.integrators import INTEGRATORS
from dgem.stability import explicit_limit, fixed_point_limit
from harness.registry import BACKENDS


@pytest.mark.parametrize("method", list(INTEGRATORS))
def test_every_integrator_default_passes_its_own_check(method):
    for param in INTEGRATORS[method].params:
        assert param.check(param.default) == param.default, (method, param.name)


def test_the_stability_factors_are_the_undamped_bounds():
    assert config.EXPLICIT_STABILITY == pytest.approx(explicit_limit(0.0), rel=1e-15)
    assert config.DGEM_STABILITY == pytest.approx(fixed_point_limit(0.0), rel=1e-15)


def test_named_defaults_are_registered_names():
    assert config.DEFAULT_LAW in contact.LAWS
    assert all(m in INTEGRATORS and m in BACKENDS for m in config.LIMIT_METHODS)
    assert set(config.DEFAULT_OBSERVABLES) <= set(config.OBSERVABLES)
    assert set(config.PRESETS) == {"paper-A", "paper-B"}


@pytest.mark.parametrize("model", ["paper-A", "paper-B"])
@pytest.mark.parametrize("packing", [0.4, 0.55, 0.7])
def test_the_ladder_levels_lie_inside_verlet_s_estimate_on_the_paper_cells(model, packing):
    """config says 3 dt0 is the largest level inside Verlet's stability
    estimate on the paper's cells (3.4e-5 s): the default ladder runs."""
    limit = BACKENDS["verlet"].dt_limit(paper_cell(model, packing, 10.0))
    assert max(config.LIMIT_LEVELS) * config.DT < limit < (max(config.LIMIT_LEVELS) + 1) * config.DT
    assert config.ANSWER_FINE < min(config.ANSWER_LEVELS) and min(config.LIMIT_LEVELS) > 0


def test_the_analysis_defaults_are_consistent():
    assert 0.0 < config.STEADY_FROM < 1.0 and 0.0 < config.CONFIDENCE < 1.0
    assert config.UNTIL_CI_MIN_SAMPLES % config.BLOCKS == 0  # whole blocks of samples
    assert all(0.0 < t < 1.0 for t in config.BIAS_TOLERANCES) and list(config.BIAS_TOLERANCES) == sorted(
        config.BIAS_TOLERANCES)
    assert all(0.0 < k < 1.0 for k in config.PATHWISE_LEVELS)
    assert 0.0 < config.NEIGHBOUR_FILL < 1.0 < config.NEIGHBOUR_GROWTH
    # counts travel through float64 into int64 (config.MAX_COUNT): exact both ways
    assert float(config.MAX_COUNT) == config.MAX_COUNT and config.MAX_STEPS < 2**53
    assert math.isclose(config.PACK_INFLATE, 1.0, rel_tol=1e-3) and config.PACK_INFLATE > 1.0
