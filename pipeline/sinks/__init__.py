"""Trajectory sinks: where a run's sampled trajectory goes, one file per sink per run.

A sink is one small class with a ``name`` (its key in ``outputs.sinks``), the ``file_name`` it
writes in the run's directory (``data/STUDY/runs/RUN_ID/``), ``write(path, record)``, which
writes that file atomically, and ``is_complete(path)``, which tells a whole file from a
damaged one (the worker asks it of each file it has just written). Register it in
:data:`SINKS`. The worker loops over the configured sinks; the cache check, the report and
replay ask the sinks for their files. The journal records each run's files (their size and
a digest, :func:`file_record`) and what they are (:func:`files_stamp`: a hash of the sinks'
code, and the trajectory's sampling), and so does a ``.written_by`` file beside them: a file
missing, truncated or damaged in place, written by a sink since changed, or sampled at
another ``outputs.sample_dt_s``, is written again (:func:`files_are_intact`). The
``.written_by`` also names its run: a run directory copied or renamed under another run's id
vouches for nothing. No file's format is parsed for it.

==========  =====================  ===========================================
name        file                   for
==========  =====================  ===========================================
mcap        ``trajectory.mcap``    Foxglove; the report reads trajectories here
rerun       ``recording.rrd``      the Rerun viewer (``python -m pipeline replay``)
==========  =====================  ===========================================
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import inspect
import json
from collections.abc import Collection, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import tetherlift as tl
from tetherlift.registry import Registry


@dataclass(frozen=True)
class RunRecord:
    """What a sink gets of a run: its identity, config and result (with a trajectory)."""

    run_id: str
    study: str
    run_config: Mapping[str, Any]  #: the canonical run config (nested)
    system: tl.TetherSystem
    result: tl.RunResult


class Sink(Protocol):
    name: str
    file_name: str

    def write(self, path: Path, record: RunRecord) -> None:
        """Write ``record`` to ``path`` atomically (the file appears whole or not at all)."""
        ...

    def is_complete(self, path: Path) -> bool:
        """``path`` is a whole file of this sink (not truncated, not foreign)."""
        ...


#: Sinks by ``outputs.sinks`` name; third-party ones join through ``tetherlift.sinks``.
SINKS: Registry[Sink] = Registry("sink", "tetherlift.sinks")

#: The default ``outputs.sinks``.
DEFAULT_SINKS = ("mcap", "rerun")


#: The built-in sinks' files, known without importing the sinks: planning a study (and
#: finding it cached) never loads mcap or the Rerun SDK.
BUILTIN_FILES = {"mcap": "trajectory.mcap", "rerun": "recording.rrd"}

# Imported when first used: a sweep without trajectories never loads mcap or the Rerun SDK.
SINKS.register_lazy("mcap", "pipeline.sinks.mcap:McapSink", instance=True)
SINKS.register_lazy("rerun", "pipeline.sinks.rerun_sink:RerunSink", instance=True)


def sink_files(names: tuple[str, ...] | list[str]) -> list[str]:
    """The file names the sinks ``names`` write in a run's directory."""
    return [BUILTIN_FILES.get(name) or SINKS[name].file_name for name in names]


#: The key of :func:`files_stamp` in a run's journaled ``{file name: record}``.
FORMAT_KEY = "#format"
#: The same record, beside the files in the run's directory (for the runs a study adds after
#: its sweep, e.g. the extrema of ``outputs.trajectories=extrema:COLUMN``, which the journal
#: does not list).
FORMAT_FILE = ".written_by"
#: The key of the run's id in ``FORMAT_FILE``.
RUN_KEY = "run_id"
#: The digest a kept file is recorded with (:func:`file_record`).
DIGEST = "blake2b"


def file_record(path: Path) -> dict[str, int | str]:
    """What a written file is recorded as: its size (``bytes``) and a digest of its content
    (BLAKE2b, 128 bits). A kept file is whole when both still match (:func:`is_intact`): a
    truncated file has another size, a file damaged in place another digest, whatever its
    format (no format is parsed for it)."""
    with open(path, "rb") as fh:
        digest = hashlib.file_digest(fh, lambda: hashlib.blake2b(digest_size=16)).hexdigest()
        size = fh.tell()
    return {"bytes": size, DIGEST: digest}


def is_intact(path: Path, recorded: Any) -> bool:
    """Whether ``path`` is the file that ``recorded`` (:func:`file_record`) describes.

    A record without a digest (from a journal written before digests: a bare size) is not
    trusted, whatever the size: the run's files are written again once, with a digest."""
    if not isinstance(recorded, Mapping) or not isinstance(recorded.get(DIGEST), str):
        return False
    try:
        if Path(path).stat().st_size != recorded.get("bytes"):
            return False  # truncated or grown: no need to read it
        return file_record(path)[DIGEST] == recorded[DIGEST]
    except OSError:
        return False


def written_record(run_dir: Path) -> dict[str, Any]:
    """The record beside the files of ``run_dir`` (``{FORMAT_KEY: stamp, name: record}``);
    ``{}`` if there is none. An older ``.written_by`` held the stamp alone: its files have no
    record, and are written again once."""
    try:
        text = (Path(run_dir) / FORMAT_FILE).read_text(encoding="ascii").strip()
    except (OSError, UnicodeDecodeError):
        return {}
    if not text.startswith("{"):
        return {FORMAT_KEY: text}
    try:
        record = json.loads(text)
    except ValueError:
        return {}
    if not isinstance(record, dict) or record.get(RUN_KEY) != Path(run_dir).name:
        return {}  # another run's directory, copied or renamed: it vouches for nothing here
    return record


def written_by(run_dir: Path) -> str | None:
    """The :func:`files_stamp` of the files of ``run_dir``, or None: not known (no
    ``.written_by``, or one of an older format), another run's (a directory copied or
    renamed), or files that are not those it lists (another size or content)."""
    record = written_record(run_dir)
    names = [name for name in record if name not in (FORMAT_KEY, RUN_KEY)]
    stamp = record.get(FORMAT_KEY)
    if not names or not isinstance(stamp, str):
        return None
    return stamp if files_are_intact(run_dir, record, names, stamp) else None


def files_are_intact(
    run_dir: Path, record: Mapping[str, Any], names: Collection[str], stamp: str
) -> bool:
    """Whether the files ``names`` of ``run_dir`` are those ``record`` describes (the
    journal's, or :func:`written_record`'s), written as ``stamp`` says (:func:`files_stamp`)."""
    if record.get(FORMAT_KEY) != stamp:  # other sink code, or other sampling
        return False
    return all(is_intact(Path(run_dir) / name, record.get(name)) for name in names)


@functools.cache
def sink_format(names: tuple[str, ...]) -> str:
    """What the files of the sinks ``names`` are written by: a hash of the sinks' code (for
    the built-in ones, every module of this package, and the versions of ``mcap`` and
    ``rerun-sdk``; for another, its module's source).

    The journal records it beside each run's file sizes: a file written by other code (a
    sink fixed or changed since) is written again, as a missing file is, instead of served.
    Like the model's fingerprint, it never imports the sinks."""
    digest = hashlib.sha256()
    for name in sorted(set(names)):
        digest.update(name.encode() + b"\0")
        if name in BUILTIN_FILES:
            for path in sorted(_PACKAGE_DIR.rglob("*.py")):
                digest.update(path.read_bytes())
            for distribution in ("mcap", "rerun-sdk"):
                digest.update(importlib.metadata.version(distribution).encode())
        else:
            source = inspect.getsourcefile(type(SINKS[name])) or ""
            digest.update(Path(source).read_bytes() if source else name.encode())
    return digest.hexdigest()[:16]


def remove_other_sinks_files(run_dir: Path, kept: Collection[str]) -> None:
    """Remove from ``run_dir`` every sink's file but those ``kept``: another is an older
    command's (of a sink ``outputs.sinks`` has dropped since), which the run's new stamp does
    not describe, and nothing may read it as this run's."""
    for name in sink_files(list(SINKS)):
        if name not in kept:
            (Path(run_dir) / name).unlink(missing_ok=True)


def files_stamp(names: tuple[str, ...] | list[str], sample_dt_s: float) -> str:
    """What a run's files are: written by the sinks ``names`` (:func:`sink_format`) from a
    trajectory sampled every ``sample_dt_s`` seconds. A cached run whose files have another
    stamp is written again: asked for 1 s samples, a user must not be given the 5 s ones of
    an earlier command."""
    return f"{sink_format(tuple(names))}@{float(sample_dt_s)!r}"


_PACKAGE_DIR = Path(__file__).resolve().parent
