"""Command line.

    python -m pipeline +study=NAME [KEY=VALUE ...]    run a study (Hydra; --multirun works)
    python -m pipeline report [STUDY ...] [paths.*=...] rebuild the report from stored data
    python -m pipeline replay RUN_ID_OR_PATH          open a run's Rerun recording

Exit status: 0 on success, 2 on bad input (nothing is written), 3 when a run failed.
"""

from __future__ import annotations

import functools
import itertools
import logging
import re
import sys
from pathlib import Path
from typing import Any

from .errors import EXIT_BAD_INPUT, EXIT_RUN_FAILED

CONF_DIR = Path(__file__).resolve().parent.parent / "conf"
log = logging.getLogger("pipeline")


def _one_line(exc: BaseException) -> str:
    """Hydra's multi-line composition errors, as one line."""
    text = str(exc)
    missing = re.search(r"Could not find '([^']+)/([^']+)'", text)
    if missing:
        group, name = missing.groups()
        options = re.findall(r"^\t(\S+)$", text, flags=re.M)
        hint = f" (available: {', '.join(options)})" if options else ""
        return f"unknown {group} {name!r}{hint}"
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    lines = [ln for ln in lines if not ln.startswith(("To append", "object_type", "Set the env"))]
    return "; ".join(lines) or type(exc).__name__


def _fail(message: str) -> None:
    print(f"error: {message}", file=sys.stderr)
    raise SystemExit(EXIT_BAD_INPUT)


def _compose(overrides: list[str]):
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    register_plugin_configs()
    if GlobalHydra.instance().is_initialized():  # inside the Hydra task
        return compose(config_name="config", overrides=overrides)
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name="config", overrides=overrides)


#: Config groups whose option is a choice of type, and the key that names the type.
CHOICE_GROUPS = {"deployment": "scheme", "integrator": "engine", "release": "mode"}


@functools.cache
def group_options(group: str) -> dict[str, str]:
    """``{type name: option}`` of a choice group: its YAML files (``conf/integrator/fast.yaml``
    holds ``engine: heyoka``) and the generated options of plug-in schemes."""
    import yaml

    key = CHOICE_GROUPS[group]
    options: dict[str, str] = {}
    for path in sorted((CONF_DIR / group).glob("*.yaml")):
        node = yaml.safe_load(path.read_text()) or {}
        options.setdefault(str(node.get(key)), path.stem)
        options.setdefault(path.stem, path.stem)
    if group == "deployment":
        for name in plugin_schemes():
            options.setdefault(name, name)
    return options


def plugin_schemes() -> list[str]:
    """Registered schemes that have no YAML file in ``conf/deployment/``."""
    import tetherlift as tl

    files = {p.stem for p in (CONF_DIR / "deployment").glob("*.yaml")}
    return [name for name in tl.SCHEMES if name not in files]


@functools.cache
def register_plugin_configs() -> None:
    """Give every plug-in scheme a ``deployment`` group option (Hydra's ConfigStore): its
    fields with their defaults (``???`` where it has none)."""
    from hydra.core.config_store import ConfigStore

    import tetherlift as tl
    from tetherlift.validation import field_specs

    store = ConfigStore.instance()
    for name in plugin_schemes():
        fields = {
            k: "???" if f.required else f.default for k, f in field_specs(tl.SCHEMES[name]).items()
        }
        store.store(group="deployment", name=name, node={"scheme": name, **fields})


CHOICE_OVERRIDE = re.compile(r"^(deployment\.scheme|integrator\.engine|release\.mode)=([\w.-]+)$")
SWEEP_OVERRIDE = re.compile(r"^(study\.sweep\.[\w.]+)=(.*)$", re.S)


def normalize_overrides(overrides: list[str]) -> list[str]:
    """Let the command line say what a user means.

    - ``deployment.scheme=NAME`` (``integrator.engine=``, ``release.mode=``) selects the group
      option of that type, ``deployment=NAME``, so that its own fields come with it (the
      uniform scheme's ``rate_mps`` does not follow the user to a two-rate scheme);
    - a sweep leaf can be replaced by a value of another shape: ``study.sweep.K=[5, 10]`` on a
      leaf that holds a range ``{start, stop, step}`` would make Hydra *merge* a list into a
      mapping, which fails; such an override becomes ``~study.sweep.K`` then
      ``+study.sweep.K=[5, 10]``.
    """
    from omegaconf import OmegaConf

    overrides = [_quote_home(_choice_override(o)) for o in overrides]
    plain = [o for o in overrides if not SWEEP_OVERRIDE.match(o)]
    sweeps = [o for o in overrides if SWEEP_OVERRIDE.match(o)]
    if not sweeps:
        return list(overrides)
    base = _compose(plain)
    out = list(plain)
    for override in sweeps:
        key, value = SWEEP_OVERRIDE.match(override).groups()
        if OmegaConf.select(base, key, default=None) is None:
            out.append(override)  # not there: let Hydra say so
        else:
            out += [f"~{key}", f"+{key}={value}"]
    return out


HOME_PATH_OVERRIDE = re.compile(r"^(\+{0,2}paths\.\w+)=(~[^'\"]*)$")


def _quote_home(override: str) -> str:
    """``paths.data=~/d``: Hydra's grammar reads a bare ``~`` as a deletion; quote it."""
    match = HOME_PATH_OVERRIDE.match(override)
    return f'{match[1]}="{match[2]}"' if match else override


def _choice_override(override: str) -> str:
    match = CHOICE_OVERRIDE.match(override)
    if not match:
        return override
    key, value = match.groups()
    group = key.partition(".")[0]
    option = group_options(group).get(value)
    return f"{group}={option}" if option else override  # unknown: validation names it


def compose_plain(*overrides: str) -> dict:
    """The config the command line would compose for these overrides, as plain containers."""
    from omegaconf import OmegaConf

    cfg = _compose(normalize_overrides(list(overrides)))
    return OmegaConf.to_container(cfg, resolve=True)


def _precheck(argv: list[str]) -> list[str]:
    """Compose every job the arguments describe before Hydra starts, so that a typo fails
    with one line and exit status 2, having written nothing. Returns the normalized
    overrides, for Hydra."""
    overrides = [a for a in argv if not a.startswith("-")]
    multirun = any(a in ("-m", "--multirun") for a in argv)
    try:
        overrides = normalize_overrides(overrides)
        jobs = multirun_jobs(overrides) if multirun else [overrides]
        for job in jobs:
            cfg = _compose(list(job))
            if not (cfg.get("study") or {}).get("name"):
                _fail("no study given: add +study=NAME (see conf/study/)")
            _PLANNED[tuple(job)] = _plans(cfg, list(job))
    except SystemExit:
        raise
    except Exception as exc:
        _fail(_one_line(exc))
    return overrides


def multirun_jobs(overrides: list[str]) -> list[list[str]]:
    """The jobs of ``--multirun``: the product of the sweep overrides' values, as Hydra's basic
    sweeper makes them (public parser API)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    axes = []
    for override in OverridesParser.create().parse_overrides(overrides):
        if override.is_sweep_override():
            key = override.get_key_element()
            axes.append([f"{key}={value}" for value in override.sweep_string_iterator()])
        else:
            axes.append([override.input_line])
    return [list(job) for job in itertools.product(*axes)]


_PLANNED: dict[tuple[str, ...], list[Any]] = {}  # plans the precheck validated, by overrides


def _plans(cfg, overrides: list[str]) -> list[Any]:
    """The validated plans of a composed config (``all`` expands into its studies)."""
    from omegaconf import OmegaConf

    from .config import ConfigError
    from .study import plan_study

    container = OmegaConf.to_container(cfg, resolve=True)
    includes = container["study"].get("includes")
    try:
        if not includes:
            return [plan_study(container)]
        rest = [o for o in overrides if not o.lstrip("+~").startswith("study")]
        return [
            plan_study(OmegaConf.to_container(_compose([f"+study={n}", *rest]), resolve=True))
            for n in includes
        ]
    except ConfigError as exc:
        _fail(str(exc))
    raise AssertionError("unreachable")


def _report_is_current(plans: list[Any], reports_dir: Path) -> bool:
    """Nothing new since the report was last built from these studies' tables."""
    index = reports_dir / "index.md"
    if not index.is_file() or any(p.stats.get("rewritten", True) for p in plans):
        return False
    newest = max((p.study_dir / "metrics.parquet").stat().st_mtime for p in plans)
    return index.stat().st_mtime >= newest


def _report(studies: list[str], data_dir: Path, reports_dir: Path) -> None:
    from .locks import exclusive
    from .report import STUDIES, build_report

    studies = [s for s in studies if s in STUDIES]  # e.g. `single` has no report artefact
    if not studies:
        return
    with exclusive(reports_dir, f"report {reports_dir}"):  # two studies share its index
        written = build_report(data_dir, reports_dir, studies)
    log.info("report: %d files in %s", len(written), reports_dir)


def run_main(cfg) -> int:
    """The Hydra task: run the study (or each study of ``all``) and rebuild its report."""
    from hydra.core.hydra_config import HydraConfig

    from .study import run_plan

    overrides = list(HydraConfig.get().overrides.task)
    plans = _PLANNED.pop(tuple(overrides), None) or _plans(cfg, overrides)
    failed = 0
    for plan in plans:
        execute_plan = run_plan
        if (plan.config.get("study") or {}).get("optimize") is not None:  # an optimizer's loop
            from .optimize import run_optimization as execute_plan
        failed += execute_plan(plan)["failed"]
    if _report_is_current(plans, Path(cfg.paths.reports).expanduser()):
        log.info(
            "report: up to date in %s (python -m pipeline report rebuilds it)", cfg.paths.reports
        )
    else:
        _report(
            [p.name for p in plans],
            Path(cfg.paths.data).expanduser(),
            Path(cfg.paths.reports).expanduser(),
        )
    if failed:
        log.error("%d run(s) failed; see status_reason in metrics.parquet", failed)
    return EXIT_RUN_FAILED if failed else 0


def _hydra_entry(argv: list[str]) -> None:
    import hydra
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    codes: list[int] = []

    from .errors import Interrupted, PipelineError

    @hydra.main(config_path=str(CONF_DIR), config_name="config", version_base="1.3")
    def task(cfg) -> None:
        try:
            code = run_main(cfg)
        except PipelineError as exc:  # expected: one line, its exit status
            print(str(exc) if isinstance(exc, Interrupted) else f"error: {exc}", file=sys.stderr)
            code = exc.exit_status
        codes.append(code)
        if HydraConfig.get().mode != RunMode.MULTIRUN and code:
            raise SystemExit(code)

    sys.argv = [sys.argv[0], *argv]
    task()
    if any(codes):
        raise SystemExit(max(codes))


def _split_words(args: list[str]) -> tuple[list[str], list[str]]:
    words = [a for a in args if "=" not in a]
    return words, [a for a in args if "=" in a]


def main(argv: list[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    if argv and argv[0] == "replay":
        from .replay import main as replay_main

        raise SystemExit(replay_main(argv[1:]))
    if argv and argv[0] == "report":
        from .report import run_report_cli

        studies, overrides = _split_words(argv[1:])
        try:
            cfg = _compose(overrides)
        except Exception as exc:
            _fail(_one_line(exc))
        raise SystemExit(
            run_report_cli(
                studies, Path(cfg.paths.data).expanduser(), Path(cfg.paths.reports).expanduser()
            )
        )
    if argv and not argv[0].startswith("-") and "=" not in argv[0]:
        _fail(f"unknown command {argv[0]!r} (commands: report, replay; or +study=NAME)")
    overrides = _precheck(argv)
    _hydra_entry([a for a in argv if a.startswith("-")] + overrides)


if __name__ == "__main__":
    main()
