"""Executors: run batches of runs and yield their results as they finish.

An executor is a small class with ``map_unordered(fn, batches)`` yielding ``fn(batch)`` results
in completion order, ``close()`` and ``terminate()``, and an ``options`` tuple naming the
``runner.*`` keys it takes; register it in :data:`BACKENDS`. At most a few batches per worker
are in flight, so memory stays flat however long the sweep is.
"""

from __future__ import annotations

import contextlib
import difflib
import gc
import logging
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Protocol

from tetherlift.registry import Registry

log = logging.getLogger("pipeline")

#: The youngest generation's threshold inside :func:`fewer_collections` (Python's: 700).
YOUNG_COLLECTION_THRESHOLD = 50_000
_collections_lock = threading.Lock()
_collections_depth = 0  # entries not yet left (nested, or in several threads)
_collections_saved = gc.get_threshold()  # the settings to restore when the last one leaves
_collections_froze = False  # whether the first entry froze (and the last exit thaws)


@contextlib.contextmanager
def fewer_collections() -> Iterator[None]:
    """Python's cycle collector, told what a sweep is: the objects that exist on entry (the
    imported modules, the configs, the compiled integrators) are frozen (never traversed
    again), and the youngest generation is collected every 50,000 allocations instead of 700,
    so that the many short-lived objects of a batch rarely reach the older, costly
    generations. Around a study command (the main process) and a batch of runs (a worker);
    nested or in several threads, the first entry sets it and the last exit restores it.

    Why: a sweep's main process holds millions of long-lived objects (its plan, its
    journal's index) that every full collection walks again, and the batched engine makes
    many short-lived containers a step that trip the youngest generation's threshold; neither
    holds a cycle worth collecting. ``gc.callbacks`` shows the time spent collecting.
    """
    global _collections_depth, _collections_saved, _collections_froze
    with _collections_lock:
        if _collections_depth == 0:
            _collections_saved = gc.get_threshold()
            # Thawing thaws everything: objects someone else froze are left to them.
            _collections_froze = gc.get_freeze_count() == 0
            if _collections_froze:
                gc.freeze()
            gc.set_threshold(max(YOUNG_COLLECTION_THRESHOLD, _collections_saved[0]),
                             *_collections_saved[1:])  # fmt: skip
        _collections_depth += 1
    try:
        yield
    finally:
        with _collections_lock:
            _collections_depth -= 1
            if _collections_depth == 0:
                gc.set_threshold(*_collections_saved)
                if _collections_froze:
                    gc.unfreeze()


class Executor(Protocol):
    workers: int

    def map_unordered(self, fn: Callable[[Any], Any], batches: Iterable[Any]) -> Iterator[Any]: ...

    def close(self) -> None:
        """Wait for the workers to finish and release them."""

    def terminate(self) -> None:
        """Stop the workers now (interrupts): running tasks are lost, finished ones kept."""


class SerialExecutor:
    """Everything in this process (debugging, tiny sweeps)."""

    workers = 1
    options: tuple[str, ...] = ()

    def __init__(self, workers: int | None = None) -> None:
        pass

    def map_unordered(self, fn, batches):
        for batch in batches:
            yield fn(batch)

    def close(self) -> None:
        pass

    def terminate(self) -> None:
        pass


def _start_worker(command_pid: int) -> None:
    """Worker initializer. Ctrl-C reaches the whole process group; the parent handles it and
    stops the workers, which must not print tracebacks of their own. And a worker ends with
    its command: a command killed outright (``kill -9``, the kernel's OOM killer) cannot stop
    its workers, which otherwise stayed, each with its memory, blocked writing a result no
    one would read (seen on a 200,000-run sweep)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    born = _start_time(command_pid)
    threading.Thread(target=_end_with, args=(command_pid, born), daemon=True,
                     name="tetherlift-end-with-command").start()  # fmt: skip


#: How often a worker looks whether its command is still there, s.
COMMAND_CHECK_S = 1.0


def _start_time(pid: int) -> str | None:
    """When process ``pid`` started (``/proc``, in clock ticks), or None where unknown: a pid
    reused by a later process then is not taken for the command."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            return fh.read().rsplit(b")", 1)[1].split()[19].decode()
    except (OSError, IndexError):
        return None


def _end_with(command_pid: int, born: str | None) -> None:
    while True:
        time.sleep(COMMAND_CHECK_S)
        try:
            os.kill(command_pid, 0)
        except (ProcessLookupError, PermissionError):  # gone, or another user's pid now
            os._exit(1)
        if born is not None and _start_time(command_pid) != born:  # the pid reused since
            os._exit(1)


#: How often an executor looks for a worker that holds its task too long, s.
WATCH_S = 1.0
#: What a worker may take beyond its task's budget before its first result: starting, importing
#: the engine, loading its compiled integrators, s.
STARTUP_S = 60.0


def task_budget_s(batch: Any) -> float | None:
    """How long a worker may hold ``batch`` before its executor gives the batch up: the
    wall-clock budget of a run (``runner.max_run_s``, which a batch carries as ``max_run_s``)
    for each of its runs and one more (writing files, a first run's imports); None, no bound.

    A run over its budget ends ``failed`` by itself (:func:`tetherlift.engines.base.wall_budget`),
    so a worker over its task's budget is one that cannot look at its clock: stopped
    (SIGSTOP, a debugger), hung, or starved of memory."""
    per_run = getattr(batch, "max_run_s", None)
    if per_run is None:
        return None
    return float(per_run) * (len(batch) + 1)


def give_up(fn: Callable[[Any], Any], batch: Any, reason: str) -> Any:
    """The result of ``batch`` given up by an executor: ``fn.given_up(batch, reason)`` (for
    :func:`pipeline.execution.execute.execute_task`, each run failed and *transient*: not its
    result, run again by the next command)."""
    if not hasattr(fn, "given_up"):
        raise RuntimeError(f"a batch was given up ({reason}) and {fn!r} has no given_up")
    return fn.given_up(batch, reason)


class ProcessExecutor:
    """A pool of worker processes on this machine (``runner.backend=process``).

    A worker lost (killed, out of memory) breaks the pool: a new pool is started and the
    batches in flight are resubmitted (runs are pure, files atomic); so is the batch being
    handed to the pool when it finds itself broken. A worker that holds a task and finishes
    nothing (stopped, hung): when no batch at all has finished for longer than the largest
    :func:`task_budget_s` in flight (plus :data:`STARTUP_S` before the pool's first result), the
    pool is killed and started again the same way (a healthy pool finishes a batch at least
    that often: each run ends within its budget). A batch in flight :data:`MAX_TRIES` times
    when either happens is given up (:func:`give_up`): its runs come back ``failed``, transient.
    """

    MAX_TRIES = 3
    options: tuple[str, ...] = ()

    def __init__(self, workers: int | None = None) -> None:
        self.workers = workers or os.cpu_count() or 1
        self._pool = self._new_pool()
        self._last_result = time.monotonic()  # when the pool last finished a batch
        self._warm = False  # whether it has finished one since it started

    def _new_pool(self) -> ProcessPoolExecutor:
        # forkserver: cheap, clean workers that don't inherit the parent's threads.
        context = multiprocessing.get_context("forkserver")
        return ProcessPoolExecutor(
            max_workers=self.workers,
            mp_context=context,
            initializer=_start_worker,
            initargs=(os.getpid(),),
        )

    def map_unordered(self, fn, batches):
        window = 4 * self.workers
        pending: dict[Future, tuple[Any, int]] = {}
        batches = iter(batches)
        exhausted = False
        self._last_result, self._warm = time.monotonic(), False
        while True:
            while not exhausted and len(pending) < window:
                try:
                    batch = next(batches)
                except StopIteration:
                    exhausted = True
                    break
                try:
                    pending[self._pool.submit(fn, batch)] = (batch, 1)
                except BrokenProcessPool:  # a worker died since the last look: the pool
                    yield from self._recover(fn, pending, [(batch, 0)])  # takes no more work
            if not pending:
                return
            done, _ = wait(pending, timeout=WATCH_S, return_when=FIRST_COMPLETED)
            if not done:
                stalled = self._stalled(pending)
                if stalled is not None:
                    yield from self._recover(fn, pending, [], stalled)
                continue
            self._last_result, self._warm = time.monotonic(), True
            broken = []
            for future in done:
                batch, tries = pending.pop(future)
                try:
                    result = future.result()
                except BrokenProcessPool:
                    broken.append((batch, tries))
                    continue
                yield result
            if broken:
                yield from self._recover(fn, pending, broken)

    def _stalled(self, pending) -> str | None:
        """Why the pool is to be started again (no batch finished for longer than the budget
        of every batch in flight), or None."""
        budgets = [task_budget_s(batch) for batch, _ in pending.values()]
        if not budgets or None in budgets:
            return None
        allowed = max(budgets) + (0.0 if self._warm else STARTUP_S)
        idle = time.monotonic() - self._last_result
        if idle <= allowed:
            return None
        start_up = "" if self._warm else ", and the pool's start-up"
        return (
            f"no batch finished in {idle:.0f} s, over the {allowed:g} s allowed "
            f"(runner.max_run_s per run and one more{start_up}): a worker process stopped or hung"
        )

    def _recover(self, fn, pending, broken, stalled: str | None = None):
        """A worker died, or the pool stalled: start a new pool; resubmit every batch that
        was in flight."""
        lost = broken + [pending.pop(f) for f in list(pending)]
        what = stalled or "a worker process died"
        log.warning("%s; restarting the pool, %d batch(es) again", what, len(lost))
        # The others are killed, not only asked to stop: the dead one may have held a lock of
        # the pool's queues, and a worker waiting on it never comes back (seen once in the
        # test suite: a sweep kept waiting, a worker blocked on a queue's lock).
        terminate_pool(self._pool)
        self._pool = self._new_pool()
        self._last_result, self._warm = time.monotonic(), False
        for batch, tries in lost:
            if tries >= self.MAX_TRIES:
                if stalled:
                    why = f"the pool stalled (a worker process stopped or hung) {tries} times "
                    why += "with it in flight"
                else:
                    why = f"the worker process died {tries} times running it"
                yield give_up(fn, batch, why)
                continue
            pending[self._pool.submit(fn, batch)] = (batch, tries + 1)

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)

    def terminate(self) -> None:
        terminate_pool(self._pool)


def terminate_pool(pool: ProcessPoolExecutor) -> None:
    """Kill the pool's worker processes now (Python 3.14 has ``terminate_workers()``; before,
    the processes are only reachable through the pool's private table)."""
    if hasattr(pool, "terminate_workers"):
        pool.terminate_workers()
        return
    processes = dict(getattr(pool, "_processes", None) or {})
    for process in processes.values():
        with contextlib.suppress(Exception):
            process.kill()
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes.values():
        with contextlib.suppress(Exception):
            process.join(5)
    # Wait for the pool's manager thread too: if it is still closing its wake-up pipe when
    # the interpreter exits, Python 3.11's exit hook writes to the closed pipe and prints a
    # traceback (CPython gh-125451, fixed in 3.13).
    manager = getattr(pool, "_executor_manager_thread", None)
    if manager is not None:
        manager.join(5)


#: Executors by ``runner.backend``; each lists the ``runner.*`` keys it takes (``options``).
BACKENDS: Registry[Callable[..., Executor]] = Registry("runner backend", "tetherlift.executors")
BACKENDS.register("process", ProcessExecutor)
BACKENDS.register("serial", SerialExecutor)
BACKENDS.register_lazy("dask", "pipeline.execution.dask_backend:DaskExecutor")

#: ``runner.*`` keys read by the study itself; any other key is an option of the backend.
RUNNER_KEYS = ("backend", "workers", "batch_size", "max_run_s")


def backend_options(runner: Mapping[str, Any]) -> dict[str, Any]:
    """The backend's own options from a ``runner`` section; a key no one reads is an error
    (a misspelled ``runner.address`` must not fall back to a local cluster)."""
    from ..errors import ConfigError

    backend = runner.get("backend")
    if backend not in BACKENDS:
        raise ConfigError(f"runner.backend: {BACKENDS.unknown(backend)}")
    factory = BACKENDS[backend]
    known = getattr(factory, "options", ())
    options = {k: v for k, v in runner.items() if k not in RUNNER_KEYS}
    for key in options:
        if key not in known:
            close = difflib.get_close_matches(key, known, n=1)
            hint = f"; did you mean runner.{close[0]}?" if close else ""
            listed = ", ".join(known) or "none"
            raise ConfigError(
                f"runner.{key} is not an option of the {backend} backend "
                f"(its options: {listed}{hint})"
            )
    return options


def make_executor(
    backend: str, workers: int | None, runner: Mapping[str, Any] | None = None
) -> Executor:
    """The executor of ``backend`` with the other keys of the ``runner`` section as options.

    Inside :func:`kept_executors`, the one already started with the same settings, if any."""
    options = backend_options({**(runner or {}), "backend": backend})
    if _kept is None:
        return BACKENDS[backend](workers=workers, **options)
    key = (backend, workers, repr(sorted(options.items())))
    if key not in _kept:
        _kept[key] = _Kept(key, BACKENDS[backend](workers=workers, **options))
    return _kept[key]


_kept: dict[tuple, _Kept] | None = None


@contextlib.contextmanager
def kept_executors() -> Iterator[None]:
    """Within the block, the studies (and the runs a study adds after its sweep) share their
    executors: one pool of workers per command, not one per study, so ``+study=all`` starts
    its workers, imports the engine and loads its compiled integrators once. A study's
    ``close()`` leaves the executor running for the next one; its ``terminate()`` (an
    interrupt, a failure) stops it for good. At the end of the block every executor still
    running is closed (terminated if the block raised)."""
    global _kept
    if _kept is not None:  # already inside one
        yield
        return
    _kept = {}
    clean = False
    try:
        yield
        clean = True
    finally:
        kept, _kept = _kept, None
        for executor in kept.values():
            executor.stop(clean)


class _Kept:
    """An executor kept for the next study (see :func:`kept_executors`)."""

    def __init__(self, key: tuple, executor: Executor) -> None:
        self.key, self.executor = key, executor

    def map_unordered(self, fn: Callable[[Any], Any], batches: Iterable[Any]) -> Iterator[Any]:
        return self.executor.map_unordered(fn, batches)

    def close(self) -> None:
        """The study is done with it: it stays for the next one."""

    def terminate(self) -> None:
        if _kept is not None and _kept.get(self.key) is self:
            del _kept[self.key]
        self.executor.terminate()

    def stop(self, clean: bool) -> None:
        self.executor.close() if clean else self.executor.terminate()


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

    def update(self, done: int, failed: int = 0) -> None:
        """``done`` more runs have finished, ``failed`` of them failed."""
        now = self._clock()
        self.done += done
        self.failed += failed
        if self._first is None:
            self._first = (now, self.done)
        eta = self.eta_s(now)
        if self._bar is not None:
            self._bar.set_postfix_str(self._status(eta), refresh=False)
            self._bar.update(done)
            return
        if now - self._last >= self.every_s or self.done == self.total:
            self._last = now
            log.info("%s: %d/%d runs done, %s", self.label, self.done, self.total,
                     self._status(eta))  # fmt: skip

    def grow(self, total: int) -> None:
        """The runs to do are at least ``total`` (more found as the sweep goes)."""
        if total > self.total:
            self.total = total
            if self._bar is not None:
                self._bar.total = total
                self._bar.refresh()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def _columns(stream: Any) -> int:
    """The width the terminal of ``stream`` reports (0 when it reports none)."""
    try:
        return os.get_terminal_size(stream.fileno()).columns
    except (OSError, ValueError, AttributeError):
        return 0
