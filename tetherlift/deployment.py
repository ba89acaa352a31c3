"""Deployment schemes: the tether length ``l_t(t)`` and its rate during deployment.

A scheme is a small frozen dataclass (subclass of :class:`DeploymentScheme`) whose fields are
its configuration (``deployment.<field>``) and which splits the deployment into
:class:`Segment` s. On each segment the length follows the scheme's :class:`LengthLaw`, one
formula in the time and a few numbers. The formula is written once, with the functions of an
``ops`` namespace (``ops.exp``, ...), so the SciPy engine evaluates it with NumPy and the fast
engine compiles it symbolically: every scheme runs on every engine. A piecewise profile (two
rates, a rate table) is several segments of one smooth law, so no integrator step straddles a
kink. After the last segment the tether is at ``l_max``.

Register a scheme in :data:`SCHEMES` (``@SCHEMES.add("name")``) or, from another package,
through the ``tetherlift.schemes`` entry-point group.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any, ClassVar, NamedTuple

import numpy as np

from .registry import Registry
from .validation import check_fields, field_specs, param

#: The functions a :class:`LengthLaw` may use, as NumPy provides them.
NUMPY_OPS = SimpleNamespace(exp=np.exp, log=np.log, sqrt=np.sqrt, sin=np.sin, cos=np.cos)


class Span(NamedTuple):
    """What a scheme needs to know of the run: the lengths it deploys between and the mean
    motion ``n`` of the initial orbit (for rates given in units of ``n``)."""

    l0_m: float
    lmax_m: float
    mean_motion_rad_s: float


class Segment(NamedTuple):
    """Deployment follows the scheme's law with ``parameters`` until ``end_s``, s since the
    start of deployment."""

    end_s: float
    parameters: tuple[float, ...]


@dataclass(frozen=True)
class LengthLaw:
    """``l(t)`` in m and ``dl/dt`` in m/s as formulas of ``t`` (s) and parameters ``p``.

    ``length(t_s, p, ops)`` and ``speed(t_s, p, ops)`` use only arithmetic and ``ops``
    functions, so they evaluate on floats, arrays and symbolic expressions alike. ``t_s`` is
    the time since deployment began (not since the segment began). The fast engine compiles
    one integrator per law.
    """

    name: str
    n_parameters: int
    length: Callable[[Any, Sequence[Any], Any], Any]
    speed: Callable[[Any, Sequence[Any], Any], Any]

    def acceleration(self, t_s, p) -> np.ndarray:
        """``d^2 l/dt^2`` in m/s^2 at ``t_s`` (NumPy), by the complex step
        ``Im speed(t + ih) / h``: exact to rounding for the analytic formulas a law is made
        of, so a law states only its length and speed."""
        h = 1e-20
        t = np.asarray(t_s, dtype=float) + 1j * h
        return np.imag(np.asarray(self.speed(t, p, NUMPY_OPS))) / h + 0.0 * t.real


def _linear_length(t_s, p, ops):
    return p[0] + p[1] * t_s


def _linear_speed(t_s, p, ops):
    return p[1]


def _exponential_length(t_s, p, ops):
    return p[0] * ops.exp(p[1] * t_s)


def _exponential_speed(t_s, p, ops):
    return p[1] * p[0] * ops.exp(p[1] * t_s)


def _smoothstep_length(t_s, p, ops):
    u = p[2] * t_s
    return p[0] + p[1] * (u * u * (3.0 - 2.0 * u))


def _smoothstep_speed(t_s, p, ops):
    u = p[2] * t_s
    return p[1] * p[2] * 6.0 * u * (1.0 - u)


#: ``l = p0 + p1 t``.
LINEAR = LengthLaw("linear", 2, _linear_length, _linear_speed)
#: ``l = p0 exp(p1 t)``.
EXPONENTIAL = LengthLaw("exponential", 2, _exponential_length, _exponential_speed)
#: ``l = p0 + p1 (3u^2 - 2u^3)``, ``u = p2 t``.
SMOOTHSTEP = LengthLaw("smoothstep", 3, _smoothstep_length, _smoothstep_speed)


@dataclass(frozen=True)
class DeploymentScheme:
    """Base class of the schemes: subclasses set ``law`` and define :meth:`segments`.

    The fields of a subclass are its configuration, checked on construction (declare them
    with :func:`tetherlift.validation.param` to give bounds).
    """

    section: ClassVar[str] = "deployment"
    name: ClassVar[str]
    law: ClassVar[LengthLaw]

    def __post_init__(self) -> None:
        check_fields(self, self.section)

    def segments(self, span: Span) -> list[Segment]:
        """The deployment's segments, in time order (none: no deployment)."""
        raise NotImplementedError

    def duration_s(self, span: Span) -> float:
        """Deployment time ``T``, s; the tether is at ``l_max`` from then on."""
        segments = self.segments(span)
        return float(segments[-1].end_s) if segments else 0.0

    def length_m(self, t_s, span: Span):
        """Deployed length at ``t_s`` (s; float or array), m."""
        return self._evaluate(t_s, span, self.law.length, span.lmax_m)

    def speed_mps(self, t_s, span: Span):
        """Deployment speed ``dl/dt`` at ``t_s``, m/s (0 after deployment)."""
        return self._evaluate(t_s, span, self.law.speed, 0.0)

    def acceleration_mps2(self, t_s, span: Span):
        """``d^2 l/dt^2`` at ``t_s``, m/s^2 (0 after deployment; at a switch, the earlier
        segment's value)."""
        return self._evaluate(t_s, span, lambda t, p, ops: self.law.acceleration(t, p), 0.0)

    def derived(self, span: Span) -> dict[str, float]:
        """Scheme-specific numbers worth a column of the metrics table (e.g. ``c/n``)."""
        return {}

    def _evaluate(self, t_s, span: Span, formula, after: float):
        t = np.asarray(t_s, dtype=float)
        out = np.full(t.shape, after, dtype=float)
        start = -math.inf
        for end, parameters in self.segments(span):
            inside = (t >= start) & (t <= end) if start == -math.inf else (t > start) & (t <= end)
            if inside.any():
                out[inside] = formula(t[inside], parameters, NUMPY_OPS)
            start = end
        return out[()] if out.ndim == 0 else out


#: Schemes by configuration name; third-party ones join through ``tetherlift.schemes``.
SCHEMES: Registry[type[DeploymentScheme]] = Registry("deployment scheme", "tetherlift.schemes")


def _rate(doc: str) -> Any:
    return param(gt=0, doc=doc)


@SCHEMES.add("uniform")
@dataclass(frozen=True)
class Uniform(DeploymentScheme):
    """Uniform deployment, Eq. (16): ``l_t = l_t0 + b t`` with ``b = rate_mps`` (m/s)."""

    name: ClassVar[str] = "uniform"
    law: ClassVar[LengthLaw] = LINEAR
    rate_mps: float = _rate("b, the deployment speed")

    def segments(self, span: Span) -> list[Segment]:
        return [Segment((span.lmax_m - span.l0_m) / self.rate_mps, (span.l0_m, self.rate_mps))]


@SCHEMES.add("exponential")
@dataclass(frozen=True)
class Exponential(DeploymentScheme):
    """Exponential deployment, Eqs. (17)-(18): ``l_t = l_t0 exp(c t)``.

    Give exactly one of ``rate_mps``, the uniform rate ``b`` with the same deployment time
    (Eq. 18: ``c = b ln(l_max/l_t0) / (l_max - l_t0)``), or ``c_over_n``, the growth rate in
    units of the mean motion. A steady pitch exists only for ``c/n <= 0.75``.
    """

    name: ClassVar[str] = "exponential"
    law: ClassVar[LengthLaw] = EXPONENTIAL
    rate_mps: float | None = param(None, gt=0, doc="b of Eq. (18): same deployment time")
    c_over_n: float | None = param(None, gt=0, doc="c/n, the growth rate in units of n")

    def __post_init__(self) -> None:
        super().__post_init__()
        if (self.rate_mps is None) == (self.c_over_n is None):
            raise ValueError(
                "deployment: the exponential scheme takes exactly one of rate_mps, c_over_n; "
                f"got rate_mps={self.rate_mps!r}, c_over_n={self.c_over_n!r}"
            )

    def growth_rate_per_s(self, span: Span) -> float:
        """``c``, 1/s (Eq. 18)."""
        if self.c_over_n is not None:
            return self.c_over_n * span.mean_motion_rad_s
        return self.rate_mps * math.log(span.lmax_m / span.l0_m) / (span.lmax_m - span.l0_m)

    def segments(self, span: Span) -> list[Segment]:
        c = self.growth_rate_per_s(span)
        if self.rate_mps is not None:
            end = (span.lmax_m - span.l0_m) / self.rate_mps
        else:
            end = math.log(span.lmax_m / span.l0_m) / c
        return [Segment(end, (span.l0_m, c))]

    def derived(self, span: Span) -> dict[str, float]:
        return {"c_over_n": self.growth_rate_per_s(span) / span.mean_motion_rad_s}


@SCHEMES.add("smooth")
@dataclass(frozen=True)
class SmoothStart(DeploymentScheme):
    """Smooth-step deployment: ``l_t = l_t0 + (l_max - l_t0)(3u^2 - 2u^3)``, ``u = t/T``.

    Starts and stops at zero speed (no jerk on the reel), with the deployment time ``T`` of the
    uniform scheme of nominal rate ``rate_mps``; the peak speed is ``1.5 rate_mps`` at ``u = 1/2``.
    """

    name: ClassVar[str] = "smooth"
    law: ClassVar[LengthLaw] = SMOOTHSTEP
    rate_mps: float = _rate("nominal rate: T = (l_max - l_t0) / rate_mps")

    def segments(self, span: Span) -> list[Segment]:
        duration = (span.lmax_m - span.l0_m) / self.rate_mps
        return [Segment(duration, (span.l0_m, span.lmax_m - span.l0_m, 1.0 / duration))]


@SCHEMES.add("none")
@dataclass(frozen=True)
class FullLength(DeploymentScheme):
    """No deployment (``deployment.scheme=none``): the tether is at ``l_max`` from the start.

    Used for the libration studies of Fig. 6, where the initial attitude sets the swing.
    """

    name: ClassVar[str] = "none"
    law: ClassVar[LengthLaw] = LINEAR

    def segments(self, span: Span) -> list[Segment]:
        return []


def make_scheme(name: str, /, **fields: Any) -> DeploymentScheme:
    """The scheme registered as ``name`` with the given fields (``make_scheme("uniform",
    rate_mps=5.0)``).

    Raises
    ------
    ValueError
        For an unknown name, a field the scheme does not have, or a bad value.
    """
    if name not in SCHEMES:
        raise ValueError(f"deployment.scheme: {SCHEMES.unknown(name)}")
    cls = SCHEMES[name]
    known = field_specs(cls)
    for key in fields:
        if key not in known:
            listed = ", ".join(known) or "none"
            raise ValueError(
                f"deployment.{key} is not a field of the {name!r} scheme (its fields: {listed})"
            )
    return cls(**fields)
