"""Monte Carlo dispersion: sampled cases around a nominal run (``study.dispersion``).

A dispersion spec is a mapping::

    n: 2000                      # samples (>= 1)
    seed: 20240601               # integer >= 0: same seed, same samples, same run ids
    valley_threshold_km: 780.0   # read by the report (P[apogee gain < threshold]); optional
    distributions:               # nested like the run config (or dotted keys)
      deployment:
        rate_mps: {dist: normal, std_rel: 0.02}   # 2 % (1 sigma) around the nominal rate
      initial:
        pitch_deg: {dist: normal, std: 1.0}       # mean: the nominal value unless given
        roll_deg: {dist: uniform, low: -2.0, high: 2.0}

Distributions: ``normal`` with ``mean`` (default: the nominal value) and exactly one of ``std``
or ``std_rel`` (times ``|nominal|``); ``uniform`` with ``low``/``high`` or
``low_rel``/``high_rel`` (``nominal * (1 + x)``). Each key draws from its own stream,
``numpy.random.default_rng([seed, sha256(key)])``: adding a key leaves the others' samples
unchanged, and the first ``n`` samples of a larger ``n`` are the samples of ``n``, so growing
a study reuses every cached run. Values are rounded to 12 significant digits, so run ids are
the same on every machine (with the same NumPy distribution algorithms: NumPy does not promise
``Generator`` streams across its versions).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from ..config.plan import CaseColumns
from ..config.schema import ConfigError, build_case, check_key, flatten, set_dotted

WHERE = "study.dispersion"
SPEC_KEYS = ("n", "seed", "valley_threshold_km", "distributions")
PARAMS = {"normal": {"mean", "std", "std_rel"}, "uniform": {"low", "high", "low_rel", "high_rel"}}
SIGNIFICANT_DIGITS = 12


def _number(where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"{where} must be a finite number, got {value!r}")
    return float(value)


def _integer(where: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ConfigError(f"{where} must be an integer >= {minimum}, got {value!r}")
    return value


def _leaves(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Dotted key -> distribution; a distribution is a mapping with a ``dist`` entry."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, Mapping) and "dist" not in value:
            out.update(_leaves(value, dotted + "."))
        else:
            out[dotted] = value
    return out


def distributions(spec: Mapping[str, Any], where: str = WHERE) -> dict[str, Mapping[str, Any]]:
    """The spec's distributions by dotted run-config key, validated (targets, shapes, values)."""
    given = spec.get("distributions")
    if not isinstance(given, Mapping) or not given:
        raise ConfigError(f"{where}.distributions must be a non-empty mapping, got {given!r}")
    return checked_distributions(f"{where}.distributions", given)


def checked_distributions(where: str, given: Mapping[str, Any]) -> dict[str, Mapping[str, Any]]:
    """``given`` (nested like the run config, or dotted keys) by dotted key, each distribution
    checked: a numeric run-config key, a known distribution with its parameters, and values
    that need no nominal (a negative ``std``, ``high < low``); ``where`` names ``given``."""
    out = {}
    for dotted, dist in _leaves(given).items():
        here = f"{where}.{dotted}"
        if check_key(here, dotted).kind is not float:
            raise ConfigError(f"{here}: {dotted} is not a number and cannot be dispersed")
        if not isinstance(dist, Mapping):
            raise ConfigError(f"{here} must be a mapping {{dist: ..., ...}}, got {dist!r}")
        name = dist.get("dist")
        if name not in PARAMS:
            raise ConfigError(f"{here}.dist must be one of {', '.join(PARAMS)}, got {name!r}")
        allowed = PARAMS[name]
        unknown = sorted(set(dist) - allowed - {"dist"})
        if unknown:
            raise ConfigError(
                f"{here}: unknown parameter {unknown[0]!r} of a {name} distribution "
                f"(known: {', '.join(sorted(allowed))})"
            )
        for parameter in sorted(allowed & set(dist)):
            _number(f"{here}.{parameter}", dist[parameter])
        if name == "normal":
            if ("std" in dist) == ("std_rel" in dist):
                raise ConfigError(
                    f"{here}: a normal distribution needs exactly one of std, std_rel"
                )
            spread = "std" if "std" in dist else "std_rel"
            if dist[spread] < 0:
                raise ConfigError(f"{here}.{spread} must be >= 0, got {dist[spread]!r}")
        else:
            absolute, relative = {"low", "high"} & set(dist), {"low_rel", "high_rel"} & set(dist)
            if len(absolute) + len(relative) != 2 or (absolute and relative):
                raise ConfigError(
                    f"{here}: a uniform distribution needs low, high or low_rel, high_rel"
                )
            low, high = ("low", "high") if absolute else ("low_rel", "high_rel")
            if dist[high] < dist[low]:
                raise ConfigError(
                    f"{here}.{high} must be >= {low}, got {low}={dist[low]!r} {high}={dist[high]!r}"
                )
        out[dotted] = dist
    return out


def validate_spec(
    spec: Mapping[str, Any], where: str = WHERE
) -> tuple[int, int, dict[str, Mapping[str, Any]]]:
    """``(n, seed, distributions)`` of a spec; bad input raises a one-line ConfigError."""
    if not isinstance(spec, Mapping):
        raise ConfigError(f"{where} must be a mapping, got {spec!r}")
    unknown = sorted(set(spec) - set(SPEC_KEYS))
    if unknown:
        raise ConfigError(f"{where}: unknown key {unknown[0]!r} (known: {', '.join(SPEC_KEYS)})")
    n = _integer(f"{where}.n", spec.get("n"), 1)
    seed = _integer(f"{where}.seed", spec.get("seed"), 0)
    threshold = spec.get("valley_threshold_km")
    if threshold is not None:
        _number(f"{where}.valley_threshold_km", threshold)
    return n, seed, distributions(spec, where)


def _key_stream(seed: int, dotted: str) -> np.random.Generator:
    """One generator per (seed, key): independent of the other keys and of their order."""
    digest = hashlib.sha256(dotted.encode()).digest()
    return np.random.default_rng([seed, int.from_bytes(digest[:8], "little")])


def uses_nominal(dist: Mapping[str, Any]) -> bool:
    """Whether a distribution's samples depend on the key's nominal value (the base run's):
    a normal without ``mean`` or with ``std_rel``, a uniform with ``low_rel``/``high_rel``
    (as :func:`_draw` reads them)."""
    if dist.get("dist") == "normal":
        return "mean" not in dist or "std_rel" in dist
    return "low" not in dist


def _draw(where: str, dist: Mapping[str, Any], nominal: Any, n: int, rng) -> np.ndarray:
    """``n`` values of a distribution checked by :func:`checked_distributions`."""

    def nominal_value(instead: str) -> float:
        if nominal is None:
            raise ConfigError(f"{where}: the nominal value is null; give {instead}")
        return float(nominal)

    if dist["dist"] == "normal":
        mean = float(dist["mean"]) if "mean" in dist else nominal_value("mean")
        if "std" in dist:
            std = float(dist["std"])
        else:
            std = float(dist["std_rel"]) * abs(nominal_value("std"))
        return rng.normal(mean, std, size=n)
    if "low" in dist:
        low, high = float(dist["low"]), float(dist["high"])
    else:
        base = nominal_value("low, high")
        low_rel, high_rel = float(dist["low_rel"]), float(dist["high_rel"])
        low, high = sorted((base * (1 + low_rel), base * (1 + high_rel)))
    return rng.uniform(low, high, size=n)


def _round(value: float) -> float:
    return float(f"{value:.{SIGNIFICANT_DIGITS}g}")


def round_significant(values: np.ndarray) -> np.ndarray:
    """``float(f"{v:.12g}")`` of every value (:data:`SIGNIFICANT_DIGITS`), exactly, without a
    Python call per value (a million-run study has millions of values).

    With ``k = 11 - floor(log10 |v|)``, the 12-digit mantissa is ``m = rint(v 10^k)`` and the
    value ``m / 10^k``: ``m`` and ``10^k`` are exact (``k <= 22``), so the division rounds as
    parsing the decimal string does. Only ``v 10^k`` is rounded, by less than a thousandth
    of a unit of ``m``: where that could change ``m`` (within 10^-3 of a half), where the
    exponent may be off by one (``m`` outside [10^11, 10^12)), and for 0, non-finite values
    or ``k`` beyond 0..22, the value is formatted and parsed as :func:`_round` does.
    """
    v = np.asarray(values, dtype=np.float64)
    out = np.empty_like(v)
    flat, result = v.reshape(-1), out.reshape(-1)
    for start in range(0, flat.size, _ROUND_BLOCK):  # a block at a time: temporaries stay small
        result[start : start + _ROUND_BLOCK] = _round_block(flat[start : start + _ROUND_BLOCK])
    return out


#: Values rounded at once by :func:`round_significant` (its temporaries: a few MB each).
_ROUND_BLOCK = 1 << 18


def _round_block(flat: np.ndarray) -> np.ndarray:
    result = np.empty_like(flat)
    finite = np.isfinite(flat) & (flat != 0.0)
    k = np.zeros(flat.shape, dtype=np.int64)
    with np.errstate(divide="ignore", invalid="ignore"):
        k[finite] = (
            SIGNIFICANT_DIGITS - 1 - np.floor(np.log10(np.abs(flat[finite]))).astype(np.int64)
        )
    fast = finite & (k >= 0) & (k <= 22)
    scale = 10.0 ** k[fast]
    scaled = flat[fast] * scale
    m = np.rint(scaled)
    low, high = 10.0 ** (SIGNIFICANT_DIGITS - 1), 10.0**SIGNIFICANT_DIGITS
    safe = (np.abs(np.abs(scaled - np.trunc(scaled)) - 0.5) > 1e-3) & (np.abs(m) >= low)
    safe &= np.abs(m) < high
    at = np.flatnonzero(fast)
    result[at[safe]] = m[safe] / scale[safe]
    slow = np.ones(flat.shape, dtype=bool)
    slow[at[safe]] = False
    result[slow] = [_round(x) for x in flat[slow].tolist()]
    return result


def sample_cases(spec: Mapping[str, Any], base_run: Mapping[str, Any]) -> list[dict[str, float]]:
    """``n`` sampled cases around ``base_run``: one dict of dotted-key overrides per sample.

    Parameters
    ----------
    spec : mapping
        ``study.dispersion`` (see the module docstring).
    base_run : mapping
        The nominal run config (nested, as :meth:`pipeline.config.schema.Case.run_config` returns);
        it supplies the nominal of relative distributions and the default means.

    Returns
    -------
    list of dict
        ``[{"deployment.rate_mps": 13.31, "initial.pitch_deg": 0.42, ...}, ...]``, keys in
        sorted order, values rounded to 12 significant digits.
    """
    columns = sample_columns(spec, base_run)
    rows = zip(*(c.tolist() for c in columns.values()), strict=True)
    return [dict(zip(columns, row, strict=True)) for row in rows]


def sample_columns(
    spec: Mapping[str, Any], base_run: Mapping[str, Any], where: str = WHERE
) -> dict[str, np.ndarray]:
    """The samples of :func:`sample_cases` as columns: dotted key -> ``n`` values (float64);
    ``where`` names the spec in an error."""
    n, seed, dists = validate_spec(spec, where)
    nominal = flatten(base_run)
    columns = {}
    for dotted in sorted(dists):
        here = f"{where}.distributions.{dotted}"
        values = _draw(here, dists[dotted], nominal.get(dotted), n, _key_stream(seed, dotted))
        columns[dotted] = round_significant(values)
    return columns


def dispersed_cases(
    spec: Mapping[str, Any],
    base: Mapping[str, Any],
    cases: list[Mapping[str, Any]],
    sweep_keys: Iterable[str] = (),
) -> CaseColumns:
    """The hook of :func:`pipeline.studies.sweep.expand_study`: every case of ``study.cases`` (or
    the base config alone) is a nominal with its ``n`` samples, sampled values overriding the
    case's, as :class:`~pipeline.config.plan.CaseColumns` (no dict per run). The same seed serves
    every nominal (common random numbers)."""
    dists = validate_spec(spec)[2]
    clash = [k for k in sweep_keys if k in dists]
    if clash:
        raise ConfigError(f"{WHERE}.distributions.{clash[0]}: {clash[0]} is also a sweep axis")
    blocks = []
    for i, case in enumerate(cases):
        tree = {section: dict(values) for section, values in base.items()}
        for dotted, value in case.items():
            check_key(f"study.cases[{i}]", dotted)
            set_dotted(tree, dotted, value)
        nominal = build_case(tree).run_config()
        blocks.append((case, sample_columns(spec, nominal)))
    return CaseColumns(blocks)


class DispersionKind:
    """``study.dispersion``: ``n`` Monte Carlo samples around each case
    (:data:`pipeline.studies.STUDY_KINDS`)."""

    name = "dispersion"
    report_section = "pipeline.report.dispersion"

    def validate(self, spec: Any, base: Mapping[str, Any] | None = None) -> Any:
        return validate_spec(spec)

    def runs_per_case(self, spec: Any) -> int:
        return validate_spec(spec)[0]

    def cases(self, spec, base, cases, sweep_keys=()) -> CaseColumns:
        return dispersed_cases(spec, base, cases, sweep_keys=sweep_keys)

    def keys_set(self, spec: Any) -> dict[str, str]:
        """The keys drawn whatever the base config holds: not those drawn around its
        value (:func:`uses_nominal`), for which the base value is the nominal."""
        return {
            key: f"study.dispersion.distributions.{key}"
            for key, dist in distributions(spec).items()
            if not uses_nominal(dist)
        }
