"""The one atomic-write helper: whole files or none, the user's file mode, stale debris, and
the order of a durable write's calls (write, flush, rename, flush the directory)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from pipeline.files import FILE_MODE, atomic_path, atomic_write_bytes, is_temp, remove_stale_temps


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


def _record_durability_calls(monkeypatch) -> list[tuple]:
    """Record, in order, every ``os.fsync`` (with the path its descriptor was opened on and,
    for a file, its size at that moment) and every ``os.replace``, the real calls made."""
    calls: list[tuple] = []
    opened: dict[int, Path] = {}
    real_open, real_fsync, real_replace = os.open, os.fsync, os.replace

    def open_(path, flags, *args, **kwargs):
        fd = real_open(path, flags, *args, **kwargs)
        opened[fd] = Path(path)
        return fd

    def fsync(fd):
        path = opened.get(fd) or Path(os.readlink(f"/proc/self/fd/{fd}"))
        size = None if path.is_dir() else os.fstat(fd).st_size
        calls.append(("fsync", path, size))
        real_fsync(fd)

    def replace(src, dst, *args, **kwargs):
        calls.append(("replace", Path(src), Path(dst)))
        real_replace(src, dst, *args, **kwargs)

    monkeypatch.setattr(os, "open", open_)
    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(os, "replace", replace)
    return calls


def _write_bytes(target):
    atomic_write_bytes(target, b"durable bytes" * 100, fsync=True)


def _write_table(target):
    from pipeline.store.journal import write_table

    write_table(target, pa.table({"x": np.arange(1000.0)}), {b"k": b"v"})


def _journal_part(target):
    from pipeline.store.journal import Journal

    return Journal(target.parent).append(pa.table({"run_id": ["a", "b"], "x": [1.0, 2.0]}))


@pytest.mark.parametrize("writer", [_write_bytes, _write_table, _journal_part])
def test_a_durable_write_is_flushed_then_published_then_its_directory_flushed(
    tmp_path, monkeypatch, writer
):
    """Every durable writer (``fsync=True``: the study's tables, the journal's parts), its real
    calls recorded: the temporary file, complete (its size then is the published file's), is
    flushed, then renamed over the target, then the directory holding the new entry is
    flushed; nothing else is flushed or renamed."""
    calls = _record_durability_calls(monkeypatch)
    target = writer(tmp_path / "sub" / "out.parquet") or tmp_path / "sub" / "out.parquet"
    monkeypatch.undo()
    assert [c[0] for c in calls] == ["fsync", "replace", "fsync"], calls
    (_, flushed, size), (_, source, published), (_, directory, _) = calls
    assert flushed == source and is_temp(source) and source.parent == target.parent
    assert published == target and size == target.stat().st_size > 0
    assert directory == target.parent
    assert sorted(p.name for p in target.parent.iterdir()) == [target.name]


def test_a_plain_write_is_published_without_flushing(tmp_path, monkeypatch):
    """The report's files (``fsync=False``): one rename, no flush."""
    calls = _record_durability_calls(monkeypatch)
    atomic_write_bytes(tmp_path / "fig.png", b"x")
    monkeypatch.undo()
    assert [c[0] for c in calls] == ["replace"] and calls[0][2] == tmp_path / "fig.png"
