"""The report stage: artefacts, Table 1 values and data-driven verdicts, on small real data.

The data are produced here with ``tl.simulate`` / ``tl.release_from_prescribed_state`` and
written in the pipeline's ``metrics.parquet`` contract; trajectories are fed to the report
through its injectable ``read_state`` (no MCAP needed).
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import tetherlift as tl
from pipeline.report import (
    DEVIATES,
    NOT_REPRODUCIBLE,
    REPRODUCED,
    VERDICTS,
    MissingStudyData,
    build_report,
    run_report_cli,
)
from pipeline.report.analysis import drift_rate, implied_r2_km, local_extrema, parabola_vertex

CIRCULAR = tl.TetherSystem(86_000.0, 23_100.0, 500.0, initial_length_m=10.0, max_length_km=100.0)
ELLIPTIC = tl.TetherSystem(1e5, 500.0, 500.0, initial_length_m=10.0, max_length_km=100.0)
ORBIT = tl.InitialOrbit(7516.0)


# --------------------------------------------------------------------------- data in the contract
def _row(study, index, system, orbit, attitude, scheme, rate, result, **extra) -> dict:
    row = {
        "run_id": f"{study}-{index:04d}",
        "study": study,
        "status": result.status,
        "status_reason": result.status_reason,
        "system.orbiter_mass_kg": system.orbiter_mass_kg,
        "system.payload_mass_kg": system.payload_mass_kg,
        "system.tether_mass_kg": system.tether_mass_kg,
        "system.initial_length_m": system.initial_length_m,
        "system.max_length_km": system.max_length_km,
        "orbit.perigee_radius_km": orbit.perigee_radius_km,
        "orbit.eccentricity": orbit.eccentricity,
        "deployment.scheme": scheme,
        "deployment.rate_mps": rate,
        "initial.pitch_deg": attitude.pitch_deg,
        "initial.roll_deg": attitude.roll_deg,
        "initial.pitch_rate": attitude.pitch_rate,
        "initial.roll_rate": attitude.roll_rate,
        "release.mode": "simulate",
        "release.pitch_rate": math.nan,
        "c_over_n": math.nan,
    }
    row.update(extra)
    row.update(result.metrics())
    return row


def _simulate_study(study, cases, trajectories=None):
    """``cases``: (attitude, scheme_name, rate, scheme, extra) tuples."""
    rows = []
    for i, (attitude, name, rate, scheme, extra) in enumerate(cases):
        dt = 10.0 if trajectories is not None else None
        result = tl.simulate(CIRCULAR, ORBIT, attitude, scheme, sample_dt_s=dt)
        row = _row(study, i, CIRCULAR, ORBIT, attitude, name, rate, result, **extra)
        if trajectories is not None:
            trajectories[(study, row["run_id"])] = result.trajectory.as_dict()
        rows.append(row)
    return pd.DataFrame(rows)


def make_study_data(data_dir: Path) -> dict:
    """Write small real data for every study; return the trajectories by (study, run_id)."""
    trajectories: dict = {}
    n = ORBIT.mean_motion_rad_s
    frames = {}
    frames["fig3"] = _simulate_study(
        "fig3",
        [
            (tl.InitialAttitude(roll_deg=30.0), "uniform", 15.0, tl.Uniform(15.0), {}),
            (tl.InitialAttitude(roll_deg=60.0), "uniform", 25.0, tl.Uniform(25.0), {}),
        ],
        trajectories,
    )
    fig4 = []
    for cn in (0.6, 0.7, 0.74, 0.76, 0.8, 0.95):
        rate = tl.exponential_rate_for_c_over_n(cn, n, 10.0, 1e5)
        fig4.append(
            (tl.InitialAttitude(), "exponential", rate, tl.Exponential(rate), {"c_over_n": cn})
        )
    frames["fig4"] = _simulate_study("fig4", fig4, trajectories)
    rates = np.arange(9.0, 20.01, 0.25)  # around the k = 3, 4, 5 extrema (17.8, 13.4, 10.7)
    frames["fig5"] = _simulate_study(
        "fig5",
        [
            (tl.InitialAttitude(roll_deg=roll), "uniform", float(b), tl.Uniform(float(b)), {})
            for roll in (0.0, 10.0)
            for b in rates
        ],
    )
    frames["fig6"] = _simulate_study(
        "fig6",
        [
            (tl.InitialAttitude(pitch_deg=-aa, roll_deg=ga), "none", 0.0, tl.FullLength(), {})
            for aa in (0.0, 20.0, 80.0)
            for ga in (0.0, 15.0, 30.0, 45.0, 60.0)
        ],
    )
    frames["fig7"] = _simulate_study(
        "fig7",
        [
            (tl.InitialAttitude(roll_deg=roll), "uniform", float(b), tl.Uniform(float(b)), {})
            for roll in (10.0, 30.0)
            for b in range(2, 51, 8)
        ],
    )
    table1 = []
    for i, e in enumerate((0.0, 0.01, 0.05, 0.1, 0.5)):
        orbit = tl.InitialOrbit(6818.0, e)
        result = tl.release_from_prescribed_state(ELLIPTIC, orbit, delta=0.1)
        table1.append(
            _row(
                "table1",
                i,
                ELLIPTIC,
                orbit,
                tl.InitialAttitude(),
                "none",
                0.0,
                result,
                **{"release.mode": "prescribed", "release.pitch_rate": 0.1},
            )
        )
    frames["table1"] = pd.DataFrame(table1)
    for study, df in frames.items():
        (data_dir / study).mkdir(parents=True, exist_ok=True)
        df.to_parquet(data_dir / study / "metrics.parquet", index=False)
    return trajectories


def reader(trajectories):
    def read_state(path: Path) -> dict:
        return trajectories[(path.parent.parent.parent.name, path.parent.name)]

    return read_state


@pytest.fixture(scope="module")
def study_data(tmp_path_factory):
    data_dir = tmp_path_factory.mktemp("data")
    return data_dir, make_study_data(data_dir)


@pytest.fixture(scope="module")
def report(study_data, tmp_path_factory):
    data_dir, trajectories = study_data
    reports_dir = tmp_path_factory.mktemp("reports")
    paths = build_report(data_dir, reports_dir, read_state=reader(trajectories))
    claims = json.loads((reports_dir / "claims.json").read_text())
    return reports_dir, paths, {c["id"]: c for c in claims}


# ------------------------------------------------------------------------------ helpers
def _copy(data_dir: Path, tmp_path: Path, studies=None) -> Path:
    target = tmp_path / "data"
    for study_dir in data_dir.iterdir():
        if studies is None or study_dir.name in studies:
            shutil.copytree(study_dir, target / study_dir.name)
    target.mkdir(exist_ok=True)
    return target


def _claims(reports_dir: Path) -> dict:
    text = (reports_dir / "claims.json").read_text()

    def reject(constant):
        raise ValueError(f"non-standard JSON constant {constant}")

    return {c["id"]: c for c in json.loads(text, parse_constant=reject)}


def _corrupt(data_dir, tmp_path, study, change, trajectories, read_state=None):
    """Rebuild from a copy of the data in which ``change(df)`` altered ``study``'s metrics."""
    data = _copy(data_dir, tmp_path)
    path = data / study / "metrics.parquet"
    df = pd.read_parquet(path)
    change(df)
    df.to_parquet(path, index=False)
    out = tmp_path / "reports"
    build_report(data, out, [study], read_state=read_state or reader(trajectories))
    return _claims(out)


# --------------------------------------------------------------------------------- artefacts
def test_build_report_writes_every_artefact(report):
    reports_dir, paths, _ = report
    names = {p.name for p in paths}
    expected = {f"fig{i}.{ext}" for i in range(3, 8) for ext in ("png", "svg")}
    expected |= {"fig5_extrema.csv", "table1.md", "table1.csv", "claims.json", "index.md"}
    assert expected <= names
    for p in paths:
        assert p.parent == reports_dir and p.is_file() and p.stat().st_size > 0
    for i in range(3, 8):
        assert (reports_dir / f"fig{i}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert "<svg" in (reports_dir / f"fig{i}.svg").read_text()[:2000]
    assert not [p for p in reports_dir.iterdir() if p.name.startswith(".")]  # no temp files left


def test_fig3_says_when_a_run_did_not_release(report):
    reports_dir = report[0]
    svg = (reports_dir / "fig3.svg").read_text()
    assert "no release: flipped" in svg


def test_fig5_extrema_are_listed_and_refined(report):
    reports_dir = report[0]
    extrema = pd.read_csv(reports_dir / "fig5_extrema.csv")
    flat = extrema[extrema["roll_deg"] == 0]
    assert set(flat["nearest_k"]) == {3, 4, 5}
    k3 = flat[flat["nearest_k"] == 3].iloc[0]
    assert k3["kind"] == "min" and abs(k3["difference_mps"]) < 0.5
    # refined by the parabola: not on the 0.25 m/s grid
    assert not np.isclose(k3["rate_mps"] / 0.25, round(k3["rate_mps"] / 0.25))


def test_table1_values(report):
    reports_dir = report[0]
    t = pd.read_csv(reports_dir / "table1.csv").set_index("eccentricity")
    assert abs(t.loc[0.5, "apogee_gain_from_perigee_km"] - 18511) <= 2.0
    assert abs(t.loc[0.5, "semimajor_axis_gain_km"] - 2487) <= 2.0
    assert abs(t.loc[0.05, "apogee_gain_from_perigee_km"] - 1630) <= 2.0
    assert t.loc[0.5, "verdict_apogee_gain"] == REPRODUCED
    assert t.loc[0.5, "verdict_semimajor_axis_gain"] == REPRODUCED
    assert t.loc[0.05, "verdict_apogee_gain"] == REPRODUCED
    # e = 0: the paper's own row implies r2 = 2 da - dRa = 85 km, not the stated 99.3 km
    assert t.loc[0.0, "paper_implied_r2_from_perigee_km"] == pytest.approx(85.0)
    assert t.loc[0.0, "verdict_apogee_gain"] == NOT_REPRODUCIBLE
    # both gain definitions are shown; they differ by Ra - rp = 2 a e
    a = 6818.0 / 0.5
    diff = t.loc[0.5, "apogee_gain_from_perigee_km"] - t.loc[0.5, "apogee_gain_eq12_km"]
    assert diff == pytest.approx(2 * a * 0.5)
    assert set(t["rate_reference"]) == {"local = mean (e = 0)", "local perigee rate"}
    md = (reports_dir / "table1.md").read_text()
    assert "Reading used" in md and "Eq. (12)" in md and "18,511" in md
    assert "Reproduced cells:** e = 0.05 ΔRa2, e = 0.5 ΔRa2, e = 0.5 Δa." in md


def test_claims_are_valid_and_computed(report):
    reports_dir, _, claims = report
    claims = _claims(reports_dir)
    keys = {"id", "statement", "measured", "tolerance", "verdict", "evidence", "artefact"}
    for c in claims.values():
        assert set(c) == keys
        assert c["verdict"] in VERDICTS
        assert c["statement"] and c["evidence"] and c["tolerance"]
        assert (reports_dir / c["artefact"]).is_file()
    expected = {
        "fig3.roll_decay": REPRODUCED,
        "fig3.release_at_vertical": REPRODUCED,
        "fig3.fast_deployment_pitch_instability": REPRODUCED,
        "fig4.exponential_drift_onset": REPRODUCED,
        "fig5.extrema_at_53.4_over_k": REPRODUCED,
        "fig5.peaks_and_valleys": REPRODUCED,
        "fig5.rule_7_plus_4delta": REPRODUCED,
        "fig5.eq26_matches_numerical": REPRODUCED,
        "fig6.roll_helps_small_pitch_hurts_large": REPRODUCED,
        "fig6.fourteen_times_rule": REPRODUCED,
        "fig7.inclination_change_small": REPRODUCED,
        "table1.e=0.5.apogee_gain": REPRODUCED,
        "table1.e=0.5.semimajor_axis_gain": REPRODUCED,
        "table1.e=0.05.apogee_gain": REPRODUCED,
        "table1.e=0.05.semimajor_axis_gain": NOT_REPRODUCIBLE,
        "table1.e=0.apogee_gain": NOT_REPRODUCIBLE,
        "table1.e=0.1.apogee_gain": NOT_REPRODUCIBLE,
        "table1.gain_increases_with_e": REPRODUCED,
    }
    for cid, verdict in expected.items():
        assert claims[cid]["verdict"] == verdict, (cid, claims[cid]["evidence"])
    assert len([c for c in claims if c.startswith("table1.e=")]) == 10
    rule = claims["fig5.rule_7_plus_4delta"]["measured"]
    assert 1.0 < rule["error_over_second_order_term_numerical"]["min"] < 1.2
    assert rule["scaling_exponent_in_r2_over_R"]["min"] == pytest.approx(2.0, abs=0.1)
    ext = claims["fig5.extrema_at_53.4_over_k"]["measured"]["roll_0deg"]
    assert set(ext) == {"3", "4", "5"}  # k = 6..8 lie below the sampled rates
    assert claims["fig6.fourteen_times_rule"]["measured"]["seven_plus_four_sqrt3"] == (
        pytest.approx(13.928, abs=1e-3)
    )


def test_index_lists_every_artefact_caption_and_claim(report):
    reports_dir, _, claims = report
    index = (reports_dir / "index.md").read_text()
    for i in range(3, 8):
        assert f"![Fig. {i}](fig{i}.png)" in index
        assert f"Fig. {i} " in index  # the paper's caption
    assert "Table 1 Variation of apogee height gain" in index and "(table1.csv)" in index
    for cid, c in claims.items():
        assert f"**{cid}**" in index and f"**{c['verdict']}**" in index


# ------------------------------------------------------------------ verdicts follow the data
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
def test_corrupted_data_flips_the_verdict(claim_id, study_data, report, tmp_path):
    data_dir, trajectories = study_data
    assert report[2][claim_id]["verdict"] == REPRODUCED
    study, change = CORRUPTIONS[claim_id]
    claims = _corrupt(data_dir, tmp_path, study, change, trajectories)
    assert claims[claim_id]["verdict"] == DEVIATES, claims[claim_id]["evidence"]


def test_corrupted_trajectories_flip_the_fig3_verdicts(study_data, tmp_path):
    data_dir, trajectories = study_data
    base = reader(trajectories)

    def read_state(path):
        traj = dict(base(path))
        if path.parent.name == "fig3-0000":  # the 15 m/s, 30 deg run
            traj["gamma_rad"] = np.full_like(traj["gamma_rad"], math.radians(30.0))
            traj["alpha_rad"] = traj["alpha_rad"] + 0.01
        return traj

    claims = _corrupt(data_dir, tmp_path, "fig3", lambda df: None, trajectories, read_state)
    assert claims["fig3.roll_decay"]["verdict"] == DEVIATES
    assert claims["fig3.release_at_vertical"]["verdict"] == DEVIATES
    assert claims["fig3.fast_deployment_pitch_instability"]["verdict"] == REPRODUCED


# ----------------------------------------------------------------------- missing data / CLI
def test_claims_of_missing_studies_are_omitted(study_data, tmp_path):
    data = _copy(study_data[0], tmp_path, studies={"table1", "fig7"})
    out = tmp_path / "reports"
    paths = build_report(data, out)
    assert {p.name for p in paths} == {
        "fig7.png",
        "fig7.svg",
        "table1.md",
        "table1.csv",
        "claims.json",
        "index.md",
    }
    claims = _claims(out)
    assert claims and all(c.startswith(("table1.", "fig7.")) for c in claims)
    assert "No data (artefacts and claims omitted): fig3, fig4, fig5, fig6." in (
        (out / "index.md").read_text()
    )
    with pytest.raises(MissingStudyData):
        build_report(data, out, ["fig5"])
    with pytest.raises(ValueError, match="unknown study"):
        build_report(data, out, ["fig99"])


def test_a_partial_rebuild_keeps_the_other_studies_part(study_data, report, tmp_path):
    """A study run rebuilds its own part: the claims and artefacts of studies without data
    here are carried over from the earlier build in the same reports directory."""
    out = tmp_path / "reports"
    shutil.copytree(report[0], out)
    before = _claims(out)
    build_report(_copy(study_data[0], tmp_path, studies={"table1"}), out)
    after = _claims(out)
    assert set(after) == set(before)
    assert {k: v["verdict"] for k, v in after.items()} == {
        k: v["verdict"] for k, v in before.items()
    }
    index = (out / "index.md").read_text()
    assert "Carried over from an earlier build" in index and "No data (" not in index


def test_without_a_trajectory_reader_fig3_fig4_are_skipped(study_data, tmp_path):
    data = _copy(study_data[0], tmp_path, studies={"fig3", "fig4", "table1"})
    out = tmp_path / "reports"
    paths = build_report(data, out)  # default reader: MCAP files absent (or sink not there yet)
    assert {p.name for p in paths} == {"table1.md", "table1.csv", "claims.json", "index.md"}
    assert not any(c.startswith(("fig3.", "fig4.")) for c in _claims(out))
    index = (out / "index.md").read_text()
    assert "Trajectory problems" in index and "*Not built" in index


def test_run_report_cli(study_data, tmp_path, capsys):
    data = _copy(study_data[0], tmp_path, studies={"table1"})
    out = tmp_path / "reports"
    assert run_report_cli(["fig5"], data, out) != 0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "fig5" in err
    assert run_report_cli(["nonsense"], data, out) != 0
    assert run_report_cli([], tmp_path / "empty", out) != 0
    assert "no study data" in capsys.readouterr().err
    assert run_report_cli(["table1"], data, out) == 0
    assert (out / "table1.csv").is_file() and (out / "claims.json").is_file()
    assert run_report_cli([], data, out) == 0


def test_plots_are_headless_without_pyplot(study_data, tmp_path):
    data = _copy(study_data[0], tmp_path, studies={"fig7"})
    code = (
        "import sys; from pathlib import Path; from pipeline.report import build_report; "
        f"build_report(Path({str(data)!r}), Path({str(tmp_path / 'out')!r})); "
        "assert 'matplotlib.pyplot' not in sys.modules"
    )
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}  # no DISPLAY, no MPLBACKEND
    subprocess.run([sys.executable, "-c", code], check=True, env=env, cwd=Path(__file__).parents[1])
    assert (tmp_path / "out" / "fig7.png").is_file()


# --------------------------------------------------------------------------- pure measures
def test_parabola_vertex_and_local_extrema():
    xv, yv, curvature = parabola_vertex(
        [1.0, 2.5, 3.0], [3 * (x - 2.2) ** 2 + 1 for x in (1.0, 2.5, 3.0)]
    )
    assert (xv, yv, curvature) == pytest.approx((2.2, 1.0, 6.0))
    x = np.linspace(0, 4 * np.pi, 60)
    ext = local_extrema(x, np.sin(x))
    assert [e.kind for e in ext] == ["max", "min", "max", "min"]
    assert [e.x for e in ext] == pytest.approx(np.pi * np.array([0.5, 1.5, 2.5, 3.5]), abs=5e-3)
    assert local_extrema([0, 1, 2, np.nan, 3], [0, 1, 2, 5, 3]) == []


def test_implied_r2_and_drift_rate():
    assert implied_r2_km(6818, 0.5, 18511, 2487, from_perigee=True) == pytest.approx(99.0, abs=0.1)
    assert implied_r2_km(6818, 0.0, 987, 536, from_perigee=False) == pytest.approx(85.0)
    t = np.linspace(0, 1000, 101)
    assert drift_rate(t, -0.002 * t, 1000.0, 0.001) == pytest.approx(2.0)
    assert drift_rate(t, np.full_like(t, -0.5), 1000.0, 0.001) == 0.0


def test_atomic_write_replaces_and_cleans_up(tmp_path):
    from pipeline.report._io import atomic_write_bytes

    target = tmp_path / "out.txt"
    atomic_write_bytes(target, b"old")
    atomic_write_bytes(target, b"new")
    assert target.read_bytes() == b"new"
    with pytest.raises(TypeError):
        atomic_write_bytes(target, "not bytes")
    assert target.read_bytes() == b"new"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]
