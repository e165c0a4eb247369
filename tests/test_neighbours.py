"""dgem/neighbours.py: the pair list (built, oriented, chunked, rebuilt with the
engines' history rule) against brute force and NumPy; the threaded upkeep of a
large cell against the serial one.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dgem import builders, config, neighbours, observables
from dgem.integrators import verlet
from dgem.state import DISC_SUMS, chunk_count, make_pairs

from . import reference as ref
from .cells import cloud, overlapping_cell


@pytest.mark.parametrize("L", [0.0, 0.09, 0.035])  # 0.035: fewer than 3 cells, all-pairs path
def test_neighbour_build_matches_bruteforce(L):
    rng = np.random.default_rng(7)
    x, y, r, kind = cloud(rng, 120, L if L > 0 else 0.2, nwall=20)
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
    x, y, r, kind = cloud(rng, 120, L if L > 0 else 0.2, nwall=20)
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
    x, y, r, kind = cloud(rng, n, L, nwall=200)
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


def test_rebuild_transfers_history_by_the_engines_rule():
    """A rebuild keeps a pair's history when the pair touches at the build's
    positions and touched at the last force evaluation or holds a (stale)
    history; a pair that touched but is apart now keeps it flagged
    TOUCH_OPEN_AT_BUILD; every other pair starts from zero."""
    from dgem.state import TOUCH_OPEN_AT_BUILD

    scene, state = overlapping_cell()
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


def test_needs_rebuild_matches_numpy():
    rng = np.random.default_rng(1)
    x, y = rng.uniform(size=50), rng.uniform(size=50)
    for step in (1e-4, 6e-4, 2e-3):
        xn, yn = x + rng.normal(0, step, 50), y + rng.normal(0, step, 50)
        want = np.max(np.hypot(xn - x, yn - y)) > 0.5 * 0.002
        assert neighbours._needs_rebuild(xn, yn, x, y, 0.002) == want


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
            got = observables._disc_sums(moved, slot, 10.0, True, np.zeros(config.BUILD_CHUNKS, DISC_SUMS))
            assert parts > 1 and want[0] > 0 and want[1] > 0
            np.testing.assert_array_equal(np.array(got), want)
        finally:
            numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)


def _touching(x, y, r, kind, L):
    """Every touching pair (i < j, not both boundary discs) by brute force, the
    minimum image in x (m): a set of (i, j)."""
    i, j = np.triu_indices(len(x), 1)
    keep = (kind[i] == 0) | (kind[j] == 0)
    i, j = i[keep], j[keep]
    dx = x[i] - x[j]
    dx -= L * np.round(dx / L)
    dy = y[i] - y[j]
    hit = dx * dx + dy * dy < (r[i] + r[j]) ** 2
    return set(zip(i[hit].tolist(), j[hit].tolist()))


def _listed_touching(state, pairs):
    """The touching pairs as the list sees them (its own image of j)."""
    k = int(pairs.n[0])
    i, j, off = pairs.i[:k], pairs.j[:k], pairs.off[:k]
    dx = state.x[i] - (state.x[j] + off)
    dy = state.y[i] - state.y[j]
    hit = dx * dx + dy * dy < (state.r[i] + state.r[j]) ** 2
    return {(min(a, b), max(a, b)) for a, b in zip(i[hit].tolist(), j[hit].tolist())}


@pytest.mark.parametrize("method, steps", [("verlet", 3000), ("dgem", 400)])
def test_no_contact_is_ever_missed_between_rebuilds(method, steps):
    """The list is rebuilt once some disc has moved skin / 2 (LAMMPS' rule;
    the implicit step tests its predicted end positions): Model B at 0.55
    sheared at 100/s with the interior's velocities doubled, checked against
    brute force after every step: each touching pair is in the list, at the
    image of j it touches through."""
    from dgem import run

    base = builders.paper_cell("paper-B", 0.55, 100.0, strain=1.0, seed=3, law="kishino")
    p = base.particles
    fast = np.where(np.asarray(p.wall) == 0, 2.0, 1.0)
    scene = base.replace(particles=dataclasses.replace(p, vx=tuple(fast * np.asarray(p.vx)),
                                                       vy=tuple(fast * np.asarray(p.vy))))
    R = run.start(scene, method)
    seen = 0
    for _ in range(steps):
        assert R.advance(1) == (0, 1)
        R.step += 1
        want = _touching(R.state.x, R.state.y, R.state.r, R.state.kind, scene.domain.length)
        assert want == _listed_touching(R.state, R.pairs), f"step {R.step}"
        seen += len(want)
    assert seen > 10 * steps and R.pairs.nbuild[0] > steps / 20  # contacts and rebuilds throughout
