"""Columns read straight from Arrow buffers (no pandas on the cached path), checked against
pyarrow's own conversions, and the extrema a study keeps, against a pandas reference."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

from pipeline.app import compose_plain
from pipeline.execution.study import extrema_run_ids, plan_study, run_plan
from pipeline.store.journal import column_to_numpy, text_equals

TEXT = ["failed", "released", None, "", "failed", "fail", "failedx", "défaillant", "failed"]


def chunked(values, type_):
    """Two chunks, the second a slice (a non-zero offset into its buffers)."""
    whole = pa.array(values, type=type_)
    return pa.chunked_array([whole[:3], pa.concat_arrays([whole, whole])[len(whole) + 3 :]])


@pytest.mark.parametrize("value", ["failed", "released", "", "défaillant", "absent"])
def test_pc_equal_is_pyarrows_equality_with_null_as_false(value):
    column = chunked(TEXT, pa.string())
    expected = pc.fill_null(pc.equal(column, value), False).to_pylist()
    assert text_equals(column, value).tolist() == expected


@pytest.mark.parametrize(
    ("values", "type_", "dtype"),
    [
        ([1, 2**63 + 5, 7, 0, 3, 2**64 - 1, 9], pa.uint64(), np.uint64),
        ([0.5, -1.0, np.inf, 3.25, 1e-300, 2.0, 8.0], pa.float64(), np.float64),
        ([True, False, True, True, False, False, True, True, False, True], pa.bool_(), bool),
        ([1.0, None, 3.0, 4.0], pa.float64(), np.float64),  # nulls: through pyarrow
        ([3, -2, 7, 2**40, 0], pa.int64(), np.float64),  # another type: converted
        ([1, 2, 3, 4], pa.uint64(), np.int64),
    ],
)
def test_column_to_numpy_is_pyarrows_to_numpy(values, type_, dtype):
    column = chunked(values, type_)
    expected = column.to_numpy(zero_copy_only=False).astype(dtype)
    got = column_to_numpy(column, dtype)
    assert got.dtype == np.dtype(dtype)
    np.testing.assert_array_equal(got, expected)


@pytest.mark.parametrize(
    "sweep",
    [
        ["study.sweep.deployment.rate_mps.step=1.0"],
        # Two other keys: a curve per (roll, pitch) pair.
        ["study.sweep.deployment.rate_mps={start: 2.0, stop: 40.0, step: 2.0}",
         "study.sweep.initial.roll_deg=[0.0, 20.0]", "+study.sweep.initial.pitch_deg=[0.0, 8.0]"],
    ],
)  # fmt: skip
@pytest.mark.slow
def test_the_extrema_kept_are_those_of_each_curve(tmp_path, sweep):
    cfg = compose_plain("+study=fig5", *sweep, f"paths.data={tmp_path}")
    plan = plan_study(cfg)
    run_plan(plan)
    chosen = extrema_run_ids(plan)
    frame = pd.read_parquet(plan.table_path)
    # The reference, written out here: on each curve (its finite gains, by rate), every
    # sample above both its neighbours or below both.
    reference = []
    others = list(plan.swept[1:])
    for _, curve in frame.groupby(others):
        curve = curve.sort_values("deployment.rate_mps")
        curve = curve[np.isfinite(curve["apogee_gain_km"])]
        gain, ids = curve["apogee_gain_km"].to_numpy(), curve["run_id"].to_numpy()
        for i in range(1, len(gain) - 1):
            if (gain[i] - gain[i - 1]) * (gain[i] - gain[i + 1]) > 0:
                reference.append(ids[i])
    assert sorted(chosen) == sorted(reference) and len(chosen) >= 9  # 3 or more a curve
    for rid in chosen:  # and the sweep kept their trajectories
        assert (plan.runs_dir / rid / "trajectory.mcap").is_file()
    # And each is a sample above or below both its neighbours on its own curve.
    for rid in chosen:
        row = frame.set_index("run_id").loc[rid]
        curve = frame[(frame[others] == row[others]).all(axis=1)]
        curve = curve.sort_values("deployment.rate_mps").reset_index(drop=True)
        i = int(np.flatnonzero(curve["run_id"] == rid)[0])
        gain = curve["apogee_gain_km"]
        assert (gain[i] - gain[i - 1]) * (gain[i] - gain[i + 1]) > 0


def test_the_table_is_written_row_group_by_row_group_from_a_compacted_journal(
    tmp_path, monkeypatch
):
    """A compacted journal is one part (a row group per part merged into it): the table is
    written from its row groups one at a time, never from the part read whole (a million-row
    part would hold the whole table in memory to add ten runs), in plan order, the last
    row of a run winning, with the journal's own columns left out."""
    from pipeline.store.journal import Journal

    journal = Journal(tmp_path)
    journal.dir.mkdir(parents=True)
    written = {}
    for part in range(4):  # 4 parts of 5 runs; run 7 written again in the last part
        keys = [part * 5 + k for k in range(5)] + ([7] if part == 3 else [])
        values = [100.0 * part + k for k in keys]
        for key, value in zip(keys, values, strict=True):
            written[key] = value
        journal.append(pa.table({
            "run_id": [f"{k:016x}" for k in keys], "value": values,
            "run_key": pa.array(keys, type=pa.uint64()), "transient": [False] * len(keys),
            "files": pa.array([None] * len(keys), type=pa.string()),
        }))  # fmt: skip
    journal.compact()
    (part,) = journal.parts()
    assert pq.ParquetFile(part).num_row_groups == 4

    read = pq.ParquetFile.read

    def whole(self, columns=None, **kwargs):  # the keys' column alone is read as before
        assert columns is not None, "a journal part read whole"
        return read(self, columns=columns, **kwargs)

    monkeypatch.setattr(pq.ParquetFile, "read", whole)
    plan_keys = np.array([19, 3, 7, 12, 0, 8, 15, 4], dtype=np.uint64)
    journal.write_table(tmp_path / "table.parquet", plan_keys, {b"k": b"v"})
    table = pq.read_table(tmp_path / "table.parquet")
    assert table.column_names == ["run_id", "value"]
    assert table.column("run_id").to_pylist() == [f"{k:016x}" for k in plan_keys.tolist()]
    assert table.column("value").to_pylist() == [written[k] for k in plan_keys.tolist()]
    assert written[7] == 307.0  # the later row of run 7
