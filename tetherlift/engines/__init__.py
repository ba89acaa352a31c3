"""Engines: ways of integrating a run, behind one small interface (:class:`Engine`).

============  ===============================================  ==========================
name          what                                             options (integrator.*)
============  ===============================================  ==========================
heyoka_batch  heyoka, many runs in SIMD lanes (the default)    :class:`HeyokaBatchOptions`
heyoka        Eq. (2) compiled into Taylor integrators         :class:`HeyokaOptions`
scipy         SciPy ``solve_ivp``, the reference               :class:`ScipyOptions`
flexible      an elastic, lumped-mass tether (heyoka)          :class:`FlexibleOptions`
============  ===============================================  ==========================

An engine is one module with one class (``name``, ``model``, ``options_type``,
``version()``, ``simulate(...)``), registered in :data:`ENGINES`; third-party engines join
through the ``tetherlift.engines`` entry-point group. ``model`` says which physics it
integrates: ``"rigid"`` (Eq. 2; the three above agree to 1e-8 and the tests of engine
agreement run over them, :func:`engines_of`) or ``"flexible"`` (docs/flexible.md).
"""

from __future__ import annotations

from ..registry import Registry
from .base import FLEXIBLE, RIGID, Engine, EngineOptions
from .flexible import FlexibleEngine, FlexibleOptions
from .heyoka_batch import HeyokaBatchEngine, HeyokaBatchOptions
from .heyoka_engine import HeyokaEngine, HeyokaOptions
from .scipy_engine import ScipyEngine, ScipyOptions

#: Engines by ``integrator.engine``.
ENGINES: Registry[Engine] = Registry("engine", "tetherlift.engines")
ENGINES.register(HeyokaBatchEngine.name, HeyokaBatchEngine())
ENGINES.register(HeyokaEngine.name, HeyokaEngine())
ENGINES.register(ScipyEngine.name, ScipyEngine())
ENGINES.register(FlexibleEngine.name, FlexibleEngine())

#: The default engine's name.
DEFAULT_ENGINE = HeyokaBatchEngine.name


def engine_for(options) -> Engine:
    """The engine whose options ``options`` are."""
    return ENGINES[options.engine]


def engines_of(model: str) -> list[str]:
    """The registered engines that integrate ``model`` (:data:`RIGID` or :data:`FLEXIBLE`)."""
    return [name for name in ENGINES if ENGINES[name].model == model]


__all__ = [
    "DEFAULT_ENGINE",
    "ENGINES",
    "FLEXIBLE",
    "RIGID",
    "Engine",
    "EngineOptions",
    "FlexibleEngine",
    "FlexibleOptions",
    "HeyokaBatchEngine",
    "HeyokaBatchOptions",
    "HeyokaEngine",
    "HeyokaOptions",
    "ScipyEngine",
    "ScipyOptions",
    "engine_for",
    "engines_of",
]
