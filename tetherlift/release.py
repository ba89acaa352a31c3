"""The release: when the payload is let go, and the orbit it is let go on.

Two typed choices, :class:`SimulatedRelease` (the run is integrated and released at the first
upward crossing of the local vertical after deployment) and :class:`PrescribedRelease`
(Table 1: on the vertical at perigee with a given pitch rate, no integration). The rules
both engines share live here: the initial state, the release-at-deployment-end rule, the
no-release classification and the release metrics (Eqs. 5-15, 26, 29).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np

from .closed_form import eq26_apogee_radius_km, rule_7_4delta_gain_km
from .orbit import orbit_elements, payload_state
from .params import InitialAttitude, InitialOrbit, TetherSystem
from .result import FLIPPED, RELEASED, TIMEOUT, TUMBLING, RunResult
from .validation import check_fields, param


@dataclass(frozen=True)
class SimulatedRelease:
    """Release at the first instant after deployment at which the tether crosses the local
    vertical with the payload above the orbiter, moving forward: ``alpha = 0 (mod 2 pi)``,
    ``cos alpha > 0``, ``alpha' > 0``, located by root finding.

    Parameters
    ----------
    max_wait_orbits : float
        Give up (``no_release``/``timeout``) this many orbital periods of the initial orbit
        after deployment ends.
    """

    section: ClassVar[str] = "release"
    mode: ClassVar[str] = "simulate"
    max_wait_orbits: float = param(3.0, gt=0, le=1000, doc="wait after deployment, orbits")

    def __post_init__(self) -> None:
        check_fields(self, self.section)


@dataclass(frozen=True)
class PrescribedRelease:
    """Release on the local vertical at perigee with a prescribed pitch rate (Table 1).

    Parameters
    ----------
    pitch_rate : float
        Pitch rate at release, in units of the local orbital rate at perigee
        (``rate_reference='local'``, Table 1's reading) or of the mean motion ``n``
        (``'mean'``).
    rate_reference : {'local', 'mean'}
    """

    section: ClassVar[str] = "release"
    mode: ClassVar[str] = "prescribed"
    pitch_rate: float = param(0.1, doc="pitch rate at release, in units of rate_reference")
    rate_reference: Literal["local", "mean"] = param(
        "local", choices=("local", "mean"), doc="local: theta_dot at perigee; mean: n"
    )

    def __post_init__(self) -> None:
        check_fields(self, self.section)


Release = SimulatedRelease | PrescribedRelease
#: The release choices by ``release.mode``.
RELEASES: dict[str, type[SimulatedRelease] | type[PrescribedRelease]] = {
    SimulatedRelease.mode: SimulatedRelease,
    PrescribedRelease.mode: PrescribedRelease,
}


def initial_state(orbit: InitialOrbit, attitude: InitialAttitude) -> np.ndarray:
    """Dimensionless initial state: the c.m. on its Keplerian orbit, the given attitude."""
    e = orbit.eccentricity
    nu = math.radians(orbit.true_anomaly_deg)
    p = 1.0 - e * e  # semi-latus rectum / a
    R = p / (1.0 + e * math.cos(nu))
    return np.array(
        [
            R,
            e * math.sin(nu) / math.sqrt(p),
            nu,
            math.sqrt(p) / (R * R),
            math.radians(attitude.pitch_deg),
            attitude.pitch_rate,
            math.radians(attitude.roll_deg),
            attitude.roll_rate,
        ]
    )


def release_metrics(
    y: np.ndarray,
    release_time_s: float,
    system: TetherSystem,
    orbit: InitialOrbit,
) -> dict:
    """Release metrics from the dimensionless state ``y`` at the release (Eqs. 5-15, 26, 29)."""
    return release_metrics_of(
        y,
        release_time_s,
        a_km=orbit.semimajor_axis_km,
        n_rad_s=orbit.mean_motion_rad_s,
        r2_km=system.payload_offset_km,
        apogee_km=orbit.apogee_radius_km,
        perigee_km=orbit.perigee_radius_km,
    )


def release_metrics_of(y, release_time_s, *, a_km, n_rad_s, r2_km, apogee_km, perigee_km) -> dict:
    """:func:`release_metrics` of one release (``y`` of shape (8,), float arguments) or of many
    (``y`` of shape (8, N), arrays of N): the same equations for every engine.

    ``a_km``, ``n_rad_s``: semimajor axis and mean motion of the initial orbit; ``r2_km``: the
    payload's distance from the c.m.; ``apogee_km``, ``perigee_km``: the initial orbit's radii.
    """
    R, dR, theta, dtheta, alpha, dalpha, gamma, dgamma = np.asarray(y, dtype=float)
    position, velocity = payload_state(
        R * a_km,
        dR * a_km * n_rad_s,
        theta,
        dtheta * n_rad_s,
        alpha,
        dalpha * n_rad_s,
        gamma,
        dgamma * n_rad_s,
        r2_km,
    )
    el = orbit_elements(position, velocity)
    one = np.ndim(R) == 0
    delta = float(dalpha) if one else dalpha
    values = {
        "release_time_s": release_time_s,
        "delta": delta,
        "apogee_gain_km": el.apogee_radius_km - apogee_km,
        "apogee_gain_from_perigee_km": el.apogee_radius_km - perigee_km,
        "semimajor_axis_gain_km": el.semimajor_axis_km - a_km,
        "semimajor_axis_after_km": el.semimajor_axis_km,
        "apogee_radius_after_km": el.apogee_radius_km,
        "perigee_radius_after_km": el.perigee_radius_km,
        "eccentricity_after": el.eccentricity,
        "inclination_change_deg": el.inclination_deg,
        "r2_km": r2_km,
        "rule_7_4delta_km": rule_7_4delta_gain_km(r2_km, delta),
        # Eq. (26) with the paper's R, the radius of the (circular) initial orbit: a. On a
        # circular orbit this is Ra2 - R of Eq. (29); for e > 0 it is only a reference.
        "eq26_apogee_gain_km": eq26_apogee_radius_km(a_km, r2_km, delta) - a_km,
        "release_position_km": position,
        "release_velocity_kms": velocity,
        "release_elements": el,
    }
    if one:
        for key in ("rule_7_4delta_km", "eq26_apogee_gain_km"):
            values[key] = float(values[key])
    return values


def release_from_prescribed_state(
    system: TetherSystem,
    orbit: InitialOrbit,
    delta: float,
    rate_reference: str = "local",
) -> RunResult:
    """Release with the tether on the local vertical at perigee and a prescribed pitch rate.

    The c.m. is at perigee of ``orbit`` (``R = r_p``, ``R_dot = 0``), ``alpha = gamma = 0``,
    ``gamma_dot = 0`` and ``alpha_dot = delta * w`` with ``w`` the local orbital rate at
    perigee ``theta_dot_p = v_p / r_p`` (``rate_reference='local'``, Table 1's reading) or the
    mean motion ``n`` (``'mean'``). The orbit follows from the same code as a simulated
    release; ``delta`` in the result is in units of ``n``.
    """
    release = PrescribedRelease(delta, rate_reference)  # checks the arguments
    peri = InitialOrbit(orbit.perigee_radius_km, orbit.eccentricity, 0.0)
    y = initial_state(peri, InitialAttitude())
    y[5] = release.pitch_rate * (y[3] if release.rate_reference == "local" else 1.0)
    values = release_metrics(y, 0.0, system, peri)
    return RunResult(status=RELEASED, deployment_end_s=0.0, **values)


def released_at_deployment_end(y) -> bool:
    """Deployment ended exactly on the vertical, moving up (or at rest there): release now.

    Both engines apply this rule before the post-deployment wait.
    """
    at_rest = y[5] == 0.0 and y[6] == 0.0 and y[7] == 0.0
    return abs(math.sin(y[4])) <= 1e-15 and math.cos(y[4]) > 0.0 and (y[5] > 0.0 or at_rest)


#: What a crossing of the local vertical (``sin alpha = 0``) is, by :func:`crossing`.
RELEASE, INVERTED_BACKWARD, UPRIGHT_BACKWARD = "release", "inverted_backward", "upright_backward"


def crossing(alpha_rad: float, rising: bool) -> str | None:
    """What a zero of ``sin alpha`` after deployment is; the same rule for every engine.

    Rising through the upright vertical (``cos alpha > 0``) is the release; rising with
    ``cos alpha <= 0`` is a backward swing through the inverted vertical (payload below);
    falling through the upright vertical is a backward crossing of it; falling through the
    inverted vertical counts for nothing.
    """
    upright = math.cos(alpha_rad) > 0.0
    if rising:
        return RELEASE if upright else INVERTED_BACKWARD
    return UPRIGHT_BACKWARD if upright else None


def no_release_reason(inverted_backward: int, upright_backward: int, alpha_dep_rad: float) -> str:
    """Why the wait ended without a release; the same rule for both engines.

    ``tumbling``: the tether swung backwards through both the inverted and the upright
    vertical; ``flipped``: through the inverted vertical only, or the payload was below the
    orbiter when deployment ended; ``timeout``: neither.
    """
    if inverted_backward and upright_backward:
        return TUMBLING
    if inverted_backward or math.cos(alpha_dep_rad) < 0.0:
        return FLIPPED
    return TIMEOUT
