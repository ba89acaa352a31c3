"""Every file the pipeline writes is written atomically, by this one helper, and every
failure to write one is a :class:`~pipeline.errors.StorageError` naming it.

A file is written to a temporary name beside its target (``.NAME.<random>.tmp``) and renamed
over the target only when complete, so a reader, a crash or a second process never sees half
a file. The temporary names are known only here: :func:`remove_stale_temps` sweeps the debris
a killed process left (whoever takes a directory's lock sweeps the directory's own,
:func:`pipeline.store.locks.exclusive`; a study sweeps every one of its directories). Files get the
mode any new file of the user gets (``0666`` less the umask), not ``mkstemp``'s 0600.
"""

from __future__ import annotations

import contextlib
import os
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from .errors import storage_error

TEMP_SUFFIX = ".tmp"


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


#: Mode of a new file: what ``open()`` would give.
FILE_MODE = 0o666 & ~_umask()


def temp_path(path: Path) -> Path:
    """A fresh temporary name beside ``path``."""
    return path.with_name(f".{path.name}.{uuid.uuid4().hex}{TEMP_SUFFIX}")


def is_temp(path: Path) -> bool:
    """A name :func:`temp_path` gives (``.NAME.<hex digits>.tmp``, 32 of them; earlier
    versions used 8), and no other: a user's ``.notes.tmp`` is not the project's to remove."""
    name = path.name
    if not (name.startswith(".") and name.endswith(TEMP_SUFFIX)):
        return False
    target, _, random = name[1 : -len(TEMP_SUFFIX)].rpartition(".")
    return bool(target) and 8 <= len(random) <= 32 and set(random) <= set("0123456789abcdef")


def _fsync(path: Path) -> None:
    """Flush a file, or a directory's entries, to disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextmanager
def atomic_path(path: str | os.PathLike[str], *, fsync: bool = False) -> Iterator[Path]:
    """Yield a temporary path to write; it becomes ``path`` when the block succeeds.

    On any error (or interrupt) the temporary file is removed and ``path`` is untouched; an
    ``OSError`` (a full disk, an I/O error, a permission, in the block or in publishing) is
    raised as the :class:`~pipeline.errors.StorageError` that names ``path``: one line and
    exit status 4 for the user, whoever wrote the bytes. ``fsync=True`` flushes the file to
    disk before the rename that publishes it, and the directory after it.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise storage_error(exc, path) from exc
    tmp = temp_path(path)
    try:
        yield tmp
        os.chmod(tmp, FILE_MODE)
        if fsync:
            _fsync(tmp)
        os.replace(tmp, path)
        if fsync:  # the rename is in the directory: flushed with it, or lost in a power cut
            _fsync(path.parent)
    except BaseException as exc:
        with contextlib.suppress(OSError):  # the clean-up must not hide why it is needed
            tmp.unlink(missing_ok=True)
        if isinstance(exc, OSError):  # pyarrow's, the SDK's and Python's alike
            raise storage_error(exc, path) from exc
        raise


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes, *, fsync: bool = False) -> Path:
    """Write ``data`` to ``path`` atomically; returns ``path``."""
    with atomic_path(path, fsync=fsync) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def remove_stale_temps(directory: Path, recursive: bool = True) -> int:
    """Remove the temporary files left in ``directory`` (and below it, when ``recursive``) by
    a killed writer; their count. A file that cannot be removed now is left for the next time.

    Only call this where no other process writes (the directory's lock is held).
    """
    removed = 0
    if Path(directory).is_dir():
        # rglob does not descend into symbolic links to directories; a link itself is not
        # a temporary file of ours.
        found = Path(directory).rglob if recursive else Path(directory).glob
        for stale in found(f".*{TEMP_SUFFIX}"):
            if is_temp(stale) and not stale.is_dir() and not stale.is_symlink():
                try:
                    stale.unlink(missing_ok=True)
                except OSError:
                    continue
                removed += 1
    return removed
