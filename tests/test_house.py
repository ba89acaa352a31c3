"""The house rules, swept over every file of the project's code (read, not run).

- the physics core (``tetherlift/``) imports nothing of the pipeline and no I/O library;
- no two modules import each other, however indirectly (imports inside functions count);
- the pipeline's layers import downwards only, as the folders say (:data:`LAYERS`): the
  configuration, the store, the sinks, the study kinds, the execution and the report, the
  commands above them all;
- comments and docstrings say why, not how long: no measured time or memory (those are the
  benchmark's output and ``docs/performance.md``).
"""

from __future__ import annotations

import ast
import functools
import io
import itertools
import re
import tokenize
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("tetherlift", "pipeline")

#: The pipeline's layers, lowest first: a module may import its own layer and those below.
#: A folder is one layer (its modules are named by prefix); ``tetherlift`` is below them all.
LAYERS = (
    ("pipeline.errors", "pipeline.files"),
    ("pipeline.config",),
    ("pipeline.store",),
    ("pipeline.sinks",),
    ("pipeline.studies",),
    ("pipeline.execution", "pipeline.report"),
    ("pipeline.replay", "pipeline.bench"),
    ("pipeline.app",),
    ("pipeline.__main__",),
)
#: What the physics core must never import (the brief: pure functions, no I/O).
NOT_IN_THE_CORE = ("pipeline", "hydra", "omegaconf", "mcap", "rerun", "pyarrow", "pandas", "dask")


def modules() -> dict[str, Path]:
    """Dotted name -> file, for every module of the project's packages."""
    found = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            found[".".join(parts)] = path
    return found


def imports(name: str, path: Path) -> set[str]:
    """The absolute names ``name`` imports anywhere in its file (a function's body too)."""
    is_package = path.name == "__init__.py"
    package = name if is_package else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                stem = ".".join(base + ([node.module] if node.module else []))
            else:
                stem = node.module or ""
            out.add(stem)
            out.update(f"{stem}.{alias.name}" for alias in node.names)
    return out


@functools.cache
def graph() -> dict[str, set[str]]:
    """Module -> the project's modules it imports (a name resolved to its module)."""
    mods = modules()
    edges = {}
    for name, path in mods.items():
        targets = set()
        for target in imports(name, path):
            while target and target not in mods:
                target = target.rpartition(".")[0]
            if target and target != name:
                targets.add(target)
        edges[name] = targets
    return edges


def circles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm).

    A package's ``__init__`` is left out of the graph: importing ``a.b`` runs ``a/__init__``
    first whatever ``a.b`` imports, so a package that hands on its modules' names would
    close a loop with each of them that is no loop of the code."""
    inits = {n for n, p in modules().items() if p.name == "__init__.py"}
    edges = {n: {t for t in ts if t not in inits} for n, ts in edges.items() if n not in inits}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return found


def layer_of(name: str) -> int | None:
    if name.split(".")[0] == "tetherlift":
        return -1
    for level, prefixes in enumerate(LAYERS):
        if any(name == p or name.startswith(p + ".") for p in prefixes):
            return level
    return None


def test_the_physics_core_imports_no_pipeline_and_no_io_library():
    bad = [
        f"{name}: {target}"
        for name, path in modules().items()
        if name.split(".")[0] == "tetherlift"
        for target in sorted(imports(name, path))
        if target.split(".")[0] in NOT_IN_THE_CORE
    ]
    assert not bad


def test_no_module_imports_itself_through_others():
    assert circles(graph()) == []


def test_the_layers_import_downwards_only():
    edges = graph()
    unplaced = [n for n in edges if n.startswith("pipeline.") and layer_of(n) is None]
    assert not unplaced, "a module of no layer: add it to LAYERS"
    upward = [
        f"{source} -> {target}"
        for source, targets in sorted(edges.items())
        for target in sorted(targets)
        if "pipeline" not in (source, target) and layer_of(target) > layer_of(source)
    ]
    assert not upward


def test_the_sweeps_find_what_they_look_for(tmp_path):
    """Each check above, given the fault it looks for (the house itself has none)."""
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert layer_of("pipeline.store.journal") < layer_of("pipeline.report.build")
    assert layer_of("tetherlift.tension") < layer_of("pipeline.errors")
    (tmp_path / "m.py").write_text("def f():\n    from ..store import journal\n")
    assert "pipeline.store.journal" in imports("pipeline.report.m", tmp_path / "m.py")
    assert measured("# 16 lanes took 0.78-0.83x the CPU time") and measured("(0.2-0.4 s)")
    assert measured("about 7 ms each here") and measured("took 1.16 GB")
    assert not measured("a 2 MB tmpfs") and not measured("JOURNAL_EVERY_S, in s")


# -------------------------------------------------------------- comments say why, not when
#: A measured time: a number with a unit of time below a second, or any number of seconds
#: beside what measured it; a measured memory beside its verb. A size that is a design choice
#: ("blocks of 2 MB") is no measurement.
_MEASURED = re.compile(
    r"\b\d[\d.,]*\s?(?:-|to|against)?\s?\d*[\d.,]*\s?(?:ms|us|µs|ns)\b"
    r"|\(\d[\d.,]*(?:-\d[\d.,]*)?\s?s\)"
    r"|\b(?:took|takes|costs?|spent|grew|used)\b.{0,60}?\b\d[\d.,]*(?:-\d[\d.,]*)?\s?(?:s|seconds?|min|minutes?"
    r"|x|×|times|[kKMG]i?B)\b"
    r"|\b\d[\d.,]*\s?(?:s|seconds?)\s(?:a|per)\s(?:process|command|call)\b"
    r"|\bmedians? of \d"
)


def measured(text: str) -> bool:
    return bool(_MEASURED.search(text))


def prose(path: Path):
    """``(line, text)`` of every comment and docstring of ``path`` (attribute docstrings
    too: a string right after an assignment)."""
    source = path.read_text()
    for token in tokenize.generate_tokens(io.StringIO(source).readline):
        if token.type == tokenize.COMMENT:
            yield token.start[0], token.string
    for node in ast.walk(ast.parse(source)):
        body = getattr(node, "body", None)
        if not isinstance(body, list):
            continue
        documented = isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef)
        strings = [body[0]] if documented else []
        assigned = ast.Assign | ast.AnnAssign
        strings += [b for a, b in itertools.pairwise(body) if isinstance(a, assigned)]
        for s in strings:
            if isinstance(s, ast.Expr) and isinstance(s.value, ast.Constant):
                if isinstance(s.value.value, str):
                    for i, line in enumerate(s.value.value.splitlines()):
                        yield s.lineno + i, line


@pytest.mark.parametrize("package", [*PACKAGES, "examples"])
def test_no_comment_or_docstring_states_a_measured_time(package):
    found = [
        f"{path.relative_to(ROOT)}:{line}: {text.strip()}"
        for path in sorted((ROOT / package).rglob("*.py"))
        for line, text in prose(path)
        if measured(text)
    ]
    assert not found
