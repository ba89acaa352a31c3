"""The fast engine: Eq. (2) compiled once into a Taylor integrator (heyoka, via LLVM).

Same physics, same phases and same release rule as the SciPy reference engine
(:mod:`tetherlift.simulate`), about two orders of magnitude faster. The compiled system is
:func:`tetherlift.dynamics.state_derivative` itself, evaluated on heyoka's symbolic variables:
Eq. (2) is written once.

- one integrator per deployment-scheme *family*, compiled once per process and reused for
  every run and both phases: the tether length is a closed-form expression of time whose
  coefficients are runtime parameters (uniform ``l = p1 + p0 t``; exponential
  ``l = p1 exp(p0 t)``; smooth ``l = p1 + p0 (3u^2 - 2u^3)``, ``u = p4 t``); the
  post-deployment phase sets ``p0 = 0, p1 = l_max``;
- the release is a terminal event on ``sin alpha`` (upward) whose callback ignores
  deployment-phase crossings and stops only at ``cos alpha > 0``; a non-terminal event on the
  downward crossings feeds the no-release classification;
- compiled code is kept in heyoka's own LLVM disk cache, keyed by the compiled code itself,
  in a private per-user directory (:func:`cache_dir`), so a new worker process builds an
  integrator in milliseconds instead of compiling it, and an edit to the physics can never
  load a stale one.

heyoka integrates at the fixed tolerance ``TOL`` (1e-12, tighter than the reference's default
``rtol`` of 1e-10); the SciPy ``rtol``/``atol`` do not apply here.
"""

from __future__ import annotations

import math
import os
import stat
import warnings
from pathlib import Path

import numpy as np

from .deployment import DeploymentScheme, Exponential, FullLength, SmoothStart, Uniform
from .dynamics import orbiter_and_inertia_ratios, state_derivative
from .params import InitialAttitude, InitialOrbit, IntegratorOptions, TetherSystem

TOL = 1e-12  # agrees with SciPy at rtol 1e-13 to ~1e-12; 1e-15 costs 40% more time
FAMILIES = ("uniform", "exponential", "smooth")
_CACHE: dict[str, object] = {}


def family_of(scheme: DeploymentScheme) -> str | None:
    """The compiled family that can represent ``scheme`` (None: use the reference engine)."""
    if isinstance(scheme, Uniform | FullLength):
        return "uniform"
    if isinstance(scheme, Exponential):
        return "exponential"
    if isinstance(scheme, SmoothStart):
        return "smooth"
    return None


class _Release:
    """Terminal-event callback: sin(alpha) rising through zero."""

    def __init__(self) -> None:
        self.armed = False  # False during deployment: crossings there are not releases
        self.released = False
        self.inverted_backward = 0

    def __call__(self, ta, d_sgn) -> bool:
        if not self.armed:
            return True
        if math.cos(ta.state[4]) > 0.0:
            self.released = True
            return False  # stop: this is the release
        self.inverted_backward += 1  # backwards through the inverted vertical
        return True


class _Downward:
    """Non-terminal-event callback: sin(alpha) falling through zero."""

    def __init__(self) -> None:
        self.armed = False
        self.upright_backward = 0

    def __call__(self, ta, time, d_sgn) -> None:
        if self.armed:
            # The state at the event is not ta.state (the step went on); evaluate it.
            alpha = ta.state[4] if time == ta.time else _alpha_at(ta, time)
            if math.cos(alpha) > 0.0:
                self.upright_backward += 1


def _alpha_at(ta, time: float) -> float:
    # The dense output of the last step: Taylor coefficients around its start time.
    ta.update_d_output(time)
    return float(ta.d_output[4])


def _build(family: str):
    import heyoka as hy

    R, dR, th, dth, al, dal, ga, dga = hy.make_vars(
        "R", "dR", "th", "dth", "al", "dal", "ga", "dga"
    )
    t = hy.time
    p = [hy.par[i] for i in range(5)]
    # p0, p1: length law; p2 = rho a / m (mu_t = p2 * ell); p3 = mu2; p4 = 1/T (smooth).
    if family == "uniform":
        ell = p[1] + p[0] * t
        ell_rate = p[0]
    elif family == "exponential":
        ell = p[1] * hy.exp(p[0] * t)
        ell_rate = p[0] * ell
    else:
        u = p[4] * t
        ell = p[1] + p[0] * (3.0 * u * u - 2.0 * u * u * u)
        ell_rate = p[0] * p[4] * 6.0 * u * (1.0 - u)
    mu_t, mu2 = p[2] * ell, p[3]
    mu1, mubar = orbiter_and_inertia_ratios(mu2, mu_t)
    state = [R, dR, th, dth, al, dal, ga, dga]
    rates = state_derivative(
        state, ell, ell_rate / ell, mu1, mu2, mu_t, mubar, sin=hy.sin, cos=hy.cos
    )
    sys = list(zip(state, rates, strict=True))
    events_t = [hy.t_event(hy.sin(al), callback=_Release(), direction=hy.event_direction.positive)]
    events_nt = [
        hy.nt_event(hy.sin(al), callback=_Downward(), direction=hy.event_direction.negative)
    ]
    return hy.taylor_adaptive(
        sys,
        [1.0] * 8,
        tol=TOL,
        pars=[0.0] * (5 if family == "smooth" else 4),
        t_events=events_t,
        nt_events=events_nt,
    )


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


def _use_disk_cache() -> None:
    """Point heyoka's own LLVM disk cache at a private directory, or turn it off.

    heyoka keys its cache by the LLVM code of the compiled system (the symbolic Eq. 2 and the
    length law), so an edit anywhere in the physics compiles anew and never loads a stale
    integrator. The directory is created 0700; one that another user could have written is
    refused (compiled in memory instead, with a warning).
    """
    import heyoka as hy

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


def integrator(family: str):
    """The compiled integrator of ``family``: from this process, heyoka's disk cache, or
    compiled (about 0.6 s; 20 ms from the disk cache)."""
    if family not in _CACHE:
        _use_disk_cache()
        _CACHE[family] = _build(family)
    return _CACHE[family]


def simulate_taylor(
    system: TetherSystem,
    orbit: InitialOrbit,
    attitude: InitialAttitude,
    scheme: DeploymentScheme,
    options: IntegratorOptions,
    sample_dt_s: float | None = None,
):
    """One run with the compiled engine; same contract as :func:`tetherlift.simulate`."""
    import heyoka as hy

    from .simulate import (
        FAILED,
        NO_RELEASE,
        RELEASED,
        RunResult,
        initial_state,
        no_release_reason,
        release_metrics,
        released_at_deployment_end,
        sample_times_s,
        trajectory_from_states,
    )

    family = family_of(scheme)
    if family is None:
        raise ValueError(f"the heyoka engine has no compiled form of scheme {scheme.name!r}")
    ta = integrator(family)
    release_cb = ta.t_events[0].callback
    down_cb = ta.nt_events[0].callback
    a_m = orbit.semimajor_axis_km * 1e3
    n = orbit.mean_motion_rad_s
    l0, lmax = system.initial_length_m, system.max_length_m
    t_dep_s = float(scheme.duration_s(l0, lmax))
    tau_dep = n * t_dep_s
    ell0, ell_max = l0 / a_m, lmax / a_m
    pars = np.zeros(5)
    pars[2] = system.tether_mass_kg / system.total_mass_kg / ell_max
    pars[3] = system.payload_mass_kg / system.total_mass_kg
    if isinstance(scheme, FullLength):
        pars[1] = ell_max
    elif family == "uniform":
        pars[0], pars[1] = scheme.rate_mps / (n * a_m), ell0
    elif family == "exponential":
        pars[0], pars[1] = scheme.growth_rate_per_s(l0, lmax) / n, ell0
    else:
        pars[0], pars[1], pars[4] = ell_max - ell0, ell0, 1.0 / tau_dep
    y0 = initial_state(orbit, attitude)
    ta.time = 0.0
    ta.state[:] = y0
    ta.pars[:] = pars[: len(ta.pars)]
    ta.reset_cooldowns()
    release_cb.armed = down_cb.armed = False
    release_cb.released = False
    release_cb.inverted_backward = down_cb.upright_backward = 0
    tau_stop = tau_dep + 2.0 * math.pi * options.max_wait_orbits
    dense = sample_dt_s is not None
    samples = [np.concatenate([[0.0], y0])[None, :]]  # rows: tau, then the state
    if dense:  # the whole grid up front; the integrator fills it as far as it gets
        grid_tau = sample_times_s(sample_dt_s, t_dep_s, tau_stop / n) * n
    steps = 0

    def propagate(tau_from: float, tau_to: float):
        """Step to ``tau_to`` (or a terminal event), sampling the grid on the way."""
        if not dense:
            out = ta.propagate_until(tau_to, max_steps=options.max_rhs_evaluations)
            return out[0], out[3]
        inside = grid_tau[(grid_tau > tau_from) & (grid_tau < tau_to)]
        grid = np.concatenate([[tau_from], inside, [tau_to]])
        out = ta.propagate_grid(grid, max_steps=options.max_rhs_evaluations)
        reached = np.asarray(out[-1])
        samples.append(np.column_stack([grid[: len(reached)], reached])[1:])
        if len(reached) and float(ta.time) > grid[len(reached) - 1]:  # stopped between points
            samples.append(np.concatenate([[float(ta.time)], np.asarray(ta.state)])[None, :])
        return out[0], out[3]

    def finish(status, reason="", tau_release=None, **values):
        traj = None
        if dense:
            table = np.concatenate(samples)
            traj = trajectory_from_states(
                table[:, 0] / n, table[:, 1:].T, system, scheme, n, orbit.semimajor_axis_km, t_dep_s
            )
        return RunResult(
            status=status,
            status_reason=reason,
            deployment_end_s=t_dep_s,
            trajectory=traj,
            rhs_evaluations=steps,
            engine="heyoka",
            **values,
        )

    if tau_dep > 0.0:
        outcome, nsteps = propagate(0.0, tau_dep)
        steps += nsteps
        if outcome != hy.taylor_outcome.time_limit or not np.all(np.isfinite(ta.state)):
            return finish(FAILED, f"deployment: heyoka stopped with {outcome!r}")
    y = np.array(ta.state)
    if released_at_deployment_end(y):
        return finish(RELEASED, tau_release=tau_dep, **release_metrics(y, t_dep_s, system, orbit))

    ta.pars[0], ta.pars[1] = 0.0, ell_max  # fixed length from here on
    ta.reset_cooldowns()
    release_cb.armed = down_cb.armed = True
    outcome, nsteps = propagate(tau_dep, tau_stop)
    steps += nsteps
    release_cb.armed = down_cb.armed = False
    if not np.all(np.isfinite(ta.state)):
        return finish(FAILED, f"post-deployment: heyoka stopped with {outcome!r}")
    if release_cb.released:
        tau_e = float(ta.time)
        values = release_metrics(np.array(ta.state), tau_e / n, system, orbit)
        return finish(RELEASED, tau_release=tau_e, **values)
    if outcome == hy.taylor_outcome.step_limit:
        return finish(FAILED, f"post-deployment: more than {options.max_rhs_evaluations} steps")
    if outcome != hy.taylor_outcome.time_limit:
        return finish(FAILED, f"post-deployment: heyoka stopped with {outcome!r}")
    reason = no_release_reason(release_cb.inverted_backward, down_cb.upright_backward, y[4])
    return finish(NO_RELEASE, reason)
