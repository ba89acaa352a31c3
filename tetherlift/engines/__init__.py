"""Engines: ways of integrating a run, behind one small interface (:class:`Engine`).

=========  ==================================================  =====================
name       what                                                options (integrator.*)
=========  ==================================================  =====================
heyoka     Eq. (2) compiled into Taylor integrators (default)  :class:`HeyokaOptions`
scipy      SciPy ``solve_ivp``, the reference                  :class:`ScipyOptions`
=========  ==================================================  =====================

An engine is one module with one class (``name``, ``options_type``, ``version()``,
``simulate(...)``), registered in :data:`ENGINES`; third-party engines join through the
``tetherlift.engines`` entry-point group. The tests of engine agreement run over the registry.
"""

from __future__ import annotations

from ..registry import Registry
from .base import Engine, EngineOptions
from .heyoka_engine import HeyokaEngine, HeyokaOptions
from .scipy_engine import ScipyEngine, ScipyOptions

#: Engines by ``integrator.engine``.
ENGINES: Registry[Engine] = Registry("engine", "tetherlift.engines")
ENGINES.register(HeyokaEngine.name, HeyokaEngine())
ENGINES.register(ScipyEngine.name, ScipyEngine())

#: The default engine's name.
DEFAULT_ENGINE = HeyokaEngine.name


def engine_for(options) -> Engine:
    """The engine whose options ``options`` are."""
    return ENGINES[options.engine]


__all__ = [
    "DEFAULT_ENGINE",
    "ENGINES",
    "Engine",
    "EngineOptions",
    "HeyokaEngine",
    "HeyokaOptions",
    "ScipyEngine",
    "ScipyOptions",
    "engine_for",
]
