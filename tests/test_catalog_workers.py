"""The catalog's workers compute on one BLAS thread each: N workers are N threads of work.

OpenBLAS starts a thread per core in every process that loads it; between the small products of a run that thread
spin-waits, and with two workers on two cores it takes CPU from the other worker (scripts/bench_catalog.py measures
the CPU seconds). A worker of the process pool reads its limit from its environment (for libraries it loads later)
and through threadpoolctl (for those already loaded), as Dask's nanny sets its workers' environment; one worker in
this process runs the runs inside a threadpoolctl limit that is lifted afterwards.
"""

from __future__ import annotations

import os

from threadpoolctl import threadpool_info

from fieldkit.catalog.db import _one_thread_in_process
from fieldkit.study.executor import WORKER_THREAD_VARIABLES, InProcessExecutor, make_executor


def _blas_threads(_: int) -> tuple[dict[str, str | None], list[int]]:
    """In a worker: its thread variables, and the threads of every BLAS library loaded once numpy and scipy are."""
    import numpy  # noqa: F401
    import scipy.linalg  # noqa: F401

    return ({name: os.environ.get(name) for name in WORKER_THREAD_VARIABLES},
            [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"])


def test_every_worker_process_computes_on_one_blas_thread():
    with make_executor(2) as ex:
        got = [r for _, r in ex.map_unordered(_blas_threads, [0, 1, 2, 3])]
    for env, threads in got:
        assert env == dict.fromkeys(WORKER_THREAD_VARIABLES, "1")
        assert threads and set(threads) == {1}, threads  # numpy's OpenBLAS and scipy's, both on one thread


def test_one_worker_in_this_process_runs_on_one_blas_thread_and_restores_it():
    _, before = _blas_threads(0)
    with _one_thread_in_process(InProcessExecutor()):
        assert set(_blas_threads(0)[1]) == {1}
    assert _blas_threads(0)[1] == before  # the caller's own setting is back (a thread per core on this machine)
    if os.cpu_count() and os.cpu_count() > 1 and not os.environ.get("OPENBLAS_NUM_THREADS"):
        assert max(before) > 1  # so the limit above is not the library's default
