"""Salvage of damaged recordings: walk the records of a file whose index is missing or damaged.

A recorder that dies (battery, crash, ``kill -9``) leaves a file without its
index: an MCAP file without summary and footer, a ROS1 bag with
``index_pos = 0`` (often still named ``*.bag.active``). fieldkit then walks the
data section record by record and keeps every complete, intact chunk:

* the walk stops at the first incomplete record; a ``truncated`` finding
  (severity warning) says where the file ends, where the last complete record
  ends, how many messages in how many chunks were recovered and the log-time
  span they cover;
* a chunk whose CRC (MCAP) or compression (zstd, lz4, bz2) is bad, or whose
  records do not parse, is skipped with a ``corrupt_chunk`` finding and the
  walk goes on;
* an invalid record header that is not at the end of the file stops the walk
  with a ``corrupt_record`` finding.

Chunks that turn out damaged only when an indexed file is read are reported
per topic in :attr:`fieldkit.io.readers.raw.RawTopic.findings`.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fieldkit.io.readers.mcap_records import (
    DEFINITION_OPS,
    MSG_HEAD,
    OP_CHUNK,
    OP_DATA_END,
    OP_FOOTER,
    OP_MESSAGE,
    REC,
    ChunkRef,
    Cursor,
    McapFormatError,
    Summary,
    chunk_records,
    footer_summary_start,
    messages_in,
    parse_chunk_header,
)
from fieldkit.io.readers.ros1_records import OP_CHUNK as ROS1_CHUNK
from fieldkit.io.readers.ros1_records import (
    OP_CHUNK_INFO,
    OP_CONNECTION,
    BagError,
    Chunk,
    Conn,
    chunk_messages,
    decompress_chunk,
    read_connection,
    read_record,
    record_op,
    u32_field,
)
from fieldkit.recording.findings import Finding

__all__ = ["McapScan", "scan_mcap", "walk_mcap", "scan_ros1", "ros1_recovered"]


@dataclass
class McapScan:
    """What a record-by-record walk of the data section found."""

    summary: Summary
    end_offset: int  # where the walk stopped
    complete: bool  # reached DataEnd/Footer (not cut short)
    problems: list[tuple[str, str]]  # (kind, detail) for corrupt chunks / truncation
    messages: int = 0


def scan_mcap(buf: memoryview) -> McapScan:
    """Walk the data section record by record, keeping every complete, intact chunk."""
    size = len(buf)
    summ = Summary({}, {}, [], {}, 0, 0)
    loose: list[tuple[int, int, int, int]] = []
    problems: list[tuple[str, str]] = []
    pos = 8
    complete = False
    while True:
        if pos + 9 > size:
            break
        op, length = REC.unpack_from(buf, pos)
        body = pos + 9
        if body + length > size:
            break
        c = Cursor(buf, body, body + length)
        try:
            if op in DEFINITION_OPS:
                summ.add_definition(op, c)
            elif op == OP_MESSAGE:
                cid, _seq, log_time, _pub = MSG_HEAD.unpack_from(buf, body)
                loose.append((cid, log_time, body + 22, length - 22))
            elif op == OP_CHUNK:
                start, end, usize, crc, comp, rlen = parse_chunk_header(c)
                chunk = ChunkRef(c.pos, rlen, usize, comp, crc, start, end)
                try:
                    records = chunk_records(buf, chunk, verify=True)
                    table, schemas, channels = messages_in(records)
                except McapFormatError as err:
                    problems.append(("corrupt_chunk", f"chunk at byte {pos} ({length} bytes, log time "
                                     f"{start}..{end} ns) skipped: {err}"))
                else:
                    summ.schemas.update({s.id: s for s in schemas})
                    summ.channels.update({ch.id: ch for ch in channels})
                    chunk.table = table
                    summ.chunks.append(chunk)
            elif op in (OP_DATA_END, OP_FOOTER):
                complete = True
                pos = body + length
                break
            elif op == 0:
                problems.append(("corrupt_record", f"invalid record opcode 0x00 at byte {pos}; "
                                 "the rest of the file was not read"))
                break
        except (McapFormatError, struct.error) as err:
            problems.append(("corrupt_record", f"record 0x{op:02x} at byte {pos} is damaged ({err}); skipped"))
        pos = body + length
    if loose:
        arr = np.asarray(loose, dtype=np.int64)
        summ.loose = (arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3])
    counts: dict[int, int] = {}
    times = [ch.table[1] for ch in summ.chunks if ch.table is not None and len(ch.table[1])]
    ids = [ch.table[0] for ch in summ.chunks if ch.table is not None]
    if summ.loose is not None:
        times.append(summ.loose[1])
        ids.append(summ.loose[0])
    if ids:
        u, n = np.unique(np.concatenate(ids), return_counts=True)
        counts = dict(zip(u.tolist(), n.tolist()))
    summ.counts = counts
    if times:
        allt = np.concatenate(times)
        summ.start_time, summ.end_time = int(allt.min()), int(allt.max())
    return McapScan(summ, pos, complete, problems, sum(counts.values()))


def walk_mcap(path: Path, buf: memoryview, damage: str = "") -> tuple[Summary, list[Finding]]:
    """The summary of a file without a usable summary section, made by walking its records.

    For :func:`fieldkit.io.readers.mcapfile.open_mcap` once ``read_summary`` found no summary or raised
    (``damage``: why, one line). Findings say why the records were walked: the file is cut short (in the data
    section, or after it, inside the summary section or footer: ``truncated``), its summary is damaged
    (``corrupt_record``), or it simply has none (``unindexed``, info).
    """
    scan = scan_mcap(buf)
    findings = [Finding("warning", kind, None, f"{path.name}: {detail}") for kind, detail in scan.problems]
    size = len(buf)
    got = (f"recovered {scan.messages} messages in {len(scan.summary.chunks)} complete chunks"
           f"{_span(scan.summary)}")
    footer = footer_summary_start(buf)
    if not scan.complete:
        what = (f"a damaged record at byte {scan.end_offset} stops the walk" if footer is not None else
                f"file ends at byte {size} inside a record (cut short: no summary/footer); "
                f"the last complete record ends at byte {scan.end_offset}")
        findings.append(Finding("warning", "corrupt_record" if footer is not None else "truncated", None,
                                f"{path.name}: {what}; {got}; {size - scan.end_offset} bytes could not be read"))
    elif footer is None:
        findings.append(Finding("warning", "truncated", None,
                                f"{path.name}: file ends at byte {size} inside its summary section or footer (cut "
                                f"short after the data section, which ends at byte {scan.end_offset}): the summary "
                                f"and footer are missing, so the data section was walked; {got}; the last "
                                f"{size - scan.end_offset} bytes (part of the index) could not be used"))
    elif damage:
        findings.append(Finding("warning", "corrupt_record", None,
                                f"{path.name}: summary section damaged ({damage}); the data section was walked "
                                f"instead; {got}"))
    else:
        findings.append(Finding("info", "unindexed", None,
                                f"{path.name}: no usable summary index (a streaming writer, or no statistics/chunk "
                                f"indexes); the data section was walked: {got}"))
    return scan.summary, findings


def _span(summ: Summary) -> str:
    if not sum(summ.counts.values()):
        return ""
    return (f", log time {summ.start_time}..{summ.end_time} ns "
            f"({(summ.end_time - summ.start_time) / 1e9:.3f} s)")


def ros1_recovered(chunks: list[Chunk]) -> str:
    """'recovered N messages in K complete chunks, log time a..b ns (d s)' for walked ROS1 chunks."""
    n = sum(len(c.table[0]) for c in chunks if c.table is not None)
    span = ""
    if n:
        lo, hi = min(c.start for c in chunks), max(c.end for c in chunks)
        span = f", log time {lo}..{hi} ns ({(hi - lo) / 1e9:.3f} s)"
    return f"recovered {n} messages in {len(chunks)} complete chunks{span}"


def scan_ros1(path: Path, buf: memoryview, start: int, index_pos: int = 0
              ) -> tuple[dict[int, Conn], list[Chunk], list[Finding]]:
    """Record-by-record walk (unindexed or damaged bag): every complete, intact chunk.

    ``index_pos`` is where the bag header says the index starts (0: never written,
    the recorder did not close the bag); it only shapes the ``truncated`` message.
    """
    conns: dict[int, Conn] = {}
    chunks: list[Chunk] = []
    findings: list[Finding] = []
    pos, size, complete = start, len(buf), False
    while pos < size:
        try:
            header, data, dl, end = read_record(buf, pos)
            op = record_op(header)
        except EOFError:
            break
        except BagError as err:
            findings.append(Finding("warning", "corrupt_record", None,
                                    f"{path.name}: damaged record at byte {pos} ({err}); the rest was not read"))
            complete = True
            break
        if op == ROS1_CHUNK:
            try:
                comp = header.get("compression", b"none").decode("ascii", "replace")
                ch = Chunk(pos, comp, u32_field(header, "size"), data, dl, {}, 0, 0)
                table = chunk_messages(decompress_chunk(buf, ch), conns)
            except (BagError, KeyError, struct.error, ValueError) as err:
                findings.append(Finding("warning", "corrupt_chunk", None,
                                        f"{path.name}: chunk at byte {pos} ({dl} bytes) skipped: {err}"))
            else:
                ch.table = table
                if len(table[1]):
                    ch.start, ch.end = int(table[1].min()), int(table[1].max())
                ch.counts = dict(zip(*np.unique(table[0], return_counts=True)))
                chunks.append(ch)
        elif op == OP_CONNECTION:
            try:
                c = read_connection(buf, header, data, dl)
                conns.setdefault(c.id, c)
            except BagError as err:
                findings.append(Finding("warning", "corrupt_record", None,
                                        f"{path.name}: connection record at byte {pos} skipped: {err}"))
        elif op == OP_CHUNK_INFO:
            complete = True  # reached the index section
            break
        pos = end
    if not complete:
        if index_pos and pos >= index_pos:
            where = (f"inside the index section that starts at byte {index_pos} (cut short after the last chunk: "
                     "the index is incomplete, so the chunks were walked)")
        elif index_pos:
            where = f"inside a record, before the index that should start at byte {index_pos} (cut short)"
        else:
            where = "inside a record (cut short: no index, the recorder did not close the bag)"
        findings.append(Finding("warning", "truncated", None,
                                f"{path.name}: file ends at byte {size} {where}; the last complete record ends at "
                                f"byte {pos}; {ros1_recovered(chunks)}; {size - pos} bytes could not be read"))
    return conns, chunks, findings
