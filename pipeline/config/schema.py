"""From a composed config to validated runs: cases, canonical run configs, run ids.

The run's sections and their keys are those of the physics dataclasses
(:mod:`tetherlift.params`, the schemes, the release choices, the engines' options): the
schema is read from them (:func:`tetherlift.validation.field_specs`), not written again here.
Three sections are a choice among types, selected by one key: ``deployment.scheme``,
``release.mode`` and ``integrator.engine``; their other keys are the chosen type's fields.

A *run config* is the canonical nested dict of the sections that apply to a run (a prescribed
release needs no deployment, attitude or integrator), every value of its declared type. Its hash
with the model's fingerprint (:mod:`pipeline.config.fingerprint`) is the run id: every key of the
run sections is in it. What else a composed config holds is declared outside the result
(:data:`OUTSIDE_RESULT`, with the reason); ``tests/pipeline/config/test_run_id.py`` changes every
key of both kinds and checks that the id changes, or that the numbers do not.
"""

from __future__ import annotations

import difflib
import hashlib
import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import tetherlift as tl
from tetherlift.bounds import check_deployment, check_orbiting
from tetherlift.validation import Spec, field_specs

from ..errors import ConfigError
from .fingerprint import model_fingerprint


@dataclass(frozen=True)
class Section:
    """One section of a run config: a fixed type, or a choice of types by ``key``."""

    name: str
    fixed: type | None = None
    key: str | None = None  #: the key that selects the type (e.g. ``scheme``)
    kind: str = ""  #: what the choices are called in messages
    lookup: Callable[[Any], type | None] | None = None  #: choice name -> type (None: unknown)
    names: Callable[[], list[str]] | None = None  #: the choices' names
    label: str = ""  #: the class attribute that holds a type's choice name

    def types(self) -> dict[str, type]:
        if self.fixed is not None:
            return {"": self.fixed}
        return {name: self.lookup(name) for name in self.names()}

    def type_for(self, given: Mapping[str, Any]) -> type:
        if self.fixed is not None:
            return self.fixed
        choice = given.get(self.key)
        cls = self.lookup(choice) if isinstance(choice, str) else None
        if cls is None:
            names = self.names()
            close = difflib.get_close_matches(str(choice), names, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ConfigError(
                f"{self.name}.{self.key} must be one of {', '.join(sorted(names))}, "
                f"got {choice!r}{hint}"
            )
        return cls

    def choice_of(self, obj: Any) -> str:
        """The choice name of an object of this section (its type's ``label`` attribute)."""
        return getattr(type(obj), self.label)

    def leaves(self) -> dict[str, Spec]:
        """Every key any type of this section has (its selecting key included)."""
        out: dict[str, Spec] = {}
        if self.key is not None:
            out[self.key] = Spec(self.key, str, doc=f"the {self.kind}")
        for cls in self.types().values():
            for name, spec in field_specs(cls).items():
                out.setdefault(name, spec)
        return out


def _scheme(name: str) -> type | None:
    return tl.SCHEMES[name] if name in tl.SCHEMES else None


def _engine_options(name: str) -> type | None:
    return tl.ENGINES[name].options_type if name in tl.ENGINES else None


SECTIONS: dict[str, Section] = {
    s.name: s
    for s in (
        Section("system", fixed=tl.TetherSystem),
        Section("orbit", fixed=tl.InitialOrbit),
        Section(
            "deployment", key="scheme", kind="scheme", lookup=_scheme,
            names=lambda: list(tl.SCHEMES), label="name",
        ),
        Section("initial", fixed=tl.InitialAttitude),
        Section(
            "release", key="mode", kind="release mode", lookup=tl.RELEASES.get,
            names=lambda: list(tl.RELEASES), label="mode",
        ),
        Section(
            "integrator", key="engine", kind="engine", lookup=_engine_options,
            names=lambda: list(tl.ENGINES), label="engine",
        ),
    )
}  # fmt: skip
#: Sections a prescribed release does not use (outside its result: none is in its id).
SIMULATION_ONLY = ("deployment", "initial", "integrator")
#: The keys of a range of values ``{start, stop, step}`` (a sweep axis, stop included).
RANGE_KEYS = {"start", "stop", "step"}

#: The sections of a composed config that are not run sections, and why no key of theirs is
#: in a run id: none changes a run's numbers.
OUTSIDE_RESULT: dict[str, str] = {
    "outputs": "which runs keep trajectory files and how they are sampled and written: the "
    "metrics are computed the same with or without them",
    "runner": "where and how the runs are executed (backend, workers, runs per task) and the "
    "wall-clock budget, a circumstance, never a result (pipeline.execution.execute.TRANSIENT)",
    "paths": "where the data and the reports go",
    "study": "which runs a study makes (its sweep sets run keys, which are in the ids) and "
    "how it keeps and checks them",
}
#: Environment variables the computation reads, and why none changes a result.
OUTSIDE_RESULT_ENV: dict[str, str] = {
    "TETHERLIFT_LANES": "runs per batch integrator: each lane is an integration of its own "
    "(one lane is scalar code, with other last bits: the engine's version says so, so the id)",
    "TETHERLIFT_CACHE": "where compiled integrators are kept, keyed by their code",
}


def _build(section: Section, given: Any) -> Any:
    """The section's dataclass from its config mapping; bad input raises ConfigError."""
    if not isinstance(given, Mapping):
        raise ConfigError(f"{section.name} must be a mapping, got {given!r}")
    cls = section.type_for(given)
    specs = field_specs(cls)
    for key in given:
        if key == section.key or key in specs:
            continue
        close = difflib.get_close_matches(key, list(specs), n=1)
        hint = f"; did you mean {section.name}.{close[0]}?" if close else ""
        known = ", ".join(specs) or "none"
        if section.key is None:
            raise ConfigError(f"unknown key {section.name}.{key} (known: {known}{hint})")
        raise ConfigError(
            f"{section.name}.{key} is not a field of the {given[section.key]!r} {section.kind} "
            f"(its fields: {known}{hint})"
        )
    for name, spec in specs.items():
        if spec.required and name not in given:
            raise ConfigError(f"missing key {section.name}.{name}")
        if given.get(name) == "???":  # Hydra's mandatory value, not given
            raise ConfigError(f"missing value: give {section.name}.{name}=...")
    try:
        return cls(**{k: v for k, v in given.items() if k in specs})
    except (ValueError, TypeError) as exc:
        raise ConfigError(str(exc)) from None


@dataclass(frozen=True)
class Case:
    """The physics objects of one run (``None`` where a section does not apply)."""

    system: tl.TetherSystem
    orbit: tl.InitialOrbit
    release: tl.SimulatedRelease | tl.PrescribedRelease
    attitude: tl.InitialAttitude | None = None
    scheme: tl.DeploymentScheme | None = None
    options: Any = None  #: the engine's options

    @property
    def simulated(self) -> bool:
        return isinstance(self.release, tl.SimulatedRelease)

    @property
    def span(self) -> tl.Span:
        return tl.Span(
            self.system.initial_length_m, self.system.max_length_m, self.orbit.mean_motion_rad_s
        )

    def sections(self) -> dict[str, Any]:
        """The section objects that apply, by section name."""
        objects = {
            "system": self.system,
            "orbit": self.orbit,
            "deployment": self.scheme,
            "initial": self.attitude,
            "release": self.release,
            "integrator": self.options,
        }
        return {name: obj for name, obj in objects.items() if obj is not None}

    def run_config(self) -> dict[str, dict[str, Any]]:
        """The canonical run config: every applicable section, selecting keys first."""
        out: dict[str, dict[str, Any]] = {}
        for name, obj in self.sections().items():
            section = SECTIONS[name]
            values = {section.key: section.choice_of(obj)} if section.key else {}
            values.update((f, getattr(obj, f)) for f in field_specs(type(obj)))
            out[name] = values
        return out

    def derived(self) -> dict[str, float]:
        """Columns computed from the case: the mean deployment rate and ``c/n``."""
        out = {"c_over_n": float("nan"), "effective_rate_mps": float("nan")}
        if self.scheme is not None:
            span = self.span
            out.update(self.scheme.derived(span))
            duration = self.scheme.duration_s(span)
            if duration > 0:
                out["effective_rate_mps"] = (span.lmax_m - span.l0_m) / duration
        return out

    def simulate(self, sample_dt_s: float | None = None) -> tl.RunResult:
        """Run the case with its release and engine."""
        return tl.simulate(
            self.system,
            self.orbit,
            self.attitude,
            self.scheme,
            self.options,
            sample_dt_s=sample_dt_s,
            release=self.release,
        )


def build_case(tree: Mapping[str, Any]) -> Case:
    """Validate a run config (or a composed config's run sections) into a :class:`Case`.

    Every section present is checked, the ones a prescribed release does not use included (a
    typo there is still a typo); those may be absent from a canonical run config.
    """
    release = _build(SECTIONS["release"], tree.get("release"))
    simulated = isinstance(release, tl.SimulatedRelease)
    built: dict[str, Any] = {"release": release}
    for name, section in SECTIONS.items():
        if name == "release" or (name in SIMULATION_ONLY and not simulated and name not in tree):
            continue
        if name not in tree:
            raise ConfigError(f"missing section {name}")
        built[name] = _build(section, tree[name])
    if not simulated:
        case = Case(built["system"], built["orbit"], release)
    else:
        case = Case(
            built["system"],
            built["orbit"],
            release,
            attitude=built["initial"],
            scheme=built["deployment"],
            options=built["integrator"],
        )
    check_case(case.system, case.orbit, case.release, case.attitude, case.scheme)
    return case


def check_case(system: Any, orbit: Any, release: Any, attitude: Any, scheme: Any) -> None:
    """The bounds physics implies on the run as a whole (:func:`tetherlift.check_run`: the
    tether under the orbit, a spin that keeps the payload in orbit, a deployment that ends
    in bounded time); a ConfigError naming the keys."""
    try:
        tl.check_run(system, orbit, attitude, scheme, release)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


def run_id(case: Case) -> str:
    """A 16-hex-digit hash of the canonical run config and the model's fingerprint."""
    return run_id_of(case.run_config(), fingerprint_of(case))


def fingerprint_of(case: Case) -> str:
    engine = case.options.engine if case.simulated else None
    return model_fingerprint(engine, type(case.scheme) if case.scheme is not None else None)


#: What ``json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=True)`` uses,
#: made once: dumps makes a new encoder every call.
_ENCODER = json.JSONEncoder(sort_keys=True, separators=(",", ":"), allow_nan=True)


def _dumps(value: Any) -> str:
    return _ENCODER.encode(value)


def run_id_of(run: Mapping[str, Any], fingerprint: str) -> str:
    return hashlib.sha256(_dumps({"model": fingerprint, "run": run}).encode()).hexdigest()[:16]


class CaseBuilder:
    """Cases and run ids from base sections plus dotted overrides, each distinct section
    value validated once and serialised once.

    ``build(base, overrides)`` gives what :func:`build_case` and :func:`run_id` give for the
    tree ``base`` updated with ``overrides``, but a section whose overrides were seen before
    is not validated again, and the run id is hashed from cached JSON fragments: planning a
    million runs costs a few microseconds a run.
    """

    #: Entries kept before a cache is cleared, so that memory stays flat however many distinct
    #: values a sweep has (an entry is about a kilobyte). The cost: a sweep with more distinct
    #: values than this is validated again when its tasks are made.
    LIMIT = 10_000

    def __init__(self) -> None:
        self._sections: dict[tuple, tuple[Any, bytes, dict[str, Any]]] = {}
        self._fingerprints: dict[tuple, bytes] = {}
        self._derived: dict[tuple, tuple[tuple, dict[str, float]]] = {}
        self._checked: dict[tuple, tuple] = {}

    def section(self, name: str, base: Mapping[str, Any], overrides: tuple) -> tuple:
        """``(object, JSON fragment, flat columns)`` of section ``name``."""
        key = (name, overrides)
        hit = self._sections.get(key)
        if hit is not None:
            return hit
        section = SECTIONS[name]
        obj = _build(section, {**base, **dict(overrides)})
        values = {section.key: section.choice_of(obj)} if section.key else {}
        values.update((f, getattr(obj, f)) for f in field_specs(type(obj)))
        fragment = f'"{name}":{_dumps(values)}'.encode()
        flat = {f"{name}.{k}": v for k, v in values.items()}
        if len(self._sections) >= self.LIMIT:
            self._sections.clear()
        self._sections[key] = hit = (obj, fragment, flat)
        return hit

    def build(self, base: Mapping[str, Mapping[str, Any]], overrides: Mapping[str, Any]):
        """``(Case, run id)`` of ``base`` with the dotted ``overrides``."""
        by_section: dict[str, list] = {}
        for dotted, value in overrides.items():
            name, _, leaf = dotted.partition(".")
            by_section.setdefault(name, []).append((leaf, value))
        parts = {}
        for name in SECTIONS:
            if name not in base and name not in by_section:
                continue
            if name not in base and name in SIMULATION_ONLY:
                base = {**base, name: {}}  # a canonical prescribed run has none
            ov = tuple(sorted(by_section.get(name, ())))
            parts[name] = self.section(name, base.get(name, {}), ov)
        release = parts["release"][0]
        simulated = isinstance(release, tl.SimulatedRelease)
        for name in SECTIONS:
            if name not in parts and (simulated or name not in SIMULATION_ONLY):
                raise ConfigError(f"missing section {name}")
        if simulated:
            case = Case(
                parts["system"][0],
                parts["orbit"][0],
                release,
                attitude=parts["initial"][0],
                scheme=parts["deployment"][0],
                options=parts["integrator"][0],
            )
            used = sorted(SECTIONS)
        else:
            case = Case(parts["system"][0], parts["orbit"][0], release)
            used = sorted(n for n in SECTIONS if n not in SIMULATION_ONLY)
        self.check(case.system, case.orbit, case.release, case.attitude, case.scheme)
        fp = self.fingerprint(case)
        text = b'{"model":"' + fp + b'","run":{' + b",".join(parts[n][1] for n in used) + b"}}"
        return case, hashlib.sha256(text).hexdigest()[:16]

    def fingerprint(self, case: Case) -> bytes:
        """The model fingerprint of ``case``, cached by engine and scheme type."""
        engine = case.options.engine if case.simulated else None
        return self.model_fingerprint(engine, None if case.scheme is None else type(case.scheme))

    def model_fingerprint(self, engine: str | None, scheme_type: type | None) -> bytes:
        """:func:`fingerprint_of` a case of ``engine`` and ``scheme_type`` (None for a
        prescribed release), cached."""
        key = (engine, scheme_type)
        fp = self._fingerprints.get(key)
        if fp is None:
            fp = self._fingerprints[key] = model_fingerprint(engine, scheme_type).encode()
        return fp

    def check(self, system: Any, orbit: Any, release: Any, attitude: Any, scheme: Any) -> None:
        """:func:`check_case`, each part once per combination of the section objects it
        depends on (kept alive, as in :meth:`derived`)."""
        self._once(check_orbiting, system, orbit, attitude, release)
        if scheme is not None:
            self._once(check_deployment, system, orbit, scheme)

    def _once(self, check: Callable[..., None], *objects: Any) -> None:
        key = (check, *map(id, objects))
        if key in self._checked:
            return
        try:
            check(*objects)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
        if len(self._checked) >= self.LIMIT:
            self._checked.clear()
        self._checked[key] = objects

    def check_runs(self, parts: Mapping[str, tuple[list, Any]]) -> None:
        """:meth:`check` the runs of a chunk (``parts``: section name -> (the distinct values,
        each run's index into them), as the planner holds them; a value is ``(object,
        ...)``): each check once per distinct combination of the sections it reads (a sweep
        over rates checks each rate's deployment once, not once per roll angle)."""
        import numpy as np

        release = parts["release"]
        simulated = np.array([isinstance(v[0], tl.SimulatedRelease) for v in release[0]])
        runs_simulated = simulated[np.asarray(release[1]).reshape(-1)]
        plans = (
            (check_orbiting, ("system", "orbit", "initial", "release"), None),
            (check_deployment, ("system", "orbit", "deployment"), runs_simulated),
        )
        for check, names, rows in plans:
            if not all(n in parts for n in names if n not in ("initial",)):
                continue
            present = [n for n in names if n in parts]
            sizes = [len(parts[n][0]) for n in present]
            index = [np.asarray(parts[n][1]).reshape(-1) for n in present]
            if rows is not None:
                index = [i[rows] for i in index]
            if not index[0].size:
                continue
            codes = np.unique(np.ravel_multi_index(index, sizes))
            for combo in zip(*np.unravel_index(codes, sizes), strict=True):
                chosen = {n: parts[n][0][int(i)][0] for n, i in zip(present, combo, strict=True)}
                if check is check_orbiting:
                    is_simulated = isinstance(chosen["release"], tl.SimulatedRelease)
                    attitude = chosen.get("initial") if is_simulated else None
                    self._once(check, chosen["system"], chosen["orbit"], attitude,
                               chosen["release"])  # fmt: skip
                else:
                    self._once(check, chosen["system"], chosen["orbit"], chosen["deployment"])

    def derived(self, case: Case) -> dict[str, float]:
        """:meth:`Case.derived`, cached by the scheme, system and orbit objects.

        An entry keeps its three objects alive: an object's ``id`` is reused once it is
        freed, and a new scheme at a freed one's address must not be given its numbers.
        """
        objects = (case.scheme, case.system, case.orbit)
        key = tuple(map(id, objects))
        hit = self._derived.get(key)
        if hit is None:
            if len(self._derived) >= self.LIMIT:
                self._derived.clear()
            hit = self._derived[key] = (objects, case.derived())
        return hit[1]


def check_key(where: str, dotted: str) -> Spec:
    """The spec of the run-config key ``dotted`` (any type of its section); else a ConfigError
    naming ``where`` (with a suggestion)."""
    section_name, _, leaf = dotted.partition(".")
    section = SECTIONS.get(section_name)
    leaves = section.leaves() if section is not None else {}
    if leaf in leaves:
        return leaves[leaf]
    known = [f"{s}.{k}" for s, sec in SECTIONS.items() for k in sec.leaves()]
    close = difflib.get_close_matches(dotted, known, n=1)
    hint = f" (did you mean {close[0]}?)" if close else ""
    raise ConfigError(f"{where}: unknown key {dotted}{hint}")


def flatten(
    tree: Mapping[str, Any], prefix: str = "", leaf: Callable[[Mapping], bool] | None = None
) -> dict[str, Any]:
    """``{"a": {"b": 1}} -> {"a.b": 1}``; a mapping for which ``leaf`` is true is a value
    (a sweep's range ``{start, stop, step}``), not a subtree."""
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, Mapping) and not (leaf and leaf(value)):
            flat.update(flatten(value, dotted + ".", leaf))
        else:
            flat[dotted] = value
    return flat


def run_config_of(row: Mapping[str, Any]) -> dict[str, Any]:
    """A run's nested run config from its metrics row: the dotted columns of the run sections
    (``deployment.rate_mps`` -> ``{"deployment": {"rate_mps": ...}}``), missing values (a
    column another run of the table has) left out."""
    tree: dict[str, Any] = {}
    for key, value in row.items():
        section = str(key).partition(".")[0]
        if section not in SECTIONS or "." not in str(key):
            continue
        if value is None or (isinstance(value, float) and math.isnan(value)):
            continue
        if hasattr(value, "item"):  # NumPy scalar -> Python
            value = value.item()
        set_dotted(tree, str(key), value)
    return tree


def set_dotted(tree: dict[str, Any], dotted: str, value: Any) -> None:
    """Set ``tree["a"]["b"] = value`` for ``dotted = "a.b"``."""
    *parents, leaf = dotted.split(".")
    node = tree
    for p in parents:
        node = node.setdefault(p, {})
    node[leaf] = value


def run_sections(cfg: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """The run sections of a composed config, as plain (copied) mappings."""
    return {name: dict(cfg[name]) for name in SECTIONS if isinstance(cfg.get(name), Mapping)}
