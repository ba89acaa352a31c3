"""Bounded by design, and the bounds physics implies and what a run may cost.

- a deployment that would not end in bounded time is refused before anything runs: one
  line naming the key, with the smallest accepted value, exit 2, nothing written; a run at
  that value completes;
- a run's memory does not grow with its length: a run of 50,000 steps (a record of a step is
  kilobytes: kept whole, a long run's grows until the OOM killer acts) stays within a bound,
  measured as the peak RSS of a subprocess; its tension does not depend on when the record of its
  steps was folded, on the runs beside it, nor (beyond round-off) on the chunking;
- every numeric field of every run-config type, at the extremes of the doubles, is either
  refused (one line naming the key) or runs to an outcome: no traceback, no runaway;
- a perigee below the Earth's surface and the other inputs whose meaning is
  lost are refused; a released payload whose new perigee is below the surface is an
  outcome, recorded as such (``reentry``, ``perigee_radius_after_km``), not a success.
"""

from __future__ import annotations

import math
import subprocess
import sys
import textwrap

import numpy as np
import pandas as pd
import pytest

import tetherlift as tl
from pipeline.app import compose_plain, run_summary
from pipeline.config.schema import SECTIONS, ConfigError, build_case, run_sections
from pipeline.execution.study import plan_study
from tetherlift.engines import taylor_tension
from tetherlift.engines.base import OutOfWallTime, wall_budget
from tetherlift.validation import field_specs

SYSTEM, ORBIT = tl.TetherSystem(86_000, 23_100, 500, 10, 100), tl.InitialOrbit(7516.0)


def lines(text: str) -> list[str]:
    return [ln for ln in text.splitlines() if ln.strip()]


# ------------------------------------------------------------------- refused up front
@pytest.mark.parametrize("rate", ["1e-5", "1e-300"])
def test_a_deployment_that_would_not_end_is_refused_with_the_smallest_rate(tmp_path, cli, rate):
    """Accepted, the worker would grow until the OOM killer acts."""
    out = cli("+study=single", f"deployment.rate_mps={rate}", "outputs.trajectories=false",
              "paths.data=d", "paths.reports=r", cwd=tmp_path)  # fmt: skip
    assert out.returncode == 2, out.stderr
    (line,) = lines(out.stderr)
    assert line.startswith("error: deployment.rate_mps=") and "orbits to deploy" in line
    assert line.endswith("the smallest accepted deployment.rate_mps is 0.0155")
    assert list(tmp_path.iterdir()) == []  # nothing written


@pytest.mark.slow
def test_a_run_at_the_smallest_accepted_rate_completes_in_bounded_memory(tmp_path):
    """The value the refusal suggests runs (about 1,000 orbits of deployment), in one process
    (``runner.backend=serial``) whose peak RSS stays far below what the growth reached."""
    code = textwrap.dedent("""
        import sys
        from pipeline.app import run
        code = run(sys.argv[1:])
        peak = [ln for ln in open("/proc/self/status") if ln.startswith("VmHWM")][0]
        print("peak", code, int(peak.split()[1]) // 1024)
    """)
    args = ["+study=single", "deployment.rate_mps=0.0155", "outputs.trajectories=false",
            "runner.backend=serial", "paths.data=d", "paths.reports=r"]  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code, *args], cwd=tmp_path, capture_output=True,
                         text=True, timeout=300)  # fmt: skip
    assert out.returncode == 0, out.stderr
    status, peak_mb = out.stdout.split("peak")[-1].split()
    assert status == "0" and "released" in out.stdout
    assert int(peak_mb) < 1000  # unbounded, such a run grows by tens of MB a second


def test_a_sweep_reaching_beyond_the_bound_is_refused_before_it_starts():
    cfg = compose_plain("+study=fig5", "study.sweep.deployment.rate_mps=[20, 10, 0.01]",
                        "outputs.trajectories=false", "paths.data=/tmp/unused")  # fmt: skip
    with pytest.raises(ConfigError, match=r"deployment\.rate_mps=0\.01 takes .* orbits"):
        plan_study(cfg)


# ----------------------------------------------------------------------- bounded memory
LONG = """
import sys
import tetherlift as tl
engine = tl.ENGINES[sys.argv[1]]
run = (tl.TetherSystem(86_000, 23_100, 500, 10, 100), tl.InitialOrbit(7516.0),
       tl.InitialAttitude(), tl.Uniform(1e-3), tl.SimulatedRelease())
result = engine.simulate(*run, engine.options_type())
peak = [ln for ln in open("/proc/self/status") if ln.startswith("VmHWM")][0]
print(result.status, result.rhs_evaluations, int(peak.split()[1]) // 1024, result.tension_max_N)
"""


@pytest.mark.slow
def test_a_run_of_fifty_thousand_steps_stays_in_bounded_memory():
    """Deployment at 1 mm/s (the engines accept what the pipeline refuses): 51,000 steps of
    the batched engine. The record of the steps is folded as it goes; the address space is
    limited to 1.5 GB, which the record alone would exceed if it were kept whole. (The scalar
    engine's fold: test_the_scalar_and_batched_engines_agree_on_a_long_run.)"""
    engine = "heyoka_batch"
    limit = "import resource; resource.setrlimit(resource.RLIMIT_AS, (3 << 29, -1))\n"
    out = subprocess.run([sys.executable, "-c", limit + LONG, engine], capture_output=True,
                         text=True, timeout=300)  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    status, steps, peak_mb, _ = out.stdout.split()
    assert status == "released" and int(steps) > 50_000
    assert int(peak_mb) < 600


def _long_run(rate=0.02, roll=10.0):
    return (SYSTEM, ORBIT, tl.InitialAttitude(roll_deg=roll), tl.Uniform(rate),
            tl.SimulatedRelease())  # fmt: skip


def _tension(result) -> tuple:
    return (result.status, result.tension_min_N, result.tension_max_N, result.tension_at_release_N,
            result.tension_margin, result.tension_margin_at_s)  # fmt: skip


@pytest.mark.slow
def test_a_long_runs_tension_does_not_depend_on_when_its_steps_were_folded(monkeypatch):
    """About 4,000 steps: four chunks. Folded as often as possible (a tiny memory bound) or
    never before the end, alone or beside other runs: the same numbers to the bit; and within
    round-off of one evaluation of all its steps at once (no chunks)."""
    engine, options = tl.ENGINES["heyoka_batch"], tl.HeyokaBatchOptions()
    others = [_long_run(v, r) for v in (3.3, 12.0, 25.0) for r in (0.0, 30.0)]
    got = {}
    for cap in (1 << 40, 1 << 16):
        monkeypatch.setattr(taylor_tension, "MAX_RECORDED_BYTES", cap)
        got[("alone", cap)] = _tension(engine.simulate_batch([_long_run()], options)[0])
        mixed = engine.simulate_batch([others[0], _long_run(), *others[1:]], options)
        got[("mixed", cap)] = _tension(mixed[1])
    assert len(set(got.values())) == 1, got
    assert engine.simulate_batch([_long_run()], options)[0].rhs_evaluations > 3 * 1024
    monkeypatch.setattr(taylor_tension, "STEPS_PER_CHUNK", 10**9)
    whole = _tension(engine.simulate_batch([_long_run()], options)[0])
    np.testing.assert_allclose(whole[1:], next(iter(got.values()))[1:], rtol=1e-10)


def test_the_scalar_and_batched_engines_agree_on_a_long_run(monkeypatch):
    monkeypatch.setattr(taylor_tension, "MAX_RECORDED_BYTES", 1 << 16)  # both fold
    scalar = tl.ENGINES["heyoka"].simulate(*_long_run(), tl.HeyokaOptions())
    batched = tl.ENGINES["heyoka_batch"].simulate(*_long_run(), tl.HeyokaBatchOptions())
    assert scalar.rhs_evaluations == batched.rhs_evaluations
    np.testing.assert_allclose(_tension(scalar)[1:], _tension(batched)[1:], rtol=1e-9)


def test_the_reference_engines_budget_bounds_its_memory():
    """SciPy keeps the whole dense output: its evaluation budget is its memory bound."""
    specs = field_specs(tl.ScipyOptions)
    assert specs["max_rhs_evaluations"].le == 5_000_000
    with pytest.raises(ValueError, match="max_rhs_evaluations"):
        tl.ScipyOptions(max_rhs_evaluations=10**7)


# -------------------------------------------------- every numeric field at its extremes
EXTREMES = (1e-300, 1e-9, 1e9, 1e300, -1e-300, -1e9, -1e300)


def _numeric_fields():
    tree = run_sections(compose_plain("+study=single", "integrator.engine=heyoka",
                                      "paths.data=/tmp/unused"))  # fmt: skip
    for name, section in SECTIONS.items():
        given = tree[name]
        cls = section.type_for(given)
        for leaf, spec in field_specs(cls).items():
            if spec.kind in (float, int):
                yield tree, name, leaf


@pytest.mark.slow
def test_every_numeric_field_at_its_extremes_is_refused_or_runs():
    """A value that validates must mean something: each numeric field of the run config at
    the extremes of the doubles is refused by validation (a ConfigError naming the field or
    the bound), or runs to an outcome within a few seconds (no traceback, no runaway: a
    runaway run would only ever end on the wall clock, and be computed again forever)."""
    accepted = refused = 0
    for tree, name, leaf in _numeric_fields():
        for value in EXTREMES:
            changed = {**tree, name: {**tree[name], leaf: value}}
            try:
                case = build_case(changed)
            except ConfigError as exc:
                assert "\n" not in str(exc)
                refused += 1
                continue
            with wall_budget(20.0):
                try:
                    result = case.simulate()
                except OutOfWallTime:
                    pytest.fail(f"{name}.{leaf}={value!r} is accepted and runs away")
            assert result.status in ("released", "no_release", "failed"), (name, leaf, value)
            if result.status == "released":
                assert math.isfinite(result.apogee_gain_km), (name, leaf, value)
            accepted += 1
    assert accepted > 20 and refused > 40


# ----------------------------------------------------------------------- physics bounds
REFUSED = [
    (["orbit.perigee_radius_km=6000"], "orbit.perigee_radius_km=6000.0 is below the Earth's "
     "surface", "6378.137 km (tetherlift.params.EARTH_EQUATORIAL_RADIUS_KM)"),
    (["orbit.eccentricity=0.999999"], "beyond the Earth's Hill sphere",
     "the largest accepted orbit.eccentricity is 0.99"),
    (["system.max_length_km=2000"], "system.max_length_km=2000.0 is longer than the orbit's "
     "perigee altitude", "would reach the ground"),
    (["initial.pitch_rate=100"], "initial.pitch_rate=100.0 spins the payload", "below 75.16"),
    (["initial.roll_rate=-1e6"], "initial.roll_rate=-1000000.0 spins", "below 75.16"),
    (["release=prescribed", "release.pitch_rate=1e6"], "release.pitch_rate=1000000.0 spins",
     "below"),
    (["deployment.rate_mps=1e5"], "faster than the orbital speed",
     "the largest accepted deployment.rate_mps is 7280"),
    (["system.payload_mass_kg=1e300"], "a millionth of the Earth's", "MAX_MASS_FRACTION"),
    (["initial.pitch_deg=1e300"], "initial.pitch_deg must be in [-360, 360]", "1e+300"),
    (["orbit.true_anomaly_deg=1e4"], "orbit.true_anomaly_deg must be in [-360, 360]", "10000"),
    (["integrator=reference", "integrator.max_rhs_evaluations=10000000"],
     "integrator.max_rhs_evaluations must be in [1, 5e+06]", ""),
    (["outputs.max_samples=10000000"], "outputs.max_samples=10,000,000 is more than 2,000,000",
     "outputs.sample_dt_s"),
]  # fmt: skip


@pytest.mark.parametrize(("overrides", "start", "end"), REFUSED)
def test_inputs_whose_physical_meaning_is_lost_are_refused(overrides, start, end):
    cfg = compose_plain("+study=single", *overrides, "paths.data=/tmp/unused")
    with pytest.raises(ConfigError) as refused:
        plan_study(cfg)
    message = str(refused.value)
    assert start in message and end in message and "\n" not in message, message


def test_a_perigee_below_the_surface_is_one_line_and_exit_2(tmp_path, cli):
    """Not a run reported "released": there is no orbit below the surface."""
    out = cli("+study=single", "orbit.perigee_radius_km=6000", "paths.data=d", "paths.reports=r",
              cwd=tmp_path)  # fmt: skip
    assert out.returncode == 2 and len(lines(out.stderr)) == 1, out.stderr
    assert "orbit.perigee_radius_km=6000.0 is below the Earth's surface" in out.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_released_orbit_through_the_earth_is_an_outcome_said_as_such(tmp_path, cli):
    """Released swinging backwards from a low orbit, the payload's new perigee is inside the
    Earth: the run is kept (released, its conic's numbers), its row says ``reentry`` and
    where the perigee is, and the summary says the payload falls back, not a gain."""
    out = cli("+study=single", "release=prescribed", "release.pitch_rate=-3",
              "orbit.perigee_radius_km=6500", "system=elliptic_paper", "paths.data=d",
              "paths.reports=r", cwd=tmp_path)  # fmt: skip
    assert out.returncode == 0, out.stderr
    row = pd.read_parquet(tmp_path / "d/single/metrics.parquet").iloc[0]
    assert row["status"] == "released" and row["status_reason"] == "reentry"
    assert row["perigee_radius_after_km"] < tl.EARTH_EQUATORIAL_RADIUS_KM
    assert "released, but the payload falls back to the Earth" in out.stdout
    # The perigee is the conic's: r (1 - e) of the new orbit, where the release point lies
    # on it (a prescribed release at perigee with the tether vertical: Table 1's geometry).
    a2 = row["semimajor_axis_after_km"]
    assert row["perigee_radius_after_km"] == pytest.approx(a2 * (1 - row["eccentricity_after"]))
    assert row["apogee_radius_after_km"] == pytest.approx(a2 * (1 + row["eccentricity_after"]))


def test_a_normal_release_notes_nothing(tmp_path):
    row = {"run_id": "0" * 16, "status": "released", "status_reason": "", "delta": 0.3,
           "apogee_gain_km": 690.3, "semimajor_axis_gain_km": 383.9,
           "inclination_change_deg": 0.0, "release_time_s": 12176.0,
           "orbit.perigee_radius_km": 7516.0, "perigee_radius_after_km": 7616.0}  # fmt: skip
    assert run_summary(row).splitlines()[0] == f"run {'0' * 16}: released"
    result = tl.simulate(SYSTEM, ORBIT, tl.InitialAttitude(), tl.Uniform(15.0))
    assert result.released and tl.REENTRY not in result.status_reason
    assert result.perigee_radius_after_km > tl.EARTH_EQUATORIAL_RADIUS_KM
