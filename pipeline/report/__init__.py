"""The report stage: figures, Table 1, claims and an index rebuilt from the study data.

``build_report(data_dir, reports_dir, studies=None, read_state=None)`` reads
``DATA/STUDY/metrics.parquet`` (and the Fig. 3-4 trajectories) and writes ``figN.png/.svg``,
``fig5_extrema.csv``, ``table1.md/.csv``, ``claims.json`` and ``index.md`` (and, for the
Monte Carlo ``dispersion`` study, ``dispersion.png/.svg`` and ``dispersion_summary.json``);
it never runs a simulation. ``run_report_cli`` is the body of
``python -m pipeline report [STUDY ...]``. A build's files are staged and put in place
together (:mod:`pipeline.report._io`), last ``.manifest.json``: what the report was drawn
from, by content, which :func:`pipeline.report.freshness.is_current` checks.
"""

from importlib import import_module
from typing import Any

from .claims import DEVIATES, NOT_REPRODUCIBLE, REPRODUCED, VERDICTS
from .studies import STUDIES, report_studies

# The figure modules load matplotlib: imported when a report is built, not when a study
# only asks whether its report is up to date.
_BUILD = ("MissingStudyData", "build_report", "run_report_cli")


def __getattr__(name: str) -> Any:
    if name in _BUILD:
        return getattr(import_module(".build", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "DEVIATES",
    "NOT_REPRODUCIBLE",
    "REPRODUCED",
    "STUDIES",
    "VERDICTS",
    "MissingStudyData",
    "build_report",
    "report_studies",
    "run_report_cli",
]
