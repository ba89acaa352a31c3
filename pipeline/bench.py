"""Benchmark: the engines side by side, and what the pipeline costs around them.

    python -m pipeline.bench [--quick] [--repeats 3] [--big N]

Every figure is measured in this run, as a median over ``--repeats`` (the machine is shared
and noisy); ratios are against baselines measured in the same run. It prints:

1. the raw integrator cost per run in one process: the reference engine (SciPy), the fast
   engine one run at a time (heyoka, scalar) and many at once (heyoka, SIMD lanes);
2. the pipeline's marginal cost per run (2 workers): the slope of a whole command's wall time
   between a small and a large sweep, without and with trajectory recordings (MCAP + Rerun),
   and its ratio to the raw batched cost. The small sweep is timed before and after the large
   one: how much the same command's time varies is shown beside the slope (``±``), and a
   slope within twice that is said to be no measurement (a 2-core machine shared with others
   can shift a command by a second). Beside it, the same slope of the CPU time, of the main
   process and of its workers: their sum over the number of cores is the least wall time a run
   of a long sweep can take however well the work is spread, which says whether a goal is
   within reach (the wall slope of a short sweep can be lower: its extra runs fill a core that
   the small command leaves idle);
3. ``+study=all`` from a clean data directory, and again with every run cached;
4. with ``--big N``: an N-run sweep without trajectories end to end (report included), its
   peak memory (all processes of the command together) and its memory sampled over time.

It says up front how long it will take; ``--quick`` (one repeat, smaller sweeps) runs in under
a minute here.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

PAGE = os.sysconf("SC_PAGE_SIZE")
TICKS = os.sysconf("SC_CLK_TCK")


class TreeSampler:
    """Samples the resident memory of a process and all its descendants (Linux ``/proc``), and
    the CPU time each of them has used itself (the largest seen: what a process does in its
    last ``every_s`` is not seen; a slope between two commands cancels it, and the pool's
    workers are idle by then). A sample is cheap: a few small reads of ``/proc``."""

    def __init__(self, pid: int, every_s: float = 0.2) -> None:
        self.pid, self.every_s = pid, every_s
        self.samples: list[tuple[float, float]] = []  # (s since start, MB)
        self.cpu_s: dict[int, float] = {}  # pid -> its own user + system CPU, s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._start = time.monotonic()
        self._thread.start()

    def _sample(self) -> float:
        """The tree's memory now, MB; records the CPU time of each of its processes."""
        children: dict[int, list[int]] = {}
        cpu: dict[int, float] = {}
        for entry in os.listdir("/proc"):
            if not entry.isdigit():
                continue
            try:
                with open(f"/proc/{entry}/stat") as fh:
                    fields = fh.read().rsplit(")", 1)[1].split()
            except (OSError, IndexError):
                continue
            children.setdefault(int(fields[1]), []).append(int(entry))
            cpu[int(entry)] = (int(fields[11]) + int(fields[12])) / TICKS
        total, todo = 0, [self.pid]
        while todo:
            pid = todo.pop()
            try:
                with open(f"/proc/{pid}/statm") as fh:
                    total += int(fh.read().split()[1]) * PAGE
            except OSError:
                pass
            if pid in cpu:
                self.cpu_s[pid] = max(self.cpu_s.get(pid, 0.0), cpu[pid])
            todo += children.get(pid, [])
        return total / 2**20

    def _run(self) -> None:
        while not self._stop.is_set():
            self.samples.append((time.monotonic() - self._start, self._sample()))
            self._stop.wait(self.every_s)

    def stop(self) -> float:
        """Stop sampling; the peak, MB."""
        self._stop.set()
        self._thread.join()
        return max((mb for _, mb in self.samples), default=0.0)


@dataclass(frozen=True)
class Run:
    """One command: its wall time, the CPU time of its main process and of the processes it
    started (the pool's workers), s, and its process tree's memory (peak and samples, MB)."""

    wall_s: float
    main_cpu_s: float
    workers_cpu_s: float
    peak_mb: float
    samples: list[tuple[float, float]]


def command(args: list[str], cwd: Path) -> Run:
    """Run ``python -m pipeline ARGS``: its :class:`Run`."""
    return run_python(["-m", "pipeline", *args], cwd)


def run_python(argv: list[str], cwd: Path) -> Run:
    """Run ``python ARGV`` in ``cwd``: its :class:`Run`."""
    start = time.perf_counter()
    proc = subprocess.Popen(
        [sys.executable, *argv],
        cwd=cwd,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    tree = TreeSampler(proc.pid)
    _, err = proc.communicate()
    elapsed = time.perf_counter() - start
    peak = tree.stop()
    if proc.returncode != 0:
        raise RuntimeError(f"python {' '.join(argv)} failed:\n{err}")
    main_cpu = tree.cpu_s.pop(proc.pid, 0.0)
    return Run(elapsed, main_cpu, sum(tree.cpu_s.values()), peak, tree.samples)


def raw_per_run_s(repeats: int, count: int) -> dict[str, float]:
    """Median seconds per run of each engine in this process, on the same runs."""
    import tetherlift as tl

    system, orbit = tl.TetherSystem(86_000, 23_100, 500, 10, 100), tl.InitialOrbit(7516.0)
    rates = np.linspace(5.0, 40.0, count)
    runs = [(system, orbit, tl.InitialAttitude(roll_deg=10.0), tl.Uniform(float(b)),
             tl.SimulatedRelease()) for b in rates]  # fmt: skip
    out: dict[str, list[float]] = {"scipy": [], "heyoka": [], "heyoka_batch": []}
    for name in out:  # warm-up: compiled code, imports
        tl.ENGINES[name].simulate(*runs[0], tl.ENGINES[name].options_type())
    for _ in range(repeats):
        for name in out:
            engine, options = tl.ENGINES[name], tl.ENGINES[name].options_type()
            subset = runs[::8] if name == "scipy" else runs  # the reference is slow
            start = time.perf_counter()
            if hasattr(engine, "simulate_batch"):
                engine.simulate_batch(subset, options)
            else:
                for run in subset:
                    engine.simulate(*run, options)
            out[name].append((time.perf_counter() - start) / len(subset))
    return {name: statistics.median(v) for name, v in out.items()}


def flexible_per_run_s(repeats: int) -> dict[str, float]:
    """The flexible engine on the paper's case (uniform 13.25 m/s, circular orbit, the paper's
    masses) at its default bead count, beside the scalar rigid engine on the same run (medians,
    alternating, after a warm-up that compiles), and the same run with twice the beads: how far
    the metrics still move (the default count is converged when they barely do)."""
    import tetherlift as tl
    from tetherlift.engines.flexible import DEFAULT_BEADS, FlexibleOptions

    run = (tl.TetherSystem(86_000, 23_100, 500, 10, 100), tl.InitialOrbit(7516.0),
           tl.InitialAttitude(), tl.Uniform(13.25), tl.SimulatedRelease())  # fmt: skip
    engines = {"flexible": (tl.ENGINES["flexible"], FlexibleOptions(beads=DEFAULT_BEADS)),
               "heyoka": (tl.ENGINES["heyoka"], tl.HeyokaOptions())}  # fmt: skip
    results = {name: engine.simulate(*run, options) for name, (engine, options) in engines.items()}
    times: dict[str, list[float]] = {name: [] for name in engines}
    for _ in range(max(repeats, 3)):
        for name, (engine, options) in engines.items():
            start = time.perf_counter()
            engine.simulate(*run, options)
            times[name].append(time.perf_counter() - start)
    finer = tl.ENGINES["flexible"].simulate(*run, FlexibleOptions(beads=2 * DEFAULT_BEADS))
    coarse = results["flexible"]
    out = {name: statistics.median(v) for name, v in times.items()}
    out.update(beads=DEFAULT_BEADS, steps=coarse.rhs_evaluations, EA_N=FlexibleOptions().EA_N)
    for metric in ("apogee_gain_km", "delta", "release_time_s"):
        out[metric] = getattr(finer, metric) / getattr(coarse, metric) - 1.0
    return out


def sweep_args(n_runs: int, trajectories: bool, data: Path) -> list[str]:
    rolls = [0.0, 10.0, 30.0, 5.0, 20.0] if n_runs >= 1000 else [0.0]
    n_rates = max(n_runs // len(rolls), 2)
    step = 59.0 / (n_rates - 1)  # rates spread over 1-60 m/s, as in Fig. 5
    return [
        "+study=fig5",
        f"study.sweep.deployment.rate_mps={{start: 1.0, stop: 60.0, step: {step!r}}}",
        f"study.sweep.initial.roll_deg={rolls}",
        f"outputs.trajectories={'true' if trajectories else 'false'}",
        "runner.workers=2",
        f"paths.data={data}",
        f"paths.reports={data / 'reports'}",
    ]


@dataclass(frozen=True)
class Slope:
    """The marginal cost per run from a small and a large sweep's wall times, and how far the
    machine's noise lets it be trusted."""

    per_run_s: float  #: median over repeats of (large - mean of the smalls) / extra runs
    noise_s: float  #: per run: the median spread of the smalls (one command, run twice)
    peak_mb: float  #: the largest memory of the large sweep's process tree
    #: CPU per run, s, the same slope of the CPU time: of the main process, of its workers
    main_cpu_s: float = math.nan
    workers_cpu_s: float = math.nan

    @classmethod
    def of(cls, extra_runs: int, smalls: list[tuple[float, float]], larges: list[float],
           peak_mb: float = 0.0, cpu: tuple[float, float] = (math.nan, math.nan),
           ) -> Slope:  # fmt: skip
        """``smalls``: each repeat's small sweep, timed before and after its large one;
        ``cpu``: the CPU slopes (main process, workers), s a run."""
        slopes = [_slope(extra_runs, pair, t) for pair, t in zip(smalls, larges, strict=True)]
        spread = [abs(a - b) / extra_runs for a, b in smalls]
        return cls(statistics.median(slopes), statistics.median(spread), peak_mb, *cpu)

    def describe_cpu(self, cores: int) -> str:
        """Where the run's time goes: the CPU a run takes in all processes together, and the
        least wall time a run of a long sweep can take on ``cores`` cores however well the work
        is spread. The wall slope can be lower than that: the extra runs of the large sweep
        also fill a core that the small command leaves idle (its start, its report)."""
        # A slope below zero is noise around a cost that does not grow with the runs.
        total = max(self.main_cpu_s, 0.0) + max(self.workers_cpu_s, 0.0)
        return (f"{total * 1e3:8.3f} ms of CPU (main process {_cpu_ms(self.main_cpu_s)}, "
                f"workers {_cpu_ms(self.workers_cpu_s)}): a long sweep on {cores} cores takes "
                f"no less than {total / cores * 1e3:.3f} ms a run")  # fmt: skip

    @property
    def measured(self) -> bool:
        """The slope stands out of the noise: a same command's two times differ by less than
        half the large sweep's extra time."""
        return self.per_run_s > 2.0 * self.noise_s

    def describe(self, baseline_s: float, baseline: str) -> str:
        text = f"{self.per_run_s * 1e3:8.3f} ms ± {self.noise_s * 1e3:.3f}"
        if not self.measured:
            return (f"{text}   not a measurement: within twice the noise (the small command "
                    "timed twice); more --repeats, or a quieter machine")  # fmt: skip
        return f"{text}   {self.per_run_s / baseline_s:5.2f}x {baseline}"


def _cpu_ms(per_run_s: float) -> str:
    """A process's CPU slope, ms a run; one below zero is a process whose CPU does not grow
    with the runs, its slope the noise of two commands' fixed costs."""
    if per_run_s < 0:
        return "~0 (no growth with the runs)"
    return f"{per_run_s * 1e3:.3f}"


def marginal_s(small: int, large: int, trajectories: bool, repeats: int) -> Slope:
    """The :class:`Slope` of a command's wall time between a ``small`` and a ``large`` sweep
    (the small one timed before and after the large one, which also tells the noise), with the
    largest memory of the large sweep's process tree, MB."""
    extra = large - small
    smalls, larges, peaks, main_cpu, workers_cpu = [], [], [], [], []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            tmp = Path(tmp)
            before = command(sweep_args(small, trajectories, tmp / "a"), tmp)
            big = command(sweep_args(large, trajectories, tmp / "b"), tmp)
            after = command(sweep_args(small, trajectories, tmp / "c"), tmp)
        smalls.append((before.wall_s, after.wall_s))
        larges.append(big.wall_s)
        peaks.append(big.peak_mb)
        main_cpu.append(_slope(extra, (before.main_cpu_s, after.main_cpu_s), big.main_cpu_s))
        workers_cpu.append(
            _slope(extra, (before.workers_cpu_s, after.workers_cpu_s), big.workers_cpu_s)
        )
    cpu = (statistics.median(main_cpu), statistics.median(workers_cpu))
    return Slope.of(extra, smalls, larges, max(peaks), cpu)


def _slope(extra_runs: int, smalls: tuple[float, float], large: float) -> float:
    """The extra of ``large`` over the mean of the two ``smalls``, per extra run."""
    return (large - 0.5 * (smalls[0] + smalls[1])) / extra_runs


def study_all_s(repeats: int) -> tuple[float, float]:
    """Median wall of ``+study=all`` from a clean data dir, and of a second, cached, run."""
    first, second = [], []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            tmp = Path(tmp)
            args = ["+study=all", f"paths.data={tmp / 'data'}", f"paths.reports={tmp / 'r'}"]
            first.append(command(args, tmp).wall_s)
            second.append(command(args, tmp).wall_s)
    return statistics.median(first), statistics.median(second)


def _cpu_name() -> str:
    """The CPU's model name (numbers from different machines are not comparable)."""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.partition(":")[2].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m pipeline.bench", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument("--quick", action="store_true", help="one repeat, small sweeps (< 1 min)")
    parser.add_argument("--repeats", type=int, default=3, help="repetitions; medians are shown")
    parser.add_argument("--big", type=int, default=0, help="also run an N-run sweep end to end")
    parser.add_argument(
        "--flexible", action="store_true", help="also the flexible tether's rigid limit (minutes)"
    )
    args = parser.parse_args(argv)
    repeats = 1 if args.quick else args.repeats
    small, large = (20, 10020) if args.quick else (20, 20020)
    small_t, large_t = (10, 210) if args.quick else (20, 420)
    # Measured on 2 cores at a load of about 1 (a busy machine takes up to twice as long).
    estimate_s = (40 if args.quick else 20 + 45 * repeats) + args.big * 1.5e-4
    when = f"{estimate_s:.0f} s" if estimate_s < 90 else f"{estimate_s / 60:.0f} min"
    from tetherlift.engines.heyoka_batch import lanes

    print(f"cores: {os.cpu_count()} ({_cpu_name()})   batch lanes: {lanes()}   repeats: "
          f"{repeats} (medians)   this takes about {when} on an idle 2-core machine, twice "
          "that on a busy one")  # fmt: skip
    sys.stdout.flush()

    raw = raw_per_run_s(repeats, 64 if args.quick else 256)
    print("\n1. raw integrator cost per run, one process (uniform deployment, circular case):")
    print(f"   scipy  (DOP853, rtol 1e-10)        {raw['scipy'] * 1e3:8.3f} ms")
    print(f"   heyoka (Taylor, tol 1e-12), scalar {raw['heyoka'] * 1e3:8.3f} ms   "
          f"{raw['scipy'] / raw['heyoka']:6.1f}x scipy")  # fmt: skip
    print(f"   heyoka, batched (SIMD lanes)       {raw['heyoka_batch'] * 1e3:8.3f} ms   "
          f"{raw['heyoka'] / raw['heyoka_batch']:6.1f}x scalar")  # fmt: skip
    flex = flexible_per_run_s(repeats)
    print(f"   flexible ({flex['beads']} beads, EA {flex['EA_N']:.0e} N), the paper's case "
          f"(uniform 13.25 m/s): {flex['flexible'] * 1e3:.1f} ms, {flex['steps']} steps, "
          f"{flex['flexible'] / flex['heyoka']:.0f}x heyoka scalar on the same run; with twice "
          f"the beads delta moves {flex['delta']:+.1e}, the gain {flex['apogee_gain_km']:+.1e}, "
          f"the release time {flex['release_time_s']:+.1e}")  # fmt: skip
    sys.stdout.flush()
    if args.flexible:
        from tetherlift.engines.flexible.convergence import convergence_table

        print("\n1b. flexible against rigid (gravity=tidal), relative differences:")
        print(f"   {'case':32} {'EA, N':>10} {'beads':>5} {'delta':>9} {'gain':>9} "
              f"{'t release':>9} {'slack':>5} {'steps':>7} {'s':>6}")  # fmt: skip
        for row in convergence_table((1e6, 1e7, 1e8), (2, 4, 8)):
            print(f"   {row['case']:32} {row['EA_N']:10.0e} {row['beads']:5d} "
                  f"{row['delta_rel']:+9.1e} {row['apogee_gain_km_rel']:+9.1e} "
                  f"{row['release_time_s_rel']:+9.1e} {row['slack_episodes']:5.0f} "
                  f"{row['steps']:7d} {row['seconds']:6.2f}")  # fmt: skip
            sys.stdout.flush()

    print("\n2. pipeline marginal cost per run, 2 workers (slope of a command's wall time, and of")
    print("   the CPU time of all its processes together):")
    cores = os.cpu_count() or 1
    plain = marginal_s(small, large, False, repeats)
    batched = raw["heyoka_batch"]
    print(f"   no trajectories ({small} -> {large})    "
          f"{plain.describe(batched, 'the batched raw cost')}   "
          f"peak memory of the process tree {plain.peak_mb:.0f} MB")  # fmt: skip
    print(f"   {'':28}{plain.describe_cpu(cores)}")
    sys.stdout.flush()
    recorded = marginal_s(small_t, large_t, True, repeats)
    print(f"   MCAP + Rerun     ({small_t} -> {large_t})      "
          f"{recorded.describe(batched, 'the batched raw cost')}   "
          f"peak memory of the process tree {recorded.peak_mb:.0f} MB")  # fmt: skip
    print(f"   {'':28}{recorded.describe_cpu(cores)}")
    sys.stdout.flush()

    if not args.quick:
        cold, cached = study_all_s(repeats)
        print(
            f"\n3. +study=all from a clean data dir: {cold:6.1f} s;  again, cached: {cached:5.2f} s"
        )
    if args.big:
        with tempfile.TemporaryDirectory() as tmp:
            big = command(sweep_args(args.big, False, Path(tmp)), Path(tmp))
        wall, peak, samples = big.wall_s, big.peak_mb, big.samples
        print(f"\n4. {args.big:,}-run sweep, no trajectories, report included: {wall:6.1f} s, "
              f"{wall / args.big * 1e3:.3f} ms a run; peak memory of all its processes "
              f"{peak:.0f} MB")  # fmt: skip
        cpu = big.main_cpu_s + big.workers_cpu_s
        print(f"   CPU: {cpu:.1f} s, {cpu / args.big * 1e3:.3f} ms a run (main process "
              f"{big.main_cpu_s:.1f} s, workers {big.workers_cpu_s:.1f} s)")  # fmt: skip
        step = max(1, len(samples) // 20)
        print("   memory over time (s: MB): " + ", ".join(
            f"{t:.0f}: {mb:.0f}" for t, mb in samples[::step]))  # fmt: skip


if __name__ == "__main__":
    main()
