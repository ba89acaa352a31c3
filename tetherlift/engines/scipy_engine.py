"""The reference engine: Eq. (2) with SciPy ``solve_ivp`` (DOP853 by default).

Phase 1 integrates each deployment segment with the scheme's length law; phase 2 holds the
tether at ``l_max`` until the release, located by ``solve_ivp``'s root finding on the dense
output of ``sin alpha`` (a terminal event rising through zero, a non-terminal one falling).
Slow, and independent of the fast engine's compiled code: the agreement
tests hold the two together.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np

from ..deployment import NUMPY_OPS, DeploymentScheme, LengthLaw
from ..dynamics import mass_ratios, orbiter_and_inertia_ratios, state_derivative
from ..params import InitialAttitude, InitialOrbit, TetherSystem
from ..release import (
    RELEASE,
    UPRIGHT_BACKWARD,
    SimulatedRelease,
    crossing,
    no_release_reason,
    release_metrics,
    released_at_deployment_end,
)
from ..result import FAILED, NO_RELEASE, RELEASED, RunResult, sample_times_s, tension_metrics
from ..result import trajectory_from_states as _trajectory
from ..tension import Piece, fixed_kinematics, instant_piece, law_kinematics, run_tension
from ..validation import check_fields, param
from .base import (
    STEPS_BETWEEN_CHECKS,
    OutOfWallTime,
    Setup,
    non_finite,
    out_of_time,
    prepare,
)

METHODS = ("DOP853", "RK45", "RK23", "Radau", "BDF", "LSODA")
#: The largest ``integrator.max_rhs_evaluations``: it bounds a run's memory (the dense output).
MAX_RHS_EVALUATIONS = 5_000_000


@dataclass(frozen=True)
class ScipyOptions:
    """Options of the reference engine (``integrator=reference``).

    Tolerances apply to the dimensionless state (of order one). Outside the bounds a result
    would not mean much: at ``rtol = 1e-6`` the apogee gain is within 0.1 m of the converged
    value (measured at 1 and 15 m/s), while ``rtol = 0.5`` returns a plausible but wrong
    orbit (815.6 km instead of 690.3 km).

    SciPy keeps a run's whole dense output (the tension is found on it): about 120 bytes a
    right-hand-side call (DOP853; measured at 0.45 and 1.0 million calls), so the budget
    bounds a run's memory too, at most :data:`MAX_RHS_EVALUATIONS` (about 0.6 GB).
    """

    section: ClassVar[str] = "integrator"
    engine: ClassVar[str] = "scipy"
    method: Literal["DOP853", "RK45", "RK23", "Radau", "BDF", "LSODA"] = param(
        "DOP853", choices=METHODS, doc="solve_ivp method"
    )
    rtol: float = param(1e-10, ge=1e-14, le=1e-6, doc="relative tolerance")
    atol: float = param(1e-12, ge=1e-16, le=1e-6, doc="absolute tolerance")
    max_rhs_evaluations: int = param(
        5_000_000,
        ge=1,
        le=MAX_RHS_EVALUATIONS,
        doc="budget of right-hand-side calls (and of memory); beyond it: failed",
    )

    def __post_init__(self) -> None:
        check_fields(self, self.section)


class EvaluationBudgetExceeded(RuntimeError):
    """The run needed more right-hand-side evaluations than its budget."""


class NonFiniteState(ArithmeticError):
    """The state or its derivative overflowed."""

    def __init__(self, tau: float) -> None:
        super().__init__(tau)
        self.tau = tau


class _Counter:
    """Right-hand-side calls, against a budget (and, now and then, the wall clock)."""

    def __init__(self, budget: int) -> None:
        self.budget, self.calls = budget, 0
        self.started = time.monotonic()

    def spend(self) -> None:
        self.calls += 1
        if self.calls > self.budget:
            raise EvaluationBudgetExceeded(
                f"more than integrator.max_rhs_evaluations={self.budget} "
                "right-hand-side evaluations"
            )
        if self.calls % STEPS_BETWEEN_CHECKS == 0:
            late = out_of_time(self.started)
            if late:
                raise OutOfWallTime(late)


def deployment_rhs(system: TetherSystem, orbit: InitialOrbit, law: LengthLaw, parameters):
    """Eq. (2) as ``f(tau, y)`` on one deployment segment of a scheme with ``law``."""
    a_m = orbit.semimajor_axis_km * 1e3
    n = orbit.mean_motion_rad_s
    m = system.total_mass_kg
    rho = system.tether_mass_kg / system.max_length_m
    mu2 = system.payload_mass_kg / m
    length, speed = law.length, law.speed

    def rhs(tau, y):
        t = tau / n
        ell = float(length(t, parameters, NUMPY_OPS))
        mu_t = rho * ell / m
        mu1, mubar = orbiter_and_inertia_ratios(mu2, mu_t)
        log_rate = float(speed(t, parameters, NUMPY_OPS)) / (n * ell)
        return state_derivative(y, ell / a_m, log_rate, mu1, mu2, mu_t, mubar)

    return rhs


def fixed_length_rhs(system: TetherSystem, orbit: InitialOrbit):
    """Eq. (2) as ``f(tau, y)`` with the tether held at ``l_max``."""
    mu1, mu2, mu_t, mubar = (float(v) for v in mass_ratios(system.max_length_m, system))
    ratio = system.max_length_m / (orbit.semimajor_axis_km * 1e3)

    def rhs(tau, y):
        return state_derivative(y, ratio, 0.0, mu1, mu2, mu_t, mubar)

    return rhs


def _counted(rhs, counter: _Counter):
    """``rhs`` with its calls counted, refusing a non-finite state or derivative (an overflow:
    the step size would shrink until the budget ran out, and a NaN would pass for physics)."""
    isfinite = math.isfinite

    def counted(tau, y):
        counter.spend()
        dy = rhs(tau, y)
        if not isfinite(sum(dy)):
            raise NonFiniteState(tau)
        return dy

    return counted


def _sin_alpha_event(restart_tau: float | None, direction: float, terminal: bool):
    """Zero of ``sin alpha``. A segment restarted at a root ignores that root at its start."""

    def event(tau, y):
        if tau == restart_tau:
            return direction  # just past the previous root, on the side it moved to
        return math.sin(y[4])

    event.direction = direction
    event.terminal = terminal
    return event


class ScipyEngine:
    """The reference engine (``integrator.engine=scipy``)."""

    name = "scipy"
    model = "rigid"
    options_type = ScipyOptions

    def version(self) -> str:
        from importlib.metadata import version

        return f"scipy {version('scipy')}"

    def simulate(
        self,
        system: TetherSystem,
        orbit: InitialOrbit,
        attitude: InitialAttitude,
        scheme: DeploymentScheme,
        release: SimulatedRelease,
        options: ScipyOptions,
        sample_dt_s: float | None = None,
    ) -> RunResult:
        from scipy.integrate import solve_ivp  # here: slow to import, and only this engine uses it

        s = prepare(system, orbit, attitude, scheme, release, sample_dt_s)
        dense = sample_dt_s is not None
        ivp = {
            "method": options.method,
            "rtol": options.rtol,
            "atol": options.atol,
            "dense_output": True,  # the tension is read from it, and the samples
        }
        pieces: list = []  # (tau_start, tau_end, dense solution) for sampling
        stretches: list[Piece] = []  # the same, with the length's kinematics, for the tension
        counter = _Counter(options.max_rhs_evaluations)
        errors = (ArithmeticError, ValueError, EvaluationBudgetExceeded)

        def finish(status, reason="", tau_release=None, **values):
            traj = None
            if dense and pieces:
                traj = _sample(pieces, scheme, s, sample_dt_s, tau_release, system, orbit)
            if status != FAILED:
                if not stretches:  # released at the start: the initial state alone
                    stretches.append(instant_piece(s.y0, scheme, s.span))
                tension = run_tension(stretches, system, orbit, margin_from_s=s.margin_from_s)
                values.update(tension_metrics(tension, status, reason))
                reason = values.pop("status_reason")
            return RunResult(
                status=status,
                status_reason=reason,
                deployment_end_s=s.t_dep_s,
                trajectory=traj,
                rhs_evaluations=counter.calls,
                engine=self.name,
                **values,
            )

        # Phase 1: deployment, segment by segment.
        y, tau0 = s.y0, 0.0
        for tau_end, parameters in s.segments:
            rhs = _counted(deployment_rhs(system, orbit, scheme.law, parameters), counter)
            try:
                with np.errstate(all="ignore"):
                    sol = solve_ivp(rhs, (tau0, tau_end), y, **ivp)
            except OutOfWallTime as late:
                raise OutOfWallTime(f"deployment: {late}") from None
            except NonFiniteState as exc:
                return finish(FAILED, non_finite("deployment", exc.tau, s.n))
            except errors as exc:
                return finish(FAILED, f"deployment: {type(exc).__name__}: {exc}")
            if not np.all(np.isfinite(sol.y[:, -1])):
                return finish(FAILED, non_finite("deployment", float(sol.t[-1]), s.n))
            if sol.status != 0:
                return finish(FAILED, f"deployment: {sol.message}")
            pieces.append((tau0, tau_end, sol.sol))
            stretches.append(Piece(sol.t, sol.sol, law_kinematics(scheme.law, parameters)))
            y, tau0 = sol.y[:, -1], tau_end

        if released_at_deployment_end(y):
            values = release_metrics(y, s.t_dep_s, system, orbit)
            return finish(RELEASED, tau_release=s.tau_dep, **values)

        # Phase 2: fixed length until the release or the time-out.
        rhs = _counted(fixed_length_rhs(system, orbit), counter)
        tau_start, restart = s.tau_dep, None
        inverted_backward = 0  # backward swings through the inverted vertical (payload below)
        upright_backward = 0  # backward crossings of the upright vertical
        while True:
            events = [
                _sin_alpha_event(restart, 1.0, True),
                _sin_alpha_event(restart, -1.0, False),
            ]
            try:
                with np.errstate(all="ignore"):
                    sol = solve_ivp(rhs, (tau_start, s.tau_stop), y, events=events, **ivp)
            except OutOfWallTime as late:
                raise OutOfWallTime(f"post-deployment: {late}") from None
            except NonFiniteState as exc:
                return finish(FAILED, non_finite("post-deployment", exc.tau, s.n))
            except errors as exc:
                return finish(FAILED, f"post-deployment: {type(exc).__name__}: {exc}")
            pieces.append((tau_start, float(sol.t[-1]), sol.sol))
            if sol.t[-1] > sol.t[0]:
                stretches.append(Piece(sol.t, sol.sol, fixed_kinematics(system.max_length_m)))
            upright_backward += sum(
                1 for ye in sol.y_events[1] if crossing(ye[4], rising=False) == UPRIGHT_BACKWARD
            )
            if not np.all(np.isfinite(sol.y[:, -1])):
                return finish(FAILED, non_finite("post-deployment", float(sol.t[-1]), s.n))
            if sol.status == -1:
                return finish(FAILED, f"post-deployment: {sol.message}")
            if sol.status == 0:
                reason = no_release_reason(inverted_backward, upright_backward, y[4])
                return finish(NO_RELEASE, reason)
            tau_e = float(sol.t_events[0][0])
            y_e = sol.y_events[0][0]
            if crossing(y_e[4], rising=True) == RELEASE:
                values = release_metrics(y_e, tau_e / s.n, system, orbit)
                return finish(RELEASED, tau_release=tau_e, **values)
            # sin(alpha) rising through zero with cos(alpha) < 0: a backward swing through the
            # inverted vertical. Not a release; carry on from there.
            inverted_backward += 1
            tau_start, restart, y = tau_e, tau_e, y_e


def _sample(pieces, scheme: DeploymentScheme, s: Setup, dt_s: float, tau_release, system, orbit):
    tau_end = pieces[-1][1] if tau_release is None else tau_release
    t = sample_times_s(dt_s, s.t_dep_s, tau_end / s.n)
    # (tau_end / n) * n can round past tau_end, outside every piece: the last sample would be
    # extrapolated from the first piece below.
    tau = np.minimum(t * s.n, tau_end)
    y = np.empty((8, t.size))
    filled = np.zeros(t.size, dtype=bool)
    for lo, hi, interp in pieces:
        sel = (tau >= lo) & (tau <= hi) & ~filled
        if sel.any():
            y[:, sel] = interp(tau[sel])
            filled |= sel
    if not filled.all():  # the none scheme has no deployment piece: t = 0 is in the first
        y[:, ~filled] = pieces[0][2](tau[~filled])
    return _trajectory(t, y, scheme, s.span, s.a_km, system, orbit)


def equations_of_motion(system: TetherSystem, orbit: InitialOrbit):
    """Eq. (2) at fixed length ``l_max`` as ``f(tau, y)`` for ``solve_ivp`` (dimensionless)."""
    return fixed_length_rhs(system, orbit)
