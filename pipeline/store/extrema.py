"""The extrema of a sampled curve ``y(x)``, each refined by a parabola: the one definition
that the study (which runs keep their trajectories) and the report (Fig. 5's maxima and
minima) share."""

from __future__ import annotations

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
    for i in np.flatnonzero(is_max | is_min) + 1:  # only the extrema in Python, not every sample
        xv, yv, _ = parabola_vertex(x[i - 1 : i + 2], y[i - 1 : i + 2])
        out.append(Extremum(xv, yv, "max" if is_max[i - 1] else "min", int(i)))
    return out


def nearest_extremum(extrema: list[Extremum], x: float) -> Extremum | None:
    if not extrema:
        return None
    return min(extrema, key=lambda e: abs(e.x - x))
