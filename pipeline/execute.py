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
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tetherlift as tl
from tetherlift.engines.base import wall_budget

from .config import Case, flatten
from .files import atomic_write_text
from .runner import fewer_collections
from .sinks import (
    DEFAULT_SINKS,
    FORMAT_FILE,
    FORMAT_KEY,
    SINKS,
    RunRecord,
    files_stamp,
    remove_other_sinks_files,
    sink_files,
)

#: Result columns a worker returns, besides the metrics (:data:`tetherlift.METRIC_NAMES`).
RESULT_COLUMNS = ("run_id", "status", "status_reason", "transient", "files", "compute_s")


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
    """One file per sink in ``run_dir``, each written atomically; ``{file name: bytes}``, and
    under ``FORMAT_KEY`` what they are (:func:`pipeline.sinks.files_stamp`)."""
    record = RunRecord(spec.run_id, spec.study, spec.run, case.system, result)
    sizes: dict[str, int | str] = {FORMAT_KEY: files_stamp(spec.sinks, spec.sample_dt_s)}
    for name in spec.sinks:
        sink = SINKS[name]
        path = run_dir / sink.file_name
        sink.write(path, record)
        if not sink.is_complete(path):  # a writer thread that met a full disk stays silent
            raise OSError(errno.EIO, f"{path} was not written whole (is the disk full?)")
        sizes[sink.file_name] = path.stat().st_size
    remove_other_sinks_files(run_dir, sink_files(spec.sinks))
    atomic_write_text(run_dir / FORMAT_FILE, f"{sizes[FORMAT_KEY]}\n")
    return sizes


def _simulate_all(task: Task) -> list[tuple[tl.RunResult | None, str, float]]:
    """``(result, error message, compute time)`` of every run of the task, in order."""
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
        except Exception:  # one bad run must not fail its neighbours: run them one by one
            for i in members:
                out[i] = _one(task.cases[i], task.sample_dt_s if trajectory else None)
            continue
        share = (time.perf_counter() - started) / len(members)
        for i, result in zip(members, results, strict=True):
            out[i] = (result, "", share)
    return out


def _one(case: Case, sample_dt_s: float | None) -> tuple[tl.RunResult | None, str, float]:
    started = time.perf_counter()
    try:
        return case.simulate(sample_dt_s), "", time.perf_counter() - started
    except Exception as exc:
        return None, f"{type(exc).__name__}: {exc}", time.perf_counter() - started


def execute_task(task: Task) -> tuple[int, dict[str, list]]:
    """Run a task; ``(task number, result columns)``, one entry per run in task order."""
    with fewer_collections():
        return _execute_task(task)


def _execute_task(task: Task) -> tuple[int, dict[str, list]]:
    columns: dict[str, list] = {name: [] for name in (*RESULT_COLUMNS, *tl.METRIC_NAMES)}
    with wall_budget(task.max_run_s):
        outcomes = _simulate_all(task)
    for i, (result, error, compute_s) in enumerate(outcomes):
        transient, files = False, None
        if result is None:
            status, reason = tl.FAILED, error
        else:
            status, reason = result.status, result.status_reason
        if result is not None and task.trajectory[i] and result.trajectory is not None:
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
    return task.number, columns


def given_up(task: Task, reason: str) -> tuple[int, dict[str, list]]:
    """The result of a task its executor gave up (its worker lost, stopped or hung, again and
    again; :func:`pipeline.runner.give_up`): every run ``failed`` with ``environment: REASON``,
    transient (a circumstance, not the run's result: the next command computes it again)."""
    columns: dict[str, list] = {name: [] for name in (*RESULT_COLUMNS, *tl.METRIC_NAMES)}
    for run_id in task.run_ids:
        for name, value in (("run_id", run_id), ("status", str(tl.FAILED)),
                            ("status_reason", f"environment: {reason}"), ("transient", True),
                            ("files", None), ("compute_s", math.nan)):  # fmt: skip
            columns[name].append(value)
        for name in tl.METRIC_NAMES:
            columns[name].append(math.nan)
    return task.number, columns


execute_task.given_up = given_up  # type: ignore[attr-defined]


def _json(sizes: dict[str, int | str]) -> str:
    import json

    return json.dumps(sizes, sort_keys=True, separators=(",", ":"))


def execute(spec: RunSpec) -> dict[str, Any]:
    """Run one ``spec`` (its run config is validated here); its metrics-table row."""
    from .config import build_case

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
        status, reason, result = tl.FAILED, f"{type(exc).__name__}: {exc}", None
    return result_row(spec, status, reason, case, result, time.perf_counter() - started)
