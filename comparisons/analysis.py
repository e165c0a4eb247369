"""Campaign analysis: per-run steady statistics, profiles, Bagnold fits, limits.

Rules (every figure and verdict uses these, and nothing else):

* **Steady window**: the second half of each run (``stats.STEADY_FROM``); means
  and 95% confidence intervals from 10 contiguous block means (Student t).
* **Stationarity**: a campaign point counts (in the fits, limits and
  verdicts) only if no drift of tau, tau_R (eqs. 49 and 51), the kinetic
  energy density or the clustering index between the two halves of the steady window is
  resolved over its replicas (``stationarity``, family-wise
  ``STATIONARITY_ALPHA``); points that drift are listed in the report with
  the drift.  A profile may turn this off to analyse as the paper might
  have (the fixed-time variant), and the list still says which drift.
* **Profiles across the gap**: the band between the rows' inner tangent
  lines (height ``h - d_b``, the paper's V) is cut into ``PROFILE_BINS``
  horizontal strips; the packing fraction of a strip is the exact area of the
  interior discs inside it (circle segments) over the strip area, averaged
  over the trajectory frames of the steady window; the velocity profile is
  the mean ``vx`` of the discs whose centres lie in a strip.
* **Clustering index** ``K``: the packing contrast of the steady profile,
  (mean packing of the densest window of half the gap) / (mean packing of
  the other half), divided by the same contrast of the unsheared packings
  that the builder generates for that cell (``REFERENCE_SEEDS`` seeds; this
  removes the walls' own excluded area).  Uniform flow gives K near 1; the
  paper's clustering (a dense block with dilute layers) gives K well above 1.
  ``CLUSTERED`` = 1.5 is the threshold (Model A's uniform flows measured
  0.9-1.45, Model B's clustered ones 1.8-3.5 in the quick profile).  The
  window's position says where the cluster sits.  A velocity index is kept
  for information: ``plug = 1 - (smallest velocity slope over a window of
  half the gap) / (slope over the whole gap)``.
* **Replicas**: every campaign point is an ensemble of independent seeds;
  its 95% CI is Student t over the replicas' steady means (``ensembles``),
  the within-run block CI is kept beside it as a diagnostic.
* **Bagnold range and limit** per (model, backend, packing): a sequential
  departure test with Bonferroni control (``bagnold_range``): the limit is
  the first rate from which every point departs, to the same side, from
  ``tau = a gammadot^2`` fitted to the rates below it (the paper's dashed
  line in Fig. 11 lies between the last rate in range and this one).
* **Fits**: ``a`` by weighted least squares of ``tau = a gammadot^2`` through
  the origin, exponents ``n`` by weighted least squares of ``log tau`` on
  ``log gammadot``, weights from the replica standard errors; each fit is
  made per seed and its CI is Student t over the per-seed results
  (``over_replicas``), one replica: the fit's own CI from block errors.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from dgem import source_hash
from dgem.builders import paper_cell
from dgem.config import (BAGNOLD_MAX_RATE, BLOCKS, DT, INVARIANCE_WINDOWS, LIMIT_ALPHA, PRESETS, PROFILE_BINS,
                         REFERENCE_SEEDS, STATIONARITY_ALPHA)
from dgem.runfolder import RunFolder
from dgem.scene import particle_params
from dgem.stats import CONFIDENCE, STEADY_FROM, block_mean, steady, t_quantile, window_row

Z95 = 1.959963984540054  # two-sided 95% normal quantile


def _segment_below(u: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Area of a disc of radius r below a horizontal line u above its centre."""
    u = np.clip(u, -r, r)
    return r * r * (np.pi / 2 + np.arcsin(u / r)) + u * np.sqrt(np.maximum(r * r - u * u, 0.0))


def _phi_profile(y: np.ndarray, r: np.ndarray, half: float, L: float, bins: int) -> tuple[np.ndarray, np.ndarray]:
    """Packing fraction per strip (exact circle segments), averaged over frames.
    y (F, N) centres, r (N,) radii; strips cut [-half, half] into ``bins``."""
    edges = np.linspace(-half, half, bins + 1)
    area = np.array([(_segment_below(edges[k + 1] - y, r[None, :]) - _segment_below(edges[k] - y, r[None, :]))
                     .sum(axis=1).mean() for k in range(bins)])
    return edges, area / (L * (edges[1] - edges[0]))


def _contrast(phi: np.ndarray) -> tuple[float, int]:
    """(densest half-gap window mean) / (rest mean), and the window's first strip."""
    n, w = len(phi), len(phi) // 2
    k = max(range(n - w + 1), key=lambda i: phi[i:i + w].mean())
    rest = np.r_[phi[:k], phi[k + w:]]
    return float(phi[k:k + w].mean() / max(rest.mean(), 1e-12)), k


@functools.lru_cache(maxsize=None)
def reference_contrast(model: str, packing: float, bins: int = PROFILE_BINS) -> float:
    """Packing contrast of the builder's unsheared packings of this cell,
    averaged over REFERENCE_SEEDS seeds (the walls' own profile)."""
    phis = []
    for seed in range(1, REFERENCE_SEEDS + 1):
        scene = paper_cell(model, packing, 1.0, strain=1.0, seed=seed)
        p = scene.particles.arrays()
        inner = p["wall"] == 0
        half = 0.5 * (scene.boundary.height - float(p["d"][~inner].max()))
        phis.append(_phi_profile(p["y"][inner][None, :], 0.5 * p["d"][inner], half, scene.domain.length, bins)[1])
    return _contrast(np.mean(phis, axis=0))[0]


class RunCell:
    """One run's cell geometry and trajectory, read once; packing and
    velocity profiles over any window of the run (fractions of its time)."""

    def __init__(self, folder: Path):
        run = RunFolder(folder)
        meta = run.meta()
        scene = meta["scene"]
        p = scene["particles"]
        self.rate = float(scene["boundary"]["rate"])
        self.height = float(scene["boundary"]["height"])
        self.length = float(scene["domain"]["length"])
        self.inner = np.array(p["wall"]) == 0
        d = np.array(p["d"])
        self.radius = 0.5 * d[self.inner]
        self.half = 0.5 * (self.height - float(d[~self.inner].max()))
        self.duration = float(meta["steps"]) * float(meta["dt"])
        self.steady_from = steady_from(meta)
        self.traj = run.trajectory()
        self.build = dict(scene["scene"].get("build", {}))

    def contrast_ref(self, bins: int) -> float:
        """The unsheared packings' contrast of this cell (1 for a cell no builder made)."""
        b = self.build
        return reference_contrast(b["builder"], float(b["packing"]), bins) if b.get("builder") in PRESETS else 1.0

    def frames(self, lo: float, hi: float) -> np.ndarray:
        """Mask of the frames with lo <= t / duration < hi (hi = 1 includes the last)."""
        f = np.round(np.asarray(self.traj.t, float) / self.duration, 9)
        return (f >= round(lo, 9)) & ((f < round(hi, 9)) | (hi >= 1.0))

    def profiles(self, lo: float | None = None, hi: float = 1.0, bins: int = PROFILE_BINS) -> dict:
        """Packing and velocity profiles across the gap and the clustering
        index over the frames of [lo, hi) of the run (module docstring;
        lo None: the run's steady window, :func:`steady_from`)."""
        keep = self.frames(self.steady_from if lo is None else lo, hi)
        y = self.traj.y[keep][:, self.inner]
        vx = self.traj.vx[keep][:, self.inner]
        if not len(y):
            return {"clustering": math.nan, "frames": 0}
        edges, phi = _phi_profile(y, self.radius, self.half, self.length, bins)
        idx = np.clip(np.digitize(y, edges) - 1, 0, bins - 1)
        v = np.array([vx[idx == k].mean() if np.any(idx == k) else np.nan for k in range(bins)])
        contrast, where = _contrast(phi)
        ref = self.contrast_ref(bins)
        ys, vs = y.ravel(), vx.ravel()

        def slope(m):
            return float(np.polyfit(ys[m], vs[m], 1)[0]) if m.sum() > 2 else math.nan

        half = self.half
        s_all = slope(np.ones_like(ys, dtype=bool))
        s_min = min(slope(np.abs(ys - c) <= 0.5 * half) for c in np.linspace(-0.5 * half, 0.5 * half, 5))
        return {"edges": edges, "phi": phi, "vx": v, "rate": self.rate, "half": half,
                "wall_speed": 0.5 * self.rate * self.height, "clustering": contrast / ref,
                "contrast": contrast, "contrast_ref": ref, "dense_from": where,
                "dense_central": bool(where == bins // 4), "plug": 1.0 - s_min / s_all if s_all else math.nan,
                "frames": int(keep.sum())}


@functools.lru_cache(maxsize=None)
def contact_time(model: str, packing: float) -> float:
    """Binary contact time (s) of two interior discs of the cell's mean mass
    under its normal spring and dashpot, ``pi / (w sqrt(1 - z^2))`` with
    ``w = sqrt(kn / m_eff)``, ``z = cn / (2 sqrt(kn m_eff))``, m_eff = m / 2
    (docs/physics.md): ``gammadot t_contact << 1`` is the condition under
    which the dynamics in strain units do not depend on the rate."""
    scene = paper_cell(model, packing, 1.0, strain=1.0, seed=1)
    inner = scene.particles.arrays()["wall"] == 0
    m_eff = 0.5 * float(particle_params(scene)["m"][inner].mean())
    kn, cn = scene.material.kn, scene.material.cn
    z = cn / (2.0 * math.sqrt(kn * m_eff))
    return math.pi / (math.sqrt(kn / m_eff) * math.sqrt(1.0 - z * z))


def gap_profiles(folder: Path, bins: int = PROFILE_BINS) -> dict:
    """Packing and velocity profiles across the gap and the clustering index
    over the steady window of one run folder."""
    return RunCell(folder).profiles(bins=bins)


#: quantities whose drift over the steady window decides stationarity
DRIFT_QUANTITIES = ("tau", "tau_R", "tau_R_total", "ke_density_trans", "clustering")


def _rows(n: int, lo: float, hi: float) -> slice:
    """Series rows of the window [lo, hi) of a run of n samples (as ``stats.steady``)."""
    return slice(window_row(lo, n), window_row(hi, n) if hi < 1.0 else n)


def steady_from(meta: dict) -> float:
    """Where a run's steady window starts, as a fraction of its samples:
    ``STEADY_FROM``, or for an adaptive run (``run.until_ci``) the fraction
    it recorded, the start of its capped length's window."""
    return float(meta.get("steady_from", STEADY_FROM))


#: name of the cached run summary in a run folder's derived results
SUMMARY = "summary"


@functools.lru_cache(maxsize=None)
def summary_code() -> str:
    """Hash of the code a run summary depends on (this package and dgem's
    builders, scene and run-folder reader): a cached summary made by other
    code is computed again."""
    return source_hash(("dgem", "comparisons"))


def cached_summary(folder: Path, start: float | None = None) -> dict:
    """:func:`run_summary` of a finished, checked run folder, stored in it
    (``RunFolder.write_derived``) and read back while neither the run nor
    this code changed: a rerun of ``make compare`` does not recompute 540
    summaries.  The stored values round-trip exactly.  ``start``: as for
    :func:`run_summary` (each window its own stored result)."""
    run = RunFolder(folder)
    code = summary_code()
    name = SUMMARY if start is None else f"{SUMMARY}-from-{start!r}"
    pairs = run.derived(name, code)
    if pairs is None:
        pairs = list(run_summary(folder, start).items())  # pairs: the columns keep their order
        run.write_derived(name, code, pairs)
    return dict(pairs)


def volume_stress(series: pd.DataFrame, initial: pd.DataFrame, area: float) -> np.ndarray:
    """Per sample, the volume-averaged shear stress (N/m) by the virial
    theorem: eq. 48's ``tau`` less ``(1/V) dG/dt`` over the sample, G the
    interior's ``sum m y v1`` (``moment_xy`` at each sample's end, from the
    initial state before the first sample; observables.py).  A window's mean
    is eq. 48's mean less ``(G_end - G_start) / (V T)`` exactly, for every
    backend, engines included; a native run's direct average
    ``tau_R_total + tau_contact`` is its check (tests/test_observables.py).
    NaN where the series has no ``moment_xy``."""
    if "moment_xy" not in series:
        return np.full(len(series), np.nan)
    inner = initial["wall"].to_numpy() == 0
    g0 = float(np.sum((initial["m"] * initial["y"] * initial["vx"]).to_numpy(float)[inner]))
    g = np.concatenate([[g0], series["moment_xy"].to_numpy(float)])
    t = np.concatenate([[0.0], series["t"].to_numpy(float)])
    return series["tau"].to_numpy(float) - np.diff(g) / (area * np.diff(t))


def run_summary(folder: Path, start: float | None = None) -> dict:
    """Steady-window statistics of one run folder (one row of the summary).

    Besides the steady means and their block CIs: the drift of each of
    ``DRIFT_QUANTITIES`` (second half of the steady window minus its first
    half, with a block CI for the series quantities), the energy ledger over
    the steady window (``dissipation_over_work``), and per strain window
    ``k`` of ``INVARIANCE_WINDOWS`` the mean of tau / gammadot^2
    (``a_w{k}``) and the clustering index (``K_w{k}``).  The windows are
    those of the run's planned length: an adaptive run that stopped early
    (``run.until_ci``) has its own steady window (:func:`steady_from`) and
    NaN for the strain windows it did not finish.

    ``start``: where the steady window starts, as a fraction of the run (in
    [0, 1)); None, the run's own (:func:`steady_from`).  A long run whose
    transient is a fixed strain keeps more of its samples with it
    (``limit.Ladder.steady_strain``)."""
    run = RunFolder(folder)
    s = run.series()
    meta = run.meta()
    cell = RunCell(folder)
    n = len(s)
    if start is not None:
        if not (math.isfinite(start) and 0.0 <= start < 1.0):
            raise ValueError(f"start = {start!r}: the steady window's start must be a fraction in [0, 1)")
        cell.steady_from = float(start)
    start = cell.steady_from
    out: dict = {}
    for col in ("tau", "sigma_yy", "tau_R", "tau_R_total", "ke_density_trans", "ke_density_rot", "coordination"):
        m = block_mean(steady(s[col], start))
        out[col], out[col + "_ci"] = m.mean, m.ci
    # the volume average (virial theorem) beside eq. 48; their difference is G's growth, zero when steady
    volume = volume_stress(s, run.state("initial"), float(meta["region_area"]))
    m = block_mean(steady(volume, start))
    out["tau_volume"], out["tau_volume_ci"] = m.mean, m.ci
    out["moment_rate_rel"] = (out["tau"] - out["tau_volume"]) / out["tau"] if out["tau"] else math.nan
    direct = (s["tau_R_total"] + s["tau_contact"]) if "tau_contact" in s else pd.Series(np.nan, index=s.index)
    out["tau_volume_direct"] = float(steady(direct, start).mean())
    mid = 0.5 * (start + 1.0)
    for col in DRIFT_QUANTITIES[:-1]:
        q1 = block_mean(s[col].to_numpy(float)[_rows(n, start, mid)], BLOCKS // 2)
        q2 = block_mean(s[col].to_numpy(float)[_rows(n, mid, 1.0)], BLOCKS // 2)
        out[col + "_drift"], out[col + "_drift_ci"] = q2.mean - q1.mean, math.hypot(q1.ci, q2.ci)
    # the volume average's too: the answer asks of either estimator whether its bias is the same in both halves
    q1, q2 = (block_mean(volume[_rows(n, lo, hi)], BLOCKS // 2) for lo, hi in ((start, mid), (mid, 1.0)))
    out["tau_volume_drift"], out["tau_volume_drift_ci"] = q2.mean - q1.mean, math.hypot(q1.ci, q2.ci)
    out["clustering_drift"] = cell.profiles(mid, 1.0)["clustering"] - cell.profiles(start, mid)["clustering"]
    out["clustering_drift_ci"] = math.nan  # no within-run CI: replicas give it
    out.update(_ledger_window(s, start))
    w = float(s["work"].iloc[-1])
    out["energy_residual_rel"] = abs(float(s["energy_residual"].iloc[-1])) / w if w > 0 else math.nan
    out["evals_per_step"] = float(s["iterations_mean"].mean())
    out["unconverged"] = float(s["unconverged"].sum())
    out["frozen_contacts"] = float(s["frozen_contacts"].sum())
    out["wall_s"] = float(meta["wall_s"])
    out["steps"] = int(meta["steps"])
    out["steps_cap"] = int((meta.get("until_ci") or {}).get("steps_cap", meta["steps"]))
    prof = cell.profiles()
    for k in ("clustering", "contrast", "contrast_ref", "dense_from", "dense_central", "plug"):
        out[k] = prof[k]
    out["phi_profile"] = " ".join(f"{x:.3f}" for x in prof["phi"])
    rate2 = cell.rate ** 2
    scale = out["steps_cap"] / out["steps"] if out["steps"] else 1.0  # windows of the planned length
    for k in range(INVARIANCE_WINDOWS):
        lo, hi = scale * k / INVARIANCE_WINDOWS, scale * (k + 1) / INVARIANCE_WINDOWS
        if hi > 1.0 + 1e-9:  # an adaptive run stopped before this window ended
            out[f"a_w{k}"] = out[f"K_w{k}"] = math.nan
            continue
        out[f"a_w{k}"] = float(s["tau"].to_numpy(float)[_rows(n, lo, min(hi, 1.0))].mean() / rate2)
        out[f"K_w{k}"] = cell.profiles(lo, min(hi, 1.0))["clustering"]
    return out


def _ledger_window(s: pd.DataFrame, start: float) -> dict:
    """The energy ledger over the window from ``start`` (fraction of the run) to the end.

    ``work`` is the rows' work W (eq. 45 integrated: tau gammadot V dt), the
    dissipation D the dashpot and slip work of the ledger; a backend without
    them (the engines) gives D = W - dK (the elastic energy's change, bounded
    and small over a long window, unknown there; ``dissipation_source``
    says which).  Returns D / W, the number eq. 47 predicts to be
    1 + tau_R / tau and the steady energy balance 1."""
    n = len(s)
    i0 = _rows(n, start, 1.0).start - 1  # the row at the window's start (cumulative values)
    if i0 < 0:
        return {"dissipation_over_work": math.nan, "dissipation_source": "none"}
    first, last = s.iloc[i0], s.iloc[-1]
    work = float(last["work"] - first["work"])
    diss = float(last["diss_viscous"] + last["diss_friction"] - first["diss_viscous"] - first["diss_friction"])
    source = "ledger"
    if not math.isfinite(diss):
        diss = work - float(last["ke_trans"] + last["ke_rot"] - first["ke_trans"] - first["ke_rot"])
        source = "W - dK"
    return {"dissipation_over_work": diss / work if work > 0 else math.nan, "dissipation_source": source}


def summarize(outcomes, steady_strain: float | None = None) -> pd.DataFrame:
    """One row per finished run: spec fields plus :func:`run_summary`, its
    steady window from the strain ``steady_strain`` where one is given (else
    the run's own, :func:`steady_from`)."""
    rows = []
    for o in outcomes:
        if not o.ok:
            continue
        start = None if steady_strain is None else steady_strain / o.spec.strain
        row = {"model": o.spec.model, "packing": o.spec.packing, "rate": o.spec.rate, "backend": o.spec.backend.name,
               "strain": o.spec.strain, "seed": o.spec.seed, "dt": o.spec.dt, "role": o.spec.role,
               "law": o.spec.backend.contact_law, "until_ci": o.spec.until_ci, "key": o.key, "path": str(o.path)}
        row.update(cached_summary(o.path, start))
        t = row["tau"]
        for name, col in (("ratio", "tau_R"), ("ratio_total", "tau_R_total")):  # eq. 49 / eq. 48, eq. 51 / eq. 48
            r = row[col]
            row[name] = r / t if t else math.nan
            row[name + "_ci"] = abs(row[name]) * math.hypot(row[col + "_ci"] / r if r else 0.0,
                                                            row["tau_ci"] / t if t else 0.0)
        rows.append(row)
    return pd.DataFrame(rows)


@dataclass(frozen=True)
class Fit:
    value: float
    ci: float
    n: int
    chi2: float = math.nan

    def consistent_with(self, x: float) -> bool:
        return abs(self.value - x) <= self.ci

    def __str__(self) -> str:
        return f"{self.value:.4g} ± {self.ci:.2g} (n={self.n})"


def _block_se(ci) -> np.ndarray:
    """Standard error from a block CI of one run (Student t with BLOCKS - 1 dof)."""
    return np.maximum(np.asarray(ci, float) / t_quantile(0.5 + CONFIDENCE / 2, BLOCKS - 1), 1e-300)


def _t_half(se: float, dof: int) -> float:
    """95% half-width from a standard error with ``dof`` degrees of freedom."""
    return float(t_quantile(0.5 + CONFIDENCE / 2, dof) * se)


#: per-run steady means an ensemble averages; most have a block CI ("_ci") in the run table
ENSEMBLE_QUANTITIES = ("tau", "tau_volume", "moment_rate_rel", "sigma_yy", "tau_R", "tau_R_total",
                       "ke_density_trans", "ke_density_rot", "coordination", "ratio", "ratio_total", "dissipation_over_work",
                       *(f"{q}_w{k}" for q in ("a", "K") for k in range(INVARIANCE_WINDOWS)))
#: per-run values an ensemble reports as their mean over replicas
ENSEMBLE_MEANS = ("clustering", "contrast", "contrast_ref", "plug", "dense_central",
                  "energy_residual_rel", "evals_per_step")
POINT = ["model", "packing", "rate", "backend", "dt"]


def _t_test(mean: float, se: float, dof: int) -> float:
    """Two-sided p value of mean = 0 (Student t with ``dof``); NaN when untestable."""
    if not (math.isfinite(mean) and math.isfinite(se) and se > 0 and dof >= 1):
        return math.nan
    return float(2.0 * stats.t.sf(abs(mean) / se, dof))


def stationarity(g: pd.DataFrame) -> dict:
    """Drift test of one campaign point from its replicas' rows.

    For each of ``DRIFT_QUANTITIES`` the drift (second half of the steady
    window minus the first, per run) is averaged over the replicas; with
    R >= 2 its standard error is the replicas' spread (one replica: the
    run's block CI, clustering untested).  The point is ``stationary``
    unless some drift is resolved at the family-wise ``STATIONARITY_ALPHA``
    (Bonferroni over the quantities tested), so a stationary point is
    flagged by chance at most that often; ``drift_in`` names the drifting
    quantities with their relative drift."""
    reps = len(g)
    row, tested, drifting = {}, {}, []
    for q in DRIFT_QUANTITIES:
        d = g[q + "_drift"].to_numpy(float)
        if reps >= 2:
            mean, se, dof = float(d.mean()), float(d.std(ddof=1) / math.sqrt(reps)), reps - 1
        else:
            mean, dof = float(d[0]), BLOCKS // 2 - 1
            se = float(g[q + "_drift_ci"].iloc[0]) / t_quantile(0.5 + CONFIDENCE / 2, dof)
        p = _t_test(mean, se, dof)
        row |= {q + "_drift": mean, q + "_drift_ci": _t_half(se, dof) if math.isfinite(se) else math.nan,
                q + "_drift_p": p}
        if math.isfinite(p):
            tested[q] = p
    for q, p in tested.items():
        if p < STATIONARITY_ALPHA / len(tested):
            level = abs(float(g[q].to_numpy(float).mean()))
            drifting.append(f"{q} {row[q + '_drift'] / level:+.0%}" if level else q)
    row["stationary"] = not drifting
    row["drift_in"] = ", ".join(drifting)
    return row


def ensembles(runs: pd.DataFrame) -> pd.DataFrame:
    """One row per campaign point (model, packing, rate, backend) from its
    replicas (independent seeds) in the run table of :func:`summarize`.

    Each quantity of ``ENSEMBLE_QUANTITIES`` is the mean of the replicas'
    steady means; with R >= 2 replicas its CI is ``t(R-1) sd / sqrt(R)``
    over the replicas (``ci_source`` "replicas"); ``q_block_ci`` is the
    within-run block CI of the same mean, ``sqrt(sum ci_i^2) / R``, kept as a
    diagnostic (``tau_ci_over_block``: how much the blocks understate the
    spread).  With one replica the block CI is all there is
    (``ci_source`` "blocks"), and it is known to understate the uncertainty
    at high packing; a quantity without a block CI then has none.  ``q_se``
    is the standard error the fits use.  :func:`stationarity` adds the
    drift test.
    """
    rows = []
    for key, g in runs.groupby(POINT, sort=False):
        reps = len(g)
        row = dict(zip(POINT, key)) | {"strain": g["strain"].iloc[0], "law": g["law"].iloc[0], "replicas": reps,
                                       "seeds": " ".join(str(int(x)) for x in sorted(g["seed"])),
                                       "ci_source": "replicas" if reps >= 2 else "blocks"}
        for q in ENSEMBLE_QUANTITIES:
            v = g[q].to_numpy(float)
            block = g[q + "_ci"].to_numpy(float) if q + "_ci" in g else np.full(reps, np.nan)
            block_ci = float(np.sqrt(np.sum(block ** 2)) / reps)
            if reps >= 2:
                se = float(v.std(ddof=1) / math.sqrt(reps))
                ci = _t_half(se, reps - 1)
            else:
                se, ci = float(_block_se(block_ci)) if math.isfinite(block_ci) else math.nan, block_ci
            row |= {q: float(v.mean()), q + "_se": se, q + "_ci": ci, q + "_block_ci": block_ci}
        row["tau_ci_over_block"] = row["tau_ci"] / row["tau_block_ci"] if row["tau_block_ci"] > 0 else math.nan
        for q in ENSEMBLE_MEANS:
            row[q] = float(g[q].astype(float).mean())
        row["dissipation_source"] = "; ".join(sorted(set(g["dissipation_source"])))
        row["rate_x_tcontact"] = float(key[2]) * contact_time(key[0], float(key[1]))
        row |= stationarity(g)
        row["unconverged"] = float(g["unconverged"].sum())
        row["frozen_contacts"] = float(g["frozen_contacts"].sum())
        row["wall_s"] = float(g["wall_s"].sum())
        row["steps"] = int(g["steps"].iloc[0])
        rows.append(row)
    return pd.DataFrame(rows)


def volume_table(runs: pd.DataFrame) -> pd.DataFrame:
    """Eq. 48 against the volume-averaged stress at each answer point, per
    backend, at dt0 (the answer ladder's runs; one row per (point, backend)).

    ``tau``, ``tau_volume``: the means over seeds of the two estimators of
    steady tau; ``moment_share`` and its CI: their difference over eq. 48's
    mean, ``(G_end - G_start) / (V T tau)``, the interior moment's growth
    (t over the seeds: one seed one replica): zero in a steady state, so a
    resolved share says the cell still evolves at that strain, whatever
    eq. 48's own drift looks like; ``variance_ratio``: the seeds' variance
    of eq. 48 over that of the volume average (above 1: the volume average
    is the sharper estimator)."""
    need = {"tau_volume", "role", "dt"}
    if runs is None or not len(runs) or not need <= set(runs):
        return pd.DataFrame()
    at_dt0 = runs[(runs.role == "answer") & np.isclose(runs.dt, DT)]
    rows = []
    for (model, packing, rate, backend), g in at_dt0.groupby(["model", "packing", "rate", "backend"], sort=False):
        g = g[np.isfinite(g.tau_volume.to_numpy(float))]
        if len(g) < 2:
            continue
        tau, vol = g.tau.to_numpy(float), g.tau_volume.to_numpy(float)
        share = (tau - vol) / tau.mean()
        rows.append({"model": model, "packing": packing, "rate": rate, "backend": backend, "seeds": len(g),
                     "tau": tau.mean(), "tau_volume": vol.mean(), "moment_share": share.mean(),
                     "moment_share_ci": _t_half(float(share.std(ddof=1) / math.sqrt(len(g))), len(g) - 1),
                     "variance_ratio": float(tau.var(ddof=1) / vol.var(ddof=1)) if vol.var(ddof=1) > 0 else math.nan})
    return pd.DataFrame(rows)


def fit_a(rate, y, se) -> Fit:
    """y = a rate^2 through the origin, weighted by the standard errors ``se``
    (taken as known: the half-width is 1.96 standard errors)."""
    rate, y, se = np.asarray(rate, float), np.asarray(y, float), np.maximum(np.asarray(se, float), 1e-300)
    if len(rate) == 0:
        return Fit(math.nan, math.nan, 0)
    w = 1.0 / se**2
    x = rate**2
    a = float(np.sum(w * x * y) / np.sum(w * x * x))
    sea = float(1.0 / math.sqrt(np.sum(w * x * x)))
    chi2 = float(np.sum(w * (y - a * x) ** 2))
    return Fit(a, Z95 * sea, len(rate), chi2)


def fit_exponent(rate, y, se) -> Fit:
    """log y = n log rate + c, weighted; needs y > 0 and at least two rates."""
    rate, y, se = np.asarray(rate, float), np.asarray(y, float), np.maximum(np.asarray(se, float), 1e-300)
    ok = y > 0
    if ok.sum() < 2 or len(np.unique(rate[ok])) < 2:
        return Fit(math.nan, math.nan, int(ok.sum()))
    lx, ly = np.log(rate[ok]), np.log(y[ok])
    sl = se[ok] / y[ok]
    w = 1.0 / sl**2
    X = np.stack([lx, np.ones_like(lx)], 1)
    cov = np.linalg.inv(X.T @ (w[:, None] * X))
    beta = cov @ (X.T @ (w * ly))
    chi2 = float(np.sum(w * (ly - X @ beta) ** 2))
    return Fit(float(beta[0]), Z95 * math.sqrt(cov[0, 0]), int(ok.sum()), chi2)


def fit_slope(x, y, se) -> Fit:
    """Weighted straight line y = s x + c; returns the slope."""
    x, y, se = np.asarray(x, float), np.asarray(y, float), np.maximum(np.asarray(se, float), 1e-300)
    if len(np.unique(x)) < 2:
        return Fit(math.nan, math.nan, len(x))
    w = 1.0 / se**2
    X = np.stack([x, np.ones_like(x)], 1)
    cov = np.linalg.inv(X.T @ (w[:, None] * X))
    beta = cov @ (X.T @ (w * y))
    return Fit(float(beta[0]), Z95 * math.sqrt(cov[0, 0]), len(x))


def weighted_mean(y, se) -> Fit:
    """Inverse-variance weighted mean of ``y``."""
    y, se = np.asarray(y, float), np.maximum(np.asarray(se, float), 1e-300)
    if not len(y):
        return Fit(math.nan, math.nan, 0)
    w = 1.0 / se**2
    return Fit(float(np.sum(w * y) / np.sum(w)), Z95 / math.sqrt(float(np.sum(w))), len(y))


def over_replicas(fit, points: pd.DataFrame, runs: pd.DataFrame | None, x: str, y: str) -> Fit:
    """``fit(points[x], points[y], points[y + "_se"])`` with a CI from the replicas.

    ``points``: ensemble rows of one (model, backend, packing) over some
    rates; ``runs``: their replicas' rows.  With at least two seeds that ran
    every rate of ``points``, the same fit (same weights) is made to each
    seed's own values, and the CI is ``t(S-1) sd / sqrt(S)`` over the S
    per-seed results: the replicas of one seed share an initial packing
    across rates, and this spread carries that correlation, which a fit to
    the means with independent errors would ignore.  With fewer seeds the
    fit to the ensemble means and its own CI (from ``se``) is returned.
    """
    if not len(points):
        return Fit(math.nan, math.nan, 0)
    xv = np.log(points["rate"].to_numpy(float)) if x == "log_rate" else points[x].to_numpy(float)
    se = points[y + "_se"].to_numpy(float)
    base = fit(xv, points[y].to_numpy(float), se)
    if runs is None or not len(runs):
        return base
    rates = list(points["rate"])
    per_seed = []
    for _, g in runs[runs["rate"].isin(rates)].groupby("seed"):
        yv = g.set_index("rate")[y].reindex(rates).to_numpy(float)
        if np.isnan(yv).any():
            continue  # a seed missing a rate does not enter the spread
        per_seed.append(fit(xv, yv, se).value)
    vals = np.array([v for v in per_seed if np.isfinite(v)])
    if len(vals) < 2:
        return base
    return Fit(float(vals.mean()), _t_half(float(vals.std(ddof=1) / math.sqrt(len(vals))), len(vals) - 1),
               base.n, base.chi2)


def bagnold_range(df: pd.DataFrame) -> tuple[pd.DataFrame, float | None, float | None]:
    """The Bagnold range and limit of one (model, backend, packing) from its ensemble points.

    With the rates ascending, for m = 2, 3, ...: fit ``tau = a gammadot^2``
    to the first m points and standardise the points above,
    ``z = (tau - a gammadot^2) / sqrt(se^2 + (gammadot^2 se_a)^2)``.  The
    first m at which the next point departs (``|z| > z_c``) **and** every
    point above it departs to the same side with a combined ``|sum z| /
    sqrt(n) > z_c`` sets the limit there.  ``z_c`` is the Bonferroni
    quantile for ``LIMIT_ALPHA`` over the sequential tests of this packing,
    so pure Bagnold data show a spurious limit in at most about LIMIT_ALPHA
    of the packings, and a single outlier does not end the range.
    Clustering plays no part here (conclusion 5 looks at it above the limit).
    Fewer than three points: no test, every point is in range.

    Returns (points in range, last rate in range, first rate beyond it or None).
    """
    d = df.sort_values("rate").reset_index(drop=True)
    k = len(d)
    if k < 3:
        return d, (float(d["rate"].iloc[-1]) if k else None), None
    zc = float(stats.norm.ppf(1.0 - LIMIT_ALPHA / (2.0 * (k - 2))))
    rate, tau, se = (d[c].to_numpy(float) for c in ("rate", "tau", "tau_se"))
    for m in range(2, k):
        fit = fit_a(rate[:m], tau[:m], se[:m])
        sea = fit.ci / Z95
        x = rate[m:] ** 2
        z = (tau[m:] - fit.value * x) / np.sqrt(se[m:] ** 2 + (x * sea) ** 2)
        same_side = np.all(np.sign(z) == np.sign(z[0]))
        if abs(z[0]) > zc and same_side and abs(z.sum()) / math.sqrt(len(z)) > zc:
            return d.iloc[:m], float(rate[m - 1]), float(rate[m])
    return d, float(rate[-1]), None


def bagnold_table(summary: pd.DataFrame, runs: pd.DataFrame | None = None) -> pd.DataFrame:
    """Per (model, backend, packing) of the ensemble table ``summary``: a
    (rates <= BAGNOLD_MAX_RATE inside the range), the exponents of tau and
    tau_R over the range, tau_R / tau and its slope on ln(gammadot), and the
    limit.  ``runs`` (the replicas) gives the CIs of :func:`over_replicas`."""
    rows = []
    nothing = Fit(math.nan, math.nan, 0)
    for (model, backend, packing), d in summary.groupby(["model", "backend", "packing"]):
        mine = None if runs is None else runs[(runs.model == model) & (runs.backend == backend)
                                              & (runs.packing == packing)]
        rng, last, first_bad = bagnold_range(d)
        low = rng[rng["rate"] <= BAGNOLD_MAX_RATE] if len(rng) else rng
        a = over_replicas(fit_a, low, mine, "rate", "tau") if len(low) else nothing
        n_tau = over_replicas(fit_exponent, rng, mine, "rate", "tau") if len(rng) else nothing
        n_tr = over_replicas(fit_exponent, rng, mine, "rate", "tau_R") if len(rng) else nothing
        # tau_R / tau over every rate up to BAGNOLD_MAX_RATE (its rate independence is tested, not assumed)
        rr = d[d["rate"] <= BAGNOLD_MAX_RATE].sort_values("rate")
        ratios = {}
        for q in ("ratio", "ratio_total"):
            if len(rr):
                ratios[q] = over_replicas(lambda x, y, se: weighted_mean(y, se), rr, mine, "rate", q)
                ratios[q + "_slope"] = over_replicas(fit_slope, rr, mine, "log_rate", q)
            else:
                ratios[q], ratios[q + "_slope"] = nothing, nothing
        reps = int(d["replicas"].min()) if "replicas" in d else 1
        rows.append({"model": model, "backend": backend, "packing": packing, "replicas": reps,
                     "a": a.value, "a_ci": a.ci, "a_n": a.n,
                     "n_tau": n_tau.value, "n_tau_ci": n_tau.ci, "n_tau_n": n_tau.n,
                     "n_tauR": n_tr.value, "n_tauR_ci": n_tr.ci,
                     **{k: f.value for k, f in ratios.items()}, **{k + "_ci": f.ci for k, f in ratios.items()},
                     "ratio_rate_min": float(rr["rate"].min()) if len(rr) else math.nan,
                     "ratio_rate_max": float(rr["rate"].max()) if len(rr) else math.nan,
                     "range_max": last, "range_n": len(rng), "limit": first_bad,
                     "rates": ",".join(f"{r:g}" for r in sorted(d["rate"]))})
    return pd.DataFrame(rows)
