"""Where to start deploying on an elliptic orbit (``+study=elliptic``): the gain and the
release point against the true anomaly at which deployment starts, per eccentricity, beside
Table 1's prescribed release at perigee.

Not a paper artefact: no claims. Writes ``elliptic.png/.svg`` and ``elliptic_summary.json``.
The release's true anomaly is the c.m.'s, from Kepler's equation at the release time (the
tether perturbs the c.m.'s motion by about ``mubar (l/a)^2``, a few 1e-5 rad per radian);
Table 1's values are its own computation (:func:`tetherlift.release_from_prescribed_state`,
pitch rate 0.1 of the local orbital rate at perigee), which integrates nothing.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

import tetherlift as tl

from . import style
from ._io import NOT_BUILT, ReportFiles, read_summary, save_figure, section_head, write_summary
from .data import ReportData, metrics_path, released, system_of

STUDY = "elliptic"
ARTEFACT = "elliptic.png"
SUMMARY = "elliptic_summary.json"
OPTIONAL = True
TABLE1_PITCH_RATE = 0.1  #: Table 1's prescribed pitch rate, units of the local rate at perigee
#: Looks of the figure (:data:`pipeline.report.style.LOOKS`).
TABLE1_LOOK, SLACK_LOOK, NO_RELEASE_LOOK = "dotted", "slack", "no_release"
#: A curve's line is also left out between neighbouring starts whose gains differ by more
#: than this fraction of the curve's range (:func:`pipeline.report.style.jumps`): 15° apart,
#: a line would show gains no start gives (where the tether goes slack, for one).
JUMP_FRACTION = 0.4
CAPTION = (
    "Where to start deploying on an elliptic orbit (not in the paper): (a) apogee gain from the "
    "original apogee (Eq. 12) and (b) from the original perigee (Table 1's reading) vs the true "
    "anomaly at which uniform deployment starts, per eccentricity, with Table 1's prescribed "
    f"release at perigee ({style.words(TABLE1_LOOK)}); (c) the true anomaly of the release "
    f"({style.words('dots')}). A curve's line is broken where neighbouring starts release at "
    "different vertical crossings or their gains jump. Slack runs: "
    f"{style.words(SLACK_LOOK)}; runs not released: {style.words(NO_RELEASE_LOOK)}."
)


def true_anomaly_after_deg(nu0_deg, e, t_s, n):
    """True anomaly (deg, in [0, 360)) ``t_s`` after ``nu0_deg`` on a Keplerian orbit of
    eccentricity ``e`` and mean motion ``n`` (rad/s); numbers or arrays (element-wise)."""
    scalar = all(np.ndim(v) == 0 for v in (nu0_deg, e, t_s, n))
    nu0, e, t_s, n = (np.atleast_1d(np.asarray(v, dtype=float)) for v in (nu0_deg, e, t_s, n))
    nu0 = np.radians(nu0)
    big_e0 = 2.0 * np.arctan2(np.sqrt(1 - e) * np.sin(nu0 / 2), np.sqrt(1 + e) * np.cos(nu0 / 2))
    mean = big_e0 - e * np.sin(big_e0) + n * t_s
    mean, e = np.broadcast_arrays(mean, e)
    big_e = mean.copy()
    active = np.flatnonzero(np.isfinite(mean))
    for _ in range(50):  # Newton on Kepler's equation, each element until its step is tiny
        if active.size == 0:
            break
        x, ea = big_e[active], e[active]
        step = (x - ea * np.sin(x) - mean[active]) / (1 - ea * np.cos(x))
        big_e[active] = x - step
        active = active[~(np.abs(step) < 1e-14)]
    nu = 2.0 * np.arctan2(np.sqrt(1 + e) * np.sin(big_e / 2), np.sqrt(1 - e) * np.cos(big_e / 2))
    out = np.degrees(nu) % 360.0
    return float(out[0]) if scalar else out


#: The metrics columns the study's report reads (a million-row table is read in these alone).
COLUMNS = [
    "status", "taut", "orbit.perigee_radius_km", "orbit.eccentricity", "orbit.true_anomaly_deg",
    "release_time_s", "deployment_end_s", "deployment.rate_mps", "apogee_gain_from_perigee_km",
    "apogee_gain_km", "delta", "system.orbiter_mass_kg", "system.payload_mass_kg",
    "system.tether_mass_kg", "system.initial_length_m", "system.max_length_km",
]  # fmt: skip


def _table(data: ReportData) -> pd.DataFrame | None:
    """The runs with their release's true anomaly; once per build (summary and figure)."""
    return data.memo((STUDY, "table"), lambda: _with_release_anomaly(data))


def _with_release_anomaly(data: ReportData) -> pd.DataFrame | None:
    df = data.metrics(STUDY, COLUMNS)
    if df is None:
        return None
    df = df.copy()
    rp, e = df["orbit.perigee_radius_km"].to_numpy(float), df["orbit.eccentricity"].to_numpy(float)
    # Each distinct orbit's mean motion, as tetherlift computes it (a few orbits, many rows).
    pairs, which = np.unique(np.stack([rp, e]), axis=1, return_inverse=True)
    n = np.array([tl.InitialOrbit(float(r), float(x)).mean_motion_rad_s for r, x in pairs.T])
    nus = true_anomaly_after_deg(
        df["orbit.true_anomaly_deg"].to_numpy(float), e, df["release_time_s"].to_numpy(float),
        n[which.ravel()],
    )  # fmt: skip
    df["release_true_anomaly_deg"] = np.where(df["status"] == tl.RELEASED, nus, math.nan)
    df["period_s"] = 2.0 * math.pi / n[which.ravel()]
    return df.sort_values(["orbit.eccentricity", "orbit.true_anomaly_deg"], kind="stable")


def _prescribed(row, e: float) -> dict:
    system = system_of(row)
    result = tl.release_from_prescribed_state(
        system, tl.InitialOrbit(float(row["orbit.perigee_radius_km"]), e), TABLE1_PITCH_RATE
    )
    return {
        "apogee_gain_from_perigee_km": result.apogee_gain_from_perigee_km,
        "apogee_gain_km": result.apogee_gain_km,
    }


def summarize(data: ReportData) -> dict | None:
    df = _table(data)
    if df is None:
        return None
    out = {"runs": len(df), "released": int((df["status"] == tl.RELEASED).sum()),
           "slack": int((df["taut"] == 0).sum()), "by_eccentricity": {}}  # fmt: skip
    rate = df["deployment.rate_mps"].dropna().unique()
    out["deployment_rate_mps"] = [float(r) for r in rate]
    for e, group in df.groupby("orbit.eccentricity"):
        rel = released(group)
        taut = rel[rel["taut"] == 1.0]
        entry: dict = {
            "runs": len(group),
            "released": len(rel),
            "slack": int((group["taut"] == 0).sum()),
        }
        entry["table1_prescribed"] = _prescribed(group.iloc[0], float(e))
        rp = float(group.iloc[0]["orbit.perigee_radius_km"])
        # R_a - r_p = 2ae: what the gain from perigee adds to the gain from the apogee.
        entry["apogee_minus_perigee_km"] = 2.0 * rp / (1.0 - float(e)) * float(e)
        at_perigee = group[group["orbit.true_anomaly_deg"] == 0.0]
        if len(at_perigee) and at_perigee.iloc[0]["status"] == tl.RELEASED:
            entry["start_at_perigee_gain_from_perigee_km"] = float(
                at_perigee.iloc[0]["apogee_gain_from_perigee_km"]
            )
            entry["start_at_perigee_taut"] = bool(at_perigee.iloc[0]["taut"] == 1.0)
        if len(taut):
            gains = taut["apogee_gain_from_perigee_km"]
            for label, pick in (("best", gains.idxmax()), ("worst", gains.idxmin())):
                row = taut.loc[pick]
                entry[label] = {
                    "start_true_anomaly_deg": float(row["orbit.true_anomaly_deg"]),
                    "apogee_gain_from_perigee_km": float(row["apogee_gain_from_perigee_km"]),
                    "apogee_gain_km": float(row["apogee_gain_km"]),
                    "release_true_anomaly_deg": float(row["release_true_anomaly_deg"]),
                    "delta": float(row["delta"]),
                }
        out["by_eccentricity"][f"{float(e):g}"] = entry
    return out


def render(data: ReportData, out: ReportFiles) -> list[Path]:
    summary = summarize(data)
    if summary is None:
        return []
    paths = [write_summary(out, SUMMARY, summary, digits=8)]
    df = _table(data)
    groups = list(df.groupby("orbit.eccentricity", sort=True))
    slack_look = style.LOOKS[SLACK_LOOK]
    with style.journal_style():
        fig, axes = style.new_figure(style.TWO_COLUMN_IN, 3.0, ncols=3)
        ax, bx, cx = axes[0]
        bx.set_yscale("log")
        for (e, group), color in zip(groups, style.distinct_colors(len(groups)), strict=True):
            rel = released(group)
            x = rel["orbit.true_anomaly_deg"]
            wait = rel["release_time_s"] - rel["deployment_end_s"]
            moves = style.release_moves(wait, rel["period_s"])
            for axis, column, log, label in (
                (ax, "apogee_gain_km", False, f"e = {e:g}"),
                (bx, "apogee_gain_from_perigee_km", True, None),
            ):
                breaks = moves | style.jumps(rel[column], JUMP_FRACTION, log=log)
                style.curve(axis, x, rel[column], "o-", breaks=breaks, ms=2, color=color,
                            **({} if label is None else {"label": label}))  # fmt: skip
            style.marks(cx, x, rel["release_true_anomaly_deg"],
                        **style.LOOKS["dots"].kw(ms=2, color=color))  # fmt: skip
            slack = rel[rel["taut"] == 0]
            for axis, column in ((ax, "apogee_gain_km"), (bx, "apogee_gain_from_perigee_km")):
                style.marks(axis, slack["orbit.true_anomaly_deg"], slack[column],
                            **slack_look.kw())  # fmt: skip
            style.mark_no_release(ax, group, "orbit.true_anomaly_deg", color)
            prescribed = summary["by_eccentricity"][f"{float(e):g}"]["table1_prescribed"]
            bx.axhline(prescribed["apogee_gain_from_perigee_km"],
                       **style.LOOKS[TABLE1_LOOK].kw(color=color, lw=0.8))  # fmt: skip
        # The marks' own legend entries (proxies: the marks themselves are spread per panel).
        ax.plot([], [], **slack_look.kw(label=f"slack tether ({summary['slack']} runs)"))
        unreleased = summary["runs"] - summary["released"]
        if unreleased:
            no_release = style.LOOKS[NO_RELEASE_LOOK]
            ax.plot([], [], **no_release.kw(color="0.3", label=f"not released ({unreleased})"))
        for axis in (ax, bx, cx):
            axis.set_xlabel("true anomaly at the start, deg")
            axis.set_xticks(range(0, 361, 90))
        ax.set_ylabel(r"apogee gain $R_{a2} - R_a$, km")
        ax.set_title("(a) from the original apogee")
        bx.set_ylabel(r"gain from perigee $R_{a2} - r_p$, km")
        bx.set_title(f"(b) from perigee; {style.words(TABLE1_LOOK)}: Table 1")
        cx.set_ylabel("true anomaly at release, deg")
        cx.set_yticks(range(0, 361, 90))
        cx.set_title("(c) where the release happens")
        fig.legend(loc="outside lower center", ncol=4)
        paths += save_figure(fig, out, STUDY)
    return paths


def claims(data: ReportData) -> list[dict]:
    return []  # not a claim of the paper


def _reading(e: str, entry: dict, table1: float, perigee, perigee_taut) -> str:
    """One eccentricity's reading: the best and worst taut starts in both readings of the
    gain, against Table 1's release and against the start at perigee when that is taut."""
    best, worst = entry["best"], entry["worst"]
    gain, from_perigee = best["apogee_gain_km"], best["apogee_gain_from_perigee_km"]
    two_ae = entry.get("apogee_minus_perigee_km", from_perigee - gain)
    if perigee is None:
        against = "the start at perigee did not release"
    elif perigee_taut:
        against = f"{from_perigee - perigee:+,.0f} km over the (taut) start at perigee"
    else:
        against = (f"no comparison with the start at perigee, whose tether goes slack "
                   f"(taut = 0: outside the rigid model; its {perigee:,.0f} km from perigee is "
                   "not a gain of this model)")  # fmt: skip
    return (
        f"e = {e} ($2ae$ = {two_ae:,.0f} km): the best start, ν = "
        f"{best['start_true_anomaly_deg']:g}° (release at ν ≈ "
        f"{best['release_true_anomaly_deg']:.0f}°), gives {gain:+,.0f} km from the original "
        f"apogee = {from_perigee:,.0f} km from perigee; {from_perigee - table1:+,.0f} km over "
        f"Table 1's prescribed release; {against}. The worst start (ν = "
        f"{worst['start_true_anomaly_deg']:g}°) gives {worst['apogee_gain_km']:+,.0f} km from "
        f"the apogee = {worst['apogee_gain_from_perigee_km']:,.0f} km from perigee."
    )


def index_lines(data: ReportData, out: ReportFiles) -> list[str]:
    s = read_summary(out, SUMMARY)
    if s is None:
        return list(NOT_BUILT)
    title = "**Where to start deploying on an elliptic orbit** — guide: `docs/design-studies.md`."
    out = section_head(out, title, "Elliptic", ARTEFACT, SUMMARY, CAPTION)
    rates = ", ".join(f"{r:g}" for r in s["deployment_rate_mps"])
    out += [
        f"Data: `{metrics_path(data.data_dir, STUDY)}` — {s['runs']} runs ({s['released']} "
        f"released, {s['slack']} with a slack tether), uniform deployment at {rates} m/s.",
        "",
        "| e | Table 1 (prescribed, perigee), km | start at perigee, km | best start, deg "
        "| its gain from perigee, km | released at, deg | worst start, deg | its gain, km |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    readings = []
    for e, entry in s["by_eccentricity"].items():
        best, worst = entry.get("best"), entry.get("worst")
        table1 = entry["table1_prescribed"]["apogee_gain_from_perigee_km"]
        perigee = entry.get("start_at_perigee_gain_from_perigee_km")
        # An entry of an older summary has no flag: its perigee start's state is not known.
        perigee_taut = entry.get("start_at_perigee_taut")
        shown = "—" if perigee is None else f"{perigee:.0f}"
        if perigee is not None and perigee_taut is not True:
            shown += " (slack)" if perigee_taut is False else " (taut?)"
        cells = [e, f"{table1:.0f}", shown]
        if best and worst:
            cells += [
                f"{best['start_true_anomaly_deg']:g}",
                f"{best['apogee_gain_from_perigee_km']:.0f}",
                f"{best['release_true_anomaly_deg']:.0f}",
                f"{worst['start_true_anomaly_deg']:g}",
                f"{worst['apogee_gain_from_perigee_km']:.0f}",
            ]
            if float(e) > 0:
                readings.append(_reading(e, entry, table1, perigee, perigee_taut))
        else:
            cells += ["—"] * 5
        out.append("| " + " | ".join(cells) + " |")
    out += [
        "",
        "Reading (taut runs only: a run whose tether goes slack, `taut = 0`, is outside the "
        "rigid-tether model, and no gain is compared with one). Each gain is given in both "
        "readings: **from the original apogee**, $R_{a2} - R_a$ (Eq. 12, panel a), and **from "
        "perigee**, $R_{a2} - r_p$ (Table 1's reading, panel b), which adds the orbit's own "
        "$R_a - r_p = 2ae$ to the first.",
        "",
    ] + [f"- {r}" for r in readings]
    return [*out, ""]
