"""A :class:`~fieldkit.recording.recording.Recording` stored as a folder of parquet tables.

:func:`save_recording` / :func:`load_recording` store a recording as one
``<role>.parquet`` per table (index ``t_s``) plus ``meta.json`` (metadata and
findings), atomic as a folder: the run format of replay, sweep and report.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from fieldkit.atomic.store import replace_dir
from fieldkit.errors import ConfigError, RecordingError
from fieldkit.jsonutil import dumps
from fieldkit.recording.findings import Finding
from fieldkit.recording.recording import Recording

__all__ = ["save_recording", "load_recording"]

_META_FILE = "meta.json"
_TABLE_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")


def _table_file(role: Any) -> str:
    """``<role>.parquet``, for a role that is a plain file name (a stored name never leaves its folder)."""
    if not isinstance(role, str) or not _TABLE_NAME.fullmatch(role):
        raise RecordingError(f"table name {role!r} cannot be stored: a table name is letters, digits, "
                             "'_', '-' and '.' (not first)")
    return f"{role}.parquet"


def save_recording(rec: Recording, out_dir: str | Path) -> Path:
    """Store ``rec`` as ``out_dir/<role>.parquet`` (index ``t_s``) plus ``meta.json``; atomic as a folder."""
    out_dir = Path(out_dir)
    files = {role: _table_file(role) for role in rec.tables}
    with replace_dir(out_dir, "recording") as tmp:
        for role, df in rec.tables.items():
            df.to_parquet(tmp / files[role])
        meta = {"meta": dict(rec.meta), "findings": [f.to_dict() for f in rec.findings],
                "roles": list(rec.tables)}
        (tmp / _META_FILE).write_text(dumps(_plain(meta)), encoding="utf-8")
    return out_dir


def _plain(obj: Any) -> Any:
    """Metadata as JSON-able values (unknown objects become their ``str``)."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    if hasattr(obj, "tolist"):
        return obj.tolist()
    return str(obj)


def load_recording(path: str | Path) -> Recording:
    """The :class:`Recording` stored by :func:`save_recording` in folder ``path``."""
    path = Path(path)
    meta_file = path / _META_FILE
    if not meta_file.is_file():
        raise RecordingError(f"{path} is not a stored recording (no {_META_FILE}); it is written by "
                             "fieldkit replay, sweep and reproduce")
    from fieldkit.inputs import load_json, read_parquet

    try:
        meta = load_json(meta_file, "stored recording's meta file")  # bounded, strict
        tables = {role: read_parquet(path / _table_file(role), f"stored {role} table") for role in meta["roles"]}
        findings = tuple(Finding(**f) for f in meta.get("findings", ()))
    except (ConfigError, OSError, ValueError, KeyError, TypeError, AttributeError) as err:
        raise RecordingError(f"cannot read the stored recording {path}: {err}") from None
    return Recording(tables, meta.get("meta", {}), findings)
