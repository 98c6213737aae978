"""MCAP record layer: parse the summary, walk records, locate messages in chunks.

A small, dependency-free reader of the MCAP container (https://mcap.dev/spec)
used by :mod:`fieldkit.io.readers.mcapfile`. It works on a memory map, so the bytes of
messages nobody asked for (a large LiDAR topic in uncompressed chunks) are
never read from disk: only the pages holding wanted messages are touched.

Two ways in: :func:`read_summary`, the indexed way (footer -> summary section ->
schemas, channels, statistics and chunk indexes with each chunk's message index
offsets), and :func:`fieldkit.io.readers.salvage.scan_mcap`, the salvage way for
files without a (valid) summary (walk the data section record by record up to the
last complete record, with the chunk helpers defined here).
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field

import numpy as np

from fieldkit.io.readers._buffers import gather_spans, spread, values_at
from fieldkit.io.readers.inflate import InflateError, inflate

__all__ = ["MAGIC", "Schema", "ChannelRec", "ChunkRef", "Summary", "McapFormatError", "SUMMARY_ERRORS", "read_summary",
           "footer_summary_start", "chunk_records", "messages_in", "index_entries", "batch_index", "locate", "record_length",
           "parse_schema", "parse_channel", "parse_chunk_header", "Cursor", "MSG_HEAD", "REC", "OP_SCHEMA",
           "OP_CHANNEL", "OP_MESSAGE", "OP_CHUNK", "OP_DATA_END", "OP_FOOTER", "DEFINITION_OPS"]

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_STATISTICS, OP_DATA_END = 0x07, 0x08, 0x0B, 0x0F
DEFINITION_OPS = (OP_SCHEMA, OP_CHANNEL)
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
REC = struct.Struct("<BQ")
MSG_HEAD = struct.Struct("<HIQQ")  # channel_id, sequence, log_time, publish_time
_CHUNK_INDEX_HEAD = struct.Struct("<QQQQI")  # start, end, chunk offset, chunk length, map byte length
_MAP_ENTRY = struct.Struct("<HQ")  # channel id -> message index offset (packed, 10 bytes)


class McapFormatError(Exception):
    """The bytes are not valid MCAP where they should be."""


#: what :func:`read_summary` raises for a damaged summary section (the file is then walked record by record)
SUMMARY_ERRORS: tuple[type[Exception], ...] = (McapFormatError, struct.error, ValueError, IndexError, OverflowError)


@dataclass(frozen=True)
class Schema:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass(frozen=True)
class ChannelRec:
    id: int
    schema_id: int
    topic: str
    message_encoding: str


@dataclass
class ChunkRef:
    """Where a chunk's records are and what they hold.

    ``index_offsets`` maps channel id -> file offset of its MessageIndex
    record (indexed files); salvaged chunks instead carry their message table
    (``table``: channel ids, log times, record offsets, data lengths).
    """

    records_offset: int
    compressed_size: int
    uncompressed_size: int
    compression: str
    crc: int | None
    start_time: int
    end_time: int
    index_offsets: dict[int, int] = field(default_factory=dict)
    table: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
    crc_offset: int = -1

    @property
    def channel_ids(self) -> set[int]:
        if self.table is not None:
            return set(self.table[0].tolist())
        return set(self.index_offsets)


@dataclass
class Summary:
    schemas: dict[int, Schema]
    channels: dict[int, ChannelRec]
    chunks: list[ChunkRef]
    counts: dict[int, int]
    start_time: int
    end_time: int
    loose: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None  # messages outside chunks

    def add_definition(self, op: int, c: Cursor) -> None:
        """Store the Schema (``OP_SCHEMA``) or Channel (``OP_CHANNEL``) record that ``c`` reads."""
        if op == OP_SCHEMA:
            schema = parse_schema(c)
            self.schemas[schema.id] = schema
        else:
            channel = parse_channel(c)
            self.channels[channel.id] = channel


class Cursor:
    def __init__(self, buf: memoryview | bytes, pos: int = 0, end: int | None = None) -> None:
        self.buf, self.pos = buf, pos
        self.end = len(buf) if end is None else end

    def _need(self, n: int) -> None:
        if self.pos + n > self.end:
            raise McapFormatError(f"record field runs past its record at byte {self.pos}")

    def u16(self) -> int:
        self._need(2)
        v = _U16.unpack_from(self.buf, self.pos)[0]
        self.pos += 2
        return v

    def u32(self) -> int:
        self._need(4)
        v = _U32.unpack_from(self.buf, self.pos)[0]
        self.pos += 4
        return v

    def u64(self) -> int:
        self._need(8)
        v = _U64.unpack_from(self.buf, self.pos)[0]
        self.pos += 8
        return v

    def raw(self, n: int) -> bytes:
        self._need(n)
        v = bytes(self.buf[self.pos:self.pos + n])
        self.pos += n
        return v

    def string(self) -> str:
        return self.raw(self.u32()).decode("utf-8", "replace")


def parse_schema(c: Cursor) -> Schema:
    sid = c.u16()
    name, enc = c.string(), c.string()
    return Schema(sid, name, enc, c.raw(c.u32()))


def parse_channel(c: Cursor) -> ChannelRec:
    cid, sid = c.u16(), c.u16()
    return ChannelRec(cid, sid, c.string(), c.string())


def parse_chunk_header(c: Cursor) -> tuple[int, int, int, int, str, int]:
    start, end, usize, crc = c.u64(), c.u64(), c.u64(), c.u32()
    comp = c.string()
    return start, end, usize, crc, comp, c.u64()


def footer_summary_start(buf: memoryview) -> int | None:
    """``summary_start`` of the file's footer (0: no summary section); None without a valid footer + magic."""
    size = len(buf)
    if size < 8 + 9 + 20 + 8 or bytes(buf[size - 8:]) != MAGIC:
        return None
    op, length = REC.unpack_from(buf, size - 8 - 29)
    if op != OP_FOOTER or length != 20:
        return None
    return _U64.unpack_from(buf, size - 8 - 20)[0]


def read_summary(buf: memoryview) -> Summary | None:
    """Schemas, channels, statistics and chunk indexes from the summary section.

    Returns None when there is no usable summary (no footer, no summary section,
    or one without statistics or chunk indexes); raises :class:`McapFormatError`
    when the summary section is there but damaged.
    """
    size = len(buf)
    summary_start = footer_summary_start(buf)
    if not summary_start:
        return None
    if not 8 <= summary_start <= size - 37:
        raise McapFormatError(f"the footer's summary offset {summary_start} is outside the file")
    out = Summary({}, {}, [], {}, 0, 0)
    has_stats = has_chunk_index = False
    pos, stop = summary_start, size - 8 - 29
    while pos < stop:
        op, length = REC.unpack_from(buf, pos)
        body = pos + 9
        if body + length > stop:
            raise McapFormatError(f"summary record at byte {pos} runs past the footer")
        c = Cursor(buf, body, body + length)
        if op in DEFINITION_OPS:
            out.add_definition(op, c)
        elif op == OP_CHUNK_INDEX:
            if length < 36:
                raise McapFormatError(f"chunk index at byte {pos} is too short")
            start, end, cstart, _clen, n = _CHUNK_INDEX_HEAD.unpack_from(buf, body)
            if n % 10 or body + 36 + n + 12 > body + length:
                raise McapFormatError(f"chunk index at byte {pos} has an inconsistent length")
            offsets = dict(_MAP_ENTRY.iter_unpack(buf[body + 36:body + 36 + n]))
            c.pos = body + 36 + n + 8  # skip message_index_length
            comp = c.string()
            csize, usize = c.u64(), c.u64()
            records_offset = cstart + 9 + 8 + 8 + 8 + 4 + 4 + len(comp.encode()) + 8
            if records_offset + csize > size or any(not 0 < v < size for v in offsets.values()):
                raise McapFormatError(f"chunk index at byte {pos} points outside the file")
            out.chunks.append(ChunkRef(records_offset, csize, usize, comp, None, start, end, offsets,
                                       crc_offset=cstart + 9 + 24))
            has_chunk_index = True
        elif op == OP_STATISTICS:
            count = c.u64()
            c.u16(), c.u32(), c.u32(), c.u32(), c.u32()
            out.start_time, out.end_time = c.u64(), c.u64()
            n = c.u32()
            stop_map = c.pos + n
            while c.pos < stop_map:
                cid = c.u16()
                out.counts[cid] = c.u64()
            has_stats = count >= 0
        pos = body + length
    if not out.channels or not has_stats or not has_chunk_index and any(out.counts.values()):
        return None  # a summary without what we need: scan the data section instead
    out.chunks.sort(key=lambda ch: ch.records_offset)
    return out


def decompress(chunk: ChunkRef, data: memoryview) -> bytes | memoryview:
    """The chunk's uncompressed records (raises McapFormatError on bad compression or CRC).

    The declared uncompressed size bounds the inflation (see :mod:`.inflate`).
    """
    comp = chunk.compression
    if comp == "":
        if len(data) != chunk.uncompressed_size:
            raise McapFormatError(f"chunk holds {len(data)} bytes, its header says {chunk.uncompressed_size}")
        return data
    if comp not in ("zstd", "lz4"):
        raise McapFormatError(f"unsupported chunk compression {comp!r}")
    try:
        return inflate(comp, data, chunk.uncompressed_size)
    except InflateError as err:
        raise McapFormatError(f"{comp} chunk {err}") from None


def check_crc(chunk: ChunkRef, records: bytes | memoryview) -> None:
    if chunk.crc and zlib.crc32(records) != chunk.crc:
        raise McapFormatError("chunk CRC mismatch")


def chunk_records(buf: memoryview, chunk: ChunkRef, verify: bool) -> bytes | memoryview:
    """Uncompressed records of ``chunk`` (CRC checked when ``verify``)."""
    end = chunk.records_offset + chunk.compressed_size
    if end > len(buf):
        raise McapFormatError("chunk runs past the end of the file")
    records = decompress(chunk, buf[chunk.records_offset:end])
    if verify or chunk.compression:
        if chunk.crc is None:  # read lazily from the chunk header (see ChunkRef)
            at = chunk.crc_offset
            chunk.crc = _U32.unpack_from(buf, at)[0] if 0 <= at and at + 4 <= len(buf) else 0
        check_crc(chunk, records)
    return records


def messages_in(records: bytes | memoryview) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
                                                      list[Schema], list[ChannelRec]]:
    """Walk the records of one chunk: (channel ids, log times, record offsets, data lengths), schemas, channels."""
    cids, times, offs, lens = [], [], [], []
    schemas, channels = [], []
    pos, size = 0, len(records)
    while pos + 9 <= size:
        op, length = REC.unpack_from(records, pos)
        body = pos + 9
        if body + length > size:
            raise McapFormatError(f"record at byte {pos} of the chunk runs past the chunk")
        if op == OP_MESSAGE:
            if length < 22:
                raise McapFormatError(f"message record at byte {pos} is too short")
            cid, _seq, log_time, _pub = MSG_HEAD.unpack_from(records, body)
            cids.append(cid)
            times.append(log_time)
            offs.append(body + 22)
            lens.append(length - 22)
        elif op == OP_SCHEMA:
            schemas.append(parse_schema(Cursor(records, body, body + length)))
        elif op == OP_CHANNEL:
            channels.append(parse_channel(Cursor(records, body, body + length)))
        pos = body + length
    if pos != size:
        raise McapFormatError("chunk ends inside a record header")
    table = (np.asarray(cids, np.int64), np.asarray(times, np.int64), np.asarray(offs, np.int64),
             np.asarray(lens, np.int64))
    return table, schemas, channels


def index_entries(buf: memoryview, chunk: ChunkRef, cid: int) -> tuple[np.ndarray, np.ndarray]:
    """Log times and record offsets (within the chunk's records) of channel ``cid``, from its MessageIndex."""
    at = chunk.index_offsets[cid]
    if at + 15 > len(buf):
        raise McapFormatError(f"message index at byte {at} is past the end of the file")
    op, _length = REC.unpack_from(buf, at)
    if op != OP_MESSAGE_INDEX or _U16.unpack_from(buf, at + 9)[0] != cid:
        raise McapFormatError(f"no message index record of channel {cid} at byte {at}")
    n = _U32.unpack_from(buf, at + 11)[0]
    if n % 16 or at + 15 + n > len(buf):
        raise McapFormatError(f"message index at byte {at} runs past the end of the file")
    entries = np.frombuffer(buf, dtype="<u8", count=n // 8, offset=at + 15).reshape(-1, 2)
    return entries[:, 0].astype(np.int64), entries[:, 1].astype(np.int64)


def batch_index(arr: np.ndarray, chunks: list[ChunkRef], cid: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Log times, absolute record offsets and chunk ends of channel ``cid`` in many uncompressed chunks at once."""
    ats = np.asarray([c.index_offsets[cid] for c in chunks], np.int64)
    if np.any(ats + 15 > len(arr)):
        raise McapFormatError("message index past the end of the file")
    ops = arr[ats]
    chans = values_at(arr, ats + 9, "<u2")
    nbytes = values_at(arr, ats + 11, "<u4")
    if np.any(ops != OP_MESSAGE_INDEX) or np.any(chans != cid) or np.any(nbytes % 16) or np.any(
            ats + 15 + nbytes > len(arr)):
        raise McapFormatError("message index records do not match the chunk index")
    entries = gather_spans(arr, ats + 15, nbytes).view("<u8").reshape(-1, 2).astype(np.int64)
    counts = nbytes // 16
    base = spread([c.records_offset for c in chunks], counts)
    ends = spread([c.records_offset + c.compressed_size for c in chunks], counts)
    return entries[:, 0], entries[:, 1] + base, ends


def locate(arr: np.ndarray, rec: np.ndarray, cid: int, ends: np.ndarray | int) -> tuple[np.ndarray, np.ndarray]:
    """Data offsets and lengths of the message records at ``rec`` in ``arr`` (each must end before ``ends``)."""
    if len(rec) == 0:
        return rec, rec
    if np.any(rec < 0) or np.any(rec + 9 + 22 > ends):
        raise McapFormatError("message index points past the chunk")
    ops = arr[rec]
    head = values_at(arr, rec + 1, "<u8")
    chans = values_at(arr, rec + 9, "<u2")
    if np.any(ops != OP_MESSAGE) or np.any(chans != cid) or np.any(head < 22) or np.any(rec + 9 + head > ends):
        raise McapFormatError("message index does not match the chunk's records")
    return rec + 9 + 22, head - 22


def record_length(arr: np.ndarray, at: np.ndarray, avail: np.ndarray) -> np.ndarray:
    """Bytes of every record at ``at`` of ``arr`` (opcode, length, body) whose first bytes end at ``avail``.

    9 (the opcode and length fields) for a record whose length field is not there; a length that does not fit
    in an int64 comes out negative, which the caller reads as "nothing more to read" (the check fails).
    """
    out = np.full(len(at), 9, np.int64)
    have = at + 9 <= avail
    out[have] += values_at(arr, at[have] + 1, "<u8")
    return out
