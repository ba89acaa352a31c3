"""What a run's recordings cost: each sink's time per run, in one process, on a fixed set of runs.

    python pipeline/sinks/bench.py [--runs 20] [--repeats 5] [--baseline CHECKOUT]

Simulates ``--runs`` runs once (uniform deployment, 3-60 m/s, roll 10 deg, ``sample_dt_s`` 20 s:
a Fig. 5 sweep's sampling), then writes every run with each sink ``--repeats`` times and prints
the median per-run time, wall clock and CPU (the SDK's threads included). With ``foxglove-sdk``
installed it also writes the same MCAP content (the same messages) through the SDK's Rust MCAP
writer, to compare with the bulk packer of :mod:`pipeline.sinks.mcap.pack`.

``--baseline CHECKOUT`` measures another checkout's sinks too (e.g. ``/work/main``, before a
change) on the same runs and machine, in the same command: each repeat runs a copy of this
script in a fresh subprocess for either checkout (``PYTHONPATH``), alternately, so that both are
measured alike and a change in the machine's load falls on both. The table then shows both and
their ratio.
"""

from __future__ import annotations

import sys
from pathlib import Path

if __name__ == "__main__" and sys.path and Path(sys.path[0]).resolve() == Path(__file__).parent:
    # Run as a script: its folder (which has a package named ``mcap``) must not shadow the
    # ``mcap`` library; the checkout it belongs to comes first instead (unless PYTHONPATH says).
    sys.path[0] = str(Path(__file__).resolve().parents[2])

import argparse
import json
import os
import shutil
import statistics
import subprocess
import tempfile
import time

import numpy as np

import tetherlift as tl

SINK_NAMES = ("mcap", "rerun")
#: Both sinks on each run in turn, as ``pipeline.execution.execute`` writes a run's files.
BOTH = "both, run by run"


def _runs(n: int):
    from pipeline.sinks import RunRecord

    system = tl.TetherSystem(86_000, 23_100, 500, 10, 100)
    orbit = tl.InitialOrbit(7516.0)
    records = []
    for rate in np.linspace(3.0, 60.0, n):
        result = tl.simulate(system, orbit, tl.InitialAttitude(roll_deg=10.0),
                             tl.Uniform(float(rate)), sample_dt_s=20.0)  # fmt: skip
        config = {"deployment": {"scheme": "uniform", "rate_mps": float(rate)},
                  "initial": {"roll_deg": 10.0}}  # fmt: skip
        records.append(RunRecord(f"bench{rate:.4f}", "bench", config, system, result))
    return records


def _time_once(write, records, directory: Path) -> tuple[float, float]:
    """Per-run (wall, CPU) seconds of ``write(path, record)`` over ``records``, once, into a
    fresh folder: as a sweep writes new files (replacing an existing file costs ext4 a flush
    of the new one, which no sweep pays)."""
    fresh = Path(tempfile.mkdtemp(dir=directory))
    w0, c0 = time.perf_counter(), time.process_time()
    for i, record in enumerate(records):
        write(fresh / f"{i}", record)
    return (time.perf_counter() - w0) / len(records), (time.process_time() - c0) / len(records)


def _foxglove_writer():
    """``write(path, record)`` through foxglove-sdk's MCAP writer, or ``None``."""
    try:
        import foxglove
        from foxglove.mcap import MCAPWriteOptions
    except ImportError:
        return None
    try:
        from pipeline.sinks.mcap.writer import release_of, run_content
    except ImportError:  # an older checkout: no content to share
        return None

    options = MCAPWriteOptions(compression_threads=0)

    def write(path: Path, record) -> None:
        r = record.result
        content = run_content(
            r.trajectory, record.system, run_id=record.run_id, status=str(r.status),
            status_reason=r.status_reason, study=record.study, metrics=r.metrics(),
            run_config=record.run_config, release=release_of(r), max_scene_frames=200,
        )  # fmt: skip
        context = foxglove.Context()
        with foxglove.open_mcap(path, allow_overwrite=True, context=context,
                                writer_options=options) as writer:  # fmt: skip
            for topic, (name, schema) in content.schemas.items():
                channel = foxglove.Channel(
                    topic, schema=foxglove.Schema(name=name, encoding="jsonschema", data=schema),
                    message_encoding="json", context=context,
                )  # fmt: skip
                times, payloads = content.messages.get(topic, ([], []))
                for t, data in zip(times, payloads, strict=True):
                    channel.log(bytes(data), log_time=t)
            for name, metadata in content.metadata:
                writer.write_metadata(name, metadata)

    return write


def _writers(foxglove: bool = True) -> dict:
    from pipeline.sinks import SINKS

    writers = {name: SINKS[name].write for name in SINK_NAMES}

    def both(path: Path, record) -> None:  # as a worker writes a run: one sink, then the next
        for name in SINK_NAMES:
            SINKS[name].write(path.with_name(f"{path.name}.{name}"), record)

    writers[BOTH] = both
    fox = _foxglove_writer() if foxglove else None
    if fox is not None:
        writers["mcap via foxglove-sdk"] = fox
    return writers


class _Checkout:
    """A checkout's sinks, measured by a copy of this script in a fresh subprocess."""

    def __init__(self, checkout: str | Path, runs: int, directory: Path):
        self.checkout = str(Path(checkout).resolve())
        self.script = directory / "bench_copy.py"  # outside every checkout
        shutil.copy(__file__, self.script)
        self.runs = runs

    def repeat(self) -> dict[str, tuple[float, float]]:
        env = {**os.environ, "PYTHONPATH": self.checkout}
        out = subprocess.run(
            [sys.executable, str(self.script), "--runs", str(self.runs), "--one-repeat-json"],
            capture_output=True, text=True, env=env, cwd=self.script.parent, check=False,
        )  # fmt: skip
        if out.returncode != 0:
            raise SystemExit(f"baseline bench failed:\n{out.stderr}")
        return {k: tuple(v) for k, v in json.loads(out.stdout.splitlines()[-1]).items()}


def _warm(write, records, directory: Path) -> None:
    """Write every run once, untimed: what a worker makes once (a layout's blueprint, the
    channels' schemas) is made before the timing, as it is after a sweep's first runs."""
    for i, record in enumerate(records):
        write(directory / f"warm{i}", record)


def _one_repeat_json(runs: int) -> None:
    """One repeat of each sink (after a warm-up pass), as JSON: for :class:`_Checkout`."""
    records = _runs(runs)
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, write in _writers(foxglove=False).items():
            _warm(write, records, Path(tmp))
            out[name] = _time_once(write, records, Path(tmp))
    print(json.dumps(out))


def _medians(pairs: list[tuple[float, float]]) -> tuple[float, float]:
    """Median wall and median CPU of ``(wall, cpu)`` repeats."""
    return statistics.median(p[0] for p in pairs), statistics.median(p[1] for p in pairs)


def _print_row(name: str, wall: float, cpu: float, base: tuple[float, float] | None) -> None:
    line = f"  {name:22s} wall {wall * 1e3:7.3f} ms   cpu {cpu * 1e3:7.3f} ms"
    if base is not None:
        line += (f"   | before: wall {base[0] * 1e3:7.3f} ms   cpu {base[1] * 1e3:7.3f} ms"
                 f"   | cpu x{base[1] / cpu:5.1f} less")  # fmt: skip
    print(line)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--baseline", metavar="CHECKOUT", help="also measure this checkout")
    parser.add_argument("--one-repeat-json", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.one_repeat_json:
        _one_repeat_json(args.runs)
        return

    records = _runs(args.runs)
    samples = [r.result.trajectory.t_s.size for r in records]
    print(f"{args.runs} runs, {int(np.median(samples))} samples (median), "
          f"{args.repeats} repeats; per run, median:")  # fmt: skip
    times: dict[str, list[tuple[float, float]]] = {}
    before: dict[str, list[tuple[float, float]]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        baseline = None
        if args.baseline:  # both checkouts alike: a fresh process each repeat, alternately
            baseline = _Checkout(args.baseline, args.runs, Path(tmp))
            this = _Checkout(Path(__file__).resolve().parents[2], args.runs, Path(tmp))
            for _ in range(args.repeats):
                for name, value in baseline.repeat().items():
                    before.setdefault(name, []).append(value)
                for name, value in this.repeat().items():
                    times.setdefault(name, []).append(value)
        fox = _foxglove_writer()
        writers = {} if baseline else _writers(foxglove=False)
        if fox is not None:
            writers["mcap via foxglove-sdk"] = fox
        for write in writers.values():
            _warm(write, records, Path(tmp))
        for _ in range(args.repeats):
            for name, write in writers.items():
                times.setdefault(name, []).append(_time_once(write, records, Path(tmp)))
    medians = {name: _medians(v) for name, v in times.items()}
    base = {name: _medians(v) for name, v in before.items() if v}
    if baseline is not None:
        print(f"  (before: {baseline.checkout})")
    for name, (wall, cpu) in medians.items():
        if name != BOTH:
            _print_row(name, wall, cpu, base.get(name))
    total = tuple(sum(medians[n][i] for n in SINK_NAMES) for i in (0, 1))
    base_total = (
        tuple(sum(base[n][i] for n in SINK_NAMES) for i in (0, 1))
        if all(n in base for n in SINK_NAMES)
        else None
    )
    _print_row("mcap + rerun (sum)", total[0], total[1], base_total)
    if BOTH in medians:
        _print_row(BOTH, *medians[BOTH], base.get(BOTH))


if __name__ == "__main__":
    main()
