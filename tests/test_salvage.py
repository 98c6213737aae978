"""Salvage: truncated and corrupted MCAP / ROS1 files are read as far as they are intact, with findings.

Expected contents are computed independently of fieldkit: chunk boundaries and the messages each
chunk holds come from the mcap library (StreamReader over each chunk's bytes) and from rosbags'
ROS1 reader (chunk infos and index) on the intact file.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest

from fieldkit.errors import RecordingError
from fieldkit.io.decode.topic import decode_topic
from fieldkit.io.readers.raw import open_raw
from fieldkit.io.readers.typestores import default_store
from tests.bags import float32_array, odom_stream, write_mcap, write_ros1, write_rosbag2

T0 = 1_700_000_000 * 10**9


def _streams(store, n: int = 120) -> list:
    thr = ("/vessel/thrusters", "std_msgs/msg/Float32MultiArray",
           [(T0 + i * 10**8 + 5, float32_array(store, [i, -i, 0.5 * i, 1.0])) for i in range(n)])
    return [odom_stream(store, n=n, t0=T0), thr]


def _mcap_chunks(path: Path) -> list[tuple[int, int, dict[str, list[int]]]]:
    """(start offset, end offset, {topic: log times}) of every chunk, read with the mcap library."""
    from mcap.exceptions import EndOfFile
    from mcap.reader import make_reader
    from mcap.records import Message
    from mcap.stream_reader import StreamReader

    data = path.read_bytes()
    with path.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    topics = {cid: ch.topic for cid, ch in summary.channels.items()}
    out = []
    for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        start, end = ci.chunk_start_offset, ci.chunk_start_offset + ci.chunk_length
        times: dict[str, list[int]] = {}
        reader = StreamReader(io.BytesIO(data[start:end]), skip_magic=True).records
        try:
            for rec in reader:
                if isinstance(rec, Message):
                    times.setdefault(topics[rec.channel_id], []).append(rec.log_time)
        except EndOfFile:
            pass  # the stream reader reads past the one chunk it was given
        out.append((start, end, times))
    return out


def _expected(chunks, cut: int, skip: set[int] = frozenset()) -> dict[str, list[int]]:
    want: dict[str, list[int]] = {}
    for i, (_start, end, times) in enumerate(chunks):
        if end <= cut and i not in skip:
            for topic, ts in times.items():
                want.setdefault(topic, []).extend(ts)
    return {t: sorted(v) for t, v in want.items()}


def _read_all(src) -> dict[str, list[int]]:
    raw = src.read(src.topics)
    return {t: r.log_time_ns.tolist() for t, r in raw.items() if len(r.payloads)}


def _kinds(findings) -> set[str]:
    return {f.kind for f in findings}


@pytest.fixture(scope="module")
def mcap_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("mcap") / "run.mcap"
    return write_mcap(path, _streams(default_store("cdr")), compression="zstd", chunk_size=3000)


@pytest.mark.parametrize("where", ["header", "first_chunk", "mid_chunk", "chunk_end", "before_summary"])
def test_truncated_mcap_recovers_complete_chunks(mcap_file, tmp_path, where):
    chunks = _mcap_chunks(mcap_file)
    assert len(chunks) >= 6
    data = mcap_file.read_bytes()
    k = len(chunks) // 2
    cut = {"header": 20, "first_chunk": chunks[0][0] + 40, "mid_chunk": (chunks[k][0] + chunks[k][1]) // 2,
           "chunk_end": chunks[k][1], "before_summary": chunks[-1][1] + 5}[where]
    path = tmp_path / "cut.mcap"
    path.write_bytes(data[:cut])
    src = open_raw(path)
    want = _expected(chunks, cut)
    assert _read_all(src) == want
    trunc = [f for f in src.findings if f.kind == "truncated"]
    assert len(trunc) == 1 and trunc[0].severity == "warning"
    n = sum(len(v) for v in want.values())
    assert f"recovered {n} messages" in trunc[0].detail and f"ends at byte {cut} " in trunc[0].detail
    assert {c.topic: c.count for c in src.channels if c.count} == {t: len(v) for t, v in want.items()}
    if want:
        odom = decode_topic(src.read(["/vessel/odom"])["/vessel/odom"])
        np.testing.assert_array_equal(odom["header.stamp"], np.asarray(want["/vessel/odom"]) + 7)
        np.testing.assert_allclose(odom["pose.pose.position.x"], 0.5 * np.arange(len(want["/vessel/odom"])))


def test_truncated_inside_magic_is_a_clear_error(mcap_file, tmp_path):
    path = tmp_path / "tiny.mcap"
    path.write_bytes(mcap_file.read_bytes()[:5])
    with pytest.raises(RecordingError, match="cut short"):
        open_raw(path)


@pytest.mark.parametrize("compression", ["zstd", "lz4", ""])
def test_corrupt_mcap_chunk_is_skipped(tmp_path, compression):
    path = write_mcap(tmp_path / "run.mcap", _streams(default_store("cdr")), compression=compression,
                      chunk_size=3000)
    chunks = _mcap_chunks(path)
    data = bytearray(path.read_bytes())
    k = 2
    mid = (chunks[k][0] + chunks[k][1]) // 2 + 40
    data[mid:mid + 16] = bytes(16)  # zero 16 bytes inside the chunk's (compressed) records
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    src = open_raw(bad, verify_crc=True)  # uncompressed chunks are CRC-checked only on request
    raw = src.read(src.topics)
    got = {t: r.log_time_ns.tolist() for t, r in raw.items()}
    assert got == _expected(chunks, len(data), skip={k})
    found = [f for r in raw.values() for f in r.findings]
    assert _kinds(found) == {"corrupt_chunk"} and all(f.severity == "warning" for f in found)
    if compression:
        assert _read_all(open_raw(bad)) == got  # compressed chunks are always checked
    # cut the same file before its summary: the damaged chunk is found while walking the records
    cut = tmp_path / "bad_cut.mcap"
    cut.write_bytes(bytes(data[:chunks[-1][1]]))
    src = open_raw(cut)
    assert _read_all(src) == _expected(chunks, chunks[-1][1], skip={k})
    assert _kinds(src.findings) == {"corrupt_chunk", "truncated"}


def test_rosbag2_mcap_directory_with_truncated_storage(tmp_path):
    bag = write_rosbag2(tmp_path / "r2", _streams(default_store("cdr"), n=400), storage="mcap")
    storage = next(bag.glob("*.mcap"))
    full = open_raw(bag)
    all_times = _read_all(full)
    data = storage.read_bytes()
    storage.write_bytes(data[: len(data) * 2 // 3])
    src = open_raw(bag)
    assert src.format == "rosbag2-mcap" and "truncated" in _kinds(src.findings)
    got = _read_all(src)
    for topic, times in got.items():
        assert 0 < len(times) < len(all_times[topic])
        assert times == all_times[topic][: len(times)]
    # the recorder died before writing metadata.yaml: the directory is still read
    (bag / "metadata.yaml").unlink()
    src = open_raw(bag)
    assert {"missing_metadata", "truncated"} <= _kinds(src.findings)
    assert _read_all(src) == got


# -- ROS1 ---------------------------------------------------------------------------------------------

def _ros1_chunks(path: Path) -> list[tuple[int, int, dict[str, list[int]]]]:
    """(chunk record offset, end of chunk data, {topic: log times}) per chunk, from rosbags' reader."""
    from rosbags.rosbag1 import Reader

    with Reader(path) as reader:
        topic = {c.id: c.topic for c in reader.connections}
        out = []
        for info in reader.chunk_infos:
            chunk = reader.chunks[info.pos]
            times: dict[str, list[int]] = {}
            for cid, entries in reader.indexes.items():
                times.setdefault(topic[cid], []).extend(e.time for e in entries if e.chunk_pos == info.pos)
            out.append((info.pos, chunk.datapos + chunk.datasize, {t: v for t, v in times.items() if v}))
    return sorted(out)


@pytest.mark.parametrize("compression", [None, "bz2", "lz4"])
@pytest.mark.parametrize("where", ["bag_header", "mid_chunk", "chunk_end", "before_index"])
def test_truncated_ros1_recovers_complete_chunks(tmp_path, compression, where):
    path = write_ros1(tmp_path / "run.bag", _streams(default_store("ros1")), compression=compression,
                      chunk_threshold=3000)
    chunks = _ros1_chunks(path)
    assert len(chunks) >= 5
    k = len(chunks) // 2
    cut = {"bag_header": 30, "mid_chunk": (chunks[k][0] + chunks[k][1]) // 2, "chunk_end": chunks[k][1],
           "before_index": chunks[-1][1]}[where]
    cutpath = tmp_path / "cut.bag"
    cutpath.write_bytes(path.read_bytes()[:cut])
    src = open_raw(cutpath)
    want = _expected(chunks, cut)
    assert _read_all(src) == want
    trunc = [f for f in src.findings if f.kind == "truncated"]
    assert len(trunc) == 1 and trunc[0].severity == "warning"
    n = sum(len(v) for v in want.values())
    if where != "bag_header":
        assert f"recovered {n} messages" in trunc[0].detail
    if want:
        thr = decode_topic(src.read(["/vessel/thrusters"])["/vessel/thrusters"])
        m = len(want["/vessel/thrusters"])
        np.testing.assert_array_equal(thr["data"][:, 0], np.arange(m, dtype=np.float32))


def test_ros1_bag_active_without_index(tmp_path):
    """A recorder killed mid-run leaves `name.bag.active` with index_pos = 0."""
    path = write_ros1(tmp_path / "run.bag", _streams(default_store("ros1")), chunk_threshold=3000)
    chunks = _ros1_chunks(path)
    data = bytearray(path.read_bytes()[: chunks[-2][1]])
    pos = data.index(b"index_pos=") + len(b"index_pos=")
    data[pos:pos + 8] = bytes(8)
    active = tmp_path / "run_2024.bag.active"
    active.write_bytes(bytes(data))
    src = open_raw(active)
    assert src.format == "ros1"
    assert _read_all(src) == _expected(chunks, len(data))
    assert "truncated" in _kinds(src.findings)


@pytest.mark.parametrize("compression", ["bz2", "lz4"])
def test_corrupt_ros1_chunk_is_skipped(tmp_path, compression):
    path = write_ros1(tmp_path / "run.bag", _streams(default_store("ros1")), compression=compression,
                      chunk_threshold=3000)
    chunks = _ros1_chunks(path)
    data = bytearray(path.read_bytes())
    k = 1
    mid = (chunks[k][0] + chunks[k][1]) // 2
    data[mid:mid + 32] = b"\xff" * 32
    bad = tmp_path / "bad.bag"
    bad.write_bytes(bytes(data))
    src = open_raw(bad)
    raw = src.read(src.topics)
    assert {t: r.log_time_ns.tolist() for t, r in raw.items()} == _expected(chunks, len(data), skip={k})
    assert _kinds(f for r in raw.values() for f in r.findings) == {"corrupt_chunk"}


def test_split_ros1_bags_merge_in_time_order(tmp_path):
    store = default_store("ros1")
    first = write_ros1(tmp_path / "run_0.bag", [odom_stream(store, n=30, t0=T0)])
    second = write_ros1(tmp_path / "run_1.bag", [odom_stream(store, n=30, t0=T0 + 30 * 10**8)])
    src = open_raw([second, first])
    assert src.format == "ros1" and len(src.paths) == 2
    assert [(c.topic, c.count) for c in src.channels] == [("/vessel/odom", 60)]
    odom = src.read(["/vessel/odom"])["/vessel/odom"]
    np.testing.assert_array_equal(odom.log_time_ns, T0 + np.arange(60) * 10**8)
    cols = decode_topic(odom)
    np.testing.assert_allclose(cols["pose.pose.position.x"], np.r_[0.5 * np.arange(30), 0.5 * np.arange(30)])
    as_dir = open_raw(tmp_path)  # a directory holding the split bags
    assert as_dir.format == "ros1" and [(c.topic, c.count) for c in as_dir.channels] == [("/vessel/odom", 60)]


def test_random_damage_never_raises_anything_but_recording_errors(tmp_path):
    """Seeded random byte flips, truncations and zeroed ranges: findings or RecordingError, never a traceback."""
    from fieldkit.errors import RecordingError as Err

    cdr, ros1 = default_store("cdr"), default_store("ros1")
    files = [write_mcap(tmp_path / "z.mcap", _streams(cdr, 40), compression="zstd", chunk_size=1500),
             write_mcap(tmp_path / "n.mcap", _streams(cdr, 40), compression="", chunk_size=1500),
             write_ros1(tmp_path / "n.bag", _streams(ros1, 40), chunk_threshold=1500),
             write_ros1(tmp_path / "b.bag", _streams(ros1, 40), compression="bz2", chunk_threshold=1500)]
    rng = np.random.default_rng(2024)
    outcomes = {"ok": 0, "error": 0}
    for it in range(120):
        data = bytearray(files[it % len(files)].read_bytes())
        mode = it % 3
        if mode == 0:
            for _ in range(int(rng.integers(1, 12))):
                data[int(rng.integers(len(data)))] = int(rng.integers(256))
        elif mode == 1:
            data = data[: int(rng.integers(len(data)))]
        else:
            at = int(rng.integers(len(data)))
            data[at:at + 64] = bytes(len(data[at:at + 64]))
        path = tmp_path / f"damaged{files[it % len(files)].suffix}"
        path.write_bytes(bytes(data))
        try:
            src = open_raw(path)
            for raw in src.read(src.topics).values():
                try:
                    decode_topic(raw)
                except Err as err:
                    assert "\n" not in str(err)
            outcomes["ok"] += 1
        except Err as err:
            assert "\n" not in str(err)
            outcomes["error"] += 1
    assert outcomes["ok"] > 80


# -- cut after the data section: summary / footer / index missing -------------------------------------

def _mcap_summary_start(data: bytes) -> int:
    """summary_start of an intact MCAP file, read from its footer with struct (MCAP spec), and a sanity check."""
    import struct

    assert data[-8:] == b"\x89MCAP0\r\n" and data[-37] == 0x02  # footer record, then the magic
    start = struct.unpack_from("<Q", data, len(data) - 28)[0]
    assert data[start - 13] == 0x0F  # the DataEnd record (op, u64 length = 4, u32 crc) ends the data section
    return start


@pytest.mark.parametrize("kind", ["mcap", "rosbag2"])
@pytest.mark.parametrize("where", ["summary_start", "mid_summary", "99%", "99.99%", "footer", "magic"])
def test_mcap_cut_inside_summary_or_footer_is_a_truncated_finding(tmp_path, kind, where):
    """Every chunk is intact, only the summary/footer is cut: all messages are read, with a `truncated` warning."""
    n_each = 300 if kind == "mcap" else 100  # rosbags writes one big chunk: fewer messages keep 99 % in the summary
    streams = _streams(default_store("cdr"), n=n_each)
    if kind == "mcap":
        path = write_mcap(tmp_path / "run.mcap", streams, compression="zstd", chunk_size=3000)
    else:
        path = next(write_rosbag2(tmp_path / "r2", streams, storage="mcap").glob("*.mcap"))
    data = path.read_bytes()
    start = _mcap_summary_start(data)
    size = len(data)
    cut = {"summary_start": start + 1, "mid_summary": (start + size) // 2, "99%": int(size * 0.99),
           "99.99%": int(size * 0.9999), "footer": size - 20, "magic": size - 3}[where]
    assert start < cut < size  # the cut is after the data section
    intact = _read_all(open_raw(path))
    path.write_bytes(data[:cut])
    src = open_raw(path.parent if kind == "rosbag2" else path)
    assert _read_all(src) == intact
    trunc = [f for f in src.findings if f.kind == "truncated"]
    assert len(trunc) == 1 and trunc[0].severity == "warning", src.findings
    n = sum(len(v) for v in intact.values())
    assert n == 2 * n_each
    detail = trunc[0].detail
    assert f"ends at byte {cut} inside its summary section or footer" in detail
    assert "summary and footer are missing" in detail and f"recovered {n} messages" in detail
    assert f"data section, which ends at byte {start}" in detail


def _ros1_index_pos(data: bytes) -> int:
    """index_pos from the bag header (ROS bag 2.0 format), read with struct."""
    import struct

    at = data.index(b"index_pos=") + len(b"index_pos=")
    return struct.unpack_from("<Q", data, at)[0]


@pytest.mark.parametrize("where", ["index_start", "connections", "chunk_infos", "chunk_info_boundary", "last_byte"])
def test_ros1_cut_inside_index_section_is_a_truncated_finding(tmp_path, where):
    path = write_ros1(tmp_path / "run.bag", _streams(default_store("ros1"), n=300), chunk_threshold=3000)
    chunks = _ros1_chunks(path)
    data = path.read_bytes()
    index_pos = _ros1_index_pos(data)
    assert index_pos > chunks[-1][1]  # the index section follows the last chunk (and its index data records)
    cut = {"index_start": index_pos + 3, "connections": index_pos + 40,
           "chunk_infos": (index_pos + len(data)) // 2 + 1, "last_byte": len(data) - 1}.get(where)
    if where == "chunk_info_boundary":  # a cut exactly after the third chunk-info record: no record is incomplete
        import struct

        pos, seen = index_pos, 0
        while True:  # walk whole records of the index section (ROS bag 2.0: u32 header len, header, u32 data len)
            hl = struct.unpack_from("<I", data, pos)[0]
            dl = struct.unpack_from("<I", data, pos + 4 + hl)[0]
            is_info = b"op=\x06" in data[pos + 4:pos + 4 + hl]
            pos += 8 + hl + dl
            seen += is_info
            if seen == 3:
                cut = pos
                break
    intact = _read_all(open_raw(path))
    cutpath = tmp_path / "cut.bag"
    cutpath.write_bytes(data[:cut])
    src = open_raw(cutpath)
    assert _read_all(src) == intact
    trunc = [f for f in src.findings if f.kind == "truncated"]
    assert len(trunc) == 1 and trunc[0].severity == "warning", src.findings
    n = sum(len(v) for v in intact.values())
    assert f"file ends at byte {cut}" in trunc[0].detail and "index section" in trunc[0].detail
    assert f"recovered {n} messages in {len(chunks)} complete chunks" in trunc[0].detail


# -- rosbag2 sqlite3 ------------------------------------------------------------------------------------

def _sqlite_rows(db: Path) -> list[tuple[int, str, int, bytes]]:
    """(rowid, topic, timestamp, data) of every message of an intact .db3, read with the sqlite3 module."""
    import sqlite3

    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        return con.execute("SELECT m.rowid, t.name, m.timestamp, m.data FROM messages m "
                           "JOIN topics t ON t.id = m.topic_id ORDER BY m.rowid").fetchall()
    finally:
        con.close()


def _rows_in_pages_before(db: Path, cut: int) -> int | None:
    """Rows of the messages table stored in leaf pages that end before byte ``cut`` (None without dbstat)."""
    import sqlite3

    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        page = con.execute("PRAGMA page_size").fetchone()[0]
        leaves = con.execute("SELECT pageno, ncell FROM dbstat WHERE name = 'messages' AND pagetype = 'leaf'"
                             ).fetchall()
    except sqlite3.OperationalError:
        return None
    finally:
        con.close()
    return sum(ncell for pageno, ncell in leaves if pageno * page <= cut)


@pytest.fixture(scope="module")
def sqlite_bag(tmp_path_factory) -> Path:
    return write_rosbag2(tmp_path_factory.mktemp("sq") / "r2", _streams(default_store("cdr"), n=600),
                         storage="sqlite3")


def _got_rows(src) -> dict[str, list[tuple[int, bytes]]]:
    return {t: list(zip(r.log_time_ns.tolist(), map(bytes, r.payloads))) for t, r in src.read(src.topics).items()}


def _want_rows(rows, n: int) -> dict[str, list[tuple[int, bytes]]]:
    out: dict[str, list[tuple[int, bytes]]] = {}
    for _rowid, topic, stamp, data in rows[:n]:
        out.setdefault(topic, []).append((stamp, data))
    return {t: sorted(v) for t, v in out.items()}


@pytest.mark.parametrize("frac", [0.3, 0.7, 0.99, "page"])
def test_truncated_sqlite_recovers_the_rows_before_the_cut(sqlite_bag, tmp_path, frac):
    """A .db3 cut short (sqlite itself refuses it) is read up to the missing pages, with a truncated finding."""
    import shutil
    import sqlite3

    db = next(sqlite_bag.glob("*.db3"))
    rows = _sqlite_rows(db)
    assert len(rows) == 1200
    data = db.read_bytes()
    cut = 40 * 4096 if frac == "page" else int(len(data) * frac)
    bag = tmp_path / "r2"
    shutil.copytree(sqlite_bag, bag)
    (bag / db.name).write_bytes(data[:cut])
    with pytest.raises(sqlite3.DatabaseError, match="malformed"):  # what plain sqlite makes of it
        _sqlite_rows(bag / db.name)
    src = open_raw(bag)
    trunc = [f for f in src.findings if f.kind == "truncated"]
    assert len(trunc) == 1 and trunc[0].severity == "warning"
    got = _got_rows(src)
    n = sum(len(v) for v in got.values())
    assert f"file ends at byte {cut} but its sqlite3 header says {len(data)} bytes" in trunc[0].detail
    assert f"recovered {n} messages (rows 1..{n})" in trunc[0].detail
    assert got == _want_rows(rows, n)  # exactly the first n rows, bytes intact
    whole = _rows_in_pages_before(db, cut)
    if whole is not None:  # sqlite's dbstat table says which rows sit in pages wholly before the cut
        assert n == whole
    else:
        assert 0.7 * cut / len(data) * 1200 - 20 <= n <= cut / len(data) * 1200
    assert {c.topic: c.count for c in src.channels} == {t: len(v) for t, v in got.items()}
    odom = decode_topic(src.read(["/vessel/odom"])["/vessel/odom"])
    np.testing.assert_allclose(odom["pose.pose.position.x"], 0.5 * np.arange(len(got["/vessel/odom"])))


def test_damaged_sqlite_page_is_skipped(sqlite_bag, tmp_path):
    import shutil

    db = next(sqlite_bag.glob("*.db3"))
    rows = _sqlite_rows(db)
    bag = tmp_path / "r2"
    shutil.copytree(sqlite_bag, bag)
    data = bytearray(db.read_bytes())
    page = 4096
    data[60 * page:61 * page] = b"\xff" * page  # one page in the middle of the messages table
    (bag / db.name).write_bytes(bytes(data))
    src = open_raw(bag)
    bad = [f for f in src.findings if f.kind == "corrupt_record"]
    assert len(bad) == 1 and "damaged sqlite3 database" in bad[0].detail
    got = _got_rows(src)
    n = sum(len(v) for v in got.values())
    assert 1200 - 40 <= n < 1200 and f"{1200 - n} rows in between unreadable" in bad[0].detail
    want = _want_rows(rows, 1200)
    for topic, msgs in got.items():  # every message kept is intact and in order
        assert set(msgs) <= set(want[topic]) and msgs == sorted(msgs)


def test_sqlite_with_damaged_schema_is_a_one_line_error(sqlite_bag, tmp_path):
    import shutil

    db = next(sqlite_bag.glob("*.db3"))
    bag = tmp_path / "r2"
    shutil.copytree(sqlite_bag, bag)
    data = bytearray(db.read_bytes())
    data[100:4096] = b"\xff" * (4096 - 100)  # page 1 (sqlite_master) after the file header
    (bag / db.name).write_bytes(bytes(data))
    with pytest.raises(RecordingError) as err:
        open_raw(bag)
    assert "\n" not in str(err.value) and "damaged sqlite3 database" in str(err.value)
    assert f"{bag / db.name}" in str(err.value)


def test_sqlite_write_ahead_log_of_an_unclosed_recorder_is_read(sqlite_bag, tmp_path):
    """A recorder in WAL mode that died: the last writes are only in `x.db3-wal`; they are read too."""
    import shutil
    import sqlite3

    live = tmp_path / "live"
    shutil.copytree(sqlite_bag, live)
    db = next(live.glob("*.db3"))
    con = sqlite3.connect(db)
    con.execute("PRAGMA journal_mode=WAL")
    con.execute("PRAGMA wal_autocheckpoint=0")
    last = con.execute("SELECT topic_id, timestamp, data FROM messages ORDER BY id DESC LIMIT 30").fetchall()
    con.executemany("INSERT INTO messages(topic_id, timestamp, data) VALUES (?, ?, ?)",
                    [(tid, ts + 10**12, data) for tid, ts, data in last])
    con.commit()
    crashed = tmp_path / "crashed"  # what the disk holds while the recorder still has the database open
    crashed.mkdir()
    for f in live.iterdir():
        shutil.copyfile(f, crashed / f.name)
    con.close()
    before = {f.name: f.read_bytes() for f in crashed.iterdir()}
    wal = crashed / f"{db.name}-wal"
    assert wal.stat().st_size > 32
    src = open_raw(crashed)
    assert src.message_count == 1230
    found = [f for f in src.findings if f.kind == "unmerged_wal"]
    assert len(found) == 1 and found[0].severity == "info" and f"{wal.stat().st_size} bytes" in found[0].detail
    got = _got_rows(src)
    assert sum(len(v) for v in got.values()) == 1230
    assert {f.name: f.read_bytes() for f in crashed.iterdir()} == before  # the recording is left untouched
