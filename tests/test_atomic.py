"""Atomic writes: a failed write leaves the old file and no temporary."""

from __future__ import annotations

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
