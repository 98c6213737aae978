"""Serialized messages as spans of a few large buffers.

A topic read from an indexed MCAP file or ROS1 bag is, byte-wise, a list of
``(offset, length)`` spans of one memory map (or of a few decompressed
chunks). :class:`Payloads` keeps exactly that — buffers plus three integer
arrays — instead of one ``memoryview`` object per message, which for a 10-minute
log at 100 Hz means hundreds of thousands of Python objects built, sorted and
joined again before bulk decoding.

It behaves like a read-only list of ``memoryview`` payloads (``len``, indexing,
iteration), so every consumer that wants one message at a time still works,
and it offers :meth:`Payloads.rows`: all messages of one length copied into an
``(n, length)`` byte matrix by one numpy gather per buffer (a sliding-window
view of the buffer indexed by the message offsets), without a Python-level
loop over the messages.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

__all__ = ["Payloads", "payload_lengths", "payload_rows"]


class Payloads(Sequence):
    """Read-only sequence of message payloads stored as spans of buffers.

    Args:
        buffers: Byte buffers (``memoryview``/``bytes``/``mmap`` views), each one
            contiguous and one-dimensional.
        which: Index into ``buffers`` of every message.
        offsets: Start of every message in its buffer.
        lengths: Length of every message in bytes.
    """

    __slots__ = ("_buffers", "_arrays", "_which", "_offsets", "_lengths")

    def __init__(self, buffers: Sequence[memoryview | bytes], which: np.ndarray, offsets: np.ndarray,
                 lengths: np.ndarray) -> None:
        self._buffers = [b if isinstance(b, memoryview) else memoryview(b) for b in buffers]
        self._arrays: list[np.ndarray | None] = [None] * len(self._buffers)
        self._which = np.asarray(which, np.int64)
        self._offsets = np.asarray(offsets, np.int64)
        self._lengths = np.asarray(lengths, np.int64)
        if not len(self._which) == len(self._offsets) == len(self._lengths):
            raise ValueError("which, offsets and lengths must have one entry per message")

    @classmethod
    def spans(cls, buffer: memoryview | bytes, offsets: np.ndarray, lengths: np.ndarray) -> Payloads:
        """Messages at ``offsets`` (``lengths`` bytes each) of one buffer."""
        offsets = np.asarray(offsets, np.int64)
        return cls([buffer], np.zeros(len(offsets), np.int64), offsets, lengths)

    @classmethod
    def concat(cls, parts: Sequence[Payloads]) -> Payloads:
        """One sequence of the messages of ``parts``, in order."""
        if len(parts) == 1:
            return parts[0]
        buffers: list[memoryview] = []
        which = []
        for p in parts:
            which.append(p._which + len(buffers))
            buffers.extend(p._buffers)
        return cls(buffers, np.concatenate(which) if which else np.zeros(0, np.int64),
                   np.concatenate([p._offsets for p in parts]) if parts else np.zeros(0, np.int64),
                   np.concatenate([p._lengths for p in parts]) if parts else np.zeros(0, np.int64))

    @property
    def lengths(self) -> np.ndarray:
        """Length of every message in bytes (int64)."""
        return self._lengths

    def __len__(self) -> int:
        return len(self._lengths)

    def __getitem__(self, key: Any) -> Any:
        if isinstance(key, (int, np.integer)):
            i = int(key)
            if i < 0:
                i += len(self)
            if not 0 <= i < len(self):
                raise IndexError("payload index out of range")
            o = int(self._offsets[i])
            return self._buffers[int(self._which[i])][o:o + int(self._lengths[i])]
        return self.take(np.arange(len(self))[key])

    def __iter__(self) -> Iterator[memoryview]:
        bufs = self._buffers
        for w, o, n in zip(self._which.tolist(), self._offsets.tolist(), self._lengths.tolist()):
            yield bufs[w][o:o + n]

    def take(self, index: np.ndarray) -> Payloads:
        """The messages at ``index`` (an integer array), in that order."""
        index = np.asarray(index, np.int64)
        return Payloads(self._buffers, self._which[index], self._offsets[index], self._lengths[index])

    def _array(self, w: int) -> np.ndarray:
        arr = self._arrays[w]
        if arr is None:
            arr = self._arrays[w] = np.frombuffer(self._buffers[w], np.uint8)
        return arr

    def rows(self, index: np.ndarray, length: int) -> np.ndarray:
        """The messages at ``index`` — all ``length`` bytes long — as a ``(len(index), length)`` uint8 matrix.

        Read-only, and without a copy, when the messages are the whole of one buffer in order (a channel
        read as one matrix, :mod:`fieldkit.io.readers.windows`); else a copy.
        """
        index = np.asarray(index, np.int64)
        if not len(index) or not length:
            return np.empty((len(index), length), np.uint8)
        which = self._which[index]
        offsets = self._offsets[index]
        item = np.dtype((np.void, length))
        if len(self._buffers) == 1 or np.all(which == which[0]):
            arr = self._array(int(which[0]))
            if len(arr) == len(index) * length and offsets[0] == 0 and bool(np.all(np.diff(offsets) == length)):
                whole = arr.reshape(len(index), length)  # the buffer is these rows, in this order: no copy
                whole.flags.writeable = False
                return whole
            return self._items(int(which[0]), item)[offsets].view(np.uint8).reshape(len(index), length)
        out = np.empty((len(index), length), np.uint8)
        out_items = out.view(item).reshape(len(index))
        rows = np.argsort(which, kind="stable")  # messages grouped by buffer (e.g. one window or chunk each)
        cuts = np.flatnonzero(np.diff(which[rows])) + 1
        for lo, hi in zip(np.r_[0, cuts].tolist(), np.r_[cuts, len(rows)].tolist()):
            sel = rows[lo:hi]
            out_items[sel] = self._items(int(which[sel[0]]), item)[offsets[sel]]
        return out

    def _items(self, w: int, item: np.dtype) -> np.ndarray:
        """Buffer ``w`` seen as one ``item``-sized element starting at every byte: element ``o`` is the message at ``o``.

        Indexing it with the message offsets copies each message as one block (a ``memcpy``), where
        gathering rows of a byte matrix copies byte by byte.
        """
        arr = self._array(w)
        return np.ndarray((len(arr) - item.itemsize + 1,), dtype=item, buffer=arr, strides=(1,))


def payload_lengths(payloads: Sequence[bytes | memoryview]) -> np.ndarray:
    """Length of every payload (int64), without touching their bytes."""
    if isinstance(payloads, Payloads):
        return payloads.lengths
    return np.fromiter(map(len, payloads), dtype=np.int64, count=len(payloads))


def payload_rows(payloads: Sequence[bytes | memoryview], index: np.ndarray, length: int) -> np.ndarray:
    """Payloads ``index`` (all ``length`` bytes long) as a ``(len(index), length)`` uint8 matrix."""
    if isinstance(payloads, Payloads):
        return payloads.rows(index, length)
    index = np.asarray(index, np.int64)
    if len(index) == len(payloads) and (not len(index) or (index[0] == 0 and np.all(np.diff(index) == 1))):
        buf = b"".join(payloads)
    else:
        buf = b"".join([payloads[i] for i in index.tolist()])
    return np.frombuffer(buf, np.uint8).reshape(len(index), length)

