"""What a run produces, whatever engine computed it: status, metrics and trajectory."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np

from .deployment import DeploymentScheme, Span
from .orbit import OrbitElements


class Status(enum.StrEnum):
    """Outcome of a run."""

    RELEASED = "released"  #: released at an upward crossing of the local vertical
    NO_RELEASE = "no_release"  #: no such crossing within the wait; the reason says why
    FAILED = "failed"  #: the computation failed; the reason is the message


RELEASED, NO_RELEASE, FAILED = Status.RELEASED, Status.NO_RELEASE, Status.FAILED

#: ``status_reason`` of a ``no_release`` run.
TUMBLING = "tumbling"  #: the tether rotates backwards through both verticals
FLIPPED = "flipped"  #: the payload stays below the orbiter
TIMEOUT = "timeout"  #: neither, within the wait

#: Names of the scalar metrics of a run, in the order of the Parquet columns.
METRIC_NAMES = (
    "release_time_s",
    "deployment_end_s",
    "delta",
    "apogee_gain_km",
    "apogee_gain_from_perigee_km",
    "semimajor_axis_gain_km",
    "semimajor_axis_after_km",
    "apogee_radius_after_km",
    "eccentricity_after",
    "inclination_change_deg",
    "r2_km",
    "rule_7_4delta_km",
    "eq26_apogee_gain_km",
)


@dataclass(frozen=True)
class Trajectory:
    """The run sampled on a time grid (plus the end of deployment and the release instant).

    Angles in rad; ``*_rate`` in units of the mean motion ``n``; ``R_rate_kms`` in km/s.
    """

    t_s: np.ndarray
    R_km: np.ndarray
    R_rate_kms: np.ndarray
    theta_rad: np.ndarray
    theta_rate: np.ndarray
    alpha_rad: np.ndarray
    alpha_rate: np.ndarray
    gamma_rad: np.ndarray
    gamma_rate: np.ndarray
    length_km: np.ndarray

    def as_dict(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass(frozen=True)
class RunResult:
    """Everything one run produces. Metrics are NaN unless ``status == 'released'``."""

    status: Status
    status_reason: str = ""
    release_time_s: float = math.nan
    deployment_end_s: float = math.nan
    delta: float = math.nan
    apogee_gain_km: float = math.nan
    apogee_gain_from_perigee_km: float = math.nan
    semimajor_axis_gain_km: float = math.nan
    semimajor_axis_after_km: float = math.nan
    apogee_radius_after_km: float = math.nan
    eccentricity_after: float = math.nan
    inclination_change_deg: float = math.nan
    r2_km: float = math.nan
    rule_7_4delta_km: float = math.nan
    eq26_apogee_gain_km: float = math.nan
    release_position_km: np.ndarray | None = None
    release_velocity_kms: np.ndarray | None = None
    release_elements: OrbitElements | None = None
    trajectory: Trajectory | None = field(default=None, repr=False)
    rhs_evaluations: int = 0  #: RHS calls (scipy) or Taylor steps (heyoka)
    engine: str = ""  #: the engine that computed the run ("" for a prescribed release)

    @property
    def released(self) -> bool:
        return self.status == RELEASED

    def metrics(self) -> dict[str, float]:
        """The scalar metrics, by :data:`METRIC_NAMES`."""
        return {name: float(getattr(self, name)) for name in METRIC_NAMES}


def sample_times_s(dt_s: float, t_dep_s: float, t_end_s: float) -> np.ndarray:
    """The trajectory's sample times: every ``dt_s``, the end of deployment, the last instant."""
    t = np.arange(0.0, t_end_s, dt_s)
    extra = [t_end_s, t_dep_s] if t_dep_s <= t_end_s else [t_end_s]
    return np.unique(np.concatenate([t, extra]))


def trajectory_from_states(
    t_s: np.ndarray,
    y: np.ndarray,
    scheme: DeploymentScheme,
    span: Span,
    a_km: float,
) -> Trajectory:
    """A :class:`Trajectory` from dimensionless states ``y`` (8, N) at times ``t_s`` (s).

    The length comes from the scheme; rates are scaled with the mean motion of ``span``.
    """
    n = span.mean_motion_rad_s
    return Trajectory(
        t_s=t_s,
        R_km=y[0] * a_km,
        R_rate_kms=y[1] * a_km * n,
        theta_rad=y[2],
        theta_rate=y[3],
        alpha_rad=y[4],
        alpha_rate=y[5],
        gamma_rad=y[6],
        gamma_rate=y[7],
        length_km=np.asarray(scheme.length_m(t_s, span)) / 1e3,
    )
