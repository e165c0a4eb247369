"""The paper's conclusions (docs/physics.md), judged per backend from the
analysis tables, and the cross-backend differences.

Each judge returns ``(verdict, evidence)`` where the verdict is one of
``reproduced``, ``not reproduced``, ``inconclusive`` (the data exist but the
confidence intervals cannot decide) or ``not tested`` (the campaign has no
data for it), and the evidence states the deciding numbers.  Nothing here
knows the paper's answer: change the numbers and the verdicts follow.

Every rule can fail.  Claims of a value ("the exponent is 2", "equal",
"independent of the rate") are equivalence tests: reproduced only when the
95% CI lies inside a stated margin (``config.EXPONENT_MARGIN``,
``EQUALITY_MARGIN``, ``RATE_INDEPENDENCE_MARGIN``), not reproduced when the
CI excludes the claimed value (and does not fit in the margin),
inconclusive in between.  Claims of a change ("a grows") need the
change to be resolved.  A verdict that combines several comparisons (over
packings, over quantities) widens each CI to a family-wise 95%
(Bonferroni, :func:`family`), so that one of many is not called resolved
by chance.  The tests feed synthetic tables for which each verdict must
come out "not reproduced" (tests/test_conclusions.py).
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
from scipy import stats

from dgem.config import (CLUSTERED, ENERGY_SHARE_MARGIN, EQUALITY_MARGIN, EXPONENT_MARGIN, INVARIANCE_WINDOWS,
                         RATE_INDEPENDENCE_MARGIN)

from .analysis import fit_exponent, weighted_mean

REPRODUCED, NOT, INCONCLUSIVE, UNTESTED = "reproduced", "not reproduced", "inconclusive", "not tested"

CONCLUSIONS = (
    "1. tau = a gammadot^2 (Bagnold scaling) holds up to a limit shear rate that depends on the packing.",
    "2. The Bagnold coefficient a increases with packing, more and more steeply at high packing.",
    "3. The Reynolds (kinetic) stress follows gammadot^2 as well.",
    "4. tau_R / tau is set by the packing alone (no rate dependence) and decreases as the packing rises.",
    "5. Beyond the limit rate Bagnold scaling breaks down: a dense cluster forms mid-gap, dilute layers at the walls.",
    "6. At even higher rates tau again looks like gammadot^2, but that belongs to the wall layers only.",
    "7. Within the Bagnold range, a at a given packing barely changes with the particle count (Model A vs B).",
    "8. The limit rate, by contrast, changes strongly with the particle count.",
    "Fig. 5. At packing 0.5 and 10/s Models A and B give the same steady shear and normal stresses.",
    "Eq. 47. The power of the internal stresses, dissipated in steady flow, is (tau + tau_R) gammadot; so "
    "tau_R / tau (Fig. 8) is a ratio of dissipation rates.",
)
FIG5 = (0.5, 10.0)


def _fmt(x, ci):
    return f"{x:.3g} ± {ci:.2g}"


def equivalence(value: float, ci: float, target: float, margin: float) -> str:
    """Is ``value`` (95% half-width ``ci``) equal to ``target`` within ``margin``?

    REPRODUCED when the whole CI lies within ``target +- margin`` (equal, to
    the margin); otherwise NOT when the CI excludes ``target`` (a resolved
    difference that is not shown to be small); INCONCLUSIVE when it neither
    excludes the target nor fits in the margin; UNTESTED for a value that is
    not finite."""
    if not (math.isfinite(value) and math.isfinite(ci)):
        return UNTESTED
    dev = abs(value - target)
    if dev + ci <= margin:
        return REPRODUCED
    if dev > ci:
        return NOT
    return INCONCLUSIVE


def family(m: int) -> float:
    """Factor that widens a 95% CI to a family-wise 95% over ``m`` comparisons
    (Bonferroni, normal quantiles): a verdict that combines m tests must not
    call one of them resolved by chance."""
    return float(stats.norm.ppf(1.0 - 0.025 / max(m, 1)) / stats.norm.ppf(0.975))


def _combine(verdicts: list[str]) -> str:
    """All reproduced -> reproduced; any not reproduced -> not; else inconclusive."""
    decided = [v for v in verdicts if v != UNTESTED]
    if not decided:
        return UNTESTED
    if NOT in decided:
        return NOT
    return REPRODUCED if all(v == REPRODUCED for v in decided) else INCONCLUSIVE


def _low_rates(s: pd.DataFrame, model: str, packing: float, range_max, at_least: int = 3) -> pd.DataFrame:
    """The points of the Bagnold range, or the lowest ``at_least`` rates when
    the range is shorter (a range of one or two rates is no evidence of
    Bagnold scaling, and the exponent over the lowest rates tests it)."""
    d = s[(s.model == model) & (s.packing == packing)].sort_values("rate")
    in_range = d[d.rate <= float(range_max)] if range_max is not None and pd.notna(range_max) else d.iloc[0:0]
    return in_range if len(in_range) >= at_least else d.iloc[:at_least]


def _exponent_verdicts(s, b, column: str, what: str):
    ev, verdicts = [], []
    widen = family(len(b))
    for r in b.itertuples():
        d = _low_rates(s, r.model, r.packing, r.range_max)
        if len(d) < 3:
            continue
        f = fit_exponent(d.rate, d[column], d[column + "_se"])
        v = equivalence(f.value, widen * f.ci, 2.0, EXPONENT_MARGIN)
        verdicts.append(v)
        ev.append(f"{r.model[-1]} {r.packing:g}: n = {_fmt(f.value, f.ci)} over {f.n} rates "
                  f"{d.rate.min():g}-{d.rate.max():g}/s ({v})")
    return verdicts, ev


def c1(s, b):
    verdicts, ev = _exponent_verdicts(s, b, "tau", "tau")
    if not verdicts:
        return UNTESTED, "no packing has three rates"
    return _combine(verdicts), (f"exponent of tau over the Bagnold range (at least the three lowest rates), "
                                f"equal to 2 within ±{EXPONENT_MARGIN:g}: " + "; ".join(ev))


def c2(s, b):
    d = b[(b.model == "paper-A") & np.isfinite(b.a) & (b.a_n >= 2)].sort_values("packing")
    if len(d) < 3:
        return UNTESTED, "fewer than three Model A packings with a fitted a"
    a, ci, p = d.a.to_numpy(), d.a_ci.to_numpy(), d.packing.to_numpy()
    steps = [(a[k + 1] - a[k], math.hypot(ci[k + 1], ci[k])) for k in range(len(a) - 1)]
    slopes = np.diff(a) / np.diff(p)
    sl_ci = np.hypot(ci[1:], ci[:-1]) / np.diff(p)
    conv = [(slopes[k + 1] - slopes[k], math.hypot(sl_ci[k + 1], sl_ci[k])) for k in range(len(slopes) - 1)]
    ev = (", ".join(f"a({pp:g}) = {_fmt(x, c)}" for pp, x, c in zip(p, a, ci))
          + "; slope increase " + ", ".join(_fmt(x, c) for x, c in conv))
    # a flat a (every step within the equality margin of the lower value) or a resolved fall: not reproduced
    flat = all(abs(x) + c <= EQUALITY_MARGIN * abs(a[k]) for k, (x, c) in enumerate(steps))
    if flat or any(x + c < 0 for x, c in steps):
        return NOT, ev + (" (a does not change with packing)" if flat else " (a falls somewhere)")
    if not all(x - c > 0 for x, c in steps):
        return INCONCLUSIVE, ev + " (not every increase is resolved)"
    if all(x - c > 0 for x, c in conv):
        return REPRODUCED, ev
    if any(x + c < 0 for x, c in conv):
        return NOT, ev + " (a grows, but more slowly at high packing)"
    return INCONCLUSIVE, ev + " (a grows, but the CIs cannot tell whether faster)"


def c3(s, b):
    verdicts, ev = _exponent_verdicts(s, b, "tau_R", "tau_R")
    if not verdicts:
        return UNTESTED, "no packing has three rates"
    return _combine(verdicts), (f"exponent of tau_R over the Bagnold range (at least the three lowest rates), "
                                f"equal to 2 within ±{EXPONENT_MARGIN:g}: " + "; ".join(ev))


def c4(s, b):
    """tau_R / tau (eq. 51, as the paper computed it; eq. 49 beside it):
    independent of the rate within RATE_INDEPENDENCE_MARGIN over the rates
    run, and falling with packing (Model A)."""
    d = b[(b.model == "paper-A") & np.isfinite(b.ratio_total) & (b.a_n >= 2)].sort_values("packing")
    if len(d) < 2:
        return UNTESTED, "fewer than two Model A packings"
    flat = []
    widen = family(len(d))
    for r in d.itertuples():
        # change over the rates used: slope on ln(rate) times ln(rate range), relative to the mean ratio
        span = math.log(r.ratio_rate_max / r.ratio_rate_min) if r.ratio_rate_min > 0 else math.nan
        scale = span / abs(r.ratio_total) if r.ratio_total else math.nan
        rel, rel_ci = r.ratio_total_slope * scale, r.ratio_total_slope_ci * scale
        ok = math.isfinite(span) and span > 0
        flat.append(equivalence(rel, widen * rel_ci, 0.0, RATE_INDEPENDENCE_MARGIN) if ok else UNTESTED)
    vals, cis = d.ratio_total.to_numpy(), d.ratio_total_ci.to_numpy()
    falls = [vals[k] - vals[k + 1] > math.hypot(cis[k], cis[k + 1]) for k in range(len(d) - 1)]
    rises = [vals[k + 1] - vals[k] > math.hypot(cis[k], cis[k + 1]) for k in range(len(d) - 1)]
    ev = ("tau_R/tau (eq. 51): " + ", ".join(f"{r.packing:g}: {_fmt(r.ratio_total, r.ratio_total_ci)}"
                                           for r in d.itertuples())
          + "; eq. 49 beside it: " + ", ".join(f"{r.packing:g}: {_fmt(r.ratio, r.ratio_ci)}" for r in d.itertuples())
          + f"; rate independence within ±{RATE_INDEPENDENCE_MARGIN:.0%}: " + ", ".join(
              f"{r.packing:g}: {v}" for r, v in zip(d.itertuples(), flat)))
    rate = _combine(flat)
    if rate == NOT or any(rises):
        return NOT, ev
    if rate == REPRODUCED and all(falls):
        return REPRODUCED, ev
    return (UNTESTED if rate == UNTESTED else INCONCLUSIVE), ev


def c5(s, b):
    d = b[(b.model == "paper-B") & b.limit.notna()]
    if not len(s[s.model == "paper-B"]):
        return UNTESTED, "no Model B runs"
    if not len(d):
        return NOT, "no Model B packing departs from tau = a gammadot^2 within the rates run"
    ev, ok = [], []
    for r in d.itertuples():
        above = s[(s.model == "paper-B") & (s.packing == r.packing) & (s.rate >= r.limit)]
        cl = above.clustering.mean()
        central = float(above.dense_central.mean())
        ok.append(cl > CLUSTERED and central >= 0.5)
        ev.append(f"{r.packing:g}: tau departs from a gammadot^2 from {r.limit:g}/s; above it clustering index "
                  f"K = {cl:.2f} (threshold {CLUSTERED}), dense block in the middle in {central:.0%} of the runs")
    return (REPRODUCED if all(ok) else NOT), "; ".join(ev)


def c6(s, b):
    d = s[(s.model == "paper-B") & (s.rate >= 40.0)]
    if d.rate.nunique() < 3:
        return UNTESTED, "fewer than three Model B rates at 40/s or above"
    ev, verdicts = [], []
    widen = family(d.packing.nunique())
    for p, g in d.groupby("packing"):
        f = fit_exponent(g.rate, g.tau, g.tau_se)
        cl = g.clustering.mean()
        v = equivalence(f.value, widen * f.ci, 2.0, EXPONENT_MARGIN)
        verdicts.append(v if cl > CLUSTERED or v != REPRODUCED else NOT)
        ev.append(f"{p:g}: n = {_fmt(f.value, f.ci)} over {f.n} rates >= 40/s ({v}), clustering {cl:.2f}")
    return _combine(verdicts), f"exponent 2 within ±{EXPONENT_MARGIN:g}, with clustering: " + "; ".join(ev)


def _ratio_equivalence(x, xci, y, yci, margin):
    """y / x equal to 1 within ``margin`` (CI of the ratio by error propagation).

    The linear propagation holds only for a well-resolved denominator: when
    x's CI reaches half of x, the ratio is not resolved (inconclusive)."""
    if not (x and math.isfinite(x) and math.isfinite(y)):
        return UNTESTED, math.nan, math.nan
    q = y / x
    qci = abs(q) * math.hypot(xci / x, yci / y if y else 0.0)
    if not abs(xci) < 0.5 * abs(x):
        return INCONCLUSIVE, q, qci
    return equivalence(q, qci, 1.0, margin), q, qci


def c7(s, b):
    A = b[(b.model == "paper-A") & np.isfinite(b.a) & (b.a_n >= 2)].set_index("packing")
    B = b[(b.model == "paper-B") & np.isfinite(b.a) & (b.a_n >= 2)].set_index("packing")
    common = sorted(set(A.index) & set(B.index))
    if not common:
        return UNTESTED, "no packing with a fitted a in both models"
    ev, verdicts = [], []
    widen = family(len(common))
    for p in common:
        ra, rb = A.loc[p], B.loc[p]
        v, q, qci = _ratio_equivalence(ra.a, widen * ra.a_ci, rb.a, widen * rb.a_ci, EQUALITY_MARGIN)
        verdicts.append(v)
        ev.append(f"{p:g}: a_A = {_fmt(ra.a, ra.a_ci)}, a_B = {_fmt(rb.a, rb.a_ci)}, a_B/a_A = {_fmt(q, qci)} ({v})")
    return _combine(verdicts), f"a_B / a_A = 1 within ±{EQUALITY_MARGIN:.0%}: " + "; ".join(ev)


def c8(s, b):
    A = b[b.model == "paper-A"].set_index("packing")
    B = b[b.model == "paper-B"].set_index("packing")
    common = sorted(set(A.index) & set(B.index))
    if not common:
        return UNTESTED, "no packing run in both models"
    ev, ok = [], []

    def describe(row):
        if pd.isna(row.limit):
            return f"none up to {row.range_max:g}/s"
        return f"between {row.range_max:g} and {row.limit:g}/s" if pd.notna(row.range_max) else \
            f"at or below {row.limit:g}/s (the lowest rate run)"

    for p in common:
        ra, rb = A.loc[p], B.loc[p]
        ev.append(f"{p:g}: limit A {describe(ra)}, B {describe(rb)}")
        # a model without a Bagnold range (fewer than three rates before its limit: no
        # evidence of gammadot^2 at all) contradicts conclusion 1 rather than supporting 8
        if any(pd.notna(r.limit) and r.range_n < 3 for r in (ra, rb)):
            ok.append(False)
        elif pd.notna(ra.limit) and pd.notna(rb.limit):
            ok.append(max(ra.limit, rb.limit) / min(ra.limit, rb.limit) >= 2.0)
        elif pd.notna(rb.limit):
            ok.append(rb.limit <= ra.range_max)
        elif pd.notna(ra.limit):
            ok.append(ra.limit <= rb.range_max)
        else:
            ok.append(None)
    decided = [o for o in ok if o is not None]
    if not decided:
        return INCONCLUSIVE, "; ".join(ev) + " (neither model reached a limit)"
    return (REPRODUCED if all(decided) else NOT), "; ".join(ev) + (
        "" if all(decided) else " (a model without a Bagnold range of three rates, or limits within a factor of 2)")


def fig5(s, b):
    d = s[(s.packing == FIG5[0]) & (s.rate == FIG5[1])].set_index("model")
    if not {"paper-A", "paper-B"} <= set(d.index):
        return UNTESTED, "the Fig. 5 case did not run in both models"
    ev, verdicts = [], []
    widen = family(2)
    for q in ("tau", "sigma_yy"):
        ra, rb = d.loc["paper-A"], d.loc["paper-B"]
        v, r, rci = _ratio_equivalence(ra[q], widen * ra[q + "_ci"], rb[q], widen * rb[q + "_ci"], EQUALITY_MARGIN)
        verdicts.append(v)
        ev.append(f"{q}: A {_fmt(ra[q], ra[q + '_ci'])}, B {_fmt(rb[q], rb[q + '_ci'])} N/m, B/A = {_fmt(r, rci)} "
                  f"({v})")
    return _combine(verdicts), f"B / A = 1 within ±{EQUALITY_MARGIN:.0%}: " + "; ".join(ev)


def energy(s, b):
    """Eq. 47 against the ledger.  Per point, D / W over the steady window
    (dissipation over the rows' work, W = integral of tau gammadot V dt);
    eq. 47 says D / W = 1 + tau_R / tau (eq. 49), the steady energy balance
    (eq. 46 keeps a term 2 gammadot x2 dv1 whose mean cancels tau_R) says
    D / W = 1.  The share f = (D / W - 1) / (tau_R / tau) is 1 for eq. 47 and
    0 for the balance; it is pooled over the points (inverse-variance
    weights, so that points with a tiny tau_R / tau barely count) and
    judged as 1 within ENERGY_SHARE_MARGIN."""
    need = ("dissipation_over_work", "dissipation_over_work_se", "ratio", "ratio_se")
    if not all(c in s for c in need):
        return UNTESTED, "no energy ledger in the summary"
    d = s[np.isfinite(s[list(need)]).all(axis=1) & (s.ratio != 0)]
    if not len(d):
        return UNTESTED, "no point with a ledger and replica CIs"
    e, r = d.dissipation_over_work - 1.0, d.ratio
    f = e / r
    f_se = np.hypot(d.dissipation_over_work_se / r, e * d.ratio_se / r**2)
    pooled = weighted_mean(f, f_se)
    v = equivalence(pooled.value, pooled.ci, 1.0, ENERGY_SHARE_MARGIN)
    top = d.loc[(r / d.ratio_se).abs().idxmax()]
    sources = "; ".join(sorted({x for v in d.get("dissipation_source", []) for x in v.split("; ")}))
    ev = (f"share of tau_R gammadot in the dissipation rate f = {_fmt(pooled.value, pooled.ci)} over {len(d)} points "
          f"(eq. 47: 1, steady energy balance: 0; 1 within ±{ENERGY_SHARE_MARGIN:g}); best-resolved point "
          f"{top.model[-1]} {top.packing:g} {top.rate:g}/s: D/W = "
          f"{_fmt(top.dissipation_over_work, top.dissipation_over_work_ci)} against 1 + tau_R/tau = "
          f"{1 + top.ratio:.3g} ± {top.ratio_ci:.2g}; "
          f"dissipation from {sources or 'the ledger'}")
    return v, ev


def invariance(s, b):
    """The harness' own check of Bagnold's argument: with linear springs and
    dashpots and gammadot t_contact << 1, tau / gammadot^2 and the
    clustering index in each of INVARIANCE_WINDOWS strain windows do not
    depend on the rate.  Every rate of a (model, packing) run to the same
    strain is compared with its lowest rate, window by window: the ratio
    equal to 1 within RATE_INDEPENDENCE_MARGIN (family-wise CIs over all
    comparisons).  A resolved difference says where the collapse breaks."""
    cols = [f"{q}_w{k}" for q in ("a", "K") for k in range(INVARIANCE_WINDOWS)]
    if not all(c in s for c in cols):
        return UNTESTED, "no strain-window values in the summary"
    pairs = []
    for (model, packing, strain), g in s.groupby(["model", "packing", "strain"]):
        g = g.sort_values("rate")
        base = g.iloc[0]
        for _, row in g.iloc[1:].iterrows():
            for c in cols:
                pairs.append((model, packing, base.rate, row.rate, row.get("rate_x_tcontact", math.nan), c,
                              base[c], base[c + "_ci"], row[c], row[c + "_ci"]))
    pairs = [p for p in pairs if all(math.isfinite(v) for v in p[6:])]
    if not pairs:
        return UNTESTED, "no (model, packing) with two rates run to the same strain"
    widen = family(len(pairs))
    judged = [_ratio_equivalence(x, widen * xci, y, widen * yci, RATE_INDEPENDENCE_MARGIN)
              for *_, x, xci, y, yci in pairs]
    verdicts = [v for v, _, _ in judged]
    pairs = [(*p[:6], q, qci / widen) for p, (_, q, qci) in zip(pairs, judged)]
    broken = [p for p, v in zip(pairs, verdicts) if v == NOT]
    counts = {k: verdicts.count(k) for k in (REPRODUCED, INCONCLUSIVE, NOT)}
    ev = (f"{len(pairs)} comparisons of tau/gammadot^2 (a_w) and the clustering index (K_w) per strain window "
          f"with the lowest rate, equal within ±{RATE_INDEPENDENCE_MARGIN:.0%}: {counts[REPRODUCED]} equal, "
          f"{counts[INCONCLUSIVE]} unresolved, {counts[NOT]} different")
    if broken:
        ev += "; different: " + "; ".join(
            f"{m[-1]} {p:g} {c}: {r1:g}/s over {r0:g}/s = {_fmt(q, qci)} (gammadot t_contact {gt:.2g})"
            for m, p, r0, r1, gt, c, q, qci in broken[:8]) + ("; ..." if len(broken) > 8 else "")
    return _combine(verdicts), ev


INVARIANCE = (f"10. (harness) With gammadot t_contact << 1, tau / gammadot^2 and the clustering index, as "
              f"functions of strain, do not depend on the rate (within ±{RATE_INDEPENDENCE_MARGIN:.0%}).")


AGREEMENT = (f"9. (harness) This backend agrees with the reference backend on a and tau_R / tau (within "
             f"±{EQUALITY_MARGIN:.0%}, an equivalence test on the 95% CI).")


def agreement(summary: pd.DataFrame, bagnold: pd.DataFrame, backend: str, reference: str):
    """The harness' own question: does a backend give the reference's a and
    tau_R/tau?  Equal within EQUALITY_MARGIN (relative), per (model, packing)."""
    if backend == reference:
        return "reference", f"{reference} is the reference"
    d = differences(bagnold[bagnold.backend.isin([backend, reference])], reference)
    d = d[(d.backend == backend) & d["diff_ci"].notna()] if "diff_ci" in d else d.iloc[0:0]
    d = d[np.isfinite(d["value"]) & np.isfinite(d["diff_ci"])] if len(d) else d
    if not len(d):
        return UNTESTED, "no (model, packing) fitted by both"
    diff = "diff_vs_" + reference
    verdicts = []
    widen = family(len(d))
    for _, r in d.iterrows():
        ref = r["value"] - r[diff]
        verdicts.append(equivalence(r[diff] / ref, widen * r["diff_ci"] / abs(ref), 0.0, EQUALITY_MARGIN) if ref
                        else UNTESTED)
    d = d.assign(verdict=verdicts)
    off = d[d.verdict == NOT]
    shown = off if len(off) else d[d.verdict != REPRODUCED]
    ev = "; ".join(f"{r['model'][-1]} {r['packing']:g} {r['quantity']}: {r['value']:.3g}, difference from {reference} "
                   f"{r[diff]:.2g} ± {r['diff_ci']:.2g} ({r['verdict']})" for _, r in shown.iterrows()) \
        or f"all {len(d)} values agree within ±{EQUALITY_MARGIN:.0%}"
    return _combine(verdicts), ev


JUDGES = (c1, c2, c3, c4, c5, c6, c7, c8, fig5, energy)


def verdict_table(summary: pd.DataFrame, bagnold: pd.DataFrame, backends: list[str], reference: str) -> pd.DataFrame:
    """Rows: conclusions; per backend a verdict and its evidence (the last
    row: agreement with the ``reference`` backend)."""
    rows = []
    for text, judge in zip(CONCLUSIONS, JUDGES):
        row = {"conclusion": text}
        for be in backends:
            s, b = summary[summary.backend == be], bagnold[bagnold.backend == be]
            v, ev = judge(s, b) if len(s) else (UNTESTED, "no runs")
            row[be] = v
            row[be + "_evidence"] = ev
        rows.append(row)
    row = {"conclusion": AGREEMENT}
    for be in backends:
        v, ev = agreement(summary, bagnold, be, reference)
        row[be], row[be + "_evidence"] = v, ev
    rows.append(row)
    row = {"conclusion": INVARIANCE}
    for be in backends:
        s = summary[summary.backend == be]
        v, ev = invariance(s, None) if len(s) else (UNTESTED, "no runs")
        row[be], row[be + "_evidence"] = v, ev
    rows.append(row)
    return pd.DataFrame(rows)


def differences(bagnold: pd.DataFrame, reference: str) -> pd.DataFrame:
    """a and tau_R/tau per (model, packing) for every backend, and each
    backend's difference from the reference with the combined 95% CI."""
    rows = []
    for (model, packing), g in bagnold.groupby(["model", "packing"]):
        ref = g[g.backend == reference]
        for qty in ("a", "ratio"):
            for r in g.itertuples():
                row = {"model": model, "packing": packing, "quantity": "a" if qty == "a" else "tau_R/tau",
                       "backend": r.backend, "value": getattr(r, qty), "ci": getattr(r, qty + "_ci")}
                if len(ref) and r.backend != reference:
                    rv, rc = getattr(ref.iloc[0], qty), getattr(ref.iloc[0], qty + "_ci")
                    row["diff_vs_" + reference] = row["value"] - rv
                    row["diff_ci"] = math.hypot(row["ci"], rc)
                    row["significant"] = bool(abs(row["value"] - rv) > row["diff_ci"])
                rows.append(row)
    return pd.DataFrame(rows)
