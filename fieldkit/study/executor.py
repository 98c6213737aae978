"""One executor seam for embarrassingly parallel studies: in-process, a local process pool, or Dask.

A study (a sweep, a fleet of replays) is a list of independent work items
(groups of tasks) and one picklable, top-level function that turns an item
into a result. :class:`Executor` runs that function over the items and hands
back ``(index, result)`` pairs *as they finish*, so the caller can store each
result at once: an interrupted study loses only the items still running.

- :class:`InProcessExecutor` (one worker) runs the items one after the other
  in this process: no start-up cost, ordinary tracebacks.
- :class:`ProcessPoolExecutor` runs them in ``N`` local worker processes
  (``spawn``: a worker never inherits a half-initialised casadi or OSQP).
- :class:`DaskExecutor` submits them to a Dask distributed scheduler
  (``tcp://host:port``), or to a ``distributed.LocalCluster`` it starts on
  127.0.0.1 and shuts down again. Only this class imports dask, lazily.

Compiled controller code is cached on disk (:mod:`fieldkit.model.codecache`,
``$FIELDKIT_CACHE_DIR``); local workers inherit the environment, so they share
the caller's cache, and the caller warms it before it submits anything (see
:func:`fieldkit.study.sweep.run_sweep`): no worker compiles what another has
compiled. Workers on other machines use their own cache (one compile per
machine), or a shared one when ``FIELDKIT_CACHE_DIR`` points to a shared disk.
"""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Callable, Iterator, Sequence
from typing import Any, Protocol, TypeVar

from fieldkit.errors import ExecutorError

__all__ = ["Executor", "ExecutorError", "InProcessExecutor", "ProcessPoolExecutor", "DaskExecutor",
           "make_executor", "default_workers", "CONNECT_TIMEOUT_S", "WORKER_THREAD_VARIABLES"]

T = TypeVar("T")
R = TypeVar("R")

#: How long a connection to a Dask scheduler may take before it counts as unreachable [s].
CONNECT_TIMEOUT_S = 5.0
#: How long a LocalCluster may take to start its workers [s].
CLUSTER_START_TIMEOUT_S = 60.0
#: Set to 1 in every worker process of :class:`ProcessPoolExecutor` (as Dask's nanny sets them in its workers).
WORKER_THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


class Executor(Protocol):
    """Runs ``fn`` over work items and yields ``(index, result)`` pairs in the order they finish.

    An executor whose workers are other processes (a process pool, Dask) hands every item over when
    :meth:`map_unordered` is called, so the items of two calls start in the order of the calls; in
    process, each item runs as the iterator reaches it.
    """

    workers: int
    description: str

    def map_unordered(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[tuple[int, R]]: ...

    def close(self) -> None: ...

    def __enter__(self) -> Executor: ...

    def __exit__(self, *exc: object) -> None: ...


def default_workers() -> int:
    """The number of CPUs this process may use (at least 1)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


class _Closing:
    """Context-manager behaviour shared by the executors: ``with`` closes them."""

    def __enter__(self) -> Any:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        pass


class InProcessExecutor(_Closing):
    """Runs every item in this process, in order."""

    workers = 1
    description = "in-process"

    def map_unordered(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[tuple[int, R]]:
        for i, item in enumerate(items):
            yield i, fn(item)


class ProcessPoolExecutor(_Closing):
    """A pool of ``workers`` local processes (``concurrent.futures``, ``spawn`` start method).

    A worker that dies (killed, out of memory) breaks the pool: the items that
    finished before have been yielded; :class:`ExecutorError` says so and the
    caller can rerun the rest. As with any ``spawn`` pool, a script that uses
    it must keep its top-level code under ``if __name__ == "__main__":`` (the
    workers import the script's main module); the ``fieldkit`` command does.
    Closing a pool whose workers are idle (every item handed to it has
    finished) stops them at once: their interpreters' teardown (0.4 s for a
    worker that loaded casadi, matplotlib and rerun) is not waited for.
    """

    def __init__(self, workers: int) -> None:
        if workers < 1:
            raise ExecutorError(f"the number of workers must be at least 1, got {workers}")
        self.workers = int(workers)
        self.description = f"{self.workers} local worker process(es)"
        self._pool: Any = None
        self._lock = threading.Lock()  # one pool, also when two threads submit (:class:`Beside`)
        self._unfinished = 0  # items handed to the pool whose future is not done (under the lock)

    def map_unordered(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[tuple[int, R]]:
        """Hand every item to the pool now; the iterator yields ``(index, result)`` as they finish."""
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor as Pool

        with self._lock:
            if self._pool is None:
                # processes start on demand, up to ``workers``: a short study does not pay for idle ones
                self._pool = Pool(max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"),
                                  initializer=_init_worker)
            pool = self._pool
        with _sigint_blocked():  # workers are spawned by submit: born with Ctrl-C held back, then ignoring it
            pending = {self._submit(pool, fn, item): i for i, item in enumerate(items)}
        return self._finishing(pending, len(items))

    @staticmethod
    def _finishing(pending: dict[Any, int], total: int) -> Iterator[tuple[int, Any]]:
        from concurrent.futures import FIRST_COMPLETED, wait
        from concurrent.futures.process import BrokenProcessPool

        done_count = 0
        try:
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    i = pending.pop(future)
                    yield i, future.result()
                    done_count += 1
        except BrokenProcessPool:
            raise ExecutorError(f"a worker process died (killed or out of memory) after {done_count} of "
                                f"{total} work items had finished") from None
        finally:
            for future in pending:
                future.cancel()

    def _submit(self, pool: Any, fn: Callable[[T], R], item: T) -> Any:
        with self._lock:
            self._unfinished += 1
        future = pool.submit(fn, item)
        future.add_done_callback(self._finished)
        return future

    def _finished(self, _future: Any) -> None:
        with self._lock:
            self._unfinished -= 1

    def __exit__(self, *exc: object) -> None:
        if exc and exc[0] is not None and self._pool is not None:  # interrupted or failed: stop the running items now
            self._stop_workers()
        self.close()

    def _stop_workers(self) -> None:
        for process in list(getattr(self._pool, "_processes", {}).values()):
            process.terminate()

    def close(self) -> None:
        if self._pool is not None:
            with self._lock:
                idle = self._unfinished == 0
            if idle:  # nothing of theirs is pending: no need to wait for their teardown
                self._stop_workers()
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


def _init_worker() -> None:
    """Pool worker initializer: Ctrl-C left to the parent, and one BLAS/OpenMP thread per worker.

    Ctrl-C reaches the whole process group, but only the parent handles it: a
    worker that took SIGINT would print its own ``KeyboardInterrupt``
    traceback; the parent stops the workers itself
    (:meth:`ProcessPoolExecutor.__exit__`).

    ``N`` workers are ``N`` threads of work, as Dask's nanny makes its workers
    (``OMP/MKL/OPENBLAS_NUM_THREADS=1``): OpenBLAS otherwise starts a thread
    per core in every worker, which spin-waits between the small products of a
    study and takes CPU from the other workers. Libraries loaded later read
    the worker's environment; those already loaded are limited through
    threadpoolctl.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    for name in WORKER_THREAD_VARIABLES:
        os.environ[name] = "1"
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1)


class _sigint_blocked:
    """SIGINT held back in this thread while worker processes are spawned (they inherit the mask).

    A Ctrl-C that lands meanwhile is delivered to this process when the block ends, not lost.
    """

    def __enter__(self) -> None:
        self._old = None
        if hasattr(signal, "pthread_sigmask"):
            self._old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})

    def __exit__(self, *exc: object) -> None:
        if self._old is not None and signal.SIGINT not in self._old:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


class DaskExecutor(_Closing):
    """Dask distributed: a running scheduler (``tcp://host:port``) or a LocalCluster (``"local"``).

    ``"local"`` starts ``workers`` single-threaded worker processes and a
    scheduler on 127.0.0.1 (no dashboard) and shuts them down on :meth:`close`.
    A worker lost mid-study has its items rerun on another worker by the
    scheduler; an item that kills workers repeatedly fails with
    :class:`ExecutorError`.
    """

    def __init__(self, address: str, workers: int | None = None,
                 connect_timeout_s: float = CONNECT_TIMEOUT_S) -> None:
        self.address = address
        self._cluster: Any = None
        self._client: Any = None
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise ExecutorError("Dask is not installed: pip install 'dask[distributed]'") from None
        if address == "local":
            n = int(workers or default_workers())
            if n < 1:
                raise ExecutorError(f"the number of workers must be at least 1, got {n}")
            try:
                self._cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                                             dashboard_address=None, silence_logs=40)
                self._client = Client(self._cluster, timeout=connect_timeout_s)
                self._client.wait_for_workers(n, timeout=CLUSTER_START_TIMEOUT_S)
            except (OSError, TimeoutError) as err:
                self.close()
                raise ExecutorError(f"could not start a local Dask cluster of {n} workers: {err}") from None
            self.description = f"Dask LocalCluster, {n} worker process(es) on 127.0.0.1"
        else:
            from fieldkit.study.scheduler_address import check_address

            check_address(address, connect_timeout_s)
            import dask

            try:  # every connection attempt bounded; distributed's own error logs are one line of ours instead
                with dask.config.set({"distributed.comm.timeouts.connect": f"{connect_timeout_s}s"}), _quiet_dask():
                    self._client = Client(address, timeout=connect_timeout_s)
            except (OSError, TimeoutError, ValueError, TypeError) as err:
                raise ExecutorError(f"cannot connect to the Dask scheduler at {address}: "
                                    f"{str(err).splitlines()[0] if str(err) else type(err).__name__}") from None
            self.description = f"Dask scheduler {address}"
        self.workers = max(1, sum(self._client.nthreads().values()))

    def map_unordered(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[tuple[int, R]]:
        """Hand every item to the cluster now; the iterator yields ``(index, result)`` as they finish."""
        return self._finishing(self._client.map(fn, list(items), pure=False))

    @staticmethod
    def _finishing(futures: list[Any]) -> Iterator[tuple[int, Any]]:
        from distributed import as_completed
        from distributed.client import FutureCancelledError
        from distributed.scheduler import KilledWorker

        index = {f.key: i for i, f in enumerate(futures)}
        done_count = 0
        try:
            for future, result in as_completed(futures, with_results=True):
                yield index[future.key], result
                done_count += 1
        except (KilledWorker, FutureCancelledError) as err:
            raise ExecutorError(f"Dask could not finish a work item (its workers died repeatedly) after "
                                f"{done_count} of {len(futures)} had finished: {err}") from None
        finally:
            for future in futures:
                if not future.done():
                    future.cancel()

    def close(self) -> None:
        client = getattr(self, "_client", None)
        if client is not None:
            client.close()
            self._client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None


class _quiet_dask:
    """distributed's loggers silenced while a client connects (a failed attempt logs tracebacks)."""

    _NAMES = ("distributed", "distributed.comm", "distributed.client", "distributed.core", "distributed.protocol")

    def __enter__(self) -> None:
        import logging

        self._levels = {n: logging.getLogger(n).level for n in self._NAMES}
        for n in self._NAMES:
            logging.getLogger(n).setLevel(logging.CRITICAL + 1)

    def __exit__(self, *exc: object) -> None:
        import logging

        for n, level in self._levels.items():
            logging.getLogger(n).setLevel(level)


def make_executor(workers: int | None = None, scheduler: str | None = None) -> Executor:
    """The executor for ``workers`` local processes, or for a Dask ``scheduler`` (an address or ``"local"``).

    ``workers = 1`` without a scheduler runs in this process; ``None`` means
    one worker per CPU.
    """
    if workers is not None and workers < 1:
        raise ExecutorError(f"the number of workers must be at least 1, got {workers}")
    if scheduler:
        return DaskExecutor(scheduler, workers)
    n = default_workers() if workers is None else int(workers)
    return InProcessExecutor() if n == 1 else ProcessPoolExecutor(n)
