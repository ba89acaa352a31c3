"""``runner.backend=dask`` on real clusters: a LocalCluster, a worker killed mid-sweep, and a
scheduler and workers started by hand on loopback. The Parquet must match the process
backend's bit for bit (except ``compute_s``, a timing)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from pipeline.__main__ import compose_plain
from pipeline.execute import execute_task
from pipeline.runner import make_executor
from pipeline.study import plan_study, plan_tasks, run_ids, run_plan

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
    """The reference engine (20-60 ms a run) and one run per task: after 5 results a worker
    busy with a task is SIGKILLed (its pid from the cluster, ``client.run(os.getpid)``; its
    nanny starts a new one). Every run still comes back exactly once: Dask reran its tasks."""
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
    from pipeline.config import ConfigError
    from pipeline.dask_backend import check_options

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
