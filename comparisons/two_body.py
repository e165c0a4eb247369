"""Two-disc collisions: measured restitution and contact time vs the analytic
linear spring-dashpot values (docs/physics.md, two-disc collision).

Analytic (normal direction, effective mass ``m_eff = m1 m2 / (m1 + m2)``):
``w = sqrt(kn / m_eff)``, ``z = cn / (2 sqrt(kn m_eff))``,
``e = exp(-pi z / sqrt(1 - z^2))``, ``t_c = pi / (w sqrt(1 - z^2))``.
The contact ends when the overlap returns to zero (the dashpot may pull at the
end), which is what the ``kishino``, ``lammps`` and ``liggghts`` laws do.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from baselines.backend import Backend
from dgem.builders import two_discs
from dgem.runfolder import RunFolder
from dgem.scene import Scene, particle_params


@dataclass(frozen=True)
class Collision:
    restitution: float
    contact_time: float
    t_start: float
    t_end: float


def analytic(scene: Scene) -> Collision:
    """Analytic restitution and contact time of the scene's two discs."""
    m = particle_params(scene)["m"]
    meff = m[0] * m[1] / (m[0] + m[1])
    kn, cn = scene.material.kn, scene.material.cn
    w = math.sqrt(kn / meff)
    z = cn / (2.0 * math.sqrt(kn * meff))
    return Collision(math.exp(-math.pi * z / math.sqrt(1 - z * z)), math.pi / (w * math.sqrt(1 - z * z)),
                     math.nan, math.nan)


def _crossing(t, g, k):
    """Time where the gap g changes sign between samples k-1 and k (linear)."""
    return t[k - 1] + g[k - 1] / (g[k - 1] - g[k]) * (t[k] - t[k - 1])


def measure(out: str | Path) -> Collision:
    """Restitution and contact time of a finished two-disc run folder.

    Needs the "trajectory" observable sampled every step.  Contact start and
    end are where the signed gap ``|x0 - x1| - r0 - r1`` crosses zero, by
    linear interpolation between steps; the restitution is the ratio of the
    normal relative velocities after and before, the normal taken along the
    line of centres at the start and at the end of contact.
    """
    out = Path(out)
    run = RunFolder(out)
    z = run.trajectory()
    d = run.state("initial")["d"].to_numpy()
    t = z.t
    dx = z.x[:, 0] - z.x[:, 1]
    dy = z.y[:, 0] - z.y[:, 1]
    g = np.hypot(dx, dy) - 0.5 * (d[0] + d[1])
    inside = np.flatnonzero(g < 0)
    if inside.size == 0:
        raise ValueError(f"{out}: the discs never touched")
    k0 = int(inside[0])
    after = np.flatnonzero((np.arange(len(g)) > k0) & (g >= 0))
    if after.size == 0:
        raise ValueError(f"{out}: the discs never separated")
    k1 = int(after[0])
    ts, te = _crossing(t, g, k0), _crossing(t, g, k1)

    def vn(k):
        n = np.array([dx[k], dy[k]]) / math.hypot(dx[k], dy[k])
        v = np.array([z.vx[k, 0] - z.vx[k, 1], z.vy[k, 0] - z.vy[k, 1]])
        return float(v @ n)

    e = -vn(-1) / vn(0)
    return Collision(e, te - ts, ts, te)


def phase_errors(backend: Backend, dt: float, out: str | Path, *, material=None, phases: int = 12,
                 d: float = 0.006, speed: float = 1.0, allow_unstable_dt: bool = False) -> dict:
    """RMS relative errors of restitution and contact time of a head-on
    collision of two d-discs, over contacts started at ``phases`` evenly spread
    fractions of one step (the contact-end jump makes the error depend on that
    phase), and the backend's wall time per simulated second.

    ``backend``: any backend (its law and parameters apply).  Raises the
    run's own error when a run fails.
    """
    out = Path(out)
    de, dtc, wall, sim = [], [], 0.0, 0.0
    for k in range(phases):
        gap = 1e-3 + (k + 0.5) / phases * speed * dt / d
        scene = two_discs(d, d, speed, 0.0, dt=dt, material=material, gap=gap, law=backend.contact_law)
        if not backend.native:
            # engines run their whole duration (no stop at separation): keep it to a contact and a half
            scene = scene.replace(run={"duration": scene.duration / 10.0})
        folder = out / f"{backend.name}-{dt:.6g}-{k}"
        res = backend.run(scene, folder, allow_unstable_dt=allow_unstable_dt)
        got, want = measure(folder), analytic(scene)
        de.append(got.restitution / want.restitution - 1)
        dtc.append(got.contact_time / want.contact_time - 1)
        wall += float(res.meta["wall_s"])
        sim += float(res.meta["steps"]) * dt
    return {"e_restitution": float(np.sqrt(np.mean(np.square(de)))),
            "e_contact_time": float(np.sqrt(np.mean(np.square(dtc)))), "wall_per_sim_s": wall / sim}
