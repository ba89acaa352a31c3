"""Tether tension against what is independently known.

- the derivation, by computer algebra: Lagrange's equation of the length from Eq. (1) (plus the
  variable-mass term), and Newton's law on the payload and on every tether element, with the
  full 3-D kinematics of the rotating tether;
- closed forms: the gravity-gradient tension ``3 n^2 l`` times the reduced mass of a tether at
  rest on the local vertical, and its tether-mass correction;
- Newton's law on the simulated motion: for a massless tether, the payload's mass times its
  along-tether acceleration (finite differences of its inertial position) minus gravity;
- the run's extremes against far denser sampling, and slack runs flagged;
- the slack margin: its cut-off instant against each law's inverse, its closed form at rest on
  the vertical, and the least of the NumPy formula's ratio on sampled states after the cut-off.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp

import tetherlift as tl
from tetherlift.engines import engines_of, taylor_tension
from tetherlift.tension import (
    fixed_kinematics,
    margin_from_s,
    margin_ratio,
    reduced_mass_kg,
    run_tension,
    tension_N,
)

ORBIT = tl.InitialOrbit(7516.0)
K = tl.MU_EARTH_KM3_S2 * 1e9  # m^3/s^2


def _state(R_hat, dR, theta, dtheta, alpha, dalpha, gamma, dgamma):
    return np.array([R_hat, dR, theta, dtheta, alpha, dalpha, gamma, dgamma], dtype=float)


@pytest.fixture(scope="module")
def symbolic():
    """Sympy expressions of the tension, by two independent routes (SI units)."""
    t = sp.symbols("t")
    m1f, m2, mt, lmax, k = sp.symbols("m1 m2 mt lmax K", positive=True)
    R, th, al, ga, ell = (sp.Function(name)(t) for name in ("R", "th", "al", "ga", "l"))
    m = m1f + m2 + mt
    rho = mt / lmax
    mu_t, mu2 = rho * ell / m, m2 / m
    mu1 = 1 - mu2 - mu_t
    m_e = m * ((mu1 + mu_t / 2) * (mu2 + mu_t / 2) - mu_t / 6)
    # Eq. (1): kinetic energy (with the paper's (1/2) m1 (m2 + mt)/m l'^2 term, m1 the orbiter
    # with its stowed tether, mt the deployed tether) and potential.
    spin2 = (th.diff(t) + al.diff(t)) ** 2 * sp.cos(ga) ** 2 + ga.diff(t) ** 2
    kinetic = (
        m * (R.diff(t) ** 2 + R**2 * th.diff(t) ** 2) / 2
        + m_e * ell**2 * spin2 / 2
        + (m * mu1) * (m2 + rho * ell) / m * ell.diff(t) ** 2 / 2
    )
    potential = -k * m / R + k / (2 * R**3) * m_e * ell**2 * (
        1 - 3 * sp.cos(al) ** 2 * sp.cos(ga) ** 2
    )
    lagrangian = kinetic - potential
    ldot = ell.diff(t)
    multiplier = lagrangian.diff(ldot).diff(t) - lagrangian.diff(ell)
    deployer_lagrange = -multiplier + rho * ldot**2 / 2
    # Newton, with the 3-D kinematics of Eq. (5): the tether's unit vector e, the position
    # q e of a deployed point relative to the c.m.; q' = mu1 l' for every deployed point.
    e = sp.Matrix([-sp.sin(ga), sp.cos(ga) * sp.cos(th + al), sp.cos(ga) * sp.sin(th + al)])
    r_hat = sp.Matrix([0, sp.cos(th), sp.sin(th)])
    cos_phi = (r_hat.T * e)[0]
    q2 = ell * (mu1 + mu_t / 2)
    q1 = ell * (mu2 + mu_t / 2)

    def along_tether_balance(q):  # (acceleration - tidal gravity) . e of a point at q e
        acceleration = (q * e).diff(t, 2)
        gravity = k / R**3 * (3 * cos_phi * r_hat - e) * q  # G (q e), first order in q/R
        return ((acceleration - gravity).T * e)[0]

    payload_newton = -m2 * along_tether_balance(q2)
    # A deployed point's q(t) = s - s_c(t) with s (distance from the orbiter) growing at l':
    s = sp.Function("s")(t)
    q_point = s - q1
    balance = along_tether_balance(q_point).subs(s.diff(t, 2), ell.diff(t, 2))
    balance = balance.subs(s.diff(t), ell.diff(t))
    x = sp.symbols("x")  # the point's distance from the orbiter
    integrand = balance.subs(s, x)
    deployer_newton = payload_newton - rho * sp.integrate(integrand, (x, 0, ell))
    return {
        "symbols": (t, m1f, m2, mt, lmax, k, R, th, al, ga, ell),
        "deployer_lagrange": deployer_lagrange,
        "payload_newton": payload_newton,
        "deployer_newton": deployer_newton,
    }


def _substitute(expr, symbols, values):
    t, m1f, m2, mt, lmax, k, R, th, al, ga, ell = symbols
    subs = {}
    for function, derivatives in zip((R, th, al, ga, ell), values["functions"], strict=True):
        for order in (2, 1):
            subs[function.diff(t, order)] = derivatives[order]
        subs[function] = derivatives[0]
    expr = expr.subs(subs)
    masses = {m1f: values["m1"], m2: values["m2"], mt: values["mt"], lmax: values["lmax"], k: K}
    return float(expr.subs(masses))


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_derivation_by_computer_algebra(symbolic, seed):
    """tension_N equals, at random states, deployment rates and accelerations: Lagrange's
    length equation of Eq. (1) plus rho l'^2/2 (at the deployer), Newton's law on the payload
    (payload end) and Newton's law integrated over the deployed tether (deployer)."""
    rng = np.random.default_rng(seed)
    system = tl.TetherSystem(
        rng.uniform(1e3, 1e5), rng.uniform(10, 3e4), rng.uniform(1, 3000), 10.0, 100.0
    )
    n, a_m = ORBIT.mean_motion_rad_s, ORBIT.semimajor_axis_km * 1e3
    low = [0.95, -0.1, 0.0, 0.8, -1.5, -1.0, -1.2, -1.0]
    high = [1.05, 0.1, 6.0, 1.2, 1.5, 1.0, 1.2, 1.0]
    y = _state(*rng.uniform(low, high))
    length, speed, accel = rng.uniform(1e3, 1e5), rng.uniform(-30, 30), rng.uniform(-0.1, 0.1)
    second = rng.uniform(-1, 1, 4) * n * n  # the angles' second derivatives: they must drop out
    values = {
        "m1": system.orbiter_mass_kg, "m2": system.payload_mass_kg,
        "mt": system.tether_mass_kg, "lmax": system.max_length_m,
        "functions": [
            (y[0] * a_m, y[1] * a_m * n, second[0] * a_m), (y[2], y[3] * n, second[1]),
            (y[4], y[5] * n, second[2]), (y[6], y[7] * n, second[3]), (length, speed, accel),
        ],
    }  # fmt: skip
    symbols = symbolic["symbols"]
    ours = tension_N(y, length, speed, accel, system, ORBIT)
    scale = abs(float(ours.deployer_N)) + abs(float(ours.payload_N))
    lagrange = _substitute(symbolic["deployer_lagrange"], symbols, values)
    newton_payload = _substitute(symbolic["payload_newton"], symbols, values)
    newton_deployer = _substitute(symbolic["deployer_newton"], symbols, values)
    assert float(ours.deployer_N) == pytest.approx(lagrange, abs=1e-9 * scale)
    assert float(ours.deployer_N) == pytest.approx(newton_deployer, abs=1e-9 * scale)
    assert float(ours.payload_N) == pytest.approx(newton_payload, abs=1e-9 * scale)


@pytest.mark.parametrize("seed", [1, 2])
def test_the_compiled_formula_is_the_numpy_formula(seed):
    """The fast engines' compiled tension (heyoka ``cfunc`` of the same ``tension_terms``) gives
    NumPy's numbers: at random states (ends and extremes along the tether, slack and taut
    alike, with and without tether mass), and inside random Taylor steps (Horner's sums)."""
    from tetherlift.engines.heyoka_tension import COMPILED_TENSION
    from tetherlift.tension import NUMPY_TENSION

    rng = np.random.default_rng(seed)
    count = 5000
    low = [0.95, 0.8, -1.5, -1.0, -1.2, -1.0]
    high = [1.05, 1.2, 1.5, 1.0, 1.2, 1.0]
    states = rng.uniform(low, high, (count, 6)).T
    m = rng.uniform(1e3, 1e5, count)
    rho = rng.uniform(0.0, 0.03, count) * (rng.random(count) > 0.2)  # a fifth massless
    kinematics = (rng.uniform(1e3, 1e5, count), rng.uniform(-30, 30, count),
                  rng.uniform(-0.1, 0.1, count), m, rho, rng.uniform(0.05, 0.5, count) * m,
                  np.full(count, ORBIT.mean_motion_rad_s))  # fmt: skip
    tc = rng.uniform(-1.0, 1.0, (16, 6, count)) * 0.3 ** np.arange(16)[:, None, None]
    which = rng.permutation(count)  # the points' steps, in another order
    tc[0, :, which] = states.T
    dt = rng.uniform(0.0, 0.5, count)
    for name, compiled, numpy in (
        ("states", COMPILED_TENSION.at_states(*states, *kinematics),
         NUMPY_TENSION.at_states(*states, *kinematics)),
        ("steps", COMPILED_TENSION.in_steps(tc, which, dt, *kinematics),
         NUMPY_TENSION.in_steps(tc, which, dt, *kinematics)),
    ):  # fmt: skip
        # The scale of the terms the tension is a difference of: payload mass x |q2 W| etc.
        scale = np.abs(numpy.payload_N) + np.abs(numpy.deployer_N) + 1.0
        for field in ("deployer_N", "payload_N", "least_N", "greatest_N"):
            ours, theirs = getattr(compiled, field), getattr(numpy, field)
            assert np.all(np.isfinite(ours)), (name, field)
            error = np.abs(ours - theirs) / scale
            assert np.max(error) < 1e-13, (name, field, np.max(error))
        assert (compiled.least_N < 0).sum() == (numpy.least_N < 0).sum() > 0  # slack ones too


def test_the_compiled_formula_reuses_its_inputs_never_its_results():
    """The compiled functions' input arrays are reused from call to call: a result must
    survive the next call (the least and greatest tension may be the formula's own rows)."""
    from tetherlift.engines.heyoka_tension import COMPILED_TENSION

    rng = np.random.default_rng(4)

    def call(count):
        states = rng.uniform([0.95, 0.8, -1.5, -1.0, -1.2, -1.0], [1.05, 1.2, 1.5, 1.0, 1.2, 1.0],
                             (count, 6)).T  # fmt: skip
        kinematics = (np.full(count, 2e4), np.full(count, 5.0), np.zeros(count),
                      np.full(count, 1e5), np.full(count, 0.02), np.full(count, 2e4),
                      np.full(count, ORBIT.mean_motion_rad_s))  # fmt: skip
        return COMPILED_TENSION.at_states(*states, *kinematics)

    first = call(3000)
    kept = [np.array(a) for a in first]
    call(1000), call(5000)  # a smaller and a larger call after it, through the same inputs
    for before, now in zip(kept, first, strict=True):
        assert np.array_equal(before, now)


def test_the_compiled_formula_runs_on_one_thread(monkeypatch):
    """heyoka would evaluate a large array on several threads; the engines run one per core
    (the runner's workers), and a second thread made a run slower. Each call asks for one
    thread (the real compiled functions run, watched), and heyoka's own setting is left
    alone (no process-wide side effect)."""
    import heyoka as hy

    from tetherlift.engines import heyoka_tension

    threads = hy.get_nthreads()
    calls = []

    def watched(build):
        def built(*args):
            compiled = build(*args)
            return lambda inputs, **options: calls.append(options) or compiled(inputs, **options)

        return built

    monkeypatch.setattr(heyoka_tension, "_at_states", watched(heyoka_tension._at_states))
    monkeypatch.setattr(heyoka_tension, "_in_steps", watched(heyoka_tension._in_steps))
    ones = np.ones(100_000)
    formula = heyoka_tension.COMPILED_TENSION
    formula.at_states(*[ones] * 6, *[ones] * 7)
    formula.in_steps(np.ones((16, 6, 10)), np.arange(100_000) % 10, ones, *[ones] * 7)
    assert calls == [{"batch_parallel": False}] * 2
    assert hy.get_nthreads() == threads


def _at_rest(system: tl.TetherSystem, length_m: float):
    """Circular orbit, tether on the local vertical, turning with the orbit, fixed length."""
    y = tl.initial_state(ORBIT, tl.InitialAttitude())
    return tension_N(y, length_m, 0.0, 0.0, system, ORBIT)


def test_gravity_gradient_tension_of_a_massless_tether():
    system = tl.TetherSystem(86_000.0, 23_100.0, 0.0, 10.0, 100.0)
    n = ORBIT.mean_motion_rad_s
    reduced = 86_000.0 * 23_100.0 / system.total_mass_kg
    for length in (1e3, 5e4, 1e5):
        tension = _at_rest(system, length)
        expected = 3.0 * n * n * length * reduced
        for value in tension:  # uniform: deployer, payload, least, greatest
            assert float(value) == pytest.approx(expected, rel=1e-13)


def test_tether_mass_correction_at_rest():
    """With a tether of mass rho l: T = 3 n^2 M1 q1 at the deployer and 3 n^2 m2 q2 at the
    payload (each end holds the first moment of the mass beyond it), and the greatest, at the
    c.m. (q = 0), exceeds the payload's by 3 n^2 rho q2^2 / 2."""
    m1, m2, mt, lmax = 1e5, 500.0, 500.0, 1e5  # Table 1's system: the tether as heavy as m2
    system = tl.TetherSystem(m1, m2, mt, 10.0, lmax / 1e3)
    n2 = ORBIT.mean_motion_rad_s**2
    rho = mt / lmax
    for length in (2e4, 1e5):
        m = m1 + m2 + mt
        orbiter = m1 + rho * (lmax - length)
        q1 = (m2 * length + rho * length**2 / 2) / m
        q2 = length - q1
        tension = _at_rest(system, length)
        assert float(tension.deployer_N) == pytest.approx(3 * n2 * orbiter * q1, rel=1e-12)
        assert float(tension.payload_N) == pytest.approx(3 * n2 * m2 * q2, rel=1e-12)
        assert float(tension.greatest_N) == pytest.approx(
            3 * n2 * (m2 * q2 + rho * q2**2 / 2), rel=1e-12
        )
        assert float(tension.least_N) == pytest.approx(3 * n2 * m2 * q2, rel=1e-12)
        # and the closed form in the masses at full length: 3 n^2 l m1 (m2 + mt/2) / m
        if length == lmax:
            assert float(tension.deployer_N) == pytest.approx(
                3 * n2 * lmax * m1 * (m2 + mt / 2) / m, rel=1e-12
            )


@pytest.mark.parametrize("engine", engines_of("rigid"))
def test_a_quiet_tether_on_the_vertical_holds_the_gravity_gradient_tension(circular_system, engine):
    """A simulated run at full length on the vertical: the closed form at the start, to
    rounding, and near it over the whole wait. (The run starts the c.m. on a Keplerian orbit,
    which the tether's quadrupole force makes oscillate radially by about 3 mubar (l/a)^2:
    a few parts in 1e3 of the tension.)"""
    options = tl.ENGINES[engine].options_type()
    result = tl.simulate(
        circular_system, ORBIT, tl.InitialAttitude(pitch_deg=-1e-3), tl.FullLength(), options,
        sample_dt_s=60.0,
    )  # fmt: skip
    m1, m2, mt, lmax = 86_000.0, 23_100.0, 500.0, 1e5
    m, n2 = m1 + m2 + mt, ORBIT.mean_motion_rad_s**2
    deployer = 3 * n2 * lmax * m1 * (m2 + mt / 2) / m  # the trajectory's tension
    q2 = lmax * (m1 + mt / 2) / m
    payload = 3 * n2 * m2 * q2  # the least along this tether (the payload is the lighter end)
    greatest = payload + 1.5 * n2 * mt / lmax * q2**2  # at the c.m.
    assert result.released and result.taut is True and result.status_reason == ""
    assert result.trajectory.tension_N[0] == pytest.approx(deployer, rel=1e-9)
    s = m1 * (m2 + mt / 2) / m**2 * (lmax / (ORBIT.semimajor_axis_km * 1e3)) ** 2
    assert result.tension_at_release_N == pytest.approx(deployer, rel=100 * s)
    assert result.tension_min_N == pytest.approx(payload, rel=100 * s)
    assert result.tension_max_N == pytest.approx(greatest, rel=100 * s)


def _positions_m(traj: tl.Trajectory, system: tl.TetherSystem):
    bodies = tl.body_positions_km(
        traj.R_km, traj.theta_rad, traj.alpha_rad, traj.gamma_rad, traj.length_km, system
    )
    return bodies["cm"] * 1e3, bodies["payload"] * 1e3


def _model_gravity(cm, payload, reduced_quadrupole):
    """The gravity Eq. (1) applies to the payload per unit mass: the field at the c.m. and its
    gradient (the potential to second order in the offset), plus the c.m.'s share of the
    quadrupole force in the orbital plane (the R and theta terms of Eq. 2)."""
    r = np.linalg.norm(cm, axis=1)[:, None]
    r_hat = cm / r
    offset = payload - cm
    field = -K * r_hat / r**2
    gradient = K / r**3 * (3 * np.sum(offset * r_hat, axis=1)[:, None] * r_hat - offset)
    return field + gradient + reduced_quadrupole


@pytest.mark.parametrize("engine", engines_of("rigid"))
def test_massless_tether_tension_is_newtons_law_on_the_payload(engine):
    """At every sample: T = m2 (gravity - acceleration) . e, the acceleration from 4th-order
    finite differences of the payload's inertial position (deployment at 13 m/s with roll,
    then the wait)."""
    system = tl.TetherSystem(86_000.0, 23_100.0, 0.0, 10.0, 100.0)
    options = tl.ENGINES[engine].options_type()
    dt = 5.0
    result = tl.simulate(
        system, ORBIT, tl.InitialAttitude(roll_deg=20, pitch_rate=0.1), tl.Uniform(13.0),
        options, sample_dt_s=dt,
    )  # fmt: skip
    traj = result.trajectory
    assert result.released
    regular = np.isclose(np.mod(traj.t_s, dt), 0.0, atol=1e-9) | np.isclose(
        np.mod(traj.t_s, dt), dt, atol=1e-9
    )
    t = traj.t_s[regular]
    assert np.allclose(np.diff(t), dt)
    cm, payload = (p[regular] for p in _positions_m(traj, system))
    accel = (-payload[4:] + 16 * payload[3:-1] - 30 * payload[2:-2] + 16 * payload[1:-3]
             - payload[:-4]) / (12 * dt * dt)  # fmt: skip
    mid = slice(2, -2)
    t_mid = t[mid]
    # Skip the kink where deployment stops (the reel's impulse) and the ends.
    smooth = np.abs(t_mid - result.deployment_end_s) > 3 * dt
    e = (payload - cm)[mid]
    e /= np.linalg.norm(e, axis=1)[:, None]
    # Quadrupole force on the c.m. per unit of total mass, in the orbital plane (Eq. 2).
    R = np.linalg.norm(cm[mid], axis=1)
    r_hat = cm[mid] / R[:, None]
    normal = np.array([1.0, 0.0, 0.0])
    t_hat = np.cross(normal, r_hat)
    cos_phi = np.sum(e * r_hat, axis=1)
    m = system.total_mass_kg
    mubar = 86_000.0 * 23_100.0 / m**2
    length_m = np.interp(t_mid, traj.t_s, traj.length_km) * 1e3
    c = K * mubar * length_m**2 / R**4
    radial = 1.5 * c * (1 - 3 * cos_phi**2)
    transverse = 3 * c * cos_phi * np.sum(e * t_hat, axis=1)
    quadrupole = radial[:, None] * r_hat + transverse[:, None] * t_hat
    gravity = _model_gravity(cm[mid], payload[mid], quadrupole)
    newton = system.payload_mass_kg * np.sum((gravity - accel) * e, axis=1)
    ours = traj.tension_N[regular][mid]
    scale = np.max(np.abs(ours))
    assert np.all(np.abs(newton - ours)[smooth] < 2e-5 * scale), np.max(
        np.abs(newton - ours)[smooth] / scale
    )
    assert smooth.sum() > 0.9 * smooth.size
    # With exact inverse-square gravity the difference is the model's own truncation, of
    # the order of the tether's length over the orbit's radius.
    exact = -K * payload[mid] / np.linalg.norm(payload[mid], axis=1)[:, None] ** 3
    newton_exact = system.payload_mass_kg * np.sum((exact - accel) * e, axis=1)
    r2_over_R = 1e5 / (ORBIT.perigee_radius_km * 1e3)
    relative = np.abs(newton_exact - ours)[smooth] / np.abs(ours)[smooth]
    assert np.max(relative[ours[smooth] > 0.5 * scale]) < 3 * r2_over_R


@pytest.mark.slow
@pytest.mark.parametrize("engine", engines_of("rigid"))
def test_extremes_match_dense_sampling(circular_system, engine, monkeypatch):
    """The run's least and greatest tension against 512 points per integrator step, on the
    engine's own dense output (scipy's interpolant, heyoka's Taylor coefficients)."""
    from tetherlift import tension
    from tetherlift.engines import scipy_engine

    options = tl.ENGINES[engine].options_type()
    cases = [
        (tl.InitialAttitude(roll_deg=60), tl.Uniform(25.0)),  # slack
        (tl.InitialAttitude(roll_deg=30), tl.Uniform(15.0)),
        (tl.InitialAttitude(pitch_deg=-40, roll_deg=20), tl.FullLength()),
        (tl.InitialAttitude(roll_deg=10), tl.SmoothStart(10.0)),  # least margin at the cut-off
        (tl.InitialAttitude(roll_deg=10), tl.Exponential(10.0)),
    ]
    dense_of = []  # how to evaluate the captured run 512 times per step

    def spy_pieces(pieces, system, orbit, points_per_step=tension.POINTS_PER_STEP, **margin):
        dense_of.append(lambda: tension.run_tension(pieces, system, orbit, 512, **margin))
        return tension.run_tension(pieces, system, orbit, points_per_step, **margin)

    original_table = taylor_tension.TaylorPieces.tension

    def spy_table(table, points_per_step=tension.POINTS_PER_STEP):
        dense_of.append(lambda: original_table(table, 512)[0])
        return original_table(table, points_per_step)

    monkeypatch.setattr(scipy_engine, "run_tension", spy_pieces)
    monkeypatch.setattr(taylor_tension.TaylorPieces, "tension", spy_table)
    for attitude, scheme in cases:
        dense_of.clear()
        result = tl.simulate(circular_system, ORBIT, attitude, scheme, options)
        assert len(dense_of) == 1, "the engine computes its tension once, by one of the two"
        dense = dense_of[0]()
        assert result.tension_min_N == pytest.approx(
            dense.min_N, rel=1e-9, abs=1e-9 * result.tension_max_N
        )
        assert result.tension_max_N == pytest.approx(dense.max_N, rel=1e-9)
        assert result.tension_min_N <= dense.min_N + 1e-9 * result.tension_max_N
        assert result.tension_margin == pytest.approx(dense.margin, rel=1e-9, abs=1e-12)
        assert result.tension_margin <= dense.margin + 1e-12
        assert result.tension_margin_at_s == pytest.approx(dense.margin_at_s, abs=1e-2)


def test_a_peak_between_samples_is_not_lost_to_a_lower_one_sampled_at_its_top():
    """Two parabolic peaks: A (1.0) halfway between samples reads 0.975; B (0.99) has a
    sample at its top. The candidates are ranked by the parabola through each sample and its
    neighbours, which is exact here: A is refined, B is not within 1e-3 of it."""
    from tetherlift.tension import _near_best_extremes

    t = np.arange(0.0, 4.01, 0.1)
    values = np.maximum(1.0 - 10 * (t - 1.05) ** 2, 0.99 - 10 * (t - 3.0) ** 2)
    a_samples = {int(np.argmin(np.abs(t - 1.0))), int(np.argmin(np.abs(t - 1.1)))}
    assert values.max() == pytest.approx(0.99)  # the raw samples favour B
    chosen = _near_best_extremes(values, np.zeros(t.size, int), t, np.zeros(t.size, int))
    assert set(chosen.tolist()) <= a_samples and len(chosen) == 1


@pytest.mark.slow
def test_batch_extremes_match_dense_sampling_on_random_runs(monkeypatch):
    """Sixty random runs (every scheme, masses, orbits, attitudes; slack ones among them) in
    one batch: the extremes from the default sampling against 128 points per step on the same
    Taylor coefficients. A peak sampled low must not lose to a lower one sampled high."""
    from test_engines import _random_runs

    from tetherlift import tension

    tables = []
    original = taylor_tension.TaylorPieces.tension

    def spy(table, points_per_step=tension.POINTS_PER_STEP):
        tables.append(table)
        return original(table, points_per_step)

    monkeypatch.setattr(taylor_tension.TaylorPieces, "tension", spy)
    runs = _random_runs(60, seed=3)
    results = tl.ENGINES["heyoka_batch"].simulate_batch(runs, tl.HeyokaBatchOptions())
    dense = [r for table in tables for r in original(table, 128)]
    compared = 0
    for got, want in zip(results, dense, strict=True):
        if math.isnan(want.max_N):
            continue
        scale = max(abs(want.max_N), 1.0)
        assert abs(got.tension_max_N - want.max_N) <= 1e-9 * scale
        assert abs(got.tension_min_N - want.min_N) <= 1e-9 * scale
        compared += 1
    assert compared > 50 and any(r.taut is False for r in results)


def test_slack_runs_are_flagged_and_keep_their_numbers(circular_system):
    """Fig. 3b (25 m/s, roll 60): the tether goes slack; the status stays, the reason says so."""
    result = tl.simulate(circular_system, ORBIT, tl.InitialAttitude(roll_deg=60), tl.Uniform(25))
    assert result.status == tl.NO_RELEASE and result.status_reason == f"{tl.FLIPPED}; slack"
    assert result.taut is False and result.tension_min_N < 0 < result.tension_max_N
    assert math.isnan(result.tension_at_release_N)
    assert result.metrics()["taut"] == 0.0
    taut = tl.simulate(circular_system, ORBIT, tl.InitialAttitude(roll_deg=30), tl.Uniform(15))
    assert taut.status_reason == "" and taut.metrics()["taut"] == 1.0
    assert taut.tension_min_N > 0 and taut.tension_at_release_N > 0


def test_trajectory_tension_is_the_function_of_its_samples(circular_system):
    result = tl.simulate(
        circular_system, ORBIT, tl.InitialAttitude(roll_deg=10), tl.Exponential(10.0),
        sample_dt_s=20.0,
    )  # fmt: skip
    traj = result.trajectory
    scheme, span = tl.Exponential(10.0), tl.Span(10.0, 1e5, ORBIT.mean_motion_rad_s)
    y = np.array([traj.R_km / ORBIT.semimajor_axis_km,
                  traj.R_rate_kms / (ORBIT.semimajor_axis_km * ORBIT.mean_motion_rad_s),
                  traj.theta_rad, traj.theta_rate, traj.alpha_rad, traj.alpha_rate,
                  traj.gamma_rad, traj.gamma_rate])  # fmt: skip
    expected = tension_N(
        y, scheme.length_m(traj.t_s, span), scheme.speed_mps(traj.t_s, span),
        scheme.acceleration_mps2(traj.t_s, span), circular_system, ORBIT,
    ).deployer_N  # fmt: skip
    np.testing.assert_allclose(traj.tension_N, expected, rtol=1e-12)
    assert result.tension_min_N <= traj.tension_N.min() and traj.tension_N.max() <= (
        result.tension_max_N * (1 + 1e-12)
    )


def test_length_law_accelerations_are_exact():
    t = np.array([0.0, 100.0, 5000.0])
    np.testing.assert_allclose(
        tl.EXPONENTIAL.acceleration(t, (10.0, 1e-3)), 1e-6 * 10 * np.exp(1e-3 * t), rtol=1e-14
    )
    np.testing.assert_allclose(
        tl.SMOOTHSTEP.acceleration(t, (10.0, 1e5, 1 / 6000)),
        1e5 / 6000**2 * 6 * (1 - 2 * t / 6000),
        rtol=1e-13,
    )
    assert np.all(tl.LINEAR.acceleration(t, (10.0, 5.0)) == 0.0)


def test_no_piece_no_tension():
    assert all(math.isnan(v) for v in run_tension([], tl.TetherSystem(1, 1, 0, 1, 1), ORBIT))
    assert fixed_kinematics(5.0)(np.zeros(3))[0].tolist() == [5.0, 5.0, 5.0]


def test_steps_are_ordered_by_run_piece_and_time(monkeypatch):
    """The steps of every run, piece and time in order, as a sort on all three keys orders them:
    from a real batch (recorded in time order, sorted on run and piece only), and from a table
    whose steps were recorded out of time order (sorted on all three)."""
    from test_engines import _random_runs

    def lexsorted(table):
        buffers = list(table._buffers.values())
        piece, start, h = (np.concatenate([getattr(b, n) for b in buffers])
                           for n in ("piece", "start", "h"))  # fmt: skip
        run_of_piece = np.array([p[0] for p in table._pieces])
        kept = np.flatnonzero((piece >= 0) & (h > 0.0))
        kept = kept[np.lexsort((start[kept], piece[kept], run_of_piece[piece[kept]]))]
        return piece[kept], start[kept], run_of_piece

    tables = []
    original = taylor_tension.TaylorPieces.tension
    monkeypatch.setattr(taylor_tension.TaylorPieces, "tension",
                        lambda table, *a: tables.append(table) or original(table, *a))  # fmt: skip
    tl.ENGINES["heyoka_batch"].simulate_batch(_random_runs(40, seed=5), tl.HeyokaBatchOptions())

    shuffled = taylor_tension.TaylorPieces()
    for _ in range(2):
        shuffled.add_run(tl.TetherSystem(86_000, 23_100, 500, 10, 100), ORBIT)
    pieces = [shuffled.add_piece(run, None, ()) for run in (1, 0, 1)]
    tc = np.zeros((8, 3))
    for piece, start in [(0, 2.0), (0, 1.0), (2, 9.0), (1, 5.0), (0, 3.0), (2, 8.0), (1, 4.0)]:
        shuffled.add_step(pieces[piece], start, 1.0, tc)
    tables.append(shuffled)

    for table in tables:
        piece, start, run_of_piece = lexsorted(table)
        steps = taylor_tension._steps_of(table, run_of_piece)
        assert np.array_equal(steps.piece, piece) and np.array_equal(steps.start, start)
    assert steps.start.tolist() == [4.0, 5.0, 1.0, 2.0, 3.0, 8.0, 9.0]  # run 0, then run 1


# ------------------------------------------------------------------------ the slack margin
SPAN = tl.Span(10.0, 1e5, ORBIT.mean_motion_rad_s)
REFERENCE = tl.ScipyOptions(rtol=1e-12, atol=1e-14)
#: Runs whose least margin is inside the run, at the cut-off instant, on a steady exponential
#: deployment and in a free swing at full length (cut-off at the start).
MARGIN_CASES = {
    "uniform 25 m/s, roll 60 (slack)": (tl.InitialAttitude(roll_deg=60), tl.Uniform(25.0)),
    "smooth 10 m/s, roll 10 (slack)": (tl.InitialAttitude(roll_deg=10), tl.SmoothStart(10.0)),
    "exponential 10 m/s, roll 10": (tl.InitialAttitude(roll_deg=10), tl.Exponential(10.0)),
    "none, swing 40/20": (tl.InitialAttitude(pitch_deg=-40, roll_deg=20), tl.FullLength()),
}


def test_the_margin_counts_from_the_first_instant_one_percent_of_the_length_is_out():
    """:func:`margin_from_s` against each law's inverse at ``l0 + 1 % (l_max - l0)``, to the
    last bit of the time: the law's length there is at the target, one float earlier short."""
    target = 10.0 + 0.01 * (1e5 - 10.0)
    c = tl.Exponential(10.0).growth_rate_per_s(SPAN)
    u = next(r.real for r in np.roots([-2.0, 3.0, 0.0, -0.01]) if 0 < r.real < 1)
    inverse = {
        tl.Uniform(15.0): (target - 10.0) / 15.0,
        tl.Exponential(10.0): math.log(target / 10.0) / c,
        tl.SmoothStart(10.0): u * (1e5 - 10.0) / 10.0,
    }
    for scheme, expected in inverse.items():
        t_c = margin_from_s(scheme, SPAN)
        assert t_c == pytest.approx(expected, rel=1e-12), scheme
        assert scheme.length_m(t_c, SPAN) >= target > scheme.length_m(np.nextafter(t_c, 0), SPAN)
    assert margin_from_s(tl.FullLength(), SPAN) == 0.0  # no deployment: from the start
    assert margin_from_s(tl.Uniform(15.0), tl.Span(10.0, 10.0, SPAN.mean_motion_rad_s)) == 0.0


def test_the_margin_of_a_tether_at_rest_on_the_vertical_is_its_closed_form():
    """At rest on the local vertical: 1 for a massless tether (its tension is 3 n^2 l m_r);
    with mass the least tension is the payload's, 3 n^2 m2 q2, so the margin is
    m2 q2 / (l m_r), (m1 + mt/2) / m1 at full length."""
    n = ORBIT.mean_motion_rad_s
    m1, m2, lmax = 86_000.0, 23_100.0, 1e5
    for mt in (0.0, 500.0):
        system = tl.TetherSystem(m1, m2, mt, 10.0, lmax / 1e3)
        m = m1 + m2 + mt
        assert reduced_mass_kg(system) == pytest.approx(m1 * m2 / m, rel=1e-15)
        for length in (1e3, 5e4, lmax):
            q2 = length - (m2 * length + mt / lmax * length**2 / 2) / m
            ratio = margin_ratio(_at_rest(system, length).least_N, length, n, m1 * m2 / m)
            assert float(ratio) == pytest.approx(m2 * q2 / (length * m1 * m2 / m), rel=1e-12)
        assert float(ratio) == pytest.approx((m1 + mt / 2) / m1, rel=1e-12)
        if mt == 0.0:
            assert float(ratio) == pytest.approx(1.0, rel=1e-13)


@pytest.mark.parametrize("engine", engines_of("rigid"))
def test_a_simulated_tether_at_rest_on_the_vertical_has_the_closed_form_margin(engine):
    """Released at its first instant (on the vertical, no swing): the margin is the closed
    form, to rounding. With a small swing it waits for the release: the least margin is near
    the closed form (the c.m.'s radial oscillation, a few parts in 1e3, as the tension's
    test above), and no more than at the start, which counts."""
    options = tl.ENGINES[engine].options_type()
    m1, m2 = 86_000.0, 23_100.0
    for mt in (0.0, 500.0):
        system = tl.TetherSystem(m1, m2, mt, 10.0, 100.0)
        closed = (m1 + mt / 2) / m1
        rest = tl.simulate(system, ORBIT, tl.InitialAttitude(), tl.FullLength(), options)
        assert rest.released and rest.release_time_s == 0.0
        assert rest.tension_margin == pytest.approx(closed, rel=1e-14)
        assert rest.tension_margin_at_s == 0.0
        swing = tl.simulate(system, ORBIT, tl.InitialAttitude(pitch_deg=-1e-3), tl.FullLength(),
                            options)  # fmt: skip
        s = m1 * (m2 + mt / 2) / system.total_mass_kg**2 * (1e5 / 7516e3) ** 2
        assert swing.released and swing.release_time_s > 1e3
        assert closed * (1 - 100 * s) < swing.tension_margin <= closed * (1 + 1e-9)


def _reference_run(system, attitude, scheme, monkeypatch):
    """The reference engine's run sampled every 5 s, and its pieces (its dense output)."""
    from tetherlift import tension
    from tetherlift.engines import scipy_engine

    captured = []

    def spy(pieces, *args, **kwargs):
        captured.append(pieces)
        return tension.run_tension(pieces, *args, **kwargs)

    with monkeypatch.context() as patch:
        patch.setattr(scipy_engine, "run_tension", spy)
        result = tl.simulate(system, ORBIT, attitude, scheme, REFERENCE, sample_dt_s=5.0)
    return result, captured[0]


def _ratio_on(pieces, system, t_s: float) -> float:
    """The margin's ratio at ``t_s`` on a run's dense output (at a kink of the length law,
    the lesser of its two sides), by the NumPy formula."""
    n = ORBIT.mean_motion_rad_s
    tau = np.array([n * t_s])
    values = []
    for piece in pieces:
        if piece.step_tau[0] <= tau[0] <= piece.step_tau[-1]:
            kinematics = piece.kinematics(tau / n)
            y = np.asarray(piece.states(tau), dtype=float).reshape(8, 1)
            least = tension_N(y, *kinematics, system, ORBIT).least_N
            values.append(float(margin_ratio(least, kinematics[0], n, reduced_mass_kg(system))[0]))
    return min(values)


@pytest.mark.slow
@pytest.mark.parametrize("engine", engines_of("rigid"))
def test_the_margin_is_the_least_ratio_after_the_cut_off_and_is_where_it_is_said(
    circular_system, engine, monkeypatch
):
    """Against the NumPy formula on the reference's states every 5 s from the cut-off to the
    end: no sample's ratio is below the margin, and the margin is no further below the
    least sample than the ratio moves between samples; on the reference's dense output the
    ratio at ``tension_margin_at_s`` is the margin."""
    n, m_r = ORBIT.mean_motion_rad_s, reduced_mass_kg(circular_system)
    options = tl.ENGINES[engine].options_type()
    for name, (attitude, scheme) in MARGIN_CASES.items():
        ref, pieces = _reference_run(circular_system, attitude, scheme, monkeypatch)
        run = tl.simulate(circular_system, ORBIT, attitude, scheme, options)
        traj = ref.trajectory
        y = np.array([traj.R_km / ORBIT.semimajor_axis_km,
                      traj.R_rate_kms / (ORBIT.semimajor_axis_km * n),
                      traj.theta_rad, traj.theta_rate, traj.alpha_rad, traj.alpha_rate,
                      traj.gamma_rad, traj.gamma_rate])  # fmt: skip
        length = scheme.length_m(traj.t_s, SPAN)
        least = tension_N(y, length, scheme.speed_mps(traj.t_s, SPAN),
                          scheme.acceleration_mps2(traj.t_s, SPAN), circular_system,
                          ORBIT).least_N  # fmt: skip
        ratio = margin_ratio(least, length, n, m_r)
        cut = margin_from_s(scheme, SPAN)
        after = ratio[traj.t_s >= cut]
        assert after.size > 100, name
        assert run.tension_margin <= after.min() + 1e-10 * max(abs(after.min()), 1.0), name
        assert run.tension_margin >= after.min() - np.max(np.abs(np.diff(after))), name
        assert cut <= run.tension_margin_at_s <= traj.t_s[-1], name
        assert _ratio_on(pieces, circular_system, run.tension_margin_at_s) == pytest.approx(
            run.tension_margin, rel=1e-8, abs=1e-10
        ), name


@pytest.mark.parametrize("engine", engines_of("rigid"))
def test_a_least_margin_at_the_cut_off_is_the_ratio_there(circular_system, engine, monkeypatch):
    """Smooth start at 10 m/s, roll 10: the tether goes slack in the first seconds, and from
    the cut-off on the ratio rises: the margin is the ratio at the cut-off instant itself
    (on the dense output, not at a sample near it), and that is where it is said to be."""
    attitude, scheme = MARGIN_CASES["smooth 10 m/s, roll 10 (slack)"]
    cut = margin_from_s(scheme, SPAN)
    ref, pieces = _reference_run(circular_system, attitude, scheme, monkeypatch)
    run = tl.simulate(circular_system, ORBIT, attitude, scheme, tl.ENGINES[engine].options_type())
    assert run.taut is False and run.tension_margin < 0
    assert run.tension_margin_at_s == cut
    assert run.tension_margin == pytest.approx(_ratio_on(pieces, circular_system, cut), rel=1e-9)
    assert ref.tension_margin == pytest.approx(_ratio_on(pieces, circular_system, cut), rel=1e-14)


# The extremes' search on hand-made samples: which samples are refined (_near_best_extremes),
# a sample's neighbours in its piece (_windows), the parabola's vertex (_vertices) and the
# zoom on a window (_zoom), each against values worked out by hand.


def _refined(scored, group, piece=None, tau=None):
    from tetherlift.tension import _near_best_extremes

    scored = np.asarray(scored, dtype=float)
    n = scored.size
    piece = np.arange(n) if piece is None else np.asarray(piece)  # own piece: no parabola
    tau = np.arange(n, dtype=float) if tau is None else np.asarray(tau, dtype=float)
    chosen = _near_best_extremes(scored, np.asarray(group), tau, piece)
    assert chosen.dtype.kind == "i"  # indices
    return chosen.tolist()


def test_no_sample_no_candidate_and_a_single_sample_is_one():
    assert _refined([], []) == []
    assert _refined([3.0], [0]) == [0]


def test_the_local_maxima_of_each_group_stop_at_its_ends():
    """Four runs; a run's first and last sample are compared with their own run only. Run 0's
    end (2.0) is its best although run 1 starts higher; run 1 keeps its start (5.0) and end
    (4.99995, within 1e-3) but not 4.9999, whose right neighbour is higher; run 2's start
    (3.0) is its best although run 1 ends higher; in run 3, 0.9999 follows a higher sample."""
    scored = [1.0, 0.5, 2.0, 5.0, 4.9998, 4.9999, 4.99995, 3.0, 1.0, 1.0, 0.9999, 0.5]
    group = [0, 0, 0, 1, 1, 1, 1, 2, 2, 3, 3, 3]
    assert _refined(scored, group) == [2, 3, 6, 7, 9]


def test_near_best_is_within_a_thousandth_of_the_best_or_of_one():
    """Per run, the peaks within ``1e-3 max(|best|, 1)`` of its best, at most four, the highest
    first: 0.999 is on the bound (kept) and 0.9985 beyond it; at 1000 the bound is 1 (999.5
    kept, 998.9 not); of six near-equal peaks the four highest."""
    scored = [1.0, 0.0, 0.999, 0.0, 0.9985]
    scored += [1000.0, 0.0, 999.5, 0.0, 998.9]
    scored += [1.0, 0.0, 1.0001, 0.0, 0.9999, 0.0, 1.0002, 0.0, 0.9998, 0.0, 1.00005]
    group = [0] * 5 + [1] * 5 + [2] * 11
    assert _refined(scored, group) == [0, 2, 5, 7, 16, 12, 20, 10]
    assert _refined([0.5, 0.0, 0.4985, 0.0, 0.4992], [0] * 5) == [0, 4]  # the bound is 1e-3


def test_a_peak_is_ranked_by_the_parabola_within_its_piece_only():
    """Piece 1 starts with a sample (1.0) after a far lower one of piece 0: the parabola
    through both would put a peak of 1.71 there, but the two sides of a kink are different
    laws, so it counts as sampled (1.0) and loses to piece 2's peak (1.2, symmetric)."""
    scored = [-5.0, -6.0, -5.0, 1.0, 0.9, 0.0, 1.0, 1.2, 1.0]
    piece = [0, 0, 0, 1, 1, 1, 2, 2, 2]
    assert _refined(scored, [0] * 9, piece) == [7]


def test_a_peak_is_estimated_from_its_own_neighbours():
    """B's samples around its peak are those of ``1.25 - 2/3 (t - 0.3)^2``: the parabola
    through them puts the peak at 1.25 and ranks B above A, sampled at its top (1.2, not
    within 1e-3 of 1.25). The samples two away from B's (0.5 before, 1.0 after) lie off that
    parabola (through 0.5 and B's top two samples it would peak at 1.195, below A)."""
    g = [1.25 - 2.0 / 3.0 * (t - 0.3) ** 2 for t in (-1.0, 0.0, 1.0)]
    scored = [1.0, 1.2, 1.0, 0.5, *g, 1.0]
    piece = [0, 0, 0, 1, 1, 1, 1, 1]
    assert _refined(scored, [0] * 8, piece) == [5]


def test_a_samples_window_is_its_neighbours_in_its_own_piece():
    from tetherlift.tension import _windows

    piece = np.array([0, 0, 0, 1, 1, 2])
    lo, hi = _windows(piece, np.arange(6))
    assert lo.tolist() == [0, 0, 1, 3, 3, 5]
    assert hi.tolist() == [1, 2, 2, 4, 4, 5]
    piece = np.array([0, 1, 1, 2, 2])
    lo, hi = _windows(piece, np.array([0, 1, 2, 3, 4]))
    assert lo.tolist() == [0, 1, 1, 3, 3]
    assert hi.tolist() == [0, 2, 2, 4, 4]


@pytest.mark.filterwarnings("error")  # flat and straight samples are no floating-point event
def test_the_vertex_of_the_parabola_through_three_samples():
    """Per row, the peak of the parabola through samples ``j - 1, j, j + 1``, by hand:
    ``(0, 0), (1, 2), (2, 1)`` give ``-1.5 x^2 + 3.5 x``, whose vertex is 49/24 (and the same
    shifted by 2 at the row's end); ``(x - 0.5)^2`` has its vertex 0 (a minimum); three samples
    of ``3 - (x - 1.3)^2`` on an uneven grid give 3. On the row's ends, on a straight line and
    on a plateau (no vertex, or none of its own) it is the sample itself."""
    from tetherlift.tension import _vertices

    x = np.arange(5.0)
    rows = [
        (x, [0.0, 2.0, 1.0, 7.0, 0.0], 1, 49 / 24),
        (x, [9.0, 0.0, 1.0, 2.0, 0.0], 3, 49 / 24),
        (x, [0.25, 0.25, 2.25, 6.25, 12.25], 1, 0.0),
        (np.array([0.0, 0.5, 2.0, 3.0, 4.0]), None, 1, 3.0),
        (x, [4.0, 5.0, 6.0, 5.0, 4.0], 0, 4.0),
        (x, [0.0, 1.0, 3.0, 4.0, 2.0], 4, 2.0),
        (x, [0.0, 1.0, 2.0, 3.0, 4.0], 2, 2.0),
        (x, [2.0, 2.0, 2.0, 2.0, 2.0], 2, 2.0),
        (np.ones(5), [2.0, 2.0, 2.0, 2.0, 2.0], 2, 2.0),  # a collapsed window
    ]
    grid = np.array([r[0] for r in rows])
    values = np.array([3.0 - (r[0] - 1.3) ** 2 if r[1] is None else r[1] for r in rows])
    out = _vertices(grid, values, np.array([r[2] for r in rows]))
    assert out.dtype == float
    np.testing.assert_allclose(out, [r[3] for r in rows], rtol=1e-14, atol=1e-15)


def test_the_zoom_narrows_on_the_best_samples_neighbours():
    """Four stages of nine points, each between the previous stage's best sample's neighbours:
    on [0, 1], ``t`` (best at the right end) is zoomed on [7/8, 1], [63/64, 1], [511/512, 1];
    ``-t`` on [0, 1/8], ...; ``-(t - 1/2)^2`` on [3/8, 5/8], [15/32, 17/32], [63/128, 65/128].
    Their maxima are 1, 0 and 0; a function undefined (NaN) below 1/2 and ``2 - t`` above has
    its maximum 1.5 at 1/2. Every window here is exact in binary."""
    from tetherlift.tension import _zoom

    grids = []

    def evaluate(grid):
        grids.append(grid.copy())
        t = grid
        nan_below = np.where(t[3] < 0.5, np.nan, 2.0 - t[3])
        return np.stack([t[0], -t[1], -((t[2] - 0.5) ** 2), nan_below])

    out = _zoom(np.zeros(4), np.ones(4), evaluate)
    np.testing.assert_allclose(out, [1.0, 0.0, 0.0, 1.5], rtol=0, atol=1e-15)
    windows = [
        [(0, 1), (7 / 8, 1), (63 / 64, 1), (511 / 512, 1)],
        [(0, 1), (0, 1 / 8), (0, 1 / 64), (0, 1 / 512)],
        [(0, 1), (3 / 8, 5 / 8), (15 / 32, 17 / 32), (63 / 128, 65 / 128)],
        [(0, 1), (3 / 8, 5 / 8), (15 / 32, 17 / 32), (63 / 128, 65 / 128)],
    ]
    assert len(grids) == 4
    for stage, grid in enumerate(grids):
        assert grid.shape == (4, 9)
        for row, by_stage in enumerate(windows):
            lo, hi = by_stage[stage]
            assert grid[row].tolist() == [lo + (hi - lo) * k / 8 for k in range(9)], (row, stage)


def test_signed_tension_is_the_greatest_or_minus_the_least():
    """Both extremes as maxima: ``greatest_N`` for sign +1, ``-least_N`` for sign -1."""
    from tetherlift.tension import TensionAlongTether, _signed

    least, greatest = np.array([[1.0, 2.0], [3.0, 4.0]]), np.array([[5.0, 6.0], [7.0, 8.0]])
    tension = TensionAlongTether(least + 0.5, least + 0.25, least, greatest)
    out = _signed(tension, np.array([[1.0], [-1.0]]))
    assert out.tolist() == [[5.0, 6.0], [-3.0, -4.0]]
    assert _signed(tension, -1.0).tolist() == [[-1.0, -2.0], [-3.0, -4.0]]


def test_a_batchs_tension_does_not_depend_on_when_its_chunks_are_folded(
    circular_system, circular_orbit, monkeypatch
):
    """Many runs of a few chunks each (short chunks) in one batch: their steps folded as often
    as possible (a tiny memory bound: each run's count of chunks done and steps dropped kept
    as it goes) or never before the end give the same numbers to the bit."""

    runs = [(circular_system, circular_orbit, tl.InitialAttitude(roll_deg=roll), scheme,
             tl.SimulatedRelease())
            for rate in np.linspace(4.0, 40.0, 16).tolist()
            for scheme in (tl.Uniform(rate), tl.Exponential(rate_mps=rate))
            for roll in (0.0, 20.0)]  # fmt: skip
    # 64 runs: more records than a block holds, so that the memory bound is looked at.
    engine, options = tl.ENGINES["heyoka_batch"], tl.HeyokaBatchOptions()
    monkeypatch.setattr(taylor_tension, "STEPS_PER_CHUNK", 16)
    got = {}
    for cap in (1 << 40, 1 << 12):
        monkeypatch.setattr(taylor_tension, "MAX_RECORDED_BYTES", cap)
        got[cap] = [(r.status, r.tension_min_N, r.tension_max_N, r.tension_at_release_N,
                     r.tension_margin, r.tension_margin_at_s)
                    for r in engine.simulate_batch(runs, options)]  # fmt: skip
    assert all(r.rhs_evaluations > 2 * 16 for r in engine.simulate_batch(runs, options))
    assert got[1 << 12] == got[1 << 40]
