"""Global sensitivity: Sobol' indices of run metrics over ranges of run parameters
(``study.sensitivity``).

A spec is a mapping::

    n: 512                       # base samples N (a power of 2): N (D + 2) runs for D parameters
    seed: 20241214               # integer >= 0: the scrambled Sobol' sequence and the bootstrap
    bootstrap: 1000              # resamples for the confidence intervals
    confidence: 0.95
    outputs: [apogee_gain_km, inclination_change_deg, release_time_s]   # metrics (tl.METRIC_NAMES)
    parameters:                  # dotted run-config key (or nested): [low, high], uniform
      deployment.rate_mps: [5.0, 25.0]
      initial.roll_deg: [-20.0, 20.0]

SALib draws the samples (Saltelli's scheme on a scrambled Sobol' sequence, first and total
order) and computes the indices with bootstrap intervals. Each sample is an ordinary run of
the study (cached, resumable, executed by the runner); the analysis reads the metrics table
back and matches rows to samples by their parameter values. A sample whose run gives no
value (not released) drops its whole Saltelli group (the estimator needs all of it); the
report says how many.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
import pandas as pd

import tetherlift as tl

from .config import ConfigError, build_case, check_key, set_dotted
from .dispersion import _round

WHERE = "study.sensitivity"
SPEC_KEYS = ("n", "seed", "bootstrap", "confidence", "outputs", "parameters")
DEFAULTS = {"bootstrap": 1000, "confidence": 0.95}


def _leaves(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in tree.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(_leaves(value, dotted + "."))
        else:
            out[dotted] = value
    return out


def _number(where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"{where} must be a finite number, got {value!r}")
    return float(value)


def parameter_bounds(
    given: Any, where: str = f"{WHERE}.parameters"
) -> dict[str, tuple[float, float]]:
    """``{dotted key: (low, high)}`` of a mapping of numeric run-config keys to ``[low, high]``
    (nested or dotted); bad input raises a one-line ConfigError. Shared with the optimizer."""
    if not isinstance(given, Mapping) or not given:
        raise ConfigError(f"{where} must be a non-empty mapping of keys to [low, high]")
    out = {}
    for dotted, bounds in _leaves(given).items():
        here = f"{where}.{dotted}"
        if check_key(here, dotted).kind not in (float, int):
            raise ConfigError(f"{here}: {dotted} is not a number")
        if not isinstance(bounds, list | tuple) or len(bounds) != 2:
            raise ConfigError(f"{here} must be [low, high], got {bounds!r}")
        low, high = (_number(here, b) for b in bounds)
        if not high > low:
            raise ConfigError(f"{here}: high must be > low, got [{low:g}, {high:g}]")
        out[dotted] = (low, high)
    return out


def validate_spec(spec: Any) -> dict[str, Any]:
    """The spec with defaults, checked; bad input raises a one-line ConfigError."""
    if not isinstance(spec, Mapping):
        raise ConfigError(f"{WHERE} must be a mapping, got {spec!r}")
    unknown = sorted(set(spec) - set(SPEC_KEYS))
    if unknown:
        raise ConfigError(f"{WHERE}: unknown key {unknown[0]!r} (known: {', '.join(SPEC_KEYS)})")
    spec = {**DEFAULTS, **spec}
    n = spec.get("n")
    if isinstance(n, bool) or not isinstance(n, int) or n < 2 or n & (n - 1):
        raise ConfigError(f"{WHERE}.n must be a power of 2 >= 2 (Sobol' sequence), got {n!r}")
    for key, minimum in (("seed", 0), ("bootstrap", 10)):
        value = spec.get(key)
        if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
            raise ConfigError(f"{WHERE}.{key} must be an integer >= {minimum}, got {value!r}")
    confidence = _number(f"{WHERE}.confidence", spec["confidence"])
    if not 0 < confidence < 1:
        raise ConfigError(f"{WHERE}.confidence must be in (0, 1), got {confidence!r}")
    outputs = spec.get("outputs")
    if not isinstance(outputs, list | tuple) or not outputs:
        raise ConfigError(f"{WHERE}.outputs must be a non-empty list of metric names")
    for name in outputs:
        if name not in tl.METRIC_NAMES:
            raise ConfigError(
                f"{WHERE}.outputs: unknown metric {name!r} (known: {', '.join(tl.METRIC_NAMES)})"
            )
    return {
        **spec,
        "outputs": list(outputs),
        "parameters": parameter_bounds(spec.get("parameters")),
        "confidence": confidence,
    }


def problem(spec: Mapping[str, Any]) -> dict[str, Any]:
    """SALib's problem definition of a validated spec."""
    bounds = spec["parameters"]
    return {
        "num_vars": len(bounds),
        "names": list(bounds),
        "bounds": [list(b) for b in bounds.values()],
    }


def sample_matrix(spec: Mapping[str, Any]) -> np.ndarray:
    """The ``N (D + 2)`` samples (rows), values rounded to 12 significant digits (run ids are
    the same on every machine)."""
    import warnings

    from SALib.sample import sobol

    spec = validate_spec(spec)
    with warnings.catch_warnings():  # SALib warns about its own convergence properties
        warnings.simplefilter("ignore")
        x = sobol.sample(problem(spec), spec["n"], calc_second_order=False, seed=spec["seed"])
    return np.vectorize(_round)(x)


def sobol_cases(
    spec: Mapping[str, Any],
    base: Mapping[str, Any],
    cases: list[Mapping[str, Any]],
    sweep_keys: Iterable[str] = (),
) -> list[dict[str, Any]]:
    """The hook of :func:`pipeline.sweep.expand_study`: every case of ``study.cases`` (or the
    base config alone) with the Sobol' samples over it (sampled values override the case's)."""
    checked = validate_spec(spec)
    clash = [k for k in sweep_keys if k in checked["parameters"]]
    if clash:
        raise ConfigError(f"{WHERE}.parameters.{clash[0]}: {clash[0]} is also a sweep axis")
    names = list(checked["parameters"])
    samples = [dict(zip(names, row, strict=True)) for row in sample_matrix(checked).tolist()]
    out = []
    for i, case in enumerate(cases):
        tree = {section: dict(values) for section, values in base.items()}
        for dotted, value in case.items():
            check_key(f"study.cases[{i}]", dotted)
            set_dotted(tree, dotted, value)
        build_case(tree)  # the case itself is valid
        out += [{**case, **sample} for sample in samples]
    return out


def outputs_in_sample_order(spec: Mapping[str, Any], frame: pd.DataFrame) -> pd.DataFrame:
    """The metrics of the spec's samples, row by row in SALib's order, matched on the
    parameter columns of the metrics table (NaN where a sample has no row or no value)."""
    checked = validate_spec(spec)
    names = list(checked["parameters"])
    samples = pd.DataFrame(sample_matrix(checked), columns=names)
    missing = [c for c in names if c not in frame.columns]
    if missing:
        raise ValueError(f"the metrics table has no column {missing[0]!r}")
    table = frame[[*names, *checked["outputs"]]].copy()
    table.loc[frame["status"] != tl.RELEASED, checked["outputs"]] = np.nan
    table = table.drop_duplicates(names)
    return samples.merge(table, on=names, how="left", validate="many_to_one")


def analyze(spec: Mapping[str, Any], frame: pd.DataFrame) -> dict[str, Any]:
    """First-order and total Sobol' indices with bootstrap intervals, per output.

    Returns
    -------
    dict
        ``{"parameters": [...], "n": N, "runs": ..., "outputs": {metric: {"S1": [...],
        "S1_conf": [...], "ST": [...], "ST_conf": [...], "groups_used": k,
        "groups_dropped": j}}}``; the intervals are half-widths at ``confidence``.
    """
    import warnings

    from SALib.analyze import sobol

    checked = validate_spec(spec)
    names = list(checked["parameters"])
    d = len(names)
    ordered = outputs_in_sample_order(checked, frame)
    result: dict[str, Any] = {
        "parameters": names,
        "bounds": {k: list(v) for k, v in checked["parameters"].items()},
        "n": checked["n"],
        "runs": len(ordered),
        "confidence": checked["confidence"],
        "bootstrap": checked["bootstrap"],
        "outputs": {},
    }
    for metric in checked["outputs"]:
        y = ordered[metric].to_numpy(dtype=float).reshape(-1, d + 2)  # Saltelli groups
        keep = np.all(np.isfinite(y), axis=1)
        entry: dict[str, Any] = {
            "groups_used": int(keep.sum()),
            "groups_dropped": int((~keep).sum()),
        }
        if keep.sum() >= 2 and np.ptp(y[keep]) > 0:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                si = sobol.analyze(
                    problem(checked),
                    y[keep].ravel(),
                    calc_second_order=False,
                    num_resamples=checked["bootstrap"],
                    conf_level=checked["confidence"],
                    seed=checked["seed"],
                )
            entry.update({k: [float(v) for v in si[k]] for k in ("S1", "S1_conf", "ST", "ST_conf")})
        result["outputs"][metric] = entry
    return result


def dominance_sentence(metric_label: str, names: list[str], entry: Mapping[str, Any]) -> str:
    """One sentence saying what drives ``metric_label``: the parameters by total index, and
    whether interactions matter (total well above first order)."""
    if "ST" not in entry:
        return f"{metric_label}: no indices (too few complete sample groups)."
    st, s1 = np.asarray(entry["ST"]), np.asarray(entry["S1"])
    order = np.argsort(-st)
    lead = order[0]
    parts = [f"**{names[lead]}** dominates (ST = {st[lead]:.2f}, S1 = {s1[lead]:.2f})"]
    others = [i for i in order[1:] if st[i] >= 0.05]
    if others:
        parts.append("then " + ", ".join(f"{names[i]} (ST = {st[i]:.2f})" for i in others[:3]))
    negligible = [names[i] for i in order if st[i] < 0.01]
    if negligible:
        parts.append("negligible (ST < 0.01): " + ", ".join(negligible))
    interaction = float(np.sum(st) - np.sum(s1))
    text = f"{metric_label}: " + "; ".join(parts)
    if interaction > 0.1:
        text += f"; interactions matter (sum ST - sum S1 = {interaction:.2f})"
    return text + "."
