"""The benchmark's arithmetic: a marginal cost is a slope, and a slope inside the machine's
noise is not reported as a number (``python -m pipeline.bench`` itself is run by hand)."""

import pytest

from pipeline.bench import Slope


def test_the_slope_is_the_extra_time_over_the_extra_runs():
    # 4.0 s and 4.2 s for the small sweep, 6.1 s for 10,000 more runs: 0.2 ms a run.
    slope = Slope.of(10_000, [(4.0, 4.2)], [6.1], peak_mb=300)
    assert slope.per_run_s == pytest.approx(2.0e-4)
    assert slope.noise_s == pytest.approx(0.2 / 10_000)
    assert slope.measured
    assert "1.00x the raw cost" in slope.describe(2.0e-4, "the raw cost")


def test_medians_over_repeats():
    smalls = [(4.0, 4.0), (4.0, 4.4), (9.0, 9.0)]  # the third repeat ran on a busy machine
    slope = Slope.of(1_000, smalls, [5.0, 5.2, 10.0])
    assert slope.per_run_s == pytest.approx(1.0e-3)
    assert slope.noise_s == 0.0


@pytest.mark.parametrize("larges", [[4.05], [3.6]])  # a slope inside the noise, or negative
def test_a_slope_inside_the_noise_is_not_a_measurement(larges):
    slope = Slope.of(2_000, [(4.0, 4.5)], larges)
    assert not slope.measured
    text = slope.describe(2.0e-4, "the raw cost")
    assert "not a measurement" in text and "x the raw cost" not in text
