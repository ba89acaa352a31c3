"""What the project reads back as already done vouches for itself: a run directory's
``.written_by`` names its run and each file's size and sha256, and is believed only for
those files of that run (the composition cache and the report's manifest have their own
tests: test_compose_cache.py, tests/pipeline/report/test_report_freshness.py).
"""

from __future__ import annotations

import json
import shutil

import pandas as pd

from pipeline.sinks import files_stamp, written_by

ARGS = ("+study=fig5", "study.sweep.deployment.rate_mps.step=2.0",
        "study.sweep.initial.roll_deg=[0]", "paths.data=d", "paths.reports=r")  # fmt: skip
FILES = ("trajectory.mcap", "recording.rrd")


def extrema_dirs(tmp_path):
    return sorted(p.parent for p in (tmp_path / "d/fig5/runs").glob("*/.written_by"))


def test_a_run_directory_holding_another_runs_files_is_written_again(tmp_path, cli):
    assert cli(*ARGS, cwd=tmp_path).returncode == 0
    first, second, *_ = extrema_dirs(tmp_path)
    stamp = files_stamp(("mcap", "rerun"), 20.0)  # fig5's sinks and outputs.sample_dt_s
    assert written_by(first) == written_by(second) == stamp
    original = (first / "trajectory.mcap").read_bytes()
    foreign = {name: (second / name).read_bytes() for name in FILES}
    for name in FILES:  # whole files, of the right sinks and sampling, of another run
        shutil.copy(second / name, first / name)
    assert written_by(first) is None
    assert cli(*ARGS, cwd=tmp_path).returncode == 0
    assert all((first / name).read_bytes() != foreign[name] for name in FILES)
    assert (first / "trajectory.mcap").read_bytes() == original  # this run's, written again
    assert written_by(first) == stamp


def test_a_stamp_is_believed_only_for_its_own_run_and_files(tmp_path, cli):
    assert cli(*ARGS, cwd=tmp_path).returncode == 0
    run_dir = extrema_dirs(tmp_path)[0]
    stamp = written_by(run_dir)
    assert stamp is not None
    record = json.loads((run_dir / ".written_by").read_text())
    assert record["run_id"] == run_dir.name and set(record) - {"run_id", "#format"} == set(FILES)
    renamed = run_dir.with_name("0" * 16)  # the directory under another run's id
    shutil.copytree(run_dir, renamed)
    assert written_by(renamed) is None
    data = bytearray((run_dir / "trajectory.mcap").read_bytes())
    data[len(data) // 2] ^= 0xFF  # the same size, one byte rotted
    (run_dir / "trajectory.mcap").write_bytes(bytes(data))
    assert written_by(run_dir) is None
    (run_dir / ".written_by").write_text(stamp + "\n")  # the former format: the stamp alone
    assert written_by(run_dir) is None
    shutil.rmtree(renamed)
    assert cli(*ARGS, cwd=tmp_path).returncode == 0
    assert written_by(run_dir) == stamp
    table = pd.read_parquet(tmp_path / "d/fig5/metrics.parquet")
    assert run_dir.name in set(table["run_id"])


GAINS = """
import json, warnings
import tetherlift as tl
warnings.simplefilter("always")
system = tl.TetherSystem(86_000, 23_100, 500, 10, 100)
gains = {}
for engine in tl.ENGINES:
    options = tl.ENGINES[engine].options_type()
    result = tl.simulate(system, tl.InitialOrbit(7516.0), tl.InitialAttitude(), tl.Uniform(15.0),
                         options)
    gains[engine] = result.apogee_gain_km
print(json.dumps(gains))
"""


def gains(cache) -> tuple[dict, str]:
    import os
    import subprocess
    import sys

    env = {**os.environ, "TETHERLIFT_CACHE": str(cache)}
    out = subprocess.run([sys.executable, "-c", GAINS], env=env, capture_output=True, text=True,
                         timeout=600)  # fmt: skip
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout), out.stderr


def test_a_damaged_compiled_integrator_is_compiled_again(tmp_path):
    """heyoka's disk cache checks that an entry is the one asked for (its whole key), not
    that its object code is whole: rotted object code failed to load, a traceback. It is
    compiled again (the cache cleared), with a warning, and the cache is whole after."""
    import sqlite3

    cache = tmp_path / "cache"
    fresh, _ = gains(cache)
    with sqlite3.connect(cache / "heyoka" / "cache.db") as db:  # the damage, injected for real
        rows = db.execute("SELECT hash, obj FROM cache").fetchall()
        for key, obj in rows:
            rotted = bytearray(obj)
            for i in range(min(2000, len(obj) // 4), len(obj) - 64, 997):
                rotted[i] ^= 0xFF
            db.execute("UPDATE cache SET obj = ? WHERE hash = ?", (bytes(rotted), key))
    assert rows
    again, stderr = gains(cache)
    assert again == fresh
    assert "an entry could not be loaded" in stderr and "compiled again" in stderr
    after, stderr = gains(cache)
    assert after == fresh and "could not be loaded" not in stderr
