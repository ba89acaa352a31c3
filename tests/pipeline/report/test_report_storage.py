"""A full disk or a read-only directory while the report is written: one line naming the path,
exit 4, and the earlier report left whole (every file of a build is staged, then put in place
together: :class:`pipeline.report._io.ReportFiles`).

The disk is real: a small tmpfs (mounting one needs root; elsewhere these tests skip), filled
so that the build runs out of space at each of its files in turn.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pandas as pd
import pytest

from pipeline.errors import StorageError
from pipeline.report import _io, build_report

FAST = {"table1", "fig6", "fig7"}
PAGE = 4096


@pytest.fixture
def small_disk(tmpfs):
    """A 4 MB disk (:func:`tests.conftest.tmpfs`)."""
    return tmpfs("4m")


def snapshot(directory: Path) -> dict[str, bytes]:
    """Every file of the directory (but the lock, which holds its last holder's pid)."""
    return {
        p.name: p.read_bytes()
        for p in sorted(directory.iterdir())
        if p.is_file() and p.name != ".lock"
    }


def fill(mount: Path, leave_bytes: int) -> Path:
    """A file taking all of ``mount``'s free space but ``leave_bytes`` (whole pages)."""
    st = os.statvfs(mount)
    free = st.f_bavail * st.f_frsize
    filler = mount / "filler"
    with open(filler, "wb") as file:
        file.write(b"\0" * max(free - leave_bytes, 0))
    return filler


def pages(size: int) -> int:
    return -(-size // PAGE)


@pytest.fixture
def two_versions(study_data, tmp_path, copied):
    """Data, and the same data with fig7's table changed: two different reports."""
    old = copied(study_data[0], tmp_path / "old", studies=FAST)
    new = copied(study_data[0], tmp_path / "new", studies=FAST)
    table = new / "fig7" / "metrics.parquet"
    frame = pd.read_parquet(table)
    frame["inclination_change_deg"] *= 1.5
    frame.to_parquet(table, index=False)
    return old, new


def test_a_full_disk_at_each_file_of_the_report(small_disk, two_versions, tmp_path, monkeypatch):
    old, new = two_versions
    # An undisturbed build of the new data: what a build stages, in order, and its result.
    staged: list[tuple[str, int]] = []
    write = _io.ReportFiles.write

    def spy(self, name, data):
        staged.append((name, len(data)))
        return write(self, name, data)

    monkeypatch.setattr(_io.ReportFiles, "write", spy)
    build_report(new, tmp_path / "undisturbed")
    monkeypatch.undo()
    expected = snapshot(tmp_path / "undisturbed")

    reports = small_disk / "reports"
    build_report(old, reports)
    before = snapshot(reports)
    failed_at = []
    for k in range(len(staged)):
        # Room for the first k staged files, not for the (k+1)-th.
        filler = fill(small_disk, sum(pages(size) for _, size in staged[:k]) * PAGE)
        try:
            build_report(new, reports)
        except StorageError as exc:
            message = str(exc)
            assert "\n" not in message and "No space left on device (errno 28)" in message
            failed_at.append(message.split("cannot write ")[1].split(":")[0])
            assert snapshot(reports) == before  # the earlier report, whole, nothing added
        else:
            assert snapshot(reports) == expected
        finally:
            filler.unlink()
    # Each of its files in turn was the one the disk could not take.
    assert len(failed_at) >= len(staged) - 1, (staged, failed_at)
    assert len(set(failed_at)) >= len(staged) - 1
    assert all(Path(p).parent == reports for p in failed_at)
    build_report(new, reports)  # with room again: the undisturbed build, byte for byte
    assert snapshot(reports) == expected


def test_a_full_disk_in_the_report_command_is_one_line_exit_4(small_disk, two_versions, cli):
    old, new = two_versions
    reports = small_disk / "reports"
    build_report(old, reports)
    before = snapshot(reports)
    filler = fill(small_disk, 0)
    out = cli("report", f"paths.data={new}", f"paths.reports={reports}", cwd=small_disk.parent)
    assert out.returncode == 4, out.stderr
    (line,) = [ln for ln in out.stderr.splitlines() if ln.strip()]
    assert line.startswith(f"error: cannot write {reports}/") and "errno 28" in line
    assert snapshot(reports) == before
    # A study's own report: its runs are kept, the report is the earlier one.
    work = small_disk.parent
    study = cli("+study=table1", f"paths.data={work}/d", f"paths.reports={reports}", cwd=work)
    assert study.returncode == 4, study.stderr
    (line,) = [ln for ln in study.stderr.splitlines() if ln.startswith("error: ")]
    assert line.startswith(f"error: cannot write {reports}/") and "errno 28" in line
    assert "Traceback" not in study.stderr
    assert len(pd.read_parquet(work / "d/table1/metrics.parquet")) == 5
    assert snapshot(reports) == before
    filler.unlink()
    again = cli("report", f"paths.data={new}", f"paths.reports={reports}", cwd=work)
    assert again.returncode == 0, again.stderr


def test_a_read_only_reports_directory_is_one_line_exit_4(small_disk, two_versions, cli):
    old, new = two_versions
    reports = small_disk / "reports"
    build_report(old, reports)
    before = snapshot(reports)
    subprocess.run(["mount", "-o", "remount,ro", str(small_disk)], check=True)
    with pytest.raises(StorageError, match="Read-only file system"):
        build_report(new, reports)
    out = cli("report", f"paths.data={new}", f"paths.reports={reports}", cwd=small_disk.parent)
    assert out.returncode == 4, out.stderr
    (line,) = [ln for ln in out.stderr.splitlines() if ln.strip()]
    assert line.startswith("error: ") and str(reports) in line and "Read-only" in line, line
    assert snapshot(reports) == before


def test_a_read_only_file_in_the_way_is_one_line(two_versions, tmp_path):
    """Not a disk's fault: a directory where the report's ``index.md`` goes. The build
    stops naming it, and the other files are as they were."""
    old, new = two_versions
    reports = tmp_path / "reports"
    build_report(old, reports)
    (reports / "index.md").unlink()
    (reports / "index.md").mkdir()
    before = snapshot(reports)
    with pytest.raises(StorageError, match=r"cannot write .*index\.md"):
        build_report(new, reports)
    assert snapshot(reports) == before
    assert not [p for p in reports.iterdir() if p.name.endswith(".tmp")]
