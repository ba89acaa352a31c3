"""Executors kept for a whole command: one pool of real worker processes for every study; and
the cycle collector's settings while a sweep runs."""

from __future__ import annotations

import functools
import gc
import os
import signal
import threading
import time
import weakref
from dataclasses import dataclass

import pytest

from pipeline.execution.runner import (
    YOUNG_COLLECTION_THRESHOLD,
    fewer_collections,
    kept_executors,
    make_executor,
)


def worker_pid(_batch: object) -> int:
    return os.getpid()


def pids(executor, batches: int = 8) -> set[int]:
    return set(executor.map_unordered(worker_pid, range(batches)))


def alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


pytestmark = pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="needs /proc (Linux)")


def test_studies_of_one_command_share_one_pool_which_ends_with_it():
    with kept_executors():
        first = make_executor("process", 2)
        seen = pids(first)
        first.close()  # a study done with it
        second = make_executor("process", 2)
        assert second is first and pids(second) <= seen  # the same workers, no new one
        other = make_executor("process", 1)  # other settings: another pool
        assert other is not first and not pids(other) & seen
    assert not any(alive(pid) for pid in seen)  # gone with the command


def test_a_terminated_executor_is_not_handed_out_again():
    with kept_executors():
        first = make_executor("process", 2)
        seen = pids(first)
        first.terminate()  # an interrupted study
        assert not any(alive(pid) for pid in seen)
        second = make_executor("process", 2)
        assert second is not first and not pids(second) & seen


def test_a_command_that_fails_stops_its_workers():
    with pytest.raises(RuntimeError), kept_executors():
        seen = pids(make_executor("process", 2))
        raise RuntimeError("a bug")
    assert not any(alive(pid) for pid in seen)


def test_outside_a_command_every_study_has_its_own():
    first, second = make_executor("process", 1), make_executor("process", 1)
    try:
        assert first is not second
    finally:
        first.close()
        second.close()


class Node:
    """A reference cycle's member (only the cycle collector frees it)."""

    def __init__(self) -> None:
        self.me = self


def test_fewer_collections_freezes_what_exists_and_restores_everything():
    before = gc.get_threshold(), gc.get_freeze_count()
    old = Node()
    with fewer_collections():
        assert gc.get_threshold()[0] == max(YOUNG_COLLECTION_THRESHOLD, before[0][0])
        assert gc.get_freeze_count() > before[1]  # what existed on entry
        with fewer_collections():  # nested (a serial sweep's batch inside its command)
            pass
        assert gc.get_threshold()[0] == max(YOUNG_COLLECTION_THRESHOLD, before[0][0])
        assert gc.get_freeze_count() > before[1]  # the inner exit restored nothing yet
        # Garbage made inside is still collected: a cycle dropped here is freed by a collection.
        new = weakref.ref(Node())
        gc.collect()
        assert new() is None
        # Frozen garbage waits: a cycle that existed on entry is kept until the exit.
        frozen = weakref.ref(old)
        del old
        gc.collect()
        assert frozen() is not None
    assert (gc.get_threshold(), gc.get_freeze_count()) == before
    gc.collect()
    assert frozen() is None  # collected once thawed


def test_fewer_collections_in_threads_restores_once_the_last_one_leaves():
    before = gc.get_threshold(), gc.get_freeze_count()
    inside, leave = threading.Barrier(3), threading.Event()

    def batch() -> None:
        with fewer_collections():
            inside.wait()
            leave.wait()

    first, second = threading.Thread(target=batch), threading.Thread(target=batch)
    first.start()
    second.start()
    inside.wait()
    with fewer_collections():  # this thread too: in, and out while the others are in
        pass
    assert gc.get_threshold()[0] == max(YOUNG_COLLECTION_THRESHOLD, before[0][0])
    leave.set()
    for thread in (first, second):
        thread.join()
    assert (gc.get_threshold(), gc.get_freeze_count()) == before


# --- a worker process that stops ------------------------------------------------------------


@dataclass(frozen=True)
class Nap:
    """A batch of one run that takes ``seconds``, with the budget a study's task carries."""

    index: int
    seconds: float = 0.05
    max_run_s: float = 1.0

    def __len__(self) -> int:
        return 1


def nap(stops: str, always: bool, batch: Nap) -> tuple[int, int]:
    """``(index, pid)`` after a nap; but batch 5 stops its worker process (SIGSTOP, by
    itself, holding the batch), the first time only or ``always``, noting the pid in the
    directory ``stops`` first."""
    if batch.index == 5 and (always or not os.listdir(stops)):
        open(os.path.join(stops, str(os.getpid())), "w").close()
        os.kill(os.getpid(), signal.SIGSTOP)
    time.sleep(batch.seconds)
    return batch.index, os.getpid()


@pytest.mark.parametrize("always", [False, True])
def test_a_stopped_worker_process_does_not_stall_the_pool(tmp_path, caplog, monkeypatch, always):
    """A worker process of the pool stops (SIGSTOP) holding a batch: the pool must not wait for
    it for good. Once no batch has finished for the largest budget in flight (a run's, and one
    more), the pool is killed (the stopped worker with it) and started again, the
    batches in flight resubmitted: every result comes back once. A batch that stops its
    worker every time is given up after the third try, as its hook says (each new pool given
    less time to start here than by default)."""
    monkeypatch.setattr("pipeline.execution.runner.STARTUP_S", 10.0)
    stops = tmp_path / "stopped"
    stops.mkdir()
    fn = functools.partial(nap, str(stops), always)
    fn.given_up = lambda batch, reason: (batch.index, reason)
    executor = make_executor("process", 2)
    results: list = []

    def sweep() -> None:
        results.extend(executor.map_unordered(fn, [Nap(i) for i in range(12)]))

    sweeping = threading.Thread(target=sweep, daemon=True)
    try:
        sweeping.start()
        sweeping.join(timeout=240)
        assert not sweeping.is_alive(), "the pool is waiting for its stopped worker"
    finally:
        for pid in (int(p.name) for p in stops.iterdir()):  # let go what this test stopped
            if alive(pid):
                os.kill(pid, signal.SIGCONT)
        sweeping.join(timeout=30)
        executor.close()
    assert sorted(index for index, _ in results) == list(range(12))
    stopped = [int(p.name) for p in stops.iterdir()]
    assert len(stopped) == (3 if always else 1)
    assert not any(alive(pid) for pid in stopped)  # killed with their pool, not left behind
    assert "a worker process stopped or hung; restarting the pool" in caplog.text
    given = [value for index, value in results if index == 5]
    if always:
        assert given == ["the pool stalled (a worker process stopped or hung) 3 times with it in "
                         "flight"]  # fmt: skip
    else:
        assert given[0] not in stopped  # done by a worker of the new pool
