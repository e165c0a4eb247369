"""``make compare``: run a profile's campaign, analyse it, write the report.

Output (``reports/`` by default): ``figNN.png`` / ``figNN.csv`` / ``figNN.txt``
for Figs. 5-13, ``summary.csv`` (one row per run), ``bagnold.csv`` (fits and
limits), ``verdicts.csv``, ``differences.csv``, ``missing.csv`` (runs that
failed or could not run, with the reason), ``headline.json`` (the numbers
the regression tests compare), ``index.html`` and, written last,
``report.json``: the hash of everything the report was made from and the
checksum of each of its files.  A report whose inputs and files are
unchanged is not written again (:func:`write_report`).
"""
from __future__ import annotations

import hashlib
import html
import json
import math
from dataclasses import dataclass, field
import platform
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd

from dgem import __version__, source_hash
from dgem.io import atomic_write_json, atomic_write_text, sha256_file
from dgem.run import versions
from dgem.runfolder import RunFolder

from dgem.config import BIAS_TOLERANCES, DT, STATIONARITY_ALPHA, TARGET_RESOLUTION

from . import analysis, conclusions
from .campaign import PROFILES, RunSpec
from .limit import answer_levels, answer_table, bias_phrase, level_drift, pct, seeds_for, stated
from .conclusions import REPRODUCED, differences, verdict_table
from .executor import Outcome, check_workers, execute
from .figures import CAPTIONS, FIGURES, answer_fit
from .trials import judge


class CompareError(ValueError):
    """Bad arguments to the comparison (unknown profile or backend)."""


def resolve_backends(names: list[str] | None, default: tuple[str, ...], registry) -> tuple[str, ...]:
    if not names:
        return default
    bad = [n for n in names if n not in registry]
    if bad:
        raise CompareError(f"backends = {bad[0]!r}: unknown backend (allowed: {', '.join(registry)})")
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise CompareError(f"backends: {', '.join(twice)} named more than once")
    return tuple(names)


def specs_for(profile: str, registry, backends: list[str] | None = None, replicas: int | None = None,
              until_ci: float = 0.0, answer_replicas: int | None = None) -> list[RunSpec]:
    """The profile's runs with the named backends (default: the profile's),
    looked up in ``registry``, and ``replicas`` seeds per point (default: the
    profile's), followed by its answer ladder (run whole) with
    ``answer_replicas`` seeds (default: the profile's); ``until_ci``: the
    adaptive length of the native runs (:meth:`Profile.specs`)."""
    if profile not in PROFILES:
        raise CompareError(f"profile = {profile!r}: unknown profile (allowed: {', '.join(PROFILES)})")
    p = PROFILES[profile]
    try:
        names = resolve_backends(backends, p.backends(registry), registry)
        return [*p.specs(registry, names, replicas=replicas, until_ci=until_ci),
                *(p.answer_specs(registry, names, replicas=answer_replicas) if p.answer_points else [])]
    except ValueError as e:
        raise CompareError(str(e)) from None


def reference_of(registry) -> str:
    """The registry's reference backend (the one every other is compared with)."""
    refs = [b.name for b in registry.values() if b.reference]
    if len(refs) != 1:
        raise CompareError(f"backend registry: {len(refs)} reference backends ({', '.join(refs) or 'none'}); "
                           "exactly one must have reference=True")
    return refs[0]


@dataclass
class Analysis:
    """Every table of a report: ``runs`` one row per run (campaign and
    answer ladder; a run both use has a row for each), ``summary`` one row per campaign point (replica
    ensembles), ``bagnold`` fits and limits, ``verdicts``, ``differences``
    from the reference backend, ``answer`` (each backend's error at the
    paper's dt, from the joint fit of its law's answer ladder) and
    ``volume`` (eq. 48 against the volume-averaged stress at the answer
    points, analysis.volume_table) and ``drift`` (tau's drift over the
    window at each level of the answer ladder, limit.level_drift)."""

    runs: pd.DataFrame
    summary: pd.DataFrame
    bagnold: pd.DataFrame
    verdicts: pd.DataFrame
    differences: pd.DataFrame
    answer: pd.DataFrame
    volume: pd.DataFrame
    drift: pd.DataFrame = field(default_factory=pd.DataFrame)
    answer_levels: pd.DataFrame = field(default_factory=pd.DataFrame)
    above: pd.DataFrame = field(default_factory=pd.DataFrame)


def analyse(outcomes: list[Outcome], registry, *, require_stationary: bool = True) -> Analysis:
    """Every table of the report from the campaign's outcomes.  Points that
    are not stationary are left out of the fits and verdicts when
    ``require_stationary`` (they stay in ``summary``, flagged)."""
    above = above_estimate(outcomes)
    runs = analysis.summarize(outcomes)
    empty = pd.DataFrame()
    if not len(runs):
        return Analysis(runs, empty, empty, empty, empty, empty, empty, above=above)
    fitted = _fitted_levels(runs, above)
    campaign = runs[runs.role == "campaign"]
    summary = analysis.ensembles(campaign) if len(campaign) else empty
    if not len(summary):
        return Analysis(runs, summary, empty, empty, empty, answer_table(fitted), analysis.volume_table(runs),
                        level_drift(fitted), answer_levels(fitted), above)
    counted = summary[summary.stationary] if require_stationary else summary
    bagnold = analysis.bagnold_table(counted, campaign)
    backends = [b for b in registry if b in set(summary.backend)]
    ref = reference_of(registry)
    return Analysis(runs, summary, bagnold, verdict_table(counted, bagnold, backends, ref), differences(bagnold, ref),
                    answer_table(fitted), analysis.volume_table(runs), level_drift(fitted), answer_levels(fitted), above)


#: what identifies a level of the answer ladder: its cell, backend and dt
_LEVEL = ["model", "packing", "rate", "backend", "dt"]


def above_estimate(outcomes: list[Outcome]) -> pd.DataFrame:
    """The answer ladder's levels above each backend's stability estimate
    (runs with the estimate waived, ``RunSpec.allow_unstable_dt``): per
    cell, backend and level, the seeds run and the seeds stable by the
    stability criterion of ``trials.judge`` (the run guards, then finite
    samples, kinetic energy bounded by the energy put in, converged steps,
    judged from each run folder), the estimate and the level (dt0), the
    first reason a run is not stable, and ``fitted``: every seed stable (a
    level where any seed is not lies beyond the backend's stable range on
    the cell, and none of its runs is fitted)."""
    runs = {}
    for o in outcomes:
        spec = o.spec
        if spec.role != "answer" or not spec.allow_unstable_dt or o.status == "unavailable":
            continue
        scene = spec.backend.with_law(spec.scene())
        if o.ok:
            try:
                folder = RunFolder(o.path)
                stable, why = judge(SimpleNamespace(series=folder.series(), meta=folder.meta()), scene)
            except (OSError, ValueError, KeyError) as e:
                stable, why = False, f"its run folder is unreadable: {type(e).__name__}: {e}"
        else:
            stable, why = False, (o.reason.splitlines() or [o.status])[0]
        key = (spec.model, spec.packing, spec.rate, spec.backend.name, spec.dt)
        level = runs.setdefault(key, {"seeds": 0, "stable": 0, "reason": "",
                                      "estimate": spec.backend.dt_limit(scene) / DT})
        level["seeds"] += 1
        level["stable"] += int(stable)
        if not stable and not level["reason"]:
            level["reason"] = f"seed {spec.seed}: {why}"
    rows = [{**dict(zip(_LEVEL, key)), "level": round(key[-1] / DT, 12), **v, "fitted": v["stable"] == v["seeds"]}
            for key, v in runs.items()]
    return pd.DataFrame(rows, columns=[*_LEVEL, "level", "seeds", "stable", "reason", "estimate", "fitted"])


def _fitted_levels(runs: pd.DataFrame, above: pd.DataFrame) -> pd.DataFrame:
    """``runs`` without the answer levels above an estimate that some seed did not run stable."""
    out = above[~above.fitted]
    if not len(out) or "role" not in runs:
        return runs
    dropped = runs.role.eq("answer") & pd.MultiIndex.from_frame(runs[_LEVEL]).isin(
        pd.MultiIndex.from_frame(out[_LEVEL]))
    return runs[~dropped]


def _above_text(above: pd.DataFrame) -> str:
    """What the levels above the stability estimates say (plain text)."""
    if above is None or not len(above):
        return ""
    kept = above[above.fitted]
    return (f"The answer ladder's levels above a backend's stability estimate run with the estimate waived, and "
            f"each is fitted only where every seed's run is stable by the stability criterion: {len(kept)} of "
            f"{len(above)} such levels are"
            + ("" if len(kept) < len(above) else " all") + " fitted"
            + (f"; {len(above) - len(kept)} lie beyond the backend's stable range in their cell and are not fitted"
               if len(kept) < len(above) else "") + ".")


def headline(bagnold: pd.DataFrame) -> list[dict]:
    """The numbers the regression tests pin: a, tau_R/tau and the tau exponent
    per (model, backend, packing), each with its 95% CI."""
    out = []
    for r in bagnold.itertuples():
        for q, ci in (("a", "a_ci"), ("ratio", "ratio_ci"), ("n_tau", "n_tau_ci")):
            v, c = getattr(r, q), getattr(r, ci)
            if np.isfinite(v) and np.isfinite(c):
                out.append({"model": r.model, "backend": r.backend, "packing": r.packing, "quantity": q,
                            "value": float(v), "ci": float(c)})
    return out


#: written last into a report folder: its inputs' hash and its files' checksums
REPORT_STAMP = "report.json"


def write_report(outcomes: list[Outcome], out: Path, *, profile: str, elapsed_s: float, registry,
                 require_stationary: bool = True) -> Path:
    """Analyse the outcomes and write every table, figure and index.html
    into ``out``; ``require_stationary``: leave drifting points out of the
    fits and verdicts (the profile says).

    A report is a function of :func:`report_inputs` alone; when ``out``
    already holds the report of the same inputs with every file as it was
    written (``report.json``), nothing is analysed or drawn again (its page
    keeps the date and campaign time of the run that wrote it)."""
    out = Path(out)
    inputs = report_inputs(outcomes, profile=profile, registry=registry, require_stationary=require_stationary)
    if _report_intact(out, inputs):
        return out / "index.html"
    out.mkdir(parents=True, exist_ok=True)
    (out / REPORT_STAMP).unlink(missing_ok=True)  # the folder is not a finished report while it is rewritten
    an = analyse(outcomes, registry, require_stationary=require_stationary)
    summary, bagnold, verdicts, diffs = an.summary, an.bagnold, an.verdicts, an.differences
    missing = pd.DataFrame([{"run": o.spec.label(), "status": o.status, "reason": o.reason.splitlines()[0]
                             if o.reason else ""} for o in outcomes if not o.ok and not o.spec.allow_unstable_dt],
                           columns=["run", "status", "reason"])  # above an estimate, a failure is a result
    written = []
    for name, df in (("summary", summary), ("runs", an.runs), ("bagnold", bagnold), ("verdicts", verdicts),
                     ("differences", diffs), ("missing", missing), ("answer", an.answer), ("volume", an.volume),
                     ("drift", an.drift), ("above_estimate", an.above)):
        written.append(atomic_write_text(out / f"{name}.csv", df.to_csv(index=False, float_format="%.6g")))
    texts = {}
    for ext in ("png", "csv"):
        (out / f"answer_fit.{ext}").unlink(missing_ok=True)
    if len(an.answer_levels):
        try:
            ran = {o.spec.backend.name: o.spec.backend for o in outcomes}  # reference-<law> anchors included
            styles = {**{b: ran[b] for b in registry if b in ran}, **ran}
            texts["answer_fit"] = answer_fit(an.answer_levels, an.answer, answer_estimator(an.answer)[0], out,
                                             styles)
        except Exception as e:  # as for the paper's figures: a figure must not lose the report
            texts["answer_fit"] = f"(figure not drawn: {type(e).__name__}: {e})"
        written += [out / f"answer_fit.{ext}" for ext in ("png", "csv") if (out / f"answer_fit.{ext}").exists()]
    campaign = [o for o in outcomes if o.spec.role == "campaign"]
    if len(summary):
        for name, fn in FIGURES.items():
            for ext in ("png", "csv"):  # a figure not drawn this time must not show an older report's
                (out / f"{name}.{ext}").unlink(missing_ok=True)
            try:
                texts[name] = fn(summary, bagnold, campaign, out, registry)
            except Exception as e:  # a figure without data must not lose the report
                texts[name] = f"(figure not drawn: {type(e).__name__}: {e})"
            written.append(atomic_write_text(out / f"{name}.txt", texts[name] + "\n"))
            written += [out / f"{name}.{ext}" for ext in ("png", "csv") if (out / f"{name}.{ext}").exists()]
    written.append(atomic_write_json(out / "headline.json",
                                     {"profile": profile, "values": headline(bagnold) if len(bagnold) else []}))
    page = _html(outcomes, an, missing, texts, profile, elapsed_s, registry, require_stationary)
    written.append(atomic_write_text(out / "index.html", page))
    atomic_write_json(out / REPORT_STAMP, {"inputs": inputs, "files": {p.name: [p.stat().st_size, sha256_file(p)]
                                                                     for p in written}})
    return out / "index.html"


def report_inputs(outcomes: list[Outcome], *, profile: str, registry, require_stationary: bool) -> str:
    """Hash of everything a report is computed from: the profile and its
    stationarity rule, the registry's backends, the code (``dgem``,
    ``baselines``, ``comparisons``, ``harness``) and library versions, and
    per outcome its spec, key and status (failed and unavailable runs with
    their reason), a finished run with its folder's fingerprint
    (``RunFolder.fingerprint``: a rerun or a rewritten file changes it).
    Whether a finished run was cached or computed this time does not enter."""
    import matplotlib
    import scipy

    runs = []
    for o in outcomes:
        entry = [o.spec.label(), o.spec.role, o.key, str(o.path), o.ok]
        entry.append(RunFolder(o.path).fingerprint() if o.ok else [o.status, o.reason])
        runs.append(entry)
    doc = {"profile": profile, "require_stationary": require_stationary,
           "registry": [repr(b) for b in registry.values()],
           "code": source_hash(("dgem", "baselines", "comparisons", "harness")),
           "versions": {**versions(), "matplotlib": matplotlib.__version__, "scipy": scipy.__version__},
           "runs": runs}
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()


def _report_intact(out: Path, inputs: str) -> bool:
    """``out`` holds the report of ``inputs``, every file as written."""
    try:
        stamp = json.loads((out / REPORT_STAMP).read_text())
        if stamp["inputs"] != inputs:
            return False
        for name, (size, digest) in stamp["files"].items():
            path = out / name
            if path.stat().st_size != size or sha256_file(path) != digest:
                return False
        return True
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return False


def compare(profile: str = "quick", *, registry, backends: list[str] | None = None, replicas: int | None = None,
            runs: Path = Path("runs"), reports: Path = Path("reports"), scheduler: str | None = None,
            workers: int | None = None, progress: bool = True, until_ci: float = 0.0,
            answer_replicas: int | None = None) -> tuple[Path, list[Outcome]]:
    """Run (or reuse) a profile's campaign and write the report.  ``registry``:
    the backends (``harness.registry.BACKENDS``); ``backends``: names to run
    (default: the profile's); ``replicas``: seeds per point (default: the
    profile's; more replicas reuse the cached ones); ``until_ci``: stop each
    native run at that relative CI of tau (0: the profile's whole strain)."""
    specs = specs_for(profile, registry, backends, replicas, until_ci, answer_replicas)
    reference_of(registry)
    try:
        check_workers(workers)
    except ValueError as e:
        raise CompareError(str(e)) from None
    t0 = time.perf_counter()
    outcomes = execute(specs, Path(runs) / "cache", scheduler=scheduler, workers=workers, progress=progress)
    index = write_report(outcomes, reports, profile=profile, elapsed_s=time.perf_counter() - t0, registry=registry,
                         require_stationary=PROFILES[profile].require_stationary)
    return index, outcomes


def _column(df: pd.DataFrame, name: str) -> pd.Series:
    return df[name] if name in df else pd.Series(np.nan, index=df.index)


def _cells(table: pd.DataFrame) -> list[str]:
    """Each row's answer cell as the report names it ("A 0.55, 10/s")."""
    return [f"{m[-1]} {p:g}, {r:g}/s" for m, p, r in zip(table.model, table.packing, table.rate)]


def _answer_view(ans: pd.DataFrame) -> pd.DataFrame:
    """The answer table as shown: per cell, backend and quantity, the bias at
    dt0 against the shared dt -> 0 limit with its checks."""
    if ans is None or not len(ans):
        return ans
    fitted = ans[ans.status == "fitted"]
    tol = f"dt_{round(100 * BIAS_TOLERANCES[0]):g}pct"
    return pd.DataFrame({
        "cell": _cells(fitted),
        "quantity": fitted.quantity, "backend": fitted.method, "law": fitted.law,
        "levels (dt0)": fitted.levels, "seeds": fitted.seeds, "order": fitted.order,
        "dt -> 0 limit": [f"{x:.4g} ± {c:.2g}" for x, c in zip(fitted.limit, fitted.limit_ci)],
        "error at dt0": [pct(x, c) for x, c in zip(fitted.bias_rel, fitted.bias_ci)],
        "resolved": ["yes" if x else "no" for x in fitted.resolved],
        "limit shared": ["yes" if x else f"no ({pct(d, c)})"
                         for x, d, c in zip(fitted.shared, fitted.own_limit_rel, fitted.own_limit_ci)],
        "direct dt0 vs fine": [pct(x, c) for x, c in zip(_column(fitted, "direct_rel"), _column(fitted, "direct_ci"))],
        "lack-of-fit p": [f"{p:.2g}" for p in fitted.lack_of_fit_p],
        "window steady": ["yes" if bool(ok) else f"no (moment {pct(m, c)}, drift {pct(d, dc)})" for ok, m, c, d, dc in
                          zip(_column(fitted, "window_steady").fillna(True), _column(fitted, "window_share"),
                              _column(fitted, "window_share_ci"), _column(fitted, "window_drift"),
                              _column(fitted, "window_drift_ci"))],
        "error in each half of the window (change)": [
            "n/a" if not math.isfinite(c) else f"{100 * f:+.2f}% / {100 * g:+.2f}% ({pct(c, ci)}"
            + ("" if ok else ", resolved: not steady") + ")"
            for f, g, c, ci, ok in zip(_column(fitted, "first_rel"), _column(fitted, "second_rel"),
                                       _column(fitted, "change_rel"), _column(fitted, "change_ci"),
                                       _column(fitted, "steady").fillna(True))],
        f"dt within {100 * BIAS_TOLERANCES[0]:g}% (dt0)": [("≥" if beyond else "") + f"{b / DT:.2g}" for b, beyond in
                                                          zip(fitted[tol + "_bound"], fitted[tol + "_beyond"])]})


#: the two estimators of steady tau the answer may state (analysis.volume_stress)
ESTIMATORS = {"tau": "eq. 48 (the rows' forces)",
              "tau_volume": "the volume average (kinetic plus contact stress of the interior, by the virial theorem)"}


def answer_estimator(ans: pd.DataFrame) -> tuple[str, str]:
    """The estimator of steady tau the answer states, and a sentence on why:
    of eq. 48 and the volume average, the one whose fitted errors at dt0
    have the narrower median CI (eq. 48 where only it was fitted)."""
    fitted = ans[ans.status == "fitted"] if ans is not None and len(ans) else pd.DataFrame(columns=["quantity"])
    widths = {q: float(fitted[fitted.quantity == q].bias_ci.median()) for q in ESTIMATORS
              if (fitted.quantity == q).any()}
    if len(widths) < 2 or not all(math.isfinite(w) for w in widths.values()):
        return "tau", ""
    chosen = min(widths, key=widths.get)
    other = next(q for q in ESTIMATORS if q != chosen)
    return chosen, (f"Steady tau by {ESTIMATORS[chosen]}: its errors' median CI is ±{100 * widths[chosen]:.2g}%, "
                    f"against ±{100 * widths[other]:.2g}% by {ESTIMATORS[other]} (both are in the table; see "
                    "'Eq. 48 and the volume average').")


def _unsteady(row) -> str:
    """What an answer cell's sentence adds when its window is not steady (limit.window_steadiness)."""
    if getattr(row, "window_steady", True):
        return ""
    share, drift = getattr(row, "window_share", math.nan), getattr(row, "window_drift", math.nan)
    parts = [f"{what} {pct(v, getattr(row, name + '_ci'))}" for what, name, v in
             (("the moment takes", "window_share", share), ("tau drifts", "window_drift", drift))
             if math.isfinite(v) and abs(v) > getattr(row, name + "_ci")]
    return " [its window is not steady: " + ", ".join(parts) + " of tau; a longer run is the cure]"


def _answer_text(ans: pd.DataFrame, runs: pd.DataFrame | None = None) -> str:
    """The answer on the first screen: one sentence per backend over the
    answer cells (HTML), by the estimator of :func:`answer_estimator`, then
    how it was obtained and what the target resolution would cost
    (:func:`_target_cost`, from the ladder's ``runs``)."""
    if ans is None or not len(ans):
        return "<p>No answer ladder in this campaign (the profile names no answer points).</p>"
    quantity, why = answer_estimator(ans)
    name = "tau" if quantity == "tau" else "volume-averaged tau"
    tau = ans[(ans.quantity == quantity) & (ans.status == "fitted")]
    tol = f"dt_{round(100 * BIAS_TOLERANCES[0]):g}pct"
    items = []
    for backend, g in tau.groupby("method", sort=False):
        cells = [f"{r.model[-1]} {r.packing:g}: {bias_phrase(r)}{_unsteady(r)}" for r in g.itertuples()]
        ok = g[[stated(r) for r in g.itertuples()]]
        bound = (f"; every error not resolved is within {100 * float((ok.bias_rel.abs() + ok.bias_ci).max()):.2g}%"
                 if len(ok) and not ok.resolved.all() else "")
        ledger = g.energy_residual_rel.dropna()
        ledger_text = (f"; the energy ledger misses {100 * float(ledger.abs().mean()):.2g}% of the boundary work at "
                       "dt0" if len(ledger) else "")
        reach = g[tol + "_bound"].min()
        walls = g[tol + "_wall_s"]
        reach_text = ""
        if len(g) and math.isfinite(reach):
            cost = f"{walls.min():.3g}" + ("" if walls.min() == walls.max() else f"-{walls.max():.3g}")
            reach_text = (f"; within {100 * BIAS_TOLERANCES[0]:g}% in every cell up to dt = {reach:.2g} s "
                          f"({reach / DT:.2g} dt0, from the upper 95% bounds; one run of the profile's strain "
                          f"there: {cost} s)")
        items.append(f"<li><b>{html.escape(backend)}</b>: {name} at the paper's dt ({DT:g} s) against the dt -> 0 limit "
                     f"of its contact law: {html.escape('; '.join(cells))}{html.escape(bound)}"
                     f"{html.escape(ledger_text)}{html.escape(reach_text)}.</li>")
    n = int(tau.seeds.median()) if len(tau) else 0
    seeds = f"{n}" if not len(tau) or tau.seeds.min() == tau.seeds.max() else \
        f"{int(tau.seeds.min())} to {int(tau.seeds.max())} (median {n})"
    width = tau.bias_ci.median() if len(tau) else math.nan
    rel_sd = width * math.sqrt(n) / 1.96 if n else math.nan
    lead = ("Error = the backend's steady tau at the paper's dt over the dt -> 0 limit of its contact law, minus 1 "
            "(95% CI over seeds). Every backend of one law runs the answer ladder (dt0 x "
            f"{', '.join(f'{k:g}' for k in sorted(set(float(x) for lv in ans.levels for x in str(lv).split())))}; a "
            "level above its stability estimate fitted only where every seed ran it stable; the same seeds for "
            "every level and backend of a law); they are fitted jointly, the limit shared, "
            "and each error is read off the fit at dt0 (comparisons/limit.py). 'Resolved' is family-wise over the "
            f"table. Median resolution ±{100 * width:.2g}% with {seeds} seeds; ±{TARGET_RESOLUTION:g}% would take about "
            f"{seeds_for(rel_sd, TARGET_RESOLUTION / 100) if math.isfinite(rel_sd) else 'n/a'} seeds at the median "
            f"row{_target_cost(tau, runs)}. "
            f"One seed's runs correlate across levels and backends by a median r = "
            f"{tau.seed_correlation.median():.2f} (pairing the seeds removes about that fraction of a "
            "difference's variance). " + _steadiness_text(tau) + why)
    return f"<ul class='answer'>{''.join(items)}</ul><p>{html.escape(lead)}</p>"


def _target_cost(tau: pd.DataFrame, runs: pd.DataFrame | None) -> str:
    """What ±TARGET_RESOLUTION for every stated row of ``tau`` would take:
    per cell and law, the seeds its widest row needs (the CI shrinking as
    1/sqrt(seeds)), and the core time of that many seeds at this campaign's
    run time per seed of the cell and law's ladder."""
    if runs is None or not len(tau) or not {"role", "law", "wall_s"} <= set(runs):
        return ""
    ladder = runs[runs.role == "answer"]
    need, core = {}, 0.0
    for (m, p, r, law), g in tau.groupby(["model", "packing", "rate", "law"]):
        ok = g[[stated(row) for row in g.itertuples()]]
        if not len(ok):
            continue
        seeds = int(math.ceil(float((ok.seeds * (ok.bias_ci / (TARGET_RESOLUTION / 100)) ** 2).max())))
        part = ladder[(ladder.model == m) & np.isclose(ladder.packing, p) & np.isclose(ladder.rate, r)
                      & (ladder.law == law)]
        if not len(part) or not part.seed.nunique():
            continue
        need[f"{m[-1]} {p:g} {law}"] = seeds
        core += seeds * float(part.wall_s.sum()) / part.seed.nunique()
    if not need:
        return ""
    widest = max(need, key=need.get)
    return (f"; for every stated error, about {need[widest]} seeds in the widest cell and law ({widest}) and "
            f"{core / 3600:.2g} core-hours in all at this campaign's run times, each cell and law with the seeds its "
            "widest row needs (a Dask cluster: --scheduler)")


def _steadiness_text(tau: pd.DataFrame) -> str:
    """How steady the stated errors are over the window: the change of each
    between the window's halves (limit.joint_fit), its median resolution and
    the rows where it is resolved (those state no error)."""
    if "change_ci" not in tau or not np.isfinite(tau.change_ci.astype(float)).any():
        return ""
    moved = tau[~tau.steady.astype(bool)]
    which = ("none is resolved (family-wise)" if not len(moved) else
             f"{len(moved)} resolved ({', '.join(f'{m} at {c}' for m, c in zip(moved.method, _cells(moved)))}), "
             "which state no error")
    return (f"Each error fitted on each half of the steady window alone: their difference, the change of the "
            f"error across the window, is resolved to a median ±{100 * float(tau.change_ci.median()):.2g}%; "
            f"{which}. ")


def _above_view(above: pd.DataFrame) -> pd.DataFrame:
    """The levels above an estimate as shown: cell, backend, level and estimate (dt0), seeds stable, fitted."""
    if above is None or not len(above):
        return pd.DataFrame()
    return pd.DataFrame({"cell": _cells(above), "backend": above.backend, "level (dt0)": above.level,
                         "stability estimate (dt0)": [f"{e:.3g}" for e in above.estimate],
                         "seeds stable": [f"{k} of {n}" for k, n in zip(above.stable, above.seeds)],
                         "fitted": ["yes" if ok else f"no ({why})" for ok, why in zip(above.fitted, above.reason)]})


def _answer_figure(texts: dict) -> str:
    """The answer ladder's figure (figures.answer_fit) under the answer table, where it was drawn."""
    if "answer_fit" not in texts:
        return ""
    img = "<img src='answer_fit.png' alt='answer_fit'>" if not texts["answer_fit"].startswith("(figure not") else ""
    return (f"<h3 id='answer_fit'>The answer ladder: each backend against its law's dt -> 0 limit</h3>{img}"
            f"<p>{html.escape(texts['answer_fit'])}</p><p><a href='answer_fit.csv'>answer_fit.csv</a></p>")


def _volume_text(volume: pd.DataFrame) -> str:
    """What the comparison of eq. 48 with the volume average says (plain text)."""
    if volume is None or not len(volume):
        return "No answer ladder runs with both estimators."
    resolved = volume[volume.moment_share.abs() > volume.moment_share_ci]
    worst = volume.loc[volume.moment_share.abs().idxmax()]
    return (f"Steady tau two ways, at dt0 over the answer ladder's seeds: eq. 48 from the rows' forces, and the "
            "volume average over the interior (kinetic plus contact stress). By the virial theorem eq. 48 exceeds "
            "the volume average by (G_end - G_start) / (V T), the growth of the interior's moment G = sum m y v1 "
            "over the steady window: zero in a steady state. "
            f"That share is resolved in {len(resolved)} of {len(volume)} (point, backend) pairs, the largest "
            f"{100 * worst.moment_share:+.2g} ± {100 * worst.moment_share_ci:.2g}% of tau ({worst.model} "
            f"{worst.packing:g}, {worst.backend}): where it is resolved the cell still evolves over the window, "
            "whatever eq. 48's own drift test says, and a longer run is the cure. Variance ratio (eq. 48 over the "
            f"volume average, over seeds): median {volume.variance_ratio.median():.2g}, range "
            f"{volume.variance_ratio.min():.2g}-{volume.variance_ratio.max():.2g} (above 1: the volume average is "
            "the sharper estimator).")


def _volume_view(volume: pd.DataFrame) -> pd.DataFrame:
    if volume is None or not len(volume):
        return volume
    return pd.DataFrame({
        "cell": _cells(volume),
        "backend": volume.backend, "seeds": volume.seeds,
        "tau, eq. 48": [f"{x:.4g}" for x in volume.tau], "tau, volume average": [f"{x:.4g}" for x in volume.tau_volume],
        "moment share": [pct(x, c) for x, c in zip(volume.moment_share, volume.moment_share_ci)],
        "variance ratio": [f"{x:.2g}" for x in volume.variance_ratio]})


def _drift_text(drift: pd.DataFrame) -> str:
    """What the answer ladder's drift, level by level, says (plain text)."""
    if drift is None or not len(drift):
        return "No answer ladder runs."
    resolved = drift[drift.resolved]
    largest = ""
    if len(resolved):
        r = resolved.loc[resolved.drift.abs().idxmax()]
        largest = f", the largest {pct(r.drift, r.drift_ci)} ({r.model} {r.packing:g}, {r.backend}, dt0 x {r.level:g})"
    return (f"Tau's drift between the halves of the steady window, over the seeds, at each level of the answer "
            f"ladder: resolved at {len(resolved)} of {len(drift)} (cell, backend, level), where chance alone "
            f"resolves about {len(drift) / 20:.2g} (each at 95%){largest}. A level's CI is "
            f"±{100 * drift.drift_ci.min():.2g}% to ±{100 * drift.drift_ci.max():.2g}% (median "
            f"±{100 * drift.drift_ci.median():.2g}%), so a level's own test cannot see a drift of the size of the "
            "error sought; pooling a cell's levels and backends narrows it (the window test of the cell's answer "
            "sentence). Every level is fitted: the fit compares backends and levels at one protocol.")


def _drift_view(drift: pd.DataFrame) -> pd.DataFrame:
    """The drift by level as shown: a row per cell and backend, a column per level (dt0 x k)."""
    if drift is None or not len(drift):
        return drift
    view = drift.assign(cell=_cells(drift), text=[pct(x, c) for x, c in zip(drift.drift, drift.drift_ci)])
    keys = ["cell", "backend"]
    table = view.pivot_table(index=keys, columns="level", values="text", aggfunc="first", sort=False)
    table = table[sorted(table.columns)]
    table.columns = [f"dt0 x {k:g}" for k in table.columns]
    seeds = view.groupby(keys, sort=False).seeds.min().rename("seeds")
    return table.join(seeds).reset_index()[[*keys, "seeds", *table.columns]].fillna("")


def _ledger_view(drift: pd.DataFrame) -> pd.DataFrame:
    """The energy ledger's residual by level as shown (native backends: the
    engines keep no ledger): a row per cell and backend, a column per level,
    each the mean over the seeds in % of the boundary work with its CI."""
    if drift is None or "energy_residual" not in drift:
        return pd.DataFrame()
    kept = drift[np.isfinite(drift.energy_residual)]
    if not len(kept):
        return pd.DataFrame()
    view = kept.assign(cell=_cells(kept), text=[f"{100 * x:.3g} ± {100 * c:.2g}%" for x, c in
                                                zip(kept.energy_residual, kept.energy_residual_ci)])
    table = view.pivot_table(index=["cell", "backend"], columns="level", values="text", aggfunc="first", sort=False)
    table = table[sorted(table.columns)]
    table.columns = [f"dt0 x {k:g}" for k in table.columns]
    return table.reset_index().fillna("")


def _uncertainty(summary: pd.DataFrame) -> str:
    """One paragraph: where the CIs come from and how far the block CIs are off."""
    if summary is None or not len(summary):
        return "No runs."
    reps = sorted(set(int(r) for r in summary["replicas"]))
    src = ", ".join(sorted(set(summary["ci_source"])))
    ratio = summary["tau_ci_over_block"].replace([np.inf, -np.inf], np.nan).dropna()
    text = (f"Every point is an ensemble of {'/'.join(map(str, reps))} independent replicas (seeds: different "
            f"initial packings); confidence intervals (95%) come from: {src}. ")
    if "replicas" in set(summary["ci_source"]) and len(ratio):
        by_model = "; ".join(f"{m}: median {g.median():.2f} (range {g.min():.2f}-{g.max():.2f})"
                             for m, g in ratio.groupby(summary.loc[ratio.index, "model"]))
        text += ("Replica CI of the steady tau over the within-run block CI (a ratio above 1: one run's blocks "
                 f"understate the spread; the t quantile of few replicas adds to it): {by_model}. "
                 "The block CI stays in summary.csv as a diagnostic.")
    else:
        text += "With one replica the within-run block CI is all there is; it understates the spread at high packing."
    return html.escape(text)


def _solver_health(runs: pd.DataFrame) -> str:
    """One sentence per backend with an iterative solver: steps that reached
    its max_iter (committed unconverged) and contacts frozen open within a
    step (docs/dgem-step.md), over every run of the report."""
    if runs is None or not len(runs) or "unconverged" not in runs:
        return "No runs."
    parts = []
    for b, g in runs.drop_duplicates("key").groupby("backend", sort=False):  # a run of both roles once
        if g["evals_per_step"].max() <= 1.0:
            continue  # an explicit method: one evaluation per step, nothing to cap
        parts.append(f"{b}: {int(g['unconverged'].sum())} unconverged steps and "
                     f"{int(g['frozen_contacts'].sum())} frozen contacts in {int(g['steps'].sum())} steps "
                     f"({g['evals_per_step'].mean():.2f} force evaluations per step)")
    return ("Iterative solvers: " + "; ".join(parts) + ".") if parts else "No iterative solver in this report."


def run_length(runs: pd.DataFrame) -> str:
    """One sentence on the adaptive run length (``--until-ci``): per target,
    the campaign runs that used it, how many stopped early, and the strain
    they simulated against their caps ("" when no run used it)."""
    if runs is None or not len(runs) or "until_ci" not in runs:
        return ""
    adaptive = runs[(runs.until_ci > 0) & (runs.role == "campaign")]
    parts = []
    for target, g in adaptive.groupby("until_ci"):
        cap = float(g.strain.sum())
        done = float((g.strain * g.steps / g.steps_cap).sum())
        parts.append(f"until-ci {target:g}: {int((g.steps < g.steps_cap).sum())} of {len(g)} native runs stopped "
                     f"early; they simulated a strain of {done:.4g} of {cap:.4g} ({1 - done / cap:.1%} saved)")
    return ("Adaptive length: " + "; ".join(parts) + ".") if parts else ""


def _stationarity(summary: pd.DataFrame, required: bool) -> tuple[str, pd.DataFrame]:
    """A sentence and the table of the points whose steady window drifts."""
    if summary is None or not len(summary) or "stationary" not in summary:
        return "No points.", pd.DataFrame()
    bad = summary[~summary.stationary.astype(bool)]
    text = (f"{len(summary) - len(bad)} of {len(summary)} points are stationary: no drift of tau, tau_R (eqs. 49, 51), "
            "the kinetic energy density or the clustering index between the halves of the steady window is "
            f"resolved over the replicas (family-wise {STATIONARITY_ALPHA:.0%}, so about that share of stationary "
            "points is flagged by chance). ")
    text += ("Points that drift are left out of the fits and verdicts; they stay in summary.csv and the figures."
             if required else "This profile counts every point, as the paper might have; the list says which drift.")
    view = bad[["model", "packing", "rate", "backend", "strain", "replicas", "drift_in"]].rename(
        columns={"drift_in": "drift (second half of the steady window vs first, relative)"})
    return text, view


# --------------------------------------------------------------------------
def _table(df: pd.DataFrame, cols: list[str] | None = None, fmt=None) -> str:
    if df is None or not len(df):
        return "<p><em>none</em></p>"
    cols = cols or list(df.columns)
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in cols)
    body = []
    for _, r in df.iterrows():
        cells = []
        for c in cols:
            v = r[c]
            s = fmt(c, v) if fmt else (f"{v:.4g}" if isinstance(v, float) else str(v))
            cells.append(f"<td>{s}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table><tr>{head}</tr>{''.join(body)}</table>"


def _html(outcomes, an: Analysis, missing, texts, profile, elapsed_s, registry, require_stationary) -> str:
    summary, verdicts, diffs = an.summary, an.verdicts, an.differences
    counts = pd.Series([o.status for o in outcomes]).value_counts().to_dict()
    again = [o for o in outcomes if o.ok and o.reason.startswith("redone")]
    redone = ("<p>Cache entries found damaged or incomplete and run again: "
              + "; ".join(html.escape(f"{o.spec.label()} ({o.reason})") for o in again) + "</p>") if again else ""
    backends = [b for b in registry if any(o.spec.backend.name == b for o in outcomes)]
    vt = ""
    if len(verdicts):
        cls = {REPRODUCED: "ok", "not reproduced": "bad", "inconclusive": "warn", "not tested": "na"}
        rows = []
        for _, r in verdicts.iterrows():
            cells = "".join(
                f'<td class="{cls.get(r[b], "na")}" title="{html.escape(r[b + "_evidence"])}">{r[b]}'
                f'<div class="ev">{html.escape(r[b + "_evidence"])}</div></td>' for b in backends if b in r)
            rows.append(f"<tr><td>{html.escape(r['conclusion'])}</td>{cells}</tr>")
        vt = ("<table class='verdicts'><tr><th>conclusion</th>" + "".join(f"<th>{b}</th>" for b in backends)
              + "</tr>" + "".join(rows) + "</table>")

    def dfmt(c, v):
        if isinstance(v, (bool, np.bool_)):
            return "<b>yes</b>" if v else "no"
        if isinstance(v, float):
            return "" if math.isnan(v) else f"{v:.4g}"
        return html.escape(str(v))

    figs = "".join(
        f"<h3 id='{n}'>{html.escape(CAPTIONS[n])}</h3><img src='{n}.png' alt='{n}'>"
        f"<p>{html.escape(texts.get(n, ''))}</p><p><a href='{n}.csv'>{n}.csv</a></p>"
        for n in FIGURES if n in texts)
    rules = html.escape((analysis.__doc__ or "") + "\nVerdicts\n--------\n" + (conclusions.__doc__ or ""))
    uncertainty = _uncertainty(summary)
    stationary_text, drifting = _stationarity(summary, require_stationary)
    return f"""<!doctype html><html><head><meta charset="utf-8"><title>DGEM vs explicit DEM: {profile}</title>
<style>body{{font-family:sans-serif;max-width:1200px;margin:1em auto;padding:0 1em}}
table{{border-collapse:collapse;margin:0.5em 0;font-size:0.85em}}td,th{{border:1px solid #ccc;padding:3px 6px;
vertical-align:top}}.ok{{background:#dfd}}.bad{{background:#fdd}}.warn{{background:#ffd}}.na{{background:#eee}}
.ev{{font-size:0.75em;color:#444;max-width:260px}}img{{max-width:100%}}pre{{white-space:pre-wrap;font-size:0.8em}}
</style></head><body>
<h1>DGEM vs explicit DEM on the paper's sheared cells</h1>
<p>Profile <b>{profile}</b>; {len(outcomes)} runs ({", ".join(f"{k}: {v}" for k, v in counts.items())});
campaign time {elapsed_s:.0f} s; dgem-harness {__version__}, Python {platform.python_version()},
{time.strftime("%Y-%m-%d %H:%M")}.  Backends: {", ".join(backends)}.</p>
<h2>The answer: each backend's error at the paper's dt</h2>
{_answer_text(an.answer, an.runs)}
{_table(_answer_view(an.answer))}
{_answer_figure(texts)}
<p>{html.escape(_above_text(an.above))}</p>
{_table(_above_view(an.above))}
<h2>Eq. 48 and the volume average</h2>
<p>{html.escape(_volume_text(an.volume))}</p>
{_table(_volume_view(an.volume))}
<h2>Uncertainty</h2>
<p>{uncertainty}</p>
<h2>Solvers</h2>
<p>{html.escape(_solver_health(an.runs))} {html.escape(run_length(an.runs))}</p>
<h2>Stationarity</h2>
<p>{html.escape(stationary_text)}</p>
{_table(drifting)}
<h3>The answer ladder, level by level</h3>
<p>{html.escape(_drift_text(an.drift))}</p>
{_table(_drift_view(an.drift))}
<p>The energy ledger's residual, |boundary work - dissipation - change of energy| / boundary work over the whole
run, at each level (mean over the seeds, 95% CI; the native backends, which keep the ledger):</p>
{_table(_ledger_view(an.drift))}
<h2>The paper's conclusions</h2>
<p>Each verdict is computed from the numbers below by the rules at the end of this page (hover or read the
evidence under each verdict).</p>
{vt}
<h2>Backends compared: a and tau_R / tau</h2>
<p>Values with 95% confidence intervals; differences from the reference backend ({html.escape(reference_of(registry))})
with the combined 95% CI; "significant" when the
difference exceeds it.</p>
{_table(diffs, fmt=dfmt)}
<h2>Runs missing from this report</h2>
{_table(missing)}
{redone}
<h2>Figures</h2>
{figs}
<h2>Rules</h2><pre>{rules}</pre>
</body></html>
"""
