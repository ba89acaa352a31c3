"""Monte Carlo dispersion (``+study=dispersion``): distributions of apogee gain and inclination
change around a nominal deployment, and the probability of a valley (gain below a threshold).

Not a paper artefact: no claims. Writes ``dispersion.png/.svg`` and ``dispersion_summary.json``;
the sample size, seed, threshold and nominal values come from the table's provenance (the
resolved study config).
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np
import pandas as pd

import tetherlift as tl

from . import style
from ._io import NOT_BUILT, ReportFiles, read_summary, save_figure, section_head, write_summary
from .data import ReportData, metrics_path, released

log = logging.getLogger(__name__)

STUDY = "dispersion"
ARTEFACT = "dispersion.png"
SUMMARY = "dispersion_summary.json"
OPTIONAL = True  #: not a paper artefact: its absence is not reported as missing data
#: The looks of the mean and of the 5th/50th/95th percentiles (:data:`style.LOOKS`).
MEAN_LOOK, PERCENTILE_LOOKS = "solid", ("dashed", "dotted", "dashed")
CAPTION = (
    "Monte Carlo dispersion around a nominal deployment (not in the paper): histograms of the "
    "apogee gain and of the inclination change of the released payload orbits; mean "
    f"({style.words(MEAN_LOOK)}), 5th/50th/95th percentiles "
    f"({'/'.join(style.words(n) for n in PERCENTILE_LOOKS)}) and the valley threshold (red)."
)
DEFAULT_THRESHOLD_KM = 780.0
METRICS = {"apogee_gain_km": "apogee gain, km", "inclination_change_deg": "inclination change, deg"}
PERCENTILES = (5, 50, 95)
MAX_BINS = 50
CI_METHOD = "95 % Wilson score interval of the binomial proportion (Monte Carlo sampling error)"


def _study_config(data: ReportData) -> dict:
    """The resolved config the table was written with ({} when it has no provenance)."""
    try:
        from pipeline.store.journal import read_provenance

        return read_provenance(metrics_path(data.data_dir, STUDY)).get("study_config") or {}
    except (ImportError, OSError, KeyError, ValueError) as exc:
        log.warning("dispersion: no provenance in the metrics table (%s)", exc)
        return {}


def _stats(values: pd.Series) -> dict:
    x = values.to_numpy(dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"count": 0}
    out = {
        "count": int(x.size),
        "mean": float(x.mean()),
        "std": float(x.std(ddof=1)) if x.size > 1 else 0.0,
        "min": float(x.min()),
        "max": float(x.max()),
    }
    out.update({f"p{q}": float(np.percentile(x, q)) for q in PERCENTILES})
    return out


def wilson_interval(k: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """95 % Wilson score interval of a binomial proportion ``k / n``."""
    if n == 0:
        return math.nan, math.nan
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def summarize(data: ReportData) -> dict | None:
    """The numbers of ``dispersion_summary.json``, or ``None`` without data."""
    if data.metrics(STUDY, ["status"]) is None:
        return None
    config = _study_config(data)
    spec = (config.get("study") or {}).get("dispersion") or {}
    threshold = spec.get("valley_threshold_km", DEFAULT_THRESHOLD_KM)  # null: no threshold
    # The columns summarised, not the whole table: a million-run study's forty columns and
    # their released rows' copy would not fit a small machine.
    sampled = _dispersed_columns(spec)
    df = data.metrics(STUDY, ["status", "status_reason", *sampled, *METRICS])
    rel = released(df)
    dispersed = [c for c in sampled if c in df.columns]
    nominal = {}
    for dotted in dispersed:
        section, _, leaf = dotted.partition(".")
        value = (config.get(section) or {}).get(leaf)
        if value is not None:
            nominal[dotted] = value
    summary = {
        "study": STUDY,
        "n": spec.get("n", len(df)),
        "seed": spec.get("seed"),
        "runs": len(df),
        "released": len(rel),
        "not_released": _outcomes(df[df["status"] != tl.RELEASED]),
        "nominal": nominal,
        "inputs": {c: _stats(df[c]) for c in dispersed},
        **{m: _stats(rel[m]) for m in METRICS if m in rel.columns},
        "valley_threshold_km": threshold,
    }
    if threshold is not None and len(rel):
        below = int((rel["apogee_gain_km"] < float(threshold)).sum())
        low, high = wilson_interval(below, len(rel))
        summary.update(
            below_threshold_runs=below,
            p_below_threshold=below / len(rel),
            p_below_threshold_ci95=[low, high],
            p_below_threshold_ci95_method=CI_METHOD,
        )
    return summary


def _outcomes(df: pd.DataFrame) -> dict[str, int]:
    """``{"no_release: flipped": 3, "failed": 1}``: runs by status (and reason, if not failed)."""
    keys = [
        s if s == tl.FAILED or not r else f"{s}: {r}"
        for s, r in zip(df["status"], df["status_reason"], strict=True)
    ]
    return {k: int(v) for k, v in pd.Series(keys, dtype=object).value_counts().items()}


def _dispersed_columns(spec: dict) -> list[str]:
    try:
        from pipeline.studies.dispersion import distributions

        return sorted(distributions(spec))
    except (ImportError, ValueError):
        return []


def _histogram(ax, values: np.ndarray, stats: dict, label: str, threshold: float | None) -> int:
    """Histogram over the bulk (quartiles -/+ 3 IQR, within the data, widened to the threshold);
    returns the number of runs beyond the axis."""
    q1, q3 = np.percentile(values, [25, 75])
    lo, hi = max(values.min(), q1 - 3 * (q3 - q1)), min(values.max(), q3 + 3 * (q3 - q1))
    if threshold is not None:
        lo, hi = min(lo, threshold), max(hi, threshold)
    if not hi > lo:
        lo, hi = lo - 0.5, hi + 0.5
    pad = 0.03 * (hi - lo)
    lo, hi = lo - pad, hi + pad
    inside = values[(values >= lo) & (values <= hi)]
    edges = np.histogram_bin_edges(inside, bins="auto", range=(lo, hi))
    if len(edges) - 1 > MAX_BINS:
        edges = np.linspace(lo, hi, MAX_BINS + 1)
    ax.hist(inside, bins=edges, color=style.colors(3)[1], alpha=0.75, lw=0)
    mean = style.LOOKS[MEAN_LOOK].kw(color="k", lw=1.0, label=f"mean {stats['mean']:.4g}")
    ax.axvline(stats["mean"], **mean)
    for q, look in zip(PERCENTILES, PERCENTILE_LOOKS, strict=True):
        ax.axvline(stats[f"p{q}"], **style.LOOKS[look].kw(
            color="0.35", lw=0.8, label=f"p{q} {stats[f'p{q}']:.4g}"))  # fmt: skip
    if threshold is not None:
        ax.axvline(threshold, color="tab:red", lw=1.0, ls="-.", label=f"threshold {threshold:g}")
    ax.set_xlim(lo, hi)
    ax.set_ylim(0, 1.5 * ax.get_ylim()[1])  # room for the note and the legend
    ax.set_xlabel(label)
    ax.set_ylabel("runs")
    ax.legend(loc="upper right")
    return int(values.size - inside.size)


def render(data: ReportData, out: ReportFiles) -> list[Path]:
    summary = summarize(data)
    if summary is None:
        return []
    rel = released(data.metrics(STUDY, ["status", *METRICS]))
    paths = [write_summary(out, SUMMARY, summary, digits=10)]
    if rel.empty:
        return paths
    with style.journal_style():
        fig, axes = style.new_figure(style.TWO_COLUMN_IN, 2.6, ncols=len(METRICS))
        for ax, (metric, label) in zip(axes[0], METRICS.items(), strict=True):
            threshold = summary["valley_threshold_km"] if metric == "apogee_gain_km" else None
            values = rel[metric].to_numpy(dtype=float)
            values = values[np.isfinite(values)]
            outside = _histogram(ax, values, summary[metric], label, threshold)
            lines = [f"N = {summary['runs']}, seed {summary['seed']}"]
            if threshold is not None and "p_below_threshold" in summary:
                lo, hi = summary["p_below_threshold_ci95"]
                lines.append(
                    f"P(gain < {threshold:g} km) = {100 * summary['p_below_threshold']:.1f} %"
                )
                lines.append(f"(95 % CI {100 * lo:.1f}-{100 * hi:.1f} %, Wilson)")
            if summary["runs"] > summary["released"]:
                lines.append(f"{summary['runs'] - summary['released']} runs not released")
            if outside:
                lines.append(f"{outside} runs beyond the axis")
            style.note(ax, "\n".join(lines), loc="upper left")
        paths += save_figure(fig, out, STUDY)
    return paths


def claims(data: ReportData) -> list[dict]:
    return []  # not a claim of the paper


def index_lines(data: ReportData, out: ReportFiles) -> list[str]:
    """The ``index.md`` section: figure, summary table and the valley probability."""
    s = read_summary(out, SUMMARY)
    if s is None:
        return list(NOT_BUILT)
    out = section_head(out, None, "Dispersion", ARTEFACT, SUMMARY, CAPTION)
    out += [
        f"Data: `{metrics_path(data.data_dir, STUDY)}` — {s['runs']} runs "
        f"({s['released']} released), seed {s['seed']}.",
        "",
        "| quantity | mean | std | p5 | p50 | p95 |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for metric, label in METRICS.items():
        st = s.get(metric) or {}
        if st.get("count"):
            cells = [f"{st[k]:.4g}" for k in ("mean", "std", "p5", "p50", "p95")]
            out.append(f"| {label} | " + " | ".join(cells) + " |")
    out.append("")
    if s.get("p_below_threshold") is not None:
        lo, hi = s["p_below_threshold_ci95"]
        out += [
            f"P(apogee gain < {s['valley_threshold_km']:g} km) = "
            f"{100 * s['p_below_threshold']:.2f} % ({s['below_threshold_runs']} of "
            f"{s['released']} released runs). Its 95 % confidence interval, "
            f"{100 * lo:.2f}-{100 * hi:.2f} %, is the Wilson score interval of a binomial "
            f"proportion: the Monte Carlo sampling error of this estimate from "
            f"{s['released']} runs, not a spread of outcomes (the percentiles above are that).",
            "",
        ]
    return out
