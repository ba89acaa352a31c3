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
    """One ``claims.json`` entry; a boolean ``verdict`` means reproduced / deviates."""
    if isinstance(verdict, bool):
        verdict = REPRODUCED if verdict else DEVIATES
    if verdict not in VERDICTS:
        raise ValueError(f"verdict must be one of {VERDICTS}, got {verdict!r}")
    return {
        "id": id,
        "statement": statement,
        "measured": jsonable(measured),
        "tolerance": tolerance,
        "verdict": verdict,
        "evidence": evidence,
        "artefact": artefact,
    }


def write_claims(out: ReportFiles, claims: list[dict]) -> Path:
    return out.write_text("claims.json", json.dumps(claims, indent=2, allow_nan=False) + "\n")
