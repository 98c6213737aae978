"""Work handed to an executor while this process goes on (:class:`Beside`), for work that has two lanes.

A twin calibration's true runs need only the trial's reconstructed water, not its replay: with an
executor whose workers are other processes, they run there while this process replays the trial
(:func:`fieldkit.replay.counterfactual.replay_closed_loop`), and the twins' replays are split between
the workers and this process. On one core, or in process, the same work runs here, one piece after the
other, with the same results.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

from fieldkit.study.executor import InProcessExecutor

__all__ = ["runs_elsewhere", "Beside"]

T = TypeVar("T")
R = TypeVar("R")


def runs_elsewhere(executor: Any) -> bool:
    """Whether ``executor`` runs its items outside this process (a process pool, Dask), so that this process
    is free to work meanwhile."""
    return executor is not None and not isinstance(executor, InProcessExecutor)


class Beside:
    """``fn`` over ``items`` started on ``executor`` while the caller goes on; :meth:`result` waits for it.

    On an executor that :func:`runs_elsewhere`, the items are handed to it at once (the work of two
    Besides starts in the order they were made) and a thread of this process waits for them (the work is
    done in its workers, so this process can do other work meanwhile); otherwise (``None``, in
    process) nothing runs until :meth:`result`, which runs the items here, one after the other. Either way
    :meth:`result` gives the results in the order of ``items`` and raises what the work raised.
    """

    def __init__(self, executor: Any, fn: Callable[[T], R], items: Sequence[T]) -> None:
        self._fn, self._items = fn, list(items)
        self._results: dict[int, Any] = {}
        self._error: BaseException | None = None
        self._thread: threading.Thread | None = None
        if runs_elsewhere(executor):
            # handed over here, so that the work of two Besides starts in the order they were made
            finishing = executor.map_unordered(fn, self._items)
            self._thread = threading.Thread(target=self._collect, args=(finishing,), name="fieldkit-beside",
                                            daemon=True)
            self._thread.start()

    def _collect(self, finishing: Any) -> None:
        try:
            for i, value in finishing:
                self._results[i] = value
        except BaseException as err:  # handed to the caller by result()
            self._error = err

    def result(self) -> list[Any]:
        """The results in the order of the items (run here now when nothing was started elsewhere)."""
        if self._thread is None:
            return [self._fn(item) for item in self._items]
        self._thread.join()
        if self._error is not None:
            raise self._error
        return [self._results[i] for i in range(len(self._items))]
