"""A key the study sets in each of its runs, given as a plain override, is refused: it would be
ignored (``+study=fig5 deployment.rate_mps=10`` ran the paper's sweep and said so).

For every study of ``conf/study/`` and every key its plan varies (the run table's swept keys;
an optimization's design parameters, which its trials set), the override is refused with one
line pointing to where the study sets the key, exactly when it would be ignored: planned
without the check, the study's runs are the same with the override as without it. A key
drawn around its nominal (the dispersion study's) is not ignored, and is accepted.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from pipeline.app import refuse_overrides_of_the_study
from pipeline.config.compose import CONF_DIR, compose_plain
from pipeline.errors import ConfigError
from pipeline.execution.study import plan_study

STUDIES = sorted(p.stem for p in (CONF_DIR / "study").glob("*.yaml"))
#: Smaller draws of the sampled studies, to show what an override does (not what is refused).
SMALLER = {"sensitivity": ["study.sensitivity.n=2"], "dispersion": ["study.dispersion.n=8"]}


@functools.cache
def plans(study: str, *overrides: str, data="/tmp/never-written") -> list:
    cfg = compose_plain(f"+study={study}", *overrides, f"paths.data={data}")
    names = (cfg["study"].get("includes") or [study]) if study == "all" else [study]
    if names == [study]:
        return [plan_study(cfg)]
    return [
        plan_study(compose_plain(f"+study={n}", *overrides, f"paths.data={data}")) for n in names
    ]


def varied_keys(plan) -> list[str]:
    """What the plan varies: its run table's swept keys, and an optimization's design
    parameters (read from its spec, not listed here)."""
    keys = list(plan.runs.swept)
    spec = (plan.config.get("study") or {}).get("optimize")
    if spec is not None:
        from pipeline.studies.optimize_spec import validate_spec

        for design in validate_spec(spec)["designs"].values():
            keys += [k for k in design["parameters"] if k not in keys]
    return keys


def first_values(plan, key: str, runs: int = 64) -> list:
    """The values the plan's first ``runs`` runs give ``key``."""
    positions, keys = next(plan.runs.key_chunks(runs))
    return list(plan.runs.chunk_of(positions, keys).columns.get(key, []))


def select(tree, dotted: str):
    """``tree``'s node at ``dotted`` (a nested path, or a dotted key of a mapping), or None."""
    node, rest = tree, dotted
    while rest:
        for i in range(len(rest.split(".")), 0, -1):
            head = ".".join(rest.split(".")[:i])
            if isinstance(node, dict) and head in node:
                node, rest = node[head], ".".join(rest.split(".")[i:])
                break
        else:
            return None
    return node


CASES = [(s, p.name, k) for s in STUDIES for p in plans(s) for k in varied_keys(p)]


def test_the_studies_vary_keys():
    """The sweep below is not empty: every kind of study is in it."""
    kinds = {study for study, _, _ in CASES}
    assert {"fig5", "fig3", "table1", "sensitivity", "dispersion", "optimize", "all"} <= kinds


@pytest.fixture(scope="module")
def planned():
    return {s: {p.name: p for p in plans(s)} for s in STUDIES}


def ignored(name: str, key: str, value) -> bool | None:
    """Whether ``key=value`` leaves the runs of the study ``name`` as they are (a study of
    ``+study=all`` is planned as ``all`` plans it: alone, with the same overrides); None
    where the override is refused on other grounds (another scheme's field)."""
    small = SMALLER.get(name, [])
    (before,) = plans(name, *small)
    try:
        (after,) = plans(name, *small, f"{key}={value}")
    except ConfigError:
        return None
    if name == "optimize":  # its trials are not in its table: compare a trial's runs
        from pipeline.config.schema import run_sections
        from pipeline.studies.optimize import _Evaluator
        from pipeline.studies.optimize_spec import validate_spec

        def trial_ids(plan):
            spec = validate_spec(plan.config["study"]["optimize"], run_sections(plan.config))
            evaluator = _Evaluator(plan, spec)
            ids = []
            for design in spec["designs"].values():
                middle = {k: 0.5 * (lo + hi) for k, (lo, hi) in design["parameters"].items()}
                ids += evaluator.expand(design, [middle], "robust")[1]
            return ids

        return trial_ids(before) == trial_ids(after)
    return np.array_equal(before.keys, after.keys)


@pytest.mark.parametrize(("study", "name", "key"), CASES)
def test_a_key_the_study_varies_is_refused_exactly_when_ignored(planned, study, name, key):
    plan = planned[study][name]
    base = select(plan.config, key)
    values = [v for v in first_values(plan, key) if v != base and not _nan(v)]
    value = values[0] if values else (base * 1.5 if isinstance(base, float) else 17.5)
    override = f"{key}={value}"
    try:
        refuse_overrides_of_the_study([override], [plan], within=study)
        refused = None
    except ConfigError as exc:
        refused = str(exc)
    truth = ignored(name, key, value)
    if truth is not None:
        assert (refused is not None) == truth, refused
    if refused is None:
        return
    assert "\n" not in refused and refused.startswith(f"{override}: +study={name}")
    setter = refused.split(" in each of its runs (")[1].split(")")[0]
    assert setter.startswith("study.")
    node = select(plan.config, setter)  # it points to where the study sets the key
    assert node is not None, setter
    if setter != "study.cases":
        assert setter.endswith(key)
    else:
        assert all(key in case for case in node)


def _nan(value) -> bool:
    return isinstance(value, float) and math.isnan(value)


def test_the_dispersion_nominal_is_an_override_and_reaches_the_runs():
    """``+study=dispersion deployment.rate_mps=15`` (its file's example): the samples are
    drawn around 15 m/s, so the override is accepted."""
    (plan,) = plans("dispersion", "deployment.rate_mps=15", *SMALLER["dispersion"])
    refuse_overrides_of_the_study(["deployment.rate_mps=15"], [plan])
    rates = first_values(plan, "deployment.rate_mps")
    assert abs(np.mean(rates) - 15.0) < 1.0


def test_a_key_drawn_without_its_nominal_is_refused():
    overrides = ["+study.dispersion.distributions.initial.roll_deg.mean=0", "initial.roll_deg=3"]
    (plan,) = plans("dispersion", *overrides, *SMALLER["dispersion"])
    with pytest.raises(
        ConfigError, match=r"\(study\.dispersion\.distributions\.initial\.roll_deg\)"
    ):
        refuse_overrides_of_the_study(overrides, [plan])


def test_the_command_refuses_it_in_one_line_and_writes_nothing(cli, tmp_path):
    cache = tmp_path / "cache"
    for args in (["+study=fig5", "deployment.rate_mps=10"],
                 ["-m", "+study=fig7", "initial.roll_deg=5,15"]):  # fmt: skip
        out = cli(*args, "paths.data=d", cwd=tmp_path, env={"TETHERLIFT_CACHE": str(cache)})
        assert out.returncode == 2, out.stderr
        (line,) = [ln for ln in out.stderr.splitlines() if ln.strip()]
        assert line.startswith(f"error: {args[-1].split(',')[0]}: +study=")
        assert "(study.sweep." in line and "would be ignored" in line
        assert list(tmp_path.iterdir()) == []  # no data, no report, no kept composition


def prescribed(plan) -> bool:
    """Whether no run of the plan is integrated (a prescribed release), from its cases."""
    positions, keys = next(plan.runs.key_chunks(64))
    return not any(case.simulated for case in plan.runs.chunk_of(positions, keys).cases)


PRESCRIBED = [s for s in STUDIES if s != "all" and all(prescribed(p) for p in plans(s))]


@pytest.mark.parametrize("study", PRESCRIBED)
def test_a_key_of_a_section_no_run_uses_is_refused_and_ignored(study):
    """A study that releases every run at a prescribed state integrates nothing: a key of
    the deployment, the initial state or the integrator would change none of its runs."""
    from pipeline.config.schema import SIMULATION_ONLY

    (plan,) = plans(study)
    keys = [f"{s}.{k}" for s in SIMULATION_ONLY for k, v in plan.runs.base[s].items()
            if isinstance(v, float) and k != "scheme"]  # fmt: skip
    assert keys
    truths = []
    for key in keys:
        value = plan.runs.base[key.split(".")[0]][key.split(".")[1]] * 0.5 + 0.25
        with pytest.raises(ConfigError, match="at a prescribed state"):
            refuse_overrides_of_the_study([f"{key}={value}"], [plan], within=study)
        truths.append(ignored(study, key, value))
    assert False not in truths and truths.count(True) >= len(keys) // 2, truths


def test_of_several_studies_one_that_uses_the_value_is_enough(tmp_path):
    """``+study=all integrator.tol=1e-11``: Table 1 integrates nothing, the figures do."""
    from pipeline.app import plans_of
    from pipeline.config.compose import normalize_overrides

    data = f"paths.data={tmp_path}/d"
    assert len(plans_of(normalize_overrides(["+study=all", "integrator.tol=1e-11", data]))) == 6
    with pytest.raises(ConfigError, match="at a prescribed state"):
        plans_of(normalize_overrides(["+study=table1", "integrator.tol=1e-11", data]))
    assert not (tmp_path / "d").exists()
