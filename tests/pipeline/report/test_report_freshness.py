"""A report is up to date by content, not by clock (:mod:`pipeline.report.freshness`).

Every way a report can go stale makes it stale: another data directory's report in a shared
``paths.reports``, a table written again with the same modification time, one study of
several changed, a file the report read that appears or changes, an edited report module,
the report's own files edited, deleted or added; and a rebuild makes it current again.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pandas as pd
import pytest

from pipeline.report import build_report
from pipeline.report.freshness import MANIFEST, is_current

REPO = Path(__file__).resolve().parents[3]
FAST = {"table1", "fig6", "fig7"}  # no trajectories, quick to draw


@pytest.fixture
def built(study_data, tmp_path, copied):
    """A copy of three studies' data and a report built from it."""
    data = copied(study_data[0], tmp_path, studies=FAST)
    reports = tmp_path / "reports"
    build_report(data, reports)
    assert is_current(data, reports, sorted(FAST))  # so that each test below can fail
    return data, reports


def rewrite_keeping_mtime(table: Path, change) -> None:
    """``change(frame)`` written to ``table``, its modification time put back."""
    stat = table.stat()
    frame = pd.read_parquet(table)
    change(frame)
    frame.to_parquet(table, index=False)
    os.utime(table, ns=(stat.st_atime_ns, stat.st_mtime_ns))
    assert table.stat().st_mtime_ns == stat.st_mtime_ns


def more_gain(frame: pd.DataFrame) -> None:
    frame.loc[frame.index[0], "apogee_gain_km"] += 1.0


@pytest.mark.parametrize("study", sorted(FAST))
def test_a_table_rewritten_with_the_same_mtime_is_stale(built, study):
    data, reports = built
    rewrite_keeping_mtime(data / study / "metrics.parquet", more_gain)
    assert not is_current(data, reports, [study])
    # one study of several changed: stale for a job of another study too (its claims and
    # the index cover every study with data)
    others = sorted(FAST - {study})
    assert not is_current(data, reports, others)
    build_report(data, reports, [study])
    assert is_current(data, reports, sorted(FAST))


def test_another_data_directory_makes_it_stale(built, study_data, tmp_path, copied):
    data, reports = built
    other = copied(study_data[0], tmp_path / "other", studies={"table1"})
    assert not is_current(other, reports, ["table1"])
    build_report(other, reports, ["table1"])
    assert is_current(other, reports, ["table1"]) and not is_current(data, reports, ["table1"])


@pytest.mark.parametrize(
    "edit",
    ["index.md edited", "fig7.png deleted", "claims.json deleted", "the manifest deleted",
     "a figure added", "the manifest damaged"],
)  # fmt: skip
def test_the_reports_own_files_edited_or_deleted_make_it_stale(built, edit):
    data, reports = built
    if edit == "index.md edited":
        (reports / "index.md").write_text((reports / "index.md").read_text() + "\nmine\n")
    elif edit == "a figure added":
        shutil.copy(reports / "fig7.png", reports / "fig6_old.png")
    elif edit == "the manifest damaged":
        (reports / MANIFEST).write_bytes((reports / MANIFEST).read_bytes()[:50])
    else:
        name = {"fig7.png deleted": "fig7.png", "claims.json deleted": "claims.json"}
        (reports / name.get(edit, MANIFEST)).unlink()
    assert not is_current(data, reports, ["table1"])
    build_report(data, reports, ["table1"])
    assert is_current(data, reports, ["table1"])
    # Without the manifest nothing vouches for the figures this build did not draw.
    assert is_current(data, reports, sorted(FAST)) == ("manifest" not in edit)


def test_a_file_the_report_reads_that_appears_makes_it_stale(
    study_data, tmp_path, copied, read_state_of
):
    """Fig. 3 reads its runs' trajectories (here through an injected reader, the files being
    absent): a trajectory file that appears would be read by the next build."""
    data = copied(study_data[0], tmp_path, studies={"fig3", "table1"})
    reports = tmp_path / "reports"
    build_report(data, reports, read_state=read_state_of(study_data[1]))
    assert is_current(data, reports, ["fig3"])
    run_id = pd.read_parquet(data / "fig3" / "metrics.parquet")["run_id"].iloc[0]
    trajectory = data / "fig3" / "runs" / run_id / "trajectory.mcap"
    trajectory.parent.mkdir(parents=True)
    trajectory.write_bytes(b"not yet")
    assert not is_current(data, reports, ["fig3"])
    assert not is_current(data, reports, ["table1"])


def test_a_figure_drawn_from_another_table_is_drawn_again(study_data, tmp_path, copied):
    """Two data directories with fig7 data share a report directory: a build of table1 from
    the second draws fig7 again, from its own table (the figure the index shows beside its
    claims is of the data they were computed from)."""
    first = copied(study_data[0], tmp_path / "a", studies={"table1", "fig7"})
    second = copied(study_data[0], tmp_path / "b", studies={"table1", "fig7"})
    rewrite_keeping_mtime(second / "fig7" / "metrics.parquet", more_inclination)
    shared, alone = tmp_path / "shared", tmp_path / "alone"
    build_report(first, shared)
    build_report(second, alone)
    assert (shared / "fig7.svg").read_bytes() != (alone / "fig7.svg").read_bytes()
    build_report(second, shared, ["table1"])
    assert (shared / "fig7.svg").read_bytes() == (alone / "fig7.svg").read_bytes()
    assert is_current(second, shared, ["table1", "fig7"])


def more_inclination(frame: pd.DataFrame) -> None:
    frame["inclination_change_deg"] *= 1.5


# -- the command line ------------------------------------------------------------------------


def report_lines(out) -> list[str]:
    return [ln for ln in out.stderr.splitlines() if ln.startswith("report: ")]


def test_two_data_directories_sharing_reports(cli, tmp_path):
    """The reported case: after study B wrote the shared report, study A again was 'up to
    date' while the report showed B's data."""
    common = ["+study=table1", "paths.reports=shared"]
    a = cli(*common, "paths.data=a", cwd=tmp_path)
    b = cli(*common, "paths.data=b", "system.payload_mass_kg=1000", cwd=tmp_path)
    assert a.returncode == b.returncode == 0, a.stderr + b.stderr
    b_table = (tmp_path / "shared/table1.md").read_text()
    again = cli(*common, "paths.data=a", cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    assert "up to date" not in again.stderr and "files written" in report_lines(again)[0]
    a_table = (tmp_path / "shared/table1.md").read_text()
    assert a_table != b_table
    assert "Not the paper's configuration" not in (tmp_path / "shared/index.md").read_text()
    cached = cli(*common, "paths.data=a", cwd=tmp_path)
    assert "up to date" in report_lines(cached)[0], cached.stderr


def test_an_edited_report_module_rebuilds_the_report(cli, tmp_path):
    """The code that draws the report is part of what it is drawn from: the project copied,
    one report module edited (a comment), and the next cached command rebuilds."""
    source = tmp_path / "src"
    for package in ("pipeline", "tetherlift", "conf"):
        shutil.copytree(REPO / package, source / package,
                        ignore=shutil.ignore_patterns("__pycache__"))  # fmt: skip
    work = tmp_path / "work"
    work.mkdir()
    env = {"PYTHONPATH": str(source)}
    args = ["+study=table1", "paths.data=d"]
    assert cli(*args, cwd=work, env=env).returncode == 0
    cached = cli(*args, cwd=work, env=env)
    assert "up to date" in report_lines(cached)[0], cached.stderr
    module = source / "pipeline/report/table1.py"
    module.write_text(module.read_text() + "\n# an edit\n")
    edited = cli(*args, cwd=work, env=env)
    assert edited.returncode == 0, edited.stderr
    assert "files written" in report_lines(edited)[0], edited.stderr
