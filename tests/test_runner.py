"""Executors kept for a whole command: one pool of real worker processes for every study."""

from __future__ import annotations

import os

import pytest

from pipeline.runner import kept_executors, make_executor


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
