"""The command line, as a user runs it: bad input, exit status, no stray files, resume."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest


def cli(*args: str, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "pipeline", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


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
    (["+study=single", "runner.workers=0"], "runner.workers must be a positive integer"),
    (["deployment.rate_mps=3"], "no study given"),
    (["frobnicate"], "unknown command 'frobnicate'"),
]


@pytest.mark.parametrize(("args", "message"), BAD_INPUT)
def test_bad_input_one_line_exit_2_nothing_written(tmp_path, args, message):
    data = tmp_path / "data"
    out = cli(*args, f"paths.data={data}", f"paths.reports={tmp_path}/reports", cwd=tmp_path)
    assert out.returncode == 2, out.stderr
    lines = [ln for ln in out.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, out.stderr
    assert lines[0].startswith("error: ") and message in lines[0], lines[0]
    assert list(tmp_path.iterdir()) == []  # not data/, not reports/, no Hydra output


def test_study_run_leaves_nothing_outside_data_and_reports(tmp_path):
    out = cli("+study=table1", "paths.data=d", "paths.reports=r", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert {p.name for p in tmp_path.iterdir()} <= {"d", "r"}
    frame = pd.read_parquet(tmp_path / "d/table1/metrics.parquet")
    assert list(frame["orbit.eccentricity"]) == [0.0, 0.01, 0.05, 0.1, 0.5]
    assert "table1: 5 runs (5 computed, 0 cached)" in out.stderr


def test_failed_run_gives_exit_status_3(tmp_path):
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


def test_multirun_sweeps_whole_studies(tmp_path):
    out = cli(
        "--multirun", "+study=table1", "system.payload_mass_kg=500,1000",
        "paths.data=d", "paths.reports=r", cwd=tmp_path,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    frame = pd.read_parquet(tmp_path / "d/table1/metrics.parquet")
    assert len(frame) == 5  # the last job's table; both jobs' runs are in the journal
    assert {p.name for p in tmp_path.iterdir()} <= {"d", "r"}


def journaled(journal: Path) -> int:
    """Runs in the journal's parts (a part being renamed into place is skipped)."""
    count = 0
    for part in journal.glob("part-*.parquet"):
        try:
            count += pd.read_parquet(part, columns=["run_id"]).shape[0]
        except OSError:
            pass
    return count


def test_sigkill_mid_sweep_resumes_each_run_once(tmp_path):
    args = [
        "+study=fig5", "study.sweep.deployment.rate_mps={start: 2, stop: 30, step: 1}",
        "study.sweep.initial.roll_deg=[0, 10]", "runner.workers=2", "runner.batch_size=1",
        "outputs.sample_dt_s=30", "paths.data=d", "paths.reports=r",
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
    assert 8 <= finished_before < 58, "the kill must land mid-sweep"
    assert not (tmp_path / "d/fig5/metrics.parquet").exists()
    out = cli(*args, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    frame = pd.read_parquet(tmp_path / "d/fig5/metrics.parquet")
    assert len(frame) == 58 and frame["run_id"].is_unique
    assert (frame["status"] == "released").all()
    computed = int(out.stderr.split("runs (")[1].split(" computed")[0])
    assert computed <= 58 - finished_before  # finished runs were kept, not recomputed
    # The killed run's temporary files were swept away; only complete files remain.
    assert [p for p in (tmp_path / "d").rglob("*") if p.name.endswith(".tmp")] == []


def test_replay_finds_a_studys_recording(tmp_path):
    out = cli("+study=fig3", "paths.data=d", "paths.reports=r", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    rid = pd.read_parquet(tmp_path / "d/fig3/metrics.parquet")["run_id"].iloc[0]
    shown = cli("replay", rid, "paths.data=d", "--print", cwd=tmp_path, timeout=60)
    assert shown.returncode == 0, shown.stderr
    assert shown.stdout.strip() == f"d/fig3/runs/{rid}/recording.rrd"
    missing = cli("replay", "0123456789abcdef", "paths.data=d", cwd=tmp_path)
    assert missing.returncode == 2
