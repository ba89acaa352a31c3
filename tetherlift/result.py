"""What a run produces, whatever engine computed it: status, metrics and trajectory."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np

from .deployment import DeploymentScheme, Span
from .orbit import OrbitElements
from .params import EARTH_EQUATORIAL_RADIUS_KM, InitialOrbit, TetherSystem
from .tension import RunTension, tension_N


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
#: Noted in ``status_reason`` (whatever the status) when the tension went negative while the
#: tether was deployed or librating: the rigid-tether model no longer holds for that run.
SLACK = "slack"
#: Noted in ``status_reason`` of a released run whose new orbit's perigee is below the Earth's
#: surface (``perigee_radius_after_km`` < :data:`~tetherlift.params.EARTH_EQUATORIAL_RADIUS_KM`):
#: the conic is computed, but the payload falls back to the Earth before it completes it.
REENTRY = "reentry"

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
    "perigee_radius_after_km",
    "eccentricity_after",
    "inclination_change_deg",
    "r2_km",
    "rule_7_4delta_km",
    "eq26_apogee_gain_km",
    "tension_min_N",
    "tension_max_N",
    "tension_at_release_N",
    "taut",
    "tension_margin",
    "tension_margin_at_s",
    # The flexible tether's own (NaN for a rigid tether): docs/flexible.md.
    "strain_max",
    "segment_tension_min_N",
    "segment_tension_max_N",
    "slack_episodes",
    "slack_time_s",
)


@dataclass(frozen=True)
class Trajectory:
    """The run sampled on a time grid (plus the end of deployment and the release instant).

    Angles in rad; ``*_rate`` in units of the mean motion ``n``; ``R_rate_kms`` in km/s;
    ``tension_N`` is the tether's tension where it leaves the deployer, N
    (:func:`tetherlift.tension.tension_N`).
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
    tension_N: np.ndarray

    def as_dict(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass(frozen=True)
class BeadTrack:
    """Where the bodies of a flexible tether are, on the trajectory's samples.

    ``positions_km`` (samples, N + 2, 3): the payload, the beads from the payload's side (in
    the order they were added), the orbiter, in the paper's inertial frame, km; NaN for a bead
    not yet deployed. ``segment_tension_N`` (samples, N + 1): the tension of the segment from
    each of those bodies towards the orbiter, N (NaN where there is none yet).
    """

    t_s: np.ndarray
    positions_km: np.ndarray
    segment_tension_N: np.ndarray


@dataclass(frozen=True)
class RunResult:
    """Everything one run produces. Metrics are NaN unless ``status == 'released'``, except the
    tension's: ``tension_min_N``/``tension_max_N`` (the least and greatest tension anywhere
    along the tether over deployment and the wait) and ``taut`` (``tension_min_N > 0``) are
    computed for every simulated run that did not fail; ``tension_at_release_N`` is the
    deployer's tension at the release. ``taut`` is ``None`` where no tension was computed.
    ``tension_margin`` is the slack margin, dimensionless: the least over the run, from the
    instant 1 % of the deployable length is out (``t_c``, the first time ``l_t`` reaches
    ``l_t0 + 0.01 (l_max - l_t0)``: :func:`tetherlift.tension.margin_from_s`) to its end, of the
    least tension along the tether over the gravity-gradient tension of the current length,
    ``3 n^2 l_t m_r`` (:func:`tetherlift.tension.margin_ratio`): about 1 at rest on the local
    vertical, 0.5 with half of that tension left, below 0 slack. ``tension_margin_at_s`` is
    when it occurs, s from the start of the run (``t_c`` itself when the least is there).
    ``tension_min_N``, set in the first seconds at ~10 m of tether, does not say that; ``taut``
    stays the validity flag. NaN if the run ends before ``t_c``. The flexible engine leaves
    both NaN: its segments' tension is the elastic one of their strain, and its slack is
    counted as ``slack_episodes``/``slack_time_s`` (docs/flexible.md).

    A flexible tether (docs/flexible.md) also gives ``strain_max``, the greatest strain of any
    segment, ``segment_tension_min_N``/``segment_tension_max_N``, the least and greatest
    segment tension (its ``tension_min_N``/``tension_max_N``: a segment's tension is the
    tension along the tether there), and ``slack_episodes``/``slack_time_s``, how often and
    for how long some segment was slack (``taut``: never); a rigid tether leaves them NaN.
    ``beads`` is the flexible tether's bodies on the trajectory's samples."""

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
    perigee_radius_after_km: float = math.nan
    eccentricity_after: float = math.nan
    inclination_change_deg: float = math.nan
    r2_km: float = math.nan
    rule_7_4delta_km: float = math.nan
    eq26_apogee_gain_km: float = math.nan
    tension_min_N: float = math.nan
    tension_max_N: float = math.nan
    tension_at_release_N: float = math.nan
    taut: bool | None = None
    tension_margin: float = math.nan
    tension_margin_at_s: float = math.nan
    strain_max: float = math.nan
    segment_tension_min_N: float = math.nan
    segment_tension_max_N: float = math.nan
    slack_episodes: float = math.nan
    slack_time_s: float = math.nan
    release_position_km: np.ndarray | None = None
    release_velocity_kms: np.ndarray | None = None
    release_elements: OrbitElements | None = None
    trajectory: Trajectory | None = field(default=None, repr=False)
    beads: BeadTrack | None = field(default=None, repr=False)
    rhs_evaluations: int = 0  #: RHS calls (scipy) or Taylor steps (heyoka)
    engine: str = ""  #: the engine that computed the run ("" for a prescribed release)

    def __post_init__(self) -> None:
        below = self.perigee_radius_after_km < EARTH_EQUATORIAL_RADIUS_KM
        if self.status == RELEASED and below and REENTRY not in self.status_reason.split("; "):
            reason = f"{self.status_reason}; {REENTRY}" if self.status_reason else REENTRY
            object.__setattr__(self, "status_reason", reason)  # one rule for every engine

    @property
    def released(self) -> bool:
        return self.status == RELEASED

    def metrics(self) -> dict[str, float]:
        """The scalar metrics, by :data:`METRIC_NAMES` (``taut`` as 1.0 / 0.0, NaN if unknown:
        one numeric column type in every batch of the metrics table)."""
        taut = math.nan if self.taut is None else float(self.taut)
        return {name: taut if name == "taut" else float(getattr(self, name))
                for name in METRIC_NAMES}  # fmt: skip


def tension_metrics(tension: RunTension, status: Status, reason: str) -> dict:
    """The tension's fields of a :class:`RunResult` and its ``status_reason`` (one rule for
    every engine): ``taut`` unless the least tension was negative, which adds :data:`SLACK`
    to the reason and leaves the status alone."""
    taut = None if math.isnan(tension.min_N) else bool(tension.min_N >= 0.0)
    if taut is False:
        reason = f"{reason}; {SLACK}" if reason else SLACK
    return {
        "status_reason": reason,
        "tension_min_N": tension.min_N,
        "tension_max_N": tension.max_N,
        "tension_at_release_N": tension.at_end_N if status == RELEASED else math.nan,
        "taut": taut,
        "tension_margin": tension.margin,
        "tension_margin_at_s": tension.margin_at_s,
    }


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
    system: TetherSystem,
    orbit: InitialOrbit,
) -> Trajectory:
    """A :class:`Trajectory` from dimensionless states ``y`` (8, N) at times ``t_s`` (s).

    The length comes from the scheme; rates are scaled with the mean motion of ``span``; the
    tension is the deployer's (at the end of deployment, with the deployment's speed).
    """
    n = span.mean_motion_rad_s
    length_m = np.asarray(scheme.length_m(t_s, span), dtype=float)
    tension = tension_N(
        y, length_m, scheme.speed_mps(t_s, span), scheme.acceleration_mps2(t_s, span), system, orbit
    )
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
        length_km=length_m / 1e3,
        tension_N=np.asarray(tension.deployer_N, dtype=float),
    )
