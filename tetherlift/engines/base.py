"""The engine interface, and what every engine computes the same way.

An engine integrates Eq. (2) for one run in two phases, deployment (segment by segment of the
scheme) and the wait at full length until the release, and returns a
:class:`tetherlift.result.RunResult`. It is one class with a ``name``, an ``options_type``
(a frozen dataclass: the engine's own numerical options, the ``integrator.*`` keys) and
``simulate``; register it in :data:`tetherlift.engines.ENGINES`. A run over its wall-clock
budget (:func:`wall_budget`) raises :class:`OutOfWallTime`: that is not a result.
"""

from __future__ import annotations

import contextlib
import contextvars
import math
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

import numpy as np

from ..deployment import DeploymentScheme, Span
from ..params import InitialAttitude, InitialOrbit, TetherSystem
from ..release import SimulatedRelease, initial_state
from ..result import RunResult
from ..tension import margin_from_s


class EngineOptions(Protocol):
    section: ClassVar[str]  # "integrator"
    engine: ClassVar[str]  # the engine's registry name


#: The physics an engine integrates (:attr:`Engine.model`): the rigid, straight tether of
#: Eq. (2), or the elastic, lumped-mass one of docs/flexible.md.
RIGID, FLEXIBLE = "rigid", "flexible"


class Engine(Protocol):
    """One way of integrating a run."""

    name: str
    #: :data:`RIGID` or :data:`FLEXIBLE`: engines of one model must agree on the same run
    #: (the tests of engine agreement run over the rigid ones); the flexible model converges
    #: to the rigid one only as its stiffness and bead count grow.
    model: str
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
    margin_from_s: float  #: the instant the slack margin counts from, s (tension.margin_from_s)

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
        margin_from_s=margin_from_s(scheme, span),
    )


def non_finite(phase: str, tau: float, n: float) -> str:
    """The ``status_reason`` of a run whose state overflowed: a numerical failure, never a
    libration verdict."""
    when = f" near t = {tau / n:.6g} s" if math.isfinite(tau) else ""
    return (
        f"{phase}: the state became non-finite{when} "
        "(overflow: check the masses, lengths and initial rates)"
    )


#: Wall-clock seconds one run may take (None: no limit); set by :func:`wall_budget`. A context
#: variable, not a global: two threads of one process (a Dask worker's) each have their own.
_WALL_BUDGET_S: contextvars.ContextVar[float | None] = contextvars.ContextVar(
    "tetherlift_wall_budget_s", default=None
)
#: Steps an engine takes between two looks at the clock.
STEPS_BETWEEN_CHECKS = 1_000


class OutOfWallTime(RuntimeError):
    """A run went over its wall-clock budget (:func:`wall_budget`).

    How long a run takes depends on the machine, its load and a runner setting, not on the
    run: this is a circumstance, never the run's result. Engines raise it instead of
    returning a failed result, so that no cache can keep it. An engine that integrates many
    runs at once (``simulate_batch``) finishes the others and raises it with ``results``:
    every run's result, ``None`` for those out of time.
    """

    def __init__(self, message: str, results: list | None = None) -> None:
        super().__init__(message)
        self.results = results


@contextlib.contextmanager
def wall_budget(seconds: float | None) -> Iterator[None]:
    """Within, a run that takes longer than ``seconds`` of wall time raises
    :class:`OutOfWallTime` (a runaway, instead of a hang). Engines look at the clock every
    :data:`STEPS_BETWEEN_CHECKS` steps, so the check costs nothing on a normal run."""
    token = _WALL_BUDGET_S.set(seconds)
    try:
        yield
    finally:
        _WALL_BUDGET_S.reset(token)


def out_of_time(started: float) -> str | None:
    """The message of a run started at ``started`` (``time.monotonic()``) that is over its
    wall-clock budget, or None."""
    budget = _WALL_BUDGET_S.get()
    if budget is not None and time.monotonic() - started > budget:
        return f"over the wall-clock budget of {budget:g} s per run (runner.max_run_s)"
    return None
