"""Scenes and the comparison rule of the differential test against the real
engines (tests/test_differential.py, issue 14).

A scene is drawn by hypothesis from primitive values (so that a failure
shrinks towards fewer discs, zero damping and friction, round numbers), in
one of three families:

* ``impact``: two or three free discs (sizes up to 1:5, speeds 0.05-2 m/s,
  spins up to 200 rad/s) on a collision course, head-on to near-grazing,
  free or in a short periodic cell that they cross, one disc possibly at
  x = 0;
* ``cell``: a tiny sheared periodic cell: two touching rows moving at
  +-gammadot h / 2 (1-50/s) and 1-8 interior discs at up to 1 m/s, some
  touching a row or sitting at x = 0;
* ``paper``: the paper-A cell (Table 1) at packing 0.5-0.64.

The material is drawn anywhere in the allowed ranges (stiffness 1e3-1e6
N/m, damping ratio 0-0.9 with zero often, friction 0-40 degrees with zero
often) and dt at 30-90% of the stability estimate (dashpots included).
Every step is sampled and dumped; impacts start up to 40 steps before
contact.

The rule (:func:`compare`): up to the first step where an interior disc has
three or more contacts, native Verlet and the engine agree to round-off
(ROUNDOFF rounding units).  With at most two contacts per disc every force
sum has the same terms in an order that cannot change its value (a + b ==
b + a in floating point); what remains is rounding the two codes do
differently, such as a periodic image of a pair taken from the other side
(``x_i - (x_j + L)`` against ``(x_i - L) - x_j``).  After that step the
summation order differs and a one-ulp difference grows with the chaos of
the flow, faster at a larger w dt, so the bound allows growth by
``exp(GROWTH_RATE w dt)`` per step from the deviation at that step, until
that allowance reaches GROWTH_SPAN (docs/physics.md, comparing codes).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from hypothesis import assume
from hypothesis import strategies as st

from dgem import builders
from dgem.neighbours import pairs_within
from dgem.runfolder import Trajectory
from dgem.scene import Boundary, Domain, Material, Particles, Run, Scene, SceneError, particle_params, validate
from dgem.stability import dt_limit, omega_max

STEPS = 150  # steps per differential run, every one dumped
#: deviation allowed before the first disc with three contacts, in units of
#: the rounding that two correct codes may differ by: eps, the spacing of
#: doubles at the scene's largest coordinate (m), for positions; w eps for
#: velocities and w eps / r_min for spins, w the stiffest single contact's
#: frequency (a position rounded differently, such as a periodic image
#: taken from the other side, moves a contact force by kn eps).  Measured
#: over 700 scenes: up to 18 units (LAMMPS) and 55 (LIGGGHTS, discs sliding
#: on a row for a hundred steps); a 1e-7 relative change of the Coulomb
#: limit gives thousands.
ROUNDOFF = 1000.0
#: growth of the deviation allowed per step after it: exp(GROWTH_RATE w dt)
#: (measured: 0.01-0.03 per radian of w dt in paper cells at the paper's
#: dt, 0.18 in a soft cell at w dt 1.24)
GROWTH_RATE = 0.5
#: the comparison after the first three-contact step ends when the allowed
#: growth reaches this factor: beyond it the trajectories hold no information
GROWTH_SPAN = 1e6
DMAX = 0.01  # m, largest diameter drawn (sizes down to DMAX / 5)


def _fraction(lo: float = 0.0, hi: float = 1.0):
    """A value in [lo, hi] on a grid of 10^6 steps: physical values only
    (no subnormal or 1e-300 corner of the float strategy), shrinking to lo."""
    return st.integers(0, 10**6).map(lambda k: lo + (hi - lo) * k / 10**6)


@st.composite
def materials(draw) -> dict:
    """Material values (density, kn, kt, friction); the dashpots follow from
    the damping ratios once the masses are known (:func:`_finish`)."""
    kn = 10.0 ** draw(_fraction(3.0, 6.0))
    return {"kn": kn, "kt": kn * draw(_fraction(0.2, 1.0)),
            "zeta": draw(st.one_of(st.just(0.0), _fraction(0.0, 0.9))),
            "ct_ratio": draw(st.one_of(st.just(0.0), _fraction(0.0, 1.0))),
            "friction_deg": draw(st.one_of(st.just(0.0), _fraction(0.0, 40.0))),
            "dt_fraction": draw(_fraction(0.3, 0.9))}


def _material_and_dt(law: str, d: list[float], wall: list[int], mat: dict) -> tuple[Material, float]:
    """The material with dashpots from the damping ratio (lightest interior
    pair) and dt at its fraction of the Verlet estimate (which depends on
    the sizes and the material, not on the positions)."""
    from dgem.integrators import INTEGRATORS

    n = len(d)
    material = Material(density=1000.0, kn=mat["kn"], kt=mat["kt"], cn=0.0, ct=0.0, friction_deg=mat["friction_deg"])
    draft = Scene(name="draft", law=law, material=material, run=Run(duration=1.0),
                  particles=Particles.from_arrays(x=[2.0 * DMAX * k for k in range(n)], y=[0.0] * n, d=d,
                                                  vx=[0.0] * n, vy=[0.0] * n, omega=[0.0] * n, wall=wall))
    m_min = float(particle_params(draft)["m"][np.asarray(wall) == 0].min())
    cn = 2.0 * mat["zeta"] * math.sqrt(mat["kn"] * 0.5 * m_min)
    material = replace(material, cn=cn, ct=cn * mat["ct_ratio"])
    verlet = INTEGRATORS["verlet"]
    return material, mat["dt_fraction"] * dt_limit(replace(draft, material=material), verlet.stability_factor,
                                                   verlet.damped_limit)


def _scene(name: str, law: str, parts: Particles, domain: Domain, boundary: Boundary, material: Material,
           dt: float) -> Scene | None:
    """The scene, run for STEPS steps with every step sampled and dumped;
    None if the drawn values make no valid scene (hypothesis rejects it)."""
    scene = Scene(name=name, particles=parts, law=law, material=material, domain=domain, boundary=boundary,
                  run=Run(duration=STEPS * dt, dt=dt, sample_interval=dt, trajectory_every=1),
                  observables=("stress", "kinetic", "coordination", "trajectory"))
    try:
        validate(scene)
    except SceneError:
        return None
    return scene


@st.composite
def impacts(draw, law: str) -> Scene:
    n = draw(st.integers(2, 3))
    d = [draw(_fraction(DMAX / 5.0, DMAX)) for _ in range(n)]
    r = [0.5 * v for v in d]
    mat = draw(materials())
    speed = draw(_fraction(0.05, 2.0))
    heading = draw(_fraction(0.0, 2.0 * math.pi))
    # impact parameter over the radius sum: 0 head-on ... near 1 grazing
    aim = draw(st.one_of(_fraction(0.0, 1.0), st.sampled_from([0.999, 0.999999])))
    gap_steps = draw(st.integers(0, 40))
    x0 = draw(st.one_of(st.just(0.0), _fraction(0.0, 0.05)))
    material, dt = _material_and_dt(law, d, [0] * n, mat)
    ux, uy = math.cos(heading), math.sin(heading)
    # disc 1 comes at disc 0 along -u, offset sideways by aim (r0 + r1), gap_steps steps away
    rs = r[0] + r[1]
    side = aim * rs
    along = math.sqrt(max(rs * rs - side * side, 0.0)) + 1e-9 * rs + gap_steps * speed * dt
    x = [x0, x0 + along * ux - side * uy]
    y = [0.0, along * uy + side * ux]
    vx, vy = [0.0, -speed * ux], [0.0, -speed * uy]
    if n == 3:
        # a third disc touching distance from disc 0 (plus a sliver), at rest or moving
        phi = draw(_fraction(0.0, 2.0 * math.pi))
        dist = r[0] + r[2] + draw(_fraction(1e-9, 1e-3))
        x.append(x0 + dist * math.cos(phi))
        y.append(dist * math.sin(phi))
        v3 = draw(_fraction(0.0, 1.0))
        vx.append(-v3 * math.cos(phi))
        vy.append(-v3 * math.sin(phi))
    for a in range(n):
        for b in range(a):
            assume(math.hypot(x[a] - x[b], y[a] - y[b]) > r[a] + r[b])
    omega = [draw(_fraction(-200.0, 200.0)) for _ in range(n)]
    periodic = draw(st.booleans())
    length = 0.0
    if periodic:
        # a short period the discs cross, long enough for one image of each pair
        span = max(x) - min(x) + 2 * max(r)
        length = max(draw(_fraction(1.0, 2.0)) * (span + 3 * max(d)), 6 * max(d))
    parts = Particles.from_arrays(x=x, y=y, d=d, vx=vx, vy=vy, omega=omega, wall=[0] * n)
    scene = _scene("differential impact", law, parts, Domain(length), Boundary(), material, dt)
    assume(scene is not None)
    return scene


@st.composite
def cells(draw, law: str) -> Scene:
    dw = draw(_fraction(0.004, DMAX))
    nrow = draw(st.integers(5, 10))
    length = nrow * dw
    h = draw(_fraction(0.02, 0.05))
    rate = draw(_fraction(1.0, 50.0))
    mat = draw(materials())
    n = draw(st.integers(1, 8))
    x, y, d = [], [], []
    for k in range(n):
        dk = draw(_fraction(DMAX / 5.0, DMAX))
        where = draw(st.sampled_from(["on a row", "free", "at x = 0"]))
        xk = 0.0 if where == "at x = 0" else draw(_fraction(0.0, length))
        if where == "on a row":
            # in the dip between two row discs, tangent to both (or just off): the next row disc hits it
            xk = draw(st.integers(1, nrow)) * dw % length
            sign = draw(st.sampled_from([-1.0, 1.0]))
            dip = math.sqrt(0.25 * (dw + dk) ** 2 - 0.25 * dw * dw)
            yk = sign * (0.5 * h - dip * draw(_fraction(1.0, 1.001)))
        else:
            yk = draw(_fraction(-0.5 * h + 0.5 * (dw + dk), 0.5 * h - 0.5 * (dw + dk)))
        x.append(xk)
        y.append(yk)
        d.append(dk)
    for a in range(n):
        for b in range(a):
            dx = (x[a] - x[b] + 0.5 * length) % length - 0.5 * length
            assume(math.hypot(dx, y[a] - y[b]) > 0.5 * (d[a] + d[b]))
    vmax = draw(_fraction(0.05, 1.0))
    vx = [draw(_fraction(-vmax, vmax)) for _ in range(n)]
    vy = [draw(_fraction(-vmax, vmax)) for _ in range(n)]
    omega = [draw(_fraction(-100.0, 100.0)) for _ in range(n)]
    vu = 0.5 * rate * h
    rows_x = [(k + 0.5) * dw for k in range(nrow)]
    parts = Particles.from_arrays(
        x=rows_x + rows_x + x, y=[-0.5 * h] * nrow + [0.5 * h] * nrow + y, d=[dw] * (2 * nrow) + d,
        vx=[-vu] * nrow + [vu] * nrow + vx, vy=[0.0] * (2 * nrow) + vy, omega=[0.0] * (2 * nrow) + omega,
        wall=[-1] * nrow + [1] * nrow + [0] * n)
    material, dt = _material_and_dt(law, list(parts.d), list(parts.wall), mat)
    scene = _scene("differential cell", law, parts, Domain(length), Boundary(rate=rate, height=h), material, dt)
    assume(scene is not None)
    return scene


@st.composite
def papers(draw, law: str) -> Scene:
    packing = draw(st.sampled_from([0.5, 0.55, 0.6, 0.64]))
    cell = builders.paper_cell("paper-A", packing, draw(_fraction(1.0, 50.0)), strain=1.0,
                             seed=draw(st.integers(1, 5)))
    material, dt = _material_and_dt(law, list(cell.particles.d), list(cell.particles.wall), draw(materials()))
    scene = _scene("differential paper-A", law, cell.particles, cell.domain, cell.boundary, material, dt)
    assume(scene is not None)
    return scene


def scenes(law: str):
    """Differential scenes for ``law`` (impacts and tiny cells; a paper cell
    one time in eight)."""
    return st.one_of(impacts(law), impacts(law), impacts(law), cells(law), cells(law), cells(law), cells(law),
                     papers(law))


@dataclass
class Verdict:
    """The comparison of two trajectories of one scene."""

    ok: bool
    first_three: int | None  # first step with an interior disc in three or more contacts
    worst_before: float  # largest scaled deviation before it
    why: str


def compare(scene: Scene, native: Trajectory, other: Trajectory) -> Verdict:
    """Apply the rule of the module docstring to two trajectories sampled
    at every step (frames matched by step)."""
    dt = scene.run.dt
    p = scene.particles.arrays()
    inner = p["wall"] == 0
    r = 0.5 * p["d"]
    L = scene.domain.length
    sa = np.rint(native.t / dt).astype(np.int64)
    sb = np.rint(other.t / dt).astype(np.int64)
    steps, ia, ib = np.intersect1d(sa, sb, return_indices=True)
    if len(steps) < STEPS // 2:
        return Verdict(False, None, math.nan, f"only {len(steps)} common frames")
    big = np.nanmax(np.abs(np.r_[native.x.ravel(), native.y.ravel(), L]))
    eps = float(np.spacing(big))
    w = omega_max(scene)
    units = (eps, eps, w * eps, w * eps, w * eps / float(r.min()))
    dev = np.empty(len(steps))
    threes = np.zeros(len(steps), bool)
    for k, (a, b) in enumerate(zip(ia, ib)):
        dx = native.x[a] - other.x[b]
        if L > 0:
            dx = (dx + 0.5 * L) % L - 0.5 * L
        diffs = (dx, native.y[a] - other.y[b], native.vx[a] - other.vx[b], native.vy[a] - other.vy[b],
                 native.omega[a] - other.omega[b])
        dev[k] = max(float(np.abs(d[inner]).max()) / u for d, u in zip(diffs, units))
        i, j, _ = pairs_within(native.x[a], native.y[a], r, p["wall"], L, 0.0)
        counts = np.bincount(np.r_[i, j], minlength=len(r))
        threes[k] = bool((counts[inner] >= 3).any())
    if not np.isfinite(dev).all():
        return Verdict(False, None, math.nan, "non-finite deviation")
    first = int(np.argmax(threes)) if threes.any() else len(steps)
    worst = float(dev[:first].max()) if first else 0.0
    if worst > ROUNDOFF:
        at = int(steps[int(np.argmax(dev[:first] > ROUNDOFF))])
        return Verdict(False, None if first == len(steps) else int(steps[first]), worst,
                       f"deviation {worst:.3g} rounding units before any disc has three contacts, first above "
                       f"{ROUNDOFF:g} at step {at}")
    if first < len(steps):
        base = max(float(dev[first]), ROUNDOFF)
        growth = math.exp(GROWTH_RATE * w * dt)
        span = steps[first] + math.log(GROWTH_SPAN) / math.log(growth)
        inside = np.flatnonzero(steps[first:] <= span) + first
        allowed = base * growth ** (steps[inside] - steps[first]).astype(float)
        over = dev[inside] > allowed
        if over.any():
            k = int(inside[np.argmax(over)])
            return Verdict(False, int(steps[first]), worst,
                           f"deviation {dev[k]:.3g} rounding units at step {steps[k]} grew faster than {growth:.3g} "
                           f"per step from {base:.3g} at step {steps[first]} (first disc with three contacts)")
    return Verdict(True, None if first == len(steps) else int(steps[first]), worst, "agree")
