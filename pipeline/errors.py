"""Expected failures: each is one line for the user and an exit status; tracebacks are for bugs.

The command line catches :class:`PipelineError`, prints ``error: <message>`` on stderr and
exits with the error's ``exit_status``:

====  ===============================================================================
0     success
2     bad input (:class:`ConfigError`): nothing was written
3     a run failed numerically (recorded with ``status=failed``; the others finished)
4     an I/O error while writing results (:class:`StorageError`); finished runs are kept
130   interrupted by Ctrl-C (SIGINT); 143 by SIGTERM (:class:`Interrupted`)
====  ===============================================================================

A second command on a study another command is running waits for it (it says so once) and then
goes on (:func:`pipeline.store.locks.exclusive`): it neither fails nor corrupts the first one's
work.
"""

from __future__ import annotations

EXIT_OK = 0
EXIT_BAD_INPUT = 2
EXIT_RUN_FAILED = 3
EXIT_STORAGE = 4


class PipelineError(Exception):
    """An expected failure: its message is one line naming what is wrong."""

    exit_status = 1


class ConfigError(PipelineError, ValueError):
    """Bad input; the message is one line naming the key and the value."""

    exit_status = EXIT_BAD_INPUT


class StorageError(PipelineError, OSError):
    """Results could not be written (disk full, permissions, ...); finished runs are kept."""

    exit_status = EXIT_STORAGE


class Interrupted(PipelineError):
    """The command was interrupted by a signal; the finished runs are kept."""

    def __init__(self, message: str, signal_number: int) -> None:
        super().__init__(message)
        self.exit_status = 128 + signal_number


def storage_error(exc: OSError, path: object, doing: str = "write") -> StorageError:
    """``exc``, raised while writing ``path``, as the one line a user gets (exit 4): the path,
    the system's reason and its errno (raise it ``from exc``: the cause stays attached)."""
    if isinstance(exc, StorageError):
        return exc
    reason = exc.strerror or first_line(exc)
    number = f" (errno {exc.errno})" if exc.errno else ""
    return StorageError(f"cannot {doing} {path}: {reason}{number}")


def first_line(exc: BaseException) -> str:
    """The first line of an exception's message, or its type's name when it has none (for
    the one line a damaged or unwritable file gets)."""
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def count(n: int, noun: str) -> str:
    """``1 run``, ``2 runs``: a number and its noun, as a sentence says it."""
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"
