"""One study, end to end: plan -> skip what the journal has -> execute -> write -> table.

:func:`plan_study` validates a composed config into a :class:`StudyPlan` and writes nothing: it
counts the runs before building any, validates each, and refuses bad paths. :func:`run_plan`
executes it under the study's lock: the runs the journal does not hold (or holds only as an
environmental failure) go to the executor in tasks; finished runs are journaled about once a
second; ``metrics.parquet`` is streamed from the journal in plan order. Ctrl-C or SIGTERM
keeps every finished run and stops the workers (:class:`~pipeline.errors.Interrupted`).
"""

from __future__ import annotations

import difflib
import hashlib
import json
import logging
import os
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

if TYPE_CHECKING:
    import pandas as pd

import tetherlift as tl

from ..config.compose import paper_configuration
from ..config.plan import Chunk, RunTable, case_keys, run_keys
from ..config.schema import ConfigError, build_case, run_config_of
from ..config.schema import run_id as model_run_id
from ..errors import Interrupted, count, first_line
from ..files import is_temp, remove_stale_temps
from ..sinks import (
    FORMAT_FILE,
    SINKS,
    files_are_intact,
    files_stamp,
    sink_files,
    written_record,
)
from ..store.journal import (
    DoneIndex,
    Journal,
    column_to_numpy,
    columns_to_table,
    provenance,
    read_provenance,
    read_table,
    readable,
    text_equals,
)
from ..store.locks import deferred_signals, exclusive, interruptible
from ..studies.sweep import run_table
from .execute import RUN_MARKER, Task, execute_task
from .runner import BACKENDS, Progress, backend_options, make_executor

log = logging.getLogger("pipeline")

STUDY_NAME_CHARS = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-")
#: Default ``study.max_runs``: a sweep larger than this is refused before it starts.
MAX_RUNS = 5_000_000
#: Default ``outputs.max_samples``: samples a trajectory may hold.
MAX_SAMPLES = 200_000
#: The largest ``outputs.max_samples``: a run's trajectory is held in memory (12 columns of
#: doubles, and the sinks' copies), so its length is bounded whatever the setting.
MAX_SAMPLES_LIMIT = 2_000_000
#: Finished runs are journaled at least this often, s (what a kill can lose).
JOURNAL_EVERY_S = 1.0
#: Work per task: runs without trajectories are cheap, with trajectories far dearer (their files).
TASK_RUNS, TASK_RUNS_TRAJECTORIES = 512, 32


@dataclass(frozen=True)
class TrajectoryPolicy:
    """Which runs keep trajectory files (``outputs.trajectories``).

    ``true``/``all``: every run; ``false``/``none``: none; an integer N: N runs spread evenly
    over the sweep; ``extrema:COLUMN``: the runs at the local extrema of COLUMN along the first
    swept key (per value of the other swept keys), chosen after the sweep. Any run can be
    replayed later whatever the policy (``python -m pipeline replay``).
    """

    kind: str  # all | none | count | extrema
    count: int = 0
    column: str = ""

    @classmethod
    def parse(cls, value: Any) -> TrajectoryPolicy:
        if value is True or value == "all":
            return cls("all")
        if value is False or value == "none":
            return cls("none")
        if isinstance(value, int) and not isinstance(value, bool) and value >= 0:
            return cls("count", count=value) if value else cls("none")
        if isinstance(value, str) and value.startswith("extrema:") and value[8:]:
            column = value[8:]
            if column not in tl.METRIC_NAMES:
                close = difflib.get_close_matches(column, tl.METRIC_NAMES, n=1)
                hint = f"; did you mean extrema:{close[0]}?" if close else ""
                raise ConfigError(
                    f"outputs.trajectories=extrema:COLUMN needs a metric column, got {column!r}"
                    f"{hint} (the metrics: {', '.join(tl.METRIC_NAMES)})"
                )
            return cls("extrema", column=column)
        raise ConfigError(
            "outputs.trajectories must be true or false, all or none, a number of runs to "
            f"keep, or extrema:COLUMN; got {value!r}"
        )

    def during_sweep(self, total: int) -> Any:
        """A test ``positions -> bool array``: the runs whose files the sweep itself writes."""
        if self.kind == "all":
            return lambda positions: np.ones(len(positions), dtype=bool)
        if self.kind == "count":
            chosen = np.unique(np.round(np.linspace(0, total - 1, min(self.count, total))))
            return lambda positions: np.isin(positions, chosen)
        return lambda positions: np.zeros(len(positions), dtype=bool)


@dataclass
class StudyPlan:
    """A validated study: its runs (lazy) and where they go. Building one writes nothing."""

    name: str
    study_dir: Path
    runs: RunTable
    swept: list[str]
    config: dict[str, Any]
    policy: TrajectoryPolicy
    sample_dt_s: float
    sinks: tuple[str, ...]
    workers: int | None
    backend: str
    batch_size: int | None
    reports_dir: Path
    max_run_s: float | None = None  #: a run's wall-clock budget (``runner.max_run_s``)
    retry_failed: bool = False
    accumulate: bool = False  #: the table holds every run ever journaled here (``single``)
    keys: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.uint64))
    stats: dict[str, Any] = field(default_factory=dict)
    #: The plan's metrics table, in ``study_dir``: ``metrics.parquet``, the study's, but for the
    #: plans an optimization runs for each batch of trials, which must leave it alone.
    table_name: str = "metrics.parquet"
    #: Whether ``config`` is the paper's (:func:`pipeline.config.compose.paper_configuration`),
    #: found when the study is planned and recorded in its table's provenance.
    paper: dict[str, Any] | None = None

    @property
    def trajectories(self) -> bool:
        return self.policy.kind != "none"

    @property
    def runs_dir(self) -> Path:
        return self.study_dir / "runs"

    @property
    def table_path(self) -> Path:
        return self.study_dir / self.table_name

    def digest(self) -> str:
        """sha256 of the plan's run keys, in order (is the table this plan's?)."""
        return hashlib.sha256(self.keys.tobytes()).hexdigest()


def _flag(where: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(f"{where} must be true or false, got {value!r}")
    return value


#: The most worker processes a command starts: a number beyond it is a slip (an operating
#: system gives a process a few thousand at most), not a machine.
MAX_WORKERS = 10_000


def _count(where: str, value: Any, most: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ConfigError(f"{where} must be a positive integer, got {_shown(value)}")
    if most is not None and value > most:
        raise ConfigError(f"{where} must be at most {most:,}, got {_shown(value)}")
    return value


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else f"a number of {len(text)} digits"


#: The longest name of a file or directory (Linux, macOS: 255 bytes).
NAME_MAX = 255


def check_path(key: str, value: Any) -> Path:
    """``paths.KEY``: ``~`` expanded; an existing writable directory, or one to be made (with
    its missing parents) under a writable directory. Found before any run (one line, exit 2);
    nothing is made here."""
    if not isinstance(value, str) or not value:
        raise ConfigError(f"paths.{key} must be a path, got {value!r}")
    path = Path(value).expanduser()
    long = [part for part in path.parts if len(os.fsencode(part)) > NAME_MAX]
    if long:
        raise ConfigError(
            f"paths.{key}: a name in it is longer than a file system allows ({NAME_MAX} bytes): "
            f"{long[0][:40]}..."
        )
    probe = path
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent  # the nearest existing ancestor
    if not probe.is_dir():
        raise ConfigError(f"paths.{key}={value}: {probe} is a file, not a directory")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise ConfigError(f"paths.{key}={value}: {probe} is not writable")
    return path


def plan_study(cfg: Mapping[str, Any]) -> StudyPlan:
    """Validate a composed config (plain containers) into a plan; bad input -> ConfigError."""
    study = cfg.get("study") or {}
    name = study.get("name")
    if not isinstance(name, str) or not name or not set(name) <= STUDY_NAME_CHARS:
        raise ConfigError(f"study.name must be a plain name, got {name!r}")
    outputs, runner, paths = cfg["outputs"], cfg["runner"], cfg["paths"]
    policy = TrajectoryPolicy.parse(outputs.get("trajectories"))
    dt_s = outputs.get("sample_dt_s")
    if isinstance(dt_s, bool) or not isinstance(dt_s, int | float) or not dt_s > 0:
        raise ConfigError(f"outputs.sample_dt_s must be > 0, got {dt_s!r}")
    max_samples = _count("outputs.max_samples", outputs.get("max_samples", MAX_SAMPLES))
    if max_samples > MAX_SAMPLES_LIMIT:
        raise ConfigError(
            f"outputs.max_samples={max_samples:,} is more than {MAX_SAMPLES_LIMIT:,}: a "
            "trajectory is held in memory whole; sample more coarsely (outputs.sample_dt_s)"
        )
    sinks = outputs.get("sinks")
    if not isinstance(sinks, list | tuple) or not all(isinstance(n, str) for n in sinks):
        raise ConfigError(f"outputs.sinks must be a list of sink names, got {sinks!r}")
    for sink in sinks:
        if sink not in SINKS:
            raise ConfigError(f"outputs.sinks: {SINKS.unknown(sink)}")
    workers = runner.get("workers")
    if workers is not None:
        _count("runner.workers", workers, MAX_WORKERS)
    batch = runner.get("batch_size")
    if batch is not None:
        _count("runner.batch_size", batch)
    backend = runner.get("backend")
    if backend not in BACKENDS:
        raise ConfigError(f"runner.backend: {BACKENDS.unknown(backend)}")
    backend_options(runner)
    max_run_s = runner.get("max_run_s")
    if max_run_s is not None and (
        isinstance(max_run_s, bool) or not isinstance(max_run_s, int | float) or max_run_s <= 0
    ):
        raise ConfigError(f"runner.max_run_s must be > 0 or null, got {max_run_s!r}")
    if backend == "dask":
        from .dask_backend import check_options

        check_options(runner)
    data_dir = check_path("data", paths.get("data"))
    reports_dir = check_path("reports", paths.get("reports"))
    max_runs = _count("study.max_runs", study.get("max_runs", MAX_RUNS))
    plan = StudyPlan(
        name=name,
        study_dir=data_dir / name,
        runs=run_table(cfg, max_runs),
        swept=[],
        config=dict(cfg),
        policy=policy,
        sample_dt_s=float(dt_s),
        sinks=tuple(dict.fromkeys(sinks)),
        workers=workers,
        backend=backend,
        batch_size=batch,
        reports_dir=reports_dir,
        max_run_s=None if max_run_s is None else float(max_run_s),
        retry_failed=_flag("study.retry_failed", study.get("retry_failed", False)),
        accumulate=_flag("study.accumulate", study.get("accumulate", False)),
        paper=paper_configuration(cfg),
    )
    return _with_runs_checked(plan, max_samples)


def plan_batch(
    plan: StudyPlan,
    runs: list[Mapping[str, Any]],
    *,
    deployment: Mapping[str, Any] | None = None,
    trajectories: bool = False,
    table_name: str = "metrics.parquet",
) -> StudyPlan:
    """``runs`` (dotted overrides of ``plan``'s run sections, its ``deployment`` section
    replaced where given) as a plan of their own, with every option ``plan`` was given and
    checked: how a kind that drives its own batches (the optimizer's trials) hands them to
    the loop. Only the runs are validated; nothing is composed or planned again."""
    base = dict(plan.runs.base)
    if deployment is not None:
        base["deployment"] = dict(deployment)
    cases = [dict(r) for r in runs] or [{}]
    batch = replace(
        plan,
        runs=RunTable(base, cases, {}, list(case_keys(cases))),
        policy=TrajectoryPolicy.parse(trajectories),
        table_name=table_name,
        stats={},
    )
    outputs = plan.config["outputs"]
    return _with_runs_checked(
        batch, _count("outputs.max_samples", outputs.get("max_samples", MAX_SAMPLES))
    )


def _with_runs_checked(plan: StudyPlan, max_samples: int) -> StudyPlan:
    """``plan`` with its runs validated, their keys in plan order and a repeated run found."""
    plan.swept = plan.runs.swept
    keys = []
    # Every run validated first (its cases only to check its trajectory's samples).
    for chunk in plan.runs.chunks(columns=plan.trajectories, cases=plan.trajectories):
        keys.append(chunk.keys)
        if plan.trajectories:
            _check_samples(chunk, plan, max_samples)
    keys = np.concatenate(keys) if keys else np.zeros(0, dtype=np.uint64)
    _, first = np.unique(keys, return_index=True)  # the same run twice: computed once
    if len(first) < len(keys):
        first.sort()
        plan.runs.duplicates = np.setdiff1d(np.arange(len(keys)), first)
        keys = keys[first]
    plan.keys = plan.runs.known_keys = keys
    return plan


def _check_samples(chunk: Chunk, plan: StudyPlan, max_samples: int) -> None:
    for i, case in enumerate(chunk.cases):
        if not case.simulated:
            continue
        span = case.span
        end_s = case.scheme.duration_s(span) + case.release.max_wait_orbits * case.orbit.period_s
        samples = end_s / plan.sample_dt_s
        if samples > max_samples:
            where = ", ".join(
                f"{k}={chunk.columns[k][i]!r}" for k in plan.swept if k in chunk.columns
            )
            raise ConfigError(
                f"outputs.sample_dt_s={plan.sample_dt_s:g} gives {samples:,.0f} trajectory "
                f"samples, more than outputs.max_samples={max_samples:,}"
                + (f" (in the run with {where})" if where else "")
                + "; sample more coarsely or keep no trajectory for it"
            )


def _table_holds(plan: StudyPlan) -> bool:
    """``metrics.parquet`` is this plan's table, written for this study config (a changed
    report setting, say a threshold, rewrites it)."""
    try:
        stored = read_provenance(plan.table_path)
    except (OSError, KeyError, ValueError, pa.ArrowException):
        return False
    same_config = stored.get("study_config") == json.loads(json.dumps(plan.config, default=str))
    same_config &= stored.get("paper_configuration") == plan.paper  # the study file unedited
    if not (same_config and stored.get("plan_sha256") == plan.digest()):
        return False
    try:  # its pages too: a table damaged inside is written again from the journal
        readable(plan.table_path)
    except (OSError, ValueError, pa.ArrowException) as exc:
        detail = first_line(exc)
        log.warning("study %s: %s is damaged (%s); written again from the journal",
                    plan.name, plan.table_path, detail)  # fmt: skip
        return False
    return True


def _held(index: DoneIndex, keys: np.ndarray, plan: StudyPlan) -> np.ndarray:
    """Which of the runs ``keys`` the journal holds as they are (a transient failure, or a
    failure with ``study.retry_failed``, is computed again), files aside."""
    at = index.lookup(keys)
    held = at >= 0
    if held.any():
        hit = at[held]
        again = index.transient[hit] | (index.failed[hit] & plan.retry_failed)
        held[np.flatnonzero(held)[again]] = False
    return held


def _done(
    index: DoneIndex, chunk: Chunk, held: np.ndarray, want_files: np.ndarray, plan: StudyPlan
) -> np.ndarray:
    """Which runs of ``chunk`` the journal already holds (``held``: by :func:`_held`), with
    their files where wanted."""
    done = held.copy()
    at = index.lookup(chunk.keys)
    expected = sink_files(plan.sinks)
    current = files_stamp(plan.sinks, plan.sample_dt_s)
    for i in np.flatnonzero(done & want_files):
        if not chunk.cases[i].simulated or index.failed[at[i]]:
            continue
        recorded = index.files.get(int(chunk.keys[i]), {})
        run_dir = plan.runs_dir / chunk.run_ids[i]
        # Other sink code or sampling, a file missing, truncated or damaged: compute it again.
        done[i] = files_are_intact(run_dir, recorded, expected, current)
    return done


@dataclass
class _Pending:
    columns: dict[str, list]  #: the parameter columns of a task's runs


def _tasks(
    plan: StudyPlan,
    index: DoneIndex,
    held_all: np.ndarray,
    pending: dict[int, _Pending],
    counts: dict[str, int],
) -> Iterator[Task]:
    """The tasks of the runs still to compute, built chunk by chunk as the executor asks
    (``held_all``: :func:`_held` of every key of the plan, in plan order)."""
    keep = plan.policy.during_sweep(len(plan.runs))
    runs_dir = str(plan.runs_dir)
    number, taken = 0, 0
    for positions, keys in plan.runs.key_chunks():
        want = keep(positions)
        held = held_all[taken : taken + len(keys)]
        taken += len(keys)
        # Built: the runs to compute, and the journaled ones whose files are to be checked;
        # a journaled run that keeps no files is known cached by its key alone.
        need = ~held | want
        counts["cached"] += int((held & ~want).sum())
        if not need.any():
            continue  # nothing to build: a cached sweep costs one lookup of its keys
        positions, keys, want, held = positions[need], keys[need], want[need], held[need]
        chunk = plan.runs.chunk_of(positions, keys)
        todo = np.flatnonzero(~_done(index, chunk, held, want, plan))
        counts["cached"] += len(chunk) - len(todo)
        size = plan.batch_size or (TASK_RUNS_TRAJECTORIES if want.any() else TASK_RUNS)
        for start in range(0, len(todo), size):
            picks = todo[start : start + size].tolist()
            number += 1
            pending[number] = _Pending({k: [v[i] for i in picks] for k, v in chunk.columns.items()})
            counts["submitted"] += len(picks)
            yield Task(
                study=plan.name,
                run_ids=[chunk.run_ids[i] for i in picks],
                cases=[chunk.cases[i] for i in picks],
                trajectory=want[picks].tolist(),
                runs_dir=runs_dir,
                sample_dt_s=plan.sample_dt_s,
                sinks=plan.sinks,
                number=number,
                max_run_s=plan.max_run_s,
            )


def _journal_table(plan: StudyPlan, params: dict[str, list], results: dict[str, list]) -> pa.Table:
    """A task's rows: identity and outcome, the parameters, the metrics, the bookkeeping."""
    columns: dict[str, Any] = {
        "run_id": results["run_id"],
        "study": [plan.name] * len(results["run_id"]),
        "status": results["status"],
        "status_reason": results["status_reason"],
    }
    columns.update(params)
    for name in (*tl.METRIC_NAMES, "compute_s"):
        columns[name] = results[name]
    columns["run_key"] = run_keys(results["run_id"])
    columns["transient"] = results["transient"]
    columns["files"] = pa.array(results["files"], type=pa.string())
    return columns_to_table(columns)


def run_plan(plan: StudyPlan) -> dict[str, Any]:
    """Execute a plan: cached runs are read, the rest computed; returns summary stats.

    Raises :class:`~pipeline.errors.Interrupted` on SIGINT/SIGTERM (after journaling every
    finished run and stopping the workers) and :class:`~pipeline.errors.StorageError` when the
    journal cannot be written (the runs journaled so far are kept).
    """
    started = time.perf_counter()
    with exclusive(plan.study_dir, f"study {plan.name}"), interruptible():
        remove_stale_temps(plan.study_dir)  # debris of a killed sweep: files never renamed
        journal = Journal(plan.study_dir)
        journal.check()
        counts = {"cached": 0, "submitted": 0, "computed": 0, "failed": 0}
        try:
            _execute(plan, journal, counts)
            rewritten = bool(counts["computed"]) or not _table_holds(plan)
            if rewritten:
                _write_table(plan, journal)
                journal.compact()
            if plan.policy.kind == "extrema":
                _extrema_trajectories(plan)
            _remove_orphan_runs(plan, journal)
        except Interrupted as exc:
            kept = int((journal.index().lookup(plan.keys) >= 0).sum())
            raise Interrupted(
                f"interrupted: {kept} of {count(len(plan.keys), 'run')} kept; "
                "run the same command to resume",
                exc.exit_status - 128,
            ) from None
        status = read_table(plan.table_path, columns=["status"]).column(0)
    # This command's runs, the plan's (the table's first rows): an accumulated table also
    # holds earlier commands' runs, whose failures are not this command's.
    status = status.slice(0, len(plan.keys))
    failed = int(text_equals(status, "failed").sum())
    stats = {
        "study": plan.name,
        "runs": len(status),
        "computed": counts["computed"],
        "cached": len(status) - counts["computed"],
        "failed": failed,
        "released": int(text_equals(status, "released").sum()),
        "wall_s": time.perf_counter() - started,
        "rewritten": rewritten,
    }
    log.info(
        "study %s: %s (%d computed, %d cached), %d released, %d failed, %.1f s -> %s",
        plan.name, count(stats["runs"], "run"), stats["computed"], stats["cached"],
        stats["released"], failed, stats["wall_s"], plan.table_path,
    )  # fmt: skip
    plan.stats = stats
    return stats


def _execute(plan: StudyPlan, journal: Journal, counts: dict[str, int]) -> None:
    """Compute the runs the journal does not hold; journal them about once a second. On an
    interrupt, what finished is journaled and the workers are stopped before it propagates."""
    pending: dict[int, _Pending] = {}
    buffer: list[pa.Table] = []
    last_flush = time.monotonic()

    def flush() -> None:
        nonlocal last_flush
        with deferred_signals():  # a signal now would lose rows already computed
            if buffer:
                journal.append(pa.concat_tables(buffer, promote_options="permissive"))
                buffer.clear()
        last_flush = time.monotonic()

    index = journal.index()
    # Looked up once for every key: the tasks slice it chunk by chunk, and the runs to do are
    # counted from it (the tasks are made lazily: the count of the chunks made so far told a
    # sweep of 12 new runs in a million that 918,086 were to do). A journaled run whose
    # trajectory files are missing is found as its chunk is made: the total grows.
    held_all = _held(index, plan.keys, plan)
    tasks = _tasks(plan, index, held_all, pending, counts)
    first = next(tasks, None)
    if first is None:
        log.info("study %s: %s, all cached", plan.name, count(len(plan.keys), "run"))
        return
    held = int(held_all.sum())
    # "journaled", not "cached": a journaled run whose files are missing is computed again.
    log.info("study %s: %s, %d journaled", plan.name, count(len(plan.keys), "run"), held)
    executor = make_executor(plan.backend, plan.workers, runner=plan.config.get("runner"))
    progress = Progress(max(len(plan.keys) - held, counts["submitted"]), plan.name)
    clean = False
    try:
        for number, results in executor.map_unordered(execute_task, _chain(first, tasks)):
            table = _journal_table(plan, pending.pop(number).columns, results)
            buffer.append(table)
            failed = results["status"].count("failed")
            counts["computed"] += table.num_rows
            counts["failed"] += failed
            progress.grow(counts["submitted"])
            progress.update(table.num_rows, failed)
            if time.monotonic() - last_flush >= JOURNAL_EVERY_S:
                flush()
        clean = True
    finally:
        if not clean:
            executor.terminate()  # first: no worker keeps writing while we journal
        flush()
        progress.close()
        if clean:
            executor.close()


def _chain(first: Task, rest: Iterator[Task]) -> Iterator[Task]:
    yield first
    yield from rest


def _write_table(plan: StudyPlan, journal: Journal) -> None:
    meta = provenance(plan.config, plan.paper)
    record = json.loads(meta[b"tetherlift"])
    keys = plan.keys
    if plan.accumulate:  # every run of this model journaled here, the plan's first
        others = np.setdiff1d(journal.index().keys, plan.keys)
        current = _this_models_runs(journal, others)
        if len(current) < len(others):
            left = len(others) - len(current)
            log.info(
                "study %s: %d journaled run%s of another version of the model (or of a config "
                "it no longer accepts) left out of the table; the journal keeps %s",
                plan.name, left, "" if left == 1 else "s", "it" if left == 1 else "them",
            )  # fmt: skip
        keys = np.concatenate([plan.keys, current])
    record["plan_sha256"] = plan.digest()
    meta = {b"tetherlift": json.dumps(record, default=str).encode()}
    journal.write_table(plan.table_path, keys, meta)


def _this_models_runs(journal: Journal, keys: np.ndarray) -> np.ndarray:
    """Those of the journaled ``keys`` whose parameters the current model gives that run id.

    A table that accumulates every run (``+study=single``) must not show the numbers of an
    older model as if they were this one's: after an edit to the equations, a run of the same
    parameters has a new id, and the old row would sit beside it under one provenance. Each
    row is built again from its parameter columns (a few tens of microseconds a run)."""
    kept: set[int] = set()
    for row in journal.rows(keys):
        try:
            if model_run_id(build_case(run_config_of(row))) == row["run_id"]:
                kept.add(int(row["run_id"], 16))
        except (ConfigError, ValueError):  # a config this code refuses: not its run
            pass
    return keys[np.isin(keys, np.fromiter(kept, dtype=np.uint64, count=len(kept)))]


def _is_run_id(name: str) -> bool:
    return len(name) == 16 and set(name) <= set("0123456789abcdef")


def _own_files(run_dir: Path) -> set[str] | None:
    """The names of the project's own files a directory may hold, if it is a run directory the
    project made (its marker), or one an earlier version made (nothing in it but the project's
    files); else None."""
    own = {*sink_files(list(SINKS)), FORMAT_FILE, RUN_MARKER}
    with os.scandir(run_dir) as entries:
        names = [entry.name for entry in entries]
    if RUN_MARKER in names or all(n in own or is_temp(Path(n)) for n in names):
        return own
    return None


def _remove_orphan_runs(plan: StudyPlan, journal: Journal) -> None:
    """Run directories of runs the journal never received (a killed worker's) go: only the
    project's own (:func:`_own_files`), and in them only its files, never through a symbolic
    link. Anything else under ``runs/`` is left where it is and named in one warning line."""
    runs_dir = plan.runs_dir
    if runs_dir.is_symlink() or not runs_dir.is_dir():
        if runs_dir.is_symlink():
            log.warning("study %s: %s is a symbolic link; nothing under it is cleaned up",
                        plan.name, runs_dir)  # fmt: skip
        return
    index = journal.index()
    unexpected: list[str] = []
    with os.scandir(runs_dir) as entries:
        entries = sorted(entries, key=lambda e: e.name)
    for entry in entries:
        if entry.is_symlink():
            unexpected.append(f"{entry.name} (a symbolic link)")
            continue
        if not (_is_run_id(entry.name) and entry.is_dir(follow_symlinks=False)):
            unexpected.append(entry.name)
            continue
        if index.lookup(np.array([int(entry.name, 16)], dtype=np.uint64))[0] >= 0:
            continue  # a journaled run's: kept
        run_dir = runs_dir / entry.name
        own = _own_files(run_dir)
        if own is None:
            unexpected.append(f"{entry.name}/ (not a run directory of the project)")
            continue
        left = []
        with os.scandir(run_dir) as inside:
            for item in inside:
                mine = item.name in own or is_temp(Path(item.name))
                if mine and item.is_file(follow_symlinks=False):
                    os.unlink(run_dir / item.name)
                else:
                    left.append(item.name)
        if left:
            unexpected.append(f"{entry.name}/ (holds {', '.join(sorted(left))})")
        else:
            run_dir.rmdir()
    if unexpected:
        log.warning(
            "study %s: left alone in %s what the project did not write: %s",
            plan.name, runs_dir, "; ".join(unexpected),
        )  # fmt: skip


def extrema_run_ids(plan: StudyPlan) -> list[str]:
    """``outputs.trajectories=extrema:COLUMN``: the runs at the local extrema of COLUMN along
    the first swept key, for each combination of the other swept keys. (Read with pyarrow and
    numpy, not pandas, and on columns, not rows: a command that finds its study cached asks
    this too, of a million rows as of thirty.)"""
    from ..store.extrema import local_extrema

    if not plan.swept:
        return []
    names = pq.read_schema(plan.table_path).names
    first, others = plan.swept[0], [k for k in plan.swept[1:] if k in names]
    table = read_table(plan.table_path, columns=[first, *others, plan.policy.column, "run_id"])
    x = column_to_numpy(table.column(first), np.float64)
    y = column_to_numpy(table.column(plan.policy.column), np.float64)
    # Each row's combination of the other keys, as one integer (nulls a value of their own),
    # numbered afresh after each key so that it stays below the number of rows.
    group = np.zeros(table.num_rows, dtype=np.int64)
    for name in others:
        encoded = pc.dictionary_encode(table.column(name), null_encoding="encode").combine_chunks()
        indices = column_to_numpy(encoded.indices, np.int32).astype(np.int64)  # no pandas
        code = group * len(encoded.dictionary) + indices
        group = np.unique(code, return_inverse=True)[1].reshape(-1)
    order = np.lexsort((x, group))  # by combination, then along the first key (stable)
    order = order[np.isfinite(y[order])]
    starts = np.flatnonzero(np.r_[True, group[order][1:] != group[order][:-1]])
    chosen = []
    for rows in np.split(order, starts[1:]) if order.size else []:
        chosen += [rows[e.index] for e in local_extrema(x[rows], y[rows])]
    # The row numbers as an Arrow array from their buffer: pa.array() imports pandas, whatever
    # it is given, which a command that finds its study cached should not pay.
    rows = np.asarray(chosen, dtype=np.int64)
    rows = pa.Array.from_buffers(pa.int64(), len(rows), [None, pa.py_buffer(rows)])
    return table.column("run_id").take(rows).to_pylist()


def _extrema_trajectories(plan: StudyPlan) -> None:
    """Recompute the runs of :func:`extrema_run_ids` that lack their trajectory files."""
    wanted = run_keys(extrema_run_ids(plan))
    if not wanted.size:
        return
    names, current = sink_files(plan.sinks), files_stamp(plan.sinks, plan.sample_dt_s)
    missing: list[tuple[str, Any]] = []  # (run id, case) of the extrema without their files
    for positions, keys in plan.runs.key_chunks():
        mine = np.isin(keys, wanted)
        if not mine.any():
            continue  # no extremum here: nothing built
        chunk = plan.runs.chunk_of(positions[mine], keys[mine], columns=False)
        for rid, case in zip(chunk.run_ids, chunk.cases, strict=True):
            run_dir = plan.runs_dir / rid  # its files checked against the record beside them
            if not files_are_intact(run_dir, written_record(run_dir), names, current):
                missing.append((rid, case))
    if not missing:
        return
    executor = make_executor(plan.backend, plan.workers, runner=plan.config.get("runner"))
    per = max(1, -(-len(missing) // (4 * max(plan.workers or os.cpu_count() or 1, 1))))
    tasks = [
        Task(plan.name, [r for r, _ in part], [c for _, c in part], [True] * len(part),
             str(plan.runs_dir), plan.sample_dt_s, plan.sinks)
        for part in (missing[k : k + per] for k in range(0, len(missing), per))
    ]  # fmt: skip
    clean = False
    try:
        for _ in executor.map_unordered(execute_task, iter(tasks)):
            pass  # the metrics are journaled already; the files are what these runs add
        clean = True
    finally:
        if clean:
            executor.close()
        else:
            executor.terminate()


def plan_tasks(plan: StudyPlan) -> list[Task]:
    """Every run of a (small) plan as the tasks a study would send, journal not consulted."""
    counts = {"cached": 0, "submitted": 0}
    return list(_tasks(plan, DoneIndex(), np.zeros(len(plan.keys), dtype=bool), {}, counts))


def run_ids(plan: StudyPlan) -> list[str]:
    """The plan's run ids, in plan order."""
    return [f"{int(k):016x}" for k in plan.keys]


def results(plan: StudyPlan) -> pd.DataFrame:
    """The metrics rows of the plan's runs, in plan order (after :func:`run_plan`)."""
    import pandas as pd

    frame = pd.read_parquet(plan.table_path)
    if plan.accumulate:
        frame = frame.iloc[: len(plan.keys)]
    return frame.reset_index(drop=True)


__all__ = [
    "MAX_RUNS",
    "StudyPlan",
    "TrajectoryPolicy",
    "plan_study",
    "plan_tasks",
    "results",
    "run_ids",
    "run_plan",
]
