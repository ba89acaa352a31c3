"""Deployment schemes: the tether length ``l_t(t)`` and its rate during deployment.

A scheme is any object with a ``name`` and three methods of ``(l0_m, lmax_m)``:
``duration_s``, ``length_m(t_s, ...)`` and ``speed_mps(t_s, ...)``. Deployment ends at
``duration_s`` with the tether at ``lmax_m``; afterwards its length is constant. A new
scheme is one small frozen dataclass; register it in :data:`SCHEMES` to make it available
by name (``deployment.scheme`` in the configs).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class DeploymentScheme(Protocol):
    """Interface of a deployment scheme (lengths in m, times in s)."""

    name: str

    def duration_s(self, l0_m: float, lmax_m: float) -> float: ...

    def length_m(self, t_s, l0_m: float, lmax_m: float): ...

    def speed_mps(self, t_s, l0_m: float, lmax_m: float): ...


def _check_rate(rate_mps: float) -> float:
    rate = float(rate_mps)
    if not math.isfinite(rate) or rate <= 0.0:
        raise ValueError(f"deployment.rate_mps must be > 0, got {rate_mps!r}")
    return rate


@dataclass(frozen=True)
class Uniform:
    """Uniform deployment, Eq. (16): ``l_t = l_t0 + b t`` with ``b = rate_mps``."""

    rate_mps: float
    name: str = "uniform"

    def __post_init__(self) -> None:
        object.__setattr__(self, "rate_mps", _check_rate(self.rate_mps))

    def duration_s(self, l0_m: float, lmax_m: float) -> float:
        return (lmax_m - l0_m) / self.rate_mps

    def length_m(self, t_s, l0_m: float, lmax_m: float):
        return l0_m + self.rate_mps * np.asarray(t_s)

    def speed_mps(self, t_s, l0_m: float, lmax_m: float):
        return np.full_like(np.asarray(t_s, dtype=float), self.rate_mps)


@dataclass(frozen=True)
class Exponential:
    """Exponential deployment, Eqs. (17)-(18): ``l_t = l_t0 exp(c t)``.

    ``c = b ln(l_max/l_t0) / (l_max - l_t0)`` gives the same deployment time as the uniform
    scheme of nominal rate ``b = rate_mps``. A steady pitch exists only for ``c/n <= 0.75``.
    """

    rate_mps: float
    name: str = "exponential"

    def __post_init__(self) -> None:
        object.__setattr__(self, "rate_mps", _check_rate(self.rate_mps))

    def growth_rate_per_s(self, l0_m: float, lmax_m: float) -> float:
        """``c``, 1/s (Eq. 18)."""
        return self.rate_mps * math.log(lmax_m / l0_m) / (lmax_m - l0_m)

    def duration_s(self, l0_m: float, lmax_m: float) -> float:
        return (lmax_m - l0_m) / self.rate_mps

    def length_m(self, t_s, l0_m: float, lmax_m: float):
        return l0_m * np.exp(self.growth_rate_per_s(l0_m, lmax_m) * np.asarray(t_s))

    def speed_mps(self, t_s, l0_m: float, lmax_m: float):
        return self.growth_rate_per_s(l0_m, lmax_m) * self.length_m(t_s, l0_m, lmax_m)


@dataclass(frozen=True)
class SmoothStart:
    """Smooth-step deployment: ``l_t = l_t0 + (l_max - l_t0)(3u^2 - 2u^3)``, ``u = t/T``.

    Starts and stops at zero speed (no jerk on the reel), with the deployment time ``T`` of the
    uniform scheme of nominal rate ``rate_mps``; the peak speed is ``1.5 rate_mps`` at ``u = 1/2``.
    """

    rate_mps: float
    name: str = "smooth"

    def __post_init__(self) -> None:
        object.__setattr__(self, "rate_mps", _check_rate(self.rate_mps))

    def duration_s(self, l0_m: float, lmax_m: float) -> float:
        return (lmax_m - l0_m) / self.rate_mps

    def length_m(self, t_s, l0_m: float, lmax_m: float):
        u = np.clip(np.asarray(t_s) / self.duration_s(l0_m, lmax_m), 0.0, 1.0)
        return l0_m + (lmax_m - l0_m) * u * u * (3.0 - 2.0 * u)

    def speed_mps(self, t_s, l0_m: float, lmax_m: float):
        u = np.clip(np.asarray(t_s) / self.duration_s(l0_m, lmax_m), 0.0, 1.0)
        return 6.0 * self.rate_mps * u * (1.0 - u)


@dataclass(frozen=True)
class FullLength:
    """No deployment (``deployment.scheme=none``): the tether is at ``l_max`` from the start.

    Used for the libration studies of Fig. 6, where the initial attitude sets the swing.
    The nominal rate is ignored.
    """

    rate_mps: float = 0.0
    name: str = "none"

    def duration_s(self, l0_m: float, lmax_m: float) -> float:
        return 0.0

    def length_m(self, t_s, l0_m: float, lmax_m: float):
        return np.full_like(np.asarray(t_s, dtype=float), lmax_m)

    def speed_mps(self, t_s, l0_m: float, lmax_m: float):
        return np.zeros_like(np.asarray(t_s, dtype=float))


#: Schemes by their configuration name.
SCHEMES: dict[str, type] = {
    "uniform": Uniform,
    "exponential": Exponential,
    "smooth": SmoothStart,
    "none": FullLength,
}


def make_scheme(name: str, rate_mps: float) -> DeploymentScheme:
    """Build the scheme called ``name`` with nominal rate ``rate_mps`` (m/s).

    Raises
    ------
    ValueError
        For an unknown name or a non-positive rate (``none`` ignores the rate).
    """
    try:
        cls = SCHEMES[name]
    except KeyError:
        raise ValueError(
            f"deployment.scheme must be one of {sorted(SCHEMES)}, got {name!r}"
        ) from None
    if cls is FullLength:
        return FullLength()
    return cls(rate_mps)


def exponential_rate_for_c_over_n(
    c_over_n: float, mean_motion_rad_s: float, l0_m: float, lmax_m: float
) -> float:
    """Nominal rate ``b`` (m/s) of the exponential scheme whose ``c/n`` is ``c_over_n`` (Eq. 18)."""
    return c_over_n * mean_motion_rad_s * (lmax_m - l0_m) / math.log(lmax_m / l0_m)
