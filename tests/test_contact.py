"""dgem/contact.py: every contact law against its NumPy reference
(tests/reference.py), its frictionless and specialised kernels, and the
LIGGGHTS law's stale shear history.

Tolerances: the kernels and references do the same arithmetic in a different
order (2D scalar forms vs 3D cross products), so they agree to a few ulp;
rtol 1e-12 on O(1) quantities leaves room for that and nothing else.
"""
from __future__ import annotations

import numpy as np
import pytest

from dgem import contact, forces
from dgem.scene import Material
from dgem.state import SUMS, Forces, History, Motion, PairOptions, State, make_pairs, record

from . import reference as ref
from .cells import LAWS, PRM, NO_LINEARISATION, ONE_CHUNK, random_contacts


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("update", [True, False])
def test_contact_law_matches_reference(law, update):
    rng = np.random.default_rng(11)
    lid = contact.LAWS[law].kernel
    slid = stuck = 0
    for c in random_contacts(rng, 400):
        h = c["h"].copy()
        if law == "kishino":
            h[1] = 0.0
            h[0] *= 5e4
        want = ref.law_ref(law, PRM, c["n2"], c["delta"], c["ri"], c["rj"], c["vr2"], c["wi"], c["wj"],
                           c["br2"], c["bwi"], c["bwj"], 1e-5, h, update, d2=c["n2"] * (c["ri"] + c["rj"] - c["delta"]))
        dist = c["ri"] + c["rj"] - c["delta"]
        sep = c["n2"] * dist
        fn, ftx, fty, ti, tj, (h0, h1), u, pv, ddf = contact._contact(
            lid, PRM, contact.Overlap(c["n2"][0], c["n2"][1], sep[0], sep[1], 1.0 / dist, c["delta"], c["ri"], c["rj"]),
            contact.Relative(c["vr2"][0], c["vr2"][1], c["wi"], c["wj"]),
            contact.Relative(c["br2"][0], c["br2"][1], c["bwi"], c["bwj"]), contact.Spring(h[0], h[1]), 1e-5, update)
        F = fn * c["n2"] + np.array([ftx, fty])
        scale = np.abs(want["F"]).max() + 1e-30
        np.testing.assert_allclose(F, want["F"][:2], rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose([ti, tj], [want["ti"], want["tj"]], rtol=0, atol=1e-12 * scale * 0.01)
        np.testing.assert_allclose([h0, h1], want["h"], rtol=0, atol=1e-12 * (np.abs(want["h"]).max() + 1e-30))
        np.testing.assert_allclose([u, pv], [want["U"], want["Pv"]], rtol=1e-11)
        np.testing.assert_allclose(ddf, want["dDf"], rtol=1e-9, atol=1e-22)
        if want["dDf"] != 0:
            slid += 1
        else:
            stuck += 1
    if update:
        # the random set exercises both branches of the Coulomb limit
        assert slid > 20 and stuck > 20


FRICTIONLESS = contact.law_params(Material(friction_deg=0.0, ct=0.0))


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("update", [True, False])
def test_frictionless_kernel_is_every_law_without_friction(law, update):
    """The frictionless specialisation (contact.NORMAL) against each law's
    general kernel and the NumPy reference, on random contacts of a
    material with friction_deg = 0 and ct = 0 starting from zero history
    (the only history such a contact ever has): the same force, torques,
    history and energy terms, bit for bit against the law (zeros compare
    equal whatever their sign); against the reference to its usual round-off."""
    rng = np.random.default_rng(5)
    lid = contact.LAWS[law].kernel
    moving = 0
    for c in random_contacts(rng, 300):
        dist = c["ri"] + c["rj"] - c["delta"]
        sep = c["n2"] * dist
        args = (FRICTIONLESS, contact.Overlap(c["n2"][0], c["n2"][1], sep[0], sep[1], 1.0 / dist, c["delta"], c["ri"],
                                              c["rj"]),
                contact.Relative(c["vr2"][0], c["vr2"][1], c["wi"], c["wj"]),
                contact.Relative(c["br2"][0], c["br2"][1], c["bwi"], c["bwj"]), contact.Spring(0.0, 0.0), 1e-5, update)
        general = contact._contact(lid, *args)
        special = contact._contact(contact.NORMAL, *args)
        assert special == general, (law, special, general)
        want = ref.law_ref(law, FRICTIONLESS, c["n2"], c["delta"], c["ri"], c["rj"], c["vr2"], c["wi"], c["wj"],
                           c["br2"], c["bwi"], c["bwj"], 1e-5, np.zeros(2), update, d2=sep)
        fn, ftx, fty, ti, tj, (h0, h1), u, pv, ddf = special
        np.testing.assert_allclose(fn * c["n2"], want["F"][:2], rtol=0, atol=1e-12 * np.abs(want["F"]).max())
        assert (ftx, fty, ti, tj, h0, h1, ddf) == (0.0,) * 7 and want["dDf"] == 0.0
        assert np.all(np.asarray(want["h"]) == 0.0) and want["ti"] == 0.0 and want["tj"] == 0.0
        np.testing.assert_allclose([u, pv], [want["U"], want["Pv"]], rtol=1e-11)
        moving += pv > 0
    assert moving > 100  # the dashpot is exercised, not only static overlaps


def test_a_specialisation_applies_only_where_its_terms_vanish():
    """The frictionless kernel is chosen for friction_deg = 0 and ct = 0 and
    for nothing else (either alone keeps a tangential force: the dashpot,
    or the spring under a Coulomb limit); ``specialise`` off, and every
    other material, give the law's general code."""
    for name, law in contact.LAWS.items():
        assert law.compiled(Material(friction_deg=0.0, ct=0.0)) == ((contact.NORMAL, int(law.stale_history), 0),
                                                                    "frictionless")
        for mat in (Material(), Material(friction_deg=0.0), Material(ct=0.0), Material(friction_deg=1e-9, ct=0.0)):
            assert law.compiled(mat) == (law.code, "general"), (name, mat)
        assert law.compiled(Material(friction_deg=0.0, ct=0.0), specialise=False) == (law.code, "general")


def test_stale_shear_history_resumes_only_in_the_liggghts_law():
    """A pair that opened keeps its shear in LIGGGHTS until the next rebuild
    and resumes with it if it touches again; the other laws start from zero."""
    x = np.array([0.0, 0.0099])
    y = np.zeros(2)
    r = np.full(2, 0.005)
    kind = np.zeros(2, np.int64)
    z = np.zeros(2)
    state = State(*(np.zeros(2) for _ in State._fields))._replace(
        x=x, y=y, r=r, kind=kind, img=np.zeros(2, np.int64), sid=np.arange(2), rank=np.arange(2))
    pairs = make_pairs(2)
    pairs.j[0] = 1  # the one pair (0, 1), no periodic shift
    pairs.n[0] = 1
    pairs.ordered[0] = 1
    tang = {}
    for law in LAWS:
        hist = np.array([[0.0, 3e-6 * (5e4 if law == "kishino" else 1.0)]])
        touch = np.zeros(1, np.uint8)  # the pair is not touching at the step start
        fx, fy, tq, fs = np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2)
        sums = record(SUMS)
        if law == "kishino":
            hist[0] = [hist[0, 1], 0.0]
        rest = Motion(z, z, z)
        forces._pair_forces(contact.LAWS[law].code, PRM, state, pairs, rest, rest, History(hist, touch), History(hist,
                                                                                                                 touch),
                            Forces(fx, fy, tq, fs, sums), PairOptions(1e-5, True, False, False), NO_LINEARISATION,
                            ONE_CHUNK)
        tang[law] = fy[0]
    assert tang["kishino"] == 0.0 and tang["lammps"] == 0.0
    assert tang["liggghts"] != 0.0
