"""A channel's JSON messages formatted at once, as the rows of one byte array.

A run's MCAP holds about ten thousand numbers in some six hundred messages; formatting them
one by one is most of its cost. Here every number of a column is written into a fixed-width
field, right-aligned after spaces (JSON allows white space before a value), so that all the
messages of a channel have one length: a :class:`Template` fills them as the rows of an
``(N, length)`` byte array, its literal JSON copied into whole columns at once, and the packer
writes them without a Python call per message (:mod:`.pack`).

Fields hold exactly the number Python's ``%`` writes:

- :func:`integers` (``%d``) and :func:`fixed` (``%.6f``, ``%.9f``) are written with NumPy:
  the value scaled to an integer, its digits taken four at a time from a table. Where scaling
  could round differently from Python's correctly rounded conversion (a value within a few
  ulps of a half-way point, about one in 10^7, or too large to scale exactly), that value is
  written by ``%`` itself;
- :func:`significant` writes the value ``%.10g`` writes (10 significant digits, rounded the
  same way) in exponent form, ``d.ddddddddde+XX``, with NumPy likewise;
- :func:`exact` writes ``repr`` (the shortest text that reads back as the same float).

Non-finite values are ``null``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

_SPACE, _MINUS, _POINT = (ord(c) for c in " -.")
_NULL = b"null"
#: Powers of ten exact in float64 (10**22 is the largest).
_EXACT_POWER = 22
#: Integers of up to this many digits are written by :func:`_digits16`.
_MAX_DIGITS = 16
_POW10 = 10 ** np.arange(19, dtype=np.int64)
#: "%04d" of 0..9999 as four ASCII bytes in one little-endian u32.
_FOUR_DIGITS = np.frombuffer(b"".join(b"%04d" % i for i in range(10_000)), dtype="<u4")


def _count_digits(n: np.ndarray) -> np.ndarray:
    """Decimal digits of non-negative int64s (1 for 0)."""
    return np.searchsorted(_POW10, n, side="right").clip(1)


def _digits16(n: np.ndarray) -> np.ndarray:
    """``"%016d"`` of non-negative int64s below 10**16, as an ``(N, 16)`` byte array (four
    digits at a time, from a table)."""
    high, low = np.divmod(n, 10**8)
    out = np.empty((n.size, 4), dtype="<u4")
    out[:, 0], out[:, 1] = (_FOUR_DIGITS[g] for g in np.divmod(high, 10**4))
    out[:, 2], out[:, 3] = (_FOUR_DIGITS[g] for g in np.divmod(low, 10**4))
    return out.view(np.uint8)


def _signed_digits(magnitude: np.ndarray, negative: np.ndarray, digits: np.ndarray,
                   width: int) -> np.ndarray:  # fmt: skip
    """The last ``width`` of 16 digits of ``magnitude``, right-aligned: leading zeros as spaces
    (``digits`` digits are shown) and a minus sign before the first shown digit."""
    out = _digits16(magnitude)[:, _MAX_DIGITS - width :]
    column = np.arange(width, dtype=np.int16)
    start = (width - digits).astype(np.int16)[:, None]
    # Arithmetic on the bytes (no masked assignment): '0' - 16 = ' ', ' ' + 13 = '-'.
    blank = (column < start).view(np.uint8)
    minus = ((column == start - 1) & negative[:, None]).view(np.uint8)
    return out - (blank << 4) + minus * np.uint8(_MINUS - _SPACE)


def _rounds_like_python(scaled: np.ndarray) -> np.ndarray:
    """Where rounding ``scaled`` (one float rounding away from the exact product) to an
    integer surely gives what rounding the exact product gives."""
    fraction = np.abs(scaled - np.floor(scaled) - 0.5)
    return (fraction > 4 * np.abs(np.spacing(scaled))) & (np.abs(scaled) < 1e15)


def _patch(fields: np.ndarray, where: np.ndarray, texts: Sequence[bytes]) -> np.ndarray:
    """Put ``texts`` (right-aligned) in the rows of ``fields`` at ``where``, widening all if
    needed."""
    if not texts:
        return fields
    width = max(fields.shape[1], max(map(len, texts)))
    if width == fields.shape[1]:
        wider = fields.copy()
    else:
        wider = np.full((fields.shape[0], width), _SPACE, dtype=np.uint8)
        wider[:, width - fields.shape[1] :] = fields
    rows = np.flatnonzero(where)
    if rows.size != len(texts):
        raise ValueError(f"{len(texts)} texts for {rows.size} rows")
    joined = b"".join(t.rjust(width) for t in texts)  # all rows at once
    wider[rows] = np.frombuffer(joined, dtype=np.uint8).reshape(rows.size, width)
    return wider


def _text_fields(texts: Sequence[bytes]) -> np.ndarray:
    width = max(map(len, texts), default=0)
    joined = b"".join(t.rjust(width) for t in texts)
    return np.frombuffer(joined, dtype=np.uint8).reshape(len(texts), width)


def integers(values: np.ndarray) -> np.ndarray:
    """``"%d" % v`` of integers, as ``(N, width)`` fields."""
    flat = np.asarray(values, dtype=np.int64).reshape(-1)
    magnitude = np.abs(flat)
    big = magnitude >= 10 ** (_MAX_DIGITS - 1)  # with a sign, more than 16 characters: by %
    magnitude = np.where(big, 0, magnitude)
    digits = _count_digits(magnitude)
    negative = (flat < 0) & ~big
    width = int((digits + negative).max(initial=1))
    out = _signed_digits(magnitude, negative, digits, width)
    return _patch(out, big, [b"%d" % v for v in flat[big].tolist()])


def fixed(values: np.ndarray, decimals: int) -> np.ndarray:
    """``"%.{decimals}f" % v`` of floats, as ``(N, width)`` fields."""
    flat = np.asarray(values, dtype=np.float64).reshape(-1)
    finite = np.isfinite(flat)
    with np.errstate(over="ignore", invalid="ignore"):  # too large: written by % below
        scaled = np.where(finite, flat, 0.0) * float(10**decimals)
        exact = finite & _rounds_like_python(scaled)
    n = np.where(exact, np.abs(np.rint(scaled)), 0).astype(np.int64)
    negative = np.signbit(flat) & exact
    whole_digits = np.maximum(_count_digits(n) - decimals, 1)
    whole_width = int((whole_digits + negative).max(initial=1))
    digits = _signed_digits(n, negative, whole_digits + decimals, whole_width + decimals)
    if decimals:
        out = np.empty((flat.size, whole_width + 1 + decimals), dtype=np.uint8)
        out[:, :whole_width] = digits[:, :whole_width]
        out[:, whole_width] = _POINT
        out[:, whole_width + 1 :] = digits[:, whole_width:]
    else:
        out = digits
    inexact = ~exact
    texts = [(f"%.{decimals}f" % v).encode() if math.isfinite(v) else _NULL
             for v in flat[inexact].tolist()]  # fmt: skip
    return _patch(out, inexact, texts)


def significant(values: np.ndarray, digits: int) -> np.ndarray:
    """Floats to ``digits`` significant digits, the value ``"%.{digits}g" % v`` writes, as
    ``(N, width)`` fields in exponent form: ``-d.ddde+XX``."""
    if not 1 <= digits <= _MAX_DIGITS - 1:
        raise ValueError(f"significant digits must be 1 to {_MAX_DIGITS - 1}: {digits}")
    flat = np.asarray(values, dtype=np.float64).reshape(-1)
    regular = np.isfinite(flat) & (np.abs(flat) > 1e-90) & (np.abs(flat) < 1e90)
    a = np.where(regular, np.abs(flat), 1.0)
    with np.errstate(divide="ignore"):
        exponent = np.floor(np.log10(a)).astype(np.int64)
    shift = digits - 1 - exponent  # a * 10**shift has `digits` digits before the point
    up = shift >= 0
    power = _EXACT_POWERS[np.clip(np.abs(shift), 0, _EXACT_POWER)]
    scaled = np.where(up, a * power, a / power)  # one correctly rounded operation
    n = np.rint(scaled)
    good = regular & (np.abs(shift) <= _EXACT_POWER) & _rounds_like_python(scaled)
    good &= (n >= 10.0 ** (digits - 1)) & (n < 10.0**digits)  # else log10 was one off
    n = np.where(good, n, 10 ** (digits - 1)).astype(np.int64)
    exponent = np.where(good, exponent, 0)
    mantissa = _digits16(n)[:, _MAX_DIGITS - digits :]
    width = 1 + 1 + (digits > 1) + (digits - 1) + 4  # sign, d, point, d..d, e+XX
    out = np.empty((flat.size, width), dtype=np.uint8)
    out[:, 0] = np.where(np.signbit(flat), _MINUS, _SPACE)
    out[:, 1] = mantissa[:, 0]
    if digits > 1:
        out[:, 2] = _POINT
        out[:, 3 : 3 + digits - 1] = mantissa[:, 1:]
    out[:, -4] = ord("e")
    out[:, -3] = np.where(exponent < 0, _MINUS, ord("+"))
    out[:, -2:] = _TWO_DIGITS[np.abs(exponent)]
    other = ~good
    # Mostly zeros (a component at rest): written here, not by a call per value.
    texts = [(b"-0" if math.copysign(1.0, v) < 0 else b"0") if v == 0 else _exponent_form(v, digits)
             for v in flat[other].tolist()]  # fmt: skip
    return _patch(out, other, texts)


def _exponent_form(value: float, digits: int) -> bytes:
    if not math.isfinite(value):
        return _NULL
    if value == 0:
        return b"-0" if math.copysign(1.0, value) < 0 else b"0"
    return (f"%.{digits - 1}e" % value).encode()


#: 10**k, k = 0..22, exact in float64.
_EXACT_POWERS = np.array([10.0**k for k in range(_EXACT_POWER + 1)])
#: "%02d" of 0..99, two ASCII bytes each.
_TWO_DIGITS = np.frombuffer(b"".join(b"%02d" % i for i in range(100)), np.uint8).reshape(100, 2)


def exact(values: np.ndarray) -> np.ndarray:
    """``repr`` of floats (the shortest text that reads back as the same float), as
    ``(N, width)`` fields: integral values by their digits, the others by ``repr``."""
    flat = np.asarray(values, dtype=np.float64).reshape(-1)
    integral = np.isfinite(flat) & (flat == np.trunc(flat)) & (np.abs(flat) < 1e15)
    integral &= ~((flat == 0) & np.signbit(flat))  # -0.0: by repr
    whole = integers(np.where(integral, flat, 0).astype(np.int64))
    out = np.empty((flat.size, whole.shape[1] + 2), dtype=np.uint8)
    out[:, :-2] = whole
    out[:, -2:] = np.frombuffer(b".0", dtype=np.uint8)
    other = ~integral
    texts = [repr(v).encode() if math.isfinite(v) else _NULL for v in flat[other].tolist()]
    return _patch(out, other, texts)


def text(values: Sequence[str]) -> np.ndarray:
    """Strings (already JSON) as right-aligned ``(N, width)`` fields."""
    return _text_fields([v.encode() for v in values])


class Template:
    """A JSON message with slots: ``k + 1`` literal pieces around ``k`` slots.

    :meth:`fill` takes one ``(N, width)`` field array per slot and returns the ``N`` messages
    as the rows of one ``(N, length)`` byte array.
    """

    def __init__(self, pieces: Sequence[bytes]):
        self.pieces = [bytes(p) for p in pieces]
        self._arrays = [np.frombuffer(p, dtype=np.uint8) for p in self.pieces]

    @property
    def slots(self) -> int:
        return len(self.pieces) - 1

    def fill(self, fields: Sequence[np.ndarray]) -> np.ndarray:
        if len(fields) != self.slots:
            raise ValueError(f"{self.slots} slots but {len(fields)} fields")
        rows = fields[0].shape[0] if fields else 1
        length = sum(map(len, self.pieces)) + sum(f.shape[1] for f in fields)
        out = np.empty((rows, length), dtype=np.uint8)
        position = 0
        for piece, field in zip(self._arrays, [*fields, None], strict=True):
            if piece.size:
                out[:, position : position + piece.size] = piece
                position += piece.size
            if field is not None:
                out[:, position : position + field.shape[1]] = field
                position += field.shape[1]
        return out
