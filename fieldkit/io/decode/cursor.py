"""The cursor of the bulk decoder (:mod:`fieldkit.io.decode.bulk`): messages of one length as a byte matrix.

A :class:`Group` is the messages of one payload length and byte order, as a ``(k, L)`` byte matrix ``m``,
with a read position per row (one int while every row reads at the same place). Fields are read at the
cursor (:meth:`Group.values`, :meth:`Group.take`), as copies or, with ``views``, as read-only strided views
of the matrix. Any read past a payload raises :class:`BulkMismatch`.
"""

from __future__ import annotations

import sys

import numpy as np

from fieldkit.recording.arrays import distinct

__all__ = ["BulkMismatch", "Group", "SIZES", "NATIVE"]

NATIVE = "<" if sys.byteorder == "little" else ">"
SIZES = {"bool": 1, "int8": 1, "uint8": 1, "int16": 2, "uint16": 2, "int32": 4, "uint32": 4,
         "int64": 8, "uint64": 8, "float32": 4, "float64": 8}


class BulkMismatch(Exception):
    """The bytes do not fit the layout (damaged payload or a definition that does not match)."""


class Group:
    """Messages of one length and byte order: matrix ``m`` (k, L), read cursor ``pos``."""

    def __init__(self, m: np.ndarray, pos: int | np.ndarray, cdr: bool, order: str, views: bool = False) -> None:
        self.m = m
        self.pos: int | np.ndarray = pos
        self.cdr = cdr
        self.order = order
        self.views = views and order == NATIVE

    @property
    def k(self) -> int:
        return self.m.shape[0]

    def align(self, size: int, only: np.ndarray | None = None) -> None:
        if not self.cdr or size == 1:
            return
        pos = self.pos
        aligned = (pos - 4 + size - 1) // size * size + 4
        self.pos = aligned if only is None else np.where(only, aligned, pos)
        self._settle()

    def _settle(self) -> None:
        pos = self.pos
        if isinstance(pos, np.ndarray):
            if pos.size and np.all(pos == pos[0]):
                self.pos = int(pos[0])
            elif not pos.size:
                self.pos = 0

    def take(self, size: int) -> np.ndarray:
        """Bytes ``[pos, pos + size)`` of every row as a ``(k, size)`` matrix (``size`` uniform)."""
        m, pos = self.m, self.pos
        width = m.shape[1]
        if isinstance(pos, int):
            if pos + size > width:
                raise BulkMismatch(f"field at byte {pos} runs past the {width}-byte payload")
            return m[:, pos:pos + size]
        if np.any(pos + size > width):
            raise BulkMismatch(f"field runs past the {width}-byte payload")
        starts = distinct(pos)
        if size <= 16 or len(starts) > 32:
            return m[np.arange(self.k)[:, None], pos[:, None] + np.arange(size)]
        out = np.empty((self.k, size), np.uint8)
        for p in starts:
            rows = pos == p
            out[rows] = m[rows, p:p + size]
        return out

    def advance(self, n: int | np.ndarray) -> None:
        self.pos = self.pos + n
        self._settle()

    def values(self, dtype: str, count: int) -> np.ndarray:
        """``count`` elements of ``dtype`` at the cursor of every row, as a native ``(k, count)`` array."""
        size = SIZES[dtype]
        full = self.order + np.dtype(dtype).str[1:]
        m, pos = self.m, self.pos
        view = self.strided(dtype, count) if self.views else None
        if view is not None:  # the field where it is in the payload matrix: no copy
            self.advance(count * size)
            return view
        if isinstance(pos, int) and m.flags.c_contiguous and m.size:
            if pos + count * size > m.shape[1]:
                raise BulkMismatch(f"field at byte {pos} runs past the {m.shape[1]}-byte payload")
            if count > 1:  # numpy copies byte rows much faster than strided multi-byte elements
                raw = np.empty((self.k, count * size), np.uint8)
                raw[...] = m[:, pos:pos + count * size]
                self.advance(count * size)
                return raw.view(full).astype(dtype, copy=False)
            view = np.ndarray((self.k, count), dtype=full, buffer=m, offset=pos, strides=(m.shape[1], size))
        else:
            view = np.ascontiguousarray(self.take(count * size)).view(full).reshape(self.k, count)
        self.advance(count * size)
        return view.astype(dtype)

    def strided(self, dtype: str, count: int) -> np.ndarray | None:
        """A ``(k, count)`` view of ``dtype`` elements at the (uniform) cursor, native byte order only; else None."""
        m, pos = self.m, self.pos
        if not isinstance(pos, int) or not m.flags.c_contiguous or not m.size or self.order != "<":
            return None
        size = SIZES[dtype]
        if pos + count * size > m.shape[1]:
            raise BulkMismatch(f"field at byte {pos} runs past the {m.shape[1]}-byte payload")
        return np.ndarray((self.k, count), dtype=np.dtype(dtype).newbyteorder("<"), buffer=m, offset=pos,
                          strides=(m.shape[1], size))

    def scalar(self, dtype: str) -> np.ndarray:
        self.align(SIZES[dtype])
        return self.values(dtype, 1)[:, 0]

    def count(self) -> np.ndarray:
        return self.scalar("uint32").astype(np.int64)

    def subset(self, rows: np.ndarray) -> Group:
        pos = self.pos if isinstance(self.pos, int) else self.pos[rows]
        return Group(self.m[rows], pos, self.cdr, self.order, self.views)
