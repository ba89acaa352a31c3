"""A report of part of the studies: missing data, carried-over parts, the CLI, no display."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline.errors import ConfigError
from pipeline.report import MissingStudyData, build_report, run_report_cli


def test_claims_of_missing_studies_are_omitted(study_data, tmp_path, copied, claims_of):
    data = copied(study_data[0], tmp_path, studies={"table1", "fig7"})
    out = tmp_path / "reports"
    paths = build_report(data, out)
    assert {p.name for p in paths} == {
        "fig7.png",
        "fig7.svg",
        "table1.md",
        "table1.csv",
        "claims.json",
        "index.md",
    }
    claims = claims_of(out)
    assert claims and all(c.startswith(("table1.", "fig7.")) for c in claims)
    assert "No data (artefacts and claims omitted): fig3, fig4, fig5, fig6." in (
        (out / "index.md").read_text()
    )
    with pytest.raises(MissingStudyData):
        build_report(data, out, ["fig5"])
    with pytest.raises(ValueError, match="unknown study"):
        build_report(data, out, ["fig99"])


def test_a_partial_rebuild_keeps_the_other_studies_part(
    study_data, report, tmp_path, copied, claims_of
):
    """A study run rebuilds its own part: the claims and artefacts of studies without data
    here are carried over from the earlier build in the same reports directory."""
    out = tmp_path / "reports"
    shutil.copytree(report[0], out)
    before = claims_of(out)
    build_report(copied(study_data[0], tmp_path, studies={"table1"}), out)
    after = claims_of(out)
    assert set(after) == set(before)
    assert {k: v["verdict"] for k, v in after.items()} == {
        k: v["verdict"] for k, v in before.items()
    }
    index = (out / "index.md").read_text()
    assert "Carried over from an earlier build" in index and "No data (" not in index


def test_without_a_trajectory_reader_fig3_fig4_are_skipped(study_data, tmp_path, copied, claims_of):
    data = copied(study_data[0], tmp_path, studies={"fig3", "fig4", "table1"})
    out = tmp_path / "reports"
    paths = build_report(data, out)  # default reader: MCAP files absent (or sink not there yet)
    assert {p.name for p in paths} == {"table1.md", "table1.csv", "claims.json", "index.md"}
    assert not any(c.startswith(("fig3.", "fig4.")) for c in claims_of(out))
    index = (out / "index.md").read_text()
    assert "Trajectory problems" in index and "*Not built" in index


def test_run_report_cli(study_data, tmp_path, capsys, copied, claims_of):
    data = copied(study_data[0], tmp_path, studies={"table1"})
    out = tmp_path / "reports"
    with pytest.raises(ConfigError, match=r"no data for study 'fig5'.*\+study=fig5 first"):
        run_report_cli(["fig5"], data, out)
    with pytest.raises(ConfigError, match="unknown study 'nonsense'"):
        run_report_cli(["nonsense"], data, out)
    with pytest.raises(ConfigError, match="no study data under"):
        run_report_cli([], tmp_path / "empty", out)
    assert not out.exists()
    assert run_report_cli(["table1"], data, out) == 0
    assert f"report: {out / 'index.md'}" in capsys.readouterr().out
    assert (out / "table1.csv").is_file() and (out / "claims.json").is_file()
    assert run_report_cli([], data, out) == 0


def test_plots_are_headless_without_pyplot(study_data, tmp_path, copied, claims_of):
    data = copied(study_data[0], tmp_path, studies={"fig7"})
    code = (
        "import sys; from pathlib import Path; from pipeline.report import build_report; "
        f"build_report(Path({str(data)!r}), Path({str(tmp_path / 'out')!r})); "
        "assert 'matplotlib.pyplot' not in sys.modules"
    )
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}  # no DISPLAY, no MPLBACKEND
    subprocess.run([sys.executable, "-c", code], check=True, env=env, cwd=Path(__file__).parents[3])
    assert (tmp_path / "out" / "fig7.png").is_file()
