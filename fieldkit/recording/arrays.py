"""NumPy reductions of the import path that give NumPy's answers without importing ``numpy.ma``.

NumPy 2.3+ looks up ``np.ma`` inside ``np.unique`` (``is_masked``; ``np.percentile`` calls it) and
``np.median`` of floats (``_median_nancheck``), which imports the masked-array package on first use: about 10 ms of a
``fieldkit import`` on an idle machine, for arrays that are never masked.
tests/test_startup_imports.py keeps ``numpy.ma`` off the import of a bag, and
tests/test_import_arrays.py checks these give NumPy's values, bit for bit.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["distinct", "distinct_rows", "median", "percentile", "side_by_side_runs"]


def distinct(values: Any) -> np.ndarray:
    """``np.unique(values)`` (flattened, sorted) for an integer or float array without NaN."""
    a = np.sort(np.asarray(values).ravel())
    return a if len(a) < 2 else a[np.r_[True, a[1:] != a[:-1]]]


def distinct_rows(first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """``np.unique(np.stack([first, second], axis=1), axis=0)``: the distinct pairs as rows, sorted."""
    order = np.lexsort((second, first))
    a, b = np.asarray(first)[order], np.asarray(second)[order]
    keep = np.r_[True, (a[1:] != a[:-1]) | (b[1:] != b[:-1])] if len(a) else np.zeros(0, bool)
    return np.stack([a[keep], b[keep]], axis=1)


def median(values: Any) -> np.floating:
    """``np.median(values)`` of all elements: the middle value, or the mean of the two middle ones; NaN if any is.

    Computed as NumPy does (a partition, then ``np.mean`` of the middle one or two), so the value is the same
    bit for bit; an empty array gives NaN (NumPy also warns).
    """
    a = np.asarray(values).ravel()
    n = len(a)
    if n == 0:
        return np.float64("nan")
    half = n // 2
    kth = [half] if n % 2 else [half - 1, half]
    if a.dtype.kind in "fc":
        kth = [*kth, n - 1]  # NaNs sort last: the last element says whether there is one
    part = np.partition(a, kth)
    if a.dtype.kind in "fc" and np.isnan(part[-1]):
        return part.dtype.type(np.nan)
    return np.mean(part[half:half + 1] if n % 2 else part[half - 1:half + 1])


def percentile(values: Any, q: float) -> np.floating:
    """``np.percentile(values, q)`` of all elements of a float array (the default, linear method).

    The same steps as NumPy's: the virtual index ``(n - 1) * q / 100``, the order statistics on either side
    (a partition), their linear interpolation written as NumPy's ``_lerp``; NaN if any value is NaN. Other
    dtypes and an empty array are handed to NumPy.
    """
    a = np.asarray(values).ravel()
    n = len(a)
    if n == 0 or a.dtype.kind != "f":
        return np.percentile(a, q)
    virtual = (n - 1) * np.true_divide(q, 100)
    if virtual >= n - 1:  # NumPy takes the last value (index -1) on both sides
        lo_at, hi_at, below = n - 1, n - 1, -1
    else:
        lo_at = below = int(np.floor(virtual))
        hi_at = lo_at + 1
    part = np.partition(a, sorted({0, n - 1, lo_at, hi_at}))
    if np.isnan(part[-1]):
        return a.dtype.type(np.nan)
    lo, hi = part[lo_at], part[hi_at]
    gamma = float(virtual - below)
    diff = hi - lo
    return hi - diff * (1 - gamma) if gamma >= 0.5 else lo + diff * gamma


def _root(a: np.ndarray) -> object:
    while isinstance(a.base, np.ndarray):
        a = a.base
    return a if a.base is None else a.base


def side_by_side_runs(columns: Mapping[str, Any], n: int) -> list[tuple[np.ndarray, list[str]]]:
    """The float columns of ``n`` rows grouped into runs that lie side by side in each row of one buffer.

    The columns a decoder hands out as views of one ``(n, message length)`` matrix (an Odometry's pose,
    covariances and twist: 85 float64 fields in a row) make one run, whose ``(n, fields)`` view is returned
    with the columns' names in their order: one reduction over it instead of one per column. A column of its
    own (a copy, another dtype, a gap before it) is a run of one, viewed as ``(n, fields)``.
    """
    spans = []
    for name, col in columns.items():
        a = np.asarray(col)
        if a.dtype.kind != "f" or len(a) != n or a.ndim == 0:
            continue
        rows = a.reshape(n, -1)
        width = rows.shape[1] * a.itemsize
        plain = rows.strides[0] > 0 and (rows.shape[1] < 2 or rows.strides[1] == a.itemsize)
        start = rows.__array_interface__["data"][0]
        spans.append((start, width, rows, name, plain))
    out: list[tuple[np.ndarray, list[str]]] = []
    spans.sort(key=lambda s: s[0])
    at = 0
    while at < len(spans):
        start, width, rows, name, plain = spans[at]
        names, end = [name], start + width
        nxt = at + 1
        while plain and nxt < len(spans):
            s2, w2, r2, nm2, p2 = spans[nxt]
            if not (p2 and s2 == end and r2.dtype == rows.dtype and r2.strides[0] == rows.strides[0]
                    and end - start + w2 <= rows.strides[0] and _root(r2) is _root(rows)):
                break
            names.append(nm2)
            end += w2
            nxt += 1
        view = rows if len(names) == 1 else np.lib.stride_tricks.as_strided(
            rows, shape=(n, (end - start) // rows.itemsize), strides=(rows.strides[0], rows.itemsize), writeable=False)
        out.append((view, names))
        at = nxt
    return out
