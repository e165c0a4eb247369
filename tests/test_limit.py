"""One dt -> 0 limit for DGEM and Verlet (comparisons/limit.py, docs/physics.md).

Deterministic: with one contact law, velocity Verlet and the DGEM step solved
by Newton must converge to the same collision map and the same trajectory
as dt -> 0; their difference falls at first order (both methods' dashpot
forces jump at a contact's first and last step).  Statistical: the ladder's
per-seed extrapolations must find no difference where two synthetic methods
share their limit, and must resolve one that is there.
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from comparisons import limit
from dgem import builders, config
from dgem.run import RunError, branch, start
from dgem.runfolder import RunFolder
from dgem.scene import Boundary, Domain, Material, Particles, Run, Scene
from harness.cli import main

DT0 = config.DT


def _after(scene: Scene, method: str, dt: float) -> np.ndarray:
    """The free discs' (vx, vy, r w) once every contact has opened again."""
    scene = scene.replace(run={"dt": dt})
    R = start(scene, method)
    code, _ = R.advance(int(scene.duration / dt) + 10)
    assert code == 1  # loop.SEPARATED
    state = R.scene_state()
    free = state.kind == 0
    return np.concatenate([state.vx[free], state.vy[free], state.w[free] * state.r[free]])


def _row_impact(d: float, speed: float, angle_deg: float, *, U: float = 0.36, spin: float = 0.0) -> Scene:
    """One disc of diameter ``d`` hitting an upper-row disc (0.01 m) that
    slides at ``U`` (m/s): the disc-row collisions every tau (eq. 48) is made of."""
    h = 0.1
    th = math.radians(angle_deg)
    v = np.array([speed * math.sin(th), speed * math.cos(th)])  # towards the row, tangential along +x
    t0 = 1e-3 * d / v[1]
    pos = np.array([0.05, h / 2 - 0.005 - d / 2]) - v * t0
    parts = Particles.from_arrays(x=[0.05, pos[0]], y=[h / 2, pos[1]], d=[0.01, d], vx=[U, v[0]], vy=[0, v[1]],
                                  omega=[0, spin], wall=[1, 0])
    return Scene(name="row impact", law="kishino", material=Material(), domain=Domain(length=0.1),
                 boundary=Boundary(rate=2 * U / h, height=h),
                 run=Run(duration=t0 + 2e-3, dt=DT0, sample_interval=0.0, stop_at_separation=True),
                 particles=parts, observables=("stress", "kinetic", "coordination"))


CASES = {
    "disc-disc sliding": lambda: builders.two_discs(0.006, 0.014, 0.3, 70.0),
    "disc-disc, spin, sliding": lambda: builders.two_discs(0.01, 0.01, 0.3, 45.0, spin1=60.0),
    "disc-disc, spins, sticking": lambda: builders.two_discs(0.01, 0.01, 0.3, 20.0, spin1=-80.0, spin2=30.0),
    "on a moving row disc": lambda: _row_impact(0.006, 0.2, 30.0),
    "on a moving row disc, spin": lambda: _row_impact(0.014, 0.2, 40.0, spin=50.0),
}


@pytest.mark.parametrize("case", CASES)
def test_verlet_and_dgem_share_the_collision_map(case):
    """The velocities after an impact (kishino law, friction, damping):
    Verlet's and Newton DGEM's differ by O(dt) and nothing more.  Measured:
    the difference falls 4x per 4x in dt to 6e-6..2e-5 of the speed at
    dt0/512; a term of the law that the two integrators discretised
    differently would leave a floor."""
    scene = CASES[case]()
    gap = []
    for k in (32, 512):
        a, b = _after(scene, "verlet", DT0 / k), _after(scene, "dgem", DT0 / k)
        gap.append(np.abs(a - b).max() / np.abs(b).max())
    assert gap[1] < 5e-5 and gap[1] < gap[0] / 8, gap


def test_verlet_and_dgem_converge_to_one_trajectory_in_a_sheared_cell():
    """From one state of a sheared paper-A cell (strain 3, its contact
    history included), 2 ms of both methods: the largest distance between
    their discs falls at first order (measured 6.6e-7, 1.7e-7, 4.1e-8 m),
    in position, velocity and spin (r w: 1.2e-3, 3.1e-4, 7.8e-5 m/s), and
    so does the difference of their mean spin energies (7e-5, 1.8e-5,
    4e-6): the two updates of w share one limit."""
    d = limit.pathwise("paper-A", 0.55, 10.0, seed=1, strain0=3.0, horizon=2e-3, levels=(0.25, 1 / 16, 1 / 64))
    for channel in ("position", "velocity", "spin", "spin_energy_rel"):
        gap = np.abs(d[channel].to_numpy())
        assert np.all(gap[1:] < gap[:-1] / 3), (channel, d)
    assert d.position.iloc[-1] < 1e-7 and abs(d.tau_rel.iloc[-1]) < 2e-3, d
    assert abs(d.spin_energy_rel.iloc[-1]) < 2e-5, d


def test_branch_starts_from_its_source_and_checks_its_dt():
    """A branch holds its source's discs, contact history and time; a dt
    that does not divide the source's time, or one above the method's
    stability estimate, is refused."""
    scene = builders.paper_cell("paper-A", 0.55, 10.0, strain=0.1, seed=4)
    source = start(scene, "verlet")
    code, _ = source.advance(300)
    assert code == 0
    source.step = 300
    b = branch(source, "dgem", DT0 / 4)
    assert b.step == 1200
    for f in ("x", "y", "vx", "vy", "w"):
        np.testing.assert_array_equal(getattr(b.state, f), getattr(source.state, f))
    k = int(source.pairs.n[0])
    touching = source.pairs.touch[:k] != 0
    assert touching.any()
    np.testing.assert_array_equal(b.pairs.hist[:k][touching], source.pairs.hist[:k][touching])
    with pytest.raises(RunError, match="whole number"):
        branch(source, "verlet", DT0 * 0.7)
    with pytest.raises(RunError, match="stability"):
        branch(source, "verlet", DT0 * 4)


# ---------------------------------------------------------------- statistics

def _synthetic(rng, seeds, levels, limits, slopes, sd=0.13, curvature=0.0, common=0.0):
    """Runs of two methods: tau = q0_m (1 + b_m k + c k^2) (1 + noise), seeds
    independent; ``common``: the sd of a noise term each seed shares between
    all its runs (a seed's disc set and start), which correlates its cells."""
    shared = common * rng.standard_normal(seeds)
    rows = []
    for m, q0, b in zip(("verlet", "dgem"), limits, slopes):
        for k in levels:
            for s in range(seeds):
                rows.append({"method": m, "level": k, "seed": s, "wall_s": 1.0 / k,
                             "tau": q0 * (1 + b * k + curvature * k * k)
                             * (1 + shared[s] + sd * rng.standard_normal())})
    return pd.DataFrame(rows)


def test_limits_find_no_difference_where_the_methods_share_one():
    """Shared limit, different slopes (-1%/dt0 and +0.5%/dt0), 13% noise per
    run: the 95% CI of the limits' difference covers 0 in about 95% of
    ensembles (counted over 200)."""
    rng = np.random.default_rng(5)
    covered = []
    for _ in range(200):
        runs = _synthetic(rng, 48, (0.25, 0.5, 1, 2, 4), (0.08, 0.08), (-0.01, 0.005))
        r = limit.limits(runs, "dgem", "verlet", quantities=("tau",)).iloc[0]
        covered.append(abs(r.limit_rel_diff) <= r.limit_rel_ci)
    assert 0.91 <= np.mean(covered) <= 0.99, np.mean(covered)


def test_limits_resolve_a_difference_that_is_there():
    """Limits 4% apart, 10% noise, 400 seeds: the difference is resolved
    (its CI excludes 0) and the CI contains the true 4%; the level-by-level
    differences see it too."""
    rng = np.random.default_rng(7)
    runs = _synthetic(rng, 400, (0.25, 0.5, 1, 2, 4), (0.08, 0.0832), (-0.01, 0.0), sd=0.10)
    r = limit.limits(runs, "dgem", "verlet", quantities=("tau",)).iloc[0]
    assert r.order == 1
    assert abs(r.limit_rel_diff) > r.limit_rel_ci
    assert abs(r.limit_rel_diff - 0.04) <= r.limit_rel_ci
    d = limit.differences(runs, "dgem", "verlet", quantities=("tau",))
    assert (d.rel_diff - d.rel_ci > 0).all()
    p = limit.pooled_differences(runs, "dgem", "verlet", quantities=("tau",)).iloc[0]
    assert p.levels == "0.25 0.5 1" and p.seeds == 400 and p.rel_diff - p.rel_ci > 0


def test_the_order_test_takes_a_resolved_curvature():
    """A quadratic dt dependence (3% per dt0^2) is resolved and fitted:
    order 2, and the limit is then unbiased; without curvature, order 1."""
    rng = np.random.default_rng(11)
    runs = _synthetic(rng, 200, (0.25, 0.5, 1, 2, 3, 4), (0.08, 0.08), (0.0, 0.0), sd=0.05, curvature=0.03)
    r = limit.limits(runs, "dgem", "verlet", quantities=("tau",)).iloc[0]
    assert r.order == 2
    assert abs(r.limit_a - 0.08) <= r.limit_a_ci * 1.5 and abs(r.limit_b - 0.08) <= r.limit_b_ci * 1.5


def _bias(runs, method, **kw):
    fit = limit.joint_fit(runs, ("verlet", "dgem"), quantities=("tau",), **kw)
    return fit.set_index("method").loc[method]


def test_joint_fit_covers_the_known_bias_at_dt0():
    """Shared limit, Verlet's bias -2% per dt0 and DGEM's +0.5%, 20% noise per
    run plus a 10% part each seed shares between its runs, 48 seeds, levels
    0.5-3: over 300 ensembles the 95% CI of each method's bias at dt0 covers
    the true value 92-98% of the time (binomial sd 1.3% at 300), the shared
    limit is accepted and the lack-of-fit test rejects at about its nominal
    5%."""
    rng = np.random.default_rng(21)
    cover = {"verlet": [], "dgem": []}
    shared, rejected = [], []
    for _ in range(300):
        runs = _synthetic(rng, 48, (0.5, 1, 2, 3), (0.08, 0.08), (-0.02, 0.005), sd=0.2, common=0.1)
        fit = limit.joint_fit(runs, ("verlet", "dgem"), quantities=("tau",), tolerances=())
        for r in fit.itertuples():
            cover[r.method].append(abs(r.bias_rel - {"verlet": -0.02, "dgem": 0.005}[r.method]) <= r.bias_ci)
        shared.append(bool(fit.shared.all()))
        rejected.append(fit.lack_of_fit_p.iloc[0] < 0.05)
    for m, hits in cover.items():
        assert 0.92 <= np.mean(hits) <= 0.98, (m, np.mean(hits))
    assert np.mean(shared) >= 0.93
    assert 0.01 <= np.mean(rejected) <= 0.10, np.mean(rejected)


def test_joint_fit_covers_the_known_bias_with_the_answer_profiles_fewest_seeds():
    """As above with 12 seeds, the fewest a cell and law of the answer
    profile runs (the engines' laws at A 0.7 and Model B), levels 0.5-4:
    over 200 ensembles each method's 95% CI covers its true bias 91-98% of
    the time (binomial sd 1.5%)."""
    rng = np.random.default_rng(5)
    cover = {"verlet": [], "dgem": []}
    for _ in range(200):
        runs = _synthetic(rng, 12, (0.5, 1, 2, 3, 4), (0.08, 0.08), (-0.02, 0.005), sd=0.2, common=0.1)
        for r in limit.joint_fit(runs, ("verlet", "dgem"), quantities=("tau",), tolerances=()).itertuples():
            cover[r.method].append(abs(r.bias_rel - {"verlet": -0.02, "dgem": 0.005}[r.method]) <= r.bias_ci)
    for m, hits in cover.items():
        assert 0.91 <= np.mean(hits) <= 0.98, (m, np.mean(hits))


def test_joint_fit_negative_control_and_injected_bias():
    """Two methods that are one integrator (no dt dependence, one limit):
    nothing resolved, family-wise, in at least 93% of 200 ensembles.  A bias
    injected into one of them, 3% at dt0 growing with dt, is recovered within
    its CI and resolved with 400 seeds; a 3% offset at every level is a
    second limit: the shared limit is rejected, the offset recovered."""
    rng = np.random.default_rng(23)
    quiet = []
    for _ in range(200):
        runs = _synthetic(rng, 48, (0.5, 1, 2, 3), (0.08, 0.08), (0.0, 0.0), sd=0.2)
        fit = limit.joint_fit(runs, ("verlet", "dgem"), quantities=("tau",), tolerances=())
        quiet.append(not fit.resolved.any())
    assert np.mean(quiet) >= 0.93, np.mean(quiet)
    runs = _synthetic(rng, 400, (0.5, 1, 2, 3), (0.08, 0.08), (0.03, 0.0), sd=0.2)
    r = _bias(runs, "verlet", tolerances=())
    assert r.resolved and abs(r.bias_rel - 0.03) <= r.bias_ci and r.shared
    runs = _synthetic(rng, 400, (0.5, 1, 2, 3), (0.08 * 1.03, 0.08), (0.0, 0.0), sd=0.1)
    fit = limit.joint_fit(runs, ("verlet", "dgem"), quantities=("tau",), tolerances=()).set_index("method")
    assert not fit.shared.all()
    own = fit.loc["verlet"].own_limit_rel - fit.loc["dgem"].own_limit_rel
    assert abs(own - 0.03) <= 2 * fit.loc["verlet"].own_limit_ci


def _quadratic(rng, seeds):
    """Runs of two methods sharing the limit 0.08: Verlet's error 1% k + 2% k^2,
    DGEM's none, 5% noise per run, levels 0.25-3."""
    rows = []
    for s in range(seeds):
        for m, (b, c) in {"verlet": (0.01, 0.02), "dgem": (0.0, 0.0)}.items():
            for k in (0.25, 0.5, 1, 2, 3):
                rows.append({"method": m, "level": k, "seed": s, "wall_s": 1.0 / k,
                             "tau": 0.08 * (1 + b * k + c * k * k) * (1 + 0.05 * rng.standard_normal())})
    return pd.DataFrame(rows)


def test_joint_fit_takes_a_resolved_curvature_and_flags_a_misfit():
    """Verlet's error quadratic in dt (1% dt0^-1 + 2% dt0^-2): order 2 for
    Verlet, 1 for DGEM, the bias at dt0 (3%) recovered.  A level that jumps
    off any polynomial (+8% at dt0 only) fails the lack-of-fit test and the
    direct difference disagrees with the fitted one."""
    runs = _quadratic(np.random.default_rng(29), 300)
    fit = limit.joint_fit(runs, ("verlet", "dgem"), quantities=("tau",), tolerances=()).set_index("method")
    assert fit.loc["verlet"].order == 2 and fit.loc["dgem"].order == 1
    assert abs(fit.loc["verlet"].bias_rel - 0.03) <= fit.loc["verlet"].bias_ci
    assert fit.loc["verlet"].agrees
    bad = runs.copy()
    hit = (bad.method == "verlet") & (bad.level == 1)
    bad.loc[hit, "tau"] *= 1.08
    fit = limit.joint_fit(bad, ("verlet", "dgem"), quantities=("tau",), tolerances=()).set_index("method")
    assert fit.loc["verlet"].lack_of_fit_p < 1e-3 and not fit.loc["verlet"].agrees


def test_joint_levels_are_the_fit_level_by_level():
    """The answer figure's numbers: at each (method, level) the measured mean
    over the fitted limit is that ratio of the seeds' means, the fitted one
    lies on the curve slope_rel k + curvature_rel k^2, and at dt0 it is the
    bias joint_fit reports.  On a quadratic Verlet error (1% k + 2% k^2) the
    measured and fitted levels agree within their CIs; a seed missing one
    cell leaves every cell (pairs stay paired)."""
    runs = _quadratic(np.random.default_rng(37), 200)
    runs = runs[~((runs.seed == 0) & (runs.method == "dgem") & (runs.level == 2))]
    fit = limit.joint_fit(runs, ("verlet", "dgem"), quantities=("tau",), tolerances=()).set_index("method")
    levels = limit.joint_levels(runs, ("verlet", "dgem"), quantities=("tau",))
    assert len(levels) == 10 and (levels.seeds == 199).all()
    complete = runs[runs.seed != 0]
    q0 = np.asarray(limit._joint(complete, ("verlet", "dgem"), "tau").q0)
    for r in levels.itertuples():
        f = fit.loc[r.method]
        y = complete[(complete.method == r.method) & (complete.level == r.level)].sort_values("seed").tau
        assert r.measured_rel == pytest.approx(y.mean() / q0.mean() - 1, abs=1e-12)
        assert r.fitted_rel == pytest.approx(f.slope_rel * r.level + f.curvature_rel * r.level**2, abs=1e-12)
        assert abs(r.measured_rel - r.fitted_rel) <= 2 * r.measured_ci
    assert fit.loc["verlet"].curvature_rel == pytest.approx(0.02, abs=0.006) and fit.loc["dgem"].curvature_rel == 0
    at_dt0 = levels[levels.level == 1].set_index("method")
    assert np.allclose(at_dt0.fitted_rel, fit.bias_rel.loc[at_dt0.index], atol=1e-12)
    assert np.allclose(at_dt0.fitted_ci, fit.bias_ci.loc[at_dt0.index], atol=1e-12)


def test_joint_fit_largest_dt_within_a_tolerance():
    """A bias of exactly 2% per dt0, nearly noiseless: within 1% up to
    dt0/2 and within 3% up to 1.5 dt0; 10% is never reached inside the
    ladder (levels to 3 dt0), which is said.  The wall time follows 1/dt."""
    rng = np.random.default_rng(31)
    runs = _synthetic(rng, 24, (0.5, 1, 2, 3), (0.08, 0.08), (0.02, 0.0), sd=1e-5)
    r = _bias(runs, "verlet")
    assert r.dt_1pct == pytest.approx(0.5 * DT0, rel=0.02) and r.dt_1pct_bound <= r.dt_1pct
    assert r.dt_3pct == pytest.approx(1.5 * DT0, rel=0.02) and not r.dt_3pct_beyond
    assert r.dt_10pct_beyond and r.dt_10pct_bound == pytest.approx(3 * DT0)
    assert r.dt_3pct_wall_s == pytest.approx(1.0 / (r.dt_3pct_bound / DT0), rel=1e-6)


def _halves(rng, seeds, first, second, sd=0.1):
    """Runs of Verlet (no error) and DGEM whose bias at dt0 is ``first`` in
    the first half of the steady window and ``second`` in the second, linear
    in dt; each half's mean with its own noise, as a run summary holds
    them: tau the window's mean, tau_drift the second half's less the first's."""
    rows = []
    for s in range(seeds):
        for m in ("verlet", "dgem"):
            for k in (0.5, 1, 2, 3):
                b1, b2 = (first, second) if m == "dgem" else (0.0, 0.0)
                h1, h2 = (0.08 * (1 + b * k) * (1 + sd * rng.standard_normal()) for b in (b1, b2))
                rows.append({"method": m, "level": k, "seed": s, "wall_s": 1.0 / k, "tau": 0.5 * (h1 + h2),
                             "tau_drift": h2 - h1})
    return pd.DataFrame(rows)


def test_the_bias_of_each_window_half_is_fitted_and_a_change_is_caught():
    """A bias the same in both halves of the window (+2% at dt0, 48 seeds):
    the CI of its change between the halves covers 0 in 91-98% of 200
    ensembles (binomial sd 1.5%) and both rows are called steady
    (Bonferroni over the two) in at least 90%; the halves' biases are the
    window's, to the noise.  A bias of 4% in the first half and 0 in the
    second (a transient that depends on dt): the change is recovered within
    its CI, the row is not steady, and no steady-state error is stated."""
    rng = np.random.default_rng(41)
    covered, steady = [], []
    for _ in range(200):
        fit = limit.joint_fit(_halves(rng, 48, 0.02, 0.02), ("verlet", "dgem"), quantities=("tau",),
                              tolerances=()).set_index("method")
        r = fit.loc["dgem"]
        covered.append(abs(r.change_rel) <= r.change_ci)
        steady.append(bool(fit.steady.all()))
    assert 0.91 <= np.mean(covered) <= 0.98, np.mean(covered)
    assert np.mean(steady) >= 0.90, np.mean(steady)
    fit = limit.joint_fit(_halves(rng, 400, 0.04, 0.0, sd=0.05), ("verlet", "dgem"), quantities=("tau",),
                          tolerances=()).set_index("method")
    r = fit.loc["dgem"]
    assert abs(r.change_rel + 0.04) <= r.change_ci and not r.steady and fit.loc["verlet"].steady
    assert r.first_rel == pytest.approx(0.04, abs=0.01) and r.second_rel == pytest.approx(0.0, abs=0.01)
    assert r.bias_rel == pytest.approx(0.02, abs=0.01)  # the window's: the halves' mean
    assert not limit.stated(r) and "no steady-state error is stated" in limit.bias_phrase(r)
    assert limit.stated(fit.loc["verlet"])


def test_ratio_difference_against_known_ratios():
    """The difference of two paired ratios of means, 5% and 2% above 1: its
    CI covers the true 3% in 91-99% of 300 draws."""
    rng = np.random.default_rng(43)
    hits = 0
    for _ in range(300):
        b1, b2 = (1.0 + 0.2 * rng.standard_normal(60) for _ in range(2))
        a2, a1 = 1.05 * b2 * (1 + 0.1 * rng.standard_normal(60)), 1.02 * b1 * (1 + 0.1 * rng.standard_normal(60))
        d, ci, n = limit.ratio_difference(a2, b2, a1, b1)
        hits += abs(d - 0.03) <= ci
        assert n == 60
    assert 0.91 <= hits / 300 <= 0.99


def test_ratio_of_means_against_a_known_ratio():
    rng = np.random.default_rng(3)
    hits = 0
    for _ in range(300):
        b = 1.0 + 0.2 * rng.standard_normal(60)
        a = 1.05 * (1.0 + 0.2 * rng.standard_normal(60))
        d, ci, n = limit.ratio_of_means(a, b)
        hits += abs(d - 0.05) <= ci
        assert n == 60
    assert 0.91 <= hits / 300 <= 0.99


# ----------------------------------------------------------------------- CLI

@pytest.mark.parametrize("args, field", [
    (["--levels", "1,abc"], "levels"), (["--levels", "1"], "levels"), (["--seeds", "9-3"], "seeds"),
    (["--seeds", "1,2"], "seeds"), (["--methods", "verlet,lammps"], "methods"), (["--strain", "-1"], "strain"),
    (["--model", "paper-C"], "model"), (["--law", "hertz"], "law"), (["--packing", "0.99"], "packing"),
    (["--levels", "1,4"], "levels"), (["--workers", "-1"], "workers"),
    (["--steady-strain", "20"], "--steady-strain ="), (["--steady-strain", "-1"], "--steady-strain ="),
])
def test_limit_refuses_bad_input_in_one_line(tmp_path, args, field):
    res = CliRunner().invoke(main, ["limit", "--packing", "0.55", "--runs", str(tmp_path), *args])
    assert res.exit_code == 2, res.output
    assert res.output.startswith("error: ") and field in res.output and len(res.output.splitlines()) == 1
    assert not any(tmp_path.iterdir())  # nothing ran


def test_limit_runs_a_ladder_and_writes_its_report(tmp_path):
    res = CliRunner().invoke(main, ["limit", "--packing", "0.55", "--seeds", "1-3", "--levels", "1,2", "--strain",
                                    "0.3", "--runs", str(tmp_path / "runs"), "--out", str(tmp_path / "rep"),
                                    "--workers", "0"])
    assert res.exit_code == 0, res.output
    runs = pd.read_csv(tmp_path / "rep" / "runs.csv")
    assert len(runs) == 12 and set(runs.method) == {"verlet", "dgem"}
    assert sorted(set(runs.level)) == [1.0, 2.0] and set(runs.seed) == {1, 2, 3}
    # run seed by seed, so that a ladder stopped part-way keeps whole seeds
    assert list(runs.seed) == sorted(runs.seed)
    lim = pd.read_csv(tmp_path / "rep" / "limits.csv")
    assert (lim.seeds[lim.quantity == "tau"] == 3).all()
    text = (tmp_path / "rep" / "summary.md").read_text()
    assert "## The dt -> 0 limits" in text and "dgem - verlet" in text and "Pooled over the levels" in text
    assert (tmp_path / "rep" / "pooled.csv").exists()
    bias = pd.read_csv(tmp_path / "rep" / "bias.csv")
    assert set(bias.method) == {"verlet", "dgem"} and (bias.seeds[bias.quantity == "tau"] == 3).all()
    first = text.split("## ")[0]  # the answer, before any table
    assert "**verlet**: tau at the paper's dt" in first and "**dgem**: tau at the paper's dt" in first


def test_limit_takes_its_steady_means_from_the_strain_asked(tmp_path):
    """--steady-strain moves every run's steady window: tau is the mean of
    the series rows from that strain (the default: the second half)."""
    common = ["limit", "--packing", "0.55", "--seeds", "1-3", "--levels", "1,2", "--strain", "0.3",
              "--runs", str(tmp_path / "runs"), "--workers", "0"]
    for out, extra in (("half", []), ("from", ["--steady-strain", "0.06"])):
        res = CliRunner().invoke(main, [*common, "--out", str(tmp_path / out), *extra])
        assert res.exit_code == 0, res.output
    assert "(steady window: strain 0.06-0.3)" in (tmp_path / "from" / "summary.md").read_text()
    half, late = (pd.read_csv(tmp_path / out / "runs.csv").set_index("key") for out in ("half", "from"))
    for folder in (tmp_path / "runs").iterdir():
        if not (folder / "meta.json").exists():
            continue
        run = RunFolder(folder)
        series = run.series()
        key = run.meta()["key"]
        strain = series.strain.to_numpy()
        assert late.tau[key] == pytest.approx(series.tau[strain > 0.06 + 1e-9].mean(), rel=1e-12)
        assert half.tau[key] == pytest.approx(series.tau[strain > 0.15 + 1e-9].mean(), rel=1e-12)


@pytest.mark.parametrize("args, field", [
    (["--levels", "0.3,1/16"], "levels"), (["--levels", "1/4"], "levels"), (["--levels", "1/4,1/0"], "levels"),
    (["--horizon", "1"], "horizon"), (["--horizon", "0"], "horizon"), (["--strains", "-5"], "strains"),
    (["--methods", "verlet"], "methods"), (["--methods", "verlet,lammps"], "methods"), (["--law", "hertz"], "law"),
    (["--model", "paper-C"], "model"), (["--packing", "0.99"], "packing"), (["--seeds", "4-1"], "seeds"),
    (["--rate", "0"], "rate"), (["--strains", "nan"], "strains"), (["--strains", "1e-9"], "strains"),
])
def test_pathwise_refuses_bad_input_in_one_line(tmp_path, args, field):
    out = tmp_path / "pw.csv"
    res = CliRunner().invoke(main, ["pathwise", "--packing", "0.55", "--out", str(out), *args])
    assert res.exit_code == 2, res.output
    assert res.output.startswith("error: ") and field in res.output and len(res.output.splitlines()) == 1
    assert not out.exists()


def test_pathwise_writes_every_state_and_its_orders(tmp_path):
    """``dgem pathwise``: one state, two levels; the CSV holds both levels,
    and each channel's order is read over the states where a disc touched."""
    out = tmp_path / "pw.csv"
    res = CliRunner().invoke(main, ["pathwise", "--packing", "0.55", "--seeds", "1", "--strains", "3",
                                    "--levels", "1/4,1/16", "--out", str(out)])
    assert res.exit_code == 0, res.output
    table = pd.read_csv(out)
    assert list(table.level) == [0.25, 0.0625] and set(table.seed) == {1}
    assert "spin: order" in res.output and "over 1 of 1 states" in res.output
    orders = limit.pathwise_orders(table).set_index("channel")
    assert orders.loc["spin", "median"] == pytest.approx(math.log(table.spin[0] / table.spin[1]) / math.log(4))
    assert 0.8 < orders.loc["spin", "median"] < 1.3, orders


def test_pathwise_orders_skip_states_where_nothing_touched():
    """A state whose gaps are round-off (no contact in the horizon) would
    read as any order at all: it is left out of the quartiles."""
    rows = []
    for seed, gap in ((1, 1e-3), (2, 1e-11)):
        for k, shrink in ((0.25, 1.0), (1 / 16, 2.0 if seed == 1 else 0.5)):
            rows.append({"seed": seed, "strain0": 5.0, "level": k, "position": gap / shrink, "velocity": gap / shrink,
                         "spin": gap / shrink, "spin_energy_rel": -gap / shrink})
    orders = limit.pathwise_orders(pd.DataFrame(rows))
    assert (orders.states == 1).all() and np.allclose(orders["median"], 0.5), orders
