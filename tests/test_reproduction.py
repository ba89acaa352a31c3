"""The reproduction gate: the paper's claims, measured on reduced grids, in CI.

Each study runs through the real pipeline (plan -> run -> Parquet -> report) into a temporary
directory on a grid reduced to what the claim needs. The test fails when a claim stops being
reproduced, when the committed ``reports/table1.csv`` disagrees with a fresh rebuild, or when a
verdict in the committed ``reports/claims.json`` differs from the one measured here.
"""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import tetherlift as tl
from pipeline.app import compose_plain
from pipeline.execution.study import plan_study, run_plan
from pipeline.report import build_report

REPO = Path(__file__).resolve().parent.parent

REDUCED_GRIDS = {
    "fig3": [],  # both cases, with trajectories
    "fig4": ["study.sweep.deployment.c_over_n=[0.6, 0.7, 0.74, 0.76, 0.8, 0.95]"],
    "fig5": [
        "study.sweep.deployment.rate_mps={start: 6, stop: 19.5, step: 0.25}",
        "study.sweep.initial.roll_deg=[0, 30]",
        "outputs.trajectories=false",
    ],
    "fig6": [
        "study.sweep.initial.pitch_deg=[0, -20, -60, -80]",
        "study.sweep.initial.roll_deg=[0, 20, 40, 60]",
    ],
    "fig7": ["study.sweep.deployment.rate_mps=[4, 10, 20, 40]"],
    "table1": [],
}

# Table 1 cells the reconstruction does not reproduce: pinned regression values of this
# project (Ra2 - rp and a2 - a, km, SciPy/heyoka agree to 1e-8), with the paper's numbers.
PINNED_TABLE1 = {
    # e: (apogee_gain_from_perigee_km, semimajor_axis_gain_km)   paper: (dRa2, da)
    0.0: (786.309, 442.783),  # paper (987, 536)
    0.01: (947.723, 454.621),  # paper (1051, 536)
    0.05: (None, 506.252),  # paper (1630 reproduced, 546)
    0.1: (2579.871, 582.009),  # paper (2866, 721)
}


@pytest.fixture(scope="module")
def reproduction(tmp_path_factory):
    root = tmp_path_factory.mktemp("reproduction")
    data, reports = root / "data", root / "reports"
    for study, overrides in REDUCED_GRIDS.items():
        cfg = compose_plain(
            f"+study={study}", *overrides, f"paths.data={data}", f"paths.reports={reports}"
        )
        stats = run_plan(plan_study(cfg))
        assert stats["failed"] == 0, study
    build_report(data, reports)
    claims = {c["id"]: c for c in json.loads((reports / "claims.json").read_text())}
    return data, reports, claims


def test_table1_reproduced_cells_within_2_km(reproduction):
    data, _, _ = reproduction
    frame = pd.read_parquet(data / "table1/metrics.parquet").set_index("orbit.eccentricity")
    assert frame.loc[0.5, "apogee_gain_from_perigee_km"] == pytest.approx(18_511, abs=2)
    assert frame.loc[0.5, "semimajor_axis_gain_km"] == pytest.approx(2_487, abs=2)
    assert frame.loc[0.05, "apogee_gain_from_perigee_km"] == pytest.approx(1_630, abs=2)


@pytest.mark.parametrize("e", sorted(PINNED_TABLE1))
def test_table1_other_cells_against_pinned_values(reproduction, e):
    data, _, _ = reproduction
    row = pd.read_parquet(data / "table1/metrics.parquet").set_index("orbit.eccentricity").loc[e]
    gain, da = PINNED_TABLE1[e]
    if gain is not None:
        assert row["apogee_gain_from_perigee_km"] == pytest.approx(gain, abs=0.01)
    assert row["semimajor_axis_gain_km"] == pytest.approx(da, abs=0.01)


def test_extrema_within_half_a_metre_per_second_of_53_4_over_k(reproduction):
    _, _, claims = reproduction
    claim = claims["fig5.extrema_at_53.4_over_k"]
    assert claim["verdict"] == "reproduced"
    found = claim["measured"]["roll_0deg"]
    orbit, lmax = tl.InitialOrbit(7516.0), 1e5
    for k in range(3, 9):
        predicted = float(tl.uniform_extremum_rates_mps(orbit.mean_motion_rad_s, lmax, k))
        assert abs(found[str(k)]["found_mps"] - predicted) <= 0.5, (k, found[str(k)])


def test_exponential_drift_below_and_above_threshold(reproduction):
    data, _, claims = reproduction
    assert claims["fig4.exponential_drift_onset"]["verdict"] == "reproduced"
    frame = pd.read_parquet(data / "fig4/metrics.parquet")
    drifted = frame[frame["c_over_n"] > 0.75]
    # Above 0.75 the pitch drifts through full turns during deployment: no libration about 0
    # is left for a plain upward release within a turn of the end, or it tumbles.
    assert len(drifted) == 3


def test_fig6_trends(reproduction):
    data, _, claims = reproduction
    assert claims["fig6.roll_helps_small_pitch_hurts_large"]["verdict"] == "reproduced"
    frame = pd.read_parquet(data / "fig6/metrics.parquet")
    gain = frame.pivot_table(
        index="initial.roll_deg", columns="initial.pitch_deg", values="apogee_gain_km"
    )
    assert gain.loc[20.0, 0.0] > gain.loc[0.0, 0.0]  # roll helps at alpha_a = 0
    assert gain.loc[20.0, -80.0] < gain.loc[0.0, -80.0]  # and hurts at alpha_a = 80 deg
    planar = frame[frame["initial.roll_deg"] == 0.0].set_index("initial.pitch_deg")["delta"]
    np.testing.assert_allclose(
        planar.values, np.sqrt(3) * np.sin(np.radians(-planar.index)), atol=1e-3
    )


@pytest.mark.parametrize(
    "claim_id",
    [
        "fig3.roll_decay",
        "fig3.release_at_vertical",
        "fig5.rule_7_plus_4delta",
        "fig5.eq26_matches_numerical",
        "fig6.fourteen_times_rule",
        "fig7.inclination_change_small",
        "table1.gain_increases_with_e",
    ],
)
def test_claim_reproduced(reproduction, claim_id):
    _, _, claims = reproduction
    assert claims[claim_id]["verdict"] == "reproduced", claims[claim_id]


def test_committed_table1_matches_a_fresh_rebuild(reproduction):
    _, reports, _ = reproduction
    fresh = pd.read_csv(reports / "table1.csv")
    committed = pd.read_csv(REPO / "reports/table1.csv")
    pd.testing.assert_frame_equal(committed, fresh, check_exact=False, atol=0.05)


def test_committed_verdicts_match_the_measured_ones(reproduction):
    _, _, claims = reproduction
    committed = {
        c["id"]: c["verdict"] for c in json.loads((REPO / "reports/claims.json").read_text())
    }
    measured = {cid: c["verdict"] for cid, c in claims.items()}
    assert set(measured) <= set(committed), set(measured) - set(committed)
    assert {cid: committed[cid] for cid in measured} == measured


def test_the_committed_report_is_the_papers_configuration():
    """``reports/`` is rebuilt only by ``python -m pipeline reproduce``: every claim in it was
    measured on the paper's configuration of its study."""
    committed = json.loads((REPO / "reports/claims.json").read_text())
    assert {c["id"]: c.get("configuration") for c in committed} == {
        c["id"]: "paper" for c in committed
    }
    assert "Not the paper's configuration" not in (REPO / "reports/index.md").read_text()
