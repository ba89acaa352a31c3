"""Engines: ways of integrating a run, behind one small interface (:class:`Engine`).

============  ===============================================  ==========================
name          what                                             options (integrator.*)
============  ===============================================  ==========================
heyoka_batch  heyoka, many runs in SIMD lanes (the default)    :class:`HeyokaBatchOptions`
heyoka        Eq. (2) compiled into Taylor integrators         :class:`HeyokaOptions`
scipy         SciPy ``solve_ivp``, the reference               :class:`ScipyOptions`
============  ===============================================  ==========================

An engine is one module with one class (``name``, ``options_type``, ``version()``,
``simulate(...)``), registered in :data:`ENGINES`; third-party engines join through the
``tetherlift.engines`` entry-point group. The tests of engine agreement run over the registry.
"""

from __future__ import annotations

from ..registry import Registry
from .base import Engine, EngineOptions
from .heyoka_batch import HeyokaBatchEngine, HeyokaBatchOptions
from .heyoka_engine import HeyokaEngine, HeyokaOptions
from .scipy_engine import ScipyEngine, ScipyOptions

#: Engines by ``integrator.engine``.
ENGINES: Registry[Engine] = Registry("engine", "tetherlift.engines")
ENGINES.register(HeyokaBatchEngine.name, HeyokaBatchEngine())
ENGINES.register(HeyokaEngine.name, HeyokaEngine())
ENGINES.register(ScipyEngine.name, ScipyEngine())

#: The default engine's name.
DEFAULT_ENGINE = HeyokaBatchEngine.name


def engine_for(options) -> Engine:
    """The engine whose options ``options`` are."""
    return ENGINES[options.engine]


__all__ = [
    "DEFAULT_ENGINE",
    "ENGINES",
    "Engine",
    "EngineOptions",
    "HeyokaBatchEngine",
    "HeyokaBatchOptions",
    "HeyokaEngine",
    "HeyokaOptions",
    "ScipyEngine",
    "ScipyOptions",
    "engine_for",
]
