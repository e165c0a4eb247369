"""The paper's eight conclusions (docs/physics.md), judged per backend
from the analysis tables, and the cross-backend differences.

Each judge returns ``(verdict, evidence)`` where the verdict is one of
``reproduced``, ``not reproduced``, ``inconclusive`` (the data exist but the
confidence intervals cannot decide) or ``not tested`` (the campaign has no
data for it), and the evidence states the deciding numbers.  Nothing here
knows the paper's answer: change the numbers and the verdicts follow.
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd

from .analysis import CLUSTERED, fit_exponent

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
)


def _fmt(x, ci):
    return f"{x:.3g} ± {ci:.2g}"


def c1(s, b):
    d = b[b.n_tau_n >= 3]
    if not len(d):
        return UNTESTED, "no packing has three rates inside the Bagnold range"
    ok = [abs(r.n_tau - 2) <= r.n_tau_ci for r in d.itertuples()]
    ev = "; ".join(f"{r.model[-1]} {r.packing:g}: n = {_fmt(r.n_tau, r.n_tau_ci)} over {r.n_tau_n} rates"
                   for r in d.itertuples())
    return (REPRODUCED if all(ok) else NOT), "exponent of tau on gammadot inside the range: " + ev


def c2(s, b):
    d = b[(b.model == "paper-A") & np.isfinite(b.a) & (b.a_n >= 2)].sort_values("packing")
    if len(d) < 3:
        return UNTESTED, "fewer than three Model A packings with a fitted a"
    a, ci, p = d.a.to_numpy(), d.a_ci.to_numpy(), d.packing.to_numpy()
    inc = [a[k + 1] - a[k] > math.hypot(ci[k + 1], ci[k]) for k in range(len(a) - 1)]
    # growing faster: the slope of log a or of a itself increases between successive intervals
    slopes = np.diff(a) / np.diff(p)
    sl_ci = np.hypot(ci[1:], ci[:-1]) / np.diff(p)
    conv = [slopes[k + 1] - slopes[k] for k in range(len(slopes) - 1)]
    conv_ci = [math.hypot(sl_ci[k + 1], sl_ci[k]) for k in range(len(slopes) - 1)]
    ev = (", ".join(f"a({pp:g}) = {_fmt(x, c)}" for pp, x, c in zip(p, a, ci))
          + "; slope increase " + ", ".join(_fmt(x, c) for x, c in zip(conv, conv_ci)))
    if not all(inc):
        return NOT if any(a[k + 1] < a[k] - math.hypot(ci[k + 1], ci[k]) for k in range(len(a) - 1)) else \
            INCONCLUSIVE, ev
    if all(x - c > 0 for x, c in zip(conv, conv_ci)):
        return REPRODUCED, ev
    if any(x + c < 0 for x, c in zip(conv, conv_ci)):
        return NOT, ev
    return INCONCLUSIVE, ev + " (a grows, but the CIs cannot tell whether faster)"


def c3(s, b):
    d = b[b.n_tau_n >= 3]
    if not len(d):
        return UNTESTED, "no packing has three rates inside the Bagnold range"
    ok = [abs(r.n_tauR - 2) <= r.n_tauR_ci for r in d.itertuples()]
    ev = "; ".join(f"{r.model[-1]} {r.packing:g}: n = {_fmt(r.n_tauR, r.n_tauR_ci)}" for r in d.itertuples())
    return (REPRODUCED if all(ok) else NOT), "exponent of tau_R on gammadot inside the range: " + ev


def c4(s, b):
    d = b[(b.model == "paper-A") & np.isfinite(b.ratio) & (b.a_n >= 2)].sort_values("packing")
    if len(d) < 2:
        return UNTESTED, "fewer than two Model A packings"
    flat = [abs(r.ratio_slope) <= r.ratio_slope_ci for r in d.itertuples() if np.isfinite(r.ratio_slope)]
    falls = [d.ratio.iloc[k] - d.ratio.iloc[k + 1] > math.hypot(d.ratio_ci.iloc[k], d.ratio_ci.iloc[k + 1])
             for k in range(len(d) - 1)]
    ev = ("tau_R/tau: " + ", ".join(f"{r.packing:g}: {_fmt(r.ratio, r.ratio_ci)}" for r in d.itertuples())
          + "; slope on ln(gammadot): " + ", ".join(f"{r.packing:g}: {_fmt(r.ratio_slope, r.ratio_slope_ci)}"
                                                   for r in d.itertuples()))
    if not flat:
        return UNTESTED, ev
    if all(flat) and all(falls):
        return REPRODUCED, ev
    rises = [d.ratio.iloc[k + 1] - d.ratio.iloc[k] > math.hypot(d.ratio_ci.iloc[k], d.ratio_ci.iloc[k + 1])
             for k in range(len(d) - 1)]
    if not all(flat) or any(rises):
        return NOT, ev
    return INCONCLUSIVE, ev


def c5(s, b):
    d = b[(b.model == "paper-B") & b.limit.notna()]
    if not len(b[b.model == "paper-B"]):
        return UNTESTED, "no Model B runs"
    if not len(d):
        return NOT, "no Model B packing left the Bagnold range within the rates run"
    ev, ok = [], []
    for r in d.itertuples():
        above = s[(s.model == "paper-B") & (s.packing == r.packing) & (s.rate >= r.limit)]
        cl = above.clustering.mean()
        central = float(above.dense_central.mean())
        ok.append(cl > CLUSTERED and central >= 0.5)
        ev.append(f"{r.packing:g}: limit at {r.limit:g}/s; above it clustering index K = {cl:.2f} "
                  f"(threshold {CLUSTERED}), dense block in the middle in {central:.0%} of the runs")
    return (REPRODUCED if all(ok) else NOT), "; ".join(ev)


def c6(s, b):
    d = s[(s.model == "paper-B") & (s.rate >= 40.0)]
    if d.rate.nunique() < 3:
        return UNTESTED, "fewer than three Model B rates at 40/s or above"
    ev, ok = [], []
    for p, g in d.groupby("packing"):
        f = fit_exponent(g.rate, g.tau, g.tau_se)
        cl = g.clustering.mean()
        ok.append(abs(f.value - 2) <= f.ci and cl > CLUSTERED)
        ev.append(f"{p:g}: n = {_fmt(f.value, f.ci)} over {f.n} rates >= 40/s, clustering {cl:.2f}")
    return (REPRODUCED if all(ok) else NOT), "; ".join(ev)


def c7(s, b):
    A = b[(b.model == "paper-A") & np.isfinite(b.a) & (b.a_n >= 2)].set_index("packing")
    B = b[(b.model == "paper-B") & np.isfinite(b.a) & (b.a_n >= 2)].set_index("packing")
    common = sorted(set(A.index) & set(B.index))
    if not common:
        return UNTESTED, "no packing with a fitted a in both models"
    ev, ok = [], []
    for p in common:
        ra, rb = A.loc[p], B.loc[p]
        d, dci = rb.a - ra.a, math.hypot(ra.a_ci, rb.a_ci)
        ok.append(abs(d) <= dci)
        ev.append(f"{p:g}: a_A = {_fmt(ra.a, ra.a_ci)}, a_B = {_fmt(rb.a, rb.a_ci)}")
    return (REPRODUCED if all(ok) else NOT), "; ".join(ev)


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
        # the limits differ when one model has left the Bagnold range at a rate
        # the other is still inside it (or, both found, by a factor of 2 or more)
        if pd.notna(ra.limit) and pd.notna(rb.limit):
            ok.append(max(ra.limit, rb.limit) / min(ra.limit, rb.limit) >= 2.0)
        elif pd.notna(rb.limit) and pd.notna(ra.range_max):
            ok.append(rb.limit <= ra.range_max)
        elif pd.notna(ra.limit) and pd.notna(rb.range_max):
            ok.append(ra.limit <= rb.range_max)
        else:
            ok.append(None)
    decided = [o for o in ok if o is not None]
    if not decided:
        return INCONCLUSIVE, "; ".join(ev) + " (neither model reached a limit)"
    return (REPRODUCED if all(decided) else NOT), "; ".join(ev)


AGREEMENT = ("9. (harness) This backend agrees with the reference backend on a and tau_R / tau within the "
             "combined 95% CI.")


def agreement(summary: pd.DataFrame, bagnold: pd.DataFrame, backend: str, reference: str):
    """The harness' own question: does a backend give DGEM's a and tau_R/tau?"""
    if backend == reference:
        return "reference", f"{reference} is the reference"
    d = differences(bagnold[bagnold.backend.isin([backend, reference])], reference)
    d = d[(d.backend == backend) & d["diff_ci"].notna()] if "diff_ci" in d else d.iloc[0:0]
    d = d[np.isfinite(d["value"]) & np.isfinite(d["diff_ci"])] if len(d) else d
    if not len(d):
        return UNTESTED, "no (model, packing) fitted by both"
    bad = d[d.significant.astype(bool)]
    diff = "diff_vs_" + reference
    ev = "; ".join(f"{r['model'][-1]} {r['packing']:g} {r['quantity']}: {r['value']:.3g}, difference from {reference} "
                   f"{r[diff]:.2g} ± {r['diff_ci']:.2g}" for _, r in bad.iterrows()) or f"all {len(d)} values agree"
    return (REPRODUCED if not len(bad) else NOT), ev


JUDGES = (c1, c2, c3, c4, c5, c6, c7, c8)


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
