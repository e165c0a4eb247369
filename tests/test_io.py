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


def test_named_file_keeps_the_permissions_of_the_file_it_replaces(tmp_path):
    """``dgem scene -o FILE`` over an existing file: new content, the file's
    own mode (here 0640, not the umask's 0644), through a symlink too; a new
    path gets the umask's mode."""
    target = tmp_path / "scene.toml"
    target.write_text("old")
    os.chmod(target, 0o640)
    link = tmp_path / "link.toml"
    link.symlink_to(target)
    for path in (target, link):
        io.write_named_file(path, f"new {path.name}")
        assert target.read_text() == f"new {path.name}" and (target.stat().st_mode & 0o777) == 0o640
    assert link.is_symlink()
    mask = os.umask(0o022)
    try:
        fresh = io.write_named_file(tmp_path / "fresh.toml", "x")
    finally:
        os.umask(mask)
    assert (fresh.stat().st_mode & 0o777) == 0o644
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fresh.toml", "link.toml", "scene.toml"]
