"""Expand a study into its runs.

``study.sweep`` is a nested mapping mirroring the run config; each leaf is a list of values or
a range ``{start, stop, step}`` (stop included). The runs are the Cartesian product of the
leaves, in the order they are written, times ``study.cases`` (a list of dotted-key overrides
applied case by case), on top of the base run config. ``study.dispersion`` turns each case
into ``n`` Monte Carlo samples around it (:mod:`pipeline.studies.dispersion`); ``study.sensitivity``
into Sobol' samples (:mod:`pipeline.studies.sensitivity`); ``study.optimize`` is checked and keeps
the nominal case, whose trials the optimizer adds (:mod:`pipeline.studies.optimize`).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from typing import Any

from ..config.plan import CaseColumns, RunTable, case_keys
from ..config.schema import RANGE_KEYS, ConfigError, check_key, flatten, run_sections, set_dotted
from . import kinds_of


class Range(Sequence):
    """The values of a range ``{start, stop, step}``, computed when asked for: a range of a
    billion values costs nothing until it is expanded (and is refused before, by count)."""

    def __init__(self, start: float, step: float, count: int) -> None:
        self.start, self.step, self.count = start, step, count

    def __len__(self) -> int:
        return self.count

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(self.count))]
        if not -self.count <= i < self.count:
            raise IndexError(i)
        i %= self.count
        # Round to 12 significant digits so that 0.1 + 2 * 0.25 prints and hashes as 0.6.
        return float(f"{self.start + i * self.step:.12g}")

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Sequence) and list(self) == list(other)

    def __repr__(self) -> str:
        return f"Range(start={self.start!r}, step={self.step!r}, count={self.count})"


#: More values than one axis of a sweep can have (a step of 1e-300 is a slip).
MAX_AXIS_VALUES = 1e12


def expand_range(key: str, spec: Mapping[str, Any]) -> Range:
    """``{start, stop, step}`` -> values, stop included (to a tolerance of 1e-9 steps)."""
    if set(spec) != RANGE_KEYS:
        raise ConfigError(f"{key}: a range needs exactly start, stop, step; got {sorted(spec)}")
    for part in ("start", "stop", "step"):
        v = spec[part]
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ConfigError(f"{key}.{part} must be a number, got {v!r}")
    start, stop, step = (float(spec[p]) for p in ("start", "stop", "step"))
    if step <= 0:
        raise ConfigError(f"{key}.step must be > 0, got {spec['step']!r}")
    if stop < start:
        raise ConfigError(f"{key}.stop must be >= start, got start={start!r} stop={stop!r}")
    count = (stop - start) / step + 1e-9
    if count >= MAX_AXIS_VALUES:  # the run count is refused later; its arithmetic must not fail
        raise ConfigError(
            f"{key} gives {count:.3g} values, more than any study runs: a larger step"
        )
    return Range(start, step, math.floor(count) + 1)


def sweep_axes(sweep: Mapping[str, Any] | None) -> dict[str, Sequence[Any]]:
    """The sweep's axes: dotted key -> list of values."""
    axes: dict[str, list[Any]] = {}
    for dotted, spec in flatten(sweep or {}, leaf=lambda m: bool(set(m) & RANGE_KEYS)).items():
        check_key(f"study.sweep.{dotted}", dotted)
        if isinstance(spec, Mapping):
            values = expand_range(f"study.sweep.{dotted}", spec)
        elif isinstance(spec, list | tuple):
            values = list(spec)
            for value in values:
                if isinstance(value, Mapping | list | tuple):
                    raise ConfigError(
                        f"study.sweep.{dotted}: each value is a number, a string or a boolean; "
                        f"got {value!r}"
                    )
        else:
            raise ConfigError(
                f"study.sweep.{dotted} must be a list or a range {{start, stop, step}}, "
                f"got {spec!r}"
            )
        if not values:
            raise ConfigError(f"study.sweep.{dotted} is empty")
        axes[dotted] = values
    return axes


def run_table(cfg: Mapping[str, Any], max_runs: int | None = None) -> RunTable:
    """The runs of a composed study config, lazily (:class:`pipeline.config.plan.RunTable`).

    The runs are counted before any is built: more than ``max_runs`` is refused with one line.
    """
    study = cfg.get("study") or {}
    base = run_sections(cfg)
    axes = sweep_axes(study.get("sweep"))
    cases = study.get("cases") or [{}]
    if not isinstance(cases, list) or not all(isinstance(c, Mapping) for c in cases):
        raise ConfigError(f"study.cases must be a list of mappings, got {cases!r}")
    for i, case in enumerate(cases):
        for dotted in case:
            check_key(f"study.cases[{i}]", dotted)
            if dotted in axes:  # which of the two would win is not for a run to decide
                raise ConfigError(
                    f"study.cases[{i}].{dotted}: {dotted} is also a sweep axis (give it in "
                    "study.cases or in study.sweep, not both)"
                )
    count = len(cases) * math.prod(len(v) for v in axes.values())
    source, fewer = "study.sweep", "sweep fewer values"  # what gives the runs, and the remedy
    if len(cases) > 1:
        source, fewer = (
            ("study.sweep and study.cases", "fewer values or cases")
            if axes
            else ("study.cases", "fewer cases")
        )
    for kind in kinds_of(study):  # the study kinds it uses (pipeline.studies.STUDY_KINDS)
        spec = study[kind.name]
        size = kind.runs_per_case(spec)
        if size is not None:  # refused before a sample is drawn
            count *= size
            _refuse_beyond(count, max_runs, f"study.{kind.name}.n")
        cases = kind.cases(spec, base, cases, sweep_keys=axes)
        count = len(cases) * math.prod(len(v) for v in axes.values())
    _refuse_beyond(count, max_runs, source, fewer)
    swept = [*axes, *(k for k in case_keys(cases) if k not in axes)]
    if not isinstance(cases, CaseColumns):
        cases = [dict(c) for c in cases]
    return RunTable(base, cases, dict(axes), swept)


def set_by_study(cfg: Mapping[str, Any], table: RunTable) -> dict[str, str]:
    """The run-config keys the study sets in each of its runs itself, whatever the base
    config holds, each with the key of the study that sets it
    (``{"deployment.rate_mps": "study.sweep.deployment.rate_mps"}``): a value given to one
    of them outside the study would be ignored.

    They are the run table's swept keys (:attr:`RunTable.swept`: the sweep axes, then the
    keys the cases set, given in ``study.cases`` or drawn by a sampler), but for a key some
    case leaves to the base config and a dispersed key drawn around its nominal value
    (:func:`pipeline.studies.dispersion.uses_nominal`), for which the base value is the nominal;
    and the keys a kind that runs its own batches sets (its trials are not in its table:
    the optimizer's designs' parameters). Each kind names its keys (``keys_set``).
    """
    study = cfg.get("study") or {}
    given = study.get("cases") or []
    sampled: dict[str, str] = {}  # by a kind whose runs are the table's
    driven: dict[str, str] = {}  # by a kind that runs its own (trials not in its table)
    for kind in kinds_of(study):
        keys_set = getattr(kind, "keys_set", None)
        into = driven if callable(getattr(kind, "drive", None)) else sampled
        for key, setter in (keys_set(study[kind.name]) if keys_set else {}).items():
            into.setdefault(key, setter)
    where: dict[str, str] = {}
    for key in table.swept:
        if key in table.axes:
            where[key] = f"study.sweep.{key}"
        elif given and all(key in case for case in given):
            where[key] = "study.cases"
        elif key in sampled:
            where[key] = sampled[key]
    for key, setter in driven.items():
        where.setdefault(key, setter)
    return where


def unused_sections(table: RunTable) -> dict[str, str]:
    """The run sections no run of the study uses, each with why (``{"deployment":
    "release.mode=prescribed"}``): a study whose every run is released at a prescribed
    state integrates nothing, and so uses no deployment, initial state or integrator
    (:data:`pipeline.config.schema.SIMULATION_ONLY`): a value given to one of their keys would be
    ignored. A study whose release mode is swept or set by its cases uses them."""
    import tetherlift as tl

    from ..config.schema import SIMULATION_ONLY

    mode = (table.base.get("release") or {}).get("mode")
    release = tl.RELEASES.get(mode) if isinstance(mode, str) else None
    if release is None or issubclass(release, tl.SimulatedRelease) or "release.mode" in table.swept:
        return {}
    return dict.fromkeys(SIMULATION_ONLY, f"release.mode={mode}")


def _refuse_beyond(count: int, max_runs: int | None, source: str, fewer: str | None = None) -> None:
    """One line naming what sets the count (the sweep, the cases, or a sampled study's size)
    and what to do: ``fewer`` (default: a smaller ``source``), or raise the limit."""
    if max_runs is not None and count > max_runs:
        fewer = fewer or f"a smaller {source}"
        raise ConfigError(
            f"{source} gives {count:,} runs, more than study.max_runs={max_runs:,} "
            f"({fewer}, or raise study.max_runs)"
        )


def expand_study(cfg: Mapping[str, Any]) -> tuple[list[dict[str, Any]], list[str]]:
    """All runs of a small study as run-section trees (plain values, not validated), and the
    swept keys (sweep axes, then case keys). Studies run through :func:`run_table`."""
    table = run_table(cfg)
    axes = list(table.axes)
    runs = []
    for case in table.cases:
        for combo in itertools.product(*table.axes.values()):
            tree = {section: dict(values) for section, values in table.base.items()}
            for dotted, value in (*case.items(), *zip(axes, combo, strict=True)):
                set_dotted(tree, dotted, value)
            runs.append(tree)
    return runs, table.swept
