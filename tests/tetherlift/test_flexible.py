"""The flexible (lumped-mass) engine against what is independently known (docs/flexible.md).

A stiff dumbbell on the local vertical of a circular orbit (its static stretch, its axial
bounce from the linearised spring in the gravity gradient, its in-plane and out-of-plane
librations at sqrt(3) n and 2 n); energy and angular momentum conserved without damping and
deployment, energy only lost with damping; Newton's law on the simulated payload (a slack
tether never pushes); the rigid model as the limit of a stiff tether; the J2 secular rates of
the released orbit; mass and momentum through the bead-adding rule. Each test integrates a
few bodies for a fraction of an orbit.
"""

import math

import numpy as np
import pytest

import tetherlift as tl
from tetherlift.engines import FlexibleOptions, engines_of
from tetherlift.engines.flexible import equations, released
from tetherlift.engines.flexible.engine import full_length_state, propagate_full_length
from tetherlift.engines.flexible.tether import Tether, add_bead, chord_state, deployment_stages

ORBIT = tl.InitialOrbit(7516.0)
N_RAD_S = ORBIT.mean_motion_rad_s
PERIOD_S = 2 * math.pi / N_RAD_S
MASSLESS = tl.TetherSystem(86_000.0, 23_100.0, 0.0, 10.0, 100.0)
REDUCED_KG = 86_000.0 * 23_100.0 / 109_100.0
#: The rigid tether's slack margin: NaN for the flexible one (its slack is counted instead).
RIGID_ONLY = ("tension_margin", "tension_margin_at_s")


def _period_s(t, x):
    """The mean period of an oscillation ``x(t)``, from its crossings of its mean (both ways,
    interpolated), and the upward ones."""
    x = x - x.mean()
    at = np.where(np.sign(x[:-1]) != np.sign(x[1:]))[0]
    crossings = t[at] - x[at] * (t[at + 1] - t[at]) / (x[at + 1] - x[at])
    assert len(crossings) >= 4, "fewer than one and a half periods sampled"
    up = crossings[x[at + 1] > 0]
    return 2 * (crossings[-1] - crossings[0]) / (len(crossings) - 1), up


def _bodies(rows):
    return rows[:, :6], rows[:, 6:].reshape(len(rows), -1, 6)


def _chord(system, options, rows):
    t = Tether.of(system, ORBIT, options)
    reference, bodies = _bodies(rows)
    return chord_state(reference, bodies, t.masses(t.beads, t.segment), t.kappa)


# ------------------------------------------------------------------------- the dumbbell
def test_a_stiff_dumbbell_bounces_about_its_static_stretch_at_the_spring_frequency():
    """Released unstretched on the local vertical, the tether (no mass: one segment) bounces
    between rest length and twice the static stretch 3 n^2 l m_r / (EA - 3 n^2 l m_r); the
    bounce's frequency is the high root of Hill's equations with a spring along the vertical,
    w^4 - (K + 4 n^2) w^2 + 3 n^2 (K - 3 n^2) = 0 with K = EA / (l m_r)."""
    EA = 1e7
    options = FlexibleOptions(EA_N=EA, initial_strain="none")
    reference, bodies = full_length_state(MASSLESS, ORBIT, tl.InitialAttitude(), options)
    t = np.arange(0.0, 900.0, 1.0)
    rows = propagate_full_length(MASSLESS, ORBIT, options, reference, bodies, t)
    _, b = _bodies(rows)
    strain = np.linalg.norm(b[:, 0, 0:3] - b[:, 1, 0:3], axis=1) - 1.0  # l_max = 1
    n2, K = N_RAD_S**2, EA / (1e5 * REDUCED_KG)
    static = 3 * n2 / (K - 3 * n2)
    assert static == pytest.approx(3 * n2 * 1e5 * REDUCED_KG / EA, rel=1e-3)
    period, crossings = _period_s(t, strain)
    b_, c_ = K + 4 * n2, 3 * n2 * (K - 3 * n2)
    bounce = math.sqrt((b_ + math.sqrt(b_ * b_ - 4 * c_)) / 2)
    assert 2 * math.pi / period == pytest.approx(bounce, rel=1e-4)
    whole = (t >= crossings[0]) & (t < crossings[-1])
    assert strain[whole].mean() == pytest.approx(static, rel=1e-3)
    assert strain.max() == pytest.approx(2 * static, rel=1e-2) and strain.min() > -1e-9 * static


@pytest.mark.parametrize(
    ("attitude", "row", "rate"),
    [
        (tl.InitialAttitude(pitch_deg=1.0), 4, math.sqrt(3.0)),
        (tl.InitialAttitude(roll_deg=1.0), 6, 2.0),
    ],
    ids=["pitch", "roll"],
)
def test_small_librations_have_the_gravity_gradient_frequencies(attitude, row, rate):
    """In-plane libration at sqrt(3) n, out-of-plane at 2 n, measured on the orbiter-payload
    chord of a tether with mass and beads (the c.m.'s own radial oscillation, set off by the
    tether's quadrupole, moves both by 3e-4)."""
    system = tl.TetherSystem(86_000.0, 23_100.0, 500.0, 10.0, 100.0)
    options = FlexibleOptions(EA_N=1e8, beads=2)
    reference, bodies = full_length_state(system, ORBIT, attitude, options)
    t = np.linspace(0.0, 1.3 * PERIOD_S, 1301)
    rows = propagate_full_length(system, ORBIT, options, reference, bodies, t)
    period, _ = _period_s(t, _chord(system, options, rows)[row])
    assert 2 * math.pi / period / N_RAD_S == pytest.approx(rate, rel=5e-4)


# ------------------------------------------------------------------------- invariants
def _shaken(system, orbit, options):
    """A tether of three beads, librating, bowed (beads about 1 km off the line) and with
    the payload pushed in by 2 % of a segment: it goes slack and snaps taut again."""
    attitude = tl.InitialAttitude(pitch_deg=-30, roll_deg=20, pitch_rate=0.3)
    reference, bodies = full_length_state(system, orbit, attitude, options)
    bodies = bodies.copy()
    rng = np.random.default_rng(1)
    bodies[1:-1, 0:3] += rng.normal(0.0, 0.01, (len(bodies) - 2, 3))
    bodies[0, 0:3] -= 0.02 * (bodies[0, 0:3] - bodies[1, 0:3])
    return reference, bodies


def _invariants(system, orbit, options, rows):
    t = Tether.of(system, orbit, options)
    reference, bodies = _bodies(rows)
    masses = t.masses(t.beads, t.segment)
    rest = t.rest_lengths(t.beads, t.segment)
    energy = equations.energy(reference, bodies, masses, rest, t.EA, options.gravity, t.kappa,
                              t.j2, t.pole)  # fmt: skip
    momentum = equations.angular_momentum(reference, bodies, masses, t.kappa)
    _, _, eps, _ = equations.strains(
        [bodies[:, i, 0:3].T for i in range(bodies.shape[1])],
        [bodies[:, i, 3:6].T for i in range(bodies.shape[1])],
        rest, [0.0] * len(rest), equations.NUMPY_OPS,
    )  # fmt: skip
    elastic = sum(0.5 * t.EA * L * np.maximum(e, 0.0) ** 2 for e, L in zip(eps, rest, strict=True))
    return energy, momentum, np.array(eps), elastic, np.array(t.pole)


@pytest.mark.parametrize("gravity", ["tidal", "point", "j2"])
def test_energy_and_angular_momentum_are_conserved_through_slack_and_snap(circular_system, gravity):
    """No damping, no deployment: the reference orbit's and the tether's energy (kinetic,
    gravitational, elastic) each constant, the tether's to the tolerance times its greatest
    elastic energy, through slack episodes (a segment
    that pushed, or a switch at the wrong instant, would not conserve the elastic energy of
    a tether that never pushes); the angular momentum too (under J2 its component along
    Earth's axis)."""
    orbit = tl.InitialOrbit(7516.0, 0.1)
    options = FlexibleOptions(EA_N=1e6, beads=3, gravity=gravity, inclination_deg=40.0,
                              perigee_argument_deg=30.0)  # fmt: skip
    reference, bodies = _shaken(circular_system, orbit, options)
    t = np.linspace(0.0, 0.15 * orbit.period_s, 301)
    rows = propagate_full_length(circular_system, orbit, options, reference, bodies, t)
    (e_orbit, e_tether), (l_orbit, l_tether), eps, elastic, pole = _invariants(
        circular_system, orbit, options, rows
    )
    assert eps.min() < -0.01 and eps.max() > 0  # it went slack and taut again
    scale = elastic.max()
    assert np.ptp(e_orbit) < 1e-12 and np.ptp(e_tether) < options.tol * scale
    if gravity == "j2":
        l_orbit, l_tether = l_orbit @ pole, l_tether @ pole
    assert np.all(np.ptp(l_orbit, axis=0) < 1e-12)
    assert np.all(np.ptp(l_tether, axis=0) < 1e-11 * np.abs(l_tether).max())


def test_with_damping_energy_only_decreases(circular_system):
    options = FlexibleOptions(EA_N=1e6, beads=3, damping_ratio=0.3)
    reference, bodies = _shaken(circular_system, ORBIT, options)
    t = np.linspace(0.0, 0.1 * PERIOD_S, 201)
    rows = propagate_full_length(circular_system, ORBIT, options, reference, bodies, t)
    (e_orbit, e_tether), _, _, elastic, _ = _invariants(circular_system, ORBIT, options, rows)
    assert np.ptp(e_orbit) < 1e-12
    assert np.all(np.diff(e_tether) < 1e-12 * elastic.max())
    assert e_tether[0] - e_tether[-1] > 0.1 * elastic.max()  # and it does lose energy


# ------------------------------------------------------------------- Newton on the payload
def test_a_slack_tether_never_pushes_the_payload():
    """Deployment at 13.25 m/s with a stiff tether: at the end of deployment the reel stops,
    the payload bounces back further than the static stretch and the tether goes slack. From
    the payload's sampled positions (4th-order differences), the tether's force on it is its
    mass (with half of its segment's) times its acceleration less gravity: at every sample it
    is the segment's tension, towards the next bead (a pull), and it vanishes while the
    segment is slack; every segment tension >= 0."""
    system = tl.TetherSystem(86_000.0, 23_100.0, 500.0, 10.0, 100.0)
    options = FlexibleOptions(EA_N=1e7, beads=2, gravity="point")
    dt = 0.2
    result = tl.simulate(system, ORBIT, tl.InitialAttitude(), tl.Uniform(13.25), options,
                         sample_dt_s=dt)  # fmt: skip
    assert result.released and result.slack_episodes > 0 and result.taut is False
    assert result.status_reason == tl.SLACK and result.tension_min_N == 0.0
    beads = result.beads
    assert np.nanmin(beads.segment_tension_N) >= 0.0
    t = beads.t_s
    regular = np.isclose(np.mod(t + 1e-9, dt), 0.0, atol=1e-6)
    late = regular & (t > result.deployment_end_s + 3 * dt)  # the full tether, steps apart
    x = beads.positions_km[late] * 1e3
    assert np.allclose(np.diff(t[late]), dt)
    payload, bead = x[:, 0], x[:, 1]
    accel = (-payload[4:] + 16 * payload[3:-1] - 30 * payload[2:-2] + 16 * payload[1:-3]
             - payload[:-4]) / (12 * dt * dt)  # fmt: skip
    mid = slice(2, -2)
    K = tl.MU_EARTH_KM3_S2 * 1e9
    gravity = -K * payload[mid] / np.linalg.norm(payload[mid], axis=1)[:, None] ** 3
    lumped = system.payload_mass_kg + 0.5 * system.tether_mass_kg / 3  # and half a segment
    force = lumped * (accel - gravity)
    towards = bead[mid] - payload[mid]
    towards /= np.linalg.norm(towards, axis=1)[:, None]
    along = np.sum(force * towards, axis=1)
    tension = beads.segment_tension_N[late][mid, 0]
    # Away from the kinks where the segment goes slack or snaps taut (the difference stencil
    # straddles them), the force is the segment's tension, along it: never a push.
    smooth = np.convolve(tension == 0.0, np.ones(5), "same") % 5 == 0
    noise = 2e-3 * tension.max()
    assert np.all(along[smooth] > -noise)
    np.testing.assert_allclose(along[smooth], tension[smooth], atol=noise)
    assert np.sum(smooth & (tension == 0.0)) > 10  # slack samples were checked
    sideways = force - along[:, None] * towards
    assert np.max(np.linalg.norm(sideways[smooth], axis=1)) < noise


# ---------------------------------------------------------------------- the rigid limit
def test_a_stiffer_tether_converges_to_the_rigid_model():
    """A libration at full length (pitch -30, roll 10) released at the vertical, with the
    rigid model's gravity: as EA grows, delta, the apogee gain and the release time approach
    the rigid engine's on the same run; at EA = 1e8 N within 1e-3 (the long table of bead
    counts and stiffnesses, deployments included: docs/flexible.md)."""
    system = tl.TetherSystem(86_000.0, 23_100.0, 500.0, 10.0, 100.0)
    attitude = tl.InitialAttitude(pitch_deg=-30.0, roll_deg=10.0)
    rigid = tl.simulate(system, ORBIT, attitude, tl.FullLength(), tl.HeyokaOptions())
    errors = []
    for EA in (1e6, 1e7, 1e8):
        run = tl.simulate(
            system, ORBIT, attitude, tl.FullLength(), FlexibleOptions(EA_N=EA, beads=2)
        )
        assert run.released and run.taut
        errors.append([abs(getattr(run, m) / getattr(rigid, m) - 1)
                       for m in ("delta", "apogee_gain_km", "release_time_s")])  # fmt: skip
    errors = np.array(errors)
    assert np.all(np.diff(errors, axis=0) < 0), errors  # each one shrinks with EA
    assert np.all(errors[-1] < 1e-3), errors
    assert np.all(errors[0] > 3e-3), errors  # and a soft tether is told apart


def test_a_deployment_converges_to_the_rigid_model_too():
    """A deployment that starts at 13.25 m/s and slows to 0.5 m/s (the tether stays taut;
    a uniform one stops at full speed and a stiff tether snaps), 500 kg of tether on 2 beads:
    at EA = 1e7 N the flexible run is within 1e-3 of the rigid one in delta and 1.5e-3 in the
    gain and the release time, and closer than at 1e6. The paid-out material's momentum (F3)
    matters here: its sign turned moves delta by 2.4e-3."""
    system = tl.TetherSystem(86_000.0, 23_100.0, 500.0, 10.0, 100.0)
    scheme = tl.RateProfile(13.25, 13.25, 13.25, 0.5, max_rate_mps=14.0)
    rigid = tl.simulate(system, ORBIT, tl.InitialAttitude(), scheme, tl.HeyokaOptions())
    errors = {}
    for EA in (1e6, 1e7):
        run = tl.simulate(
            system, ORBIT, tl.InitialAttitude(), scheme, FlexibleOptions(EA_N=EA, beads=2)
        )
        assert run.released and run.taut
        errors[EA] = [abs(getattr(run, m) / getattr(rigid, m) - 1)
                      for m in ("delta", "apogee_gain_km", "release_time_s")]  # fmt: skip
    assert errors[1e7][0] < 1e-3 and max(errors[1e7][1:]) < 1.5e-3, errors
    assert all(a > b for a, b in zip(errors[1e6], errors[1e7], strict=True)), errors


# --------------------------------------------------------------------------------- J2
def test_the_released_orbit_regresses_at_the_j2_secular_rates(circular_system):
    """Released from a libration under J2 (orbit inclined 40 deg to the equator), the payload
    propagated for 20 orbits: its node and perigee move at the secular rates
    -3/2 n J2 (R_e/p)^2 cos i and 3/4 n J2 (R_e/p)^2 (5 cos^2 i - 1); the apogee the run
    reports is the first one the payload reaches, not the osculating conic's."""
    options = FlexibleOptions(
        beads=0, gravity="j2", inclination_deg=40.0, perigee_argument_deg=30.0
    )
    run = tl.simulate(circular_system, ORBIT, tl.InitialAttitude(pitch_deg=-45.0), tl.FullLength(),
                      options)  # fmt: skip
    assert run.released
    t = Tether.of(circular_system, ORBIT, options)
    x0 = run.release_position_km / t.a_km
    v0 = run.release_velocity_kms / (t.a_km * t.n_rad_s)
    a2 = run.semimajor_axis_after_km / t.a_km
    period = 2 * math.pi * a2**1.5
    times = np.linspace(0.0, 20 * period, 20 * 200 + 1)
    states = released.propagate(x0, v0, times, t.j2, t.pole, 1e-12)
    pos, vel = states[:, 0:3], states[:, 3:6]
    pole = np.array(t.pole)
    h = np.cross(pos, vel)
    node = np.cross(pole, h)
    q1 = np.cross(pole, [1.0, 0.0, 0.0])
    q1 /= np.linalg.norm(q1)
    q2 = np.cross(pole, q1)
    r = np.linalg.norm(pos, axis=1)
    ecc = np.cross(vel, h) - pos / r[:, None]
    node_hat = node / np.linalg.norm(node, axis=1)[:, None]
    h_hat = h / np.linalg.norm(h, axis=1)[:, None]
    ascending = np.unwrap(np.arctan2(node @ q2, node @ q1))
    perigee = np.unwrap(np.arctan2(np.sum(np.cross(h_hat, node_hat) * ecc, axis=1),
                                   np.sum(node_hat * ecc, axis=1)))  # fmt: skip
    a = np.mean(-0.5 / (0.5 * np.sum(vel * vel, axis=1) - 1.0 / r))
    e = np.mean(np.linalg.norm(ecc, axis=1))
    i = np.arccos(np.mean(h_hat @ pole))
    factor = a**-1.5 * t.j2 / (a * (1 - e * e)) ** 2  # n J2 (R_e/p)^2
    assert np.polyfit(times, ascending, 1)[0] == pytest.approx(
        -1.5 * factor * math.cos(i), rel=1e-2
    )
    assert np.polyfit(times, perigee, 1)[0] == pytest.approx(
        0.75 * factor * (5 * math.cos(i) ** 2 - 1), rel=1e-2
    )
    fine = np.linspace(0.0, period, 20_001)
    highest = np.max(
        np.linalg.norm(released.propagate(x0, v0, fine, t.j2, t.pole, 1e-12)[:, :3], axis=1)
    )
    assert run.apogee_radius_after_km == pytest.approx(highest * t.a_km, abs=1e-3)
    assert abs(run.apogee_radius_after_km - run.release_elements.apogee_radius_km) > 0.05


# ------------------------------------------------------------------ the bead-adding rule
def test_beads_are_added_where_the_rule_says(circular_system):
    """Uniform deployment to 5 beads (6 segments of l_max/6): a bead when the deployed length
    reaches 2, 3, ..., 6 segments, the last at the end of deployment; the growing segment's
    rest length stays in [L, 2L] after the first."""
    options = FlexibleOptions(beads=5)
    t = Tether.of(circular_system, ORBIT, options)
    scheme = tl.Uniform(13.25)
    span = tl.Span(10.0, 1e5, N_RAD_S)
    stages = deployment_stages(scheme, span, t)
    splits = [s.tau_end / N_RAD_S for s in stages if s.split_after]
    want = [((k + 2) * 1e5 / 6 - 10.0) / 13.25 for k in range(5)]
    np.testing.assert_allclose(splits, want, rtol=1e-12)
    assert [s.k for s in stages] == [0, 1, 2, 3, 4] and stages[-1].tau_end == pytest.approx(
        scheme.duration_s(span) * N_RAD_S, rel=1e-15
    )
    for s in stages[1:]:
        for tau in (s.tau_start, s.tau_end):
            rest = (10.0 + 13.25 * tau / N_RAD_S) / 1e5 - s.k * t.segment
            assert t.segment * (1 - 1e-9) <= rest <= 2 * t.segment * (1 + 1e-9)


def test_a_new_bead_keeps_mass_momentum_centre_and_tension(circular_system):
    options = FlexibleOptions(beads=3)
    t = Tether.of(circular_system, ORBIT, options)
    rest, speed = 1.7 * t.segment, 0.02
    rng = np.random.default_rng(3)
    bodies = rng.normal(0.0, 0.3, (3, 6))  # payload, one bead, orbiter
    before = t.masses(1, rest)
    after = t.masses(2, rest - t.segment)
    assert before.sum() == pytest.approx(after.sum(), rel=1e-15)
    new = add_bead(bodies, rest, speed, t)
    np.testing.assert_allclose(before @ bodies, after @ new, atol=1e-15)  # c.m. and momentum
    seg = lambda b, j: np.linalg.norm(b[j + 1, :3] - b[j, :3])  # noqa: E731
    assert seg(new, 1) / t.segment == pytest.approx(seg(bodies, 1) / rest, rel=1e-12)
    assert seg(new, 2) / (rest - t.segment) == pytest.approx(seg(bodies, 1) / rest, rel=1e-12)


# ---------------------------------------------------------------------- the engine's rows
def test_a_flexible_run_fills_every_metric_and_a_rigid_one_leaves_its_own_nan(circular_system):
    scheme, attitude = tl.Uniform(20.0), tl.InitialAttitude(roll_deg=10.0)
    options = FlexibleOptions(beads=2)
    flexible = tl.simulate(circular_system, ORBIT, attitude, scheme, options, sample_dt_s=60.0)
    rigid = tl.simulate(circular_system, ORBIT, attitude, scheme)
    assert flexible.released and flexible.engine == "flexible"
    metrics = flexible.metrics()
    assert list(metrics) == list(tl.METRIC_NAMES)
    assert all(math.isfinite(v) for k, v in metrics.items() if k not in RIGID_ONLY), metrics
    assert all(math.isnan(metrics[name]) for name in RIGID_ONLY)
    own = ("strain_max", "segment_tension_min_N", "segment_tension_max_N", "slack_episodes",
           "slack_time_s")  # fmt: skip
    assert all(math.isnan(rigid.metrics()[name]) for name in own)
    assert all(math.isfinite(rigid.metrics()[name]) for name in tl.METRIC_NAMES if name not in own)
    for name in ("apogee_gain_km", "delta", "release_time_s", "r2_km"):  # not far off
        assert getattr(flexible, name) == pytest.approx(getattr(rigid, name), rel=0.1), name
    traj, beads = flexible.trajectory, flexible.beads
    assert beads.positions_km.shape == (traj.t_s.size, 4, 3)
    assert np.isnan(beads.positions_km[0, 1:3]).all() and np.isfinite(beads.positions_km[-1]).all()
    assert traj.t_s[-1] == pytest.approx(flexible.release_time_s)
    np.testing.assert_allclose(beads.positions_km[-1, 0], flexible.release_position_km, rtol=1e-12)


def test_every_scheme_deploys_the_flexible_tether(circular_system, two_rate):
    """Every registered scheme (and a plug-in of two segments, cut where its law changes as
    well as where beads come): the run does not fail and ends deployment at full length with
    its beads, its chord stretched by less than 3 % where it never went slack. Where the
    rigid tension goes negative (a deployment that speeds up faster than the gravity gradient
    pulls, c/n > sqrt(3), or one that starts from rest), the flexible tether goes slack: it
    cannot push the payload out. (The converse does not hold: a reel that stops or slows at
    once lets the payload stretch the tether on and bounce back slack, which the rigid
    model's impulse at the reel hides: 30 -> 8 m/s leaves it slack for 5,600 s.)"""
    schemes = {"uniform": tl.Uniform(20.0), "exponential": tl.Exponential(c_over_n=0.7),
               "fast exponential": tl.Exponential(20.0), "smooth": tl.SmoothStart(20.0),
               "none": tl.FullLength(),
               "profile": tl.RateProfile(20.0, 15.0, 15.0, 5.0, max_rate_mps=30.0),
               "two-rate": two_rate(30.0, 8.0)}  # fmt: skip
    assert set(tl.SCHEMES) <= {type(scheme).name for scheme in schemes.values()}
    attitude = tl.InitialAttitude(roll_deg=10.0)
    outcomes = {}
    for name, scheme in schemes.items():
        run = tl.simulate(circular_system, ORBIT, attitude, scheme, FlexibleOptions(beads=1),
                          sample_dt_s=500.0)  # fmt: skip
        rigid = tl.simulate(circular_system, ORBIT, attitude, scheme)
        assert run.status != "failed", (name, run.status_reason)
        end = np.flatnonzero(run.beads.t_s == run.deployment_end_s)[-1]
        x = run.beads.positions_km[end]
        assert np.isfinite(x).all() and run.trajectory.length_km[end] == pytest.approx(100.0)
        if run.taut:
            assert 99.0 < np.linalg.norm(x[0] - x[-1]) < 103.0, name
        if not rigid.taut:
            assert not run.taut, name
        outcomes[name] = (rigid.taut, run.taut)
    assert outcomes["none"] == outcomes["profile"] == (True, True), outcomes
    assert outcomes["fast exponential"] == outcomes["smooth"] == (False, False), outcomes


def test_a_tether_at_rest_on_the_vertical_is_released_at_once(circular_system):
    """The rigid rule at the end of deployment (here: no deployment), on the exact initial
    state: released at t = 0 with the rigid engine's delta (0) and every metric set."""
    run = tl.simulate(circular_system, ORBIT, tl.InitialAttitude(), tl.FullLength(),
                      FlexibleOptions(beads=2), sample_dt_s=60.0)  # fmt: skip
    rigid = tl.simulate(circular_system, ORBIT, tl.InitialAttitude(), tl.FullLength())
    assert run.released and run.release_time_s == 0.0 == rigid.release_time_s
    metrics = run.metrics()
    assert all(math.isfinite(v) for k, v in metrics.items() if k not in RIGID_ONLY), metrics
    assert abs(run.delta) < 1e-12 and run.trajectory.t_s.tolist() == [0.0]
    assert run.tension_max_N == pytest.approx(rigid.tension_max_N, rel=2e-2)


def test_options_are_checked():
    with pytest.raises(ValueError, match="give one of beads, segment_length_km"):
        FlexibleOptions(beads=4, segment_length_km=10.0)
    with pytest.raises(ValueError, match=r"integrator\.gravity must be one of tidal, point, j2"):
        FlexibleOptions(gravity="moon")
    assert FlexibleOptions(segment_length_km=10.0).bead_count(100.0, 500.0) == 9
    assert FlexibleOptions(segment_length_km=30.0).bead_count(100.0, 500.0) == 3
    assert FlexibleOptions(beads=7).bead_count(100.0, 0.0) == 0  # a massless tether: a spring
    assert engines_of("flexible") == ["flexible"] and "flexible" not in engines_of("rigid")


def test_the_command_line_selects_the_flexible_engine_and_its_options():
    """``integrator=flexible integrator.EA_N=...`` composes (conf/integrator/flexible.yaml)
    into the engine's options; a key of another engine is refused, naming it."""
    from pipeline.app import compose_plain
    from pipeline.config.schema import ConfigError, build_case
    from pipeline.studies.sweep import expand_study

    def case(*overrides):
        return build_case(expand_study(compose_plain("+study=single", *overrides))[0][0])

    got = case("integrator=flexible", "integrator.EA_N=2e6", "integrator.beads=4").options
    assert got == FlexibleOptions(EA_N=2e6, beads=4)
    assert case("integrator=flexible").options == FlexibleOptions()  # the file's defaults
    with pytest.raises(ConfigError, match=r"integrator\.rtol is not a field of the 'flexible'"):
        case("integrator=flexible", "+integrator.rtol=1e-9")
