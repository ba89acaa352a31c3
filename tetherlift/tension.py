"""Tether tension: the force that holds the prescribed length, and whether the tether is taut.

Eq. (2) treats the tether as a rigid straight rod whose length ``l_t(t)`` is prescribed by the
deployment scheme. The force that makes the length follow the prescription is the tension;
it follows from the same model (Eq. 1) as the multiplier of the length constraint. Where it is
negative the real tether would go slack and the rigid-tether model no longer describes it.

Derivation (docs/design-studies.md gives it in full). Measure ``q`` along the tether from the
system's c.m.: the orbiter (with its stowed tether, mass ``M1 = m1 + rho (l_max - l_t)``) at
``q = -q1``, the payload at ``q = q2``, with ``q1 = l_t (mu2 + mu_t/2)`` and
``q2 = l_t (mu1 + mu_t/2)``. Paid-out tether and payload move away from the orbiter at
``l_t'``, so every deployed material point has ``q' = mu1 l_t'`` and
``q'' = mu1 l_t'' - rho l_t'^2 / m``. With ``e`` the tether's unit vector, the along-tether
acceleration of a point is ``q'' - q |e'|^2`` and the along-tether gravity (Eq. 1 keeps it to
first order in ``q/R``) is ``q (K/R^3)(3 cos^2 alpha cos^2 gamma - 1)``. So with

    W = |e'|^2 + (K/R^3)(3 cos^2 alpha cos^2 gamma - 1),
    |e'|^2 = (theta' + alpha')^2 cos^2 gamma + gamma'^2,

Newton's law for the payload gives the tension at the payload end,
``T(q2) = m2 (q2 W - q'')``, and for each element ``rho dq`` of deployed tether
``dT/dq = rho (q'' - q W)``, so along the tether

    T(q) = T(q2) - rho q'' (q2 - q) + rho W (q2^2 - q^2) / 2,

and at the deployer (``q = -q1``), using ``M1 q1 = m2 q2 + rho l_t (q2 - q1)/2``,

    T_d = m mu1 (mu2 + mu_t/2) l_t W - m mu1 (mu2 + mu_t) l_t'' + rho (mu2 + mu_t) l_t'^2.

This is the multiplier of the length constraint: Lagrange's equation of ``l_t`` from Eq. (1),
``Lambda = d/dt dT/dl_t' - dL/dl_t``, gives ``T_d = -Lambda + rho l_t'^2 / 2``; the last
term is the variable-mass correction (the kinetic energy lost where tether at rest in the
orbiter is set moving at ``l_t'``). For a massless tether the tension is uniform,
``m_r (l_t W - l_t'')`` with the reduced mass ``m_r = m1 m2 / m``; at rest on the local
vertical of a circular orbit it is the gravity-gradient tension ``3 n^2 l_t m_r``.

Assumptions: those of Eq. (2) (point end masses, rigid straight tether, gravity to second
order in ``l_t/R``, the c.m. in the original orbital plane); tether paid out (or reeled in) at
the orbiter; the tension is the along-tether force only (a straight massive tether would also
need transverse forces, which the rigid model supplies and a real tether bows under).

Everything here is NumPy on arrays of sampled states, so every engine calls the same code;
the formula itself (:func:`tension_terms`) is written once for NumPy and for heyoka
expressions, and the heyoka engines evaluate it compiled
(:mod:`tetherlift.engines.heyoka_tension`, through :class:`TensionFormula`).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .deployment import NUMPY_OPS, DeploymentScheme, LengthLaw, Span
from .params import InitialOrbit, TetherSystem

#: Points per integrator step at which the run's tension is evaluated before refinement
#: (2: measured against 128 and 256 per step on 200 random runs, within 1e-10; 4 costs a
#: quarter more of a run's time and finds nothing more).
POINTS_PER_STEP = 2


class TensionAlongTether(NamedTuple):
    """The tension at sampled instants, N (arrays of the states' shape).

    ``deployer_N`` where the tether leaves the orbiter (the multiplier of the length
    constraint), ``payload_N`` at the payload, ``least_N``/``greatest_N`` the extremes along
    the deployed tether (equal to the others for a massless tether).
    """

    deployer_N: np.ndarray
    payload_N: np.ndarray
    least_N: np.ndarray
    greatest_N: np.ndarray


def tension_N(
    y,
    length_m,
    speed_mps,
    acceleration_mps2,
    system: TetherSystem,
    orbit: InitialOrbit,
) -> TensionAlongTether:
    """Tension of the tether at the states ``y`` (see the module docstring for the derivation).

    Parameters
    ----------
    y : array (8,) or (8, N)
        Dimensionless states ``[R, R', theta, theta', alpha, alpha', gamma, gamma']`` of
        Eq. (2) (time in units of ``1/n`` of ``orbit``, lengths in units of its ``a``).
    length_m, speed_mps, acceleration_mps2 : float or array (N,)
        ``l_t`` (m), ``dl_t/dt`` (m/s) and ``d^2 l_t/dt^2`` (m/s^2), from the scheme's law.
    system, orbit : TetherSystem, InitialOrbit
        The masses; the mean motion ``n`` and semimajor axis ``a`` that make ``y``
        dimensionless.

    Returns
    -------
    TensionAlongTether
        At the deployer, at the payload, and the least and greatest along the tether, N.
    """
    return tension_of(
        y,
        length_m,
        speed_mps,
        acceleration_mps2,
        total_mass_kg=system.total_mass_kg,
        rho_kg_m=system.tether_mass_kg / system.max_length_m,
        payload_mass_kg=system.payload_mass_kg,
        n_rad_s=orbit.mean_motion_rad_s,
    )


def tension_of(
    y, length_m, speed_mps, acceleration_mps2, *, total_mass_kg, rho_kg_m, payload_mass_kg, n_rad_s
) -> TensionAlongTether:
    """:func:`tension_N` with the system's numbers as floats or arrays (one per state), so
    that runs of many systems are evaluated in one go (the batched engine)."""
    R, _dR, _th, dth, alpha, dalpha, gamma, dgamma = (
        None if row is None else np.asarray(row, dtype=float) for row in y
    )  # R' and theta do not enter (callers may pass None for them)
    rho = np.asarray(rho_kg_m, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):  # the vertex where W = 0: not used
        terms = tension_terms(
            R, dth, alpha, dalpha, gamma, dgamma,
            np.asarray(length_m, dtype=float), np.asarray(speed_mps, dtype=float),
            np.asarray(acceleration_mps2, dtype=float), np.asarray(total_mass_kg, dtype=float),
            rho, np.asarray(payload_mass_kg, dtype=float), np.asarray(n_rad_s, dtype=float),
            cos=np.cos,
        )  # fmt: skip
        return along_tether(*terms, rho_kg_m=rho)


class TensionTerms(NamedTuple):
    """What the tension along the tether follows from (see the module docstring), N and m:
    the tension at the deployer and at the payload, at the vertex of the parabola ``T(q)``
    and where that vertex is (``q_star``, m from the c.m.), and the ends' places ``-q1``
    and ``q2`` (m)."""

    deployer_N: object
    payload_N: object
    vertex_N: object
    q_star_m: object
    q1_m: object
    q2_m: object


def tension_terms(R, dth, alpha, dalpha, gamma, dgamma, length, speed, accel, m, rho, m2, n,
                  cos: Callable) -> TensionTerms:  # fmt: skip
    """The formula of the tension, written once for NumPy arrays and for heyoka expressions
    (``cos``: ``np.cos`` or ``heyoka.cos``), so that a compiled evaluation
    (:class:`tetherlift.engines.heyoka_tension.CompiledTension`) is the same formula.

    ``R, dth, alpha, dalpha, gamma, dgamma``: the states of Eq. (2) that enter (dimensionless);
    ``length, speed, accel``: ``l_t`` (m), ``l_t'`` (m/s), ``l_t''`` (m/s^2); ``m, rho, m2``:
    total mass (kg), tether density (kg/m), payload mass (kg); ``n``: mean motion (rad/s).
    """
    cg2 = cos(gamma) ** 2
    spin2 = (dth + dalpha) ** 2 * cg2 + dgamma**2  # |e'|^2 / n^2
    w = n * n * (spin2 + (3.0 * cos(alpha) ** 2 * cg2 - 1.0) / R**3)  # W, 1/s^2
    mu_t = rho * length / m
    mu2 = m2 / m
    mu1 = 1.0 - mu2 - mu_t
    q1 = length * (mu2 + 0.5 * mu_t)  # orbiter's distance from the c.m., m
    q2 = length * (mu1 + 0.5 * mu_t)  # payload's
    qdd = mu1 * accel - rho * speed**2 / m  # q'' of every deployed point, m/s^2
    payload = m2 * (q2 * w - qdd)

    def along(q):
        return payload - rho * qdd * (q2 - q) + 0.5 * rho * w * (q2 * q2 - q * q)

    q_star = qdd / w  # T(q) is a parabola (for a tether with mass): its vertex
    return TensionTerms(along(-q1), payload, along(q_star), q_star, q1, q2)


def along_tether(deployer, payload, vertex, q_star, q1, q2, *, rho_kg_m) -> TensionAlongTether:
    """The tension's extremes along the tether from its :class:`TensionTerms` (arrays): the
    two ends, and the vertex where it lies on the tether of a tether with mass."""
    least, greatest = np.minimum(deployer, payload), np.maximum(deployer, payload)
    inside = (rho_kg_m > 0.0) & (q_star > -q1) & (q_star < q2)
    if np.any(inside):
        vertex = np.where(inside, vertex, deployer)
        least, greatest = np.minimum(least, vertex), np.maximum(greatest, vertex)
    return TensionAlongTether(deployer, payload, least, greatest)


class TensionFormula:
    """How the tension is evaluated at many points at once, in NumPy (:func:`tension_of`);
    an engine may give a compiled evaluation of the same formula
    (:class:`tetherlift.engines.heyoka_tension.CompiledTension`).

    ``kinematics`` stands for ``length, speed, accel, m, rho, m2, n``: (N,) arrays, the rest
    of :func:`tension_terms`' arguments, one number per point.
    """

    def at_states(self, R, dth, alpha, dalpha, gamma, dgamma, *kinematics) -> TensionAlongTether:
        """At the states (the rows of Eq. (2) the tension depends on), (N,) arrays."""
        length, speed, accel, m, rho, m2, n = kinematics
        y = (R, None, None, dth, alpha, dalpha, gamma, dgamma)
        return tension_of(y, length, speed, accel, total_mass_kg=m, rho_kg_m=rho,
                          payload_mass_kg=m2, n_rad_s=n)  # fmt: skip

    def in_steps(self, tc: np.ndarray, which: np.ndarray, dt: np.ndarray, *kinematics):
        """At ``dt`` (N,) into the steps ``which`` (N,) of Taylor coefficients ``tc``
        (order + 1, 6, steps), a :class:`TensionAlongTether`."""
        return self.at_states(*_horner(tc[:, :, which], dt[None])[:, 0], *kinematics)


NUMPY_TENSION = TensionFormula()


Kinematics = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]


def law_kinematics(law: LengthLaw, parameters: Sequence[float]) -> Kinematics:
    """``t_s -> (l, dl/dt, d^2l/dt^2)`` on a segment of ``law`` with ``parameters``."""

    def kinematics(t_s):
        return (
            np.asarray(law.length(t_s, parameters, NUMPY_OPS), dtype=float) + 0.0 * t_s,
            np.asarray(law.speed(t_s, parameters, NUMPY_OPS), dtype=float) + 0.0 * t_s,
            law.acceleration(t_s, parameters) + 0.0 * t_s,
        )

    return kinematics


def fixed_kinematics(length_m: float) -> Kinematics:
    """``t_s -> (l_max, 0, 0)``: the tether held at a fixed length."""

    def kinematics(t_s):
        t_s = np.asarray(t_s, dtype=float)
        return np.full(t_s.shape, float(length_m)), np.zeros(t_s.shape), np.zeros(t_s.shape)

    return kinematics


@dataclass(frozen=True)
class Piece:
    """A stretch of a run integrated in one go, on which the length follows one formula.

    ``step_tau`` holds the integrator's step boundaries (dimensionless time, ascending; the
    first and last are the piece's ends), ``states(tau)`` its dense output as an (8, N)
    array, ``kinematics(t_s)`` the length, its rate and acceleration. ``on_steps(k)``, if
    given, returns ``(tau, states)`` at ``k`` equally spaced points of every step and the
    piece's end, faster than ``states`` on the same times (an engine's batched dense output).
    """

    step_tau: np.ndarray
    states: Callable[[np.ndarray], np.ndarray]
    kinematics: Kinematics
    on_steps: Callable[[int], tuple[np.ndarray, np.ndarray]] | None = None

    def sampled(self, points_per_step: int) -> tuple[np.ndarray, np.ndarray]:
        """``(tau, states)`` at ``points_per_step`` points of every step, and the end."""
        if self.on_steps is not None:
            return self.on_steps(points_per_step)
        tau = _fine_grid(self.step_tau, points_per_step)
        return tau, np.asarray(self.states(tau), dtype=float).reshape(8, -1)


def instant_piece(y0: np.ndarray, scheme: DeploymentScheme, span: Span) -> Piece:
    """A run released at its first instant (no integration step): its initial state alone,
    with the first segment's law (or the full length when there is no deployment)."""
    segments = scheme.segments(span)
    kinematics = (
        law_kinematics(scheme.law, segments[0].parameters)
        if segments
        else fixed_kinematics(span.lmax_m)
    )
    y0 = np.asarray(y0, dtype=float)
    return Piece(np.array([0.0]), lambda tau: np.repeat(y0[:, None], np.size(tau), 1), kinematics)


class RunTension(NamedTuple):
    """The tension over a run: least and greatest along the tether over the whole run, and at
    the deployer at the run's last instant (the release), N; and the run's slack margin, the
    least :func:`margin_ratio` from :func:`margin_from_s` to the end of the run
    (dimensionless), and when it occurs (s from the start of the run)."""

    min_N: float
    max_N: float
    at_end_N: float
    margin: float = math.nan
    margin_at_s: float = math.nan


#: The slack margin counts from the instant this fraction of the deployable length is out
#: (:func:`margin_from_s`): with ~10 m of tether the gravity-gradient tension is a fraction
#: of a newton, and the least tension of a run is set there whatever the rest of it does.
MARGIN_FROM_FRACTION = 0.01


def margin_from_s(scheme: DeploymentScheme, span: Span) -> float:
    """The instant from which the slack margin counts, s from the start of the run: the first
    time the deployed length reaches ``l_t0 + MARGIN_FROM_FRACTION (l_max - l_t0)``, 1 % of
    the deployable length (:data:`MARGIN_FROM_FRACTION`).

    A length, not a share of the deployment's duration: an exponential deployment spends half
    its time below 1 % of its length, where the tension's scale is a fraction of a newton.
    Found on the scheme's own law by bisection to the last bit of the time (the smallest
    float at which the law's length is at or above the target; a law that first reaches it
    between 65 equally spaced points of a segment, and leaves it again, is not seen). 0 with
    no deployment; the end of deployment if the law never reaches it (the tether is at
    ``l_max`` from then on).

    Parameters
    ----------
    scheme : DeploymentScheme
        The run's deployment.
    span : Span
        ``l_t0``, ``l_max`` (m) and the mean motion (rad/s).

    Returns
    -------
    float
        ``t_c``, s.
    """
    try:  # a sweep repeats a scheme over its other axes: each found once
        return _margin_from_s(scheme, span, MARGIN_FROM_FRACTION)
    except TypeError:  # a scheme that cannot be hashed (a plug-in's): found every time
        return _margin_from_s.__wrapped__(scheme, span, MARGIN_FROM_FRACTION)


@functools.lru_cache(maxsize=4096)
def _margin_from_s(scheme: DeploymentScheme, span: Span, fraction: float) -> float:
    """:func:`margin_from_s` with the fraction of the length given."""
    target = span.l0_m + fraction * max(span.lmax_m - span.l0_m, 0.0)
    start = 0.0
    for end, parameters in scheme.segments(span):

        def short(t_s, parameters=parameters) -> bool:
            return bool(scheme.law.length(t_s, parameters, NUMPY_OPS) < target)

        if not short(start):
            return start
        t = np.linspace(start, end, 65)
        # The 65 points in one call of the law: elementwise, each point's bits as alone.
        length = np.broadcast_to(scheme.law.length(t, parameters, NUMPY_OPS), t.shape)
        reached = np.flatnonzero(~(length < target))
        if reached.size:
            lo, hi = float(t[reached[0] - 1]), float(t[reached[0]])
            while lo < 0.5 * (lo + hi) < hi:
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if short(mid) else (lo, mid)
            return hi
        start = float(end)
    return start


def reduced_mass_kg(system: TetherSystem) -> float:
    """``m_r = m1 m2 / m``, kg (``m`` the total mass, tether included)."""
    return system.orbiter_mass_kg * system.payload_mass_kg / system.total_mass_kg


def margin_ratio(least_N, length_m, n_rad_s, reduced_mass_kg) -> np.ndarray:
    """The slack margin at an instant: the least tension along the tether over the
    gravity-gradient tension of the current length, ``3 n^2 l_t m_r`` (module docstring),
    dimensionless. 1 for a massless tether at rest on the local vertical of a circular orbit;
    ``m2 q2 / (l_t m_r)`` (slightly above 1) for one with mass, whose least tension is at the
    payload; below 0: slack.

    Parameters
    ----------
    least_N : array
        Least tension along the tether, N.
    length_m : array
        ``l_t``, m.
    n_rad_s, reduced_mass_kg : float or array
        The initial orbit's mean motion (rad/s) and ``m_r = m1 m2 / m`` (kg,
        :func:`reduced_mass_kg`).
    """
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        return np.asarray(least_N, dtype=float) / (
            3.0 * np.asarray(n_rad_s, dtype=float) ** 2 * np.asarray(length_m, dtype=float)
            * np.asarray(reduced_mass_kg, dtype=float)
        )  # fmt: skip


def _counted(ratio, tau, from_tau) -> np.ndarray:
    """``ratio`` where ``tau >= from_tau`` (the margin's part of the run), NaN before."""
    return np.where(np.asarray(tau) >= from_tau, ratio, math.nan)


def _least_located(tau, stretch, owner, ratio, evaluate, count: int):
    """Each owner's least ``ratio`` and its ``tau``, (count,) arrays (NaN: none counted).

    The least sample (every sample is an instant the ratio is exact at: the cut-off, each
    piece's ends, the integrator's points), then each sampled local minimum of the ratio
    itself within :data:`NEAR_BEST` of it refined on the dense output by :func:`_zoom_located`,
    as :func:`_extremes` refines the tension's. ``ratio``: NaN where not counted;
    ``evaluate(grid, chosen)``: ``-ratio`` at times ``grid`` (windows, points) near the
    samples ``chosen``, NaN where not counted. ``owner`` sorted; ``stretch`` the samples'
    pieces (no window leaves one)."""
    value, at = np.full(count, -np.inf), np.full(count, math.nan)
    scored = np.where(np.isfinite(ratio), -np.asarray(ratio, dtype=float), -np.inf)
    if tau.size:
        order = np.lexsort((-scored, owner))  # stable: the first of equal samples
        firsts = order[_starts(owner[order])]
        firsts = firsts[np.isfinite(scored[firsts])]
        value[owner[firsts]], at[owner[firsts]] = scored[firsts], tau[firsts]
        chosen = _near_best_extremes(scored, owner, tau, stretch)
        lo, hi = _windows(stretch, chosen)
        inside = lo < hi
        chosen, lo, hi = chosen[inside], lo[inside], hi[inside]
        if chosen.size:
            refined, where = _zoom_located(tau[lo], tau[hi], lambda grid: evaluate(grid, chosen))
            for r, v, x in zip(owner[chosen].tolist(), refined.tolist(), where.tolist(),
                               strict=True):  # fmt: skip
                if v > value[r]:
                    value[r], at[r] = v, x
    found = np.isfinite(value)
    return np.where(found, -value, math.nan), np.where(found, at, math.nan)


def _fine_grid(step_tau: np.ndarray, points_per_step: int) -> np.ndarray:
    steps = np.asarray(step_tau, dtype=float)
    if steps.size < 2 or steps[-1] <= steps[0]:
        return steps[:1]
    fractions = np.arange(points_per_step) / points_per_step
    inner = steps[:-1, None] + np.diff(steps)[:, None] * fractions
    return np.concatenate([inner.ravel(), steps[-1:]])


#: Sampled local extremes within this fraction of their run's sampled best are all refined
#: (two near-equal peaks can swap order once refined; every engine must find the same one).
NEAR_BEST = 1e-3
#: At most this many candidate extremes are refined per run and sign (the largest).
MAX_CANDIDATES = 4
#: The refinement: this many stages, each this many points between the previous stage's
#: best sample's neighbours (with 2 samples a step, the last stage's points are 1/512 of a
#: step apart).
ZOOM_STAGES, ZOOM_POINTS = 4, 9


def _starts(group: np.ndarray) -> np.ndarray:
    """Where each run of equal values in the sorted ``group`` begins (its first index)."""
    return np.flatnonzero(np.r_[True, group[1:] != group[:-1]])


def _near_best_extremes(
    scored: np.ndarray, group: np.ndarray, tau: np.ndarray, piece: np.ndarray
) -> np.ndarray:
    """Indices of the samples to refine: in each group (``group`` sorted), the local maxima
    of ``scored`` whose peak, estimated by the parabola through the sample and its neighbours
    in the same piece, is within :data:`NEAR_BEST` of the group's highest estimate; at most
    :data:`MAX_CANDIDATES` of them (the highest first). The first of a plateau counts.

    The estimate, not the sample, ranks them: a peak that falls between samples is sampled
    low by an amount that depends on where the samples land, and must not lose to a lower
    peak that happened to be sampled near its top."""
    if scored.size == 0:
        return np.zeros(0, dtype=int)
    first = np.r_[True, group[1:] != group[:-1]]
    last = np.r_[group[1:] != group[:-1], True]
    left = np.where(first, -np.inf, np.r_[-np.inf, scored[:-1]])
    right = np.where(last, -np.inf, np.r_[scored[1:], -np.inf])
    with np.errstate(invalid="ignore"):
        peaks = np.flatnonzero((scored > left) & (scored >= right))
    if peaks.size == 0:
        return peaks
    lo, hi = _windows(piece, peaks)
    inner = (lo < peaks) & (peaks < hi)
    estimate = scored[peaks].copy()
    if inner.any():
        p = peaks[inner]
        three = np.stack([p - 1, p, p + 1], axis=1)
        estimate[inner] = np.fmax(
            estimate[inner], _vertices(tau[three], scored[three], np.ones(p.size, dtype=int))
        )
    groups = group[peaks]
    starts = _starts(groups)
    best = np.repeat(np.maximum.reduceat(estimate, starts), np.diff(np.r_[starts, peaks.size]))
    with np.errstate(invalid="ignore"):
        near = estimate >= best - NEAR_BEST * np.maximum(np.abs(best), 1.0)
    peaks, estimate, groups = peaks[near], estimate[near], groups[near]
    order = np.lexsort((-estimate, groups))
    peaks, groups = peaks[order], groups[order]
    firsts = _starts(groups)
    rank = np.arange(peaks.size) - np.repeat(firsts, np.diff(np.r_[firsts, peaks.size]))
    return peaks[rank < MAX_CANDIDATES]


def _windows(piece: np.ndarray, chosen: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each chosen sample's neighbours in its own piece (itself at the piece's start or end):
    the refinement never crosses a kink of the length law."""
    n = piece.size
    lo = np.where((chosen > 0) & (piece[np.maximum(chosen - 1, 0)] == piece[chosen]),
                  chosen - 1, chosen)  # fmt: skip
    hi = np.where((chosen < n - 1) & (piece[np.minimum(chosen + 1, n - 1)] == piece[chosen]),
                  chosen + 1, chosen)  # fmt: skip
    return lo, hi


def _vertices(grid: np.ndarray, values: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Per row, the value at the vertex of the parabola through samples ``j - 1, j, j + 1``
    (``j`` inside the row), else the sample ``j`` itself."""
    return _vertex_points(grid, values, j)[0]


def _vertex_points(grid: np.ndarray, values: np.ndarray, j: np.ndarray):
    """:func:`_vertices`, and where each value is (the vertex's place, or the sample's)."""
    rows = np.arange(values.shape[0])
    inner = (j > 0) & (j < values.shape[1] - 1)
    k = np.clip(j, 1, values.shape[1] - 2)
    (x0, x1, x2), (f0, f1, f2) = ([a[rows, k + d] for d in (-1, 0, 1)] for a in (grid, values))
    # A vertex that is not finite (a flat or overflowing window) falls back to the sample.
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        d01, d21 = (f0 - f1) / (x0 - x1), (f2 - f1) / (x2 - x1)
        curvature = (d21 - d01) / (x2 - x0)  # half the second derivative
        slope = d01 + curvature * (x1 - x0)  # the parabola's slope at x1
        vertex = f1 - slope * slope / (4.0 * curvature)
        x_vertex = x1 - slope / (2.0 * curvature)
    good = inner & (curvature != 0.0) & np.isfinite(vertex)
    vertex = np.where(good, vertex, f1)
    x_vertex = np.where(good & np.isfinite(x_vertex), x_vertex, x1)
    return (np.where(inner, vertex, values[rows, j]), np.where(inner, x_vertex, grid[rows, j]))


def _zoom(lo: np.ndarray, hi: np.ndarray, evaluate: Callable[[np.ndarray], np.ndarray]):
    """The maximum of a function on each window ``[lo_c, hi_c]``: :data:`ZOOM_STAGES` stages
    of :data:`ZOOM_POINTS` points, each between the previous stage's best sample's
    neighbours, then the parabola through the finest three. ``evaluate(tau)`` takes and
    returns arrays (windows, points)."""
    return _zoom_located(lo, hi, evaluate)[0]


def _zoom_located(lo: np.ndarray, hi: np.ndarray, evaluate: Callable[[np.ndarray], np.ndarray]):
    """:func:`_zoom`, and where each maximum is (the best point's time, or its vertex's)."""
    best = np.full(lo.shape, -np.inf)
    where = np.full(lo.shape, math.nan)
    fractions = np.linspace(0.0, 1.0, ZOOM_POINTS)
    rows = np.arange(lo.size)
    for _ in range(ZOOM_STAGES):
        grid = lo[:, None] + (hi - lo)[:, None] * fractions
        values = evaluate(grid)
        j = np.argmax(np.where(np.isnan(values), -np.inf, values), axis=1)
        where = np.where(values[rows, j] > best, grid[rows, j], where)
        best = np.fmax(best, values[rows, j])
        lo = grid[rows, np.maximum(j - 1, 0)]
        hi = grid[rows, np.minimum(j + 1, ZOOM_POINTS - 1)]
    vertex, x_vertex = _vertex_points(grid, values, j)
    return np.fmax(best, vertex), np.where(vertex > best, x_vertex, where)


def _signed(tension: TensionAlongTether, sign: np.ndarray) -> np.ndarray:
    """``greatest_N`` where ``sign`` is +1 and ``-least_N`` where it is -1 (both maxima)."""
    return np.where(sign > 0, tension.greatest_N, -tension.least_N)


def _extremes(tau, piece, run, sampled, evaluate, runs: int) -> tuple[np.ndarray, np.ndarray]:
    """Every run's least and greatest tension: the samples' extremes (and any local extreme
    within :data:`NEAR_BEST` of them) refined on the dense output, by :func:`_zoom`.

    ``tau, piece, run``: the samples' times and owners (runs, then each run's pieces, in
    order); ``evaluate(tau, sample, sign)`` is the signed tension at times ``tau`` (windows,
    points) inside the piece of sample ``sample`` (one per window), near that sample.
    """
    least, greatest = np.full(runs, math.nan), np.full(runs, math.nan)
    if tau.size == 0:
        return least, greatest
    starts = _starts(run)
    chosen_all, signs = [], []
    for sign, out, field in ((-1.0, least, "least_N"), (1.0, greatest, "greatest_N")):
        scored = sign * getattr(sampled, field)
        out[run[starts]] = sign * np.maximum.reduceat(scored, starts)
        chosen = _near_best_extremes(scored, run, tau, piece)
        chosen_all.append(chosen)
        signs.append(np.full(chosen.size, sign))
    chosen, sign = np.concatenate(chosen_all), np.concatenate(signs)
    lo, hi = _windows(piece, chosen)
    inside = lo < hi
    chosen, sign, lo, hi = chosen[inside], sign[inside], lo[inside], hi[inside]
    if chosen.size:
        refined = _zoom(tau[lo], tau[hi], lambda grid: evaluate(grid, chosen, sign))
        for s, out in ((-1.0, least), (1.0, greatest)):
            mine = sign == s
            best = np.full(runs, -np.inf)
            np.fmax.at(best, run[chosen[mine]], refined[mine])
            out[:] = np.where(np.isfinite(best), s * np.fmax(s * out, best), out)
    return least, greatest


def run_tension(
    pieces: Sequence[Piece],
    system: TetherSystem,
    orbit: InitialOrbit,
    points_per_step: int = POINTS_PER_STEP,
    *,
    margin_from_s: float = 0.0,
) -> RunTension:
    """The tension's extremes over a run integrated as ``pieces`` (the scipy engine's).

    The least and greatest tension along the tether are evaluated at ``points_per_step`` points of
    every integrator step, from the integrator's own dense output; each sampled local extreme whose
    peak (the parabola through it and its neighbours) is within :data:`NEAR_BEST` of the best is
    then refined on the dense output (:func:`_zoom`, down to 1/512 of a step, then a parabola). The
    step is what the integrator needs to resolve the motion at its tolerance: on it the tension is a
    smooth, nearly polynomial function, and two samples a step, ranked by their parabolas, find
    every candidate peak; the extremes agree with 128 and 512 points per step to about 1e-10
    relative (``tests/tetherlift/test_tension.py``).

    At a kink of the length law (the start and end of deployment, a switch of rate) each side
    is evaluated with its own law: an instantaneous stop of the reel is an impulse, not a
    tension, and is not counted. :class:`TaylorPieces` does the same for many runs at once.

    The slack margin (:func:`margin_ratio`) is the least over the run from ``margin_from_s``
    (s from the start, :func:`margin_from_s`) to its end: the same samples and the instant
    ``margin_from_s`` itself (where the least often is, the ratio rising from there: exact,
    not a sample near it), with the ratio's own sampled minima refined as the tension's
    extremes are (:func:`_least_located`).
    """
    if not pieces:
        return RunTension(math.nan, math.nan, math.nan)
    n = orbit.mean_motion_rad_s
    samples = [piece.sampled(points_per_step) for piece in pieces]
    states = np.concatenate([states for _, states in samples], axis=1)
    kinematics = [p.kinematics(tau / n) for p, (tau, _) in zip(pieces, samples, strict=True)]
    length, speed, accel = (np.concatenate([k[i] for k in kinematics]) for i in range(3))
    sampled = tension_N(states, length, speed, accel, system, orbit)
    owner = np.concatenate([np.full(tau.size, i) for i, (tau, _) in enumerate(samples)])
    tau = np.concatenate([tau for tau, _ in samples])

    def evaluate(grid, chosen, sign):
        out = np.empty(grid.shape)
        for c in range(grid.shape[0]):
            piece = pieces[owner[chosen[c]]]
            y = np.asarray(piece.states(grid[c]), dtype=float).reshape(8, -1)
            local = tension_N(y, *piece.kinematics(grid[c] / n), system, orbit)
            out[c] = _signed(local, sign[c])
        return out

    least, greatest = _extremes(tau, owner, np.zeros(tau.size, dtype=int), sampled, evaluate, 1)

    m_r, from_tau = reduced_mass_kg(system), n * margin_from_s

    def ratio_at(piece: Piece, grid: np.ndarray) -> np.ndarray:
        y = np.asarray(piece.states(grid), dtype=float).reshape(8, -1)
        kinematics = piece.kinematics(grid / n)
        local = tension_N(y, *kinematics, system, orbit)
        return _counted(margin_ratio(local.least_N, kinematics[0], n, m_r), grid, from_tau)

    ratio = _counted(margin_ratio(sampled.least_N, length, n, m_r), tau, from_tau)
    for i, piece in enumerate(pieces):  # the cut-off instant, in the piece that holds it
        mine = np.flatnonzero(owner == i)
        if piece.step_tau[0] <= from_tau < piece.step_tau[-1]:
            if not np.any(tau[mine] == from_tau):
                at = mine[0] + int(np.searchsorted(tau[mine], from_tau))
                value = ratio_at(piece, np.array([from_tau]))
                tau, owner, ratio = (np.insert(tau, at, from_tau), np.insert(owner, at, i),
                                     np.insert(ratio, at, value))  # fmt: skip
            break

    def evaluate_margin(grid, chosen):
        rows = zip(chosen.tolist(), grid, strict=True)
        return -np.stack([ratio_at(pieces[owner[c]], row) for c, row in rows])

    margin, at = _least_located(tau, owner, np.zeros(tau.size, dtype=int), ratio,
                                evaluate_margin, 1)  # fmt: skip
    return RunTension(float(least[0]), float(greatest[0]), float(sampled.deployer_N[-1]),
                      float(margin[0]), float(at[0] / n))  # fmt: skip


def _horner(tc: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """``sum_k tc[k] dt^k``: ``tc`` (order + 1, rows, S), ``dt`` (points, S) -> (rows,
    points, S). One row and one order at a time over every step and point, steps innermost:
    long contiguous loops, each coefficient read once (memory traffic, not arithmetic, is
    the cost)."""
    out = np.empty((tc.shape[1], *dt.shape))
    if out.size < 65536:  # small: all rows at once (fewer NumPy calls)
        out[...] = tc[-1][:, None, :]
        for k in range(tc.shape[0] - 2, -1, -1):
            out *= dt
            out += tc[k][:, None, :]
        return out
    for row in range(tc.shape[1]):
        acc = out[row]
        acc[...] = tc[-1, row]
        for k in range(tc.shape[0] - 2, -1, -1):
            acc *= dt
            acc += tc[k, row]
    return out
