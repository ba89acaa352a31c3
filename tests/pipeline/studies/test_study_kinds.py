"""Study kinds (:data:`pipeline.studies.STUDY_KINDS`): the built-ins behind one registry, and
a plug-in kind, the Latin hypercube of ``examples/lhs``, installed as a real distribution
(its module and a ``*.dist-info`` with its entry point on ``PYTHONPATH``, as pip leaves
them), run from the command line with its own report section."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from plugin_dist import install

from pipeline.studies import BUILTIN_KINDS, STUDY_KINDS, driving_kind, kinds_of

EXAMPLE = Path(__file__).resolve().parents[3] / "examples" / "lhs"


@pytest.fixture(scope="module")
def lhs():
    """The example's module, imported from its file (not installed in this process)."""
    spec = importlib.util.spec_from_file_location("lhs_kind", EXAMPLE / "lhs_kind.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["lhs_kind"] = module
    spec.loader.exec_module(module)
    yield module
    sys.modules.pop("lhs_kind", None)


@pytest.fixture()
def lhs_env(tmp_path):
    """The environment in which ``examples/lhs`` is installed (its entry point read)."""
    return install(tmp_path / "site", "tetherlift-lhs",
                   {"lhs_kind.py": (EXAMPLE / "lhs_kind.py").read_text()},
                   {"tetherlift.study_kinds": {"lhs": "lhs_kind:LHS"}})  # fmt: skip


def test_the_builtin_kinds_apply_in_their_order_and_name_their_sections():
    study = {"name": "x", "sweep": {}, "optimize": {}, "dispersion": {}, "max_runs": 5}
    assert [k.name for k in kinds_of(study)] == ["dispersion", "optimize"]
    assert driving_kind(study).name == "optimize"
    assert driving_kind({"dispersion": {}}) is None
    for name in BUILTIN_KINDS:
        kind = STUDY_KINDS[name]
        assert kind.name == name
        assert kind.report_section == f"pipeline.report.{name}"


def test_the_example_kind_samples_every_stratum_once(lhs):
    spec = {"n": 10, "seed": 3, "parameters": {"deployment": {"rate_mps": [8, 20]}}}
    cases = lhs.LHS.cases(spec, {}, [{"initial.roll_deg": 5.0}])
    assert len(cases) == lhs.LHS.runs_per_case(spec) == 10
    rates = np.array([c["deployment.rate_mps"] for c in cases])
    strata = np.floor((rates - 8) / 12 * 10).astype(int)
    assert sorted(strata) == list(range(10))
    assert all(c["initial.roll_deg"] == 5.0 for c in cases)


def test_a_plugin_study_kind_runs_from_the_command_line_with_its_report_section(
    cli, tmp_path, lhs_env
):
    out = cli("+study=lhs", "study.lhs.n=9", "paths.data=d", cwd=tmp_path, env=lhs_env)
    assert out.returncode == 0, out.stderr
    table = pd.read_parquet(tmp_path / "d/lhs/metrics.parquet")
    assert len(table) == 9
    assert table["deployment.rate_mps"].between(8, 20).all()
    assert table["initial.roll_deg"].between(0, 20).all()
    summary = json.loads((tmp_path / "d/reports/lhs.json").read_text())
    assert summary["runs"] == 9
    assert set(summary["rank_correlation"]) == {"deployment.rate_mps", "initial.roll_deg"}
    index = (tmp_path / "d/reports/index.md").read_text()
    assert "## lhs" in index and "[lhs.json](lhs.json)" in index
    # The report alone rebuilds the section from the stored runs.
    (tmp_path / "d/reports/lhs.json").unlink()
    again = cli("report", "lhs", "paths.data=d", cwd=tmp_path, env=lhs_env)
    assert again.returncode == 0, again.stderr
    assert json.loads((tmp_path / "d/reports/lhs.json").read_text()) == summary


def test_a_plugin_kind_is_counted_before_it_draws_and_checks_its_spec(cli, tmp_path, lhs_env):
    big = cli("+study=lhs", "study.lhs.n=100000", "study.max_runs=50", "paths.data=d",
              cwd=tmp_path, env=lhs_env)  # fmt: skip
    assert big.returncode == 2
    assert (
        big.stderr.strip()
        .splitlines()[-1]
        .startswith("error: study.lhs.n gives 100,000 runs, more than study.max_runs=50")
    ), big.stderr
    bad = cli("+study=lhs", "study.lhs.parameters.initial.roll_deg=[20,0]", "paths.data=d",
              cwd=tmp_path, env=lhs_env)  # fmt: skip
    assert bad.returncode == 2
    assert "error: study.lhs.parameters.initial.roll_deg must be [low, high]" in bad.stderr
    # A key the kind draws in every run (its keys_set), given outside: refused, not ignored.
    ignored = cli("+study=lhs", "initial.roll_deg=5", "paths.data=d", cwd=tmp_path, env=lhs_env)
    assert ignored.returncode == 2
    (line,) = ignored.stderr.strip().splitlines()
    assert line == (
        "error: initial.roll_deg=5: +study=lhs sets initial.roll_deg in each of its runs "
        "(study.lhs.parameters.initial.roll_deg), so a value given here would be ignored; set "
        "it there instead"
    ), line
    assert not (tmp_path / "d").exists()  # bad input writes nothing
