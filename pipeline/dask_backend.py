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
reruns the tasks it held on the remaining (or restarted) workers.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import os
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

from .config import ConfigError
from .files import atomic_write_bytes

log = logging.getLogger("pipeline")

#: Batches in flight per worker thread (as the process backend).
BATCHES_PER_THREAD = 4
#: How often the number of worker threads is re-read from the scheduler (clusters scale).
REFRESH_S = 5.0


SECURITY_KEYS = ("ca_file", "cert_file", "key_file")


def check_options(runner: Mapping[str, Any]) -> None:
    """Validate the dask options of a ``runner`` config section (one-line ConfigError); needs
    no ``distributed``, so a study can call it while planning."""
    _check_options(
        runner.get("address"),
        runner.get("dashboard", False),
        runner.get("retries", 3),
        runner.get("ship_trajectories", False),
        runner.get("security"),
    )


def _check_options(address: Any, dashboard: Any, retries: Any, ship: Any, security: Any) -> None:
    if address is not None and (not isinstance(address, str) or not address.strip()):
        raise ConfigError(f"runner.address must be a scheduler address or null, got {address!r}")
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
    worker removed it from its scratch copy (:func:`pipeline.execute.write_trajectory_files`)."""
    from .sinks import remove_other_sinks_files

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
    dashboard : bool
        Local cluster: serve the dashboard (``:8787``, needs bokeh); otherwise none.
    retries : int
        Times a failing task is retried (a worker lost mid-task is handled by the
        scheduler itself: its tasks are rescheduled, ``distributed.scheduler.allowed-failures``).
    ship_trajectories : bool
        Send trajectory files back to the client instead of writing them on the workers.
    """

    options = ("address", "dashboard", "retries", "ship_trajectories", "security")

    def __init__(
        self,
        workers: int | None = None,
        address: str | None = None,
        dashboard: bool = False,
        retries: int = 3,
        ship_trajectories: bool = False,
        security: Mapping[str, str] | None = None,
    ) -> None:
        _check_options(address, dashboard, retries, ship_trajectories, security)
        self._security = security
        try:
            import distributed  # noqa: F401
        except ImportError as exc:
            raise RuntimeError(
                "runner.backend=dask needs dask[distributed]: pip install 'tetherlift[cluster]'"
                f" ({exc})"
            ) from None
        self.retries = retries
        self.ship_trajectories = ship_trajectories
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
        try:
            security = self._tls()
            if address.endswith(".json") and Path(address).is_file():
                self.client = Client(scheduler_file=address, timeout="30s", security=security)
            else:
                self.client = Client(address, timeout="30s", security=security)
        except (OSError, TimeoutError) as exc:
            raise ConfigError(
                f"runner.address={address}: no Dask scheduler answered ({exc})"
            ) from None
        wanted = workers or 1
        if self._threads() < wanted:
            log.info("dask: waiting for %d worker(s) at %s", wanted, address)
            self.client.wait_for_workers(wanted)
        self.workers = max(self._threads(), 1)

    def _threads(self) -> int:
        return sum(self.client.nthreads().values())

    def _window(self) -> int:
        now = time.monotonic()
        if now - self._threads_at >= REFRESH_S:
            self._threads_at = now
            self.workers = self._threads() or self.workers  # keep the last count at 0
        return BATCHES_PER_THREAD * self.workers

    def map_unordered(self, fn: Callable[[Any], Any], batches: Iterable[Any]) -> Iterator[Any]:
        from distributed import as_completed

        batches = iter(batches)

        def task(batch: Any) -> tuple:
            if self.ship_trajectories:
                return (_run_shipping, fn, batch)
            return (fn, _absolute_runs_dir(batch))

        pending: set = set()
        finished = as_completed()
        batch_of: dict = {}  # future -> (batch, times resubmitted)

        def submit(batch: Any, attempt: int = 0) -> None:
            future = self.client.submit(*task(batch), retries=self.retries, pure=False)
            batch_of[future] = (batch, attempt)
            pending.add(future)
            finished.add(future)

        def top_up() -> None:
            for batch in itertools.islice(batches, max(0, self._window() - len(pending))):
                submit(batch)

        top_up()
        try:
            for future in finished:
                pending.discard(future)
                batch, attempt = batch_of.pop(future)
                try:
                    result = future.result()
                except Exception as exc:
                    # A worker that dies after finishing a task loses its result before the
                    # client has it; distributed then fails the gather (seen: "Couldn't gather
                    # keys", then a RuntimeError). The runs are pure: compute the batch again.
                    if future.status == "error" or attempt >= self.retries:
                        raise
                    log.warning(
                        "dask: lost a result (%s: %s); resubmitting", type(exc).__name__, exc
                    )
                    future.release()
                    submit(batch, attempt + 1)
                    continue
                future.release()
                top_up()  # keep the cluster busy while the client writes this result
                if self.ship_trajectories:
                    result, files = result
                    _write_shipped(files)  # before the rows: a journaled run has its files
                yield result
        finally:
            if pending:
                self.client.cancel(list(pending))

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
