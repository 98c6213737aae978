"""The parts shared by the format readers of :mod:`fieldkit.io.readers.raw`.

One skeleton for indexed containers (:class:`IndexedFormat` + :func:`read_indexed`),
one back end over the files of a recording (:class:`FileBackend`), and the merging of
connections into channels. ``no_gc`` (from :mod:`.source`) and the byte helpers of
:mod:`._buffers` are re-exported here.
"""

from __future__ import annotations

import os
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fieldkit.io.readers._buffers import (
    MERGE_GAP,
    READ_AHEAD,
    copied,
    gather_spans,
    map_file,
    prefetch,
    release,
    spread,
)
from fieldkit.io.readers.inflate import budget
from fieldkit.io.readers.payloads import Payloads
from fieldkit.io.readers.source import (
    Backend,
    Channel,
    RawSource,
    TopicData,
    no_gc,
    normalize_msgtype,
)
from fieldkit.io.readers.windows import locate_one, read_located
from fieldkit.recording.findings import Finding

__all__ = [
    "ConnInfo",
    "merge_channels",
    "collect",
    "gather_spans",
    "no_gc",
    "prefetch",
    "map_file",
    "spread",
    "IndexedFormat",
    "read_indexed",
    "FileBackend",
    "make_source",
    "READ_AHEAD",
    "MERGE_GAP",
]


@dataclass(frozen=True)
class ConnInfo:
    """One connection (ROS1) or channel (MCAP) before merging by topic."""

    key: object
    topic: str
    msgtype: str
    encoding: str
    msgdef: str
    msgdef_format: str
    count: int


def merge_channels(conns: Sequence[ConnInfo]) -> tuple[tuple[Channel, ...], dict[str, list[object]], list[Finding]]:
    """One channel per topic; the connection keys that feed each topic; type-conflict findings.

    When connections of one topic disagree on the type, the type with the most
    messages wins and the others are dropped with a finding.
    """
    by_topic: dict[str, list[ConnInfo]] = {}
    for c in conns:
        by_topic.setdefault(c.topic, []).append(c)
    channels: list[Channel] = []
    keys: dict[str, list[object]] = {}
    findings: list[Finding] = []
    for topic, group in sorted(by_topic.items()):
        counts: dict[str, int] = {}
        for c in group:
            t = normalize_msgtype(c.msgtype)
            counts[t] = counts.get(t, 0) + c.count
        best = max(counts, key=lambda t: (counts[t], t))
        kept = [c for c in group if normalize_msgtype(c.msgtype) == best]
        if len(counts) > 1:
            others = ", ".join(f"{t} ({n} msgs)" for t, n in counts.items() if t != best)
            findings.append(Finding("warning", "type_conflict", topic,
                                    f"topic carries several types; kept {best} ({counts[best]} msgs), dropped {others}"))
        first = next((c for c in kept if c.msgdef), kept[0])
        channels.append(Channel(topic=topic, msgtype=best, encoding=first.encoding, msgdef=first.msgdef,
                                count=sum(c.count for c in kept), msgdef_format=first.msgdef_format if first.msgdef else ""))
        keys[topic] = [c.key for c in kept]
    return tuple(channels), keys, findings


def collect(parts: dict[str, list[tuple[np.ndarray, Sequence]]]) -> dict[str, TopicData]:
    """Concatenate per-topic parts (times, payloads) read from several files or chunks.

    Parts whose payloads are all :class:`~fieldkit.io.readers.payloads.Payloads` stay one
    ``Payloads``; anything else becomes a list.
    """
    out: dict[str, TopicData] = {}
    for topic, chunks in parts.items():
        if not chunks:
            out[topic] = TopicData.empty()
        elif len(chunks) == 1:
            ps = chunks[0][1]
            out[topic] = TopicData(np.asarray(chunks[0][0], np.int64), ps if isinstance(ps, Payloads) else list(ps))
        else:
            times = np.concatenate([np.asarray(t, np.int64) for t, _ in chunks])
            if all(isinstance(ps, Payloads) for _, ps in chunks):
                out[topic] = TopicData(times, Payloads.concat([ps for _, ps in chunks if isinstance(ps, Payloads)]))
            else:
                out[topic] = TopicData(times, [p for _, ps in chunks for p in ps])
    return out




# -- the skeleton of an indexed container (MCAP file, ROS1 bag) ----------------------------------------------

class IndexedFormat(ABC):
    """The format-specific steps of reading an indexed container, for :func:`read_indexed`.

    A container is a list of chunks; a chunk is either *mapped* (uncompressed, with a
    per-channel message index, so its messages are handed out as spans of the file's
    memory map without touching the other bytes) or *whole* (compressed, or salvaged
    with a message ``table``: its records are decompressed and read as one buffer).
    Chunks carry ``table`` (None, or channel ids, log times, record offsets, data lengths).
    """

    #: what a damaged chunk raises while being read
    errors: tuple[type[Exception], ...] = ()

    @abstractmethod
    def ids(self, chunk: Any) -> set[int]:
        """The channel / connection ids with messages in ``chunk``."""

    @abstractmethod
    def is_mapped(self, chunk: Any) -> bool:
        """Whether ``chunk`` is read through its message index as spans of the memory map."""

    @abstractmethod
    def indexes(self, chunk: Any, cid: int) -> bool:
        """Whether a mapped ``chunk`` has a message index for ``cid``."""

    @abstractmethod
    def span(self, chunk: Any) -> tuple[int, int]:
        """File offsets of the start and end of the chunk's (compressed) records."""

    @abstractmethod
    def where(self, chunk: Any) -> str:
        """The chunk in a finding (``"chunk at byte ..."``)."""

    @abstractmethod
    def records(self, buf: memoryview, chunk: Any) -> bytes | memoryview:
        """The decompressed (and checked) records of a whole chunk."""

    @abstractmethod
    def entries(self, buf: memoryview, chunk: Any, cid: int) -> tuple[np.ndarray, np.ndarray]:
        """Log times and record offsets (within the chunk's records) of ``cid``, from its message index."""

    @abstractmethod
    def batch(self, arr: np.ndarray, chunks: list[Any], cid: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Log times, absolute record offsets and chunk ends of ``cid`` over many mapped chunks at once."""

    @abstractmethod
    def locate(self, arr: np.ndarray, rec: np.ndarray, cid: int, ends: np.ndarray | int
               ) -> tuple[np.ndarray, np.ndarray]:
        """Data offsets and lengths of the message records at ``rec`` (each ending before ``ends``)."""

    def whole_read(self, chunk: Any) -> bool:
        """Whether all of the chunk's bytes are read (worth asking the kernel for them ahead)."""
        return not self.is_mapped(chunk)

    def check_mapped(self, buf: memoryview, chunk: Any) -> None:
        """Raise one of :attr:`errors` when a mapped chunk cannot be used (default: nothing to check)."""
        return None

    def prefetch_index(self, buf: memoryview, chunks: list[Any], topic_of: dict[int, str]) -> None:
        """Read ahead the message index records of the mapped ``chunks`` (default: nothing)."""
        return None

    #: ``record_length(arr, at, avail)``: how many bytes each record at ``at`` of ``arr`` needs, read from as
    #: many of its first bytes as are there (up to ``avail``; a lower bound when its length is not among them).
    #: With it, mapped chunks are read with ``preadv`` (:mod:`.windows`); None: from the memory map only.
    record_length: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray] | None = None


def _skip(fmt: IndexedFormat, findings: dict[str, list[Finding]], topic: str, name: str, chunk: Any,
          err: Exception) -> None:
    findings[topic].append(Finding("warning", "corrupt_chunk", topic, f"{name}: {fmt.where(chunk)} skipped: {err}"))


def read_indexed(fmt: IndexedFormat, buf: memoryview, chunks: Sequence[Any], topic_of: dict[int, str], path: Path,
                 parts: dict[str, list], findings: dict[str, list[Finding]]) -> None:
    """Append the wanted channels' (times, payloads) of one container (the file ``path``, mapped as ``buf``) to ``parts``.

    Whole chunks are decompressed (and checked) one by one. Messages in mapped
    chunks are located for the whole file at once through their message indexes
    and read window by window (:mod:`.windows`), so their chunks' other bytes are
    never touched. A damaged chunk is skipped with a ``corrupt_chunk`` finding in
    ``findings``, naming the file.
    """
    name = path.name
    arr = np.frombuffer(buf, np.uint8)
    wanted = [c for c in chunks if fmt.ids(c) & topic_of.keys()]
    whole = [fmt.span(c) for c in wanted if fmt.whole_read(c)]
    prefetch(buf, [s for s, _ in whole], [e for _, e in whole])
    fmt.prefetch_index(buf, [c for c in wanted if fmt.is_mapped(c)], topic_of)
    mapped: dict[int, list[Any]] = {cid: [] for cid in topic_of}
    left = budget(len(buf))
    for chunk in wanted:
        ids = sorted(fmt.ids(chunk) & topic_of.keys())
        try:
            if fmt.is_mapped(chunk):
                fmt.check_mapped(buf, chunk)
                for cid in ids:
                    if fmt.indexes(chunk, cid):
                        mapped[cid].append(chunk)
                continue
            records = fmt.records(buf, chunk)
            if records is not buf and not isinstance(records, memoryview):
                left -= len(records)
                if left < 0:
                    del records
                    raise fmt.errors[0](f"the file's chunks inflate to more than {budget(len(buf))} bytes in all "
                                        "(a decompression bomb?); not inflated")
            view, carr = memoryview(records), np.frombuffer(records, np.uint8)
            for cid in ids:
                if chunk.table is not None:
                    sel = chunk.table[0] == cid
                    times, offs, lens = chunk.table[1][sel], chunk.table[2][sel], chunk.table[3][sel]
                else:
                    times, rec = fmt.entries(buf, chunk, cid)
                    offs, lens = fmt.locate(carr, rec, cid, len(carr))
                # the wanted messages copied out, so the inflated chunk is freed and its file pages released
                parts[topic_of[cid]].append((times, copied(view, offs, lens) if records is not buf
                                             else Payloads.spans(view, offs, lens)))
            del view, carr, records
            release(buf, *fmt.span(chunk))
        except fmt.errors as err:
            for cid in ids:
                _skip(fmt, findings, topic_of[cid], name, chunk, err)
    if not any(mapped.values()):
        return
    fd = None
    if fmt.record_length is not None:
        try:
            fd = os.open(path, os.O_RDONLY | getattr(os, "O_CLOEXEC", 0))
        except OSError:
            fd = None  # read from the map
    try:
        _read_mapped(fmt, buf, arr, mapped, topic_of, name, parts, findings, fd)
    finally:
        if fd is not None:
            os.close(fd)


def _read_mapped(fmt: IndexedFormat, buf: memoryview, arr: np.ndarray, mapped: dict[int, list[Any]],
                 topic_of: dict[int, str], name: str, parts: dict[str, list],
                 findings: dict[str, list[Finding]], fd: int | None) -> None:
    """The messages of the mapped chunks, one batch per channel; on damage, find and skip the bad chunks."""
    first: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    for cid, chunks in mapped.items():
        if chunks:
            try:
                first[cid] = fmt.batch(arr, chunks, cid)
            except fmt.errors:
                pass  # found and reported chunk by chunk below
    if first:
        rec = np.concatenate([f[1] for f in first.values()])
        prefetch(buf, rec, rec + READ_AHEAD, gap=MERGE_GAP)  # only the pages of the wanted messages
        if fd is not None:  # the messages are read, not mapped: the index records' pages are done with
            release(buf, 0, len(buf))
    together = read_located(fmt, buf, arr, first, fd)
    for cid, chunks in mapped.items():
        if cid in together:
            parts[topic_of[cid]].append(together[cid])
            continue
        while chunks:  # not located with the others (damage, or not a memory map): one channel at a time
            try:
                times, rec, ends = first.pop(cid) if cid in first else fmt.batch(arr, chunks, cid)
                payloads = locate_one(fmt, buf, arr, rec, cid, ends, fd)
            except fmt.errors:
                kept = []
                for chunk in chunks:  # find the damaged chunk(s)
                    try:
                        start, end = fmt.span(chunk)
                        fmt.locate(arr, fmt.entries(buf, chunk, cid)[1] + start, cid, end)
                        kept.append(chunk)
                    except fmt.errors as err:
                        _skip(fmt, findings, topic_of[cid], name, chunk, err)
                if len(kept) == len(chunks):  # no single chunk is at fault: report instead of guessing
                    for chunk in chunks:
                        _skip(fmt, findings, topic_of[cid], name, chunk, fmt.errors[0]("inconsistent message index"))
                    break
                chunks = kept
                continue
            parts[topic_of[cid]].append((times, payloads))
            break


class FileBackend(ABC):
    """A :class:`~fieldkit.io.readers.source.RawSource` back end over the files of one recording.

    ``keys`` maps each topic to the ``(file index, channel id)`` pairs that feed it
    (from :func:`merge_channels`); a subclass reads the wanted channels of one file.
    """

    def __init__(self, files: Sequence[Any], keys: dict[str, list[Any]]) -> None:
        self.files = list(files)
        self.keys = keys

    @abstractmethod
    def read_file(self, file: Any, topic_of: dict[int, str], parts: dict[str, list],
                  findings: dict[str, list[Finding]]) -> None:
        """Append ``(times, payloads)`` of the channels ``topic_of`` of ``file`` to ``parts``."""

    def read(self, topics: Sequence[str]) -> dict[str, TopicData]:
        parts: dict[str, list[tuple[np.ndarray, Sequence]]] = {t: [] for t in topics}
        findings: dict[str, list[Finding]] = {t: [] for t in topics}
        for i, file in enumerate(self.files):
            topic_of = {cid: t for t in topics for (fi, cid) in self.keys[t] if fi == i}
            if topic_of:
                self.read_file(file, topic_of, parts, findings)
        got = collect(parts)
        return {t: got[t]._replace(findings=findings[t]) for t in topics}


def make_source(fmt: str, paths: Sequence[Path], conns: Sequence[ConnInfo], spans: Sequence[tuple[int, int]],
                findings: Sequence[Finding], backend: Callable[[dict[str, list[Any]]], Backend]) -> RawSource:
    """The :class:`RawSource` of merged connections: ``spans`` are the (start, end) log times of non-empty files,
    ``backend(keys)`` builds the back end from the connection keys of every topic."""
    channels, keys, more = merge_channels(conns)
    return RawSource(format=fmt, paths=tuple(paths), channels=channels,
                     start_ns=min((s for s, _ in spans), default=0), end_ns=max((e for _, e in spans), default=0),
                     findings=tuple(findings) + tuple(more), _backend=backend(keys))
