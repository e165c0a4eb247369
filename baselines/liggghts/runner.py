"""Runs LIGGGHTS-PUBLIC 3.8.0 (Debian package ``liggghts``) in a subprocess."""
from __future__ import annotations

import shutil

DATA, INPUT, LOG = "data.lig", "in.lig", "log.liggghts"


def executable() -> str | None:
    return shutil.which("liggghts")


def environment() -> dict[str, str]:
    """Variables to add to the engine's environment: none."""
    return {}


def command(exe: str, script: str = INPUT, log: str = LOG) -> list[str]:
    return [exe, "-in", script, "-log", log, "-screen", "none"]


HINT = ("install it with `apt-get install -y --no-install-recommends liggghts` "
        "(`make setup` does this where apt-get is usable)")
