"""The commands, as plain functions: :func:`run` is ``python -m pipeline`` (its
``__main__`` hands it ``sys.argv``); ``python -m pipeline --help`` lists the commands, the
studies and the config groups (:func:`help_text`).

Every expected failure (:class:`pipeline.errors.PipelineError`) ends as one line,
``error: <message>``, and the error's exit status (the table is in :mod:`pipeline.errors`);
``--debug`` (or ``HYDRA_FULL_ERROR=1``) shows its traceback. Anything else is a bug: its
traceback and a line asking to report it (:func:`run`). :func:`run` returns the status, so
that a test calls it in-process as a user calls the command.
"""

from __future__ import annotations

import difflib
import logging
import os
import shlex
import sys
import traceback
import warnings
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import errors
from .config.compose import (
    CONF_DIR,
    check_overrides,
    compose,
    compose_plain,
    config_groups,
    hydra_errors,
    multirun_jobs,
    normalize_overrides,
    one_line,
    register_plugin_configs,
    save_compositions,
    study_descriptions,
)
from .errors import EXIT_RUN_FAILED, ConfigError

__all__ = ["compose_plain", "help_text", "main", "run"]

log = logging.getLogger("pipeline")

#: The committed reproduction report: rebuilt only by ``python -m pipeline reproduce``.
COMMITTED_REPORTS = CONF_DIR.parent / "reports"

_compose = compose  # the names the ``replay`` branch of main() uses
_one_line = one_line


def _fail(message: str) -> None:
    raise ConfigError(message)


# -- help ------------------------------------------------------------------------------------

EXAMPLES = """\
  python -m pipeline +study=single deployment.rate_mps=15 initial.roll_deg=30
  python -m pipeline +study=fig5 'study.sweep.deployment.rate_mps={start: 5, stop: 20, step: 0.25}'
  python -m pipeline +study=table1 system.payload_mass_kg=1000 --cfg job   # show, do not run
  python -m pipeline -m +study=table1 system.payload_mass_kg=500,1000 \\
      'paths.data=data/m${system.payload_mass_kg}'   # one job per mass"""


def help_text() -> str:
    """The top-level help: commands, studies (from their files' headers), config groups."""
    import textwrap

    import tetherlift as tl

    studies = study_descriptions()
    width = max(map(len, studies)) + 2
    indent = " " * (width + 2)
    study_lines = "\n".join(
        textwrap.fill(text, 96, initial_indent=f"  {name:<{width}}", subsequent_indent=indent)
        for name, text in studies.items()
    )
    groups = config_groups()
    group_lines = "\n".join(f"  {g:<12}{', '.join(o)}" for g, o in groups.items() if g != "study")
    e = errors
    from .execution.runner import BACKENDS
    from .sinks import SINKS

    registries = {"schemes": tl.SCHEMES, "engines": tl.ENGINES, "sinks": SINKS,
                  "executors": BACKENDS}  # fmt: skip
    plugin_lines = "\n".join(f"  {group:<12}{', '.join(r)}" for group, r in registries.items())
    return f"""\
tetherlift {tl.__version__}: tethered payload raising, the paper's studies and your own.

usage: python -m pipeline COMMAND [ARGS]        (--debug: show tracebacks)

commands:
  +study=NAME [KEY=VALUE ...]  run a study (also: study NAME ...); runs are cached in
                               data/NAME/, its report goes to data/reports/
  report [STUDY ...]           rebuild data/reports/ from the stored runs (no simulation)
  reproduce                    run the paper's studies as configured and rebuild the
                               committed reports/ (the only command that writes there)
  replay RUN_ID                open a run's Rerun recording (or print how)
  bench [--repeats N]          time the engines and the pipeline (several minutes)
  --version, --help

studies (+study=NAME; conf/study/NAME.yaml):
{study_lines}

config groups (GROUP=OPTION selects conf/GROUP/OPTION.yaml; GROUP.KEY=VALUE sets one key):
{group_lines}
  --cfg job prints every key of the composed config with its value, without running.

registered (built in, or added by a package's tetherlift.GROUP entry points):
{plugin_lines}

options of a study run: --multirun (-m): one job per comma-separated value;
  --cfg job|hydra|all, --resolve, --package P, --info: Hydra's, nothing is run.

examples:
{EXAMPLES}

exit status: 0 ok; {e.EXIT_BAD_INPUT} bad input (nothing written); {e.EXIT_RUN_FAILED} a run \
failed (recorded, the others finished);
  {e.EXIT_STORAGE} results could not be written; 130/143 interrupted.
A second command on a study in use waits for the first.
"""


REPORT_HELP = """\
usage: python -m pipeline report [STUDY ...] [paths.data=DIR] [paths.reports=DIR]

Rebuild a report from the stored runs (DIR/STUDY/metrics.parquet and the trajectories)
without simulating: figures, tables, claims.json and index.md, in paths.reports (default
paths.data/reports: data/reports/).
  STUDY: {studies} (default: every study with data)
The committed reports/ is the paper's reproduction: python -m pipeline reproduce rebuilds it.
"""

REPRODUCE_HELP = """\
usage: python -m pipeline reproduce [runner.KEY=VALUE ...] [paths.data=DIR] [paths.reports=DIR]

Run the paper's studies exactly as conf/study/ configures them (cached runs are read, not
recomputed) and rebuild the committed report, reports/, from them:
  {studies}
Only how and where the runs go may be changed (runner.*, paths.*); to explore, run
+study=NAME instead (its report goes to data/reports/).
"""


# -- the entry point -------------------------------------------------------------------------

BUG_HINT = (
    "This is a bug in tetherlift, not a problem with your input: please report it with the "
    "command you ran and the traceback above."
)


def run(argv: list[str] | None = None) -> int:
    """``python -m pipeline ARGV``: :func:`main`, with expected failures as one line; the
    exit status. Its log lines go to this call's ``sys.stderr``.

    A third-party plug-in that cannot be loaded is told once, one line at the end
    (``warning: ...``); a command that selects it ends with that line as its error, exit 2."""
    from tetherlift.registry import PluginLoadError, PluginWarning

    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv or os.environ.get("HYDRA_FULL_ERROR") == "1"
    argv = [a for a in argv if a != "--debug"]
    told: set[str] = set()
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(message)s"))
    root = logging.getLogger()
    root.addHandler(handler)
    level = root.level
    root.setLevel(logging.INFO)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", PluginWarning)  # told below, once, as one line
            return main(argv)
    except SystemExit as exc:  # Hydra's own options end so
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except PluginLoadError as exc:  # the plug-in this command selects
        if debug:
            traceback.print_exc()
        told.add(str(exc))
        print(f"error: {exc}", file=sys.stderr)
        return errors.EXIT_BAD_INPUT
    except errors.PipelineError as exc:
        if debug:
            traceback.print_exc()
        # An interruption says what was kept ("interrupted: N of M runs kept; ..."): no prefix.
        print(str(exc) if isinstance(exc, errors.Interrupted) else f"error: {exc}", file=sys.stderr)
        return exc.exit_status
    except KeyboardInterrupt:
        if debug:
            traceback.print_exc()
        print("interrupted: run the same command to resume", file=sys.stderr)
        return 130
    except Exception:
        traceback.print_exc()
        print(BUG_HINT, file=sys.stderr)
        return 1
    finally:
        _tell_broken_plugins(told)
        root.removeHandler(handler)
        root.setLevel(level)


def _tell_broken_plugins(told: set[str]) -> None:
    """One line for each plug-in this command could not load (and did not select)."""
    from tetherlift.registry import broken_plugins

    for plugin in broken_plugins():
        if plugin.message() not in told:
            told.add(plugin.message())
            print(f"warning: {plugin.message()}; it is left out", file=sys.stderr)


def _split_words(args: list[str]) -> tuple[list[str], list[str]]:
    words = [a for a in args if "=" not in a]
    return words, [a for a in args if "=" in a]


HELP_WORDS = ("-h", "--help", "help")
COMMANDS = ("study", "report", "reproduce", "replay", "bench", "help")


def main(argv: list[str] | None = None) -> int:
    """The commands, each returning its exit status; expected failures raise
    :class:`~pipeline.errors.PipelineError`."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "replay":
        from .replay import main as replay_main  # its own options (replay --help)

        return replay_main(argv[1:])
    if argv and argv[0] == "report":
        return report_command(argv[1:])
    if argv and argv[0] == "reproduce":
        return reproduce_command(argv[1:])
    if argv and argv[0] == "bench":
        from .bench import main as bench_main

        bench_main(argv[1:])
        return 0
    if not argv or argv[0] in HELP_WORDS or any(a in ("-h", "--help") for a in argv):
        print(help_text(), end="")
        return 0
    if argv[0] in ("--version", "-V", "version"):
        import tetherlift as tl

        print(f"tetherlift {tl.__version__}")
        return 0
    if argv[0] == "study":
        if len(argv) < 2 or "=" in argv[1] or argv[1].startswith("-"):
            _fail("usage: python -m pipeline study NAME [KEY=VALUE ...] (or +study=NAME ...)")
        argv = [f"+study={argv[1]}", *argv[2:]]
    elif not argv[0].startswith(("-", "+", "~")) and "=" not in argv[0]:
        close = difflib.get_close_matches(argv[0], COMMANDS, n=1)
        hint = f"; did you mean {close[0]}?" if close else ""
        _fail(
            f"unknown command {argv[0]!r} (commands: {', '.join(COMMANDS[1:-1])}, or "
            f"+study=NAME{hint}; python -m pipeline --help)"
        )
    return study_command(argv)


# -- study runs ------------------------------------------------------------------------------


@dataclass
class Flags:
    """The ``-``-options of a study run."""

    multirun: bool = False
    hydra: list[str] = field(default_factory=list)  #: Hydra's own: --cfg, --info, ...


#: Hydra's options that print something about the config and run nothing, with their values.
HYDRA_VALUE_OPTIONS = {
    "--cfg": ("job", "hydra", "all"),
    "-c": ("job", "hydra", "all"),
    "--package": None,
    "-p": None,
}
HYDRA_INFO_VALUES = ("all", "config", "defaults", "defaults-tree", "plugins", "searchpath")


def split_flags(argv: list[str]) -> tuple[Flags, list[str]]:
    """The options and the overrides of a study run; ``--cfg job`` (a space) as Hydra takes it."""
    flags, overrides = Flags(), []
    i = 0
    while i < len(argv):
        arg = argv[i]
        name, eq, value = arg.partition("=")
        if not arg.startswith("-"):
            overrides.append(arg)
        elif arg in ("-m", "--multirun"):
            flags.multirun = True
        elif arg in ("--resolve", "--hydra-help"):
            flags.hydra.append(arg)
        elif name in HYDRA_VALUE_OPTIONS:
            if not eq:
                if i + 1 >= len(argv):
                    _fail(f"{arg} needs a value, e.g. {arg} job")
                i += 1
                value = argv[i]
            allowed = HYDRA_VALUE_OPTIONS[name]
            if allowed and value not in allowed:
                _fail(f"{name} takes one of {', '.join(allowed)}, got {value!r}")
            flags.hydra += [name, value]
        elif name in ("--info", "-i"):
            flags.hydra.append(name)
            nxt = value if eq else (argv[i + 1] if i + 1 < len(argv) else "")
            if eq and nxt not in HYDRA_INFO_VALUES:
                _fail(f"{name} takes one of {', '.join(HYDRA_INFO_VALUES)}, got {nxt!r}")
            if nxt in HYDRA_INFO_VALUES:
                flags.hydra.append(nxt)
                i += 0 if eq else 1
        else:
            _fail(f"unknown option {arg} (python -m pipeline --help lists the options)")
        i += 1
    shown = [o for o in flags.hydra if o in ("--resolve", "--package", "-p")]
    if shown and not {"--cfg", "-c"} & set(flags.hydra):
        example = "--cfg job " + ("--resolve" if shown[0] == "--resolve" else f"{shown[0]} system")
        _fail(f"{shown[0]} goes with --cfg: it says how the config is printed ({example})")
    return flags, overrides


def study_command(argv: list[str]) -> int:
    """``+study=NAME [KEY=VALUE ...]``: validate every job, then run them, each with its report."""
    flags, overrides = split_flags(argv)
    check_overrides(overrides, multirun=flags.multirun)
    jobs = multirun_jobs(overrides) if flags.multirun else [overrides]
    if flags.hydra:  # with --multirun, each job's (Hydra's own refuses the pair)
        for i, job in enumerate(jobs):
            if flags.multirun:
                print(f"# job {i + 1} of {len(jobs)}: {shlex.join(job)}", flush=True)
            _hydra_info(flags, job)
        return 0
    from .execution.runner import fewer_collections

    with fewer_collections():
        planned = [plans_of(normalize_overrides(job)) for job in jobs]  # all checked first
        save_compositions()  # the input is accepted: its compositions may be kept
        code = 0
        for i, (job, plans) in enumerate(zip(jobs, planned, strict=True)):
            if flags.multirun:
                log.info("job %d of %d: %s", i + 1, len(jobs), shlex.join(job))
            code = max(code, run_job(plans))
    return code


def _hydra_info(flags: Flags, overrides: list[str]) -> int:
    """Hand ``--cfg``/``--info``/... to Hydra's own entry point: it prints, runs nothing."""
    import hydra
    from hydra.core.global_hydra import GlobalHydra

    register_plugin_configs()
    GlobalHydra.instance().clear()  # composing for the checks initialized it

    @hydra.main(config_path=str(CONF_DIR), config_name="config", version_base="1.3")
    def task(cfg) -> None:
        raise AssertionError("Hydra runs no task with --cfg or --info")

    sys.argv = [sys.argv[0], *flags.hydra, *normalize_overrides(overrides)]
    task()
    return 0


def plans_of(overrides: list[str]) -> list[Any]:
    """The validated plans of one job (``all`` expands into its studies); writes nothing."""
    from omegaconf import OmegaConf

    from .execution.study import plan_study

    try:
        container = OmegaConf.to_container(compose(overrides), resolve=True)
    except hydra_errors() as exc:
        raise ConfigError(one_line(exc)) from None
    if not (container.get("study") or {}).get("name"):
        raise ConfigError("no study given: add +study=NAME (python -m pipeline --help lists them)")
    includes = container["study"].get("includes")
    if not includes:
        plans = [plan_study(container)]
    else:
        # The overrides were checked with the job; only the study changes.
        rest = [o for o in overrides if not o.lstrip("+~").startswith("study")]
        plans = []
        for name in includes:
            try:
                cfg = compose(normalize_overrides([f"+study={name}", *rest]))
            except hydra_errors() as exc:
                raise ConfigError(one_line(exc)) from None
            plans.append(plan_study(OmegaConf.to_container(cfg, resolve=True)))
    refuse_overrides_of_the_study(overrides, plans, within=container["study"]["name"])
    if _writes_report(plans):
        refuse_committed_reports(plans[0].reports_dir)
    return plans


def refuse_overrides_of_the_study(overrides: list[str], plans: list[Any], within: str = "") -> None:
    """A plain override that the job's studies would all ignore is refused with one line
    pointing to where the study sets the key (a sweep axis, a key of its cases, a sampled or
    an optimized parameter: :func:`pipeline.studies.sweep.set_by_study`), or saying that no run uses
    its section (:func:`pipeline.studies.sweep.unused_sections`). Of several studies
    (``+study=all``), one that uses the value is enough for it to be given."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    from .studies.sweep import set_by_study, unused_sections

    known = [(plan, set_by_study(plan.config, plan.runs), unused_sections(plan.runs))
             for plan in plans]  # fmt: skip
    if not any(where or unused for _, where, unused in known):
        return
    for o in OverridesParser.create().parse_overrides(overrides):
        if o.is_delete() or o.is_hydra_override() or o.key_or_group.split(".")[0] == "study":
            continue
        ignored = [_ignored(o, plan, where, unused, within) for plan, where, unused in known]
        if all(ignored):
            raise ConfigError(ignored[0])


def _ignored(o: Any, plan: Any, where: dict, unused: dict, within: str) -> str | None:
    """Why ``plan`` would ignore the override ``o`` (its one line), or None."""
    key = o.key_or_group
    section = key.split(".")[0]
    study = f"+study={plan.name}" + (
        f" (of +study={within})" if within not in ("", plan.name) else ""
    )
    if "." in key and section in unused:
        return (
            f"{o.input_line}: {study} releases each of its runs at a prescribed state "
            f"({unused[section]}), which uses no {section} section, so a value given here "
            "would be ignored"
        )
    setter = where.get(key) or where.get(section)
    if setter is None:
        return None
    example = ""
    if setter.startswith("study.sweep.") and "." in key:
        example = f", e.g. {setter}=[{o.value()}]"
    return (
        f"{o.input_line}: {study} sets {key} in each of its runs ({setter}), so a value "
        f"given here would be ignored; set it there instead{example}"
    )


def _writes_report(plans: list[Any]) -> bool:
    from .report import report_studies

    return any(p.name in report_studies() for p in plans)


def _is_committed_reports(path: Path) -> bool:
    return Path(path).expanduser().resolve() == COMMITTED_REPORTS.resolve()


def refuse_committed_reports(path: Path) -> None:
    """Exploring never rewrites the committed report."""
    if _is_committed_reports(path):
        raise ConfigError(
            f"paths.reports={path} is the committed paper report, rebuilt only by "
            "`python -m pipeline reproduce`; leave paths.reports to its default "
            "(paths.data/reports) or give another directory"
        )


def execute(plan: Any) -> dict[str, Any]:
    """Run a plan: its runs, or, a study whose kind drives its own batches (the optimizer:
    :func:`pipeline.studies.driving_kind`), that kind's loop."""
    from .execution import study as loop
    from .studies import driving_kind

    kind = driving_kind(plan.config.get("study") or {})
    if kind is not None:
        from .execution.runner import kept_executors

        with kept_executors():  # each batch of trials is a plan: one pool of workers for all
            return kind.drive(plan, loop)
    return loop.run_plan(plan)


def shared_workers(plans: list[Any]) -> AbstractContextManager:
    """Where ``plans`` run: with several, one pool of workers for them all
    (:func:`pipeline.execution.runner.kept_executors`: ``+study=all`` starts its workers once, not
    once a study), closed before the report. A single study closes its own as before: idle
    workers keep the memory of a big sweep."""
    from .execution.runner import kept_executors

    return kept_executors() if len(plans) > 1 else nullcontext()


def run_job(plans: list[Any]) -> int:
    """Run a job's plans, then rebuild its report (or show a single run's result)."""
    with shared_workers(plans):
        failed = sum(execute(plan)["failed"] for plan in plans)
    data_dir = plans[0].study_dir.parent
    if _writes_report(plans):
        if _report_is_current(plans, plans[0].reports_dir):
            log.info(
                "report: up to date in %s (python -m pipeline report rebuilds it)",
                plans[0].reports_dir / "index.md",
            )
        else:
            write_report([p.name for p in plans], data_dir, plans[0].reports_dir)
    for plan in plans:
        if plan.name == "single" or plan.stats.get("runs") == 1:
            show_runs(plan)
        elif plan.stats.get("failed"):
            show_failures(plan)
    return EXIT_RUN_FAILED if failed else 0


def _report_is_current(plans: list[Any], reports_dir: Path) -> bool:
    """The report in ``reports_dir`` is what building it from these studies' data would give
    now, by content (:func:`pipeline.report.freshness.is_current`: the digests of the tables
    and files it was drawn from, of its own files, and of the code), not by clock."""
    from .report import report_studies
    from .report.freshness import is_current

    if any(p.stats.get("rewritten", True) for p in plans):
        return False  # a table written by this command: not what the report was drawn from
    studies = [p.name for p in plans if p.name in report_studies()]
    return is_current(plans[0].study_dir.parent, reports_dir, studies)


def write_report(studies: list[str], data_dir: Path, reports_dir: Path) -> list[Path]:
    """Rebuild the report of ``studies`` and say where it is."""
    from .report import build_report, report_studies

    studies = [s for s in studies if s in report_studies()]  # `single` has no report section
    if not studies:
        return []
    written = build_report(data_dir, reports_dir, studies)  # under the report's lock
    log.info("report: %s (%d files written in %s)", reports_dir / "index.md", len(written),
             reports_dir)  # fmt: skip
    return written


# -- what a run gives ------------------------------------------------------------------------

REASONS = {
    "tumbling": "the tether rotates backwards through both verticals",
    "flipped": "the payload stays below the orbiter",
    "timeout": "no upward crossing of the local vertical within release.max_wait_orbits",
    "slack": "the tether's tension went negative: outside the rigid-tether model",
}


def run_summary(row: Any, replay_target: str | None = None) -> str:
    """A run's outcome as a user reads it: status (and why), the gains, the release time."""
    import math

    import tetherlift as tl

    rid, status, reason = row["run_id"], row["status"], row.get("status_reason") or ""
    if status == tl.FAILED and reason.startswith("environment: "):
        return (f"run {rid}: failed: {reason}\n  (a circumstance, not the run's result: "
                "not kept; the next command computes it again)")  # fmt: skip
    if status == tl.FAILED:
        return f"run {rid}: failed: {reason}"
    if status != tl.RELEASED:
        why = "; ".join(
            f"{part}: {REASONS[part]}" if part in REASONS else part for part in reason.split("; ")
        )
        return f"run {rid}: {status} ({why}); no release, no new orbit"
    e = row.get("orbit.eccentricity", 0.0)
    period_s = tl.InitialOrbit(float(row["orbit.perigee_radius_km"]), float(e or 0.0)).period_s
    t_s = float(row["release_time_s"])
    head = f"run {rid}: released"
    if tl.REENTRY in reason.split("; "):
        head += (
            f", but the payload falls back to the Earth: its new orbit's perigee radius, "
            f"{row['perigee_radius_after_km']:,.1f} km, is below the Earth's surface "
            f"({tl.EARTH_EQUATORIAL_RADIUS_KM:,.1f} km); the gains below are of an orbit it "
            "never completes"
        )
    lines = [
        head,
        f"  pitch rate at release delta  {row['delta']:.4f} n (units of the mean motion)",
        f"  apogee gain                  {row['apogee_gain_km']:,.1f} km (Ra2 - Ra, Eq. 12)",
        f"  semimajor-axis gain          {row['semimajor_axis_gain_km']:,.1f} km",
        f"  inclination change           {row['inclination_change_deg']:.4f} deg",
        f"  release time                 {t_s:,.0f} s ({t_s / period_s:.2f} orbits)",
    ]
    dep = row.get("deployment_end_s", math.nan)
    if dep == dep and dep > 0:  # not NaN: a deployment ran
        lines[-1] += f", {(t_s - dep) / period_s:.2f} orbits after deployment ended"
    margin = float(row.get("tension_margin", math.nan))
    if math.isfinite(margin):  # the rigid tether's (NaN for the flexible one)
        at_s = float(row.get("tension_margin_at_s", math.nan))
        lines.append(
            f"  slack margin                 {margin:.3f} at {at_s:,.0f} s (tension / 3 n^2 l m_r, "
            "past 1 % deployed)"
        )
    if replay_target:
        lines.append(f"  replay: python -m pipeline replay {replay_target}")
    return "\n".join(lines)


def show_runs(plan: Any) -> None:
    """Print each run of a (small) study with its result, and how to replay it."""
    from .execution.study import results
    from .sinks import sink_files

    frame = results(plan)
    print(f"{plan.name}: {plan.study_dir / 'metrics.parquet'}")
    for _, row in frame.iterrows():
        # The run's directory, not its id: the same run may be in other studies too.
        run_dir = plan.study_dir / "runs" / row["run_id"]
        target = str(run_dir) if (run_dir / sink_files(["rerun"])[0]).is_file() else None
        print(run_summary(row, target))


def show_failures(plan: Any, limit: int = 3) -> None:
    from .execution.study import results

    frame = results(plan)
    failed = frame[frame["status"] == "failed"]
    for _, row in failed.head(limit).iterrows():
        log.error("failed: run %s: %s", row["run_id"], row["status_reason"])
    log.error(
        "%d of %d run(s) failed; each has status=failed and its message in status_reason of %s",
        len(failed), len(frame), plan.study_dir / "metrics.parquet",
    )  # fmt: skip


# -- report and reproduce --------------------------------------------------------------------


def _paths(overrides: list[str], command: str) -> tuple[Path, Path]:
    """``paths.data`` and ``paths.reports`` of a command that takes only ``paths.*``."""
    from omegaconf import OmegaConf

    bad = [o for o in overrides if not o.startswith("paths.")]
    if bad:
        _fail(f"{command} takes only paths.data=DIR and paths.reports=DIR, got {bad[0]}")
    check_overrides(overrides)
    try:
        cfg = OmegaConf.to_container(compose(overrides), resolve=True)
    except hydra_errors() as exc:
        raise ConfigError(one_line(exc)) from None
    save_compositions()
    return Path(cfg["paths"]["data"]).expanduser(), Path(cfg["paths"]["reports"]).expanduser()


def report_command(args: list[str]) -> int:
    """``python -m pipeline report [STUDY ...]``: rebuild a report from the stored data."""
    from .report import STUDIES, run_report_cli

    if any(a in HELP_WORDS for a in args):
        print(REPORT_HELP.format(studies=", ".join(STUDIES)), end="")
        return 0
    studies, overrides = _split_words(args)
    data_dir, reports_dir = _paths(overrides, "report")
    refuse_committed_reports(reports_dir)
    return run_report_cli(studies, data_dir, reports_dir)


def reproduce_command(args: list[str]) -> int:
    """``python -m pipeline reproduce``: the paper's studies as configured, then the committed
    report rebuilt from them."""
    from .execution.study import plan_study
    from .report import STUDIES, build_report

    if any(a in HELP_WORDS for a in args):
        print(REPRODUCE_HELP.format(studies=", ".join(STUDIES)), end="")
        return 0
    flags, overrides = split_flags(args)
    if flags.multirun or flags.hydra:
        _fail("reproduce takes no --multirun or Hydra options")
    allowed = ("runner.", "runner=", "paths.data=", "paths.reports=", "hydra.")
    bad = [o for o in overrides if not o.startswith(allowed)]
    if bad:
        _fail(
            f"reproduce runs the paper's studies as configured; it takes only runner.* and "
            f"paths.*, got {bad[0]} (to explore, run +study=NAME {bad[0]})"
        )
    if not any(o.startswith("paths.reports=") for o in overrides):
        overrides = [*overrides, f"paths.reports={COMMITTED_REPORTS}"]
    plans = [plan_study(compose_plain(f"+study={s}", *overrides)) for s in STUDIES]
    with shared_workers(plans):
        failed = sum(execute(plan)["failed"] for plan in plans)
    data_dir, reports_dir = plans[0].study_dir.parent, plans[0].reports_dir
    written = build_report(data_dir, reports_dir, list(STUDIES))
    where = "reports/ (committed)" if _is_committed_reports(reports_dir) else str(reports_dir)
    log.info(
        "reproduce: %d files of %s rebuilt from %s; the index: %s",
        len(written), where, data_dir, reports_dir / "index.md",
    )  # fmt: skip
    if _is_committed_reports(reports_dir):
        log.info("reproduce: `git status reports` shows whether anything changed")
    _refresh_study_report(data_dir, reports_dir)
    if failed:
        log.error("reproduce: %d run(s) failed; see status_reason in the metrics tables", failed)
    return EXIT_RUN_FAILED if failed else 0


def _refresh_study_report(data_dir: Path, rebuilt: Path) -> None:
    """Rebuild the study commands' report (``DATA/reports``) when it was drawn from this data
    directory and no longer describes it: the studies ``reproduce`` ran may have replaced
    the tables it was drawn from, and a stale report must not be left to be read."""
    from .report import build_report
    from .report.freshness import has_rows, is_current, read

    other = Path(data_dir) / "reports"
    if other.resolve() == Path(rebuilt).resolve():
        return
    manifest = read(other)
    if manifest is None or manifest["data_dir"] != str(Path(data_dir).resolve()):
        return
    studies = [s for s in manifest["rendered"] if has_rows(data_dir, s)]
    if studies and not is_current(data_dir, other, studies):
        build_report(data_dir, other, studies)
        log.info("reproduce: %s rebuilt too (it was drawn from the tables replaced)",
                 other / "index.md")  # fmt: skip
