"""The paper's numerical findings for the circular case, checked by simulation."""

import math

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

import tetherlift as tl


def _gain(system, orbit, rate):
    result = tl.simulate(system, orbit, tl.InitialAttitude(), tl.Uniform(rate))
    assert result.status == "released", (rate, result.status_reason)
    return result.apogee_gain_km


@pytest.mark.slow
def test_uniform_extrema_at_53_4_over_k(circular_system, circular_orbit):
    """Apogee gain vs uniform rate: extrema within 0.5 m/s of sqrt(3) n l_max/(pi k), k = 3..8."""
    predicted = tl.uniform_extremum_rates_mps(
        circular_orbit.mean_motion_rad_s, circular_system.max_length_m, np.arange(3, 9)
    )
    assert predicted[0] == pytest.approx(53.4 / 3, abs=0.05)
    rates = np.arange(6.0, 19.5, 0.25)
    gains = np.array([_gain(circular_system, circular_orbit, b) for b in rates])
    slope_sign = np.sign(np.diff(gains))
    turns = np.flatnonzero(slope_sign[1:] != slope_sign[:-1]) + 1  # grid index of each extremum
    found = []
    for i in turns:
        sign = -1.0 if gains[i] > gains[i - 1] else 1.0  # maximise at a peak
        res = minimize_scalar(
            lambda b, sign=sign: sign * _gain(circular_system, circular_orbit, b),
            bounds=(rates[i - 1], rates[i + 1]),
            method="bounded",
            options={"xatol": 0.005},
        )
        found.append(res.x)
    found = np.sort(found)[::-1]
    assert len(found) == 6, found
    np.testing.assert_allclose(found, predicted, atol=0.5)


def _exponential(system, orbit, c_over_n):
    scheme = tl.Exponential(c_over_n=c_over_n)
    span = tl.Span(system.initial_length_m, system.max_length_m, orbit.mean_motion_rad_s)
    assert scheme.growth_rate_per_s(span) / orbit.mean_motion_rad_s == pytest.approx(c_over_n)
    result = tl.simulate(system, orbit, tl.InitialAttitude(), scheme, sample_dt_s=20.0)
    traj = result.trajectory
    deploying = traj.t_s <= result.deployment_end_s
    return traj.alpha_rad[deploying], traj.alpha_rate[deploying]


def test_exponential_below_threshold_has_a_steady_pitch(circular_system, circular_orbit):
    """c/n = 0.7 < 0.75: pitch bounded, settling at sin 2alpha = -(4/3) kappa c/n."""
    alpha, _ = _exponential(circular_system, circular_orbit, 0.7)
    assert np.all(np.abs(alpha) < math.pi / 2)
    mu1, mu2, mu_t, mubar = tl.mass_ratios(circular_system.max_length_m, circular_system)
    kappa = mu1 * (mu2 + mu_t / 2) / mubar  # the deployment term's factor, ~1 here
    steady = -0.5 * math.asin(4 / 3 * 0.7 * kappa)
    assert alpha[-1] == pytest.approx(steady, abs=0.02)


def test_exponential_above_threshold_drifts(circular_system, circular_orbit):
    """c/n = 0.8 > 0.75: no steady pitch; alpha decreases monotonically through a full turn."""
    alpha, alpha_rate = _exponential(circular_system, circular_orbit, 0.8)
    assert np.all(alpha_rate[1:] < 0.0)
    assert alpha[-1] < -math.pi


def test_roll_decays_during_deployment(circular_system, circular_orbit):
    """Fig. 3a: the initial roll decays during deployment ("rapid decay")."""
    result = tl.simulate(
        circular_system,
        circular_orbit,
        tl.InitialAttitude(roll_deg=30),
        tl.Uniform(15.0),
        sample_dt_s=5.0,
    )
    traj = result.trajectory
    tau = traj.t_s * circular_orbit.mean_motion_rad_s
    tau_end = result.deployment_end_s * circular_orbit.mean_motion_rad_s
    last_roll_period = (tau > tau_end - math.pi) & (tau <= tau_end)
    assert np.degrees(np.abs(traj.gamma_rad[last_roll_period]).max()) < 0.25 * 30.0


def test_roll_decay_is_the_adiabatic_damping_of_deployment(circular_system, circular_orbit):
    """Slow deployment: the deployment term acts as viscous damping; the roll action
    m_e l^2 omega A^2 is invariant, so the amplitude falls as 1/sqrt(m_e l^2) ~ 1/l."""
    result = tl.simulate(
        circular_system,
        circular_orbit,
        tl.InitialAttitude(roll_deg=10),
        tl.Uniform(1.0),
        sample_dt_s=2.0,
    )
    traj = result.trajectory
    tau = traj.t_s * circular_orbit.mean_motion_rad_s
    tau_end = result.deployment_end_s * circular_orbit.mean_motion_rad_s

    def amplitude_and_inertia(fraction):
        window = (tau > fraction * tau_end - math.pi) & (tau <= fraction * tau_end)
        length_m = np.interp(fraction * tau_end, tau, traj.length_km) * 1e3
        return np.abs(traj.gamma_rad[window]).max(), tl.mass_ratios(length_m, circular_system)[
            3
        ] * length_m**2

    a_half, i_half = amplitude_and_inertia(0.5)
    a_end, i_end = amplitude_and_inertia(1.0)
    assert a_half / a_end == pytest.approx(math.sqrt(i_end / i_half), rel=0.06)
