"""What the bench and the stress test share: one trial run of a backend at
any dt, the stability criterion applied to its samples, and the workspace
(profile check, output folder, scratch folder).

**Stability criterion** (``judge``, on top of the run guards): every sample
finite; kinetic energy never above ``ENERGY_GROWTH_FACTOR`` times (initial
energy + work put in), checked from the samples of every backend alike (the
engines have no in-run guard); at most ``UNCONVERGED_MAX`` of the steps
unconverged (only an iterative solver has any: its iteration diverging is
its instability).
"""
from __future__ import annotations

import re
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from baselines.backend import Backend
from baselines.common import EngineError
from baselines.engine import kinetic0
from dgem import config
from dgem.run import RunFailed

UNCONVERGED_MAX = 0.01


def run_method(scene, backend: Backend, folder: Path, *, dt: float | None = None, force: bool = True):
    """Run any backend at any dt (stability estimate not enforced): the
    result, or None and why it failed (the run guards or the engine)."""
    try:
        return backend.run(scene, folder, dt=dt, allow_unstable_dt=True, force=force), ""
    except RunFailed as e:
        return None, e.reason
    except EngineError as e:  # the folder is named in the message: keep the reason only
        return None, re.sub(r"\s*\(log kept in [^)]*\)|; log kept in [^)]*", "", str(e))[:100]


def judge(res, scene) -> tuple[bool, str]:
    """The stability criterion applied to a finished run's samples (the
    part of it that the run guards do not already apply)."""
    s = res.series
    finite = np.isfinite(s[["tau", "ke_trans", "ke_rot"]].to_numpy(dtype=float)).all()
    if not finite:
        return False, "non-finite samples"
    k0 = float(res.meta.get("ke0") or kinetic0(scene))
    ke = (s.ke_trans + s.ke_rot).to_numpy(dtype=float)
    bound = config.ENERGY_GROWTH_FACTOR * (k0 + np.maximum(s.work.to_numpy(dtype=float), 0.0))
    if np.any(ke > bound):
        return False, "kinetic energy grew beyond the energy put in"
    frac = float(s["unconverged"].sum()) / max(int(res.meta["steps"]), 1)
    if frac > UNCONVERGED_MAX:
        return False, f"{frac:.1%} of steps unconverged"
    return True, ""


@contextmanager
def workspace(out: str | Path, profile: str, plans: dict, kind: str):
    """The profile's plan (unknown profile: ValueError before any work), the
    output folder (created) and a scratch folder removed afterwards."""
    if profile not in plans:
        raise ValueError(f"profile = {profile!r}: unknown {kind} profile (allowed: {', '.join(plans)})")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f"dgem-{kind}-"))
    try:
        yield plans[profile], out, work
    finally:
        shutil.rmtree(work, ignore_errors=True)
