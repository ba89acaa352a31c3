"""Only results are cached; circumstances are not.

A run over its wall-clock budget, a run that meets a MemoryError, a task whose worker process
dies every time it runs it, an interrupt inside a run: each injected for real. None is served
as the run's result: recorded with its cause (``transient``), computed again by the next
command. And the wall-clock budget is per thread (a context variable).
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import threading
import time

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from plugin_dist import install

import tetherlift as tl
from tetherlift.engines.base import OutOfWallTime, wall_budget


def journal_rows(tmp_path, study="single") -> list[dict]:
    parts = sorted((tmp_path / "d" / study / ".journal").glob("part-*.parquet"))
    if not parts:
        return []
    columns = ["run_id", "status", "status_reason", "transient"]
    return pa.concat_tables(pq.read_table(p, columns=columns) for p in parts).to_pylist()


def computed(stderr: str) -> int:
    return int(re.search(r" runs? \((\d+) computed", stderr).group(1))


SLOW = ("+study=single", "integrator=reference", "deployment.rate_mps=0.2",
        "outputs.trajectories=false", "paths.data=d", "paths.reports=r")  # fmt: skip


def test_a_run_over_its_wall_clock_budget_is_computed_again(tmp_path, cli):
    """``runner.max_run_s`` too small for the machine fails the run; run again
    with the default budget, the run is computed (the cached failure was served)."""
    late = cli(*SLOW, "runner.max_run_s=0.05", cwd=tmp_path)
    assert late.returncode == 3, late.stderr
    assert "over the wall-clock budget of 0.05 s" in late.stdout
    assert "the next command computes it again" in late.stdout
    (row,) = journal_rows(tmp_path)
    assert row["transient"] and row["status_reason"].startswith("environment: OutOfWallTime")
    again = cli(*SLOW, cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    assert computed(again.stderr) == 1 and "released" in again.stdout
    assert computed(cli(*SLOW, cwd=tmp_path).stderr) == 0  # a result: cached from then on


SLOW_RUN = (tl.TetherSystem(86_000, 23_100, 500, 10, 100), tl.InitialOrbit(7516.0),
            tl.InitialAttitude(), tl.Uniform(0.002), tl.SimulatedRelease())  # fmt: skip
FAST_RUN = (*SLOW_RUN[:3], tl.Uniform(15.0), SLOW_RUN[4])


@pytest.mark.parametrize("engine", list(tl.ENGINES))
def test_every_engine_raises_on_its_wall_clock_budget(engine):
    """No engine returns a failed result for the wall clock: it raises OutOfWallTime."""
    options = tl.ENGINES[engine].options_type()
    with wall_budget(0.01), pytest.raises(OutOfWallTime, match=r"wall-clock budget of 0\.01 s"):
        tl.ENGINES[engine].simulate(*SLOW_RUN[:4], SLOW_RUN[4], options)


def test_the_batched_engine_keeps_the_results_of_runs_within_their_budget():
    engine = tl.ENGINES["heyoka_batch"]
    options = engine.options_type()
    with wall_budget(0.2), pytest.raises(OutOfWallTime) as raised:
        engine.simulate_batch([FAST_RUN, SLOW_RUN, FAST_RUN], options)
    fast, slow, again = raised.value.results
    assert slow is None and fast.released and again.released
    alone = engine.simulate(*FAST_RUN[:4], FAST_RUN[4], options)
    assert fast.metrics() == alone.metrics()


def test_the_wall_clock_budget_is_each_threads_own():
    """Two threads of one process (a Dask worker's): one with a budget, one without. With a
    global, the second's ``None`` lifted the first's budget (or the first's imposed its own)."""
    options = tl.ScipyOptions()
    system, orbit, attitude, _, release = SLOW_RUN
    scheme = tl.Uniform(0.2)  # about 30,000 right-hand sides: the clock is read
    outcome: dict[str, object] = {}
    both = threading.Barrier(2)

    def run(name: str, budget: float | None) -> None:
        with wall_budget(budget):
            both.wait()
            try:
                outcome[name] = tl.simulate(system, orbit, attitude, scheme, options,
                                            release=release).status  # fmt: skip
            except OutOfWallTime:
                outcome[name] = "late"

    threads = [threading.Thread(target=run, args=("limited", 0.01)),
               threading.Thread(target=run, args=("free", None))]  # fmt: skip
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(300)
    assert outcome == {"limited": "late", "free": "released"}


MEMORY = """
import dataclasses, json, resource, sys
from pipeline.app import compose_plain
from pipeline.execution.execute import execute_task
from pipeline.execution.study import plan_study, plan_tasks

cfg = compose_plain("+study=single", "integrator.engine=heyoka", "paths.data=" + sys.argv[1],
                    "paths.reports=" + sys.argv[1] + "/r")
(task,) = plan_tasks(plan_study(cfg))
execute_task(task)  # warm: the integrators compiled, the modules imported
size = int(open("/proc/self/statm").read().split()[0]) * resource.getpagesize()
resource.setrlimit(resource.RLIMIT_AS, (size + (64 << 20), resource.RLIM_INFINITY))
# A trajectory sampled every millisecond: 10^7 samples, far beyond the 64 MB left.
_, columns = execute_task(dataclasses.replace(task, sample_dt_s=1e-3))
print(json.dumps({k: columns[k] for k in ("status", "status_reason", "transient", "files")}))
"""


def test_a_memory_error_in_a_run_is_transient(tmp_path):
    """A run that meets a real MemoryError (an address-space limit) is recorded as such and
    marked transient: memory is a circumstance of the worker, not a result of the run."""
    out = subprocess.run([sys.executable, "-c", MEMORY, str(tmp_path)], capture_output=True,
                         text=True, timeout=300)  # fmt: skip
    assert out.returncode == 0, out.stderr
    columns = json.loads(out.stdout.splitlines()[-1])
    assert columns["status"] == ["failed"] and columns["transient"] == [True]
    assert columns["status_reason"][0].startswith("environment: MemoryError")
    assert columns["files"] == [None]


KILLER = '''
"""A scheme whose runs kill the worker process computing them while a flag file exists."""
import multiprocessing, os, signal
from dataclasses import dataclass
from typing import ClassVar

import tetherlift as tl


@dataclass(frozen=True)
class Killer(tl.Uniform):
    name: ClassVar[str] = "killer"

    def segments(self, span):
        flag = os.environ.get("TL_KILLER_FLAG", "")
        if os.path.exists(flag) and multiprocessing.parent_process() is not None:
            os.kill(os.getpid(), signal.SIGKILL)  # as the kernel's OOM killer does
        return super().segments(span)
'''


def test_a_task_whose_worker_dies_every_time_is_given_up_and_computed_again(tmp_path, cli):
    """The pool gives a task up after its worker died three times running it: its runs are
    failed for the environment, transient; once the cause is gone, the next command computes
    them (not tried forever)."""
    flag = tmp_path / "kill"
    flag.write_text("")
    env = install(tmp_path / "site", "tetherlift-killer", {"tl_killer.py": textwrap.dedent(KILLER)},
                  {"tetherlift.schemes": {"killer": "tl_killer:Killer"}})  # fmt: skip
    env["TL_KILLER_FLAG"] = str(flag)
    args = (
        "+study=single",
        "deployment.scheme=killer",
        "deployment.rate_mps=15",
        "outputs.trajectories=false",
        "runner.workers=1",
        "paths.data=d",
        "paths.reports=r",
    )
    out = cli(*args, cwd=tmp_path, env=env, timeout=300)
    assert out.returncode == 3, out.stderr
    assert out.stderr.count("a worker process died; restarting the pool") == 3
    (row,) = journal_rows(tmp_path)
    assert row["transient"] and "the worker process died 3 times" in row["status_reason"]
    flag.unlink()
    again = cli(*args, cwd=tmp_path, env=env, timeout=300)
    assert again.returncode == 0, again.stderr
    assert computed(again.stderr) == 1 and "released" in again.stdout


def test_an_interrupt_inside_a_run_is_no_result(tmp_path):
    """``runner.backend=serial``: the run computes in the command's own process, where
    SIGINT raises inside the engine. It is not the run's failure (cached as such, it would be
    served); it is the command's interruption: exit 130,
    nothing journaled, the run computed by the next command."""
    args = ("+study=single", "integrator=reference", "deployment.rate_mps=0.05",
            "outputs.trajectories=false", "runner.backend=serial", "paths.data=d",
            "paths.reports=r")  # fmt: skip
    proc = subprocess.Popen([sys.executable, "-m", "pipeline", *args], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})  # fmt: skip
    seen = ""
    while "0 journaled" not in seen:  # the run has started
        line = proc.stderr.readline()
        assert line, seen
        seen += line
    time.sleep(1.0)  # inside the run (about 3 s of integration)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, seen + stderr
    assert not any(r["status"] == "failed" for r in journal_rows(tmp_path)), journal_rows(tmp_path)
    again = subprocess.run([sys.executable, "-m", "pipeline", *args], cwd=tmp_path,
                           capture_output=True, text=True, timeout=300)  # fmt: skip
    assert again.returncode == 0, again.stderr
    assert computed(again.stderr) == 1
    row = pd.read_parquet(tmp_path / "d/single/metrics.parquet").iloc[0]
    assert row["status"] == "released"
