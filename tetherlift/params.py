"""Validated physical and numerical parameters of one run.

Every dataclass is frozen and checks its fields on construction; an invalid value raises
``ValueError`` naming the field and the value, so that the pipeline can report bad input
before any run starts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: Earth's gravitational constant K, km^3/s^2 (NOTES.md).
MU_EARTH_KM3_S2 = 398600.4418


def _finite(owner: str, name: str, value: float) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{owner}.{name} must be a number, got {value!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{owner}.{name} must be finite, got {value!r}")
    return value


def _positive(owner: str, name: str, value: float) -> float:
    value = _finite(owner, name, value)
    if value <= 0.0:
        raise ValueError(f"{owner}.{name} must be > 0, got {value!r}")
    return value


@dataclass(frozen=True)
class TetherSystem:
    """The orbiter, payload and tether.

    Parameters
    ----------
    orbiter_mass_kg : float
        Orbiter mass *after* full deployment, ``m1`` of the paper, kg. The orbiter starts
        with ``m10 = m1 + mt`` and pays out tether of linear density ``mt / l_max``.
    payload_mass_kg : float
        Payload mass ``m2``, kg.
    tether_mass_kg : float
        Mass of the whole tether ``mt``, kg. Zero gives the massless-tether model.
    initial_length_m : float
        Tether length when deployment starts, ``l_t0``, m.
    max_length_km : float
        Fully deployed tether length, ``l_max``, km.
    """

    orbiter_mass_kg: float
    payload_mass_kg: float
    tether_mass_kg: float
    initial_length_m: float
    max_length_km: float

    def __post_init__(self) -> None:
        o = "system"
        object.__setattr__(
            self, "orbiter_mass_kg", _positive(o, "orbiter_mass_kg", self.orbiter_mass_kg)
        )
        object.__setattr__(
            self, "payload_mass_kg", _positive(o, "payload_mass_kg", self.payload_mass_kg)
        )
        mt = _finite(o, "tether_mass_kg", self.tether_mass_kg)
        if mt < 0.0:
            raise ValueError(f"{o}.tether_mass_kg must be >= 0, got {mt!r}")
        object.__setattr__(self, "tether_mass_kg", mt)
        l0 = _positive(o, "initial_length_m", self.initial_length_m)
        lmax = _positive(o, "max_length_km", self.max_length_km)
        if lmax * 1e3 <= l0:
            raise ValueError(
                f"system.max_length_km must exceed system.initial_length_m: "
                f"max_length_km={lmax!r} (= {lmax * 1e3:g} m) <= initial_length_m={l0!r}"
            )
        object.__setattr__(self, "initial_length_m", l0)
        object.__setattr__(self, "max_length_km", lmax)

    @property
    def total_mass_kg(self) -> float:
        """Total mass ``m = m1 + m2 + mt``, kg; constant during deployment."""
        return self.orbiter_mass_kg + self.payload_mass_kg + self.tether_mass_kg

    @property
    def max_length_m(self) -> float:
        return self.max_length_km * 1e3

    @property
    def payload_offset_km(self) -> float:
        """``r2 = (m1 + mt/2) / m * l_max``: payload distance from the c.m. after deployment, km."""
        return (
            (self.orbiter_mass_kg + 0.5 * self.tether_mass_kg)
            / self.total_mass_kg
            * self.max_length_km
        )


@dataclass(frozen=True)
class InitialOrbit:
    """The osculating orbit of the system's centre of mass when the run starts.

    Parameters
    ----------
    perigee_radius_km : float
        Perigee *radius* (from Earth's centre), km. For a circular orbit, its radius.
    eccentricity : float
        Eccentricity ``e``, in [0, 1).
    true_anomaly_deg : float
        True anomaly at the start of the run, deg (0: start at perigee).
    """

    perigee_radius_km: float
    eccentricity: float = 0.0
    true_anomaly_deg: float = 0.0

    def __post_init__(self) -> None:
        o = "orbit"
        object.__setattr__(
            self, "perigee_radius_km", _positive(o, "perigee_radius_km", self.perigee_radius_km)
        )
        e = _finite(o, "eccentricity", self.eccentricity)
        if not 0.0 <= e < 1.0:
            raise ValueError(f"orbit.eccentricity must be in [0, 1), got {e!r}")
        object.__setattr__(self, "eccentricity", e)
        object.__setattr__(
            self, "true_anomaly_deg", _finite(o, "true_anomaly_deg", self.true_anomaly_deg)
        )

    @property
    def semimajor_axis_km(self) -> float:
        return self.perigee_radius_km / (1.0 - self.eccentricity)

    @property
    def apogee_radius_km(self) -> float:
        return self.semimajor_axis_km * (1.0 + self.eccentricity)

    @property
    def mean_motion_rad_s(self) -> float:
        """``n = sqrt(K / a^3)``, rad/s: the unit of every dimensionless rate."""
        return math.sqrt(MU_EARTH_KM3_S2 / self.semimajor_axis_km**3)

    @property
    def period_s(self) -> float:
        return 2.0 * math.pi / self.mean_motion_rad_s


@dataclass(frozen=True)
class InitialAttitude:
    """Tether attitude when the run starts.

    Parameters
    ----------
    pitch_deg, roll_deg : float
        Pitch ``alpha`` (in the orbital plane, positive along the orbital motion) and roll
        ``gamma`` (out of plane), deg. ``|roll_deg| < 90``.
    pitch_rate, roll_rate : float
        ``alpha'`` and ``gamma'``, in units of the mean motion ``n`` (dimensionless).
    """

    pitch_deg: float = 0.0
    roll_deg: float = 0.0
    pitch_rate: float = 0.0
    roll_rate: float = 0.0

    def __post_init__(self) -> None:
        o = "initial"
        for name in ("pitch_deg", "roll_deg", "pitch_rate", "roll_rate"):
            object.__setattr__(self, name, _finite(o, name, getattr(self, name)))
        if abs(self.roll_deg) >= 90.0:
            # The pitch/roll angles are singular at |roll| = 90 deg (tether along the normal).
            raise ValueError(
                f"initial.roll_deg must satisfy |roll_deg| < 90, got {self.roll_deg!r}"
            )


@dataclass(frozen=True)
class IntegratorOptions:
    """Numerical settings of a run.

    Parameters
    ----------
    engine : str
        ``heyoka`` (the fast engine: a compiled Taylor integrator, tolerance 1e-12) or
        ``scipy`` (the reference engine, ``solve_ivp``). Schemes with no compiled form run on
        the reference engine.
    method : str
        ``solve_ivp`` method; DOP853 is the reference.
    rtol, atol : float
        Relative and absolute tolerances on the dimensionless state.
    max_wait_orbits : float
        How long to wait for the release after deployment ends, in orbital periods of the
        initial orbit, before giving up with ``no_release``/``timeout``.
    max_rhs_evaluations : int
        Budget of right-hand-side evaluations; a run that needs more (a near-singular
        attitude, a tolerance too tight) ends as ``failed`` instead of running for ever.
    """

    engine: str = "heyoka"
    method: str = "DOP853"
    rtol: float = 1e-10
    atol: float = 1e-12
    max_wait_orbits: float = 3.0
    max_rhs_evaluations: int = 5_000_000

    def __post_init__(self) -> None:
        o = "integrator"
        if self.engine not in ("heyoka", "scipy"):
            raise ValueError(f"integrator.engine must be 'heyoka' or 'scipy', got {self.engine!r}")
        if self.method not in ("DOP853", "RK45", "Radau", "LSODA", "BDF", "RK23"):
            raise ValueError(f"integrator.method must be a solve_ivp method, got {self.method!r}")
        object.__setattr__(self, "rtol", _positive(o, "rtol", self.rtol))
        object.__setattr__(self, "atol", _positive(o, "atol", self.atol))
        object.__setattr__(
            self, "max_wait_orbits", _positive("release", "max_wait_orbits", self.max_wait_orbits)
        )
        budget = self.max_rhs_evaluations
        if (
            isinstance(budget, bool)
            or not isinstance(budget, int | float)
            or budget != int(budget)
            or budget < 1
        ):
            raise ValueError(
                f"integrator.max_rhs_evaluations must be a positive integer, got {budget!r}"
            )
        object.__setattr__(self, "max_rhs_evaluations", int(budget))
