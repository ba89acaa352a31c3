"""The lumped-mass tether of one run: its beads, the deployment's stages, its initial state,
the bead-adding rule, and the chord attitude the release rule is measured on.

Pure NumPy, in the dimensionless units of :mod:`tetherlift.engines.flexible.equations`.
A body's state is a row ``[x, y, z, u, v, w]`` (position and velocity); a tether of ``k``
beads is a ``(k + 2, 6)`` array, payload first, orbiter last.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...deployment import NUMPY_OPS, DeploymentScheme, Span
from ...params import InitialOrbit, TetherSystem
from . import equations
from .options import FlexibleOptions

#: Earth's J2 and equatorial radius (km), for ``gravity=j2``.
J2_EARTH = 1.08262668e-3
EARTH_RADIUS_KM = 6378.137


@dataclass(frozen=True)
class Tether:
    """A run's tether in the engine's units (tether lengths in ``l_max``, masses in ``m``,
    forces in ``m l_max n^2``, time in ``1/n``; :mod:`.equations`).

    ``beads`` at full length ``N``; ``segment`` the rest length of every segment at full
    length, ``1 / (N + 1)``; ``rho`` the density, ``mt / m``; ``EA`` the stiffness;
    ``tau_d`` the damping's retardation time (Eq. F5); ``kappa = l_max / a``.
    """

    beads: int
    segment: float
    rho: float
    m1: float
    m2: float
    EA: float
    tau_d: float
    kappa: float
    j2: float
    pole: tuple[float, float, float]
    a_km: float
    lmax_m: float
    n_rad_s: float
    m_kg: float

    @classmethod
    def of(cls, system: TetherSystem, orbit: InitialOrbit, options: FlexibleOptions) -> Tether:
        a_km = orbit.semimajor_axis_km
        n = orbit.mean_motion_rad_s
        m = system.total_mass_kg
        lmax = system.max_length_m
        mt = system.tether_mass_kg
        beads = options.bead_count(system.max_length_km, mt)
        reduced = (system.orbiter_mass_kg + mt / 2) * (system.payload_mass_kg + mt / 2) / m
        omega_bounce = math.sqrt(options.EA_N / (lmax * reduced))  # rad/s
        inc = math.radians(options.inclination_deg)
        arg = math.radians(options.perigee_argument_deg)
        return cls(
            beads=beads,
            segment=1.0 / (beads + 1),
            rho=mt / m,
            m1=system.orbiter_mass_kg / m,
            m2=system.payload_mass_kg / m,
            EA=options.EA_N / (m * lmax * n * n),
            tau_d=2.0 * options.damping_ratio / omega_bounce * n,
            kappa=system.max_length_km / a_km,
            j2=J2_EARTH * (EARTH_RADIUS_KM / a_km) ** 2,
            pole=(math.cos(inc), math.sin(inc) * math.sin(arg), math.sin(inc) * math.cos(arg)),
            a_km=a_km,
            lmax_m=lmax,
            n_rad_s=n,
            m_kg=m,
        )

    @property
    def force_N(self) -> float:
        """The unit of force, ``m l_max n^2``, N."""
        return self.m_kg * self.lmax_m * self.n_rad_s**2

    def common_parameters(self) -> list[float]:
        """The values of :data:`tetherlift.engines.flexible.compiled.COMMON`."""
        return [self.rho, self.segment, self.m1, self.m2, self.EA, self.tau_d, self.kappa,
                self.j2, *self.pole]  # fmt: skip

    def masses(self, k: int, rest_last) -> np.ndarray:
        """The bodies' masses with ``k`` beads and the orbiter's segment at ``rest_last``
        (a float, or an array of samples: then (B, samples))."""
        values = equations.stage_masses(k, rest_last, self.rho, self.segment, self.m1, self.m2)
        return np.array([np.broadcast_to(v, np.shape(rest_last)) for v in values], dtype=float)

    def rest_lengths(self, k: int, rest_last) -> list:
        return [self.segment] * k + [rest_last]

    def beads_at(self, length: float) -> int:
        """Beads on a deployed tether of ``length`` (units of ``l_max``): one more each time
        the segment next to the orbiter reaches twice :attr:`segment` (the rule of
        docs/flexible.md), so that segment's rest length stays in ``[L, 2L)``."""
        if self.beads == 0:
            return 0
        return min(max(math.floor(length / self.segment + 1e-12) - 1, 0), self.beads - 1)


@dataclass(frozen=True)
class StagePlan:
    """A stretch of deployment with one law segment and one bead count (``tau``: ``n t``)."""

    tau_start: float
    tau_end: float
    k: int
    parameters: tuple[float, ...]
    split_after: bool  #: a bead is added at ``tau_end``


def deployment_stages(scheme: DeploymentScheme, span: Span, tether: Tether) -> list[StagePlan]:
    """The deployment cut at the scheme's segment ends and where beads are added.

    Bead ``k + 1`` comes when the deployed length reaches ``(k + 2) L`` (the segment next to
    the orbiter is then ``2 L`` long and splits into two of ``L``); the last one at the end of
    deployment, when the tether is ``(N + 1) L = l_max``. The first instant of each is found
    by bisection on the scheme's length, to the last bit.
    """
    segments = scheme.segments(span)
    if not segments:
        return []
    n = span.mean_motion_rad_s
    k0 = tether.beads_at(span.l0_m / span.lmax_m)
    t_end = segments[-1].end_s
    splits = [
        _first_time(scheme, span, (k + 2) * tether.segment * span.lmax_m, t_end)
        for k in range(k0, tether.beads - 1)
    ]
    if tether.beads > k0:
        splits.append(t_end)
    cuts = sorted({*(s.end_s for s in segments), *splits})
    stages, start, k = [], 0.0, k0
    split_set = set(splits)
    for cut in cuts:
        if cut <= start:
            k += cut in split_set
            continue
        parameters = next(s.parameters for s in segments if s.end_s >= cut)
        stages.append(StagePlan(start * n, cut * n, k, tuple(parameters), cut in split_set))
        k += cut in split_set
        start = cut
    return stages


def _first_time(scheme: DeploymentScheme, span: Span, length_m: float, t_end: float) -> float:
    """The first time the scheme's length reaches ``length_m``, s (bisection)."""
    lo, hi = 0.0, t_end
    for segment in scheme.segments(span):  # the first segment that gets there
        if float(scheme.length_m(segment.end_s, span)) >= length_m:
            hi = segment.end_s
            break
        lo = segment.end_s
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        if float(scheme.length_m(mid, span)) >= length_m:
            hi = mid
        else:
            lo = mid
    return hi


def law_length(scheme: DeploymentScheme, parameters, tau, tether: Tether):
    """The deployed length (units of ``l_max``) and its rate ``d/dtau`` on a stage's law."""
    t_s = np.asarray(tau, dtype=float) / tether.n_rad_s
    ell = scheme.law.length(t_s, parameters, NUMPY_OPS) / tether.lmax_m
    speed = scheme.law.speed(t_s, parameters, NUMPY_OPS) / (tether.lmax_m * tether.n_rad_s)
    return ell + 0.0 * t_s, speed + 0.0 * t_s


# --------------------------------------------------------------------------- initial state
def _frame(y):
    """The c.m.'s position and velocity and the tether's unit vector ``e`` (payload side)
    and its rate, from the rigid model's state (Eq. 5's directions)."""
    R, dR, th, dth, al, dal, ga, dga = (float(v) for v in y)
    radial = np.array([0.0, math.cos(th), math.sin(th)])
    along = np.array([0.0, -math.sin(th), math.cos(th)])
    X, V = R * radial, dR * radial + R * dth * along
    phi, w = th + al, dth + dal
    e = np.array([-math.sin(ga), math.cos(ga) * math.cos(phi), math.cos(ga) * math.sin(phi)])
    de_dga = np.array([-math.cos(ga), -math.sin(ga) * math.cos(phi), -math.sin(ga) * math.sin(phi)])
    de_dphi = np.array([0.0, -math.cos(ga) * math.sin(phi), math.cos(ga) * math.cos(phi)])
    return X, V, e, dga * de_dga + w * de_dphi


def initial_bodies(y0, rest: list, masses: np.ndarray, speed: float, tether: Tether,
                   static: bool) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """The reference particle and the bodies on the straight line of the rigid state ``y0``,
    moving as the rigid tether: ``(reference (6,), bodies (B, 6))``.

    The reference is the c.m. of the rigid model. The payload and the beads move away from the
    orbiter at the pay-out speed ``speed`` (``d(l/l_max)/dtau``: the deployed tether slides out
    as in the rigid model) and turn with the tether's rates. With ``static``, each segment is
    stretched by the tension that holds the bodies against the gravity gradient and the
    rotation, ``T_j = W sum_{i <= j} m_i s_i`` with ``W = |e'|^2 + (3 (e . X)^2 / R^2 - 1) / R^3``
    (``s_i`` the distance from the c.m. along ``e``), by fixed-point iteration.
    """
    X, V, e, de = _frame(y0)
    R = float(np.linalg.norm(X))
    W = float(de @ de) + (3.0 * float(e @ X) ** 2 / R**2 - 1.0) / R**3
    m = np.asarray(masses, dtype=float)
    strain = np.zeros(len(rest))
    for _ in range(6 if static else 1):
        gaps = np.asarray(rest) * (1.0 + strain)
        s = -np.concatenate([[0.0], np.cumsum(gaps)])  # from the payload towards the orbiter
        s -= float(m @ s) / m.sum()
        if static:
            strain = np.maximum(W * np.cumsum(m * s)[:-1], 0.0) / tether.EA
    ds = np.full(len(m), speed)
    ds[-1] = 0.0  # the orbiter; the deployed bodies move away from it at the pay-out speed
    ds -= float(m @ ds) / m.sum()
    bodies = np.empty((len(m), 6))
    bodies[:, 0:3] = s[:, None] * e
    bodies[:, 3:6] = s[:, None] * de + ds[:, None] * e
    return np.concatenate([X, V]), bodies


def add_bead(bodies: np.ndarray, rest_last: float, speed: float, tether: Tether) -> np.ndarray:
    """The tether with one more bead, in the segment next to the orbiter (rest length
    ``rest_last``, paid out at ``speed``), one segment ``L`` from the body beyond it: Eq. (F10).

    The new bead is made of the material the two ends give up, the body beyond ``rho
    (rest_last - L) / 2`` and the orbiter ``rho L / 2``: it sits at their mass-weighted mean,
    the point ``f = L / rest_last`` of the way from that body to the orbiter, so that both new
    segments have the old one's strain and the c.m. stays. Its velocity is that of the
    material there as the tether slides out, ``v_k + f (v_O + l' e - v_k)`` (``e`` from the
    orbiter to the body): the half of the segment lumped at the orbiter was moving at the
    reel's speed, not with the orbiter, and the orbiter takes the recoil
    ``-(rho L / 2) l' e``, so that momentum is conserved.
    """
    b = np.array(bodies, dtype=float)
    f = tether.segment / rest_last
    beyond, orbiter = b[-2], b[-1]
    e = beyond[0:3] - orbiter[0:3]
    e /= np.linalg.norm(e)
    new = beyond + f * (orbiter - beyond)
    new[3:6] += f * speed * e
    given = 0.5 * tether.rho * tether.segment
    k = len(b) - 2
    orbiter_mass = tether.masses(k + 1, rest_last - tether.segment)[-1]
    b[-1, 3:6] -= given * speed * e / orbiter_mass
    return np.vstack([b[:-1], new, b[-1:]])


# ------------------------------------------------------------------------- chord attitude
def centre_of_mass(reference: np.ndarray, bodies: np.ndarray, masses, kappa: float):
    """The c.m.'s position and velocity (units of ``a``), (..., 3) each."""
    ref = np.asarray(reference, dtype=float)
    b = np.asarray(bodies, dtype=float)
    m = np.asarray(masses, dtype=float)
    m = m / m.sum(axis=0)
    cm = np.einsum("i...,...ij->...j", m, b)
    return ref[..., 0:3] + kappa * cm[..., 0:3], ref[..., 3:6] + kappa * cm[..., 3:6]


def chord_state(reference: np.ndarray, bodies: np.ndarray, masses, kappa: float) -> np.ndarray:
    """The rigid model's state ``[R, R', theta, theta', alpha, alpha', gamma, gamma']`` of
    the c.m. and of the orbiter-payload chord: (8, ...). ``reference`` (..., 6), ``bodies``
    (..., B, 6), ``masses`` (B,) or (B, ...).

    The frame is the c.m.'s: ``y0`` its radial direction, ``x0`` the normal of its osculating
    plane (the initial orbit's normal while the c.m. stays in it), ``z0 = x0 x y0``; the chord
    ``c = x_payload - x_orbiter`` has pitch ``alpha = atan2(c . z0, c . y0)`` and roll
    ``gamma = -asin(c . x0 / |c|)`` (Eq. 5's angles), and their rates relative to the frame
    turning at ``theta'``.
    """
    b = np.asarray(bodies, dtype=float)
    X, V = centre_of_mass(reference, b, masses, kappa)
    c = b[..., 0, 0:3] - b[..., -1, 0:3]
    dc = b[..., 0, 3:6] - b[..., -1, 3:6]
    R = np.linalg.norm(X, axis=-1)
    h = np.cross(X, V)
    hn = np.linalg.norm(h, axis=-1)
    x0 = h / hn[..., None]
    y0 = X / R[..., None]
    z0 = np.cross(x0, y0)
    cx, cy, cz = (np.sum(c * u, axis=-1) for u in (x0, y0, z0))
    cc = np.sum(c * c, axis=-1)
    inplane = cy * cy + cz * cz
    dth = hn / R**2
    dal = np.sum(np.cross(c, dc) * x0, axis=-1) / inplane - dth
    gamma = np.arctan2(-cx, np.sqrt(inplane))
    dcx = np.sum(dc * x0, axis=-1)
    dga = -(dcx * cc - cx * np.sum(c * dc, axis=-1)) / (cc * np.sqrt(inplane))
    theta = np.unwrap(np.atleast_1d(np.arctan2(X[..., 2], X[..., 1]))).reshape(np.shape(R))
    return np.array(
        [R, np.sum(X * V, axis=-1) / R, theta, dth, np.arctan2(cz, cy), dal, gamma, dga]
    )
