"""The one way fieldkit reads the small files a user hands it: bounded, non-blocking, strictly parsed.

Settings, parameter and mapping TOML, ``result.json``, ``audit.json`` and the
meta files of stored runs are small by nature. Read naively, a FIFO given as
``--params`` blocks forever, ``/dev/zero`` is read until the kernel kills the
process, and a JSON file nested 100 000 deep or holding a 400-digit number ends
in a ``RecursionError`` or an ``OverflowError`` far from the file. Here:

- :func:`read_small` opens with ``O_NONBLOCK`` (a FIFO does not wait for a
  writer), refuses anything that is not a regular file (``fstat``,
  ``S_ISREG``) and any file above a size cap, and reads at most the cap;
- :func:`load_json` and :func:`load_toml` parse that text and turn deep
  nesting, integers beyond 64 bits, ``NaN``/``Infinity`` (and numbers that
  overflow to them) and duplicate JSON keys into a one-line
  :class:`~fieldkit.errors.ConfigError` naming the file;
- :func:`refuse_special` refuses an *output* path that exists and is not a
  regular file or a folder (a FIFO, a device, a socket), before anything opens it;
- :func:`read_parquet` reads a table only after its metadata row count was
  checked against what a file of its size can honestly hold.

Every message names the kind of file (``"parameter file"``) and the path.
"""

from __future__ import annotations

import errno
import json
import math
import os
import stat
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fieldkit.errors import ConfigError, RecordingError

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["MAX_SMALL_FILE", "MAX_INT", "MAX_TABLE_CELLS", "read_small", "load_json", "load_toml", "parse_json",
           "parse_toml", "refuse_special", "check_finite_tree", "read_parquet", "parquet_rows"]

#: Largest settings/parameter/result file read [bytes] (the largest real ``result.json``, a sweep of
#: thousands of rows, is a few MB).
MAX_SMALL_FILE = 32 * 1024 * 1024
#: Largest integer magnitude accepted in a settings or result file (TOML's own limit: a signed 64-bit integer).
MAX_INT = 2**63 - 1
#: Largest table read whole [cells = rows x columns]: 2e8 float64 cells are 1.6 GB.
MAX_TABLE_CELLS = 200_000_000
#: A parquet file may not claim more rows than this many per byte it holds (plus a small floor): every real
#: fieldkit table has a time column of distinct floats, so it needs far more than one byte per row.
ROWS_PER_BYTE = 1
_MIN_ROW_LIMIT = 10_000


def _open_regular(path: Path, kind: str) -> tuple[int, os.stat_result]:
    """A read-only descriptor of ``path`` if it is a regular file; never blocks on a FIFO."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise ConfigError(f"{kind} {path} does not exist") from None
    except IsADirectoryError:
        raise ConfigError(f"{kind} {path} is a directory, not a file") from None
    except OSError as err:
        if err.errno == errno.ENXIO:  # a socket, or a FIFO opened for writing with no reader
            raise ConfigError(f"{kind} {path} is not a regular file") from None
        raise ConfigError(f"cannot read {kind} {path}: {err.strerror or err}") from None
    info = os.fstat(fd)
    if not stat.S_ISREG(info.st_mode):
        os.close(fd)
        what = "a directory" if stat.S_ISDIR(info.st_mode) else "not a regular file (a FIFO, device or socket)"
        raise ConfigError(f"{kind} {path} is {what}; give the path of a file")
    return fd, info


def read_small(path: str | Path, kind: str = "settings file", cap: int = MAX_SMALL_FILE) -> bytes:
    """The bytes of the regular file ``path``, at most ``cap`` of them.

    Raises:
        ConfigError: missing, a directory, a FIFO/device/socket, larger than ``cap``, unreadable.
    """
    path = Path(path)
    fd, info = _open_regular(path, kind)
    try:
        if info.st_size > cap:
            raise ConfigError(f"{kind} {path} is {info.st_size} bytes; fieldkit reads such files only up to "
                              f"{cap // (1024 * 1024)} MiB (is it the right file?)")
        chunks: list[bytes] = []
        total = 0
        while True:  # read to EOF but never past the cap (the file may grow while it is read)
            chunk = os.read(fd, min(1 << 20, cap + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
            if total > cap:
                raise ConfigError(f"{kind} {path} is larger than {cap // (1024 * 1024)} MiB; is it the right file?")
    except OSError as err:
        raise ConfigError(f"cannot read {kind} {path}: {err.strerror or err}") from None
    finally:
        os.close(fd)
    return b"".join(chunks)


def _text(data: bytes, path: Path, kind: str) -> str:
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ConfigError(f"{kind} {path} is not UTF-8 text (byte {err.start})") from None


def check_finite_tree(obj: Any, where: str) -> Any:
    """``obj`` (parsed JSON/TOML) if every number in it is finite and every integer fits 64 bits.

    Iterative, so a deep structure cannot overflow the stack.

    Raises:
        ConfigError: ``where``, the key path (``vessel.m11``, ``rows[3].mae_m``) and the reason.
    """
    stack: list[tuple[str, Any]] = [("", obj)]
    while stack:
        key, item = stack.pop()
        if isinstance(item, bool) or item is None or isinstance(item, str):
            continue
        at = f" at {key}" if key else ""
        if isinstance(item, int):
            if abs(item) > MAX_INT:
                raise ConfigError(f"{where}: the integer{at} has {len(str(abs(item)))} digits; integers must fit "
                                  "in 64 bits")
        elif isinstance(item, float):
            if not math.isfinite(item):
                raise ConfigError(f"{where}: the number{at} is {item}; only finite numbers are allowed")
        elif isinstance(item, dict):
            stack.extend((f"{key}.{k}" if key else str(k), v) for k, v in item.items())
        elif isinstance(item, list):
            stack.extend((f"{key}[{i}]", v) for i, v in enumerate(item))
    return obj


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a number JSON allows")


def _int(text: str) -> int:
    if len(text.lstrip("-")) > 19:
        raise ValueError(f"an integer of {len(text.lstrip('-'))} digits (integers must fit in 64 bits)")
    return int(text)


def _unique_pairs(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise ValueError(f"the key {key[:40]!r} appears twice in one object")
        out[key] = value
    return out


def parse_json(text: str | bytes, where: str) -> Any:
    """Strict JSON: no NaN/Infinity, no number that overflows, 64-bit integers, no duplicate keys.

    Raises:
        ConfigError: ``where`` and the reason, on one line.
    """
    try:
        data = json.loads(text, parse_constant=_no_constant, parse_int=_int, object_pairs_hook=_unique_pairs)
    except RecursionError:
        raise ConfigError(f"{where} is nested too deeply to be a fieldkit file") from None
    except ValueError as err:  # JSONDecodeError and the hooks' refusals
        raise ConfigError(f"{where} is not valid JSON: {str(err).splitlines()[0][:200]}") from None
    return check_finite_tree(data, where)


def parse_toml(text: str, where: str) -> dict[str, Any]:
    """TOML with 64-bit integers and finite numbers only (``nan``/``inf`` are refused).

    Raises:
        ConfigError: ``where`` and the reason, on one line.
    """
    import tomllib  # here, not at module level: `fieldkit import` of a bag needs no TOML (tests/test_startup_imports.py)

    try:
        data = tomllib.loads(text)
    except RecursionError:
        raise ConfigError(f"{where} is nested too deeply to be a fieldkit file") from None
    except (tomllib.TOMLDecodeError, ValueError) as err:
        raise ConfigError(f"{where} is not valid TOML: {str(err).splitlines()[0][:200]}") from None
    return check_finite_tree(data, where)


def load_json(path: str | Path, kind: str = "JSON file", cap: int = MAX_SMALL_FILE) -> Any:
    """The strictly parsed JSON file ``path`` (bounded read, see :func:`read_small` and :func:`parse_json`)."""
    path = Path(path)
    return parse_json(_text(read_small(path, kind, cap), path, kind), f"{kind} {path}")


def load_toml(path: str | Path, kind: str = "settings file", cap: int = MAX_SMALL_FILE) -> dict[str, Any]:
    """The strictly parsed TOML file ``path`` (bounded read, see :func:`read_small` and :func:`parse_toml`)."""
    path = Path(path)
    return parse_toml(_text(read_small(path, kind, cap), path, kind), f"{kind} {path}")


def refuse_special(path: str | Path, kind: str = "output") -> Path:
    """``path`` unless it exists and is neither a regular file nor a folder (a FIFO, device or socket).

    Checked with ``lstat`` before anything opens the path, so a FIFO never blocks
    and a device node is never replaced by a file. (A symlink is judged by what
    it points to.)

    Raises:
        ConfigError: names the path and what it is.
    """
    path = Path(path)
    try:
        mode = os.stat(path).st_mode
    except OSError:  # absent, or a parent that is not a folder: the writability check says which
        return path
    if stat.S_ISREG(mode) or stat.S_ISDIR(mode):
        return path
    what = ("a FIFO" if stat.S_ISFIFO(mode) else "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode)
            else "a socket" if stat.S_ISSOCK(mode) else "not a regular file")
    raise ConfigError(f"cannot write the {kind} to {path}: it is {what}, not a file; choose a file path")


def parquet_rows(path: str | Path, kind: str = "table") -> tuple[int, int]:
    """``(rows, columns)`` of the parquet file ``path`` from its metadata, checked against its size.

    A parquet file compresses constant columns to almost nothing, so a 2 MB file can claim
    3e8 rows and expand to gigabytes when read. A fieldkit table (one row per
    sample, with a time column of distinct values) takes bytes per row; a file
    that claims more rows than it has bytes (above a floor of 10 000) is refused,
    as is any table above :data:`MAX_TABLE_CELLS`.

    Raises:
        RecordingError: not a parquet file, not a regular file, or implausibly many rows.
    """
    import pyarrow.parquet as pq  # type: ignore[import-untyped]

    path = Path(path)
    try:
        fd, info = _open_regular(path, kind)
    except ConfigError as err:
        raise RecordingError(str(err)) from None
    try:
        with os.fdopen(fd, "rb") as fh:
            meta = pq.ParquetFile(fh).metadata
            rows, cols = int(meta.num_rows), int(meta.num_columns)
    except (OSError, ValueError) as err:  # ArrowInvalid is a ValueError
        raise RecordingError(f"{kind} {path} is not a readable parquet file: {str(err).splitlines()[0][:200]}") \
            from None
    limit = max(_MIN_ROW_LIMIT, ROWS_PER_BYTE * info.st_size)
    if rows < 0 or rows > limit or rows * max(cols, 1) > MAX_TABLE_CELLS:
        raise RecordingError(f"{kind} {path} claims {rows} rows x {cols} columns in {info.st_size} bytes; "
                             f"fieldkit reads at most {limit} rows from a file of that size (damaged or forged?)")
    return rows, cols


def read_parquet(path: str | Path, kind: str = "table", columns: Sequence[str] = (),
                 numeric: bool = False) -> pd.DataFrame:
    """The parquet table ``path``, read only after :func:`parquet_rows` accepted it.

    Args:
        path: The file.
        kind: What it is, for messages (``"disturbance table"``).
        columns: Columns it must have.
        numeric: Require those columns to be numeric.

    Raises:
        RecordingError: unreadable, implausibly large, or missing (or non-numeric) required columns.
    """
    import pandas as pd

    path = Path(path)
    parquet_rows(path, kind)
    try:
        df = pd.read_parquet(path)
    except (OSError, ValueError, TypeError) as err:
        raise RecordingError(f"{kind} {path} is not a readable parquet file: {str(err).splitlines()[0][:200]}") \
            from None
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise RecordingError(f"{kind} {path} lacks the column(s) {', '.join(missing)}; was it written by fieldkit?")
    if numeric:
        bad = [c for c in columns if not pd.api.types.is_numeric_dtype(df[c]) or pd.api.types.is_bool_dtype(df[c])]
        if bad:
            raise RecordingError(f"{kind} {path}: column {bad[0]} must hold numbers, it holds {df[bad[0]].dtype}")
    return df
