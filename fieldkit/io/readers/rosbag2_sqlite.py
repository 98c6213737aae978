"""rosbag2 sqlite3 storage (``.db3``) for :mod:`fieldkit.io.readers.rosbag2dir`, with salvage of damaged files.

An intact database is read with plain SQL (``topics``, ``messages``,
``message_definitions``), opened read-only and ``immutable`` so that nothing
is written next to the recording.

A recorder that dies leaves a file shorter than its own header says (the
in-header page count, offsets 28–31, is valid when the change counter matches
the version-valid-for number); sqlite then refuses the whole file ("database
disk image is malformed"). fieldkit reads such a file through a temporary,
zero-padded copy (sparse: the missing tail costs no disk space) and walks the
``messages`` table in row order until the first page that is missing or
damaged, resuming after damaged rows where the B-tree still leads past them.
Every message read this way is intact (sqlite checks each page it reads); the
recording gets a ``truncated`` finding (or ``corrupt_record`` for damage
inside the file) saying where the file ends and what was recovered. A file
whose schema or ``topics`` table cannot be read is a one-line
:class:`~fieldkit.errors.RecordingError`.
"""

from __future__ import annotations

import os
import shutil
import sqlite3
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fieldkit.errors import RecordingError
from fieldkit.io.readers._common import ConnInfo, FileBackend
from fieldkit.io.readers.source import EXPECTED, TopicData
from fieldkit.recording.findings import Finding

__all__ = ["DbFile", "open_db", "SqliteBackend"]

_MAGIC = b"SQLite format 3\x00"
_WAL_HEADER = 32  # a write-ahead log this short holds no frames
_MAX_PROBES = 17  # after a damaged row, restart 1, 2, 4, ... 2**16 rows further on


@dataclass
class DbFile:
    """One opened ``.db3``: what sqlite reads and how.

    ``read_path`` is the file itself, or a temporary copy (kept alive by
    ``_keep``) of a truncated one (zero-padded) or of one with an unmerged
    write-ahead log (``wal``: the log is copied along and read). ``salvage`` rows are read in row
    order around damaged pages; ``rowids`` are the rows found readable.
    """

    path: Path
    read_path: Path
    salvage: bool = False
    wal: bool = False
    rowids: np.ndarray | None = None
    rowid_topics: np.ndarray | None = None
    _keep: Any = field(default=None, repr=False)


#: What a damaged database raises: sqlite's errors, and a UnicodeDecodeError when sqlite's own message quotes
#: damaged schema text that is not UTF-8 (Python decodes the message before it can raise the DatabaseError).
_DB_ERRORS = (sqlite3.DatabaseError, UnicodeDecodeError)


def _text(raw: bytes) -> str:
    return raw.decode("utf-8", "replace")


def _one_line(err: Exception) -> str:
    """An sqlite error on one line (its text can quote a damaged cell), at most 200 characters."""
    if isinstance(err, UnicodeDecodeError):
        return "its error message quotes damaged text that is not UTF-8"
    text = " ".join(str(err).split())
    return text[:200] + ("…" if len(text) > 200 else "")


def _connect(path: Path, shown: Path, wal: bool = False) -> sqlite3.Connection:
    """Read-only connection; ``immutable`` unless ``wal`` (a private copy whose write-ahead log must be read)."""
    with path.open("rb") as fh:
        if fh.read(16) not in (_MAGIC, b""):
            raise RecordingError(f"{shown} is not an sqlite3 database (no sqlite magic bytes); {EXPECTED}")
    try:
        con = sqlite3.connect(f"file:{path}" if wal else f"file:{path}?mode=ro&immutable=1", uri=True)
        con.text_factory = _text  # damaged text cells become replacement characters, not a failed query
        con.execute("SELECT count(*) FROM sqlite_master").fetchone()
        return con
    except _DB_ERRORS as err:  # the file starts with the sqlite magic
        raise RecordingError(f"{shown}: damaged sqlite3 database: sqlite cannot read its schema on page 1 ({_one_line(err)}); "
                             "no message can be recovered") from None


def _geometry(path: Path) -> tuple[int, int | None]:
    """Page size and the file size the sqlite header promises (None when the header does not record it)."""
    with path.open("rb") as fh:
        head = fh.read(100)
    if len(head) < 100:
        return 4096, None
    page = int.from_bytes(head[16:18], "big")
    page = 65536 if page == 1 else page
    pages = int.from_bytes(head[28:32], "big")
    if page < 512 or page & (page - 1):
        return 4096, None
    if not pages or head[24:28] != head[92:96]:
        return page, None
    return page, page * pages


def _private_copy(path: Path, size: int | None, page: int,
                  wal: Path | None) -> tuple[Path, tempfile.TemporaryDirectory]:
    """A temporary copy of ``path`` that sqlite can read: zero-padded to ``size``, with its write-ahead log.

    Padding (sparse: the missing tail costs no disk space) keeps the whole pages of a
    truncated file; the page the cut runs through is zeroed too, because its cell
    pointers would otherwise lead into the missing bytes and read as rows of zeros,
    while an all-zero page is rejected by sqlite as damaged. The write-ahead log of
    a recorder that did not close the database is copied next to it, so sqlite reads
    the writes it holds (the recording itself is never opened for writing).
    """
    keep = tempfile.TemporaryDirectory(prefix="fieldkit-salvage-")
    copy = Path(keep.name) / path.name
    try:
        shutil.copyfile(path, copy)
        if size is not None:
            os.truncate(copy, path.stat().st_size // page * page)
            os.truncate(copy, size)
        if wal is not None:
            shutil.copyfile(wal, Path(f"{copy}-wal"))
    except OSError as err:
        keep.cleanup()
        raise RecordingError(f"{path}: damaged or unclosed sqlite3 database, and no temporary copy could be made to "
                             f"salvage it ({err.strerror or err})") from None
    return copy, keep


def _walk(con: sqlite3.Connection, sql: str, args: Sequence[Any]) -> tuple[list[tuple], int, str]:
    """Rows of ``sql`` (its first column the rowid, ``rowid > ?`` its first parameter) in rowid order.

    Reads up to a damaged page, then restarts further on (1, 2, 4, ... rows past the
    last good one). Python's cursor steps one row ahead and drops the row it holds
    when that step fails, so after an error rows are fetched one at a time (``LIMIT
    1`` stops before the damage) until the damage is reached. Returns the rows, how
    many restarts found nothing, and the first error.
    """
    rows: list[tuple] = []
    last, first_error, failed = 0, "", 0
    probe = 0
    one = sql + " LIMIT 1"
    while probe < _MAX_PROBES:
        start = last + (1 << probe) - 1 if probe else last
        got = 0
        try:
            for row in con.execute(sql, (start, *args)):
                if row[0] <= last and (got or probe):  # a page range repeated in the B-tree: rowids step back
                    raise sqlite3.DatabaseError("rowids out of order (a repeated page range)")
                rows.append(row)
                last = row[0]
                got += 1
        except _DB_ERRORS as err:
            first_error = first_error or " ".join(str(err).split())
            try:  # the rows between the last one returned and the damage, one by one
                while (row := con.execute(one, (start if not got else last, *args)).fetchone()) is not None:
                    if row[0] <= last and (got or probe):
                        break
                    rows.append(row)
                    start = last = row[0]
                    got += 1
            except _DB_ERRORS:
                pass
            probe = 1 if got else probe + 1
            failed += not got
            continue
        break
    return rows, failed, first_error


def _scan(con: sqlite3.Connection, db: DbFile, page: int, truncated: bool = False
          ) -> tuple[dict[int, int], int, int, str, str]:
    """Salvage scan of the messages table: which rows are readable (kept on ``db``), counts, span, summary, error."""
    rows, _failed, err = _walk(con, "SELECT rowid, topic_id, timestamp, length(data) FROM messages "
                                    "WHERE rowid > ? ORDER BY rowid", ())
    arr = np.asarray([r for r in rows if all(type(v) is int for v in r)], np.int64).reshape(-1, 4)
    if truncated and len(arr) and arr[-1, 3] > page - 35:
        # the newest row has overflow pages: its last one may be the zeroed page at the cut, which sqlite
        # cannot tell from a short final page -- do not trust it
        arr = arr[:-1]
    db.salvage, db.rowids, db.rowid_topics = True, arr[:, 0], arr[:, 1]
    u, n = np.unique(arr[:, 1], return_counts=True)
    lo, hi = (int(arr[:, 2].min()), int(arr[:, 2].max())) if len(arr) else (0, 0)
    got = f"recovered {len(arr)} messages"
    if len(arr):
        holes = int(arr[-1, 0] - arr[0, 0] + 1) - len(arr)
        got += (f" (rows {int(arr[0, 0])}..{int(arr[-1, 0])}" + (f", {holes} rows in between unreadable" if holes
                                                                 else "")
                + f"), log time {lo}..{hi} ns ({(hi - lo) / 1e9:.3f} s)")
    return dict(zip(u.tolist(), n.tolist())), lo, hi, got, err


def open_db(path: Path, index: int) -> tuple[DbFile, list[ConnInfo], int, int, list[Finding]]:
    """Topics, time span and findings of one rosbag2 ``.db3`` file (salvaged when damaged)."""
    size = path.stat().st_size
    page, expected = _geometry(path)
    db = DbFile(path, path)
    cut = ""
    if expected is not None and size < expected:
        cut = f"the file is cut short at byte {size} of {expected}"
        if size < page:
            raise RecordingError(f"{path}: truncated sqlite3 database: {cut}, inside its first page (the schema); "
                                 "no message can be recovered")
    wal_path = Path(f"{path}-wal")
    wal = wal_path if wal_path.is_file() and wal_path.stat().st_size > _WAL_HEADER else None
    if cut or wal:
        db.read_path, db._keep = _private_copy(path, expected if cut else None, page, wal)
        db.wal = wal is not None
    con = _connect(db.read_path, path, db.wal)
    try:
        try:
            tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
            if not {"topics", "messages"} <= tables:
                raise RecordingError(f"{path}: sqlite3 database without rosbag2 'topics'/'messages' tables; {EXPECTED}")
            defs: dict[str, tuple[str, str]] = {}
            if "message_definitions" in tables:
                for typ, enc, text in con.execute(
                        "SELECT topic_type, encoding, encoded_message_definition FROM message_definitions"):
                    fmt = {"ros2msg": "msg", "ros2idl": "idl"}.get(enc, "")
                    if fmt and text:
                        defs[typ] = (text, fmt)
            topics = con.execute("SELECT id, name, type, serialization_format FROM topics").fetchall()
        except _DB_ERRORS as err:
            raise RecordingError(f"{path}: damaged rosbag2 sqlite3 database: its schema or topics table cannot be "
                                 f"read ({_one_line(err)}{'; ' + cut if cut else ''}); no message can be recovered") from None
        damage = ""
        if not cut:
            try:
                counts = dict(con.execute(f"SELECT topic_id, count(*) FROM messages WHERE {_VALID} "
                                          "GROUP BY topic_id").fetchall())
                lo, hi = con.execute(f"SELECT min(timestamp), max(timestamp) FROM messages WHERE {_VALID}").fetchone()
            except _DB_ERRORS as err:
                damage = " ".join(str(err).split())
        findings: list[Finding] = []
        if cut or damage:
            counts, lo, hi, got, scan_err = _scan(con, db, page, bool(cut))
            missing = (expected or size) - size
            if cut:
                findings.append(Finding("warning", "truncated", None,
                                        f"{path.name}: file ends at byte {size} but its sqlite3 header says "
                                        f"{expected} bytes (cut short: {missing} bytes missing); read in "
                                        f"storage order up to the missing pages: {got}"))
            else:
                findings.append(Finding("warning", "corrupt_record", None,
                                        f"{path.name}: damaged sqlite3 database ({damage or scan_err}); read in storage "
                                        f"order around the damage: {got}"))
        conns = []
        for tid, name, typ, ser in topics:
            if not (isinstance(tid, int) and all(isinstance(v, str) and v for v in (name, typ, ser))):
                findings.append(Finding("warning", "corrupt_record", None,
                                        f"{path.name}: topics row {_cells(tid, name, typ, ser)} has cells of the "
                                        "wrong type (id must be an integer; name, type and serialization format "
                                        "non-empty text); its messages are skipped"))
                continue
            text, fmt = defs.get(typ, ("", ""))
            conns.append(ConnInfo((index, tid), name, typ, ser.lower(), text, fmt, int(counts.get(tid, 0))))
    finally:
        con.close()
    if wal is not None:
        findings.append(Finding("info", "unmerged_wal", None,
                                f"{wal.name} holds {wal.stat().st_size} bytes of writes never merged into {path.name} "
                                "(the recorder did not close the database); read through a temporary copy"))
    return db, conns, int(lo or 0), int(hi or 0), findings


#: rows whose cells have the types rosbag2 writes (others are skipped, with a finding)
_VALID = "typeof(timestamp) = 'integer' AND typeof(data) = 'blob'"


def _cells(*values: object) -> str:
    return "(" + ", ".join(f"{type(v).__name__} {str(v)[:20]!r}" for v in values) + ")"


def _typed_rows(rows: list[tuple], ids: dict[int, str], name: str, findings: dict[str, list[Finding]]) -> list[tuple]:
    """The rows whose timestamp is an integer and whose data is a blob; a finding per topic for the others."""
    good = [r for r in rows if type(r[1]) is int and isinstance(r[2], bytes)]
    if len(good) < len(rows):
        bad: dict[int, int] = {}
        for r in rows:
            if not (type(r[1]) is int and isinstance(r[2], bytes)):
                bad[r[0]] = bad.get(r[0], 0) + 1
        for tid, n in bad.items():
            findings[ids[tid]].append(Finding("warning", "corrupt_message", ids[tid],
                                              f"{name}: {n} messages have a timestamp that is not an integer or "
                                              "data that is not a blob; skipped"))
    return good


def _salvage_read(con: sqlite3.Connection, db: DbFile, ids: dict[int, str], marks: str,
                  findings: dict[str, list[Finding]]) -> list[tuple]:
    rows, _failed, err = _walk(con, f"SELECT rowid, topic_id, timestamp, data FROM messages WHERE rowid > ? "
                                    f"AND topic_id IN ({marks}) ORDER BY rowid", list(ids))
    known = set(db.rowids.tolist()) if db.rowids is not None else set()
    rows = [r[1:] for r in rows if r[0] in known and None not in r]
    seen: dict[int, int] = {}
    for tid, _t, _d in rows:
        seen[tid] = seen.get(tid, 0) + 1
    for tid, topic in ids.items():
        lost = int(np.sum(db.rowid_topics == tid)) - seen.get(tid, 0)
        if lost > 0:
            findings[topic].append(Finding("warning", "corrupt_message", topic,
                                           f"{db.path.name}: {lost} messages listed in the damaged database could "
                                           f"not be read ({err or 'damaged page'}); skipped"))
    return rows


def _read(db: DbFile, ids: dict[int, str]) -> dict[str, TopicData]:
    """Messages of topic ids ``ids`` in storage (rowid) order; RawSource sorts them by log time."""
    con = _connect(db.read_path, db.path, db.wal)
    marks = ",".join("?" * len(ids))
    findings: dict[str, list[Finding]] = {t: [] for t in ids.values()}
    try:
        if not db.salvage:
            try:  # storage order: a sequential walk of the table, no detour through the timestamp index
                rows = con.execute(f"SELECT rowid, topic_id, timestamp, data FROM messages WHERE topic_id IN ({marks}) "
                                   "ORDER BY rowid", list(ids)).fetchall()
                if any(a[0] >= b[0] for a, b in zip(rows, rows[1:])):  # sqlite trusts the B-tree's order
                    raise sqlite3.DatabaseError("rowids out of order (a repeated page range)")
                rows = _typed_rows([r[1:] for r in rows], ids, db.path.name, findings)
            except _DB_ERRORS as err:  # damage the counting queries did not touch (e.g. blob overflow)
                _counts, _lo, _hi, got, _err = _scan(con, db, _geometry(db.path)[0])
                why = " ".join(str(err).split())
                for topic in ids.values():
                    findings[topic].append(Finding("warning", "corrupt_record", topic,
                                                   f"{db.path.name}: damaged sqlite3 database ({why}); read in "
                                                   f"storage order around the damage: {got}"))
        if db.salvage:
            rows = _typed_rows(_salvage_read(con, db, ids, marks, findings), ids, db.path.name, findings)
    except _DB_ERRORS as err:
        raise RecordingError(f"{db.path}: damaged rosbag2 sqlite3 database ({_one_line(err)})") from None
    finally:
        con.close()
    acc: dict[str, tuple[list[int], list[bytes]]] = {t: ([], []) for t in ids.values()}
    for tid, stamp, data in rows:
        ts, ps = acc[ids[tid]]
        ts.append(stamp)
        ps.append(data)
    return {t: TopicData(np.asarray(ts, np.int64), ps, findings[t]) for t, (ts, ps) in acc.items()}


class SqliteBackend(FileBackend):
    """:class:`~fieldkit.io.readers.source.RawSource` backend over one or several ``.db3`` files."""

    def read_file(self, file: DbFile, topic_of: dict[int, str], parts: dict[str, list],
                  findings: dict[str, list[Finding]]) -> None:
        for topic, (times, payloads, more) in _read(file, topic_of).items():
            parts[topic].append((times, payloads))
            findings[topic].extend(more)
