"""The analysis messages of mapped chunks are read with ``preadv``, and give what the memory map gives (issue 20).

:mod:`fieldkit.io.readers.windows` reads the wanted records of each window of the file with one
``preadv`` per run of nearby records, first :data:`~fieldkit.io.readers.windows.HEAD_AHEAD` bytes of
each, then again whole for the longer ones. These tests write real MCAP files (mcap) and ROS1 bags
(rosbags) whose wanted topics hold messages shorter and much longer than that read-ahead, between
large messages of a topic nobody reads, and check that the bytes, times and findings are those of
the memory-map path, also on a damaged file, and that the read-ahead path really ran.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from bags import float32_array, odom_stream, write_mcap, write_ros1

import fieldkit.io.readers._common as _common
import fieldkit.io.readers.windows as windows
from fieldkit.io.readers.mcapfile import _McapChunks
from fieldkit.io.readers.raw import open_raw
from fieldkit.io.readers.ros1file import _Ros1Chunks
from fieldkit.io.readers.typestores import default_store

N = 300
WANTED = ["/vessel/odom", "/vessel/thrusters"]


def _streams(encoding: str) -> list:
    store = default_store(encoding)
    rng = np.random.default_rng(7)
    blob = store.types["std_msgs/msg/UInt8MultiArray"]
    layout = store.types["std_msgs/msg/MultiArrayLayout"]([], 0)
    bulk = [(10**18 + i * 10**8 + 50, blob(layout, rng.integers(0, 256, 20_000, dtype=np.uint8))) for i in range(N)]
    # thrust vectors of 1 to 3000 floats: records from 40 bytes to 12 kB, most longer than the read-ahead
    sizes = rng.integers(1, 3000, N)
    thrust = [(10**18 + i * 10**8 + 20, float32_array(store, np.arange(sizes[i], dtype=np.float32) + i))
              for i in range(N)]
    return [odom_stream(store, n=N), ("/vessel/thrusters", "std_msgs/msg/Float32MultiArray", thrust),
            ("/lidar/blob", "std_msgs/msg/UInt8MultiArray", bulk)]


@pytest.fixture(scope="module", params=["mcap", "ros1"])
def recording(request, tmp_path_factory) -> tuple[Path, type]:
    folder = tmp_path_factory.mktemp("pread")
    if request.param == "ros1":
        return write_ros1(folder / "run.bag", _streams("ros1"), chunk_threshold=256 << 10), _Ros1Chunks
    return write_mcap(folder / "run.mcap", _streams("cdr"), compression="", chunk_size=256 << 10), _McapChunks


def _read(path: Path) -> dict[str, tuple[np.ndarray, list[bytes], list]]:
    got = open_raw(path).read(WANTED)
    return {t: (r.log_time_ns, [bytes(p) for p in r.payloads], list(r.findings)) for t, r in got.items()}


def _counted(monkeypatch) -> list[tuple[int, int]]:
    """Patch in a counter of the pread path's reads: (ranges, bytes) of each call."""
    calls: list[tuple[int, int]] = []
    real = windows.read_ranges

    def read_ranges(fd, lo, hi):
        calls.append((len(lo), int((hi - lo).sum())))
        return real(fd, lo, hi)

    monkeypatch.setattr(windows, "read_ranges", read_ranges)
    return calls


def _never(*_args, **_kwargs):
    raise AssertionError("a record was read from the memory map, not with the read-ahead")


def test_read_ahead_gives_the_bytes_of_the_memory_map(recording, monkeypatch):
    path, fmt = recording
    calls = _counted(monkeypatch)
    with monkeypatch.context() as only_pread:  # every record, short or long, comes from the read-ahead path
        only_pread.setattr(windows, "release", _never)  # the map path releases each window it read
        only_pread.setattr(_common, "locate_one", _never)
        pread = _read(path)
    assert calls, "the pread path did not run"
    # only the wanted records are read, each with at most the read-ahead past its end (none of the 20 kB blobs)
    wanted = sum(len(b) for topic in WANTED for b in pread[topic][1])
    ranges, read = sum(c[0] for c in calls), sum(c[1] for c in calls)
    assert wanted < read < wanted + 2 * N * 128 + ranges * windows.HEAD_AHEAD, (wanted, read, ranges)
    monkeypatch.setattr(fmt, "record_length", None)  # the format without it: the memory map only
    calls.clear()
    mapped = _read(path)
    assert not calls
    for topic in WANTED:
        t_p, b_p, f_p = pread[topic]
        t_m, b_m, f_m = mapped[topic]
        assert len(b_p) == N and not f_p
        np.testing.assert_array_equal(t_p, t_m)
        assert b_p == b_m, f"{topic}: the read-ahead path's bytes differ from the memory map's"
    lengths = np.array([len(b) for b in pread["/vessel/thrusters"][1]])
    assert lengths.max() > 8 * windows.HEAD_AHEAD and lengths.min() < windows.HEAD_AHEAD // 4


def test_a_damaged_record_gives_the_same_finding_and_keeps_the_same_messages(recording, monkeypatch, tmp_path):
    path, fmt = recording
    data = bytearray(path.read_bytes())
    odom = open_raw(path).read(["/vessel/odom"])["/vessel/odom"]
    victim = bytes(odom.payloads[N // 2])
    at = data.find(victim)
    assert at > 0 and data.find(victim, at + 1) < 0
    if fmt is _McapChunks:
        data[at - 31] = 0x00  # the opcode of its MCAP message record
    else:
        data[at - 4:at] = (10**6).to_bytes(4, "little")  # its ROS1 data length: past the chunk
    bad = tmp_path / path.name
    bad.write_bytes(bytes(data))
    pread = _read(bad)
    monkeypatch.setattr(fmt, "record_length", None)
    mapped = _read(bad)
    assert pread["/vessel/odom"][2], "the damage went unreported"
    for topic in WANTED:
        np.testing.assert_array_equal(pread[topic][0], mapped[topic][0])
        assert pread[topic][1] == mapped[topic][1]
        assert pread[topic][2] == mapped[topic][2]
    assert 0 < len(pread["/vessel/odom"][1]) < N  # the damaged chunk skipped, the others kept


def test_read_ranges_reads_the_ranges_in_order_and_refuses_a_short_read(tmp_path):
    import os

    path = tmp_path / "bytes"
    path.write_bytes(bytes(range(256)) * 16)
    fd = os.open(path, os.O_RDONLY)
    try:
        data, pos = windows.read_ranges(fd, np.array([10, 300, 4000]), np.array([20, 310, 4096]))
        assert pos.tolist() == [0, 10, 20]
        assert data.tobytes() == (bytes(range(10, 20)) + bytes(range(44, 54)) + bytes(range(160, 256)))
        assert windows.read_ranges(fd, np.array([4000]), np.array([4200])) is None  # past the end of the file
        assert windows.read_ranges(fd, np.array([-5]), np.array([3])) is None
    finally:
        os.close(fd)


def test_a_channel_of_one_message_length_is_one_matrix_the_decoder_takes_without_a_copy(recording):
    path, _fmt = recording
    odom = open_raw(path).read(["/vessel/odom"])["/vessel/odom"]
    length = len(odom.payloads[0])
    rows = odom.payloads.rows(np.arange(N), length)
    assert not rows.flags.writeable and not rows.flags.owndata  # a view of the channel's matrix, read-only
    assert [r.tobytes() for r in rows] == [bytes(p) for p in odom.payloads]
    again = odom.payloads.rows(np.arange(N)[::-1], length)  # any other selection is a copy
    assert again.flags.writeable and again[0].tobytes() == rows[-1].tobytes()


@pytest.mark.parametrize("fmt_name", ["mcap", "ros1"])
def test_a_length_that_changes_after_some_windows_keeps_every_message(fmt_name, tmp_path, monkeypatch):
    store = default_store("ros1" if fmt_name == "ros1" else "cdr")
    frames = ["map"] * (N // 2) + ["a_much_longer_frame_id"] * (N - N // 2)  # the length changes halfway
    odom = odom_stream(store, n=N)
    from bags import odometry

    odom = (odom[0], odom[1], [(t, odometry(store, t + 7, 0.5 * i, frames[i])) for i, (t, _m) in enumerate(odom[2])])
    streams = [odom, _streams("ros1" if fmt_name == "ros1" else "cdr")[2]]
    if fmt_name == "ros1":
        path = write_ros1(tmp_path / "run.bag", streams, chunk_threshold=256 << 10)
    else:
        path = write_mcap(tmp_path / "run.mcap", streams, compression="", chunk_size=256 << 10)
    monkeypatch.setattr(windows, "WINDOW", 512 << 10)  # many windows, the first ones all of one length
    raw = open_raw(path).read(["/vessel/odom"])["/vessel/odom"]
    lengths = raw.payloads.lengths
    assert len(set(lengths[: N // 2].tolist())) == 1 and len(set(lengths.tolist())) == 2
    got = [bytes(p) for p in raw.payloads]
    monkeypatch.setattr(_McapChunks if fmt_name == "mcap" else _Ros1Chunks, "record_length", None)
    assert got == [bytes(p) for p in open_raw(path).read(["/vessel/odom"])["/vessel/odom"].payloads]
    from fieldkit.io.decode.topic import decode_topic

    cols = decode_topic(raw)
    assert cols["header.frame_id"].tolist() == frames
    np.testing.assert_array_equal(cols["pose.pose.position.x"], 0.5 * np.arange(N))
