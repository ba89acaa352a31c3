"""Replay runs in the Rerun viewer: one run, or several side by side.

    python -m pipeline replay RUN_ID                  a run, in a new native viewer
    python -m pipeline replay STUDY/RUN_ID            the run of that study (an id in several)
    python -m pipeline replay RUN_ID --study STUDY    the same
    python -m pipeline replay RUN_ID --web [--port N] serve the web viewer; print its URL
    python -m pipeline replay FILE.rrd | RUN_DIR      a recording file
    python -m pipeline replay STUDY --runs ID ID ...  compare runs in one recording
    python -m pipeline replay STUDY --where deployment.rate_mps=13.25,17.75 [--where K=V,...]

Every run of every study can be replayed: a run whose recording was not kept
(``outputs.trajectories=false``) is recomputed from its row in ``metrics.parquet`` (its
parameters are the dotted columns), its ``recording.rrd`` written into its run directory
(atomically; the same file a sweep with trajectories writes), then opened.

A native viewer is started where there is a display (``DISPLAY``/``WAYLAND_DISPLAY``, macOS,
Windows), always a new one (``rerun --new``): a viewer already running, perhaps someone
else's, is left alone. Without a display, or with ``--web``, the web viewer is served on
``--port`` (default 9090) and its URL printed; Ctrl-C stops it. ``--print`` only prints the
recording's path. The viewer is started without ``FORCE_RERUN_ANALYTICS`` in its environment
(the one variable that turns Rerun's analytics on); ``rerun analytics disable`` turns them off
for good (``docs/replay.md``).

Exit status: 0 on success, 2 when the target names no run (one line on stderr), 1 when the
viewer cannot start.
"""

from __future__ import annotations

import argparse
import contextlib
import glob
import hashlib
import os
import shutil
import signal
import subprocess
import sys
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .config.schema import run_config_of
from .errors import EXIT_BAD_INPUT, EXIT_STORAGE, StorageError, first_line
from .sinks import BUILTIN_FILES, SINKS

RECORDING_NAME = BUILTIN_FILES["rerun"]
DEFAULT_WEB_PORT = 9090
#: At most this many runs in one comparison recording.
MAX_COMPARED = 12


class ReplayError(LookupError):
    """The target names no run or recording."""


# --- finding runs ----------------------------------------------------------------------------


@dataclass(frozen=True)
class RunRef:
    """A run found in a study's table."""

    study: str
    run_id: str
    study_dir: Path

    @property
    def run_dir(self) -> Path:
        return self.study_dir / "runs" / self.run_id

    @property
    def recording(self) -> Path:
        return self.run_dir / RECORDING_NAME


def _tables(data_dir: Path, study: str | None) -> list[Path]:
    pattern = Path(glob.escape(str(data_dir))) / (glob.escape(study) if study else "*")
    return sorted(Path(p) for p in glob.glob(str(pattern / "metrics.parquet")))


def find_run(target: str, data_dir: Path, study: str | None = None) -> RunRef:
    """The run ``target`` (``RUN_ID`` or ``STUDY/RUN_ID``) names in ``data_dir``.

    Raises
    ------
    ReplayError
        If no study has it, or several do and none was named.
    """
    if "/" in target and study is None:
        study, _, target = target.partition("/")
    from .store.journal import read_table

    found = []
    for table in _tables(data_dir, study):
        ids = read_table(table, columns=["run_id"]).column(0).to_pylist()
        if target in ids:
            found.append(RunRef(table.parent.name, target, table.parent))
    if not found:  # a run directory without a table (a sweep in progress): its recording
        pattern = Path(glob.escape(str(data_dir))) / (glob.escape(study) if study else "*")
        dirs = sorted(Path(p) for p in glob.glob(str(pattern / "runs" / glob.escape(target))))
        found = [RunRef(d.parent.parent.name, target, d.parent.parent) for d in dirs]
    if len(found) == 1:
        return found[0]
    if found:
        names = ", ".join(f"{r.study}/{r.run_id}" for r in found)
        raise ReplayError(
            f"run id {target!r} is in several studies ({names}): "
            f"give STUDY/{target} or --study STUDY"
        )
    where = f"study {study!r} of {data_dir}" if study else f"any study of {data_dir}"
    raise ReplayError(f"no run {target!r} in {where} (a run id, STUDY/RUN_ID, or an .rrd file)")


def _table_path(study_dir: Path) -> Path:
    table = study_dir / "metrics.parquet"
    if not table.is_file():
        raise ReplayError(f"no metrics.parquet in {study_dir}")
    return table


def study_provenance(study_dir: Path) -> dict[str, Any]:
    """The provenance record of the study's metrics table (its footer: no row is read)."""
    from .store.journal import read_provenance

    return read_provenance(_table_path(study_dir))


def study_columns(study_dir: Path, columns: Sequence[str]):
    """Those of ``columns`` the study's metrics table has, for every run (pandas): a search
    of a million-run table reads a few columns, not its forty."""
    import pyarrow.parquet as pq

    names = _column_names(study_dir)
    wanted = [c for c in columns if c in names]
    return pq.read_table(_table_path(study_dir), columns=wanted).to_pandas()


def study_rows(study_dir: Path, run_ids: Sequence[str]):
    """The whole rows of the runs ``run_ids`` (pandas, in that order; an id not in the table
    is left out): only the row groups that hold them are read."""
    import numpy as np
    import pandas as pd
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    with pq.ParquetFile(_table_path(study_dir)) as file:
        ids = file.read(columns=["run_id"]).column(0)
        wanted = pa.array([str(r) for r in run_ids], type=ids.type)
        rows = np.flatnonzero(pc.is_in(ids, value_set=wanted).to_numpy(zero_copy_only=False))
        ends = np.cumsum([file.metadata.row_group(g).num_rows
                          for g in range(file.metadata.num_row_groups)])  # fmt: skip
        groups = np.searchsorted(ends, rows, side="right")
        parts = []
        for g in np.unique(groups):
            local = rows[groups == g] - (ends[g - 1] if g else 0)
            parts.append(file.read_row_group(int(g)).take(pa.array(local)))
    if not parts:
        return pd.DataFrame(columns=file.schema_arrow.names)
    frame = pa.concat_tables(parts).to_pandas()
    order = {rid: i for i, rid in enumerate(run_ids)}
    return frame.iloc[np.argsort([order[r] for r in frame["run_id"]], kind="stable")]


def _sampling(provenance: Mapping[str, Any]) -> float:
    outputs = (provenance.get("study_config") or {}).get("outputs") or {}
    return float(outputs.get("sample_dt_s", 20.0))


def _sinks(provenance: Mapping[str, Any]) -> tuple[str, ...]:
    """The study's sinks and Rerun's: the run's directory then holds what the study would
    have written, and the recording (a file of another sink would be removed as stale)."""
    outputs = (provenance.get("study_config") or {}).get("outputs") or {}
    known = [name for name in outputs.get("sinks") or [] if name in SINKS]
    return tuple(dict.fromkeys([*known, "rerun"]))


def recompute(ref: RunRef) -> Path:
    """Simulate a run again from its stored config and write its recording (atomically) into
    its run directory; the same file the sweep would have written. Returns the path."""
    from .config.schema import build_case, run_id
    from .execution.execute import RunSpec, write_trajectory_files

    provenance = study_provenance(ref.study_dir)
    rows = study_rows(ref.study_dir, [ref.run_id])
    if rows.empty:
        raise ReplayError(f"run {ref.run_id!r} is not in {ref.study_dir / 'metrics.parquet'}")
    case = build_case(run_config_of(rows.iloc[0].to_dict()))
    if not case.simulated:
        raise ReplayError(f"run {ref.run_id!r} is a prescribed release: it has no trajectory")
    if run_id(case) != ref.run_id:
        print(
            f"replay: note: run {ref.run_id} was computed by another version of the model; "
            "this is the current model's run of the same parameters",
            file=sys.stderr,
        )
    dt_s = _sampling(provenance)
    result = case.simulate(dt_s)
    spec = RunSpec(ref.run_id, ref.study, case.run_config(), str(ref.study_dir / "runs"),
                   dt_s, _sinks(provenance))  # fmt: skip
    with _writing(ref.study_dir, ref.run_dir):
        write_trajectory_files(ref.run_dir, spec, case, result)
    return ref.recording


@contextlib.contextmanager
def _writing(study_dir: Path, directory: Path) -> Iterator[None]:
    """Write into ``directory`` of a study as its one writer (the study's lock: a study command
    may be writing the same run's files), after removing what a killed replay left there."""
    from .files import remove_stale_temps
    from .store.locks import exclusive

    with exclusive(study_dir, f"study {study_dir.name}"):
        remove_stale_temps(directory)
        yield


def recording_for(target: str, data_dir: Path, study: str | None = None) -> Path:
    """The ``.rrd`` of ``target`` (a file, a run directory, ``RUN_ID`` or ``STUDY/RUN_ID``),
    recomputed if the run's recording was not kept."""
    path = Path(target)
    if path.is_file() and path.suffix == ".rrd":
        return path
    if path.is_dir() and (path / RECORDING_NAME).is_file():
        return path / RECORDING_NAME
    if target.startswith(("/", ".", "~")) or target.count("/") > 1 or path.suffix == ".rrd":
        raise ReplayError(
            f"{target}: no .rrd file there, and no run directory with its {RECORDING_NAME} "
            "(a run id, STUDY/RUN_ID, an .rrd file or a run directory)"
        )
    ref = find_run(target, data_dir, study)
    if _kept(ref):
        return ref.recording
    print(f"replay: recomputing {ref.study}/{ref.run_id} (its recording was not kept)",
          file=sys.stderr)  # fmt: skip
    return recompute(ref)


def _kept(ref: RunRef) -> bool:
    """The run's recording is there, the very file its ``.written_by`` records (size and
    digest), written as :func:`recompute` would write it now (this code, the study's
    sampling): a recording written before its record was (the command stopped in between),
    damaged since, or written by other code, is written again, as a study does."""
    from .sinks import files_stamp, written_by

    if not ref.recording.is_file():
        return False
    try:
        provenance = study_provenance(ref.study_dir)
    except ReplayError:  # no table yet (a sweep in progress): its files as they are
        return True
    return written_by(ref.run_dir) == files_stamp(_sinks(provenance), _sampling(provenance))


# --- comparisons -----------------------------------------------------------------------------

PALETTE = [
    ((230, 50, 50), "red"), ((60, 160, 230), "blue"), ((240, 190, 25), "yellow"),
    ((80, 200, 120), "green"), ((190, 90, 220), "purple"), ((250, 130, 40), "orange"),
    ((0, 200, 200), "cyan"), ((150, 150, 150), "grey"), ((150, 110, 60), "brown"),
    ((255, 105, 180), "pink"), ((120, 120, 255), "indigo"), ((160, 200, 60), "lime"),
]  # fmt: skip


def parse_where(clauses: Sequence[str]) -> dict[str, list[Any]]:
    """``["deployment.rate_mps=13.3,17.8"]`` -> ``{"deployment.rate_mps": [13.3, 17.8]}``."""
    out: dict[str, list[Any]] = {}
    for clause in clauses:
        key, sep, values = clause.partition("=")
        if not sep or not key or not values:
            raise ReplayError(f"--where {clause!r}: give COLUMN=VALUE[,VALUE...]")
        parsed: list[Any] = []
        for v in values.split(","):
            try:
                parsed.append(float(v))
            except ValueError:
                parsed.append(v.strip())
        out.setdefault(key.strip(), []).extend(parsed)
    return out


def _column_names(study_dir: Path) -> list[str]:
    import pyarrow.parquet as pq

    return pq.read_schema(_table_path(study_dir)).names


def select_runs(
    frame, run_ids: Sequence[str], where: Mapping[str, list[Any]], columns: Sequence[str] = ()
):
    """The rows of ``run_ids`` (in that order) or those matching every ``where`` clause (a
    number matches to 1e-9 relative). ``columns``: the table's columns, when ``frame`` holds
    only some of them (a column asked for and not there is named with the nearest)."""
    import numpy as np

    if run_ids:
        present = set(frame["run_id"])
        missing = [r for r in run_ids if r not in present]
        if missing:
            raise ReplayError(f"not in this study: {', '.join(missing)}")
        return frame.set_index("run_id").loc[list(run_ids)].reset_index()
    mask = np.ones(len(frame), dtype=bool)
    for key, values in where.items():
        if key not in frame.columns:
            import difflib

            close = difflib.get_close_matches(key, list(columns or frame.columns), n=1)
            hint = f" (did you mean {close[0]}?)" if close else ""
            raise ReplayError(f"--where: no column {key!r} in metrics.parquet{hint}")
        column = frame[key]
        hit = np.zeros(len(frame), dtype=bool)
        for value in values:
            if isinstance(value, float) and column.dtype.kind in "fiu":
                numbers = column.to_numpy(dtype=float)
                this = np.isclose(numbers, value, rtol=1e-9, atol=1e-12)
                if not this.any() and np.isfinite(numbers).any():
                    present = np.unique(numbers[np.isfinite(numbers)])
                    near = present[np.argsort(np.abs(present - value), kind="stable")[:2]]
                    raise ReplayError(  # the nearest as they can be typed back (12 digits)
                        f"--where {key}={value:g}: no run has it (no run matches); nearest "
                        f"in this study: {', '.join(f'{v:.12g}' for v in np.sort(near))}"
                    )
                hit |= this
            else:
                hit |= (column.astype(str) == str(value)).to_numpy()
        mask &= hit
    return frame[mask]


def _labels(
    configs: Sequence[Mapping[str, Any]], swept: Sequence[str] = ()
) -> tuple[list[str], str]:
    """Each run's label (the parameters whose values differ between the compared runs) and
    what they share of the swept parameters ``swept`` (``"roll 0°"``: said even at a
    default, where a run's own name leaves it out)."""
    from .sinks.scene import _with_unit, run_parameters

    flats = [run_parameters(c) for c in configs]
    keys = [k for k in flats[0] if len({repr(f.get(k)) for f in flats}) > 1]
    labels = []
    for flat in flats:
        parts = [" ".join(_with_unit(k, flat.get(k))) for k in keys]
        labels.append(", ".join(parts) or "run")
    common = [
        " ".join(_with_unit(k, flats[0][k])) for k in swept if k in flats[0] and k not in keys
    ]
    return labels, ", ".join(common)


def swept_keys(provenance: Mapping[str, Any]) -> list[str]:
    """The dotted names of the parameters the study sweeps (its ``study.sweep``)."""
    from .sinks.scene import run_parameters

    study = (provenance.get("study_config") or {}).get("study") or {}
    sweep = study.get("sweep") if isinstance(study, Mapping) else None
    return list(run_parameters(sweep)) if isinstance(sweep, Mapping) else []


def build_comparison(
    study_dir: Path, rows, out: Path | None = None, swept: Sequence[str] = ()
) -> Path:
    """One recording in which the runs' pitch, roll, length and pitch-rate series overlay
    (one view each), their scenes sit side by side with their results, and a key names each
    run's colour, apogee gain and delta. Its application id is the comparisons' own (a
    viewer showing a single run shows a comparison in the comparison's layout). Written
    (atomically) to ``STUDY/comparisons/<hash of the run ids>.rrd``; returns its path."""
    import rerun as rr

    from .config.schema import build_case
    from .files import atomic_write_bytes
    from .sinks import rerun_sink
    from .sinks.rerun_sink import ComparedRun, EntityPaths, RunStory

    if len(rows) < 1:
        raise ReplayError("no run matches: nothing to compare")
    if len(rows) > MAX_COMPARED:
        raise ReplayError(f"{len(rows)} runs match; compare at most {MAX_COMPARED}")
    provenance = study_provenance(study_dir)
    dt_s = _sampling(provenance)
    records = [r for _, r in rows.iterrows()]
    configs = [run_config_of(r.to_dict()) for r in records]
    labels, common = _labels(configs, list(dict.fromkeys([*swept_keys(provenance), *swept])))
    stories, paths = [], []
    for i, (record, config, label) in enumerate(zip(records, configs, labels, strict=True)):
        case = build_case(config)
        if not case.simulated:
            raise ReplayError(f"run {record['run_id']} is a prescribed release: no trajectory")
        result = case.simulate(dt_s)
        stories.append(
            RunStory.of(
                result,
                case.system,
                run_id=str(record["run_id"]),
                study=study_dir.name,
                run_config=case.run_config(),
            )
        )
        colour, _ = PALETTE[i % len(PALETTE)]
        paths.append(EntityPaths.for_comparison(f"run{i}", label, colour))
    ids = ",".join(str(r["run_id"]) for r in records)
    digest = hashlib.sha256(ids.encode()).hexdigest()[:12]
    title = " · ".join(p for p in (study_dir.name, common, f"{len(records)} runs compared") if p)
    name = f"{title}: {' | '.join(labels)}"

    def send(rec: rr.RecordingStream) -> bytes:
        runs = []
        for i, (story, where) in enumerate(zip(stories, paths, strict=True)):
            facts = rerun_sink.send_run(rec, story, where)
            runs.append(
                ComparedRun(
                    where.key,
                    where.label,
                    PALETTE[i % len(PALETTE)][1],
                    facts,
                    story.system.max_length_km,
                    story.metrics,
                    rerun_sink.outcome(story.status, story.status_reason),
                )
            )
        key = rerun_sink.comparison_markdown(title, runs)
        rec.log("/compared", rr.TextDocument(key, media_type=rr.MediaType.MARKDOWN), static=True)
        values = {"study": study_dir.name}
        values |= {
            f"run{i}": f"{r['run_id']}: {label}"
            for i, (r, label) in enumerate(zip(records, labels, strict=True))
        }
        rec.send_property("compared", rr.AnyValues(**values))
        rec.send_recording_name(name)
        layout = rerun_sink.comparison_blueprint(runs)
        return rerun_sink.blueprint_file(rerun_sink.COMPARISON_APPLICATION_ID, layout)

    data = rerun_sink.encode_recording(
        rerun_sink.COMPARISON_APPLICATION_ID, f"compare-{digest}", send
    )
    if out is not None:  # the caller's file, not the study's
        return atomic_write_bytes(out, data)
    path = study_dir / "comparisons" / f"{digest}.rrd"
    with _writing(study_dir, path.parent):
        atomic_write_bytes(path, data)
    return path


# --- viewers ---------------------------------------------------------------------------------


def has_display(environ: Mapping[str, str] | None = None, platform: str | None = None) -> bool:
    """Whether a viewer window can open: macOS, Windows, or ``DISPLAY``/``WAYLAND_DISPLAY`` set."""
    environ = os.environ if environ is None else environ
    platform = sys.platform if platform is None else platform
    if platform == "darwin" or platform.startswith("win"):
        return True
    return bool(environ.get("DISPLAY") or environ.get("WAYLAND_DISPLAY"))


def rerun_executable() -> list[str]:
    """The viewer binary that the SDK ships (``rerun_cli``), so that stopping the process
    stops the viewer (the ``rerun`` script runs it as a child); else ``rerun`` on ``PATH``."""
    import importlib.util

    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin:
        binary = Path(spec.origin).with_name("rerun" + (".exe" if os.name == "nt" else ""))
        if binary.is_file():
            return [str(binary)]
    beside = Path(sys.executable).with_name("rerun")
    if beside.is_file():
        return [str(beside)]
    if shutil.which("rerun"):
        return ["rerun"]
    return [sys.executable, "-m", "rerun"]


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port free on ``host`` now."""
    import socket

    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def port_is_free(host: str, port: int) -> bool:
    import socket

    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as s:
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def native_command(path: Path) -> list[str]:
    """A new native viewer on ``path`` (``--new``: never into a viewer already listening)."""
    return [*rerun_executable(), "--new", str(path)]


@dataclass(frozen=True)
class WebPorts:
    """Where the web viewer listens: the page (``web``, HTTP) and the recording it reads
    (``data``, Rerun's gRPC proxy), both on ``host``."""

    host: str
    web: int
    data: int

    @classmethod
    def choose(cls, host: str, port: int, data_port: int | None) -> WebPorts:
        """``port`` for the page (0: a free one) and ``data_port`` for the data (default: the
        port after the page's, so that two ports side by side are tunnelled; with ``port``
        0, a free one). Never Rerun's default 9876, where other programs' SDKs send."""
        web = port or free_port(host)
        if data_port is None:
            data_port = web + 1 if port else free_port(host)
        return cls(host, web, data_port or free_port(host))


def web_command(path: Path, ports: WebPorts) -> list[str]:
    """The web viewer serving ``path``: its page on ``ports.web``, the recording on
    ``ports.data``, both bound to ``ports.host`` only."""
    return [*rerun_executable(), "--web-viewer", "--bind", ports.host, "--web-viewer-port",
            str(ports.web), "--port", str(ports.data), str(path)]  # fmt: skip


def viewer_environment() -> dict[str, str]:
    """The viewer's environment: ours without the variable that forces analytics on."""
    return {k: v for k, v in os.environ.items() if k != "FORCE_RERUN_ANALYTICS"}


LOOPBACK = ("127.0.0.1", "localhost", "::1")


def url_host(host: str) -> str:
    """The host a browser names: ``localhost`` for a loopback address (also the far end of
    an ``ssh -L`` tunnel), this machine's name for a wildcard, else ``host``."""
    import socket

    if host in LOOPBACK:
        return "localhost"
    if host in ("0.0.0.0", "::", ""):
        return socket.gethostname()
    return f"[{host}]" if ":" in host else host


def web_url(ports: WebPorts) -> str:
    """The page with the recording to open: ``http://HOST:WEB/?url=rerun+http://HOST:DATA/proxy``
    (the page alone shows Rerun's welcome screen)."""
    from urllib.parse import quote

    host = url_host(ports.host)
    data = quote(f"rerun+http://{host}:{ports.data}/proxy", safe="")
    return f"http://{host}:{ports.web}/?url={data}"


def open_native(path: Path) -> int:
    command = native_command(path)
    try:
        subprocess.Popen(command, start_new_session=True, env=viewer_environment())
    except OSError as exc:
        print(f"error: cannot start the viewer ({exc})", file=sys.stderr)
        return 1
    print(f"opening {path} in a new Rerun viewer")
    return 0


class _Stopped(Exception):
    """A signal that stops the web viewer (SIGTERM, SIGHUP)."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _raise_stopped(signum: int, frame: Any) -> None:
    raise _Stopped(signum)


def _with_parent() -> None:
    """In the viewer's process (Linux): stop when replay goes, however it goes."""
    import ctypes

    PR_SET_PDEATHSIG = 1
    ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def _listening(ports: WebPorts) -> bool:
    import socket

    for port in (ports.web, ports.data):
        try:
            with socket.create_connection((ports.host, port), timeout=0.5):
                pass
        except OSError:
            return False
    return True


def serve_web(path: Path, ports: WebPorts, ready_timeout_s: float = 60.0) -> int:
    """Serve the web viewer until Ctrl-C, SIGTERM or SIGHUP (each stops the viewer too);
    prints the URL that opens the recording once both ports answer."""
    import time

    for what, port in (("--port", ports.web), ("--data-port", ports.data)):
        if not port_is_free(ports.host, port):
            print(f"error: port {port} on {ports.host} is in use: give another {what} "
                  "(0: a free one)", file=sys.stderr)  # fmt: skip
            return 1
    previous = {s: signal.signal(s, _raise_stopped) for s in (signal.SIGTERM, signal.SIGHUP)}
    proc = None
    try:
        proc = subprocess.Popen(
            web_command(path, ports), env=viewer_environment(), stdin=subprocess.DEVNULL,
            preexec_fn=_with_parent if sys.platform.startswith("linux") else None,
        )  # fmt: skip
        deadline = time.monotonic() + ready_timeout_s
        while not _listening(ports):
            if proc.poll() is not None or time.monotonic() > deadline:
                print(f"error: the web viewer did not start (exit status {proc.poll()})",
                      file=sys.stderr)  # fmt: skip
                return 1
            time.sleep(0.1)
        machine = url_host(ports.host) if ports.host not in LOOPBACK else "HOST"
        tunnel = f"-L {ports.web}:localhost:{ports.web} -L {ports.data}:localhost:{ports.data}"
        print(f"serving {path}\nopen {web_url(ports)} in a browser (Ctrl-C stops it)\n"
              f"from another machine: ssh {tunnel} {machine}, then open the same URL there",
              flush=True)  # fmt: skip
        return proc.wait()
    except OSError as exc:
        print(f"error: cannot start the web viewer ({exc})", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 0
    except _Stopped as stop:
        return 128 + stop.signum
    finally:
        if proc is not None and proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        for signum, handler in previous.items():
            signal.signal(signum, handler)


# --- command line ----------------------------------------------------------------------------


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m pipeline replay",
        description=__doc__.split("\n\n", 1)[0],
        epilog=__doc__.split("\n\n", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "target", help="RUN_ID, STUDY/RUN_ID, an .rrd file, a run directory; or STUDY to compare"
    )
    parser.add_argument("--study", help="the study whose run this is (an id in several)")
    parser.add_argument("--runs", nargs="+", metavar="RUN_ID", help="compare these runs of STUDY")
    parser.add_argument(
        "--where",
        action="append",
        default=[],
        metavar="COLUMN=V[,V...]",
        help="compare the runs of STUDY with these values (repeat: all must hold)",
    )
    parser.add_argument("--web", action="store_true", help="serve the web viewer, print its URL")
    parser.add_argument(
        "--port", type=int, default=DEFAULT_WEB_PORT, help="web viewer's page port (0: a free one)"
    )
    parser.add_argument(
        "--data-port",
        type=int,
        default=None,
        help="the port the page reads the recording from (default: --port + 1)",
    )
    parser.add_argument(
        "--host",
        default="127.0.0.1",
        help="address the web viewer listens on (default: this machine only)",
    )
    parser.add_argument("--print", action="store_true", help="only print the recording's path")
    parser.add_argument("--data-dir", type=Path, default=None, help="data root (default: data)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m pipeline replay ...`` (see the module docstring). ``paths.data=DIR`` works
    as ``--data-dir DIR``."""
    args_in = list(sys.argv[1:] if argv is None else argv)
    data_override = [a for a in args_in if a.startswith("paths.data=")]
    args_in = [a for a in args_in if not a.startswith("paths.data=")]
    args = _parser().parse_args(args_in)
    problem = _port_problem(args.port, args.data_port) or _host_problem(args.host)
    if args.runs and args.where:
        problem = "--runs names the runs to compare and --where chooses them: give one of them"
    if problem:  # found before anything is read or recomputed
        print(f"error: {problem}", file=sys.stderr)
        return EXIT_BAD_INPUT
    data_dir = args.data_dir or (
        Path(data_override[-1].partition("=")[2]) if data_override else Path("data")
    )
    try:
        if args.runs or args.where:
            study_dir = data_dir / args.target
            where = parse_where(args.where)
            chosen = select_runs(study_columns(study_dir, ["run_id", *where]), args.runs or [],
                                 where, columns=_column_names(study_dir))  # fmt: skip
            rows = study_rows(study_dir, chosen["run_id"].tolist())
            path = build_comparison(study_dir, rows, swept=list(where))
        else:
            path = recording_for(args.target, data_dir, args.study)
    except ReplayError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (OSError, ValueError) as exc:  # a damaged table or file, a read-only data directory
        print(f"error: {_file_error(exc)}", file=sys.stderr)
        return EXIT_STORAGE
    if args.print:
        print(path)
        return 0
    if args.web or not has_display():
        return serve_web(path, WebPorts.choose(args.host, args.port, args.data_port))
    return open_native(path)


def _port_problem(port: int, data_port: int | None) -> str | None:
    """What is wrong with the web viewer's ports as given, or None."""
    for flag, value in (("--port", port), ("--data-port", data_port)):
        if value is not None and not 0 <= value <= 65535:
            return f"{flag} must be a port from 0 to 65535 (0: a free one), got {value}"
    if port == 65535 and data_port is None:
        return "--port 65535 leaves no port after it for the data: give --data-port too"
    return None


def _host_problem(host: str | None) -> str | None:
    """What is wrong with ``--host`` (an address the web viewer can listen on), or None."""
    import errno
    import socket

    if host is None:
        return None
    try:
        family = socket.getaddrinfo(host, None)[0][0]
    except (OSError, UnicodeError) as exc:
        return f"--host {host}: no such address ({getattr(exc, 'strerror', None) or exc})"
    with socket.socket(family) as s:
        try:
            s.bind((host, 0))
        except OSError as exc:
            if exc.errno == errno.EADDRNOTAVAIL:
                return f"--host {host}: not an address of this machine"
            return f"--host {host}: cannot listen there ({exc.strerror})"
    return None


def _file_error(exc: OSError | ValueError) -> str:
    """One line for a file that cannot be read or written (pyarrow's errors are OSError or
    ValueError, with the file in the message or not at all)."""
    if isinstance(exc, StorageError):  # already the line: the file and the reason
        return str(exc)
    if getattr(exc, "errno", None):  # the system's: a read-only directory, a file in the way
        return f"{exc.filename}: {exc.strerror}" if exc.filename else str(exc.strerror)
    return f"{first_line(exc)} (a damaged file: the study's command rewrites it from its journal)"


def replay(target: str, data_dir: Path) -> int:
    """Open ``target``'s recording (as ``main([target, "--data-dir", data_dir])``)."""
    return main([target, "--data-dir", str(data_dir)])


if __name__ == "__main__":
    sys.exit(main())
