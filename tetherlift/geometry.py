"""Where the bodies are: c.m., orbiter and payload positions along a sampled trajectory."""

from __future__ import annotations

import numpy as np

from .params import TetherSystem


def end_offsets_km(length_km, system: TetherSystem):
    """Signed distances of the orbiter and the payload from the c.m. along the tether, km.

    With a deployed length ``l`` of density ``rho = mt/l_max``, the c.m. lies
    ``d = (m2 l + rho l^2/2)/m`` from the orbiter; the payload is at ``l - d`` (``r2`` at full
    length), the orbiter at ``-d``.
    """
    length_km = np.asarray(length_km, dtype=float)
    rho_kg_km = system.tether_mass_kg / system.max_length_km
    d = (system.payload_mass_kg * length_km + 0.5 * rho_kg_km * length_km**2) / system.total_mass_kg
    return -d, length_km - d


def body_positions_km(
    R_km, theta_rad, alpha_rad, gamma_rad, length_km, system: TetherSystem
) -> dict[str, np.ndarray]:
    """Inertial positions (N, 3) of the c.m., orbiter and payload in the paper's X-Y-Z frame.

    ``X`` is the normal of the original orbit; the tether unit vector is that of Eq. (5).
    """
    R_km, theta, alpha, gamma = (
        np.asarray(v, dtype=float) for v in (R_km, theta_rad, alpha_rad, gamma_rad)
    )
    cm = np.stack([np.zeros_like(R_km), R_km * np.cos(theta), R_km * np.sin(theta)], axis=-1)
    along = np.stack(
        [
            -np.sin(gamma),
            np.cos(gamma) * np.cos(theta + alpha),
            np.cos(gamma) * np.sin(theta + alpha),
        ],
        axis=-1,
    )
    orbiter_off, payload_off = end_offsets_km(length_km, system)
    return {
        "cm": cm,
        "orbiter": cm + orbiter_off[..., None] * along,
        "payload": cm + payload_off[..., None] * along,
    }


def conic_points_km(position_km, velocity_kms, mu_km3_s2: float, n_points: int = 361) -> np.ndarray:
    """Points (n_points, 3) of the Keplerian orbit through a state, one revolution, km.

    For an escape orbit, the branch out to 10 times the initial radius.
    """
    r0 = np.asarray(position_km, dtype=float)
    v0 = np.asarray(velocity_kms, dtype=float)
    h = np.cross(r0, v0)
    e_vec = np.cross(v0, h) / mu_km3_s2 - r0 / np.linalg.norm(r0)
    e = float(np.linalg.norm(e_vec))
    p = float(h @ h) / mu_km3_s2
    w = h / np.linalg.norm(h)
    p_hat = e_vec / e if e > 1e-12 else r0 / np.linalg.norm(r0)
    q_hat = np.cross(w, p_hat)
    if e < 1.0:
        nu = np.linspace(0.0, 2.0 * np.pi, n_points)
    else:
        nu_max = np.arccos(np.clip((p / (10.0 * np.linalg.norm(r0)) - 1.0) / e, -1.0, 1.0))
        nu = np.linspace(-nu_max, nu_max, n_points)
    r = p / (1.0 + e * np.cos(nu))
    return r[:, None] * (np.cos(nu)[:, None] * p_hat + np.sin(nu)[:, None] * q_hat)
