"""Bulk decoding of a whole topic with numpy, straight from the serialized bytes.

The field list of a type (its :class:`~fieldkit.io.decode.generic.Leaf`
columns) is interpreted once per group of messages instead of once per
message. Messages are grouped by payload length (and CDR byte order) and
copied into one ``(k, L)`` byte matrix per group; a cursor array holds each
message's read position. A field at the same position in every message of
the group is a column slice of the matrix viewed as its dtype, so a topic
whose strings (``frame_id``) never change length costs one copy of its bytes
plus one strided copy per column. Where positions differ (strings of
different lengths), rows are split by position.

Layouts (rosbags' rules, checked field by field against its deserializer in
the tests):

* CDR: 4-byte encapsulation header (``00 01`` little endian, ``00 00`` big
  endian), every primitive aligned to its size (at most 8) counted from the
  end of the header, string = uint32 length including the NUL + bytes,
  sequence = uint32 count then elements (aligned only when the count > 0).
* ROS1: packed (no alignment), string = uint32 length + bytes (no NUL),
  ``time``/``duration`` = two 32-bit integers.

Any inconsistency (a length running past the payload, bytes left over) raises
:class:`BulkMismatch`; :func:`fieldkit.io.decode.decode_topic` then decodes the
topic with rosbags, which names the damaged message.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from fieldkit.io.decode.cursor import SIZES as _SIZES
from fieldkit.io.decode.cursor import BulkMismatch, Group
from fieldkit.io.decode.generic import Leaf, leaves, merge_parts
from fieldkit.io.readers.payloads import payload_lengths, payload_rows
from fieldkit.recording.arrays import distinct_rows

__all__ = ["BulkMismatch", "decode_bulk", "bulk_supported"]

_CHUNK_BYTES = 256 << 20
_EMPTY_MEMBER = "structure_needs_at_least_one_member"  # rosbags' placeholder field of empty messages


def bulk_supported(store: Any, msgtype: str) -> bool:
    """Whether every field of ``msgtype`` has a bulk layout (not wstring, float128, ...)."""
    try:
        cols = leaves(store, msgtype)
    except KeyError:
        return False
    for leaf in cols:
        if leaf.kind in ("scalar", "array") and leaf.dtype not in _SIZES:
            return False
        if leaf.kind == "messages" and not bulk_supported(store, leaf.msgtype):
            return False
    return True


def _decode_str(raw: np.ndarray) -> np.ndarray:
    """Rows of bytes (k, w) -> str array."""
    k, w = raw.shape
    if w == 0:
        return np.full(k, "", dtype="<U1")
    if k and np.array_equal(raw, np.broadcast_to(raw[0], raw.shape)):
        try:
            return np.full(k, bytes(raw[0]).decode(), dtype=f"<U{w}")
        except UnicodeDecodeError as err:
            raise BulkMismatch(f"string is not UTF-8 ({err})") from None
    if not np.any(raw >= 0x80) and not np.any(raw == 0):
        return np.ascontiguousarray(raw).view(f"S{w}")[:, 0].astype(f"<U{w}")
    try:
        return np.array([bytes(r).decode() for r in raw], dtype=str)
    except UnicodeDecodeError as err:
        raise BulkMismatch(f"string is not UTF-8 ({err})") from None


def _strings(g: Group) -> np.ndarray:
    """Read one string per row."""
    g.align(4)
    n = g.count()
    if g.cdr:
        if np.any(n < 1):
            raise BulkMismatch("CDR string without its terminating NUL")
        chars = n - 1
    else:
        chars = n
    pos = g.pos
    if isinstance(g.pos, int) and np.all(chars == chars[0]):
        c = int(chars[0]) if len(chars) else 0
        out = _decode_str(g.take(c))
    else:
        out = np.empty(g.k, dtype=object)
        width = g.m.shape[1]
        starts = pos if isinstance(pos, np.ndarray) else np.full(g.k, pos)
        if np.any(starts + chars > width):
            raise BulkMismatch("string runs past the payload")
        for key in distinct_rows(starts, chars):
            rows = (starts == key[0]) & (chars == key[1])
            out[rows] = list(_decode_str(g.m[rows, key[0]:key[0] + key[1]]))
        out = out.astype(str) if g.k else np.zeros(0, dtype="<U1")
    g.advance(n)
    return out


def _array(g: Group, dtype: str, n: np.ndarray | int) -> np.ndarray:
    """``n`` elements of ``dtype`` per row; (k, n) when uniform, else object array of 1-D arrays."""
    size = _SIZES[dtype]
    full = g.order + np.dtype(dtype).str[1:]
    if isinstance(n, int) or np.all(n == n[0]):
        return g.values(dtype, n if isinstance(n, int) else (int(n[0]) if len(n) else 0))
    out = np.empty(g.k, dtype=object)
    pos = g.pos if isinstance(g.pos, np.ndarray) else np.full(g.k, g.pos)
    ends = pos + n * size
    if np.any(ends > g.m.shape[1]):
        raise BulkMismatch("sequence runs past the payload")
    for i in range(g.k):
        out[i] = g.m[i, pos[i]:ends[i]].copy().view(full).astype(dtype, copy=False)
    g.advance(n * size)
    return out


def _elements(g: Group, n: np.ndarray | int, read: Callable[[Group], Sequence[Any]]) -> np.ndarray:
    """Object array of tuples: ``read(sub)`` for each element index over the rows that have it."""
    counts = np.full(g.k, n) if isinstance(n, int) else n
    if g.k and int(counts.max()) > g.m.shape[1]:  # every element takes a byte at least (empty ones: refused)
        raise BulkMismatch(f"sequence of {int(counts.max())} elements in a payload of {g.m.shape[1]} bytes")
    values: list[list[Any]] = [[] for _ in range(g.k)]
    for j in range(int(counts.max()) if g.k else 0):
        active = counts > j
        sub = g if active.all() else g.subset(active)
        got = read(sub)
        for r, v in zip(np.flatnonzero(active), got):
            values[r].append(v)
        if sub is not g:
            pos = g.pos if isinstance(g.pos, np.ndarray) else np.full(g.k, g.pos)
            pos = pos.copy()
            pos[active] = sub.pos
            g.pos = pos
            g._settle()
    out = np.empty(g.k, dtype=object)
    for i, v in enumerate(values):
        out[i] = tuple(v)
    return out


def _read_string_list(sub: Group) -> list[str]:
    return list(_strings(sub))


def _read_messages(store: Any, msgtype: str) -> Callable[[Group], list[dict[str, Any]]]:
    sub_leaves = leaves(store, msgtype)

    def read(sub: Group) -> list[dict[str, Any]]:
        cols = _run(store, sub_leaves, sub)
        return [{name: col[i] for name, col in cols.items()} for i in range(sub.k)]

    return read


def _fixed(leaf: Leaf, cdr: bool) -> bool:
    return (leaf.kind == "scalar" or leaf.kind == "array" and leaf.size > 0) and leaf.dtype in _SIZES and (
        cdr or leaf.path[-1] != _EMPTY_MEMBER)


def _read_fixed_run(cols: Sequence[Leaf], i: int, g: Group, out: dict[str, np.ndarray]) -> int:
    """Read the run of same-dtype fixed fields starting at ``cols[i]`` as one block; return the next index.

    The run is viewed as a ``(k, m)`` array over the byte matrix and transposed in
    cache-sized row chunks, so each scalar column is a contiguous row of one ``(m, k)``
    array and the bytes are read once instead of once per column.
    """
    dtype = cols[i].dtype
    j = i
    while j < len(cols) and _fixed(cols[j], g.cdr) and cols[j].dtype == dtype:
        j += 1
    run = cols[i:j]
    widths = [leaf.size or 1 for leaf in run]
    g.align(_SIZES[dtype])
    block = g.strided(dtype, sum(widths))
    if block is None:
        return i
    k = g.k
    scalars = [c for c, leaf in enumerate(run) if leaf.kind == "scalar"]
    starts = np.cumsum([0, *widths[:-1]])
    if g.views:  # every field a view of the block (one strided column or sub-matrix each)
        for c, leaf in enumerate(run):
            at = int(starts[c])
            out[leaf.name] = block[:, at] if leaf.kind == "scalar" else block[:, at:at + widths[c]]
        g.advance(sum(widths) * _SIZES[dtype])
        return j
    if scalars:
        rows = np.empty((len(scalars), k), dtype=dtype)
        cols_at = starts[scalars]
        step = 2048
        for lo in range(0, k, step):
            rows[:, lo:lo + step] = block[lo:lo + step, cols_at].T
    row_of = {c: r for r, c in enumerate(scalars)}
    base, size = g.pos, _SIZES[dtype]
    for c, leaf in enumerate(run):  # in field order
        if leaf.kind == "scalar":
            out[leaf.name] = rows[row_of[c]]
        else:
            g.pos = base + int(starts[c]) * size
            out[leaf.name] = g.values(dtype, widths[c])
    g.pos = base
    g.advance(sum(widths) * size)
    return j


def _run(store: Any, cols: Sequence[Leaf], g: Group) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    n: int | np.ndarray  # elements of an array or sequence field: one count, or one per row
    i = 0
    while i < len(cols):
        leaf = cols[i]
        if isinstance(g.pos, int) and g.k > 64 and _fixed(leaf, g.cdr) and i + 1 < len(cols) and _fixed(
                cols[i + 1], g.cdr) and cols[i + 1].dtype == leaf.dtype:
            nxt = _read_fixed_run(cols, i, g, out)
            if nxt > i:
                i = nxt
                continue
        i += 1
        if leaf.path[-1] == _EMPTY_MEMBER and not g.cdr:
            out[leaf.name] = np.zeros(g.k, leaf.dtype)  # ROS1 serializes empty messages as 0 bytes
        elif leaf.kind == "scalar":
            out[leaf.name] = g.scalar(leaf.dtype)
        elif leaf.kind == "time":
            g.align(4)
            sec = g.values("int32", 1)[:, 0].astype(np.int64)
            out[leaf.name] = sec * 1_000_000_000 + g.values("uint32", 1)[:, 0]
        elif leaf.kind == "string":
            out[leaf.name] = _strings(g)
        elif leaf.kind == "array":
            if leaf.size:
                g.align(_SIZES[leaf.dtype])
                out[leaf.name] = _array(g, leaf.dtype, leaf.size)
            else:
                g.align(4)
                n = g.count()
                g.align(_SIZES[leaf.dtype], only=n > 0)
                out[leaf.name] = _array(g, leaf.dtype, n)
        else:
            if leaf.size:
                n = leaf.size
            else:
                g.align(4)
                n = g.count()
            if leaf.kind == "strings":
                out[leaf.name] = _elements(g, n, _read_string_list)
            else:
                out[leaf.name] = _elements(g, n, _read_messages(store, leaf.msgtype))
    return out


def decode_bulk(store: Any, msgtype: str, encoding: str, payloads: Sequence[bytes | memoryview],
                views: bool = False) -> dict[str, np.ndarray]:
    """Columns of ``payloads`` (all of type ``msgtype`` in ``encoding`` "cdr"/"ros1").

    With ``views``, a numeric field at the same place in every message of a group, in the machine's byte
    order, is a read-only strided view of the messages' byte matrix, not a copy: nothing is copied for
    the fields nobody reads (an Odometry's two covariances are 576 of its 716 bytes), and each column
    that is read is copied once, by whoever computes with it. The views keep the matrix alive.

    Raises:
        BulkMismatch: a payload does not fit the layout.
    """
    cols = leaves(store, msgtype)
    n = len(payloads)
    cdr = encoding == "cdr"
    lengths = payload_lengths(payloads)
    if n == 0:
        groups = [(np.zeros(0, np.int64), np.zeros((0, 8), np.uint8))]
    elif np.all(lengths == lengths[0]):
        groups = [(np.arange(n), payload_rows(payloads, np.arange(n), int(lengths[0])))]
    else:
        order = np.argsort(lengths, kind="stable")
        bounds = np.flatnonzero(np.diff(lengths[order])) + 1
        groups = [(idx, payload_rows(payloads, idx, int(lengths[idx[0]]))) for idx in np.split(order, bounds)]
    parts = []
    for idx, m in groups:
        if cdr and len(idx):
            if m.shape[1] < 4 or np.any(m[:, 0] != 0) or np.any(m[:, 1] > 1):
                raise BulkMismatch("not a plain CDR encapsulation header")
            little = m[:, 1] == 1
            if not little.all():
                parts.extend(_run_rows(store, cols, idx[little], m[little], True, "<", views))
                parts.extend(_run_rows(store, cols, idx[~little], m[~little], True, ">", views))
                continue
        parts.extend(_run_rows(store, cols, idx, m, cdr, "<", views))
    return merge_parts(parts, n)


def _run_rows(store: Any, cols: Sequence[Leaf], idx: np.ndarray, m: np.ndarray, cdr: bool,
              order: str, views: bool = False) -> list[tuple[np.ndarray | slice, dict[str, np.ndarray]]]:
    """Decode rows ``m`` (original indices ``idx``) in cache-sized chunks."""
    if not len(idx):
        return []
    width = m.shape[1]
    step = max(64, _CHUNK_BYTES // max(width, 1))
    contiguous = len(idx) > 1 and bool(np.all(np.diff(idx) == 1))
    out = []
    for lo in range(0, len(idx), step):
        hi = min(len(idx), lo + step)
        g = Group(m[lo:hi], 4 if cdr else 0, cdr, order, views)
        part = _run(store, cols, g)
        end = g.pos
        if np.any(end > width) or np.any(end < (width - 3 if cdr else width)):
            raise BulkMismatch(f"{width}-byte payload does not match the layout (fields end at byte {end})")
        key = slice(int(idx[lo]), int(idx[hi - 1]) + 1) if contiguous else idx[lo:hi]
        out.append((key, part))
    return out
