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

import pipeline.studies.sensitivity as sensitivity
from pipeline.app import compose_plain
from pipeline.config.schema import ConfigError
from pipeline.studies.sensitivity import analyze, sample_matrix, sobol_indices, validate_spec
from pipeline.studies.sweep import expand_study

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


def _ishigami(x: np.ndarray, a: float = 7.0, b: float = 0.1) -> np.ndarray:
    return np.sin(x[:, 0]) + a * np.sin(x[:, 1]) ** 2 + b * x[:, 2] ** 4 * np.sin(x[:, 0])


def _ishigami_samples(n: int, seed: int) -> tuple[dict, np.ndarray]:
    import warnings

    from SALib.sample import sobol as saltelli

    problem = {"num_vars": 3, "names": ["x1", "x2", "x3"], "bounds": [[-np.pi, np.pi]] * 3}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        x = saltelli.sample(problem, n, calc_second_order=False, seed=seed)
    return problem, x


def test_indices_of_the_ishigami_function_match_its_closed_form():
    """Ishigami's function (a = 7, b = 0.1, inputs uniform on [-pi, pi]): the variance and
    its parts are known in closed form, x3 acting only through its interaction with x1."""
    a, b = 7.0, 0.1
    _, x = _ishigami_samples(8192, seed=11)
    v1 = b * np.pi**4 / 5 + b**2 * np.pi**8 / 50 + 0.5
    v2 = a**2 / 8
    v13 = 8 * b**2 * np.pi**8 / 225
    total = v1 + v2 + v13
    si = sobol_indices(_ishigami(x, a, b), 3, resamples=100, confidence=0.95, seed=5)
    np.testing.assert_allclose(si["S1"], [v1 / total, v2 / total, 0.0], atol=0.02)
    np.testing.assert_allclose(si["ST"], [(v1 + v13) / total, v2 / total, v13 / total], atol=0.02)
    assert np.all(si["S1_conf"] > 0) and np.all(si["S1_conf"] < 0.05)


@pytest.mark.parametrize("values_at_once", [None, 7, 1000])
def test_the_bootstrap_is_salibs_bit_for_bit(monkeypatch, values_at_once):
    """The indices and their intervals are exactly what SALib's ``sobol.analyze`` gives on the
    same outputs and seed, however many rows are gathered at once (one, some, all)."""
    import warnings

    from SALib.analyze import sobol

    if values_at_once is not None:
        monkeypatch.setattr(sensitivity, "_GATHER_VALUES", values_at_once)
    problem, x = _ishigami_samples(256, seed=2)
    for y in (_ishigami(x), np.where(x[:, 0] > 0, 1.0, 0.0), np.full(len(x), 3.0)):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            theirs = sobol.analyze(problem, y, calc_second_order=False, num_resamples=40,
                                   conf_level=0.9, seed=20241214)  # fmt: skip
            ours = sobol_indices(y, 3, resamples=40, confidence=0.9, seed=20241214)
        for key in ("S1", "S1_conf", "ST", "ST_conf"):
            np.testing.assert_array_equal(ours[key], np.asarray(theirs[key]), err_msg=key)


@pytest.mark.slow
def test_the_bootstrap_holds_a_block_not_the_resample_matrix(monkeypatch):
    """Memory: SALib holds (N, resamples) arrays (16 MB each here); the bootstrap holds a
    block of a few MB, whatever N (numpy's allocations, traced)."""
    import tracemalloc
    import warnings

    from SALib.analyze import sobol

    monkeypatch.setattr(sensitivity, "_GATHER_VALUES", 200_000)  # 1.6 MB of float64
    problem, x = _ishigami_samples(4096, seed=3)
    y = _ishigami(x)
    peaks = []
    for analysis in (
        lambda: sobol_indices(y, 3, resamples=500, confidence=0.95, seed=1),
        lambda: sobol.analyze(problem, y, calc_second_order=False, num_resamples=500, seed=1),
    ):
        tracemalloc.start()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            analysis()
        peaks.append(tracemalloc.get_traced_memory()[1] / 1e6)
        tracemalloc.stop()
    ours_mb, salib_mb = peaks
    assert ours_mb < 8 < salib_mb, peaks


def test_too_many_runs_are_refused_before_a_sample_is_drawn(monkeypatch):
    """study.max_runs is checked on N (D + 2) before SALib draws anything (drawing 10 million
    samples first would take a minute and gigabytes to say no)."""
    from pipeline.execution.study import plan_study

    def never(*args, **kwargs):
        raise AssertionError("samples drawn before the count was checked")

    monkeypatch.setattr(sensitivity, "sample_matrix", never)
    cfg = compose_plain("+study=sensitivity", "study.sensitivity.n=1048576")
    message = (
        r"^study\.sensitivity\.n gives 10,485,760 runs, more than study\.max_runs="
        r"5,000,000 \(a smaller study\.sensitivity\.n, or raise study\.max_runs\)$"
    )
    with pytest.raises(ConfigError, match=message):
        plan_study(cfg)


@pytest.mark.slow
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
