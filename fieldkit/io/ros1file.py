"""ROS1 bags (format 2.0) for :mod:`fieldkit.io.raw`, one file or several split ones.

The bag is read over a memory map. Indexed bags are read through their index
(connection records and chunk infos at ``index_pos``): only chunks holding a
wanted connection are visited, and inside an uncompressed chunk the
per-connection index data records give every message's offset, so other
topics' bytes are never read. bz2 and lz4 chunks are decompressed.

A bag whose recorder died has ``index_pos = 0`` (or an index past the end of
the file): it is walked record by record up to the last complete chunk,
with a ``truncated`` finding. A chunk that does not decompress or parse is
skipped with a ``corrupt_chunk`` finding.
"""

from __future__ import annotations

import mmap
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fieldkit.errors import RecordingError
from fieldkit.io._common import ConnInfo, collect, gather_spans, merge_channels, prefetch
from fieldkit.io.raw import EXPECTED, RawSource
from fieldkit.io.recording import Finding

__all__ = ["open_ros1", "MAGIC"]

MAGIC = b"#ROSBAG V2.0\n"
OP_MSG, OP_BAG_HEADER, OP_INDEX, OP_CHUNK, OP_CHUNK_INFO, OP_CONNECTION = 0x02, 0x03, 0x04, 0x05, 0x06, 0x07
_U32 = struct.Struct("<I")
_TIME = struct.Struct("<II")


class _BagError(Exception):
    """Bytes that are not a valid ROS1 record where one should be."""


def _fields(buf: memoryview | bytes, pos: int, end: int) -> dict[str, bytes]:
    out = {}
    while pos < end:
        if pos + 4 > end:
            raise _BagError(f"record header field at byte {pos} is cut")
        n = _U32.unpack_from(buf, pos)[0]
        pos += 4
        if pos + n > end:
            raise _BagError(f"record header field at byte {pos} runs past its header")
        name, sep, value = bytes(buf[pos:pos + n]).partition(b"=")
        if not sep:
            raise _BagError(f"record header field at byte {pos} has no '='")
        out[name.decode("ascii", "replace")] = value
        pos += n
    return out


def _record(buf: memoryview | bytes, pos: int) -> tuple[dict[str, bytes], int, int, int]:
    """Header fields, data start, data length and end of the record at ``pos``."""
    size = len(buf)
    if pos + 4 > size:
        raise EOFError
    hl = _U32.unpack_from(buf, pos)[0]
    if pos + 8 + hl > size:
        raise EOFError
    header = _fields(buf, pos + 4, pos + 4 + hl)
    dl = _U32.unpack_from(buf, pos + 4 + hl)[0]
    data = pos + 8 + hl
    if data + dl > size:
        raise EOFError
    return header, data, dl, data + dl


def _op(header: dict[str, bytes]) -> int:
    op = header.get("op", b"")
    if len(op) != 1:
        raise _BagError("record without a valid 'op' field")
    return op[0]


def _u32(header: dict[str, bytes], name: str) -> int:
    return _U32.unpack_from(header[name])[0]


def _time(raw: bytes) -> int:
    sec, nsec = _TIME.unpack_from(raw)
    return sec * 1_000_000_000 + nsec


@dataclass
class _Conn:
    id: int
    topic: str
    msgtype: str
    msgdef: str


@dataclass
class _Chunk:
    pos: int  # file offset of the chunk record
    compression: str
    size: int  # uncompressed size
    data: int  # file offset of the (compressed) records
    length: int
    counts: dict[int, int]
    start: int
    end: int
    index: dict[int, tuple[int, int]] | None = None  # conn -> (file offset of its index entries, count)
    table: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None  # salvaged: conn, time, off, len


def _connection(buf: memoryview | bytes, header: dict[str, bytes], data: int, dl: int) -> _Conn:
    info = _fields(buf, data, data + dl)
    return _Conn(_u32(header, "conn"), header.get("topic", info.get("topic", b"")).decode(),
                 info.get("type", b"").decode(), info.get("message_definition", b"").decode("utf-8", "replace"))


def _decompress(buf: memoryview, chunk: _Chunk) -> bytes | memoryview:
    raw = buf[chunk.data:chunk.data + chunk.length]
    try:
        if chunk.compression == "none":
            out: bytes | memoryview = raw
        elif chunk.compression == "bz2":
            import bz2

            out = bz2.decompress(raw)
        elif chunk.compression == "lz4":
            import lz4.frame

            out = lz4.frame.decompress(bytes(raw))
        else:
            raise _BagError(f"unsupported chunk compression {chunk.compression!r}")
    except _BagError:
        raise
    except Exception as err:  # bz2/lz4 raise OSError, RuntimeError, ...
        raise _BagError(f"{chunk.compression} decompression failed ({err})") from None
    if len(out) != chunk.size:
        raise _BagError(f"chunk holds {len(out)} bytes, its header says {chunk.size}")
    return out


def _chunk_messages(records: bytes | memoryview, conns: dict[int, _Conn] | None = None
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Walk a chunk's records: (conn ids, times, data offsets, data lengths); adds connection records to ``conns``."""
    ids, times, offs, lens = [], [], [], []
    pos, size = 0, len(records)
    while pos < size:
        try:
            header, data, dl, end = _record(records, pos)
        except EOFError:
            raise _BagError(f"record at byte {pos} of the chunk runs past the chunk") from None
        op = _op(header)
        if op == OP_MSG:
            ids.append(_u32(header, "conn"))
            times.append(_time(header["time"]))
            offs.append(data)
            lens.append(dl)
        elif op == OP_CONNECTION and conns is not None:
            c = _connection(records, header, data, dl)
            conns.setdefault(c.id, c)
        pos = end
    return (np.asarray(ids, np.int64), np.asarray(times, np.int64), np.asarray(offs, np.int64),
            np.asarray(lens, np.int64))


@dataclass
class _Bag:
    path: Path
    conns: dict[int, _Conn]
    chunks: list[_Chunk]
    findings: list[Finding]


def _map(path: Path) -> memoryview:
    try:
        with path.open("rb") as fh:
            if fh.seek(0, 2) == 0:
                raise RecordingError(f"{path} is empty (0 bytes); {EXPECTED}")
            buf = memoryview(mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ))
    except OSError as err:
        raise RecordingError(f"{path}: cannot be read ({err.strerror}); {EXPECTED}") from None
    if bytes(buf[:len(MAGIC)]) != MAGIC:
        raise RecordingError(f"{path} is not a ROS1 bag (format 2.0) (it does not start with '#ROSBAG V2.0'); "
                             f"{EXPECTED}")
    return buf


def _read_index(buf: memoryview, index_pos: int) -> tuple[dict[int, _Conn], list[_Chunk]]:
    conns: dict[int, _Conn] = {}
    chunks: list[_Chunk] = []
    pos = index_pos
    while pos < len(buf):
        header, data, dl, end = _record(buf, pos)
        op = _op(header)
        if op == OP_CONNECTION:
            c = _connection(buf, header, data, dl)
            conns[c.id] = c
        elif op == OP_CHUNK_INFO:
            counts = dict(np.frombuffer(buf, "<u4", count=dl // 4, offset=data).reshape(-1, 2).tolist())
            cpos = struct.unpack_from("<Q", header["chunk_pos"])[0]
            chunks.append(_Chunk(cpos, "", 0, 0, 0, counts, _time(header["start_time"]), _time(header["end_time"])))
        pos = end
    for ch in chunks:
        header, data, dl, end = _record(buf, ch.pos)
        if _op(header) != OP_CHUNK:
            raise _BagError(f"no chunk record at byte {ch.pos}")
        ch.compression, ch.size, ch.data, ch.length = header["compression"].decode(), _u32(header, "size"), data, dl
        index: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        pos = end
        for _ in range(len(ch.counts)):
            header, data, dl, pos = _record(buf, pos)
            if _op(header) != OP_INDEX:
                raise _BagError(f"chunk at byte {ch.pos} is not followed by its index records")
            n = _u32(header, "count")
            if 12 * n > dl:
                raise _BagError(f"index record at byte {pos} is shorter than its count")
            index[_u32(header, "conn")] = (data, n)
        ch.index = index
    return conns, chunks


def _scan(path: Path, buf: memoryview, start: int) -> _Bag:
    """Record-by-record walk (unindexed or damaged bag): every complete, intact chunk."""
    conns: dict[int, _Conn] = {}
    chunks: list[_Chunk] = []
    findings: list[Finding] = []
    pos, size, complete = start, len(buf), False
    while pos < size:
        try:
            header, data, dl, end = _record(buf, pos)
            op = _op(header)
        except EOFError:
            break
        except _BagError as err:
            findings.append(Finding("warning", "corrupt_record", None,
                                    f"{path.name}: damaged record at byte {pos} ({err}); the rest was not read"))
            complete = True
            break
        if op == OP_CHUNK:
            ch = _Chunk(pos, header.get("compression", b"none").decode(), _u32(header, "size"), data, dl, {}, 0, 0)
            try:
                table = _chunk_messages(_decompress(buf, ch), conns)
            except (_BagError, KeyError, struct.error) as err:
                findings.append(Finding("warning", "corrupt_chunk", None,
                                        f"{path.name}: chunk at byte {pos} ({dl} bytes) skipped: {err}"))
            else:
                ch.table = table
                if len(table[1]):
                    ch.start, ch.end = int(table[1].min()), int(table[1].max())
                ch.counts = dict(zip(*np.unique(table[0], return_counts=True)))
                chunks.append(ch)
        elif op == OP_CONNECTION:
            c = _connection(buf, header, data, dl)
            conns.setdefault(c.id, c)
        elif op == OP_CHUNK_INFO:
            complete = True  # reached the index section
            break
        pos = end
    if not complete:
        n = sum(len(c.table[0]) for c in chunks if c.table is not None)
        span = ""
        if n:
            lo, hi = min(c.start for c in chunks), max(c.end for c in chunks)
            span = f", log time {lo}..{hi} ns ({(hi - lo) / 1e9:.3f} s)"
        findings.append(Finding("warning", "truncated", None,
                                f"{path.name}: file ends at byte {size} inside a record (cut short: no index, the "
                                f"recorder did not close the bag); the last complete record ends at byte {pos}; "
                                f"recovered {n} messages in {len(chunks)} complete chunks{span}; "
                                f"{size - pos} bytes could not be read"))
    return _Bag(path, conns, chunks, findings)


def _open_bag(path: Path) -> _Bag:
    buf = _map(path)
    try:
        header, _data, _dl, end = _record(buf, len(MAGIC))
        if _op(header) != OP_BAG_HEADER:
            raise _BagError("first record is not the bag header")
        index_pos = struct.unpack_from("<Q", header["index_pos"])[0]
    except (EOFError, _BagError, KeyError, struct.error):
        return _Bag(path, {}, [], [Finding("warning", "truncated", None,
                                           f"{path.name}: file ends inside the bag header ({len(buf)} bytes); "
                                           "no message could be recovered")])
    if index_pos and index_pos < len(buf):
        try:
            conns, chunks = _read_index(buf, index_pos)
            return _Bag(path, conns, chunks, [])
        except (EOFError, _BagError, KeyError, struct.error, ValueError):
            pass  # damaged index: walk the records instead
    return _scan(path, buf, end)


class _Ros1Backend:
    def __init__(self, bags: list[_Bag], keys: dict[str, list[object]]) -> None:
        self.bags = bags
        self.keys = keys

    def read(self, topics: Sequence[str]) -> dict[str, tuple[np.ndarray, list, list[Finding]]]:
        parts: dict[str, list[tuple[np.ndarray, list]]] = {t: [] for t in topics}
        findings: dict[str, list[Finding]] = {t: [] for t in topics}
        for i, bag in enumerate(self.bags):
            topic_of = {cid: t for t in topics for (fi, cid) in self.keys[t] if fi == i}
            if topic_of:
                _read_bag(bag, topic_of, parts, findings)
        got = collect(parts)
        return {t: (*got[t], findings[t]) for t in topics}


def _entries(buf: memoryview, at: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Times and record offsets of one index data record's ``n`` entries."""
    e = np.frombuffer(buf, "<u4", count=3 * n, offset=at).reshape(n, 3).astype(np.int64)
    return e[:, 0] * 1_000_000_000 + e[:, 1], e[:, 2]


def _skip(findings: dict[str, list[Finding]], topic: str, bag: _Bag, ch: _Chunk, err: Exception) -> None:
    findings[topic].append(Finding("warning", "corrupt_chunk", topic,
                                   f"{bag.path.name}: chunk at byte {ch.pos} skipped: {err}"))


def _read_bag(bag: _Bag, topic_of: dict[int, str], parts: dict[str, list], findings: dict[str, list[Finding]]) -> None:
    """Append the wanted connections' (times, payloads) of one bag to ``parts``.

    Compressed chunks are decompressed one by one; messages of uncompressed chunks are
    located for the whole bag at once as offsets into the memory map, so the other
    topics' bytes are never touched.
    """
    buf = _map(bag.path)
    arr = np.frombuffer(buf, np.uint8)
    prefetch(buf, [(ch.data, ch.data + ch.length) for ch in bag.chunks if set(ch.counts) & topic_of.keys()])
    mapped: dict[int, list[_Chunk]] = {cid: [] for cid in topic_of}
    for ch in bag.chunks:
        ids = sorted(set(ch.counts) & topic_of.keys())
        if not ids:
            continue
        if ch.compression == "none" and ch.table is None:
            for cid in ids:
                if cid in ch.index:
                    mapped[cid].append(ch)
            continue
        try:
            records = _decompress(buf, ch)
            view, carr = memoryview(records), np.frombuffer(records, np.uint8)
            for cid in ids:
                if ch.table is not None:
                    sel = ch.table[0] == cid
                    times, offs, lens = ch.table[1][sel], ch.table[2][sel], ch.table[3][sel]
                else:
                    times, rec = _entries(buf, *ch.index[cid])
                    offs, lens = _locate(carr, rec, len(carr))
                parts[topic_of[cid]].append((times, [view[o:o + n] for o, n in zip(offs.tolist(), lens.tolist())]))
        except (_BagError, KeyError) as err:
            for cid in ids:
                _skip(findings, topic_of[cid], bag, ch, err)
    for cid, chunks in mapped.items():
        while chunks:
            times, rec, ends = _batch_entries(arr, chunks, cid)
            try:
                offs, lens = _locate(arr, rec, ends)
            except _BagError:
                kept = []
                for ch in chunks:  # find the damaged chunk(s)
                    try:
                        _locate(arr, _entries(buf, *ch.index[cid])[1] + ch.data, ch.data + ch.length)
                        kept.append(ch)
                    except _BagError as err:
                        _skip(findings, topic_of[cid], bag, ch, err)
                chunks = kept
                continue
            parts[topic_of[cid]].append((times, [buf[o:o + n] for o, n in zip(offs.tolist(), lens.tolist())]))
            break


def _batch_entries(arr: np.ndarray, chunks: list[_Chunk], cid: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Times, absolute record offsets and chunk ends of connection ``cid`` over many uncompressed chunks."""
    at = np.asarray([ch.index[cid][0] for ch in chunks], np.int64)
    n = np.asarray([ch.index[cid][1] for ch in chunks], np.int64)
    e = gather_spans(arr, at, 12 * n).view("<u4").reshape(-1, 3).astype(np.int64)
    base = np.repeat(np.asarray([ch.data for ch in chunks], np.int64), n)
    ends = np.repeat(np.asarray([ch.data + ch.length for ch in chunks], np.int64), n)
    return e[:, 0] * 1_000_000_000 + e[:, 1], e[:, 2] + base, ends


def _locate(arr: np.ndarray, rec: np.ndarray, ends: np.ndarray | int) -> tuple[np.ndarray, np.ndarray]:
    """Data offsets and lengths of the message records starting at ``rec`` (each must end before ``ends``)."""
    if not len(rec):
        return rec, rec
    if np.any(rec + 8 > ends):
        raise _BagError("index points past the chunk")
    hl = arr[rec[:, None] + np.arange(4)].copy().view("<u4")[:, 0].astype(np.int64)
    dpos = rec + 4 + hl
    if np.any(dpos + 4 > ends):
        raise _BagError("message record runs past the chunk")
    dl = arr[dpos[:, None] + np.arange(4)].copy().view("<u4")[:, 0].astype(np.int64)
    if np.any(dpos + 4 + dl > ends):
        raise _BagError("message data runs past the chunk")
    return dpos + 4, dl


def open_ros1(paths: Sequence[Path]) -> RawSource:
    """Open one or several (split) ROS1 bags as one recording."""
    bags = [_open_bag(p) for p in paths]
    conns: list[ConnInfo] = []
    starts, ends = [], []
    findings: list[Finding] = []
    for i, bag in enumerate(bags):
        findings.extend(bag.findings)
        counts: dict[int, int] = {}
        for ch in bag.chunks:
            for cid, n in ch.counts.items():
                counts[cid] = counts.get(cid, 0) + int(n)
        for c in bag.conns.values():
            conns.append(ConnInfo((i, c.id), c.topic, c.msgtype, "ros1", c.msgdef, "msg" if c.msgdef else "",
                                  counts.get(c.id, 0)))
        if bag.chunks:
            starts.append(min(ch.start for ch in bag.chunks))
            ends.append(max(ch.end for ch in bag.chunks))
    channels, keys, more = merge_channels(conns)
    return RawSource(format="ros1", paths=tuple(paths), channels=channels, start_ns=min(starts, default=0),
                     end_ns=max(ends, default=0), findings=tuple(findings + more), _backend=_Ros1Backend(bags, keys))
