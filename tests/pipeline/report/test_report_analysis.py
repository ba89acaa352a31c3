"""Pure measurements of the report: parabola vertices, extrema, implied r2, drift rates."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from pipeline.report.analysis import drift_rate, implied_r2_km
from pipeline.store.extrema import local_extrema, parabola_vertex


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


@pytest.mark.slow
def test_a_thinned_curve_keeps_every_peak_and_valley_and_is_short():
    from pipeline.report.style import thin

    x = np.linspace(1.0, 60.0, 1_000_003)
    y = np.sin(x) * np.exp(-x / 30) + 1e-3 * np.sin(40 * x)  # wiggles far below a pixel's width
    tx, ty = thin(x, y, max_points=4000)
    assert tx.size <= 4002 and np.all(np.diff(tx) > 0)
    assert np.isin(tx, x).all() and np.array_equal(ty, y[np.searchsorted(x, tx)])
    assert (tx[0], tx[-1]) == (x[0], x[-1])
    assert (ty.max(), ty.min()) == (y.max(), y.min())  # the extremes themselves, not near them
    # over any stretch of x, the points kept within one bin (2000 bins) of it reach the
    # curve's own highest and lowest values there: the drawn envelope is the curve's
    width = 2.0 * (x[-1] - x[0]) / 4000
    edges = np.linspace(x[0], x[-1], 301)
    for lo, hi in itertools.pairwise(edges):
        inside, kept = (x >= lo) & (x < hi), (tx >= lo - width) & (tx < hi + width)
        assert ty[kept].max() >= y[inside].max()
        assert ty[kept].min() <= y[inside].min()
    short = np.arange(10.0)
    assert thin(short, short**2)[1].tolist() == (short**2).tolist()  # short curves whole


def test_local_extrema_of_a_long_curve_match_the_sampled_ones():
    x = np.linspace(0.0, 200.0 * np.pi, 400_001)
    ext = local_extrema(x, np.cos(x))
    assert len(ext) == 199 and {e.kind for e in ext[::2]} == {"min"}
    assert [e.x for e in ext] == pytest.approx(np.pi * np.arange(1, 200), abs=1e-9)
