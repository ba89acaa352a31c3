"""Rerun sink: one run as a Rerun recording (``recording.rrd``), with a blueprint.

Timeline ``sim_time``: the simulation time, a duration from the start of the run.

Entities (3-D scene in the paper's inertial X-Y-Z frame, ``X`` the orbit normal, shown up;
**1 scene unit = 1000 km**, :data:`~pipeline.sinks.scene.SCENE_UNIT_KM`)

Scene scale and colours: :mod:`pipeline.sinks.scene`.

``/world/earth``
    Static ellipsoid, the Earth.
``/world/cm_track``
    Static line strip, the centre-of-mass track over the whole run.
``/world/orbiter``, ``/world/payload``, ``/world/tether``
    The two ends (points) and the tether (a line between them) over time, on a coarser grid
    of at most ``max_scene_frames`` samples that always includes the last one.
``/world/release_orbit``
    From the release on, the payload's new orbit (a line strip).
``/series/attitude_deg``
    Pitch and roll, deg (two series).
``/series/length_km``
    Deployed tether length, km.
``/series/pitch_rate_n``
    Pitch rate, in units of the mean motion ``n``.

The time series have one row per trajectory sample. Everything that changes over time is
sent as columns (:func:`rerun.send_columns`), not one log call per sample. The run's
outcome is a recording property ``run``.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

import tetherlift as tl

from ..files import atomic_path
from .rerun_compat import close, save_with_blueprint
from .scene import (
    EARTH,
    EARTH_RADIUS_KM,
    ORBITER,
    PAYLOAD,
    ROLL,
    SCENE_FRAMES,
    SCENE_UNIT_KM,
    TETHER,
    TRACK,
    body_positions,
    release_of,
    scene_indices,
    trajectory_columns,
)

TIMELINE = "sim_time"

EARTH_PATH = "/world/earth"
TRACK_PATH = "/world/cm_track"
ORBITER_PATH = "/world/orbiter"
PAYLOAD_PATH = "/world/payload"
TETHER_PATH = "/world/tether"
RELEASE_ORBIT_PATH = "/world/release_orbit"
ATTITUDE_PATH = "/series/attitude_deg"
LENGTH_PATH = "/series/length_km"
PITCH_RATE_PATH = "/series/pitch_rate_n"


def blueprint() -> rrb.Blueprint:
    """The layout: the orbit and a view following the tether, beside the time series."""
    scene = rrb.Vertical(
        rrb.Spatial3DView(name="Orbit", origin="/world"),
        rrb.Spatial3DView(
            name="Tether (follows the orbiter)",
            origin="/world",
            contents=[ORBITER_PATH, PAYLOAD_PATH, TETHER_PATH],
            eye_controls=rrb.EyeControls3D(tracking_entity=ORBITER_PATH),
        ),
        row_shares=[2, 1],
    )
    series = rrb.Vertical(
        rrb.TimeSeriesView(name="Pitch and roll (deg)", origin=ATTITUDE_PATH),
        rrb.TimeSeriesView(name="Tether length (km)", origin=LENGTH_PATH),
        rrb.TimeSeriesView(name="Pitch rate (n)", origin=PITCH_RATE_PATH),
    )
    return rrb.Blueprint(rrb.Horizontal(scene, series, column_shares=[3, 2]))


def log_run(
    rec: rr.RecordingStream,
    trajectory: tl.Trajectory,
    system: tl.TetherSystem,
    release: Mapping[str, Any] | None = None,
    *,
    properties: Mapping[str, str | float] | None = None,
    max_scene_frames: int = 1000,
) -> None:
    """Log one run into an open recording stream.

    Parameters
    ----------
    rec : rerun.RecordingStream
        The stream, already connected to its sink (file, viewer, memory).
    trajectory : tetherlift.Trajectory
        The sampled run.
    system : tetherlift.TetherSystem
        The tether system, for the positions of the orbiter and the payload.
    release : mapping, optional
        ``release_time_s``, ``position_km`` and ``velocity_kms`` of the payload at the
        release; ``None`` if the payload was not released.
    properties : mapping of str to str or float, optional
        Sent as the recording property ``run`` (e.g. run id, status, metrics).
    max_scene_frames : int
        At most this many samples of the moving 3-D entities.

    Raises
    ------
    ValueError
        If the trajectory's fields are not 1-D arrays of one common, non-zero length.
    """
    columns = trajectory_columns(trajectory)
    scene = body_positions(columns, system)
    frames = scene_indices(columns["t_s"].size, max_scene_frames)

    if properties:
        rec.send_property("run", rr.AnyValues(**properties))
    rec.log("/world", rr.ViewCoordinates.RIGHT_HAND_X_UP, static=True)
    earth = [[EARTH_RADIUS_KM / SCENE_UNIT_KM] * 3]
    rec.log(
        EARTH_PATH,
        rr.Ellipsoids3D(half_sizes=earth, colors=[EARTH], fill_mode=rr.components.FillMode.Solid),
        static=True,
    )
    track = rr.LineStrips3D([scene["cm"][frames]], colors=[TRACK], radii=rr.Radius.ui_points(0.5))
    rec.log(TRACK_PATH, track, static=True)
    points = rr.Radius.ui_points(4.0)
    rec.log(ORBITER_PATH, rr.Points3D.from_fields(colors=[ORBITER], radii=points), static=True)
    rec.log(PAYLOAD_PATH, rr.Points3D.from_fields(colors=[PAYLOAD], radii=points), static=True)
    line = rr.Radius.ui_points(1.0)
    rec.log(TETHER_PATH, rr.LineStrips3D.from_fields(colors=[TETHER], radii=line), static=True)

    frame_time = [rr.TimeColumn(TIMELINE, duration=columns["t_s"][frames])]
    orbiter, payload = scene["orbiter"][frames], scene["payload"][frames]
    rec.send_columns(ORBITER_PATH, frame_time, rr.Points3D.columns(positions=orbiter))
    rec.send_columns(PAYLOAD_PATH, frame_time, rr.Points3D.columns(positions=payload))
    tether = np.stack([orbiter, payload], axis=1)  # (frames, 2, 3): one 2-point strip a row
    rec.send_columns(TETHER_PATH, frame_time, rr.LineStrips3D.columns(strips=tether))

    if release is not None:
        conic_km = tl.conic_points_km(
            np.asarray(release["position_km"], dtype=float),
            np.asarray(release["velocity_kms"], dtype=float),
            tl.MU_EARTH_KM3_S2,
        )
        rec.log(
            RELEASE_ORBIT_PATH,
            rr.LineStrips3D.from_fields(colors=[PAYLOAD], radii=line),
            static=True,
        )
        rec.send_columns(
            RELEASE_ORBIT_PATH,
            [rr.TimeColumn(TIMELINE, duration=[float(release["release_time_s"])])],
            rr.LineStrips3D.columns(strips=[conic_km / SCENE_UNIT_KM]),
        )

    time = [rr.TimeColumn(TIMELINE, duration=columns["t_s"])]
    attitude = np.column_stack([np.degrees(columns["alpha_rad"]), np.degrees(columns["gamma_rad"])])
    rec.log(
        ATTITUDE_PATH,
        rr.SeriesLines(names=["pitch", "roll"], colors=[PAYLOAD, ROLL]),
        static=True,
    )
    rec.send_columns(
        ATTITUDE_PATH,
        time,
        rr.Scalars.columns(scalars=attitude.ravel()).partition(np.full(attitude.shape[0], 2)),
    )
    rec.log(LENGTH_PATH, rr.SeriesLines(names="tether length", colors=[ORBITER]), static=True)
    rec.send_columns(LENGTH_PATH, time, rr.Scalars.columns(scalars=columns["length_km"]))
    rec.log(PITCH_RATE_PATH, rr.SeriesLines(names="pitch rate", colors=[PAYLOAD]), static=True)
    rec.send_columns(PITCH_RATE_PATH, time, rr.Scalars.columns(scalars=columns["alpha_rate"]))


def write_rrd_file(
    path: str | os.PathLike[str],
    result: tl.RunResult,
    system: tl.TetherSystem,
    *,
    run_id: str,
    max_scene_frames: int = 1000,
) -> Path:
    """Write one run to a Rerun ``.rrd`` file with the default :func:`blueprint`, atomically.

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
    run_id : str
        Identifier of the run.
    max_scene_frames : int
        As for :func:`log_run`.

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
    properties = {"run_id": run_id, "status": result.status, "status_reason": result.status_reason}
    properties.update(result.metrics())
    with atomic_path(path) as tmp:
        rec = rr.RecordingStream(application_id="tetherlift", recording_id=run_id)
        try:
            save_with_blueprint(rec, tmp, blueprint())
            rec.send_recording_name(run_id)
            log_run(
                rec,
                result.trajectory,
                system,
                release_of(result),
                properties=properties,
                max_scene_frames=max_scene_frames,
            )
            rec.flush()
        finally:
            close(rec)  # closes the file
    return path


class RerunSink:
    """``outputs.sinks: [rerun]``: ``recording.rrd``, for the Rerun viewer."""

    name = "rerun"
    file_name = "recording.rrd"

    def write(self, path: Path, record) -> None:
        write_rrd_file(
            path,
            record.result,
            record.system,
            run_id=record.run_id,
            max_scene_frames=SCENE_FRAMES,
        )

    def is_complete(self, path: Path) -> bool:
        """A whole recording: its footer and manifest are there (written last) and read."""
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # "no footer/manifest": the damage we look for
                rr.chunk.RrdReader(str(path)).store()
        except Exception:  # the SDK raises its own errors on truncated or foreign files
            return False
        return True
