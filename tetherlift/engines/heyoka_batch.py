"""The batched fast engine: many runs at once in the SIMD lanes of heyoka's batch integrators.

The same compiled Eq. (2) and length laws as :mod:`tetherlift.engines.heyoka_engine`, the same
phases and release rule, integrated :func:`lanes` runs at a time (two SIMD vectors: 8 with
AVX2, 16 with AVX-512). Each lane is an independent integration with its own step sizes, so a
run's numbers do not depend on the runs beside it or on the number of lanes; they agree with
the scalar engine to round-off (its steps are the same; only where a step is cut differs).

How the two phases use the lanes:

1. *Deployment* (no events): the runs of one length law and segment count are sorted by
   deployment time and integrated ``lanes`` at a time, segment by segment, each lane to its
   own segment end: one ``propagate_until`` per segment.
2. *The wait at full length*: in batch mode a terminal event in one lane stops every lane
   (checked on heyoka 7.13), so the release is found with a *non-terminal* event on
   ``sin alpha`` and the dense output. The lanes advance one step at a time, each lane's step
   bounded by its own end of the wait (so that it takes the steps the scalar engine takes);
   after a step, the crossings it found are examined in time order, the state at the first
   upward crossing with ``cos alpha > 0`` (dense output) is the release, and a lane whose run
   has finished takes the next waiting run.

The release metrics of all released runs are computed at once
(:func:`tetherlift.release.release_metrics_of` on arrays).
"""

from __future__ import annotations

import functools
import os
from collections.abc import Sequence
from dataclasses import dataclass
from time import monotonic
from typing import ClassVar

import numpy as np

from ..deployment import DeploymentScheme, LengthLaw
from ..params import InitialAttitude, InitialOrbit, TetherSystem
from ..release import (
    SimulatedRelease,
    release_metrics_of,
    released_at_deployment_end,
)
from ..result import (
    FAILED,
    METRIC_NAMES,
    NO_RELEASE,
    RELEASED,
    RunResult,
    sample_times_s,
    tension_metrics,
)
from ..result import trajectory_from_states as _trajectory
from .base import (
    STEPS_BETWEEN_CHECKS,
    OutOfWallTime,
    Setup,
    non_finite,
    out_of_time,
    prepare,
)
from .heyoka_cache import compiled
from .heyoka_engine import (
    Crossings,
    HeyokaOptions,
    Wait,
    _deployment_system,
    _fixed_length_system,
)
from .heyoka_tension import COMPILED_TENSION
from .taylor_tension import TaylorPieces

_INTEGRATORS: dict[tuple, object] = {}


@dataclass(frozen=True)
class HeyokaBatchOptions(HeyokaOptions):
    """Options of the batched fast engine (``integrator.engine=heyoka_batch``), those of the
    scalar one. The number of lanes is the machine's: it does not change a result."""

    engine: ClassVar[str] = "heyoka_batch"


def lanes() -> int:
    """Runs per batch integrator: two SIMD vectors' worth, 16 where the CPU has AVX-512, else
    twice heyoka's SIMD width (8 with AVX2).

    Two vectors, not one: the Python around each step (the tension's record of it, the wait's
    checks) costs the same for any number of lanes, so two vectors share it over twice the runs;
    more lanes gain nothing on mixed runs, whose short runs leave lanes idle. ``TETHERLIFT_LANES``
    overrides it (the tests run 1, 4, 8 and 16 lanes to show that results do not depend on it).
    """
    if os.environ.get("TETHERLIFT_LANES"):
        return int(os.environ["TETHERLIFT_LANES"])
    return 2 * _simd_width()


@functools.cache
def _simd_width() -> int:
    """The CPU's SIMD width in doubles, found once: every batch asks, and the answer needs
    /proc/cpuinfo and heyoka."""
    import heyoka as hy

    return 8 if _has_avx512() else int(hy.recommended_simd_size())


@functools.cache
def _has_avx512() -> bool:
    try:
        with open("/proc/cpuinfo") as fh:
            return " avx512f " in f" {fh.read(1 << 16)} "
    except OSError:
        return False


def _batch_integrator(law: LengthLaw | None, tol: float, width: int):
    """The compiled batch integrator of ``width`` lanes: deployment with ``law`` (no events),
    or, for ``law=None``, the fixed-length wait with the crossings of ``sin alpha``."""
    key = (law, tol, width)
    if key in _INTEGRATORS:
        return _INTEGRATORS[key]
    import heyoka as hy

    extra = {"force_avx512": True} if width == 8 and _has_avx512() else {}
    if law is None:
        system, n_pars = _fixed_length_system()
        alpha = system[4][0]
        extra["nt_events"] = [hy.nt_event_batch(hy.sin(alpha), callback=Crossings())]
    else:
        system, n_pars = _deployment_system(law)
    ta = compiled(
        lambda: hy.taylor_adaptive_batch(
            system, np.ones((8, width)), tol=tol, pars=np.zeros((n_pars, width)), **extra
        )
    )
    _step_views(ta)  # the step record relies on them: checked once per integrator
    _INTEGRATORS[key] = ta
    return ta


class _Run:
    """One run's bookkeeping on its way through the lanes."""

    __slots__ = ("failed", "grid", "index", "late", "orbit", "piece", "samples", "setup",
                 "started", "steps", "system", "wait", "y_dep")  # fmt: skip

    def __init__(self, index: int, system: TetherSystem, orbit: InitialOrbit, setup: Setup):
        self.index, self.system, self.orbit, self.setup = index, system, orbit, setup
        self.steps = 0
        self.started = monotonic()  # reset when the run enters its lanes
        self.failed: str | None = None
        self.late = False  # failed on the wall clock: no result (OutOfWallTime)
        self.y_dep: np.ndarray = setup.y0
        self.wait = Wait()  # the crossings and the release
        self.piece = -1  # the piece of the tension's table being integrated
        self.grid: np.ndarray | None = None  # sample times (tau) of a trajectory
        self.samples: list[np.ndarray] = []  # rows: tau, then the state

    @property
    def active(self) -> bool:
        return self.failed is None


#: Runs integrated together by one call of the batched engine (see ``simulate_batch``).
RUNS_AT_ONCE = 128


class HeyokaBatchEngine:
    """The batched fast engine (``integrator.engine=heyoka_batch``)."""

    name = "heyoka_batch"
    model = "rigid"
    options_type = HeyokaBatchOptions

    def version(self) -> str:
        from importlib.metadata import version

        # One lane is compiled as scalar code, with the scalar libm: its numbers differ from
        # the vector code's in the last bits (2 to 16 lanes give the same bits), so it is
        # another model.
        scalar = " scalar" if lanes() == 1 else ""
        return f"heyoka {version('heyoka')} batch{scalar}"

    def simulate(
        self,
        system: TetherSystem,
        orbit: InitialOrbit,
        attitude: InitialAttitude,
        scheme: DeploymentScheme,
        release: SimulatedRelease,
        options: HeyokaBatchOptions,
        sample_dt_s: float | None = None,
    ) -> RunResult:
        """One run: a batch of one."""
        return self.simulate_batch(
            [(system, orbit, attitude, scheme, release)], options, sample_dt_s
        )[0]

    def simulate_batch(
        self,
        runs: Sequence[tuple],
        options: HeyokaBatchOptions,
        sample_dt_s: float | None = None,
    ) -> list[RunResult]:
        """Many runs, each ``(system, orbit, attitude, scheme, release)``; results in order.

        Integrated :data:`RUNS_AT_ONCE` at a time: the tension keeps the steps' Taylor coefficients
        (a few hundred steps of a paper's run; a long run's are evaluated chunk by chunk as it goes,
        :class:`tetherlift.engines.taylor_tension.TaylorPieces`), so memory stays flat however many
        runs are given and however long they are; more at once would not fill the lanes better. A
        run over its wall-clock budget raises :class:`~tetherlift.engines.base.OutOfWallTime` once
        the others are done, with their results (``None`` for those out of time).
        """
        out: list[RunResult | None] = []
        late: list[str] = []
        for start in range(0, len(runs), RUNS_AT_ONCE):
            out += self._simulate_batch(
                runs[start : start + RUNS_AT_ONCE], options, sample_dt_s, late
            )
        if late:  # no result for them, and the others' kept
            raise OutOfWallTime(late[0], results=out)
        return out

    def _simulate_batch(self, runs, options, sample_dt_s, late: list[str]) -> list:
        width = lanes()
        states = []
        steps_of = TaylorPieces(COMPILED_TENSION)  # every step, for the tension
        for i, (system, orbit, attitude, scheme, release) in enumerate(runs):
            run = _Run(
                i, system, orbit, prepare(system, orbit, attitude, scheme, release, sample_dt_s)
            )
            steps_of.add_run(system, orbit, run.setup.margin_from_s)  # as run i
            if sample_dt_s is not None:
                s = run.setup
                run.grid = sample_times_s(sample_dt_s, s.t_dep_s, s.tau_stop / s.n) * s.n
                run.samples.append(np.concatenate([[0.0], s.y0])[None, :])
            states.append(run)
        groups: dict[tuple, list[_Run]] = {}
        for run, (_, _, _, scheme, _) in zip(states, runs, strict=True):
            if run.setup.segments:
                groups.setdefault((scheme.law, len(run.setup.segments)), []).append(run)
        for (law, count), members in groups.items():
            members.sort(key=lambda r: r.setup.tau_dep)  # lanes of similar length
            ta = _batch_integrator(law, options.tol, width)
            for start in range(0, len(members), width):
                _deploy(ta, members[start : start + width], law, count, options, width, steps_of)
        waiting = []
        for run in states:
            if run.active and released_at_deployment_end(run.y_dep):
                run.wait.release_tau, run.wait.release_state = run.setup.tau_dep, run.y_dep
                if not run.setup.segments:  # released at its first instant: no step at all
                    steps_of.add_point(run.index, None, (), 0.0, run.setup.y0)
            elif run.active:
                waiting.append(run)
        if waiting:
            ta = _batch_integrator(None, options.tol, width)
            _wait(ta, waiting, options, width, steps_of)
        late += [run.failed for run in states if run.late]
        return _results(states, runs, self.name, steps_of.tension())


def _evaluate(c_out, times: dict[int, list[float]], width: int) -> dict[int, np.ndarray]:
    """States ``(n, 8)`` of each lane at its ``times`` from a batch continuous output, in one
    call (every lane's times padded with a time inside its own bounds)."""
    count = max((len(t) for t in times.values()), default=0)
    if count == 0:
        return {}
    lo, hi = (np.asarray(b, dtype=float) for b in c_out.bounds)
    grid = np.tile(lo, (count, 1))
    for lane, t in times.items():
        grid[: len(t), lane] = t
        grid[len(t) :, lane] = lo[lane]
    grid = np.clip(grid, np.minimum(lo, hi), np.maximum(lo, hi))
    out = np.asarray(c_out(grid))  # (count, 8, width)
    return {lane: out[: len(t), :, lane] for lane, t in times.items()}


def _deploy(ta, block: list[_Run], law, count: int, options, width: int, steps_of) -> None:
    """Integrate the deployment of ``block`` (at most ``width`` runs), segment by segment."""
    import heyoka as hy

    pad = block + [block[-1]] * (width - len(block))  # empty lanes repeat the last run
    started = monotonic()
    for run in block:
        run.started = started
    ta.set_time(np.zeros(width))
    ta.state[:] = np.array([run.setup.y0 for run in pad]).T
    sampling = block[0].grid is not None
    for k in range(count):
        columns = []
        for run in pad:
            s, system = run.setup, run.system
            m = system.total_mass_kg
            tail = (
                1.0 / s.n,
                1.0 / (s.a_km * 1e3),
                system.tether_mass_kg / system.max_length_m / m,
            )
            columns.append([*s.segments[k][1], *tail, system.payload_mass_kg / m])
        ta.pars[:] = np.array(columns).T
        targets = np.array([run.setup.segments[k][0] for run in pad])
        for run in block:
            run.piece = steps_of.add_piece(run.index, law, run.setup.segments[k][1])

        lane_piece = np.full(width, -1)  # -1: the lane's steps are not recorded
        for lane, run in enumerate(block):
            lane_piece[lane] = run.piece if run.active else -1

        # After each step, every lane's step for the tension: a copy of heyoka's Taylor
        # coefficients, read through its own arrays (views it updates in place, checked when
        # the integrator was made; a continuous output would cost more: it compiles code).
        record = steps_of.step_recorder(lane_piece, ta.time, ta.last_h, ta.tc)
        for lane in range(len(block), width):
            targets[lane] = float(ta.time[lane])  # empty lanes stay put
        while True:
            start = np.array(ta.time)
            for lane, run in enumerate(block):
                if not run.active:
                    targets[lane] = start[lane]
            used = max((r.steps for r in block if r.active), default=0)
            chunk = min(max(options.max_steps - used, 1), STEPS_BETWEEN_CHECKS)
            c_out = ta.propagate_until(
                targets, max_steps=chunk, c_output=sampling, callback=record, write_tc=True
            )[0]
            time = np.array(ta.time)
            again = False
            # Fetched once for all lanes: each fetch builds every lane's tuple.
            results = ta.propagate_res
            finite = (np.isfinite(ta.state).all(axis=0) & np.isfinite(time)).tolist()
            for lane, run in enumerate(block):
                if not run.active or start[lane] == targets[lane]:
                    continue
                outcome, _, _, steps = results[lane]
                run.steps += steps
                if not finite[lane]:
                    run.failed = non_finite("deployment", time[lane], run.setup.n)
                elif time[lane] == targets[lane]:
                    pass  # at its segment's end (heyoka reports step_limit for every lane of
                    # a call that ran out of steps, those done with it included)
                elif outcome == hy.taylor_outcome.step_limit and run.steps >= options.max_steps:
                    run.failed = f"deployment: more than {options.max_steps} steps"
                elif outcome == hy.taylor_outcome.step_limit and out_of_time(run.started):
                    run.failed = f"deployment: {out_of_time(run.started)}"
                    run.late = True
                elif outcome == hy.taylor_outcome.step_limit:
                    again = True  # the call's share of steps ran out, not this run's budget
                elif outcome != hy.taylor_outcome.time_limit:
                    run.failed = f"deployment: heyoka stopped with {outcome!r}"
                if not run.active:  # park the lane: finite, going nowhere
                    lane_piece[lane] = -1
                    ta.state[:, lane] = run.setup.y0
                    _set_lane_time(ta, lane, 0.0)
                    time[lane] = 0.0
            if sampling:  # grid points inside the segment, and the segment's end
                wanted = {}
                for lane, run in enumerate(block):
                    if run.active and time[lane] > start[lane]:
                        g = run.grid
                        inside = g[(g > start[lane]) & (g < time[lane])].tolist()
                        wanted[lane] = (
                            [*inside, time[lane]] if time[lane] == targets[lane] else inside
                        )
                for lane, states in _evaluate(c_out, wanted, width).items():
                    block[lane].samples.append(np.column_stack([wanted[lane], states]))
            if not again:
                break
        for lane, run in enumerate(block):
            steps_of.end_piece(run.piece, float(ta.time[lane]))
    for lane, run in enumerate(block):
        if run.active:
            run.y_dep = np.array(ta.state[:, lane])


def _step_views(ta) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``ta.time``, ``ta.last_h`` and ``ta.tc``: views of the integrator's own arrays, which
    it updates in place after each step (heyoka 7.13), so a step's callback reads them without
    fetching them (:func:`_batch_integrator` checks each integrator it makes). A heyoka that
    returned copies would have every step recorded with the first one's numbers: refused
    here (two fetches must share their memory)."""
    views, again = (ta.time, ta.last_h, ta.tc), (ta.time, ta.last_h, ta.tc)
    if not all(np.may_share_memory(a, b) for a, b in zip(views, again, strict=True)):
        raise RuntimeError(
            "this heyoka returns copies of a batch integrator's time, last_h or tc, not views: "
            "the batched engine cannot record its steps (use integrator.engine=heyoka)"
        )
    return views


def _wait(ta, queue: list[_Run], options, width: int, steps_of) -> None:
    """The wait at full length of every run in ``queue``, ``width`` lanes at a time.

    Step by step (``ta.step``, each lane bounded by its own end of the wait), so that each
    lane takes exactly the steps the scalar engine takes; after a step only the lanes with
    something to look at (a crossing, the end of the wait, an overflow, the step budget, a
    trajectory to sample) are examined one by one.
    """
    import heyoka as hy

    crossings = ta.nt_events[0].callback.events
    pending = list(reversed(queue))  # pop() takes the next run
    lane_run: list[_Run | None] = [None] * width
    time = np.array(ta.time)
    stop = np.zeros(width)  # each lane's end of the wait (its own time when idle)
    budget = np.zeros(width)  # steps left
    lane_piece = np.full(width, -1)  # the piece of each lane's run, for its steps' record
    busy = np.zeros(width, dtype=bool)
    sampling = queue[0].grid is not None
    success = (hy.taylor_outcome.success, hy.taylor_outcome.time_limit)
    steps_taken = 0
    while True:
        steps_taken += 1
        late = np.zeros(width, dtype=bool)
        if steps_taken % STEPS_BETWEEN_CHECKS == 0:  # now and then: the wall clock
            late = np.array([busy[i] and bool(out_of_time(lane_run[i].started))
                             for i in range(width)])  # fmt: skip
        refilled = []
        for lane in np.flatnonzero(~busy):
            if not pending:
                break
            refilled.append(lane)
            run = lane_run[lane] = pending.pop()
            s, system = run.setup, run.system
            m = system.total_mass_kg
            rho_over_m = system.tether_mass_kg / system.max_length_m / m
            ta.state[:, lane] = run.y_dep
            ta.pars[:, lane] = [  # as the scalar engine's, to the last bit
                system.max_length_m / (s.a_km * 1e3),
                rho_over_m * system.max_length_m,
                system.payload_mass_kg / m,
            ]
            time[lane], stop[lane] = s.tau_dep, s.tau_stop
            budget[lane] = options.max_steps - run.steps
            run.started = monotonic()
            run.piece = lane_piece[lane] = steps_of.add_piece(run.index, None, ())
            busy[lane] = True
            ta.reset_cooldowns(lane)
        if refilled:
            _set_lane_times(ta, refilled, time[refilled])
        if not busy.any():
            return
        stop[~busy] = time[~busy]  # an idle lane takes zero-length steps
        crossings.clear()
        start = time
        ta.step(stop - start, write_tc=True)
        time = np.array(ta.time)
        budget -= busy
        steps_of.add_steps(np.where(busy, lane_piece, -1), start, time - start, ta.tc)
        found: dict[int, list[tuple[float, int]]] = {}
        for lane, tau, direction in crossings:
            found.setdefault(lane, []).append((tau, direction))
        finite = np.isfinite(ta.state).all(axis=0) & np.isfinite(time)
        look = busy & ((time >= stop) | ~finite | (budget <= 0) | late)
        look[list(found)] = True
        grid_points: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        if sampling:
            look |= busy
            grid_points = _grid_points_in_step(ta, lane_run, busy, start, time)
        for lane in np.flatnonzero(look):
            run = lane_run[lane]
            at = functools.partial(_dense, ta, lane, time=time)
            released = run.wait.examine(found.get(lane, []), at)
            end = run.wait.release_tau if released else time[lane]
            if sampling and end > start[lane]:
                _sample_wait(ta, run, lane, end, released, time, grid_points[lane])
            if not released:
                outcome = ta.step_res[lane][0]
                if not finite[lane]:
                    run.failed = non_finite("post-deployment", end, run.setup.n)
                elif budget[lane] <= 0:
                    run.failed = f"post-deployment: more than {options.max_steps} steps"
                elif late[lane]:
                    run.failed = f"post-deployment: {out_of_time(run.started)}"
                    run.late = True
                elif outcome not in success:
                    run.failed = f"post-deployment: heyoka stopped with {outcome!r}"
                elif time[lane] < stop[lane]:
                    continue  # still waiting
            run.steps = options.max_steps - int(budget[lane])
            steps_of.end_piece(run.piece, end)
            lane_run[lane], busy[lane] = None, False  # the lane is free
            if not run.active:  # a finite state for the idle lane
                ta.state[:, lane] = run.y_dep
                time[lane] = run.setup.tau_dep
                _set_lane_time(ta, lane, run.setup.tau_dep)


def _grid_points_in_step(ta, lane_run, busy, start, time) -> dict[int, tuple]:
    """Each busy lane's trajectory grid points in the step just taken, ``(tau, states)``:
    the dense output evaluated for every lane at once, one call per point (not per lane and
    point); a lane's states do not depend on the times asked of the others."""
    points = {}
    for lane in np.flatnonzero(busy):
        g = lane_run[lane].grid
        points[lane] = g[(g > start[lane]) & (g <= time[lane])]
    count = max((t.size for t in points.values()), default=0)
    states = {lane: np.empty((t.size, 8)) for lane, t in points.items()}
    for k in range(count):
        times = time.copy()  # a lane with no k-th point stays at its own time
        for lane, t in points.items():
            if k < t.size:
                times[lane] = t[k]
        out = np.array(ta.update_d_output(times))
        for lane, t in points.items():
            if k < t.size:
                states[lane][k] = out[:, lane]
    return {lane: (points[lane], states[lane]) for lane in points}


def _sample_wait(ta, run: _Run, lane: int, end: float, released: bool, time, in_step) -> None:
    """The trajectory's grid points in the step just taken up to ``end`` (and the release
    itself); ``in_step``: the step's grid points and their states."""
    tau, states = in_step
    if released:
        keep = tau < end
        tau = np.append(tau[keep], end)
        states = np.vstack([states[keep], _dense(ta, lane, end, time)])
    if tau.size:
        run.samples.append(np.column_stack([tau, states]))


def _set_lane_time(ta, lane: int, tau: float) -> None:
    _set_lane_times(ta, [lane], [tau])


def _set_lane_times(ta, lanes, taus) -> None:
    """Set some lanes' times. heyoka keeps time in double-length form (``dtime``, high and low
    parts); ``set_time`` would zero every lane's low part and nudge the neighbours."""
    high, low = (np.array(part) for part in ta.dtime)
    broken = ~(np.isfinite(high) & np.isfinite(low))  # failed lanes: parked anyway
    high[broken], low[broken] = 0.0, 0.0
    high[lanes], low[lanes] = taus, 0.0
    ta.set_dtime(high, low)


def _dense(ta, lane: int, tau: float, time: np.ndarray) -> np.ndarray:
    """The state of ``lane`` at ``tau`` inside its last step (dense output)."""
    times = time.copy()  # every other lane at its own time: inside its own last step
    times[lane] = tau
    return np.array(ta.update_d_output(times)[:, lane])


def _results(states: list[_Run], runs, engine: str, tensions) -> list[RunResult]:
    """RunResults in run order; the release metrics of all released runs computed at once."""
    released = [r for r in states if r.active and r.wait.release_tau is not None]
    metrics: dict[int, dict] = {}
    if released:
        values = release_metrics_of(
            np.array([r.wait.release_state for r in released]).T,
            np.array([r.wait.release_tau / r.setup.n for r in released]),
            a_km=np.array([r.setup.a_km for r in released]),
            n_rad_s=np.array([r.setup.n for r in released]),
            r2_km=np.array([r.system.payload_offset_km for r in released]),
            apogee_km=np.array([r.orbit.apogee_radius_km for r in released]),
            perigee_km=np.array([r.orbit.perigee_radius_km for r in released]),
        )
        # Each metric's array as Python floats once (not one NumPy scalar a run and metric).
        scalars = {name: values[name].tolist() for name in METRIC_NAMES if name in values}
        for k, run in enumerate(released):
            metrics[run.index] = {
                **{name: column[k] for name, column in scalars.items()},
                "release_position_km": values["release_position_km"][k],
                "release_velocity_kms": values["release_velocity_kms"][k],
            }
    out = []
    for run, (_, _, _, scheme, _) in zip(states, runs, strict=True):
        trajectory = None
        if run.grid is not None and run.active:
            table = np.concatenate(run.samples)
            s = run.setup
            trajectory = _trajectory(
                table[:, 0] / s.n, table[:, 1:].T, scheme, s.span, s.a_km, run.system, run.orbit
            )
        common = {
            "deployment_end_s": run.setup.t_dep_s,
            "trajectory": trajectory,
            "rhs_evaluations": run.steps,
            "engine": engine,
        }
        if run.late:
            out.append(None)  # over the wall clock: no result (OutOfWallTime)
            continue
        if not run.active:
            out.append(RunResult(status=FAILED, status_reason=run.failed, **common))
            continue
        if run.wait.release_tau is not None:
            status, reason, values = RELEASED, "", metrics[run.index]
        else:
            status, reason, values = NO_RELEASE, run.wait.reason(run.y_dep[4]), {}
        values = {**values, **tension_metrics(tensions[run.index], status, reason)}
        reason = values.pop("status_reason")
        out.append(RunResult(status=status, status_reason=reason, **values, **common))
    return out
