"""``result.json``: the file that says which command made a result folder (``"kind"``) and holds its summary.

:func:`write_result` writes it atomically; :func:`read_result` reads it
bounded and strict and checks its kind; :func:`result_path` keeps every path
a result names inside its folder.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from fieldkit.atomic.store import atomic_write_text
from fieldkit.atomic.temporaries import recover_hidden
from fieldkit.errors import ConfigError, RecordingError
from fieldkit.jsonutil import dumps

__all__ = ["write_result", "read_result", "result_path", "RESULT_FILE", "RESULT_KINDS"]

RESULT_FILE = "result.json"
RESULT_KINDS: tuple[str, ...] = ("import", "identify", "replay", "sweep", "reproduce", "demo")
#: The version of ``result.json`` this fieldkit writes and the newest it reads.
RESULT_VERSION = 1


def write_result(out_dir: str | Path, kind: str, summary: dict[str, Any], fieldkit_version: str | None = None
                 ) -> Path:
    """Write ``out_dir/result.json``: ``{"kind", "version", "fieldkit_version", **summary}`` (atomic; ``version``
    is :data:`RESULT_VERSION` unless the summary gives one).

    The typed results (:mod:`fieldkit.results.types`) write through this; their ``save`` is the way in.
    """
    if fieldkit_version is None:
        from fieldkit import __version__ as fieldkit_version
    if kind not in RESULT_KINDS:
        raise ValueError(f"unknown result kind {kind!r}")
    return atomic_write_text(Path(out_dir) / RESULT_FILE,
                             dumps({"kind": kind, "version": RESULT_VERSION, "fieldkit_version": fieldkit_version,
                                    **summary}))


def read_result(path: str | Path) -> dict[str, Any]:
    """The ``result.json`` of a result folder (or the file itself), with its ``kind`` checked."""
    path = Path(path)
    recover_hidden(path)  # a previous result a killed swap left hidden
    file = path / RESULT_FILE if path.is_dir() else path
    if not file.exists():
        raise RecordingError(f"{path} is not a fieldkit result folder (no {RESULT_FILE})")
    from fieldkit.inputs import load_json

    try:
        data = load_json(file, "result file")  # bounded, strict: no FIFO, no 1 GB number, no NaN
    except ConfigError as err:
        raise RecordingError(str(err)) from None
    if not isinstance(data, dict) or data.get("kind") not in RESULT_KINDS:
        raise RecordingError(f"{file} does not say which fieldkit command wrote it (no valid \"kind\")")
    return data


def result_path(folder: str | Path, name: Any, what: str) -> Path:
    """``folder / name`` for a path that a result file names, refused unless it stays inside ``folder``.

    Paths inside a result are relative: an absolute path, a ``..`` step, or a
    link that leads out of the folder would make a reader of the result
    (``report``) read whatever file the result names (``/etc/passwd``).

    Raises:
        RecordingError: ``name`` is not a relative path that stays inside ``folder``.
    """
    folder = Path(folder)
    bad = not isinstance(name, str) or not name or "\x00" in name
    if not bad:
        rel = Path(name)
        bad = rel.is_absolute() or ".." in rel.parts
        if not bad:
            try:
                bad = not (folder / rel).resolve().is_relative_to(folder.resolve())
            except (OSError, RuntimeError):
                bad = True
    if bad:
        from fieldkit.safe_text import escape

        raise RecordingError(f"{folder}/{RESULT_FILE} names {what} {escape(repr(name))}, which is not a relative "
                             "path inside the folder; a result names only its own files (was it edited?)")
    return folder / name
