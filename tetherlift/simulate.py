"""One run: :func:`simulate` hands it to the engine its options select."""

from __future__ import annotations

from .deployment import DeploymentScheme
from .engines import DEFAULT_ENGINE, ENGINES, engine_for
from .params import InitialAttitude, InitialOrbit, TetherSystem
from .release import PrescribedRelease, Release, SimulatedRelease, release_from_prescribed_state
from .result import RunResult


def simulate(
    system: TetherSystem,
    orbit: InitialOrbit,
    attitude: InitialAttitude,
    scheme: DeploymentScheme,
    options=None,
    sample_dt_s: float | None = None,
    release: Release | None = None,
) -> RunResult:
    """Simulate one run: deployment, the wait at full length, the release and the new orbit.

    Parameters
    ----------
    system, orbit, attitude : TetherSystem, InitialOrbit, InitialAttitude
        The physical case.
    scheme : DeploymentScheme
        Deployment scheme (:mod:`tetherlift.deployment`).
    options : HeyokaOptions or ScipyOptions, optional
        The engine's options; their type selects the engine (default: the fast engine).
    sample_dt_s : float, optional
        Sample the trajectory every ``sample_dt_s`` seconds (plus the end of deployment and
        the release); ``None`` skips the trajectory.
    release : SimulatedRelease or PrescribedRelease, optional
        Default: simulated, waiting up to 3 orbits. A prescribed release (Table 1) needs no
        integration and ignores the scheme, the attitude and the options.

    Returns
    -------
    RunResult
        ``status`` is ``released``, ``no_release`` (``status_reason`` ``tumbling``: the tether
        rotates backwards; ``flipped``: the payload stays below the orbiter; ``timeout``:
        neither within the wait) or ``failed`` (the integrator's message).
    """
    release = SimulatedRelease() if release is None else release
    if isinstance(release, PrescribedRelease):
        return release_from_prescribed_state(
            system, orbit, release.pitch_rate, release.rate_reference
        )
    if options is None:
        options = ENGINES[DEFAULT_ENGINE].options_type()
    engine = engine_for(options)
    return engine.simulate(system, orbit, attitude, scheme, release, options, sample_dt_s)
