"""Deployment schemes: lengths, rates, durations, and that a new scheme is one small class."""

import math
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

import tetherlift as tl

L0, LMAX = 10.0, 100_000.0
SPAN = tl.Span(L0, LMAX, tl.InitialOrbit(7516.0).mean_motion_rad_s)


@pytest.mark.parametrize("cls", [tl.Uniform, tl.Exponential, tl.SmoothStart])
def test_schemes_reach_full_length_in_the_uniform_time(cls):
    scheme = cls(12.5)
    T = scheme.duration_s(SPAN)
    assert T == pytest.approx((LMAX - L0) / 12.5)  # Eq. (18): same time as uniform
    assert float(scheme.length_m(0.0, SPAN)) == pytest.approx(L0)
    assert float(scheme.length_m(T, SPAN)) == pytest.approx(LMAX, rel=1e-12)
    t = np.linspace(0.0, T, 2001)
    length = scheme.length_m(t, SPAN)
    speed = scheme.speed_mps(t, SPAN)
    # speed is the derivative of length
    np.testing.assert_allclose(
        np.gradient(length, t)[1:-1], speed[1:-1], rtol=2e-3, atol=1e-3 * 12.5
    )


def test_every_registered_law_has_speed_the_derivative_of_length(two_rate):
    """Each scheme in the registry, built-in or plug-in: the law's speed is d(length)/dt on
    every segment, and the length is continuous from l0 to l_max."""
    examples = {
        "uniform": tl.Uniform(7.0),
        "exponential": tl.Exponential(c_over_n=0.6),
        "smooth": tl.SmoothStart(9.0),
        "none": tl.FullLength(),
        "two-rate": two_rate(fast_mps=30.0, slow_mps=10.0),
        "profile": tl.RateProfile(5.0, 30.0, 10.0, 20.0),
    }
    assert set(examples) == set(tl.SCHEMES)
    for name, scheme in examples.items():
        T = scheme.duration_s(SPAN)
        t = np.linspace(0.0, T, 40_001) if T else np.array([0.0, 1.0])
        length = scheme.length_m(t, SPAN)
        assert float(length[0]) == pytest.approx(L0 if T else LMAX), name
        assert float(length[-1]) == pytest.approx(LMAX, rel=1e-12), name
        assert np.max(np.abs(np.diff(length))) < 1e-3 * LMAX, name  # no jump
        if T:
            mid = 0.5 * (t[1:] + t[:-1])
            np.testing.assert_allclose(
                np.diff(length) / np.diff(t), scheme.speed_mps(mid, SPAN), rtol=1e-3, atol=1e-3,
                err_msg=name,
            )  # fmt: skip


def test_exponential_rate_constant_eq18():
    scheme = tl.Exponential(10.0)
    c = scheme.growth_rate_per_s(SPAN)
    assert c == pytest.approx(10.0 / (LMAX - L0) * math.log(LMAX / L0))
    orbit = tl.InitialOrbit(7516.0)
    assert c / orbit.mean_motion_rad_s == pytest.approx(0.95, abs=0.005)  # the c/n ~ 0.95
    by_c = tl.Exponential(c_over_n=c / orbit.mean_motion_rad_s)
    assert by_c.duration_s(SPAN) == pytest.approx(scheme.duration_s(SPAN), rel=1e-12)
    with pytest.raises(ValueError, match="exactly one of rate_mps, c_over_n"):
        tl.Exponential(10.0, c_over_n=0.7)


def test_exponential_speed_and_acceleration_are_the_closed_forms_and_zero_after():
    """``l = l0 exp(c t)`` (Eq. 17): ``dl/dt = c l`` and ``d2l/dt2 = c^2 l`` during deployment;
    once the full length is out (``t > T``) the reel is still: both are 0."""
    scheme = tl.Exponential(c_over_n=0.6)
    c, T = 0.6 * SPAN.mean_motion_rad_s, scheme.duration_s(SPAN)
    t = np.array([0.0, 0.25 * T, 0.5 * T, T])
    length = L0 * np.exp(c * t)
    np.testing.assert_allclose(scheme.speed_mps(t, SPAN), c * length, rtol=1e-12)
    np.testing.assert_allclose(scheme.acceleration_mps2(t, SPAN), c * c * length, rtol=1e-12)
    after = np.array([T * (1 + 1e-9), 2 * T, 1e9])
    for uniform in (tl.Uniform(7.0), scheme):
        assert np.all(uniform.speed_mps(after, SPAN) == 0.0)
        assert np.all(uniform.acceleration_mps2(after, SPAN) == 0.0)
        assert float(uniform.speed_mps(2 * T, SPAN)) == 0.0
    assert float(tl.Uniform(7.0).speed_mps(1.0, SPAN)) == 7.0


def test_at_a_switch_of_rate_the_earlier_segment_holds(two_rate):
    """Fast (30 m/s) to half length, then slow (10 m/s): at the switch, t1 = half / 30, the
    speed is still the fast one; just after it, the slow one. At t = 0 it is the first's."""
    scheme = two_rate(fast_mps=30.0, slow_mps=10.0)
    t1 = 0.5 * (LMAX - L0) / 30.0
    speed = scheme.speed_mps(np.array([0.0, t1, t1 * (1 + 1e-12), 2 * t1]), SPAN)
    assert speed.tolist() == [30.0, 30.0, 10.0, 10.0]
    assert float(scheme.length_m(t1, SPAN)) == pytest.approx(L0 + 0.5 * (LMAX - L0), rel=1e-14)


def test_a_scalar_time_gives_a_scalar():
    for scheme in (tl.Uniform(7.0), tl.Exponential(c_over_n=0.6), tl.SmoothStart(9.0)):
        for of in (scheme.length_m, scheme.speed_mps, scheme.acceleration_mps2):
            assert isinstance(of(100.0, SPAN), float), (scheme, of)
            assert np.shape(of(np.array([100.0]), SPAN)) == (1,)


def test_exponential_c_over_n_is_its_derived_column():
    assert tl.Exponential(c_over_n=0.6).derived(SPAN) == {"c_over_n": pytest.approx(0.6, 1e-14)}
    assert tl.Exponential(10.0).derived(SPAN)["c_over_n"] == pytest.approx(
        10.0 / (LMAX - L0) * math.log(LMAX / L0) / SPAN.mean_motion_rad_s, rel=1e-14
    )  # Eq. (18)


def test_scheme_mistakes_are_one_line_naming_the_key():
    with pytest.raises(ValueError, match=r"^deployment\.scheme: .*'spiral'"):
        tl.make_scheme("spiral")
    fields = r"\(its fields: rate_mps\)$"
    with pytest.raises(
        ValueError, match=r"^deployment\.speed is not a field of the 'uniform' scheme " + fields
    ):
        tl.make_scheme("uniform", speed=3.0)
    with pytest.raises(ValueError, match=r"\(its fields: rate_mps, c_over_n\)$"):
        tl.make_scheme("exponential", speed=3.0)
    with pytest.raises(ValueError, match=r"\(its fields: none\)$"):
        tl.make_scheme("none", rate_mps=3.0)
    with pytest.raises(ValueError, match=r"^deployment\.rate_mps"):
        tl.Uniform(-1.0)
    with pytest.raises(ValueError, match=r"^deployment: the exponential scheme takes exactly one"):
        tl.Exponential()


def test_smooth_start_starts_and_stops_at_rest():
    scheme = tl.SmoothStart(10.0)
    T = scheme.duration_s(SPAN)
    assert float(scheme.speed_mps(0.0, SPAN)) == 0.0
    assert float(scheme.speed_mps(T, SPAN)) == 0.0
    assert float(scheme.speed_mps(T / 2, SPAN)) == pytest.approx(15.0, rel=1e-6)


def test_make_scheme_by_name():
    assert isinstance(tl.make_scheme("uniform", rate_mps=5.0), tl.Uniform)
    assert isinstance(tl.make_scheme("exponential", rate_mps=5.0), tl.Exponential)
    assert isinstance(tl.make_scheme("smooth", rate_mps=5.0), tl.SmoothStart)
    none = tl.make_scheme("none")  # no deployment: no fields
    assert isinstance(none, tl.FullLength) and none.duration_s(SPAN) == 0.0
    with pytest.raises(ValueError, match=r"deployment\.rate_mps is not a field of the 'none'"):
        tl.make_scheme("none", rate_mps=10.0)


def test_a_new_scheme_plugs_into_simulate(circular_system, circular_orbit, two_rate):
    scheme = two_rate(30.0, 10.0)
    assert isinstance(scheme, tl.DeploymentScheme)
    result = tl.simulate(
        circular_system, circular_orbit, tl.InitialAttitude(), scheme, sample_dt_s=30.0
    )
    # Compiled for the default engine: no fallback to the reference.
    assert result.status == "released" and result.engine == tl.engines.DEFAULT_ENGINE
    assert result.deployment_end_s == pytest.approx(5e4 / 30.0 + 5e4 / 10.0, rel=1e-3)
    traj = result.trajectory
    assert traj.length_km[-1] == pytest.approx(100.0)
    # Equal speeds reduce it to the uniform scheme: same release, to integration accuracy.
    same = tl.simulate(circular_system, circular_orbit, tl.InitialAttitude(), two_rate(20.0, 20.0))
    uniform = tl.simulate(circular_system, circular_orbit, tl.InitialAttitude(), tl.Uniform(20.0))
    assert same.delta == pytest.approx(uniform.delta, rel=1e-7)
    assert same.apogee_gain_km == pytest.approx(uniform.apogee_gain_km, rel=1e-9)


@pytest.mark.parametrize("integrator", ["fast", "reference"])
def test_the_readme_plugin_runs_from_the_command_line(
    tmp_path, two_rate, two_rate_installed, integrator
):
    """The README's two-rate example, installed as a package with its entry point, runs
    from the command line on both engines and gives the in-process result."""
    out = subprocess.run(
        [sys.executable, "-m", "pipeline", "+study=single", "deployment.scheme=two-rate",
         "deployment.fast_mps=30", "deployment.slow_mps=10", f"integrator={integrator}",
         "paths.data=d", "paths.reports=r"],
        cwd=tmp_path, capture_output=True, text=True, timeout=300, env=two_rate_installed,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    row = pd.read_parquet(tmp_path / "d/single/metrics.parquet").iloc[0]
    assert (row["deployment.scheme"], row["deployment.fast_mps"]) == ("two-rate", 30.0)
    assert "deployment.rate_mps" not in row.index  # the uniform default did not follow
    system = tl.TetherSystem(86_000, 23_100, 500, 10, 100)
    expected = tl.simulate(
        system, tl.InitialOrbit(7516.0), tl.InitialAttitude(), tl.make_scheme("two-rate",
        fast_mps=30.0, slow_mps=10.0), tl.ScipyOptions(rtol=1e-12, atol=1e-14),
    )  # fmt: skip
    assert row["status"] == expected.status == "released"
    assert row["apogee_gain_km"] == pytest.approx(expected.apogee_gain_km, rel=1e-8)
    missing = subprocess.run(
        [sys.executable, "-m", "pipeline", "+study=single", "deployment.scheme=two-rate",
         "deployment.fast_mps=30", "paths.data=d", "paths.reports=r"],
        cwd=tmp_path, capture_output=True, text=True, timeout=300, env=two_rate_installed,
    )  # fmt: skip
    assert missing.returncode == 2 and "deployment.slow_mps" in missing.stderr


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
    expected = scheme.length_m(traj.t_s[deploying], SPAN) / 1e3
    np.testing.assert_allclose(traj.length_km[deploying], expected, rtol=1e-12)
