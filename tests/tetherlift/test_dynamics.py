"""Eq. (2) against Eq. (1): the invariants of the fixed-length system are conserved.

After deployment the Lagrangian (1) is autonomous and theta is cyclic, so T + U and the
angular momentum normal to the orbit are constants. The libration carries only a fraction
m_e l^2 / (m R^2) ~ 3e-5 of the energy, so the test also asks that the drift be a small
fraction of the libration energy scale; a mistake in the pitch or roll equation fails it
(checked below by planting one).
"""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import tetherlift as tl

ORBITS = 10


def _drifts(rhs, system, orbit, y0):
    sol = solve_ivp(
        rhs,
        (0.0, 2 * math.pi * ORBITS),
        y0,
        method="DOP853",
        rtol=1e-12,
        atol=1e-14,
        dense_output=True,
    )
    assert sol.status == 0
    y = sol.sol(np.linspace(0.0, sol.t[-1], 2001))
    ratio = system.max_length_km / orbit.semimajor_axis_km
    mubar = float(tl.mass_ratios(system.max_length_m, system)[3])
    energy = tl.energy(y, ratio, mubar)
    h = tl.orbit_normal_angular_momentum(y, ratio, mubar)
    scale = tl.dynamics.libration_energy_scale(ratio, mubar)
    de = np.max(np.abs(energy - energy[0]))
    dh = np.max(np.abs(h - h[0]))
    return de / abs(energy[0]), dh / abs(h[0]), de / scale, dh / scale


CASES = [
    # (eccentricity, pitch_deg, roll_deg, pitch_rate, roll_rate)
    (0.0, 30.0, 20.0, 0.0, 0.0),
    (0.0, -10.0, 40.0, 0.5, -0.3),
    (0.1, 20.0, 15.0, -0.2, 0.4),
    (0.3, 0.0, 25.0, 1.0, 0.0),
]


@pytest.mark.parametrize(("e", "pitch", "roll", "dpitch", "droll"), CASES)
def test_energy_and_angular_momentum_conserved(circular_system, e, pitch, roll, dpitch, droll):
    orbit = tl.InitialOrbit(7516.0, e)
    y0 = tl.initial_state(orbit, tl.InitialAttitude(pitch, roll, dpitch, droll))
    rhs = tl.equations_of_motion(circular_system, orbit)
    rel_e, rel_h, frac_e, frac_h = _drifts(rhs, circular_system, orbit, y0)
    assert rel_e < 1e-9
    assert rel_h < 1e-9
    # ... and to a small fraction of the libration energy scale m_e l^2 n^2.
    assert frac_e < 1e-6
    assert frac_h < 1e-6


def _planted(rhs, slot, size):
    """The RHS with a relative error ``size`` planted in the restoring term of ``slot``."""

    def bad(tau, y):
        d = list(rhs(tau, y))
        if slot == 5:  # pitch: gravity-gradient term -(3/2) sin 2alpha / R^3
            d[5] += -size * 1.5 * math.sin(2 * y[4]) / y[0] ** 3
        else:  # roll: -(1/2) sin 2gamma (3/R^3) cos^2 alpha
            d[7] += -size * 1.5 * math.sin(2 * y[6]) * math.cos(y[4]) ** 2 / y[0] ** 3
        return d

    return bad


@pytest.mark.parametrize("slot", [5, 7])
def test_conservation_detects_a_wrong_pitch_or_roll_equation(circular_system, circular_orbit, slot):
    y0 = tl.initial_state(circular_orbit, tl.InitialAttitude(30.0, 20.0, 0.0, 0.0))
    rhs = _planted(tl.equations_of_motion(circular_system, circular_orbit), slot, 0.01)
    rel_e, _rel_h, frac_e, _ = _drifts(rhs, circular_system, circular_orbit, y0)
    assert rel_e > 1e-9 and frac_e > 1e-6


def test_mass_ratios_sum_and_inertia_factor(circular_system):
    """mu1 + mu2 + mu_t = 1, and 2 mu1 (mu2 + mu_t/2)/mubar = d ln(m_e l^2)/d ln l (model.md)."""
    lengths = np.linspace(10.0, 1e5, 7)
    mu1, mu2, mu_t, mubar = tl.mass_ratios(lengths, circular_system)
    np.testing.assert_allclose(mu1 + mu2 + mu_t, 1.0, rtol=1e-15)
    h = 1e-6
    log_i = lambda ell: np.log(tl.mass_ratios(ell, circular_system)[3] * ell**2)  # noqa: E731
    numeric = (log_i(lengths * (1 + h)) - log_i(lengths * (1 - h))) / (2 * h)
    np.testing.assert_allclose(2 * mu1 * (mu2 + mu_t / 2) / mubar, numeric, rtol=1e-7)
