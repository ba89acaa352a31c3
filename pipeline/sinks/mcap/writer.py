"""Writing one run to MCAP: its trajectory, its release and a Foxglove 3-D scene.

Channels (JSON messages, ``jsonschema`` schemas, :mod:`.schema`)
---------------------------------------------------------------
``/tether/state``
    ``tetherlift.TetherState``: one message per trajectory sample, every
    :class:`tetherlift.Trajectory` field.
``/tether/release``
    ``tetherlift.Release``: one message at the release (none if the payload was not released):
    release time, position and velocity, and every metric of the run.
``/scene/static``, ``/scene/bodies``, ``/scene/release_orbit``
    ``foxglove.SceneUpdate`` for Foxglove's 3-D panel (:mod:`.scene`). ``static`` (at the first
    sample): the Earth and the centre-of-mass track; ``bodies``: orbiter, payload and tether
    on a coarser grid of at most ``max_scene_frames`` samples (always including the last one);
    ``release_orbit`` (at the release): the payload's new orbit.
``/tf``
    ``foxglove.FrameTransform`` of the frame ``orbiter`` in ``inertial``, at the same instants
    as ``/scene/bodies``: the orbiter's position, and the orientation of the local frame
    (``x`` along-track, ``y`` orbit normal, ``z`` up), so that a 3-D panel can follow the
    orbiter with the local vertical up (``pipeline/sinks/mcap/foxglove_layout.json``).

Every message has ``log_time = publish_time =`` the simulation time in ns from the start of the
run. The ``run`` metadata record holds ``run_id``, ``study``, ``status`` and ``status_reason``;
the ``run_config`` record the run configuration, one JSON-encoded value per key. One
zstd-compressed chunk holds the messages in log-time order (:mod:`.pack`).

State values are written with ``significant_digits`` (default 10, the integrator's relative
tolerance) significant digits, except ``t_s``; non-finite values are written as ``null``.
"""

from __future__ import annotations

import functools
import json
import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import tetherlift as tl

from ...files import atomic_write_bytes
from ..scene import (
    EARTH,
    EARTH_RADIUS_KM,
    PAYLOAD,
    SCENE_UNIT_KM,
    TRACK,
    body_positions,
    local_frame_quaternions,
    release_of,
    scene_indices,
    trajectory_columns,
)
from .pack import McapBuilder
from .scene import (
    bodies_message,
    bulk_format,
    dumps_with_points,
    entity,
    frame_transform,
    line,
    rgba,
    scene_update,
    sphere,
    template_of,
)
from .schema import (
    RELEASE_SCHEMA,
    RELEASE_TOPIC,
    SCENE_BODIES_TOPIC,
    SCENE_RELEASE_ORBIT_TOPIC,
    SCENE_STATIC_TOPIC,
    STATE_FIELDS,
    STATE_TOPIC,
    TRANSFORM_TOPIC,
    foxglove_frame_transform_schema,
    foxglove_scene_update_schema,
    state_schema,
)


@dataclass
class McapContent:
    """A run's channels and messages, before they are packed into a file."""

    #: ``topic -> (schema name, schema JSON)``, in channel order.
    schemas: dict[str, tuple[str, bytes]] = field(default_factory=dict)
    #: ``topic -> (log times in ns, JSON payloads)``.
    messages: dict[str, tuple[list[int], list[bytes]]] = field(default_factory=dict)
    #: ``(name, {key: value})`` metadata records.
    metadata: list[tuple[str, dict[str, str]]] = field(default_factory=list)

    def add(self, topic: str, times_ns: Sequence[int], payloads: list[bytes]) -> None:
        known_times, known = self.messages.setdefault(topic, ([], []))
        known_times.extend(int(t) for t in times_ns)
        known.extend(payloads)


@functools.lru_cache(maxsize=16)
def _channels(state_fields: tuple[str, ...] = STATE_FIELDS) -> dict[str, tuple[str, bytes]]:
    """``topic -> (schema name, schema JSON)`` of every channel, made once per field set."""
    scene = foxglove_scene_update_schema()
    schemas = {
        STATE_TOPIC: state_schema(state_fields),
        RELEASE_TOPIC: RELEASE_SCHEMA,
        SCENE_STATIC_TOPIC: scene,
        SCENE_BODIES_TOPIC: scene,
        SCENE_RELEASE_ORBIT_TOPIC: scene,
        TRANSFORM_TOPIC: foxglove_frame_transform_schema(),
    }
    return {
        topic: (schema["title"], json.dumps(schema, separators=(",", ":")).encode())
        for topic, schema in schemas.items()
    }


@functools.cache
def _bodies_template(body: float) -> tuple[str, list[int]]:
    """``/scene/bodies`` with slots for the time (sec, nsec, three times: one per entity)
    and the two ends' coordinates."""
    zero = (0.0, 0.0, 0.0)
    message = bodies_message(0, zero, zero, body)
    slots = []
    for i in range(3):  # time first, for each entity: columns 0, 1
        slots += [(f"entities.{i}.timestamp.sec", "d"), (f"entities.{i}.timestamp.nsec", "d")]
    for i in (0, 1):  # orbiter, payload
        slots += [(f"entities.{i}.spheres.0.pose.position.{a}", "f") for a in "xyz"]
    slots += [(f"entities.2.lines.0.points.{j}.{a}", "f") for j in range(2) for a in "xyz"]
    return template_of(message, slots)


@functools.cache
def _transform_template() -> tuple[str, list[int]]:
    message = frame_transform(0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
    slots = [("timestamp.sec", "d"), ("timestamp.nsec", "d")]
    slots += [(f"translation.{a}", "f") for a in "xyz"]
    slots += [(f"rotation.{a}", "q") for a in "xyzw"]
    return template_of(message, slots)


_NON_FINITE = re.compile(r":-?(?:nan|inf)(?=[,}])")


def _state_messages(columns: dict[str, np.ndarray], significant_digits: int | None) -> list[bytes]:
    """One JSON object per sample, every :data:`STATE_FIELDS` (one ``%`` call for all)."""
    number = "%r" if significant_digits is None else f"%.{significant_digits}g"
    fields = list(columns)  # every field of the trajectory, in declaration order
    template = "{" + ",".join(f'"{k}":{"%r" if k == "t_s" else number}' for k in fields) + "}"
    table = np.column_stack([columns[name] for name in fields])
    n = table.shape[0]
    text = "\n".join([template] * n) % tuple(table.ravel().tolist())
    if not np.isfinite(table).all():
        text = _NON_FINITE.sub(":null", text)
    return [m.encode() for m in text.split("\n")]


def _time_columns(times_ns: np.ndarray) -> list[np.ndarray]:
    return [times_ns // 1_000_000_000, times_ns % 1_000_000_000]


def run_content(
    trajectory: tl.Trajectory,
    system: tl.TetherSystem,
    *,
    run_id: str,
    status: str,
    status_reason: str = "",
    study: str = "",
    metrics: Mapping[str, float] | None = None,
    run_config: Mapping[str, Any] | None = None,
    release: Mapping[str, Any] | None = None,
    max_scene_frames: int = 1000,
    significant_digits: int | None = 10,
) -> McapContent:
    """A run's channels, messages and metadata (see the module docstring).

    Raises
    ------
    ValueError
        If the trajectory's fields are not 1-D arrays of one common, non-zero length.
    """
    columns = trajectory_columns(trajectory)
    t_s = columns["t_s"]
    log_ns = np.round(t_s * 1e9).astype(np.int64)
    xyz = body_positions(columns, system)  # scene units
    frames = scene_indices(t_s.size, max_scene_frames)
    body = max(0.05 * system.max_length_km, 1.0) / SCENE_UNIT_KM  # orbiter, payload diameter
    content = McapContent(schemas=dict(_channels(tuple(columns))))

    def emit(topic: str, time_ns: int, message: Mapping[str, Any]) -> None:
        data = json.dumps(message, allow_nan=False, separators=(",", ":")).encode()
        content.add(topic, [time_ns], [data])

    earth_radius = EARTH_RADIUS_KM / SCENE_UNIT_KM
    t0 = int(log_ns[0])
    static = scene_update(
        entity(t0, "earth", spheres=[sphere((0, 0, 0), 2 * earth_radius, rgba(EARTH))]),
        entity(t0, "cm_track", lines=[line([], rgba(TRACK), 1.0)]),
    )
    content.add(SCENE_STATIC_TOPIC, [t0], [dumps_with_points(static, xyz["cm"][frames])])
    content.add(STATE_TOPIC, log_ns.tolist(), _state_messages(columns, significant_digits))

    frame_ns = log_ns[frames]
    orbiter, payload = xyz["orbiter"][frames], xyz["payload"][frames]
    sec, nsec = _time_columns(frame_ns)
    template, order = _bodies_template(body)
    coords = [orbiter[:, 0], orbiter[:, 1], orbiter[:, 2], payload[:, 0], payload[:, 1],
              payload[:, 2]]  # fmt: skip
    body_columns = [sec, nsec] * 3 + coords + coords
    content.add(SCENE_BODIES_TOPIC, frame_ns.tolist(), bulk_format(template, order, body_columns))

    rotation = local_frame_quaternions(columns["theta_rad"][frames])
    template, order = _transform_template()
    transform_columns = [sec, nsec, *orbiter.T, *rotation.T]
    content.add(TRANSFORM_TOPIC, frame_ns.tolist(), bulk_format(template, order, transform_columns))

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
        orbit = entity(t_ns, "release_orbit", lines=[line([], rgba(PAYLOAD), 1.5)])
        content.add(
            SCENE_RELEASE_ORBIT_TOPIC, [t_ns], [dumps_with_points(scene_update(orbit), conic)]
        )

    run = {"run_id": run_id, "status": status, "status_reason": status_reason}
    if study:
        run["study"] = study
    content.metadata.append(("run", run))
    config = {str(k): json.dumps(v, default=_json_default) for k, v in (run_config or {}).items()}
    content.metadata.append(("run_config", config))
    return content


def pack(content: McapContent) -> bytes:
    """The MCAP file of ``content`` (:class:`.pack.McapBuilder`)."""
    builder = McapBuilder(profile="", library=f"tetherlift {tl.__version__}")
    schema_ids: dict[str, int] = {}
    channel_ids = {}
    for topic, (title, schema) in content.schemas.items():
        if title not in schema_ids:
            schema_ids[title] = builder.add_schema(title, "jsonschema", schema)
        channel_ids[topic] = builder.add_channel(topic, schema_ids[title], "json")
    for topic, (times, payloads) in content.messages.items():
        builder.add_messages(channel_ids[topic], times, payloads)
    for name, metadata in content.metadata:
        builder.add_metadata(name, metadata)
    return builder.to_bytes()


def write_run(writer: Any, trajectory: tl.Trajectory, system: tl.TetherSystem, **kwargs: Any):
    """Log one run into an open ``mcap.writer.Writer`` (started; not finished here).

    The same content as :func:`write_mcap_file`, one ``add_message`` call per message: for
    a file that holds more than one run. Keyword arguments are those of :func:`run_content`.
    """
    content = run_content(trajectory, system, **kwargs)
    schema_ids: dict[str, int] = {}
    for topic, (title, schema) in content.schemas.items():
        if title not in schema_ids:
            schema_ids[title] = writer.register_schema(
                name=title, encoding="jsonschema", data=schema
            )
        channel = writer.register_channel(
            topic=topic, message_encoding="json", schema_id=schema_ids[title]
        )
        times, payloads = content.messages.get(topic, ([], []))
        for sequence, (time_ns, data) in enumerate(zip(times, payloads, strict=True)):
            writer.add_message(channel, time_ns, data, time_ns, sequence)
    for name, metadata in content.metadata:
        writer.add_metadata(name, metadata)


def write_mcap_file(
    path: str | os.PathLike[str],
    result: tl.RunResult,
    system: tl.TetherSystem,
    *,
    run_id: str,
    study: str = "",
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
    run_id, study : str
        Identify the run.
    run_config : mapping, optional
        The run's configuration, for the ``run_config`` metadata record.
    max_scene_frames, significant_digits
        As for :func:`run_content`.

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
    content = run_content(
        result.trajectory,
        system,
        run_id=run_id,
        status=str(result.status),
        status_reason=result.status_reason,
        study=study,
        metrics=result.metrics(),
        run_config=run_config,
        release=release_of(result),
        max_scene_frames=max_scene_frames,
        significant_digits=significant_digits,
    )
    return atomic_write_bytes(path, pack(content))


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
