"""Optimal and robust deployment (``+study=optimize``): convergence, the best laws' rate
profiles and trajectories beside the best uniform rate of the Fig. 5 grid, and what each
design choice buys.

Not a paper artefact: no claims. Reads ``DATA/optimize/best.json`` and ``trials.parquet``
(written by :mod:`pipeline.studies.optimize`), the best runs' trajectories and, when present, the
Fig. 5 table. Writes ``optimize.png/.svg`` and ``optimize_summary.json``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

import tetherlift as tl

from ..studies.sensitivity import parameter_bounds
from . import style
from ._io import NOT_BUILT, ReportFiles, read_summary, save_figure, section_head, write_summary
from .data import ReportData, metrics_path, released, study_config

STUDY = "optimize"
ARTEFACT = "optimize.png"
SUMMARY = "optimize_summary.json"
OPTIONAL = True
#: How each objective's curves are drawn (:data:`pipeline.report.style.LOOKS`).
OBJECTIVE_LOOKS = {"nominal": "solid", "robust": "dashed"}
#: The best uniform rate of the Fig. 5 grid, in panel (b).
GRID_LOOK = "dotted"
CAPTION = (
    "Optimal and robust deployment (not in the paper): (a) the best feasible value so far of "
    "each design's objective vs trial: the nominal run's apogee gain "
    f"({style.words(OBJECTIVE_LOOKS['nominal'])}) or the robust percentile of the gains over "
    f"the dispersed samples ({style.words(OBJECTIVE_LOOKS['robust'])}); (b) the best laws' "
    "deployment speed, beside the best uniform rate of the Fig. 5 grid "
    f"({style.words(GRID_LOOK)}); (c) the pitch of their nominal runs until release."
)
OBJECTIVES = ("nominal", "robust")


def _load(data: ReportData) -> tuple[dict, pd.DataFrame] | None:
    folder = Path(data.data_dir) / STUDY
    try:
        best = json.loads(data.input(STUDY, folder / "best.json").read_text(encoding="utf-8"))
        trials = pd.read_parquet(data.input(STUDY, folder / "trials.parquet"))
    except (OSError, ValueError):
        return None
    return best, trials


FIG5_COLUMNS = [
    "status",
    "initial.roll_deg",
    "deployment.rate_mps",
    "apogee_gain_km",
    "deployment_end_s",
    "taut",
]


def fig5_best_uniform(data: ReportData, max_rate_mps: float) -> dict | None:
    """The best released, taut uniform rate of the Fig. 5 grid at zero roll, up to
    ``max_rate_mps``."""
    df = data.metrics("fig5", FIG5_COLUMNS)
    if df is None:
        return None
    rel = released(df)
    rel = rel[(rel["initial.roll_deg"] == 0) & (rel["deployment.rate_mps"] <= max_rate_mps)]
    if "taut" in rel.columns:
        rel = rel[rel["taut"] == 1.0]
    if rel.empty:
        return None
    row = rel.loc[rel["apogee_gain_km"].idxmax()]
    return {
        "rate_mps": float(row["deployment.rate_mps"]),
        "apogee_gain_km": float(row["apogee_gain_km"]),
        "deployment_end_s": float(row["deployment_end_s"]),
        "grid_step_mps": float(np.median(np.diff(np.sort(df["deployment.rate_mps"].unique())))),
    }


def _span(config: dict) -> tl.Span:
    system = tl.TetherSystem(**config["system"])
    orbit = tl.InitialOrbit(**config["orbit"])
    return tl.Span(system.initial_length_m, system.max_length_m, orbit.mean_motion_rad_s)


def _scheme(entry: dict) -> tl.DeploymentScheme:
    deployment = dict(entry["deployment"] or {})
    name = deployment.pop("scheme")
    fields = {**deployment, **{k.partition(".")[2]: v for k, v in entry["parameters"].items()}}
    return tl.make_scheme(name, **fields)


def summarize(data: ReportData) -> dict | None:
    loaded = _load(data)
    if loaded is None:
        return None
    best, trials = loaded
    designs = (study_config(data.data_dir, STUDY).get("study", {}).get("optimize", {})
               .get("designs", {}))  # fmt: skip
    max_rate = max(
        (hi for d in designs.values() if d.get("parameters")
         for _, hi in parameter_bounds(d["parameters"]).values()),
        default=math.inf,
    )  # fmt: skip
    summary = {
        "objective": best["objective"],
        "percentile": best["percentile"],
        "samples": best["samples"],
        "trial_count": best["trial_count"],
        "designs": best["designs"],
        "fig5_best_uniform": fig5_best_uniform(data, max_rate),
        "max_rate_mps": max_rate,
    }
    designs = best["designs"]

    def value(design, objective, key):
        entry = designs.get(design, {}).get(objective, {})
        if key == "nominal":
            return (entry.get("nominal") or {}).get(best["objective"])
        return (entry.get("dispersed") or {}).get("value")

    choices = {}
    if "uniform" in designs and "profile" in designs:
        u, p = value("uniform", "nominal", "nominal"), value("profile", "nominal", "nominal")
        if u is not None and p is not None:
            choices["profile_over_uniform_nominal_km"] = p - u
        u, p = value("uniform", "robust", "robust"), value("profile", "robust", "robust")
        if u is not None and p is not None:
            choices["profile_over_uniform_robust_km"] = p - u
    for design in designs:
        nominal_best_dispersed = value(design, "nominal", "robust")
        robust_best_dispersed = value(design, "robust", "robust")
        if nominal_best_dispersed is not None and robust_best_dispersed is not None:
            choices[f"{design}_robust_margin_km"] = robust_best_dispersed - nominal_best_dispersed
        nominal_of_nominal = value(design, "nominal", "nominal")
        nominal_of_robust = value(design, "robust", "nominal")
        if nominal_of_nominal is not None and nominal_of_robust is not None:
            choices[f"{design}_robustness_cost_km"] = nominal_of_nominal - nominal_of_robust
    grid = summary["fig5_best_uniform"]
    p = value("profile", "nominal", "nominal")
    if grid is not None and p is not None:
        choices["profile_over_fig5_grid_km"] = p - grid["apogee_gain_km"]
    summary["choices"] = choices
    summary["convergence"] = {
        f"{d}-{o}": _best_so_far(trials, d, o) for d in designs for o in OBJECTIVES
    }
    return summary


def _best_so_far(trials: pd.DataFrame, design: str, objective: str) -> list[float | None]:
    mine = trials[(trials["design"] == design) & (trials["objective"] == objective)]
    mine = mine[mine["state"] == "COMPLETE"].sort_values("trial")
    out, best = [], -math.inf
    for _, t in mine.iterrows():
        if t["feasible"] and not pd.isna(t["value"]):
            best = max(best, float(t["value"]))
        out.append(best if math.isfinite(best) else None)
    return out


def render(data: ReportData, out: ReportFiles) -> list[Path]:
    summary = summarize(data)
    if summary is None:
        return []
    paths = [write_summary(out, SUMMARY, summary, digits=8)]
    config = study_config(data.data_dir, STUDY)
    span = _span(config)
    looks = {o: style.LOOKS[name] for o, name in OBJECTIVE_LOOKS.items()}
    colors = {"uniform": "C0", "profile": "C3"}
    p = summary["percentile"]
    objective_text = {"nominal": "nominal gain", "robust": f"robust: p{p:g} of the gains"}
    with style.journal_style():
        fig, axes = style.new_figure(style.TWO_COLUMN_IN, 2.6, ncols=3)
        ax, bx, cx = axes[0]
        for key, curve in summary["convergence"].items():
            design, _, objective = key.rpartition("-")
            y = np.array([np.nan if v is None else v for v in curve], dtype=float)
            if y.size:
                ax.plot(np.arange(1, y.size + 1), y, **looks[objective].kw(
                        color=colors.get(design, "k"),
                        label=f"{design}, {objective_text[objective]}"))  # fmt: skip
        ax.set_xlabel("trial")
        ax.set_ylabel("best objective so far, km")
        ax.set_title("(a) convergence")
        ax.legend(loc="lower right", fontsize=5)
        grid = summary["fig5_best_uniform"]
        for design, entries in summary["designs"].items():
            for objective, entry in entries.items():
                if "parameters" not in entry:
                    continue
                scheme = _scheme(entry)
                t = np.linspace(0.0, scheme.duration_s(span), 400)
                bx.plot(t / 3600, scheme.speed_mps(t, span), **looks[objective].kw(
                        color=colors.get(design, "k"), label=f"{design}, {objective}"))  # fmt: skip
                traj = data.trajectory(STUDY, entry["nominal_run_id"])
                if traj is not None:
                    cx.plot(traj["t_s"] / 3600, np.degrees(traj["alpha_rad"]),
                            **looks[objective].kw(color=colors.get(design, "k"), lw=0.8,
                                                  label=f"{design}, {objective}"))  # fmt: skip
        if grid is not None:
            duration = grid["deployment_end_s"]
            bx.plot([0, duration / 3600], [grid["rate_mps"]] * 2, **style.LOOKS[GRID_LOOK].kw(
                    color="k", label=f"Fig. 5 grid best, {grid['rate_mps']:g} m/s"))  # fmt: skip
        bx.set_xlabel("time since deployment began, h")
        bx.set_ylabel(r"deployment speed $\dot\ell_t$, m/s")
        bx.set_title("(b) the best laws")
        bx.legend(loc="lower left", fontsize=5)
        cx.set_xlabel("time, h")
        cx.set_ylabel(r"pitch $\alpha$, deg")
        cx.set_title("(c) nominal runs until release")
        if cx.get_lines():
            cx.legend(loc="upper center", fontsize=5)
        paths += save_figure(fig, out, STUDY)
    return paths


def claims(data: ReportData) -> list[dict]:
    return []  # not a claim of the paper


def _fmt(value, digits: int = 1) -> str:
    return "—" if value is None else f"{value:.{digits}f}"


def index_lines(data: ReportData, out: ReportFiles) -> list[str]:
    s = read_summary(out, SUMMARY)
    if s is None:
        return list(NOT_BUILT)
    p = s["percentile"]
    title = "**Optimal and robust deployment (Optuna)** — guide: `docs/design-studies.md`."
    out = section_head(out, title, "Optimize", ARTEFACT, SUMMARY, CAPTION)
    out += [
        f"Data: `{metrics_path(data.data_dir, STUDY)}`, `best.json`, `trials.parquet` — "
        f"{s['trial_count']} trials. Robust objective: the p{p:g} of the apogee gain over "
        f"{s['samples']} dispersed samples, a sample not released or slack counting as lost.",
        "",
        f"| design | objective | parameters, m/s | deployment, s | nominal gain, km "
        f"| p{p:g} dispersed, km | lost samples | trials (feasible) |",
        "|---|---|---|---:|---:|---:|---:|---:|",
    ]
    for design, entries in s["designs"].items():
        for objective, e in entries.items():
            if "parameters" not in e:
                out.append(f"| {design} | {objective} | no feasible trial | | | | | "
                           f"{e.get('trials', 0)} (0) |")  # fmt: skip
                continue
            params = ", ".join(f"{v:.2f}" for v in e["parameters"].values())
            nominal, dispersed = e["nominal"], e["dispersed"]
            out.append(
                f"| {design} | {objective} | {params} | {_fmt(nominal['deployment_end_s'], 0)} "
                f"| {_fmt(nominal[s['objective']])} | {_fmt(dispersed['value'])} "
                f"| {dispersed['lost']}/{dispersed['samples']} "
                f"| {e['trials']} ({e['feasible_trials']}) |"
            )
    grid = s.get("fig5_best_uniform")
    if grid is not None:
        out += [
            "",
            f"Best uniform rate of the Fig. 5 grid (γ0 = 0, step {grid['grid_step_mps']:g} m/s, "
            f"up to {s['max_rate_mps']:g} m/s, taut): {grid['rate_mps']:g} m/s, "
            f"{grid['apogee_gain_km']:.1f} km.",
        ]
    c = s["choices"]
    out += ["", "What each design choice buys:", ""]
    if "profile_over_uniform_nominal_km" in c:
        out.append(f"- the four-knot profile over the uniform rate, nominal: "
                   f"{c['profile_over_uniform_nominal_km']:+.1f} km"
                   + (f" ({c['profile_over_fig5_grid_km']:+.1f} km over the Fig. 5 grid's best)"
                      if "profile_over_fig5_grid_km" in c else "") + ";")  # fmt: skip
    if "profile_over_uniform_robust_km" in c:
        out.append(f"- the profile over the uniform rate, robust (p{p:g}): "
                   f"{c['profile_over_uniform_robust_km']:+.1f} km;")  # fmt: skip
    for design, entries in s["designs"].items():
        nominal, robust = entries.get("nominal", {}), entries.get("robust", {})
        if "dispersed" not in nominal or "dispersed" not in robust:
            continue
        nd, rd = nominal["dispersed"], robust["dispersed"]
        if nominal["parameters"] == robust["parameters"]:
            value, lost = _fmt(rd["value"]), f"{rd['lost']}/{rd['samples']}"
            out.append(
                f"- {design}: the nominal optimum is also the robust one "
                f"(p{p:g} {value} km, {lost} samples lost);"
            )
            continue
        if nd["value"] is None:
            before = (f"the nominal optimum loses {nd['lost']} of {nd['samples']} dispersed "
                      f"samples (slack or not released: no p{p:g})")  # fmt: skip
        else:
            before = (f"the nominal optimum's dispersed p{p:g} is {nd['value']:.1f} km "
                      f"({nd['lost']}/{nd['samples']} lost)")  # fmt: skip
        out.append(
            f"- {design}: {before}; the robust optimum's is {_fmt(rd['value'])} km "
            f"({rd['lost']}/{rd['samples']} lost)"
            + (f", a margin of {c[f'{design}_robust_margin_km']:+.1f} km"
               if f"{design}_robust_margin_km" in c else "")
            + f", at a nominal cost of {c.get(f'{design}_robustness_cost_km', math.nan):.1f} km;"
        )  # fmt: skip
    return [*out, ""]
