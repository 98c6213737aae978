"""Generic decoding: any message type through rosbags' deserializer, flattened into columns.

This is the reference the bulk decoders are validated against, and the path
for every type without a bulk decoder. Column rules (shared with
:mod:`fieldkit.io.decode.bulk` and the JSON flattener):

* nested messages are flattened with dotted paths (``pose.pose.position.x``);
* ``builtin_interfaces/Time``/``Duration`` (ROS1 ``time``/``duration``)
  become one int64 nanosecond column (``header.stamp``);
* numeric and bool scalars keep their ROS dtype; strings are numpy ``str`` arrays;
* fixed-size numeric arrays are ``(n, k)``; variable-length numeric sequences
  are ``(n, k)`` when every message has the same length ``k``, else an object
  array of 1-D arrays;
* arrays/sequences of strings are object arrays of tuples of str;
* arrays/sequences of messages are object arrays of tuples of dicts (each dict
  flattened with the same rules, values being scalars or 1-D arrays).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from collections.abc import Sequence

    from rosbags.typesys.store import Typestore

__all__ = ["Leaf", "leaves", "flatten_messages", "assemble", "stack_arrays", "merge_parts", "DTYPES", "TIME_TYPES"]

DTYPES: dict[str, str] = {
    "bool": "bool", "byte": "int8", "char": "uint8", "int8": "int8", "uint8": "uint8",
    "int16": "int16", "uint16": "uint16", "int32": "int32", "uint32": "uint32",
    "int64": "int64", "uint64": "uint64", "float32": "float32", "float64": "float64",
}
TIME_TYPES = frozenset({"builtin_interfaces/msg/Time", "builtin_interfaces/msg/Duration"})


@dataclass(frozen=True)
class Leaf:
    """One output column: attribute path, kind and element dtype or message type.

    kind is one of ``scalar``, ``time``, ``string``, ``array`` (numeric,
    ``size`` > 0 for fixed arrays, 0 for sequences), ``strings`` (array or
    sequence of strings) or ``messages`` (array or sequence of ``msgtype``).
    """

    path: tuple[str, ...]
    kind: str
    dtype: str = ""
    size: int = 0
    msgtype: str = ""

    @property
    def name(self) -> str:
        return ".".join(self.path)


def leaves(store: Typestore, msgtype: str, prefix: tuple[str, ...] = ()) -> list[Leaf]:
    """The output columns of ``msgtype`` in field order."""
    from rosbags.interfaces import Nodetype

    out: list[Leaf] = []
    for fname, desc in store.fielddefs[msgtype][1]:
        path = (*prefix, fname)
        node = desc[0]
        if desc[0] == Nodetype.BASE:  # indexing desc itself lets the type checker narrow it
            base = desc[1][0]
            out.append(Leaf(path, "string") if base in ("string", "wstring") else Leaf(path, "scalar", DTYPES[base]))
        elif desc[0] == Nodetype.NAME:
            sub = desc[1]
            if sub in TIME_TYPES:
                out.append(Leaf(path, "time"))
            else:
                out.extend(leaves(store, sub, path))
        else:
            (elem, size) = desc[1]
            size = size if node == Nodetype.ARRAY else 0
            if elem[0] == Nodetype.BASE:
                base = elem[1][0]
                if base in ("string", "wstring"):
                    out.append(Leaf(path, "strings", size=size))
                else:
                    out.append(Leaf(path, "array", DTYPES[base], size))
            else:
                out.append(Leaf(path, "messages", size=size, msgtype=elem[1]))
    return out


def _get(msg: Any, path: tuple[str, ...]) -> Any:
    for attr in path:
        msg = getattr(msg, attr)
    return msg


def _message_dict(store: Typestore, msgtype: str, msg: Any) -> dict[str, Any]:
    cols = leaves(store, msgtype)
    out: dict[str, Any] = {}
    for leaf in cols:
        v = _get(msg, leaf.path)
        if leaf.kind == "time":
            out[leaf.name] = int(v.sec) * 1_000_000_000 + int(v.nanosec)
        elif leaf.kind == "array":
            out[leaf.name] = np.asarray(v, dtype=leaf.dtype)
        elif leaf.kind == "strings":
            out[leaf.name] = tuple(v)
        elif leaf.kind == "messages":
            out[leaf.name] = tuple(_message_dict(store, leaf.msgtype, m) for m in v)
        else:
            out[leaf.name] = v
    return out


def assemble(leaf: Leaf, values: Sequence[Any]) -> np.ndarray:
    """One column from per-message values of ``leaf``."""
    n = len(values)
    if leaf.kind == "scalar":
        return np.asarray(values, dtype=leaf.dtype).reshape(n)
    if leaf.kind == "time":
        return np.fromiter((int(v.sec) * 1_000_000_000 + int(v.nanosec) for v in values), np.int64, n)
    if leaf.kind == "string":
        return np.asarray(values, dtype=str) if n else np.zeros(0, dtype="<U1")
    if leaf.kind == "array":
        return stack_arrays([np.asarray(v, dtype=leaf.dtype) for v in values], leaf.dtype, leaf.size)
    out = np.empty(n, dtype=object)
    for i, v in enumerate(values):
        out[i] = v
    return out


def stack_arrays(arrays: Sequence[np.ndarray], dtype: str, size: int = 0) -> np.ndarray:
    """``(n, k)`` when all lengths agree (or the array is fixed-size), else an object array of 1-D arrays."""
    n = len(arrays)
    if n == 0:
        return np.zeros((0, size), dtype=dtype)
    lengths = {len(a) for a in arrays}
    if len(lengths) == 1:
        return np.stack(arrays).astype(dtype, copy=False).reshape(n, lengths.pop())
    out = np.empty(n, dtype=object)
    for i, a in enumerate(arrays):
        out[i] = a
    return out


def flatten_messages(store: Typestore, msgtype: str, messages: Sequence[Any]) -> dict[str, np.ndarray]:
    """Columns of deserialized rosbags messages of type ``msgtype``."""
    cols: dict[str, np.ndarray] = {}
    for leaf in leaves(store, msgtype):
        if leaf.kind == "messages":
            values = [tuple(_message_dict(store, leaf.msgtype, m) for m in _get(msg, leaf.path)) for msg in messages]
        elif leaf.kind == "strings":
            values = [tuple(_get(msg, leaf.path)) for msg in messages]
        else:
            values = [_get(msg, leaf.path) for msg in messages]
        cols[leaf.name] = assemble(leaf, values)
    return cols


def merge_parts(parts: Sequence[tuple[np.ndarray | slice, dict[str, np.ndarray]]], n: int) -> dict[str, np.ndarray]:
    """Columns of ``n`` rows from parts decoded separately (row indices or slices -> columns).

    Numeric parts of one shape are scattered into one array; otherwise (ragged
    sequences, object columns) the result is an object array of per-row values.
    """
    if len(parts) == 1:
        return parts[0][1]
    out: dict[str, np.ndarray] = {}
    for name in parts[0][1]:
        arrays = [cols[name] for _, cols in parts]
        tails = {a.shape[1:] for a in arrays}
        kinds = {a.dtype.kind for a in arrays}
        if len(tails) == 1 and "O" not in kinds:
            if kinds == {"U"}:
                dtype = max((a.dtype for a in arrays), key=lambda d: d.itemsize)
            else:
                dtype = np.result_type(*arrays)
            keys = [p[0] for p in parts]
            slices = [kk for kk in keys if isinstance(kk, slice)]
            if len(slices) == len(keys) and all(
                    a.stop == b.start for a, b in zip(slices, slices[1:])) and slices[0].start == 0 and slices[-1].stop == n:
                col = np.concatenate(arrays).astype(dtype, copy=False)
            else:
                col = np.empty((n, *tails.pop()), dtype=dtype)
                for idx, a in zip(keys, arrays):
                    col[idx] = a
        else:
            col = np.empty(n, dtype=object)
            for idx, a in zip((p[0] for p in parts), arrays):
                rows = range(n)[idx] if isinstance(idx, slice) else idx
                for i, row in zip(rows, a):
                    col[i] = row
        out[name] = col
    return out
