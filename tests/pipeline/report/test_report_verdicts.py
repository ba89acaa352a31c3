"""Verdicts follow the data: a corrupted measurement flips its claim."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.report import DEVIATES, REPRODUCED, build_report


def _corrupt(data_dir, tmp_path, study, change, read_state, copied, claims_of):
    """Rebuild from a copy of the data in which ``change(df)`` altered ``study``'s metrics."""
    import pandas as pd

    data = copied(data_dir, tmp_path)
    path = data / study / "metrics.parquet"
    df = pd.read_parquet(path)
    change(df)
    df.to_parquet(path, index=False)
    out = tmp_path / "reports"
    build_report(data, out, [study], read_state=read_state)
    return claims_of(out)


def _set(df, mask, column, values):
    df.loc[mask, column] = values


CORRUPTIONS = {
    "table1.e=0.5.apogee_gain": (
        "table1",
        lambda df: _set(
            df, np.isclose(df["orbit.eccentricity"], 0.5), "apogee_gain_from_perigee_km", 18_540.0
        ),
    ),
    "table1.gain_increases_with_e": (
        "table1",
        lambda df: _set(
            df,
            df.index,
            "apogee_gain_from_perigee_km",
            df["apogee_gain_from_perigee_km"].to_numpy()[::-1],
        ),
    ),
    "fig7.inclination_change_small": (
        "fig7",
        lambda df: _set(df, df.index, "inclination_change_deg", df["inclination_change_deg"] * 10),
    ),
    "fig5.extrema_at_53.4_over_k": (
        "fig5",
        lambda df: _set(df, df.index, "deployment.rate_mps", df["deployment.rate_mps"] + 1.0),
    ),
    "fig5.rule_7_plus_4delta": (
        "fig5",
        lambda df: _set(df, df.index, "rule_7_4delta_km", df["rule_7_4delta_km"] * 1.02),
    ),
    "fig5.eq26_matches_numerical": (
        "fig5",
        lambda df: _set(df, df.index, "eq26_apogee_gain_km", df["eq26_apogee_gain_km"] + 20.0),
    ),
    "fig6.roll_helps_small_pitch_hurts_large": (
        "fig6",
        lambda df: _set(
            df,
            (df["initial.pitch_deg"] == -80) & (df["initial.roll_deg"] > 0),
            "apogee_gain_km",
            1300.0,
        ),
    ),
    "fig6.fourteen_times_rule": (
        "fig6",
        lambda df: _set(df, df["initial.roll_deg"] == 0, "delta", df["delta"] + 0.1),
    ),
    "fig4.exponential_drift_onset": (
        "fig4",
        lambda df: _set(df, np.isclose(df["c_over_n"], 0.95), "c_over_n", 0.65),
    ),
}


@pytest.mark.parametrize("claim_id", sorted(CORRUPTIONS))
def test_corrupted_data_flips_the_verdict(
    claim_id, study_data, report, tmp_path, read_state_of, copied, claims_of
):
    data_dir, trajectories = study_data
    assert report[2][claim_id]["verdict"] == REPRODUCED
    study, change = CORRUPTIONS[claim_id]
    claims = _corrupt(
        data_dir, tmp_path, study, change, read_state_of(trajectories), copied, claims_of
    )
    assert claims[claim_id]["verdict"] == DEVIATES, claims[claim_id]["evidence"]


def test_corrupted_trajectories_flip_the_fig3_verdicts(
    study_data, tmp_path, read_state_of, copied, claims_of
):
    data_dir, trajectories = study_data
    base = read_state_of(trajectories)

    def read_state(path):
        traj = dict(base(path))
        if path.parent.name == "fig3-0000":  # the 15 m/s, 30 deg run
            traj["gamma_rad"] = np.full_like(traj["gamma_rad"], math.radians(30.0))
            traj["alpha_rad"] = traj["alpha_rad"] + 0.01
        return traj

    claims = _corrupt(data_dir, tmp_path, "fig3", lambda df: None, read_state, copied, claims_of)
    assert claims["fig3.roll_decay"]["verdict"] == DEVIATES
    assert claims["fig3.release_at_vertical"]["verdict"] == DEVIATES
    assert claims["fig3.fast_deployment_pitch_instability"]["verdict"] == REPRODUCED
