"""File output that never leaves a half-written file: write a sibling temporary
file, flush it to disk, then rename it over the target (atomic on POSIX)."""
from __future__ import annotations

import hashlib
import json
import os
import stat
import tempfile
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pandas as pd


def _atomic(path: str | Path, write: Callable[[Any], None], mode: str, permissions: int | None = None) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        # mkstemp creates 0600; give the file the mode an ordinary open() would (umask applied),
        # or the one asked for (the file it replaces: write_named_file)
        os.chmod(tmp, 0o666 & ~_umask() if permissions is None else permissions)
        with os.fdopen(fd, mode) as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as e:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(e, OSError) and e.filename is None:  # a failed write or flush (disk full): name the file
            raise OSError(e.errno, e.strerror, str(path)) from e
        raise
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_text(path: str | Path, text: str) -> Path:
    return _atomic(path, lambda fh: fh.write(text), "w")


def write_named_file(path: str | Path, text: str) -> Path:
    """Write ``text`` where a user pointed (``dgem scene -o``): a regular file
    (keeping its permissions; a hard link to it is not kept, as by any
    atomic replacement) or a new path atomically; through a symlink to its target, atomically
    there, the link kept; a stream (a FIFO, or a character device such as
    /dev/null or /dev/stdout) directly, since renaming over it would replace
    the device with a file.  Anything else (a directory, a socket, a block
    device) raises IsADirectoryError or ValueError before anything is
    written.  A failed write names the file (OSError.filename)."""
    mode = check_named_file(path)
    if mode is None or stat.S_ISREG(mode):  # a symlink's target, however deep; a file keeps its permissions
        return _atomic(Path(os.path.realpath(path)), lambda fh: fh.write(text), "w",
                       None if mode is None else stat.S_IMODE(mode))
    try:
        with open(path, "w") as fh:
            fh.write(text)
    except OSError as e:  # the stream's own error (ENOSPC on /dev/full), with the name the user gave
        raise OSError(e.errno, e.strerror, str(path)) from e
    return Path(path)


def check_named_file(path: str | Path) -> int | None:
    """What :func:`write_named_file` will write ``path`` as, checked before
    any work: its mode (links followed), or None for a new path; a directory
    raises IsADirectoryError, a socket or a block device ValueError."""
    try:
        # the path as given, links followed: /dev/stdout's target on a pipe (/proc/self/fd/1 ->
        # "pipe:[N]") is no name realpath can give, but the stream is there to write
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return None
    if stat.S_ISDIR(mode):
        raise IsADirectoryError(21, "is a directory", str(path))
    if not (stat.S_ISREG(mode) or stat.S_ISFIFO(mode) or stat.S_ISCHR(mode)):
        raise ValueError(f"{path}: not a regular file, a symlink to one, a FIFO or a character device")
    return mode


def atomic_write_json(path: str | Path, obj: Any) -> Path:
    return atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True, default=_json_default) + "\n")


def atomic_write_csv(path: str | Path, frame: pd.DataFrame) -> Path:
    # repr-exact floats so that a reader recovers the written values
    return atomic_write_text(path, frame.to_csv(index=False, float_format="%.17g"))


def atomic_write_npz(path: str | Path, **arrays: np.ndarray) -> Path:
    return _atomic(path, lambda fh: np.savez(fh, **arrays), "wb")


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def sha256_file(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes (read in 1 MiB blocks)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
