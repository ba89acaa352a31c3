"""The Rerun sink, read back with the Rerun SDK, and ``pipeline.replay``."""

from __future__ import annotations

import dataclasses
import math
import os
import sys

import numpy as np
import pytest
import rerun as rr

import tetherlift as tl
from pipeline import replay as replay_module
from pipeline.replay import replay
from pipeline.sinks import SINKS, rerun_compat, rerun_sink
from pipeline.sinks.mcap import write_mcap_file
from pipeline.sinks.rerun_sink import write_rrd_file

SERIES = [rerun_sink.ATTITUDE_PATH, rerun_sink.LENGTH_PATH, rerun_sink.PITCH_RATE_PATH]
MOVING = [rerun_sink.ORBITER_PATH, rerun_sink.PAYLOAD_PATH, rerun_sink.TETHER_PATH]


def _simulate(system, orbit, rate_mps):
    return tl.simulate(
        system, orbit, tl.InitialAttitude(roll_deg=30), tl.Uniform(rate_mps), sample_dt_s=10.0
    )


@pytest.fixture(scope="module")
def run(circular_system, circular_orbit) -> tl.RunResult:
    result = _simulate(circular_system, circular_orbit, 15.0)
    assert result.status == tl.RELEASED
    return result


@pytest.fixture(scope="module")
def rrd_path(run, circular_system, tmp_path_factory):
    path = tmp_path_factory.mktemp("rrd") / "recording.rrd"
    write_rrd_file(path, run, circular_system, run_id="run-15", max_scene_frames=200)
    return path


@pytest.fixture(scope="module")
def chunks(rrd_path):
    return rr.chunk.RrdReader(rrd_path).stream().to_chunks()


def _temporal(chunks, entity):
    """Rows of ``entity`` on ``sim_time``, sorted by time, as one pydict."""
    batches = [
        c.to_record_batch()
        for c in chunks
        if c.entity_path == entity and not c.is_static and "sim_time" in c.timeline_names
    ]
    rows = [row for b in batches for row in b.to_pylist()]
    return sorted(rows, key=lambda row: row["sim_time"])


def _seconds(rows):
    return np.array([row["sim_time"].total_seconds() for row in rows])


def test_recording_identity_and_blueprint(rrd_path):
    reader = rr.chunk.RrdReader(rrd_path)
    (recording,) = reader.recordings()
    assert recording.application_id == "tetherlift"
    assert recording.recording_id == "run-15"
    assert len(reader.blueprints()) == 1
    summary = reader.store(store=reader.blueprints()[0]).summary()
    assert "ViewBlueprint:class_identifier" in summary
    assert "EyeControls3D:tracking_entity" in summary


def test_entities(chunks):
    entities = {c.entity_path for c in chunks}
    expected = {
        rerun_sink.EARTH_PATH,
        rerun_sink.TRACK_PATH,
        rerun_sink.RELEASE_ORBIT_PATH,
        *SERIES,
        *MOVING,
    }
    assert expected <= entities
    static = {c.entity_path for c in chunks if c.is_static}
    assert {rerun_sink.EARTH_PATH, rerun_sink.TRACK_PATH} <= static


def test_series_have_one_row_per_sample(chunks, run):
    t = run.trajectory.t_s
    for entity in SERIES:
        rows = _temporal(chunks, entity)
        assert len(rows) == t.size, entity
        np.testing.assert_allclose(_seconds(rows), t, atol=1e-9)


def test_scalars_round_trip(chunks, run):
    tr = run.trajectory
    length = [row["Scalars:scalars"] for row in _temporal(chunks, rerun_sink.LENGTH_PATH)]
    np.testing.assert_array_equal(np.ravel(length), tr.length_km)
    rate = [row["Scalars:scalars"] for row in _temporal(chunks, rerun_sink.PITCH_RATE_PATH)]
    np.testing.assert_array_equal(np.ravel(rate), tr.alpha_rate)
    attitude = np.array([row["Scalars:scalars"] for row in _temporal(chunks, SERIES[0])])
    np.testing.assert_allclose(attitude[:, 0], np.degrees(tr.alpha_rad), rtol=1e-15)
    np.testing.assert_allclose(attitude[:, 1], np.degrees(tr.gamma_rad), rtol=1e-15)


def test_moving_bodies_on_a_coarser_grid(chunks, run, circular_system):
    tr = run.trajectory
    for entity in MOVING:
        rows = _temporal(chunks, entity)
        assert 150 <= len(rows) <= 200, entity
        assert _seconds(rows)[-1] == pytest.approx(tr.t_s[-1])
    payload = _temporal(chunks, rerun_sink.PAYLOAD_PATH)[-1]["Points3D:positions"][0]
    expected = tl.body_positions_km(
        tr.R_km, tr.theta_rad, tr.alpha_rad, tr.gamma_rad, tr.length_km, circular_system
    )["payload"][-1]
    np.testing.assert_allclose(np.array(payload) * rerun_sink.SCENE_UNIT_KM, expected, atol=1e-3)
    (tether,) = _temporal(chunks, rerun_sink.TETHER_PATH)[-1]["LineStrips3D:strips"]
    length_km = math.dist(*tether) * rerun_sink.SCENE_UNIT_KM
    assert length_km == pytest.approx(tr.length_km[-1], rel=1e-5)


def test_release_orbit_appears_at_the_release(chunks, run):
    (row,) = _temporal(chunks, rerun_sink.RELEASE_ORBIT_PATH)
    assert row["sim_time"].total_seconds() == pytest.approx(run.release_time_s, abs=1e-6)
    (strip,) = row["LineStrips3D:strips"]
    assert len(strip) == 361
    radii = np.linalg.norm(np.array(strip), axis=1) * rerun_sink.SCENE_UNIT_KM
    assert radii.max() == pytest.approx(run.apogee_radius_after_km, rel=1e-4)


def test_not_released_run_has_no_release_orbit(run, circular_system, tmp_path):
    not_released = dataclasses.replace(
        run, status=tl.NO_RELEASE, release_position_km=None, release_velocity_kms=None
    )
    path = write_rrd_file(tmp_path / "n.rrd", not_released, circular_system, run_id="n")
    entities = {c.entity_path for c in rr.chunk.RrdReader(path).stream().to_chunks()}
    assert rerun_sink.RELEASE_ORBIT_PATH not in entities
    assert rerun_sink.LENGTH_PATH in entities


def test_log_run_into_an_open_stream(run, circular_system, tmp_path):
    path = tmp_path / "open.rrd"
    rec = rr.RecordingStream(application_id="tetherlift", recording_id="open")
    rec.save(path)
    rerun_sink.log_run(rec, run.trajectory, circular_system, None, properties={"status": "x"})
    rec.flush()
    rec.disconnect()
    rows = _temporal(rr.chunk.RrdReader(path).stream().to_chunks(), rerun_sink.LENGTH_PATH)
    assert len(rows) == run.trajectory.t_s.size


def _leftovers(directory):
    return sorted(p.name for p in directory.iterdir())


def test_bad_trajectory_leaves_nothing(run, circular_system, tmp_path):
    tr = run.trajectory
    bad = dataclasses.replace(run, trajectory=dataclasses.replace(tr, alpha_rad=tr.alpha_rad[1:]))
    with pytest.raises(ValueError, match="trajectory fields"):
        write_rrd_file(tmp_path / "recording.rrd", bad, circular_system, run_id="bad")
    assert _leftovers(tmp_path) == []


def test_failure_midway_leaves_nothing(run, circular_system, tmp_path, monkeypatch):
    calls = []
    original = rr.RecordingStream.send_columns

    def failing_send_columns(self, *args, **kwargs):
        calls.append(1)
        if len(calls) > 2:
            raise RuntimeError("disk on fire")
        return original(self, *args, **kwargs)

    monkeypatch.setattr(rr.RecordingStream, "send_columns", failing_send_columns)
    with pytest.raises(RuntimeError, match="disk on fire"):
        write_rrd_file(tmp_path / "recording.rrd", run, circular_system, run_id="r")
    assert _leftovers(tmp_path) == []


@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="needs /proc (Linux)")
def test_many_files_do_not_leak_threads(run, circular_system, tmp_path):
    """A worker writes many recordings: each must release the SDK's threads."""

    def threads():
        return len(os.listdir("/proc/self/task"))

    write_rrd_file(tmp_path / "warm.rrd", run, circular_system, run_id="warm")
    before = threads()
    for i in range(10):
        write_rrd_file(tmp_path / "r.rrd", run, circular_system, run_id=f"r{i}")
    assert threads() - before <= 2


PUBLIC_SAVE = """
import os, sys
import rerun as rr, rerun.blueprint as rrb
def threads():
    return len(os.listdir("/proc/self/task"))
counts = []
for i in range(30):
    rec = rr.RecordingStream("leak", recording_id=str(i))
    rec.save(sys.argv[1], default_blueprint=rrb.Blueprint(rrb.TimeSeriesView(origin="/x")))
    rec.log("/x", rr.Scalars([float(i)]))
    rec.disconnect()
    counts.append(threads())
print(counts[4], counts[-1])
"""


@pytest.mark.skipif(not rerun_compat.WORKAROUND, reason="no workaround on this rerun version")
@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="needs /proc (Linux)")
def test_the_public_save_still_leaks(tmp_path):
    """Why rerun_compat exists: on this version the public ``save(default_blueprint=...)``
    leaks threads. When this fails, the SDK is fixed: delete the workaround."""
    import subprocess

    out = subprocess.run(
        [sys.executable, "-c", PUBLIC_SAVE, str(tmp_path / "x.rrd")],
        capture_output=True, text=True, timeout=120, check=True,
    )  # fmt: skip
    after_5, after_30 = map(int, out.stdout.split())
    assert after_30 - after_5 >= 20, (
        f"rerun {rr.__version__} no longer leaks ({after_5} -> {after_30} threads): "
        "remove the workaround in pipeline/sinks/rerun_compat.py"
    )


def test_a_damaged_recording_is_told_from_a_whole_one(rrd_path, tmp_path):
    sink = SINKS["rerun"]
    assert sink.is_complete(rrd_path)
    data = rrd_path.read_bytes()
    for name, damaged in (("truncated", data[: len(data) // 2]), ("empty", b""),
                          ("foreign", b"PAR1" + data[4:])):  # fmt: skip
        (tmp_path / name).write_bytes(damaged)
        assert not sink.is_complete(tmp_path / name), name


def test_file_sizes(run, circular_system, circular_orbit, tmp_path):
    """Print the sizes of both files for a 15 m/s and a 1 m/s run (sample_dt_s = 10 s)."""
    slow = _simulate(circular_system, circular_orbit, 1.0)
    totals = {}
    for rate, result in ((15.0, run), (1.0, slow)):
        mcap = write_mcap_file(tmp_path / f"{rate}.mcap", result, circular_system, run_id="s")
        rrd = write_rrd_file(tmp_path / f"{rate}.rrd", result, circular_system, run_id="s")
        sizes = mcap.stat().st_size, rrd.stat().st_size
        totals[rate] = sum(sizes)
        print(
            f"\n{rate:4.0f} m/s: {result.trajectory.t_s.size:6d} samples, "
            f"MCAP {sizes[0] / 1e6:.3f} MB + RRD {sizes[1] / 1e6:.3f} MB "
            f"= {totals[rate] / 1e6:.3f} MB"
        )
    assert totals[15.0] < 1e6
    assert totals[1.0] < 3e6


# --- replay ---------------------------------------------------------------------------------


@pytest.fixture
def data_dir(tmp_path, rrd_path):
    run_dir = tmp_path / "data" / "study_a" / "runs" / "run-15"
    run_dir.mkdir(parents=True)
    (run_dir / "recording.rrd").write_bytes(rrd_path.read_bytes())
    return tmp_path / "data"


@pytest.fixture
def no_display(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")


@pytest.mark.usefixtures("no_display")
@pytest.mark.parametrize("form", ["run_id", "file", "run_dir"])
def test_replay_without_display_prints_path_and_command(form, data_dir, capsys):
    expected = data_dir / "study_a" / "runs" / "run-15" / "recording.rrd"
    target = {"run_id": "run-15", "file": str(expected), "run_dir": str(expected.parent)}[form]
    assert replay(target, data_dir) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == str(expected)
    assert out[1].startswith("no display; open it with: ")
    command = out[1].removeprefix("no display; open it with: ")
    assert command.split()[-1] == str(expected)
    assert "rerun" in command


@pytest.mark.usefixtures("no_display")
def test_replay_unknown_target(data_dir, capsys):
    assert replay("no-such-run", data_dir) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert len(captured.err.strip().splitlines()) == 1
    assert "no-such-run" in captured.err


@pytest.mark.usefixtures("no_display")
def test_replay_ambiguous_run_id(data_dir, capsys):
    other = data_dir / "study_b" / "runs" / "run-15"
    other.mkdir(parents=True)
    (other / "recording.rrd").write_bytes(b"")
    assert replay("run-15", data_dir) == 2
    assert "several" in capsys.readouterr().err


def test_replay_with_display_spawns_the_viewer(data_dir, monkeypatch, capsys):
    monkeypatch.setenv("DISPLAY", ":0")
    monkeypatch.setattr(sys, "platform", "linux")
    spawned = []
    monkeypatch.setattr(
        replay_module.subprocess, "Popen", lambda cmd, **kw: spawned.append((cmd, kw))
    )
    assert replay("run-15", data_dir) == 0
    ((command, options),) = spawned
    assert command[-1] == str(data_dir / "study_a" / "runs" / "run-15" / "recording.rrd")
    assert "rerun" in " ".join(command)
    assert options.get("start_new_session") is True


def test_has_display():
    assert replay_module.has_display({}, "darwin")
    assert replay_module.has_display({}, "win32")
    assert replay_module.has_display({"WAYLAND_DISPLAY": "wayland-0"}, "linux")
    assert not replay_module.has_display({"DISPLAY": ""}, "linux")
