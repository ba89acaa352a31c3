"""The project documents itself: no file refers outside it, and the README's commands are valid."""

import re
import shlex
from pathlib import Path

import pytest

from pipeline.app import plans_of, split_flags
from pipeline.config.compose import check_overrides, multirun_jobs, normalize_overrides

REPO = Path(__file__).resolve().parent.parent
SKIP_DIRS = {".git", ".venv", "venv", "data", "build", "dist", "__pycache__", ".pytest_cache"}
TEXT_SUFFIXES = {".py", ".md", ".yaml", ".toml", ".json", ".csv", ".txt", ".cfg", ""}


def project_files():
    for path in REPO.rglob("*"):
        parts = set(path.relative_to(REPO).parts)
        if path.is_file() and not parts & SKIP_DIRS and path.suffix in TEXT_SUFFIXES:
            if not any(p.endswith(".egg-info") for p in parts):
                yield path


@pytest.mark.slow
def test_nothing_refers_to_files_outside_the_project():
    # Built from pieces, so that this file, which is checked too, does not name them itself.
    names = ("NOTES" + ".md", "shared" + "/paper", ".." + "/shared")
    outside = re.compile("|".join(re.escape(name) for name in names))
    hits = [
        f"{path.relative_to(REPO)}:{n}"
        for path in project_files()
        for n, line in enumerate(path.read_text(errors="replace").splitlines(), 1)
        if outside.search(line)
    ]
    assert hits == []


def test_the_model_is_documented_in_the_project():
    model = (REPO / "docs/model.md").read_text()
    for section in ("## Frames and signs", "## The equations of motion", "## The release",
                    "## Outcomes of a run", "## Table 1"):  # fmt: skip
        assert section in model
    assert "(docs/model.md)" in (REPO / "README.md").read_text()


def readme_commands() -> list[list[str]]:
    """The study commands of the README's usage block, as argument lists."""
    readme = (REPO / "README.md").read_text()
    block = readme.split("## Usage", 1)[1].split("```bash", 1)[1].split("```", 1)[0]
    commands = []
    for line in block.strip().splitlines():
        args = shlex.split(line, comments=True)
        if not args:
            continue  # a comment line
        assert args[:3] == ["python", "-m", "pipeline"], line
        commands.append(args[3:])
    return commands


STUDY_COMMANDS = [
    c for c in readme_commands() if c and c[0].startswith(("+", "-")) and "--help" not in c
]


@pytest.mark.slow
@pytest.mark.parametrize("args", STUDY_COMMANDS, ids=[" ".join(c) for c in STUDY_COMMANDS])
def test_the_readme_study_commands_plan(args, tmp_path):
    """Each study command of the README composes and validates (nothing is run)."""
    flags, overrides = split_flags(args)
    if flags.hydra:
        return
    check_overrides(overrides, multirun=flags.multirun)
    jobs = multirun_jobs(overrides) if flags.multirun else [overrides]
    for job in jobs:
        job = [o.replace("paths.data=data", f"paths.data={tmp_path}/data") for o in job]
        if not any(o.startswith("paths.data=") for o in job):
            job.append(f"paths.data={tmp_path}/data")
        assert plans_of(normalize_overrides(job))
    assert not (tmp_path / "data").exists()


# -- the documents as a reader sees them -------------------------------------------------------

RENDERED = sorted(
    [
        REPO / "README.md",
        REPO / "data/README.md",
        REPO / "reports/index.md",
        *(REPO / "docs").rglob("*.md"),
    ],
)
FENCE = re.compile(r"^ {0,3}(`{3,}|~{3,})")


def _source_headings(text: str) -> list[str]:
    """The ATX headings of ``text`` as a writer means them: lines that start with ``#``
    outside the fenced blocks, a fence being any line that starts with three backticks or
    tildes (what a writer sees as a fence; CommonMark is stricter, which is the point)."""
    headings, fenced = [], False
    for line in text.splitlines():
        if FENCE.match(line):
            fenced = not fenced
        elif not fenced and re.match(r"^ {0,3}#{1,6} ", line):
            headings.append(line.strip().lstrip("#").strip())
    return headings


def _render(path: Path):
    from markdown_it import MarkdownIt

    return MarkdownIt("commonmark").parse(path.read_text())


@pytest.mark.parametrize("path", RENDERED, ids=[str(p.relative_to(REPO)) for p in RENDERED])
def test_every_heading_renders_as_a_heading(path):
    """A fence closed wrongly (e.g. a closing fence with text after it) turns the rest of a
    document into code: its headings then render as code, not as headings."""
    tokens = _render(path)
    rendered = [tokens[i + 1].content for i, t in enumerate(tokens) if t.type == "heading_open"]
    assert rendered == _source_headings(path.read_text())


@pytest.mark.parametrize("path", RENDERED, ids=[str(p.relative_to(REPO)) for p in RENDERED])
def test_every_fence_closes(path):
    lines = path.read_text().splitlines()
    for token in _render(path):
        if token.type == "fence":
            start, end = token.map
            closing = lines[end - 1].strip() if end - 1 > start else ""
            assert closing and set(closing) <= set(token.markup[0]), (
                f"{path.name}:{start + 1}: the fence opened here is not closed"
            )


def _targets(tokens):
    for token in tokens:
        for child in token.children or []:
            if child.type == "link_open":
                yield child.attrGet("href")
            elif child.type == "image":
                yield child.attrGet("src")


@pytest.mark.parametrize("path", RENDERED, ids=[str(p.relative_to(REPO)) for p in RENDERED])
def test_every_relative_link_and_image_resolves(path):
    missing = []
    for target in _targets(_render(path)):
        if not target or re.match(r"^[a-z][a-z0-9+.-]*:", target) or target.startswith("#"):
            continue  # a URL, or a place in this page
        if not (path.parent / target.split("#")[0]).exists():
            missing.append(target)
    assert missing == []


@pytest.mark.parametrize("path", RENDERED, ids=[str(p.relative_to(REPO)) for p in RENDERED])
def test_math_delimiters_pair_up(path):
    """Equations are Markdown math (``$...$``, ``$$...$$``, as GitHub renders them): in every
    paragraph, heading and table cell, outside code, the dollar signs pair up."""
    unpaired = []
    for token in _render(path):
        if token.type != "inline":
            continue
        text = "".join(c.content for c in token.children or [] if c.type == "text")
        if text.replace("\\$", "").count("$") % 2:
            unpaired.append(f"{path.name}:{token.map[0] + 1 if token.map else '?'}: {text[:60]}")
    assert unpaired == []
