"""What a run's recordings cost: each sink's time per run, in one process, on a fixed set of runs.

    python -m pipeline.sinks.bench [--runs 20] [--repeats 5]

Simulates ``--runs`` runs once (uniform deployment, 3-60 m/s, roll 10 deg, ``sample_dt_s`` 20 s:
a Fig. 5 sweep's sampling), then writes every run with each sink ``--repeats`` times and prints
the median per-run time, wall clock and CPU (the SDK's threads included). With ``foxglove-sdk``
installed it also writes the same MCAP content (the same messages, byte for byte) through the
SDK's Rust MCAP writer, to compare with the bulk packer of :mod:`pipeline.sinks.mcap.pack`.

Run it against another checkout's sinks (``PYTHONPATH=/path/to/checkout python
pipeline/sinks/bench.py``) to compare before and after on the same machine and runs.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

import tetherlift as tl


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


def _time(write, records, directory: Path, repeats: int) -> tuple[float, float]:
    """Median per-run (wall, CPU) seconds of ``write(path, record)`` over ``repeats``."""
    write(directory / "warm", records[0])
    walls, cpus = [], []
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        for i, record in enumerate(records):
            write(directory / f"{i}", record)
        walls.append((time.perf_counter() - w0) / len(records))
        cpus.append((time.process_time() - c0) / len(records))
    return statistics.median(walls), statistics.median(cpus)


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
                    channel.log(data, log_time=t)
            for name, metadata in content.metadata:
                writer.write_metadata(name, metadata)

    return write


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    from pipeline.sinks import SINKS

    records = _runs(args.runs)
    samples = [r.result.trajectory.t_s.size for r in records]
    print(f"{args.runs} runs, {int(np.median(samples))} samples (median), "
          f"{args.repeats} repeats; per run, median:")  # fmt: skip
    writers = {name: SINKS[name].write for name in ("mcap", "rerun")}
    fox = _foxglove_writer()
    if fox is not None:
        writers["mcap via foxglove-sdk"] = fox
    totals = [0.0, 0.0]
    with tempfile.TemporaryDirectory() as tmp:
        for name, write in writers.items():
            wall, cpu = _time(write, records, Path(tmp), args.repeats)
            if name in ("mcap", "rerun"):
                totals[0] += wall
                totals[1] += cpu
            print(f"  {name:22s} wall {wall * 1e3:7.3f} ms   cpu {cpu * 1e3:7.3f} ms")
    print(f"  {'mcap + rerun':22s} wall {totals[0] * 1e3:7.3f} ms   cpu {totals[1] * 1e3:7.3f} ms")


if __name__ == "__main__":
    main()
