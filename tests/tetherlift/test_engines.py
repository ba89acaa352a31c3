"""Every rigid engine of the registry against the SciPy reference engine on the same cases.

All integrate the same Eq. (2); they must agree on the outcome and, when released, on delta and the
gains to 1e-8 relative. The reference runs at tight tolerances so that its own error is well below
that. A new engine is tested by registering it with ``model = "rigid"``; the flexible tether
(``model = "flexible"``, tests/tetherlift/test_flexible.py) converges to them only as its stiffness
grows, and shares only the failure tests here.
"""

import functools

import numpy as np
import pytest

import tetherlift as tl
from tetherlift.engines import FlexibleOptions, engines_of
from tetherlift.validation import field_specs

REFERENCE = tl.ScipyOptions(rtol=1e-12, atol=1e-14)


@functools.cache
def reference(system, orbit, attitude, scheme) -> tl.RunResult:
    """The SciPy reference run of a case, computed once per test process whichever engine it
    is compared with (the cases are frozen, hashable dataclasses)."""
    return tl.simulate(system, orbit, attitude, scheme, REFERENCE)


RIGID = engines_of("rigid")
ENGINES = [name for name in RIGID if name != tl.ScipyOptions.engine]
CIRCULAR = tl.InitialOrbit(7516.0)


def options(engine: str):
    """The engine's default options."""
    return tl.ENGINES[engine].options_type()


CASES = {
    "uniform 7 m/s": (CIRCULAR, tl.InitialAttitude(), tl.Uniform(7.0)),
    "uniform 15 m/s, roll 30": (CIRCULAR, tl.InitialAttitude(roll_deg=30), tl.Uniform(15.0)),
    "uniform 40 m/s, roll 10": (CIRCULAR, tl.InitialAttitude(roll_deg=10), tl.Uniform(40.0)),
    "uniform 25 m/s, roll 60 (no release)": (
        CIRCULAR,
        tl.InitialAttitude(roll_deg=60),
        tl.Uniform(25.0),
    ),
    "exponential c/n 0.7": (CIRCULAR, tl.InitialAttitude(roll_deg=5), tl.Exponential(7.363218007)),
    "exponential c/n 0.8 (tumbling)": (
        CIRCULAR,
        tl.InitialAttitude(),
        tl.Exponential(c_over_n=0.8),
    ),
    "exponential 10 m/s": (CIRCULAR, tl.InitialAttitude(roll_deg=10), tl.Exponential(10.0)),
    "smooth 10 m/s": (CIRCULAR, tl.InitialAttitude(roll_deg=10), tl.SmoothStart(10.0)),
    "none, swing 40/20": (
        CIRCULAR,
        tl.InitialAttitude(pitch_deg=-40, roll_deg=20),
        tl.FullLength(),
    ),
    "none, rates": (CIRCULAR, tl.InitialAttitude(pitch_rate=0.8, roll_rate=-0.3), tl.FullLength()),
    "elliptic e=0.2, uniform 12 m/s": (
        tl.InitialOrbit(6818.0, 0.2),
        tl.InitialAttitude(roll_deg=15),
        tl.Uniform(12.0),
    ),
    "elliptic e=0.1 at nu=90, 20 m/s": (
        tl.InitialOrbit(6818.0, 0.1, 90.0),
        tl.InitialAttitude(),
        tl.Uniform(20.0),
    ),
}


#: Where the least slack margin is, s: the engines agree to ~2e-4 s on the cases here (a
#: flat minimum's place is the least determined of its numbers: its value agrees to 1e-10).
MARGIN_AT_S = 1e-2


@pytest.mark.slow
@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("name", list(CASES))
def test_engines_agree(circular_system, name, engine):
    orbit, attitude, scheme = CASES[name]
    ref = reference(circular_system, orbit, attitude, scheme)
    fast = tl.simulate(circular_system, orbit, attitude, scheme, options(engine))
    assert ref.engine == "scipy" and fast.engine == engine
    assert (fast.status, fast.status_reason) == (ref.status, ref.status_reason)
    assert fast.taut == ref.taut is not None
    for metric in ("tension_min_N", "tension_max_N"):  # computed for every simulated run
        assert getattr(fast, metric) == pytest.approx(getattr(ref, metric), rel=1e-8), metric
    # The slack margin too (at the cut-off instant of a slack run, exact in both), and where.
    assert np.isfinite(ref.tension_margin)
    assert fast.tension_margin == pytest.approx(ref.tension_margin, rel=1e-8, abs=1e-10)
    assert fast.tension_margin_at_s == pytest.approx(ref.tension_margin_at_s, abs=MARGIN_AT_S)
    if ref.released:
        metrics = ("delta", "apogee_gain_km", "apogee_gain_from_perigee_km",
                   "semimajor_axis_gain_km", "release_time_s", "eccentricity_after",
                   "tension_at_release_N")  # fmt: skip
        for metric in metrics:
            assert getattr(fast, metric) == pytest.approx(getattr(ref, metric), rel=1e-8), metric
        assert fast.inclination_change_deg == pytest.approx(
            ref.inclination_change_deg, rel=1e-8, abs=1e-12
        )


@pytest.mark.parametrize("engine", ENGINES)
def test_fast_trajectory_matches_the_reference(circular_system, engine):
    attitude, scheme = tl.InitialAttitude(roll_deg=30), tl.Uniform(15.0)
    ref = tl.simulate(
        circular_system, CIRCULAR, attitude, scheme, REFERENCE, sample_dt_s=30.0
    ).trajectory
    fast = tl.simulate(
        circular_system, CIRCULAR, attitude, scheme, options(engine), sample_dt_s=30.0
    ).trajectory
    np.testing.assert_allclose(fast.t_s, ref.t_s, rtol=1e-9)
    for name in ("alpha_rad", "gamma_rad", "R_km", "length_km", "tension_N"):
        np.testing.assert_allclose(getattr(fast, name), getattr(ref, name), rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize("engine", ENGINES)
def test_a_plugin_scheme_is_compiled_and_agrees(circular_system, two_rate, engine):
    """A scheme of several segments (the README's two-rate example) runs on every engine."""
    attitude, scheme = tl.InitialAttitude(roll_deg=20), two_rate(30.0, 8.0)
    ref = tl.simulate(circular_system, CIRCULAR, attitude, scheme, REFERENCE)
    fast = tl.simulate(circular_system, CIRCULAR, attitude, scheme, options(engine))
    assert fast.engine == engine and (fast.status, ref.status) == ("released", "released")
    assert fast.apogee_gain_km == pytest.approx(ref.apogee_gain_km, rel=1e-8)
    assert fast.delta == pytest.approx(ref.delta, rel=1e-8)


def test_step_budget_fails_the_run(circular_system):
    for engine in tl.ENGINES:
        options_type = tl.ENGINES[engine].options_type
        budget = "max_steps" if "max_steps" in field_specs(options_type) else "max_rhs_evaluations"
        opts = options_type(**{budget: 10})
        result = tl.simulate(circular_system, CIRCULAR, tl.InitialAttitude(), tl.Uniform(1.0), opts)
        assert result.status == "failed" and "10" in result.status_reason, engine


@pytest.mark.parametrize("engine", list(tl.ENGINES))
def test_an_overflow_is_a_failure_not_a_verdict(engine):
    """A spin at the edge of the float range (the pipeline refuses it: tetherlift.bounds; the
    engines take it): the state overflows; the run must say so."""
    system = tl.TetherSystem(86_000.0, 1.0, 0.0, 10.0, 100.0)
    result = tl.simulate(
        system, CIRCULAR, tl.InitialAttitude(pitch_rate=1e308), tl.Uniform(10.0), options(engine)
    )
    assert result.status == "failed" and "non-finite" in result.status_reason


@pytest.mark.slow
@pytest.mark.parametrize("engine", ENGINES)
def test_engines_agree_on_random_cases(engine):
    """40 random systems, orbits (e up to 0.6, any start anomaly), attitudes and schemes."""
    rng = np.random.default_rng(20261213)
    outcomes = set()
    for _ in range(40):
        system = tl.TetherSystem(
            rng.uniform(1e3, 1e5),
            rng.uniform(10.0, 3e4),
            rng.choice([0.0, rng.uniform(1.0, 2000.0)]),
            rng.uniform(1.0, 100.0),
            rng.uniform(1.0, 150.0),
        )
        orbit = tl.InitialOrbit(
            rng.uniform(6600.0, 9000.0),
            rng.choice([0.0, rng.uniform(0.0, 0.6)]),
            rng.choice([0.0, rng.uniform(0.0, 360.0)]),
        )
        attitude = tl.InitialAttitude(
            rng.uniform(-60, 60), rng.uniform(-70, 70), rng.uniform(-1, 1), rng.uniform(-1, 1)
        )
        rate = rng.uniform(1.0, 60.0)
        scheme = [tl.Uniform(rate), tl.Exponential(rate), tl.SmoothStart(rate), tl.FullLength()][
            rng.integers(4)
        ]
        ref = reference(system, orbit, attitude, scheme)
        fast = tl.simulate(system, orbit, attitude, scheme, options(engine))
        assert (fast.status, fast.status_reason) == (ref.status, ref.status_reason)
        outcomes.add((ref.status, ref.status_reason))
        assert fast.tension_margin == pytest.approx(
            ref.tension_margin, rel=1e-8, abs=1e-10, nan_ok=True
        )
        assert fast.tension_margin_at_s == pytest.approx(
            ref.tension_margin_at_s, abs=MARGIN_AT_S, nan_ok=True
        )
        if ref.released:
            assert fast.delta == pytest.approx(ref.delta, rel=1e-8, abs=1e-10)
            assert fast.apogee_gain_km == pytest.approx(ref.apogee_gain_km, rel=1e-8)
    assert ("released", "") in outcomes and len(outcomes) >= 2  # not only the easy case


BATCHED = [name for name in RIGID if hasattr(tl.ENGINES[name], "simulate_batch")]
GAINS = ("delta", "apogee_gain_km", "apogee_gain_from_perigee_km", "semimajor_axis_gain_km",
         "release_time_s", "eccentricity_after", "inclination_change_deg")  # fmt: skip


def _random_runs(count: int, seed: int) -> list[tuple]:
    rng = np.random.default_rng(seed)
    runs = []
    for _ in range(count):
        system = tl.TetherSystem(
            rng.uniform(1e3, 1e5), rng.uniform(10.0, 3e4),
            rng.choice([0.0, rng.uniform(1.0, 2000.0)]), rng.uniform(1.0, 100.0),
            rng.uniform(1.0, 150.0),
        )  # fmt: skip
        orbit = tl.InitialOrbit(
            rng.uniform(6600.0, 9000.0), rng.choice([0.0, rng.uniform(0.0, 0.6)]),
            rng.choice([0.0, rng.uniform(0.0, 360.0)]),
        )  # fmt: skip
        attitude = tl.InitialAttitude(
            rng.uniform(-60, 60), rng.uniform(-70, 70), rng.uniform(-1, 1), rng.uniform(-1, 1)
        )
        rate = rng.uniform(1.0, 60.0)
        schemes = [tl.Uniform(rate), tl.Exponential(rate), tl.SmoothStart(rate), tl.FullLength()]
        runs.append((system, orbit, attitude, schemes[rng.integers(4)], tl.SimulatedRelease()))
    return runs


@pytest.mark.slow
@pytest.mark.parametrize("engine", BATCHED)
def test_a_batch_agrees_with_the_scalar_engine_run_by_run(engine):
    """Many runs at once (every scheme, masses, orbits, attitudes mixed in one batch): the same
    outcome as the scalar engine, the tension's extremes to 1e-9, and delta and every gain to
    1e-10."""
    runs = _random_runs(60, seed=7)
    batch = tl.ENGINES[engine].simulate_batch(runs, options(engine))
    outcomes = set()
    for run, got in zip(runs, batch, strict=True):
        want = tl.simulate(*run[:4], tl.HeyokaOptions(), release=run[4])
        assert (got.status, got.status_reason) == (want.status, want.status_reason)
        for metric in ("tension_min_N", "tension_max_N", "tension_at_release_N"):
            assert getattr(got, metric) == pytest.approx(
                getattr(want, metric), rel=1e-9, abs=1e-9 * want.tension_max_N, nan_ok=True
            ), metric
        assert got.tension_margin == pytest.approx(
            want.tension_margin, rel=1e-9, abs=1e-12, nan_ok=True
        )
        outcomes.add(got.status)
        if want.released:
            for metric in GAINS:
                assert getattr(got, metric) == pytest.approx(
                    getattr(want, metric), rel=1e-10, abs=1e-10
                ), metric
    assert {"released", "no_release"} <= outcomes


def test_the_batched_engine_records_steps_only_through_live_views():
    """The step record reads heyoka's ``time``, ``last_h`` and ``tc`` through views fetched
    once; this heyoka gives views (the real integrator is accepted), and one that gave copies
    (each fetch a fresh array) is refused rather than recording every step as the first."""
    from tetherlift.engines import heyoka_batch

    ta = heyoka_batch._batch_integrator(None, 1e-12, 4)
    time_view, _, tc_view = heyoka_batch._step_views(ta)
    assert np.shares_memory(time_view, ta.time) and np.shares_memory(tc_view, ta.tc)

    class Copies:  # a stand-in for an integrator whose properties return copies
        time = property(lambda self: np.array(ta.time))
        last_h = property(lambda self: np.array(ta.last_h))
        tc = property(lambda self: np.array(ta.tc))

    with pytest.raises(RuntimeError, match="copies"):
        heyoka_batch._step_views(Copies())


@pytest.mark.parametrize("engine", BATCHED)
def test_results_do_not_depend_on_the_lanes(engine, monkeypatch):
    """Each lane is its own integration: 4, 8 or 16 lanes (one or two SIMD vectors with AVX2
    or AVX-512) give the same numbers to the bit, whatever runs share the batch; one lane
    (scalar code, other libm) agrees to round-off."""
    runs = _random_runs(20, seed=11)
    results = {}
    for width in ("1", "4", "16", "8"):  # 8 last: ``alone`` below runs with it
        monkeypatch.setenv("TETHERLIFT_LANES", width)
        batch = tl.ENGINES[engine].simulate_batch(runs, options(engine))
        results[width] = [(r.status, r.status_reason, r.apogee_gain_km, r.delta, r.tension_max_N)
                          for r in batch]  # fmt: skip
    alone = [tl.ENGINES[engine].simulate_batch([run], options(engine))[0] for run in runs[:5]]
    assert results["4"] == results["8"] == results["16"]
    assert [
        (r.status, r.status_reason, r.apogee_gain_km, r.delta, r.tension_max_N) for r in alone
    ] == results["8"][:5]
    for one, eight in zip(results["1"], results["8"], strict=True):
        assert one[:2] == eight[:2]
        np.testing.assert_allclose(one[2:], eight[2:], rtol=1e-11)


@pytest.mark.parametrize("engine", BATCHED)
def test_batched_trajectories_match_the_scalar_ones(circular_system, engine):
    cases = [(tl.InitialAttitude(roll_deg=30), tl.Uniform(15.0)),
             (tl.InitialAttitude(pitch_deg=-40, roll_deg=20), tl.FullLength()),
             (tl.InitialAttitude(roll_deg=60), tl.Uniform(25.0))]  # fmt: skip
    runs = [(circular_system, CIRCULAR, a, s, tl.SimulatedRelease()) for a, s in cases]
    batch = tl.ENGINES[engine].simulate_batch(runs, options(engine), sample_dt_s=30.0)
    for run, got in zip(runs, batch, strict=True):
        want = tl.simulate(*run[:4], tl.HeyokaOptions(), sample_dt_s=30.0, release=run[4])
        np.testing.assert_allclose(got.trajectory.t_s, want.trajectory.t_s, rtol=1e-12)
        for name in tl.Trajectory.__dataclass_fields__:
            np.testing.assert_allclose(
                getattr(got.trajectory, name), getattr(want.trajectory, name), rtol=1e-9,
                atol=1e-10, err_msg=name,
            )  # fmt: skip


@pytest.mark.parametrize("engine", RIGID)
def test_a_deployments_margin_is_set_after_its_first_percent(circular_system, engine):
    """Uniform 15 m/s, roll 10: the least tension is at ~10 m, in the first seconds; the least
    margin, counted from the first percent of the length (tests/tetherlift/test_tension.py checks it
    there), is below the rest value of about 1 and later than that, before the release."""
    run = tl.simulate(circular_system, CIRCULAR, tl.InitialAttitude(roll_deg=10),
                      tl.Uniform(15.0), options(engine))  # fmt: skip
    assert 0.0 < run.tension_margin < 1.0 and run.taut
    first_percent_s = 0.01 * (100e3 - 10.0) / 15.0
    assert first_percent_s < run.tension_margin_at_s < run.release_time_s


def test_the_flexible_engine_leaves_the_margin_nan():
    """The margin is the rigid tether's (docs of RunResult): the flexible engine's slack is
    its slack_episodes / slack_time_s."""
    system = tl.TetherSystem(86_000.0, 23_100.0, 500.0, 10.0, 100.0)
    flexible = tl.simulate(system, CIRCULAR, tl.InitialAttitude(roll_deg=10), tl.Uniform(20.0),
                           FlexibleOptions(beads=2))  # fmt: skip
    assert flexible.released and np.isnan(flexible.tension_margin)
    assert np.isnan(flexible.tension_margin_at_s) and np.isfinite(flexible.slack_time_s)
