"""The kill-point harness: a command SIGKILLed at its N-th I/O call, for N spread over every
site where it writes (every N with ``--long``), then run again: the result is the undisturbed
one, and no process of the killed command is left.

The kill lands just before the call (a write, a rename, an fsync, a removal, ...), in the
command's own process: the state on disk is what a power-free crash there leaves (the page
cache survives). Each scenario of :data:`fault_harness.SCENARIOS` (``reproduce``: in
test_reproduce_faults.py); with the process pool, the killed command's workers must end by
themselves (``fault_harness.run`` waits 20 s for every process of its session).
"""

from __future__ import annotations

import shutil

import pytest
from fault_harness import Failpoint, case, every, killpoints, spread

pytestmark = pytest.mark.harness

#: Kill points per scenario in CI, spread over the distinct sites of its calls.
CI_POINTS = {
    "sweep": 2,
    "sweep-pool": 2,
    "dispersion": 1,
    "sensitivity": 1,
    "optimize": 2,
    "report": 1,
    "replay": 1,
    "replay-compare": 1,
}
#: The kill points the sweeps found failing (each fixed since), by the path they kill at:
#: each left a temporary file that no later command removed.
FOUND = {
    "report-figure": ("sweep", Failpoint(1, "kill", kinds=("write",), match="r/.fig5.png")),
    "replayed-recording": ("replay", Failpoint(1, "kill", kinds=("write",), match=".rrd.")),
    "comparison": ("replay-compare", Failpoint(1, "kill", kinds=("write",), match="comparisons/")),
}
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


def test_a_kill_at_an_io_call_leaves_no_process_and_the_next_command_loses_nothing(
    shim, references, tmp_path, request, scenario, slot, slots
):
    ref = references(scenario)
    calls = ref.outcome.calls
    long = request.config.getoption("--long")
    numbers = every(calls) if long else spread(calls, slots)
    points = killpoints(numbers)[slot::slots]
    assert points or long, f"{scenario}: fewer sites than CI_POINTS asks ({len(numbers)})"
    problems = []
    for i, point in enumerate(points):
        problems += case(shim, ref, point, tmp_path / f"case{i}")
        shutil.rmtree(tmp_path / f"case{i}", ignore_errors=True)
    assert not problems, f"{len(points)} points:\n" + "\n".join(problems)


@pytest.mark.parametrize("found", FOUND)
def test_a_killpoint_the_sweeps_found(shim, references, tmp_path, found):
    scenario, point = FOUND[found]
    problems = case(shim, references(scenario), point, tmp_path / "case")
    assert not problems, "\n".join(problems)
