"""Claim entries of ``claims.json``: the paper's words, the measured value, the verdict.

Verdicts are computed from the data by each artefact module; nothing here decides one.
"""

from __future__ import annotations

import json
from pathlib import Path

from ._io import ReportFiles, jsonable

REPRODUCED = "reproduced"
DEVIATES = "deviates"
NOT_REPRODUCIBLE = "not reproducible from the text"
VERDICTS = (REPRODUCED, DEVIATES, NOT_REPRODUCIBLE)


def claim(
    id: str,
    statement: str,
    measured,
    tolerance: str,
    verdict: str | bool,
    evidence: str,
    artefact: str,
) -> dict:
    """One ``claims.json`` entry; a boolean ``verdict`` means reproduced / deviates.

    A verdict stands on what was measured and the criterion it was judged by: a claim whose
    ``measured`` holds no value (``None``, NaN, an empty or all-missing container) or whose
    ``tolerance`` is empty is refused (``ValueError``), never written without them.
    """
    if isinstance(verdict, bool):
        verdict = REPRODUCED if verdict else DEVIATES
    if verdict not in VERDICTS:
        raise ValueError(f"verdict must be one of {VERDICTS}, got {verdict!r}")
    value = jsonable(measured)
    if not _holds_a_value(value):
        raise ValueError(f"claim {id!r}: no measured value ({measured!r}) for its verdict")
    if not isinstance(tolerance, str) or not tolerance.strip():
        raise ValueError(f"claim {id!r}: no criterion (tolerance {tolerance!r}) for its verdict")
    return {
        "id": id,
        "statement": statement,
        "measured": value,
        "tolerance": tolerance,
        "verdict": verdict,
        "evidence": evidence,
        "artefact": artefact,
    }


def _holds_a_value(value) -> bool:
    """Whether a :func:`jsonable` value holds anything measured: a leaf that is not ``None``."""
    if isinstance(value, dict):
        return any(_holds_a_value(v) for v in value.values())
    if isinstance(value, list):
        return any(_holds_a_value(v) for v in value)
    return value is not None and value != ""


def write_claims(out: ReportFiles, claims: list[dict]) -> Path:
    return out.write_text("claims.json", json.dumps(claims, indent=2, allow_nan=False) + "\n")
