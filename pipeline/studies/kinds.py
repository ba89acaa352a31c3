"""What a study kind is given by the layers around it.

A kind that drives its own batches of runs (the optimizer asks for trials, runs them, and
asks again) is handed the study loop as a :class:`StudyLoop`: the execution layer's
:mod:`pipeline.execution.study` is one. The kinds never import the execution layer, which
imports them to expand a study's cases.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol


class StudyLoop(Protocol):
    """Plans a composed study config, runs a plan, and reads back what it computed."""

    def plan_study(self, cfg: Mapping[str, Any]) -> Any:
        """The validated plan of a composed study config (a ``StudyPlan``); writes nothing."""
        ...

    def plan_batch(
        self,
        plan: Any,
        runs: list[Mapping[str, Any]],
        *,
        deployment: Mapping[str, Any] | None = None,
        trajectories: bool = False,
        table_name: str = "metrics.parquet",
    ) -> Any:
        """``runs`` (dotted overrides of ``plan``'s run sections) as a plan of their own,
        under ``plan``'s checked options; writes nothing."""
        ...

    def run_plan(self, plan: Any) -> dict[str, Any]:
        """Run every run of ``plan`` that is not cached; its counts (computed, cached, ...)."""
        ...

    def results(self, plan: Any) -> Any:
        """The metrics of ``plan``'s runs, a row each (a ``pandas.DataFrame``)."""
        ...

    def run_ids(self, plan: Any) -> list[str]:
        """The run ids of ``plan``, in plan order."""
        ...
