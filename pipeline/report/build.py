"""Rebuild the report from what the pipeline wrote; the CLI entry ``python -m pipeline report``."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from ..store.locks import exclusive
from . import freshness
from ._io import ReportFiles
from .claims import write_claims
from .data import ReadState, ReportData, configuration_note, metrics_path
from .index import write_index
from .sections import sections
from .studies import report_studies


class MissingStudyData(FileNotFoundError):
    """A study named explicitly has no ``metrics.parquet``."""


def build_report(
    data_dir: Path,
    reports_dir: Path,
    studies: list[str] | None = None,
    read_state: ReadState | None = None,
) -> list[Path]:
    """Rebuild the report artefacts into ``reports_dir`` from ``data_dir``; no simulation.

    Parameters
    ----------
    data_dir, reports_dir : Path
        ``DATA`` (holding ``STUDY/metrics.parquet`` and ``STUDY/runs/RUN_ID/trajectory.mcap``)
        and the output directory (created if needed).
    studies : list of str, optional
        Studies whose figures/tables to redraw (default: every study with data). Unknown
        names raise ``ValueError``; a named study without data raises
        :class:`MissingStudyData`.
    read_state : callable, optional
        ``read_state(path) -> dict`` of trajectory arrays (``t_s, alpha_rad, ...``); default
        ``pipeline.sinks.mcap.read_state_series``.

    Returns
    -------
    list of Path
        Every file written. ``claims.json`` and ``index.md`` cover all studies with data
        (claims are cheap and follow the data). A study without data under ``data_dir``
        keeps the claims and artefacts an earlier build left in ``reports_dir`` (marked as
        carried over in ``index.md``), so that a run of one study updates its own part of
        the report and leaves the rest; nothing is made up for a study never built.
        A study with data whose files an earlier build drew from another table (another
        data directory's, or an older one) or with other code is drawn again too.
        Nothing is written when no study has data.

    Raises
    ------
    StorageError
        A file could not be written (a full disk, a read-only directory): one line naming
        it. The files are staged and put in place together at the end, so the report in
        ``reports_dir`` is then the earlier one, whole (:class:`~pipeline.report._io.ReportFiles`).

    Notes
    -----
    Each claim carries ``configuration``: ``"paper"`` when the study's data were computed
    with the study's configuration as ``conf/study/`` gives it, else what differs (the
    verdict then judges other data against the paper's numbers, and the index says so).
    The build leaves ``.manifest.json`` (:mod:`pipeline.report.freshness`): what it was
    drawn from, by content, so that a command can tell whether it is up to date.
    """
    modules = sections()  # every study's section (the paper's, then each study kind's)
    data = ReportData(Path(data_dir), read_state)
    available = data.studies_with_data()
    if studies is None:
        selected = available
    else:
        unknown = [s for s in studies if s not in modules]
        if unknown:
            raise ValueError(f"unknown study {unknown[0]!r}; known: {', '.join(report_studies())}")
        missing = [s for s in studies if s not in available]
        if missing:
            raise MissingStudyData(
                f"no data for study {missing[0]!r}: {metrics_path(data_dir, missing[0])} "
                f"not found (or empty); run python -m pipeline +study={missing[0]} first"
            )
        selected = list(dict.fromkeys(studies))
    if not available:
        return []
    reports_dir = Path(reports_dir)
    # One writer at a time: two studies finishing together share the index and claims.
    with exclusive(reports_dir, f"report {reports_dir}"), ReportFiles.staging(reports_dir) as out:
        out.remove_stale_temps()
        code = freshness.code_fingerprint()
        tables = freshness.table_digests(data_dir, available)  # before anything is read
        before = freshness.read(reports_dir) or {}
        rendered = dict(before.get("rendered") or {})
        inputs = dict(before.get("inputs") or {})
        paths: list[Path] = []
        claims = []
        for study in available:  # a study's figure and claims, then the next study's
            now = freshness.drawn(tables, study, code)
            if study in selected or rendered.get(study, now) != now:
                out.stamps[study] = figure_stamp(data, study, modules[study])
                written = modules[study].render(data, out)
                # Data, but nothing to draw (no trajectories): an older figure is not of it.
                if not written:
                    _remove_artefacts(out, study)
                paths += written
                rendered[study] = now
                inputs[study] = {}
            note = configuration_note(data, study)
            claims += [{**c, "configuration": note} for c in modules[study].claims(data)]
            inputs[study] = {**inputs.get(study, {}), **data.inputs.pop(study, {})}
            data.forget()  # before the next study's columns are read
        carried = _carried_claims(reports_dir, [modules[s].ARTEFACT for s in available])
        paths.append(write_claims(out, claims + carried))
        paths.append(write_index(data, out, modules, claims + carried))
        manifest = _manifest(out, data_dir, code, tables, rendered, inputs)
        out.write_text(freshness.MANIFEST, json.dumps(manifest, indent=1, sort_keys=True))
        out.publish(last=freshness.MANIFEST)
    return paths


def figure_stamp(data: ReportData, study: str, module) -> str:
    """What a figure of ``study`` says across its top when its data are not of the study's
    committed configuration (``""`` when they are, or when that is not recorded)."""
    differences = data.configuration_differences(study)
    if not differences:
        return ""
    whose = "the committed study's" if getattr(module, "OPTIONAL", False) else "the paper's"
    keys = ", ".join(k for k, _, _ in differences[:3])
    more = f" and {len(differences) - 3} more" if len(differences) > 3 else ""
    return f"Not {whose} configuration: {keys}{more} differ (see index.md)"


def _manifest(
    out: ReportFiles,
    data_dir: Path,
    code: str,
    tables: dict[str, Any],
    rendered: dict[str, Any],
    inputs: dict[str, Any],
) -> dict[str, Any]:
    """What this build is drawn from and leaves (:mod:`pipeline.report.freshness`). The
    entries of a study without data here are kept while its files are there."""
    names = {n for n in freshness.report_files(out.dir) if out.exists(n)} | {
        n for n in out.staged() if n != freshness.MANIFEST
    }
    kept = [s for s in rendered if s in tables or any(_of(n, s) for n in names)]
    return {
        "format": freshness.FORMAT,
        "code": code,
        "data_dir": str(Path(data_dir).resolve()),
        "tables": tables,
        "rendered": {s: rendered[s] for s in kept},
        "inputs": {s: inputs[s] for s in kept if s in inputs},
        "files": {n: out.digest(n) for n in sorted(names)},
    }


def _of(name: str, study: str) -> bool:
    return name.startswith((f"{study}.", f"{study}_"))


def _remove_artefacts(out: ReportFiles, study: str) -> None:
    """A study's files in the report (``fig3.png``, ``fig3.svg``, ``fig5_extrema.csv``,
    ...: its name, then a dot or an underscore). The index would otherwise show an
    earlier build's figure as this data's."""
    for name in freshness.report_files(out.dir):
        if _of(name, study):
            out.remove(name)


def _carried_claims(reports_dir: Path, fresh_artefacts: list[str]) -> list[dict]:
    """Claims of the previous ``claims.json`` whose artefact is not rebuilt now and exists."""
    try:
        previous = json.loads((reports_dir / "claims.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return []
    return [
        c
        for c in previous
        if isinstance(c, dict)
        and c.get("artefact") not in fresh_artefacts
        and (reports_dir / str(c.get("artefact"))).is_file()
    ]


def run_report_cli(argv_studies: Sequence[str], data_dir: Path, reports_dir: Path) -> int:
    """``python -m pipeline report [STUDY ...]``: 0 on success; a named study that is unknown
    or has no data, or no study data at all, is a :class:`~pipeline.errors.ConfigError`."""
    studies = list(argv_studies) or None
    try:
        paths = build_report(Path(data_dir), Path(reports_dir), studies)
    except (ValueError, MissingStudyData) as exc:
        raise ConfigError(f"report: {exc}") from None
    if not paths:
        raise ConfigError(
            f"report: no study data under {data_dir} (run a study first, e.g. "
            "python -m pipeline +study=fig5, or give paths.data=DIR)"
        )
    print(f"report: {Path(reports_dir) / 'index.md'} ({len(paths)} files written)")
    return 0
