"""Named plug-ins: deployment schemes, engines (and, in the pipeline, sinks and executors).

A :class:`Registry` maps configuration names to objects. Built-in entries are registered by
the module that defines them; third-party packages add theirs through an entry-point group
(``[project.entry-points."tetherlift.schemes"]`` in their ``pyproject.toml``), which every
process, a cluster worker on another host included, reads the first time it meets a name it
does not know.
"""

from __future__ import annotations

import difflib
import importlib
from collections.abc import Callable, Iterator
from importlib.metadata import entry_points
from typing import Any, Generic, TypeVar

T = TypeVar("T")


class Registry(Generic[T]):
    """A name -> plug-in mapping that also loads the entry points of ``group``."""

    def __init__(self, kind: str, group: str | None = None) -> None:
        self.kind = kind  # "deployment scheme", for messages
        self.group = group
        self._items: dict[str, T] = {}
        self._lazy: dict[str, tuple[str, bool]] = {}
        self._loaded = group is None

    def register(self, name: str, item: T) -> T:
        if (name in self._items and self._items[name] is not item) or name in self._lazy:
            raise ValueError(f"{self.kind} {name!r} is registered twice")
        self._items[name] = item
        return item

    def register_lazy(self, name: str, target: str, *, instance: bool = False) -> None:
        """Register ``"module:attribute"``, imported the first time ``name`` is looked up (a
        plug-in whose module is slow to import costs nothing until it is used); with
        ``instance=True`` the registered item is an instance of that class."""
        self._lazy[name] = (target, instance)

    def add(self, name: str) -> Callable[[T], T]:
        """Decorator: ``@SCHEMES.add("two-rate")`` above a class registers it."""
        return lambda item: self.register(name, item)

    def _load_entry_points(self) -> None:
        if self._loaded:
            return
        self._loaded = True
        for ep in entry_points(group=self.group):
            if ep.name not in self._items:
                self.register(ep.name, ep.load())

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
        if name not in self._items and name not in self._lazy:
            self._load_entry_points()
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
