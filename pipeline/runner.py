"""Executors: run batches of runs and yield their rows as they finish.

An executor is anything with ``map_unordered(fn, batches)`` yielding ``fn(batch)`` results in
completion order, and ``close()``. A backend is one small class; register it in
:data:`BACKENDS`. At most a few batches per worker are in flight, so memory stays flat however
long the sweep is.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any, Protocol

log = logging.getLogger("pipeline")


class Executor(Protocol):
    def map_unordered(self, fn: Callable[[Any], Any], batches: Iterable[Any]) -> Iterator[Any]: ...

    def close(self) -> None: ...


class SerialExecutor:
    """Everything in this process (debugging, tiny sweeps)."""

    workers = 1

    def __init__(self, workers: int | None = None, **_: Any) -> None:
        pass

    def map_unordered(self, fn, batches):
        for batch in batches:
            yield fn(batch)

    def close(self) -> None:
        pass


class ProcessExecutor:
    """A pool of worker processes on this machine (``runner.backend=process``)."""

    def __init__(self, workers: int | None = None, **_: Any) -> None:
        self.workers = workers or os.cpu_count() or 1
        # forkserver: cheap, clean workers that don't inherit the parent's threads.
        context = multiprocessing.get_context("forkserver")
        self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=context)

    def map_unordered(self, fn, batches):
        window = 4 * self.workers
        pending: set[Future] = set()
        batches = iter(batches)
        exhausted = False
        while True:
            while not exhausted and len(pending) < window:
                try:
                    pending.add(self._pool.submit(fn, next(batches)))
                except StopIteration:
                    exhausted = True
            if not pending:
                return
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                yield future.result()

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


def _dask_executor(workers: int | None = None, **options: Any) -> Executor:
    """``runner.backend=dask`` (:mod:`pipeline.dask_backend`); ``distributed`` is imported only
    when it is used. Options: ``address``, ``dashboard``, ``retries``, ``ship_trajectories``."""
    from .dask_backend import DaskExecutor

    return DaskExecutor(workers=workers, **options)


BACKENDS: dict[str, Callable[..., Executor]] = {
    "dask": _dask_executor,
    "process": ProcessExecutor,
    "serial": SerialExecutor,
}


#: ``runner.*`` keys read by the study itself; any other key is an option of the backend.
RUNNER_KEYS = ("backend", "workers", "batch_size")


def make_executor(
    backend: str, workers: int | None, runner: Mapping[str, Any] | None = None, **options: Any
) -> Executor:
    """The executor of ``backend``; ``runner`` (the config's section) adds its other keys
    (e.g. ``address``, ``dashboard``, ``retries`` of the dask backend) to ``options``."""
    options = {k: v for k, v in (runner or {}).items() if k not in RUNNER_KEYS} | options
    try:
        factory = BACKENDS[backend]
    except KeyError:
        raise ValueError(
            f"runner.backend must be one of {sorted(BACKENDS)}, got {backend!r}"
        ) from None
    return factory(workers=workers, **options)


#: tqdm's bar with our ETA (in the postfix) instead of tqdm's own.
BAR_FORMAT = "{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} [{elapsed}{postfix}]"


class Progress:
    """Runs done, failures, ETA: a tqdm bar on a terminal, plain log lines otherwise.

    The ETA is the runs left at the rate measured since the first result came back: the
    start-up before it (worker processes, the fast engine's compilation) is not a cost per
    run, and counting it made the first ETA several times too long. It is shown once results
    have come back for ``min_span_s`` after the first one. A terminal that reports no width
    (0 columns, e.g. some CI consoles) gets a bar 80 characters wide instead of nothing.
    """

    #: Below this width a terminal's reported size is not usable: draw 80 columns.
    MIN_COLUMNS = 20

    def __init__(
        self,
        total: int,
        label: str,
        every_s: float = 5.0,
        min_span_s: float = 2.0,
        clock: Callable[[], float] = time.monotonic,
        stream: Any = None,
    ) -> None:
        self.total, self.label, self.every_s, self.min_span_s = total, label, every_s, min_span_s
        self.done = self.failed = 0
        self._clock = clock
        self._last = clock()
        self._first: tuple[float, int] | None = None  #: (time, runs done) at the first result
        self._bar = None
        stream = sys.stderr if stream is None else stream
        if total and stream.isatty():
            from tqdm import tqdm

            known = _columns(stream) >= self.MIN_COLUMNS
            self._bar = tqdm(
                total=total,
                desc=label,
                unit="run",
                file=stream,
                dynamic_ncols=known,
                ncols=None if known else 80,
                nrows=None if known else 24,  # tqdm draws nothing on a 0-row terminal
                bar_format=BAR_FORMAT,
            )
            self._bar.set_postfix_str(self._status(None), refresh=True)

    def eta_s(self, now: float | None = None) -> float | None:
        """Seconds left at the rate since the first result; ``None`` until that rate has been
        measured over ``min_span_s``."""
        if self._first is None:
            return None
        now = self._clock() if now is None else now
        t0, done0 = self._first
        if now - t0 < self.min_span_s or self.done <= done0:
            return None
        return (self.total - self.done) * (now - t0) / (self.done - done0)

    def _status(self, eta: float | None) -> str:
        left = "" if self.done == self.total else (
            "ETA estimating" if eta is None else f"ETA {eta:.0f} s"
        )  # fmt: skip
        return ", ".join(p for p in (f"{self.failed} failed", left) if p)

    def update(self, rows: list[dict]) -> None:
        now = self._clock()
        self.done += len(rows)
        self.failed += sum(1 for r in rows if r["status"] == "failed")
        if self._first is None:
            self._first = (now, self.done)
        eta = self.eta_s(now)
        if self._bar is not None:
            self._bar.set_postfix_str(self._status(eta), refresh=False)
            self._bar.update(len(rows))
            return
        if now - self._last >= self.every_s or self.done == self.total:
            self._last = now
            log.info("%s: %d/%d runs done, %s", self.label, self.done, self.total,
                     self._status(eta))  # fmt: skip

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def _columns(stream: Any) -> int:
    """The width the terminal of ``stream`` reports (0 when it reports none)."""
    try:
        return os.get_terminal_size(stream.fileno()).columns
    except (OSError, ValueError, AttributeError):
        return 0
