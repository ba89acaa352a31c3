"""Exact invariants of a set of point masses in a central field, written from the state.

The helpers of ``tests/tetherlift/test_invariants.py``. They take point masses, whatever model
produced them: the rigid tether of Eq. (1) is mapped onto five point masses that carry its mass, its
inertia and its material velocities exactly (:func:`rigid_tether_points`); a lumped-mass tether's
beads are point masses already. Nothing here calls into tetherlift: the geometry (Eq. 5 and its time
derivative) is written out again, so a mistake in Eq. (2) cannot hide in code these checks share
with it.

Units are the caller's: masses, positions and velocities in any consistent units, with the
gravitational constant ``mu`` in the same ones (the rigid tether's are dimensionless: masses
over the total mass ``m``, lengths over ``a``, time ``tau = n t``, so ``mu = 1``). Arrays
broadcast: ``masses`` (P,) or (..., P), ``positions``/``velocities`` (..., P, 3). Everything
is plain arithmetic, so complex arguments work too (the complex-step derivative of an
invariant along a flow).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class PointMasses(NamedTuple):
    """``masses`` (..., P), ``positions`` and ``velocities`` (..., P, 3), inertial frame."""

    masses: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray


def angular_momentum_about_normal(points: PointMasses) -> np.ndarray:
    """``sum_i m_i (r_i x v_i) . X``: the angular momentum about the original orbit's normal
    ``X``. Conserved whenever every force is central about the origin or internal (gravity
    of a spherical Earth, tether tension); for the rigid tether it is ``p_theta``."""
    r, v = points.positions, points.velocities
    return np.sum(points.masses * (r[..., 1] * v[..., 2] - r[..., 2] * v[..., 1]), axis=-1)


def kinetic_energy(points: PointMasses) -> np.ndarray:
    """``sum_i m_i |v_i|^2 / 2``."""
    v = points.velocities
    return 0.5 * np.sum(points.masses * np.sum(v * v, axis=-1), axis=-1)


def point_mass_potential(points: PointMasses, mu: float = 1.0) -> np.ndarray:
    """``-mu sum_i m_i / |r_i|``: the exact potential of the masses in a point-mass field (a
    lumped-mass tether's, integrated without expansion)."""
    r = points.positions
    return -mu * np.sum(points.masses / np.sqrt(np.sum(r * r, axis=-1)), axis=-1)


def quadrupole_potential(points: PointMasses, mu: float = 1.0) -> np.ndarray:
    """The potential :func:`point_mass_potential` expanded to second order in the masses'
    offsets ``d_i`` from their centre of mass ``R`` (the order Eq. (1) keeps):

        -mu M / |R| + (mu / (2 |R|^3)) sum_i m_i (|d_i|^2 - 3 (d_i . R/|R|)^2)

    (the first-order term vanishes about the centre of mass)."""
    m, r = points.masses, points.positions
    total = np.sum(m, axis=-1)
    centre = np.sum(m[..., None] * r, axis=-2) / total[..., None]
    radius2 = np.sum(centre * centre, axis=-1)
    d = r - centre[..., None, :]
    along = np.sum(d * centre[..., None, :], axis=-1)  # d_i . R
    quad = np.sum(m * (np.sum(d * d, axis=-1) - 3.0 * along * along / radius2[..., None]), -1)
    radius = np.sqrt(radius2)
    return -mu * total / radius + 0.5 * mu * quad / (radius2 * radius)


def energy(points: PointMasses, mu: float = 1.0, potential=quadrupole_potential) -> np.ndarray:
    """Kinetic plus potential energy (Eq. 1's potential by default)."""
    return kinetic_energy(points) + potential(points, mu)


def rigid_tether_points(y, length_ratio, length_rate, mu2, mu_t) -> PointMasses:
    """The rigid deploying tether of Eq. (1) as five point masses, dimensionless.

    Parameters
    ----------
    y : array (8,) or (8, N)
        ``[R, R', theta, theta', alpha, alpha', gamma, gamma']`` (Eq. 2's state: lengths over
        ``a``, time ``tau = n t``, angles in rad).
    length_ratio, length_rate : float or array (N,)
        ``l_t / a`` and its rate ``(d l_t / d tau) / a``.
    mu2, mu_t : float or array (N,)
        ``m2/m`` and the deployed tether's ``rho l_t / m``; the orbiter with its stowed tether
        is ``mu1 = 1 - mu2 - mu_t``.

    Returns
    -------
    PointMasses
        Masses over ``m``; positions and velocities over ``a`` and ``a n``, in the inertial
        frame of Eq. (5) (``X`` the orbit normal, the c.m. at ``R (0, cos theta, sin theta)``).

    Notes
    -----
    Along the tether's unit vector ``e`` (Eq. 5: ``(-sin gamma, cos gamma cos(theta + alpha),
    cos gamma sin(theta + alpha))``), measured from the c.m., the orbiter is at ``-q1`` with
    ``q1 = l (mu2 + mu_t/2)`` and the payload at ``q2 = l (mu1 + mu_t/2)``. The orbiter moves
    along ``e`` at ``q1' = -(mu2 + mu_t) l'`` and every deployed material point (tether and
    payload) at ``mu1 l'`` (paid out at ``l'`` relative to the orbiter); across the tether, at
    ``q e'``. The uniform deployed tether is replaced by ``mu_t/6``, ``2 mu_t/3``, ``mu_t/6`` at
    its ends and middle, moving with it: Simpson's rule, exact for the mass, the c.m., the
    inertia, the momentum, the angular momentum and the kinetic energy, all integrals of at
    most quadratic functions of ``q``. Two of the five share the orbiter's place but not its
    velocity.
    """
    R, dR, th, dth, al, dal, ga, dga = y
    mu1 = 1.0 - mu2 - mu_t
    q1 = length_ratio * (mu2 + 0.5 * mu_t)
    q2 = length_ratio * (mu1 + 0.5 * mu_t)
    phi, dphi = th + al, dth + dal
    cg, sg, cp, sp = np.cos(ga), np.sin(ga), np.cos(phi), np.sin(phi)
    zero = 0.0 * R
    e = np.stack([-sg, cg * cp, cg * sp], axis=-1)
    de = np.stack([-cg * dga, -sg * dga * cp - cg * sp * dphi, -sg * dga * sp + cg * cp * dphi], -1)
    centre = np.stack([zero, R * np.cos(th), R * np.sin(th)], axis=-1)
    centre_velocity = np.stack(
        [zero, dR * np.cos(th) - R * dth * np.sin(th), dR * np.sin(th) + R * dth * np.cos(th)], -1
    )
    deployed = mu1 * length_rate
    # (mass, place along e, speed along e) of the orbiter, tether end, middle, end, payload
    rows = [
        (mu1, -q1, -(mu2 + mu_t) * length_rate),
        (mu_t / 6.0, -q1, deployed),
        (2.0 * mu_t / 3.0, 0.5 * (q2 - q1), deployed),
        (mu_t / 6.0, q2, deployed),
        (mu2 + zero, q2, deployed),
    ]
    masses = np.stack([np.broadcast_to(mass + zero, np.shape(zero)) for mass, _, _ in rows], -1)
    positions = np.stack([centre + np.asarray(q)[..., None] * e for _, q, _ in rows], axis=-2)
    velocities = np.stack(
        [
            centre_velocity + np.asarray(s)[..., None] * e + np.asarray(q)[..., None] * de
            for _, q, s in rows
        ],
        axis=-2,
    )
    return PointMasses(masses, positions, velocities)


class KeplerOrbit(NamedTuple):
    """A free point mass's orbit from its two invariants (lengths and times in the caller's
    units; ``inf`` where an escape orbit has none)."""

    energy: np.ndarray  #: specific, ``v^2/2 - mu/r``
    angular_momentum: np.ndarray  #: specific, ``r x v`` (..., 3)
    semimajor_axis: np.ndarray
    eccentricity: np.ndarray
    perigee: np.ndarray
    apogee: np.ndarray
    inclination_deg: np.ndarray  #: of ``r x v`` to the ``X`` axis (the original orbit normal)


def kepler_orbit(position, velocity, mu: float) -> KeplerOrbit:
    """The conic of a point mass at ``position`` with ``velocity`` (arrays (..., 3)) in the
    field ``mu``, from its specific energy ``E`` and angular momentum ``h`` alone:
    ``a = -mu/(2E)``, ``e = sqrt(1 + 2 E h^2/mu^2)``, perigee ``h^2/(mu (1 + e))``, apogee
    ``h^2/(mu (1 - e))``, ``cos i = h_X/|h|``."""
    r = np.asarray(position, dtype=float)
    v = np.asarray(velocity, dtype=float)
    energy = 0.5 * np.sum(v * v, axis=-1) - mu / np.sqrt(np.sum(r * r, axis=-1))
    h = np.cross(r, v)
    h2 = np.sum(h * h, axis=-1)
    e = np.sqrt(np.maximum(1.0 + 2.0 * energy * h2 / mu**2, 0.0))
    with np.errstate(divide="ignore"):
        a = np.where(energy < 0.0, -mu / (2.0 * energy), np.inf)
        apogee = np.where(e < 1.0, h2 / (mu * (1.0 - e)), np.inf)
    inclination = np.degrees(np.arccos(np.clip(h[..., 0] / np.sqrt(h2), -1.0, 1.0)))
    return KeplerOrbit(energy, h, a, e, h2 / (mu * (1.0 + e)), apogee, inclination)


def prescribed_release_orbit(masses_kg, max_length_km, perigee_km, e, rate_factor, mu):
    """Table 1's release (docs/model.md), written out: the c.m. at perigee on its Keplerian
    orbit, the tether vertical, pitch rate ``rate_factor`` times the local orbital rate
    ``v_p/r_p``; the payload, ``r2 = (m1 + mt/2)/m l_max`` above the c.m., moves along the
    horizontal at ``v_p + (1 + rate_factor)(v_p/r_p) r2``. Its :func:`kepler_orbit`."""
    m1, m2, mt = masses_kg
    r2 = (m1 + mt / 2) / (m1 + m2 + mt) * max_length_km
    vp = np.sqrt(mu * (1.0 + e) / perigee_km)
    speed = vp + (1.0 + rate_factor) * vp / perigee_km * r2
    return kepler_orbit([0.0, perigee_km + r2, 0.0], [0.0, 0.0, speed], mu)
