"""JSON numbers for whole columns at once, as fixed-width fields of bytes.

A run's MCAP holds about ten thousand numbers; Python's ``"%.6f" % x`` costs about 150 ns
each, most of a recording's time. Here a column of values becomes a ``(..., width)`` array of
ASCII bytes with a handful of NumPy operations: the value is scaled to an integer
(``x * 10**6``) and its digits are the remainders of divisions by ten. Every value of a column
gets the same width, right-aligned with leading spaces (JSON allows white space before a
value), so that all the messages of a channel have one length and are rows of one byte matrix
(:class:`Template`).

Each field holds the number Python's ``%`` would write, rounded the same way: where scaling
could round differently from Python's correctly rounded conversion (a value within a few ulps
of a half-way point, about one value in 10^7, or one too large to scale exactly), that value is
formatted by ``%`` itself. :func:`significant` writes ``d.ddddde+XX`` (the value ``%.{n}g``
writes, always in exponent form); :func:`exact` writes ``repr`` (the shortest text that reads
back as the same float). Non-finite values are ``null``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

_SPACE, _MINUS, _POINT, _ZERO = (ord(c) for c in " -.0")
_NULL = b"null"
#: Powers of ten exact in float64 (10**22 is the largest).
_EXACT_POWER = 22
_POW10 = 10 ** np.arange(19, dtype=np.int64)


def _count_digits(n: np.ndarray) -> np.ndarray:
    """Decimal digits of non-negative int64s (1 for 0)."""
    return np.searchsorted(_POW10, n, side="right").clip(1)


def _write_digits(out: np.ndarray, n: np.ndarray, width: int) -> None:
    """``n``'s last ``width`` decimal digits into ``out[..., :width]`` (zero-padded)."""
    n = n.copy()
    for j in range(width - 1, -1, -1):
        out[..., j] = n % 10 + _ZERO
        n //= 10


def _rounds_like_python(scaled: np.ndarray) -> np.ndarray:
    """Where rounding ``scaled`` (one float rounding away from the exact product) to an
    integer surely gives what rounding the exact product gives."""
    fraction = np.abs(scaled - np.floor(scaled) - 0.5)
    return (fraction > 4 * np.spacing(scaled)) & (np.abs(scaled) < 2.0**52)


def _patch(fields: np.ndarray, where: np.ndarray, texts: Sequence[bytes]) -> np.ndarray:
    """Put ``texts`` (right-aligned) in the fields at ``where``, widening all if needed."""
    if not texts:
        return fields
    width = max(fields.shape[-1], max(map(len, texts)))
    if width > fields.shape[-1]:
        wider = np.full((*fields.shape[:-1], width), _SPACE, dtype=np.uint8)
        wider[..., width - fields.shape[-1] :] = fields
        fields = wider
    rows = fields.reshape(-1, width)
    for index, text in zip(np.flatnonzero(where.ravel()).tolist(), texts, strict=True):
        rows[index] = np.frombuffer(text.rjust(width), dtype=np.uint8)
    return fields


def text(values: Sequence[str | bytes]) -> np.ndarray:
    """Strings as right-aligned fields ``(N, width)`` (for values formatted elsewhere)."""
    encoded = [v.encode() if isinstance(v, str) else v for v in values]
    width = max(map(len, encoded), default=0)
    joined = b"".join(v.rjust(width) for v in encoded)
    return np.frombuffer(joined, dtype=np.uint8).reshape(len(encoded), width).copy()


def integers(values: np.ndarray) -> np.ndarray:
    """``"%d" % v`` of integers, as fields ``values.shape + (width,)``."""
    values = np.asarray(values, dtype=np.int64)
    magnitude = np.abs(values)
    digits = _count_digits(magnitude)
    negative = values < 0
    width = int((digits + negative).max(initial=1))
    out = np.empty((*values.shape, width), dtype=np.uint8)
    _write_digits(out, magnitude, width)
    column = np.arange(width)
    start = width - digits[..., None]
    out[column < start] = _SPACE
    out[negative[..., None] & (column == start - 1)] = _MINUS
    return out


def fixed(values: np.ndarray, decimals: int) -> np.ndarray:
    """``"%.{decimals}f" % v`` of floats, as fields ``values.shape + (width,)``."""
    values = np.asarray(values, dtype=np.float64)
    finite = np.isfinite(values)
    scaled = np.where(finite, values, 0.0) * float(10**decimals)
    exact = finite & _rounds_like_python(scaled)
    n = np.where(exact, np.abs(np.rint(scaled)), 0).astype(np.int64)
    whole, fraction = np.divmod(n, 10**decimals)
    digits = _count_digits(whole)
    negative = np.signbit(values)
    whole_width = int((digits + negative).max(initial=1))
    width = whole_width + (1 + decimals if decimals else 0)
    out = np.empty((*values.shape, width), dtype=np.uint8)
    _write_digits(out[..., :whole_width], whole, whole_width)
    column = np.arange(whole_width)
    start = whole_width - digits[..., None]
    head = out[..., :whole_width]
    head[column < start] = _SPACE
    head[negative[..., None] & (column == start - 1)] = _MINUS
    if decimals:
        out[..., whole_width] = _POINT
        _write_digits(out[..., whole_width + 1 :], fraction, decimals)
    inexact = ~exact
    texts = [
        (f"%.{decimals}f" % v).encode() if np.isfinite(v) else _NULL
        for v in values[inexact].tolist()
    ]
    return _patch(out, inexact, texts)


def significant(values: np.ndarray, digits: int) -> np.ndarray:
    """Floats to ``digits`` significant digits (the value ``"%.{digits}g" % v`` writes), as
    ``d.ddde+XX`` fields ``values.shape + (width,)``."""
    values = np.asarray(values, dtype=np.float64)
    finite = np.isfinite(values)
    nonzero = finite & (values != 0)
    a = np.where(nonzero, np.abs(values), 1.0)
    exponent = np.floor(np.log10(a)).astype(np.int64)
    good = nonzero.copy()
    n = np.zeros(values.shape, dtype=np.float64)
    for _ in range(3):  # log10 may be one off; rounding may carry into the next decade
        shift = digits - 1 - exponent
        in_range = np.abs(shift) <= _EXACT_POWER
        scale = 10.0 ** np.abs(np.where(in_range, shift, 0))  # exact
        scaled = np.where(shift >= 0, a * scale, a / scale)
        n = np.rint(scaled)
        good = nonzero & in_range & _rounds_like_python(scaled)
        carry = (n >= 10.0**digits).astype(np.int64) - (n < 10.0 ** (digits - 1))
        if not np.any(carry[good]):
            break
        exponent += np.where(good, carry, 0)
    good &= (n >= 10.0 ** (digits - 1)) & (n < 10.0**digits)
    n = np.where(good, n, 0).astype(np.int64)
    exponent = np.where(good, exponent, 0)
    negative = np.signbit(values)
    exponent_digits = max(2, int(_count_digits(np.abs(exponent)).max(initial=1)))
    # [sign] d . d..d e [+-] XX
    width = 1 + 1 + (1 + digits - 1 if digits > 1 else 0) + 2 + exponent_digits
    out = np.empty((*values.shape, width), dtype=np.uint8)
    out[..., 0] = np.where(negative, _MINUS, _SPACE)
    mantissa = out[..., 1 : 1 + digits + (digits > 1)]
    _write_digits(mantissa[..., :1], n // 10 ** (digits - 1), 1)
    if digits > 1:
        mantissa[..., 1] = _POINT
        _write_digits(mantissa[..., 2:], n % 10 ** (digits - 1), digits - 1)
    tail = out[..., width - 2 - exponent_digits :]
    tail[..., 0] = ord("e")
    tail[..., 1] = np.where(exponent < 0, _MINUS, ord("+"))
    _write_digits(tail[..., 2:], np.abs(exponent), exponent_digits)
    zero = finite & (values == 0)
    python = ~good & ~zero
    texts = [
        (f"%.{digits - 1}e" % v).encode() if np.isfinite(v) else _NULL
        for v in values[python].tolist()
    ]
    zeros = [b"-0" if v else b"0" for v in negative[zero].tolist()]
    out = _patch(out, zero, zeros)
    return _patch(out, python, texts)


def exact(values: np.ndarray) -> np.ndarray:
    """``repr`` of floats (the shortest text that reads back as the same float), as fields
    ``values.shape + (width,)``: integral values by their digits, the others by ``repr``."""
    values = np.asarray(values, dtype=np.float64)
    integral = np.isfinite(values) & (values == np.trunc(values)) & (np.abs(values) < 1e16)
    whole = integers(np.where(integral, values, 0).astype(np.int64))
    negative_zero = integral & (values == 0) & np.signbit(values)
    out = np.empty((*values.shape, whole.shape[-1] + 2), dtype=np.uint8)
    out[..., :-2] = whole
    out[..., -2:] = np.frombuffer(b".0", dtype=np.uint8)
    other = ~integral | negative_zero
    texts = [repr(v).encode() if np.isfinite(v) else _NULL for v in values[other].tolist()]
    return _patch(out, other, texts)


class Template:
    """A JSON message with number slots, filled for many messages at once.

    ``pieces`` are the ``k + 1`` literal byte strings around ``k`` slots; :meth:`fill` takes
    one field array ``(N, width)`` per slot and returns the ``N`` messages as the rows of one
    ``(N, length)`` byte matrix.
    """

    def __init__(self, pieces: Sequence[bytes]):
        self.pieces = [bytes(p) for p in pieces]

    @property
    def slots(self) -> int:
        return len(self.pieces) - 1

    def fill(self, fields: Sequence[np.ndarray]) -> np.ndarray:
        if len(fields) != self.slots:
            raise ValueError(f"{self.slots} slots but {len(fields)} fields")
        rows = fields[0].shape[0] if fields else 1
        length = sum(map(len, self.pieces)) + sum(f.shape[-1] for f in fields)
        out = np.empty((rows, length), dtype=np.uint8)
        position = 0
        for piece, field in zip(self.pieces, [*fields, None], strict=True):
            if piece:
                out[:, position : position + len(piece)] = np.frombuffer(piece, dtype=np.uint8)
                position += len(piece)
            if field is not None:
                out[:, position : position + field.shape[-1]] = field
                position += field.shape[-1]
        return out
