"""``index.md``: every artefact with the paper's caption, its claims, evidence and verdicts."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

from ._io import atomic_write_text
from .claims import VERDICTS
from .data import ReportData, metrics_path

_FIGURE_NAMES = {
    "fig3": "Fig. 3",
    "fig4": "Fig. 4",
    "fig5": "Fig. 5",
    "fig6": "Fig. 6",
    "fig7": "Fig. 7",
    "table1": "Table 1",
    "dispersion": "Dispersion (Monte Carlo)",
}


def _flatten(value, prefix: str = "") -> list[str]:
    if isinstance(value, dict):
        out = []
        for k, v in value.items():
            out += _flatten(v, f"{prefix}{k}.")
        return out
    return [f"{prefix.rstrip('.')} = {value}"]


def _measured_summary(measured, limit: int = 240) -> str:
    text = "; ".join(_flatten(measured))
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def index_markdown(data: ReportData, reports_dir: Path, modules: dict, claims: list[dict]) -> str:
    reports_dir = Path(reports_dir)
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
        df = data.metrics(study)
        status = ", ".join(f"{n} {s}" for s, n in df["status"].value_counts().items())
        if hasattr(module, "index_lines"):  # a study with its own section (no paper claims)
            out += module.index_lines(data, reports_dir)
            continue
        if study == "table1":
            md = reports_dir / "table1.md"
            if md.is_file():
                body = md.read_text(encoding="utf-8").split("\n", 2)
                out += [
                    body[2] if len(body) > 2 else "",
                    "",
                    "Files: [table1.md](table1.md), [table1.csv](table1.csv).",
                    "",
                ]
            else:
                out += ["*Not built in this directory yet.*", ""]
        else:
            png = reports_dir / f"{study}.png"
            if png.is_file():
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
            f"Data: `{metrics_path(data.data_dir, study)}` — {len(df)} runs ({status}).",
            "",
        ]
        if study == "fig5" and (reports_dir / "fig5_extrema.csv").is_file():
            out += [
                "Extrema of the gain curves (parabola through 3 points):",
                "",
                "| γ0, deg | kind | rate, m/s | gain, km | nearest k | √3nlmax/(πk), m/s "
                "| diff, m/s |",
                "|---:|---|---:|---:|---:|---:|---:|",
            ]
            lines = (reports_dir / "fig5_extrema.csv").read_text().strip().splitlines()[1:]
            out += ["| " + " | ".join(line.split(",")) + " |" for line in lines]
            out += [""]
        mine = [c for c in claims if c["artefact"] == module.ARTEFACT]
        if not mine:
            out += ["No claims could be evaluated from this study's data.", ""]
            continue
        out += _claims_table(mine)
    return "\n".join(out)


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
                    _measured_summary(c["measured"]),
                    c["tolerance"],
                    c["evidence"],
                )
            )
            + " |"
        )
    out.append("")
    return out


def write_index(data: ReportData, reports_dir: Path, modules: dict, claims: list[dict]) -> Path:
    text = index_markdown(data, reports_dir, modules, claims)
    return atomic_write_text(Path(reports_dir) / "index.md", text)
