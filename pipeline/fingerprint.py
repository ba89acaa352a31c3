"""The model's fingerprint: what a run's numbers depend on besides its config.

A run id hashes the run config together with this fingerprint: the source of every module of
the physics package, the engine with its library's version, and the source of a third-party
scheme's module. Any edit to the physics, a new heyoka or SciPy, or a changed plug-in gives
new run ids, so no cached row computed by other code is ever reused. (A comment edit in the
physics also recomputes; a stale number is worse than a recomputed one.)
"""

from __future__ import annotations

import functools
import hashlib
import inspect
import subprocess
from pathlib import Path

import tetherlift as tl

PACKAGE_DIR = Path(tl.__file__).resolve().parent


def _hash_files(paths: list[Path], root: Path) -> str:
    digest = hashlib.sha256()
    for path in sorted(paths):
        digest.update(str(path.relative_to(root)).encode() + b"\0")
        digest.update(path.read_bytes() + b"\0")
    return digest.hexdigest()


@functools.cache
def package_fingerprint() -> str:
    """sha256 of the physics package's sources (every ``tetherlift/**/*.py``)."""
    return _hash_files(list(PACKAGE_DIR.rglob("*.py")), PACKAGE_DIR)


@functools.cache
def model_fingerprint(engine: str | None, scheme_type: type | None) -> str:
    """The fingerprint of runs on ``engine`` (None: no integration) with ``scheme_type``."""
    parts = [package_fingerprint()]
    if engine is not None:
        parts.append(tl.ENGINES[engine].version())
    if scheme_type is not None:
        source = inspect.getsourcefile(scheme_type)
        if source is not None and not Path(source).resolve().is_relative_to(PACKAGE_DIR):
            parts.append(_hash_files([Path(source).resolve()], Path(source).resolve().parent))
    return hashlib.sha256("|".join(parts).encode()).hexdigest()[:16]


@functools.cache
def source_tree() -> dict[str, object]:
    """The checkout the code runs from: its commit and whether the code differs from it
    (``dirty``: uncommitted changes to the package, the pipeline or the configs)."""
    root = PACKAGE_DIR.parent

    def git(*args: str) -> str | None:
        try:
            out = subprocess.run(
                ["git", *args], cwd=root, capture_output=True, text=True, timeout=10, check=True
            )
        except (OSError, subprocess.SubprocessError):
            return None
        return out.stdout

    commit = git("rev-parse", "HEAD")
    if commit is None:
        return {"git_commit": None, "dirty": None}
    status = git("status", "--porcelain", "--", "tetherlift", "pipeline", "conf")
    return {"git_commit": commit.strip(), "dirty": bool(status and status.strip())}
