"""The pipeline's pieces: sweep expansion, run ids, the journal, caching and failure isolation."""

import math
import os
from pathlib import Path

import pandas as pd
import pytest

from pipeline.app import compose_plain
from pipeline.config.schema import ConfigError, build_case, run_id, run_id_of
from pipeline.execution.study import plan_study, run_plan
from pipeline.store.journal import read_provenance
from pipeline.studies.sweep import expand_range, expand_study

STUDIES = ["fig3", "fig4", "fig5", "fig6", "fig7", "table1", "single", "all"]


def test_range_includes_stop_and_rounds():
    assert expand_range("k", {"start": 1, "stop": 2, "step": 0.25}) == [1.0, 1.25, 1.5, 1.75, 2.0]
    values = expand_range("k", {"start": 0.1, "stop": 0.7, "step": 0.1})
    assert values == [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7]  # no 0.30000000000000004
    assert len(expand_range("k", {"start": 1, "stop": 60, "step": 0.25})) == 237
    with pytest.raises(ConfigError, match=r"k\.step must be > 0"):
        expand_range("k", {"start": 1, "stop": 2, "step": 0})
    with pytest.raises(ConfigError, match=r"k: a range needs exactly start, stop, step"):
        expand_range("k", {"start": 1, "stop": 2})


@pytest.mark.parametrize("study", STUDIES)
def test_every_study_composes_and_validates(study, tmp_path):
    cfg = compose_plain(f"+study={study}", f"paths.data={tmp_path}/data")
    if cfg["study"].get("includes"):
        for name in cfg["study"]["includes"]:
            plan_study(compose_plain(f"+study={name}", f"paths.data={tmp_path}/data"))
    else:
        plan = plan_study(cfg)
        assert len(plan.keys)
    assert not (tmp_path / "data").exists()  # planning writes nothing


def test_fig5_grid_is_the_product_of_rates_and_rolls():
    runs, swept = expand_study(compose_plain("+study=fig5"))
    assert swept == ["deployment.rate_mps", "initial.roll_deg"]
    assert len(runs) == 237 * 3
    assert runs[0]["deployment"]["rate_mps"] == 1.0 and runs[0]["initial"]["roll_deg"] == 0.0
    assert runs[1]["initial"]["roll_deg"] == 10.0  # the last axis varies fastest
    assert {r["deployment"]["scheme"] for r in runs} == {"uniform"}


def test_sweep_leaves_are_overridable_from_the_command_line():
    runs, _ = expand_study(
        compose_plain(
            "+study=fig5",
            "study.sweep.deployment.rate_mps={start: 5, stop: 20, step: 0.25}",
            "study.sweep.initial.roll_deg=[0]",
            "system.payload_mass_kg=1000",
        )
    )
    assert len(runs) == 61
    assert runs[-1]["deployment"]["rate_mps"] == 20.0
    assert {r["system"]["payload_mass_kg"] for r in runs} == {1000.0}


def test_cases_are_run_case_by_case():
    runs, swept = expand_study(compose_plain("+study=fig3"))
    assert [(r["deployment"]["rate_mps"], r["initial"]["roll_deg"]) for r in runs] == [
        (15.0, 30.0),
        (25.0, 60.0),
    ]
    assert swept == ["deployment.rate_mps", "initial.roll_deg"]


def test_unknown_sweep_key_is_refused():
    with pytest.raises(ConfigError, match=r"study\.sweep\.deployment\.rat_mps: unknown key"):
        expand_study(compose_plain("+study=fig5", "+study.sweep.deployment.rat_mps=[1]"))


def test_run_id_is_stable_and_ignores_paths_and_workers():
    base = expand_study(compose_plain("+study=single"))[0][0]
    again = expand_study(
        compose_plain(
            "+study=single", "paths.data=/elsewhere", "runner.workers=7", "outputs.sample_dt_s=3"
        )
    )[0][0]
    rid = _rid(base)
    assert rid == _rid(again)
    as_int = expand_study(compose_plain("+study=single", "deployment.rate_mps=10"))[0][0]
    assert _rid(as_int) == rid  # 10 and 10.0 are one run
    other = expand_study(compose_plain("+study=single", "deployment.rate_mps=10.5"))[0][0]
    assert _rid(other) != rid
    tighter = expand_study(compose_plain("+study=single", "integrator.tol=1e-11"))[0][0]
    assert _rid(tighter) != rid
    minus_zero = expand_study(compose_plain("+study=single", "initial.pitch_deg=-0.0"))[0][0]
    assert _rid(minus_zero) == rid  # -0.0 and 0.0 are one run
    # Pinned regression value of the config part: changing it invalidates every cached run.
    assert run_id_of(build_case(base).run_config(), "0" * 16) == PINNED_SINGLE_RUN_ID


PINNED_SINGLE_RUN_ID = "245adddcd17bf246"  # regression pin of the default run config


def _rid(run) -> str:
    return run_id(build_case(run))


def test_only_the_engines_own_options_enter_its_run_ids():
    """SciPy's tolerances are not options of the fast engine: they cannot be set on it, and
    a reference run's id changes with them."""
    with pytest.raises(ConfigError, match=r"integrator\.rtol is not a field of the 'heyoka_batch'"):
        build_case(expand_study(compose_plain("+study=single", "+integrator.rtol=1e-11"))[0][0])
    ref = expand_study(compose_plain("+study=single", "integrator=reference"))[0][0]
    looser = expand_study(
        compose_plain("+study=single", "integrator=reference", "integrator.rtol=1e-9")
    )[0][0]
    assert _rid(ref) != _rid(looser)
    fast = build_case(expand_study(compose_plain("+study=single"))[0][0]).run_config()
    assert set(fast["integrator"]) == {"engine", "tol", "max_steps"}


def test_a_prescribed_release_records_only_what_it_uses():
    runs, _ = expand_study(compose_plain("+study=table1"))
    config = build_case(runs[0]).run_config()
    assert set(config) == {"system", "orbit", "release"}
    assert config["release"] == {"mode": "prescribed", "pitch_rate": 0.1, "rate_reference": "local"}


def test_run_ids_follow_the_physics_code(tmp_path):
    """An edit anywhere in the physics package, here a comment, gives new run ids."""
    import shutil
    import subprocess
    import sys

    import tetherlift

    script = (
        "import importlib, os, sys; sys.modules['tetherlift'] = importlib.import_module("
        "os.environ.get('PACKAGE', 'tetherlift')); from pipeline.config.fingerprint import "
        "package_fingerprint; print(package_fingerprint())"
    )
    package = Path(tetherlift.__file__).resolve().parent
    copy = tmp_path / "tetherlift_copy"
    shutil.copytree(package, copy, ignore=shutil.ignore_patterns("__pycache__"))

    def fingerprint(env_package: str | None) -> str:
        env = {**os.environ, "PYTHONPATH": str(tmp_path)}
        if env_package:
            env["PACKAGE"] = env_package
        out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                             text=True, check=True)  # fmt: skip
        return out.stdout.strip()

    original = fingerprint(None)
    assert fingerprint("tetherlift_copy") == original  # same sources, same fingerprint
    (copy / "orbit.py").write_text((copy / "orbit.py").read_text() + "# edited\n")
    assert fingerprint("tetherlift_copy") != original


def _plan(tmp_path, *overrides):
    return plan_study(
        compose_plain(
            *overrides, f"paths.data={tmp_path}/data", f"paths.reports={tmp_path}/reports"
        )
    )


def test_study_writes_metrics_with_provenance_and_caches(tmp_path):
    plan = _plan(
        tmp_path,
        "+study=fig5",
        "study.sweep.deployment.rate_mps=[10, 15]",
        "study.sweep.initial.roll_deg=[0, 30]",
        "runner.backend=serial",
        "outputs.sample_dt_s=60",
        "outputs.trajectories=all",
    )
    stats = run_plan(plan)
    assert stats == {**stats, "runs": 4, "computed": 4, "cached": 0, "failed": 0}
    table_path = tmp_path / "data/fig5/metrics.parquet"
    frame = pd.read_parquet(table_path)
    assert list(frame["deployment.rate_mps"]) == [10.0, 10.0, 15.0, 15.0]
    assert list(frame["initial.roll_deg"]) == [0.0, 30.0, 0.0, 30.0]
    for column in ("run_id", "study", "status", "status_reason", "release_time_s", "delta",
                   "apogee_gain_km", "apogee_gain_from_perigee_km", "semimajor_axis_gain_km",
                   "eccentricity_after", "inclination_change_deg", "r2_km", "rule_7_4delta_km",
                   "eq26_apogee_gain_km"):  # fmt: skip
        assert column in frame.columns
    assert (frame["status"] == "released").all()
    assert frame["inclination_change_deg"].iloc[0] == 0.0 < frame["inclination_change_deg"].iloc[1]
    meta = read_provenance(table_path)
    assert (
        meta["version"] and meta["created_utc"] and meta["study_config"]["study"]["name"] == "fig5"
    )
    for rid in frame["run_id"]:
        assert (tmp_path / f"data/fig5/runs/{rid}/trajectory.mcap").stat().st_size > 0
        assert (tmp_path / f"data/fig5/runs/{rid}/recording.rrd").stat().st_size > 0
    mtimes = {p: p.stat().st_mtime_ns for p in (tmp_path / "data/fig5/runs").rglob("*.*")}
    # Second time: nothing computed, nothing rewritten, same table.
    again = run_plan(_plan(
        tmp_path, "+study=fig5", "study.sweep.deployment.rate_mps=[10, 15]",
        "study.sweep.initial.roll_deg=[0, 30]", "runner.backend=serial", "outputs.sample_dt_s=60",
        "outputs.trajectories=all",
    ))  # fmt: skip
    assert again["computed"] == 0 and again["cached"] == 4
    assert mtimes == {p: p.stat().st_mtime_ns for p in (tmp_path / "data/fig5/runs").rglob("*.*")}
    pd.testing.assert_frame_equal(pd.read_parquet(table_path), frame)
    # A wider sweep computes only the new runs.
    wider = run_plan(_plan(
        tmp_path, "+study=fig5", "study.sweep.deployment.rate_mps=[10, 15, 20]",
        "study.sweep.initial.roll_deg=[0, 30]", "runner.backend=serial",
        "outputs.trajectories=false",
    ))  # fmt: skip
    assert wider["computed"] == 2 and wider["cached"] == 4
    assert len(list((tmp_path / "data/fig5/.journal").glob("part-*.parquet"))) == 1  # compacted


def test_a_failing_run_is_recorded_and_the_others_finish(tmp_path):
    """On the reference engine the 1 m/s deployment needs ~8,000 RHS evaluations: over a 5,000
    budget it fails, for real, inside the integrator."""
    plan = _plan(
        tmp_path,
        "+study=fig5",
        "integrator=reference",
        "study.sweep.deployment.rate_mps=[1, 10, 20]",
        "study.sweep.initial.roll_deg=[0]",
        "integrator.max_rhs_evaluations=5000",
        "runner.backend=process",
        "runner.workers=2",
        "outputs.trajectories=false",
    )
    stats = run_plan(plan)
    assert stats["failed"] == 1 and stats["released"] == 2
    frame = pd.read_parquet(tmp_path / "data/fig5/metrics.parquet")
    failed = frame[frame["status"] == "failed"]
    assert list(failed["deployment.rate_mps"]) == [1.0]
    assert "max_rhs_evaluations=5000" in failed["status_reason"].iloc[0]
    assert math.isnan(failed["apogee_gain_km"].iloc[0])


def test_bad_physics_value_fails_before_any_run(tmp_path):
    with pytest.raises(ConfigError, match=r"deployment\.rate_mps must be > 0, got -5\.0"):
        _plan(tmp_path, "+study=fig5", "study.sweep.deployment.rate_mps=[5, -5]")
    assert not (tmp_path / "data").exists()


def test_c_over_n_sets_the_exponential_rate():
    runs, _ = expand_study(compose_plain("+study=fig4"))
    case = build_case(runs[-1])
    assert case.derived()["c_over_n"] == pytest.approx(0.95)
    assert case.derived()["effective_rate_mps"] == pytest.approx(10.0, rel=0.01)


def test_derived_columns_follow_the_case_even_when_objects_are_freed():
    """The planner caches each run's derived columns (``effective_rate_mps``, ``c_over_n``) by
    its scheme, system and orbit objects. Python reuses a freed object's address (its
    ``id``) for the next one of its size: a scheme made after another was freed must still
    get its own numbers (before the cache kept its objects alive, nearly all of these 200
    runs were given an earlier run's numbers)."""
    import tetherlift as tl
    from pipeline.config.schema import Case, CaseBuilder

    builder = CaseBuilder()
    system, orbit = tl.TetherSystem(86_000, 23_100, 500, 10, 100), tl.InitialOrbit(7516.0)
    wrong = []
    for rate in range(5, 205):
        case = Case(system, orbit, tl.SimulatedRelease(), attitude=tl.InitialAttitude(),
                    scheme=tl.Uniform(float(rate)), options=tl.HeyokaOptions())  # fmt: skip
        got = builder.derived(case)
        want = case.derived()
        assert want["effective_rate_mps"] == pytest.approx(rate)
        if got != pytest.approx(want, nan_ok=True):
            wrong.append(rate)
        del case  # the scheme is freed unless the cache holds it
    assert wrong == []


def test_later_passes_take_the_planners_ids_even_past_repeated_runs(tmp_path):
    """The planner hashes every run once; the task pass takes the ids from those keys. With a
    run repeated (the same rate twice: computed once, skipped after) and chunks that end
    between the copies, every run still gets the id its own config hashes to."""
    args = ["+study=fig5", "study.sweep.deployment.rate_mps=[5.0, 7.0, 5.0, 9.0, 7.0, 11.0]",
            "study.sweep.initial.roll_deg=[0.0, 10.0]", f"paths.data={tmp_path}"]  # fmt: skip
    runs, _ = expand_study(compose_plain(*args))
    plan = plan_study(compose_plain(*args))
    assert plan.runs.known_keys is not None and len(plan.keys) == 8 < len(runs) == 12
    chunks = list(plan.runs.chunks(size=5))
    ids = [i for c in chunks for i in c.run_ids]
    assert ids == list(dict.fromkeys(_rid(run) for run in runs))  # first copies, in order
    assert [int(i, 16) for i in ids] == [int(k) for c in chunks for k in c.keys]


def test_the_planner_gives_every_run_its_own_id_and_columns_however_small_its_caches(
    tmp_path, monkeypatch
):
    """The planner's caches are cleared every ``CaseBuilder.LIMIT`` entries (flat memory);
    with a limit of 4 and chunks of 5 runs (clears in mid-chunk, values rebuilt) every run of
    a 15 x 2 sweep still has the id and derived columns of its config built on its own."""
    from pipeline.config.schema import CaseBuilder

    args = ["+study=fig5", "study.sweep.deployment.rate_mps={start: 2.0, stop: 30.0, step: 2.0}",
            "study.sweep.initial.roll_deg=[0.0, 10.0]", f"paths.data={tmp_path}"]  # fmt: skip
    runs, _ = expand_study(compose_plain(*args))
    monkeypatch.setattr(CaseBuilder, "LIMIT", 4)
    chunks = list(plan_study(compose_plain(*args)).runs.chunks(size=5))
    assert [i for c in chunks for i in c.run_ids] == [_rid(run) for run in runs]
    rates = [v for c in chunks for v in c.columns["effective_rate_mps"]]
    assert rates == [build_case(run).derived()["effective_rate_mps"] for run in runs]
    assert len(set(rates)) == 15


def test_a_chunk_mixing_simulated_and_prescribed_runs_gives_each_its_own_case_and_id(tmp_path):
    """A study whose cases mix release modes: the chunk makes the two kinds' cases and ids
    apart and puts them back in plan order (chunks of 3: one holds both kinds). Each
    run's id is the one its own config hashes to, and its case is built from that config."""
    args = ["+study=fig5", "~release.max_wait_orbits",
            "+study.cases=[{deployment.rate_mps: 15.0}, {release.mode: prescribed, "
            "release.pitch_rate: 0.1}, {deployment.rate_mps: 25.0}]",
            "~study.sweep.deployment.rate_mps", "study.sweep.initial.roll_deg=[0.0, 10.0]",
            f"paths.data={tmp_path}"]  # fmt: skip
    runs, _ = expand_study(compose_plain(*args))
    chunks = list(plan_study(compose_plain(*args)).runs.chunks(size=3))
    kinds = [type(case.release).__name__ for c in chunks for case in c.cases]
    assert "PrescribedRelease" in kinds and "SimulatedRelease" in kinds
    assert any(len({type(case.release) for case in c.cases}) == 2 for c in chunks)
    unique = list(dict.fromkeys(_rid(run) for run in runs))
    assert [i for c in chunks for i in c.run_ids] == unique
    built = {_rid(run): build_case(run) for run in runs}
    assert [case for c in chunks for case in c.cases] == [built[i] for i in unique]


def test_a_cached_sweep_builds_no_run_and_a_grown_one_only_the_runs_it_adds(tmp_path, monkeypatch):
    """Once the journal holds a chunk's runs (and no trajectory file is to be checked), the
    sweep builds none of their cases or columns: re-running a cached million-run sweep cost
    11-13 s of building what it then skipped. A sweep grown by new values builds exactly the
    new runs, and journals them beside the old ones."""
    from pipeline.config.plan import RunTable

    def sweep(rates):
        return compose_plain("+study=fig5", f"study.sweep.deployment.rate_mps={rates}",
                             "study.sweep.initial.roll_deg=[0.0]", "outputs.trajectories=false",
                             f"paths.data={tmp_path}/data")  # fmt: skip

    run_plan(plan_study(sweep([5.0, 7.0, 9.0])))
    built: list[list[float]] = []
    original = RunTable._chunk

    def watched(self, positions, *args, **kwargs):
        chunk = original(self, positions, *args, **kwargs)
        built.append(sorted(c.scheme.rate_mps for c in chunk.cases))
        return chunk

    plan = plan_study(sweep([5.0, 7.0, 9.0]))  # planning hashes every run (not counted)
    monkeypatch.setattr(RunTable, "_chunk", watched)
    stats = run_plan(plan)
    assert built == [] and stats["cached"] == 3 and stats["computed"] == 0
    monkeypatch.setattr(RunTable, "_chunk", original)
    grown = plan_study(sweep([4.0, 5.0, 7.0, 9.0, 11.0]))
    monkeypatch.setattr(RunTable, "_chunk", watched)
    stats = run_plan(grown)
    assert built == [[4.0, 11.0]]
    assert (stats["cached"], stats["computed"]) == (3, 2)
    table = pd.read_parquet(tmp_path / "data" / "fig5" / "metrics.parquet")
    assert sorted(table["deployment.rate_mps"]) == [4.0, 5.0, 7.0, 9.0, 11.0]


def test_a_cached_study_with_extrema_trajectories_does_not_load_pandas(tmp_path):
    """A command that finds its study cached stays light: with the extrema policy it finds the
    extrema again (on columns) and checks their files, without importing pandas (0.2-0.4 s of
    a cached ``+study=all`` that takes under a second; pyarrow's ``pa.array`` imports it)."""
    import subprocess
    import sys

    args = ["+study=fig5", "study.sweep.deployment.rate_mps.step=2.0",
            "outputs.trajectories=extrema:apogee_gain_km", f"paths.data={tmp_path}/data",
            f"paths.reports={tmp_path}/reports"]  # fmt: skip
    first = subprocess.run([sys.executable, "-m", "pipeline", *args], capture_output=True,
                           text=True, cwd=tmp_path)  # fmt: skip
    assert first.returncode == 0, first.stderr
    script = (
        "import runpy, sys; sys.argv = ['pipeline', *sys.argv[1:]]\n"
        "try:\n    runpy.run_module('pipeline', run_name='__main__')\n"
        "except SystemExit as exc:\n    assert not exc.code, exc.code\n"
        "print('pandas loaded' if 'pandas' in sys.modules else 'no pandas')"
    )
    again = subprocess.run([sys.executable, "-c", script, *args], capture_output=True,
                           text=True, cwd=tmp_path)  # fmt: skip
    assert again.returncode == 0, again.stderr
    assert "all cached" in again.stderr and again.stdout.split() == ["no", "pandas"]


def test_the_progress_of_a_sweep_counts_only_the_runs_it_computes(tmp_path, monkeypatch, caplog):
    """The runs to do are counted from the whole plan's keys before the first result, not from
    the chunks made so far: a sweep adding 12 runs to a cached million was told 918,086 were
    to do (and an ETA of days). Chunks of 2 here, the new run in the first."""
    import logging

    from pipeline.config.plan import RunTable

    def sweep(rates):
        return compose_plain("+study=fig5", f"study.sweep.deployment.rate_mps={rates}",
                             "study.sweep.initial.roll_deg=[0.0]", "outputs.trajectories=false",
                             f"paths.data={tmp_path}/data")  # fmt: skip

    run_plan(plan_study(sweep([5.0, 7.0, 9.0, 11.0, 13.0, 15.0])))
    original = RunTable.key_chunks
    monkeypatch.setattr(RunTable, "key_chunks", lambda self, size=2: original(self, 2))
    with caplog.at_level(logging.INFO, logger="pipeline"):
        stats = run_plan(plan_study(sweep([4.0, 5.0, 7.0, 9.0, 11.0, 13.0, 15.0])))
    assert (stats["computed"], stats["cached"]) == (1, 6)
    lines = [r.getMessage() for r in caplog.records]
    assert "study fig5: 7 runs, 6 journaled" in lines
    assert "fig5: 1/1 runs done, 0 failed" in lines, lines
