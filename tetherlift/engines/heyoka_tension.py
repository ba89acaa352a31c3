"""The tension's formula compiled by heyoka: the Taylor engines' evaluation of it.

The fast engines evaluate the tension at two points of every integrator step and then zoom in on its
extremes (:class:`tetherlift.engines.taylor_tension.TaylorPieces`): several hundred evaluations a
run. In NumPy (about forty array operations, one after the other) the tension was about half of a
batched run's time. :func:`tetherlift.tension.tension_terms` is written once for NumPy arrays and
heyoka expressions; here it is compiled (``heyoka.cfunc``: SIMD, every term in registers, one pass
over the points instead of forty), and for the zoom's points with the step's Horner sum inside
(:func:`_in_steps`), so that the states are never stored.

It is the same formula, evaluated in another order of operations where heyoka rearranges the
expression (and with its own cosine): the values agree with NumPy's to rounding, relative to the
size of the terms the tension is a difference of (``tests/tetherlift/test_tension.py``: 1e-13). On
200 random runs the tension metrics moved by at most 2.2e-14 relative (the least tension, a small
number) and nothing else moved at all: far inside the 1e-10 to which the extremes are located.
"""

from __future__ import annotations

import functools
import threading

import numpy as np

from ..tension import TensionAlongTether, TensionFormula, along_tether, tension_terms

#: The states of Eq. (2) the tension depends on, then the rest of its inputs (one row each
#: of the compiled functions' input arrays, after a step's coefficients for ``in_steps``).
STATES = ("R", "dth", "alpha", "dalpha", "gamma", "dgamma")
KINEMATICS = ("length_m", "speed_mps", "accel_mps2", "total_mass_kg", "rho_kg_m",
              "payload_mass_kg", "n_rad_s")  # fmt: skip
#: The row of the tether's density, counted from the end of an input array (the kinematics
#: come last in both compiled functions' inputs).
_RHO_ROW = KINEMATICS.index("rho_kg_m") - len(KINEMATICS)


#: heyoka evaluates a compiled function on a large array in several threads (TBB) unless told
#: not to (``batch_parallel``, heyoka 7.8). The engines are single-threaded by design (the
#: runner runs one per core), and a second thread makes a batched run slower, not only dearer:
#: the arrays are too short for the threads' start to pay.
ONE_THREAD = {"batch_parallel": False}


@functools.cache
def _at_states():
    """The tension's terms from the states and the kinematics."""
    import heyoka as hy

    # Compiled after the run's integrators, which turn on heyoka's disk cache (or refuse it):
    # it is kept there with them (and compiled anew where the cache is off).
    from .heyoka_cache import compiled

    variables = hy.make_vars(*STATES, *KINEMATICS)
    return compiled(lambda: hy.cfunc(list(tension_terms(*variables, cos=hy.cos)), list(variables)))


@functools.cache
def _in_steps(terms: int):
    """The tension's terms at ``dt`` into a step of ``terms`` Taylor coefficients per state
    (inputs: the coefficients, order by order, each the six states; ``dt``; the kinematics):
    the step's polynomials summed by Horner's rule, as :func:`tetherlift.tension._horner`."""
    import heyoka as hy

    coefficients = hy.make_vars(*(f"c{k}_{s}" for k in range(terms) for s in STATES))
    dt, *kinematics = hy.make_vars("dt", *KINEMATICS)
    states = []
    for s in range(len(STATES)):
        acc = coefficients[(terms - 1) * len(STATES) + s]
        for k in range(terms - 2, -1, -1):
            acc = acc * dt + coefficients[k * len(STATES) + s]
        states.append(acc)
    variables = [*coefficients, dt, *kinematics]
    from .heyoka_cache import compiled

    return compiled(
        lambda: hy.cfunc(list(tension_terms(*states, *kinematics, cos=hy.cos)), variables)
    )


class _Scratch(threading.local):
    """Input arrays reused from call to call, one per compiled function and thread: a fresh
    array of a few MB is new memory each time, and its page faults cost more than filling
    it (the fill costs more than the compiled formula itself). Only inputs: the
    outputs are returned to the caller (a least or greatest tension may be an output row)."""

    def __init__(self) -> None:
        self.flat: dict[str, np.ndarray] = {}

    def rows(self, name: str, rows: int, count: int) -> np.ndarray:
        """A C-contiguous ``(rows, count)`` array (its contents undefined)."""
        flat = self.flat.get(name)
        if flat is None or flat.size < rows * count:
            flat = self.flat[name] = np.empty(rows * count)  # the largest call's size
        return flat[: rows * count].reshape(rows, count)


_SCRATCH = _Scratch()


class CompiledTension(TensionFormula):
    """:class:`tetherlift.tension.TensionFormula` compiled by heyoka (the same formula)."""

    def at_states(self, R, dth, alpha, dalpha, gamma, dgamma, *kinematics) -> TensionAlongTether:
        rows = (R, dth, alpha, dalpha, gamma, dgamma, *kinematics)
        inputs = _SCRATCH.rows("at_states", len(rows), np.size(R))
        for row, values in zip(inputs, rows, strict=True):
            row[...] = values
        return _along(_at_states()(inputs, **ONE_THREAD), inputs[_RHO_ROW])

    def in_steps(self, tc: np.ndarray, which: np.ndarray, dt: np.ndarray, *kinematics):
        terms, count = tc.shape[0] * tc.shape[1], np.size(which)
        inputs = _SCRATCH.rows("in_steps", terms + 1 + len(kinematics), count)
        # The steps' coefficients gathered straight into the input rows (no second copy).
        np.take(tc.reshape(terms, -1), which, axis=1, out=inputs[:terms])
        for row, values in zip(inputs[terms:], (dt, *kinematics), strict=True):
            row[...] = values
        return _along(_in_steps(tc.shape[0])(inputs, **ONE_THREAD), inputs[_RHO_ROW])


def _along(terms: np.ndarray, rho_kg_m: np.ndarray) -> TensionAlongTether:
    with np.errstate(invalid="ignore"):  # the vertex where W = 0 (not on the tether)
        return along_tether(*terms, rho_kg_m=rho_kg_m)


COMPILED_TENSION = CompiledTension()
