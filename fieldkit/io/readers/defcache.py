"""Parsed message definitions, cached on disk by their text, as Python caches byte code.

Every recording carries the definitions of its message types (``Channel.msgdef``), and every import
parses them with rosbags' ``.msg``/IDL parser: importing that parser and running it costs more than a
tenth of a ``fieldkit import`` of a 1 GB bag, the same work each time for a lab whose boats publish the
same types. The field definitions a complete definition parses to (what
:mod:`fieldkit.io.readers.typestores` gives the decoders) are kept in
``<cache_dir>/msgdefs/`` (:func:`fieldkit.cachedir.cache_dir`), one small JSON file per type and text.

A file is used only when it holds exactly this type name, definition format, definition text and
rosbags parser (the size and modification time of its modules): anything else, a damaged file, or one
that cannot be read, is a miss, and the definition is parsed as before. Writing goes through a
temporary file and a rename; a cache that cannot be written (a read-only home) is skipped silently.
Nothing here imports rosbags' type system: a hit costs reading one file.
"""

from __future__ import annotations

import json
import os
import zlib
from pathlib import Path
from typing import Any

__all__ = ["load_fielddefs", "save_fielddefs", "FORMAT"]

#: Bump when the stored structure changes.
FORMAT = 1


def _parser_stamp() -> list[int]:
    """Size and modification time of rosbags' parser modules: a different rosbags is a different cache entry."""
    from rosbags import interfaces

    typesys = Path(interfaces.__file__).parent.parent / "typesys"
    out = []
    for name in ("msg.py", "idl.py", "base.py", "peg.py", "stores/empty.py"):
        st = os.stat(typesys / name)
        out += [st.st_size, st.st_mtime_ns]
    return out


def _path(msgtype: str, msgdef: str, fmt: str) -> Path:
    from fieldkit.cachedir import cache_dir

    text = f"{msgtype}\n{fmt}\n{msgdef}".encode()
    return cache_dir() / "msgdefs" / f"{msgtype.replace('/', '.')}-{zlib.crc32(text):08x}-{len(text)}.json"


def _encode(x: Any) -> Any:
    from rosbags.interfaces import Nodetype

    if isinstance(x, Nodetype):
        return {"n": int(x)}
    if isinstance(x, tuple):
        return {"t": [_encode(v) for v in x]}
    if isinstance(x, list):
        return [_encode(v) for v in x]
    if isinstance(x, dict):
        return {"d": {str(k): _encode(v) for k, v in x.items()}}
    if x is None or isinstance(x, (str, int, float)):
        return x
    raise TypeError(f"cannot store {type(x).__name__}")


def _decode(x: Any, nodetype: Any) -> Any:
    if isinstance(x, list):
        return [_decode(v, nodetype) for v in x]
    if isinstance(x, dict):
        if "n" in x:
            return nodetype(x["n"])
        if "t" in x:
            return tuple(_decode(v, nodetype) for v in x["t"])
        return {k: _decode(v, nodetype) for k, v in x["d"].items()}
    return x


def load_fielddefs(msgtype: str, msgdef: str, fmt: str) -> dict[str, Any] | None:
    """The field definitions cached for this type and text, or None (no entry, another parser, a damaged file)."""
    try:
        entry = json.loads(_path(msgtype, msgdef, fmt).read_text(encoding="utf-8"))
        if (entry.get("format") != FORMAT or entry.get("msgtype") != msgtype or entry.get("fmt") != fmt
                or entry.get("msgdef") != msgdef or entry.get("parser") != _parser_stamp()):
            return None
        from rosbags.interfaces import Nodetype

        defs = _decode(entry["fielddefs"], Nodetype)
        if not isinstance(defs, dict) or msgtype not in defs:
            return None
        return defs
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None


def save_fielddefs(msgtype: str, msgdef: str, fmt: str, fielddefs: dict[str, Any]) -> bool:
    """Cache the field definitions ``msgdef`` parsed to; False when they cannot be written (nothing is raised)."""
    from fieldkit.atomic.store import atomic_write_text
    from fieldkit.errors import FieldkitError

    try:
        entry = {"format": FORMAT, "msgtype": msgtype, "fmt": fmt, "msgdef": msgdef, "parser": _parser_stamp(),
                 "fielddefs": _encode(fielddefs)}
        path = _path(msgtype, msgdef, fmt)
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, json.dumps(entry, allow_nan=True))
    except (OSError, ValueError, TypeError, FieldkitError):
        return False
    return True
