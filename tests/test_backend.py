"""baselines.backend: every solver behind one name, and the backend
descriptor (its law, its checked parameters, its run key).

A backend is refused when it is declared, not when a campaign reaches it;
two backends that name one configuration share one run key (the executor
runs it once); a scene is run with the backend's own law."""
from __future__ import annotations

import pytest

from baselines.backend import Backend, run, solver, tagged
from baselines.engine import ENGINES
from dgem import config
from dgem.builders import paper_cell
from dgem.integrators import INTEGRATORS, ParamError
from dgem.run import RunError
from dgem.stability import dt_limit
from harness.registry import BACKENDS


def test_solver_finds_integrators_and_engines_and_names_both_when_unknown():
    assert solver("verlet") is INTEGRATORS["verlet"] and solver("lammps") is ENGINES["lammps"]
    with pytest.raises(RunError) as info:
        solver("euler")
    message = str(info.value)
    assert len(message.splitlines()) == 1 and "'euler'" in message
    assert all(name in message for name in (*INTEGRATORS, *ENGINES))


@pytest.mark.parametrize("kwargs, words", [
    (dict(solver="lammps", law="kishino"), "but lammps runs 'lammps'"),
    (dict(solver="dgem-picard", law="kishino", params=(("tol", 2.0),)), "tol = 2.0"),
    (dict(solver="verlet", law="kishino", params=(("tol", 1e-6),)), "tol: not a parameter of verlet"),
    (dict(solver="rk4", law="kishino"), "method = 'rk4': unknown"),
])
def test_a_bad_backend_is_refused_when_it_is_declared(kwargs, words):
    with pytest.raises((ValueError, ParamError, RunError)) as info:
        Backend("x", **kwargs)
    assert words in str(info.value) and len(str(info.value).splitlines()) == 1


def test_each_backend_runs_its_own_law():
    scene = paper_cell("paper-A", 0.55, 10.0, law="kishino")
    assert BACKENDS["lammps"].contact_law == "lammps" and BACKENDS["verlet-liggghts"].contact_law == "liggghts"
    assert Backend("plain", "verlet").contact_law == config.DEFAULT_LAW
    assert BACKENDS["verlet"].with_law(scene) is scene  # already its law: the same scene
    moved = BACKENDS["verlet-lammps"].with_law(scene)
    assert moved.law == "lammps" and moved.replace(law="kishino") == scene
    assert BACKENDS["lammps"].native is False and BACKENDS["dgem"].native is True


def test_one_configuration_has_one_run_key_whatever_the_backend_is_called():
    scene = paper_cell("paper-A", 0.55, 10.0, strain=1.0)
    tol = dict(INTEGRATORS["dgem"].resolve_params({}))["tol"]
    assert tol == 1e-8  # so that dgem-1e-8 names dgem's own configuration
    assert BACKENDS["dgem"].key(scene) == BACKENDS["dgem-1e-8"].key(scene)
    assert len({BACKENDS[n].key(scene) for n in ("dgem", "dgem-1e-6", "dgem-1e-4", "dgem-picard")}) == 4
    assert BACKENDS["verlet"].key(scene) != BACKENDS["verlet"].key(scene, dt=config.DT / 2)
    # the law is part of the key: the same integrator on the lammps law is another run
    assert BACKENDS["verlet"].key(scene) != BACKENDS["verlet-lammps"].key(scene)


def test_dt_limit_is_the_solver_s_stability_estimate():
    scene = paper_cell("paper-A", 0.55, 10.0)
    for name in ("verlet", "lammps", "dgem-picard"):
        backend = BACKENDS[name]
        assert backend.dt_limit(scene) == dt_limit(scene, backend.stability_factor, backend.descriptor.damped_limit)
    assert BACKENDS["verlet"].dt_limit(scene) == BACKENDS["lammps"].dt_limit(scene)  # both central difference
    assert BACKENDS["dgem-hht"].dt_limit(scene) == float("inf")


def test_tagged_lists_a_plan_s_backends_in_registry_order():
    names = tagged(BACKENDS, "quick")
    assert names == [n for n in BACKENDS if "quick" in BACKENDS[n].tags] and names[0] == "dgem"
    with pytest.raises(ValueError, match=r"^tag = 'nosuch': no backend"):
        tagged(BACKENDS, "nosuch")


def test_run_refuses_an_unknown_solver_before_any_work(tmp_path):
    with pytest.raises(RunError, match="'euler'"):
        run(paper_cell("paper-A", 0.55, 10.0), "euler", tmp_path / "out")
    assert not (tmp_path / "out").exists()
