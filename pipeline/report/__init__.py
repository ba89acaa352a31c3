"""The report stage: figures, Table 1, claims and an index rebuilt from the study data.

``build_report(data_dir, reports_dir, studies=None, read_state=None)`` reads
``DATA/STUDY/metrics.parquet`` (and the Fig. 3-4 trajectories) and writes ``figN.png/.svg``,
``fig5_extrema.csv``, ``table1.md/.csv``, ``claims.json`` and ``index.md`` (and, for the
Monte Carlo ``dispersion`` study, ``dispersion.png/.svg`` and ``dispersion_summary.json``);
it never runs a simulation. ``run_report_cli`` is the body of
``python -m pipeline report [STUDY ...]``.
"""

from .build import MODULES, MissingStudyData, build_report, run_report_cli
from .claims import DEVIATES, NOT_REPRODUCIBLE, REPRODUCED, VERDICTS
from .data import STUDIES

__all__ = [
    "DEVIATES",
    "MODULES",
    "NOT_REPRODUCIBLE",
    "REPRODUCED",
    "STUDIES",
    "VERDICTS",
    "MissingStudyData",
    "build_report",
    "run_report_cli",
]
