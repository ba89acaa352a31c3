"""The result store: the run journal and the metrics table (Parquet), written atomically.

The journal is how a sweep survives a crash: every finished batch is written as its own small
Parquet part under ``STUDY/.journal/`` (temporary file, then rename), so a SIGKILL loses only
the batches in flight. ``metrics.parquet`` is rebuilt from the journal at the end of a study.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import math
import uuid
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

import tetherlift as tl

from .files import atomic_path
from .fingerprint import package_fingerprint, source_tree

PROVENANCE_KEY = b"tetherlift"


def provenance(study_config: Mapping[str, Any]) -> dict[bytes, bytes]:
    """Schema metadata: package version, git commit and whether the tree was dirty, the
    physics' fingerprint, the resolved study config, creation time."""
    record = {
        "package": "tetherlift",
        "version": tl.__version__,
        **source_tree(),
        "physics_sha256": package_fingerprint(),
        "created_utc": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "study_config": study_config,
    }
    return {PROVENANCE_KEY: json.dumps(record, default=str).encode()}


def read_provenance(path: Path) -> dict[str, Any]:
    meta = pq.read_schema(path).metadata or {}
    return json.loads(meta[PROVENANCE_KEY])


def rows_to_table(
    rows: list[Mapping[str, Any]], metadata: dict[bytes, bytes] | None = None
) -> pa.Table:
    """Rows (dicts) to a table; ``None`` in numeric columns becomes NaN, strings stay strings."""
    frame = pd.DataFrame.from_records(list(rows))
    for column in frame.columns:
        values = frame[column]
        if values.dtype == object and all(v is None or isinstance(v, float | int) for v in values):
            frame[column] = values.map(lambda v: math.nan if v is None else float(v)).astype(float)
    table = pa.Table.from_pandas(frame, preserve_index=False)
    return (
        table.replace_schema_metadata(metadata) if metadata else table.replace_schema_metadata({})
    )


def write_rows(writer: pq.ParquetWriter, rows: list[Mapping[str, Any]]) -> None:
    """Append rows to an open writer (its schema decides the column types)."""
    table = rows_to_table(rows).select(writer.schema.names).cast(writer.schema.remove_metadata())
    writer.write_table(table.replace_schema_metadata(writer.schema.metadata))


@contextlib.contextmanager
def atomic_parquet(path: Path, schema: pa.Schema) -> Iterator[pq.ParquetWriter]:
    """An open ParquetWriter on a temporary file that becomes ``path`` only on success."""
    with atomic_path(path, fsync=True) as tmp:
        with pq.ParquetWriter(tmp, schema, compression="zstd") as writer:
            yield writer


def write_table(
    path: Path, rows: list[Mapping[str, Any]] | pd.DataFrame, metadata: dict[bytes, bytes]
) -> None:
    """Write ``rows`` (dicts or a frame) as one Parquet file, atomically."""
    if isinstance(rows, pd.DataFrame):
        table = pa.Table.from_pandas(rows, preserve_index=False).replace_schema_metadata(metadata)
    else:
        table = rows_to_table(rows, metadata)
    with atomic_parquet(path, table.schema) as writer:
        writer.write_table(table)


class Journal:
    """Finished runs of one study directory, as append-only Parquet parts."""

    def __init__(self, study_dir: Path) -> None:
        self.dir = Path(study_dir) / ".journal"

    def _parts(self) -> list[Path]:
        return sorted(self.dir.glob("part-*.parquet")) if self.dir.is_dir() else []

    def index(self) -> dict[str, tuple[str, str]]:
        """``run_id -> (status, release.mode)`` of every finished run."""
        out: dict[str, tuple[str, str]] = {}
        for part in self._parts():
            cols = pq.read_table(part, columns=["run_id", "status", "release.mode"]).to_pydict()
            out.update(
                zip(
                    cols["run_id"],
                    zip(cols["status"], cols["release.mode"], strict=True),
                    strict=True,
                )
            )
        return out

    def frame(self, run_ids: list[str]) -> pd.DataFrame:
        """The rows of ``run_ids``, in that order, one per run (the last written wins)."""
        tables = [pq.read_table(p) for p in self._parts()]
        table = pa.concat_tables(tables, promote_options="default")
        frame = table.to_pandas().drop_duplicates("run_id", keep="last").set_index("run_id")
        return frame.loc[run_ids].reset_index()

    def append(self, rows: list[Mapping[str, Any]]) -> None:
        if not rows:
            return
        stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%S%f")
        write_table(self.dir / f"part-{stamp}-{uuid.uuid4().hex[:8]}.parquet", rows, {})

    def compact(self) -> None:
        """Replace the parts by one (written before the old parts go; a crash in between
        leaves duplicates, which :meth:`frame` drops)."""
        old = self._parts()
        if len(old) <= 1:
            return
        table = pa.concat_tables([pq.read_table(p) for p in old], promote_options="default")
        frame = table.to_pandas().drop_duplicates("run_id", keep="last")
        stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%S%f")
        with atomic_parquet(self.dir / f"part-{stamp}-compact.parquet", table.schema) as writer:
            writer.write_table(
                pa.Table.from_pandas(frame, schema=table.schema, preserve_index=False)
            )
        for part in old:
            part.unlink(missing_ok=True)
