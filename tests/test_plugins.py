"""A third-party plug-in that cannot be loaded, for every registry (schemes, engines, sinks,
executors): it is named once, as a one-line warning, and everything else works; a command
that selects it ends with that line, exit 2, nothing written.

The plug-ins are real distributions (a module and a ``*.dist-info`` with its entry points on
``PYTHONPATH``, as pip leaves them) whose module raises on import.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import pytest

from tetherlift.registry import PluginLoadError, PluginWarning, Registry, broken_plugins

#: registry group -> (plug-in name, the arguments that select it)
PLUGINS = {
    "schemes": ("spiral", ["deployment.scheme=spiral"]),
    "engines": ("warp", ["integrator.engine=warp"]),
    "sinks": ("hdf5", ["outputs.sinks=[hdf5]"]),
    "executors": ("slurm", ["runner.backend=slurm"]),
}
KINDS = {"schemes": "deployment scheme", "engines": "engine", "sinks": "sink",
         "executors": "runner backend"}  # fmt: skip
ERROR = "ModuleNotFoundError: No module named 'a_dependency_never_installed'"


def install_broken(site: Path, group: str) -> Path:
    """A distribution ``tetherlift-broken-GROUP`` whose plug-in module fails to import."""
    module = f"broken_{group}"
    (site / f"{module}.py").write_text("import a_dependency_never_installed\n")
    info = site / f"tetherlift_broken_{group}-0.1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(
        f"Metadata-Version: 2.1\nName: tetherlift-broken-{group}\nVersion: 0.1.0\n"
    )
    name = PLUGINS[group][0]
    (info / "entry_points.txt").write_text(f"[tetherlift.{group}]\n{name} = {module}:Plugin\n")
    return site


def env_with(tmp_path: Path, groups) -> dict[str, str]:
    site = tmp_path / "site"
    site.mkdir()
    for group in groups:
        install_broken(site, group)
    return {**os.environ, "PYTHONPATH": str(site)}


def message(group: str) -> str:
    name = PLUGINS[group][0]
    return (
        f"the {KINDS[group]} plug-in {name!r} (tetherlift-broken-{group} 0.1.0, entry point "
        f"tetherlift.{group}: {name} = broken_{group}:Plugin) cannot be loaded: {ERROR}"
    )


def stderr_lines(out) -> list[str]:
    return [ln for ln in out.stderr.splitlines() if ln.strip()]


def test_help_names_every_broken_plugin_once_and_works(cli, tmp_path):
    env = env_with(tmp_path, PLUGINS)
    out = cli("--help", cwd=tmp_path, env=env, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "usage: python -m pipeline COMMAND" in out.stdout
    assert sorted(stderr_lines(out)) == sorted(
        f"warning: {message(g)}; it is left out" for g in PLUGINS
    ), out.stderr
    for group, (name, _) in PLUGINS.items():
        listed = next(ln for ln in out.stdout.splitlines() if ln.startswith(f"  {group} "))
        assert name not in listed  # left out of what the help lists


def test_a_study_runs_beside_broken_plugins(cli, tmp_path):
    env = env_with(tmp_path, PLUGINS)
    out = cli("+study=single", "deployment.rate_mps=15", "outputs.trajectories=false",
              "paths.data=d", cwd=tmp_path, env=env)  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "released" in out.stdout
    warned = [ln for ln in stderr_lines(out) if ln.startswith("warning: ")]
    assert "Traceback" not in out.stderr
    assert len(warned) == len(set(warned)) >= 1  # each named once (those this command met)
    assert f"warning: {message('schemes')}; it is left out" in warned


@pytest.mark.parametrize("group", PLUGINS)
def test_selecting_a_broken_plugin_is_one_line_exit_2(cli, tmp_path, group):
    env = env_with(tmp_path, [group])
    args = PLUGINS[group][1]
    data = tmp_path / "work"
    data.mkdir()
    out = cli("+study=single", *args, "paths.data=d", cwd=data, env=env)
    assert out.returncode == 2, out.stderr
    assert stderr_lines(out) == [f"error: {message(group)}"], out.stderr
    assert list(data.iterdir()) == []  # nothing written


@pytest.mark.parametrize("group", PLUGINS)
def test_the_registry_leaves_a_broken_plugin_out(tmp_path, monkeypatch, group):
    """In-process, on a fresh registry of the same group: listed without it, asked for by
    name it raises PluginLoadError with the line, and it is recorded once."""
    site = env_with(tmp_path, [group])["PYTHONPATH"]
    monkeypatch.syspath_prepend(site)
    registry = Registry(KINDS[group], f"tetherlift.{group}")
    registry.register("builtin", object())
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert list(registry) == ["builtin"]
        assert list(registry) == ["builtin"]  # read once: warned once
    assert [str(w.message) for w in caught if w.category is PluginWarning] == [message(group)]
    name = PLUGINS[group][0]
    for ask in (lambda: name in registry, lambda: registry[name], lambda: registry.get(name)):
        with pytest.raises(PluginLoadError, match="cannot be loaded: ModuleNotFoundError"):
            ask()
    assert "builtin" in registry and registry["builtin"] is not None
    assert [b.message() for b in broken_plugins() if b.name == name] == [message(group)]
