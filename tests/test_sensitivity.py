"""``+study=sensitivity``: spec checks, seeded Saltelli samples as ordinary runs, Sobol'
indices against a closed form, and a small study end to end."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from pipeline.__main__ import compose_plain
from pipeline.config import ConfigError
from pipeline.sensitivity import analyze, sample_matrix, validate_spec
from pipeline.sweep import expand_study

SMALL = ["+study=sensitivity", "study.sensitivity.n=8", "study.sensitivity.bootstrap=50"]


@pytest.fixture(scope="module")
def spec() -> dict:
    return compose_plain(*SMALL)["study"]["sensitivity"]


def test_samples_are_ordinary_runs_seeded_and_within_bounds(spec):
    runs, swept = expand_study(compose_plain(*SMALL))
    d = len(validate_spec(spec)["parameters"])
    assert len(runs) == 8 * (d + 2) and len(swept) == d
    assert runs == expand_study(compose_plain(*SMALL))[0]  # same seed, same runs
    other = expand_study(compose_plain(*SMALL, "study.sensitivity.seed=7"))[0]
    assert other != runs
    x = sample_matrix(spec)
    for j, (low, high) in enumerate(validate_spec(spec)["parameters"].values()):
        assert low <= x[:, j].min() and x[:, j].max() <= high
    assert {r["deployment"]["scheme"] for r in runs} == {"uniform"}


BAD = [
    ({"n": 12}, r"study\.sensitivity\.n must be a power of 2 >= 2"),
    ({"outputs": ["gain"]}, r"study\.sensitivity\.outputs: unknown metric 'gain'"),
    ({"parameters": {"initial": {"pich_deg": [0, 1]}}},
     r"unknown key initial\.pich_deg \(did you mean initial\.pitch_deg\?\)"),
    ({"parameters": {"initial.pitch_deg": [1, 0]}}, r"high must be > low"),
    ({"parameters": {"deployment.scheme": [1, 2]}}, r"deployment\.scheme is not a number"),
    ({"confidence": 1.5}, r"confidence must be in \(0, 1\)"),
    ({"samples": 3}, r"study\.sensitivity: unknown key 'samples'"),
]  # fmt: skip


@pytest.mark.parametrize(("change", "message"), BAD)
def test_bad_specs_are_one_line(spec, change, message):
    with pytest.raises(ConfigError, match=message) as info:
        validate_spec({**spec, **change})
    assert "\n" not in str(info.value)


def test_indices_of_an_additive_model_match_the_closed_form():
    """Y = 3 x1 + x2 (x3 inert), uniform inputs on [0, 1]: no interactions, so S1 = ST, and
    S1_i = a_i^2 / sum a^2 = 0.9, 0.1, 0."""
    spec = {
        "n": 1024, "seed": 3, "bootstrap": 200,
        "outputs": ["apogee_gain_km"],
        "parameters": {"initial.pitch_deg": [0, 1], "initial.roll_deg": [0, 1],
                       "initial.pitch_rate": [0, 1]},
    }  # fmt: skip
    x = sample_matrix(spec)
    frame = pd.DataFrame(x, columns=list(spec["parameters"]))
    frame["apogee_gain_km"] = 3 * x[:, 0] + x[:, 1]
    frame["status"] = "released"
    result = analyze(spec, frame)["outputs"]["apogee_gain_km"]
    np.testing.assert_allclose(result["S1"], [0.9, 0.1, 0.0], atol=0.03)
    np.testing.assert_allclose(result["ST"], [0.9, 0.1, 0.0], atol=0.03)
    assert all(c > 0 for c in result["S1_conf"][:2])
    # A sample not released drops its whole Saltelli group (and only it).
    frame.loc[7, "status"] = "no_release"
    dropped = analyze(spec, frame)["outputs"]["apogee_gain_km"]
    assert dropped["groups_dropped"] == 1 and dropped["groups_used"] == 1023


def test_small_study_end_to_end(tmp_path):
    """N = 8 (80 runs) from the command line: the table, the summary with indices and the
    reading, the figure; a second invocation computes nothing."""
    args = [*SMALL, "paths.data=d", "paths.reports=r"]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    out = subprocess.run([sys.executable, "-m", "pipeline", *args], cwd=tmp_path,
                         capture_output=True, text=True, timeout=300, env=env)  # fmt: skip
    assert out.returncode == 0, out.stderr
    frame = pd.read_parquet(tmp_path / "d/sensitivity/metrics.parquet")
    assert len(frame) == 80 and frame["run_id"].is_unique and "taut" in frame.columns
    summary = json.loads((tmp_path / "r/sensitivity_summary.json").read_text())
    assert summary["runs"] == 80 and len(summary["parameters"]) == 8
    gain = summary["outputs"]["apogee_gain_km"]
    assert len(gain["S1"]) == len(gain["ST"]) == 8
    assert "dominates" in summary["sentences"]["apogee_gain_km"]
    assert (tmp_path / "r/sensitivity.png").read_bytes()[:4] == b"\x89PNG"
    index = (tmp_path / "r/index.md").read_text()
    assert "Global sensitivity (Sobol' indices)" in index and "| apogee gain |" in index
    again = subprocess.run([sys.executable, "-m", "pipeline", *args], cwd=tmp_path,
                           capture_output=True, text=True, timeout=300, env=env)  # fmt: skip
    assert again.returncode == 0 and "80 runs (0 computed, 80 cached)" in again.stderr
