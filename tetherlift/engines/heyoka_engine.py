"""The fast engine: Eq. (2) compiled into Taylor integrators (heyoka, via LLVM).

Same physics, phases and release rule as the reference engine
(:mod:`tetherlift.engines.scipy_engine`), about fifty times faster. The compiled system is
:func:`tetherlift.dynamics.state_derivative` itself, evaluated on heyoka's symbolic variables,
with the scheme's :class:`tetherlift.deployment.LengthLaw` as the length: Eq. (2) and every
length law are written once.

- one integrator per length law for deployment (the law's numbers, the mean motion, the
  orbit's size and the mass ratios are runtime parameters, so one compiled integrator serves
  every run and every segment of that law), and one for the fixed-length wait;
- the wait's release is a terminal event on ``sin alpha`` (upward) that stops only at
  ``cos alpha > 0``; a non-terminal event on the downward crossings feeds the no-release
  classification;
- compiled code is kept in heyoka's own LLVM disk cache, keyed by the code itself, in a
  private per-user directory (:func:`cache_dir`): a new worker process builds an integrator
  in milliseconds instead of compiling it, and an edit to the physics can never load a
  stale one.
"""

from __future__ import annotations

import math
import os
import stat
import warnings
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import ClassVar

import numpy as np

from ..deployment import DeploymentScheme, LengthLaw
from ..dynamics import orbiter_and_inertia_ratios, state_derivative
from ..params import InitialAttitude, InitialOrbit, TetherSystem
from ..release import (
    SimulatedRelease,
    no_release_reason,
    release_metrics,
    released_at_deployment_end,
)
from ..result import FAILED, NO_RELEASE, RELEASED, RunResult, sample_times_s, tension_metrics
from ..result import trajectory_from_states as _trajectory
from ..tension import Piece, fixed_kinematics, instant_piece, law_kinematics, run_tension
from ..validation import check_fields, param
from .base import non_finite, prepare


@dataclass(frozen=True)
class HeyokaOptions:
    """Options of the fast engine (``integrator=fast``).

    ``tol`` is the Taylor integrator's tolerance (relative and absolute, on the dimensionless
    state); 1e-12 agrees with the reference engine at ``rtol = 1e-13`` to about 1e-12, and
    the loosest allowed, 1e-6, is within 10 m on the apogee gain (measured at 1 and 15 m/s).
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


class _Release:
    """Terminal-event callback: sin(alpha) rising through zero."""

    def __init__(self) -> None:
        self.released = False
        self.inverted_backward = 0

    def __call__(self, ta, d_sgn) -> bool:
        if math.cos(ta.state[4]) > 0.0:
            self.released = True
            return False  # stop: this is the release
        self.inverted_backward += 1  # backwards through the inverted vertical
        return True


class _Downward:
    """Non-terminal-event callback: sin(alpha) falling through zero."""

    def __init__(self) -> None:
        self.upright_backward = 0

    def __call__(self, ta, time, d_sgn) -> None:
        # The state at the event is not ta.state (the step went on); evaluate it.
        alpha = ta.state[4] if time == ta.time else _alpha_at(ta, time)
        if math.cos(alpha) > 0.0:
            self.upright_backward += 1


def _alpha_at(ta, time: float) -> float:
    # The dense output of the last step: Taylor coefficients around its start time.
    ta.update_d_output(time)
    return float(ta.d_output[4])


class _TaylorSteps:
    """Step callback that keeps every step's start and Taylor coefficients: the dense output
    of a propagation (what heyoka's ``c_output`` gives, without its fixed cost of about a
    millisecond per call)."""

    def __init__(self) -> None:
        self.starts: list[float] = []
        self.coefficients: list[np.ndarray] = []
        self.end = math.nan

    def __call__(self, ta) -> bool:
        self.end = float(ta.time)
        self.starts.append(self.end - float(ta.last_h))
        self.coefficients.append(ta.tc.copy())
        return True

    def piece(self, kinematics) -> Piece | None:
        """The propagation as a :class:`Piece` (``None`` if it took no step)."""
        if not self.starts:
            return None
        starts = np.array(self.starts)
        tcs = np.stack(self.coefficients)  # (steps, 8, order + 1), normalized (tc[k] / k!)

        def states(tau):
            tau = np.atleast_1d(np.asarray(tau, dtype=float))
            step = np.clip(np.searchsorted(starts, tau, side="right") - 1, 0, len(starts) - 1)
            powers = (tau - starts[step])[:, None] ** np.arange(tcs.shape[2])
            return np.einsum("nck,nk->cn", tcs[step], powers)

        ends = np.append(starts[1:], self.end)

        def on_steps(k: int):
            fractions = np.arange(k) / k
            h = (ends - starts)[:, None] * fractions  # (steps, k)
            powers = np.empty((len(starts), tcs.shape[2], k))  # h^0 .. h^order, per point
            powers[:, 0, :] = 1.0
            np.cumprod(np.broadcast_to(h[:, None, :], (len(starts), tcs.shape[2] - 1, k)),
                       axis=1, out=powers[:, 1:, :])  # fmt: skip
            inner = np.matmul(tcs, powers)  # (steps, 8, k)
            tau = np.append((starts[:, None] + h).ravel(), self.end)
            last = states(np.array([self.end]))
            return tau, np.concatenate([inner.transpose(1, 0, 2).reshape(8, -1), last], axis=1)

        return Piece(np.append(starts, self.end), states, kinematics, on_steps)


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
    with the release events), from this process, heyoka's disk cache, or compiled (about
    0.6 s; 20 ms from the disk cache)."""
    key = (law, tol)
    if key in _INTEGRATORS:
        return _INTEGRATORS[key]
    import heyoka as hy

    _use_disk_cache()
    if law is None:
        system, n_pars = _fixed_length_system()
        al = system[4][0]
        ta = hy.taylor_adaptive(
            system,
            [1.0] * 8,
            tol=tol,
            pars=[0.0] * n_pars,
            t_events=[
                hy.t_event(hy.sin(al), callback=_Release(), direction=hy.event_direction.positive)
            ],
            nt_events=[
                hy.nt_event(hy.sin(al), callback=_Downward(), direction=hy.event_direction.negative)
            ],
        )
    else:
        system, n_pars = _deployment_system(law)
        ta = hy.taylor_adaptive(system, [1.0] * 8, tol=tol, pars=[0.0] * n_pars)
    _INTEGRATORS[key] = ta
    return ta


def cache_dir() -> Path:
    """Where compiled integrators are kept: ``$TETHERLIFT_CACHE``, else
    ``$XDG_CACHE_HOME/tetherlift`` (default ``~/.cache/tetherlift``)."""
    root = os.environ.get("TETHERLIFT_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "tetherlift"
    )
    return Path(root).expanduser()


def unsafe_reason(path: Path) -> str | None:
    """Why ``path`` must not be trusted (as ssh judges key files), or None if it may be.

    A cache holds native code that this process will run: it must be owned by the user and
    writable by nobody else.
    """
    try:
        st = path.lstat()
    except FileNotFoundError:
        return None
    if stat.S_ISLNK(st.st_mode):
        return f"{path} is a symbolic link"
    if st.st_uid != os.getuid():
        return f"{path} is owned by uid {st.st_uid}, not by this user (uid {os.getuid()})"
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        return f"{path} is writable by group or others (mode {stat.S_IMODE(st.st_mode):o})"
    return None


_DISK_CACHE_CHECKED = False


def _use_disk_cache() -> None:
    """Point heyoka's own LLVM disk cache at a private directory, or turn it off.

    heyoka keys its cache by the LLVM code of the compiled system (the symbolic Eq. 2 and the
    length law), so an edit anywhere in the physics compiles anew and never loads a stale
    integrator. The directory is created 0700; one that another user could have written is
    refused (compiled in memory instead, with a warning).
    """
    global _DISK_CACHE_CHECKED
    if _DISK_CACHE_CHECKED:
        return
    import heyoka as hy

    _DISK_CACHE_CHECKED = True
    directory = cache_dir() / "heyoka"
    try:
        directory.mkdir(mode=0o700, parents=True, exist_ok=True)
        reason = unsafe_reason(directory) or unsafe_reason(directory / "cache.db")
    except OSError as exc:
        reason = f"{directory}: {exc.strerror}"
    if reason is None:
        hy.llvm_state.set_diskcache_path(str(directory))
        hy.llvm_state.set_diskcache_enabled(True)
        return
    hy.llvm_state.set_diskcache_enabled(False)
    warnings.warn(f"compiled-integrator cache refused: {reason}; compiling in memory", stacklevel=3)


class HeyokaEngine:
    """The fast engine (``integrator.engine=heyoka``)."""

    name = "heyoka"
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
        pieces: list[Piece] = []  # every stretch's dense output, for the tension
        steps = 0

        def propagate(ta, tau_from: float, tau_to: float, kinematics):
            """Step to ``tau_to`` (or a terminal event), sampling the grid on the way and
            keeping the dense output for the tension."""
            budget = max(options.max_steps - steps, 1)
            taylor = _TaylorSteps()
            if not dense:
                out = ta.propagate_until(tau_to, max_steps=budget, callback=taylor, write_tc=True)
            else:
                inside = grid_tau[(grid_tau > tau_from) & (grid_tau < tau_to)]
                grid = np.concatenate([[tau_from], inside, [tau_to]])
                out = ta.propagate_grid(grid, max_steps=budget, callback=taylor)
                reached = np.asarray(out[-1])
                samples.append(np.column_stack([grid[: len(reached)], reached])[1:])
                if len(reached) and float(ta.time) > grid[len(reached) - 1]:  # stopped between
                    samples.append(
                        np.concatenate([[float(ta.time)], np.asarray(ta.state)])[None, :]
                    )
            piece = taylor.piece(kinematics)
            if piece is not None:
                pieces.append(piece)
            return out[0], out[3]

        def finish(status, reason="", **values):
            traj = None
            if dense:
                table = np.concatenate(samples)
                traj = _trajectory(
                    table[:, 0] / s.n, table[:, 1:].T, scheme, s.span, s.a_km, system, orbit
                )
            if status != FAILED:
                if not pieces:  # released at the start: the initial state alone
                    pieces.append(instant_piece(s.y0, scheme, s.span))
                values.update(tension_metrics(run_tension(pieces, system, orbit), status, reason))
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
                kinematics = law_kinematics(scheme.law, parameters)
                outcome, nsteps = propagate(ta, tau0, tau_end, kinematics)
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
        release_cb, down_cb = tb.t_events[0].callback, tb.nt_events[0].callback
        release_cb.released = False
        release_cb.inverted_backward = down_cb.upright_backward = 0
        tb.time = s.tau_dep
        tb.state[:] = y
        tb.pars[:] = [system.max_length_m / a_m, rho_over_m * system.max_length_m, mu2]
        tb.reset_cooldowns()
        at_full_length = fixed_kinematics(system.max_length_m)
        outcome, nsteps = propagate(tb, s.tau_dep, s.tau_stop, at_full_length)
        steps += nsteps
        if not np.all(np.isfinite(tb.state)):
            return finish(FAILED, non_finite("post-deployment", float(tb.time), s.n))
        if release_cb.released:
            tau_e = float(tb.time)
            return finish(
                RELEASED, **release_metrics(np.array(tb.state), tau_e / s.n, system, orbit)
            )
        if outcome == hy.taylor_outcome.step_limit:
            return finish(FAILED, f"post-deployment: more than {options.max_steps} steps")
        if outcome != hy.taylor_outcome.time_limit:
            return finish(FAILED, f"post-deployment: heyoka stopped with {outcome!r}")
        reason = no_release_reason(release_cb.inverted_backward, down_cb.upright_backward, y[4])
        return finish(NO_RELEASE, reason)
