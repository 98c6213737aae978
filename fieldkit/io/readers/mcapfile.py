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

import mmap
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from fieldkit.errors import RecordingError
from fieldkit.io.readers._common import ConnInfo, collect, merge_channels, prefetch
from fieldkit.io.readers.mcap_records import (
    MAGIC,
    ChunkRef,
    McapFormatError,
    Summary,
    batch_index,
    chunk_records,
    index_entries,
    locate,
)
from fieldkit.io.readers.payloads import Payloads
from fieldkit.io.readers.source import EXPECTED, RawSource, TopicData
from fieldkit.io.findings import Finding
from fieldkit.io.readers.salvage import index_mcap

__all__ = ["open_mcap"]

_PAGE = 4096  # bytes read ahead from the start of a wanted message record (most analysis messages are smaller)
_MERGE_GAP = 32 << 10  # read-ahead requests closer than this are merged
_SCHEMA_FORMATS = {"ros2msg": "msg", "ros1msg": "msg", "ros2idl": "idl", "jsonschema": "jsonschema"}


def _encoding(enc: str) -> str:
    return enc.lower()


def _map(path: Path) -> memoryview:
    try:
        with path.open("rb") as fh:
            if fh.seek(0, 2) == 0:
                raise RecordingError(f"{path} is empty (0 bytes); {EXPECTED}")
            mm = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
    except OSError as err:
        raise RecordingError(f"{path}: cannot be read ({err.strerror}); {EXPECTED}") from None
    buf = memoryview(mm)
    if bytes(buf[:8]) != MAGIC:
        raise RecordingError(f"{path} is not an MCAP file (it does not start with the MCAP magic bytes); {EXPECTED}")
    return buf


class _McapBackend:
    def __init__(self, paths: Sequence[Path], summaries: list[Summary], keys: dict[str, list[object]],
                 verify_crc: bool) -> None:
        self.paths = list(paths)
        self.summaries = summaries
        self.keys = keys
        self.verify_crc = verify_crc

    def read(self, topics: Sequence[str]) -> dict[str, TopicData]:
        parts: dict[str, list[tuple[np.ndarray, list]]] = {t: [] for t in topics}
        findings: dict[str, list[Finding]] = {t: [] for t in topics}
        for i, (path, summ) in enumerate(zip(self.paths, self.summaries)):
            topic_of = {cid: t for t in topics for (fi, cid) in self.keys[t] if fi == i}
            if topic_of:
                _read_file(path, summ, topic_of, self.verify_crc, parts, findings)
        got = collect(parts)
        return {t: got[t]._replace(findings=findings[t]) for t in topics}


def _skip(findings: dict[str, list[Finding]], topic: str, path: Path, chunk: ChunkRef, err: Exception) -> None:
    findings[topic].append(Finding("warning", "corrupt_chunk", topic,
                                   f"{path.name}: chunk at byte {chunk.records_offset} (log time {chunk.start_time}.."
                                   f"{chunk.end_time} ns) skipped: {err}"))


def _read_file(path: Path, summ: Summary, topic_of: dict[int, str], verify_crc: bool,
               parts: dict[str, list], findings: dict[str, list[Finding]]) -> None:
    """Append the wanted channels' (times, payloads) of one file to ``parts``.

    Compressed chunks are decompressed (and CRC-checked) one by one. Messages in
    uncompressed indexed chunks are located for the whole file at once, as offsets
    into the memory map, so their chunks' other bytes are never touched (their CRC is
    checked only with ``verify_crc``, which reads every byte of those chunks).
    """
    buf = _map(path)
    arr = np.frombuffer(buf, np.uint8)
    wanted = [c for c in summ.chunks if c.channel_ids & topic_of.keys()]
    whole = [c for c in wanted if c.compression or c.table is not None or verify_crc]
    prefetch(buf, [c.records_offset for c in whole], [c.records_offset + c.compressed_size for c in whole])
    at = np.asarray([c.index_offsets[cid] for c in wanted if not (c.compression or c.table is not None)
                     for cid in topic_of if cid in c.index_offsets], np.int64)
    prefetch(buf, at, at + _PAGE)  # message index records first: they say which pages hold the messages
    mapped: dict[int, list[ChunkRef]] = {cid: [] for cid in topic_of}
    for chunk in summ.chunks:
        ids = sorted(chunk.channel_ids & topic_of.keys())
        if not ids:
            continue
        try:
            if not chunk.compression and chunk.table is None:
                if chunk.records_offset + chunk.compressed_size > len(buf):
                    raise McapFormatError("chunk runs past the end of the file")
                if verify_crc:
                    chunk_records(buf, chunk, verify=True)
                for cid in ids:
                    if cid in chunk.index_offsets:
                        mapped[cid].append(chunk)
                continue
            records = chunk_records(buf, chunk, verify=True)
            view, carr = memoryview(records), np.frombuffer(records, np.uint8)
            for cid in ids:
                if chunk.table is not None:
                    sel = chunk.table[0] == cid
                    times, offs, lens = chunk.table[1][sel], chunk.table[2][sel], chunk.table[3][sel]
                else:
                    times, rec = index_entries(buf, chunk, cid)
                    offs, lens = locate(carr, rec, cid, len(carr))
                parts[topic_of[cid]].append((times, Payloads.spans(view, offs, lens)))
        except McapFormatError as err:
            for cid in ids:
                _skip(findings, topic_of[cid], path, chunk, err)
    first: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    for cid, chunks in mapped.items():
        if chunks:
            try:
                first[cid] = batch_index(arr, chunks, cid)
            except McapFormatError:
                pass  # found and reported chunk by chunk below
    if first:
        rec = np.concatenate([f[1] for f in first.values()])
        prefetch(buf, rec, rec + _PAGE, gap=_MERGE_GAP)  # only the pages of the wanted messages
    for cid, chunks in mapped.items():
        while chunks:
            try:
                times, rec, ends = first.pop(cid) if cid in first else batch_index(arr, chunks, cid)
                offs, lens = locate(arr, rec, cid, ends)
            except McapFormatError:
                kept = []
                for chunk in chunks:  # find the damaged chunk(s)
                    try:
                        times, rec = index_entries(buf, chunk, cid)
                        locate(arr, rec + chunk.records_offset, cid, chunk.records_offset + chunk.compressed_size)
                        kept.append(chunk)
                    except McapFormatError as err:
                        _skip(findings, topic_of[cid], path, chunk, err)
                if len(kept) == len(chunks):  # no single chunk is at fault: report instead of guessing
                    for chunk in chunks:
                        _skip(findings, topic_of[cid], path, chunk, McapFormatError("inconsistent message index"))
                    break
                chunks = kept
                continue
            parts[topic_of[cid]].append((times, Payloads.spans(buf, offs, lens)))
            break
    if summ.loose is not None:
        cids, times, offs, lens = summ.loose
        for cid, topic in topic_of.items():
            sel = cids == cid
            if sel.any():
                parts[topic].append((times[sel], Payloads.spans(buf, offs[sel], lens[sel])))


def open_mcap(paths: Sequence[Path], fmt: str = "mcap", verify_crc: bool = False) -> RawSource:
    """Open one or several MCAP files as one recording (``fmt`` "mcap" or "rosbag2-mcap").

    ``verify_crc`` also checks the CRC of uncompressed indexed chunks, which reads all
    their bytes (compressed chunks and walked files are always checked).
    """
    conns: list[ConnInfo] = []
    summaries: list[Summary] = []
    findings: list[Finding] = []
    starts, ends = [], []
    for i, path in enumerate(paths):
        buf = _map(path)
        summ, more = index_mcap(path, buf)
        findings.extend(more)
        summaries.append(summ)
        for cid, ch in summ.channels.items():
            schema = summ.schemas.get(ch.schema_id)
            text = schema.data.decode("utf-8", "replace") if schema else ""
            sfmt = _SCHEMA_FORMATS.get(schema.encoding, schema.encoding) if schema else ""
            name = schema.name if schema else ""
            conns.append(ConnInfo((i, cid), ch.topic, name, _encoding(ch.message_encoding), text, sfmt,
                                  int(summ.counts.get(cid, 0))))
        if sum(summ.counts.values()):
            starts.append(summ.start_time)
            ends.append(summ.end_time)
        del buf
    channels, keys, more = merge_channels(conns)
    return RawSource(format=fmt, paths=tuple(paths), channels=channels,
                     start_ns=min(starts, default=0), end_ns=max(ends, default=0),
                     findings=tuple(findings + more), _backend=_McapBackend(paths, summaries, keys, verify_crc))
