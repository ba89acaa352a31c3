"""The studies that have a report section (a module of their own: asking whether a study
has a report loads neither pandas nor matplotlib)."""

from __future__ import annotations

#: The paper's studies with a report section, in report order (``dispersion`` and the
#: design studies of docs/design-studies.md: not the paper's); ``reproduce`` runs these.
STUDIES = (
    "fig3", "fig4", "fig5", "fig6", "fig7", "table1", "dispersion",
    "sensitivity", "optimize", "elliptic", "fidelity",
)  # fmt: skip


def report_studies() -> tuple[str, ...]:
    """Every study with a report section: :data:`STUDIES`, then each plug-in study kind
    (:data:`pipeline.studies.STUDY_KINDS`) that names a section of its own, a study of that
    name reporting in it."""
    from ..studies import STUDY_KINDS

    plugins = sorted(  # the built-ins' names are in STUDIES: they are not imported here
        name
        for name in STUDY_KINDS
        if name not in STUDIES and getattr(STUDY_KINDS[name], "report_section", None)
    )
    return (*STUDIES, *plugins)
