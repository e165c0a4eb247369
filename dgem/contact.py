"""Contact laws, each written once and shared by both integrators.

A law maps one touching pair's geometry (:class:`Overlap`), relative motion
(:class:`Relative`) and history (:class:`Spring`) to the contact force,
torques, new history and energy terms (:class:`ContactForce`), each a small
named record that numba passes by value.  It sees two kinds of relative
motion:

* *dashpot velocities* ``(vr, wi, wj)``: the velocities the dashpots act on
  (Verlet: the half-step velocities, as LAMMPS; DGEM: the end-of-step
  velocities of eq. 30);
* *increment velocities* ``(br, bwi, bwj)``: the step's mean velocities, so
  that ``dt * b`` is the displacement increment the tangential spring takes
  (Verlet: the same half-step velocities; DGEM: ``dX / dt``, eq. 10).

Geometry: separation ``(dx, dy) = x_i - x_j``, ``rinv = 1 / |x_i - x_j|``,
``n = (dx, dy) rinv`` (from j to i), ``t = (-n_y, n_x)``,
overlap ``delta = r_i + r_j - |x_i - x_j| > 0``, ``vr = v_i - v_j``.  The
normal force on i is ``fn * n``; the tangential force on i is ``(ftx, fty)``;
j gets the opposite; torques ``ti``, ``tj`` are given separately because the
lever arms differ between laws.

Laws (docs/physics.md; docs/engines.md for the engines' exact steps):

``kishino``  the paper's: normal spring ``kn delta`` (>= 0 by construction) +
    dashpot ``cn``; incremental tangential spring force ``p_t`` (eq. 12, a
    scalar in the rotating contact frame) capped at ``tan(phi) kn delta``
    (eq. 22, spring part only) + separate dashpot ``ct``; lever arms ``r``.
``lammps``   ``pair granular hooke / linear_history / damping velocity``:
    history vector rotated and rescaled, ``h += dt v_tr`` with full radii,
    Coulomb on spring + damper against ``mu |F_n,tot|``; lever ``r - delta/2``.
``liggghts`` ``hooke/stiffness, tangential history, absolute_damping on``:
    contact radii ``r - delta/2`` in ``v_tr`` and as levers, shear projected
    without rescale, Coulomb on the spring part only, no tangential damping
    while sliding, stale history kept after opening until the next rebuild.
``liggghts-fresh`` the ``liggghts`` law with the history reset when a contact
    opens: a diagnostic that measures what LIGGGHTS' stale history changes.

Energy terms returned by every law: elastic energy ``U`` of the contact
(``kn delta^2 / 2 + spring^2 / 2 kt``), viscous power ``Pv`` of the damping
actually applied, and the frictional dissipation ``dDf`` of this step's
slip, ``kt (s_old + s_new) / 2 . (s_trial - s_new)``: the trapezoid-rule work
of the relative displacement on the spring-slider minus the change of its
elastic energy (mean spring force times slip when the slip opposes the
spring).  It is written as a dot product because in the ``lammps`` law a
dashpot force above the Coulomb limit leaves the rescaled history pointing
along the motion, where the split between spring and slider turns negative
while their sum stays dissipative.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Callable, NamedTuple

import numpy as np
from numba import njit

from .registry import Registry

#: force kernels of :func:`_contact` (a law picks one; two laws may share it;
#: NORMAL is the frictionless specialisation of every law, see SPECIALISATIONS)
KISHINO, LAMMPS, LIGGGHTS, NORMAL = 0, 1, 2, 3

# parameter vector layout
P_KN, P_KT, P_CN, P_CT, P_MU = 0, 1, 2, 3, 4
#: LAMMPS' threshold for re-projecting the history onto the tangent plane
LAMMPS_EPSILON = 1e-10


def law_params(material) -> np.ndarray:
    """Parameter vector (kn, kt, cn, ct, mu) from a :class:`scene.Material`."""
    return np.array([material.kn, material.kt, material.cn, material.ct, material.mu], dtype=np.float64)


@njit(cache=True, inline="always")
def _constants(law_params):
    """(kn, kt, cn, ct, mu) of a parameter vector of :func:`law_params`."""
    return law_params[P_KN], law_params[P_KT], law_params[P_CN], law_params[P_CT], law_params[P_MU]


class Overlap(NamedTuple):
    """One touching pair's geometry: the unit normal ``nx, ny`` (from j to
    i), the separation ``dx, dy = x_i - x_j`` (m), ``rinv = 1 / |x_i - x_j|``
    (1/m), the overlap ``delta`` (m, > 0) and the radii ``ri, rj`` (m)."""

    nx: float
    ny: float
    dx: float
    dy: float
    rinv: float
    delta: float
    ri: float
    rj: float


class Relative(NamedTuple):
    """Motion of i relative to j: ``vx, vy = v_i - v_j`` (m/s) and the two
    spins ``wi, wj`` (rad/s).  A law takes two (the module's description):
    the dashpot velocities and the increment velocities."""

    vx: float
    vy: float
    wi: float
    wj: float


class Spring(NamedTuple):
    """A contact's tangential history ``h0, h1``: the ``kishino`` law's
    scalar spring force (N) in ``h0``, the other laws' displacement vector
    (m)."""

    h0: float
    h1: float


class ContactForce(NamedTuple):
    """What a law returns for one touching pair: the normal force ``fn`` (N,
    along n, on i), the tangential force ``ftx, fty`` (N, on i; j gets the
    opposite), the torques ``ti, tj`` (N m, on i and on j), the new history
    ``spring``, the elastic energy ``u`` (J), the viscous power ``pv`` (W)
    and this step's frictional dissipation ``ddf`` (J)."""

    fn: float
    ftx: float
    fty: float
    ti: float
    tj: float
    spring: Spring
    u: float
    pv: float
    ddf: float


class Stiffness(NamedTuple):
    """One touching contact's linearisation (:func:`_tangent`): ``knn,
    ktt, ktn`` (N/m), the arc weights ``si, sj`` of the tangential increment,
    the torque levers ``ti, tj`` (fractions of r) and ``ld``, the levers'
    change with the overlap."""

    knn: float
    ktt: float
    ktn: float
    si: float
    sj: float
    ti: float
    tj: float
    ld: float


@dataclass(frozen=True)
class Law:
    """A contact law.

    ``name`` as scenes and the CLI spell it; ``kernel`` the force routine of
    :func:`_contact` it runs; ``stale_history``: a pair that stops touching
    keeps its tangential history until the next neighbour rebuild, and a
    contact that closes again before then starts from it (LIGGGHTS'
    behaviour, docs/engines.md); otherwise history starts from zero at every
    new contact.  Every law reads the parameter vector of :func:`law_params`.
    """

    name: str
    kernel: int
    stale_history: bool
    summary: str

    @property
    def code(self) -> tuple[int, int, int]:
        """What the compiled pair loop receives: (kernel, stale_history,
        torques); ``torques`` 0 says the kernel never makes a torque, so an
        integrator may leave the spins alone.  This is the general kernel;
        :meth:`compiled` picks a specialisation for a scene."""
        return (self.kernel, int(self.stale_history), 1)

    def compiled(self, material, specialise: bool = True) -> tuple[tuple[int, int, int], str]:
        """The code for a scene's ``material`` and the name of the kernel it
        runs: the first of :data:`SPECIALISATIONS` whose condition the
        material meets ("general" when none does, or when ``specialise`` is
        off).  A specialisation gives the general kernel's results on the
        scenes it applies to (tests/test_contact.py checks bit for bit)."""
        if specialise:
            for spec in SPECIALISATIONS.values():
                if spec.applies(material):
                    return (spec.kernel, int(self.stale_history), int(spec.torques)), spec.name
        return self.code, "general"

    def params(self, material) -> np.ndarray:
        return law_params(material)


@dataclass(frozen=True)
class Specialisation:
    """A cheaper force kernel for the scenes on which part of every law is
    identically zero (docs/architecture.md, "Specialised kernels").

    ``applies(material)`` says when; ``example(material)``: the nearest
    material it applies to (what the bench times it on); ``kernel`` is the
    :func:`_contact` routine it runs in place of the law's; ``torques``:
    whether it can make a torque at all."""

    name: str
    kernel: int
    torques: bool
    applies: Callable[..., bool]
    example: Callable[..., object]
    summary: str


def _frictionless(material) -> bool:
    # no Coulomb limit and no tangential dashpot: every law's tangential
    # force, torque and history stay exactly zero
    return material.mu == 0.0 and material.ct == 0.0


SPECIALISATIONS = Registry("kernel specialisation", [
    Specialisation("frictionless", NORMAL, False, _frictionless,
                   lambda material: dataclasses.replace(material, friction_deg=0.0, ct=0.0),
                   "friction_deg = 0 and ct = 0: normal spring and dashpot only; no tangential history, "
                   "torque or spin"),
])


LAWS = Registry("scene.law", [
    Law("kishino", KISHINO, False, "the paper's law (eqs. 10-22), lever arms r"),
    Law("lammps", LAMMPS, False, "pair granular hooke / linear_history / damping velocity (LAMMPS)"),
    Law("liggghts", LIGGGHTS, True, "hooke/stiffness, tangential history, absolute damping (LIGGGHTS)"),
    Law("liggghts-fresh", LIGGGHTS, False, "the liggghts law with history reset at opening (diagnostic)"),
])


@njit(cache=True)
def _kishino(law_params, pair: Overlap, velocity: Relative, increment: Relative, spring: Spring, dt, update):
    kn, kt, cn, ct, mu = _constants(law_params)
    nx, ny, dx, dy, rinv, delta, ri, rj = pair
    vrx, vry, wi, wj = velocity
    brx, bry, bwi, bwj = increment
    h0, h1 = spring
    tx = -ny
    ty = nx
    vn = vrx * nx + vry * ny  # < 0 while approaching
    pn = kn * delta  # spring part, never negative for a touching pair
    fn = pn - cn * vn
    # tangential velocity of i's contact point relative to j's (full radii)
    vt = vrx * tx + vry * ty - (ri * wi + rj * wj)
    pt_old = h0
    pt = pt_old
    if update:
        pt = pt_old + kt * dt * (brx * tx + bry * ty - (ri * bwi + rj * bwj))
    cap = mu * pn
    ddf = 0.0
    if abs(pt) > cap:
        trial = pt
        pt = math.copysign(cap, trial)
        ddf = 0.5 * (pt_old + pt) * (trial - pt) / kt
    ft = -(pt + ct * vt)  # along t, on i
    u = 0.5 * pn * delta + 0.5 * pt * pt / kt
    pv = cn * vn * vn + ct * vt * vt
    return ContactForce(fn, ft * tx, ft * ty, -ri * ft, -rj * ft, Spring(pt, 0.0), u, pv, ddf)


@njit(cache=True)
def _lammps(law_params, pair: Overlap, velocity: Relative, increment: Relative, spring: Spring, dt, update):
    kn, kt, cn, ct, mu = _constants(law_params)
    nx, ny, dx, dy, rinv, delta, ri, rj = pair
    vrx, vry, wi, wj = velocity
    brx, bry, bwi, bwj = increment
    h0, h1 = spring
    vn = vrx * nx + vry * ny
    fn = kn * delta - cn * vn  # hooke + damping velocity, no clamp
    fscrit = mu * abs(fn)
    # v_tr = v_t - (r_i w_i + r_j w_j) z x n, full radii
    wr = ri * wi + rj * wj
    vtrx = (vrx - vn * nx) - (-wr * ny)
    vtry = (vry - vn * ny) - (wr * nx)
    hx = h0
    hy = h1
    if update:
        rsht = hx * nx + hy * ny
        if abs(rsht) * kt > LAMMPS_EPSILON * fscrit:
            shrmag = math.sqrt(hx * hx + hy * hy)
            hx -= rsht * nx
            hy -= rsht * ny
            prjmag = math.sqrt(hx * hx + hy * hy)
            s = shrmag / prjmag if prjmag > 0 else 0.0
            hx *= s
            hy *= s
        hpx = hx
        hpy = hy
        bn = brx * nx + bry * ny
        bwr = ri * bwi + rj * bwj
        hx += dt * ((brx - bn * nx) - (-bwr * ny))
        hy += dt * ((bry - bn * ny) - (bwr * nx))
    else:
        hpx = hx
        hpy = hy
    fdx = -ct * vtrx
    fdy = -ct * vtry
    fsx = -kt * hx + fdx
    fsy = -kt * hy + fdy
    magfs = math.sqrt(fsx * fsx + fsy * fsy)
    ddf = 0.0
    pv = cn * vn * vn + ct * (vtrx * vtrx + vtry * vtry)
    if magfs > fscrit:
        shrmag = math.sqrt(hx * hx + hy * hy)
        if shrmag != 0.0:
            scale = fscrit * (1.0 / magfs)  # the 22 Jul 2025 release's rounding
            fsx *= scale
            fsy *= scale
            nhx = (fsx - fdx) * (-1.0 / kt)
            nhy = (fsy - fdy) * (-1.0 / kt)
            ddf = 0.5 * kt * ((hpx + nhx) * (hx - nhx) + (hpy + nhy) * (hy - nhy))
            hx = nhx
            hy = nhy
        else:
            # LAMMPS zeroes the force when the history is exactly zero
            fsx = 0.0
            fsy = 0.0
            pv = cn * vn * vn
    lev_i = ri - 0.5 * delta
    lev_j = rj - 0.5 * delta
    ncf = nx * fsy - ny * fsx  # z of n x f_t
    u = 0.5 * kn * delta * delta + 0.5 * kt * (hx * hx + hy * hy)
    return ContactForce(fn, fsx, fsy, -lev_i * ncf, -lev_j * ncf, Spring(hx, hy), u, pv, ddf)


@njit(cache=True)
def _liggghts(law_params, pair: Overlap, velocity: Relative, increment: Relative, spring: Spring, dt, update):
    kn, kt, cn, ct, mu = _constants(law_params)
    nx, ny, dx, dy, rinv, delta, ri, rj = pair
    vrx, vry, wi, wj = velocity
    brx, bry, bwi, bwj = increment
    h0, h1 = spring
    ci = ri - 0.5 * delta
    cj = rj - 0.5 * delta
    vn = vrx * nx + vry * ny
    fn = kn * delta - cn * vn
    # LIGGGHTS' association: (c_i w_i + c_j w_j) / r times the separation
    wr = (ci * wi + cj * wj) * rinv
    vtrx = (vrx - vn * nx) + dy * wr
    vtry = (vry - vn * ny) - dx * wr
    sx = h0
    sy = h1
    if update:
        bn = brx * nx + bry * ny
        bwr = (ci * bwi + cj * bwj) * rinv
        sx += dt * ((brx - bn * nx) + dy * bwr)
        sy += dt * ((bry - bn * ny) - dx * bwr)
        sn = sx * nx + sy * ny
        sx -= sn * nx
        sy -= sn * ny
    ftmax = mu * abs(fn)
    ftsx = -kt * sx
    ftsy = -kt * sy
    mag = kt * math.sqrt(sx * sx + sy * sy)  # LIGGGHTS' own rounding of |F_t,shear|
    ddf = 0.0
    if mag > ftmax:
        scale = ftmax / mag
        ftx = ftsx * scale
        fty = ftsy * scale
        nsx = -ftx / kt
        nsy = -fty / kt
        ddf = 0.5 * kt * ((h0 + nsx) * (sx - nsx) + (h1 + nsy) * (sy - nsy))
        sx = nsx
        sy = nsy
        pv = cn * vn * vn  # no tangential damping while sliding
    else:
        ftx = ftsx - ct * vtrx
        fty = ftsy - ct * vtry
        pv = cn * vn * vn + ct * (vtrx * vtrx + vtry * vtry)
    ncf = nx * fty - ny * ftx
    u = 0.5 * kn * delta * delta + 0.5 * kt * (sx * sx + sy * sy)
    return ContactForce(fn, ftx, fty, -ci * ncf, -cj * ncf, Spring(sx, sy), u, pv, ddf)


@njit(cache=True)
def _normal(law_params, pair: Overlap, velocity: Relative):
    """The frictionless kernel: the normal spring and dashpot that every law
    shares (``kn delta - cn v_n``), nothing tangential.  Returns the same
    record as the laws, with zero tangential force, torques and history."""
    kn = law_params[P_KN]
    cn = law_params[P_CN]
    delta = pair.delta
    vn = velocity.vx * pair.nx + velocity.vy * pair.ny
    fn = kn * delta - cn * vn
    return ContactForce(fn, 0.0, 0.0, 0.0, 0.0, Spring(0.0, 0.0), 0.5 * kn * delta * delta, cn * vn * vn, 0.0)


@njit(cache=True)
def _contact(kernel, law_params, pair: Overlap, velocity: Relative, increment: Relative, spring: Spring, dt,
             update) -> ContactForce:
    """Dispatch to one force kernel; returns its :class:`ContactForce`.

    Arguments as the kernels': law_params (5,) law parameters; the pair's
    :class:`Overlap`; the dashpot and the increment velocities
    (:class:`Relative`); dt (s); the history :class:`Spring`; update:
    advance the history."""
    if kernel == NORMAL:
        return _normal(law_params, pair, velocity)
    if kernel == KISHINO:
        return _kishino(law_params, pair, velocity, increment, spring, dt, update)
    elif kernel == LAMMPS:
        return _lammps(law_params, pair, velocity, increment, spring, dt, update)
    return _liggghts(law_params, pair, velocity, increment, spring, dt, update)


@njit(cache=True)
def _released_energy(kernel, law_params, h0, h1):
    """Spring energy a contact held when it opened (counted as frictional
    dissipation: as the normal force vanishes the Coulomb cap bleeds it)."""
    kt = law_params[P_KT]
    if kernel == KISHINO:
        return 0.5 * h0 * h0 / kt
    return 0.5 * kt * (h0 * h0 + h1 * h1)


#: a sliding contact is recognised by its tangential force (or spring) at the
#: Coulomb limit to within this relative rounding (the cap is applied exactly
#: up to one or two roundings)
SLIP_ROUNDING = 1e-12


@njit(cache=True)
def _tangent(kernel, law_params, pair: Overlap, force: ContactForce, ft, cv) -> Stiffness:
    """Linearisation of one touching contact's force for a Newton step
    (docs/dgem-step.md, the Newton solver).

    Arguments: the law's code and parameters; the pair's :class:`Overlap`;
    the law's :class:`ContactForce` (the normal force and the new history
    are read), the tangential force ``ft`` (N, along t on i);
    ``cv`` (1/s) the derivative of the end velocity by the step's increment
    (``gamma / (beta dt)``; the springs take the increment itself).

    With ``u_n = n . (u_i - u_j)`` and the tangential increment ``s = t .
    (u_i - u_j) - (si a_i + sj a_j)`` (``a = r theta`` the arc increments),
    the force changes by ``d fn = -knn u_n`` and ``d ft = -ktt s - ktn u_n``,
    and the torque levers ``l = ti r_i``, ``tj r_j`` by ``ld`` times the
    change of the overlap, ``-u_n``.  Returns a :class:`Stiffness`
    ``(knn N/m, ktt N/m, ktn N/m, si, sj, ti, tj, ld)``: a sticking contact has its spring and dashpot
    ``ktt = kt + ct cv``; a sliding one the slope of its Coulomb limit
    ``ktn`` (unsymmetric) and its remaining tangential dashpot.  The
    geometric terms (the rotation of n) are the caller's, from fn and ft.
    Left out, as small as |v| dt / d or c |v| / (k d) against the terms
    kept: the turn of the dashpots' and the history's directions with n.
    """
    kn, kt, cn, ct, mu = _constants(law_params)
    delta, ri, rj = pair.delta, pair.ri, pair.rj
    fn = force.fn
    h0, h1 = force.spring
    knn = kn + cn * cv
    if kernel == NORMAL:
        return Stiffness(knn, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 0.0)
    if kernel == KISHINO:
        cap = mu * kn * delta
        if abs(h0) >= cap * (1.0 - SLIP_ROUNDING):  # (cap 0, frictionless: no spring at all)
            return Stiffness(knn, ct * cv, -math.copysign(mu * kn, h0), 1.0, 1.0, 1.0, 1.0, 0.0)
        return Stiffness(knn, kt + ct * cv, 0.0, 1.0, 1.0, 1.0, 1.0, 0.0)
    limit = mu * abs(fn)
    if kernel == LAMMPS:
        si = 1.0
        sj = 1.0
        lev_i = (ri - 0.5 * delta) / ri
        lev_j = (rj - 0.5 * delta) / rj
        sliding = abs(ft) >= limit * (1.0 - SLIP_ROUNDING)
    else:
        si = (ri - 0.5 * delta) / ri
        sj = (rj - 0.5 * delta) / rj
        lev_i = si
        lev_j = sj
        sliding = kt * math.sqrt(h0 * h0 + h1 * h1) >= limit * (1.0 - SLIP_ROUNDING)
    if sliding:
        return Stiffness(knn, 0.0, math.copysign(mu, ft) * math.copysign(1.0, fn) * knn, si, sj, lev_i, lev_j, -0.5)
    return Stiffness(knn, kt + ct * cv, 0.0, si, sj, lev_i, lev_j, -0.5)  # levers r - delta / 2
