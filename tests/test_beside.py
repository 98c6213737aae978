"""Work handed to an executor while this process goes on (fieldkit.study.beside), and the calibration that uses it."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

from fieldkit.errors import ConfigError
from fieldkit.study.beside import Beside, runs_elsewhere
from fieldkit.study.executor import InProcessExecutor, ProcessPoolExecutor
from fieldkit.study.sweep import parse_seeds

#: Longest a worker waits for the caller's sign (never reached when the work really runs beside) [s].
_PATIENCE_S = 120.0


def _waits_for(path: str) -> tuple[int, bool]:
    """Runs in the worker: waits (bounded) until the caller has written ``path``; its process id and whether it saw it."""
    deadline = time.monotonic() + _PATIENCE_S
    while time.monotonic() < deadline:
        if Path(path).exists():
            return os.getpid(), True
        time.sleep(0.01)
    return os.getpid(), False


def test_the_work_runs_in_another_process_while_the_caller_goes_on(tmp_path):
    """The worker waits for a file that the caller writes only after Beside returned: it sees it, so the caller
    was free meanwhile (no timing: a Beside that ran the work before returning would wait out its patience)."""
    sign = tmp_path / "sign"
    with ProcessPoolExecutor(1) as pool:
        assert runs_elsewhere(pool)
        beside = Beside(pool, _waits_for, [str(sign)])
        sign.write_text("go")  # the caller's own work, done while the worker waits
        [(pid, saw)] = beside.result()
    assert saw and pid != os.getpid()


def test_in_process_nothing_runs_until_the_result_is_asked_for(tmp_path):
    calls: list[int] = []

    def work(x: int) -> int:
        calls.append(x)
        return x * x

    for executor in (None, InProcessExecutor()):
        calls.clear()
        assert not runs_elsewhere(executor)
        beside = Beside(executor, work, [3, 1, 2])
        assert calls == []  # the same order as one process always had: the caller's work first
        assert beside.result() == [9, 1, 4] and calls == [3, 1, 2]


def test_results_keep_the_order_of_the_items_and_errors_reach_the_caller():
    with ProcessPoolExecutor(2) as pool:
        assert Beside(pool, parse_seeds, ["3", "0,7", "2"]).result() == [(0, 1, 2), (0, 7), (0, 1)]
        failing = Beside(pool, parse_seeds, ["2", "two"])
        with pytest.raises(ConfigError, match="must be a count K"):
            failing.result()


def test_a_calibration_on_a_helper_process_equals_the_one_in_process():
    """workers=2: the twins' true runs in the helper beside the replay of the trial, their replays split between
    the helper and this process; every twin's error, the band and the verdict are those of one process."""
    from fieldkit.io import open_recording
    from fieldkit.replay import replay

    rec = open_recording(Path(__file__).resolve().parents[1] / "recordings" / "paper_run").window(0.0, 12.0)
    here = replay(rec, ["mpc-cbf"], calibrate=3, seed=5)
    with ProcessPoolExecutor(1) as helper:
        beside = replay(rec, ["mpc-cbf"], calibrate=3, seed=5, executor=helper)
    a, b = here.info["calibration"], beside.info["calibration"]
    assert a == b and a["twins"] == 3
    assert beside.differences == here.differences


def _leaves_a_mark_at_exit(path: str) -> int:
    """Runs in the worker: registers an exit handler that would write ``path`` in the worker's teardown."""
    import atexit

    atexit.register(lambda: Path(path).write_text("teardown"))
    return os.getpid()


def _started_then_waits(paths: tuple[str, str]) -> tuple[int, bool]:
    Path(paths[0]).write_text("started")
    return _waits_for(paths[1])


def _wait_for_file(path: Path) -> None:
    deadline = time.monotonic() + _PATIENCE_S
    while not path.exists():
        assert time.monotonic() < deadline, f"{path} never appeared"
        time.sleep(0.01)


def test_closing_an_idle_pool_stops_its_workers_without_their_teardown(tmp_path):
    mark = tmp_path / "mark"
    pool = ProcessPoolExecutor(1)
    [(_, pid)] = list(pool.map_unordered(_leaves_a_mark_at_exit, [str(mark)]))
    pool.close()
    assert not Path(f"/proc/{pid}").exists() or "zombie" in Path(f"/proc/{pid}/status").read_text()
    assert not mark.exists()  # stopped, not torn down: its exit handler never ran


def test_closing_a_pool_with_an_unfinished_item_waits_for_it(tmp_path):
    started, sign = tmp_path / "started", tmp_path / "sign"
    pool = ProcessPoolExecutor(1)
    beside = Beside(pool, _started_then_waits, [(str(started), str(sign))])
    _wait_for_file(started)  # the item runs in the worker
    import threading

    closing = threading.Thread(target=pool.close)
    closing.start()
    sign.write_text("go")
    closing.join()
    [(pid, saw)] = beside.result()  # finished, not killed by the close
    assert saw and pid != os.getpid()
