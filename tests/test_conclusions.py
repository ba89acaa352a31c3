"""The functions that state a conclusion, called in this process on small tables whose
answer is worked out here by hand: the optimizer's best trial and its feasibility, the
sensitivity headline, the dispersion statistics, the elliptic study's best and worst start.

``tests/test_headlines.py`` checks the same conclusions end to end, from the command line;
these tests are the ones a mutant of these functions runs (``docs/testing.md``): a
subprocess does not import the mutated code.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pandas as pd
import pytest

import tetherlift as tl
from pipeline.report.data import ReportData
from pipeline.report.dispersion import _outcomes, _stats, wilson_interval
from pipeline.report.elliptic import summarize as elliptic_summary
from pipeline.studies.optimize import _best, _bounds_excess, _params_of, lost, outcome, robust_value
from pipeline.studies.sensitivity import analyze, dominance_sentence, sample_matrix

# --- the optimizer ------------------------------------------------------------------------


def _trials() -> pd.DataFrame:
    return pd.DataFrame(
        {
            "number": [0, 1, 2, 3, 4, 5, 6],
            "design": ["uniform"] * 5 + ["profile"] * 2,
            "objective": ["nominal"] * 4 + ["robust", "nominal", "robust"],
            "feasible": [True, False, True, True, True, True, False],
            "value": [3.0, 9.0, np.nan, 5.0, 8.0, 7.0, 11.0],
        }
    )


def test_the_best_trial_is_the_highest_feasible_of_its_design_and_objective():
    # uniform/nominal: 9 is infeasible, NaN is no value, 8 is the robust objective's and 7
    # another design's: the best is trial 3 (5.0), not the first feasible one (3.0).
    assert _best(_trials(), "uniform", "nominal")["number"] == 3
    assert _best(_trials(), "uniform", "robust")["number"] == 4
    assert _best(_trials(), "profile", "nominal")["number"] == 5
    assert _best(_trials(), "profile", "robust") is None  # its one trial is infeasible


def _rows(status, taut, gain, tension) -> pd.DataFrame:
    return pd.DataFrame(
        {"status": status, "taut": taut, "apogee_gain_km": gain, "tension_max_N": tension}
    )


SPEC = {
    "objective": "apogee_gain_km",
    "percentile": 10.0,
    "constraints": {"tension_max_N": (-math.inf, 100.0)},
}


def test_lost_runs_are_those_not_released_or_slack():
    rows = _rows([tl.RELEASED, tl.RELEASED, "no_release", tl.FAILED], [1.0, 0.0, 1.0, 1.0],
                 [1.0] * 4, [0.0] * 4)  # fmt: skip
    assert lost(rows).tolist() == [False, True, True, True]


def test_the_bounds_excess_is_relative_to_the_bound_and_one_per_nan():
    rows = _rows([tl.RELEASED] * 3, [1.0] * 3, [1.0] * 3, [120.0, np.nan, 50.0])
    # (120 - 100) / 100 for the first row, 1 for the NaN, nothing for 50.
    assert _bounds_excess(rows, SPEC["constraints"]) == pytest.approx(1.2, rel=1e-12)
    low_and_high = {"tension_max_N": (60.0, 200.0)}  # 50 is 10 below the low bound of 60
    assert _bounds_excess(rows.iloc[[2]], low_and_high) == pytest.approx(10 / 200, rel=1e-12)
    small = {"apogee_gain_km": (0.25, 0.5)}  # bounds below 1 are scaled by 1, not by them
    assert _bounds_excess(rows.iloc[[0]], small) == pytest.approx(0.5, rel=1e-12)


def test_a_nominal_trials_value_is_its_run_and_its_violation_its_loss_and_bounds():
    taut = _rows([tl.RELEASED], [1.0], [50.0], [120.0])
    assert outcome(SPEC, taut, "nominal") == pytest.approx((50.0, 0.2), rel=1e-12)
    gone = _rows(["no_release"], [1.0], [40.0], [80.0])
    assert outcome(SPEC, gone, "nominal") == pytest.approx((40.0, 1.0), rel=1e-12)


def test_a_robust_trials_value_is_the_percentile_and_lost_runs_are_minus_infinity():
    gains = np.arange(1.0, 11.0)  # 1..10: the 10th percentile is 1 + 0.9 (1.9)
    kept = _rows([tl.RELEASED] * 10, [1.0] * 10, gains, [0.0] * 9 + [150.0])
    value, violation = outcome(SPEC, kept, "robust")
    assert value == pytest.approx(1.9, rel=1e-12)
    assert violation == pytest.approx(0.5, rel=1e-12)  # the one run 50 over the 100 bound
    # The lowest run lost: -inf at the lowest place, the percentile between it and 2 is -inf:
    # no value, and the violation counts the lost run (the slack one's bounds are not checked).
    one_lost = _rows([tl.RELEASED] * 10, [0.0] + [1.0] * 9, gains, [500.0] + [0.0] * 9)
    value, violation = outcome(SPEC, one_lost, "robust")
    assert math.isnan(value)
    assert violation == pytest.approx(1.0, rel=1e-12)


def test_a_trials_parameters_are_its_param_columns_by_run_key():
    row = pd.Series({"number": 4, "value": 3.0, "param.deployment.rate_mps": 13.0,
                     "param.deployment.rate1_mps": np.nan, "param_other": 1.0})  # fmt: skip
    assert _params_of(row) == {"deployment.rate_mps": 13.0}


# --- the sensitivity headline -------------------------------------------------------------


def test_the_headline_names_the_parameters_by_total_index():
    names = ["roll", "rate", "pitch", "mass"]
    entry = {"ST": [0.1, 0.7, 0.004, 0.2], "S1": [0.05, 0.6, 0.0, 0.1]}
    assert dominance_sentence("apogee gain", names, entry) == (
        "apogee gain: **rate** dominates (ST = 0.70, S1 = 0.60); then mass (ST = 0.20), "
        "roll (ST = 0.10); negligible (ST < 0.01): pitch; interactions matter "
        "(sum ST - sum S1 = 0.25)."
    )


def test_a_headline_without_interactions_or_followers_says_only_the_leader():
    entry = {"ST": [0.02, 0.95], "S1": [0.02, 0.94]}  # 0.02: neither a follower nor negligible
    assert dominance_sentence("release time", ["roll", "rate"], entry) == (
        "release time: **rate** dominates (ST = 0.95, S1 = 0.94)."
    )
    edge = {"ST": [0.05, 0.01, 0.9], "S1": [0.05, 0.01, 0.8]}  # 0.05 follows; 0.01 is not < 0.01
    assert dominance_sentence("m", ["a", "b", "c"], edge) == (
        "m: **c** dominates (ST = 0.90, S1 = 0.80); then a (ST = 0.05)."
    )
    assert dominance_sentence("m", ["a"], {}) == "m: no indices (too few complete sample groups)."


# --- the dispersion statistics ------------------------------------------------------------


def test_the_statistics_are_of_the_finite_values():
    stats = _stats(pd.Series([4.0, 1.0, np.nan, 3.0, np.inf, 2.0]))
    expected = {"count": 4, "mean": 2.5, "std": math.sqrt(5 / 3), "min": 1.0, "max": 4.0,
                "p5": 1.15, "p50": 2.5, "p95": 3.85}  # fmt: skip
    assert stats == pytest.approx(expected, rel=1e-12)
    assert _stats(pd.Series([7.0]))["std"] == 0.0
    assert _stats(pd.Series([np.nan])) == {"count": 0}


@pytest.mark.parametrize(
    ("k", "n", "interval"),
    [  # at z = 1.96: 0 of n up to z^2 / (n + z^2), n of n down to n / (n + z^2); 5 of 10
        # is 0.5 -+ z sqrt(1/40 + z^2/400) / (1 + z^2/10); 3 of 20 from the score formula
        (0, 10, (0.0, 0.2775)),
        (5, 10, (0.2366, 0.7634)),
        (10, 10, (0.7225, 1.0)),
        (3, 20, (0.0524, 0.3604)),
    ],
)
def test_the_interval_of_a_proportion_is_wilsons(k, n, interval):
    assert wilson_interval(k, n) == pytest.approx(interval, abs=5e-5)


def test_no_run_has_no_interval():
    assert all(math.isnan(x) for x in wilson_interval(0, 0))


def test_runs_not_released_are_counted_by_status_and_reason():
    df = pd.DataFrame({"status": ["no_release", "no_release", tl.FAILED, "no_release"],
                       "status_reason": ["flipped", "flipped", "max steps", ""]})  # fmt: skip
    assert _outcomes(df) == {"no_release: flipped": 2, "failed": 1, "no_release": 1}


# --- the elliptic study's best and worst start ---------------------------------------------


def test_the_best_and_worst_starts_are_the_highest_and_lowest_taut_gains(tmp_path):
    e = [0.1] * 5 + [0.3] * 2
    nu0 = [0.0, 90.0, 180.0, 270.0, 45.0, 0.0, 180.0]
    gain = [30.0, 55.0, 10.0, 20.0, 99.0, 70.0, 60.0]
    df = pd.DataFrame({
        "status": [tl.RELEASED] * 4 + [tl.RELEASED, tl.RELEASED, "no_release"],
        "taut": [1.0, 1.0, 1.0, 1.0, 0.0, 1.0, 1.0],  # 99 km is slack: not a best start
        "orbit.perigee_radius_km": [7000.0] * 7, "orbit.eccentricity": e,
        "orbit.true_anomaly_deg": nu0, "release_time_s": [600.0] * 7,
        "deployment.rate_mps": [20.0] * 7, "apogee_gain_from_perigee_km": gain,
        "apogee_gain_km": [g - 1.0 for g in gain], "delta": [0.01 * g for g in gain],
        "system.orbiter_mass_kg": 1e5, "system.payload_mass_kg": 500.0,
        "system.tether_mass_kg": 500.0, "system.initial_length_m": 10.0,
        "system.max_length_km": 100.0,
    })  # fmt: skip
    (tmp_path / "elliptic").mkdir()
    df.to_parquet(tmp_path / "elliptic" / "metrics.parquet", index=False)
    summary = elliptic_summary(ReportData(tmp_path))
    low = summary["by_eccentricity"]["0.1"]
    assert (low["runs"], low["released"], low["slack"]) == (5, 5, 1)
    assert low["best"]["start_true_anomaly_deg"] == 90.0
    assert low["best"]["apogee_gain_from_perigee_km"] == 55.0
    assert low["best"]["apogee_gain_km"] == 54.0 and low["best"]["delta"] == 0.55
    assert low["worst"]["start_true_anomaly_deg"] == 180.0
    assert low["start_at_perigee_gain_from_perigee_km"] == 30.0
    n = tl.InitialOrbit(7000.0, 0.1).mean_motion_rad_s
    # Release 600 s after a start at 90 deg, by Kepler's equation on its own (E, then M).
    big_e0 = 2 * math.atan(math.sqrt(0.9 / 1.1) * math.tan(math.radians(45.0)))
    mean = big_e0 - 0.1 * math.sin(big_e0) + n * 600.0
    big_e = mean
    for _ in range(30):
        big_e = mean + 0.1 * math.sin(big_e)
    nu = 2 * math.degrees(math.atan(math.sqrt(1.1 / 0.9) * math.tan(big_e / 2)))
    assert low["best"]["release_true_anomaly_deg"] == pytest.approx(nu % 360.0, abs=1e-9)
    high = summary["by_eccentricity"]["0.3"]
    assert (high["runs"], high["released"]) == (2, 1)  # the 60 km run was not released
    assert high["best"]["start_true_anomaly_deg"] == high["worst"]["start_true_anomaly_deg"] == 0.0
    assert summary["runs"] == 7 and summary["released"] == 6 and summary["slack"] == 1


def test_a_robust_value_with_lost_runs_warns_of_nothing():
    values, gone = np.arange(4.0), np.array([True, True, False, False])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # -inf - -inf inside the percentile: not the user's
        assert math.isnan(robust_value(values, gone, 10.0))


# --- the sensitivity indices, as the report reads them ------------------------------------

SOBOL = {
    "n": 8, "seed": 3, "bootstrap": 20, "confidence": 0.9, "outputs": ["apogee_gain_km"],
    "parameters": {"initial.pitch_deg": [0, 1], "initial.roll_deg": [2, 4]},
}  # fmt: skip


def _sobol_frame(output) -> pd.DataFrame:
    x = sample_matrix(SOBOL)
    frame = pd.DataFrame(x, columns=list(SOBOL["parameters"]))
    frame["apogee_gain_km"] = output(x)
    frame["status"] = tl.RELEASED
    return frame


def test_the_analysis_states_its_spec_and_is_seeded():
    frame = _sobol_frame(lambda x: 0.1 * x[:, 0] + 0.01 * x[:, 1])  # spread 0.12, below 1
    result = analyze(SOBOL, frame)
    assert result["parameters"] == ["initial.pitch_deg", "initial.roll_deg"]
    assert result["bounds"] == {"initial.pitch_deg": [0.0, 1.0], "initial.roll_deg": [2.0, 4.0]}
    assert (result["n"], result["runs"]) == (8, 8 * (2 + 2))  # N Saltelli groups of D + 2
    assert (result["confidence"], result["bootstrap"]) == (0.9, 20)
    entry = result["outputs"]["apogee_gain_km"]
    assert (entry["groups_used"], entry["groups_dropped"]) == (8, 0)
    assert len(entry["S1"]) == len(entry["ST_conf"]) == 2
    again = analyze(SOBOL, frame)["outputs"]["apogee_gain_km"]
    assert again["S1_conf"] == entry["S1_conf"] and again["ST_conf"] == entry["ST_conf"]


def test_indices_need_two_complete_groups_and_an_output_that_varies():
    two = _sobol_frame(lambda x: x[:, 0] + x[:, 1])
    two.loc[8:, "status"] = "no_release"  # groups 2 to 7 lose a run each: 2 groups left
    entry = analyze(SOBOL, two)["outputs"]["apogee_gain_km"]
    assert (entry["groups_used"], entry["groups_dropped"]) == (2, 6)
    assert "ST" in entry
    one = _sobol_frame(lambda x: x[:, 0] + x[:, 1])
    one.loc[4:, "status"] = "no_release"
    assert "ST" not in analyze(SOBOL, one)["outputs"]["apogee_gain_km"]
    flat = analyze(SOBOL, _sobol_frame(lambda x: np.full(len(x), 5.0)))
    assert "ST" not in flat["outputs"]["apogee_gain_km"]


def test_every_violated_bound_adds_to_the_excess():
    rows = _rows([tl.RELEASED], [1.0], [5.0], [120.0])
    both = {"tension_max_N": (-math.inf, 100.0), "apogee_gain_km": (10.0, math.inf)}
    assert _bounds_excess(rows, both) == pytest.approx(0.2 + 0.5, rel=1e-12)


def test_a_robust_trial_with_a_finite_percentile_is_feasible_despite_a_lost_run():
    gains = np.arange(1.0, 11.0)  # the 10 km run lost: the median of -inf, 1..9 is 4.5
    rows = _rows([tl.RELEASED] * 9 + ["no_release"], [1.0] * 10, gains, [0.0] * 10)
    assert outcome({**SPEC, "percentile": 50.0}, rows, "robust") == pytest.approx((4.5, 0.0))


def test_the_headline_names_three_followers_and_every_negligible_parameter():
    names = ["a", "b", "c", "d", "e", "f", "g"]
    st = [0.8, 0.3, 0.2, 0.1, 0.06, 0.001, 0.002]
    assert dominance_sentence("m", names, {"ST": st, "S1": st}) == (
        "m: **a** dominates (ST = 0.80, S1 = 0.80); then b (ST = 0.30), c (ST = 0.20), "
        "d (ST = 0.10); negligible (ST < 0.01): g, f."
    )


def test_the_spread_of_two_values_is_their_sample_deviation():
    assert _stats(pd.Series([1.0, 3.0]))["std"] == pytest.approx(math.sqrt(2.0), rel=1e-12)
