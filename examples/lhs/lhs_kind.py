"""An example study kind: a Latin-hypercube sample of run-config parameters.

``study.lhs`` draws ``n`` runs around each case of the study: each parameter's range
``[low, high]`` is cut into ``n`` strata of equal width and every stratum is sampled once,
the strata of the parameters paired at random (McKay, Beckman and Conover, 1979). It is
registered through the ``tetherlift.study_kinds`` entry point (``pyproject.toml``) and gives
a study of its own, so ``python -m pipeline +study=lhs`` runs it; its report section
(:data:`SECTION`) writes ``lhs.json``: each parameter's rank correlation with the apogee
gain, over the released runs.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from pipeline.config.plan import CaseColumns
from pipeline.config.schema import check_key, flatten
from pipeline.errors import ConfigError

WHERE = "study.lhs"
SPEC_KEYS = ("n", "seed", "parameters")
#: The metric whose correlation with each parameter the report gives.
METRIC = "apogee_gain_km"


class LatinHypercube:
    """``study.lhs``: ``n`` Latin-hypercube samples around each case."""

    name = "lhs"
    report_section = "lhs_kind:SECTION"
    #: ``+study=lhs``: what a ``conf/study/lhs.yaml`` would hold.
    study_config: ClassVar[dict[str, Any]] = {
        "study": {
            "name": "lhs",
            "sweep": {},
            "lhs": {
                "n": 12,
                "seed": 1,
                "parameters": {
                    "deployment": {"rate_mps": [8.0, 20.0]},
                    "initial": {"roll_deg": [0, 20]},
                },
            },
        },
        "outputs": {"trajectories": False},
    }

    def validate(self, spec: Any, base: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """``{n, seed, parameters: {key: (low, high)}}``; bad input is one line naming the key."""
        if not isinstance(spec, Mapping):
            raise ConfigError(f"{WHERE} must be a mapping, got {spec!r}")
        unknown = sorted(set(spec) - set(SPEC_KEYS))
        if unknown:
            raise ConfigError(
                f"{WHERE}: unknown key {unknown[0]!r} (known: {', '.join(SPEC_KEYS)})"
            )
        n, seed = spec.get("n"), spec.get("seed", 0)
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ConfigError(f"{WHERE}.n must be an integer >= 1, got {n!r}")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ConfigError(f"{WHERE}.seed must be an integer >= 0, got {seed!r}")
        given = spec.get("parameters")
        if not isinstance(given, Mapping) or not given:
            raise ConfigError(f"{WHERE}.parameters must map run-config keys to [low, high]")
        parameters = {}
        for key, bounds in flatten(given).items():
            where = f"{WHERE}.parameters.{key}"
            check_key(where, key)
            ok = isinstance(bounds, Sequence) and len(bounds) == 2
            low, high = bounds if ok else (None, None)
            numbers = all(
                isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                for v in (low, high)
            )
            if not numbers or not low < high:
                raise ConfigError(f"{where} must be [low, high] with low < high, got {bounds!r}")
            parameters[key] = (float(low), float(high))
        return {"n": n, "seed": seed, "parameters": parameters}

    def runs_per_case(self, spec: Any) -> int:
        return self.validate(spec)["n"]

    def cases(
        self,
        spec: Any,
        base: Mapping[str, Any],
        cases: Sequence[Mapping[str, Any]],
        sweep_keys: Iterable[str] = (),
    ) -> CaseColumns:
        checked = self.validate(spec)
        n, keys = checked["n"], list(checked["parameters"])
        clash = [k for k in keys if k in set(sweep_keys)]
        if clash:
            raise ConfigError(f"{WHERE}.parameters.{clash[0]} is also a sweep axis")
        rng = np.random.default_rng(checked["seed"])
        columns = {}
        for key, (low, high) in checked["parameters"].items():
            strata = (rng.permutation(n) + rng.random(n)) / n  # one sample in each stratum
            columns[key] = np.round(low + strata * (high - low), 9)
        return CaseColumns([(dict(case), columns) for case in cases])

    def keys_set(self, spec: Any) -> dict[str, str]:
        """The parameters, drawn in every run: a value given to one outside the study would
        be ignored, so the command refuses it."""
        return {key: f"{WHERE}.parameters.{key}" for key in self.validate(spec)["parameters"]}


#: The registered kind (the entry point names it).
LHS = LatinHypercube()


class LatinHypercubeSection:
    """The study's report section: ``lhs.json``, the rank correlations; no claims."""

    ARTEFACT = "lhs.json"
    OPTIONAL = True  # not a paper artefact: its absence is not missing data
    CAPTION = "Latin-hypercube sample: each parameter's rank correlation with the apogee gain."

    def summarize(self, data: Any) -> dict[str, Any] | None:
        spec = LHS.validate((data.study_config("lhs").get("study") or {}).get("lhs"))
        df = data.metrics("lhs", ["status", METRIC, *spec["parameters"]])
        if df is None:
            return None
        released = df[df["status"] == "released"]
        ranks = released.rank()
        return {
            "runs": len(df),
            "released": len(released),
            "metric": METRIC,
            "rank_correlation": {
                key: round(float(ranks[key].corr(ranks[METRIC])), 6) for key in spec["parameters"]
            },
        }

    def render(self, data: Any, out: Any) -> list[Path]:
        summary = self.summarize(data)
        if summary is None:
            return []
        return [out.write_text(self.ARTEFACT, json.dumps(summary, indent=1, sort_keys=True))]

    def claims(self, data: Any) -> list[dict]:
        return []

    def index_lines(self, data: Any, out: Any) -> list[str]:
        summary = json.loads(out.read_text(self.ARTEFACT) or "null")
        if summary is None:
            return ["*Not built.*", ""]
        rho = ", ".join(f"{k}: {v:+.3f}" for k, v in summary["rank_correlation"].items())
        return [
            f"{self.CAPTION} {summary['runs']} runs, {summary['released']} released.",
            "",
            f"Rank correlation with {summary['metric']}: {rho}. File: [lhs.json](lhs.json).",
            "",
        ]


#: The kind's report section (``LatinHypercube.report_section`` names it).
SECTION = LatinHypercubeSection()
