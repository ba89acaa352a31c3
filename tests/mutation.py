"""Mutation testing of the modules that state results: ``python -m tests.mutation``.

mutmut (``[tool.mutmut]`` in ``pyproject.toml``) mutates the functions named in
``[tool.tetherlift.mutation.targets]`` one small change at a time (an operator, a constant, a
comparison, an argument dropped) and runs, for each mutant, the fast tests that call the
function it changed. A mutant no test fails on "survives": either a test is missing or the
change does not change what the code computes (an equivalent mutant). The run is niced and
uses the machine's two cores; results are kept in ``mutants/`` (git-ignored), and the
score of each module and every survivor are written into ``docs/testing.md``.

Usage::

    python -m tests.mutation                       # the whole scope, then docs/testing.md
    python -m tests.mutation 'tetherlift.orbit.*'  # only these mutants (mutmut's names)
    python -m tests.mutation --survivors           # again the mutants not detected yet
    python -m tests.mutation --only tetherlift/tension.py   # one module (repeatable)
    python -m tests.mutation --report              # docs/testing.md from the kept results

``--only MODULE`` (a target's path or its dotted name) narrows a run, ``--survivors`` and
``--report`` to that module: its row and its survivors in ``docs/testing.md`` are written
anew, every other module's are kept as the last run that covered it left them. Each row
gives the module's score before (the one the document held) and after this run.

``mutmut show NAME`` prints one mutant's diff; ``mutmut apply NAME`` writes it into the
source tree (undo with ``git checkout``).
"""

from __future__ import annotations

import argparse
import ast
import fnmatch
import json
import os
import resource
import sys
import time
import tomllib
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "testing.md"
BEGIN = "<!-- mutation results: written by python -m tests.mutation -->"
END = "<!-- end of mutation results -->"
CLASS_SEP = "ǁ"  # mutmut's separator in the mangled name of a method


def fail(message: str) -> None:
    print(f"error: {message}", file=sys.stderr)
    raise SystemExit(2)


def targets() -> dict[str, list[str]]:
    """``[tool.tetherlift.mutation.targets]``, checked: every file exists and every function
    it names is defined there (a moved module or a renamed function is said, not skipped)."""
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())
    table = data.get("tool", {}).get("tetherlift", {}).get("mutation", {}).get("targets")
    if not table:
        fail("pyproject.toml: [tool.tetherlift.mutation.targets] is missing or empty")
    for path, functions in table.items():
        source = ROOT / path
        if not source.is_file():
            fail(f"[tool.tetherlift.mutation.targets] {path!r}: no such file")
        defined = _defined(source)
        for name in functions:
            if name != "*" and name not in defined:
                fail(f"[tool.tetherlift.mutation.targets] {path!r}: no function {name!r}")
    return table


def _defined(source: Path) -> set[str]:
    """Top-level functions and methods (``Class.method``) of a module."""
    tree = ast.parse(source.read_text())
    names = set()
    for node in tree.body:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            names.add(node.name)
        elif isinstance(node, ast.ClassDef):
            for item in node.body:
                if isinstance(item, ast.FunctionDef | ast.AsyncFunctionDef):
                    names.add(f"{node.name}.{item.name}")
    return names


def module_of(path: str) -> str:
    return path.removesuffix(".py").replace("/", ".")


def patterns(table: dict[str, list[str]]) -> dict[str, list[str]]:
    """mutmut's mutant-name globs of each target file."""
    out = {}
    for path, functions in table.items():
        module = module_of(path)
        globs = []
        for name in functions:
            if name == "*":
                globs.append(f"{module}.*")
                continue
            cls, _, method = name.rpartition(".")
            mangled = f"x{CLASS_SEP}{cls}{CLASS_SEP}{method}" if cls else f"x_{name}"
            globs.append(f"{module}.{mangled}__mutmut_*")
        out[path] = globs
    return out


def run_mutmut(table: dict[str, list[str]], globs: list[str]) -> None:
    """``mutmut run GLOBS`` in this process, with only the target files mutated."""
    os.chdir(ROOT)
    from mutmut.configuration import config

    config().only_mutate = list(table)  # mutmut's file filter, from the one list of targets
    from mutmut.__main__ import cli

    try:
        cli(["run", "--max-children", "2", *globs], standalone_mode=False)
    except SystemExit as exc:
        if exc.code not in (0, None):
            raise


def results(table: dict[str, list[str]]) -> dict[str, dict[str, str]]:
    """``{path: {mutant: status}}`` of the targeted mutants, from mutmut's kept results."""
    from mutmut.stats import status_by_exit_code

    globs = patterns(table)
    out = {}
    for path in table:
        meta = ROOT / "mutants" / f"{path}.meta"
        codes = json.loads(meta.read_text())["exit_code_by_key"] if meta.exists() else {}
        out[path] = {
            name: status_by_exit_code[code]
            for name, code in sorted(codes.items())
            if any(fnmatch.fnmatchcase(name, g) for g in globs[path])
        }
    return out


def changed_lines(name: str, path: str) -> str:
    """The line a mutant changes, as ``old`` → ``new``."""
    from mutmut.mutation.diff_apply import get_diff_for_mutant

    diff = get_diff_for_mutant(name, path=ROOT / "mutants" / path).splitlines()
    old = [line[1:].strip() for line in diff if line.startswith("-") and not line.startswith("---")]
    new = [line[1:].strip() for line in diff if line.startswith("+") and not line.startswith("+++")]
    return f"`{' '.join(old)}` → `{' '.join(new)}`"


DETECTED = ("killed", "timeout", "segfault")
UNDETECTED = ("survived", "no tests")
HEADER = (
    "| module | mutants | killed | of them by timeout | survived | no test | not run "
    "| score before | score after |"
)
COLUMNS = [c.strip() for c in HEADER.strip("|").split("|")]


def _score(killed: int, n: int) -> str:
    return f"{100 * killed / n:.1f} %" if n else "–"


def previous(text: str) -> tuple[dict[str, dict[str, str]], dict[str, list[str]]]:
    """The rows (``{path: {column: cell}}``) and survivor lines (``{module: [line]}``) of the
    results block in ``text``. A block written before the "score before" and "not run"
    columns existed has a single "score", the one before this run."""
    if BEGIN not in text or END not in text:
        return {}, {}
    block = text.partition(BEGIN)[2].partition(END)[0]
    rows, lines, columns = {}, {}, None
    for line in block.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("| module |"):
            columns = ["score after" if c == "score" else c for c in cells]
        elif line.startswith("| `") and columns:
            rows[cells[0].strip("`")] = dict(zip(columns, cells, strict=True))
        elif line.startswith("- `"):
            name = line[3:].partition("`")[0]
            lines.setdefault(name.partition(".x")[0], []).append(line)
    return rows, lines


def markdown(
    found: dict[str, dict[str, str]],
    cpu_s: float | None,
    wall_s: float | None,
    before: tuple[dict[str, dict[str, str]], dict[str, list[str]]] = ({}, {}),
) -> str:
    """The results block: one row per target, in ``[tool.tetherlift.mutation.targets]``'s
    order. ``found`` holds the modules of this run (computed from mutmut's results); the
    others keep their row and survivors from ``before`` (the document's block)."""
    rows_before, lines_before = before
    lines = [HEADER, "| --- |" + " ---: |" * (len(COLUMNS) - 1)]
    total, unknown = Counter(), False
    left = []
    for path in targets():
        old = rows_before.get(path, {})
        if path not in found:
            if not old:
                continue
            cells = [old.get(c, "–") for c in COLUMNS[1:]]
            lines.append(f"| `{path}` | " + " | ".join(cells) + " |")
            for key, cell in zip(COLUMNS[1:7], cells, strict=False):
                if cell.isdigit():
                    total[key] += int(cell)
                else:
                    unknown = True
            left += lines_before.get(module_of(path), [])
            continue
        statuses = found[path]
        count = Counter(statuses.values())
        killed = sum(count[s] for s in DETECTED)
        n = len(statuses) - count["not checked"]
        cells = [n, killed, count["timeout"], count["survived"], count["no tests"],
                 count["not checked"]]  # fmt: skip
        total.update(dict(zip(COLUMNS[1:7], cells, strict=True)))
        was = old.get("score after", "–")
        lines.append(f"| `{path}` | " + " | ".join(map(str, cells))
                     + f" | {was} | {_score(killed, n)} |")  # fmt: skip
        left += [f"- `{name}` ({status}): {changed_lines(name, path)}"
                 for name, status in statuses.items() if status in UNDETECTED]  # fmt: skip
    score = _score(total["killed"], total["mutants"])
    not_run = "–" if unknown else str(total["not run"])
    lines.append(f"| **all** | {total['mutants']} | {total['killed']} | "
                 f"{total['of them by timeout']} | {total['survived']} | {total['no test']} | "
                 f"{not_run} | | **{score}** |")  # fmt: skip
    if cpu_s is not None:
        ran = ", ".join(f"`{path}`" for path in found)
        lines += ["", f"The last run ({ran}) took {cpu_s / 60:.1f} CPU minutes ({wall_s / 60:.1f} "
                      "minutes of wall clock on two shared cores, niced)."]  # fmt: skip
    lines += ["", f"Mutants no test detects ({len(left)}):" if left else "No mutant survives."]
    if left:
        lines.append("")
    lines += left
    return "\n".join(lines)


def write_doc(block: str) -> None:
    text = DOC.read_text() if DOC.exists() else f"{BEGIN}\n{END}\n"
    if BEGIN not in text or END not in text:
        fail(f"{DOC.relative_to(ROOT)}: the markers {BEGIN!r} and {END!r} are missing")
    head, _, rest = text.partition(BEGIN)
    _, _, tail = rest.partition(END)
    DOC.write_text(f"{head}{BEGIN}\n{block}\n{END}{tail}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m tests.mutation",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("mutants", nargs="*", help="only these mutants (mutmut's name globs)")
    parser.add_argument("--report", action="store_true", help="no run: write the kept results")
    parser.add_argument(
        "--only",
        action="append",
        metavar="MODULE",
        help="only this target module (its path or dotted name; repeatable)",
    )
    parser.add_argument(
        "--survivors", action="store_true", help="run again only the mutants not detected yet"
    )
    args = parser.parse_args(argv)
    table = targets()
    if args.only:
        by_name = {module_of(path): path for path in table}
        unknown = [m for m in args.only if m not in table and m not in by_name]
        if unknown:
            fail(f"--only {unknown[0]!r}: not a target in [tool.tetherlift.mutation.targets]")
        chosen = {by_name.get(m, m) for m in args.only}
        table = {path: fns for path, fns in table.items() if path in chosen}
    globs = [g for gs in patterns(table).values() for g in gs]
    cpu_s = wall_s = None
    if args.survivors:
        # Each name as a glob matching only itself: mutmut looks a plain name's function up
        # among those with tests, and a "no tests" mutant's function has none.
        args.mutants = [f"{name[:-1]}[{name[-1]}]" for statuses in results(table).values()
                        for name, status in statuses.items() if status in UNDETECTED]  # fmt: skip
        if not args.mutants:
            args.report = True
    if not args.report:
        os.nice(19)  # the machine's cores are shared
        os.environ.setdefault("TETHERLIFT_CACHE", str(ROOT / "mutants" / ".cache-tl"))
        start, t0 = _cpu_s(), time.monotonic()
        run_mutmut(table, args.mutants or globs)
        cpu_s, wall_s = _cpu_s() - start, time.monotonic() - t0
    os.chdir(ROOT)
    # Named mutants alone are a look at them; with --only, the module's row is written from
    # all its kept results (those not run counted as such).
    whole = not args.mutants or args.survivors or bool(args.only)
    before = previous(DOC.read_text()) if DOC.exists() else ({}, {})
    block = markdown(results(table), cpu_s if whole else None, wall_s, before)
    print(block)
    if whole:
        write_doc(block)
    return 0


def _cpu_s() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


if __name__ == "__main__":
    raise SystemExit(main())
