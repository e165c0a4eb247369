"""Do two native integrators with one contact law share their dt -> 0 limit?

The harness reads a difference between a method at the paper's dt and a
small-dt reference as integration error.  That holds only if every method
of one contact law converges to the same steady state as dt -> 0.  This
module runs the *ladder*: one cell, every chosen method at dt0 x each level,
the same seeds at every level and for every method, and asks three questions
of it (docs/physics.md, "One limit for DGEM and Verlet"):

1. the steady means per method and level, with replica CIs;
2. the difference between two methods at each level, per seed (ratio
   estimator: the replica spread of ``q_a - R q_b`` gives the CI of
   ``R = <q_a> / <q_b>``);
3. each method's extrapolation to dt -> 0 and the difference of the two
   limits.  Each seed's level means are fitted by least squares with the
   same fixed design (``q(dt) = q0 + b dt`` or, where a quadratic term is
   resolved, ``+ c dt^2``), so that every seed yields its own intercept; the
   intercepts of independent seeds are independent replicas, whatever the
   correlation between the levels or the methods of one seed, and their
   spread gives the CI.  The order is chosen by a stated test: the mean
   quadratic coefficient of either method's per-seed fits is resolved from
   0 (family-wise 95% over the two methods; then the quadratic model is
   used).

4. each method's explicit error at the paper's dt, from the dt dependence
   of all methods fitted jointly with the shared limit as their common
   intercept (:func:`joint_fit`): the bias is measured where it is large (at
   the coarse levels) and carried to dt0 by the fit, instead of being the
   difference of two noisy means.  The fit is checked against each method's
   own limit, its lack of fit, and the direct difference dt0 - finest level;
   the summary's first lines state the answer, one sentence per method.

Per strain window (``config.INVARIANCE_WINDOWS`` equal windows of each run)
the same differences are given for tau, to see whether a gap grows with
strain.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from baselines.backend import Backend
from dgem import config
from dgem.integrators import INTEGRATORS
from dgem.io import atomic_write_text
from dgem.builders import paper_cell
from dgem.run import branch, start
from dgem.stats import t_quantile

from .analysis import summarize
from .campaign import RunSpec
from .executor import execute

#: the steady quantities the ladder compares (columns of analysis.summarize)
QUANTITIES = ("tau", "tau_volume", "ratio", "coordination", "ke_density_trans", "ke_density_rot", "sigma_yy")
#: the answer table's quantities: steady tau by eq. 48 and by the volume
#: average, tau_R / tau and the clustering index
ANSWER_QUANTITIES = ("tau", "tau_volume", "ratio", "clustering")


class LimitError(ValueError):
    """A ladder argument out of its range (raised before any run starts)."""


@dataclass(frozen=True)
class Ladder:
    """One cell's ladder: ``model``, ``packing``, ``rate`` (1/s), the native
    ``methods`` (integrator names), dt ``levels`` (multiples of config.DT),
    ``seeds``, ``strain`` of each run and the contact ``law``;
    ``steady_strain``: the strain from which each run's steady means are
    taken (None: its second half, as everywhere else).  A long run with a
    transient of fixed strain keeps more of its samples: at strain 60 from
    10, 5/3 of the window per unit of cost of the default's."""

    model: str
    packing: float
    rate: float
    methods: tuple[str, ...] = config.LIMIT_METHODS
    levels: tuple[float, ...] = config.LIMIT_LEVELS
    seeds: tuple[int, ...] = tuple(range(1, 17))
    strain: float = config.LIMIT_STRAIN
    law: str = config.DEFAULT_LAW
    steady_strain: float | None = None

    def __post_init__(self):
        if self.model not in config.PRESETS:
            raise LimitError(f"model = {self.model!r}: must be one of {', '.join(config.PRESETS)}")
        for m in self.methods:
            if m not in INTEGRATORS:
                raise LimitError(INTEGRATORS.unknown(m, "methods"))
        if len(set(self.methods)) != len(self.methods) or not 1 <= len(self.methods):
            raise LimitError(f"methods = {','.join(self.methods)}: must name one or more distinct integrators")
        if len(set(self.levels)) < 2 or any(not (math.isfinite(k) and 0.0 < k <= 16.0) for k in self.levels):
            raise LimitError(f"levels = {self.levels!r}: must be at least two distinct multiples of dt in (0, 16]")
        if len(self.seeds) < 3 or len(set(self.seeds)) != len(self.seeds) or min(self.seeds) < 0:
            raise LimitError("seeds: must be at least 3 distinct integers >= 0")
        if not (math.isfinite(self.strain) and 0.0 < self.strain <= 1000.0):
            raise LimitError(f"strain = {self.strain!r}: must be in (0, 1000]")
        if self.steady_strain is not None and not (math.isfinite(self.steady_strain)
                                                   and 0.0 <= self.steady_strain < self.strain):
            raise LimitError(f"steady_strain = {self.steady_strain!r}: must be in [0, strain = {self.strain:g})")

    def window_text(self) -> str:
        """Where each run's steady window lies, in words."""
        return ("its second half" if self.steady_strain is None
                else f"strain {self.steady_strain:g}-{self.strain:g}")

    def backend(self, method: str) -> Backend:
        return Backend(method, method, self.law, label=f"{method} ({self.law} law)")

    def check(self) -> None:
        """Every method takes every level on this cell (its stability
        estimate, dashpots included), checked on the first seed's scene
        before any run: a one-line :class:`LimitError` otherwise."""
        scene = self.specs()[0].scene()
        for m in self.methods:
            limit = self.backend(m).dt_limit(scene)
            for k in sorted(self.levels):
                if config.DT * k > limit:
                    raise LimitError(f"levels: {k:g} x dt0 = {config.DT * k:g} s is above {m}'s stability estimate "
                                     f"on this cell ({limit:.4g} s = {limit / config.DT:.3g} x dt0)")

    def specs(self) -> list[RunSpec]:
        """Every run: seed x method x level, the same seeds everywhere.

        Seed-major, because the executor starts runs in this order: a ladder
        stopped part-way then holds whole seeds (every method and level of
        one seed), which are the replicas its tables count."""
        return [RunSpec(self.model, self.packing, self.rate, self.backend(m), self.strain, seed=s,
                        dt=config.DT * k, role="ladder")
                for s in self.seeds for m in self.methods for k in sorted(self.levels)]


def pathwise(model: str, packing: float, rate: float, *, seed: int, strain0: float,
             horizon: float = config.PATHWISE_HORIZON, methods: tuple[str, str] = config.LIMIT_METHODS,
             levels=config.PATHWISE_LEVELS,
             law: str = config.DEFAULT_LAW) -> pd.DataFrame:
    """The deterministic side of the question: two methods started from one
    state of the sheared cell, do they converge to one trajectory?

    Native Verlet at the paper's dt shears the cell (``seed``) to
    ``strain0``; from that state (positions, velocities, spins, contact
    history) each method runs ``horizon`` seconds at dt0 x each level
    (:func:`dgem.run.branch`).  Returns, per level, the largest distance
    between the two methods' disc positions (m, across the period),
    velocities (m/s) and spin velocities ``r w`` (m/s) at the end, and the
    relative difference of their mean tau (eq. 48) and of their mean spin
    energy over the horizon.  Same limit: the distances fall with dt
    (at first order: both methods' dashpot forces jump at a contact's first
    and last step).  The horizon must stay short of the chaos: two codes a
    round-off apart separate by about 1% per step of dt0 (docs/physics.md)."""
    total = strain0 + horizon * rate  # one sample, at the end: the accumulators are what is read
    scene = paper_cell(model, packing, rate, strain=total, sample_strain=total, seed=seed, law=law)
    source = start(scene, "verlet")
    steps = int(round(strain0 / rate / config.DT))
    code, _ = source.advance(steps)
    if code != 0:
        raise LimitError(f"pathwise: the shearing run stopped with status {code}")
    source.step = steps
    L = scene.domain.length
    h, V = scene.boundary.height, scene.region_area
    rows = []
    for k in levels:
        dt = config.DT * k
        ends = []
        for m in methods:
            R = branch(source, m, dt)
            code, _ = R.advance(int(round(horizon / dt)))
            if code != 0:
                raise LimitError(f"pathwise: {m} at dt0 x {k:g} stopped with status {code}")
            acc = R.accumulator
            tau = h / (2 * V) * (acc["fxu"] - acc["fxl"]) / acc["steps"]
            ends.append((R.scene_state(), tau, acc["kr_sum"] / acc["steps"]))
        (a, ta, ka), (b, tb, kb) = ends
        dx = a.x - b.x
        dx -= L * np.round(dx / L)
        rows.append({"level": k, "dt": dt, "position": float(np.sqrt(dx * dx + (a.y - b.y) ** 2).max()),
                     "velocity": float(np.hypot(a.vx - b.vx, a.vy - b.vy).max()),
                     "spin": float(np.abs(a.r * (a.w - b.w)).max()),
                     "tau_rel": (ta - tb) / abs(tb) if tb else math.nan,
                     "spin_energy_rel": (ka - kb) / kb if kb else math.nan})
    return pd.DataFrame(rows)


def pathwise_orders(table: pd.DataFrame) -> pd.DataFrame:
    """Each channel's order of convergence in a :func:`pathwise` table of
    several states (columns ``seed``, ``strain0``): per state
    ``log(gap at the coarsest level / gap at the finest) / log(dt ratio)``,
    and its median and quartiles over the states.  A state counts only where
    some disc touched something in the horizon (the coarsest level's velocity
    gap above ``config.PATHWISE_ROUNDOFF``); elsewhere both methods move the
    discs ballistically and agree to round-off at every dt."""
    rows = []
    states = []
    for _, g in table.groupby(["seed", "strain0"]):
        g = g.sort_values("level")
        if g.velocity.iloc[-1] > config.PATHWISE_ROUNDOFF:
            states.append(g)
    for channel in ("position", "velocity", "spin", "spin_energy_rel"):
        order = np.array([math.log(abs(g[channel].iloc[-1]) / abs(g[channel].iloc[0]))
                          / math.log(g.level.iloc[-1] / g.level.iloc[0]) for g in states
                          if g[channel].iloc[0] != 0 and g[channel].iloc[-1] != 0])  # an exact 0 has no order
        q25, median, q75 = np.quantile(order, (0.25, 0.5, 0.75)) if order.size else (math.nan,) * 3
        rows.append({"channel": channel, "states": int(order.size), "median": median, "q25": q25, "q75": q75})
    return pd.DataFrame(rows)


def _t(dof: int, confidence: float = config.CONFIDENCE) -> float:
    return t_quantile(0.5 + confidence / 2, dof) if dof >= 1 else math.nan


def _mean_ci(v: np.ndarray, confidence: float = config.CONFIDENCE) -> tuple[float, float]:
    v = np.asarray(v, float)
    v = v[np.isfinite(v)]
    if len(v) < 2:
        return (float(v.mean()) if len(v) else math.nan), math.nan
    return float(v.mean()), _t(len(v) - 1, confidence) * float(v.std(ddof=1)) / math.sqrt(len(v))


def ratio_of_means(a: np.ndarray, b: np.ndarray) -> tuple[float, float, int]:
    """``R - 1`` for ``R = mean(a) / mean(b)`` over paired replicas (seeds
    where both are finite) and its CI half-width, from the replica spread
    of ``(a - R b) / mean(b)`` (the ratio estimator's linearisation); n."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    ok = np.isfinite(a) & np.isfinite(b)
    a, b = a[ok], b[ok]
    n = len(a)
    if n < 2 or b.mean() == 0.0:
        return math.nan, math.nan, n
    R = a.mean() / b.mean()
    z = (a - R * b) / b.mean()
    return float(R - 1.0), _t(n - 1) * float(z.std(ddof=1)) / math.sqrt(n), n


def ratio_difference(a2: np.ndarray, b2: np.ndarray, a1: np.ndarray, b1: np.ndarray) -> tuple[float, float, int]:
    """``mean(a2) / mean(b2) - mean(a1) / mean(b1)`` over paired replicas
    (seeds where all four are finite) and its CI half-width, from the replica
    spread of the difference of the two ratios' linearisations (as
    :func:`ratio_of_means`); n."""
    v = [np.asarray(x, float) for x in (a2, b2, a1, b1)]
    ok = np.logical_and.reduce([np.isfinite(x) for x in v])
    a2, b2, a1, b1 = (x[ok] for x in v)
    n = len(a2)
    if n < 2 or b2.mean() == 0.0 or b1.mean() == 0.0:
        return math.nan, math.nan, n
    R2, R1 = a2.mean() / b2.mean(), a1.mean() / b1.mean()
    z = (a2 - R2 * b2) / b2.mean() - (a1 - R1 * b1) / b1.mean()
    return float(R2 - R1), _t(n - 1) * float(z.std(ddof=1)) / math.sqrt(n), n


def per_seed_fit(levels: np.ndarray, values: np.ndarray, order: int) -> np.ndarray:
    """Least-squares coefficients ``(q0, b, [c])`` of ``q(k) = q0 + b k + c k^2``
    for each row of ``values`` (seeds x levels, k the dt levels), one fixed
    design for every seed: the coefficients are linear in each seed's data."""
    X = np.vander(np.asarray(levels, float), order + 1, increasing=True)
    return np.linalg.lstsq(X, np.asarray(values, float).T, rcond=None)[0].T


def level_table(runs: pd.DataFrame, quantities=QUANTITIES) -> pd.DataFrame:
    """Per method and level: seeds and the ensemble mean of each quantity with its replica CI."""
    rows = []
    for (method, level), g in runs.groupby(["method", "level"]):
        row = {"method": method, "level": level, "dt": level * config.DT, "seeds": len(g)}
        for q in quantities:
            row[q], row[q + "_ci"] = _mean_ci(g[q].to_numpy())
        row["unconverged"] = float(g["unconverged"].sum())
        row["frozen_contacts"] = float(g["frozen_contacts"].sum())
        row["energy_residual_rel"] = float(g["energy_residual_rel"].mean())
        rows.append(row)
    return pd.DataFrame(rows)


def _wide(runs: pd.DataFrame, method: str, q: str) -> pd.DataFrame:
    return runs[runs.method == method].pivot_table(index="seed", columns="level", values=q, aggfunc="first")


def differences(runs: pd.DataFrame, a: str, b: str, quantities=QUANTITIES) -> pd.DataFrame:
    """``a`` against ``b`` at each level (and pooled over the levels), per
    quantity: relative difference of the ensemble means with its CI."""
    rows = []
    for q in quantities:
        wa, wb = _wide(runs, a, q), _wide(runs, b, q)
        for level in sorted(set(wa.columns) & set(wb.columns)):
            seeds = wa.index.intersection(wb.index)
            d, ci, n = ratio_of_means(wa.loc[seeds, level].to_numpy(), wb.loc[seeds, level].to_numpy())
            rows.append({"quantity": q, "level": level, "a": a, "b": b, "seeds": n, "rel_diff": d, "rel_ci": ci})
    return pd.DataFrame(rows)


def pooled_differences(runs: pd.DataFrame, a: str, b: str, max_level: float = 1.0,
                       quantities=QUANTITIES) -> pd.DataFrame:
    """``a`` against ``b`` pooled over the levels both ran up to ``max_level``:
    each seed's mean over those levels is one replica (so the levels of one
    seed may be correlated).  Sharper than one level, but it estimates the
    difference at the levels' mean dt, not at dt -> 0: a check that no
    difference shows at small dt, beside the limits' extrapolation."""
    both = set(runs[runs.method == a].level) & set(runs[runs.method == b].level)
    sub = runs[runs.level.isin([k for k in both if k <= max_level])]
    rows = []
    for q in quantities:
        w = sub.pivot_table(index="seed", columns="method", values=q, aggfunc="mean")
        if a not in w or b not in w:
            continue
        d, ci, n = ratio_of_means(w[a].to_numpy(), w[b].to_numpy())
        rows.append({"quantity": q, "levels": " ".join(f"{k:g}" for k in sorted(set(sub.level))), "seeds": n,
                     "rel_diff": d, "rel_ci": ci})
    return pd.DataFrame(rows)


def window_differences(runs: pd.DataFrame, a: str, b: str) -> pd.DataFrame:
    """tau's relative difference ``a`` vs ``b`` per strain window and level."""
    rows = []
    for w in range(config.INVARIANCE_WINDOWS):
        col = f"a_w{w}"
        wa, wb = _wide(runs, a, col), _wide(runs, b, col)
        for level in sorted(set(wa.columns) & set(wb.columns)):
            seeds = wa.index.intersection(wb.index)
            d, ci, n = ratio_of_means(wa.loc[seeds, level].to_numpy(), wb.loc[seeds, level].to_numpy())
            rows.append({"window": w, "strain_from": w * runs.strain.iloc[0] / config.INVARIANCE_WINDOWS,
                         "level": level, "seeds": n, "rel_diff": d, "rel_ci": ci,
                         "a_mean": float(np.nanmean(wa.loc[seeds, level])),
                         "b_mean": float(np.nanmean(wb.loc[seeds, level]))})
    return pd.DataFrame(rows)


def limits(runs: pd.DataFrame, a: str, b: str, quantities=QUANTITIES) -> pd.DataFrame:
    """Each method's dt -> 0 intercept and the difference of the two, per quantity.

    Only seeds with every level of both methods count.  ``order``: 2 when the
    mean quadratic coefficient of the per-seed quadratic fits is resolved
    from 0 for either method (family-wise 95%: Bonferroni over the two), else 1.  ``slope_*``: the fitted
    coefficient b per unit of dt0 (relative to the intercept)."""
    rows = []
    for q in quantities:
        wa, wb = _wide(runs, a, q), _wide(runs, b, q)
        levels = sorted(set(wa.columns) & set(wb.columns))
        seeds = wa.index.intersection(wb.index)
        ya = wa.loc[seeds, levels].to_numpy(float)
        yb = wb.loc[seeds, levels].to_numpy(float)
        ok = np.isfinite(ya).all(axis=1) & np.isfinite(yb).all(axis=1)
        ya, yb = ya[ok], yb[ok]
        k = np.asarray(levels, float)
        n = len(ya)
        row = {"quantity": q, "a": a, "b": b, "seeds": n, "levels": " ".join(f"{x:g}" for x in k)}
        if n < 3 or len(k) < 2:
            rows.append(row)
            continue
        order = 1
        curvature = []
        if len(k) >= 4:
            for y in (ya, yb):
                c, cci = _mean_ci(per_seed_fit(k, y, 2)[:, 2], 1.0 - (1.0 - config.CONFIDENCE) / 2)
                curvature.append((c, cci))
            if any(abs(c) > cci for c, cci in curvature):
                order = 2
        fa, fb = per_seed_fit(k, ya, order), per_seed_fit(k, yb, order)
        qa, qa_ci = _mean_ci(fa[:, 0])
        qb, qb_ci = _mean_ci(fb[:, 0])
        d, d_ci, _ = ratio_of_means(fa[:, 0], fb[:, 0])
        # lack of fit: each level's ensemble mean against the fitted line, in its replica SE
        lof = []
        for y, f in ((ya, fa), (yb, fb)):
            resid = y - np.vander(k, order + 1, increasing=True) @ f.mean(axis=0)
            se = y.std(axis=0, ddof=1) / math.sqrt(n)
            chi2 = float(np.sum((resid.mean(axis=0) / se) ** 2))
            lof.append(float(stats.chi2.sf(chi2, len(k) - order - 1)) if len(k) > order + 1 else math.nan)
        row.update(order=order, limit_a=qa, limit_a_ci=qa_ci, limit_b=qb, limit_b_ci=qb_ci,
                   limit_rel_diff=d, limit_rel_ci=d_ci,
                   slope_a=float(fa[:, 1].mean() / qa) if qa else math.nan,
                   slope_b=float(fb[:, 1].mean() / qb) if qb else math.nan,
                   curvature_a=curvature[0][0] if curvature else math.nan,
                   curvature_b=curvature[1][0] if curvature else math.nan,
                   lack_of_fit_p_a=lof[0], lack_of_fit_p_b=lof[1])
        rows.append(row)
    return pd.DataFrame(rows)


def _joint_design(cells: list[tuple[str, float]], methods: tuple[str, ...], orders: dict[str, int]) -> np.ndarray:
    """Design matrix of ``q_m(k) = q0 + sum_p c_{m,p} k^p`` (p = 1..orders[m]):
    one row per (method, level) cell, the intercept column shared."""
    cols = [(m, p) for m in methods for p in range(1, orders[m] + 1)]
    X = np.zeros((len(cells), 1 + len(cols)))
    X[:, 0] = 1.0
    for i, (m, k) in enumerate(cells):
        for j, (mj, p) in enumerate(cols):
            if mj == m:
                X[i, 1 + j] = k ** p
    return X


def _coefficients(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Per-seed least-squares coefficients (seeds x columns) of one fixed design."""
    return np.linalg.lstsq(X, Y.T, rcond=None)[0].T


def _lack_of_fit(X: np.ndarray, Y: np.ndarray) -> tuple[float, int]:
    """p-value of Hotelling's T^2 test that the seeds' mean residual is zero.

    Each seed's residual lies in the orthogonal complement of the design's
    columns; projected on an orthonormal basis of it, the seeds are
    independent replicas of a vector whose mean is zero when the model
    holds, whatever the covariance between the cells of one seed (levels
    and methods of one seed may be correlated).  Returns (p, dof)."""
    n, cells = Y.shape
    rank = np.linalg.matrix_rank(X)
    q, _ = np.linalg.qr(X, mode="complete")
    Z = Y @ q[:, rank:]
    dof = cells - rank
    if dof < 1 or n <= dof:
        return math.nan, dof
    zbar = Z.mean(axis=0)
    S = np.cov(Z, rowvar=False, ddof=1).reshape(dof, dof)
    t2 = n * float(zbar @ np.linalg.solve(S, zbar))
    f = t2 * (n - dof) / (dof * (n - 1))
    return float(stats.f.sf(f, dof, n - dof)), dof


def _polynomial(coef: np.ndarray, orders: dict[str, int], methods: tuple[str, ...], method: str,
                k: float) -> np.ndarray:
    """Per seed: ``method``'s fitted departure from the intercept at level k."""
    j, total = 1, np.zeros(len(coef))
    for m in methods:
        for p in range(1, orders[m] + 1):
            if m == method:
                total = total + coef[:, j] * k ** p
            j += 1
    return total


def _largest_dt(q0: np.ndarray, coef: np.ndarray, orders, methods, method: str, tolerance: float,
                kmax: float) -> tuple[float, float]:
    """The largest level up to ``kmax`` below which ``method``'s fitted
    |bias| stays within ``tolerance`` of the limit: (point estimate, the
    level where the bias's upper 95% bound reaches it).  ``kmax`` where it
    never does inside the ladder (a bound, not an estimate)."""
    grid = np.linspace(0.0, kmax, 401)[1:]
    point, bound = kmax, kmax
    for k in grid:
        e = _polynomial(coef, orders, methods, method, k)
        b, ci, _ = ratio_of_means(q0 + e, q0)
        if abs(b) > tolerance and point == kmax:
            point = float(k)
        if abs(b) + ci > tolerance and bound == kmax:
            bound = float(k)
        if point < kmax and bound < kmax:
            break  # both found: the rest of the grid changes neither
    return point, bound


@dataclass(frozen=True)
class _Joint:
    """One quantity's joint fit (:func:`_joint`): the (method, level) cells,
    the complete seeds' values (seeds x cells), the levels per method, the
    order per method, the chosen design and its per-seed coefficients
    (intercept first); ``status`` says why not, where it cannot be made
    (then ``orders``, ``X`` and ``coef`` are None)."""
    methods: tuple[str, ...]
    cells: list
    Y: np.ndarray
    per: dict
    status: str = "fitted"
    orders: dict | None = None
    X: np.ndarray | None = None
    coef: np.ndarray | None = None

    @property
    def q0(self) -> np.ndarray:
        return self.coef[:, 0]

    def departure(self, method: str, k: float) -> np.ndarray:
        """Per seed: ``method``'s fitted q(k) - q0."""
        return _polynomial(self.coef, self.orders, self.methods, method, k)

    def column(self, method: str, power: int) -> int:
        """Index in ``coef`` of ``method``'s coefficient of k^power (power <= its order)."""
        return 1 + sum(self.orders[m] for m in self.methods[:self.methods.index(method)]) + power - 1


def _joint(runs: pd.DataFrame, methods: tuple[str, ...], q: str, orders: dict | None = None) -> _Joint:
    """The joint fit of quantity ``q`` over ``methods`` (see :func:`joint_fit`);
    ``orders``: each method's polynomial order, else chosen by the order test."""
    wide = runs[runs.method.isin(methods)].pivot_table(index="seed", columns=["method", "level"], values=q,
                                                        aggfunc="first")
    cells = [(m, float(k)) for m, k in wide.columns]
    Y = wide.to_numpy(float)
    Y = Y[np.isfinite(Y).all(axis=1)]
    per = {m: sorted(k for mm, k in cells if mm == m) for m in methods}
    if len(Y) < 3 or any(len(per[m]) < 2 for m in methods):
        return _Joint(methods, cells, Y, per, "not estimated: fewer than 3 complete seeds or 2 levels")
    if orders is not None:
        X = _joint_design(cells, methods, orders)
        return _Joint(methods, cells, Y, per, "fitted", orders, X, _coefficients(X, Y))
    # the order: per method, its quadratic term where resolved in the all-quadratic fit
    orders = {m: 1 for m in methods}
    full = {m: 2 if len(per[m]) >= 3 else 1 for m in methods}
    Xf = _joint_design(cells, methods, full)
    if np.linalg.matrix_rank(Xf) == Xf.shape[1] and Xf.shape[0] > Xf.shape[1]:
        cf = _coefficients(Xf, Y)
        bonf = 1.0 - (1.0 - config.CONFIDENCE) / len(methods)
        for m in methods:
            if full[m] == 2:
                j = 1 + sum(full[mm] for mm in methods[:methods.index(m)]) + 1
                c, cci = _mean_ci(cf[:, j], bonf)
                orders[m] = 2 if abs(c) > cci else 1
    X = _joint_design(cells, methods, orders)
    return _Joint(methods, cells, Y, per, "fitted", orders, X, _coefficients(X, Y))


def joint_fit(runs: pd.DataFrame, methods: tuple[str, ...] | None = None, quantities=QUANTITIES,
              tolerances=config.BIAS_TOLERANCES) -> pd.DataFrame:
    """Each method's explicit error at the paper's dt, from its dt dependence.

    All methods of one contact law share their dt -> 0 limit, so the levels
    of every method are fitted together, ``q_m(k) = q0 + b_m k + c_m k^2``
    (k = dt / dt0), the intercept ``q0`` shared.  As in :func:`limits`,
    every seed is fitted with one fixed design (only seeds with every
    (method, level) cell count), so each seed's coefficients are one
    independent replica and their spread gives the CIs, whatever the
    correlation between the cells of one seed.

    Per method the order is 2 where the mean quadratic coefficient of the
    all-quadratic joint fit is resolved (Bonferroni over the methods), else
    1.  The fit is checked three ways: the lack of fit of the joint model
    (Hotelling's T^2 on the per-seed residuals, ``lack_of_fit_p``); the
    shared limit itself (each method fitted alone: its intercept against
    the joint one, ``own_limit_rel`` with its CI, resolved family-wise over
    the methods: ``shared``); and the direct difference between dt0 and the
    finest level beside the fitted one (``direct_rel`` and ``fitted_rel``,
    with ``agrees`` when their per-seed difference is not resolved).  Per
    method and quantity: ``bias_rel`` = ``q_m(dt0) / q0 - 1`` and its 95%
    CI (ratio estimator over the seeds), the mean curve's coefficients
    relative to the limit (``slope_rel`` b / q0 and ``curvature_rel`` c / q0,
    0 at order 1: ``bias_rel`` is their sum), ``resolved`` family-wise over
    the whole table (Bonferroni), and, for every tolerance, the largest
    level at which |bias| is within it (point estimate and the level where
    the upper 95% bound reaches it; the largest level run where it never
    does, ``*_beyond``)."""
    methods = tuple(methods or sorted(set(runs.method)))
    rows = []
    for q in quantities:
        fit = _joint(runs, methods, q)
        if fit.status != "fitted":
            rows += [{"quantity": q, "method": m, "seeds": len(fit.Y), "levels": " ".join(f"{k:g}" for k in fit.per[m]),
                      "status": fit.status} for m in methods]
            continue
        cells, Y, per, orders, coef, q0 = fit.cells, fit.Y, fit.per, fit.orders, fit.coef, fit.q0
        n = len(Y)
        limit, limit_ci = _mean_ci(q0)
        lof, lof_dof = _lack_of_fit(fit.X, Y)
        # what pairing the seeds buys: the median correlation of one seed's runs across (method, level) cells
        corr = np.corrcoef(Y, rowvar=False)
        pairing = float(np.nanmedian(corr[np.triu_indices_from(corr, 1)])) if n > 2 else math.nan
        fine = {m: per[m][0] for m in methods}
        halves = _halves(runs, methods, q, orders)
        walls = runs[runs.method.isin(methods)].groupby(["method", "level"])["wall_s"].mean()
        for m in methods:
            idx = [i for i, c in enumerate(cells) if c[0] == m]
            own = per_seed_fit(np.asarray([cells[i][1] for i in idx]), Y[:, idx], orders[m])
            own_d, own_ci, _ = ratio_of_means(own[:, 0], q0)
            e1 = fit.departure(m, 1.0)
            bias, bias_ci, _ = ratio_of_means(q0 + e1, q0)
            q0_mean = float(q0.mean())
            slope = float(coef[:, fit.column(m, 1)].mean() / q0_mean) if q0_mean else math.nan
            curvature = (float(coef[:, fit.column(m, 2)].mean() / q0_mean) if q0_mean else math.nan) \
                if orders[m] == 2 else 0.0
            row = {"quantity": q, "method": m, "seeds": n, "levels": " ".join(f"{k:g}" for k in per[m]),
                   "order": orders[m], "status": "fitted", "limit": limit, "limit_ci": limit_ci,
                   "bias_rel": bias, "bias_ci": bias_ci, "slope_rel": slope, "curvature_rel": curvature,
                   "lack_of_fit_p": lof, "lack_of_fit_dof": lof_dof, "seed_correlation": pairing,
                   "own_limit_rel": own_d, "own_limit_ci": own_ci, **(halves or {}).get(m, {})}
            # the direct check: dt0 against the finest level, measured and fitted
            if 1.0 in per[m] and fine[m] < 1.0:
                y1, yf = Y[:, cells.index((m, 1.0))], Y[:, cells.index((m, fine[m]))]
                ef = fit.departure(m, fine[m])
                direct, direct_ci, _ = ratio_of_means(y1, yf)
                fitted, fitted_ci, _ = ratio_of_means(q0 + e1, q0 + ef)
                gap, gap_ci = _mean_ci(((y1 - yf) - (e1 - ef)) / yf.mean())
                row.update(fine_level=fine[m], direct_rel=direct, direct_ci=direct_ci, fitted_rel=fitted,
                           fitted_ci=fitted_ci, agrees=bool(abs(gap) <= gap_ci))
            kmax = per[m][-1]
            for tol in tolerances:
                point, bound = _largest_dt(q0, coef, orders, methods, m, tol, kmax)
                name = f"dt_{round(100 * tol):g}pct"
                row[name], row[name + "_bound"] = point * config.DT, bound * config.DT
                row[name + "_beyond"] = bool(bound >= kmax)
                row[name + "_wall_s"] = _wall_at(walls.get(m), bound)
            rows.append(row)
    out = pd.DataFrame(rows)
    if "own_limit_ci" in out:
        # the shared limit: each method's own intercept against the joint one, family-wise over the methods
        out["shared"] = ~(out.own_limit_rel.abs() > _bonferroni(len(methods)) * out.own_limit_ci)
    return family_resolved(out)


def _halves(runs: pd.DataFrame, methods: tuple[str, ...], q: str, orders: dict) -> dict | None:
    """Per method, its bias at dt0 fitted on each half of the steady window
    alone, with the whole window's orders: ``first_rel``, ``second_rel``
    and their paired difference over the seeds, ``change_rel`` with its CI
    (``change_ci``).  A half's mean is ``q -+ q_drift / 2`` (analysis.run_summary:
    the drift is the second half's mean less the first's, and the halves
    hold the same samples, to one).  An error of the steady state is the
    same in both halves; where it changes, the window still holds a
    transient that depends on dt (one level or method settling later than
    another), and the window's error is not the steady one.  None where
    the runs lack ``q``'s drift."""
    drift = q + "_drift"
    if drift not in runs:
        return None
    runs = runs[np.isfinite(runs[q].astype(float)) & np.isfinite(runs[drift].astype(float))]
    first, second = (_joint(runs.assign(**{q: runs[q] + sign * 0.5 * runs[drift]}), methods, q, orders)
                     for sign in (-1.0, 1.0))
    if first.status != "fitted" or second.status != "fitted":
        return None
    out = {}
    for m in methods:
        a1, a2 = first.q0 + first.departure(m, 1.0), second.q0 + second.departure(m, 1.0)
        change, change_ci, _ = ratio_difference(a2, second.q0, a1, first.q0)
        out[m] = {"first_rel": ratio_of_means(a1, first.q0)[0], "second_rel": ratio_of_means(a2, second.q0)[0],
                  "change_rel": change, "change_ci": change_ci}
    return out


def joint_levels(runs: pd.DataFrame, methods: tuple[str, ...] | None = None, quantities=QUANTITIES) -> pd.DataFrame:
    """The joint fit of :func:`joint_fit` level by level: per quantity,
    method and level run, over the same complete seeds, the measured mean
    over the shared limit (``measured_rel`` = <q_m(k)> / <q0> - 1) and the
    fitted one (``fitted_rel``), each with its 95% CI (ratio estimator over
    the seeds: the limit's own uncertainty included).  What the answer's
    figure draws."""
    methods = tuple(methods or sorted(set(runs.method)))
    rows = []
    for q in quantities:
        fit = _joint(runs, methods, q)
        if fit.status != "fitted":
            continue
        for i, (m, k) in enumerate(fit.cells):
            measured, measured_ci, n = ratio_of_means(fit.Y[:, i], fit.q0)
            fitted, fitted_ci, _ = ratio_of_means(fit.q0 + fit.departure(m, k), fit.q0)
            rows.append({"quantity": q, "method": m, "level": k, "seeds": n, "measured_rel": measured,
                         "measured_ci": measured_ci, "fitted_rel": fitted, "fitted_ci": fitted_ci})
    return pd.DataFrame(rows)


def _bonferroni(family: int) -> float:
    """The factor that turns a 95% CI into a family-wise 95% one over ``family`` tests (Bonferroni, normal)."""
    alpha = 1.0 - config.CONFIDENCE
    return float(stats.norm.ppf(1.0 - alpha / (2 * max(family, 1))) / stats.norm.ppf(1.0 - alpha / 2))


def family_resolved(fit: pd.DataFrame) -> pd.DataFrame:
    """``resolved``: a fitted bias whose CI, widened family-wise over every
    fitted row of the table (Bonferroni), excludes 0; ``steady``: unless
    the change of the bias between the halves of the steady window
    (:func:`_halves`) is resolved the same way, family-wise over the rows
    that have it (a row without it counts as steady)."""
    if "bias_ci" not in fit:
        return fit.assign(resolved=False, steady=True)
    fitted = fit.status == "fitted"
    fit = fit.assign(resolved=fitted & (fit.bias_rel.abs() > _bonferroni(int(fitted.sum())) * fit.bias_ci))
    if "change_ci" not in fit:
        return fit.assign(steady=True)
    tested = fitted & np.isfinite(fit.change_ci.astype(float))
    return fit.assign(steady=~(tested & (fit.change_rel.abs() > _bonferroni(int(tested.sum())) * fit.change_ci)))


def stated(row) -> bool:
    """Whether a fitted row of :func:`joint_fit` states its bias at dt0: the
    limit shared, the lack of fit not resolved at 5%, and the bias steady
    over the window (:func:`family_resolved`)."""
    return bool(row.shared and not row.lack_of_fit_p < 1.0 - config.CONFIDENCE and getattr(row, "steady", True))


def answer_table(runs: pd.DataFrame, quantities=ANSWER_QUANTITIES) -> pd.DataFrame:
    """The answer of ``make compare``: per answer point and contact law, every
    backend of that law in the answer ladder (runs with role ``answer``: one
    row per run, as :func:`comparisons.analysis.summarize` gives them)
    fitted jointly (:func:`joint_fit`), each backend's bias at dt0 read off
    the shared fit (every quantity of ``ANSWER_QUANTITIES``); ``resolved``
    family-wise over the whole table; and each
    backend's mean energy-ledger residual at dt0 (native backends).  Steady
    tau by both estimators: eq. 48 (``tau``) and the volume average
    (``tau_volume``, analysis.volume_stress).  Every row of a cell carries
    its :func:`window_steadiness`."""
    ladder = _answer_ladder(runs)
    if not len(ladder):
        return pd.DataFrame()
    quantities = tuple(q for q in quantities if q in ladder)  # runs made before a quantity existed lack it
    parts = []
    windows = {cell: window_steadiness(g) for cell, g in ladder.groupby(["model", "packing", "rate"], sort=False)}
    for (model, packing, rate, law), g in ladder.groupby(["model", "packing", "rate", "law"], sort=False):
        fit = joint_fit(g, tuple(dict.fromkeys(g.method)), quantities=quantities)
        at_dt0 = g[np.isclose(g.level, 1.0)].groupby("method")["energy_residual_rel"].mean()
        fit.insert(0, "law", law)
        fit.insert(0, "rate", rate)
        fit.insert(0, "packing", packing)
        fit.insert(0, "model", model)
        fit["energy_residual_rel"] = fit.method.map(at_dt0)
        for name, value in windows[(model, packing, rate)].items():
            fit[name] = value
        parts.append(fit)
    return family_resolved(pd.concat(parts, ignore_index=True))


def _answer_ladder(runs: pd.DataFrame) -> pd.DataFrame:
    """The answer ladder's runs (role ``answer``), named as the ladder's
    functions take them: ``method`` (the backend) and ``level`` (dt / dt0)."""
    ladder = runs[runs.role == "answer"].rename(columns={"backend": "method"})
    return ladder.assign(level=np.round(ladder["dt"] / config.DT, 12))


def answer_levels(runs: pd.DataFrame, quantities=ANSWER_QUANTITIES) -> pd.DataFrame:
    """:func:`answer_table`'s fits level by level (:func:`joint_levels`):
    per answer point, contact law, quantity, backend and level, the
    measured and the fitted mean over the law's shared limit, with CIs."""
    ladder = _answer_ladder(runs)
    if not len(ladder):
        return pd.DataFrame()
    quantities = tuple(q for q in quantities if q in ladder)
    parts = []
    for (model, packing, rate, law), g in ladder.groupby(["model", "packing", "rate", "law"], sort=False):
        part = joint_levels(g, tuple(dict.fromkeys(g.method)), quantities=quantities)
        if len(part):
            parts.append(part.assign(model=model, packing=packing, rate=rate, law=law))
    if not parts:
        return pd.DataFrame()
    out = pd.concat(parts, ignore_index=True)
    return out[["model", "packing", "rate", "law", *[c for c in out if c not in ("model", "packing", "rate", "law")]]]


def _seed_ratio(runs: pd.DataFrame, excess: pd.Series) -> tuple[float, float]:
    """mean(excess) / mean(tau) over the seeds of ``runs`` (one seed one
    replica, its value the mean over its runs) and the CI half-width, from
    :func:`ratio_of_means`' linearisation (paired by seed)."""
    tau = runs.tau.groupby(runs.seed).mean()
    per_seed = excess.groupby(runs.seed).mean()
    # mean(excess + tau) / mean(tau) - 1 = mean(excess) / mean(tau)
    share, ci, _ = ratio_of_means((per_seed + tau).to_numpy(float), tau.to_numpy(float))
    return share, ci


def window_steadiness(runs: pd.DataFrame) -> dict:
    """Is a cell's steady window steady, over its whole ensemble?  Two
    measures, each a ratio of means over the seeds (:func:`_seed_ratio`;
    each seed's value the mean over every run of it, each backend and
    level), as the volume table's share: ``window_share``, the share of
    eq. 48 that goes into the growth of the interior's moment,
    mean(tau - tau_volume) / mean(tau) (analysis.volume_stress), and
    ``window_drift``, tau's drift between the window's halves,
    mean(tau_drift) / mean(tau).  ``window_steady``: neither is resolved.
    NaN (and not counted) where the runs lack a measure."""
    out = {}
    for name, column in (("window_share", "tau_volume"), ("window_drift", "tau_drift")):
        if column not in runs:
            out[name], out[name + "_ci"] = math.nan, math.nan
            continue
        excess = (runs.tau - runs[column]) if column == "tau_volume" else runs[column]
        out[name], out[name + "_ci"] = _seed_ratio(runs, excess)
    out["window_steady"] = not any(abs(out[n]) > out[n + "_ci"] for n in ("window_share", "window_drift"))
    return out


def level_drift(runs: pd.DataFrame) -> pd.DataFrame:
    """Each level's drift: for every answer cell, backend and dt level of
    the answer ladder (runs with role ``answer``), tau's drift between the
    halves of the steady window over tau, mean(tau_drift) / mean(tau) over
    the seeds (:func:`_seed_ratio`), with its CI and whether it is resolved
    (each at 95%, so about one level in twenty resolves by chance alone);
    and the energy ledger's residual per unit of boundary work over the
    run (``energy_residual``: the mean of ``energy_residual_rel`` over the
    seeds, with its CI; NaN for a backend without a ledger).  Empty without answer runs or drift columns."""
    if runs is None or not len(runs) or not {"role", "tau_drift", "dt"} <= set(runs):
        return pd.DataFrame()
    ladder = runs[runs.role == "answer"]
    rows = []
    for (model, packing, rate, backend, dt), g in ladder.groupby(["model", "packing", "rate", "backend", "dt"],
                                                                 sort=False):
        drift, ci = _seed_ratio(g, g.tau_drift)
        residual, residual_ci = _mean_ci(g.energy_residual_rel if "energy_residual_rel" in g else [])
        rows.append({"model": model, "packing": packing, "rate": rate, "backend": backend,
                     "level": round(float(dt) / config.DT, 12), "seeds": int(g.seed.nunique()), "drift": drift,
                     "drift_ci": ci, "resolved": bool(abs(drift) > ci), "energy_residual": residual,
                     "energy_residual_ci": residual_ci})
    return pd.DataFrame(rows)


def _wall_at(walls: pd.Series | None, level: float) -> float:
    """Mean wall time (s) of one run at ``level``, interpolated over the
    ladder's levels on log-log axes (a run's cost goes as 1/dt)."""
    if walls is None or not len(walls):
        return math.nan
    k = np.log(np.asarray(walls.index, float))
    w = np.log(np.asarray(walls.to_numpy(), float))
    if len(k) == 1:
        return float(np.exp(w[0]) * walls.index[0] / level)
    return float(np.exp(np.interp(math.log(level), k, w, left=w[0] + k[0] - math.log(level),
                                  right=w[-1] + k[-1] - math.log(level))))


def seeds_for(rel_sd: float, resolution: float, power: float = 0.0) -> int:
    """Seeds that resolve a relative difference to +-``resolution`` (95%)
    when one seed's paired difference has relative spread ``rel_sd``; with
    ``power`` > 0, the seeds that detect a true difference of size
    ``resolution`` with that probability (two-sided test at 95%)."""
    z = _t(1000) + (float(stats.norm.ppf(power)) if power > 0 else 0.0)
    return int(math.ceil((z * rel_sd / resolution) ** 2)) if resolution > 0 else 0


def pct(x: float, ci: float) -> str:
    """A relative value and its CI half-width in %, ``n/a`` when either is not finite."""
    return "n/a" if not (math.isfinite(x) and math.isfinite(ci)) else f"{100 * x:+.2f} ± {100 * ci:.2f}%"


def _compared(ladder: Ladder) -> tuple[str, str]:
    """The two methods a ladder compares: its last against its first."""
    return ladder.methods[-1], ladder.methods[0]


def tables(ladder: Ladder, runs: pd.DataFrame) -> dict[str, pd.DataFrame]:
    """Every table of the ladder's report, by name (the CSV files' names)."""
    a, b = _compared(ladder)
    return {"levels": level_table(runs), "differences": differences(runs, a, b), "limits": limits(runs, a, b),
            "pooled": pooled_differences(runs, a, b), "windows": window_differences(runs, a, b),
            "bias": joint_fit(runs, ladder.methods)}


def _dt_text(row, tol: float) -> str:
    name = f"dt_{round(100 * tol):g}pct"
    bound = float(row[name + "_bound"])
    if bool(row[name + "_beyond"]):
        return f"within {100 * tol:g}% at every level run (to {bound / config.DT:g} dt0)"
    return (f"within {100 * tol:g}% up to dt = {bound:.2g} s ({bound / config.DT:.2g} dt0, the upper 95% bound; "
            f"a run of the ladder's strain then takes {float(row[name + '_wall_s']):.2g} s)")


def bias_phrase(row) -> str:
    """What a fitted row of :func:`joint_fit` says of its bias at dt0: the
    value and CI (and whether resolved), or why no error is stated (the
    limit not shared, the fit failing its lack-of-fit test, the bias not
    steady over the window)."""
    if not row.shared:
        return (f"its own dt -> 0 limit differs from the shared one by {pct(row.own_limit_rel, row.own_limit_ci)}, "
                "so no error is stated")
    if row.lack_of_fit_p < 1.0 - config.CONFIDENCE:
        direct = getattr(row, "direct_rel", math.nan)
        return (f"the fit fails its lack-of-fit test (p = {row.lack_of_fit_p:.2g}), so no error is stated"
                + (f"; directly, dt0 against dt0 x {row.fine_level:g}: {pct(direct, row.direct_ci)}"
                   if isinstance(direct, float) and math.isfinite(direct) else ""))
    if not getattr(row, "steady", True):
        return (f"its error changes across the steady window (first half {100 * row.first_rel:+.2f}%, second half "
                f"{100 * row.second_rel:+.2f}%: {pct(row.change_rel, row.change_ci)}, resolved), so no steady-state "
                "error is stated")
    return pct(row.bias_rel, row.bias_ci) + (" (resolved)" if row.resolved else " (not resolved)")


def answer_sentences(ladder: Ladder, bias: pd.DataFrame, levels: pd.DataFrame) -> list[str]:
    """One sentence per method: its error in tau at the paper's dt against
    the shared dt -> 0 limit (value +- CI, or the bound it is below), its
    energy-ledger residual there, and the dt at which it is within 1%."""
    out = []
    tau = bias[bias.quantity == "tau"]
    for r in tau.itertuples():
        row = r._asdict()
        if r.status != "fitted":
            out.append(f"**{r.method}**: tau's error at the paper's dt not estimated ({r.status}).")
            continue
        lv = levels[(levels.method == r.method) & (np.isclose(levels.level, 1.0))]
        ledger = (f"; its energy ledger misses {100 * abs(float(lv.energy_residual_rel.iloc[0])):.2g}% of the "
                  "boundary work there" if len(lv) else "")
        if not stated(r):
            out.append(f"**{r.method}**: tau at the paper's dt: {bias_phrase(r)}{ledger}.")
            continue
        size = (f"differs from the shared dt -> 0 limit by {bias_phrase(r)}" if r.resolved
                else f"is within {100 * (abs(r.bias_rel) + r.bias_ci):.2g}% of the shared dt -> 0 limit "
                     f"({pct(r.bias_rel, r.bias_ci)}, not resolved)")
        out.append(f"**{r.method}**: tau at the paper's dt ({config.DT:g} s) {size}, over {r.seeds} seeds{ledger}; "
                   f"{_dt_text(row, config.BIAS_TOLERANCES[0])}.")
    return out


def report(ladder: Ladder, runs: pd.DataFrame, failed: list[str], computed: dict[str, pd.DataFrame] | None = None
           ) -> str:
    """The ladder's summary as Markdown (``computed``: its :func:`tables`, if at hand)."""
    a, b = _compared(ladder)
    computed = computed or tables(ladder, runs)
    lv, diff, lim, win = (computed[k] for k in ("levels", "differences", "limits", "windows"))
    lines = [f"# dt -> 0 ladder: {ladder.model}, packing {ladder.packing:g}, {ladder.rate:g}/s, {ladder.law} law",
             "", f"{len(ladder.seeds)} seeds ({min(ladder.seeds)}-{max(ladder.seeds)}), strain {ladder.strain:g} "
             f"(steady window: {ladder.window_text()}), levels dt0 x {', '.join(f'{k:g}' for k in sorted(ladder.levels))}, "
             f"dt0 = {config.DT:g} s.  CIs: 95%, over seeds.", "",
             *answer_sentences(ladder, computed["bias"], lv), ""]
    if failed:
        lines += [f"{len(failed)} runs failed and are left out:", *[f"- {f}" for f in failed[:5]],
                  *([f"- and {len(failed) - 5} more (runs.csv lists every finished run)"] if len(failed) > 5 else []),
                  ""]
    lines += ["## Steady means", "", "| method | dt/dt0 | seeds | tau (N/m) | tau_R/tau | coordination | "
              "ke trans (J/m^2) | unconverged steps |", "|---|---|---|---|---|---|---|---|"]
    for r in lv.itertuples():
        lines.append(f"| {r.method} | {r.level:g} | {r.seeds} | {r.tau:.5g} ± {r.tau_ci:.2g} | {r.ratio:.4g} ± "
                     f"{r.ratio_ci:.2g} | {r.coordination:.4g} ± {r.coordination_ci:.2g} | {r.ke_density_trans:.4g} ± "
                     f"{r.ke_density_trans_ci:.2g} | {r.unconverged:g} |")
    lines += ["", f"## {a} against {b}, level by level (relative difference of the ensemble means)", "",
              "| quantity | " + " | ".join(f"dt0 x {k:g}" for k in sorted(ladder.levels)) + " |",
              "|---|" + "---|" * len(ladder.levels)]
    for q, g in diff.groupby("quantity", sort=False):
        cells = {r.level: pct(r.rel_diff, r.rel_ci) for r in g.itertuples()}
        lines.append(f"| {q} | " + " | ".join(cells.get(k, "n/a") for k in sorted(ladder.levels)) + " |")
    pooled = computed["pooled"]
    if len(pooled):
        lines += ["", f"Pooled over the levels up to dt0 ({pooled.levels.iloc[0]}; each seed's mean over them, "
                  f"{int(pooled.seeds.iloc[0])} seeds): " + "; ".join(f"{r.quantity} {pct(r.rel_diff, r.rel_ci)}"
                                                              for r in pooled.itertuples()) + "."]
    lines += ["", "## The dt -> 0 limits (per-seed fits, shared design)", "",
              f"| quantity | seeds | order | {b} limit | {a} limit | {a} - {b} | slope {b} | slope {a} | "
              "lack-of-fit p |", "|---|---|---|---|---|---|---|---|---|"]
    for r in lim.itertuples():
        if not hasattr(r, "order") or not math.isfinite(getattr(r, "limit_a", math.nan)):
            lines.append(f"| {r.quantity} | {r.seeds} | n/a | | | | | | |")
            continue
        lines.append(f"| {r.quantity} | {r.seeds} | {int(r.order)} | {r.limit_b:.5g} ± {r.limit_b_ci:.2g} | "
                     f"{r.limit_a:.5g} ± {r.limit_a_ci:.2g} | {pct(r.limit_rel_diff, r.limit_rel_ci)} | "
                     f"{100 * r.slope_b:+.2f}%/dt0 | {100 * r.slope_a:+.2f}%/dt0 | "
                     f"{r.lack_of_fit_p_b:.2g}, {r.lack_of_fit_p_a:.2g} |")
    lines += ["", "## The explicit error: every method fitted jointly, the dt -> 0 limit shared", "",
              "q_m(k) = q0 + b_m k (+ c_m k^2 where resolved), k = dt/dt0, one fixed design per seed; bias = "
              "q_m(dt0)/q0 - 1, resolved family-wise over the table; own limit: the method fitted alone, against "
              "q0; direct: dt0 against the finest level, beside the fit's value for the same difference.", ""]
    corr = computed["bias"].get("seed_correlation")
    if corr is not None and corr.notna().any():
        lines += [f"One seed's runs correlate across the (method, level) cells by a median r = "
                  f"{float(corr[computed['bias'].quantity == 'tau'].median()):.2f} for tau: pairing the seeds removes "
                  "about that fraction of the variance of a difference between two cells.", ""]
    lines += ["| quantity | method | order | bias at dt0 | resolved | own limit - q0 | direct | fitted | agree | "
              "lack-of-fit p | dt within 1% / 3% / 10% (upper bound, dt0) |", "|---" * 11 + "|"]
    for r in computed["bias"].itertuples():
        if r.status != "fitted":
            lines.append(f"| {r.quantity} | {r.method} | {r.status} | | | | | | | | |")
            continue
        row = r._asdict()
        dts = " / ".join(("≥" if row[f"dt_{round(100 * t):g}pct_beyond"] else "")
                         + f"{row[f'dt_{round(100 * t):g}pct_bound'] / config.DT:.2g}" for t in config.BIAS_TOLERANCES)
        direct = (pct(r.direct_rel, r.direct_ci), pct(r.fitted_rel, r.fitted_ci), "yes" if r.agrees else "NO") \
            if math.isfinite(row.get("direct_rel", math.nan)) else ("n/a", "n/a", "n/a")
        lines.append(f"| {r.quantity} | {r.method} | {r.order} | {pct(r.bias_rel, r.bias_ci)} | "
                     f"{'yes' if r.resolved else 'no'} | {pct(r.own_limit_rel, r.own_limit_ci)}"
                     f"{'' if r.shared else ' (not shared)'} | {direct[0]} | {direct[1]} | {direct[2]} | "
                     f"{r.lack_of_fit_p:.2g} | {dts} |")
    lines += ["", f"## tau by strain window: {a} against {b}", "",
              "| strain | " + " | ".join(f"dt0 x {k:g}" for k in sorted(ladder.levels)) + " |",
              "|---|" + "---|" * len(ladder.levels)]
    for w, g in win.groupby("window"):
        cells = {r.level: pct(r.rel_diff, r.rel_ci) for r in g.itertuples()}
        lo = w * ladder.strain / config.INVARIANCE_WINDOWS
        hi = (w + 1) * ladder.strain / config.INVARIANCE_WINDOWS
        lines.append(f"| {lo:g}-{hi:g} | " + " | ".join(cells.get(k, "n/a") for k in sorted(ladder.levels)) + " |")
    t = lim[lim.quantity == "tau"]
    if len(t) and "limit_rel_ci" in t and math.isfinite(float(t.limit_rel_ci.iloc[0])):
        # the spread of one seed's paired limit difference: what a target resolution would take
        n = int(t.seeds.iloc[0])
        rel_sd = float(t.limit_rel_ci.iloc[0]) * math.sqrt(n) / _t(n - 1)
        lines += ["", f"Resolution reached for tau's limits: ±{100 * float(t.limit_rel_ci.iloc[0]):.2f}% with {n} "
                  f"seeds; ±1.5% would take about {seeds_for(rel_sd, 0.015)} seeds, ±3% about "
                  f"{seeds_for(rel_sd, 0.03)}; a true difference of 3% is detected 80% of the time with about "
                  f"{seeds_for(rel_sd, 0.03, 0.8)} seeds."]
    return "\n".join(lines) + "\n"


def run_ladder(ladder: Ladder, runs: str | Path, out: str | Path, *, workers: int | None = None,
               scheduler: str | None = None, progress: bool = True) -> Path:
    """Run (or find cached) every run of ``ladder`` in ``runs`` and write
    ``out``/runs.csv, levels.csv, differences.csv, limits.csv, pooled.csv,
    windows.csv, bias.csv and summary.md (written last).  Returns the summary's path."""
    specs = ladder.specs()
    outcomes = execute(specs, runs, scheduler=scheduler, workers=workers, progress=progress)
    failed = [f"{o.spec.label()}: {o.status}: {o.reason.splitlines()[0] if o.reason else ''}"
              for o in outcomes if not o.ok]
    table = summarize(outcomes, ladder.steady_strain)
    if table.empty:
        raise LimitError("no run of the ladder finished: " + "; ".join(failed[:3]))
    table = table.rename(columns={"backend": "method"})
    table["level"] = np.round(table["dt"] / config.DT, 12)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    keep = [c for c in table.columns if c not in ("phi_profile", "path")]
    computed = tables(ladder, table)
    for name, frame in {"runs": table[keep], **computed}.items():
        atomic_write_text(out / f"{name}.csv", frame.to_csv(index=False))
    summary = out / "summary.md"
    atomic_write_text(summary, report(ladder, table, failed, computed))
    return summary
