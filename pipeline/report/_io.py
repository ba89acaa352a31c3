"""Figures to files, and JSON conversion of measured values (writes go through
:mod:`pipeline.files`, atomically)."""

from __future__ import annotations

import io
import json
import math
from pathlib import Path

import numpy as np

from ..files import atomic_write_bytes, atomic_write_text

__all__ = [
    "atomic_write_bytes",
    "atomic_write_text",
    "jsonable",
    "read_summary",
    "save_figure",
    "section_head",
    "write_summary",
]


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


def write_summary(reports_dir: Path, name: str, summary, digits: int = 6) -> Path:
    """``summary`` as strict, indented JSON in ``reports_dir/name`` (floats to ``digits``
    significant digits), atomically."""
    text = json.dumps(jsonable(summary, digits=digits), indent=2, allow_nan=False) + "\n"
    return atomic_write_text(Path(reports_dir) / name, text)


def read_summary(reports_dir: Path, name: str) -> dict | None:
    """The summary a study's ``render`` wrote, or ``None`` when it has not been built here."""
    path = Path(reports_dir) / name
    if not path.is_file():
        return None
    return json.loads(path.read_text(encoding="utf-8"))


#: A study section's text when its summary is not in the report directory.
NOT_BUILT = ["*Not built in this directory yet.*", ""]


def section_head(
    reports_dir: Path, title: str | None, alt: str, artefact: str, summary: str, caption: str
) -> list[str]:
    """The first lines of a design study's ``index.md`` section: its title (when given), its
    figure (when drawn), its files and its caption."""
    stem = Path(artefact).stem
    out = [title, ""] if title else []
    if (Path(reports_dir) / artefact).is_file():
        out += [f"![{alt}]({artefact})", ""]
    out += [
        f"Files: [{artefact}]({artefact}), [{stem}.svg]({stem}.svg), [{summary}]({summary}).",
        "",
        f"*{caption}*",
        "",
    ]
    return out
