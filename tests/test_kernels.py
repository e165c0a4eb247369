"""Every compiled kernel against its plain-NumPy reference (tests/reference.py).

Tolerances: the kernels and references do the same arithmetic in a different
order (2D scalar forms vs 3D cross products), so they agree to a few ulp;
rtol 1e-12 on O(1) quantities leaves room for that and nothing else.
"""
from __future__ import annotations

import os
import tempfile

import numpy as np
import pytest

from dgem import builders, config, contact, forces, neighbours, observables
from dgem.builders import _relax
from dgem.integrators import dgem as dgem_int
from dgem.integrators import verlet
from dgem.scene import Material
from dgem.run import make_state
from dgem.state import (N_DISC_SUMS, N_SUMS, N_TAN, Forces, History, Linearisation, Motion, PairOptions, Span, State,
                        chunk_count, make_chunks, make_pairs, make_work)

from . import reference as ref

LAWS = ("kishino", "lammps", "liggghts")
PRM = contact.law_params(Material())
#: the pair loop's Newton-only argument, off: no frozen contacts, no linearisation
NO_LINEARISATION = Linearisation(np.zeros(0, np.uint8), np.zeros((0, N_TAN)), np.zeros(0, np.int64),
                                 np.zeros(1, np.int64), 0.0)
ONE_CHUNK = make_chunks(1, 0)  # the scratch of a cell of one chunk


def _cloud(rng, n, L, nwall=0):
    x = rng.uniform(0, L, n)
    y = rng.uniform(0, 0.05, n)
    r = rng.uniform(0.003, 0.007, n)
    kind = np.zeros(n, np.int64)
    kind[:nwall] = rng.choice([-1, 1], nwall)
    return x, y, r, kind


@pytest.mark.parametrize("L", [0.0, 0.09, 0.035])  # 0.035: fewer than 3 cells, all-pairs path
def test_neighbour_build_matches_bruteforce(L):
    rng = np.random.default_rng(7)
    x, y, r, kind = _cloud(rng, 120, L if L > 0 else 0.2, nwall=20)
    skin = 0.002
    pi, pj, off = neighbours.pairs_within(x, y, r, kind, L, skin)
    got = {(int(a), int(b)): float(o) for a, b, o in zip(pi, pj, off)}
    want = {(i, j): o for i, j, o in ref.pairs_bruteforce(x, y, r, kind, L, skin)}
    assert got == want
    assert all((pi[k], pj[k]) < (pi[k + 1], pj[k + 1]) for k in range(len(pi) - 1)), "pairs not sorted"


@pytest.mark.parametrize("L", [0.0, 0.09, 0.035])
@pytest.mark.parametrize("ranked", [False, True])
def test_neighbour_build_orients_pairs_by_scene_index(L, ranked):
    """Slots in another order than the scene (memory order), and ranks in
    the slots' order or in a third: the same pairs as brute force, each
    oriented by scene index (the image shift negated with the swap), the
    list sorted by (smaller rank, larger rank)."""
    rng = np.random.default_rng(8)
    x, y, r, kind = _cloud(rng, 120, L if L > 0 else 0.2, nwall=20)
    if L > 0:
        x = np.mod(x, L)
    skin = 0.002
    sid = rng.permutation(len(x)).astype(np.int64)
    rank = rng.permutation(len(x)).astype(np.int64) if ranked else np.arange(len(x))
    cap = 4000
    pi, pj, off = np.zeros(cap, np.int64), np.zeros(cap, np.int64), np.zeros(cap)
    n = neighbours._build(x, y, r, kind, sid, rank, L, skin, pi, pj, off)
    pi, pj, off = pi[:n], pj[:n], off[:n]
    assert np.all(sid[pi] < sid[pj])
    lo, hi = np.minimum(rank[pi], rank[pj]), np.maximum(rank[pi], rank[pj])
    assert np.all(np.diff(lo * len(x) + hi) > 0), "pairs not sorted by ranks"
    want = {(i, j): o for i, j, o in ref.pairs_bruteforce(x, y, r, kind, L, skin)}
    got = {}
    for a, b, o in zip(pi, pj, off):
        got[(int(a), int(b)) if a < b else (int(b), int(a))] = float(o) if a < b else -float(o)
    assert got == want
    swapped = np.count_nonzero(pi > pj)
    assert 0 < swapped < n, "no pair was swapped: the orientation is not exercised"


def test_chunked_neighbour_build_is_the_same_list_on_any_thread_count():
    """Above 2 x BUILD_CHUNK_DISCS discs the build walks chunks in parallel
    and joins them: the same list as brute force, in order, with 1 or 2
    threads.  Here the first chunk's discs are packed 8x denser than the
    rest, so that at a capacity of exactly the pair count that chunk
    outgrows its share: the build then walks the list in one piece (the
    same list); one pair less and it asks for a capacity at which every
    share fits."""
    import numba

    from dgem.config import BUILD_CHUNK_DISCS

    rng = np.random.default_rng(9)
    n, L = 3 * BUILD_CHUNK_DISCS, 0.6
    x, y, r, kind = _cloud(rng, n, L, nwall=200)
    r *= 0.5
    dense = n // 10
    x[:dense] *= 1 / 8  # the first chunk's discs crowd into an eighth of the cell
    skin = 0.001
    sid = np.arange(n, dtype=np.int64)
    want = ref.pairs_bruteforce_np(x, y, r, kind, L, skin)
    # the build's chunks (discs bounds[c]..bounds[c+1]-1) and their shares at a capacity of len(want)
    nchunk = min(config.BUILD_CHUNKS, n // config.BUILD_CHUNK_DISCS)
    bounds = np.arange(nchunk + 1) * n // nchunk
    share = (len(want) // n + 1) * np.diff(bounds) + 16
    per_chunk = np.bincount(np.searchsorted(bounds[1:], [i for i, _, _ in want], side="right"), minlength=nchunk)
    assert np.any(per_chunk > share), "no chunk outgrows its share: the one-piece walk is not exercised"
    lists = []
    for threads in sorted({1, min(2, numba.config.NUMBA_NUM_THREADS)}):
        numba.set_num_threads(threads)
        try:
            short = len(want) - 1
            got = neighbours._build(x, y, r, kind, sid, sid, L, skin, np.zeros(short, np.int64), np.zeros(short, np.int64),
                                    np.zeros(short))
            assert got > len(want), "an overflowing list must ask for a capacity where every share fits"
            roomy = []
            for cap in (len(want), got):
                pi, pj, off = np.zeros(cap, np.int64), np.zeros(cap, np.int64), np.zeros(cap)
                assert neighbours._build(x, y, r, kind, sid, sid, L, skin, pi, pj, off) == len(want)
                roomy.append((pi[:len(want)].copy(), pj[:len(want)].copy(), off[:len(want)].copy()))
        finally:
            numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        assert all(np.array_equal(a, b) for a, b in zip(*roomy)), "the one-piece walk is another list"
        lists.append(roomy[0])
    assert [(int(a), int(b), float(o)) for a, b, o in zip(*lists[0])] == want
    for other in lists[1:]:
        assert all(np.array_equal(a, b) for a, b in zip(lists[0], other))


def _random_contacts(rng, m):
    for _ in range(m):
        ang = rng.uniform(0, 2 * np.pi)
        ri, rj = rng.uniform(0.003, 0.007, 2)
        delta = rng.uniform(1e-7, 0.05) * min(ri, rj)
        yield dict(n2=np.array([np.cos(ang), np.sin(ang)]), delta=delta, ri=ri, rj=rj,
                   vr2=rng.normal(0, 0.5, 2), wi=rng.normal(0, 50), wj=rng.normal(0, 50),
                   br2=rng.normal(0, 0.5, 2), bwi=rng.normal(0, 50), bwj=rng.normal(0, 50),
                   h=rng.normal(0, 1e-4, 2) * rng.choice([0.0, 0.01, 1.0, 10.0]))


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("update", [True, False])
def test_contact_law_matches_reference(law, update):
    rng = np.random.default_rng(11)
    lid = contact.LAWS[law].kernel
    slid = stuck = 0
    for c in _random_contacts(rng, 400):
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
    for c in _random_contacts(rng, 300):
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


def _cell(law="kishino", seed=3, packing=0.6):
    scene = builders.paper_cell("paper-A", packing, 10.0, strain=1.0, seed=seed, law=law)
    state = make_state(scene)
    rng = np.random.default_rng(seed)
    # push the discs into overlap so that every branch is exercised
    inner = state.kind == 0
    state.x[inner] += rng.normal(0, 4e-4, inner.sum())
    state.y[inner] += rng.normal(0, 4e-4, inner.sum())
    state.vx[inner] += rng.normal(0, 0.3, inner.sum())
    state.vy[inner] += rng.normal(0, 0.3, inner.sum())
    state.w[inner] = rng.normal(0, 30, inner.sum())
    return scene, state


@pytest.mark.parametrize("law", [*LAWS, "liggghts-fresh"])
def test_pair_forces_match_reference(law):
    scene, state = _cell(law)
    L = scene.domain.length
    pairs = make_pairs(len(state.x))
    assert neighbours._rebuild(state, pairs, L, 0.001) <= pairs.i.shape[0]
    k = int(pairs.n[0])
    rng = np.random.default_rng(5)
    pairs.hist[:k] = rng.normal(0, 2e-5, (k, 2)) * (5e4 if law == "kishino" else 1.0)
    if law == "kishino":
        pairs.hist[:k, 1] = 0
    pairs.touch[:k] = rng.integers(0, 3, k)  # 2: TOUCH_OPEN_AT_BUILD
    hist0, touch0 = pairs.hist[:k].copy(), pairs.touch[:k].copy()
    reference_pairs = list(zip(pairs.i[:k], pairs.j[:k], pairs.off[:k]))
    v = np.stack([state.vx, state.vy], 1)
    b = v * 0.9
    bw = state.w * 1.1
    F, T, newh, newt, tot = ref.pair_forces_ref(law, PRM, state.x, state.y, state.r, state.kind, v, state.w, b, bw,
                                                1e-5, reference_pairs, hist0, touch0)
    work = make_work(len(state.x), pairs.i.shape[0])
    sums = np.zeros(N_SUMS)
    hist_out = np.zeros_like(pairs.hist)
    touch_out = np.zeros_like(pairs.touch)
    forces._pair_forces(contact.LAWS[law].code, PRM, state, pairs, Motion(state.vx, state.vy, state.w),
                        Motion(b[:, 0].copy(), b[:, 1].copy(), bw), History(pairs.hist, pairs.touch),
                        History(hist_out, touch_out), Forces(state.fx, state.fy, state.tq, work.fscale, sums),
                        PairOptions(1e-5, True, True, False), NO_LINEARISATION, ONE_CHUNK)
    assert tot["nc"] > 20
    fs = np.abs(F).max()
    np.testing.assert_allclose(np.stack([state.fx, state.fy], 1), F, atol=1e-12 * fs)
    np.testing.assert_allclose(state.tq, T, atol=1e-12 * fs * 0.01)
    np.testing.assert_allclose(hist_out[:k], np.array([newh[q] for q in range(k)]), atol=1e-16)
    np.testing.assert_array_equal(touch_out[:k], [newt[q] for q in range(k)])
    np.testing.assert_allclose([sums[forces.S_U], sums[forces.S_PV], sums[forces.S_DF], sums[forces.S_NC]],
                               [tot["U"], tot["Pv"], tot["dDf"], tot["nc"]], rtol=1e-10)
    np.testing.assert_allclose([sums[forces.S_FXU], sums[forces.S_FYU], sums[forces.S_FXL], sums[forces.S_FYL]],
                               [*tot["fu"], *tot["fl"]], atol=1e-12 * fs)
    np.testing.assert_allclose(sums[forces.S_PB], tot["pb"], rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(sums[forces.S_VXY], tot["vxy"], rtol=1e-10, atol=1e-12 * fs * state.r.max())


@pytest.mark.parametrize("tangents", [False, True])
def test_chunked_pair_forces_match_one_chunk_on_any_thread_count(tangents):
    """Above 2 x BUILD_CHUNK_DISCS discs the pair loop runs the build's chunks
    (in parallel without linearisations) and adds the forces on a later
    chunk's discs afterwards: the same history, linearisations and touch
    flags as one pass over all pairs (forces._pair_range), bit for bit;
    forces and sums to round-off (another order at the chunk edges); and
    the same bits on 1 and 2 threads."""
    import numba

    from dgem import run as run_mod
    from dgem.integrators import INTEGRATORS

    scene = builders.scaled_cell(5000, 0.6, 10.0, strain=1.0, seed=3, law="lammps")
    R = run_mod._Runner(scene, run_mod.resolve(scene, INTEGRATORS["verlet"]))
    R.init()
    assert R.advance(30)[0] == 0
    state, pairs = R.state, R.pairs
    k = int(pairs.n[0])
    lid = contact.LAWS["lammps"].code
    law_params = contact.LAWS["lammps"].params(scene.material)
    n = len(state.x)
    assert n >= 2 * config.BUILD_CHUNK_DISCS, "one chunk: the chunked loop is not exercised"

    def evaluate(one_pass):
        out = dict(hist=np.zeros_like(pairs.hist), touch=np.zeros_like(pairs.touch), fx=np.zeros(n), fy=np.zeros(n),
                   tq=np.zeros(n), fs=np.zeros(n), sums=np.zeros(N_SUMS), tan=np.zeros((k if tangents else 0, N_TAN)),
                   tk=np.zeros(k, np.int64), ntan=np.zeros(1, np.int64))
        motion = Motion(state.vx, state.vy, state.w)
        args = (lid, law_params, state, pairs, motion, motion, History(pairs.hist, pairs.touch), History(out["hist"],
                                                                                                         out["touch"]),
                Forces(out["fx"], out["fy"], out["tq"], out["fs"], out["sums"]), PairOptions(1e-5, True, True, False),
                Linearisation(np.zeros(0, np.uint8), out["tan"], out["tk"], out["ntan"], 0.0))
        if one_pass:
            nt, spilled = forces._pair_range(*args, Span(0, k, 0, n, 0, 0), ONE_CHUNK)
            assert spilled == 0
            out["ntan"][0] = nt
        else:
            forces._pair_forces(*args, make_chunks(n, pairs.i.shape[0]))
        return out

    one = evaluate(True)
    assert one["sums"][forces.S_NC] > 1000
    chunked = []
    for threads in sorted({1, min(2, numba.config.NUMBA_NUM_THREADS)}):
        numba.set_num_threads(threads)
        try:
            chunked.append(evaluate(False))
        finally:
            numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    got = chunked[0]
    for f in ("hist", "touch", "tan", "tk", "ntan"):
        np.testing.assert_array_equal(got[f], one[f])
    scale = np.abs(one["fx"]).max()
    for f in ("fx", "fy", "fs"):
        np.testing.assert_allclose(got[f], one[f], rtol=0, atol=1e-13 * scale)
    np.testing.assert_allclose(got["tq"], one["tq"], rtol=0, atol=1e-13 * scale * state.r.max())
    np.testing.assert_allclose(got["sums"], one["sums"], rtol=1e-12, atol=1e-13 * scale)
    for other in chunked[1:]:
        for f in other:
            np.testing.assert_array_equal(other[f], got[f])



def test_the_threaded_upkeep_of_a_large_cell_is_the_serial_one():
    """On a cell of several chunks the Verlet kicks, the rebuild check, the
    old-list copy, the reference positions, the history transfer and the
    sums over discs run over threads: each matches a NumPy
    or Python transcription (the same operations in the same order, so bit
    for bit) or its serial kernel, on 1 and 2 threads."""
    import numba

    from dgem import run as run_mod
    from dgem.integrators import INTEGRATORS

    scene = builders.scaled_cell(5000, 0.6, 10.0, strain=1.0, seed=3, law="lammps")
    R = run_mod._Runner(scene, run_mod.resolve(scene, INTEGRATORS["verlet"]))
    R.init()
    assert R.advance(30)[0] == 0
    state, pairs = R.state, R.pairs
    n, k = len(state.x), int(pairs.n[0])
    assert n >= 2 * config.BUILD_CHUNK_DISCS and pairs.nbuild[0] > 1 and (pairs.touch[:k] == 1).sum() > 1000
    rng = np.random.default_rng(5)
    dtf, dt, dtfrot = 1.25e-6, 2.5e-6, 1.25e-6 / verlet.INERTIA_FACTOR
    inner = state.kind == 0
    for threads in sorted({1, min(2, numba.config.NUMBA_NUM_THREADS)}):
        numba.set_num_threads(threads)
        try:
            for drift in (True, False):
                arrays = [a.copy() for a in (state.x, state.y, state.vx, state.vy, state.w)]
                x, y, vx, vy, w = (a.copy() for a in arrays)
                dtfm = dtf / state.m[inner]
                vx[inner] += dtfm * state.fx[inner]
                vy[inner] += dtfm * state.fy[inner]
                if drift:
                    x[inner] += dt * vx[inner]
                    y[inner] += dt * vy[inner]
                w[inner] += dtfrot / (state.r[inner] * state.r[inner] * state.m[inner]) * state.tq[inner]
                kicked = state._replace(**dict(zip(("x", "y", "vx", "vy", "w"), arrays)))
                verlet._kicks_parallel(kicked, verlet.Kick(dtf, dt, dtfrot, True), drift)
                for got, want in zip(arrays, (x, y, vx, vy, w)):
                    np.testing.assert_array_equal(got, want)
            xref, yref = np.zeros(n), np.zeros(n)
            neighbours._mark_parallel(state.x, state.y, xref, yref)
            np.testing.assert_array_equal(xref, state.x)
            np.testing.assert_array_equal(yref, state.y)
            for moved in (False, True):
                y2 = state.y.copy()
                if moved:
                    y2[rng.integers(n)] += 0.6 * R.skin
                assert neighbours._needs_rebuild(state.x, y2, state.x, state.y, R.skin) is moved
            old = [np.zeros_like(a) for a in (pairs.i, pairs.j, pairs.hist, pairs.touch)]
            neighbours._keep_old_parallel(pairs.i, pairs.j, pairs.hist, pairs.touch, *old, k)
            for got, want in zip(old, (pairs.i, pairs.j, pairs.hist, pairs.touch)):
                np.testing.assert_array_equal(got[:k], want[:k])
            # the transfer of this list onto itself, touches opened and stale histories included
            touch_old = old[3].copy()
            touch_old[rng.integers(k, size=k // 10)] = 0
            outs = []
            for split in (False, True):
                hist, touch = np.full_like(pairs.hist, np.nan), np.full_like(pairs.touch, 7)
                if split:
                    neighbours._transfer_parts(pairs.i, pairs.j, pairs.off, hist, touch, old[0], old[1], old[2],
                                               touch_old, k, k, state.x, state.y, state.r, state.rank, 5)
                else:
                    neighbours._transfer_range(pairs.i, pairs.j, pairs.off, hist, touch, old[0], old[1], old[2],
                                               touch_old, k, 0, k, state.x, state.y, state.r, state.rank)
                outs.append((hist[:k], touch[:k]))
            np.testing.assert_array_equal(outs[0][0], outs[1][0])
            np.testing.assert_array_equal(outs[0][1], outs[1][1])
            assert (outs[0][1] == 1).sum() > 1000
            # the sums over discs: each chunk's ranks in rank order, then the chunks in order
            # (Python floats: the same rounding, one operation at a time)
            order = rng.permutation(n)  # any slots: the sums follow the ranks
            moved = R.state._replace(**{f: getattr(state, f)[order] for f in ("m", "inertia", "vx", "vy", "w", "y",
                                                                              "kind")})
            slot = np.argsort(order)
            parts = chunk_count(n)
            want = np.zeros(4)
            for c in range(parts):
                part = np.zeros(4)
                for q in range(c * n // parts, (c + 1) * n // parts):
                    if state.kind[q] == 0:
                        m, vx, vy = float(state.m[q]), float(state.vx[q]), float(state.vy[q])
                        part[0] += 0.5 * m * (vx * vx + vy * vy)
                        part[1] += 0.5 * float(state.inertia[q]) * float(state.w[q]) * float(state.w[q])
                        part[2] += (vx - 10.0 * float(state.y[q])) * (m * vy)
                        part[3] += vx * (m * vy)
                want = part if c == 0 else want + part
            got = observables._disc_sums(moved, slot, 10.0, True, np.zeros((config.BUILD_CHUNKS, N_DISC_SUMS)))
            assert parts > 1 and want[0] > 0 and want[1] > 0
            np.testing.assert_array_equal(np.array(got), want)
        finally:
            numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)


def _one_step_setup(law, method):
    scene, state = _cell(law, seed=4, packing=0.55)
    # relax the artificial overlaps a little so that the step is an ordinary one
    L = scene.domain.length
    pairs = make_pairs(len(state.x))
    work = make_work(len(state.x), pairs.i.shape[0])
    sums = np.zeros(N_SUMS)
    lid = contact.LAWS[law].code
    skin = 0.002
    init = verlet._init if method == "verlet" else dgem_int._init
    assert init(state, pairs, work, lid, PRM, 1e-5, L, skin, sums) == 0
    return scene, state, pairs, work, sums, lid, L, skin


@pytest.mark.parametrize("law", LAWS)
def test_verlet_step_matches_reference(law):
    scene, state, pairs, work, sums, lid, L, skin = _one_step_setup(law, "verlet")
    dt = 1e-5
    k = int(pairs.n[0])
    x, y, vx, vy, w = (a.copy() for a in (state.x, state.y, state.vx, state.vy, state.w))
    F0 = np.stack([state.fx, state.fy], 1).copy()
    T0 = state.tq.copy()
    hist0, touch0 = pairs.hist[:k].copy(), pairs.touch[:k].copy()
    reference_pairs = list(zip(pairs.i[:k], pairs.j[:k], pairs.off[:k]))
    inner = state.kind == 0
    m, inertia = state.m, state.inertia
    # reference: half kick, drift, rows moved, forces at half-step velocities, half kick
    v = np.stack([vx, vy], 1)
    v[inner] += 0.5 * dt * F0[inner] / m[inner, None]
    w = w.copy()
    w[inner] += 0.5 * dt * T0[inner] / inertia[inner]
    xx = x.copy()
    yy = y.copy()
    xx[inner] += dt * v[inner, 0]
    yy[inner] += dt * v[inner, 1]
    xx[~inner] = state.xw0[~inner] + state.vwall[~inner] * dt - state.img[~inner] * L
    F, T, newh, newt, tot = ref.pair_forces_ref(law, PRM, xx, yy, state.r, state.kind, v, w, v, w, dt, reference_pairs,
                                                hist0, touch0)
    v[inner] += 0.5 * dt * F[inner] / m[inner, None]
    w[inner] += 0.5 * dt * T[inner] / inertia[inner]
    assert not neighbours._needs_rebuild(xx, yy, pairs.xref, pairs.yref, skin)
    assert verlet._step(state, pairs, work, lid, PRM, dt, L, skin, 1, sums) == 0
    np.testing.assert_allclose(state.x, xx, rtol=0, atol=1e-15)
    np.testing.assert_allclose(state.y, yy, rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.stack([state.vx, state.vy], 1), v, rtol=0, atol=1e-12)
    np.testing.assert_allclose(state.w, w, rtol=0, atol=1e-9)
    np.testing.assert_allclose(pairs.hist[:k], np.array([newh[q] for q in range(k)]), atol=1e-16)


@pytest.mark.parametrize("law", LAWS)
def test_dgem_step_matches_reference(law):
    """One DGEM step against a NumPy transcription of eqs. 30, 31, 36 and 38."""
    scene, state, pairs, work, sums, lid, L, skin = _one_step_setup(law, "dgem-picard")
    dt, tol, max_iter = 1e-5, 1e-10, 200
    k = int(pairs.n[0])
    inner = state.kind == 0
    X0 = np.stack([state.x, state.y], 1).copy()
    V0 = np.stack([state.vx, state.vy], 1).copy()
    A0 = np.stack([state.ax, state.ay], 1).copy()
    w0, aw0 = state.w.copy(), state.aw.copy()
    hist0, touch0 = pairs.hist[:k].copy(), pairs.touch[:k].copy()
    reference_pairs = list(zip(pairs.i[:k], pairs.j[:k], pairs.off[:k]))
    m, inertia = state.m, state.inertia
    dX = V0 * dt + 0.5 * A0 * dt**2
    dth = w0 * dt + 0.5 * aw0 * dt**2
    xw = state.xw0 + state.vwall * dt - state.img * L  # rows prescribed
    dX[~inner, 0] = xw[~inner] - X0[~inner, 0]
    dX[~inner, 1] = 0.0
    dth[~inner] = 0.0
    code, its, conv, ratio = dgem_int._step(state, pairs, work, lid, PRM, dt, L, skin, 1, tol, max_iter, sums)
    assert code == 0 and conv
    assert 2 <= its < 50
    # the reference takes exactly the kernel's number of force evaluations
    for it in range(1, its + 1):
        V = 3 * dX / dt - 2 * V0 - 0.5 * dt * A0
        A = 6 * dX / dt**2 - 6 * V0 / dt - 2 * A0
        wv = 3 * dth / dt - 2 * w0 - 0.5 * dt * aw0
        aw = 6 * dth / dt**2 - 6 * w0 / dt - 2 * aw0
        V[~inner] = V0[~inner]
        A[~inner] = 0.0
        wv[~inner] = 0.0
        aw[~inner] = 0.0
        X = X0 + dX
        F, T, newh, newt, tot = ref.pair_forces_ref(law, PRM, X[:, 0], X[:, 1], state.r, state.kind, V, wv, dX / dt,
                                                    dth / dt, dt, reference_pairs, hist0, touch0)
        R = F - m[:, None] * A  # eq. 36
        Rt = T - inertia * aw
        if it == its:
            break
        dX[inner] += dt**2 / 6 * R[inner] / m[inner, None]  # eq. 38
        dth[inner] += dt**2 / 6 * Rt[inner] / inertia[inner]
    # converged: the residual is below tol of the largest contact load
    assert np.abs(R[inner]).max() <= 1e-9 * np.abs(F[inner]).max() * 10
    np.testing.assert_allclose(np.stack([state.x, state.y], 1), X, rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.stack([state.vx, state.vy], 1), V, rtol=0, atol=1e-9)
    np.testing.assert_allclose(state.w, wv, rtol=0, atol=1e-6)
    np.testing.assert_allclose(pairs.hist[:k], np.array([newh[q] for q in range(k)]), atol=1e-12)


def test_relax_matches_reference_sweeps():
    """The packing relaxation's Jacobi sweep against a NumPy transcription."""
    rng = np.random.default_rng(2)
    n, L = 40, 0.1
    x = rng.uniform(0, L, n)
    y = rng.uniform(-0.02, 0.02, n)
    r = rng.uniform(0.004, 0.006, n)
    kind = np.zeros(n, np.int64)
    xr, yr = x.copy(), y.copy()
    for _ in range(3):
        dd = np.zeros((n, 2))
        cnt = np.zeros(n)
        for i, j, off in ref.pairs_bruteforce(xr, yr, r, kind, L, 0.0):
            d = np.array([xr[i] - xr[j] - off, yr[i] - yr[j]])
            dist = np.linalg.norm(d)
            o = r[i] + r[j] - dist
            dd[i] += 0.5 * o * d / dist
            dd[j] -= 0.5 * o * d / dist
            cnt[i] += 1
            cnt[j] += 1
        f = np.where(cnt > 1, config.PACK_OVER_RELAX / np.maximum(cnt, 1), 1.0)
        xr += f * dd[:, 0]
        yr += f * dd[:, 1]
    cap = 4096
    pi, pj, po = np.zeros(cap, np.int64), np.zeros(cap, np.int64), np.zeros(cap)
    xk, yk = x.copy(), y.copy()
    _relax(xk, yk, r, kind, L, 0.5 * r.min(), 3, 0.0, config.PACK_OVER_RELAX, pi, pj, po)
    np.testing.assert_allclose(yk, yr, atol=1e-15)
    np.testing.assert_allclose(np.mod(xk, L), np.mod(xr, L), atol=1e-15)


def test_accumulate_matches_numpy():
    scene, state = _cell()
    sums = np.arange(N_SUMS, dtype=float) + 1.0
    accumulator = np.zeros(observables.N_ACC)
    ledger = np.zeros(observables.N_LED)
    rate, dt = 10.0, 1e-5
    observables._accumulate(state, np.arange(len(state.x)), sums, dt, rate, True, 3, False, 0.25, 7, 1, accumulator,
                            ledger, np.zeros((config.BUILD_CHUNKS, N_DISC_SUMS)))
    inner = state.kind == 0
    m = state.m[inner]
    np.testing.assert_allclose(accumulator[observables.A_RS],
                               np.sum(m * (state.vx[inner] - rate * state.y[inner]) * state.vy[inner]))
    np.testing.assert_allclose(accumulator[observables.A_RST], np.sum(m * state.vx[inner] * state.vy[inner]))
    np.testing.assert_allclose(accumulator[observables.A_KT],
                               0.5 * np.sum(m * (state.vx[inner] ** 2 + state.vy[inner] ** 2)))
    np.testing.assert_allclose(accumulator[observables.A_KR], 0.5 * np.sum(state.inertia[inner] * state.w[inner] ** 2))
    assert (accumulator[observables.A_UNCONV] == 1 and accumulator[observables.A_IT] == 3
            and accumulator[observables.A_RES] == 0.25)
    np.testing.assert_allclose(ledger[observables.L_W], 0.5 * dt * sums[forces.S_PB])
    np.testing.assert_allclose(ledger[observables.L_DF], sums[forces.S_DF])


def test_rebuild_transfers_history_by_the_engines_rule():
    """A rebuild keeps a pair's history when the pair touches at the build's
    positions and touched at the last force evaluation or holds a (stale)
    history; a pair that touched but is apart now keeps it flagged
    TOUCH_OPEN_AT_BUILD; every other pair starts from zero."""
    from dgem.state import TOUCH_OPEN_AT_BUILD

    scene, state = _cell()
    L = scene.domain.length
    pairs = make_pairs(len(state.x))
    neighbours._rebuild(state, pairs, L, 0.002)
    k = int(pairs.n[0])
    rng = np.random.default_rng(9)
    pairs.hist[:k] = rng.normal(size=(k, 2))
    pairs.hist[:k][rng.random(k) < 0.3] = 0.0
    pairs.touch[:k] = rng.integers(0, 2, k)
    before = {(int(a), int(b)): (h.copy(), int(t)) for a, b, h, t in zip(pairs.i[:k], pairs.j[:k], pairs.hist[:k],
                                                                         pairs.touch[:k])}
    state.x[state.kind == 0] += 1e-4  # a small move: same pairs, new list
    neighbours._rebuild(state, pairs, L, 0.002)
    assert pairs.nbuild[0] == 2
    seen = {"flagged": 0, "stale kept": 0, "stale dropped": 0}
    for a, b, off, h, t in zip(pairs.i[:pairs.n[0]], pairs.j[:pairs.n[0]], pairs.off[:pairs.n[0]],
                               pairs.hist[:pairs.n[0]], pairs.touch[:pairs.n[0]]):
        old = before.get((int(a), int(b)))
        touching = np.hypot(state.x[a] - state.x[b] - off, state.y[a] - state.y[b]) < state.r[a] + state.r[b]
        if old is not None and old[1]:
            np.testing.assert_array_equal(h, old[0])
            assert t == (1 if touching else TOUCH_OPEN_AT_BUILD)
            seen["flagged"] += int(not touching)
        elif old is not None and old[0].any() and touching:
            np.testing.assert_array_equal(h, old[0])
            assert t == 1
            seen["stale kept"] += 1
        else:
            assert t == 0 and not h.any()
            seen["stale dropped"] += int(old is not None and old[0].any())
    assert all(seen.values()), seen  # every branch of the rule was exercised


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
        sums = np.zeros(N_SUMS)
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


def test_boundary_kernels_match_numpy():
    from dgem.boundary import _move_rows, _wrap

    scene, state = _cell()
    L = scene.domain.length
    state.x[:] = np.linspace(-1.5 * L, 2.5 * L, len(state.x))
    want = np.mod(state.x, L)
    img = np.floor(state.x / L).astype(np.int64)
    _wrap(state, L)
    np.testing.assert_allclose(state.x, want, atol=1e-15)
    np.testing.assert_array_equal(state.img, img)
    t = 0.37
    _move_rows(state, t, L)
    rows = state.kind != 0
    np.testing.assert_allclose(state.x[rows], state.xw0[rows] + state.vwall[rows] * t - img[rows] * L, atol=1e-15)
    np.testing.assert_allclose(state.x[~rows], want[~rows], atol=1e-15)


def test_needs_rebuild_matches_numpy():
    rng = np.random.default_rng(1)
    x, y = rng.uniform(size=50), rng.uniform(size=50)
    for step in (1e-4, 6e-4, 2e-3):
        xn, yn = x + rng.normal(0, step, 50), y + rng.normal(0, step, 50)
        want = np.max(np.hypot(xn - x, yn - y)) > 0.5 * 0.002
        assert neighbours._needs_rebuild(xn, yn, x, y, 0.002) == want


def test_network_stiffness_matches_the_dense_reference():
    """The matrix-free network stiffness and its highest mode against a dense
    assembly from B vectors (tests/reference.py) on a sheared cell whose
    contacts cross the period, and against two analytic cases."""
    import dataclasses

    from dgem import builders, run
    from dgem.runfolder import RunFolder
    from dgem.scene import Material, Particles, particle_params
    from dgem.stiffness import _stiffness_matvec, network_omega_max

    scene = builders.paper_cell("paper-A", 0.7, 10.0, strain=0.05, seed=2)
    with tempfile.TemporaryDirectory() as out:
        run.run(scene, "verlet", out, progress=False)
        final = RunFolder(out).state("final")
    x, y = final.x.to_numpy(), final.y.to_numpy()
    pp, p = particle_params(scene), scene.particles.arrays()
    L, mat = scene.domain.length, scene.material
    K = ref.network_stiffness_ref(np.mod(x, L), y, pp["r"], p["wall"], L, mat.kn, mat.kt)
    inner = np.flatnonzero(p["wall"] == 0)
    m = len(inner)
    # the kernel's product on random vectors, against the dense matrix
    from dgem.neighbours import pairs_within

    xw = np.mod(x, L)
    pi, pj, poff = pairs_within(xw, y, pp["r"], p["wall"], L, 0.0)
    rng = np.random.default_rng(3)
    for _ in range(3):
        v = rng.normal(size=3 * m)
        u = [np.zeros(len(x)) for _ in range(3)]
        o = [np.zeros(len(x)) for _ in range(3)]
        for c in range(3):
            u[c][inner] = v[c * m:(c + 1) * m]
        _stiffness_matvec(xw, y, pp["r"], p["wall"].astype(np.int64), pi, pj, poff, mat.kn, mat.kt, *u, *o)
        got = np.concatenate([o[c][inner] for c in range(3)])
        np.testing.assert_allclose(got, K @ v, rtol=1e-12, atol=1e-12 * np.abs(K @ v).max())
    minv = np.concatenate([1.0 / pp["m"][inner]] * 2 + [1.0 / pp["inertia"][inner]])
    lam = np.linalg.eigvalsh(np.sqrt(minv)[:, None] * K * np.sqrt(minv)[None, :]).max()
    assert network_omega_max(scene, x, y) == pytest.approx(np.sqrt(lam), rel=1e-7)
    # analytic: two equal discs overlapping by 1e-9 of a radius (geometric term negligible):
    # normal 2 kn / m, tangential with both spins kt (2/m + 2 r^2 / I) = 7 kt / m for spheres
    d = 0.01
    two = dataclasses.replace(scene, domain=dataclasses.replace(scene.domain, length=0.0),
                              particles=Particles.from_arrays(
        x=[0.0, d * (1 - 1e-9)], y=[0.0, 0.0], d=[d, d], vx=[0, 0], vy=[0, 0], omega=[0, 0], wall=[0, 0]),
        material=Material(kn=5e4, kt=3.5e4))
    mass = particle_params(two)["m"][0]
    assert network_omega_max(two) == pytest.approx(np.sqrt(max(2 * 5e4, 7 * 3.5e4) / mass), rel=1e-6)


def test_a_kernel_compiled_over_cached_parallel_kernels_runs_from_the_cache(tmp_path):
    """numba 0.68 does not record, in a kernel compiled where the parallel
    kernels it calls were loaded from the cache, that loading it must start
    the thread pool: in a later process its first parallel region crashed
    (builders._relax over neighbours._build).  dgem starts the pool at
    import (docs/architecture.md, "Threads").  Three processes on a fresh
    cache: the build alone, a paper cell (which compiles _relax over the
    cached build), and the paper cell again (which loads _relax)."""
    import subprocess
    import sys

    env = dict(os.environ, DGEM_NUMBA_CACHE=str(tmp_path))
    build = ("import numpy as np; from dgem.neighbours import pairs_within; "
             "print(len(pairs_within(np.arange(6.0) * 0.01, np.zeros(6), np.full(6, 0.006), np.zeros(6, int), 0.0)[0]))")
    cell = ("from dgem import builders; "
            "print(builders.paper_cell('paper-A', 0.7, 10.0, strain=0.03, seed=3, sample_strain=0.01).particles.n)")
    for code, out in ((build, "5"), (cell, "52"), (cell, "52")):
        proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=900)
        assert proc.returncode == 0, (code, proc.returncode, proc.stderr[-3000:])
        assert proc.stdout.split() == [out]
