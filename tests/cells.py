"""Shared cases of the kernel tests: the contact laws, their parameters, the
pair loop's switched-off arguments, random clouds and contacts, and a paper
cell pushed into overlap so that every branch of a kernel is exercised."""
from __future__ import annotations

import numpy as np

from dgem import builders, contact
from dgem.integrators import picard, verlet
from dgem.run import make_state
from dgem.scene import Material
from dgem.state import SUMS, TANGENT, Linearisation, make_chunks, make_pairs, make_work, record


LAWS = ("kishino", "lammps", "liggghts")
PRM = contact.law_params(Material())
#: the pair loop's Newton-only argument, off: no frozen contacts, no linearisation
NO_LINEARISATION = Linearisation(np.zeros(0, np.uint8), np.zeros(0, TANGENT), np.zeros(0, np.int64),
                                 np.zeros(1, np.int64), 0.0)
ONE_CHUNK = make_chunks(1, 0)  # the scratch of a cell of one chunk


def cloud(rng, n, L, nwall=0):
    x = rng.uniform(0, L, n)
    y = rng.uniform(0, 0.05, n)
    r = rng.uniform(0.003, 0.007, n)
    kind = np.zeros(n, np.int64)
    kind[:nwall] = rng.choice([-1, 1], nwall)
    return x, y, r, kind


def random_contacts(rng, m):
    for _ in range(m):
        ang = rng.uniform(0, 2 * np.pi)
        ri, rj = rng.uniform(0.003, 0.007, 2)
        delta = rng.uniform(1e-7, 0.05) * min(ri, rj)
        yield dict(n2=np.array([np.cos(ang), np.sin(ang)]), delta=delta, ri=ri, rj=rj,
                   vr2=rng.normal(0, 0.5, 2), wi=rng.normal(0, 50), wj=rng.normal(0, 50),
                   br2=rng.normal(0, 0.5, 2), bwi=rng.normal(0, 50), bwj=rng.normal(0, 50),
                   h=rng.normal(0, 1e-4, 2) * rng.choice([0.0, 0.01, 1.0, 10.0]))


def overlapping_cell(law="kishino", seed=3, packing=0.6):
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


def one_step_setup(law, method):
    scene, state = overlapping_cell(law, seed=4, packing=0.55)
    # relax the artificial overlaps a little so that the step is an ordinary one
    L = scene.domain.length
    pairs = make_pairs(len(state.x))
    work = make_work(len(state.x), pairs.i.shape[0])
    sums = record(SUMS)
    lid = contact.LAWS[law].code
    skin = 0.002
    init = verlet._init if method == "verlet" else picard._init
    assert init(state, pairs, work, lid, PRM, 1e-5, L, skin, sums) == 0
    return scene, state, pairs, work, sums, lid, L, skin
