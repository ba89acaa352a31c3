"""The files of ``conf/`` that decide a study's numbers, by digest, read without Hydra.

When a study is planned, the table's provenance records whether its config is the paper's
(:func:`pipeline.config.compose.paper_configuration`) together with :func:`study_sources_digest`
of the files that configuration was composed from. The report compares that digest with
the files' as they are now: data computed before a study file was edited are not called the
paper's, and the report never composes a config to tell.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from .schema import SECTIONS

CONF_DIR = Path(__file__).resolve().parents[2] / "conf"


def study_sources(study: str, conf_dir: Path = CONF_DIR) -> list[Path]:
    """The files ``+study=STUDY`` is composed from that can change its numbers: the
    defaults list, the study's file, and every option of the run sections' groups."""
    conf_dir = Path(conf_dir)
    groups = [conf_dir / name for name in SECTIONS if (conf_dir / name).is_dir()]
    options = sorted(p for group in groups for p in group.glob("*.yaml"))
    return [conf_dir / "config.yaml", conf_dir / "study" / f"{study}.yaml", *options]


def study_sources_digest(study: str, conf_dir: Path = CONF_DIR) -> str:
    """sha256 over :func:`study_sources` (names and bytes; a file that is not there counts
    as absent, a plug-in's study, say)."""
    digest = hashlib.sha256()
    for path in study_sources(study, conf_dir):
        name = path.relative_to(conf_dir).as_posix()
        data = path.read_bytes() if path.is_file() else None
        digest.update(f"{name}\0{-1 if data is None else len(data)}\0".encode())
        digest.update(data or b"")
    return digest.hexdigest()
