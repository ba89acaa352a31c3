"""The report's artefacts, Table 1 values, claims and index, from small real data."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from pipeline.report import NOT_REPRODUCIBLE, REPRODUCED, VERDICTS, build_report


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
    left = sorted(p.name for p in reports_dir.iterdir() if p.name.startswith("."))
    assert left == [".lock", ".manifest.json"]  # no temp files left (both are git-ignored)


def test_fig3_says_when_a_run_did_not_release(report):
    reports_dir = report[0]
    svg = (reports_dir / "fig3.svg").read_text()
    assert "no release: flipped" in svg


def test_fig5_extrema_are_listed_and_refined(report):
    reports_dir = report[0]
    extrema = pd.read_csv(reports_dir / "fig5_extrema.csv")
    flat = extrema[extrema["roll_deg"] == 0]
    assert set(flat["nearest_k"]) == {3, 4, 5}
    # The rows the claim uses: k = 3..8 inside the sampled 9-20 m/s, on gamma0 = 0 only.
    assert sorted(flat[flat["in_claim"]]["nearest_k"]) == [3, 4, 5]
    assert not extrema[extrema["roll_deg"] != 0]["in_claim"].any()
    index = (reports_dir / "index.md").read_text()
    # The index shows the claim's rows and links the whole table.
    assert f"all {len(extrema)} are in [fig5_extrema.csv](fig5_extrema.csv)" in index
    assert "the claim checks those of k = 3–8 on the γ0 = 0 curve, below" in index
    head = "| γ0, deg | kind | rate, m/s | gain, km | nearest k |"
    rows = index.split(head, 1)[1].split("\n\n", 1)[0].splitlines()[2:]
    shown = sorted(int(r.split("|")[5]) for r in rows)
    assert shown == [3, 4, 5] and all(r.startswith("| 0 |") for r in rows)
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


def test_claims_are_valid_and_computed(report, claims_of):
    reports_dir, _, claims = report
    claims = claims_of(reports_dir)
    keys = {"id", "statement", "measured", "tolerance", "verdict", "evidence", "artefact"}
    for c in claims.values():
        assert set(c) == keys | {"configuration"}
        assert c["configuration"] == "not recorded"  # these tables carry no provenance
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


def test_the_index_summarises_measured_values_readably(report):
    reports_dir, _, claims = report
    index = (reports_dir / "index.md").read_text()
    assert "{'" not in index and "': " not in index  # no Python dicts
    release = next(line for line in index.splitlines() if "**fig3.release_at_vertical**" in line)
    assert "max abs sin alpha: 0 to round-off" in release  # ~1e-18, not noise digits
    assert 0 < abs(claims["fig3.release_at_vertical"]["measured"]["max_abs_sin_alpha"]) < 1e-12
    assert "more in claims.json" in index  # the full values stay in claims.json


@pytest.mark.parametrize(
    ("value", "unit", "text"),
    [
        (1.37428e-18, "", "0 to round-off"),
        (0.0, "", "0"),
        (18510.7, " km", "18,510.7 km"),
        (237, "", "237"),
        (0.201767, "°", "0.2018°"),
        (-13.5198, " m/s", "-13.52 m/s"),
        (4.36e-05, "", "4.36e-05"),
        (True, "", "yes"),
        (None, "", "–"),
    ],
)
def test_format_value(value, unit, text):
    from pipeline.report.index import format_value

    assert format_value(value, unit) == text


@pytest.mark.parametrize("study", ["fig5", "fig6", "fig7"])
def test_runs_without_release_are_marked_in_a_strip_not_on_the_gain_axis(
    study_data, tmp_path, copied, study
):
    """A run that did not release has no gain: its mark goes in a strip under the panel
    (labelled "no release"), where it cannot be read as a value of the y axis."""
    data = copied(study_data[0], tmp_path, studies={study})
    table = data / study / "metrics.parquet"
    frame = pd.read_parquet(table)
    frame.loc[frame.index[3], "status"] = "no_release"  # one more (fig6 has one already)
    frame.to_parquet(table, index=False)
    out = tmp_path / "reports"
    build_report(data, out, [study])
    svg = (out / f"{study}.svg").read_text()
    assert "no" in svg and ">release<" in svg.replace("\n", "")  # the strip's label
