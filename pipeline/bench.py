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
2b. the engine at its integrator's cost, on runs of the paper's Fig. 5 sweep: the CPU per run
   of the batched engine's own integrators propagating each run over the span the engine
   integrated it (no events, no callbacks, no tension), of the whole batched engine, their
   ratio; beside them the pipeline's wall slope per run on the process runner (from 2) and on
   ``runner=dask`` (a local Dask cluster of 2 workers, as conf/runner/dask.yaml starts it),
   and the Dask runner's over the process runner's;
3. ``+study=all`` from a clean data directory, and again with every run cached;
4. with ``--big N``: an N-run sweep without trajectories end to end (report included), its
   peak memory (all processes of the command together) and its memory sampled over time.

It says up front how long it will take; ``--quick`` (one repeat, smaller sweeps) runs in about
a minute and a half here.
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


def fig5_runs(count: int) -> list[tuple]:
    """``count`` runs of the paper's Fig. 5 sweep (uniform 1-60 m/s, roll 0, 10 and 30 deg, the
    circular paper system): the rates spread over the range, every roll at each rate."""
    import tetherlift as tl

    system, orbit = tl.TetherSystem(86_000, 23_100, 500, 10, 100), tl.InitialOrbit(7516.0)
    rolls = (0.0, 10.0, 30.0)
    rates = np.linspace(1.0, 60.0, -(-count // len(rolls))).tolist()
    return [(system, orbit, tl.InitialAttitude(roll_deg=roll), tl.Uniform(rate),
             tl.SimulatedRelease()) for rate in rates for roll in rolls][:count]  # fmt: skip


def _bare_wait_integrator(tol: float, width: int):
    """The batched engine's fixed-length integrator of ``width`` lanes without its event on
    ``sin alpha``: the wait's bare integration."""
    import heyoka as hy

    from tetherlift.engines.heyoka_batch import _has_avx512
    from tetherlift.engines.heyoka_cache import compiled
    from tetherlift.engines.heyoka_engine import _fixed_length_system

    system, n_pars = _fixed_length_system()
    extra = {"force_avx512": True} if width == 8 and _has_avx512() else {}
    return compiled(lambda: hy.taylor_adaptive_batch(
        system, np.ones((8, width)), tol=tol, pars=np.zeros((n_pars, width)), **extra))  # fmt: skip


def propagate_only_cpu_s(
    runs: list[tuple], release_tau: list[float], tol: float
) -> tuple[float, int]:
    """CPU seconds to integrate ``runs`` with the batched engine's own integrators at ``tol``,
    and nothing else: no event, no callback, no tension, no sampling; and the steps taken by
    the runs' lanes (a lane that pads a block not counted). ``lanes()`` runs at a time
    (grouped by length law and segment count, sorted by deployment time, as the engine
    deploys them), each lane ``propagate_until`` its own segment ends, then its own
    ``release_tau`` (the end of its run as the engine integrated it, dimensionless time).
    Only the integrators' calls are timed: their inputs are made before."""
    from tetherlift.engines.base import prepare
    from tetherlift.engines.heyoka_batch import _batch_integrator, lanes

    width = lanes()
    wait = _bare_wait_integrator(tol, width)
    setups = [prepare(*run, None) for run in runs]
    groups: dict[tuple, list[int]] = {}
    for i, (run, s) in enumerate(zip(runs, setups, strict=True)):
        groups.setdefault((run[3].law, len(s.segments)), []).append(i)
    cpu, steps = 0.0, 0
    for (law, count), members in groups.items():
        members.sort(key=lambda i: setups[i].tau_dep)
        deploy = _batch_integrator(law, tol, width) if count else None
        for first in range(0, len(members), width):
            block = members[first : first + width]
            pad = block + [block[-1]] * (width - len(block))
            systems, s_of = [runs[i][0] for i in pad], [setups[i] for i in pad]
            y0 = np.array([s.y0 for s in s_of]).T
            segments = [(np.array([
                [*s.segments[k][1], 1.0 / s.n, 1.0 / (s.a_km * 1e3),
                 sy.tether_mass_kg / sy.max_length_m / sy.total_mass_kg,
                 sy.payload_mass_kg / sy.total_mass_kg]
                for sy, s in zip(systems, s_of, strict=True)]).T,
                np.array([s.segments[k][0] for s in s_of])) for k in range(count)]  # fmt: skip
            wait_pars = np.array([
                [sy.max_length_m / (s.a_km * 1e3),
                 sy.tether_mass_kg / sy.max_length_m / sy.total_mass_kg * sy.max_length_m,
                 sy.payload_mass_kg / sy.total_mass_kg]
                for sy, s in zip(systems, s_of, strict=True)]).T  # fmt: skip
            tau_dep = np.array([s.tau_dep for s in s_of])
            ends = np.array([release_tau[i] for i in pad])
            calls = [(deploy, *segment) for segment in segments] + [(wait, wait_pars, ends)]
            for k, (ta, pars, targets) in enumerate(calls):
                begin = time.process_time()
                if k == 0 and ta is deploy:  # the start of deployment
                    ta.set_time(np.zeros(width))
                    ta.state[:] = y0
                elif ta is wait:  # the wait at full length, from the end of deployment
                    ta.state[:] = y0 if deploy is None else deploy.state
                    ta.set_time(tau_dep)
                ta.pars[:] = pars
                ta.propagate_until(targets)
                cpu += time.process_time() - begin
                steps += sum(r[3] for r in ta.propagate_res[: len(block)])
    return cpu, steps


def engine_cost_s(repeats: int, count: int) -> tuple[float, float]:
    """The batched engine's CPU per run on ``count`` runs of Fig. 5 (:func:`fig5_runs`), and
    the same runs' propagate-only CPU per run (:func:`propagate_only_cpu_s`, each run to the
    instant the engine ended it): medians over ``repeats``, alternating, after a warm-up."""
    import tetherlift as tl
    from tetherlift.engines.base import prepare

    runs = fig5_runs(count)
    engine = tl.ENGINES["heyoka_batch"]
    options = engine.options_type()
    results = engine.simulate_batch(runs, options)  # warm-up, and where each run ends
    release_tau = []  # a run not released ends at the end of its wait
    for run, result in zip(runs, results, strict=True):
        s = prepare(*run, None)
        end = result.release_time_s
        release_tau.append(end * s.n if math.isfinite(end) else s.tau_stop)
    propagate_only_cpu_s(runs, release_tau, options.tol)  # warm-up: its integrator compiles
    bare, full = [], []
    for _ in range(repeats):
        bare.append(propagate_only_cpu_s(runs, release_tau, options.tol)[0] / count)
        _forget_margin_instants()  # each repeat meets its runs' schemes as a sweep does: anew
        start = time.process_time()
        engine.simulate_batch(runs, options)
        full.append((time.process_time() - start) / count)
    return statistics.median(bare), statistics.median(full)


def _forget_margin_instants() -> None:
    """Empty the engines' store of each scheme's margin instant
    (:func:`tetherlift.tension.margin_from_s`), where the engine keeps one."""
    from tetherlift import tension

    cached = getattr(tension, "_margin_from_s", None)
    if hasattr(cached, "cache_clear"):
        cached.cache_clear()


@dataclass(frozen=True)
class Cost:
    """The engine at its integrator's cost, and the pipeline's marginal cost on two runners:
    CPU per run of the propagation alone and of the whole batched engine, s; the process
    runner's and the Dask runner's wall slopes (:class:`Slope`)."""

    propagate_s: float
    engine_s: float
    process: Slope
    dask: Slope

    @property
    def engine_ratio(self) -> float:
        """The engine's CPU over its bare propagation's."""
        return self.engine_s / self.propagate_s

    @property
    def dask_ratio(self) -> float:
        """The Dask runner's marginal cost per run over the process runner's (NaN when either
        slope is inside its noise: no measurement)."""
        if not (self.process.measured and self.dask.measured):
            return math.nan
        return self.dask.per_run_s / self.process.per_run_s

    def lines(self) -> list[str]:
        """The columns, one line each."""
        dask = (f"{self.dask_ratio:5.2f}x the process runner" if math.isfinite(self.dask_ratio)
                else "no ratio: a slope within twice its noise")  # fmt: skip
        noise = {s: "" if s.measured else "   not a measurement: within twice the noise"
                 for s in (self.process, self.dask)}  # fmt: skip
        return [
            f"   propagate only (no events, callbacks, tension) {self.propagate_s * 1e3:8.3f} ms "
            "of CPU a run",
            f"   the batched engine                             {self.engine_s * 1e3:8.3f} ms "
            f"of CPU a run   {self.engine_ratio:5.2f}x propagate only",
            f"   pipeline, process runner (2 workers)           {self.process.per_run_s * 1e3:8.3f}"
            f" ms ± {self.process.noise_s * 1e3:.3f} a run (wall slope){noise[self.process]}",
            f"   pipeline, runner=dask (LocalCluster, 2 workers) {self.dask.per_run_s * 1e3:7.3f}"
            f" ms ± {self.dask.noise_s * 1e3:.3f} a run (wall slope)   {dask}{noise[self.dask]}",
        ]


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


def sweep_args(n_runs: int, trajectories: bool, data: Path, runner: str = "process") -> list[str]:
    rolls = [0.0, 10.0, 30.0, 5.0, 20.0] if n_runs >= 1000 else [0.0]
    n_rates = max(n_runs // len(rolls), 2)
    step = 59.0 / (n_rates - 1)  # rates spread over 1-60 m/s, as in Fig. 5
    return [
        "+study=fig5",
        f"runner={runner}",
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


def marginal_s(
    small: int, large: int, trajectories: bool, repeats: int, runner: str = "process"
) -> Slope:
    """The :class:`Slope` of a command's wall time between a ``small`` and a ``large`` sweep
    (the small one timed before and after the large one, which also tells the noise), with the
    largest memory of the large sweep's process tree, MB."""
    extra = large - small
    smalls, larges, peaks, main_cpu, workers_cpu = [], [], [], [], []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            tmp = Path(tmp)
            before = command(sweep_args(small, trajectories, tmp / "a", runner), tmp)
            big = command(sweep_args(large, trajectories, tmp / "b", runner), tmp)
            after = command(sweep_args(small, trajectories, tmp / "c", runner), tmp)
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
    cost_runs = 128 if args.quick else 512
    # Measured on 2 cores at a load of about 1 (a busy machine takes up to twice as long).
    estimate_s = (70 if args.quick else 20 + 80 * repeats) + args.big * 1.5e-4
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
    dask = marginal_s(small, large, False, repeats, runner="dask")
    bare, engine = engine_cost_s(repeats, cost_runs)
    print(f"\n2b. the engine at its integrator's cost ({cost_runs} runs of Fig. 5, one process; "
          f"the pipeline's slopes {small} -> {large} runs, no trajectories):")  # fmt: skip
    for line in Cost(bare, engine, plain, dask).lines():
        print(line)
    print(f"   {'':4}dask: {dask.describe_cpu(cores)}")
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
