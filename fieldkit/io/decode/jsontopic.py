"""Columns of JSON-encoded MCAP channels (:func:`decode_json`, used by :mod:`fieldkit.io.decode.topic`).

Objects are flattened with dotted keys (``pose.position.x``), ``{sec, nanosec}``
(or ``{sec, nsec}``) objects become int64 nanoseconds, and each column gets the
narrowest numpy type that holds all its values (bool, int64, float64 with NaN
for missing, str, ``(n, k)`` float arrays, else objects). Integers beyond int64
become floats. A message that is not valid JSON is reported by index
(:func:`json_rows`), so :func:`~fieldkit.io.decode.topic.decode_valid` can skip it.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from fieldkit.io.decode.generic import stack_arrays
from fieldkit.io.readers.source import RawTopic
from fieldkit.io.readers.typestores import DecodeError

__all__ = ["decode_json", "json_rows", "json_columns"]


def _flatten_json(obj: Any, prefix: str, out: dict[str, Any]) -> None:
    if isinstance(obj, dict):
        keys = set(obj)
        if keys in ({"sec", "nanosec"}, {"sec", "nsec"}) and all(isinstance(v, int) for v in obj.values()):
            stamp: dict[str, int] = obj
            out[prefix] = int(stamp["sec"]) * 1_000_000_000 + int(stamp.get("nanosec", stamp.get("nsec", 0)))
            return
        for k, v in obj.items():
            _flatten_json(v, f"{prefix}.{k}" if prefix else str(k), out)
    else:
        out[prefix] = obj


def _json_column(values: list[Any]) -> np.ndarray:
    present = [v for v in values if v is not None]
    n = len(values)
    if present and all(isinstance(v, bool) for v in present):
        if len(present) == n:
            return np.asarray(values, dtype=bool)
    if present and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
        if len(present) == n and all(isinstance(v, int) for v in present):
            return np.asarray(values, dtype=np.int64)
        return np.asarray([np.nan if v is None else v for v in values], dtype=np.float64)
    if present and all(isinstance(v, str) for v in present):
        return np.asarray(["" if v is None else v for v in values], dtype=str)
    if present and all(isinstance(v, list) and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
                       for v in present) and len(present) == n:
        return stack_arrays([np.asarray(v, dtype=np.float64) for v in values], "float64")
    out = np.empty(n, dtype=object)
    for i, v in enumerate(values):
        out[i] = tuple(v) if isinstance(v, list) else v
    return out


def _json_int(text: str) -> int | float:
    """A JSON integer; one beyond int64 becomes a float (Inf when huge), never a 400-digit Python int."""
    return int(text) if len(text) <= 18 else float(text)


def json_rows(raw: RawTopic) -> tuple[list[dict[str, Any]], np.ndarray, str]:
    """Flattened rows of the messages that parse as JSON, indices of those that do not, the first error."""
    rows: list[dict[str, Any]] = []
    bad, first = [], ""
    for i, p in enumerate(raw.payloads):
        flat: dict[str, Any] = {}
        try:
            obj = json.loads(bytes(p), parse_int=_json_int)
            _flatten_json(obj, "", flat) if isinstance(obj, dict) else flat.update({"data": obj})
        except (ValueError, UnicodeDecodeError) as err:
            bad.append(i)
            first = first or f"not valid JSON: {err}"
            continue
        except RecursionError:
            bad.append(i)
            first = first or "JSON nested too deep"
            continue
        rows.append(flat)
    return rows, np.asarray(bad, np.int64), first


def json_columns(rows: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    names: dict[str, None] = {}
    for row in rows:
        names.update(dict.fromkeys(row))
    return {name: _json_column([row.get(name) for row in rows]) for name in names}


def decode_json(raw: RawTopic) -> dict[str, np.ndarray]:
    """Columns of a JSON-encoded topic: objects flattened with dotted keys, ``{sec, nanosec}`` as int64 ns; strict."""
    rows, bad, first = json_rows(raw)
    if len(bad):
        raise DecodeError(f"topic {raw.channel.topic!r}: message {int(bad[0])} is {first}")
    return json_columns(rows)
