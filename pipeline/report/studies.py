"""The studies that have a report artefact (a module of their own: asking whether a study
has a report loads neither pandas nor matplotlib)."""

#: The studies that have a report artefact, in report order (``dispersion`` and the design
#: studies of docs/design-studies.md: not the paper's).
STUDIES = (
    "fig3", "fig4", "fig5", "fig6", "fig7", "table1", "dispersion",
    "sensitivity", "optimize", "elliptic", "fidelity",
)  # fmt: skip
