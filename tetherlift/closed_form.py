"""Closed forms of the paper: Eq. (26), the 7 + 4 delta rule (29), and the pendulum facts."""

from __future__ import annotations

import math

import numpy as np


def eq26_apogee_radius_km(R_km, r2_km, delta):
    """Apogee radius after a release on the local vertical from a circular orbit, Eq. (26).

    ``Ra2 = R (1 + r)^2 [1 + r(1 + delta)]^2 / {2 - (1 + r)[1 + r(1 + delta)]^2}``
    with ``r = r2/R``. Exact for a circular orbit of radius ``R`` (``n^2 = K/R^3``), a tether
    on the vertical and pitch rate ``delta n``; ``inf`` when the payload escapes.
    """
    r = np.asarray(r2_km) / np.asarray(R_km)
    q = (1.0 + r) * (1.0 + r * (1.0 + np.asarray(delta))) ** 2
    denominator = 2.0 - q
    with np.errstate(divide="ignore"):
        out = np.where(denominator > 0.0, R_km * (1.0 + r) * q / denominator, np.inf)
    return out[()] if out.ndim == 0 else out


def rule_7_4delta_gain_km(r2_km, delta):
    """Apogee gain by the 7 + 4 delta rule, Eq. (29): ``(7 + 4 delta) r2``, km.

    First order in ``r2/R``: its error relative to Eq. (26) grows as ``(r2/R)^2``.
    """
    return (7.0 + 4.0 * np.asarray(delta)) * np.asarray(r2_km)


def pendulum_release_rate(pitch_amplitude_rad):
    """Pitch rate at the vertical of a planar libration of amplitude ``alpha_a``, in units of n.

    Energy of the gravity-gradient pendulum ``alpha'' = -(3/2) sin 2alpha`` gives
    ``delta = sqrt(3) sin(alpha_a)``; hence the "14 times" rule 7 + 4 sqrt(3) = 13.9.
    """
    return math.sqrt(3.0) * np.sin(pitch_amplitude_rad)


def uniform_extremum_rates_mps(mean_motion_rad_s: float, lmax_m: float, k):
    """Uniform rates of extremal release pitch rate: ``sqrt(3) n l_max / (pi k)``, m/s.

    53.4/k m/s for the paper's circular case (R = 7516 km, l_max = 100 km).
    """
    return math.sqrt(3.0) * mean_motion_rad_s * lmax_m / (math.pi * np.asarray(k, dtype=float))


def exponential_drift_threshold() -> float:
    """``c/n`` above which exponential deployment has no steady pitch.

    The steady pitch solves ``sin 2alpha = -(4/3) c/n``, which has a root only for c/n <= 3/4.
    """
    return 0.75
