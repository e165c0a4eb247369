"""dgem/forces.py: the pair loop against its NumPy reference, and chunked against
one chunk on any thread count.

Tolerances: the kernels and references do the same arithmetic in a different
order (2D scalar forms vs 3D cross products), so they agree to a few ulp;
rtol 1e-12 on O(1) quantities leaves room for that and nothing else.
"""
from __future__ import annotations

import numpy as np
import pytest

from dgem import builders, config, contact, forces, neighbours
from dgem.state import (SUMS, TANGENT, Forces, History, Linearisation, Motion, PairOptions, Span, make_chunks,
                        make_pairs, make_work, record, record_floats, tangent_rows)

from . import reference as ref
from .cells import LAWS, PRM, NO_LINEARISATION, ONE_CHUNK, overlapping_cell


@pytest.mark.parametrize("law", [*LAWS, "liggghts-fresh"])
def test_pair_forces_match_reference(law):
    scene, state = overlapping_cell(law)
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
    sums = record(SUMS)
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
    np.testing.assert_allclose([sums["elastic"], sums["viscous_power"], sums["friction"], sums["contacts"]],
                               [tot["U"], tot["Pv"], tot["dDf"], tot["nc"]], rtol=1e-10)
    np.testing.assert_allclose([sums["fxu"], sums["fyu"], sums["fxl"], sums["fyl"]],
                               [*tot["fu"], *tot["fl"]], atol=1e-12 * fs)
    np.testing.assert_allclose(sums["row_power"], tot["pb"], rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(sums["virial_xy"], tot["vxy"], rtol=1e-10, atol=1e-12 * fs * state.r.max())


@pytest.mark.parametrize("tangents", [False, True])
def test_chunked_pair_forces_match_one_chunk_on_any_thread_count(tangents):
    """Above 2 x BUILD_CHUNK_DISCS discs the pair loop runs the build's chunks
    (in parallel; with linearisations, in plain loops on one thread) and
    adds the forces on a later chunk's discs afterwards: the same history,
    linearisations (in the pairs' order) and touch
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

    def evaluate(one_pass, threads=1):
        out = dict(hist=np.zeros_like(pairs.hist), touch=np.zeros_like(pairs.touch), fx=np.zeros(n), fy=np.zeros(n),
                   tq=np.zeros(n), fs=np.zeros(n), sums=record(SUMS), tan=np.zeros(k if tangents else 0, TANGENT),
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
            rows = np.arange(nt)
        else:
            chunks = make_chunks(n, pairs.i.shape[0])
            chunks.threads[0] = threads  # the linearised pass: in plain loops on one thread, else in parallel
            forces._pair_forces(*args, chunks)
            rows = tangent_rows(n, chunks)
        # each chunk's rows start at its first pair: compared in the pairs' order
        out["tan"], out["tk"] = out["tan"][rows] if tangents else out["tan"], out["tk"][rows]
        return out

    one = evaluate(True)
    assert one["sums"]["contacts"] > 1000
    chunked = []
    for threads in sorted({1, min(2, numba.config.NUMBA_NUM_THREADS)}):
        numba.set_num_threads(threads)
        try:
            chunked.append(evaluate(False, threads))
        finally:
            numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    got = chunked[0]
    for f in ("hist", "touch", "tan", "tk", "ntan"):
        np.testing.assert_array_equal(got[f], one[f])
    scale = np.abs(one["fx"]).max()
    for f in ("fx", "fy", "fs"):
        np.testing.assert_allclose(got[f], one[f], rtol=0, atol=1e-13 * scale)
    np.testing.assert_allclose(got["tq"], one["tq"], rtol=0, atol=1e-13 * scale * state.r.max())
    np.testing.assert_allclose(record_floats(got["sums"]), record_floats(one["sums"]), rtol=1e-12, atol=1e-13 * scale)
    for other in chunked[1:]:
        for f in other:
            np.testing.assert_array_equal(other[f], got[f])
