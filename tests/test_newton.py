"""The Newton-Krylov DGEM solver (dgem/integrators/newton.py): its linear
algebra against dense NumPy, its contact linearisation against finite
differences of the contact forces, and its steps against the paper's
fixed-point solver of the same equations.
"""
from __future__ import annotations

import numpy as np
import pytest

from comparisons import two_body
from dgem import builders, contact, forces, neighbours
from dgem.integrators import INTEGRATORS
from dgem.integrators import newton
from dgem.run import run
from dgem.runfolder import RunFolder
from dgem.scene import Material
from dgem.state import (SUMS, Forces, History, Linearisation, Motion, PairOptions, chunk_count, make_pairs, make_work,
                        record, record_floats, tangent_rows)

from . import reference as ref
from .cells import overlapping_cell
from .test_limit import _after

LAWS = ("kishino", "lammps", "liggghts")
PRM = contact.law_params(Material())
DT = 1e-5
BETA, GAMMA = 1.0 / 6.0, 0.5
CA, CV = 1.0 / (BETA * DT * DT), GAMMA / (BETA * DT)


def _linearised(law, seed=3, law_params=PRM):
    """A paper-A cell pushed into overlap, with random velocities, spins and
    shear history (sticking and sliding contacts), evaluated once with its
    linearisation.  Returns (state, pairs, work, L)."""
    scene, state = overlapping_cell(law, seed=seed, packing=0.7)
    rng = np.random.default_rng(seed + 1)
    L = scene.domain.length
    pairs = make_pairs(len(state.x))
    assert neighbours._rebuild(state, pairs, L, 0.001) <= pairs.i.shape[0]
    k = int(pairs.n[0])
    pairs.hist[:k] = rng.normal(0, 1e-4, (k, 2)) * (5e4 if law == "kishino" else 1.0)
    if law == "kishino":
        pairs.hist[:k, 1] = 0
    else:  # a vector history lies in the tangent plane, as each step leaves it
        sep = np.stack([state.x[pairs.i[:k]] - state.x[pairs.j[:k]] - pairs.off[:k],
                        state.y[pairs.i[:k]] - state.y[pairs.j[:k]]], 1)
        nvec = sep / np.linalg.norm(sep, axis=1)[:, None]
        pairs.hist[:k] -= np.sum(pairs.hist[:k] * nvec, 1)[:, None] * nvec
    pairs.touch[:k] = 1
    work = make_work(len(state.x), pairs.i.shape[0], krylov=20)
    _evaluate(state, pairs, work, law, law_params, state.x, state.y, np.zeros(len(state.x)), np.zeros(len(state.x)),
              np.zeros(len(state.x)))
    return state, pairs, work, L


def _evaluate(state, pairs, work, law, law_params, x, y, ux, uy, uth):
    """Forces at (x + ux, y + uy) with the velocities and spring increments
    of a step increment (ux, uy, uth) (the Newton step's evaluation, about
    the state's velocities); returns (fx, fy, tq) and leaves the
    linearisation in ``work``."""
    vx, vy, w = state.vx + CV * ux, state.vy + CV * uy, state.w + CV * uth
    sums = record(SUMS)
    fx, fy, tq, fs = (np.zeros(len(x)) for _ in range(4))
    forces._pair_forces(contact.LAWS[law].code, law_params, state._replace(x=x + ux, y=y + uy), pairs, Motion(vx, vy,
                                                                                                              w),
                        Motion((state.vx * DT + ux) / DT, (state.vy * DT + uy) / DT, (state.w * DT + uth) / DT),
                        History(pairs.hist, pairs.touch), History(work.hist, work.touch), Forces(fx, fy, tq, fs, sums),
                        PairOptions(DT, True, True, False), Linearisation(work.mask, work.tan, work.tk, work.ntan,
                                                                          CV), work.chunks)
    return fx, fy, tq


def _dense(state, pairs, work, kscale=1.0):
    nt = int(work.ntan[0])
    return ref.step_matrix_ref(work.tan[:nt], work.tk[:nt], pairs.i, pairs.j, state.kind, state.r, state.m,
                               state.inertia, CA, kscale)


@pytest.mark.parametrize("law", LAWS)
def test_step_matrix_preconditioner_and_gmres_match_dense_numpy(law):
    state, pairs, work, L = _linearised(law)
    nt = int(work.ntan[0])
    assert nt > 20
    sliding = np.count_nonzero(work.tan[:nt]["ktn"])
    assert 3 <= sliding <= nt - 3  # both branches of the linearisation are in the matrix
    kscale = 0.9  # an HHT weight: the contact part alone is scaled
    S = _dense(state, pairs, work, kscale)
    n3 = S.shape[0]
    out = np.zeros(n3)
    newton._mass_term(state, work, CA)
    cols = []
    for c in range(n3):
        e = np.zeros(n3)
        e[c] = 1.0
        newton._matvec(state, pairs, work, kscale, e, out)
        cols.append(out.copy())
    M = np.column_stack(cols)
    scale = np.abs(S).max()
    np.testing.assert_allclose(M, S, rtol=0, atol=1e-13 * scale)
    assert np.abs(S - S.T).max() > 1e-6 * scale  # the slip slope makes it unsymmetric: GMRES, not CG
    newton._block_jacobi(state, pairs, work, kscale)
    for q in range(len(state.x)):
        block = S[3 * q:3 * q + 3, 3 * q:3 * q + 3]
        np.testing.assert_allclose(work.pinv[q].reshape(3, 3), np.linalg.inv(block), rtol=1e-12,
                                   atol=1e-12 * np.abs(np.linalg.inv(block)).max())
    rng = np.random.default_rng(1)
    b = rng.normal(0, 1.0, n3)
    b[np.repeat(state.kind != 0, 3)] = 0.0
    work.res[:] = b
    mv = newton._gmres(state, pairs, work, kscale, 1e-13, 500)
    x = np.linalg.solve(S, b)
    np.testing.assert_allclose(work.sol, x, rtol=0, atol=1e-10 * np.abs(x).max())
    assert mv < n3  # converged before the Krylov space is the whole space
    # an inexact solve stops at its relative residual
    work.res[:] = b
    few = newton._gmres(state, pairs, work, kscale, 1e-2, 500)
    assert few < mv and np.linalg.norm(S @ work.sol - b) <= 1e-2 * np.linalg.norm(b)


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("friction", [0.0, 15.0])
def test_linearisation_matches_finite_differences_of_the_contact_forces(law, friction):
    """The step matrix's contact part is minus the derivative of the contact
    forces by the increment.  Frictionless and undamped it is exact (the
    normal spring and the turn of the normal); with friction and damping it
    leaves out the turn of the dashpot's and the history's directions with
    the normal, terms of relative size |v| dt / d and c |v| / (k d) (about
    3e-4 here), so the bound is 1e-3 of the largest entry.  (Measured: the
    levers' change with the overlap, which it includes, was 1.6e-3 off
    before it was.)"""
    mat = Material(friction_deg=friction) if friction else Material(friction_deg=0.0, cn=0.0, ct=0.0)
    law_params = contact.law_params(mat)
    state, pairs, work, L = _linearised(law, law_params=law_params)
    n = len(state.x)
    x0, y0 = state.x.copy(), state.y.copy()
    z = np.zeros(n)
    nt = int(work.ntan[0])
    K = ref.step_matrix_ref(work.tan[:nt], work.tk[:nt], pairs.i, pairs.j, state.kind, state.r, state.m, state.inertia,
                            0.0, 1.0)
    h = 1e-10  # m: far below the overlaps (1e-4 m), far above the positions' rounding (1e-17 m)
    fd = np.zeros_like(K)
    inner = np.flatnonzero(state.kind == 0)
    for q in inner:
        for c in range(3):
            u = [z.copy(), z.copy(), z.copy()]
            u[c][q] = h / (state.r[q] if c == 2 else 1.0)
            plus = _evaluate(state, pairs, work, law, law_params, x0, y0, *u)
            minus = _evaluate(state, pairs, work, law, law_params, x0, y0, *(-a for a in u))
            for a, (p, m_) in enumerate(zip(plus, minus)):
                d = (p - m_) / (2 * h)
                if a == 2:
                    d = d / state.r  # torque per radius: the arc row
                fd[a::3, 3 * q + c] = -d
    rows = np.repeat(state.kind == 0, 3)
    K, fd = K[np.ix_(rows, rows)], fd[np.ix_(rows, rows)]
    scale = np.abs(K).max()
    err = np.abs(K - fd).max() / scale
    assert err < (1e-6 if not friction else 1e-3), err
    if friction:
        assert np.count_nonzero(work.tan[:nt]["ktn"]) >= 3  # sliding contacts are in it


def test_newton_and_picard_agree_on_a_sheared_cell():
    """The same equations by two solvers: a 52-disc paper-A cell at packing 0.8 sheared to a
    strain of 0.2 from rest by Newton (so that contacts are many), then 300
    steps from that same state by each solver at tol 1e-10: positions agree
    to 1e-9 of the smallest diameter (measured: 6e-11; over such windows
    1e-11 to 2e-10), and both converged at every step with no frozen contact.
    (Where Newton freezes one, the fixed point does not converge either, and
    the two differ by 6e-5 to 2e-4 d after 300 steps: docs/dgem-step.md.)"""
    from dgem.integrators import INTEGRATORS
    from dgem.run import _Runner, resolve

    scene = builders.paper_cell("paper-A", 0.8, 10.0, strain=1.0, seed=3)
    runners = {}
    for method in ("dgem", "dgem-picard"):
        rc = resolve(scene, INTEGRATORS[method], params={"tol": 1e-10, "max_iter": 500})
        runners[method] = _Runner(scene, rc)
        runners[method].init()
    newton_run, picard_run = runners["dgem"], runners["dgem-picard"]
    assert newton_run.advance(2000) == (0, 2000)  # strain 0.2
    newton_run.step = 2000
    picard_run.state = type(newton_run.state)(*(a.copy() for a in newton_run.state))
    picard_run.pairs = type(newton_run.pairs)(*(a.copy() for a in newton_run.pairs))
    picard_run.work = make_work(len(picard_run.state.x), picard_run.pairs.i.shape[0])
    picard_run.step = newton_run.step
    record_floats(picard_run.ledger)[:] = record_floats(newton_run.ledger)  # the energy guard's ledger
    for r in runners.values():
        record_floats(r.accumulator)[:] = 0.0
        assert r.advance(300) == (0, 300)
        r.step += 300
    for r in runners.values():
        acc = r.accumulator
        assert acc["unconv"] == 0, (r.rc.method, acc["unconv"], acc["frozen"], acc["resmax"], acc["itmax"], acc["its"])
    assert newton_run.accumulator["frozen"] == 0
    assert newton_run.accumulator["contacts"] / 300 > 25  # contacts per step
    d = 2 * newton_run.state.r.min()
    for c in ("x", "y"):
        assert np.abs(getattr(newton_run.state, c) - getattr(picard_run.state, c)).max() < 1e-9 * d


@pytest.mark.parametrize("method", ["dgem", "dgem-hht"])
def test_newton_solvers_take_few_evaluations_and_cap_no_step(tmp_path, method):
    """At the paper's dt on a dense sheared cell: every step converged, at most
    5 force evaluations and 40 products per step on average (the issue's
    target; the bench measures it at every size)."""
    scene = builders.paper_cell("paper-A", 0.7, 10.0, strain=0.3, seed=2, sample_strain=0.05)
    s = run(scene, method, tmp_path / method, progress=False).series
    assert s.unconverged.sum() == 0
    assert s.iterations_mean.mean() <= 5.0 and s.matvecs_mean.mean() <= 40.0
    assert INTEGRATORS[method].krylov > 0


@pytest.mark.parametrize("law", LAWS)
def test_newton_and_picard_agree_on_an_oblique_impact(tmp_path, law):
    """Two discs, oblique with spin and friction, both solvers at tol 1e-11:
    the same trajectory to 1e-9 of the velocity scale at every sample (a
    single contact: no status cycling, the fixed point converges)."""
    scene = builders.two_discs(0.006, 0.010, 1.0, 40.0, spin1=50.0, law=law, dt=1e-6)
    out = {}
    for method in ("dgem-picard", "dgem"):
        res = run(scene, method, tmp_path / method, progress=False, tol=1e-11, max_iter=500)
        assert res.status == "separated" and res.series.unconverged.sum() == 0
        out[method] = RunFolder(res.out).trajectory()
    a, b = out["dgem-picard"], out["dgem"]
    assert a.vx.shape == b.vx.shape and a.vx.shape[0] > 50
    for c in ("vx", "vy"):
        assert np.abs(getattr(a, c) - getattr(b, c)).max() < 1e-9 * 1.0
    assert np.abs(a.omega - b.omega).max() < 1e-9 * 1.0 / 0.003


def test_dgem_newton_converges_as_dt_goes_to_zero():
    """Head-on impact, the analytic restitution: the Newton solver's error
    must fall with dt.  It rose on main (1.8e-4, 3.9e-4, 1.8e-3 at dt0/256,
    /1024, /4096): the per-disc stopping test scaled its tolerance with the
    inertial terms that eq. 31 cancels, which grow as 1/dt, so it accepted a
    velocity error of about tol |V0| per step at any dt, and a collision of
    1/dt steps added it up."""
    scene = builders.two_discs(0.006, 0.014, 0.3, 0.0)
    e_exact = two_body.analytic(scene).restitution
    err = []
    for k in (256, 1024, 4096):
        v = _after(scene, "dgem", DT / k)  # (vx, vy, r w) of both discs
        err.append(abs((v[1] - v[0]) / 0.3 - e_exact) / e_exact)
    assert err[2] < err[1] < err[0], err
    assert err[2] < 2e-5, err


def test_verlet_allocates_no_implicit_scratch_and_an_implicit_step_refuses_it():
    """Verlet's Work holds no start-of-step, trial or Newton arrays (length
    0); an implicit step handed such scratch returns NO_SOLVER_ARRAYS and
    moves no disc, where numba, which checks no bounds, would otherwise
    write past."""
    from dgem.integrators.status import NO_SOLVER_ARRAYS
    from dgem.run import start

    scene = builders.paper_cell("paper-A", 0.55, 10.0, strain=0.01, sample_strain=0.01, seed=2)
    verlet = start(scene, "verlet")
    work = verlet.work
    assert work.x0.size == work.hist.size == work.f0x.size == work.res.size == work.tan.size == 0
    assert work.fscale.size == len(verlet.state.x)
    for method in ("dgem", "dgem-picard", "dgem-hht"):
        R = start(scene, method)
        n, capacity = len(R.state.x), R.pairs.i.shape[0]
        assert R.work.x0.size == n and R.work.hist.shape[0] == capacity
        R.work = make_work(n, capacity, implicit=False, krylov=R.krylov)  # the solver's arrays, not the step's
        x = R.state.x.copy()
        code, done = R.advance(1)
        assert (code, done) == (NO_SOLVER_ARRAYS, 0), method
        np.testing.assert_array_equal(R.state.x, x)


def test_a_cell_of_several_chunks_solves_on_any_thread_count_with_the_same_bits():
    """Above one chunk the linearised pair pass, the step matrix's product,
    the dot products and GMRES's updates run over the chunks, on threads
    when there are several: one thread and two give the same bits, the
    linearisation rows are every touching contact in the pairs' order, and
    the product matches a NumPy assembly of the step matrix."""
    import numba

    from dgem import run as run_mod

    scene = builders.scaled_cell(5000, 0.7, 10.0, seed=8)
    runner = run_mod._Runner(scene, run_mod.resolve(scene, INTEGRATORS["dgem"]))
    runner.init()
    assert runner.advance(3)[0] == 0
    state, pairs, work = runner.state, runner.pairs, runner.work
    n = len(state.x)
    assert chunk_count(n) > 1, "one chunk: nothing is split"
    rows = tangent_rows(n, work.chunks)
    k = int(pairs.n[0])
    touching = np.flatnonzero(work.touch[:k] != 0)
    assert len(rows) == work.ntan[0] > 1000 and np.array_equal(work.tk[rows], touching)
    ca = 1.0 / (BETA * runner.rc.dt ** 2)
    newton._mass_term(state, work, ca)
    newton._block_jacobi(state, pairs, work, 1.0)
    v = np.random.default_rng(5).standard_normal(3 * n)
    out = {}
    threads = sorted({1, min(2, numba.config.NUMBA_NUM_THREADS)})
    try:
        for t in threads:
            numba.set_num_threads(t)
            work.chunks.threads[0] = t
            product = np.zeros(3 * n)
            newton._matvec(state, pairs, work, 1.0, v, product)
            dot = newton._dot(v, product, pairs.slot, True, work.chunks)
            work.res[:] = v
            mv = newton._gmres(state, pairs, work, 1.0, 1e-8, 60)
            out[t] = (product, dot, work.sol.copy(), mv)
    finally:
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    one = out[1]
    for t in threads:
        assert np.array_equal(out[t][0], one[0]) and out[t][1] == one[1] and np.array_equal(out[t][2], one[2])
        assert out[t][3] == one[3]
    want = ref.step_product_ref(work.tan[rows], work.tk[rows], pairs.i, pairs.j, state.kind, state.r, state.m,
                                state.inertia, ca, 1.0, v)
    np.testing.assert_allclose(one[0], want, rtol=0, atol=1e-12 * np.abs(want).max())
    assert one[1] == pytest.approx(float(v @ one[0]), rel=1e-12)
    # the solve: (S x - v) small against v (GMRES to eta 1e-8)
    residual = ref.step_product_ref(work.tan[rows], work.tk[rows], pairs.i, pairs.j, state.kind, state.r, state.m,
                                    state.inertia, ca, 1.0, one[2]) - v
    assert np.linalg.norm(residual) <= 1e-7 * np.linalg.norm(v)



def test_the_per_disc_passes_match_numpy_on_any_thread_count():
    """A Newton iteration's per-disc passes on a cell of several chunks: the
    trial state, the residual with its stopping test and maxima, and the
    increment's update equal their vectorised NumPy statements
    (reference.newmark_trial_ref, newton_residual_ref) on a random
    increment, with the same bits on one thread and two."""
    import numba

    from dgem import run as run_mod
    from dgem.config import DGEM_ROUNDOFF

    scene = builders.scaled_cell(5000, 0.7, 10.0, seed=8)
    runner = run_mod._Runner(scene, run_mod.resolve(scene, INTEGRATORS["dgem"]))
    runner.init()
    assert runner.advance(2)[0] == 0
    state, work, dt = runner.state, runner.work, runner.rc.dt
    n = len(state.x)
    assert chunk_count(n) > 1
    rng = np.random.default_rng(9)
    start = {a: getattr(work, a).copy() for a in ("x0", "y0", "vx0", "vy0", "w0", "ax0", "ay0", "aw0")}
    increment = {a: 1e-7 * rng.standard_normal(n) for a in ("dx", "dy", "dth")}
    sol = rng.standard_normal(3 * n)
    alpha, tol = -0.05, 1e-6
    ca, cv0, ca0 = 1.0 / (BETA * dt * dt), 1.0 / (BETA * dt), 0.5 / BETA - 1.0
    out = {}
    try:
        for t in sorted({1, min(2, numba.config.NUMBA_NUM_THREADS)}):
            numba.set_num_threads(t)
            work.chunks.threads[0] = t
            for a, v in increment.items():
                getattr(work, a)[:] = v
            for a in ("x", "y", "vx", "vy", "w", "ax", "ay", "aw"):  # every output written anew
                getattr(state, a)[:] = np.nan
            for a in ("bx", "by", "bw", "res"):
                getattr(work, a)[:] = np.nan
            newton._trial_state(state, work, dt, ca, cv0, ca0, GAMMA)
            trial = {a: getattr(state, a).copy() for a in ("x", "y", "vx", "vy", "w", "ax", "ay", "aw")}
            trial |= {a: getattr(work, a).copy() for a in ("bx", "by", "bw")}
            test = newton._residual(state, work, tol, alpha, ca, cv0, ca0)
            res = work.res.copy()
            work.sol[:] = sol
            newton._move_increment(state, work, -0.5)
            out[t] = (trial, test, res, [getattr(work, a).copy() for a in ("dx", "dy", "dth")])
    finally:
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        work.chunks.threads[0] = 1
    one = out[1]
    for t, (trial, test, res, moved) in out.items():
        assert all(np.array_equal(trial[a], one[0][a], equal_nan=True) for a in trial) and test == one[1]
        assert np.array_equal(res, one[2]) and all(np.array_equal(a, b) for a, b in zip(moved, one[3]))
    trial, test, res, moved = one
    assert np.isfinite(trial["x"]).all() and np.isfinite(res).all()
    want = ref.newmark_trial_ref(*start.values(), *increment.values(), state.kind, dt, BETA, GAMMA)
    free = want["free"]
    for a in ("x", "y", "bx", "by", "bw"):
        np.testing.assert_allclose(trial[a][free] if a[0] == "b" else trial[a], want[a][free] if a[0] == "b"
                                   else want[a], rtol=1e-14, atol=0)
    for a in ("vx", "vy", "w", "ax", "ay", "aw"):
        np.testing.assert_allclose(trial[a][free], want[a][free], rtol=1e-12, atol=1e-12 * np.abs(want[a]).max())
    wres, each, rmax, smax, kmax = ref.newton_residual_ref(
        state.fx, state.fy, state.tq, work.f0x, work.f0y, work.f0t, trial["ax"], trial["ay"], trial["aw"], state.m,
        state.inertia, state.r, state.kind, trial["x"], trial["y"], *increment.values(), start["vx0"],
        start["vy0"], start["w0"], start["ax0"], start["ay0"], start["aw0"], work.fscale, work.kdisc, tol, alpha, dt,
        BETA, DGEM_ROUNDOFF)
    np.testing.assert_allclose(res, wres, rtol=1e-12, atol=1e-12 * np.abs(wres).max())
    assert test[0] == each and test[1:] == pytest.approx((rmax, smax, kmax), rel=1e-12)
    for a, m in zip(("dx", "dy", "dth"), moved):
        step = sol[{"dx": 0, "dy": 1, "dth": 2}[a]::3] * (1.0 / state.r if a == "dth" else 1.0)
        np.testing.assert_allclose(m[free], increment[a][free] - 0.5 * step[free], rtol=1e-14, atol=1e-22)
        assert np.array_equal(m[~free], increment[a][~free])
