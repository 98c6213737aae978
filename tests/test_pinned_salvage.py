"""Salvage findings pinned to the byte: what a user reads after a recorder died.

The record boundaries are found here by a few lines that follow the file
format specifications (MCAP: opcode u8 + length u64 + body; ROS1: header
length u32 + header + data length u32 + data), never by fieldkit; message
times and chunk contents come from the mcap library and rosbags (helpers of
``tests/test_salvage.py``). Each finding is checked word for word, with the
byte offsets, the counts and the time span it reports.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

from fieldkit.io.decode.topic import decode_topic
from fieldkit.io.readers.raw import open_raw
from fieldkit.io.readers.typestores import default_store
from tests.bags import write_mcap, write_ros1
from tests.test_salvage import T0, _expected, _mcap_chunks, _ros1_chunks, _streams

MCAP_MAGIC = 8


def _mcap_records(data: bytes) -> list[tuple[int, int, int]]:
    """(opcode, start, end) of every top-level MCAP record (stops at the first incomplete one)."""
    out, pos = [], MCAP_MAGIC
    while pos + 9 <= len(data):
        op, length = data[pos], struct.unpack_from("<Q", data, pos + 1)[0]
        end = pos + 9 + length
        if end > len(data):
            break
        out.append((op, pos, end))
        pos = end
    return out


def _span(times) -> str:
    lo, hi = min(times), max(times)
    return f", log time {lo}..{hi} ns ({(hi - lo) / 1e9:.3f} s)"


@pytest.fixture(scope="module")
def loose_mcap(tmp_path_factory) -> Path:
    """An unchunked MCAP (messages as top-level records) with a summary: 60 odometry + 60 thrust messages."""
    path = tmp_path_factory.mktemp("loose") / "loose.mcap"
    return write_mcap(path, _streams(default_store("cdr"), n=60), compression="", chunked=False)


def test_unchunked_mcap_cut_in_the_data_section(loose_mcap, tmp_path):
    data = loose_mcap.read_bytes()
    records = _mcap_records(data)
    messages = [(s, e) for op, s, e in records if op == 0x05]
    assert len(messages) == 120
    cut = (messages[70][0] + messages[70][1]) // 2  # inside the 71st message record
    path = tmp_path / "cut.mcap"
    path.write_bytes(data[:cut])
    last_end = messages[69][1]
    times = [struct.unpack_from("<Q", data, s + 9 + 2 + 4)[0] for s, _ in messages[:70]]  # channel u16, seq u32
    src = open_raw(path)
    [trunc] = [f for f in src.findings if f.kind == "truncated"]
    assert trunc.severity == "warning"
    assert trunc.detail == (f"cut.mcap: file ends at byte {cut} inside a record (cut short: no summary/footer); "
                            f"the last complete record ends at byte {last_end}; recovered 70 messages in 0 complete "
                            f"chunks{_span(times)}; {cut - last_end} bytes could not be read")
    raw = src.read(src.topics)
    got = sorted(t for r in raw.values() for t in r.log_time_ns.tolist())
    assert got == sorted(times)
    assert {c.topic: c.count for c in src.channels} == {"/vessel/odom": 35, "/vessel/thrusters": 35}
    # the payloads are the messages written: odometry x = 0.5 i, header stamp = log time + 7
    odom = decode_topic(raw["/vessel/odom"])
    np.testing.assert_allclose(odom["pose.pose.position.x"], 0.5 * np.arange(35))
    np.testing.assert_array_equal(odom["header.stamp"], raw["/vessel/odom"].log_time_ns + 7)
    thr = decode_topic(raw["/vessel/thrusters"])
    np.testing.assert_array_equal(thr["data"][:, 1], -np.arange(35, dtype=np.float32))


def test_streaming_mcap_without_summary_is_walked_with_an_info_finding(tmp_path):
    path = write_mcap(tmp_path / "stream.mcap", _streams(default_store("cdr"), n=40), compression="zstd",
                      chunk_size=2000, summary=False)
    chunks = _mcap_chunks_without_summary(path)
    src = open_raw(path)
    assert [f.kind for f in src.findings] == ["unindexed"]
    [f] = src.findings
    times = [t for ts in chunks for t in ts]
    assert f.severity == "info"
    assert f.detail == ("stream.mcap: no usable summary index (a streaming writer, or no statistics/chunk indexes); "
                        f"the data section was walked: recovered 80 messages in {len(chunks)} complete chunks"
                        f"{_span(times)}")


def _mcap_chunks_without_summary(path: Path) -> list[list[int]]:
    """Log times per chunk, read with the mcap library's stream reader (chunk by chunk)."""
    import io

    from mcap.exceptions import EndOfFile
    from mcap.records import Chunk, Message
    from mcap.stream_reader import StreamReader

    out: list[list[int]] = []
    with path.open("rb") as fh:
        for rec in StreamReader(fh, emit_chunks=True).records:
            if isinstance(rec, Chunk):
                inner = StreamReader(io.BytesIO(rec.data if rec.compression == "" else _decompress(rec)),
                                     skip_magic=True).records
                times = []
                try:
                    for m in inner:
                        if isinstance(m, Message):
                            times.append(m.log_time)
                except EndOfFile:
                    pass  # the stream reader reads past the one chunk it was given
                out.append(times)
    return out


def _decompress(chunk) -> bytes:
    import zstandard

    return zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=chunk.uncompressed_size)


def test_mcap_cut_inside_the_summary_names_the_end_of_the_data_section(tmp_path):
    path = write_mcap(tmp_path / "run.mcap", _streams(default_store("cdr"), n=50), compression="lz4",
                      chunk_size=2500)
    data = path.read_bytes()
    records = _mcap_records(data)
    data_end = next(e for op, s, e in records if op == 0x0F)  # DataEnd record
    cut = data_end + 30
    (tmp_path / "sum.mcap").write_bytes(data[:cut])
    chunks = _mcap_chunks(path)
    times = [t for _s, _e, per in chunks for ts in per.values() for t in ts]
    src = open_raw(tmp_path / "sum.mcap")
    [f] = src.findings
    assert (f.severity, f.kind) == ("warning", "truncated")
    assert f.detail == (f"sum.mcap: file ends at byte {cut} inside its summary section or footer (cut short after "
                        f"the data section, which ends at byte {data_end}): the summary and footer are missing, so "
                        f"the data section was walked; recovered 100 messages in {len(chunks)} complete chunks"
                        f"{_span(times)}; the last 30 bytes (part of the index) could not be used")


def test_mcap_with_a_damaged_summary_walks_the_data_section(tmp_path):
    path = write_mcap(tmp_path / "run.mcap", _streams(default_store("cdr"), n=50), compression="zstd",
                      chunk_size=2500)
    data = bytearray(path.read_bytes())
    records = _mcap_records(bytes(data))
    data_end = next(e for op, s, e in records if op == 0x0F)
    data[data_end:data_end + 9] = b"\x00" * 9  # the first summary record's header: opcode 0, length 0
    (tmp_path / "dmg.mcap").write_bytes(bytes(data))
    chunks = _mcap_chunks(path)
    times = [t for _s, _e, per in chunks for ts in per.values() for t in ts]
    src = open_raw(tmp_path / "dmg.mcap")
    assert [(f.severity, f.kind) for f in src.findings] == [("warning", "corrupt_record")]
    detail = src.findings[0].detail
    # the zeroed 9 bytes read as an empty record; the one after it (the rest of the old first record) is the damage
    assert detail.startswith(f"dmg.mcap: summary section damaged (summary record at byte {data_end + 9} ")
    assert detail.endswith(
        f"); the data section was walked instead; recovered 100 messages in {len(chunks)} complete chunks"
        f"{_span(times)}")
    assert _read_times(src) == sorted(times)


def test_mcap_zero_opcode_inside_the_data_section_stops_the_walk(loose_mcap, tmp_path):
    data = bytearray(loose_mcap.read_bytes())
    messages = [(s, e) for op, s, e in _mcap_records(bytes(data)) if op == 0x05]
    cut = messages[70][1]  # the file ends after the 71st message ...
    data = data[:cut] + bytes(40)  # ... followed by zeros (a pre-allocated file)
    (tmp_path / "zeros.mcap").write_bytes(bytes(data))
    src = open_raw(tmp_path / "zeros.mcap")
    kinds = [(f.severity, f.kind, f.detail) for f in src.findings]
    assert ("warning", "corrupt_record",
            f"zeros.mcap: invalid record opcode 0x00 at byte {cut}; the rest of the file was not read") in kinds
    assert len(_read_times(src)) == 71


def _read_times(src) -> list[int]:
    raw = src.read(src.topics)
    return sorted(t for r in raw.values() for t in r.log_time_ns.tolist())


# -- ROS1 ----------------------------------------------------------------------------------------------


def _ros1_index_pos(data: bytes) -> int:
    """index_pos of the bag header record (ROS1 bag format 2.0: header fields name=value, u32-length-prefixed)."""
    pos = 13  # "#ROSBAG V2.0\n"
    hlen = struct.unpack_from("<I", data, pos)[0]
    header, i = data[pos + 4:pos + 4 + hlen], 0
    while i < len(header):
        flen = struct.unpack_from("<I", header, i)[0]
        name, _, value = header[i + 4:i + 4 + flen].partition(b"=")
        if name == b"index_pos":
            return struct.unpack("<Q", value)[0]
        i += 4 + flen
    raise AssertionError("no index_pos")


@pytest.mark.parametrize("compression", [None, "lz4"])
def test_ros1_cut_mid_chunk_finding_word_for_word(tmp_path, compression):
    path = write_ros1(tmp_path / "run.bag", _streams(default_store("ros1")), compression=compression,
                      chunk_threshold=3000)
    data = path.read_bytes()
    chunks = _ros1_chunks(path)
    k = len(chunks) // 2
    cut = (chunks[k][0] + chunks[k][1]) // 2
    (tmp_path / "cut.bag").write_bytes(data[:cut])
    want = _expected(chunks, cut)
    times = [t for v in want.values() for t in v]
    n_chunks = sum(1 for _s, e, _t in chunks if e <= cut)
    last_end = chunks[k - 1][1]  # the chunk's index records follow it; the last complete record ends there or later
    src = open_raw(tmp_path / "cut.bag")
    [f] = src.findings  # the only finding
    index_pos = _ros1_index_pos(data)
    prefix = f"cut.bag: file ends at byte {cut} inside a record, before the index that should start at byte " \
             f"{index_pos} (cut short); the last complete record ends at byte "
    assert f.severity == "warning" and f.detail.startswith(prefix)
    end = int(f.detail[len(prefix):].split(";")[0])
    assert last_end <= end < chunks[k][0] + 1 and end <= cut
    assert f.detail.endswith(f"; recovered {len(times)} messages in {n_chunks} complete chunks{_span(times)}; "
                             f"{cut - end} bytes could not be read")
    assert _read_times(src) == sorted(times)


def test_ros1_bag_active_finding_says_the_recorder_did_not_close_it(tmp_path):
    path = write_ros1(tmp_path / "run.bag", _streams(default_store("ros1")), chunk_threshold=3000)
    chunks = _ros1_chunks(path)
    data = bytearray(path.read_bytes()[: chunks[-2][1] + 11])
    pos = data.index(b"index_pos=") + len(b"index_pos=")
    data[pos:pos + 8] = bytes(8)
    (tmp_path / "a.bag.active").write_bytes(bytes(data))
    src = open_raw(tmp_path / "a.bag.active")
    [f] = src.findings  # the only finding
    assert f"a.bag.active: file ends at byte {len(data)} inside a record (cut short: no index, the recorder did not " \
           "close the bag); the last complete record ends at byte " in f.detail
    want = _expected(chunks, len(data))
    times = [t for v in want.values() for t in v]
    assert f.detail.endswith(f"; recovered {len(times)} messages in {len(chunks) - 1} complete chunks{_span(times)}; "
                             f"{len(data) - int(f.detail.split('ends at byte ')[2].split(';')[0])} bytes could not "
                             "be read")


def test_ros1_cut_inside_the_index_section(tmp_path):
    path = write_ros1(tmp_path / "run.bag", _streams(default_store("ros1")), chunk_threshold=3000)
    data = path.read_bytes()
    index_pos = _ros1_index_pos(data)
    cut = index_pos + 20
    (tmp_path / "idx.bag").write_bytes(data[:cut])
    chunks = _ros1_chunks(path)
    times = [t for _s, _e, per in chunks for ts in per.values() for t in ts]
    src = open_raw(tmp_path / "idx.bag")
    [f] = src.findings  # the only finding
    assert f.detail.startswith(f"idx.bag: file ends at byte {cut} inside the index section that starts at byte "
                               f"{index_pos} (cut short after the last chunk: the index is incomplete, so the chunks "
                               f"were walked); the last complete record ends at byte ")
    assert f"; recovered {len(times)} messages in {len(chunks)} complete chunks{_span(times)}; " in f.detail
    assert _read_times(src) == sorted(times)
    assert min(times) >= T0


def _active(data: bytes) -> bytearray:
    """The bag as a recorder killed mid-run leaves it: index_pos = 0 in the bag header."""
    out = bytearray(data)
    pos = out.index(b"index_pos=") + len(b"index_pos=")
    out[pos:pos + 8] = bytes(8)
    return out


@pytest.fixture(scope="module")
def ros1_lz4(tmp_path_factory) -> Path:
    return write_ros1(tmp_path_factory.mktemp("ros1") / "run.bag", _streams(default_store("ros1")),
                      compression="lz4", chunk_threshold=3000)


def test_ros1_walk_skips_a_corrupt_chunk_and_reaches_the_index(ros1_lz4, tmp_path):
    chunks = _ros1_chunks(ros1_lz4)
    k = 2
    data = _active(ros1_lz4.read_bytes())
    mid = (chunks[k][0] + chunks[k][1]) // 2
    data[mid:mid + 32] = b"\xff" * 32
    (tmp_path / "c.bag.active").write_bytes(bytes(data))
    start = chunks[k][0]
    hlen = struct.unpack_from("<I", data, start)[0]
    dlen = struct.unpack_from("<I", data, start + 4 + hlen)[0]
    src = open_raw(tmp_path / "c.bag.active")
    # one finding: the chunk; the walk then goes on to the index section, so nothing is "truncated"
    [f] = src.findings
    assert (f.severity, f.kind) == ("warning", "corrupt_chunk")
    assert f.detail.startswith(f"c.bag.active: chunk at byte {start} ({dlen} bytes) skipped: lz4 ")
    assert _read_times(src) == sorted(t for v in _expected(chunks, len(data), skip={k}).values() for t in v)


def test_ros1_walk_stops_at_a_damaged_record_header(ros1_lz4, tmp_path):
    chunks = _ros1_chunks(ros1_lz4)
    k = 2
    data = _active(ros1_lz4.read_bytes())
    data[chunks[k][0]:chunks[k][0] + 4] = struct.pack("<I", 7)  # a header length that cuts a field in half
    (tmp_path / "d.bag").write_bytes(bytes(data))
    src = open_raw(tmp_path / "d.bag")
    [f] = src.findings
    assert (f.severity, f.kind) == ("warning", "corrupt_record")
    assert f.detail.startswith(f"d.bag: damaged record at byte {chunks[k][0]} (") and f.detail.endswith(
        "); the rest was not read")
    assert _read_times(src) == sorted(t for _s, _e, per in chunks[:k] for ts in per.values() for t in ts)


def test_mcap_damaged_channel_record_is_skipped_with_its_offset(loose_mcap, tmp_path):
    data = bytearray(loose_mcap.read_bytes())
    records = _mcap_records(bytes(data))
    channel = next(r for r in records if r[0] == 0x04)
    # channel record body: id u16, schema id u16, topic (u32 length + bytes): a topic length past the record
    data[channel[1] + 13:channel[1] + 17] = struct.pack("<I", 64)  # past the record, not past the file
    messages = [r for r in records if r[0] == 0x05]
    cut = messages[-1][2] - 3
    (tmp_path / "ch.mcap").write_bytes(bytes(data[:cut]))
    src = open_raw(tmp_path / "ch.mcap")
    damaged = [f for f in src.findings if f.kind == "corrupt_record"]
    assert len(damaged) == 1 and damaged[0].severity == "warning"
    assert damaged[0].detail.startswith(f"ch.mcap: record 0x04 at byte {channel[1]} is damaged (")
    assert damaged[0].detail.endswith("); skipped")
    assert [f.kind for f in src.findings] == ["corrupt_record", "truncated"]


def test_mcap_damaged_summary_and_data_record_stop_the_walk_there(tmp_path):
    path = write_mcap(tmp_path / "run.mcap", _streams(default_store("cdr"), n=50), compression="zstd",
                      chunk_size=2500)
    data = bytearray(path.read_bytes())
    records = _mcap_records(bytes(data))
    data_end = next(e for op, s, e in records if op == 0x0F)
    data[data_end:data_end + 9] = bytes(9)  # damaged summary: the walk is needed
    chunk_starts = [s for op, s, e in records if op == 0x06]
    bad = chunk_starts[3]
    data[bad + 1:bad + 9] = struct.pack("<Q", 2**40)  # the fourth chunk claims a terabyte: it cannot be walked past
    (tmp_path / "two.mcap").write_bytes(bytes(data))
    chunks = _mcap_chunks(path)
    times = [t for _s, _e, per in chunks[:3] for ts in per.values() for t in ts]
    src = open_raw(tmp_path / "two.mcap")
    assert [(f.severity, f.kind) for f in src.findings] == [("warning", "corrupt_record")]
    assert src.findings[0].detail == (f"two.mcap: a damaged record at byte {bad} stops the walk; recovered "
                                      f"{len(times)} messages in 3 complete chunks{_span(times)}; "
                                      f"{len(data) - bad} bytes could not be read")
    assert _read_times(src) == sorted(times)


def test_nothing_recovered_reports_no_time_span(tmp_path, ros1_lz4):
    path = write_mcap(tmp_path / "run.mcap", _streams(default_store("cdr"), n=50), compression="zstd",
                      chunk_size=2500)
    data = path.read_bytes()
    first = next(s for op, s, e in _mcap_records(data) if op == 0x06)
    (tmp_path / "none.mcap").write_bytes(data[:first + 40])  # cut inside the first chunk
    [f] = open_raw(tmp_path / "none.mcap").findings
    assert f.detail == (f"none.mcap: file ends at byte {first + 40} inside a record (cut short: no summary/footer); "
                        f"the last complete record ends at byte {first}; recovered 0 messages in 0 complete chunks; "
                        "40 bytes could not be read")
    chunks = _ros1_chunks(ros1_lz4)
    cut = chunks[0][0] + 40
    (tmp_path / "none.bag").write_bytes(ros1_lz4.read_bytes()[:cut])
    [f] = open_raw(tmp_path / "none.bag").findings
    assert f.kind == "truncated" and "; recovered 0 messages in 0 complete chunks; " in f.detail


def test_ros1_walk_skips_a_damaged_connection_record(ros1_lz4, tmp_path):
    raw = ros1_lz4.read_bytes()
    index_pos = _ros1_index_pos(raw)  # the index section starts with the connection records
    data = _active(raw)
    hlen = struct.unpack_from("<I", data, index_pos)[0]
    body = index_pos + 4 + hlen + 4
    data[body:body + 4] = struct.pack("<I", 10**6)  # the first field of the connection header runs past it
    (tmp_path / "conn.bag").write_bytes(bytes(data))
    chunks = _ros1_chunks(ros1_lz4)
    src = open_raw(tmp_path / "conn.bag")
    [f] = src.findings
    assert (f.severity, f.kind) == ("warning", "corrupt_record")
    assert f.detail.startswith(f"conn.bag: connection record at byte {index_pos} skipped: ")
    assert _read_times(src) == sorted(t for _s, _e, per in chunks for ts in per.values() for t in ts)


def test_mcap_walk_names_a_corrupt_chunk_with_its_offset_size_and_times(tmp_path):
    path = write_mcap(tmp_path / "run.mcap", _streams(default_store("cdr"), n=50), compression="zstd",
                      chunk_size=2500)
    data = bytearray(path.read_bytes())
    records = _mcap_records(bytes(data))
    k = 2
    op, start, end = [r for r in records if r[0] == 0x06][k]
    chunks = _mcap_chunks(path)
    times = [t for ts in chunks[k][2].values() for t in ts]
    mid = (start + end) // 2
    data[mid:mid + 16] = bytes(16)
    data_end = next(e for o, s, e in records if o == 0x0F)
    (tmp_path / "bad.mcap").write_bytes(bytes(data[:data_end]))  # no summary: the walk meets the damage
    src = open_raw(tmp_path / "bad.mcap")
    [bad] = [f for f in src.findings if f.kind == "corrupt_chunk"]
    assert bad.detail.startswith(f"bad.mcap: chunk at byte {start} ({end - start - 9} bytes, log time "
                                 f"{min(times)}..{max(times)} ns) skipped: ")
