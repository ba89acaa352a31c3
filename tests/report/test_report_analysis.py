"""Pure measurements of the report: parabola vertices, extrema, implied r2, drift rates."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.report.analysis import drift_rate, implied_r2_km, local_extrema, parabola_vertex


def test_parabola_vertex_and_local_extrema():
    xv, yv, curvature = parabola_vertex(
        [1.0, 2.5, 3.0], [3 * (x - 2.2) ** 2 + 1 for x in (1.0, 2.5, 3.0)]
    )
    assert (xv, yv, curvature) == pytest.approx((2.2, 1.0, 6.0))
    x = np.linspace(0, 4 * np.pi, 60)
    ext = local_extrema(x, np.sin(x))
    assert [e.kind for e in ext] == ["max", "min", "max", "min"]
    assert [e.x for e in ext] == pytest.approx(np.pi * np.array([0.5, 1.5, 2.5, 3.5]), abs=5e-3)
    assert local_extrema([0, 1, 2, np.nan, 3], [0, 1, 2, 5, 3]) == []


def test_implied_r2_and_drift_rate():
    assert implied_r2_km(6818, 0.5, 18511, 2487, from_perigee=True) == pytest.approx(99.0, abs=0.1)
    assert implied_r2_km(6818, 0.0, 987, 536, from_perigee=False) == pytest.approx(85.0)
    t = np.linspace(0, 1000, 101)
    assert drift_rate(t, -0.002 * t, 1000.0, 0.001) == pytest.approx(2.0)
    assert drift_rate(t, np.full_like(t, -0.5), 1000.0, 0.001) == 0.0
