"""Rerun sink: one run as a Rerun recording (``recording.rrd``) that tells the run's story.

Opened in the Rerun viewer, a recording shows, without touching anything: the orbit with the
Earth, the centre-of-mass track, both bodies, the release point and the new apogee; the
tether in the orbiting local-vertical frame, seen from the side (pitch) and along the track
(roll), with the payload's whole path as a trail; pitch and roll, tether length and pitch rate
over the whole run (one sample per trajectory sample), the release marked on each; what the
run was (its outcome first, then its inputs, as a document and as recording properties); and,
after the release, the payload leaving on its new orbit. It plays in about a minute
(:func:`pipeline.sinks.scene.playback_speed`).

Timeline ``sim_time``: the simulation time, a duration from the start of the run.

Entities (:class:`EntityPaths`; the scene in the paper's inertial X-Y-Z frame, ``X`` the
orbit normal, shown up, **1 scene unit = 1000 km**; the local frame in km)

``/world/earth``, ``/world/cm_track``
    Static: the Earth (ellipsoid) and the centre-of-mass track over the run.
``/world/orbiter``, ``/world/payload``, ``/world/tether``
    The two ends (points) and the tether (a line through its points,
    :func:`pipeline.sinks.scene.tether_strips`: a flexible tether's through its beads), on a
    coarser grid of at most ``max_scene_frames`` samples that always includes the last one;
    after the release the tether is cleared and both bodies move on their two-body orbits.
``/world/release_point``, ``/world/new_apogee``
    Static, labelled: where the payload is let go, and the apogee of its new orbit.
``/world/release_orbit``
    From the release on, the payload's new orbit (a line strip).
``/local/...``
    The tether in the local frame (``x`` along-track, ``y`` orbit normal, ``z`` up; the
    orbiter at the origin; a flexible tether through its beads), the payload's path over the
    run (``trail``), and guides for each
    of the two views (``guides/side``, ``guides/along``). After the release the tether is
    cleared and the payload flies its free path relative to the orbiter.
``/series/attitude_deg/{pitch,roll}``, ``/series/length_km``, ``/series/pitch_rate_n``
    Time series; ``..._release`` marks each at the release. Any :class:`tetherlift.Trajectory`
    field beyond the core ones (e.g. ``tension_N``) gets ``/series/<field>`` and a view.
``/events``
    Text log at the end of deployment and at the release (ticks on the timeline).
``/run``
    A markdown document: the outcome and key numbers first, then every input.

Recording properties: ``run`` (run id, study, status, status reason, even when empty),
``parameters`` (the run config, dotted names) and ``metrics``; the recording name is
:func:`pipeline.sinks.scene.recording_name` (study and the values that tell the run apart).

Everything goes through the SDK's public API (no ``.rrd`` byte is framed here): one
:class:`rerun.RecordingStream` a file, its bytes taken from a binary stream
(:func:`encode_recording`); the data as chunks built from the SDK's archetypes (their
``.columns()`` for data in time, archetype instances for static data) and sent with one
``send_chunks``; the properties with ``send_property``; the blueprint the layout's ``.rbl``
(``Blueprint.save``), logged into the recording as a file.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import re
import tempfile
import traceback
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from rerun.chunk import Chunk

import tetherlift as tl
from tetherlift.result import BeadTrack

from ..files import atomic_write_bytes
from . import BUILTIN_FILES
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
    TRAIL,
    bodies_in_local_frame_km,
    body_positions,
    decade_range,
    extra_fields,
    field_label,
    free_path_in_local_frame_km,
    motion_after_release,
    nice_range,
    playback_speed,
    recording_name,
    release_of,
    release_orbit,
    run_parameters,
    scene_indices,
    tether_in_local_frame_km,
    tether_strips,
    trajectory_columns,
)

#: The application id of one run's recording.
APPLICATION_ID = "tetherlift"
#: A comparison's: the viewer keeps a blueprint per application id, so a comparison opened in
#: a viewer that shows a single run gets its own layout, not the single run's.
COMPARISON_APPLICATION_ID = "tetherlift-comparison"
TIMELINE = "sim_time"


#: The series of one run's recording: kind -> the view (entity group) it is drawn in.
SINGLE_GROUPS = {
    "pitch": "attitude_deg",
    "roll": "attitude_deg",
    "length": "length_km",
    "pitch_rate": "pitch_rate_n",
}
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
        return cls(
            f"{root}/world", f"{root}/local", f"{root}/events", f"{root}/run", key, label, colour
        )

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


def _ui(points: float) -> rr.components.RadiusBatch:
    return rr.Radius.ui_points(points)


@dataclass
class RunStory:
    """What one run's recording holds, from its trajectory."""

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
    beads: BeadTrack | None = None  #: a flexible tether's bodies, on the trajectory's samples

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
            result.trajectory,
            system,
            run_id,
            study,
            run_config,
            str(result.status),
            result.status_reason,
            result.metrics(),
            release_of(result),
            max_scene_frames,
            result.beads,
        )

    @property
    def name(self) -> str:
        return recording_name(self.study, self.run_config, self.run_id)


@dataclass(frozen=True)
class RunFacts:
    """What the blueprint needs to know of a run's data."""

    end_s: float  #: the scene's last time, s
    extent: float  #: the largest orbit radius to frame, scene units
    extra: tuple[str, ...]  #: trajectory fields beyond the core ones
    ranges: Mapping[str, tuple[float, float]]  #: y range of each series kind (nice bounds)


def _times(t_s: Any) -> list[rr.TimeColumn]:
    """The timeline column of ``t_s`` (s), as durations rounded to the ns like the MCAP log
    times; made once for the chunks that share an array (the series share the samples')."""
    if isinstance(t_s, np.ndarray):
        cached = _TIMELINES.get(id(t_s))
        if cached is not None and cached[0] is t_s:
            return cached[1]
    ns = np.rint(np.asarray(t_s, dtype=float) * 1e9).astype("timedelta64[ns]")
    column = [rr.TimeColumn(TIMELINE, duration=ns)]
    if isinstance(t_s, np.ndarray):
        if len(_TIMELINES) > 32:
            _TIMELINES.clear()
        _TIMELINES[id(t_s)] = (t_s, column)
    return column


_TIMELINES: dict[int, tuple[np.ndarray, list[rr.TimeColumn]]] = {}


def _in_time(path: str, t_s: Any, columns: Any) -> Chunk:
    """A chunk of ``path``, one row per time of ``t_s`` (``columns``: an archetype's
    ``.columns(...)``, one entry per row)."""
    return Chunk.from_columns(path, _times(t_s), columns)


def _static(path: str, archetype: Any) -> Chunk:
    """A static chunk of one row holding all of ``archetype``'s instances."""
    batches = archetype.as_component_batches()
    return Chunk.from_columns(path, [], [b.partition([len(b.as_arrow_array())]) for b in batches])


@functools.lru_cache(maxsize=512)
def _style(path: str, kind: str, *args: Any) -> Chunk:
    """A static chunk that depends on nothing but its arguments, made once per process (the
    SDK's conversion of an archetype costs more than its data)."""
    if kind == "view":
        archetype = getattr(rr.ViewCoordinates, args[0])
    elif kind == "earth":
        radius = EARTH_RADIUS_KM / SCENE_UNIT_KM
        archetype = rr.Ellipsoids3D(
            half_sizes=[[radius] * 3], colors=[EARTH], fill_mode=rr.components.FillMode.Solid
        )
    elif kind == "body":  # a moving body: its look (its positions come in time)
        colour, radius_pt, label = args
        archetype = rr.Points3D.from_fields(
            colors=[colour],
            radii=_ui(radius_pt),
            labels=[label] if label else None,
            show_labels=bool(label),
        )
    elif kind == "point":  # a fixed point
        colour, radius_pt = args
        archetype = rr.Points3D([[0.0, 0.0, 0.0]], colors=[colour], radii=_ui(radius_pt))
    elif kind == "line":  # a line that comes in time: its look
        colour, radius_pt = args
        archetype = rr.LineStrips3D.from_fields(colors=[colour], radii=_ui(radius_pt))
    elif kind == "arrows":
        vectors, colours = args
        archetype = rr.Arrows3D(vectors=vectors, colors=colours, radii=_ui(0.75))
    elif kind == "labels":
        tips, colours, labels = args
        archetype = rr.Points3D(
            tips, radii=_ui(0.1), colors=colours, labels=labels, show_labels=True
        )
    elif kind == "series":
        name, colour = args
        archetype = rr.SeriesLines(names=name, colors=[colour], widths=1.5)
    elif kind == "marker":
        name, colour = args
        archetype = rr.SeriesPoints(
            names=name, colors=[colour], markers="diamond", marker_sizes=7.0
        )
    else:
        raise ValueError(kind)
    return _static(path, archetype)


def send_run(
    rec: rr.RecordingStream, story: RunStory, paths: EntityPaths = EntityPaths()
) -> RunFacts:
    """Send one run's data to ``rec`` (one ``send_chunks``); what its blueprint needs to know.

    Raises
    ------
    ValueError
        If the trajectory's fields are not 1-D arrays of one common, non-zero length.
    """
    chunks, facts = run_chunks(story, paths)
    rec.send_chunks(chunks)
    return facts


def run_chunks(story: RunStory, paths: EntityPaths = EntityPaths()) -> tuple[list[Chunk], RunFacts]:
    """The chunks of one run (built with the SDK's archetypes: ``.columns()`` for data in
    time, an archetype for static data), and what the blueprint needs to know of them."""
    columns = trajectory_columns(story.trajectory)
    t = columns["t_s"]
    scene = body_positions(columns, story.system)
    frames = scene_indices(t.size, story.max_scene_frames)
    after = motion_after_release(columns, story.system, story.release)
    world, local = paths.world, paths.local
    released = story.release is not None
    t_release = float(story.release["release_time_s"]) if released else math.nan
    t_clear = [after.t_s[0]] if after is not None else []  # the tether goes as the bodies part
    chunks: list[Chunk] = []

    # The 3-D scene, inertial.
    chunks.append(_style(world, "view", "RIGHT_HAND_X_UP"))
    chunks.append(_style(f"{world}/earth", "earth"))
    cm_track = rr.LineStrips3D([scene["cm"][frames]], colors=[TRACK], radii=_ui(0.75))
    chunks.append(_static(f"{world}/cm_track", cm_track))
    frame_t = t[frames]
    orbiter, payload = scene["orbiter"][frames], scene["payload"][frames]
    bodies = bodies_local = None
    if story.beads is not None:  # a flexible tether: its ends and beads where they are
        bodies = np.asarray(story.beads.positions_km, dtype=float)[frames] / SCENE_UNIT_KM
        orbiter, payload = bodies[:, -1], bodies[:, 0]
        bodies_local = bodies_in_local_frame_km(story.beads.positions_km, columns["theta_rad"])
    if after is not None:
        frame_t_all = np.concatenate([frame_t, after.t_s])
        orbiter_all = np.concatenate([orbiter, after.orbiter])
        payload_all = np.concatenate([payload, after.payload])
    else:
        frame_t_all, orbiter_all, payload_all = frame_t, orbiter, payload
    for name, xyz, colour in (("orbiter", orbiter_all, ORBITER), ("payload", payload_all, PAYLOAD)):
        chunks.append(_style(f"{world}/{name}", "body", colour, 7.0, ""))
        chunks.append(_in_time(f"{world}/{name}", frame_t_all, rr.Points3D.columns(positions=xyz)))
    world_strips = tether_strips(orbiter, payload, bodies)
    chunks += _tether(f"{world}/tether", frame_t, world_strips, t_clear, 2.5)
    extent = float(np.max(np.linalg.norm(scene["cm"], axis=1)))
    if released:
        conic = release_orbit(story.release)
        extent = max(extent, float(np.max(np.linalg.norm(conic, axis=1))))
        orbit = rr.LineStrips3D.columns(strips=[conic], colors=[PAYLOAD], radii=_ui(1.0))
        chunks.append(_in_time(f"{world}/release_orbit", [t_release], orbit))
        at_release = np.asarray(story.release["position_km"], dtype=float) / SCENE_UNIT_KM
        gain = story.metrics.get("apogee_gain_km", math.nan)
        apogee = conic[int(np.argmax(np.linalg.norm(conic, axis=1)))]
        for name, xyz, colour, label in (
            ("release_point", at_release, RELEASE, "release"),
            ("new_apogee", apogee, PAYLOAD, f"new apogee ({gain:+,.0f} km)"),
        ):
            marker = rr.Points3D(
                [xyz], colors=[colour], radii=_ui(6.0), labels=[label], show_labels=True
            )
            chunks.append(_static(f"{world}/{name}", marker))

    # The tether in the local frame, km, the orbiter at the origin.
    length_max = float(story.system.max_length_km)
    chunks.append(_style(local, "view", "RIGHT_HAND_Z_UP"))
    chunks += _guides(f"{local}/guides", length_max)
    chunks.append(_style(f"{local}/orbiter", "point", ORBITER, 6.0))
    if bodies_local is None:
        relative_all = tether_in_local_frame_km(columns)
    else:  # the payload where it is: the stretched tether's end
        relative_all = bodies_local[:, 0]
    trail = rr.LineStrips3D([relative_all], colors=[TRAIL], radii=_ui(1.0))
    chunks.append(_static(f"{local}/trail", trail))
    relative = relative_all[frames]
    payload_t, payload_local = frame_t, relative
    if after is not None:  # the payload's free flight, while it is near the views
        free = free_path_in_local_frame_km(after)
        near = np.linalg.norm(free, axis=1) <= 3.0 * length_max
        keep = int(np.argmin(near)) if not near.all() else near.size  # up to its first exit
        if keep:
            payload_t = np.concatenate([frame_t, after.t_s[:keep]])
            payload_local = np.concatenate([relative, free[:keep]])
            path = np.vstack([relative[-1:], free[:keep]])
            flight = rr.LineStrips3D.columns(strips=[path], colors=[PAYLOAD], radii=_ui(1.0))
            chunks.append(_in_time(f"{local}/free_flight", [t_release], flight))
    chunks.append(_style(f"{local}/payload", "body", PAYLOAD, 6.0, ""))
    chunks.append(
        _in_time(f"{local}/payload", payload_t, rr.Points3D.columns(positions=payload_local))
    )
    local_bodies = None if bodies_local is None else bodies_local[frames]
    local_strips = tether_strips(np.zeros_like(relative), relative, local_bodies)
    chunks += _tether(f"{local}/tether", frame_t, local_strips, t_clear, 2.0)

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
        chunks.append(_style(path, "series", f"{label}{suffix}", colour))
        chunks.append(_in_time(path, t, rr.Scalars.columns(scalars=np.asarray(values, float))))
        if released:
            name = "release (delta)" if kind == "pitch_rate" else "release"
            marker = paths.marker(kind)
            chunks.append(_style(marker, "marker", f"{name}{suffix}", paths.colour or RELEASE))
            last = rr.Scalars.columns(scalars=np.asarray(values[-1:], dtype=float))
            chunks.append(_in_time(marker, [t_release], last))
    attitude = np.concatenate([series["pitch"][0], series["roll"][0]])
    ranges = {"attitude": nice_range(attitude, minimum_span=10.0)}
    for kind in ("pitch", "roll", "length", "pitch_rate", *extra):  # the short views
        ranges[kind] = decade_range(series[kind][0])

    # Events on the timeline, and what the run was.
    deployment_end = story.metrics.get("deployment_end_s", math.nan)
    events_t, events_text = [], []
    if math.isfinite(deployment_end) and deployment_end <= t[-1]:
        events_t.append(deployment_end)
        events_text.append(f"deployment complete: {length_max:g} km at t = {deployment_end:,.0f} s")
    if released:
        events_t.append(t_release)
        events_text.append(_release_text(story.metrics))
    else:
        events_t.append(float(t[-1]))
        events_text.append(f"no release: {outcome(story.status, story.status_reason)}")
    log = rr.TextLog.columns(text=events_text, level=["INFO"] * len(events_t))
    chunks.append(_in_time(paths.events, events_t, log))
    document = rr.TextDocument(_summary_markdown(story), media_type=rr.MediaType.MARKDOWN)
    chunks.append(_static(paths.document, document))
    return chunks, RunFacts(float(frame_t_all[-1]), extent, tuple(extra), ranges)


def _tether(
    path: str,
    t_s: np.ndarray,
    strips: np.ndarray | list[np.ndarray],
    t_clear: list[float],
    radius_pt: float,
) -> list[Chunk]:
    """The tether as one line strip a frame (``strips``: (frames, points, 3), or a (points,
    3) array a frame), then cleared at ``t_clear`` (the payload let go)."""
    out = [
        _style(path, "line", TETHER, radius_pt),
        _in_time(path, t_s, rr.LineStrips3D.columns(strips=strips)),
    ]
    if t_clear:
        out.append(_in_time(path, t_clear, rr.Clear.columns(is_recursive=[False])))
    return out


def _guides(path: str, length_km: float) -> list[Chunk]:
    """Arrows for each local view in the plane it shows, labelled at their tips (so no label
    sits on another): up and along-track from the side, up and the orbit normal along the
    track; the direction of the Earth in both."""
    up, down = (0.0, 0.0, 1.15 * length_km), (0.0, 0.0, -0.35 * length_km)
    colours = (GUIDE, GUIDE, EARTH)
    out = []
    for view, vector, name in (
        ("side", (0.4 * length_km, 0.0, 0.0), "along-track"),
        ("along", (0.0, 0.4 * length_km, 0.0), "orbit normal"),
    ):
        vectors = (up, vector, down)
        tips = tuple(
            tuple(s * x for x in v) for s, v in zip((1.0, 1.08, 1.25), vectors, strict=True)
        )
        out.append(_style(f"{path}/{view}", "arrows", vectors, colours))
        out.append(
            _style(f"{path}/{view}/labels", "labels", tips, colours, ("up", name, "to the Earth"))
        )
    return out


def _release_text(metrics: Mapping[str, float]) -> str:
    return (
        f"release at t = {metrics.get('release_time_s', math.nan):,.0f} s: "
        f"pitch rate delta = {metrics.get('delta', math.nan):.4g} n, "
        f"apogee gain {metrics.get('apogee_gain_km', math.nan):,.1f} km"
    )


def outcome(status: str, reason: str) -> str:
    """``released`` or ``no_release (flipped)``: the status, and its reason once."""
    return status + (f" ({reason})" if reason and reason != status else "")


def _summary_markdown(story: RunStory) -> str:
    """The run at a glance: the result first (apogee gain, delta, status), then the inputs."""
    m = story.metrics
    lines = [f"## {story.name}", ""]
    rows = []
    if story.release is not None:
        rows += [
            ("**apogee gain**", f"**{m.get('apogee_gain_km', math.nan):+,.1f} km**"),
            ("**pitch rate at release, δ**", f"**{m.get('delta', math.nan):.4f} n**"),
        ]
    rows.append(("status", outcome(story.status, story.status_reason)))
    margin = m.get("tension_margin", math.nan)
    if math.isfinite(margin):  # the rigid tether's (NaN for the flexible one)
        at_s = m.get("tension_margin_at_s", math.nan)
        rows.append(("slack margin (least T / 3n²l m_r)", f"{margin:.3f} at t = {at_s:,.0f} s"))
    if story.release is not None:
        rows += [
            ("release time", f"{m.get('release_time_s', math.nan):,.1f} s"),
            ("inclination change", f"{m.get('inclination_change_deg', math.nan):.4f} deg"),
            ("eccentricity after", f"{m.get('eccentricity_after', math.nan):.5f}"),
        ]
    lines += ["| result | |", "|---|---|", *(f"| {k} | {v} |" for k, v in rows)]
    params = run_parameters(story.run_config)
    if params:
        lines += ["", "| input | value |", "|---|---|"]
        lines += [f"| `{k}` | {v} |" for k, v in params.items()]
    lines += [
        "",
        f"run `{story.run_id}` · study `{story.study or '-'}`",
        "",
        "Scene: 1 unit = 1000 km (the Earth's radius is 6.378). Local frame: km, x along-track, "
        "y orbit normal, z up. Rates in units of n, the mean motion of the initial orbit.",
    ]
    return "\n".join(lines)


def send_properties(rec: rr.RecordingStream, story: RunStory) -> None:
    """The recording properties ``run``, ``parameters``, ``metrics`` and the recording name.
    Each value is given as a list of one: a bare empty string (no status reason) would be
    dropped."""
    run = {"run_id": story.run_id, "study": story.study, "status": story.status,
           "status_reason": story.status_reason}  # fmt: skip
    rec.send_property("run", rr.AnyValues(**{k: [v] for k, v in run.items()}))
    params = {k: [v if isinstance(v, int | float | str) else str(v)]
              for k, v in run_parameters(story.run_config).items()}  # fmt: skip
    if params:
        rec.send_property("parameters", rr.AnyValues(**params))
    if story.metrics:
        metrics = {k: [float(v)] for k, v in story.metrics.items()}
        rec.send_property("metrics", rr.AnyValues(**metrics))
    rec.send_recording_name(story.name)


# --- the blueprint ---------------------------------------------------------------------------


def _whole_run() -> rrb.VisibleTimeRange:
    return rrb.VisibleTimeRange(
        TIMELINE, start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite()
    )


def _series_view(
    name: str, origin: str, y_range: tuple[float, float] | None, legend: bool = True
) -> rrb.TimeSeriesView:
    """A time series over the whole run (the default is the cursor +- 30 s), its y axis
    around round bounds (``y_range``) with a margin, so that the round values at the ends are
    inside the plot, labelled (the viewer drops a tick label at the very edge, and fitted to
    the data a short plot showed a lone "0")."""
    if y_range:
        margin = 0.08 * (y_range[1] - y_range[0])
        y_range = (y_range[0] - margin, y_range[1] + margin)
    whole = rr.TimeRange(
        start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite()
    )
    return rrb.TimeSeriesView(
        name=name,
        origin=origin,
        time_ranges=[_whole_run()],
        axis_x=rrb.TimeAxis(view_range=whole),
        axis_y=rrb.ScalarAxis(range=y_range, zoom_lock=False) if y_range else None,
        plot_legend=rrb.PlotLegend(corner="LeftTop", visible=legend),
    )


def orbit_view(origin: str, extent: float, name: str) -> rrb.Spatial3DView:
    """The orbit from above its plane and in front of the start, the Earth and the whole
    (new) orbit in frame; no grid (it would cut the Earth)."""
    d = 2.4 * extent
    eye = rrb.EyeControls3D(
        position=[0.8 * d, 0.55 * d, 0.3 * d],
        look_target=[0.0, 0.0, 0.0],
        eye_up=[1.0, 0.0, 0.0],
    )
    return rrb.Spatial3DView(
        name=name,
        origin=origin,
        eye_controls=eye,
        line_grid=rrb.LineGrid3D(visible=False),
        background=[10, 12, 20],
    )


def local_views(origin: str, tether_km: float) -> list[rrb.Spatial3DView]:
    """The tether in the local frame from the side (looking along the orbit normal: pitch is
    the angle from the vertical) and along the track (roll), each with its own guides."""
    h = 0.4 * tether_km
    d = 2.6 * tether_km
    sides = (
        ("side", [0.0, -d, h], "Tether, local frame, side view: pitch (km)", "along"),
        ("along", [d, 0.0, h], "Tether, local frame, along-track view: roll (km)", "side"),
    )
    views = []
    for _, position, name, other in sides:
        eye = rrb.EyeControls3D(
            position=position, look_target=[0.0, 0.0, h], eye_up=[0.0, 0.0, 1.0]
        )
        grid = rrb.LineGrid3D(visible=True, spacing=tether_km / 4, plane=rr.components.Plane3D.XY)
        contents = ["$origin/**", f"- $origin/guides/{other}/**"]
        views.append(
            rrb.Spatial3DView(
                name=name, origin=origin, contents=contents, eye_controls=eye, line_grid=grid
            )
        )
    return views


def _panels(speed: float) -> list[Any]:
    """The time panel collapsed to its controls (the views show the whole run); a recording
    opened from a file plays."""
    return [
        rrb.TimePanel(timeline=TIMELINE, playback_speed=speed, state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.BlueprintPanel(state="collapsed"),
    ]


def _series_title(name: str) -> str:
    title, unit = field_label(name)
    return f"{title} ({unit})" if unit else title


@dataclass(frozen=True)
class Layout:
    """What a run's blueprint depends on, rounded so that the runs of a sweep share a few
    (each layout's blueprint is made once per process, :func:`layout_blueprint`)."""

    playback_speed: float
    orbit_extent: float  #: largest orbit radius to frame, scene units (2 significant digits)
    tether_km: float  #: the fully deployed length, km
    extra: tuple[str, ...] = ()
    ranges: tuple[tuple[str, float, float], ...] = ()  #: (series kind, low, high)

    @classmethod
    def for_run(cls, facts: RunFacts, tether_km: float) -> Layout:
        extent = float(f"{facts.extent * 1.05:.2g}")
        ranges = tuple((k, lo, hi) for k, (lo, hi) in sorted(facts.ranges.items()))
        return cls(playback_speed(facts.end_s), extent, float(tether_km), facts.extra, ranges)


def blueprint(layout: Layout) -> rrb.Blueprint:
    """The layout of one run's recording: on the left the orbit beside what the run was, and
    the two local views below; on the right the series, one above the other, tall enough for
    labelled ticks (pitch and roll the tallest); the whole run plays in about a minute."""
    r = {kind: (lo, hi) for kind, lo, hi in layout.ranges}
    series = [
        _series_view("Pitch and roll (deg)", "/series/attitude_deg", r.get("attitude")),
        _series_view("Tether length (km)", "/series/length_km", r.get("length")),
        _series_view(
            "Pitch rate (units of n, the initial orbit's mean motion)",
            "/series/pitch_rate_n",
            r.get("pitch_rate"),
        ),
    ]
    series += [
        _series_view(_series_title(name), f"/series/{name}", r.get(name)) for name in layout.extra
    ]
    document = rrb.TextDocumentView(name="The run", origin="/run")
    orbit = orbit_view("/world", layout.orbit_extent, "Orbit (1 unit = 1000 km)")
    scene = rrb.Vertical(
        rrb.Horizontal(orbit, document, column_shares=[3, 2]),
        rrb.Horizontal(*local_views("/local", layout.tether_km)),
        row_shares=[1, 1],
    )
    right = rrb.Vertical(*series, row_shares=[2] + [1] * (len(series) - 1))
    root = rrb.Horizontal(scene, right, column_shares=[5, 3])
    return rrb.Blueprint(root, *_panels(layout.playback_speed))


@functools.lru_cache(maxsize=64)
def layout_blueprint(layout: Layout) -> bytes:
    """The ``.rbl`` of a layout's blueprint (application id ``tetherlift``), made once."""
    return blueprint_file(APPLICATION_ID, blueprint(layout))


def blueprint_file(application_id: str, layout: rrb.Blueprint) -> bytes:
    """``layout`` as a blueprint file (``.rbl``), written by the SDK (``Blueprint.save``)."""
    # A scratch directory that cannot be removed (an I/O error) is the system's to clean up,
    # not a reason to fail a recording that was written.
    with tempfile.TemporaryDirectory(
        prefix="tetherlift-rbl-", ignore_cleanup_errors=True
    ) as scratch:
        path = Path(scratch) / "layout.rbl"
        try:
            layout.save(application_id, path)
        except RuntimeError as exc:  # the SDK's writer says an I/O error as "... (os error N)"
            raise _os_error(exc, path) from exc
        return path.read_bytes()


def _os_error(exc: RuntimeError, path: Path) -> BaseException:
    """The SDK's error as the ``OSError`` it reports (a full disk, an I/O error: the
    environment's, not a bug), or the error itself when it names no system error."""
    found = re.search(r"\(os error (\d+)\)", str(exc))
    if not found:
        return exc
    number = int(found.group(1))
    return OSError(number, os.strerror(number), str(path))


@dataclass(frozen=True)
class ComparedRun:
    """One run of a comparison, as its blueprint and key show it."""

    key: str
    label: str
    colour_name: str
    facts: RunFacts
    tether_km: float
    metrics: Mapping[str, float]
    outcome: str


def comparison_markdown(title: str, runs: Sequence[ComparedRun]) -> str:
    """The comparison's key: each run's colour, what tells it apart, and its result."""
    lines = [
        f"## {title}",
        "",
        "| colour | run | apogee gain | δ | status |",
        "|---|---|---|---|---|",
    ]
    for run in runs:
        m = run.metrics
        lines.append(
            f"| {run.colour_name} | {run.label} | {m.get('apogee_gain_km', math.nan):+,.1f} km "
            f"| {m.get('delta', math.nan):.4f} n | {run.outcome} |"
        )
    lines += ["", "δ: the pitch rate at release, units of n. Diamonds: each run's release."]
    return "\n".join(lines)


def comparison_blueprint(runs: Sequence[ComparedRun]) -> rrb.Blueprint:
    """Runs side by side: their orbits and tethers in a row, titled with their result; the
    key; below, one view per series kind holding every run's series (no legend over the
    plots: the colours are named in the titles and the key)."""
    columns = []
    for run in runs:
        m = run.metrics
        result = (
            f"apogee {m.get('apogee_gain_km', math.nan):+,.0f} km, "
            f"δ {m.get('delta', math.nan):.3f} n"
        )
        extent = float(f"{run.facts.extent * 1.05:.2g}")
        orbit = orbit_view(
            f"/runs/{run.key}/world", extent, f"{run.colour_name}: {run.label} · {result}"
        )
        side = local_views(f"/runs/{run.key}/local", run.tether_km)[0]
        side.name = f"{run.colour_name}: tether, side view (km)"
        columns.append(rrb.Vertical(orbit, side, row_shares=[3, 2]))
    ranges = _merged_ranges([run.facts for run in runs])
    series = [
        _series_view("Pitch (deg)", "/series/pitch_deg", ranges["pitch"], legend=False),
        _series_view("Roll (deg)", "/series/roll_deg", ranges["roll"], legend=False),
        _series_view("Tether length (km)", "/series/length_km", ranges["length"], legend=False),
        _series_view("Pitch rate (n)", "/series/pitch_rate_n", ranges["pitch_rate"], legend=False),
    ]
    for name in runs[0].facts.extra if runs else ():
        series.append(
            _series_view(_series_title(name), f"/series/{name}", ranges[name], legend=False)
        )
    key = rrb.TextDocumentView(name="The runs", origin="/compared")
    top = rrb.Horizontal(*columns, key, column_shares=[2] * len(columns) + [1.6])
    bottom = rrb.Grid(*series, grid_columns=min(3, len(series)))
    end_s = max(run.facts.end_s for run in runs)
    return rrb.Blueprint(
        rrb.Vertical(top, bottom, row_shares=[3, 2]), *_panels(playback_speed(end_s))
    )


def _merged_ranges(facts: Sequence[RunFacts]) -> dict[str, tuple[float, float]]:
    out: dict[str, tuple[float, float]] = {}
    for f in facts:
        for kind, (lo, hi) in f.ranges.items():
            a, b = out.get(kind, (lo, hi))
            out[kind] = (min(a, lo), max(b, hi))
    return out


# --- files -----------------------------------------------------------------------------------


def encode_recording(
    application_id: str,
    recording_id: str,
    send: Callable[[rr.RecordingStream], bytes],
) -> bytes:
    """The ``.rrd`` bytes of one recording: ``send(stream)`` logs its data and returns its
    blueprint file (``.rbl`` bytes, :func:`blueprint_file`), which goes into the recording
    as its blueprint store.

    One recording stream a file, read through a binary stream: the caller writes the bytes,
    so a write error (a full disk) is raised, not left to a writer thread. The blueprint is
    logged as a file (``log_file_from_contents``), not sent with ``send_blueprint``: every
    ``send_blueprint`` (and ``save(default_blueprint=...)``) makes a blueprint stream whose
    two threads the SDK never frees, which a worker writing thousands of recordings cannot
    afford. The stream's own threads are freed before returning (:func:`_release_streams`)."""
    try:
        return _encode(application_id, recording_id, send)
    finally:
        _release_streams(application_id)


def _encode(application_id: str, recording_id: str, send: Callable) -> bytes:
    rec = rr.RecordingStream(application_id, recording_id=recording_id, send_properties=False)
    stream = rec.binary_stream()
    try:
        layout = send(rec)
        rec.log_file_from_contents("blueprint.rbl", layout)
        return bytes(stream.read(flush=True))
    except BaseException as exc:
        with contextlib.suppress(Exception):
            stream.read(flush=True)  # taken, so that the stream has nothing to drop, and warn
        # The error's traceback keeps the frames it went through, and the stream with them:
        # their locals go (the frames stay, for the message and lines).
        traceback.clear_frames(exc.__traceback__)
        raise
    finally:
        del rec, stream


def _release_streams(application_id: str) -> None:
    """Free the threads of the recording streams no longer referenced. Dropping a stream
    leaves its threads until the SDK sweeps orphaned streams, which ``rr.init`` does (its
    documented side effect: "any recordings which are otherwise orphaned will also be
    destructed"); ``init_logging=False``: no global recording is made."""
    rr.init(application_id, init_logging=False)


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
        result,
        system,
        run_id=run_id,
        study=study,
        run_config=run_config,
        max_scene_frames=max_scene_frames,
    )
    # The data are checked before a stream is opened: a bad trajectory starts no thread.
    trajectory_columns(story.trajectory)

    def send(rec: rr.RecordingStream) -> bytes:
        facts = send_run(rec, story)
        send_properties(rec, story)
        return layout_blueprint(Layout.for_run(facts, story.system.max_length_km))

    return atomic_write_bytes(path, encode_recording(APPLICATION_ID, run_id, send))


def is_whole_recording(path: str | os.PathLike[str], *, decode: bool = False) -> bool:
    """``path`` opens with the SDK as a whole recording: one recording store and its
    blueprint, listed by the file's footer (its manifest, written last: a file cut short has
    none, and the SDK checks it). ``decode``: every chunk of both read too. A truncated,
    empty or foreign file fails."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # "no footer/manifest": not whole
            reader = rr.chunk.RrdReader(str(path))
            stores = [*reader.recordings(), *reader.blueprints()]
            if [s.kind for s in stores] != ["recording", "blueprint"]:
                return False
            return not decode or all(reader.store(store=s).stream().to_chunks() for s in stores)
    except Exception:  # the SDK's decoding errors have no common public type
        return False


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
        """A whole recording (:func:`is_whole_recording`)."""
        return is_whole_recording(path)
