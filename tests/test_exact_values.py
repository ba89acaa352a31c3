"""Small functions the results rest on, against values worked out by hand: the rate
profile's monotone slopes, the names the atomic writes give their temporaries (and so the
only files the clean-up removes), a pandas table as the journal writes it, the parabola and
the extrema the report's peaks and valleys are, Eq. (26) at its edges. Each kills mutants
that the broader tests let through (docs/testing.md)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

import tetherlift as tl
from pipeline.files import is_temp
from pipeline.store.extrema import local_extrema, parabola_vertex
from pipeline.store.journal import write_table
from tetherlift.closed_form import eq26_apogee_radius_km
from tetherlift.rate_profile import monotone_slopes


def test_monotone_slopes_are_fritsch_carlsons():
    """Knots 0, 0.25, 0.75, 0.5 at spacing 0.5: secants 0.5, 1 and -0.5. The ends take their
    secant; inside, the harmonic mean 2 * 0.5 * 1 / 1.5 where the secants agree in sign, and 0
    at the local maximum where they do not."""
    slopes = monotone_slopes([0.0, 0.25, 0.75, 0.5], 0.5)
    assert slopes == pytest.approx([0.5, 2 / 3, 0.0, -0.5], rel=1e-14)
    # Secants whose product is below 1 still get their harmonic mean (0.2 and 0.4 here).
    assert monotone_slopes([0.0, 0.1, 0.3], 0.5)[1] == pytest.approx(2 * 0.08 / 0.6, rel=1e-14)


@pytest.mark.parametrize(
    ("name", "made_here"),
    [
        (".m." + "0123456789abcdef" * 2 + ".tmp", True),  # what temp_path gives: 32 digits
        (".m.0123456789abcdef.tmp", True),  # every hex digit, 16 of them
        (".m.abcdef12.tmp", True),  # an earlier version's 8
        (".m.abcdef1.tmp", False),  # 7 digits
        (".m." + "a" * 33 + ".tmp", False),  # 33
        (".m.abc.tmp", False),  # hex, but 3 digits
        (".m.ABCDEF12.tmp", False),  # not lower-case hex
        (".m.XXXXXXXX.tmp", False),
        (".abcdef12.tmp", False),  # no target name: a user's file
        ("m.abcdef12.tmp", False),  # no leading dot
        (".m.abcdef12.txt", False),
        ("notes.txt", False),
    ],
)
def test_only_the_names_temp_path_gives_are_temporaries(name, made_here):
    assert is_temp(Path(name)) is made_here


def test_a_pandas_table_is_written_without_its_index_and_with_its_metadata(tmp_path):
    frame = pd.DataFrame({"run_id": ["a", "b"], "x": [1.0, 2.0]}, index=[5, 7])
    write_table(tmp_path / "t.parquet", frame, {b"study": b"fig5"})
    table = pq.read_table(tmp_path / "t.parquet")
    assert table.column_names == ["run_id", "x"]  # the index is not a column
    assert table.to_pandas().to_dict("list") == {"run_id": ["a", "b"], "x": [1.0, 2.0]}
    assert table.schema.metadata == {b"study": b"fig5"}


# --- extremum selection (the report's peaks and valleys) -----------------------------------


def test_the_vertex_is_that_of_the_parabola_through_the_points():
    # y = (x - 3.5)^2 + 1 through x = 2, 3, 5 (x0 away from 0 and 1, so that no term hides).
    xs = [2.0, 3.0, 5.0]
    assert parabola_vertex(xs, [(x - 3.5) ** 2 + 1 for x in xs]) == pytest.approx((3.5, 1.0, 2.0))
    # Curvature exactly 2 (a = 1) is a parabola like any other.
    assert parabola_vertex([-1, 0, 1], [1, 0, 1]) == pytest.approx((0.0, 0.0, 2.0))
    assert parabola_vertex([0, 1, 2], [1, 2, 3]) == (1.0, 2.0, 0.0)  # on a line: the middle


def test_extrema_are_strict_refined_and_indexed():
    (peak,) = local_extrema([4, 5, 6], [(x - 5.25) ** 2 * -1 for x in (4, 5, 6)])  # 3 points
    assert (peak.kind, peak.index) == ("max", 1)
    assert (peak.x, peak.y) == pytest.approx((5.25, 0.0))
    assert local_extrema([0, 1, 2, 3], [0, 1, 1, 0]) == []  # a plateau is neither
    assert local_extrema([0, 1, 2, 3], [1, 0, 0, 1]) == []
    assert local_extrema([0, 1], [0, 1]) == []


def test_missing_points_are_left_out_before_extrema_are_found():
    # A NaN (or a None from an object column) between a peak and a valley: without it the
    # samples are 0, 2, 1, 3 at x = 0, 1, 3, 4 (sorted by x), a peak at 1 and a valley at 3.
    found = local_extrema([3, 0, 1, 2, 4], [1.0, 0.0, 2.0, None, 3.0])
    assert [(e.kind, e.index) for e in found] == [("max", 1), ("min", 2)]
    vertices = [parabola_vertex([0, 1, 3], [0, 2, 1])[0], parabola_vertex([1, 3, 4], [2, 1, 3])[0]]
    assert [e.x for e in found] == pytest.approx(vertices)
    assert local_extrema([0, 1, 2, 3, 4], [0.0, 2.0, np.nan, 1.0, 3.0])[0].index == 1


# --- Eq. (26) --------------------------------------------------------------------------------


def test_eq26_is_a_number_for_numbers_and_inf_on_escape():
    radius = eq26_apogee_radius_km(7516.0, 100.0, 0.0)
    assert isinstance(radius, float) and math.isfinite(radius)
    assert eq26_apogee_radius_km(7516.0, 3000.0, 5.0) == math.inf  # 2 - q < 0: escape
    both = eq26_apogee_radius_km(7516.0, np.array([100.0, 3000.0]), np.array([0.0, 5.0]))
    assert both.dtype == float and both[1] == math.inf and both[0] == radius


# --- the released orbit at the parabolic edge ------------------------------------------------


def test_the_perigee_of_parabolic_and_hyperbolic_releases_is_h_squared_over_mu_1_plus_e():
    # K = 2, R = 1, V = 2: R V^2 / K = 2 exactly, a parabola (e = 1, a infinite). The velocity
    # at 0.6 of the radial line: h = R V sin(beta) = 1.6, perigee h^2 / (2 K) = 0.64.
    parabola = tl.orbit_elements([1.0, 0.0, 0.0], [1.2, 1.6, 0.0], mu_km3_s2=2.0)
    assert parabola.semimajor_axis_km == math.inf and parabola.apogee_radius_km == math.inf
    assert parabola.eccentricity == pytest.approx(1.0, rel=1e-12)
    assert parabola.perigee_radius_km == pytest.approx(0.64, rel=1e-12)
    # K = 4, R = 3, V = 2: R V^2 / K = 3, a hyperbola; along the local horizontal the release
    # point is the perigee itself.
    hyperbola = tl.orbit_elements([3.0, 0.0, 0.0], [0.0, 2.0, 0.0], mu_km3_s2=4.0)
    assert hyperbola.perigee_radius_km == pytest.approx(3.0, rel=1e-12)
    assert hyperbola.apogee_radius_km == math.inf
