"""The study kinds: how a study's cases are drawn beyond its sweep (Monte Carlo dispersion,
Sobol' sensitivity, the optimizer's trials, or a plug-in's).

A study kind is one small object registered in :data:`STUDY_KINDS` under the ``study`` key
that selects it (``study.dispersion``, ``study.sensitivity``, ``study.optimize``; a
plug-in's joins through the ``tetherlift.study_kinds`` entry-point group). It

- checks its spec (``validate``: one line naming the key, before anything is drawn),
- counts its runs per case before any sample is drawn (``runs_per_case``: a study beyond
  ``study.max_runs`` is refused without drawing a billion samples; ``None`` where the kind
  keeps the count of the cases it is given),
- expands the cases it is given into its own (``cases``),
- optionally names the run-config keys it sets in every run it makes (``keys_set``), so that
  a value given to one of them outside the study is refused instead of ignored,
- optionally drives batches of runs through the study loop itself (``drive``: the
  optimizer), and
- names its report section (``report_section``: ``"module:attribute"`` of a
  :class:`pipeline.report.sections.ReportSection`, or ``None``), which the report loads by
  name: a kind never imports the report.

The sweep (``study.sweep``, ``study.cases``: :mod:`.sweep`) is the base of every study; the
kinds given in a study apply in :data:`STUDY_KINDS`' order, the built-ins first. The kinds
read the configuration and storage layers; the execution layer runs what they plan.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any, Protocol

from tetherlift.registry import Registry

from .kinds import StudyLoop


class StudyKind(Protocol):
    #: The ``study`` key that selects the kind (``study.<name>``).
    name: str
    #: ``"module:attribute"`` of its report section, or None (no section of its own).
    report_section: str | None

    def validate(self, spec: Any, base: Mapping[str, Any]) -> Any:
        """Check ``spec`` (``study.<name>``); bad input raises a one-line ``ConfigError``."""
        ...

    def runs_per_case(self, spec: Any) -> int | None:
        """The runs each case becomes, counted before anything is drawn; None: as many as
        :meth:`cases` returns (counted after it)."""
        ...

    def cases(
        self,
        spec: Any,
        base: Mapping[str, Any],
        cases: Sequence[Mapping[str, Any]],
        sweep_keys: Iterable[str] = (),
    ) -> Sequence[Mapping[str, Any]]:
        """The study's cases (dotted overrides of the run config ``base``) from ``cases``."""
        ...

    # Optional: ``keys_set(spec) -> {run-config key: the study key that sets it}``, the keys
    # the kind sets in the runs it makes (:func:`pipeline.studies.sweep.set_by_study`).


class DrivingKind(StudyKind, Protocol):
    """A kind that runs its own batches (the optimizer asks for trials, runs them, asks again)."""

    def drive(self, plan: Any, loop: StudyLoop) -> dict[str, Any]:
        """Run the study ``plan`` through ``loop``; the study's counts (computed, failed, ...)."""
        ...


#: Study kinds by their ``study`` key; third-party ones join through ``tetherlift.study_kinds``.
STUDY_KINDS: Registry[StudyKind] = Registry("study kind", "tetherlift.study_kinds")

#: The built-in kinds, in the order they apply (a dispersion's samples before a sampler's).
BUILTIN_KINDS = ("dispersion", "sensitivity", "optimize")

# Imported when a study uses them: planning a grid sweep never loads SALib or Optuna.
STUDY_KINDS.register_lazy("dispersion", "pipeline.studies.dispersion:DispersionKind", instance=True)
STUDY_KINDS.register_lazy(
    "sensitivity", "pipeline.studies.sensitivity:SensitivityKind", instance=True
)
STUDY_KINDS.register_lazy("optimize", "pipeline.studies.optimize_kind:OptimizeKind", instance=True)


def kinds_of(study: Mapping[str, Any]) -> list[StudyKind]:
    """The kinds a study config (its ``study`` section) uses, in the order they apply."""
    given = [k for k, v in study.items() if v is not None and k not in ("sweep", "cases")]
    if not given:
        return []
    plugins = [k for k in given if k not in BUILTIN_KINDS and k in STUDY_KINDS]
    return [STUDY_KINDS[k] for k in (*BUILTIN_KINDS, *sorted(plugins)) if k in given]


def driving_kind(study: Mapping[str, Any]) -> DrivingKind | None:
    """The kind of a study that drives its own batches (at most one), or None."""
    driving = [k for k in kinds_of(study) if callable(getattr(k, "drive", None))]
    return driving[0] if driving else None
