"""Global sensitivity (``+study=sensitivity``): Sobol' indices of the apogee gain, the
inclination change and the release time, with bootstrap intervals.

Not a paper artefact: no claims. Writes ``sensitivity.png/.svg`` and
``sensitivity_summary.json``; the spec (parameters, ranges, seed) comes from the table's
provenance, the indices from :func:`pipeline.studies.sensitivity.analyze`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

import tetherlift as tl

from . import style
from ._io import NOT_BUILT, ReportFiles, read_summary, save_figure, section_head, write_summary
from .data import ReportData, metrics_path, study_config

STUDY = "sensitivity"
ARTEFACT = "sensitivity.png"
SUMMARY = "sensitivity_summary.json"
OPTIONAL = True
CAPTION = (
    "Global sensitivity (not in the paper): Sobol' first-order (S1) and total (ST) indices of "
    "each output over the study's parameter ranges, with bootstrap confidence intervals "
    f"({style.words('interval')}). ST is the share of the output's variance that involves the "
    "parameter; ST - S1, its interactions."
)
LABELS = {
    "apogee_gain_km": "apogee gain",
    "inclination_change_deg": "inclination change",
    "release_time_s": "release time",
}


def summarize(data: ReportData) -> dict | None:
    if data.metrics(STUDY, ["status"]) is None:
        return None
    spec = (study_config(data.data_dir, STUDY).get("study") or {}).get("sensitivity")
    if not spec:
        return None
    from pipeline.studies.sensitivity import analyze, dominance_sentence, validate_spec

    checked = validate_spec(spec)  # the columns it reads, not the table's forty
    df = data.metrics(STUDY, ["status", "taut", *checked["parameters"], *checked["outputs"]])
    result = analyze(spec, df)
    result["released"] = int((df["status"] == tl.RELEASED).sum())
    result["slack_runs"] = int((df["taut"] == 0).sum()) if "taut" in df.columns else None
    result["sentences"] = {
        metric: dominance_sentence(LABELS.get(metric, metric), result["parameters"], entry)
        for metric, entry in result["outputs"].items()
    }
    return result


def render(data: ReportData, out: ReportFiles) -> list[Path]:
    summary = summarize(data)
    if summary is None:
        return []
    paths = [write_summary(out, SUMMARY, summary)]
    outputs = [(m, e) for m, e in summary["outputs"].items() if "ST" in e]
    if not outputs:
        return paths
    names = summary["parameters"]
    y = np.arange(len(names))
    with style.journal_style():
        fig, axes = style.new_figure(
            style.TWO_COLUMN_IN, 0.35 * len(names) + 1.2, ncols=len(outputs)
        )
        for ax, (metric, entry) in zip(axes[0], outputs, strict=True):
            for offset, key, color in ((-0.18, "S1", "C0"), (0.18, "ST", "C1")):
                ax.barh(
                    y + offset, entry[key], height=0.34, xerr=entry[f"{key}_conf"],
                    color=color, ecolor="0.3", capsize=1.5, label=key,
                )  # fmt: skip
            ax.set_yticks(y, names if ax is axes[0][0] else [""] * len(names))
            ax.invert_yaxis()
            ax.set_xlim(-0.05, 1.05)
            ax.set_xlabel("Sobol' index")
            ax.set_title(f"{LABELS.get(metric, metric)} ({entry['groups_used']} groups)")
        axes[0][0].legend(loc="lower right")
        paths += save_figure(fig, out, STUDY)
    return paths


def claims(data: ReportData) -> list[dict]:
    return []  # not a claim of the paper


def index_lines(data: ReportData, out: ReportFiles) -> list[str]:
    s = read_summary(out, SUMMARY)
    if s is None:
        return list(NOT_BUILT)
    title = "**Global sensitivity (Sobol' indices)** — guide: `docs/design-studies.md`."
    out = section_head(out, title, "Sensitivity", ARTEFACT, SUMMARY, CAPTION)
    ranges = ", ".join(f"{k} in [{lo:g}, {hi:g}]" for k, (lo, hi) in s["bounds"].items())
    out += [
        f"Data: `{metrics_path(data.data_dir, STUDY)}` — {s['runs']} runs (N = {s['n']} base "
        f"samples × (D + 2), D = {len(s['parameters'])}), {s['released']} released"
        + (f", {s['slack_runs']} with a slack tether" if s.get("slack_runs") is not None else "")
        + f"; {int(100 * s['confidence'])} % intervals from {s['bootstrap']} bootstrap "
        f"resamples. Ranges (uniform): {ranges}.",
        "",
        "| output | parameter | S1 | ± | ST | ± |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for metric, entry in s["outputs"].items():
        if "ST" not in entry:
            continue
        order = np.argsort(-np.asarray(entry["ST"]))
        for i in order:
            out.append(
                f"| {LABELS.get(metric, metric)} | {s['parameters'][i]} | {entry['S1'][i]:.3f} "
                f"| {entry['S1_conf'][i]:.3f} | {entry['ST'][i]:.3f} | {entry['ST_conf'][i]:.3f} |"
            )
    out += ["", "Reading:", ""]
    out += [f"- {sentence}" for sentence in s["sentences"].values()]
    dropped = {m: e["groups_dropped"] for m, e in s["outputs"].items() if e["groups_dropped"]}
    if dropped:
        out += [
            "",
            "Sample groups dropped (a run of the group not released): "
            + ", ".join(f"{LABELS.get(m, m)} {k}" for m, k in dropped.items())
            + ".",
        ]
    return [*out, ""]
