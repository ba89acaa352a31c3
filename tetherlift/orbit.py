"""The released payload: its position and velocity, Eqs. (5)-(8), and its orbit, Eqs. (9)-(15).

Inertial frame of the paper: ``X`` along the normal of the original orbit, ``Y-Z`` the
original orbital plane, ``theta`` measured from ``Y``. Units: km, s, rad.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .params import MU_EARTH_KM3_S2


def payload_state(
    R_km,
    R_rate_kms,
    theta_rad,
    theta_rate_rad_s,
    alpha_rad,
    alpha_rate_rad_s,
    gamma_rad,
    gamma_rate_rad_s,
    r2_km,
) -> tuple[np.ndarray, np.ndarray]:
    """Payload position and velocity in the inertial frame, Eqs. (5)-(6).

    The tether length is fixed (deployment has ended), so ``V2 = R_dot + omega x r2``. Every
    argument may be a float or an array (broadcast together): one release or many.

    Parameters
    ----------
    R_km, R_rate_kms : float or array
        C.m. radius, km, and its rate, km/s.
    theta_rad, theta_rate_rad_s : float or array
        C.m. true anomaly, rad, and its rate, rad/s.
    alpha_rad, alpha_rate_rad_s, gamma_rad, gamma_rate_rad_s : float or array
        Pitch, roll and their rates (rad, rad/s).
    r2_km : float or array
        Payload distance from the c.m., km.

    Returns
    -------
    R2_km, V2_kms : ndarray, shape (..., 3)
        ``[X2, Y2, Z2]`` in km and ``[V2X, V2Y, V2Z]`` in km/s.

    Notes
    -----
    The printed ``V2Z`` of Eq. (6) lacks a ``sin gamma`` on its last term; this is the
    derivative of Eq. (5) itself.
    """
    ct, st = np.cos(theta_rad), np.sin(theta_rad)
    cta, sta = np.cos(theta_rad + alpha_rad), np.sin(theta_rad + alpha_rad)
    cg, sg = np.cos(gamma_rad), np.sin(gamma_rad)
    w = theta_rate_rad_s + alpha_rate_rad_s
    position = np.stack(
        np.broadcast_arrays(
            -r2_km * sg, R_km * ct + r2_km * cg * cta, R_km * st + r2_km * cg * sta
        ),
        axis=-1,
    )
    velocity = np.stack(
        np.broadcast_arrays(
            -r2_km * gamma_rate_rad_s * cg,
            R_rate_kms * ct
            - R_km * theta_rate_rad_s * st
            - r2_km * w * cg * sta
            - r2_km * gamma_rate_rad_s * sg * cta,
            R_rate_kms * st
            + R_km * theta_rate_rad_s * ct
            + r2_km * w * cg * cta
            - r2_km * gamma_rate_rad_s * sg * sta,
        ),
        axis=-1,
    )
    return position, velocity


@dataclass(frozen=True)
class OrbitElements:
    """Orbit of a point mass from its position and velocity (km, km/s).

    Fields are floats for one state, arrays for many.
    """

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
    position_km, velocity_kms : array_like, shape (3,) or (N, 3)
        Inertial position (km) and velocity (km/s) in the paper's ``X, Y, Z`` frame; one
        state, or N states at once.
    mu_km3_s2 : float
        Gravitational constant ``K``, km^3/s^2.
    """
    position = np.asarray(position_km, dtype=float)
    velocity = np.asarray(velocity_kms, dtype=float)
    x, y, z = np.moveaxis(position, -1, 0)
    vx, vy, vz = np.moveaxis(velocity, -1, 0)
    r = np.sqrt(x * x + y * y + z * z)
    v = np.sqrt(vx * vx + vy * vy + vz * vz)
    cos_beta = (x * vx + y * vy + z * vz) / (r * v)
    nu = r * v * v / mu_km3_s2  # R2 V2^2 / K
    e2 = np.sqrt(np.maximum((nu - 1.0) ** 2 + nu * (2.0 - nu) * cos_beta**2, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        bound = nu < 2.0  # else parabolic or hyperbolic: no apogee
        a2 = np.where(nu == 2.0, np.inf, r / (2.0 - nu))
        apogee = np.where(bound, a2 * (1.0 + e2), np.inf)
        perigee = np.where(np.isfinite(a2), a2 * (1.0 - e2), r * (1.0 - cos_beta**2) * nu / 2.0)
    h = np.stack([y * vz - z * vy, z * vx - x * vz, x * vy - y * vx], axis=-1)  # Eq. (13)
    # Eq. (15) in its quadrant-safe form: tan i2 = sqrt(hY^2 + hZ^2) / hX.
    inclination = np.degrees(np.arctan2(np.hypot(h[..., 1], h[..., 2]), h[..., 0]))
    values = (r, v, cos_beta, a2, e2, apogee, perigee, inclination)
    if position.ndim == 1:  # one state: plain floats
        values = tuple(float(value) for value in values)
    return OrbitElements(*values, h)
