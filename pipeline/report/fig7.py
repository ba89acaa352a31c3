"""Fig. 7: inclination change of the payload orbit vs uniform rate, for several initial rolls."""

from __future__ import annotations

from pathlib import Path

import numpy as np

import tetherlift as tl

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
#: What the figure says of its lines (:data:`pipeline.report.style.LOOKS` has no word for a
#: gap): the paper's caption above is the paper's.
KEY = (
    "A curve's line is left out between neighbouring rates whose releases happen at "
    "different vertical crossings: the inclination change jumps there."
)


#: The metrics columns Fig. 7 reads (a million-row table is read in these alone).
COLUMNS = ["status", "taut", "initial.roll_deg", "deployment.rate_mps", "inclination_change_deg",
           "release_time_s", "deployment_end_s", "orbit.perigee_radius_km",
           "orbit.eccentricity"]  # fmt: skip


def _period_s(df) -> np.ndarray:
    """The initial orbit's period (s) of each run of ``df`` (computed once per orbit)."""
    rp = df["orbit.perigee_radius_km"].to_numpy(float)
    e = df["orbit.eccentricity"].fillna(0.0).to_numpy(float)
    pairs, which = np.unique(np.stack([rp, e]), axis=1, return_inverse=True)
    n = np.array([tl.InitialOrbit(float(r), float(x)).mean_motion_rad_s for r, x in pairs.T])
    return 2 * np.pi / n[which.ravel()]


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
                breaks=style.release_moves(
                    rel["release_time_s"] - rel["deployment_end_s"], _period_s(rel)
                ),
                ms=1.6,
                color=color,
                label=rf"$\gamma_a$ = {roll:g}°",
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
            + ", ".join(f"γa = {k:g}°: {v:.3f}°" for k, v in by_roll.items())
            + f" ({len(rel)} of {len(df)} runs released).",
            ARTEFACT,
        )
    ]
