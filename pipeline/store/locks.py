"""One writer per study directory (and per report directory), and signals turned into a clean stop.

:func:`exclusive` takes an ``flock`` on ``DIR/.lock``: a second command on the same study waits
for the first (saying so once) instead of corrupting its journal; the kernel releases the lock
when the holder dies, even by SIGKILL, and the next holder removes the temporary files it left
in ``DIR``. :func:`interruptible` turns SIGINT and SIGTERM into an
:class:`~pipeline.errors.Interrupted` raised in the main thread, so the study can keep every
finished run, stop its workers and exit with 130 or 143.
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import os
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path

from ..errors import Interrupted, StorageError, storage_error
from ..files import remove_stale_temps

log = logging.getLogger("pipeline")

LOCK_NAME = ".lock"


#: The directories whose lock this process holds, and the thread that took each: within it, a
#: second :func:`exclusive` of the same directory is already inside (an optimization holds its
#: study for the whole loop, and each batch of trials runs a plan that takes the same lock).
_HELD: dict[Path, int] = {}


@contextlib.contextmanager
def exclusive(directory: Path, what: str) -> Iterator[None]:
    """Hold the lock of ``directory`` (created if needed); wait for it if another holds it.
    Re-entrant in the thread that holds it."""
    directory = Path(directory)
    path = directory / LOCK_NAME
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # a file in its place, a read-only parent
        raise StorageError(f"cannot use {directory} for {what}: {exc.strerror or exc}") from None
    key = directory.resolve()
    if _HELD.get(key) == threading.get_ident():
        yield
        return
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:  # a directory or a dangling link in its place, a read-only directory
        raise StorageError(
            f"cannot open {path}, the lock of {what}: {exc.strerror or exc} (a .lock that is not "
            "a file may be removed while no command runs)"
        ) from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 200, 0).decode(errors="replace").strip()
            if not holder.startswith("pid ") or not holder[4:].isdigit():  # not what we write
                holder = "another command"
            log.info("%s is in use by %s; waiting for it to finish", what, holder)
            started = time.monotonic()
            fcntl.flock(fd, fcntl.LOCK_EX)
            log.info("%s: the other command finished after %.0f s; going on", what,
                     time.monotonic() - started)  # fmt: skip
        try:  # who holds it, for the line a second command says while it waits
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"pid {os.getpid()}".encode(), 0)
        except OSError as exc:
            raise storage_error(exc, path) from None
        # The files a killed holder was writing here (only the holder writes here).
        remove_stale_temps(directory, recursive=False)
        _HELD[key] = threading.get_ident()
        try:
            yield
        finally:
            del _HELD[key]
    finally:
        os.close(fd)  # releases the lock


@contextlib.contextmanager
def interruptible() -> Iterator[None]:
    """SIGINT and SIGTERM raise :class:`Interrupted` in the main thread while inside."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise Interrupted(f"interrupted by {signal.Signals(signum).name}", signum)

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, old in previous.items():
            signal.signal(s, old)


@contextlib.contextmanager
def deferred_signals() -> Iterator[None]:
    """Hold SIGINT/SIGTERM back while inside (a short critical section, e.g. journaling what
    finished), then deliver them."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    previous = {
        s: signal.signal(s, lambda signum, frame: caught.append(signum))
        for s in (signal.SIGINT, signal.SIGTERM)
    }
    try:
        yield
    finally:
        for s, old in previous.items():
            signal.signal(s, old)
        for signum in caught[:1]:
            os.kill(os.getpid(), signum)
