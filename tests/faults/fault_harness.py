"""The machinery of the failpoint and kill-point harnesses (SQLite's "I/O error" and "crash"
test loops, for this pipeline).

A command runs as a user runs it (``python -m pipeline ...`` in its own process and session)
with ``failpoint.so`` preloaded (``failpoint.c``, built by :func:`build_shim`), which counts the
I/O calls that write under the command's directory, or fails the N-th of them with an errno, or
SIGKILLs the command there; the calls of pyarrow's C++ Parquet writer, the Rerun SDK's Rust
writer and SQLite under Optuna are counted and failed as the project's own Python calls are.

Counts are per process (see ``failpoint.c``): the root is the command's process; the process
pool's forkserver and its workers count apart and are disturbed only with ``scope="others"``.
The deterministic sweeps run with ``runner.backend=serial``, where one process makes every call
and the N-th call is the same call on every run; a few pool runs add the workers' share.

A harness case: the :class:`Scenario` prepared afresh in a directory, its command run with one
:class:`Failpoint`, its ending checked (:func:`check_ending`), then the same command run
undisturbed and its result compared with an undisturbed run's (:func:`snapshot`, file by file).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

SOURCE = Path(__file__).with_name("failpoint.c")
#: The calls that can meet a full disk, a failing device or a permission (the shim's default).
DISK_KINDS = ("write", "truncate", "fsync", "rename", "mkdir", "create")
#: Every kind the shim knows.
ALL_KINDS = (*DISK_KINDS, "remove", "chmod")
#: The Rerun SDK writes each blueprint to a scratch file first (rerun_sink.blueprint_file).
RRD_SCRATCH = f"{tempfile.gettempdir()}/tetherlift-rbl-*"
#: The errnos the failpoint sweep injects, in turn: a full disk (it stays full), a device
#: error (once: transient), a permission (it stays).
ERRNOS = (("ENOSPC", True), ("EIO", False), ("EACCES", True))
STRERROR = {"ENOSPC": os.strerror(errno.ENOSPC), "EIO": os.strerror(errno.EIO),
            "EACCES": os.strerror(errno.EACCES)}  # fmt: skip
BUG_HINT = "This is a bug in tetherlift"
#: How SQLite names a failed call (it keeps no errno): Optuna's database errors say these.
SQLITE_SAYS = ("disk I/O error", "database or disk is full", "unable to open database file",
               "attempt to write a readonly database")  # fmt: skip


# --- the shim ----------------------------------------------------------------------------


class NoCompiler(RuntimeError):
    """No C compiler to build the shim: the harnesses cannot run (never skipped silently)."""


def build_shim(directory: Path) -> Path:
    """Compile ``failpoint.c`` with the system's C compiler (``$CC``, ``cc``, ``gcc``)."""
    compiler = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not compiler:
        raise NoCompiler(
            "the fault harnesses need a C compiler to build tests/faults/failpoint.c "
            "(install gcc, or set CC)"
        )
    library = Path(directory) / "failpoint.so"
    made = subprocess.run(
        [compiler, "-shared", "-fPIC", "-O2", "-Wall", "-Wextra", "-Werror", "-o", str(library),
         str(SOURCE), "-ldl", "-lpthread"],
        capture_output=True, text=True,
    )  # fmt: skip
    if made.returncode != 0:
        raise NoCompiler(f"{compiler} could not build {SOURCE}:\n{made.stderr}")
    return library


@dataclass(frozen=True)
class Failpoint:
    """What the shim does at the ``n``-th counted call (1-based) of a process in ``scope``."""

    n: int
    mode: str = "fail"  #: fail | kill
    errno: str = "ENOSPC"
    persist: bool = False  #: every counted call after the n-th fails too
    kinds: tuple[str, ...] = ALL_KINDS
    scope: str = "root"  #: root | others | all
    match: str = ""  #: count only the calls on paths that hold this

    def env(self) -> dict[str, str]:
        return {
            "FAILPOINT_MATCH": self.match,
            "FAILPOINT_MODE": self.mode,
            "FAILPOINT_N": str(self.n),
            "FAILPOINT_ERRNO": self.errno,
            "FAILPOINT_PERSIST": "1" if self.persist else "0",
            "FAILPOINT_KINDS": ",".join(self.kinds),
            "FAILPOINT_SCOPE": self.scope,
        }

    def __str__(self) -> str:
        on = f" on {self.match!r}" if self.match else ""
        if self.mode == "kill":
            return f"kill at call {self.n}{on} ({self.scope})"
        how = "and after" if self.persist else "once"
        return f"{self.errno} at call {self.n}{on} {how} ({self.scope})"


@dataclass
class Outcome:
    """A command's ending, and what the shim saw."""

    args: tuple[str, ...]
    returncode: int
    stdout: str
    stderr: str
    hits: list[str]  #: the calls failed or killed at
    counts: dict[int, dict[str, Any]]  #: per process: root (0/1) and the count of each kind
    calls: list[tuple[str, str]]  #: the root's counted calls (kind, path), when traced
    left: list[str] = field(default_factory=list)  #: processes still alive after it ended
    #: The other processes' counted calls, by pid, when traced (the pool's workers).
    others: dict[int, list[tuple[str, str]]] = field(default_factory=dict)

    def root_counts(self) -> dict[str, int]:
        roots = [c for c in self.counts.values() if c.get("root") == 1]
        return {k: v for k, v in roots[0].items() if k not in ("pid", "root")} if roots else {}

    @property
    def lines(self) -> list[str]:
        return [ln for ln in self.stderr.splitlines() if ln.strip()]

    def describe(self) -> str:
        tail = "\n    ".join(self.lines[-8:])
        return f"exit {self.returncode}; hits: {self.hits}; stderr ends:\n    {tail}"


def _session_members(sid: int) -> list[int]:
    """Live processes (not zombies) of the session ``sid``."""
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        with contextlib.suppress(OSError, ValueError, IndexError):
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            if fields[0] != "Z" and int(fields[3]) == sid:
                out.append(int(entry.name))
    return out


def _cmdline(pid: int) -> str:
    with contextlib.suppress(OSError):
        return (Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ")).decode()[:200]
    return "?"


def run(
    shim: Path | None,
    args: Sequence[str],
    cwd: Path,
    prefixes: Sequence[str] = (),
    failpoint: Failpoint | None = None,
    trace: bool = False,
    timeout: float = 300,
    linger_s: float = 20.0,
) -> Outcome:
    """``python -m pipeline ARGS`` in ``cwd``, in a session of its own; with the shim when
    ``shim`` is given (counting the calls under ``cwd`` and ``prefixes``, and doing what
    ``failpoint`` says). After the command ends, every process of its session must end within
    ``linger_s`` (a killed command's workers end by themselves); those still alive then are
    listed in :attr:`Outcome.left`, and stopped."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("FAILPOINT_")}
    env["PYTHONUNBUFFERED"] = "1"
    report = Path(tempfile.mkdtemp(prefix="failpoint-report-"))
    if shim is not None:
        env.update(LD_PRELOAD=str(shim), FAILPOINT_DIR=":".join([str(cwd), *prefixes]),
                   FAILPOINT_REPORT=str(report), FAILPOINT_TRACE="1" if trace else "0")  # fmt: skip
        if failpoint is not None:
            env.update(failpoint.env())
    out_file = report / "stdout"
    err_file = report / "stderr"
    try:
        # Files, not pipes: a leftover worker holding a pipe open would hang the reader.
        with open(out_file, "w") as out, open(err_file, "w") as err:
            proc = subprocess.Popen([sys.executable, "-m", "pipeline", *args], cwd=cwd,
                                    stdout=out, stderr=err, env=env,
                                    start_new_session=True)  # fmt: skip
            try:
                proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
                raise
        left: list[str] = []
        deadline = time.monotonic() + linger_s
        while (members := _session_members(proc.pid)) and time.monotonic() < deadline:
            time.sleep(0.1)
        for pid in _session_members(proc.pid):  # still there: named, then stopped
            left.append(f"{pid}: {_cmdline(pid)}")
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        del members
        hits_file = report / "hits"
        hits = hits_file.read_text().splitlines() if hits_file.exists() else []
        counts = {}
        for path in report.glob("counts.*"):
            words = dict(w.split("=", 1) for w in path.read_text().split())
            counts[int(words["pid"])] = {k: int(v) for k, v in words.items()}
        traced: dict[int, list[tuple[str, str]]] = {}
        for path in report.glob("trace.*"):
            words = [line.split(" ", 7) for line in path.read_text().splitlines()]
            traced[int(path.suffix[1:])] = [(w[3], w[7]) for w in words]
        root_pid = next((p for p, c in counts.items() if c.get("root") == 1), None)
        calls = traced.pop(root_pid, [])
        return Outcome(tuple(args), proc.returncode, out_file.read_text(), err_file.read_text(),
                       hits, counts, calls, left, traced)  # fmt: skip
    finally:
        shutil.rmtree(report, ignore_errors=True)


# --- what a command leaves: compared file by file ----------------------------------------

#: Bookkeeping whose bytes differ from run to run by design: the lock holder's pid, the journal's
#: part names, SQLite's files (the trials are compared through trials.parquet), the report's
#: manifest (it names its data directory, each case's own; tests/report checks what it says),
#: the optimizer's scratch table of a batch (written over by the next batch or command).
VOLATILE = re.compile(
    r"(^|/)(\.lock|\.journal(/.*)?|optuna\.db(-wal|-shm|-journal)?|\.manifest\.json"
    r"|\.batch-metrics\.parquet)$"
)
TABLES = ("metrics.parquet", "trials.parquet")


def _table_digest(path: Path) -> Any:
    """A Parquet table's rows, without the run's compute time and the provenance (the
    creation time), as a comparable value."""
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    keep = [c for c in table.column_names if c != "compute_s"]
    frame = table.select(keep).replace_schema_metadata(None).to_pandas()
    if "files" in frame.columns:
        frame["files"] = [_files_record(v) if isinstance(v, str) else v for v in frame["files"]]
    if path.name == "trials.parquet":
        # Trials a killed process had asked are closed as failed and asked again under new
        # numbers: the told trials, by their parameters, are the result.
        frame = frame[frame["state"] == "COMPLETE"].drop(columns=["trial"])
        frame = frame.sort_values(list(frame.columns)).reset_index(drop=True)
    return json.loads(frame.to_json(orient="split", double_precision=15))


def _files_record(text: str) -> Any:
    """A run's record of its files (``.written_by``, a journal row's ``files``) as comparable
    across runs: a recording's size and digest vary with the SDK's time-based ids, so a
    recording's entry is only said to be there; every other entry is kept whole."""
    try:
        record = json.loads(text)
    except ValueError:
        return text
    if not isinstance(record, dict):
        return record
    return {k: ("a recording" if k.endswith(".rrd") else v) for k, v in sorted(record.items())}


def _best_digest(path: Path) -> Any:
    best = json.loads(path.read_text())
    best.pop("retried_trials", None)  # how many a kill made ask again (see above)
    for entry in best.get("designs", {}).values():
        for result in entry.values():
            if isinstance(result, dict):
                result.pop("trial", None)
    return best


@dataclass
class Snapshot:
    """Every file under a directory, by content (tables by rows), and the debris."""

    files: dict[str, Any]
    temps: list[str]  #: temporary files left (``.NAME.<hex>.tmp``)
    incomplete: list[str]  #: trajectory files that are not whole

    def differences(self, other: Snapshot) -> list[str]:
        out = [f"left behind: {t}" for t in self.temps]
        out += [f"not whole: {t}" for t in self.incomplete]
        for name in sorted(set(self.files) | set(other.files)):
            if name not in self.files:
                out.append(f"missing: {name}")
            elif name not in other.files:
                out.append(f"not in the undisturbed run's: {name}")
            elif self.files[name] != other.files[name]:
                out.append(f"differs from the undisturbed run's: {name}")
        return out


def snapshot(root: Path) -> Snapshot:
    from pipeline.files import is_temp
    from pipeline.sinks import SINKS, written_by

    files, temps, incomplete = {}, [], []
    for path in sorted(root.rglob("*")):
        name = path.relative_to(root).as_posix()
        if path.is_dir() or VOLATILE.search(name):
            continue
        if is_temp(path):
            temps.append(name)
            continue
        if path.name in TABLES:
            try:
                files[name] = _table_digest(path)
            except Exception as exc:  # a damaged table is a difference, not a crash here
                files[name] = f"unreadable: {type(exc).__name__}"
            continue
        if path.name in ("best.json", "optimize_summary.json"):  # the report's, the same
            files[name] = _best_digest(path)
            continue
        if path.name == ".written_by":  # it must vouch for the files beside it, as they are
            if written_by(path.parent) is None:
                incomplete.append(name)
            files[name] = _files_record(path.read_text(encoding="ascii", errors="replace"))
            continue
        for sink, file_name in (("mcap", "trajectory.mcap"), ("rerun", "recording.rrd")):
            if path.name == file_name and not SINKS[sink].is_complete(path):
                incomplete.append(name)
        if path.suffix == ".rrd":  # the SDK's chunk and row ids are time-based (and so is
            files[name] = "a whole recording"  # its compressed size): whole, as checked above
            continue
        files[name] = hashlib.sha256(path.read_bytes()).hexdigest()
    return Snapshot(files, temps, incomplete)


# --- the commands disturbed --------------------------------------------------------------

PATHS = ("paths.data=d", "paths.reports=r")
SERIAL = ("runner.backend=serial",)
POOL = ("runner.backend=process", "runner.workers=2", "runner.batch_size=1")
SWEEP_ARGS = ("+study=fig5", "study.sweep.deployment.rate_mps=[12.5, 13.25]",
              "study.sweep.initial.roll_deg=[0]", "outputs.trajectories=all", *PATHS)  # fmt: skip
TINY_OPTIMIZE = (
    "+study=optimize", "study.optimize.batch=2", "study.optimize.samples=2",
    "study.optimize.designs.uniform.trials=2", "study.optimize.designs.uniform.robust_trials=1",
    "study.optimize.designs.profile.trials=0", "study.optimize.designs.profile.robust_trials=0",
)  # fmt: skip


@dataclass(frozen=True)
class Scenario:
    """A command to disturb: how its directory is prepared, and the command."""

    name: str
    args: tuple[str, ...]
    #: Commands run undisturbed first, in the case's directory (data the command reads).
    setup: tuple[tuple[str, ...], ...] = ()
    #: Removed after the setup (so that the command writes them afresh), relative paths.
    clear: tuple[str, ...] = ()
    prefixes: tuple[str, ...] = ()  #: more directories whose calls count (beside the case's)
    #: The exit statuses its failures may end with, and how their one line begins.
    statuses: tuple[int, ...] = (3, 4)
    error_prefix: str = "error: "
    #: One process makes the calls, in the same order on every run: each point is reached.
    deterministic: bool = True

    def with_args(self, **changes: Any) -> Scenario:
        return replace(self, **changes)


FIG5_NOT_KEPT = ("+study=fig5", "study.sweep.deployment.rate_mps=[12.5, 13.25]",
                 "study.sweep.initial.roll_deg=[0]", "outputs.trajectories=false", *SERIAL,
                 *PATHS)  # fmt: skip
SENSITIVITY = ("+study=sensitivity", "study.sensitivity.n=4", "study.sensitivity.bootstrap=50",
               *SERIAL, *PATHS)  # fmt: skip
COMPARE = ("replay", "fig5", "--where", "deployment.rate_mps=12.5,13.25", "--print",
           "paths.data=d")  # fmt: skip

SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario("sweep", (*SWEEP_ARGS, *SERIAL), prefixes=(RRD_SCRATCH,)),
        # The same sweep on the process pool: its workers write the trajectory files.
        Scenario("sweep-pool", (*SWEEP_ARGS, *POOL), prefixes=(RRD_SCRATCH,), deterministic=False),
        Scenario("dispersion", ("+study=dispersion", "study.dispersion.n=8", *SERIAL, *PATHS)),
        Scenario("sensitivity", SENSITIVITY),
        Scenario("optimize", (*TINY_OPTIMIZE, *SERIAL, *PATHS)),
        Scenario(
            "report",
            ("report", *PATHS),
            setup=((*SWEEP_ARGS, *SERIAL), ("+study=table1", *SERIAL, *PATHS)),
            clear=("r",),
            statuses=(4,),
        ),
        Scenario(
            "replay",
            ("replay", "fig5/{run_id}", "--print", "paths.data=d"),
            setup=(FIG5_NOT_KEPT,),
            clear=("r",),
            prefixes=(RRD_SCRATCH,),
            statuses=(4,),
            error_prefix="error: ",
        ),
        Scenario(
            "replay-compare",
            COMPARE,
            setup=(FIG5_NOT_KEPT,),
            clear=("r",),
            statuses=(4,),
            error_prefix="error: ",
        ),
    )
}


def prepare(scenario: Scenario, directory: Path, template: Path | None = None) -> list[str]:
    """Make ``directory`` ready for the scenario's command (from ``template``, a directory
    prepared before, when given: copied); returns the command's arguments."""
    directory.mkdir(parents=True, exist_ok=True)
    if template is not None:
        shutil.copytree(template, directory, dirs_exist_ok=True, symlinks=True)
    else:
        for args in scenario.setup:
            done = run(None, args, directory)
            if done.returncode != 0:
                raise RuntimeError(f"set-up {args} failed: {done.describe()}")
        for name in scenario.clear:
            shutil.rmtree(directory / name, ignore_errors=True)
    return list(_arguments(scenario, directory))


def _arguments(scenario: Scenario, directory: Path) -> list[str]:
    if not any("{run_id}" in a for a in scenario.args):
        return list(scenario.args)
    import pyarrow.parquet as pq

    ids = pq.read_table(directory / "d/fig5/metrics.parquet", columns=["run_id"])
    run_id = ids.column(0)[0].as_py()
    return [a.replace("{run_id}", run_id) for a in scenario.args]


# --- the points ---------------------------------------------------------------------------

_VARYING = [
    (re.compile(r"\.[0-9a-f]{32}\.tmp$"), ".TMP"),
    (re.compile(r"part-\d{8}T\d+-[0-9a-z]+"), "part-X"),
    (re.compile(r"/[0-9a-f]{16}(/|$)"), r"/RUN\1"),
    (re.compile(r"tetherlift-rbl-[^/]+"), "tetherlift-rbl-X"),
    (re.compile(r"^/tmp/[^ ]*?/(case\d+|undisturbed)/"), ""),
]


def site(kind: str, path: str) -> str:
    """A call's site: its kind and its path without what varies from run to run."""
    for pattern, repl in _VARYING:
        path = pattern.sub(repl, path)
    return f"{kind} {path}"


def spread(calls: Sequence[tuple[str, str]], k: int) -> list[int]:
    """``k`` call numbers (1-based) spread over the distinct sites of ``calls``: the first call
    of each site, in order, then those at the middles of ``k`` equal parts of that list (all of
    them when there are fewer)."""
    firsts, seen = [], set()
    for n, (kind, path) in enumerate(calls, start=1):
        s = site(kind, path)
        if s not in seen:
            seen.add(s)
            firsts.append(n)
    if len(firsts) <= k:
        return firsts
    picks = np.unique(((np.arange(k) + 0.5) * len(firsts) / k).astype(int))  # the k midpoints
    return [firsts[i] for i in picks]


def every(calls: Sequence[tuple[str, str]]) -> list[int]:
    """Every call number, 1 .. the number of calls."""
    return list(range(1, len(calls) + 1))


def errno_for(i: int, kind: str) -> tuple[str, bool]:
    """The ``i``-th point's errno and whether it persists (:data:`ERRNOS`, in turn; a removal
    or a chmod meets no full disk: EIO or EACCES)."""
    if kind in ("remove", "chmod"):
        return ERRNOS[1 + i % 2]
    return ERRNOS[i % len(ERRNOS)]


def failpoints(calls: Sequence[tuple[str, str]], numbers: Sequence[int]) -> list[Failpoint]:
    """The failpoints at call ``numbers`` (of :data:`ALL_KINDS`), errnos in turn."""
    points = []
    for i, n in enumerate(numbers):
        code, persist = errno_for(i, calls[n - 1][0])
        points.append(Failpoint(n, "fail", code, persist, kinds=ALL_KINDS))
    return points


def killpoints(numbers: Sequence[int]) -> list[Failpoint]:
    return [Failpoint(n, "kill", kinds=ALL_KINDS) for n in numbers]


# --- the checks ---------------------------------------------------------------------------


def check_ending(outcome: Outcome, scenario: Scenario, injected: str | None) -> list[str]:
    """What is wrong with how a disturbed command ended (empty: nothing). A failure ends in
    one line with its documented status; a traceback is a bug; no process is left."""
    problems = []
    if "Traceback" in outcome.stderr or BUG_HINT in outcome.stderr:
        problems.append("a traceback")
    if outcome.left:
        problems.append(f"processes left behind: {outcome.left}")
    status = outcome.returncode
    if status == 0 or status == -signal.SIGKILL:
        return problems
    if status not in scenario.statuses:
        problems.append(f"exit status {status}, not one of {scenario.statuses}")
        return problems
    lines = outcome.lines
    if status == 3:  # runs failed for the environment: retried by the next command
        if not any("run(s) failed" in ln for ln in lines[-2:]):
            problems.append("exit 3 without the failed runs' summary as its last line")
        return problems
    last = lines[-1] if lines else ""
    errors = [ln for ln in lines if ln.startswith("error: ")]
    if not last.startswith(scenario.error_prefix) or len(errors) > 1:
        problems.append(f"not one line {scenario.error_prefix!r} at the end: {lines[-3:]}")
    elif injected and not (STRERROR[injected] in last or (
        "optuna.db" in last and any(s in last for s in SQLITE_SAYS))):  # fmt: skip
        problems.append(f"the line does not say {STRERROR[injected]!r}: {last}")
    return problems


STUDY_LINE = re.compile(r"^study \S+: \d+ runs? \((\d+) computed", re.MULTILINE)
#: The optimizer's own line: its batches' computations together (their lines are not shown).
OPTIMIZER_LINE = re.compile(r"^study \S+: \d+ trials, \d+ distinct runs, (\d+) run computations",
                            re.MULTILINE)  # fmt: skip


def computed(stderr: str) -> int:
    """The runs a command computed (its plans' lines, and the optimizer's, summed)."""
    lines = STUDY_LINE.findall(stderr) + OPTIMIZER_LINE.findall(stderr)
    return sum(int(n) for n in lines)


def journaled(directory: Path) -> int:
    """The runs the journals under ``directory/d`` hold as results (not as a transient
    failure, which is computed again): what a disturbed command kept."""
    from pipeline.store.journal import Journal

    kept = 0
    for study in sorted((directory / "d").glob("*/.journal")):
        try:
            index = Journal(study.parent).index()
        except Exception:  # a damaged part: set aside and recomputed by the next command
            continue
        kept += int((~index.transient).sum())
    return kept


@dataclass
class Reference:
    """An undisturbed run of a scenario: its calls, its result, its prepared directory."""

    scenario: Scenario
    template: Path  #: the directory as prepared, before the command
    outcome: Outcome
    result: Snapshot


def reference(shim: Path, scenario: Scenario, root: Path) -> Reference:
    """Prepare the scenario in ``root/template``, copy it to ``root/undisturbed``, run the
    command there counting its calls (traced), and snapshot what it left."""
    template = root / "template"
    args = prepare(scenario, template)
    here = root / "undisturbed"
    prepare(scenario, here, template)
    outcome = run(shim, args, here, scenario.prefixes, trace=True)
    if outcome.returncode != 0 or outcome.left:
        raise RuntimeError(f"the undisturbed {scenario.name} failed: {outcome.describe()}")
    return Reference(scenario, template, outcome, snapshot(here))


def shared_reference(shim: Path, scenario: Scenario, root: Path) -> Reference:
    """:func:`reference` made once in ``root`` for every process that asks (pytest-xdist's
    workers: the first builds it under a lock, the others read what it wrote, as JSON)."""
    root.mkdir(parents=True, exist_ok=True)
    saved = root / "reference.json"
    with open(root / ".building", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not saved.exists():
            ref = reference(shim, scenario, root)
            record = {"calls": ref.outcome.calls, "counts": ref.outcome.counts,
                      "stderr": ref.outcome.stderr,
                      "others": list(ref.outcome.others.values()), "files": ref.result.files,
                      "temps": ref.result.temps, "incomplete": ref.result.incomplete}  # fmt: skip
            saved.write_text(json.dumps(record))
    record = json.loads(saved.read_text())
    calls = [tuple(c) for c in record["calls"]]
    counts = {int(pid): c for pid, c in record["counts"].items()}
    others = {i: [tuple(c) for c in o] for i, o in enumerate(record["others"])}
    outcome = Outcome(scenario.args, 0, "", record["stderr"], [], counts, calls, [], others)
    result = Snapshot(record["files"], record["temps"], record["incomplete"])
    return Reference(scenario, root / "template", outcome, result)


def case(shim: Path, ref: Reference, point: Failpoint, directory: Path) -> list[str]:
    """One harness case: the command disturbed at ``point``, its ending checked; then the
    same command undisturbed, its result compared with the undisturbed run's. Returns what is
    wrong (empty: nothing)."""
    scenario = ref.scenario
    args = prepare(scenario, directory, ref.template)
    disturbed = run(shim, args, directory, scenario.prefixes, failpoint=point)
    where = f"{scenario.name}, {point}"
    problems = [f"{where}: {p}" for p in check_ending(
        disturbed, scenario, point.errno if point.mode == "fail" else None)]  # fmt: skip
    if not disturbed.hits and scenario.deterministic and point.scope == "root":
        problems.append(f"{where}: the point was not reached (the calls differ from the "
                        "undisturbed run's)")  # fmt: skip
    if problems:
        return [*problems, f"{where}: {disturbed.describe()}"]
    if disturbed.returncode == 0:  # the fault was absorbed: the result must be whole already
        found = snapshot(directory).differences(ref.result)
        if not found:
            return []
        problems += [f"{where}: exit 0, but {d}" for d in found]
        return [*problems, f"{where}: {disturbed.describe()}"]
    kept = journaled(directory) - journaled(ref.template)  # by the disturbed command
    again = run(None, args, directory)
    if again.returncode != 0 or "Traceback" in again.stderr or again.left:
        return [f"{where}: the next command: {again.describe()}",
                f"{where}: the disturbed one: {disturbed.describe()}"]  # fmt: skip
    found = snapshot(directory).differences(ref.result)
    redone, undisturbed = computed(again.stderr), computed(ref.outcome.stderr)
    if redone > undisturbed - kept:  # a run kept by the disturbed command computed again
        found.append(f"the next command computed {redone} runs, the undisturbed one "
                     f"{undisturbed}, and {kept} were kept")  # fmt: skip
    return [f"{where}: after the next command, {d}" for d in found] + (
        [f"{where}: the disturbed one: {disturbed.describe()}"] if found else []
    )


def main(argv: Sequence[str] | None = None) -> int:
    """``python tests/faults/fault_harness.py SCENARIO [fail|kill] [all|K]``: a sweep outside
    pytest, each case printed (for exploring; the tests are test_failpoints.py and
    test_killpoints.py)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    name, mode, how = [*argv, "fail", "8"][:3] if len(argv) < 2 else [*argv, "8"][:3]
    scenario = SCENARIOS[name]
    root = Path(tempfile.mkdtemp(prefix=f"harness-{name}-"))
    shim = build_shim(root)
    ref = shared_reference(shim, scenario, root)
    calls = ref.outcome.calls
    print(f"{name}: {ref.outcome.root_counts()}")
    numbers = every(calls) if how == "all" else spread(calls, int(how))
    points = failpoints(calls, numbers) if mode == "fail" else killpoints(numbers)
    bad = 0
    for i, point in enumerate(points):
        found = case(shim, ref, point, root / f"case{i}")
        shutil.rmtree(root / f"case{i}", ignore_errors=True)
        print(f"[{'FAIL' if found else ' ok '}] {point} at {site(*calls[point.n - 1])}",
              flush=True)  # fmt: skip
        for line in found:
            print("    " + line.replace("\n", "\n    "))
        bad += bool(found)
    print(f"{name}: {len(points)} points, {bad} failing; {root}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
    raise SystemExit(main())
