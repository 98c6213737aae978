"""``fieldkit import`` reads a big file within a bounded memory (issue 20): a window of the file, not the file.

A recording is mostly bulk the analysis never reads (LiDAR, images) around a few
small topics. The readers locate and copy the analysis messages one window of
the memory map at a time and release each window's pages; inflated chunks are
freed once their wanted messages are copied. These tests write a ~100 MB bag of
which the analysis topic is under 1 MB and check the process's peak resident
memory (``VmHWM``, reset through ``/proc/self/clear_refs``) while the topic is
read and decoded, and that the decoded values are the ones written.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from bags import odom_stream, write_mcap, write_ros1

from fieldkit.io.decode.topic import decode_topic
from fieldkit.io.readers._buffers import WINDOW
from fieldkit.io.readers.raw import open_raw
from fieldkit.io.readers.typestores import default_store

MIB = 1 << 20
BLOB_BYTES = 48 << 10
N = 2400  # messages per topic: 2400 x 48 KiB = 112.5 MiB of bulk, 3.5 windows
#: what reading one small topic may add to the peak: one window, the copies, the decoder's arrays, slack
BOUND = WINDOW + 24 * MIB


def _status(key: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1]) * 1024
    raise KeyError(key)


def _reset_peak() -> int:
    """Reset the peak RSS to the current RSS (Linux ``clear_refs`` 5); the current RSS."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        pytest.skip("no /proc/self/clear_refs: the peak resident memory cannot be reset here")
    return _status("VmHWM")


def _streams(encoding: str) -> list:
    store = default_store(encoding)
    rng = np.random.default_rng(20)
    blob = store.types["std_msgs/msg/UInt8MultiArray"]
    layout = store.types["std_msgs/msg/MultiArrayLayout"]([], 0)
    bulk = [(10**18 + i * 10**8 + 50, blob(layout, rng.integers(0, 256, BLOB_BYTES, dtype=np.uint8)))
            for i in range(N)]
    return [odom_stream(store, n=N), ("/lidar/blob", "std_msgs/msg/UInt8MultiArray", bulk)]


@pytest.fixture(scope="module", params=["mcap", "mcap-zstd", "ros1"])
def big_bag(request, tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("big")
    if request.param == "ros1":
        return write_ros1(folder / "big.bag", _streams("ros1"), chunk_threshold=1 << 20)
    compression = "zstd" if request.param == "mcap-zstd" else ""
    return write_mcap(folder / "big.mcap", _streams("cdr"), compression=compression, chunk_size=1 << 20)


def test_reading_one_small_topic_of_a_big_file_keeps_the_file_out_of_memory(big_bag):
    size = big_bag.stat().st_size
    assert size > 3 * WINDOW  # the file is several windows (zstd does not shrink random bytes)
    base = _reset_peak()
    src = open_raw(big_bag)
    raw = src.read(["/vessel/odom"])["/vessel/odom"]
    cols = decode_topic(raw)
    grew = _status("VmHWM") - base
    assert grew < BOUND, f"reading 1 topic of a {size / MIB:.0f} MiB file raised the peak RSS by {grew / MIB:.0f} MiB"
    assert len(raw) == N
    np.testing.assert_array_equal(cols["pose.pose.position.x"], 0.5 * np.arange(N))  # the bytes written, in order
    np.testing.assert_array_equal(raw.log_time_ns, 10**18 + np.arange(N) * 10**8)


def test_the_bulk_topic_read_through_the_windows_is_byte_exact(big_bag):
    """Every copied message is the message in the file: windows, runs and their offsets line up, in order."""
    raw = open_raw(big_bag).read(["/lidar/blob", "/vessel/odom"])
    blobs = raw["/lidar/blob"].payloads
    assert len(blobs) == N and len(raw["/vessel/odom"].payloads) == N
    rng = np.random.default_rng(20)  # the stream the bag was written from: message i is the i-th draw
    for i in range(N):
        want = rng.integers(0, 256, BLOB_BYTES, dtype=np.uint8).tobytes()
        assert bytes(blobs[i])[-BLOB_BYTES:] == want, f"message {i} of /lidar/blob differs from the one written"
