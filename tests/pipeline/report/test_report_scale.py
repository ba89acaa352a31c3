"""The report of a long sweep: bounded tables, claims and figures, with every row kept in the
data files (the figures' curves through their envelope, their marks one per place)."""

from __future__ import annotations

import json

import matplotlib
import numpy as np
import pandas as pd
from invariants import prescribed_release_orbit

import tetherlift as tl
from pipeline.report import style, table1

matplotlib.use("Agg")


def test_a_long_table1_sweep_shows_a_bounded_table_and_keeps_every_row(cli, tmp_path):
    paper = list(table1.PAPER)
    sweep = sorted({*paper, *np.round(np.linspace(0.0, 0.9, 300), 6).tolist()})
    values = ",".join(f"{e:g}" for e in sweep)
    out = cli("+study=table1", f"study.sweep.orbit.eccentricity=[{values}]", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    reports = tmp_path / "data/reports"

    # The markdown: the paper's five rows and MAX_SHOWN_ROWS others, and says so.
    md = (reports / "table1.md").read_text()
    rows = [line for line in md.splitlines() if line.startswith("| ") and "paper" not in line]
    shown = [float(line.split("|")[1]) for line in rows]
    assert len(rows) <= len(paper) + table1.MAX_SHOWN_ROWS
    assert set(paper) <= set(shown) and {sweep[0], sweep[-1]} <= set(shown)
    assert f"of the {len(sweep)} eccentricities computed are shown" in md
    assert "reproduced" in md  # the paper's rows keep their verdicts

    # The CSV: every eccentricity, each with the gain of its run in the metrics table.
    csv = pd.read_csv(reports / "table1.csv")
    metrics = pd.read_parquet(tmp_path / "data/table1/metrics.parquet")
    metrics = metrics.sort_values("orbit.eccentricity")
    assert len(csv) == len(sweep)
    assert np.allclose(csv["eccentricity"], metrics["orbit.eccentricity"], atol=5e-5)
    assert np.allclose(csv["apogee_gain_from_perigee_km"],
                       metrics["apogee_gain_from_perigee_km"], atol=1e-4)  # fmt: skip

    # An independent check of a row that is not the paper's: the prescribed release, written
    # out (tests/invariants.py), not tetherlift's release code.
    i = int(np.argmin(np.abs(metrics["orbit.eccentricity"].to_numpy() - 0.33)))
    e = float(metrics["orbit.eccentricity"].iloc[i])
    orbit = prescribed_release_orbit((1e5, 500.0, 500.0), 100.0, 6818.0, e, 0.1,
                                     tl.MU_EARTH_KM3_S2)  # fmt: skip
    assert e not in table1.PAPER
    assert abs(csv["apogee_gain_from_perigee_km"].iloc[i] - (orbit.apogee - 6818.0)) < 1e-4

    # The claim on the whole sweep: computed over every row, listing the shown ones.
    claims = {c["id"]: c for c in json.loads((reports / "claims.json").read_text())}
    increasing = claims["table1.gain_increases_with_e"]
    assert increasing["measured"]["eccentricities"] == len(sweep)
    assert len(increasing["measured"]["apogee_gain_from_perigee_km"]) == len(shown)
    assert f"{len(sweep)} eccentricities from 0 to 0.9" in increasing["evidence"]


def test_a_long_curve_is_drawn_as_a_line_through_its_envelope_and_a_short_one_marked():
    from matplotlib.figure import Figure

    x = np.linspace(0.0, 10.0, 100_001)
    y = np.sin(3.0 * x) + 1e-4 * np.cos(500.0 * x)
    ax = Figure().subplots()
    style.curve(ax, x, y, "o-", ms=2, color="k")
    (line,) = ax.get_lines()
    drawn_x, drawn_y = line.get_data()
    assert line.get_marker() in ("None", "", None) and line.get_linestyle() == "-"
    assert len(drawn_x) <= style.MAX_CURVE_POINTS + 2
    assert (drawn_y.max(), drawn_y.min()) == (y.max(), y.min())

    short = np.arange(style.MAX_MARKED_POINTS, dtype=float)
    ax = Figure().subplots()
    style.curve(ax, short, short**2, "o-", ms=2)
    (line,) = ax.get_lines()
    assert line.get_marker() == "o" and len(line.get_xdata()) == short.size


def test_spread_marks_keep_one_mark_in_every_place_that_has_some():
    few = np.array([3.0, 1.0, 2.0])
    assert style.spread_marks(few).tolist() == [0, 1, 2]  # few: all, in order

    rng = np.random.default_rng(1)
    x = rng.uniform(0.0, 60.0, 50_000)
    y = np.where(x < 20.0, 1000.0 + x, rng.uniform(600.0, 1100.0, x.size))
    y[::97] = np.nan  # not drawn: such points share one cell per column of the grid
    kept = style.spread_marks(x, y)
    assert kept.size <= style.MARK_CELLS**2 and np.all(np.diff(kept) > 0)
    cells = style.MARK_CELLS

    def cell(i):
        fx = np.nanmin(x), np.nanmax(x)
        fy = np.nanmin(y), np.nanmax(y)
        cx = np.round((x[i] - fx[0]) * (cells - 1) / (fx[1] - fx[0]))
        cy = np.round(np.nan_to_num((y[i] - fy[0]) * (cells - 1) / (fy[1] - fy[0]), nan=-1.0))
        return set(zip(cx.tolist(), cy.tolist(), strict=True))

    every = np.arange(x.size)
    assert cell(kept) == cell(every)  # every occupied cell keeps a mark...
    assert len(cell(kept)) == kept.size  # ...and only one

    line = style.spread_marks(np.linspace(0.0, 1.0, 10_000))  # along x alone
    assert line.size == cells and line[0] == 0


def test_table1_csv_is_the_text_pandas_writes():
    """The table's CSV, formatted a block of rows at a time, is pandas' ``to_csv`` text: the
    same digits, empty cells, booleans and quoting."""
    rng = np.random.default_rng(5)
    n = 1000
    gains = rng.normal(0.0, 1e4, n)
    gains[::3] = np.nan
    frame = pd.DataFrame(
        {
            "eccentricity": np.linspace(0.0, 0.9, n),
            "gain_km": gains,
            "tiny": rng.normal(0.0, 1e-4, n),  # -0.0000 and rounding at the fourth decimal
            "verdict": np.where(np.arange(n) % 7 == 0, "reproduced", None).astype(object),
            "consistent": pd.Series(np.where(np.arange(n) % 2, True, np.nan), dtype=object),
            "note": ["a, with a comma" if i % 5 == 0 else 'a "quote"' for i in range(n)],
        }
    )
    expected = frame.to_csv(index=False, float_format="%.4f")
    assert table1.csv_text(frame, rows_at_once=128) == expected
    assert table1.csv_text(frame.iloc[:0]) == frame.iloc[:0].to_csv(index=False)
