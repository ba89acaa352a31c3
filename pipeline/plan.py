"""The runs of a study as a lazy product: counted before they exist, built chunk by chunk.

A study's runs are ``cases x product(sweep axes)`` (:mod:`pipeline.sweep`). A
:class:`RunTable` never holds them all: it counts them arithmetically and yields them in plan
order in :class:`Chunk` s of a few thousand, each with its cases, run ids (computed in bulk)
and parameter columns. Each section of a run (``system``, ``deployment``, ...) is validated
once per distinct value (:class:`pipeline.config.CaseBuilder`): a million rates share one
validated tether system.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .config import SECTIONS, Case, CaseBuilder, ConfigError

#: Runs per chunk of the plan: enough to amortise the per-chunk work, small in memory.
CHUNK_RUNS = 4096


@dataclass
class Chunk:
    """Consecutive runs of a plan (duplicates of earlier runs removed)."""

    positions: np.ndarray  #: plan positions of the runs (int64)
    cases: list[Case]
    run_ids: list[str]
    keys: np.ndarray  #: the run ids as integers (uint64), for fast membership tests
    columns: dict[str, list[Any]]  #: dotted parameter columns, plus the derived ones

    def __len__(self) -> int:
        return len(self.cases)


def run_key(run_id: str) -> int:
    """The 16-hex-digit run id as an unsigned 64-bit integer."""
    return int(run_id, 16)


@dataclass
class RunTable:
    """The runs of a study: ``cases`` (dicts of dotted overrides) times the product of
    ``axes`` (dotted key -> values, the last varying fastest), on ``base`` (run sections)."""

    base: dict[str, dict[str, Any]]
    cases: list[dict[str, Any]]
    axes: dict[str, list[Any]]
    swept: list[str]
    builder: CaseBuilder = field(default_factory=CaseBuilder)

    def __len__(self) -> int:
        return len(self.cases) * math.prod(len(v) for v in self.axes.values())

    def chunks(self, size: int = CHUNK_RUNS) -> Iterator[Chunk]:
        """The runs in plan order, ``size`` at a time; a run met twice is yielded once."""
        seen: set[int] = set()
        combos = ((c, combo) for c in range(len(self.cases)) for combo in self._product())
        position = 0
        while True:
            batch = list(itertools.islice(combos, size))
            if not batch:
                return
            chunk = self._chunk(batch, position, seen)
            position += len(batch)
            yield chunk

    def _product(self) -> Iterator[tuple]:
        return itertools.product(*self.axes.values())

    def _chunk(self, batch, first: int, seen: set[int]) -> Chunk:
        axes = list(self.axes)
        cases, ids, keys, positions = [], [], [], []
        for offset, (c, combo) in enumerate(batch):
            overrides = {**self.cases[c], **dict(zip(axes, combo, strict=True))}
            try:
                case, rid = self.builder.build(self.base, overrides)
            except ConfigError as exc:
                where = ", ".join(f"{k}={overrides[k]!r}" for k in self.swept if k in overrides)
                raise ConfigError(
                    f"{exc}" + (f" (in the run with {where})" if where else "")
                ) from None
            key = run_key(rid)
            if key in seen:  # the same run twice in a sweep: computed once
                continue
            seen.add(key)
            cases.append(case)
            ids.append(rid)
            keys.append(key)
            positions.append(first + offset)
        columns = self.builder.columns(cases)
        return Chunk(
            np.array(positions, dtype=np.int64),
            cases,
            ids,
            np.array(keys, dtype=np.uint64),
            columns,
        )


__all__ = ["CHUNK_RUNS", "SECTIONS", "Chunk", "RunTable", "run_key"]
