"""The failpoint harness: the N-th I/O call of a command fails, for N spread over every site
where it writes (every N with ``--long``), and nothing is lost.

For each scenario of :data:`fault_harness.SCENARIOS` (a sweep with trajectories, dispersion,
sensitivity, a tiny optimize, ``report``, ``replay`` of a run not kept, ``replay`` of a
comparison; ``reproduce`` in test_reproduce_faults.py), the command runs with the N-th call
that writes under its directory (write, ftruncate, fsync, rename, mkdir, a file's creation,
chmod, removal: made by Python, pyarrow, the Rerun SDK or SQLite alike) failed with ENOSPC
(and every call after it: the disk stays full), EIO (once) or EACCES (and after), in turn. It
must end in one line with its documented exit status (4: storage; 3: only runs' files could not
be written, those runs retried), no traceback, no process left; then the same command,
undisturbed, must leave what an undisturbed run leaves: every metrics table row for row, every
report file byte for byte, every trajectory file whole, no temporary file.
"""

from __future__ import annotations

import shutil
from dataclasses import replace

import pytest
from fault_harness import Failpoint, case, every, failpoints, spread

pytestmark = pytest.mark.harness

#: Points per scenario in CI, spread over the distinct sites of its calls (a site: a kind of
#: call on a kind of file, e.g. the first write of a journal part).
CI_POINTS = {
    "sweep": 5,
    "dispersion": 2,
    "sensitivity": 2,
    "optimize": 3,
    "report": 3,
    "replay": 2,
    "replay-compare": 2,
}
#: The points the sweeps found failing (each fixed since), kept in CI by the path they fail
#: at (``match``: the N-th call on such a path), with what they did.
FOUND = {
    "lock-pid": ("sweep", Failpoint(1, "fail", "ENOSPC", True, ("write",), match="fig5/.lock")),
    # a traceback (issue item 11):
    "report-index": ("report", Failpoint(1, "fail", "EIO", False, ("write",), match="r/.index")),
    # the Rerun SDK's RuntimeError, a traceback:
    "sdk-scratch": ("replay", Failpoint(1, "fail", "EACCES", True, ("create",), match="rbl-")),
    # the recording served without its stamp:
    "stamp": ("replay", Failpoint(1, "fail", "EIO", False, ("write",), match=".written_by")),
    # the database set aside as damaged, its trials asked again:
    "sqlite-journal": (
        "optimize",
        Failpoint(1, "fail", "EACCES", False, ("remove",), match="optuna.db-journal"),
    ),
    # "invalid data in the commit, e.g. exceeding max length":
    "sqlite-wal": ("optimize", Failpoint(1, "fail", "ENOSPC", True, ("write",), match="db-wal")),
    # a traceback in the journal's compaction:
    "old-part": ("optimize", Failpoint(1, "fail", "EIO", False, ("remove",), match="l/part-")),
    # a traceback at the end of an optimization:
    "batch-table": (
        "optimize",
        Failpoint(1, "fail", "EACCES", False, ("remove",), match=".batch-metrics"),
    ),
}
#: With --long, every point, shared out over this many tests a scenario (pytest-xdist spreads
#: them over its workers).
LONG_SLOTS = 8


def pytest_generate_tests(metafunc):
    if "slot" not in metafunc.fixturenames:
        return
    long = metafunc.config.getoption("--long")
    params = [
        pytest.param(name, slot, slots, id=f"{name}-{slot + 1}of{slots}")
        for name, k in CI_POINTS.items()
        for slots in [LONG_SLOTS if long else k]
        for slot in range(slots)
    ]
    metafunc.parametrize(("scenario", "slot", "slots"), params)


def test_a_failed_io_call_is_one_line_and_the_next_command_loses_nothing(
    shim, references, tmp_path, request, scenario, slot, slots
):
    ref = references(scenario)
    calls = ref.outcome.calls
    long = request.config.getoption("--long")
    numbers = every(calls) if long else spread(calls, slots)
    points = failpoints(calls, numbers)[slot::slots]
    assert points or long, f"{scenario}: fewer sites than CI_POINTS asks ({len(numbers)})"
    problems = []
    for i, point in enumerate(points):
        problems += case(shim, ref, point, tmp_path / f"case{i}")
        shutil.rmtree(tmp_path / f"case{i}", ignore_errors=True)
    assert not problems, f"{len(points)} points:\n" + "\n".join(problems)


def test_a_failed_io_call_in_a_worker_fails_its_runs_for_the_environment_only(
    shim, references, tmp_path, request
):
    """The process pool's workers write the trajectory files: each worker fails its own N-th
    call (``scope="others"``); the runs are failed for the environment (exit 3), and the next
    command computes them again."""
    ref = references("sweep-pool")
    worker = max(ref.outcome.others.values(), key=len)  # the calls of the busiest worker
    long = request.config.getoption("--long")
    numbers = every(worker) if long else spread(worker, 1)
    points = [replace(p, scope="others") for p in failpoints(worker, numbers)]
    problems = []
    for i, point in enumerate(points):
        problems += case(shim, ref, point, tmp_path / f"case{i}")
        shutil.rmtree(tmp_path / f"case{i}", ignore_errors=True)
    assert not problems, f"{len(points)} points:\n" + "\n".join(problems)


@pytest.mark.parametrize("found", FOUND)
def test_a_failpoint_the_sweeps_found(shim, references, tmp_path, found):
    scenario, point = FOUND[found]
    problems = case(shim, references(scenario), point, tmp_path / "case")
    assert not problems, "\n".join(problems)
