"""ROS1 bags (format 2.0) for :mod:`fieldkit.io.readers.raw`, one file or several split ones.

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

import struct
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fieldkit.io.readers._buffers import READ_AHEAD, map_file, prefetch
from fieldkit.io.readers._common import ConnInfo, FileBackend, IndexedFormat, make_source, read_indexed
from fieldkit.io.readers.ros1_records import (
    MAGIC,
    OP_BAG_HEADER,
    OP_CHUNK,
    OP_CHUNK_INFO,
    OP_CONNECTION,
    OP_INDEX,
    BagError,
    Chunk,
    Conn,
    batch_entries,
    chunk_messages,
    decompress_chunk,
    gather_u32,
    index_entries,
    locate_messages,
    read_connection,
    read_record,
    record_length,
    record_op,
    same_layout_fields,
    time_field,
    u32_field,
)
from fieldkit.io.readers.salvage import ros1_recovered, scan_ros1
from fieldkit.io.readers.source import RawSource
from fieldkit.recording.findings import Finding

__all__ = ["open_ros1", "MAGIC"]

_U32 = struct.Struct("<I")

@dataclass
class _Bag:
    path: Path
    conns: dict[int, Conn]
    chunks: list[Chunk]
    findings: list[Finding]


def _map(path: Path) -> memoryview:
    return map_file(path, MAGIC, "is not a ROS1 bag (format 2.0) (it does not start with '#ROSBAG V2.0')")


def _record_starts(buf: memoryview, pos: int) -> list[int]:
    """Offsets of the records from ``pos`` to the end of the file (EOFError if one is cut).

    A record with an empty header (no ``op``) ends the walk: zeros appended to a bag (a
    pre-allocated or padded file) are not hundreds of millions of 8-byte records.
    """
    starts, size, unpack = [], len(buf), _U32.unpack_from
    while pos < size:
        if pos + 4 > size:
            raise EOFError
        hl = unpack(buf, pos)[0]
        if hl == 0:
            break
        if pos + 8 + hl > size:
            raise EOFError
        end = pos + 8 + hl + unpack(buf, pos + 4 + hl)[0]
        if end > size:
            raise EOFError
        starts.append(pos)
        pos = end
    return starts


def _chunk_infos_fast(buf: memoryview, starts: list[int]) -> list[Chunk] | None:
    """Chunk-info records at ``starts``, vectorised when they share one header layout; else None."""
    arr = np.frombuffer(buf, np.uint8)
    at = np.asarray(starts, np.int64)
    f = same_layout_fields(arr, at)
    if f is None or not {"op", "chunk_pos", "start_time", "end_time"} <= f.keys() or f["op"].shape[1] != 1 \
            or np.any(f["op"][:, 0] != OP_CHUNK_INFO) or any(f[k].shape[1] != 8 for k in ("chunk_pos", "start_time",
                                                                                          "end_time")):
        return None
    cpos = np.ascontiguousarray(f["chunk_pos"]).view("<u8")[:, 0].tolist()
    times = [np.ascontiguousarray(f[k]).view("<u4").astype(np.int64) for k in ("start_time", "end_time")]
    start, end = ((t[:, 0] * 1_000_000_000 + t[:, 1]).tolist() for t in times)
    hl = gather_u32(arr, at)
    data, dl = at + 8 + hl, gather_u32(arr, at + 4 + hl)
    return [Chunk(p, "", 0, 0, 0, dict(np.frombuffer(buf, "<u4", count=n // 4, offset=d).reshape(-1, 2).tolist()),
                  a, b) for p, d, n, a, b in zip(cpos, data.tolist(), dl.tolist(), start, end)]


def _read_index(buf: memoryview, index_pos: int) -> tuple[dict[int, Conn], list[Chunk]]:
    conns: dict[int, Conn] = {}
    chunks: list[Chunk] = []
    starts = _record_starts(buf, index_pos)
    for i, pos in enumerate(starts):
        header, data, dl, end = read_record(buf, pos)
        op = record_op(header)
        if op == OP_CONNECTION:
            c = read_connection(buf, header, data, dl)
            conns[c.id] = c
        elif op == OP_CHUNK_INFO:
            if not chunks and (fast := _chunk_infos_fast(buf, starts[i:])) is not None:
                chunks = fast  # the rest of the index: chunk infos of one layout
                break
            counts = dict(np.frombuffer(buf, "<u4", count=dl // 4, offset=data).reshape(-1, 2).tolist())
            cpos = struct.unpack_from("<Q", header["chunk_pos"])[0]
            chunks.append(Chunk(cpos, "", 0, 0, 0, counts, time_field(header["start_time"]),
                                time_field(header["end_time"])))
    if (bad := next((ch.pos for ch in chunks if not 0 < ch.pos < len(buf)), None)) is not None:  # e.g. >= 2**63
        raise BagError(f"a chunk info points to byte {bad}, past the end of the file ({len(buf)} bytes)")
    if not _chunk_layouts_fast(buf, chunks):
        for ch in chunks:
            _chunk_layout(buf, ch)
    return conns, chunks


def _chunk_layout(buf: memoryview, ch: Chunk) -> None:
    """Fill in a chunk's compression, sizes and per-connection index (record by record)."""
    header, data, dl, end = read_record(buf, ch.pos)
    if record_op(header) != OP_CHUNK:
        raise BagError(f"no chunk record at byte {ch.pos}")
    ch.compression, ch.size, ch.data, ch.length = header["compression"].decode(), u32_field(header, "size"), data, dl
    index: dict[int, tuple[int, int]] = {}
    pos = end
    for _ in range(len(ch.counts)):
        header, data, dl, pos = read_record(buf, pos)
        if record_op(header) != OP_INDEX:
            raise BagError(f"chunk at byte {ch.pos} is not followed by its index records")
        n = u32_field(header, "count")
        if 12 * n > dl:
            raise BagError(f"index record at byte {pos} is shorter than its count")
        index[u32_field(header, "conn")] = (data, n)
    ch.index = index


def _u32s(values: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(values).view("<u4")[:, 0].astype(np.int64)


def _chunk_layouts_fast(buf: memoryview, chunks: list[Chunk]) -> bool:
    """:func:`_chunk_layout` for all chunks at once, vectorised over chunks that share header layouts.

    Returns False (nothing changed) when the headers differ in layout or do not fit; the
    caller then reads them record by record, which also names what is wrong.
    """
    if not chunks:
        return True
    arr = np.frombuffer(buf, np.uint8)
    size = len(arr)
    pos = np.asarray([ch.pos for ch in chunks], np.int64)
    prefetch(buf, pos, pos + READ_AHEAD)  # one page per chunk header, read in parallel
    f = same_layout_fields(arr, pos)
    if f is None or not {"op", "compression", "size"} <= f.keys() or f["op"].shape[1] != 1 \
            or f["size"].shape[1] != 4 or np.any(f["op"][:, 0] != OP_CHUNK):
        return False
    comps = f["compression"]
    if np.any(comps != comps[0]):
        return False
    compression = comps[0].tobytes().decode("ascii", "replace")
    hl = gather_u32(arr, pos)
    data = pos + 8 + hl
    dl = gather_u32(arr, pos + 4 + hl)
    if np.any(data + dl > size):
        return False
    usize = _u32s(f["size"])
    nconn = np.asarray([len(ch.counts) for ch in chunks])
    at = data + dl
    span = np.asarray([sum(12 * int(n) + 64 for n in ch.counts.values()) for ch in chunks], np.int64)
    prefetch(buf, at, at + span)  # the index data records that follow every chunk
    index: list[dict[int, tuple[int, int]]] = [{} for _ in chunks]
    for j in range(int(nconn.max())):
        act = np.flatnonzero(nconn > j)
        q = at[act]
        g = same_layout_fields(arr, q)
        if g is None or not {"op", "conn", "count"} <= g.keys() or g["op"].shape[1] != 1 \
                or g["conn"].shape[1] != 4 or g["count"].shape[1] != 4 or np.any(g["op"][:, 0] != OP_INDEX):
            return False
        ihl = gather_u32(arr, q)
        idata = q + 8 + ihl
        idl = gather_u32(arr, q + 4 + ihl)
        conn, count = _u32s(g["conn"]), _u32s(g["count"])
        if np.any(12 * count > idl) or np.any(idata + idl > size):
            return False
        for a, c, n, d in zip(act.tolist(), conn.tolist(), count.tolist(), idata.tolist()):
            index[a][c] = (d, n)
        at[act] = idata + idl
    for ch, d, length, us, idx in zip(chunks, data.tolist(), dl.tolist(), usize.tolist(), index):
        ch.compression, ch.size, ch.data, ch.length, ch.index = compression, us, d, length, idx
    return True


def _recount(buf: memoryview, chunks: list[Chunk], name: str) -> list[Finding]:
    """Walk the chunks whose index records disagree with their chunk-info counts; say so.

    A short index count would otherwise drop the messages it does not list, with nothing
    worse than a ``gap`` in the audit. A walked chunk is read from its records (``table``)
    and its counts are the messages found.
    """
    findings = []
    for ch in chunks:
        index = ch.index or {}
        if all(index.get(cid, (0, -1))[1] == n for cid, n in ch.counts.items()):
            continue
        listed = {cid: index.get(cid, (0, 0))[1] for cid in ch.counts}
        try:
            table = chunk_messages(decompress_chunk(buf, ch))
        except (BagError, KeyError, struct.error) as err:
            findings.append(Finding("warning", "corrupt_chunk", None, f"{name}: chunk at byte {ch.pos}: its index "
                                    f"disagrees with its chunk info and its records cannot be walked ({' '.join(str(err).split())})"))
            continue
        info = sum(int(n) for n in ch.counts.values())
        ch.table = table
        found = dict(zip(*np.unique(table[0], return_counts=True)))
        ch.counts = {int(c): int(n) for c, n in found.items()}
        findings.append(Finding("warning", "index_mismatch", None,
                                f"{name}: chunk at byte {ch.pos}: its index lists {sum(listed.values())} messages, "
                                f"its chunk info {info}, its records hold "
                                f"{len(table[0])}; read from the records"))
    return findings


def _open_bag(path: Path) -> _Bag:
    buf = _map(path)
    try:
        header, _data, _dl, end = read_record(buf, len(MAGIC))
        if record_op(header) != OP_BAG_HEADER:
            raise BagError("first record is not the bag header")
        index_pos = struct.unpack_from("<Q", header["index_pos"])[0]
        chunk_count = u32_field(header, "chunk_count") if "chunk_count" in header else None
    except (EOFError, BagError, KeyError, struct.error):
        return _Bag(path, {}, [], [Finding("warning", "truncated", None,
                                           f"{path.name}: file ends inside the bag header ({len(buf)} bytes); "
                                           "no message could be recovered")])
    problem = None
    if index_pos and index_pos < len(buf):
        try:
            conns, chunks = _read_index(buf, index_pos)
            if chunk_count is None or len(chunks) >= chunk_count:
                return _Bag(path, conns, chunks, _recount(buf, chunks, path.name))
            problem = ("truncated", f"file ends at byte {len(buf)}, inside the index section that starts at byte "
                                    f"{index_pos}: it lists {len(chunks)} of the {chunk_count} chunks (cut short "
                                    "after the last chunk), so the chunks were walked")
        except EOFError:
            problem = ("truncated", f"file ends at byte {len(buf)} inside the index section that starts at byte "
                                    f"{index_pos} (cut short after the last chunk: the index is incomplete, so the "
                                    "chunks were walked)")
        except (BagError, KeyError, struct.error, ValueError) as err:
            problem = ("corrupt_record", f"the index section at byte {index_pos} is damaged "
                                         f"({' '.join(str(err).split()) or type(err).__name__}); the chunks were "
                                         "walked instead")
    conns, chunks, findings = scan_ros1(path, buf, end, index_pos)
    if problem and not any(f.kind == "truncated" for f in findings):
        findings.append(Finding("warning", problem[0], None,
                                f"{path.name}: {problem[1]}; {ros1_recovered(chunks)}"))
    return _Bag(path, conns, chunks, findings)


class _Ros1Chunks(IndexedFormat):
    """ROS1 chunks for :func:`~fieldkit.io.readers._common.read_indexed` (bz2/lz4 chunks are read whole)."""

    errors = (BagError, KeyError)

    def ids(self, chunk: Chunk) -> set[int]:
        return set(chunk.counts)

    def is_mapped(self, chunk: Chunk) -> bool:
        return chunk.compression == "none" and chunk.table is None

    def indexes(self, chunk: Chunk, cid: int) -> bool:
        return cid in (chunk.index or {})

    def span(self, chunk: Chunk) -> tuple[int, int]:
        return chunk.data, chunk.data + chunk.length

    def where(self, chunk: Chunk) -> str:
        return f"chunk at byte {chunk.pos}"

    def records(self, buf: memoryview, chunk: Chunk) -> bytes | memoryview:
        return decompress_chunk(buf, chunk)

    def entries(self, buf: memoryview, chunk: Chunk, cid: int) -> tuple[np.ndarray, np.ndarray]:
        return index_entries(buf, *(chunk.index or {})[cid])

    def batch(self, arr: np.ndarray, chunks: list[Chunk], cid: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return batch_entries(arr, chunks, cid)

    def locate(self, arr: np.ndarray, rec: np.ndarray, cid: int, ends: np.ndarray | int
               ) -> tuple[np.ndarray, np.ndarray]:
        return locate_messages(arr, rec, ends)

    record_length = staticmethod(record_length)


class _Ros1Backend(FileBackend):
    _chunks = _Ros1Chunks()

    def read_file(self, file: _Bag, topic_of: dict[int, str], parts: dict[str, list],
                  findings: dict[str, list[Finding]]) -> None:
        read_indexed(self._chunks, _map(file.path), file.chunks, topic_of, file.path, parts, findings)


def open_ros1(paths: Sequence[Path], fmt: str = "ros1", verify_crc: bool = False) -> RawSource:
    """Open one or several (split) ROS1 bags as one recording.

    ``fmt`` and ``verify_crc`` complete the opener signature of :data:`fieldkit.io.readers.raw.OPENERS`:
    a ROS1 bag has one format and carries no checksums.
    """
    bags = [_open_bag(p) for p in paths]
    conns: list[ConnInfo] = []
    spans: list[tuple[int, int]] = []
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
            spans.append((min(ch.start for ch in bag.chunks), max(ch.end for ch in bag.chunks)))
    return make_source("ros1", paths, conns, spans, findings, lambda keys: _Ros1Backend(bags, keys))
