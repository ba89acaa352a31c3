"""The failpoint shim itself: it fails the calls the libraries make (pyarrow's C++ writer,
SQLite), fails only under its directory, counts per process, and sees every write-family
system call the kernel sees there (``strace -f -y``, where strace is installed)."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import textwrap
from collections import Counter
from pathlib import Path

import pytest
from fault_harness import run

pytestmark = pytest.mark.harness


def python(shim: Path, code: str, directory: Path, report: Path, **env: str):
    """``code`` in a fresh interpreter with the shim, counting under ``directory``."""
    report.mkdir(exist_ok=True)
    full = {
        **{k: v for k, v in os.environ.items() if not k.startswith("FAILPOINT_")},
        "LD_PRELOAD": str(shim),
        "FAILPOINT_DIR": str(directory),
        "FAILPOINT_REPORT": str(report),
        **env,
    }
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], cwd=directory,
                          env=full, capture_output=True, text=True, timeout=120)  # fmt: skip


def counts(report: Path) -> dict[str, dict[str, int]]:
    """``{"root" | "child": {kind: count}}`` from the shim's files."""
    out = {}
    for path in report.glob("counts.*"):
        words = dict(w.split("=", 1) for w in path.read_text().split())
        out["root" if words.pop("root") == "1" else "child"] = {
            k: int(v) for k, v in words.items() if k != "pid"
        }
    return out


PARQUET = """
import pyarrow as pa, pyarrow.parquet as pq
try:
    pq.write_table(pa.table({"x": list(range(1000))}), "t.parquet")
    print("written")
except OSError as exc:
    print("OSError", exc)
"""


def test_a_write_inside_pyarrows_cpp_writer_fails_with_the_errno(shim, tmp_path):
    out = python(shim, PARQUET, tmp_path, tmp_path.parent / "r1",
                 FAILPOINT_MODE="fail", FAILPOINT_N="2", FAILPOINT_KINDS="write",
                 FAILPOINT_ERRNO="ENOSPC")  # fmt: skip
    assert out.stdout.startswith("OSError") and "No space left on device" in out.stdout, out
    hits = (tmp_path.parent / "r1" / "hits").read_text()
    assert "fail write n=2" in hits and str(tmp_path / "t.parquet") in hits


SQLITE = """
import sqlite3
db = sqlite3.connect("o.db")
try:
    db.execute("create table t (x)")
    db.executemany("insert into t values (?)", [(i,) for i in range(100)])
    db.commit()
    print("committed")
except sqlite3.OperationalError as exc:
    print("OperationalError", exc)
"""


def test_sqlite_meets_the_failed_calls_and_says_so(shim, tmp_path):
    out = python(shim, SQLITE, tmp_path, tmp_path.parent / "r2", FAILPOINT_MODE="fail",
                 FAILPOINT_N="1", FAILPOINT_KINDS="fsync", FAILPOINT_ERRNO="EIO")  # fmt: skip
    assert out.stdout.strip() == "OperationalError disk I/O error", out


def test_only_calls_under_the_directory_count_and_children_count_apart(shim, tmp_path):
    code = """
    import os, sys
    open("a", "w").write("x")                           # counted: create, write
    sys.stderr.write("not counted\\n"); sys.stderr.flush()
    r, w = os.pipe(); os.write(w, b"not counted")       # a pipe
    open(os.environ["ELSEWHERE"], "w").write("x")       # another directory
    pid = os.fork()
    if pid == 0:
        open("b", "w").write("y"); os._exit(0)          # the child's own count
    os.waitpid(pid, 0)
    """
    elsewhere = tmp_path.parent / "elsewhere.txt"
    inside = tmp_path / "inside"
    inside.mkdir()
    out = python(shim, code, inside, tmp_path / "rep", ELSEWHERE=str(elsewhere))
    assert out.returncode == 0, out.stderr
    seen = counts(tmp_path / "rep")
    assert seen["root"]["create"] == 1 and seen["root"]["write"] == 1, seen
    assert seen["child"]["create"] == 1 and seen["child"]["write"] == 1, seen


def test_a_persistent_failure_stays_and_a_kill_kills(shim, tmp_path):
    code = """
    import os
    for name in "abcd":
        try:
            open(name, "w").write("x")
            print(name, "ok", flush=True)
        except OSError as exc:
            print(name, exc.errno, flush=True)
    """
    out = python(shim, code, tmp_path, tmp_path.parent / "r3", FAILPOINT_MODE="fail",
                 FAILPOINT_N="3", FAILPOINT_KINDS="create", FAILPOINT_ERRNO="EACCES",
                 FAILPOINT_PERSIST="1")  # fmt: skip
    assert out.stdout.split("\n")[:4] == ["a ok", "b ok", "c 13", "d 13"], out
    (tmp_path / "k").mkdir()
    killed = python(shim, code, tmp_path / "k", tmp_path.parent / "r4", FAILPOINT_MODE="kill",
                    FAILPOINT_N="2", FAILPOINT_KINDS="create")  # fmt: skip
    assert killed.returncode == -9 and killed.stdout == "a ok\n", killed
    assert sorted(p.name for p in (tmp_path / "k").iterdir()) == ["a"]  # b never created


STRACE_CALLS = {
    "write": ("write", "pwrite64", "writev", "pwritev", "pwritev2"),
    "fsync": ("fsync", "fdatasync"),
    "rename": ("rename", "renameat", "renameat2"),
    "truncate": ("ftruncate",),
}
STRACE_LINE = re.compile(r"^\d+ +(\w+)\((.*)\) += (-?\d+)")


def _strace_counts(log: Path, directory: Path) -> Counter:
    """Per kind, the system calls of ``STRACE_CALLS`` on a file under ``directory`` (strace
    ``-y`` prints each fd's path; a rename's paths are relative to the working directory)."""
    kinds = {call: kind for kind, calls in STRACE_CALLS.items() for call in calls}
    kinds.update(mkdir="mkdir", mkdirat="mkdir")
    found: Counter = Counter()
    for line in log.read_text().splitlines():
        m = STRACE_LINE.match(line)
        if not m or m.group(1) not in kinds:
            continue
        call, args, result = m.groups()
        if kinds[call] == "mkdir":
            if int(result) == 0 and (f"{directory}/" in args or not args.startswith('"/')):
                found["mkdir"] += 1
        elif kinds[call] == "rename":
            if f"{directory}/" in args or not args.startswith('"/'):
                found["rename"] += 1
        elif args.startswith(tuple(f"{n}<{directory}/" for n in range(3, 1024))):
            found[kinds[call]] += 1
    return found


@pytest.mark.skipif(shutil.which("strace") is None, reason="strace is not installed")
def test_the_shim_sees_every_write_call_the_kernel_sees(shim, tmp_path):
    """A study with trajectories, its table and its report: pyarrow, the Rerun SDK, mcap,
    matplotlib. Every write, fsync, rename, ftruncate and mkdir strace sees under the
    directory, the shim counted (in the command's process: serial runner)."""
    work = tmp_path / "w"
    work.mkdir()
    log = tmp_path / "strace.log"
    args = ("+study=fig3", "runner.backend=serial", "paths.data=d", "paths.reports=r")
    traced = subprocess.run(
        ["strace", "-f", "-y", "-qq", "-o", str(log), "-e",
         "trace=" + ",".join([*sum(STRACE_CALLS.values(), ()), "mkdir", "mkdirat"]),
         sys.executable, "-m", "pipeline", *args],
        cwd=work, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert traced.returncode == 0, traced.stderr
    kernel = _strace_counts(log, work.resolve())
    assert kernel["write"] > 10 and kernel["rename"] > 5, kernel  # the parse found them
    again = tmp_path / "again"
    again.mkdir()
    shimmed = run(shim, args, again)
    assert shimmed.returncode == 0, shimmed.describe()
    seen = shimmed.root_counts()
    assert {k: seen[k] for k in kernel} == dict(kernel), (seen, kernel)
