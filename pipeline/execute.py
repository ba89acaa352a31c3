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

from .config import Case, build_case
from .sweep import run_columns

SCENE_FRAMES = 200


@dataclass(frozen=True)
class RunSpec:
    """Everything a worker needs for one run."""

    run_id: str
    study: str
    run: Mapping[str, Any]
    runs_dir: str | None  #: write trajectory files under runs_dir/run_id/ (None: none)
    sample_dt_s: float


def simulate_case(case: Case, sample_dt_s: float | None = None) -> tl.RunResult:
    """Run one case with its release mode."""
    if case.release_mode == "prescribed":
        return tl.release_from_prescribed_state(
            case.system, case.orbit, case.prescribed_pitch_rate, case.rate_reference
        )
    return tl.simulate(
        case.system, case.orbit, case.attitude, case.scheme, case.options, sample_dt_s=sample_dt_s
    )


def write_trajectory_files(run_dir: Path, spec: RunSpec, case: Case, result: tl.RunResult) -> None:
    """``trajectory.mcap`` and ``recording.rrd`` of one run, each written atomically."""
    from .sinks.mcap_sink import write_mcap_file
    from .sinks.rerun_sink import write_rrd_file

    run_dir.mkdir(parents=True, exist_ok=True)
    # 200 frames of the 3-D scene are plenty for viewing; the state channels keep every sample.
    write_mcap_file(
        run_dir / "trajectory.mcap",
        result,
        case.system,
        run_id=spec.run_id,
        run_config=spec.run,
        max_scene_frames=SCENE_FRAMES,
    )
    write_rrd_file(
        run_dir / "recording.rrd",
        result,
        case.system,
        run_id=spec.run_id,
        max_scene_frames=SCENE_FRAMES,
    )


def execute(spec: RunSpec) -> dict[str, Any]:
    """Run ``spec``; return its Parquet row. Trajectory files are written atomically."""
    started = time.perf_counter()
    row: dict[str, Any] = {"run_id": spec.run_id, "study": spec.study}
    c_over_n = effective_rate = math.nan
    metrics = dict.fromkeys(tl.METRIC_NAMES, math.nan)
    try:
        case = build_case(spec.run)
        c_over_n = case.c_over_n
        effective_rate = float(getattr(case.scheme, "rate_mps", math.nan))
        want_trajectory = spec.runs_dir is not None and case.release_mode == "simulate"
        result = simulate_case(case, spec.sample_dt_s if want_trajectory else None)
        status, reason = result.status, result.status_reason
        metrics = result.metrics()
        if want_trajectory and result.trajectory is not None:
            write_trajectory_files(Path(spec.runs_dir) / spec.run_id, spec, case, result)
    except Exception as exc:
        status, reason = tl.FAILED, f"{type(exc).__name__}: {exc}"
    row.update(status=status, status_reason=reason)
    row.update(run_columns(spec.run))
    row["c_over_n"] = c_over_n
    row["effective_rate_mps"] = effective_rate
    row.update(metrics)
    row["compute_s"] = time.perf_counter() - started
    return row


def execute_batch(specs: list[RunSpec]) -> list[dict[str, Any]]:
    """Run a batch in order; one task of the executor."""
    return [execute(spec) for spec in specs]
