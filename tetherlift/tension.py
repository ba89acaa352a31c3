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

Everything here is NumPy on arrays of sampled states, so every engine calls the same code.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .deployment import NUMPY_OPS, DeploymentScheme, LengthLaw, Span
from .dynamics import mass_ratios
from .params import InitialOrbit, TetherSystem

#: Points per integrator step at which the run's tension is evaluated before refinement.
POINTS_PER_STEP = 4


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
    R, _dR, _th, dth, alpha, dalpha, gamma, dgamma = np.asarray(y, dtype=float)
    n = orbit.mean_motion_rad_s
    length = np.asarray(length_m, dtype=float)
    speed = np.asarray(speed_mps, dtype=float)
    accel = np.asarray(acceleration_mps2, dtype=float)
    cg2 = np.cos(gamma) ** 2
    spin2 = (dth + dalpha) ** 2 * cg2 + dgamma**2  # |e'|^2 / n^2
    w = n * n * (spin2 + (3.0 * np.cos(alpha) ** 2 * cg2 - 1.0) / R**3)  # W, 1/s^2
    m = system.total_mass_kg
    rho = system.tether_mass_kg / system.max_length_m
    mu1, mu2, mu_t, _ = mass_ratios(length, system)
    q1 = length * (mu2 + 0.5 * mu_t)  # orbiter's distance from the c.m., m
    q2 = length * (mu1 + 0.5 * mu_t)  # payload's
    qdd = mu1 * accel - rho * speed**2 / m  # q'' of every deployed point, m/s^2
    payload = system.payload_mass_kg * (q2 * w - qdd)

    def along(q):
        return payload - rho * qdd * (q2 - q) + 0.5 * rho * w * (q2 * q2 - q * q)

    deployer = along(-q1)
    least, greatest = np.minimum(deployer, payload), np.maximum(deployer, payload)
    if rho > 0.0:  # T(q) is a parabola: its vertex, where it lies on the tether
        with np.errstate(divide="ignore", invalid="ignore"):
            q_star = qdd / w
        inside = (q_star > -q1) & (q_star < q2)
        vertex = np.where(inside, along(np.where(inside, q_star, 0.0)), deployer)
        least, greatest = np.minimum(least, vertex), np.maximum(greatest, vertex)
    return TensionAlongTether(deployer, payload, least, greatest)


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
    the deployer at the run's last instant (the release), N."""

    min_N: float
    max_N: float
    at_end_N: float


def _fine_grid(step_tau: np.ndarray, points_per_step: int) -> np.ndarray:
    steps = np.asarray(step_tau, dtype=float)
    if steps.size < 2 or steps[-1] <= steps[0]:
        return steps[:1]
    fractions = np.arange(points_per_step) / points_per_step
    inner = steps[:-1, None] + np.diff(steps)[:, None] * fractions
    return np.concatenate([inner.ravel(), steps[-1:]])


def _vertex(tau: np.ndarray, values: np.ndarray, i: int) -> float:
    """The value at the vertex of the parabola through samples ``i - 1, i, i + 1``."""
    (x0, x1, x2), (f0, f1, f2) = tau[i - 1 : i + 2], values[i - 1 : i + 2]
    d01, d21 = (f0 - f1) / (x0 - x1), (f2 - f1) / (x2 - x1)
    curvature = (d21 - d01) / (x2 - x0)  # half the second derivative
    if curvature == 0.0:
        return float(f1)
    slope = d01 + curvature * (x1 - x0)  # the parabola's slope at x1
    return float(f1 - slope * slope / (4.0 * curvature))


def _refine(pieces, owner, tau, sampled, n: float, system, orbit) -> tuple[float, float]:
    """The run's least and greatest tension: the sampled extremes and, where one lies inside
    a piece, its neighbourhood sampled 32 times more finely (both extremes in one evaluation)
    and the parabola through the three finest samples around it."""
    wanted = []  # (field, sign, index of the sampled extreme)
    for field, sign in (("least_N", -1.0), ("greatest_N", 1.0)):
        values = getattr(sampled, field)
        wanted.append((field, sign, int(np.argmax(sign * values))))
    best = [float(getattr(sampled, f)[i]) for f, _, i in wanted]
    inside = [
        k for k, (_, _, i) in enumerate(wanted)
        if 0 < i < len(tau) - 1 and owner[i - 1] == owner[i] == owner[i + 1]
    ]  # fmt: skip
    if not inside:
        return best[0], best[1]
    fine = {k: np.linspace(tau[wanted[k][2] - 1], tau[wanted[k][2] + 1], 65) for k in inside}
    parts = []
    for k in inside:
        piece = pieces[owner[wanted[k][2]]]
        parts.append((np.asarray(piece.states(fine[k]), dtype=float).reshape(8, -1),
                      piece.kinematics(fine[k] / n)))  # fmt: skip
    states = np.concatenate([p[0] for p in parts], axis=1)
    length, speed, accel = (np.concatenate([p[1][j] for p in parts]) for j in range(3))
    local = tension_N(states, length, speed, accel, system, orbit)
    for m, k in enumerate(inside):
        field, sign, _ = wanted[k]
        values = getattr(local, field)[65 * m : 65 * (m + 1)]
        j = int(np.argmax(sign * values))
        candidates = [best[k], float(values[j])]
        if 0 < j < len(values) - 1:
            candidates.append(_vertex(fine[k], values, j))
        best[k] = max(candidates, key=lambda v, sign=sign: sign * v)
    return best[0], best[1]


def run_tension(
    pieces: Sequence[Piece],
    system: TetherSystem,
    orbit: InitialOrbit,
    points_per_step: int = POINTS_PER_STEP,
) -> RunTension:
    """The tension's extremes over a run integrated as ``pieces`` (every engine's summary).

    The least and greatest tension along the tether are evaluated at ``points_per_step``
    points of every integrator step, from the integrator's own dense output; the smallest and
    the largest are then refined on the dense output (32 times finer around them, then
    a parabola). A slack interval shorter than a fraction of a step is therefore not missed
    (the step is what the integrator needs to resolve the motion at its tolerance), and the
    extremes are exact to about 1e-9 relative (``tests/test_tension.py`` compares them with
    far finer sampling).

    At a kink of the length law (the start and end of deployment, a switch of rate) each side
    is evaluated with its own law: an instantaneous stop of the reel is an impulse, not a
    tension, and is not counted.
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
    least, greatest = _refine(pieces, owner, tau, sampled, n, system, orbit)
    return RunTension(least, greatest, float(sampled.deployer_N[-1]))
