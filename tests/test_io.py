"""dgem.io: a failed atomic write leaves nothing behind and names its file."""
from __future__ import annotations

import errno
import os

import pytest

from dgem import io


def test_a_failed_write_names_the_file_and_leaves_no_temporary(tmp_path, monkeypatch):
    target = tmp_path / "series.csv"
    target.write_text("old")

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(OSError) as info:
        io.atomic_write_text(target, "new")
    assert info.value.errno == errno.ENOSPC and info.value.filename == str(target)
    assert target.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["series.csv"]


def test_named_file_refuses_a_socket_before_writing(tmp_path):
    import socket

    path = tmp_path / "sock"
    with socket.socket(socket.AF_UNIX) as s:
        s.bind(str(path))
        with pytest.raises(ValueError, match="not a regular file, a symlink to one, a FIFO or a character device"):
            io.write_named_file(path, "x")
