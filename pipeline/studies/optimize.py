"""Optimal and robust deployment (``study.optimize``): Optuna over any run-config keys, every
trial an ordinary cached run of the study.

A spec is a mapping (conf/study/optimize.yaml is the commented default)::

    seed: 20241214           # the samplers' seed: the same seed gives the same trials
    sampler: tpe             # tpe (constrained TPE) | cmaes (CMA-ES; infeasible trials ranked last)
    batch: 16                # trials asked together and run in parallel by the runner
    objective: apogee_gain_km
    percentile: 10           # robust: this percentile over the samples (a lost sample counts -inf)
    samples: 16              # K dispersed samples per robust trial (study.dispersion's model)
    constraints:             # metric: [low, high] (null: open); taut and released always apply
      deployment_end_s: [null, 10800]
    dispersion: {...}        # distributions, as in study.dispersion (its n and seed are set here)
    designs:                 # each optimized on its own (an Optuna study per design and objective)
      profile:
        deployment: {scheme: profile, max_rate_mps: 40}   # the design's deployment section
        parameters: {deployment: {rate_0_mps: [1, 40], ...}}  # numeric keys: [low, high]
        trials: 160
        robust_trials: 80    # 0: no robust optimization of this design
        dispersion: {...}    # more distributions for this design (its own rate keys)

How it runs (:func:`run_optimization`): for each design and objective, batches of ``batch``
trials are asked from the sampler (ask-and-tell), written as one plan whose ``study.cases``
lists them (times K dispersed samples for the robust objective: the dispersion hook of
:mod:`pipeline.studies.sweep`), executed by the runner, read back and told. The Optuna studies live
in ``DATA/optimize/optuna.db`` (SQLite): a killed study resumes with the trials it had, the
runs it finished are read from the journal and never recomputed. The sampler is re-seeded
before each batch from the seed and the number of finished trials, so the trials depend only
on the seed and the history: a rerun gives the same trials, and so does a resumed one, wherever
the kill landed (:func:`settle` queues again, or closes, what a killed command left unfinished).

Outputs: ``DATA/optimize/best.json`` (per design and objective: the best parameters, their
metrics, nominal and under dispersion, and the trial counts), ``DATA/optimize/trials.parquet``
(every told trial), ``metrics.parquet`` (every run) and the best laws' trajectories.
"""

from __future__ import annotations

import contextlib
import copy
import json
import logging
import math
import os
import time
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

import tetherlift as tl

from ..config.plan import run_keys
from ..config.schema import ConfigError, build_case, run_id
from ..errors import Interrupted, StorageError, first_line
from ..files import atomic_write_text
from ..store.locks import exclusive, interruptible
from .kinds import StudyLoop
from .optimize_spec import (
    INFEASIBLE,
    OBJECTIVES,
    _dispersion,
    _run_sections,
    validate_spec,
)

log = logging.getLogger("pipeline")


# --- the loop ---------------------------------------------------------------------------


def _sampler(spec: Mapping[str, Any], batch_seed: int):
    import optuna

    if spec["sampler"] == "cmaes":
        return _placed(optuna.samplers.CmaEsSampler)(
            seed=batch_seed, warn_independent_sampling=False
        )
    # Constrained TPE: the sampler reads each trial's constraint (Trial.set_constraint).
    return optuna.samplers.TPESampler(seed=batch_seed, multivariate=True, constant_liar=True)


def _placed(sampler_class: type) -> type:
    """``sampler_class`` shown each trial with its place among the trials that count for its
    number: Optuna's CMA-ES seeds each draw with the trial's number, which the trials a killed
    command left and :func:`settle` closed would shift (a resumed study then drew other
    trials than an uninterrupted one)."""
    from optuna.trial import TrialState

    class Placed(sampler_class):
        def sample_relative(self, study, trial, search_space):
            closed = study.get_trials(deepcopy=False, states=(TrialState.FAIL,))
            placed = copy.copy(trial)
            placed.number = trial.number - sum(t.number < trial.number for t in closed)
            return super().sample_relative(study, placed, search_space)

    return Placed


def _storage(study_dir: Path):
    """The Optuna storage: ``STUDY_DIR/optuna.db`` (SQLite), in write-ahead-log mode with
    ``synchronous=NORMAL``: a commit survives the process being killed (it is in the OS's
    hands), only a power cut can lose the last ones, and a commit costs no disk flush (with
    the default, some fifteen per trial)."""
    import optuna
    import sqlalchemy

    study_dir.mkdir(parents=True, exist_ok=True)
    _set_aside_if_damaged(study_dir / "optuna.db")
    url = f"sqlite:///{(study_dir / 'optuna.db').resolve()}"
    storage = optuna.storages.RDBStorage(url, engine_kwargs={"connect_args": {"timeout": 60}})

    def pragmas(connection, _record) -> None:
        cursor = connection.cursor()
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute("PRAGMA synchronous=NORMAL")
        cursor.close()

    sqlalchemy.event.listen(storage.engine, "connect", pragmas)
    storage.engine.dispose()  # connections made while the tables were created: reopened
    return storage


def _set_aside_if_damaged(database: Path) -> None:
    """A database SQLite finds damaged (``PRAGMA quick_check``) is moved to
    ``optuna.db.damaged``, with a warning: its trials are asked again, from the same seed and
    history, and their runs read from the journal (nothing is computed twice)."""
    import sqlite3

    if not database.exists():
        return
    try:
        # Read-write: a transaction a failed or killed command left (a hot journal, a write-
        # ahead log) is rolled back or recovered first; read-only, SQLite refuses the file.
        with contextlib.closing(sqlite3.connect(database)) as db:
            whole = db.execute("PRAGMA quick_check").fetchone()[0] == "ok"
    except sqlite3.OperationalError as exc:  # the disk's (full, I/O, read-only), not the file's
        raise StorageError(f"cannot write {database}: {first_line(exc)}") from None
    except sqlite3.DatabaseError:
        whole = False
    if whole:
        return
    aside = database.with_name(f"{database.name}.damaged")
    os.replace(database, aside)
    for suffix in ("-wal", "-shm"):  # its write-ahead log belongs to the damaged file
        Path(f"{database}{suffix}").unlink(missing_ok=True)
    log.warning("optimize: %s is damaged, set aside as %s; its trials are asked again (their "
                "runs are read from the journal)", database, aside.name)  # fmt: skip


def _database_errors() -> tuple[type[BaseException], ...]:
    """What SQLite raises, through SQLAlchemy and Optuna, when it cannot write (a full disk,
    a read-only file system)."""
    import sqlite3

    import optuna
    import sqlalchemy

    return (sqlite3.OperationalError, sqlalchemy.exc.OperationalError,
            optuna.exceptions.StorageInternalError)  # fmt: skip


def _sqlite_reason(exc: BaseException) -> str:
    """What SQLite said, under what SQLAlchemy and Optuna made of it (Optuna's commit error
    blames "invalid data in the commit" for a full disk)."""
    import sqlite3

    seen: BaseException | None = exc
    while seen is not None:
        cause = getattr(seen, "orig", None) or seen
        if isinstance(cause, sqlite3.Error):
            return first_line(cause)
        seen = seen.__cause__ or seen.__context__
    return first_line(exc)


def _bounds_excess(rows: pd.DataFrame, constraints: Mapping[str, tuple[float, float]]) -> float:
    """How far the rows' metrics are outside the user's bounds (relative; 1 per NaN)."""
    bad = 0.0
    for metric, (low, high) in constraints.items():
        values = rows[metric].to_numpy(dtype=float)
        finite = [abs(b) for b in (low, high) if math.isfinite(b)]
        scale = max([*finite, 1.0])
        with np.errstate(invalid="ignore"):
            excess = np.maximum(low - values, 0.0) + np.maximum(values - high, 0.0)
        bad += float(np.nansum(excess) / scale + np.isnan(values).sum())
    return bad


def lost(rows: pd.DataFrame) -> np.ndarray:
    """Runs that count for nothing: not released, or the tether went slack (the model's
    numbers are not to be trusted there)."""
    return ((rows["status"] != tl.RELEASED) | (rows["taut"] != 1.0)).to_numpy()


def robust_value(values: np.ndarray, lost_runs: np.ndarray, percentile: float) -> float:
    """The ``percentile``-th percentile of ``values``, a lost run counting as -inf: finite when
    at most about ``percentile`` % of the runs are lost."""
    x = np.where(lost_runs, -np.inf, values)
    with np.errstate(invalid="ignore"):
        value = float(np.percentile(x, percentile))
    return value if math.isfinite(value) else math.nan


def outcome(spec, rows: pd.DataFrame, objective: str) -> tuple[float, float]:
    """``(value, violation)`` of a trial from the rows of its runs: the nominal run's
    objective, or the robust percentile; violation 0 when it is feasible (released and taut,
    or for the robust objective a finite percentile, and within the user's bounds)."""
    values = rows[spec["objective"]].to_numpy(dtype=float)
    gone = lost(rows)
    if objective == "nominal":
        return float(values[0]), float(gone[0]) + _bounds_excess(rows, spec["constraints"])
    value = robust_value(values, gone, spec["percentile"])
    violation = _bounds_excess(rows[~gone], spec["constraints"])
    return value, violation + (float(gone.sum()) if math.isnan(value) else 0.0)


#: Where each batch's plan (and the nominal's) writes its metrics table: ``metrics.parquet``
#: stays the last whole study's until the optimization writes it anew at its end (an
#: interrupted optimization left it holding one batch of trials, read by the report).
BATCH_TABLE = ".batch-metrics.parquet"


class _Evaluator:
    """Runs the trials of one design as one plan and returns, per trial, the rows of its runs
    (the nominal, or its K dispersed samples; a sample whose values the physics refuses, say
    a dispersed rate beyond the reel's limit, is a lost row with status ``invalid``)."""

    def __init__(self, plan, spec: Mapping[str, Any], loop: StudyLoop | None = None) -> None:
        self.loop = loop  # what runs a batch (the execution layer's study loop)
        self.plan = plan
        self.base = plan.runs.base  # the study's run sections
        self.spec = spec
        self.stats = {"computed": 0, "cached": 0, "failed": 0, "runs": 0}

    def expand(self, design, cases, objective: str) -> tuple[list[dict], list[str | None], int]:
        """Every run of the trials (dotted overrides), its run id (None: refused), per trial."""
        from .dispersion import dispersed_cases

        base = _run_sections(self.base, design, {})
        runs = [dict(c) for c in cases]
        if objective == "robust":
            runs = dispersed_cases(_dispersion(self.spec, design), base, runs)
        ids = []
        for overrides in runs:
            try:
                ids.append(run_id(build_case(_run_sections(base, {"deployment": None}, overrides))))
            except ConfigError:
                ids.append(None)
        return runs, ids, len(runs) // max(len(cases), 1)

    def run(self, design, cases, objective: str, trajectories: bool = False):
        runs, ids, per = self.expand(design, cases, objective)
        valid = [r for r, i in zip(runs, ids, strict=True) if i is not None]
        frame = pd.DataFrame()
        if valid:
            plan = self.loop.plan_batch(
                self.plan,
                valid,
                deployment=design["deployment"],
                trajectories=trajectories,
                table_name=BATCH_TABLE,
            )
            with _batch_lines_hidden():
                stats = self.loop.run_plan(plan)
            for key in ("computed", "cached", "failed", "runs"):
                self.stats[key] += stats[key]
            frame = self.loop.results(plan).set_index("run_id")
        invalid = {"status": "invalid", "taut": math.nan}
        rows = [
            frame.loc[i].to_dict() | {"run_id": i} if i is not None else {**invalid, "run_id": ""}
            for i in ids
        ]
        table = pd.DataFrame(rows)
        for column in ("status", "taut", self.spec["objective"], *self.spec["constraints"]):
            if column not in table.columns:
                table[column] = math.nan
        return [
            table.iloc[k * per : (k + 1) * per].reset_index(drop=True) for k in range(len(cases))
        ]


class _NoStudyLines(logging.Filter):
    """Drops a batch's own study lines (``study optimize: 16 runs ... -> .batch-metrics``):
    a batch is the optimizer's step, which its ``N/M trials`` line reports; the study's
    line at the end counts every run."""

    def filter(self, record: logging.LogRecord) -> bool:
        message = str(record.msg)
        if message.startswith("%s: %d/%d runs done"):  # a batch's progress: only while it runs
            args = record.args if isinstance(record.args, tuple) else ()
            return len(args) < 3 or args[1] != args[2]
        return not message.startswith("study %s: ")


@contextlib.contextmanager
def _batch_lines_hidden():
    hidden = _NoStudyLines()
    log.addFilter(hidden)
    try:
        yield
    finally:
        log.removeFilter(hidden)


def _trial_values(trial, design) -> dict[str, float]:
    return {k: trial.suggest_float(k, lo, hi) for k, (lo, hi) in design["parameters"].items()}


def _tell(study, trial, spec, rows: pd.DataFrame, objective: str) -> None:
    """Record a trial's outcome: the value (or, infeasible, a value below every feasible one,
    and the violation for the constrained sampler) and its run ids."""
    value, violation = outcome(spec, rows, objective)
    trial.set_constraint("violation", violation)  # feasible at <= 0
    trial.set_user_attr(
        "outcome",
        {
            "violation": violation,
            "value": None if math.isnan(value) else value,
            "run_ids": [str(r) for r in rows["run_id"]],
        },
    )
    told = value if (violation == 0.0 and math.isfinite(value)) else INFEASIBLE - violation
    study.tell(trial, told)


#: What an Optuna study's trials do not depend on: how many there are (more trials extend the
#: same study) and how many are asked at once.
_NOT_IN_KEY = ("trials", "robust_trials", "batch")


def study_key(spec: Mapping[str, Any], name: str, nominal_run_ids: list[str]) -> str:
    """A digest of everything a design's trial values depend on: the spec (but its trial
    counts), the design, and the study's nominal run ids, which carry the base configuration
    and the model's fingerprint. It names the design's Optuna studies, so trials computed with
    other physics or another spec are never resumed (they stay in the database, unused)."""
    import hashlib

    def strip(mapping):
        return {k: v for k, v in mapping.items() if k not in _NOT_IN_KEY}

    content = {
        "spec": strip({k: v for k, v in spec.items() if k != "designs"}),
        "design": strip(spec["designs"][name]),
        "nominal": list(nominal_run_ids),
    }
    text = json.dumps(content, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _known_params(trial, design) -> dict[str, float] | None:
    """Every parameter of a trial not yet told, or None: a queued trial's are known from the
    queue (it may have been popped and killed before it suggested them all), an asked one's
    once it has suggested the last."""
    queued = trial.user_attrs.get("params") or trial.system_attrs.get("fixed_params")
    if queued is not None:
        return {k: float(v) for k, v in queued.items()}
    if set(trial.params) == set(design["parameters"]):
        return {k: float(v) for k, v in trial.params.items()}
    return None


def _root(trial) -> int:
    """The number of the trial a queued copy stands for (itself for any other trial)."""
    return int(trial.user_attrs.get("root", trial.number))


def _enqueue_starts(study, design) -> None:
    """A new study begins with the design's starts, queued in order. Each is marked with its
    place, so that a kill between two enqueues leaves a queue the next command completes."""
    trials = study.get_trials(deepcopy=False)
    if any("start" not in t.user_attrs for t in trials):
        return  # trials beyond the starts exist: the starts were all queued
    present = {t.user_attrs["start"] for t in trials}
    for i, point in enumerate(design["start"]):
        if i not in present:
            study.enqueue_trial(point, user_attrs={"params": point, "start": i})


def settle(study, design) -> int:
    """Close or queue again what a killed command left unfinished, so that the study goes on
    as if it had never been interrupted; returns the number of trials closed as failed.

    A command asks a batch (each trial a commit per parameter), runs it, then tells its trials
    one by one; a kill can land anywhere in that. What it leaves are trials RUNNING (asked, not
    told: with no, some or all parameters, with or without their outcome attributes) and
    WAITING (queued, not yet asked). They are the *pending* trials, each known by its root
    (:func:`_root`), in the order they were asked:

    - if each has all its parameters (:func:`_known_params`: the batch was asked whole, ran, or
      was half told; or it was a queued batch), a fresh copy of each is queued in that order,
      then the old ones are closed as failed: asked again they give the same trials, in the
      same order, their runs read from the journal;
    - if one lacks some (a kill while a batch was asked from the sampler), none of that batch
      was told: its trials are closed as failed, the half-asked last, and the batch is asked
      again from the same history and seed, which gives the same trials.

    Every step is a commit and either rule, run again on what a kill in the middle of it
    leaves, ends in the same queue (the copies stand for their root, the first rule queues a
    whole fresh series before it closes anything, the second closes the half-asked last).
    Closed trials are never told a value, so no sampler sees them, and they are not in the
    tables. A settled study (nothing running, the queue in order) is left as it is.
    """
    from optuna.trial import TrialState

    unfinished = sorted(
        study.get_trials(deepcopy=False, states=(TrialState.RUNNING, TrialState.WAITING)),
        key=lambda t: t.number,
    )
    running = [t for t in unfinished if t.state == TrialState.RUNNING]
    waiting = [t for t in unfinished if t.state == TrialState.WAITING]
    roots = [_root(t) for t in waiting]
    if not running and roots == sorted(set(roots)):
        return 0
    pending: dict[int, dict[str, float] | None] = {}
    for t in unfinished:
        if pending.get(_root(t)) is None:
            pending[_root(t)] = _known_params(t, design)
    if any(params is None for params in pending.values()):
        for t in sorted(running, key=lambda t: _known_params(t, design) is None):
            study.tell(t.number, state=TrialState.FAIL)
        return len(running)
    for root, params in sorted(pending.items()):
        study.enqueue_trial(params, user_attrs={"params": params, "root": root})
    for t in running:
        study.tell(t.number, state=TrialState.FAIL)
    for _ in waiting:  # the old queue is ahead of the copies: asked (popped) and closed
        study.tell(study.ask().number, state=TrialState.FAIL)
    return len(running) + len(waiting)


def optimize_design(
    evaluator: _Evaluator, name: str, design, objective: str, storage, key: str
) -> None:
    """Run (or resume) the Optuna study of one design and objective to its trial count."""
    import optuna
    from optuna.trial import TrialState

    spec = evaluator.spec
    trials = design["trials"] if objective == "nominal" else design["robust_trials"]
    if trials == 0:
        return
    study_name = f"{name}-{objective}@{key}"
    study = optuna.create_study(
        study_name=study_name, storage=storage, direction="maximize", load_if_exists=True
    )
    _enqueue_starts(study, design)
    closed = settle(study, design)
    if closed:
        log.info("optimize %s: %d trial(s) a killed command left unfinished, closed; their "
                 "batch is asked again", study_name, closed)  # fmt: skip
    while True:
        existing = study.get_trials(deepcopy=False)
        done = sum(t.state == TrialState.COMPLETE for t in existing)
        waiting = sum(t.state == TrialState.WAITING for t in existing)
        size = min(waiting, trials - done) or min(spec["batch"], trials - done)  # queued first
        if size <= 0:
            return
        study.sampler = _sampler(spec, (spec["seed"] * 1_000_003 + done) % 2**32)
        asked = [study.ask() for _ in range(size)]
        cases = [_trial_values(t, design) for t in asked]
        for trial, rows in zip(asked, evaluator.run(design, cases, objective), strict=True):
            _tell(study, trial, spec, rows, objective)
        log.info("optimize %s: %d/%d trials", study_name, done + size, trials)


def trials_frame(storage, spec, keys: Mapping[str, str]) -> tuple[pd.DataFrame, int]:
    """One row per told trial of every design (``keys``: each design's :func:`study_key`) and
    objective, and the number of trials closed as failed (see :func:`settle`: those are not
    the study's trials, and some lack parameters)."""
    import optuna
    from optuna.trial import TrialState

    rows, closed = [], 0
    for summary in optuna.get_all_study_summaries(storage):
        label, _, key = summary.study_name.partition("@")
        design, _, objective = label.rpartition("-")
        if design not in spec["designs"] or objective not in OBJECTIVES or keys[design] != key:
            continue
        study = optuna.load_study(study_name=summary.study_name, storage=storage)
        closed += len(study.get_trials(deepcopy=False, states=(TrialState.FAIL,)))
        for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)):
            recorded = t.user_attrs.get("outcome") or {}
            violation = recorded.get("violation", math.nan)
            value = recorded.get("value")
            rows.append({
                "design": design, "objective": objective, "trial": t.number,
                "state": t.state.name, "value": math.nan if value is None else float(value),
                "feasible": bool(violation == 0.0), "violation": float(violation),
                "run_ids": ",".join(recorded.get("run_ids", [])),
                **{f"param.{k}": float(v) for k, v in t.params.items()},
            })  # fmt: skip
    return pd.DataFrame(rows), closed


def _best(trials: pd.DataFrame, design: str, objective: str) -> pd.Series | None:
    mine = trials[(trials["design"] == design) & (trials["objective"] == objective)]
    feasible = mine[mine["feasible"] & mine["value"].notna()]
    if feasible.empty:
        return None
    return feasible.loc[feasible["value"].idxmax()]


def _metrics_of(rows: pd.DataFrame) -> dict[str, Any]:
    first = rows.iloc[0]
    return {k: None if pd.isna(first[k]) else float(first[k]) for k in tl.METRIC_NAMES}


def _or_none(value: float) -> float | None:
    return value if math.isfinite(value) else None


def _params_of(trial_row: pd.Series) -> dict[str, float]:
    """A trials-table row's parameters, by run-config key."""
    prefix = "param."
    return {
        k[len(prefix) :]: float(v)
        for k, v in trial_row.items()
        if k.startswith(prefix) and not pd.isna(v)
    }


def run_optimization(plan, loop: StudyLoop) -> dict[str, Any]:
    """The optimize study end to end: the nominal, every design's nominal and robust
    optimization, the bests evaluated both ways (with trajectories), the tables.

    The study's lock is held throughout (a second command waits: two Optuna loops on one
    database would close each other's trials), and SIGINT or SIGTERM anywhere in it, asking
    Optuna as well as running a batch, stops it with every told trial and finished run kept.
    """
    with exclusive(plan.study_dir, f"study {plan.name}"), interruptible():
        try:
            stats = _optimize(plan, loop)
        except _database_errors() as exc:
            reason = _sqlite_reason(exc)
            raise StorageError(f"cannot write {plan.study_dir / 'optuna.db'}: {reason}") from None
        except Interrupted as exc:
            raise Interrupted(
                "interrupted: every trial told and every finished run kept; run the same "
                "command to resume",
                exc.exit_status - 128,
            ) from None
        with contextlib.suppress(OSError):  # scratch: written over by the next command
            (plan.study_dir / BATCH_TABLE).unlink(missing_ok=True)
    return stats


def _optimize(plan, loop: StudyLoop) -> dict[str, Any]:
    import optuna

    from ..store.journal import provenance, write_table

    started = time.perf_counter()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    with _batch_lines_hidden():
        base_stats = loop.run_plan(replace(plan, table_name=BATCH_TABLE))  # the study's nominal run
    config = plan.config
    from ..config.schema import run_sections

    spec = validate_spec(config["study"]["optimize"], run_sections(config))
    storage = _storage(plan.study_dir)
    evaluator = _Evaluator(plan, spec, loop)
    nominal_ids = loop.run_ids(plan)
    keys = {name: study_key(spec, name, nominal_ids) for name in spec["designs"]}
    for name, design in spec["designs"].items():
        for objective in OBJECTIVES:
            optimize_design(evaluator, name, design, objective, storage, keys[name])
    trials, closed = trials_frame(storage, spec, keys)
    bounds = {
        k: [b if math.isfinite(b) else None for b in v] for k, v in spec["constraints"].items()
    }
    best: dict[str, Any] = {
        "objective": spec["objective"],
        "percentile": spec["percentile"],
        "samples": spec["samples"],
        "seed": spec["seed"],
        "constraints": bounds,
        "designs": {},
    }
    evaluated: list[str] = []  # the bests' runs, nominal and dispersed
    for name, design in spec["designs"].items():
        entry: dict[str, Any] = {}
        for objective in OBJECTIVES:
            row = _best(trials, name, objective)
            mine = trials[
                (trials["design"] == name)
                & (trials["objective"] == objective)
                & (trials["state"] == "COMPLETE")
            ]
            if row is None:
                if len(mine):
                    entry[objective] = {"trials": len(mine), "feasible_trials": 0}
                continue
            values = _params_of(row)
            nominal_rows = evaluator.run(design, [values], "nominal", trajectories=True)[0]
            robust_rows = evaluator.run(design, [values], "robust")[0]
            evaluated += [i for i in (*nominal_rows["run_id"], *robust_rows["run_id"]) if i]
            robust_values = robust_rows[spec["objective"]].to_numpy(dtype=float)
            robust_lost = lost(robust_rows)
            entry[objective] = {
                "trial": int(row["trial"]),
                "trials": len(mine),
                "feasible_trials": int(mine["feasible"].sum()),
                "parameters": values,
                "deployment": design["deployment"],
                "value": float(row["value"]),
                "nominal_run_id": str(nominal_rows["run_id"].iloc[0]),
                "nominal": _metrics_of(nominal_rows),
                "dispersed": {
                    "samples": len(robust_rows),
                    "percentile": spec["percentile"],
                    "value": _or_none(robust_value(robust_values, robust_lost, spec["percentile"])),
                    "mean_of_kept": _or_none(float(np.mean(robust_values[~robust_lost])))
                    if (~robust_lost).any()
                    else None,
                    "lost": int(robust_lost.sum()),
                    "slack": int((robust_rows["taut"] != 1.0).sum()),
                    "not_released": int((robust_rows["status"] != tl.RELEASED).sum()),
                },
            }
        best["designs"][name] = entry
    best["trial_count"] = int((trials["state"] == "COMPLETE").sum())
    # Trials a killed command left unfinished: closed as failed, their batch asked again.
    best["retried_trials"] = closed
    study_dir = plan.study_dir
    atomic_write_text(study_dir / "best.json", json.dumps(best, indent=2, allow_nan=False) + "\n")
    write_table(study_dir / "trials.parquet", trials, provenance(config, plan.paper))
    # Last: the metrics table of every run of the study (all cached by now).
    all_cases: dict[str, list] = {}
    for _, t in trials.iterrows():
        all_cases.setdefault((t["design"], t["objective"]), []).append(_params_of(t))
    final = _final_table(evaluator, spec, all_cases, plan, evaluated)
    stats = {
        **base_stats,
        "runs": final,
        "computed": evaluator.stats["computed"] + base_stats["computed"],
        "cached": final - evaluator.stats["computed"] - base_stats["computed"],
        "failed": evaluator.stats["failed"] + base_stats["failed"],
        "trials": len(trials),
        "wall_s": time.perf_counter() - started,
        "rewritten": True,
    }
    plan.stats = stats
    # A best's run is computed again when its trajectory is written: computations can
    # outnumber the distinct runs.
    log.info("study optimize: %d trials, %d distinct runs, %d run computations (a best's "
             "again for its trajectory), %.1f s -> %s", len(trials), final, stats["computed"],
             stats["wall_s"], study_dir / "best.json")  # fmt: skip
    return stats


def _final_table(evaluator: _Evaluator, spec, all_cases, plan, evaluated) -> int:
    """Write ``metrics.parquet`` with every run of the study (the nominal, every trial's, the
    bests' evaluations); all are in the journal, so nothing runs. Returns the row count."""
    from ..store.journal import Journal, provenance, write_table

    ids = evaluator.loop.run_ids(plan) + list(evaluated)
    index = Journal(plan.study_dir).index()
    for (name, objective), cases in all_cases.items():
        mine = [i for i in evaluator.expand(spec["designs"][name], cases, objective)[1] if i]
        if (index.lookup(run_keys(mine)) < 0).any():
            # A run the journal lost since its trial was told (a damaged part, set aside):
            # the trials' runs as a plan, which computes it again.
            evaluator.run(spec["designs"][name], cases, objective)
        ids += mine
    frame = Journal(plan.study_dir).frame(list(dict.fromkeys(ids)))
    write_table(plan.study_dir / "metrics.parquet", frame, provenance(plan.config, plan.paper))
    return len(frame)
