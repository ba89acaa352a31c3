"""Helpers both trajectory sinks use: the release of a run, its columns, atomic files."""

from __future__ import annotations

import math
import os
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

import tetherlift as tl


def release_of(result: tl.RunResult) -> dict[str, Any] | None:
    if not result.released or result.release_position_km is None:
        return None
    return {
        "release_time_s": result.release_time_s,
        "position_km": result.release_position_km,
        "velocity_kms": result.release_velocity_kms,
    }


def trajectory_columns(trajectory: tl.Trajectory) -> dict[str, np.ndarray]:
    names = tl.Trajectory.__dataclass_fields__
    columns = {name: np.asarray(getattr(trajectory, name), dtype=float) for name in names}
    shapes = {name: c.shape for name, c in columns.items()}
    if len(set(shapes.values())) != 1 or columns["t_s"].ndim != 1 or columns["t_s"].size == 0:
        raise ValueError(f"trajectory fields must be 1-D arrays of one length >= 1: {shapes}")
    return columns


def scene_indices(n: int, max_frames: int) -> np.ndarray:
    """Every ``k``-th of ``n`` samples and the last, ``k`` the least giving ``<= max_frames``."""
    step = max(1, math.ceil(n / max(1, max_frames - 1)))
    return np.unique(np.append(np.arange(0, n, step), n - 1))


@contextmanager
def atomic_target(path: Path) -> Iterator[Path]:
    """Yield a fresh temporary path next to ``path``; rename it to ``path`` on success."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
