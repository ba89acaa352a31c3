"""``index.md``: every artefact with the paper's caption, its claims, evidence and verdicts."""

from __future__ import annotations

import re
from collections import Counter
from pathlib import Path

from ._io import ReportFiles
from .claims import VERDICTS
from .data import PAPER_CONFIGURATION, ReportData, configuration_note, metrics_path

_FIGURE_NAMES = {
    "fig3": "Fig. 3",
    "fig4": "Fig. 4",
    "fig5": "Fig. 5",
    "fig6": "Fig. 6",
    "fig7": "Fig. 7",
    "table1": "Table 1",
    "dispersion": "Dispersion (Monte Carlo)",
    "sensitivity": "Sensitivity (Sobol' indices)",
    "optimize": "Optimal deployment (Optuna)",
    "elliptic": "Elliptic orbits: where to start deploying",
    "fidelity": "Fidelity: an elastic tether as a second opinion",
}


#: Units named by a key's suffix, for the index's readable summary of measured values.
_UNITS = {"_km": " km", "_deg": "°", "_mps": " m/s", "_s": " s"}
#: Below this magnitude a measured value that should be zero is zero to round-off.
ROUND_OFF = 1e-12


_LABELS = ((re.compile(r"^roll (-?[\d.]+)deg$"), r"γ0 = \1°"),
           (re.compile(r"^alpha a (-?[\d.]+)deg$"), r"αa = \1°"))  # fmt: skip


def _label(key: str) -> tuple[str, str]:
    """``"max_abs_inclination_change_deg"`` -> ``("max abs inclination change", "°")``."""
    unit = ""
    for suffix, name in _UNITS.items():
        if key.endswith(suffix) and not re.search(r"_-?[\d.]+deg$", key):
            key, unit = key[: -len(suffix)], name
            break
    label = key.replace("_", " ")
    for pattern, replacement in _LABELS:
        label = pattern.sub(replacement, label)
    return label, unit


def format_value(value, unit: str = "") -> str:
    """A measured number as a reader takes it in: 4 significant digits (one decimal from
    1,000 up, thousands separated), and a value at round-off level as 0."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return {True: "yes", False: "no", None: "–"}.get(value, value)
    if not isinstance(value, int | float):
        return str(value)
    if isinstance(value, float) and abs(value) < ROUND_OFF:
        return f"0{unit} to round-off" if value else f"0{unit}"
    if isinstance(value, int):
        return f"{value:,}{unit}"
    if abs(value) >= 1000:
        return f"{value:,.1f}{unit}"
    return f"{value:.4g}{unit}"


def _leaves(measured, prefix: str = ""):
    """``(label, text, nested)`` of the measured values, depth first."""
    if not isinstance(measured, dict):
        yield prefix.rstrip(": ") or "value", format_value(measured), bool(prefix)
        return
    for key, value in measured.items():
        label, unit = _label(str(key))
        if isinstance(value, dict):
            yield from _leaves(value, f"{prefix}{label}: ")
        elif isinstance(value, list) and any(isinstance(v, dict | list) for v in value):
            yield f"{prefix}{label}", f"{len(value)} entries", bool(prefix)
        elif isinstance(value, list):
            shown = ", ".join(format_value(v, unit) for v in value) or "none"
            yield f"{prefix}{label}", shown, bool(prefix)
        else:
            yield f"{prefix}{label}", format_value(value, unit), bool(prefix)


def measured_summary(measured, limit: int = 4) -> str:
    """A readable summary of a claim's measured values: its top-level values (or, when it has
    none, the first nested ones); the full values are in claims.json."""
    leaves = list(_leaves(measured))
    top = [leaf for leaf in leaves if not leaf[2]]
    shown = (top or leaves)[:limit]
    text = "; ".join(f"{label}: {value}" for label, value, _ in shown)
    if len(leaves) > len(shown):
        text += f"; {len(leaves) - len(shown)} more in claims.json"
    return text


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def index_markdown(data: ReportData, files: ReportFiles, modules: dict, claims: list[dict]) -> str:
    """The index's text, from the report's files as this build leaves them (``files``)."""
    available = data.studies_with_data()
    counts = Counter(c["verdict"] for c in claims)
    out = [
        "# tetherlift: reproduction report",
        "",
        "Paper: *Effects of Deployment Rates and Librations on Tethered Payload Raising*. "
        "Everything below is rebuilt from the pipeline's Parquet metrics (and the stored "
        "trajectories for Figs. 3-4) without re-running any simulation; verdicts are computed "
        "from the data (see `claims.json` for the measured values and tolerances).",
        "",
        "Verdicts: "
        + ", ".join(f"{counts.get(v, 0)} {v}" for v in VERDICTS)
        + f" ({len(claims)} claims).",
        "",
    ]
    carried = {c["artefact"] for c in claims} - {modules[s].ARTEFACT for s in available}
    shown = [s for s in modules if s in available or modules[s].ARTEFACT in carried]
    missing = [s for s in modules if s not in shown and not getattr(modules[s], "OPTIONAL", 0)]
    if missing:
        out += [f"No data (artefacts and claims omitted): {', '.join(missing)}.", ""]
    if data.trajectory_problems:
        out += ["Trajectory problems: " + "; ".join(data.trajectory_problems) + ".", ""]
    differing = [s for s in available if configuration_note(data, s).startswith("differs")]
    if differing:
        out += [
            f"**Not the paper's configuration: {', '.join(differing)}.** These studies' data "
            "were computed with other settings than their files in `conf/study/` give (each "
            "section says which); their verdicts compare those data with the paper's numbers "
            "and are not a reproduction of the paper.",
            "",
        ]
    for study in shown:
        module = modules[study]
        out += [f"## {_FIGURE_NAMES.get(study, study)}", ""]
        if study not in available:  # kept from an earlier build: no data here to describe
            out += [
                f"![{_FIGURE_NAMES[study]}]({module.ARTEFACT})" if study != "table1" else "",
                "",
                f"*Carried over from an earlier build: no data for this study under "
                f"`{data.data_dir}`. Rebuild it with `python -m pipeline +study={study}`.*",
                "",
                f"*Paper's caption:* {module.CAPTION}",
                "",
            ]
            out += _claims_table([c for c in claims if c["artefact"] == module.ARTEFACT])
            continue
        df = data.metrics(study, ["status"])
        status = ", ".join(f"{n} {s}" for s, n in df["status"].value_counts().items())
        if hasattr(module, "index_lines"):  # a study with its own section (no paper claims)
            out += module.index_lines(data, files)
            out += [_configuration_line(data, study, module), ""]
            mine = [c for c in claims if c["artefact"] == module.ARTEFACT]
            if mine:  # a design study's claims: the paper's, judged under other assumptions
                out += _claims_table(mine)
            continue
        if study == "table1":
            md = files.read_text("table1.md")
            if md is not None:
                body = md.split("\n", 2)
                out += [
                    body[2] if len(body) > 2 else "",
                    "",
                    "Files: [table1.md](table1.md), [table1.csv](table1.csv).",
                    "",
                ]
            else:
                out += ["*Not built in this directory yet.*", ""]
        else:
            if files.exists(f"{study}.png"):
                out += [
                    f"![{_FIGURE_NAMES[study]}]({study}.png)",
                    "",
                    f"Files: [{study}.png]({study}.png), [{study}.svg]({study}.svg)"
                    + (", [fig5_extrema.csv](fig5_extrema.csv)" if study == "fig5" else "")
                    + ".",
                    "",
                ]
            else:
                out += ["*Not built (no plottable data, e.g. no trajectories).*", ""]
        out += [
            f"*Paper's caption:* {module.CAPTION}",
            "",
            *([f"*Drawn here:* {module.KEY}", ""] if getattr(module, "KEY", None) else []),
            f"Data: `{metrics_path(data.data_dir, study)}` — {len(df)} runs ({status}).",
            "",
            _configuration_line(data, study, module),
            "",
        ]
        extrema = files.read_text("fig5_extrema.csv") if study == "fig5" else None
        if extrema is not None:
            out += _fig5_extrema_lines(extrema, modules["fig5"])
        mine = [c for c in claims if c["artefact"] == module.ARTEFACT]
        if not mine:
            out += ["No claims could be evaluated from this study's data.", ""]
            continue
        out += _claims_table(mine)
    return "\n".join(out)


def _configuration_line(data: ReportData, study: str, module) -> str:
    note = configuration_note(data, study)
    whose = "the committed study's" if getattr(module, "OPTIONAL", False) else "the paper's"
    if note == PAPER_CONFIGURATION:
        return f"Configuration: {whose} (`+study={study}` as `conf/study/{study}.yaml` gives it)."
    if note.startswith("differs"):
        return (
            f"**Configuration: not the paper's.** It {note}. The verdicts below judge these "
            "data against the paper's numbers, which belong to the paper's configuration."
        )
    return "Configuration: not recorded with the data, so not checked against the paper's."


def _fig5_extrema_lines(text: str, fig5) -> list[str]:
    """The rows of the extrema table (``fig5_extrema.csv``'s text) the claim checks; the
    others (k = 1, 2 and beyond 8, the curves of γ0 ≠ 0) are context, in the CSV."""
    import io

    import pandas as pd

    table = pd.read_csv(io.StringIO(text))
    k_lo, k_hi = min(fig5.EXTREMUM_K), max(fig5.EXTREMUM_K)
    claimed = table[table["in_claim"].astype(bool)] if "in_claim" in table.columns else table[:0]
    out = [
        "Extrema of the gain curves (vertex of the parabola through the extremal sample and "
        f"its neighbours): all {len(table)} are in [fig5_extrema.csv](fig5_extrema.csv); the "
        f"claim checks those of k = {k_lo}–{k_hi} on the γ0 = 0 curve, below. For k = 1 and 2 "
        "the libration is strongly nonlinear and the formula, from the linearised pitch "
        "equation, is not expected to hold; the other rows, including those of γ0 ≠ 0, are "
        "context.",
        "",
        "| γ0, deg | kind | rate, m/s | gain, km | nearest k | √3nlmax/(πk), m/s | diff, m/s |",
        "|---:|---|---:|---:|---:|---:|---:|",
    ]
    for _, r in claimed.iterrows():
        cells = [
            f"{r['roll_deg']:g}",
            r["kind"],
            f"{r['rate_mps']:.3f}",
            f"{r['apogee_gain_km']:.1f}",
            f"{int(r['nearest_k'])}",
            f"{r['predicted_rate_mps']:.3f}",
            f"{r['difference_mps']:+.3f}",
        ]
        out.append("| " + " | ".join(cells) + " |")
    return [*out, ""]


def _claims_table(mine: list[dict]) -> list[str]:
    out = ["| claim | verdict | measured | tolerance | evidence |", "|---|---|---|---|---|"]
    for c in mine:
        out.append(
            "| "
            + " | ".join(
                _cell(x)
                for x in (
                    f"**{c['id']}**: “{c['statement']}”",
                    f"**{c['verdict']}**",
                    measured_summary(c["measured"]),
                    c["tolerance"],
                    c["evidence"],
                )
            )
            + " |"
        )
    out.append("")
    return out


def write_index(data: ReportData, files: ReportFiles, modules: dict, claims: list[dict]) -> Path:
    return files.write_text("index.md", index_markdown(data, files, modules, claims))
