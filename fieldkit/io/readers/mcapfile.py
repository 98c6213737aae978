"""MCAP files (bare, or the storage of a rosbag2 directory) for :mod:`fieldkit.io.readers.raw`.

Profiles ``ros2`` (cdr + ros2msg/ros2idl schemas), ``ros1`` (ros1 +
ros1msg) and JSON channels (``json`` + jsonschema) are read; other message
encodings are listed with a finding and cannot be decoded.

Indexed files are read through their summary: only chunks holding a wanted
channel are visited, messages are located through the chunk's message
indexes and handed out as memoryviews of a memory map, so uncompressed bytes
of other topics are never read. Files without a usable summary (a recorder
that died, a streaming writer) are walked record by record
(:func:`fieldkit.io.readers.salvage.scan_mcap`) and read up to the last
complete chunk, with a ``truncated`` finding; a chunk whose CRC or
compression is bad is skipped with a ``corrupt_chunk`` finding.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from fieldkit.io.readers._buffers import READ_AHEAD, map_file, prefetch
from fieldkit.io.readers._common import ConnInfo, FileBackend, IndexedFormat, make_source, read_indexed
from fieldkit.io.readers.mcap_records import (
    MAGIC,
    SUMMARY_ERRORS,
    ChunkRef,
    McapFormatError,
    Summary,
    batch_index,
    chunk_records,
    index_entries,
    locate,
    read_summary,
    record_length,
)
from fieldkit.io.readers.payloads import Payloads
from fieldkit.io.readers.source import RawSource
from fieldkit.recording.findings import Finding

__all__ = ["open_mcap"]

_SCHEMA_FORMATS = {"ros2msg": "msg", "ros1msg": "msg", "ros2idl": "idl", "jsonschema": "jsonschema"}


def _map(path: Path) -> memoryview:
    return map_file(path, MAGIC, "is not an MCAP file (it does not start with the MCAP magic bytes)")


class _McapChunks(IndexedFormat):
    """MCAP chunks for :func:`~fieldkit.io.readers._common.read_indexed`.

    Compressed chunks are decompressed and CRC-checked one by one; the CRC of an
    uncompressed indexed chunk is checked only with ``verify_crc``, which reads every
    byte of those chunks.
    """

    errors = (McapFormatError,)

    def __init__(self, verify_crc: bool) -> None:
        self.verify_crc = verify_crc

    def ids(self, chunk: ChunkRef) -> set[int]:
        return chunk.channel_ids

    def is_mapped(self, chunk: ChunkRef) -> bool:
        return not chunk.compression and chunk.table is None

    def indexes(self, chunk: ChunkRef, cid: int) -> bool:
        return cid in chunk.index_offsets

    def span(self, chunk: ChunkRef) -> tuple[int, int]:
        return chunk.records_offset, chunk.records_offset + chunk.compressed_size

    def where(self, chunk: ChunkRef) -> str:
        return f"chunk at byte {chunk.records_offset} (log time {chunk.start_time}..{chunk.end_time} ns)"

    def records(self, buf: memoryview, chunk: ChunkRef) -> bytes | memoryview:
        return chunk_records(buf, chunk, verify=True)

    def entries(self, buf: memoryview, chunk: ChunkRef, cid: int) -> tuple[np.ndarray, np.ndarray]:
        return index_entries(buf, chunk, cid)

    def batch(self, arr: np.ndarray, chunks: list[ChunkRef], cid: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return batch_index(arr, chunks, cid)

    def locate(self, arr: np.ndarray, rec: np.ndarray, cid: int, ends: np.ndarray | int
               ) -> tuple[np.ndarray, np.ndarray]:
        return locate(arr, rec, cid, ends)

    record_length = staticmethod(record_length)

    def whole_read(self, chunk: ChunkRef) -> bool:
        return self.verify_crc or not self.is_mapped(chunk)

    def check_mapped(self, buf: memoryview, chunk: ChunkRef) -> None:
        if chunk.records_offset + chunk.compressed_size > len(buf):
            raise McapFormatError("chunk runs past the end of the file")
        if self.verify_crc:
            chunk_records(buf, chunk, verify=True)

    def prefetch_index(self, buf: memoryview, chunks: list[ChunkRef], topic_of: dict[int, str]) -> None:
        at = np.asarray([c.index_offsets[cid] for c in chunks for cid in topic_of if cid in c.index_offsets], np.int64)
        prefetch(buf, at, at + READ_AHEAD)  # message index records first: they say which pages hold the messages


class _McapBackend(FileBackend):
    def __init__(self, paths: Sequence[Path], summaries: list[Summary], keys: dict[str, list[object]],
                 verify_crc: bool) -> None:
        super().__init__(list(zip(paths, summaries)), keys)
        self.chunks = _McapChunks(verify_crc)

    def read_file(self, file: tuple[Path, Summary], topic_of: dict[int, str], parts: dict[str, list],
                  findings: dict[str, list[Finding]]) -> None:
        path, summ = file
        buf = _map(path)
        read_indexed(self.chunks, buf, summ.chunks, topic_of, path, parts, findings)
        if summ.loose is not None:
            cids, times, offs, lens = summ.loose
            for cid, topic in topic_of.items():
                sel = cids == cid
                if sel.any():
                    parts[topic].append((times[sel], Payloads.spans(buf, offs[sel], lens[sel])))


def _index(path: Path, buf: memoryview) -> tuple[Summary, list[Finding]]:
    """The file's summary, read from its index or, when that is missing or damaged, by walking its records
    (:func:`~fieldkit.io.readers.salvage.walk_mcap`, whose module is imported only for such a file)."""
    try:
        summary, damage = read_summary(buf), ""
    except SUMMARY_ERRORS as err:  # damaged: walk instead
        summary, damage = None, " ".join(str(err).split()) or type(err).__name__
    if summary is not None:
        return summary, []
    from fieldkit.io.readers.salvage import walk_mcap

    return walk_mcap(path, buf, damage)


def open_mcap(paths: Sequence[Path], fmt: str = "mcap", verify_crc: bool = False) -> RawSource:
    """Open one or several MCAP files as one recording (``fmt`` "mcap" or "rosbag2-mcap").

    ``verify_crc`` also checks the CRC of uncompressed indexed chunks, which reads all
    their bytes (compressed chunks and walked files are always checked).
    """
    conns: list[ConnInfo] = []
    summaries: list[Summary] = []
    findings: list[Finding] = []
    spans: list[tuple[int, int]] = []
    for i, path in enumerate(paths):
        buf = _map(path)
        summ, more = _index(path, buf)
        findings.extend(more)
        summaries.append(summ)
        for cid, ch in summ.channels.items():
            schema = summ.schemas.get(ch.schema_id)
            text = schema.data.decode("utf-8", "replace") if schema else ""
            sfmt = _SCHEMA_FORMATS.get(schema.encoding, schema.encoding) if schema else ""
            name = schema.name if schema else ""
            conns.append(ConnInfo((i, cid), ch.topic, name, ch.message_encoding.lower(), text, sfmt,
                                  int(summ.counts.get(cid, 0))))
        if sum(summ.counts.values()):
            spans.append((summ.start_time, summ.end_time))
        del buf
    return make_source(fmt, paths, conns, spans, findings,
                       lambda keys: _McapBackend(paths, summaries, keys, verify_crc))
