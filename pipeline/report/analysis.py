"""Pure measurements on report data: extrema, drift, amplitudes, the rule's error terms."""

from __future__ import annotations

import math

import numpy as np

# The extrema are the data's (the study keeps their runs' trajectories): the report's figures
# take them from here with the other measurements.
from ..store.extrema import Extremum as Extremum
from ..store.extrema import local_extrema as local_extrema
from ..store.extrema import nearest_extremum as nearest_extremum
from ..store.extrema import parabola_vertex as parabola_vertex


def second_order_term_km(R_km, r2_km, delta):
    """The second-order term of Eq. (26)'s expansion in ``r = r2/R``:
    ``(30 + 36 delta + 10 delta^2) r^2 R``, km. The 7 + 4 delta rule omits it."""
    r = np.asarray(r2_km, dtype=float) / np.asarray(R_km, dtype=float)
    d = np.asarray(delta, dtype=float)
    return (30.0 + 36.0 * d + 10.0 * d * d) * r * r * np.asarray(R_km, dtype=float)


def scaling_exponent(error_fn, r2_km, factor: float = 2.0):
    """``d ln(error) / d ln(r2)`` from ``error_fn(r2)`` at ``r2`` and ``r2 / factor``
    (elementwise when ``error_fn`` takes and ``r2_km`` is an array)."""
    e1 = np.abs(np.asarray(error_fn(r2_km), dtype=float))
    e0 = np.abs(np.asarray(error_fn(np.asarray(r2_km, dtype=float) / factor), dtype=float))
    out = np.log(e1 / e0) / math.log(factor)
    return float(out) if out.ndim == 0 else out


def value_at(t, values, t0: float) -> float:
    return float(np.interp(t0, np.asarray(t, dtype=float), np.asarray(values, dtype=float)))


def drift_rate(t_s, alpha_rad, t_end_s: float, n_rad_s: float) -> float:
    """Mean pitch rate over the second half of deployment, ``|alpha(T) - alpha(T/2)| / (n T/2)``.

    Zero (to the decay of the transient) when the pitch settles at the steady angle
    ``sin 2 alpha = -(4/3) c/n``; of order one when it drifts."""
    a_end = value_at(t_s, alpha_rad, t_end_s)
    a_mid = value_at(t_s, alpha_rad, 0.5 * t_end_s)
    return abs(a_end - a_mid) / (n_rad_s * 0.5 * t_end_s)


def max_abs_in_window(t_s, values, t0: float, t1: float) -> float:
    t = np.asarray(t_s, dtype=float)
    v = np.asarray(values, dtype=float)
    sel = (t >= t0) & (t <= t1)
    if not sel.any():
        return math.nan
    return float(np.max(np.abs(v[sel])))


def implied_r2_km(perigee_km, e, apogee_gain_km, a_gain_km, from_perigee: bool):
    """``r2`` implied by a Table 1 row for a release at perigee with the tether vertical
    (numbers, or arrays of rows).

    The release point ``r_p + r2`` is the new perigee, so ``2 a2 = (r_p + r2) + Ra2``:
    ``r2 = 2 (a + da) - Ra2 - r_p`` with ``Ra2 = r_p + gain`` (gain from the perigee radius) or
    ``Ra2 = Ra + gain`` (Eq. 12)."""
    a = perigee_km / (1.0 - e)
    ra2 = perigee_km + apogee_gain_km if from_perigee else a * (1.0 + e) + apogee_gain_km
    return 2.0 * (a + a_gain_km) - ra2 - perigee_km
