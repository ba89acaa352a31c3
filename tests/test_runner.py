"""Executors kept for a whole command: one pool of real worker processes for every study; and
the cycle collector's settings while a sweep runs."""

from __future__ import annotations

import gc
import os
import threading
import weakref

import pytest

from pipeline.runner import (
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
