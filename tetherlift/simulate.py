"""One run: deployment, post-deployment libration, release, and the payload's new orbit.

The reference engine integrates Eq. (2) with SciPy ``solve_ivp`` in two phases:

1. deployment, ``0 <= t <= T`` with the scheme's ``l_t(t)``;
2. post-deployment at ``l_t = l_max``, until the release or ``max_wait_orbits`` orbits.

Release (NOTES.md): the first instant after deployment at which the tether crosses the local
vertical with the payload above the orbiter and the pitch rate positive,
``alpha = 0 (mod 2 pi)``, ``cos alpha > 0``, ``alpha' > 0``; located by ``solve_ivp``'s root
finding on the dense output of ``sin alpha``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp

from .closed_form import eq26_apogee_radius_km, rule_7_4delta_gain_km
from .deployment import DeploymentScheme
from .dynamics import mass_ratios, orbiter_and_inertia_ratios, state_derivative
from .orbit import OrbitElements, orbit_elements, payload_state
from .params import InitialAttitude, InitialOrbit, IntegratorOptions, TetherSystem

RELEASED = "released"
NO_RELEASE = "no_release"
FAILED = "failed"

#: Names of the scalar metrics of a run, in the order of the Parquet columns.
METRIC_NAMES = (
    "release_time_s",
    "deployment_end_s",
    "delta",
    "apogee_gain_km",
    "apogee_gain_from_perigee_km",
    "semimajor_axis_gain_km",
    "semimajor_axis_after_km",
    "apogee_radius_after_km",
    "eccentricity_after",
    "inclination_change_deg",
    "r2_km",
    "rule_7_4delta_km",
    "eq26_apogee_gain_km",
)


@dataclass(frozen=True)
class Trajectory:
    """The run sampled on a time grid (plus the end of deployment and the release instant).

    Angles in rad; ``*_rate`` in units of the mean motion ``n``; ``R_rate_kms`` in km/s.
    """

    t_s: np.ndarray
    R_km: np.ndarray
    R_rate_kms: np.ndarray
    theta_rad: np.ndarray
    theta_rate: np.ndarray
    alpha_rad: np.ndarray
    alpha_rate: np.ndarray
    gamma_rad: np.ndarray
    gamma_rate: np.ndarray
    length_km: np.ndarray

    def as_dict(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass(frozen=True)
class RunResult:
    """Everything one run produces. Metrics are NaN unless ``status == 'released'``."""

    status: str
    status_reason: str = ""
    release_time_s: float = math.nan
    deployment_end_s: float = math.nan
    delta: float = math.nan
    apogee_gain_km: float = math.nan
    apogee_gain_from_perigee_km: float = math.nan
    semimajor_axis_gain_km: float = math.nan
    semimajor_axis_after_km: float = math.nan
    apogee_radius_after_km: float = math.nan
    eccentricity_after: float = math.nan
    inclination_change_deg: float = math.nan
    r2_km: float = math.nan
    rule_7_4delta_km: float = math.nan
    eq26_apogee_gain_km: float = math.nan
    release_position_km: np.ndarray | None = None
    release_velocity_kms: np.ndarray | None = None
    release_elements: OrbitElements | None = None
    trajectory: Trajectory | None = field(default=None, repr=False)
    rhs_evaluations: int = 0  #: RHS calls (scipy) or Taylor steps (heyoka)
    engine: str = "scipy"

    @property
    def released(self) -> bool:
        return self.status == RELEASED

    def metrics(self) -> dict[str, float]:
        """The scalar metrics, by :data:`METRIC_NAMES`."""
        return {name: float(getattr(self, name)) for name in METRIC_NAMES}


def initial_state(orbit: InitialOrbit, attitude: InitialAttitude) -> np.ndarray:
    """Dimensionless initial state: the c.m. on its Keplerian orbit, the given attitude."""
    e = orbit.eccentricity
    nu = math.radians(orbit.true_anomaly_deg)
    p = 1.0 - e * e  # semi-latus rectum / a
    R = p / (1.0 + e * math.cos(nu))
    return np.array(
        [
            R,
            e * math.sin(nu) / math.sqrt(p),
            nu,
            math.sqrt(p) / (R * R),
            math.radians(attitude.pitch_deg),
            attitude.pitch_rate,
            math.radians(attitude.roll_deg),
            attitude.roll_rate,
        ]
    )


def release_metrics(
    y: np.ndarray,
    release_time_s: float,
    system: TetherSystem,
    orbit: InitialOrbit,
) -> dict:
    """Release metrics from the dimensionless state ``y`` at the release (Eqs. 5-15, 26, 29)."""
    a_km = orbit.semimajor_axis_km
    n = orbit.mean_motion_rad_s
    r2 = system.payload_offset_km
    R, dR, theta, dtheta, alpha, dalpha, gamma, dgamma = (float(v) for v in y)
    position, velocity = payload_state(
        R * a_km, dR * a_km * n, theta, dtheta * n, alpha, dalpha * n, gamma, dgamma * n, r2
    )
    el = orbit_elements(position, velocity)
    return {
        "release_time_s": release_time_s,
        "delta": dalpha,
        "apogee_gain_km": el.apogee_radius_km - orbit.apogee_radius_km,
        "apogee_gain_from_perigee_km": el.apogee_radius_km - orbit.perigee_radius_km,
        "semimajor_axis_gain_km": el.semimajor_axis_km - a_km,
        "semimajor_axis_after_km": el.semimajor_axis_km,
        "apogee_radius_after_km": el.apogee_radius_km,
        "eccentricity_after": el.eccentricity,
        "inclination_change_deg": el.inclination_deg,
        "r2_km": r2,
        "rule_7_4delta_km": float(rule_7_4delta_gain_km(r2, dalpha)),
        # Eq. (26) with the paper's R, the radius of the (circular) initial orbit: a. On a
        # circular orbit this is Ra2 - R of Eq. (29); for e > 0 it is only a reference.
        "eq26_apogee_gain_km": float(eq26_apogee_radius_km(a_km, r2, dalpha)) - a_km,
        "release_position_km": position,
        "release_velocity_kms": velocity,
        "release_elements": el,
    }


def release_from_prescribed_state(
    system: TetherSystem,
    orbit: InitialOrbit,
    delta: float,
    rate_reference: str = "local",
) -> RunResult:
    """Release with the tether on the local vertical at perigee and a prescribed pitch rate.

    The c.m. is at perigee of ``orbit`` (``R = r_p``, ``R_dot = 0``), ``alpha = gamma = 0``,
    ``gamma_dot = 0`` and ``alpha_dot = delta * w`` with ``w`` the local orbital rate at
    perigee ``theta_dot_p = v_p / r_p`` (``rate_reference='local'``, the Table 1
    reconstruction of NOTES.md) or the mean motion ``n`` (``'mean'``). The orbit follows from
    the same code as a simulated release; ``delta`` in the result is in units of ``n``.
    """
    if rate_reference not in ("local", "mean"):
        raise ValueError(f"rate_reference must be 'local' or 'mean', got {rate_reference!r}")
    peri = InitialOrbit(orbit.perigee_radius_km, orbit.eccentricity, 0.0)
    y = initial_state(peri, InitialAttitude())
    y[5] = delta * (y[3] if rate_reference == "local" else 1.0)
    values = release_metrics(y, 0.0, system, peri)
    return RunResult(status=RELEASED, deployment_end_s=0.0, **values)


class EvaluationBudgetExceeded(RuntimeError):
    """The run needed more right-hand-side evaluations than its budget."""


def equations_of_motion(
    system: TetherSystem, orbit: InitialOrbit, scheme: DeploymentScheme | None = None
):
    """Eq. (2) as ``f(tau, y)`` for ``solve_ivp``; ``scheme=None`` holds the tether at ``l_max``."""
    return _make_rhs(system, orbit, scheme)[0]


def _make_rhs(
    system: TetherSystem,
    orbit: InitialOrbit,
    scheme: DeploymentScheme | None,
    budget: int = 2**62,
    used: int = 0,
):
    """Dimensionless RHS ``f(tau, y)`` and its call counter; ``scheme=None``: fixed length.

    The counter starts at ``used``; past ``budget`` calls the RHS raises
    :class:`EvaluationBudgetExceeded`.
    """
    a_m = orbit.semimajor_axis_km * 1e3
    n = orbit.mean_motion_rad_s
    l0, lmax = system.initial_length_m, system.max_length_m
    m = system.total_mass_kg
    rho = system.tether_mass_kg / lmax
    mu2 = system.payload_mass_kg / m
    counter = [used]

    def spend():
        counter[0] += 1
        if counter[0] > budget:
            raise EvaluationBudgetExceeded(
                f"more than integrator.max_rhs_evaluations={budget} right-hand-side evaluations"
            )

    if scheme is None:
        mu1, _, mu_t, mubar = (float(v) for v in mass_ratios(lmax, system))
        ratio = lmax / a_m

        def rhs(tau, y):
            spend()
            return state_derivative(y, ratio, 0.0, mu1, mu2, mu_t, mubar)

        return rhs, counter

    length, speed = scheme.length_m, scheme.speed_mps

    def rhs(tau, y):
        spend()
        t = tau / n
        ell = float(length(t, l0, lmax))
        mu_t = rho * ell / m
        mu1, mubar = orbiter_and_inertia_ratios(mu2, mu_t)
        log_rate = float(speed(t, l0, lmax)) / (n * ell)
        return state_derivative(y, ell / a_m, log_rate, mu1, mu2, mu_t, mubar)

    return rhs, counter


def _sin_alpha_event(restart_tau: float | None, direction: float, terminal: bool):
    """Zero of ``sin alpha``. A segment restarted at a root ignores that root at its start."""

    def event(tau, y):
        if tau == restart_tau:
            return direction  # just past the previous root, on the side it moved to
        return math.sin(y[4])

    event.direction = direction
    event.terminal = terminal
    return event


def simulate(
    system: TetherSystem,
    orbit: InitialOrbit,
    attitude: InitialAttitude,
    scheme: DeploymentScheme,
    options: IntegratorOptions | None = None,
    sample_dt_s: float | None = None,
) -> RunResult:
    """Integrate one run with the SciPy reference engine and evaluate the release.

    Parameters
    ----------
    system, orbit, attitude : TetherSystem, InitialOrbit, InitialAttitude
        The physical case.
    scheme : DeploymentScheme
        Deployment scheme (:mod:`tetherlift.deployment`).
    options : IntegratorOptions, optional
        Method, tolerances and the release wait.
    sample_dt_s : float, optional
        Sample the trajectory every ``sample_dt_s`` seconds (plus the end of deployment and
        the release); ``None`` skips the trajectory.

    Returns
    -------
    RunResult
        ``status`` is ``released``, ``no_release`` (``status_reason`` ``tumbling``: the tether
        rotates backwards; ``flipped``: the payload stays below the orbiter; ``timeout``:
        neither within ``max_wait_orbits``) or ``failed`` (the integrator's message).
    """
    options = options or IntegratorOptions()
    if sample_dt_s is not None and not sample_dt_s > 0:
        raise ValueError(f"outputs.sample_dt_s must be > 0, got {sample_dt_s!r}")
    if options.engine == "heyoka":
        from .taylor import family_of, simulate_taylor

        if family_of(scheme) is not None:
            return simulate_taylor(system, orbit, attitude, scheme, options, sample_dt_s)
    n = orbit.mean_motion_rad_s
    y0 = initial_state(orbit, attitude)
    dense = sample_dt_s is not None
    ivp = {
        "method": options.method,
        "rtol": options.rtol,
        "atol": options.atol,
        "dense_output": dense,
    }
    t_dep_s = float(scheme.duration_s(system.initial_length_m, system.max_length_m))
    tau_dep = n * t_dep_s
    pieces = []  # (tau_start, tau_end, dense solution) for sampling
    evaluations = 0

    def finish(status, reason="", tau_release=None, **values):
        traj = None
        if dense and pieces:
            traj = _sample(
                pieces,
                system,
                scheme,
                n,
                orbit.semimajor_axis_km,
                sample_dt_s,
                tau_dep,
                tau_release,
            )
        return RunResult(
            status=status,
            status_reason=reason,
            deployment_end_s=t_dep_s,
            trajectory=traj,
            rhs_evaluations=evaluations,
            **values,
        )

    # Phase 1: deployment.
    y = y0  # the reference engine
    if tau_dep > 0.0:
        rhs, count = _make_rhs(system, orbit, scheme, options.max_rhs_evaluations)
        try:
            sol = solve_ivp(rhs, (0.0, tau_dep), y0, **ivp)
        except (ArithmeticError, ValueError, EvaluationBudgetExceeded) as exc:
            evaluations = count[0]
            return finish(FAILED, f"deployment: {type(exc).__name__}: {exc}")
        evaluations = count[0]
        if sol.status != 0 or not np.all(np.isfinite(sol.y[:, -1])):
            return finish(FAILED, f"deployment: {sol.message}")
        if dense:
            pieces.append((0.0, tau_dep, sol.sol))
        y = sol.y[:, -1]

    if released_at_deployment_end(y):
        return finish(RELEASED, tau_release=tau_dep, **release_metrics(y, t_dep_s, system, orbit))

    # Phase 2: fixed length until the release or the time-out.
    rhs, count = _make_rhs(system, orbit, None, options.max_rhs_evaluations, evaluations)
    tau_stop = tau_dep + 2.0 * math.pi * options.max_wait_orbits
    tau_start, restart = tau_dep, None
    inverted_backward = 0  # backward swings through the inverted vertical (payload below)
    upright_backward = 0  # backward crossings of the upright vertical
    while True:
        events = [_sin_alpha_event(restart, 1.0, True), _sin_alpha_event(restart, -1.0, False)]
        try:
            sol = solve_ivp(rhs, (tau_start, tau_stop), y, events=events, **ivp)
        except (ArithmeticError, ValueError, EvaluationBudgetExceeded) as exc:
            evaluations = count[0]
            return finish(FAILED, f"post-deployment: {type(exc).__name__}: {exc}")
        if dense:
            pieces.append((tau_start, float(sol.t[-1]), sol.sol))
        upright_backward += sum(1 for ye in sol.y_events[1] if math.cos(ye[4]) > 0.0)
        if sol.status == -1 or not np.all(np.isfinite(sol.y[:, -1])):
            evaluations = count[0]
            return finish(FAILED, f"post-deployment: {sol.message}")
        if sol.status == 0:
            evaluations = count[0]
            return finish(NO_RELEASE, no_release_reason(inverted_backward, upright_backward, y[4]))
        tau_e = float(sol.t_events[0][0])
        y_e = sol.y_events[0][0]
        if math.cos(y_e[4]) > 0.0:
            evaluations = count[0]
            values = release_metrics(y_e, tau_e / n, system, orbit)
            return finish(RELEASED, tau_release=tau_e, **values)
        # sin(alpha) rising through zero with cos(alpha) < 0: a backward swing through the
        # inverted vertical. Not a release; carry on from there.
        inverted_backward += 1
        tau_start, restart, y = tau_e, tau_e, y_e


def released_at_deployment_end(y) -> bool:
    """Deployment ended exactly on the vertical, moving up (or at rest there): release now.

    Both engines apply this rule before the post-deployment wait.
    """
    at_rest = y[5] == 0.0 and y[6] == 0.0 and y[7] == 0.0
    return abs(math.sin(y[4])) <= 1e-15 and math.cos(y[4]) > 0.0 and (y[5] > 0.0 or at_rest)


def no_release_reason(inverted_backward: int, upright_backward: int, alpha_dep_rad: float) -> str:
    """Why the wait ended without a release; the same rule for both engines.

    ``tumbling``: the tether swung backwards through both the inverted and the upright
    vertical; ``flipped``: through the inverted vertical only, or the payload was below the
    orbiter when deployment ended; ``timeout``: neither.
    """
    if inverted_backward and upright_backward:
        return "tumbling"
    if inverted_backward or math.cos(alpha_dep_rad) < 0.0:
        return "flipped"
    return "timeout"


def sample_times_s(dt_s: float, t_dep_s: float, t_end_s: float) -> np.ndarray:
    """The trajectory's sample times: every ``dt_s``, the end of deployment, the last instant."""
    t = np.arange(0.0, t_end_s, dt_s)
    extra = [t_end_s, t_dep_s] if t_dep_s <= t_end_s else [t_end_s]
    return np.unique(np.concatenate([t, extra]))


def trajectory_from_states(t, y, system, scheme, n, a_km, t_dep_s) -> Trajectory:
    """A :class:`Trajectory` from dimensionless states ``y`` (8, N) at times ``t`` (s)."""
    l0, lmax = system.initial_length_m, system.max_length_m
    length_m = np.where(t < t_dep_s, scheme.length_m(np.minimum(t, t_dep_s), l0, lmax), lmax)
    return Trajectory(
        t_s=t,
        R_km=y[0] * a_km,
        R_rate_kms=y[1] * a_km * n,
        theta_rad=y[2],
        theta_rate=y[3],
        alpha_rad=y[4],
        alpha_rate=y[5],
        gamma_rad=y[6],
        gamma_rate=y[7],
        length_km=length_m / 1e3,
    )


def _sample(pieces, system, scheme, n, a_km, dt_s, tau_dep, tau_release) -> Trajectory:
    tau_end = pieces[-1][1] if tau_release is None else tau_release
    t = sample_times_s(dt_s, tau_dep / n, tau_end / n)
    tau = t * n
    y = np.empty((8, t.size))
    filled = np.zeros(t.size, dtype=bool)
    for lo, hi, interp in pieces:
        sel = (tau >= lo) & (tau <= hi) & ~filled
        if sel.any():
            y[:, sel] = interp(tau[sel])
            filled |= sel
    if not filled.all():  # the none scheme has no deployment piece: t = 0 is in the first
        y[:, ~filled] = pieces[0][2](tau[~filled])
    return trajectory_from_states(t, y, system, scheme, n, a_km, tau_dep / n)
