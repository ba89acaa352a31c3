"""Fig. 6: apogee gain vs roll amplitude for several pitch amplitudes; the "14 times" rule."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

import tetherlift as tl

from . import style
from ._io import ReportFiles, save_figure
from .claims import claim
from .data import ReportData, released

STUDY = "fig6"
ARTEFACT = "fig6.png"
CAPTION = "Fig. 6 Variation of the apogee height gain with pitch and roll amplitudes."
SMALL_PITCH_DEG = 20.0
LARGE_PITCH_DEG = 60.0
FOURTEEN_TOL = 0.5
PENDULUM_TOL = 0.01


#: The metrics columns Fig. 6 reads (a million-row table is read in these alone).
COLUMNS = ["status", "taut", "initial.pitch_deg", "initial.roll_deg", "apogee_gain_km", "delta",
           "rule_7_4delta_km", "r2_km", "system.max_length_km"]  # fmt: skip


def _table(data: ReportData) -> pd.DataFrame | None:
    """The runs by pitch and roll amplitude; once per build (the figure and the claims)."""
    return data.memo((STUDY, "table"), lambda: _sorted_table(data))


def _sorted_table(data: ReportData) -> pd.DataFrame | None:
    df = data.metrics(STUDY, COLUMNS)
    if df is None:
        return None
    df = df.assign(
        alpha_a=df["initial.pitch_deg"].abs().round(9),
        gamma_a=df["initial.roll_deg"].abs().round(9),
    )
    return df.sort_values(["alpha_a", "gamma_a"], kind="stable")


def render(data: ReportData, out: ReportFiles) -> list[Path]:
    df = _table(data)
    if df is None:
        return []
    groups = list(df.groupby("alpha_a", sort=True))
    any_no_release = bool((df["status"] != tl.RELEASED).any())
    with style.journal_style():
        fig, axes = style.new_figure(style.COLUMN_IN, 3.1)
        ax, strip = axes[0, 0], None
        if any_no_release:
            ax, strip = style.no_release_strip(fig, ax)
        for i, ((alpha_a, group), color) in enumerate(
            zip(groups, style.colors(len(groups)), strict=True)
        ):
            rel = released(group)
            style.curve(
                ax,
                rel["gamma_a"],
                rel["apogee_gain_km"],
                "o-",
                color=color,
                label=rf"$\alpha_a$ = {alpha_a:g}°",
            )
            if strip is not None:  # one row of the strip per curve
                style.mark_no_release(strip, group, "gamma_a", color, y=style.strip_row(i, groups))
        if strip is not None:
            ax.plot([], [], "x", color="0.3", label="no release (strip below)")
        style.mark_slack(ax, df, "gamma_a", "apogee_gain_km")
        ax.set_ylabel(r"apogee gain $\Delta R_{a2}$, km")
        (strip or ax).set_xlabel(r"roll amplitude $\gamma_a$, deg")
        fig.legend(loc="outside lower center", ncol=3)
        return save_figure(fig, out, "fig6")


def _roll_effect(df: pd.DataFrame) -> dict:
    out = {}
    for alpha_a, group in df.groupby("alpha_a", sort=True):
        rel = released(group)
        base = rel[rel["gamma_a"] == 0]
        rolled = rel[rel["gamma_a"] > 0]
        if base.empty or rolled.empty:
            continue
        g0 = float(base["apogee_gain_km"].iloc[0])
        last = rolled.iloc[-1]
        out[float(alpha_a)] = {
            "gain_at_gamma0_km": g0,
            "largest_gamma_a_deg": float(last["gamma_a"]),
            "gain_at_largest_gamma_km": float(last["apogee_gain_km"]),
            "change_at_largest_gamma_km": float(last["apogee_gain_km"]) - g0,
            "max_gain_with_roll_km": float(rolled["apogee_gain_km"].max()),
            "no_release_runs": int((group["status"] != tl.RELEASED).sum()),
        }
    return out


def _roll_claim(df: pd.DataFrame) -> dict | None:
    effect = _roll_effect(df)
    small = [a for a in effect if a <= SMALL_PITCH_DEG]
    large = [a for a in effect if a >= LARGE_PITCH_DEG]
    if not small or not large:
        return None
    a_small, a_large = min(small), max(large)
    s, g = effect[a_small], effect[a_large]
    helps = s["change_at_largest_gamma_km"] > 0
    hurts = g["max_gain_with_roll_km"] < g["gain_at_gamma0_km"]
    return claim(
        "fig6.roll_helps_small_pitch_hurts_large",
        "if the amplitude of in-plane pitch oscillation is small, then roll motion helps as far "
        "as apogee height increase is concerned. However, if αa is large (say 80 deg), then the "
        "addition of roll motion may actually reduce the apogee altitude.",
        {f"alpha_a_{a:g}deg": v for a, v in effect.items()},
        f"at the smallest αa (≤ {SMALL_PITCH_DEG:g}°) the gain at the largest γa exceeds the "
        f"gain at γa = 0; at the largest αa (≥ {LARGE_PITCH_DEG:g}°) every γa > 0 gives less "
        "than γa = 0",
        helps and hurts,
        f"αa = {a_small:g}°: γa = {s['largest_gamma_a_deg']:g}° changes the gain by "
        f"{s['change_at_largest_gamma_km']:+.1f} km; αa = {a_large:g}°: best gain with roll "
        f"{g['max_gain_with_roll_km']:.1f} km vs {g['gain_at_gamma0_km']:.1f} km without. "
        + "Change at the largest γa by αa: "
        + ", ".join(f"{a:g}°: {v['change_at_largest_gamma_km']:+.0f} km" for a, v in effect.items())
        + ".",
        ARTEFACT,
    )


def _fourteen_claim(df: pd.DataFrame, fig5: pd.DataFrame | None) -> dict | None:
    """The planar "14 times" rule: Eq. (29) with the largest librating delta, sqrt(3)."""
    rel = released(df)
    planar = rel[rel["gamma_a"] == 0]  # Eq. (29) and delta = sqrt(3) sin(alpha_a) are planar
    if planar.empty:
        return None
    bound = 7.0 + 4.0 * math.sqrt(3.0)
    pendulum = np.abs(planar["delta"] - tl.pendulum_release_rate(np.radians(planar["alpha_a"])))
    rule_ratio = planar["rule_7_4delta_km"] / planar["r2_km"]
    gain_ratio = planar["apogee_gain_km"] / planar["r2_km"]
    measured = {
        "seven_plus_four_sqrt3": bound,
        "max_pendulum_error_delta": float(pendulum.max()),
        "max_rule_ratio_planar": float(rule_ratio.max()),
        "max_numerical_gain_over_r2_planar": float(gain_ratio.max()),
        "max_numerical_gain_over_lmax_planar": float(
            (planar["apogee_gain_km"] / planar["system.max_length_km"]).max()
        ),
        "alpha_a_max_deg": float(planar["alpha_a"].max()),
        "max_rule_ratio_with_roll": float((rel["rule_7_4delta_km"] / rel["r2_km"]).max()),
    }
    ok = (
        abs(bound - 14.0) <= FOURTEEN_TOL
        and float(pendulum.max()) <= PENDULUM_TOL
        and float(rule_ratio.max()) <= bound + 1e-6
    )
    if fig5 is not None and len(released(fig5)):
        r5 = released(fig5)
        measured["max_rule_ratio_fig5"] = float((r5["rule_7_4delta_km"] / r5["r2_km"]).max())
        measured["max_numerical_gain_over_r2_fig5"] = float(
            (r5["apogee_gain_km"] / r5["r2_km"]).max()
        )
    return claim(
        "fig6.fourteen_times_rule",
        "For a librating tethered satellite system, this payload altitude gain from perigee to "
        "apogee can increase to 14 times the tether length",
        measured,
        f"|7 + 4√3 − 14| ≤ {FOURTEEN_TOL:g}; the planar (γa = 0) librating runs obey "
        f"δ = √3 sin αa within {PENDULUM_TOL:g} (so δ → √3 as αa → 90°) and none exceeds "
        "(7 + 4√3) r2 by the rule",
        bool(ok),
        f"7 + 4√3 = {bound:.2f}; planar runs: max |δ − √3 sin αa| = "
        f"{measured['max_pendulum_error_delta']:.2g}, the largest amplitude (αa = "
        f"{measured['alpha_a_max_deg']:g}°) gives 7 + 4δ = {measured['max_rule_ratio_planar']:.2f}"
        f"; the exact release orbit gives {measured['max_numerical_gain_over_r2_planar']:.2f} r2 "
        f"(= {measured['max_numerical_gain_over_lmax_planar']:.2f} lmax, r2 < lmax), the excess "
        "being Eq. (26)'s second-order term. With roll, δ at the vertical can exceed √3 (7 + 4δ "
        f"up to {measured['max_rule_ratio_with_roll']:.2f}) but the gain is lower: Eq. (29) is "
        "planar.",
        ARTEFACT,
    )


def claims(data: ReportData) -> list[dict]:
    df = _table(data)
    if df is None:
        return []
    out = [
        _roll_claim(df),
        _fourteen_claim(
            df, data.metrics("fig5", ["status", "rule_7_4delta_km", "r2_km", "apogee_gain_km"])
        ),
    ]
    return [c for c in out if c is not None]
