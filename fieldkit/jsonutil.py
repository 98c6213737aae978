"""The one JSON sanitiser: what fieldkit writes as JSON is strict JSON.

JSON has no NaN or Infinity, no tuples, no numpy scalars and no paths;
:func:`json_safe` maps them to ``null``, lists, Python numbers and strings,
so every JSON file and ``--json`` output parses in any strict reader.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import PurePath
from typing import Any

__all__ = ["json_safe", "dumps"]


def json_safe(obj: Any) -> Any:
    """``obj`` with non-finite floats as ``None``, tuples/arrays as lists, numpy scalars as numbers."""
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, int):
        return int(obj)
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, set, frozenset)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, PurePath):
        return str(obj)
    tolist = getattr(obj, "tolist", None)  # numpy arrays and scalars, without importing numpy
    if callable(tolist):
        return json_safe(tolist())
    to_dict = getattr(obj, "to_dict", None)
    if callable(to_dict):
        return json_safe(to_dict())
    raise TypeError(f"cannot write a {type(obj).__name__} as JSON")


def dumps(obj: Any, indent: int | None = 2) -> str:
    """Strict JSON text of :func:`json_safe` ``(obj)``, newline-terminated."""
    return json.dumps(json_safe(obj), indent=indent, allow_nan=False) + "\n"
