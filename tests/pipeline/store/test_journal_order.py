"""Which of two journal rows of a run is the later is the journal's own sequence, not a clock;
and a command's exit status describes its own runs."""

from __future__ import annotations

import re
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.store.journal import Journal, part_order

RUN = "0123456789abcdef"


def rows(status: str, transient: bool) -> pa.Table:
    return pa.table({
        "run_id": [RUN],
        "status": [status],
        "status_reason": ["environment: OutOfWallTime: over the budget" if transient else ""],
        "run_key": pa.array([int(RUN, 16)], pa.uint64()),
        "transient": [transient],
        "files": pa.array([None], pa.string()),
    })  # fmt: skip


def ahead(part: Path) -> Path:
    """``part`` renamed as a tetherlift before the sequence named a part written while the
    clock read 2099 (the clock in the name was what decided the order)."""
    future = part.with_name("part-20991231T235959999999-ahead000.parquet")
    part.rename(future)
    return future


def test_a_part_written_under_a_clock_ahead_loses_to_newer_parts(tmp_path):
    journal = Journal(tmp_path)
    ahead(journal.append(rows("failed", transient=True)))
    newer = journal.append(rows("released", transient=False))
    index = Journal(tmp_path).index()
    assert index.keys.tolist() == [int(RUN, 16)]
    assert not index.failed[0] and not index.transient[0]  # the newer row wins
    assert Journal(tmp_path).parts()[-1] == newer
    frame = Journal(tmp_path).frame([RUN])
    assert frame["status"].tolist() == ["released"]


def test_parts_are_ordered_by_their_number_and_older_clock_named_ones_first(tmp_path):
    journal = Journal(tmp_path)
    journal.dir.mkdir(parents=True)
    old = [journal.dir / f"part-2024010{d}T000000000000-0000000{d}.parquet" for d in (2, 1)]
    for path, status in zip(old, ("released", "failed"), strict=True):
        pq.write_table(rows(status, transient=False), path)  # as an existing data directory
    assert Journal(tmp_path).index().failed.tolist() == [False]  # the later clock name wins
    for _ in range(11):  # past 9 and 10: ordered as numbers
        written = journal.append(rows("failed", transient=False))
    last = journal.append(rows("released", transient=False))
    parts = Journal(tmp_path).parts()
    assert parts[:2] == sorted(old) and parts[-2:] == [written, last]
    assert [part_order(p)[1] for p in parts[2:]] == list(range(1, 13))
    assert Journal(tmp_path).index().failed.tolist() == [False]
    Journal(tmp_path).compact(min_parts=2, small_rows=10**6)  # merged into one: the last row
    (merged,) = Journal(tmp_path).parts()
    assert part_order(merged)[1] == 13
    assert pq.read_table(merged).column("status").to_pylist() == ["released"]


def test_a_transient_row_under_a_clock_ahead_is_computed_again_and_then_cached(tmp_path, cli):
    """The command line: a run over its wall-clock budget, journaled in a part whose clock
    name lies in the future; the next command computes it again, and its row is the one
    kept (the old order kept the transient row and computed the run on every command)."""
    args = ("+study=single", "integrator=reference", "deployment.rate_mps=0.2",
            "outputs.trajectories=false", "paths.data=d", "paths.reports=r")  # fmt: skip
    late = cli(*args, "runner.max_run_s=0.05", cwd=tmp_path)
    assert late.returncode == 3, late.stderr
    (part,) = (tmp_path / "d/single/.journal").glob("part-*.parquet")
    ahead(part)
    again = cli(*args, cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    assert re.search(r" runs? \(1 computed", again.stderr), again.stderr
    cached = cli(*args, cwd=tmp_path)
    assert cached.returncode == 0, cached.stderr
    assert re.search(r" runs? \(0 computed", cached.stderr), cached.stderr
    assert "released" in cached.stdout


def test_the_exit_status_is_this_commands_runs(tmp_path, cli):
    """``+study=single`` keeps every run in its table: one failed run there made every later
    command exit 3, its own run released or not."""
    args = ("+study=single", "outputs.trajectories=false", "paths.data=d", "paths.reports=r")
    failing = cli(*args, "integrator.max_steps=5", cwd=tmp_path)
    assert failing.returncode == 3 and "failed: deployment: more than 5 steps" in failing.stdout
    released = cli(*args, "deployment.rate_mps=11", cwd=tmp_path)
    assert released.returncode == 0, released.stdout + released.stderr
    assert "released" in released.stdout and "failed" not in released.stdout
    assert cli(*args, "integrator.max_steps=5", cwd=tmp_path).returncode == 3  # its own: cached
