"""The Taylor engines' tension: each integrator step's Taylor coefficients recorded as the
engine takes it (:class:`TaylorPieces`), and the tension's extremes and slack margin of every
run evaluated on those steps, chunk by chunk, so that a run's memory does not grow with it.

Engine machinery, beside the engines that use it (``heyoka``, ``heyoka_batch``): the tension's
formula and the search for its extremes are :mod:`tetherlift.tension`'s, shared with the
reference engine, which evaluates them on SciPy's dense output instead.
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np

from ..deployment import NUMPY_OPS, LengthLaw
from ..params import InitialOrbit, TetherSystem
from ..tension import (
    NUMPY_TENSION,
    POINTS_PER_STEP,
    RunTension,
    TensionAlongTether,
    TensionFormula,
    _counted,
    _extremes,
    _horner,
    _least_located,
    _signed,
    _starts,
    margin_ratio,
    reduced_mass_kg,
)

#: The states the tension depends on: R, theta', alpha, alpha', gamma, gamma' (not R', theta).
_TENSION_ROWS = np.array([0, 3, 4, 5, 6, 7])


#: Blocks of steps no longer in use, by shape, kept for the next record: fresh memory costs
#: its page faults on first touch, most of what recording a step costs. Scratch memory,
#: not results: a block is written before it is read.
_SPARE_BLOCKS: dict[tuple[int, ...], list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}
#: At most this many per shape (2 MB each with heyoka's order 15).
MAX_SPARE_BLOCKS = 8


def _give_back(shape: tuple[int, ...], tc, pieces, times) -> None:
    spare = _SPARE_BLOCKS.setdefault(shape, [])
    for block in zip(tc, pieces, times, strict=True):
        if len(spare) < MAX_SPARE_BLOCKS:
            spare.append(block)


class _StepBuffer:
    """Steps of one order and lane count: each step's Taylor coefficients, copied whole in
    heyoka's own layout into blocks of ``records_per_block`` steps of every lane (``(records,
    8, order + 1, lanes)``: one plain copy per step inside the integration loop, nothing moved
    as the record grows; the two rows the tension does not need are dropped when evaluated).
    Step ``b`` of lane ``j`` is entry ``b * lanes + j``."""

    #: Lane-steps per block (2 MB with heyoka's order 15), evaluated together: their partial
    #: sums stay in the cache. A block holds ``LANE_STEPS // lanes`` records (at most 256).
    LANE_STEPS = 2048

    def __init__(
        self, terms: int, lanes: int, before_growing: Callable[[], None] | None = None
    ) -> None:
        self.terms, self.lanes, self.size = terms, lanes, 0
        self.records_per_block = max(self.LANE_STEPS // max(lanes, 8), 1)
        #: Called when every block is full, before a new one is made (it may compact this
        #: buffer: :meth:`TaylorPieces._before_growing`). Held weakly: a buffer must not keep
        #: its owner alive (a cycle waits for the collector, and its blocks with it).
        self._before_growing = None if before_growing is None else weakref.WeakMethod(
            before_growing
        )  # fmt: skip
        self._tc: list[np.ndarray] = []  # (records, 8, terms, lanes) each
        self._pieces: list[np.ndarray] = []  # (records, lanes)
        self._times: list[np.ndarray] = []  # (records, 2, lanes): steps' starts, lengths
        self._records = 0
        self._shape = (self.records_per_block, terms, lanes)
        weakref.finalize(self, _give_back, self._shape, self._tc, self._pieces, self._times)

    def append(self, piece, start, h, tc) -> None:
        """One step of every lane: ``pieces, starts, lengths`` (lanes,), ``tc`` (8, order + 1,
        lanes), all copied. Called after every integrator step: kept cheap."""
        times = self._record(piece, tc)
        times[0] = start
        times[1] = h

    def append_live(self, piece, end, h, tc) -> None:
        """:meth:`append` of a step given by its ``end`` (its start is ``end - h``), from an
        integrator's own arrays, read as they are now."""
        times = self._record(piece, tc)
        np.subtract(end, h, out=times[0])
        times[1] = h

    def _record(self, piece, tc) -> np.ndarray:
        """A new record with ``piece`` and ``tc`` copied in; its (start, length) row, to fill."""
        if self._records == len(self._tc) * self.records_per_block:  # every block full
            hook = None if self._before_growing is None else self._before_growing()
            if hook is not None:
                hook()
            if self._records == len(self._tc) * self.records_per_block:
                self._new_block()
        block, i = divmod(self._records, self.records_per_block)
        self._tc[block][i] = tc
        self._pieces[block][i] = piece
        self._records += 1
        self.size += self.lanes
        return self._times[block][i]

    def _new_block(self) -> None:
        try:
            tc, pieces, times = _SPARE_BLOCKS.get(self._shape, []).pop()
        except IndexError:
            tc = np.empty((self.records_per_block, 8, self.terms, self.lanes))
            pieces = np.empty((self.records_per_block, self.lanes), dtype=np.int64)
            times = np.empty((self.records_per_block, 2, self.lanes))
        self._tc.append(tc)
        self._pieces.append(pieces)
        self._times.append(times)

    @property
    def nbytes(self) -> int:
        """The memory its blocks hold, bytes."""
        per_record = (8 * self.terms + 3) * self.lanes * 8
        return len(self._tc) * self.records_per_block * per_record

    def keep_only(self, flat: np.ndarray) -> None:
        """Keep the steps ``flat`` (recording order, ascending) and drop every other, packed
        ``lanes`` to a record in their order (a step's lane is where it is kept, nothing
        more): the memory of the dropped steps is given back."""
        flat = np.asarray(flat, dtype=np.int64)
        record, lane = np.divmod(flat, self.lanes)
        block, row = np.divmod(record, self.records_per_block)
        tc = np.empty((flat.size, 8, self.terms))
        piece, start, h = (np.empty(flat.size, dtype=t) for t in (np.int64, float, float))
        for b in np.unique(block).tolist():
            mine = np.flatnonzero(block == b)
            r, j = row[mine], lane[mine]
            tc[mine] = self._tc[b][r, :, :, j]
            piece[mine] = self._pieces[b][r, j]
            start[mine], h[mine] = self._times[b][r, 0, j], self._times[b][r, 1, j]
        old = (list(self._tc), list(self._pieces), list(self._times))
        for parts in (self._tc, self._pieces, self._times):
            parts.clear()  # in place: the finalizer gives back what these lists hold
        _give_back(self._shape, *old)
        lanes, per_block = self.lanes, self.records_per_block * self.lanes
        self._records = -(-flat.size // lanes)
        self.size = self._records * lanes
        for first in range(0, flat.size, per_block):
            self._new_block()
            part = slice(first, min(first + per_block, flat.size))
            n = part.stop - part.start
            records = -(-n // lanes)
            padded = records * lanes
            block_tc, block_pieces, block_times = self._tc[-1], self._pieces[-1], self._times[-1]
            entries = np.zeros((padded, 8, self.terms))
            entries[:n] = tc[part]
            block_tc[:records] = entries.reshape(records, lanes, 8, self.terms).transpose(
                0, 2, 3, 1
            )
            column = np.full(padded, -1, dtype=np.int64)  # padding: no step
            column[:n] = piece[part]
            block_pieces[:records] = column.reshape(records, lanes)
            for which, values in ((0, start), (1, h)):
                column = np.zeros(padded)
                column[:n] = values[part]
                block_times[:records, which] = column.reshape(records, lanes)

    def _column(self, parts: list[np.ndarray]) -> np.ndarray:
        if not parts:
            return np.zeros(0)
        whole = np.concatenate(parts)[: self._records]
        return whole.ravel()

    @property
    def piece(self) -> np.ndarray:
        """Each step's piece (negative: not recorded), in recording order."""
        return self._column(self._pieces).astype(np.int64, copy=False)

    @property
    def start(self) -> np.ndarray:
        return self._column([t[:, 0] for t in self._times])

    @property
    def h(self) -> np.ndarray:
        return self._column([t[:, 1] for t in self._times])

    def coefficients(self, flat: np.ndarray) -> np.ndarray:
        """``(order + 1, 6, M)``: the coefficients of steps ``flat`` (recording order)."""
        record, lane = np.divmod(flat, self.lanes)
        block, row = np.divmod(record, self.records_per_block)
        out = np.empty((flat.size, 8, self.terms))
        for b in np.unique(block):
            mine = np.flatnonzero(block == b)
            out[mine] = self._tc[b][row[mine], :, :, lane[mine]]
        return out[:, _TENSION_ROWS].transpose(2, 1, 0)

    def evaluate_all(self, dt: np.ndarray) -> np.ndarray:
        """States ``(6, points, size)`` at ``dt`` (points, size) into every step recorded."""
        steps, lanes = self._records, self.lanes
        out = np.empty((len(_TENSION_ROWS), dt.shape[0], steps, lanes))
        dt = dt.reshape(dt.shape[0], steps, 1, lanes)
        for b, block in enumerate(self._tc):
            lo = b * self.records_per_block
            hi = min(lo + self.records_per_block, steps)
            tc = block[: hi - lo]
            for p in range(dt.shape[0]):
                x = dt[p, lo:hi]
                if not x.any():  # at the step's start: the state itself
                    out[:, p, lo:hi] = tc[:, _TENSION_ROWS, 0, :].transpose(1, 0, 2)
                    continue
                acc = tc[:, :, -1, :].copy()
                for k in range(self.terms - 2, -1, -1):
                    acc *= x
                    acc += tc[:, :, k, :]
                out[:, p, lo:hi] = acc[:, _TENSION_ROWS].transpose(1, 0, 2)
        return out.reshape(len(_TENSION_ROWS), dt.shape[0], steps * lanes)


class TaylorPieces:
    """Many runs' Taylor integrations, step by step, for their tension in one evaluation.

    A *piece* is a stretch of one run on which the length follows one formula (a deployment
    segment, the wait at full length); each run's pieces are added in time order (the runs
    of a batch may interleave). Each step keeps its start, length and normalised Taylor
    coefficients (heyoka's ``tc``: the state at ``start + dt`` is ``sum_k tc[:, k] dt^k``),
    a batch integrator's lanes all in one record, so the dense output of a whole task of
    runs is a few arrays and :meth:`tension` evaluates it at once, by the rule of
    :func:`run_tension`. Memory is bounded whatever the runs: a run is evaluated on chunks of
    :data:`STEPS_PER_CHUNK` of its steps, and past :data:`MAX_RECORDED_BYTES` the complete
    chunks are evaluated early and their steps dropped (the results do not depend on when).
    """

    def __init__(self, formula: TensionFormula = NUMPY_TENSION) -> None:
        self.formula = formula  #: how the tension is evaluated at many points
        self._runs: list[tuple[TetherSystem, InitialOrbit]] = []
        self._margin_from_s: list[float] = []  # each run's :func:`margin_from_s`
        self._pieces: list[list] = []  # [run, law or None, parameters, end]
        self._buffers: dict[tuple[int, int], _StepBuffer] = {}  # by (coefficients, lanes)
        self._stepped: set[int] = set()  # runs with a step recorded (scalar records only)
        # Chunks of a run evaluated early (:meth:`_before_growing`) and their steps dropped:
        self._consumed: dict[int, int] = {}  # run -> its steps dropped
        self._chunks_done: dict[int, int] = {}  # run -> its chunks evaluated
        #: run -> (least, greatest, margin, its tau) so far
        self._partial: dict[int, tuple[float, float, float, float]] = {}
        self._check_at = MAX_RECORDED_BYTES  # the memory at which to look again

    def add_run(self, system: TetherSystem, orbit: InitialOrbit, margin_from_s: float = 0.0) -> int:
        """A new run (its number): its masses, its orbit and the instant its slack margin
        counts from (s from its start, :func:`margin_from_s`)."""
        self._runs.append((system, orbit))
        self._margin_from_s.append(float(margin_from_s))
        return len(self._runs) - 1

    def add_piece(self, run: int, law: LengthLaw | None, parameters: Sequence[float]) -> int:
        """A new piece of ``run`` (``law=None``: held at full length); its number."""
        self._pieces.append([run, law, tuple(float(p) for p in parameters), math.nan])
        return len(self._pieces) - 1

    def _buffer(self, tc: np.ndarray) -> _StepBuffer:
        shape = tc.shape[-2:]  # (order + 1, lanes)
        if shape not in self._buffers:
            self._buffers[shape] = _StepBuffer(*shape, before_growing=self._before_growing)
        return self._buffers[shape]

    def _before_growing(self) -> None:
        """A buffer is full: past :data:`MAX_RECORDED_BYTES`, evaluate every chunk of every
        run that is complete (:func:`_chunks`) and keep only the steps still needed, so the
        memory does not grow with the runs' length. Which chunks a run has depends on its
        steps alone, not on when this happens: the results are the same."""
        held = sum(b.nbytes for b in self._buffers.values())
        if held < self._check_at:
            return
        _fold(self)
        held = sum(b.nbytes for b in self._buffers.values())
        self._check_at = max(MAX_RECORDED_BYTES, int(1.25 * held))

    def add_step(self, piece: int, start: float, h: float, tc: np.ndarray) -> None:
        """One step of one run: ``tc`` (8, order + 1), copied."""
        if h > 0.0:
            tc = np.asarray(tc, dtype=float)[:, :, None]
            self._buffer(tc).append((piece,), np.array([start]), np.array([h]), tc)
            self._stepped.add(self._pieces[piece][0])

    def add_steps(self, pieces: np.ndarray, start: np.ndarray, h: np.ndarray, tc) -> None:
        """One step of every lane of a batch integrator: ``tc`` (8, order + 1, lanes) and the
        lanes' ``pieces``, ``start`` and ``h``, all copied; a lane whose piece is negative, or
        whose step is empty, is not recorded."""
        self._buffer(tc).append(pieces, start, h, tc)

    def step_recorder(
        self, pieces: np.ndarray, end: np.ndarray, h: np.ndarray, tc: np.ndarray
    ) -> Callable[..., bool]:
        """A callback for a batch integrator's steps: each call records one step of every lane,
        as :meth:`add_steps` would (start ``end - h``), reading the lanes' ``pieces``, the
        step's ``end`` and length ``h`` and its coefficients ``tc`` as they are at the call.
        Given the integrator's own arrays (views it updates in place after each step), a step
        costs a few copies and no lookups: it runs after every step. Returns True (go on)."""
        append = self._buffer(tc).append_live

        def record(*_) -> bool:
            append(pieces, end, h, tc)
            return True

        return record

    def add_point(self, run: int, law, parameters, tau: float, y: np.ndarray) -> None:
        """A run that took no step (released at its first instant): its state at ``tau``
        (a "step" of length 0 with one coefficient)."""
        piece = self.add_piece(run, law, parameters)
        y = np.asarray(y, dtype=float)[:, None, None]
        self._buffer(y).append((piece,), np.array([tau]), np.array([0.0]), y)
        self.end_piece(piece, tau)

    def has_steps(self, run: int) -> bool:
        """Whether a step of ``run`` was recorded by :meth:`add_step`."""
        return run in self._stepped

    def end_piece(self, piece: int, end: float) -> None:
        """The piece ends at ``end`` (the last step's end, or the release inside it)."""
        self._pieces[piece][3] = end

    def tension(self, points_per_step: int = POINTS_PER_STEP) -> list[RunTension]:
        """Every run's :class:`RunTension`, in run order (the rule of :func:`run_tension`, on
        each chunk of :data:`STEPS_PER_CHUNK` steps of a run: one, unless it is long)."""
        return _taylor_tension(self, points_per_step)


class _Steps(NamedTuple):
    """A :class:`TaylorPieces`' steps, sorted by run, piece and time; each is step ``flat``
    of buffer ``group``."""

    piece: np.ndarray  # (S,)
    start: np.ndarray  # (S,)
    h: np.ndarray  # (S,)
    group: np.ndarray  # (S,): which buffer
    flat: np.ndarray  # (S,): the step's place in its buffer
    buffers: list[_StepBuffer]

    def at(self, dt: np.ndarray, which: np.ndarray | None = None) -> np.ndarray:
        """States (6, points, S) at ``dt`` (points, S) into every step, or (6, points, M)
        into the steps ``which`` (a few: their coefficients gathered)."""
        if which is not None:
            return _horner(self.coefficients(which), dt)
        which = np.arange(self.piece.size)
        out = np.empty((len(_TENSION_ROWS), dt.shape[0], which.size))
        for g, buffer in enumerate(self.buffers):
            mine = np.flatnonzero(self.group[which] == g)
            flat = self.flat[which[mine]]
            if mine.size == which.size and flat.size > buffer.size // 2:
                # Most steps: evaluate all in place (no gather), then put them in order.
                grid = np.zeros((dt.shape[0], buffer.size))
                grid[:, flat] = dt
                states = buffer.evaluate_all(grid)
                for row in range(states.shape[0]):
                    np.take(states[row], flat, axis=1, out=out[row])
            else:
                out[:, :, mine] = _horner(buffer.coefficients(flat), dt[:, mine])
        return out

    def coefficients(self, which: np.ndarray) -> np.ndarray:
        """``(order + 1, 6, M)``: the coefficients of the steps ``which``, of the highest order
        recorded (a lower order padded with zeros, which leave Horner's sums exact)."""
        terms = max(buffer.terms for buffer in self.buffers)
        out = np.zeros((terms, len(_TENSION_ROWS), which.size))
        for g, buffer in enumerate(self.buffers):
            mine = np.flatnonzero(self.group[which] == g)
            if mine.size:
                out[: buffer.terms, :, mine] = buffer.coefficients(self.flat[which[mine]])
        return out


def _steps_of(table: TaylorPieces, run_of_piece: np.ndarray) -> _Steps:
    """All steps recorded, sorted."""
    buffers = list(table._buffers.values())
    piece, start, h = (np.concatenate([getattr(b, name) for b in buffers])
                       for name in ("piece", "start", "h"))  # fmt: skip
    group = np.concatenate([np.full(b.size, g) for g, b in enumerate(buffers)])
    flat = np.concatenate([np.arange(b.size) for b in buffers])
    point = np.concatenate([np.full(b.size, b.terms == 1) for b in buffers])
    # A step, or a point (a run released at its first instant: h = 0, one coefficient).
    kept = np.flatnonzero((piece >= 0) & ((h > 0.0) | point))
    # By run, then piece (a run's pieces are numbered in time order), then time: a piece's
    # steps are recorded in time order, so a stable sort on (run, piece) is enough (a fifth of
    # the cost of sorting on time as well, checked here; otherwise sorted on all three).
    owner = piece[kept]
    kept = kept[np.argsort(run_of_piece[owner] * len(run_of_piece) + owner, kind="stable")]
    same_piece = piece[kept[1:]] == piece[kept[:-1]]
    if np.any(same_piece & (start[kept[1:]] < start[kept[:-1]])):
        kept = kept[np.lexsort((start[kept], piece[kept], run_of_piece[piece[kept]]))]
    return _Steps(piece[kept], start[kept], h[kept], group[kept], flat[kept], buffers)


#: A run's tension is evaluated on chunks of this many of its steps (the first chunk its first
#: steps, each next one from the last step of the one before), and its extremes are the
#: chunks' extremes: a run of fewer steps (every run of the paper's studies) is one chunk, as
#: it always was; a longer one is evaluated chunk by chunk as it goes, its steps dropped,
#: so that its memory does not grow with it.
STEPS_PER_CHUNK = 1024
#: The recorded steps of a :class:`TaylorPieces` may take this much memory (bytes) before the
#: complete chunks are evaluated and their steps dropped (a step of one lane: about 1 kB).
MAX_RECORDED_BYTES = 64 << 20


class _Chunks(NamedTuple):
    """The steps of some chunks, in order: run, chunk, time (``steps`` a selection of a
    :class:`_Steps`, a step at a chunk's start repeated from the chunk before)."""

    steps: _Steps
    of_chunk: np.ndarray  # (S,): the chunk of each step, numbered 0.. in order
    run: np.ndarray  # (G,): the run of each chunk
    chunk: np.ndarray  # (G,): its number in its run
    end: np.ndarray  # (S,): the end of each step's piece in its chunk (inf: goes on after)


def _per_run(table: TaylorPieces, counts: dict[int, int]) -> np.ndarray:
    """``counts`` (run -> a count, 0 where absent) as an array over the table's runs: looked
    up for every step at once by indexing, not one dictionary lookup a step."""
    out = np.zeros(len(table._runs), dtype=np.int64)
    if counts:
        out[np.fromiter(counts, dtype=np.int64)] = np.fromiter(counts.values(), dtype=np.int64)
    return out


def _numbers(table: TaylorPieces, run: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each held step's number in its run (counting the steps dropped before), and its run's
    count of steps so far (``run``: the steps' runs, sorted)."""
    starts = _starts(run)
    counts = np.diff(np.r_[starts, run.size])
    consumed = _per_run(table, table._consumed)[run[starts]]
    index = np.arange(run.size) - np.repeat(starts, counts) + np.repeat(consumed, counts)
    return index, np.repeat(consumed + counts, counts)


def _chunks(
    table: TaylorPieces, steps: _Steps, run_of_piece: np.ndarray, complete: bool
) -> _Chunks:
    """The chunks of the steps held (``steps``: sorted by :func:`_steps_of`): every chunk not
    evaluated yet, or only those ``complete`` (a step after them recorded: the ends of their
    pieces inside them are known)."""
    size = STEPS_PER_CHUNK
    run = run_of_piece[steps.piece]
    index, total = _numbers(table, run)
    repeated = np.flatnonzero(((index + 1) % size == 0) & (index + 1 < total))
    pick = np.r_[np.arange(run.size), repeated]
    chunk = np.r_[index // size, (index[repeated] + 1) // size]
    done = _per_run(table, table._chunks_done)[run[pick]]
    keep = chunk >= done
    if complete:
        keep &= total[pick] >= (chunk + 1) * size + 1
    pick, chunk = pick[keep], chunk[keep]
    order = np.lexsort((pick, chunk, run[pick]))
    pick, chunk = pick[order], chunk[order]
    first = np.r_[True, (run[pick][1:] != run[pick][:-1]) | (chunk[1:] != chunk[:-1])]
    first = first[: pick.size]  # none when nothing is picked
    # Each piece's last step held (its number in its run): the piece's end is in the chunk
    # that holds that step; in the chunks before, the piece goes on.
    last = np.full(len(table._pieces), -1, dtype=np.int64)
    np.maximum.at(last, steps.piece, index)
    ends = np.array([p[3] for p in table._pieces], dtype=float)
    piece = steps.piece[pick]
    end = np.where(last[piece] < (chunk + 1) * size, ends[piece], math.inf)
    chosen = _Steps(*(getattr(steps, f)[pick] for f in ("piece", "start", "h", "group", "flat")),
                    steps.buffers)  # fmt: skip
    return _Chunks(chosen, np.cumsum(first) - 1, run[pick][first], chunk[first], end)


def _taylor_tension(table: TaylorPieces, k: int) -> list[RunTension]:
    count = len(table._runs)
    least, greatest = np.full(count, math.nan), np.full(count, math.nan)
    at_end = np.full(count, math.nan)
    margin, margin_tau = np.full(count, math.nan), np.full(count, math.nan)
    for run, (low, high, m, m_tau) in table._partial.items():
        least[run], greatest[run], margin[run], margin_tau[run] = low, high, m, m_tau
    n = np.array([o.mean_motion_rad_s for _, o in table._runs])
    if any(b.size for b in table._buffers.values()):
        constants = _RunConstants(table)
        steps = _steps_of(table, constants.run_of_piece)
        if steps.piece.size:
            chunks = _chunks(table, steps, constants.run_of_piece, complete=False)
            low, high, end, m, m_tau = _evaluate(constants, chunks, k)
            np.fmin.at(least, chunks.run, low)
            np.fmax.at(greatest, chunks.run, high)
            _keep_least(margin, margin_tau, chunks.run, m, m_tau)
            last = np.r_[chunks.run[1:] != chunks.run[:-1], True]  # a run's last chunk
            at_end[chunks.run[last]] = end[last]
    # As Python floats once for all runs (IEEE division, the same bits as one run at a time).
    columns = (least, greatest, at_end, margin, margin_tau / n)
    return [RunTension(*row) for row in zip(*(c.tolist() for c in columns), strict=True)]


def _keep_least(value: np.ndarray, at: np.ndarray, run, new, new_at) -> None:
    """``value[r], at[r]`` become ``new, new_at`` of each entry of run ``r`` below them (or
    where they are NaN): the least margin over a run's chunks, with where it is."""
    for r, v, a in zip(np.asarray(run).tolist(), np.asarray(new).tolist(),
                       np.asarray(new_at).tolist(), strict=True):  # fmt: skip
        if math.isfinite(v) and not (value[r] <= v):
            value[r], at[r] = v, a


def _fold(table: TaylorPieces) -> None:
    """Evaluate every complete chunk not evaluated yet, keep its run's extremes, and drop the
    steps no chunk needs any more (a run keeps the last step of its last chunk evaluated: the
    next chunk starts there); every buffer is compacted to the steps it still needs."""
    constants = _RunConstants(table)
    steps = _steps_of(table, constants.run_of_piece)
    run = constants.run_of_piece[steps.piece]
    index, _ = _numbers(table, run)
    if steps.piece.size:
        chunks = _chunks(table, steps, constants.run_of_piece, complete=True)
        if chunks.run.size:
            low, high, _, margin, margin_tau = _evaluate(constants, chunks, POINTS_PER_STEP)
            for r, chunk, a, b, m, m_tau in zip(
                chunks.run.tolist(), chunks.chunk.tolist(), low.tolist(), high.tolist(),
                margin.tolist(), margin_tau.tolist(), strict=True,
            ):  # fmt: skip
                was = table._partial.get(r, (math.nan, math.nan, math.nan, math.nan))
                least = (m, m_tau) if math.isfinite(m) and not (was[2] <= m) else was[2:]
                table._partial[r] = (float(np.fmin(was[0], a)), float(np.fmax(was[1], b)),
                                     *least)  # fmt: skip
                table._chunks_done[r] = max(table._chunks_done.get(r, 0), chunk + 1)
                table._consumed[r] = table._chunks_done[r] * STEPS_PER_CHUNK - 1
    kept_from = _per_run(table, table._consumed)[run]
    needed = index >= kept_from
    for g, buffer in enumerate(steps.buffers):
        buffer.keep_only(np.sort(steps.flat[needed & (steps.group == g)]))


def _evaluate(constants: _RunConstants, chunks: _Chunks, k: int):
    """Each chunk's least and greatest tension, the deployer's at its last sample, and its
    least slack margin and where (tau), (G,) arrays each: :func:`run_tension`'s rule on the
    chunk's steps."""
    steps, group, end = chunks.steps, chunks.of_chunk, chunks.end
    count = chunks.run.size
    # Samples: k per step inside its piece, and each piece's end (in its last step).
    dt = steps.h[:, None] * (np.arange(k) / k)
    with np.errstate(invalid="ignore"):
        valid = steps.start[:, None] + dt < end[:, None]
    boundary = (steps.piece[1:] != steps.piece[:-1]) | (group[1:] != group[:-1])
    last = np.flatnonzero(np.r_[boundary, True])
    last = last[np.isfinite(end[last])]
    inner = steps.at(np.ascontiguousarray(dt.T))  # (6, k, S)
    ends = steps.at((end[last] - steps.start[last])[None], last)  # (6, 1, L)
    # Every sample in time order: a step's k points, then (the last step) the piece's end.
    slots = np.zeros((steps.piece.size, k + 1), dtype=bool)
    slots[:, :k] = valid
    slots[last, k] = True
    states = np.empty((len(_TENSION_ROWS), steps.piece.size, k + 1))
    states[:, :, :k] = inner.transpose(0, 2, 1)
    states[:, last, k] = ends[:, 0, :]
    # (6, N), row by row (a mask across the last two axes would give the rows strided, and
    # every later use of a row would gather it again).
    states = np.take(states.reshape(len(_TENSION_ROWS), -1), np.flatnonzero(slots), axis=1)
    times = np.empty((steps.piece.size, k + 1))
    times[:, :k] = steps.start[:, None] + dt
    times[last, k] = end[last]
    tau = times[slots]
    step = np.repeat(np.arange(steps.piece.size), k + 1)[slots.ravel()]
    piece = steps.piece[step]
    owner = group[step]  # the chunk of each sample
    # A chunk's pieces, each its own stretch: no refinement window leaves one.
    stretch = owner * len(constants.run_of_piece) + piece
    kinematics = constants.kinematics(tau, piece)
    sampled = constants.formula.at_states(*states, *kinematics)

    # A point near sample i lies in its step, or the previous or next step (samples are a
    # fraction of a step apart, and the windows never leave the piece). The three steps'
    # coefficients are gathered once for all the refinement's stages (one gathering for each
    # set of chosen samples: the tension's extremes, the margin's).
    def near_tension(near: dict, grid, chosen, step):
        if "steps" not in near:
            s = step[chosen]
            three = np.stack([np.maximum(s - 1, 0), s, np.minimum(s + 1, steps.piece.size - 1)])
            near["steps"], near["coefficients"] = three, steps.coefficients(three.ravel())
        three, column = near["steps"], np.arange(chosen.size)[:, None]
        s = three[1][:, None]
        which = np.where(
            grid < steps.start[s], 0, np.where(grid > steps.start[s] + steps.h[s], 2, 1)
        )
        at = three[which, column].ravel()
        dt = grid.ravel() - steps.start[at]
        index = (which * chosen.size + column).ravel()  # into the gathered coefficients
        owners = np.repeat(steps.piece[step[chosen]], grid.shape[1])
        return constants.in_steps(near["coefficients"], index, dt, grid.ravel(), owners), owners

    near_extremes: dict[str, np.ndarray] = {}

    def evaluate(grid, chosen, sign):
        local, _ = near_tension(near_extremes, grid, chosen, step)
        return _signed(local, np.repeat(sign, grid.shape[1])).reshape(grid.shape)

    least, greatest = _extremes(tau, stretch, owner, sampled, evaluate, count)
    at_end = np.full(count, math.nan)
    ends_of = np.r_[owner[1:] != owner[:-1], True]
    at_end[owner[ends_of]] = sampled.deployer_N[ends_of]

    # The slack margin: the same samples, and each run's cut-off instant in the step that
    # holds it (unless a sample is there), in time order.
    run_of_piece, from_tau = constants.run_of_piece, constants.margin_from_tau

    def ratio_of(tension: TensionAlongTether, length, grid, pieces) -> np.ndarray:
        run = run_of_piece[pieces]
        ratio = margin_ratio(tension.least_N, length, constants.n[run], constants.m_r[run])
        return _counted(ratio, grid, from_tau[run])

    ratio = ratio_of(sampled, kinematics[0], tau, piece)
    cut = from_tau[run_of_piece[steps.piece]]  # (S,)
    same_next = (steps.piece[1:] == steps.piece[:-1]) & (group[1:] == group[:-1])
    following = np.where(np.r_[same_next, False], np.r_[steps.start[1:], math.inf],
                         np.where(np.isfinite(end), end, steps.start + steps.h))  # fmt: skip
    with np.errstate(invalid="ignore"):
        holds = (steps.start <= cut) & (cut < following)
        holds &= ~np.any((times[:, :k] == cut[:, None]) & valid, axis=1)
    cuts = np.flatnonzero(holds)
    step_m, tau_m, owner_m, stretch_m = step, tau, owner, stretch
    if cuts.size:
        at_cut = steps.at((cut[cuts] - steps.start[cuts])[None], cuts)[:, 0, :]  # (6, C)
        local = constants.tension(at_cut, cut[cuts], steps.piece[cuts])
        value = ratio_of(local, constants.kinematics(cut[cuts], steps.piece[cuts])[0],
                         cut[cuts], steps.piece[cuts])  # fmt: skip
        first = np.r_[0, np.cumsum(slots.sum(axis=1))[:-1]]  # each step's first sample
        where = first[cuts] + np.sum((times[cuts, :k] < cut[cuts, None]) & valid[cuts], axis=1)
        step_m = np.insert(step, where, cuts)
        tau_m, ratio = np.insert(tau, where, cut[cuts]), np.insert(ratio, where, value)
        owner_m = group[step_m]
        stretch_m = owner_m * len(run_of_piece) + steps.piece[step_m]

    near_margins: dict[str, np.ndarray] = {}

    def evaluate_margin(grid, chosen):
        local, owners = near_tension(near_margins, grid, chosen, step_m)
        length = constants.kinematics(grid.ravel(), owners)[0]
        return -ratio_of(local, length, grid.ravel(), owners).reshape(grid.shape)

    margin, margin_tau = _least_located(tau_m, stretch_m, owner_m, ratio, evaluate_margin, count)
    return least, greatest, at_end, margin, margin_tau


class _RunConstants:
    """Per-run and per-piece numbers of a :class:`TaylorPieces`, as arrays to index."""

    def __init__(self, table: TaylorPieces) -> None:
        self.formula = table.formula
        systems = [s for s, _ in table._runs]
        self.n = np.array([o.mean_motion_rad_s for _, o in table._runs])
        self.m = np.array([s.total_mass_kg for s in systems])
        self.rho = np.array([s.tether_mass_kg / s.max_length_m for s in systems])
        self.m2 = np.array([s.payload_mass_kg for s in systems])
        self.lmax = np.array([s.max_length_m for s in systems])
        self.m_r = np.array([reduced_mass_kg(s) for s in systems])
        self.margin_from_tau = self.n * np.array(table._margin_from_s)
        pieces = table._pieces
        self.run_of_piece = np.array([p[0] for p in pieces])
        self.laws: list[LengthLaw] = []  # the distinct laws; a piece's index, -1: held fixed
        index: dict[int, int] = {}
        for p in pieces:
            if p[1] is not None and id(p[1]) not in index:
                index[id(p[1])] = len(self.laws)
                self.laws.append(p[1])
        self.law_of_piece = np.array([-1 if p[1] is None else index[id(p[1])] for p in pieces])
        width = max((len(p[2]) for p in pieces), default=0)
        #: One contiguous row per parameter, a column per piece (NaN past a law's count): a
        #: law reads each parameter as an array, gathered from its row.
        self.parameter_rows = np.full((max(width, 1), len(pieces)), math.nan)
        for i, p in enumerate(pieces):
            self.parameter_rows[: len(p[2]), i] = p[2]

    def kinematics(self, tau: np.ndarray, piece: np.ndarray) -> tuple[np.ndarray, ...]:
        """``length, speed, accel, m, rho, m2, n`` (:class:`TensionFormula`) at times ``tau``
        (units of 1/n) inside ``piece`` (N,)."""
        run = self.run_of_piece[piece]
        n = self.n[run]
        t_s = tau / n
        length, speed, accel = self.lmax[run], np.zeros(tau.size), np.zeros(tau.size)
        law_of = self.law_of_piece[piece]
        for key, law in enumerate(self.laws):
            idx = np.flatnonzero(law_of == key)
            if idx.size == 0:
                continue
            owners = piece[idx]
            p = tuple(row[owners] for row in self.parameter_rows[: law.n_parameters])
            length[idx] = law.length(t_s[idx], p, NUMPY_OPS)
            speed[idx] = law.speed(t_s[idx], p, NUMPY_OPS)
            accel[idx] = law.acceleration(t_s[idx], p)
        return length, speed, accel, self.m[run], self.rho[run], self.m2[run], n

    def tension(self, states: np.ndarray, tau: np.ndarray, piece: np.ndarray):
        """The tension at ``states`` (the rows of ``_TENSION_ROWS``, (6, N)), at times ``tau``
        (units of 1/n) inside ``piece`` (N,)."""
        return self.formula.at_states(*states, *self.kinematics(tau, piece))

    def in_steps(self, tc: np.ndarray, which: np.ndarray, dt, tau, piece):
        """The tension at ``dt`` (N,) into the steps ``which`` (N,) of coefficients ``tc``
        (order + 1, 6, steps), at times ``tau`` inside ``piece``."""
        return self.formula.in_steps(tc, which, dt, *self.kinematics(tau, piece))
