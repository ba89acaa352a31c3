"""Own only what you wrote: the clean-up of leftover run directories removes only what the
project made (a directory with its marker, and in it only its files), never follows a
symbolic link, and names anything else in one warning line.

User files, directories and symbolic links (to files, to directories, dangling) are planted
under ``STUDY/runs/`` of a real study; every command still works and nothing outside the
project's own files is touched.
"""

from __future__ import annotations

import os
from pathlib import Path

import pandas as pd

from pipeline.execution.execute import RUN_MARKER

ARGS = ("+study=fig3", "paths.data=d", "paths.reports=r")


def snapshot(*roots: Path) -> dict[str, tuple]:
    """Every entry under ``roots`` (not following links): its kind and content or target."""
    out = {}
    for root in roots:
        for dirpath, dirnames, filenames in os.walk(root, followlinks=False):
            for name in [*dirnames, *filenames]:
                path = Path(dirpath) / name
                if path.is_symlink():
                    out[str(path)] = ("link", os.readlink(path))
                elif path.is_dir():
                    out[str(path)] = ("dir",)
                else:
                    out[str(path)] = ("file", path.read_bytes())
    return out


def plant(tmp_path: Path, journaled: list[str]) -> tuple[Path, dict[str, Path]]:
    """User things under runs/, and places outside the data directory that links point to."""
    runs = tmp_path / "d/fig3/runs"
    outside = tmp_path / "elsewhere"
    (outside / "dir").mkdir(parents=True)
    (outside / "dir/precious.txt").write_text("keep me")
    (outside / "dir/trajectory.mcap").write_text("a user's file, named as ours")
    (outside / "file.txt").write_text("keep me too")
    (runs / "cafe").mkdir()
    (runs / "cafe/notes.txt").write_text("a user's notes")
    (runs / "0123456789abcdef").mkdir()  # a run id's name, not the project's directory
    (runs / "0123456789abcdef/notes.txt").write_text("mine")
    (runs / "beef").symlink_to(outside / "dir")  # to a directory elsewhere
    (runs / "aaaaaaaaaaaaaaaa").symlink_to(outside / "dir")  # a run id's name, linked
    (runs / "1111111111111111").symlink_to(outside / "file.txt")  # to a file
    (runs / "2222222222222222").symlink_to(tmp_path / "nowhere")  # dangling
    (runs / "3333333333333333").write_text("a file with a run id's name")
    (runs / "notes.txt").write_text("beside the runs")
    (runs / journaled[0] / ".notes.tmp").write_text("a user's, not a temporary file of ours")
    # The project's own leftovers (a killed worker's): these must go.
    mine = {}
    killed = runs / "fedcba9876543210"
    killed.mkdir()
    (killed / RUN_MARKER).write_text("fedcba9876543210\n")
    (killed / "trajectory.mcap").write_bytes(b"half")
    (killed / ".recording.rrd.0123456789abcdef0123456789abcdef.tmp").write_bytes(b"x")
    mine["killed"] = killed
    older = runs / "00000000000000aa"  # an earlier version's (no marker): only its files
    older.mkdir()
    (older / "trajectory.mcap").write_bytes(b"old")
    (older / ".written_by").write_text("x\n")
    mine["older"] = older
    # The project's directory with a user's file added: its files go, the user's stays.
    mixed = runs / "00000000000000bb"
    mixed.mkdir()
    (mixed / RUN_MARKER).write_text("00000000000000bb\n")
    (mixed / "recording.rrd").write_bytes(b"ours")
    (mixed / "my-plot.png").write_bytes(b"theirs")
    (mixed / "trajectory.mcap").symlink_to(outside / "dir/precious.txt")  # not followed
    return outside, mine


def test_cleanup_removes_only_the_projects_own_files(tmp_path, cli):
    first = cli(*ARGS, cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    journaled = list(pd.read_parquet(tmp_path / "d/fig3/metrics.parquet")["run_id"])
    for run_id in journaled:  # the project marks the directories it makes
        assert (tmp_path / "d/fig3/runs" / run_id / RUN_MARKER).is_file()
    outside, mine = plant(tmp_path, journaled)
    runs = tmp_path / "d/fig3/runs"
    journaled_dirs = {runs / r for r in journaled}
    mixed = runs / "00000000000000bb"

    def projects(path: Path) -> bool:
        """A file the project wrote (and may remove or write again)."""
        if any(path.is_relative_to(p) for p in mine.values()):  # its leftovers
            return True
        if path.parent in journaled_dirs and path.name != ".notes.tmp":
            return True
        return path.parent == mixed and path.name in (RUN_MARKER, "recording.rrd")

    def others(entries: dict[str, tuple]) -> dict[str, tuple]:
        return {path: entry for path, entry in entries.items() if not projects(Path(path))}

    before = others(snapshot(runs, outside))
    assert len(before) >= 14

    # A cached command, one that writes every run's files again, and the report.
    commands = (ARGS, (*ARGS, "outputs.sample_dt_s=10"), ("report", "paths.data=d",
                                                           "paths.reports=r"))  # fmt: skip
    for k, args in enumerate(commands):
        out = cli(*args, cwd=tmp_path)
        assert out.returncode == 0, out.stderr
        assert "Traceback" not in out.stderr
        if args[0] != "report":
            warnings = [ln for ln in out.stderr.splitlines() if "did not write" in ln]
            assert len(warnings) == 1, out.stderr  # one line naming everything unexpected
            named = [
                "cafe",
                "beef (a symbolic link)",
                "2222222222222222 (a symbolic link)",
                "1111111111111111 (a symbolic link)",
                "aaaaaaaaaaaaaaaa (a symbolic link)",
                "3333333333333333",
                "notes.txt",
                "0123456789abcdef/",
                "00000000000000bb/",
            ]
            if k == 0:  # its own files gone, the directory is the user's from then on
                named.append("00000000000000bb/ (holds my-plot.png, trajectory.mcap)")
            for name in named:
                assert name in warnings[0], (name, warnings[0])

    after = snapshot(runs, outside)
    for path, entry in before.items():  # nothing of anyone else's touched
        assert after.get(path) == entry, path
    assert not mine["killed"].exists() and not mine["older"].exists()  # the project's went
    assert not (runs / "00000000000000bb/recording.rrd").exists()
    assert (runs / "00000000000000bb/my-plot.png").read_bytes() == b"theirs"
    assert (outside / "dir/precious.txt").read_text() == "keep me"
    assert len(list(runs.glob("*/trajectory.mcap"))) >= len(journaled)


def test_a_link_in_place_of_a_run_directory_is_never_written_through(tmp_path, cli):
    """A run's directory replaced by a link to elsewhere: its files are not written there;
    the run fails for the environment (computed again once the link is gone)."""
    assert cli(*ARGS, cwd=tmp_path).returncode == 0
    run_id = sorted(pd.read_parquet(tmp_path / "d/fig3/metrics.parquet")["run_id"])[0]
    run_dir = tmp_path / "d/fig3/runs" / run_id
    for path in run_dir.iterdir():
        path.unlink()
    run_dir.rmdir()
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    (outside / "precious.txt").write_text("keep me")
    run_dir.symlink_to(outside)
    out = cli(*ARGS, cwd=tmp_path)
    assert out.returncode == 3, out.stderr
    assert "Traceback" not in out.stderr
    assert sorted(p.name for p in outside.iterdir()) == ["precious.txt"]
    row = pd.read_parquet(tmp_path / "d/fig3/metrics.parquet").set_index("run_id").loc[run_id]
    assert (
        row["status_reason"].startswith("environment: ") and "symbolic link" in row["status_reason"]
    )
    run_dir.unlink()
    again = cli(*ARGS, cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    assert (run_dir / "trajectory.mcap").is_file() and not run_dir.is_symlink()
