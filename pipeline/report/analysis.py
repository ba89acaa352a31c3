"""Pure measurements on report data: extrema, drift, amplitudes, the rule's error terms."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Extremum:
    x: float
    y: float
    kind: str  # 'max' | 'min'
    index: int  # the sample at the discrete extremum


def parabola_vertex(x3, y3) -> tuple[float, float, float]:
    """Vertex ``(x, y)`` and curvature ``2a`` of the parabola through three points."""
    x0, x1, x2 = (float(v) for v in x3)
    y0, y1, y2 = (float(v) for v in y3)
    # y = a x^2 + b x + c; the first divided difference over [x0, x1] is a (x0 + x1) + b.
    d01 = (y1 - y0) / (x1 - x0)
    d12 = (y2 - y1) / (x2 - x1)
    a = (d12 - d01) / (x2 - x0)
    if a == 0.0:
        return x1, y1, 0.0
    b = d01 - a * (x0 + x1)  # y = a x^2 + b x + c
    c = y0 - a * x0 * x0 - b * x0
    xv = -b / (2.0 * a)
    return xv, c - b * b / (4.0 * a), 2.0 * a


def local_extrema(x, y) -> list[Extremum]:
    """Interior local extrema of ``y(x)`` (finite points, sorted by ``x``), each refined by the
    parabola through the extremal sample and its two neighbours."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    keep = np.isfinite(x) & np.isfinite(y)
    x, y = x[keep], y[keep]
    order = np.argsort(x, kind="stable")
    x, y = x[order], y[order]
    if x.size < 3:
        return []
    left, mid, right = y[:-2], y[1:-1], y[2:]
    is_max = (mid > left) & (mid > right)
    is_min = (mid < left) & (mid < right)
    out = []
    for i in np.flatnonzero(is_max | is_min) + 1:  # only the extrema in Python: a million
        xv, yv, _ = parabola_vertex(x[i - 1 : i + 2], y[i - 1 : i + 2])  # samples in 10 ms
        out.append(Extremum(xv, yv, "max" if is_max[i - 1] else "min", int(i)))
    return out


def nearest_extremum(extrema: list[Extremum], x: float) -> Extremum | None:
    if not extrema:
        return None
    return min(extrema, key=lambda e: abs(e.x - x))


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
