"""The lumped-mass tether's equations of motion, written once for NumPy and for heyoka.

Units (docs/flexible.md): time ``tau = n t`` as in the rigid model; the orbit in units of
``a`` and the tether in units of its full length ``l_max``, ``kappa = l_max / a``; masses in
units of the total mass ``m``; forces in units of ``m l_max n^2``. Positions are in the paper's
inertial frame (``X`` the initial orbit's normal, ``Y`` towards its perigee).

The bodies are integrated relative to a *reference particle* ``X_ref``, a free point on the
c.m.'s initial orbit (with J2 when the bodies feel it), as Encke did for perturbed orbits:
body ``i`` is at ``X_ref + kappa r_i``. The tether's motion is then resolved in its own unit
(a strain of 1e-12 on a 10 m segment is still visible; in absolute coordinates the
integrator's tolerance would be ``tol a``, 7.5 um, and a 10 m segment's strain would drown
in it), and gravity differences are computed in forms without cancellation.

The bodies of a tether with ``k`` beads are numbered from the payload: 0 the payload, ``1..k``
the beads, ``k + 1`` the orbiter. Segment ``j`` joins bodies ``j`` and ``j + 1``; segment ``k``,
next to the orbiter, is the one that grows during deployment. Equation numbers (F1-F10) are
those of docs/flexible.md.

A vector is a sequence of three components, each a float, a NumPy array (many samples at
once) or a heyoka expression; ``ops`` gives ``sqrt`` and ``sum`` for the kind in use
(:data:`NUMPY_OPS`, or heyoka's functions in the engine).
"""

from __future__ import annotations

from collections.abc import Sequence
from types import SimpleNamespace
from typing import Any

import numpy as np

#: The functions the equations use, as NumPy provides them.
NUMPY_OPS = SimpleNamespace(sqrt=np.sqrt, sum=sum)

Vector = Sequence[Any]


def dot(a: Vector, b: Vector):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def sub(a: Vector, b: Vector) -> list:
    return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]


def stage_masses(k: int, rest, rho, segment, m1, m2) -> list:
    """The masses of the ``k + 2`` bodies, Eq. (F2), with ``rest`` the rest length of the
    segment next to the orbiter.

    Each segment's material is lumped half at each of its ends; the orbiter carries, besides
    ``m1``, the tether still stowed, ``rho (1 - l)``, and half of the growing segment. ``rho``
    is the tether's density (``mt/m`` in these units), ``segment`` the fixed segments' rest
    length; only the orbiter's mass and that of the body next to it change, and the total is
    ``m1 + m2 + rho`` at every length.
    """
    orbiter = m1 + rho * (1.0 - k * segment) - 0.5 * rho * rest
    if k == 0:
        return [m2 + 0.5 * rho * rest, orbiter]
    beads = [rho * segment] * (k - 1) + [0.5 * rho * (segment + rest)]
    return [m2 + 0.5 * rho * segment, *beads, orbiter]


def strains(pos: Sequence[Vector], vel: Sequence[Vector], rest: Sequence, rest_rate: Sequence,
            ops) -> tuple[list, list, list, list]:  # fmt: skip
    """Each segment's separation vector, length, strain and strain rate, Eq. (F4).

    ``d_j = r_{j+1} - r_j``, ``l_j = |d_j|``, ``eps_j = l_j / L_j - 1`` and the material strain
    rate ``eps_j' = (l_j' - l_j L_j' / L_j) / L_j`` (for the growing segment, the rate at which
    its material stretches, not the rate at which it is paid out).
    """
    seps, lengths, eps, eps_rate = [], [], [], []
    for j in range(len(rest)):
        d = sub(pos[j + 1], pos[j])
        dd = sub(vel[j + 1], vel[j])
        ell = ops.sqrt(dot(d, d))
        seps.append(d)
        lengths.append(ell)
        eps.append(ell / rest[j] - 1.0)
        eps_rate.append((dot(d, dd) / ell - ell * rest_rate[j] / rest[j]) / rest[j])
    return seps, lengths, eps, eps_rate


def tensions(eps: Sequence, eps_rate: Sequence, taut: Sequence, EA, tau_d=None) -> list:
    """The segments' tensions, Eq. (F5): ``T = EA (eps + tau_d eps')`` while taut, 0 while
    slack. ``taut`` is 1 or 0 per segment (the engine switches it at the events where the
    strain or the damped tension crosses zero); ``tau_d=None``: no damping."""
    if tau_d is None:
        return [f * EA * e for f, e in zip(taut, eps, strict=True)]
    return [f * EA * (e + tau_d * r) for f, e, r in zip(taut, eps, eps_rate, strict=True)]


def segment_forces(seps, lengths, tension) -> list:
    """The force of every segment on the bodies: ``T_j d_j / l_j`` on body ``j`` (towards
    the orbiter's side) and its opposite on body ``j + 1``: a pull while ``T >= 0``."""
    out = [[0.0, 0.0, 0.0] for _ in range(len(seps) + 1)]
    for j, (d, ell, t) in enumerate(zip(seps, lengths, tension, strict=True)):
        scale = t / ell
        for c in range(3):
            out[j][c] = out[j][c] + scale * d[c]
            out[j + 1][c] = out[j + 1][c] - scale * d[c]
    return out


def payout_accelerations(vel, masses, seps, lengths, mdot, speed) -> tuple[list, list]:
    """The paid-out material's momentum, Eq. (F3): accelerations of the body next to the
    orbiter and of the orbiter.

    Material joins that body at ``mdot = rho l'/2`` (half of what is paid out: the other half
    stays lumped at the orbiter, Eq. F2). It leaves the orbiter at the reel's speed ``l'``
    along the segment, ``v_O + l' e`` with ``e`` the unit vector from the orbiter to the
    body, as the rigid model's tether slides out: a push ``-mdot l' e`` on the orbiter and
    ``mdot (v_O + l' e - v_k)`` on the body. Momentum is conserved.
    """
    k = len(vel) - 2
    o = k + 1
    e = [-c / lengths[k] for c in seps[k]]
    bead = [mdot * (vel[o][c] + speed * e[c] - vel[k][c]) / masses[k] for c in range(3)]
    orbiter = [-mdot * speed * e[c] / masses[o] for c in range(3)]
    return bead, orbiter


# ------------------------------------------------------------------------------- gravity
def kepler(X: Vector, ops) -> list:
    """``-X / |X|^3``."""
    r2 = dot(X, X)
    s = 1.0 / (r2 * ops.sqrt(r2))
    return [-X[0] * s, -X[1] * s, -X[2] * s]


def j2_acceleration(x: Vector, j2, pole: Vector, ops) -> list:
    """Earth's J2 at ``x`` (units of ``a``), Eq. (F7):
    ``-(3 J2 / 2 |x|^5) [(1 - 5 z^2 / |x|^2) x + 2 z p]``, ``J2`` here ``J2 (R_e / a)^2``,
    ``p`` the unit vector of Earth's axis, ``z = x . p``."""
    r2 = dot(x, x)
    z = dot(x, pole)
    c = -1.5 * j2 / (r2 * r2 * ops.sqrt(r2))
    radial = c * (1.0 - 5.0 * z * z / r2)
    return [radial * x[i] + 2.0 * c * z * pole[i] for i in range(3)]


def encke(X: Vector, r: Vector, kappa, ops) -> list:
    """``(g(X + kappa r) - g(X)) / kappa`` for ``g(x) = -x/|x|^3``, without cancellation
    (Eq. F6): ``(F(q) X / kappa - r) / |X + kappa r|^3`` with ``q = kappa r.(kappa r + 2X)/|X|^2``
    and ``F(q) = q (3 + 3q + q^2) / (1 + (1 + q)^(3/2))``."""
    R2 = dot(X, X)
    q_over = dot(r, [kappa * r[i] + 2.0 * X[i] for i in range(3)]) / R2  # q / kappa
    q = kappa * q_over
    s = 1.0 + q
    big = s * ops.sqrt(s)  # (1 + q)^(3/2) = |X + kappa r|^3 / |X|^3
    f_over = q_over * (3.0 + 3.0 * q + q * q) / (1.0 + big)
    inv = 1.0 / (R2 * ops.sqrt(R2) * big)
    return [(f_over * X[i] - r[i]) * inv for i in range(3)]


def relative_gravity(kind: str, X: Vector, pos: Sequence[Vector], masses: Sequence, kappa, ops,
                     j2=None, pole=None) -> tuple[list, list]:  # fmt: skip
    """The reference particle's acceleration (units ``a n^2``) and each body's acceleration
    relative to it (units ``l_max n^2``), for gravity ``kind``:

    - ``point``: inverse-square on every body (Eq. F6);
    - ``j2``: inverse-square plus J2 on every body and on the reference (Eq. F7);
    - ``tidal``: the rigid model's gravity (Eq. F8): the inverse-square field at the c.m.
      ``X_c`` and the tidal field about it to second order, as the gradient of one potential
      (Eq. F9) so that energy is conserved and the c.m. feels the tether's quadrupole as in
      Eq. (2). With ``rho_i`` the bodies' places about the c.m. and ``R = |X_c|``, body ``i``
      accelerates by ``A + kappa [3 (X_c . rho_i) X_c / R^5 - rho_i / R^3]`` and every body
      by the same ``A = g(X_c) + kappa^2 sum_j m_j [3 (X_c . rho_j) rho_j / R^5
      - 7.5 (X_c . rho_j)^2 X_c / R^7 + 1.5 |rho_j|^2 X_c / R^5] / M``.
    """
    ref = kepler(X, ops)
    if kind == "j2":
        ref = [a + b for a, b in zip(ref, j2_acceleration(X, j2, pole, ops), strict=True)]
    if kind in ("point", "j2"):
        out = []
        for r in pos:
            g = encke(X, r, kappa, ops)
            if kind == "j2":
                x = [X[i] + kappa * r[i] for i in range(3)]
                here, there = j2_acceleration(x, j2, pole, ops), j2_acceleration(X, j2, pole, ops)
                g = [g[i] + (here[i] - there[i]) / kappa for i in range(3)]
            out.append(g)
        return ref, out
    total = ops.sum(list(masses))
    cm = [ops.sum([m * r[i] for m, r in zip(masses, pos, strict=True)]) / total for i in range(3)]
    Xc = [X[i] + kappa * cm[i] for i in range(3)]
    R2 = dot(Xc, Xc)
    inv_r3 = 1.0 / (R2 * ops.sqrt(R2))
    inv_r5 = inv_r3 / R2
    rel = [sub(r, cm) for r in pos]
    xr = [dot(Xc, r) for r in rel]
    s1 = [
        ops.sum([m * q * r[i] for m, q, r in zip(masses, xr, rel, strict=True)]) for i in range(3)
    ]
    s2 = ops.sum([m * q * q for m, q in zip(masses, xr, strict=True)])
    s3 = ops.sum([m * dot(r, r) for m, r in zip(masses, rel, strict=True)])
    monopole = encke(X, cm, kappa, ops)  # (g(X_c) - g(X)) / kappa
    radial = kappa * inv_r5 * (1.5 * s3 - 7.5 * s2 / R2) / total
    common = [monopole[i] + radial * Xc[i] + 3.0 * kappa * inv_r5 * s1[i] / total for i in range(3)]
    out = [
        [common[i] + 3.0 * inv_r5 * q * Xc[i] - inv_r3 * r[i] for i in range(3)]
        for q, r in zip(xr, rel, strict=True)
    ]
    return ref, out


def right_hand_side(X, V, pos, vel, masses, rest, rest_rate, taut, EA, tau_d, gravity: str,
                    kappa, ops, payout=None, j2=None, pole=None):  # fmt: skip
    """The rates of the reference particle and of every body, Eqs. (F1)-(F9): the one
    function the engine compiles and the tests evaluate.

    Returns ``(dX, dV, dr, du)``: the reference's velocity and acceleration (units of ``a``)
    and each body's relative velocity and acceleration (units of ``l_max``). ``payout`` is
    ``(mdot, speed)`` during deployment (:func:`payout_accelerations`), else None.
    """
    seps, lengths, eps, eps_rate = strains(pos, vel, rest, rest_rate, ops)
    force = segment_forces(seps, lengths, tensions(eps, eps_rate, taut, EA, tau_d))
    ref, gravity_rel = relative_gravity(gravity, X, pos, masses, kappa, ops, j2, pole)
    acc = [[gravity_rel[i][c] + force[i][c] / masses[i] for c in range(3)] for i in range(len(pos))]
    if payout is not None:
        bead, orbiter = payout_accelerations(vel, masses, seps, lengths, *payout)
        k = len(pos) - 2
        acc[k] = [acc[k][c] + bead[c] for c in range(3)]
        acc[k + 1] = [acc[k + 1][c] + orbiter[c] for c in range(3)]
    return list(V), ref, [list(v) for v in vel], acc


# ----------------------------------------------------------------------------- invariants
def _columns(bodies: np.ndarray) -> tuple[list, list]:
    b = np.asarray(bodies, dtype=float)
    pos = [np.moveaxis(b[..., i, 0:3], -1, 0) for i in range(b.shape[-2])]
    vel = [np.moveaxis(b[..., i, 3:6], -1, 0) for i in range(b.shape[-2])]
    return pos, vel


def energy(reference: np.ndarray, bodies: np.ndarray, masses, rest, EA, gravity: str, kappa,
           j2=0.0, pole=(0.0, 0.0, 1.0)) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """The system's energy, conserved at fixed length without damping (the tests'
    invariant), as ``(orbit, tether)``: the reference's specific orbital energy times the
    total mass (units ``m a^2 n^2``), and the rest (units ``m l_max^2 n^2``: the bodies'
    kinetic and potential energy relative to the reference's, and the elastic energy),
    each computed without cancellation. ``reference``: (..., 6); ``bodies``: (..., B, 6).
    """
    ref = np.asarray(reference, dtype=float)
    X = np.moveaxis(ref[..., 0:3], -1, 0)
    V = np.moveaxis(ref[..., 3:6], -1, 0)
    pos, vel = _columns(bodies)
    m = [float(v) for v in masses]
    M = sum(m)
    R = np.sqrt(dot(X, X))
    orbit = M * (0.5 * dot(V, V) - 1.0 / R)

    def delta_u(x_rel):  # (U(X + kappa r) - U(X)) / kappa^2 per unit mass, U = -1/|x|
        x = [X[i] + kappa * x_rel[i] for i in range(3)]
        r_here = np.sqrt(dot(x, x))
        num = dot(x_rel, [kappa * x_rel[i] + 2.0 * X[i] for i in range(3)])  # (r^2 - R^2)/kappa
        return num / ((r_here + R) * r_here * R) / kappa

    tether = 0.0
    for mi, u in zip(m, vel, strict=True):
        tether = tether + mi * (dot(V, u) / kappa + 0.5 * dot(u, u))
    if gravity == "tidal":
        cm = [sum(mi * r[i] for mi, r in zip(m, pos, strict=True)) / M for i in range(3)]
        Xc = [X[i] + kappa * cm[i] for i in range(3)]
        Rc2 = dot(Xc, Xc)
        Rc = np.sqrt(Rc2)
        tether = tether + M * delta_u(cm)
        for mi, r in zip(m, pos, strict=True):
            rho = sub(r, cm)
            tether = tether - 0.5 * mi * (3.0 * dot(Xc, rho) ** 2 / Rc2 - dot(rho, rho)) / Rc**3
    else:
        for mi, r in zip(m, pos, strict=True):
            tether = tether + mi * delta_u(r)
            if gravity == "j2":
                x = [X[i] + kappa * r[i] for i in range(3)]
                tether = (
                    tether
                    + mi * (_j2_potential(x, j2, pole) - _j2_potential(X, j2, pole)) / kappa**2
                )
        if gravity == "j2":
            orbit = orbit + M * _j2_potential(X, j2, pole)
    _, _, eps, _ = strains(pos, vel, rest, [0.0] * len(rest), NUMPY_OPS)
    for e, L in zip(eps, rest, strict=True):
        tether = tether + 0.5 * EA * L * np.maximum(e, 0.0) ** 2
    return orbit, tether


def _j2_potential(x, j2, pole):
    r2 = dot(x, x)
    z = dot(x, pole)
    return 0.5 * j2 * (3.0 * z * z / r2 - 1.0) / (r2 * np.sqrt(r2))


def angular_momentum(reference: np.ndarray, bodies: np.ndarray, masses, kappa):
    """Total angular momentum about Earth's centre as ``(orbit, tether)``: ``M X x V`` of
    the reference (units ``m a^2 n``) and the rest, ``sum m_i [X x u_i + r_i x V + kappa
    r_i x u_i] / kappa`` (units ``m l_max^2 n``); each (..., 3)."""
    ref = np.asarray(reference, dtype=float)
    b = np.asarray(bodies, dtype=float)
    m = np.asarray(masses, dtype=float)
    X, V = ref[..., None, 0:3], ref[..., None, 3:6]
    r, u = b[..., 0:3], b[..., 3:6]
    orbit = m.sum() * np.cross(ref[..., 0:3], ref[..., 3:6])
    rest = np.cross(X, u) + np.cross(r, V) + kappa * np.cross(r, u)
    return orbit, np.sum(m[:, None] * rest, axis=-2) / kappa
