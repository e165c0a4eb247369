"""The engines (:data:`ENGINES`): run a scene with LAMMPS or LIGGGHTS and write
the same run folder as a native run (``dgem.runfolder``): series.csv (through the same ``series_row``), initial_state.csv,
final_state.csv, optional trajectory.npz, meta.json (with the engine's
version and the generated deck; ``wall_s`` is the engine's own loop time).

The engine works in ``OUT/engine/``: data file, input script, log, dumps;
it is kept, whatever happens, so that an engine error can be read there.
"""
from __future__ import annotations

import ctypes
import functools
import importlib
import math
import os
import signal
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pandas as pd

from dgem.integrators import INTEGRATORS, ParamError
from dgem import config
from dgem.io import atomic_write_text
from dgem.observables import SERIES_COLUMNS, series_row
from dgem.registry import Registry
from dgem.loop import ENERGY, NONFINITE, OVERLAP, STATUS_TEXT
from dgem.neighbours import pairs_within
from dgem.run import (RunResult, base_meta, claim, fail_unstable, make_state, resolve, run_key, series_frame,
                      state_frame)
from dgem.scene import Scene, particle_params

from .common import CannotExpress, EngineError, EngineUnavailable, raw_samples, read_dump, read_loop_time, read_thermo


@dataclass(frozen=True)
class Engine:
    """An external DEM engine.

    ``package``: its folder in ``baselines`` (a ``deck`` module of pure deck
    writers and a ``runner`` module: executable, environment, command line,
    file names);
    ``law``: the contact law of ``dgem.contact.LAWS`` that the engine's
    pair style is (the native copy of it); ``integrator``: the native
    integrator whose scheme the engine's time stepping is (its stability
    factor applies).  Engines take no solver parameters.
    """

    name: str
    package: str
    law: str
    integrator: str
    summary: str = ""

    @property
    def deck(self) -> ModuleType:
        return importlib.import_module(f"baselines.{self.package}.deck")

    @property
    def runner(self) -> ModuleType:
        return importlib.import_module(f"baselines.{self.package}.runner")

    @property
    def guard(self) -> str:
        """What the deck's per-step contact guard reduces: "distance" (the
        smallest centre distance) or "overlap" (the largest overlap)."""
        return self.deck.GUARD

    @property
    def stability_factor(self) -> float:
        return INTEGRATORS[self.integrator].stability_factor

    @property
    def damped_limit(self):
        return INTEGRATORS[self.integrator].damped_limit

    params = ()
    #: the deck writers and readers are part of the result, beside the native laws and observables
    sources = ("dgem", "baselines")

    def resolve_params(self, given: dict[str, Any] | None = None) -> dict[str, Any]:
        for k, v in (given or {}).items():
            if v is not None:
                raise ParamError(f"{k}: not a parameter of {self.name} (its parameters: none)")
        return {}

    def available(self) -> bool:
        return self.runner.executable() is not None


ENGINES = Registry("engine", [
    Engine("lammps", "lammps", "lammps", "verlet", summary="LAMMPS 22 Jul 2025, pair granular (the pinned wheel)"),
    Engine("liggghts", "liggghts", "liggghts", "verlet", summary="LIGGGHTS-PUBLIC 3.8.0 (Debian package)"),
])


def available(engine: str) -> bool:
    return ENGINES[engine].available()


def _last_error(log: Path, stderr: str) -> str:
    text = (log.read_text(errors="replace") if log.exists() else "") + "\n" + stderr
    errs = [ln.strip() for ln in text.splitlines() if "ERROR" in ln or "MASS CHECK FAILED" in ln]
    return errs[-1] if errs else (text.strip().splitlines() or ["no output"])[-1]


def run(scene: Scene, engine: str, out: str | Path, *, dt: float | None = None, allow_unstable_dt: bool = False,
        force: bool = False, timeout: float | None = None, progress: bool = False, **params) -> RunResult:
    """Run ``scene`` with ``engine`` (a name in :data:`ENGINES`) into ``out``.

    The engine uses its own contact law whatever ``scene.law`` says (meta.json
    records both).  ``params``: refused unless None (engines have none);
    ``progress`` is accepted for a uniform signature.  Raises
    :class:`EngineUnavailable` when the engine is not
    installed, :class:`CannotExpress` for a scene it cannot set up, and
    :class:`EngineError` when it fails (log kept in ``out/engine``).
    """
    desc = ENGINES[engine]
    runner = desc.runner
    rc = resolve(scene, desc, dt=dt, params=params, allow_unstable_dt=allow_unstable_dt)
    _check(scene, desc)
    exe = runner.executable()
    if exe is None:
        raise EngineUnavailable(f"{engine}: not installed on this machine; {runner.HINT}")
    key = run_key(scene, rc)
    folder, done, discarded = claim(out, rc, key, force=force)
    if done is not None:
        return done
    try:
        return _run_engine(scene, desc, rc, exe, key, folder, discarded, timeout)
    finally:
        folder.unlock()  # the folder is another writer's to take from here


def _run_engine(scene: Scene, desc: Engine, rc, exe: str, key: str, folder, discarded: str,
                timeout: float | None) -> RunResult:
    """The engine run in its claimed folder, as steps: write the deck, run
    the engine, read its samples (a failed run's, where it lost discs),
    read its dumps, apply the native guards, write what it made."""
    work = folder.engine_dir
    work.mkdir(parents=True, exist_ok=True)
    deck = _write_deck(scene, desc, rc, work)
    t0 = time.perf_counter()
    proc = _start(desc.runner, desc.runner.command(exe), work, timeout)
    elapsed = time.perf_counter() - t0
    atomic_write_text(work / "stdout.txt", proc.stdout + proc.stderr)
    base = base_meta(scene, rc, key, desc.law) | {
        "steps_requested": deck.total, "steps_per_sample": deck.every, "engine": desc.name, "engine_executable": exe,
        "deck": {"input": deck.script, "data": deck.data}, "engine_dir": str(work), "iterations_mean": 1.0,
        "unconverged_steps": 0, "resumed": False}
    nan_ledger = {"ke0": kinetic0(scene), "elastic0": math.nan}
    if proc.returncode != 0:
        _failed_engine(folder, scene, desc.name, base, work / desc.runner.LOG, proc, deck.every, rc.dt, nan_ledger)
    th, raws, series, status = _engine_samples(scene, desc, deck, work, rc.dt, nan_ledger)
    final, fr, keep, dumped = _engine_dumps(scene, desc, work, series, status, rc.dt, nan_ledger, folder, base)
    failure = _guard(scene, series, dumped, rc.dt, nan_ledger["ke0"])
    per_step = _per_step_guard(scene, desc, np.asarray(series["step"], dtype=np.int64),
                               np.array([raw["guard"] for raw in raws[:len(series)]]), deck.every, rc.dt,
                               lambda windows: _replay(scene, desc, exe, work, rc.dt, deck.every, deck.skin, windows),
                               before=failure["step"] if failure else None)
    failure = min([f for f in (failure, per_step) if f], key=lambda f: f["step"], default=None)
    if failure:
        _unstable(folder, scene, base, series, dumped, rc.dt, failure)
    folder.write_series(series)
    folder.write_state("initial", state_frame(scene, make_state(scene)))
    folder.write_state("final", _state_from_frame(scene, final))
    if fr is not None:
        frames = np.stack([fr.x[keep], fr.y[keep], fr.vx[keep], fr.vy[keep], fr.omega[keep]], axis=1)
        folder.write_trajectory(frames, fr.step[keep] * rc.dt)
    last = int(series["step"].iloc[-1]) if len(series) else 0
    meta = base | {
        "steps": last if status == "separated" else deck.total, "steps_run": deck.total, "samples": len(series),
        "wall_s": th.loop_s, "setup_s": elapsed - th.loop_s, "engine_version": th.version, "status": status,
        "failure": None,
    }
    folder.write_meta(meta)
    return RunResult(folder.path, status, series, meta, discarded=discarded)


@dataclass(frozen=True)
class _Deck:
    """What an engine run was given: its data file and input script, the
    steps, the steps per sample and the neighbour skin (m)."""

    data: str
    script: str
    total: int
    every: int
    skin: float


def _write_deck(scene: Scene, desc: Engine, rc, work: Path) -> _Deck:
    """Write the engine's data file and input script into ``work``."""
    total = int(round(scene.duration / rc.dt))
    every = max(1, int(round(scene.sample_interval / rc.dt)))
    skin = config.SKIN_FRACTION * float(min(scene.particles.d))
    dump_every = every * scene.run.trajectory_every if "trajectory" in scene.observables else 0
    deck = _Deck(desc.deck.data_file(scene), desc.deck.input_script(scene, dt=rc.dt, steps=total, every=every, skin=skin,
                                                                   dump_every=dump_every), total, every, skin)
    atomic_write_text(work / desc.runner.DATA, deck.data)
    atomic_write_text(work / desc.runner.INPUT, deck.script)
    return deck


def _engine_samples(scene: Scene, desc: Engine, deck: _Deck, work: Path, dt: float, nan_ledger: dict):
    """The engine's sample table read back: (thermo, raw samples, series, status)."""
    try:
        th = read_thermo(work / desc.runner.LOG)
    except ValueError as e:
        raise EngineError(f"{desc.name}: {e} (log kept in {work})") from None
    _check_initial(scene, work / "initial.lammpstrj", desc.name)  # reads with read_dump: written before any step
    steps, raws = raw_samples(scene, th, deck.every, dt)
    series, status = _engine_series(scene, steps, raws, nan_ledger, dt)
    return th, raws, series, status


def _engine_dumps(scene: Scene, desc: Engine, work: Path, series: pd.DataFrame, status: str, dt: float,
                  nan_ledger: dict, folder, base: dict):
    """The engine's dumps read back: (final frame, trajectory or None, the
    trajectory's frames up to the last sample, [(step, frame)] for the
    guards).  A run that lost discs without an error (LIGGGHTS) ends here,
    unstable."""
    last = int(series["step"].iloc[-1]) if len(series) else 0
    try:
        final = _read(work / "final.lammpstrj", desc.name, scene)
        fr = _read(work / "traj.lammpstrj", desc.name, scene) if "trajectory" in scene.observables else None
    except LostDiscs as e:
        failure = _guard(scene, series, [], dt, nan_ledger["ke0"]) or {
            "step": last, "t": last * dt, "code": OVERLAP, "reason": f"{e} (by the end of the run)"}
        _unstable(folder, scene, base, series, [], dt, failure)
    dumped = [(int(final.step[-1]), final)]
    keep = None
    if fr is not None:
        keep = fr.step <= last
        dumped = [(int(fr.step[k]), _frame(fr, k)) for k in np.flatnonzero(keep)] + dumped
        if status == "separated":
            hit = np.flatnonzero(fr.step == last)
            if hit.size:
                final = _frame(fr, int(hit[0]))
    return final, fr, keep, dumped


def _failed_engine(folder, scene: Scene, engine: str, base: dict, log: Path, proc, every: int, dt: float,
                   nan_ledger: dict) -> None:
    """An engine that exited with an error: lost discs are its own sign of
    an instability (the native guard's exit status: the samples before it
    are kept, the run is unstable); anything else is an EngineError."""
    error = _last_error(log, proc.stderr)
    if "Lost atoms" not in error:
        raise EngineError(f"{engine}: exited with status {proc.returncode}: {error} (log kept in {log.parent})")
    try:
        steps, raws = raw_samples(scene, read_thermo(log), every, dt)
    except ValueError:
        steps, raws = [], []
    rows = [_row(scene, raw | nan_ledger, step, dt) for step, raw in zip(steps, raws)]
    step = (int(steps[-1]) if len(steps) else 0) + every  # the engine checks at its sample steps
    _unstable(folder, scene, base, series_frame(rows, scene), [], dt,
              {"step": step, "t": step * dt, "code": OVERLAP,
               "reason": f"{engine}: {error} (detected at the sample step)"})


def _engine_series(scene: Scene, steps, raws, nan_ledger: dict, dt: float) -> tuple[pd.DataFrame, str]:
    """The series of the engine's samples, and "separated" where the native
    rule stops a two-body run (its contact has ended), else "completed"."""
    rows = []
    touched = False
    for step, raw in zip(steps, raws):
        raw.update(nan_ledger)
        rows.append(_row(scene, raw, step, dt))
        touched = touched or raw["contact_ends"] > 0
        if scene.run.stop_at_separation and touched and raw["contact_ends"] == 0:
            return series_frame(rows, scene), "separated"  # the native rule, applied to the engine's samples
    return series_frame(rows, scene), "completed"


def loop_time(scene: Scene, engine: str, work: str | Path, *, dt: float | None = None,
              timeout: float | None = None) -> dict:
    """Run ``scene`` with ``engine``'s bare deck (no per-step reduction, guard
    or sample table: ``reductions=False``) in the folder ``work``, for
    ``make bench``'s engine throughput.  Nothing is sampled or guarded, so
    this is a timing, not a result: it writes no run folder.

    Returns ``wall_s`` (the engine's loop time, s), ``steps`` and ``final``
    (the final state, as in a run folder's final_state.csv).  Raises as
    :func:`run` does.
    """
    desc = ENGINES[engine]
    deck, runner = desc.deck, desc.runner
    rc = resolve(scene, desc, dt=dt, params={}, allow_unstable_dt=False)
    _check(scene, desc)
    exe = runner.executable()
    if exe is None:
        raise EngineUnavailable(f"{engine}: not installed on this machine; {runner.HINT}")
    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    total = int(round(scene.duration / rc.dt))
    skin = config.SKIN_FRACTION * float(min(scene.particles.d))
    script = deck.input_script(scene, dt=rc.dt, steps=total, every=total, skin=skin, reductions=False)
    atomic_write_text(work / runner.DATA, deck.data_file(scene))
    atomic_write_text(work / runner.INPUT, script)
    proc = _start(runner, runner.command(exe), work, timeout)
    log = work / runner.LOG
    if proc.returncode != 0:
        raise EngineError(f"{engine}: exited with status {proc.returncode}: {_last_error(log, proc.stderr)} "
                          f"(log kept in {work})")
    wall, steps = read_loop_time(log)
    if steps != total:
        raise EngineError(f"{engine}: the bare deck ran {steps} of {total} steps (log kept in {work})")
    final = _state_from_frame(scene, _read(work / "final.lammpstrj", engine, scene))
    return {"wall_s": wall, "steps": steps, "final": final}


class LostDiscs(EngineError):
    """An engine's dump holds fewer discs than the scene: they were lost (an instability)."""


def _row(scene: Scene, raw: dict, step: int, dt: float) -> list[float]:
    row = series_row(raw, step=step, dt=dt, rate=scene.boundary.rate, height=scene.boundary.height,
                     area=scene.region_area, n_interior=scene.n_interior)
    return [row[c] for c in SERIES_COLUMNS]


def _guard(scene: Scene, series: pd.DataFrame, dumped: list, dt: float, ke0: float) -> dict | None:
    """The native instability guards, as far as an engine's output shows them.

    At every sample end: non-finite stresses or energies, and kinetic energy
    above ENERGY_GROWTH_FACTOR times (initial kinetic energy + the rows'
    work) (the engines report no elastic energy; a valid start has none).
    At every dumped frame (the trajectory when asked, the final state): the
    largest overlap over the smaller radius of its pair against
    MAX_OVERLAP_FRACTION.  Returns the earliest failure (step, t, code,
    reason), or None.  Overlaps between dumps are not seen."""
    found = []
    if len(series):
        k = (series.ke_trans + series.ke_rot).to_numpy(float)
        w = series.work.to_numpy(float)
        bad = ~np.isfinite(series[["ke_trans", "ke_rot", "work", "momentum_x", "momentum_y"]].to_numpy(float)).all(axis=1)
        grew = k > config.ENERGY_GROWTH_FACTOR * (ke0 + np.maximum(w, 0.0)) + 1e-300
        steps = series.step.to_numpy()
        for mask, code in ((bad, NONFINITE), (grew, ENERGY)):
            if mask.any():
                found.append((int(steps[np.argmax(mask)]), code))
    for step, fr in dumped:
        x, y = fr.x[-1], fr.y[-1]
        if not (np.isfinite(x).all() and np.isfinite(y).all()):
            found.append((step, NONFINITE))
        elif _overlap_fraction(scene, x, y) > config.MAX_OVERLAP_FRACTION:
            found.append((step, OVERLAP))
    if not found:
        return None
    step, code = min(found)
    return {"step": step, "t": step * dt, "code": int(code),
            "reason": STATUS_TEXT[code] + " (checked at the engine's sample ends and dumps)"}


def _overlap_fraction(scene: Scene, x: np.ndarray, y: np.ndarray) -> float:
    """The largest contact overlap over the smaller radius of its pair in one
    frame (positions (N,), m); 0 without contacts."""
    p = scene.particles.arrays()
    r = 0.5 * p["d"]
    i, j, off = pairs_within(x, y, r, p["wall"], scene.domain.length, 0.0)
    if not len(i):
        return 0.0
    xw = np.mod(x, scene.domain.length) if scene.domain.periodic else x
    return float(((r[i] + r[j] - np.hypot(xw[i] - xw[j] - off, y[i] - y[j])) / np.minimum(r[i], r[j])).max())


def _per_step_guard(scene: Scene, desc: Engine, steps: np.ndarray, values: np.ndarray, every: int, dt: float,
                    replay, before: int | None) -> dict | None:
    """The overlap guard at every step, from the per-sample extreme of the
    engine's per-step reduction (``desc.guard``; docs/engines.md).

    With f = MAX_OVERLAP_FRACTION, a pair overlaps by more than f times its
    smaller radius exactly when its centre distance is below its larger
    radius + (1 - f) times its smaller one.  So a centre distance below
    (2 - f) r_min, or an overlap above f r_max (radii over the scene), is a
    failure whatever the pair: the sample fails.  An overlap between f r_min
    and f r_max may or may not be one.  The undecided samples before the
    first sure one (and before ``before``), and that one, are replayed with
    a dump at every step (``replay(windows)`` -> the first failing step or
    None) and checked exactly, which also gives the failing step.  Valid
    contacts of unequal discs lie at centre distances below (2 - f) r_max,
    so a distance guard leaves no sample undecided and misses the failures
    between the bounds.  Returns the failure (step, t, code, reason) or None."""
    f = config.MAX_OVERLAP_FRACTION
    r = 0.5 * np.asarray(scene.particles.d, dtype=float)
    if desc.guard == "distance":
        sure, unsure = values < (2.0 - f) * r.min(), np.zeros(len(values), bool)
    else:
        sure, unsure = values > f * r.max(), values > f * r.min()
    end = int(steps[np.argmax(sure)]) if sure.any() else None
    stop = min((s for s in (end, before) if s is not None), default=np.iinfo(np.int64).max)
    check = steps[unsure & ~sure & (steps < stop)].tolist() + ([end] if end is not None and end == stop else [])
    step = replay([(int(s) - every + 1, int(s)) for s in check]) if check else None
    how = "replaying the engine with a dump at every step of the samples its per-step overlap check flagged"
    if step is not None:
        return {"step": step, "t": step * dt, "code": int(OVERLAP), "reason": f"{STATUS_TEXT[OVERLAP]} (found by {how})"}
    if end is None or end != stop:
        return None  # no sure failure, or only after the one the caller has
    return {"step": end, "t": end * dt, "code": int(OVERLAP), "reason": STATUS_TEXT[OVERLAP] + (
        f" (the engine's per-step {desc.guard} check, in the sample ending at this step)")}


def _replay_batches(windows: list[tuple[int, int]], n: int):
    """The reruns of a replay: ``windows`` ((first, last) step, sorted)
    merged where they touch, cut so that no rerun dumps more than
    config.ENGINE_REPLAY_VALUES positions of ``n`` discs, and at most
    config.ENGINE_REPLAY_WINDOWS windows per rerun (each is a term of the
    deck's dump-step expression).  Yields lists of windows."""
    merged: list[tuple[int, int]] = []
    for a, b in windows:
        if merged and a == merged[-1][1] + 1:
            merged[-1] = (merged[-1][0], b)
        else:
            merged.append((a, b))
    frames = max(1, config.ENGINE_REPLAY_VALUES // n)
    batch, used = [], 0
    for a, b in merged:
        for s in range(a, b + 1, frames):
            piece = (s, min(s + frames - 1, b))
            size = piece[1] - piece[0] + 1
            if batch and (used + size > frames or len(batch) >= config.ENGINE_REPLAY_WINDOWS):
                yield batch
                batch, used = [], 0
            batch.append(piece)
            used += size
    if batch:
        yield batch


def _replay(scene: Scene, desc: Engine, exe: str, work: Path, dt: float, every: int, skin: float,
            windows: list[tuple[int, int]]) -> int | None:
    """Rerun the engine (deterministic: the same trajectory) with a dump at
    every step of ``windows`` (in the reruns of :func:`_replay_batches`) and
    return the first step whose overlap fails the guard, or None."""
    for batch in _replay_batches(windows, scene.particles.n):
        script = desc.deck.input_script(scene, dt=dt, steps=batch[-1][1], every=every, skin=skin, replay=batch)
        atomic_write_text(work / "in.replay", script)
        proc = _start(desc.runner, desc.runner.command(exe, "in.replay", "log.replay"), work, None)
        if proc.returncode != 0:
            raise EngineError(f"{desc.name}: the guard's replay failed: {_last_error(work / 'log.replay', proc.stderr)}"
                              f" (log kept in {work})")
        fr = _read(work / "replay.lammpstrj", desc.name, scene)
        (work / "replay.lammpstrj").unlink()
        for i in range(len(fr.step)):
            if _overlap_fraction(scene, fr.x[i], fr.y[i]) > config.MAX_OVERLAP_FRACTION:
                return int(fr.step[i])
    return None


def _unstable(folder, scene: Scene, base: dict, series: pd.DataFrame, dumped: list, dt: float, failure: dict):
    """Write what an unstable engine run keeps (the native rule: the samples
    before the failure, the last good dumped state, meta.json "unstable")
    and raise RunFailed."""
    kept = series[series.step < failure["step"]].reset_index(drop=True)
    last = int(kept.step.iloc[-1]) if len(kept) else 0
    good = [fr for step, fr in dumped if step <= last]
    folder.write_series(kept)
    folder.write_state("initial", state_frame(scene, make_state(scene)))
    good_state = _state_from_frame(scene, good[-1]) if good else state_frame(scene, make_state(scene))
    good_t = float(good[-1].step[-1]) * dt if good else 0.0
    # the last good state is the last frame dumped before the failure; without one it is the initial state
    fail_unstable(folder, base | {"steps": failure["step"], "samples": len(kept), "status": "unstable",
                                  "failure": failure, "wall_s": math.nan, "setup_s": math.nan},
                  good_state, good_t, dumped=bool(good))


def _check(scene: Scene, desc: Engine) -> None:
    """Refuse, before any file is written, what the engine cannot run: a
    scene its deck cannot express, and an adaptive length (a deck runs its
    whole length; it cannot stop on a statistic of the harness)."""
    if scene.run.until_ci > 0:
        raise CannotExpress(f"{desc.name}: run.until_ci = {scene.run.until_ci!r}: an engine runs the whole length "
                            "(set it to 0, or run a native method)")
    desc.deck.check(scene)


def _die_with_parent(parent: int) -> None:
    """In the engine's child process, before it starts: have Linux kill it
    when the process that started it (pid ``parent``) dies, even by
    SIGKILL, so that no orphaned engine keeps writing into a run folder a
    rerun is using.  A parent that died before the request took hold is
    seen as a changed parent pid: the child then exits at once."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return  # not Linux: an interrupt (SIGINT) still stops the engine through subprocess.run
    if os.getppid() != parent:
        os._exit(1)


def _start(runner: ModuleType, command: list[str], work: Path, timeout: float | None
           ) -> subprocess.CompletedProcess:
    """Run an engine's ``command`` in ``work`` to its end (or ``timeout``
    seconds) with the runner's environment, as a direct child of this
    process that dies with it (:func:`_die_with_parent`)."""
    return subprocess.run(command, cwd=work, capture_output=True, text=True, timeout=timeout,
                          env=os.environ | runner.environment(),
                          preexec_fn=functools.partial(_die_with_parent, os.getpid()))


def _read(path: Path, engine: str, scene: Scene):
    """A dump of every disc; a dump that lost discs or cannot be read is the
    engine's failure (LAMMPS drops atoms that leave a fixed boundary)."""
    try:
        fr = read_dump(path)
    except (OSError, ValueError) as e:
        raise EngineError(f"{engine}: unreadable output {path.name} ({e}); discs lost? (log kept in {path.parent})") \
            from None
    if fr.x.shape[1] != scene.particles.n:
        raise LostDiscs(f"{engine}: {path.name} holds {fr.x.shape[1]} of {scene.particles.n} discs "
                          f"(lost; log kept in {path.parent})")
    return fr


def kinetic0(scene: Scene) -> float:
    """Kinetic energy (J) of the scene's interior discs at the start
    (translation and spin; the rows are driven, not counted)."""
    p = scene.particles.arrays()
    pp = particle_params(scene)
    inner = p["wall"] == 0
    return float(np.sum(0.5 * pp["m"][inner] * (p["vx"][inner] ** 2 + p["vy"][inner] ** 2)
                        + 0.5 * pp["inertia"][inner] * p["omega"][inner] ** 2))


def _frame(fr, k: int):
    return type(fr)(fr.step[k:k + 1], fr.x[k:k + 1], fr.y[k:k + 1], fr.vx[k:k + 1], fr.vy[k:k + 1],
                    fr.omega[k:k + 1], fr.radius[k:k + 1], fr.mass[k:k + 1])


def _state_from_frame(scene: Scene, fr) -> pd.DataFrame:
    p = scene.particles.arrays()
    L = scene.domain.length
    x = np.mod(fr.x[-1], L) if L > 0 else fr.x[-1]
    return pd.DataFrame({"id": np.arange(len(x)), "x": x, "y": fr.y[-1], "vx": fr.vx[-1], "vy": fr.vy[-1],
                         "omega": fr.omega[-1], "d": 2.0 * fr.radius[-1], "m": fr.mass[-1],
                         "boundary": (p["wall"] != 0).astype(int), "wall": p["wall"]})


def _check_initial(scene: Scene, path: Path, engine: str) -> None:
    """The engine must have read exactly the scene's initial state."""
    fr = read_dump(path)
    p = scene.particles.arrays()
    pp = particle_params(scene)
    L = scene.domain.length
    x = np.mod(p["x"], L) if L > 0 else p["x"]
    for name, got, want in (("x", fr.x[0], x), ("y", fr.y[0], p["y"]), ("vx", fr.vx[0], p["vx"]),
                            ("omega", fr.omega[0], p["omega"]), ("radius", fr.radius[0], 0.5 * p["d"])):
        if not np.allclose(got, want, rtol=1e-15, atol=1e-15 * (np.abs(want).max() + 1e-300)):
            raise EngineError(f"{engine}: the engine's initial {name} differs from the scene's (deck writer fault)")
    merr = np.abs(fr.mass[0] - pp["m"]) / pp["m"]
    if merr.max() > 1e-12:
        raise EngineError(f"{engine}: masses differ from the sphere masses of eq. 24 by {merr.max():.2e}")
