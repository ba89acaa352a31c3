"""``+study=optimize``: the rate-profile scheme, the optimizer's rules, reproducibility, and a
real resume after SIGKILL of the process group."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest

import tetherlift as tl
from pipeline.app import compose_plain
from pipeline.config.schema import ConfigError
from pipeline.execution.study import plan_study
from pipeline.studies.optimize import robust_value, validate_spec
from tetherlift.engines import engines_of

SPAN = tl.Span(10.0, 1e5, tl.InitialOrbit(7516.0).mean_motion_rad_s)


def test_the_profile_with_equal_knots_is_the_uniform_scheme(circular_system):
    profile, uniform = tl.RateProfile(13.3, 13.3, 13.3, 13.3), tl.Uniform(13.3)
    assert profile.duration_s(SPAN) == pytest.approx(uniform.duration_s(SPAN), rel=1e-14)
    orbit, attitude = tl.InitialOrbit(7516.0), tl.InitialAttitude(roll_deg=10)
    a = tl.simulate(circular_system, orbit, attitude, profile)
    b = tl.simulate(circular_system, orbit, attitude, uniform)
    assert a.apogee_gain_km == pytest.approx(b.apogee_gain_km, rel=1e-10)
    assert a.tension_max_N == pytest.approx(b.tension_max_N, rel=1e-10)


@pytest.mark.parametrize("knots", [(5.0, 30.0, 10.0, 20.0), (40.0, 2.0, 2.0, 40.0),
                                   (2.0, 3.0, 35.0, 36.0)])  # fmt: skip
def test_profile_is_bounded_smooth_and_deploys_the_length(knots):
    scheme = tl.RateProfile(*knots, max_rate_mps=40.0)
    T = scheme.duration_s(SPAN)
    t = np.linspace(0.0, T, 30_001)
    speed = scheme.speed_mps(t, SPAN)
    assert min(knots) - 1e-9 <= speed.min() and speed.max() <= max(knots) + 1e-9  # no overshoot
    np.testing.assert_allclose(speed[[0, 10_000, 20_000, -1]], knots, rtol=1e-9)
    assert float(scheme.length_m(T, SPAN)) == pytest.approx(1e5, rel=1e-12)
    # The speed and its rate are continuous at the joins (C1): no impulse on the reel.
    for end, _ in scheme.segments(SPAN)[:-1]:
        for f in (scheme.speed_mps, scheme.acceleration_mps2):
            assert float(f(end * (1 - 1e-12), SPAN)) == pytest.approx(
                float(f(end * (1 + 1e-12), SPAN)), rel=1e-6, abs=1e-9
            )
    with pytest.raises(ValueError, match=r"rate_1_mps=45.0 exceeds deployment.max_rate_mps=40"):
        tl.RateProfile(5.0, 45.0, 10.0, 20.0, max_rate_mps=40.0)


@pytest.mark.parametrize("engine", engines_of("rigid"))
def test_the_profile_runs_on_every_engine(circular_system, engine):
    scheme = tl.RateProfile(30.8, 29.7, 38.2, 34.7, max_rate_mps=44.0)
    options = tl.ENGINES[engine].options_type()
    ref = tl.simulate(circular_system, tl.InitialOrbit(7516.0), tl.InitialAttitude(), scheme,
                      tl.ScipyOptions(rtol=1e-12, atol=1e-14))  # fmt: skip
    run = tl.simulate(
        circular_system, tl.InitialOrbit(7516.0), tl.InitialAttitude(), scheme, options
    )
    assert run.released and run.taut
    assert run.apogee_gain_km == pytest.approx(ref.apogee_gain_km, rel=1e-8)
    assert run.tension_max_N == pytest.approx(ref.tension_max_N, rel=1e-8)


def test_robust_value_counts_lost_runs_as_nothing():
    values = np.arange(16, dtype=float)
    none_lost = np.zeros(16, dtype=bool)
    assert robust_value(values, none_lost, 10) == pytest.approx(np.percentile(values, 10))
    one_lost = none_lost.copy()
    one_lost[5] = True  # below the 10th percentile's interpolation points: still finite
    assert math.isfinite(robust_value(values, one_lost, 10))
    two_lost = one_lost.copy()
    two_lost[7] = True
    assert math.isnan(robust_value(values, two_lost, 10))


BAD = [
    ({"sampler": "grid"}, r"study\.optimize\.sampler must be one of tpe, cmaes"),
    ({"batch": 0}, r"study\.optimize\.batch must be an integer >= 1"),
    ({"objective": "gain"}, r"study\.optimize\.objective: unknown metric 'gain'"),
    ({"constraints": {"deployment_end_s": [0]}}, r"constraints\.deployment_end_s must be \[low"),
    ({"trials": 3}, r"study\.optimize: unknown key 'trials'"),
]


@pytest.mark.parametrize(("change", "message"), BAD)
def test_bad_specs_are_one_line(change, message):
    spec = compose_plain("+study=optimize")["study"]["optimize"]
    with pytest.raises(ConfigError, match=message) as info:
        validate_spec({**spec, **change})
    assert "\n" not in str(info.value)


def test_a_bad_key_or_bound_stops_before_anything_is_written(tmp_path):
    bad_key = "+study.optimize.designs.uniform.parameters.initial.pich_deg=[0, 1]"
    bad_start = "study.optimize.designs.profile.start=[{deployment.rate_0_mps: 50}]"
    reversed_bounds = "study.optimize.designs.profile.parameters.deployment.rate_0_mps=[40, 2]"
    shared = "study.optimize.dispersion.initial.roll_deg.std=-1"
    own = "study.optimize.designs.uniform.dispersion.deployment.rate_mps.std_rel=-0.1"
    cases = (
        (bad_key, "unknown key initial.pich_deg (did you mean initial.pitch_deg?)"),
        (bad_start, "start[0] must give exactly"),
        # Set from the command line (a key written with dots inside the YAML could not be).
        (reversed_bounds, "profile.parameters.deployment.rate_0_mps: high must be > low"),
        # Found before the first trial: the robust stage drew its samples only after the
        # nominal trials had run and written their files.
        (shared, "error: study.optimize.dispersion.initial.roll_deg.std must be >= 0, got -1"),
        (own, "error: study.optimize.designs.uniform.dispersion.deployment.rate_mps.std_rel "
              "must be >= 0, got -0.1"),
    )  # fmt: skip
    for override, message in cases:
        command = [sys.executable, "-m", "pipeline", "+study=optimize", override]
        out = subprocess.run(
            [*command, f"paths.data={tmp_path}/d"], capture_output=True, text=True, timeout=120
        )
        assert out.returncode == 2 and message in out.stderr, out.stderr
        assert len(out.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "d").exists()


SMALL = [
    "+study=optimize", "study.optimize.batch=6", "study.optimize.samples=4",
    "study.optimize.designs.uniform.trials=6", "study.optimize.designs.uniform.robust_trials=0",
    "study.optimize.designs.profile.trials=18", "study.optimize.designs.profile.robust_trials=6",
    "outputs.sinks=[mcap]",
]  # fmt: skip


def _run(tmp_path, name: str, extra=()):
    (tmp_path / name).mkdir(exist_ok=True)
    paths = [f"paths.data={name}/d", f"paths.reports={name}/r"]
    return subprocess.Popen(
        [sys.executable, "-m", "pipeline", *SMALL, *paths, *extra],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True, env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )  # fmt: skip


def _computed(stderr: str) -> int:
    """Runs the plans of a command computed, from their log lines."""
    import re

    # A study's line, or the optimizer's, which counts its batches' computations (their
    # own lines are not shown).
    plans = re.findall(r" runs? \((\d+) computed, \d+ cached\)", stderr)
    optimizer = re.findall(r", (\d+) run computations", stderr)
    return sum(int(m) for m in plans + optimizer)


def _journal_run_ids(study_dir) -> set[str]:
    import pyarrow.parquet as pq

    ids: set[str] = set()
    for part in sorted((study_dir / ".journal").glob("part-*.parquet")):
        try:
            ids |= set(pq.read_table(part, columns=["run_id"]).column(0).to_pylist())
        except OSError:
            pass
    return ids


def test_resume_after_sigkill_loses_nothing_and_recomputes_nothing(tmp_path):
    """The study killed (SIGKILL to its process group) right after a batch of trials has been
    run, then run again: the same trials and bests as an uninterrupted run with the same seed,
    no finished run computed again, and a third invocation computes nothing."""
    reference = _run(tmp_path, "ref")
    _, err = reference.communicate(timeout=300)
    assert reference.returncode == 0, err
    study = tmp_path / "killed/d/optimize"
    victim = _run(tmp_path, "killed")
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline:  # the second part of the journal: batch 2 has run
        if (
            len(list((study / ".journal").glob("part-*.parquet"))) >= 1
            and len(_journal_run_ids(study)) >= 13
        ):
            break
        time.sleep(0.005)
    os.killpg(victim.pid, signal.SIGKILL)
    victim.communicate(timeout=60)
    finished_before = _journal_run_ids(study)
    assert finished_before and not (study / "best.json").exists()
    resumed = _run(tmp_path, "killed")
    _, err = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, err
    trials = pd.read_parquet(study / "trials.parquet")
    ref_trials = pd.read_parquet(tmp_path / "ref/d/optimize/trials.parquet")
    done = trials[trials["state"] == "COMPLETE"].sort_values(["design", "objective", "trial"])
    ref_done = ref_trials.sort_values(["design", "objective", "trial"])
    params = [c for c in ref_done.columns if c.startswith("param.")]

    def keyed(frame):
        columns = ["design", "objective", "value", *params]
        return sorted(
            tuple(f"{v:.9g}" if isinstance(v, float) else str(v) for v in row)
            for row in frame[columns].itertuples(index=False)
        )

    assert keyed(done) == keyed(ref_done)  # the same trials, values and parameters
    best = json.loads((study / "best.json").read_text())
    ref_best = json.loads((tmp_path / "ref/d/optimize/best.json").read_text())
    assert best["retried_trials"] > 0 == ref_best["retried_trials"]

    def numbers_dropped(tree):  # a retried trial has a new number, nothing else differs
        if isinstance(tree, dict):
            return {k: numbers_dropped(v) for k, v in tree.items()
                    if k not in ("trial", "retried_trials")}  # fmt: skip
        return tree

    assert numbers_dropped(best) == numbers_dropped(ref_best)
    # Nothing finished before the kill ran again: the resumed command computed the rest only
    # (plus one run per best, whose trajectory is written at the end).
    every = set(pd.read_parquet(study / "metrics.parquet")["run_id"])
    bests = sum("parameters" in e for d in best["designs"].values() for e in d.values())
    assert _computed(err) <= len(every - finished_before) + bests
    assert _computed(err) >= len(every - finished_before)
    again = _run(tmp_path, "killed")
    _, err = again.communicate(timeout=300)
    assert again.returncode == 0 and _computed(err) == 0, err


def test_the_default_study_plans_one_nominal_run(tmp_path):
    plan = plan_study(compose_plain("+study=optimize", f"paths.data={tmp_path}"))
    assert len(plan.runs) == 1 and not (tmp_path / "optimize").exists()


def test_trials_of_other_physics_or_another_spec_are_never_resumed(tmp_path):
    """The study run again in the same data directory after a change that moves every value
    (the payload's mass) gives exactly the trials of a fresh directory: the database's trials
    of the first configuration are not resumed, nor reported, nor asked for in the journal."""
    fewer = [
        "study.optimize.designs.profile.trials=6",
        "study.optimize.designs.profile.robust_trials=0",
    ]
    changed = [*fewer, "system.payload_mass_kg=600"]
    for name, extra in (("same", fewer), ("same", changed), ("fresh", changed)):
        proc = _run(tmp_path, name, extra)
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err
    study, fresh = tmp_path / "same/d/optimize", tmp_path / "fresh/d/optimize"
    trials, ref = (pd.read_parquet(d / "trials.parquet") for d in (study, fresh))
    assert len(trials) == len(ref) == 12  # 6 per design, the first configuration's not among them
    columns = ["design", "objective", "trial", "value", "run_ids"]
    pd.testing.assert_frame_equal(
        trials.sort_values(columns[:3])[columns].reset_index(drop=True),
        ref.sort_values(columns[:3])[columns].reset_index(drop=True),
    )
    best, ref_best = (json.loads((d / "best.json").read_text()) for d in (study, fresh))
    assert best == ref_best
    assert set(pd.read_parquet(study / "metrics.parquet")["system.payload_mass_kg"]) == {600.0}


def test_two_optimizations_at_once_both_finish_with_the_trials_of_one(tmp_path):
    """Two commands on one study, the second started while the first asks and runs its
    trials: the second waits for the first (saying so), both exit 0, no trial is closed as
    failed (each would close the other's running trials) and the trials are those of a
    single command."""
    first = _run(tmp_path, "both")
    time.sleep(0.5)
    second = _run(tmp_path, "both")
    outs = [p.communicate(timeout=300) for p in (first, second)]
    for proc, (_, err) in zip((first, second), outs, strict=True):
        assert proc.returncode == 0, err
        assert "Traceback" not in err
    assert "is in use by pid" in outs[1][1]
    trials = pd.read_parquet(tmp_path / "both/d/optimize/trials.parquet")
    assert (trials["state"] == "COMPLETE").all() and len(trials) == 6 + 18 + 6
    best = json.loads((tmp_path / "both/d/optimize/best.json").read_text())
    assert best["retried_trials"] == 0


def _study_table(study_dir) -> pd.DataFrame:
    return pd.read_parquet(study_dir / "metrics.parquet").sort_values("run_id", ignore_index=True)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_an_interrupted_optimization_leaves_the_study_table_whole(tmp_path, signum):
    """A finished study extended by more trials and interrupted (SIGINT or SIGTERM to the
    process group) while it runs them: one line, exit 130 or 143, and ``metrics.parquet`` still
    the finished study's, row for row (not a batch of trials' own few rows, which the report
    would read as the study's); the same command then finishes it."""
    done = _run(tmp_path, "cut")
    _, err = done.communicate(timeout=300)
    assert done.returncode == 0, err
    study = tmp_path / "cut/d/optimize"
    before = _study_table(study)
    more = ["study.optimize.designs.profile.trials=60"]
    victim = _run(tmp_path, "cut", more)
    deadline = time.monotonic() + 240
    journaled = len(_journal_run_ids(study))
    while time.monotonic() < deadline and len(_journal_run_ids(study)) < journaled + 12:
        time.sleep(0.005)  # two more batches of trials run
    os.killpg(victim.pid, signum)
    _, err = victim.communicate(timeout=60)
    assert victim.returncode == 128 + signum, err
    assert err.strip().splitlines()[-1].startswith("interrupted: every trial told"), err
    pd.testing.assert_frame_equal(_study_table(study), before)
    resumed = _run(tmp_path, "cut", more)
    _, err = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, err
    trials = pd.read_parquet(study / "trials.parquet")
    nominal = trials[(trials["design"] == "profile") & (trials["objective"] == "nominal")]
    assert (nominal["state"] == "COMPLETE").sum() == 60
    assert len(_study_table(study)) > len(before)
    assert not (study / ".batch-metrics.parquet").exists()


def test_a_kill_while_a_batch_is_asked_resumes_to_the_same_trials(tmp_path):
    """What a kill leaves while a batch of trials is being asked (after a few thousand TPE
    trials most of a batch's time): trials asked, one with some of its parameters, one with
    none. Resumed, the study has the trials of an uninterrupted one (the half-asked batch is
    asked again from the same history and seed, not queued with the parameters its trials
    had beside others drawn afresh)."""
    import optuna

    from pipeline.studies.optimize import _sampler, _storage

    reference = _run(tmp_path, "ref")
    # 14 = the 2 starts, then 2 batches of 6: the reference's 18 are the same then 4 more.
    cut = _run(tmp_path, "cut", ["study.optimize.designs.profile.trials=14"])
    for proc in (reference, cut):
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err
    study_dir = tmp_path / "cut/d/optimize"
    storage = _storage(study_dir)
    (name,) = [s.study_name for s in optuna.get_all_study_summaries(storage)
               if s.study_name.startswith("profile-nominal@")]  # fmt: skip
    study = optuna.load_study(study_name=name, storage=storage)
    spec = compose_plain(*SMALL)["study"]["optimize"]
    study.sampler = _sampler(spec, (spec["seed"] * 1_000_003 + 14) % 2**32)
    half = study.ask()
    half.suggest_float("deployment.rate_0_mps", 2.0, 40.0)  # killed before the other three
    study.ask()  # asked, no parameter yet
    storage.engine.dispose()
    resumed = _run(tmp_path, "cut")
    _, err = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, err
    trials, ref = (pd.read_parquet(tmp_path / f"{d}/d/optimize/trials.parquet")
                   for d in ("cut", "ref"))  # fmt: skip
    params = [c for c in ref.columns if c.startswith("param.")]
    columns = ["design", "objective", "value", *params]

    def complete(frame):
        done = frame[frame["state"] == "COMPLETE"].sort_values(["design", "objective", "trial"])
        return done[columns].reset_index(drop=True)

    pd.testing.assert_frame_equal(complete(trials), complete(ref))
    assert (trials["state"] == "COMPLETE").all()  # the closed trials are not the study's
    best = json.loads((tmp_path / "cut/d/optimize/best.json").read_text())
    assert best["retried_trials"] == 2


@pytest.mark.parametrize("damage", ["truncated", "garbled"])
def test_a_damaged_database_is_set_aside_and_the_study_resumes_as_it_was(tmp_path, damage):
    """``optuna.db`` damaged (cut short, or garbage over its middle): set aside with one
    warning, the trials asked again from the seed, every run read from the journal, and the
    bests those of the study before (not a traceback on every command)."""
    first = _run(tmp_path, "db")
    _, err = first.communicate(timeout=300)
    assert first.returncode == 0, err
    study = tmp_path / "db/d/optimize"
    before = json.loads((study / "best.json").read_text())
    database = study / "optuna.db"
    data = bytearray(database.read_bytes())
    if damage == "truncated":
        data = data[: len(data) // 3]
    else:
        data[4096:12288] = np.random.default_rng(3).bytes(8192)
    database.write_bytes(bytes(data))
    again = _run(tmp_path, "db")
    _, err = again.communicate(timeout=300)
    assert again.returncode == 0, err
    assert "is damaged, set aside" in err and "Traceback" not in err
    assert (study / "optuna.db.damaged").is_file()
    assert _computed(err) <= 3  # the bests' trajectory runs, written again at the end
    assert json.loads((study / "best.json").read_text()) == before


def test_a_journal_part_lost_after_its_trials_were_told_is_computed_again(tmp_path):
    """The journal's parts set aside (damaged) after the study finished: the trials in the
    database are complete, so the loop asks for nothing; the runs they name are computed again
    for the study's table (else its last step fails for good, a run not in the journal)."""
    first = _run(tmp_path, "lost")
    _, err = first.communicate(timeout=300)
    assert first.returncode == 0, err
    study = tmp_path / "lost/d/optimize"
    table = _study_table(study)
    for part in (study / ".journal").glob("part-*.parquet"):
        part.write_bytes(part.read_bytes()[:100])
    again = _run(tmp_path, "lost")
    _, err = again.communicate(timeout=300)
    assert again.returncode == 0, err
    assert _computed(err) >= len(table)
    columns = [c for c in table.columns if c != "compute_s"]
    pd.testing.assert_frame_equal(_study_table(study)[columns], table[columns])


# --- every kill point -----------------------------------------------------------------------
#
# The command is killed (SIGKILL, by itself) just before its N-th step lands: a step is a
# commit that writes the Optuna database (a trial asked, a parameter suggested, an attribute
# set, a trial told or closed) or a file published under the data or report directory (a
# journal part, a table, best.json, the report). The state a kill leaves is therefore the one
# after N - 1 steps, for any N. The same command then resumes; the finished study must equal
# an undisturbed one, and a command after that one must end the same.

#: The study swept: the profile's two starts (a queued batch), batches of three asked from the
#: sampler, half told when killed mid-tell, a robust stage, the bests, the tables, the report.
TINY = [
    "+study=optimize", "study.optimize.batch=3", "study.optimize.samples=3",
    "study.optimize.designs.uniform.trials=3", "study.optimize.designs.uniform.robust_trials=0",
    "study.optimize.designs.profile.trials=5", "study.optimize.designs.profile.robust_trials=3",
    "outputs.sinks=[mcap]", "paths.data=d", "paths.reports=r",
]  # fmt: skip

#: Kill points swept: unset, the steps of :data:`CI_KINDS`; ``all``: every step
#: (about 130); an integer K: K steps spread evenly.
KILL_POINTS = os.environ.get("TETHERLIFT_KILL_POINTS", "")
#: Steps killed at in CI, each the middle or last of its kind: a parameter suggested (the
#: last: the robust stage's batch, half asked), a trial told (a batch half told), a journal
#: part (a batch running), the trials table (the bests evaluated, best.json written).
CI_KINDS = (("db trial_params", "last"), ("db trial_values+trials", "middle"),
            ("file part", "middle"), ("file trials.parquet", "last"))  # fmt: skip


def _before_writing_commits(target, call) -> None:
    """Call ``call(tables)`` before each commit of ``target`` (an engine, or every engine:
    ``sqlalchemy.engine.Engine``) that writes, ``tables`` naming what it writes (a read's
    commit writes nothing)."""
    import sqlalchemy

    tables: set[str] = set()

    def statement(conn, cursor, sql, *_) -> None:
        words = sql.split()
        verb = words[0].upper() if words else ""
        if verb in ("INSERT", "UPDATE", "DELETE", "CREATE") and len(words) > 2:
            tables.add(words[1] if verb == "UPDATE" else words[2])

    def commit(conn) -> None:
        if tables:
            written = "+".join(sorted(tables))
            tables.clear()
            call(written)

    sqlalchemy.event.listen(target, "before_cursor_execute", statement)
    sqlalchemy.event.listen(target, "commit", commit)


def _arm(kill_at: int | None, log_path: str | None) -> None:
    """In a command's process: count its steps (logging their kinds to ``log_path``) and
    SIGKILL the process just before step ``kill_at`` lands."""
    import re

    import sqlalchemy

    steps = 0
    log = open(log_path, "a") if log_path else None
    here = os.getcwd()

    def step(kind: str) -> None:
        nonlocal steps
        steps += 1
        if log is not None:
            log.write(kind + "\n")
            log.flush()
        if steps == kill_at:
            os.kill(os.getpid(), signal.SIGKILL)

    _before_writing_commits(sqlalchemy.engine.Engine, lambda tables: step("db " + tables))
    replace = os.replace

    def publishing(src, dst, *args, **kwargs):
        target = os.path.abspath(os.fspath(dst))
        if target.startswith(here + os.sep):  # not the user's composition cache
            step("file " + re.sub(r"part-[^/]*\.parquet$", "part", os.path.basename(target)))
        return replace(src, dst, *args, **kwargs)

    os.replace = publishing


PR_SET_PDEATHSIG = 1  #: prctl(2): the signal a process gets when its parent dies


def _drive(job: dict) -> list[list[int]]:
    """The commands of each scenario (``{"dir", "kills": [N, ...], "log"}``: a command killed
    at each N in turn, then two to the end), each in a child forked from this process, which
    imported everything once; their exit statuses (-9: killed)."""
    import ctypes

    import pipeline.studies.optimize  # noqa: F401  (imported once, before the forks)
    from pipeline.app import run

    statuses = []
    for scenario in job["scenarios"]:
        os.makedirs(scenario["dir"], exist_ok=True)
        codes = []
        for kill_at in [*scenario["kills"], None, None]:
            pid = os.fork()
            if pid == 0:  # the command
                code = 1
                try:
                    ctypes.CDLL(None).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)  # not outliving us
                    os.chdir(scenario["dir"])
                    logged = scenario.get("log") if not codes else None
                    _arm(kill_at, logged)
                    code = run(list(job["args"]))
                finally:
                    sys.stdout.flush()
                    sys.stderr.flush()
                    os._exit(code)
            codes.append(os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1]))
        statuses.append(codes)
    return statuses


def _run_scenarios(
    scenarios: list[dict], timeout_s: float, args: tuple[str, ...] = ()
) -> tuple[list[list[int]], str]:
    job = {"args": [*TINY, *args], "scenarios": scenarios}
    out = subprocess.run(
        [sys.executable, __file__, json.dumps(job)], capture_output=True, text=True,
        timeout=timeout_s, env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1]), out.stderr


def _kill_points(kinds: list[str], ci_kinds=CI_KINDS) -> list[int]:
    """The steps to kill at (1-based), by :data:`KILL_POINTS`."""
    if KILL_POINTS == "all":
        return list(range(1, len(kinds) + 1))
    if KILL_POINTS:
        k = int(KILL_POINTS)
        return sorted({1 + (len(kinds) - 1) * i // max(k - 1, 1) for i in range(k)})
    picks = []
    for kind, which in ci_kinds:
        where = [i + 1 for i, k in enumerate(kinds) if k == kind]
        assert where, f"no step {kind!r} in {sorted(set(kinds))}"
        picks.append(where[len(where) // 2] if which == "middle" else where[-1])
    return picks


def _outcome(study_dir) -> dict:
    """What a finished study is, trial numbers aside: its told trials in order (each design's
    and objective's), best.json, the metrics table."""
    trials = pd.read_parquet(study_dir / "trials.parquet")
    trials = trials.sort_values(["design", "objective", "trial"]).drop(columns="trial")
    best = json.loads((study_dir / "best.json").read_text())
    best.pop("retried_trials")
    for entry in best["designs"].values():
        for objective in entry.values():
            objective.pop("trial", None)
    table = _study_table(study_dir).drop(columns="compute_s")
    return {"trials": trials.reset_index(drop=True), "best": best, "table": table}


#: CMA-ES (which seeds each draw with the trial's number) at the kills that leave trials to
#: close before later ones are drawn: nine profile trials, so that it draws some.
CMAES = ("study.optimize.sampler=cmaes", "study.optimize.designs.profile.trials=9")


@pytest.mark.parametrize(
    ("args", "ci_kinds"),
    [((), CI_KINDS), (CMAES, (("db trial_values+trials", "middle"),))],
    ids=["tpe", "cmaes"],
)
def test_every_kill_point_resumes_to_the_undisturbed_study(tmp_path, args, ci_kinds):
    """SIGKILL at spread steps of the optimize command (see above), then the same command
    twice: the first finishes the study as if nothing had happened (the same told trials, in
    the same order, with the same parameters and values; the same best.json but its trial
    numbers; the same metrics table), the second too; no temporary file is left in the data
    directory. A kill must not leave trials that fail every later command until optuna.db
    is deleted."""
    log = tmp_path / "steps.txt"
    (statuses,), _ = _run_scenarios([{"dir": str(tmp_path / "ref"), "kills": [],
                                      "log": str(log)}], timeout_s=300, args=args)  # fmt: skip
    assert statuses == [0, 0]
    kinds = log.read_text().splitlines()
    reference = _outcome(tmp_path / "ref/d/optimize")
    points = _kill_points(kinds, ci_kinds)
    scenarios = [{"dir": str(tmp_path / f"k{n}"), "kills": [n]} for n in points]
    statuses, err = _run_scenarios(scenarios, timeout_s=120 + 60 * len(points), args=args)
    assert "Traceback" not in err, err[-3000:]
    for n, codes in zip(points, statuses, strict=True):
        where = f"killed before step {n} ({kinds[n - 1]})"
        assert codes == [-signal.SIGKILL, 0, 0], where
        study = tmp_path / f"k{n}/d/optimize"
        got = _outcome(study)
        pd.testing.assert_frame_equal(got["trials"], reference["trials"], obj=where)
        assert got["best"] == reference["best"], where
        pd.testing.assert_frame_equal(got["table"], reference["table"], obj=where)
        assert not (study / ".batch-metrics.parquet").exists(), where
        assert not list((tmp_path / f"k{n}/d").rglob("*.tmp")), where


class _Killed(BaseException):
    """A kill, in process: the commit it stops never lands (as SIGKILL before it)."""


DESIGN = {"parameters": {"a": (0.0, 1.0), "b": (0.0, 1.0)}, "start": []}


def _half_asked(study) -> None:  # a batch asked from the sampler, the last one half
    for _ in range(2):
        study.ask({"a": _float(), "b": _float()})
    study.ask().suggest_float("a", 0.0, 1.0)


def _asked_whole(study) -> None:  # a batch asked, running
    for _ in range(3):
        trial = study.ask()
        trial.suggest_float("a", 0.0, 1.0)
        trial.suggest_float("b", 0.0, 1.0)


def _half_told(study) -> None:  # a batch told up to its second trial's attributes
    _asked_whole(study)
    first, second, _ = study.get_trials(states=(_running(),))
    study.tell(first.number, 1.5)
    study._storage.set_trial_system_attr(second._trial_id, "constraints", (0.0,))
    study._storage.set_trial_user_attr(second._trial_id, "outcome", {"value": 2.0})


def _queue_half_popped(study) -> None:  # a queued batch, its first trial asked half
    for value in (0.1, 0.2, 0.3):
        study.enqueue_trial(
            {"a": value, "b": value}, user_attrs={"params": {"a": value, "b": value}}
        )
    study.ask().suggest_float("a", 0.0, 1.0)


def _float():
    from optuna.distributions import FloatDistribution

    return FloatDistribution(0.0, 1.0)


def _running():
    from optuna.trial import TrialState

    return TrialState.RUNNING


def _state_of(path) -> tuple:
    """What the study's loop goes on from: the told trials (parameters, value) and the queue
    (parameters), in order, and how many trials are running."""
    import optuna
    from optuna.trial import TrialState

    storage = optuna.storages.RDBStorage(f"sqlite:///{path}")
    study = optuna.load_study(study_name="s", storage=storage)
    trials = study.get_trials()
    told = [(t.params, t.value) for t in trials if t.state == TrialState.COMPLETE]
    queue = [t.user_attrs.get("params") or t.system_attrs["fixed_params"]
             for t in trials if t.state == TrialState.WAITING]  # fmt: skip
    running = sum(t.state == TrialState.RUNNING for t in trials)
    storage.engine.dispose()
    return told, queue, running


def _settle_at(path, kill_at: int | None) -> int:
    """:func:`pipeline.studies.optimize.settle` on the study at ``path``, killed before its
    ``kill_at``-th commit; the commits it made."""
    import optuna

    from pipeline.studies.optimize import settle

    storage = optuna.storages.RDBStorage(f"sqlite:///{path}")
    commits = 0

    def commit(_tables: str) -> None:
        nonlocal commits
        commits += 1
        if commits == kill_at:
            raise _Killed

    _before_writing_commits(storage.engine, commit)
    try:
        settle(optuna.load_study(study_name="s", storage=storage), DESIGN)
    except _Killed:
        pass
    finally:
        storage.engine.dispose()
    return commits


@pytest.mark.parametrize("leave", [_half_asked, _asked_whole, _half_told, _queue_half_popped])
def test_settle_is_whole_whatever_commit_a_kill_stops(tmp_path, leave):
    """What a killed command leaves (``leave``), settled with a kill before each of the
    settling's own commits in turn, then settled again: always the state one settling gives
    (the same told trials and queue, nothing running), and a settled study is left alone.
    The queue is the batch to ask again: its trials in their order, or (half asked from the
    sampler) nothing, the batch then asked afresh."""
    import shutil

    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    left = tmp_path / "left.db"
    storage = optuna.storages.RDBStorage(f"sqlite:///{left}")
    study = optuna.create_study(study_name="s", storage=storage, direction="maximize")
    told = {"params": {"a": 0.5, "b": 0.5}, "distributions": {"a": _float(), "b": _float()}}
    study.add_trial(optuna.trial.create_trial(value=1.0, **told))
    leave(study)
    storage.engine.dispose()
    once = tmp_path / "once.db"
    shutil.copy(left, once)
    commits = _settle_at(once, None)
    settled = _state_of(once)
    assert settled[2] == 0 and commits > 0
    assert _settle_at(once, None) == 0 and _state_of(once) == settled  # left alone
    for kill_at in range(1, commits + 1):
        cut = tmp_path / f"cut{kill_at}.db"
        shutil.copy(left, cut)
        _settle_at(cut, kill_at)
        _settle_at(cut, None)
        assert _state_of(cut) == settled, f"killed before commit {kill_at} of {commits}"
        assert _settle_at(cut, None) == 0
    expected_queue = {"_half_asked": 0, "_asked_whole": 3, "_half_told": 2, "_queue_half_popped": 3}
    assert len(settled[1]) == expected_queue[leave.__name__]


if __name__ == "__main__":  # the kill-point harness's driver (see _drive)
    print(json.dumps(_drive(json.loads(sys.argv[1]))))
