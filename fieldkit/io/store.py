"""Result files that are never half-written, and recordings stored as parquet folders.

Every output of fieldkit goes through this module:

- :func:`atomic_write_bytes` / :func:`atomic_write_text` / :func:`atomic_parquet`
  write to a temporary name in the target's directory and rename it into
  place, so a reader (or an interrupted run) sees the old file or the new
  one, never a partial one;
- :func:`replace_dir` builds a whole result folder beside the target and
  swaps it in only once it is complete;
- :func:`save_recording` / :func:`load_recording` store a :class:`Recording`
  as one ``<role>.parquet`` per table plus ``meta.json`` (metadata and
  findings), the run format of replay, sweep and report;
- :func:`write_result` / :func:`read_result` handle ``result.json``, the file
  that says which command made a result folder (``"kind"``) and holds its
  summary.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from fieldkit.errors import ConfigError, RecordingError
from fieldkit.jsonutil import dumps

__all__ = ["atomic_write_bytes", "atomic_write_text", "atomic_parquet", "replace_dir", "save_recording",
           "load_recording", "write_result", "read_result", "RESULT_FILE", "RESULT_KINDS", "TMP_MARK"]

RESULT_FILE = "result.json"
RESULT_KINDS: tuple[str, ...] = ("import", "identify", "replay", "sweep", "reproduce", "demo")
#: Part of the name of every temporary file or folder fieldkit makes next to an output.
TMP_MARK = ".fieldkit-tmp-"
_META_FILE = "meta.json"


def _tmp_sibling(path: Path, suffix: str = "") -> Path:
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise ConfigError(f"cannot write {path}: directory {parent} does not exist")
    fd, name = tempfile.mkstemp(prefix=f".{path.name}{TMP_MARK}", suffix=suffix, dir=parent)
    os.close(fd)
    return Path(name)


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file and a rename."""
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"cannot write {path}: it is a directory")
    tmp = _tmp_sibling(path)
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as err:
        tmp.unlink(missing_ok=True)
        raise ConfigError(f"cannot write {path}: {err.strerror or err}") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` through a temporary file and a rename."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_parquet(df, path: str | Path) -> Path:
    """Write a DataFrame as parquet to ``path`` through a temporary file and a rename."""
    path = Path(path)
    tmp = _tmp_sibling(path, ".parquet")
    try:
        df.to_parquet(tmp)
        os.replace(tmp, path)
    except OSError as err:
        tmp.unlink(missing_ok=True)
        raise ConfigError(f"cannot write {path}: {err.strerror or err}") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


@contextmanager
def replace_dir(path: str | Path) -> Iterator[Path]:
    """Yield an empty temporary folder beside ``path``; on success it replaces ``path``.

    An existing ``path`` is kept untouched until the new folder is complete,
    then swapped out and deleted; if the block raises (or is interrupted) the
    temporary folder is removed and ``path`` is as it was.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ConfigError(f"cannot write {path}: it is a file, not a directory")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise ConfigError(f"cannot write {path}: directory {parent} does not exist")
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}{TMP_MARK}", dir=parent))
    except OSError as err:
        raise ConfigError(f"cannot write {path}: {err.strerror or err}") from None
    try:
        yield tmp
        old = None
        if path.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{path.name}{TMP_MARK}old-", dir=parent))
            os.rmdir(old)
            os.replace(path, old)
        os.replace(tmp, path)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


_TABLE_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")


def _table_file(role: Any) -> str:
    """``<role>.parquet``, for a role that is a plain file name (a stored name never leaves its folder)."""
    if not isinstance(role, str) or not _TABLE_NAME.fullmatch(role):
        raise RecordingError(f"table name {role!r} cannot be stored: a table name is letters, digits, "
                             "'_', '-' and '.' (not first)")
    return f"{role}.parquet"


def save_recording(rec, out_dir: str | Path) -> Path:
    """Store ``rec`` as ``out_dir/<role>.parquet`` (index ``t_s``) plus ``meta.json``; atomic as a folder."""
    out_dir = Path(out_dir)
    files = {role: _table_file(role) for role in rec.tables}
    with replace_dir(out_dir) as tmp:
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


def load_recording(path: str | Path):
    """The :class:`Recording` stored by :func:`save_recording` in folder ``path``."""
    import pandas as pd

    from fieldkit.io.recording import Finding, Recording

    path = Path(path)
    meta_file = path / _META_FILE
    if not meta_file.is_file():
        raise RecordingError(f"{path} is not a stored recording (no {_META_FILE}); it is written by "
                             "fieldkit replay, sweep and reproduce")
    try:
        meta = json.loads(meta_file.read_text(encoding="utf-8"))
        tables = {role: pd.read_parquet(path / _table_file(role)) for role in meta["roles"]}
        findings = tuple(Finding(**f) for f in meta.get("findings", ()))
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise RecordingError(f"cannot read the stored recording {path}: {err}") from None
    return Recording(tables, meta.get("meta", {}), findings)


def write_result(out_dir: str | Path, kind: str, summary: dict[str, Any]) -> Path:
    """Write ``out_dir/result.json``: ``{"kind", "fieldkit_version", **summary}``."""
    from fieldkit import __version__

    if kind not in RESULT_KINDS:
        raise ValueError(f"unknown result kind {kind!r}")
    return atomic_write_text(Path(out_dir) / RESULT_FILE,
                             dumps({"kind": kind, "fieldkit_version": __version__, **summary}))


def read_result(path: str | Path) -> dict[str, Any]:
    """The ``result.json`` of a result folder (or the file itself), with its ``kind`` checked."""
    path = Path(path)
    file = path / RESULT_FILE if path.is_dir() else path
    try:
        data = json.loads(file.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise RecordingError(f"{path} is not a fieldkit result folder (no {RESULT_FILE})") from None
    except (OSError, ValueError) as err:
        raise RecordingError(f"cannot read {file}: {err}") from None
    if not isinstance(data, dict) or data.get("kind") not in RESULT_KINDS:
        raise RecordingError(f"{file} does not say which fieldkit command wrote it (no valid \"kind\")")
    return data
