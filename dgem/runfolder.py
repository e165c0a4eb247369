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
                         steps, samples, wall_s, setup_s, versions, ...
    engine/              engine runs: data file, input script, log, dumps

A run is finished when meta.json has a finished status and the run key the
caller expects, and series.csv holds the samples meta.json promises.
"""
from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .io import atomic_write_csv, atomic_write_json, atomic_write_npz

STATE_COLUMNS = ("id", "x", "y", "vx", "vy", "omega", "d", "m", "boundary", "wall")
FINISHED = ("completed", "separated")
#: which state file: initial, final, last_good
STATES = {"initial": "initial_state.csv", "final": "final_state.csv", "last_good": "last_good_state.csv"}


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


class RunFolder:
    """Reader and writer of one run folder (schema in the module docstring)."""

    SERIES = "series.csv"
    META = "meta.json"
    TRAJECTORY = "trajectory.npz"
    CHECKPOINT = "checkpoint.npz"
    ENGINE = "engine"

    def __init__(self, path: str | Path):
        self.path = Path(path)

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
        df = pd.read_csv(self.path / self.SERIES)
        return df.astype({c: (np.int64 if c == "step" else np.float64) for c in df.columns})

    def state(self, which: str = "final") -> pd.DataFrame:
        return pd.read_csv(self.path / STATES[which])

    def has_trajectory(self) -> bool:
        return self.has(self.TRAJECTORY)

    def trajectory(self) -> Trajectory:
        with np.load(self.path / self.TRAJECTORY, allow_pickle=False) as z:
            return Trajectory(*(np.array(z[k]) for k in ("t", "x", "y", "vx", "vy", "omega")))

    def finished(self, key: str) -> tuple[dict[str, Any], pd.DataFrame] | None:
        """(meta.json, series) of a finished run with this key whose series.csv
        holds the samples meta.json promises, else None."""
        try:
            meta = self.meta()
            if meta.get("key") != key or meta.get("status") not in FINISHED:
                return None
            series = self.series()
            if len(series) != int(meta["samples"]):
                return None
        except (OSError, ValueError, KeyError, TypeError):
            return None
        return meta, series

    def read_checkpoint(self) -> dict[str, np.ndarray] | None:
        """The checkpoint's arrays (loaded, file closed), or None when absent or unreadable."""
        try:
            with np.load(self.path / self.CHECKPOINT, allow_pickle=False) as z:
                return {k: np.array(z[k]) for k in z.files}
        except (OSError, ValueError, EOFError, zipfile.BadZipFile):
            return None

    # ---- writers -----------------------------------------------------------
    def create(self) -> "RunFolder":
        self.path.mkdir(parents=True, exist_ok=True)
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
        atomic_write_npz(self.path / self.CHECKPOINT, **arrays)

    def remove_checkpoint(self) -> None:
        (self.path / self.CHECKPOINT).unlink(missing_ok=True)

    def write_meta(self, meta: dict[str, Any]) -> None:
        """Write meta.json; call it last, after every other file of the run."""
        atomic_write_json(self.path / self.META, meta)
