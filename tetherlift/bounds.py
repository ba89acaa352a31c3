"""The bounds physics implies on a run as a whole, beyond each section's own fields.

Each parameter dataclass checks its own fields (:mod:`tetherlift.params`: a perigee above the
Earth's surface, an apogee inside the Earth's Hill sphere, ...). What needs several sections
together is checked here, by :func:`check_run`, before a run is computed:

- the tether fits under the orbit: ``l_max`` below the perigee's altitude;
- the initial spin (and a prescribed release's) leaves the payload in orbit about the Earth:
  ``|rate| l_max < a``, the payload's speed about the centre of mass below the orbit's
  (rates are in units of the mean motion ``n``, so this reads ``|rate| n l_max < n a``);
- the deployment ends within :data:`MAX_DEPLOYMENT_ORBITS` periods of the initial orbit
  (a run's time, and the number of its steps, stays bounded: a deployment at 10 um/s took
  1.5 million orbits), and its mean speed is below the orbital speed.

A violation is a ``ValueError`` whose one line names the keys and, for a scheme's field,
the smallest (or largest) value of it that is accepted (:func:`suggest`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

from .deployment import DeploymentScheme, Span
from .params import EARTH_EQUATORIAL_RADIUS_KM, InitialAttitude, InitialOrbit, TetherSystem
from .validation import field_specs

#: A deployment longer than this many periods of the initial orbit is refused.
MAX_DEPLOYMENT_ORBITS = 1000.0


def check_run(
    system: TetherSystem,
    orbit: InitialOrbit,
    attitude: InitialAttitude | None = None,
    scheme: DeploymentScheme | None = None,
    release: Any = None,
) -> None:
    """Refuse (``ValueError``, one line naming the keys) a run that physics does not allow or
    whose time would not stay bounded; see the module docstring. ``attitude`` and ``scheme``
    are None for a prescribed release (which has no deployment)."""
    check_orbiting(system, orbit, attitude, release)
    if scheme is not None:
        check_deployment(system, orbit, scheme)


def check_orbiting(
    system: TetherSystem, orbit: InitialOrbit, attitude: InitialAttitude | None, release: Any
) -> None:
    """The tether under the orbit, and a spin that leaves the payload in orbit."""
    altitude_km = orbit.perigee_radius_km - EARTH_EQUATORIAL_RADIUS_KM
    if not system.max_length_km < altitude_km:
        raise ValueError(
            f"system.max_length_km={system.max_length_km!r} is longer than the orbit's perigee "
            f"altitude, {altitude_km:.1f} km (orbit.perigee_radius_km={orbit.perigee_radius_km!r}"
            f" less the Earth's equatorial radius): the tether would reach the ground"
        )
    largest_rate = orbit.semimajor_axis_km / system.max_length_km
    spins = [("release.pitch_rate", getattr(release, "pitch_rate", None))]
    if attitude is not None:
        spins += [("initial.pitch_rate", attitude.pitch_rate),
                  ("initial.roll_rate", attitude.roll_rate)]  # fmt: skip
    for key, rate in spins:
        if rate is not None and not abs(rate) < largest_rate:
            raise ValueError(
                f"{key}={rate!r} spins the payload about the centre of mass faster than the "
                f"orbit carries it (|rate| l_max >= a: {abs(rate):.4g} x {system.max_length_km:g}"
                f" km >= {orbit.semimajor_axis_km:.6g} km): it would not stay in orbit about "
                f"the Earth with the tether; |{key}| must be below {largest_rate:.4g}"
            )


def check_deployment(system: TetherSystem, orbit: InitialOrbit, scheme: DeploymentScheme) -> None:
    """The deployment's time and mean speed (see the module docstring). Called for every
    distinct deployment of a sweep: the accepted path computes the duration once."""
    n = orbit.mean_motion_rad_s
    span = Span(system.initial_length_m, system.max_length_m, n)
    longest_s = MAX_DEPLOYMENT_ORBITS * 2.0 * math.pi / n
    fastest_mps = orbit.semimajor_axis_km * 1e3 * n
    length_m = span.lmax_m - span.l0_m
    duration_s = scheme.duration_s(span)
    if duration_s <= longest_s and (duration_s == 0 or length_m / duration_s < fastest_mps):
        return

    def too_long(s: DeploymentScheme) -> bool:
        return not s.duration_s(span) <= longest_s

    def too_fast(s: DeploymentScheme) -> bool:
        t = s.duration_s(span)
        return t > 0 and not length_m / t < fastest_mps

    what, period_s = _describe(scheme), orbit.period_s
    if too_long(scheme):
        raise ValueError(
            f"{what} takes {duration_s / period_s:.4g} orbits to deploy the tether, more than "
            f"{MAX_DEPLOYMENT_ORBITS:,.0f} (tetherlift.bounds.MAX_DEPLOYMENT_ORBITS: a run's "
            "time must stay bounded)" + suggest(scheme, too_long)
        )
    raise ValueError(
        f"{what} deploys the tether at {length_m / duration_s:.4g} m/s on average, faster "
        f"than the orbital speed, {fastest_mps:.4g} m/s (n a): no tether model holds there"
        + suggest(scheme, too_fast)
    )


def _describe(scheme: DeploymentScheme) -> str:
    values = [
        f"deployment.{f}={getattr(scheme, f)!r}"
        for f in field_specs(type(scheme))
        if getattr(scheme, f) is not None
    ]
    return ", ".join(values) or f"deployment.scheme={scheme.name}"


def suggest(scheme: DeploymentScheme, refused: Callable[[DeploymentScheme], bool]) -> str:
    """``"; the smallest accepted deployment.FIELD is V"`` (or largest, or several fields
    joined by "or") for each numeric field of ``scheme`` that alone makes it accepted, found
    by doubling or halving it and then bisecting; "" if none does."""
    out = []
    for name, spec in field_specs(type(scheme)).items():
        value = getattr(scheme, name)
        if spec.kind is not float or not isinstance(value, float) or value == 0:
            continue
        for factor in (2.0, 0.5):
            bad, good = value, None
            for _ in range(2100):  # to the ends of the doubles
                trial = bad * factor
                candidate = _replaced(scheme, name, trial)
                if candidate is None or not math.isfinite(trial) or trial == 0:
                    break
                if not refused(candidate):
                    good = trial
                    break
                bad = trial
            if good is None:
                continue
            for _ in range(200):  # bisect to the edge (in the logarithm: values span decades)
                mid = math.copysign(math.sqrt(bad * good), value)
                candidate = _replaced(scheme, name, mid)
                if mid in (bad, good) or candidate is None:
                    break
                if refused(candidate):
                    bad = mid
                else:
                    good = mid
            text = f"{float(f'{_round_towards(good, bad):.3g}'):g}"
            rounded = _replaced(scheme, name, float(text))
            if rounded is None or refused(rounded):
                text = repr(good)
            word = "smallest" if factor > 1 else "largest"
            out.append(f"the {word} accepted deployment.{name} is {text}")
            break
    return "; " + " or ".join(out) if out else ""


def _replaced(scheme: DeploymentScheme, name: str, value: float) -> DeploymentScheme | None:
    try:
        return dataclasses.replace(scheme, **{name: value})
    except (ValueError, TypeError, OverflowError):
        return None


def _round_towards(good: float, bad: float) -> float:
    """``good`` to three significant digits, rounded away from ``bad``."""
    if good == 0:
        return good
    scale = 10.0 ** (math.floor(math.log10(abs(good))) - 2)
    step = math.ceil if good > bad else math.floor
    return step(good / scale) * scale
