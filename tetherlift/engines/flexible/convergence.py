"""How the flexible tether approaches the rigid one as it stiffens and its beads multiply.

:func:`convergence_table` runs each case with the rigid reference engine and with the flexible
one over a grid of stiffnesses and bead counts (``gravity=tidal``, the rigid model's own
gravity) and gives the relative differences of delta, the apogee gain and the release time.
``python -m pipeline.bench --flexible`` prints it; docs/flexible.md quotes it.
"""

from __future__ import annotations

import time
from collections.abc import Iterable

from ...deployment import DeploymentScheme, FullLength
from ...params import InitialAttitude, InitialOrbit, TetherSystem
from ...rate_profile import RateProfile
from ...release import SimulatedRelease
from ..scipy_engine import ScipyEngine, ScipyOptions
from .engine import FlexibleEngine
from .options import FlexibleOptions

#: The cases of the table: a libration at full length, and a deployment that starts at the
#: paper's 13.25 m/s and slows to 0.5 m/s (a uniform deployment stops at 13.25 m/s: a stiff
#: tether bounces back further than it is stretched and goes slack, which the rigid model's
#: impulse at the reel hides), with and without tether mass.
CASES: dict[str, tuple[bool, DeploymentScheme, InitialAttitude]] = {
    "libration, pitch -30, roll 10": (True, FullLength(), InitialAttitude(-30.0, 10.0)),
    "deployment 13.25 -> 0.5 m/s": (True, RateProfile(13.25, 13.25, 13.25, 0.5, 14.0),
                                    InitialAttitude()),
    "the same, massless tether": (False, RateProfile(13.25, 13.25, 13.25, 0.5, 14.0),
                                  InitialAttitude()),
}  # fmt: skip
METRICS = ("delta", "apogee_gain_km", "release_time_s")


def paper_system(tether_mass: bool = True) -> TetherSystem:
    """The paper's circular-orbit system: 86,000 / 23,100 / 500 kg, 10 m to 100 km."""
    return TetherSystem(86_000.0, 23_100.0, 500.0 if tether_mass else 0.0, 10.0, 100.0)


def convergence_table(stiffnesses_N: Iterable[float], beads: Iterable[int],
                      cases: dict | None = None) -> list[dict]:  # fmt: skip
    """One row per case, ``EA`` and bead count: ``{case, EA_N, beads, <metric>_rel, slack_episodes,
    steps, seconds}``, each ``<metric>_rel`` the flexible run's relative difference from the
    rigid reference (SciPy at ``rtol = 1e-12``) on the same run. A massless tether has no
    beads: its rows are computed once per stiffness."""
    orbit = InitialOrbit(7516.0)
    rows = []
    for name, (massive, scheme, attitude) in (cases or CASES).items():
        system = paper_system(massive)
        rigid = ScipyEngine().simulate(system, orbit, attitude, scheme, SimulatedRelease(),
                                       ScipyOptions(rtol=1e-12, atol=1e-14))  # fmt: skip
        for EA in stiffnesses_N:
            for n in beads if massive else [0]:
                options = FlexibleOptions(EA_N=EA, beads=n)
                started = time.perf_counter()
                run = FlexibleEngine().simulate(
                    system, orbit, attitude, scheme, SimulatedRelease(), options
                )
                row = {"case": name, "EA_N": EA, "beads": n}
                for metric in METRICS:
                    row[f"{metric}_rel"] = getattr(run, metric) / getattr(rigid, metric) - 1.0
                row.update(slack_episodes=run.slack_episodes, steps=run.rhs_evaluations,
                           seconds=time.perf_counter() - started)  # fmt: skip
                rows.append(row)
    return rows
