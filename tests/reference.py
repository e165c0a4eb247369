"""Plain-NumPy reference implementations that the compiled kernels must match.

Written independently of the kernels: full 3D vector algebra (np.cross) for
the engine laws, brute-force all-pairs search, and straightforward loops for
one integrator step.  Slow, obvious, and only for the tests.
"""
from __future__ import annotations

import numpy as np

Z = np.array([0.0, 0.0, 1.0])


def _v3(x, y):
    return np.array([x, y, 0.0])


def pairs_bruteforce(x, y, r, kind, L, skin):
    """All (i, j, off) with i < j, not both boundary, |d| < r_i + r_j + skin."""
    out = []
    n = len(x)
    for i in range(n):
        for j in range(i + 1, n):
            if kind[i] != 0 and kind[j] != 0:
                continue
            best = None
            for s in ((-1, 0, 1) if L > 0 else (0,)):
                off = s * L
                d = np.hypot(x[i] - x[j] - off, y[i] - y[j])
                if d < r[i] + r[j] + skin:
                    best = off
            if best is not None:
                out.append((i, j, best))
    return out


def pairs_bruteforce_np(x, y, r, kind, L, skin):
    """:func:`pairs_bruteforce` vectorised over j (for thousands of discs)."""
    out = []
    n = len(x)
    for i in range(n - 1):
        j = np.arange(i + 1, n)
        j = j[~((kind[i] != 0) & (kind[j] != 0))]
        best = np.full(len(j), np.nan)
        for s in ((-1, 0, 1) if L > 0 else (0,)):
            d = np.hypot(x[i] - x[j] - s * L, y[i] - y[j])
            best = np.where(d < r[i] + r[j] + skin, s * L, best)
        hit = ~np.isnan(best)
        out += [(i, int(a), float(o)) for a, o in zip(j[hit], best[hit])]
    return out


def law_ref(name, law_params, n2, delta, ri, rj, vr2, wi, wj, br2, bwi, bwj, dt, h, update=True, d2=None):
    """One contact, returns dict with force on i (3-vector), torques, history, energies."""
    kn, kt, cn, ct, mu = law_params
    n = _v3(*n2)
    vr = _v3(*vr2)
    br = _v3(*br2)
    vn = vr @ n
    if name == "kishino":
        t = np.cross(Z, n)  # (-ny, nx)
        pn = kn * delta
        vt = vr @ t - (ri * wi + rj * wj)
        p_old = h[0]
        p = p_old + (kt * dt * (br @ t - (ri * bwi + rj * bwj)) if update else 0.0)
        cap = mu * pn
        ddf = 0.0
        if abs(p) > cap:
            pc = np.sign(p) * cap
            ddf = 0.5 * (p_old + pc) * (p - pc) / kt
            p = pc
        ft = -(p + ct * vt)
        F = (pn - cn * vn) * n + ft * t
        # torque = lever (from the centre to the contact point) x force
        ti = np.cross(-ri * n, ft * t)[2]
        tj = np.cross(rj * n, -ft * t)[2]
        return dict(F=F, ti=ti, tj=tj, h=np.array([p, 0.0]),
                    U=0.5 * kn * delta**2 + 0.5 * p * p / kt, Pv=cn * vn**2 + ct * vt**2, dDf=ddf)
    if name == "lammps":
        fn = kn * delta - cn * vn
        fscrit = mu * abs(fn)
        vt = vr - vn * n
        vtr = vt - np.cross((ri * wi + rj * wj) * Z, n)
        hh = _v3(*h)
        if update:
            rsht = hh @ n
            if abs(rsht) * kt > 1e-10 * fscrit:
                mag = np.linalg.norm(hh)
                hh = hh - rsht * n
                pm = np.linalg.norm(hh)
                hh = hh * (mag / pm if pm > 0 else 0.0)
            hp = hh.copy()
            bt = br - (br @ n) * n
            hh = hh + dt * (bt - np.cross((ri * bwi + rj * bwj) * Z, n))
        else:
            hp = hh.copy()
        fd = -ct * vtr
        fs = -kt * hh + fd
        ddf = 0.0
        pv = cn * vn**2 + ct * vtr @ vtr
        if np.linalg.norm(fs) > fscrit:
            if np.linalg.norm(hh) != 0:
                fs = fs * (fscrit * (1.0 / np.linalg.norm(fs)))
                nh = -(fs - fd) / kt
                ddf = 0.5 * kt * (hp + nh) @ (hh - nh)
                hh = nh
            else:
                fs = np.zeros(3)
                pv = cn * vn**2
        F = fn * n + fs
        ti = (-(ri - delta / 2) * np.cross(n, fs))[2]
        tj = (-(rj - delta / 2) * np.cross(n, fs))[2]
        return dict(F=F, ti=ti, tj=tj, h=hh[:2], U=0.5 * kn * delta**2 + 0.5 * kt * hh @ hh, Pv=pv, dDf=ddf)
    if name in ("liggghts", "liggghts-fresh"):
        ci, cj = ri - delta / 2, rj - delta / 2
        fn = kn * delta - cn * vn
        vt = vr - vn * n
        # LIGGGHTS: the separation vector times (c_i w_i + c_j w_j) / r
        d = _v3(*(d2 if d2 is not None else n2 * (ri + rj - delta)))
        rinv = 1.0 / np.linalg.norm(d)
        vtr = vt + np.cross(d, (ci * wi + cj * wj) * rinv * Z)
        s0 = _v3(*h)
        s = s0.copy()
        if update:
            bt = br - (br @ n) * n
            s = s + dt * (bt + np.cross(d, (ci * bwi + cj * bwj) * rinv * Z))
            s = s - (s @ n) * n
        fts = -kt * s
        ddf = 0.0
        if np.linalg.norm(fts) > mu * abs(fn):
            ft = fts * mu * abs(fn) / np.linalg.norm(fts)
            ns = -ft / kt
            ddf = 0.5 * kt * (s0 + ns) @ (s - ns)
            s = ns
            pv = cn * vn**2
        else:
            ft = fts - ct * vtr
            pv = cn * vn**2 + ct * vtr @ vtr
        F = fn * n + ft
        ti = (-ci * np.cross(n, ft))[2]
        tj = (-cj * np.cross(n, ft))[2]
        return dict(F=F, ti=ti, tj=tj, h=s[:2], U=0.5 * kn * delta**2 + 0.5 * kt * s @ s, Pv=pv, dDf=ddf)
    raise ValueError(name)


def pair_forces_ref(name, law_params, x, y, r, kind, v, w, b, bw, dt, pairs, hist, touch, update=True):
    """Forces (N, 2), torques (N,), new history {pair: h}, touch, and sums."""
    n = len(x)
    F = np.zeros((n, 2))
    T = np.zeros(n)
    newh, newt = {}, {}
    tot = dict(U=0.0, Pv=0.0, dDf=0.0, nc=0, fu=np.zeros(2), fl=np.zeros(2), pb=0.0, vxy=0.0)
    for k, (i, j, off) in enumerate(pairs):
        d = np.array([x[i] - x[j] - off, y[i] - y[j]])
        dist = np.linalg.norm(d)
        if dist >= r[i] + r[j]:
            if touch[k] and update:
                h = hist[k]
                tot["dDf"] += 0.5 * h[0] ** 2 / law_params[1] if name == "kishino" else 0.5 * law_params[1] * h @ h
            newt[k] = 0
            # liggghts keeps a stale history, unless the last rebuild found the pair apart
            newh[k] = hist[k].copy() if name == "liggghts" and touch[k] != 2 else np.zeros(2)
            continue
        h = hist[k] if (touch[k] or name == "liggghts") else np.zeros(2)
        c = law_ref(name, law_params, d / dist, r[i] + r[j] - dist, r[i], r[j], v[i] - v[j], w[i], w[j],
                    b[i] - b[j], bw[i], bw[j], dt, h, update, d2=d)
        F[i] += c["F"][:2]
        F[j] -= c["F"][:2]
        T[i] += c["ti"]
        T[j] += c["tj"]
        newh[k] = c["h"]
        newt[k] = 1
        for key in ("U", "Pv", "dDf"):
            tot[key] += c[key]
        tot["nc"] += 1
        tot["vxy"] += d[1] * c["F"][0]  # (y_i - y_j) f_x on i: the contact virial
        for a, bb, sign in ((i, j, 1.0), (j, i, -1.0)):
            if kind[a] == 0 and kind[bb] != 0:
                f = sign * c["F"][:2]
                tot["fu" if kind[bb] > 0 else "fl"] += f
                tot["pb"] += f @ v[bb]
    return F, T, newh, newt, tot


def network_stiffness_ref(x, y, r, kind, L, kn, kt):
    """Dense stiffness (3M, 3M) of the contact network over the M interior
    discs' (x..., y..., theta...), assembled pair by pair from B vectors:
    normal kn b_n b_n^T (b_n = (n, -n)), geometric -(kn delta / d) b_t b_t^T
    (b_t = (t, -t): 1 - n n^T = t t^T in 2D) and tangential kt b_s b_s^T
    (b_s = (t, -t, -r_i, -r_j)); rows fixed."""
    inner = np.flatnonzero(np.asarray(kind) == 0)
    col = {int(q): c for c, q in enumerate(inner)}
    m = len(inner)
    K = np.zeros((3 * m, 3 * m))
    n = len(x)
    for i in range(n):
        for j in range(i + 1, n):
            if kind[i] != 0 and kind[j] != 0:
                continue
            for shift in ((-L, 0.0, L) if L > 0 else (0.0,)):
                d = np.array([x[i] - x[j] - shift, y[i] - y[j]])
                dist = np.linalg.norm(d)
                delta = r[i] + r[j] - dist
                if delta <= 0:
                    continue
                nv = d / dist
                tv = np.array([-nv[1], nv[0]])
                b = {"n": np.zeros(3 * m), "t": np.zeros(3 * m), "s": np.zeros(3 * m)}
                for q, sign, rad in ((i, 1.0, r[i]), (j, -1.0, r[j])):
                    if q not in col:
                        continue
                    c = col[q]
                    b["n"][[c, m + c]] += sign * nv
                    b["t"][[c, m + c]] += sign * tv
                    b["s"][[c, m + c]] += sign * tv
                    b["s"][2 * m + c] -= rad
                K += kn * np.outer(b["n"], b["n"]) - kn * delta / dist * np.outer(b["t"], b["t"])
                K += kt * np.outer(b["s"], b["s"])
    return K


def step_matrix_ref(tan, tk, pi, pj, kind, r, m, inertia, ca, kscale):
    """Dense Newton step matrix (3N, 3N) over every disc's (x, y, r theta),
    interleaved per disc: ``diag(m, m, I / r^2) ca + kscale K``, rows of the
    boundary discs the identity, with K assembled contact by contact from B
    vectors (b_n = (n, -n), b_t = (t, -t), b_s = b_t less the arc levers
    si, sj, c = the torque levers ti, tj on the arcs, g = the levers' change
    li, lj on the arcs):
    ``K = knn b_n b_n^T + (ft/d) b_n b_t^T - (fn/d) b_t b_t^T
    + (b_t - c)(ktt b_s + ktn b_n)^T - g b_n^T``."""
    n = len(r)
    free = np.asarray(kind) == 0
    S = np.zeros((3 * n, 3 * n))
    for q in range(n):
        if free[q]:
            S[3 * q, 3 * q] = S[3 * q + 1, 3 * q + 1] = m[q] * ca
            S[3 * q + 2, 3 * q + 2] = inertia[q] / r[q] ** 2 * ca
        else:
            S[3 * q:3 * q + 3, 3 * q:3 * q + 3] = np.eye(3)
    K = np.zeros_like(S)
    for c in range(len(tk)):
        t = tan[c]
        i, j = pi[tk[c]], pj[tk[c]]
        nv = np.array([t["nx"], t["ny"]])
        tv = np.array([-nv[1], nv[0]])
        bn, bt, bs, lev, g = (np.zeros(3 * n) for _ in range(5))
        for q, sign, s_arc, t_arc, l_arc in ((i, 1.0, t["si"], t["ti"], t["li"]),
                                             (j, -1.0, t["sj"], t["tj"], t["lj"])):
            if not free[q]:
                continue
            bn[3 * q:3 * q + 2] = sign * nv
            bt[3 * q:3 * q + 2] = sign * tv
            bs[3 * q:3 * q + 2] = sign * tv
            bs[3 * q + 2] = -s_arc
            lev[3 * q + 2] = t_arc
            g[3 * q + 2] = l_arc
        K += t["knn"] * np.outer(bn, bn) + t["ftd"] * np.outer(bn, bt) - t["fnd"] * np.outer(bt, bt)
        K += np.outer(bt - lev, t["ktt"] * bs + t["ktn"] * bn) - np.outer(g, bn)
    return S + kscale * K


def step_product_ref(tan, tk, pi, pj, kind, r, m, inertia, ca, kscale, v):
    """``S v`` for the step matrix of :func:`step_matrix_ref`, assembled row
    by row on the six unknowns of each contact's two discs (for cells too
    large for the dense matrix)."""
    free = np.asarray(kind) == 0
    n = len(r)
    diag = np.ones(3 * n)
    diag[0::3] = np.where(free, m * ca, 1.0)
    diag[1::3] = np.where(free, m * ca, 1.0)
    diag[2::3] = np.where(free, inertia / np.asarray(r) ** 2 * ca, 1.0)
    out = diag * v
    for c in range(len(tk)):
        t = tan[c]
        i, j = pi[tk[c]], pj[tk[c]]
        idx = np.r_[3 * i:3 * i + 3, 3 * j:3 * j + 3]
        nv = np.array([t["nx"], t["ny"]])
        tv = np.array([-nv[1], nv[0]])
        bn, bt, bs, lev, g = (np.zeros(6) for _ in range(5))
        for side, (q, sign, s_arc, t_arc, l_arc) in enumerate(((i, 1.0, t["si"], t["ti"], t["li"]),
                                                               (j, -1.0, t["sj"], t["tj"], t["lj"]))):
            if not free[q]:
                continue
            o = 3 * side
            bn[o:o + 2] = sign * nv
            bt[o:o + 2] = sign * tv
            bs[o:o + 2] = sign * tv
            bs[o + 2] = -s_arc
            lev[o + 2] = t_arc
            g[o + 2] = l_arc
        local = v[idx]
        kv = (t["knn"] * bn * (bn @ local) + t["ftd"] * bn * (bt @ local) - t["fnd"] * bt * (bt @ local)
              + (bt - lev) * ((t["ktt"] * bs + t["ktn"] * bn) @ local) - g * (bn @ local))
        rows_free = np.repeat([free[i], free[j]], 3)
        out[idx] += kscale * np.where(rows_free, kv, 0.0)
    return out


def newmark_trial_ref(x0, y0, vx0, vy0, w0, ax0, ay0, aw0, dx, dy, dth, kind, dt, beta, gamma):
    """The Newton step's trial state (newton._trial_state), vectorised:
    positions X0 + dX, the Newmark accelerations and velocities of the free
    discs (rows keep theirs: None), and the increment velocities dX / dt."""
    ca, cv0, ca0 = 1.0 / (beta * dt * dt), 1.0 / (beta * dt), 0.5 / beta - 1.0
    free = np.asarray(kind) == 0
    a = [ca * d - cv0 * v - ca0 * a0 for d, v, a0 in ((dx, vx0, ax0), (dy, vy0, ay0), (dth, w0, aw0))]
    v = [v0 + dt * ((1.0 - gamma) * a0 + gamma * an) for v0, a0, an in ((vx0, ax0, a[0]), (vy0, ay0, a[1]),
                                                                         (w0, aw0, a[2]))]
    return {"x": x0 + dx, "y": y0 + dy, "free": free, "ax": a[0], "ay": a[1], "aw": a[2], "vx": v[0], "vy": v[1],
            "w": v[2], "bx": dx / dt, "by": dy / dt, "bw": dth / dt}


def newton_residual_ref(fx, fy, tq, f0x, f0y, f0t, ax, ay, aw, m, inertia, r, kind, x, y, dx, dy, dth, vx0, vy0, w0,
                        ax0, ay0, aw0, fscale, kdisc, tol, alpha, dt, beta, roundoff):
    """The Newton step's residual rows and stopping test (newton._residual),
    vectorised: R = (1 + alpha) F - alpha F0 - M A per row (x, y, torque / r;
    0 for the rows), every free disc within tol (fscale + |M A|) plus the
    round-off floor, and the largest residual, force scale and floor scale."""
    ca, cv0, ca0 = 1.0 / (beta * dt * dt), 1.0 / (beta * dt), 0.5 / beta - 1.0
    free = np.asarray(kind) == 0
    k = 1.0 + alpha
    res = np.zeros((len(r), 3))
    res[:, 0] = k * fx - alpha * f0x - m * ax
    res[:, 1] = k * fy - alpha * f0y - m * ay
    res[:, 2] = (k * tq - alpha * f0t - inertia * aw) / r
    res[~free] = 0.0
    worst = np.abs(res).max(axis=1)
    ki = m * (ca * np.maximum(abs(dx), abs(dy)) + cv0 * np.maximum(abs(vx0), abs(vy0))
              + ca0 * np.maximum(abs(ax0), abs(ay0)))
    kr = inertia / r * (ca * abs(dth) + cv0 * abs(w0) + ca0 * abs(aw0))
    kq = np.maximum(ki, kr)
    aq = np.maximum.reduce([m * abs(ax), m * abs(ay), inertia / r * abs(aw)])
    bound = tol * (fscale + aq) + roundoff * (kq + kdisc * (abs(x) + abs(y)))
    each = bool(np.all(worst[free] <= bound[free]))
    return res.ravel(), each, float(worst[free].max(initial=0.0)), float(fscale[free].max(initial=0.0)), \
        float(kq[free].max(initial=0.0))
