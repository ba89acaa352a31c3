"""The 3-D scene both trajectory sinks draw: its scale, the Earth, colours, the sampled frames.

Both sinks draw the run in the paper's inertial ``X-Y-Z`` frame (``X`` the normal of the
original orbit) in scene units of :data:`SCENE_UNIT_KM` (1 unit = 1000 km, so the Earth has
radius 6.378), with the same colours; the moving bodies on a coarser grid of at most
``max_frames`` samples (:func:`scene_indices`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

import tetherlift as tl

#: Length of one scene unit, km.
SCENE_UNIT_KM = 1000.0
#: Equatorial radius of the Earth, km (WGS 84).
EARTH_RADIUS_KM = 6378.137
#: Frames of the moving bodies per recording: plenty for viewing; series keep every sample.
SCENE_FRAMES = 200

# Colours, RGB 0-255.
EARTH = (40, 95, 200)
TRACK = (170, 170, 170)
ORBITER = (240, 190, 25)
PAYLOAD = (230, 50, 50)
TETHER = (255, 255, 255)
ROLL = (60, 160, 230)


def release_of(result: tl.RunResult) -> dict[str, Any] | None:
    """Release time, payload position and velocity of a released run; else ``None``."""
    if not result.released or result.release_position_km is None:
        return None
    return {
        "release_time_s": result.release_time_s,
        "position_km": result.release_position_km,
        "velocity_kms": result.release_velocity_kms,
    }


def trajectory_columns(trajectory: tl.Trajectory) -> dict[str, np.ndarray]:
    """The trajectory's fields as float arrays, checked to be 1-D of one non-zero length."""
    names = tl.Trajectory.__dataclass_fields__
    columns = {name: np.asarray(getattr(trajectory, name), dtype=float) for name in names}
    shapes = {name: c.shape for name, c in columns.items()}
    if len(set(shapes.values())) != 1 or columns["t_s"].ndim != 1 or columns["t_s"].size == 0:
        raise ValueError(f"trajectory fields must be 1-D arrays of one length >= 1: {shapes}")
    return columns


def body_positions(columns: dict[str, np.ndarray], system: tl.TetherSystem) -> dict:
    """C.m., orbiter and payload positions (N, 3) in scene units."""
    bodies = tl.body_positions_km(
        columns["R_km"],
        columns["theta_rad"],
        columns["alpha_rad"],
        columns["gamma_rad"],
        columns["length_km"],
        system,
    )
    return {name: xyz / SCENE_UNIT_KM for name, xyz in bodies.items()}


def scene_indices(n: int, max_frames: int) -> np.ndarray:
    """Every ``k``-th of ``n`` samples and the last, ``k`` the least giving ``<= max_frames``."""
    step = max(1, math.ceil(n / max(1, max_frames - 1)))
    return np.unique(np.append(np.arange(0, n, step), n - 1))
