"""MCAP sink: one run's trajectory, its release and a Foxglove 3-D scene (``trajectory.mcap``).

:mod:`.schema` (the channels' JSON schemas), :mod:`.scene` (Foxglove messages),
:mod:`.writer` (one run's content), :mod:`.pack` (the file, packed in bulk) and
:mod:`.reader` (reading it back, with the ``mcap`` reader). ``foxglove_layout.json`` is a
Foxglove layout for these files (``docs/replay.md``).
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

from .. import BUILTIN_FILES
from .reader import read_release, read_state_series
from .schema import STATE_FIELDS
from .writer import write_mcap_file, write_run


class McapSink:
    """``outputs.sinks: [mcap]``: ``trajectory.mcap``, for Foxglove and the report."""

    name = "mcap"
    file_name = BUILTIN_FILES["mcap"]

    def write(self, path: Path, record) -> None:
        from ..scene import SCENE_FRAMES

        write_mcap_file(
            path,
            record.result,
            record.system,
            run_id=record.run_id,
            study=record.study,
            run_config=record.run_config,
            max_scene_frames=SCENE_FRAMES,
        )

    def is_complete(self, path: Path) -> bool:
        from .reader import is_complete

        return is_complete(path)


#: The Foxglove layout shipped with the package (Import layout from file... in Foxglove).
FOXGLOVE_LAYOUT = files(__package__) / "foxglove_layout.json"

__all__ = [
    "FOXGLOVE_LAYOUT",
    "STATE_FIELDS",
    "McapSink",
    "read_release",
    "read_state_series",
    "write_mcap_file",
    "write_run",
]
