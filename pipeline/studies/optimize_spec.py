"""The ``study.optimize`` spec: its keys, defaults and checks, and the study's planned cases.

Apart from the optimizer's loop (:mod:`pipeline.studies.optimize`) so that planning a study
(:mod:`pipeline.studies.sweep`) checks a spec without importing the loop, which runs studies.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

import tetherlift as tl

from ..config.schema import ConfigError, build_case
from .dispersion import checked_distributions, sample_columns
from .sensitivity import parameter_bounds

WHERE = "study.optimize"
SPEC_KEYS = (
    "seed", "sampler", "batch", "objective", "percentile", "samples", "constraints",
    "dispersion", "designs",
)  # fmt: skip
DESIGN_KEYS = ("deployment", "parameters", "trials", "robust_trials", "dispersion", "start")
DEFAULTS = {"sampler": "tpe", "batch": 16, "objective": "apogee_gain_km", "percentile": 10,
            "samples": 16, "constraints": {}, "dispersion": {}}  # fmt: skip
SAMPLERS = ("tpe", "cmaes")
OBJECTIVES = ("nominal", "robust")
INFEASIBLE = -1e9  #: the value told for an infeasible trial (ranked last by any sampler)


def _integer(where: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ConfigError(f"{where} must be an integer >= {minimum}, got {value!r}")
    return value


def _distributions(where: str, given: Any) -> dict:
    """A dispersion given to the optimizer (its distributions, nested or dotted, bare or under
    ``distributions``), checked and by dotted key: a design's own then replace the shared ones
    key by key."""
    if given is None:
        return {}
    if not isinstance(given, Mapping):
        raise ConfigError(f"{where} must be a mapping of distributions, got {given!r}")
    if "distributions" in given:
        where, given = f"{where}.distributions", given["distributions"]
        if not isinstance(given, Mapping):
            raise ConfigError(f"{where} must be a mapping of distributions, got {given!r}")
    return checked_distributions(where, given) if given else {}


def validate_spec(spec: Any, base: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The spec with its defaults, checked (and each design's nominal built when ``base``,
    the run sections, is given); bad input raises a one-line ConfigError."""
    if not isinstance(spec, Mapping):
        raise ConfigError(f"{WHERE} must be a mapping, got {spec!r}")
    unknown = sorted(set(spec) - set(SPEC_KEYS))
    if unknown:
        raise ConfigError(f"{WHERE}: unknown key {unknown[0]!r} (known: {', '.join(SPEC_KEYS)})")
    out = {**DEFAULTS, **spec}
    _integer(f"{WHERE}.seed", out.get("seed"), 0)
    if out["sampler"] not in SAMPLERS:
        raise ConfigError(f"{WHERE}.sampler must be one of {', '.join(SAMPLERS)}, got "
                          f"{out['sampler']!r}")  # fmt: skip
    _integer(f"{WHERE}.batch", out["batch"], 1)
    _integer(f"{WHERE}.samples", out["samples"], 2)
    if out["objective"] not in tl.METRIC_NAMES or out["objective"] == "taut":
        raise ConfigError(f"{WHERE}.objective: unknown metric {out['objective']!r}")
    p = out["percentile"]
    if isinstance(p, bool) or not isinstance(p, int | float) or not 0 <= p <= 100:
        raise ConfigError(f"{WHERE}.percentile must be in [0, 100], got {p!r}")
    out["constraints"] = _constraints(out["constraints"])
    shared = _distributions(f"{WHERE}.dispersion", out["dispersion"])
    designs = out.get("designs")
    if not isinstance(designs, Mapping) or not designs:
        raise ConfigError(f"{WHERE}.designs must be a non-empty mapping of named designs")
    checked = {}
    for name, design in designs.items():
        where = f"{WHERE}.designs.{name}"
        if not isinstance(design, Mapping):
            raise ConfigError(f"{where} must be a mapping, got {design!r}")
        bad = sorted(set(design) - set(DESIGN_KEYS))
        if bad:
            raise ConfigError(f"{where}: unknown key {bad[0]!r} (known: {', '.join(DESIGN_KEYS)})")
        deployment = design.get("deployment")
        if deployment is not None and not isinstance(deployment, Mapping):
            raise ConfigError(f"{where}.deployment must be a mapping, got {deployment!r}")
        d = {
            "deployment": dict(deployment) if deployment is not None else None,
            "parameters": parameter_bounds(design.get("parameters"), f"{where}.parameters"),
            "trials": _integer(f"{where}.trials", design.get("trials", 0), 0),
            "robust_trials": _integer(f"{where}.robust_trials", design.get("robust_trials", 0), 0),
            "start": _starts(f"{where}.start", design.get("start"), design.get("parameters")),
            "distributions": {
                **shared, **_distributions(f"{where}.dispersion", design.get("dispersion"))
            },
        }  # fmt: skip
        if d["robust_trials"] and not d["distributions"]:
            raise ConfigError(
                f"{where}.robust_trials: a robust optimization needs a dispersion "
                f"({WHERE}.dispersion or {where}.dispersion)"
            )
        if base is not None:
            nominal = _midpoint(d)
            try:
                run = build_case(_run_sections(base, d, nominal)).run_config()
                if d["robust_trials"]:  # what a nominal of null cannot give (a relative std)
                    sample_columns({**_dispersion(out, d), "n": 1}, run, f"{where}.dispersion")
            except ConfigError as exc:
                raise ConfigError(f"{where} (at the middle of its bounds): {exc}") from None
        checked[str(name)] = d
    out["designs"] = checked
    return out


def _starts(where: str, given: Any, parameters: Any) -> list[dict[str, float]]:
    """The trials to begin with (each a value for every parameter, within its bounds)."""
    if given is None:
        return []
    bounds = parameter_bounds(parameters, where)
    if not isinstance(given, list | tuple):
        raise ConfigError(f"{where} must be a list of {{key: value}} points, got {given!r}")
    out = []
    for i, point in enumerate(given):
        if not isinstance(point, Mapping) or set(point) != set(bounds):
            raise ConfigError(f"{where}[{i}] must give exactly {', '.join(bounds)}")
        for key, value in point.items():
            low, high = bounds[key]
            if (
                isinstance(value, bool)
                or not isinstance(value, int | float)
                or not (low <= value <= high)
            ):
                raise ConfigError(f"{where}[{i}].{key} must be in [{low:g}, {high:g}], got "
                                  f"{value!r}")  # fmt: skip
        out.append({k: float(v) for k, v in point.items()})
    return out


def _constraints(given: Any) -> dict[str, tuple[float, float]]:
    if not isinstance(given, Mapping):
        raise ConfigError(f"{WHERE}.constraints must be a mapping metric: [low, high]")
    out = {}
    for metric, bounds in given.items():
        where = f"{WHERE}.constraints.{metric}"
        if metric not in tl.METRIC_NAMES:
            raise ConfigError(f"{where}: unknown metric {metric!r}")
        if not isinstance(bounds, list | tuple) or len(bounds) != 2:
            raise ConfigError(f"{where} must be [low, high] (null: open), got {bounds!r}")
        low, high = (-math.inf if bounds[0] is None else bounds[0],
                     math.inf if bounds[1] is None else bounds[1])  # fmt: skip
        for value in (low, high):
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ConfigError(f"{where} must be numbers or null, got {bounds!r}")
        out[str(metric)] = (float(low), float(high))
    return out


def _midpoint(design: Mapping[str, Any]) -> dict[str, float]:
    return {k: 0.5 * (lo + hi) for k, (lo, hi) in design["parameters"].items()}


def _run_sections(base: Mapping[str, Any], design: Mapping[str, Any], values: Mapping) -> dict:
    """The run sections of a trial: the base, the design's deployment section, the values."""
    from ..config.schema import set_dotted

    tree = {section: dict(v) for section, v in base.items()}
    if design["deployment"] is not None:
        tree["deployment"] = dict(design["deployment"])
    for dotted, value in values.items():
        set_dotted(tree, dotted, value)
    return tree


def _dispersion(spec: Mapping[str, Any], design: Mapping[str, Any]) -> dict[str, Any]:
    return {"n": spec["samples"], "seed": spec["seed"], "distributions": design["distributions"]}


def planned_cases(
    spec: Mapping[str, Any],
    base: Mapping[str, Any],
    cases: list[Mapping[str, Any]],
    sweep_keys: Iterable[str] = (),
) -> list[dict[str, Any]]:
    """The hook of :func:`pipeline.studies.sweep.expand_study`: the spec is checked (so that a typo
    fails before anything runs) and the study's plan is its nominal case; the trials are
    added by :func:`run_optimization`."""
    if list(sweep_keys):
        raise ConfigError(f"{WHERE}: an optimization takes no study.sweep")
    validate_spec(spec, base)
    return [dict(c) for c in cases]
