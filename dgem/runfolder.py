"""The run folder: the one place that knows its files, their layout and dtypes.

Every backend (native integrators and engines) writes a run through a
:class:`RunFolder`, and every reader (analysis, figures, bench, stress,
tests) reads it through one.  Writes are atomic (``dgem.io``); readers load
what they need and close the file before returning.

Schema (one folder per run)::

    series.csv           one row per sample, columns observables.SERIES_COLUMNS;
                         "step" int64, every other column float64 (N/m, J, ...),
                         columns of observables the scene did not ask for NaN
    initial_state.csv    one row per disc: id, x (wrapped into [0, L)), y, vx,
    final_state.csv      vy, omega, d, m, boundary (0/1), wall (-1/0/+1)
    last_good_state.csv  (unstable runs only) the state at the last complete sample
    trajectory.npz       when the scene asks for "trajectory": t (S,) s and
                         x, y, vx, vy, omega (S, N), x wrapped into [0, L)
    checkpoint.npz       while a native run is unfinished: its arrays (run.py)
    meta.json            written last: scene, method, law, dt, params, key,
                         status ("completed", "separated", "unstable"),
                         steps, samples, wall_s, setup_s, versions, ...,
                         for an adaptive run (run.until_ci) "until_ci"
                         (target, reached, stopped, steps_cap, strain_cap)
                         and "steady_from" (its steady window's start, a
                         fraction of its samples),
                         "files": the manifest, {path: [bytes, sha256]}
                         of every other file of the run (engine/ included,
                         the checkpoint not), and "seal": the SHA-256 of
                         all the rest (:func:`seal`)
    engine/              engine runs: data file, input script, log, dumps
    .lock                held (flock) by the one process writing the folder,
                         which wrote its pid there (:meth:`RunFolder.lock`)
    derived/NAME.json    results other code computed from the finished run
                         (the analysis's summary, the campaign cache's
                         check), each with the hash of that code and the
                         run's fingerprint (sha256 of meta.json, stat stamps
                         of its files); not in the manifest, never served
                         for another meta.json, other code or rewritten
                         files (:meth:`RunFolder.derived`)

A run is finished when meta.json has a finished status and the run key the
caller expects, its seal matches its content, its manifest lists every file
of the run on disk (and both states), every file of the manifest is there
with the size and checksum it lists, and series.csv holds the samples
meta.json promises
(:meth:`RunFolder.check` says which of these fails).  Before a run writes
anything, :meth:`RunFolder.prepare` removes meta.json and then every file of
the schema left by an earlier run (never a file the schema does not name),
so a folder never mixes two runs' files.
"""
from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import json
import os
import shutil
import zipfile
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .io import atomic_write_csv, atomic_write_json, atomic_write_npz, sha256_file

STATE_COLUMNS = ("id", "x", "y", "vx", "vy", "omega", "d", "m", "boundary", "wall")
FINISHED = ("completed", "separated")
#: which state file: initial, final, last_good
STATES = {"initial": "initial_state.csv", "final": "final_state.csv", "last_good": "last_good_state.csv"}


def array_digest(arrays: dict[str, np.ndarray]) -> str:
    """SHA-256 of named arrays: each name, dtype, shape and bytes, in name
    order (a checkpoint's seal, as :func:`seal` is meta.json's)."""
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def seal(meta: dict[str, Any]) -> str:
    """SHA-256 of meta.json's content but its seal, canonically serialised
    (sorted keys; floats as Python writes them, which reads back to the same
    value): meta.json seals itself, and an edit to any field (method, dt,
    law, steps, a scene value, the manifest) is seen."""
    body = {k: v for k, v in meta.items() if k != RunFolder.SEAL}
    return hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


@dataclass(frozen=True)
class Trajectory:
    """Sampled per-disc state: t (S,) s; x, y (S, N) m; vx, vy (S, N) m/s; omega (S, N) rad/s."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    omega: np.ndarray

    @property
    def frames(self) -> int:
        return len(self.t)


class FolderBusy(RuntimeError):
    """Another process holds the run folder's lock."""


class RunFolder:
    """Reader and writer of one run folder (schema in the module docstring)."""

    SERIES = "series.csv"
    META = "meta.json"
    SEAL = "seal"  # meta.json's field holding the digest of the rest (:func:`seal`)
    DIGEST = "digest"  # the checkpoint's array holding the digest of the others (:func:`array_digest`)
    TRAJECTORY = "trajectory.npz"
    CHECKPOINT = "checkpoint.npz"
    ENGINE = "engine"
    DERIVED = "derived"
    LOCK = ".lock"

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._lock = None  # the open lock file while this process writes the folder

    def lock(self) -> "RunFolder":
        """Take the folder for this process alone (an exclusive flock on
        ``.lock``, which then holds this pid), or raise :class:`FolderBusy`
        naming the process that holds it.  The kernel drops a flock when its
        process dies, however it dies: a lock left by a killed writer is
        taken over without a stale-lock rule.  Held until :meth:`unlock`."""
        if self._lock is not None:
            return self
        self.path.mkdir(parents=True, exist_ok=True)
        fh = open(self.path / self.LOCK, "a+")
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            if e.errno not in (errno.EAGAIN, errno.EACCES):
                fh.close()
                raise
            fh.seek(0)
            holder = fh.read().strip() or "unknown"
            fh.close()
            raise FolderBusy(f"{self.path}: another run is writing this folder (pid {holder}); wait for it, "
                             "or give another --out") from None
        try:
            fh.seek(0)
            fh.truncate()
            fh.write(f"{os.getpid()}\n")
            fh.flush()
        except OSError as e:  # a full disk: name the file, as every other write does
            with contextlib.suppress(OSError):  # closing flushes the same bytes again
                fh.close()
            raise OSError(e.errno, e.strerror, str(self.path / self.LOCK)) from e
        self._lock = fh
        return self

    def foreign(self) -> list[str]:
        """What the folder holds that is not a run's: every entry but the
        schema's files, the lock and temporary files; engine/ and derived/
        count as a run's only beside its meta.json (a run written before
        folders were locked)."""
        ours = {self.META, self.SERIES, self.TRAJECTORY, self.CHECKPOINT, self.LOCK, *STATES.values()}
        if not self.path.is_dir():
            return []
        if (self.path / self.META).is_file():
            ours |= {self.engine_dir.name, self.DERIVED}
        return sorted(p.name for p in self.path.iterdir()
                      if p.name not in ours and not (p.name.startswith(".") and p.name.endswith(".tmp")))

    def unlock(self) -> None:
        """Release :meth:`lock` (the file stays: removing it would race a
        process that opened it to wait)."""
        if self._lock is not None:
            fh, self._lock = self._lock, None
            fcntl.flock(fh, fcntl.LOCK_UN)
            fh.close()

    def __repr__(self) -> str:
        return f"RunFolder({str(self.path)!r})"

    def __fspath__(self) -> str:
        return str(self.path)

    @property
    def engine_dir(self) -> Path:
        return self.path / self.ENGINE

    def has(self, name: str) -> bool:
        return (self.path / name).exists()

    # ---- readers -----------------------------------------------------------
    def meta(self) -> dict[str, Any]:
        return json.loads((self.path / self.META).read_text())

    def series(self) -> pd.DataFrame:
        # dtypes given to the parser: the same frame as parsing then converting, in half the time
        return pd.read_csv(self.path / self.SERIES, dtype=defaultdict(lambda: np.float64, step=np.int64))

    def state(self, which: str = "final") -> pd.DataFrame:
        return pd.read_csv(self.path / STATES[which])

    def has_trajectory(self) -> bool:
        return self.has(self.TRAJECTORY)

    def trajectory(self) -> Trajectory:
        with np.load(self.path / self.TRAJECTORY, allow_pickle=False) as z:
            return Trajectory(*(np.array(z[k]) for k in ("t", "x", "y", "vx", "vy", "omega")))

    def check(self, key: str) -> tuple[tuple[dict[str, Any], pd.DataFrame] | None, str]:
        """``((meta, series), "")`` for a finished run with this key whose
        files all match the manifest, else ``(None, why)``: one line naming
        what is wrong ("" when the folder holds no run at all)."""
        if not self.has(self.META):
            left = [n for n in (self.SERIES, self.TRAJECTORY, *STATES.values()) if self.has(n)]
            if left or self.engine_dir.is_dir():
                return None, f"no meta.json beside {left[0] if left else 'engine/'} (a run that did not finish, " \
                             "or its manifest removed)"
            return None, ""
        if not (self.path / self.META).is_file():  # a FIFO would block the read, a link to /dev/zero never end it
            return None, "meta.json is not a regular file"
        try:
            meta = self.meta()
        except (OSError, ValueError) as e:
            return None, f"meta.json unreadable ({type(e).__name__})"
        if not isinstance(meta, dict):
            return None, "meta.json is not a run's"
        if meta.get("key") != key:
            return None, f"another run (key {str(meta.get('key'))[:20]}, wanted {key})"
        if meta.get("status") not in FINISHED:
            return None, f"run not finished (status {meta.get('status')!r})"
        files = meta.get("files")
        if not isinstance(files, dict) or self.SERIES not in files:
            return None, "no manifest of its files (an older or damaged meta.json)"
        if meta.get(self.SEAL) != seal(meta):
            return None, "meta.json edited since it was written (its seal does not match its content)"
        unlisted = self.unlisted(files, meta)
        if unlisted:
            return None, f"{unlisted[0]} is not in the manifest"
        for name, entry in sorted(files.items()):
            why = self._verify(name, entry)
            if why:
                return None, why
        try:
            series = self.series()
            samples = int(meta["samples"])
        except (OSError, ValueError, KeyError, TypeError) as e:
            return None, f"series.csv unreadable ({type(e).__name__})"
        if len(series) != samples:
            return None, f"series.csv holds {len(series)} samples, meta.json promises {samples}"
        return (meta, series), ""

    def unlisted(self, files: dict, meta: dict[str, Any]) -> list[str]:
        """The run's files that its manifest ``files`` leaves out: every file of
        the schema on disk (meta.json and the checkpoint aside), every file
        under engine/, and the states a finished run always has."""
        names = [self.SERIES, self.TRAJECTORY, *STATES.values()]
        present = [n for n in names if (self.path / n).is_file()]
        if self.engine_dir.is_dir():
            present += [p.relative_to(self.path).as_posix() for p in sorted(self.engine_dir.rglob("*"))
                        if p.is_file() and not p.name.endswith(".tmp")]
        if meta.get("status") in FINISHED:
            present += [STATES["initial"], STATES["final"]]
        return sorted({n for n in present if n not in files})

    def finished(self, key: str) -> tuple[dict[str, Any], pd.DataFrame] | None:
        """(meta.json, series) of a finished, intact run with this key, else None."""
        return self.check(key)[0]

    def _verify(self, name: str, entry) -> str:
        """Why the file ``name`` does not match its manifest entry ("" when it does)."""
        path = self.path / name
        try:
            size, digest = int(entry[0]), str(entry[1])
        except (TypeError, ValueError, IndexError, KeyError):
            return f"manifest entry of {name} damaged"
        if not path.is_file():
            return f"{name} missing"
        if path.stat().st_size != size:
            return f"{name} is {path.stat().st_size} bytes, the manifest says {size}"
        if sha256_file(path) != digest:
            return f"{name} differs from the checksum in the manifest"
        return ""

    def derived(self, name: str, code: str) -> Any:
        """The result ``name`` that code of hash ``code`` derived from this run
        (:meth:`write_derived`), or None: when there is none, when other code
        made it, or when the run's :meth:`fingerprint` changed since (a rerun,
        or a file of the run written since), so that a result is served only
        with the files it was computed from."""
        try:
            doc = json.loads((self.path / self.DERIVED / f"{name}.json").read_text())
            if doc["code"] != code or doc["fingerprint"] != self.fingerprint():
                return None
            return doc["value"]
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            return None  # absent or damaged: computed again

    def write_derived(self, name: str, code: str, value: Any) -> None:
        """Store ``value`` (JSON: floats round-trip exactly, NaN included) as
        the result ``name`` of code ``code`` from this finished run."""
        (self.path / self.DERIVED).mkdir(exist_ok=True)
        atomic_write_json(self.path / self.DERIVED / f"{name}.json",
                          {"code": code, "fingerprint": self.fingerprint(), "value": value})

    def fingerprint(self) -> dict[str, Any]:
        """What identifies this finished run's files without reading them:
        the SHA-256 of meta.json (whose manifest fixes every file) and, per
        file of the manifest, [bytes, inode, mtime ns, ctime ns].  Any write
        to a file changes its stamps (an atomic write, a new inode; an edit
        in place, the change time); results derived from the run (here, and
        the report's) are served only while it is unchanged."""
        meta = self.path / self.META
        stamps = {}
        for name in json.loads(meta.read_text())["files"]:
            info = (self.path / name).stat()
            stamps[name] = [info.st_size, info.st_ino, info.st_mtime_ns, info.st_ctime_ns]
        return {"meta_sha256": sha256_file(meta), "files": stamps}

    def manifest(self) -> dict[str, list]:
        """{relative path: [bytes, sha256]} of the run's files: those the schema
        names (but meta.json and the checkpoint) and the engine folder's."""
        names = [self.SERIES, self.TRAJECTORY, *STATES.values()]
        paths = [self.path / n for n in names] + (sorted(self.engine_dir.rglob("*")) if self.engine_dir.exists() else [])
        return {p.relative_to(self.path).as_posix(): [p.stat().st_size, sha256_file(p)] for p in paths
                if p.is_file() and not p.name.endswith(".tmp")}

    def read_checkpoint(self) -> dict[str, np.ndarray] | str | None:
        """The checkpoint's arrays (loaded, file closed); None when absent or
        unreadable, "edited" when its arrays do not give the digest it was
        written with (:func:`array_digest`: a changed value would be resumed
        from, and the run served)."""
        try:
            with np.load(self.path / self.CHECKPOINT, allow_pickle=False) as z:
                arrays = {k: np.array(z[k]) for k in z.files}
        except (OSError, ValueError, EOFError, zipfile.BadZipFile):
            return None
        digest = arrays.pop(self.DIGEST, None)
        if digest is None or digest.shape != (1,) or str(digest[0]) != array_digest(arrays):
            return "edited"
        return arrays

    # ---- writers -----------------------------------------------------------
    def create(self) -> "RunFolder":
        self.path.mkdir(parents=True, exist_ok=True)
        return self

    def prepare(self, *, keep_checkpoint: bool = False) -> "RunFolder":
        """Make the folder ready for a new run: meta.json goes first (so the
        folder is never taken for a finished run while it is cleared), then
        every other file the schema names, the engine folder and leftover
        temporary files; the checkpoint stays only if asked (a resume, which
        checks the checkpoint's key).  Files the schema does not name stay."""
        self.create()
        (self.path / self.META).unlink(missing_ok=True)
        names = [self.SERIES, self.TRAJECTORY, *STATES.values()]
        if not keep_checkpoint:
            names.append(self.CHECKPOINT)
        for name in names:
            (self.path / name).unlink(missing_ok=True)
        for tmp in self.path.glob(".*.tmp"):
            tmp.unlink(missing_ok=True)
        for sub in (self.engine_dir, self.path / self.DERIVED):
            if sub.is_symlink():  # the link goes, never what it points to
                sub.unlink()
            elif sub.exists():
                shutil.rmtree(sub)
        return self

    def write_series(self, frame: pd.DataFrame) -> None:
        atomic_write_csv(self.path / self.SERIES, frame)

    def write_state(self, which: str, frame: pd.DataFrame) -> None:
        if tuple(frame.columns) != STATE_COLUMNS:
            raise ValueError(f"state columns {tuple(frame.columns)}: expected {STATE_COLUMNS}")
        atomic_write_csv(self.path / STATES[which], frame)

    def write_trajectory(self, frames: np.ndarray, t: np.ndarray) -> None:
        """From frames (S, 5, N) of x, y, vx, vy, omega at times t (S,)."""
        atomic_write_npz(self.path / self.TRAJECTORY, x=frames[:, 0], y=frames[:, 1], vx=frames[:, 2],
                         vy=frames[:, 3], omega=frames[:, 4], t=np.asarray(t, dtype=np.float64))

    def write_checkpoint(self, **arrays: np.ndarray) -> None:
        atomic_write_npz(self.path / self.CHECKPOINT, **arrays, **{self.DIGEST: np.array([array_digest(arrays)])})

    def remove_checkpoint(self) -> None:
        (self.path / self.CHECKPOINT).unlink(missing_ok=True)

    def write_meta(self, meta: dict[str, Any]) -> None:
        """Write meta.json with the manifest of the run's files; call it last,
        after every other file of the run."""
        full = {k: v for k, v in meta.items() if k != self.SEAL} | {"files": self.manifest()}
        atomic_write_json(self.path / self.META, full | {self.SEAL: seal(full)})

