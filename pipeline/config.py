"""From a composed config to validated runs: typed run configs, physics objects, run ids.

A *run config* is the plain nested dict of the physical and numerical sections
(``system``, ``orbit``, ``deployment``, ``initial``, ``release``, ``integrator``), with every
value converted to its declared type. Its hash is the run id; paths, runner and output
settings are not part of it.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import tetherlift as tl

#: The keys of a run config and their types, section by section.
RUN_SCHEMA: dict[str, dict[str, type]] = {
    "system": {
        "orbiter_mass_kg": float,
        "payload_mass_kg": float,
        "tether_mass_kg": float,
        "initial_length_m": float,
        "max_length_km": float,
    },
    "orbit": {"perigee_radius_km": float, "eccentricity": float, "true_anomaly_deg": float},
    "deployment": {"scheme": str, "rate_mps": float, "c_over_n": float | None},
    "initial": {"pitch_deg": float, "roll_deg": float, "pitch_rate": float, "roll_rate": float},
    "release": {"mode": str, "max_wait_orbits": float, "pitch_rate": float, "rate_reference": str},
    "integrator": {
        "engine": str,
        "method": str,
        "rtol": float,
        "atol": float,
        "max_rhs_evaluations": int,
    },
}
RELEASE_MODES = ("simulate", "prescribed")
ENGINES = ("heyoka", "scipy")


class ConfigError(ValueError):
    """Bad input; the message is one line naming the key and the value."""


def _convert(key: str, value: Any, kind) -> Any:
    if kind is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key} must be a string, got {value!r}")
        return value
    if value is None and kind == float | None:
        return None
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int | float) or value != int(value):
            raise ConfigError(f"{key} must be an integer, got {value!r}")
        return int(value)
    # bool is an int subclass: refuse it for numbers (a YAML 'yes' is no mass).
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{key} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ConfigError(f"{key} must be finite, got {value!r}")
    return value


def run_config_from(cfg: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """Extract and type-check the run config from a composed (plain-dict) config."""
    out: dict[str, dict[str, Any]] = {}
    for section, fields in RUN_SCHEMA.items():
        given = cfg.get(section)
        if not isinstance(given, Mapping):
            raise ConfigError(f"{section} must be a mapping, got {given!r}")
        unknown = sorted(set(given) - set(fields))
        if unknown:
            raise ConfigError(f"unknown key {section}.{unknown[0]} (known: {', '.join(fields)})")
        missing = [k for k in fields if k not in given]
        if missing:
            raise ConfigError(f"missing key {section}.{missing[0]}")
        out[section] = {k: _convert(f"{section}.{k}", given[k], t) for k, t in fields.items()}
    return out


@dataclass(frozen=True)
class Case:
    """The physics objects of one run."""

    system: tl.TetherSystem
    orbit: tl.InitialOrbit
    attitude: tl.InitialAttitude
    scheme: tl.DeploymentScheme
    options: tl.IntegratorOptions
    release_mode: str
    prescribed_pitch_rate: float
    rate_reference: str

    @property
    def c_over_n(self) -> float:
        """``c/n`` of an exponential scheme, NaN otherwise."""
        if isinstance(self.scheme, tl.Exponential):
            l0, lmax = self.system.initial_length_m, self.system.max_length_m
            return self.scheme.growth_rate_per_s(l0, lmax) / self.orbit.mean_motion_rad_s
        return math.nan


def build_case(run: Mapping[str, Mapping[str, Any]]) -> Case:
    """Validate a run config into physics objects; bad values raise :class:`ConfigError`."""
    try:
        system = tl.TetherSystem(**run["system"])
        orbit = tl.InitialOrbit(**run["orbit"])
        attitude = tl.InitialAttitude(**run["initial"])
        dep = run["deployment"]
        rate = dep["rate_mps"]
        if dep["c_over_n"] is not None:
            if dep["scheme"] != "exponential":
                raise ConfigError(
                    f"deployment.c_over_n applies to the exponential scheme only, "
                    f"got c_over_n={dep['c_over_n']!r} with scheme {dep['scheme']!r}"
                )
            if dep["c_over_n"] <= 0:
                raise ConfigError(f"deployment.c_over_n must be > 0, got {dep['c_over_n']!r}")
            rate = tl.exponential_rate_for_c_over_n(
                dep["c_over_n"],
                orbit.mean_motion_rad_s,
                system.initial_length_m,
                system.max_length_m,
            )
        scheme = tl.make_scheme(dep["scheme"], rate)
        rel, integ = run["release"], run["integrator"]
        if rel["mode"] not in RELEASE_MODES:
            raise ConfigError(f"release.mode must be one of {RELEASE_MODES}, got {rel['mode']!r}")
        if rel["rate_reference"] not in ("local", "mean"):
            raise ConfigError(
                f"release.rate_reference must be 'local' or 'mean', got {rel['rate_reference']!r}"
            )
        if integ["engine"] not in ENGINES:
            raise ConfigError(
                f"integrator.engine must be one of {ENGINES}, got {integ['engine']!r}"
            )
        options = tl.IntegratorOptions(
            engine=integ["engine"],
            method=integ["method"],
            rtol=integ["rtol"],
            atol=integ["atol"],
            max_rhs_evaluations=integ["max_rhs_evaluations"],
            max_wait_orbits=rel["max_wait_orbits"],
        )
    except ConfigError:
        raise
    except (ValueError, TypeError) as exc:
        raise ConfigError(str(exc)) from None
    return Case(
        system,
        orbit,
        attitude,
        scheme,
        options,
        rel["mode"],
        rel["pitch_rate"],
        rel["rate_reference"],
    )


def run_id(run: Mapping[str, Any]) -> str:
    """A stable 16-hex-digit hash of a typed run config (canonical JSON, floats by repr) and
    of :data:`tetherlift.MODEL_VERSION`."""
    payload = {"model_version": tl.MODEL_VERSION, "run": run}
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"a": {"b": 1}} -> {"a.b": 1}``."""
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flatten(value, dotted + "."))
        else:
            flat[dotted] = value
    return flat


def set_dotted(tree: dict[str, Any], dotted: str, value: Any) -> None:
    """Set ``tree["a"]["b"] = value`` for ``dotted = "a.b"``."""
    *parents, leaf = dotted.split(".")
    node = tree
    for p in parents:
        node = node[p]
    node[leaf] = value
