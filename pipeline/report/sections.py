"""A study's section of the report: what it draws, what it claims.

A section is a module (or any object) with ``ARTEFACT`` (its main file, named after its
study: ``fig5.png``), ``render(data, out)`` (writes its files, returns their paths) and
``claims(data)`` (its claims, a dict each); optionally ``OPTIONAL`` (its absence is not
missing data), ``CAPTION``, ``SUMMARY`` and ``index_lines(data, out)`` (its own lines in
``index.md``). The paper's figures and tables have theirs here; a study kind names its own
(:attr:`pipeline.studies.StudyKind.report_section`), loaded by name: the kinds never import
the report.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any, Protocol

from .studies import report_studies


class ReportSection(Protocol):
    ARTEFACT: str

    def render(self, data: Any, out: Any) -> list[Path]:
        """Draw the section's files from ``data`` (a ``ReportData``) into ``out``."""
        ...

    def claims(self, data: Any) -> list[dict]:
        """The section's claims (each with its ``artefact``)."""
        ...


#: The paper's studies whose sections are the report's own (the kinds name theirs).
PAPER_SECTIONS = {
    "fig3": "pipeline.report.fig3",
    "fig4": "pipeline.report.fig4",
    "fig5": "pipeline.report.fig5",
    "fig6": "pipeline.report.fig6",
    "fig7": "pipeline.report.fig7",
    "table1": "pipeline.report.table1",
    "elliptic": "pipeline.report.elliptic",
    "fidelity": "pipeline.report.fidelity",
}


def load(target: str) -> ReportSection:
    """``"module"`` or ``"module:attribute"``: the section it names."""
    module, _, attribute = target.partition(":")
    loaded = importlib.import_module(module)
    return getattr(loaded, attribute) if attribute else loaded


def section_target(study: str) -> str | None:
    """Where the section of ``study`` is: the report's own, or its study kind's."""
    from ..studies import STUDY_KINDS

    if study in PAPER_SECTIONS:
        return PAPER_SECTIONS[study]
    kind = STUDY_KINDS.get(study)
    return getattr(kind, "report_section", None) if kind is not None else None


def sections() -> dict[str, ReportSection]:
    """Every study's section, in report order."""
    out = {}
    for study in report_studies():
        section = load(section_target(study))
        # A study's files are its name, then a dot or an underscore (freshness.report_files).
        if Path(section.ARTEFACT).stem != study:
            raise ValueError(f"report section of {study!r}: ARTEFACT {section.ARTEFACT!r} is not "
                             f"named after its study ({study}.png, say)")  # fmt: skip
        out[study] = section
    return out
