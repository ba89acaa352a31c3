"""The flexible engine's options (``integrator.*`` with ``integrator.engine=flexible``)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, Literal

from ...validation import check_fields, param

#: Gravity models: the rigid model's own (the c.m.'s field and the tidal field about it, to
#: second order), exact inverse-square on every body, and inverse-square plus J2.
GRAVITIES = ("tidal", "point", "j2")
#: Beads at full length when neither ``beads`` nor ``segment_length_km`` is given.
DEFAULT_BEADS = 8
#: How the tether starts: at the quasi-static strain of the gravity gradient, or unstretched.
INITIAL_STRAINS = ("static", "none")


@dataclass(frozen=True)
class FlexibleOptions:
    """Options of the flexible (lumped-mass) engine (``integrator=flexible``).

    Parameters
    ----------
    beads : int, optional
        Beads at full length, ``N`` (the tether is ``N + 1`` equal segments; 0: one segment
        between the end masses). At most one of ``beads`` and ``segment_length_km``; with
        neither, :data:`DEFAULT_BEADS`. A tether without mass is always one segment.
    segment_length_km : float, optional
        The longest segment at full length, km: ``N = ceil(l_max / segment_length_km) - 1``.
    EA_N : float
        Axial stiffness ``EA``, N: tension ``EA`` times the strain while taut.
    damping_ratio : float
        Internal (Kelvin-Voigt) damping as the damping ratio ``zeta`` of the fully deployed
        tether's axial bounce between the end masses: the material's retardation time is
        ``tau_d = 2 zeta / omega_a`` with ``omega_a = sqrt(EA / (l_max m_r))``.
    gravity : {'tidal', 'point', 'j2'}
        ``tidal``: the c.m.'s inverse-square field and the tidal field about the c.m. to
        second order (the rigid model's approximation); ``point``: inverse-square on every
        body; ``j2``: inverse-square plus Earth's J2, also for the released payload.
    inclination_deg, perigee_argument_deg : float
        ``gravity=j2`` only: where the equator is. The initial orbit's inclination to the
        equator, deg, and its argument of perigee from the ascending node, deg.
    initial_strain : {'static', 'none'}
        ``static``: every segment starts at the strain that balances the gravity gradient and
        the initial rotation (no bounce); ``none``: unstretched (a bounce of the amplitude of
        the static stretch follows).
    tol : float
        Taylor tolerance on the dimensionless state (the tether in units of ``l_max``). The
        steps are set by the fastest bead's oscillation, not by the tolerance: 1e-10 takes as
        many steps as 1e-14, each cheaper, and moves delta and the gains by less than 1e-11
        (3e-7 in a tether that goes slack and snaps, where the motion is chaotic).
    max_steps : int
        Taylor steps per run; beyond them the run fails.
    """

    section: ClassVar[str] = "integrator"
    engine: ClassVar[str] = "flexible"
    beads: int | None = param(None, ge=0, le=200, doc="beads at full length (null: 8)")
    segment_length_km: float | None = param(None, gt=0, doc="longest segment, km (sets beads)")
    EA_N: float = param(5e5, gt=0, le=1e12, doc="axial stiffness EA, N")
    damping_ratio: float = param(0.0, ge=0, le=1, doc="damping ratio of the axial bounce")
    gravity: Literal["tidal", "point", "j2"] = param(
        "tidal", choices=GRAVITIES, doc="tidal | point | j2"
    )
    inclination_deg: float = param(0.0, ge=0, le=180, doc="j2: orbit's inclination, deg")
    perigee_argument_deg: float = param(0.0, ge=-360, le=360, doc="j2: argument of perigee")
    initial_strain: Literal["static", "none"] = param(
        "static", choices=INITIAL_STRAINS, doc="static | none"
    )
    tol: float = param(1e-10, ge=1e-16, le=1e-6, doc="Taylor tolerance")
    max_steps: int = param(
        5_000_000, ge=1, le=10**10, doc="budget of Taylor steps per run; beyond it: failed"
    )

    def __post_init__(self) -> None:
        check_fields(self, self.section)
        if self.beads is not None and self.segment_length_km is not None:
            raise ValueError(
                f"{self.section}: give one of beads, segment_length_km; got beads={self.beads!r}"
                f", segment_length_km={self.segment_length_km!r} (set the other to null)"
            )

    def bead_count(self, max_length_km: float, tether_mass_kg: float) -> int:
        """``N``, the beads at full length: none for a tether without mass (a massless
        tether is a straight spring between the ends)."""
        if tether_mass_kg == 0.0:
            return 0
        if self.segment_length_km is not None:
            return max(math.ceil(max_length_km / self.segment_length_km - 1e-9) - 1, 0)
        return DEFAULT_BEADS if self.beads is None else self.beads
