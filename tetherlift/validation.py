"""Declared, checked parameters: every input dataclass states its fields' types and bounds once.

A parameter is a dataclass field made with :func:`param`; its metadata holds the bounds, the
allowed choices and a one-line description. :func:`check_fields` (called in
``__post_init__``) converts and checks every field, raising ``ValueError`` with one line that
names ``section.field`` and the value. The pipeline reads the same metadata
(:func:`field_specs`) to build its configuration schema, so names, types and bounds are
written in one place.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import typing
from dataclasses import dataclass
from typing import Any

import numpy as np

_NUMBER_TYPES = (float, int, np.number)


@dataclass(frozen=True)
class Spec:
    """What a field accepts. ``kind`` is ``float``, ``int``, ``str`` or ``bool``; an optional
    field (``float | None``) has ``optional=True``."""

    name: str
    kind: type
    optional: bool = False
    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    choices: tuple[str, ...] | None = None
    doc: str = ""
    required: bool = True  #: no default value
    default: Any = None

    def bounds_text(self) -> str:
        """``> 0``, ``<= 1000`` or an interval such as ``in [0, 1)``."""
        low = (f"({self.gt:g}", f"> {self.gt:g}") if self.gt is not None else None
        low = (f"[{self.ge:g}", f">= {self.ge:g}") if self.ge is not None else low
        high = (f"{self.lt:g})", f"< {self.lt:g}") if self.lt is not None else None
        high = (f"{self.le:g}]", f"<= {self.le:g}") if self.le is not None else high
        if low and high:
            return f"in {low[0]}, {high[0]}"
        return (low or high or ("", ""))[1]


def param(
    default: Any = dataclasses.MISSING,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    choices: tuple[str, ...] | None = None,
    doc: str = "",
) -> Any:
    """A dataclass field with bounds (``gt``/``ge``/``lt``/``le``), choices and a description."""
    meta = {"gt": gt, "ge": ge, "lt": lt, "le": le, "choices": choices, "doc": doc}
    return dataclasses.field(default=default, metadata={"tetherlift": meta})


@functools.cache
def field_specs(cls: type) -> dict[str, Spec]:
    """The :class:`Spec` of every init field of the dataclass ``cls``, in declaration order."""
    hints = typing.get_type_hints(cls)
    out: dict[str, Spec] = {}
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        kind, optional = _kind(hints[f.name])
        meta = f.metadata.get("tetherlift", {})
        default = f.default
        if f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        required = default is dataclasses.MISSING
        out[f.name] = Spec(
            f.name, kind, optional, required=required, default=None if required else default, **meta
        )
    return out


def _kind(hint: Any) -> tuple[type, bool]:
    args = typing.get_args(hint)
    if args and type(None) in args:
        (inner,) = (a for a in args if a is not type(None))
        return _kind(inner)[0], True
    if typing.get_origin(hint) is typing.Literal:
        return str, False
    return hint, False


def convert(where: str, spec: Spec, value: Any) -> Any:
    """``value`` converted to the field's type and checked; ``ValueError`` names ``where``."""
    kind = spec.kind
    if type(value) is float and kind is float:  # the common case, first
        if value - value != 0.0:  # inf or nan
            raise ValueError(f"{where} must be finite, got {value!r}")
        return _bounded(where, spec, value + 0.0)  # -0.0 -> 0.0: one value, one run id
    if value is None:
        if spec.optional:
            return None
        raise ValueError(f"{where} must be given, got None")
    if kind is str:
        if not isinstance(value, str):
            raise ValueError(f"{where} must be a string, got {value!r}")
        if spec.choices is not None and value not in spec.choices:
            raise ValueError(f"{where} must be one of {', '.join(spec.choices)}; got {value!r}")
        return value
    if kind is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{where} must be true or false, got {value!r}")
        return value
    # bool is an int subclass: refuse it for numbers (a YAML 'yes' is no mass).
    if isinstance(value, bool) or not isinstance(value, _NUMBER_TYPES):
        kind_text = "an integer" if kind is int else "a number"
        raise ValueError(f"{where} must be {kind_text}, got {value!r}")
    try:  # an integer beyond a float's range (10**400) is not finite either
        as_float = float(value)
    except OverflowError:
        as_float = math.inf
    if kind is int:
        if not math.isfinite(as_float) or value != int(value):
            raise ValueError(f"{where} must be a finite integer, got {_short(value)}")
        return _bounded(where, spec, int(value))
    if not math.isfinite(as_float):
        raise ValueError(f"{where} must be finite, got {_short(value)}")
    return _bounded(where, spec, as_float + 0.0)


def _short(value: object) -> str:
    """``value`` as a message shows it: a number of hundreds of digits, by its size."""
    text = repr(value)
    return text if len(text) <= 40 else f"a number of {len(text)} digits"


def _bounded(where: str, spec: Spec, value: float | int) -> float | int:
    if (
        (spec.gt is not None and not value > spec.gt)
        or (spec.ge is not None and not value >= spec.ge)
        or (spec.lt is not None and not value < spec.lt)
        or (spec.le is not None and not value <= spec.le)
    ):
        raise ValueError(f"{where} must be {spec.bounds_text()}, got {value!r}")
    return value


def check_fields(obj: Any, section: str) -> None:
    """Convert and check every field of the frozen dataclass ``obj`` in place."""
    for name, spec in field_specs(type(obj)).items():
        object.__setattr__(obj, name, convert(f"{section}.{name}", spec, getattr(obj, name)))
