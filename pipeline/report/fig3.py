"""Fig. 3: pitch and roll during uniform deployment and until the release."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from . import style
from ._io import ReportFiles, save_figure
from .analysis import max_abs_in_window, value_at
from .claims import claim
from .data import ReportData, deployment_end_s, mean_motion

STUDY = "fig3"
ARTEFACT = "fig3.png"
CAPTION = (
    "Fig. 3 Typical pitch and roll variations during uniform deployment and after deployment: "
    "a) l̇t = 15 m/s, γ0 = 30 deg; b) l̇t = 25 m/s, γ0 = 60 deg."
)
ROLL_DECAY_MAX_RATIO = 0.5
#: What a no-release reason means, for the figure.
REASONS = {
    "flipped": "payload below the orbiter",
    "tumbling": "tether rotating backwards",
    "timeout": "no upward vertical crossing",
}
INSTABILITY_PITCH_DEG = 90.0
VERTICAL_SIN_TOL = 1e-6


def _runs(data: ReportData) -> list[dict]:
    df = data.metrics(STUDY)
    if df is None:
        return []
    df = df.sort_values(["deployment.rate_mps", "initial.roll_deg"], kind="stable")
    runs = []
    for _, row in df.iterrows():
        traj = data.trajectory(STUDY, row["run_id"])
        n = mean_motion(row)
        t_dep = deployment_end_s(row)
        run = {
            "row": row,
            "traj": traj,
            "n": n,
            "rate": float(row["deployment.rate_mps"]),
            "roll0": float(row["initial.roll_deg"]),
            "t_dep": t_dep,
            "t_rel": float(row["release_time_s"]),
            "status": row["status"],
            "reason": row["status_reason"],
        }
        if traj is not None:
            t, gamma, alpha = traj["t_s"], traj["gamma_rad"], traj["alpha_rad"]
            run["roll_end_deg"] = math.degrees(
                max_abs_in_window(t, gamma, t_dep - math.pi / n, t_dep)
            )
            run["max_pitch_dep_deg"] = math.degrees(max_abs_in_window(t, alpha, 0.0, t_dep))
            run["max_pitch_deg"] = math.degrees(float(np.max(np.abs(alpha))))
            if math.isfinite(run["t_rel"]):
                i = int(np.argmin(np.abs(t - run["t_rel"])))
                exact = abs(float(t[i]) - run["t_rel"]) <= 1e-3
                a_rel = float(alpha[i]) if exact else value_at(t, alpha, run["t_rel"])
                rate = traj["alpha_rate"]
                run["alpha_rel"] = a_rel
                run["alpha_rate_rel"] = float(rate[i]) if exact else value_at(t, rate, run["t_rel"])
        runs.append(run)
    return runs


def _label(run) -> str:
    return f"l̇t = {run['rate']:g} m/s, γ0 = {run['roll0']:g}°"


def _tex_label(run) -> str:
    return rf"$\dot\ell_t$ = {run['rate']:g} m/s, $\gamma_0$ = {run['roll0']:g}°"


def render(data: ReportData, out: ReportFiles) -> list[Path]:
    runs = [r for r in _runs(data) if r["traj"] is not None]
    if not runs:
        return []
    ncols = min(len(runs), 2)
    nrows = math.ceil(len(runs) / 2)
    width = style.TWO_COLUMN_IN if ncols == 2 else style.COLUMN_IN
    with style.journal_style():
        fig, axes = style.new_figure(width, 2.6 * nrows, ncols=ncols, nrows=nrows)
        for i, run in enumerate(runs):
            ax = axes.flat[i]
            traj, n = run["traj"], run["n"]
            orbits = traj["t_s"] * n / (2 * math.pi)
            ax.plot(orbits, np.degrees(traj["alpha_rad"]), color="C0", label=r"pitch $\alpha$")
            ax.plot(
                orbits, np.degrees(traj["gamma_rad"]), color="C3", ls="--", label=r"roll $\gamma$"
            )
            ax.axvline(
                run["t_dep"] * n / (2 * math.pi),
                color="0.4",
                ls=":",
                lw=0.8,
                label="end of deployment",
            )
            if run["status"] == "released":
                ax.plot(
                    run["t_rel"] * n / (2 * math.pi),
                    math.degrees(run["alpha_rel"]),
                    "k*",
                    ms=7,
                    label=r"release ($\alpha$ = 0, $\dot\alpha$ > 0)",
                )
            title = f"({chr(ord('a') + i)}) {_tex_label(run)}"
            if run["status"] != "released":  # in the title: a box in the panel hides the curves
                title += f"\nno release: {run['reason'] or run['status']}"
                title += f" ({REASONS[run['reason']]})" if run["reason"] in REASONS else ""
            ax.set_title(title)
            ax.set_xlabel("time, orbits of the initial orbit")
            ax.set_ylabel("angle, deg")
        for ax in list(axes.flat)[len(runs) :]:
            ax.set_visible(False)
        handles = {}
        for ax in axes.flat:
            for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
                handles.setdefault(lab, h)
        labels = list(handles)
        fig.legend([handles[k] for k in labels], labels, loc="outside lower center", ncol=4)
        return save_figure(fig, out, "fig3")


def _pick(runs, rate, roll):
    exact = [r for r in runs if math.isclose(r["rate"], rate) and math.isclose(r["roll0"], roll)]
    return exact[0] if exact else None


def claims(data: ReportData) -> list[dict]:
    runs = [r for r in _runs(data) if r["traj"] is not None]
    out = []
    rolled = [r for r in runs if abs(r["roll0"]) > 0]
    case = _pick(rolled, 15.0, 30.0) or (rolled[0] if rolled else None)
    if case is not None:
        ratio = case["roll_end_deg"] / abs(case["roll0"])
        out.append(
            claim(
                "fig3.roll_decay",
                "the out-of-plane libration, which is present by virtue of the initial roll "
                "disturbance, exhibits rapid decay",
                {
                    "case": _label(case),
                    "initial_roll_deg": case["roll0"],
                    "roll_amplitude_end_of_deployment_deg": case["roll_end_deg"],
                    "ratio": ratio,
                    "all_runs": {_label(r): r["roll_end_deg"] for r in rolled},
                },
                f"roll amplitude (max |γ| over the last π/n before deployment ends) "
                f"≤ {ROLL_DECAY_MAX_RATIO:g} × initial roll",
                ratio <= ROLL_DECAY_MAX_RATIO,
                f"{_label(case)}: |γ| falls from {abs(case['roll0']):.1f}° to "
                f"{case['roll_end_deg']:.2f}° at the end of deployment (ratio {ratio:.3f}).",
                ARTEFACT,
            )
        )
    rel = [r for r in runs if r["status"] == "released" and "alpha_rel" in r]
    if rel:
        sins = [abs(math.sin(r["alpha_rel"])) for r in rel]
        coss = [math.cos(r["alpha_rel"]) for r in rel]
        rates = [r["alpha_rate_rel"] for r in rel]
        ok = all(s <= VERTICAL_SIN_TOL for s in sins) and min(coss) > 0 and min(rates) > 0
        out.append(
            claim(
                "fig3.release_at_vertical",
                "see Fig. 3a, which shows the release point at α = 0, α̇ = +ve",
                {
                    "max_abs_sin_alpha": max(sins),
                    "min_cos_alpha": min(coss),
                    "min_alpha_rate_over_n": min(rates),
                    "runs": {
                        _label(r): {"sin_alpha": s, "alpha_rate": d}
                        for r, s, d in zip(rel, sins, rates, strict=True)
                    },
                },
                f"|sin α| ≤ {VERTICAL_SIN_TOL:g}, cos α > 0 and α̇ > 0 at the release sample",
                ok,
                "Trajectory at the release instant of every released Fig. 3 run: "
                + "; ".join(f"{_label(r)}: α̇/n = {d:.3f}" for r, d in zip(rel, rates, strict=True)),
                ARTEFACT,
            )
        )
    case_b = _pick(runs, 25.0, 60.0) or (max(runs, key=lambda r: r["rate"]) if runs else None)
    if case_b is not None:
        pitch = case_b["max_pitch_dep_deg"]
        out.append(
            claim(
                "fig3.fast_deployment_pitch_instability",
                "In the case considered in Fig. 3b, the linear deployment, which is quite high, "
                "leads to pitching instability.",
                {
                    "case": _label(case_b),
                    "max_abs_pitch_during_deployment_deg": pitch,
                    "max_abs_pitch_deg": case_b["max_pitch_deg"],
                    "status": case_b["status"],
                    "status_reason": case_b["reason"],
                },
                f"max |α| during deployment > {INSTABILITY_PITCH_DEG:g}° (the tether leaves "
                "the libration well)",
                pitch > INSTABILITY_PITCH_DEG,
                f"{_label(case_b)}: max |α| = {pitch:.1f}° during deployment; run status "
                f"{case_b['status']}{' (' + case_b['reason'] + ')' if case_b['reason'] else ''}.",
                ARTEFACT,
            )
        )
    return out
