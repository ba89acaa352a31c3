"""A run id complete by construction.

- every key of the run schema (each section, each type of a choice section, each field:
  ``pipeline.config.schema.SECTIONS``) changed alone changes the run id; the keys a run does not
  use (a prescribed release's simulation sections) do not, and its numbers do not change;
- every key of a composed config outside the run sections is declared outside the result
  (``OUTSIDE_RESULT``), and changed, leaves the run ids and every number as they were;
- every source file of the model (the physics package, each registered plug-in's package)
  read perturbed changes the fingerprint, and every module a plug-in's runs load is among
  those files;
- the reproduced instance: a scheme installed as a distribution whose law reads a second
  module of its package; that module edited, the run id changes and the new number is
  served (it kept its id, and the cache served the old number); the same for an engine.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pandas as pd
import pytest
import yaml
from plugin_dist import install

import tetherlift as tl
from pipeline.app import compose_plain
from pipeline.config.fingerprint import (
    PACKAGE_DIR,
    model_fingerprint,
    model_parts,
    plugin_objects,
    plugin_sources,
    tree_files,
)
from pipeline.config.schema import (
    OUTSIDE_RESULT,
    OUTSIDE_RESULT_ENV,
    SECTIONS,
    SIMULATION_ONLY,
    _build,
    build_case,
    run_id,
    run_sections,
)
from pipeline.execution.study import plan_study, results, run_plan
from tetherlift.validation import field_specs

CONF = Path(__file__).resolve().parents[3] / "conf"


def base_tree() -> dict:
    return run_sections(compose_plain("+study=single", "paths.data=/tmp/unused"))


def first_valid(section, given: dict) -> dict | None:
    """``given`` completed into a valid mapping of the section (a required field without a
    value gets a number inside its bounds), or None."""
    cls = section.type_for(given)
    values = dict(given)
    for name, spec in field_specs(cls).items():
        if name in values or not spec.required:
            continue
        low = spec.gt if spec.gt is not None else spec.ge
        high = spec.lt if spec.lt is not None else spec.le
        values[name] = (low + high) / 2 if low is not None and high is not None else (
            (low or 0.0) + 10.0)  # fmt: skip
    try:
        _build(section, values)
    except ValueError:
        return None
    return values


def bases(name: str, choice: str, tree: dict) -> list[dict]:
    """Valid mappings of section ``name`` with type ``choice``: its conf file (or the composed
    default) and, for each optional field, one with the others unset (``exponential`` takes
    exactly one of two)."""
    section = SECTIONS[name]
    given = dict(tree.get(name, {}))
    path = CONF / name / f"{choice}.yaml"
    if section.key is not None:
        if path.is_file():
            given = {k: v for k, v in yaml.safe_load(path.read_text()).items()}
        elif given.get(section.key) != choice:
            given = {section.key: choice}
    found = [b for b in [first_valid(section, given)] if b is not None]
    cls = section.type_for(given)
    optional = [f for f, spec in field_specs(cls).items() if spec.optional]
    for keep in optional:
        variant = {k: v for k, v in given.items() if k not in optional or k == keep}
        variant[keep] = variant.get(keep) or 1.0
        done = first_valid(section, {**variant, **dict.fromkeys(set(optional) - {keep})})
        if done is not None:
            found.append(done)
    assert found, f"no valid {name} of type {choice!r} to start from: add its conf file"
    return found


def perturbations(spec, value) -> list:
    if spec.kind is bool:
        return [not value]
    if spec.kind is str:
        return [c for c in spec.choices or () if c != value] or [f"{value}x"]
    if value is None:
        return [1.0, 0.5, 10.0, 0.1, 2.0]
    more = [None] if spec.optional else []
    if spec.kind is int:
        return [value + 1, value - 1, value * 2, *more]
    return [value * 1.25, value * 0.8, value + 1.0, value - 1.0, value + 0.01, 0.5, 1e-3, *more]


def perturbed_cases(name: str, tree: dict):
    """``(leaf, base run config, changed run config)`` for every leaf of section ``name``
    under each of its types."""
    section = SECTIONS[name]
    for choice in section.types():
        for base in bases(name, choice, tree):
            cls = section.type_for(base)
            for leaf, spec in field_specs(cls).items():
                for value in perturbations(spec, base.get(leaf, spec.default)):
                    changed = {**base, leaf: value}
                    try:
                        before, after = _build(section, base), _build(section, changed)
                    except ValueError:
                        continue
                    if getattr(before, leaf) != getattr(after, leaf):
                        yield leaf, {**tree, name: base}, {**tree, name: changed}
                        break
        if section.key is not None:  # the choice itself
            for other in section.types():
                if other != choice:
                    yield (section.key, {**tree, name: bases(name, choice, tree)[0]},
                           {**tree, name: bases(name, other, tree)[0]})  # fmt: skip


def test_every_key_of_the_run_schema_is_in_the_run_id(two_rate):
    """Each key of every section, under each type of a choice section (the plug-in scheme
    registered here included), changed alone: another run id."""
    tree = base_tree()
    covered = set()
    for name in SECTIONS:
        for leaf, before, after in perturbed_cases(name, tree):
            assert run_id(build_case(before)) != run_id(build_case(after)), (name, leaf, after)
            covered.add((name, leaf))
    every = {(name, leaf) for name, section in SECTIONS.items() for leaf in section.leaves()}
    assert covered == every, every - covered  # nothing left out of the sweep
    assert ("deployment", "slow_mps") in covered  # the plug-in's fields too


def test_a_prescribed_release_is_outside_the_simulation_keys_and_its_numbers_too():
    """A prescribed release (Table 1) does not use the simulation sections: declared outside
    its result (SIMULATION_ONLY), none is in its id, and, computed, its numbers are equal."""
    tree = {**base_tree(), "release": {"mode": "prescribed", "pitch_rate": 0.1}}
    reference = build_case(tree)
    metrics = reference.simulate().metrics()
    count = 0
    for name in SIMULATION_ONLY:
        for leaf, _, after in perturbed_cases(name, tree):
            case = build_case(after)
            assert run_id(case) == run_id(reference), (name, leaf)
            assert case.simulate().metrics() == metrics, (name, leaf)
            count += 1
    assert count > 20


# ------------------------------------------------------------------ outside the run sections
SWEEP = ("+study=fig5", "study.sweep.deployment.rate_mps=[3.3, 12.0, 25.0]",
         "study.sweep.initial.roll_deg=[0.0, 30.0]", "outputs.trajectories=false",
         "runner.backend=serial")  # fmt: skip
#: Every key outside the run sections that a study reads, changed (with what it needs).
CHANGED = {
    "outputs.trajectories": ["outputs.trajectories=true"],
    "outputs.sample_dt_s": ["outputs.trajectories=true", "outputs.sample_dt_s=3.0"],
    "outputs.sinks": ["outputs.trajectories=true", "outputs.sinks=[mcap]"],
    "outputs.max_samples": ["outputs.trajectories=true", "outputs.max_samples=50000"],
    "runner.backend": ["runner.backend=process", "runner.workers=2"],
    "runner.workers": ["runner.backend=process", "runner.workers=1"],
    "runner.batch_size": ["runner.batch_size=1"],
    "runner.max_run_s": ["runner.max_run_s=null"],
}


def _table(tmp_path: Path, name: str, engine: str, *more: str) -> pd.DataFrame:
    paths = (f"paths.data={tmp_path / name}", f"paths.reports={tmp_path / 'r'}")
    cfg = compose_plain(*SWEEP, f"integrator.engine={engine}", *more, *paths)
    plan = plan_study(cfg)
    run_plan(plan)
    return results(plan).drop(columns=["compute_s"])


def test_every_key_outside_the_run_sections_is_declared_so():
    composed = compose_plain("+study=fig5", "paths.data=/tmp/unused")
    for key in composed:
        assert key in SECTIONS or key in OUTSIDE_RESULT, key
    for section in ("outputs", "runner"):
        for leaf in composed[section]:
            assert f"{section}.{leaf}" in CHANGED, f"{section}.{leaf}: change it in the test"


@pytest.mark.parametrize("engine", list(tl.ENGINES))
def test_keys_outside_the_run_sections_change_no_number(tmp_path, engine, monkeypatch):
    """Each key declared outside the result, changed: the same run ids and the same numbers,
    to the last bit (trajectories on or off, another sampling, other workers or tasks,
    another lane count of the batched engine)."""
    reference = _table(tmp_path, "reference", engine)
    assert len(reference) == 6 and (reference["status"] != "failed").all()
    variants = dict(CHANGED)
    if engine != "heyoka_batch":  # the backends once, on one engine
        variants = {k: v for k, v in variants.items() if k.startswith("outputs.")}
    for key, overrides in variants.items():
        got = _table(tmp_path, key, engine, *overrides)
        pd.testing.assert_frame_equal(got, reference, check_exact=True, obj=key)
    if engine == "heyoka_batch":
        assert "TETHERLIFT_LANES" in OUTSIDE_RESULT_ENV
        for lanes in ("2", "5"):  # the vector code: any width
            monkeypatch.setenv("TETHERLIFT_LANES", lanes)
            got = _table(tmp_path, f"lanes{lanes}", engine)
            pd.testing.assert_frame_equal(got, reference, check_exact=True, obj=lanes)
        # One lane is scalar code (another libm, other last bits): another model, other ids.
        monkeypatch.setenv("TETHERLIFT_LANES", "1")
        model_fingerprint.cache_clear()
        scalar = _table(tmp_path, "lanes1", engine)
        model_fingerprint.cache_clear()
        assert not set(scalar["run_id"]) & set(reference["run_id"])


# --------------------------------------------------------------------- the model's sources
def _combinations(two_rate) -> list[tuple[str, type]]:
    """One run of each registered engine, and of each registered scheme."""
    default = tl.engines.DEFAULT_ENGINE
    return [(e, tl.Uniform) for e in tl.ENGINES] + [(default, tl.SCHEMES[s]) for s in tl.SCHEMES]


def test_every_source_file_of_the_model_is_in_the_fingerprint(two_rate):
    """Each file of the physics package and of each plug-in's package, read with one byte
    more, changes the fingerprint of the runs that use it."""
    for engine, scheme in _combinations(two_rate):
        reference = model_parts(engine, scheme)
        files = [*tree_files(PACKAGE_DIR),
                 *(path for _, path in plugin_sources(plugin_objects(engine, scheme)))]  # fmt: skip
        assert len(files) > len(tree_files(PACKAGE_DIR)) or scheme.__module__.startswith(
            "tetherlift"
        )
        for path in files:
            read = lambda p, path=path: p.read_bytes() + (b"#" if p == path else b"")  # noqa: E731
            assert model_parts(engine, scheme, read) != reference, (engine, scheme, path)


def test_every_module_a_plugins_runs_load_is_in_its_sources(two_rate):
    """After a run of each plug-in, every module loaded from its package (or the physics
    package) is a file the fingerprint reads."""
    system, orbit = tl.TetherSystem(86_000, 23_100, 500, 10, 100), tl.InitialOrbit(7516.0)
    for engine, scheme in _combinations(two_rate):
        fields = {f: 12.0 for f, s in field_specs(scheme).items() if s.required}
        if scheme is tl.Exponential:
            fields = {"rate_mps": 12.0}
        options = tl.ENGINES[engine].options_type()
        tl.simulate(system, orbit, tl.InitialAttitude(), scheme(**fields), options)
        objects = plugin_objects(engine, scheme)
        read = {path.resolve() for _, path in plugin_sources(objects)} | set(
            tree_files(PACKAGE_DIR)
        )
        tops = {"tetherlift", *(o.__module__.partition(".")[0] for o in objects)}
        for name, module in list(sys.modules.items()):
            file = getattr(module, "__file__", None)
            if name.partition(".")[0] in tops and file:
                assert Path(file).resolve() in read, (engine, scheme.__name__, name)


# ------------------------------------------------------------------ the reproduced instance
SCHEME = '''
"""Two rates, switching where the second module says."""
from dataclasses import dataclass
from typing import ClassVar

import tetherlift as tl
from tetherlift.validation import param

from .switch import SWITCH_FRACTION


@dataclass(frozen=True)
class TwoRateAt(tl.DeploymentScheme):
    name: ClassVar[str] = "two-rate-at"
    law: ClassVar[tl.LengthLaw] = tl.LINEAR
    fast_mps: float = param(gt=0)
    slow_mps: float = param(gt=0)

    def segments(self, span):
        first = SWITCH_FRACTION * (span.lmax_m - span.l0_m)
        t1 = first / self.fast_mps
        rest = span.lmax_m - span.l0_m - first
        return [tl.Segment(t1, (span.l0_m, self.fast_mps)),
                tl.Segment(t1 + rest / self.slow_mps,
                           (span.l0_m + first - self.slow_mps * t1, self.slow_mps))]
'''


def test_editing_a_second_module_of_a_plugin_changes_the_id_and_the_number(tmp_path, cli):
    """The scheme's law reads ``switch.py`` of its own package. Edited, the run has a new id
    and the new number is served, not the number the code before the edit gave."""
    switch = "SWITCH_FRACTION = 0.5\n"
    env = install(tmp_path / "site", "tetherlift-two-rate-at",
                  {"tl_two_rate_at/__init__.py": SCHEME, "tl_two_rate_at/switch.py": switch},
                  {"tetherlift.schemes": {"two-rate-at": "tl_two_rate_at:TwoRateAt"}})  # fmt: skip
    args = ("+study=single", "deployment.scheme=two-rate-at", "deployment.fast_mps=30",
            "deployment.slow_mps=10", "outputs.trajectories=false", "paths.data=d",
            "paths.reports=r")  # fmt: skip

    def run() -> pd.Series:
        out = cli(*args, cwd=tmp_path, env=env)
        assert out.returncode == 0, out.stderr
        return pd.read_parquet(tmp_path / "d/single/metrics.parquet").iloc[0]

    before = run()
    assert before["status"] == "released"
    (tmp_path / "site/tl_two_rate_at/switch.py").write_text("SWITCH_FRACTION = 0.3\n")
    after = run()
    assert after["run_id"] != before["run_id"]
    assert abs(after["apogee_gain_km"] - before["apogee_gain_km"]) > 1.0
    # ... and the number served is what the edited code computes.
    code = textwrap.dedent(f"""
        import sys; sys.path.insert(0, {str(tmp_path / "site")!r})
        import tetherlift as tl
        from tl_two_rate_at import TwoRateAt
        r = tl.simulate(tl.TetherSystem(86_000, 23_100, 500, 10, 100), tl.InitialOrbit(7516.0),
                        tl.InitialAttitude(), TwoRateAt(30.0, 10.0))
        print(r.apogee_gain_km)""")
    fresh = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           timeout=120, check=True)  # fmt: skip
    assert float(fresh.stdout) == after["apogee_gain_km"]


ENGINE = '''
"""The reference engine under another name, its options in a second module."""
from tetherlift.engines.scipy_engine import ScipyEngine

from .options import MyOptions


class MyEngine(ScipyEngine):
    name = "my_scipy"
    options_type = MyOptions


ENGINE = MyEngine()  # an engine registers as an instance
'''
OPTIONS = """
from dataclasses import dataclass
from typing import ClassVar

from tetherlift.engines.scipy_engine import ScipyOptions


@dataclass(frozen=True)
class MyOptions(ScipyOptions):
    engine: ClassVar[str] = "my_scipy"
"""
RUN_ID = """
import json
from pipeline.app import compose_plain
from pipeline.config.schema import build_case, run_id, run_sections
tree = run_sections(compose_plain("+study=single", "integrator=reference",
                                  "integrator.engine=my_scipy",
                                  "paths.data=/tmp/unused"))
print(json.dumps(run_id(build_case(tree))))
"""


def test_editing_a_second_module_of_an_engine_plugin_changes_the_id(tmp_path):
    env = install(tmp_path / "site", "tetherlift-my-engine",
                  {"tl_my_engine/__init__.py": ENGINE, "tl_my_engine/options.py": OPTIONS},
                  {"tetherlift.engines": {"my_scipy": "tl_my_engine:ENGINE"}})  # fmt: skip

    def rid() -> str:  # the engine registered by its entry point, as a user installs it
        out = subprocess.run([sys.executable, "-c", RUN_ID], capture_output=True, text=True,
                             timeout=120, env=env)  # fmt: skip
        assert out.returncode == 0, out.stderr
        return json.loads(out.stdout)

    before = rid()
    options = tmp_path / "site/tl_my_engine/options.py"
    options.write_text(options.read_text() + "# a comment: the code is another\n")
    assert rid() != before


def test_the_fingerprint_names_what_it_reads():
    """The physics package, NumPy's and the engine library's versions: each a part."""
    parts = model_parts("heyoka_batch", tl.Uniform)
    assert parts[1].startswith("numpy ") and parts[2].startswith("heyoka ")
    assert model_fingerprint("heyoka_batch", tl.Uniform) != model_fingerprint("scipy", tl.Uniform)
