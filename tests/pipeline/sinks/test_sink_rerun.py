"""The Rerun sink: recordings read back with the Rerun SDK (data, properties, blueprint)."""

from __future__ import annotations

import dataclasses
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import rerun as rr

import tetherlift as tl
from pipeline.sinks import SINKS, file_record, is_intact, rerun_sink, scene
from pipeline.sinks.mcap import write_mcap_file
from pipeline.sinks.rerun_sink import write_rrd_file

PITCH = "/series/attitude_deg/pitch"
ROLL = "/series/attitude_deg/roll"
LENGTH = "/series/length_km/length"
RATE = "/series/pitch_rate_n/pitch_rate"
SERIES = [PITCH, ROLL, LENGTH, RATE]
MOVING = ["/world/orbiter", "/world/payload", "/world/tether"]
RUN_CONFIG = {
    "deployment": {"scheme": "uniform", "rate_mps": 15.0},
    "initial": {"pitch_deg": 0.0, "roll_deg": 30.0, "pitch_rate": 0.0, "roll_rate": 0.0},
}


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
    write_rrd_file(path, run, circular_system, run_id="run-15", study="fig3",
                   run_config=RUN_CONFIG, max_scene_frames=200)  # fmt: skip
    return path


@pytest.fixture(scope="module")
def chunks(rrd_path):
    return rr.chunk.RrdReader(rrd_path).stream().to_chunks()


def _blueprint_chunks(path):
    reader = rr.chunk.RrdReader(path)
    (blueprint,) = reader.blueprints()
    return reader.stream(store=blueprint).to_chunks()


def _rows(chunks, entity, static=False):
    rows = []
    for c in chunks:
        if c.entity_path != entity or c.is_static != static:
            continue
        rows += c.to_record_batch().to_pylist()
    return sorted(rows, key=lambda row: row["sim_time"]) if not static else rows


def _seconds(rows):
    return np.array([row["sim_time"].total_seconds() for row in rows])


def _component(rows, name):
    return [row[name] for row in rows if row.get(name) is not None]


def test_recording_identity(rrd_path):
    reader = rr.chunk.RrdReader(rrd_path)
    (recording,) = reader.recordings()
    assert recording.application_id == "tetherlift"
    assert recording.recording_id == "run-15"
    assert len(reader.blueprints()) == 1


def test_properties_say_what_the_run_was(chunks, run):
    (name,) = _component(_rows(chunks, "/__properties", static=True), "RecordingInfo:name")
    assert name == ["fig3 · uniform 15 m/s · roll 30°"]
    (props,) = _rows(chunks, "/__properties/run", static=True)
    assert props["run_id"] == ["run-15"] and props["study"] == ["fig3"]
    assert props["status"] == ["released"]
    assert props["status_reason"] == [""]  # kept, even empty
    (params,) = _rows(chunks, "/__properties/parameters", static=True)
    assert params["deployment.rate_mps"] == [15.0]
    assert params["deployment.scheme"] == ["uniform"]
    assert params["initial.roll_deg"] == [30.0]
    (metrics,) = _rows(chunks, "/__properties/metrics", static=True)
    for key, value in run.metrics().items():
        assert metrics[key] == [pytest.approx(value, rel=1e-15, nan_ok=True)], key


def _batches(chunks):
    return sorted(
        (c.entity_path, c.is_static, c.to_record_batch().to_pylist().__repr__()) for c in chunks
    )


def test_footer_indexes_both_stores_where_their_chunks_are(rrd_path):
    """The footer (written anew when the blueprint, encoded once, is put before the run's
    data) indexes both stores: the SDK's random-access reader, which seeks to the chunks'
    offsets in the manifests, reads what a plain pass over the file reads."""
    reader = rr.chunk.RrdReader(rrd_path)
    stores = [*reader.recordings(), *reader.blueprints()]
    assert len(stores) == 2
    for store in stores:
        lazy = reader.store(store=store).stream().to_chunks()
        assert lazy and _batches(lazy) == _batches(reader.stream(store=store).to_chunks())


def test_blueprint_is_encoded_once_per_layout(rrd_path, run, circular_system, tmp_path):
    """Runs of one layout share the blueprint's bytes; the run's data are its own."""
    other = write_rrd_file(tmp_path / "o.rrd", run, circular_system, run_id="other",
                           study="fig3", run_config=RUN_CONFIG, max_scene_frames=200)  # fmt: skip
    blueprints = [_blueprint_chunks(p) for p in (rrd_path, other)]
    assert _batches(blueprints[0]) == _batches(blueprints[1])
    (recording,) = rr.chunk.RrdReader(other).recordings()
    assert recording.recording_id == "other"


def _view_names(blueprint_chunks):
    return {
        v[0]
        for c in blueprint_chunks
        for row in c.to_record_batch().to_pylist()
        for v in [row.get("ViewBlueprint:display_name")]
        if v
    }


def test_blueprint_shows_the_run_at_a_glance(rrd_path, run):
    bp = _blueprint_chunks(rrd_path)
    rows = [row for c in bp for row in c.to_record_batch().to_pylist()]
    names = _view_names(bp)
    assert {"Orbit (1 unit = 1000 km)", "Pitch and roll (deg)", "Tether length (km)",
            "The run"} <= names  # fmt: skip
    assert any("side view: pitch" in n for n in names) and any("roll" in n for n in names)
    (speed,) = [r["TimePanelBlueprint:playback_speed"] for r in rows
                if r.get("TimePanelBlueprint:playback_speed")]  # fmt: skip
    duration = _seconds(_rows(chunks_of(rrd_path), "/world/payload"))[-1]
    assert 45 <= duration / speed[0] <= 80  # plays in about a minute
    ranges = [r["TimeAxis:view_range"] for r in rows if r.get("TimeAxis:view_range")]
    assert len(ranges) >= 3  # every series view: an explicit x range (the whole run)
    eyes = [r for r in rows if r.get("EyeControls3D:position")]
    assert len(eyes) == 3  # the orbit and two views of the tether
    grids = [r["LineGrid3D:visible"] for r in rows if r.get("LineGrid3D:visible") is not None]
    assert [False] in grids  # no grid through the Earth


def chunks_of(path):
    return rr.chunk.RrdReader(path).stream().to_chunks()


def test_rrd_print_lists_blueprint_and_properties(rrd_path):
    """The CLI a user has: ``rerun rrd print -v``."""
    rerun = os.path.join(os.path.dirname(sys.executable), "rerun")
    out = subprocess.run(
        [rerun, "rrd", "print", "-v", str(rrd_path)], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr
    for needle in ("TimePanelBlueprint:playback_speed", "ViewBlueprint:display_name",
                   "status_reason", "deployment.rate_mps", "RecordingInfo:name"):  # fmt: skip
        assert needle in out.stdout, needle


def test_rrd_verify_accepts_released_and_unreleased_recordings(rrd_path, run, circular_system,
                                                               tmp_path, rrd_verify):  # fmt: skip
    """The released run's tether has a row with no strip (the Clear at the release); it was
    once written as a null strip inside the list, which the viewer's deserializer rejects."""
    unreleased = dataclasses.replace(
        run, status=tl.NO_RELEASE, status_reason="timeout",
        release_position_km=None, release_velocity_kms=None,
    )  # fmt: skip
    for path in (rrd_path, write_rrd_file(tmp_path / "n.rrd", unreleased, circular_system,
                                          run_id="n")):  # fmt: skip
        out = rrd_verify(path)
        assert out.returncode == 0, out.stdout + out.stderr
    tethers = [c for c in chunks_of(rrd_path) if c.entity_path == "/world/tether"]
    for chunk in tethers:
        batch = chunk.to_record_batch()
        if "LineStrips3D:strips" in batch.column_names:
            assert batch.column("LineStrips3D:strips").flatten().null_count == 0


def test_series_have_one_row_per_sample(chunks, run):
    t = run.trajectory.t_s
    for entity in SERIES:
        rows = _rows(chunks, entity)
        assert len(rows) == t.size, entity
        np.testing.assert_allclose(_seconds(rows), t, atol=1e-9)


def test_scalars_round_trip(chunks, run):
    tr = run.trajectory
    values = {e: np.ravel(_component(_rows(chunks, e), "Scalars:scalars")) for e in SERIES}
    np.testing.assert_array_equal(values[LENGTH], tr.length_km)
    np.testing.assert_array_equal(values[RATE], tr.alpha_rate)
    np.testing.assert_allclose(values[PITCH], np.degrees(tr.alpha_rad), rtol=1e-15)
    np.testing.assert_allclose(values[ROLL], np.degrees(tr.gamma_rad), rtol=1e-15)


def test_release_is_marked_on_every_series_and_the_timeline(chunks, run):
    for entity in SERIES:
        (marker,) = _rows(chunks, f"{entity}_release")
        assert marker["sim_time"].total_seconds() == pytest.approx(run.release_time_s, abs=1e-6)
    (rate,) = _rows(chunks, f"{RATE}_release")
    assert rate["Scalars:scalars"] == [pytest.approx(run.delta, rel=1e-12)]  # delta
    events = _rows(chunks, "/events")
    assert [e["sim_time"].total_seconds() for e in events] == [
        pytest.approx(run.deployment_end_s),
        pytest.approx(run.release_time_s),
    ]
    assert "release" in events[1]["TextLog:text"][0]


def test_moving_bodies_on_a_coarser_grid(chunks, run, circular_system):
    tr = run.trajectory
    rows = _rows(chunks, "/world/tether")
    strips = [r for r in rows if r.get("LineStrips3D:strips")]
    assert 150 <= len(strips) <= 200
    assert _seconds(strips)[-1] == pytest.approx(tr.t_s[-1])
    (tether,) = strips[-1]["LineStrips3D:strips"]
    length_km = math.dist(*tether) * scene.SCENE_UNIT_KM
    assert length_km == pytest.approx(tr.length_km[-1], rel=1e-5)
    payload = [r for r in _rows(chunks, "/world/payload") if r["sim_time"].total_seconds()
               <= tr.t_s[-1]][-1]["Points3D:positions"][0]  # fmt: skip
    expected = tl.body_positions_km(
        tr.R_km, tr.theta_rad, tr.alpha_rad, tr.gamma_rad, tr.length_km, circular_system
    )["payload"][-1]
    np.testing.assert_allclose(np.array(payload) * scene.SCENE_UNIT_KM, expected, atol=1e-3)


def test_payload_leaves_on_its_new_orbit(chunks, run):
    """After the release the payload flies the two-body orbit of its release state: half a
    period later it is at that orbit's apogee (Eq. 12's radius), and the tether is cleared."""
    rows = _rows(chunks, "/world/payload")
    after = [r for r in rows if r["sim_time"].total_seconds() > run.release_time_s + 1e-6]
    assert len(after) == scene.AFTER_RELEASE_FRAMES
    radii = [np.linalg.norm(r["Points3D:positions"][0]) * scene.SCENE_UNIT_KM for r in after]
    assert max(radii) == pytest.approx(run.apogee_radius_after_km, rel=1e-5)
    assert radii[0] < radii[-1]
    clears = [r for r in _rows(chunks, "/world/tether") if r.get("Clear:is_recursive")]
    assert len(clears) == 1 and clears[0]["sim_time"].total_seconds() > run.release_time_s
    (orbit,) = [r for r in _rows(chunks, "/world/release_orbit")]
    assert orbit["sim_time"].total_seconds() == pytest.approx(run.release_time_s, abs=1e-6)
    (strip,) = orbit["LineStrips3D:strips"]
    radii = np.linalg.norm(np.array(strip), axis=1) * scene.SCENE_UNIT_KM
    assert radii.max() == pytest.approx(run.apogee_radius_after_km, rel=1e-4)


def test_velocity_at_release_is_the_models(run, circular_system):
    """The ends' velocities the viewers use, from the sampled state, agree with the payload
    velocity of Eq. (7) that the model computes at the release."""
    columns = scene.trajectory_columns(run.trajectory)
    velocity = scene.body_velocities_kms(columns, circular_system)["payload"]
    np.testing.assert_allclose(velocity, run.release_velocity_kms, rtol=1e-7)


def test_tether_in_the_local_frame(chunks, run):
    """Orbiter at the origin; the payload at ``l`` from it, at the pitch angle from the local
    vertical in the x-z plane and the roll angle out of it."""
    tr = run.trajectory
    rows = [r for r in _rows(chunks, "/local/payload") if r.get("Points3D:positions")
            and r["sim_time"].total_seconds() <= tr.t_s[-1]]  # fmt: skip
    index = {round(t, 6): i for i, t in enumerate(tr.t_s)}
    for row in rows[::17]:
        i = index[round(row["sim_time"].total_seconds(), 6)]
        x, y, z = row["Points3D:positions"][0]
        assert math.hypot(x, y, z) == pytest.approx(tr.length_km[i], rel=1e-6)
        assert math.atan2(x, z) == pytest.approx(math.remainder(tr.alpha_rad[i], 2 * math.pi),
                                                 abs=1e-6)  # fmt: skip
        assert math.asin(-y / math.hypot(x, y, z)) == pytest.approx(tr.gamma_rad[i], abs=1e-6)


def test_the_free_path_in_the_local_frame_continues_the_tethers(run, circular_system):
    """The payload's position relative to the orbiter, from the two bodies' inertial
    positions, projected on the orbiter's local frame: while tethered it is the tether of
    Eq. (5) in the local frame (the c.m.'s frame differs from the orbiter's by the orbiter's
    few km along a 7,000 km radius)."""
    columns = scene.trajectory_columns(run.trajectory)
    bodies = scene.body_positions(columns, circular_system)
    at = np.arange(0, columns["t_s"].size, 25)
    tethered = scene.AfterRelease(columns["t_s"][at], bodies["orbiter"][at], bodies["payload"][at])
    expected = scene.tether_in_local_frame_km(columns)[at]
    np.testing.assert_allclose(scene.free_path_in_local_frame_km(tethered), expected,
                               atol=5e-3 * circular_system.max_length_km)  # fmt: skip


def test_after_the_release_the_local_views_let_the_payload_go(chunks, run):
    """The local frame's tether is cleared when the bodies part; the payload flies on from
    where the tether left it, away from the orbiter, drawn as its free path."""
    tr = run.trajectory
    clears = [r for r in _rows(chunks, "/local/tether") if r.get("Clear:is_recursive")]
    assert len(clears) == 1 and clears[0]["sim_time"].total_seconds() > run.release_time_s
    rows = [r for r in _rows(chunks, "/local/payload") if r.get("Points3D:positions")]
    before = [r for r in rows if r["sim_time"].total_seconds() <= tr.t_s[-1]]
    after = [r for r in rows if r["sim_time"].total_seconds() > tr.t_s[-1]]
    assert after, "no free flight in the local frame"
    last, first = (
        np.array(before[-1]["Points3D:positions"][0]),
        np.array(after[0]["Points3D:positions"][0]),
    )
    assert np.linalg.norm(first - last) < 0.3 * tr.length_km[-1]  # it goes on from there
    distances = [np.linalg.norm(r["Points3D:positions"][0]) for r in after]
    assert distances[-1] > tr.length_km[-1]  # and away: nothing holds it
    (flight,) = _rows(chunks, "/local/free_flight")
    assert flight["sim_time"].total_seconds() == pytest.approx(run.release_time_s, abs=1e-6)


def test_the_run_panel_puts_the_result_first(chunks, run):
    (document,) = _rows(chunks, "/run", static=True)
    text = document["TextDocument:text"][0]
    order = [text.index(s) for s in ("apogee gain", "δ", "status", "released", "slack margin",
                                     "input", "deployment.rate_mps")]  # fmt: skip
    assert order == sorted(order), text
    assert f"{run.apogee_gain_km:+,.1f} km" in text and f"{run.delta:.4f} n" in text
    assert f"{run.tension_margin:.3f} at t = {run.tension_margin_at_s:,.0f} s" in text


def test_the_orbit_marks_the_release_and_the_new_apogee(chunks, run):
    (release,) = _rows(chunks, "/world/release_point", static=True)
    np.testing.assert_allclose(np.array(release["Points3D:positions"][0]) * scene.SCENE_UNIT_KM,
                               run.release_position_km, rtol=1e-6)  # fmt: skip
    (apogee,) = _rows(chunks, "/world/new_apogee", static=True)
    radius = np.linalg.norm(apogee["Points3D:positions"][0]) * scene.SCENE_UNIT_KM
    assert radius == pytest.approx(run.apogee_radius_after_km, rel=1e-4)
    assert f"{run.apogee_gain_km:+,.0f} km" in apogee["Points3D:labels"][0]


def test_series_axes_are_on_round_bounds_around_the_data(rrd_path, run):
    """Each series view has a y range on round bounds that holds its data (the viewer then
    labels its ticks; fitted to the data, a short plot showed a lone "0")."""
    rows = [r for c in _blueprint_chunks(rrd_path) for r in c.to_record_batch().to_pylist()]
    ranges = {r["ViewBlueprint:display_name"][0] if r.get("ViewBlueprint:display_name") else None:
              r for r in rows}  # fmt: skip
    axes = [r["ScalarAxis:range"][0] for r in rows if r.get("ScalarAxis:range")]
    assert len(axes) == 4  # pitch and roll, length, pitch rate, tension
    tr = run.trajectory
    attitude = np.degrees(np.concatenate([tr.alpha_rad, tr.gamma_rad]))
    tension = np.asarray(tr.tension_N)
    for data in (attitude, tension, tr.length_km, tr.alpha_rate):
        assert any(lo <= data.min() and data.max() <= hi for lo, hi in axes), data
    assert ranges


@pytest.mark.parametrize(
    ("values", "expected"),
    [([0.0, 100.0], (0.0, 100.0)), ([-47.0, 12.0], (-60.0, 20.0)), ([0.4, 2.3], (0.0, 2.5)),
     ([5.0, 5.0], (4.4, 5.6))],
)  # fmt: skip
def test_nice_range(values, expected):
    assert scene.nice_range(np.array(values)) == expected


@pytest.mark.parametrize(
    ("values", "expected"),
    [([0.0, 100.0], (0.0, 100.0)), ([-1.0, 0.9], (-1.0, 1.0)), ([0.0, 0.7], (0.0, 1.0)),
     ([0.0, 2.3], (0.0, 3.0)), ([0.42, 0.5], (0.4, 0.5))],
)  # fmt: skip
def test_decade_range_has_at_most_three_decade_steps(values, expected):
    lo, hi = scene.decade_range(np.array(values))
    assert (lo, hi) == expected and lo <= min(values) and max(values) <= hi


def test_the_tether_is_drawn_in_a_colour_seen_on_both_themes():
    """Contrast (WCAG) of the tether against the viewer's dark and light backgrounds."""

    def luminance(rgb):
        c = np.array(rgb) / 255.0
        c = np.where(c <= 0.03928, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
        return float(c @ [0.2126, 0.7152, 0.0722])

    def contrast(a, b):
        hi, lo = sorted((luminance(a), luminance(b)), reverse=True)
        return (hi + 0.05) / (lo + 0.05)

    for background in ((13, 16, 17), (255, 255, 255), (10, 12, 20)):
        assert contrast(scene.TETHER, background) >= 3.0, background


def test_no_module_touches_the_sdks_private_names_or_the_rrd_format():
    """Rerun is used through its public API: no private name of an SDK (``_ARROW_DATATYPE``,
    ``rerun_bindings``, ``rr.x._y``), no ``.rrd`` framing (its magic bytes, footer checksum,
    LZ4 blocks) anywhere in the project's code."""
    root = Path(__file__).resolve().parents[3]
    patterns = [
        r"_ARROW_DATATYPE", r"rerun_bindings", r"\brr[a-z]*\.([A-Za-z0-9_]+\.)*_[a-z]",
        r"from rerun[a-z_.]*\._", r"import rerun[a-z_.]*\._", r"RRF2", r"RRF2FOOT", r"xxh32",
        r"lz4\.block", r"chunk_byte_offset", r"RrdManifest",
    ]  # fmt: skip
    found = subprocess.run(
        ["git", "grep", "--untracked", "-n", "-E", "|".join(patterns), "--", "pipeline",
         "tetherlift", "examples", "conf", "*.py", ":!tests/pipeline/sinks/test_sink_rerun.py"],
        cwd=root, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert found.returncode == 1, found.stdout  # 1: nothing found
    assert not (root / "pipeline/sinks/rerun_compat.py").exists()
    assert not (root / "pipeline/sinks/rrd_file.py").exists()


def test_an_extra_trajectory_field_gets_a_series_and_a_view(run, circular_system, tmp_path):
    """The tension, and a field added to the trajectory later (``reel_speed_mps``), appear
    without an edit here: each its own series and view."""

    @dataclasses.dataclass(frozen=True)
    class WithReelSpeed(tl.Trajectory):
        reel_speed_mps: np.ndarray = None

    tr = run.trajectory
    extended = dataclasses.replace(
        run, trajectory=WithReelSpeed(**tr.as_dict(), reel_speed_mps=10.0 + tr.length_km)
    )
    path = write_rrd_file(tmp_path / "t.rrd", extended, circular_system, run_id="t")
    chunks = chunks_of(path)
    values = _component(_rows(chunks, "/series/reel_speed_mps/reel_speed_mps"), "Scalars:scalars")
    np.testing.assert_array_equal(np.ravel(values), 10.0 + tr.length_km)
    tension = _component(_rows(chunks, "/series/tension_N/tension_N"), "Scalars:scalars")
    np.testing.assert_array_equal(np.ravel(tension), tr.tension_N)
    views = _view_names(_blueprint_chunks(path))
    assert "Tether tension (N)" in views and "Reel speed (m/s)" in views


def test_not_released_run_has_no_release_orbit(run, circular_system, tmp_path):
    not_released = dataclasses.replace(
        run, status=tl.NO_RELEASE, status_reason="timeout",
        release_position_km=None, release_velocity_kms=None,
    )  # fmt: skip
    path = write_rrd_file(tmp_path / "n.rrd", not_released, circular_system, run_id="n")
    entities = {c.entity_path for c in chunks_of(path)}
    assert "/world/release_orbit" not in entities and f"{PITCH}_release" not in entities
    assert LENGTH in entities
    (props,) = _rows(chunks_of(path), "/__properties/run", static=True)
    assert props["status_reason"] == ["timeout"]


def _leftovers(directory):
    return sorted(p.name for p in directory.iterdir())


def test_bad_trajectory_leaves_nothing(run, circular_system, tmp_path):
    tr = run.trajectory
    bad = dataclasses.replace(run, trajectory=dataclasses.replace(tr, alpha_rad=tr.alpha_rad[1:]))
    with pytest.raises(ValueError, match="trajectory fields"):
        write_rrd_file(tmp_path / "recording.rrd", bad, circular_system, run_id="bad")
    assert _leftovers(tmp_path) == []


def test_failure_midway_leaves_nothing(run, circular_system, tmp_path, monkeypatch):
    """A failure after the stream is open and the data sent: no file, and the stream's
    threads are freed all the same."""

    def failing(*args, **kwargs):
        raise RuntimeError("disk on fire")

    write_rrd_file(tmp_path / "warm.rrd", run, circular_system, run_id="warm")
    (tmp_path / "warm.rrd").unlink()
    before = _threads()
    monkeypatch.setattr(rerun_sink, "send_properties", failing)
    for _ in range(3):
        with pytest.raises(RuntimeError, match="disk on fire"):
            write_rrd_file(tmp_path / "recording.rrd", run, circular_system, run_id="r")
    assert _leftovers(tmp_path) == []
    assert _threads() <= before


def _threads() -> int:
    return len(os.listdir("/proc/self/task")) if os.path.isdir("/proc/self/task") else 0


@pytest.mark.slow
@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="needs /proc (Linux)")
def test_many_files_do_not_leak_threads(run, circular_system, tmp_path):
    """A worker writes many recordings: no file may leave a thread behind (each file's
    recording stream is freed; its blueprint goes in as a file, not through a blueprint
    stream, which the SDK never frees)."""

    write_rrd_file(tmp_path / "warm.rrd", run, circular_system, run_id="warm")
    before = _threads()
    counts = []
    for i in range(40):
        write_rrd_file(tmp_path / "r.rrd", run, circular_system, run_id=f"r{i}")
        counts.append(_threads())
    assert max(counts) <= before


QUIET = """
import sys
import tetherlift as tl
from pipeline.sinks.rerun_sink import write_rrd_file
system = tl.TetherSystem(86_000, 23_100, 500, 10, 100)
result = tl.simulate(system, tl.InitialOrbit(7516.0), tl.InitialAttitude(), tl.Uniform(30.0),
                     sample_dt_s=60.0)
for i in range(3):
    write_rrd_file(sys.argv[1], result, system, run_id=f"q{i}")
"""


@pytest.mark.slow
def test_writing_recordings_prints_nothing(tmp_path):
    """The SDK warns ("Dropping data in ...Sink") when a stream goes with data it could not
    send; the sink leaves it none, so a sweep's log stays clean."""
    out = subprocess.run(
        [sys.executable, "-c", QUIET, str(tmp_path / "q.rrd")],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert out.stderr == "" and out.stdout == ""


def test_a_damaged_recording_is_told_from_a_whole_one(rrd_path, tmp_path):
    """The sink's check (after each write) opens the file with the SDK: a file cut short,
    empty, foreign or with a damaged footer fails it. A byte changed inside the data may
    decode as other data: that is the digest's to find (:func:`pipeline.sinks.is_intact`,
    which the cache check uses; tests/pipeline/store/test_kept_files.py)."""
    sink = SINKS["rerun"]
    assert sink.is_complete(rrd_path) and rerun_sink.is_whole_recording(rrd_path, decode=True)
    data = rrd_path.read_bytes()
    flipped = bytearray(data)
    flipped[-40] ^= 1  # inside the footer: its checksum no longer matches
    for name, damaged in (("truncated", data[: len(data) // 2]), ("empty", b""),
                          ("foreign", b"PAR1" + data[4:]), ("one byte short", data[:-1]),
                          ("footer damaged", bytes(flipped)), ("zeros", bytes(len(data))),
                          ("footer only", data[:12] + data[-200:])):  # fmt: skip
        (tmp_path / name).write_bytes(damaged)
        assert not sink.is_complete(tmp_path / name), name
    inside = bytearray(data)
    inside[len(data) // 2] ^= 0xFF
    (tmp_path / "inside").write_bytes(bytes(inside))
    record = file_record(rrd_path)
    assert is_intact(rrd_path, record) and not is_intact(tmp_path / "inside", record)


@pytest.mark.slow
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
    assert totals[15.0] < 1.5e6
    assert totals[1.0] < 3e6


def test_playback_speed_is_round_and_plays_in_about_a_minute():
    for duration in (900.0, 6_666.0, 9_346.0, 13_000.0, 100_000.0):
        speed = scene.playback_speed(duration)
        assert 60 / 1.13 <= duration / speed <= 60 * 1.13
        mantissa = speed / 10 ** math.floor(math.log10(speed))
        assert round(mantissa, 6) in (1, 1.25, 1.5, 2, 2.5, 3, 4, 5, 6, 8, 10)


# --- a flexible tether: the line through its beads ----------------------------------------


@pytest.fixture(scope="module")
def flexible(circular_system, circular_orbit, tmp_path_factory):
    """A flexible run (3 beads, EA = 1e6 N, 25 m/s, roll 10 deg) and its recording's chunks."""
    from tetherlift.engines import FlexibleOptions

    options = FlexibleOptions(EA_N=1e6, beads=3)
    result = tl.simulate(circular_system, circular_orbit, tl.InitialAttitude(roll_deg=10.0),
                         tl.Uniform(25.0), options, sample_dt_s=20.0)  # fmt: skip
    assert result.released and result.beads is not None
    path = tmp_path_factory.mktemp("flexible") / "recording.rrd"
    write_rrd_file(path, result, circular_system, run_id="flex", study="fidelity",
                   run_config={}, max_scene_frames=200)  # fmt: skip
    return result, rr.chunk.RrdReader(path).stream().to_chunks()


def _local_frame_km(positions_km, theta_rad):
    """Inertial positions relative to the orbiter (the last body) on the c.m.'s local axes:
    along-track (0, -sin, cos), the orbit normal X, up (0, cos, sin) of theta."""
    rel = positions_km - positions_km[-1]
    s, c = math.sin(theta_rad), math.cos(theta_rad)
    along, normal, up = np.array([0, -s, c]), np.array([1.0, 0, 0]), np.array([0, c, s])
    return np.column_stack([rel @ along, rel @ normal, rel @ up])


def test_a_flexible_tether_is_drawn_through_its_beads(flexible):
    """In the local frame each frame's tether is the line from the orbiter through every bead
    deployed then to the payload (the bodies of RunResult.beads, in order), the payload's
    point at its end; in the inertial scene the same bodies. The tether bows: a straight
    line between the ends would miss the beads."""
    result, chunks = flexible
    beads, tr = result.beads, result.trajectory
    index = {round(t, 6): i for i, t in enumerate(tr.t_s)}
    local = [r for r in _rows(chunks, "/local/tether") if r.get("LineStrips3D:strips")]
    world = [r for r in _rows(chunks, "/world/tether") if r.get("LineStrips3D:strips")]
    payload = {round(r["sim_time"].total_seconds(), 6): r["Points3D:positions"][0]
               for r in _rows(chunks, "/local/payload") if r.get("Points3D:positions")}  # fmt: skip
    assert len(local) == len(world) >= 100
    counts, bows = set(), []
    for row, row_world in zip(local, world, strict=True):
        i = index[round(row["sim_time"].total_seconds(), 6)]
        bodies = beads.positions_km[i]
        deployed = bodies[np.isfinite(bodies).all(axis=1)]
        expected = _local_frame_km(deployed, float(tr.theta_rad[i]))[::-1]
        (strip,) = row["LineStrips3D:strips"]
        np.testing.assert_allclose(np.array(strip), expected, atol=1e-6 * 100.0)
        np.testing.assert_allclose(strip[-1], payload[round(tr.t_s[i], 6)], atol=1e-9)
        (strip_world,) = row_world["LineStrips3D:strips"]
        # The SDK keeps float32: 1e-3 km at 7,500 km (the local frame's 100 km: 1e-4 km).
        np.testing.assert_allclose(np.array(strip_world) * scene.SCENE_UNIT_KM, deployed[::-1],
                                   atol=1e-3)  # fmt: skip
        counts.add(len(strip))
        chord = expected[-1] / np.linalg.norm(expected[-1])
        off = expected - np.outer(expected @ chord, chord)
        bows.append(float(np.linalg.norm(off, axis=1).max()))
    assert counts == {2, 3, 4, 5}  # none, then one bead after another, all 3 at full length
    assert max(bows) > 0.05  # km: the beads are off the chord, visibly more than round-off
