"""The flexible engine's compiled integrators: :func:`equations.right_hand_side` in heyoka.

One integrator per *stage*: a number of beads ``k`` and either a deployment law (the growing
segment's rest length follows it) or the fixed length of the wait, for one gravity model,
with or without damping. Everything else (masses, lengths, stiffness, the law's numbers, which
segments are taut) is a runtime parameter, so one compiled integrator serves every run with
that structure. They are compiled in heyoka's compact mode (a system of ten bodies compiles in
about a second instead of half a minute, and steps about half as fast) and kept in the
project's compiled-code cache (:func:`tetherlift.engines.heyoka_cache.cache_dir`).

Events, all terminal with a callback that lets the integration go on (the step is cut at the
root, so the next one starts on the right branch of the tension law):

- ``l_j - L_j`` of every segment (slack, or taut again), and with damping the damped strain
  ``eps_j + tau_d eps_j'`` (the damper lets go, or pulls again): the engine switches the
  segment's ``taut`` parameter there;
- in the wait, the crossings of the local vertical by the orbiter-payload chord,
  ``(c . V) |X|^2 - (c . X)(X . V)``, of the sign of ``sin alpha`` (``c`` the chord, ``X``
  and ``V`` the c.m.'s position and velocity): the release, or a crossing that counts for the
  no-release classification.
"""

from __future__ import annotations

from types import SimpleNamespace

from ...deployment import LengthLaw
from ..heyoka_cache import _use_disk_cache
from . import equations

#: The runtime parameters every stage has, after the law's and ``inv_n, inv_l`` (deployment
#: only), before one ``taut`` flag per segment. Masses are in units of ``m``, tether lengths
#: of ``l_max``, ``EA`` of ``m l_max n^2``, ``tau_d`` of ``1/n``; ``kappa = l_max / a``,
#: ``j2`` is ``J2 (R_e/a)^2`` and ``pole`` Earth's axis in the paper's frame.
COMMON = ("rho", "segment", "m1", "m2", "EA", "tau_d", "kappa", "j2", "pole_x", "pole_y", "pole_z")
#: The reference particle's state (units of ``a`` and ``a n``), first in every stage's state.
REFERENCE = ("X", "Y", "Z", "VX", "VY", "VZ")

#: After an event, the same event is not looked for again for this long (units of ``1/n``,
#: about a microsecond): the step that starts at a root must not find it again, and heyoka's
#: own estimate of the wait is zero where the event function starts flat (a tether at rest
#: length, at rest).
COOLDOWN = 1e-9

_INTEGRATORS: dict[tuple, Stage] = {}


class Event:
    """A terminal event's callback: hands ``(tag, ta, direction)`` to the run that is being
    integrated (``handler``, set before each propagation); the integration goes on unless
    the handler says stop."""

    def __init__(self, tag: tuple[str, int]) -> None:
        self.tag = tag
        self.handler = None

    def __call__(self, ta, d_sgn) -> bool:
        return self.handler(self.tag, ta, int(d_sgn))


class Stage:
    """A compiled integrator (``ta``), its events' callbacks and its parameters' layout."""

    def __init__(self, law: LengthLaw | None, k: int, gravity: str, damped: bool, tol: float):
        self.law, self.k, self.gravity, self.damped, self.tol = law, k, gravity, damped, tol
        self.n_law = 0 if law is None else law.n_parameters
        head = [f"law{i}" for i in range(self.n_law)] + ([] if law is None else ["inv_n", "inv_l"])
        self.names = [*head, *COMMON, *(f"taut{j}" for j in range(k + 1))]
        self.first_flag = len(self.names) - (k + 1)
        self.ta = _compile(self)
        self.events: list[Event] = [ev.callback for ev in self.ta.t_events]

    @property
    def bodies(self) -> int:
        return self.k + 2


def stage(law: LengthLaw | None, k: int, gravity: str, damped: bool, tol: float) -> Stage:
    """The compiled stage (``law=None``: the wait at full length, with the release event),
    from this process, heyoka's disk cache, or compiled."""
    key = (law, k, gravity, damped, tol)
    if key not in _INTEGRATORS:
        _INTEGRATORS[key] = Stage(law, k, gravity, damped, tol)
    return _INTEGRATORS[key]


def _ops():
    import heyoka as hy

    return SimpleNamespace(sqrt=hy.sqrt, sum=hy.sum, exp=hy.exp, log=hy.log, sin=hy.sin, cos=hy.cos)


def _compile(st: Stage):
    import heyoka as hy

    _use_disk_cache()
    ops = _ops()
    B = st.bodies
    reference = hy.make_vars(*REFERENCE)
    X, V = reference[:3], reference[3:]
    variables = [
        hy.make_vars(*(f"{c}{i}" for c in ("x", "y", "z", "u", "v", "w"))) for i in range(B)
    ]
    pos = [v[:3] for v in variables]
    vel = [v[3:] for v in variables]
    p = {name: hy.par[i] for i, name in enumerate(st.names)}
    k = st.k
    if st.law is None:
        rest_last, rest_rate_last, payout = p["segment"], 0.0, None
    else:
        t_s = hy.time * p["inv_n"]
        law_pars = [p[f"law{i}"] for i in range(st.n_law)]
        ell = st.law.length(t_s, law_pars, ops) * p["inv_l"]
        speed = st.law.speed(t_s, law_pars, ops) * p["inv_l"] * p["inv_n"]  # d(l/l_max)/dtau
        rest_last, rest_rate_last = ell - k * p["segment"], speed
        payout = (0.5 * p["rho"] * speed, speed)
    rest = [p["segment"]] * k + [rest_last]
    rest_rate = [0.0] * k + [rest_rate_last]
    masses = equations.stage_masses(k, rest_last, p["rho"], p["segment"], p["m1"], p["m2"])
    taut = [p[f"taut{j}"] for j in range(k + 1)]
    tau_d = p["tau_d"] if st.damped else None
    pole = [p["pole_x"], p["pole_y"], p["pole_z"]]
    dX, dV, dr, du = equations.right_hand_side(
        X, V, pos, vel, masses, rest, rest_rate, taut, p["EA"], tau_d, st.gravity, p["kappa"],
        ops, payout, p["j2"], pole,
    )  # fmt: skip
    system = [(reference[c], dX[c]) for c in range(3)]
    system += [(reference[3 + c], dV[c]) for c in range(3)]
    for i in range(B):
        system += [(variables[i][c], dr[i][c]) for c in range(3)]
        system += [(variables[i][3 + c], du[i][c]) for c in range(3)]

    _, lengths, eps, eps_rate = equations.strains(pos, vel, rest, rest_rate, ops)

    def event(expression, tag):
        return hy.t_event(expression, callback=Event(tag), cooldown=COOLDOWN)

    events = [event(lengths[j] - rest[j], ("strain", j)) for j in range(k + 1)]
    if st.damped:
        events += [event(eps[j] + tau_d * eps_rate[j], ("damper", j)) for j in range(k + 1)]
    if st.law is None:
        events.append(event(_vertical(X, V, pos, vel, masses, p["kappa"], ops), ("vertical", 0)))
    return hy.taylor_adaptive(
        system,
        [0.0] * (6 * (B + 1)),
        tol=st.tol,
        pars=[0.0] * len(st.names),
        t_events=events,
        compact_mode=True,
    )


def _vertical(X, V, pos, vel, masses, kappa, ops):
    """Of the sign of the chord's ``sin alpha``: ``(c . V) |X|^2 - (c . X)(X . V)`` with the
    c.m.'s ``X, V``, zero where the chord crosses the local vertical."""
    dot = equations.dot
    total = ops.sum(list(masses))
    cm = [ops.sum([m * r[c] for m, r in zip(masses, pos, strict=True)]) / total for c in range(3)]
    cm_rate = [ops.sum([m * u[c] for m, u in zip(masses, vel, strict=True)]) / total
               for c in range(3)]  # fmt: skip
    Xc = [X[c] + kappa * cm[c] for c in range(3)]
    Vc = [V[c] + kappa * cm_rate[c] for c in range(3)]
    chord = equations.sub(pos[0], pos[-1])
    return dot(chord, Vc) * dot(Xc, Xc) - dot(chord, Xc) * dot(Xc, Vc)
