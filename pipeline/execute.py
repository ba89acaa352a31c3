"""Execute runs: one run config in, one metrics row out (and its trajectory files).

This is what a worker does; it must stay importable without Hydra and picklable.
A run that fails numerically, or raises, becomes a row with ``status='failed'`` and the
message; it never takes the batch down.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tetherlift as tl

from .config import Case, build_case, flatten
from .sinks import DEFAULT_SINKS, SINKS, RunRecord


@dataclass(frozen=True)
class RunSpec:
    """Everything a worker needs for one run."""

    run_id: str
    study: str
    run: Mapping[str, Any]  #: the canonical run config
    runs_dir: str | None  #: write trajectory files under runs_dir/run_id/ (None: none)
    sample_dt_s: float
    sinks: tuple[str, ...] = DEFAULT_SINKS  #: the trajectory sinks (``outputs.sinks``)


def result_row(
    spec: RunSpec,
    status: str,
    reason: str,
    case: Case | None = None,
    result: tl.RunResult | None = None,
    compute_s: float = math.nan,
) -> dict[str, Any]:
    """The metrics-table row of a run: identity, outcome, parameters (dotted columns), the
    columns derived from the case, the metrics (NaN unless released) and the compute time."""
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


def write_trajectory_files(run_dir: Path, spec: RunSpec, case: Case, result: tl.RunResult) -> None:
    """One file per configured sink in ``run_dir``, each written atomically."""
    record = RunRecord(spec.run_id, spec.study, spec.run, case.system, result)
    for name in spec.sinks:
        sink = SINKS[name]
        sink.write(run_dir / sink.file_name, record)


def execute(spec: RunSpec) -> dict[str, Any]:
    """Run ``spec``; return its Parquet row. Trajectory files are written atomically."""
    started = time.perf_counter()
    case = result = None
    try:
        case = build_case(spec.run)
        want_trajectory = spec.runs_dir is not None and case.simulated and bool(spec.sinks)
        result = case.simulate(spec.sample_dt_s if want_trajectory else None)
        status, reason = result.status, result.status_reason
        if want_trajectory and result.trajectory is not None:
            write_trajectory_files(Path(spec.runs_dir) / spec.run_id, spec, case, result)
    except Exception as exc:
        status, reason, result = tl.FAILED, f"{type(exc).__name__}: {exc}", None
    return result_row(spec, status, reason, case, result, time.perf_counter() - started)


def execute_batch(specs: list[RunSpec]) -> list[dict[str, Any]]:
    """Run a batch in order; one task of the executor."""
    return [execute(spec) for spec in specs]
