"""Random small scenes for the property-based tests (tests/test_fuzz.py).

A scene is drawn from one integer seed: 2-60 discs of sizes up to 1:7 on a
jittered grid (no initial overlap), free or periodic in x, random
velocities and spins, a material inside the allowed ranges (stiffness
1e3-1e6 N/m, damping ratio 0-0.9, friction 0-40 degrees), any contact
law, and dt between 5% and 100% of the solver's stability estimate
(dashpots included).
"""
from __future__ import annotations

import math

import numpy as np

from dgem.contact import LAWS
from dgem.scene import Boundary, Domain, Material, Particles, Run, Scene, particle_params, validate
from dgem.stability import dt_limit

STEPS = 200  # steps per generated run
SAMPLE_STEPS = 20


def random_scene(seed: int, solver) -> Scene:
    """The scene of ``seed`` with dt at a random fraction of ``solver``'s
    stability estimate (an integrator descriptor; dashpots included)."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 61))
    dmax = 0.014
    d = rng.uniform(dmax / 7.0, dmax, n)
    cols = max(3, int(math.ceil(math.sqrt(n))))
    rows = int(math.ceil(n / cols))
    s = 1.05 * dmax
    k = np.arange(n)
    slack = 0.5 * (s - d)  # room to jitter without touching a neighbour
    x = (k % cols + 0.5) * s + rng.uniform(-1, 1, n) * 0.45 * slack
    y = (k // cols - 0.5 * rows) * s + rng.uniform(-1, 1, n) * 0.45 * slack
    periodic = bool(rng.integers(0, 2))
    length = cols * s if periodic else 0.0
    vmax = rng.uniform(0.0, 2.0)
    kn = float(10 ** rng.uniform(3, 6))
    mat = Material(density=1000.0, kn=kn, kt=kn * rng.uniform(0.2, 1.0), cn=0.0, ct=0.0,
                   friction_deg=float(rng.uniform(0.0, 40.0)))
    parts = Particles.from_arrays(x=x, y=y, d=d, vx=rng.uniform(-vmax, vmax, n), vy=rng.uniform(-vmax, vmax, n),
                                  omega=rng.uniform(-200.0, 200.0, n), wall=np.zeros(n, dtype=int))
    law = str(rng.choice(list(LAWS)))
    draft = Scene(name=f"fuzz {seed}", particles=parts, law=law, material=mat, domain=Domain(length),
                  boundary=Boundary(), run=Run(duration=1.0), observables=("stress", "kinetic", "coordination"))
    m_min = float(particle_params(draft)["m"].min())
    z = rng.uniform(0.0, 0.9)
    cn = 2.0 * z * math.sqrt(kn * 0.5 * m_min)
    mat = Material(density=1000.0, kn=kn, kt=mat.kt, cn=cn, ct=cn * rng.uniform(0.0, 1.0),
                   friction_deg=mat.friction_deg)
    draft = Scene(name=draft.name, particles=parts, law=law, material=mat, domain=draft.domain,
                  boundary=draft.boundary, run=draft.run, observables=draft.observables)
    dt = float(rng.uniform(0.05, 1.0)) * dt_limit(draft, solver.stability_factor, solver.damped_limit)
    scene = Scene(name=draft.name, particles=parts, law=law, material=mat, domain=draft.domain,
                  boundary=draft.boundary, run=Run(duration=STEPS * dt, dt=dt, sample_interval=SAMPLE_STEPS * dt),
                  observables=draft.observables)
    validate(scene)
    return scene


def damping_number(scene: Scene) -> float:
    """c dt / m_eff of the stiffest dashpot (the two lightest discs, normal and
    tangential with the rotational compliance): explicit damping is stable
    only below 2 (the stability estimate keeps it there)."""
    pp = particle_params(scene)
    order = np.argsort(pp["m"])
    a, b = order[0], order[min(1, len(order) - 1)]
    comp_t = lambda q: 1.0 / pp["m"][q] + pp["r"][q] ** 2 / pp["inertia"][q]  # noqa: E731
    m = scene.material
    return scene.run.dt * max(m.cn * (1.0 / pp["m"][a] + 1.0 / pp["m"][b]), m.ct * (comp_t(a) + comp_t(b)))
