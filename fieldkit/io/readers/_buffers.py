"""Byte-level helpers over memory-mapped recordings: map, gather, read ahead.

Shared by the record parsers (:mod:`.mcap_records`, :mod:`.ros1_records`) and the
container skeleton in :mod:`._common`; depends on nothing else of fieldkit but the
error type, so every reader module can use it.
"""

from __future__ import annotations

import mmap
from collections.abc import Callable, Sequence
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from fieldkit.errors import RecordingError
from fieldkit.io.readers.payloads import Payloads
from fieldkit.io.readers.source import EXPECTED

__all__ = ["READ_AHEAD", "MERGE_GAP", "WINDOW", "RUN_GAP", "CACHED_SAMPLES", "map_file", "spread", "gather_spans",
           "cached", "prefetch", "release", "runs", "copy_runs", "copied", "values_at"]

#: bytes read ahead from the start of a wanted message record (most analysis messages are smaller)
READ_AHEAD = 4096
#: read-ahead requests closer than this are merged
MERGE_GAP = 32 << 10
#: bytes of a memory map read between two releases of its pages (the reading's resident-memory bound)
WINDOW = 32 << 20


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


def release(buf: memoryview, start: int, end: int) -> None:
    """Drop the pages of ``[start, end)`` of a memory-mapped file from this process (``MADV_DONTNEED``).

    The map is read-only and backed by the file, so nothing is lost: the pages stay in the page cache and a
    later read maps them again. Only the process's resident memory shrinks. Buffers that are not memory maps,
    and platforms without madvise, are left alone.
    """
    mm = buf.obj
    if not isinstance(mm, mmap.mmap) or not hasattr(mmap, "MADV_DONTNEED"):
        return
    lo = max(0, start) // mmap.PAGESIZE * mmap.PAGESIZE
    hi = min(len(mm), end)
    if hi > lo:
        try:
            mm.madvise(mmap.MADV_DONTNEED, lo, hi - lo)
        except (OSError, ValueError, OverflowError):
            return


#: wanted messages closer than this in a buffer are copied as one run, with the bytes between them
RUN_GAP = 1024


def runs(lo: np.ndarray, hi: np.ndarray, gap: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Byte ranges ``[lo[i], hi[i])`` (``lo`` sorted) merged into runs where less than ``gap`` bytes apart.

    Returns each run's start and end, and the run of every range.
    """
    reach = np.maximum.accumulate(hi)
    new = np.r_[True, lo[1:] > reach[:-1] + gap]
    first = np.flatnonzero(new)
    return lo[first], reach[np.r_[first[1:], len(lo)] - 1], np.cumsum(new) - 1


def copy_runs(buf: memoryview | bytes, spans: Sequence[tuple[np.ndarray, np.ndarray]]) -> tuple[bytes, list[np.ndarray]]:
    """The bytes of every ``(offsets, lengths)`` span of ``buf`` copied into one buffer, and their offsets in it.

    Spans are copied in file order as runs (messages less than :data:`RUN_GAP` apart go in one slice, with
    the record headers between them), so a window of interleaved small messages is a few hundred slices,
    not one per message.
    """
    if not spans or not sum(len(o) for o, _ in spans):
        return b"", [np.zeros(len(o), np.int64) for o, _ in spans]
    offs = np.concatenate([np.asarray(o, np.int64) for o, _ in spans])
    lens = np.concatenate([np.asarray(n, np.int64) for _, n in spans])
    order = np.argsort(offs, kind="stable")
    o, n = offs[order], lens[order]
    run_lo, run_hi, run = runs(o, o + n, RUN_GAP)
    pos = np.zeros(len(run_lo), np.int64)
    np.cumsum((run_hi - run_lo)[:-1], out=pos[1:])
    moved = np.empty(len(offs), np.int64)
    moved[order] = pos[run] + o - run_lo[run]
    view = memoryview(buf)
    data = b"".join([view[a:b] for a, b in zip(run_lo.tolist(), run_hi.tolist())])
    cuts = np.cumsum([len(o) for o, _ in spans])[:-1]
    return data, np.split(moved, cuts)


def copied(buf: memoryview | bytes, offsets: np.ndarray, lengths: np.ndarray) -> Payloads:
    """The messages at ``offsets`` (``lengths`` bytes each) of ``buf``, copied into a buffer of their own."""
    data, (moved,) = copy_runs(buf, [(offsets, lengths)])
    return Payloads.spans(data, moved, np.asarray(lengths, np.int64))


def values_at(arr: np.ndarray, at: np.ndarray, dtype: str) -> np.ndarray:
    """The ``dtype`` value (e.g. ``"<u8"``) stored at every byte offset ``at`` of the byte array ``arr``, as int64.

    ``arr`` is seen as one (unaligned) value starting at every byte, so each value is one element copied,
    not a gather of its bytes through an ``(n, size)`` index. Every ``at`` must leave room for a whole value.
    """
    dt = np.dtype(dtype)
    count = len(arr) - dt.itemsize + 1
    if count <= 0:
        return np.zeros(len(at), np.int64)
    return np.ndarray((count,), dt, buffer=arr, strides=(1,))[at].astype(np.int64)


def spread(values: Sequence[int], counts: np.ndarray) -> np.ndarray:
    """``values[i]`` repeated ``counts[i]`` times (a per-chunk offset for each of its messages)."""
    return np.repeat(np.asarray(values, np.int64), counts)


#: spans at least this long on average are copied one slice each, not gathered byte by byte
LONG_SPAN = 64


def gather_spans(arr: np.ndarray, starts: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Concatenated bytes ``arr[s:s+n]`` for every (s, n) of the 1-D byte array ``arr``.

    Short spans are gathered in one vectorised index; long ones (a message index of a thousand entries per
    chunk) are copied a slice each, without an index array of one entry per byte. Raises IndexError for a
    span outside ``arr``, either way.
    """
    starts = np.asarray(starts, np.int64)
    lengths = np.asarray(lengths, np.int64)
    total = int(lengths.sum())
    if total == 0:
        return np.zeros(0, np.uint8)
    if total >= LONG_SPAN * len(starts):
        if np.any(starts < 0) or np.any(lengths < 0) or np.any(starts + lengths > len(arr)):
            raise IndexError("span outside the buffer")
        view = arr.data
        return np.frombuffer(b"".join([view[a:a + n] for a, n in zip(starts.tolist(), lengths.tolist())]), np.uint8)
    first = np.cumsum(lengths) - lengths
    idx = np.repeat(starts - first, lengths) + np.arange(total)
    return arr[idx]


#: more merged ranges than this are read ahead only when a sample of them is not in the page cache
CACHED_SAMPLES = 16


@lru_cache(maxsize=1)
def _mincore() -> Callable[[int, int, Any], int] | None:
    """libc's ``mincore`` through ctypes (which numpy has imported already), or None where there is none."""
    try:
        import ctypes

        fn = ctypes.CDLL(None, use_errno=True).mincore
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_char_p]
    fn.restype = ctypes.c_int
    return fn


def cached(buf: memoryview, offsets: np.ndarray) -> bool:
    """Whether the page at every one of ``offsets`` of a memory-mapped file is in the page cache (``mincore``).

    False whenever it cannot tell: no ``mincore`` (another platform), a buffer that is not a memory map,
    or a kernel that reports only the process's own mapped pages for a file the user may not write
    (Linux 5.2+); such files are then read ahead as before.
    """
    mm = buf.obj
    fn = _mincore()
    if fn is None or not isinstance(mm, mmap.mmap) or not len(offsets):
        return False
    import ctypes

    base = int(np.frombuffer(mm, np.uint8).__array_interface__["data"][0])
    vec = ctypes.create_string_buffer(1)
    page = mmap.PAGESIZE
    for at in np.asarray(offsets, np.int64).tolist():
        if not 0 <= at < len(mm) or fn(base + at // page * page, 1, vec) != 0 or not vec.raw[0] & 1:
            return False
    return True


def prefetch(buf: memoryview, starts: Sequence[int] | np.ndarray, ends: Sequence[int] | np.ndarray,
             gap: int = 0) -> None:
    """Ask the kernel to read the byte ranges ``[starts[i], ends[i])`` of a memory-mapped file ahead.

    ``MADV_WILLNEED`` starts asynchronous reads of just those pages, so on a cold page
    cache the bytes that will be touched arrive in parallel instead of one synchronous
    page fault (and its read-around window) at a time. Ranges closer than ``gap``
    bytes (at least one page) are merged into one request. Platforms without madvise,
    and buffers that are not memory maps, are left alone. When there are more than
    :data:`CACHED_SAMPLES` requests and that many of them, spread over the file, are
    already in the page cache (:func:`cached`: a file just written or read again), none
    is made: on a warm cache they read nothing and cost a system call each (about
    7 000 for the analysis topics of the 1 GB bench files, a tenth of reading them).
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
    run_lo, run_hi, _run = runs(lo[keep][order] // page * page, hi[keep][order], max(gap, page))
    if len(run_lo) > CACHED_SAMPLES:
        pick = np.linspace(0, len(run_lo) - 1, CACHED_SAMPLES).astype(np.int64)
        if cached(buf, np.concatenate([run_lo[pick], run_hi[pick] - 1])):  # first and last page of each
            return
    for start, end in zip(run_lo.tolist(), run_hi.tolist()):
        try:
            mm.madvise(mmap.MADV_WILLNEED, start, end - start)
        except (OSError, ValueError, OverflowError):
            return
