"""A deployment law with a design space: the speed given at four instants, joined smoothly.

``deployment.scheme=profile``: the deployment speed is given at the start, at one and two
thirds of the deployment time and at its end (``rate_0_mps`` ... ``rate_3_mps``) and joined by
the monotone cubic Hermite interpolant (Fritsch-Carlson slopes): the speed and its rate of
change are continuous, and the speed never leaves the range of the knots, so ``0 < dl/dt <=
max_rate_mps`` throughout. The deployment time follows from the length to deploy,
``T = (l_max - l_t0) / mean speed``. All four knots equal is the uniform scheme (Eq. 16).

Each third is a segment of one law, :data:`CUBIC_RATE` (a cubic speed, a quartic length, in
the time since the segment began), which the fast engine compiles once.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import ClassVar

from .deployment import SCHEMES, DeploymentScheme, LengthLaw, Segment, Span
from .validation import param


def _cubic_rate_length(t_s, p, ops):
    tau = t_s - p[0]
    return p[1] + tau * (p[2] + tau * (0.5 * p[3] + tau * (p[4] / 3.0 + tau * (0.25 * p[5]))))


def _cubic_rate_speed(t_s, p, ops):
    tau = t_s - p[0]
    return p[2] + tau * (p[3] + tau * (p[4] + tau * p[5]))


#: ``dl/dt = p2 + p3 s + p4 s^2 + p5 s^3``, ``l = p1 + integral``, ``s = t - p0``.
CUBIC_RATE = LengthLaw("cubic-rate", 6, _cubic_rate_length, _cubic_rate_speed)

KNOTS = 4


def monotone_slopes(values: list[float], spacing: float) -> list[float]:
    """Fritsch-Carlson slopes of the monotone cubic Hermite interpolant of ``values`` at
    equally spaced knots: zero at a local extremum, the harmonic mean of the neighbouring
    secants elsewhere, the one-sided secant at the ends (no overshoot)."""
    secants = [(b - a) / spacing for a, b in itertools.pairwise(values)]
    slopes = [secants[0]]
    for left, right in itertools.pairwise(secants):
        slopes.append(0.0 if left * right <= 0.0 else 2.0 * left * right / (left + right))
    return [*slopes, secants[-1]]


@SCHEMES.add("profile")
@dataclass(frozen=True)
class RateProfile(DeploymentScheme):
    """Deployment speed at four equally spaced instants of the deployment, joined smoothly
    (module docstring); bounded by ``max_rate_mps``."""

    name: ClassVar[str] = "profile"
    law: ClassVar[LengthLaw] = CUBIC_RATE
    rate_0_mps: float = param(gt=0, doc="speed at the start of deployment, m/s")
    rate_1_mps: float = param(gt=0, doc="speed at one third of the deployment time, m/s")
    rate_2_mps: float = param(gt=0, doc="speed at two thirds of the deployment time, m/s")
    rate_3_mps: float = param(gt=0, doc="speed at the end of deployment, m/s")
    max_rate_mps: float = param(60.0, gt=0, doc="the reel's limit: no knot may exceed it, m/s")

    def __post_init__(self) -> None:
        super().__post_init__()
        for i, rate in enumerate(self.rates_mps):
            if rate > self.max_rate_mps:
                raise ValueError(
                    f"deployment.rate_{i}_mps={rate!r} exceeds deployment.max_rate_mps="
                    f"{self.max_rate_mps!r}"
                )

    @property
    def rates_mps(self) -> tuple[float, ...]:
        return (self.rate_0_mps, self.rate_1_mps, self.rate_2_mps, self.rate_3_mps)

    def mean_rate_mps(self) -> float:
        """The speed's mean over the deployment time (exact integral of the interpolant)."""
        v = list(self.rates_mps)
        h = 1.0 / (KNOTS - 1)
        m = monotone_slopes(v, h)  # per unit of the time fraction
        return sum(
            h * (v[i] + v[i + 1]) / 2 + h * h * (m[i] - m[i + 1]) / 12 for i in range(KNOTS - 1)
        )

    def segments(self, span: Span) -> list[Segment]:
        duration = (span.lmax_m - span.l0_m) / self.mean_rate_mps()
        step = duration / (KNOTS - 1)
        v = list(self.rates_mps)
        slopes = [s / duration for s in monotone_slopes(v, 1.0 / (KNOTS - 1))]  # m/s^2
        out, start, length = [], 0.0, span.l0_m
        for i in range(KNOTS - 1):
            secant = (v[i + 1] - v[i]) / step
            c2 = (3.0 * secant - 2.0 * slopes[i] - slopes[i + 1]) / step
            c3 = (slopes[i] + slopes[i + 1] - 2.0 * secant) / step**2
            parameters = (start, length, v[i], slopes[i], c2, c3)
            out.append(Segment(start + step, parameters))
            length = _cubic_rate_length(start + step, parameters, None)
            start += step
        return out

    def derived(self, span: Span) -> dict[str, float]:
        return {"peak_rate_mps": max(self.rates_mps)}
