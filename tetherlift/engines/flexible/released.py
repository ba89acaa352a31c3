"""The released payload under J2: its orbit by propagation (``gravity=j2``).

Under inverse-square gravity the payload's orbit after the release is the conic of its state
(:func:`tetherlift.orbit.orbit_elements`). Under J2 the osculating apogee is not where the
payload goes: its highest point is found by propagating it, a free point mass under
inverse-square gravity and J2, to its first apogee (a terminal event on ``x . v`` falling
through zero). The same integrator serves the tests' secular rates (:func:`propagate`).
Dimensionless: lengths in units of ``a``, time in ``1/n``, so ``K = 1``.
"""

from __future__ import annotations

import math

import numpy as np

from ..heyoka_cache import _use_disk_cache
from . import equations

_INTEGRATORS: dict[float, object] = {}


def _integrator(tol: float):
    """A point mass under gravity and J2; parameters ``j2`` (``J2 (R_e/a)^2``) and the pole;
    one terminal event, the apogee."""
    if tol in _INTEGRATORS:
        return _INTEGRATORS[tol]
    import heyoka as hy

    from .compiled import _ops

    _use_disk_cache()
    ops = _ops()
    x = hy.make_vars("x", "y", "z", "u", "v", "w")
    j2, *pole = (hy.par[i] for i in range(4))
    g = equations.kepler(x[:3], ops)
    extra = equations.j2_acceleration(x[:3], j2, pole, ops)
    system = [(x[i], x[3 + i]) for i in range(3)]
    system += [(x[3 + i], g[i] + extra[i]) for i in range(3)]
    apogee = hy.t_event(
        equations.dot(x[:3], x[3:]),
        direction=hy.event_direction.negative,
        callback=lambda ta, d_sgn: False,
    )
    ta = hy.taylor_adaptive(
        system, [1.0, 0, 0, 0, 1.0, 0], tol=tol, pars=[0.0] * 4, t_events=[apogee]
    )
    _INTEGRATORS[tol] = ta
    return ta


def first_apogee(position, velocity, j2: float, pole, tol: float) -> float:
    """The radius of the first apogee (a maximum of ``|x|``) after the state
    ``position, velocity`` (units of ``a`` and ``a n``), under gravity and J2; ``inf`` on an
    escape orbit."""
    x = np.asarray(position, dtype=float)
    v = np.asarray(velocity, dtype=float)
    r = float(np.linalg.norm(x))
    energy = 0.5 * float(v @ v) - 1.0 / r
    if energy >= 0.0:
        return math.inf
    a = -0.5 / energy
    ta = _integrator(tol)
    ta.time = 0.0
    ta.state[:] = [*x, *v]
    ta.pars[:] = [j2, *pole]
    ta.reset_cooldowns()
    ta.propagate_until(3.0 * 2.0 * math.pi * a**1.5)  # stops at the first apogee
    return float(np.linalg.norm(ta.state[:3]))


def propagate(position, velocity, times, j2: float, pole, tol: float) -> np.ndarray:
    """States ``(len(times), 6)`` of the free payload at ``times`` (from 0, units ``1/n``)."""
    ta = _integrator(tol)
    ta.time = 0.0
    ta.state[:] = [*np.asarray(position, float), *np.asarray(velocity, float)]
    ta.pars[:] = [j2, *pole]
    ta.reset_cooldowns()
    rows = [np.array(ta.state)]
    for t in np.asarray(times, dtype=float)[1:]:
        while ta.time < t:  # the apogee event stops the propagation: go on past it
            ta.propagate_until(t)
        rows.append(np.array(ta.state))
    return np.array(rows)
