"""A user's deployment scheme in one small class: fast to half length, then slow.

The README's plug-in example. Installed (``pip install -e examples/two_rate``), its entry
point registers it as ``two-rate`` in every process that runs tetherlift, Dask workers on
other hosts included:

    python -m pipeline +study=single deployment.scheme=two-rate \\
        deployment.fast_mps=30 deployment.slow_mps=10
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import tetherlift as tl
from tetherlift.validation import param


@dataclass(frozen=True)
class TwoRate(tl.DeploymentScheme):
    """``fast_mps`` up to half the length, then ``slow_mps``: two segments of a linear law."""

    name: ClassVar[str] = "two-rate"
    law: ClassVar[tl.LengthLaw] = tl.LINEAR  # l = p0 + p1 t on each segment
    fast_mps: float = param(gt=0, doc="speed up to half length, m/s")
    slow_mps: float = param(gt=0, doc="speed from half length on, m/s")

    def segments(self, span: tl.Span) -> list[tl.Segment]:
        half = 0.5 * (span.lmax_m - span.l0_m)
        t1 = half / self.fast_mps  # the switch
        return [
            tl.Segment(t1, (span.l0_m, self.fast_mps)),
            tl.Segment(
                t1 + half / self.slow_mps, (span.l0_m + half - self.slow_mps * t1, self.slow_mps)
            ),
        ]
