"""ROS1 bag (format 2.0) record layer: record headers, connections, chunks, message location.

Shared by the indexed reader (:mod:`fieldkit.io.readers.ros1file`) and the record walk
of damaged bags (:mod:`fieldkit.io.readers.salvage`). A record is ``header_len u32,
header (fields "name=value", each u32-length-prefixed), data_len u32, data``.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from fieldkit.io.readers._buffers import gather_spans, spread, values_at
from fieldkit.io.readers.inflate import InflateError, inflate

__all__ = ["MAGIC", "BagError", "Conn", "Chunk", "read_fields", "read_record", "record_op", "u32_field",
           "time_field", "read_connection", "decompress_chunk", "chunk_messages", "locate_messages", "record_length",
           "index_entries", "same_layout_fields", "gather_u32", "OP_MSG", "OP_BAG_HEADER", "OP_INDEX", "OP_CHUNK",
           "OP_CHUNK_INFO", "OP_CONNECTION", "batch_entries"]

MAGIC = b"#ROSBAG V2.0\n"
OP_MSG, OP_BAG_HEADER, OP_INDEX, OP_CHUNK, OP_CHUNK_INFO, OP_CONNECTION = 0x02, 0x03, 0x04, 0x05, 0x06, 0x07
_U32 = struct.Struct("<I")
_TIME = struct.Struct("<II")


class BagError(Exception):
    """Bytes that are not a valid ROS1 record where one should be."""


def read_fields(buf: memoryview | bytes, pos: int, end: int) -> dict[str, bytes]:
    """The ``name=value`` fields of a record header at ``[pos, end)``."""
    hdr = bytes(buf[pos:end])
    out = {}
    p, size, unpack = 0, len(hdr), _U32.unpack_from
    while p < size:
        if p + 4 > size:
            raise BagError(f"record header field at byte {pos + p} is cut")
        n = unpack(hdr, p)[0]
        p += 4
        if p + n > size:
            raise BagError(f"record header field at byte {pos + p} runs past its header")
        eq = hdr.find(b"=", p, p + n)
        if eq < 0:
            raise BagError(f"record header field at byte {pos + p} has no '='")
        out[hdr[p:eq].decode("ascii", "replace")] = hdr[eq + 1:p + n]
        p += n
    return out


def read_record(buf: memoryview | bytes, pos: int) -> tuple[dict[str, bytes], int, int, int]:
    """Header fields, data start, data length and end of the record at ``pos``."""
    size = len(buf)
    if pos + 4 > size:
        raise EOFError
    hl = _U32.unpack_from(buf, pos)[0]
    if pos + 8 + hl > size:
        raise EOFError
    header = read_fields(buf, pos + 4, pos + 4 + hl)
    dl = _U32.unpack_from(buf, pos + 4 + hl)[0]
    data = pos + 8 + hl
    if data + dl > size:
        raise EOFError
    return header, data, dl, data + dl


def record_op(header: dict[str, bytes]) -> int:
    op = header.get("op", b"")
    if len(op) != 1:
        raise BagError("record without a valid 'op' field")
    return op[0]


def u32_field(header: dict[str, bytes], name: str) -> int:
    return _U32.unpack_from(header[name])[0]


def time_field(raw: bytes) -> int:
    sec, nsec = _TIME.unpack_from(raw)
    return sec * 1_000_000_000 + nsec


@dataclass
class Conn:
    id: int
    topic: str
    msgtype: str
    msgdef: str


@dataclass
class Chunk:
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


def read_connection(buf: memoryview | bytes, header: dict[str, bytes], data: int, dl: int) -> Conn:
    info = read_fields(buf, data, data + dl)
    try:
        cid = u32_field(header, "conn")
    except (KeyError, struct.error):
        raise BagError("connection record without a valid 'conn' field") from None
    return Conn(cid, header.get("topic", info.get("topic", b"")).decode("utf-8", "replace"),
                info.get("type", b"").decode("utf-8", "replace"),
                info.get("message_definition", b"").decode("utf-8", "replace"))


def decompress_chunk(buf: memoryview, chunk: Chunk) -> bytes | memoryview:
    """The chunk's records; its declared ``size`` bounds the inflation (see :mod:`.inflate`)."""
    raw = buf[chunk.data:chunk.data + chunk.length]
    if chunk.compression == "none":
        if len(raw) != chunk.size:
            raise BagError(f"chunk holds {len(raw)} bytes, its header says {chunk.size}")
        return raw
    if chunk.compression not in ("bz2", "lz4"):
        raise BagError(f"unsupported chunk compression {chunk.compression!r}")
    try:
        return inflate(chunk.compression, raw, chunk.size)
    except InflateError as err:
        raise BagError(f"{chunk.compression} chunk {err}") from None


def chunk_messages(records: bytes | memoryview, conns: dict[int, Conn] | None = None
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Walk a chunk's records: (conn ids, times, data offsets, data lengths); adds connection records to ``conns``."""
    ids, times, offs, lens = [], [], [], []
    pos, size = 0, len(records)
    while pos < size:
        try:
            header, data, dl, end = read_record(records, pos)
        except EOFError:
            raise BagError(f"record at byte {pos} of the chunk runs past the chunk") from None
        op = record_op(header)
        if op == OP_MSG:
            ids.append(u32_field(header, "conn"))
            times.append(time_field(header["time"]))
            offs.append(data)
            lens.append(dl)
        elif op == OP_CONNECTION and conns is not None:
            c = read_connection(records, header, data, dl)
            conns.setdefault(c.id, c)
        pos = end
    return (np.asarray(ids, np.int64), np.asarray(times, np.int64), np.asarray(offs, np.int64),
            np.asarray(lens, np.int64))


def index_entries(buf: memoryview, at: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Times and record offsets of one index data record's ``n`` entries."""
    e = np.frombuffer(buf, "<u4", count=3 * n, offset=at).reshape(n, 3).astype(np.int64)
    return e[:, 0] * 1_000_000_000 + e[:, 1], e[:, 2]


def locate_messages(arr: np.ndarray, rec: np.ndarray, ends: np.ndarray | int) -> tuple[np.ndarray, np.ndarray]:
    """Data offsets and lengths of the message records starting at ``rec`` (each must end before ``ends``)."""
    if not len(rec):
        return rec, rec
    if np.any(rec < 0) or np.any(rec + 8 > ends):
        raise BagError("index points past the chunk")
    hl = gather_u32(arr, rec)
    dpos = rec + 4 + hl
    if np.any(dpos + 4 > ends):
        raise BagError("message record runs past the chunk")
    dl = gather_u32(arr, dpos)
    if np.any(dpos + 4 + dl > ends):
        raise BagError("message data runs past the chunk")
    return dpos + 4, dl


def record_length(arr: np.ndarray, at: np.ndarray, avail: np.ndarray) -> np.ndarray:
    """Bytes of every record at ``at`` of ``arr`` (header length, header, data length, data) whose first bytes end
    at ``avail``: a lower bound (the fields read so far) where a length field is not among them."""
    out = np.full(len(at), 4, np.int64)
    have = at + 4 <= avail
    hl = gather_u32(arr, at[have])
    out[have] = 4 + hl + 4
    both = np.flatnonzero(have)[at[have] + 4 + hl + 4 <= avail[have]]
    out[both] += gather_u32(arr, at[both] + 4 + out[both] - 8)
    return out


def same_layout_fields(arr: np.ndarray, starts: np.ndarray) -> dict[str, np.ndarray] | None:
    """Header fields of many records at once, when they all share one header layout.

    ``starts`` are record offsets in ``arr`` (the bag's bytes). Writers emit the
    chunk and index-data records of a bag with one field order and fixed-size
    values, so their headers differ only in the value bytes. The first header is
    parsed; every other header must carry the same length prefixes, names and
    ``=`` bytes at the same places (checked byte for byte). Returns ``name ->
    (n, value length) uint8`` values, or None when the headers differ in layout
    (the caller then parses them one by one).
    """
    n = len(starts)
    if not n or np.any(starts + 8 > len(arr)):
        return None
    hl = gather_u32(arr, starts)
    if np.any(hl != hl[0]) or np.any(starts + 8 + hl > len(arr)):
        return None
    width = int(hl[0])
    heads = arr[(starts + 4)[:, None] + np.arange(width)]
    first = heads[0].tobytes()
    fixed = np.ones(width, bool)
    spans: dict[str, tuple[int, int]] = {}
    p = 0
    while p < width:  # walk the first header's fields in order
        if p + 4 > width:
            return None
        size = _U32.unpack_from(first, p)[0]
        eq = first.find(b"=", p + 4, p + 4 + size)
        if eq < 0 or p + 4 + size > width:
            return None
        name = first[p + 4:eq].decode("ascii", "replace")
        if name in spans:
            return None
        spans[name] = (eq + 1, p + 4 + size)
        fixed[eq + 1:p + 4 + size] = False
        p += 4 + size
    if np.any(heads[:, fixed] != heads[0, fixed]):
        return None
    return {name: heads[:, a:b] for name, (a, b) in spans.items()}


def gather_u32(arr: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Little-endian uint32 at every offset ``at`` of ``arr`` (as int64)."""
    return values_at(arr, np.asarray(at, np.int64), "<u4")


def batch_entries(arr: np.ndarray, chunks: list[Chunk], cid: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Times, absolute record offsets and chunk ends of connection ``cid`` over many uncompressed chunks."""
    at = np.asarray([(ch.index or {})[cid][0] for ch in chunks], np.int64)
    n = np.asarray([(ch.index or {})[cid][1] for ch in chunks], np.int64)
    e = gather_spans(arr, at, 12 * n).view("<u4").reshape(-1, 3).astype(np.int64)
    base = spread([ch.data for ch in chunks], n)
    ends = spread([ch.data + ch.length for ch in chunks], n)
    return e[:, 0] * 1_000_000_000 + e[:, 1], e[:, 2] + base, ends
