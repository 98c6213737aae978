"""A ``.db3`` whose B-tree repeats a page: the salvage walk keeps each message once, in order.

A page of the ``messages`` table written over another one (a storage or copy
fault; the fuzzer's ``sqlite-page`` damage) makes sqlite's scan step back:
it returns the copied page's rows a second time where the overwritten page's
rows were. The salvage walk of a damaged file requires strictly increasing row
ids (``fieldkit.io.readers.rosbag2_sqlite``), so the repeat ends that stretch
of the walk instead of being read twice or restarting it over and over.

The B-tree is read here with its file format (sqlite's documented page
layout), not with fieldkit: which leaf pages hold the table, in key order,
and which rows each holds.
"""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from fieldkit.io.readers.raw import open_raw
from fieldkit.io.readers.typestores import default_store
from tests.bags import float32_array, odom_stream, write_rosbag2

T0 = 1_700_000_000 * 10**9
N = 600  # messages per topic; 1 200 rows in about 120 leaf pages of 4 KiB


def _varint(buf: bytes, at: int) -> tuple[int, int]:
    value = 0
    for i in range(9):
        b = buf[at + i]
        if i == 8:
            return (value << 8) | b, at + 9
        value = (value << 7) | (b & 0x7F)
        if b < 0x80:
            return value, at + i + 1
    raise AssertionError("unreachable")


def _leaves(data: bytes, root: int) -> list[int]:
    """Leaf page numbers of the table B-tree rooted at ``root``, in key order (sqlite file format §1.6)."""
    size = int.from_bytes(data[16:18], "big")
    size = 65536 if size == 1 else size
    out: list[int] = []

    def walk(pgno: int) -> None:
        base = (pgno - 1) * size
        head = base + (100 if pgno == 1 else 0)
        kind = data[head]
        if kind == 0x0D:  # table leaf
            out.append(pgno)
            return
        assert kind == 0x05, f"page {pgno} is not a table B-tree page ({kind:#x})"
        cells = int.from_bytes(data[head + 3:head + 5], "big")
        for i in range(cells):
            ptr = int.from_bytes(data[head + 12 + 2 * i:head + 14 + 2 * i], "big")
            walk(int.from_bytes(data[base + ptr:base + ptr + 4], "big"))
        walk(int.from_bytes(data[head + 8:head + 12], "big"))  # right-most child

    walk(root)
    return out


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> Path:
    store = default_store("cdr")
    thr = ("/vessel/thrusters", "std_msgs/msg/Float32MultiArray",
           [(T0 + i * 10**8 + 5, float32_array(store, [i, -i, 0.5 * i, 1.0])) for i in range(N)])
    return write_rosbag2(tmp_path_factory.mktemp("pages") / "r2", [odom_stream(store, n=N, t0=T0), thr],
                         storage="sqlite3")


def _rows(db: Path) -> tuple[dict[int, tuple[str, int, bytes]], int]:
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        rows = con.execute("SELECT m.rowid, t.name, m.timestamp, m.data FROM messages m "
                           "JOIN topics t ON t.id = m.topic_id").fetchall()
        root = con.execute("SELECT rootpage FROM sqlite_master WHERE name = 'messages'").fetchone()[0]
    finally:
        con.close()
    return {r[0]: r[1:] for r in rows}, root


def _rowids_in_leaf(data: bytes, pgno: int, size: int) -> list[int]:
    base = (pgno - 1) * size
    cells = int.from_bytes(data[base + 3:base + 5], "big")
    ids = []
    for i in range(cells):
        ptr = int.from_bytes(data[base + 8 + 2 * i:base + 10 + 2 * i], "big")
        _length, at = _varint(data, base + ptr)
        ids.append(_varint(data, at)[0])
    return ids


def test_a_repeated_page_in_a_truncated_db3_is_read_once(bag, tmp_path):
    db = next(bag.glob("*.db3"))
    rows, root = _rows(db)
    assert len(rows) == 2 * N
    data = bytearray(db.read_bytes())
    size = int.from_bytes(data[16:18], "big")
    leaves = _leaves(bytes(data), root)
    assert len(leaves) > 40
    src_page, dst_page, cut_page = leaves[10], leaves[20], leaves[30]
    copied = _rowids_in_leaf(bytes(data), src_page, size)
    lost = _rowids_in_leaf(bytes(data), dst_page, size)
    assert copied and lost and max(copied) < min(lost)
    # leaf 20 now holds leaf 10's rows: the scan steps back from leaf 19's last row id to leaf 10's first
    data[(dst_page - 1) * size:dst_page * size] = data[(src_page - 1) * size:src_page * size]
    cut = (cut_page - 1) * size + 100  # and the file is cut short inside leaf 30: the salvage walk reads it
    damaged = tmp_path / "r2"
    shutil.copytree(bag, damaged)
    (damaged / db.name).write_bytes(bytes(data[:cut]))

    src = open_raw(damaged)
    readable = [r for leaf in leaves[:30] if leaf != dst_page for r in _rowids_in_leaf(bytes(data), leaf, size)]
    want: dict[str, list[tuple[int, bytes]]] = {}
    for rowid in sorted(readable):
        topic, stamp, payload = rows[rowid]
        want.setdefault(topic, []).append((stamp, payload))
    got = {t: list(zip(r.log_time_ns.tolist(), map(bytes, r.payloads))) for t, r in src.read(src.topics).items()}
    assert {t: len(v) for t, v in got.items()} == {t: len(v) for t, v in want.items()}  # each message once
    assert got == want  # the rows of the readable leaves, intact, in order; the overwritten leaf's are gone
    trunc = [f for f in src.findings if f.kind == "truncated"]
    assert len(trunc) == 1
    assert (f"recovered {len(readable)} messages (rows 1..{max(readable)}, {len(lost)} rows in between "
            "unreadable)") in trunc[0].detail
    for r in src.read(src.topics).values():
        assert np.all(np.diff(r.log_time_ns) > 0)


def test_a_repeated_page_in_a_db3_of_full_length_is_read_once_with_a_finding(bag, tmp_path):
    """Not cut short, so sqlite's counting queries pass: the plain read sees the row ids step back and
    salvages, rather than handing out the copied page's messages twice."""
    db = next(bag.glob("*.db3"))
    rows, root = _rows(db)
    data = bytearray(db.read_bytes())
    size = int.from_bytes(data[16:18], "big")
    leaves = _leaves(bytes(data), root)
    src_page, dst_page = leaves[10], leaves[20]
    lost = _rowids_in_leaf(bytes(data), dst_page, size)
    data[(dst_page - 1) * size:dst_page * size] = data[(src_page - 1) * size:src_page * size]
    damaged = tmp_path / "r2"
    shutil.copytree(bag, damaged)
    (damaged / db.name).write_bytes(bytes(data))

    src = open_raw(damaged)
    read = src.read(src.topics)
    want: dict[str, list[tuple[int, bytes]]] = {}
    for rowid in sorted(set(rows) - set(lost)):
        topic, stamp, payload = rows[rowid]
        want.setdefault(topic, []).append((stamp, payload))
    got = {t: list(zip(r.log_time_ns.tolist(), map(bytes, r.payloads))) for t, r in read.items()}
    assert got == want  # every readable message once, intact; the overwritten page's are gone
    for topic, r in read.items():
        details = [f.detail for f in r.findings if f.kind == "corrupt_record"]
        assert len(details) == 1 and "rowids out of order (a repeated page range)" in details[0], (topic, details)
        assert f"{len(lost)} rows in between unreadable" in details[0]


def test_a_db3_whose_schema_text_is_not_utf8_is_one_line_exit_2(tmp_path, capsys):
    """sqlite's parse error quotes the damaged schema text; Python decodes that message before it can raise the
    DatabaseError, so the reader used to end in a UnicodeDecodeError traceback (fuzz case 70 930)."""
    from fieldkit.cli import main
    from fieldkit.errors import RecordingError

    bag = write_rosbag2(tmp_path / "r", [odom_stream(default_store("cdr"), n=20)], storage="sqlite3")
    db = next(bag.glob("*.db3"))
    data = bytearray(db.read_bytes())
    at = data.find(b"CREATE TABLE messages") + len("CREATE TAB")
    data[at:at + 2] = b"\xea "        # "CREATE TAB\xea messages(": a syntax error near a token that is not UTF-8
    db.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match="damaged sqlite3 database.*not UTF-8"):
        open_raw(bag)
    capsys.readouterr()
    assert main(["import", str(bag), "--out", str(tmp_path / "imp")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("fieldkit: error:") and "damaged sqlite3 database" in err
    assert not (tmp_path / "imp").exists()
