"""Eq. (2) pinned by the exact invariants of Eq. (1), deployment included.

The Lagrangian of Eq. (1), ``L = T - U`` with

    T = m (R'^2 + R^2 theta'^2)/2 + m_e l^2 ((theta' + alpha')^2 cos^2 gamma + gamma'^2)/2
        + m1 ((m2 + mt)/m) l'^2 / 2
    U = -K m / R + (K / (2 R^3)) m_e l^2 (1 - 3 cos^2 alpha cos^2 gamma),

is derived here again by computer algebra (``m_e = m mubar``, ``m1`` the orbiter with its
stowed tether ``m mu1``, ``mt`` the deployed tether ``rho l``). Its potential does not depend
on ``theta``, and nothing else does, even with ``l(t)`` prescribed, so

    p_theta = dL/dtheta' = m R^2 theta' + m_e l^2 (theta' + alpha') cos^2 gamma

is conserved exactly, during deployment as after it (the tether-mass terms sit in ``m_e``).
With ``l`` a coordinate held to its law by a constraint force, ``L`` has no explicit time
dependence, ``T`` is quadratic in all the velocities, and the energy obeys

    d(T + U)/dt = Lambda l',   Lambda = d/dt dL/dl' - dL/dl,

the power of the constraint force on the prescribed length. The tension at the deployer is ``T_d =
-Lambda + rho l'^2/2`` (:mod:`tetherlift.tension`, whose derivation
``tests/tetherlift/test_tension.py`` checks), so ``d(T + U)/dt = -(T_d - rho l'^2/2) l'``: the work
the deployer's pull does on the paid-out tether, with the variable-mass term ``rho l'^3/2``.

The invariants are computed from the state by code of their own (``tests/invariants.py``: the
system as point masses, their angular momentum about the orbit normal and their energy),
never by tetherlift's dynamics, and checked in two ways that do not share code with Eq. (2):

- along Eq. (2)'s flow at random states of every segment of every registered scheme, by the
  complex-step derivative of each invariant (exact to rounding): ``dp_theta/dtau = 0``,
  ``dE/dtau`` equal to the deployer's power;
- along the trajectories every engine computes for every registered scheme: ``p_theta``
  constant, and ``E`` changing by the work integrated from the tension.

A slip in any term of Eq. (2) (a sign, the deployment rate's factor, a coupling term of the
R or theta equation, the tether's share of ``mubar``) fails both, by assertion (each was
planted, one at a time).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp
from invariants import (
    PointMasses,
    angular_momentum_about_normal,
    energy,
    point_mass_potential,
    quadrupole_potential,
    rigid_tether_points,
)
from scipy.interpolate import CubicSpline

import tetherlift as tl
from tetherlift.deployment import NUMPY_OPS
from tetherlift.engines.scipy_engine import deployment_rhs, fixed_length_rhs

#: A heavy tether (as heavy as the payload, a sixth of the whole), so that the tether-mass terms of
#: Eq. (2) (``mu_t`` in ``mubar`` and in the deployment rate's factor) weigh in.
SYSTEM = tl.TetherSystem(20_000.0, 5_000.0, 5_000.0, initial_length_m=10.0, max_length_km=100.0)
#: Eccentric, so that ``R'`` is not zero. (On this orbit the uniform case's release instant,
#: turned into seconds and back, rounds past the last integrated instant: its last sample
#: checks that a trajectory still ends on the release state.)
ORBIT = tl.InitialOrbit(7516.0, 0.1)
#: Pitch and roll both swinging, so that every term of the pitch and roll equations acts.
ATTITUDE = tl.InitialAttitude(pitch_deg=10.0, roll_deg=20.0, pitch_rate=0.2, roll_rate=0.1)

#: A case of every registered scheme (``two-rate``: the README's plug-in, registered by the
#: ``two_rate`` fixture). A scheme registered without a case here fails
#: :func:`test_every_registered_scheme_has_a_case`.
SCHEME_FIELDS = {
    "uniform": {"rate_mps": 15.0},
    "exponential": {"c_over_n": 0.6},
    "smooth": {"rate_mps": 10.0},
    "none": {},
    "profile": {"rate_0_mps": 5.0, "rate_1_mps": 30.0, "rate_2_mps": 10.0, "rate_3_mps": 20.0},
    "two-rate": {"fast_mps": 30.0, "slow_mps": 10.0},
}

#: Every engine, at tolerances well inside the checks' bounds; budgets many times what
#: these runs take (SciPy about 7,000 evaluations, heyoka about 160 steps), so that a run
#: made unstable by a mistake in Eq. (2) stops soon, as a failed run, not as a crash. An
#: engine registered without options here fails the first test below (one that integrates
#: another model, a lumped-mass tether, states its beads' invariants with the same helpers).
ENGINE_OPTIONS = {
    "scipy": tl.ScipyOptions(rtol=1e-12, atol=1e-14, max_rhs_evaluations=200_000),
    "heyoka": tl.HeyokaOptions(max_steps=20_000),
    "heyoka_batch": tl.HeyokaBatchOptions(max_steps=20_000),
}

RELEASE = tl.SimulatedRelease(max_wait_orbits=1.0)
SAMPLE_DT_S = 5.0

A_M = ORBIT.semimajor_axis_km * 1e3
N = ORBIT.mean_motion_rad_s
M = SYSTEM.total_mass_kg
RHO = SYSTEM.tether_mass_kg / SYSTEM.max_length_m  # kg/m
MU2 = SYSTEM.payload_mass_kg / M
MU_T = SYSTEM.tether_mass_kg / M  # the whole tether deployed
MUBAR_MAX = (1.0 - MU2 - MU_T / 2) * (MU2 + MU_T / 2) - MU_T / 6  # m_e / m (Nomenclature)
#: ``m_e l_max^2 / (m a^2)``: the size of the libration's energy and angular momentum (about
#: 3e-5 of the orbit's); the bounds below are fractions of it.
SCALE = MUBAR_MAX * (SYSTEM.max_length_m / A_M) ** 2


def _scheme(name: str) -> tl.DeploymentScheme:
    return tl.make_scheme(name, **SCHEME_FIELDS[name])


def _span() -> tl.Span:
    return tl.Span(SYSTEM.initial_length_m, SYSTEM.max_length_m, N)


def _points(y, length_m, speed_mps) -> PointMasses:
    """The rigid tether's point masses at dimensionless states ``y`` and the length's
    ``l`` (m) and ``l'`` (m/s)."""
    return rigid_tether_points(y, length_m / A_M, speed_mps / (A_M * N), MU2, RHO * length_m / M)


def _power(y, length_m, speed_mps, accel_mps2):
    """``dE/dtau`` owed to the deployer: ``-(T_d - rho l'^2/2) l'`` over ``m a^2 n^3``."""
    deployer = tl.tension_N(y, length_m, speed_mps, accel_mps2, SYSTEM, ORBIT).deployer_N
    return -(deployer - 0.5 * RHO * speed_mps**2) / (M * A_M * N**2) * speed_mps / (A_M * N)


def test_every_registered_scheme_and_engine_has_a_case(two_rate):
    """Every scheme, and every engine of the rigid model (Eq. 2; the flexible tether's
    invariants are its own: tests/tetherlift/test_flexible.py)."""
    from tetherlift.engines import RIGID, engines_of

    assert set(SCHEME_FIELDS) == set(tl.SCHEMES)
    assert set(ENGINE_OPTIONS) == set(engines_of(RIGID))


def test_the_point_masses_carry_the_lagrangian_of_eq1():
    """The helpers' angular momentum and energy are Eq. (1)'s ``p_theta`` and ``T + U``
    (computer algebra, dimensionless: masses over ``m``, lengths over ``a``, ``K = 1``), and
    ``theta`` is cyclic: ``dL/dtheta = 0`` identically."""
    tau, mu2, rho = sp.symbols("tau mu2 rho", positive=True)  # rho: rho a / m
    R, th, al, ga, lam = (sp.Function(name)(tau) for name in ("R", "th", "al", "ga", "lam"))
    d = sp.Derivative
    mu_t = rho * lam
    mu1 = 1 - mu2 - mu_t
    mubar = (mu1 + mu_t / 2) * (mu2 + mu_t / 2) - mu_t / 6
    w = d(th, tau) + d(al, tau)
    kinetic = (
        (d(R, tau) ** 2 + R**2 * d(th, tau) ** 2) / 2
        + mubar * lam**2 * (w**2 * sp.cos(ga) ** 2 + d(ga, tau) ** 2) / 2
        + mu1 * (mu2 + mu_t) * d(lam, tau) ** 2 / 2  # m1 ((m2 + mt)/m) l'^2 / 2
    )
    potential = -1 / R + mubar * lam**2 / (2 * R**3) * (1 - 3 * sp.cos(al) ** 2 * sp.cos(ga) ** 2)
    lagrangian = kinetic - potential
    assert sp.simplify(lagrangian.diff(th)) == 0
    p_theta = lagrangian.diff(d(th, tau))
    assert sp.simplify(p_theta - (R**2 * d(th, tau) + mubar * lam**2 * w * sp.cos(ga) ** 2)) == 0

    values = sp.symbols("R dR th dth al dal ga dga lam dlam")
    plain = {d(R, tau): values[1], d(th, tau): values[3], d(al, tau): values[5],
             d(ga, tau): values[7], d(lam, tau): values[9]}  # fmt: skip
    plain2 = {R: values[0], th: values[2], al: values[4], ga: values[6], lam: values[8]}

    def numeric(expr):
        return sp.lambdify((*values, mu2, rho), expr.subs(plain).subs(plain2), "numpy")

    f_p, f_t, f_u = numeric(p_theta), numeric(kinetic), numeric(potential)
    rng = np.random.default_rng(7)
    low = [0.9, -0.1, 0.0, 0.8, -1.5, -1.0, -1.2, -1.0, 1e-4, -0.05]
    high = [1.1, 0.1, 6.3, 1.2, 1.5, 1.0, 1.2, 1.0, 0.02, 0.05]
    for _ in range(20):
        *y, lam_, dlam = rng.uniform(low, high)
        m2_, mt_ = rng.uniform(0.01, 0.6), rng.uniform(0.0, 0.39)  # mu2, deployed mu_t
        args = (*y, lam_, dlam, m2_, mt_ / lam_)
        points = rigid_tether_points(np.array(y), lam_, dlam, m2_, mt_)
        r = points.positions
        assert np.sum(points.masses) == pytest.approx(1.0, abs=1e-15)
        centre = np.sum(points.masses[:, None] * r, axis=0)
        np.testing.assert_allclose(centre, [0.0, y[0] * math.cos(y[2]), y[0] * math.sin(y[2])],
                                   atol=1e-15)  # fmt: skip
        assert angular_momentum_about_normal(points) == pytest.approx(f_p(*args), abs=1e-14)
        e_points = energy(points)
        assert e_points == pytest.approx(f_t(*args) + f_u(*args), abs=1e-14)


def test_the_helpers_on_free_point_masses():
    """On any set of point masses: a Kepler orbit's energy ``-mu/(2a)`` and angular momentum
    ``sqrt(mu a (1 - e^2))`` (exact potential), and the quadrupole potential within third
    order of the exact one (halving the cluster's size divides the difference by 8)."""
    a, e, mu = 1.3, 0.4, 2.0
    rp = a * (1 - e)
    vp = math.sqrt(mu * (1 + e) / rp)
    one = PointMasses(np.array([3.0]), np.array([[0.0, rp, 0.0]]), np.array([[0.0, 0.0, vp]]))
    assert energy(one, mu, point_mass_potential) == pytest.approx(-3.0 * mu / (2 * a), rel=1e-14)
    h = angular_momentum_about_normal(one)
    assert h == pytest.approx(3.0 * math.sqrt(mu * a * (1 - e * e)), rel=1e-14)
    rng = np.random.default_rng(3)
    masses, offsets = rng.uniform(0.1, 1.0, 7), rng.normal(size=(7, 3))
    offsets -= np.sum(masses[:, None] * offsets, axis=0) / masses.sum()  # about their c.m.
    centre = np.array([0.2, 0.9, -0.4])
    gaps = []
    for size in (1e-2, 5e-3):
        cluster = PointMasses(masses, centre + size * offsets, np.zeros((7, 3)))
        gaps.append(abs(quadrupole_potential(cluster, mu) - point_mass_potential(cluster, mu)))
    assert gaps[0] / gaps[1] == pytest.approx(8.0, rel=0.02)


def _flow_derivatives(rhs, tau, y, length_at):
    """``(dp_theta/dtau, dE/dtau)`` along ``rhs`` at ``(tau, y)``, by the complex step: the
    state moved by ``i h f(y)`` and the time by ``i h`` (the length's law at complex time)."""
    h = 1e-30
    f = np.asarray(rhs(tau, y), dtype=float)
    length, speed = length_at(tau + 1j * h)
    points = _points(y + 1j * h * f, length, speed)
    return (np.imag(angular_momentum_about_normal(points)) / h, np.imag(energy(points)) / h)


@pytest.mark.parametrize("name", list(SCHEME_FIELDS))
def test_eq2_conserves_p_theta_and_spends_the_deployers_work_at_every_state(name, two_rate):
    """At random states (pitch, roll and their rates up to 1.5 rad and 1 n, R' and the orbit
    off circular) in every segment of the scheme, and at full length: along Eq. (2) as the
    reference engine assembles it, ``dp_theta/dtau = 0`` and ``dE/dtau`` is the deployer's
    power, to rounding (1e-9 of the libration scale per unit time)."""
    scheme = _scheme(name)
    span = _span()
    rng = np.random.default_rng(11)
    low = [0.9, -0.1, 0.0, 0.8, -1.5, -1.0, -1.2, -1.0]
    high = [1.1, 0.1, 6.3, 1.2, 1.5, 1.0, 1.2, 1.0]
    cases = []  # (rhs, length_at(tau) -> (l, l'), power_at(tau, y))
    start = 0.0
    for end, parameters in scheme.segments(span):
        law = scheme.law

        def length_at(tau, law=law, p=parameters):
            t = tau / N
            return law.length(t, p, NUMPY_OPS) + 0.0 * t, law.speed(t, p, NUMPY_OPS) + 0.0 * t

        def power_at(tau, y, law=law, p=parameters):
            t = tau / N
            length, speed = law.length(t, p, NUMPY_OPS), law.speed(t, p, NUMPY_OPS)
            return _power(y, length, speed, float(law.acceleration(t, p)))

        rhs = deployment_rhs(SYSTEM, ORBIT, law, parameters)
        for t in rng.uniform(start, end, 8):
            cases.append((rhs, length_at, power_at, t * N))
        start = end
    full = SYSTEM.max_length_m
    for tau in rng.uniform(0.0, 10.0, 4):
        cases.append((fixed_length_rhs(SYSTEM, ORBIT), lambda tau: (full + 0.0 * tau, 0.0 * tau),
                      lambda tau, y: 0.0, tau))  # fmt: skip
    assert (len(cases) > 4) == bool(scheme.segments(span))
    for rhs, length_at, power_at, tau in cases:
        y = rng.uniform(low, high)
        dp, de = _flow_derivatives(rhs, tau, y, length_at)
        power = power_at(tau, y)
        assert abs(dp) < 1e-9 * SCALE, (tau, y, dp / SCALE)
        assert abs(de - power) < 1e-9 * SCALE, (tau, y, de, power)


def _pieces(scheme: tl.DeploymentScheme, t_s: np.ndarray):
    """The trajectory's samples split where the length's law changes (a segment's end, the
    end of deployment), each piece with its ``l``, ``l'``, ``l''`` from its own law (at a
    sample on a boundary, the one-sided values of each side)."""
    span = _span()
    start = 0.0
    for end, parameters in scheme.segments(span):
        law = scheme.law
        sel = np.flatnonzero((t_s >= start) & (t_s <= end))
        t = t_s[sel]
        ones = np.ones(t.size)
        length = law.length(t, parameters, NUMPY_OPS) * ones
        speed = law.speed(t, parameters, NUMPY_OPS) * ones
        yield sel, length, speed, law.acceleration(t, parameters) * ones
        start = end
    sel = np.flatnonzero(t_s >= start)
    zeros = np.zeros(sel.size)
    yield sel, zeros + SYSTEM.max_length_m, zeros, zeros


@pytest.mark.parametrize("engine", list(ENGINE_OPTIONS))
@pytest.mark.parametrize("name", list(SCHEME_FIELDS))
def test_every_engines_trajectory_keeps_the_invariants(name, engine, two_rate):
    """On the sampled trajectory of a run (deployment, then the wait, to the release): the
    angular momentum ``p_theta`` stays at its initial value (1e-7 of the libration scale), and
    the energy changes by the deployer's work (cubic-spline quadrature of its power on the
    5 s samples, within 1e-6 of the scale during deployment, where the quadrature's error
    dominates; 1e-8 after it); a released run's last sample is its release state."""
    scheme = _scheme(name)
    result = tl.simulate(SYSTEM, ORBIT, ATTITUDE, scheme, ENGINE_OPTIONS[engine], SAMPLE_DT_S,
                         RELEASE)  # fmt: skip
    assert result.status != tl.FAILED, result.status_reason
    tr = result.trajectory
    keep = np.r_[True, np.diff(tr.t_s) > 0]  # a sample repeated at the end of the wait
    t_s = tr.t_s[keep]
    y = np.array([tr.R_km * 1e3 / A_M, tr.R_rate_kms * 1e3 / (A_M * N), tr.theta_rad,
                  tr.theta_rate, tr.alpha_rad, tr.alpha_rate, tr.gamma_rad,
                  tr.gamma_rate])[:, keep]  # fmt: skip
    assert t_s.size > 100
    np.testing.assert_allclose(tr.length_km[keep][[0, -1]] * 1e3,
                               [scheme.length_m(0.0, _span()), SYSTEM.max_length_m])  # fmt: skip
    p_first = None
    checked = np.zeros(t_s.size, dtype=bool)
    for sel, length, speed, accel in _pieces(scheme, t_s):
        if sel.size < 4:
            continue
        points = _points(y[:, sel], length, speed)
        p = angular_momentum_about_normal(points)
        p_first = p[0] if p_first is None else p_first
        drift = np.max(np.abs(p - p_first)) / SCALE
        assert drift < 1e-7, ("p_theta", t_s[sel][np.argmax(np.abs(p - p_first))], drift)
        e = energy(points)
        work = CubicSpline(t_s[sel] * N, _power(y[:, sel], length, speed, accel))
        work = work.antiderivative()(t_s[sel] * N)
        residual = np.abs(e - e[0] - (work - work[0])) / SCALE
        bound = 1e-6 if np.any(speed != 0.0) else 1e-8
        assert np.max(residual) < bound, ("energy", t_s[sel][np.argmax(residual)], residual.max())
        checked[sel] = True
    assert checked.all()
    if result.released:  # the last sample is the release state the orbit was computed from
        assert t_s[-1] == pytest.approx(result.release_time_s, rel=1e-12)
        position, _ = tl.payload_state(tr.R_km[-1], tr.R_rate_kms[-1], tr.theta_rad[-1],
                                       tr.theta_rate[-1] * N, tr.alpha_rad[-1],
                                       tr.alpha_rate[-1] * N, tr.gamma_rad[-1],
                                       tr.gamma_rate[-1] * N, result.r2_km)  # fmt: skip
        np.testing.assert_allclose(position, result.release_position_km, rtol=1e-9)
