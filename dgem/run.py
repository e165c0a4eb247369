"""Run driver: validate, set up, step (compiled), sample, write the run folder.

The folder's files and their schema belong to :mod:`dgem.runfolder`; every
write goes through it (atomically, meta.json last).  Any solver, native or
engine, is described by a descriptor with ``name``, ``stability_factor``
and ``resolve_params`` (``integrators.Integrator``; the engines' in
``baselines``): :func:`resolve` and :func:`run_key` read only those, so the
key holds every parameter of the chosen solver.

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
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from . import __version__, config, source_hash
from .contact import LAWS
from .integrators import INTEGRATORS, ParamError, _init
from .loop import GROW, SEPARATED, STATUS_TEXT, _advance
from .observables import ACCUMULATOR, LEDGER, SERIES_COLUMNS, _ledger_start, native_raw, series_row
from .runfolder import RunFolder
from .scene import Scene, SceneError, particle_params
from .scene import from_dict as scene_from_dict
from .stability import omega_max, stiffest
from .stats import precise_enough, window_row
from .neighbours import _set_slots, memory_order
from .state import SUMS, State, grow_pairs, make_pairs, make_work, record, record_floats


class RunError(ValueError):
    """Invalid run arguments (method, dt, tolerance); raised before any work."""


class RunInterrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM stopped the run; a checkpoint at the step it arrived
    was written, and a rerun resumes from it."""

    def __init__(self, message: str, *, step: int, signum: int, out: Path):
        super().__init__(message)
        self.step = step
        self.signum = signum
        self.out = out


class _Interrupts:
    """While a run steps (main thread only): SIGINT and SIGTERM set a flag
    instead of raising anywhere, so the loop stops at a consistent step,
    checkpoints and raises :class:`RunInterrupted`."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.signum = 0
        self._old = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                self._old[sig] = signal.signal(sig, self._catch)
        return self

    def _catch(self, signum, frame):
        self.signum = signum

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)
        return False


class RunFailed(RuntimeError):
    """The run went unstable; outputs up to the last good sample were written."""

    def __init__(self, message: str, *, step: int, reason: str, out: Path):
        super().__init__(message)
        self.step = step
        self.reason = reason
        self.out = out


@dataclass
class RunResult:
    """A finished run: its folder, status, series and meta.json; ``reused``
    when it was found finished in the folder rather than computed."""

    out: Path
    status: str
    series: pd.DataFrame
    meta: dict[str, Any]
    reused: bool = False
    #: why the folder's earlier contents were discarded ("" when there were none)
    discarded: str = ""


@dataclass(frozen=True)
class RunConfig:
    """Resolved, validated run arguments: solver name, dt (s), the solver's
    parameters (name, value) in declared order, the dt estimate (s) and
    omega_max (rad/s) it came from."""

    method: str
    dt: float
    params: tuple[tuple[str, float | int], ...]
    dt_limit: float
    omega_max: float
    allow_unstable_dt: bool
    code: str  # hash of the sources the solver's results depend on

    @property
    def param_dict(self) -> dict[str, float | int]:
        return dict(self.params)


def resolve(scene: Scene, solver, *, dt: float | None = None, params: dict[str, Any] | None = None,
            allow_unstable_dt: bool = False) -> RunConfig:
    """Validate the run arguments against the scene and the solver's
    descriptor (``name``, ``stability_factor``, ``resolve_params``,
    ``sources``); raise :class:`RunError`."""
    dt = scene.run.dt if dt is None else dt
    if isinstance(dt, bool) or not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise RunError(f"dt = {dt!r}: must be a finite number > 0 (s)")
    pp = particle_params(scene)
    tiny, huge = np.finfo(np.float64).tiny, np.finfo(np.float64).max
    if not (pp["inertia"].min() >= tiny and pp["m"].max() * huge >= 1.0 and np.isfinite(pp["m"]).all()):
        raise RunError(f"material.density = {scene.material.density:g} kg/m^3: gives disc masses "
                       f"{pp['m'].min():.3g}-{pp['m'].max():.3g} kg and rotary inertias from "
                       f"{pp['inertia'].min():.3g} kg m^2, outside what float64 arithmetic can divide by")
    try:
        values = solver.resolve_params(params)
    except ParamError as e:
        raise RunError(str(e)) from None
    lim, w, z = stiffest(scene, solver.damped_limit)
    if dt > lim and not allow_unstable_dt:
        raise RunError(
            f"dt = {dt:g} s: above the {solver.name} stability estimate {lim:.4g} s (the limiting contact mode: "
            f"w = {w:.4g} rad/s, damping ratio {z:.3g}, stable for w dt < {solver.damped_limit(z):.4g}); allowed "
            f"range is (0, {lim:.4g}] s, or pass --allow-unstable-dt")
    if scene.duration < dt:
        raise RunError(f"run length {scene.duration:g} s: shorter than one step (dt = {dt:g} s)")
    if not scene.duration / dt <= config.MAX_STEPS:
        raise RunError(f"dt = {dt:g} s: the run ({scene.duration:g} s) would take {scene.duration / dt:.3g} steps, "
                       f"above the limit of {config.MAX_STEPS:.0e} (config.MAX_STEPS): shorten it or raise dt")
    return RunConfig(solver.name, float(dt), tuple(values.items()), float(lim), float(omega_max(scene)),
                     bool(allow_unstable_dt), source_hash(tuple(solver.sources)))


def _key(scene: Scene, method: str, dt: float, params, code: str) -> str:
    h = hashlib.sha256()
    h.update(scene.to_toml().encode())
    # parameters by name: meta.json stores them with sorted keys, and meta_key must give the same hash
    h.update(json.dumps([method, repr(dt), [[k, repr(v)] for k, v in sorted(params)], __version__, code]).encode())
    return h.hexdigest()[:20]


def run_key(scene: Scene, rc: RunConfig) -> str:
    """Hash of everything that determines a run's result: the scene, the
    solver, dt, every solver parameter, and the code (hash of the solver's sources)."""
    return _key(scene, rc.method, rc.dt, rc.params, rc.code)


def meta_key(meta: dict[str, Any], code: str) -> str:
    """The run key that meta.json's own scene, method, dt and params give
    with the solver code ``code``: a meta.json whose fields were edited and
    resealed by hand (its seal is a checksum, not a signature) no longer
    gives the key it states.  "" when those fields cannot be read."""
    try:
        scene = scene_from_dict(meta["scene"])
        # the scene as a run writes it: a value the scene does not use (a row disc's velocity, which the
        # rows' motion sets) edited in meta.json would otherwise hash to the same key
        if json.dumps(scene.to_dict(), sort_keys=True) != json.dumps(meta["scene"], sort_keys=True):
            return ""
        return _key(scene, meta["method"], meta["dt"], tuple(meta["params"].items()), code)
    except (KeyError, TypeError, ValueError, AttributeError, SceneError):
        return ""


def derived_mismatch(meta: dict[str, Any], series: pd.DataFrame) -> str:
    """The first field of a finished run's meta.json that does not follow
    from what its key covers (its scene, method and dt) and from its series,
    as the run wrote it: the scene's counts, packing and area, the steps
    requested and per sample, the steps run, the law of a native method, no
    failure; "" when all do.  The analysis reads ``steps`` (the run's
    duration), so a resealed edit of it must not be served."""
    scene = scene_from_dict(meta["scene"])
    dt = float(meta["dt"])
    total = int(round(scene.duration / dt))
    want = {"scene_name": scene.name, "scene_law": scene.law, "particles": int(scene.particles.n),
            "interior": int(scene.n_interior), "boundary": int(scene.n_boundary),
            "packing": scene.packing if scene.n_boundary else None, "region_area": scene.region_area,
            "steps_requested": total, "steps_per_sample": max(1, int(round(scene.sample_interval / dt))),
            "failure": None}
    if meta["method"] in INTEGRATORS:  # an engine's law is its descriptor's (baselines), not the scene's
        want["law"] = scene.law
    for name, value in want.items():
        if meta.get(name, "absent") != value:
            return name
    steps, last = meta.get("steps"), int(series["step"].iloc[-1]) if len(series) else 0
    stopped_early = meta["status"] == "separated" or (meta.get("until_ci") or {}).get("stopped")
    if not (isinstance(steps, int) and last <= steps <= total and (stopped_early or steps == total)):
        return "steps"
    return ""


def served(folder: RunFolder, key: str, code: str) -> tuple[tuple[dict[str, Any], pd.DataFrame] | None, str]:
    """The finished run with this key in ``folder``, as it may be served:
    ``((meta, series), "")`` when its files match its manifest
    (:meth:`RunFolder.check`), its meta.json's own scene, method, dt and
    params, with the solver code ``code``, give the key (:func:`meta_key`)
    and its other fields follow from them (:func:`derived_mismatch`); else
    ``(None, why)`` in one line ("" for an empty folder)."""
    done, why = folder.check(key)
    if done is not None and meta_key(done[0], code) != key:
        return None, "meta.json's scene, method, dt or params do not give its run key (edited)"
    if done is not None and (field := derived_mismatch(*done)):
        return None, f"meta.json's {field} does not follow from its scene, dt and series (edited)"
    return done, why


def claim(out: str | Path, rc: RunConfig, key: str, *, force: bool = False, resume: bool = False
          ) -> tuple[RunFolder, RunResult | None, str]:
    """Open the run folder ``out`` for the run ``key``.

    Returns ``(folder, done, discarded)``: ``done`` is the finished, intact
    run with this key found there (reused unless ``force``); otherwise the
    folder has been cleared of every earlier run's files
    (:meth:`RunFolder.prepare`; the checkpoint kept when ``resume``) and
    ``discarded`` says in one line why what was there could not be used.
    The folder is locked for this process (:meth:`RunFolder.lock`;
    :class:`dgem.runfolder.FolderBusy` when another holds it) unless ``done``;
    the caller unlocks it when the run ends."""
    folder = RunFolder(out)
    fresh = not (folder.path / RunFolder.LOCK).exists()  # no run has ever written here
    folder.lock()  # before anything is read: a second writer is refused, not interleaved
    foreign = folder.foreign() if fresh else []
    if foreign:  # a run clears its folder: never a folder of someone else's files
        folder.unlock()
        (folder.path / RunFolder.LOCK).unlink(missing_ok=True)
        shown = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more" if len(foreign) > 3 else "")
        raise RunError(f"out = {folder.path}: holds {shown}, which no run wrote; give a new or empty folder")
    try:
        done, why = served(folder, key, rc.code)
        if resume and why.startswith("no meta.json") and folder.has(RunFolder.CHECKPOINT):
            why = ""  # an interrupted run: its checkpoint says whether it resumes (_Runner.load)
        if done is not None and not force:
            folder.unlock()
            return folder, RunResult(folder.path, done[0]["status"], done[1], done[0], reused=True), ""
        if done is not None:
            why = "recomputed on request (force)"
        folder.prepare(keep_checkpoint=resume)
    except BaseException:
        folder.unlock()
        raise
    return folder, None, why


def fail_unstable(folder: RunFolder, meta: dict[str, Any], last_good: pd.DataFrame, last_good_t: float, *,
                  dumped: bool = True) -> None:
    """End an unstable run, native or engine, by one rule: its samples before
    the failure are written already; write the last good state
    (``last_good``, at ``last_good_t`` s), then meta.json (``meta``, with
    its "failure" and "samples"), and raise :class:`RunFailed` naming both.
    ``dumped``: False when ``last_good`` is the initial state because no
    frame came before the failure (an engine's dumps)."""
    failure = meta["failure"]
    folder.write_state("last_good", last_good)
    folder.write_meta(meta | {"status": "unstable", "last_good_t": last_good_t})
    state = f"t = {last_good_t:.6g} s" if dumped else "the initial state: no frame was dumped before the failure"
    raise RunFailed(f"run unstable at step {failure['step']} (t = {failure['t']:.6g} s): {failure['reason']}; wrote "
                    f"{meta['samples']} samples and last_good_state.csv ({state}) to {folder.path}",
                    step=failure["step"], reason=failure["reason"], out=folder.path)


def base_meta(scene: Scene, rc: RunConfig, key: str, law: str) -> dict[str, Any]:
    """The meta.json fields every backend writes (``law``: the law it ran)."""
    return {
        "key": key, "scene": scene.to_dict(), "scene_name": scene.name, "method": rc.method, "law": law,
        "scene_law": scene.law, "dt": rc.dt, "params": rc.param_dict,
        "dt_limit": rc.dt_limit, "omega_max": rc.omega_max, "allow_unstable_dt": rc.allow_unstable_dt,
        "versions": versions(), "particles": int(scene.particles.n), "interior": int(scene.n_interior),
        "boundary": int(scene.n_boundary), "packing": scene.packing if scene.n_boundary else None,
        "region_area": scene.region_area,
    }


def make_state(scene: Scene) -> State:
    """The solver state of the scene's initial discs (rows at their prescribed speed)."""
    p = scene.particles.arrays()
    pp = particle_params(scene)
    n = len(p["x"])
    z = lambda: np.zeros(n)  # noqa: E731
    kind = p["wall"].astype(np.int64)
    vwall = kind * scene.wall_speed
    vx = np.where(kind != 0, vwall, p["vx"])
    return State(
        x=p["x"].copy(), y=p["y"].copy(), vx=vx.astype(np.float64), vy=np.where(kind != 0, 0.0, p["vy"]),
        w=np.where(kind != 0, 0.0, p["omega"]), ax=z(), ay=z(), aw=z(), fx=z(), fy=z(), tq=z(),
        r=pp["r"], m=pp["m"], inertia=pp["inertia"], kind=kind,
        xw0=p["x"].copy(), vwall=vwall.astype(np.float64), img=np.zeros(n, dtype=np.int64),
        sid=np.arange(n, dtype=np.int64), rank=np.arange(n, dtype=np.int64),
    )


def max_threads() -> int:
    """The most kernel threads this machine gives (numba's ``NUMBA_NUM_THREADS``,
    default: every core)."""
    import numba

    return int(numba.config.NUMBA_NUM_THREADS)


def set_threads(threads: int) -> None:
    """Threads of the native kernels that run in parallel (the neighbour
    build, the pair loop and the Newton solver's linear algebra above 2
    config.BUILD_CHUNK_DISCS discs, docs/architecture.md "Threads"): 1 up
    to :func:`max_threads`.  No result depends on it."""
    import numba

    top = max_threads()
    if isinstance(threads, bool) or not isinstance(threads, int) or not 1 <= threads <= top:
        raise ValueError(f"threads = {threads!r}: must be an integer from 1 to {top} (the cores numba uses)")
    numba.set_num_threads(threads)


def kernel_threads() -> int:
    """The kernel threads now in use (:func:`set_threads`)."""
    import numba

    return int(numba.get_num_threads())


def versions() -> dict[str, str]:
    import numba

    return {"dgem": __version__, "python": platform.python_version(), "numpy": np.__version__,
            "numba": numba.__version__, "pandas": pd.__version__}


def state_frame(scene: Scene, state: State) -> pd.DataFrame:
    """One row per disc: id, x (wrapped into [0, L)), y, vx, vy, omega, d, m, boundary, wall."""
    L = scene.domain.length
    x = np.mod(state.x, L) if L > 0 else state.x.copy()
    return pd.DataFrame({"id": np.arange(len(x)), "x": x, "y": state.y, "vx": state.vx, "vy": state.vy,
                         "omega": state.w,
                         "d": 2.0 * state.r, "m": state.m, "boundary": (state.kind != 0).astype(int),
                         "wall": state.kind})


def _permuted(state: State, order: np.ndarray) -> State:
    """A copy of ``state`` with disc q taken from ``order[q]``."""
    return State(*(np.ascontiguousarray(a[order]) for a in state))


def _in_scene_order(state: State) -> State:
    """A copy of the memory-ordered ``state`` in the scene's disc order (``state.sid``)."""
    out = State(*(np.empty_like(a) for a in state))
    for a, b in zip(state, out):
        b[state.sid] = a
    return out


class _Runner:
    """Owns the arrays of one run; the stepping itself is compiled.

    The arrays hold the discs in memory order (neighbours.memory_order):
    slot q is the scene's disc ``order[q]``; :meth:`scene_state` gives them
    back in the scene's order, in which every output is written.  Each
    disc's rank (State.rank) is its place in the memory order of the
    scene's initial positions, whichever slot it is in, and every sum
    whose result depends on its order follows the ranks: ``order`` may be
    given (a permutation of the scene's discs), and :meth:`renumber` moves
    the discs to other slots mid-run, without changing a bit of any result
    (docs/architecture.md, "Memory order"); only the speed changes, which
    is what ``order`` measures.  ``specialise`` off runs the law's general force
    kernel where a specialisation applies (contact.SPECIALISATIONS), to
    measure and test what the specialisation buys."""

    def __init__(self, scene: Scene, rc: RunConfig, order: np.ndarray | None = None, specialise: bool = True):
        self.scene = scene
        self.rc = rc
        integrator = INTEGRATORS[rc.method]
        self.kernel = integrator.kernel
        self.krylov = integrator.krylov
        self.implicit = integrator.implicit
        self.step_params = integrator.step_params(rc.param_dict)
        law = LAWS[scene.law]
        self.law, self.force_kernel = law.compiled(scene.material, specialise)
        self.law_params = law.params(scene.material)
        n = scene.particles.n
        start = make_state(scene)
        self.L = float(scene.domain.length)
        canonical = memory_order(start.x, start.y, start.r, self.L)
        start.rank[canonical] = np.arange(n)
        self.order = canonical if order is None else np.asarray(order, dtype=np.int64)
        self.state = _permuted(start, self.order)
        self.pairs = make_pairs(n)
        self.work = make_work(n, self.pairs.i.shape[0], self.implicit, self.krylov)
        # the reductions, the sample's accumulator and the ledger: one record
        # each, which the kernels take (and update) by reference
        self.sums = record(SUMS)
        self.accumulator = record(ACCUMULATOR)
        self.ledger = record(LEDGER)
        pp = particle_params(scene)
        self.skin = config.SKIN_FRACTION * float(2.0 * pp["r"].min())
        self.reynolds = "reynolds" in scene.observables
        self.step = 0

    def scene_state(self) -> State:
        """A copy of the state with the discs in the scene's order."""
        return _in_scene_order(self.state)

    def ranked_state(self) -> State:
        """A copy of the state with the discs in the order of their ranks
        (what the sums over discs outside the compiled loop run over)."""
        return _permuted(self.state, self.pairs.slot)

    def renumber(self, order: np.ndarray) -> None:
        """Move the discs to other slots between two steps: slot q takes the
        disc now in slot ``order[q]`` (a permutation of the slots).  The
        pair list keeps its entries in their order (it is sorted by ranks)
        with their slots renamed; the build's reference positions move with
        the discs.  The old list (``*_old``) is not moved: the next rebuild
        overwrites it before reading it."""
        order = np.asarray(order, dtype=np.int64)
        n = len(self.state.x)
        if not np.array_equal(np.sort(order), np.arange(n)):
            raise ValueError(f"order: must be a permutation of the {n} slots")
        renamed = np.empty(n, np.int64)
        renamed[order] = np.arange(n)
        self.state = _permuted(self.state, order)
        k = int(self.pairs.n[0])
        self.pairs.i[:k] = renamed[self.pairs.i[:k]]
        self.pairs.j[:k] = renamed[self.pairs.j[:k]]
        self.pairs.xref[:] = self.pairs.xref[order]
        self.pairs.yref[:] = self.pairs.yref[order]
        _set_slots(self.state.rank, self.pairs.slot, self.pairs.ordered)
        self.order = self.order[order]

    def grow(self, capacity: int) -> None:
        self.pairs = grow_pairs(self.pairs, capacity)
        self.work = make_work(len(self.state.x), capacity, self.implicit, self.krylov)

    def init(self) -> None:
        while True:
            code = _init(self.kernel, self.state, self.pairs, self.work, self.law, self.law_params, self.rc.dt, self.L,
                         self.skin, self.sums)
            if code == 0:
                break
            self.pairs = make_pairs(len(self.state.x), int(config.NEIGHBOUR_GROWTH * self.pairs.i.shape[0]))
            self.work = make_work(len(self.state.x), self.pairs.i.shape[0], self.implicit, self.krylov)
        if self.pairs.n[0] > config.NEIGHBOUR_FILL * self.pairs.i.shape[0]:
            self.grow(int(config.NEIGHBOUR_GROWTH * self.pairs.i.shape[0]))
        _ledger_start(self.state, self.pairs.slot, self.sums, self.ledger, self.work.chunks.discs)

    def advance(self, nsteps: int) -> tuple[int, int]:
        rc = self.rc
        self.work.chunks.threads[0] = kernel_threads()  # the Newton solver's chunked passes (state.Chunks)
        return _advance(self.kernel, self.state, self.pairs, self.work, self.law, self.law_params, rc.dt, self.L,
                        self.skin, self.step_params, self.step, nsteps, float(self.scene.boundary.rate), self.reynolds,
                        bool(self.scene.run.stop_at_separation), config.MAX_OVERLAP_FRACTION,
                        config.ENERGY_GROWTH_FACTOR, config.NEIGHBOUR_FILL, self.sums, self.accumulator, self.ledger)

    # ---- checkpoint --------------------------------------------------------
    def save(self, folder: RunFolder, key: str, rows: list, traj: list, traj_t: list, wall_s: float,
             in_sample: int = 0) -> None:
        """Checkpoint everything the loop carries; ``in_sample``: steps already
        accumulated into the current sample (``accumulator``), 0 at a sample boundary."""
        k = int(self.pairs.n[0])
        arrays = {f"st_{f}": getattr(self.state, f) for f in State._fields}
        arrays.update({f"nb_{f}": getattr(self.pairs, f)[:k] for f in ("i", "j", "off", "hist", "touch")})
        arrays.update(nb_xref=self.pairs.xref, nb_yref=self.pairs.yref, nb_nbuild=self.pairs.nbuild,
                      nb_cap=np.array([self.pairs.i.shape[0]]), led=record_floats(self.ledger), sums=record_floats(self.sums),
                      step=np.array([self.step]), rows=np.array(rows, dtype=np.float64).reshape(-1, len(SERIES_COLUMNS)),
                      wall_s=np.array([wall_s]), key=np.array([key]), acc=record_floats(self.accumulator), order=self.order,
                      in_sample=np.array([in_sample]))
        if traj:
            arrays["traj"] = np.stack(traj)
            arrays["traj_t"] = np.array(traj_t)
        folder.write_checkpoint(**arrays)

    def load(self, folder: RunFolder, key: str):
        """Restore this runner from ``folder``'s checkpoint of run ``key``:
        returns ``(rows, traj, traj_t, wall_s, in_sample)``, or, when the
        checkpoint cannot be used, one line saying why.  Nothing of the
        runner changes unless every array was read."""
        z = folder.read_checkpoint()
        if z is None:
            return f"{RunFolder.CHECKPOINT} is unreadable"
        if isinstance(z, str):
            return f"{RunFolder.CHECKPOINT} was changed since it was written (its digest does not match)"
        try:
            if str(z["key"][0]) != key:
                return f"{RunFolder.CHECKPOINT} belongs to another run"
            if not np.array_equal(z["order"], self.order):
                return f"{RunFolder.CHECKPOINT} holds the discs in another order"
            state = State(*(z[f"st_{f}"].copy() for f in State._fields))
            pairs = make_pairs(len(state.x), int(z["nb_cap"][0]))
            k = len(z["nb_i"])
            for f in ("i", "j", "off", "hist", "touch"):
                getattr(pairs, f)[:k] = z[f"nb_{f}"]
            pairs.n[0] = k
            pairs.xref[:] = z["nb_xref"]
            pairs.yref[:] = z["nb_yref"]
            pairs.nbuild[:] = z["nb_nbuild"]
            _set_slots(state.rank, pairs.slot, pairs.ordered)
            ledger, sums, accumulator = (np.array(z[n], dtype=float) for n in ("led", "sums", "acc"))
            if (ledger.shape != record_floats(self.ledger).shape or sums.shape != record_floats(self.sums).shape
                    or accumulator.shape != record_floats(self.accumulator).shape):
                raise ValueError("reduction arrays of another shape")
            step = int(z["step"][0])
            rows = [list(r) for r in z["rows"]]
            traj = list(z["traj"]) if "traj" in z else []
            traj_t = list(z["traj_t"]) if "traj_t" in z else []
            got = rows, traj, traj_t, float(z["wall_s"][0]), int(z["in_sample"][0])
        except (KeyError, ValueError, IndexError, TypeError) as e:
            return f"{RunFolder.CHECKPOINT} is damaged ({type(e).__name__})"
        self.state, self.pairs = state, pairs
        self.work = make_work(len(state.x), pairs.i.shape[0], self.implicit, self.krylov)
        for rec, values in ((self.ledger, ledger), (self.sums, sums), (self.accumulator, accumulator)):
            record_floats(rec)[:] = values
        self.step = step
        return got


def start(scene: Scene, method: str, dt: float | None = None, **params) -> _Runner:
    """A runner of ``scene`` with integrator ``method`` at ``dt`` (default the
    scene's), set up and ready to step (``advance``), without a run folder:
    for studies that step a cell and read its state in memory
    (comparisons.limit.pathwise).  The arguments are checked as by :func:`run`."""
    if method not in INTEGRATORS:
        raise RunError(INTEGRATORS.unknown(method))
    runner = _Runner(scene, resolve(scene, INTEGRATORS[method], dt=dt, params=params))
    runner.init()
    return runner


def branch(source: _Runner, method: str, dt: float, *, allow_unstable_dt: bool = False, **params) -> _Runner:
    """A runner of integrator ``method`` at ``dt`` (s) that starts where
    ``source`` stands: the same discs in the same slots, their positions,
    velocities and spins, the pair list with its contact history, at the
    same time (``source``'s time must be a whole number of steps ``dt``).
    The set-up evaluation is redone, as at a run's start (a DGEM method
    takes its A0 from the forces there), and the ledger starts there.

    What it is for: running two integrators from one state of a sheared
    cell, to see whether they converge to one trajectory as dt -> 0
    (comparisons.limit.pathwise).  ``dt`` and ``params`` are checked as by
    :func:`run` (``allow_unstable_dt`` as there)."""
    rc = resolve(source.scene, INTEGRATORS[method], dt=dt, params=params, allow_unstable_dt=allow_unstable_dt)
    runner = _Runner(source.scene, rc, order=source.order)
    t = source.step * source.rc.dt
    steps = int(round(t / dt))
    if abs(steps * dt - t) > 1e-9 * max(t, dt):
        raise RunError(f"dt = {dt!r}: the source's time {t!r} s is not a whole number of such steps")
    runner.state = State(*(a.copy() for a in source.state))
    runner.pairs = type(source.pairs)(*(a.copy() for a in source.pairs))
    runner.work = make_work(len(runner.state.x), runner.pairs.i.shape[0], runner.implicit, runner.krylov)
    runner.step = steps
    code = _init(runner.kernel, runner.state, runner.pairs, runner.work, runner.law, runner.law_params, rc.dt, runner.L,
                 runner.skin, runner.sums)
    if code != 0:
        raise RunError(f"branch: the set-up evaluation failed ({STATUS_TEXT.get(code, code)})")
    _ledger_start(runner.state, runner.pairs.slot, runner.sums, runner.ledger, runner.work.chunks.discs)
    return runner


def loop_seconds(scene: Scene, method: str, steps: int, *, specialise: bool = True) -> tuple[float, str]:
    """Wall seconds of ``steps`` steps of the compiled loop of integrator
    ``method`` on ``scene`` (after its set-up evaluation and one warm-up
    call; no output), and the force kernel it ran (contact.Law.compiled):
    what the bench times to compare a specialised kernel with the general one."""
    rc = resolve(scene, INTEGRATORS[method])
    runner = _Runner(scene, rc, specialise=specialise)
    runner.init()
    code, _ = runner.advance(1)
    runner.step += 1
    start = time.perf_counter()
    if code == 0:
        code, _ = runner.advance(steps)
    wall = time.perf_counter() - start
    if code != 0:
        raise RuntimeError(f"timing run of {method} stopped at step {runner.step}: "
                           f"{STATUS_TEXT.get(code, f'status {code}')}")
    return wall, runner.force_kernel


def _snapshot(scene: Scene, state: State) -> np.ndarray:
    L = scene.domain.length
    x = np.mod(state.x, L) if L > 0 else state.x
    return np.stack([x, state.y, state.vx, state.vy, state.w])


def run(scene: Scene, method: str, out: str | Path, *, dt: float | None = None, allow_unstable_dt: bool = False,
        progress: bool = True, resume: bool = True, force: bool = False, **params) -> RunResult:
    """Run ``scene`` with a native integrator and write the run folder ``out``.

    Parameters
    ----------
    method : a name in ``integrators.INTEGRATORS`` ("dgem", "verlet").
    dt : time step (s); default the scene's ``run.dt``.
    params : the integrator's own parameters (DGEM: ``tol``, ``max_iter``;
        None or absent: the defaults in config); another name is refused.
    allow_unstable_dt : run even above the stability estimate (stability study).
    resume : continue from a matching checkpoint in ``out``.
    force : recompute even if ``out`` holds a finished run with the same key.
    """
    if method not in INTEGRATORS:
        raise RunError(INTEGRATORS.unknown(method) + ("" if method in INTEGRATORS.renamed else
                                                      "; engines run through baselines.backend.run"))
    integrator = INTEGRATORS[method]
    rc = resolve(scene, integrator, dt=dt, params=params, allow_unstable_dt=allow_unstable_dt)
    key = run_key(scene, rc)
    folder, done, discarded = claim(out, rc, key, force=force, resume=resume)
    if done is not None:
        return done
    try:
        return _NativeRun(scene, rc, key, folder, discarded, resume).execute(progress)
    except (ZeroDivisionError, FloatingPointError, OverflowError) as e:  # raised by the compiled step
        raise RunError(f"the step's arithmetic failed ({type(e).__name__}: {e}): a scene or solver value is out of "
                       f"floating-point range (material, dt, the solver's parameters); {out} holds no finished run"
                       ) from None
    finally:
        folder.unlock()  # the folder is another writer's to take from here


class _NativeRun:
    """One native run into its claimed folder, as named steps: set up (and
    resume from a checkpoint), step sample by sample, then write what it
    made (:meth:`finish`).  What a checkpoint holds is what this object
    carries between samples: ``rows``, ``traj``, ``traj_t``, ``wall_s`` and
    ``partial`` (steps of the current sample already summed, after a resume
    mid-sample)."""

    def __init__(self, scene: Scene, rc: RunConfig, key: str, folder: RunFolder, discarded: str, resume: bool):
        t_setup = time.perf_counter()
        self.scene, self.rc, self.key, self.folder, self.discarded = scene, rc, key, folder, discarded
        self.runner = R = _Runner(scene, rc)
        R.init()
        folder.write_state("initial", state_frame(scene, R.scene_state()))
        self.total = int(round(scene.duration / rc.dt))
        self.per_sample = max(1, int(round(scene.sample_interval / rc.dt)))
        self.rows: list[list[float]] = []
        self.traj: list[np.ndarray] = []
        self.traj_t: list[float] = []
        self.wall_s = 0.0
        self.partial = 0
        self.resumed = False
        self.want_traj = "trajectory" in scene.observables
        self.until = scene.run.until_ci
        self.steady_row = window_row(config.STEADY_FROM, -(-self.total // self.per_sample))  # the capped run's
        self.reached = math.nan  # relative CI of tau at the last check of the stop rule
        self.status = "completed"  # then "separated", "precise" (the stop rule) ...
        self.failure: dict[str, Any] | None = None  # ... or a failure
        if resume and folder.has(RunFolder.CHECKPOINT):
            got = R.load(folder, key)
            if isinstance(got, str):  # said, never used: the run starts again from its first step
                self.discarded = "; ".join(filter(None, (discarded, f"{got}: the run starts again from step 0")))
            else:
                self.rows, self.traj, self.traj_t, self.wall_s, self.partial = got
                self.resumed = True
        if self.want_traj and not self.traj:
            self.traj.append(_snapshot(scene, R.scene_state()))
            self.traj_t.append(0.0)
        R.advance(0)  # compile before timing the loop
        self.setup_s = time.perf_counter() - t_setup
        self.good, self.good_step = R.scene_state(), R.step  # the last sample boundary: an unstable run's state
        self.at_boundary = self.partial == 0  # the arrays match ``rows`` (a checkpoint may be taken)

    def execute(self, progress: bool) -> RunResult:
        self.loop(progress)
        return self.finish()

    def save(self, in_sample: int = 0) -> None:
        self.runner.save(self.folder, self.key, self.rows, self.traj, self.traj_t, self.wall_s, in_sample)

    def interrupted(self, signum: int, in_sample: int) -> RunInterrupted:
        """Checkpoint where the run stands and say how to resume."""
        self.save(in_sample)
        step, out = self.runner.step, self.folder.path
        return RunInterrupted(f"interrupted ({signal.Signals(signum).name}) at step {step} of {self.total}; "
                              f"checkpoint written to {out}, run the same command again to resume",
                              step=step, signum=signum, out=out)

    def loop(self, progress: bool) -> None:
        """Step sample by sample to the end, a stop or a failure; checkpoint
        every config.CHECKPOINT_EVERY_S and on a signal."""
        R = self.runner
        last_ckpt = time.perf_counter()
        bar = _progress(self.total, R.step, progress)
        try:
            with _Interrupts() as stop:
                while R.step < self.total:
                    done = self.sample(stop)
                    if self.failure:
                        break
                    self.record()
                    if bar is not None:
                        bar.update(done)
                    if self.status != "completed":
                        break
                    if stop.signum and R.step < self.total:
                        raise self.interrupted(stop.signum, 0)
                    if time.perf_counter() - last_ckpt > config.CHECKPOINT_EVERY_S:
                        self.save()
                        last_ckpt = time.perf_counter()
        except RunInterrupted:
            raise
        except KeyboardInterrupt:
            # raised outside the signal flag (not the main thread): keep the last
            # consistent point, now if at a sample boundary, else the last periodic checkpoint
            if self.at_boundary:
                self.save()
            raise
        finally:
            if bar is not None:
                bar.close()

    def sample(self, stop) -> int:
        """Advance through one sample (the rest of it after a resume
        mid-sample), in compiled chunks; returns the steps taken.  Sets
        ``status`` (separated) or ``failure``; a signal between chunks
        checkpoints mid-sample and raises RunInterrupted."""
        R, rc = self.runner, self.rc
        n = min(self.per_sample, self.total - (R.step - self.partial))
        if self.partial == 0:
            record_floats(R.accumulator)[:] = 0.0
        done, self.partial = self.partial, 0
        self.at_boundary = False
        chunk = max(1, config.ADVANCE_PARTICLE_STEPS // max(len(R.state.x), 1))
        while done < n:
            t0 = time.perf_counter()
            code, k = R.advance(min(n - done, chunk))
            self.wall_s += time.perf_counter() - t0
            R.step += k
            done += k
            if code == GROW:
                R.grow(int(config.NEIGHBOUR_GROWTH * R.pairs.i.shape[0]))
            elif code == SEPARATED:
                self.status = "separated"
                break
            elif code != 0:
                self.failure = {"step": R.step + 1, "t": (R.step + 1) * rc.dt, "code": int(code),
                                "reason": STATUS_TEXT.get(code, f"status {code}")}
                break
            if stop.signum and done < n:
                raise self.interrupted(stop.signum, done)
        return done

    def record(self) -> None:
        """The sample's row of eq. 48's series, the stop rule, a trajectory
        frame, and the state as the last good one."""
        R, scene = self.runner, self.scene
        row = series_row(native_raw(R.accumulator, R.ledger, R.ranked_state()), step=R.step, dt=self.rc.dt,
                         rate=scene.boundary.rate, height=scene.boundary.height, area=scene.region_area,
                         n_interior=scene.n_interior)
        self.rows.append([row[c] for c in SERIES_COLUMNS])
        if (self.until > 0 and self.status == "completed"
                and len(self.rows) - self.steady_row >= config.UNTIL_CI_MIN_SAMPLES and R.step < self.total):
            tau = np.array([r[SERIES_COLUMNS.index("tau")] for r in self.rows])
            precise, self.reached = precise_enough(tau, self.steady_row, self.until)
            if precise:
                self.status = "precise"
        if self.want_traj and (len(self.rows) % scene.run.trajectory_every == 0 or self.status != "completed"):
            self.traj.append(_snapshot(scene, R.scene_state()))
            self.traj_t.append(R.step * self.rc.dt)
        self.good, self.good_step = R.scene_state(), R.step
        self.at_boundary = True

    def finish(self) -> RunResult:
        """Write the series, the trajectory, the states and meta.json (last);
        an unstable run ends in :func:`fail_unstable`."""
        R, scene, rc, folder = self.runner, self.scene, self.rc, self.folder
        series = series_frame(self.rows, scene)
        folder.write_series(series)
        if self.want_traj:
            folder.write_trajectory(np.stack(self.traj), np.array(self.traj_t))
        status = "unstable" if self.failure else "completed" if self.status == "precise" else self.status
        meta = base_meta(scene, rc, self.key, scene.law) | {
            "steps": int(R.step), "steps_requested": self.total, "steps_per_sample": self.per_sample,
            "samples": len(series), "wall_s": self.wall_s, "setup_s": self.setup_s, "resumed": self.resumed,
            "threads": kernel_threads(), "force_kernel": R.force_kernel,
            "neighbour_rebuilds": int(R.pairs.nbuild[0]), "pair_capacity": int(R.pairs.i.shape[0]),
            "unconverged_steps": int(series["unconverged"].sum()) if len(series) else 0,
            "iterations_mean": float((series["iterations_mean"] * 1.0).mean()) if len(series) else None,
            "status": status, "failure": self.failure,
        }
        if self.until > 0:
            meta["until_ci"] = {"target": self.until, "reached": self.reached if math.isfinite(self.reached) else None,
                                "stopped": self.status == "precise",
                                "steps_cap": self.total, "strain_cap": self.total * rc.dt * scene.boundary.rate}
            meta["steady_from"] = self.steady_row / len(series) if len(series) else config.STEADY_FROM
        if self.failure:
            fail_unstable(folder, meta, state_frame(scene, self.good), self.good_step * rc.dt)
        folder.write_state("final", state_frame(scene, R.scene_state()))
        folder.remove_checkpoint()
        folder.write_meta(meta)
        return RunResult(folder.path, meta["status"], series, meta, discarded=self.discarded)


def series_frame(rows: list, scene: Scene) -> pd.DataFrame:
    """The series table from rows of ``series_row`` values, with the columns of
    observables the scene did not ask for blanked (NaN)."""
    df = pd.DataFrame(np.array(rows, dtype=np.float64).reshape(-1, len(SERIES_COLUMNS)), columns=list(SERIES_COLUMNS))
    df["step"] = df["step"].astype(np.int64)
    blank = {"stress": ("tau", "sigma_yy", "tau_contact", "moment_xy"), "kinetic": ("ke_density_trans", "ke_density_rot"),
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
