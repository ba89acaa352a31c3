"""The optimizer as a study kind (:data:`pipeline.studies.STUDY_KINDS`): its spec and plan
from :mod:`.optimize_spec`, its loop from :mod:`.optimize`, imported when it drives."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from .optimize_spec import planned_cases, validate_spec


class OptimizeKind:
    """``study.optimize``: the optimizer's loop, which asks for trials and runs them in
    batches through the study loop (:data:`pipeline.studies.STUDY_KINDS`). Its plan is the
    nominal case; Optuna is imported only when it drives."""

    name = "optimize"
    report_section = "pipeline.report.optimize"

    def validate(self, spec: Any, base: Mapping[str, Any] | None = None) -> Any:
        return validate_spec(spec, base)

    def runs_per_case(self, spec: Any) -> None:
        return None  # the plan is its nominal case: the trials are run by drive()

    def cases(self, spec, base, cases, sweep_keys=()) -> list[dict[str, Any]]:
        return planned_cases(spec, base, cases, sweep_keys=sweep_keys)

    def drive(self, plan: Any, loop: Any) -> dict[str, Any]:
        from .optimize import run_optimization  # Optuna, pandas: only when it drives

        return run_optimization(plan, loop)
