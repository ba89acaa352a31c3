"""MCAP sink: one run's trajectory, its release and a Foxglove 3-D scene.

Channels (JSON messages, ``jsonschema`` schemas)
-----------------------------------------------
``/tether/state``
    ``tetherlift.TetherState``: one message per trajectory sample, every
    :class:`tetherlift.Trajectory` field.
``/tether/release``
    ``tetherlift.Release``: one message at the release (none if the payload was not released):
    release time, position and velocity, and every metric of the run.
``/scene/static``, ``/scene/bodies``, ``/scene/release_orbit``
    ``foxglove.SceneUpdate`` for Foxglove's 3-D panel, frame ``inertial`` (the paper's X-Y-Z,
    ``X`` the orbit normal), **1 unit = 1000 km** (:data:`SCENE_UNIT_KM`; the panel's default
    camera, 20 units from the origin, then shows the whole orbit). ``static`` (at the first
    sample): the Earth and the centre-of-mass track; ``bodies``: orbiter, payload and tether
    on a coarser grid of at most ``max_scene_frames`` samples (always including the last one);
    ``release_orbit`` (at the release): the payload's new orbit. Every message is complete on
    its own, so seeking shows the latest state of each topic.

Every message has ``log_time = publish_time =`` the simulation time in ns from the start of the
run. The ``run`` metadata record holds ``run_id``, ``status`` and ``status_reason``; the
``run_config`` record the run configuration, one JSON-encoded value per key. Chunks are
zstd-compressed.

State values are written with ``significant_digits`` (default 10, the integrator's relative
tolerance) significant digits, except ``t_s``; non-finite values are written as ``null``.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

import tetherlift as tl

from ._shared import atomic_target, release_of, scene_indices, trajectory_columns

STATE_TOPIC = "/tether/state"
RELEASE_TOPIC = "/tether/release"
SCENE_STATIC_TOPIC = "/scene/static"
SCENE_BODIES_TOPIC = "/scene/bodies"
SCENE_RELEASE_ORBIT_TOPIC = "/scene/release_orbit"
SCENE_UPDATE_SCHEMA = "foxglove.SceneUpdate"
FRAME_ID = "inertial"
EARTH_RADIUS_KM = 6378.137
SCENE_UNIT_KM = 1000.0  #: length of one scene unit
EARTH_RADIUS = EARTH_RADIUS_KM / SCENE_UNIT_KM

# Scene colours, (r, g, b, a) in 0-1.
EARTH = (0.16, 0.38, 0.78, 1.0)
TRACK = (0.7, 0.7, 0.7, 1.0)
ORBITER = (0.95, 0.75, 0.1, 1.0)
PAYLOAD = (0.9, 0.2, 0.2, 1.0)
TETHER = (1.0, 1.0, 1.0, 1.0)

#: Fields of a ``/tether/state`` message: those of :class:`tetherlift.Trajectory`.
STATE_FIELDS: tuple[str, ...] = tuple(tl.Trajectory.__dataclass_fields__)

_STATE_DESCRIPTIONS = {
    "t_s": "Simulation time since the start of deployment, s",
    "R_km": "Orbital radius of the centre of mass, km",
    "R_rate_kms": "Radial velocity of the centre of mass, km/s",
    "theta_rad": "True anomaly (orbital angle) of the centre of mass, rad",
    "theta_rate": "Orbital angular rate, units of the mean motion n",
    "alpha_rad": "Pitch (in-plane libration) angle, rad",
    "alpha_rate": "Pitch rate, units of the mean motion n",
    "gamma_rad": "Roll (out-of-plane libration) angle, rad",
    "gamma_rate": "Roll rate, units of the mean motion n",
    "length_km": "Deployed tether length, km",
}

_NUMBER_OR_NULL = {"type": ["number", "null"]}
_VECTOR = {"type": "array", "items": _NUMBER_OR_NULL, "minItems": 3, "maxItems": 3}

STATE_SCHEMA: dict[str, Any] = {
    "title": "tetherlift.TetherState",
    "description": "One sample of a tethered-payload run (null: not finite)",
    "type": "object",
    "properties": {
        name: {**_NUMBER_OR_NULL, "description": _STATE_DESCRIPTIONS.get(name, name)}
        for name in STATE_FIELDS
    },
    "required": list(STATE_FIELDS),
}

RELEASE_SCHEMA: dict[str, Any] = {
    "title": "tetherlift.Release",
    "description": "The payload's release: state and the run's metrics (null: not finite)",
    "type": "object",
    "properties": {
        "release_time_s": {**_NUMBER_OR_NULL, "description": "Release time, s"},
        "position_km": {**_VECTOR, "description": "Payload position at release, km (X-Y-Z)"},
        "velocity_kms": {**_VECTOR, "description": "Payload velocity at release, km/s (X-Y-Z)"},
        **{name: _NUMBER_OR_NULL for name in tl.METRIC_NAMES if name != "release_time_s"},
    },
    "required": ["release_time_s", "position_km", "velocity_kms"],
}


def _object(title: str, **properties: Any) -> dict[str, Any]:
    return {"title": title, "type": "object", "properties": properties}


def _foxglove_scene_update_schema() -> dict[str, Any]:
    """``foxglove.SceneUpdate`` as published in foxglove/schemas (``schemas/jsonschema``).

    Restricted to the primitives written here (spheres and lines); field names, types and
    titles are those of the published schema.
    """
    number, integer = {"type": "number"}, {"type": "integer"}
    nsec = {"type": "integer", "minimum": 0, "maximum": 999_999_999}
    time = _object("time", sec={"type": "integer", "minimum": 0}, nsec=nsec)
    duration = _object("duration", sec=integer, nsec=nsec)
    vector3 = _object("foxglove.Vector3", x=number, y=number, z=number)
    point3 = _object("foxglove.Point3", x=number, y=number, z=number)
    quaternion = _object("foxglove.Quaternion", x=number, y=number, z=number, w=number)
    pose = _object("foxglove.Pose", position=vector3, orientation=quaternion)
    color = _object("foxglove.Color", r=number, g=number, b=number, a=number)
    sphere = _object("foxglove.SpherePrimitive", pose=pose, size=vector3, color=color)
    line_type = {
        "title": "foxglove.LineType",
        "oneOf": [
            {"title": "LINE_STRIP", "const": 0},
            {"title": "LINE_LOOP", "const": 1},
            {"title": "LINE_LIST", "const": 2},
        ],
    }
    line = _object(
        "foxglove.LinePrimitive",
        type=line_type,
        pose=pose,
        thickness=number,
        scale_invariant={"type": "boolean"},
        points={"type": "array", "items": point3},
        color=color,
        colors={"type": "array", "items": color},
        indices={"type": "array", "items": {"type": "integer", "minimum": 0}},
    )
    key_value = _object("foxglove.KeyValuePair", key={"type": "string"}, value={"type": "string"})
    entity = _object(
        "foxglove.SceneEntity",
        timestamp=time,
        frame_id={"type": "string"},
        id={"type": "string"},
        lifetime=duration,
        frame_locked={"type": "boolean"},
        metadata={"type": "array", "items": key_value},
        spheres={"type": "array", "items": sphere},
        lines={"type": "array", "items": line},
    )
    deletion_type = {
        "title": "foxglove.SceneEntityDeletionType",
        "oneOf": [{"title": "MATCHING_ID", "const": 0}, {"title": "ALL", "const": 1}],
    }
    deletion = _object(
        "foxglove.SceneEntityDeletion", timestamp=time, type=deletion_type, id={"type": "string"}
    )
    schema = _object(
        SCENE_UPDATE_SCHEMA,
        deletions={"type": "array", "items": deletion},
        entities={"type": "array", "items": entity},
    )
    return {"$comment": "Generated by https://github.com/foxglove/schemas (subset)", **schema}


def write_run(
    writer: Writer,
    trajectory: tl.Trajectory,
    system: tl.TetherSystem,
    *,
    run_id: str,
    status: str,
    status_reason: str = "",
    metrics: Mapping[str, float] | None = None,
    run_config: Mapping[str, Any] | None = None,
    release: Mapping[str, Any] | None = None,
    max_scene_frames: int = 1000,
    significant_digits: int | None = 10,
) -> None:
    """Log one run into an open MCAP writer.

    Parameters
    ----------
    writer : mcap.writer.Writer
        A started writer (``writer.start()`` called); this function does not finish it.
    trajectory : tetherlift.Trajectory
        The sampled run.
    system : tetherlift.TetherSystem
        The tether system, for the positions of the orbiter and the payload.
    run_id, status, status_reason : str
        Identify the run and its outcome (``RunResult.status``, ``status_reason``).
    metrics : mapping of str to float, optional
        ``RunResult.metrics()``, written into the release message.
    run_config : mapping, optional
        The run's configuration, written to the ``run_config`` metadata record.
    release : mapping, optional
        ``release_time_s``, ``position_km`` and ``velocity_kms`` of the payload at the
        release; ``None`` if the payload was not released.
    max_scene_frames : int
        At most this many ``/scene/bodies`` messages.
    significant_digits : int or None
        Significant digits of the state values (not ``t_s``); ``None`` writes them exactly.

    Raises
    ------
    ValueError
        If the trajectory's fields are not 1-D arrays of one common, non-zero length.
    """
    columns = trajectory_columns(trajectory)
    t_s = columns["t_s"]
    log_ns = [_ns(t) for t in t_s]
    positions_km = tl.body_positions_km(
        columns["R_km"],
        columns["theta_rad"],
        columns["alpha_rad"],
        columns["gamma_rad"],
        columns["length_km"],
        system,
    )
    xyz = {name: p / SCENE_UNIT_KM for name, p in positions_km.items()}  # scene units
    frames = set(scene_indices(t_s.size, max_scene_frames).tolist())
    body = max(0.05 * system.max_length_km, 1.0) / SCENE_UNIT_KM  # orbiter, payload diameter

    channel = {
        STATE_TOPIC: _channel(writer, STATE_TOPIC, STATE_SCHEMA),
        RELEASE_TOPIC: _channel(writer, RELEASE_TOPIC, RELEASE_SCHEMA),
    }
    scene_schema = _foxglove_scene_update_schema()
    for topic in (SCENE_STATIC_TOPIC, SCENE_BODIES_TOPIC, SCENE_RELEASE_ORBIT_TOPIC):
        channel[topic] = _channel(writer, topic, scene_schema)
    sequence = dict.fromkeys(channel, 0)

    def emit(topic: str, time_ns: int, message: Mapping[str, Any]) -> None:
        data = json.dumps(message, allow_nan=False, separators=(",", ":")).encode()
        writer.add_message(channel[topic], time_ns, data, time_ns, sequence[topic])
        sequence[topic] += 1

    track = xyz["cm"][sorted(frames)]
    emit(
        SCENE_STATIC_TOPIC,
        log_ns[0],
        _scene_update(
            _entity(log_ns[0], "earth", spheres=[_sphere((0, 0, 0), 2 * EARTH_RADIUS, EARTH)]),
            _entity(log_ns[0], "cm_track", lines=[_line(track, TRACK, 1.0)]),
        ),
    )
    bodies_template = _bodies_template(body)
    rows = np.column_stack([columns[name] for name in STATE_FIELDS]).tolist()
    # One %-format per sample instead of a dict and json.dumps: the state channel is most of
    # the file and of the time. Non-finite values (written as null) take the slow path.
    number = "%r" if significant_digits is None else f"%.{significant_digits}g"
    template = "{" + ",".join(f'"{k}":{"%r" if k == "t_s" else number}' for k in STATE_FIELDS) + "}"
    all_finite = all(bool(np.isfinite(c).all()) for c in columns.values())
    state_channel = channel[STATE_TOPIC]
    for i, row in enumerate(rows):
        if all_finite:
            data = (template % tuple(row)).encode()
            writer.add_message(state_channel, log_ns[i], data, log_ns[i], sequence[STATE_TOPIC])
            sequence[STATE_TOPIC] += 1
        else:
            sample = {
                k: _finite(v, significant_digits) for k, v in zip(STATE_FIELDS, row, strict=True)
            }
            sample["t_s"] = float(t_s[i])
            emit(STATE_TOPIC, log_ns[i], sample)
        if i in frames:
            t_ns = log_ns[i]
            slots = {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}
            coords = (*xyz["orbiter"][i], *xyz["payload"][i])
            slots.update((f"c{k}", repr(round(float(c), 6))) for k, c in enumerate(coords))
            data = (bodies_template % slots).encode()
            writer.add_message(
                channel[SCENE_BODIES_TOPIC], t_ns, data, t_ns, sequence[SCENE_BODIES_TOPIC]
            )
            sequence[SCENE_BODIES_TOPIC] += 1
    if release is not None:
        t_ns = _ns(float(release["release_time_s"]))
        position = np.asarray(release["position_km"], dtype=float)
        velocity = np.asarray(release["velocity_kms"], dtype=float)
        message = {name: _finite(value, None) for name, value in (metrics or {}).items()}
        message.update(
            release_time_s=float(release["release_time_s"]),
            position_km=[_finite(v, None) for v in position],
            velocity_kms=[_finite(v, None) for v in velocity],
        )
        emit(RELEASE_TOPIC, t_ns, message)
        conic = tl.conic_points_km(position, velocity, tl.MU_EARTH_KM3_S2) / SCENE_UNIT_KM
        orbit = _entity(t_ns, "release_orbit", lines=[_line(conic, PAYLOAD, 1.5)])
        emit(SCENE_RELEASE_ORBIT_TOPIC, t_ns, _scene_update(orbit))

    writer.add_metadata("run", {"run_id": run_id, "status": status, "status_reason": status_reason})
    config = {str(k): json.dumps(v, default=_json_default) for k, v in (run_config or {}).items()}
    writer.add_metadata("run_config", config)


def write_mcap_file(
    path: str | os.PathLike[str],
    result: tl.RunResult,
    system: tl.TetherSystem,
    *,
    run_id: str,
    run_config: Mapping[str, Any] | None = None,
    max_scene_frames: int = 1000,
    significant_digits: int | None = 10,
) -> Path:
    """Write one run to an MCAP file, atomically.

    The file is written to a temporary name in the same directory and renamed to ``path``
    when complete; on any error the temporary file is removed and ``path`` is untouched.

    Parameters
    ----------
    path : path-like
        The MCAP file to write (replaced if it exists).
    result : tetherlift.RunResult
        The run, simulated with ``sample_dt_s`` so that it has a trajectory.
    system : tetherlift.TetherSystem
        Its tether system.
    run_id : str
        Identifier of the run.
    run_config : mapping, optional
        The run's configuration, for the ``run_config`` metadata record.
    max_scene_frames, significant_digits
        As for :func:`write_run`.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    ValueError
        If ``result`` has no trajectory.
    """
    if result.trajectory is None:
        raise ValueError(f"run {run_id!r} has no trajectory (simulate with sample_dt_s)")
    path = Path(path)
    with atomic_target(path) as tmp, open(tmp, "xb") as stream:
        writer = Writer(stream, compression=CompressionType.ZSTD)
        writer.start(profile="", library=f"tetherlift {tl.__version__}")
        write_run(
            writer,
            result.trajectory,
            system,
            run_id=run_id,
            status=result.status,
            status_reason=result.status_reason,
            metrics=result.metrics(),
            run_config=run_config,
            release=release_of(result),
            max_scene_frames=max_scene_frames,
            significant_digits=significant_digits,
        )
        writer.finish()
    return path


def read_state_series(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """Read ``/tether/state`` back: one float array per field (``null`` as NaN).

    Parameters
    ----------
    path : path-like
        An MCAP file written by :func:`write_mcap_file`.

    Returns
    -------
    dict of str to numpy.ndarray
        By :data:`STATE_FIELDS`, in sample order.
    """
    values: dict[str, list[float]] = {name: [] for name in STATE_FIELDS}
    for sample in _json_messages(path, STATE_TOPIC):
        for name in STATE_FIELDS:
            value = sample.get(name)
            values[name].append(math.nan if value is None else value)
    return {name: np.asarray(v, dtype=float) for name, v in values.items()}


def read_release(path: str | os.PathLike[str]) -> dict[str, Any] | None:
    """Read the ``/tether/release`` message back, or ``None`` if the run was not released.

    Parameters
    ----------
    path : path-like
        An MCAP file written by :func:`write_mcap_file`.

    Returns
    -------
    dict or None
        ``release_time_s``, ``position_km`` and ``velocity_kms`` (arrays of 3) and the
        metrics; ``null`` values as NaN.
    """
    for release in _json_messages(path, RELEASE_TOPIC):
        out = {k: math.nan if v is None else v for k, v in release.items()}
        for key in ("position_km", "velocity_kms"):
            out[key] = np.array([math.nan if v is None else v for v in release[key]])
        return out
    return None


def _json_messages(path: str | os.PathLike[str], topic: str) -> Iterator[dict[str, Any]]:
    """The decoded JSON messages of ``topic``, in log-time order."""
    with open(path, "rb") as stream:
        for _, _, message in make_reader(stream).iter_messages(topics=[topic]):
            yield json.loads(message.data)


def _json_default(value: Any) -> Any:
    """JSON of a configuration value json cannot encode: mappings, sequences, NumPy scalars."""
    if isinstance(value, Mapping):
        return dict(value)
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Sequence | set | frozenset) and not isinstance(value, str | bytes):
        return list(value)
    return str(value)


def _ns(t_s: float) -> int:
    return round(t_s * 1e9)


def _finite(value: float, digits: int | None) -> float | None:
    value = float(value)
    if not math.isfinite(value):
        return None
    return value if digits is None else float(f"{value:.{digits}g}")


def _channel(writer: Writer, topic: str, schema: Mapping[str, Any]) -> int:
    data = json.dumps(schema, separators=(",", ":")).encode()
    schema_id = writer.register_schema(name=schema["title"], encoding="jsonschema", data=data)
    return writer.register_channel(topic=topic, message_encoding="json", schema_id=schema_id)


def _vector(p: Sequence[float]) -> dict[str, float]:
    """A point in scene units, to 1e-6 (1 m)."""
    return {"x": round(float(p[0]), 6), "y": round(float(p[1]), 6), "z": round(float(p[2]), 6)}


def _color(rgba: Sequence[float]) -> dict[str, float]:
    return dict(zip("rgba", rgba, strict=True))


_IDENTITY_POSE = {
    "position": {"x": 0.0, "y": 0.0, "z": 0.0},
    "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
}


def _sphere(center: Sequence[float], diameter: float, rgba: Sequence[float]) -> dict[str, Any]:
    pose = {**_IDENTITY_POSE, "position": _vector(center)}
    size = {"x": diameter, "y": diameter, "z": diameter}
    return {"pose": pose, "size": size, "color": _color(rgba)}


def _line(points: Any, rgba: Sequence[float], thickness_px: float) -> dict[str, Any]:
    """A line strip, ``thickness_px`` screen pixels wide."""
    return {
        "type": 0,  # LINE_STRIP
        "pose": _IDENTITY_POSE,
        "thickness": thickness_px,
        "scale_invariant": True,
        "points": [_vector(p) for p in points],
        "color": _color(rgba),
    }


def _entity(
    time_ns: int,
    entity_id: str,
    spheres: Sequence[dict[str, Any]] = (),
    lines: Sequence[dict[str, Any]] = (),
) -> dict[str, Any]:
    return {
        "timestamp": {"sec": time_ns // 1_000_000_000, "nsec": time_ns % 1_000_000_000},
        "frame_id": FRAME_ID,
        "id": entity_id,
        "lifetime": {"sec": 0, "nsec": 0},  # until replaced
        "frame_locked": False,
        "spheres": list(spheres),
        "lines": list(lines),
    }


def _scene_update(*entities: dict[str, Any]) -> dict[str, Any]:
    return {"deletions": [], "entities": list(entities)}


def _bodies_template(body: float) -> str:
    """The JSON of a ``/scene/bodies`` message with %-slots for its time and coordinates.

    Built once per run from the same dicts as the other scene messages (so the structure
    cannot drift), then filled per frame: ``json.dumps`` of ~200 nested dicts per run was most
    of the sink's time.
    """
    zero = (0.0, 0.0, 0.0)
    message = _scene_update(
        _entity(0, "orbiter", spheres=[_sphere(zero, body, ORBITER)]),
        _entity(0, "payload", spheres=[_sphere(zero, body, PAYLOAD)]),
        _entity(0, "tether", lines=[_line([zero, zero], TETHER, 2.0)]),
    )

    def slot(k: int) -> dict[str, str]:
        return {axis: f"@c{3 * k + j}@" for j, axis in enumerate("xyz")}

    entities = message["entities"]
    for entity in entities:
        entity["timestamp"] = {"sec": "@sec@", "nsec": "@nsec@"}
    entities[0]["spheres"][0]["pose"]["position"] = slot(0)
    entities[1]["spheres"][0]["pose"]["position"] = slot(1)
    entities[2]["lines"][0]["points"] = [slot(0), slot(1)]
    text = json.dumps(message, allow_nan=False, separators=(",", ":")).replace("%", "%%")
    for name in ("sec", "nsec", *(f"c{k}" for k in range(6))):
        text = text.replace(f'"@{name}@"', f"%({name})s")
    return text
