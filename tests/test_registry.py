"""dgem/registry.py: one descriptor per name; an unknown or renamed name is a
one-line error naming the field and what is allowed."""
from __future__ import annotations

from dataclasses import dataclass

import pytest

from dgem.contact import LAWS
from dgem.integrators import INTEGRATORS
from dgem.registry import Registry, UnknownName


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
