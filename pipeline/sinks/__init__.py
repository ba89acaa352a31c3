"""Trajectory sinks: where a run's sampled trajectory goes, one file per sink per run.

A sink is one small class with a ``name`` (its key in ``outputs.sinks``), the ``file_name`` it
writes in the run's directory (``data/STUDY/runs/RUN_ID/``), ``write(path, record)``, which
writes that file atomically, and ``is_complete(path)``, which tells a whole file from a
damaged one. Register it in :data:`SINKS`. The worker loops over the configured sinks; the
cache check, the report and replay ask the sinks for their files. The journal records, beside
each run's file sizes, what they are (:func:`files_stamp`: a hash of the sinks' code, and the
trajectory's sampling), and so does a ``.written_by`` file beside them, with the run's id and
each file's size and sha256 (it vouches for those files of that run only): a file written
by a sink since changed, or sampled at another ``outputs.sample_dt_s``, is written again, as
a missing, truncated or replaced one is.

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


def is_whole_file(sink: str, path: Path) -> bool:
    """``SINKS[sink].is_complete(path)``, without importing a built-in sink's SDK (a cached
    study asks it of every recording it keeps: importing the Rerun SDK for it cost a second)."""
    if sink == "rerun":
        from .rrd_file import is_whole

        return is_whole(path)
    if sink == "mcap":
        from .mcap.reader import is_complete

        return is_complete(path)
    return SINKS[sink].is_complete(path)


#: The key of :func:`files_stamp` in a run's journaled ``{file name: bytes}``.
FORMAT_KEY = "#format"
#: The same, beside the files in the run's directory (for the runs a study adds after its
#: sweep, e.g. the extrema of ``outputs.trajectories=extrema:COLUMN``, which the journal
#: does not list).
FORMAT_FILE = ".written_by"


def write_stamp(run_dir: Path, run_id: str, stamp: str, names: Collection[str]) -> None:
    """Write ``.written_by`` in ``run_dir``: the :func:`files_stamp` of its files ``names``,
    with the run's id and each file's size and sha256, so that :func:`written_by` vouches
    for these files of this run only."""
    import json

    from ..files import atomic_write_text

    files = {name: _file_entry(Path(run_dir) / name) for name in names}
    record = {"run_id": run_id, "stamp": stamp, "files": files}
    atomic_write_text(Path(run_dir) / FORMAT_FILE, json.dumps(record, sort_keys=True) + "\n")


def written_by(run_dir: Path) -> str | None:
    """The :func:`files_stamp` of the files of ``run_dir``, or None: not known (no
    ``.written_by``, or one of an older format), another run's (a directory copied or
    renamed), or files that are not those it lists (another size or content)."""
    import json

    try:
        record = json.loads((Path(run_dir) / FORMAT_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(record, dict) or record.get("run_id") != Path(run_dir).name:
        return None
    files, stamp = record.get("files"), record.get("stamp")
    if not isinstance(files, dict) or not files or not isinstance(stamp, str):
        return None
    for name, entry in files.items():
        if _file_entry(Path(run_dir) / str(name)) != entry:
            return None
    return stamp


def _file_entry(path: Path) -> list | None:
    """``[size, sha256]`` of a file, or None when there is none."""
    try:
        with open(path, "rb") as file:
            digest = hashlib.file_digest(file, "sha256").hexdigest()
            return [file.tell(), digest]
    except OSError:
        return None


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
