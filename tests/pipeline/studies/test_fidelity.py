"""``+study=fidelity`` (docs/flexible.md, "The fidelity study"): its cases, a small version end
to end, and the report section's verdicts, each following the data it is computed from."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import tetherlift as tl
from pipeline.app import compose_plain
from pipeline.report import DEVIATES, REPRODUCED, STUDIES, build_report
from pipeline.report import fidelity as section
from pipeline.report.analysis import second_order_term_km
from pipeline.studies.sweep import expand_study

ROOT = Path(__file__).resolve().parents[3]
STIFFNESSES = (1e5, 1e6, 1e7)


def test_the_study_runs_every_case_rigid_and_at_three_stiffnesses():
    runs, _ = expand_study(compose_plain("+study=fidelity"))
    assert len(runs) == 74
    engines = [r["integrator"]["engine"] for r in runs]
    flexible = [r for r in runs if r["integrator"]["engine"] == "flexible"]
    assert engines.count("heyoka_batch") == 17 and len(flexible) == 17 * 3 + 6
    assert {r["integrator"]["EA_N"] for r in flexible} == set(STIFFNESSES)
    assert sorted(r["integrator"]["beads"] for r in flexible).count(8) == 51
    assert {r["integrator"]["tol"] for r in flexible} == {1e-10}  # the flexible engine's own
    table1 = [r for r in runs if r["system"]["payload_mass_kg"] == 500.0]
    assert sorted({r["orbit"]["eccentricity"] for r in table1}) == [0.0, 0.01, 0.05, 0.1, 0.5]
    assert "fidelity" in STUDIES  # reproduce runs it and rebuilds its section


def test_the_fig5_rates_are_the_fig5_studys_extrema():
    """Every Fig. 5 rate of the study is an extremum the fig5 study found (the committed
    fig5_extrema.csv) at that roll, one for each k = 3..8."""
    extrema = pd.read_csv(ROOT / "reports" / "fig5_extrema.csv")
    runs, _ = expand_study(compose_plain("+study=fidelity"))
    circular = {(r["initial"]["roll_deg"], r["deployment"]["rate_mps"]) for r in runs
                if r["system"]["payload_mass_kg"] != 500.0}  # fmt: skip
    assert len(circular) == 12
    for roll, rate in circular:
        rows = extrema[(extrema["roll_deg"] == roll) & np.isclose(extrema["rate_mps"], rate)]
        assert len(rows) == 1, (roll, rate)
    lmax_m, n = 100e3, tl.InitialOrbit(7516.0).mean_motion_rad_s
    at_zero = sorted(rate for roll, rate in circular if roll == 0.0)
    predicted = sorted(float(tl.uniform_extremum_rates_mps(n, lmax_m, k)) for k in range(3, 9))
    assert np.allclose(at_zero, predicted, atol=0.2)


CASES_2 = (
    "study.cases=[{deployment.rate_mps: 13.3033}, {deployment.rate_mps: 13.3033, "
    "integrator.engine: flexible, integrator.beads: 2, integrator.tol: 1.0e-10, "
    "integrator.EA_N: 1.0e+6}]"
)


def test_a_small_study_end_to_end(cli, tmp_path):
    """Two cases (the k = 4 peak, rigid and with two beads): the study runs, its section is in
    the report with its claims, computed from those runs and marked as not the committed
    study's configuration."""
    done = cli("+study=fidelity", CASES_2, "runner.backend=serial", f"paths.data={tmp_path}",
               cwd=tmp_path, timeout=240)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "study fidelity: 2 runs (2 computed, 0 cached), 2 released" in done.stderr
    reports = tmp_path / "reports"
    index = (reports / "index.md").read_text()
    assert "## Fidelity: an elastic tether" in index and "![Fidelity](fidelity.png)" in index
    assert (reports / "fidelity.png").stat().st_size > 10_000
    claims = {c["id"]: c for c in json.loads((reports / "claims.json").read_text())}
    rule = claims["fidelity.rule_7_plus_4delta.EA=1e+06"]
    assert rule["verdict"] in (REPRODUCED, DEVIATES)
    assert rule["configuration"].startswith("differs")
    df = pd.read_parquet(tmp_path / "fidelity" / "metrics.parquet")
    flexible = df[df["integrator.engine"] == "flexible"].iloc[0]
    ratio = rule["measured"]["error_over_second_order_term"]["min"]
    expected = (flexible["apogee_gain_km"] - flexible["rule_7_4delta_km"]) / second_order_term_km(
        7516.0, flexible["r2_km"], flexible["delta"]
    )
    assert ratio == pytest.approx(float(expected), rel=1e-5)
    slack = claims["fidelity.taut_predicts_slack.EA=1e+06"]
    assert slack["verdict"] == (
        REPRODUCED if (flexible["taut"] == 0) == (df["taut"].iloc[0] == 0) else DEVIATES
    )
    summary = json.loads((reports / "fidelity_summary.json").read_text())
    assert summary["verdicts"] == {c: v["verdict"] for c, v in claims.items() if "fidelity" in c}


# --- the verdicts, on tables made to hold or to break each claim -----------------------------

#: Rigid gains at three rates of each roll, a valley, a peak and a valley (k = 5, 4, 3).
FIG5 = {0.0: {10.5225: 675.4, 13.3033: 814.4, 17.8225: 741.3},
        30.0: {9.6049: 719.8, 11.876: 856.0, 15.434: 803.9}}  # fmt: skip
DELTA, R2 = 0.5, 78.7


def _row(engine_ea, **values):
    row = {
        "status": tl.RELEASED, "system.orbiter_mass_kg": 86000.0,
        "system.payload_mass_kg": 23100.0, "system.tether_mass_kg": 500.0,
        "system.initial_length_m": 10.0, "system.max_length_km": 100.0,
        "orbit.perigee_radius_km": 7516.0, "orbit.eccentricity": 0.0, "initial.roll_deg": 0.0,
        "integrator.engine": "heyoka_batch" if engine_ea is None else "flexible",
        "integrator.EA_N": math.nan if engine_ea is None else engine_ea,
        "integrator.beads": math.nan if engine_ea is None else 8.0, "delta": DELTA,
        "r2_km": R2, "taut": 1.0, "tension_max_N": 8000.0, "strain_max": math.nan,
        "segment_tension_max_N": math.nan, "slack_episodes": math.nan, "slack_time_s": math.nan,
    }  # fmt: skip
    if engine_ea is not None:
        row.update(strain_max=0.01, segment_tension_max_N=9000.0, slack_episodes=0.0,
                   slack_time_s=0.0)  # fmt: skip
    row.update(values)
    gain = row["apogee_gain_km"]
    term = float(second_order_term_km(row["orbit.perigee_radius_km"], row["r2_km"], row["delta"]))
    row.setdefault("rule_7_4delta_km", gain - row.pop("rule_ratio", 1.05) * term)
    row.setdefault("apogee_gain_from_perigee_km", gain)
    return row


def _table(shift=lambda roll, rate, ea: 0.0, rule_ratio=1.05, flexible_taut=1.0,
           table1_gains=(945.0, 1744.0, 2710.0)):  # fmt: skip
    rows = []
    for roll, curve in FIG5.items():
        for rate, gain in curve.items():
            case = {"deployment.rate_mps": rate, "initial.roll_deg": roll}
            rows.append(_row(None, apogee_gain_km=gain, **case))
            for ea in STIFFNESSES:
                rows.append(_row(ea, apogee_gain_km=gain + shift(roll, rate, ea),
                                 rule_ratio=rule_ratio, taut=flexible_taut, **case))  # fmt: skip
    elliptic = {"system.orbiter_mass_kg": 100000.0, "system.payload_mass_kg": 500.0,
                "orbit.perigee_radius_km": 6818.0, "deployment.rate_mps": 10.0}  # fmt: skip
    for e, rigid_gain, gain in zip((0.0, 0.05, 0.1), (945.0, 1744.0, 2710.0), table1_gains,
                                   strict=True):  # fmt: skip
        rows.append(_row(None, apogee_gain_km=rigid_gain, **elliptic, **{"orbit.eccentricity": e}))
        for ea in STIFFNESSES:
            rows.append(_row(ea, apogee_gain_km=gain, taut=flexible_taut, **elliptic,
                             **{"orbit.eccentricity": e}))  # fmt: skip
    return pd.DataFrame(rows)


def _verdicts(tmp_path, table: pd.DataFrame) -> dict[str, str]:
    data = tmp_path / "data"
    (data / "fidelity").mkdir(parents=True)
    table.to_parquet(data / "fidelity" / "metrics.parquet", index=False)
    build_report(data, tmp_path / "reports", ["fidelity"])
    claims = json.loads((tmp_path / "reports" / "claims.json").read_text())
    return {c["id"]: c["verdict"] for c in claims}


def _of(verdicts, topic):
    return [verdicts[f"fidelity.{topic}.EA={ea:.0e}"] for ea in STIFFNESSES]


def test_verdicts_hold_where_the_elastic_tether_changes_nothing(tmp_path):
    verdicts = _verdicts(tmp_path, _table())
    assert len(verdicts) == 15
    assert set(verdicts.values()) == {REPRODUCED}


def test_a_shift_beyond_a_tenth_of_the_swing_moves_the_peaks_and_valleys(tmp_path):
    """The least swing at the k = 4 peak of gamma0 = 0 is 814.4 - 741.3 = 73.1 km: a shift of
    7 km keeps the claim, one of 8 km breaks it; only at the stiffness shifted."""

    def shift(km):
        return lambda roll, rate, ea: km if (rate == 13.3033 and ea == 1e5) else 0.0

    assert _of(_verdicts(tmp_path / "a", _table(shift(7.0))), "extrema_gains") == [REPRODUCED] * 3
    broken = _verdicts(tmp_path / "b", _table(shift(8.0)))
    assert _of(broken, "extrema_gains") == [DEVIATES, REPRODUCED, REPRODUCED]


def test_the_rule_is_judged_on_the_second_order_term(tmp_path):
    assert (
        _of(_verdicts(tmp_path / "a", _table(rule_ratio=1.19)), "rule_7_plus_4delta")
        == [REPRODUCED] * 3
    )
    assert (
        _of(_verdicts(tmp_path / "b", _table(rule_ratio=1.25)), "rule_7_plus_4delta")
        == [DEVIATES] * 3
    )


def test_the_roll_effect_must_keep_its_sign_and_size(tmp_path):
    """The rigid effect at k = 4 is 856.0 - 814.4 = 41.6 km: 20 % less keeps it, 30 % less
    or the opposite sign does not."""

    def shift(km):
        return lambda roll, rate, ea: km if (rate == 11.876 and ea == 1e6) else 0.0

    assert _of(_verdicts(tmp_path / "a", _table(shift(-8.3))), "roll_effect")[1] == REPRODUCED
    assert _of(_verdicts(tmp_path / "b", _table(shift(-12.5))), "roll_effect")[1] == DEVIATES


def test_slack_where_the_rigid_tether_is_taut_is_a_missed_prediction(tmp_path):
    verdicts = _verdicts(tmp_path, _table(flexible_taut=0.0))
    assert _of(verdicts, "taut_predicts_slack") == [DEVIATES] * 3
    summary = json.loads((tmp_path / "reports" / "fidelity_summary.json").read_text())
    assert summary["sizing"]["1e+06"]["slack_cases_rigid_taut"] == 9


def test_the_gain_must_grow_with_the_eccentricity(tmp_path):
    verdicts = _verdicts(tmp_path, _table(table1_gains=(945.0, 2800.0, 2710.0)))
    assert _of(verdicts, "gain_increases_with_e") == [DEVIATES] * 3


def test_peaks_and_valleys_are_labelled_by_k_across_the_roll_shift(tmp_path):
    """The gamma0 = 30 deg extrema sit at lower rates (11.876 m/s is the k = 4 peak there,
    nearer 53.42/4.5): each keeps the k of its kind's parity."""
    _verdicts(tmp_path, _table())
    summary = json.loads((tmp_path / "reports" / "fidelity_summary.json").read_text())
    labels = {(c["roll_deg"], c["rate_mps"]): (c["k"], c["kind"]) for c in summary["cases"]
              if c["group"] == "fig5"}  # fmt: skip
    assert labels[(30.0, 11.876)] == (4, "peak") and labels[(30.0, 9.6049)] == (5, "valley")
    assert labels[(0.0, 17.8225)] == (3, "valley") and labels[(30.0, 15.434)] == (3, "valley")
    assert section.SWING_TOL == 0.1  # the criterion the tests above are written for


def test_the_sections_table1_case_is_table1s_study_file():
    """The report reads the store only: it knows Table 1's system by its values, which must
    be those the table1 study composes."""
    from pipeline.config.compose import compose_plain
    from pipeline.report.fidelity import TABLE1_CASE

    config = compose_plain("+study=table1")
    for key, value in TABLE1_CASE.items():
        section, field = key.split(".")
        assert float(config[section][field]) == value, key
