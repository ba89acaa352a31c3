"""The flexible engine: one run of the lumped-mass tether (docs/flexible.md).

A run is a sequence of stages (:func:`.tether.deployment_stages`): deployment cut where the
scheme's law changes and where a bead is added, then the wait at full length until the
release. Each stage is integrated by its compiled integrator (:mod:`.compiled`); between two
stages the state is carried over, a bead added where one is due (:func:`.tether.add_bead`).
Every integrator step's end state is kept (a row of floats, copied by the step callback) for
the strain and tension extremes, which are found on them and refined by a parabola through the
three steps about each; the slack episodes come from the events where segments go slack.
"""

from __future__ import annotations

import math
from time import monotonic

import numpy as np

from ...closed_form import eq26_apogee_radius_km, rule_7_4delta_gain_km
from ...deployment import DeploymentScheme, FullLength
from ...orbit import orbit_elements
from ...params import InitialAttitude, InitialOrbit, TetherSystem
from ...release import (
    INVERTED_BACKWARD,
    RELEASE,
    UPRIGHT_BACKWARD,
    SimulatedRelease,
    crossing,
    no_release_reason,
    released_at_deployment_end,
)
from ...result import (
    FAILED,
    NO_RELEASE,
    RELEASED,
    SLACK,
    BeadTrack,
    RunResult,
    Status,
    Trajectory,
    sample_times_s,
)
from ..base import STEPS_BETWEEN_CHECKS, OutOfWallTime, non_finite, out_of_time, prepare
from . import compiled, equations, released
from .options import FlexibleOptions
from .tether import (
    StagePlan,
    Tether,
    add_bead,
    centre_of_mass,
    chord_state,
    deployment_stages,
    initial_bodies,
    law_length,
)


class FlexibleEngine:
    """The flexible, lumped-mass tether (``integrator.engine=flexible``)."""

    name = "flexible"
    model = "flexible"
    options_type = FlexibleOptions

    def version(self) -> str:
        from importlib.metadata import version

        return f"heyoka {version('heyoka')} flexible"

    def simulate(
        self,
        system: TetherSystem,
        orbit: InitialOrbit,
        attitude: InitialAttitude,
        scheme: DeploymentScheme,
        release: SimulatedRelease,
        options: FlexibleOptions,
        sample_dt_s: float | None = None,
    ) -> RunResult:
        return _Run(system, orbit, attitude, scheme, release, options, sample_dt_s).result()


class _Failed(Exception):
    """The run failed (message)."""


#: Step ends kept before their strains and tensions are reduced to the run's extremes (the
#: last two are kept for the next batch, so that every step is inside one batch).
STEPS_PER_BATCH = 4096


class _Samples:
    """What one stage leaves behind: its latest step ends (for the extremes) and, with a
    trajectory, its samples on the output grid."""

    __slots__ = ("grid", "k", "parameters", "states", "tau")

    def __init__(self, k: int, parameters: tuple | None) -> None:
        self.k, self.parameters = k, parameters
        self.tau: list[float] = []
        self.states: list[np.ndarray] = []
        self.grid: tuple[np.ndarray, np.ndarray] | None = None  # (tau, states) at grid points


class _Extremes:
    """The greatest strain and the least and greatest tension over every segment and step:
    each batch's extreme refined by the parabola through the step ends about it."""

    def __init__(self) -> None:
        self.strain_max = -math.inf
        self.tension_max = -math.inf
        self.tension_min = math.inf

    def add(self, tau: np.ndarray, eps: np.ndarray, tension: np.ndarray) -> None:
        """Step ends ``tau`` (n,) with the segments' strains and tensions (n, segments)."""
        self.strain_max = max(self.strain_max, _extreme(tau, eps))
        self.tension_max = max(self.tension_max, _extreme(tau, tension))
        self.tension_min = min(self.tension_min, -_extreme(tau, -tension))


class _Run:
    """One run's integration, stage by stage, and its result."""

    def __init__(self, system, orbit, attitude, scheme, release, options, sample_dt_s):
        self.system, self.orbit, self.scheme, self.options = system, orbit, scheme, options
        self.s = prepare(system, orbit, attitude, scheme, release, sample_dt_s)
        self.tether = Tether.of(system, orbit, options)
        self.grid = None
        if sample_dt_s is not None:
            self.grid = sample_times_s(sample_dt_s, self.s.t_dep_s, self.s.tau_stop / self.s.n)
            self.grid = self.grid * self.s.n
        self.steps = 0
        self.started = monotonic()
        self.late: str | None = None
        self.stages: list[_Samples] = []
        self.current: _Samples | None = None
        self.extremes = _Extremes()
        self.steps_seen = 0
        self.stage: compiled.Stage | None = None
        self.strain_ok: list[bool] = []
        self.damper_ok: list[bool] = []
        self.slack_since: float | None = None  # the open slack episode's start
        self.slack_episodes = 0
        self.slack_time = 0.0
        self.inverted_backward = self.upright_backward = 0
        self.release_tau: float | None = None
        self.release_state: np.ndarray | None = None
        self.wait_masses = self.tether.masses(self.tether.beads, self.tether.segment)
        self.releases = True  #: False: the vertical's crossings are counted, none releases

    # ------------------------------------------------------------------------ the run
    def result(self) -> RunResult:
        s, t = self.s, self.tether
        plan = deployment_stages(self.scheme, s.span, t)
        if plan:
            first = plan[0]
            ell, speed = law_length(self.scheme, first.parameters, 0.0, t)
            rest_last = float(ell) - first.k * t.segment
            k, speed = first.k, float(speed)
        else:
            k, rest_last, speed = t.beads, t.segment, 0.0
        with np.errstate(all="ignore"):  # an overflowing case fails below, by its state
            reference, bodies = initial_bodies(
                s.y0, t.rest_lengths(k, rest_last), t.masses(k, rest_last), speed, t,
                static=self.options.initial_strain == "static",
            )  # fmt: skip
        try:
            for piece in plan:
                reference, bodies = self._deploy(piece, reference, bodies)
            y_dep = chord_state(reference, bodies, self.wait_masses, t.kappa)
            if not plan:  # the rigid state itself: the start's attitude is known exactly
                y_dep = s.y0
            if released_at_deployment_end(y_dep):
                self.release_tau = s.tau_dep
                self.release_state = np.concatenate([reference, bodies.ravel()])
                self.current = _Samples(t.beads, None)  # the release instant's own tension
                self.stages.append(self.current)
                self._keep(s.tau_dep, self.release_state)
                self._reduce(keep=0)
                self._sample_instant(reference, bodies)
            else:
                self._wait(reference, bodies)
        except _Failed as failure:
            return self._finish(FAILED, str(failure))
        if self.release_tau is not None:
            return self._finish(RELEASED)
        return self._finish(NO_RELEASE, no_release_reason(
            self.inverted_backward, self.upright_backward, float(y_dep[4])))  # fmt: skip

    def _deploy(self, piece: StagePlan, reference, bodies):
        t = self.tether
        law = self.scheme.law
        st = compiled.stage(law, piece.k, self.options.gravity, t.tau_d > 0, self.options.tol)
        head = [*piece.parameters, 1.0 / t.n_rad_s, 1.0 / t.lmax_m]
        self.current = _Samples(piece.k, piece.parameters)
        state = self._integrate(st, head, reference, bodies, piece.tau_start, piece.tau_end)
        reference, bodies = state[:6], state[6:].reshape(-1, 6)
        if piece.split_after:
            ell, speed = law_length(self.scheme, piece.parameters, piece.tau_end, t)
            bodies = add_bead(bodies, float(ell) - piece.k * t.segment, float(speed), t)
        return reference, bodies

    def _wait(self, reference, bodies) -> None:
        t = self.tether
        st = compiled.stage(None, t.beads, self.options.gravity, t.tau_d > 0, self.options.tol)
        self.current = _Samples(t.beads, None)
        self._integrate(st, [], reference, bodies, self.s.tau_dep, self.s.tau_stop)

    # ------------------------------------------------------------------ one stage
    def _integrate(self, st: compiled.Stage, head: list, reference, bodies, tau0, tau1):
        """Integrate one stage from ``tau0`` to ``tau1`` (or the release); its final state."""
        import heyoka as hy

        t = self.tether
        self.stage = st
        ta = st.ta
        ta.time = tau0
        ta.state[:] = np.concatenate([reference, np.ravel(bodies)])
        self.strain_ok, self.damper_ok = self._taut_at_start(st, reference, bodies, tau0)
        flags = [
            1.0 if a and b else 0.0 for a, b in zip(self.strain_ok, self.damper_ok, strict=True)
        ]
        ta.pars[:] = [*head, *t.common_parameters(), *flags]
        ta.reset_cooldowns()
        for event in st.events:
            event.handler = self._on_event
        self._slack_check(tau0)
        self.stages.append(self.current)
        self._keep(tau0, np.array(ta.state))
        budget = max(self.options.max_steps - self.steps, 1)
        if self.grid is None:
            out = ta.propagate_until(tau1, max_steps=budget, callback=self._on_step)
        else:
            inside = self.grid[(self.grid > tau0) & (self.grid < tau1)]
            grid = np.concatenate([[tau0], inside, [tau1]])
            out = ta.propagate_grid(grid, max_steps=budget, callback=self._on_step)
            rows = np.asarray(out[-1])
            reached = grid[: len(rows)]
            keep = np.isfinite(rows).all(axis=1)
            if self.release_tau is not None:
                keep &= reached < self.release_tau
            self.current.grid = (reached[keep], rows[keep])
        outcome, steps = out[0], out[3]
        self.steps += steps
        phase = "deployment" if st.law is not None else "post-deployment"
        state = np.array(ta.state)
        if self.current.tau[-1] != float(ta.time):  # a release cuts the step short
            self._keep(float(ta.time), state)
        if np.all(np.isfinite(state)):
            self._reduce(keep=0)
        if self.late is not None:  # a circumstance, not the run's result: never cached
            raise OutOfWallTime(f"{phase}: {self.late}")
        if outcome == hy.taylor_outcome.err_nf_state or not np.all(np.isfinite(state)):
            raise _Failed(non_finite(phase, float(ta.time), self.s.n))
        if outcome == hy.taylor_outcome.step_limit:
            raise _Failed(f"{phase}: more than {self.options.max_steps} steps")
        if self.release_tau is not None:
            if self.grid is not None:
                self._sample_instant(state[:6], state[6:].reshape(-1, 6))
            return state
        if outcome != hy.taylor_outcome.time_limit:
            raise _Failed(f"{phase}: heyoka stopped with {outcome!r}")
        return state

    def _taut_at_start(self, st: compiled.Stage, reference, bodies, tau):
        """Which segments pull at a stage's start: stretched (or at rest length and about to
        stretch), and with damping, their damped strain positive likewise."""
        t = self.tether
        b = np.asarray(bodies)
        rest, rest_rate = self._rest(st, tau)
        pos = [b[i, 0:3] for i in range(len(b))]
        vel = [b[i, 3:6] for i in range(len(b))]
        _, _, eps, rate = equations.strains(pos, vel, rest, rest_rate, equations.NUMPY_OPS)
        strain_ok = [
            bool(e > 0.0 or (e == 0.0 and r >= 0.0)) for e, r in zip(eps, rate, strict=True)
        ]
        if not st.damped:
            return strain_ok, [True] * len(eps)
        damped = [e + t.tau_d * r for e, r in zip(eps, rate, strict=True)]
        return strain_ok, [bool(d >= 0.0) for d in damped]

    def _rest(self, st: compiled.Stage, tau):
        """The segments' rest lengths and their rates at ``tau`` on the current stage."""
        t = self.tether
        if st.law is None:
            return t.rest_lengths(st.k, t.segment), [0.0] * (st.k + 1)
        ell, speed = law_length(self.scheme, self.current.parameters, tau, t)
        return t.rest_lengths(st.k, ell - st.k * t.segment), [0.0] * st.k + [speed]

    def _on_step(self, ta) -> bool:
        self._keep(ta.time, np.array(ta.state))
        if self.steps_seen % STEPS_BETWEEN_CHECKS == 0:
            self.late = out_of_time(self.started)
            return self.late is None
        return True

    def _keep(self, tau: float, state: np.ndarray) -> None:
        self.current.tau.append(tau)
        self.current.states.append(state)
        self.steps_seen += 1
        if len(self.current.tau) >= STEPS_PER_BATCH:
            self._reduce(keep=2)

    def _reduce(self, keep: int) -> None:
        """The kept step ends into the extremes; the last ``keep`` stay for the next batch."""
        piece = self.current
        if len(piece.tau) > 1 or (piece.tau and not keep):
            tau = np.array(piece.tau)
            eps, tension = self._segment_values(piece, tau, np.array(piece.states))
            self.extremes.add(tau, eps, tension)
        if keep:
            del piece.tau[:-keep], piece.states[:-keep]
        else:
            piece.tau.clear()
            piece.states.clear()

    def _on_event(self, tag: tuple[str, int], ta, direction: int) -> bool:
        kind, j = tag
        if kind == "vertical":
            return self._on_vertical(ta, direction)
        if direction == 0:  # touches zero without crossing: nothing changes
            return True
        ok = self.strain_ok if kind == "strain" else self.damper_ok
        ok[j] = direction > 0
        taut = self.strain_ok[j] and self.damper_ok[j]
        ta.pars[self.stage.first_flag + j] = 1.0 if taut else 0.0
        self._slack_check(ta.time)
        return True

    def _on_vertical(self, ta, direction: int) -> bool:
        state = np.array(ta.state)
        y = chord_state(state[:6], state[6:].reshape(-1, 6), self.wait_masses, self.tether.kappa)
        kind = crossing(float(y[4]), rising=direction > 0)
        if kind == RELEASE and self.releases:
            self.release_tau, self.release_state = float(ta.time), state
            return False
        if kind == INVERTED_BACKWARD:
            self.inverted_backward += 1
        elif kind == UPRIGHT_BACKWARD:
            self.upright_backward += 1
        return True

    def _slack_check(self, tau: float) -> None:
        """Open or close a slack episode: the tether is slack while any segment is."""
        slack = not all(a and b for a, b in zip(self.strain_ok, self.damper_ok, strict=True))
        if slack and self.slack_since is None:
            self.slack_since = tau
            self.slack_episodes += 1
        elif not slack and self.slack_since is not None:
            self.slack_time += tau - self.slack_since
            self.slack_since = None

    def _sample_instant(self, reference, bodies) -> None:
        """The release instant as the last sample of the trajectory."""
        if self.grid is None:
            return
        row = np.concatenate([reference, np.ravel(bodies)])
        if self.current is None or self.current.k != self.tether.beads:
            self.current = _Samples(self.tether.beads, None)
            self.stages.append(self.current)
        tau, rows = self.current.grid if self.current.grid is not None else (np.empty(0), None)
        rows = row[None, :] if rows is None else np.vstack([rows, row])
        self.current.grid = (np.append(tau, self.release_tau), rows)

    # -------------------------------------------------------------------- the result
    def _finish(self, status: Status, reason: str = "") -> RunResult:
        t, s = self.tether, self.s
        common = {"deployment_end_s": s.t_dep_s, "rhs_evaluations": self.steps,
                  "engine": FlexibleEngine.name}  # fmt: skip
        if status == FAILED:
            return RunResult(status=status, status_reason=reason, **common)
        end = self.release_tau if self.release_tau is not None else s.tau_stop
        if self.slack_since is not None:
            self.slack_time += end - self.slack_since
            self.slack_since = None
        values = self._tension_metrics()
        if self.slack_episodes:
            reason = f"{reason}; {SLACK}" if reason else SLACK
        if status == RELEASED:
            values.update(self._release_metrics())
        trajectory, beads = self._trajectory() if self.grid is not None else (None, None)
        return RunResult(
            status=status, status_reason=reason, trajectory=trajectory, beads=beads,
            slack_episodes=float(self.slack_episodes), slack_time_s=self.slack_time / t.n_rad_s,
            taut=self.slack_episodes == 0, **values, **common,
        )  # fmt: skip

    def _segment_values(self, piece: _Samples, tau, states):
        """Strains and tensions (N) of the stage's segments at its ``states`` (n, ...)."""
        t = self.tether
        b = states[:, 6:].reshape(len(states), -1, 6)
        pos = [b[:, i, 0:3].T for i in range(b.shape[1])]
        vel = [b[:, i, 3:6].T for i in range(b.shape[1])]
        if piece.parameters is None:
            rest, rate = t.rest_lengths(piece.k, t.segment), [0.0] * (piece.k + 1)
        else:
            ell, speed = law_length(self.scheme, piece.parameters, tau, t)
            rest = t.rest_lengths(piece.k, ell - piece.k * t.segment)
            rate = [0.0] * piece.k + [speed]
        _, _, eps, eps_rate = equations.strains(pos, vel, rest, rate, equations.NUMPY_OPS)
        eps, eps_rate = np.array(eps).T, np.array(eps_rate).T  # (n, segments)
        pull = eps + t.tau_d * eps_rate
        tension = np.where((eps > 0.0) & (pull > 0.0), t.EA * pull, 0.0) * t.force_N
        return eps, tension

    def _tension_metrics(self) -> dict:
        """The extremes of strain and tension (:class:`_Extremes`), and the deployer's tension
        (the segment next to the orbiter) at the release."""
        ex = self.extremes
        values = {
            "strain_max": ex.strain_max,
            "tension_max_N": ex.tension_max,
            "tension_min_N": 0.0 if self.slack_episodes else ex.tension_min,
        }
        values["segment_tension_min_N"] = values["tension_min_N"]
        values["segment_tension_max_N"] = values["tension_max_N"]
        if self.release_tau is not None:
            last = _Samples(self.tether.beads, None)
            _, tension = self._segment_values(last, np.array([self.release_tau]),
                                              self.release_state[None, :])  # fmt: skip
            values["tension_at_release_N"] = float(tension[0, -1])
        return values

    def _release_metrics(self) -> dict:
        """The payload's orbit from its own state at the release (Eqs. 9-15), and the chord's
        pitch rate; under J2 the apogee is the first one the payload reaches."""
        t = self.tether
        state = self.release_state
        ref, bodies = state[:6], state[6:].reshape(-1, 6)
        position = ref[0:3] + t.kappa * bodies[0, 0:3]  # units of a
        velocity = ref[3:6] + t.kappa * bodies[0, 3:6]
        X, _ = centre_of_mass(ref, bodies, self.wait_masses, t.kappa)
        a_km, n = t.a_km, t.n_rad_s
        el = orbit_elements(position * a_km, velocity * a_km * n)
        apogee = el.apogee_radius_km
        if self.options.gravity == "j2":
            apogee = (
                released.first_apogee(position, velocity, t.j2, t.pole, self.options.tol) * a_km
            )
        y = chord_state(ref, bodies, self.wait_masses, t.kappa)
        delta = float(y[5])
        r2 = float(np.linalg.norm(position - X)) * a_km
        return {
            "release_time_s": self.release_tau / n,
            "delta": delta,
            "apogee_gain_km": apogee - self.orbit.apogee_radius_km,
            "apogee_gain_from_perigee_km": apogee - self.orbit.perigee_radius_km,
            "semimajor_axis_gain_km": el.semimajor_axis_km - a_km,
            "semimajor_axis_after_km": el.semimajor_axis_km,
            "apogee_radius_after_km": apogee,
            "eccentricity_after": el.eccentricity,
            "perigee_radius_after_km": el.perigee_radius_km,
            "inclination_change_deg": el.inclination_deg,
            "r2_km": r2,
            "rule_7_4delta_km": float(rule_7_4delta_gain_km(r2, delta)),
            "eq26_apogee_gain_km": float(eq26_apogee_radius_km(a_km, r2, delta)) - a_km,
            "release_position_km": position * a_km,
            "release_velocity_kms": velocity * a_km * n,
            "release_elements": el,
        }

    def _trajectory(self) -> tuple[Trajectory, BeadTrack]:
        """The trajectory on the output grid (the rigid model's fields, of the c.m. and the
        orbiter-payload chord) and the beads' track."""
        t = self.tether
        slots = t.beads + 2
        taus, ys, lengths, tensions, positions, segs = [], [], [], [], [], []
        for piece in self.stages:
            if piece.grid is None or len(piece.grid[0]) == 0:
                continue
            tau, rows = piece.grid
            B = piece.k + 2
            bodies = rows[:, 6:].reshape(len(rows), B, 6)
            if piece.parameters is None:
                rest_last = np.full(len(tau), t.segment)
                ell = np.ones(len(tau))
            else:
                ell, _ = law_length(self.scheme, piece.parameters, tau, t)
                rest_last = ell - piece.k * t.segment
            masses = t.masses(piece.k, rest_last)
            ys.append(chord_state(rows[:, :6], bodies, masses, t.kappa))
            _, tension = self._segment_values(piece, tau, rows)
            taus.append(tau)
            lengths.append(ell * t.lmax_m / 1e3)
            tensions.append(tension[:, -1])
            xyz = np.full((len(tau), slots, 3), np.nan)
            absolute = rows[:, None, 0:3] + t.kappa * bodies[:, :, 0:3]
            xyz[:, : piece.k + 1] = absolute[:, :-1]
            xyz[:, -1] = absolute[:, -1]
            positions.append(xyz * t.a_km)
            seg = np.full((len(tau), slots - 1), np.nan)
            seg[:, : piece.k + 1] = tension
            segs.append(seg)
        tau = np.concatenate(taus)
        order = np.argsort(tau, kind="stable")
        # A stage's end is the next one's start: kept once, as the next one's (its new bead).
        keep = order[np.concatenate([np.diff(tau[order]) > 0, [True]])]
        y = np.concatenate(ys, axis=1)[:, keep]
        n = t.n_rad_s
        t_s = tau[keep] / n
        trajectory = Trajectory(
            t_s=t_s,
            R_km=y[0] * t.a_km,
            R_rate_kms=y[1] * t.a_km * n,
            theta_rad=y[2],
            theta_rate=y[3],
            alpha_rad=y[4],
            alpha_rate=y[5],
            gamma_rad=y[6],
            gamma_rate=y[7],
            length_km=np.concatenate(lengths)[keep],
            tension_N=np.concatenate(tensions)[keep],
        )
        beads = BeadTrack(
            t_s=t_s,
            positions_km=np.concatenate(positions)[keep],
            segment_tension_N=np.concatenate(segs)[keep],
        )
        return trajectory, beads


def full_length_state(system: TetherSystem, orbit: InitialOrbit, attitude: InitialAttitude,
                      options: FlexibleOptions) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """The fully deployed tether in the rigid state of ``attitude`` at the start of ``orbit``
    (``options.initial_strain`` says whether stretched): ``(reference (6,), bodies (N+2, 6))``
    in the engine's units (:mod:`.equations`)."""
    t = Tether.of(system, orbit, options)
    y0 = prepare(system, orbit, attitude, FullLength(), SimulatedRelease(), None).y0
    return initial_bodies(
        y0, t.rest_lengths(t.beads, t.segment), t.masses(t.beads, t.segment), 0.0, t,
        static=options.initial_strain == "static",
    )  # fmt: skip


def propagate_full_length(system: TetherSystem, orbit: InitialOrbit, options: FlexibleOptions,
                          reference, bodies, times_s) -> np.ndarray:  # fmt: skip
    """The fully deployed tether from the state ``reference, bodies`` (engine units) at the
    times ``times_s`` (s, from 0, increasing), with no release: states (len(times_s), 6 + 6B),
    the reference first, then each body's row. The validation tests' way in (an axial bounce,
    a libration, a slack tether)."""
    run = _Run(system, orbit, InitialAttitude(), FullLength(), SimulatedRelease(), options, None)
    run.releases = False
    t = run.tether
    tau = np.asarray(times_s, dtype=float) * t.n_rad_s
    run.grid = tau
    run.current = _Samples(t.beads, None)
    st = compiled.stage(None, t.beads, options.gravity, t.tau_d > 0, options.tol)
    run._integrate(st, [], np.asarray(reference), np.asarray(bodies), float(tau[0]), float(tau[-1]))
    got_tau, rows = run.current.grid
    if len(got_tau) != len(tau):
        raise RuntimeError("propagate_full_length: the integration stopped early")
    return rows


def _extreme(tau: np.ndarray, values: np.ndarray) -> float:
    """The greatest of ``values`` (n, segments), refined on its segment (:func:`_refined`)."""
    i, j = np.unravel_index(np.argmax(values), values.shape)
    return _refined(tau, values[:, j], int(i))


def _refined(tau: np.ndarray, values: np.ndarray, i: int) -> float:
    """The greatest value near sample ``i`` of a smooth function sampled at ``tau``: the top
    of the parabola through samples ``i - 1, i, i + 1`` when it lies between them, else the
    sample."""
    best = float(values[i])
    if i == 0 or i == len(values) - 1:
        return best
    t0, t1, t2 = tau[i - 1], tau[i], tau[i + 1]
    v0, v1, v2 = values[i - 1], values[i], values[i + 1]
    if not (t0 < t1 < t2):
        return best
    d01, d12 = (v1 - v0) / (t1 - t0), (v2 - v1) / (t2 - t1)
    curvature = (d12 - d01) / (t2 - t0)  # half the second derivative
    if curvature >= 0.0:
        return best
    top = 0.5 * (t0 + t1) - d01 / (2.0 * curvature)
    if not t0 <= top <= t2:
        return best
    peak = v1 + d01 * (top - t1) + curvature * (top - t0) * (top - t1)
    return max(best, float(peak))
