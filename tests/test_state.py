"""dgem/state.py: the records read by name, the scratch each integrator
allocates, a grown pair list, and the chunk rule."""
from __future__ import annotations

import numpy as np
import pytest

from dgem import config
from dgem.integrators import INTEGRATORS
from dgem.observables import ACCUMULATOR, LEDGER
from dgem.state import (DISC_SUMS, SUMS, TANGENT, chunk_count, grow_pairs, make_pairs, make_work, record,
                        record_floats)


@pytest.mark.parametrize("dtype", [SUMS, DISC_SUMS, TANGENT, ACCUMULATOR, LEDGER], ids=lambda d: str(len(d)))
def test_a_record_is_float64_fields_viewed_as_one_array(dtype):
    names = dtype.names
    assert len(set(names)) == len(names) and all(dtype[f] == np.float64 for f in names)
    assert dtype.itemsize == 8 * len(names)  # no padding: the float64 view is the fields in order
    rec = record(dtype)
    floats = record_floats(rec)
    assert floats.shape == (len(names),) and not floats.any()
    floats[:] = np.arange(len(names)) + 0.5
    assert [rec[f] for f in names] == list(np.arange(len(names)) + 0.5)  # writes go through, in field order
    rec[names[-1]] = -1.0
    assert floats[-1] == -1.0


def test_verlet_allocates_no_solver_scratch():
    n, cap = 40, 500
    for name, integrator in INTEGRATORS.items():
        work = make_work(n, cap, integrator.implicit, integrator.krylov)
        sizes = {f: getattr(work, f).size for f in work._fields if f != "chunks"}
        assert sizes["fscale"] == n
        implicit = ("x0", "vx0", "ax0", "dx", "bx", "hist", "touch")
        newton = ("f0x", "kdisc", "mask", "tan", "tk", "mdiag", "res", "pinv", "basis", "hess", "rot")
        assert all(sizes[f] > 0 for f in implicit) == integrator.implicit, name
        assert all(sizes[f] == 0 for f in implicit) == (not integrator.implicit), name
        assert all(sizes[f] > 0 for f in newton) == (integrator.krylov > 0), name
        assert all(sizes[f] == 0 for f in newton) == (integrator.krylov == 0), name
    assert sum(a.size for f, a in zip(make_work(n, cap, False, 0)._fields, make_work(n, cap, False, 0))
               if f not in ("chunks", "fscale", "ntan")) == 0


def test_a_grown_pair_list_keeps_its_pairs_and_history():
    rng = np.random.default_rng(3)
    n, k = 30, 50
    pairs = make_pairs(n, 64)
    pairs.i[:k] = rng.integers(0, n, k)
    pairs.j[:k] = rng.integers(0, n, k)
    pairs.off[:k] = rng.choice([-0.1, 0.0, 0.1], k)
    pairs.hist[:k] = rng.normal(size=(k, 2))
    pairs.touch[:k] = rng.integers(0, 3, k)
    pairs.n[0] = k
    pairs.xref[:] = rng.uniform(size=n)
    pairs.nbuild[0] = 7
    pairs.slot[:] = rng.permutation(n)
    pairs.ordered[0] = 0
    grown = grow_pairs(pairs, 200)
    assert grown.i.shape[0] == grown.hist.shape[0] == grown.i_old.shape[0] == 200
    for f in ("i", "j", "off", "hist", "touch"):
        np.testing.assert_array_equal(getattr(grown, f)[:k], getattr(pairs, f)[:k])
        assert not getattr(grown, f)[k:].any()
    for f in ("n", "xref", "yref", "nbuild", "slot", "ordered"):
        np.testing.assert_array_equal(getattr(grown, f), getattr(pairs, f))


def test_the_chunk_rule():
    """One chunk below two chunks' worth of discs, then one per BUILD_CHUNK_DISCS, at most BUILD_CHUNKS."""
    per, most = config.BUILD_CHUNK_DISCS, config.BUILD_CHUNKS
    assert [chunk_count(n) for n in (1, per - 1, per, 2 * per - 1)] == [1, 1, 1, 1]
    assert chunk_count(2 * per) == 2 and chunk_count(3 * per + 5) == 3
    assert chunk_count(most * per) == most and chunk_count(100 * most * per) == most
