"""Validated physical parameters of one run: the tether system, the initial orbit, the attitude.

Every dataclass is frozen and checks its fields on construction (:mod:`tetherlift.validation`);
an invalid value raises ``ValueError`` naming the field and the value, so that the pipeline can
report bad input before any run starts. The numerical options belong to the engines
(:mod:`tetherlift.engines`), the release rule to :mod:`tetherlift.release`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

from .validation import check_fields, param

#: Earth's gravitational constant K, km^3/s^2.
MU_EARTH_KM3_S2 = 398600.4418
#: Earth's equatorial radius (WGS-84), km: no perigee of a run's orbit lies below it.
EARTH_EQUATORIAL_RADIUS_KM = 6378.137
#: Earth's mass (K / G), kg.
EARTH_MASS_KG = 5.9722e24
#: Radius of the Earth's Hill sphere, km: beyond it the Sun, not the Earth, holds an orbit,
#: and a Keplerian orbit about the Earth alone means nothing.
EARTH_HILL_RADIUS_KM = 1.5e6
#: The model takes the Earth's pull alone (K): a system of more than this fraction of the
#: Earth's mass would move the Earth.
MAX_MASS_FRACTION_OF_EARTH = 1e-6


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

    section: ClassVar[str] = "system"
    orbiter_mass_kg: float = param(gt=0, doc="m1, orbiter mass after full deployment")
    payload_mass_kg: float = param(gt=0, doc="m2, payload mass")
    tether_mass_kg: float = param(ge=0, doc="mt, tether mass (0: massless tether)")
    initial_length_m: float = param(gt=0, doc="l_t0, tether length when deployment starts")
    max_length_km: float = param(gt=0, doc="l_max, fully deployed tether length")

    def __post_init__(self) -> None:
        check_fields(self, self.section)
        l0, lmax = self.initial_length_m, self.max_length_km
        if lmax * 1e3 <= l0:
            raise ValueError(
                f"system.max_length_km must exceed system.initial_length_m: "
                f"max_length_km={lmax!r} (= {lmax * 1e3:g} m) <= initial_length_m={l0!r}"
            )
        if not math.isfinite(self.total_mass_kg):
            raise ValueError(f"system: the total mass overflows ({self.total_mass_kg!r} kg)")
        limit = MAX_MASS_FRACTION_OF_EARTH * EARTH_MASS_KG
        if self.total_mass_kg > limit:
            raise ValueError(
                f"system: the total mass, {self.total_mass_kg:.4g} kg (orbiter_mass_kg + "
                f"payload_mass_kg + tether_mass_kg), is more than {limit:.4g} kg, a millionth "
                "of the Earth's (tetherlift.params.MAX_MASS_FRACTION_OF_EARTH): the model "
                "takes the Earth's pull alone"
            )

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

    section: ClassVar[str] = "orbit"
    perigee_radius_km: float = param(gt=0, doc="perigee radius from Earth's centre")
    eccentricity: float = param(0.0, ge=0, lt=1, doc="eccentricity e")
    true_anomaly_deg: float = param(
        0.0, ge=-360, le=360, doc="true anomaly where the run starts (0: perigee)"
    )

    def __post_init__(self) -> None:
        check_fields(self, self.section)
        rp, e = self.perigee_radius_km, self.eccentricity
        if not rp > EARTH_EQUATORIAL_RADIUS_KM:
            raise ValueError(
                f"orbit.perigee_radius_km={rp!r} is below the Earth's surface: a perigee radius "
                f"is measured from the Earth's centre and must exceed its equatorial radius, "
                f"{EARTH_EQUATORIAL_RADIUS_KM} km (tetherlift.params.EARTH_EQUATORIAL_RADIUS_KM)"
            )
        if not self.apogee_radius_km < EARTH_HILL_RADIUS_KM:
            largest = math.floor(1e4 * (EARTH_HILL_RADIUS_KM - rp) / (EARTH_HILL_RADIUS_KM + rp))
            hint = (
                f"; the largest accepted orbit.eccentricity is {largest / 1e4:g}"
                if largest > 0
                else ""
            )
            raise ValueError(
                f"orbit: the apogee radius, {self.apogee_radius_km:.4g} km (perigee_radius_km="
                f"{rp!r}, eccentricity={e!r}), is beyond the Earth's Hill sphere, "
                f"{EARTH_HILL_RADIUS_KM:.4g} km (tetherlift.params.EARTH_HILL_RADIUS_KM), where "
                f"the Sun, not the Earth, holds an orbit{hint}"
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
        ``gamma`` (out of plane), deg. ``|roll_deg| < 90``: the angles are singular at 90 deg
        (tether along the orbit normal).
    pitch_rate, roll_rate : float
        ``alpha'`` and ``gamma'``, in units of the mean motion ``n`` (dimensionless).
    """

    section: ClassVar[str] = "initial"
    pitch_deg: float = param(0.0, ge=-360, le=360, doc="alpha_0, positive along the orbital motion")
    roll_deg: float = param(0.0, gt=-90, lt=90, doc="gamma_0, out of the orbital plane")
    pitch_rate: float = param(0.0, doc="alpha_0', units of the mean motion n")
    roll_rate: float = param(0.0, doc="gamma_0', units of n")

    def __post_init__(self) -> None:
        check_fields(self, self.section)
