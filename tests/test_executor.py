"""The executor seam: in-process, local process pool, Dask; errors a user can act on."""

from __future__ import annotations

import math
import socket

import pytest

from fieldkit.errors import ConfigError, FieldkitError
from fieldkit.study.executor import DaskExecutor, ExecutorError, InProcessExecutor, ProcessPoolExecutor, make_executor
from fieldkit.study.sweep import parse_seeds


def test_make_executor_picks_the_seam():
    assert isinstance(make_executor(1), InProcessExecutor)
    with make_executor(2) as ex:
        assert isinstance(ex, ProcessPoolExecutor) and ex.workers == 2
    with pytest.raises(ExecutorError, match="at least 1"):
        make_executor(0)
    assert issubclass(ExecutorError, FieldkitError)


def test_pool_yields_every_result_once_with_its_index():
    values = [1.0, 4.0, 9.0, 16.0, 25.0]
    with ProcessPoolExecutor(2) as ex:
        got = dict(ex.map_unordered(math.sqrt, values))
    assert got == {0: 1.0, 1: 2.0, 2: 3.0, 3: 4.0, 4: 5.0}
    assert dict(InProcessExecutor().map_unordered(math.sqrt, values)) == got


def test_a_fieldkit_error_in_a_worker_reaches_the_caller_unchanged():
    with ProcessPoolExecutor(2) as ex:
        with pytest.raises(ConfigError, match="must be a count K"):
            list(ex.map_unordered(parse_seeds, ["2", "two"]))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_unreachable_scheduler_fails_fast_with_one_clear_message():
    """Nothing listens: the refused connection is the answer (no wait for a timeout, whatever the load)."""
    address = f"tcp://127.0.0.1:{_free_port()}"
    with pytest.raises(ExecutorError, match=r"cannot reach the Dask scheduler at tcp://127\.0\.0\.1:\d+") as err:
        DaskExecutor(address, connect_timeout_s=600.0)
    assert "refused" in str(err.value).lower() and "\n" not in str(err.value)


@pytest.mark.parametrize("address, words", [("127.0.0.1:8786", "tcp://HOST:PORT"), ("http://host:80", "tcp://"),
                                            ("tcp://host", "no valid port"), ("tcp://host:99999", "no valid port")])
def test_malformed_scheduler_addresses_are_rejected_before_connecting(address, words):
    with pytest.raises(ExecutorError, match=words):
        DaskExecutor(address)
