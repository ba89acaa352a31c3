"""Fig. 7: inclination change of the payload orbit vs uniform rate, for several initial rolls."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import style
from ._io import ReportFiles, save_figure
from .claims import claim
from .data import ReportData, released

STUDY = "fig7"
ARTEFACT = "fig7.png"
CAPTION = (
    "Fig. 7 Typical changes in the inclination of the orbital plane as influenced by γa "
    "(uniform deployment)."
)
SMALL_INCLINATION_DEG = 1.0


#: The metrics columns Fig. 7 reads (a million-row table is read in these alone).
COLUMNS = ["status", "taut", "initial.roll_deg", "deployment.rate_mps", "inclination_change_deg"]


def render(data: ReportData, out: ReportFiles) -> list[Path]:
    df = data.metrics(STUDY, COLUMNS)
    if df is None:
        return []
    groups = list(df.groupby("initial.roll_deg", sort=True))
    with style.journal_style():
        fig, axes = style.new_figure(style.COLUMN_IN, 2.6)
        ax, strip = axes[0, 0], None
        if (df["status"] != "released").any():
            ax, strip = style.no_release_strip(fig, ax)
        for i, ((roll, group), color) in enumerate(
            zip(groups, style.colors(len(groups)), strict=True)
        ):
            group = group.sort_values("deployment.rate_mps", kind="stable")
            rel = released(group)
            style.curve(
                ax,
                rel["deployment.rate_mps"],
                rel["inclination_change_deg"],
                "o-",
                ms=2.5,
                color=color,
                label=rf"$\gamma_0$ = {roll:g}°",
            )
            if strip is not None:
                style.mark_no_release(
                    strip, group, "deployment.rate_mps", color, y=style.strip_row(i, groups)
                )
        style.mark_slack(ax, df, "deployment.rate_mps", "inclination_change_deg")
        (strip or ax).set_xlabel(r"uniform deployment rate $\dot\ell_t$, m/s")
        ax.set_ylabel(r"inclination change $i_2$, deg")
        ax.legend(loc="upper left")
        return save_figure(fig, out, "fig7")


def claims(data: ReportData) -> list[dict]:
    df = data.metrics(STUDY, COLUMNS)
    if df is None:
        return []
    rel = released(df)
    if rel.empty:
        return []
    by_roll = rel.groupby("initial.roll_deg")["inclination_change_deg"].agg(
        lambda s: float(np.max(np.abs(s)))
    )
    worst = float(by_roll.max())
    return [
        claim(
            "fig7.inclination_change_small",
            "The changes in orientation of the payload orbit after release are found to be "
            "rather small, however.",
            {
                "max_abs_inclination_change_deg": worst,
                "by_initial_roll_deg": {f"{k:g}": v for k, v in by_roll.items()},
                "released_runs": len(rel),
                "runs": len(df),
            },
            f"max |i2| < {SMALL_INCLINATION_DEG:g}° over all released runs",
            worst < SMALL_INCLINATION_DEG,
            "Max |i2| by initial roll: "
            + ", ".join(f"γ0 = {k:g}°: {v:.3f}°" for k, v in by_roll.items())
            + f" ({len(rel)} of {len(df)} runs released).",
            ARTEFACT,
        )
    ]
