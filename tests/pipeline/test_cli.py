"""The command line, as a user runs it: help, bad input, exit status, no stray files, resume,
what a run shows, and where reports go."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

import tetherlift as tl
from pipeline.config.compose import study_descriptions

REPO = Path(__file__).resolve().parents[2]


BAD_INPUT = [
    (["+study=fig9"], r"unknown study 'fig9'"),
    (["+study=single", "system.typo_kg=1"], "system.typo_kg"),
    (
        ["+study=single", "deployment.rate_mps=fast"],
        "deployment.rate_mps must be a number, got 'fast'",
    ),
    (["+study=single", "deployment.rate_mps=-3"], "deployment.rate_mps must be > 0, got -3.0"),
    (
        ["+study=single", "system.max_length_km=0.005"],
        "system.max_length_km must exceed system.initial_length_m",
    ),
    (["+study=single", "orbit.eccentricity=1.0"], "orbit.eccentricity must be in [0, 1), got 1.0"),
    (["+study=single", "deployment.scheme=spiral"], "deployment.scheme must be one of"),
    (["+study=fig5", "+study.sweep.deployment.rat_mps=[1]"], "unknown key deployment.rat_mps"),
    (
        ["+study=fig5", "study.sweep.deployment.rate_mps={start: 1, stop: 5, step: -1}"],
        "step must be > 0",
    ),
    (
        ["+study=fig5", "study.sweep.deployment.rate_mps=[5, -1]"],
        "deployment.rate_mps must be > 0, got -1.0",
    ),
    (
        ["+study=table1", "study.sweep.orbit.eccentricity=[0.2, 1.2]"],
        "orbit.eccentricity must be in [0, 1), got 1.2",
    ),
    (["+study=single", "outputs.trajectories=maybe"], "outputs.trajectories must be true or false"),
    (
        ["+study=fig5", "outputs.trajectories=extrema:delta_r_km"],
        "needs a metric column, got 'delta_r_km'; did you mean extrema:delta?",
    ),
    (["+study=single", "runner.workers=0"], "runner.workers must be a positive integer"),
    (["deployment.rate_mps=3"], "no study given"),
    (["frobnicate"], "unknown command 'frobnicate'"),
    # The commonest typos: one line naming the key, with a suggestion from the dataclasses.
    (["+study=single", "deployment.rate=5"], "did you mean deployment.rate_mps?"),
    (["deployment.rate=5"], "unknown key deployment.rate (did you mean deployment.rate_mps?)"),
    (["+study=single", "foo=1"], "foo=1: unknown key foo"),
    (["+study=single", "+foo=1"], "+foo=1: unknown key foo"),  # Hydra alone would accept it
    (["+study=single", "rate_mps=5"], "did you mean deployment.rate_mps?"),
    (["study=fig5"], "use +study=fig5"),
    (
        ["+study=single", "deployment.c_over_n=0.8"],
        "not a field of the 'uniform' scheme (its fields: rate_mps); it belongs to "
        "deployment.scheme=exponential",
    ),
    (["+study=single", "outputs.trajectory=false"], "did you mean outputs.trajectories?"),
    (["+study=single", "runner.address=tcp://x:1"], "it is a key of runner=dask"),
    (["+study=single", "system.payload_mass_kg=500,1000"], "add --multirun"),
    (["+study=single", "--frobnicate"], "unknown option --frobnicate"),
    (["+study=single", "--cfg"], "--cfg takes one of job, hydra, all"),
    (["+study=single", "--resolve"], "--resolve goes with --cfg"),
    (["+study=single", "--package", "system"], "--package goes with --cfg"),
    (["+study=single", "--info=bogus"], "--info takes one of all, config, defaults"),
    (["reproduce", "deployment.rate_mps=5"], "reproduce runs the paper's studies as configured"),
    # A key in a case and on a sweep axis: the planner let whichever value sorted last win.
    (
        ["+study=fig3", "+study.sweep.deployment.rate_mps=[5.0, 20.0]"],
        "study.cases[0].deployment.rate_mps: deployment.rate_mps is also a sweep axis",
    ),
    # --multirun's sweeps: one that gives no job, or that only a sampling sweeper knows.
    (["-m", "+study=table1", "system.payload_mass_kg=range(0)"], "would run no job"),
    (["-m", "+study=table1", "system.payload_mass_kg=interval(1,2)"], "interval() is for a"),
    (["-m", "+study=table1", "system.payload_mass_kg=glob(*)"], "is not a group"),
    # study.max_runs names what gives the runs: a sweep, or a list of cases.
    (["+study=fig5", "study.max_runs=5"], "study.sweep gives 711 runs, more than study.max_runs=5"),
    (["+study=fig3", "study.max_runs=1"], "study.cases gives 2 runs, more than study.max_runs=1"),
    (["report", "fig9"], "unknown study 'fig9'"),
    (["report", "fig5"], "run python -m pipeline +study=fig5 first"),
]


@pytest.mark.parametrize(("args", "message"), BAD_INPUT)
def test_bad_input_one_line_exit_2_nothing_written(command, tmp_path, args, message):
    """In-process (the command's own function); :func:`test_bad_input_as_a_user_meets_it`
    runs a few of them as a user does."""
    _one_line_exit_2_nothing_written(command, tmp_path, args, message)


@pytest.mark.parametrize(("args", "message"), [BAD_INPUT[0], BAD_INPUT[2], BAD_INPUT[-1]])
def test_bad_input_as_a_user_meets_it(cli, tmp_path, args, message):
    """``python -m pipeline`` in a new process: the same line and status as in-process."""
    _one_line_exit_2_nothing_written(cli, tmp_path, args, message)


def _one_line_exit_2_nothing_written(call, tmp_path, args, message):
    data = tmp_path / "data"
    out = call(*args, f"paths.data={data}", f"paths.reports={tmp_path}/reports", cwd=tmp_path)
    assert out.returncode == 2, out.stderr
    lines = [ln for ln in out.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, out.stderr
    assert lines[0].startswith("error: ") and message in lines[0], lines[0]
    assert list(tmp_path.iterdir()) == []  # not data/, not reports/, no Hydra output


def test_study_run_leaves_nothing_outside_data_and_reports(cli, tmp_path):
    out = cli("+study=table1", "paths.data=d", "paths.reports=r", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert {p.name for p in tmp_path.iterdir()} <= {"d", "r"}
    frame = pd.read_parquet(tmp_path / "d/table1/metrics.parquet")
    assert list(frame["orbit.eccentricity"]) == [0.0, 0.01, 0.05, 0.1, 0.5]
    assert "table1: 5 runs (5 computed, 0 cached)" in out.stderr


def test_failed_run_gives_exit_status_3(cli, tmp_path):
    out = cli(
        "+study=fig5", "study.sweep.deployment.rate_mps=[1, 20]",
        "study.sweep.initial.roll_deg=[0]",
        "integrator=reference", "integrator.max_rhs_evaluations=5000", "outputs.trajectories=false",
        "runner.workers=1",
        "paths.data=d", "paths.reports=r", cwd=tmp_path,
    )  # fmt: skip
    assert out.returncode == 3, out.stderr
    frame = pd.read_parquet(tmp_path / "d/fig5/metrics.parquet")
    assert sorted(frame["status"]) == ["failed", "released"]


def test_multirun_sweeps_whole_studies(cli, tmp_path):
    out = cli(
        "--multirun", "+study=table1", "system.payload_mass_kg=500,1000",
        "paths.data=d", "paths.reports=r", cwd=tmp_path,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    frame = pd.read_parquet(tmp_path / "d/table1/metrics.parquet")
    assert len(frame) == 5  # the last job's table; both jobs' runs are in the journal
    assert {p.name for p in tmp_path.iterdir()} <= {"d", "r"}
    assert not [p for p in tmp_path.rglob("*") if "multirun" in p.name]  # no Hydra sweep dir
    assert "job 1 of 2: +study=table1 system.payload_mass_kg=500" in out.stderr


def test_multirun_jobs_report_apart_and_say_which_is_not_the_papers(cli, tmp_path):
    out = cli(
        "-m", "+study=table1", "system.payload_mass_kg=500,1000",
        "paths.data=data/m${system.payload_mass_kg}", cwd=tmp_path,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert sorted(p.name for p in (tmp_path / "data").iterdir()) == ["m1000", "m500"]
    paper = (tmp_path / "data/m500/reports/index.md").read_text()
    other = (tmp_path / "data/m1000/reports/index.md").read_text()
    assert "Configuration: the paper's" in paper and "Not the paper's" not in paper
    assert "**Not the paper's configuration: table1.**" in other
    assert "system.payload_mass_kg = 1000 (paper's study: 500)" in other
    assert "data/m1000/reports/index.md" in out.stderr  # each job says where its report is


def journaled(journal: Path) -> int:
    """Runs in the journal's parts (a part being renamed into place is skipped)."""
    count = 0
    for part in journal.glob("part-*.parquet"):
        try:
            count += pd.read_parquet(part, columns=["run_id"]).shape[0]
        except OSError:
            pass
    return count


def test_sigkill_mid_sweep_resumes_each_run_once(cli, tmp_path):
    # Long enough (about 4 s on 2 workers) that the kill lands after the journal's first
    # flush (1 s) and before the end: a 58-run sweep came to fit inside that first second.
    runs = 2 * (int((30 - 2) / 0.125) + 1)  # two rolls times the rates (binary-exact step)
    args = [
        "+study=fig5", "study.sweep.deployment.rate_mps={start: 2, stop: 30, step: 0.125}",
        "study.sweep.initial.roll_deg=[0, 10]", "runner.workers=2", "runner.batch_size=1",
        "outputs.sample_dt_s=30", "outputs.trajectories=all", "paths.data=d", "paths.reports=r",
    ]  # fmt: skip
    journal = tmp_path / "d/fig5/.journal"
    proc = subprocess.Popen(
        [sys.executable, "-m", "pipeline", *args],
        cwd=tmp_path,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and journaled(journal) < 8:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its workers, without warning
    proc.wait()
    finished_before = journaled(journal)
    assert 8 <= finished_before < runs, "the kill must land mid-sweep"
    assert not (tmp_path / "d/fig5/metrics.parquet").exists()
    out = cli(*args, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    frame = pd.read_parquet(tmp_path / "d/fig5/metrics.parquet")
    assert len(frame) == runs and frame["run_id"].is_unique
    assert (frame["status"] == "released").all()
    computed = int(out.stderr.split("runs (")[1].split(" computed")[0])
    assert computed <= runs - finished_before  # finished runs were kept, not recomputed
    # The killed run's temporary files were swept away; only complete files remain.
    assert [p for p in (tmp_path / "d").rglob("*") if p.name.endswith(".tmp")] == []


def test_replay_finds_a_studys_recording(cli, tmp_path):
    out = cli("+study=fig3", "paths.data=d", "paths.reports=r", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    rid = pd.read_parquet(tmp_path / "d/fig3/metrics.parquet")["run_id"].iloc[0]
    shown = cli("replay", rid, "paths.data=d", "--print", cwd=tmp_path, timeout=60)
    assert shown.returncode == 0, shown.stderr
    assert shown.stdout.strip() == f"d/fig3/runs/{rid}/recording.rrd"
    missing = cli("replay", "0123456789abcdef", "paths.data=d", cwd=tmp_path)
    assert missing.returncode == 2


# -- help, version, Hydra's options ----------------------------------------------------------


@pytest.mark.parametrize("args", [[], ["--help"], ["-h"], ["help"], ["+study=fig5", "--help"]])
def test_help_lists_commands_studies_groups_and_an_example(cli, tmp_path, args):
    out = cli(*args, cwd=tmp_path, timeout=60)
    assert out.returncode == 0, out.stderr
    for command in ("+study=NAME", "report", "reproduce", "replay", "bench"):
        assert command in out.stdout
    flowing = " ".join(out.stdout.split())  # a long description is wrapped over lines
    for study, description in study_descriptions().items():
        assert description and f"{study}  " in out.stdout and description in flowing
    for group in ("system", "orbit", "deployment", "integrator", "runner", "outputs", "paths"):
        assert f"\n  {group} " in out.stdout
    assert "python -m pipeline +study=single deployment.rate_mps=15" in out.stdout
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("command", ["report", "reproduce"])
def test_command_help(cli, tmp_path, command):
    out = cli(command, "--help", cwd=tmp_path, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith(f"usage: python -m pipeline {command}")
    assert list(tmp_path.iterdir()) == []


def test_version_is_the_package_version(cli, tmp_path):
    out = cli("--version", cwd=tmp_path, timeout=60)
    assert out.returncode == 0 and out.stdout == f"tetherlift {tl.__version__}\n"
    from importlib.metadata import version

    assert version("tetherlift") == tl.__version__  # pyproject reads it from the package


@pytest.mark.parametrize("form", [["--cfg", "job"], ["--cfg=job"], ["-c", "job"]])
def test_cfg_job_prints_the_config_and_runs_nothing(cli, tmp_path, form):
    out = cli("+study=single", "deployment.rate_mps=15", *form, cwd=tmp_path, timeout=60)
    assert out.returncode == 0, out.stderr
    study = out.stdout.split("\nstudy:\n", 1)[1]
    assert "rate_mps: 15" in out.stdout and "\n  name: single\n" in f"\n{study}"
    assert list(tmp_path.iterdir()) == []


def test_cfg_job_with_multirun_prints_each_jobs_config(command, tmp_path):
    """``-m`` with ``--cfg job``: each job's config under its own heading (Hydra alone
    refuses the pair with a traceback), a glob over a group's options included."""
    out = command("-m", "+study=single", "system.payload_mass_kg=500,1000", "orbit=glob(*)",
                  "--cfg", "job", cwd=tmp_path)  # fmt: skip
    assert out.returncode == 0, out.stderr
    heads = [ln for ln in out.stdout.splitlines() if ln.startswith("# job ")]
    assert [h.split(": ", 1)[0] for h in heads] == [f"# job {i} of 4" for i in (1, 2, 3, 4)]
    assert "system.payload_mass_kg=1000 orbit=elliptic_paper" in heads[3]
    bodies = out.stdout.split("# job ")[1:]
    assert [b.count("payload_mass_kg: 1000") for b in bodies] == [0, 0, 1, 1]
    assert list(tmp_path.iterdir()) == []


# -- what a run shows ------------------------------------------------------------------------


def test_a_single_run_shows_its_result(cli, tmp_path):
    out = cli(
        "+study=single", "deployment.rate_mps=15", "initial.roll_deg=30", "paths.data=d",
        cwd=tmp_path,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    row = pd.read_parquet(tmp_path / "d/single/metrics.parquet").iloc[0]
    assert row["status"] == "released"
    text = out.stdout
    assert f"run {row['run_id']}: released" in text
    assert f"delta  {row['delta']:.4f} n" in text
    assert f"apogee gain                  {row['apogee_gain_km']:,.1f} km" in text
    assert f"semimajor-axis gain          {row['semimajor_axis_gain_km']:,.1f} km" in text
    assert f"inclination change           {row['inclination_change_deg']:.4f} deg" in text
    assert f"release time                 {row['release_time_s']:,.0f} s" in text
    margin = f"{row['tension_margin']:.3f} at {row['tension_margin_at_s']:,.0f} s"
    assert 0 < row["tension_margin"] < 10 and f"slack margin                 {margin}" in text
    assert f"replay: python -m pipeline replay d/single/runs/{row['run_id']}" in text
    # The run's directory, not its id: Fig. 3's first case is this same run, with this id.
    assert (tmp_path / "d/single/runs" / row["run_id"] / "recording.rrd").is_file()


def test_a_failed_single_run_shows_its_message(cli, tmp_path):
    out = cli(
        "+study=single", "deployment.rate_mps=1", "integrator=reference",
        "integrator.max_rhs_evaluations=5000", "outputs.trajectories=false", "paths.data=d",
        cwd=tmp_path,
    )  # fmt: skip
    assert out.returncode == 3, out.stderr
    row = pd.read_parquet(tmp_path / "d/single/metrics.parquet").iloc[0]
    assert row["status"] == "failed"
    assert f"run {row['run_id']}: failed: {row['status_reason']}" in out.stdout
    assert "max_rhs_evaluations=5000" in out.stdout


# -- where reports go ------------------------------------------------------------------------


def test_a_study_reports_under_its_data_directory_and_says_where(cli, tmp_path):
    out = cli("+study=table1", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "data/reports/table1.md").is_file()
    assert "report: data/reports/index.md" in out.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data"]
    again = cli("report", cwd=tmp_path, timeout=120)
    assert again.returncode == 0, again.stderr
    assert "report: data/reports/index.md" in again.stdout


@pytest.mark.parametrize(
    "args",
    [
        ["+study=table1", f"paths.reports={REPO / 'reports'}"],
        ["+study=all", f"paths.reports={REPO / 'reports'}"],
        ["report", f"paths.reports={REPO / 'reports'}"],
    ],
)
def test_exploring_never_writes_the_committed_report(cli, tmp_path, args):
    before = {p.name: p.stat().st_mtime_ns for p in (REPO / "reports").iterdir()}
    out = cli(*args, "paths.data=d", cwd=tmp_path, timeout=120)
    assert out.returncode == 2, out.stderr
    assert "is the committed paper report, rebuilt only by `python -m pipeline reproduce`" in (
        out.stderr
    )
    assert len(out.stderr.strip().splitlines()) == 1
    assert {p.name: p.stat().st_mtime_ns for p in (REPO / "reports").iterdir()} == before
    assert list(tmp_path.iterdir()) == []


# -- one line for expected failures, a traceback for bugs ------------------------------------

INJECT = """
import sys
import pipeline.execution.study
from pipeline import errors
def failing(plan):
    raise {error}
pipeline.execution.study.run_plan = failing
from pipeline.app import run
raise SystemExit(run(sys.argv[1:]))
"""


@pytest.mark.slow
@pytest.mark.parametrize(
    ("error", "status", "line"),
    [
        ('errors.StorageError("disk full: d/x (errno 28)")', 4, "error: disk full: d/x"),
        ('errors.Interrupted("interrupted: 3 of 5 runs kept", 15)', 143, "interrupted: 3 of 5"),
    ],
)
def test_an_expected_failure_is_one_line_with_its_exit_status(tmp_path, error, status, line):
    code = INJECT.format(error=error)
    args = [sys.executable, "-c", code, "+study=table1", "paths.data=d"]
    out = subprocess.run(args, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert out.returncode == status, out.stderr
    assert out.stderr.strip().splitlines()[-1].startswith(line)
    assert "Traceback" not in out.stderr and len(out.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_debug_shows_the_traceback_of_an_expected_failure(tmp_path):
    code = INJECT.format(error='errors.StorageError("disk full: d/x (errno 28)")')
    args = [sys.executable, "-c", code, "+study=table1", "paths.data=d", "--debug"]
    out = subprocess.run(args, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert out.returncode == 4
    assert "Traceback (most recent call last)" in out.stderr
    assert out.stderr.strip().splitlines()[-1] == "error: disk full: d/x (errno 28)"


@pytest.mark.slow
def test_a_bug_shows_its_traceback_and_asks_to_report_it(tmp_path):
    code = INJECT.format(error='KeyError("a bug")')
    out = subprocess.run(
        [sys.executable, "-c", code, "+study=table1", "paths.data=d"],
        cwd=tmp_path, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert out.returncode == 1
    assert "Traceback (most recent call last)" in out.stderr and "KeyError: 'a bug'" in out.stderr
    assert out.stderr.strip().splitlines()[-1].startswith("This is a bug in tetherlift")
