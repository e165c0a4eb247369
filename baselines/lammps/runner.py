"""Runs LAMMPS.

Choice: the wheel's ``lmp`` executable in a subprocess, not the in-process
``lammps`` Python module.  A subprocess isolates the harness from an engine
crash or MPI abort (a blown-up run cannot take a campaign down with it), the
engine's log stays on disk for the user, the engine's own "Loop time" is the
clean run-time figure, and the same runner shape serves LIGGGHTS, which has
no Python module.

The wheel's ``lmp`` on PATH is a Python launcher that starts the real
binary as its own child; the harness runs that binary directly instead, so
that the engine is its own child process (the parent-death signal that
stops an engine when ``dgem`` is killed reaches only a direct child) and
no interpreter start-up is added to each run.  The binary needs the MPICH
wheel's ``libmpi.so.12`` on the loader path, which :func:`environment`
gives it, as the launcher would.
"""
from __future__ import annotations

import importlib.metadata
import importlib.util
import os
import shutil
import sys
from pathlib import Path

DATA, INPUT, LOG = "data.lmp", "in.lmp", "log.lammps"


def executable() -> str | None:
    """The LAMMPS binary of the pinned wheel (inside its ``lammps`` package),
    else an ``lmp`` beside python or on PATH."""
    spec = importlib.util.find_spec("lammps")
    for folder in (spec.submodule_search_locations or []) if spec else []:
        binary = Path(folder) / "lmp"
        if binary.is_file() and os.access(binary, os.X_OK):
            return str(binary)
    here = Path(sys.executable).with_name("lmp")
    return str(here) if here.exists() else shutil.which("lmp")


def environment() -> dict[str, str]:
    """Variables to add to the engine's environment: the folder of the MPICH
    wheel's ``libmpi.so`` appended to ``LD_LIBRARY_PATH`` (none without it)."""
    try:
        files = importlib.metadata.files("mpich") or []
    except importlib.metadata.PackageNotFoundError:
        return {}
    for f in files:
        if "libmpi.so" in f.name:
            folder = str(Path(f.locate()).resolve().parent)
            current = os.environ.get("LD_LIBRARY_PATH", "")
            return {"LD_LIBRARY_PATH": f"{current}:{folder}" if current else folder}
    return {}


def command(exe: str, script: str = INPUT, log: str = LOG) -> list[str]:
    return [exe, "-in", script, "-log", log, "-screen", "none", "-nocite"]


HINT = ("install the pinned wheel with `make setup` (lammps[mpi] from requirements.lock), or "
        "`pip install 'dgem-harness[engines]'`")
