"""dgem/registry.py: one descriptor per name; an unknown or renamed name is a
one-line error naming the field and what is allowed.  And harness/registry.py,
the one list of backends built on it."""
from __future__ import annotations

from dataclasses import dataclass

import pytest

from baselines.backend import tagged
from baselines.engine import ENGINES
from dgem.contact import LAWS
from dgem.integrators import INTEGRATORS
from dgem.registry import Registry, UnknownName
from harness.registry import BACKENDS, CAMPAIGNS, STRESS


@dataclass(frozen=True)
class Thing:
    name: str
    size: int = 0


def test_lookup_order_and_membership():
    reg = Registry("scene.thing", [Thing("b", 2), Thing("a", 1)])
    assert list(reg) == ["b", "a"] and len(reg) == 2 and reg["a"].size == 1
    assert "a" in reg and "c" not in reg and 3 not in reg and None not in reg
    assert reg.get("c") is None


def test_unknown_and_renamed_names_are_one_line_errors():
    reg = Registry("--method", [Thing("dgem"), Thing("verlet")], renamed={"dgem-newton": "dgem"})
    with pytest.raises(UnknownName, match=r"^--method = 'euler': unknown \(allowed: dgem, verlet\)$"):
        reg["euler"]
    with pytest.raises(UnknownName, match=r"^--method = 'dgem-newton': renamed, now 'dgem'$"):
        reg["dgem-newton"]
    with pytest.raises(UnknownName, match=r"unknown"):
        reg[["not", "hashable"]]


def test_a_name_is_registered_once_and_extending_copies():
    reg = Registry("x", [Thing("a")])
    with pytest.raises(ValueError, match=r"x = 'a': registered twice"):
        reg.register(Thing("a"))
    more = reg.extended(Thing("b"))
    assert list(more) == ["a", "b"] and list(reg) == ["a"]


def test_the_package_registries_name_their_fields():
    for reg in (LAWS, INTEGRATORS):
        assert all(reg[name].name == name for name in reg)
        with pytest.raises(UnknownName, match=rf"^{reg.what} = 'nothing': unknown"):
            reg["nothing"]


# harness/registry.py: the backends the harness compares

def test_one_reference_and_it_is_dgem():
    assert [name for name in BACKENDS if BACKENDS[name].reference] == ["dgem"]
    assert BACKENDS["dgem"].solver == "dgem" and BACKENDS["dgem"].contact_law == "kishino"


def test_a_solver_s_own_name_is_the_backend_that_runs_it_as_it_stands():
    """A method is called what its backend is called: the backend named for
    a solver runs that solver with its defaults and the paper's law (or the
    engine's own)."""
    for name in (*INTEGRATORS, *ENGINES):
        backend = BACKENDS[name]
        assert backend.solver == name and backend.params == ()
        assert backend.contact_law == (ENGINES[name].law if name in ENGINES else "kishino")


def test_every_plan_has_backends_and_each_campaign_can_tell_them_apart():
    for tag in (*CAMPAIGNS, *STRESS, "bench", "bench-quick", "scaled"):
        names = tagged(BACKENDS, tag)
        assert names, tag
        drawn = [(BACKENDS[n].color, BACKENDS[n].marker) for n in names]
        labels = [BACKENDS[n].label for n in names]
        assert len(set(drawn)) == len(drawn) and len(set(labels)) == len(labels), tag
    assert tagged(BACKENDS, "quick")[0] == "dgem"  # the reference first: the others are compared with it
