"""Two-disc collisions against the analytic linear spring-dashpot solution.

Head-on: restitution ``e = exp(-pi z / sqrt(1 - z^2))`` and contact time
``pi / (w sqrt(1 - z^2))`` (docs/physics.md).  With a dashpot the contact
force jumps from ``-cn v_n`` to zero when the contact opens between two
steps, so every fixed-step method makes an O(dt) restitution error whose sign
depends on where in a step the contact ends.  The error is therefore
measured as the RMS over contacts started at evenly spread fractions of a
step (initial gaps shifted by up to one step of travel), and its order of
convergence fitted over dt.

Oblique, in gross sliding: each disc's spin change and the tangential
impulse on it come from one and the same tangential force, so
``r dw / (J_t / m) = -+ m r^2 / I = -+2.5`` for spheres with the paper's
lever arm ``r``; the engine laws use ``r - delta/2`` and fall short by at
most ``delta_max / 2r``.  Linear momentum is conserved by every law; angular
momentum exactly only with the engine laws' midpoint lever arms, while the
paper's lever ``r`` (contact points ``delta`` apart) changes it by at most
``delta_max |J_t|``.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from comparisons import two_body
from dgem import builders, run
from dgem.runfolder import RunFolder
from dgem.scene import Material
from harness.registry import BACKENDS

SPEED = 1.0
D = 0.006
PHASES = 12
DTS = (4e-6, 2e-6, 1e-6, 5e-7)


def _rms_errors(tmp_path, method, material):
    rows = [two_body.phase_errors(BACKENDS[method], dt, tmp_path, material=material, phases=PHASES) for dt in DTS]
    err = np.array([[r["e_restitution"], r["e_contact_time"]] for r in rows])
    order = [np.polyfit(np.log(DTS), np.log(err[:, c]), 1)[0] for c in (0, 1)]
    return err, order


@pytest.mark.parametrize("method", ["verlet", "dgem", "dgem-picard", "dgem-hht"])
def test_head_on_undamped_is_second_order(tmp_path, method):
    """Without dashpots the force is continuous: every method converges at
    order 2 (backends: DGEM by Newton and by the fixed point, and beta 1/4)."""
    err, (order_e, order_tc) = _rms_errors(tmp_path, method, dataclasses.replace(Material(), cn=0.0, ct=0.0))
    assert order_e > 1.7, (err, order_e)
    assert order_tc > 1.8, (err, order_tc)
    assert err[-1, 0] < 1e-4 and err[-1, 1] < 1e-4


@pytest.mark.parametrize("method", ["verlet", "dgem", "dgem-picard", "dgem-hht"])
def test_head_on_damped_converges(tmp_path, method):
    """The paper's damping: restitution first order for every method (the
    contact-end jump); contact time first order for Verlet, whose dashpot
    sees half-step velocities, second order for DGEM (either solver, either beta)."""
    err, (order_e, order_tc) = _rms_errors(tmp_path, method, Material())
    assert order_e > 0.75, (err, order_e)
    assert err[-1, 0] < 5e-3
    if method == "verlet":
        assert 0.9 < order_tc < 1.3, (err, order_tc)
    else:
        assert order_tc > 1.8, (err, order_tc)
    assert err[-1, 1] < 2e-3


@pytest.mark.parametrize("method", ["verlet", "dgem-picard", "dgem"])
@pytest.mark.parametrize("law", ["kishino", "lammps", "liggghts"])
def test_oblique_gross_sliding(tmp_path, method, law):
    d0, d1 = 0.006, 0.010
    scene = builders.two_discs(d0, d1, SPEED, 80.0, law=law, dt=1e-6)
    out = tmp_path / "oblique"
    assert run.run(scene, method, out, progress=False).status == "separated"
    z = vars(RunFolder(out).trajectory())
    ini = RunFolder(out).state("initial")
    r = 0.5 * ini["d"].to_numpy()
    m = ini["m"].to_numpy()
    inertia = 0.4 * m * r * r
    sep = np.stack([z["x"][:, 0] - z["x"][:, 1], z["y"][:, 0] - z["y"][:, 1]], 1)
    n = sep / np.linalg.norm(sep, axis=1)[:, None]
    t = np.stack([-n[:, 1], n[:, 0]], 1)
    gap = np.linalg.norm(sep, axis=1) - r.sum()
    touching = np.flatnonzero(gap < 0)
    assert len(touching) > 50
    delta_max = -gap.min()
    # gross sliding: the contact points' relative tangential velocity never reverses
    slip = [(np.array([z["vx"][k, 0] - z["vx"][k, 1], z["vy"][k, 0] - z["vy"][k, 1]]) @ t[k]
             - (r[0] * z["omega"][k, 0] + r[1] * z["omega"][k, 1])) for k in touching]
    slip = np.array(slip)
    assert np.all(np.sign(slip[0]) * slip > 0.01)
    # tangential impulse on each disc, summed in the rotating contact frame
    tbar = t[:-1] + t[1:]
    tbar /= np.linalg.norm(tbar, axis=1)[:, None]
    jt = []
    for i in (0, 1):
        v = np.stack([z["vx"][:, i], z["vy"][:, i]], 1)
        jt.append(m[i] * np.sum(np.einsum("ij,ij->i", v[1:] - v[:-1], tbar)))
        ratio = r[i] * (z["omega"][-1, i] - z["omega"][0, i]) / (jt[i] / m[i])
        want = (-1 if i == 0 else 1) * m[i] * r[i] ** 2 / inertia[i]
        if law == "kishino":
            # exact relation; the residue is the frame quadrature, O(rotation per step^2)
            assert ratio == pytest.approx(want, rel=1e-6)
        else:
            dev = 1 - ratio / want
            assert 0 < dev <= delta_max / (2 * r[i])
    # momentum
    P = lambda k: m @ np.stack([z["vx"][k], z["vy"][k]], 1)  # noqa: E731
    pscale = float(np.sum(m * np.hypot(z["vx"][0], z["vy"][0])))
    assert np.abs(P(-1) - P(0)).max() <= 1e-13 * pscale
    Lz = lambda k: float(np.sum(m * (z["x"][k] * z["vy"][k] - z["y"][k] * z["vx"][k]) + inertia * z["omega"][k]))  # noqa: E731
    lscale = float(np.sum(m * r.sum() * np.hypot(z["vx"][0], z["vy"][0])))
    dL = abs(Lz(-1) - Lz(0))
    if law == "kishino":
        assert 0 < dL <= delta_max * abs(jt[0])
    else:
        # the Newton solver balances linear momentum exactly but leaves an
        # angular-momentum residual of its tolerance's order (measured 2e-11)
        assert dL <= (1e-9 if method == "dgem" else 1e-12) * lscale


def _ledger_residuals(tmp_path, law, angle, friction_deg):
    """RMS over contact phases of the ledger residual at the end of an
    elastic (undamped) oblique impact, over E0, for each dt of DTS."""
    mat = dataclasses.replace(Material(), cn=0.0, ct=0.0, friction_deg=friction_deg)
    out = []
    for dt in DTS:
        errs = []
        for phase in range(PHASES):
            gap = 1e-3 + (phase / PHASES) * SPEED * dt / D  # contacts starting at spread fractions of a step
            scene = builders.two_discs(D, D, SPEED, angle, material=mat, law=law, dt=dt, gap=gap)
            s = run.run(scene, "verlet", tmp_path / "ledger", progress=False, force=True).series
            errs.append(s.energy_residual.iloc[-1] / (s.ke_trans.iloc[0] + s.ke_rot.iloc[0]))
        out.append(float(np.sqrt(np.mean(np.square(errs)))))
    return np.array(out)


@pytest.mark.parametrize("law", ["kishino", "liggghts"])
def test_elastic_contacts_keep_the_ledger_to_second_order(tmp_path, law):
    """Issue 14, item 4, measured: with elastic contacts (no dashpot) the
    energy ledger closes to O(dt^2), also with a tangential spring sticking
    (30 deg, friction 40 deg) or sliding (60 deg, friction 5 deg), when the
    laws' rotation and lever use the same radii.  (Measured orders 1.96-2.19
    over dt 4e-6 ... 5e-7 s, RMS and maximum over contact phases alike; a
    dense elastic paper-A cell, 1.97.)  The first-order energy error of a
    contact's first step belongs to the dashpot's jump, not to the spring."""
    for angle, mu in ((30.0, 40.0), (60.0, 5.0)):
        err = _ledger_residuals(tmp_path, law, angle, mu)
        order = np.polyfit(np.log(DTS), np.log(err), 1)[0]
        assert order > 1.8, (angle, err, order)


def test_the_lammps_law_leaves_a_dt_independent_energy_residual(tmp_path):
    """LAMMPS' linear_history takes the tangential velocity with the full
    radii but applies the torque with the contact radii r - delta/2, so the
    tangential force's work on the spins is not what its spring stores: the
    model itself, not the integration, fails to conserve energy, by about
    delta / 2r of the tangential energy (measured: 6.6e-4 of E0 for the
    30 deg sticking impact, the same at every dt from 2e-6 s down).  The
    native copy inherits it, bit for bit."""
    err = _ledger_residuals(tmp_path, "lammps", 30.0, 40.0)
    assert err[-1] > 3e-4 and abs(err[-1] / err[-2] - 1.0) < 0.05, err
