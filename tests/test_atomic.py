"""Atomic writes: a failed write leaves the old file and no temporary."""

from __future__ import annotations

import os
import stat
import tempfile
import threading
from pathlib import Path

import pytest

from flexobs.atomic import atomic_path, write_text_atomic


def test_failed_write_keeps_the_old_file(tmp_path: Path) -> None:
    target = tmp_path / "result.txt"
    write_text_atomic(target, "old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("killed")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["result.txt"]


def test_new_folder_and_permissions(tmp_path: Path) -> None:
    target = write_text_atomic(tmp_path / "a" / "b.txt", "x")
    assert target.read_text() == "x"
    assert target.stat().st_mode & 0o044  # readable by others under the usual umask


def test_unwritable_folder_names_the_target(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(OSError) as exc, atomic_path(blocker / "out.h5"):
        pass
    assert exc.value.filename == str(blocker / "out.h5")


def test_a_folder_is_refused_by_name(tmp_path: Path) -> None:
    folder = tmp_path / "out"
    folder.mkdir()
    with pytest.raises(IsADirectoryError) as exc, atomic_path(folder):
        pass
    assert exc.value.filename == str(folder) and "is a folder" in str(exc.value)
    assert list(folder.iterdir()) == [] and sorted(tmp_path.iterdir()) == [folder]


def test_a_link_is_followed_and_kept(tmp_path: Path) -> None:
    real = tmp_path / "real.txt"
    real.write_text("old")
    link = tmp_path / "link.txt"
    link.symlink_to(real)
    write_text_atomic(link, "new")
    assert link.is_symlink() and real.read_text() == "new"


def test_a_pipe_is_written_in_place(tmp_path: Path) -> None:
    """A FIFO (as ``/dev/stdout`` into a pipe) is written, not replaced by a file."""
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    got: list[bytes] = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_bytes()))
    reader.start()
    write_text_atomic(fifo, "through the pipe")
    reader.join(timeout=10)
    assert got == [b"through the pipe"]
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)


def test_a_read_only_folder_names_the_target(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Folder permissions do not bind a privileged user, so the refusal is stood in for."""

    def refuse(*args: object, **kwargs: object) -> None:
        raise PermissionError(13, "Permission denied", str(tmp_path / ".out.h5.x.tmp"))

    monkeypatch.setattr(tempfile, "mkstemp", refuse)
    with pytest.raises(OSError) as exc, atomic_path(tmp_path / "out.h5"):
        pass
    assert exc.value.filename == str(tmp_path / "out.h5")
    assert exc.value.strerror == "Permission denied"


def test_a_failed_rename_names_the_target(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(src: object, dst: object) -> None:
        raise PermissionError(13, "Permission denied", str(src), None, str(dst))

    monkeypatch.setattr(os, "replace", refuse)
    with pytest.raises(OSError) as exc, atomic_path(tmp_path / "out.txt") as tmp:
        tmp.write_text("x")
    assert exc.value.filename == str(tmp_path / "out.txt")
    assert list(tmp_path.iterdir()) == []  # the temporary file is gone
