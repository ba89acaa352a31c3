"""One study, end to end: expand -> skip what the journal has -> execute -> write -> report."""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from .config import ConfigError, build_case, fingerprint_of, run_id_of
from .execute import RunSpec, execute_batch
from .files import remove_stale_temps
from .runner import Progress, make_executor
from .sinks import SINKS, sink_files
from .store import Journal, provenance, read_provenance, write_table
from .sweep import expand_study

log = logging.getLogger("pipeline")

STUDY_NAME_CHARS = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-")


@dataclass
class StudyPlan:
    """A validated study: its runs and where they go. Building one writes nothing."""

    name: str
    study_dir: Path
    specs: list[RunSpec]
    swept: list[str]
    config: dict[str, Any]
    trajectories: bool
    workers: int | None
    backend: str
    batch_size: int | None
    reports_dir: Path
    stats: dict[str, Any] = field(default_factory=dict)


def plan_study(cfg: Mapping[str, Any]) -> StudyPlan:
    """Validate a composed config (plain containers) into a plan; bad input -> ConfigError."""
    study = cfg.get("study") or {}
    name = study.get("name")
    if not isinstance(name, str) or not name or not set(name) <= STUDY_NAME_CHARS:
        raise ConfigError(f"study.name must be a plain name, got {name!r}")
    outputs, runner, paths = cfg["outputs"], cfg["runner"], cfg["paths"]
    trajectories = outputs.get("trajectories")
    if not isinstance(trajectories, bool):
        raise ConfigError(f"outputs.trajectories must be true or false, got {trajectories!r}")
    dt_s = outputs.get("sample_dt_s")
    if isinstance(dt_s, bool) or not isinstance(dt_s, int | float) or not dt_s > 0:
        raise ConfigError(f"outputs.sample_dt_s must be > 0, got {dt_s!r}")
    sinks = outputs.get("sinks")
    if not isinstance(sinks, list | tuple) or not all(isinstance(n, str) for n in sinks):
        raise ConfigError(f"outputs.sinks must be a list of sink names, got {sinks!r}")
    for sink in sinks:
        if sink not in SINKS:
            raise ConfigError(f"outputs.sinks: {SINKS.unknown(sink)}")
    sinks = tuple(dict.fromkeys(sinks))
    workers = runner.get("workers")
    if workers is not None and (
        isinstance(workers, bool) or not isinstance(workers, int) or workers < 1
    ):
        raise ConfigError(f"runner.workers must be a positive integer or null, got {workers!r}")
    batch = runner.get("batch_size")
    if batch is not None and (isinstance(batch, bool) or not isinstance(batch, int) or batch < 1):
        raise ConfigError(f"runner.batch_size must be a positive integer or null, got {batch!r}")
    backend = runner.get("backend")
    from .runner import BACKENDS

    if backend not in BACKENDS:
        raise ConfigError(f"runner.backend must be one of {sorted(BACKENDS)}, got {backend!r}")
    if backend == "dask":
        from .dask_backend import check_options

        check_options(runner)
    for key in ("data", "reports"):
        if not isinstance(paths.get(key), str) or not paths[key]:
            raise ConfigError(f"paths.{key} must be a path, got {paths.get(key)!r}")
    runs, swept = expand_study(cfg)
    study_dir = Path(paths["data"]) / name
    runs_dir = str(study_dir / "runs") if trajectories else None
    specs, seen = [], set()
    for run in runs:
        try:
            case = build_case(run)  # every run is validated before any starts
        except ConfigError as exc:
            where = ", ".join(f"{k}={_get(run, k)!r}" for k in swept)
            raise ConfigError(f"{exc}" + (f" (in the run with {where})" if where else "")) from None
        config = case.run_config()
        rid = run_id_of(config, fingerprint_of(case))
        if rid in seen:  # the same run twice in a sweep: computed once
            continue
        seen.add(rid)
        specs.append(RunSpec(rid, name, config, runs_dir, float(dt_s), sinks))
    return StudyPlan(
        name=name,
        study_dir=study_dir,
        specs=specs,
        swept=swept,
        config=dict(cfg),
        trajectories=trajectories,
        workers=workers,
        backend=backend,
        batch_size=batch,
        reports_dir=Path(paths["reports"]),
    )


def _get(run: Mapping[str, Any], dotted: str) -> Any:
    section, _, leaf = dotted.partition(".")
    return run.get(section, {}).get(leaf)


def _is_cached(entry: tuple[str, str] | None, spec: RunSpec) -> bool:
    """Finished, and with its trajectory files if they are asked for."""
    if entry is None:
        return False
    status, mode = entry
    if spec.runs_dir is None or mode != "simulate" or status == "failed":
        return True
    run_dir = Path(spec.runs_dir) / spec.run_id
    return all((run_dir / name).is_file() for name in sink_files(spec.sinks))


def _table_holds(path: Path, run_ids: list[str], config: Mapping[str, Any]) -> bool:
    """``path`` is the metrics table of exactly these runs, in this order, written for this
    study config (a changed report setting, say a threshold, rewrites it)."""
    try:
        same_runs = pq.read_table(path, columns=["run_id"]).column(0).to_pylist() == run_ids
        stored = read_provenance(path)["study_config"]
    except (OSError, KeyError, ValueError, pa.ArrowException):
        return False
    return same_runs and stored == json.loads(json.dumps(config, default=str))


def _batches(specs: list[RunSpec], size: int) -> Iterator[list[RunSpec]]:
    for i in range(0, len(specs), size):
        yield specs[i : i + size]


def run_plan(plan: StudyPlan) -> dict[str, Any]:
    """Execute a plan: cached runs are read, the rest computed; returns summary stats."""
    started = time.perf_counter()
    remove_stale_temps(plan.study_dir)  # debris of a killed sweep: files never renamed
    journal = Journal(plan.study_dir)
    done = journal.index()
    todo = [s for s in plan.specs if not _is_cached(done.get(s.run_id), s)]
    log.info(
        "study %s: %d runs, %d cached, %d to compute",
        plan.name, len(plan.specs), len(plan.specs) - len(todo), len(todo),
    )  # fmt: skip
    if todo:
        executor = make_executor(plan.backend, plan.workers, runner=plan.config.get("runner"))
        workers = getattr(executor, "workers", 1)
        size = plan.batch_size or max(1, min(256, math.ceil(len(todo) / (8 * workers))))
        progress = Progress(len(todo), plan.name)
        try:
            for rows in executor.map_unordered(execute_batch, _batches(todo, size)):
                journal.append(rows)  # results stream to disk; nothing accumulates here
                progress.update(rows)
        finally:
            progress.close()
            executor.close()
    run_ids = [s.run_id for s in plan.specs]
    table_path = plan.study_dir / "metrics.parquet"
    rewritten = bool(todo) or not _table_holds(table_path, run_ids, plan.config)
    if rewritten:  # a cached study with an up-to-date table only reads
        frame = journal.frame(run_ids)
        write_table(table_path, frame, provenance(plan.config))
        journal.compact()
    else:
        frame = pd.read_parquet(table_path, columns=["run_id", "status"])
    failed = int((frame["status"] == "failed").sum())
    stats = {
        "study": plan.name,
        "runs": len(frame),
        "computed": len(todo),
        "cached": len(frame) - len(todo),
        "failed": failed,
        "released": int((frame["status"] == "released").sum()),
        "wall_s": time.perf_counter() - started,
        "rewritten": rewritten,
    }
    log.info(
        "study %s: %d runs (%d computed, %d cached), %d released, %d failed, %.1f s -> %s",
        plan.name, stats["runs"], stats["computed"], stats["cached"], stats["released"],
        failed, stats["wall_s"], plan.study_dir / "metrics.parquet",
    )  # fmt: skip
    plan.stats = stats
    return stats


def results(plan: StudyPlan) -> pd.DataFrame:
    """The metrics rows of the plan's runs, in plan order (after :func:`run_plan`)."""
    return Journal(plan.study_dir).frame([s.run_id for s in plan.specs])
