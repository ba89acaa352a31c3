"""Kept trajectory files are checked by size and digest, whatever their format: a file
missing, truncated, or damaged in place (same size) is written again; a journal from before
digests is read, and its runs' files written again once."""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from pipeline.app import compose_plain
from pipeline.execution.study import plan_study, run_ids, run_plan
from pipeline.sinks import DIGEST, FORMAT_FILE, SINKS, file_record, is_intact, written_record

FILES = ["recording.rrd", "trajectory.mcap"]


def _plan(data: Path, *overrides: str):
    cfg = compose_plain(
        "+study=fig5",
        "study.sweep.initial.roll_deg=[0.0]",
        "runner=process",
        "runner.backend=serial",
        f"paths.data={data}",
        f"paths.reports={data}/reports",
        *overrides,
    )
    return plan_study(cfg)


@pytest.fixture(scope="module")
def kept(tmp_path_factory):
    """Two runs, every trajectory kept."""
    data = tmp_path_factory.mktemp("kept")
    plan = _plan(data, "study.sweep.deployment.rate_mps=[13.3,17.8]", "outputs.trajectories=true")
    assert run_plan(plan)["computed"] == 2
    return plan


def _damage(path: Path, how: str) -> None:
    data = path.read_bytes()
    if how == "missing":
        path.unlink()
    elif how == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif how == "one byte flipped":  # inside the data: a reader of the footer sees nothing
        flipped = bytearray(data)
        flipped[len(data) // 2] ^= 0x01
        path.write_bytes(bytes(flipped))
    elif how == "same-size garbage":
        path.write_bytes(bytes(len(data)))
    else:
        raise ValueError(how)


@pytest.mark.parametrize("how", ["missing", "truncated", "one byte flipped", "same-size garbage"])
@pytest.mark.parametrize("name", FILES)
def test_a_kept_file_damaged_is_written_again(kept, name, how):
    """Every sink's file, every kind of damage: the run is computed again and its file is
    whole (the sink's own check) and as recorded; the other run is served from the cache."""
    plan = kept
    target = plan.runs_dir / run_ids(plan)[0] / name
    _damage(target, how)
    assert run_plan(plan)["computed"] == 1
    record = written_record(target.parent)
    assert is_intact(target, record[name])
    sink = next(s for s in ("rerun", "mcap") if SINKS[s].file_name == name)
    assert SINKS[sink].is_complete(target)
    assert run_plan(plan)["computed"] == 0  # and then cached


def test_the_journal_and_the_directory_record_size_and_digest(kept):
    plan = kept
    for rid in run_ids(plan):
        record = written_record(plan.runs_dir / rid)
        for name in FILES:
            assert record[name] == file_record(plan.runs_dir / rid / name)
            assert set(record[name]) == {"bytes", DIGEST}


def test_a_journal_without_digests_is_read_and_its_files_written_once(tmp_path):
    """A journal (and ``.written_by``) of a tetherlift before digests: ``{name: bytes}`` and
    the stamp alone. Read without error; each run's files are written again once, with their
    digest; then cached."""
    plan = _plan(tmp_path, "study.sweep.deployment.rate_mps=[13.3,17.8]",
                 "outputs.trajectories=true")  # fmt: skip
    run_plan(plan)
    for part in sorted((plan.study_dir / ".journal").glob("part-*.parquet")):
        journal = pq.read_table(part)
        old = []
        for text in journal.column("files").to_pylist():
            files = json.loads(text) if text else {}
            sizes = {k: (v if k.startswith("#") else v["bytes"]) for k, v in files.items()}
            old.append(json.dumps(sizes) if text else None)
        column = journal.schema.get_field_index("files")
        pq.write_table(journal.set_column(column, "files", pa.array(old, pa.string())), part)
    for rid in run_ids(plan):
        stamp = written_record(plan.runs_dir / rid)["#format"]
        (plan.runs_dir / rid / FORMAT_FILE).write_text(f"{stamp}\n")
    assert run_plan(plan)["computed"] == 2
    assert all(DIGEST in written_record(plan.runs_dir / rid)["recording.rrd"]
               for rid in run_ids(plan))  # fmt: skip
    assert run_plan(plan)["computed"] == 0


@pytest.mark.parametrize("how", ["truncated", "same-size garbage"])
def test_an_extremum_recording_damaged_is_written_again(tmp_path, how):
    """The extrema a study keeps after its sweep are checked against the record beside
    them (the journal does not list their files)."""
    rates = "[10.0,11.5,13.25,15.0,17.75,20.0]"
    plan = _plan(tmp_path, f"study.sweep.deployment.rate_mps={rates}")
    run_plan(plan)
    kept = sorted(plan.runs_dir.glob("*/recording.rrd"))
    assert kept, "no extremum kept"
    target = kept[0]
    before = {p: p.stat().st_mtime_ns for p in kept}
    _damage(target, how)
    run_plan(plan)
    assert SINKS["rerun"].is_complete(target)
    assert is_intact(target, written_record(target.parent)["recording.rrd"])
    changed = {p for p in kept if p.stat().st_mtime_ns != before[p]}
    assert changed == {target}
