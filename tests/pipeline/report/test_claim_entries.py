"""A ``claims.json`` entry carries its measured value and its criterion, or is refused.

The report's claims are built by :func:`pipeline.report.claims.claim` in each artefact module;
these tests call it (and :func:`write_claims`) in-process, with values whose entry and file
text are known by hand.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.report import DEVIATES, NOT_REPRODUCIBLE, REPRODUCED
from pipeline.report._io import ReportFiles
from pipeline.report.claims import claim, write_claims

ARGS = {"id": "t.x", "statement": "x is 1", "tolerance": "|x - 1| <= 0.1",
        "evidence": "x.parquet", "artefact": "fig0"}  # fmt: skip


def _claim(measured, verdict=True, **changes):
    return claim(**{**ARGS, **changes}, measured=measured, verdict=verdict)


def test_an_entry_holds_every_field_and_its_measured_value():
    entry = _claim({"x": np.float64(1.0000004), "runs": np.int64(3), "per_e": [0.5, math.nan]})
    assert entry == {
        "id": "t.x",
        "statement": "x is 1",
        "measured": {"x": 1.0, "runs": 3, "per_e": [0.5, None]},  # six digits; NaN as null
        "tolerance": "|x - 1| <= 0.1",
        "verdict": REPRODUCED,
        "evidence": "x.parquet",
        "artefact": "fig0",
    }
    assert _claim(0.0, False)["verdict"] == DEVIATES
    assert _claim(0, NOT_REPRODUCIBLE)["measured"] == 0  # zero is a value
    assert _claim(False)["measured"] is False
    assert _claim([math.nan, 2.0])["measured"] == [None, 2.0]  # one value of two measured


@pytest.mark.parametrize(
    "measured",
    [None, math.nan, math.inf, np.float64("nan"), {}, [], "", {"x": None, "y": [None, math.nan]}],
)
@pytest.mark.parametrize("verdict", [True, False, NOT_REPRODUCIBLE])
def test_a_verdict_without_its_measured_value_is_refused(measured, verdict):
    with pytest.raises(ValueError, match=r"claim 't\.x': no measured value"):
        _claim(measured, verdict)


@pytest.mark.parametrize("tolerance", ["", "   ", None])
def test_a_verdict_without_its_criterion_is_refused(tolerance):
    with pytest.raises(ValueError, match=r"claim 't\.x': no criterion"):
        _claim(1.0, tolerance=tolerance)


def test_an_unknown_verdict_is_refused_by_name():
    with pytest.raises(ValueError, match=r"verdict must be one of .*got 'maybe'"):
        _claim(1.0, "maybe")


def test_claims_json_is_indented_strict_json(tmp_path):
    entry = _claim(1.0)
    with ReportFiles.staging(tmp_path) as out:
        write_claims(out, [entry])
        out.publish()
    assert (tmp_path / "claims.json").read_text() == (
        "[\n"
        "  {\n"
        '    "id": "t.x",\n'
        '    "statement": "x is 1",\n'
        '    "measured": 1.0,\n'
        '    "tolerance": "|x - 1| <= 0.1",\n'
        '    "verdict": "reproduced",\n'
        '    "evidence": "x.parquet",\n'
        '    "artefact": "fig0"\n'
        "  }\n"
        "]\n"
    )
    with ReportFiles.staging(tmp_path) as out, pytest.raises(ValueError, match="JSON"):
        write_claims(out, [{**entry, "measured": math.nan}])  # not through claim(): refused
