"""Run driver: validate, set up, step (compiled), sample, write outputs.

Outputs in the run folder (all written atomically):

* ``series.csv``: one row per sample, columns ``observables.SERIES_COLUMNS``;
* ``initial_state.csv``, ``final_state.csv``: one row per disc
  (id, x, y, vx, vy, omega, d, m, boundary, wall);
* ``trajectory.npz`` when the scene asks for "trajectory";
* ``meta.json``: scene, method, dt, tolerance, versions, steps, particles,
  ``wall_s`` (stepping loop only), ``setup_s`` (compilation and set-up), status.

Faults: a run that goes unstable stops with :class:`RunFailed` naming the
step; it writes the samples so far, ``last_good_state.csv`` (the state at the
end of the last complete sample) and a meta.json with status "unstable".
Long runs checkpoint (``checkpoint.npz``) so that an interrupted run resumes
where it stopped; a finished run with the same key is not recomputed.
"""
from __future__ import annotations

import hashlib
import json
import math
import platform
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from . import __version__, config, source_hash
from .contact import law_id, law_params
from .forces import N_SUMS
from .integrators import METHOD_IDS
from .io import atomic_write_csv, atomic_write_json, atomic_write_npz
from .loop import GROW, SEPARATED, STATUS_TEXT, _advance, _init
from .observables import N_ACC, N_LED, SERIES_COLUMNS, _ledger_start, native_raw, series_row
from .scene import Scene, particle_params
from .stability import dt_limit, omega_max
from .state import State, grow_pairs, make_pairs, make_state, make_work


class RunError(ValueError):
    """Invalid run arguments (method, dt, tolerance); raised before any work."""


class RunFailed(RuntimeError):
    """The run went unstable; outputs up to the last good sample were written."""

    def __init__(self, message: str, *, step: int, reason: str, out: Path):
        super().__init__(message)
        self.step = step
        self.reason = reason
        self.out = out


@dataclass
class RunResult:
    out: Path
    status: str
    series: pd.DataFrame
    meta: dict[str, Any]


@dataclass(frozen=True)
class RunConfig:
    """Resolved, validated run arguments."""

    method: str
    dt: float
    tol: float
    max_iter: int
    dt_limit: float
    omega_max: float
    allow_unstable_dt: bool


def resolve(scene: Scene, method: str, *, dt: float | None = None, tol: float | None = None,
            max_iter: int | None = None, allow_unstable_dt: bool = False) -> RunConfig:
    """Validate the run arguments against the scene; raise :class:`RunError`."""
    allowed = (*METHOD_IDS, *config.ENGINES)
    if method not in allowed:
        raise RunError(f"method = {method!r}: unknown method (allowed: {', '.join(allowed)})")
    dt = scene.run.dt if dt is None else dt
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise RunError(f"dt = {dt!r}: must be a finite number > 0 (s)")
    tol = config.DGEM_TOL if tol is None else tol
    if not (math.isfinite(tol) and 0.0 < tol < 1.0):
        raise RunError(f"tol = {tol!r}: must be in (0, 1)")
    max_iter = config.DGEM_MAX_ITER if max_iter is None else max_iter
    if not (isinstance(max_iter, (int, np.integer)) and max_iter >= 1):
        raise RunError(f"max_iter = {max_iter!r}: must be an integer >= 1")
    lim = dt_limit(scene, method)
    if dt > lim and not allow_unstable_dt:
        raise RunError(
            f"dt = {dt:g} s: above the {method} stability estimate {lim:.4g} s "
            f"({config.STABILITY_FACTOR[method]:.4g} / omega_max, omega_max = {omega_max(scene):.4g} rad/s of the "
            "stiffest contact); allowed range is (0, {:.4g}] s, or pass --allow-unstable-dt".format(lim))
    if scene.duration < dt:
        raise RunError(f"run length {scene.duration:g} s: shorter than one step (dt = {dt:g} s)")
    return RunConfig(method, float(dt), float(tol), int(max_iter), float(lim), float(omega_max(scene)),
                     bool(allow_unstable_dt))


def run_key(scene: Scene, rc: RunConfig) -> str:
    """Hash of everything that determines a run's result: the scene, method,
    dt, DGEM tolerance and iteration limit, and the code (source hash)."""
    h = hashlib.sha256()
    h.update(scene.to_toml().encode())
    tol = rc.tol if rc.method == "dgem" else 0.0
    it = rc.max_iter if rc.method == "dgem" else 0
    h.update(json.dumps([rc.method, repr(rc.dt), repr(tol), it, __version__, source_hash()]).encode())
    return h.hexdigest()[:20]


def cached(out: Path, key: str) -> RunResult | None:
    """The finished run in ``out`` if it has this key, else None."""
    try:
        old = json.loads((Path(out) / "meta.json").read_text())
        if old.get("key") == key and old.get("status") in ("completed", "separated") and (Path(out) / "series.csv").exists():
            return RunResult(Path(out), old["status"], read_series(Path(out) / "series.csv"), old)
    except (OSError, ValueError):
        pass
    return None


def base_meta(scene: Scene, rc: RunConfig, key: str) -> dict[str, Any]:
    """The meta.json fields every backend writes."""
    law = config.ENGINES.get(rc.method, scene.law)
    return {
        "key": key, "scene": scene.to_dict(), "scene_name": scene.name, "method": rc.method, "law": law,
        "scene_law": scene.law, "dt": rc.dt, "tol": rc.tol if rc.method == "dgem" else None,
        "max_iter": rc.max_iter if rc.method == "dgem" else None,
        "dt_limit": rc.dt_limit, "omega_max": rc.omega_max, "allow_unstable_dt": rc.allow_unstable_dt,
        "versions": versions(), "particles": int(scene.particles.n), "interior": int(scene.n_interior),
        "boundary": int(scene.n_boundary), "packing": scene.packing if scene.n_boundary else None,
        "region_area": scene.region_area,
    }


def write_trajectory(out: Path, frames: np.ndarray, t: np.ndarray) -> None:
    """trajectory.npz from frames (S, 5, N) of x, y, vx, vy, omega at times t (S,)."""
    atomic_write_npz(Path(out) / "trajectory.npz", x=frames[:, 0], y=frames[:, 1], vx=frames[:, 2],
                     vy=frames[:, 3], omega=frames[:, 4], t=np.asarray(t, dtype=np.float64))


def versions() -> dict[str, str]:
    import numba

    return {"dgem": __version__, "python": platform.python_version(), "numpy": np.__version__,
            "numba": numba.__version__, "pandas": pd.__version__}


def state_frame(scene: Scene, st: State) -> pd.DataFrame:
    """One row per disc: id, x (wrapped into [0, L)), y, vx, vy, omega, d, m, boundary, wall."""
    L = scene.domain.length
    x = np.mod(st.x, L) if L > 0 else st.x.copy()
    return pd.DataFrame({"id": np.arange(len(x)), "x": x, "y": st.y, "vx": st.vx, "vy": st.vy, "omega": st.w,
                         "d": 2.0 * st.r, "m": st.m, "boundary": (st.kind != 0).astype(int), "wall": st.kind})


def _copy_state(st: State) -> State:
    return State(*(a.copy() for a in st))


class _Runner:
    """Owns the arrays of one run; the stepping itself is compiled."""

    def __init__(self, scene: Scene, rc: RunConfig):
        self.scene = scene
        self.rc = rc
        self.method_id = METHOD_IDS[rc.method]
        self.law = law_id(scene.law)
        self.prm = law_params(scene.material)
        n = scene.particles.n
        self.st = make_state(scene)
        self.nb = make_pairs(n)
        self.wk = make_work(n, self.nb.i.shape[0])
        self.sums = np.zeros(N_SUMS)
        self.acc = np.zeros(N_ACC)
        self.led = np.zeros(N_LED)
        pp = particle_params(scene)
        self.skin = config.SKIN_FRACTION * float(2.0 * pp["r"].min())
        self.L = float(scene.domain.length)
        self.reynolds = "reynolds" in scene.observables
        self.step = 0

    def grow(self, capacity: int) -> None:
        self.nb = grow_pairs(self.nb, capacity)
        self.wk = make_work(len(self.st.x), capacity)

    def init(self) -> None:
        while True:
            code = _init(self.method_id, self.st, self.nb, self.wk, self.law, self.prm, self.rc.dt, self.L,
                         self.skin, self.sums)
            if code == 0:
                break
            self.nb = make_pairs(len(self.st.x), int(config.NEIGHBOUR_GROWTH * self.nb.i.shape[0]))
            self.wk = make_work(len(self.st.x), self.nb.i.shape[0])
        if self.nb.n[0] > config.NEIGHBOUR_FILL * self.nb.i.shape[0]:
            self.grow(int(config.NEIGHBOUR_GROWTH * self.nb.i.shape[0]))
        _ledger_start(self.st, self.sums, self.led)

    def advance(self, nsteps: int) -> tuple[int, int]:
        rc = self.rc
        return _advance(self.method_id, self.st, self.nb, self.wk, self.law, self.prm, rc.dt, self.L, self.skin,
                        rc.tol, rc.max_iter, self.step, nsteps, float(self.scene.boundary.rate), self.reynolds,
                        bool(self.scene.run.stop_at_separation), config.MAX_OVERLAP_FRACTION,
                        config.ENERGY_GROWTH_FACTOR, config.NEIGHBOUR_FILL, self.sums, self.acc, self.led)

    # ---- checkpoint --------------------------------------------------------
    def save(self, path: Path, key: str, rows: list, traj: list, traj_t: list, wall_s: float) -> None:
        k = int(self.nb.n[0])
        arrays = {f"st_{f}": getattr(self.st, f) for f in State._fields}
        arrays.update({f"nb_{f}": getattr(self.nb, f)[:k] for f in ("i", "j", "off", "hist", "touch")})
        arrays.update(nb_xref=self.nb.xref, nb_yref=self.nb.yref, nb_nbuild=self.nb.nbuild,
                      nb_cap=np.array([self.nb.i.shape[0]]), led=self.led, sums=self.sums,
                      step=np.array([self.step]), rows=np.array(rows, dtype=np.float64).reshape(-1, len(SERIES_COLUMNS)),
                      wall_s=np.array([wall_s]), key=np.array([key]))
        if traj:
            arrays["traj"] = np.stack(traj)
            arrays["traj_t"] = np.array(traj_t)
        atomic_write_npz(path, **arrays)

    def load(self, path: Path, key: str):
        try:
            z = np.load(path, allow_pickle=False)
            if str(z["key"][0]) != key:
                return None
            st = State(*(z[f"st_{f}"].copy() for f in State._fields))
            nb = make_pairs(len(st.x), int(z["nb_cap"][0]))
            k = len(z["nb_i"])
            for f in ("i", "j", "off", "hist", "touch"):
                getattr(nb, f)[:k] = z[f"nb_{f}"]
            nb.n[0] = k
            nb.xref[:] = z["nb_xref"]
            nb.yref[:] = z["nb_yref"]
            nb.nbuild[:] = z["nb_nbuild"]
            self.st, self.nb = st, nb
            self.wk = make_work(len(st.x), nb.i.shape[0])
            self.led[:] = z["led"]
            self.sums[:] = z["sums"]
            self.step = int(z["step"][0])
            rows = [list(r) for r in z["rows"]]
            traj = list(z["traj"]) if "traj" in z.files else []
            traj_t = list(z["traj_t"]) if "traj_t" in z.files else []
            return rows, traj, traj_t, float(z["wall_s"][0])
        except (OSError, KeyError, ValueError):
            return None  # a damaged checkpoint is ignored, never used


def _snapshot(scene: Scene, st: State) -> np.ndarray:
    L = scene.domain.length
    x = np.mod(st.x, L) if L > 0 else st.x
    return np.stack([x, st.y, st.vx, st.vy, st.w])


def run(scene: Scene, method: str, out: str | Path, *, dt: float | None = None, tol: float | None = None,
        max_iter: int | None = None, allow_unstable_dt: bool = False, progress: bool = True,
        resume: bool = True, force: bool = False) -> RunResult:
    """Run ``scene`` with a native method and write the run folder ``out``.

    Parameters
    ----------
    method : "dgem" or "verlet".
    dt : time step (s); default the scene's ``run.dt``.
    tol, max_iter : DGEM iteration tolerance and limit (config defaults).
    allow_unstable_dt : run even above the stability estimate (stability study).
    resume : continue from a matching checkpoint in ``out``.
    force : recompute even if ``out`` holds a finished run with the same key.
    """
    rc = resolve(scene, method, dt=dt, tol=tol, max_iter=max_iter, allow_unstable_dt=allow_unstable_dt)
    if rc.method not in METHOD_IDS:
        raise RunError(f"method = {method!r}: not a native method (run engines through baselines.engine.run)")
    out = Path(out)
    key = run_key(scene, rc)
    if not force and (done := cached(out, key)) is not None:
        return done
    out.mkdir(parents=True, exist_ok=True)
    t_setup = time.perf_counter()
    R = _Runner(scene, rc)
    R.init()
    atomic_write_csv(out / "initial_state.csv", state_frame(scene, R.st))
    total = int(round(scene.duration / rc.dt))
    per_sample = max(1, int(round(scene.sample_interval / rc.dt)))
    rows: list[list[float]] = []
    traj: list[np.ndarray] = []
    traj_t: list[float] = []
    want_traj = "trajectory" in scene.observables
    wall_s = 0.0
    ckpt = out / "checkpoint.npz"
    resumed = False
    if resume and ckpt.exists():
        got = R.load(ckpt, key)
        if got is not None:
            rows, traj, traj_t, wall_s = got
            resumed = True
    if want_traj and not traj:
        traj.append(_snapshot(scene, R.st))
        traj_t.append(0.0)
    R.advance(0)  # compile before timing the loop
    setup_s = time.perf_counter() - t_setup
    good = _copy_state(R.st)
    status = "completed"
    failure = None
    last_ckpt = time.perf_counter()
    bar = _progress(total, R.step, progress)
    cols = SERIES_COLUMNS
    at_boundary = True  # the arrays match ``rows`` (a checkpoint may be taken)
    try:
        while R.step < total:
            n = min(per_sample, total - R.step)
            R.acc[:] = 0.0
            done = 0
            at_boundary = False
            while done < n:
                t0 = time.perf_counter()
                code, k = R.advance(n - done)
                wall_s += time.perf_counter() - t0
                R.step += k
                done += k
                if code == GROW:
                    R.grow(int(config.NEIGHBOUR_GROWTH * R.nb.i.shape[0]))
                elif code == SEPARATED:
                    status = "separated"
                    break
                elif code != 0:
                    failure = {"step": R.step + 1, "t": (R.step + 1) * rc.dt, "code": int(code),
                               "reason": STATUS_TEXT.get(code, f"status {code}")}
                    break
            if failure:
                break
            row = series_row(native_raw(R.acc, R.led, R.st), step=R.step, dt=rc.dt, rate=scene.boundary.rate,
                             height=scene.boundary.height, area=scene.region_area, n_interior=scene.n_interior)
            rows.append([row[c] for c in cols])
            if want_traj and (len(rows) % scene.run.trajectory_every == 0 or status == "separated"):
                traj.append(_snapshot(scene, R.st))
                traj_t.append(R.step * rc.dt)
            good = _copy_state(R.st)
            at_boundary = True
            if bar is not None:
                bar.update(done)
            if status == "separated":
                break
            if time.perf_counter() - last_ckpt > config.CHECKPOINT_EVERY_S:
                R.save(ckpt, key, rows, traj, traj_t, wall_s)
                last_ckpt = time.perf_counter()
    except KeyboardInterrupt:
        # keep the last consistent point: now if at a sample boundary, else
        # the last periodic checkpoint stands
        if at_boundary:
            R.save(ckpt, key, rows, traj, traj_t, wall_s)
        raise
    finally:
        if bar is not None:
            bar.close()
    series = series_frame(rows, scene)
    atomic_write_csv(out / "series.csv", series)
    if want_traj:
        write_trajectory(out, np.stack(traj), np.array(traj_t))
    meta = base_meta(scene, rc, key) | {
        "steps": int(R.step), "steps_requested": total, "steps_per_sample": per_sample, "samples": len(series),
        "wall_s": wall_s, "setup_s": setup_s, "resumed": resumed,
        "neighbour_rebuilds": int(R.nb.nbuild[0]), "pair_capacity": int(R.nb.i.shape[0]),
        "unconverged_steps": int(series["unconverged"].sum()) if len(series) else 0,
        "iterations_mean": float((series["iterations_mean"] * 1.0).mean()) if len(series) else None,
        "status": "unstable" if failure else status, "failure": failure,
    }
    if failure:
        atomic_write_csv(out / "last_good_state.csv", state_frame(scene, good))
        meta["last_good_t"] = float(series["t"].iloc[-1]) if len(series) else 0.0
        atomic_write_json(out / "meta.json", meta)
        raise RunFailed(
            f"run unstable at step {failure['step']} (t = {failure['t']:.6g} s): {failure['reason']}; "
            f"wrote {len(series)} samples and last_good_state.csv (t = {meta['last_good_t']:.6g} s) to {out}",
            step=failure["step"], reason=failure["reason"], out=out)
    atomic_write_csv(out / "final_state.csv", state_frame(scene, R.st))
    atomic_write_json(out / "meta.json", meta)
    if ckpt.exists():
        ckpt.unlink()
    return RunResult(out, meta["status"], series, meta)


def read_series(path: str | Path) -> pd.DataFrame:
    """Read a series.csv with the dtypes it was written with (step int64, rest float64)."""
    df = pd.read_csv(path)
    return df.astype({c: (np.int64 if c == "step" else np.float64) for c in df.columns})


def series_frame(rows: list, scene: Scene) -> pd.DataFrame:
    """The series table from rows of ``series_row`` values, with the columns of
    observables the scene did not ask for blanked (NaN)."""
    df = pd.DataFrame(np.array(rows, dtype=np.float64).reshape(-1, len(SERIES_COLUMNS)), columns=list(SERIES_COLUMNS))
    df["step"] = df["step"].astype(np.int64)
    blank = {"stress": ("tau", "sigma_yy"), "kinetic": ("ke_density_trans", "ke_density_rot"),
             "coordination": ("coordination",), "reynolds": ("tau_R", "tau_R_total")}
    for obs, cols in blank.items():
        if obs not in scene.observables:
            for c in cols:
                df[c] = np.nan
    return df


def _progress(total: int, start: int, enabled: bool):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=start, unit="step", unit_scale=True, delay=config.PROGRESS_DELAY_S,
                leave=False, dynamic_ncols=True)
