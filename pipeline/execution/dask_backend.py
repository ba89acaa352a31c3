"""``runner.backend=dask``: run the batches on a Dask cluster (``distributed``).

Without ``runner.address`` a :class:`distributed.LocalCluster` is started on this machine
(one single-threaded worker process per ``runner.workers``, default the CPU count). With
``runner.address=tcp://HOST:PORT`` (or the path of a ``--scheduler-file`` JSON) the study
connects to a running scheduler, e.g. started by hand::

    dask scheduler --host 0.0.0.0 --port 8786
    dask worker tcp://HOST:8786 --nworkers 4 --nthreads 1     # on each worker host

or by ``dask-jobqueue`` on a batch system. Workers need this package (same version) installed.

Results come back to the client (this process), which journals them and writes the Parquet
under ``paths.data``: the metrics need no file system shared with the workers. Trajectory
files, however, are written by the workers themselves under ``paths.data/STUDY/runs/``: use
a shared file system, ``outputs.trajectories=false``, or ``runner.ship_trajectories=true``
(workers write into a local scratch directory and return the bytes; the client writes them).

Faults: each batch is a task submitted with ``retries``; a finished result is journaled by the
client as soon as it arrives, so a worker that dies loses none of them, and the scheduler
reruns the tasks it held on the remaining (or restarted) workers. A worker that is there but
finishes nothing (stopped, hung: the scheduler still counts it) holds its tasks, and results
it finished, for good: once it has held a task longer than the task's budget
(:func:`pipeline.execution.runner.task_budget_s`), its tasks are cancelled and resubmitted to the
other workers (it gets no more of this command's), or, out of ``retries``, given up: their runs come
back failed and transient, computed again by the next command. The scheduler is waited for,
up to ``runner.connect_timeout_s``: its scheduler file to hold an address, then an answer.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import logging
import os
import tempfile
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

from ..config.schema import ConfigError
from ..errors import first_line
from ..files import atomic_write_bytes
from .runner import STARTUP_S, WATCH_S, give_up, task_budget_s

log = logging.getLogger("pipeline")

#: Batches in flight per worker thread (as the process backend).
BATCHES_PER_THREAD = 4
#: How often the number of worker threads is re-read from the scheduler (clusters scale).
REFRESH_S = 5.0


#: How often the client looks for a finished task while none is ready, s.
POLL_S = 0.02


class _Watch:
    """Which workers hold tasks of ours and finish none (stopped, hung): a worker's clock
    starts when it is first seen holding one and again whenever one leaves it; it is stalled
    when the clock passes the largest :func:`~pipeline.execution.runner.task_budget_s` of the tasks
    it holds (plus :data:`~pipeline.execution.runner.STARTUP_S` until it has finished one of ours: a
    worker's first task imports the engine). Seen through the scheduler
    (``Client.processing``, ``Client.has_what``) every :data:`~pipeline.execution.runner.WATCH_S`.
    """

    def __init__(self) -> None:
        self._held: dict[str, tuple[set, float]] = {}  # worker -> (our keys it holds, since)
        self.warm: set[str] = set()  # workers that have finished a task of ours
        self._looked = time.monotonic()

    def due(self) -> bool:
        if time.monotonic() - self._looked < WATCH_S:
            return False
        self._looked = time.monotonic()
        return True

    def stalled(self, client, batch_of: dict) -> list[tuple[str, list, str]]:
        """``(worker, its futures, why)`` of each stalled worker."""
        ours = {future.key: future for future in batch_of}
        now = time.monotonic()
        found = []
        for worker, keys in client.has_what().items():  # a result of ours there: past start-up
            if any(k in ours for k in keys):
                self.warm.add(worker)
        for worker, keys in client.processing().items():
            held = {k for k in keys if k in ours}
            before, since = self._held.get(worker, (set(), now))
            if before - held or not before:  # one of ours left it (finished, moved), or new
                since = now
            if not held:
                self._held.pop(worker, None)
                continue
            self._held[worker] = (held, since)
            budgets = [task_budget_s(batch_of[ours[k]][0]) for k in held]
            if None in budgets:
                continue
            warm = worker in self.warm
            allowed = max(budgets) + (0.0 if warm else STARTUP_S)
            if now - since > allowed:
                self._held.pop(worker)
                why = (f"worker {worker} has finished nothing for {now - since:.0f} s, over the "
                       f"{allowed:g} s allowed (runner.max_run_s per run and one more"
                       f"{'' if warm else ', and its start-up'}): stopped or hung")  # fmt: skip
                found.append((worker, [ours[k] for k in sorted(held)], why))
        return found


SECURITY_KEYS = ("ca_file", "cert_file", "key_file")
#: How long the client waits for its scheduler (its scheduler file, then an answer), s:
#: ``runner.connect_timeout_s``.
CONNECT_TIMEOUT_S = 60.0
#: How often a scheduler file that is not there yet (or not whole) is read again, s.
SCHEDULER_FILE_POLL_S = 0.25
#: A wait shorter than this is not worth a line.
SAY_WAITING_AFTER_S = 1.0


def check_options(runner: Mapping[str, Any]) -> None:
    """Validate the dask options of a ``runner`` config section (one-line ConfigError); needs
    no ``distributed``, so a study can call it while planning."""
    _check_options(
        runner.get("address"),
        runner.get("dashboard", False),
        runner.get("retries", 3),
        runner.get("ship_trajectories", False),
        runner.get("security"),
        runner.get("connect_timeout_s", CONNECT_TIMEOUT_S),
    )


def _check_options(
    address: Any, dashboard: Any, retries: Any, ship: Any, security: Any, connect_timeout_s: Any
) -> None:
    if address is not None and (not isinstance(address, str) or not address.strip()):
        raise ConfigError(f"runner.address must be a scheduler address or null, got {address!r}")
    timeout = connect_timeout_s
    if isinstance(timeout, bool) or not isinstance(timeout, int | float) or not timeout > 0:
        raise ConfigError(f"runner.connect_timeout_s must be a number > 0, got {timeout!r}")
    if security is not None:
        if not isinstance(security, Mapping) or set(security) != set(SECURITY_KEYS):
            raise ConfigError(
                f"runner.security must be null or {{{', '.join(SECURITY_KEYS)}}}, got {security!r}"
            )
        for key in SECURITY_KEYS:
            path = security[key]
            if not isinstance(path, str) or not Path(path).expanduser().is_file():
                raise ConfigError(f"runner.security.{key} must be a readable file, got {path!r}")
        if (
            address is not None
            and not address.startswith("tls://")
            and not address.endswith(".json")
        ):
            raise ConfigError(
                f"runner.address must be a tls:// address when runner.security is set, "
                f"got {address!r}"
            )
    for key, value in (("dashboard", dashboard), ("ship_trajectories", ship)):
        if not isinstance(value, bool):
            raise ConfigError(f"runner.{key} must be true or false, got {value!r}")
    if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
        raise ConfigError(f"runner.retries must be an integer >= 0, got {retries!r}")


def _is_scheduler_file(address: str) -> bool:
    """Whether ``runner.address`` names a scheduler file (``*.json``, or any file that is
    there) rather than a scheduler's network address."""
    return address.endswith(".json") or (
        "://" not in address and Path(address).expanduser().is_file()
    )


def _read_scheduler_file(path: Path) -> tuple[str | None, str]:
    """The scheduler's address in its file, or None and what was found instead."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None, "the file is missing"
    except (OSError, UnicodeDecodeError) as exc:
        return None, f"the file cannot be read: {first_line(exc)}"
    try:
        content = json.loads(text)
    except json.JSONDecodeError:
        return None, "the file is not JSON" if text.strip() else "the file is empty"
    address = content.get("address") if isinstance(content, dict) else None
    if not isinstance(address, str) or not address:
        return None, 'the file has no "address"'
    return address, ""


def _scheduler_file_address(path: Path, deadline: float, timeout_s: float) -> str:
    """The address in a scheduler file, waiting (until ``deadline``, ``time.monotonic()``)
    for the file to appear and hold one: ``dask scheduler --scheduler-file`` writes it once
    it listens, which on a batch system is often after the client has started."""
    said = False
    while True:
        address, found = _read_scheduler_file(path)
        if address is not None:
            return address
        left = deadline - time.monotonic()
        if left <= 0:
            raise ConfigError(
                f"runner.address={path}: no scheduler address after {timeout_s:g} s "
                f"(runner.connect_timeout_s): {found}"
            )
        if not said:
            log.info("dask: waiting up to %.0f s for the scheduler file %s (%s)", left, path,
                     found)  # fmt: skip
            said = True
        time.sleep(min(SCHEDULER_FILE_POLL_S, left))


def _run_shipping(fn: Callable[[Any], Any], task: Any) -> tuple[Any, list[tuple[str, bytes]]]:
    """On a worker: run ``fn(task)`` with trajectories written to a local scratch directory;
    return the result and the files as ``(path under the client's runs_dir, bytes)``."""
    with tempfile.TemporaryDirectory(prefix="tetherlift-") as scratch:
        result = fn(dataclasses.replace(task, runs_dir=scratch))
        files = []
        for run_id in task.run_ids:
            run_dir = Path(scratch) / run_id
            if run_dir.is_dir():
                for path in sorted(run_dir.iterdir()):
                    target = str(Path(task.runs_dir) / run_id / path.name)
                    files.append((target, path.read_bytes()))
    return result, files


def _on_worker(fn: Callable[[Any], Any], task: Any, ship: bool) -> tuple[str, Any]:
    """On a worker: ``fn(task)`` (files shipped back: :func:`_run_shipping`), and the worker's
    address (a worker that has handed over a result is past its start-up)."""
    from distributed import get_worker

    result = _run_shipping(fn, task) if ship else fn(task)
    return get_worker().address, result


def _absolute_runs_dir(task: Any) -> Any:
    """The task's trajectory directory as an absolute path of this (the client's) working
    directory, so that workers started elsewhere write where the client looks (on a shared
    file system mounted at the same path)."""
    runs_dir = getattr(task, "runs_dir", None)
    if isinstance(runs_dir, str) and not os.path.isabs(runs_dir):
        return dataclasses.replace(task, runs_dir=os.path.abspath(runs_dir))
    return task


def _write_shipped(files: list[tuple[str, bytes]]) -> None:
    """On the client: each shipped file, atomically (temporary name, then rename). In a run
    directory written again, another sink's file (an older command's) is removed, as the
    worker removed it from its scratch copy
    (:func:`pipeline.execution.execute.write_trajectory_files`)."""
    from ..sinks import remove_other_sinks_files

    shipped: dict[Path, set[str]] = {}
    for target, data in files:
        atomic_write_bytes(target, data)
        shipped.setdefault(Path(target).parent, set()).add(Path(target).name)
    for run_dir, names in shipped.items():
        remove_other_sinks_files(run_dir, names)


class DaskExecutor:
    """Batches as Dask tasks; results in completion order (``runner.backend=dask``).

    Parameters
    ----------
    workers : int, optional
        Local cluster: the number of worker processes (default: the CPU count). Existing
        scheduler: wait until this many workers have joined before submitting (default 1).
    address : str, optional
        ``tcp://HOST:PORT`` of a running scheduler, or a scheduler-file path (``*.json``);
        ``None`` starts a local cluster.
    connect_timeout_s : float
        How long to wait for the scheduler: for its file to hold an address (on a batch system
        the client often starts before the scheduler has written it), then for it to answer.
        Said once when it waits; after it, one line naming what was found, exit 2.
    dashboard : bool
        Local cluster: serve the dashboard (``:8787``, needs bokeh); otherwise none.
    retries : int
        Times a failing task is retried (a worker lost mid-task is handled by the
        scheduler itself: its tasks are rescheduled, ``distributed.scheduler.allowed-failures``).
    ship_trajectories : bool
        Send trajectory files back to the client instead of writing them on the workers.
    """

    options = (
        "address", "dashboard", "retries", "ship_trajectories", "security", "connect_timeout_s"
    )  # fmt: skip

    def __init__(
        self,
        workers: int | None = None,
        address: str | None = None,
        dashboard: bool = False,
        retries: int = 3,
        ship_trajectories: bool = False,
        security: Mapping[str, str] | None = None,
        connect_timeout_s: float = CONNECT_TIMEOUT_S,
    ) -> None:
        _check_options(address, dashboard, retries, ship_trajectories, security, connect_timeout_s)
        self._security = security
        self.connect_timeout_s = float(connect_timeout_s)
        try:
            import distributed  # noqa: F401
        except ImportError as exc:
            raise RuntimeError(
                "runner.backend=dask needs dask[distributed]: pip install 'tetherlift[cluster]'"
                f" ({exc})"
            ) from None
        self.retries = retries
        self.ship_trajectories = ship_trajectories
        self._shunned: set[str] = set()  # workers found stalled: given no more tasks
        self._nthreads: dict[str, int] = {}
        self._cluster = None
        self.client = None
        # distributed logs every worker and connection at INFO; the sweep's progress is ours.
        self._quieted = logging.getLogger("distributed")
        self._log_level = self._quieted.level
        if self._quieted.getEffectiveLevel() < logging.WARNING:
            self._quieted.setLevel(logging.WARNING)
        try:
            self._connect(workers, address, dashboard)
        except BaseException:
            self.close()
            raise
        self._threads_at = time.monotonic()
        log.info(
            "dask: %s, %d worker thread(s)%s",
            address or "local cluster",
            self.workers,
            f", dashboard {self.client.dashboard_link}" if dashboard else "",
        )

    def _tls(self):
        """``distributed.Security`` from ``runner.security``: TLS with these files, required."""
        if self._security is None:
            return None
        from distributed import Security

        files = {k: str(Path(v).expanduser()) for k, v in self._security.items()}
        return Security(
            tls_ca_file=files["ca_file"],
            tls_client_cert=files["cert_file"],
            tls_client_key=files["key_file"],
            require_encryption=True,
        )

    def _connect(self, workers: int | None, address: str | None, dashboard: bool) -> None:
        from distributed import Client, LocalCluster

        if address is None:
            self.workers = workers or os.cpu_count() or 1
            self._cluster = LocalCluster(
                n_workers=self.workers,
                threads_per_worker=1,
                processes=True,
                # Without the dashboard the scheduler's HTTP routes (health, metrics) still
                # listen: on a free port, not on the shared default 8787.
                dashboard_address=":8787" if dashboard else ":0",
                scheduler_kwargs={"dashboard": dashboard},
            )
            self.client = Client(self._cluster)
            return
        deadline = time.monotonic() + self.connect_timeout_s
        given = address
        if _is_scheduler_file(address):
            address = _scheduler_file_address(
                Path(address).expanduser(), deadline, self.connect_timeout_s
            )
        where = address if address == given else f"{address} (from {given})"
        remaining = max(deadline - time.monotonic(), 1.0)
        said = threading.Timer(SAY_WAITING_AFTER_S, log.info,
                               ("dask: waiting up to %.0f s for the scheduler at %s to answer",
                                remaining, where))  # fmt: skip
        said.daemon = True
        said.start()
        try:
            self.client = Client(address, timeout=remaining, security=self._tls())
        except ValueError as exc:  # not an address distributed can read
            raise ConfigError(f"runner.address={given}: {first_line(exc)}") from None
        except (OSError, TimeoutError):
            raise ConfigError(
                f"runner.address={given}: no Dask scheduler answered at {address} within "
                f"{self.connect_timeout_s:g} s (runner.connect_timeout_s)"
            ) from None
        finally:
            said.cancel()
        wanted = workers or 1
        if self._threads() < wanted:
            log.info("dask: waiting for %d worker(s) at %s", wanted, address)
            self.client.wait_for_workers(wanted)
        self.workers = max(self._threads(), 1)

    def _threads(self) -> int:
        """Worker threads of the cluster, the shunned workers' aside."""
        self._nthreads = self.client.nthreads()
        return sum(n for w, n in self._nthreads.items() if w not in self._shunned)

    def _window(self) -> int:
        now = time.monotonic()
        if now - self._threads_at >= REFRESH_S:
            self._threads_at = now
            self.workers = self._threads() or self.workers  # keep the last count at 0
        return BATCHES_PER_THREAD * self.workers

    def map_unordered(self, fn: Callable[[Any], Any], batches: Iterable[Any]) -> Iterator[Any]:
        from distributed import as_completed

        batches = iter(batches)
        ship = self.ship_trajectories
        pending: set = set()
        finished = as_completed()
        batch_of: dict = {}  # future -> (batch, times resubmitted)
        given_up: list = []  # results of batches given up, to yield
        watch = _Watch()

        def submit(batch: Any, attempt: int = 0) -> None:
            placement = self._placement()
            if placement is None:
                given_up.append(give_up(fn, batch, "no Dask worker left that has not stalled"))
                return
            task = _absolute_runs_dir(batch) if not ship else batch
            future = self.client.submit(
                _on_worker, fn, task, ship, retries=self.retries, pure=False, **placement
            )
            batch_of[future] = (batch, attempt)
            pending.add(future)
            finished.add(future)

        def top_up() -> None:
            for batch in itertools.islice(batches, max(0, self._window() - len(pending))):
                submit(batch)

        def abandon(futures: list, workers: Iterable[str], why: str) -> None:
            """Take ``futures`` and every other task of ours from stalled ``workers``:
            elsewhere, or given up."""
            workers = set(workers)
            self._shunned |= workers
            held = self.client.processing(workers=list(workers)) if workers else {}
            ours = {f.key: f for f in batch_of}
            futures = list(dict.fromkeys(
                [*futures, *(ours[k] for keys in held.values() for k in keys if k in ours)]
            ))  # fmt: skip
            log.warning("dask: %s; its %d task(s) go to other workers, and it gets no more",
                        why, len(futures))  # fmt: skip
            self.client.cancel(futures, reason="stalled")
            for future in futures:
                pending.discard(future)
                batch, attempt = batch_of.pop(future)
                if attempt >= self.retries:
                    given_up.append(give_up(fn, batch, f"{why} ({attempt + 1} time(s))"))
                else:
                    submit(batch, attempt + 1)

        top_up()
        try:
            while pending or given_up:
                while given_up:
                    yield given_up.pop()
                    top_up()
                if not pending:
                    break
                if not finished.has_ready():
                    if watch.due():
                        for worker, futures, why in watch.stalled(self.client, batch_of):
                            abandon(futures, [worker], why)
                    time.sleep(POLL_S)
                    continue
                future = next(finished)
                if future not in batch_of:
                    continue  # taken from a stalled worker since
                batch, attempt = batch_of[future]
                budget = task_budget_s(batch)
                try:
                    # The result is fetched from the worker that holds it: a stopped one
                    # never answers.
                    worker, result = future.result(timeout=budget)
                except TimeoutError:
                    holders = self.client.who_has([future]).get(future.key, ())
                    abandon([future], holders, f"worker {', '.join(holders) or '?'} did not "
                            f"hand over a result in {budget:g} s: stopped or hung")  # fmt: skip
                    continue
                except Exception as exc:
                    # A worker that dies after finishing a task loses its result before the
                    # client has it; distributed then fails the gather (seen: "Couldn't gather
                    # keys", then a RuntimeError). The runs are pure: compute the batch again.
                    if future.status == "error" or attempt >= self.retries:
                        raise
                    log.warning(
                        "dask: lost a result (%s: %s); resubmitting", type(exc).__name__, exc
                    )
                    pending.discard(future)
                    del batch_of[future]
                    future.release()
                    submit(batch, attempt + 1)
                    continue
                pending.discard(future)
                del batch_of[future]
                watch.warm.add(worker)
                future.release()
                top_up()  # keep the cluster busy while the client writes this result
                if ship:
                    result, files = result
                    _write_shipped(files)  # before the rows: a journaled run has its files
                yield result
        finally:
            if pending:
                self.client.cancel(list(pending))

    def _placement(self) -> dict[str, Any] | None:
        """Where a task may run: anywhere, or only on the workers not shunned (None: none
        left)."""
        if not self._shunned:
            return {}
        healthy = sorted(set(self._nthreads) - self._shunned)
        if not healthy:
            self._nthreads = self.client.nthreads()  # workers may have joined since
            healthy = sorted(set(self._nthreads) - self._shunned)
        return {"workers": healthy, "allow_other_workers": False} if healthy else None

    def terminate(self) -> None:
        """Interrupted: cancel what is in flight and close (a local cluster's workers go too)."""
        self.close()

    def close(self) -> None:
        try:
            if self.client is not None:
                self.client.close()
        finally:
            try:
                if self._cluster is not None:
                    self._cluster.close()
            finally:
                self._quieted.setLevel(self._log_level)
