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
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from mcap.writer import CompressionType, Writer

import tetherlift as tl

from ...files import atomic_path
from ..scene import (
    EARTH,
    EARTH_RADIUS_KM,
    PAYLOAD,
    SCENE_UNIT_KM,
    TRACK,
    body_positions,
    release_of,
    scene_indices,
    trajectory_columns,
)
from .scene import bodies_template, entity, line, rgba, scene_update, sphere
from .schema import (
    RELEASE_SCHEMA,
    RELEASE_TOPIC,
    SCENE_BODIES_TOPIC,
    SCENE_RELEASE_ORBIT_TOPIC,
    SCENE_STATIC_TOPIC,
    STATE_FIELDS,
    STATE_SCHEMA,
    STATE_TOPIC,
    foxglove_scene_update_schema,
)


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
    xyz = body_positions(columns, system)  # scene units
    frames = set(scene_indices(t_s.size, max_scene_frames).tolist())
    body = max(0.05 * system.max_length_km, 1.0) / SCENE_UNIT_KM  # orbiter, payload diameter

    channel = {
        STATE_TOPIC: _channel(writer, STATE_TOPIC, STATE_SCHEMA),
        RELEASE_TOPIC: _channel(writer, RELEASE_TOPIC, RELEASE_SCHEMA),
    }
    scene_schema = foxglove_scene_update_schema()
    for topic in (SCENE_STATIC_TOPIC, SCENE_BODIES_TOPIC, SCENE_RELEASE_ORBIT_TOPIC):
        channel[topic] = _channel(writer, topic, scene_schema)
    sequence = dict.fromkeys(channel, 0)

    def emit(topic: str, time_ns: int, message: Mapping[str, Any]) -> None:
        data = json.dumps(message, allow_nan=False, separators=(",", ":")).encode()
        writer.add_message(channel[topic], time_ns, data, time_ns, sequence[topic])
        sequence[topic] += 1

    track = xyz["cm"][sorted(frames)]
    earth_radius = EARTH_RADIUS_KM / SCENE_UNIT_KM
    emit(
        SCENE_STATIC_TOPIC,
        log_ns[0],
        scene_update(
            entity(log_ns[0], "earth", spheres=[sphere((0, 0, 0), 2 * earth_radius, rgba(EARTH))]),
            entity(log_ns[0], "cm_track", lines=[line(track, rgba(TRACK), 1.0)]),
        ),
    )
    template_bodies = bodies_template(body)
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
            data = (template_bodies % slots).encode()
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
        orbit = entity(t_ns, "release_orbit", lines=[line(conic, rgba(PAYLOAD), 1.5)])
        emit(SCENE_RELEASE_ORBIT_TOPIC, t_ns, scene_update(orbit))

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
    with atomic_path(path) as tmp, open(tmp, "xb") as stream:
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
