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
import weakref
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


#: The states the tension depends on: R, theta', alpha, alpha', gamma, gamma' (not R', theta).
_TENSION_ROWS = np.array([0, 3, 4, 5, 6, 7])


#: Blocks of steps no longer in use, by shape, kept for the next record: fresh memory costs
#: its page faults on first touch, most of what recording a step costs. Scratch memory,
#: not results: a block is written before it is read.
_SPARE_BLOCKS: dict[tuple[int, ...], list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}
#: At most this many per shape (2 MB each with heyoka's order 15).
MAX_SPARE_BLOCKS = 8


def _give_back(shape: tuple[int, ...], tc, pieces, times) -> None:
    spare = _SPARE_BLOCKS.setdefault(shape, [])
    for block in zip(tc, pieces, times, strict=True):
        if len(spare) < MAX_SPARE_BLOCKS:
            spare.append(block)


class _StepBuffer:
    """Steps of one order and lane count: each step's Taylor coefficients, copied whole in
    heyoka's own layout into blocks of ``records_per_block`` steps of every lane (``(records,
    8, order + 1, lanes)``: one plain copy per step inside the integration loop, nothing moved
    as the record grows; the two rows the tension does not need are dropped when evaluated).
    Step ``b`` of lane ``j`` is entry ``b * lanes + j``."""

    #: Lane-steps per block (2 MB with heyoka's order 15), evaluated together: their partial
    #: sums stay in the cache. A block holds ``LANE_STEPS // lanes`` records (at most 256).
    LANE_STEPS = 2048

    def __init__(
        self, terms: int, lanes: int, before_growing: Callable[[], None] | None = None
    ) -> None:
        self.terms, self.lanes, self.size = terms, lanes, 0
        self.records_per_block = max(self.LANE_STEPS // max(lanes, 8), 1)
        #: Called when every block is full, before a new one is made (it may compact this
        #: buffer: :meth:`TaylorPieces._before_growing`). Held weakly: a buffer must not keep
        #: its owner alive (a cycle waits for the collector, and its blocks with it).
        self._before_growing = None if before_growing is None else weakref.WeakMethod(
            before_growing
        )  # fmt: skip
        self._tc: list[np.ndarray] = []  # (records, 8, terms, lanes) each
        self._pieces: list[np.ndarray] = []  # (records, lanes)
        self._times: list[np.ndarray] = []  # (records, 2, lanes): steps' starts, lengths
        self._records = 0
        self._shape = (self.records_per_block, terms, lanes)
        weakref.finalize(self, _give_back, self._shape, self._tc, self._pieces, self._times)

    def append(self, piece, start, h, tc) -> None:
        """One step of every lane: ``pieces, starts, lengths`` (lanes,), ``tc`` (8, order + 1,
        lanes), all copied. Called after every integrator step: kept cheap."""
        times = self._record(piece, tc)
        times[0] = start
        times[1] = h

    def append_live(self, piece, end, h, tc) -> None:
        """:meth:`append` of a step given by its ``end`` (its start is ``end - h``), from an
        integrator's own arrays, read as they are now."""
        times = self._record(piece, tc)
        np.subtract(end, h, out=times[0])
        times[1] = h

    def _record(self, piece, tc) -> np.ndarray:
        """A new record with ``piece`` and ``tc`` copied in; its (start, length) row, to fill."""
        if self._records == len(self._tc) * self.records_per_block:  # every block full
            hook = None if self._before_growing is None else self._before_growing()
            if hook is not None:
                hook()
            if self._records == len(self._tc) * self.records_per_block:
                self._new_block()
        block, i = divmod(self._records, self.records_per_block)
        self._tc[block][i] = tc
        self._pieces[block][i] = piece
        self._records += 1
        self.size += self.lanes
        return self._times[block][i]

    def _new_block(self) -> None:
        try:
            tc, pieces, times = _SPARE_BLOCKS.get(self._shape, []).pop()
        except IndexError:
            tc = np.empty((self.records_per_block, 8, self.terms, self.lanes))
            pieces = np.empty((self.records_per_block, self.lanes), dtype=np.int64)
            times = np.empty((self.records_per_block, 2, self.lanes))
        self._tc.append(tc)
        self._pieces.append(pieces)
        self._times.append(times)

    @property
    def nbytes(self) -> int:
        """The memory its blocks hold, bytes."""
        per_record = (8 * self.terms + 3) * self.lanes * 8
        return len(self._tc) * self.records_per_block * per_record

    def keep_only(self, flat: np.ndarray) -> None:
        """Keep the steps ``flat`` (recording order, ascending) and drop every other, packed
        ``lanes`` to a record in their order (a step's lane is where it is kept, nothing
        more): the memory of the dropped steps is given back."""
        flat = np.asarray(flat, dtype=np.int64)
        record, lane = np.divmod(flat, self.lanes)
        block, row = np.divmod(record, self.records_per_block)
        tc = np.empty((flat.size, 8, self.terms))
        piece, start, h = (np.empty(flat.size, dtype=t) for t in (np.int64, float, float))
        for b in np.unique(block).tolist():
            mine = np.flatnonzero(block == b)
            r, j = row[mine], lane[mine]
            tc[mine] = self._tc[b][r, :, :, j]
            piece[mine] = self._pieces[b][r, j]
            start[mine], h[mine] = self._times[b][r, 0, j], self._times[b][r, 1, j]
        old = (list(self._tc), list(self._pieces), list(self._times))
        for parts in (self._tc, self._pieces, self._times):
            parts.clear()  # in place: the finalizer gives back what these lists hold
        _give_back(self._shape, *old)
        lanes, per_block = self.lanes, self.records_per_block * self.lanes
        self._records = -(-flat.size // lanes)
        self.size = self._records * lanes
        for first in range(0, flat.size, per_block):
            self._new_block()
            part = slice(first, min(first + per_block, flat.size))
            n = part.stop - part.start
            records = -(-n // lanes)
            padded = records * lanes
            block_tc, block_pieces, block_times = self._tc[-1], self._pieces[-1], self._times[-1]
            entries = np.zeros((padded, 8, self.terms))
            entries[:n] = tc[part]
            block_tc[:records] = entries.reshape(records, lanes, 8, self.terms).transpose(
                0, 2, 3, 1
            )
            column = np.full(padded, -1, dtype=np.int64)  # padding: no step
            column[:n] = piece[part]
            block_pieces[:records] = column.reshape(records, lanes)
            for which, values in ((0, start), (1, h)):
                column = np.zeros(padded)
                column[:n] = values[part]
                block_times[:records, which] = column.reshape(records, lanes)

    def _column(self, parts: list[np.ndarray]) -> np.ndarray:
        if not parts:
            return np.zeros(0)
        whole = np.concatenate(parts)[: self._records]
        return whole.ravel()

    @property
    def piece(self) -> np.ndarray:
        """Each step's piece (negative: not recorded), in recording order."""
        return self._column(self._pieces).astype(np.int64, copy=False)

    @property
    def start(self) -> np.ndarray:
        return self._column([t[:, 0] for t in self._times])

    @property
    def h(self) -> np.ndarray:
        return self._column([t[:, 1] for t in self._times])

    def coefficients(self, flat: np.ndarray) -> np.ndarray:
        """``(order + 1, 6, M)``: the coefficients of steps ``flat`` (recording order)."""
        record, lane = np.divmod(flat, self.lanes)
        block, row = np.divmod(record, self.records_per_block)
        out = np.empty((flat.size, 8, self.terms))
        for b in np.unique(block):
            mine = np.flatnonzero(block == b)
            out[mine] = self._tc[b][row[mine], :, :, lane[mine]]
        return out[:, _TENSION_ROWS].transpose(2, 1, 0)

    def evaluate_all(self, dt: np.ndarray) -> np.ndarray:
        """States ``(6, points, size)`` at ``dt`` (points, size) into every step recorded."""
        steps, lanes = self._records, self.lanes
        out = np.empty((len(_TENSION_ROWS), dt.shape[0], steps, lanes))
        dt = dt.reshape(dt.shape[0], steps, 1, lanes)
        for b, block in enumerate(self._tc):
            lo = b * self.records_per_block
            hi = min(lo + self.records_per_block, steps)
            tc = block[: hi - lo]
            for p in range(dt.shape[0]):
                x = dt[p, lo:hi]
                if not x.any():  # at the step's start: the state itself
                    out[:, p, lo:hi] = tc[:, _TENSION_ROWS, 0, :].transpose(1, 0, 2)
                    continue
                acc = tc[:, :, -1, :].copy()
                for k in range(self.terms - 2, -1, -1):
                    acc *= x
                    acc += tc[:, :, k, :]
                out[:, p, lo:hi] = acc[:, _TENSION_ROWS].transpose(1, 0, 2)
        return out.reshape(len(_TENSION_ROWS), dt.shape[0], steps * lanes)


class TaylorPieces:
    """Many runs' Taylor integrations, step by step, for their tension in one evaluation.

    A *piece* is a stretch of one run on which the length follows one formula (a deployment
    segment, the wait at full length); each run's pieces are added in time order (the runs
    of a batch may interleave). Each step keeps its start, length and normalised Taylor
    coefficients (heyoka's ``tc``: the state at ``start + dt`` is ``sum_k tc[:, k] dt^k``),
    a batch integrator's lanes all in one record, so the dense output of a whole task of
    runs is a few arrays and :meth:`tension` evaluates it at once, by the rule of
    :func:`run_tension`. Memory is bounded whatever the runs: a run is evaluated on chunks of
    :data:`STEPS_PER_CHUNK` of its steps, and past :data:`MAX_RECORDED_BYTES` the complete
    chunks are evaluated early and their steps dropped (the results do not depend on when).
    """

    def __init__(self, formula: TensionFormula = NUMPY_TENSION) -> None:
        self.formula = formula  #: how the tension is evaluated at many points
        self._runs: list[tuple[TetherSystem, InitialOrbit]] = []
        self._margin_from_s: list[float] = []  # each run's :func:`margin_from_s`
        self._pieces: list[list] = []  # [run, law or None, parameters, end]
        self._buffers: dict[tuple[int, int], _StepBuffer] = {}  # by (coefficients, lanes)
        self._stepped: set[int] = set()  # runs with a step recorded (scalar records only)
        # Chunks of a run evaluated early (:meth:`_before_growing`) and their steps dropped:
        self._consumed: dict[int, int] = {}  # run -> its steps dropped
        self._chunks_done: dict[int, int] = {}  # run -> its chunks evaluated
        #: run -> (least, greatest, margin, its tau) so far
        self._partial: dict[int, tuple[float, float, float, float]] = {}
        self._check_at = MAX_RECORDED_BYTES  # the memory at which to look again

    def add_run(self, system: TetherSystem, orbit: InitialOrbit, margin_from_s: float = 0.0) -> int:
        """A new run (its number): its masses, its orbit and the instant its slack margin
        counts from (s from its start, :func:`margin_from_s`)."""
        self._runs.append((system, orbit))
        self._margin_from_s.append(float(margin_from_s))
        return len(self._runs) - 1

    def add_piece(self, run: int, law: LengthLaw | None, parameters: Sequence[float]) -> int:
        """A new piece of ``run`` (``law=None``: held at full length); its number."""
        self._pieces.append([run, law, tuple(float(p) for p in parameters), math.nan])
        return len(self._pieces) - 1

    def _buffer(self, tc: np.ndarray) -> _StepBuffer:
        shape = tc.shape[-2:]  # (order + 1, lanes)
        if shape not in self._buffers:
            self._buffers[shape] = _StepBuffer(*shape, before_growing=self._before_growing)
        return self._buffers[shape]

    def _before_growing(self) -> None:
        """A buffer is full: past :data:`MAX_RECORDED_BYTES`, evaluate every chunk of every
        run that is complete (:func:`_chunks`) and keep only the steps still needed, so the
        memory does not grow with the runs' length. Which chunks a run has depends on its
        steps alone, not on when this happens: the results are the same."""
        held = sum(b.nbytes for b in self._buffers.values())
        if held < self._check_at:
            return
        _fold(self)
        held = sum(b.nbytes for b in self._buffers.values())
        self._check_at = max(MAX_RECORDED_BYTES, int(1.25 * held))

    def add_step(self, piece: int, start: float, h: float, tc: np.ndarray) -> None:
        """One step of one run: ``tc`` (8, order + 1), copied."""
        if h > 0.0:
            tc = np.asarray(tc, dtype=float)[:, :, None]
            self._buffer(tc).append((piece,), np.array([start]), np.array([h]), tc)
            self._stepped.add(self._pieces[piece][0])

    def add_steps(self, pieces: np.ndarray, start: np.ndarray, h: np.ndarray, tc) -> None:
        """One step of every lane of a batch integrator: ``tc`` (8, order + 1, lanes) and the
        lanes' ``pieces``, ``start`` and ``h``, all copied; a lane whose piece is negative, or
        whose step is empty, is not recorded."""
        self._buffer(tc).append(pieces, start, h, tc)

    def step_recorder(
        self, pieces: np.ndarray, end: np.ndarray, h: np.ndarray, tc: np.ndarray
    ) -> Callable[..., bool]:
        """A callback for a batch integrator's steps: each call records one step of every lane,
        as :meth:`add_steps` would (start ``end - h``), reading the lanes' ``pieces``, the
        step's ``end`` and length ``h`` and its coefficients ``tc`` as they are at the call.
        Given the integrator's own arrays (views it updates in place after each step), a step
        costs a few copies and no lookups: it runs after every step. Returns True (go on)."""
        append = self._buffer(tc).append_live

        def record(*_) -> bool:
            append(pieces, end, h, tc)
            return True

        return record

    def add_point(self, run: int, law, parameters, tau: float, y: np.ndarray) -> None:
        """A run that took no step (released at its first instant): its state at ``tau``
        (a "step" of length 0 with one coefficient)."""
        piece = self.add_piece(run, law, parameters)
        y = np.asarray(y, dtype=float)[:, None, None]
        self._buffer(y).append((piece,), np.array([tau]), np.array([0.0]), y)
        self.end_piece(piece, tau)

    def has_steps(self, run: int) -> bool:
        """Whether a step of ``run`` was recorded by :meth:`add_step`."""
        return run in self._stepped

    def end_piece(self, piece: int, end: float) -> None:
        """The piece ends at ``end`` (the last step's end, or the release inside it)."""
        self._pieces[piece][3] = end

    def tension(self, points_per_step: int = POINTS_PER_STEP) -> list[RunTension]:
        """Every run's :class:`RunTension`, in run order (the rule of :func:`run_tension`, on
        each chunk of :data:`STEPS_PER_CHUNK` steps of a run: one, unless it is long)."""
        return _taylor_tension(self, points_per_step)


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


class _Steps(NamedTuple):
    """A :class:`TaylorPieces`' steps, sorted by run, piece and time; each is step ``flat``
    of buffer ``group``."""

    piece: np.ndarray  # (S,)
    start: np.ndarray  # (S,)
    h: np.ndarray  # (S,)
    group: np.ndarray  # (S,): which buffer
    flat: np.ndarray  # (S,): the step's place in its buffer
    buffers: list[_StepBuffer]

    def at(self, dt: np.ndarray, which: np.ndarray | None = None) -> np.ndarray:
        """States (6, points, S) at ``dt`` (points, S) into every step, or (6, points, M)
        into the steps ``which`` (a few: their coefficients gathered)."""
        if which is not None:
            return _horner(self.coefficients(which), dt)
        which = np.arange(self.piece.size)
        out = np.empty((len(_TENSION_ROWS), dt.shape[0], which.size))
        for g, buffer in enumerate(self.buffers):
            mine = np.flatnonzero(self.group[which] == g)
            flat = self.flat[which[mine]]
            if mine.size == which.size and flat.size > buffer.size // 2:
                # Most steps: evaluate all in place (no gather), then put them in order.
                grid = np.zeros((dt.shape[0], buffer.size))
                grid[:, flat] = dt
                states = buffer.evaluate_all(grid)
                for row in range(states.shape[0]):
                    np.take(states[row], flat, axis=1, out=out[row])
            else:
                out[:, :, mine] = _horner(buffer.coefficients(flat), dt[:, mine])
        return out

    def coefficients(self, which: np.ndarray) -> np.ndarray:
        """``(order + 1, 6, M)``: the coefficients of the steps ``which``, of the highest order
        recorded (a lower order padded with zeros, which leave Horner's sums exact)."""
        terms = max(buffer.terms for buffer in self.buffers)
        out = np.zeros((terms, len(_TENSION_ROWS), which.size))
        for g, buffer in enumerate(self.buffers):
            mine = np.flatnonzero(self.group[which] == g)
            if mine.size:
                out[: buffer.terms, :, mine] = buffer.coefficients(self.flat[which[mine]])
        return out


def _steps_of(table: TaylorPieces, run_of_piece: np.ndarray) -> _Steps:
    """All steps recorded, sorted."""
    buffers = list(table._buffers.values())
    piece, start, h = (np.concatenate([getattr(b, name) for b in buffers])
                       for name in ("piece", "start", "h"))  # fmt: skip
    group = np.concatenate([np.full(b.size, g) for g, b in enumerate(buffers)])
    flat = np.concatenate([np.arange(b.size) for b in buffers])
    point = np.concatenate([np.full(b.size, b.terms == 1) for b in buffers])
    # A step, or a point (a run released at its first instant: h = 0, one coefficient).
    kept = np.flatnonzero((piece >= 0) & ((h > 0.0) | point))
    # By run, then piece (a run's pieces are numbered in time order), then time: a piece's
    # steps are recorded in time order, so a stable sort on (run, piece) is enough (a fifth of
    # the cost of sorting on time as well, checked here; otherwise sorted on all three).
    owner = piece[kept]
    kept = kept[np.argsort(run_of_piece[owner] * len(run_of_piece) + owner, kind="stable")]
    same_piece = piece[kept[1:]] == piece[kept[:-1]]
    if np.any(same_piece & (start[kept[1:]] < start[kept[:-1]])):
        kept = kept[np.lexsort((start[kept], piece[kept], run_of_piece[piece[kept]]))]
    return _Steps(piece[kept], start[kept], h[kept], group[kept], flat[kept], buffers)


#: A run's tension is evaluated on chunks of this many of its steps (the first chunk its first
#: steps, each next one from the last step of the one before), and its extremes are the
#: chunks' extremes: a run of fewer steps (every run of the paper's studies) is one chunk, as
#: it always was; a longer one is evaluated chunk by chunk as it goes, its steps dropped,
#: so that its memory does not grow with it.
STEPS_PER_CHUNK = 1024
#: The recorded steps of a :class:`TaylorPieces` may take this much memory (bytes) before the
#: complete chunks are evaluated and their steps dropped (a step of one lane: about 1 kB).
MAX_RECORDED_BYTES = 64 << 20


class _Chunks(NamedTuple):
    """The steps of some chunks, in order: run, chunk, time (``steps`` a selection of a
    :class:`_Steps`, a step at a chunk's start repeated from the chunk before)."""

    steps: _Steps
    of_chunk: np.ndarray  # (S,): the chunk of each step, numbered 0.. in order
    run: np.ndarray  # (G,): the run of each chunk
    chunk: np.ndarray  # (G,): its number in its run
    end: np.ndarray  # (S,): the end of each step's piece in its chunk (inf: goes on after)


def _per_run(table: TaylorPieces, counts: dict[int, int]) -> np.ndarray:
    """``counts`` (run -> a count, 0 where absent) as an array over the table's runs: looked
    up for every step at once by indexing, not one dictionary lookup a step."""
    out = np.zeros(len(table._runs), dtype=np.int64)
    if counts:
        out[np.fromiter(counts, dtype=np.int64)] = np.fromiter(counts.values(), dtype=np.int64)
    return out


def _numbers(table: TaylorPieces, run: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each held step's number in its run (counting the steps dropped before), and its run's
    count of steps so far (``run``: the steps' runs, sorted)."""
    starts = _starts(run)
    counts = np.diff(np.r_[starts, run.size])
    consumed = _per_run(table, table._consumed)[run[starts]]
    index = np.arange(run.size) - np.repeat(starts, counts) + np.repeat(consumed, counts)
    return index, np.repeat(consumed + counts, counts)


def _chunks(
    table: TaylorPieces, steps: _Steps, run_of_piece: np.ndarray, complete: bool
) -> _Chunks:
    """The chunks of the steps held (``steps``: sorted by :func:`_steps_of`): every chunk not
    evaluated yet, or only those ``complete`` (a step after them recorded: the ends of their
    pieces inside them are known)."""
    size = STEPS_PER_CHUNK
    run = run_of_piece[steps.piece]
    index, total = _numbers(table, run)
    repeated = np.flatnonzero(((index + 1) % size == 0) & (index + 1 < total))
    pick = np.r_[np.arange(run.size), repeated]
    chunk = np.r_[index // size, (index[repeated] + 1) // size]
    done = _per_run(table, table._chunks_done)[run[pick]]
    keep = chunk >= done
    if complete:
        keep &= total[pick] >= (chunk + 1) * size + 1
    pick, chunk = pick[keep], chunk[keep]
    order = np.lexsort((pick, chunk, run[pick]))
    pick, chunk = pick[order], chunk[order]
    first = np.r_[True, (run[pick][1:] != run[pick][:-1]) | (chunk[1:] != chunk[:-1])]
    first = first[: pick.size]  # none when nothing is picked
    # Each piece's last step held (its number in its run): the piece's end is in the chunk
    # that holds that step; in the chunks before, the piece goes on.
    last = np.full(len(table._pieces), -1, dtype=np.int64)
    np.maximum.at(last, steps.piece, index)
    ends = np.array([p[3] for p in table._pieces], dtype=float)
    piece = steps.piece[pick]
    end = np.where(last[piece] < (chunk + 1) * size, ends[piece], math.inf)
    chosen = _Steps(*(getattr(steps, f)[pick] for f in ("piece", "start", "h", "group", "flat")),
                    steps.buffers)  # fmt: skip
    return _Chunks(chosen, np.cumsum(first) - 1, run[pick][first], chunk[first], end)


def _taylor_tension(table: TaylorPieces, k: int) -> list[RunTension]:
    count = len(table._runs)
    least, greatest = np.full(count, math.nan), np.full(count, math.nan)
    at_end = np.full(count, math.nan)
    margin, margin_tau = np.full(count, math.nan), np.full(count, math.nan)
    for run, (low, high, m, m_tau) in table._partial.items():
        least[run], greatest[run], margin[run], margin_tau[run] = low, high, m, m_tau
    n = np.array([o.mean_motion_rad_s for _, o in table._runs])
    if any(b.size for b in table._buffers.values()):
        constants = _RunConstants(table)
        steps = _steps_of(table, constants.run_of_piece)
        if steps.piece.size:
            chunks = _chunks(table, steps, constants.run_of_piece, complete=False)
            low, high, end, m, m_tau = _evaluate(constants, chunks, k)
            np.fmin.at(least, chunks.run, low)
            np.fmax.at(greatest, chunks.run, high)
            _keep_least(margin, margin_tau, chunks.run, m, m_tau)
            last = np.r_[chunks.run[1:] != chunks.run[:-1], True]  # a run's last chunk
            at_end[chunks.run[last]] = end[last]
    # As Python floats once for all runs (IEEE division, the same bits as one run at a time).
    columns = (least, greatest, at_end, margin, margin_tau / n)
    return [RunTension(*row) for row in zip(*(c.tolist() for c in columns), strict=True)]


def _keep_least(value: np.ndarray, at: np.ndarray, run, new, new_at) -> None:
    """``value[r], at[r]`` become ``new, new_at`` of each entry of run ``r`` below them (or
    where they are NaN): the least margin over a run's chunks, with where it is."""
    for r, v, a in zip(np.asarray(run).tolist(), np.asarray(new).tolist(),
                       np.asarray(new_at).tolist(), strict=True):  # fmt: skip
        if math.isfinite(v) and not (value[r] <= v):
            value[r], at[r] = v, a


def _fold(table: TaylorPieces) -> None:
    """Evaluate every complete chunk not evaluated yet, keep its run's extremes, and drop the
    steps no chunk needs any more (a run keeps the last step of its last chunk evaluated: the
    next chunk starts there); every buffer is compacted to the steps it still needs."""
    constants = _RunConstants(table)
    steps = _steps_of(table, constants.run_of_piece)
    run = constants.run_of_piece[steps.piece]
    index, _ = _numbers(table, run)
    if steps.piece.size:
        chunks = _chunks(table, steps, constants.run_of_piece, complete=True)
        if chunks.run.size:
            low, high, _, margin, margin_tau = _evaluate(constants, chunks, POINTS_PER_STEP)
            for r, chunk, a, b, m, m_tau in zip(
                chunks.run.tolist(), chunks.chunk.tolist(), low.tolist(), high.tolist(),
                margin.tolist(), margin_tau.tolist(), strict=True,
            ):  # fmt: skip
                was = table._partial.get(r, (math.nan, math.nan, math.nan, math.nan))
                least = (m, m_tau) if math.isfinite(m) and not (was[2] <= m) else was[2:]
                table._partial[r] = (float(np.fmin(was[0], a)), float(np.fmax(was[1], b)),
                                     *least)  # fmt: skip
                table._chunks_done[r] = max(table._chunks_done.get(r, 0), chunk + 1)
                table._consumed[r] = table._chunks_done[r] * STEPS_PER_CHUNK - 1
    kept_from = _per_run(table, table._consumed)[run]
    needed = index >= kept_from
    for g, buffer in enumerate(steps.buffers):
        buffer.keep_only(np.sort(steps.flat[needed & (steps.group == g)]))


def _evaluate(constants: _RunConstants, chunks: _Chunks, k: int):
    """Each chunk's least and greatest tension, the deployer's at its last sample, and its
    least slack margin and where (tau), (G,) arrays each: :func:`run_tension`'s rule on the
    chunk's steps."""
    steps, group, end = chunks.steps, chunks.of_chunk, chunks.end
    count = chunks.run.size
    # Samples: k per step inside its piece, and each piece's end (in its last step).
    dt = steps.h[:, None] * (np.arange(k) / k)
    with np.errstate(invalid="ignore"):
        valid = steps.start[:, None] + dt < end[:, None]
    boundary = (steps.piece[1:] != steps.piece[:-1]) | (group[1:] != group[:-1])
    last = np.flatnonzero(np.r_[boundary, True])
    last = last[np.isfinite(end[last])]
    inner = steps.at(np.ascontiguousarray(dt.T))  # (6, k, S)
    ends = steps.at((end[last] - steps.start[last])[None], last)  # (6, 1, L)
    # Every sample in time order: a step's k points, then (the last step) the piece's end.
    slots = np.zeros((steps.piece.size, k + 1), dtype=bool)
    slots[:, :k] = valid
    slots[last, k] = True
    states = np.empty((len(_TENSION_ROWS), steps.piece.size, k + 1))
    states[:, :, :k] = inner.transpose(0, 2, 1)
    states[:, last, k] = ends[:, 0, :]
    # (6, N), row by row (a mask across the last two axes would give the rows strided, and
    # every later use of a row would gather it again).
    states = np.take(states.reshape(len(_TENSION_ROWS), -1), np.flatnonzero(slots), axis=1)
    times = np.empty((steps.piece.size, k + 1))
    times[:, :k] = steps.start[:, None] + dt
    times[last, k] = end[last]
    tau = times[slots]
    step = np.repeat(np.arange(steps.piece.size), k + 1)[slots.ravel()]
    piece = steps.piece[step]
    owner = group[step]  # the chunk of each sample
    # A chunk's pieces, each its own stretch: no refinement window leaves one.
    stretch = owner * len(constants.run_of_piece) + piece
    kinematics = constants.kinematics(tau, piece)
    sampled = constants.formula.at_states(*states, *kinematics)

    # A point near sample i lies in its step, or the previous or next step (samples are a
    # fraction of a step apart, and the windows never leave the piece). The three steps'
    # coefficients are gathered once for all the refinement's stages (one gathering for each
    # set of chosen samples: the tension's extremes, the margin's).
    def near_tension(near: dict, grid, chosen, step):
        if "steps" not in near:
            s = step[chosen]
            three = np.stack([np.maximum(s - 1, 0), s, np.minimum(s + 1, steps.piece.size - 1)])
            near["steps"], near["coefficients"] = three, steps.coefficients(three.ravel())
        three, column = near["steps"], np.arange(chosen.size)[:, None]
        s = three[1][:, None]
        which = np.where(
            grid < steps.start[s], 0, np.where(grid > steps.start[s] + steps.h[s], 2, 1)
        )
        at = three[which, column].ravel()
        dt = grid.ravel() - steps.start[at]
        index = (which * chosen.size + column).ravel()  # into the gathered coefficients
        owners = np.repeat(steps.piece[step[chosen]], grid.shape[1])
        return constants.in_steps(near["coefficients"], index, dt, grid.ravel(), owners), owners

    near_extremes: dict[str, np.ndarray] = {}

    def evaluate(grid, chosen, sign):
        local, _ = near_tension(near_extremes, grid, chosen, step)
        return _signed(local, np.repeat(sign, grid.shape[1])).reshape(grid.shape)

    least, greatest = _extremes(tau, stretch, owner, sampled, evaluate, count)
    at_end = np.full(count, math.nan)
    ends_of = np.r_[owner[1:] != owner[:-1], True]
    at_end[owner[ends_of]] = sampled.deployer_N[ends_of]

    # The slack margin: the same samples, and each run's cut-off instant in the step that
    # holds it (unless a sample is there), in time order.
    run_of_piece, from_tau = constants.run_of_piece, constants.margin_from_tau

    def ratio_of(tension: TensionAlongTether, length, grid, pieces) -> np.ndarray:
        run = run_of_piece[pieces]
        ratio = margin_ratio(tension.least_N, length, constants.n[run], constants.m_r[run])
        return _counted(ratio, grid, from_tau[run])

    ratio = ratio_of(sampled, kinematics[0], tau, piece)
    cut = from_tau[run_of_piece[steps.piece]]  # (S,)
    same_next = (steps.piece[1:] == steps.piece[:-1]) & (group[1:] == group[:-1])
    following = np.where(np.r_[same_next, False], np.r_[steps.start[1:], math.inf],
                         np.where(np.isfinite(end), end, steps.start + steps.h))  # fmt: skip
    with np.errstate(invalid="ignore"):
        holds = (steps.start <= cut) & (cut < following)
        holds &= ~np.any((times[:, :k] == cut[:, None]) & valid, axis=1)
    cuts = np.flatnonzero(holds)
    step_m, tau_m, owner_m, stretch_m = step, tau, owner, stretch
    if cuts.size:
        at_cut = steps.at((cut[cuts] - steps.start[cuts])[None], cuts)[:, 0, :]  # (6, C)
        local = constants.tension(at_cut, cut[cuts], steps.piece[cuts])
        value = ratio_of(local, constants.kinematics(cut[cuts], steps.piece[cuts])[0],
                         cut[cuts], steps.piece[cuts])  # fmt: skip
        first = np.r_[0, np.cumsum(slots.sum(axis=1))[:-1]]  # each step's first sample
        where = first[cuts] + np.sum((times[cuts, :k] < cut[cuts, None]) & valid[cuts], axis=1)
        step_m = np.insert(step, where, cuts)
        tau_m, ratio = np.insert(tau, where, cut[cuts]), np.insert(ratio, where, value)
        owner_m = group[step_m]
        stretch_m = owner_m * len(run_of_piece) + steps.piece[step_m]

    near_margins: dict[str, np.ndarray] = {}

    def evaluate_margin(grid, chosen):
        local, owners = near_tension(near_margins, grid, chosen, step_m)
        length = constants.kinematics(grid.ravel(), owners)[0]
        return -ratio_of(local, length, grid.ravel(), owners).reshape(grid.shape)

    margin, margin_tau = _least_located(tau_m, stretch_m, owner_m, ratio, evaluate_margin, count)
    return least, greatest, at_end, margin, margin_tau


class _RunConstants:
    """Per-run and per-piece numbers of a :class:`TaylorPieces`, as arrays to index."""

    def __init__(self, table: TaylorPieces) -> None:
        self.formula = table.formula
        systems = [s for s, _ in table._runs]
        self.n = np.array([o.mean_motion_rad_s for _, o in table._runs])
        self.m = np.array([s.total_mass_kg for s in systems])
        self.rho = np.array([s.tether_mass_kg / s.max_length_m for s in systems])
        self.m2 = np.array([s.payload_mass_kg for s in systems])
        self.lmax = np.array([s.max_length_m for s in systems])
        self.m_r = np.array([reduced_mass_kg(s) for s in systems])
        self.margin_from_tau = self.n * np.array(table._margin_from_s)
        pieces = table._pieces
        self.run_of_piece = np.array([p[0] for p in pieces])
        self.laws: list[LengthLaw] = []  # the distinct laws; a piece's index, -1: held fixed
        index: dict[int, int] = {}
        for p in pieces:
            if p[1] is not None and id(p[1]) not in index:
                index[id(p[1])] = len(self.laws)
                self.laws.append(p[1])
        self.law_of_piece = np.array([-1 if p[1] is None else index[id(p[1])] for p in pieces])
        width = max((len(p[2]) for p in pieces), default=0)
        #: One contiguous row per parameter, a column per piece (NaN past a law's count): a
        #: law reads each parameter as an array, gathered from its row.
        self.parameter_rows = np.full((max(width, 1), len(pieces)), math.nan)
        for i, p in enumerate(pieces):
            self.parameter_rows[: len(p[2]), i] = p[2]

    def kinematics(self, tau: np.ndarray, piece: np.ndarray) -> tuple[np.ndarray, ...]:
        """``length, speed, accel, m, rho, m2, n`` (:class:`TensionFormula`) at times ``tau``
        (units of 1/n) inside ``piece`` (N,)."""
        run = self.run_of_piece[piece]
        n = self.n[run]
        t_s = tau / n
        length, speed, accel = self.lmax[run], np.zeros(tau.size), np.zeros(tau.size)
        law_of = self.law_of_piece[piece]
        for key, law in enumerate(self.laws):
            idx = np.flatnonzero(law_of == key)
            if idx.size == 0:
                continue
            owners = piece[idx]
            p = tuple(row[owners] for row in self.parameter_rows[: law.n_parameters])
            length[idx] = law.length(t_s[idx], p, NUMPY_OPS)
            speed[idx] = law.speed(t_s[idx], p, NUMPY_OPS)
            accel[idx] = law.acceleration(t_s[idx], p)
        return length, speed, accel, self.m[run], self.rho[run], self.m2[run], n

    def tension(self, states: np.ndarray, tau: np.ndarray, piece: np.ndarray):
        """The tension at ``states`` (the rows of ``_TENSION_ROWS``, (6, N)), at times ``tau``
        (units of 1/n) inside ``piece`` (N,)."""
        return self.formula.at_states(*states, *self.kinematics(tau, piece))

    def in_steps(self, tc: np.ndarray, which: np.ndarray, dt, tau, piece):
        """The tension at ``dt`` (N,) into the steps ``which`` (N,) of coefficients ``tc``
        (order + 1, 6, steps), at times ``tau`` inside ``piece``."""
        return self.formula.in_steps(tc, which, dt, *self.kinematics(tau, piece))
