"""Eqs. (5)-(15) against independent constructions."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import tetherlift as tl

K = tl.MU_EARTH_KM3_S2


def _independent_elements(r_vec, v_vec):
    """Energy for a, the eccentricity vector for e."""
    r = np.linalg.norm(r_vec)
    v2 = v_vec @ v_vec
    a = -K / (2.0 * (v2 / 2.0 - K / r))
    e_vec = ((v2 - K / r) * r_vec - (r_vec @ v_vec) * v_vec) / K
    return a, np.linalg.norm(e_vec)


@settings(max_examples=300, deadline=None)
@given(
    r=st.floats(6600.0, 40000.0),
    theta=st.floats(-math.pi, math.pi),
    speed_factor=st.floats(0.75, 1.35),
    flight=st.floats(-0.6, 0.6),
    out_of_plane=st.floats(-0.3, 0.3),
)
def test_elements_match_energy_and_eccentricity_vector(
    r, theta, speed_factor, flight, out_of_plane
):
    r_vec = np.array([0.0, r * math.cos(theta), r * math.sin(theta)])
    radial = r_vec / r
    along = np.array([0.0, -math.sin(theta), math.cos(theta)])
    normal = np.array([1.0, 0.0, 0.0])
    v = speed_factor * math.sqrt(K / r)
    direction = math.cos(flight) * (
        math.cos(out_of_plane) * along + math.sin(out_of_plane) * normal
    )
    v_vec = v * (direction + math.sin(flight) * radial)
    el = tl.orbit_elements(r_vec, v_vec)
    a, e = _independent_elements(r_vec, v_vec)
    assert el.semimajor_axis_km == pytest.approx(a, rel=1e-10)
    assert el.eccentricity == pytest.approx(e, rel=1e-8, abs=1e-10)
    assert el.apogee_radius_km == pytest.approx(a * (1 + e), rel=1e-9)
    # The velocity was tilted out of the plane by out_of_plane: that is the inclination.
    assert el.inclination_deg == pytest.approx(math.degrees(abs(out_of_plane)), abs=1e-9)


def test_escape_orbit_has_no_apogee():
    r_vec = np.array([0.0, 7000.0, 0.0])
    v_vec = np.array([0.0, 0.0, 1.5 * math.sqrt(2 * K / 7000.0)])
    el = tl.orbit_elements(r_vec, v_vec)
    assert math.isinf(el.apogee_radius_km) and el.eccentricity > 1.0


@settings(max_examples=200, deadline=None)
@given(
    theta=st.floats(-3.0, 3.0),
    alpha=st.floats(-1.5, 1.5),
    gamma=st.floats(-1.2, 1.2),
    rates=st.lists(st.floats(-2e-3, 2e-3), min_size=4, max_size=4),
)
def test_payload_velocity_is_the_derivative_of_its_position(theta, alpha, gamma, rates):
    """V2 of Eq. (6) (as corrected) is d/dt of R2 of Eq. (5) at fixed length."""
    R, r2 = 7516.0, 78.7
    dR, dtheta, dalpha, dgamma = rates

    def pos(t):
        return tl.payload_state(
            R + dR * t,
            dR,
            theta + dtheta * t,
            dtheta,
            alpha + dalpha * t,
            dalpha,
            gamma + dgamma * t,
            dgamma,
            r2,
        )[0]

    h = 1e-2
    numeric = (pos(h) - pos(-h)) / (2 * h)
    _, velocity = tl.payload_state(R, dR, theta, dtheta, alpha, dalpha, gamma, dgamma, r2)
    np.testing.assert_allclose(velocity, numeric, rtol=1e-6, atol=1e-9)


def test_payload_speed_matches_eq8():
    """|V2| of Eq. (8), including the out-of-plane terms."""
    R, dR, th, dth, al, dal, ga, dga, r2 = 7400.0, 0.01, 0.3, 1.0e-3, 0.4, 3e-4, 0.2, -2e-4, 90.0
    pos, vel = tl.payload_state(R, dR, th, dth, al, dal, ga, dga, r2)
    w = dth + dal
    v2 = (
        dR**2
        + R**2 * dth**2
        + r2**2 * dga**2
        + r2**2 * w**2 * math.cos(ga) ** 2
        - 2 * dR * r2 * (dga * math.sin(ga) * math.cos(al) + w * math.cos(ga) * math.sin(al))
        + 2 * R * r2 * dth * (-dga * math.sin(ga) * math.sin(al) + w * math.cos(ga) * math.cos(al))
    )
    assert np.linalg.norm(vel) == pytest.approx(math.sqrt(v2), rel=1e-12)
    R2 = math.sqrt(R**2 + r2**2 + 2 * R * r2 * math.cos(al) * math.cos(ga))  # Eq. (7)
    assert np.linalg.norm(pos) == pytest.approx(R2, rel=1e-13)


def test_body_positions_place_the_payload_at_r2(circular_system):
    out = tl.body_positions_km([7516.0], [0.2], [0.1], [0.3], [100.0], circular_system)
    sep = np.linalg.norm(out["payload"] - out["orbiter"], axis=1)
    np.testing.assert_allclose(sep, 100.0, rtol=1e-12)
    np.testing.assert_allclose(
        np.linalg.norm(out["payload"] - out["cm"], axis=1),
        circular_system.payload_offset_km,
        rtol=1e-12,
    )
