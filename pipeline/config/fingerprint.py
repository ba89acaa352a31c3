"""The model's fingerprint: what a run's numbers depend on besides its config.

A run id hashes the run config together with this fingerprint, which is complete by
construction: it covers all the code that can compute a run's numbers, not the file that
happens to define a class.

- the physics package: every file under ``tetherlift/`` (bytecode caches aside);
- NumPy's version (every engine's tension and release metrics are NumPy) and the engine's
  library and version (``Engine.version()``: heyoka, SciPy);
- every plug-in the run uses (its scheme, its engine, with their base classes, options and
  length-law functions): each distribution that provides the plug-in's top-level module,
  by name, version and the content of every file it installed (``Distribution.files``),
  and the files of every top-level module it provides as they are importable now (an
  editable install lists none of its sources; a module registered by hand may belong to no
  distribution at all).

Any edit to the physics or to any module of a plug-in's package, a new NumPy, heyoka or
SciPy, gives new run ids, so no cached row computed by other code is ever reused. (A comment
edit also recomputes: a stale number is worse than a recomputed one.) What is left out of
the id on purpose, and why, is :data:`pipeline.config.schema.OUTSIDE_RESULT`.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import importlib.util
import inspect
import subprocess
import sys
from collections.abc import Callable, Iterable
from pathlib import Path

import tetherlift as tl

PACKAGE_DIR = Path(tl.__file__).resolve().parent
#: The entry-point groups through which plug-ins join (:mod:`tetherlift.registry`).
PLUGIN_GROUPS = ("tetherlift.schemes", "tetherlift.engines", "tetherlift.sinks",
                 "tetherlift.executors")  # fmt: skip

Reader = Callable[[Path], bytes]


def _read(path: Path) -> bytes:
    return path.read_bytes()


def _is_source(path: Path) -> bool:
    """A file whose content counts: not a bytecode cache."""
    return path.suffix not in (".pyc", ".pyo") and "__pycache__" not in path.parts


def tree_files(root: Path) -> list[Path]:
    """Every file under ``root`` (bytecode caches aside), sorted; links to directories are
    not followed."""
    return sorted(p for p in Path(root).rglob("*") if p.is_file() and _is_source(p))


def _hash_files(paths: Iterable[Path], root: Path, read: Reader = _read) -> str:
    digest = hashlib.sha256()
    for path in sorted(paths):
        digest.update(str(path.relative_to(root)).encode() + b"\0")
        digest.update(read(path) + b"\0")
    return digest.hexdigest()


@functools.cache
def package_fingerprint() -> str:
    """sha256 of the physics package's files (every file under ``tetherlift/``)."""
    return _hash_files(tree_files(PACKAGE_DIR), PACKAGE_DIR)


# -- plug-ins ----------------------------------------------------------------------------------


def _top_levels(objects: Iterable[object]) -> list[str]:
    """The top-level modules whose code ``objects`` run: each object's module and, for a
    class, the modules of its bases; the physics package, the standard library and built-ins
    aside (the first is :func:`package_fingerprint`; the others are the interpreter's)."""
    modules: set[str] = set()
    for obj in objects:
        for item in (obj, *getattr(obj, "__mro__", ())):
            name = getattr(item, "__module__", None)
            if isinstance(name, str):
                modules.add(name.partition(".")[0])
    skip = {"tetherlift", "builtins", "__future__", *sys.stdlib_module_names}
    return sorted(modules - skip)


def plugin_objects(engine: str | None, scheme_type: type | None) -> list[object]:
    """What computes a run of ``engine`` and ``scheme_type``: the engine's class and options,
    the scheme's class and its length law's functions."""
    objects: list[object] = []
    if engine is not None:
        found = tl.ENGINES[engine]
        objects += [type(found), found.options_type]
    if scheme_type is not None:
        objects.append(scheme_type)
        law = getattr(scheme_type, "law", None)
        objects += [f for f in (getattr(law, "length", None), getattr(law, "speed", None)) if f]
    return objects


@functools.cache
def _entry_point_distributions() -> dict[str, tuple[importlib.metadata.Distribution, ...]]:
    """Top-level module -> the distributions whose plug-in entry points load from it (read
    from the entry points alone: finding the owner of any module scans every installed
    distribution's file list)."""
    found: dict[str, dict[str, importlib.metadata.Distribution]] = {}
    for group in PLUGIN_GROUPS:
        for ep in importlib.metadata.entry_points(group=group):
            dist = getattr(ep, "dist", None)
            if dist is not None:
                top = ep.value.partition(":")[0].partition(".")[0].strip()
                found.setdefault(top, {})[dist.metadata["Name"]] = dist
    return {top: tuple(dists.values()) for top, dists in found.items()}


@functools.cache
def _distributions_of(top: str) -> tuple[importlib.metadata.Distribution, ...]:
    """The installed distributions that provide the top-level module ``top`` (none for a
    module that is not installed, e.g. loaded from a file by hand)."""
    by_entry_point = _entry_point_distributions().get(top)
    if by_entry_point:
        return by_entry_point
    names = importlib.metadata.packages_distributions().get(top, [])
    return tuple(importlib.metadata.distribution(name) for name in dict.fromkeys(names))


def _provided_top_levels(dist: importlib.metadata.Distribution) -> list[str]:
    """The top-level modules a distribution provides (``top_level.txt``, else its files)."""
    text = dist.read_text("top_level.txt")
    if text:
        return [line.strip() for line in text.splitlines() if line.strip()]
    tops = set()
    for file in dist.files or ():
        first = file.parts[0]
        if first.endswith((".dist-info", ".egg-info", ".pth")) or first.startswith("__"):
            continue
        tops.add(first.removesuffix(".py"))
    return sorted(tops)


def _module_files(top: str) -> tuple[Path, list[Path]]:
    """``(root, files)`` of the importable top-level module ``top`` as it is now: the files
    of its package directories, or its one file."""
    module = sys.modules.get(top)
    locations, origin = None, None
    if module is not None:
        locations = getattr(module, "__path__", None)
        origin = getattr(module, "__file__", None)
    else:
        try:
            spec = importlib.util.find_spec(top)
        except (ImportError, ValueError):
            spec = None
        if spec is not None:
            locations, origin = spec.submodule_search_locations, spec.origin
    if locations:
        dirs = [Path(d).resolve() for d in locations]
        root = dirs[0].parent
        return root, [f for d in dirs for f in tree_files(d) if f.is_relative_to(root)]
    if origin and Path(origin).is_file():
        path = Path(origin).resolve()
        return path.parent, [path]
    return Path("/"), []


def plugin_sources(objects: Iterable[object]) -> list[tuple[str, Path]]:
    """Every file whose content goes into the fingerprint of code that runs ``objects``, as
    ``(label, path)``: the label names the file stably (distribution and path in it, or
    module and path), the path is where it is read."""
    sources: dict[str, Path] = {}
    todo, seen = _top_levels(objects), set()
    while todo:
        top = todo.pop()
        seen.add(top)
        for dist in _distributions_of(top):
            name = dist.metadata["Name"]
            for file in dist.files or ():
                path = Path(dist.locate_file(file))
                if _is_source(path) and path.is_file():
                    sources[f"{name}:{file}"] = path
            todo += [t for t in _provided_top_levels(dist) if t not in seen and t not in todo]
        root, files = _module_files(top)
        for path in files:
            sources.setdefault(f"{top}:{path.relative_to(root)}", path)
    return sorted(sources.items())


def _unlocated(objects: Iterable[object]) -> list[str]:
    """The source text of those ``objects`` whose module has no file (a class defined in
    ``python -c`` or a notebook): nothing on disk to hash, the code itself is."""
    texts = []
    for obj in objects:
        module = sys.modules.get(getattr(obj, "__module__", "") or "")
        if module is not None and getattr(module, "__file__", None):
            continue
        try:
            texts.append(inspect.getsource(obj))
        except (OSError, TypeError):
            texts.append(f"{getattr(obj, '__module__', '')}.{getattr(obj, '__qualname__', obj)}")
    return texts


def plugin_versions(objects: Iterable[object]) -> list[str]:
    """``name version`` of every distribution providing code of ``objects``."""
    return sorted({f"{d.metadata['Name']} {d.version}"
                   for top in _top_levels(objects) for d in _distributions_of(top)})  # fmt: skip


def sources_digest(sources: Iterable[tuple[str, Path]], read: Reader = _read) -> str:
    """sha256 of labelled files (``read(path)`` gives a file's bytes)."""
    digest = hashlib.sha256()
    for label, path in sources:
        digest.update(label.encode() + b"\0")
        digest.update(read(path) + b"\0")
    return digest.hexdigest()


def model_parts(engine: str | None, scheme_type: type | None, read: Reader = _read) -> list[str]:
    """What :func:`model_fingerprint` hashes (``read`` gives a file's bytes: a test reads
    them perturbed)."""
    parts = [
        _hash_files(tree_files(PACKAGE_DIR), PACKAGE_DIR, read)
        if read is not _read
        else package_fingerprint(),
        f"numpy {importlib.metadata.version('numpy')}",
    ]
    if engine is not None:
        parts.append(tl.ENGINES[engine].version())
    objects = plugin_objects(engine, scheme_type)
    if _top_levels(objects):
        parts += plugin_versions(objects)
        parts.append(sources_digest(plugin_sources(objects), read))
        parts += _unlocated(o for o in objects if _top_levels([o]))
    return parts


@functools.cache
def model_fingerprint(engine: str | None, scheme_type: type | None) -> str:
    """The fingerprint of runs on ``engine`` (None: no integration) with ``scheme_type``."""
    return hashlib.sha256("|".join(model_parts(engine, scheme_type)).encode()).hexdigest()[:16]


@functools.cache
def source_tree() -> dict[str, object]:
    """The checkout the code runs from: its commit and whether the code differs from it
    (``dirty``: uncommitted changes to the package, the pipeline or the configs)."""
    root = PACKAGE_DIR.parent

    def git(*args: str) -> str | None:
        try:
            out = subprocess.run(
                ["git", *args], cwd=root, capture_output=True, text=True, timeout=10, check=True
            )
        except (OSError, subprocess.SubprocessError):
            return None
        return out.stdout

    commit = git("rev-parse", "HEAD")
    if commit is None:
        return {"git_commit": None, "dirty": None}
    status = git("status", "--porcelain", "--", "tetherlift", "pipeline", "conf")
    return {"git_commit": commit.strip(), "dirty": bool(status and status.strip())}
