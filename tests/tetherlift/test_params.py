"""Every invalid parameter raises a ValueError naming the field and the value."""

import math

import pytest

import tetherlift as tl

GOOD_SYSTEM = {
    "orbiter_mass_kg": 86_000.0,
    "payload_mass_kg": 23_100.0,
    "tether_mass_kg": 500.0,
    "initial_length_m": 10.0,
    "max_length_km": 100.0,
}


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("orbiter_mass_kg", 0.0),
        ("orbiter_mass_kg", -1.0),
        ("payload_mass_kg", 0.0),
        ("payload_mass_kg", -5.0),
        ("tether_mass_kg", -1.0),
        ("initial_length_m", 0.0),
        ("initial_length_m", -10.0),
        ("max_length_km", 0.0),
        ("max_length_km", -100.0),
        ("max_length_km", math.nan),
        ("orbiter_mass_kg", math.inf),
        ("payload_mass_kg", "heavy"),
    ],
)
def test_system_rejects(field, value):
    with pytest.raises(
        ValueError, match=rf"system\.{field}.*{value!r}" if value == value else field
    ):
        tl.TetherSystem(**{**GOOD_SYSTEM, field: value})


def test_lmax_must_exceed_l0():
    with pytest.raises(ValueError, match=r"max_length_km.*initial_length_m"):
        tl.TetherSystem(**{**GOOD_SYSTEM, "initial_length_m": 100.0, "max_length_km": 0.1})
    with pytest.raises(ValueError, match=r"max_length_km=0\.01"):
        tl.TetherSystem(**{**GOOD_SYSTEM, "initial_length_m": 10.0, "max_length_km": 0.01})


def test_massless_tether_is_allowed():
    system = tl.TetherSystem(**{**GOOD_SYSTEM, "tether_mass_kg": 0.0})
    assert system.payload_offset_km == pytest.approx(86_000 / 109_100 * 100)


@pytest.mark.parametrize("e", [-0.1, 1.0, 1.5, math.nan])
def test_orbit_rejects_eccentricity(e):
    with pytest.raises(ValueError, match=r"orbit\.eccentricity"):
        tl.InitialOrbit(7000.0, e)


@pytest.mark.parametrize("rp", [0.0, -7000.0])
def test_orbit_rejects_perigee(rp):
    with pytest.raises(ValueError, match=rf"orbit\.perigee_radius_km.*{rp!r}"):
        tl.InitialOrbit(rp, 0.1)


@pytest.mark.parametrize("cls", [tl.Uniform, tl.Exponential, tl.SmoothStart])
@pytest.mark.parametrize("rate", [0.0, -3.0, math.inf])
def test_scheme_rejects_rate(cls, rate):
    with pytest.raises(ValueError, match=rf"deployment\.rate_mps.*{rate!r}"):
        cls(rate)


def test_unknown_scheme():
    with pytest.raises(ValueError, match=r"deployment\.scheme.*'spiral'"):
        tl.make_scheme("spiral", rate_mps=10.0)


def test_attitude_rejects_roll_at_singularity():
    with pytest.raises(ValueError, match=r"initial\.roll_deg.*90"):
        tl.InitialAttitude(roll_deg=90.0)
    with pytest.raises(ValueError, match=r"initial\.pitch_rate"):
        tl.InitialAttitude(pitch_rate=math.nan)


@pytest.mark.parametrize(
    ("cls", "field", "value"),
    [
        (tl.ScipyOptions, "rtol", 0.0),
        (tl.ScipyOptions, "rtol", 0.5),  # plausible but wrong orbits: refused
        (tl.ScipyOptions, "rtol", 1e308),
        (tl.ScipyOptions, "atol", -1e-9),
        (tl.ScipyOptions, "max_rhs_evaluations", 2.5),
        (tl.ScipyOptions, "max_rhs_evaluations", 0),
        (tl.HeyokaOptions, "tol", 1e-3),
        (tl.HeyokaOptions, "max_steps", 1e3 + 0.5),
        (tl.SimulatedRelease, "max_wait_orbits", 0.0),
    ],
)
def test_numerical_options_are_bounded(cls, field, value):
    with pytest.raises(ValueError, match=rf"\.{field} must be"):
        cls(**{field: value})


def test_integrator_rejects_method():
    with pytest.raises(ValueError, match=r"integrator\.method.*'Euler'"):
        tl.ScipyOptions(method="Euler")


def test_minus_zero_is_zero():
    assert math.copysign(1.0, tl.InitialAttitude(pitch_deg=-0.0).pitch_deg) == 1.0


def test_parameters_are_frozen():
    system = tl.TetherSystem(**GOOD_SYSTEM)
    with pytest.raises(AttributeError):
        system.payload_mass_kg = 1.0  # type: ignore[misc]
