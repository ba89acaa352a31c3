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
Numbers are right-aligned in fixed-width fields (leading spaces), so that a channel's messages
have one length and are formatted together (:mod:`.numbers`).
"""

from __future__ import annotations

import functools
import json
import math
import os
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
    release_orbit,
    scene_indices,
    trajectory_columns,
)
from . import numbers
from .pack import McapBuilder
from .scene import (
    bodies_message,
    dumps_with_points,
    entity,
    fill,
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
    #: ``topic -> (log times in ns, payloads)``: the payloads are the rows of an ``(N, length)``
    #: byte array (a channel's messages have one length: :mod:`.numbers`).
    messages: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    #: ``(name, {key: value})`` metadata records.
    metadata: list[tuple[str, dict[str, str]]] = field(default_factory=list)

    def add(self, topic: str, times_ns: Any, payloads: np.ndarray | bytes) -> None:
        """A channel's messages, all at once: their log times and payloads (an ``(N,
        length)`` byte array, or one message's bytes)."""
        if topic in self.messages:
            raise ValueError(f"the messages of {topic} are added at once")
        if isinstance(payloads, bytes):
            payloads = np.frombuffer(payloads, dtype=np.uint8)[None, :]
        times = np.asarray(times_ns, dtype=np.int64).reshape(-1)
        if payloads.ndim != 2 or payloads.shape[0] != times.size:
            raise ValueError(f"{topic}: {times.size} log times for {payloads.shape} payloads")
        self.messages[topic] = (times, payloads)

    def payloads(self, topic: str) -> list[bytes]:
        """The messages of ``topic``, one ``bytes`` each."""
        if topic not in self.messages:
            return []
        rows = self.messages[topic][1]
        data, width = rows.tobytes(), rows.shape[1]
        return [data[i : i + width] for i in range(0, rows.shape[0] * width, width)]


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
def _bodies_template(body: float) -> tuple[Any, list[int]]:
    """``/scene/bodies`` with slots for each entity's time (sec, nsec) and the two ends'
    coordinates (the spheres' centres, then the tether's ends)."""
    zero = (0.0, 0.0, 0.0)
    message = bodies_message(0, zero, zero, body)
    slots = []
    for i in range(3):  # time first, for each entity: slots 0-5
        slots += [f"entities.{i}.timestamp.sec", f"entities.{i}.timestamp.nsec"]
    for i in (0, 1):  # orbiter, payload: slots 6-11
        slots += [f"entities.{i}.spheres.0.pose.position.{a}" for a in "xyz"]
    slots += [f"entities.2.lines.0.points.{j}.{a}" for j in range(2) for a in "xyz"]  # 12-17
    return template_of(message, slots)


@functools.cache
def _transform_template() -> tuple[Any, list[int]]:
    """``/tf`` with slots for the time (0, 1), the translation (2-4) and the rotation (5-8)."""
    message = frame_transform(0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
    slots = ["timestamp.sec", "timestamp.nsec", *(f"translation.{a}" for a in "xyz"),
             *(f"rotation.{a}" for a in "xyzw")]  # fmt: skip
    return template_of(message, slots)


@functools.lru_cache(maxsize=16)
def _state_template(fields: tuple[str, ...]) -> numbers.Template:
    pieces = [b'{"' + fields[0].encode() + b'":']
    pieces += [b',"' + name.encode() + b'":' for name in fields[1:]]
    return numbers.Template([*pieces, b"}"])


def _state_messages(columns: dict[str, np.ndarray], significant_digits: int | None) -> np.ndarray:
    """One JSON object per sample, every field of the trajectory (formatted in bulk)."""
    names = tuple(columns)  # every field of the trajectory, in declaration order
    others = [name for name in names if name != "t_s"]
    table = np.column_stack([columns[name] for name in others])
    if significant_digits is None:
        values = numbers.exact(table)
    else:
        values = numbers.significant(table, significant_digits)
    values = values.reshape(table.shape[0], len(others), -1)
    fields = {name: values[:, i] for i, name in enumerate(others)}
    fields["t_s"] = numbers.exact(columns["t_s"])
    return _state_template(names).fill([fields[name] for name in names])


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
        content.add(topic, [time_ns], data)

    earth_radius = EARTH_RADIUS_KM / SCENE_UNIT_KM
    t0 = int(log_ns[0])
    static = scene_update(
        entity(t0, "earth", spheres=[sphere((0, 0, 0), 2 * earth_radius, rgba(EARTH))]),
        entity(t0, "cm_track", lines=[line([], rgba(TRACK), 1.0)]),
    )
    content.add(SCENE_STATIC_TOPIC, [t0], dumps_with_points(static, xyz["cm"][frames]))
    content.add(STATE_TOPIC, log_ns, _state_messages(columns, significant_digits))

    # The per-frame messages: each number formatted once, used wherever it appears.
    frame_ns = log_ns[frames]
    n = frame_ns.size
    sec, nsec = np.divmod(frame_ns, 1_000_000_000)
    sec, nsec = numbers.integers(sec), numbers.integers(nsec)
    orbiter = numbers.fixed(xyz["orbiter"][frames], 6).reshape(n, 3, -1)
    payload = numbers.fixed(xyz["payload"][frames], 6).reshape(n, 3, -1)
    rotation = numbers.fixed(local_frame_quaternions(columns["theta_rad"][frames]), 9)
    rotation = rotation.reshape(n, 4, -1)
    ends = [*(orbiter[:, a] for a in range(3)), *(payload[:, a] for a in range(3))]
    template, order = _bodies_template(body)
    content.add(SCENE_BODIES_TOPIC, frame_ns, fill(template, order, [sec, nsec] * 3 + ends * 2))
    template, order = _transform_template()
    transform = [sec, nsec, *ends[:3], *(rotation[:, a] for a in range(4))]
    content.add(TRANSFORM_TOPIC, frame_ns, fill(template, order, transform))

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
        conic = release_orbit(release)
        orbit = entity(t_ns, "release_orbit", lines=[line([], rgba(PAYLOAD), 1.5)])
        content.add(
            SCENE_RELEASE_ORBIT_TOPIC, [t_ns], dumps_with_points(scene_update(orbit), conic)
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
        times = content.messages[topic][0].tolist() if topic in content.messages else []
        payloads = content.payloads(topic)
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
