"""Progress of a sweep: an ETA that is not thrown off by start-up, and a bar on every terminal."""

import io
import logging
import os
import select

import pytest

from pipeline.execution.runner import Progress


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_the_first_eta_is_not_thrown_off_by_start_up(caplog):
    """10 s of start-up (workers, compilation), then 10 runs a second: the ETA is the time
    really left as soon as it is shown, where counting from the start made it 4 times too
    long (the first ETA of a 52 s sweep read 305 s)."""
    caplog.set_level(logging.INFO, logger="pipeline")
    clock = Clock()
    stream = io.StringIO()  # not a terminal: log lines
    progress = Progress(100, "sweep", every_s=0.0, min_span_s=2.0, clock=clock, stream=stream)
    clock.t = 10.0
    progress.update(10)
    assert progress.eta_s() is None  # one point: no rate yet
    shown = []
    for second in range(1, 10):
        clock.t = 10.0 + second
        progress.update(10)
        shown.append((clock.t, progress.done, progress.eta_s()))
    t, done, eta = next(item for item in shown if item[2] is not None)
    assert t == 12.0  # after min_span_s of results
    true_left = 19.0 - t  # the last batch arrives at 19 s
    assert eta == pytest.approx(true_left, rel=1e-9)
    from_start = (100 - done) * t / done  # the old estimate, start-up included
    assert from_start == pytest.approx(4 * true_left)
    assert "sweep: 100/100 runs done, 0 failed" in caplog.text
    assert "ETA estimating" in caplog.text and "ETA 7 s" in caplog.text


def test_the_total_grows_when_more_runs_are_found_to_do(caplog):
    """A journaled run whose trajectory files are missing is found as its chunk is made: the
    total grows (never shrinks), and the last line counts what was really done."""
    caplog.set_level(logging.INFO, logger="pipeline")
    progress = Progress(2, "sweep", every_s=1e9, stream=io.StringIO())
    progress.update(1)
    progress.grow(3)
    progress.grow(1)  # a smaller count: kept at 3
    progress.update(2)
    assert progress.total == 3
    assert "sweep: 3/3 runs done, 0 failed" in caplog.text
    assert "2/2" not in caplog.text


def test_failures_are_counted():
    progress = Progress(3, "sweep", stream=io.StringIO())
    progress.update(2, failed=1)
    assert (progress.done, progress.failed) == (2, 1)


def test_a_terminal_that_reports_no_width_still_shows_the_bar():
    master, slave = os.openpty()  # a new pseudo-terminal reports 0 columns and 0 rows
    try:
        assert os.get_terminal_size(slave).columns == 0
        with os.fdopen(os.dup(slave), "w") as stream:
            progress = Progress(4, "fig5", stream=stream)
            progress.update(2)
            progress.close()
            stream.flush()
        output = b""
        while select.select([master], [], [], 1.0)[0]:
            chunk = os.read(master, 65536)
            if not chunk:
                break
            output += chunk
    finally:
        os.close(master)
        os.close(slave)
    text = output.decode(errors="replace")
    assert "fig5:" in text and "2/4" in text and "0 failed" in text
