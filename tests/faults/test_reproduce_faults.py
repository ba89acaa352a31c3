"""``reproduce`` under the harnesses: a full disk early, a kill midway, an I/O error in the
report, then the command undisturbed; the report is the committed one, byte for byte.

``reproduce`` runs every paper study as configured (its data take a minute to compute, and a
cached ``reproduce`` some 15 s), so instead of a sweep over N from an undisturbed run, one
data directory is disturbed three times in a row at points chosen by path (the shim's
``FAILPOINT_MATCH``), each command resuming what the previous one left, and the fourth,
undisturbed, must give what the repository commits in ``reports/`` (what an undisturbed
``reproduce`` writes: the project's own contract). With ``--long``, more points.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from fault_harness import Failpoint, Scenario, check_ending, run, snapshot

pytestmark = pytest.mark.harness

REPO = Path(__file__).resolve().parents[2]
ARGS = ("reproduce", "runner.backend=serial", "paths.data=data", "paths.reports=r")
SCENARIO = Scenario("reproduce", ARGS, statuses=(3, 4))

#: In order: the first write of Fig. 4's journal fails, the disk stays full (Fig. 3 is done);
#: a kill at the sensitivity study's first journal write (the studies before it are done); an
#: I/O error at the report's fifth call.
POINTS = (
    Failpoint(1, "fail", "ENOSPC", persist=True, match="/fig4/.journal/"),
    Failpoint(1, "kill", match="/sensitivity/.journal/"),
    Failpoint(5, "fail", "EIO", match="/r/."),
)
LONG_POINTS = (
    Failpoint(1, "fail", "EACCES", persist=True, match="/fig3/runs/"),
    Failpoint(1, "kill", match="/fig5/.journal/"),
    Failpoint(3, "fail", "ENOSPC", persist=True, match="/dispersion/"),
    Failpoint(1, "kill", match="/optimize/optuna.db"),
    Failpoint(1, "fail", "EIO", match="/elliptic/metrics"),
    Failpoint(2, "kill", match="/r/."),
    Failpoint(40, "fail", "ENOSPC", persist=True, match="/r/."),
)


def test_reproduce_disturbed_again_and_again_ends_with_the_committed_report(
    shim, tmp_path, request
):
    points = (*POINTS, *LONG_POINTS) if request.config.getoption("--long") else POINTS
    for point in points:
        disturbed = run(shim, ARGS, tmp_path, failpoint=point, timeout=600)
        assert disturbed.hits, f"{point}: not reached; {disturbed.describe()}"
        problems = check_ending(disturbed, SCENARIO, point.errno if point.mode == "fail" else None)
        assert not problems and disturbed.returncode != 0, (point, problems, disturbed.describe())
    final = run(None, ARGS, tmp_path, timeout=600)
    assert final.returncode == 0 and "Traceback" not in final.stderr, final.describe()
    ours, committed = snapshot(tmp_path / "r"), snapshot(REPO / "reports")
    # Every number, table and text byte for byte; a figure's bytes also depend on how this
    # machine's fonts are set up (the order matplotlib emits a formula's glyphs), so a figure
    # is compared by being there, drawn from the same numbers.
    drawn = (".png", ".svg")
    assert sorted(ours.files) == sorted(committed.files)
    found = [d for d in ours.differences(committed) if not d.endswith(drawn)]
    assert not found, found
    data = snapshot(tmp_path / "data")
    assert not data.temps and not data.incomplete, (data.temps, data.incomplete)
