"""The release and its orbit against the paper's closed forms and limits.

Each test problem sits beside its closed-form answer:
- a vanishing tether leaves the payload on the initial orbit;
- a release from rest on the vertical gives the hanging-tether gain, Eq. (26) with delta = 0;
- a planar swing of amplitude alpha_a reaches the vertical at delta = sqrt(3) sin(alpha_a);
- the 7 + 4 delta rule (29) is Eq. (26) to first order in r2/R: its error is the second-order
  term (30 + 36 delta + 10 delta^2) (r2/R)^2 R of Eq. (26)'s expansion.
"""

import math

import numpy as np
import pytest

import tetherlift as tl


def second_order_term_km(R, r2, delta):
    r = r2 / R
    return (30 + 36 * delta + 10 * delta**2) * r**2 * R


def third_order_term_km(R, r2, delta):
    r = r2 / R
    return (116 + 216 * delta + 128 * delta**2 + 24 * delta**3) * r**3 * R


@pytest.mark.parametrize("e", [0.0, 0.2, 0.6])
def test_vanishing_tether_leaves_the_payload_on_the_initial_orbit(e):
    system = tl.TetherSystem(1000.0, 100.0, 1.0, initial_length_m=1e-4, max_length_km=1e-6)
    orbit = tl.InitialOrbit(7000.0, e)
    result = tl.simulate(system, orbit, tl.InitialAttitude(roll_deg=20), tl.Uniform(1e-6))
    assert result.status == "released"
    assert abs(result.apogee_gain_km) < 1e-4
    assert abs(result.semimajor_axis_gain_km) < 1e-4
    assert result.eccentricity_after == pytest.approx(e, abs=1e-9)
    assert abs(result.inclination_change_deg) < 1e-6


@pytest.mark.parametrize("delta", [-0.3, 0.0, 0.5, 1.0, math.sqrt(3)])
def test_prescribed_circular_release_is_eq26(circular_system, circular_orbit, delta):
    result = tl.release_from_prescribed_state(circular_system, circular_orbit, delta)
    R, r2 = circular_orbit.perigee_radius_km, circular_system.payload_offset_km
    expected = tl.eq26_apogee_radius_km(R, r2, delta) - R
    assert result.apogee_gain_km == pytest.approx(expected, rel=1e-10)
    assert result.eq26_apogee_gain_km == pytest.approx(expected, rel=1e-12)
    # The rule misses exactly the higher-order terms of Eq. (26).
    rule_error = result.apogee_gain_km - result.rule_7_4delta_km
    assert rule_error == pytest.approx(
        second_order_term_km(R, r2, delta), abs=1.5 * third_order_term_km(R, r2, delta)
    )


def test_hanging_tether_gain(circular_system, circular_orbit):
    """delta = 0 at rest on the vertical: Eq. (26) with delta = 0, about seven tether lengths."""
    R, r2 = circular_orbit.perigee_radius_km, circular_system.payload_offset_km
    prescribed = tl.release_from_prescribed_state(circular_system, circular_orbit, 0.0)
    full_length = tl.simulate(
        circular_system, circular_orbit, tl.InitialAttitude(), tl.FullLength()
    )
    assert full_length.status == "released" and full_length.release_time_s == 0.0
    hanging = float(tl.eq26_apogee_radius_km(R, r2, 0.0)) - R
    assert prescribed.apogee_gain_km == pytest.approx(hanging, rel=1e-10)
    assert full_length.apogee_gain_km == pytest.approx(hanging, rel=1e-10)
    assert hanging / r2 == pytest.approx(7.0, abs=30 * r2 / R * 1.2)


def test_rule_error_is_second_order(elliptic_system):
    """Halving r2/R quarters the rule's error (prescribed release, circular orbit)."""
    orbit = tl.InitialOrbit(7000.0)
    errors = []
    for lmax in (40.0, 20.0, 10.0):
        system = tl.TetherSystem(1e5, 500.0, 500.0, 10.0, lmax)
        res = tl.release_from_prescribed_state(system, orbit, 0.4, rate_reference="mean")
        errors.append(res.apogee_gain_km - res.rule_7_4delta_km)
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    np.testing.assert_allclose(ratios, 4.0, rtol=0.05)  # third order: +3% at 40 km


@pytest.mark.parametrize("alpha_a_deg", [5.0, 20.0, 45.0, 70.0])
def test_pendulum_release_rate(circular_system, circular_orbit, alpha_a_deg):
    """Full-length tether let go at the trailing extreme -alpha_a: delta = sqrt(3) sin alpha_a."""
    attitude = tl.InitialAttitude(pitch_deg=-alpha_a_deg)
    result = tl.simulate(circular_system, circular_orbit, attitude, tl.FullLength())
    assert result.status == "released"
    assert result.delta == pytest.approx(
        tl.pendulum_release_rate(math.radians(alpha_a_deg)), abs=1e-3
    )
    # Released a quarter libration period (2 pi / sqrt 3 / 4 at small amplitude) or later.
    assert (
        result.release_time_s * circular_orbit.mean_motion_rad_s
        >= math.pi / (2 * math.sqrt(3)) * 0.999
    )


@pytest.mark.parametrize(("rate", "roll"), [(7.0, 0.0), (15.0, 0.0), (40.0, 0.0)])
def test_simulated_release_against_eq26_and_the_rule(circular_system, circular_orbit, rate, roll):
    """Numerical release vs Eq. (26) and Eq. (29): Eq. (26) is far closer than the rule."""
    result = tl.simulate(
        circular_system, circular_orbit, tl.InitialAttitude(roll_deg=roll), tl.Uniform(rate)
    )
    assert result.status == "released"
    R, r2, delta = circular_orbit.perigee_radius_km, result.r2_km, result.delta
    rule_error = result.apogee_gain_km - result.rule_7_4delta_km
    eq26_error = result.apogee_gain_km - result.eq26_apogee_gain_km
    # The rule misses the second-order term (plus third order and the c.m. orbit's own drift).
    assert rule_error == pytest.approx(second_order_term_km(R, r2, delta), rel=0.15)
    assert abs(eq26_error) < 0.1 * abs(rule_error)


def test_table1_reconstruction(elliptic_system):
    """docs/model.md: the e = 0.5 row and the e = 0.05 apogee cell of Table 1 within ~1 km."""
    orbit = tl.InitialOrbit(6818.0, 0.5)
    res = tl.release_from_prescribed_state(elliptic_system, orbit, 0.1)
    assert res.apogee_gain_from_perigee_km == pytest.approx(18_511, abs=2.0)
    assert res.semimajor_axis_gain_km == pytest.approx(2_487, abs=2.0)
    res05 = tl.release_from_prescribed_state(elliptic_system, tl.InitialOrbit(6818.0, 0.05), 0.1)
    assert res05.apogee_gain_from_perigee_km == pytest.approx(1_630, abs=2.0)
    # Eq. (12)'s own definition, from the original apogee, is smaller by Ra - rp = 2 a e.
    assert res.apogee_gain_km == pytest.approx(
        res.apogee_gain_from_perigee_km - 2 * orbit.semimajor_axis_km * 0.5
    )
    # The paper's r2 for the stated masses.
    assert res.r2_km == pytest.approx((1e5 + 250) / 101_000 * 100)


def test_roll_changes_the_orbital_plane(circular_system, circular_orbit):
    planar = tl.simulate(circular_system, circular_orbit, tl.InitialAttitude(), tl.Uniform(15.0))
    rolled = tl.simulate(
        circular_system, circular_orbit, tl.InitialAttitude(roll_deg=30), tl.Uniform(15.0)
    )
    assert planar.inclination_change_deg == pytest.approx(0.0, abs=1e-12)
    assert 1e-4 < rolled.inclination_change_deg < 1.0


@pytest.mark.parametrize("e", [0.0, 0.5])
def test_a_prescribed_release_is_at_perigee_with_its_rate_in_either_reference(elliptic_system, e):
    """At perigee the local orbital rate is ``theta_dot_p = n sqrt((1 + e) / (1 - e)^3)``
    (``sqrt(12) n`` at e = 0.5, ``n`` on a circular orbit). A pitch rate ``delta`` of the local
    rate is ``delta theta_dot_p / n`` in units of ``n``; of the mean motion, ``delta``. The
    release is at perigee whatever true anomaly the given orbit starts from, and at once
    (time 0, deployment over at 0)."""
    local = math.sqrt((1 + e) / (1 - e) ** 3)
    for nu_deg in (0.0, 120.0):
        orbit = tl.InitialOrbit(6818.0, e, nu_deg)
        for reference, per_n in (("local", local), ("mean", 1.0)):
            result = tl.release_from_prescribed_state(elliptic_system, orbit, 0.3, reference)
            assert result.delta == pytest.approx(0.3 * per_n, rel=1e-12), (reference, nu_deg)
            assert result.status == "released"
            assert result.release_time_s == 0.0 and result.deployment_end_s == 0.0
            r = np.linalg.norm(result.release_position_km)  # on the vertical, above perigee
            assert r == pytest.approx(6818.0 + elliptic_system.payload_offset_km, rel=1e-12)
        default = tl.release_from_prescribed_state(elliptic_system, orbit, 0.3)
        assert default.delta == pytest.approx(0.3 * local, rel=1e-12)  # Table 1's reading


def test_a_bad_prescribed_release_is_named_by_its_key():
    with pytest.raises(ValueError, match=r"release\.rate_reference"):
        tl.PrescribedRelease(0.1, "sideways")


# ------------------------------------------------------------- the rules every engine shares
@pytest.mark.parametrize("e", [0.1, 0.5])
@pytest.mark.parametrize("anomaly_deg", [30.0, 135.0, 250.0])
def test_the_initial_state_is_the_keplerian_orbit(e, anomaly_deg):
    """In units of ``a`` and ``1/n`` (``mu = 1``): the conic's radius, vis-viva
    ``R'^2 + (R theta')^2 = 2/R - 1``, the angular momentum ``R^2 theta' = sqrt(1 - e^2)``
    and the sign of ``R'`` (rising from perigee to apogee), at starts off the apsides."""
    orbit = tl.InitialOrbit(7516.0, e, anomaly_deg)
    attitude = tl.InitialAttitude(pitch_deg=10.0, roll_deg=-20.0, pitch_rate=0.3, roll_rate=-0.1)
    R, dR, theta, dtheta, alpha, dalpha, gamma, dgamma = tl.release.initial_state(orbit, attitude)
    nu = math.radians(anomaly_deg)
    assert R == pytest.approx((1 - e * e) / (1 + e * math.cos(nu)), rel=1e-15)
    assert dR**2 + (R * dtheta) ** 2 == pytest.approx(2 / R - 1, rel=1e-14)
    assert R * R * dtheta == pytest.approx(math.sqrt(1 - e * e), rel=1e-15)
    assert (dR > 0) == (anomaly_deg < 180.0) and theta == nu
    assert (alpha, dalpha, gamma, dgamma) == (math.radians(10.0), 0.3, math.radians(-20.0), -0.1)


@pytest.mark.parametrize(
    ("alpha_rad", "rising", "kind"),
    [
        (0.0, True, "release"),  # up through the upright vertical
        (2 * math.pi, True, "release"),
        (math.pi, True, "inverted_backward"),  # up through the inverted one: payload below
        (-math.pi, True, "inverted_backward"),
        (0.0, False, "upright_backward"),  # down through the upright vertical
        (math.pi, False, None),  # down through the inverted one: nothing
        (math.pi / 2 - 1e-9, True, "release"),  # the sign of cos alpha decides
        (math.pi / 2 + 1e-9, True, "inverted_backward"),
    ],
)
def test_what_a_crossing_of_the_vertical_is(alpha_rad, rising, kind):
    assert tl.release.crossing(alpha_rad, rising) == kind


@pytest.mark.parametrize(
    ("inverted", "upright", "alpha_dep_rad", "reason"),
    [
        (1, 1, 0.0, "tumbling"),  # backwards through both verticals
        (2, 3, 0.0, "tumbling"),
        (1, 0, 0.0, "flipped"),  # through the inverted one only
        (0, 0, math.pi, "flipped"),  # the payload below when deployment ended
        (0, 0, math.pi / 2 + 1e-9, "flipped"),
        (0, 1, 0.0, "timeout"),  # backwards through the upright one only: still upright
        (0, 0, 0.5, "timeout"),
        (0, 0, math.pi / 2 - 1e-9, "timeout"),
    ],
)
def test_why_a_wait_ended_without_a_release(inverted, upright, alpha_dep_rad, reason):
    assert tl.release.no_release_reason(inverted, upright, alpha_dep_rad) == reason


def _end(alpha, dalpha, gamma, dgamma):
    return np.array([1.0, 0.0, 0.0, 1.0, alpha, dalpha, gamma, dgamma])


@pytest.mark.parametrize(
    ("state", "now"),
    [
        (_end(0.0, 0.1, 0.2, 0.3), True),  # on the vertical, pitching up: any roll
        (_end(0.0, 0.1, -0.2, -0.3), True),
        (_end(0.0, 2.0, 0.0, 0.0), True),  # fast (cos of the rate is not the test)
        (_end(0.0, 0.5, 0.0, 0.0), True),
        (_end(1e-15, 0.1, 0.0, 0.0), True),  # within 1e-15 of the vertical, on its bound
        (_end(2e-15, 0.1, 0.0, 0.0), False),
        (_end(0.0, 0.0, 0.0, 0.0), True),  # at rest on the vertical
        (_end(0.0, 0.0, 0.1, 0.0), False),  # not at rest: rolled, or rolling
        (_end(0.0, 0.0, 0.0, 0.1), False),
        (_end(0.0, -0.1, 0.0, 0.0), False),  # pitching down through it
        (_end(math.pi, 0.1, 0.0, 0.0), False),  # the inverted vertical
    ],
)
def test_a_deployment_that_ends_on_the_vertical_releases_at_once(state, now):
    assert bool(tl.release.released_at_deployment_end(state)) is now


def test_the_metrics_of_one_release_are_plain_floats(circular_system, circular_orbit):
    """One state in, Python floats out (a 0-d array is not a number a table or JSON takes);
    many states in, arrays out."""
    y = np.array([1.0, 0.0, 0.0, 1.0, 0.0, 0.3, 0.0, 0.0])
    one = tl.release.release_metrics(y, 100.0, circular_system, circular_orbit)
    for key in ("delta", "rule_7_4delta_km", "eq26_apogee_gain_km"):
        assert type(one[key]) is float, key
    many = tl.release.release_metrics(np.stack([y, y], axis=1), np.array([100.0, 100.0]),
                                      circular_system, circular_orbit)  # fmt: skip
    assert np.shape(many["delta"]) == (2,) and many["delta"][1] == one["delta"]


def test_a_bad_wait_is_named_by_its_key():
    with pytest.raises(
        ValueError, match=r"^release\.max_wait_orbits must be in \(0, 1000\], got -1.0"
    ):
        tl.SimulatedRelease(max_wait_orbits=-1.0)
