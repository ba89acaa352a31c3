"""Table 1: apogee gain and semimajor-axis increase vs eccentricity (release at perigee)."""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np
import pandas as pd

from ._io import atomic_write_bytes, atomic_write_text
from .analysis import implied_r2_km
from .claims import DEVIATES, NOT_REPRODUCIBLE, REPRODUCED, claim
from .data import ReportData, released

STUDY = "table1"
ARTEFACT = "table1.md"
CAPTION = "Table 1 Variation of apogee height gain and semimajor axis increase with eccentricity"
#: The paper's Table 1: e -> (apogee height gain, semimajor axis increase), km.
PAPER = {
    0.0: (987.0, 536.0),
    0.01: (1051.0, 536.0),
    0.05: (1630.0, 546.0),
    0.10: (2866.0, 721.0),
    0.50: (18511.0, 2487.0),
}
CELL_TOL_KM = 2.0
ROW_CHECK_TOL_KM = 2.0

CSV_COLUMNS = [
    "eccentricity",
    "perigee_radius_km",
    "release_pitch_rate",
    "delta_over_n",
    "rate_reference",
    "r2_km",
    "paper_apogee_gain_km",
    "apogee_gain_from_perigee_km",
    "diff_apogee_gain_from_perigee_km",
    "apogee_gain_eq12_km",
    "diff_apogee_gain_eq12_km",
    "paper_semimajor_axis_gain_km",
    "semimajor_axis_gain_km",
    "diff_semimajor_axis_gain_km",
    "paper_implied_r2_from_perigee_km",
    "paper_implied_r2_eq12_km",
    "paper_row_consistent",
    "verdict_apogee_gain",
    "verdict_semimajor_axis_gain",
]


def _paper(e: float):
    for key, values in PAPER.items():
        if math.isclose(e, key, abs_tol=1e-9):
            return values
    return None


def _rate_reference(e: float, ratio: float) -> str:
    """Which pitch-rate unit the prescribed delta was taken in, read back from the data."""
    local = math.sqrt(1.0 + e) / (1.0 - e) ** 1.5  # theta_dot_p / n
    if math.isclose(local, 1.0, rel_tol=1e-9):
        return "local = mean (e = 0)"
    if math.isclose(ratio, local, rel_tol=1e-6):
        return "local perigee rate"
    if math.isclose(ratio, 1.0, rel_tol=1e-6):
        return "mean motion"
    return "unknown"


def _verdict(diff: float, consistent: bool) -> str:
    if abs(diff) <= CELL_TOL_KM:
        return REPRODUCED
    return DEVIATES if consistent else NOT_REPRODUCIBLE


def measure(data: ReportData) -> pd.DataFrame | None:
    df = data.metrics(STUDY)
    if df is None:
        return None
    rel = released(df)
    if rel.empty:
        return None
    rel = rel.assign(e=rel["orbit.eccentricity"].fillna(0.0)).sort_values("e", kind="stable")
    rel = rel.drop_duplicates("e")
    rows = []
    for _, row in rel.iterrows():
        e, rp = float(row["e"]), float(row["orbit.perigee_radius_km"])
        prescribed = float(row.get("release.pitch_rate", math.nan))
        ratio = float(row["delta"]) / prescribed if prescribed else math.nan
        out = {
            "eccentricity": e,
            "perigee_radius_km": rp,
            "release_pitch_rate": prescribed,
            "delta_over_n": float(row["delta"]),
            "rate_reference": _rate_reference(e, ratio),
            "r2_km": float(row["r2_km"]),
            "apogee_gain_from_perigee_km": float(row["apogee_gain_from_perigee_km"]),
            "apogee_gain_eq12_km": float(row["apogee_gain_km"]),
            "semimajor_axis_gain_km": float(row["semimajor_axis_gain_km"]),
        }
        paper = _paper(e)
        if paper is not None:
            g, da = paper
            imp_p = implied_r2_km(rp, e, g, da, from_perigee=True)
            imp_12 = implied_r2_km(rp, e, g, da, from_perigee=False)
            consistent = min(abs(imp_p - out["r2_km"]), abs(imp_12 - out["r2_km"]))
            consistent = bool(consistent <= ROW_CHECK_TOL_KM)
            d_g = out["apogee_gain_from_perigee_km"] - g
            d_a = out["semimajor_axis_gain_km"] - da
            out.update(
                paper_apogee_gain_km=g,
                diff_apogee_gain_from_perigee_km=d_g,
                diff_apogee_gain_eq12_km=out["apogee_gain_eq12_km"] - g,
                paper_semimajor_axis_gain_km=da,
                diff_semimajor_axis_gain_km=d_a,
                paper_implied_r2_from_perigee_km=imp_p,
                paper_implied_r2_eq12_km=imp_12,
                paper_row_consistent=consistent,
                verdict_apogee_gain=_verdict(d_g, consistent),
                verdict_semimajor_axis_gain=_verdict(d_a, consistent),
            )
        rows.append(out)
    return pd.DataFrame(rows).reindex(columns=CSV_COLUMNS)


def _fmt(value, digits: int = 1) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    if isinstance(value, bool | np.bool_):
        return "yes" if value else "no"
    if isinstance(value, str):
        return value
    return f"{value:,.{digits}f}"


def _reproduced_cells(t: pd.DataFrame) -> list[str]:
    cells = []
    for _, r in t.iterrows():
        if r["verdict_apogee_gain"] == REPRODUCED:
            cells.append(f"e = {r['eccentricity']:g} ΔRa2")
        if r["verdict_semimajor_axis_gain"] == REPRODUCED:
            cells.append(f"e = {r['eccentricity']:g} Δa")
    return cells


def markdown(t: pd.DataFrame) -> str:
    head = (
        "| e | ΔRa2 paper | ΔRa2 = Ra2 − rp (reading) | diff | ΔRa2 Eq. (12) = Ra2 − Ra | diff "
        "| Δa paper | Δa reproduced | diff | r2 implied by paper's row (from rp / Eq. 12) "
        "| verdict ΔRa2 | verdict Δa |\n"
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---|\n"
    )
    lines = []
    for _, r in t.iterrows():
        lines.append(
            "| "
            + " | ".join(
                [
                    f"{r['eccentricity']:g}",
                    _fmt(r["paper_apogee_gain_km"], 0),
                    _fmt(r["apogee_gain_from_perigee_km"]),
                    _fmt(r["diff_apogee_gain_from_perigee_km"]),
                    _fmt(r["apogee_gain_eq12_km"]),
                    _fmt(r["diff_apogee_gain_eq12_km"]),
                    _fmt(r["paper_semimajor_axis_gain_km"], 0),
                    _fmt(r["semimajor_axis_gain_km"]),
                    _fmt(r["diff_semimajor_axis_gain_km"]),
                    f"{_fmt(r['paper_implied_r2_from_perigee_km'])} / "
                    f"{_fmt(r['paper_implied_r2_eq12_km'])}",
                    _fmt(r["verdict_apogee_gain"]),
                    _fmt(r["verdict_semimajor_axis_gain"]),
                ]
            )
            + " |"
        )
    refs = sorted(set(t["rate_reference"]) - {"local = mean (e = 0)"})
    unit = " / ".join(refs) if refs else "orbital rate (e = 0 only, where local rate = mean motion)"
    unit = unit.replace("local perigee rate", "the local orbital rate at perigee θ̇p = vp/rp")
    r2 = ", ".join(f"{v:.2f}" for v in sorted(set(t["r2_km"].round(4))))
    reproduced = _reproduced_cells(t)
    note = (
        '\n**Reading used** (docs/model.md, "Table 1"): release at '
        "perigee of the initial "
        "orbit (perigee radius "
        + ", ".join(f"{v:g}" for v in sorted(set(t["perigee_radius_km"])))
        + " km) with the tether on the local vertical, pitch rate δ = "
        + ", ".join(f"{v:g}" for v in sorted(set(t["release_pitch_rate"])))
        + f" in units of {unit} (read back from the data as delta/δ), and the gain measured "
        "from the original perigee radius, "
        "ΔRa2 = Ra2 − rp. Eq. (12) defines ΔRa2 = Ra2 − Ra (Ra the original apogee radius); "
        "that value is shown beside it (the two coincide for e = 0). Differences are "
        "reproduced − paper. "
        f"A cell is reproduced when |diff| ≤ {CELL_TOL_KM:g} km. "
        f"\n\n**Reproduced cells:** {', '.join(reproduced) if reproduced else 'none'}.\n\n"
        "**Row check:** a release at perigee with the tether vertical makes rp + r2 the new "
        "perigee, so each paper row implies r2 = 2(a + Δa) − Ra2 − rp. The stated masses give "
        f"r2 = {r2} km; a row whose implied r2 differs by more than {ROW_CHECK_TOL_KM:g} km "
        "under both gain definitions cannot come from the text's parameters, and its "
        "unmatched cells are marked *not reproducible from the text* (not *deviates*).\n"
    )
    return f"{CAPTION}\n\n" + head + "\n".join(lines) + "\n" + note


def render(data: ReportData, reports_dir: Path) -> list[Path]:
    t = measure(data)
    if t is None:
        return []
    buffer = io.StringIO()
    t.to_csv(buffer, index=False, float_format="%.4f")
    return [
        atomic_write_text(Path(reports_dir) / "table1.md", "# " + markdown(t)),
        atomic_write_bytes(Path(reports_dir) / "table1.csv", buffer.getvalue().encode()),
    ]


def claims(data: ReportData) -> list[dict]:
    t = measure(data)
    if t is None:
        return []
    out = []
    for _, r in t[t["paper_apogee_gain_km"].notna()].iterrows():
        e = r["eccentricity"]
        row_note = (
            f"the paper's row implies r2 = {r['paper_implied_r2_from_perigee_km']:.1f} km "
            f"(gain from rp) / {r['paper_implied_r2_eq12_km']:.1f} km (Eq. 12) vs "
            f"{r['r2_km']:.2f} km from the stated masses"
        )
        for key, label, paper, value, diff, extra in (
            (
                "apogee_gain",
                "ΔRa2",
                r["paper_apogee_gain_km"],
                r["apogee_gain_from_perigee_km"],
                r["diff_apogee_gain_from_perigee_km"],
                {
                    "eq12_value_km": r["apogee_gain_eq12_km"],
                    "eq12_difference_km": r["diff_apogee_gain_eq12_km"],
                },
            ),
            (
                "semimajor_axis_gain",
                "Δa",
                r["paper_semimajor_axis_gain_km"],
                r["semimajor_axis_gain_km"],
                r["diff_semimajor_axis_gain_km"],
                {},
            ),
        ):
            out.append(
                claim(
                    f"table1.e={e:g}.{key}",
                    f"Table 1: e = {e:g}, {label} = {paper:,.0f} km",
                    {
                        "paper_km": paper,
                        "reproduced_km": value,
                        "difference_km": diff,
                        "paper_row_implied_r2_km": r["paper_implied_r2_from_perigee_km"],
                        **extra,
                    },
                    f"|reproduced − paper| ≤ {CELL_TOL_KM:g} km under the reading of docs/model.md "
                    "(δ = 0.1 θ̇p, gain from rp); otherwise not reproducible from the text when "
                    f"the paper's row is inconsistent with r2 by > {ROW_CHECK_TOL_KM:g} km",
                    r[f"verdict_{key}"],
                    f"{label}: reproduced {value:,.1f} km vs paper {paper:,.0f} km "
                    f"(diff {diff:+.1f} km); {row_note}.",
                    ARTEFACT,
                )
            )
    if len(t) >= 2:
        gains = t["apogee_gain_from_perigee_km"].to_numpy(float)
        eq12 = t["apogee_gain_eq12_km"].to_numpy(float)
        increasing = bool(np.all(np.diff(gains) > 0))
        out.append(
            claim(
                "table1.gain_increases_with_e",
                "It may be noted that a larger altitude gain can result for higher eccentricity.",
                {
                    "apogee_gain_from_perigee_km": dict(
                        zip([f"{e:g}" for e in t["eccentricity"]], gains, strict=True)
                    ),
                    "apogee_gain_eq12_km": dict(
                        zip([f"{e:g}" for e in t["eccentricity"]], eq12, strict=True)
                    ),
                    "eq12_increasing": bool(np.all(np.diff(eq12) > 0)),
                },
                "the reproduced gain (from rp) strictly increases with e over the data's rows",
                increasing,
                "Reproduced ΔRa2 from rp: "
                + ", ".join(
                    f"e = {e:g}: {g:,.0f} km" for e, g in zip(t["eccentricity"], gains, strict=True)
                )
                + f"; Eq. (12) gain increasing too: {bool(np.all(np.diff(eq12) > 0))}.",
                ARTEFACT,
            )
        )
    return out
