"""Reading ahead only what the page cache lacks: ``prefetch`` skips its requests when a sample is cached.

On a warm page cache the thousands of ``MADV_WILLNEED`` requests for the wanted messages of a large
file read nothing. The real ``mincore`` decides: a file just written is cached, the same file evicted
with ``posix_fadvise(DONTNEED)`` is not, and then every request is made as before. The requests are
counted through a subclass of ``mmap.mmap`` (the real ``madvise`` still runs).
"""

from __future__ import annotations

import mmap
import os
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from fieldkit.io.readers._buffers import CACHED_SAMPLES, cached, prefetch
from fieldkit.io.readers.raw import open_raw

ROOT = Path(__file__).resolve().parents[1]
EXCITATION = ROOT / "recordings" / "excitation_run.mcap"

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="mincore and fadvise as on Linux")


class _Counting(mmap.mmap):
    """A memory map that counts its MADV_WILLNEED requests."""

    calls: list[tuple[int, int]]

    def madvise(self, option: int, start: int = 0, length: int = 0) -> None:  # type: ignore[override]
        if option == mmap.MADV_WILLNEED:
            self.calls.append((start, length))
        super().madvise(option, start, length)


def _evict(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
        os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
    finally:
        os.close(fd)


def _map(path: Path) -> memoryview:
    with path.open("rb") as fh:
        mm = _Counting(fh.fileno(), 0, access=mmap.ACCESS_READ)
    mm.calls = []
    return memoryview(mm)


@pytest.fixture
def big_file(tmp_path: Path) -> Path:
    path = tmp_path / "data.bin"
    path.write_bytes(np.random.default_rng(7).integers(0, 255, 8 << 20, dtype=np.uint8).tobytes())
    path.read_bytes()  # in the page cache
    return path


def test_a_cached_file_gets_no_read_ahead_requests(big_file):
    buf = _map(big_file)
    starts = np.arange(0, 8 << 20, 64 << 10)  # 128 ranges, far enough apart not to be merged
    assert cached(buf, starts)
    prefetch(buf, starts, starts + 4096)
    assert buf.obj.calls == []
    few = starts[:CACHED_SAMPLES]  # few requests are made whatever the cache holds
    prefetch(buf, few, few + 4096)
    assert len(buf.obj.calls) == CACHED_SAMPLES


def test_an_evicted_file_gets_every_request_as_before(big_file):
    _evict(big_file)
    buf = _map(big_file)
    starts = np.arange(0, 8 << 20, 64 << 10)
    if cached(buf, starts[:1]):
        pytest.skip("this file system keeps the pages in memory (posix_fadvise DONTNEED had no effect)")
    assert not cached(buf, starts)
    prefetch(buf, starts, starts + 4096)
    assert buf.obj.calls == [(int(s), 4096) for s in starts]


def test_cached_cannot_tell_for_a_buffer_that_is_not_a_memory_map():
    assert not cached(memoryview(b"x" * 8192), np.array([0]))


def test_an_evicted_recording_reads_the_same_messages_as_a_cached_one(tmp_path):
    path = tmp_path / "run.mcap"
    shutil.copyfile(EXCITATION, path)
    topics = ["/vessel/odom", "/imu/data", "/vessel/thrusters"]
    warm = open_raw(path).read(topics)
    _evict(path)
    cold = open_raw(path).read(topics)
    for t in topics:
        assert len(warm[t].payloads) > 100
        np.testing.assert_array_equal(cold[t].log_time_ns, warm[t].log_time_ns)
        assert [bytes(p) for p in cold[t].payloads] == [bytes(p) for p in warm[t].payloads]
