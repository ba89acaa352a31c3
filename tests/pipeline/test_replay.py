"""``python -m pipeline replay``: finding runs, recomputing them, comparisons, the viewers."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import rerun as rr

from pipeline import replay as replay_module
from pipeline.app import compose_plain
from pipeline.execution.study import plan_study, plan_tasks, run_ids, run_plan
from pipeline.sinks import files_stamp, written_by

RATES = [13.3, 17.8]


def _study(data_dir, trajectories: bool):
    cfg = compose_plain(
        "+study=fig5",
        f"study.sweep.deployment.rate_mps={RATES}",
        "study.sweep.initial.roll_deg=[0.0]",
        f"outputs.trajectories={'true' if trajectories else 'false'}",
        "runner=process",
        "runner.backend=serial",
        f"paths.data={data_dir}",
        f"paths.reports={data_dir}/reports",
    )
    plan = plan_study(cfg)
    run_plan(plan)
    return plan


@pytest.fixture(scope="module")
def kept(tmp_path_factory):
    """fig5's peak and valley, recordings kept (written by the sweep)."""
    data = tmp_path_factory.mktemp("kept")
    return data, _study(data, trajectories=True)


@pytest.fixture(scope="module")
def not_kept(tmp_path_factory):
    """The same runs, with outputs.trajectories=false."""
    data = tmp_path_factory.mktemp("not_kept")
    return data, _study(data, trajectories=False)


def _canonical(path):
    """A recording's content without what differs between two encodings of the same data
    (row and chunk ids, the blueprint store's random id, the blueprint's log times)."""
    reader = rr.chunk.RrdReader(path)
    out = {}
    for kind, stores in (("recording", reader.recordings()), ("blueprint", reader.blueprints())):
        rows = []
        for chunk in reader.stream(store=stores[0]).to_chunks():
            for row in chunk.to_record_batch().to_pylist():
                row = {k: v for k, v in row.items() if "RowId" not in k and k != "log_time"}
                rows.append((chunk.entity_path, chunk.is_static, repr(sorted(row.items()))))
        out[kind] = sorted(rows)
    out["recording_id"] = reader.recordings()[0].recording_id
    return out


def test_the_recomputed_recording_equals_the_sweeps(kept, not_kept):
    (data_a, plan_a), (data_b, plan_b) = kept, not_kept
    run_id = run_ids(plan_a)[0]
    assert run_id == run_ids(plan_b)[0]
    written = data_a / "fig5" / "runs" / run_id / "recording.rrd"
    assert written.is_file()
    assert not (data_b / "fig5" / "runs").exists()
    recomputed = replay_module.recording_for(run_id, data_b)
    assert recomputed == data_b / "fig5" / "runs" / run_id / "recording.rrd"
    assert recomputed.is_file()
    assert _canonical(recomputed) == _canonical(written)
    assert replay_module.recording_for(run_id, data_b) == recomputed  # now kept: found
    # The directory holds what the study would have written (its sinks: both), stamped so.
    run_dir = recomputed.parent
    assert (run_dir / "trajectory.mcap").is_file()
    assert written_by(run_dir) == files_stamp(("mcap", "rerun"), plan_b.sample_dt_s)


def test_run_config_of_a_row_is_the_canonical_config(not_kept):
    data, plan = not_kept
    frame = pd.read_parquet(data / "fig5" / "metrics.parquet")
    for task in plan_tasks(plan):
        for run_id, case in zip(task.run_ids, task.cases, strict=True):
            row = frame[frame["run_id"] == run_id].iloc[0].to_dict()
            assert replay_module.run_config_of(row) == case.run_config()


@pytest.fixture
def two_studies(kept, tmp_path):
    """The same run id in two studies."""
    data, plan = kept
    copy = tmp_path / "data"
    shutil.copytree(data / "fig5", copy / "fig5")
    shutil.copytree(data / "fig5", copy / "again")
    return copy, run_ids(plan)[0]


def test_an_id_in_several_studies_is_resolved_by_study(two_studies):
    data, run_id = two_studies
    with pytest.raises(replay_module.ReplayError, match=r"several studies.*again.*fig5"):
        replay_module.recording_for(run_id, data)
    by_path = replay_module.recording_for(f"again/{run_id}", data)
    assert by_path == data / "again" / "runs" / run_id / "recording.rrd"
    by_flag = replay_module.recording_for(run_id, data, study="fig5")
    assert by_flag == data / "fig5" / "runs" / run_id / "recording.rrd"


def test_cli_prints_paths_and_names_bad_targets(two_studies, capsys):
    data, run_id = two_studies
    assert replay_module.main([f"fig5/{run_id}", "--print", "--data-dir", str(data)]) == 0
    assert capsys.readouterr().out.strip() == str(data / "fig5" / "runs" / run_id / "recording.rrd")
    assert replay_module.main([run_id, "--print", f"paths.data={data}"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "--study" in err
    assert replay_module.main(["nope", "--print", "--data-dir", str(data)]) == 2
    assert "no run 'nope'" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["{data}/fig5/runs/nope"], "{data}/fig5/runs/nope: no .rrd file there"),
        (["nope.rrd"], "nope.rrd: no .rrd file there"),
        (["fig5/{run_id}", "--web", "--host", "no-such-host.invalid"], "--host no-such-host"),
        (["fig5/{run_id}", "--web", "--host", "192.0.2.1"], "not an address of this machine"),
        (["fig5", "--runs", "{run_id}", "--where", "deployment.rate_mps=5"], "give one of them"),
    ],
)
def test_a_bad_target_host_or_choice_is_one_line_and_reads_nothing(two_studies, capsys, args,
                                                                   message):  # fmt: skip
    """A path named whole (not cut at its first ``/``), an address the machine does not have
    (not "in use"), ``--runs`` beside ``--where`` (one of them would be ignored): one line,
    exit 2, before any run is read or recomputed."""
    data, run_id = two_studies
    before = sorted(p.relative_to(data) for p in data.rglob("*"))
    args = [a.format(data=data, run_id=run_id) for a in args]
    assert replay_module.main([*args, "--print", "--data-dir", str(data)]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("error: ") and message.format(data=data) in line, line
    assert sorted(p.relative_to(data) for p in data.rglob("*")) == before


def test_comparison_overlays_every_runs_series(not_kept, rrd_verify):
    data, _ = not_kept
    code = replay_module.main(["fig5", "--where", "deployment.rate_mps=13.3,17.8", "--print",
                               "--data-dir", str(data)])  # fmt: skip
    assert code == 0
    (path,) = (data / "fig5" / "comparisons").glob("*.rrd")
    verified = rrd_verify(path)
    assert verified.returncode == 0, verified.stdout + verified.stderr
    chunks = rr.chunk.RrdReader(path).stream().to_chunks()
    entities = {c.entity_path for c in chunks}
    for kind in ("pitch_deg", "roll_deg", "length_km", "pitch_rate_n"):
        assert {f"/series/{kind}/run0", f"/series/{kind}/run1"} <= entities, kind
    assert {"/runs/run0/world/payload", "/runs/run1/world/payload"} <= entities
    names = {
        row["SeriesLines:names"][0]
        for c in chunks
        if c.entity_path == "/series/pitch_deg/run0" and c.is_static
        for row in c.to_record_batch().to_pylist()
    }
    assert names == {"pitch, deg · rate 13.3 m/s"}
    # Its own application id (a viewer showing a single run gives it its own layout).
    reader = rr.chunk.RrdReader(path)
    (recording,) = reader.recordings()
    (blueprint,) = reader.blueprints()
    assert recording.application_id == blueprint.application_id == "tetherlift-comparison"
    # Each run's release marker in the run's own colour, the colours distinct.
    colours = [
        row["SeriesPoints:colors"][0]
        for key in ("run0", "run1")
        for c in chunks
        if c.entity_path == f"/series/pitch_deg/{key}_release" and c.is_static
        for row in c.to_record_batch().to_pylist()
    ]
    assert len(colours) == 2 and colours[0] != colours[1]
    # The key: each run's apogee gain and delta; the swept value they share, at its default.
    (key,) = [row["TextDocument:text"][0] for c in chunks if c.entity_path == "/compared"
              for row in c.to_record_batch().to_pylist()]  # fmt: skip
    frame = pd.read_parquet(data / "fig5" / "metrics.parquet")
    for _, row in frame.iterrows():
        assert f"{row['apogee_gain_km']:+,.1f} km" in key and f"{row['delta']:.4f} n" in key
    assert "roll 0°" in key
    names = [row["RecordingInfo:name"][0] for c in chunks if c.entity_path == "/__properties"
             for row in c.to_record_batch().to_pylist()
             if row.get("RecordingInfo:name")]  # fmt: skip
    assert names and "roll 0°" in names[0] and "rate 13.3 m/s" in names[0]
    # No legend over the plots (the colours are named in the titles and the key).
    bp_rows = [r for c in reader.stream(store=blueprint).to_chunks()
               for r in c.to_record_batch().to_pylist()]  # fmt: skip
    legends = [r["PlotLegend:visible"][0] for r in bp_rows if r.get("PlotLegend:visible")]
    assert legends and not any(legends)
    titles = [r["ViewBlueprint:display_name"][0] for r in bp_rows
              if r.get("ViewBlueprint:display_name")]  # fmt: skip
    assert any("red:" in t and "apogee" in t for t in titles), titles
    # Each run's series is its own run's: the pitch rates end at each run's delta.
    frame = pd.read_parquet(data / "fig5" / "metrics.parquet").set_index("deployment.rate_mps")
    for key, rate in (("run0", 13.3), ("run1", 17.8)):
        rows = [r for c in chunks if c.entity_path == f"/series/pitch_rate_n/{key}"
                and not c.is_static for r in c.to_record_batch().to_pylist()]  # fmt: skip
        last = max(rows, key=lambda r: r["sim_time"])["Scalars:scalars"][0]
        assert last == pytest.approx(frame.loc[rate, "delta"], rel=1e-9)


def test_comparison_by_run_ids_and_a_filter_that_matches_nothing(not_kept, capsys):
    data, plan = not_kept
    ids = run_ids(plan)
    assert replay_module.main(["fig5", "--runs", *ids, "--print", "--data-dir", str(data)]) == 0
    assert capsys.readouterr().out.strip().endswith(".rrd")
    assert replay_module.main(["fig5", "--where", "deployment.rate_mps=99", "--print",
                               "--data-dir", str(data)]) == 2  # fmt: skip
    assert "nearest in this study: 13.3, 17.8" in capsys.readouterr().err
    assert replay_module.main(["fig5", "--where", "deployment.rate_mps=13.3,17.5", "--print",
                               "--data-dir", str(data)]) == 2  # fmt: skip
    assert "rate_mps=17.5: no run has it (no run matches); nearest" in capsys.readouterr().err
    assert replay_module.main(["fig5", "--where", "deployment.rat=1", "--print",
                               "--data-dir", str(data)]) == 2  # fmt: skip
    assert "did you mean deployment.rate_mps" in capsys.readouterr().err


def test_with_a_display_a_new_native_viewer_is_started(kept, monkeypatch, capsys):
    data, plan = kept
    monkeypatch.setenv("DISPLAY", ":0")
    monkeypatch.setenv("FORCE_RERUN_ANALYTICS", "1")
    monkeypatch.setattr(sys, "platform", "linux")
    spawned = []
    monkeypatch.setattr(
        replay_module.subprocess, "Popen", lambda cmd, **kw: spawned.append((cmd, kw))
    )
    assert replay_module.main([run_ids(plan)[0], "--data-dir", str(data)]) == 0
    ((command, options),) = spawned
    assert "--new" in command  # never pushed into a viewer that is already listening
    assert command[-1].endswith("recording.rrd")
    assert options["start_new_session"] is True
    assert "FORCE_RERUN_ANALYTICS" not in options["env"]


def test_without_a_display_the_web_viewer_is_served(kept, monkeypatch):
    data, plan = kept
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    served = []
    monkeypatch.setattr(replay_module, "serve_web", lambda path, ports: served.append(ports) or 0)
    assert replay_module.main([run_ids(plan)[0], "--port", "9123", "--data-dir",
                               str(data)]) == 0  # fmt: skip
    assert served == [replay_module.WebPorts("127.0.0.1", 9123, 9124)]  # this machine only


def _replay_web(*args: str, cwd=None) -> tuple[subprocess.Popen, str]:
    """``replay ARGS --web --port 0`` started as a user starts it; its URL once printed."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "pipeline", "replay", *args, "--web", "--port", "0"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=cwd,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )  # fmt: skip
    deadline = time.monotonic() + 180
    for line in proc.stdout:
        if line.startswith("open "):
            return proc, line.split()[1]
        if time.monotonic() > deadline:
            break
    proc.kill()
    raise AssertionError(f"replay printed no URL: {proc.communicate(timeout=30)}")


def _ports(url: str) -> tuple[int, int]:
    """The page's port and the data port that the URL names."""
    from urllib.parse import parse_qs, urlsplit

    page = urlsplit(url)
    (data,) = parse_qs(page.query)["url"]
    assert data.startswith("rerun+http://localhost:") and data.endswith("/proxy"), data
    return page.port, urlsplit(data.removeprefix("rerun+")).port


def _listening(port: int, host: str = "127.0.0.1") -> bool:
    import socket

    try:
        with socket.create_connection((host, port), timeout=1):
            return True
    except OSError:
        return False


def _stop(proc: subprocess.Popen, ports) -> None:
    """SIGTERM to replay stops it and the viewer it started: nothing listens any more."""
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=30) == 128 + signal.SIGTERM
    deadline = time.monotonic() + 20
    while any(_listening(p) for p in ports) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not any(_listening(p) for p in ports), "the viewer outlived replay"


def _own_addresses() -> list[str]:
    """This machine's addresses other than loopback (none: nothing to check)."""
    out = subprocess.run(["hostname", "-I"], capture_output=True, text=True, check=False)
    return [a for a in out.stdout.split() if ":" not in a and not a.startswith("127.")]


def test_the_web_replay_prints_a_url_that_names_its_data(kept):
    """``--port 0``: the URL has the real page port and the real data port (``?url=``), the
    page answers, both listen on this machine only, and SIGTERM stops them."""
    data, plan = kept
    proc, url = _replay_web(run_ids(plan)[0], "--data-dir", str(data))
    ports = _ports(url)
    try:
        assert 0 not in ports and all(_listening(p) for p in ports)
        with urllib.request.urlopen(url, timeout=30) as page:
            assert "rerun" in page.read().decode(errors="replace").lower()
        for address in _own_addresses():  # bound to localhost: not reached from outside
            assert not any(_listening(p, address) for p in ports), address
    finally:
        _stop(proc, ports)
    out = proc.stdout.read()
    assert f"-L {ports[0]}:localhost:{ports[0]} -L {ports[1]}:localhost:{ports[1]}" in out


def test_a_port_in_use_is_one_line(kept, capsys):
    import socket

    data, plan = kept
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        code = replay_module.main([run_ids(plan)[0], "--web", "--port", str(port),
                                   "--data-dir", str(data)])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 1 and len(err.strip().splitlines()) == 1
    assert f"port {port}" in err and "--port" in err


CHROMIUM = next((shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome")
                 if shutil.which(n)), None)  # fmt: skip


def _bytes_served(port: int) -> int:
    """Bytes the server on ``port`` has sent and had acknowledged on its open connections
    (``ss``, iproute2)."""
    out = subprocess.run(["ss", "-tinH", "state", "established", f"( sport = :{port} )"],
                         capture_output=True, text=True, timeout=10, check=True)  # fmt: skip
    import re

    return sum(int(n) for n in re.findall(r"bytes_acked:(\d+)", out.stdout))


def _browse(url: str, data_port: int, at_least: int, shot: Path, settle_s: float = 0.0) -> int:
    """Open ``url`` in headless Chromium, as a person opens it, until the data port named by
    the URL has served ``at_least`` bytes to it (the viewer loaded the recording); a
    screenshot of the page ``settle_s`` later. Returns the bytes served."""
    if CHROMIUM is None:
        pytest.fail("chromium is not installed: the web replay is checked in a real browser "
                    "(apt-get install -y chromium)")  # fmt: skip
    if shutil.which("ss") is None:
        pytest.fail("ss is not installed (apt-get install -y iproute2)")
    import tempfile

    debug = replay_module.free_port()
    with tempfile.TemporaryDirectory() as profile:
        browser = subprocess.Popen(
            [CHROMIUM, "--headless", "--no-sandbox", "--use-gl=swiftshader",
             "--enable-unsafe-swiftshader", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             "--disable-background-timer-throttling", "--disable-renderer-backgrounding",
             f"--user-data-dir={profile}", "--window-size=1600,1000",
             f"--remote-debugging-port={debug}", url],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        try:
            served, deadline = 0, time.monotonic() + 150
            while served < at_least and time.monotonic() < deadline and browser.poll() is None:
                time.sleep(1.0)
                served = max(served, _bytes_served(data_port))
            if served >= at_least:
                time.sleep(settle_s)
                _screenshot(debug, shot)
        finally:
            browser.terminate()
            browser.wait(timeout=30)
    return served


def _screenshot(debug_port: int, out: Path) -> None:
    """A PNG of the page, through the browser's DevTools protocol."""
    import asyncio
    import base64
    import json

    from tornado.websocket import websocket_connect

    with urllib.request.urlopen(f"http://127.0.0.1:{debug_port}/json", timeout=10) as r:
        (page,) = [t for t in json.load(r) if t["type"] == "page"]

    async def capture() -> bytes:
        ws = await websocket_connect(page["webSocketDebuggerUrl"], max_message_size=2**27)
        await ws.write_message(json.dumps({"id": 1, "method": "Page.captureScreenshot"}))
        while True:
            message = json.loads(await ws.read_message())
            if message.get("id") == 1:
                ws.close()
                return base64.b64decode(message["result"]["data"])

    out.write_bytes(asyncio.run(capture()))


@pytest.mark.parametrize("what", ["a run", "a comparison"])
def test_the_web_replay_opens_the_run_in_a_real_browser(what, kept, not_kept, tmp_path):
    """The URL that ``replay --web`` prints, opened in headless Chromium: the viewer the page
    loads connects to the data port the URL names, which serves it the recording (at least
    a third of the file's bytes; the page alone, Rerun's welcome screen, asks for none)."""
    if what == "a run":
        data, plan = kept
        target = [run_ids(plan)[0], "--data-dir", str(data)]
        recording = data / "fig5" / "runs" / run_ids(plan)[0] / "recording.rrd"
    else:
        data, _ = not_kept
        target = ["fig5", "--where", "deployment.rate_mps=13.3,17.8", "--data-dir", str(data)]
    proc, url = _replay_web(*target)
    ports = _ports(url)
    try:
        if what == "a comparison":
            (recording,) = (data / "fig5" / "comparisons").glob("*.rrd")
        shot = tmp_path / "replay.png"
        served = _browse(url, ports[1], recording.stat().st_size // 3, shot)
        assert served >= recording.stat().st_size // 3, (served, recording.stat().st_size)
        assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    finally:
        _stop(proc, ports)


def test_help_explains_every_situation():
    out = subprocess.run(
        [sys.executable, "-m", "pipeline", "replay", "--help"],
        capture_output=True, text=True, timeout=60, env={**os.environ},
    )  # fmt: skip
    assert out.returncode == 0
    for needle in ("--web", "--port", "--study", "STUDY/RUN_ID", "--runs", "--where",
                   "recomputed", "--new", "analytics"):  # fmt: skip
        assert needle in out.stdout, needle


def test_has_display():
    assert replay_module.has_display({}, "darwin")
    assert replay_module.has_display({}, "win32")
    assert replay_module.has_display({"WAYLAND_DISPLAY": "wayland-0"}, "linux")
    assert not replay_module.has_display({"DISPLAY": ""}, "linux")


def test_parse_where():
    assert replay_module.parse_where(["a.b=1,2.5", "c=x"]) == {"a.b": [1.0, 2.5], "c": ["x"]}
    with pytest.raises(replay_module.ReplayError):
        replay_module.parse_where(["nothing"])
    assert np.isclose(13.3, 13.3 + 1e-12)


def test_the_nearest_values_named_can_be_typed_back():
    """A range sweep's values are not round (2 + k * 0.000144); the values a filter that
    matches nothing names as the nearest, given back, each match their run."""
    rates = 2.0 + 0.000144 * np.arange(76385, 76395)  # about 13 m/s
    frame = pd.DataFrame({"run_id": [f"r{i}" for i in range(rates.size)],
                          "deployment.rate_mps": rates})  # fmt: skip
    with pytest.raises(replay_module.ReplayError) as error:
        replay_module.select_runs(frame, [], {"deployment.rate_mps": [13.0]})
    nearest = str(error.value).rpartition(": ")[2].split(", ")
    assert len(nearest) == 2
    for text in nearest:
        found = replay_module.select_runs(frame, [], {"deployment.rate_mps": [float(text)]})
        assert len(found) == 1


def test_study_rows_reads_the_rows_asked_for_in_their_order(tmp_path):
    """Whole rows of a few runs, from the row groups that hold them, in the order asked."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    study = tmp_path / "fig5"
    study.mkdir()
    n = 50
    table = pa.table({"run_id": [f"{i:016x}" for i in range(n)],
                      "deployment.rate_mps": np.linspace(1.0, 60.0, n),
                      "status": ["released"] * n})  # fmt: skip
    pq.write_table(table, study / "metrics.parquet", row_group_size=7)  # 8 row groups
    wanted = [f"{i:016x}" for i in (44, 3, 20, 21, 6)]
    rows = replay_module.study_rows(study, [*wanted, "not-a-run"])
    assert rows["run_id"].tolist() == wanted
    assert rows["deployment.rate_mps"].tolist() == pytest.approx(
        [float(np.linspace(1.0, 60.0, n)[int(r, 16)]) for r in wanted]
    )
    assert list(rows.columns) == table.column_names
    assert replay_module.study_rows(study, ["not-a-run"]).empty
