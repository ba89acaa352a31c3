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

    def keys_set(self, spec: Any) -> dict[str, str]:
        """Each design's parameters and, where every design gives its own, the
        ``deployment`` section (its key alone)."""
        designs = validate_spec(spec)["designs"]
        where = {
            key: f"study.optimize.designs.{name}.parameters.{key}"
            for name, design in designs.items()
            for key in design["parameters"]
        }
        if designs and all(d["deployment"] is not None for d in designs.values()):
            where.setdefault(
                "deployment", f"study.optimize.designs.{next(iter(designs))}.deployment"
            )
        return where

    def drive(self, plan: Any, loop: Any) -> dict[str, Any]:
        from .optimize import run_optimization  # Optuna, pandas: only when it drives

        return run_optimization(plan, loop)
