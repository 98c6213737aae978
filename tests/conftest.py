"""Shared test helpers: column comparison and random ROS messages built from rosbags' type definitions."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest


@pytest.fixture(scope="session", autouse=True)
def code_cache(tmp_path_factory):
    """One compiled-code cache for the whole session, never the user's ~/.cache/fieldkit:
    every casadi function compiles at most once per test run (and the cold path is exercised)."""
    path = tmp_path_factory.mktemp("fieldkit-cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("FIELDKIT_CACHE_DIR", str(path))
        yield path


@pytest.fixture(scope="session", autouse=True)
def no_rerun_analytics():
    """Rerun's usage analytics off for every process the tests start (rerun-sdk skips them when CI is set)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("CI", "1")
        yield


def same_column(a: np.ndarray, b: np.ndarray) -> bool:
    """Exactly equal columns (dtype, shape, values; NaN == NaN); object columns compared element-wise."""
    if a.dtype == object or b.dtype == object:
        return a.dtype == b.dtype and len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a.shape == b.shape and a.dtype == b.dtype and np.array_equal(a, b, equal_nan=a.dtype.kind in "fc")


def _same(x: Any, y: Any) -> bool:
    if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
        x, y = np.asarray(x), np.asarray(y)
        return x.shape == y.shape and np.array_equal(x, y, equal_nan=x.dtype.kind in "fc")
    if isinstance(x, (tuple, list)):
        return isinstance(y, (tuple, list)) and len(x) == len(y) and all(_same(a, b) for a, b in zip(x, y))
    if isinstance(x, dict):
        return isinstance(y, dict) and x.keys() == y.keys() and all(_same(x[k], y[k]) for k in x)
    if isinstance(x, float) and isinstance(y, float) and np.isnan(x) and np.isnan(y):
        return True
    return bool(x == y)


_INTS = {"int8": (-128, 127), "uint8": (0, 255), "byte": (-128, 127), "char": (0, 255), "int16": (-2**15, 2**15 - 1),
         "uint16": (0, 2**16 - 1), "int32": (-2**31, 2**31 - 1), "uint32": (0, 2**32 - 1),
         "int64": (-2**63, 2**63 - 1), "uint64": (0, 2**64 - 1)}


def random_message(store: Any, msgtype: str, rng: np.random.Generator, max_len: int = 3) -> Any:
    """A message of ``msgtype`` with random values, random string lengths and sequence lengths 0..max_len."""
    from rosbags.interfaces import Nodetype

    from fieldkit.io.decode.generic import DTYPES

    def base(name: str) -> Any:
        if name == "bool":
            return bool(rng.integers(2))
        if name in ("string", "wstring"):
            return "".join(rng.choice(list("abcdefgh_/0"), size=int(rng.integers(0, 7))))
        if name in ("float32", "float64"):
            return float(np.asarray(rng.normal() * 100, dtype=name))
        lo, hi = _INTS[name]
        return int(rng.integers(lo, hi, endpoint=True, dtype=np.uint64 if name == "uint64" else np.int64))

    def array(name: str, n: int) -> Any:
        if name in ("string", "wstring"):
            return [base(name) for _ in range(n)]
        return np.array([base(name) for _ in range(n)], dtype=DTYPES[name])

    def value(desc: Any) -> Any:
        node = desc[0]
        if node == Nodetype.BASE:
            return base(desc[1][0])
        if node == Nodetype.NAME:
            if desc[1] == "builtin_interfaces/msg/Time" or desc[1] == "builtin_interfaces/msg/Duration":
                cls = store.types[desc[1]]
                return cls(int(rng.integers(0, 2**31 - 1)), int(rng.integers(0, 10**9)))
            return random_message(store, desc[1], rng, max_len)
        elem, size = desc[1]
        n = size if node == Nodetype.ARRAY else int(rng.integers(0, max_len + 1))
        if elem[0] == Nodetype.BASE:
            return array(elem[1][0], n)
        return [value(elem) for _ in range(n)]

    fields = store.fielddefs[msgtype][1]
    return store.types[msgtype](*[value(desc) for _name, desc in fields])
