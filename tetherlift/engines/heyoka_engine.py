"""The fast engine: Eq. (2) compiled into Taylor integrators (heyoka, via LLVM).

Same physics, phases and release rule as the reference engine
(:mod:`tetherlift.engines.scipy_engine`), many times faster. The compiled system is
:func:`tetherlift.dynamics.state_derivative` itself, evaluated on heyoka's symbolic variables,
with the scheme's :class:`tetherlift.deployment.LengthLaw` as the length: Eq. (2) and every
length law are written once.

- one integrator per length law for deployment (the law's numbers, the mean motion, the
  orbit's size and the mass ratios are runtime parameters, so one compiled integrator serves
  every run and every segment of that law), and one for the fixed-length wait;
- the wait's crossings of the local vertical are a non-terminal event on ``sin alpha``; after
  each step they are examined on the step's dense output (:class:`Wait`): the first upward
  one with ``cos alpha > 0`` is the release, the others feed the no-release classification.
  No step is cut at a crossing, so the batched engine, which cannot stop one lane alone,
  takes exactly the same steps;
- compiled code is kept in heyoka's own LLVM disk cache, keyed by the code itself, in a
  private per-user directory (:func:`tetherlift.engines.heyoka_cache.cache_dir`): a new
  worker process loads an integrator instead of compiling it, and an edit to the physics
  can never load a stale one.
"""

from __future__ import annotations

from dataclasses import dataclass
from time import monotonic
from types import SimpleNamespace
from typing import ClassVar, TypeVar

import numpy as np

from ..deployment import DeploymentScheme, LengthLaw
from ..dynamics import orbiter_and_inertia_ratios, state_derivative
from ..params import InitialAttitude, InitialOrbit, TetherSystem
from ..release import (
    INVERTED_BACKWARD,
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
from ..validation import check_fields, param
from .base import STEPS_BETWEEN_CHECKS, OutOfWallTime, non_finite, out_of_time, prepare
from .heyoka_cache import compiled
from .heyoka_tension import COMPILED_TENSION
from .taylor_tension import TaylorPieces

T = TypeVar("T")


@dataclass(frozen=True)
class HeyokaOptions:
    """Options of the fast engine (``integrator=fast``).

    ``tol`` is the Taylor integrator's tolerance (relative and absolute, on the dimensionless
    state); 1e-12 agrees with the reference engine at ``rtol = 1e-13`` to about 1e-12, and the
    loosest allowed, 1e-6, is within 10 m on the apogee gain (measured at 1 and 15 m/s).
    ``max_steps`` bounds a run's time, not its memory: the record of its steps the tension is found
    on is evaluated chunk by chunk (:data:`tetherlift.engines.taylor_tension.STEPS_PER_CHUNK`).
    """

    section: ClassVar[str] = "integrator"
    engine: ClassVar[str] = "heyoka"
    tol: float = param(1e-12, ge=1e-16, le=1e-6, doc="Taylor tolerance")
    max_steps: int = param(
        5_000_000, ge=1, le=10**10, doc="budget of Taylor steps per run; beyond it: failed"
    )

    def __post_init__(self) -> None:
        check_fields(self, self.section)


_INTEGRATORS: dict[tuple, object] = {}  # this process's compiled integrators


class Crossings:
    """Non-terminal event callback: every zero of ``sin alpha``, as ``(lane, tau, direction)``
    (``lane`` 0 for the scalar integrator). Examined after each step by :class:`Wait`."""

    def __init__(self) -> None:
        self.events: list[tuple[int, float, int]] = []

    def __call__(self, ta, tau, direction, lane=0) -> None:
        self.events.append((lane, tau, direction))


class Wait:
    """One run's wait at full length: the crossings it has made, and its release.

    Both heyoka engines step the wait naturally (no step is cut at a crossing) and examine the
    crossings a step found on its dense output, so a run takes the same steps whether it runs
    alone or in a lane beside others.
    """

    __slots__ = ("inverted_backward", "release_state", "release_tau", "upright_backward")

    def __init__(self) -> None:
        self.inverted_backward = self.upright_backward = 0
        self.release_tau: float | None = None
        self.release_state: np.ndarray | None = None

    def examine(self, found: list[tuple[float, int]], state_at) -> bool:
        """Take the crossings ``(tau, direction)`` of one step, in time order; ``state_at(tau)``
        gives the state there. True at the release (the later crossings do not count)."""
        for tau, direction in sorted(found):
            y = state_at(tau)
            kind = crossing(y[4], rising=direction > 0)
            if kind == RELEASE:
                self.release_tau, self.release_state = tau, np.array(y)
                return True
            if kind == INVERTED_BACKWARD:
                self.inverted_backward += 1
            elif kind == UPRIGHT_BACKWARD:
                self.upright_backward += 1
        return False

    def reason(self, alpha_dep_rad: float) -> str:
        return no_release_reason(self.inverted_backward, self.upright_backward, alpha_dep_rad)


def _dense(ta, tau: float) -> np.ndarray:
    """The state at ``tau`` inside the last step (dense output: its Taylor polynomials)."""
    return np.array(ta.update_d_output(tau))


def _state_variables():
    import heyoka as hy

    return hy.make_vars("R", "dR", "th", "dth", "al", "dal", "ga", "dga")


def _deployment_system(law: LengthLaw):
    """Eq. (2) with the length following ``law``: (system, number of parameters).

    Parameters: ``law.n_parameters`` numbers of the law, then ``1/n`` (s), ``1/a`` (1/m),
    ``rho/m`` (1/m) and ``mu2``. Time is ``tau``; the law takes seconds.
    """
    import heyoka as hy

    state = _state_variables()
    k = law.n_parameters
    p = [hy.par[i] for i in range(k + 4)]
    inv_n, inv_a, rho_over_m, mu2 = p[k:]
    ops = SimpleNamespace(exp=hy.exp, log=hy.log, sqrt=hy.sqrt, sin=hy.sin, cos=hy.cos)
    t_s = hy.time * inv_n
    ell_m = law.length(t_s, p[:k], ops)
    speed = law.speed(t_s, p[:k], ops)
    mu_t = rho_over_m * ell_m
    mu1, mubar = orbiter_and_inertia_ratios(mu2, mu_t)
    rates = state_derivative(
        state, ell_m * inv_a, speed * inv_n / ell_m, mu1, mu2, mu_t, mubar, sin=hy.sin, cos=hy.cos
    )
    return list(zip(state, rates, strict=True)), k + 4


def _fixed_length_system():
    """Eq. (2) at fixed length. Parameters: ``l_max/a``, ``mu_t``, ``mu2``."""
    import heyoka as hy

    state = _state_variables()
    ratio, mu_t, mu2 = (hy.par[i] for i in range(3))
    mu1, mubar = orbiter_and_inertia_ratios(mu2, mu_t)
    rates = state_derivative(state, ratio, 0.0, mu1, mu2, mu_t, mubar, sin=hy.sin, cos=hy.cos)
    return list(zip(state, rates, strict=True)), 3


def integrator(law: LengthLaw | None, tol: float):
    """The compiled integrator of deployment with ``law`` (``None``: the fixed-length wait,
    with the crossings of ``sin alpha``), from this process, heyoka's disk cache, or compiled
    (compiling is the slowest of the three by far)."""
    key = (law, tol)
    if key in _INTEGRATORS:
        return _INTEGRATORS[key]
    import heyoka as hy

    if law is None:
        system, n_pars = _fixed_length_system()
        alpha = system[4][0]
        ta = compiled(
            lambda: hy.taylor_adaptive(
                system,
                [1.0] * 8,
                tol=tol,
                pars=[0.0] * n_pars,
                nt_events=[hy.nt_event(hy.sin(alpha), callback=Crossings())],
            )
        )
    else:
        system, n_pars = _deployment_system(law)
        ta = compiled(lambda: hy.taylor_adaptive(system, [1.0] * 8, tol=tol, pars=[0.0] * n_pars))
    _INTEGRATORS[key] = ta
    return ta


class HeyokaEngine:
    """The fast engine (``integrator.engine=heyoka``)."""

    name = "heyoka"
    model = "rigid"
    options_type = HeyokaOptions

    def version(self) -> str:
        from importlib.metadata import version

        return f"heyoka {version('heyoka')}"

    def simulate(
        self,
        system: TetherSystem,
        orbit: InitialOrbit,
        attitude: InitialAttitude,
        scheme: DeploymentScheme,
        release: SimulatedRelease,
        options: HeyokaOptions,
        sample_dt_s: float | None = None,
    ) -> RunResult:
        import heyoka as hy

        s = prepare(system, orbit, attitude, scheme, release, sample_dt_s)
        a_m = s.a_km * 1e3
        m = system.total_mass_kg
        mu2 = system.payload_mass_kg / m
        rho_over_m = system.tether_mass_kg / system.max_length_m / m
        dense = sample_dt_s is not None
        samples = [np.concatenate([[0.0], s.y0])[None, :]]  # rows: tau, then the state
        if dense:  # the whole grid up front; the integrator fills it as far as it gets
            grid_tau = sample_times_s(sample_dt_s, s.t_dep_s, s.tau_stop / s.n) * s.n
        steps_of = TaylorPieces(COMPILED_TENSION)  # every step, for the tension
        run = steps_of.add_run(system, orbit, s.margin_from_s)
        steps = 0

        started = monotonic()

        def propagate(ta, tau_from, tau_to, law, parameters, after_step=None, wait=None):
            """Step to ``tau_to`` (or until ``after_step`` stops at the release), sampling the
            grid on the way, keeping the dense output for the tension; a look at the wall clock
            every ``STEPS_BETWEEN_CHECKS`` steps."""
            budget = max(options.max_steps - steps, 1)
            piece = steps_of.add_piece(run, law, parameters)

            taken_here = [0]

            def callback(ta) -> bool:
                h = float(ta.last_h)
                steps_of.add_step(piece, float(ta.time) - h, h, ta.tc.copy())
                taken_here[0] += 1
                if dense and taken_here[0] % STEPS_BETWEEN_CHECKS == 0:  # one call: look here
                    late = out_of_time(started)
                    if late:
                        raise OutOfWallTime(late)
                return True if after_step is None else after_step(ta)

            if not dense:
                taken = 0
                while True:
                    chunk = min(budget - taken, STEPS_BETWEEN_CHECKS)
                    out = ta.propagate_until(
                        tau_to, max_steps=chunk, callback=callback, write_tc=True
                    )
                    taken += out[3]
                    if out[0] != hy.taylor_outcome.step_limit or taken >= budget:
                        break
                    late = out_of_time(started)
                    if late:
                        raise OutOfWallTime(late)
                outcome = out[0]
            else:
                inside = grid_tau[(grid_tau > tau_from) & (grid_tau < tau_to)]
                grid = np.concatenate([[tau_from], inside, [tau_to]])
                out = ta.propagate_grid(grid, max_steps=budget, callback=callback)
                rows = np.column_stack([grid[: len(out[-1])], np.asarray(out[-1])])[1:]
                if wait is not None and wait.release_tau is not None:  # the samples up to it
                    rows = rows[rows[:, 0] < wait.release_tau]
                    rows = np.vstack(
                        [rows, np.concatenate([[wait.release_tau], wait.release_state])]
                    )
                samples.append(rows)
                outcome, taken = out[0], out[3]
            released = wait is not None and wait.release_tau is not None
            steps_of.end_piece(piece, wait.release_tau if released else float(ta.time))
            return outcome, taken
            return out[0], out[3]

        def finish(status, reason="", **values):
            traj = None
            if dense:
                table = np.concatenate(samples)
                traj = _trajectory(
                    table[:, 0] / s.n, table[:, 1:].T, scheme, s.span, s.a_km, system, orbit
                )
            if status != FAILED:
                if not steps_of.has_steps(run):  # released at its first instant
                    segment = s.segments[0][1] if s.segments else ()
                    steps_of.add_point(run, scheme.law if s.segments else None, segment, 0.0, s.y0)
                (tension,) = steps_of.tension()
                values.update(tension_metrics(tension, status, reason))
                reason = values.pop("status_reason")
            return RunResult(
                status=status,
                status_reason=reason,
                deployment_end_s=s.t_dep_s,
                trajectory=traj,
                rhs_evaluations=steps,
                engine=self.name,
                **values,
            )

        # Phase 1: deployment, segment by segment of the scheme's law.
        y, tau0 = s.y0, 0.0
        if s.segments:
            ta = integrator(scheme.law, options.tol)
            ta.time = 0.0
            ta.state[:] = y
            tail = [1.0 / s.n, 1.0 / a_m, rho_over_m, mu2]
            for tau_end, parameters in s.segments:
                ta.pars[:] = [*parameters, *tail]
                try:
                    outcome, nsteps = propagate(ta, tau0, tau_end, scheme.law, parameters)
                except OutOfWallTime as late:
                    raise OutOfWallTime(f"deployment: {late}") from None
                steps += nsteps
                if not np.all(np.isfinite(ta.state)):
                    return finish(FAILED, non_finite("deployment", float(ta.time), s.n))
                if outcome == hy.taylor_outcome.step_limit:
                    return finish(FAILED, f"deployment: more than {options.max_steps} steps")
                if outcome != hy.taylor_outcome.time_limit:
                    return finish(FAILED, f"deployment: heyoka stopped with {outcome!r}")
                tau0 = tau_end
            y = np.array(ta.state)
        if released_at_deployment_end(y):
            return finish(RELEASED, **release_metrics(y, s.t_dep_s, system, orbit))

        # Phase 2: fixed length until the release or the time-out.
        tb = integrator(None, options.tol)
        crossings = tb.nt_events[0].callback
        crossings.events.clear()
        wait = Wait()

        def after_step(ta) -> bool:
            """Examine the step's crossings; stop at the release."""
            if not crossings.events:
                return True
            found = [(tau, direction) for _, tau, direction in crossings.events]
            crossings.events.clear()
            return not wait.examine(found, lambda tau: _dense(ta, tau))

        tb.time = s.tau_dep
        tb.state[:] = y
        tb.pars[:] = [system.max_length_m / a_m, rho_over_m * system.max_length_m, mu2]
        tb.reset_cooldowns()
        try:
            outcome, nsteps = propagate(tb, s.tau_dep, s.tau_stop, None, (), after_step, wait)
        except OutOfWallTime as late:
            raise OutOfWallTime(f"post-deployment: {late}") from None
        steps += nsteps
        if wait.release_tau is not None:
            values = release_metrics(wait.release_state, wait.release_tau / s.n, system, orbit)
            return finish(RELEASED, **values)
        if not np.all(np.isfinite(tb.state)):
            return finish(FAILED, non_finite("post-deployment", float(tb.time), s.n))
        if outcome == hy.taylor_outcome.step_limit:
            return finish(FAILED, f"post-deployment: more than {options.max_steps} steps")
        if outcome != hy.taylor_outcome.time_limit:
            return finish(FAILED, f"post-deployment: heyoka stopped with {outcome!r}")
        return finish(NO_RELEASE, wait.reason(y[4]))
