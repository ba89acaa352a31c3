"""Composing configs from ``conf/`` with Hydra, and checking what a user types.

Everything that turns ``KEY=VALUE`` overrides into a composed config lives here:
:func:`compose` and :func:`compose_plain`, the normalization of what a user means
(:func:`normalize_overrides`), the check that names a mistyped key with a suggestion
(:func:`check_overrides`), the jobs of ``--multirun`` (:func:`multirun_jobs`), Hydra's errors
as one line (:func:`one_line`), what the help lists (:func:`study_descriptions`,
:func:`config_groups`), and whether a study config is the paper's, recorded in its table's
provenance when the study is planned (:func:`paper_configuration`): the report reads it there.

The run sections' keys come from :data:`pipeline.config.schema.SECTIONS` (the physics dataclasses);
the other sections' keys from the YAML files of their groups. Nothing here lists keys.
"""

from __future__ import annotations

import difflib
import functools
import hashlib
import itertools
import json
import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from .schema import RANGE_KEYS, SECTIONS, check_key, flatten
from .sources import CONF_DIR, study_sources_digest

#: Config groups whose option is a choice of type, and the key that names the type.
CHOICE_GROUPS = {"deployment": "scheme", "integrator": "engine", "release": "mode"}


def compose(overrides: list[str]):
    """The composed config (an OmegaConf node) for ``overrides``, as Hydra composes it.

    A Hydra composition is most of a cached command's time, so a
    composition is kept (unresolved, as JSON) under :func:`compose_cache_dir`, keyed by
    everything Hydra reads to compose it (:func:`composition_key`): an edit to any file of
    ``conf/``, a plug-in scheme, a Hydra plug-in or another Hydra composes afresh. An entry
    carries a digest of its key and its content, checked when it is read: an entry edited,
    truncated or rotted is composed afresh (and replaced). A composition is served the same
    whether it was just composed or read back (the JSON it is kept as), and one that JSON
    would not give back as it is (say, a mapping with integer keys) is not kept at all.
    Entries are saved only by :func:`save_compositions`, once a command's input has been
    accepted, so that bad input writes nothing.
    """
    from omegaconf import OmegaConf

    nodes = plugin_scheme_nodes()  # what the key covers is what Hydra is given
    key = composition_key(overrides, nodes)
    if key is None:
        return _hydra_compose(overrides, nodes)
    container = _COMPOSED.get(key)
    if container is None:
        container = _read_composition(key)
    if container is None:
        composed = _hydra_compose(overrides, nodes)
        container = OmegaConf.to_container(composed, resolve=False)
        kept = _as_kept(container)
        if kept != container:  # JSON would change it: served as Hydra gives it, not kept
            return composed
        container = kept
        _PENDING[key] = container
    _COMPOSED[key] = container
    node = OmegaConf.create(container)
    OmegaConf.set_struct(node, True)  # as Hydra returns it: no new keys by accident
    return node


def _hydra_compose(overrides: list[str], nodes: Mapping[str, Any] | None = None):
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    register_plugin_configs(nodes)
    if not GlobalHydra.instance().is_initialized():
        # Initialized once per process and left so (a third faster per composition than
        # initializing each time); Hydra's own entry point (``--cfg``) clears it first.
        initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3")
    return hydra_compose(config_name="config", overrides=overrides)


# -- the composition cache -------------------------------------------------------------------

#: Compositions of this process by key, and those not yet saved.
_COMPOSED: dict[str, dict] = {}
_PENDING: dict[str, dict] = {}


def compose_cache_dir() -> Path:
    """``compositions/`` in the user's tetherlift cache (``$TETHERLIFT_CACHE``, else
    ``$XDG_CACHE_HOME/tetherlift``), beside the compiled integrators. (Not ``compose/``,
    whose bare entries an older tetherlift reads: the two never read each other's.)"""
    from tetherlift.engines.heyoka_cache import cache_dir

    return cache_dir() / "compositions"


def composition_key(overrides: list[str], nodes: Mapping[str, Any] | None = None) -> str | None:
    """A digest of all Hydra reads to compose ``overrides``, or None where it cannot tell.

    It covers the overrides, the bytes and names of every file under ``conf/``, the options
    given to plug-in schemes (``nodes``, default :func:`plugin_scheme_nodes`), the bytes of
    every installed Hydra plug-in (a search path plug-in adds configs) and the versions of
    Hydra and OmegaConf (whose own configs come with them). Overrides of ``hydra.*`` and a
    config that sets ``hydra.searchpath`` (a search path outside ``conf/``) are composed by
    Hydra every time.
    """
    import importlib.util
    import json

    import hydra
    import omegaconf

    if any(o.lstrip("+~").startswith("hydra") for o in overrides):
        return None
    digest = hashlib.sha256()
    for path in sorted(p for p in CONF_DIR.rglob("*") if p.is_file()):
        data = path.read_bytes()
        if b"searchpath" in data:
            return None
        digest.update(f"{path.relative_to(CONF_DIR)}\0{len(data)}\0".encode())
        digest.update(data)
    spec = importlib.util.find_spec("hydra_plugins")
    for location in sorted(spec.submodule_search_locations or []) if spec else []:
        for path in sorted(Path(location).rglob("*.py")):
            data = path.read_bytes()
            digest.update(f"{path}\0{len(data)}\0".encode())
            digest.update(data)
    nodes = plugin_scheme_nodes() if nodes is None else nodes
    extra = [hydra.__version__, omegaconf.__version__, nodes, list(overrides)]
    digest.update(json.dumps(extra, sort_keys=True, default=repr).encode())
    return digest.hexdigest()


def _unsafe(directory: Path) -> bool:
    """Whether the cache ``directory`` or the directory holding it could be written by
    another user (then nothing is read from it or saved in it)."""
    from tetherlift.engines.heyoka_cache import unsafe_reason

    return bool(unsafe_reason(directory.parent) or unsafe_reason(directory))


def _as_kept(container: dict) -> Any:
    """``container`` as its cache entry gives it back (through JSON)."""
    import json

    return json.loads(json.dumps(container))


def _entry_digest(key: str, container: Any) -> str:
    """The digest an entry carries: of its key and its content (canonical JSON)."""
    import json

    text = json.dumps(container, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(f"{key}\0{text}".encode()).hexdigest()


def _read_composition(key: str) -> dict | None:
    """The saved composition of ``key``, or None (none saved, damaged, not this key's, or an
    unsafe cache)."""
    import json

    directory = compose_cache_dir()
    if _unsafe(directory):
        return None
    path = directory / f"{key}.json"
    try:
        entry = json.loads(path.read_text())
    except (OSError, ValueError):
        return None  # none yet, or a damaged file: composed again and saved over
    if not (isinstance(entry, dict) and entry.get("key") == key):
        return None  # another key's entry, or not an entry: composed again and saved over
    container = entry.get("config")
    if not isinstance(container, dict) or entry.get("sha256") != _entry_digest(key, container):
        return None  # edited or rotted: composed again and saved over
    try:
        os.utime(path)  # recently used: kept when the cache is pruned
    except OSError:
        pass
    return container


def save_compositions() -> None:
    """Save this process's new compositions (called once a command's input is accepted).

    A cache: a read-only or full disk, or an unsafe directory, only means composing again.
    """
    import json

    from ..files import atomic_write_text

    directory = compose_cache_dir()
    pending = dict(_PENDING)
    _PENDING.clear()
    try:
        directory.mkdir(mode=0o700, parents=True, exist_ok=True)
        if _unsafe(directory):
            return
        for key, container in pending.items():
            entry = {"key": key, "sha256": _entry_digest(key, container), "config": container}
            atomic_write_text(directory / f"{key}.json", json.dumps(entry))
        if pending:
            _prune(directory)
    except OSError:
        pass


#: At most this many compositions are kept (a few KB each); the least recently used go.
MAX_COMPOSITIONS = 1000


def _prune(directory: Path) -> None:
    """Keep the :data:`MAX_COMPOSITIONS` most recently used entries (every distinct command
    line, e.g. each new ``paths.data``, adds one)."""
    entries = list(directory.glob("*.json"))
    if len(entries) <= MAX_COMPOSITIONS:
        return
    by_age = sorted(entries, key=lambda p: p.stat().st_mtime_ns)
    for path in by_age[: len(entries) - MAX_COMPOSITIONS]:
        path.unlink(missing_ok=True)


def compose_plain(*overrides: str) -> dict:
    """The config the command line would compose for these overrides, as plain containers."""
    from omegaconf import OmegaConf

    cfg = compose(normalize_overrides(check_overrides(list(overrides))))
    return OmegaConf.to_container(cfg, resolve=True)


def one_line(exc: BaseException) -> str:
    """Hydra's (often multi-line) composition error, as one line."""
    text = str(exc)
    missing = re.search(r"Could not find '([^'/]+)/([^']*)'", text)
    if missing:
        group, name = missing.groups()
        options = re.findall(r"^\t(\S+)$", text, flags=re.M)
        hint = f" (available: {', '.join(options)})" if options else ""
        if group == "study":
            hint += "; python -m pipeline --help lists the studies"
        if not name:
            plus = "+" if group == "study" else ""
            return f"{group} given without a name: {plus}{group}=NAME{hint}"
        return f"unknown {group} {name!r}{hint}"
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    lines = [
        ln
        for ln in lines
        if not ln.startswith(("To append", "object_type", "Set the env", "See https://hydra.cc"))
    ]
    return "; ".join(lines) or type(exc).__name__


def hydra_errors() -> tuple[type[BaseException], ...]:
    """The exceptions by which Hydra and OmegaConf refuse input: bad input, not bugs."""
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    return (HydraException, OmegaConfBaseException)


# -- the groups, their options, the studies --------------------------------------------------


@functools.cache
def config_groups() -> dict[str, list[str]]:
    """``{group: [option, ...]}``: the directories of ``conf/`` and their YAML files (plug-in
    schemes are options of ``deployment`` too)."""
    import yaml

    defaults = yaml.safe_load((CONF_DIR / "config.yaml").read_text()).get("defaults", [])
    order = [next(iter(d)) for d in defaults if isinstance(d, dict)]  # the defaults list's order
    dirs = sorted((d for d in CONF_DIR.iterdir() if d.is_dir()), key=lambda d: d.name)
    dirs.sort(key=lambda d: order.index(d.name) if d.name in order else len(order))
    groups = {d.name: sorted(p.stem for p in d.glob("*.yaml")) for d in dirs}
    groups["deployment"] += plugin_schemes()
    groups["study"] = sorted([*groups.get("study", []), *plugin_study_nodes()])
    return groups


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


#: The ``deployment`` options given to Hydra for plug-in schemes in this process.
_REGISTERED: dict[str, dict[str, Any]] = {}


def register_plugin_configs(nodes: Mapping[str, Any] | None = None) -> None:
    """Give every plug-in scheme a ``deployment`` group option (Hydra's ConfigStore): its
    fields with their defaults (``???`` where it has none). ``nodes`` (default
    :func:`plugin_scheme_nodes`) are the options the composition's key covers: a scheme
    registered later, or changed, is given to Hydra before the next composition."""
    from hydra.core.config_store import ConfigStore

    nodes = plugin_scheme_nodes() if nodes is None else nodes
    store = ConfigStore.instance()
    for name, node in nodes.items():
        if _REGISTERED.get(name) != node:
            group, _, option = name.rpartition("/")
            if group == "study":  # a study file's node: its keys at the top, as in conf/study/
                store.store(group="study", name=option, node=node, package="_global_")
            else:
                store.store(group="deployment", name=name, node=node)
            _REGISTERED[name] = node


def plugin_scheme_nodes() -> dict[str, dict[str, Any]]:
    """``{scheme: its deployment option}`` of every plug-in scheme: its fields with their
    defaults (``???`` where it has none)."""
    import tetherlift as tl
    from tetherlift.validation import field_specs

    nodes = {}
    for name in plugin_schemes():
        fields = field_specs(tl.SCHEMES[name]).items()
        nodes[name] = {"scheme": name, **{k: "???" if f.required else f.default for k, f in fields}}
    nodes.update({f"study/{name}": node for name, node in plugin_study_nodes().items()})
    return nodes


#: The entry-point group of plug-in study kinds (``pipeline.studies.STUDY_KINDS``).
STUDY_KIND_GROUP = "tetherlift.study_kinds"


@functools.cache
def plugin_study_nodes() -> dict[str, dict[str, Any]]:
    """``{study: its config}`` of every plug-in study kind that gives a study of its own
    (``study_config``: what a ``conf/study/NAME.yaml`` would hold, its keys at the top), so
    that ``+study=NAME`` runs it. Read from the kinds' entry points, as their registry reads
    them; a kind that cannot be loaded gives none (its registry says why when it is used)."""
    from importlib.metadata import entry_points

    files = {p.stem for p in (CONF_DIR / "study").glob("*.yaml")}
    nodes = {}
    for ep in entry_points(group=STUDY_KIND_GROUP):
        if ep.name in files:
            continue
        try:
            node = getattr(ep.load(), "study_config", None)
        except Exception:  # a plug-in's own bug: told by the registry that loads it
            continue
        if isinstance(node, Mapping):
            nodes[ep.name] = json.loads(json.dumps(node))  # plain data, as a file gives
    return nodes


#: Abbreviations whose full stop ends no sentence (a study header says "Figs. 3-7", "Eq. 16").
_ABBREVIATIONS = ("Fig.", "Figs.", "Eq.", "Eqs.", "e.g.", "i.e.", "cf.", "vs.")


@functools.cache
def study_descriptions() -> dict[str, str]:
    """``{study: description}``: the first sentence of each study file's header comment
    (after ``# @package _global_``; the sentence may run over several comment lines)."""
    out = {}
    for path in sorted((CONF_DIR / "study").glob("*.yaml")):
        header = []
        for line in path.read_text().splitlines():
            if not line.startswith("#"):
                break
            text = line[1:].strip()
            if text.startswith("@package"):
                continue
            if not text or text.startswith("Run:"):
                break
            header.append(text)
        out[path.stem] = first_sentence(" ".join(header))
    return out


def first_sentence(text: str) -> str:
    """``text`` up to the end of its first sentence (a full stop, question or exclamation
    mark followed by a space or the end, not that of an abbreviation); all of it if none."""
    for found in re.finditer(r"[.!?](?=\s|$)", text):
        sentence = text[: found.end()]
        if not sentence.endswith(_ABBREVIATIONS):
            return sentence
    return text


# -- what a user types -----------------------------------------------------------------------

CHOICE_OVERRIDE = re.compile(r"^(deployment\.scheme|integrator\.engine|release\.mode)=([\w.-]+)$")
SWEEP_OVERRIDE = re.compile(r"^\+?(study\.sweep\.[\w.]+)=(.*)$", re.S)


def normalize_overrides(overrides: list[str]) -> list[str]:
    """Let the command line say what a user means.

    - ``deployment.scheme=NAME`` (``integrator.engine=``, ``release.mode=``) selects the group
      option of that type, ``deployment=NAME``, so that its own fields come with it (the
      uniform scheme's ``rate_mps`` does not follow the user to a two-rate scheme);
    - ``study.sweep.K=V`` sweeps ``K`` over ``V`` whatever the study's sweep holds: a new axis
      is added (``+study.sweep.K=V``; the sweep's own check names a bad key), and a leaf of
      another shape is replaced (``study.sweep.K=[5, 10]`` on a range ``{start, stop, step}``
      would make Hydra *merge* a list into a mapping, which fails): ``~study.sweep.K`` then
      ``+study.sweep.K=V``.
    """
    from omegaconf import OmegaConf

    overrides = [_quote_home(_choice_override(o)) for o in overrides]
    plain = [o for o in overrides if not SWEEP_OVERRIDE.match(o)]
    sweeps = [o for o in overrides if SWEEP_OVERRIDE.match(o)]
    if not sweeps:
        return list(overrides)
    base = compose(plain)
    out = list(plain)
    for override in sweeps:
        key, value = SWEEP_OVERRIDE.match(override).groups()
        if OmegaConf.select(base, key, default=None) is None:
            out.append(f"+{key}={value}")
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


def multirun_jobs(overrides: list[str]) -> list[list[str]]:
    """The jobs of ``--multirun``: the product of the sweep overrides' values, as Hydra's basic
    sweeper makes them (public parser API)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.core.override_parser.types import ValueType

    axes = []
    for override in OverridesParser.create().parse_overrides(overrides):
        if not override.is_sweep_override():
            axes.append([override.input_line])
            continue
        key, line = override.get_key_element(), override.input_line
        if override.value_type == ValueType.INTERVAL_SWEEP:
            raise ConfigError(
                f"{line}: interval() is for a sweeper that samples values, which --multirun "
                "does not have; give the values (a,b,c) or range(start,stop,step)"
            )
        if override.value_type == ValueType.GLOB_CHOICE_SWEEP:  # a config group's options
            options = config_groups().get(override.key_or_group.lstrip("+~"))
            if options is None:
                raise ConfigError(
                    f"{line}: glob() chooses among a config group's options, and "
                    f"{override.key_or_group} is not a group (groups: {', '.join(config_groups())})"
                )
            values = override.value().filter(options)
        else:
            values = list(override.sweep_string_iterator())
        if not values:
            raise ConfigError(f"{line}: gives no value, so --multirun would run no job")
        axes.append([f"{key}={value}" for value in values])
    return [list(job) for job in itertools.product(*axes)]


def check_overrides(overrides: list[str], multirun: bool = False) -> list[str]:
    """Refuse the commonest mistakes with one line naming the key (and a suggestion).

    - ``study=fig5``: a study is added to the config with ``+study=fig5``;
    - a key the config does not have (``deployment.rate=5``, ``foo=1``, ``+foo=1``, which
      Hydra would accept): for the run sections the message and suggestion are those of
      :func:`pipeline.config.schema.check_key`, for the others they come from their YAML files;
    - a field of another type of a run section (``deployment.c_over_n`` with the uniform
      scheme) says which type has it;
    - ``KEY=1,2`` without ``--multirun``.

    Returns the overrides unchanged; a mistake raises :class:`~pipeline.errors.ConfigError`.
    """
    from hydra.core.override_parser.overrides_parser import OverridesParser

    for raw in overrides:  # Hydra would answer with its grammar and a link
        if "=" not in raw and not raw.startswith("~"):
            key = raw.lstrip("+")
            hint = "; python -m pipeline --help lists the studies" if key == "study" else ""
            raise ConfigError(f"{raw}: no value given: {raw}=VALUE{hint}")
    try:  # deployment.scheme=NAME selects a group option, as normalize_overrides makes it
        normalized = [_quote_home(_choice_override(o)) for o in overrides]
        parsed = OverridesParser.create().parse_overrides(normalized)
    except (*hydra_errors(), ValueError) as exc:  # ValueError: an integer of 4,300+ digits
        raise ConfigError(_grammar_error(overrides, normalized, exc)) from None
    groups = config_groups()
    for o in parsed:
        if o.is_delete() and o.key_or_group in SECTIONS:  # a key of one may go (its default)
            raise ConfigError(
                f"{o.input_line}: every run needs its {o.key_or_group} section (it cannot be "
                "removed); select another option or set its keys instead"
            )
        if o.key_or_group == "study" and not (o.is_add() or o.is_force_add() or o.is_delete()):
            raise ConfigError(
                f"{o.input_line}: use +{o.input_line} (a study is added to the config with '+')"
            )
        if o.is_sweep_override() and not multirun:
            raise ConfigError(
                f"{o.input_line} is a sweep over values: add --multirun (-m) for one job per "
                "value, or sweep within one study with study.sweep.KEY=[...]"
            )
    selections = [o.input_line for o in parsed if o.key_or_group in groups and not o.is_delete()]
    if multirun and selections:  # one job's group selections tell which keys exist
        selections = multirun_jobs(selections)[0]
    try:
        base = _plain(compose(selections))
    except hydra_errors() as exc:
        raise ConfigError(one_line(exc)) from None
    for o in parsed:
        key = o.key_or_group
        if key in groups or o.is_hydra_override() or o.is_delete() or o.package is not None:
            continue  # a group option (Hydra names an unknown one), Hydra's own, a deletion
        section = key.split(".")[0]
        added = o.is_add() or o.is_force_add()
        if section == "study" and "study" not in base:
            raise ConfigError(f"{o.input_line}: no study given: add +study=NAME")
        if section not in base:
            raise ConfigError(_unknown_top_level(o.input_line, key, list(base)))
        if _has_key(base, key):
            continue
        if section in SECTIONS:
            if added:
                continue  # added to a run section: the section's validation names a stray key
            raise ConfigError(_not_in_run_section(o.input_line, key, base))
        if section == "study" and (added or key.startswith("study.sweep.")):
            continue  # a study's own structure: sweep axes, dispersion distributions
        raise ConfigError(_not_in_section(o.input_line, key, base))
    return list(overrides)


def _grammar_error(overrides: list[str], normalized: list[str], exc: BaseException) -> str:
    """Hydra's grammar error, with the override it is about (it names only a position)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parser = OverridesParser.create()
    for raw, override in zip(overrides, normalized, strict=True):
        try:
            parser.parse_overrides([override])
        except (*hydra_errors(), ValueError) as one:
            shown = raw if len(raw) <= 80 else f"{raw[:60]}... ({len(raw):,} characters)"
            reason = one_line(one)
            reason = reason if len(reason) <= 200 else f"{reason[:200]}..."
            return f"{shown}: not an override Hydra can read ({reason})"
    return one_line(exc)


def _plain(node) -> dict[str, Any]:
    from omegaconf import OmegaConf

    return OmegaConf.to_container(node, resolve=False)


def _has_key(tree: Mapping[str, Any], dotted: str) -> bool:
    node: Any = tree
    for part in dotted.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return False
        node = node[part]
    return True


def check_key_message(where: str, dotted: str) -> str:
    """The message of :func:`pipeline.config.schema.check_key` for a run-config key."""
    try:
        check_key(where, dotted)
    except ConfigError as exc:
        return str(exc)
    return f"{where}: unknown key {dotted}"


def _unknown_top_level(line: str, key: str, sections: list[str]) -> str:
    leaf = key.split(".")[-1]
    # A run-section key typed without its section (``rate_mps=5``), else a close name.
    dotted = [f"{s}.{k}" for s, sec in SECTIONS.items() for k in sec.leaves()]
    same_leaf = [d for d in dotted if d.rsplit(".", 1)[1] == leaf]
    close = same_leaf or difflib.get_close_matches(key, dotted + sections, n=1)
    hint = f"; did you mean {close[0]}?" if close else ""
    return f"{line}: unknown key {key} (the config's sections: {', '.join(sections)}{hint})"


def _not_in_run_section(line: str, key: str, base: Mapping[str, Any]) -> str:
    """``key`` is absent from the composed run section: a typo, or another type's field."""
    from tetherlift.validation import field_specs

    section_name, _, leaf = key.partition(".")
    section = SECTIONS[section_name]
    chosen = base[section_name].get(section.key) if section.key else None
    if "." in leaf or leaf not in section.leaves() or chosen is None:
        return check_key_message(line, key)
    owners = [name for name, cls in section.types().items() if leaf in field_specs(cls)]
    select = " or ".join(f"{section_name}.{section.key}={name}" for name in owners)
    fields = ", ".join(k for k in base[section_name] if k != section.key) or "none"
    return (
        f"{line}: {key} is not a field of the {chosen!r} {section.kind} (its fields: "
        f"{fields}); it belongs to {select}: give that first"
    )


def _not_in_section(line: str, key: str, base: Mapping[str, Any]) -> str:
    """``key`` is absent from a section that is not a run section (runner, outputs, paths)."""
    import yaml

    section_name = key.split(".")[0]
    known = [f"{section_name}.{k}" for k in flatten(base[section_name])]
    close = difflib.get_close_matches(key, known, n=1)
    hint = f"; did you mean {close[0]}?" if close else ""
    leaf = key[len(section_name) + 1 :]
    plus = "+" if section_name == "study" else ""  # a study is added with '+'
    given = (base.get("study") or {}).get("name") if section_name == "study" else None
    others = [  # the group's other options that have this key (not the one given)
        f"{plus}{section_name}={path.stem}"
        for path in sorted((CONF_DIR / section_name).glob("*.yaml"))
        if path.stem != given and leaf in flatten(_yaml_node(path, yaml))
    ]
    where = f"; it is a key of {' or '.join(others)}: give that first" if others else ""
    hint = "" if others else hint  # the key exists, in another option: no look-alike
    shown = ", ".join(known) if len(known) <= 12 else ", ".join(known[:12]) + ", ..."
    return f"{line}: unknown key {key} (known: {shown}{hint}{where})"


def _yaml_node(path: Path, yaml) -> dict[str, Any]:
    node = yaml.safe_load(path.read_text()) or {}
    return node.get(path.parent.name, node) if path.parent.name == "study" else node


# -- the paper's configuration of a study ----------------------------------------------------

#: The sections of a composed config that decide a study's numbers (not where or how it runs).
RESULT_SECTIONS = (*SECTIONS, "study")


def result_config(config: Mapping[str, Any]) -> dict[str, Any]:
    """The part of a composed config that decides a study's numbers, flattened to dotted keys
    (a sweep range ``{start, stop, step}`` stays one value). The ``study`` keys that
    ``conf/config.yaml`` gives every study (limits such as a maximum run count) are not part
    of it: they decide how a study runs, not what it computes."""
    flat = _flatten_ranges(
        {k: config[k] for k in RESULT_SECTIONS if isinstance(config.get(k), Mapping)}
    )
    limits = {f"study.{k}" for k in _study_limits()}
    return {k: v for k, v in flat.items() if k not in limits}


@functools.cache
def _study_limits() -> tuple[str, ...]:
    base = _plain(compose([]))
    return tuple(flatten(base.get("study") or {}))


def _flatten_ranges(tree: Mapping[str, Any]) -> dict[str, Any]:
    """:func:`flatten`, an empty mapping or a range ``{start, stop, step}`` kept as one value
    (a copy: the flat config is cached)."""
    flat = flatten(tree, leaf=lambda m: not m or set(m) == RANGE_KEYS)
    return {k: dict(v) if isinstance(v, Mapping) else v for k, v in flat.items()}


@functools.cache
def _paper_result_items(study: str) -> tuple[tuple[str, Any], ...]:
    from omegaconf import OmegaConf

    plain = OmegaConf.to_container(compose([f"+study={study}"]), resolve=True)
    return tuple(result_config(plain).items())


def paper_result_config(study: str) -> dict[str, Any]:
    """:func:`result_config` of ``+study=STUDY`` as its study file gives it: the paper's
    configuration of a paper study."""
    return dict(_paper_result_items(study))


#: A key that one of two configs gives and the other does not.
ABSENT = "(not set)"


def paper_configuration(config: Mapping[str, Any]) -> dict[str, Any] | None:
    """Whether a composed study config is the paper's, as the table's provenance records it
    when the study is planned (the report reads it there and never composes): the study's
    name, the digest of the files its paper configuration is composed from
    (:func:`pipeline.config.sources.study_sources_digest`) and the ``[key, this config's
    value, the paper's]`` of each key of :func:`result_config` in which they differ (none:
    the paper's configuration). None where the study has no paper configuration (no study
    of that name to compose)."""
    import json

    name = (config.get("study") or {}).get("name")
    if not name:
        return None
    try:
        paper = json.loads(json.dumps(paper_result_config(name), default=str))
    except hydra_errors():
        return None
    here = json.loads(json.dumps(result_config(config), default=str))
    differences = [
        [k, here.get(k, ABSENT), paper.get(k, ABSENT)]
        for k in sorted(set(here) | set(paper))
        if here.get(k, ABSENT) != paper.get(k, ABSENT)
    ]
    return {"study": name, "sources_sha256": study_sources_digest(name),
            "differences": differences}  # fmt: skip
