"""``runner.backend=dask`` on real clusters: a LocalCluster, a worker killed mid-sweep, and a
scheduler and workers started by hand on loopback. The Parquet must match the process
backend's bit for bit (except ``compute_s``, a timing)."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pandas as pd
import pytest

from pipeline.app import compose_plain
from pipeline.execution.execute import execute_task
from pipeline.execution.runner import make_executor
from pipeline.execution.study import plan_study, plan_tasks, run_ids, run_plan

distributed = pytest.importorskip("distributed")

SWEEP = (
    "+study=fig5",
    "study.sweep.deployment.rate_mps=[6, 9, 12.5, 15, 18, 21]",
    "study.sweep.initial.roll_deg=[0, 10]",
    "outputs.trajectories=false",
)


def metrics(data_dir: Path, study: str = "fig5") -> pd.DataFrame:
    return pd.read_parquet(Path(data_dir) / study / "metrics.parquet").drop(columns="compute_s")


@pytest.fixture(scope="module")
def process_reference(tmp_path_factory) -> pd.DataFrame:
    data = tmp_path_factory.mktemp("process")
    plan = plan_study(compose_plain(*SWEEP, "runner.workers=2", f"paths.data={data}"))
    assert run_plan(plan)["released"] == 12
    return metrics(data)


def test_local_cluster_gives_the_process_backends_parquet(process_reference, tmp_path):
    cfg = compose_plain(*SWEEP, "runner=dask", "runner.workers=2", "runner.batch_size=1",
                        f"paths.data={tmp_path}")  # fmt: skip
    assert cfg["runner"] == {**cfg["runner"], "backend": "dask", "address": None, "retries": 3}
    plan = plan_study(cfg)
    process_plan = plan_study(compose_plain(*SWEEP, f"paths.data={tmp_path}"))
    assert run_ids(plan) == run_ids(process_plan)
    stats = run_plan(plan)
    assert stats["computed"] == 12 and stats["failed"] == 0
    pd.testing.assert_frame_equal(metrics(tmp_path), process_reference, check_exact=True)


@pytest.fixture
def cluster():
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0"
    ) as cluster, distributed.Client(cluster) as client:  # fmt: skip
        yield cluster, client


def test_a_worker_killed_mid_sweep_loses_no_run(cluster, tmp_path):
    """The reference engine (slow enough to be caught mid-task) and one run per task: after 5
    results a worker busy with a task is SIGKILLed (its pid from the cluster,
    ``client.run(os.getpid)``; its nanny starts a new one). Every run still comes
    back exactly once: Dask reran its tasks."""
    local, client = cluster
    pids = client.run(os.getpid)
    plan = plan_study(
        compose_plain(
            "+study=fig5",
            "integrator=reference",
            "study.sweep.deployment.rate_mps={start: 2, stop: 6, step: 0.125}",
            "study.sweep.initial.roll_deg=[0]",
            "outputs.trajectories=false",
            f"paths.data={tmp_path}",
        )
    )
    assert len(plan.keys) == 33
    runner = {"address": local.scheduler_address, "retries": 1, "batch_size": 1}
    executor = make_executor("dask", None, runner=runner)
    plan.batch_size = 1
    rows, killed = [], None
    try:
        assert executor.workers == 2
        for _, columns in executor.map_unordered(execute_task, plan_tasks(plan)):
            rows += [
                dict(zip(columns, v, strict=True)) for v in zip(*columns.values(), strict=True)
            ]
            if len(rows) == 5:
                busy = [w for w, keys in client.processing().items() if keys]
                assert busy, "a worker must be running a task when it is killed"
                killed = busy[0]
                os.kill(pids[killed], signal.SIGKILL)
    finally:
        executor.close()
    rerun = [
        t.key
        for t in local.scheduler.transition_log
        if t.start == "processing" and t.stimulus_id.startswith("handle-worker-cleanup")
    ]
    assert rerun, "the killed worker's running tasks were given to another worker"
    ids = [r["run_id"] for r in rows]
    assert sorted(ids) == sorted(run_ids(plan))  # all of them, each once
    assert {r["status"] for r in rows} == {"released"}
    deadline = time.monotonic() + 30
    while killed in client.scheduler_info()["workers"] and time.monotonic() < deadline:
        time.sleep(0.1)
    assert killed not in client.scheduler_info()["workers"]  # it really died


def test_shipped_trajectories_are_written_by_the_client(cluster, tmp_path):
    local, _ = cluster
    two = ("+study=fig3", "outputs.sample_dt_s=60")
    serial = plan_study(compose_plain(*two, "runner.backend=serial", f"paths.data={tmp_path}/s"))
    run_plan(serial)
    shipped = plan_study(compose_plain(
        *two, "runner=dask", f"runner.address={local.scheduler_address}",
        "runner.ship_trajectories=true", f"paths.data={tmp_path}/d",
    ))  # fmt: skip
    run_plan(shipped)
    pd.testing.assert_frame_equal(metrics(tmp_path / "d", "fig3"), metrics(tmp_path / "s", "fig3"))
    for run_id in run_ids(shipped):
        run_dir, reference = tmp_path / "d/fig3/runs" / run_id, tmp_path / "s/fig3/runs"
        mcap = (run_dir / "trajectory.mcap").read_bytes()
        assert mcap == (reference / run_id / "trajectory.mcap").read_bytes()
        assert (run_dir / "recording.rrd").stat().st_size > 0
    assert not list((tmp_path / "d").rglob("*.tmp"))


def _scheduler_address(scheduler: subprocess.Popen, scheduler_file: Path) -> str:
    """The address a ``dask scheduler`` writes to its scheduler file (within a minute)."""
    deadline = time.monotonic() + 60
    while not scheduler_file.is_file() and time.monotonic() < deadline:
        assert scheduler.poll() is None, "dask scheduler exited"
        time.sleep(0.1)
    return json.loads(scheduler_file.read_text())["address"]


def _dask(*args: str, cwd: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "dask", *args],
        cwd=cwd,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # its own process group: the nanny and its worker processes
    )


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def test_hand_started_scheduler_and_workers(process_reference, tmp_path, monkeypatch):
    """``dask scheduler`` and ``dask worker`` in subprocesses on 127.0.0.1, and the study run
    from the command line with ``runner=dask runner.address=tcp://127.0.0.1:PORT``. The workers
    run in another directory: trajectories still land under the client's ``paths.data``."""
    scheduler_file = tmp_path / "scheduler.json"
    (tmp_path / "elsewhere").mkdir()
    procs = []
    try:
        procs.append(_dask(
            "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
            "--dashboard-address", ":0", "--scheduler-file", str(scheduler_file),
            "--idle-timeout", "300", cwd=tmp_path,
        ))  # fmt: skip
        address = _scheduler_address(procs[0], scheduler_file)
        assert address.startswith("tcp://127.0.0.1:")
        procs.append(_dask(
            "worker", address, "--nworkers", "2", "--nthreads", "1", "--no-dashboard",
            "--local-directory", str(tmp_path / "workers"), "--death-timeout", "60",
            cwd=tmp_path / "elsewhere",
        ))  # fmt: skip
        out = subprocess.run(
            [sys.executable, "-m", "pipeline", *SWEEP, "runner=dask", f"runner.address={address}",
             "runner.workers=2", "paths.data=d", "paths.reports=r"],
            cwd=tmp_path, capture_output=True, text=True, timeout=180,
        )  # fmt: skip
        assert out.returncode == 0, out.stderr
        assert f"dask: {address}, 2 worker thread(s)" in out.stderr
        pd.testing.assert_frame_equal(metrics(tmp_path / "d"), process_reference, check_exact=True)
        monkeypatch.chdir(tmp_path)  # paths.data=d is relative to the client's directory
        cfg = compose_plain("+study=fig3", "runner=dask", f"runner.address={address}",
                            "outputs.sample_dt_s=60", "paths.data=d")  # fmt: skip
        assert run_plan(plan_study(cfg))["computed"] == 2
        assert len(list((tmp_path / "d/fig3/runs").glob("*/trajectory.mcap"))) == 2
        assert not (tmp_path / "elsewhere/d").exists()
    finally:
        for proc in reversed(procs):
            _stop(proc)


@pytest.mark.parametrize(
    ("runner", "message"),
    [
        ({"retries": -1}, r"runner\.retries must be an integer >= 0, got -1"),
        ({"dashboard": "yes"}, r"runner\.dashboard must be true or false, got 'yes'"),
        ({"address": ""}, r"runner\.address must be a scheduler address or null"),
        ({"ship_trajectories": 1}, r"runner\.ship_trajectories must be true or false"),
    ],
)
def test_bad_dask_options_are_refused(runner, message):
    from pipeline.config.schema import ConfigError
    from pipeline.execution.dask_backend import check_options

    check_options({"backend": "dask", "address": "tcp://127.0.0.1:8786", "retries": 0})
    with pytest.raises(ConfigError, match=message):
        check_options(runner)
    with pytest.raises(ConfigError, match=message):
        make_executor("dask", 1, runner={"backend": "dask", **runner})  # before any cluster


def _certificates(directory: Path) -> dict[str, str]:
    """A CA and a certificate it signs for 127.0.0.1 (openssl), for scheduler, workers and the
    client alike."""

    def openssl(*args: str) -> None:
        subprocess.run(["openssl", *args], cwd=directory, check=True, capture_output=True)

    openssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1", "-subj", "/CN=test-ca",
            "-keyout", "ca.key", "-out", "ca.pem")  # fmt: skip
    openssl("req", "-newkey", "rsa:2048", "-nodes", "-subj", "/CN=127.0.0.1",
            "-keyout", "node.key", "-out", "node.csr")  # fmt: skip
    (directory / "san.ext").write_text("subjectAltName=IP:127.0.0.1\n")
    openssl("x509", "-req", "-in", "node.csr", "-CA", "ca.pem", "-CAkey", "ca.key",
            "-CAcreateserial", "-days", "1", "-extfile", "san.ext", "-out", "node.pem")  # fmt: skip
    names = {"ca_file": "ca.pem", "cert_file": "node.pem", "key_file": "node.key"}
    return {key: str(directory / name) for key, name in names.items()}


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs openssl to make certificates")
def test_a_tls_scheduler_runs_a_study_and_refuses_plain_tcp(process_reference, tmp_path):
    """``runner.security`` with a CA, certificate and key: the study runs on a scheduler and
    workers that speak only TLS; a client without the certificates gets nothing."""
    certs = _certificates(tmp_path)
    tls = ["--tls-ca-file", certs["ca_file"], "--tls-cert", certs["cert_file"],
           "--tls-key", certs["key_file"]]  # fmt: skip
    scheduler_file = tmp_path / "scheduler.json"
    procs = []
    try:
        procs.append(_dask(
            "scheduler", "--protocol", "tls", "--host", "127.0.0.1", "--port", "0",
            "--no-dashboard", "--dashboard-address", ":0", "--scheduler-file",
            str(scheduler_file), *tls, cwd=tmp_path,
        ))  # fmt: skip
        address = _scheduler_address(procs[0], scheduler_file)
        assert address.startswith("tls://127.0.0.1:")
        procs.append(_dask("worker", address, "--nworkers", "2", "--nthreads", "1",
                           "--no-dashboard", *tls, cwd=tmp_path))  # fmt: skip
        security = "{" + ", ".join(f"{k}: {v}" for k, v in certs.items()) + "}"
        out = subprocess.run(
            [sys.executable, "-m", "pipeline", *SWEEP, "runner=dask", f"runner.address={address}",
             f"runner.security={security}", "runner.workers=2", "paths.data=d",
             "paths.reports=r"],
            cwd=tmp_path, capture_output=True, text=True, timeout=180,
        )  # fmt: skip
        assert out.returncode == 0, out.stderr
        pd.testing.assert_frame_equal(metrics(tmp_path / "d"), process_reference, check_exact=True)
        plain = subprocess.run(
            [sys.executable, "-m", "pipeline", *SWEEP, "runner=dask",
             f"runner.address={address.replace('tls://', 'tcp://')}", "paths.data=e",
             "paths.reports=r"],
            cwd=tmp_path, capture_output=True, text=True, timeout=180,
        )  # fmt: skip
        assert plain.returncode == 2 and "no Dask scheduler answered" in plain.stderr
    finally:
        for proc in reversed(procs):
            _stop(proc)


def test_shipped_files_replace_those_of_a_sink_dropped_since(cluster, tmp_path):
    """Shipped to the client, a run's files are all its stamp describes: an older command's
    ``trajectory.mcap`` in the client's run directory goes when only Rerun is kept now."""
    local, _ = cluster
    plan = plan_study(compose_plain(
        "+study=fig3", "outputs.sample_dt_s=60", "outputs.sinks=[rerun]", "runner=dask",
        f"runner.address={local.scheduler_address}", "runner.ship_trajectories=true",
        f"paths.data={tmp_path}/d",
    ))  # fmt: skip
    stale = [tmp_path / "d/fig3/runs" / run_id / "trajectory.mcap" for run_id in run_ids(plan)]
    for path in stale:
        path.parent.mkdir(parents=True)
        path.write_bytes(b"an older command's")
    run_plan(plan)
    assert not any(path.exists() for path in stale)
    assert all((path.parent / "recording.rrd").stat().st_size > 0 for path in stale)


# --- a worker that stops -----------------------------------------------------------------


def stop_in_task(marker: str, task):
    """:func:`execute_task`; but the first task to create ``marker`` (writing its pid there)
    stops its worker process first (SIGSTOP, by itself, holding the task): once in the whole
    cluster."""
    try:
        fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        pass
    else:
        os.write(fd, str(os.getpid()).encode())
        os.close(fd)
        os.kill(os.getpid(), signal.SIGSTOP)
    return execute_task(task)


def stopped(pid: int) -> bool:
    """Whether process ``pid`` is stopped (``T`` in /proc)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] == "T"
    except OSError:
        return False


def _stalled_sweep(cluster, tmp_path, retries: int, how: str) -> tuple[list[dict], list[str]]:
    """A 12-run sweep (one run a task, reference engine, ``runner.max_run_s=5``: a task's
    budget is 10 s) on two workers, one of which stops: ``in_task``, in a task
    (:func:`stop_in_task`), finishing nothing; ``holding_results``, stopped by this test
    after the first result, while it holds results the client has not fetched yet. The rows
    and the plan's run ids; the stopped worker is let go (SIGCONT) at the end."""
    import functools

    local, client = cluster
    plan = plan_study(compose_plain(
        "+study=fig5", "integrator=reference", "study.sweep.deployment.rate_mps=[6, 9, 12.5]",
        "study.sweep.initial.roll_deg=[0, 5, 10, 15]", "outputs.trajectories=false",
        "runner.max_run_s=5", f"paths.data={tmp_path}",
    ))  # fmt: skip
    plan.batch_size = 1
    # Each worker runs one of the runs first: its first task takes no longer than the others.
    client.run(execute_task, plan_tasks(plan)[0])
    pids = client.run(os.getpid)
    marker = tmp_path / "stopped.pid"
    fn = functools.partial(stop_in_task, str(marker)) if how == "in_task" else execute_task
    if how == "in_task":
        fn.given_up = execute_task.given_up
    executor = make_executor(
        "dask", None, runner={"address": local.scheduler_address, "retries": retries}
    )
    rows: list[dict] = []

    def sweep() -> None:
        for number, (_, columns) in enumerate(executor.map_unordered(fn, plan_tasks(plan))):
            rows.extend(dict(zip(columns, v, strict=True))
                        for v in zip(*columns.values(), strict=True))  # fmt: skip
            if how == "holding_results" and number == 0:
                time.sleep(1.0)  # the workers finish what they hold; nothing is fetched
                holding = [w for w, keys in client.has_what().items() if keys]
                assert holding, "no worker holds a result not fetched yet"
                marker.write_text(str(pids[holding[0]]))
                os.kill(pids[holding[0]], signal.SIGSTOP)

    sweeping = threading.Thread(target=sweep, daemon=True)
    try:
        sweeping.start()
        sweeping.join(timeout=120)
        assert not sweeping.is_alive(), "the sweep is waiting for the stopped worker"
        assert stopped(int(marker.read_text()))  # still stopped: the sweep finished without it
    finally:
        if marker.exists():
            os.kill(int(marker.read_text()), signal.SIGCONT)
        sweeping.join(timeout=60)
        executor.close()
    return rows, run_ids(plan)


@pytest.mark.parametrize(
    ("how", "said"),
    [("in_task", "has finished nothing for"), ("holding_results", "did not hand over a result")],
)
def test_a_stopped_worker_s_tasks_are_given_to_another(cluster, tmp_path, caplog, monkeypatch,
                                                       how, said):  # fmt: skip
    """One of two workers stops (SIGSTOP), holding a task or results not fetched yet: a
    sweep must not wait for it forever. After a task's budget its tasks are
    cancelled and run by the other worker, which gets every later task: every run comes back
    once, released. (The workers' start-up allowance is 0 here: they ran a run beforehand.)"""
    monkeypatch.setattr("pipeline.execution.dask_backend.STARTUP_S", 0.0)
    rows, ids = _stalled_sweep(cluster, tmp_path, retries=3, how=how)
    assert sorted(r["run_id"] for r in rows) == sorted(ids)
    assert {r["status"] for r in rows} == {"released"}
    assert re.search(f"{said}.*stopped or hung; its [0-9]+ task.s. go to other workers",
                     caplog.text), caplog.text  # fmt: skip


def test_a_stopped_worker_s_task_fails_as_transient_when_out_of_retries(
    cluster, tmp_path, monkeypatch
):
    """``runner.retries=0``: the stopped worker's tasks are given up: their runs come back
    failed and transient (not the runs' results: never served from the cache, computed again
    by the next command), every other run released."""
    monkeypatch.setattr("pipeline.execution.dask_backend.STARTUP_S", 0.0)
    rows, ids = _stalled_sweep(cluster, tmp_path, retries=0, how="in_task")
    assert sorted(r["run_id"] for r in rows) == sorted(ids)
    given = [r for r in rows if r["status"] != "released"]
    assert given  # the task it stopped in, and any queued behind it
    for row in given:
        assert row["status"] == "failed" and row["transient"], row
        assert row["status_reason"].startswith("environment: worker tcp://"), row
        assert "stopped or hung" in row["status_reason"], row


@pytest.mark.parametrize("content", [None, "", "{not json", '{"type": "Scheduler"}'])
def test_a_scheduler_file_not_there_is_waited_for_then_one_line(tmp_path, content):
    """``runner.address`` naming a scheduler file that is missing, empty, not JSON or without
    an address: waited for (said once), then one line naming the file and what was found,
    exit 2 (the address given names no scheduler: input to correct), and no traceback."""
    path = tmp_path / "scheduler.json"
    if content is not None:
        path.write_text(content)
    out = subprocess.run(
        [sys.executable, "-m", "pipeline", *SWEEP, "runner=dask", f"runner.address={path}",
         "runner.connect_timeout_s=2", "paths.data=d", "paths.reports=r"],
        cwd=tmp_path, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    found = {None: "the file is missing", "": "the file is empty", "{not json": "the file is "
             "not JSON", '{"type": "Scheduler"}': 'the file has no "address"'}[content]  # fmt: skip
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert lines[-1] == (f"error: runner.address={path}: no scheduler address after 2 s "
                         f"(runner.connect_timeout_s): {found}")  # fmt: skip
    assert sum("waiting up to" in line for line in lines) == 1
    assert "Traceback" not in out.stderr
    assert not (tmp_path / "d/fig5/metrics.parquet").exists()


def test_a_port_with_no_scheduler_is_waited_for_then_one_line(tmp_path):
    """A scheduler address where nothing listens: the same bounded wait, said once, then one
    line, exit 2."""
    import socket

    with socket.socket() as sock:  # a free port, closed again: nothing listens there
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    out = subprocess.run(
        [sys.executable, "-m", "pipeline", *SWEEP, "runner=dask",
         f"runner.address=tcp://127.0.0.1:{port}", "runner.connect_timeout_s=2",
         "paths.data=d", "paths.reports=r"],
        cwd=tmp_path, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert lines[-1] == (f"error: runner.address=tcp://127.0.0.1:{port}: no Dask scheduler "
                         "answered at tcp://127.0.0.1:{port} within 2 s "
                         "(runner.connect_timeout_s)").replace("{port}", str(port))  # fmt: skip
    assert sum("waiting up to" in line for line in lines) == 1


def test_a_scheduler_file_written_late_is_waited_for(process_reference, tmp_path):
    """The client started before the scheduler: ``runner.address`` names a scheduler file cut
    short (no address in it yet); once the command says it waits, a ``dask scheduler`` and
    workers are started and the file written whole: the command connects and runs the sweep,
    having said once that it waited."""
    path = tmp_path / "scheduler.json"
    path.write_text('{"type": "Sch')
    procs = []
    command = subprocess.Popen(
        [sys.executable, "-m", "pipeline", *SWEEP, "runner=dask", f"runner.address={path}",
         "runner.workers=2", "paths.data=d", "paths.reports=r"],
        cwd=tmp_path, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )  # fmt: skip
    try:
        said = []
        for line in command.stderr:
            said.append(line)
            if "waiting up to" in line:
                break
        assert said and f"waiting up to 60 s for the scheduler file {path}" in said[-1], said
        procs.append(_dask(
            "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
            "--dashboard-address", ":0", "--scheduler-file", str(tmp_path / "real.json"),
            "--idle-timeout", "300", cwd=tmp_path,
        ))  # fmt: skip
        address = _scheduler_address(procs[0], tmp_path / "real.json")
        procs.append(_dask("worker", address, "--nworkers", "2", "--nthreads", "1",
                           "--no-dashboard", cwd=tmp_path))  # fmt: skip
        path.write_text((tmp_path / "real.json").read_text())
        _, rest = command.communicate(timeout=180)
        assert command.returncode == 0, "".join(said) + rest
        assert "".join([*said, rest]).count("waiting up to") == 1
        pd.testing.assert_frame_equal(metrics(tmp_path / "d"), process_reference, check_exact=True)
    finally:
        if command.poll() is None:
            command.kill()
            command.communicate()
        for proc in reversed(procs):
            _stop(proc)
