"""The runs of a study as a lazy product: counted before they exist, built chunk by chunk.

A study's runs are ``cases x product(sweep axes)`` (:mod:`pipeline.studies.sweep`), the last axis
varying fastest. A :class:`RunTable` never holds them all: it counts them arithmetically and
yields them in plan order in :class:`Chunk` s of a few thousand. Run ``i`` is found by index
arithmetic (its case and the index on each axis), so each section of a run (``system``,
``deployment``, ...) depends only on the case and the axes in that section: the chunk builds
each *distinct* section value once (:meth:`pipeline.config.schema.CaseBuilder.section` validates it
and caches its JSON), and the runs' columns are gathered from those by index. A million rates
share one validated tether system; a run id is one hash of cached fragments.
"""

from __future__ import annotations

import bisect
import hashlib
import math
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

import tetherlift as tl

from .schema import SECTIONS, SIMULATION_ONLY, Case, CaseBuilder, ConfigError

#: Runs per chunk of the plan: enough to amortise the per-chunk work, small in memory.
CHUNK_RUNS = 8192


@dataclass
class Chunk:
    """Consecutive runs of a plan (duplicates of earlier runs removed)."""

    positions: np.ndarray  #: plan positions of the runs (int64)
    cases: list[Case]
    run_ids: list[str]
    keys: np.ndarray  #: the run ids as integers (uint64), for fast membership tests
    columns: dict[str, list[Any]]  #: dotted parameter columns, plus the derived ones

    def __len__(self) -> int:
        return len(self.positions)


class CaseColumns(Sequence):
    """Cases held as columns: ``study.cases`` of a sampled study (a Monte Carlo or Saltelli
    sample, a case per run) without a dict per run: a column of numbers is a tenth of the
    memory of as many dicts.

    ``blocks`` are ``(shared, columns)`` pairs: each row of ``columns`` (dotted key -> a 1-D
    array, all of one length) is a case, ``shared`` (dotted key -> value) updated with that
    row's values; the cases are the blocks' rows in order. A case is built as a dict when asked
    for (``cases[i]``), its values Python scalars.
    """

    def __init__(self, blocks: Sequence[tuple[Mapping[str, Any], Mapping[str, Any]]]):
        self._blocks = []
        starts = [0]
        for shared, columns in blocks:
            arrays = {k: np.asarray(v) for k, v in columns.items()}
            sizes = {len(a) for a in arrays.values()}
            if len(sizes) > 1 or any(a.ndim != 1 for a in arrays.values()):
                raise ValueError("a block's columns must be 1-D arrays of one length")
            self._blocks.append((dict(shared), arrays))
            starts.append(starts[-1] + (sizes.pop() if sizes else 1))
        self._starts = starts
        self._of_section: dict[tuple[int, str], tuple[list, list]] = {}

    def __len__(self) -> int:
        return self._starts[-1]

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(len(self)))]
        if i < 0:
            i += len(self)
        if not 0 <= i < len(self):
            raise IndexError(i)
        b = bisect.bisect_right(self._starts, i) - 1
        shared, arrays = self._blocks[b]
        row = i - self._starts[b]
        return {**shared, **{k: a.item(row) for k, a in arrays.items()}}

    def section_items(self, i: int, section: str) -> list[tuple[str, Any]]:
        """``(leaf, value)`` of every key of case ``i`` in ``section`` (e.g. ``("rate_mps",
        13.1)`` for ``deployment.rate_mps``), in no particular order: what the planner asks of
        each case, without making its dict."""
        b = bisect.bisect_right(self._starts, i) - 1
        shared, arrays = self._of_section.get((b, section)) or self._split(b, section)
        row = i - self._starts[b]
        return [*shared, *((leaf, a.item(row)) for leaf, a in arrays)]

    def _split(self, b: int, section: str) -> tuple[list, list]:
        shared, arrays = self._blocks[b]
        leaf = {
            k: k.partition(".")[2] for k in [*shared, *arrays] if k.partition(".")[0] == section
        }
        parts = (
            [(leaf[k], v) for k, v in shared.items() if k in leaf and k not in arrays],
            [(leaf[k], a) for k, a in arrays.items() if k in leaf],
        )
        self._of_section[(b, section)] = parts
        return parts

    def keys(self) -> list[str]:
        """Every key a case sets, in the order a case's dict has them."""
        out: dict[str, None] = {}
        for shared, arrays in self._blocks:
            out.update(dict.fromkeys(shared))
            out.update(dict.fromkeys(arrays))
        return list(out)


def case_keys(cases: Sequence[Mapping[str, Any]]) -> list[str]:
    """Every dotted key the cases set, in order of appearance."""
    if isinstance(cases, CaseColumns):
        return cases.keys()
    return list(dict.fromkeys(k for case in cases for k in case))


def run_key(run_id: str) -> int:
    """The 16-hex-digit run id as an unsigned 64-bit integer."""
    return int(run_id, 16)


def run_keys(run_ids: Iterable[str]) -> np.ndarray:
    """:func:`run_key` of each run id, as a ``uint64`` array."""
    return np.array([int(r, 16) for r in run_ids], dtype=np.uint64)


@dataclass
class RunTable:
    """The runs of a study: ``cases`` (dicts of dotted overrides) times the product of
    ``axes`` (dotted key -> values, the last varying fastest), on ``base`` (run sections)."""

    base: dict[str, dict[str, Any]]
    cases: Sequence[Mapping[str, Any]]  #: dicts, or :class:`CaseColumns`
    axes: dict[str, Any]
    swept: list[str]
    builder: CaseBuilder = field(default_factory=CaseBuilder)
    #: Plan positions of runs that repeat an earlier one (found by the planner; skipped).
    duplicates: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    #: The run keys of the runs in plan order, duplicates skipped, once the planner has
    #: hashed them all: later passes take the ids from here instead of hashing again.
    known_keys: np.ndarray | None = None

    def __post_init__(self) -> None:
        self._shape = tuple(len(v) for v in self.axes.values())
        self._names = list(self.axes)
        # The sections the cases set, found once: each chunk asks for every section, and a
        # scan of every case for each (a Monte Carlo study is a case per run) makes the plan
        # quadratic in the runs.
        self._cased_sections = {k.partition(".")[0] for k in case_keys(self.cases)}
        sections = [n for n in SECTIONS if n in self.base or self._axes_of(n) or self._cased(n)]
        self._sections = sections

    def __len__(self) -> int:
        return len(self.cases) * math.prod(self._shape)

    def _axes_of(self, section: str) -> list[int]:
        return [i for i, k in enumerate(self._names) if k.partition(".")[0] == section]

    def _cased(self, section: str) -> bool:
        return section in self._cased_sections

    def chunks(
        self, size: int = CHUNK_RUNS, columns: bool = True, cases: bool = True
    ) -> Iterator[Chunk]:
        """The runs in plan order, ``size`` at a time (repeated runs skipped); without the
        parameter columns if ``columns`` is false, without the cases (an empty list) if
        ``cases`` is false (planning needs only the ids)."""
        if self.known_keys is not None:
            for positions, keys in self.key_chunks(size):
                yield self._chunk(positions, columns, keys, cases)
            return
        for positions in self._positions(size):
            yield self._chunk(positions, columns, with_cases=cases)

    def key_chunks(self, size: int = CHUNK_RUNS) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """``(positions, keys)`` of the runs, chunk by chunk as :meth:`chunks` gives them, once
        the planner has hashed them all: nothing is built (a study whose runs are all
        journaled needs no more to know it)."""
        if self.known_keys is None:
            raise RuntimeError("the runs' keys are known once the study is planned")
        taken = 0
        for positions in self._positions(size):
            yield positions, self.known_keys[taken : taken + len(positions)]
            taken += len(positions)

    def chunk_of(self, positions: np.ndarray, keys: np.ndarray, columns: bool = True) -> Chunk:
        """The runs at ``positions`` (of one chunk of :meth:`key_chunks`, or some of them),
        with their ``keys``: cases, and parameter columns unless ``columns`` is false."""
        return self._chunk(positions, columns, keys)

    def _positions(self, size: int) -> Iterator[np.ndarray]:
        total = len(self)
        for start in range(0, total, size):
            positions = np.arange(start, min(start + size, total), dtype=np.int64)
            if len(self.duplicates):
                positions = positions[~np.isin(positions, self.duplicates)]
            if len(positions):
                yield positions

    def _chunk(
        self,
        positions: np.ndarray,
        columns: bool = True,
        keys: np.ndarray | None = None,
        with_cases: bool = True,
    ) -> Chunk:
        per_case = math.prod(self._shape)
        case_of = positions // per_case
        index = np.unravel_index(positions % per_case, self._shape) if self._shape else ()
        parts: dict[str, tuple[list, np.ndarray]] = {}
        for name in self._sections:
            parts[name] = self._section(name, case_of, index, positions)
        if keys is None:  # the first pass (planning): the bounds on a run as a whole
            self.builder.check_runs(parts)
        order = sorted(parts)
        inverse = {name: parts[name][1].tolist() for name in order}

        def per_run(name: str, what: int, rows: list[int]) -> list[Any]:
            """Each of ``rows``' section ``name`` object (``what`` 0) or JSON fragment (1)."""
            picks = [value[what] for value in parts[name][0]]
            of_run = inverse[name]
            return [picks[of_run[r]] for r in rows]

        released = [isinstance(v[0], tl.SimulatedRelease) for v in parts["release"][0]]
        simulated = [released[j] for j in inverse["release"]]
        everything = range(len(positions))
        groups = [(list(everything), all(simulated))] if len(set(simulated)) < 2 else [
            ([r for r in everything if simulated[r]], True),
            ([r for r in everything if not simulated[r]], False),
        ]  # fmt: skip
        build_cases = with_cases or columns  # the columns are made from the cases
        cases: list[Any] = [None] * len(positions) if build_cases else []
        ids: list[Any] = [None] * len(positions)
        for rows, is_simulated in groups:
            used = order if is_simulated else [n for n in order if n not in SIMULATION_ONLY]
            if build_cases:
                common = [per_run(name, 0, rows) for name in ("system", "orbit", "release")]
                if is_simulated:
                    more = [per_run(n, 0, rows) for n in ("initial", "deployment", "integrator")]
                    made = list(map(Case, *common, *more))
                else:
                    made = list(map(Case, *common))
                for r, case in zip(rows, made, strict=True):
                    cases[r] = case
            if keys is None:
                fragments = [per_run(name, 1, rows) for name in used]
                sha256 = hashlib.sha256
                for r, fingerprint, parts_of_run in zip(
                    rows, self._fingerprints(parts, inverse, rows, is_simulated),
                    zip(*fragments, strict=True), strict=True,
                ):  # fmt: skip
                    text = (b'{"model":"' + fingerprint + b'","run":{'
                            + b",".join(parts_of_run) + b"}}")  # fmt: skip
                    ids[r] = sha256(text).hexdigest()[:16]
        if keys is None:
            keys = run_keys(ids)
        else:  # hashed by an earlier pass: the id is the key's 16 hex digits
            ids = [f"{key:016x}" for key in keys.tolist()]
        return Chunk(positions, cases, ids, keys, self._columns(parts, cases) if columns else {})

    def _fingerprints(self, parts, inverse, rows: list[int], simulated: bool) -> list[bytes]:
        """Each of ``rows``' model fingerprint (its engine and scheme type's), as
        :meth:`CaseBuilder.fingerprint` gives it for the run's case."""
        model = self.builder.model_fingerprint
        if not simulated:
            return [model(None, None)] * len(rows)
        engines = [value[0].engine for value in parts["integrator"][0]]
        schemes = [type(value[0]) for value in parts["deployment"][0]]
        if len(set(engines)) == 1 and len(set(schemes)) == 1:  # the usual sweep: one model
            return [model(engines[0], schemes[0])] * len(rows)
        of_engine, of_scheme = inverse["integrator"], inverse["deployment"]
        return [model(engines[of_engine[r]], schemes[of_scheme[r]]) for r in rows]

    def _section(self, name: str, case_of, index, positions) -> tuple[list, np.ndarray]:
        """The distinct values of section ``name`` in the chunk, and each run's one."""
        axes = self._axes_of(name)
        cased = self._cased(name)
        sub_shape = [self._shape[i] for i in axes]
        code = np.zeros(len(positions), dtype=np.int64)
        if axes:
            code = np.ravel_multi_index([index[i] for i in axes], sub_shape)
        if cased:
            code = code + case_of * math.prod(sub_shape)
        distinct, inverse = np.unique(code, return_inverse=True)
        values = []
        for value in distinct.tolist():
            c, rest = divmod(value, math.prod(sub_shape)) if cased else (0, value)
            at = np.unravel_index(rest, sub_shape) if axes else ()
            overrides = []
            if cased and isinstance(self.cases, CaseColumns):
                overrides += self.cases.section_items(c, name)
            elif cased:
                overrides += [
                    (k.partition(".")[2], v)
                    for k, v in self.cases[c].items()
                    if k.partition(".")[0] == name
                ]
            for i, j in zip(axes, at, strict=True):
                overrides.append((self._names[i].partition(".")[2], self.axes[self._names[i]][j]))
            try:
                values.append(self.builder.section(name, self.base.get(name, {}),
                                                   tuple(sorted(overrides))))  # fmt: skip
            except ConfigError as exc:
                where = {self._names[i]: self.axes[self._names[i]][j]
                         for i, j in zip(axes, at, strict=True)}  # fmt: skip
                if cased:
                    where.update({k: v for k, v in self.cases[c].items() if k in self.swept})
                text = ", ".join(f"{k}={v!r}" for k, v in where.items())
                raise ConfigError(
                    f"{exc}" + (f" (in the run with {text})" if text else "")
                ) from None
        return values, inverse.reshape(-1)

    def _columns(self, parts, cases: list[Case]) -> dict[str, list[Any]]:
        """Dotted parameter columns (a section a run does not use: None) and derived ones."""
        columns: dict[str, list[Any]] = {}
        n = len(cases)
        simulated = np.array([c.simulated for c in cases], dtype=bool)
        for name, (values, inverse) in parts.items():
            if name in SIMULATION_ONLY and not simulated.any():
                continue  # a section no run of the chunk uses: no column
            flats = [v[2] for v in values]
            keys = list(dict.fromkeys(k for flat in flats for k in flat))
            for key in keys:
                table = np.empty(len(flats), dtype=object)
                table[:] = [flat.get(key) for flat in flats]
                column = table[inverse]
                if name in SIMULATION_ONLY and not simulated.all():
                    column[~simulated] = None
                columns[key] = column.tolist()
        derived = [self.builder.derived(case) for case in cases]
        for key in ("c_over_n", "effective_rate_mps"):
            columns[key] = [d[key] for d in derived]
        assert all(len(v) == n for v in columns.values())
        return columns


__all__ = ["CHUNK_RUNS", "CaseColumns", "Chunk", "RunTable", "case_keys", "run_key"]
