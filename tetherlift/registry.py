"""Named plug-ins: deployment schemes, engines (and, in the pipeline, sinks and executors).

A :class:`Registry` maps configuration names to objects. Built-in entries are registered by
the module that defines them; third-party packages add theirs through an entry-point group
(``[project.entry-points."tetherlift.schemes"]`` in their ``pyproject.toml``), which every
process, a cluster worker on another host included, reads the first time it meets a name it
does not know.

A third-party plug-in that cannot be loaded (its module raises on import, it names a missing
attribute, it takes a built-in's name) is left out, not fatal: the registry records it as a
:class:`BrokenPlugin`, warns once (:class:`PluginWarning`, one line naming the distribution,
the entry point and the error), and everything else works. Only asking for that plug-in by
name (``name in REGISTRY``, ``REGISTRY[name]``) raises :class:`PluginLoadError` with the
same line.
"""

from __future__ import annotations

import difflib
import importlib
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from importlib.metadata import EntryPoint, entry_points
from typing import Any, Generic, TypeVar

T = TypeVar("T")

#: Every registry made, so that a command can tell at its end which plug-ins it left out.
_REGISTRIES: list[Registry] = []


class PluginWarning(UserWarning):
    """A third-party plug-in could not be loaded and is left out."""


class PluginLoadError(LookupError):
    """A plug-in that could not be loaded was asked for by name; the message is one line."""


@dataclass(frozen=True)
class BrokenPlugin:
    """A third-party plug-in of a registry that could not be loaded, and why."""

    kind: str  #: what the registry holds ("deployment scheme")
    name: str  #: its configuration name
    source: str  #: its distribution and entry point
    error: str  #: the error, one line

    def message(self) -> str:
        where = f"the {self.kind} plug-in {self.name!r} ({self.source})"
        return f"{where} cannot be loaded: {self.error}"


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _source(ep: EntryPoint) -> str:
    dist = getattr(ep, "dist", None)
    where = f"{dist.name} {dist.version}, " if dist is not None else ""
    return f"{where}entry point {ep.group}: {ep.name} = {ep.value}"


def broken_plugins() -> list[BrokenPlugin]:
    """The plug-ins that could not be loaded, of every registry that has read its entry
    points in this process (none is made to read them)."""
    return [b for r in _REGISTRIES if r._loaded for b in r._broken.values()]


class Registry(Generic[T]):
    """A name -> plug-in mapping that also loads the entry points of ``group``."""

    def __init__(self, kind: str, group: str | None = None) -> None:
        self.kind = kind  # "deployment scheme", for messages
        self.group = group
        self._items: dict[str, T] = {}
        self._lazy: dict[str, tuple[str, bool]] = {}
        self._broken: dict[str, BrokenPlugin] = {}
        self._loaded = group is None
        _REGISTRIES.append(self)

    def register(self, name: str, item: T) -> T:
        if (name in self._items and self._items[name] is not item) or name in self._lazy:
            raise ValueError(f"{self.kind} {name!r} is registered twice")
        self._items[name] = item
        self._broken.pop(name, None)  # registered by hand: usable, whatever its entry point
        return item

    def register_lazy(self, name: str, target: str, *, instance: bool = False) -> None:
        """Register ``"module:attribute"``, imported the first time ``name`` is looked up (a
        plug-in whose module is slow to import costs nothing until it is used); with
        ``instance=True`` the registered item is an instance of that class."""
        self._lazy[name] = (target, instance)

    def add(self, name: str) -> Callable[[T], T]:
        """Decorator: ``@SCHEMES.add("two-rate")`` above a class registers it."""
        return lambda item: self.register(name, item)

    @property
    def broken(self) -> list[BrokenPlugin]:
        """The third-party plug-ins of this registry that could not be loaded."""
        self._load_entry_points()
        return list(self._broken.values())

    def _load_entry_points(self) -> None:
        if self._loaded:
            return
        self._loaded = True
        for ep in entry_points(group=self.group):
            if ep.name in self._items or ep.name in self._lazy:
                continue  # a built-in (or one registered by hand) keeps its name
            try:
                item = ep.load()
            except Exception as exc:  # a plug-in's own bug: it is left out, not fatal
                broken = BrokenPlugin(self.kind, ep.name, _source(ep), _one_line(exc))
                self._broken[ep.name] = broken
                warnings.warn(broken.message(), PluginWarning, stacklevel=2)
                continue
            self._items[ep.name] = item

    def _check(self, name: object) -> None:
        broken = self._broken.get(name) if isinstance(name, str) else None
        if broken is not None:
            raise PluginLoadError(broken.message())

    def _resolve(self, name: str) -> None:
        entry = self._lazy.pop(name, None)
        if entry is not None:
            target, instance = entry
            module, _, attribute = target.partition(":")
            item = getattr(importlib.import_module(module), attribute)
            self._items[name] = item() if instance else item

    def __getitem__(self, name: str) -> T:
        if name not in self._items:
            self._resolve(name)
        if name not in self._items:
            self._load_entry_points()
            self._check(name)
        try:
            return self._items[name]
        except KeyError:
            raise KeyError(self.unknown(name)) from None

    def get(self, name: str, default: Any = None) -> T | Any:
        return self[name] if name in self else default

    def unknown(self, name: Any) -> str:
        """``unknown ... 'x' (known: a, b; did you mean 'y'?)``."""
        names = sorted(self)
        close = difflib.get_close_matches(str(name), names, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        return f"unknown {self.kind} {name!r} (known: {', '.join(names)}{hint})"

    def __contains__(self, name: object) -> bool:
        """Whether ``name`` is registered; asking for a plug-in that could not be loaded
        raises :class:`PluginLoadError` (its one line), so that a command selecting it says
        why instead of calling it unknown."""
        if name not in self._items and name not in self._lazy:
            self._load_entry_points()
            self._check(name)
        return name in self._items or name in self._lazy

    def __iter__(self) -> Iterator[str]:
        self._load_entry_points()
        return iter([*self._items, *self._lazy])

    def __len__(self) -> int:
        self._load_entry_points()
        return len(self._items) + len(self._lazy)

    def items(self) -> list[tuple[str, T]]:
        self._load_entry_points()
        for name in list(self._lazy):
            self._resolve(name)
        return list(self._items.items())
