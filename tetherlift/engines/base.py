"""The engine interface, and what every engine computes the same way.

An engine integrates Eq. (2) for one run in two phases, deployment (segment by segment of the
scheme) and the wait at full length until the release, and returns a
:class:`tetherlift.result.RunResult`. It is one class with a ``name``, an ``options_type``
(a frozen dataclass: the engine's own numerical options, the ``integrator.*`` keys) and
``simulate``; register it in :data:`tetherlift.engines.ENGINES`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

import numpy as np

from ..deployment import DeploymentScheme, Span
from ..params import InitialAttitude, InitialOrbit, TetherSystem
from ..release import SimulatedRelease, initial_state
from ..result import RunResult


class EngineOptions(Protocol):
    section: ClassVar[str]  # "integrator"
    engine: ClassVar[str]  # the engine's registry name


class Engine(Protocol):
    """One way of integrating a run."""

    name: str
    options_type: type

    def version(self) -> str:
        """The engine and its library's version, e.g. ``heyoka 7.13.2`` (part of run ids)."""
        ...

    def simulate(
        self,
        system: TetherSystem,
        orbit: InitialOrbit,
        attitude: InitialAttitude,
        scheme: DeploymentScheme,
        release: SimulatedRelease,
        options: Any,
        sample_dt_s: float | None = None,
    ) -> RunResult: ...


@dataclass(frozen=True)
class Setup:
    """A run in the engines' dimensionless terms (time ``tau = n t``, lengths in ``a``)."""

    span: Span
    a_km: float
    n: float  #: mean motion of the initial orbit, rad/s
    segments: list[tuple[float, tuple[float, ...]]]  #: (tau at the segment's end, parameters)
    tau_dep: float  #: end of deployment
    tau_stop: float  #: end of the wait
    y0: np.ndarray

    @property
    def t_dep_s(self) -> float:
        return self.tau_dep / self.n


def prepare(
    system: TetherSystem,
    orbit: InitialOrbit,
    attitude: InitialAttitude,
    scheme: DeploymentScheme,
    release: SimulatedRelease,
    sample_dt_s: float | None,
) -> Setup:
    """Check the sampling step and put the run in dimensionless form."""
    if sample_dt_s is not None and not sample_dt_s > 0:
        raise ValueError(f"outputs.sample_dt_s must be > 0, got {sample_dt_s!r}")
    n = orbit.mean_motion_rad_s
    span = Span(system.initial_length_m, system.max_length_m, n)
    segments = [(n * end_s, tuple(p)) for end_s, p in scheme.segments(span)]
    tau_dep = segments[-1][0] if segments else 0.0
    return Setup(
        span=span,
        a_km=orbit.semimajor_axis_km,
        n=n,
        segments=segments,
        tau_dep=tau_dep,
        tau_stop=tau_dep + 2.0 * math.pi * release.max_wait_orbits,
        y0=initial_state(orbit, attitude),
    )


def non_finite(phase: str, tau: float, n: float) -> str:
    """The ``status_reason`` of a run whose state overflowed: a numerical failure, never a
    libration verdict."""
    when = f" near t = {tau / n:.6g} s" if math.isfinite(tau) else ""
    return (
        f"{phase}: the state became non-finite{when} "
        "(overflow: check the masses, lengths and initial rates)"
    )
