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


class Progress:
    """Runs done, failures, ETA: a tqdm bar on a terminal, plain log lines otherwise."""

    def __init__(self, total: int, label: str, every_s: float = 5.0) -> None:
        self.total, self.label, self.every_s = total, label, every_s
        self.done = self.failed = 0
        self._start = self._last = time.monotonic()
        self._bar = None
        if sys.stderr.isatty() and total:
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc=label, unit="run", dynamic_ncols=True)

    def update(self, rows: list[dict]) -> None:
        self.done += len(rows)
        self.failed += sum(1 for r in rows if r["status"] == "failed")
        if self._bar is not None:
            self._bar.set_postfix(failed=self.failed, refresh=False)
            self._bar.update(len(rows))
            return
        now = time.monotonic()
        if now - self._last >= self.every_s or self.done == self.total:
            self._last = now
            rate = self.done / max(now - self._start, 1e-9)
            eta = (self.total - self.done) / rate if rate else float("inf")
            log.info(
                "%s: %d/%d runs done, %d failed, ETA %.0f s",
                self.label, self.done, self.total, self.failed, eta,
            )  # fmt: skip

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
