"""dgem/stiffness.py: the contact network's stiffness against the dense
reference, and its largest frequency on two discs.

Tolerances: the kernels and references do the same arithmetic in a different
order (2D scalar forms vs 3D cross products), so they agree to a few ulp;
rtol 1e-12 on O(1) quantities leaves room for that and nothing else.
"""
from __future__ import annotations

import tempfile

import numpy as np
import pytest

from . import reference as ref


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
