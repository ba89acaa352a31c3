"""Benchmark: the SciPy reference engine and the fast engine side by side.

    python -m pipeline.bench [--repeats 3] [--big N]

Prints (medians over ``--repeats``; the machine is shared and noisy):

- per-run time of each engine on the same runs, single process, and their ratio;
- the marginal cost per run of a pipeline sweep (2 workers), the slope of wall time between
  sweeps of 20 and 420 runs, without trajectories for both engines and with trajectories
  (MCAP + Rerun) for the fast one;
- the wall time of ``+study=all`` from a clean data directory, and again with all runs cached;
- peak memory, the core count; with ``--big N``, an N-run sweep without trajectories.

Every time is measured in this run; nothing is compared against numbers from elsewhere.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _per_run_seconds(engine: str, rates: np.ndarray) -> list[float]:
    import tetherlift as tl

    system = tl.TetherSystem(86_000, 23_100, 500, 10, 100)
    orbit = tl.InitialOrbit(7516.0)
    options = tl.ENGINES[engine].options_type()
    tl.simulate(system, orbit, tl.InitialAttitude(), tl.Uniform(10.0), options)  # warm-up
    times = []
    for rate in rates:
        start = time.perf_counter()
        attitude, scheme = tl.InitialAttitude(roll_deg=10.0), tl.Uniform(float(rate))
        tl.simulate(system, orbit, attitude, scheme, options)
        times.append(time.perf_counter() - start)
    return times


def _cli(args: list[str], cwd: Path) -> float:
    start = time.perf_counter()
    out = subprocess.run(
        [sys.executable, "-m", "pipeline", *args], cwd=cwd, capture_output=True, text=True
    )
    elapsed = time.perf_counter() - start
    if out.returncode != 0:
        raise RuntimeError(f"pipeline {' '.join(args)} failed:\n{out.stderr}")
    return elapsed


def _sweep_args(n_runs: int, engine: str, trajectories: bool, data: Path) -> list[str]:
    rolls = [0.0] if n_runs <= 140 else [0.0, 10.0, 30.0]
    n_rates = n_runs // len(rolls)
    step = 59.0 / max(n_rates - 1, 1)  # rates spread over 1-60 m/s, as in Fig. 5
    stop = 1.0 + step * (n_rates - 1)
    return [
        "+study=fig5",
        f"study.sweep.deployment.rate_mps={{start: 1.0, stop: {stop!r}, step: {step!r}}}",
        f"study.sweep.initial.roll_deg={rolls}",
        f"integrator={'fast' if engine == 'heyoka' else 'reference'}",
        f"outputs.trajectories={'true' if trajectories else 'false'}",
        "runner.workers=2",
        f"paths.data={data}",
        f"paths.reports={data / 'reports'}",
    ]


def marginal_cost_s(
    engine: str, trajectories: bool, repeats: int, small: int = 20, large: int = 420
) -> float:
    """Median slope of wall time between ``small``- and ``large``-run sweeps, s per run."""
    slopes = []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            tmp = Path(tmp)
            t_small = _cli(_sweep_args(small, engine, trajectories, tmp / "a"), tmp)
            t_large = _cli(_sweep_args(large, engine, trajectories, tmp / "b"), tmp)
        slopes.append((t_large - t_small) / (large - small))
    return statistics.median(slopes)


def study_all_s(repeats: int) -> tuple[float, float]:
    """Median wall of ``+study=all`` from a clean data dir, and of a second, cached, run."""
    first, second = [], []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            tmp = Path(tmp)
            args = ["+study=all", f"paths.data={tmp / 'data'}", f"paths.reports={tmp / 'reports'}"]
            first.append(_cli(args, tmp))
            second.append(_cli(args, tmp))
    return statistics.median(first), statistics.median(second)


def big_sweep_s(n_runs: int) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        step = 59.0 / (n_runs - 1)
        args = [
            "+study=fig5",
            f"study.sweep.deployment.rate_mps={{start: 1.0, stop: 60.0, step: {step!r}}}",
            "study.sweep.initial.roll_deg=[0.0]",
            "outputs.trajectories=false",
            f"paths.data={tmp / 'data'}",
            f"paths.reports={tmp / 'reports'}",
        ]
        return _cli(args, tmp)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="repetitions; medians are shown")
    parser.add_argument("--big", type=int, default=0, help="also time an N-run sweep")
    args = parser.parse_args(argv)
    print(f"cores: {os.cpu_count()}   repeats: {args.repeats} (medians)")

    rates = np.linspace(5.0, 40.0, 21)
    ref = statistics.median(_per_run_seconds("scipy", rates))
    fast = statistics.median(_per_run_seconds("heyoka", rates))
    print("\nper run, one process, uniform deployment, circular case, 21 rates 5-40 m/s:")
    print(f"  scipy (DOP853, rtol 1e-10)  {ref * 1e3:9.3f} ms")
    print(f"  heyoka (Taylor, tol 1e-12)  {fast * 1e3:9.3f} ms   ratio {ref / fast:7.1f}x")

    print("\nmarginal cost per run of a pipeline sweep, 2 workers (slope of wall time):")
    m_ref = marginal_cost_s("scipy", False, args.repeats)
    m_fast_420 = marginal_cost_s("heyoka", False, args.repeats)
    # At < 1 ms a run, 400 runs are within the noise of process start-up: a longer sweep.
    m_fast = marginal_cost_s("heyoka", False, args.repeats, large=4020)
    m_traj = marginal_cost_s("heyoka", True, args.repeats)
    print(f"  scipy,  no trajectories (20 -> 420)    {m_ref * 1e3:9.3f} ms")
    print(f"  heyoka, no trajectories (20 -> 420)    {m_fast_420 * 1e3:9.3f} ms")
    ratio = m_ref / m_fast
    print(f"  heyoka, no trajectories (20 -> 4020)   {m_fast * 1e3:9.3f} ms   ratio {ratio:6.1f}x")
    print(f"  heyoka, MCAP + Rerun    (20 -> 420)    {m_traj * 1e3:9.3f} ms")

    first, cached = study_all_s(args.repeats)
    print(f"\n+study=all from a clean data dir: {first:6.1f} s;  again, cached: {cached:5.1f} s")
    if args.big:
        wall = big_sweep_s(args.big)
        print(f"\n{args.big}-run sweep, no trajectories: {wall:6.1f} s")
    peak_children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    peak_self = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"\npeak memory: pipeline processes {peak_children:.0f} MB, bench {peak_self:.0f} MB")


if __name__ == "__main__":
    main()
