"""Rerun sink: one run as a Rerun recording (``recording.rrd``) that tells the run's story.

Opened in the Rerun viewer, a recording shows, without touching anything: the orbit with the
Earth, the centre-of-mass track and both bodies; the tether in the orbiting local-vertical
frame, seen from the side (pitch) and along the track (roll); pitch and roll, tether length
and pitch rate over the whole run (one sample per trajectory sample), the release marked on
each; what the run was (its parameters and outcome, as a document and as recording
properties); and, after the release, the payload leaving on its new orbit. It plays in about
a minute (:func:`pipeline.sinks.scene.playback_speed`).

Timeline ``sim_time``: the simulation time, a duration from the start of the run.

Entities (:class:`EntityPaths`; the scene in the paper's inertial X-Y-Z frame, ``X`` the
orbit normal, shown up, **1 scene unit = 1000 km**; the local frame in km)

``/world/earth``, ``/world/cm_track``
    Static: the Earth (ellipsoid) and the centre-of-mass track over the run.
``/world/orbiter``, ``/world/payload``, ``/world/tether``
    The two ends (points) and the tether (a line between them), on a coarser grid of at most
    ``max_scene_frames`` samples that always includes the last one; after the release the
    tether is cleared and both bodies move on their two-body orbits.
``/world/release_orbit``
    From the release on, the payload's new orbit (a line strip).
``/local/...``
    The tether in the local frame (``x`` along-track, ``y`` orbit normal, ``z`` up; the
    orbiter at the origin), with the local vertical, the along-track direction and the
    direction of the Earth as guides.
``/series/attitude_deg/{pitch,roll}``, ``/series/length_km``, ``/series/pitch_rate_n``
    Time series; ``.../release`` marks each at the release. Any :class:`tetherlift.Trajectory`
    field beyond the core ones (e.g. ``tension_N``) gets ``/series/<field>`` and a view.
``/events``
    Text log at the end of deployment and at the release (ticks on the timeline).
``/run``
    A markdown document: the run's parameters and outcome.

Recording properties: ``run`` (run id, study, status, status reason, even when empty),
``parameters`` (the run config, dotted names) and ``metrics``; the recording name is
:func:`pipeline.sinks.scene.recording_name` (study and the values that tell the run apart).

Everything is built as :class:`rerun.chunk.Chunk` columns from Arrow arrays (no per-sample
log call, no archetype conversion of the data), one chunk per entity and kind of data (30 a
run; a moving or one-row entity carries its style in its first row), and encoded without a
recording stream, with a blueprint encoded once per layout (:mod:`.rerun_compat`).
"""

from __future__ import annotations

import functools
import math
import os
import uuid
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb
from rerun.chunk import Chunk

import tetherlift as tl

from ..files import atomic_write_bytes
from . import BUILTIN_FILES, rerun_compat, rrd_file
from .scene import (
    EARTH,
    EARTH_RADIUS_KM,
    GUIDE,
    ORBITER,
    PAYLOAD,
    RELEASE,
    ROLL,
    SCENE_FRAMES,
    SCENE_UNIT_KM,
    TETHER,
    TRACK,
    body_positions,
    extra_fields,
    field_label,
    motion_after_release,
    playback_speed,
    recording_name,
    release_of,
    release_orbit,
    run_parameters,
    scene_indices,
    tether_in_local_frame_km,
    trajectory_columns,
)

APPLICATION_ID = "tetherlift"
TIMELINE = "sim_time"


#: The series of one run's recording: kind -> the view (entity group) it is drawn in.
SINGLE_GROUPS = {
    "pitch": "attitude_deg", "roll": "attitude_deg", "length": "length_km",
    "pitch_rate": "pitch_rate_n",
}  # fmt: skip
#: In a comparison, every kind has a view of its own, holding that series of every run.
COMPARISON_GROUPS = {
    "pitch": "pitch_deg",
    "roll": "roll_deg",
    "length": "length_km",
    "pitch_rate": "pitch_rate_n",
}


@dataclass(frozen=True)
class EntityPaths:
    """Where a run's entities go. A comparison puts several runs side by side, each under
    ``/runs/KEY``, and overlays their series in one view per kind (``key`` set)."""

    world: str = "/world"
    local: str = "/local"
    events: str = "/events"
    document: str = "/run"
    key: str = ""  #: the run's key in a comparison ("" in a single-run recording)
    label: str = ""  #: the run's name in series legends (comparison)
    colour: tuple[int, int, int] | None = None  #: one colour for all its series (comparison)

    @classmethod
    def for_comparison(cls, key: str, label: str, colour: tuple[int, int, int]) -> EntityPaths:
        root = f"/runs/{key}"
        return cls(f"{root}/world", f"{root}/local", f"{root}/events", f"{root}/run", key,
                   label, colour)  # fmt: skip

    def series(self, kind: str) -> str:
        """``/series/attitude_deg/pitch`` (one run), ``/series/pitch_deg/KEY`` (comparison);
        a trajectory field beyond the core ones: ``/series/FIELD/FIELD`` or ``.../KEY``."""
        if self.key:
            return f"/series/{COMPARISON_GROUPS.get(kind, kind)}/{self.key}"
        return f"/series/{SINGLE_GROUPS.get(kind, kind)}/{kind}"

    def marker(self, kind: str) -> str:
        """The release marker on that series."""
        return f"{self.series(kind)}_release"


# --- the recording's data --------------------------------------------------------------------
#
# Chunks are built from Arrow arrays made here from NumPy (the SDK's archetype conversion of a
# column costs 50-100 us, more than the data). Each entity has one chunk for its static data
# and one for its data in time; an entity that moves (a body, the tether) or appears once (the
# released orbit, a release marker) carries its style in its first row instead of a static
# chunk: a latest-at query finds it there for every later row, and the file has fewer chunks
# (the SDK's cost of a file is mostly per chunk).

_COMPONENT_TYPES = rr.components
_POSITION = _COMPONENT_TYPES.Position3DBatch._ARROW_DATATYPE  # fixed_size_list<f32>[3]
_STRIP = _COMPONENT_TYPES.LineStrip3DBatch._ARROW_DATATYPE  # list<fixed_size_list<f32>[3]>
_COLOR = _COMPONENT_TYPES.ColorBatch._ARROW_DATATYPE  # u32, 0xRRGGBBAA
_RADIUS = _COMPONENT_TYPES.RadiusBatch._ARROW_DATATYPE  # f32, negative: ui points
_SCALAR = _COMPONENT_TYPES.ScalarBatch._ARROW_DATATYPE  # f64


class _Column:
    """A component column as ``Chunk.from_columns`` takes it (the SDK's ``ComponentColumn``
    interface): a descriptor and a list array with one entry (or null) per row."""

    def __init__(self, descriptor: Any, array: pa.Array):
        self.descriptor, self.array = descriptor, array

    def component_descriptor(self) -> Any:
        return self.descriptor

    def as_arrow_array(self) -> pa.Array:
        return self.array


@functools.cache
def _descriptor(archetype: type, component: str) -> Any:
    return getattr(archetype, f"descriptor_{component}")()


@functools.lru_cache(maxsize=64)
def _unit_offsets(rows: int) -> pa.Array:
    return pa.array(np.arange(rows + 1, dtype=np.int32))


def _each_row(archetype: type, component: str, values: pa.Array) -> _Column:
    """One instance of ``values`` per row (a null value: nothing in that row).

    A row with nothing is a null list of length zero: the instances themselves are never
    null (Rerun's components are not nullable; ``rerun rrd verify`` rejects a null inside)."""
    if not values.null_count:
        array = pa.ListArray.from_arrays(_unit_offsets(len(values)), values)
    else:
        valid = values.is_valid().to_numpy(zero_copy_only=False)
        offsets = pa.array(np.concatenate([[0], np.cumsum(valid)]).astype(np.int32))
        array = pa.ListArray.from_arrays(offsets, values.filter(valid), mask=pa.array(~valid))
    return _Column(_descriptor(archetype, component), array)


@functools.lru_cache(maxsize=256)
def _first_row(archetype: type, component: str, value: Any, rows: int) -> _Column:
    """``value`` (one instance: a colour, or a radius in ui points) in the first of ``rows``
    rows, null in the others."""
    values = _color(value) if component == "colors" else _ui_radius(value)
    offsets = pa.array(np.minimum(np.arange(rows + 1), 1).astype(np.int32))
    mask = pa.array(np.arange(rows) > 0)
    array = pa.ListArray.from_arrays(offsets, values, mask=mask)
    return _Column(_descriptor(archetype, component), array)


def _points(xyz: np.ndarray) -> pa.Array:
    """``(N, 3)`` positions as N Position3D."""
    flat = pa.array(np.ascontiguousarray(xyz, dtype=np.float32).ravel())
    return pa.FixedSizeListArray.from_arrays(flat, type=_POSITION)


def _strips(points: np.ndarray) -> pa.Array:
    """``(N, k, 3)`` points as N line strips of ``k`` points each."""
    n, k = points.shape[:2]
    offsets = pa.array(np.arange(0, n * k + 1, k, dtype=np.int32))
    return pa.ListArray.from_arrays(offsets, _points(points.reshape(-1, 3)), type=_STRIP)


def _color(rgb: tuple[int, int, int]) -> pa.Array:
    r, g, b = rgb
    return pa.array([(r << 24) | (g << 16) | (b << 8) | 0xFF], type=_COLOR)


def _ui_radius(points: float) -> pa.Array:
    return pa.array([-points], type=_RADIUS)  # a negative radius is in ui points


class _Times:
    """The timeline column as ``Chunk.from_columns`` takes it (the SDK's ``TimeColumn``
    interface): simulation times (s) as durations in ns, rounded like the MCAP log times."""

    def __init__(self, t_s: np.ndarray):
        ns = np.rint(np.asarray(t_s, dtype=float) * 1e9).astype(np.int64)
        self.array = pa.array(ns, type=pa.int64()).view(pa.duration("ns"))

    def timeline_name(self) -> str:
        return TIMELINE

    def as_arrow_array(self) -> pa.Array:
        return self.array


def _chunk(path: str, t_s: np.ndarray | None, columns: list[_Column]) -> Chunk:
    """A chunk of ``path``: static if ``t_s`` is None, else one row per time."""
    return Chunk.from_columns(path, [] if t_s is None else [_timeline(t_s)], columns)


def _timeline(t_s: np.ndarray) -> _Times:
    """The timeline column of ``t_s``, made once for the chunks that share the array."""
    cached = _TIMELINES.get(id(t_s))
    if cached is None or cached[0] is not t_s:
        cached = (t_s, _Times(t_s))
        _TIMELINES.clear() if len(_TIMELINES) > 32 else None
        _TIMELINES[id(t_s)] = cached
    return cached[1]


_TIMELINES: dict[int, tuple[np.ndarray, _Times]] = {}


def _styled(path: str, t_s: np.ndarray, archetype: type, data: list[tuple[str, pa.Array]],
            colour: tuple[int, int, int], radius_pt: float) -> Chunk:  # fmt: skip
    """A moving entity's chunk: ``data`` columns every row, its colour and radius in the first."""
    rows = len(t_s)
    columns = [_each_row(archetype, name, values) for name, values in data]
    columns.append(_first_row(archetype, "colors", colour, rows))
    columns.append(_first_row(archetype, "radii", radius_pt, rows))
    return _chunk(path, t_s, columns)


def _static(path: str, archetype: Any) -> Chunk:
    """A static chunk of one row holding all of ``archetype``'s instances."""
    batches = archetype.as_component_batches()
    return Chunk.from_columns(path, [], [b.partition([len(b.as_arrow_array())]) for b in batches])


@functools.lru_cache(maxsize=512)
def _style(path: str, kind: str, *args: Any) -> Chunk:
    """A static chunk that depends on nothing but its arguments, made once per process (the
    SDK's conversion of an archetype costs far more than the data: up to 6 ms)."""
    body = rr.Radius.ui_points(5.0)
    if kind == "view":
        archetype = getattr(rr.ViewCoordinates, args[0])
    elif kind == "earth":
        radius = EARTH_RADIUS_KM / SCENE_UNIT_KM
        archetype = rr.Ellipsoids3D(
            half_sizes=[[radius] * 3], colors=[EARTH], fill_mode=rr.components.FillMode.Solid
        )
    elif kind == "origin":
        archetype = rr.Points3D([[0.0, 0.0, 0.0]], colors=[args[0]], radii=body)
    elif kind == "series":
        archetype = rr.SeriesLines(names=args[0], colors=[args[1]], widths=1.5)
    elif kind == "guides":
        length = args[0]
        archetype = rr.Arrows3D(
            origins=[[0.0, 0.0, 0.0]] * 3,
            vectors=[[0, 0, 1.15 * length], [0.35 * length, 0, 0], [0, 0, -0.35 * length]],
            colors=[GUIDE, GUIDE, EARTH],
            labels=["local vertical (up)", "along-track", "to the Earth"],
            radii=rr.Radius.ui_points(0.75),
            show_labels=True,
        )
    else:
        raise ValueError(kind)
    return _static(path, archetype)


@functools.lru_cache(maxsize=512)
def _marker_style(name: str, colour: tuple[int, int, int]) -> list[tuple[str, pa.Array]]:
    """A release marker's SeriesPoints components (made once: the SDK converts them)."""
    archetype = rr.SeriesPoints(names=name, colors=[colour], markers="diamond", marker_sizes=7.0)
    out = []
    for batch in archetype.as_component_batches():
        component = batch.component_descriptor().component.rpartition(":")[2]
        out.append((component, batch.as_arrow_array()))
    return out


@dataclass
class RunStory:
    """What one run's recording holds, from its trajectory: the inputs of the chunks."""

    trajectory: tl.Trajectory
    system: tl.TetherSystem
    run_id: str
    study: str = ""
    run_config: Mapping[str, Any] | None = None
    status: str = ""
    status_reason: str = ""
    metrics: Mapping[str, float] = field(default_factory=dict)
    release: Mapping[str, Any] | None = None
    max_scene_frames: int = SCENE_FRAMES

    @classmethod
    def of(
        cls,
        result: tl.RunResult,
        system: tl.TetherSystem,
        *,
        run_id: str,
        study: str = "",
        run_config: Mapping[str, Any] | None = None,
        max_scene_frames: int = SCENE_FRAMES,
    ) -> RunStory:
        if result.trajectory is None:
            raise ValueError(f"run {run_id!r} has no trajectory (simulate with sample_dt_s)")
        return cls(
            result.trajectory, system, run_id, study, run_config, str(result.status),
            result.status_reason, result.metrics(), release_of(result), max_scene_frames,
        )  # fmt: skip

    @property
    def name(self) -> str:
        return recording_name(self.study, self.run_config, self.run_id)


def run_chunks(story: RunStory, paths: EntityPaths = EntityPaths()) -> tuple[list[Chunk], dict]:
    """The chunks of one run, and the facts the blueprint needs (``end_s``, ``extent``,
    ``extra``: the scene's end time, the largest orbit radius in scene units, extra fields).

    Raises
    ------
    ValueError
        If the trajectory's fields are not 1-D arrays of one common, non-zero length.
    """
    columns = trajectory_columns(story.trajectory)
    t = columns["t_s"]
    scene = body_positions(columns, story.system)
    frames = scene_indices(t.size, story.max_scene_frames)
    after = motion_after_release(columns, story.system, story.release)
    chunks: list[Chunk] = []
    world, local = paths.world, paths.local
    t_release = float(story.release["release_time_s"]) if story.release is not None else None

    # The 3-D scene, inertial.
    chunks.append(_style(world, "view", "RIGHT_HAND_X_UP"))
    chunks.append(_style(f"{world}/earth", "earth"))
    track = [_each_row(rr.LineStrips3D, "strips", _strips(scene["cm"][frames][None])),
             _each_row(rr.LineStrips3D, "colors", _color(TRACK)),
             _each_row(rr.LineStrips3D, "radii", _ui_radius(0.75))]  # fmt: skip
    chunks.append(_chunk(f"{world}/cm_track", None, track))
    frame_t = t[frames]
    orbiter, payload = scene["orbiter"][frames], scene["payload"][frames]
    if after is not None:
        frame_t_all = np.concatenate([frame_t, after.t_s])
        orbiter_all = np.concatenate([orbiter, after.orbiter])
        payload_all = np.concatenate([payload, after.payload])
    else:
        frame_t_all, orbiter_all, payload_all = frame_t, orbiter, payload
    for name, xyz, colour in (("orbiter", orbiter_all, ORBITER), ("payload", payload_all, PAYLOAD)):
        data = [("positions", _points(xyz))]
        chunks.append(_styled(f"{world}/{name}", frame_t_all, rr.Points3D, data, colour, 5.0))
    tether = np.stack([orbiter, payload], axis=1)  # (frames, 2, 3): one 2-point strip a row
    tether_t, strips, clear = frame_t, _strips(tether), None
    if after is not None:  # the tether is gone once the payload is let go: a Clear row
        tether_t = np.append(frame_t, after.t_s[0])
        strips = pa.concat_arrays([strips, pa.nulls(1, type=_STRIP)])
        clear = pa.array([None] * frame_t.size + [False], type=pa.bool_())
    tether_columns = [
        _each_row(rr.LineStrips3D, "strips", strips),
        _first_row(rr.LineStrips3D, "colors", TETHER, tether_t.size),
        _first_row(rr.LineStrips3D, "radii", 1.5, tether_t.size),
    ]
    if clear is not None:
        tether_columns.append(_each_row(rr.Clear, "is_recursive", clear))
    chunks.append(_chunk(f"{world}/tether", tether_t, tether_columns))
    extent = float(np.max(np.linalg.norm(scene["cm"], axis=1)))
    if story.release is not None:
        conic = release_orbit(story.release)
        extent = max(extent, float(np.max(np.linalg.norm(conic, axis=1))))
        orbit = [("strips", _strips(conic[None]))]
        chunks.append(_styled(f"{world}/release_orbit", np.array([t_release]), rr.LineStrips3D,
                              orbit, PAYLOAD, 1.0))  # fmt: skip

    # The tether in the local frame, km, the orbiter at the origin.
    length_max = story.system.max_length_km
    chunks.append(_style(local, "view", "RIGHT_HAND_Z_UP"))
    chunks.append(_style(f"{local}/guides", "guides", float(length_max)))
    chunks.append(_style(f"{local}/orbiter", "origin", ORBITER))
    relative = tether_in_local_frame_km(columns)[frames]
    data = [("positions", _points(relative))]
    chunks.append(_styled(f"{local}/payload", frame_t, rr.Points3D, data, PAYLOAD, 5.0))
    strips = np.stack([np.zeros_like(relative), relative], axis=1)
    data = [("strips", _strips(strips))]
    chunks.append(_styled(f"{local}/tether", frame_t, rr.LineStrips3D, data, TETHER, 1.5))

    # The time series: every sample; the release marked on each.
    suffix = f" · {paths.label}" if paths.label else ""
    colours = {"pitch": PAYLOAD, "roll": ROLL, "length": ORBITER, "pitch_rate": PAYLOAD}
    series = {
        "pitch": (np.degrees(columns["alpha_rad"]), "pitch, deg"),
        "roll": (np.degrees(columns["gamma_rad"]), "roll, deg"),
        "length": (columns["length_km"], "tether length, km"),
        "pitch_rate": (columns["alpha_rate"], "pitch rate, n"),
    }
    extra = extra_fields(story.trajectory)
    for name in extra:
        title, unit = field_label(name)
        series[name] = (columns[name], f"{title.lower()}, {unit}" if unit else title.lower())
    for kind, (values, label) in series.items():
        path = paths.series(kind)
        colour = paths.colour or colours.get(kind, PAYLOAD)
        # Static: the time-series view takes a line's style for all its points from there.
        chunks.append(_style(path, "series", f"{label}{suffix}", colour))
        scalars = pa.array(np.asarray(values, dtype=np.float64), type=_SCALAR)
        chunks.append(_chunk(path, t, [_each_row(rr.Scalars, "scalars", scalars)]))
        if story.release is not None:
            name = "release (delta)" if kind == "pitch_rate" else "release"
            marker = [_each_row(rr.SeriesPoints, c, v)
                      for c, v in _marker_style(f"{name}{suffix}", RELEASE)]  # fmt: skip
            last = pa.array(np.asarray(values[-1:], dtype=np.float64), type=_SCALAR)
            marker.append(_each_row(rr.Scalars, "scalars", last))
            chunks.append(_chunk(paths.marker(kind), np.array([t_release]), marker))

    # Events on the timeline, and what the run was.
    deployment_end = story.metrics.get("deployment_end_s", math.nan)
    events_t, events_text = [], []
    if math.isfinite(deployment_end) and deployment_end <= t[-1]:
        events_t.append(deployment_end)
        events_text.append(f"deployment complete: {length_max:g} km at t = {deployment_end:,.0f} s")
    if story.release is not None:
        events_t.append(t_release)
        events_text.append(_release_text(story.metrics))
    else:
        events_t.append(float(t[-1]))
        events_text.append(f"no release: {story.status_reason or story.status}")
    levels = ["INFO"] * len(events_t)
    events = [
        _each_row(rr.TextLog, "text", pa.array(events_text, type=pa.utf8())),
        _each_row(rr.TextLog, "level", pa.array(levels, type=pa.utf8())),
    ]
    chunks.append(_chunk(paths.events, np.array(events_t), events))
    document = [
        _each_row(rr.TextDocument, "text", pa.array([_summary_markdown(story)], type=pa.utf8())),
        _each_row(rr.TextDocument, "media_type", pa.array(["text/markdown"], type=pa.utf8())),
    ]
    chunks.append(_chunk(paths.document, None, document))
    end_s = float(frame_t_all[-1])
    return chunks, {"end_s": end_s, "extent": extent, "extra": tuple(extra)}


def _release_text(metrics: Mapping[str, float]) -> str:
    return (
        f"release at t = {metrics.get('release_time_s', math.nan):,.0f} s: "
        f"pitch rate delta = {metrics.get('delta', math.nan):.4g} n, "
        f"apogee gain {metrics.get('apogee_gain_km', math.nan):,.1f} km"
    )


def _summary_markdown(story: RunStory) -> str:
    """The run at a glance: outcome, key metrics, every parameter."""
    m = story.metrics
    lines = [f"## {story.name}", "", f"run `{story.run_id}` · study `{story.study or '-'}`", ""]
    outcome = story.status + (f" ({story.status_reason})" if story.status_reason else "")
    lines.append(f"**{outcome}**")
    if story.release is not None:
        lines += [
            "",
            "| metric | value |",
            "|---|---|",
            f"| release time | {m.get('release_time_s', math.nan):,.1f} s |",
            f"| pitch rate at release, delta | {m.get('delta', math.nan):.4f} n |",
            f"| apogee gain | {m.get('apogee_gain_km', math.nan):,.1f} km |",
            f"| inclination change | {m.get('inclination_change_deg', math.nan):.4f} deg |",
            f"| eccentricity after | {m.get('eccentricity_after', math.nan):.5f} |",
        ]
    params = run_parameters(story.run_config)
    if params:
        lines += ["", "| parameter | value |", "|---|---|"]
        lines += [f"| `{k}` | {v} |" for k, v in params.items()]
    lines += [
        "",
        "Scene: 1 unit = 1000 km (the Earth's radius is 6.378). Local frame: km, x along-track, "
        "y orbit normal, z up. Rates in units of n, the mean motion of the initial orbit.",
    ]
    return "\n".join(lines)


def property_chunks(story: RunStory) -> list[Chunk]:
    """The recording properties ``run``, ``parameters``, ``metrics`` and the recording name."""
    run = {"run_id": story.run_id, "study": story.study, "status": story.status,
           "status_reason": story.status_reason}  # fmt: skip
    params = {k: (v if isinstance(v, int | float | str) else str(v))
              for k, v in run_parameters(story.run_config).items()}  # fmt: skip
    # Typed: an empty string (no status reason) is kept, not dropped as "untyped".
    chunks = [_property("run", {k: pa.array([v], type=pa.utf8()) for k, v in run.items()})]
    if params:
        chunks.append(_property("parameters", {k: pa.array([v]) for k, v in params.items()}))
    if story.metrics:
        metrics = {k: pa.array([float(v)], type=pa.float64()) for k, v in story.metrics.items()}
        chunks.append(_property("metrics", metrics))
    chunks.append(name_chunk(story.name))
    return chunks


def _property(name: str, values: Mapping[str, pa.Array]) -> Chunk:
    """Recording property ``name`` (what ``rr.send_property(name, rr.AnyValues(**values))``
    logs: a static chunk of ``/__properties/NAME``, one component per value)."""
    columns = [_Column(_any_value(key), pa.ListArray.from_arrays(_OFFSETS_ONE, array))
               for key, array in values.items()]  # fmt: skip
    return _chunk(f"{PROPERTIES}/{name}", None, columns)


@functools.lru_cache(maxsize=4096)
def _any_value(key: str) -> Any:
    return rr.ComponentDescriptor(key)


PROPERTIES = "/__properties"
_OFFSETS_ONE = pa.array([0, 1], type=pa.int32())


def name_chunk(name: str) -> Chunk:
    """The recording's name (what the viewer lists it as)."""
    info = rr.archetypes.RecordingInfo
    names = pa.array([name], type=rr.components.NameBatch._ARROW_DATATYPE)
    return _chunk(PROPERTIES, None, [_each_row(info, "name", names)])


def comparison_property_chunk(study: str, rows: Sequence[Any], labels: Sequence[str]) -> Chunk:
    """Property ``compared``: the study, and each run's id and label."""
    values = {"study": pa.array([study], type=pa.utf8())}
    for i, (row, label) in enumerate(zip(rows, labels, strict=True)):
        values[f"run{i}"] = pa.array([f"{row['run_id']}: {label}"], type=pa.utf8())
    return _property("compared", values)


# --- the blueprint ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Layout:
    """What a run's blueprint depends on, rounded so that runs of a sweep share a few."""

    playback_speed: float
    orbit_extent: float  #: largest orbit radius to frame, scene units (2 significant digits)
    tether_km: float  #: the fully deployed length, km
    extra: tuple[str, ...] = ()

    @classmethod
    def for_run(cls, facts: Mapping[str, Any], tether_km: float) -> Layout:
        extent = float(f"{facts['extent'] * 1.05:.2g}")
        return cls(playback_speed(facts["end_s"]), extent, float(tether_km), facts["extra"])


_NAMESPACE = uuid.UUID("6f1d1c2e-8d7a-4b8e-9f35-5a3b1f0e2c11")


def _fixed_ids(part: Any, name: str) -> Any:
    """Give a view or container an id derived from its place in the layout, so that the same
    layout always encodes to the same blueprint."""
    part.id = uuid.uuid5(_NAMESPACE, name)
    return part


def _whole_run() -> rrb.VisibleTimeRange:
    return rrb.VisibleTimeRange(
        TIMELINE, start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite()
    )


def _series_view(name: str, origin: str, key: str) -> rrb.TimeSeriesView:
    # The whole run on the x axis (the default is the cursor +- 30 s) and in the query.
    whole = rr.TimeRange(
        start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite()
    )
    view = rrb.TimeSeriesView(
        name=name,
        origin=origin,
        time_ranges=[_whole_run()],
        axis_x=rrb.TimeAxis(view_range=whole),
        plot_legend=rrb.PlotLegend(corner="RightBottom", visible=True),
    )
    return _fixed_ids(view, key)


def orbit_view(origin: str, extent: float, name: str, key: str) -> rrb.Spatial3DView:
    """The orbit from above its plane and in front of the start, the Earth and the whole
    (new) orbit in frame; no grid (it would cut the Earth)."""
    d = 3.2 * extent
    eye = rrb.EyeControls3D(
        position=[0.75 * d, 0.6 * d, 0.3 * d],
        look_target=[0.0, 0.0, 0.0],
        eye_up=[1.0, 0.0, 0.0],
    )
    view = rrb.Spatial3DView(
        name=name, origin=origin, eye_controls=eye, line_grid=rrb.LineGrid3D(visible=False),
        background=[10, 12, 20],
    )  # fmt: skip
    return _fixed_ids(view, key)


def local_views(origin: str, tether_km: float, key: str) -> list[rrb.Spatial3DView]:
    """The tether in the local frame from the side (looking along the orbit normal: pitch is
    the angle from the vertical) and along the track (roll)."""
    h = 0.5 * tether_km
    d = 3.2 * tether_km
    sides = (
        ("pitch", [0.0, -d, h], "Tether, local frame, side view: pitch (km)"),
        ("roll", [d, 0.0, h], "Tether, local frame, along-track view: roll (km)"),
    )
    views = []
    for which, position, name in sides:
        eye = rrb.EyeControls3D(
            position=position, look_target=[0.0, 0.0, h], eye_up=[0.0, 0.0, 1.0]
        )
        grid = rrb.LineGrid3D(visible=True, spacing=tether_km / 4, plane=rr.components.Plane3D.XY)
        view = rrb.Spatial3DView(name=name, origin=origin, eye_controls=eye, line_grid=grid)
        views.append(_fixed_ids(view, f"{key}/{which}"))
    return views


def blueprint(layout: Layout) -> rrb.Blueprint:
    """The layout of one run's recording: scene on the left, what the run was and its series
    on the right, playing the whole run in about a minute."""
    series = [
        _series_view("Pitch and roll (deg)", "/series/attitude_deg", "series/attitude"),
        _series_view("Tether length (km)", "/series/length_km", "series/length"),
        _series_view(
            "Pitch rate (units of n, the initial orbit's mean motion)",
            "/series/pitch_rate_n",
            "series/pitch_rate",
        ),
    ]
    for name in layout.extra:
        title, unit = field_label(name)
        series.append(
            _series_view(
                f"{title} ({unit})" if unit else title, f"/series/{name}", f"series/{name}"
            )
        )
    document = _fixed_ids(rrb.TextDocumentView(name="The run", origin="/run"), "run")
    scene = _fixed_ids(
        rrb.Vertical(
            orbit_view("/world", layout.orbit_extent, "Orbit (1 unit = 1000 km)", "orbit"),
            _fixed_ids(rrb.Horizontal(*local_views("/local", layout.tether_km, "local")), "locals"),
            row_shares=[3, 2],
        ),
        "scene",
    )
    right = _fixed_ids(
        rrb.Vertical(document, *series, row_shares=[2.2, 2, 1, 1] + [1] * len(layout.extra)),
        "right",
    )
    root = _fixed_ids(rrb.Horizontal(scene, right, column_shares=[3, 2]), "root")
    return rrb.Blueprint(
        root,
        rrb.TimePanel(
            timeline=TIMELINE, playback_speed=layout.playback_speed, play_state="playing"
        ),
        rrb.SelectionPanel(state="collapsed"),
        rrb.BlueprintPanel(state="collapsed"),
    )


def comparison_blueprint(
    runs: Sequence[tuple[str, str, Mapping[str, Any], float]],
) -> rrb.Blueprint:
    """Runs side by side (``(key, label, facts, tether_km)`` each): their orbits and tethers
    in a row, and below one view per series kind holding every run's series."""
    columns = []
    for key, label, facts, tether_km in runs:
        extent = float(f"{facts['extent'] * 1.05:.2g}")
        orbit = orbit_view(f"/runs/{key}/world", extent, f"{label}: orbit (1 unit = 1000 km)",
                           f"cmp/{key}/orbit")  # fmt: skip
        pitch_view = local_views(f"/runs/{key}/local", tether_km, f"cmp/{key}/local")[0]
        pitch_view.name = f"{label}: tether, side view (km)"
        columns.append(_fixed_ids(rrb.Vertical(orbit, pitch_view, row_shares=[3, 2]), f"cmp/{key}"))
    series = [
        _series_view("Pitch (deg)", "/series/pitch_deg", "cmp/pitch"),
        _series_view("Roll (deg)", "/series/roll_deg", "cmp/roll"),
        _series_view("Tether length (km)", "/series/length_km", "cmp/length"),
        _series_view("Pitch rate (units of n)", "/series/pitch_rate_n", "cmp/pitch_rate"),
    ]
    for name in runs[0][2]["extra"] if runs else ():
        title, unit = field_label(name)
        series.append(_series_view(f"{title} ({unit})", f"/series/{name}", f"cmp/{name}"))
    top = _fixed_ids(rrb.Horizontal(*columns), "cmp/scenes")
    bottom = _fixed_ids(rrb.Horizontal(*series), "cmp/series")
    end_s = max(facts["end_s"] for _, _, facts, _ in runs)
    return rrb.Blueprint(
        _fixed_ids(rrb.Vertical(top, bottom, row_shares=[3, 2]), "cmp/root"),
        rrb.TimePanel(
            timeline=TIMELINE, playback_speed=playback_speed(end_s), play_state="playing"
        ),
        rrb.SelectionPanel(state="collapsed"),
        rrb.BlueprintPanel(state="collapsed"),
    )


@functools.lru_cache(maxsize=64)
def _layout_blueprint(layout: Layout) -> Any:
    """The encoded blueprint of a layout, made once per process and reused."""
    return rerun_compat.blueprint_storage(APPLICATION_ID, blueprint(layout))


# --- files -----------------------------------------------------------------------------------


def encode_run(story: RunStory) -> bytes:
    """One run's ``.rrd`` bytes: its data, its properties and its blueprint."""
    chunks, facts = run_chunks(story)
    chunks += property_chunks(story)
    layout = Layout.for_run(facts, story.system.max_length_km)
    return rerun_compat.encode(APPLICATION_ID, story.run_id, chunks, _layout_blueprint(layout))


def write_rrd_file(
    path: str | os.PathLike[str],
    result: tl.RunResult,
    system: tl.TetherSystem,
    *,
    run_id: str,
    study: str = "",
    run_config: Mapping[str, Any] | None = None,
    max_scene_frames: int = 1000,
) -> Path:
    """Write one run to a Rerun ``.rrd`` file with its blueprint, atomically.

    The recording has application id ``tetherlift`` and recording id ``run_id``. The file is
    written to a temporary name in the same directory and renamed to ``path`` when complete;
    on any error the temporary file is removed and ``path`` is untouched.

    Parameters
    ----------
    path : path-like
        The ``.rrd`` file to write (replaced if it exists).
    result : tetherlift.RunResult
        The run, simulated with ``sample_dt_s`` so that it has a trajectory.
    system : tetherlift.TetherSystem
        Its tether system.
    run_id, study : str
        Identify the run.
    run_config : mapping, optional
        The canonical run config (nested), shown as parameters and in the recording name.
    max_scene_frames : int
        At most this many samples of the moving 3-D entities before the release.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    ValueError
        If ``result`` has no trajectory, or its fields are not 1-D arrays of one length.
    """
    story = RunStory.of(
        result, system, run_id=run_id, study=study, run_config=run_config,
        max_scene_frames=max_scene_frames,
    )  # fmt: skip
    return atomic_write_bytes(path, encode_run(story))


class RerunSink:
    """``outputs.sinks: [rerun]``: ``recording.rrd``, for the Rerun viewer."""

    name = "rerun"
    file_name = BUILTIN_FILES["rerun"]

    def write(self, path: Path, record) -> None:
        write_rrd_file(
            path,
            record.result,
            record.system,
            run_id=record.run_id,
            study=record.study,
            run_config=record.run_config,
            max_scene_frames=SCENE_FRAMES,
        )

    def is_complete(self, path: Path) -> bool:
        """A whole recording: its footer and manifest are there (written last), checksummed
        (:func:`~pipeline.sinks.rrd_file.is_whole`; reading the whole file with the SDK
        cost 1.2 ms a run)."""
        return rrd_file.is_whole(path)
