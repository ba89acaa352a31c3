"""``+study=dispersion``: seeded sampling, spec validation, and a small study end to end."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from pipeline.app import compose_plain
from pipeline.config.schema import ConfigError, build_case, run_id
from pipeline.execution.study import plan_study, run_plan
from pipeline.studies.dispersion import _round, round_significant, sample_cases
from pipeline.studies.sweep import expand_study

KEYS = [
    "deployment.rate_mps",
    "initial.pitch_deg",
    "initial.pitch_rate",
    "initial.roll_deg",
    "initial.roll_rate",
]


@pytest.fixture(scope="module")
def config() -> dict:
    return compose_plain("+study=dispersion")


@pytest.fixture(scope="module")
def base_run(config) -> dict:
    return build_case(config).run_config()


def _rid(run) -> str:
    return run_id(build_case(run))


def spec(config, **changes) -> dict:
    return {**config["study"]["dispersion"], **changes}


def test_the_study_config(config, base_run):
    assert config["study"]["dispersion"]["n"] == 2000
    assert config["outputs"]["trajectories"] is False
    assert base_run["deployment"] == {"scheme": "uniform", "rate_mps": 13.3}
    assert isinstance(config["study"]["dispersion"]["valley_threshold_km"], float)


def test_same_seed_same_runs_other_seed_other_samples(config, base_run):
    cfg = compose_plain("+study=dispersion", "study.dispersion.n=50")
    runs, swept = expand_study(cfg)
    again, _ = expand_study(compose_plain("+study=dispersion", "study.dispersion.n=50"))
    assert len(runs) == 50 and swept == KEYS  # the dispersed keys become Parquet columns
    assert [_rid(r) for r in runs] == [_rid(r) for r in again] and runs == again
    assert len({_rid(r) for r in runs}) == 50
    cases = sample_cases(spec(config, n=50), base_run)
    assert cases == sample_cases(spec(config, n=50), base_run)
    assert [c["deployment.rate_mps"] for c in cases] == [r["deployment"]["rate_mps"] for r in runs]
    other = sample_cases(spec(config, n=50, seed=7), base_run)
    for key in KEYS:
        assert not {c[key] for c in cases} & {c[key] for c in other}, key
    # Growing n keeps the first samples (and so their cached runs); so does adding a key.
    assert sample_cases(spec(config, n=80), base_run)[:50] == cases
    wider = spec(config, n=50)
    wider["distributions"] = {**wider["distributions"], "orbit": {"true_anomaly_deg":
                              {"dist": "uniform", "low": 0.0, "high": 360.0}}}  # fmt: skip
    assert [{k: c[k] for k in KEYS} for c in sample_cases(wider, base_run)] == cases


def test_pinned_samples():
    """Regression pin: a change here (NumPy's algorithms, the key streams, the rounding) gives
    every dispersion run a new run id, so no cached run is reused."""
    dists = {
        "initial.pitch_deg": {"dist": "normal", "mean": 0, "std": 1},
        "deployment.rate_mps": {"dist": "uniform", "low": 10, "high": 20},
    }
    assert sample_cases({"n": 2, "seed": 1, "distributions": dists}, {}) == [
        {"deployment.rate_mps": 12.864512082, "initial.pitch_deg": -1.71698630014},
        {"deployment.rate_mps": 13.1480311849, "initial.pitch_deg": -0.179167495996},
    ]


def test_samples_follow_their_distributions(config, base_run):
    n = 4000
    cases = sample_cases(
        {
            "n": n,
            "seed": 1,
            "distributions": {
                "deployment.rate_mps": {"dist": "normal", "std_rel": 0.02},  # dotted form
                "initial": {
                    "pitch_deg": {"dist": "normal", "mean": 1.5, "std": 2.0},
                    "roll_deg": {"dist": "uniform", "low": -3.0, "high": 5.0},
                    "roll_rate": {"dist": "uniform", "low_rel": -0.1, "high_rel": 0.1},
                },
            },
        },
        base_run,
    )
    rate = np.array([c["deployment.rate_mps"] for c in cases])
    assert abs(rate.mean() - 13.3) < 4 * 0.266 / math.sqrt(n)
    assert rate.std() == pytest.approx(0.266, rel=0.05)
    pitch = np.array([c["initial.pitch_deg"] for c in cases])
    assert pitch.mean() == pytest.approx(1.5, abs=0.15)
    assert pitch.std() == pytest.approx(2, rel=0.05)
    roll = np.array([c["initial.roll_deg"] for c in cases])
    assert -3 <= roll.min() < -2.9 and 4.9 < roll.max() <= 5
    assert roll.mean() == pytest.approx(1, abs=0.15)
    assert {c["initial.roll_rate"] for c in cases} == {0.0}  # relative to a nominal of 0
    # 12 significant digits: the printed value is the value, on every machine.
    assert all(float(f"{v:.12g}") == v for c in cases for v in c.values())
    assert any(len(repr(c["initial.pitch_deg"])) > 10 for c in cases)


BAD_SPECS = [
    ({"n": 0}, r"^study\.dispersion\.n must be an integer >= 1, got 0$"),
    ({"n": 2.5}, r"study\.dispersion\.n must be an integer >= 1, got 2\.5"),
    ({"seed": -1}, r"study\.dispersion\.seed must be an integer >= 0, got -1"),
    ({"samples": 3}, r"study\.dispersion: unknown key 'samples'"),
    ({"valley_threshold_km": "low"}, r"valley_threshold_km must be a finite number"),
    ({"distributions": {}}, r"study\.dispersion\.distributions must be a non-empty mapping"),
    ({"distributions": {"initial": {"pich_deg": {"dist": "normal", "std": 1}}}},
     r"study\.dispersion\.distributions\.initial\.pich_deg: unknown key initial\.pich_deg"),
    ({"distributions": {"initial.pitch_deg": {"dist": "gauss", "std": 1}}},
     r"initial\.pitch_deg\.dist must be one of normal, uniform, got 'gauss'"),
    ({"distributions": {"initial.pitch_deg": {"dist": "normal", "std": -1}}},
     r"^study\.dispersion\.distributions\.initial\.pitch_deg\.std must be >= 0, got -1$"),
    ({"distributions": {"initial.pitch_deg": {"dist": "normal", "std_rel": -0.1}}},
     r"initial\.pitch_deg\.std_rel must be >= 0, got -0\.1"),
    ({"distributions": {"initial.pitch_deg": {"dist": "normal", "std": 1, "std_rel": 1}}},
     r"initial\.pitch_deg: a normal distribution needs exactly one of std, std_rel"),
    ({"distributions": {"initial.pitch_deg": {"dist": "normal", "sigma": 1}}},
     r"initial\.pitch_deg: unknown parameter 'sigma' of a normal distribution"),
    ({"distributions": {"initial.pitch_deg": {"dist": "uniform", "low": 2, "high": 1}}},
     r"initial\.pitch_deg\.high must be >= low, got low=2 high=1"),
    ({"distributions": {"initial.pitch_deg": {"dist": "uniform", "low": 2}}},
     r"initial\.pitch_deg: a uniform distribution needs low, high or low_rel, high_rel"),
    ({"distributions": {"deployment.scheme": {"dist": "normal", "std": 1}}},
     r"deployment\.scheme: deployment\.scheme is not a number and cannot be dispersed"),
    ({"distributions": {"deployment.c_over_n": {"dist": "normal", "std_rel": 0.1}}},
     r"deployment\.c_over_n: the nominal value is null; give mean"),
    ({"distributions": {"deployment.c_over_n": {"dist": "normal", "mean": 1, "std_rel": 0.1}}},
     r"deployment\.c_over_n: the nominal value is null; give std"),
    ({"distributions": {"deployment.c_over_n": {"dist": "uniform", "low_rel": 0, "high_rel": 1}}},
     r"deployment\.c_over_n: the nominal value is null; give low, high"),
]  # fmt: skip


@pytest.mark.parametrize(("change", "message"), BAD_SPECS)
def test_bad_specs_are_refused_with_one_line(config, base_run, change, message):
    with pytest.raises(ConfigError, match=message) as info:
        sample_cases(spec(config, **change), base_run)
    assert "\n" not in str(info.value)


def test_a_sampled_value_out_of_range_names_the_run(tmp_path):
    with pytest.raises(ConfigError, match=r"deployment\.rate_mps must be > 0, got -.*in the run"):
        plan_study(
            compose_plain(
                "+study=dispersion",
                "study.dispersion.n=200",
                "study.dispersion.distributions.deployment.rate_mps.std_rel=1.0",
                f"paths.data={tmp_path}",
            )
        )


def test_a_dispersed_key_cannot_also_be_swept():
    with pytest.raises(ConfigError, match=r"initial\.roll_deg is also a sweep axis"):
        expand_study(compose_plain("+study=dispersion", "+study.sweep.initial.roll_deg=[0, 10]"))


def test_cases_are_nominals_with_common_samples(config):
    cfg = compose_plain("+study=dispersion", "study.dispersion.n=20")
    cfg["study"]["cases"] = [{"deployment.rate_mps": 13.3}, {"deployment.rate_mps": 20.0}]
    runs, _ = expand_study(cfg)
    assert len(runs) == 40
    low, high = runs[:20], runs[20:]
    assert np.mean([r["deployment"]["rate_mps"] for r in high]) == pytest.approx(20, rel=0.02)
    assert [r["initial"] for r in low] == [r["initial"] for r in high]


@pytest.mark.slow
def test_a_large_sample_is_held_as_columns():
    """The run table holds the samples as columns (a case per run as a dict is hundreds of MB for a
    million runs): case by case what sample_cases gives, nominal cases' keys included, in
    far less memory than the dicts."""
    import tracemalloc

    from pipeline.config.plan import CaseColumns
    from pipeline.studies.sweep import run_table

    n = 20_000
    cfg = compose_plain("+study=dispersion", f"study.dispersion.n={n}")
    cfg["study"]["cases"] = [{"orbit.eccentricity": 0.01}, {"orbit.eccentricity": 0.02}]
    tracemalloc.start()
    table = run_table(cfg)
    held_mb = tracemalloc.get_traced_memory()[0] / 1e6
    tracemalloc.stop()
    assert isinstance(table.cases, CaseColumns) and len(table) == len(table.cases) == 2 * n
    first = build_case({**cfg, "orbit": {**cfg["orbit"], "eccentricity": 0.01}}).run_config()
    samples = sample_cases(cfg["study"]["dispersion"], first)
    assert table.cases[:3] == [{"orbit.eccentricity": 0.01, **c} for c in samples[:3]]
    assert table.cases[n - 1] == {"orbit.eccentricity": 0.01, **samples[-1]}
    assert table.cases[n]["orbit.eccentricity"] == table.cases[-1]["orbit.eccentricity"] == 0.02
    assert all(type(v) is float for v in table.cases[-1].values())
    with pytest.raises(IndexError):
        table.cases[2 * n]
    tracemalloc.start()
    as_dicts = list(table.cases)
    dicts_mb = tracemalloc.get_traced_memory()[0] / 1e6
    tracemalloc.stop()
    assert len(as_dicts) == 2 * n and held_mb < dicts_mb / 3, (held_mb, dicts_mb)


def test_rounding_in_bulk_is_the_formatted_rounding_bit_for_bit():
    """round_significant is float(f"{v:.12g}") on every value, to the bit: sampled values of
    every magnitude, decimal half-way cases at the 13th digit (the arithmetic path is never
    trusted near a half), powers of ten, signed zeros, subnormals and non-finite values."""
    rng = np.random.default_rng(4)
    mantissas, exponents = rng.integers(10**11, 10**12, 20_000), rng.integers(-20, 10, 20_000)
    halfway = [float(f"{m}5e{e}") for m, e in zip(mantissas, exponents, strict=True)]
    values = np.concatenate([
        rng.normal(13.3, 0.3, 50_000), rng.uniform(-0.1, 0.1, 50_000),
        10.0 ** rng.uniform(-40, 40, 50_000) * rng.choice([-1.0, 1.0], 50_000), halfway,
        [0.0, -0.0, math.inf, -math.inf, math.nan, 5e-324, 1e-310, 1.7976931348623157e308,
         999999999999.5, 9.999999999995, 1e22, 1e23, 1e-22, 0.1, 0.3, 2.5, -2.5],
    ])  # fmt: skip
    expected = np.array([_round(v) for v in values.tolist()])
    got = round_significant(values)
    square = round_significant(values[:170_016].reshape(-1, 8))  # any shape
    assert square.shape == (21_252, 8) and np.array_equal(
        square.reshape(-1), got[:170_016], equal_nan=True
    )
    assert np.array_equal(got.view(np.int64)[~np.isnan(got)],
                          expected.view(np.int64)[~np.isnan(expected)])  # fmt: skip
    assert np.array_equal(np.isnan(got), np.isnan(expected))


def test_too_many_runs_are_refused_before_a_sample_is_drawn(monkeypatch):
    import pipeline.studies.dispersion as dispersion

    def never(*args, **kwargs):
        raise AssertionError("samples drawn before the count was checked")

    monkeypatch.setattr(dispersion, "sample_columns", never)
    cfg = compose_plain("+study=dispersion", "study.dispersion.n=20000000")
    message = r"^study\.dispersion\.n gives 20,000,000 runs, .* \(a smaller study\.dispersion\.n,"
    with pytest.raises(ConfigError, match=message):
        plan_study(cfg)


@pytest.mark.slow
def test_small_study_end_to_end(tmp_path):
    """N = 50 through the command line: cached runs, the Parquet columns, the summary, the
    figure and the index section; then a second time, nothing is computed."""
    args = ["+study=dispersion", "study.dispersion.n=50", "runner.workers=2",
            "paths.data=d", "paths.reports=r"]  # fmt: skip
    out = subprocess.run(
        [sys.executable, "-m", "pipeline", *args],
        cwd=tmp_path, capture_output=True, text=True, timeout=300,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    frame = pd.read_parquet(tmp_path / "d/dispersion/metrics.parquet")
    assert len(frame) == 50 and frame["run_id"].is_unique
    assert set(KEYS) <= set(frame.columns) and frame["initial.roll_deg"].nunique() == 50
    assert not (tmp_path / "d/dispersion/runs").exists()  # trajectories off
    summary = json.loads((tmp_path / "r/dispersion_summary.json").read_text())
    assert (summary["n"], summary["seed"], summary["runs"]) == (50, 20240601, 50)
    rel = frame[frame["status"] == "released"]
    assert summary["released"] == len(rel) > 40
    gain = rel["apogee_gain_km"]
    for key, value in (("mean", gain.mean()), ("p5", gain.quantile(0.05)),
                       ("p50", gain.median()), ("p95", gain.quantile(0.95))):  # fmt: skip
        assert summary["apogee_gain_km"][key] == pytest.approx(value, rel=1e-9), key
    threshold = summary["valley_threshold_km"]
    assert summary["p_below_threshold"] == pytest.approx((gain < threshold).mean())
    lo, hi = summary["p_below_threshold_ci95"]
    assert 0 <= lo <= summary["p_below_threshold"] <= hi <= 1
    assert summary["inclination_change_deg"]["count"] == len(rel)
    assert summary["nominal"]["deployment.rate_mps"] == 13.3
    assert (tmp_path / "r/dispersion.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "<svg" in (tmp_path / "r/dispersion.svg").read_text()[:2000]
    index = (tmp_path / "r/index.md").read_text()
    assert "## Dispersion (Monte Carlo)" in index and "P(apogee gain <" in index
    assert json.loads((tmp_path / "r/claims.json").read_text()) == []
    assert not [p for p in tmp_path.rglob("*") if p.name.endswith(".tmp")]
    cfg = compose_plain(*args[:2], "runner.backend=serial", f"paths.data={tmp_path}/d")
    again = run_plan(plan_study(cfg))
    assert again["computed"] == 0 and again["cached"] == 50
