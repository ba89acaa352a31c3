"""Reading a run's MCAP back (with the ``mcap`` reader): its state series and its release."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterator
from typing import Any

import numpy as np
from mcap.reader import make_reader

from .schema import RELEASE_TOPIC, STATE_FIELDS, STATE_TOPIC


def read_state_series(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """Read ``/tether/state`` back: one float array per field (``null`` as NaN).

    Parameters
    ----------
    path : path-like
        An MCAP file written by :func:`write_mcap_file`.

    Returns
    -------
    dict of str to numpy.ndarray
        By :data:`STATE_FIELDS` and any other field the file has, in sample order.
    """
    values: dict[str, list[float]] = {name: [] for name in STATE_FIELDS}
    for sample in _json_messages(path, STATE_TOPIC):
        for name in sample:  # a file may have fields this version's trajectory has not
            values.setdefault(name, [])
        for name, column in values.items():
            value = sample.get(name)
            column.append(math.nan if value is None else value)
    return {name: np.asarray(v, dtype=float) for name, v in values.items()}


def read_release(path: str | os.PathLike[str]) -> dict[str, Any] | None:
    """Read the ``/tether/release`` message back, or ``None`` if the run was not released.

    Parameters
    ----------
    path : path-like
        An MCAP file written by :func:`write_mcap_file`.

    Returns
    -------
    dict or None
        ``release_time_s``, ``position_km`` and ``velocity_kms`` (arrays of 3) and the
        metrics; ``null`` values as NaN.
    """
    for release in _json_messages(path, RELEASE_TOPIC):
        out = {k: math.nan if v is None else v for k, v in release.items()}
        for key in ("position_km", "velocity_kms"):
            out[key] = np.array([math.nan if v is None else v for v in release[key]])
        return out
    return None


def _json_messages(path: str | os.PathLike[str], topic: str) -> Iterator[dict[str, Any]]:
    """The decoded JSON messages of ``topic``, in log-time order."""
    with open(path, "rb") as stream:
        for _, _, message in make_reader(stream).iter_messages(topics=[topic]):
            yield json.loads(message.data)


def is_complete(path: str | os.PathLike[str]) -> bool:
    """A whole MCAP file: magic at both ends and a readable summary (a truncated or foreign
    file is not)."""
    try:
        with open(path, "rb") as stream:
            return make_reader(stream).get_summary() is not None
    except Exception:  # the mcap reader raises its own and struct errors on damaged files
        return False
