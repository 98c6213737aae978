"""Byte-level helpers over memory-mapped recordings: map, gather, read ahead.

Shared by the record parsers (:mod:`.mcap_records`, :mod:`.ros1_records`) and the
container skeleton in :mod:`._common`; depends on nothing else of fieldkit but the
error type, so every reader module can use it.
"""

from __future__ import annotations

import mmap
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from fieldkit.errors import RecordingError
from fieldkit.io.readers.source import EXPECTED

__all__ = ["READ_AHEAD", "MERGE_GAP", "map_file", "spread", "gather_spans", "prefetch"]

#: bytes read ahead from the start of a wanted message record (most analysis messages are smaller)
READ_AHEAD = 4096
#: read-ahead requests closer than this are merged
MERGE_GAP = 32 << 10


def map_file(path: Path, magic: bytes, not_this: str) -> memoryview:
    """A read-only memory map of ``path`` that starts with ``magic``.

    Raises:
        RecordingError: the file is empty, unreadable, or does not start with ``magic``
            (the message says ``"<path> <not_this>; <what fieldkit expected>"``).
    """
    try:
        with path.open("rb") as fh:
            if fh.seek(0, 2) == 0:
                raise RecordingError(f"{path} is empty (0 bytes); {EXPECTED}")
            buf = memoryview(mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ))
    except OSError as err:
        raise RecordingError(f"{path}: cannot be read ({err.strerror}); {EXPECTED}") from None
    if bytes(buf[:len(magic)]) != magic:
        raise RecordingError(f"{path} {not_this}; {EXPECTED}")
    return buf


def spread(values: Sequence[int], counts: np.ndarray) -> np.ndarray:
    """``values[i]`` repeated ``counts[i]`` times (a per-chunk offset for each of its messages)."""
    return np.repeat(np.asarray(values, np.int64), counts)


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
