"""The benchmark's arithmetic: a marginal cost is a slope, and a slope inside the machine's
noise is not reported as a number (``python -m pipeline.bench`` itself is run by hand)."""

import math

import pytest

from pipeline import bench
from pipeline.bench import Slope


def test_the_slope_is_the_extra_time_over_the_extra_runs():
    # 4.0 s and 4.2 s for the small sweep, 6.1 s for 10,000 more runs: 0.2 ms a run.
    slope = Slope.of(10_000, [(4.0, 4.2)], [6.1], peak_mb=300)
    assert slope.per_run_s == pytest.approx(2.0e-4)
    assert slope.noise_s == pytest.approx(0.2 / 10_000)
    assert slope.measured
    assert "1.00x the raw cost" in slope.describe(2.0e-4, "the raw cost")


def test_medians_over_repeats():
    smalls = [(4.0, 4.0), (4.0, 4.4), (9.0, 9.0)]  # the third repeat ran on a busy machine
    slope = Slope.of(1_000, smalls, [5.0, 5.2, 10.0])
    assert slope.per_run_s == pytest.approx(1.0e-3)
    assert slope.noise_s == 0.0


@pytest.mark.parametrize("larges", [[4.05], [3.6]])  # a slope inside the noise, or negative
def test_a_slope_inside_the_noise_is_not_a_measurement(larges):
    slope = Slope.of(2_000, [(4.0, 4.5)], larges)
    assert not slope.measured
    text = slope.describe(2.0e-4, "the raw cost")
    assert "not a measurement" in text and "x the raw cost" not in text


def test_cpu_per_run_bounds_the_wall_time_on_the_cores():
    # 45 us of CPU a run in the main process and 232 us in the workers: 0.277 ms of CPU, so on
    # 2 cores no less than 0.1385 ms of wall a run.
    slope = Slope.of(90_000, [(5.0, 5.2)], [19.0], cpu=(45e-6, 232e-6))
    text = slope.describe_cpu(2)
    assert "0.277 ms of CPU (main process 0.045, workers 0.232)" in text
    assert "takes no less than 0.139 ms a run" in text


def test_a_command_reports_the_cpu_of_its_main_process_and_its_workers(tmp_path):
    """A real command: a process pool of two workers, each busy for a while, under a main
    process that is itself busy. Its CPU is seen in the right process, and adds up."""
    script = tmp_path / "busy.py"
    script.write_text(
        "import time, concurrent.futures as cf\n"
        "def spin(s):\n"
        "    end = time.process_time() + s\n"
        "    while time.process_time() < end: pass\n"
        "if __name__ == '__main__':\n"
        "    spin(0.6)\n"
        "    with cf.ProcessPoolExecutor(2) as pool: list(pool.map(spin, [1.0, 1.0]))\n"
        "    spin(0.6)\n"
    )  # what a process does in its last sampling interval is not seen: the bounds allow it
    run = bench.run_python([str(script)], tmp_path)
    assert 0.7 < run.main_cpu_s < 1.6  # its own 1.2 s, without its reaped workers' 2 s
    assert 1.3 < run.workers_cpu_s < 2.4
    assert run.peak_mb > 0


def test_a_cpu_slope_below_zero_is_no_growth_not_a_negative_time():
    # The main process's CPU hardly grows with the runs: its slope is the noise of two
    # commands' fixed costs, and can come out below zero.
    slope = Slope.of(10_000, [(5.0, 5.2)], [9.0], cpu=(-1.2e-6, 232e-6))
    text = slope.describe_cpu(2)
    assert "main process ~0 (no growth with the runs)" in text
    assert "0.232 ms of CPU" in text
    assert "-" not in text.split("ms of CPU")[0]


def test_the_engine_is_set_against_its_bare_propagation_and_dask_against_processes():
    # 0.08 ms of CPU to propagate a run, 0.5 ms for the whole engine: 6.25x. The process
    # runner's slope 0.6 ms a run, the Dask runner's 0.9 ms: 1.5x.
    process = Slope.of(10_000, [(4.0, 4.2)], [10.1])
    dask = Slope.of(10_000, [(6.0, 6.0)], [15.0])
    cost = bench.Cost(propagate_s=8e-5, engine_s=5e-4, process=process, dask=dask)
    assert cost.engine_ratio == pytest.approx(6.25)
    assert cost.dask_ratio == pytest.approx(1.5)
    text = "\n".join(cost.lines())
    assert "0.080 ms of CPU a run" in text and "0.500 ms of CPU a run" in text
    assert "6.25x propagate only" in text
    assert "0.600 ms ± 0.020 a run" in text and "0.900 ms ± 0.000 a run" in text
    assert "1.50x the process runner" in text


def test_no_dask_ratio_from_a_slope_inside_the_noise():
    process = Slope.of(10_000, [(4.0, 4.2)], [10.1])
    noisy = Slope.of(2_000, [(4.0, 4.5)], [4.05])
    cost = bench.Cost(propagate_s=8e-5, engine_s=5e-4, process=process, dask=noisy)
    assert math.isnan(cost.dask_ratio)
    assert "no ratio" in cost.lines()[-1] and "x the process runner" not in cost.lines()[-1]
    assert "not a measurement" in cost.lines()[-1] and "not a measurement" not in cost.lines()[-2]


def test_the_propagate_only_runs_are_the_engines_runs():
    # The fig5 runs: every roll at each rate, over 1-60 m/s.
    runs = bench.fig5_runs(7)
    assert len(runs) == 7
    assert [r[2].roll_deg for r in runs[:3]] == [0.0, 10.0, 30.0]
    assert runs[0][3].rate_mps == 1.0 and runs[-1][3].rate_mps == 60.0


def test_the_bare_propagation_takes_the_engines_steps():
    """The propagate-only baseline integrates each run over the span the engine did: with the
    same integrators and tolerance it takes the same steps (within a step of the few whose
    last step the release cuts)."""
    import tetherlift as tl
    from tetherlift.engines.base import prepare

    runs = bench.fig5_runs(24)
    engine = tl.ENGINES["heyoka_batch"]
    results = engine.simulate_batch(runs, engine.options_type())
    ends = [r.release_time_s * prepare(*run, None).n for run, r in zip(runs, results, strict=True)]
    _, steps = bench.propagate_only_cpu_s(runs, ends, engine.options_type().tol)
    engine_steps = sum(r.rhs_evaluations for r in results)
    assert all(r.status == "released" for r in results)
    assert abs(steps - engine_steps) <= len(runs) // 4, (steps, engine_steps)
