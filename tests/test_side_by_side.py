"""The import's files written two at a time (fieldkit.io.export.side_by_side, on fieldkit.atomic.fsops.run_jobs): every job once, errors and
interrupts raised in the caller, nothing still writing when it returns."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from fieldkit.io.export import side_by_side
from fieldkit.recording.table import Columns, write_parquet


def test_every_job_runs_once_on_two_threads(tmp_path):
    """Parquet files written side by side are the files written one after the other."""
    rng = np.random.default_rng(7)
    tables = [Columns(np.arange(n) * 0.1, {"x": rng.normal(size=n), "k": np.arange(n)}) for n in (5000, 300, 20, 1)]
    for i, t in enumerate(tables):
        write_parquet(t, tmp_path / f"serial{i}.parquet")
    threads: set[str] = set()
    gate = threading.Barrier(2, timeout=60)  # both threads hold a job at once: not a timing assumption

    def job(i: int) -> None:
        threads.add(threading.current_thread().name)
        if i < 2:
            gate.wait()
        write_parquet(tables[i], tmp_path / f"both{i}.parquet")

    side_by_side([lambda i=i: job(i) for i in range(len(tables))])
    assert len(threads) == 2
    for i in range(len(tables)):
        assert (tmp_path / f"both{i}.parquet").read_bytes() == (tmp_path / f"serial{i}.parquet").read_bytes()


def test_first_error_is_raised_after_the_helper_is_done():
    """A failing job stops new ones; its error is raised only once the job still running on the other
    thread has ended (nothing writes into the folder after the caller's cleanup)."""
    started: list[int] = []
    running = [0]
    release = threading.Event()
    lock = threading.Lock()

    def job(i: int) -> None:
        with lock:
            started.append(i)
            running[0] += 1
        try:
            if i == 0:  # the long job: still running when job 1 fails
                assert release.wait(60)
            elif i == 1:
                release.set()
                raise ValueError("job 1 failed")
        finally:
            with lock:
                running[0] -= 1

    with pytest.raises(ValueError, match="job 1 failed"):
        side_by_side([lambda i=i: job(i) for i in range(8)])
    assert running[0] == 0 and not [t for t in threading.enumerate() if t.name == "fieldkit-write"]
    assert {0, 1} <= set(started) and len(started) <= 3  # at most the job taken as job 1 failed


def test_interrupt_wins_over_a_job_error():
    """A Ctrl-C that lands in a job of the calling thread is raised, not the other thread's error."""
    main = threading.main_thread()
    main_in, helper_failing = threading.Event(), threading.Event()

    def job(i: int) -> None:
        if threading.current_thread() is main:
            main_in.set()
            assert helper_failing.wait(60)
            raise KeyboardInterrupt
        assert main_in.wait(60)  # both threads hold a job
        helper_failing.set()
        raise OSError("disk full")

    with pytest.raises(KeyboardInterrupt):
        side_by_side([lambda i=i: job(i) for i in range(2)])


def test_one_job_runs_here():
    names: list[str] = []
    side_by_side([lambda: names.append(threading.current_thread().name)])
    assert names == [threading.current_thread().name]
