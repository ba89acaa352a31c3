"""The result store: the run journal and the metrics table (Parquet), streamed and atomic.

The journal is how a sweep survives a crash: every batch of finished runs is written as its
own Parquet part under ``STUDY/.journal/`` (fsynced temporary file, then rename), so a
SIGKILL loses only the runs not yet written. Its index (:meth:`Journal.index`) holds the run
ids as 64-bit integers, 8 bytes a run. ``metrics.parquet`` is written from the journal by a
streaming merge into plan order (:meth:`Journal.write_table`): a million runs never sit in
memory at once. A part that cannot be read (truncated, empty, foreign) is set aside under
``.journal/damaged/`` with a one-line warning and its runs are recomputed.

Which of two rows of a run is the later is decided by the parts' order, and that order is a
sequence the journal assigns (``part-nSEQUENCE-....parquet``, one more than the largest, under
the study's lock), never a clock: a part written while the clock ran ahead must not win over
the parts written after it. Parts named by the clock (``part-YYYYMMDDTHHMMSS...``, written by
earlier versions) are read as they always were, in name order, before every numbered one.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import logging
import os
import re
import uuid
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

if TYPE_CHECKING:
    import pandas as pd

import tetherlift as tl

from ..config.fingerprint import package_fingerprint, source_tree
from ..config.plan import run_keys
from ..errors import first_line, storage_error
from ..files import atomic_path

log = logging.getLogger("pipeline")

PROVENANCE_KEY = b"tetherlift"
#: Journal columns that are bookkeeping, not results: not copied into ``metrics.parquet``.
JOURNAL_ONLY = ("run_key", "transient", "files")
#: Rows per row group of the metrics table (and per step of the streaming merge).
ROW_GROUP = 65_536


def provenance(
    study_config: Mapping[str, Any], paper: Mapping[str, Any] | None = None
) -> dict[bytes, bytes]:
    """Schema metadata: package version, git commit and whether the tree was dirty, the
    physics' fingerprint, the resolved study config, creation time, and whether that config
    is the paper's (``paper``: :func:`pipeline.config.compose.paper_configuration`, found
    when the study was planned; the report reads it here)."""
    record = {
        "package": "tetherlift",
        "version": tl.__version__,
        **source_tree(),
        "physics_sha256": package_fingerprint(),
        "created_utc": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "study_config": study_config,
        "paper_configuration": paper,
    }
    return {PROVENANCE_KEY: json.dumps(record, default=str).encode()}


def read_provenance(path: Path) -> dict[str, Any]:
    meta = pq.read_schema(path).metadata or {}
    return json.loads(meta[PROVENANCE_KEY])


@contextlib.contextmanager
def storage_errors(path: Path) -> Iterator[None]:
    """An OSError while writing ``path`` becomes one line naming the path and the errno."""
    try:
        yield
    except OSError as exc:
        raise storage_error(exc, path) from exc


@contextlib.contextmanager
def atomic_parquet(path: Path, schema: pa.Schema) -> Iterator[pq.ParquetWriter]:
    """An open ParquetWriter on a temporary file that becomes ``path`` only on success.

    Without dictionary encoding: pyarrow tries it on every column by default, hashing every
    value until a column's dictionary outgrows its page, and a sweep's metrics are mostly
    distinct numbers: without it a table is written faster and smaller (zstd makes short work
    of the repeats) and reads back as fast.
    """
    with storage_errors(path), atomic_path(path, fsync=True) as tmp:
        with pq.ParquetWriter(tmp, schema, compression="zstd", use_dictionary=False) as writer:
            yield writer


def read_table(path: Path, columns: list[str] | None = None) -> pa.Table:
    """One Parquet file (``columns`` of it), read without pyarrow's dataset layer (which
    loads pandas: a cached study's check stays light)."""
    with pq.ParquetFile(path) as file:
        return file.read(columns=columns)


def write_table(path: Path, table: pa.Table | pd.DataFrame, metadata: dict[bytes, bytes]) -> None:
    """Write ``table`` (Arrow or pandas) as one Parquet file, atomically."""
    if not isinstance(table, pa.Table):  # a pandas DataFrame
        table = pa.Table.from_pandas(table, preserve_index=False)
    table = table.replace_schema_metadata(metadata)
    with atomic_parquet(path, table.schema) as writer:
        writer.write_table(table)


def columns_to_table(columns: Mapping[str, Any]) -> pa.Table:
    """A table from columns (lists or arrays); a column of only ``None`` stays null-typed."""
    return pa.table({name: pa.array(values) for name, values in columns.items()})


@dataclass
class DoneIndex:
    """What the journal holds: sorted run keys, and per key whether it failed, whether the
    failure was environmental (not cached) and its trajectory files with their sizes."""

    keys: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.uint64))
    failed: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    transient: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    files: dict[int, dict[str, int]] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.keys)

    def lookup(self, keys: np.ndarray) -> np.ndarray:
        """Index of each key in this index, or -1."""
        if not len(self.keys):
            return np.full(len(keys), -1)
        at = np.minimum(np.searchsorted(self.keys, keys), len(self.keys) - 1)
        return np.where(self.keys[at] == keys, at, -1)


def readable(path: Path) -> None:
    """Read every page of the Parquet file ``path``, one row group at a time (a footer that
    reads well says nothing of the pages before it: a part damaged inside would pass it, then
    fail every command that read it); raises what pyarrow raises on a damaged file."""
    with pq.ParquetFile(path) as file:
        for group in range(file.metadata.num_row_groups):
            file.read_row_group(group)


#: A part named by the journal's sequence: ``part-n<digits>-<anything>.parquet``.
_NUMBERED = re.compile(r"^part-n(\d+)-")


def part_order(path: Path) -> tuple[int, int, str]:
    """The sort key of a journal part: clock-named parts (earlier versions) first, in name
    order, then the numbered ones by their number."""
    numbered = _NUMBERED.match(path.name)
    if numbered is None:
        return (0, 0, path.name)
    return (1, int(numbered.group(1)), path.name)


class Journal:
    """Finished runs of one study directory, as append-only Parquet parts."""

    def __init__(self, study_dir: Path) -> None:
        self.dir = Path(study_dir) / ".journal"
        self._schemas: dict[Path, pa.Schema] = {}

    def parts(self) -> list[Path]:
        """The parts, earliest written first (:func:`part_order`)."""
        if not self.dir.is_dir():
            return []
        return sorted(self.dir.glob("part-*.parquet"), key=part_order)

    def _next_name(self, tag: str) -> Path:
        """The name of a new part: one more than the largest number in use. Only one command
        writes a study's journal at a time (the study's lock), so no other can take it."""
        numbers = [part_order(p)[1] for p in self.parts() if part_order(p)[0] == 1]
        return self.dir / f"part-n{max(numbers, default=0) + 1:012d}-{tag}.parquet"

    def check(self) -> list[str]:
        """Set aside every part that cannot be read as a journal part; one line each."""
        notes = []
        for part in self.parts():
            try:
                schema = pq.read_schema(part)
                if "run_id" not in schema.names or "status" not in schema.names:
                    raise ValueError("no run_id/status columns: not a journal part")
                readable(part)  # every page: a part damaged inside is found here
                self._schemas[part] = schema
            except (OSError, ValueError, pa.ArrowException) as exc:
                damaged = self.dir / "damaged"
                damaged.mkdir(exist_ok=True)
                os.replace(part, damaged / part.name)
                detail = first_line(exc)
                note = (
                    f"journal: set aside a damaged part {damaged / part.name} "
                    f"({type(exc).__name__}: {detail}); its runs will be recomputed"
                )
                log.warning(note)
                notes.append(note)
        return notes

    def _keys(self, part: Path) -> np.ndarray:
        names = self._schema(part).names
        if "run_key" in names:
            return column_to_numpy(read_table(part, columns=["run_key"]).column(0), np.uint64)
        ids = read_table(part, columns=["run_id"]).column(0).to_pylist()
        return run_keys(ids)

    def _schema(self, part: Path) -> pa.Schema:
        if part not in self._schemas:
            self._schemas[part] = pq.read_schema(part)
        return self._schemas[part]

    def index(self) -> DoneIndex:
        """Every finished run, the last written winning (read column by column, part by
        part: 8 bytes and two flags a run)."""
        keys, failed, transient, files = [], [], [], {}
        for part in self.parts():
            names = self._schema(part).names
            wanted = ["status", *(c for c in ("transient", "files") if c in names)]
            cols = read_table(part, columns=wanted)
            k = self._keys(part)
            keys.append(k)
            failed.append(text_equals(cols["status"], "failed"))
            transient.append(
                column_to_numpy(cols["transient"], bool)
                if "transient" in names
                else np.zeros(len(k), dtype=bool)
            )
            if "files" in names:
                for key, text in zip(k.tolist(), cols["files"].to_pylist(), strict=True):
                    if text:
                        files[key] = json.loads(text)
                    else:
                        files.pop(key, None)
        if not keys:
            return DoneIndex()
        all_keys = np.concatenate(keys)
        # The last occurrence of each key wins: unique on the reversed order.
        rev = all_keys[::-1]
        unique, first_in_rev = np.unique(rev, return_index=True)
        last = len(all_keys) - 1 - first_in_rev
        return DoneIndex(
            unique,
            np.concatenate(failed)[last],
            np.concatenate(transient)[last],
            files,
        )

    def append(self, table: pa.Table) -> Path | None:
        """Write ``table`` as a new part (fsynced, then published by a rename)."""
        if table.num_rows == 0:
            return None
        path = self._next_name(uuid.uuid4().hex[:8])
        write_table(path, table, {})
        self._schemas[path] = table.schema
        return path

    def _winners(self, plan_keys: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[Path]]:
        """For each plan position, the part and row holding its latest journal row."""
        n = len(plan_keys)
        order = np.argsort(plan_keys, kind="stable")
        sorted_keys = plan_keys[order]
        part_of = np.full(n, -1, dtype=np.int32)
        row_of = np.full(n, -1, dtype=np.int64)
        parts = self.parts()
        for i, part in enumerate(parts):
            keys = self._keys(part)
            if not n or not len(keys):
                continue
            at = np.minimum(np.searchsorted(sorted_keys, keys), n - 1)
            hit = sorted_keys[at] == keys
            positions = order[at[hit]]
            part_of[positions] = i
            row_of[positions] = np.flatnonzero(hit)
        return part_of, row_of, parts

    def rows(self, keys: np.ndarray) -> list[dict[str, Any]]:
        """The latest journal row of each of ``keys`` (uint64) that the journal holds, as
        dicts, part by part (each part read once)."""
        part_of, row_of, parts = self._winners(keys)
        out: list[dict[str, Any]] = []
        for i in np.unique(part_of[part_of >= 0]).tolist():
            mine = row_of[part_of == i]
            out += read_table(parts[i]).take(pa.array(mine)).to_pylist()
        return out

    def write_table(self, path: Path, plan_keys: np.ndarray, metadata: dict[bytes, bytes]) -> None:
        """Write the rows of the runs ``plan_keys`` (uint64, plan order) to ``path``,
        streaming: row groups in plan order, each row group of each part read once, kept only
        while needed (a compacted journal is one part of a million rows: read whole, it would
        hold the whole table in memory to add ten runs to it)."""
        part_of, row_of, parts = self._winners(plan_keys)
        if (part_of < 0).any():
            missing = int((part_of < 0).sum())
            raise RuntimeError(f"{missing} runs of the plan are not in the journal")
        used = sorted(set(np.unique(part_of).tolist()))
        schema = pa.unify_schemas(
            [self._schema(parts[i]) for i in used], promote_options="permissive"
        )
        schema = pa.schema([f for f in schema if f.name not in JOURNAL_ONLY], metadata=metadata)
        # Each run's row group in its part, and its row there: a (part, group) is a unit.
        group_of = np.zeros(len(plan_keys), dtype=np.int64)
        starts: dict[int, np.ndarray] = {}
        for i in used:
            meta = pq.read_metadata(parts[i])
            sizes = [meta.row_group(g).num_rows for g in range(meta.num_row_groups)]
            starts[i] = np.concatenate([[0], np.cumsum(sizes)])
            mine = part_of == i
            group_of[mine] = np.searchsorted(starts[i], row_of[mine], side="right") - 1
        unit = part_of.astype(np.int64) * (1 + int(group_of.max(initial=0))) + group_of
        last_use = {u: int(np.flatnonzero(unit == u).max()) for u in np.unique(unit).tolist()}
        units_left = {i: int(np.unique(unit[part_of == i]).size) for i in used}
        loaded: dict[int, pa.Table] = {}
        files: dict[int, pq.ParquetFile] = {}  # open while a unit of the part is to be read
        try:
            with atomic_parquet(path, schema) as writer:
                for start in range(0, len(plan_keys), ROW_GROUP):
                    units_here = unit[start : start + ROW_GROUP]
                    pieces, where = [], []
                    for u in np.unique(units_here).tolist():
                        mine = np.flatnonzero(units_here == u)
                        i, g = int(part_of[start + mine[0]]), int(group_of[start + mine[0]])
                        if u not in loaded:
                            if i not in files:
                                files[i] = pq.ParquetFile(parts[i])
                            loaded[u] = _conform(files[i].read_row_group(g), schema)
                            units_left[i] -= 1
                            if not units_left[i]:
                                files.pop(i).close()
                        rows = row_of[start : start + ROW_GROUP][mine] - starts[i][g]
                        pieces.append(loaded[u].take(pa.array(rows)))
                        where.append(mine)
                    order = np.argsort(np.concatenate(where))
                    chunk = pa.concat_tables(pieces).take(pa.array(order))
                    writer.write_table(chunk.replace_schema_metadata(metadata))
                    for u in [u for u, last in last_use.items() if last < start + ROW_GROUP]:
                        loaded.pop(u, None)
                        last_use.pop(u)
        finally:
            for file in files.values():
                file.close()

    def frame(self, run_ids: list[str]) -> pd.DataFrame:
        """The rows of ``run_ids``, in that order, one per run (the last written wins); for
        small plans and tests."""
        import pandas as pd

        keys = run_keys(run_ids)
        part_of, row_of, parts = self._winners(keys)
        tables = {}
        rows = []
        for i, r in zip(part_of.tolist(), row_of.tolist(), strict=True):
            if i < 0:
                raise KeyError("a run of the plan is not in the journal")
            if i not in tables:
                tables[i] = read_table(parts[i]).to_pandas()
            rows.append(tables[i].iloc[r])
        frame = pd.DataFrame(rows).reset_index(drop=True)
        return frame.drop(columns=[c for c in JOURNAL_ONLY if c in frame.columns])

    def compact(self, min_parts: int = 32, small_rows: int = 200_000) -> None:
        """Merge the parts into one: always when they hold few rows, else once there are
        ``min_parts`` or more (streamed; written before the old parts go, so a crash in
        between leaves duplicates, which the index and the table resolve: the last written
        wins)."""
        old = self.parts()
        if len(old) <= 1:
            return
        rows = sum(pq.ParquetFile(p).metadata.num_rows for p in old)
        if len(old) < min_parts and rows > small_rows:
            return
        keys = [self._keys(p) for p in old]
        everything = np.concatenate(keys)
        _, first_in_rev = np.unique(everything[::-1], return_index=True)
        keep = np.zeros(len(everything), dtype=bool)
        keep[len(everything) - 1 - first_in_rev] = True
        schema = pa.unify_schemas([self._schema(p) for p in old], promote_options="permissive")
        target = self._next_name("compact")
        offset = 0
        with atomic_parquet(target, schema) as writer:
            for part, k in zip(old, keys, strict=True):
                mask = keep[offset : offset + len(k)]
                offset += len(k)
                if mask.any():
                    table = _conform(read_table(part), schema)
                    writer.write_table(table.filter(pa.array(mask)))
        self._schemas[target] = schema
        for part in old:
            self._schemas.pop(part, None)
            # A part that cannot be removed now is a duplicate the merged part wins over;
            # the next compaction removes it.
            with contextlib.suppress(OSError):
                part.unlink(missing_ok=True)


def text_equals(column: pa.ChunkedArray | pa.Array, value: str) -> np.ndarray:
    """Which entries of a string column are ``value`` (a null is not), compared on the
    column's own buffers: pyarrow would convert ``value`` to an Arrow scalar, and any such
    conversion imports pandas, which a command that finds its study cached should not pay."""
    chunks = column.chunks if isinstance(column, pa.ChunkedArray) else [column]
    wanted = np.frombuffer(value.encode(), dtype=np.uint8)
    parts = [np.zeros(0, dtype=bool)]
    for chunk in chunks:
        if not pa.types.is_string(chunk.type):
            raise TypeError(f"text_equals takes a string column, got {chunk.type}")
        _, offsets, data = chunk.buffers()
        n = len(chunk)
        if not n:
            continue
        starts = np.frombuffer(offsets, dtype=np.int32, count=n + 1, offset=4 * chunk.offset)
        same = np.diff(starts) == wanted.size
        if data is not None and wanted.size:
            text = np.frombuffer(data, dtype=np.uint8)
            where = starts[:-1][same]
            match = np.ones(where.size, dtype=bool)
            for k, byte in enumerate(wanted):
                match &= text[where + k] == byte
            same[np.flatnonzero(same)] = match
        if chunk.null_count:
            same &= column_to_numpy(chunk.is_valid(), bool)
        parts.append(same)
    return np.concatenate(parts)


def column_to_numpy(column: pa.ChunkedArray | pa.Array, dtype: Any) -> np.ndarray:
    """A column as a numpy array of ``dtype``. Read from its buffers when it holds exactly that
    type (numbers, or booleans) and no null: pyarrow's ``to_numpy`` imports pandas, and
    checking that a study is cached should not cost that. Any other column (another type,
    nulls) is converted by pyarrow."""
    chunks = column.chunks if isinstance(column, pa.ChunkedArray) else [column]
    arrow_type = pa.bool_() if dtype is bool else pa.from_numpy_dtype(dtype)
    if any(chunk.null_count or chunk.type != arrow_type for chunk in chunks):  # converted
        return column.to_numpy(zero_copy_only=False).astype(dtype)
    parts = [np.empty(0, dtype=dtype)]
    for chunk in chunks:
        n, data = len(chunk), chunk.buffers()[1]
        if not n:
            continue
        if dtype is bool:
            bits = np.unpackbits(np.frombuffer(data, dtype=np.uint8), bitorder="little")
            parts.append(bits[chunk.offset : chunk.offset + n].astype(bool))
        else:
            start = chunk.offset * np.dtype(dtype).itemsize
            parts.append(np.frombuffer(data, dtype=dtype, count=n, offset=start))
    return np.concatenate(parts)


def _conform(table: pa.Table, schema: pa.Schema) -> pa.Table:
    """``table`` with exactly ``schema``'s columns and types (missing ones null)."""
    columns = []
    for f in schema:
        if f.name in table.column_names:
            columns.append(table[f.name].cast(f.type))
        else:
            columns.append(pa.nulls(table.num_rows, f.type))
    return pa.Table.from_arrays(columns, schema=schema.remove_metadata())
