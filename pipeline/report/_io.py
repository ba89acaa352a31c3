"""The report's files: every one written through :class:`ReportFiles`, and JSON conversion of
measured values.

A build stages each file it writes as a temporary file beside its target and puts them all in
place together when the build is done (:meth:`ReportFiles.publish`): a disk that fills up,
or a directory that cannot be written, fails the build with one line naming the path
(:class:`~pipeline.errors.StorageError`, exit 4) before any file of the report is replaced,
and no file is ever half-written. What a build reads of its own files (``table1.md`` for the
index, a study's summary) it reads from what it staged.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import io
import json
import math
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from ..files import FILE_MODE, is_temp, temp_path
from ..store.journal import storage_errors

__all__ = [
    "ReportFiles",
    "jsonable",
    "read_summary",
    "save_figure",
    "section_head",
    "write_summary",
]


class ReportFiles:
    """The files one build writes in ``directory``, staged until :meth:`publish`.

    Reads (:meth:`exists`, :meth:`read_text`) see the build's own files as they will be
    once published: staged ones, then the directory's, less those :meth:`remove` d.
    """

    def __init__(self, directory: Path) -> None:
        self.dir = Path(directory)
        self._staged: dict[str, Path] = {}  #: name -> its temporary file
        self._digests: dict[str, str] = {}  #: name -> sha256 of what was staged
        self._removed: set[str] = set()
        #: stem -> a line :func:`save_figure` writes on the figure itself (a study whose
        #: data are not of its committed configuration: the figure says so wherever it goes)
        self.stamps: dict[str, str] = {}
        #: stem -> the last figure :func:`save_figure` staged, for checks of what is drawn
        self.figures: dict[str, Any] = {}

    @classmethod
    @contextlib.contextmanager
    def staging(cls, directory: Path) -> Iterator[ReportFiles]:
        """A build's files: whatever is not published when the block ends is removed."""
        files = cls(directory)
        try:
            yield files
        finally:
            files.discard()

    def write(self, name: str, data: bytes) -> Path:
        """Stage ``data`` as the file ``name``; its path once published."""
        target = self.dir / name
        self._unstage(name)
        tmp = temp_path(target)
        with storage_errors(target):
            try:
                with open(tmp, "xb") as file:
                    file.write(data)
                os.chmod(tmp, FILE_MODE)
            except BaseException:
                tmp.unlink(missing_ok=True)
                raise
        self._staged[name] = tmp
        self._digests[name] = hashlib.sha256(data).hexdigest()
        self._removed.discard(name)
        return target

    def write_text(self, name: str, text: str) -> Path:
        return self.write(name, text.encode("utf-8"))

    def remove(self, name: str) -> None:
        """The file ``name`` goes when the build is published."""
        self._unstage(name)
        self._removed.add(name)

    def exists(self, name: str) -> bool:
        if name in self._staged:
            return True
        return name not in self._removed and (self.dir / name).is_file()

    def read_text(self, name: str) -> str | None:
        """The text of the file ``name`` as the build leaves it, or None."""
        path = self._staged.get(name)
        if path is None:
            if name in self._removed or not (self.dir / name).is_file():
                return None
            path = self.dir / name
        return path.read_text(encoding="utf-8")

    def digest(self, name: str) -> str | None:
        """sha256 of the file ``name`` as the build leaves it (None: none)."""
        if name in self._staged:
            return self._digests[name]
        if name in self._removed:
            return None
        from .freshness import file_digest

        return file_digest(self.dir / name)

    def publish(self, last: str | None = None) -> None:
        """Put every staged file in place and remove those to go; ``last`` (the manifest
        that vouches for the others) is put in place after all of them, once its old
        version is removed first (a build stopped halfway is never vouched for). A target
        that cannot be replaced (a directory in its place) fails it before any is."""
        for name in self._staged:
            target = self.dir / name
            if target.is_dir() and not target.is_symlink():
                with storage_errors(target):
                    raise IsADirectoryError(errno.EISDIR, os.strerror(errno.EISDIR), str(target))
        if last is not None:
            with storage_errors(self.dir / last):
                (self.dir / last).unlink(missing_ok=True)
        for name in [n for n in self._staged if n != last]:
            self._put(name)
        for name in sorted(self._removed):
            with storage_errors(self.dir / name):
                (self.dir / name).unlink(missing_ok=True)
        self._removed.clear()
        if last in self._staged:
            self._put(last)

    def _put(self, name: str) -> None:
        with storage_errors(self.dir / name):
            os.replace(self._staged[name], self.dir / name)
        del self._staged[name]

    def staged(self) -> list[str]:
        """The names of the files staged and not yet put in place."""
        return list(self._staged)

    def discard(self) -> None:
        """Remove the temporary files of what was not published."""
        for name in list(self._staged):
            self._unstage(name)

    def remove_stale_temps(self) -> None:
        """The temporary files a killed build left in the directory (call under its lock)."""
        for path in self.dir.glob(".*.tmp"):
            if is_temp(path) and path not in self._staged.values():
                path.unlink(missing_ok=True)

    def _unstage(self, name: str) -> None:
        tmp = self._staged.pop(name, None)
        if tmp is not None:
            tmp.unlink(missing_ok=True)
        self._digests.pop(name, None)


def save_figure(fig, out: ReportFiles, stem: str) -> list[Path]:
    """Stage ``fig`` as ``stem.png`` (300 dpi) and ``stem.svg``, with ``out.stamps[stem]``
    (when set) written across its top in red."""
    stamp = out.stamps.get(stem)
    if stamp:
        fig.suptitle(stamp, color="tab:red", fontsize=6.5, wrap=True)
    out.figures[stem] = fig
    paths = []
    for fmt, metadata in (("png", {"Software": None}), ("svg", {"Date": None})):
        buffer = io.BytesIO()
        fig.savefig(buffer, format=fmt, dpi=300, metadata=metadata)
        paths.append(out.write(f"{stem}.{fmt}", buffer.getvalue()))
    return paths


def jsonable(value, digits: int = 6):
    """``value`` with numpy scalars/arrays as Python numbers, floats to ``digits`` significant
    digits, and NaN/inf as ``None`` (strict JSON)."""
    if isinstance(value, dict):
        return {str(k): jsonable(v, digits) for k, v in value.items()}
    if isinstance(value, list | tuple | np.ndarray):
        return [jsonable(v, digits) for v in value]
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        value = float(value)
        if not math.isfinite(value):
            return None
        return float(f"{value:.{digits}g}")
    return value


def write_summary(out: ReportFiles, name: str, summary, digits: int = 6) -> Path:
    """Stage ``summary`` as strict, indented JSON in the file ``name`` (floats to ``digits``
    significant digits)."""
    text = json.dumps(jsonable(summary, digits=digits), indent=2, allow_nan=False) + "\n"
    return out.write_text(name, text)


def read_summary(out: ReportFiles, name: str) -> dict | None:
    """The summary a study's ``render`` wrote, or ``None`` when it has not been built here."""
    text = out.read_text(name)
    return None if text is None else json.loads(text)


#: A study section's text when its summary is not in the report directory.
NOT_BUILT = ["*Not built in this directory yet.*", ""]


def section_head(
    out: ReportFiles, title: str | None, alt: str, artefact: str, summary: str, caption: str
) -> list[str]:
    """The first lines of a design study's ``index.md`` section: its title (when given), its
    figure (when drawn), its files and its caption."""
    stem = Path(artefact).stem
    lines = [title, ""] if title else []
    if out.exists(artefact):
        lines += [f"![{alt}]({artefact})", ""]
    lines += [
        f"Files: [{artefact}]({artefact}), [{stem}.svg]({stem}.svg), [{summary}]({summary}).",
        "",
        f"*{caption}*",
        "",
    ]
    return lines
