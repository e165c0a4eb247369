"""Runs LAMMPS.

Choice: the wheel's ``lmp`` executable in a subprocess, not the in-process
``lammps`` Python module.  A subprocess isolates the harness from an engine
crash or MPI abort (a blown-up run cannot take a campaign down with it), the
engine's log stays on disk for the user, the engine's own "Loop time" is the
clean run-time figure, and the same runner shape serves LIGGGHTS, which has
no Python module.  (The module would also need ``libmpi.so.12`` from the
venv's lib/ on the loader path, which the launcher sets up itself.)
"""
from __future__ import annotations

import shutil
import sys
from pathlib import Path

DATA, INPUT, LOG = "data.lmp", "in.lmp", "log.lammps"


def executable() -> str | None:
    """The ``lmp`` of this environment (the wheel installs it beside python)."""
    here = Path(sys.executable).with_name("lmp")
    return str(here) if here.exists() else shutil.which("lmp")


def command(exe: str, script: str = INPUT, log: str = LOG) -> list[str]:
    return [exe, "-in", script, "-log", log, "-screen", "none", "-nocite"]


HINT = ("install the pinned wheel with `make setup` (lammps[mpi] from requirements.lock), or "
        "`pip install 'dgem-harness[engines]'`")
