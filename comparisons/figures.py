"""The paper's Figs. 5-13 with every backend overlaid.

Each ``figNN(summary, bagnold, outcomes, out, backends)`` writes
``figNN.png`` and ``figNN.csv`` (the plotted numbers) into ``out`` and
returns a short text.  ``backends`` is the registry the campaign ran with:
figures take each backend's label, colour and marker from it, in its order.
All numbers come from :mod:`comparisons.analysis`.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from matplotlib.collections import EllipseCollection  # noqa: E402
from matplotlib.colors import Normalize  # noqa: E402

from dgem.runfolder import RunFolder  # noqa: E402

from .analysis import fit_exponent, gap_profiles  # noqa: E402
from .campaign import FIG5  # noqa: E402

_SPEED = Normalize(0.0, 1.0)  # snapshot colours: speed over the wall speed


def _save(fig, out: Path, name: str, table: pd.DataFrame, rect=(0, 0, 1, 1)) -> None:
    out.mkdir(parents=True, exist_ok=True)
    fig.tight_layout(rect=rect)
    fig.savefig(out / f"{name}.png", dpi=110)
    plt.close(fig)
    table.to_csv(out / f"{name}.csv", index=False, float_format="%.6g")


def _backends(df: pd.DataFrame, backends) -> list[str]:
    """Names of the backends in ``df``, in registry order."""
    return [b for b in backends if b in set(df["backend"])]


def _one_replica(outcomes):
    """The finished run of each campaign point with the lowest seed: figures
    that draw one run's series or snapshot draw that one."""
    best = {}
    for o in outcomes:
        if not o.ok:
            continue
        k = (o.spec.model, o.spec.packing, o.spec.rate, o.spec.backend.name)
        if k not in best or o.spec.seed < best[k].spec.seed:
            best[k] = o
    return list(best.values())


def _offset(shown, b, scale):
    """Small horizontal offsets so that error bars of backends do not overlap."""
    k = shown.index(b)
    return (k - (len(shown) - 1) / 2) * scale


def fig05(summary, bagnold, outcomes, out, backends):
    """Stress against shear strain at packing 0.5 and 10/s, Models A and B."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    rows, lines = [], []
    for ax, model in zip(axes, ("paper-A", "paper-B")):
        for o in _one_replica(outcomes):
            s = o.spec
            if not (o.ok and s.model == model and (s.packing, s.rate) == FIG5):
                continue
            ser = RunFolder(o.path).series()
            c = s.backend.color
            # interval means over blocks of 10 samples, as the paper averages over time intervals
            g = ser.groupby(np.arange(len(ser)) // 10)
            strain, tau, sig = g["strain"].last(), g["tau"].mean(), g["sigma_yy"].mean()
            ax.plot(strain, tau, "-", color=c, label=f"{s.backend.label} tau")
            ax.plot(strain, sig, "--", color=c, alpha=0.6)
            rows.append(pd.DataFrame({"model": model, "backend": s.backend.name, "strain": strain, "tau": tau,
                                      "sigma_yy": sig}))
        ax.set_title(f"{model}: packing {FIG5[0]}, {FIG5[1]:g}/s (solid tau, dashed sigma_yy)")
        ax.set_xlabel("shear strain")
    axes[0].set_ylabel("stress (N/m)")
    if axes[0].get_legend_handles_labels()[0]:
        axes[0].legend(fontsize=7)
    table = pd.concat(rows) if rows else pd.DataFrame()
    _save(fig, out, "fig05", table)
    sub = summary[(summary.packing == FIG5[0]) & (summary.rate == FIG5[1])]
    for _, r in sub.iterrows():
        lines.append(f"{r['model']} {r['backend']}: steady tau {r['tau']:.4g} ± {r['tau_ci']:.2g}, "
                     f"sigma_yy {r['sigma_yy']:.4g} ± {r['sigma_yy_ci']:.2g} N/m")
    return "Normal and shear stress against strain (means over intervals of 10 samples). " + "; ".join(lines)


def _tau_vs_rate(summary, bagnold, backends, model, out, name, rate_min=None, title=""):
    d = summary[summary.model == model]
    if rate_min is not None:
        d = d[d.rate >= rate_min]
    shown = _backends(d, backends)
    packings = sorted(d.packing.unique())
    fig, axes = plt.subplots(1, max(len(packings), 1), figsize=(4.2 * max(len(packings), 1), 3.8), squeeze=False)
    for ax, p in zip(axes[0], packings):
        dp = d[d.packing == p]
        for b in shown:
            db = dp[dp.backend == b].sort_values("rate")
            c, mk = backends[b].color, backends[b].marker
            ax.errorbar(db.rate * (1 + _offset(shown, b, 0.03)), db.tau, yerr=db.tau_ci, fmt=mk, color=c,
                        ms=4, capsize=2, label=backends[b].label)
            fb = bagnold[(bagnold.model == model) & (bagnold.backend == b) & (bagnold.packing == p)]
            if len(fb) and np.isfinite(fb.a.iloc[0]) and rate_min is None:
                x = np.linspace(0, db.rate.max(), 50)
                ax.plot(x, fb.a.iloc[0] * x**2, "-", color=c, lw=0.8)
                lim, last = fb.limit.iloc[0], fb.range_max.iloc[0]
                if pd.notna(lim):
                    ax.axvline(0.5 * (last + lim) if pd.notna(last) else lim, color=c, ls="--", lw=0.8)
        ax.set_title(f"{model}, packing {p:g}")
        ax.set_xlabel("shear rate (1/s)")
        ax.set_ylabel("tau (N/m)")
    if axes[0][0].get_legend_handles_labels()[0]:
        axes[0][0].legend(fontsize=7)
    fig.suptitle(title, fontsize=9)
    _save(fig, out, name, d[["model", "packing", "rate", "backend", "tau", "tau_ci"]].sort_values(
        ["packing", "backend", "rate"]))
    return d


def fig06(summary, bagnold, outcomes, out, backends):
    """Shear stress against shear rate, Model A, with tau = a gammadot^2."""
    _tau_vs_rate(summary, bagnold, backends, "paper-A", out, "fig06", title="Model A: tau against shear rate; lines a gammadot^2")
    b = bagnold[bagnold.model == "paper-A"]
    txt = "; ".join(f"{r.backend} {r.packing:g}: exponent {r.n_tau:.2f} ± {r.n_tau_ci:.2f}" for r in b.itertuples())
    return "Model A, tau against gammadot with the Bagnold fit tau = a gammadot^2 (lines). Fitted exponents: " + txt


def _a_vs_packing(bagnold, backends, model, out, name):
    d = bagnold[bagnold.model == model]
    shown = _backends(d, backends)
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for b in shown:
        db = d[d.backend == b].sort_values("packing")
        c, mk = backends[b].color, backends[b].marker
        ax.errorbar(db.packing + _offset(shown, b, 0.004), db.a, yerr=db.a_ci, fmt=mk + "-", color=c, ms=4,
                    capsize=2, label=backends[b].label)
    ax.set_xlabel("packing fraction")
    ax.set_ylabel("Bagnold coefficient a (N s^2/m)")
    ax.set_yscale("log")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    ax.set_title(f"{model}: a of tau = a gammadot^2 (rates <= 10/s in the Bagnold range)", fontsize=9)
    _save(fig, out, name, d[["model", "backend", "packing", "a", "a_ci", "a_n", "range_max", "limit"]])
    return "; ".join(f"{r.backend} {r.packing:g}: a = {r.a:.3g} ± {r.a_ci:.2g}" for r in d.itertuples())


def fig07(summary, bagnold, outcomes, out, backends):
    return "Model A, Bagnold coefficient against packing. " + _a_vs_packing(bagnold, backends, "paper-A", out, "fig07")


def fig09(summary, bagnold, outcomes, out, backends):
    return "Model B, Bagnold coefficient against packing (rates below 10/s). " + _a_vs_packing(
        bagnold, backends, "paper-B", out, "fig09")


def _ratio_vs_packing(summary, backends, model, out, name, max_rate):
    d = summary[(summary.model == model) & (summary.rate <= max_rate)]
    shown = _backends(d, backends)
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for b in shown:
        db = d[d.backend == b]
        c, mk = backends[b].color, backends[b].marker
        ax.errorbar(db.packing + _offset(shown, b, 0.004), db.ratio, yerr=db.ratio_ci, fmt=mk, color=c, ms=4,
                    capsize=2, label=backends[b].label, alpha=0.8)
    ax.set_xlabel("packing fraction")
    ax.set_ylabel("tau_R / tau (eq. 49 / eq. 48)")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    ax.set_title(f"{model}: Reynolds to shear stress ratio, every rate <= {max_rate:g}/s", fontsize=9)
    _save(fig, out, name, d[["model", "packing", "rate", "backend", "ratio", "ratio_ci"]])
    return d


def fig08(summary, bagnold, outcomes, out, backends):
    _ratio_vs_packing(summary, backends, "paper-A", out, "fig08", 10.0)
    b = bagnold[bagnold.model == "paper-A"]
    return "Model A, tau_R/tau against packing, one point per rate. Weighted means over the rates up to " \
        "10/s (eq. 49): " + "; ".join(
        f"{r.backend} {r.packing:g}: {r.ratio:.3f} ± {r.ratio_ci:.2g}" for r in b.itertuples())


def fig10(summary, bagnold, outcomes, out, backends):
    _ratio_vs_packing(summary, backends, "paper-B", out, "fig10", 10.0)
    b = bagnold[bagnold.model == "paper-B"]
    return "Model B, tau_R/tau against packing (rates up to 10/s). Weighted means over those rates (eq. 49): " + \
        "; ".join(f"{r.backend} {r.packing:g}: {r.ratio:.3f} ± {r.ratio_ci:.2g}" for r in b.itertuples())


def fig11(summary, bagnold, outcomes, out, backends):
    _tau_vs_rate(summary, bagnold, backends, "paper-B", out, "fig11",
                 title="Model B: tau against shear rate; lines a gammadot^2, dashed: estimated Bagnold limit")
    b = bagnold[bagnold.model == "paper-B"]
    return "Model B, tau against gammadot; dashed lines mark the estimated limit (between the last rate in the " \
        "Bagnold range and the first outside it). " + "; ".join(
            f"{r.backend} {r.packing:g}: range up to {r.range_max}, limit at {r.limit}" for r in b.itertuples())


def fig12(summary, bagnold, outcomes, out, backends):
    """Snapshots coloured by speed, below and above the limit (Model B)."""
    d = summary[summary.model == "paper-B"]
    shown = _backends(d, backends)
    pick = []
    for b in shown:
        fb = bagnold[(bagnold.model == "paper-B") & (bagnold.backend == b)]
        fb = fb[fb.limit.notna()]
        if not len(fb):
            continue
        # prefer a packing with a rate on both sides of its limit
        both = fb[fb.range_max.notna()]
        r = both.iloc[0] if len(both) else fb.iloc[0]
        below = r.range_max
        pick.append((b, r.packing, below, r.limit))
    if not pick:
        fig, ax = plt.subplots(figsize=(4, 2))
        ax.text(0.5, 0.5, "no Bagnold limit found in the runs", ha="center")
        ax.axis("off")
        _save(fig, out, "fig12", pd.DataFrame())
        return "No backend showed a Bagnold limit in these runs, so there is nothing to show below and above it."
    # one column per backend, the rate below the limit on top, the first rate beyond it below
    fig, axes = plt.subplots(2, len(pick), figsize=(1.9 * len(pick) + 1.4, 8.4), squeeze=False)
    rows = []
    for col, (b, p, below, above) in enumerate(pick):
        for row_i, rate in enumerate((below, above)):
            ax = axes[row_i, col]
            o = None if rate is None or pd.isna(rate) else next(
                (o for o in _one_replica(outcomes) if o.spec.model == "paper-B" and o.spec.backend.name == b
                 and o.spec.packing == p and o.spec.rate == rate), None)
            if o is None:
                ax.text(0.5, 0.5, "no rate run\nbelow the limit" if row_i == 0 else "run missing", ha="center",
                        va="center", fontsize=7, transform=ax.transAxes)
                ax.set_title(f"{backends[b].label}, packing {p:g}", fontsize=7)
                ax.set_xticks([])
                ax.set_yticks([])
                continue
            run = RunFolder(o.path)
            z = run.trajectory()
            meta = run.meta()
            dd = np.array(meta["scene"]["particles"]["d"])
            speed = np.hypot(z.vx[-1], z.vy[-1])
            vu = abs(0.5 * rate * meta["scene"]["boundary"]["height"])
            ec = EllipseCollection(dd, dd, 0.0, units="x", offsets=np.stack([z.x[-1], z.y[-1]], 1),
                                   offset_transform=ax.transData, cmap="viridis", norm=_SPEED)
            ec.set_array(speed / vu)
            ax.add_collection(ec)
            L = meta["scene"]["domain"]["length"]
            h = meta["scene"]["boundary"]["height"]
            ax.set_xlim(0, L)
            ax.set_ylim(-h / 2 - 0.006, h / 2 + 0.006)
            ax.set_aspect("equal")
            ax.tick_params(labelsize=6)
            cl = summary[(summary.model == "paper-B") & (summary.backend == b) & (summary.packing == p)
                         & (summary.rate == rate)].clustering.iloc[0]
            ax.set_title(f"{backends[b].label}\npacking {p:g}, {rate:g}/s, K = {cl:.2f}", fontsize=7)
            rows.append({"backend": b, "packing": p, "rate": rate, "clustering": cl,
                         "side": "below" if row_i == 0 else "above"})
    fig.subplots_adjust(left=0.06, right=0.86, top=0.93, bottom=0.04, wspace=0.35, hspace=0.25)
    fig.colorbar(plt.cm.ScalarMappable(norm=_SPEED, cmap="viridis"), cax=fig.add_axes([0.89, 0.2, 0.02, 0.6]),
                 label="speed / wall speed")
    fig.suptitle("Model B, last frames: top at the last rate inside the Bagnold range, bottom at the first beyond it",
                 fontsize=8)
    out.mkdir(parents=True, exist_ok=True)
    fig.savefig(out / "fig12.png", dpi=110)
    plt.close(fig)
    pd.DataFrame(rows).to_csv(out / "fig12.csv", index=False, float_format="%.6g")
    return ("Last frames of Model B runs at the last rate inside the Bagnold range (top) and the first outside "
            "(bottom), coloured by speed over the wall speed; K is the clustering index. " + "; ".join(
                f"{r['backend']} {r['rate']:g}/s ({r['side']}): K = {r['clustering']:.2f}" for r in rows))


def fig13(summary, bagnold, outcomes, out, backends):
    d = _tau_vs_rate(summary, bagnold, backends, "paper-B", out, "fig13", rate_min=40.0,
                     title="Model B, high shear rates (>= 40/s)")
    txt = []
    for (b, p), g in d.groupby(["backend", "packing"]):
        f = fit_exponent(g.rate, g.tau, g.tau_se)
        txt.append(f"{b} {p:g}: exponent {f.value:.2f} ± {f.ci:.2f} over {f.n} rates, "
                   f"mean clustering index K {g.clustering.mean():.2f}")
    return "Model B at rates of 40/s and above: apparent exponent of tau against gammadot. " + "; ".join(txt)


def _profile_pair(outcomes, backends) -> tuple[str, str | None]:
    """The reference backend and the first engine backend that ran (registry order)."""
    ran = {o.spec.backend.name for o in outcomes if o.ok}
    ref = next((b.name for b in backends.values() if b.reference), None)
    other = next((b.name for b in backends.values() if not b.native and b.name in ran), None)
    return ref, other


def profiles(summary, bagnold, outcomes, out, backends):
    """Packing fraction and velocity across the gap at every rate (packing 0.55):
    the reference backend (solid) and the first engine (dashed)."""
    ref, other = _profile_pair(outcomes, backends)
    pair = [b for b in (ref, other) if b]
    names = " and ".join(f"{'solid' if b == ref else 'dashed'} {backends[b].label}" for b in pair)
    fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharey="row")
    rows = []
    for col, model in enumerate(("paper-A", "paper-B")):
        sel = [o for o in _one_replica(outcomes) if o.spec.model == model and o.spec.packing == 0.55
               and o.spec.backend.name in pair]
        rates = sorted({o.spec.rate for o in sel})
        cmap = plt.get_cmap("viridis")
        for o in sel:
            pr = gap_profiles(o.path)
            yc = 0.5 * (pr["edges"][1:] + pr["edges"][:-1]) / pr["half"]
            c = cmap(rates.index(o.spec.rate) / max(len(rates) - 1, 1))
            name = o.spec.backend.name
            ls = "-" if name == ref else "--"
            axes[0, col].plot(yc, pr["phi"], ls, color=c, label=f"{name} {o.spec.rate:g}/s")
            axes[1, col].plot(yc, pr["vx"] / pr["wall_speed"], ls, color=c)
            for k in range(len(yc)):
                rows.append({"model": model, "backend": name, "rate": o.spec.rate, "y_over_half": yc[k],
                             "phi": pr["phi"][k], "vx_over_wall": pr["vx"][k] / pr["wall_speed"],
                             "clustering": pr["clustering"]})
        axes[0, col].set_title(f"{model}, packing 0.55 ({names})" + ("" if sel else ": not run"), fontsize=9)
        axes[1, col].set_xlabel("y / half-gap")
        if sel:
            axes[0, col].legend(fontsize=6, ncol=2)
    axes[0, 0].set_ylabel("packing fraction")
    axes[1, 0].set_ylabel("vx / wall speed")
    _save(fig, out, "profiles", pd.DataFrame(rows))
    d = summary[summary.packing == 0.55]
    return ("Packing fraction (exact disc areas per strip) and mean vx across the gap, averaged over the steady "
            "window. Clustering index K: " + "; ".join(
                f"{r.model[-1]} {r.backend} {r.rate:g}/s: {r.clustering:.2f}" for r in
                d[d.backend.isin(pair)].sort_values(["model", "backend", "rate"]).itertuples()))


def invariance(summary, bagnold, outcomes, out, backends):
    """tau / gammadot^2 and the clustering index per strain window, one line
    per rate (packing 0.55 of each model): the reference backend (solid) and
    the first engine (dashed).  Bagnold's argument says the lines collapse."""
    ref, other = _profile_pair(outcomes, backends)
    pair = [b for b in (ref, other) if b]
    windows = sorted(int(c[3:]) for c in summary.columns if c.startswith("a_w") and c[3:].isdigit())
    fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharex="col")
    rows = []
    for col, model in enumerate(("paper-A", "paper-B")):
        d = summary[(summary.model == model) & (summary.packing == 0.55) & summary.backend.isin(pair)]
        rates = sorted(set(d.rate))
        cmap = plt.get_cmap("viridis")
        for r in d.itertuples():
            frac = (np.array(windows) + 0.5) / len(windows)
            x = frac * r.strain
            c = cmap(rates.index(r.rate) / max(len(rates) - 1, 1))
            ls = "-" if r.backend == ref else "--"
            for ax, q in zip(axes[:, col], ("a", "K")):
                y = np.array([getattr(r, f"{q}_w{k}") for k in windows])
                e = np.array([getattr(r, f"{q}_w{k}_ci") for k in windows])
                ax.errorbar(x, y, yerr=e, fmt=ls, color=c, capsize=2, lw=1,
                            label=f"{r.backend} {r.rate:g}/s (gt_c {r.rate_x_tcontact:.2g})")
            for k, xx in zip(windows, x):
                rows.append({"model": model, "backend": r.backend, "rate": r.rate, "strain": xx,
                             "rate_x_tcontact": r.rate_x_tcontact,
                             "a": getattr(r, f"a_w{k}"), "a_ci": getattr(r, f"a_w{k}_ci"),
                             "K": getattr(r, f"K_w{k}"), "K_ci": getattr(r, f"K_w{k}_ci")})
        axes[0, col].set_title(f"{model}, packing 0.55" + ("" if len(d) else ": not run"), fontsize=9)
        axes[1, col].set_xlabel("shear strain (window centre)")
        if len(d):
            axes[0, col].legend(fontsize=6, ncol=2)
    axes[0, 0].set_ylabel("tau / gammadot^2 (N s^2/m)")
    axes[1, 0].set_ylabel("clustering index K")
    _save(fig, out, "invariance", pd.DataFrame(rows))
    return ("tau / gammadot^2 and the clustering index in each strain window, replica means with 95% CIs, one "
            "line per rate (gt_c: gammadot times the binary contact time); verdict 10 tests the collapse.")


#: the answer figure's rows: the quantity (the stated tau estimator first) and its axis label
_ANSWER_ROWS = {"tau": "tau (eq. 48)", "tau_volume": "tau (volume average)", "ratio": "tau_R / tau",
                "clustering": "clustering K"}


def answer_fit(levels: pd.DataFrame, answer: pd.DataFrame, quantity: str, out: Path, backends) -> str:
    """The answer ladder per answer cell: each backend's steady mean over its
    contact law's shared dt -> 0 limit, q_m(dt) / q0 - 1 in %, against dt /
    dt0, measured at every level (95% CI over seeds, the limit's own
    uncertainty included) with the fitted curve ``b k + c k^2`` of the joint
    fit (comparisons.limit.joint_fit); the paper's dt dotted, +-1% shaded.
    One column per cell; rows: steady tau by ``quantity`` (the estimator the
    answer states), tau_R / tau and the clustering index.  Writes ``answer_fit.png`` and
    ``answer_fit.csv`` (the plotted points) and returns a short text."""
    quantities = [quantity, "ratio", "clustering"]
    d = levels[levels.quantity.isin(quantities)]
    cells = list(dict.fromkeys(zip(d.model, d.packing, d.rate)))
    if not cells:
        raise ValueError("no fitted answer ladder")
    fig, axes = plt.subplots(len(quantities), len(cells), figsize=(3.6 * len(cells), 3.2 * len(quantities)),
                             squeeze=False, sharex=True)
    fitted = answer[answer.status == "fitted"] if "status" in answer else answer.iloc[0:0]
    for col, (model, packing, rate) in enumerate(cells):
        for row, q in enumerate(quantities):
            ax = axes[row, col]
            g = d[(d.model == model) & (d.packing == packing) & (d.rate == rate) & (d.quantity == q)]
            shown = _backends(g.rename(columns={"method": "backend"}), backends)
            ax.axhspan(-1.0, 1.0, color="0.9", lw=0)
            ax.axhline(0.0, color="0.5", lw=0.6)
            ax.axvline(1.0, color="0.5", ls=":", lw=0.8)
            for b in shown:
                gb = g[g.method == b].sort_values("level")
                c, mk = backends[b].color, backends[b].marker
                ax.errorbar(gb.level * (1 + _offset(shown, b, 0.02)), 100 * gb.measured_rel,
                            yerr=100 * gb.measured_ci, fmt=mk, color=c, ms=4, capsize=2, label=backends[b].label)
                f = fitted[(fitted.model == model) & (fitted.packing == packing) & (fitted.rate == rate)
                           & (fitted.quantity == q) & (fitted.method == b)]
                if len(f):
                    k = np.linspace(0.0, float(gb.level.max()), 60)
                    ax.plot(k, 100 * (f.slope_rel.iloc[0] * k + f.curvature_rel.iloc[0] * k**2), "-", color=c,
                             lw=0.9)
            ax.set_title(f"{model} {packing:g}, {rate:g}/s" if row == 0 else "", fontsize=9)
            if col == 0:
                ax.set_ylabel(f"{_ANSWER_ROWS.get(q, q)}: q(dt) / q0 - 1 (%)", fontsize=8)
            if row == len(quantities) - 1:
                ax.set_xlabel("dt / dt0")
            ax.set_xlim(0.0, float(d.level.max()) * 1.08)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    legend_rows = (len(labels) + 3) // 4
    if handles:
        fig.legend(handles, labels, fontsize=7, loc="lower center", ncol=min(len(labels), 4), frameon=False)
    _save(fig, out, "answer_fit", d.sort_values(["model", "packing", "rate", "quantity", "law", "method", "level"]),
          rect=(0, 0.035 * legend_rows, 1, 1))
    return ("Each backend's steady mean over its contact law's dt -> 0 limit, at every level of the answer ladder "
            "(95% CI over seeds), with the joint fit's curve; dotted: the paper's dt; shaded: ±1%. The error at "
            "the paper's dt is the curve's value at dt / dt0 = 1 (the answer table gives it with its CI).")


FIGURES = {"fig05": fig05, "fig06": fig06, "fig07": fig07, "fig08": fig08, "fig09": fig09, "fig10": fig10,
           "fig11": fig11, "fig12": fig12, "fig13": fig13, "profiles": profiles,
           "invariance": invariance}
CAPTIONS = {
    "fig05": "Fig. 5: stresses against strain (packing 0.5, 10/s)",
    "fig06": "Fig. 6: shear stress against shear rate (Model A)",
    "fig07": "Fig. 7: Bagnold coefficient against packing (Model A)",
    "fig08": "Fig. 8: tau_R / tau against packing (Model A)",
    "fig09": "Fig. 9: Bagnold coefficient against packing (Model B)",
    "fig10": "Fig. 10: tau_R / tau against packing (Model B)",
    "fig11": "Fig. 11: shear stress against shear rate with the Bagnold limit (Model B)",
    "fig12": "Fig. 12: flow below and above the limit (Model B)",
    "fig13": "Fig. 13: shear stress at high shear rates (Model B)",
    "profiles": "Profiles across the gap (packing and velocity; the clustering behind Figs. 11-12)",
    "invariance": "Rate invariance in strain: tau / gammadot^2 and clustering per strain window (verdict 10)",
}
