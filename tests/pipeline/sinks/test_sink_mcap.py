"""The MCAP sink: a real file read back with the mcap reader."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

import tetherlift as tl
from pipeline.sinks import SINKS, scene
from pipeline.sinks.mcap import (
    numbers,
    pack,
    read_release,
    read_state_series,
    schema,
    write_mcap_file,
    write_run,
)
from pipeline.sinks.mcap import scene as fox

SCENE_TOPICS = {"/scene/static", "/scene/bodies", "/scene/release_orbit"}
TRANSFORM_TOPIC = "/tf"
RUN_CONFIG = {"deployment": {"scheme": "uniform", "rate_mps": 15.0}, "seed": 3, "name": "x"}
EXOTIC_CONFIG = {"rate": np.float32(1.5), "n": np.int64(3), "roll": (0, 30), "set": {2}}


@pytest.fixture(scope="module")
def run(circular_system, circular_orbit) -> tl.RunResult:
    result = tl.simulate(
        circular_system,
        circular_orbit,
        tl.InitialAttitude(roll_deg=30),
        tl.Uniform(15.0),
        sample_dt_s=10.0,
    )
    assert result.status == tl.RELEASED
    return result


@pytest.fixture(scope="module")
def mcap_path(run, circular_system, tmp_path_factory):
    path = tmp_path_factory.mktemp("mcap") / "trajectory.mcap"
    write_mcap_file(path, run, circular_system, run_id="run-15", run_config=RUN_CONFIG)
    return path


def _messages(path, topic):
    with open(path, "rb") as stream:
        return [
            (c, m)
            for _, c, m in make_reader(stream, validate_crcs=True).iter_messages(topics=[topic])
        ]


def _summary(path):
    with open(path, "rb") as stream:
        return make_reader(stream).get_summary()


def test_channels_schemas_and_encodings(mcap_path):
    summary = _summary(mcap_path)
    channels = {c.topic: c for c in summary.channels.values()}
    assert set(channels) == {"/tether/state", "/tether/release", TRANSFORM_TOPIC, *SCENE_TOPICS}
    for topic, channel in channels.items():
        schema = summary.schemas[channel.schema_id]
        assert channel.message_encoding == "json"
        assert schema.encoding == "jsonschema"
        content = json.loads(schema.data)
        assert content["title"] == schema.name
        expected = "foxglove.SceneUpdate" if topic in SCENE_TOPICS else None
        if topic == TRANSFORM_TOPIC:
            assert schema.name == "foxglove.FrameTransform"
            assert set(content["properties"]) == {
                "timestamp",
                "parent_frame_id",
                "child_frame_id",
                "translation",
                "rotation",
            }
        if expected:
            assert schema.name == expected
            entity = content["properties"]["entities"]["items"]
            assert entity["title"] == "foxglove.SceneEntity"
            assert {"timestamp", "frame_id", "id", "lifetime", "spheres", "lines"} <= set(
                entity["properties"]
            )
    assert summary.schemas[channels["/tether/state"].schema_id].name == "tetherlift.TetherState"


def test_chunks_are_zstd_compressed(mcap_path):
    summary = _summary(mcap_path)
    assert summary.chunk_indexes
    assert {c.compression for c in summary.chunk_indexes} == {"zstd"}


def test_one_state_message_per_sample_at_the_simulation_time(mcap_path, run):
    tr = run.trajectory
    messages = _messages(mcap_path, "/tether/state")
    assert len(messages) == tr.t_s.size
    counts = _summary(mcap_path).statistics.channel_message_counts
    assert counts[messages[0][0].id] == tr.t_s.size
    log_times = np.array([m.log_time for _, m in messages])
    assert np.all(np.diff(log_times) >= 0)
    assert log_times[-1] > log_times[0]
    assert all(m.log_time == m.publish_time for _, m in messages)
    np.testing.assert_array_equal(log_times, [round(t * 1e9) for t in tr.t_s])
    first = json.loads(messages[0][1].data)
    assert set(first) == set(schema.STATE_FIELDS)


def test_state_series_round_trip(mcap_path, run):
    series = read_state_series(mcap_path)
    expected = run.trajectory.as_dict()
    assert set(series) == set(expected)
    np.testing.assert_array_equal(series["t_s"], expected["t_s"])
    for name, values in expected.items():
        np.testing.assert_allclose(series[name], values, rtol=1e-9, atol=1e-12, err_msg=name)


def test_state_series_of_a_file_written_elsewhere(tmp_path):
    """Another writer's file, with the mcap library: two chunks, messages out of log-time
    order, ``null``, and a field that only the later samples have. Read back in log-time
    order (ties in file order), one value a sample in every column, NaN where there is none."""
    path = tmp_path / "other.mcap"
    with open(path, "wb") as stream:
        writer = Writer(stream, chunk_size=64)  # a few messages a chunk
        writer.start()
        schema_id = writer.register_schema("s", "jsonschema", b"{}")
        channel = writer.register_channel("/tether/state", "json", schema_id)
        other = writer.register_channel("/elsewhere", "json", schema_id)
        samples = [(3, {"t_s": 3.0, "R_km": None, "extra": 30.0}), (1, {"t_s": 1.0, "R_km": 7.0}),
                   (2, {"t_s": 2.0, "R_km": 8.0}), (3, {"t_s": 3.5, "extra": 35.0})]  # fmt: skip
        for log_time, sample in samples:
            data = json.dumps(sample).encode()
            writer.add_message(channel, log_time, data, log_time)
            writer.add_message(other, log_time, b'{"t_s": -1}', log_time)
        writer.finish()
    series = read_state_series(path)
    np.testing.assert_array_equal(series["t_s"], [1.0, 2.0, 3.0, 3.5])
    np.testing.assert_array_equal(series["R_km"], [7.0, 8.0, np.nan, np.nan])
    np.testing.assert_array_equal(series["extra"], [np.nan, np.nan, 30.0, 35.0])
    assert list(series)[: len(schema.STATE_FIELDS)] == list(schema.STATE_FIELDS)
    assert all(v.shape == (4,) for v in series.values())


def test_exact_state_values_when_asked(run, circular_system, tmp_path):
    path = write_mcap_file(
        tmp_path / "exact.mcap", run, circular_system, run_id="r", significant_digits=None
    )
    series = read_state_series(path)
    for name, values in run.trajectory.as_dict().items():
        np.testing.assert_array_equal(series[name], values, err_msg=name)


def test_release_message(mcap_path, run):
    messages = _messages(mcap_path, "/tether/release")
    assert len(messages) == 1
    message = messages[0][1]
    assert message.log_time == message.publish_time == round(run.release_time_s * 1e9)
    release = read_release(mcap_path)
    assert release is not None
    for name, value in run.metrics().items():
        assert release[name] == pytest.approx(value, rel=1e-12, nan_ok=True), name
    np.testing.assert_allclose(release["position_km"], run.release_position_km, rtol=1e-12)
    np.testing.assert_allclose(release["velocity_kms"], run.release_velocity_kms, rtol=1e-12)
    assert release["apogee_gain_km"] > 0.0 and release["delta"] > 0.0


def test_scene_messages(mcap_path, run, circular_system):
    tr = run.trajectory
    (_, static), *rest = _messages(mcap_path, "/scene/static")
    assert not rest
    earth, track = json.loads(static.data)["entities"]
    assert earth["id"] == "earth" and earth["frame_id"] == "inertial"
    unit = scene.SCENE_UNIT_KM
    assert earth["spheres"][0]["size"]["x"] * unit == pytest.approx(2 * 6378.137)
    assert track["lines"][0]["type"] == 0 and len(track["lines"][0]["points"]) > 10

    bodies = _messages(mcap_path, "/scene/bodies")
    assert 2 <= len(bodies) <= 1000
    last = json.loads(bodies[-1][1].data)
    assert bodies[-1][1].log_time == round(tr.t_s[-1] * 1e9)
    by_id = {e["id"]: e for e in last["entities"]}
    assert set(by_id) == {"orbiter", "payload", "tether"}
    positions = tl.body_positions_km(
        tr.R_km, tr.theta_rad, tr.alpha_rad, tr.gamma_rad, tr.length_km, circular_system
    )
    payload = by_id["payload"]["spheres"][0]["pose"]["position"]
    np.testing.assert_allclose(
        np.array([payload["x"], payload["y"], payload["z"]]) * unit,
        positions["payload"][-1],
        atol=1e-3,
    )
    end_a, end_b = by_id["tether"]["lines"][0]["points"]
    length = math.dist(end_a.values(), end_b.values()) * unit
    assert length == pytest.approx(tr.length_km[-1], abs=1e-2)
    stamp = by_id["tether"]["timestamp"]
    assert stamp["sec"] * 10**9 + stamp["nsec"] == bodies[-1][1].log_time

    (_, orbit), *rest = _messages(mcap_path, "/scene/release_orbit")
    assert not rest
    assert orbit.log_time == round(run.release_time_s * 1e9)
    assert len(json.loads(orbit.data)["entities"][0]["lines"][0]["points"]) == 361


def test_scene_frames_are_bounded(run, circular_system, tmp_path):
    path = write_mcap_file(
        tmp_path / "a.mcap", run, circular_system, run_id="r", max_scene_frames=50
    )
    bodies = _messages(path, "/scene/bodies")
    assert 40 <= len(bodies) <= 50
    assert bodies[-1][1].log_time == round(run.trajectory.t_s[-1] * 1e9)


def test_metadata(mcap_path, run):
    with open(mcap_path, "rb") as stream:
        records = {m.name: m.metadata for m in make_reader(stream).iter_metadata()}
    assert records["run"] == {"run_id": "run-15", "status": "released", "status_reason": ""}
    config = {k: json.loads(v) for k, v in records["run_config"].items()}
    assert config == RUN_CONFIG


def test_metadata_of_non_json_config_values(run, circular_system, tmp_path):
    path = tmp_path / "c.mcap"
    write_mcap_file(path, run, circular_system, run_id="c", run_config=EXOTIC_CONFIG)
    with open(path, "rb") as stream:
        records = {m.name: m.metadata for m in make_reader(stream).iter_metadata()}
    config = {k: json.loads(v) for k, v in records["run_config"].items()}
    assert config == {"rate": 1.5, "n": 3, "roll": [0, 30], "set": [2]}


def test_not_released_run_has_no_release(run, circular_system, tmp_path):
    not_released = dataclasses.replace(
        run,
        status=tl.NO_RELEASE,
        status_reason="timeout",
        release_time_s=math.nan,
        release_position_km=None,
        release_velocity_kms=None,
    )
    path = write_mcap_file(tmp_path / "n.mcap", not_released, circular_system, run_id="n")
    assert read_release(path) is None
    assert _messages(path, "/scene/release_orbit") == []
    assert len(_messages(path, "/tether/state")) == run.trajectory.t_s.size


def test_write_run_into_an_open_writer(run, circular_system, tmp_path):
    path = tmp_path / "open.mcap"
    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start()
        write_run(
            writer,
            run.trajectory,
            circular_system,
            run_id="open",
            status=run.status,
            release=None,
        )
        writer.finish()
    assert len(read_state_series(path)["t_s"]) == run.trajectory.t_s.size


def _leftovers(directory):
    return sorted(p.name for p in directory.iterdir())


def test_bad_trajectory_leaves_nothing(run, circular_system, tmp_path):
    tr = run.trajectory
    bad = dataclasses.replace(run, trajectory=dataclasses.replace(tr, R_km=tr.R_km[:-1]))
    with pytest.raises(ValueError, match="trajectory fields"):
        write_mcap_file(tmp_path / "bad.mcap", bad, circular_system, run_id="bad")
    assert _leftovers(tmp_path) == []


def test_failure_midway_leaves_nothing_and_keeps_an_old_file(
    run, circular_system, tmp_path, monkeypatch
):
    path = tmp_path / "trajectory.mcap"
    path.write_bytes(b"old")

    def failing_compress(data):
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(pack, "_ZSTD", type("Z", (), {"compress": staticmethod(failing_compress)}))
    with pytest.raises(RuntimeError, match="disk on fire"):
        write_mcap_file(path, run, circular_system, run_id="r")
    assert _leftovers(tmp_path) == ["trajectory.mcap"]
    assert path.read_bytes() == b"old"


def test_no_trajectory_is_an_error(run, circular_system, tmp_path):
    bare = dataclasses.replace(run, trajectory=None)
    with pytest.raises(ValueError, match="no trajectory"):
        write_mcap_file(tmp_path / "x.mcap", bare, circular_system, run_id="x")
    assert _leftovers(tmp_path) == []


def test_bulk_messages_are_the_dict_built_ones(mcap_path, run, circular_system):
    """The per-frame messages formatted in bulk are exactly those the dict helpers build."""
    tr = run.trajectory
    body = max(0.05 * circular_system.max_length_km, 1.0) / scene.SCENE_UNIT_KM
    bodies = _messages(mcap_path, "/scene/bodies")
    transforms = _messages(mcap_path, TRANSFORM_TOPIC)
    positions = tl.body_positions_km(
        tr.R_km, tr.theta_rad, tr.alpha_rad, tr.gamma_rad, tr.length_km, circular_system
    )
    index = {round(t * 1e9): i for i, t in enumerate(tr.t_s)}
    for (_, bodies_msg), (_, transform_msg) in zip(bodies[::37], transforms[::37], strict=True):
        i = index[bodies_msg.log_time]
        orbiter = positions["orbiter"][i] / scene.SCENE_UNIT_KM
        payload = positions["payload"][i] / scene.SCENE_UNIT_KM
        t_ns = bodies_msg.log_time
        assert json.loads(bodies_msg.data) == fox.bodies_message(t_ns, orbiter, payload, body)
        q = scene.local_frame_quaternions(np.array([tr.theta_rad[i]]))[0]
        assert json.loads(transform_msg.data) == fox.frame_transform(t_ns, orbiter, q)


def _rotate(q, v):
    x, y, z, w = q
    u = np.array([x, y, z])
    return v + 2 * w * np.cross(u, v) + 2 * np.cross(u, np.cross(u, v))


def test_frame_transforms_follow_the_orbiter_with_the_local_vertical_up(
    mcap_path, run, circular_system
):
    """``/tf``: frame ``orbiter`` at the orbiter's position (Eq. 5 geometry), its ``z`` the local
    vertical, ``x`` along-track, ``y`` the orbit normal, at every ``/scene/bodies`` instant."""
    tr = run.trajectory
    transforms = _messages(mcap_path, TRANSFORM_TOPIC)
    bodies = _messages(mcap_path, "/scene/bodies")
    assert [m.log_time for _, m in transforms] == [m.log_time for _, m in bodies]
    positions = tl.body_positions_km(
        tr.R_km, tr.theta_rad, tr.alpha_rad, tr.gamma_rad, tr.length_km, circular_system
    )
    index = {round(t * 1e9): i for i, t in enumerate(tr.t_s)}
    for _, message in transforms[::11]:
        tf = json.loads(message.data)
        i = index[message.log_time]
        assert (tf["parent_frame_id"], tf["child_frame_id"]) == ("inertial", "orbiter")
        position = np.array([tf["translation"][a] for a in "xyz"]) * scene.SCENE_UNIT_KM
        np.testing.assert_allclose(position, positions["orbiter"][i], atol=1e-3)  # 1 m
        q = np.array([tf["rotation"][a] for a in "xyzw"])
        assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-8)
        theta = tr.theta_rad[i]
        up = np.array([0.0, np.cos(theta), np.sin(theta)])
        along = np.array([0.0, -np.sin(theta), np.cos(theta)])
        np.testing.assert_allclose(_rotate(q, np.array([0.0, 0, 1])), up, atol=1e-8)
        np.testing.assert_allclose(_rotate(q, np.array([1.0, 0, 0])), along, atol=1e-8)
        np.testing.assert_allclose(_rotate(q, np.array([0.0, 1, 0])), [1.0, 0, 0], atol=1e-8)


def test_any_extra_trajectory_field_is_a_state_field(run, circular_system, tmp_path):
    """The tension, and a field added to the trajectory later (here ``reel_speed_mps``), are
    in the schema and every message, without an edit to the sink."""
    extended = _with_reel_speed(run)
    path = write_mcap_file(tmp_path / "t.mcap", extended, circular_system, run_id="t")
    summary = _summary(path)
    state = next(c for c in summary.channels.values() if c.topic == "/tether/state")
    properties = json.loads(summary.schemas[state.schema_id].data)["properties"]
    assert properties["tension_N"]["description"] == "Tether tension, N"
    assert "reel_speed_mps" in properties
    series = read_state_series(path)
    np.testing.assert_allclose(series["tension_N"], run.trajectory.tension_N, rtol=1e-9)
    np.testing.assert_allclose(
        series["reel_speed_mps"], extended.trajectory.reel_speed_mps, rtol=1e-9
    )


def test_non_finite_values_are_null(run, circular_system, tmp_path):
    tr = run.trajectory
    gamma = tr.gamma_rad.copy()
    gamma[3] = math.nan
    damaged = dataclasses.replace(run, trajectory=dataclasses.replace(tr, gamma_rad=gamma))
    path = write_mcap_file(tmp_path / "nan.mcap", damaged, circular_system, run_id="nan")
    (_, message) = _messages(path, "/tether/state")[3]
    assert json.loads(message.data)["gamma_rad"] is None
    series = read_state_series(path)
    assert math.isnan(series["gamma_rad"][3]) and np.isfinite(series["gamma_rad"][4])


def _with_reel_speed(run):
    """The run with a trajectory that also has a field the sinks have never seen."""

    @dataclasses.dataclass(frozen=True)
    class WithReelSpeed(tl.Trajectory):
        reel_speed_mps: np.ndarray = None

    tr = run.trajectory
    speed = 50.0 + tr.length_km * 0.3
    return dataclasses.replace(run, trajectory=WithReelSpeed(**tr.as_dict(), reel_speed_mps=speed))


def test_foxglove_layout_follows_the_orbiter_and_plots_the_state():
    from pipeline.sinks.mcap import FOXGLOVE_LAYOUT

    layout = json.loads(FOXGLOVE_LAYOUT.read_text())
    configs = layout["configById"]
    panels3d = [c for k, c in configs.items() if k.startswith("3D!")]
    assert any(c.get("followTf") == "orbiter" for c in panels3d)
    plotted = {p["value"] for k, c in configs.items() if k.startswith("Plot!") for p in c["paths"]}
    assert any(path.startswith("/tether/state.alpha_rad") for path in plotted)
    assert any(path.startswith("/tether/state.length_km") for path in plotted)


def test_a_damaged_file_is_told_from_a_whole_one(mcap_path, tmp_path):
    sink = SINKS["mcap"]
    assert sink.is_complete(mcap_path)
    data = mcap_path.read_bytes()
    for name, damaged in (("truncated", data[: len(data) // 2]), ("empty", b""),
                          ("foreign", b"PAR1" + data[4:])):  # fmt: skip
        (tmp_path / name).write_bytes(damaged)
        assert not sink.is_complete(tmp_path / name), name


# --- the numbers' formatting (fixed-width fields written in bulk) ------------------------------

_EDGE_VALUES = [
    0.0, -0.0, 1.0, -1.0, 0.5e-6, 1.5e-6, -0.0000001, 0.0078125, 2.5, 0.125, 1234567.5,
    9.9999999999, 9.99999999995, 0.00099999999999, 1e-4, 1e-5, 1e10, 9999999999.5, 7516.0,
    123456789012345.0, 1e300, -1e-300, 5e-324, 1e-99, 1e99, math.pi, -math.e,
]  # fmt: skip


def _values(seed: int = 7, n: int = 5000) -> np.ndarray:
    rng = np.random.default_rng(seed)
    spread = rng.standard_normal(n) * 10.0 ** rng.integers(-12, 12, n)
    return np.concatenate([spread, _EDGE_VALUES])


def _fields_text(fields) -> list[str]:
    return [bytes(row).decode().strip() for row in fields]


@pytest.mark.parametrize("decimals", [6, 9])
def test_fixed_fields_are_what_percent_writes(decimals):
    values = _values()
    values = values[np.abs(values) < 1e12]
    expected = [f"{v:.{decimals}f}" for v in values.tolist()]  # what "%.6f" % v writes
    assert _fields_text(numbers.fixed(values, decimals)) == expected


def test_significant_fields_hold_the_values_percent_g_writes():
    """``%.10g``'s value (the same decimal, so the same float read back), in exponent form."""
    values = _values(seed=11)
    got = [float(t) for t in _fields_text(numbers.significant(values, 10))]
    expected = [float(f"{v:.10g}") for v in values.tolist()]  # what "%.10g" % v writes
    assert got == expected
    assert [math.copysign(1, g) for g in got] == [math.copysign(1, e) for e in expected]


def test_integer_and_exact_fields():
    ints = np.array([0, 7, -7, 10**12, -(10**15), 10**17, -(10**17)])
    assert _fields_text(numbers.integers(ints)) == [f"{v:d}" for v in ints.tolist()]
    times = np.array([0.0, 20.0, 9346.40157792528, 0.1, -0.0, 1e17, 1e-7])
    assert _fields_text(numbers.exact(times)) == [repr(v) for v in times.tolist()]


def test_non_finite_fields_are_null():
    values = np.array([1.0, math.nan, math.inf, -math.inf])
    for fields in (numbers.fixed(values, 6), numbers.significant(values, 10),
                   numbers.exact(values)):  # fmt: skip
        assert _fields_text(fields)[1:] == ["null"] * 3


def test_a_channels_messages_are_rows_of_one_length(mcap_path):
    """Fixed-width fields: every message of a channel has one length (the padding is white
    space, which JSON allows)."""
    for topic in ("/tether/state", "/scene/bodies", TRANSFORM_TOPIC):
        lengths = {len(m.data) for _, m in _messages(mcap_path, topic)}
        assert len(lengths) == 1, topic
