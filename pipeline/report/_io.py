"""Figures to files, and JSON conversion of measured values (writes go through
:mod:`pipeline.files`, atomically)."""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np

from ..files import atomic_write_bytes, atomic_write_text

__all__ = ["atomic_write_bytes", "atomic_write_text", "jsonable", "save_figure"]


def save_figure(fig, reports_dir: Path, stem: str) -> list[Path]:
    """Save ``fig`` as ``stem.png`` (300 dpi) and ``stem.svg``, each atomically."""
    paths = []
    for fmt, metadata in (("png", {"Software": None}), ("svg", {"Date": None})):
        buffer = io.BytesIO()
        fig.savefig(buffer, format=fmt, dpi=300, metadata=metadata)
        paths.append(atomic_write_bytes(Path(reports_dir) / f"{stem}.{fmt}", buffer.getvalue()))
    return paths


def jsonable(value, digits: int = 6):
    """``value`` with numpy scalars/arrays as Python numbers, floats to ``digits`` significant
    digits, and NaN/inf as ``None`` (strict JSON)."""
    if isinstance(value, dict):
        return {str(k): jsonable(v, digits) for k, v in value.items()}
    if isinstance(value, list | tuple | np.ndarray):
        return [jsonable(v, digits) for v in value]
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        value = float(value)
        if not math.isfinite(value):
            return None
        return float(f"{value:.{digits}g}")
    return value
