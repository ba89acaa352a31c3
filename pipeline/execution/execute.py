"""What a worker does: a task of runs in, their result columns out (and trajectory files).

A :class:`Task` carries validated cases (the planner validated each distinct section once;
the worker does not again). Runs of an engine that integrates many at once
(``simulate_batch``, the SIMD lanes of the fast engine) are handed over together. A run that
fails numerically, or raises, gets ``status='failed'`` and the message; it never takes the
task down. A failure to write a trajectory file (disk full, permissions, memory, the Rerun
SDK's writer thread giving up) is not the run's result: it is marked ``transient``, not
cached, and the next invocation computes the run again.

This module must stay importable without Hydra, and a task picklable.
"""

from __future__ import annotations

import errno
import json
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tetherlift as tl
from tetherlift.engines.base import OutOfWallTime, wall_budget

from ..config.schema import Case, flatten
from ..errors import Interrupted
from ..files import atomic_write_text
from ..sinks import (
    DEFAULT_SINKS,
    FORMAT_FILE,
    FORMAT_KEY,
    RUN_KEY,
    SINKS,
    RunRecord,
    file_record,
    files_stamp,
    remove_other_sinks_files,
    sink_files,
)
from .runner import fewer_collections

#: Result columns a worker returns, besides the metrics (:data:`tetherlift.METRIC_NAMES`).
RESULT_COLUMNS = ("run_id", "status", "status_reason", "transient", "files", "compute_s")

#: The file the project writes in every run directory it makes: what tells its directories
#: from anything else under ``STUDY/runs/`` (the clean-up of leftover run directories removes
#: only directories that hold it, and in them only the project's files).
RUN_MARKER = ".tetherlift-run"


def make_run_dir(run_dir: Path) -> None:
    """Make ``run_dir`` (a run's directory) and mark it as the project's. A symbolic link or a
    file in its place is refused (``OSError``): the run's files are never written through a
    link, to wherever it points."""
    if run_dir.is_symlink() or (run_dir.exists() and not run_dir.is_dir()):
        what = "a symbolic link" if run_dir.is_symlink() else "not a directory"
        raise OSError(errno.ENOTDIR, f"{run_dir} is {what}; the project writes only into "
                      "run directories it made (remove or rename it)")  # fmt: skip
    run_dir.mkdir(parents=True, exist_ok=True)
    marker = run_dir / RUN_MARKER
    if not marker.is_file():
        atomic_write_text(marker, f"{run_dir.name}\n")


@dataclass(frozen=True)
class Task:
    """A batch of runs for one worker call."""

    study: str
    run_ids: list[str]
    cases: list[Case]
    trajectory: list[bool]  #: per run: write its trajectory files
    runs_dir: str | None  #: trajectory files go to runs_dir/RUN_ID/
    sample_dt_s: float
    sinks: tuple[str, ...] = DEFAULT_SINKS
    number: int = 0  #: the task's number in its study (results are matched by it)
    max_run_s: float | None = None  #: wall-clock budget of a run (``runner.max_run_s``)

    def __len__(self) -> int:
        return len(self.cases)


@dataclass(frozen=True)
class RunSpec:
    """One run, for the single-run helpers (replay, tests)."""

    run_id: str
    study: str
    run: Mapping[str, Any]  #: the canonical run config
    runs_dir: str | None  #: write trajectory files under runs_dir/run_id/ (None: none)
    sample_dt_s: float
    sinks: tuple[str, ...] = DEFAULT_SINKS


def result_row(
    spec: RunSpec,
    status: str,
    reason: str,
    case: Case | None = None,
    result: tl.RunResult | None = None,
    compute_s: float = math.nan,
) -> dict[str, Any]:
    """The metrics-table row of one run: identity, outcome, parameters (dotted columns), the
    columns derived from the case, the metrics (NaN unless released) and the compute time;
    the same columns a study writes (its planner adds parameters, its workers results)."""
    row: dict[str, Any] = {
        "run_id": spec.run_id,
        "study": spec.study,
        "status": str(status),
        "status_reason": reason,
    }
    row.update(flatten(spec.run))
    derived = {"c_over_n": math.nan, "effective_rate_mps": math.nan}
    if case is not None:
        derived.update(case.derived())
    row.update(derived)
    metrics = dict.fromkeys(tl.METRIC_NAMES, math.nan) if result is None else result.metrics()
    row.update(metrics)
    row["compute_s"] = compute_s
    return row


def write_trajectory_files(run_dir: Path, spec: RunSpec, case: Case, result: tl.RunResult) -> dict:
    """One file per sink in ``run_dir``, each written atomically; ``{file name: record}``
    (its size and digest, :func:`pipeline.sinks.file_record`), and under ``FORMAT_KEY`` what
    they are (:func:`pipeline.sinks.files_stamp`). The same record goes beside the files
    (``FORMAT_FILE``), for the runs whose files the journal does not list."""
    make_run_dir(run_dir)
    record = RunRecord(spec.run_id, spec.study, spec.run, case.system, result)
    files: dict[str, Any] = {FORMAT_KEY: files_stamp(spec.sinks, spec.sample_dt_s)}
    for name in spec.sinks:
        sink = SINKS[name]
        path = run_dir / sink.file_name
        sink.write(path, record)
        if not sink.is_complete(path):  # a writer thread that met a full disk stays silent
            raise OSError(errno.EIO, f"{path} was not written whole (is the disk full?)")
        files[sink.file_name] = file_record(path)
    remove_other_sinks_files(run_dir, sink_files(spec.sinks))
    beside = {RUN_KEY: spec.run_id, **files}  # the run it vouches for: a copied directory is not
    atomic_write_text(run_dir / FORMAT_FILE, json.dumps(beside, sort_keys=True) + "\n")
    return files


#: What a run can meet that is not its result but a circumstance of where and when it ran:
#: its wall-clock budget (the machine's load, a runner setting), memory, an I/O error. A run
#: that meets one is recorded with its cause and marked ``transient``: never served as its
#: result, computed again by the next command.
TRANSIENT = (OutOfWallTime, MemoryError, OSError)


@dataclass
class Outcome:
    """What a worker got of one run: a result, or the message of what stopped it and whether
    that is a circumstance (:data:`TRANSIENT`) rather than the run's own failure."""

    result: tl.RunResult | None
    error: str = ""
    transient: bool = False
    compute_s: float = math.nan


def _failure(exc: Exception, compute_s: float) -> Outcome:
    """The :class:`Outcome` of a run that raised ``exc``. An interruption of the command (a
    signal turned into :class:`~pipeline.errors.Interrupted` in this process, as with
    ``runner.backend=serial``) is no outcome at all: it goes on up."""
    if isinstance(exc, Interrupted):
        raise exc
    if isinstance(exc, TRANSIENT):
        return Outcome(None, f"environment: {type(exc).__name__}: {exc}", True, compute_s)
    return Outcome(None, f"{type(exc).__name__}: {exc}", False, compute_s)


def _simulate_all(task: Task) -> list[Outcome]:
    """The :class:`Outcome` of every run of the task, in order."""
    out: list[Any] = [None] * len(task)
    groups: dict[tuple, list[int]] = {}
    for i, case in enumerate(task.cases):
        if case.simulated and hasattr(tl.ENGINES[case.options.engine], "simulate_batch"):
            groups.setdefault((case.options, task.trajectory[i]), []).append(i)
        else:
            out[i] = _one(case, task.sample_dt_s if task.trajectory[i] else None)
    for (options, trajectory), members in groups.items():
        engine = tl.ENGINES[options.engine]
        runs = [
            (c.system, c.orbit, c.attitude, c.scheme, c.release)
            for c in (task.cases[i] for i in members)
        ]
        started = time.perf_counter()
        try:
            results = engine.simulate_batch(runs, options, task.sample_dt_s if trajectory else None)
        except OutOfWallTime as late:  # the others' results are there: only those are lost
            results = late.results or [None] * len(members)
            share = (time.perf_counter() - started) / len(members)
            for i, result in zip(members, results, strict=True):
                out[i] = Outcome(result, "", False, share) if result is not None else (
                    _failure(late, share))  # fmt: skip
            continue
        except Exception as exc:  # one bad run must not fail its neighbours: run them one by one
            if isinstance(exc, Interrupted):
                raise
            for i in members:
                out[i] = _one(task.cases[i], task.sample_dt_s if trajectory else None)
            continue
        share = (time.perf_counter() - started) / len(members)
        for i, result in zip(members, results, strict=True):
            out[i] = Outcome(result, "", False, share)
    return out


def _one(case: Case, sample_dt_s: float | None) -> Outcome:
    started = time.perf_counter()
    try:
        return Outcome(case.simulate(sample_dt_s), "", False, time.perf_counter() - started)
    except Exception as exc:
        return _failure(exc, time.perf_counter() - started)


def execute_task(task: Task) -> tuple[int, dict[str, list]]:
    """Run a task; ``(task number, result columns)``, one entry per run in task order."""
    with fewer_collections():
        return _execute_task(task)


def given_up(task: Task, reason: str) -> tuple[int, dict[str, list]]:
    """The result columns of a task the executor gave up on (its worker died each time it ran
    it): every run failed for the environment, ``transient`` (computed again next time)."""
    outcomes = [Outcome(None, f"environment: {reason}", True) for _ in task.cases]
    return task.number, _columns(task, outcomes, write_files=False)


execute_task.given_up = given_up  # what an executor calls (pipeline.execution.runner)


def _execute_task(task: Task) -> tuple[int, dict[str, list]]:
    with wall_budget(task.max_run_s):
        outcomes = _simulate_all(task)
    return task.number, _columns(task, outcomes)


def _columns(task: Task, outcomes: list[Outcome], write_files: bool = True) -> dict[str, list]:
    """The result columns of ``outcomes`` (the task's runs, in order); each run's trajectory
    files written where asked."""
    columns: dict[str, list] = {name: [] for name in (*RESULT_COLUMNS, *tl.METRIC_NAMES)}
    for i, outcome in enumerate(outcomes):
        result, transient, files, compute_s = (
            outcome.result, outcome.transient, None, outcome.compute_s
        )  # fmt: skip
        if result is None:
            status, reason = tl.FAILED, outcome.error
        else:
            status, reason = result.status, result.status_reason
        want = write_files and task.trajectory[i]
        if result is not None and want and result.trajectory is not None:
            started = time.perf_counter()
            case = task.cases[i]
            spec = RunSpec(task.run_ids[i], task.study, case.run_config(), task.runs_dir,
                           task.sample_dt_s, task.sinks)  # fmt: skip
            try:
                sizes = write_trajectory_files(
                    Path(task.runs_dir) / spec.run_id, spec, case, result
                )
                files = _json(sizes)
            except Exception as exc:  # a file not written is not the run's result: retried
                if isinstance(exc, Interrupted):
                    raise
                status, transient = tl.FAILED, True
                reason = f"environment: {type(exc).__name__}: {exc}"
            compute_s += time.perf_counter() - started
        metrics = result.metrics() if result is not None and not transient else {}
        columns["run_id"].append(task.run_ids[i])
        columns["status"].append(str(status))
        columns["status_reason"].append(reason)
        columns["transient"].append(transient)
        columns["files"].append(files)
        columns["compute_s"].append(compute_s)
        for name in tl.METRIC_NAMES:
            columns[name].append(metrics.get(name, math.nan))
    return columns


def _json(files: dict[str, Any]) -> str:
    return json.dumps(files, sort_keys=True, separators=(",", ":"))


def execute(spec: RunSpec) -> dict[str, Any]:
    """Run one ``spec`` (its run config is validated here); its metrics-table row."""
    from ..config.schema import build_case

    started = time.perf_counter()
    case = result = None
    try:
        case = build_case(spec.run)
        want = spec.runs_dir is not None and case.simulated and bool(spec.sinks)
        result = case.simulate(spec.sample_dt_s if want else None)
        status, reason = result.status, result.status_reason
        if want and result.trajectory is not None:
            write_trajectory_files(Path(spec.runs_dir) / spec.run_id, spec, case, result)
    except Exception as exc:
        status, reason, result = tl.FAILED, _failure(exc, math.nan).error, None
    return result_row(spec, status, reason, case, result, time.perf_counter() - started)
