"""Open a run's Rerun recording: in the viewer if there is a display, else say how.

``python -m pipeline.replay TARGET [--data-dir DIR]``, where ``TARGET`` is a run id (found as
``DIR/*/runs/RUN_ID/recording.rrd``), an ``.rrd`` file or a run directory.
"""

from __future__ import annotations

import argparse
import glob
import os
import shlex
import shutil
import subprocess
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

from .sinks import SINKS

RECORDING_NAME = SINKS["rerun"].file_name


class ReplayError(LookupError):
    """The target names no recording."""


def find_recording(target: str, data_dir: Path) -> Path:
    """The ``.rrd`` file that ``target`` names.

    Parameters
    ----------
    target : str
        An ``.rrd`` file, a run directory holding ``recording.rrd``, or a run id.
    data_dir : pathlib.Path
        The data root, searched as ``data_dir/*/runs/RUN_ID/recording.rrd`` for a run id.

    Returns
    -------
    pathlib.Path
        The recording.

    Raises
    ------
    ReplayError
        If there is no such recording, or the run id matches several.
    """
    path = Path(target)
    if path.is_file() and path.suffix == ".rrd":
        return path
    if path.is_dir():
        if (path / RECORDING_NAME).is_file():
            return path / RECORDING_NAME
        raise ReplayError(f"no {RECORDING_NAME} in {path}")
    pattern = Path(glob.escape(str(data_dir))) / "*" / "runs" / glob.escape(target) / RECORDING_NAME
    matches = sorted(Path(p) for p in glob.glob(str(pattern)))
    if len(matches) == 1:
        return matches[0]
    if matches:
        found = ", ".join(str(m) for m in matches)
        raise ReplayError(f"run id {target!r} is in several studies ({found}); pass a path")
    raise ReplayError(
        f"no recording for {target!r}: not an .rrd file, a run directory or a run id in {data_dir}"
    )


def has_display(environ: Mapping[str, str] | None = None, platform: str | None = None) -> bool:
    """Whether a viewer window can open: macOS, Windows, or ``DISPLAY``/``WAYLAND_DISPLAY`` set."""
    environ = os.environ if environ is None else environ
    platform = sys.platform if platform is None else platform
    if platform == "darwin" or platform.startswith("win"):
        return True
    return bool(environ.get("DISPLAY") or environ.get("WAYLAND_DISPLAY"))


def viewer_command(path: Path) -> list[str]:
    """The command that opens ``path`` in the Rerun viewer: ``rerun PATH``.

    ``rerun`` if it is on ``PATH``, else the one next to this Python, else ``python -m rerun``.
    """
    if shutil.which("rerun"):
        return ["rerun", str(path)]
    beside = Path(sys.executable).with_name("rerun")
    if beside.is_file():
        return [str(beside), str(path)]
    return [sys.executable, "-m", "rerun", str(path)]


def replay(target: str, data_dir: Path) -> int:
    """Open a run's recording in the Rerun viewer, or print its path and the command.

    Parameters
    ----------
    target : str
        A run id, an ``.rrd`` file or a run directory (see :func:`find_recording`).
    data_dir : pathlib.Path
        The data root.

    Returns
    -------
    int
        0 on success (viewer started, or path and command printed); 2 if ``target`` names no
        recording, 1 if the viewer cannot start (a one-line error on stderr).
    """
    try:
        path = find_recording(target, Path(data_dir))
    except ReplayError as exc:
        print(f"replay: {exc}", file=sys.stderr)
        return 2
    command = viewer_command(path)
    if has_display():
        try:
            subprocess.Popen(command, start_new_session=True)
        except OSError as exc:
            print(
                f"replay: cannot start the viewer ({exc}); run: {shlex.join(command)}",
                file=sys.stderr,
            )
            return 1
        print(f"opening {path} in the Rerun viewer")
        return 0
    print(path)
    print(f"no display; open it with: {shlex.join(command)}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``python -m pipeline.replay TARGET [--data-dir DIR]``."""
    parser = argparse.ArgumentParser(prog="python -m pipeline.replay", description=__doc__)
    parser.add_argument("target", help="run id, .rrd file or run directory")
    parser.add_argument("--data-dir", type=Path, default=Path("data"), help="data root")
    args = parser.parse_args(argv)
    return replay(args.target, args.data_dir)


if __name__ == "__main__":
    sys.exit(main())
