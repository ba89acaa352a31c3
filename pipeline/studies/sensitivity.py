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
order) and gives the estimators; the bootstrap intervals are SALib's, computed in bounded memory
(:func:`sobol_indices`). Each sample is an ordinary run of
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

from ..config.plan import CaseColumns
from ..config.schema import ConfigError, build_case, check_key, flatten, set_dotted
from .dispersion import round_significant

WHERE = "study.sensitivity"
SPEC_KEYS = ("n", "seed", "bootstrap", "confidence", "outputs", "parameters")
DEFAULTS = {"bootstrap": 1000, "confidence": 0.95}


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
    for dotted, bounds in flatten(given).items():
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


def runs_per_case(spec: Mapping[str, Any]) -> int:
    """``N (D + 2)``: the runs the spec samples for each case of the study."""
    checked = validate_spec(spec)
    return checked["n"] * (len(checked["parameters"]) + 2)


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
    return round_significant(x)


def sobol_cases(
    spec: Mapping[str, Any],
    base: Mapping[str, Any],
    cases: list[Mapping[str, Any]],
    sweep_keys: Iterable[str] = (),
) -> CaseColumns:
    """The hook of :func:`pipeline.studies.sweep.expand_study`: every case of ``study.cases`` (or
    the base config alone) with the Sobol' samples over it (sampled values override the case's)."""
    checked = validate_spec(spec)
    clash = [k for k in sweep_keys if k in checked["parameters"]]
    if clash:
        raise ConfigError(f"{WHERE}.parameters.{clash[0]}: {clash[0]} is also a sweep axis")
    names = list(checked["parameters"])
    x = sample_matrix(checked)
    samples = {name: x[:, j].copy() for j, name in enumerate(names)}
    blocks = []
    for i, case in enumerate(cases):
        tree = {section: dict(values) for section, values in base.items()}
        for dotted, value in case.items():
            check_key(f"study.cases[{i}]", dotted)
            set_dotted(tree, dotted, value)
        build_case(tree)  # the case itself is valid
        blocks.append((case, samples))
    return CaseColumns(blocks)


def outputs_in_sample_order(spec: Mapping[str, Any], frame: pd.DataFrame) -> pd.DataFrame:
    """The metrics of the spec's samples, row by row in SALib's order, matched on the
    parameter columns of the metrics table (NaN where a sample has no row or no value)."""
    checked = validate_spec(spec)
    names, outputs = list(checked["parameters"]), checked["outputs"]
    samples = sample_matrix(checked)
    missing = [c for c in names if c not in frame.columns]
    if missing:
        raise ValueError(f"the metrics table has no column {missing[0]!r}")
    # A row's parameter values as one key of their bytes (-0.0 made 0.0, as validation does):
    # a sort and a binary search, not a merge on D float columns (a copy of them all).
    width = np.dtype((np.void, 8 * len(names)))

    def keys(values: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(values + 0.0, dtype=np.float64).view(width).reshape(-1)

    table_keys = keys(frame[names].to_numpy(dtype=np.float64))
    order = np.argsort(table_keys, kind="stable")  # equal keys: the first row first
    ordered = table_keys[order]
    wanted = keys(samples)
    at = np.minimum(np.searchsorted(ordered, wanted), max(len(ordered) - 1, 0))
    found = ordered[at] == wanted if len(ordered) else np.zeros(len(wanted), dtype=bool)
    values = frame[outputs].to_numpy(dtype=np.float64, copy=True, na_value=np.nan)
    values[(frame["status"] != tl.RELEASED).to_numpy()] = np.nan
    matched = np.full((len(samples), len(outputs)), np.nan)
    matched[found] = values[order[at[found]]]
    return pd.DataFrame(np.column_stack([samples, matched]), columns=[*names, *outputs])


#: Values gathered at once by the bootstrap (about 32 MB of float64).
_GATHER_VALUES = 4_000_000


def sobol_indices(
    y: np.ndarray, d: int, resamples: int, confidence: float, seed: int
) -> dict[str, np.ndarray]:
    """First-order and total Sobol' indices of ``y`` with bootstrap half-widths: what SALib's
    ``sobol.analyze(..., calc_second_order=False)`` returns (``S1``, ``S1_conf``, ``ST``,
    ``ST_conf``), bit for bit, in memory that does not grow with the study.

    SALib draws an ``(N, resamples)`` index matrix and gathers the sample arrays through it about
    ``12 d`` times, each a new array of that size, growing with N. Here the same indices (the same
    generator, drawn a block of rows at a time, gives the same numbers) gather each sum's terms a
    block at a time, summed row after row as NumPy sums an axis, so every sum, index and interval is
    SALib's (``tests/pipeline/studies/test_sensitivity.py`` compares them exactly); ``y``'s variance
    over a resample is shared by the parameters, so it is summed once, not ``2 d`` times.

    Parameters
    ----------
    y : numpy.ndarray
        The outputs of ``N`` whole Saltelli groups in SALib's sample order, ``N (d + 2)``.
    d : int
        Number of parameters.
    resamples : int
        Bootstrap resamples.
    confidence : float
        Confidence level of the half-widths, in (0, 1).
    seed : int
        The bootstrap's seed (SALib draws from NumPy's global state when it is 0; here 0 is a
        seed like any other).
    """
    from SALib.analyze.sobol import first_order, total_order
    from scipy.stats import norm

    y = np.asarray(y, dtype=float)
    step = d + 2
    if y.ndim != 1 or y.size == 0 or y.size % step:
        raise ValueError(f"y must hold whole groups of {step} outputs, got shape {y.shape}")
    n = y.size // step
    y = (y - y.mean()) / y.std()
    a, b = y[0::step], y[step - 1 :: step]
    ab = np.stack([y[j + 1 :: step] for j in range(d)], axis=1)  # (n, d)
    out = {"S1": np.array([first_order(a, ab[:, j], b) for j in range(d)]),
           "ST": np.array([total_order(a, ab[:, j], b) for j in range(d)])}  # fmt: skip

    # The terms the estimators sum over a resample's rows: A (for the variance of [A; B]),
    # B (AB_j - A) (first order) and (A - AB_j)^2 (total), one row per sample group.
    terms = np.column_stack([a, b[:, None] * (ab - a[:, None]), (a[:, None] - ab) ** 2])
    rows_at_once = min(n, max(1, _GATHER_VALUES // (resamples * terms.shape[1])))

    def summed(source, total=None, then=None):
        """``source`` at every block's rows of the index matrix (``then`` applied in place),
        summed along the rows one after another (continuing ``total``), as NumPy reduces
        axis 0; the block is gathered after ``total`` in one buffer (no copy)."""
        draw = np.random.default_rng(seed).integers
        shape = (resamples, *source.shape[1:])
        buffer = np.empty((rows_at_once + 1, *shape))
        for start in range(0, n, rows_at_once):
            rows = draw(n, size=(min(rows_at_once, n - start), resamples))
            first = 0 if total is None else 1
            block = buffer[: first + len(rows)]
            if first:
                block[0] = total
            np.take(source, rows, axis=0, out=block[first:])
            if then is not None:
                then(block[first:])
            total = np.add.reduce(block, axis=0)
        return total

    lows, highs = [], []

    def spread(values):
        lows.append(values.min())
        highs.append(values.max())

    def deviation_squared(values):  # (x - mean)^2, as ** 2 computes it
        np.subtract(values, mean_y, out=values)
        np.square(values, out=values)

    sums = summed(terms, then=lambda block: spread(block[..., 0]))  # (resamples, 1 + 2 d)
    sum_y = summed(b, sums[:, 0], then=spread)  # np.r_[A[r], B[r]]: A's rows, then B's
    mean_y = sum_y / (2 * n)
    squares = summed(a, then=deviation_squared)
    var_y = summed(b, squares, then=deviation_squared) / (2 * n)
    tiny = np.finfo(float).eps
    value_range = max(highs) - min(lows)  # of np.r_[A[r], B[r]]
    z = norm.ppf(0.5 + confidence / 2)
    for name, column, scale in (("S1", 1, 1.0), ("ST", 1 + d, 0.5)):
        half_widths = []
        for j in range(d):
            estimates = np.zeros_like(var_y)  # SALib's, where y is constant or has no variance
            if value_range > tiny:
                np.divide(scale * (sums[:, column + j] / n), var_y, out=estimates,
                          where=var_y > tiny)  # fmt: skip
            half_widths.append(z * estimates.std(ddof=1) if value_range != 0.0 else 0.0)
        out[f"{name}_conf"] = np.array(half_widths)
    return out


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
                si = sobol_indices(
                    y[keep].ravel(), d, checked["bootstrap"], checked["confidence"],
                    checked["seed"],
                )  # fmt: skip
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


class SensitivityKind:
    """``study.sensitivity``: Saltelli samples over each case, analysed into Sobol' indices
    (:data:`pipeline.studies.STUDY_KINDS`)."""

    name = "sensitivity"
    report_section = "pipeline.report.sensitivity"

    def validate(self, spec: Any, base: Mapping[str, Any] | None = None) -> Any:
        return validate_spec(spec)

    def runs_per_case(self, spec: Any) -> int:
        return runs_per_case(spec)  # refused before a sample is drawn (SALib's is costly)

    def cases(self, spec, base, cases, sweep_keys=()) -> CaseColumns:
        return sobol_cases(spec, base, cases, sweep_keys=sweep_keys)

    def keys_set(self, spec: Any) -> dict[str, str]:
        return {k: f"study.sensitivity.parameters.{k}" for k in validate_spec(spec)["parameters"]}
