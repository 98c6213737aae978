"""Helpers shared by the format readers of :mod:`fieldkit.io.readers.raw`.

``no_gc`` lives in :mod:`.source` (``RawSource.read`` uses it) and is re-exported here.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fieldkit.io.readers.source import Channel, TopicData, no_gc, normalize_msgtype
from fieldkit.io.findings import Finding

__all__ = ["ConnInfo", "merge_channels", "collect", "gather_spans", "no_gc", "prefetch"]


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
    from fieldkit.io.readers.payloads import Payloads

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
                out[topic] = TopicData(times, Payloads.concat([ps for _, ps in chunks]))
            else:
                out[topic] = TopicData(times, [p for _, ps in chunks for p in ps])
    return out


def gather_spans(arr: np.ndarray, starts: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Concatenated bytes ``arr[s:s+n]`` for every (s, n), in one vectorised gather (for small spans)."""
    starts = np.asarray(starts, np.int64)
    lengths = np.asarray(lengths, np.int64)
    total = int(lengths.sum())
    if total == 0:
        return np.zeros(0, np.uint8)
    first = np.cumsum(lengths) - lengths
    idx = np.repeat(starts - first, lengths) + np.arange(total)
    return arr[idx]


def prefetch(buf: memoryview, starts: Sequence[int] | np.ndarray, ends: Sequence[int] | np.ndarray,
             gap: int = 0) -> None:
    """Ask the kernel to read the byte ranges ``[starts[i], ends[i])`` of a memory-mapped file ahead.

    ``MADV_WILLNEED`` starts asynchronous reads of just those pages, so on a cold page
    cache the bytes that will be touched arrive in parallel instead of one synchronous
    page fault (and its read-around window) at a time. Ranges closer than ``gap``
    bytes (at least one page) are merged into one request. Platforms without madvise,
    and buffers that are not memory maps, are left alone.
    """
    import mmap

    mm = buf.obj
    if not isinstance(mm, mmap.mmap) or not hasattr(mm, "madvise") or not len(starts):
        return
    page = mmap.PAGESIZE
    size = len(mm)
    lo = np.clip(np.asarray(starts, np.int64), 0, size)
    hi = np.clip(np.asarray(ends, np.int64), 0, size)
    keep = hi > lo
    if not keep.any():
        return
    order = np.argsort(lo[keep], kind="stable")
    lo, hi = lo[keep][order] // page * page, hi[keep][order]
    reach = np.maximum.accumulate(hi)
    new = np.r_[True, lo[1:] > reach[:-1] + max(gap, page)]
    first = np.flatnonzero(new)
    last = np.r_[first[1:], len(lo)] - 1
    for start, end in zip(lo[first].tolist(), reach[last].tolist()):
        try:
            mm.madvise(mmap.MADV_WILLNEED, start, end - start)
        except (OSError, ValueError, OverflowError):
            return
