"""Equations of motion of the deploying tethered system, Eq. (2), and its invariants, Eq. (1).

Dimensionless form (docs/model.md): time ``tau = n t`` with ``n = sqrt(K/a^3)`` of the initial
orbit, lengths in units of ``a``, so ``K = 1``. The state is

    y = [R, R', theta, theta', alpha, alpha', gamma, gamma']

with ``R`` the c.m. radius, ``theta`` its true anomaly, ``alpha`` the pitch and ``gamma`` the
roll; primes are ``d/dtau``. The tether length enters through ``lambda epsilon = l_t/a`` and
``lambda'/lambda = l_t'/l_t``.
"""

from __future__ import annotations

import math

import numpy as np

from .params import TetherSystem


def mass_ratios(length_m, system: TetherSystem):
    """Mass ratios at deployed length ``length_m`` (m) (Nomenclature; docs/model.md).

    Returns
    -------
    mu1, mu2, mu_t, mubar
        ``mu1 = (m10 - rho l_t)/m`` (orbiter with the undeployed tether), ``mu2 = m2/m``,
        ``mu_t = rho l_t/m`` (deployed tether), and
        ``mubar = m_e/m = (mu1 + mu_t/2)(mu2 + mu_t/2) - mu_t/6``.
    """
    m = system.total_mass_kg
    rho = system.tether_mass_kg / system.max_length_m
    mu_t = rho * np.asarray(length_m) / m
    mu2 = system.payload_mass_kg / m
    mu1, mubar = orbiter_and_inertia_ratios(mu2, mu_t)
    return mu1, mu2, mu_t, mubar


def orbiter_and_inertia_ratios(mu2, mu_t):
    """``mu1 = 1 - mu2 - mu_t`` and ``mubar``, from the payload's and deployed tether's ratios.

    Plain arithmetic: works on floats, arrays, and the symbolic expressions of the fast
    engine alike.
    """
    mu1 = 1.0 - mu2 - mu_t
    return mu1, (mu1 + 0.5 * mu_t) * (mu2 + 0.5 * mu_t) - mu_t / 6.0


def state_derivative(y, length_ratio, log_rate, mu1, mu2, mu_t, mubar, sin=math.sin, cos=math.cos):
    """Right-hand side of Eq. (2), ``dy/dtau``.

    Parameters
    ----------
    y : sequence of 8 floats
        ``[R, R', theta, theta', alpha, alpha', gamma, gamma']`` (dimensionless, rad).
    length_ratio : float
        ``lambda epsilon = l_t / a``.
    log_rate : float
        ``lambda'/lambda = (d l_t/d tau) / l_t``; zero after deployment.
    mu1, mu2, mu_t, mubar : float
        Mass ratios at the current length (:func:`mass_ratios`).
    sin, cos : callable
        The trigonometric functions to use. The arithmetic is generic, so the fast engine
        builds its compiled system from this same function with heyoka's ``sin``/``cos`` and
        symbolic arguments: Eq. (2) is written once for both engines.

    Notes
    -----
    The roll equation is the one the Lagrangian gives (the OCR of Eq. 2 is garbled):
    ``gamma'' = -[2 k gamma' + (1/2) sin 2gamma ((theta' + alpha')^2 + (3/R^3) cos^2 alpha)]``
    with ``k = (mu1/mubar)(mu2 + mu_t/2) lambda'/lambda = (1/2) d ln(m_e l_t^2)/d tau``.
    """
    R, dR, _theta, dtheta, alpha, dalpha, gamma, dgamma = y
    ca, sa = cos(alpha), sin(alpha)
    cg, sg = cos(gamma), sin(gamma)
    cg2 = cg * cg
    inv_r3 = 1.0 / (R * R * R)
    # s = m_e l_t^2 / (m R^2): the libration's share of the system's inertia.
    s = mubar * (length_ratio / R) ** 2
    k = mu1 * (mu2 + 0.5 * mu_t) / mubar * log_rate
    w = dtheta + dalpha  # in-plane angular rate of the tether
    ddR = R * dtheta * dtheta - inv_r3 * R * (1.0 - 1.5 * s * (1.0 - 3.0 * ca * ca * cg2))
    sin2a = 2.0 * sa * ca
    ddtheta = -2.0 * dR / R * dtheta + 1.5 * s * inv_r3 * sin2a * cg2
    ddalpha = (
        2.0 * w * (dgamma * sg / cg - k)
        + 2.0 * dR / R * dtheta
        - 1.5 * inv_r3 * sin2a * (1.0 + s * cg2)
    )
    ddgamma = -(2.0 * k * dgamma + sg * cg * (w * w + 3.0 * inv_r3 * ca * ca))
    return [dR, ddR, dtheta, ddtheta, dalpha, ddalpha, dgamma, ddgamma]


def energy(y, length_ratio, mubar):
    """Total energy ``(T + U) / (m a^2 n^2)`` of Eq. (1) at fixed tether length.

    Conserved after deployment; ``y`` may be an (8, N) array of states.
    """
    R, dR, _th, dth, alpha, dalpha, gamma, dgamma = np.asarray(y)
    cg2 = np.cos(gamma) ** 2
    inertia = mubar * length_ratio**2  # m_e l_t^2 / (m a^2)
    kinetic = 0.5 * (dR**2 + R**2 * dth**2) + 0.5 * inertia * (
        (dth + dalpha) ** 2 * cg2 + dgamma**2
    )
    potential = -1.0 / R + 0.5 * inertia / R**3 * (1.0 - 3.0 * np.cos(alpha) ** 2 * cg2)
    return kinetic + potential


def orbit_normal_angular_momentum(y, length_ratio, mubar):
    """Angular momentum normal to the orbit over ``m a^2 n``.

    ``m R^2 theta' + m_e l^2 (theta' + alpha') cos^2 gamma``, made dimensionless.

    Conserved whenever the tether length is fixed (``theta`` is cyclic in Eq. 1).
    """
    R, _dR, _th, dth, _alpha, dalpha, gamma, _dgamma = np.asarray(y)
    return R**2 * dth + mubar * length_ratio**2 * (dth + dalpha) * np.cos(gamma) ** 2


def libration_energy_scale(length_ratio, mubar):
    """``m_e l^2 n^2 / (m a^2 n^2)``: the size of the libration energy, dimensionless."""
    return mubar * length_ratio**2
