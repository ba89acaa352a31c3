"""The released payload: its position and velocity, Eqs. (5)-(8), and its orbit, Eqs. (9)-(15).

Inertial frame of the paper: ``X`` along the normal of the original orbit, ``Y-Z`` the
original orbital plane, ``theta`` measured from ``Y``. Units: km, s, rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .params import MU_EARTH_KM3_S2


def payload_state(
    R_km: float,
    R_rate_kms: float,
    theta_rad: float,
    theta_rate_rad_s: float,
    alpha_rad: float,
    alpha_rate_rad_s: float,
    gamma_rad: float,
    gamma_rate_rad_s: float,
    r2_km: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Payload position and velocity in the inertial frame, Eqs. (5)-(6).

    The tether length is fixed (deployment has ended), so ``V2 = R_dot + omega x r2``.

    Parameters
    ----------
    R_km, R_rate_kms : float
        C.m. radius, km, and its rate, km/s.
    theta_rad, theta_rate_rad_s : float
        C.m. true anomaly, rad, and its rate, rad/s.
    alpha_rad, alpha_rate_rad_s, gamma_rad, gamma_rate_rad_s : float
        Pitch, roll and their rates (rad, rad/s).
    r2_km : float
        Payload distance from the c.m., km.

    Returns
    -------
    R2_km, V2_kms : ndarray, shape (3,)
        ``[X2, Y2, Z2]`` in km and ``[V2X, V2Y, V2Z]`` in km/s.

    Notes
    -----
    The printed ``V2Z`` of Eq. (6) lacks a ``sin gamma`` on its last term; this is the
    derivative of Eq. (5) itself.
    """
    ct, st = math.cos(theta_rad), math.sin(theta_rad)
    cta, sta = math.cos(theta_rad + alpha_rad), math.sin(theta_rad + alpha_rad)
    cg, sg = math.cos(gamma_rad), math.sin(gamma_rad)
    w = theta_rate_rad_s + alpha_rate_rad_s
    position = np.array([-r2_km * sg, R_km * ct + r2_km * cg * cta, R_km * st + r2_km * cg * sta])
    velocity = np.array(
        [
            -r2_km * gamma_rate_rad_s * cg,
            R_rate_kms * ct
            - R_km * theta_rate_rad_s * st
            - r2_km * w * cg * sta
            - r2_km * gamma_rate_rad_s * sg * cta,
            R_rate_kms * st
            + R_km * theta_rate_rad_s * ct
            + r2_km * w * cg * cta
            - r2_km * gamma_rate_rad_s * sg * sta,
        ]
    )
    return position, velocity


@dataclass(frozen=True)
class OrbitElements:
    """Orbit of a point mass from its position and velocity (km, km/s)."""

    radius_km: float
    speed_kms: float
    cos_flight_angle: float  #: ``cos beta2``, Eq. (9): radial line vs velocity
    semimajor_axis_km: float  #: Eq. (10); ``inf`` on an escape orbit
    eccentricity: float  #: Eq. (11)
    apogee_radius_km: float  #: ``a2 (1 + e2)``; ``inf`` on an escape orbit
    perigee_radius_km: float
    inclination_deg: float  #: to the original orbital plane, Eqs. (13)-(15)
    angular_momentum_km2_s: np.ndarray  #: ``h2 = R2 x V2``, Eq. (13)


def orbit_elements(
    position_km: np.ndarray, velocity_kms: np.ndarray, mu_km3_s2: float = MU_EARTH_KM3_S2
) -> OrbitElements:
    """Orbital elements of the released payload, Eqs. (9)-(15).

    Parameters
    ----------
    position_km, velocity_kms : array_like, shape (3,)
        Inertial position (km) and velocity (km/s) in the paper's ``X, Y, Z`` frame.
    mu_km3_s2 : float
        Gravitational constant ``K``, km^3/s^2.
    """
    # Plain floats: this runs once per run, and NumPy's per-call overhead on 3-vectors
    # would be most of its cost.
    x, y, z = (float(c) for c in position_km)
    vx, vy, vz = (float(c) for c in velocity_kms)
    r = math.sqrt(x * x + y * y + z * z)
    v = math.sqrt(vx * vx + vy * vy + vz * vz)
    cos_beta = (x * vx + y * vy + z * vz) / (r * v)
    nu = r * v * v / mu_km3_s2  # R2 V2^2 / K
    e2 = math.sqrt(max((nu - 1.0) ** 2 + nu * (2.0 - nu) * cos_beta**2, 0.0))
    if nu < 2.0:
        a2 = r / (2.0 - nu)
        apogee = a2 * (1.0 + e2)
    else:  # parabolic or hyperbolic: no apogee
        a2 = math.inf if nu == 2.0 else r / (2.0 - nu)
        apogee = math.inf
    perigee = a2 * (1.0 - e2) if math.isfinite(a2) else r * (1.0 - cos_beta**2) * nu / 2.0
    h = np.array([y * vz - z * vy, z * vx - x * vz, x * vy - y * vx])  # Eq. (13)
    # Eq. (15) in its quadrant-safe form: tan i2 = sqrt(hY^2 + hZ^2) / hX.
    inclination = math.degrees(math.atan2(math.hypot(h[1], h[2]), h[0]))
    return OrbitElements(r, v, cos_beta, a2, e2, apogee, perigee, inclination, h)
