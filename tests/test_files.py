"""The one atomic-write helper: whole files or none, the user's file mode, stale debris."""

from __future__ import annotations

import os

import pytest

from pipeline.files import FILE_MODE, atomic_path, atomic_write_bytes, remove_stale_temps


def test_atomic_write_replaces_and_cleans_up(tmp_path):
    target = tmp_path / "out.txt"
    atomic_write_bytes(target, b"old")
    atomic_write_bytes(target, b"new")
    assert target.read_bytes() == b"new"
    with pytest.raises(TypeError):
        atomic_write_bytes(target, "not bytes")
    assert target.read_bytes() == b"new"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]


def test_files_get_the_mode_of_any_new_file(tmp_path):
    """Not mkstemp's 0600: a report is readable by whoever may read the checkout."""
    target = atomic_write_bytes(tmp_path / "fig.png", b"x", fsync=True)
    plain = tmp_path / "plain"
    plain.write_bytes(b"x")
    assert target.stat().st_mode & 0o777 == plain.stat().st_mode & 0o777 == FILE_MODE


def test_an_interrupted_write_leaves_the_old_file(tmp_path):
    target = tmp_path / "t.bin"
    target.write_bytes(b"old")
    with pytest.raises(KeyboardInterrupt), atomic_path(target) as tmp:
        tmp.write_bytes(b"half")
        raise KeyboardInterrupt
    assert target.read_bytes() == b"old" and os.listdir(tmp_path) == ["t.bin"]


def test_stale_temps_are_swept_and_nothing_else(tmp_path):
    (tmp_path / "a").mkdir()
    stale = tmp_path / "a" / ".metrics.parquet.0123abcd.tmp"
    stale.write_bytes(b"debris of a killed writer")
    keep = [tmp_path / "a" / "metrics.parquet", tmp_path / "a" / "notes.tmp"]
    for path in keep:
        path.write_bytes(b"keep")
    assert remove_stale_temps(tmp_path) == 1
    assert not stale.exists() and all(p.exists() for p in keep)
