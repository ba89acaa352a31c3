"""Fig. 4: pitch drift during exponential deployment, and the onset at c/n = 0.75."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

import tetherlift as tl

from . import style
from ._io import ReportFiles, save_figure
from .analysis import drift_rate
from .claims import claim
from .data import ReportData, c_over_n, deployment_end_s, mean_motion

STUDY = "fig4"
ARTEFACT = "fig4.png"
CAPTION = (
    "Fig. 4 Typical plot showing continual pitching drift during exponential deployment "
    "with large l̇t/lt."
)
#: A run "drifts" when its mean pitch rate over the second half of deployment exceeds this (n).
DRIFT_RATE_THRESHOLD = 0.05


def measure(data: ReportData) -> list[dict]:
    df = data.metrics(STUDY)
    if df is None:
        return []
    df = df[df["deployment.scheme"] == "exponential"]
    runs = []
    for _, row in df.iterrows():
        traj = data.trajectory(STUDY, row["run_id"])
        if traj is None:
            continue
        n, t_dep = mean_motion(row), deployment_end_s(row)
        dep = traj["t_s"] <= t_dep
        runs.append(
            {
                "c_over_n": c_over_n(row),
                "n": n,
                "t_dep": t_dep,
                "traj": traj,
                "dep": dep,
                "drift_rate": drift_rate(traj["t_s"], traj["alpha_rad"], t_dep, n),
                "min_pitch_deg": math.degrees(float(np.min(traj["alpha_rad"][dep]))),
                "status": row["status"],
                "reason": row["status_reason"],
            }
        )
    return sorted(runs, key=lambda r: r["c_over_n"])


def render(data: ReportData, out: ReportFiles) -> list[Path]:
    runs = measure(data)
    if not runs:
        return []
    threshold = tl.exponential_drift_threshold()
    with style.journal_style():
        fig, axes = style.new_figure(style.TWO_COLUMN_IN, 2.8, ncols=2)
        ax, bx = axes[0]
        for run, color in zip(runs, style.colors(len(runs)), strict=True):
            traj, dep = run["traj"], run["dep"]
            ls = "-" if run["c_over_n"] > threshold else "--"
            ax.plot(
                traj["t_s"][dep] * run["n"] / (2 * math.pi),
                np.degrees(traj["alpha_rad"][dep]),
                color=color,
                ls=ls,
                label=f"c/n = {run['c_over_n']:.3g}",
            )
        ax.set_xlabel("time, orbits (deployment only)")
        ax.set_ylabel(r"pitch $\alpha$, deg")
        ax.set_title("(a) pitch during exponential deployment")
        ax.legend(ncol=2, loc="lower left")
        x = np.array([r["c_over_n"] for r in runs])
        y = np.array([r["drift_rate"] for r in runs])
        drifting = y > DRIFT_RATE_THRESHOLD
        bx.plot(x, y, color="0.6", lw=0.6, label="each run")
        bx.plot(x[drifting], y[drifting], "o", color="C3", label="drifts")
        bx.plot(x[~drifting], y[~drifting], "o", mfc="white", color="C0", label="steady pitch")
        bx.axvline(threshold, color="k", ls="--", lw=0.8, label=f"c/n = {threshold:g}")
        bx.axhline(DRIFT_RATE_THRESHOLD, color="0.5", ls=":", lw=0.8, label="drift criterion")
        bx.set_xlabel("c/n")
        bx.set_ylabel(r"$|\Delta\alpha| / (n\,\Delta t)$, 2nd half of deployment")
        bx.set_title("(b) pitch drift rate vs c/n")
        bx.legend(loc="upper left")
        return save_figure(fig, out, "fig4")


def claims(data: ReportData) -> list[dict]:
    runs = measure(data)
    if not runs:
        return []
    threshold = tl.exponential_drift_threshold()
    for r in runs:
        r["drifts"] = r["drift_rate"] > DRIFT_RATE_THRESHOLD
    below = [r for r in runs if r["c_over_n"] < threshold]
    above = [r for r in runs if r["c_over_n"] > threshold]
    if not below or not above:
        return []  # the c/n grid does not straddle the threshold: nothing to test
    wrong = [r["c_over_n"] for r in below if r["drifts"]]
    wrong += [r["c_over_n"] for r in above if not r["drifts"]]
    steady = [r for r in runs if not r["drifts"]]
    drifting = [r for r in runs if r["drifts"]]
    steady_max = max((r["c_over_n"] for r in steady), default=math.nan)
    drift_min = min((r["c_over_n"] for r in drifting), default=math.nan)
    steady_rate = max((r["drift_rate"] for r in steady), default=math.nan)
    drift_rate_min = min((r["drift_rate"] for r in drifting), default=math.nan)
    return [
        claim(
            "fig4.exponential_drift_onset",
            "during exponential deployment shown in Fig. 4, the magnitude of pitch angle α "
            "increases monotonically with time. This may be attributed to the fact that, if "
            "l̇t/n lt > 0.75, exponential deployment is unstable.",
            {
                "runs": [
                    {
                        "c_over_n": r["c_over_n"],
                        "drift_rate": r["drift_rate"],
                        "drifts": r["drifts"],
                        "min_pitch_deg": r["min_pitch_deg"],
                    }
                    for r in runs
                ],
                "largest_steady_c_over_n": steady_max,
                "smallest_drifting_c_over_n": drift_min,
                "misclassified_c_over_n": wrong,
            },
            f"every run with c/n < {threshold:g} keeps a steady pitch and every run with "
            f"c/n > {threshold:g} drifts (mean |α̇| over the 2nd half of deployment "
            f"> {DRIFT_RATE_THRESHOLD:g} n), i.e. the onset is bracketed around {threshold:g}",
            not wrong,
            f"Largest steady c/n {steady_max:.4g} (drift rate ≤ {steady_rate:.3g} n), smallest "
            f"drifting c/n {drift_min:.4g} (≥ {drift_rate_min:.3g} n)"
            + (f"; misclassified c/n: {', '.join(f'{c:.4g}' for c in wrong)}." if wrong else "."),
            ARTEFACT,
        )
    ]
