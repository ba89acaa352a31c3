"""tetherlift: raising a payload by deploying it upward on a tether and releasing it.

The physics of the paper "Effects of Deployment Rates and Librations on Tethered Payload
Raising": the 3-D libration model with tether mass and variable-mass deployment (Eq. 2),
deployment schemes, the release at the local vertical, the released payload's orbit
(Eqs. 5-15) and the closed forms (Eqs. 26, 29). Pure functions and frozen dataclasses;
no I/O (the fast engine keeps its compiled code in a cache directory).

Example
-------
>>> import tetherlift as tl
>>> system = tl.TetherSystem(86_000, 23_100, 500, initial_length_m=10, max_length_km=100)
>>> result = tl.simulate(system, tl.InitialOrbit(7516.0), tl.InitialAttitude(roll_deg=10),
...                      tl.Uniform(rate_mps=15.0))
>>> result.status, round(result.apogee_gain_km)  # doctest: +SKIP
('released', 1104)
"""

from .bounds import MAX_DEPLOYMENT_ORBITS, check_run
from .closed_form import (
    eq26_apogee_radius_km,
    exponential_drift_threshold,
    pendulum_release_rate,
    rule_7_4delta_gain_km,
    uniform_extremum_rates_mps,
)
from .deployment import (
    EXPONENTIAL,
    LINEAR,
    SCHEMES,
    SMOOTHSTEP,
    DeploymentScheme,
    Exponential,
    FullLength,
    LengthLaw,
    Segment,
    SmoothStart,
    Span,
    Uniform,
    make_scheme,
)
from .dynamics import energy, mass_ratios, orbit_normal_angular_momentum, state_derivative
from .engines import ENGINES, HeyokaBatchOptions, HeyokaOptions, ScipyOptions
from .engines.scipy_engine import equations_of_motion
from .geometry import body_positions_km, conic_points_km, end_offsets_km
from .orbit import OrbitElements, orbit_elements, payload_state
from .params import (
    EARTH_EQUATORIAL_RADIUS_KM,
    MU_EARTH_KM3_S2,
    InitialAttitude,
    InitialOrbit,
    TetherSystem,
)
from .rate_profile import CUBIC_RATE, RateProfile
from .release import (
    RELEASES,
    PrescribedRelease,
    SimulatedRelease,
    initial_state,
    release_from_prescribed_state,
    release_metrics,
)
from .result import (
    FAILED,
    FLIPPED,
    METRIC_NAMES,
    NO_RELEASE,
    REENTRY,
    RELEASED,
    SLACK,
    TIMEOUT,
    TUMBLING,
    RunResult,
    Status,
    Trajectory,
)
from .simulate import simulate
from .tension import TensionAlongTether, run_tension, tension_N

__version__ = "0.2.0"

__all__ = [
    "CUBIC_RATE",
    "EARTH_EQUATORIAL_RADIUS_KM",
    "ENGINES",
    "EXPONENTIAL",
    "FAILED",
    "FLIPPED",
    "LINEAR",
    "MAX_DEPLOYMENT_ORBITS",
    "METRIC_NAMES",
    "MU_EARTH_KM3_S2",
    "NO_RELEASE",
    "REENTRY",
    "RELEASED",
    "RELEASES",
    "SCHEMES",
    "SLACK",
    "SMOOTHSTEP",
    "TIMEOUT",
    "TUMBLING",
    "DeploymentScheme",
    "Exponential",
    "FullLength",
    "HeyokaBatchOptions",
    "HeyokaOptions",
    "InitialAttitude",
    "InitialOrbit",
    "LengthLaw",
    "OrbitElements",
    "PrescribedRelease",
    "RateProfile",
    "RunResult",
    "ScipyOptions",
    "Segment",
    "SimulatedRelease",
    "SmoothStart",
    "Span",
    "Status",
    "TensionAlongTether",
    "TetherSystem",
    "Trajectory",
    "Uniform",
    "body_positions_km",
    "check_run",
    "conic_points_km",
    "end_offsets_km",
    "energy",
    "eq26_apogee_radius_km",
    "equations_of_motion",
    "exponential_drift_threshold",
    "initial_state",
    "make_scheme",
    "mass_ratios",
    "orbit_elements",
    "orbit_normal_angular_momentum",
    "payload_state",
    "pendulum_release_rate",
    "release_from_prescribed_state",
    "release_metrics",
    "rule_7_4delta_gain_km",
    "run_tension",
    "simulate",
    "state_derivative",
    "tension_N",
    "uniform_extremum_rates_mps",
]
