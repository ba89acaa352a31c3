"""Reading a run's MCAP back (with the ``mcap`` reader): its state series and its release."""

from __future__ import annotations

import json
import math
import os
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
    samples = _json_messages(path, STATE_TOPIC)
    names = dict.fromkeys(STATE_FIELDS)
    for sample in samples:  # a file may have fields this version's trajectory has not
        names.update(dict.fromkeys(sample))
    # One list a field, then one conversion: None (``null``, or a field a sample lacks) is NaN.
    return {name: np.array([s.get(name) for s in samples], dtype=float) for name in names}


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


def _json_messages(path: str | os.PathLike[str], topic: str) -> list[dict[str, Any]]:
    """The decoded JSON messages of ``topic``, in log-time order (ties in file order).

    Read in file order and sorted here (the reader's own log-time order merges the messages
    one by one through a heap: twice the time), and decoded as one JSON array."""
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        messages = [(m.log_time, m.data) for _, _, m in
                    reader.iter_messages(topics=[topic], log_time_order=False)]  # fmt: skip
    messages.sort(key=lambda entry: entry[0])  # stable: ties keep their order in the file
    return json.loads(b"[" + b",".join(data for _, data in messages) + b"]")


def is_complete(path: str | os.PathLike[str]) -> bool:
    """A whole MCAP file: magic at both ends and a readable summary (a truncated or foreign
    file is not)."""
    try:
        with open(path, "rb") as stream:
            return make_reader(stream).get_summary() is not None
    except Exception:  # the mcap reader raises its own and struct errors on damaged files
        return False
