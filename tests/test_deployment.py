"""Deployment schemes: lengths, rates, durations, and that a new scheme is one small class."""

import math
from dataclasses import dataclass

import numpy as np
import pytest

import tetherlift as tl

L0, LMAX = 10.0, 100_000.0


@pytest.mark.parametrize("cls", [tl.Uniform, tl.Exponential, tl.SmoothStart])
def test_schemes_reach_full_length_in_the_uniform_time(cls):
    scheme = cls(12.5)
    T = scheme.duration_s(L0, LMAX)
    assert T == pytest.approx((LMAX - L0) / 12.5)  # Eq. (18): same time as uniform
    assert float(scheme.length_m(0.0, L0, LMAX)) == pytest.approx(L0)
    assert float(scheme.length_m(T, L0, LMAX)) == pytest.approx(LMAX, rel=1e-12)
    t = np.linspace(0.0, T, 2001)
    length = scheme.length_m(t, L0, LMAX)
    speed = scheme.speed_mps(t, L0, LMAX)
    # speed is the derivative of length
    np.testing.assert_allclose(
        np.gradient(length, t)[1:-1], speed[1:-1], rtol=2e-3, atol=1e-3 * 12.5
    )


def test_exponential_rate_constant_eq18():
    scheme = tl.Exponential(10.0)
    c = scheme.growth_rate_per_s(L0, LMAX)
    assert c == pytest.approx(10.0 / (LMAX - L0) * math.log(LMAX / L0))
    orbit = tl.InitialOrbit(7516.0)
    assert c / orbit.mean_motion_rad_s == pytest.approx(0.95, abs=0.005)  # the c/n ~ 0.95


def test_smooth_start_starts_and_stops_at_rest():
    scheme = tl.SmoothStart(10.0)
    T = scheme.duration_s(L0, LMAX)
    assert float(scheme.speed_mps(0.0, L0, LMAX)) == 0.0
    assert float(scheme.speed_mps(T, L0, LMAX)) == 0.0
    assert float(scheme.speed_mps(T / 2, L0, LMAX)) == pytest.approx(15.0, rel=1e-6)


def test_make_scheme_by_name():
    assert isinstance(tl.make_scheme("uniform", 5.0), tl.Uniform)
    assert isinstance(tl.make_scheme("exponential", 5.0), tl.Exponential)
    assert isinstance(tl.make_scheme("smooth", 5.0), tl.SmoothStart)
    none = tl.make_scheme("none", -1.0)  # the rate is ignored without deployment
    assert isinstance(none, tl.FullLength) and none.duration_s(L0, LMAX) == 0.0


@dataclass(frozen=True)
class TwoRate:
    """A user's scheme: fast to half length, then slow. One small class is all it takes."""

    fast_mps: float
    slow_mps: float
    name: str = "two-rate"

    def duration_s(self, l0_m, lmax_m):
        half = 0.5 * (lmax_m - l0_m)
        return half / self.fast_mps + half / self.slow_mps

    def length_m(self, t_s, l0_m, lmax_m):
        t1 = 0.5 * (lmax_m - l0_m) / self.fast_mps
        t = np.asarray(t_s)
        return np.where(
            t < t1, l0_m + self.fast_mps * t, l0_m + self.fast_mps * t1 + self.slow_mps * (t - t1)
        )

    def speed_mps(self, t_s, l0_m, lmax_m):
        t1 = 0.5 * (lmax_m - l0_m) / self.fast_mps
        return np.where(np.asarray(t_s) < t1, self.fast_mps, self.slow_mps)


def test_a_new_scheme_plugs_into_simulate(circular_system, circular_orbit):
    scheme = TwoRate(30.0, 10.0)
    assert isinstance(scheme, tl.DeploymentScheme)
    result = tl.simulate(
        circular_system, circular_orbit, tl.InitialAttitude(), scheme, sample_dt_s=30.0
    )
    assert result.status == "released"
    assert result.deployment_end_s == pytest.approx(scheme.duration_s(10.0, 1e5))
    traj = result.trajectory
    assert traj.length_km[-1] == pytest.approx(100.0)
    # Equal speeds reduce it to the uniform scheme: same release, to integration accuracy.
    same = tl.simulate(circular_system, circular_orbit, tl.InitialAttitude(), TwoRate(20.0, 20.0))
    uniform = tl.simulate(circular_system, circular_orbit, tl.InitialAttitude(), tl.Uniform(20.0))
    assert same.delta == pytest.approx(uniform.delta, rel=1e-7)
    assert same.apogee_gain_km == pytest.approx(uniform.apogee_gain_km, rel=1e-9)


def test_smooth_start_run_follows_its_length_profile(circular_system, circular_orbit):
    scheme = tl.SmoothStart(10.0)
    result = tl.simulate(
        circular_system, circular_orbit, tl.InitialAttitude(roll_deg=10), scheme, sample_dt_s=60.0
    )
    # From 10 m, l'/l ~ 2/t early on is far above the 0.75 n drift threshold: the tether is
    # swept backwards and may end inverted. Whatever the outcome, it is a result, not a crash.
    assert result.status in ("released", "no_release")
    traj = result.trajectory
    deploying = traj.t_s <= result.deployment_end_s
    expected = scheme.length_m(traj.t_s[deploying], 10.0, 1e5) / 1e3
    np.testing.assert_allclose(traj.length_km[deploying], expected, rtol=1e-12)
