"""The flexible engine: an elastic, lumped-mass tether (docs/flexible.md).

The orbiter (with the stowed tether) and the payload are point masses; the deployed tether is
beads joined by segments that pull when stretched and never push, in an Earth-centred
inertial frame, with gravity on every body. Deployment pays tether out at the orbiter by the
scheme's law (every scheme of :data:`tetherlift.SCHEMES`), adding beads as it grows; the release
rule is the rigid model's, on the orbiter-payload chord.

- :mod:`.options`: :class:`FlexibleOptions`, the ``integrator.*`` keys;
- :mod:`.equations`: the equations of motion, written once for NumPy and heyoka;
- :mod:`.tether`: the beads, the deployment's stages, the initial state, the bead-adding rule
  and the chord's attitude;
- :mod:`.compiled`: the compiled integrators and their events;
- :mod:`.engine`: a run, stage by stage, and its result;
- :mod:`.released`: the released payload under J2;
- :mod:`.convergence`: the rigid limit, over stiffness and bead count.
"""

from .engine import FlexibleEngine
from .options import DEFAULT_BEADS, GRAVITIES, FlexibleOptions

__all__ = ["DEFAULT_BEADS", "GRAVITIES", "FlexibleEngine", "FlexibleOptions"]
