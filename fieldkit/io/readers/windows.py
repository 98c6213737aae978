"""The located messages of a container's mapped chunks, read a window of the file at a time.

:func:`read_located` is the last step of :func:`fieldkit.io.readers._common.read_indexed`: the
message indexes have given the file offset of every wanted message *record*; here the records are
checked (opcode, channel, length: the format's ``locate``) and their data copied out, so that
the memory map's pages can be released and the bytes of other topics (a LiDAR between them) are
never read.

Two ways to get the bytes, the same result:

* **pread** (the file is open): the records of a window are read with one ``preadv`` per run of
  nearby records, straight from the page cache into one buffer that the next window reuses. The
  records' lengths are only known once their headers are read, so every record is read with
  :data:`HEAD_AHEAD` bytes first; the few longer ones are read again whole (the format's
  ``record_length`` says how long a record is from its first bytes). Nothing of the file is mapped
  into the process, so there are no page faults to map the file's pages and no ``madvise`` to release
  them. The messages of a channel whose messages all have one length are copied from that buffer into
  the rows of one ``(n, length)`` matrix, which the bulk decoder takes as it is (one copy of each
  message in all); the others into a compact buffer per window.
* **map** (no file descriptor, or a read that fails or comes back short: a file cut while it was
  read): the records are located in the memory map and copied out of it run by run, then the
  window's pages released.
"""

from __future__ import annotations

import mmap
import os
from typing import Any

import numpy as np

from fieldkit.io.readers._buffers import RUN_GAP, WINDOW, copy_runs, release, runs
from fieldkit.io.readers.payloads import Payloads
from fieldkit.recording.arrays import distinct

__all__ = ["HEAD_AHEAD", "read_located", "locate_one", "read_ranges"]

#: bytes read from the start of every wanted record before its length is known (analysis messages are smaller)
HEAD_AHEAD = 1024
#: reads of a window before its records are located as far as they were read (then the format's check decides)
_PASSES = 4


def read_ranges(fd: int, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Bytes ``[lo[i], hi[i])`` of the file ``fd`` one after another in one array, and where each range starts in it.

    None when a read fails or comes back short (the file is shorter than its index says).
    """
    n = hi - lo
    pos = np.zeros(len(lo), np.int64)
    np.cumsum(n[:-1], out=pos[1:])
    data = np.empty(int(n.sum()), np.uint8)
    view = data.data
    try:
        for at, size, p in zip(lo.tolist(), n.tolist(), pos.tolist()):
            if os.preadv(fd, [view[p:p + size]], at) != size:
                return None
    except (OSError, OverflowError, ValueError):  # an offset past what the system reads
        return None
    return data, pos


def _pread_window(fmt: Any, fd: int, sel: list[tuple[int, np.ndarray, np.ndarray]]
                  ) -> tuple[np.ndarray, list[tuple[np.ndarray, np.ndarray]]] | None:
    """The buffer holding the records ``sel`` (channel, file offsets, chunk ends) and each one's offsets in it.

    None when the file cannot be read so (the caller takes the memory map).
    """
    rec = np.concatenate([r for _c, r, _e in sel])
    ends = np.concatenate([e for _c, _r, e in sel])
    order = np.argsort(rec, kind="stable")
    rec, ends = rec[order], ends[order]
    want = np.maximum(np.minimum(rec + HEAD_AHEAD, ends), rec)
    for _ in range(_PASSES):
        run_lo, run_hi, run = runs(rec, want, RUN_GAP)
        got = read_ranges(fd, run_lo, run_hi)
        if got is None:
            return None
        data, pos = got
        at = pos[run] + rec - run_lo[run]
        avail = pos[run] + np.minimum(run_hi[run], ends) - run_lo[run]
        need = np.minimum(rec + fmt.record_length(data, at, avail), ends)
        if not np.any(need > want):
            break
        want = np.maximum(want, need)
    moved = np.empty(len(rec), np.int64)
    moved[order] = at
    limit = np.empty(len(rec), np.int64)
    limit[order] = avail
    cuts = np.cumsum([len(r) for _c, r, _e in sel])[:-1]
    return data, list(zip(np.split(moved, cuts), np.split(limit, cuts)))


def _in_file_order(rec: np.ndarray, ends: np.ndarray | int) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    ends = np.broadcast_to(np.asarray(ends, np.int64), rec.shape)
    order = None if len(rec) < 2 or bool(np.all(rec[1:] >= rec[:-1])) else np.argsort(rec, kind="stable")
    if order is None:
        return rec, ends, None
    return rec[order], ends[order], order


#: a channel's messages are gathered into one matrix only when it is at most this large (n x length bytes)
MATRIX_BYTES = 1 << 30


class _Collected:
    """One channel's messages as its windows are read: rows of one ``(n, length)`` matrix while all have one length.

    A channel of fixed-size messages (Odometry with one frame id, Imu) ends as the matrix of its messages'
    bytes, which :meth:`Payloads.rows` hands to the bulk decoder as it is, instead of copying every
    message once more. From the first message of another length (or a window read from the map) on,
    the channel's messages are kept as pieces, each a buffer of its own with the messages' offsets.
    """

    def __init__(self, n: int) -> None:
        self.n = n
        self.mat: np.ndarray | None = None
        self.count = 0
        self.pieces: list[Payloads] = []
        self.uniform = True

    def rows(self, data: np.ndarray, offs: np.ndarray, lens: np.ndarray) -> None:
        """Add the messages at ``offs`` (``lens`` bytes each) of ``data``, a buffer about to be reused."""
        k = len(offs)
        if not k:
            return
        if self.uniform and self.mat is None and self.n * int(lens[0]) <= MATRIX_BYTES:
            self.mat = np.empty((self.n, int(lens[0])), np.uint8)  # its pages are touched as its rows are filled
        mat = self.mat
        if self.uniform and mat is not None and self.count + k <= self.n and bool(np.all(lens == mat.shape[1])):
            width = mat.shape[1]
            if width:
                items = np.ndarray((len(data) - width + 1,), np.dtype((np.void, width)), buffer=data, strides=(1,))
                mat[self.count:self.count + k] = items[offs].view(np.uint8).reshape(k, width)
            self.count += k
            return
        moved_data, (moved,) = copy_runs(data.data, [(offs, lens)])
        self.add(Payloads.spans(moved_data, moved, lens))

    def add(self, piece: Payloads) -> None:
        """Add messages kept in a buffer of their own."""
        if self.uniform:
            self._close()
        self.pieces.append(piece)

    def _close(self) -> None:
        self.uniform = False
        if self.mat is not None and self.count:
            width = self.mat.shape[1]
            done = self.mat[:self.count]
            self.pieces.append(Payloads.spans(done.reshape(-1).data, np.arange(self.count, dtype=np.int64) * width,
                                              np.full(self.count, width, np.int64)))
        self.mat = None

    def payloads(self) -> Payloads:
        if self.uniform:
            self._close()
        empty = np.zeros(0, np.int64)
        return Payloads.concat(self.pieces) if self.pieces else Payloads.spans(b"", empty, empty)


def read_located(fmt: Any, buf: memoryview, arr: np.ndarray, first: dict[int, tuple[np.ndarray, np.ndarray, Any]],
                 fd: int | None = None) -> dict[int, tuple[Any, Payloads]]:
    """The (times, payloads) of every channel of ``first`` (times, record offsets, chunk ends), window by window.

    Touching a mapped page counts it in the process's resident memory until the map is closed (and the
    kernel maps whole folios around it), so locating the analysis topics across a 1 GB file made the
    import's peak RSS the file's size. Here the file is read :data:`WINDOW` bytes at a time, with
    ``preadv`` when ``fd`` is given (see the module), else from the map with the window's pages released
    after it: the peak is a window plus the analysis messages, not the file. A channel whose records do
    not check out is left out (the caller reads it alone and finds the damaged chunks).
    """
    if not first or not isinstance(buf.obj, mmap.mmap):
        return {}
    ordered = {cid: _in_file_order(rec, ends) for cid, (_t, rec, ends) in first.items()}
    windows = distinct(np.concatenate([r // WINDOW for r, _e, _o in ordered.values()])).tolist()
    collected = {cid: _Collected(len(r)) for cid, (r, _e, _o) in ordered.items()}
    failed: set[int] = set()
    for w in windows:
        sel = []
        for cid, (r, e, _o) in ordered.items():
            a, b = np.searchsorted(r, [w * WINDOW, (w + 1) * WINDOW]).tolist()
            if cid not in failed and a < b:
                sel.append((cid, r[a:b], e[a:b]))
        read = _pread_window(fmt, fd, sel) if fd is not None and sel else None
        if read is not None:
            data, where = read
            for (cid, _r, _e), (at, limit) in zip(sel, where):
                try:
                    offs, lens = fmt.locate(data, at, cid, limit)
                except fmt.errors:
                    failed.add(cid)
                    continue
                collected[cid].rows(data, offs, lens)
            del data, read  # the next window's read reuses its memory
            continue
        got: list[tuple[int, np.ndarray, np.ndarray]] = []
        for cid, r, e in sel:
            try:
                offs, lens = fmt.locate(arr, r, cid, e)
            except fmt.errors:
                failed.add(cid)
                continue
            got.append((cid, offs, lens))
        data_b, moved = copy_runs(buf, [(offs, lens) for _c, offs, lens in got])
        for (cid, _offs, lens), at in zip(got, moved):
            collected[cid].add(Payloads.spans(data_b, at, lens))
        release(buf, w * WINDOW, max([int((offs + lens).max()) for _c, offs, lens in got if len(offs)],
                                     default=(w + 1) * WINDOW))
    out = {}
    for cid, (_r, _e, order) in ordered.items():
        if cid not in failed:
            payloads = collected[cid].payloads()
            out[cid] = (first[cid][0], payloads if order is None else payloads.take(np.argsort(order, kind="stable")))
    return out


def locate_one(fmt: Any, buf: memoryview, arr: np.ndarray, rec: np.ndarray, cid: int, ends: np.ndarray | int,
               fd: int | None = None) -> Payloads:
    """One channel's messages (see :func:`read_located`), or spans of ``buf`` when it is no memory map.

    Raises what the format's ``locate`` raises for the damage when the records do not check out.
    """
    got = read_located(fmt, buf, arr, {cid: (rec, rec, ends)}, fd) if len(rec) else {}
    if cid in got:
        return got[cid][1]
    return Payloads.spans(buf, *fmt.locate(arr, rec, cid, ends))
