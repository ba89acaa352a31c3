"""Table 1: apogee gain and semimajor-axis increase vs eccentricity (release at perigee)."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np
import pandas as pd

from ._io import ReportFiles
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
#: Rows of the markdown table besides the paper's: a longer sweep shows this many, spread
#: evenly over it (its first and last included); table1.csv has every row.
MAX_SHOWN_ROWS = 25
#: At most this many distinct values of a parameter are listed in the table's note; more are
#: given as their range.
MAX_LISTED_VALUES = 6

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


def _paper_rows(e: np.ndarray) -> np.ndarray:
    """For each eccentricity, the index of its row in :data:`PAPER` (-1: not the paper's)."""
    keys = np.array(list(PAPER))
    close = np.abs(e[:, None] - keys[None, :]) <= 1e-9
    return np.where(close.any(axis=1), close.argmax(axis=1), -1)


def _rate_references(e: np.ndarray, ratio: np.ndarray) -> np.ndarray:
    """Which pitch-rate unit each row's prescribed delta was taken in, read back from the
    data (``ratio = delta / prescribed``)."""
    local = np.sqrt(1.0 + e) / (1.0 - e) ** 1.5  # theta_dot_p / n
    with np.errstate(invalid="ignore"):
        return np.select(
            [
                np.abs(local - 1.0) <= 1e-9 * np.maximum(local, 1.0),
                np.abs(ratio - local) <= 1e-6 * np.maximum(np.abs(ratio), local),
                np.abs(ratio - 1.0) <= 1e-6 * np.maximum(np.abs(ratio), 1.0),
            ],
            ["local = mean (e = 0)", "local perigee rate", "mean motion"],
            "unknown",
        )


def _verdicts(diff: np.ndarray, consistent: np.ndarray) -> np.ndarray:
    return np.where(
        np.abs(diff) <= CELL_TOL_KM, REPRODUCED, np.where(consistent, DEVIATES, NOT_REPRODUCIBLE)
    )


#: The metrics columns Table 1 reads (a million-row table is read in these alone).
COLUMNS = [
    "status",
    "orbit.eccentricity",
    "orbit.perigee_radius_km",
    "release.pitch_rate",
    "delta",
    "r2_km",
    "apogee_gain_from_perigee_km",
    "apogee_gain_km",
    "semimajor_axis_gain_km",
]


def measure(data: ReportData) -> pd.DataFrame | None:
    """One row per eccentricity (``CSV_COLUMNS``); the paper's columns filled on its rows.
    Column by column, not row by row: a sweep of a million eccentricities takes a second.
    Computed once per build (the table and the claims share it)."""
    return data.memo((STUDY, "measure"), lambda: _measure(data))


def _measure(data: ReportData) -> pd.DataFrame | None:
    df = data.metrics(STUDY, COLUMNS)
    if df is None:
        return None
    rel = released(df)
    if rel.empty:
        return None
    rel = rel.assign(e=rel["orbit.eccentricity"].fillna(0.0)).sort_values("e", kind="stable")
    rel = rel.drop_duplicates("e")
    e = rel["e"].to_numpy(float)
    rp = rel["orbit.perigee_radius_km"].to_numpy(float)
    prescribed = (
        rel["release.pitch_rate"].to_numpy(float)
        if "release.pitch_rate" in rel
        else np.full(e.size, math.nan)
    )
    delta = rel["delta"].to_numpy(float)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(prescribed != 0.0, delta / prescribed, math.nan)
    t = pd.DataFrame(
        {
            "eccentricity": e,
            "perigee_radius_km": rp,
            "release_pitch_rate": prescribed,
            "delta_over_n": delta,
            "rate_reference": _rate_references(e, ratio),
            "r2_km": rel["r2_km"].to_numpy(float),
            "apogee_gain_from_perigee_km": rel["apogee_gain_from_perigee_km"].to_numpy(float),
            "apogee_gain_eq12_km": rel["apogee_gain_km"].to_numpy(float),
            "semimajor_axis_gain_km": rel["semimajor_axis_gain_km"].to_numpy(float),
        }
    ).reindex(columns=CSV_COLUMNS)
    which = _paper_rows(e)
    mine = np.flatnonzero(which >= 0)
    if mine.size:
        g, da = (np.array(list(PAPER.values()))[which[mine]]).T
        rp_p, e_p, r2 = rp[mine], e[mine], t["r2_km"].to_numpy()[mine]
        imp_p = implied_r2_km(rp_p, e_p, g, da, from_perigee=True)
        imp_12 = implied_r2_km(rp_p, e_p, g, da, from_perigee=False)
        consistent = np.minimum(np.abs(imp_p - r2), np.abs(imp_12 - r2)) <= ROW_CHECK_TOL_KM
        d_g = t["apogee_gain_from_perigee_km"].to_numpy()[mine] - g
        d_a = t["semimajor_axis_gain_km"].to_numpy()[mine] - da
        paper = {
            "paper_apogee_gain_km": g,
            "diff_apogee_gain_from_perigee_km": d_g,
            "diff_apogee_gain_eq12_km": t["apogee_gain_eq12_km"].to_numpy()[mine] - g,
            "paper_semimajor_axis_gain_km": da,
            "diff_semimajor_axis_gain_km": d_a,
            "paper_implied_r2_from_perigee_km": imp_p,
            "paper_implied_r2_eq12_km": imp_12,
            "paper_row_consistent": consistent,
            "verdict_apogee_gain": _verdicts(d_g, consistent),
            "verdict_semimajor_axis_gain": _verdicts(d_a, consistent),
        }
        for column, values in paper.items():
            if values.dtype.kind in "bUO":  # booleans and verdicts: object columns, NaN elsewhere
                t[column] = t[column].astype(object)
                values = values.astype(object)
            t.iloc[mine, t.columns.get_loc(column)] = values
    return t


def _fmt(value, digits: int = 1) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    if isinstance(value, bool | np.bool_):
        return "yes" if value else "no"
    if isinstance(value, str):
        return value
    return f"{value:,.{digits}f}"


def shown_rows(t: pd.DataFrame) -> pd.DataFrame:
    """The rows of the markdown table: every row of a short table; of a longer one, the
    paper's and :data:`MAX_SHOWN_ROWS` others spread evenly over the sweep."""
    if len(t) <= len(PAPER) + MAX_SHOWN_ROWS:
        return t
    spread = np.unique(np.linspace(0, len(t) - 1, MAX_SHOWN_ROWS).round().astype(int))
    paper = np.flatnonzero(t["paper_apogee_gain_km"].notna().to_numpy())
    return t.iloc[np.union1d(spread, paper)]


def _values(column: pd.Series, fmt: str = "g") -> str:
    """A column's distinct values, listed, or their range when there are many."""
    distinct = np.unique(column.to_numpy(float))
    distinct = distinct[np.isfinite(distinct)]
    if distinct.size > MAX_LISTED_VALUES:
        return f"{distinct.size:,} values from {distinct[0]:{fmt}} to {distinct[-1]:{fmt}}"
    return ", ".join(f"{v:{fmt}}" for v in distinct)


def _reproduced_cells(t: pd.DataFrame) -> list[str]:
    cells = []
    for _, r in t[t["paper_apogee_gain_km"].notna()].iterrows():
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
    shown = shown_rows(t)
    for _, r in shown.iterrows():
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
    r2 = _values(t["r2_km"].round(4), ".2f")
    reproduced = _reproduced_cells(t)
    rows = (
        f"\n*{len(shown):,} of the {len(t):,} eccentricities computed are shown (the paper's "
        "and others spread over the sweep); every row is in "
        "[table1.csv](table1.csv).*\n"
        if len(shown) < len(t)
        else ""
    )
    note = (
        '\n**Reading used** (docs/model.md, "Table 1"): release at '
        "perigee of the initial "
        "orbit (perigee radius "
        + _values(t["perigee_radius_km"])
        + " km) with the tether on the local vertical, pitch rate δ = "
        + _values(t["release_pitch_rate"])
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
    return f"{CAPTION}\n\n" + head + "\n".join(lines) + "\n" + rows + note


def render(data: ReportData, out: ReportFiles) -> list[Path]:
    t = measure(data)
    if t is None:
        return []
    return [
        out.write_text("table1.md", "# " + markdown(t)),
        out.write("table1.csv", csv_text(t).encode()),
    ]


def csv_text(t: pd.DataFrame, rows_at_once: int = 65536) -> str:
    """``t.to_csv(index=False, float_format="%.4f")``, the same text, formatted a column at
    a time: pandas formats each value through its own machinery, a Python call a cell. A column
    of the paper's values, empty but on its rows, is formatted only there; ``rows_at_once`` rows
    are formatted at a time (a million rows' cells as
    Python strings would take a gigabyte)."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(t.columns)
    for start in range(0, len(t), rows_at_once):
        block = t.iloc[start : start + rows_at_once]
        writer.writerows(zip(*(_cells(block[name]) for name in t.columns), strict=True))
    return buffer.getvalue()


def _cells(column: pd.Series) -> list[str]:
    """A column's CSV cells: floats as ``%.4f``, booleans and strings as pandas writes them,
    a missing value empty."""
    if column.dtype.kind != "f":
        return ["" if v is None or v != v else str(v) for v in column.tolist()]
    values = column.to_numpy()
    known = np.flatnonzero(~np.isnan(values))
    if known.size == values.size:
        return [f"{v:.4f}" for v in values.tolist()]
    cells = [""] * values.size
    for i, v in zip(known.tolist(), values[known].tolist(), strict=True):
        cells[i] = f"{v:.4f}"
    return cells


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
        out.append(_increasing_claim(t))
    return out


def _increasing_claim(t: pd.DataFrame) -> dict:
    """The gain strictly increases with e over the data's rows; the values listed are those
    of the rows the table shows (a sweep's every row is in table1.csv), with the first row
    where the gain does not increase, if any."""
    gains = t["apogee_gain_from_perigee_km"].to_numpy(float)
    eq12 = t["apogee_gain_eq12_km"].to_numpy(float)
    e = t["eccentricity"].to_numpy(float)
    increasing = bool(np.all(np.diff(gains) > 0))
    eq12_increasing = bool(np.all(np.diff(eq12) > 0))
    shown = shown_rows(t)
    labels = [f"{v:g}" for v in shown["eccentricity"]]
    measured: dict = {
        "apogee_gain_from_perigee_km": dict(
            zip(labels, shown["apogee_gain_from_perigee_km"].to_numpy(float), strict=True)
        ),
        "apogee_gain_eq12_km": dict(
            zip(labels, shown["apogee_gain_eq12_km"].to_numpy(float), strict=True)
        ),
        "eq12_increasing": eq12_increasing,
    }
    listed = ", ".join(
        f"e = {v:g}: {g:,.0f} km"
        for v, g in zip(shown["eccentricity"], shown["apogee_gain_from_perigee_km"], strict=True)
    )
    if len(shown) < len(t):
        measured["eccentricities"] = len(t)
        listed = f"{len(t):,} eccentricities from {e[0]:g} to {e[-1]:g}; {listed}"
    if not increasing:
        k = int(np.flatnonzero(np.diff(gains) <= 0)[0])
        measured["first_not_increasing"] = {"from_e": e[k], "to_e": e[k + 1],
                                            "from_km": gains[k], "to_km": gains[k + 1]}  # fmt: skip
        listed += (f"; it does not increase from e = {e[k]:g} ({gains[k]:,.1f} km) to "
                   f"e = {e[k + 1]:g} ({gains[k + 1]:,.1f} km)")  # fmt: skip
    return claim(
        "table1.gain_increases_with_e",
        "It may be noted that a larger altitude gain can result for higher eccentricity.",
        measured,
        "the reproduced gain (from rp) strictly increases with e over the data's rows",
        increasing,
        f"Reproduced ΔRa2 from rp: {listed}; Eq. (12) gain increasing too: {eq12_increasing}.",
        ARTEFACT,
    )
