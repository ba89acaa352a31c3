"""What both trajectory sinks show of a run: the scene, the tether's local frame, the release.

Both sinks draw the run in the paper's inertial ``X-Y-Z`` frame (``X`` the normal of the
original orbit) in scene units of :data:`SCENE_UNIT_KM` (1 unit = 1000 km, so the Earth has
radius 6.378), with the same colours; the moving bodies on a coarser grid of at most
``max_frames`` samples (:func:`scene_indices`).

The tether is also drawn in the *orbiting local-vertical frame* of the centre of mass
(:func:`tether_in_local_frame_km`): ``x`` along-track (the direction of orbital motion),
``y`` the orbit normal, ``z`` the local vertical (up, away from the Earth), in km, the
orbiter at the origin. Pitch is the tether's angle from ``z`` towards ``x``, roll its angle
out of the ``x-z`` plane, as in the paper.

After a release, the payload and the orbiter are shown leaving on their two-body orbits for
:data:`AFTER_RELEASE_FRACTION` of the payload's new period (:func:`motion_after_release`):
half a period takes the payload from its release point to the apogee of its new orbit.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

import tetherlift as tl

#: Length of one scene unit, km.
SCENE_UNIT_KM = 1000.0
#: Equatorial radius of the Earth, km (WGS 84).
EARTH_RADIUS_KM = 6378.137
#: Frames of the moving bodies per recording: plenty for viewing; series keep every sample.
SCENE_FRAMES = 200
#: Frames of the bodies' motion after the release.
AFTER_RELEASE_FRAMES = 60
#: How long the bodies are shown after the release, in periods of the payload's new orbit.
AFTER_RELEASE_FRACTION = 0.5
#: Wall-clock seconds a run takes to play in a viewer at the recorded playback speed (about).
PLAYBACK_S = 60.0

# Colours, RGB 0-255.
EARTH = (40, 95, 200)
TRACK = (170, 170, 170)
ORBITER = (240, 190, 25)
PAYLOAD = (230, 50, 50)
#: Violet: seen on the viewer's dark theme and on its light one (white vanished there).
TETHER = (175, 110, 245)
ROLL = (60, 160, 230)
#: The payload's path in the local frame: the tether's whole sweep, behind the tether.
TRAIL = (150, 120, 110)
GUIDE = (120, 120, 120)
RELEASE = (80, 220, 120)

#: The fields of :class:`tetherlift.Trajectory` that the viewers show in views of their own;
#: any other field (e.g. ``tension_N``) gets a time series of its own (:func:`field_label`).
CORE_FIELDS = (
    "t_s", "R_km", "R_rate_kms", "theta_rad", "theta_rate", "alpha_rad", "alpha_rate",
    "gamma_rad", "gamma_rate", "length_km",
)  # fmt: skip

_UNIT_SUFFIXES = {
    "N": "N", "km": "km", "kms": "km/s", "m": "m", "mps": "m/s", "s": "s", "deg": "deg",
    "rad": "rad", "kg": "kg", "rate": "n",
}  # fmt: skip
_FIELD_TITLES = {"tension_N": "Tether tension"}


def field_label(name: str) -> tuple[str, str]:
    """``(title, unit)`` of a trajectory field from its name: ``tension_N -> ("Tether tension",
    "N")``; the unit is the name's suffix (``_N``, ``_km``, ``_deg``, ...), ``""`` if none."""
    stem, _, suffix = name.rpartition("_")
    unit = _UNIT_SUFFIXES.get(suffix, "") if stem else ""
    words = name if suffix == "rate" or not unit else stem
    title = _FIELD_TITLES.get(name) or words.replace("_", " ").capitalize()
    return title, unit


def extra_fields(trajectory: tl.Trajectory) -> list[str]:
    """The trajectory's fields beyond :data:`CORE_FIELDS`, in declaration order."""
    return [name for name in trajectory.__dataclass_fields__ if name not in CORE_FIELDS]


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
    names = trajectory.__dataclass_fields__
    columns = {name: np.asarray(getattr(trajectory, name), dtype=float) for name in names}
    shapes = {name: c.shape for name, c in columns.items()}
    if len(set(shapes.values())) != 1 or columns["t_s"].ndim != 1 or columns["t_s"].size == 0:
        raise ValueError(f"trajectory fields must be 1-D arrays of one length >= 1: {shapes}")
    return columns


def body_positions(columns: dict[str, np.ndarray], system: tl.TetherSystem) -> dict:
    """C.m., orbiter and payload positions (N, 3) in scene units.

    Both sinks draw the same run: the last result is kept, so the second sink to ask for the
    same trajectory's positions gets them without computing them again."""
    names = ("R_km", "theta_rad", "alpha_rad", "gamma_rad", "length_km")
    key = (*(columns[name] for name in names), system)
    if _last_bodies and all(a is b for a, b in zip(_last_bodies[0], key, strict=True)):
        return _last_bodies[1]
    bodies = tl.body_positions_km(*key)
    result = {name: xyz / SCENE_UNIT_KM for name, xyz in bodies.items()}
    _last_bodies[:] = [key, result]
    return result


_last_bodies: list = []


def release_orbit(release: Mapping[str, Any]) -> np.ndarray:
    """The payload's orbit after the release (``tl.conic_points_km``), in scene units; the
    last one is kept (both sinks draw it)."""
    position = np.asarray(release["position_km"], dtype=float)
    velocity = np.asarray(release["velocity_kms"], dtype=float)
    key = position.tobytes() + velocity.tobytes()
    if not _last_orbit or _last_orbit[0] != key:
        conic = tl.conic_points_km(position, velocity, tl.MU_EARTH_KM3_S2) / SCENE_UNIT_KM
        conic.flags.writeable = False
        _last_orbit[:] = [key, conic]
    return _last_orbit[1]


_last_orbit: list = []


def scene_indices(n: int, max_frames: int) -> np.ndarray:
    """Every ``k``-th of ``n`` samples and the last, ``k`` the least giving ``<= max_frames``."""
    step = max(1, math.ceil(n / max(1, max_frames - 1)))
    return np.unique(np.append(np.arange(0, n, step), n - 1))


def tether_in_local_frame_km(columns: Mapping[str, np.ndarray]) -> np.ndarray:
    """The payload's position relative to the orbiter (N, 3), km, in the local frame.

    ``l (cos(gamma) sin(alpha), -sin(gamma), cos(gamma) cos(alpha))`` in (along-track, orbit
    normal, local vertical): the tether direction of Eq. (5) projected on the frame's axes.
    """
    alpha, gamma, length = columns["alpha_rad"], columns["gamma_rad"], columns["length_km"]
    cos_g = np.cos(gamma)
    return length[:, None] * np.column_stack(
        [cos_g * np.sin(alpha), -np.sin(gamma), cos_g * np.cos(alpha)]
    )


def tether_strips(
    orbiter: np.ndarray, payload: np.ndarray, bodies: np.ndarray | None = None
) -> np.ndarray | list[np.ndarray]:
    """The tether of each frame as a line strip from the orbiter to the payload.

    A rigid tether is the straight line between its ends' (frames, 3) positions: (frames, 2,
    3). A flexible tether (``bodies``, (frames, N + 2, 3): every body from the payload to the
    orbiter, :class:`tetherlift.BeadTrack`'s order, NaN for a bead not yet deployed) runs
    through its deployed beads, from the orbiter to the payload: one (points, 3) array a
    frame, as many points as bodies deployed then. The sinks draw whatever polylines this
    returns."""
    if bodies is None:
        return np.stack([orbiter, payload], axis=1)
    strips = []
    for frame in np.asarray(bodies, dtype=float):
        points = frame[::-1]  # from the orbiter
        strips.append(points[np.isfinite(points).all(axis=1)])
    return strips


def bodies_in_local_frame_km(positions_km: np.ndarray, theta_rad: np.ndarray) -> np.ndarray:
    """A flexible tether's bodies (samples, N + 2, 3; inertial, km, the orbiter last, as
    :class:`tetherlift.BeadTrack` holds them) relative to the orbiter, in the local frame of
    :func:`tether_in_local_frame_km` (``x`` along-track, ``y`` the orbit normal, ``z`` up;
    km): the c.m.'s frame at its angle ``theta_rad`` (samples,)."""
    relative = np.asarray(positions_km, dtype=float)
    relative = relative - relative[:, -1:, :]
    cos_t = np.cos(np.asarray(theta_rad, dtype=float))[:, None]
    sin_t = np.sin(np.asarray(theta_rad, dtype=float))[:, None]
    along = relative[..., 2] * cos_t - relative[..., 1] * sin_t
    up = relative[..., 1] * cos_t + relative[..., 2] * sin_t
    return np.stack([along, relative[..., 0], up], axis=-1)


def free_path_in_local_frame_km(after: AfterRelease) -> np.ndarray:
    """The released payload relative to the orbiter (N, 3), km, in the orbiter's local
    frame (``x`` along-track, ``y`` the orbit normal ``X``, ``z`` up), as
    :func:`tether_in_local_frame_km` gives it before the release."""
    relative = (after.payload - after.orbiter) * SCENE_UNIT_KM
    theta = np.arctan2(after.orbiter[:, 2], after.orbiter[:, 1])
    along = relative[:, 2] * np.cos(theta) - relative[:, 1] * np.sin(theta)
    up = relative[:, 1] * np.cos(theta) + relative[:, 2] * np.sin(theta)
    return np.column_stack([along, relative[:, 0], up])


def nice_range(values: np.ndarray, minimum_span: float = 0.0) -> tuple[float, float]:
    """Round bounds (multiples of 1, 2 or 5 x 10^k, about five steps) around the finite
    ``values``, at least ``minimum_span`` wide, with 0 in range if the values come near it:
    a plot on them gets labelled ticks."""
    finite = np.asarray(values, dtype=float)
    finite = finite[np.isfinite(finite)]
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    if lo > 0 and lo < 0.25 * hi:
        lo = 0.0
    if hi < 0 and hi > 0.25 * lo:
        hi = 0.0
    middle = 0.5 * (lo + hi)
    span = max(hi - lo, minimum_span)
    if span <= 1e-9 * max(abs(middle), 1.0):  # a constant: a span around it
        span = max(0.2 * abs(middle), 1.0)
    lo, hi = min(lo, middle - 0.5 * span), max(hi, middle + 0.5 * span)
    raw = (hi - lo) / 5.0
    exponent = math.floor(math.log10(raw))
    step = min(m * 10**exponent for m in (1, 2, 5, 10) if m * 10**exponent >= raw)
    low = math.floor(lo / step + 1e-9) * step
    high = math.ceil(hi / step - 1e-9) * step
    return float(f"{low:.6g}"), float(f"{high:.6g}")


def decade_range(values: np.ndarray) -> tuple[float, float]:
    """Bounds on multiples of a power of ten ``d``, the least with at most three steps of
    ``d`` across the finite ``values`` (0 kept in range near it, as :func:`nice_range`).

    The viewer labels the ticks of a plot at powers of ten, where they are far enough
    apart: a short plot shows two to four of them this way (0 and 1 for a tension of
    0-0.7 N, where round bounds of 0-0.8 gave ticks every 0.1, too close to be labelled)."""
    lo, hi = nice_range(values)
    span = hi - lo
    d = 10.0 ** math.ceil(math.log10(span / 3.0)) if span > 0 else 1.0
    low, high = math.floor(lo / d + 1e-9) * d, math.ceil(hi / d - 1e-9) * d
    return float(f"{low:.6g}"), float(f"{high:.6g}")


def local_frame_quaternions(theta_rad: np.ndarray) -> np.ndarray:
    """Orientation (N, 4; x, y, z, w) of the local frame in the inertial ``X-Y-Z`` frame.

    Its axes are along-track ``(0, -sin(theta), cos(theta))``, the orbit normal ``X`` and the
    local vertical ``(0, cos(theta), sin(theta))``: a rotation by ``theta`` about ``X`` after
    the fixed rotation that takes ``(x, y, z)`` to ``(Z, X, Y)`` (-120 deg about (1, 1, 1)).
    """
    half = 0.5 * np.asarray(theta_rad, dtype=float)
    s, c = np.sin(half), np.cos(half)
    # (s, 0, 0, c) * (-1/2, -1/2, -1/2, 1/2), Hamilton product, (x, y, z, w).
    return 0.5 * np.column_stack([s - c, s - c, -c - s, c + s])


def mean_motion_rad_s(columns: Mapping[str, np.ndarray]) -> float:
    """The mean motion ``n`` the rates are scaled with, from the trajectory itself:
    ``theta(t) - theta(0) = n * integral of theta_rate dt``."""
    t, theta, rate = columns["t_s"], columns["theta_rad"], columns["theta_rate"]
    integral = float(np.trapezoid(rate, t)) if t.size > 1 else 0.0
    return float(theta[-1] - theta[0]) / integral if integral > 0 else math.nan


def body_velocities_kms(
    columns: Mapping[str, np.ndarray], system: tl.TetherSystem, index: int = -1
) -> dict[str, np.ndarray]:
    """Inertial velocities (3,) of the c.m., orbiter and payload at sample ``index``, km/s.

    The c.m. moves with ``R' r_hat + R theta' theta_hat``; the ends add the tether's rotation,
    ``d/dt`` of Eq. (5)'s unit vector times their distances from the c.m. (the length is fixed
    once deployed; during deployment its rate is added too).
    """
    n = mean_motion_rad_s(columns)
    R, dR = columns["R_km"][index], columns["R_rate_kms"][index]
    th, dth = columns["theta_rad"][index], columns["theta_rate"][index] * n
    a, da = columns["alpha_rad"][index], columns["alpha_rate"][index] * n
    g, dg = columns["gamma_rad"][index], columns["gamma_rate"][index] * n
    r_hat = np.array([0.0, math.cos(th), math.sin(th)])
    t_hat = np.array([0.0, -math.sin(th), math.cos(th)])
    cm = dR * r_hat + R * dth * t_hat
    phi, dphi = th + a, dth + da
    along = np.array([-math.sin(g), math.cos(g) * math.cos(phi), math.cos(g) * math.sin(phi)])
    d_along = np.array(
        [
            -math.cos(g) * dg,
            -math.sin(g) * dg * math.cos(phi) - math.cos(g) * math.sin(phi) * dphi,
            -math.sin(g) * dg * math.sin(phi) + math.cos(g) * math.cos(phi) * dphi,
        ]
    )
    length = columns["length_km"]
    i = index % length.size
    j = i - 1 if i > 0 else min(i + 1, length.size - 1)
    dt = float(columns["t_s"][i] - columns["t_s"][j])
    dl = float(length[i] - length[j]) / dt if dt else 0.0  # deployment rate, km/s (0 once deployed)
    orbiter_off, payload_off = (float(x) for x in tl.end_offsets_km(length[i], system))
    # d = (m2 l + rho l^2 / 2) / m from the c.m. to the orbiter: dd/dl = (m2 + rho l) / m.
    rho_kg_km = system.tether_mass_kg / system.max_length_km
    dd_dl = (system.payload_mass_kg + rho_kg_km * length[i]) / system.total_mass_kg
    return {
        "cm": cm,
        "orbiter": cm + orbiter_off * d_along - dd_dl * dl * along,
        "payload": cm + payload_off * d_along + (1.0 - dd_dl) * dl * along,
    }


def kepler_positions_km(
    position_km: np.ndarray, velocity_kms: np.ndarray, dt_s: np.ndarray, mu_km3_s2: float
) -> np.ndarray | None:
    """Two-body positions (N, 3) at times ``dt_s`` after the state; ``None`` unless bound.

    Kepler's equation ``M = E - e sin(E)`` solved by Newton's method on all times at once.
    """
    r0, v0 = np.asarray(position_km, dtype=float), np.asarray(velocity_kms, dtype=float)
    r, v2 = math.sqrt(float(r0 @ r0)), float(v0 @ v0)
    energy = 0.5 * v2 - mu_km3_s2 / r
    if not energy < 0:
        return None
    a = -mu_km3_s2 / (2.0 * energy)
    h = _cross(r0, v0)
    e_vec = _cross(v0, h) / mu_km3_s2 - r0 / r
    e = math.sqrt(float(e_vec @ e_vec))
    p_hat = e_vec / e if e > 1e-12 else r0 / r
    q_hat = _cross(h / math.sqrt(float(h @ h)), p_hat)
    # The anomalies of the initial state.
    nu0 = math.atan2(float(r0 @ q_hat), float(r0 @ p_hat))
    E0 = 2.0 * math.atan2(
        math.sqrt(1 - e) * math.sin(nu0 / 2), math.sqrt(1 + e) * math.cos(nu0 / 2)
    )
    M = E0 - e * math.sin(E0) + math.sqrt(mu_km3_s2 / a**3) * np.asarray(dt_s, dtype=float)
    E = M.copy()
    for _ in range(30):
        step = (E - e * np.sin(E) - M) / (1.0 - e * np.cos(E))
        E -= step
        if np.max(np.abs(step)) < 1e-14:
            break
    x = a * (np.cos(E) - e)
    y = a * math.sqrt(1.0 - e * e) * np.sin(E)
    return x[:, None] * p_hat + y[:, None] * q_hat


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``u x v`` of two 3-vectors (``np.cross`` costs ten times more on one pair)."""
    return np.array(
        [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]]
    )


@dataclass(frozen=True)
class AfterRelease:
    """The two bodies on their own orbits after the release (scene units), and their times."""

    t_s: np.ndarray  #: simulation time, from just after the release
    orbiter: np.ndarray  #: (N, 3)
    payload: np.ndarray  #: (N, 3)


def motion_after_release(
    columns: Mapping[str, np.ndarray],
    system: tl.TetherSystem,
    release: Mapping[str, Any] | None,
    frames: int = AFTER_RELEASE_FRAMES,
    fraction: float = AFTER_RELEASE_FRACTION,
) -> AfterRelease | None:
    """Payload and orbiter on their two-body orbits for ``fraction`` of the payload's new
    period after the release; ``None`` if there is no release or the payload escapes."""
    if release is None:
        return None
    position = np.asarray(release["position_km"], dtype=float)
    velocity = np.asarray(release["velocity_kms"], dtype=float)
    mu = tl.MU_EARTH_KM3_S2
    energy = 0.5 * float(velocity @ velocity) - mu / float(np.linalg.norm(position))
    if not energy < 0 or not np.all(np.isfinite(velocity)):
        return None
    period_s = 2.0 * math.pi * math.sqrt((-mu / (2.0 * energy)) ** 3 / mu)
    dt = np.linspace(0.0, fraction * period_s, frames + 1)[1:]
    names = ("R_km", "theta_rad", "alpha_rad", "gamma_rad", "length_km")
    orbiter_km = tl.body_positions_km(*(columns[n][-1:] for n in names), system)["orbiter"][-1]
    velocities = body_velocities_kms(columns, system)
    payload = kepler_positions_km(position, velocity, dt, mu)
    orbiter = kepler_positions_km(orbiter_km, velocities["orbiter"], dt, mu)
    if payload is None or orbiter is None:
        return None
    t0 = float(release["release_time_s"])
    return AfterRelease(t0 + dt, orbiter / SCENE_UNIT_KM, payload / SCENE_UNIT_KM)


def playback_speed(duration_s: float, target_s: float = PLAYBACK_S) -> float:
    """A round playback speed (1, 1.25, 1.5, 2, 2.5, 3, 4, 5, 6, 8 x 10^k) at which
    ``duration_s`` of simulation plays in about ``target_s`` (within 12 %)."""
    if not duration_s > 0:
        return 1.0
    wanted = duration_s / target_s
    exponent = math.floor(math.log10(wanted))
    steps = (1.0, 1.25, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0)
    mantissa = wanted / 10**exponent
    best = min(steps, key=lambda s: abs(math.log(s / mantissa)))
    return float(f"{best * 10**exponent:.6g}")


# --- what the run was ------------------------------------------------------------------------


def run_parameters(run_config: Mapping[str, Any] | None) -> dict[str, Any]:
    """The run config as dotted names (``deployment.rate_mps``) -> values."""
    out: dict[str, Any] = {}

    def walk(node: Mapping[str, Any], prefix: str) -> None:
        for key, value in node.items():
            if isinstance(value, Mapping):
                walk(value, f"{prefix}{key}.")
            else:
                out[f"{prefix}{key}"] = value

    walk(run_config or {}, "")
    return out


def _number(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def _with_unit(key: str, value: Any) -> tuple[str, str]:
    """``("roll", "30°")`` for ``initial.roll_deg = 30.0``."""
    title, unit = field_label(key.rpartition(".")[2])
    shown = {"deg": "°", "n": " n", "": ""}.get(unit, f" {unit}")
    return title.lower(), f"{_number(value)}{shown}"


#: Sections whose non-default values name a run (the system's fields have no defaults: a
#: study of masses is told apart by its data directory, and the properties list them).
_NAMED_SECTIONS = {"initial": tl.InitialAttitude, "orbit": tl.InitialOrbit}


def headline(run_config: Mapping[str, Any] | None) -> list[str]:
    """What tells a run from another: the deployment scheme with its fields, then the initial
    attitude and orbit values that are not their defaults, and a prescribed release."""
    from tetherlift.validation import field_specs

    params = run_parameters(run_config)
    parts: list[str] = []
    if "deployment.scheme" in params:
        fields = [
            _with_unit(k, v)[1]
            for k, v in params.items()
            if k.startswith("deployment.") and k != "deployment.scheme"
        ]
        parts.append(" ".join([str(params["deployment.scheme"]), *fields]))
    for section, cls in _NAMED_SECTIONS.items():
        for name, spec in field_specs(cls).items():
            key = f"{section}.{name}"
            if key in params and (spec.required or params[key] != spec.default):
                if not spec.required:
                    parts.append(" ".join(_with_unit(key, params[key])))
    if params.get("release.mode") == "prescribed":
        parts.append(
            f"prescribed release, pitch rate {_number(params.get('release.pitch_rate'))} n"
        )
    return parts


def recording_name(study: str, run_config: Mapping[str, Any] | None, run_id: str) -> str:
    """``fig3 · uniform 15 m/s · roll 30°`` (the run id when there is nothing else)."""
    parts = [p for p in (study, *headline(run_config)) if p]
    return " · ".join(parts) if parts else run_id
