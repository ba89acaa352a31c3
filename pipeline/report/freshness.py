"""What a report was built from, and whether it still is: freshness by content, not by clock.

A build of the report writes, last, ``.manifest.json`` in its directory: the digests (sha256)
of every metrics table it read (with their paths), of every other file it read (the
trajectories of Figs. 3-4, the optimizer's ``best.json``), of every file of the report it
left, and the fingerprint of the code that drew it (:func:`code_fingerprint`). The report is
up to date (:func:`is_current`) when all of those are what they would be now: another data
directory's report in a shared ``paths.reports``, a table written again with the same
modification time, an edited report module, a figure edited or deleted: each is a rebuild.

Light on purpose: a command that finds its study cached asks :func:`is_current` and must not
load pandas or matplotlib for it. Tables are hashed whole, not by their footers: an edit
inside a page leaves a footer as it was.
"""

from __future__ import annotations

import glob
import hashlib
import json
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from ..config.sources import CONF_DIR
from .studies import report_studies

#: The manifest's name in the report directory (git-ignored in the committed ``reports/``).
MANIFEST = ".manifest.json"
#: The manifest's layout; another one is not read (the report is rebuilt).
FORMAT = 1
#: The report's own files besides each study's (``STUDY.*``, ``STUDY_*``).
INDEX_FILES = ("claims.json", "index.md")

_PACKAGE = Path(__file__).resolve().parent.parent  # pipeline/
_SOURCES = (_PACKAGE, _PACKAGE.parent / "tetherlift", CONF_DIR)
#: Distributions whose code draws or computes part of the report.
_DISTRIBUTIONS = ("matplotlib", "numpy", "pandas", "pyarrow", "scipy", "SALib")


def metrics_path(data_dir: Path, study: str) -> Path:
    return Path(data_dir) / study / "metrics.parquet"


def column_names(data_dir: Path, study: str) -> list[str] | None:
    """The columns of the study's metrics table, from its footer (nothing of the table is
    read); ``None`` when there is no table or it has no rows."""
    import pyarrow.parquet as pq

    path = metrics_path(data_dir, study)
    if not path.is_file():
        return None
    with pq.ParquetFile(path) as file:
        return file.schema_arrow.names if file.metadata.num_rows else None


def has_rows(data_dir: Path, study: str) -> bool:
    """Whether the study's metrics table exists and has a row (a damaged one counts: reading
    it says why)."""
    try:
        return column_names(data_dir, study) is not None
    except (OSError, ValueError):
        return True


def studies_with_data(data_dir: Path) -> list[str]:
    return [s for s in report_studies() if has_rows(data_dir, s)]


def file_digest(path: Path) -> str | None:
    """sha256 of the file's bytes, or None when there is none (a missing file is a state
    too: a trajectory that appears later makes the report stale)."""
    try:
        with open(path, "rb") as file:
            return hashlib.file_digest(file, "sha256").hexdigest()
    except (FileNotFoundError, NotADirectoryError, IsADirectoryError):
        return None


def table_digests(data_dir: Path, studies: Iterable[str]) -> dict[str, dict[str, str | None]]:
    """``{study: {"path": ..., "sha256": ...}}`` of the studies' metrics tables (the whole
    file hashed: a table damaged or rewritten behind an unchanged footer differs too)."""
    out = {}
    for study in studies:
        path = metrics_path(data_dir, study).resolve()
        out[study] = {"path": str(path), "sha256": file_digest(path)}
    return out


def code_fingerprint() -> str:
    """A digest of the code a report is drawn by: every source file of ``pipeline/`` and
    ``tetherlift/``, every file of ``conf/`` (the studies' configurations decide what the
    report calls the paper's), and the versions of the libraries that compute and draw."""
    digest = hashlib.sha256()
    for root in _SOURCES:
        paths = root.rglob("*") if root == CONF_DIR else root.rglob("*.py")
        for path in sorted(p for p in paths if p.is_file() and "__pycache__" not in p.parts):
            data = path.read_bytes()
            digest.update(f"{path.relative_to(root.parent)}\0{len(data)}\0".encode())
            digest.update(data)
    for name in _DISTRIBUTIONS:
        digest.update(f"{name}={_version(name)}\0".encode())
    return digest.hexdigest()


def _version(name: str) -> str:
    """The installed version of distribution ``name``: from the name of its ``*.dist-info``
    beside its package (found without importing it, and without the scan of every path
    entry that ``importlib.metadata`` makes for each name), else from importlib.metadata."""
    import importlib.util
    from importlib.metadata import PackageNotFoundError, version

    spec = importlib.util.find_spec(name)
    if spec is not None and spec.origin:
        site = Path(spec.origin).resolve().parent.parent
        infos = list(site.glob(f"{glob.escape(name.lower())}-*.dist-info"))
        if len(infos) == 1:
            return infos[0].name[len(name) + 1 : -len(".dist-info")]
    try:
        return version(name)
    except PackageNotFoundError:
        return ""


def report_files(reports_dir: Path) -> list[str]:
    """The names of the report's files in ``reports_dir``: the index, the claims, and each
    study's (its name, then a dot or an underscore: ``fig5.png``, ``fig5_extrema.csv``)."""
    reports_dir = Path(reports_dir)
    names = [n for n in INDEX_FILES if (reports_dir / n).is_file()]
    for study in report_studies():
        stem = glob.escape(study)
        for pattern in (f"{stem}.*", f"{stem}_*"):
            names += [p.name for p in reports_dir.glob(pattern) if p.is_file()]
    return sorted(set(names))


def read(reports_dir: Path) -> dict[str, Any] | None:
    """The manifest of ``reports_dir``, or None (none, damaged, or of another layout)."""
    try:
        manifest = json.loads((Path(reports_dir) / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        return None
    keys = ("code", "data_dir", "tables", "rendered", "inputs", "files")
    return manifest if all(k in manifest for k in keys) else None


def drawn(tables: Mapping[str, Any], study: str, code: str) -> dict[str, Any]:
    """What a study's figures and files are drawn from: its table and the code."""
    return {"table": tables[study], "code": code}


def is_current(data_dir: Path, reports_dir: Path, studies: Iterable[str]) -> bool:
    """Whether the report in ``reports_dir`` is what a build of ``studies`` from ``data_dir``
    would make now: the same code, the same tables (every study with data: the claims and
    the index cover them all), each study's files drawn from its table as it is, every other
    file read unchanged, and the report's files as the build left them."""
    manifest = read(reports_dir)
    if manifest is None:
        return False
    code = code_fingerprint()
    if manifest["code"] != code or manifest["data_dir"] != str(Path(data_dir).resolve()):
        return False
    tables = table_digests(data_dir, studies_with_data(data_dir))
    if manifest["tables"] != tables:
        return False
    rendered = manifest["rendered"]
    for study in tables:
        entry = rendered.get(study)
        must = study in studies  # this job's studies are drawn; another with data, if it was
        if (must or entry is not None) and entry != drawn(tables, study, code):
            return False
    for study in tables:
        for path, digest in (manifest["inputs"].get(study) or {}).items():
            if file_digest(Path(path)) != digest:
                return False
    files = manifest["files"]
    if sorted(files) != report_files(reports_dir):
        return False
    return all(file_digest(Path(reports_dir) / name) == d for name, d in files.items())
