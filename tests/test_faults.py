"""Fault injection: every fault a user can meet, injected for real, and nothing lost.

Real processes, real files, real signals. Issue items: a stale compiled integrator (1), code
planted in a cache (5), environmental failures (7), two commands on one study (8), damaged
files (9), Ctrl-C and SIGTERM (10), bad paths and a full disk (11), resource limits (12).

The fast engines' compiled-code cache: each test runs them in a fresh interpreter with its own
``TETHERLIFT_CACHE``, so that the cache is really written to and read from disk.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import tetherlift

PACKAGE = Path(tetherlift.__file__).resolve().parent
PITCH_TERM = "- 1.5 * inv_r3 * sin2a * (1.0 + s * cg2)"

GAINS = """
import importlib, json, os, warnings
tl = importlib.import_module(os.environ.get("PACKAGE", "tetherlift"))
warnings.simplefilter("always")
system = tl.TetherSystem(86_000, 23_100, 500, 10, 100)
gains = {}
for engine in tl.engines.engines_of("rigid"):
    options = tl.ENGINES[engine].options_type()
    if engine == "scipy":
        options = tl.ScipyOptions(rtol=1e-12, atol=1e-14)
    result = tl.simulate(system, tl.InitialOrbit(7516.0), tl.InitialAttitude(), tl.Uniform(15.0),
                         options)
    assert result.engine == engine
    gains[engine] = result.apogee_gain_km
print(json.dumps(gains))
"""


def gains(cache: Path, copy: Path | None = None) -> tuple[dict, str]:
    """Gains of both engines, from the installed package or from a copy at ``copy``."""
    env = {**os.environ, "TETHERLIFT_CACHE": str(cache)}
    if copy is not None:  # imported under its own name: the installed package stays out
        env.update(PYTHONPATH=str(copy.parent), PACKAGE=copy.name)
    out = subprocess.run(
        [sys.executable, "-c", GAINS], env=env, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout), out.stderr


def test_an_edited_equation_reaches_the_fast_engine_through_a_warm_cache(tmp_path):
    cache = tmp_path / "cache"
    before, _ = gains(cache)  # compiles the unedited Eq. (2) and stores it
    assert any((cache / "heyoka").iterdir())
    for engine in before:
        assert before[engine] == pytest.approx(before["scipy"], rel=1e-9), engine

    # The same package with one coefficient of the pitch equation changed, same cache.
    edited = tmp_path / "tetherlift_edited"
    shutil.copytree(PACKAGE, edited, ignore=shutil.ignore_patterns("__pycache__"))
    dynamics = edited / "dynamics.py"
    text = dynamics.read_text()
    assert text.count(PITCH_TERM) == 1
    dynamics.write_text(text.replace(PITCH_TERM, PITCH_TERM.replace("1.5", "1.6")))
    after, _ = gains(cache, copy=edited)

    assert abs(after["scipy"] - before["scipy"]) > 1.0  # the edit changes the physics ...
    for engine in after:  # ... and every engine follows it
        assert after[engine] == pytest.approx(after["scipy"], rel=1e-9), engine


def test_a_cache_others_can_write_is_refused(tmp_path):
    cache = tmp_path / "cache"
    (cache / "heyoka").mkdir(parents=True)
    (cache / "heyoka").chmod(0o777)  # anyone could have planted compiled code here
    result, stderr = gains(cache)
    assert "cache refused" in stderr and "writable by group or others" in stderr
    for engine in result:
        assert result[engine] == pytest.approx(result["scipy"], rel=1e-9), engine
    assert list((cache / "heyoka").iterdir()) == []  # nothing read, nothing written


@pytest.mark.skipif(os.getuid() != 0, reason="changing a directory's owner needs root")
def test_a_cache_owned_by_someone_else_is_refused(tmp_path):
    cache = tmp_path / "cache"
    (cache / "heyoka").mkdir(parents=True, mode=0o700)
    os.chown(cache / "heyoka", 65534, 65534)  # nobody
    _, stderr = gains(cache)
    assert "cache refused" in stderr and "owned by uid 65534" in stderr
    assert list((cache / "heyoka").iterdir()) == []


def test_a_new_cache_is_private(tmp_path):
    cache = tmp_path / "cache"
    gains(cache)
    assert (cache / "heyoka").stat().st_mode & 0o777 == 0o700


# ------------------------------------------------------------------------- the study's faults
TRAJECTORY_SWEEP = (
    "+study=fig5",
    "study.sweep.deployment.rate_mps={start: 10, stop: 30, step: 0.25}",
    "study.sweep.initial.roll_deg=[0, 10]",
    "runner.workers=2",
    "runner.batch_size=2",
    "outputs.sample_dt_s=30",
    "outputs.trajectories=all",
    "paths.data=d",
    "paths.reports=r",
)  # 162 runs with trajectory files
#: The same, with 402 runs: long enough that a fault injected after its first journal
#: flush (JOURNAL_EVERY_S) or its first files lands mid-sweep on a fast machine too, where
#: the short sweep may end before its first flush.
LONG_TRAJECTORY_SWEEP = tuple(
    "study.sweep.deployment.rate_mps={start: 10, stop: 30, step: 0.1}"
    if arg.startswith("study.sweep.deployment.rate_mps=")
    else arg
    for arg in TRAJECTORY_SWEEP
)
LONG_RUNS = 402


def recordings(tmp_path: Path, study: str = "fig5") -> int:
    """Runs whose files a worker has written (before the journal has them)."""
    return len(list((tmp_path / "d" / study / "runs").glob("*/recording.rrd")))


def table(tmp_path: Path, study: str = "fig5") -> pd.DataFrame:
    return pd.read_parquet(tmp_path / "d" / study / "metrics.parquet")


def journaled(tmp_path: Path, study: str = "fig5") -> int:
    count = 0
    for part in (tmp_path / "d" / study / ".journal").glob("part-*.parquet"):
        with contextlib.suppress(OSError, pa.ArrowException):
            count += pq.ParquetFile(part).metadata.num_rows
    return count


def start(*args: str, cwd: Path) -> subprocess.Popen:
    """The command line in its own process group (so that a test can signal all of it)."""
    return subprocess.Popen(
        [sys.executable, "-m", "pipeline", *args],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


def wait_for(condition, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.05)


def computed(stderr: str) -> int:
    return int(re.search(r" runs? \((\d+) computed", stderr).group(1))


def lines(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if ln.strip()]


def test_environmental_failures_are_retried_and_numerical_ones_cached(tmp_path, cli):
    """A file where the runs directory belongs: every trajectory write fails. Those runs are
    failed for the environment, not for the physics: the next command computes them again."""
    (tmp_path / "d/fig3").mkdir(parents=True)
    (tmp_path / "d/fig3/runs").write_text("not a directory")
    out = cli("+study=fig3", "paths.data=d", "paths.reports=r", cwd=tmp_path)
    assert out.returncode == 3, out.stderr
    first = table(tmp_path, "fig3")
    assert (first["status"] == "failed").all()
    assert first["status_reason"].str.startswith("environment: ").all()
    (tmp_path / "d/fig3/runs").unlink()
    again = cli("+study=fig3", "paths.data=d", "paths.reports=r", cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    assert computed(again.stderr) == 2
    assert set(table(tmp_path, "fig3")["status"]) == {"released", "no_release"}

    # A numerical failure (over the RHS budget) is the run's own result: cached ...
    budget = ("+study=fig5", "study.sweep.deployment.rate_mps=[1, 20]",
              "study.sweep.initial.roll_deg=[0]", "integrator=reference",
              "integrator.max_rhs_evaluations=5000", "outputs.trajectories=false",
              "paths.data=d", "paths.reports=r")  # fmt: skip
    assert cli(*budget, cwd=tmp_path).returncode == 3
    cached = cli(*budget, cwd=tmp_path)
    assert cached.returncode == 3 and computed(cached.stderr) == 0
    # ... until the user asks for it again.
    retried = cli(*budget, "study.retry_failed=true", cwd=tmp_path)
    assert retried.returncode == 3 and computed(retried.stderr) == 1


def test_two_commands_on_one_study_wait_and_never_corrupt(tmp_path):
    procs = [start(*TRAJECTORY_SWEEP, cwd=tmp_path) for _ in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    errs = [err for _, err in outs]
    assert any("in use by pid" in err and "waiting" in err for err in errs), errs
    assert sorted(computed(err) for err in errs) == [0, 162]  # every run computed once
    frame = table(tmp_path)
    assert len(frame) == 162 and frame["run_id"].is_unique and (frame["status"] == "released").all()


def test_two_studies_side_by_side_in_one_data_directory(tmp_path):
    procs = [
        start("+study=fig3", "paths.data=d", "paths.reports=r", cwd=tmp_path),
        start("+study=table1", "paths.data=d", "paths.reports=r", cwd=tmp_path),
    ]
    outs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    index = (tmp_path / "r/index.md").read_text()
    assert "Fig. 3" in index and "Table 1" in index  # both parts of the shared report


def test_damaged_journal_parts_are_set_aside_and_recomputed(tmp_path, cli):
    args = ("+study=table1", "paths.data=d", "paths.reports=r")
    assert cli(*args, cwd=tmp_path).returncode == 0
    journal = tmp_path / "d/table1/.journal"
    (part,) = journal.glob("part-*.parquet")
    part.write_bytes(part.read_bytes()[: part.stat().st_size // 2])  # truncated
    (journal / "part-20990101T000000000000-empty000.parquet").write_bytes(b"")
    (journal / "part-20990101T000000000000-foreign0.parquet").write_text("run_id,status\n")
    out = cli(*args, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    notes = [ln for ln in lines(out.stderr) if "set aside a damaged part" in ln]
    assert len(notes) == 3 and "Traceback" not in out.stderr
    assert len(list((journal / "damaged").iterdir())) == 3  # kept for inspection
    assert computed(out.stderr) == 5
    assert (table(tmp_path, "table1")["status"] == "released").all()


def test_a_truncated_trajectory_file_is_recomputed(tmp_path, cli):
    args = ("+study=fig3", "paths.data=d", "paths.reports=r")
    assert cli(*args, cwd=tmp_path).returncode == 0
    mcap = sorted((tmp_path / "d/fig3/runs").glob("*/trajectory.mcap"))[0]
    whole = mcap.read_bytes()
    mcap.write_bytes(whole[: len(whole) // 3])
    out = cli(*args, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert computed(out.stderr) == 1
    from pipeline.sinks import SINKS

    assert SINKS["mcap"].is_complete(mcap) and (tmp_path / "r/fig3.png").is_file()


def test_files_written_by_other_sink_code_are_written_again(tmp_path, cli):
    """A run's files are journaled with what wrote them (the sinks' code): after a sink is
    fixed, a cached study rewrites its recordings instead of serving the old ones. The
    journal is set back to what a tetherlift before the fingerprint wrote (no ``#format``)."""
    args = ("+study=fig3", "paths.data=d", "paths.reports=r")
    assert cli(*args, cwd=tmp_path).returncode == 0
    parts = sorted((tmp_path / "d/fig3/.journal").glob("part-*.parquet"))
    written = 0
    for part in parts:
        journal = pq.read_table(part)
        old = [None if text is None else {k: v for k, v in json.loads(text).items() if k[0] != "#"}
               for text in journal.column("files").to_pylist()]  # fmt: skip
        files = [None if sizes is None else json.dumps(sizes) for sizes in old]
        written += sum(text is not None for text in files)
        column = journal.schema.get_field_index("files")
        pq.write_table(journal.set_column(column, "files", pa.array(files, pa.string())), part)
    assert written > 0
    again = cli(*args, cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    assert computed(again.stderr) == written
    assert computed(cli(*args, cwd=tmp_path).stderr) == 0  # and then cached


def test_extrema_recordings_written_by_other_sink_code_are_written_again(tmp_path, cli):
    """The extrema a study keeps after its sweep are not journaled with their files: what
    wrote them is beside them (``.written_by``). An older tetherlift wrote none."""
    args = ("+study=fig5", "study.sweep.deployment.rate_mps.step=2.0", "paths.data=d",
            "paths.reports=r")  # fmt: skip
    assert cli(*args, cwd=tmp_path).returncode == 0
    stamps = sorted((tmp_path / "d/fig5/runs").glob("*/.written_by"))
    assert len(stamps) >= 6  # the extrema of three curves
    rrds = [stamp.parent / "recording.rrd" for stamp in stamps]
    for stamp in stamps[:2]:
        stamp.unlink()
    before = {rrd: rrd.stat().st_mtime_ns for rrd in rrds}
    assert cli(*args, cwd=tmp_path).returncode == 0
    rewritten = {rrd for rrd in rrds if rrd.stat().st_mtime_ns != before[rrd]}
    assert rewritten == {stamp.parent / "recording.rrd" for stamp in stamps[:2]}
    assert all(stamp.is_file() for stamp in stamps)
    after = {rrd: rrd.stat().st_mtime_ns for rrd in rrds}
    assert cli(*args, cwd=tmp_path).returncode == 0
    assert {rrd: rrd.stat().st_mtime_ns for rrd in rrds} == after  # and then left alone


def _sample_spacing_s(mcap: Path) -> float:
    from pipeline.sinks.mcap.reader import read_state_series

    return float(np.median(np.diff(read_state_series(mcap)["t_s"])))


def test_recordings_sampled_otherwise_are_written_again(tmp_path, cli):
    """The files are stamped with the sampling they were written at: asked for
    ``outputs.sample_dt_s=10`` after a command at 5 s, the cached runs' trajectories are
    written again at 10 s (they were served at 5 s), and then left alone."""
    args = ("+study=fig3", "paths.data=d", "paths.reports=r")
    assert cli(*args, cwd=tmp_path).returncode == 0  # fig3 samples every 5 s
    mcaps = sorted((tmp_path / "d/fig3/runs").glob("*/trajectory.mcap"))
    assert len(mcaps) == 2 and {_sample_spacing_s(m) for m in mcaps} == {5.0}
    again = cli(*args, "outputs.sample_dt_s=10", cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    assert computed(again.stderr) == 2
    assert {_sample_spacing_s(m) for m in mcaps} == {10.0}
    assert computed(cli(*args, "outputs.sample_dt_s=10", cwd=tmp_path).stderr) == 0


def test_extrema_recordings_sampled_otherwise_are_written_again(tmp_path, cli):
    """The same for the extrema a study keeps after its sweep (stamped beside their files)."""
    args = ("+study=fig5", "study.sweep.deployment.rate_mps.step=4.0", "paths.data=d",
            "paths.reports=r")  # fmt: skip
    assert cli(*args, cwd=tmp_path).returncode == 0
    mcaps = sorted((tmp_path / "d/fig5/runs").glob("*/trajectory.mcap"))
    assert mcaps and {_sample_spacing_s(m) for m in mcaps} == {20.0}
    assert cli(*args, "outputs.sample_dt_s=40", cwd=tmp_path).returncode == 0
    assert {_sample_spacing_s(m) for m in mcaps} == {40.0}


def test_a_sink_dropped_since_leaves_no_file_of_an_older_command(tmp_path, cli):
    """``outputs.sinks`` narrowed to Rerun alone (at another sampling): the runs are written
    again, and their old ``trajectory.mcap`` (5 s samples, not this command's) is removed,
    so the report does not draw Fig. 3 from it, nor keep the figure it drew before: it says
    the trajectories are missing."""
    args = ("+study=fig3", "paths.data=d", "paths.reports=r")
    assert cli(*args, cwd=tmp_path).returncode == 0
    runs = sorted((tmp_path / "d/fig3/runs").iterdir())
    assert all((run / "trajectory.mcap").is_file() for run in runs)
    out = cli(*args, "outputs.sinks=[rerun]", "outputs.sample_dt_s=10", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert computed(out.stderr) == 2
    assert not any((run / "trajectory.mcap").exists() for run in runs)
    assert all((run / "recording.rrd").is_file() for run in runs)
    assert "no trajectory" in out.stderr
    # Nor does the index show the figure an earlier build drew from the old files.
    assert not (tmp_path / "r/fig3.png").exists() and not (tmp_path / "r/fig3.svg").exists()
    assert "*Not built (no plottable data" in (tmp_path / "r/index.md").read_text()


def test_an_accumulated_table_leaves_out_the_runs_of_another_model(tmp_path, cli):
    """``+study=single`` keeps every run journaled in its table, but only this model's: after
    an edit to the equations, a journaled run of the same parameters has another id, and its
    row (the old model's numbers) must not sit in the table as if the current model gave it.
    Injected here by giving the journaled run an id that no config hashes to now."""
    args = ("+study=single", "paths.data=d", "paths.reports=r")
    assert cli(*args, "deployment.rate_mps=10", cwd=tmp_path).returncode == 0
    assert cli(*args, "deployment.rate_mps=11", cwd=tmp_path).returncode == 0
    older = "0123456789abcdef"  # the rate-10 run, as an older model identified it
    for part in sorted((tmp_path / "d/single/.journal").glob("part-*.parquet")):
        journal = pq.read_table(part)
        rates = journal.column("deployment.rate_mps").to_pylist()
        given = journal.column("run_id").to_pylist()
        ids = [older if rate == 10.0 else rid for rate, rid in zip(rates, given, strict=True)]
        journal = journal.set_column(journal.schema.get_field_index("run_id"), "run_id",
                                     pa.array(ids, pa.string()))  # fmt: skip
        keys = pa.array([int(rid, 16) for rid in ids], pa.uint64())
        journal = journal.set_column(journal.schema.get_field_index("run_key"), "run_key", keys)
        pq.write_table(journal, part)
    out = cli(*args, "deployment.rate_mps=12", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "1 journaled run of another version of the model" in out.stderr
    assert list(table(tmp_path, "single")["deployment.rate_mps"]) == [12.0, 11.0]
    journaled = pa.concat_tables(
        pq.read_table(p, columns=["run_id"])
        for p in (tmp_path / "d/single/.journal").glob("part-*.parquet")
    )
    assert older in journaled.column("run_id").to_pylist()  # kept, not deleted


def _no_processes_in_group(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return True
    return False


@pytest.mark.parametrize(("signum", "status"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_keeps_finished_runs_stops_the_workers_and_says_one_line(
    tmp_path, cli, signum, status
):
    """Ctrl-C reaches the whole process group; SIGTERM (e.g. a batch system's) only the
    main process. Either way: every finished run kept, workers gone, one line, 130/143."""
    proc = start(*LONG_TRAJECTORY_SWEEP, cwd=tmp_path)
    wait_for(lambda: journaled(tmp_path) >= 4)
    if signum == signal.SIGINT:
        os.killpg(proc.pid, signal.SIGINT)
    else:
        os.kill(proc.pid, signal.SIGTERM)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == status, stderr
    last = lines(stderr)[-1]
    assert last.startswith("interrupted: ") and "runs kept; run the same command to resume" in last
    assert "Traceback" not in stderr
    kept = int(last.split("interrupted: ")[1].split(" of ")[0])
    assert kept == journaled(tmp_path) >= 4
    wait_for(lambda: _no_processes_in_group(proc.pid), timeout=15)  # no orphan left behind
    resumed = cli(*LONG_TRAJECTORY_SWEEP, cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr
    assert computed(resumed.stderr) == LONG_RUNS - kept
    frame = table(tmp_path)
    assert len(frame) == LONG_RUNS and frame["run_id"].is_unique
    run_dirs = {p.name for p in (tmp_path / "d/fig5/runs").iterdir()}
    assert run_dirs == set(frame["run_id"])  # no folder of a lost run left behind
    assert not [p for p in (tmp_path / "d").rglob("*") if p.name.endswith(".tmp")]


def _children(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            with contextlib.suppress(OSError):
                if int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                    out.append(int(entry.name))
    return out


def _pool_workers(pid: int) -> list[int]:
    """The process pool's workers of the command ``pid``: the forkserver's children."""
    workers = []
    for child in _children(pid):
        with contextlib.suppress(OSError):
            if b"forkserver" in Path(f"/proc/{child}/cmdline").read_bytes():
                workers += _children(child)
    return workers


def test_a_lost_worker_process_loses_no_run(tmp_path, cli):
    """A worker of the process pool killed (SIGKILL, as the kernel's OOM killer does) in the
    middle of a sweep: the pool is restarted, the tasks it held run again, the sweep ends
    with every run once and exit status 0."""
    proc = start(*LONG_TRAJECTORY_SWEEP, cwd=tmp_path)
    wait_for(lambda: recordings(tmp_path) >= 4 and len(_pool_workers(proc.pid)) == 2)
    victim = _pool_workers(proc.pid)[0]
    os.kill(victim, signal.SIGKILL)
    _, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    assert "a worker process died; restarting the pool" in stderr
    assert "Traceback" not in stderr
    frame = table(tmp_path)
    assert len(frame) == LONG_RUNS and frame["run_id"].is_unique
    assert (frame["status"] != "failed").all()
    run_dirs = {p.name for p in (tmp_path / "d/fig5/runs").iterdir()}
    assert run_dirs == set(frame["run_id"])
    again = cli(*LONG_TRAJECTORY_SWEEP, cwd=tmp_path)
    assert again.returncode == 0 and computed(again.stderr) == 0, again.stderr


def _alive(pid: int) -> bool:
    """Process ``pid`` exists and is not a zombie (exited, not yet reaped)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_a_command_killed_outright_leaves_no_worker_behind(tmp_path, cli):
    """``kill -9`` of the command alone, as the kernel's OOM killer does it (not of its process
    group, as a terminal's Ctrl-C): nothing in it can stop its workers, which end by
    themselves within seconds; the next command resumes with every journaled run kept."""
    proc = start(*LONG_TRAJECTORY_SWEEP, cwd=tmp_path)
    wait_for(lambda: recordings(tmp_path) >= 4 and len(_pool_workers(proc.pid)) == 2)
    workers = _pool_workers(proc.pid)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    wait_for(lambda: not any(_alive(pid) for pid in workers), timeout=20)
    proc.communicate(timeout=30)  # the workers held its output open too
    kept = journaled(tmp_path)
    resumed = cli(*LONG_TRAJECTORY_SWEEP, cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr
    assert computed(resumed.stderr) == LONG_RUNS - kept
    frame = table(tmp_path)
    assert len(frame) == LONG_RUNS and frame["run_id"].is_unique


@pytest.mark.parametrize(
    ("setup", "override", "message"),
    [
        (lambda t: (t / "afile").write_text("x"), "paths.data=afile", "is a file, not a directory"),
        (lambda t: (t / "f2").write_text("x"), "paths.data=f2/sub", "f2 is a file, not a"),
        (lambda t: (t / "rfile").write_text("x"), "paths.reports=rfile", "is a file"),
    ],
)
def test_bad_paths_are_found_before_any_run(tmp_path, cli, setup, override, message):
    setup(tmp_path)
    before = sorted(p.name for p in tmp_path.iterdir())
    out = cli("+study=table1", "paths.data=d", "paths.reports=r", override, cwd=tmp_path)
    assert out.returncode == 2 and len(lines(out.stderr)) == 1, out.stderr
    assert message in out.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written


def test_a_tilde_in_a_path_is_the_home_directory(tmp_path, cli):
    home = tmp_path / "home"
    home.mkdir()
    out = cli("+study=table1", "paths.data=~/d", "paths.reports=~/r", cwd=tmp_path,
              env={"HOME": str(home)})  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert (home / "d/table1/metrics.parquet").is_file() and not (tmp_path / "~").exists()


@pytest.fixture
def small_disk(tmpfs):
    """A 2 MB disk (:func:`tests.conftest.tmpfs`)."""
    return tmpfs("2m")


def test_a_full_disk_ends_with_one_line_and_resumes(small_disk, cli):
    out = cli(*TRAJECTORY_SWEEP, cwd=small_disk)
    assert out.returncode in (3, 4), out.stderr  # runs failed for the environment, or the journal
    assert "Traceback" not in out.stderr, out.stderr
    if out.returncode == 4:
        (line,) = [ln for ln in lines(out.stderr) if ln.startswith("error: ")]
        assert "No space left on device (errno 28)" in line
    subprocess.run(["mount", "-o", "remount,size=256m", str(small_disk)], check=True)
    again = cli(*TRAJECTORY_SWEEP, cwd=small_disk)
    assert again.returncode == 0, again.stderr
    frame = table(small_disk)
    assert len(frame) == 162 and (frame["status"] == "released").all()


def test_a_huge_sweep_is_refused_before_it_is_expanded(tmp_path, cli):
    out = cli("+study=fig5", "study.sweep.deployment.rate_mps={start: 1, stop: 60, step: 1e-9}",
              "paths.data=d", "paths.reports=r", cwd=tmp_path, timeout=60)  # fmt: skip
    assert out.returncode == 2 and len(lines(out.stderr)) == 1, out.stderr
    assert "177,000,000,003 runs, more than study.max_runs=5,000,000" in out.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_trajectory_too_long_to_keep_is_refused(tmp_path, cli):
    out = cli("+study=single", "deployment.rate_mps=0.02", "paths.data=d", "paths.reports=r",
              cwd=tmp_path)  # fmt: skip
    assert out.returncode == 2 and len(lines(out.stderr)) == 1, out.stderr
    assert "more than outputs.max_samples=200,000" in out.stderr


@pytest.mark.parametrize("integrator", ["fast", "reference"])
def test_a_runaway_run_fails_on_its_wall_clock_budget(tmp_path, cli, integrator):
    """A deployment of 800 orbits with the tether spinning fifty times an orbit takes millions of
    steps: with a budget of 0.05 s a run, it ends failed with the reason, not in a hang (failed for
    the environment: tests/pipeline/execution/test_transient.py shows it computed again)."""
    out = cli("+study=single", "deployment.rate_mps=0.02", "initial.roll_rate=50",
              f"integrator={integrator}", "outputs.trajectories=false", "runner.max_run_s=0.05",
              "paths.data=d", "paths.reports=r", cwd=tmp_path)  # fmt: skip
    assert out.returncode == 3, out.stderr
    row = table(tmp_path, "single").iloc[-1]
    assert row["status"] == "failed"
    assert "over the wall-clock budget of 0.05 s per run (runner.max_run_s)" in row["status_reason"]


def _garble_inside(path: Path) -> None:
    """Random bytes over the middle of ``path``, its footer untouched (as ``dd conv=notrunc``)."""
    data = bytearray(path.read_bytes())
    footer = int.from_bytes(data[-8:-4], "little")  # Parquet: ... footer, its length, PAR1
    pages = len(data) - 8 - footer
    start, stop = 4 + pages // 4, 4 + pages // 2
    data[start:stop] = np.random.default_rng(7).bytes(stop - start)
    path.write_bytes(bytes(data))


def test_a_table_or_journal_part_damaged_inside_is_found_and_rebuilt(tmp_path, cli):
    """Pages damaged behind a sound footer: the study table is written again from the
    journal, and a journal part so damaged is set aside and its runs computed again (both
    pass the footer's check, and would otherwise fail every later command, the part's as a
    disk error on the table). The numbers are the first command's."""
    args = ("+study=table1", "paths.data=d", "paths.reports=r")
    assert cli(*args, cwd=tmp_path).returncode == 0
    first = table(tmp_path, "table1")
    metrics = tmp_path / "d/table1/metrics.parquet"
    _garble_inside(metrics)
    pq.read_metadata(metrics)  # the footer still reads: only the pages are damaged
    out = cli(*args, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert any("is damaged" in ln and "written again" in ln for ln in lines(out.stderr))
    assert computed(out.stderr) == 0
    pd.testing.assert_frame_equal(table(tmp_path, "table1"), first)
    (part,) = (tmp_path / "d/table1/.journal").glob("part-*.parquet")
    _garble_inside(part)
    out = cli(*args, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert any("set aside a damaged part" in ln for ln in lines(out.stderr))
    assert computed(out.stderr) == len(first) and "Traceback" not in out.stderr
    columns = [c for c in first.columns if c != "compute_s"]
    pd.testing.assert_frame_equal(table(tmp_path, "table1")[columns], first[columns])


def test_a_truncated_extremum_recording_is_written_again(tmp_path, cli):
    """The extrema's recordings (written after the sweep) are checked whole, not only there."""
    args = ("+study=fig5", "study.sweep.deployment.rate_mps.step=2.0", "paths.data=d",
            "paths.reports=r")  # fmt: skip
    assert cli(*args, cwd=tmp_path).returncode == 0
    rrd = sorted((tmp_path / "d/fig5/runs").glob("*/recording.rrd"))[0]
    rrd.write_bytes(rrd.read_bytes()[:1000])
    assert cli(*args, cwd=tmp_path).returncode == 0
    from pipeline.sinks import SINKS

    assert SINKS["rerun"].is_complete(rrd)


@pytest.mark.parametrize("damage", ["a file in place of the study", "a directory as its lock"])
def test_an_unusable_study_directory_is_one_line(tmp_path, cli, damage):
    (tmp_path / "d").mkdir()
    if damage == "a file in place of the study":
        (tmp_path / "d/table1").write_text("not a directory")
    else:
        (tmp_path / "d/table1/.lock").mkdir(parents=True)
    out = cli("+study=table1", "paths.data=d", "paths.reports=r", cwd=tmp_path)
    assert out.returncode == 4, out.stderr
    (line,) = lines(out.stderr)[-1:]
    assert line.startswith("error: cannot ") and "table1" in line
    assert "Traceback" not in out.stderr


def test_replay_of_a_damaged_table_is_one_line(tmp_path, cli):
    args = ("+study=table1", "paths.data=d", "paths.reports=r")
    assert cli(*args, cwd=tmp_path).returncode == 0
    run_id = table(tmp_path, "table1")["run_id"].iloc[0]
    (tmp_path / "d/table1/metrics.parquet").write_bytes(b"garbage" * 100)
    out = subprocess.run(
        [sys.executable, "-m", "pipeline", "replay", run_id, "--print", "paths.data=d"],
        cwd=tmp_path, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert out.returncode == 4, out.stderr
    assert len(lines(out.stderr)) == 1 and out.stderr.startswith("error: "), out.stderr
    assert "damaged" in out.stderr
